"""Static optimisation of one joint (docs/method.md §14): the tendon forces of the muscles pulling
the needed way that minimise Σ a_k², OpenSim's default criterion, with the same Zajac model as
the thesis estimator (elastic tendon, passive force, pennation).

Each muscle spans one joint, so the problem of a sample splits into one problem per joint.
Activating a muscle that pulls against the needed torque only raises the cost, so those stay
passive (a = 0); the muscles pulling the needed way share the rest. With one such muscle the
answer is the thesis estimator's (it alone carries the residual, eq. 16); with several the
optimum equalises their marginal costs d(a_k²)/dτ_k = μ (Lagrange): bisection on μ, and for
each μ bisection on each muscle's force. Scalar numba kernels, called per sample by kernel.py.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from myoarm.host.muscles.activation import solve_activation
from myoarm.host.muscles.curves import (
    MAX_TENDON_FORCE,
    TOE_STRAIN,
    force_velocity_hill,
    passive_fiber_force,
)
from myoarm.host.muscles.equilibrium import OK, loaded_geometry, passive_equilibrium
from myoarm.host.muscles.layout import (
    ARM,
    COS,
    D_ORIGIN,
    F0,
    FT,
    H_INSERTION,
    L0M,
    L0T,
    LM,
    LMT,
    R_INSERTION,
    R_ORIGIN,
    SIDE,
    STRAIN,
    V0,
    W,
)
from myoarm.host.muscles.paths import path_length_and_moment_arm

METHOD_THESIS = 0
METHOD_STATIC_OPT = 1
METHOD_STATIC_OPT_COUPLED = 2  # static_opt_coupled.py: one problem over all joints

_ITER = 100  # root-finding steps at most (bisection halvings, regula falsi steps)
_F_TOL = 1e-11  # of a muscle's force range: its share is solved to this
_MU_TOL = 1e-9  # relative: the marginal cost (the split is second-order in it; the torque is
#                 balanced exactly afterwards)
_DF = 1e-7  # F0: the step of the numeric marginal cost
_CANNOT = 2.0  # "activation" of a force the fiber cannot make (slack, rupture, above a = 1)


@njit(cache=True)
def activation_for(force, lmt, p, v, fv_model):
    """The activation at which muscle `p` carries normalised tendon force `force` at
    musculotendon length lmt and normalised fiber velocity v; _CANNOT above what a = 1 makes."""
    strain, lm, cos_a, outcome = loaded_geometry(force, lmt, p[L0T], p[W])
    if outcome != OK:
        return _CANNOT
    a, saturated = solve_activation(force, lm / p[L0M], cos_a, v, fv_model)
    return _CANNOT if saturated else a


@njit(cache=True)
def activation_slope(force, lmt, p, v):
    """(a, da/dF̃) of the default (Hill) curve at normalised tendon force `force`: a exactly as
    activation_for (the same operations, so the same bits: 1 at eq. 7's cap, _CANNOT above it
    or where the tendon cannot carry it); da/dF̃ the derivative of the uncapped branch
    a = (F̃/cos α − F̃_p)/(F̃_l F̃_v) (eq. 5–7, 9, 13, 14, 17), from the right at eq. 9's
    toe/linear joint and where the active part starts (at the passive force it is the rise
    of a, not 0). One pass: the slope reuses the force-length curve's two exponentials."""
    strain, lm, cos_a, outcome = loaded_geometry(force, lmt, p[L0T], p[W])
    if outcome != OK:
        return _CANNOT, 0.0
    ln = lm / p[L0M]
    needed = force / cos_a - passive_fiber_force(ln)  # as solve_activation
    e1 = math.exp(-((4.0 * ln - 4.1) ** 2))
    e2 = math.exp(-((5.0 * ln - 3.5) ** 2))
    shape = 0.95 * (e1 + 0.7 * e2)  # force_length_shape
    fv = force_velocity_hill(v)
    if needed <= 0.0:
        a = 0.0
    else:
        best = min(1.0, shape) * fv
        if needed > best:
            return _CANNOT, 0.0
        a = 1.0 if needed == best else needed / (shape * fv)
    if not shape * fv > 0.0:  # a fiber shortening at v0 or beyond, or far off its length
        return a, 0.0
    d_strain = 1.0 / 25.0 if force < 25.0 * TOE_STRAIN else 1.0 / 37.5  # eq. 13
    d_along = -p[L0T] * d_strain  # eq. 14
    d_ln = cos_a * d_along / p[L0M]  # eq. 17: dl^M = cos α d(along)
    w = p[W]
    d_cos = d_along * w * w / (lm * lm * lm)
    d_needed = 1.0 / cos_a - force * d_cos / (cos_a * cos_a)
    if ln > 1.0:
        d_needed -= 8.0 * (ln - 1.0) * d_ln  # eq. 6
    d_shape = 0.95 * (-8.0 * (4.0 * ln - 4.1) * e1 - 7.0 * (5.0 * ln - 3.5) * e2) * d_ln
    return a, (d_needed - needed * d_shape / shape) / (shape * fv)


