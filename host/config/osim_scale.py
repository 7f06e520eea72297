"""An imported OpenSim model put on another arm's links (`myoarm import osim --scale-to ARM`,
docs/method.md §20 "Scaled onto another arm", docs/formats.md "Importing an OpenSim model").

The output arm is the target's links, joints, masses and ranges (a planar arm, §2), carrying the
model's muscles: their paths fitted on the model scaled to the target's link lengths
(osim_import.read_osim with link_lengths) over the target's ranges, their figures the scaled
model's with F0 times one strength factor. Joint angles map one to one, q_model = q_target (both
turn the distal link about +x; checked here). For drawing, every path point is turned about x
by the one angle θ that lays the model's first moving link along +z (the target links' axis),
base link; one rotation for all links keeps the drawn points rigid on their links at every pose.
A point nearer the link's axis than its drawn surface (the target's links are thicker than the
model's bones) is moved out along ±y, to the muscle's side (−y for a flexor of its distal
crossed joint, +y for an extensor, as the planar arms' muscles, §3), CLEARANCE_M above the
surface, so that the muscle is drawn outside the link; the paths' lengths are the polynomial's,
not the drawn points'.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from myoarm.host.config.osim_import import BASE_LINK, ImportedArm, ImportedMuscle
from myoarm.host.config.osim_writer import muscle_lines, toml_number, toml_numbers, toml_string
from myoarm.host.errors import ConfigError
from myoarm.host.model.arm import DEFAULT_STOP_MARGIN, Arm
from myoarm.host.muscles.paths import function_path

MIN_AXIS_X = math.cos(math.radians(25.0))  # a model joint's axis within 25° of +x
CLEARANCE_M = 0.004  # drawn points this far outside the link's cylinder


@dataclasses.dataclass(frozen=True)
class ScaledArm:
    name: str  # the output arm's
    target: Arm  # links, joints, masses, ranges of the output
    model: ImportedArm  # the scaled model's import, fitted over the target's ranges
    theta: float  # rad: the drawing rotation about x, model link frames → target link frames
    muscles: tuple[ImportedMuscle, ...]  # points in the target's link frames, F0 scaled
    strength: float  # the factor on every F0


def check_target(target: Arm, file: Path) -> None:
    """The target must be a planar arm: one fixed base joint, then moving joints only, no point
    masses or actuators (the output file does not carry them)."""
    if not target.planar:
        raise ConfigError(file, "joints", "a planar arm to scale onto (no axis, position_m, "
                          "tip_position_m, com_xyz_m or inertia_tensor_kgm2)", "a 3-D arm")
    kinds = [j.fixed for j in target.joints]
    if not kinds[0] or any(kinds[1:]):
        raise ConfigError(file, "joints", "a fixed base joint followed by moving joints only",
                          ", ".join(("fixed " if f else "") + j.name
                                    for f, j in zip(kinds, target.joints, strict=True)))
    if target.actuators:
        raise ConfigError(file, "actuators", "an arm without [[actuators]] to scale onto",
                          f"{len(target.actuators)} actuators")
    for i, link in enumerate(target.links):
        if link.point_masses:
            raise ConfigError(file, f"links[{i}].point_masses", "a link without point masses "
                              "to scale onto", f"{len(link.point_masses)} point masses")


def ranges_for(target: Arm, model: ImportedArm, file: Path) -> dict[str, tuple[float, float]]:
    """The model coordinates' fit ranges: the target's joint ranges (q_model = q_target), after
    checking that each model joint turns about +x like the target's."""
    moving = target.joints[1:]
    if len(moving) != len(model.joints):
        raise ConfigError(file, "joints", f"{len(model.joints)} moving joints, as "
                          f"{model.source.name} has", f"{len(moving)}")
    for jm in model.joints:
        if jm.axis[0] < MIN_AXIS_X:
            raise ConfigError(model.source, f"jointset/{jm.name}", "an axis within 25° of +x "
                              "(our frame), turning like the planar arm's joints",
                              f"axis {toml_numbers(jm.axis)}")
    return {jm.name: (jt.lower, jt.upper) for jm, jt in zip(model.joints, moving, strict=True)}


