"""The shapes of the configuration files, and their reading (used by load.py and hardware.py).

tomllib parses a file, pydantic checks its shape: unknown keys, types, single-value bounds.
Strict types (no str→number or bool→number coercion) except that an int is accepted where a
float is expected. The first pydantic error becomes a one-line ConfigError naming the file
and the key path (``muscles[2].origin.link``). What spans several values is load.py's job.
"""

from __future__ import annotations

import os
import re
import tomllib
import types
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from myoarm.host.errors import ConfigError

PathLike = str | os.PathLike[str]
S = TypeVar("S", bound=BaseModel)


Name = Annotated[str, Field(min_length=1)]
# names of an arm's parts: OpenSim refuses whitespace, / \ * + in a component's name, and a
# comma would split the CSV columns named after them
PART_NAME_PATTERN = r"^[^\s/\\*+,\x00-\x1f\x7f]+$"
PartName = Annotated[str, Field(min_length=1, pattern=PART_NAME_PATTERN)]
Num = float
Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
# an arm a desk of servos moves: bounds far beyond any such arm that keep every square and
# cube of the dynamics finite (a 1e200 m link overflowed)
MAX_LENGTH_M = 10.0
MAX_MASS_KG = 1000.0
MAX_GRAVITY_M_S2 = 1000.0  # per axis: a centrifuge's, not a planet's
Metres = Annotated[float, Field(gt=0, le=MAX_LENGTH_M)]
MetresNN = Annotated[float, Field(ge=0, le=MAX_LENGTH_M)]
Kg = Annotated[float, Field(ge=0, le=MAX_MASS_KG)]
PosKg = Annotated[float, Field(gt=0, le=MAX_MASS_KG)]
Inertia = Annotated[float, Field(gt=0, le=MAX_MASS_KG * MAX_LENGTH_M**2)]
Angle = Annotated[float, Field(ge=-180, le=180)]  # a planar hinge; the wrap arc needs |θ| ≤ π


class Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class JointSpec(Spec):
    name: PartName
    fixed: bool = False
    angle_deg: Angle | None = None
    min_deg: Angle | None = None
    max_deg: Angle | None = None
    stop_margin_deg: Annotated[float, Field(ge=0, le=30)] | None = None
    axis: list[Num] | None = None  # in the parent link's frame; default [1, 0, 0]
    position_m: list[Num] | None = None  # in the parent link's frame; default [0, 0, l]


class PointMassSpec(Spec):
    at_m: MetresNN
    mass_kg: PosKg


class LinkSpec(Spec):
    name: PartName
    length_m: Metres
    radius_m: Metres
    mass_kg: Kg
    com_m: MetresNN | None = None
    inertia_kgm2: Inertia | None = None
    point_masses: list[PointMassSpec] = []
    com_xyz_m: list[Num] | None = None  # the body's COM in the link frame
    inertia_tensor_kgm2: list[Num] | None = None  # Ixx, Iyy, Izz, Ixy, Ixz, Iyz about the COM


class ActuatorSpec(Spec):
    joint: Name
    rotor_inertia_kgm2: NonNeg | None = None
    coulomb_friction_nm: NonNeg | None = None
    viscous_friction_nm_s: NonNeg | None = None
    current_offset_a: Num = 0.0
    static_friction_nm: NonNeg | None = None
    stribeck_velocity_rad_s: Pos | None = None
    stribeck_exponent: Pos | None = None
    load_friction: NonNeg | None = None
    torque_constant_nm_a: Pos | None = None
    winding_resistance_ohm: Pos | None = None
    position_p_divisor: Pos | None = None


class AttachmentSpec(Spec):
    link: Name
    phi_deg: Num
    height_m: MetresNN


class PathPointSpec(Spec):
    link: Name
    at_m: list[Num]  # [x, y, z] in the link's frame


