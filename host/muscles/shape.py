"""Muscle belly shape and colour (thesis §5.1, eq. 19-24; docs/method.md §7).

The belly is a spheroid along the muscle line whose volume stays that of the rest state:
r_a = l^M / 2 along the line, r_b across it. Vectorised numpy: the renderer calls these on
all muscles of all frames at once.
"""

from __future__ import annotations

import numpy as np

G_THESIS = 9.8  # m/s², the thesis's kgf conversion
MAX_STRESS_KGF_PER_CM2 = 3.5  # maximum isometric stress (thesis §4.1)


def rest_cross_section(max_isometric_force):
    """S0^M = F0^M / (3.5 × 9.8) cm² with F0 in N; returned in m².  # eq. 19"""
    return np.asarray(max_isometric_force, dtype=float) / (MAX_STRESS_KGF_PER_CM2 * G_THESIS) * 1e-4


def rest_minor_radius(cross_section):
    """r_b0 = sqrt(S0 / π), m.  # eq. 20"""
    return np.sqrt(np.asarray(cross_section, dtype=float) / np.pi)


def belly_volume(optimal_fiber_length, max_isometric_force):
    """V^M = (4/3) π r_a0 r_b0² = (2/3) l0^M S0^M, m³, with r_a0 = l0^M / 2.  # eq. 21"""
    return 2.0 / 3.0 * np.asarray(optimal_fiber_length, dtype=float) * rest_cross_section(
        max_isometric_force)


def major_radius(fiber_length):
    """r_a = l^M / 2, m.  # eq. 22"""
    return 0.5 * np.asarray(fiber_length, dtype=float)


def minor_radius(volume, semi_major):
    """r_b = sqrt(3 V / (4 π r_a)), m: the volume stays V.  # eq. 23"""
    return np.sqrt(3.0 * np.asarray(volume, dtype=float) / (4.0 * np.pi * semi_major))


def belly_radii(fiber_length, optimal_fiber_length, max_isometric_force):
    """(r_a, r_b) of the belly for fiber lengths l^M (any shape, m)."""
    ra = major_radius(fiber_length)
    return ra, minor_radius(belly_volume(optimal_fiber_length, max_isometric_force), ra)


def activation_colour(activation):
    """(R, G, B) = (1, 1 − a, 1 − a): white at rest, red at full activation.  # eq. 24

    Activation is clipped to [0, 1]; NaN (no state exists) stays NaN for the caller to show.
    """
    a = np.clip(np.asarray(activation, dtype=float), 0.0, 1.0)
    return np.stack([np.where(np.isnan(a), np.nan, 1.0), 1.0 - a, 1.0 - a], axis=-1)
