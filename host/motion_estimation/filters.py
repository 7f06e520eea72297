"""From measured samples to θ, θ̇, θ̈ (docs/method.md §9): resampling, offline smoothing, causal
estimator.

Measured angles are quantised (0.088° per count on the XM430), jittered and noisy; double
differentiation amplifies all of it. Two paths:

- offline (replay): `resample_uniform` puts the samples on a uniform grid, then `smooth_offline`
  runs a zero-phase Savitzky–Golay filter (polyorder 3) for θ, θ̇, θ̈ per contiguous finite run;
- online (live): `CausalEstimator`, a constant-acceleration Kalman filter per joint, fed one
  sample at a time; its lag is given by `measure_lag`.

Missing samples are never zero-filled: gaps up to `max_gap_s` (default `MAX_GAP_S`) are bridged
by linear interpolation of the angle, longer ones stay NaN (and are marked in the gap mask).
"""

from __future__ import annotations

import math

import numpy as np

from myoarm.host.errors import InputError
from myoarm.host.files.limits import MAX_GRID_SAMPLES
from myoarm.host.motion_estimation.grid import plan_grid, resample_range

QUANTUM_RAD = math.radians(0.088)  # one position count of the XM430/XL430
MAX_GAP_S = 0.050  # gaps (between finite samples) up to this long are bridged linearly
SPLIT_GAP_S = 1.0  # no sample for longer than this: the grid is split, not stretched over it
POLYORDER = 3
WINDOW_S = 0.080  # default Savitzky–Golay window: ≈ 80 ms of samples (16 at 200 Hz → 17)


def check_rate(rate_hz: float) -> float:
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise InputError(f"rate must be a finite number > 0 Hz, got {rate_hz!r}")
    return rate


def resample_uniform(t, q, rate_hz: float, max_gap_s: float = MAX_GAP_S,
                     split_gap_s: float = SPLIT_GAP_S, max_samples: int = MAX_GRID_SAMPLES):
    """Angles q (N, dof) at times t (N,), NaN where missing, onto a uniform grid at rate_hz.

    The grid never covers a stretch without samples: where none comes for more than
    max(split_gap_s, max_gap_s) the samples are split into pieces, each with a grid of its own
    from its first sample, and one NaN sample 1/rate_hz after a piece's end marks the split.
    More than `max_samples` grid samples in all is an InputError, raised before any is made.

    Returns (t_u, q_u, gap_mask): t_u from t[0] in steps of 1/rate_hz up to t[-1] (per piece);
    q_u (M, dof)
    linearly interpolated between the neighbouring finite samples of each joint when those are
    at most `max_gap_s` apart (so an isolated missing sample at 200 Hz, a 10 ms gap, is bridged);
    NaN elsewhere, including before a joint's first and after its last finite sample.
    gap_mask (M, dof) is True where q_u is NaN. Times must be finite and strictly increasing.
    """
    rate = check_rate(rate_hz)
    t, q = grid_input(t, q)
    if t.size == 0:
        return np.empty(0), np.empty((0, q.shape[1])), np.zeros((0, q.shape[1]), bool)
    plan = plan_grid(t, rate, max(split_gap_s, max_gap_s), max_samples)
    t_u, q_u = resample_range(t, q, plan, 0, plan.total, max_gap_s)
    return t_u, q_u, ~np.isfinite(q_u)


