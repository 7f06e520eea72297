"""N simulated servos behind one pseudo-terminal, with wire timing, physics and faults.

Simulated time follows the wall clock, except that when the machine freezes this process
(a VM can, for tens of milliseconds) the simulated world freezes too: the servos, the arm and
their watchdogs all live on simulated time; only the wire's timing is wall time.

One thread does everything, in a loop: release the replies that are due, read what the host
wrote, advance the physics to the clock, decode the requests and book their replies. A single
thread keeps the timing deterministic (no GIL hand-offs) and needs no locks. The CPU it takes
follows the traffic: between packets it sleeps in select() on the pty, until the next reply is
due (the last SPIN_S polled, with a 1 µs timer slack) or IDLE_WAKE_S passes; the physics is
advanced only when a request needs the present state or the loop wakes, many steps in one
numba call (the servos' commands cannot change between packets; a batch ends where a Bus
Watchdog would trip or a Hardware Error bit changes).
"""

from __future__ import annotations

import math
import os
import random
import resource
import select
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path

from myoarm.firmware_profiles import load_profile
from myoarm.host.bus.clock import SPIN_S, precise_timers
from myoarm.host.model.arm import Arm, Environment
from myoarm.sim.bare import BARE_ENVIRONMENT, bare_arm
from myoarm.sim.device import Servo
from myoarm.sim.dispatch import ServoSet
from myoarm.sim.plant import Plant, SensorNoise
from myoarm.sim.protocol import MAX_LENGTH, PacketParser
from myoarm.sim.truth import TruthRecorder
from myoarm.sim.wire import BITS_PER_BYTE, WireSchedule, host_baud

PHYSICS_GUARD_S = 1e-4  # no physics batch starts when a reply is due sooner than this
MAX_STALENESS_S = 1e-3  # a request sees measurements at most this old (the physics catches up)
STALL_SKIP_S = 0.05  # a lag behind the wall clock longer than this is a freeze, not work
IDLE_WAKE_S = 0.02  # with no traffic, wake this often: truth file, control channel, watchdogs
IDLE_LAG_S = IDLE_WAKE_S / 2  # a turn advances the physics only when it lags more than this
# Request bytes that may wait for the wire (see _received). ROBOTIS does not publish the X
# series' receive buffer; this holds any one instruction the emulator accepts (assumed).
RX_BUFFER_BYTES = MAX_LENGTH + 7
MAX_SPIN_S = 5e-4  # the most of a wait that is polled, however late sleeps wake
BUSY_WIRE_S = 2e-3  # requests answered closer together than this are polled for (_wait_and_read)
BATCH_STEPS = 64  # physics steps per numba call at most (32 ms at dt 0.5 ms)
MAX_STEPS_PER_TURN = 400  # physics steps per loop turn before serving I/O again
PTY_FOLDER = "/dev/pts/"  # where os.openpty() puts the servos' side (Linux)


@dataclass
class Faults:
    """Faults on demand; change the fields while serving (the control channel does)."""

    drop_replies: float = 0.0  # probability that a reply is never sent
    corrupt_replies: float = 0.0  # probability that a reply's CRC is damaged
    latency_s: float = 0.0  # added before every reply
    silent: set[int] = field(default_factory=set)  # servo IDs that stopped answering


