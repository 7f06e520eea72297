"""The emulator's rigid-body engine (MuJoCo, sim/rigid_body.py) against the host's inverse
dynamics (myoarm.host.dynamics.rnea): two independent codes that must agree, M·q̈ + h = τ
(docs/method.md §19 eq. E1), so each checks the other."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from builders import thesis_arm

from myoarm.firmware_profiles import load_profile
from myoarm.host.dynamics.friction import kinetic_friction_array
from myoarm.host.dynamics.rnea import inverse_dynamics
from myoarm.host.model.arm import Arm, Environment, Joint, Link, PointMass
from myoarm.sim import motor as mo
from myoarm.sim import rigid_body as rb
from myoarm.sim.bare import bare_arm, pendulum_arm
from myoarm.sim.plant import Plant

RTOL = 1e-8  # the engine's floor on a massless body (1e-9 kg, 1e-12 kg m²) is far below this
ENVS = {
    "A": Environment("A"),
    "B": Environment("B", gravity=(0.0, 0.0, -9.8)),
    "C": Environment("C", gravity=(0.0, 0.0, -9.8), payload_mass=1.0),
    "skew": Environment("skew", gravity=(1.3, 4.1, -7.7), payload_mass=0.35),
}


def random_chain(rng: np.random.Generator, n_links: int) -> Arm:
    """A fixed first joint at a random angle, sometimes one more fixed inside; links with
    their own COM and inertia or solid cylinders, with up to two point masses each."""
    fixed = [True] + [bool(rng.random() < 0.25) for _ in range(n_links - 1)]
    if all(fixed):
        fixed[-1] = False
    joints = tuple(Joint(f"J{i}", fixed=f, angle=float(rng.uniform(-math.pi, math.pi)) * f)
                   for i, f in enumerate(fixed))
    links = []
    for i in range(n_links):
        ln = float(rng.uniform(0.05, 0.6))
        explicit = rng.random() < 0.5
        links.append(Link(
            f"L{i}", length=ln, radius=float(rng.uniform(0.005, 0.08)),
            body_mass=float(rng.uniform(0.1, 3.0)),
            body_com=float(rng.uniform(0.0, ln)) if explicit else None,
            body_inertia=float(rng.uniform(1e-4, 0.05)) if explicit else None,
            point_masses=tuple(PointMass(float(rng.uniform(0.0, ln)), float(rng.uniform(0.01, 0.5)))
                               for _ in range(int(rng.integers(0, 3))))))
    return Arm("random", joints, tuple(links), ())


def engine_accel(body: rb.RigidBody, q, qd, tau) -> np.ndarray:
    """q̈ of the engine for rows of q, q̇, τ."""
    out = np.empty_like(q)
    h = np.empty(q.shape[1])
    e = body.engine
    for k in range(len(q)):
        rb.forward(e.mp, e.dp, e.qpos, e.qvel, q[k], qd[k], tau[k], out[k], h)
    return out


def residual(arm: Arm, env: Environment, armature, q, qd, tau, *, body=None) -> float:
    """Worst |M q̈ + h + A q̈ − τ| / scale over the rows, q̈ the engine's, the rest ours."""
    body = rb.build_rigid_body(arm, env, armature) if body is None else body
    qdd = engine_accel(body, q, qd, tau)
    back = inverse_dynamics(arm, env, q, qd, qdd) + armature * qdd
    scale = np.maximum(np.abs(tau).max(axis=1, keepdims=True), 1.0)
    return float((np.abs(back - tau) / scale).max())


def random_states(rng, n, dof):
    return (rng.uniform(-math.pi, math.pi, (n, dof)), rng.normal(0.0, 3.0, (n, dof)),
            rng.normal(0.0, 5.0, (n, dof)))


@pytest.mark.parametrize("env", ENVS.values(), ids=ENVS.keys())
def test_thesis_arm_forward_matches_inverse(env):
    arm = thesis_arm()
    rng = np.random.default_rng(22)
    armature = np.array([0.012, 0.005])
    assert residual(arm, env, armature, *random_states(rng, 200, arm.dof)) <= RTOL


@pytest.mark.parametrize("seed", range(12))
def test_random_chain_forward_matches_inverse(seed):
    rng = np.random.default_rng(seed)
    arm = random_chain(rng, int(rng.integers(2, 6)))
    env = Environment("random", gravity=tuple(rng.uniform(-12.0, 12.0, 3)),
                      payload_mass=float(rng.uniform(0.0, 1.5)) * (seed % 2))
    armature = rng.uniform(0.0, 0.02, arm.dof)
    assert residual(arm, env, armature, *random_states(rng, 60, arm.dof)) <= RTOL


