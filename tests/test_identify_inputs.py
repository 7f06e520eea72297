"""What `myoarm identify` refuses in its logs and warns about in its fit: logs that must not be
mixed, readings no servo makes, stretches without torque, an environment that does not match
(docs/method.md §16, "Inputs"). The logs are synthetic: a known arm's current on the excitation
motion, as eq. I5 gives it, so each test changes one thing."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from myoarm.firmware_profiles import load_profile
from myoarm.host.cli.main import main
from myoarm.host.config import load_arm, load_environment, load_motion
from myoarm.host.dynamics.actuator import actuators_of
from myoarm.host.dynamics.motion import motion_samples
from myoarm.host.dynamics.rnea import inverse_dynamics
from myoarm.host.recording.log import LogWriter

ARM = load_arm("servo-arm")
XM = load_profile("XM430-W350")
XM_MOTOR = XM.motor
RATE, PRE, POST = 200.0, 0.3, 0.3


def motion_file(folder: Path) -> Path:
    """The excitation motion with 4 of its 10 periods (10 s): enough to fit, quick to write."""
    path = folder / "short.toml"
    path.write_text(Path(load_motion("identify", ARM).source).read_text()
                    .replace("periods = 10", "periods = 4"))
    return path


def write_run(path: Path, *, env: str = "B", logged_env: str | None = None, scale: float = 1.0,
              joints=("J1", "J2"), arm_name: str = "servo-arm", start: float = 1000.0,
              zero_from_to: tuple[float, float] | None = None, qd_at: float | None = None,
              brake_at: float | None = None, seed: int = 0) -> Path:
    """A log of the servo arm playing the short excitation motion in `env`: current of eq. I5
    (× `scale`) plus 2 mA of noise; the header says `logged_env` (default: `env`)."""
    motion = load_motion(motion_file(path.parent), ARM)
    t = np.arange(int((PRE + motion.duration + POST) * RATE)) / RATE
    q, qd, qdd = motion_samples(motion, np.clip(t - PRE, 0.0, motion.duration))
    act = actuators_of(ARM, [XM, XM])
    tau = inverse_dynamics(ARM, load_environment(env), q, qd, qdd)
    cur = (tau + act.regressor(qd, qdd) @ act.vector()) / act.factor * scale
    cur += np.random.default_rng(seed).normal(0.0, 0.002, cur.shape)
    if zero_from_to is not None:  # the torque off for a while: the sensor reads nothing
        cur[(t - PRE >= zero_from_to[0]) & (t - PRE <= zero_from_to[1])] = 0.0
    if qd_at is not None:
        qd = qd.copy()
        qd[int((PRE + qd_at) * RATE), 0] = 1e200
    if brake_at is not None:  # J1 reversing at 1.5 × its no-load speed: 2.4 × stall current
        k = int((PRE + brake_at) * RATE)
        qd, cur = qd.copy(), cur.copy()
        qd[k, 0], cur[k, 0] = 1.5 * XM_MOTOR.no_load_speed, -2.4 * XM_MOTOR.stall_current
    shown = load_environment(logged_env or env)
    meta = {"joints": list(joints), "rate_hz": RATE, "start_monotonic": start,
            "start_utc": f"2026-01-01T00:00:{start % 60:06.3f}Z",
            "arm": {"name": arm_name, "path": None, "toml": f"name = {arm_name!r}\n"},
            "environment": {"name": shown.name, "gravity_m_s2": list(shown.gravity),
                            "payload_kg": shown.payload_mass},
            "servos": {"servos": [{"joint": j, "servo_id": k + 1, "model_name": "XM430-W350",
                                   "model_number": 1020, "firmware": 48}
                                  for k, j in enumerate(joints)]}}
    with LogWriter(path, meta) as log:
        for k, tk in enumerate(t):
            phase = "start" if tk < PRE else ("motion" if tk <= PRE + motion.duration
                                              else "hold")
            log.write_cycle({"t": float(tk), "cycle": k, "phase": phase,
                             "cmd_q": q[k].tolist(), "q": q[k].tolist(), "qd": qd[k].tolist(),
                             "cur": cur[k].tolist(), "missing": [False, False], "retries": 0,
                             "bus_errors": {}, "overrun": False})
        log.write_summary({"cycles": len(t)})
    return path


def identify(*logs: Path, out: Path) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main(["identify", *map(str, logs), "--arm", "servo-arm", "--out", str(out)])
    return status, err.getvalue()


def refused(result: tuple[int, str], *needles: str) -> None:
    status, err = result
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("myoarm: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_a_good_log_is_fitted_without_a_warning(tmp_path):
    status, err = identify(write_run(tmp_path / "good.jsonl"), out=tmp_path / "fit.toml")
    assert status == 0 and "warning" not in err, err
    assert load_arm(tmp_path / "fit.toml").links[2].mass == pytest.approx(ARM.links[2].mass,
                                                                          rel=0.1)


@pytest.mark.parametrize(("kind", "needles"), [
    ("zero", ("the torque was off",)),  # was a 0.0001 kg forearm and "RMS nan %"
    ("stretch", ("the torque was off", "from t = ")),  # was h_L1 0.090 instead of 0.15
    ("million", ("current reads", "stall current")),  # was a 747,949 kg forearm
    ("velocity", ("Present Velocity reads 1e+200", "no-load speed")),  # was a LinAlgError
])
def test_readings_no_servo_makes_are_refused(tmp_path, kind, needles):
    log = tmp_path / "run.jsonl"
    if kind == "zero":
        write_run(log, scale=0.0)
    elif kind == "stretch":
        write_run(log, zero_from_to=(3.0, 6.0))
    elif kind == "million":
        write_run(log, scale=1e6)
    else:
        write_run(log, qd_at=2.0)
    refused(identify(log, out=tmp_path / "fit.toml"), "run.jsonl", *needles)
    assert not (tmp_path / "fit.toml").exists()


def test_a_braking_servos_current_is_a_reading(tmp_path):
    """Beyond twice the stall current while it turns fast: full reverse PWM against the
    back-EMF draws up to the stall current × (1 + |ω|/ω₀), as a real servo does."""
    status, err = identify(write_run(tmp_path / "run.jsonl", brake_at=2.0),
                           out=tmp_path / "fit.toml")
    assert status == 0 and "current reads" not in err, err


def test_a_header_no_run_has_is_refused(tmp_path):
    log = write_run(tmp_path / "run.jsonl")
    text = log.read_text()
    for bad, worse, needle in (("-9.8]", "-1e300]", "environment.gravity_m_s2"),  # was inf %
                               ('"rate_hz":200.0', '"rate_hz":-200.0', "rate_hz")):
        assert text.count(bad) == 1, bad
        log.write_text(text.replace(bad, worse))
        refused(identify(log, out=tmp_path / "fit.toml"), needle)


def test_a_payload_the_log_does_not_record_is_a_warning_with_the_figures(tmp_path):
    log = write_run(tmp_path / "run.jsonl", env="B", logged_env="C")  # says 1 kg at the tip
    status, err = identify(log, out=tmp_path / "fit.toml")
    assert status == 0, err
    assert "explains the logged current poorly" in err and "payload" in err, err


def test_logs_that_must_not_be_mixed_are_refused(tmp_path):
    a = write_run(tmp_path / "a.jsonl")
    out = tmp_path / "fit.toml"
    refused(identify(a, a, out=out), "the same run as")  # was √10 smaller standard errors
    copy = tmp_path / "copy.jsonl"
    copy.write_bytes(a.read_bytes())
    refused(identify(a, copy, out=out), "copy.jsonl", "the same run as")
    other = write_run(tmp_path / "other.jsonl", arm_name="another-arm", start=2000.0)
    refused(identify(a, other, out=out), "other.jsonl", "'another-arm'", "one arm")
    renamed = write_run(tmp_path / "ab.jsonl", joints=("A", "B"), start=3000.0)
    refused(identify(renamed, out=out), "ab.jsonl", "A, B", "J1, J2")
    assert not out.exists()
    assert math.isfinite(a.stat().st_size)


def test_an_empty_log_is_named_as_one_not_as_another_arms(tmp_path):
    log = tmp_path / "empty.jsonl"
    log.write_bytes(b"")  # was "its joints are none … (a log of another arm?)"
    refused(identify(log, out=tmp_path / "fit.toml"), "empty.jsonl", "0 bytes", "nothing to fit")


def replay_csv(log: Path, out: Path) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main(["replay", str(log), "--arm", "servo-arm", "--csv", str(out)])
    return status, err.getvalue()


def test_replay_names_an_infinite_current_and_its_file(tmp_path):
    log = write_run(tmp_path / "run.jsonl")
    lines = log.read_text().splitlines()
    record = json.loads(lines[400])
    record["cur"][0] = math.inf
    lines[400] = json.dumps(record)
    log.write_text("\n".join(lines) + "\n")
    status, err = replay_csv(log, tmp_path / "est.csv")
    assert status == 0, err
    assert "run.jsonl: J1's current reads inf A at t = " in err, err  # was "angles hold inf"
    assert "angles" not in err


def test_replay_of_a_log_being_written_warns_it_is_truncated(tmp_path):
    log = write_run(tmp_path / "run.jsonl")
    text = log.read_text()
    cut = text[:len(text) * 2 // 3]  # mid-motion, mid-line: as a live run is still writing it
    log.write_text(cut[:cut.rindex("\n") + 20])
    status, err = replay_csv(log, tmp_path / "est.csv")
    assert status == 0, err
    assert "warning: " in err and "is truncated" in err, err
    assert "nan %" not in err, err  # was "servo nan %" with no word on why