@dataclass(frozen=True)
class ServoSpec:
    servo_id: int
    model: str  # a firmware profile name, e.g. "XM430-W350"
    firmware: int | None = None  # Firmware Version to report (None: the profile's)
    # Present Position at the joint's zero (a held servo: where it starts), ticks, and the
    # sense of the mount; a hardware file's (`myoarm sim serve --hardware`)
    zero_ticks: float = 2048.0
    direction: int = 1
    homing_offset: int = 0  # EEPROM Homing Offset it starts with (LeRobot writes one)
    operating_mode: int | None = None  # EEPROM Operating Mode it starts in (None: factory)
    return_delay_us: int | None = None  # EEPROM Return Delay Time it starts with (None: factory)

    @property
    def raw_zero(self) -> float:
        """The encoder's own position at the zero: Present Position less the Homing Offset."""
        return self.zero_ticks - self.homing_offset

    def configure(self, servo: Servo) -> None:
        """The EEPROM values the servo starts with (as a previous program left them)."""
        if self.firmware is not None:  # an older servo: e.g. no FAST_SYNC_READ before v45
            servo.set("Firmware Version", self.firmware)
        if self.homing_offset:
            servo.set("Homing Offset", self.homing_offset)
        if self.operating_mode is not None:
            servo.set("Operating Mode", self.operating_mode)
        if self.return_delay_us is not None:
            servo.set("Return Delay Time", self.return_delay_us // 2)


@dataclass
class Stats:
    requests: int = 0
    replies: int = 0
    dropped: int = 0
    corrupted: int = 0
    crc_errors_in: int = 0
    rx_overflow: int = 0  # request bytes lost: more arrived than the wire could have carried
    physics_steps: int = 0
    physics_batches: int = 0  # numba calls that took those steps
    physics_catchups: int = 0  # loop turns that ended with physics still behind the clock
    longest_turn_s: float = 0.0  # the longest loop turn: how late a reply can be at worst
    reply_late_s: float = 0.0  # summed lateness of replies against their due times
    physics_busy_s: float = 0.0  # wall time spent stepping the physics
    spin_margin_s: float = SPIN_S  # the stretch before a reply's due time that is polled
    stalls: int = 0  # times the machine froze the emulator longer than STALL_SKIP_S
    stalled_s: float = 0.0  # simulated time those freezes took out of the wall clock


def is_pty_link(path: Path, target: str | None = None) -> bool:
    """`path` is a symbolic link to a pseudo-terminal (to `target` if given): what --link
    makes, the only thing it may replace or remove."""
    try:
        dest = os.readlink(path)
    except OSError:  # nothing there, or not a symlink
        return False
    return dest == target if target is not None else dest.startswith(PTY_FOLDER)


class EmulatorServer:
    """The servos of `specs` on the arm in `env`, served on a pty (see `open`); the `held`
    ones (servos on the bus that drive none of the arm's moving joints: a hardware file's
    [[held]]) each turn a bare horn of their own, starting at their zero_ticks."""

    def __init__(self, arm: Arm, env: Environment, specs: list[ServoSpec], *,
                 baud_bps: int = 1_000_000, seed: int | None = None,
                 noise: SensorNoise | None = None, dt: float = 5e-4,
                 faults: Faults | None = None, held: list[ServoSpec] = (),
                 supply_v: float | None = None) -> None:
        if len(specs) != arm.dof:
            raise ValueError(f"servos: expected one servo per moving joint ({arm.dof}: "
                             f"{', '.join(arm.joint_names)}), got {len(specs)}")
        self.arm = arm
        self.env = env
        self.specs = list(specs) + list(held)
        self.faults = faults or Faults()
        self.stats = Stats()
        self._rng = random.Random(seed)
        profiles = [load_profile(s.model) for s in self.specs]
        self.servos = [Servo(p, s.servo_id, baud_bps=baud_bps) for p, s in zip(profiles,
                                                                                 self.specs,
                                                                                 strict=True)]
        for servo, spec in zip(self.servos, self.specs, strict=True):
            spec.configure(servo)
        self.bus = ServoSet(self.servos)
        noise = SensorNoise() if noise is None else noise
        n = arm.dof
        self.plant = Plant(arm, env, [(p, j, s.raw_zero, s.direction) for j, (p, s)
                                      in enumerate(zip(profiles[:n], specs, strict=True))],
                           dt=dt, noise=noise, seed=seed, supply_v=supply_v)
        self._arm_servos, self._held_servos = self.servos[:n], self.servos[n:]
        self.held_plant: Plant | None = None  # the held servos' horns, stepped with the arm
        if held:
            self.held_plant = Plant(
                bare_arm([s.servo_id for s in held], profiles[n:]), BARE_ENVIRONMENT,
                [(p, k, s.raw_zero, s.direction) for k, (p, s)
                 in enumerate(zip(profiles[n:], held, strict=True))],
                dt=dt, noise=noise, seed=None if seed is None else seed + 1,
                supply_v=supply_v)
        self.wire = WireSchedule()
        self.parser = PacketParser()
        self._master: int | None = None
        self._slave: int | None = None
        self.path: str | None = None
        self.link: Path | None = None
        self._t0 = 0.0
        self._running = False
        self._mean_late_s = 0.0  # how late a timed select() wakes, running mean
        self._busy_wire = False  # the last two requests' first replies due within BUSY_WIRE_S
        self._last_reply_due = -1.0
        self.truth: TruthRecorder | None = None  # see record_truth

    # -- the pty ---------------------------------------------------------------------------

    def open(self, link: Path | None = None) -> str:
        """Create the pty; returns the device path the host opens (the link if given)."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line editing before the host configures it
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        if link is not None:
            link = Path(link)
            if is_pty_link(link):  # an earlier emulator's, left behind by a SIGKILL
                link.unlink()
            link.symlink_to(self.path)  # anything else there: FileExistsError, kept
            self.link = link
        self._warm_up()  # before the host can know the path
        return str(self.link or self.path)

    def hangup(self) -> None:
        """Fault: the adapter disappears — close the pty (the host sees EIO / no device)."""
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        self.wire.clear()
        if self.link is not None and is_pty_link(self.link, self.path):
            self.link.unlink()

    @property
    def is_open(self) -> bool:
        return self._master is not None

    def inject_overload(self, servo_id: int) -> None:
        """Fault: servo `servo_id`'s motor reports an overload (its Shutdown setting decides)."""
        for plant, servos in ((self.plant, self._arm_servos),
                              (self.held_plant, self._held_servos)):
            for index, servo in enumerate(servos):
                if servo.servo_id == servo_id:
                    plant.inject_overload(index)
                    return
        raise KeyError(f"no servo with ID {servo_id}")

    def record_truth(self, path: Path | str, replace: bool = False) -> None:
        """Write the true state of every physics step to `path` (format: sim/truth.py) from
        now until close(); an existing file only with `replace`."""
        self.truth = TruthRecorder(path, self.plant, self.arm.joint_names, replace=replace)

    def close(self) -> None:
        self._running = False
        try:
            self.hangup()
        finally:
            if self.truth is not None:
                self.truth.close()

    # -- the loop --------------------------------------------------------------------------

    @property
    def sim_time(self) -> float:
        return self.plant.t

    def wall_time(self) -> float:
        return time.monotonic() - self._t0

    def serve(self, should_stop=lambda: False, on_turn=None) -> None:
        """Serve until should_stop() is true (checked every turn, at least every 10 ms)."""
        precise_timers()  # replies leave at their wire time from a sleep, not a spin
        self._t0 = time.monotonic() - self.plant.t
        self._running = True
        last = time.monotonic()
        while self._running and not should_stop():
            now = time.monotonic()
            self.stats.longest_turn_s = max(self.stats.longest_turn_s, now - last)
            last = now
            self._send_due(now)
            if now - self._t0 - self.plant.t > IDLE_LAG_S:  # no request has needed it lately
                due = self.wire.next_due()  # never past the moment the next reply is due
                self._advance_physics(now, until=None if due is None else due - PHYSICS_GUARD_S)
            if self.truth is not None and self.wire.next_due() is None:
                self.truth.maybe_flush()  # between replies, not while one is waiting
            if on_turn is not None:
                on_turn()
            self._wait_and_read()

    def stop(self) -> None:
        self._running = False

    def _warm_up(self) -> None:
        """One physics step and one of each reply path before the clock starts: the first
        call of a numba kernel loads it from the cache, which must not delay a reply."""
        commands = [s.command() for s in self._arm_servos]
        for servo, r in zip(self._arm_servos, self.plant.step(commands), strict=True):
            servo.report(r, self.plant.t)
        self._advance_held(1)

    def _advance_held(self, n: int) -> None:
        """The held servos' horns by n steps, in step with the arm (same dt)."""
        if self.held_plant is None:
            return
        left = n
        while left > 0:  # a batch stops early where a Hardware Error bit changes
            taken, readings = self.held_plant.advance([s.command() for s in self._held_servos],
                                                      left)
            for servo, r in zip(self._held_servos, readings, strict=True):
                servo.report(r, self.plant.t)
            left -= max(1, taken)

    def catch_up(self) -> None:
        """Advance the physics to the wall clock now."""
        self._advance_physics(time.monotonic())

    def _advance_physics(self, now: float, until: float | None = None) -> None:
        """Step the physics towards the clock; stop early when `until` (monotonic) comes."""
        target = now - self._t0
        dt = self.plant.dt
        if target - self.plant.t > STALL_SKIP_S:
            # The machine froze this process: let the simulated world (servos, arm, watchdogs)
            # freeze with it rather than race through the gap, or a Bus Watchdog would trip on
            # instructions that sat unread in the pty meanwhile.
            skip = target - self.plant.t - dt
            self._t0 += skip
            self.stats.stalls += 1
            self.stats.stalled_s += skip
            target = now - self._t0
        steps = 0
        began = time.monotonic()
        while self.plant.t + dt <= target and steps < MAX_STEPS_PER_TURN:
            if until is not None and time.monotonic() >= until:
                break
            n = min(int((target - self.plant.t) / dt + 1e-9), BATCH_STEPS,
                    MAX_STEPS_PER_TURN - steps, self._steps_to_next_watchdog())
            rows = None if self.truth is None else self.truth.rows_for(n)
            taken, readings = self.plant.advance([s.command() for s in self._arm_servos], n,
                                                 rows)
            for servo, r in zip(self._arm_servos, readings, strict=True):
                servo.report(r, self.plant.t)  # the servos live on simulated time
            self._advance_held(taken)
            if self.truth is not None:
                self.truth.recorded(taken, self._t0)
            steps += taken
            self.stats.physics_batches += 1
        self.stats.physics_steps += steps
        if steps:
            self.stats.physics_busy_s += time.monotonic() - began
        if steps == MAX_STEPS_PER_TURN and self.plant.t + dt <= target:
            self.stats.physics_catchups += 1

    def _steps_to_next_watchdog(self) -> int:
        """Steps until the first armed Bus Watchdog is due (≥ 1): a batch stops there, so the
        servo holds from the very step it trips, as it would with one check per step."""
        due = min(s.watchdog_due() for s in self.servos)
        if math.isinf(due):
            return BATCH_STEPS
        return max(1, int((due - self.plant.t) / self.plant.dt) + 1)

    def _next_deadline(self, now: float) -> float:
        # The physics need not wake the loop at every step: it catches up to the clock at every
        # turn and before every request is handled, so replies always see the present state.
        due = self.wire.next_due()
        return now + IDLE_WAKE_S if due is None else min(now + IDLE_WAKE_S, due)

    def _wait_and_read(self) -> None:
        if self._master is None:
            time.sleep(0.01)
            return
        now = time.monotonic()
        wait = self._next_deadline(now) - now
        # Polling pays off only where requests follow each other closely (a host near the wire's
        # limit); a reply every few ms loses nothing by a wake-up's lateness. The blocks of one
        # fast read follow each other closely in every cycle: they do not count as busy.
        margin = self.stats.spin_margin_s if self._busy_wire else SPIN_S
        if wait > margin:  # asleep until a request comes or shortly before a reply is due
            ready, _, _ = select.select([self._master], [], [], wait - margin)
            if not ready:
                self._woke_late(time.monotonic() - (now + wait - margin))
                return
        self._read_once()

    def _woke_late(self, late_s: float) -> None:
        """Learn how late a timed sleep wakes on this machine: the stretch polled before a
        reply is due is SPIN_S plus twice the running mean lateness (at most MAX_SPIN_S)."""
        self._mean_late_s += 0.05 * (max(late_s, 0.0) - self._mean_late_s)
        self.stats.spin_margin_s = min(MAX_SPIN_S, SPIN_S + 2.0 * self._mean_late_s)

    def _read_once(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return
        except OSError:  # EIO: no process has the slave open; ours keeps it, so rare
            return
        if not data:
            return
        self.received(data, time.monotonic())

    def received(self, data: bytes, now: float) -> None:
        """The host's bytes `data`, read at `now` (monotonic, or a virtual clock's seconds:
        sim/virtual.py): the physics catches up, then the requests are decoded and answered."""
        if now - self._t0 - self.plant.t > MAX_STALENESS_S:  # readings at most this old
            self._advance_physics(now)
        self._handle_bytes(data, now)

    def host_baud(self) -> int | None:
        """The baud rate the host set on its end (None: unknown, nobody hears it)."""
        return host_baud(self._master) if self._master is not None else None

    def _handle_bytes(self, data: bytes, now: float) -> None:
        baud = self.host_baud()
        data = self._received(data, now, baud or self.servos[0].baud_bps)
        audible = {s.servo_id for s in self.servos
                   if baud is not None and s.baud_bps == baud and
                   s.servo_id not in self.faults.silent}
        for event in self.parser.feed(data, now):
            self.stats.requests += 1
            end = self.wire.request(now, event.size, baud or self.servos[0].baud_bps)
            first = True
            for reply in self.bus.handle(event, end - self._t0, audible):
                data_out = reply.data
                if self._rng.random() < self.faults.drop_replies:
                    self.stats.dropped += 1
                    continue
                if self._rng.random() < self.faults.corrupt_replies:
                    data_out = data_out[:-1] + bytes([data_out[-1] ^ 0x5A])
                    self.stats.corrupted += 1
                due = self.wire.reply(end, reply.return_delay_s, data_out, baud,
                                      self.faults.latency_s)
                if first:  # requests close together, not the blocks of one (fast) read
                    self._busy_wire = due - self._last_reply_due < BUSY_WIRE_S
                    self._last_reply_due = due
                    first = False
                end = self.wire.free_at

    def _received(self, data: bytes, now: float, baud: int) -> bytes:
        """What a servo's UART takes of `data`: bytes arrive at the wire's rate, so the ones a
        pty hands over faster than that queue on the wire's schedule; beyond RX_BUFFER_BYTES of
        such backlog they overflow and are lost (counted), as in a real receive buffer. A
        request is thus never answered later than its bytes could have arrived plus that."""
        backlog = max(0.0, self.wire.free_at - now) * baud / BITS_PER_BYTE
        room = max(0, RX_BUFFER_BYTES - int(backlog))
        if len(data) <= room:
            return data
        self.stats.rx_overflow += len(data) - room
        return data[:room]

    def _send_due(self, now: float) -> None:
        due = self.wire.next_due()
        if due is not None and due <= now:
            self.stats.reply_late_s += now - due
        for data in self.wire.pop_due(now):
            if not self.emit(data):
                return

    def emit(self, data: bytes) -> bool:
        """Hand one due reply to the host; False when there is no host end any more."""
        if self._master is None:
            return False
        try:
            os.write(self._master, data)
            self.stats.replies += 1
        except OSError:  # the host's buffer is full or it hung up: the reply is lost
            self.stats.dropped += 1
        return True

    # -- ground truth ------------------------------------------------------------------------

    def state(self) -> dict:
        """True joint state and torques (for tests), plus counters."""
        p = self.plant
        return {
            "t": p.t,
            "wall": self.wall_time(),
            "q": [float(x) for x in p.q],
            "qd": [float(x) for x in p.qd],
            "motor_torque": [float(x) for x in p.motor_torque],
            "gravity_torque": [float(x) for x in p.gravity_torque()],
            "stop": [int(x) for x in p.contact()],  # −1/+1 on the lower/upper stop, 0 off
            "held_q": [] if self.held_plant is None else [float(x) for x in self.held_plant.q],
            # every servo's Torque Enable as a client left it (a test checks "all off" on exit)
            "torque": {str(s.id): s.torque_enabled for s in self.servos},
            "stats": vars(self.stats).copy(),
            "cpu_s": process_cpu_s(),  # this process's own CPU seconds, user + system
        }


def process_cpu_s() -> float:
    """CPU seconds this process has used so far (user + system, from its own rusage)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime
