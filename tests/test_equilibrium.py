"""Fiber-tendon equilibrium (docs/method.md §6 steps 1, 4–5) and the activation solve (step 7)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from myoarm.host.muscles import curves as c
from myoarm.host.muscles.activation import solve_activation
from myoarm.host.muscles.equilibrium import OK, RUPTURE, SLACK, loaded_geometry, passive_equilibrium

L0M = 0.07
ALPHA0 = math.radians(25.0)
W = L0M * math.sin(ALPHA0)
L0T = 0.20 - L0M * math.cos(ALPHA0)


def test_relaxed_at_rest_length():
    s, lm, cos_a, f, outcome = passive_equilibrium(0.20, L0M, L0T, W)
    assert outcome == OK and s == 0.0 and f == 0.0
    assert lm == pytest.approx(L0M, abs=1e-15)
    assert math.acos(cos_a) == pytest.approx(ALPHA0, abs=1e-12)


def test_shorter_than_rest_carries_no_force_and_shorter_than_tendon_is_slack():
    _, lm, _, f, outcome = passive_equilibrium(0.18, L0M, L0T, W)
    assert outcome == OK and f == 0.0 and lm < L0M
    _, lm, _, f, outcome = passive_equilibrium(L0T - 1e-3, L0M, L0T, W)
    assert outcome == SLACK and f == 0.0 and math.isnan(lm)


@given(st.floats(0.2001, 0.26))
def test_passive_equilibrium_balances_fiber_and_tendon(lmt):
    s, lm, cos_a, f, outcome = passive_equilibrium(lmt, L0M, L0T, W)
    assert outcome == OK
    assert 0.0 < s <= c.RUPTURE_STRAIN
    # F̃^T(σ) = F̃_p(l̃^M) cos α and the lengths close: l^T + l^M cos α = l^MT
    assert c.tendon_force(s) == pytest.approx(f, rel=1e-12, abs=1e-14)
    assert f == pytest.approx(c.passive_fiber_force(lm / L0M) * cos_a, rel=1e-14)
    assert c.tendon_length(s, L0T) + lm * cos_a == pytest.approx(lmt, abs=1e-15)


def test_passive_force_grows_with_stretch():
    forces = [passive_equilibrium(0.20 + d, L0M, L0T, W)[3] for d in (0.01, 0.02, 0.037, 0.06)]
    assert forces == sorted(forces) and forces[0] > 0.0


def test_passive_rupture_when_the_fiber_outpulls_the_tendon():
    _, _, _, f, outcome = passive_equilibrium(0.40, L0M, L0T, W)
    assert outcome == RUPTURE and math.isnan(f)


def test_loaded_geometry_steps_1_and_2():
    s, lm, cos_a, outcome = loaded_geometry(1.0, 0.21, L0T, W)
    assert outcome == OK
    assert s == pytest.approx((1.0 + 0.25) / 37.5)  # eq. 13
    lt = L0T * (1 + s)  # eq. 14
    assert lm == pytest.approx(math.sqrt((0.21 - lt) ** 2 + W**2))  # eq. 17
    assert cos_a == pytest.approx((0.21 - lt) / lm)
    assert loaded_geometry(3.6, 0.21, L0T, W)[3] == RUPTURE
    assert loaded_geometry(0.1, L0T, L0T, W)[3] == SLACK


@given(st.floats(0.01, 0.95), st.floats(0.6, 1.3), st.floats(-0.8, 0.8))
def test_activation_reproduces_the_force(a_true, l, v):
    """Make a force with a known activation, then solve for it: a comes back (≤ 1e-4)."""
    cos_a = math.sqrt(1.0 - (W / L0M) ** 2 / l**2)
    for model in (c.FV_HILL, c.FV_THESIS_EQ8):
        force = c.fiber_force(a_true, l, v, model) * cos_a
        a, saturated = solve_activation(force, l, cos_a, v, model)
        assert not saturated
        assert c.fiber_force(a, l, v, model) * cos_a == pytest.approx(force, rel=1e-7, abs=1e-9)
        if model == c.FV_HILL:  # linear below the cap: unique
            assert a == pytest.approx(a_true, abs=1e-4)


def test_activation_saturates():
    l, v = 1.0, 0.0
    cos_a = math.sqrt(1.0 - (W / L0M) ** 2)
    a, saturated = solve_activation(1.5 * cos_a, l, cos_a, v, c.FV_HILL)
    assert a == 1.0 and saturated
    a, saturated = solve_activation(0.0, l, cos_a, v, c.FV_HILL)
    assert a == 0.0 and not saturated
