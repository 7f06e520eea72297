"""Spline muscle paths (docs/method.md §20 eq. P3–P4, docs/formats.md "Arm in 3-D"): a spline
of a cubic is that cubic, derivative too, inside and beyond the grid; its moment arms are its
own −∂l/∂q; the estimator's kernels read the same numbers; fit_spline meets the tolerance where
a polynomial cannot (a corner in the moment arm); the arm-file keys and their errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from myoarm.host.config import load_arm
from myoarm.host.errors import ConfigError
from myoarm.host.model.arm import SplinePath
from myoarm.host.muscles.path_fit import fit_any, fit_path, fit_spline, grids
from myoarm.host.muscles.paths import function_path


def _grid(lower, step, shape) -> np.ndarray:
    return np.array(list(itertools.product(*(lo + h * np.arange(n) for lo, h, n in
                                             zip(lower, step, shape, strict=True)))))


def _spline_of(f, lower, step, shape) -> SplinePath:
    return SplinePath(tuple(lower), tuple(step), tuple(shape), tuple(f(_grid(lower, step, shape))))


def _cubic(q):  # cubic in each joint: a tensor-product not-a-knot spline holds it exactly
    x, y = q[:, 0], q[:, 1]
    return 0.2 + 0.01 * x - 0.003 * x ** 2 * y + 0.002 * y ** 3 + 0.001 * x ** 3 * y ** 3


def _cubic_arms(q):
    x, y = q[:, 0], q[:, 1]
    return -np.stack([0.01 - 0.006 * x * y + 0.003 * x ** 2 * y ** 3,
                      -0.003 * x ** 2 + 0.006 * y ** 2 + 0.003 * x ** 3 * y ** 2], axis=1)


def test_a_spline_of_a_cubic_is_the_cubic_and_its_derivative():
    path = _spline_of(_cubic, (-1.0, 0.0), (0.3, 0.25), (6, 7))
    q = np.array([[-1.0, 0.0], [0.5, 1.5], [-0.13, 0.61], [0.2, 0.0],
                  [-1.4, -0.3], [0.9, 2.2]])  # a grid point, inside, on an edge, beyond
    length, arms = function_path(path, q)
    np.testing.assert_allclose(length, _cubic(q), rtol=0, atol=1e-13)  # rounding
    np.testing.assert_allclose(arms, _cubic_arms(q), rtol=0, atol=1e-12)


def test_one_joint_known_values():
    # l = 0.3 − 0.02 q + 0.005 q³ through 4 points q = 0, 0.5, 1, 1.5 (the fewest allowed)
    path = _spline_of(lambda q: 0.3 - 0.02 * q[:, 0] + 0.005 * q[:, 0] ** 3, (0.0,), (0.5,), (4,))
    length, arms = function_path(path, np.array([[0.7]]))
    assert length[0] == pytest.approx(0.3 - 0.014 + 0.005 * 0.343, abs=1e-15)
    assert arms[0, 0] == pytest.approx(0.02 - 0.015 * 0.49, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), d=st.integers(1, 3))
def test_moment_arms_are_the_negative_finite_difference(seed, d):
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(4, 9, d))
    lower = tuple(float(v) for v in rng.uniform(-1.0, 0.0, d))
    step = tuple(float(v) for v in rng.uniform(0.1, 0.5, d))
    path = SplinePath(lower, step, shape,
                      tuple(float(v) for v in rng.normal(0.3, 0.01, int(np.prod(shape)))))
    upper = np.array(lower) + np.array(step) * (np.array(shape) - 1)
    q = rng.uniform(np.array(lower) - 0.2, upper + 0.2, (5, d))
    _, arms = function_path(path, q)
    h = 1e-6  # a cubic per cell: central differences are exact but for rounding (~1e-10)
    for k in range(d):
        dq = np.zeros(d)
        dq[k] = h
        # inside one cell each side: move q off the cell walls where the slope's slope jumps
        base = q.copy()
        u = (base[:, k] - lower[k]) / step[k]
        near = np.abs(u - np.round(u)) < 1e-4
        base[near, k] += 1e-3 * step[k]
        _, at = function_path(path, base)
        fd = -(function_path(path, base + dq)[0] - function_path(path, base - dq)[0]) / (2 * h)
        np.testing.assert_allclose(at[:, k], fd, rtol=0, atol=1e-8)
    assert arms.shape == (5, d)


def _kinked(q):  # a moment arm with a corner, as where a path starts to wrap
    x = q[:, 0]
    return 0.25 - 0.01 * x + 0.02 * np.maximum(x - 0.8, 0.0) ** 2, \
        -(-0.01 + 0.04 * np.maximum(x - 0.8, 0.0))[:, None]


def test_fit_spline_follows_a_corner_no_polynomial_follows():
    fit_q, check_q = grids([0.0], [2.2])
    poly = fit_path((fit_q, *_kinked(fit_q)), (check_q, *_kinked(check_q)))
    assert not poly.met  # the premise: degree 12 misses 1e-4 m at the corner
    fit = fit_spline(_kinked, [0.0], [2.2])
    assert fit.met and fit.kind == "spline" and fit.spline.shape[0] > 9
    q = np.linspace(-0.1, 2.3, 2001)[:, None]  # not the check grid, and a little beyond
    length, arms = function_path(fit.spline, q)
    want_l, want_r = _kinked(q)
    inside = (q[:, 0] >= 0.0) & (q[:, 0] <= 2.2)
    assert np.abs(length - want_l)[inside].max() <= 1e-4
    assert np.abs(arms - want_r)[inside].max() <= 1e-4


def test_fit_any_keeps_a_polynomial_that_meets_the_tolerance():
    def smooth(q):
        return 0.3 + 0.01 * np.sin(q[:, 0]), -0.01 * np.cos(q[:, 0])[:, None]

    assert fit_any(smooth, [0.0], [2.0]).kind == "polynomial"
    assert fit_any(_kinked, [0.0], [2.2]).kind == "spline"
    assert fit_any(_kinked, [0.0], [2.2], "polynomial").kind == "polynomial"
    assert fit_any(smooth, [0.0], [2.0], "spline").kind == "spline"


ARM = """
name = "one"
tip = "t"
tip_position_m = [0.0, 0.0, -0.3]
[[joints]]
name = "j"
min_deg = 0.0
max_deg = 120.0
axis = [1.0, 0.0, 0.0]
position_m = [0.0, 0.0, -0.1]
[[links]]
name = "upper"
length_m = 0.3
radius_m = 0.02
mass_kg = 1.0
[[muscles]]
name = "m"
joints = ["j"]
path_kind = "spline"
path_grid_lower_rad = [0.0]
path_grid_step_rad = [0.5]
path_grid_shape = [5]
path_values_m = [0.30, 0.29, 0.28, 0.27, 0.26]
path_points = [
  { link = "base", at_m = [0.0, 0.02, 0.0] },
  { link = "upper", at_m = [0.0, 0.02, -0.1] },
]
max_isometric_force_n = 100.0
optimal_fiber_length_m = 0.1
tendon_slack_length_m = 0.15
pennation_deg = 0.0
max_contraction_velocity_l0_per_s = 10.0
"""


def _arm_text() -> str:
    base = '[[joints]]\nname = "base_weld"\nfixed = true\nangle_deg = 0.0\n' \
        '[[links]]\nname = "base"\nlength_m = 0.1\nradius_m = 0.02\nmass_kg = 0.0\n'
    head, rest = ARM.split("[[joints]]", 1)
    return head + base + "[[joints]]" + rest


def test_the_arm_file_keys_load_and_evaluate(tmp_path):
    f = tmp_path / "one.toml"
    f.write_text(_arm_text())
    arm = load_arm(f)
    m = arm.muscles[0]
    assert isinstance(m.path, SplinePath) and m.path.shape == (5,)
    length, arms = function_path(m.path, np.array([[1.0], [0.25]]))
    # the values are linear in q: the spline is that line, r = 0.02 m
    np.testing.assert_allclose(length, [0.28, 0.295], atol=1e-15)
    np.testing.assert_allclose(arms[:, 0], [0.02, 0.02], atol=1e-15)


@pytest.mark.parametrize("edit, key", [
    (("path_grid_shape = [5]", "path_grid_shape = [6]"), "muscles[0].path_values_m"),
    (("path_grid_shape = [5]", "path_grid_shape = [3]"), "muscles[0].path_grid_shape"),
    (("path_grid_step_rad = [0.5]", "path_grid_step_rad = [0.5, 0.5]"),
     "muscles[0].path_grid_step_rad"),
    (('path_kind = "spline"\n', 'path_kind = "spline"\npath_coefficients_m = [0.3]\n'),
     "muscles[0].path_coefficients_m"),
    (("path_values_m = [0.30, 0.29, 0.28, 0.27, 0.26]\n", ""), "muscles[0].path_values_m"),
    (("0.30, 0.29", "-0.30, 0.29"), "muscles[0].path_values_m"),
])
def test_bad_spline_keys_are_named(tmp_path, edit, key):
    f = tmp_path / "one.toml"
    f.write_text(_arm_text().replace(*edit))
    with pytest.raises(ConfigError) as err:
        load_arm(f)
    assert key in str(err.value), str(err.value)
    assert "\n" not in str(err.value)


def test_the_estimator_kernels_read_the_same_path(tmp_path):
    """kernel_general.all_paths (estimate, streaming, static-opt) and muscle_lengths_and_arms
    (opensim-so) give function_path's numbers for a spline muscle."""
    from myoarm.host.muscles.general import pack_general
    from myoarm.host.muscles.kernel_general import SPLINE, all_paths
    from myoarm.host.muscles.paths import MAX_EXPONENT, muscle_lengths_and_arms

    f = tmp_path / "one.toml"
    f.write_text(_arm_text().replace("0.30, 0.29, 0.28, 0.27, 0.26",
                                     "0.30, 0.291, 0.284, 0.27, 0.262"))
    arm = load_arm(f)
    p = pack_general(arm)
    assert p.kind[0] == SPLINE
    nj = len(arm.joints)
    q = np.array([[-0.2], [0.4], [1.3], [2.1]])
    want_l, want_r = function_path(arm.muscles[0].path, q)
    lengths, arms = muscle_lengths_and_arms(arm, q)
    np.testing.assert_array_equal(lengths[:, 0], want_l)
    np.testing.assert_array_equal(arms[:, 0, 0], want_r[:, 0])
    for n, qn in enumerate(q):
        theta = p.fixed_angles.copy()
        theta[p.moving] = qn
        out_l, out_r = np.empty(1), np.empty((1, nj))
        all_paths(p.mp, p.kind, p.mjoint, p.ex, p.co, p.start, p.pj, p.pd, p.sg, p.tb, p.tstart,
                  theta, out_l, out_r, np.empty(nj), np.empty((nj, MAX_EXPONENT + 1)),
                  np.empty(nj))
        assert out_l[0] == pytest.approx(want_l[n], abs=1e-15)
        assert out_r[0, p.moving[0]] == pytest.approx(want_r[n, 0], abs=1e-15)