class MuscleKeys(Spec):
    """Every key a muscle may set; all optional so [muscle_defaults] can hold any of them."""

    joint: Name | None = None
    rest_angle_deg: Angle | None = None
    origin: AttachmentSpec | None = None
    insertion: AttachmentSpec | None = None
    max_isometric_force_n: Pos | None = None
    optimal_fiber_length_m: Metres | None = None
    pennation_deg: Annotated[float, Field(ge=0, lt=90)] | None = None
    rest_length_m: Metres | None = None
    max_contraction_velocity_l0_per_s: Pos | None = None
    tendon_slack_length_m: Metres | None = None
    # a function-based path (docs/formats.md "Arm in 3-D"): set on the muscle itself
    joints: list[Name] | None = None
    path_exponents: list[list[Annotated[int, Field(ge=0, le=12)]]] | None = None
    path_coefficients_m: list[Num] | None = None
    path_points: list[PathPointSpec] | None = None
    # or a spline path (path_kind = "spline", docs/method.md §20 eq. P3)
    path_kind: Literal["polynomial", "spline"] | None = None
    path_grid_lower_rad: list[Num] | None = None
    path_grid_step_rad: list[Pos] | None = None
    path_grid_shape: list[Annotated[int, Field(ge=4)]] | None = None
    path_values_m: list[Num] | None = None
    # Thelen 2003 curves (docs/method.md §20): curves = "thelen2003" and its parameters
    curves: Literal["zajac", "thelen2003"] | None = None
    fmax_tendon_strain: Pos | None = None
    fmax_muscle_strain: Pos | None = None
    kshape_active: Pos | None = None
    kshape_passive: Pos | None = None
    af: Pos | None = None
    flen: Annotated[float, Field(gt=1)] | None = None
    fv_linear_extrap_threshold: Pos | None = None
    max_pennation_deg: Annotated[float, Field(gt=0, le=90)] | None = None
    min_activation: Annotated[float, Field(ge=0, lt=1)] | None = None
    max_activation: Annotated[float, Field(gt=0, le=1)] | None = None


class MuscleSpec(MuscleKeys):
    name: PartName


class ArmSpec(Spec):
    name: PartName
    description: str = ""
    tip: PartName
    joints: list[JointSpec]
    links: list[LinkSpec]
    muscle_defaults: MuscleKeys = MuscleKeys()
    muscles: list[MuscleSpec] = []
    actuators: list[ActuatorSpec] = []
    tip_position_m: list[Num] | None = None  # in the last link's frame; default [0, 0, l]


class EnvSpec(Spec):
    name: Name
    description: str = ""
    gravity_m_s2: list[Annotated[float, Field(ge=-MAX_GRAVITY_M_S2, le=MAX_GRAVITY_M_S2)]]
    payload_kg: Kg = 0.0


class JointMotionSpec(Spec):
    start_deg: Num
    delta_deg: Num


class MotionSpec(Spec):
    name: Name
    description: str = ""
    kind: Literal["cosine"] = "cosine"
    duration_s: Pos
    joints: dict[str, JointMotionSpec]


class FourierJointSpec(Spec):
    offset_deg: Num = 0.0
    sin_deg: list[Num]  # a_k, harmonic k = 1, 2, …
    cos_deg: list[Num]  # b_k


class FourierMotionSpec(Spec):
    """A motion file with kind = "fourier": a finite Fourier series per joint."""

    name: Name
    description: str = ""
    kind: Literal["fourier"]
    period_s: Pos
    periods: Annotated[int, Field(ge=1)] = 1
    joints: dict[str, FourierJointSpec]


# Muscle keys that must end up with a value (from the muscle or from [muscle_defaults]).
POLYNOMIAL_MUSCLE_KEYS = ("joints", "path_exponents", "path_coefficients_m", "path_points")
SPLINE_MUSCLE_KEYS = ("joints", "path_kind", "path_grid_lower_rad", "path_grid_step_rad",
                      "path_grid_shape", "path_values_m", "path_points")
FUNCTION_PATH_KEYS = tuple(dict.fromkeys(POLYNOMIAL_MUSCLE_KEYS + SPLINE_MUSCLE_KEYS))
SURFACE_MUSCLE_KEYS = ("joint", "rest_angle_deg", "origin", "insertion", "rest_length_m")
THELEN_KEYS = ("fmax_tendon_strain", "fmax_muscle_strain", "kshape_active", "kshape_passive",
               "af", "flen", "fv_linear_extrap_threshold", "max_pennation_deg")
