"""The command line, run for real in subprocesses.

`myoarm paper` is the slow test here (marked `slow`: three estimates, eight figures).
"""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from myoarm.host.config import DEFAULT_ARM, DEFAULT_MOTION
from myoarm.host.muscles.flags import MuscleFlag
from myoarm.host.recording.estimate_csv import read_estimate_csv

THESIS_HEADER = (
    "t,q_J1,q_J2,qd_J1,qd_J2,qdd_J1,qdd_J2,tau_J1,tau_J2,"
    + ",".join(
        f"a_M{k},lm_M{k},lt_M{k},ft_M{k},arm_M{k},lmt_M{k},flags_M{k}" for k in range(4)
    )
)
BENCH_KEYS = {
    "batch_samples_per_s",
    "static_opt_coupled_samples_per_s",
    "batch_id_samples_per_s",
    "pinocchio_samples_per_s",
    "pinocchio_max_abs_diff_nm",
    "stream_us_median",
    "stream_us_p99",
    "id_vs_pinocchio",
    "targets",
    "pass",
}


def myoarm(*args: str, cwd: Path, timeout: float = 300,
           all_threads: bool = False) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, COLUMNS="100")
    if all_threads:  # numba's parallel kernels on every core, as a user runs them (conftest)
        env.pop("NUMBA_NUM_THREADS", None)
    return subprocess.run(
        [sys.executable, "-m", "myoarm.host.cli.main", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def assert_usage_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("myoarm: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


# --- estimate --------------------------------------------------------------------------------


def test_estimate_writes_thesis_columns(tmp_path):
    out = tmp_path / "est.csv"
    proc = myoarm("estimate", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == THESIS_HEADER
    assert len(lines) == 1 + 1001  # 0 … 1 s inclusive at 1 kHz
    cols = read_estimate_csv(out)
    assert list(cols) == THESIS_HEADER.split(",")
    np.testing.assert_allclose(cols["t"], np.arange(1001) / 1000.0, rtol=0, atol=1e-12)
    for name in ("q", "qd", "qdd", "tau"):
        for j in ("J1", "J2"):
            assert np.all(np.isfinite(cols[f"{name}_{j}"])), f"{name}_{j}"
    assert cols["q_J1"][0] == pytest.approx(math.radians(-70))
    assert cols["q_J2"][-1] == pytest.approx(0.0, abs=1e-12)
    for k in range(4):
        flags = cols[f"flags_M{k}"]
        assert flags.dtype.kind == "i" and np.all(flags >= 0)
        assert np.all(flags < 2 * max(MuscleFlag))
        plain = flags == 0
        for field in ("a", "lm", "lt", "ft", "arm"):
            assert np.all(np.isfinite(cols[f"{field}_M{k}"][plain])), f"{field}_M{k}"
        a = cols[f"a_M{k}"][plain]
        assert np.all((a >= 0.0) & (a <= 1.0))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.csv"]  # no temp file left


def test_estimate_env_and_rate_options(tmp_path):
    out = tmp_path / "sub" / "a.csv"
    proc = myoarm("estimate", "--env", "A", "--rate", "200", "--force-velocity",
                  "thesis-eq8", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    cols = read_estimate_csv(out)
    assert cols["t"].size == 201
    # environment A has no gravity: at rest (t = 0) the torques are zero
    assert cols["tau_J1"][0] == pytest.approx(0.0, abs=1e-12)
    assert cols["tau_J2"][0] == pytest.approx(0.0, abs=1e-12)


def _bad_arm(tmp_path: Path) -> Path:
    path = tmp_path / "inputs" / "broken_arm.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text("name = 'broken'\n[[joints]\nname = 'J0'\n")  # TOML syntax error
    return path


def _bad_arm_value(tmp_path: Path) -> Path:
    path = tmp_path / "inputs" / "heavy_arm.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(DEFAULT_ARM.read_text().replace("mass_kg = 0.5", "mass_kg = -0.5", 1))
    return path


def _motion_out_of_range(tmp_path: Path) -> Path:
    path = tmp_path / "inputs" / "wide_motion.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(DEFAULT_MOTION.read_text().replace("delta_deg = 140.0", "delta_deg = 170.0"))
    return path


BAD_CASES = {
    "rate zero": (lambda p: ["--rate", "0"], ["--rate"]),
    "rate negative": (lambda p: ["--rate", "-5"], ["--rate", "-5"]),
    "rate nan": (lambda p: ["--rate", "nan"], ["--rate", "nan"]),
    "rate inf": (lambda p: ["--rate", "inf"], ["--rate"]),
    "rate not a number": (lambda p: ["--rate", "fast"], ["--rate", "fast"]),
    "missing arm": (lambda p: ["--arm", str(p / "inputs" / "no_such_arm.toml")],
                    ["no_such_arm.toml"]),
    "malformed arm": (lambda p: ["--arm", str(_bad_arm(p))], ["broken_arm.toml"]),
    "impossible arm": (lambda p: ["--arm", str(_bad_arm_value(p))], ["heavy_arm.toml"]),
    "unknown env": (lambda p: ["--env", "Z"], ["Z"]),
    "motion out of range": (lambda p: ["--motion", str(_motion_out_of_range(p))], []),
    "unknown force-velocity": (lambda p: ["--force-velocity", "linear"], ["linear"]),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_estimate_bad_input_exits_2_without_output(tmp_path, case):
    make_args, needles = BAD_CASES[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    args = make_args(tmp_path)
    proc = myoarm("estimate", *args, "--out", str(out_dir / "est.csv"), cwd=tmp_path)
    assert_usage_error(proc, *needles)
    assert list(out_dir.iterdir()) == []  # neither the CSV nor a temp file
    assert proc.stdout == ""


def test_estimate_out_is_a_directory(tmp_path):
    proc = myoarm("estimate", "--out", str(tmp_path), cwd=tmp_path)
    assert_usage_error(proc, str(tmp_path))
    assert list(tmp_path.iterdir()) == []


def test_estimate_out_is_required(tmp_path):
    proc = myoarm("estimate", cwd=tmp_path)
    assert_usage_error(proc, "--out")


def test_estimate_help_explains_units_and_flags(tmp_path):
    proc = myoarm("estimate", "--help", cwd=tmp_path)
    assert proc.returncode == 0
    text = proc.stdout
    for needle in ("Hz", "rad/s²", "rad/s", "N·m", "tendon force, N", "l^M/l0^M",
                   "default: C", "default: 1000", "bitmask"):
        assert needle in text, needle
    for flag in MuscleFlag:
        if flag:
            assert f"{int(flag)}  {flag.name}" in text, flag.name


def test_top_level_help_lists_commands(tmp_path):
    proc = myoarm("--help", cwd=tmp_path)
    assert proc.returncode == 0
    for command in ("estimate", "paper", "bench"):
        assert command in proc.stdout


# --- bench -----------------------------------------------------------------------------------


@pytest.mark.slow  # a whole run, fit or import end to end: `make test`, not the unit tier
def test_bench_estimator_last_line_is_json(tmp_path):
    proc = myoarm("bench", "estimator", "--samples", "20000", "--stream-samples", "200",
                  "--repeats", "1", cwd=tmp_path, all_threads=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) > 1  # a human summary comes first
    result = json.loads(lines[-1])
    assert BENCH_KEYS <= set(result)
    assert result["samples"] == 20000 and result["stream_samples"] == 200
    assert result["batch_samples_per_s"] > 0 and result["batch_id_samples_per_s"] > 0
    assert result["stream_us_median"] > 0
    assert set(result["pass"]) == set(result["targets"])
    if result["pinocchio_samples_per_s"] is None:
        assert result["pinocchio_reason"]
    else:
        assert result["pinocchio_agrees"] is True
        assert result["pinocchio_max_abs_diff_nm"] <= 1e-9 * 40.0
    assert result["stream_equals_batch"] is True
    # arm26's coupled static optimisation, measured in the same run (its sweep is within reach)
    assert result["static_opt_coupled_arm"] == "arm26"
    assert result["static_opt_coupled_samples"] == 20000
    assert result["static_opt_coupled_samples_per_s"] > 0
    assert result["static_opt_coupled_flagged"] < 0.05


def test_bench_without_pinocchio_reports_why(monkeypatch):
    from myoarm.bench import estimator

    monkeypatch.setitem(sys.modules, "pinocchio", None)  # import pinocchio → ImportError
    result = estimator.measure(samples=2000, stream_samples=20, repeats=1)
    assert result["pinocchio_samples_per_s"] is None and result["id_vs_pinocchio"] is None
    assert "pinocchio is not importable" in result["pinocchio_reason"]
    assert result["pass"]["id_vs_pinocchio"] is None and result["all_pass"] is False
    json.dumps(result, allow_nan=False)


def test_bench_unknown_name_lists_known_ones(tmp_path):
    proc = myoarm("bench", "nope", cwd=tmp_path)
    assert_usage_error(proc, "nope", "estimator")


def test_bench_bad_sample_count(tmp_path):
    proc = myoarm("bench", "estimator", "--samples", "-3", cwd=tmp_path)
    assert_usage_error(proc, "--samples")


# --- paper (the slow one) --------------------------------------------------------------------


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.slow
def test_paper_writes_csvs_figures_and_summary(tmp_path):
    out = tmp_path / "paper"
    proc = myoarm("paper", "--out", str(out), cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    csvs = [f"env_{e}.csv" for e in "ABC"]
    pngs = [f"{q}_M{k}.png" for q in ("activation", "fiber_length") for k in range(4)]
    # the frames grid needs OpenGL: skipped only with a note, never in CI
    no_gl = "frames_A_B_C.png skipped" in proc.stderr and not os.environ.get("CI")
    grid = [] if no_gl else ["frames_A_B_C.png"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*csvs, *pngs, "summary.json", *grid])
    for name in csvs:
        lines = (out / name).read_text().splitlines()
        assert lines[0] == THESIS_HEADER and len(lines) == 1002, name
    for name in pngs:
        width, height = _png_size(out / name)
        assert 500 <= width <= 3000 and 300 <= height <= 2000, (name, width, height)
        assert (out / name).stat().st_size > 10_000, name
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["environments"]) == {"A", "B", "C"}
    for env in summary["environments"].values():
        assert set(env) == {"M0", "M1", "M2", "M3"}
        for muscle in env.values():
            assert {"peak_activation", "time_active_s", "flagged_fraction"} <= set(muscle)
            assert set(muscle["flagged_fraction"]) == {f.name for f in MuscleFlag if f}
    printed = proc.stdout.strip().splitlines()
    for name in [*csvs, *pngs, "summary.json"]:
        assert str(out / name) in printed
    # the environments differ where gravity and the load matter
    a = read_estimate_csv(out / "env_A.csv")
    c = read_estimate_csv(out / "env_C.csv")
    assert not np.allclose(a["tau_J1"], c["tau_J1"])
