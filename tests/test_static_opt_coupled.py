"""Static optimisation with muscles crossing several joints (docs/method.md §14 "Coupled
muscles", myoarm.host.muscles.static_opt_coupled): exact torque balance where feasible, the
optimum of Σ a² (checked against scipy's SLSQP on the same muscle model), the least-violation
answer flagged where infeasible (checked against scipy's bounded least squares), streaming ==
batch, the thesis estimator's refusal, and the general kernels equal to the planar ones."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from myoarm.bench.coupled_arm import coupled_arm
from myoarm.bench.estimator import COUPLED_ARM, COUPLED_SWEEP
from myoarm.host.config import load_arm, load_environment
from myoarm.host.errors import InputError
from myoarm.host.model.arm import Environment
from myoarm.host.muscles.curves import FV_HILL
from myoarm.host.muscles.equilibrium import passive_equilibrium
from myoarm.host.muscles.estimator import EstimatorOptions, StreamingEstimator, estimate
from myoarm.host.muscles.flags import MuscleFlag
from myoarm.host.muscles.general import agonist_note, needs_general, pack_general
from myoarm.host.muscles.paths import muscle_lengths_and_arms
from myoarm.host.muscles.static_opt import activation_for, max_force

SO = EstimatorOptions(estimator="static-opt")
INFEASIBLE = int(MuscleFlag.INFEASIBLE)
SATURATED = int(MuscleFlag.SATURATED)


@pytest.fixture(scope="module")
def arm():
    return coupled_arm()


def motion(n=400, seconds=1.0):
    """A reach the made-up arm can hold against gravity (beyond ~70° shoulder elevation with
    the elbow bent its biceps are too short to: infeasible, as scipy's bounded least squares
    agrees)."""
    t = np.linspace(0.0, seconds, n)
    s = 0.5 * (1 - np.cos(np.pi * t / seconds))
    q = np.stack([np.radians(-20 + 80 * s), np.radians(10 + 100 * s)], axis=1)
    qd = np.gradient(q, t, axis=0)
    qdd = np.gradient(qd, t, axis=0)
    return t, q, qd, qdd


def random_samples(rng, arm, n):
    q = rng.uniform(arm.lower, arm.upper, (n, arm.dof))
    return q, rng.normal(0, 1.0, (n, arm.dof)), rng.normal(0, 5.0, (n, arm.dof))


def balance_error(arm, states):
    _, arms = muscle_lengths_and_arms(arm, states.q)
    made = np.einsum("nmj,nm->nj", arms, states.tendon_force)
    return np.abs(made - states.tau)


def test_torques_balance_exactly_where_feasible(arm):
    env = load_environment("B")
    s = estimate(arm, env, *motion(), options=SO)
    ok = ~(s.flags & INFEASIBLE).astype(bool).any(axis=1)
    assert ok.mean() > 0.9
    assert balance_error(arm, s)[ok].max() <= 1e-9
    # the two-joint muscles are used at both joints: the solution is coupled
    biclong = arm.muscle_names.index("BIClong")
    assert (s.activation[ok, biclong] > 0.01).any()
    assert np.all((s.activation[ok] >= 0) & (s.activation[ok] <= 1))


def _cost_problem(arm, env, q, qd, qdd):
    """The sample's problem written out for scipy: forces in F0, their bounds, A, τ."""
    s = estimate(arm, env, np.array([0.0]), q[None], qd[None], qdd[None], options=SO)
    lengths, arms = muscle_lengths_and_arms(arm, q[None])
    p = pack_general(arm).mp
    f0 = np.array([m.max_isometric_force for m in arm.muscles])
    lo, hi = [], []
    for k, m in enumerate(arm.muscles):
        _, _, _, f, _ = passive_equilibrium(lengths[0, k], m.optimal_fiber_length,
                                            m.tendon_slack_length, m.fiber_height)
        lo.append(f)
        hi.append(max(f, max_force(f, lengths[0, k], p[k], 0.0, FV_HILL)))
    a_mat = arms[0].T * f0
    act = [lambda x, k=k: activation_for(x, lengths[0, k], p[k], 0.0, FV_HILL)
           for k in range(len(f0))]
    return s, np.array(lo), np.array(hi), a_mat, s.tau[0], act, f0


def _sweep_samples(n: int, every: int):
    """Every `every`-th sample of `myoarm bench estimator`'s coupled sweep (bench/estimator.py)."""
    t = np.arange(0, n, every) * 1e-3
    q, qd, qdd = (np.empty((t.size, 2)) for _ in range(3))
    for j, (centre, amp, hz) in enumerate(COUPLED_SWEEP):
        w = 2.0 * np.pi * hz
        q[:, j] = np.radians(centre + amp * np.sin(w * t))
        qd[:, j] = np.radians(amp * w * np.cos(w * t))
        qdd[:, j] = np.radians(-amp * w * w * np.sin(w * t))
    return q, qd, qdd


