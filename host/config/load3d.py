"""The 3-D keys of an arm file (docs/formats.md "Arm in 3-D"): joint axes and positions, link
COM vectors and inertia tensors, the tip's position, and muscles with a function-based path.
load.py calls these; every failure is a one-line ConfigError naming the file and key path."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from myoarm.host.config.schema import (
    FUNCTION_PATH_KEYS,
    POLYNOMIAL_MUSCLE_KEYS,
    SPLINE_MUSCLE_KEYS,
    SURFACE_MUSCLE_KEYS,
    ArmSpec,
    JointSpec,
    LinkSpec,
)
from myoarm.host.errors import ConfigError
from myoarm.host.model.arm import Muscle, PathPoint, PolynomialPath, SplinePath, inertia_matrix
from myoarm.host.muscles.paths import function_path

MIN_AXIS_NORM = 1e-9
LENGTH_TOL = 1e-6  # m: length_m against the distance to the next joint
MAX_TERMS = 256
MAX_SPLINE_POINTS = 1 << 20  # path_values_m: a grid of at most this many points


def vector3(file: Path, key: str, values: list[float] | None) -> tuple[float, float, float] | None:
    if values is None:
        return None
    if len(values) != 3:
        raise ConfigError(file, key, "3 numbers [x, y, z]", repr(values))
    return (float(values[0]), float(values[1]), float(values[2]))


def joint_frame(file: Path, i: int, j: JointSpec) -> dict[str, Any]:
    """Joint keyword arguments `axis` (unit) and `position` from a [[joints]] entry."""
    at = f"joints[{i}]"
    out: dict[str, Any] = {}
    axis = vector3(file, f"{at}.axis", j.axis)
    if axis is not None:
        norm = math.sqrt(sum(v * v for v in axis))
        if norm < MIN_AXIS_NORM:
            raise ConfigError(file, f"{at}.axis", "a non-zero direction", repr(j.axis))
        unit = tuple(v / norm for v in axis)
        out["axis"] = (1.0, 0.0, 0.0) if unit == (1.0, 0.0, 0.0) else unit
    position = vector3(file, f"{at}.position_m", j.position_m)
    if position is not None:
        out["position"] = position
    return out


def link_inertial(file: Path, i: int, li: LinkSpec) -> dict[str, Any]:
    """Link keyword arguments `body_com_xyz` and `body_inertia_tensor`, checked."""
    at = f"links[{i}]"
    out: dict[str, Any] = {}
    if li.com_xyz_m is not None:
        if li.com_m is not None:
            raise ConfigError(file, f"{at}.com_xyz_m", "com_m or com_xyz_m, not both",
                              repr(li.com_xyz_m))
        out["body_com_xyz"] = vector3(file, f"{at}.com_xyz_m", li.com_xyz_m)
    if li.inertia_tensor_kgm2 is not None:
        key = f"{at}.inertia_tensor_kgm2"
        six = li.inertia_tensor_kgm2
        if li.inertia_kgm2 is not None:
            raise ConfigError(file, key, "inertia_kgm2 or inertia_tensor_kgm2, not both",
                              repr(six))
        if len(six) != 6:
            raise ConfigError(file, key, "6 numbers [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] in kg m²",
                              repr(six))
        eig = np.linalg.eigvalsh(inertia_matrix(six))
        a, b, c = sorted(eig)
        if not a > 0 or a + b < c * (1 - 1e-9):
            raise ConfigError(file, key, "a positive definite inertia tensor whose principal "
                              "moments satisfy the triangle inequality",
                              f"principal moments {a:.6g}, {b:.6g}, {c:.6g}")
        out["body_inertia_tensor"] = tuple(float(v) for v in six)
    if out and li.mass_kg == 0:
        raise ConfigError(file, f"{at}.mass_kg", "a mass > 0 (the link gives com_xyz_m or "
                          "inertia_tensor_kgm2 of its body)", repr(li.mass_kg))
    return out


def tip_position(file: Path, spec: ArmSpec) -> tuple[float, float, float] | None:
    return vector3(file, "tip_position_m", spec.tip_position_m)


def check_link_lengths(file: Path, spec: ArmSpec) -> None:
    """A link's length_m is its distance to the next joint (or the tip) when that is placed."""
    ends = [(f"joints[{i + 1}].position_m", j.position_m) for i, j in enumerate(spec.joints[1:])]
    ends.append(("tip_position_m", spec.tip_position_m))
    for i, (key, end) in enumerate(ends):
        if end is None:
            continue
        d = math.sqrt(sum(float(v) ** 2 for v in end))
        li = spec.links[i]
        if abs(d - li.length_m) > LENGTH_TOL:
            raise ConfigError(file, f"links[{i}].length_m", f"the distance to {key}, {d:.9g} m "
                              f"(within {LENGTH_TOL:g} m)", repr(li.length_m))


