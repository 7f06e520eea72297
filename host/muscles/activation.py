"""Step 7 of docs/method.md §6 (step 3 of thesis §4.3): the activation at which the fiber
makes the tendon's force.

Solve F̃^M(a, l̃^M, ṽ^M) cos α = F̃^T for a ∈ [0, 1]. The thesis scans a down from 1 in steps
of 0.001; here the default (Hill) curve is linear in a below the cap of eq. 7, so a has a
closed form, and the printed eq. 8 (where F̃_v depends on a) gets a scan to bracket the
largest admissible a followed by bisection to 1e-9.
"""

from __future__ import annotations

from numba import njit

from myoarm.host.muscles.curves import (
    FV_THESIS_EQ8,
    active_fiber_force,
    force_length_shape,
    force_velocity_hill,
    passive_fiber_force,
)

_SCAN_STEP = 0.01
_BISECT_TOL = 1e-9


@njit(cache=True)
def solve_activation(force, fiber_len_norm, cos_alpha, velocity_norm, fv_model):
    """(a, saturated) such that the fiber produces tendon force `force` (normalised)."""
    needed = force / cos_alpha - passive_fiber_force(fiber_len_norm)  # active part, F0 units
    if needed <= 0.0:
        return 0.0, False
    if fv_model == FV_THESIS_EQ8:
        return _solve_eq8(needed, fiber_len_norm, velocity_norm)
    fv = force_velocity_hill(velocity_norm)
    shape = force_length_shape(fiber_len_norm)
    best = min(1.0, shape) * fv  # what a = 1 can make (eq. 7's cap at 1)
    if needed >= best:
        return 1.0, needed > best
    return needed / (shape * fv), False  # below the cap eq. 7 is linear in a


@njit(cache=True)
def _solve_eq8(needed, l, v):
    """Largest a with active force ≤ needed (the thesis's scan), refined by bisection."""
    top = active_fiber_force(1.0, l, v, FV_THESIS_EQ8)
    if top <= needed:
        return 1.0, top < needed
    hi = 1.0
    lo = hi - _SCAN_STEP
    while lo > 0.0 and active_fiber_force(lo, l, v, FV_THESIS_EQ8) > needed:
        hi = lo
        lo -= _SCAN_STEP
    if lo <= 0.0:
        lo = 0.0  # the active force is 0 at a = 0, below any positive need
    while hi - lo > _BISECT_TOL:
        mid = 0.5 * (lo + hi)
        if active_fiber_force(mid, l, v, FV_THESIS_EQ8) > needed:
            hi = mid
        else:
            lo = mid
    return lo, False
