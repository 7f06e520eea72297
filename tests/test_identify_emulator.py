"""Identification end to end (docs/method.md §16), as `myoarm bench identify` runs it: an
emulator serves an arm unlike the nominal one (`myoarm sim serve --arm TRUE.toml`), `myoarm
live` plays identify.toml on it with the nominal arm through the serial SDK, identification fits
an arm to the log, and the servo-demo motion played with the fitted arm is checked against the
emulator's truth and the servos' current.

The targets are checked with the emulator in-process on a virtual clock (tests/virtual_bus.py:
the same server, SDK and live loop, deterministic and faster than real time); `myoarm bench
identify` runs the same chain against `sim serve` on a pty, and the command-line test below
plays a short identification on the wall clock."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

import pytest
from sdk_retry import realtime
from virtual_bus import serve_virtually, virtual_emulator

from myoarm.bench.identify import TARGET_BASE_PCT, TARGET_SERVO_PCT, TARGET_TRUE_PCT, measure
from myoarm.host.config import load_arm, load_motion


def _served_virtually(clock, monkeypatch):
    """measure()'s `serve`: the true arm's emulator in-process on `clock`, its truth recorded."""
    @contextlib.contextmanager
    def serve(true_path, truth_path, seed):
        with virtual_emulator(load_arm(true_path), "B", seed=seed, clock=clock) as sim:
            sim.record_truth(truth_path, replace=True)
            yield serve_virtually(monkeypatch, sim)
    return serve


@pytest.mark.slow
@pytest.mark.parametrize(("point_kg", "forearm_kg"), [(0.082, 0.35), (0.15, 0.30)])
def test_identified_arm_meets_the_targets(tmp_path, point_kg, forearm_kg, clock, monkeypatch):
    r = measure(tmp_path, point_kg, forearm_kg, serve=_served_virtually(clock, monkeypatch))
    assert (tmp_path / "report" / "current.png").stat().st_size > 10_000
    # the fitted base parameters within 5 % of the true arm's
    assert r["base_error_max_pct"] <= TARGET_BASE_PCT, r
    for j in ("J1", "J2"):
        # inverse dynamics of the fitted arm against the emulator's truth, better than the
        # nominal arm's; ≤ 5 % — or, where the measurement's own floor (the served arm's file:
        # the replay's smoothing of measured angles) is itself near 5 %, within 15 % of it
        fitted, floor = r["rms_true_pct_fitted"][j], r["rms_true_pct_true"][j]
        assert fitted <= max(TARGET_TRUE_PCT, 1.15 * floor), r
        assert fitted < r["rms_true_pct_nominal"][j], r
        # the servos' torque through the fitted actuator model against the inverse dynamics
        assert r["rms_servo_pct_fitted"][j] <= TARGET_SERVO_PCT, r


@realtime
def test_identify_on_the_command_line_writes_the_arm_and_the_report(tmp_path):
    """`myoarm identify` on the log of a short run (bench identify's chain is the long one)."""
    cli = [sys.executable, "-m", "myoarm.host.cli.main"]
    short = tmp_path / "short.toml"  # identify.toml's period, four times instead of ten
    short.write_text(Path(load_motion("identify", load_arm("servo-arm")).source).read_text()
                     .replace("periods = 10", "periods = 4"))
    run = subprocess.run([*cli, "live", "--sim", "--no-view", "--motion", str(short),
                          "--log", str(tmp_path / "id.jsonl")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    run = subprocess.run([*cli, "identify", str(tmp_path / "id.jsonl"), "--arm", "servo-arm",
                          "--out", str(tmp_path / "fit.toml"), "--report",
                          str(tmp_path / "rep")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "condition number" in run.stdout and "J_L1 + 0.04·m_L2" in run.stdout
    text = (tmp_path / "fit.toml").read_text()
    assert text.startswith("# Identified by `myoarm identify`")
    assert f"# Log: {tmp_path / 'id.jsonl'}" in text and "[[actuators]]" in text
    assert (tmp_path / "rep" / "identify.json").stat().st_size > 500
