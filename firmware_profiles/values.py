"""Raw control-table values: their valid ranges, raw ⇄ SI, little-endian bytes, feature checks."""

from __future__ import annotations

import functools
import re

import numpy as np

from myoarm.firmware_profiles.profile import Item


def representable(size: int, signed: bool) -> tuple[int, int]:
    """What `size` bytes hold, signed or not."""
    bits = 8 * size
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)


def value_range(item: Item) -> tuple[int, int]:
    """The item's valid range: min…max from the file, else whatever its size can hold."""
    lo, hi = representable(item.size, item.signed)
    return (lo if item.minimum is None else item.minimum,
            hi if item.maximum is None else item.maximum)


def in_range(item: Item, value: int) -> bool:
    """`value` is within the item's valid range (value_range)."""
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


def twos_complement(value: int, size: int) -> bytes:
    """`value` little-endian in `size` bytes, two's complement for negatives. Either reading of
    the bytes is accepted (e.g. -1 or 255 for one byte); anything the size cannot hold is a
    ValueError."""
    bits = 8 * size
    if not -(1 << (bits - 1)) <= value < (1 << bits):
        raise ValueError(f"{value} does not fit in {size} byte(s)")
    return (value & ((1 << bits) - 1)).to_bytes(size, "little")


def encode(item: Item, value: int) -> bytes:
    """The item's bytes of `value` (twos_complement in the item's size; ValueError naming the
    item when the size cannot hold it)."""
    try:
        return twos_complement(value, item.size)
    except ValueError as err:
        raise ValueError(f"{item.name}: {err}") from None


def decode(item: Item, data: bytes) -> int:
    """The item's value from its little-endian bytes (signed per the item)."""
    if len(data) != item.size:
        raise ValueError(f"{item.name}: expected {item.size} byte(s), got {len(data)}")
    return int.from_bytes(data, "little", signed=item.signed)


# FAST_SYNC_READ / FAST_BULK_READ came with these firmware versions (ROBOTIS e-manual).
FAST_READ_MIN_FIRMWARE = {"430": 45, "330": 46}  # X430 v45+, X330 v46+ (e-manual)


@functools.cache  # asked for every fast read the emulator answers
def fast_read_min_firmware(model_name: str) -> int | None:
    """The firmware a model needs for FAST_SYNC_READ (None: not known to have it)."""
    m = re.match(r"X[A-Z]*(\d{3})-", model_name)
    return FAST_READ_MIN_FIRMWARE.get(m.group(1)) if m else None


def torque_factors(profiles) -> np.ndarray:
    """N·m per Present Current/Load value in SI (A, or fraction of stall), per servo:
    torque_per_amp for servos with a current sensor, stall_torque for those reporting load."""
    return np.array([p.motor.torque_per_amp if p.motor.has_current_sensor
                     else p.motor.stall_torque for p in profiles], dtype=float)
