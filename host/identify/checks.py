"""What `myoarm identify` refuses in its logs before it fits (docs/method.md §16, "Inputs"):
logs that must not be mixed, readings no servo makes, stretches without torque; and what it
warns about in the fitted figures."""

from __future__ import annotations

import hashlib
import os

import numpy as np

from myoarm.host.crosscheck.torque import MOTION_PHASE, profiles_of_log
from myoarm.host.errors import InputError
from myoarm.host.model.arm import Arm

TORQUE_OFF_A = 0.003  # |current| at most this on every joint: no torque (≈ 1 unit of an X430)
MAX_TORQUE_OFF_S = 0.5  # a stretch of the motion this long without torque is refused
READING_MARGIN = 2.0  # a reading beyond this × the servo's stall current / no-load speed
POOR_FIT_PCT = 25.0  # measured vs predicted current, RMS of peak: a warning beyond
MASS_FACTOR = 3.0  # a fitted link mass this many times off the nominal one: a warning


def _arm_key(log) -> tuple[str | None, str | None]:
    rec = log.metadata.arm
    if rec is None:
        return None, None
    text = hashlib.sha256(rec.toml.encode()).hexdigest()[:12] if rec.toml else None
    return rec.name, text


def _same_run(a, b) -> bool:
    """Two logs of one run: one file, or a copy (the same start on the same clock)."""
    try:
        if os.path.samefile(a.path, b.path):
            return True
    except OSError:
        pass
    ma, mb = a.metadata, b.metadata
    return (ma.start_utc is not None and ma.start_utc == mb.start_utc
            and ma.start_monotonic == mb.start_monotonic)


def check_mix(arm: Arm, logs: list) -> None:
    """Logs that may be fitted together: each of `arm`'s joints, all of one arm (their headers
    name it), each run once (a run given twice would shrink the standard errors by √2)."""
    for k, log in enumerate(logs):
        joints = tuple(log.metadata.joints)
        if joints != tuple(arm.joint_names):
            raise InputError(f"{log.path}: its joints are {', '.join(joints) or 'none'}; the "
                             f"arm {arm.name!r} has {', '.join(arm.joint_names)} (a log of "
                             "another arm?)")
        for other in logs[:k]:
            if _same_run(log, other):
                raise InputError(f"{log.path}: the same run as {other.path}; give each run "
                                 "once (a repeated run would shrink the standard errors)")
            if _arm_key(log) != _arm_key(other):
                (na, ta), (nb, tb) = _arm_key(log), _arm_key(other)
                raise InputError(f"{log.path}: recorded with the arm {na!r} (sha256 {ta}), "
                                 f"{other.path} with {nb!r} (sha256 {tb}); identify fits one "
                                 "arm: give logs of one arm")


def check_readings(log) -> None:
    """No reading beyond what the log's servos can make (READING_MARGIN × the no-load speed,
    × the current a servo can draw at the sample's speed), and no stretch of the motion without
    torque (every joint's current within TORQUE_OFF_A for MAX_TORQUE_OFF_S or longer): refused
    with the figure and where."""
    c = log.cycles
    profiles = profiles_of_log(log)
    for j, (name, profile) in enumerate(zip(log.metadata.joints, profiles, strict=True)):
        motor = profile.motor
        limits = [("Present Velocity", c.qd[:, j], READING_MARGIN * motor.no_load_speed,
                   "rad/s", f"no-load speed {motor.no_load_speed:.3g} rad/s")]
        if motor.has_current_sensor:
            # full reverse PWM against the motor's own turning (a servo braking, or reversing
            # after a goal jumped ahead of it) adds the back-EMF to the supply: (V + k·|ω|)/R,
            # the stall current × (1 + |ω|/ω₀), up to about twice it near the no-load speed
            speed = np.nan_to_num(np.abs(c.qd[:, j]), nan=0.0, posinf=0.0)
            braking = motor.stall_current * (1.0 + speed / motor.no_load_speed)
            limits.append(("current", c.cur[:, j], READING_MARGIN * braking, "A",
                           f"stall current {motor.stall_current:.3g} A, × (1 + |ω|/ω₀) when "
                           "braking"))
        for what, values, bound, unit, figure in limits:
            with np.errstate(invalid="ignore"):
                beyond = np.flatnonzero(~(np.abs(values) <= bound) & ~np.isnan(values))
            if beyond.size:
                k = int(beyond[0])
                raise InputError(f"{log.path}: {name}'s {what} reads {values[k]:.4g} {unit} at "
                                 f"t = {c.t[k]:.3f} s, beyond what a {profile.model_name} "
                                 f"reaches ({figure}): not a reading of this servo")
    _check_torque_on(log)


def _check_torque_on(log) -> None:
    """Refuse a stretch of the motion at least MAX_TORQUE_OFF_S long in which every joint's
    current has an RMS within TORQUE_OFF_A (the sensor's noise alone: the torque was off)."""
    c = log.cycles
    n = len(c.t)
    if n < 2:
        return
    rate = (n - 1) / max(float(c.t[-1] - c.t[0]), 1e-9)
    w = max(2, int(round(MAX_TORQUE_OFF_S * rate)))
    if n < w:
        return
    sq = np.where(np.isnan(c.cur), np.inf, c.cur * c.cur)
    sums = np.vstack([np.zeros((1, sq.shape[1])), np.cumsum(sq, axis=0)])
    with np.errstate(invalid="ignore"):
        rms = np.sqrt((sums[w:] - sums[:-w]) / w)  # window k covers samples k … k + w − 1
    moving = np.convolve(c.phase == MOTION_PHASE, np.ones(w), "valid") == w
    off = np.flatnonzero(moving & (rms <= TORQUE_OFF_A).all(axis=1))
    if off.size:
        k = int(off[0])
        raise InputError(f"{log.path}: every joint's current stays within "
                         f"{1000 * TORQUE_OFF_A:g} mA RMS from t = {c.t[k]:.2f} s for "
                         f"{MAX_TORQUE_OFF_S:g} s or more of the motion: the torque was off, "
                         "and a run without torque cannot be fitted (record it again)")


def warnings_of_fit(nominal: Arm, fitted: Arm, quality: dict[str, float]) -> list[str]:
    """What to say about a fit that ran: a poor fit of the current, a link mass far from the
    nominal one (each with the figure and why it matters)."""
    out = []
    poor = {j: p for j, p in quality.items() if not p <= POOR_FIT_PCT}
    if poor:
        figures = ", ".join(f"{j} {p:.0f} %" for j, p in poor.items())
        out.append(f"the fitted arm explains the logged current poorly ({figures} RMS of "
                   f"peak, more than {POOR_FIT_PCT:g} %): does the log's environment (gravity, "
                   "payload) match the run? check the fitted arm before using it")
    for before, after in zip(nominal.links, fitted.links, strict=True):
        if before.mass > 0 and not (1 / MASS_FACTOR <= after.mass / before.mass <= MASS_FACTOR):
            out.append(f"{after.name}'s fitted mass {after.mass:.4g} kg is "
                       f"{after.mass / before.mass:.3g} × the nominal {before.mass:.4g} kg: "
                       "physically unlikely for this arm; check the logs")
    return out