@njit(cache=True)
def max_force(lo, lmt, p, v, fv_model):
    """The largest normalised tendon force the muscle makes at a ≤ 1 (from its passive `lo`)."""
    hi = MAX_TENDON_FORCE
    if activation_for(hi, lmt, p, v, fv_model) < _CANNOT:
        return hi
    for _ in range(_ITER):
        mid = 0.5 * (lo + hi)
        if activation_for(mid, lmt, p, v, fv_model) < _CANNOT:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True)
def _marginal(force, lo, hi, lmt, p, v, fv_model):
    """d(a²)/dF̃ at `force`, from points inside [lo, hi): at hi eq. 7's cap makes a jump to 1
    (more activation adds no force there), so the top end is approached from below."""
    b = min(hi - _DF, force + _DF)
    a = max(lo, min(force - _DF, b - _DF))
    if b <= a:
        return 0.0
    fa = activation_for(a, lmt, p, v, fv_model)
    fb = activation_for(b, lmt, p, v, fv_model)
    return (fb * fb - fa * fa) / (b - a)


@njit(cache=True)
def _falsi_point(a, b, g_a, g_b):
    """The next point of regula falsi in the bracket [a, b] (bisection when it falls out)."""
    c = b - g_b * (b - a) / (g_b - g_a)
    return c if a < c < b else 0.5 * (a + b)


@njit(cache=True)
def _illinois(a, b, g_a, g_b, c, g_c, side):
    """The bracket after evaluating g(c) = g_c, Illinois style: the end kept twice in a row has
    its value halved, so neither end stalls. Returns (a, b, g_a, g_b, side)."""
    if g_c < 0.0:
        if side == -1:
            g_b *= 0.5
        return c, b, g_c, g_b, -1
    if side == 1:
        g_a *= 0.5
    return a, c, g_a, g_c, 1


@njit(cache=True)
def _force_at(mu, lo, hi, lmt, p, v, fv_model, scale):
    """The force in [lo, hi] whose marginal cost per unit torque (d(a²)/dF̃ / scale) is mu:
    a root of an increasing function, by the Illinois variant of regula falsi."""
    g_hi = _marginal(hi, lo, hi, lmt, p, v, fv_model) / scale - mu
    if g_hi <= 0.0:
        return hi
    a, b = lo, hi
    g_a, g_b = _marginal(lo, lo, hi, lmt, p, v, fv_model) / scale - mu, g_hi
    if g_a >= 0.0:
        return lo
    side = 0
    for _ in range(_ITER):
        c = _falsi_point(a, b, g_a, g_b)
        g_c = _marginal(c, lo, hi, lmt, p, v, fv_model) / scale - mu
        if b - a <= _F_TOL * (hi - lo) or abs(g_c) <= _MU_TOL * mu:
            return c
        a, b, g_a, g_b, side = _illinois(a, b, g_a, g_b, c, g_c, side)
    return 0.5 * (a + b)


