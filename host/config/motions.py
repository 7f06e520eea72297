"""Motion files (TOML) → CosineMotion or FourierMotion (docs/formats.md, "Motion"): the joints
checked against the arm's, eq. 25's ends or a Fourier series' whole path inside the ranges, a
Fourier motion at rest at both ends. Every failure is a one-line ConfigError naming the file
and key."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from myoarm.host.config.builtin import builtin_file, resolve
from myoarm.host.config.load import ANGLE_TOL_DEG, config_file, within_deg
from myoarm.host.config.schema import (
    FourierMotionSpec,
    MotionSpec,
    PathLike,
    read_toml,
    validate,
)
from myoarm.host.dynamics.motion import fourier_angle, fourier_dense_times
from myoarm.host.errors import ConfigError
from myoarm.host.model import Motion
from myoarm.host.model.arm import Arm, CosineMotion, FourierMotion

DEFAULT_MOTION = builtin_file("motion", "thesis")  # eq. 25 with T = 1 s
MOTION_KINDS = ("cosine", "fourier")
MAX_HARMONICS = 20
REST_TOL_DEG = 1e-6  # deg: Σ k·a_k and Σ k²·b_k of a Fourier motion must vanish within this


def load_motion(path: PathLike, arm: Arm) -> Motion:
    """A motion for exactly the arm's moving joints, in their order, radians: eq. 25
    (`kind = "cosine"`, the default) or a finite Fourier series (`kind = "fourier"`)."""
    file = config_file(resolve("motion", path))
    try:
        data = read_toml(file)
    except RecursionError:
        raise ConfigError(file, "", "valid TOML", "arrays or tables nested too deeply") from None
    kind = data.get("kind", "cosine")
    if not isinstance(kind, str) or kind not in MOTION_KINDS:
        raise ConfigError(file, "kind", " or ".join(f'"{k}"' for k in MOTION_KINDS)
                          + ' (default "cosine")', repr(kind))
    if kind == "fourier":
        return _fourier_motion(file, validate(FourierMotionSpec, data, file), arm)
    spec = validate(MotionSpec, data, file)
    names = arm.joint_names
    _motion_joints(file, spec.joints, arm, "start_deg and delta_deg")
    start, delta = [], []
    for name, i in zip(names, arm.moving, strict=True):
        jm = spec.joints[name]
        lo, hi = math.degrees(arm.joints[i].lower), math.degrees(arm.joints[i].upper)
        rng = f"{name}'s range [{lo:g}, {hi:g}] deg"
        if not within_deg(jm.start_deg, lo, hi):
            raise ConfigError(
                file, f"joints.{name}.start_deg", f"a start within {rng}", repr(jm.start_deg)
            )
        # eq. 25 is monotonic from start to start + delta, so both ends bound the whole motion.
        end = jm.start_deg + jm.delta_deg
        if not within_deg(end, lo, hi):
            raise ConfigError(
                file,
                f"joints.{name}.delta_deg",
                f"an end (start + delta) within {rng}",
                f"{jm.delta_deg!r} (end {end:g} deg)",
            )
        start.append(math.radians(jm.start_deg))
        delta.append(math.radians(jm.delta_deg))
    return CosineMotion(
        name=spec.name,
        duration=spec.duration_s,
        start=tuple(start),
        delta=tuple(delta),
        description=spec.description,
        source=file.resolve(),
    )


def _motion_joints(file: Path, joints: dict[str, Any], arm: Arm, keys: str) -> None:
    """Every moving joint of `arm` has a [joints.<J>] table (with `keys`), and no other joint."""
    names = arm.joint_names
    for name in joints:
        if name not in names:
            fixed = any(j.name == name for j in arm.joints)
            raise ConfigError(
                file,
                f"joints.{name}",
                f"a moving joint of arm {arm.name!r} ({', '.join(names)})",
                f"{'fixed' if fixed else 'unknown'} joint {name!r}",
            )
    for name in names:
        if name not in joints:
            raise ConfigError(
                file,
                f"joints.{name}",
                f"a [joints.{name}] table with {keys} "
                f"(every moving joint of arm {arm.name!r} moves)",
                "none",
            )


def _fourier_motion(file: Path, spec: FourierMotionSpec, arm: Arm) -> FourierMotion:
    """A Fourier motion (docs/formats.md, "Motion"): equal harmonic counts, at rest at t = 0
    (so at every period's end), and inside every joint's range throughout."""
    names = arm.joint_names
    _motion_joints(file, spec.joints, arm, "sin_deg and cos_deg")
    first = None
    for name in names:
        jm = spec.joints[name]
        key = f"joints.{name}"
        h = len(jm.sin_deg)
        if len(jm.cos_deg) != h:
            raise ConfigError(file, f"{key}.cos_deg",
                              f"as many amplitudes as sin_deg has ({h})", f"{len(jm.cos_deg)}")
        if not 1 <= h <= MAX_HARMONICS:
            raise ConfigError(file, f"{key}.sin_deg",
                              f"1 to {MAX_HARMONICS} harmonics", f"{h} harmonics")
        if first is None:
            first = (name, h)
        elif h != first[1]:
            raise ConfigError(file, f"{key}.sin_deg",
                              f"{first[1]} harmonics like joints.{first[0]} (every joint the "
                              "same)", f"{h} harmonics")
        ks = range(1, h + 1)
        # q̇(0) = ω Σ k·a_k and q̈(0) = −ω² Σ k²·b_k, and the same at every period's end
        v = math.fsum(k * a for k, a in zip(ks, jm.sin_deg, strict=True))
        if abs(v) > REST_TOL_DEG:
            raise ConfigError(file, f"{key}.sin_deg",
                              "Σ k·a_k = 0 (zero velocity at t = 0 and at each period's end)",
                              f"Σ k·a_k = {v:.9g} deg")
        acc = math.fsum(k * k * b for k, b in zip(ks, jm.cos_deg, strict=True))
        if abs(acc) > REST_TOL_DEG:
            raise ConfigError(file, f"{key}.cos_deg",
                              "Σ k²·b_k = 0 (zero acceleration at t = 0 and at each period's "
                              "end)", f"Σ k²·b_k = {acc:.9g} deg")
    motion = FourierMotion(
        name=spec.name,
        period=spec.period_s,
        periods=spec.periods,
        offset=tuple(math.radians(spec.joints[n].offset_deg) for n in names),
        sin=tuple(tuple(math.radians(a) for a in spec.joints[n].sin_deg) for n in names),
        cos=tuple(tuple(math.radians(b) for b in spec.joints[n].cos_deg) for n in names),
        description=spec.description,
        source=file.resolve(),
    )
    # the motion repeats: one period, sampled densely, shows every angle it reaches
    t = fourier_dense_times(motion)
    q = np.degrees(fourier_angle(t, motion.offset, motion.sin, motion.cos, motion.period))
    for j, (name, i) in enumerate(zip(names, arm.moving, strict=True)):
        lo, hi = math.degrees(arm.joints[i].lower), math.degrees(arm.joints[i].upper)
        for k, bad in ((int(np.argmin(q[:, j])), q[:, j].min() < lo - ANGLE_TOL_DEG),
                       (int(np.argmax(q[:, j])), q[:, j].max() > hi + ANGLE_TOL_DEG)):
            if bad:
                raise ConfigError(
                    file, f"joints.{name}",
                    f"a motion within {name}'s range [{lo:g}, {hi:g}] deg",
                    f"{q[k, j]:.2f} deg at t = {t[k]:.3f} s (and every period after)")
    return motion
