"""myoarm.host.recording.exchange: angle CSV and OpenSim .mot import, .sto export."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from myoarm.host.config import DEFAULT_ARM, DEFAULT_MOTION, load_arm, load_environment, load_motion
from myoarm.host.dynamics.motion import cosine_motion
from myoarm.host.errors import InputError
from myoarm.host.muscles.estimator import estimate
from myoarm.host.recording.exchange import (
    angles_csv_columns,
    read_angles_csv,
    read_mot,
    sto_columns,
    write_sto,
)

ARM = load_arm(DEFAULT_ARM)


def test_csv_round_trip_uneven(tmp_path):
    assert angles_csv_columns(ARM) == ["t", "q_J1", "q_J2"]
    t = np.array([0.0, 0.004, 0.0101, 0.03, 0.5])
    q = np.stack([np.sin(t), np.cos(t)], axis=1)
    p = tmp_path / "a.csv"
    rows = zip(t.tolist(), q.tolist(), strict=True)
    lines = ["t,q_J1,q_J2"] + [f"{a!r},{b!r},{c!r}" for a, (b, c) in rows]
    p.write_text("\n".join(lines) + "\n")
    t2, q2 = read_angles_csv(p, ARM)
    assert np.array_equal(t2, t) and np.array_equal(q2, q)


def test_csv_missing_values_are_nan(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("t,q_J1,q_J2\n0,0.1,0.2\n0.01,,0.3\n0.02,nan,0.4\n")
    _, q = read_angles_csv(p, ARM)
    assert np.isnan(q[1:, 0]).all() and q[0, 0] == 0.1


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,q_A,q_B\n0,1,2\n", r"line 1.*header"),
        ("t,q_J1,q_J2\n0,1,2\n0.1,x,2\n", r"line 3, column 'q_J1'.*'x' is not a number"),
        ("t,q_J1,q_J2\n0,1,2\n0.1,1,2\n0.1,1,2\n", r"line 4, column 't'.*does not increase"),
        ("t,q_J1,q_J2\n0,1,2\n0.1,1\n", r"line 3: 2 values"),
        ("", r"line 1: empty"),
    ],
)
def test_csv_bad_input(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        read_angles_csv(p, ARM)
    assert "bad.csv" in str(info.value)


MOT = """Coordinates
version=1
nRows=3
nColumns=4
inDegrees={deg}
endheader
time\tj1\tpelvis_tx\tJ2
0.0\t10\t5\t-20
0.013\t20\t5\t-30
0.02\t30\t5\t-40
"""


def test_mot_degrees_case_insensitive(tmp_path):
    p = tmp_path / "m.mot"
    p.write_text(MOT.format(deg="yes"))
    t, q = read_mot(p, ARM)
    assert np.allclose(t, [0.0, 0.013, 0.02])
    assert np.allclose(q, np.radians([[10, -20], [20, -30], [30, -40]]))


def test_mot_radians_and_spaces(tmp_path):
    p = tmp_path / "r.mot"
    p.write_text(MOT.format(deg="no").replace("\t", "   "))
    _, q = read_mot(p, ARM)
    assert q[0, 0] == 10.0 and q[2, 1] == -40.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("time J1 J2\n0 1 2\n", "endheader"),
        ("endheader\ntime J1\n0 1\n", r"line 2: no column named 'J2'"),
        ("endheader\nJ1 J2\n0 1\n", "no 'time' column"),
        ("endheader\ntime J1 J2\n0 1 2\n0.1 1 b\n", r"line 4, column 'J2'"),
        ("endheader\ntime J1 J2\n0 1 2\n-1 1 2\n", r"line 4.*does not increase"),
        ("inDegrees=maybe\nendheader\ntime J1 J2\n", "inDegrees"),
    ],
)
def test_mot_bad_input(tmp_path, text, match):
    p = tmp_path / "bad.mot"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        read_mot(p, ARM)
    assert "bad.mot" in str(info.value)


def test_sto_header_and_columns_exact(tmp_path):
    n, nm, dof = 3, len(ARM.muscle_names), ARM.dof
    rng = np.random.default_rng(0)
    states = SimpleNamespace(
        t=np.array([0.0, 0.005, 0.01]),
        q=rng.uniform(-1, 1, (n, dof)), qd=rng.uniform(-1, 1, (n, dof)),
        activation=rng.uniform(0, 1, (n, nm)),
        fiber_length=rng.uniform(0.05, 0.1, (n, nm)),
    )
    states.activation[1, 2] = np.nan
    p = write_sto(tmp_path / "s.sto", ARM, states, missing="nan")
    lines = p.read_text().splitlines()
    cols = (["time"] + [f"/jointset/J{j}/J{j}/{v}" for j in (1, 2) for v in ("value", "speed")]
            + [f"/forceset/M{i}/{f}" for i in range(nm) for f in ("activation", "fiber_length")])
    assert sto_columns(ARM) == cols
    assert lines[:7] == ["myoarm_states", "version=1", f"nRows={n}",
                         f"nColumns={len(cols)}", "inDegrees=no", "rowsLeftOut=0", "endheader"]
    assert lines[7].split("\t") == cols
    assert "NaN" in lines[9] and "nan" not in lines[9]  # what opensim.TimeSeriesTable reads
    data = np.array([[float(v) for v in ln.split("\t")] for ln in lines[8:]])
    assert data.shape == (n, len(cols))
    assert np.array_equal(data[:, 0], states.t)
    assert np.array_equal(data[:, 1:5:2], states.q) and np.array_equal(data[:, 2:5:2], states.qd)
    assert np.array_equal(data[:, 5::2], states.activation, equal_nan=True)
    assert np.array_equal(data[:, 6::2], states.fiber_length)
    assert not list(tmp_path.glob(".myoarm-tmp-*"))
    # by default a row with a missing value is left out (opensim.Storage reads no NaN)
    dropped = write_sto(tmp_path / "d.sto", ARM, states).read_text().splitlines()
    assert "nRows=2" in dropped and "rowsLeftOut=1" in dropped
    assert "NaN" not in "".join(dropped) and len(dropped) == 8 + 2
    with pytest.raises(ValueError, match="missing"):
        write_sto(tmp_path / "x.sto", ARM, states, missing="zero")


def test_sto_rejects_wrong_shape(tmp_path):
    states = SimpleNamespace(t=np.zeros(2), q=np.zeros((2, 2)), qd=np.zeros((2, 2)),
                             activation=np.zeros((2, 1)), fiber_length=np.zeros((2, 1)))
    with pytest.raises(ValueError, match="activation"):
        write_sto(tmp_path / "x.sto", ARM, states)
    assert not (tmp_path / "x.sto").exists()


def test_sto_from_estimate(tmp_path):
    """Real MuscleStates from the estimator on the default motion, written and read back."""
    motion = load_motion(DEFAULT_MOTION, ARM)
    t = np.linspace(0.0, motion.duration, 21)
    states = estimate(ARM, load_environment("B"), t, *cosine_motion(motion, t))
    p = write_sto(tmp_path / "e.sto", ARM, states, missing="nan")
    lines = p.read_text().splitlines()
    assert lines[2] == "nRows=21" and lines[3] == f"nColumns={5 + 2 * len(ARM.muscle_names)}"
    data = np.array([[float(v) for v in ln.split("\t")] for ln in lines[8:]])
    assert np.array_equal(data[:, 0], t)
    assert np.array_equal(data[:, 1:5:2], states.q)
    assert np.array_equal(data[:, 5::2], states.activation, equal_nan=True)
    assert np.array_equal(data[:, 6::2], states.fiber_length, equal_nan=True)
