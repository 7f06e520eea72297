"""One simulated DYNAMIXEL X servo: its control table and what each instruction does to it.

The table is raw bytes laid out by the firmware profile (myoarm.firmware_profiles). Instruction
methods return a Protocol 2.0 error number (sim.protocol.Err); sim.dispatch turns them into
status packets and decides who answers. The physics (sim.plant) talks to the servo once per
step through `command()` and `report()` in raw register units (sim.interface).

Behaviour follows the ROBOTIS e-manual (X-series control table, Protocol 2.0 page). Where the
manual is silent the choice is marked "(assumed)".
"""

from __future__ import annotations

import math
import struct

from myoarm.firmware_profiles import (
    Item,
    Profile,
    encode,
    representable,
    twos_complement,
    value_range,
)
from myoarm.firmware_profiles.protocol import ALERT, ALL_HARDWARE_ERRORS, TICKS_PER_REV, Err
from myoarm.sim.interface import MotorCommand, MotorReadings

EXTENDED_RANGE = 1_048_575  # Goal Position in extended / current-based position mode
POSITION_MODES = (3, 4, 5)
_DRIVE_MODE_BITS = 0b1101  # reverse, time-based profile, torque on by goal update
_SHUTDOWN_BITS = ALL_HARDWARE_ERRORS  # Shutdown may select any of the defined bits
_GOALS = frozenset(("Goal PWM", "Goal Current", "Goal Velocity", "Goal Position"))
_CLEAR_MAGIC = b"\x44\x58\x4c\x22"
_RESET_KEEP = {0xFF: (), 0x01: ("ID",), 0x02: ("ID", "Baud Rate")}


_MEASURED = ("Realtime Tick", "Moving", "Moving Status", "Present PWM", "Present Current",
             "Present Load", "Present Velocity", "Present Position", "Velocity Trajectory",
             "Position Trajectory", "Present Input Voltage", "Present Temperature")
_FORMATS = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h", (4, False): "I",
            (4, True): "i"}


def _measured_block(items: list[Item], start: int) -> tuple[list[tuple[str, int, int]],
                                                            struct.Struct]:
    """The measured items from `start` on, as (name, min, max) and one packing struct; they
    must be contiguous (they are on every X-series table)."""
    block = [it for it in items if it.name in _MEASURED and it.address >= start]
    fmt, at, names = "<", start, []
    for it in block:
        if it.address != at:
            raise ValueError(f"measured items not contiguous at {it.name} ({it.address})")
        fmt += _FORMATS[(it.size, it.signed)]
        names.append((it.name, *representable(it.size, it.signed)))
        at += it.size
    return names, struct.Struct(fmt)


