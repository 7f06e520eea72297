"""myoarm.host.dynamics.motion: eq. 25 and its correctly differentiated eq. 26, 27
(docs/method.md §8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from myoarm.host.config import DEFAULT_ARM, DEFAULT_MOTION, load_arm, load_motion
from myoarm.host.dynamics.motion import (
    cosine_motion,
    motion_acceleration,
    motion_angle,
    motion_velocity,
    sample_times,
)
from myoarm.host.model.arm import CosineMotion

THESIS = CosineMotion(
    "thesis", 1.0, (math.radians(-70), math.radians(140)), (math.radians(140), math.radians(-140))
)

params = dict(
    start=st.floats(-math.pi, math.pi),
    delta=st.floats(-2 * math.pi, 2 * math.pi).filter(lambda d: abs(d) > 1e-3),
    duration=st.floats(0.2, 5.0),
)


@settings(max_examples=50, deadline=None)
@given(**params)
def test_derivatives_match_central_differences(start, delta, duration):
    t = np.linspace(0.0, duration, 41)
    h = 1e-5 * duration
    num_v = (
        motion_angle(t + h, start, delta, duration) - motion_angle(t - h, start, delta, duration)
    ) / (2 * h)
    num_a = (motion_velocity(t + h, delta, duration) - motion_velocity(t - h, delta, duration)) / (
        2 * h
    )
    v = motion_velocity(t, delta, duration)
    a = motion_acceleration(t, delta, duration)
    v_scale = abs(delta) * math.pi / duration
    a_scale = v_scale * math.pi / duration
    np.testing.assert_allclose(v, num_v, rtol=0, atol=1e-7 * v_scale)
    np.testing.assert_allclose(a, num_a, rtol=0, atol=1e-7 * a_scale)


def test_printed_factors_are_restored():
    """At T = 0.5 s the peak velocity is (9Δ/16)(π/T)·(sin(π/2) + 1/3) — not the printed one."""
    delta, duration = 1.0, 0.5
    peak = motion_velocity(duration / 2, delta, duration)
    assert peak == pytest.approx((9 / 16) * (math.pi / duration) * (4 / 3), rel=1e-14)
    # mean velocity over the motion is Δ/T
    t = np.linspace(0.0, duration, 20001)
    v = motion_velocity(t, delta, duration)
    assert np.trapezoid(v, t) == pytest.approx(delta, rel=1e-9)


@settings(max_examples=50, deadline=None)
@given(**params)
def test_endpoints(start, delta, duration):
    scale = abs(delta) * (math.pi / duration) ** 2
    assert motion_angle(0.0, start, delta, duration) == pytest.approx(start, abs=1e-12)
    assert motion_angle(duration, start, delta, duration) == pytest.approx(start + delta, abs=1e-12)
    for t in (0.0, duration):
        assert abs(motion_velocity(t, delta, duration)) <= 1e-14 * scale * duration
        assert abs(motion_acceleration(t, delta, duration)) <= 1e-14 * scale


def test_cosine_motion_thesis():
    t = sample_times(THESIS.duration, 1000.0)
    q, qd, qdd = cosine_motion(THESIS, t)
    assert q.shape == qd.shape == qdd.shape == (1001, 2)
    np.testing.assert_allclose(q[0], THESIS.start, atol=1e-12)
    np.testing.assert_allclose(q[-1], np.add(THESIS.start, THESIS.delta), atol=1e-12)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0, atol=1e-12)
    # mid-motion: both joints at the middle of their sweep
    np.testing.assert_allclose(q[500], [0.0, math.radians(70)], atol=1e-12)
    # the columns are the per-joint equations
    for j in range(2):
        s, d = THESIS.start[j], THESIS.delta[j]
        np.testing.assert_array_equal(q[:, j], motion_angle(t, s, d, 1.0))
        np.testing.assert_array_equal(qd[:, j], motion_velocity(t, d, 1.0))
        np.testing.assert_array_equal(qdd[:, j], motion_acceleration(t, d, 1.0))


def test_cosine_motion_from_config_matches():
    arm = load_arm(DEFAULT_ARM)
    loaded = load_motion(DEFAULT_MOTION, arm)
    t = sample_times(loaded.duration, 100.0)
    for a, b in zip(cosine_motion(loaded, t), cosine_motion(THESIS, t), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_cosine_motion_holds_outside_the_interval():
    q, qd, qdd = cosine_motion(THESIS, np.array([-0.5, 0.0, 1.0, 1.7]))
    np.testing.assert_allclose(q[0], q[1], atol=0)
    np.testing.assert_allclose(q[3], q[2], atol=0)
    np.testing.assert_array_equal(qd[[0, 3]], 0.0)
    np.testing.assert_array_equal(qdd[[0, 3]], 0.0)


def test_cosine_motion_rejects_bad_input():
    with pytest.raises(ValueError, match="duration"):
        cosine_motion(CosineMotion("z", 0.0, (0.0,), (1.0,)), np.array([0.0]))
    with pytest.raises(ValueError, match="equal-length"):
        cosine_motion(CosineMotion("m", 1.0, (0.0, 1.0), (1.0,)), np.array([0.0]))


def test_sample_times():
    t = sample_times(1.0, 1000.0)
    assert t.shape == (1001,)
    assert t[0] == 0.0 and t[-1] == 1.0
    np.testing.assert_allclose(np.diff(t), 1e-3, rtol=1e-12)
    assert sample_times(0.3, 10.0)[-1] == pytest.approx(0.3)
    assert len(sample_times(0.3, 10.0)) == 4
    assert len(sample_times(1.05, 10.0)) == 11  # not a whole number of periods: stops before T
    assert sample_times(0.0, 50.0).tolist() == [0.0]
    assert len(sample_times(2.0, 333.0)) == 667


@pytest.mark.parametrize("rate", [0.0, -1.0, math.nan, math.inf])
def test_sample_times_bad_rate(rate):
    with pytest.raises(ValueError, match="rate"):
        sample_times(1.0, rate)


def test_sample_times_bad_duration():
    with pytest.raises(ValueError, match="duration"):
        sample_times(-1.0, 100.0)
