"""Zajac curves (eq. 3-9, 13, 14, 17, 18) at documented values, and their invariants."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from myoarm.host.muscles import curves as c


@pytest.mark.parametrize(("l", "expected"), [(0.5, 0.0), (1.0, 0.0), (1.5, 1.0), (2.0, 4.0)])
def test_passive_fiber_force_eq6(l, expected):
    assert c.passive_fiber_force(l) == pytest.approx(expected, abs=1e-15)


def test_active_force_length_eq7():
    # at the optimum the bracket is 0.95 (e^{-0.01} + 0.7 e^{-2.25}) = 1.0106: capped at 1
    bracket = 0.95 * (math.exp(-0.01) + 0.7 * math.exp(-2.25))
    assert bracket == pytest.approx(1.0106378, abs=1e-6)
    assert c.active_force_length(1.0, 1.0) == 1.0
    assert c.active_force_length(0.5, 1.0) == pytest.approx(0.5 * bracket)
    # l = 0.7: 0.95 (e^{-(2.8-4.1)^2} + 0.7 e^{0}) = 0.95 (e^{-1.69} + 0.7)
    assert c.active_force_length(1.0, 0.7) == pytest.approx(0.95 * (math.exp(-1.69) + 0.7))
    assert c.active_force_length(0.0, 1.2) == 0.0


def test_hill_force_velocity():
    assert c.force_velocity_hill(0.0) == 1.0
    assert c.force_velocity_hill(-1.0) == 0.0
    assert c.force_velocity_hill(-2.0) == 0.0
    # Hill's hyperbola (1 + v)/(1 - v/0.25) when shortening
    assert c.force_velocity_hill(-0.5) == pytest.approx(0.5 / 3.0)
    # eccentric plateau near 1.8, never above
    assert 1.75 < c.force_velocity_hill(50.0) < 1.8
    # C1 at v = 0: slope 5 on both sides
    h = 1e-7
    assert (c.force_velocity_hill(h) - 1.0) / h == pytest.approx(5.0, rel=1e-5)
    assert (1.0 - c.force_velocity_hill(-h)) / h == pytest.approx(5.0, rel=1e-5)


@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_hill_force_velocity_monotone_nonnegative(v1, v2):
    lo, hi = sorted((v1, v2))
    assert 0.0 <= c.force_velocity_hill(lo) <= c.force_velocity_hill(hi) <= 1.8


def test_thesis_eq8_reproduces_the_print():
    # docs/method.md §5: as printed it gives 1.378 at a = 1, v = 0, and goes negative for small a
    assert c.force_velocity_thesis_eq8(1.0, 0.0) == pytest.approx(1.378, abs=5e-4)
    assert c.force_velocity_thesis_eq8(0.2, 0.0) < 0.0
    assert c.force_velocity_thesis_eq8(0.0, 0.0) == 0.0


@given(st.floats(0.0, 1.0), st.floats(0.3, 1.8), st.floats(-2.0, 2.0))
def test_active_force_never_negative(a, l, v):
    for model in (c.FV_HILL, c.FV_THESIS_EQ8):
        assert c.active_fiber_force(a, l, v, model) >= 0.0


@pytest.mark.parametrize(
    ("strain", "force"),
    [(0.0, 0.0), (0.01, 0.25), (0.02, 0.5), (0.05, 1.625), (0.1, 3.5), (0.11, 0.0), (-0.01, 0.0)],
)
def test_tendon_force_eq9(strain, force):
    assert c.tendon_force(strain) == pytest.approx(force, abs=1e-12)


@pytest.mark.parametrize(("force", "strain"), [(0.0, 0.0), (0.25, 0.01), (0.5, 0.02), (3.5, 0.1)])
def test_tendon_strain_eq13(force, strain):
    assert c.tendon_strain(force) == pytest.approx(strain, abs=1e-15)


def test_tendon_cannot_carry_more_than_3_5_f0():
    assert math.isnan(c.tendon_strain(3.5000001))
    assert math.isnan(c.tendon_strain(-0.1))
    assert c.MAX_TENDON_FORCE == pytest.approx(3.5)


@given(st.floats(0.0, 0.1))
def test_tendon_round_trip_strain(strain):
    assert c.tendon_strain(c.tendon_force(strain)) == pytest.approx(strain, abs=1e-14)


@given(st.floats(0.0, 3.5))
def test_tendon_round_trip_force(force):
    assert c.tendon_force(c.tendon_strain(force)) == pytest.approx(force, abs=1e-13)


def test_tendon_length_eq14_and_pennation_eq17():
    assert c.tendon_length(0.05, 0.2) == pytest.approx(0.21)
    w = 0.07 * math.sin(math.radians(25))
    # at rest the fiber is l0 long at 25°: l^MT - l^T = l0 cos 25°
    lm = c.pennate_fiber_length(0.2, 0.2 - 0.07 * math.cos(math.radians(25)), w)
    assert lm == pytest.approx(0.07, abs=1e-15)
    assert c.pennate_fiber_length(0.3, 0.3, w) == pytest.approx(w)


def test_fiber_velocity_eq18():
    assert c.fiber_velocity(0.071, 0.070, 0.001) == pytest.approx(1.0)


def test_fiber_force_sums_passive_and_active_eq3():
    a, l, v = 0.4, 1.2, -0.1
    expected = c.passive_fiber_force(l) + c.active_force_length(a, l) * c.force_velocity_hill(v)
    assert c.fiber_force(a, l, v, c.FV_HILL) == pytest.approx(expected)
