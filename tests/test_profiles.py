"""Firmware profiles against the ROBOTIS e-manual's facts, the loader's checks, unit helpers."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from myoarm.firmware_profiles import (
    PROFILE_DIR,
    decode,
    encode,
    from_si,
    known_models,
    load_profile,
    load_profile_file,
    profile_by_number,
    to_si,
    value_range,
)
from myoarm.host.errors import ConfigError

MODELS = ["XL330-M288", "XL430-W250", "XM430-W350"]
RPM = 2 * math.pi / 60

# (address, size) of every item up to 147 in DynamixelSDK's control_table/<model>.model.
SDK_LAYOUT = {
    "XM430-W350": [(0, 2), (2, 4), (6, 1), (7, 1), (8, 1), (9, 1), (10, 1), (11, 1), (12, 1),
                   (13, 1), (20, 4), (24, 4), (31, 1), (32, 2), (34, 2), (36, 2), (38, 2),
                   (44, 4), (48, 4), (52, 4), (63, 1), (64, 1), (65, 1), (68, 1), (69, 1),
                   (70, 1), (76, 2), (78, 2), (80, 2), (82, 2), (84, 2), (88, 2), (90, 2),
                   (98, 1), (100, 2), (102, 2), (104, 4), (108, 4), (112, 4), (116, 4),
                   (120, 2), (122, 1), (123, 1), (124, 2), (126, 2), (128, 4), (132, 4),
                   (136, 4), (140, 4), (144, 2), (146, 1)],
}
SDK_LAYOUT["XL430-W250"] = [a for a in SDK_LAYOUT["XM430-W350"] if a not in ((38, 2), (102, 2))]
# The SDK's xl330 file lacks Startup Configuration (60) and Backup Ready (147), which the
# e-manual lists; the profile follows the e-manual.
SDK_LAYOUT["XL330-M288"] = sorted(SDK_LAYOUT["XM430-W350"] + [(62, 1)])
EMANUAL_EXTRA = {"XL330-M288": {(60, 1), (147, 1)}}
# Indirect Address n (2 bytes) and Indirect Data n (1 byte): (address, data, count) blocks, as
# the SDK's dynamixel_easy_sdk model files place Indirect Address/Data 1 (and the "Read" pair)
INDIRECT = {"XM430-W350": [(168, 224, 28), (578, 634, 28)],
            "XL430-W250": [(168, 224, 28), (578, 634, 28)],
            "XL330-M288": [(168, 224, 28)]}


def indirect_layout(model: str) -> set[tuple[int, int]]:
    return {pair for a, d, n in INDIRECT[model] for k in range(n)
            for pair in ((a + 2 * k, 2), (d + k, 1))}

# The e-manual's X-series control table: address → (size, name).
EMANUAL_TABLE = {
    0: (2, "Model Number"), 6: (1, "Firmware Version"), 7: (1, "ID"), 8: (1, "Baud Rate"),
    9: (1, "Return Delay Time"), 10: (1, "Drive Mode"), 11: (1, "Operating Mode"),
    44: (4, "Velocity Limit"), 48: (4, "Max Position Limit"), 52: (4, "Min Position Limit"),
    63: (1, "Shutdown"), 64: (1, "Torque Enable"), 65: (1, "LED"),
    68: (1, "Status Return Level"), 70: (1, "Hardware Error Status"),
    76: (2, "Velocity I Gain"), 78: (2, "Velocity P Gain"), 80: (2, "Position D Gain"),
    82: (2, "Position I Gain"), 84: (2, "Position P Gain"), 98: (1, "Bus Watchdog"),
    108: (4, "Profile Acceleration"), 112: (4, "Profile Velocity"), 116: (4, "Goal Position"),
    128: (4, "Present Velocity"), 132: (4, "Present Position"),
    144: (2, "Present Input Voltage"), 146: (1, "Present Temperature"),
}


def test_known_models_and_numbers():
    assert known_models() == MODELS
    assert {m: load_profile(m).model_number for m in MODELS} == {
        "XM430-W350": 1020, "XL430-W250": 1060, "XL330-M288": 1200}
    assert profile_by_number(1060) is load_profile("XL430-W250")
    with pytest.raises(KeyError, match="1234"):
        profile_by_number(1234)
    with pytest.raises(ConfigError, match="XM999"):
        load_profile("XM999")


def test_cached():
    assert load_profile("XM430-W350") is load_profile("XM430-W350")


@pytest.mark.parametrize("model", MODELS)
def test_layout_matches_sdk_and_emanual(model):
    prof = load_profile(model)
    layout = {(it.address, it.size) for it in prof.items.values()}
    assert layout == (set(SDK_LAYOUT[model]) | EMANUAL_EXTRA.get(model, set())
                      | indirect_layout(model))
    for addr, (size, name) in EMANUAL_TABLE.items():
        it = prof.item(name)
        assert (it.address, it.size) == (addr, size), name
        assert prof.at(addr) is it
    # EEPROM below Torque Enable; the items are stored in address order.
    assert all((it.memory == "EEPROM") == (it.address < 64) for it in prof.items.values())
    addresses = [it.address for it in prof.items.values()]
    assert addresses == sorted(addresses)


def test_current_items():
    xm, xl, x3 = (load_profile(m) for m in ("XM430-W350", "XL430-W250", "XL330-M288"))
    for name in ("Current Limit", "Goal Current", "Present Current"):
        assert not xl.has(name)
        assert xm.has(name) and x3.has(name)
    assert xl.at(126).name == "Present Load" and xl.at(126).unit == "0.1 %"
    assert xl.at(38) is None and xl.at(102) is None
    assert (xm.item("Current Limit").address, xm.item("Goal Current").address) == (38, 102)
    assert not xl.motor.has_current_sensor
    assert xm.motor.has_current_sensor and x3.motor.has_current_sensor
    with pytest.raises(KeyError, match="XL430-W250 has no control-table item 'Goal Current'"):
        xl.item("Goal Current")


def test_operating_modes_and_bauds():
    assert load_profile("XL430-W250").operating_modes == (1, 3, 4, 16)
    assert load_profile("XM430-W350").operating_modes == (0, 1, 3, 4, 5, 16)
    assert load_profile("XL330-M288").operating_modes == (0, 1, 3, 4, 5, 16)
    x430 = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
            6: 4_000_000, 7: 4_500_000}
    assert load_profile("XM430-W350").baud_rates == x430
    assert load_profile("XL430-W250").baud_rates == x430
    assert load_profile("XL330-M288").baud_rates == {k: v for k, v in x430.items() if k < 7}


def test_fast_read_support():
    for m in MODELS:
        prof = load_profile(m)
        # X430 needs firmware v45+, X330 v46+ for FAST_SYNC_READ / FAST_BULK_READ.
        assert prof.fast_sync_read
        assert prof.firmware_version >= (46 if m.startswith("XL330") else 45)
        assert prof.item("Firmware Version").default == prof.firmware_version


@pytest.mark.parametrize("model", MODELS)
def test_common_defaults(model):
    d = {it.name: it.default for it in load_profile(model).items.values()}
    assert d["ID"] == 1 and d["Baud Rate"] == 1
    assert d["Return Delay Time"] == 250  # 500 µs
    assert d["Operating Mode"] == 3 and d["Status Return Level"] == 2
    assert d["Max Position Limit"] == 4095 and d["Min Position Limit"] == 0
    assert d["Torque Enable"] == 0 and d["Bus Watchdog"] == 0 and d["PWM Limit"] == 885
    # Overheat, electrical shock, overload; XL330 adds input voltage (e-manual: 53).
    assert d["Shutdown"] == (53 if model == "XL330-M288" else 52)
    assert d["Present Position"] is None and d["Present Velocity"] is None


def test_model_defaults():
    xm, xl, x3 = ({it.name: it.default for it in load_profile(m).items.values()}
                  for m in ("XM430-W350", "XL430-W250", "XL330-M288"))
    gains = ("Position P Gain", "Position I Gain", "Position D Gain",
             "Velocity I Gain", "Velocity P Gain")
    assert [xm[g] for g in gains] == [800, 0, 0, 1920, 100]
    assert [xl[g] for g in gains] == [640, 0, 4000, 1000, 100]
    assert [x3[g] for g in gains] == [400, 0, 0, 1600, 180]
    # the current e-manual table gives 200 for the XM430-W350 (not 350)
    assert xm["Velocity Limit"] == 200
    assert xl["Velocity Limit"] == 265 and x3["Velocity Limit"] == 445
    assert xm["Current Limit"] == 1193 and x3["Current Limit"] == 1750


def test_motor_figures():
    xm, xl, x3 = (load_profile(m).motor for m in ("XM430-W350", "XL430-W250", "XL330-M288"))
    assert (xm.gear_ratio, xm.stall_torque, xm.rated_voltage, xm.stall_current) == (
        353.5, 4.1, 12.0, 2.3)
    assert (xl.gear_ratio, xl.stall_torque, xl.rated_voltage, xl.stall_current) == (
        258.5, 1.4, 11.1, 1.3)
    assert (x3.gear_ratio, x3.stall_torque, x3.rated_voltage, x3.stall_current) == (
        288.4, 0.52, 5.0, 1.47)
    assert xm.no_load_speed == pytest.approx(46 * RPM)
    assert xl.no_load_speed == pytest.approx(57 * RPM)
    assert x3.no_load_speed == pytest.approx(103 * RPM)
    assert xm.torque_per_amp == pytest.approx(4.1 / 2.3) == pytest.approx(1.78, abs=0.01)
    for m in (xm, xl, x3):
        assert m.pwm_max == 885 and 0 < m.no_load_current < m.stall_current


def test_unit_factors():
    xm, xl, x3 = (load_profile(m) for m in ("XM430-W350", "XL430-W250", "XL330-M288"))
    for prof in (xm, xl, x3):
        f = {it.name: (it.si_unit, it.si_factor) for it in prof.items.values()}
        assert f["Present Position"] == ("rad", pytest.approx(2 * math.pi / 4096))
        assert f["Present Velocity"] == ("rad/s", pytest.approx(0.229 * RPM))
        assert f["Present Velocity"][1] == pytest.approx(0.02398, abs=1e-5)
        assert f["Profile Acceleration"] == ("rad/s²", pytest.approx(214.577 * 2 * math.pi / 3600))
        assert f["Present Input Voltage"] == ("V", 0.1)
        assert f["Present Temperature"] == ("°C", 1.0)
        assert f["Return Delay Time"] == ("s", pytest.approx(2e-6))
        assert f["Bus Watchdog"] == ("s", pytest.approx(0.02))
        assert f["Position P Gain"] == ("", None)
    assert xm.item("Present Current").si_factor == pytest.approx(0.00269)
    assert x3.item("Present Current").si_factor == pytest.approx(0.001)
    # Present Load: 0.1 % of the 1.4 N·m stall torque.
    assert xl.item("Present Load").si_unit == "N·m"
    assert to_si(xl.item("Present Load"), 1000) == pytest.approx(1.4)


def test_signedness():
    xm = load_profile("XM430-W350")
    signed = {it.name for it in xm.items.values() if it.signed}
    assert signed == {"Homing Offset", "Bus Watchdog", "Goal PWM", "Goal Current",
                      "Goal Velocity", "Goal Position", "Present PWM", "Present Current",
                      "Present Velocity", "Present Position", "Velocity Trajectory",
                      "Position Trajectory"}


def test_si_helpers():
    xm = load_profile("XM430-W350")
    pos, vel = xm.item("Goal Position"), xm.item("Present Velocity")
    rdt = xm.item("Return Delay Time")
    assert to_si(pos, 2048) == pytest.approx(math.pi)
    assert from_si(pos, math.pi) == 2048
    assert from_si(vel, -0.229 * RPM * 10.4) == -10  # rounded
    assert from_si(rdt, 500e-6) == 250
    with pytest.raises(ValueError, match="Return Delay Time"):
        from_si(rdt, 1e-3)  # 500 > 254
    with pytest.raises(ValueError, match="Goal Position"):
        from_si(pos, 300 * 2 * math.pi)
    with pytest.raises(ValueError, match="LED"):
        to_si(xm.item("LED"), 1)
    assert value_range(xm.item("Present Position")) == (-(2**31), 2**31 - 1)
    assert value_range(xm.item("Goal Velocity")) == (-1023, 1023)


def test_encode_decode():
    xm = load_profile("XM430-W350")
    vel, wd, tick = xm.item("Present Velocity"), xm.item("Bus Watchdog"), xm.item("Realtime Tick")
    assert encode(vel, -1) == b"\xff\xff\xff\xff"
    assert encode(vel, 0x12345678) == bytes([0x78, 0x56, 0x34, 0x12])
    assert decode(vel, b"\xfe\xff\xff\xff") == -2
    assert encode(wd, -1) == encode(wd, 255) == b"\xff"
    assert decode(wd, b"\xff") == -1
    assert decode(tick, b"\xff\x7f") == 32767
    with pytest.raises(ValueError):
        encode(tick, 1 << 16)
    with pytest.raises(ValueError):
        decode(tick, b"\x00")


# ---------------------------------------------------------------------------------------------
# The loader's checks, on broken copies of a real file.


def _broken(tmp_path: Path, old: str, new: str, model: str = "XM430-W350") -> Path:
    text = (PROFILE_DIR / f"{model}.toml").read_text(encoding="utf-8")
    assert old in text, old
    path = tmp_path / f"{model}.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(("old", "new", "key", "expected"), [
    ('addr = 9,   size = 1', 'addr = 8,   size = 1', r"items\[5\]", "address ≥ 9"),  # overlap
    ('table_bytes = 662', 'table_bytes = 600', r"items\[\d+\]", "inside the table"),
    ('default = 250,', 'default = 255,', r"items\[5\].default", "within 0…254"),
    ('access = "RW", mem = "RAM",    default = 0,     min = 0,        max = 1 },',
     'access = "W",  mem = "RAM",    default = 0,     min = 0,        max = 1 },',
     r"items\[21\].access", '"R" or "RW"'),
    ('mem = "RAM",    default = 2,', 'mem = "ROM",    default = 2,', r"items\[23\].mem",
     '"EEPROM" or "RAM"'),
    ('mem = "RAM",    default = 2,', 'mem = "EEPROM", default = 2,', r"items\[23\].mem",
     "EEPROM below address 64"),
    ('unit = "2 µs"', 'unit = "2 us"', r"items\[5\].unit", "a unit listed in"),
    ('model_number = 1020', 'model_number = 1021', r"items\[0\].default", "1020|1021"),
    ('size = 2, access = "R",  mem = "EEPROM", default = 1020',
     'size = 3, access = "R",  mem = "EEPROM", default = 1020', r"items\[0\].size", "1, 2 or 4"),
    ('pwm_max = 885', 'pwm_max = 885\nspeed = 3', r"motor.speed", "one of"),
    ('operating_modes = [0, 1, 3, 4, 5, 16]', 'operating_modes = [0, 1, 3, 4, 5, 17]',
     "operating_modes", "Operating Mode's range"),
    ('model_name = "XM430-W350"', 'model_name = "XM430"', "model_name", "stem"),
    ('fast_sync_read = true', 'fast_sync_read = 1', "fast_sync_read", "bool"),
])
def test_validation_errors(tmp_path, old, new, key, expected):
    path = _broken(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_profile_file(path)
    msg = str(info.value)
    assert str(path) in msg and "\n" not in msg
    assert re.search(key, info.value.key), (info.value.key, msg)
    assert re.search(expected, msg), msg


def test_bad_toml(tmp_path):
    path = _broken(tmp_path, "items = [", "items = [[")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_profile_file(path)


def test_all_files_load_uncached():
    for m in MODELS:
        assert load_profile_file(PROFILE_DIR / f"{m}.toml") == load_profile(m)
