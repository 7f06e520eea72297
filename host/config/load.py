"""Arm, environment and motion files (TOML) → the frozen model records of myoarm.host.model.

schema.py reads a file and checks its shape; this module checks what spans several values
(names, adjacency, ranges, the rest length against the path geometry) while converting to the
SI dataclasses of arm.py. Every failure is a one-line ConfigError naming the file and key path.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from myoarm.host.config.builtin import builtin_file, builtin_names, resolve
from myoarm.host.config.schema import (
    REQUIRED_MUSCLE_KEYS,
    ArmSpec,
    AttachmentSpec,
    EnvSpec,
    JointSpec,
    MotionSpec,
    PathLike,
    load,
)
from myoarm.host.errors import ConfigError
from myoarm.host.model.arm import Arm, Attachment, CosineMotion, Environment, Joint, Link, Muscle
from myoarm.host.muscles.paths import path_geometry, path_length_and_moment_arm

DEFAULT_ARM = builtin_file("arm", "miyabe1997")  # the thesis arm
DEFAULT_MOTION = builtin_file("motion", "thesis")  # eq. 25 with T = 1 s

REST_LENGTH_TOL = 1e-4  # m: rest_length_m vs the geometric path length at rest_angle_deg
_ANGLE_TOL = 1e-9  # deg: range checks tolerate the round trip through radians


def _within(x: float, lo: float, hi: float) -> bool:
    return lo - _ANGLE_TOL <= x <= hi + _ANGLE_TOL


# ---------------------------------------------------------------------------------------------
# Arm.


def load_arm(path: PathLike = DEFAULT_ARM, *, text: str | None = None) -> Arm:
    """Load and check an arm file, or a built-in arm by name (docs/formats.md, "Arm file");
    with `text`, that text as the file `path` (a log's copy of the arm it was recorded with)."""
    file, spec = load(path if text is not None else resolve("arm", path), ArmSpec, text)
    _unique(file, "joints", [j.name for j in spec.joints] + [spec.tip], "a joint (or tip) name")
    _unique(file, "links", [li.name for li in spec.links], "a link name")
    _unique(file, "muscles", [m.name for m in spec.muscles], "a muscle name")
    if len(spec.links) != len(spec.joints):
        raise ConfigError(
            file,
            "links",
            f"{len(spec.joints)} [[links]], one per joint "
            "(joints[i] is the proximal joint of links[i])",
            f"{len(spec.links)} [[links]]",
        )
    joints = tuple(_joint(file, i, j) for i, j in enumerate(spec.joints))
    if all(j.fixed for j in joints):
        raise ConfigError(file, "joints", "at least one moving joint", "all joints fixed")
    links = tuple(Link(li.name, li.length_m, li.radius_m, li.mass_kg) for li in spec.links)
    muscles = tuple(_muscle(file, spec, k) for k in range(len(spec.muscles)))
    arm = Arm(
        name=spec.name,
        joints=joints,
        links=links,
        muscles=muscles,
        tip=spec.tip,
        description=spec.description,
        source=file.resolve(),
    )
    _check_rest_lengths(file, arm, spec)
    return arm


def _unique(file: Path, table: str, names: list[str], what: str) -> None:
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            key = "tip" if table == "joints" and i == len(names) - 1 else f"{table}[{i}].name"
            raise ConfigError(
                file, key, f"{what} not already used by {table}[{seen[name]}]", repr(name)
            )
        seen[name] = i


def _joint(file: Path, i: int, j: JointSpec) -> Joint:
    at = f"joints[{i}]"
    if j.fixed:
        if j.angle_deg is None:
            raise ConfigError(file, f"{at}.angle_deg", "a value (a fixed joint needs its angle)")
        for key in ("min_deg", "max_deg"):
            if getattr(j, key) is not None:
                raise ConfigError(
                    file, f"{at}.{key}", "no range on a fixed joint", repr(getattr(j, key))
                )
        return Joint(j.name, fixed=True, angle=math.radians(j.angle_deg))
    if j.angle_deg is not None:
        raise ConfigError(
            file, f"{at}.angle_deg", "angle_deg only with fixed = true", repr(j.angle_deg)
        )
    for key in ("min_deg", "max_deg"):
        if getattr(j, key) is None:
            raise ConfigError(file, f"{at}.{key}", "a value (a moving joint needs its range)")
    if not j.min_deg < j.max_deg:
        raise ConfigError(
            file, f"{at}.max_deg", f"a number > min_deg = {j.min_deg}", repr(j.max_deg)
        )
    return Joint(j.name, lower=math.radians(j.min_deg), upper=math.radians(j.max_deg))


def _muscle(file: Path, spec: ArmSpec, k: int) -> Muscle:
    m = spec.muscles[k]
    at = f"muscles[{k}]"

    def value(key: str) -> Any:  # the muscle's own key overlays [muscle_defaults]
        own = getattr(m, key)
        return own if own is not None else getattr(spec.muscle_defaults, key)

    def bad(key: str, expected: str, got: Any) -> ConfigError:
        inherited = key.split(".")[0] not in m.model_fields_set
        note = " (value inherited from [muscle_defaults])" if inherited else ""
        return ConfigError(file, f"{at}.{key}", expected + note, got)

    for key in REQUIRED_MUSCLE_KEYS:
        if value(key) is None:
            raise ConfigError(
                file, f"{at}.{key}", "a value (in the muscle or in [muscle_defaults])"
            )

    joint_names = [jt.name for jt in spec.joints]
    usable = [jt.name for i, jt in enumerate(spec.joints) if i >= 1 and not jt.fixed]
    jname = value("joint")
    j = joint_names.index(jname) if jname in joint_names else -1
    if jname not in usable:
        why = ""
        if j >= 0:
            why = " (a fixed joint)" if spec.joints[j].fixed else " (has no proximal link)"
        expected = f"a moving joint after the first ({', '.join(usable)})"
        raise bad("joint", expected, repr(jname) + why)
    jt = spec.joints[j]
    rest_angle = value("rest_angle_deg")
    if not _within(rest_angle, jt.min_deg, jt.max_deg):
        raise bad(
            "rest_angle_deg",
            f"an angle within {jname}'s range [{jt.min_deg}, {jt.max_deg}] deg",
            repr(rest_angle),
        )

    ends: dict[str, Attachment] = {}
    for end, li in (("origin", j - 1), ("insertion", j)):
        a: AttachmentSpec = value(end)
        link = spec.links[li]
        if a.link != link.name:
            role = "just before" if end == "origin" else "just after"
            raise bad(
                f"{end}.link",
                f"{link.name!r}, the link {role} its joint {jname} "
                "(a muscle attaches to the two links its joint joins)",
                repr(a.link),
            )
        if abs(abs(a.phi_deg) - 90.0) > _ANGLE_TOL:
            raise bad(
                f"{end}.phi_deg",
                "90 or -90 (the model is planar: muscles lie on ±y)",
                repr(a.phi_deg),
            )
        if a.height_m > link.length_m:
            raise bad(
                f"{end}.height_m",
                f"a height within [0, {link.length_m}] m on {link.name}",
                repr(a.height_m),
            )
        ends[end] = Attachment(link=li, side=1 if a.phi_deg > 0 else -1, height=a.height_m)
    if ends["origin"].side != ends["insertion"].side:
        raise bad(
            "insertion.phi_deg",
            f"the origin's side, phi_deg = {value('origin').phi_deg}",
            repr(value("insertion").phi_deg),
        )

    l0 = value("optimal_fiber_length_m")
    pennation = math.radians(value("pennation_deg"))
    rest = value("rest_length_m")
    slack = value("tendon_slack_length_m")
    if slack is None:
        # relaxed, the fiber is at l0 and the tendon at slack: l0^T = l^MT - l0 cos α0
        # (docs/method.md §5)
        slack = rest - l0 * math.cos(pennation)
        if slack <= 0:
            raise bad(
                "rest_length_m",
                f"a rest length > l0 cos(pennation) = "
                f"{l0 * math.cos(pennation):.6g} m (so the tendon slack length is positive)",
                repr(rest),
            )
    elif slack >= rest:
        raise bad(
            "rest_length_m",
            f"a rest length longer than the tendon slack length {slack} m",
            repr(rest),
        )
    return Muscle(
        name=m.name,
        joint=j,
        origin=ends["origin"],
        insertion=ends["insertion"],
        max_isometric_force=value("max_isometric_force_n"),
        optimal_fiber_length=l0,
        pennation_at_rest=pennation,
        rest_length=rest,
        rest_angle=math.radians(rest_angle),
        max_contraction_velocity=value("max_contraction_velocity_l0_per_s") * l0,
        tendon_slack_length=slack,
    )


def _check_rest_lengths(file: Path, arm: Arm, spec: ArmSpec) -> None:
    """rest_length_m must be the path length at rest_angle_deg: heights and rest length agree."""
    for k, muscle in enumerate(arm.muscles):
        length, _ = path_length_and_moment_arm(muscle.rest_angle, *path_geometry(arm, muscle))
        if abs(length - muscle.rest_length) > REST_LENGTH_TOL:
            angle = math.degrees(muscle.rest_angle)
            inherited = "rest_length_m" not in spec.muscles[k].model_fields_set
            src = " from [muscle_defaults]" if inherited else ""
            raise ConfigError(
                file,
                f"muscles[{k}].rest_length_m",
                f"rest_length_m ({muscle.rest_length} m{src}) equal to the path length at "
                f"rest_angle_deg = {angle:g} within {REST_LENGTH_TOL:g} m "
                "(adjust the attachment heights or rest_length_m)",
                f"a geometric path length of {length:.6f} m",
            )


# ---------------------------------------------------------------------------------------------
# Environment and motion.


def load_environment(spec: PathLike) -> Environment:
    """An environment: a built-in name ("A", "B", "C") or a file path."""
    file, env = load(resolve("env", spec), EnvSpec)
    if len(env.gravity_m_s2) != 3:
        raise ConfigError(
            file, "gravity_m_s2", "3 numbers [x, y, z] in m/s²", repr(env.gravity_m_s2)
        )
    return Environment(
        name=env.name,
        gravity=tuple(env.gravity_m_s2),
        payload_mass=env.payload_kg,
        description=env.description,
        source=file.resolve(),
    )



BUILTIN_ENVIRONMENTS = tuple(builtin_names("env"))


def environment_label(spec: str) -> str:
    """How an environment given on the command line is shown: A/B/C, or the file's name."""
    return spec if spec in BUILTIN_ENVIRONMENTS else Path(spec).name


def load_environments(spec: str) -> tuple[dict[str, Environment], str]:
    """The environments a window switches between: `spec`'s first when it is a file, then A, B
    and C; and `spec`'s label (environment_label)."""
    envs = {}
    if spec not in BUILTIN_ENVIRONMENTS:
        envs[environment_label(spec)] = load_environment(spec)
    for name in BUILTIN_ENVIRONMENTS:
        envs[name] = load_environment(name)
    return envs, environment_label(spec)

def load_motion(path: PathLike, arm: Arm) -> CosineMotion:
    """A cosine motion (eq. 25) for exactly the arm's moving joints, in their order, radians."""
    file, spec = load(resolve("motion", path), MotionSpec)
    names = arm.joint_names
    for name in spec.joints:
        if name not in names:
            fixed = any(j.name == name for j in arm.joints)
            raise ConfigError(
                file,
                f"joints.{name}",
                f"a moving joint of arm {arm.name!r} ({', '.join(names)})",
                f"{'fixed' if fixed else 'unknown'} joint {name!r}",
            )
    start, delta = [], []
    for name, i in zip(names, arm.moving, strict=True):
        if name not in spec.joints:
            raise ConfigError(
                file,
                f"joints.{name}",
                f"a [joints.{name}] table with start_deg and delta_deg "
                f"(every moving joint of arm {arm.name!r} moves)",
                "none",
            )
        jm = spec.joints[name]
        lo, hi = math.degrees(arm.joints[i].lower), math.degrees(arm.joints[i].upper)
        rng = f"{name}'s range [{lo:g}, {hi:g}] deg"
        if not _within(jm.start_deg, lo, hi):
            raise ConfigError(
                file, f"joints.{name}.start_deg", f"a start within {rng}", repr(jm.start_deg)
            )
        # eq. 25 is monotonic from start to start + delta, so both ends bound the whole motion.
        end = jm.start_deg + jm.delta_deg
        if not _within(end, lo, hi):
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
