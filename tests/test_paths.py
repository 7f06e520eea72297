"""Muscle paths (eq. 1, 2, 10-12): lengths in closed form, moment arms by virtual work."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from myoarm.host.config import DEFAULT_ARM, load_arm
from myoarm.host.muscles.paths import muscle_path, path_length_and_moment_arm

R = 0.03


def test_straight_arm_length_is_the_sum_of_the_two_segments():
    for side in (-1, 1):
        length, arm = path_length_and_moment_arm(0.0, side, R, 0.18, R, 0.02)
        assert length == pytest.approx(0.20, abs=1e-15)
        assert arm == pytest.approx(-side * R, abs=1e-15)  # -y flexes (+x), +y extends


def test_wrapped_length_uses_radians():
    # eq. 1 corrected (docs/method.md §10 item 1): arc r·θ with θ in rad, not the print's θ r / π
    # with θ in degrees
    theta = math.radians(70.0)
    length, arm = path_length_and_moment_arm(theta, +1, R, 0.18, R, 0.02)
    assert length == pytest.approx(0.18 + 0.02 + R * theta, abs=1e-15)
    assert arm == -R


def test_straight_chord_closed_form():
    # concave side at 90°: origin (-r, -d), insertion Rot(90°)(-r, h) = (-h, -r)
    d, h = 0.18, 0.02
    length, _ = path_length_and_moment_arm(math.pi / 2, -1, R, d, R, h)
    assert length == pytest.approx(math.hypot(-R + h, -d + R), abs=1e-15)


@given(
    st.floats(-2.4, 2.4),
    st.sampled_from([-1, 1]),
    st.floats(0.01, 0.05),
    st.floats(0.02, 0.3),
    st.floats(0.01, 0.05),
    st.floats(0.005, 0.2),
)
def test_moment_arm_is_minus_the_length_derivative(theta, side, r_o, d_o, r_i, h_i):
    """Virtual work: τ dθ = −F dl^MT, so the moment arm of eq. 10-12 is −dl^MT/dθ."""
    if abs(theta) < 1e-4:
        return  # the wrap switches side at 0: the derivative is one-sided there
    step = 1e-6
    lp, _ = path_length_and_moment_arm(theta + step, side, r_o, d_o, r_i, h_i)
    lm, _ = path_length_and_moment_arm(theta - step, side, r_o, d_o, r_i, h_i)
    _, arm = path_length_and_moment_arm(theta, side, r_o, d_o, r_i, h_i)
    assert arm == pytest.approx(-(lp - lm) / (2 * step), abs=1e-7)


def test_thesis_muscles_at_rest_pose_and_over_the_range():
    arm = load_arm(DEFAULT_ARM)
    for m in arm.muscles:
        length, _ = muscle_path(arm, m, m.rest_angle)
        assert length == pytest.approx(0.20, abs=1e-4)
    j1 = np.radians(np.linspace(-70, 70, 29))
    _, a0 = muscle_path(arm, arm.muscles[0], j1)
    _, a1 = muscle_path(arm, arm.muscles[1], j1)
    assert np.all(a0 > 0) and np.all(a1 < 0)  # flexor and extensor of J1 throughout


@given(st.floats(-2.4, 2.4), st.sampled_from([-1, 1]), st.floats(0.02, 0.3), st.floats(0.005, 0.2))
def test_moment_arm_is_eq12_denominator(theta, side, d_o, h_i):
    """|c' × u| = sqrt(|c'|² − (c'·u)²) with c' the insertion seen from the joint (eq. 12)."""
    if side * theta > 0:
        return  # wrapped: the pull runs along the distal axis at radius r (tested above)
    ci = np.array([side * R * math.cos(theta) - h_i * math.sin(theta),
                   side * R * math.sin(theta) + h_i * math.cos(theta)])
    co = np.array([side * R, -d_o])
    u = (co - ci) / np.linalg.norm(co - ci)
    length, arm = path_length_and_moment_arm(theta, side, R, d_o, R, h_i)
    assert length == pytest.approx(np.linalg.norm(co - ci), rel=1e-12)
    assert abs(arm) == pytest.approx(math.sqrt(max(ci @ ci - (ci @ u) ** 2, 0.0)), abs=1e-12)
