"""OpenSim's arm26 as an arm of ours (docs/method.md §20–21): `myoarm import osim` makes the
shipped configs/arm/arm26.toml again; its drawn path points and joints are OpenSim's; its
moment arms equal OpenSim's over a grid of both coordinates; `replay
arm26_InverseKinematics.mot --estimator opensim-so` gives OpenSim 4.6's inverse dynamics and the
solution of OpenSim's StaticOptimization problem at the CSV's own samples."""

from __future__ import annotations

import csv
from importlib import resources

import numpy as np
import pytest
from arm26_osim import COORDINATES, MOT, MUSCLES, OSIM, load, osim
from scipy.optimize import minimize

from myoarm.host.cli.main import main
from myoarm.host.config import load_arm
from myoarm.host.dynamics.kinematics import link_frames
from myoarm.host.muscles.opensim_so import pack_so, so_sample
from myoarm.host.muscles.paths import muscle_lengths_and_arms

G = 9.8  # environment B
SHIPPED = resources.files("myoarm.configs.arm") / "arm26.toml"
IMPORT_ARGS = ["--min-activation", "0.01", "--range", "r_shoulder_elev=-60:50",
               "--fit-tolerance", "2e-3"]
# The fits' largest moment-arm errors on the importer's check grid (the shipped file's header):
# a polynomial cannot follow the corners where a path starts to wrap round a surface, a spline
# can (TRIlat, TRImed, BRA); no continuous path follows OpenSim's own jumps in TRIlong's and
# BIClong's length and moment arm at one shoulder angle (docs/method.md §20).
FIT_ARM_ERROR = {"TRIlong": 3.37e-4, "TRIlat": 2.93e-5, "TRImed": 2.93e-5, "BIClong": 7.45e-4,
                 "BICshort": 9.16e-5, "BRA": 4.65e-5}
WITHIN_TARGET = ("TRIlat", "TRImed", "BICshort", "BRA")  # 1e-4 m in both, on any grid


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm26") / "arm26.csv"
    assert main(["replay", str(MOT), "--arm", "arm26", "--env", "B", "--estimator",
                 "opensim-so", "--csv", str(out)]) == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def opensim_arm26():
    """arm26 in OpenSim with environment B's gravity; the muscles apply no force (inverse
    dynamics is of the skeleton; static optimisation takes their forces from the problem)."""
    model, state = load(gravity=G)
    for name in MUSCLES:
        model.getMuscles().get(name).setAppliesForce(state, False)
    return model, state


def _set(model, state, q, qd):
    for name, v, w in zip(COORDINATES, q, qd, strict=True):
        c = model.getCoordinateSet().get(name)
        c.setValue(state, float(v), False)
        c.setSpeedValue(state, float(w))
    model.realizeVelocity(state)


def _columns(replayed, prefix):
    return np.stack([replayed[f"{prefix}_{c}"] for c in COORDINATES], axis=1)


@pytest.mark.slow  # a whole run, fit or import end to end: `make test`, not the unit tier
def test_the_shipped_arm_is_what_import_osim_makes(tmp_path):
    out = tmp_path / "arm26.toml"
    assert main(["import", "osim", str(OSIM), *IMPORT_ARGS, "--out", str(out)]) == 0
    assert out.read_text() == SHIPPED.read_text()


def test_moment_arms_equal_opensims_over_a_grid(opensim_arm26):
    model, state = opensim_arm26
    arm = load_arm("arm26")
    grid = [np.linspace(arm.lower[j], arm.upper[j], 23) for j in range(2)]
    q = np.array([(a, b) for a in grid[0] for b in grid[1]])
    _, ours = muscle_lengths_and_arms(arm, q)
    theirs = np.empty_like(ours)
    for n, qn in enumerate(q):
        _set(model, state, qn, (0.0, 0.0))
        for k, name in enumerate(arm.muscle_names):
            for j, c in enumerate(COORDINATES):
                theirs[n, k, j] = model.getMuscles().get(name).computeMomentArm(
                    state, model.getCoordinateSet().get(c))
    err = dict(zip(arm.muscle_names, np.abs(ours - theirs).max(axis=(0, 2)), strict=True))
    for name, bound in FIT_ARM_ERROR.items():  # this grid is not the fit's: a little above
        assert err[name] <= max(1e-4, 1.1 * bound), (name, err[name])
    assert all(err[name] <= 1e-4 for name in WITHIN_TARGET), err


