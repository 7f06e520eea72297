"""A musculotendon path fitted as a function of the joint angles it crosses (docs/method.md
§20, "Import"), as the arm file's function-based paths (formats.md, "Arm in 3-D"): a polynomial
l^MT(q) = Σ_t c_t Π_k q_k^e_tk (eq. P1), or a tensor-product cubic spline on a regular grid
(eq. P3, fit_spline); moment arms r_k = −∂l^MT/∂q_k.

The coefficients are the least-squares fit of lengths and moment arms together (both in m) on a
grid over the crossed joints' ranges, for all terms of total degree ≤ D; D grows until the
largest error on a second, interleaved grid is within the tolerance in both length and moment
arm (or D reaches its limit: the degree with the smallest error is kept, unmet).
Least squares, not the smallest largest error: at a corner in a moment arm (where a path
starts to wrap round a surface) least squares keeps the error near the corner, minimax spreads
it over the range. No polynomial follows such a corner; a spline's error there shrinks with its
grid step, so fit_spline halves the step along each joint until the check grid (the cells'
centres) is within the tolerance. numpy only: the samples come from wherever the path is known
(the importer: OpenSim).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from myoarm.host.model.arm import PolynomialPath, SplinePath
from myoarm.host.muscles.paths import function_path

MAX_DEGREE = 12  # the arm file's limit on an exponent
FIT_POINTS = {1: 161, 2: 33, 3: 11}  # grid points per crossed joint for the fit
TOLERANCE_M = 1e-4  # in length and in moment arm
SPLINE_START = 8  # grid intervals per crossed joint of the first spline tried
SPLINE_MAX_POINTS = {1: 257, 2: 65, 3: 17}  # per crossed joint; beyond: the finest kept
# the check samples a spline's error at two points per cell and joint; its largest error lies
# between them (arm26's BRA: 9.9e-5 m there, 1.3e-4 m on another grid): refine to this share
SPLINE_MARGIN = 0.5
POLYNOMIAL, SPLINE = "polynomial", "spline"
# m: a length change between neighbouring fit samples this far from what their moment arms
# give (trapezoid rule) is a jump, not a corner: at a wrap corner the rule is off by ~1e-5 m
JUMP_M = 5e-4


@dataclass(frozen=True)
class PathJump:
    """Where the sampled path's length jumps: along crossed joint `joint` (its index among the
    crossed joints), between angles `lower` and `upper` (rad, neighbouring fit samples), by
    `size_m` (the largest over the other joints' samples, signed)."""

    joint: int
    lower: float
    upper: float
    size_m: float


@dataclass(frozen=True)
class PathFit:
    exponents: tuple[tuple[int, ...], ...]  # term t's exponent of each crossed joint
    coefficients: tuple[float, ...]  # c_t, m
    degree: int  # D, the largest total degree
    length_error: float  # m: the largest |l^MT − fit| on the check grid
    arm_error: float  # m: the largest |r − fit| on the check grid, any crossed joint
    tolerance: float  # m
    met: bool  # both errors within the tolerance
    kind: str = POLYNOMIAL  # or SPLINE: then exponents, coefficients are empty, degree 3
    spline: SplinePath | None = None
    jumps: tuple[PathJump, ...] = ()  # the sampled path's own jumps (find_jumps)

    @property
    def path(self) -> PolynomialPath | SplinePath:
        """The fitted path as the arm model holds it."""
        if self.spline is not None:
            return self.spline
        return PolynomialPath(self.exponents, self.coefficients)

    def describe(self) -> str:
        """'degree 7' or 'cubic spline on 65 × 33 points (1.72°, 4.06° apart)'."""
        if self.spline is None:
            return f"degree {self.degree}"
        return (f"cubic spline on {' × '.join(str(n) for n in self.spline.shape)} points ("
                + ", ".join(f"{np.degrees(h):.3g}°" for h in self.spline.step) + " apart)")


def exponents(d: int, degree: int) -> tuple[tuple[int, ...], ...]:
    """Every exponent tuple of d joints with total degree ≤ degree, by degree, then lexically."""
    terms = [e for e in itertools.product(range(degree + 1), repeat=d) if sum(e) <= degree]
    return tuple(sorted(terms, key=lambda e: (sum(e), tuple(-x for x in e))))


def design(terms, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values (N, T) of each term at q (N, d), and their derivatives (d, N, T) per joint."""
    e = np.array(terms, dtype=np.int64)  # (T, d)
    powers = q[:, None, :] ** e[None, :, :]  # (N, T, d); 0**0 = 1
    values = powers.prod(axis=2)
    lower = np.where(e > 0, q[:, None, :] ** np.maximum(e - 1, 0)[None], 0.0) * e[None]
    deriv = np.empty((q.shape[1],) + values.shape)
    for k in range(q.shape[1]):
        others = np.delete(powers, k, axis=2).prod(axis=2)
        deriv[k] = lower[:, :, k] * others
    return values, deriv


def grids(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The fit grid (corners included) and the check grid between its points, (N, d) each."""
    d = len(lower)
    n = FIT_POINTS.get(d, 7)
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(lower, upper, strict=True)]
    mids = [0.5 * (a[1:] + a[:-1]) for a in axes]
    return (np.array(list(itertools.product(*axes))), np.array(list(itertools.product(*mids))))


def _solve(terms, q, lengths, arms) -> np.ndarray:
    values, deriv = design(terms, q)
    a = np.vstack([values, *(-deriv)])  # lengths, then −∂/∂q_k = r_k for each joint
    y = np.concatenate([lengths, *arms.T])
    scale = np.abs(a).max(axis=0)  # columns of q^e span many decades
    scale[scale == 0.0] = 1.0
    return np.linalg.lstsq(a / scale, y, rcond=None)[0] / scale


def _errors(terms, c, q, lengths, arms) -> tuple[float, float]:
    values, deriv = design(terms, q)
    return (float(np.abs(values @ c - lengths).max()),
            float(max(np.abs(-deriv[k] @ c - arms[:, k]).max() for k in range(q.shape[1]))))


def fit_path(fit: tuple[np.ndarray, np.ndarray, np.ndarray],
             check: tuple[np.ndarray, np.ndarray, np.ndarray], *,
             tolerance: float = TOLERANCE_M, max_degree: int = MAX_DEGREE) -> PathFit:
    """Fit (q (N, d), l^MT (N,), r (N, d)) and check on the second set; the lowest degree that
    meets the tolerance, else the fit with the smallest worse error."""
    d = fit[0].shape[1]
    best = None
    for degree in range(1, max_degree + 1):
        terms = exponents(d, degree)
        if len(terms) > fit[0].shape[0] * (d + 1):
            break
        result = _result(terms, _solve(terms, *fit), check, degree, tolerance)
        if result.met:
            best = result
            break
        if best is None or _worst(result) < _worst(best):
            best = result
    return best


def _worst(fit: PathFit) -> float:
    return max(fit.length_error, fit.arm_error)


def _result(terms, c, check, degree: int, tolerance: float) -> PathFit:
    err_l, err_r = _errors(terms, c, *check)
    return PathFit(terms, tuple(float(x) for x in c), degree, err_l, err_r, tolerance,
                   max(err_l, err_r) <= tolerance)


Sampler = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # q (N, d) → l (N,), r (N, d)


def _along(mats, a: np.ndarray) -> np.ndarray:
    """`a` with mats[k] applied along its axis k."""
    for k, m in enumerate(mats):
        a = np.moveaxis(np.tensordot(m, a, axes=(1, k)), 0, k)
    return a


def _spline_values(axes, fit_axes, lengths, arms, weight: float) -> np.ndarray:
    """The grid values v of the spline (nodes `axes`) minimising Σ (l − L)² + weight Σ_k
    (r_k − R_k)² over the fit samples (the grid `fit_axes`; lengths, arms[..., k] on it). The
    normal matrix is G ⊗ … ⊗ G + weight Σ_k (… ⊗ G'_k ⊗ …) with G_k = B_kᵀB_k, G'_k the same of
    the derivative: G_k's and G'_k's joint eigenvectors X_k make it diagonal, 1 + weight Σ_k λ_k
    (docs/method.md §20)."""
    from scipy.interpolate import CubicSpline
    from scipy.linalg import eigh

    basis, slope, xs, lam = [], [], [], []
    for x, s in zip(axes, fit_axes, strict=True):
        unit = CubicSpline(x, np.eye(len(x)), bc_type="not-a-knot")
        b, b1 = unit(s), unit(s, 1)
        w, vec = eigh(b1.T @ b1, b.T @ b)
        basis.append(b.T)
        slope.append(b1.T)
        xs.append(vec)
        lam.append(w)
    rhs = _along(basis, lengths)
    for k in range(len(axes)):
        rhs = rhs - weight * _along([slope[j] if j == k else basis[j]
                                     for j in range(len(axes))], arms[..., k])
    denom = 1.0 + weight * sum(np.meshgrid(*lam, indexing="ij"))
    return _along(xs, _along([x.T for x in xs], rhs) / denom)


def fit_spline(sample: Sampler, lower, upper, *, tolerance: float = TOLERANCE_M,
               max_points: int | None = None, weight: float = 1.0) -> PathFit:
    """The tensor-product not-a-knot cubic spline on a regular grid over [lower, upper]
    (eq. P3; its moment arms are its own derivative, eq. P4) fitted by least squares to the
    lengths and moment arms sampled at its points and half-way between them (`weight` on the
    moment arms); checked half-way between those samples. From SPLINE_START intervals per
    joint the step is halved along every joint whose moment arm misses SPLINE_MARGIN × the
    tolerance (along all when only the length misses) until both are within it or the grid
    would pass max_points per joint: then the finest is kept (met when within the tolerance).
    A path whose length or moment arm jumps (OpenSim's wrapping does, at some poses) keeps an
    error near the jump that no grid removes; away from it the finest grid is the closest."""
    d = len(lower)
    top = max_points or SPLINE_MAX_POINTS.get(d, 17)
    intervals = [SPLINE_START] * d
    while True:
        axes = [np.linspace(lo, hi, n + 1) for lo, hi, n in zip(lower, upper, intervals,
                                                                 strict=True)]
        fit_axes = [np.linspace(a[0], a[-1], 2 * len(a) - 1) for a in axes]
        check_axes = [0.5 * (a[1:] + a[:-1]) for a in fit_axes]
        shape = tuple(len(a) for a in fit_axes)
        lengths, arms = sample(np.array(list(itertools.product(*fit_axes))))
        values = _spline_values(axes, fit_axes, lengths.reshape(shape),
                                arms.reshape(shape + (d,)), weight)
        spline = SplinePath(tuple(float(a[0]) for a in axes),
                            tuple(float(a[1] - a[0]) for a in axes),
                            tuple(len(a) for a in axes), tuple(float(v) for v in values.ravel()))
        check = np.array(list(itertools.product(*check_axes)))
        want_l, want_r = sample(check)
        got_l, got_r = function_path(spline, check)
        err_l = float(np.abs(got_l - want_l).max())
        err_k = np.abs(got_r - want_r).max(axis=0)
        err_r = float(err_k.max())
        fit = PathFit((), (), 3, err_l, err_r, tolerance, max(err_l, err_r) <= tolerance,
                      SPLINE, spline)
        aim = SPLINE_MARGIN * tolerance
        finer = [k for k in range(d) if err_k[k] > aim] or list(range(d))
        if max(err_l, err_r) <= aim or any(2 * intervals[k] + 1 > top for k in finer):
            return fit
        for k in finer:
            intervals[k] *= 2


def find_jumps(axes, lengths: np.ndarray, arms: np.ndarray) -> tuple[PathJump, ...]:
    """The jumps of a path sampled on the grid `axes` (a 1-D array of angles per crossed
    joint; lengths (n_1, …, n_d), arms (n_1, …, n_d, d)): neighbours along a joint whose
    length change misses −(r_a + r_b)/2 · Δq by more than JUMP_M. A continuous path (which
    every fit is) cannot follow them."""
    jumps = []
    for k, x in enumerate(axes):
        dq = np.diff(x)
        change = np.moveaxis(np.diff(lengths, axis=k), k, -1)
        r = np.moveaxis(arms[..., k], k, -1)
        miss = (change + 0.5 * (r[..., 1:] + r[..., :-1]) * dq).reshape(-1, dq.size)
        worst = np.take_along_axis(miss, np.abs(miss).argmax(axis=0)[None], 0)[0]
        jumps += [PathJump(k, float(x[i]), float(x[i + 1]), float(worst[i]))
                  for i in np.flatnonzero(np.abs(worst) > JUMP_M)]
    return tuple(jumps)


def fit_any(sample: Sampler, lower, upper, kind: str = "auto", *,
            tolerance: float = TOLERANCE_M) -> PathFit:
    """`kind` polynomial (fit_path on its grids), spline (fit_spline), or auto: the polynomial
    where it meets `tolerance`, else the spline where it does, else the one whose larger error
    is the smaller (a path that jumps, as OpenSim's does at some poses, defeats both). The
    fit carries the jumps find_jumps sees on the polynomial's fit grid."""
    fit_q, check_q = grids(lower, upper)
    fit_samples = sample(fit_q)
    d = len(lower)
    axes = [np.unique(fit_q[:, k]) for k in range(d)]
    shape = tuple(a.size for a in axes)
    jumps = find_jumps(axes, fit_samples[0].reshape(shape), fit_samples[1].reshape(shape + (d,)))
    chosen = None
    if kind != SPLINE:
        poly = fit_path((fit_q, *fit_samples), (check_q, *sample(check_q)))
        if kind == POLYNOMIAL or _worst(poly) <= tolerance:
            chosen = poly
    if chosen is None:
        spline = fit_spline(sample, lower, upper, tolerance=tolerance)
        best = (kind == SPLINE or _worst(spline) <= tolerance or _worst(spline) < _worst(poly))
        chosen = spline if best else poly
    return dataclasses.replace(chosen, jumps=jumps)
