"""Firmware profiles: load and check firmware_profiles/<model>.toml; raw ⇄ SI and byte helpers.

The one loader used by both the host driver and the emulator (sim/). Every failure is a one-line
``ConfigError`` naming the file, the key path (``control_table.items[12].default``) and what
was expected. File format: see firmware_profiles/XM430-W350.toml.
"""

from __future__ import annotations

import math
import re
import tomllib
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

import host
from host.bus.profile import Item, MotorFigures, Profile
from host.model.errors import ConfigError

PROFILE_DIR = Path(host.__file__).resolve().parent.parent / "firmware_profiles"

_TOP_KEYS = {
    "model_name", "model_number", "firmware_version", "operating_modes", "fast_sync_read",
    "table_bytes", "baud_rates", "motor", "units", "control_table",
}
_MOTOR_KEYS = {
    "gear_ratio", "rated_voltage", "stall_torque", "stall_current", "no_load_speed_rpm",
    "no_load_current", "has_current_sensor", "pwm_max",
}
_MOTOR_OPTIONAL = {"torque_per_amp", "standby_current"}  # standby_current: informational only
_ITEM_REQUIRED = {"name", "addr", "size", "access", "mem"}
_ITEM_OPTIONAL = {"default", "min", "max", "signed", "unit", "si_unit", "si_factor"}
# X-series: EEPROM is everything below Torque Enable (64).
_EEPROM_END = 64


# ---------------------------------------------------------------------------------------------
# Loading.


def known_models() -> list[str]:
    """Model names with a profile file, sorted."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


@cache
def load_profile(model_name: str) -> Profile:
    """The profile of `model_name` (e.g. "XM430-W350"), read once per process."""
    path = PROFILE_DIR / f"{model_name}.toml"
    if not path.is_file():
        raise ConfigError(path, "", f"one of the known models {known_models()}", repr(model_name))
    return load_profile_file(path)


def profile_by_number(model_number: int) -> Profile:
    """The profile whose Model Number (item 0) is `model_number`; KeyError if none."""
    for name in known_models():
        prof = load_profile(name)
        if prof.model_number == model_number:
            return prof
    raise KeyError(f"no firmware profile with model number {model_number} (have {known_models()})")


def load_profile_file(path: str | Path) -> Profile:
    """Read and check one profile file (uncached; tests use it on broken copies)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = tomllib.load(f)
    except OSError as e:
        raise ConfigError(path, "", "a readable file", e.strerror) from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, "", "valid TOML", str(e)) from None
    return _build(path, raw)


def _need(file: Path, table: dict[str, Any], key: str, kinds: type | tuple, where: str = "") -> Any:
    full = f"{where}.{key}" if where else key
    if key not in table:
        raise ConfigError(file, full, "a value (missing)")
    value = table[key]
    # bool is an int subclass: never accept one for the other.
    if isinstance(value, bool) != (kinds is bool) or not isinstance(value, kinds):
        names = kinds.__name__ if isinstance(kinds, type) else "/".join(k.__name__ for k in kinds)
        raise ConfigError(file, full, f"a {names}", repr(value))
    return value