def test_drawn_path_points_and_joints_are_opensims_at_any_pose(opensim_arm26):
    """link_frames (docs/method.md §4, "Arms in 3-D") carries every path point and joint of
    the shipped arm to where OpenSim has it in ground, also away from q = 0."""
    model, state = opensim_arm26
    arm = load_arm("arm26")
    r = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # docs/formats.md
    for q in ((0.0, 0.0), (-0.8, 0.3), (0.6, 2.0)):
        _set(model, state, q, (0.0, 0.0))
        rot, origin = link_frames(arm, np.array([q]))
        elbow = model.getBodySet().get("r_ulna_radius_hand").getPositionInGround(state)
        np.testing.assert_allclose(origin[0, 2], r @ [elbow.get(i) for i in range(3)],
                                   atol=1e-12)
        for m in arm.muscles:
            points = osim.GeometryPath.safeDownCast(
                model.getMuscles().get(m.name).getPath()).getPathPointSet()
            assert points.getSize() == len(m.points), m.name
            for k, p in enumerate(m.points):
                loc = points.get(k).getLocationInGround(state)
                ours = origin[0, p.link] + rot[0, p.link] @ np.array(p.position)
                np.testing.assert_allclose(ours, r @ [loc.get(i) for i in range(3)],
                                           atol=1e-12, err_msg=f"{m.name} point {k} at {q}")


def test_inverse_dynamics_within_one_percent_of_peak(replayed, opensim_arm26):
    model, state = opensim_arm26
    q, qd, qdd = (_columns(replayed, p) for p in ("q", "qd", "qdd"))
    solver = osim.InverseDynamicsSolver(model)
    theirs = np.empty_like(q)
    for n in range(len(q)):
        _set(model, state, q[n], qd[n])
        theirs[n] = np.array(solver.solve(state, osim.Vector.createFromMat(qdd[n])).to_numpy())
    ours = _columns(replayed, "tau")
    peak = np.abs(theirs).max(axis=0)
    assert np.all(np.abs(ours - theirs).max(axis=0) <= 0.01 * peak), \
        np.abs(ours - theirs).max(axis=0) / peak


def _opensim_so(model, state, tau):
    """OpenSim's StaticOptimization problem at this state: a_i F_i with F_i its
    calcInextensibleTendonActiveFiberForce(a = 1), OpenSim's moment arms, min Σa² s.t. the
    torques, a within [min_control, max_control]."""
    muscles = [model.getMuscles().get(n) for n in MUSCLES]
    coords = [model.getCoordinateSet().get(c) for c in COORDINATES]
    force = np.array([m.calcInextensibleTendonActiveFiberForce(state, 1.0) for m in muscles])
    arms = np.array([[m.computeMomentArm(state, c) for c in coords] for m in muscles])
    b = (arms * force[:, None]).T
    bounds = [(m.getMinControl(), m.getMaxControl()) for m in muscles]
    res = minimize(lambda a: a @ a, np.full(len(muscles), 0.05), jac=lambda a: 2 * a,
                   method="SLSQP", bounds=bounds,
                   constraints={"type": "eq", "fun": lambda a: b @ a - tau, "jac": lambda a: b},
                   options={"ftol": 1e-15, "maxiter": 1000})
    assert res.success, res.message
    return res.x


def test_our_problem_on_opensims_geometry_is_opensims(replayed, opensim_arm26):
    """eq. O1–O2 alone: fed OpenSim's lengths and moment arms at the CSV's samples, our
    kernels give the solution of OpenSim's problem (far within OpenSim's 2e-3)."""
    model, state = opensim_arm26
    p = pack_so(load_arm("arm26"))
    q, qd, tau = (_columns(replayed, c) for c in ("q", "qd", "tau"))
    coords = [model.getCoordinateSet().get(c) for c in COORDINATES]
    worst = 0.0
    for n in range(len(q)):
        _set(model, state, q[n], qd[n])
        muscles = [model.getMuscles().get(m) for m in MUSCLES]
        lmt = np.array([m.getLength(state) for m in muscles])
        arms = np.array([[m.computeMomentArm(state, c) for c in coords] for m in muscles])
        a, force, lm, cos_a, v = (np.empty(len(MUSCLES)) for _ in range(5))
        assert so_sample(lmt, arms, qd[n].copy(), tau[n].copy(), p, a, force, lm, cos_a, v)
        np.testing.assert_allclose(
            force, [m.calcInextensibleTendonActiveFiberForce(state, 1.0) for m in muscles],
            rtol=2e-6)
        worst = max(worst, np.abs(a - _opensim_so(model, state, tau[n])).max())
    assert worst <= 2e-5


def test_activations_near_opensims_static_optimisation(replayed, opensim_arm26):
    """The replay end to end, our fitted paths included: within 2e-3 (OpenSim's own
    tolerance); 1.3e-3 seen (BIClong), TRIlat 1.1e-3 since its spline follows the elbow's wrap
    corner (2.09e-3 with its degree-12 polynomial, moment arm off by 3e-4 m)."""
    model, state = opensim_arm26
    q, qd, tau = (_columns(replayed, p) for p in ("q", "qd", "tau"))
    ours = np.stack([replayed[f"a_{m}"] for m in MUSCLES], axis=1)
    theirs = np.empty_like(ours)
    for n in range(len(q)):
        _set(model, state, q[n], qd[n])
        theirs[n] = _opensim_so(model, state, tau[n])
    err = dict(zip(MUSCLES, np.abs(ours - theirs).max(axis=0), strict=True))
    assert max(err.values()) <= 2e-3, err
    assert ours.max() > 0.1  # the motion does load the arm
    assert np.all(replayed["flags_BRA"] == 0)
