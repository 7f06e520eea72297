"""Belly shape and colour (eq. 19-24): known values and volume conservation."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from myoarm.host.muscles import shape


def test_thesis_muscle_rest_shape():
    # F0 = 392 N → S0 = 392 / 34.3 = 11.43 cm² (eq. 19); r_b0 = sqrt(S0/π) = 1.907 cm (eq. 20)
    s0 = shape.rest_cross_section(392.0)
    assert s0 == pytest.approx(11.428571e-4, rel=1e-6)
    rb0 = shape.rest_minor_radius(s0)
    assert rb0 == pytest.approx(math.sqrt(11.428571e-4 / math.pi), rel=1e-6)
    # V = (4/3) π r_a0 r_b0² = (2/3) l0 S0 (eq. 21)
    v = shape.belly_volume(0.07, 392.0)
    assert v == pytest.approx(4 / 3 * math.pi * 0.035 * rb0**2, rel=1e-12)
    # at the optimal length the rest radii come back (eq. 22, 23)
    ra, rb = shape.belly_radii(0.07, 0.07, 392.0)
    assert ra == pytest.approx(0.035) and rb == pytest.approx(rb0, rel=1e-12)


@given(st.floats(0.02, 0.2), st.floats(0.03, 0.12), st.floats(50.0, 2000.0))
def test_volume_is_conserved(lm, l0, f0):
    ra, rb = shape.belly_radii(lm, l0, f0)
    assert 4 / 3 * math.pi * ra * rb**2 == pytest.approx(shape.belly_volume(l0, f0), rel=1e-12)
    assert ra == pytest.approx(lm / 2)


def test_shortening_fattens():
    ra, rb = shape.belly_radii(np.array([0.05, 0.07, 0.09]), 0.07, 392.0)
    assert np.all(np.diff(ra) > 0) and np.all(np.diff(rb) < 0)


def test_colour_eq24():
    np.testing.assert_array_equal(shape.activation_colour(0.0), [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(shape.activation_colour(1.0), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(shape.activation_colour([0.25]), [[1.0, 0.75, 0.75]])
    np.testing.assert_array_equal(shape.activation_colour(1.5), [1.0, 0.0, 0.0])
    assert np.isnan(shape.activation_colour(np.nan)).all()