def drawing_angle(model: ImportedArm) -> float:
    """θ: Rot(x, θ) turns the model's first moving link (to the next joint or the tip) onto +z."""
    end = model.joints[1].position if len(model.joints) > 1 else model.tip
    return math.pi / 2.0 - math.atan2(end[2], end[1])


def _rot_x(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def scaled_arm(target: Arm, model: ImportedArm, name: str, strength: float = 1.0) -> ScaledArm:
    """The model's muscles on the target's links: crossed joints renamed, points turned into
    the target's link frames, F0 times `strength`."""
    theta = drawing_angle(model)
    turn = _rot_x(theta)
    names = {jm.name: jt.name for jm, jt in zip(model.joints, target.joints[1:], strict=True)}
    links = {lm.name: lt for lm, lt in zip(model.links, target.links, strict=True)}
    shoulder = np.array(model.joints[0].position)
    by_name = {j.name: j for j in model.joints}
    top = np.array([0.0, 0.0, target.links[0].length])
    muscles = []
    for m in model.muscles:
        side = _side(m, [by_name[j] for j in m.crossed])
        points = []
        for link, at in m.points:
            p = np.array(at)
            p = turn @ (p - shoulder) + top if link == BASE_LINK else turn @ p
            p = _outside(p, links[link].radius + CLEARANCE_M, side)
            points.append((links[link].name, tuple(float(v) + 0.0 for v in p)))
        figures = dict(m.figures)
        figures["max_isometric_force_n"] = strength * figures["max_isometric_force_n"]
        muscles.append(dataclasses.replace(m, crossed=tuple(names[j] for j in m.crossed),
                                           points=tuple(points), figures=figures))
    return ScaledArm(name, target, model, theta, tuple(muscles), strength)


def _side(m: ImportedMuscle, crossed) -> float:
    """−1 (drawn on −y) when the muscle's moment arm about its distal crossed joint at the
    middle of the ranges is positive (a flexor, §3), else +1."""
    mid = np.array([[0.5 * (j.lower + j.upper) for j in crossed]])
    _, arms = function_path(m.fit.path, mid)
    return -1.0 if arms[0, -1] > 0.0 else 1.0


def _outside(p: np.ndarray, radius: float, side: float) -> np.ndarray:
    """`p` (link frame, the link along +z) with y moved to the `side` of the axis until it is
    `radius` from the axis; unchanged when it is there already."""
    need = math.sqrt(max(radius * radius - p[0] * p[0], 0.0))
    if side * p[1] >= need:
        return p
    return np.array([p[0], side * need, p[2]])


def scaled_text(arm: ScaledArm, header: list[str], description: str) -> str:
    """The arm file: `header` as comments, the target's joints and links, the muscles."""
    t = arm.target
    lines = [f"# {h}".rstrip() for h in header]
    lines += ["", f"name = {toml_string(arm.name)}", f"description = {toml_string(description)}",
              f"tip = {toml_string(t.tip)}"]
    for j in t.joints:
        lines += ["", "[[joints]]", f"name = {toml_string(j.name)}"]
        if j.fixed:
            lines += ["fixed = true", f"angle_deg = {toml_number(math.degrees(j.angle))}"]
            continue
        lines += [f"min_deg = {toml_number(math.degrees(j.lower))}",
                  f"max_deg = {toml_number(math.degrees(j.upper))}"]
        if j.stop_margin != DEFAULT_STOP_MARGIN:
            lines.append(f"stop_margin_deg = {toml_number(math.degrees(j.stop_margin))}")
    for link in t.links:
        lines += ["", "[[links]]", f"name = {toml_string(link.name)}",
                  f"length_m = {toml_number(link.length)}",
                  f"radius_m = {toml_number(link.radius)}",
                  f"mass_kg = {toml_number(link.body_mass)}"]
        if link.body_com is not None:
            lines.append(f"com_m = {toml_number(link.body_com)}")
        if link.body_inertia is not None:
            lines.append(f"inertia_kgm2 = {toml_number(link.body_inertia)}")
    for m in arm.muscles:
        lines += ["", *muscle_lines(m)]
    return "\n".join(lines) + "\n"
