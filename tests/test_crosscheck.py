"""Torque cross-check: servo torque, inverse dynamics of the measured motion and the
emulator's true torque (`myoarm sim serve --truth`)."""

from __future__ import annotations

import csv
import io
import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from builders import motor_command
from sdk_retry import realtime

from myoarm.firmware_profiles import load_profile
from myoarm.host.config import DEFAULT_ARM, load_arm, load_environment, load_motion
from myoarm.host.crosscheck import (
    crosscheck_log,
    current_torque,
    read_truth,
    rms_pct,
    write_crosscheck,
)
from myoarm.host.dynamics.actuator import actuators_of
from myoarm.host.dynamics.motion import cosine_motion
from myoarm.host.dynamics.rnea import inverse_dynamics
from myoarm.host.errors import InputError
from myoarm.host.live.session import DEFAULT_LIVE_MOTION, LiveRequest, run_session
from myoarm.host.recording.log import LogWriter
from myoarm.host.recording.reader import read_log
from myoarm.sim.plant import Plant
from myoarm.sim.process import SimProcess
from myoarm.sim.truth import TruthRecorder, truth_columns

ARM = load_arm(DEFAULT_ARM)
ENV_B = load_environment("B")
XM, XL = load_profile("XM430-W350"), load_profile("XL430-W250")
TARGET_PCT = 5.0  # the project's target: ID torque within 5 % RMS (of peak) of the true torque


# -- servo torque, RMS ------------------------------------------------------------------------


def test_current_torque_uses_torque_per_amp_or_stall_torque():
    # XM430-W350: current in A × stall/stall current (4.1 N·m / 2.3 A); XL430-W250 logs Present
    # Load as a fraction of stall: × 1.4 N·m
    cur = np.array([[1.0, 0.5], [-0.25, -1.0], [np.nan, 0.0]])
    tau = current_torque([XM, XL], cur)
    assert tau[0] == pytest.approx([4.1 / 2.3, 0.7])
    assert tau[1] == pytest.approx([-0.25 * 4.1 / 2.3, -1.4])
    assert np.isnan(tau[2, 0]) and tau[2, 1] == 0.0
    with pytest.raises(InputError, match="3 joints but 2"):
        current_torque([XM, XL], np.zeros((4, 3)))


def test_rms_pct_at_known_values():
    a = np.array([1.0, 2.0, -2.0, 0.0, np.nan])
    b = np.array([1.0, 1.0, -1.0, 1.0, 5.0])  # differences 0, 1, -1, -1 (the NaN is skipped)
    ref = np.array([0.5, 4.0, -3.0, 0.0, 9.0])
    rms, peak, pct = rms_pct(a, b, ref)
    assert rms == pytest.approx(math.sqrt(3 / 4))
    assert peak == 4.0
    assert pct == pytest.approx(100 * math.sqrt(3 / 4) / 4.0)
    assert all(math.isnan(x) for x in rms_pct([np.nan], [1.0], [1.0]))


# -- truth files ------------------------------------------------------------------------------