class Servo:
    """A servo with `profile`'s factory control table; ID and Baud Rate may start elsewhere
    (Baud Rate as the item's value `baud_index` or as a bit rate `baud_bps`)."""

    def __init__(self, profile: Profile, servo_id: int, *, baud_index: int | None = None,
                 baud_bps: int | None = None) -> None:
        self.profile = profile
        # The last report not yet in the table, and the Hardware Error bits last applied: with
        # hundreds of servos on a bare bus, writing every servo's block at every physics batch
        # cost more than the physics (see report); a servo's block is written when it is read.
        self._pending: tuple[MotorReadings, float] | None = None
        self._raised = 0
        # report() writes the measured block (Realtime Tick … Present Temperature) in one go
        self._measured_from = profile.item("Realtime Tick").address
        self._items = sorted(profile.items.values(), key=lambda it: it.address)
        # the item each address belongs to (None in gaps): a write finds its items by slicing
        self._item_at: list[Item | None] = [None] * profile.table_size
        for it in self._items:
            self._item_at[it.address:it.address + it.size] = [it] * it.size
        # name -> (start, end, signed): get() runs thousands of times per second of physics.
        self._slots = {it.name: (it.address, it.address + it.size, it.signed) for it in self._items}
        unpackers = {key: struct.Struct("<" + fmt).unpack_from for key, fmt in _FORMATS.items()}
        self._readers = {it.name: (unpackers[(it.size, it.signed)], it.address,
                                   it.address + it.size) for it in self._items}
        self._ranges = {it.name: value_range(it) for it in self._items}  # items are frozen
        self._table = bytearray(profile.table_size)
        for it in self._items:
            self._put(self._table, it, it.default or 0)
        lo, hi = value_range(profile.item("ID"))
        if not lo <= servo_id <= hi:
            raise ValueError(f"servo ID {servo_id} outside {lo}…{hi}")
        self.set("ID", servo_id)
        if baud_bps is not None:
            by_rate = {bps: k for k, bps in profile.baud_rates.items()}
            if baud_bps not in by_rate or baud_index not in (None, by_rate[baud_bps]):
                raise ValueError(f"{profile.model_name} has no Baud Rate of {baud_bps} bit/s")
            baud_index = by_rate[baud_bps]
        if baud_index is not None:
            if baud_index not in profile.baud_rates:
                raise ValueError(f"{profile.model_name} has no Baud Rate value {baud_index}")
            self.set("Baud Rate", baud_index)
        self._latched = 0  # Hardware Error Status bits that shut the motor down (until REBOOT)
        self._registered: tuple[int, bytes] | None = None  # REG_WRITE (address, data)
        self._last_instruction = 0.0  # Bus Watchdog reference
        self._hold: int | None = None  # plant-frame position held after a watchdog trip
        self._offset = 0  # ticks added to the plant's position (multi-turn reset by CLEAR/REBOOT)
        self._boot: float | None = None  # Realtime Tick origin, set by the first report
        self._seed_goal = True  # Goal Position := Present Position at the first report
        self._command_key: tuple | None = None
        self._measured_items, self._measured_struct = _measured_block(self._items,
                                                                      self._measured_from)
        self._command: MotorCommand | None = None
        # Indirect Data byte address -> address of its Indirect Address item (the pointer)
        self._indirect = {
            it.address: self._slots["Indirect Address " + it.name.rsplit(" ", 1)[1]][0]
            for it in self._items if it.name.startswith("Indirect Data ")}
        self._indirect_names = {it.name for it in self._items
                                if it.name.startswith("Indirect Address ")}
        data = sorted(self._indirect)
        self._indirect_span = (data[0], data[-1] + 1) if data else (0, 0)
        self._defined = bytearray(len(self._table))  # 1 where an item has a byte
        for it in self._items:
            self._defined[it.address:it.address + it.size] = b"\x01" * it.size

    # -----------------------------------------------------------------------------------------
    # Table access (internal: no access or range checks).

    @staticmethod
    def _put(table: bytearray, it: Item, value: int) -> None:
        table[it.address:it.address + it.size] = encode(it, value)

    def _slot(self, name: str) -> tuple[int, int, bool]:
        slot = self._slots.get(name)
        if slot is None:
            self.profile.item(name)  # raises KeyError naming the model
        return slot

    def get(self, name: str) -> int:
        # ~100 calls a 200 Hz cycle: one dict lookup and one unpack, no slice copied
        reader = self._readers.get(name)
        if reader is None:
            self.profile.item(name)  # raises KeyError naming the model
        unpack, start, end = reader
        if self._pending is not None and end > self._measured_from:
            self.sync()
        return unpack(self._table, start)[0]

    def set(self, name: str, value: int) -> None:
        start, end, _ = self._slot(name)
        if self._pending is not None and end > self._measured_from:
            self.sync()
        try:
            self._table[start:end] = twos_complement(value, end - start)
        except ValueError as err:
            raise ValueError(f"{name}: {err}") from None

    def _set_clipped(self, name: str, value: int) -> None:
        """Store a measured value, saturating at what the item can hold."""
        start, end, signed = self._slots[name]
        lo, hi = representable(end - start, signed)
        self.set(name, min(max(int(value), lo), hi))

    def _get_or(self, name: str, default: int) -> int:
        return self.get(name) if name in self._slots else default

    @property
    def table(self) -> bytes:
        self.sync()
        return bytes(self._table)

    @property
    def id(self) -> int:
        return self.get("ID")

    servo_id = id

    @property
    def secondary_id(self) -> int | None:
        """Secondary (Shadow) ID when active (0…252): the servo obeys it but never answers."""
        value = self._get_or("Secondary(Shadow) ID", 255)
        return value if value <= 252 else None

    @property
    def baud_bps(self) -> int:
        """The current bit rate; a Baud Rate write takes effect once its reply has gone out."""
        return self.profile.baud_rates[self.get("Baud Rate")]

    @property
    def return_delay_s(self) -> float:
        return self.get("Return Delay Time") * 2e-6

    @property
    def status_return_level(self) -> int:
        return self.get("Status Return Level")

    @property
    def torque_enabled(self) -> bool:
        return self.get("Torque Enable") == 1

    @property
    def watchdog_tripped(self) -> bool:
        return self.get("Bus Watchdog") == -1

    def error_byte(self, err: int) -> int:
        """Status ERR byte: the error number plus the alert bit while a hardware error stands."""
        return int(err) | (ALERT if self.get("Hardware Error Status") else 0)

    # -----------------------------------------------------------------------------------------
    # Instructions.

    def note_instruction(self, now: float) -> None:
        """An instruction packet for this servo (or broadcast) arrived: feeds the Bus Watchdog."""
        self._last_instruction = now

    def ping(self) -> bytes:
        model = self.get("Model Number").to_bytes(2, "little")
        return model + bytes([self.get("Firmware Version")])

    def read(self, address: int, length: int) -> tuple[Err, bytes]:
        """Raw bytes; gaps between items read as 0; an Indirect Data byte reads the byte its
        Indirect Address points at. Past the table, or only undefined addresses: access error,
        no data."""
        self.sync()
        if length == 0:
            return Err.DATA_LENGTH, b""  # (assumed)
        if address + length > len(self._table) or not any(
                self._defined[address:address + length]):
            return Err.ACCESS, b""
        out = self._table[address:address + length]
        lo, hi = self._indirect_span
        if address < hi and address + length > lo:
            for a in range(max(address, lo), min(address + length, hi)):
                ptr = self._indirect.get(a)
                if ptr is not None:
                    out[a - address] = self._table[self._pointer(ptr)]
        return Err.NONE, bytes(out)

    def _pointer(self, at: int) -> int:
        return int.from_bytes(self._table[at:at + 2], "little")

    def write(self, address: int, data: bytes, now: float) -> Err:
        self.sync()
        err, scratch, covered = self._check_redirected(address, data)
        if err == Err.NONE:
            self._commit(scratch, covered, now)
        return err

    def _check_redirected(self, address: int, data: bytes
                          ) -> tuple[Err, bytearray | bytes, list[Item]]:
        """All or nothing: every run of the (redirected) write is checked on the table the runs
        before it leave."""
        scratch: bytearray | bytes = self._table
        covered: list[Item] = []
        for part_address, part in self._redirect(address, data):
            err, scratch, part_covered = self._check_write(part_address, part, scratch)
            if err != Err.NONE:
                return err, self._table, []
            covered += part_covered
        return Err.NONE, scratch, covered

    def _redirect(self, address: int, data: bytes) -> list[tuple[int, bytes]]:
        """The write as (address, bytes) runs on the real table: Indirect Data bytes go where
        their Indirect Address points, consecutive pointers joined into one run."""
        lo, hi = self._indirect_span
        if not (address < hi and address + len(data) > lo):
            return [(address, bytes(data))]
        runs: list[list] = []
        for k, byte in enumerate(data):
            ptr = self._indirect.get(address + k)
            target = address + k if ptr is None else self._pointer(ptr)
            if runs and runs[-1][0] + len(runs[-1][1]) == target and (ptr is None) == runs[-1][2]:
                runs[-1][1].append(byte)
            else:
                runs.append([target, bytearray([byte]), ptr is None])
        return [(a, bytes(b)) for a, b, _ in runs]

    def reg_write(self, address: int, data: bytes) -> Err:
        """Checked now, applied by ACTION (a second REG_WRITE replaces the first)."""
        self.sync()
        err = self._check_redirected(address, data)[0]
        if err == Err.NONE:
            self._registered = (address, bytes(data))
            self.set("Registered Instruction", 1)
        return err

    def action(self, now: float) -> Err:
        self.sync()
        if self._registered is None:
            return Err.INSTRUCTION  # ACTION without REG_WRITE (e-manual)
        address, data = self._registered
        self._registered = None
        self.set("Registered Instruction", 0)
        return self.write(address, data, now)

    def factory_reset(self, option: int, now: float) -> Err:
        """0xFF all, 0x01 all but ID, 0x02 all but ID and Baud Rate; then a reboot. Refused
        while torque is on, like any EEPROM write (assumed)."""
        self.sync()
        if option not in _RESET_KEEP:
            return Err.DATA_RANGE
        if self.torque_enabled:
            return Err.ACCESS
        kept = {name: self.get(name) for name in _RESET_KEEP[option]}
        for it in self._items:
            if it.memory == "EEPROM":
                self._put(self._table, it, it.default or 0)
        for name, value in kept.items():
            self.set(name, value)
        return self.reboot(now)

    def reboot(self, now: float) -> Err:
        """RAM back to defaults (torque off, Hardware Error Status 0); measured values stay until
        the next physics step; multi-turn information is lost (position within one turn)."""
        self.sync()
        for it in self._items:
            if it.memory == "RAM" and it.default is not None:
                self._put(self._table, it, it.default)
        self._latched = 0
        self._registered = None
        self._hold = None
        self._boot = now
        self._seed_goal = True
        self._wrap_turns()
        return Err.NONE

    def clear(self, params: bytes) -> Err:
        """CLEAR 01 44 58 4C 22: Present Position back into one turn; Result Fail while moving."""
        self.sync()
        if len(params) != 5:
            return Err.DATA_LENGTH  # (assumed)
        if params[0] != 0x01 or params[1:] != _CLEAR_MAGIC:
            return Err.DATA_RANGE  # reserved options (assumed)
        if self.get("Moving"):
            return Err.RESULT_FAIL
        self._wrap_turns()
        return Err.NONE

    def _wrap_turns(self) -> None:
        present = self.get("Present Position")
        delta = present % TICKS_PER_REV - present
        if not delta:
            return
        self._offset += delta
        for name in ("Present Position", "Position Trajectory", "Goal Position"):
            self._set_clipped(name, self.get(name) + delta)

    # -----------------------------------------------------------------------------------------
    # Write checking: all or nothing.

    def _check_write(self, address: int, data: bytes, base: bytearray | bytes | None = None
                     ) -> tuple[Err, bytearray, list[Item]]:
        """(error, the would-be table, the items written) of writing `data` at `address` onto
        `base` (default: the table)."""
        base = self._table if base is None else base
        end = address + len(data)
        if not data:
            return Err.DATA_LENGTH, base, []
        if end > len(self._table):
            return Err.ACCESS, base, []
        covered: list[Item] = []
        for it in self._item_at[address:end]:
            if it is not None and (not covered or it is not covered[-1]):
                covered.append(it)
        if not covered:
            return Err.ACCESS, base, []  # only undefined addresses
        if covered[0].address < address or covered[-1].address + covered[-1].size > end:
            return Err.DATA_LENGTH, base, []  # part of a multi-byte item
        if any(it.access == "R" for it in covered):
            return Err.ACCESS, base, []
        if self.torque_enabled and any(it.memory == "EEPROM" or it.name in self._indirect_names
                                       for it in covered):
            return Err.ACCESS, base, []  # Indirect Address locks like EEPROM
        scratch = bytearray(base)
        for it in covered:  # bytes that fall in gaps are ignored
            scratch[it.address:it.address + it.size] = data[it.address - address:
                                                            it.address - address + it.size]
        for it in covered:
            value = self._readers[it.name][0](scratch, it.address)[0]
            lo, hi = self._ranges[it.name]
            if not lo <= value <= hi or not self._allowed(it.name, value, scratch):
                return Err.DATA_RANGE, base, []
        names = {it.name for it in covered}
        if self.watchdog_tripped and names & _GOALS and "Bus Watchdog" not in names:
            return Err.DATA_RANGE, base, []  # goals are read-only after a trip
        torque = self._readers["Torque Enable"][1]
        if "Torque Enable" in names and scratch[torque] == 1 and self._latched:
            return Err.RESULT_FAIL, base, []  # only REBOOT re-enables (error assumed)
        return Err.NONE, scratch, covered

    def _allowed(self, name: str, value: int, t: bytearray) -> bool:
        """Run-time ranges that depend on other items (read from the would-be table `t`)."""

        def other(n: str) -> int:
            if n not in self._readers:
                self.profile.item(n)  # raises KeyError naming the model
            unpack, start, _ = self._readers[n]
            return unpack(t, start)[0]

        if name == "Operating Mode":
            return value in self.profile.operating_modes
        if name == "Baud Rate":
            return value in self.profile.baud_rates
        if name == "Drive Mode":
            return not value & ~_DRIVE_MODE_BITS
        if name == "Shutdown":
            return not value & ~_SHUTDOWN_BITS
        if name == "Goal Position":
            mode = other("Operating Mode")
            if mode == 3:
                return other("Min Position Limit") <= value <= other("Max Position Limit")
            return mode not in POSITION_MODES or abs(value) <= EXTENDED_RANGE
        limit = {"Goal Velocity": "Velocity Limit", "Goal Current": "Current Limit",
                 "Goal PWM": "PWM Limit"}.get(name)
        return limit is None or abs(value) <= other(limit)

    def _commit(self, scratch: bytearray, covered: list[Item], now: float) -> None:
        names = {it.name for it in covered}
        torque_before = self.torque_enabled
        self._table[:] = scratch
        if "Bus Watchdog" in names:
            self._last_instruction = now  # monitoring starts from this write
            if self.get("Bus Watchdog") == 0:
                self._hold = None
        goal_written = bool(names & _GOALS)
        if (goal_written and not self.torque_enabled and not self._latched
                and self.get("Drive Mode") & 0x08):
            self.set("Torque Enable", 1)  # Torque On by Goal Update (Drive Mode bit 3)
        if self.torque_enabled and not torque_before:
            # Torque on holds where the horn is (assumed from the firmware's behaviour).
            if self.get("Operating Mode") in POSITION_MODES and "Goal Position" not in names:
                self.set("Goal Position", self.get("Present Position"))
            self._seed_goal = False

    # -----------------------------------------------------------------------------------------
    # Physics step.

    def command(self) -> MotorCommand:
        # The physics asks every step; rebuild only when what it reads has changed (everything
        # below Realtime Tick, plus the watchdog hold, the turn offset and the shutdown latch).
        key = (bytes(self._table[:self._measured_from]), self._hold, self._offset, self._latched)
        if key != self._command_key:
            self._command_key = key
            self._command = self._build_command()
        return self._command

    def _build_command(self) -> MotorCommand:
        g = self.get
        mode = g("Operating Mode")
        goal_position = g("Goal Position") - self._offset
        goal_velocity, goal_pwm = g("Goal Velocity"), g("Goal PWM")
        goal_current = self._get_or("Goal Current", 0)
        profile_velocity, profile_acceleration = g("Profile Velocity"), g("Profile Acceleration")
        if self._hold is not None:
            # Watchdog stop: hold position (position modes) or zero the goal; profile applied as 0.
            goal_position, goal_velocity = self._hold, 0
            if mode == 0:
                goal_current = 0
            if mode == 16:
                goal_pwm = 0
            profile_velocity = profile_acceleration = 0
        return MotorCommand(
            torque_enabled=g("Torque Enable") == 1 and not self._latched,
            operating_mode=mode, drive_mode=g("Drive Mode"),
            goal_position=goal_position, goal_velocity=goal_velocity,
            goal_current=goal_current, goal_pwm=goal_pwm,
            position_p=g("Position P Gain"), position_i=g("Position I Gain"),
            position_d=g("Position D Gain"), velocity_p=g("Velocity P Gain"),
            velocity_i=g("Velocity I Gain"), feedforward_1st=g("Feedforward 1st Gain"),
            feedforward_2nd=g("Feedforward 2nd Gain"),
            profile_velocity=profile_velocity, profile_acceleration=profile_acceleration,
            pwm_limit=g("PWM Limit"), current_limit=self._get_or("Current Limit", 0),
            velocity_limit=g("Velocity Limit"),
            min_position=g("Min Position Limit") - self._offset,
            max_position=g("Max Position Limit") - self._offset,
            homing_offset=g("Homing Offset"),
        )

    def report(self, r: MotorReadings, now: float) -> None:
        """One step's measurements: what must act at once (the first Present Position seeding
        the goal, a Hardware Error bit standing or changing — Shutdown —, a Bus Watchdog
        that trips) is applied now; otherwise the readings wait until the table is read
        (sync): every read then sees the latest report, as if each had been written."""
        if self._boot is None:
            self._boot = now
        self._pending = (r, now)
        raised = r.hardware_error & 0xFF
        if self._seed_goal or raised or raised != self._raised or now > self.watchdog_due():
            self.sync()

    def sync(self) -> None:
        """Write the pending report into the table (see report)."""
        if self._pending is None:
            return
        r, now = self._pending
        self._pending = None
        present = r.position + self._offset
        if self._seed_goal:
            self._set_clipped("Goal Position", present)
            self._seed_goal = False
        in_position = self.get("Operating Mode") not in POSITION_MODES or abs(
            self.get("Goal Position") - present) <= self.get("Moving Threshold")
        values = {
            "Realtime Tick": int((now - self._boot) * 1000) % 32768,
            "Moving": int(r.moving),
            # Moving Status (approximate): bit 0 in position, bit 1 profile ongoing.
            "Moving Status": int(in_position and not r.moving) | (int(r.moving) << 1),
            "Present PWM": r.pwm, "Present Current": r.current, "Present Load": r.current,
            "Present Velocity": r.velocity, "Present Position": present,
            "Velocity Trajectory": r.velocity_trajectory,
            "Position Trajectory": r.position_trajectory + self._offset,
            "Present Input Voltage": r.input_voltage, "Present Temperature": r.temperature,
        }
        # one struct.pack_into for the whole block: this runs thousands of times a second
        self._measured_struct.pack_into(self._table, self._measured_from, *[
            min(max(int(values[name]), lo), hi) for name, lo, hi in self._measured_items])
        self._raised = r.hardware_error & 0xFF
        self._apply_hardware_error(self._raised)
        self._check_watchdog(now)

    def _apply_hardware_error(self, raised: int) -> None:
        shutdown = self.get("Shutdown")
        if raised & shutdown:
            self._latched |= raised & shutdown
            self.set("Torque Enable", 0)
        # Latched bits stay until REBOOT; others show only while present (assumed).
        self.set("Hardware Error Status", self._latched | (raised & ~shutdown & 0xFF))

    def watchdog_due(self) -> float:
        """The simulated time after which the Bus Watchdog trips unless an instruction comes
        (inf when it is not armed): the physics stops a batch of steps there."""
        limit = self.get("Bus Watchdog")
        if self.torque_enabled and 1 <= limit <= 127:
            return self._last_instruction + limit * 0.02
        return math.inf

    def _check_watchdog(self, now: float) -> None:
        if now > self.watchdog_due():
            self.set("Bus Watchdog", -1)
            self._hold = self.get("Present Position") - self._offset

