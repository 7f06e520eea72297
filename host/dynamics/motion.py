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

The second kind, a FourierMotion (Swevers et al. 1997 excitation trajectories), is a finite
Fourier series per joint, q_j(t) = offset_j + Σ_k [a_jk sin(kωt) + b_jk cos(kωt)],
ω = 2π/T_f, played for a whole number of periods; `fourier_angle` / `fourier_velocity` /
`fourier_acceleration` are the series and its exact derivatives, `fourier_motion` samples it
like `cosine_motion`. `motion_samples`, `motion_range` and `with_duration` take either kind.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from myoarm.host.model import Motion
from myoarm.host.model.arm import CosineMotion, FourierMotion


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


# ---------------------------------------------------------------------------------------------
# The finite Fourier series (FourierMotion).

DENSE_SAMPLES = 64  # per period of the highest harmonic: motion_range, the checks before a run


def _phases(t, sin, cos, period):
    """(a, b, kω, kωt): the coefficient arrays (last axis the harmonic k = 1…H) and the phases,
    shaped t.shape + (1,)·(a.ndim − 1) + (H,) so that they broadcast against a and b."""
    a = np.asarray(sin, dtype=np.float64)
    b = np.asarray(cos, dtype=np.float64)
    if a.shape != b.shape or a.ndim < 1 or a.shape[-1] < 1:
        raise ValueError(f"sin and cos amplitudes must have the same shape (…, H ≥ 1), got "
                         f"{a.shape} and {b.shape}")
    kw = np.arange(1, a.shape[-1] + 1, dtype=np.float64) * (2.0 * np.pi / period)
    t = np.asarray(t, dtype=np.float64)
    return a, b, kw, t.reshape(t.shape + (1,) * a.ndim) * kw


def fourier_angle(t, offset, sin, cos, period):
    """q(t) = offset + Σ_k [a_k sin(kωt) + b_k cos(kωt)], ω = 2π/period, rad.

    sin and cos hold a_k and b_k along their last axis (shape (H,) for one joint, (dof, H) for
    several, offset then (dof,)); the result has shape t.shape + offset's shape."""
    a, b, _, ph = _phases(t, sin, cos, period)
    return np.asarray(offset, dtype=np.float64) + np.sum(a * np.sin(ph) + b * np.cos(ph), -1)


def fourier_velocity(t, sin, cos, period):
    """q̇(t) = Σ_k kω [a_k cos(kωt) − b_k sin(kωt)], rad/s."""
    a, b, kw, ph = _phases(t, sin, cos, period)
    return np.sum(kw * (a * np.cos(ph) - b * np.sin(ph)), -1)


def fourier_acceleration(t, sin, cos, period):
    """q̈(t) = −Σ_k (kω)² [a_k sin(kωt) + b_k cos(kωt)], rad/s²."""
    a, b, kw, ph = _phases(t, sin, cos, period)
    return -np.sum(kw * kw * (a * np.sin(ph) + b * np.cos(ph)), -1)


def _fourier_arrays(motion: FourierMotion) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    period = float(motion.period)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"motion {motion.name!r}: period must be > 0 s, got {period}")
    if isinstance(motion.periods, bool) or int(motion.periods) != motion.periods \
            or motion.periods < 1:
        raise ValueError(f"motion {motion.name!r}: periods must be an integer >= 1, "
                         f"got {motion.periods!r}")
    offset = np.asarray(motion.offset, dtype=np.float64)
    a = np.asarray(motion.sin, dtype=np.float64)
    b = np.asarray(motion.cos, dtype=np.float64)
    if offset.ndim != 1 or a.shape != b.shape or a.shape[:1] != offset.shape or a.ndim != 2 \
            or a.shape[1] < 1:
        raise ValueError(
            f"motion {motion.name!r}: offset (dof,) and sin, cos (dof, H ≥ 1) expected, got "
            f"{offset.shape}, {a.shape} and {b.shape}")
    return period, offset, a, b


def fourier_motion(motion: FourierMotion, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇, q̈) of the moving joints at times t (s): each (N, dof) for t of shape (N,).

    Times outside [0, period · periods] hold the pose of t = 0 (the same as at the end: whole
    periods) at rest; a motion file guarantees it starts at rest (host.config.load_motion)."""
    period, offset, a, b = _fourier_arrays(motion)
    duration = period * int(motion.periods)
    times = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if times.ndim != 1:
        raise ValueError(f"t must be a 1-D array of times, got shape {times.shape}")
    tc = np.clip(times, 0.0, duration)
    inside = ((times >= 0.0) & (times <= duration))[:, None]
    q = fourier_angle(tc, offset, a, b, period)
    qd = np.where(inside, fourier_velocity(tc, a, b, period), 0.0)
    qdd = np.where(inside, fourier_acceleration(tc, a, b, period), 0.0)
    return q, qd, qdd


def fourier_dense_times(motion: FourierMotion, per_harmonic: int = DENSE_SAMPLES) -> np.ndarray:
    """Times over one base period [0, T_f], `per_harmonic` per period of the highest harmonic
    (the motion repeats, so one period shows every angle, speed and acceleration it reaches)."""
    period, _, a, _ = _fourier_arrays(motion)
    return np.linspace(0.0, period, per_harmonic * a.shape[1] + 1)


def motion_samples(motion: Motion, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇, q̈), each (N, dof), of either kind of motion at times t (s), shape (N,); held at
    rest outside [0, duration]."""
    if isinstance(motion, CosineMotion):
        return cosine_motion(motion, t)
    if isinstance(motion, FourierMotion):
        return fourier_motion(motion, t)
    raise TypeError(f"not a motion: {type(motion).__name__}")


def motion_range(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): the least and greatest angle of each moving joint over the motion, rad.

    Eq. 25 is monotonic, so its two ends; a Fourier series sampled densely over one period
    (fourier_dense_times)."""
    if isinstance(motion, CosineMotion):
        start = np.asarray(motion.start, dtype=np.float64)
        end = start + np.asarray(motion.delta, dtype=np.float64)
        return np.minimum(start, end), np.maximum(start, end)
    if isinstance(motion, FourierMotion):
        period, offset, a, b = _fourier_arrays(motion)
        q = fourier_angle(fourier_dense_times(motion), offset, a, b, period)
        return q.min(axis=0), q.max(axis=0)
    raise TypeError(f"not a motion: {type(motion).__name__}")


def with_duration(motion: Motion, duration: float) -> Motion:
    """The same path played in `duration` s: eq. 25's T, or a Fourier motion's period scaled to
    duration / periods (same amplitudes: q̇ scales by 1/s and q̈ by 1/s², s = new/old)."""
    duration = float(duration)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be > 0 s, got {duration}")
    if isinstance(motion, CosineMotion):
        return dataclasses.replace(motion, duration=duration)
    if isinstance(motion, FourierMotion):
        return dataclasses.replace(motion, period=duration / int(motion.periods))
    raise TypeError(f"not a motion: {type(motion).__name__}")
