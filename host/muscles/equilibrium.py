"""Fiber-tendon equilibrium of one muscle (docs/method.md §5 "Passive state",
§6 steps 1, 4–5; thesis eq. 13-17).

Two questions are asked of a muscle at a known musculotendon length l^MT:
- passive: with a = 0, where do fiber and tendon balance, F̃^T(σ) = F̃_p(l̃^M) cos α?
- active: the tendon must carry a given force; what are σ, l^T and l^M?
Lengths in m, forces normalised by F0^M. Scalar numba kernels.
"""

from __future__ import annotations

import math

from numba import njit

from myoarm.host.muscles.curves import (
    RUPTURE_STRAIN,
    TOE_STRAIN,
    passive_fiber_force,
    pennate_fiber_length,
    tendon_force,
    tendon_length,
    tendon_strain,
)

# Outcome codes of the kernels below (the estimator maps them to MuscleFlag bits).
OK = 0
SLACK = 1  # path shorter than the tendon can be at this force: no fiber length exists
RUPTURE = 2  # the tendon would have to carry more than 3.5 F0 (strain > 10 %)

_STRAIN_TOL = 1e-15
_MAX_ITER = 100


@njit(cache=True)
def _passive_residual(strain, lmt, l0m, l0t, w):
    """h(σ) = F̃^T(σ) − F̃_p(l̃^M) cos α and dh/dσ; h rises monotonically with σ."""
    lt = tendon_length(strain, l0t)
    along = lmt - lt
    lm = math.sqrt(along * along + w * w)
    cos_a = along / lm
    ln = lm / l0m
    fp = passive_fiber_force(ln)
    # derivatives with respect to σ: d(along) = −l0T
    d_along = -l0t
    d_lm = along / lm * d_along
    d_cos = d_along * w * w / (lm * lm * lm)
    d_fp = 8.0 * (ln - 1.0) * d_lm / l0m if ln > 1.0 else 0.0
    slope = 25.0 if strain <= TOE_STRAIN else 37.5
    h = tendon_force(strain) - fp * cos_a
    dh = slope - (d_fp * cos_a + fp * d_cos)
    return h, dh


@njit(cache=True)
def passive_equilibrium(lmt, l0m, l0t, w):
    """Passive state (a = 0) at musculotendon length lmt: (σ, l^M, cos α, F̃^T, outcome).

    Solves F̃^T(σ) = F̃_p(l̃^M(σ)) cos α(σ) on σ ∈ [0, 0.1] by Newton's method kept inside a
    shrinking bracket (bisection when a step leaves it); h is monotone so the root is unique.
    """
    along0 = lmt - l0t
    if along0 <= 0.0:
        return 0.0, math.nan, math.nan, 0.0, SLACK
    lm0 = math.sqrt(along0 * along0 + w * w)
    if lm0 <= l0m:  # fiber at or below optimal length: no passive force, tendon at slack
        return 0.0, lm0, along0 / lm0, 0.0, OK
    lo = 0.0
    hi = RUPTURE_STRAIN
    h_hi, _ = _passive_residual(hi, lmt, l0m, l0t, w)
    if h_hi < 0.0:  # even at 10 % strain the fiber pulls harder than the tendon can bear
        return math.nan, math.nan, math.nan, math.nan, RUPTURE
    s = 0.0
    for _ in range(_MAX_ITER):
        h, dh = _passive_residual(s, lmt, l0m, l0t, w)
        if h == 0.0:
            break
        if h < 0.0:
            lo = s
        else:
            hi = s
        step = h / dh if dh > 0.0 else math.inf
        s_new = s - step
        if not (lo < s_new < hi):
            s_new = 0.5 * (lo + hi)
        if abs(s_new - s) <= _STRAIN_TOL or hi - lo <= _STRAIN_TOL:
            s = s_new
            break
        s = s_new
    lm = pennate_fiber_length(lmt, tendon_length(s, l0t), w)
    cos_a = (lmt - tendon_length(s, l0t)) / lm
    return s, lm, cos_a, passive_fiber_force(lm / l0m) * cos_a, OK


@njit(cache=True)
def loaded_geometry(force, lmt, l0t, w):
    """Tendon strain, fiber length and cos α when the tendon carries force F̃^T.

    Step 4 of docs/method.md §6 (eq. 13, 14) gives σ and l^T, step 5 (eq. 17) gives l^M. Returns
    (σ, l^M, cos α, outcome); RUPTURE when F̃^T > 3.5, SLACK when l^MT ≤ l^T.
    """
    strain = tendon_strain(force)
    if math.isnan(strain):
        return math.nan, math.nan, math.nan, RUPTURE
    lt = tendon_length(strain, l0t)
    along = lmt - lt
    if along <= 0.0:
        return strain, math.nan, math.nan, SLACK
    lm = pennate_fiber_length(lmt, lt, w)
    return strain, lm, along / lm, OK
