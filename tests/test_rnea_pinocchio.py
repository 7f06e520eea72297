"""myoarm.host.dynamics.rnea against an independent implementation: pinocchio.rnea
(docs/method.md §4)."""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pinocchio as pin
import pytest
from builders import thesis_arm
from hypothesis import given, settings
from hypothesis import strategies as st

from myoarm.bench.pinocchio_model import build_pinocchio_model
from myoarm.host.config import DEFAULT_ARM, DEFAULT_MOTION, load_arm, load_motion
from myoarm.host.dynamics.rnea import inverse_dynamics, rnea_params, rnea_sample
from myoarm.host.model.arm import Arm, Environment, Joint, Link, PointMass

RTOL = 1e-9
ENVS = {
    "A": Environment("A"),
    "B": Environment("B", gravity=(0.0, 0.0, -9.8)),
    "C": Environment("C", gravity=(0.0, 0.0, -9.8), payload_mass=1.0),
    "skew": Environment("skew", gravity=(1.3, 4.1, -7.7), payload_mass=0.35),
}


def pin_model(arm: Arm, env: Environment) -> pin.Model:
    return build_pinocchio_model(arm, env)


def pin_torques(arm: Arm, env: Environment, q, qd, qdd) -> np.ndarray:
    model = pin_model(arm, env)
    assert model.nq == arm.dof
    data = model.createData()
    return np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(len(q))])


def assert_matches(arm: Arm, env: Environment, q, qd, qdd) -> None:
    ours = inverse_dynamics(arm, env, q, qd, qdd)
    ref = pin_torques(arm, env, q, qd, qdd)
    assert ours.shape == ref.shape == q.shape
    scale = np.maximum(np.abs(ref).max(axis=1, keepdims=True), 1e-12)
    err = np.abs(ours - ref) / scale
    assert err.max() <= RTOL, f"worst relative error {err.max():.3e}"


def random_states(rng: np.random.Generator, n: int, dof: int):
    q = rng.uniform(-math.pi, math.pi, (n, dof))
    qd = rng.normal(0.0, 3.0, (n, dof))
    qdd = rng.normal(0.0, 20.0, (n, dof))
    return q, qd, qdd


def random_chain(rng: np.random.Generator, n_links: int, extra_fixed: bool,
                 explicit: bool = False) -> Arm:
    """First joint fixed at a random angle, the rest moving (one more fixed if asked); with
    `explicit`, links with their own COM and inertia and up to two point masses each."""
    fixed = [True] + [False] * (n_links - 1)
    if extra_fixed:
        fixed[int(rng.integers(1, n_links))] = True
    if all(fixed):
        fixed[-1] = False
    joints = tuple(
        Joint(f"J{i}", fixed=f, angle=float(rng.uniform(-math.pi, math.pi)) if f else 0.0)
        for i, f in enumerate(fixed)
    )
    links = tuple(
        Link(
            f"L{i}",
            length=float(rng.uniform(0.05, 0.6)),
            radius=float(rng.uniform(0.005, 0.08)),
            body_mass=float(rng.uniform(0.1, 3.0)),
        )
        for i in range(n_links)
    )
    if explicit:
        links = tuple(
            dataclasses.replace(
                lk,
                body_com=float(rng.uniform(0.0, lk.length)),
                body_inertia=float(rng.uniform(1e-4, 0.05)),
                point_masses=tuple(
                    PointMass(float(rng.uniform(0.0, lk.length)), float(rng.uniform(0.01, 0.5)))
                    for _ in range(int(rng.integers(0, 3)))
                ),
            )
            for lk in links
        )
    return Arm("random", joints, links, ())