def _no_unknown(file: Path, table: dict[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise ConfigError(file, f"{where}.{extra[0]}" if where else extra[0],
                          f"one of {sorted(allowed)}", "an unknown key")


def _build(file: Path, raw: dict[str, Any]) -> Profile:
    _no_unknown(file, raw, _TOP_KEYS, "")
    name = _need(file, raw, "model_name", str)
    if name != file.stem:
        raise ConfigError(file, "model_name", f"the file's stem {file.stem!r}", repr(name))
    number = _need(file, raw, "model_number", int)
    firmware = _need(file, raw, "firmware_version", int)
    fast = _need(file, raw, "fast_sync_read", bool)
    table_bytes = _need(file, raw, "table_bytes", int)
    modes = _need(file, raw, "operating_modes", list)
    if not modes or not all(isinstance(m, int) and not isinstance(m, bool) for m in modes):
        raise ConfigError(file, "operating_modes", "a non-empty list of integers", repr(modes))
    bauds = _baud_rates(file, _need(file, raw, "baud_rates", dict))
    motor = _motor(file, _need(file, raw, "motor", dict))
    units = _units(file, raw.get("units", {}))
    table = _need(file, raw, "control_table", dict)
    _no_unknown(file, table, {"items"}, "control_table")
    rows = _need(file, table, "items", list, "control_table")
    items = [_item(file, i, row, units) for i, row in enumerate(rows)]
    _check_layout(file, items, table_bytes)
    by_name = {it.name: it for it in items}
    _expect_default(file, items, by_name, "Model Number", number)
    _expect_default(file, items, by_name, "Firmware Version", firmware)
    if "Operating Mode" in by_name:
        op = by_name["Operating Mode"]
        for m in modes:
            if not _in_range(op, m):
                raise ConfigError(file, "operating_modes", "values within Operating Mode's range",
                                  repr(m))
    if "Baud Rate" in by_name and not all(_in_range(by_name["Baud Rate"], k) for k in bauds):
        raise ConfigError(file, "baud_rates", "keys within Baud Rate's range", repr(sorted(bauds)))
    return Profile(
        model_name=name, model_number=number, firmware_version=firmware,
        operating_modes=tuple(modes), baud_rates=bauds, fast_sync_read=fast, motor=motor,
        items={it.name: it for it in sorted(items, key=lambda it: it.address)},
    )


def _baud_rates(file: Path, table: dict[str, Any]) -> dict[int, int]:
    out: dict[int, int] = {}
    for key, bps in table.items():
        if not key.isdigit():
            raise ConfigError(file, f"baud_rates.{key}", "an integer Baud Rate item value", key)
        if isinstance(bps, bool) or not isinstance(bps, int) or bps <= 0:
            raise ConfigError(file, f"baud_rates.{key}", "a positive bit rate", repr(bps))
        out[int(key)] = bps
    if not out:
        raise ConfigError(file, "baud_rates", "at least one rate", "none")
    return dict(sorted(out.items()))


def _motor(file: Path, table: dict[str, Any]) -> MotorFigures:
    _no_unknown(file, table, _MOTOR_KEYS | _MOTOR_OPTIONAL, "motor")
    num = (int, float)
    vals = {}
    for key in ("gear_ratio", "rated_voltage", "stall_torque", "stall_current",
                "no_load_speed_rpm", "no_load_current"):
        v = float(_need(file, table, key, num, "motor"))
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(file, f"motor.{key}", "a positive number", repr(v))
        vals[key] = v
    tpa = table.get("torque_per_amp", vals["stall_torque"] / vals["stall_current"])
    if isinstance(tpa, bool) or not isinstance(tpa, num) or not tpa > 0:
        raise ConfigError(file, "motor.torque_per_amp", "a positive number", repr(tpa))
    return MotorFigures(
        gear_ratio=vals["gear_ratio"], rated_voltage=vals["rated_voltage"],
        stall_torque=vals["stall_torque"], stall_current=vals["stall_current"],
        no_load_speed=vals["no_load_speed_rpm"] * 2 * math.pi / 60,
        no_load_current=vals["no_load_current"], torque_per_amp=float(tpa),
        has_current_sensor=_need(file, table, "has_current_sensor", bool, "motor"),
        pwm_max=_need(file, table, "pwm_max", int, "motor"),
    )


def _units(file: Path, table: dict[str, Any]) -> dict[str, tuple[str, float]]:
    out = {}
    for unit, spec in table.items():
        where = f"units.{unit!r}"
        if not isinstance(spec, dict):
            raise ConfigError(file, where, "{ si_unit = …, si_factor = … }", repr(spec))
        _no_unknown(file, spec, {"si_unit", "si_factor"}, where)
        factor = float(_need(file, spec, "si_factor", (int, float), where))
        out[unit] = (_need(file, spec, "si_unit", str, where), factor)
    return out


def _item(file: Path, i: int, row: Any, units: dict[str, tuple[str, float]]) -> Item:
    where = f"control_table.items[{i}]"
    if not isinstance(row, dict):
        raise ConfigError(file, where, "an inline table { name = …, addr = …, … }", repr(row))
    _no_unknown(file, row, _ITEM_REQUIRED | _ITEM_OPTIONAL, where)
    name = _need(file, row, "name", str, where)
    addr = _need(file, row, "addr", int, where)
    size = _need(file, row, "size", int, where)
    access = _need(file, row, "access", str, where)
    memory = _need(file, row, "mem", str, where)
    if addr < 0:
        raise ConfigError(file, f"{where}.addr", "an address ≥ 0", repr(addr))
    if size not in (1, 2, 4):
        raise ConfigError(file, f"{where}.size", "1, 2 or 4 bytes", repr(size))
    if access not in ("R", "RW"):
        raise ConfigError(file, f"{where}.access", '"R" or "RW"', repr(access))
    if memory not in ("EEPROM", "RAM"):
        raise ConfigError(file, f"{where}.mem", '"EEPROM" or "RAM"', repr(memory))
    if (memory == "EEPROM") != (addr < _EEPROM_END):
        raise ConfigError(file, f"{where}.mem", f"EEPROM below address {_EEPROM_END}, RAM above",
                          f"{memory} at {addr}")
    signed = row.get("signed", False)
    if not isinstance(signed, bool):
        raise ConfigError(file, f"{where}.signed", "true or false", repr(signed))
    ints = {}
    for key in ("default", "min", "max"):
        v = row.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
            raise ConfigError(file, f"{where}.{key}", "an integer", repr(v))
        lo, hi = _representable(size, signed)
        if v is not None and not lo <= v <= hi:
            raise ConfigError(file, f"{where}.{key}",
                              f"a {'signed' if signed else 'unsigned'} {size}-byte value", repr(v))
        ints[key] = v
    if ints["min"] is not None and ints["max"] is not None and ints["min"] > ints["max"]:
        raise ConfigError(file, f"{where}.min", f"≤ max ({ints['max']})", repr(ints["min"]))
    unit = row.get("unit", "")
    si_unit, si_factor = "", None
    if unit:
        if unit not in units and "si_factor" not in row:
            raise ConfigError(file, f"{where}.unit", f"a unit listed in [units] {sorted(units)}",
                              repr(unit))
        si_unit, si_factor = units.get(unit, ("", None))
    si_unit = row.get("si_unit", si_unit)
    si_factor = float(row["si_factor"]) if "si_factor" in row else si_factor
    item = Item(
        name=name, address=addr, size=size, access=access, memory=memory,
        default=ints["default"], minimum=ints["min"], maximum=ints["max"], signed=signed,
        unit=unit, si_unit=si_unit, si_factor=si_factor,
    )
    if item.default is not None and not _in_range(item, item.default):
        raise ConfigError(file, f"{where}.default",
                          f"within {item.minimum}…{item.maximum}", repr(item.default))
    return item


def _check_layout(file: Path, items: list[Item], table_bytes: int) -> None:
    seen: dict[str, int] = {}
    for i, it in enumerate(items):
        if it.name in seen:
            raise ConfigError(file, f"control_table.items[{i}].name",
                              f"a name not used before (items[{seen[it.name]}])", repr(it.name))
        seen[it.name] = i
        if it.address + it.size > table_bytes:
            raise ConfigError(file, f"control_table.items[{i}]",
                              f"an item inside the table (table_bytes = {table_bytes})",
                              f"{it.name!r} at {it.address}..{it.address + it.size - 1}")
    order = sorted(range(len(items)), key=lambda k: items[k].address)
    for a, b in zip(order, order[1:], strict=False):
        first, second = items[a], items[b]
        if first.address + first.size > second.address:
            raise ConfigError(file, f"control_table.items[{b}]",
                              f"an address ≥ {first.address + first.size} (after {first.name!r})",
                              f"{second.name!r} at {second.address}")


def _expect_default(file: Path, items: list[Item], by_name: dict[str, Item], name: str,
                    value: int) -> None:
    it = by_name.get(name)
    if it is not None and it.default != value:
        k = items.index(it)
        raise ConfigError(file, f"control_table.items[{k}].default",
                          f"{value} (as declared at the top of the file)", repr(it.default))


# ---------------------------------------------------------------------------------------------
# Values.


def _representable(size: int, signed: bool) -> tuple[int, int]:
    bits = 8 * size
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)


def value_range(item: Item) -> tuple[int, int]:
    """The item's valid range: min…max from the file, else whatever its size can hold."""
    lo, hi = _representable(item.size, item.signed)
    return (lo if item.minimum is None else item.minimum,
            hi if item.maximum is None else item.maximum)


def _in_range(item: Item, value: int) -> bool:
    lo, hi = value_range(item)
    return lo <= value <= hi


def to_si(item: Item, raw: int) -> float:
    """Raw register value → SI (raw × si_factor); ValueError for items without a unit."""
    if item.si_factor is None:
        raise ValueError(f"{item.name} has no SI unit")
    return raw * item.si_factor


def from_si(item: Item, value: float) -> int:
    """SI value → nearest raw value; ValueError naming the item when outside its range."""
    if item.si_factor is None:
        raise ValueError(f"{item.name} has no SI unit")
    raw = round(value / item.si_factor)
    lo, hi = value_range(item)
    if not lo <= raw <= hi:
        raise ValueError(f"{item.name}: {value} {item.si_unit} is raw {raw}, outside {lo}…{hi}")
    return raw


def encode(item: Item, value: int) -> bytes:
    """Little-endian two's complement in the item's size. Either reading of the bytes is accepted
    (e.g. -1 or 255 for a 1-byte item); anything the size cannot hold is a ValueError."""
    bits = 8 * item.size
    if not -(1 << (bits - 1)) <= value < (1 << bits):
        raise ValueError(f"{item.name}: {value} does not fit in {item.size} byte(s)")
    return (value & ((1 << bits) - 1)).to_bytes(item.size, "little")


def decode(item: Item, data: bytes) -> int:
    """The item's value from its little-endian bytes (signed per the item)."""
    if len(data) != item.size:
        raise ValueError(f"{item.name}: expected {item.size} byte(s), got {len(data)}")
    return int.from_bytes(data, "little", signed=item.signed)


# FAST_SYNC_READ / FAST_BULK_READ came with these firmware versions (REFERENCE; e-manual).
FAST_READ_MIN_FIRMWARE = {"430": 45, "330": 46}  # X430 v45+, X330 v46+ (e-manual)


def fast_read_min_firmware(model_name: str) -> int | None:
    """The firmware a model needs for FAST_SYNC_READ (None: not known to have it)."""
    m = re.match(r"X[A-Z]*(\d{3})-", model_name)
    return FAST_READ_MIN_FIRMWARE.get(m.group(1)) if m else None


def torque_factors(profiles) -> np.ndarray:
    """N·m per Present Current/Load value in SI (A, or fraction of stall), per servo:
    torque_per_amp for servos with a current sensor, stall_torque for those reporting load."""
    return np.array([p.motor.torque_per_amp if p.motor.has_current_sensor
                     else p.motor.stall_torque for p in profiles], dtype=float)
