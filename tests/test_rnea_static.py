"""host.dynamics.rnea against closed forms: static poses, a pendulum, the 2-link Lagrangian."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builders import thesis_arm
from hypothesis import given, settings
from hypothesis import strategies as st

from myoarm.host.dynamics.kinematics import joint_positions, link_angles
from myoarm.host.dynamics.rnea import inverse_dynamics
from myoarm.host.model.arm import Arm, Environment, Joint, Link

G = 9.8
L, R, M = 0.2, 0.03, 0.5  # the thesis links
HALF_PI = math.pi / 2


def env(gravity: bool = True, payload: float = 0.0) -> Environment:
    return Environment(
        "e", gravity=(0.0, 0.0, -G) if gravity else (0.0, 0.0, 0.0), payload_mass=payload
    )


def static(arm: Arm, environment: Environment, q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return inverse_dynamics(arm, environment, q, np.zeros_like(q), np.zeros_like(q))


def test_kinematics_thesis_poses():
    arm = thesis_arm()
    up = joint_positions(arm, [0.0, 0.0])
    np.testing.assert_allclose(up, [[0, 0], [0, L], [0, 2 * L], [0, 3 * L]], atol=1e-15)
    # J1 at +90°: L1 and L2 point along -y (Rot_x(θ) e_z = (0, -sin θ, cos θ))
    flat = joint_positions(arm, [HALF_PI, 0.0])
    np.testing.assert_allclose(flat, [[0, 0], [0, L], [-L, L], [-2 * L, L]], atol=1e-15)
    batch = joint_positions(arm, np.array([[0.0, 0.0], [HALF_PI, 0.0], [0.3, -1.1]]))
    assert batch.shape == (3, 4, 2)
    np.testing.assert_array_equal(batch[1], flat)
    np.testing.assert_allclose(link_angles(arm, [[0.3, -1.1]]), [[0.0, 0.3, -0.8]])


@pytest.mark.parametrize("payload", [0.0, 1.0])
def test_straight_up_needs_no_torque(payload):
    tau = static(thesis_arm(), env(payload=payload), [0.0, 0.0])
    np.testing.assert_allclose(tau, 0.0, atol=1e-14)


@pytest.mark.parametrize("payload", [0.0, 1.0, 2.5])
@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_shoulder_horizontal(payload, side):
    """L1, L2 horizontal (towards -y for +90°): gravity pulls towards +θ, the actuator resists."""
    tau = static(thesis_arm(), env(payload=payload), [side * HALF_PI, 0.0])
    tau2 = M * G * L / 2 + payload * G * L
    tau1 = M * G * L / 2 + M * G * (L + L / 2) + payload * G * 2 * L
    np.testing.assert_allclose(tau, [-side * tau1, -side * tau2], rtol=1e-13)


@pytest.mark.parametrize("payload", [0.0, 1.0])
def test_elbow_horizontal(payload):
    """L1 vertical, L2 horizontal: both joints carry the forearm's moment."""
    tau = static(thesis_arm(), env(payload=payload), [0.0, HALF_PI])
    tau2 = M * G * L / 2 + payload * G * L
    np.testing.assert_allclose(tau, [-tau2, -tau2], rtol=1e-13)


def test_no_gravity_no_torque_at_rest():
    tau = static(thesis_arm(), env(gravity=False, payload=1.0), [[0.4, 1.2], [-1.0, 2.0]])
    np.testing.assert_array_equal(tau, 0.0)


@settings(max_examples=30, deadline=None)
@given(
    length=st.floats(0.05, 1.0),
    radius=st.floats(0.005, 0.1),
    mass=st.floats(0.05, 5.0),
    theta=st.floats(-math.pi, math.pi),
    thetad=st.floats(-10.0, 10.0),
    thetadd=st.floats(-50.0, 50.0),
    base=st.booleans(),
)
def test_pendulum(length, radius, mass, theta, thetad, thetadd, base):
    """One moving link (optionally on a fixed base): τ = I_J q̈ − m g c sin θ."""
    link = Link("L", length, radius, mass)
    joints = (Joint("J"),)
    links = (link,)
    if base:
        joints = (Joint("B", fixed=True, angle=0.0),) + joints
        links = (Link("base", 0.3, 0.02, 1.0),) + links
    arm = Arm("pendulum", joints, links, ())
    i_joint = mass * (3 * radius**2 + length**2) / 12 + mass * (length / 2) ** 2
    free = inverse_dynamics(arm, env(gravity=False), [theta], [thetad], [thetadd])
    np.testing.assert_allclose(free, [i_joint * thetadd], rtol=1e-12, atol=1e-12)
    heavy = inverse_dynamics(arm, env(gravity=True), [theta], [thetad], [thetadd])
    expect = i_joint * thetadd - mass * G * (length / 2) * math.sin(theta)
    np.testing.assert_allclose(heavy, [expect], rtol=1e-12, atol=1e-12)


def two_link_lagrangian(q, qd, qdd, gy, gz, mp):
    """τ = M(q) q̈ + C(q, q̇) q̇ + G(q) for the thesis arm (J0 fixed upright), closed form."""
    c, i_t = L / 2, M * (3 * R**2 + L**2) / 12
    q1, q2 = q
    m11 = i_t + M * c**2 + i_t + M * (L**2 + c**2 + 2 * L * c * math.cos(q2))
    m11 += mp * (2 * L**2 + 2 * L * L * math.cos(q2))
    m12 = i_t + M * (c**2 + L * c * math.cos(q2)) + mp * (L**2 + L * L * math.cos(q2))
    m22 = i_t + M * c**2 + mp * L**2
    h = -(M * L * c + mp * L * L) * math.sin(q2)
    coriolis = np.array([h * (2 * qd[0] * qd[1] + qd[1] ** 2), -h * qd[0] ** 2])
    # V = -Σ m (g_y y + g_z z), y = -Σ l sin φ, z = l0 + Σ l cos φ
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    k1 = M * c + M * L + mp * L  # coefficient of (sin q1, cos q1) terms
    k2 = M * c + mp * L  # coefficient of (sin q12, cos q12) terms
    dv2 = -(gy * (-k2 * c12) + gz * (-k2 * s12))
    dv1 = -(gy * (-k1 * c1) + gz * (-k1 * s1)) + dv2
    mass = np.array([[m11, m12], [m12, m22]])
    return mass @ np.asarray(qdd) + coriolis + np.array([dv1, dv2])


@settings(max_examples=60, deadline=None)
@given(
    state=st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6),
    gy=st.floats(-10.0, 10.0),
    gz=st.floats(-10.0, 10.0),
    mp=st.floats(0.0, 3.0),
)
def test_two_link_closed_form(state, gy, gz, mp):
    q, qd, qdd = np.array(state[:2]), 3 * np.array(state[2:4]), 10 * np.array(state[4:])
    environment = Environment("g", gravity=(0.0, gy, gz), payload_mass=mp)
    tau = inverse_dynamics(thesis_arm(), environment, q, qd, qdd)
    expect = two_link_lagrangian(q, qd, qdd, gy, gz, mp)
    scale = max(np.abs(expect).max(), 1.0)  # N·m: absolute floor for states with zero torque
    np.testing.assert_allclose(tau, expect, rtol=0, atol=1e-12 * scale)