@njit(cache=True)
def _torque_at(mu, count, pullers, lo, hi, vel, scale, mp, out, n, fv_model, forces):
    """Σ scale·F̃ of the pullers at marginal cost mu (their forces into `forces`)."""
    total = 0.0
    for i in range(count):
        k = pullers[i]
        forces[i] = _force_at(mu, lo[i], hi[i], out[n, k, LMT], mp[k], vel[i], fv_model,
                              scale[i])
        total += scale[i] * forces[i]
    return total


@njit(cache=True)
def passive_fiber_length(p, theta):
    """l^M of muscle `p` in the passive state at its joint's angle theta (NaN where none)."""
    length, _ = path_length_and_moment_arm(theta, p[SIDE], p[R_ORIGIN], p[D_ORIGIN],
                                           p[R_INSERTION], p[H_INSERTION])
    _, lm, _, _, outcome = passive_equilibrium(length, p[L0M], p[L0T], p[W])
    return lm if outcome == OK else math.nan


@njit(cache=True)
def share(n, pullers, count, need, mp, out, fv_model, lm_before, dt):
    """Split torque `need` (N·m, > 0, in the pullers' direction) among out[n, pullers[:count]],
    which start in their passive state; writes their forces and loaded geometry. Returns False
    (every puller at a = 1: the least-violation answer) when they cannot make it.

    lm_before: each muscle's passive fiber length at the sample before (NaN: none), for the
    fiber velocity the split assumes (eq. 18 on the passive lengths; dt = 0: none)."""
    lo = np.empty(count)
    hi = np.empty(count)
    vel = np.empty(count)
    scale = np.empty(count)
    top = 0.0
    capacity = 0.0
    for i in range(count):
        k = pullers[i]
        p = mp[k]
        o = out[n, k]
        v = 0.0
        if dt > 0.0 and not math.isnan(lm_before[k]) and not math.isnan(o[LM]):
            v = (o[LM] - lm_before[k]) / dt / p[V0]
        vel[i] = v
        lo[i] = o[FT] / p[F0]
        hi[i] = max(lo[i], max_force(lo[i], o[LMT], p, v, fv_model))
        scale[i] = abs(o[ARM]) * p[F0]
        capacity += scale[i] * hi[i]
        top = max(top, _marginal(hi[i], lo[i], hi[i], o[LMT], p, v, fv_model) / scale[i])
    forces = np.empty(count)
    feasible = capacity >= need
    if not feasible:
        for i in range(count):
            forces[i] = hi[i]
    else:  # the marginal cost mu at which the shares add up to `need`: Illinois again
        a, b = 0.0, top
        s_a = _torque_at(a, count, pullers, lo, hi, vel, scale, mp, out, n, fv_model,
                         forces) - need
        s_b = capacity - need
        side = 0
        for _ in range(_ITER):
            if s_b - s_a <= 0.0 or b - a <= _MU_TOL * max(b, 1e-300):
                break
            c = _falsi_point(a, b, s_a, s_b)
            s_c = _torque_at(c, count, pullers, lo, hi, vel, scale, mp, out, n, fv_model,
                             forces) - need
            if abs(s_c) <= _MU_TOL * need:  # the rest is balanced exactly below
                a = b = c
                break
            a, b, s_a, s_b, side = _illinois(a, b, s_a, s_b, c, s_c, side)
        total = _torque_at(b, count, pullers, lo, hi, vel, scale, mp, out, n, fv_model, forces)
        # what the root finding leaves of the torque goes to the muscle with the most room
        best = 0
        for i in range(count):
            if hi[i] - forces[i] > hi[best] - forces[best]:
                best = i
        forces[best] = min(hi[best], max(lo[best], forces[best]
                                         + (need - total) / scale[best]))
    for i in range(count):
        k = pullers[i]
        o = out[n, k]
        o[FT] = forces[i] * mp[k][F0]
        strain, lm, cos_a, _ = loaded_geometry(forces[i], o[LMT], mp[k][L0T], mp[k][W])
        o[STRAIN] = strain
        o[LM] = lm
        o[COS] = cos_a
    return feasible
