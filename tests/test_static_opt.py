"""The static-optimisation estimator (docs/method.md §14): least Σ a² against an independent
optimiser (scipy's SLSQP), torque balance, the thesis estimator where one muscle pulls each way,
streaming = batch, and the least-violation answer where no activation makes the torque."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from myoarm.bench.estimator import with_synergist
from myoarm.host.config import load_arm, load_environment, load_motion
from myoarm.host.dynamics.motion import cosine_motion, sample_times
from myoarm.host.model.arm import Environment
from myoarm.host.muscles import kernel
from myoarm.host.muscles.estimator import (
    EstimatorModel,
    EstimatorOptions,
    StreamingEstimator,
    estimate,
)
from myoarm.host.muscles.fitting import fit_muscle
from myoarm.host.muscles.flags import MuscleFlag
from myoarm.host.muscles.static_opt import activation_for, activation_slope

SO = EstimatorOptions(estimator="static-opt")
SERVO = load_arm("servo-arm-thesis")  # thesis strength: nothing saturates in C


def synergist_arm():
    """The servo arm with a second J1 extensor (fitted like the others): M1 and M1b share."""
    twin = with_synergist(SERVO)
    f = fit_muscle(twin, twin.muscles[-1])
    m = dataclasses.replace(twin.muscles[-1], optimal_fiber_length=f.optimal_fiber_length,
                            tendon_slack_length=f.tendon_slack_length)
    return dataclasses.replace(twin, muscles=(*twin.muscles[:-1], m))


TWIN = synergist_arm()


def servo_demo(arm, rate=200.0):
    motion = load_motion("servo-demo", arm)
    t = sample_times(motion.duration, rate)
    return (t, *cosine_motion(motion, t))


def joint_torque_error(arm, states):
    err = 0.0
    for j, joint in enumerate(arm.moving):
        on = [k for k, m in enumerate(arm.muscles) if m.joint == joint]
        clean = (states.flags[:, on] == 0).all(axis=1)
        made = (states.tendon_force[:, on] * states.moment_arm[:, on]).sum(axis=1)
        err = max(err, float(np.max(np.abs(made - states.tau[:, j])[clean], initial=0.0)))
    return err


@pytest.mark.parametrize("env", ["A", "B", "C"])
def test_one_muscle_each_way_gives_the_thesis_estimate(env):
    samples = servo_demo(SERVO)
    thesis = estimate(SERVO, load_environment(env), *samples)
    so = estimate(SERVO, load_environment(env), *samples, options=SO)
    np.testing.assert_array_equal(so.flags, thesis.flags)
    np.testing.assert_array_equal(so.activation, thesis.activation)
    np.testing.assert_array_equal(so.tendon_force, thesis.tendon_force)
    assert joint_torque_error(SERVO, so) < 1e-9


@pytest.mark.parametrize("env", ["A", "B", "C"])
def test_synergists_share_and_never_cost_more_than_the_thesis(env):
    samples = servo_demo(TWIN)
    thesis = estimate(TWIN, load_environment(env), *samples)
    so = estimate(TWIN, load_environment(env), *samples, options=SO)
    assert joint_torque_error(TWIN, so) < 1e-9
    both = ((thesis.flags == 0) & (so.flags == 0)).all(axis=1)
    cost_so = np.sum(so.activation ** 2, axis=1)[both]
    cost_thesis = np.sum(thesis.activation ** 2, axis=1)[both]
    assert np.all(cost_so <= cost_thesis + 1e-12)
    k1, k1b = TWIN.muscle_names.index("M1"), TWIN.muscle_names.index("M1b")
    shared = (so.activation[:, k1] > 1e-3) & (so.activation[:, k1b] > 1e-3)
    assert shared.mean() > 0.2  # the two extensors really do share
    assert np.all((so.activation >= 0.0) & (so.activation <= 1.0) | np.isnan(so.activation))


def test_streaming_static_opt_equals_batch():
    t, q, qd, qdd = servo_demo(TWIN)
    env = load_environment("B")
    batch = estimate(TWIN, env, t, q, qd, qdd, options=SO)
    stream = StreamingEstimator(TWIN, env, SO)
    rows = [stream.step(t[n], q[n], qd[n], qdd[n]) for n in range(t.size)]
    np.testing.assert_array_equal(np.array([r.activation for r in rows]), batch.activation)
    np.testing.assert_array_equal(np.array([r.flags for r in rows]), batch.flags)
    np.testing.assert_array_equal(np.array([r.tendon_force for r in rows]), batch.tendon_force)


def _scipy_optimum(arm, env, q, joint_index):
    """Least Σ a² for one static sample and joint, by SLSQP over the tendon forces of all the
    joint's muscles (bounds: passive ≤ F ≤ the force at a = 1), torque balance an equality."""
    single = estimate(arm, env, [0.0], [q], [np.zeros(arm.dof)], [np.zeros(arm.dof)])
    passive = estimate(arm, Environment("none"), [0.0], [q], [np.zeros(arm.dof)],
                       [np.zeros(arm.dof)])
    p = EstimatorModel.of(arm, env)
    on = [k for k, m in enumerate(arm.muscles) if m.joint == arm.moving[joint_index]]
    lmt = single.musculotendon_length[0, on]
    r = single.moment_arm[0, on]
    f0 = p.mp[on, kernel.F0]
    lo = passive.tendon_force[0, on] / f0
    hi = []
    for i, k in enumerate(on):
        grid = np.linspace(lo[i], 3.5, 3501)
        ok = [activation_for(f, lmt[i], p.mp[k], 0.0, 0) <= 1.0 for f in grid]
        hi.append(grid[np.flatnonzero(ok)[-1]])

    def cost(f):
        return sum(activation_for(f[i], lmt[i], p.mp[k], 0.0, 0) ** 2 for i, k in enumerate(on))

    need = single.tau[0, joint_index]
    best = None
    for start in (lo, np.array(hi), 0.5 * (lo + np.array(hi))):
        res = minimize(cost, start, method="SLSQP", bounds=list(zip(lo, hi, strict=True)),
                       constraints=[{"type": "eq", "fun": lambda f: np.sum(r * f * f0) - need}],
                       options={"ftol": 1e-15, "maxiter": 1000})
        if res.success and abs(np.sum(r * res.x * f0) - need) < 1e-7:
            best = res.fun if best is None else min(best, res.fun)
    return best, on


