"""Zajac's dimensionless fiber and tendon curves (thesis §4.2; docs/method.md §5).

Lengths are normalised by the optimal fiber length l0^M, velocities by the maximum
contraction velocity v0^M (positive when the fiber lengthens, as dl^M/dt in eq. 5 and 18),
forces by the maximum isometric force F0^M. All functions are scalar numba kernels: the same
code serves the batch estimator, the streaming estimator and the tests.
"""

from __future__ import annotations

import math

from numba import njit

# Tendon curve breakpoints (eq. 9): toe region up to 2 % strain, linear up to rupture at 10 %.
TOE_STRAIN = 0.02
RUPTURE_STRAIN = 0.1
MAX_TENDON_FORCE = 37.5 * RUPTURE_STRAIN - 0.25  # 3.5 F0: what a tendon can bear (thesis §4.1)

# The default force-velocity curve: Hill's hyperbola when shortening, a hyperbola rising to an
# eccentric plateau when lengthening, joined with equal slope at v = 0.
HILL_SHAPE = 0.25  # Hill's a/F0: F = (1 + v)/(1 - v/0.25) when shortening (Hill 1938)
ECCENTRIC_PLATEAU = 1.8
_ECC_C = (ECCENTRIC_PLATEAU - 1.0) / (1.0 + 1.0 / HILL_SHAPE)  # slope 1 + 1/A at v = 0

FV_HILL = 0
FV_THESIS_EQ8 = 1


@njit(cache=True)
def passive_fiber_force(l):
    """F̃_p(l̃): the fiber's nonlinear spring, zero below the optimal length.  # eq. 6"""
    if l > 1.0:
        return 4.0 * (l - 1.0) ** 2
    return 0.0


@njit(cache=True)
def force_length_shape(l):
    """The bracket of eq. 7 scaled by 0.95: active force-length at a = 1 before the cap."""
    return 0.95 * (math.exp(-((4.0 * l - 4.1) ** 2)) + 0.7 * math.exp(-((5.0 * l - 3.5) ** 2)))


@njit(cache=True)
def active_force_length(a, l):
    """F̃_a,iso(a, l̃) = min(1, 0.95 a [...]): the isometric active force.  # eq. 7"""
    return min(1.0, a * force_length_shape(l))


@njit(cache=True)
def force_velocity_hill(v):
    """F̃_v(ṽ), the default: 1 at ṽ = 0, 0 at ṽ ≤ −1, → 1.8 when lengthening fast.

    Shortening (ṽ < 0): Hill's hyperbola (1 + ṽ)/(1 − ṽ/0.25). Lengthening: (1.8 ṽ + c)/(ṽ + c)
    with c = 0.16, which has the same slope (5) at ṽ = 0. Never negative.
    """
    if v <= -1.0:
        return 0.0
    if v <= 0.0:
        return (1.0 + v) / (1.0 - v / HILL_SHAPE)
    return (ECCENTRIC_PLATEAU * v + _ECC_C) / (v + _ECC_C)


@njit(cache=True, error_model="numpy")  # A = 0 at some a: atan(±inf) = ±π/2 as in the print
def force_velocity_thesis_eq8(a, v):
    """F̃_a,dmp(a, ṽ) exactly as printed in the thesis.  # eq. 8

    Not a usable curve (docs/method.md §5): 1.378 at a = 1, ṽ = 0 and negative for small a.
    Kept so the print can be reproduced (option "thesis-eq8"); callers clamp the active force
    at 0.
    Undefined at a = 0 (sin(B a) = 0): returns 0 there.
    """
    if a <= 0.0:
        return 0.0
    b = 1.5
    c = 1.8 * b * a - math.pi / 2.0
    sba = math.sin(b * a)
    big_a = a * math.cos(b * a - c) * math.cos(-c) / sba
    d = 0.5 * a * (1.0 + math.sin(b * a - 2.0 * c)) / sba
    return math.atan((d - v) / big_a) / b + c


@njit(cache=True)
def active_fiber_force(a, l, v, fv_model):
    """F̃_a = F̃_a,iso · F̃_v, never negative.  # eq. 5"""
    if fv_model == FV_THESIS_EQ8:
        fv = force_velocity_thesis_eq8(a, v)
    else:
        fv = force_velocity_hill(v)
    if not fv > 0.0:  # also catches NaN from eq. 8's 0/0
        return 0.0
    return active_force_length(a, l) * fv


@njit(cache=True)
def fiber_force(a, l, v, fv_model):
    """F̃^M = F̃_p + F̃_a,iso F̃_v: total fiber force.  # eq. 3, 4"""
    return passive_fiber_force(l) + active_fiber_force(a, l, v, fv_model)


@njit(cache=True)
def tendon_force(strain):
    """F̃^T(σ): toe region, linear region, and zero past rupture (σ > 0.1).  # eq. 9"""
    if strain < 0.0:
        return 0.0
    if strain <= TOE_STRAIN:
        return 25.0 * strain
    if strain <= RUPTURE_STRAIN:
        return 37.5 * strain - 0.25
    return 0.0


@njit(cache=True)
def tendon_strain(force):
    """σ(F̃^T), the inverse of eq. 9; NaN where a tendon cannot carry the force.  # eq. 13"""
    if force < 0.0:
        return math.nan
    if force <= 25.0 * TOE_STRAIN:
        return force / 25.0
    if force <= MAX_TENDON_FORCE:
        return (force + 0.25) / 37.5
    return math.nan


@njit(cache=True)
def tendon_length(strain, slack_length):
    """l^T = l0^T (1 + σ), m.  # eq. 14"""
    return slack_length * (1.0 + strain)


@njit(cache=True)
def pennate_fiber_length(musculotendon_length, tendon_len, fiber_height):
    """l^M = sqrt((l^MT − l^T)² + W²) with the fiber height W constant, m.  # eq. 17"""
    along = musculotendon_length - tendon_len
    return math.sqrt(along * along + fiber_height * fiber_height)


@njit(cache=True)
def fiber_velocity(length_now, length_before, dt):
    """v^M(t) = (l^M(t) − l^M(t − Δt)) / Δt, backward difference.  # eq. 18"""
    return (length_now - length_before) / dt