def grid_input(t, q) -> tuple[np.ndarray, np.ndarray]:
    """t (N,) and q (N, dof) as float arrays, checked for the grid: finite, strictly
    increasing times and no infinite angle (NaN marks a missing one)."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if t.ndim != 1 or q.shape[0] != t.shape[0]:
        raise InputError(f"t must be (N,) and q (N, dof); got {t.shape} and {q.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError("time holds NaN or inf")
    if np.any(np.diff(t) <= 0.0):
        i = int(np.argmax(np.diff(t) <= 0.0)) + 1
        raise InputError(f"time is not strictly increasing at sample {i} (t={float(t[i])!r})")
    if np.any(np.isinf(q)):
        raise InputError("angles hold inf")
    return t, q


def window_length(rate_hz: float, window_s: float | None = None) -> int:
    """Savitzky–Golay window in samples: round(window_s · rate) made odd, at least POLYORDER + 2
    (rounded up to odd: 5)."""
    rate = check_rate(rate_hz)
    w = WINDOW_S if window_s is None else float(window_s)
    n = int(round(w * rate))
    if n % 2 == 0:
        n += 1
    return max(n, POLYORDER + 2 + (POLYORDER + 2 + 1) % 2)


def smooth_offline(t_u, q_u, rate_hz: float, window_s: float | None = None):
    """Zero-phase θ, θ̇, θ̈ from uniform samples q_u (M, dof) at rate_hz (t_u is the grid).

    A Savitzky–Golay filter (polyorder 3, deriv 0/1/2, delta 1/rate, mode "interp") with the
    window of `window_length` runs on each contiguous finite segment of each joint. Segments
    shorter than the window are fitted with the largest odd window they hold (≥ POLYORDER + 2
    samples) and left NaN when shorter still; NaN samples stay NaN in all three outputs.
    """
    rate = check_rate(rate_hz)
    q_u = np.asarray(q_u, dtype=float)
    one_d = q_u.ndim == 1
    if one_d:
        q_u = q_u[:, None]
    if np.asarray(t_u).shape[0] != q_u.shape[0]:
        raise InputError(f"t_u has {np.asarray(t_u).shape[0]} samples, q_u {q_u.shape[0]}")
    from scipy.signal import savgol_filter  # here: scipy.signal costs ≈ 1 s to import

    win = window_length(rate, window_s)
    out = [np.full(q_u.shape, np.nan) for _ in range(3)]
    for j in range(q_u.shape[1]):
        for a, b in _segments(np.isfinite(q_u[:, j])):
            w = min(win, (b - a) if (b - a) % 2 else (b - a - 1))
            if w < POLYORDER + 2:
                continue
            seg = q_u[a:b, j]
            for d in range(3):
                out[d][a:b, j] = savgol_filter(seg, w, POLYORDER, deriv=d, delta=1.0 / rate,
                                               mode="interp")
    if one_d:
        return tuple(o[:, 0] for o in out)
    return tuple(out)


def _segments(ok: np.ndarray) -> list[tuple[int, int]]:
    """[a, b) index ranges of the runs of True in ok."""
    padded = np.concatenate([[False], ok, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


class CausalEstimator:
    """Online θ, θ̇, θ̈: a constant-acceleration Kalman filter per joint (white-jerk model).

    State x = (θ, θ̇, θ̈) per joint; between samples dt apart x ← F x with
    F = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]] and process noise of a white jerk of spectral
    density `jerk_psd` ((rad/s³)²·s): Q = jerk_psd · [[dt⁵/20, dt⁴/8, dt³/6], [dt⁴/8, dt³/3, dt²/2],
    [dt³/6, dt²/2, dt]]. The angle is measured with variance `q_var`, by default the
    quantisation variance (0.088°)²/12 plus (0.5 count)² of jitter; the servo's Present Velocity,
    when given, with variance `qd_var` (default (0.229 rpm → 0.024 rad/s)²: one velocity unit).
    A missing angle (NaN) only predicts; uneven dt is used as measured.
    """

    def __init__(self, rate_hz: float, dof: int = 2, jerk_psd: float = 1.0e3,
                 q_var: float | None = None, qd_var: float | None = None):
        self.rate = check_rate(rate_hz)
        self.dof = int(dof)
        self.jerk_psd = float(jerk_psd)
        self.q_var = QUANTUM_RAD**2 / 12.0 + (0.5 * QUANTUM_RAD) ** 2 if q_var is None else q_var
        self.qd_var = (0.229 * 2 * math.pi / 60.0) ** 2 if qd_var is None else qd_var
        self.reset()

    def reset(self) -> None:
        self._x = np.full((self.dof, 3), np.nan)
        self._p = np.tile(np.diag([1.0, 100.0, 1.0e4]), (self.dof, 1, 1))
        self._t: float | None = None

    def step(self, t: float, q, qd_measured=None):
        """Feed one sample at time t (s): angles q (dof,), NaN where missing; optional measured
        velocity (dof,), NaN where missing. Returns the current (θ, θ̇, θ̈) estimates (dof,) each,
        NaN for a joint not yet seen."""
        q = np.broadcast_to(np.asarray(q, dtype=float), (self.dof,))
        qdm = (np.full(self.dof, np.nan) if qd_measured is None
               else np.broadcast_to(np.asarray(qd_measured, dtype=float), (self.dof,)))
        t = float(t)
        if self._t is not None and not t > self._t:
            raise InputError(f"time is not increasing: {t!r} after {self._t!r}")
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        f = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        s = self.jerk_psd
        qn = s * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                           [dt**3 / 6, dt**2 / 2, dt]])
        for j in range(self.dof):
            if np.isnan(self._x[j, 0]):
                if np.isfinite(q[j]):  # first angle: start at rest there
                    self._x[j] = (q[j], qdm[j] if np.isfinite(qdm[j]) else 0.0, 0.0)
                    self._p[j] = np.diag([self.q_var, 100.0, 1.0e4])
                continue
            x = f @ self._x[j]
            p = f @ self._p[j] @ f.T + qn
            for idx, z, var in ((0, q[j], self.q_var), (1, qdm[j], self.qd_var)):
                if not np.isfinite(z):
                    continue
                k = p[:, idx] / (p[idx, idx] + var)
                x = x + k * (z - x[idx])
                p = p - np.outer(k, p[idx, :])
            self._x[j], self._p[j] = x, 0.5 * (p + p.T)
        return self._x[:, 0].copy(), self._x[:, 1].copy(), self._x[:, 2].copy()

    def run(self, t, q, qd_measured=None):
        """step() over all samples: (θ, θ̇, θ̈) arrays (N, dof)."""
        t = np.asarray(t, dtype=float)
        q = np.asarray(q, dtype=float).reshape(t.shape[0], self.dof)
        out = np.full((3, t.shape[0], self.dof), np.nan)
        for n in range(t.shape[0]):
            v = None if qd_measured is None else np.asarray(qd_measured)[n]
            out[:, n] = self.step(t[n], q[n], v)
        return out[0], out[1], out[2]

    @property
    def lags_s(self) -> tuple[float, float, float]:
        """Lags (s) of θ, θ̇, θ̈ on a 2 Hz sine at this filter's rate and noise (`measure_lag`)."""
        return measure_lag(self.rate, jerk_psd=self.jerk_psd, q_var=self.q_var,
                           qd_var=self.qd_var)

    @property
    def lag_s(self) -> float:
        """The largest of `lags_s` (that of θ̈: ≈ 23 ms at 200 Hz with the defaults)."""
        return max(self.lags_s)