@pytest.mark.parametrize("case", ["made-up arm", "arm26 bench sweep"])
def test_optimum_against_slsqp(arm, case):
    env = load_environment("B")
    if case == "made-up arm":
        model, samples = arm, random_samples(np.random.default_rng(26), arm, 6)
    else:  # two- and one-joint muscles, two of them alike (TRIlat, TRImed)
        model, samples = load_arm(COUPLED_ARM), _sweep_samples(20_000, 2_000)
    solved = 0
    for q, qd, qdd in zip(*samples, strict=True):
        s, lo, hi, a_mat, tau, act, f0 = _cost_problem(model, env, q, qd, qdd)
        if s.flags[0].any():
            continue
        ours = float(np.sum(s.activation[0] ** 2))

        def cost(x, act=act):
            return sum(min(act[k](x[k]), 1.0) ** 2 for k in range(len(x)))

        def balance(x, a_mat=a_mat, tau=tau):
            return a_mat @ x - tau

        best = math.inf
        for start in (s.tendon_force[0] / f0, 0.5 * (lo + hi)):
            res = minimize(cost, start, method="SLSQP", bounds=list(zip(lo, hi, strict=True)),
                           constraints=[{"type": "eq", "fun": balance}],
                           options={"ftol": 1e-14, "maxiter": 500})
            if res.success and np.abs(a_mat @ res.x - tau).max() < 1e-7:
                best = min(best, res.fun)
        assert math.isfinite(best)
        assert ours <= best * (1 + 1e-6) + 1e-12, (ours, best)
        solved += 1
    assert solved >= 3  # most samples are feasible: the comparison is made


def test_least_violation_where_infeasible(arm):
    heavy = Environment("heavy", gravity=(0.0, 0.0, -9.8), payload_mass=25.0)
    q = np.array([math.radians(90.0), math.radians(20.0)])
    z = np.zeros(2)
    s, lo, hi, a_mat, tau, _, f0 = _cost_problem(arm, heavy, q, z, z)
    assert (s.flags[0] & INFEASIBLE).all()  # every muscle says so
    sat = (s.flags[0] & SATURATED).astype(bool)
    assert sat.any() and np.all(s.activation[0, sat] == 1.0)
    ours = np.linalg.norm(a_mat @ (s.tendon_force[0] / f0) - tau)
    ref = lsq_linear(a_mat, tau, bounds=(lo, hi), tol=1e-14)
    assert ours == pytest.approx(np.linalg.norm(a_mat @ ref.x - tau), rel=1e-6)


def test_streaming_equals_batch(arm):
    env = load_environment("C")
    t, q, qd, qdd = motion(200)
    batch = estimate(arm, env, t, q, qd, qdd, options=SO)
    stream = StreamingEstimator(arm, env, SO)
    for n in range(t.size):
        one = stream.step(t[n], q[n], qd[n], qdd[n])
        for f in dataclasses.fields(one):
            np.testing.assert_array_equal(getattr(one, f.name), getattr(batch, f.name)[n],
                                          err_msg=f.name)


def test_thesis_estimator_refuses_a_coupled_arm_in_one_line(arm):
    with pytest.raises(InputError) as err:
        estimate(arm, Environment("A"), *motion(5))
    msg = str(err.value)
    assert "\n" not in msg and "TRIlong crosses shoulder, elbow" in msg
    assert "--estimator static-opt" in msg
    with pytest.raises(InputError):
        StreamingEstimator(arm, Environment("A"))


def _general_servo_arm():
    """The servo arm with one link's inertia as a tensor (the same numbers): not planar by its
    keys, so the general kernels run on it. At the thesis's strength: nothing saturates in C."""
    arm = load_arm("servo-arm-thesis")
    lk = arm.links[2]
    it = lk.inertia_transverse
    tensor = (it, it, lk.inertia_axial, 0.0, 0.0, 0.0)
    links = list(arm.links)
    links[2] = dataclasses.replace(lk, body_com_xyz=(0.0, 0.0, lk.com),
                                   body_inertia_tensor=tensor)
    return arm, dataclasses.replace(arm, links=tuple(links))


@pytest.mark.parametrize("estimator", ["thesis", "static-opt"])
def test_general_kernels_equal_the_planar_ones(estimator):
    planar, general = _general_servo_arm()
    assert not needs_general(planar) and needs_general(general)
    env = load_environment("C")
    t, _, _, _ = motion(300)
    s = 0.5 * (1 - np.cos(np.pi * t))
    q = np.stack([np.radians(-60 + 120 * s), np.radians(10 + 120 * s)], axis=1)
    qd = np.gradient(q, t, axis=0)
    qdd = np.gradient(qd, t, axis=0)
    opts = EstimatorOptions(estimator=estimator)
    a = estimate(planar, env, t, q, qd, qdd, options=opts)
    b = estimate(general, env, t, q, qd, qdd, options=opts)
    np.testing.assert_allclose(b.tau, a.tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(b.flags, a.flags)
    np.testing.assert_allclose(b.activation, a.activation, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b.tendon_force, a.tendon_force, rtol=1e-7, atol=1e-6)


def test_agonist_note_names_crowded_joints():
    arm = load_arm("servo-arm")
    assert agonist_note(arm) is None
    extra = dataclasses.replace(arm.muscles[1], name="M1b")
    crowded = dataclasses.replace(arm, muscles=arm.muscles + (extra,))
    note = agonist_note(crowded)
    assert note is not None and "J1" in note and "largest moment arm" in note
    assert "\n" not in note