def write_truth(path, t_host, q, tau_arm, tau_motor=None):
    cols = truth_columns(ARM.joint_names)
    n = len(t_host)
    tau_motor = tau_arm if tau_motor is None else tau_motor
    data = np.column_stack([t_host, t_host - t_host[0], q, np.zeros((n, 4)), tau_motor,
                            tau_arm, np.zeros((n, 2))])  # off the stops
    with open(path, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for row in data:
            fh.write(",".join(f"{x:.9f}" for x in row) + "\n")


def test_read_truth_names_the_file_and_the_bad_column(tmp_path):
    good = tmp_path / "truth.csv"
    t = 100.0 + np.arange(5) * 1e-3
    write_truth(good, t, np.zeros((5, 2)), np.ones((5, 2)))
    truth = read_truth(good, ARM)
    assert truth.tau_arm.shape == (5, 2) and truth.t_host[0] == pytest.approx(100.0)
    assert truth.at(np.array([99.0, 100.0015]))[1] == pytest.approx([1.0, 1.0])
    assert np.isnan(truth.at(np.array([99.0]))).all()  # outside the file: no value
    lines = good.read_text().splitlines()
    no_col = tmp_path / "no_col.csv"
    no_col.write_text("\n".join([lines[0].replace("tau_arm_J2", "tau_armJ2"), *lines[1:]])
                      + "\n")
    with pytest.raises(InputError, match=r"no_col\.csv.*'tau_arm_J2'"):
        read_truth(no_col, ARM)
    bad_num = tmp_path / "bad_num.csv"
    row = lines[2].split(",")
    row[2] = "oops"  # q_J1
    bad_num.write_text("\n".join([lines[0], lines[1], ",".join(row), lines[3]]) + "\n")
    with pytest.raises(InputError, match=r"bad_num\.csv: line 3, column 'q_J1'"):
        read_truth(bad_num, ARM)
    short = tmp_path / "short.csv"
    short.write_text("\n".join([lines[0], lines[1], lines[2][:9], lines[3]]) + "\n")
    with pytest.raises(InputError, match=r"short\.csv: line 3 has 1 fields, the header 14"):
        read_truth(short, ARM)
    with pytest.raises(InputError, match=r"missing\.csv"):
        read_truth(tmp_path / "missing.csv", ARM)
    # an emulator killed mid-write leaves a last line without its newline: dropped
    cut = tmp_path / "cut.csv"
    cut.write_text(good.read_text()[:-7])
    assert len(read_truth(cut, ARM).t_host) == 4


command = motor_command


def test_truth_rows_are_the_inverse_dynamics_of_the_true_motion(tmp_path):
    plant = Plant(ARM, ENV_B, [(XM, 0), (XM, 1)], q0=[0.3, 1.0])
    rec = TruthRecorder(tmp_path / "truth.csv", plant, ARM.joint_names)
    # both servos swing towards new goals: fast motion, gravity, friction, armature
    goals = [command(goal_position=2048 + 600), command(goal_position=2048 + 200)]
    t0 = 1000.0
    for _ in range(600):
        plant.step(goals)
        rec.record(t0)
    rec.close()
    a = np.loadtxt(tmp_path / "truth.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "truth.csv").read_text().splitlines()[0].split(",")
    assert header == truth_columns(ARM.joint_names) and a.shape == (600, 14)
    t_host, t_sim, q, qd, qdd, tau_arm = a[:, 0], a[:, 1], a[:, 2:4], a[:, 4:6], a[:, 6:8], \
        a[:, 10:12]
    assert t_host - t_sim == pytest.approx(np.full(600, t0))
    assert np.abs(qd).max() > 1.0  # it really moved
    # q̈ is the acceleration of the motion: central differences of q̇ agree (where the PWM, held
    # over each step, changes little from one step to the next)
    fd = (qd[2:] - qd[:-2]) / (2 * plant.dt)
    assert np.sqrt(np.mean((fd - qdd[1:-1]) ** 2)) < 0.05 * np.abs(qdd).max()
    # τ_arm = M(q) q̈ + h(q, q̇) of that motion, to the file's 9 digits
    tau = inverse_dynamics(ARM, ENV_B, q, qd, qdd)
    assert np.abs(tau - tau_arm).max() < 1e-6 * max(1.0, np.abs(tau).max())


def test_a_joint_held_on_its_stop_has_no_acceleration(tmp_path):
    # torque off in gravity: J1 falls onto its lower stop and stays there while J2 swings on;
    # J1's q̈ is 0 and τ_arm is still the inverse dynamics of the true (held) motion — its J1
    # part then holds the stop's reaction, not what the (limp) servo delivers
    plant = Plant(ARM, ENV_B, [(XM, 0), (XM, 1)], q0=[ARM.lower[0] + 0.05, 1.0])
    rec = TruthRecorder(tmp_path / "truth.csv", plant, ARM.joint_names)
    off = [command(torque_enabled=False)] * 2
    for _ in range(4000):
        plant.step(off)
        rec.record(0.0)
    rec.close()
    a = np.loadtxt(tmp_path / "truth.csv", delimiter=",", skiprows=1)[-1000:]
    q, qd, qdd, tau_arm = a[:, 2:4], a[:, 4:6], a[:, 6:8], a[:, 10:12]
    assert np.allclose(q[:, 0], ARM.stop_lower[0], atol=1e-8), "J1 did not come to rest on its stop"
    assert np.abs(qd[:, 0]).max() < 0.01 and np.all(qdd[:, 0] == 0.0)
    tau = inverse_dynamics(ARM, ENV_B, q, qd, qdd)
    assert np.abs(tau - tau_arm).max() < 1e-6
    assert np.abs(tau_arm[:, 0]).min() > 0.1  # the stop carries the arm's weight


# real time against the emulator child: a machine stall between its last physics step and the
# state request freezes the simulated world (by design), which moves the host time of that
# instant before the request; like the other real-time tests it is run again before it counts
@realtime
@pytest.mark.parametrize("stop", ["SIGTERM", "SIGINT", "SIGHUP", "quit"])
def test_sim_serve_truth_is_written_while_serving_and_completed_on_exit(tmp_path, stop):
    path = tmp_path / "truth.csv"
    sim = SimProcess(["--truth", str(path), "--seed", "1"])
    try:
        time.sleep(1.0)
        asked = time.monotonic()
        state = sim.state()
        answered = time.monotonic()
        mid = path.read_text().splitlines()
        assert len(mid) > 1 and mid[0].startswith("t_host,t_sim,q_J1,q_J2,")
        # written while serving: at most ~0.5 s behind the emulator
        assert float(mid[-1].split(",")[1]) > state["t"] - 0.5
        time.sleep(0.3)
        last = sim.state()["t"]
        if stop == "quit":
            assert sim.command("quit")["ok"]
        else:
            sim._proc.send_signal(getattr(signal, stop))
        assert sim._proc.wait(10) == 0
    finally:
        sim.close()
    truth = read_truth(path, ARM)
    assert path.read_text().endswith("\n")
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    assert rows[-1, 1] >= last - 1e-6  # the rows up to the exit are there (CSV rounding)
    # t_host is the host's monotonic clock of that simulated instant: the state answered
    # between `asked` and `answered` (the physics catches up to the clock first, to a step)
    k = int(np.argmin(np.abs(rows[:, 1] - state["t"])))
    assert rows[k, 1] == pytest.approx(state["t"], abs=1e-6)
    assert asked - 2e-3 <= rows[k, 0] <= answered + 2e-3
    assert np.all(np.diff(truth.t_host) > 0)


def test_sim_serve_truth_to_an_unwritable_path_exits_2(tmp_path):
    run = subprocess.run([sys.executable, "-m", "myoarm.host.cli.main", "sim", "serve", "--truth",
                          str(tmp_path / "no" / "such" / "dir.csv")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "--truth" in run.stderr and "dir.csv" in run.stderr


# -- the cross-check on a synthetic log: the pipeline and the alignment -------------------------


def synthetic_log(tmp_path, start, lag_s=0.0):
    """The servo-demo motion sampled exactly at 200 Hz, current = (τ_ID + the servos' rotor
    inertia and friction) / torque_per_amp; and a
    2 kHz truth of the same motion (shifted by lag_s)."""
    motion = load_motion(DEFAULT_LIVE_MOTION, ARM)
    rate, pre, post = 200.0, 0.3, 0.3
    t = np.arange(int((pre + motion.duration + post) * rate)) / rate
    q, qd, qdd = cosine_motion(motion, t - pre)
    tau = inverse_dynamics(ARM, ENV_B, q, qd, qdd)
    act = actuators_of(ARM, [XM, XM])  # what the servos' current adds (eq. I5)
    cur = (tau + act.regressor(qd, qdd) @ act.vector()) / act.factor
    meta = {"joints": list(ARM.joint_names), "rate_hz": rate, "start_monotonic": start,
            "servos": {"servos": [{"joint": j, "servo_id": k + 1, "model_name": "XM430-W350",
                                   "model_number": 1020, "firmware": 48}
                                  for k, j in enumerate(ARM.joint_names)]}}
    log_path = tmp_path / "synthetic.jsonl"
    writer = LogWriter(log_path, meta)
    for k, tk in enumerate(t):
        phase = "start" if tk < pre else ("motion" if tk <= pre + motion.duration else "hold")
        writer.write_cycle({"t": float(tk), "cycle": k, "phase": phase, "cmd_q": q[k].tolist(),
                            "q": q[k].tolist(), "qd": qd[k].tolist(), "cur": cur[k].tolist(),
                            "missing": [False, False], "retries": 0, "bus_errors": {},
                            "overrun": False})
    writer.write_summary({})
    writer.close()
    t2 = np.arange(-0.1, t[-1] + 0.1, 5e-4)
    q2, qd2, qdd2 = cosine_motion(motion, t2 - pre - lag_s)
    write_truth(tmp_path / "truth.csv", start + t2, q2,
                inverse_dynamics(ARM, ENV_B, q2, qd2, qdd2))
    return read_log(log_path), read_truth(tmp_path / "truth.csv", ARM)


def test_crosscheck_of_an_exact_motion_is_close_and_aligned(tmp_path):
    log, truth = synthetic_log(tmp_path, start=5000.0)
    check = crosscheck_log(ARM, ENV_B, log, truth)
    assert check.joints == ("J1", "J2")
    # without noise only the filter's smoothing remains; the servo torque is exactly the ID
    # torque sampled, so it differs only by that smoothing too
    for j in check.joints:
        assert check.rms_true_pct[j] < 0.5
        assert check.rms_servo_pct[j] < 0.5
    # eq. 25 dwells near its ends, which lie on the joints' limits: the 1° nearest are not used
    assert check.used.sum() >= 0.7 * 3.0 * 200
    assert np.all(check.used <= check.motion)
    # a truth 20 ms off shows: the alignment is what makes the figure
    log2, late = synthetic_log(tmp_path / "late", start=5000.0, lag_s=0.02)
    assert max(crosscheck_log(ARM, ENV_B, log2, late).rms_true_pct.values()) > 1.0
    # a truth of another run (another stretch of host time) is refused, naming both files
    _, other = synthetic_log(tmp_path / "other", start=9000.0)
    with pytest.raises(InputError, match=r"other/truth\.csv.*does not cover.*synthetic\.jsonl"):
        crosscheck_log(ARM, ENV_B, log, other)


def test_samples_around_a_gap_are_not_used(tmp_path):
    log, truth = synthetic_log(tmp_path, start=10.0)
    c = log.cycles
    c.q[400, :] = np.nan  # one lost reply: bridged by the resampling, but not measured
    c.cur[400, :] = np.nan
    check = crosscheck_log(ARM, ENV_B, log, truth)
    k = int(np.argmin(np.abs(check.t - c.t[400])))
    half = check.window // 2
    assert not check.used[k - half:k + half + 1].any()
    assert check.used[k - half - 5] and check.used[k + half + 5]
    assert np.isfinite(check.tau_id[k]).all()  # the torque is there, only not counted


def test_write_crosscheck_writes_csv_png_json(tmp_path):
    import matplotlib.image as mpimg

    log, truth = synthetic_log(tmp_path, start=1.0)
    check = crosscheck_log(ARM, ENV_B, log, truth)
    paths = write_crosscheck(check, tmp_path / "out")
    assert set(paths) == {"csv", "png", "json"}
    with open(paths["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "tau_id_J1", "tau_id_J2", "tau_servo_J1", "tau_servo_J2",
                       "tau_true_J1", "tau_true_J2"]
    assert len(rows) == len(check.t) + 1
    mid = rows[len(rows) // 2]
    assert all(x != "" for x in mid) and float(mid[1]) == pytest.approx(
        check.tau_id[len(rows) // 2 - 1, 0], rel=1e-5)
    img = mpimg.imread(paths["png"])
    assert img.ndim == 3 and img.shape[0] > 400 and img.shape[1] > 600
    assert img[..., :3].std() > 0.05  # not a blank canvas
    figures = json.loads(paths["json"].read_text())
    assert figures["rms_true_pct"]["J1"] == pytest.approx(check.rms_true_pct["J1"])
    assert figures["samples_used"] == int(check.used.sum())
    # without truth: no true columns in use, the peak is the ID torque's
    no_truth = crosscheck_log(ARM, ENV_B, log)
    assert no_truth.tau_true is None and no_truth.rms_true_pct is None
    paths = write_crosscheck(no_truth, tmp_path / "out2", stem="t2")
    assert paths["png"].name == "t2.png" and paths["png"].stat().st_size > 10_000
    assert json.loads(paths["json"].read_text())["rms_true_pct"] is None


# -- the target, end to end: the real SDK, the emulator child, its truth ----------------------


@realtime
@pytest.mark.timing  # its figure needs the samples on time: missed cycles widen the filter's gaps
def test_id_torque_of_the_live_servo_demo_matches_the_true_torque(tmp_path):
    out = io.StringIO()
    truth_path = tmp_path / "truth.csv"
    outcome = run_session(LiveRequest(rate_hz=200, env="B", log=tmp_path / "live.jsonl",
                                      truth=truth_path), out=out)
    assert outcome.result.stopped_by == "completed", out.getvalue()
    log = read_log(outcome.log)
    check = crosscheck_log(ARM, ENV_B, log, read_truth(truth_path, ARM))
    write_crosscheck(check, tmp_path)
    s = check.summary()
    print(f"\ntorque cross-check at 200 Hz, env B, default noise ({s['samples_used']} of "
          f"{s['samples_motion']} motion samples used; {log.summary['missing_samples']} "
          f"missing, {log.summary['overruns']} overruns):")
    for j in check.joints:
        print(f"  {j}: peak {check.peak[j]:.3f} N·m; ID vs true {check.rms_true_pct[j]:.2f} % "
              f"({check.rms_true[j]:.4f} N·m RMS); ID vs servo current "
              f"{check.rms_servo_pct[j]:.1f} %; all motion samples: ID vs true "
              f"{s['all_motion']['rms_true_pct'][j]:.2f} %")
    # enough of the motion must count, or the figure says little
    assert s["samples_used"] >= 0.4 * s["samples_motion"], s
    for j in check.joints:
        assert check.rms_true_pct[j] <= TARGET_PCT, s
    # the servos' own torque includes gear friction, no-load current and the rotor's inertia:
    # no 5 % here, but finite wherever the motion is, and of the same order as the ID torque
    assert np.isfinite(check.tau_servo[check.used]).all()
    for j in check.joints:
        assert 0.0 < check.rms_servo_pct[j] < 200.0
