"""The arm file of an imported OpenSim model (docs/formats.md "Arm in 3-D", "Importing an
OpenSim model"): the chain with its axes, positions and inertia, the six-number tensors, the
polynomial or spline paths, the drawing points and the Thelen figures, under a header that says
how, when and from what it was made and how well each path fits."""

from __future__ import annotations

import math

from myoarm.host.config.osim_import import BASE_JOINT, ImportedArm, ImportedMuscle
from myoarm.host.model.arm import DEFAULT_STOP_MARGIN

HEADER_MARK = "# Imported by `myoarm import osim`"
RADIUS_FRACTION = 0.1  # drawn link radius, of its length
MIN_RADIUS_M = 0.005
DEFAULT_STOP_MARGIN_DEG = math.degrees(DEFAULT_STOP_MARGIN)


def toml_number(x: float) -> str:
    return repr(float(x) + 0.0)


def toml_numbers(values) -> str:
    return "[" + ", ".join(toml_number(v) for v in values) + "]"


def toml_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def fit_lines(arm: ImportedArm) -> list[str]:
    """One line per muscle: the joints it crosses, the fit (degree or grid), the largest
    errors, and where the model's own path jumps (path_fit.find_jumps)."""
    return [f"{m.name}: over {', '.join(m.crossed)}, {m.fit.describe()}: length "
            f"{m.fit.length_error:.2e} m, moment arm {m.fit.arm_error:.2e} m"
            f"{'' if m.fit.met else ' (above ' + format(m.fit.tolerance, 'g') + ' m)'}"
            + "".join(f"; the model's path jumps {j.size_m * 1e3:+.2f} mm between "
                      f"{m.crossed[j.joint]} {math.degrees(j.lower):.1f}° and "
                      f"{math.degrees(j.upper):.1f}° (no continuous path follows it)"
                      for j in m.fit.jumps)
            for m in arm.muscles]


def path_lines(fit) -> list[str]:
    """The path keys of a fit: a polynomial's terms, or a spline's grid and values (one line
    per run along the last joint)."""
    if fit.spline is None:
        return ["path_exponents = [" + ", ".join("[" + ", ".join(str(e) for e in t) + "]"
                                                 for t in fit.exponents) + "]",
                f"path_coefficients_m = {toml_numbers(fit.coefficients)}"]
    sp = fit.spline
    run = sp.shape[-1]
    rows = [", ".join(toml_number(v) for v in sp.values[i:i + run])
            for i in range(0, len(sp.values), run)]
    return ['path_kind = "spline"', f"path_grid_lower_rad = {toml_numbers(sp.lower)}",
            f"path_grid_step_rad = {toml_numbers(sp.step)}",
            "path_grid_shape = [" + ", ".join(str(n) for n in sp.shape) + "]",
            "path_values_m = [", *(f"  {row}," for row in rows), "]"]


def muscle_lines(m: ImportedMuscle) -> list[str]:
    out = ["[[muscles]]", f"name = {toml_string(m.name)}",
           "joints = [" + ", ".join(toml_string(j) for j in m.crossed) + "]",
           *path_lines(m.fit), "path_points = ["]
    out += [f"  {{ link = {toml_string(link)}, at_m = {toml_numbers(at)} }},"
            for link, at in m.points]
    out.append("]")
    for key, value in m.figures.items():
        text = toml_string(value) if isinstance(value, str) else toml_number(value)
        out.append(f"{key} = {text}")
    return out


def arm_text(arm: ImportedArm, header: list[str], description: str) -> str:
    """The arm file's text: `header` lines as comments on top."""
    lines = [f"# {h}".rstrip() for h in header]
    g = ", ".join(f"{x:g}" for x in arm.gravity)
    lines += [
        "#",
        f"# The model's gravity: [{g}] m/s² in our frame (an arm file has none: use it",
        "# through an environment, e.g. --env B with 9.8 m/s² along -z).",
        f"# The tip (free end): {arm.tip_from}.",
        "# Path fits (largest error on the check grid between the fit's points):",
        *(f"#   {line}" for line in fit_lines(arm)),
        "# Units are in the key names; OpenSim's y-up ground is turned so that z is up: our",
        "# (x, y, z) = OpenSim's (z, x, y) (docs/formats.md).",
        "",
        f"name = {toml_string(arm.name)}",
        f"description = {toml_string(description)}",
        'tip = "tip"',
        f"tip_position_m = {toml_numbers(arm.tip)}",
        "",
        "[[joints]]",
        f"name = {toml_string(BASE_JOINT)}",
        "fixed = true",
        "angle_deg = 0.0",
    ]
    for j in arm.joints:
        lines += ["", "[[joints]]", f"name = {toml_string(j.name)}",
                  f"min_deg = {toml_number(math.degrees(j.lower))}",
                  f"max_deg = {toml_number(math.degrees(j.upper))}",
                  f"axis = {toml_numbers(j.axis)}", f"position_m = {toml_numbers(j.position)}"]
        room = min(180.0 - math.degrees(j.upper), math.degrees(j.lower) + 180.0)
        if room < DEFAULT_STOP_MARGIN_DEG:  # the stops must stay within ±180°
            lines.append(f"stop_margin_deg = {toml_number(max(0.0, math.floor(room * 1e6) / 1e6))}")
    for link in arm.links:
        radius = max(MIN_RADIUS_M, round(RADIUS_FRACTION * link.length, 3))
        lines += ["", "[[links]]", f"name = {toml_string(link.name)}",
                  f"length_m = {toml_number(link.length)}", f"radius_m = {toml_number(radius)}",
                  f"mass_kg = {toml_number(link.mass)}"]
        if link.mass > 0.0:
            lines += [f"com_xyz_m = {toml_numbers(link.com)}",
                      f"inertia_tensor_kgm2 = {toml_numbers(link.inertia)}"]
    for m in arm.muscles:
        lines += ["", *muscle_lines(m)]
    return "\n".join(lines) + "\n"