@settings(max_examples=25, deadline=None)
@given(q1=st.floats(-1.2, 1.2), q2=st.floats(0.05, 2.4), env=st.sampled_from("ABC"))
def test_static_opt_is_the_least_sum_of_squares(q1, q2, env):
    # one static sample (no history: the fiber velocity is 0 for both), against SLSQP
    e = load_environment(env)
    q = np.array([q1, q2])
    so = estimate(TWIN, e, [0.0], [q], [np.zeros(2)], [np.zeros(2)], options=SO)
    for j in range(TWIN.dof):
        ref, on = _scipy_optimum(TWIN, e, q, j)
        if ref is None or (so.flags[0, on] != 0).any():
            continue
        ours = float(np.sum(so.activation[0, on] ** 2))
        assert ours <= ref + 1e-8, (j, ours, ref)


def test_a_torque_beyond_the_muscles_is_the_least_violation():
    heavy = Environment("heavy", gravity=(0.0, 0.0, -9.8), payload_mass=40.0)
    q = np.array([1.2, 0.2])  # the arm nearly horizontal: J1 needs far more than it has
    so = estimate(TWIN, heavy, [0.0], [q], [np.zeros(2)], [np.zeros(2)], options=SO)
    k1, k1b = TWIN.muscle_names.index("M1"), TWIN.muscle_names.index("M1b")
    for k in (k1, k1b):
        assert so.flags[0, k] & MuscleFlag.INFEASIBLE and so.flags[0, k] & MuscleFlag.SATURATED
        assert so.activation[0, k] == 1.0
    made = sum(so.tendon_force[0, k] * so.moment_arm[0, k] for k in (k1, k1b))
    passive = [k for k, m in enumerate(TWIN.muscles) if m.joint == TWIN.moving[0]
               and k not in (k1, k1b)]
    made += sum(so.tendon_force[0, k] * so.moment_arm[0, k] for k in passive)
    assert abs(made) < abs(so.tau[0, 0])  # short of the torque: shown as infeasible
    thesis = estimate(TWIN, heavy, [0.0], [q], [np.zeros(2)], [np.zeros(2)])
    # the thesis's one agonist cannot either (saturated, or its tendon would rupture)
    assert any(thesis.flags[0, k] & (MuscleFlag.SATURATED | MuscleFlag.TENDON_RUPTURE)
               for k in (k1, k1b))


def test_the_option_is_checked():
    from myoarm.host.errors import InputError

    with pytest.raises(InputError, match="estimator"):
        estimate(SERVO, load_environment("A"), *servo_demo(SERVO),
                 options=EstimatorOptions(estimator="least-squares"))


def test_estimate_cli_takes_the_estimator(tmp_path, capsys):
    from myoarm.host.cli.main import main

    a, b = tmp_path / "thesis.csv", tmp_path / "so.csv"
    common = ["estimate", "--arm", "servo-arm", "--motion", "servo-demo", "--rate", "200",
              "--env", "B"]
    assert main([*common, "--out", str(a)]) == 0
    assert main([*common, "--estimator", "static-opt", "--out", str(b)]) == 0
    assert a.read_text() == b.read_text()  # one muscle pulls each way on the servo arm


def test_activation_slope_is_activation_for_and_its_derivative():
    """activation_slope's a is activation_for's bit for bit (also 0, 1 and _CANNOT); its slope
    is a central difference's where a is smooth (away from eq. 9's joint at F̃ = 0.5)."""
    from myoarm.host.muscles.general import pack_general
    from myoarm.host.muscles.layout import L0M, L0T

    mp = pack_general(load_arm("arm26")).mp
    rng = np.random.default_rng(7)
    kinds, h = set(), 1e-6
    for k in range(mp.shape[0]):
        p = mp[k]
        for _ in range(3000):
            lmt = p[L0T] + p[L0M] * rng.uniform(0.3, 1.8)
            f = rng.uniform(0.0, 3.6)
            v = rng.choice([0.0, rng.uniform(-1.2, 1.2)])
            a, slope = activation_slope(f, lmt, p, v)
            assert a == activation_for(f, lmt, p, v, 0), (k, f, lmt, v)
            kinds.add("cannot" if a >= 2.0 else "zero" if a == 0.0 else "inside")
            if 1e-3 < a < 0.999 and abs(f - 0.5) > 1e-4:
                up = activation_for(f + h, lmt, p, v, 0)
                down = activation_for(f - h, lmt, p, v, 0)
                if up < 1.0 and down > 0.0:
                    assert slope == pytest.approx((up - down) / (2 * h), rel=1e-6, abs=1e-6)
    assert kinds == {"cannot", "zero", "inside"}