def test_a_wrong_arm_is_caught():
    """The check can fail: the engine built from an arm 1 % heavier in one link disagrees."""
    arm, env = thesis_arm(), ENVS["C"]
    heavier = dataclasses.replace(arm, links=(arm.links[0], dataclasses.replace(
        arm.links[1], body_mass=arm.links[1].body_mass * 1.01)) + arm.links[2:])
    armature = np.array([0.012, 0.005])
    body = rb.build_rigid_body(heavier, env, armature)
    states = random_states(np.random.default_rng(3), 50, arm.dof)
    assert residual(arm, env, armature, *states, body=body) > 1e-4


def test_bare_horn_and_pendulum():
    """The emulator's other plants: a massless horn turns on its armature alone; the
    pendulum's bias at rest is m·g·l·sin q."""
    xl = load_profile("XL330-M288")
    bare = bare_arm([1, 2], [xl, xl])
    armature = np.array([0.0019, 0.0019])
    qdd = engine_accel(rb.build_rigid_body(bare, ENVS["A"], armature), np.array([[0.4, -1.0]]),
                       np.array([[2.0, 0.5]]), np.array([[0.1, -0.05]]))
    np.testing.assert_allclose(qdd[0], [0.1 / 0.0019, -0.05 / 0.0019], rtol=1e-6)
    pend = pendulum_arm(1, xl, 0.49, 0.1)
    g = Environment("g", gravity=(0.0, 0.0, -9.80665))
    body = rb.build_rigid_body(pend, g, armature[:1])
    h = np.empty((1, 1))
    rb.bias_rows(body.engine, np.array([[0.3]]), np.zeros((1, 1)), h)
    assert h[0, 0] == pytest.approx(0.49 * 9.80665 * 0.1 * math.sin(0.3), rel=1e-6)


def test_plant_truth_is_the_inverse_dynamics_of_its_motion():
    """The truth the emulator records (q̈ from the engine, τ_arm) is our inverse dynamics of
    that motion, row by row, off the stops."""
    arm, env = thesis_arm(), ENVS["B"]
    xm = load_profile("XM430-W350")
    plant = Plant(arm, env, [(xm, 0), (xm, 1)], friction=False)
    rng = np.random.default_rng(7)
    q = rng.uniform(arm.lower + 0.2, arm.upper - 0.2, (100, arm.dof))
    qd = rng.normal(0.0, 2.0, (100, arm.dof))
    servo_tau = rng.normal(0.0, 1.0, (100, arm.dof))
    tau_motor, qdd, tau_arm = plant.true_dynamics(q, qd, servo_tau)
    np.testing.assert_allclose(tau_arm, inverse_dynamics(arm, env, q, qd, qdd), rtol=0,
                               atol=1e-9)
    armature = np.array([xm.motor.rotor_inertia] * 2)
    np.testing.assert_allclose(tau_arm + armature * qdd, tau_motor, rtol=0, atol=1e-9)


def test_plant_truth_with_friction_takes_each_servos_kinetic_friction():
    """With friction on, the truth's τ_arm is τ_motor less each servo's kinetic friction (eq.
    F3 at the joint's rate, the gears carrying −h − τ_servo) less the armature's share; two
    servos on one joint add up."""
    arm, env = thesis_arm(), ENVS["B"]
    base = load_profile("XM430-W350")  # with Stribeck and load terms, as an identified servo's
    xm = dataclasses.replace(base, motor=dataclasses.replace(
        base.motor, static_friction=0.04, stribeck_velocity=0.3, load_friction=0.05))
    plant = Plant(arm, env, [(xm, 0), (xm, 1), (xm, 1)])
    rng = np.random.default_rng(11)
    q = rng.uniform(arm.lower + 0.2, arm.upper - 0.2, (60, arm.dof))
    qd = rng.normal(0.0, 2.0, (60, arm.dof))
    qd[:5] = 0.0  # at rest: only the smoothed Coulomb term's zero
    servo_tau = rng.normal(0.0, 1.0, (60, 3))
    tau_motor, qdd, tau_arm = plant.true_dynamics(q, qd, servo_tau)
    np.testing.assert_array_equal(tau_motor, np.stack(
        [servo_tau[:, 0], servo_tau[:, 1] + servo_tau[:, 2]], axis=1))
    h = inverse_dynamics(arm, env, q, qd, np.zeros_like(q))
    friction = np.zeros_like(q)
    for i, row in enumerate(plant._pp):
        j = int(row[mo.P_DOF])
        friction[:, j] += kinetic_friction_array(
            row[mo.P_COULOMB], row[mo.P_STATIC], row[mo.P_STRIBECK_V], row[mo.P_STRIBECK_EXP],
            row[mo.P_LOAD], row[mo.P_VISCOUS], row[mo.P_W_SMOOTH], qd[:, j],
            -h[:, j] - servo_tau[:, i])
    assert np.abs(friction[5:]).min() > 1e-4  # the friction is really there
    armature = xm.motor.rotor_inertia * np.array([1.0, 2.0])
    np.testing.assert_allclose(tau_arm + armature * qdd, tau_motor - friction, rtol=0,
                               atol=1e-9)
