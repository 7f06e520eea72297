"""The thesis motion, eq. 25, with correctly differentiated velocity and acceleration
(docs/method.md §8).

θ(t) = (9Δ/16)(-cos(πt/T) + cos(3πt/T)/9) + θ0 + Δ/2 moves from θ0 to θ0 + Δ in time T with
zero velocity and acceleration at both ends. The printed eq. 26-27 drop the factors π/T and
(π/T)²; here they are restored.

The three equation functions take t (s), θ0 and Δ (rad; the derivatives need only Δ) and
T (s), and broadcast like numpy ufuncs. `cosine_motion` evaluates a CosineMotion at sample
times, holding the start pose before t = 0 and the end pose after t = T (where eq. 25 itself
would swing back: it has period 2T); since velocity and acceleration vanish at both ends, the
held trajectory stays C².
"""

from __future__ import annotations

import math

import numpy as np

from myoarm.host.model.arm import CosineMotion


def motion_angle(t, start, delta, duration):
    """θ(t), rad."""
    w = np.pi / duration
    # eq. 25
    return (9.0 * delta / 16.0) * (-np.cos(w * t) + np.cos(3.0 * w * t) / 9.0) + start + delta / 2


def motion_velocity(t, delta, duration):
    """θ̇(t), rad/s (eq. 26 with the factor π/T restored)."""
    w = np.pi / duration
    # eq. 26 (corrected, docs/method.md §8)
    return (9.0 * delta / 16.0) * w * (np.sin(w * t) - np.sin(3.0 * w * t) / 3.0)


def motion_acceleration(t, delta, duration):
    """θ̈(t), rad/s² (eq. 27 with the factor (π/T)² restored)."""
    w = np.pi / duration
    # eq. 27 (corrected, docs/method.md §8)
    return (9.0 * delta / 16.0) * w * w * (np.cos(w * t) - np.cos(3.0 * w * t))


def cosine_motion(motion: CosineMotion, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇, q̈) of the moving joints at times t (s): each (N, dof) for t of shape (N,).

    Times outside [0, T] hold the start or end pose at rest.
    """
    duration = float(motion.duration)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"motion {motion.name!r}: duration must be > 0 s, got {duration}")
    start = np.asarray(motion.start, dtype=np.float64)
    delta = np.asarray(motion.delta, dtype=np.float64)
    if start.shape != delta.shape or start.ndim != 1:
        raise ValueError(
            f"motion {motion.name!r}: start and delta must be equal-length sequences, "
            f"got {start.shape} and {delta.shape}"
        )
    times = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if times.ndim != 1:
        raise ValueError(f"t must be a 1-D array of times, got shape {times.shape}")
    tc = np.clip(times, 0.0, duration)[:, None]
    inside = ((times >= 0.0) & (times <= duration))[:, None]
    q = motion_angle(tc, start, delta, duration)
    qd = np.where(inside, motion_velocity(tc, delta, duration), 0.0)
    qdd = np.where(inside, motion_acceleration(tc, delta, duration), 0.0)
    return q, qd, qdd


def sample_times(duration: float, rate_hz: float) -> np.ndarray:
    """Uniform sample times k / rate from 0 up to and including T, s.

    T = 1 s at 1 kHz gives 1001 samples. When T is not a whole number of periods the last
    sample is the last one before T (the spacing stays exactly 1/rate).
    """
    duration = float(duration)
    rate_hz = float(rate_hz)
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"sample rate must be > 0 Hz, got {rate_hz}")
    if not (math.isfinite(duration) and duration >= 0.0):
        raise ValueError(f"duration must be >= 0 s, got {duration}")
    periods = duration * rate_hz
    n = math.floor(periods + 1e-9 * max(1.0, periods)) + 1  # absorb rounding of T·rate
    return np.arange(n, dtype=np.float64) / rate_hz