def test_loaded_thesis_arm_has_the_thesis_dynamics():
    loaded = rnea_params(load_arm(DEFAULT_ARM), ENVS["C"])
    built = rnea_params(thesis_arm(), ENVS["C"])
    for a, b in zip(loaded, built, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("env", ENVS.values(), ids=ENVS.keys())
def test_thesis_arm_random_states(env):
    arm = load_arm(DEFAULT_ARM)
    assert_matches(arm, env, *random_states(np.random.default_rng(1997), 300, arm.dof))


@pytest.mark.parametrize("env", ENVS.values(), ids=ENVS.keys())
def test_thesis_motion(env):
    from myoarm.host.dynamics.motion import cosine_motion, sample_times

    arm = load_arm(DEFAULT_ARM)
    motion = load_motion(DEFAULT_MOTION, arm)
    q, qd, qdd = cosine_motion(motion, sample_times(motion.duration, 200.0))
    assert_matches(arm, env, q, qd, qdd)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_links=st.integers(2, 6),
    extra_fixed=st.booleans(),
    gravity=st.booleans(),
    payload=st.booleans(),
)
def test_random_chain(seed, n_links, extra_fixed, gravity, payload):
    rng = np.random.default_rng(seed)
    arm = random_chain(rng, n_links, extra_fixed, explicit=bool(seed % 2))
    g = tuple(rng.uniform(-12.0, 12.0, 3)) if gravity else (0.0, 0.0, 0.0)
    env = Environment("random", gravity=g, payload_mass=float(rng.uniform(0.1, 2.0)) * payload)
    assert_matches(arm, env, *random_states(rng, 40, arm.dof))


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("payload", [False, True])
def test_five_link_chain(gravity, payload):
    rng = np.random.default_rng(5)
    arm = random_chain(rng, 5, extra_fixed=False)
    assert arm.dof == 4 and arm.joints[0].fixed and arm.joints[0].angle != 0.0
    env = Environment(
        "five",
        gravity=(0.4, -3.0, -9.0) if gravity else (0.0, 0.0, 0.0),
        payload_mass=0.8 if payload else 0.0,
    )
    assert_matches(arm, env, *random_states(rng, 200, arm.dof))


def test_single_sample_and_batch_agree():
    arm, env = thesis_arm(), ENVS["skew"]
    q, qd, qdd = random_states(np.random.default_rng(3), 7, arm.dof)
    batch = inverse_dynamics(arm, env, q, qd, qdd)
    for k in range(len(q)):
        one = inverse_dynamics(arm, env, q[k], qd[k], qdd[k])
        assert one.shape == (arm.dof,)
        np.testing.assert_array_equal(one, batch[k])


def test_batch_crosses_chunk_boundaries():
    arm, env = thesis_arm(), ENVS["C"]
    q, qd, qdd = random_states(np.random.default_rng(4), 1500, arm.dof)
    assert_matches(arm, env, q, qd, qdd)


def test_shape_errors():
    arm, env = thesis_arm(), ENVS["A"]
    with pytest.raises(ValueError, match="shape"):
        inverse_dynamics(arm, env, np.zeros((4, 3)), np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="sample counts"):
        inverse_dynamics(arm, env, np.zeros((4, 2)), np.zeros((5, 2)), np.zeros((4, 2)))


@numba.njit(cache=True)  # compiled once, not in every run
def _call_from_njit(lengths, coms, masses, inertias, gy, gz, payload, theta, thetad, thetadd):
    tau = np.empty(theta.shape[1])
    out = np.empty_like(theta)
    for k in range(theta.shape[0]):
        rnea_sample(
            lengths, coms, masses, inertias, gy, gz, payload, theta[k], thetad[k], thetadd[k], tau
        )
        out[k] = tau
    return out


def test_rnea_sample_full_joints_from_njit():
    """rnea_sample returns every joint's torque, the fixed J0's included (the base reaction)."""
    arm, env = thesis_arm(), ENVS["skew"]
    q, qd, qdd = random_states(np.random.default_rng(6), 20, arm.dof)
    theta = arm.full_angles(q)
    zeros = np.zeros((len(q), 1))
    thetad = np.hstack((zeros, qd))
    thetadd = np.hstack((zeros, qdd))
    full = _call_from_njit(*rnea_params(arm, env), theta, thetad, thetadd)
    np.testing.assert_allclose(full[:, 1:], inverse_dynamics(arm, env, q, qd, qdd), rtol=0, atol=0)
    # J0 made moving (held still) gives the fixed joint's torque in pinocchio
    free0 = Arm("free0", (Joint("J0"),) + arm.joints[1:], arm.links, ())
    ref = pin_torques(free0, env, theta, thetad, thetadd)
    np.testing.assert_allclose(full, ref, rtol=RTOL, atol=1e-12)