def is_polynomial(spec: ArmSpec, k: int) -> bool:
    m = spec.muscles[k]
    return any(getattr(m, key) is not None for key in FUNCTION_PATH_KEYS)


def check_defaults(file: Path, spec: ArmSpec) -> None:
    for key in FUNCTION_PATH_KEYS:
        if getattr(spec.muscle_defaults, key) is not None:
            raise ConfigError(file, f"muscle_defaults.{key}", "no path keys in "
                              "[muscle_defaults] (each muscle gives its own path)",
                              repr(getattr(spec.muscle_defaults, key)))


def polynomial_muscle(file: Path, spec: ArmSpec, k: int, value, base: dict[str, Any]) -> Muscle:
    """A muscle with a function-based path; `value(key)` reads a key with [muscle_defaults]
    under it, `base` holds its checked strength and fiber keywords."""
    m = spec.muscles[k]
    at = f"muscles[{k}]"
    for key in SURFACE_MUSCLE_KEYS:
        if getattr(m, key) is not None:
            raise ConfigError(file, f"{at}.{key}", "no surface-path key on a muscle with "
                              "path_coefficients_m (a function-based path)",
                              repr(getattr(m, key)))
    spline = m.path_kind == "spline"
    needed = SPLINE_MUSCLE_KEYS[:1] + SPLINE_MUSCLE_KEYS[2:] if spline else POLYNOMIAL_MUSCLE_KEYS
    for key in needed:
        if getattr(m, key) is None:
            kind = 'path_kind = "spline"' if spline else "a polynomial path"
            raise ConfigError(file, f"{at}.{key}", f"a value ({kind} needs "
                              f"{', '.join(needed)})")
    for key in FUNCTION_PATH_KEYS:
        if key not in needed and key != "path_kind" and getattr(m, key) is not None:
            kind = 'path_kind = "spline"' if spline else "a polynomial path (path_kind absent " \
                'or "polynomial")'
            raise ConfigError(file, f"{at}.{key}", f"no such key with {kind}",
                              repr(getattr(m, key))[:60])
    if value("tendon_slack_length_m") is None:
        raise ConfigError(file, f"{at}.tendon_slack_length_m",
                          "a value (a function-based path has no rest length to derive it from)")
    names = [j.name for j in spec.joints]
    crossed = []
    for n, name in enumerate(m.joints):
        key = f"{at}.joints[{n}]"
        if name not in names or spec.joints[names.index(name)].fixed:
            moving = ", ".join(j.name for j in spec.joints if not j.fixed)
            why = " (a fixed joint)" if name in names else ""
            raise ConfigError(file, key, f"a moving joint ({moving})", repr(name) + why)
        idx = names.index(name)
        if crossed and idx <= crossed[-1]:
            raise ConfigError(file, key, "distinct joints in chain order", repr(name))
        crossed.append(idx)
    if not crossed:
        raise ConfigError(file, f"{at}.joints", "at least one joint", "[]")
    path = _spline(file, at, m, len(crossed)) if spline else _polynomial(file, at, m, crossed)
    link_names = [li.name for li in spec.links]
    if len(m.path_points) < 2:
        raise ConfigError(file, f"{at}.path_points", "at least 2 points (origin, insertion)",
                          f"{len(m.path_points)}")
    points = []
    for n, pt in enumerate(m.path_points):
        if pt.link not in link_names:
            raise ConfigError(file, f"{at}.path_points[{n}].link",
                              f"a link ({', '.join(link_names)})", repr(pt.link))
        xyz = vector3(file, f"{at}.path_points[{n}].at_m", pt.at_m)
        points.append(PathPoint(link_names.index(pt.link), xyz))
    _check_positive(file, at, spec, crossed, path)
    return Muscle(name=m.name, joint=None, origin=None, insertion=None, rest_length=None,
                  rest_angle=None, path=path, crossed=tuple(crossed), points=tuple(points),
                  tendon_slack_length=value("tendon_slack_length_m"), **base)


