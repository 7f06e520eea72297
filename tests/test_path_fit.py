"""Polynomial path fitting (docs/method.md §20): a polynomial path is found again exactly, a
smooth one within the tolerance, and the errors it reports are the errors there are."""

from __future__ import annotations

import numpy as np
import pytest

from myoarm.host.muscles.path_fit import design, exponents, fit_path, grids


def _samples(q, length, grad):
    return q, length(q), -grad(q)


def test_exponents_are_graded_and_complete():
    assert exponents(1, 3) == ((0,), (1,), (2,), (3,))
    assert exponents(2, 2) == ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
    assert len(exponents(2, 12)) == 91


def test_design_derivatives_are_the_derivatives():
    terms = exponents(2, 4)
    q = np.array([[0.3, -1.2], [2.0, 0.0], [0.0, 0.7]])
    values, deriv = design(terms, q)
    h = 1e-6
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = h
        numeric = (design(terms, q + dq)[0] - design(terms, q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(deriv[k], numeric, atol=1e-8)
    assert values[1, 0] == 1.0 and values[2, 1] == 0.0  # 0**0 = 1, 0**1 = 0


def test_a_polynomial_path_is_found_exactly():
    def length(q):
        return 0.3 - 0.02 * q[:, 0] + 0.01 * q[:, 0] * q[:, 1] ** 2

    def grad(q):
        return np.stack([-0.02 + 0.01 * q[:, 1] ** 2, 0.02 * q[:, 0] * q[:, 1]], axis=1)

    fit_q, check_q = grids([-1.5, 0.0], [3.1, 2.2])
    fit = fit_path(_samples(fit_q, length, grad), _samples(check_q, length, grad))
    assert fit.met and fit.degree == 3
    assert fit.length_error < 1e-12 and fit.arm_error < 1e-12


def test_a_smooth_path_fits_within_the_tolerance_and_a_kink_does_not():
    fit_q, check_q = grids([0.0], [2.2])

    def smooth(q):
        return 0.2 + 0.02 * np.sin(q[:, 0])

    def smooth_grad(q):
        return (0.02 * np.cos(q[:, 0]))[:, None]

    fit = fit_path(_samples(fit_q, smooth, smooth_grad), _samples(check_q, smooth, smooth_grad))
    assert fit.met and fit.degree <= 8
    values, deriv = design(fit.exponents, check_q)
    assert np.abs(values @ np.array(fit.coefficients) - smooth(check_q)).max() \
        == pytest.approx(fit.length_error)

    def kinked(q):  # a moment arm with a corner at 0.8 rad, as a wrap surface engaging makes
        return 0.2 - 0.02 * q[:, 0] - 0.01 * np.maximum(q[:, 0] - 0.8, 0.0) ** 2

    def kinked_grad(q):
        return (-0.02 - 0.02 * np.maximum(q[:, 0] - 0.8, 0.0))[:, None]

    fit = fit_path(_samples(fit_q, kinked, kinked_grad), _samples(check_q, kinked, kinked_grad))
    assert not fit.met and fit.arm_error > 1e-4


def test_a_jump_in_the_sampled_path_is_found_and_a_corner_is_not():
    from myoarm.host.muscles.path_fit import JUMP_M, find_jumps

    x = np.linspace(-1.0, 1.0, 41)
    corner = 0.2 + 0.02 * np.maximum(x - 0.3, 0.0) ** 2  # a wrap corner: r's slope jumps
    r = -0.04 * np.maximum(x - 0.3, 0.0)
    assert find_jumps([x], corner, r[:, None]) == ()
    step = corner + np.where(x > 0.52, 2e-3, 0.0)  # and a 2 mm step between 0.5 and 0.55
    (jump,) = find_jumps([x], step, r[:, None])
    assert (jump.joint, jump.lower, jump.upper) == (0, x[30], x[31])
    assert jump.size_m == pytest.approx(2e-3, abs=1e-6) and jump.size_m > JUMP_M
    # two joints: the step along the first at every value of the second, named once
    y = np.linspace(0.0, 2.0, 9)
    lengths = step[:, None] + 0.01 * y[None, :]
    arms = np.stack([np.repeat(r[:, None], y.size, 1), np.full((x.size, y.size), -0.01)], -1)
    (jump,) = find_jumps([x, y], lengths, arms)
    assert (jump.joint, jump.lower) == (0, x[30])