def measure_lag(rate_hz: float, freq_hz: float = 2.0, duration_s: float = 5.0, **kw):
    """Lag (s) of a fresh CausalEstimator(rate_hz, 1, **kw) on sin(2π f t), noise-free.

    Returns (lag of θ, lag of θ̇, lag of θ̈), each the phase delay of the estimate's least-squares
    fundamental (fitted over the second half, after convergence) divided by 2πf.
    """
    rate = check_rate(rate_hz)
    t = np.arange(int(duration_s * rate)) / rate
    w = 2 * math.pi * freq_hz
    est = CausalEstimator(rate, 1, **kw)
    qh, qdh, qddh = est.run(t, np.sin(w * t)[:, None])
    half = t.size // 2
    basis = np.stack([np.sin(w * t[half:]), np.cos(w * t[half:])], axis=1)
    lags = []
    pairs = ((qh, 0.0), (qdh, math.pi / 2), (qddh, math.pi))
    for sig, phase0 in ((x[half:, 0], ph) for x, ph in pairs):
        (a, b), *_ = np.linalg.lstsq(basis, sig, rcond=None)
        phase = math.atan2(b, a) - phase0  # sig ≈ A sin(w t + phase)
        phase = (phase + math.pi) % (2 * math.pi) - math.pi
        lags.append(-phase / w)
    return lags[0], lags[1], lags[2]


def lowpass(x, rate_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass (sosfiltfilt) of uniform samples x (M,) or (M, dof), on
    each contiguous finite segment of each column; segments too short to pad stay as they are
    (NaN stays NaN). Identification filters its data and the compared torques with it, on both
    sides alike (docs/method.md §16)."""
    from scipy.signal import butter, sosfiltfilt

    rate = check_rate(rate_hz)
    if not 0.0 < cutoff_hz < 0.5 * rate:
        raise InputError(f"low-pass cutoff {cutoff_hz:g} Hz must be inside (0, {0.5 * rate:g}) Hz")
    sos = butter(order, cutoff_hz, fs=rate, output="sos")
    x = np.asarray(x, dtype=float)
    one_d = x.ndim == 1
    cols = x[:, None] if one_d else x
    out = cols.copy()
    pad = 3 * (2 * len(sos) + 1)
    for j in range(cols.shape[1]):
        for a, b in _segments(np.isfinite(cols[:, j])):
            if b - a > pad:
                out[a:b, j] = sosfiltfilt(sos, cols[a:b, j])
    return out[:, 0] if one_d else out


def interior(finite: np.ndarray, half: int) -> np.ndarray:
    """True where `finite` and at least `half` samples from both ends of its run of True."""
    n = finite.shape[0]
    out = np.zeros(n, dtype=bool)
    padded = np.concatenate([[False], finite, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    for a, b in zip(edges[0::2], edges[1::2], strict=True):
        if b - a > 2 * half:
            out[a + half:b - half] = True
    return out