def _polynomial(file: Path, at: str, m, crossed: list[int]) -> PolynomialPath:
    terms = m.path_exponents
    if not 1 <= len(terms) <= MAX_TERMS:
        raise ConfigError(file, f"{at}.path_exponents", f"1 to {MAX_TERMS} terms",
                          f"{len(terms)} terms")
    if len(m.path_coefficients_m) != len(terms):
        raise ConfigError(file, f"{at}.path_coefficients_m",
                          f"{len(terms)} numbers, one per path_exponents term",
                          f"{len(m.path_coefficients_m)} numbers")
    for t, e in enumerate(terms):
        if len(e) != len(crossed):
            raise ConfigError(file, f"{at}.path_exponents[{t}]", f"{len(crossed)} exponents, "
                              "one per crossed joint", repr(e))
    return PolynomialPath(tuple(tuple(int(v) for v in e) for e in terms),
                          tuple(float(c) for c in m.path_coefficients_m))


def _spline(file: Path, at: str, m, d: int) -> SplinePath:
    """path_kind = "spline": the grid keys, one number per crossed joint, and its values."""
    for key in ("path_grid_lower_rad", "path_grid_step_rad", "path_grid_shape"):
        if len(getattr(m, key)) != d:
            raise ConfigError(file, f"{at}.{key}", f"{d} numbers, one per crossed joint",
                              f"{len(getattr(m, key))} numbers")
    count = math.prod(m.path_grid_shape)
    if count > MAX_SPLINE_POINTS:
        raise ConfigError(file, f"{at}.path_grid_shape", f"at most {MAX_SPLINE_POINTS} points",
                          f"{count} points")
    if len(m.path_values_m) != count:
        raise ConfigError(file, f"{at}.path_values_m", f"{count} numbers, one per grid point "
                          f"of path_grid_shape {m.path_grid_shape}",
                          f"{len(m.path_values_m)} numbers")
    return SplinePath(tuple(float(v) for v in m.path_grid_lower_rad),
                      tuple(float(v) for v in m.path_grid_step_rad),
                      tuple(int(v) for v in m.path_grid_shape),
                      tuple(float(v) for v in m.path_values_m))


def _check_positive(file: Path, at: str, spec: ArmSpec, crossed: list[int], path) -> None:
    """l^MT > 0 at the corners and the middle of the crossed joints' ranges."""
    ranges = [(math.radians(spec.joints[j].min_deg), math.radians(spec.joints[j].max_deg))
              for j in crossed]
    probes = [np.array(c) for c in itertools.product(*ranges)]
    probes.append(np.array([0.5 * (lo + hi) for lo, hi in ranges]))
    lengths, _ = function_path(path, np.array(probes))
    key = "path_values_m" if isinstance(path, SplinePath) else "path_coefficients_m"
    for q, length in zip(probes, lengths, strict=True):
        if not length > 0.0:
            deg = ", ".join(f"{math.degrees(v):g}" for v in q)
            raise ConfigError(file, f"{at}.{key}", "a path length > 0 over the "
                              "crossed joints' ranges", f"{length:.6g} m at ({deg}) deg")