CURVE_KEYS = ("curves", *THELEN_KEYS, "min_activation", "max_activation")
REQUIRED_MUSCLE_KEYS = tuple(k for k in MuscleKeys.model_fields
                             if k != "tendon_slack_length_m" and k not in FUNCTION_PATH_KEYS
                             and k not in CURVE_KEYS)

# ---------------------------------------------------------------------------------------------
# Reading and shape validation.


def read_toml(path: Path, text: str | None = None) -> dict[str, Any]:
    """The TOML table of `path` (of `text` when given: a copy of the file kept elsewhere, e.g.
    in a log; `path` then only names it in errors)."""
    try:
        if text is None:
            text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(path, "", "an existing TOML file", "no such file") from None
    except IsADirectoryError:
        raise ConfigError(path, "", "a TOML file", "a directory") from None
    except OSError as e:
        raise ConfigError(path, "", "a readable TOML file", e.strerror or type(e).__name__) from e
    except UnicodeDecodeError as e:
        raise ConfigError(path, "", "UTF-8 text", f"undecodable byte at offset {e.start}") from e
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        # Python 3.11's error has no lineno attribute; the line is in the message, or it is
        # "at end of document" (an unclosed array or string), i.e. the last line.
        found = re.search(r"line (\d+)", msg)
        line = found.group(1) if found else str(text.count("\n") + (not text.endswith("\n")))
        raise ConfigError(path, f"line {line}", "valid TOML", msg) from e


def _key(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _unoptional(ann: Any) -> Any:
    if get_origin(ann) in (Union, types.UnionType):
        ann = next(a for a in get_args(ann) if a is not type(None))
    return ann


def _model_at(model: type[BaseModel], loc: tuple[int | str, ...]) -> type[BaseModel] | None:
    """The spec class that validates the table at `loc` (to list its allowed keys)."""
    ann: Any = model
    for part in loc:
        ann = _unoptional(ann)
        if get_origin(ann) is list:
            ann = get_args(ann)[0]
        elif get_origin(ann) is dict:
            ann = get_args(ann)[1]
        elif isinstance(ann, type) and issubclass(ann, BaseModel) and part in ann.model_fields:
            ann = ann.model_fields[part].annotation
        else:
            return None
    ann = _unoptional(ann)
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


_EXPECTED = {
    "missing": "a value (required key)",
    "float_type": "a number",
    "string_type": "a string",
    "bool_type": "true or false",
    "list_type": "an array",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "finite_number": "a finite number",
    "string_too_short": "a non-empty string",
    "string_pattern_mismatch": "a name without spaces, control characters or any of "
                               "/ \\ * + , (OpenSim and the CSV columns cannot carry them)",
}


def validate(model: type[S], data: dict[str, Any], file: Path) -> S:
    try:
        return model.model_validate(data)
    except ValidationError as e:
        errors = e.errors()
    err = errors[0]
    # A misspelt key shows up as "x missing" plus "y unknown" in the same table: the unknown
    # key is the useful one to report.
    if err["type"] == "missing":
        extra = [
            x for x in errors if x["type"] == "extra_forbidden" and x["loc"][:-1] == err["loc"][:-1]
        ]
        err = extra[0] if extra else err
    loc = err["loc"]
    if err["type"] == "extra_forbidden":
        owner = _model_at(model, loc[:-1])
        known = f" ({', '.join(owner.model_fields)})" if owner else ""
        raise ConfigError(file, _key(loc), f"a known key{known}", f"unknown key {loc[-1]!r}")
    ctx = err.get("ctx", {})
    bounds = {
        "greater_than": "> {gt}",
        "greater_than_equal": ">= {ge}",
        "less_than": "< {lt}",
        "less_than_equal": "<= {le}",
    }
    if err["type"] in bounds:
        expected = "a number " + bounds[err["type"]].format(**ctx)
    else:
        expected = _EXPECTED.get(err["type"], err["msg"].removeprefix("Input should be "))
    got = None if err["type"] == "missing" else repr(err["input"])
    raise ConfigError(file, _key(loc), expected, got)


def load(path: PathLike, model: type[Spec], text: str | None = None) -> tuple[Path, Any]:
    file = Path(path)
    return file, validate(model, read_toml(file, text), file)
