"""The host and the emulator wait asleep (docs/performance.md, "Lean real time"): batched physics
is the same physics, a read with nothing coming sleeps instead of spinning, the run-queue clock
reads the kernel's count of time the machine took away. These tests check the mechanisms; what
they save in CPU, and the run-queue clock under load, are measured by `myoarm bench bus` and
`myoarm bench latency`, never asserted here."""

from __future__ import annotations

import math
import os
import time
import tty

import numpy as np
import pytest
from builders import motor_command
from dynamixel_sdk import COMM_RX_TIMEOUT, PacketHandler
from virtual_bus import virtual_emulator

import myoarm.sim.emulator as server_module
from myoarm.firmware_profiles import load_profile
from myoarm.firmware_profiles.protocol import BROADCAST_ID, Inst
from myoarm.host.bus.clock import RunQueueClock, precise_timers, sleep_until
from myoarm.host.bus.sdk import SdkPort
from myoarm.host.config.load import DEFAULT_ARM, load_arm, load_environment
from myoarm.sim.emulator import EmulatorServer, ServoSpec
from myoarm.sim.motor import TICKS_PER_RAD
from myoarm.sim.plant import Plant, SensorNoise
from myoarm.sim.protocol import instruction_packet
from myoarm.sim.virtual import VirtualClock

ARM = load_arm(DEFAULT_ARM)
ENV_B = load_environment("B")
XM = load_profile("XM430-W350")
EXACT = SensorNoise(0.0, 0.0, 0.0)


def test_a_batch_of_steps_is_the_same_physics_as_one_step_at_a_time():
    one, batched = (Plant(ARM, ENV_B, [(XM, 0), (XM, 1)], noise=EXACT) for _ in range(2))
    cmds = [motor_command(goal_position=2048 + round(g * TICKS_PER_RAD)) for g in (0.6, 1.1)]
    rows = np.zeros((200, 6))
    expected = np.zeros((200, 6))
    for k in range(200):
        last = one.step(cmds)
        one.truth_into(expected[k])
    taken, readings = batched.advance(cmds, 200, rows)
    assert taken == 200 and batched.t == pytest.approx(one.t)
    np.testing.assert_array_equal(batched.q, one.q)
    np.testing.assert_array_equal(batched.qd, one.qd)
    np.testing.assert_array_equal(rows, expected)  # the truth file sees every step
    assert readings == last


def test_a_batch_stops_at_the_step_that_raises_a_hardware_error():
    plant = Plant(ARM, ENV_B, [(XM, 0), (XM, 1)], noise=EXACT)
    cmds = [motor_command(goal_position=2048)] * 2
    plant.advance(cmds, 10)
    plant.inject_fault(1, 0x04)  # the next step raises it (Overheating)
    taken, readings = plant.advance(cmds, 50)
    assert taken == 1 and readings[1].hardware_error & 0x04
    assert plant.advance(cmds, 50)[0] in (1, 50)  # it clears (a change) or stays (no change)


def _serve_in_process(batch: int, monkeypatch) -> EmulatorServer:
    """A scenario stepped by the server's own batching: torque on, a goal, the Bus Watchdog
    armed and left to trip; the physics advanced to 0.6 s, as by idle wakes 10 ms apart."""
    monkeypatch.setattr(server_module, "BATCH_STEPS", batch)
    srv = EmulatorServer(ARM, ENV_B, [ServoSpec(1, "XM430-W350"), ServoSpec(2, "XM430-W350")],
                         noise=EXACT, seed=1)
    srv._warm_up()  # as open() does: the servos boot at the first step
    srv._t0 = 0.0
    for servo in srv.servos:
        assert servo.write(98, bytes([5]), 0.0) == 0  # Bus Watchdog 5 × 20 ms
        assert servo.write(64, b"\x01", 0.0) == 0
        assert servo.write(116, (2048 + 600).to_bytes(4, "little"), 0.0) == 0
    for now in np.arange(1, 61) * 0.01:
        srv._advance_physics(float(now))
    return srv


def test_the_server_batches_trip_the_watchdog_on_the_same_step(monkeypatch):
    batch = server_module.BATCH_STEPS
    by_step = _serve_in_process(1, monkeypatch)
    batched = _serve_in_process(batch, monkeypatch)
    assert batched.plant.t == pytest.approx(0.6) and batched.stats.stalls == 0
    assert batched.stats.physics_batches < by_step.stats.physics_batches / 10
    assert all(s.watchdog_tripped for s in batched.servos)
    np.testing.assert_array_equal(batched.plant.q, by_step.plant.q)
    for a, b in zip(batched.servos, by_step.servos, strict=True):
        assert a._hold == b._hold  # held where it was when the watchdog tripped
        assert a.read(0, 147) == b.read(0, 147)


def test_the_blocks_of_one_fast_read_do_not_make_the_wire_busy():
    """Before a reply the emulator polls its adaptive stretch only where requests follow each
    other within BUSY_WIRE_S (a host near the wire's limit): a 200 Hz host's fast sync read,
    answered in two blocks 0.14 ms apart, gets the plain SPIN_S; requests 1 ms apart do not."""
    clock = VirtualClock()
    read = instruction_packet(BROADCAST_ID, Inst.FAST_SYNC_READ, bytes([132, 0, 4, 0, 1, 2]))
    with virtual_emulator(ARM, noise=0.0, clock=clock) as emu:
        emu.set_host_baud(1_000_000)
        busy = []
        for gap_s in (0.005, 0.005, 0.001, 0.001, 0.005):
            emu.write(read)
            assert emu.wire.next_due() is not None  # answered
            busy.append(emu._busy_wire)
            clock.advance_to(clock.monotonic() + gap_s)
        assert emu.stats.replies == 2 * 5  # each reply in two blocks, one per servo
    assert busy == [False, False, False, True, True]


@pytest.fixture
def silent_pty():
    """A pty nobody answers on: the host's reads can only time out."""
    master, slave = os.openpty()
    tty.setraw(slave)
    yield os.ttyname(slave)
    os.close(master)
    os.close(slave)


class CountingSerial:
    """The port's pySerial object, its reads counted (each is a system call): a wait that
    sleeps in select() reads a few times, one that polls reads thousands of times."""

    def __init__(self, ser):
        self._ser = ser
        self.reads = 0

    def read(self, n):
        self.reads += 1
        return self._ser.read(n)

    def __getattr__(self, name):
        return getattr(self._ser, name)


def test_a_read_waiting_for_a_reply_sleeps_instead_of_spinning(silent_pty):
    port = SdkPort(silent_pty, 57600, latency_ms=40.0)  # an 80 ms packet timeout
    counted = port._port.ser = CountingSerial(port._port.ser)
    began = time.monotonic()
    with pytest.raises(Exception, match="no reply"):
        port.ping(1)
    assert time.monotonic() - began >= 0.08  # it waited out the whole timeout …
    # … in select(): the SDK's receive loop calls readPort again only when select() returns
    # (bytes or the deadline), where its own loop polls the port the whole time
    assert counted.reads <= 8, counted.reads
    port.close()


def test_the_sdk_leaf_still_times_out_like_the_sdk(silent_pty):
    port = SdkPort(silent_pty, 1_000_000, latency_ms=2.0)
    ph = PacketHandler(2.0)
    began = time.monotonic()
    _, result, _ = ph.ping(port._port, 1)
    assert result == COMM_RX_TIMEOUT
    assert 0.004 <= time.monotonic() - began < 0.2
    port.poll_replies(True)  # a loop near the wire's limit: the SDK's own polling, same timeout
    counted = port._port.ser = CountingSerial(port._port.ser)
    _, result, _ = ph.ping(port._port, 1)
    assert result == COMM_RX_TIMEOUT
    assert counted.reads > 20, counted.reads  # it did poll: read after read for 6 ms
    port.close()


def test_sleep_until_wakes_at_the_deadline_not_before():
    precise_timers()
    for delay in (0.0, 5e-5, 2e-3):
        deadline = time.monotonic() + delay
        sleep_until(deadline)
        assert time.monotonic() >= deadline


def test_sleep_until_sleeps_and_polls_only_the_last_stretch(monkeypatch):
    """The mechanism, not the machine: until spin_s before the deadline it sleeps (once, for
    all of it), after that it polls; no CPU ratio is asserted (that is bench latency's)."""
    import myoarm.host.bus.clock as clock_module

    sleeps = []

    class Time:  # the time module as clock.py sees it, its sleeps recorded
        monotonic = staticmethod(time.monotonic)

        @staticmethod
        def sleep(seconds):
            sleeps.append(seconds)
            time.sleep(seconds)

    monkeypatch.setattr(clock_module, "time", Time)
    deadline = time.monotonic() + 0.02
    sleep_until(deadline, spin_s=1e-3)
    assert time.monotonic() >= deadline
    assert sleeps and sleeps[0] == pytest.approx(0.019, abs=2e-3)  # one sleep for the bulk
    assert all(s <= 1e-3 for s in sleeps[1:])  # a late wake-up may sleep the rest in pieces


def test_the_run_queue_clock_reads_the_kernels_wait_time():
    """waited_s is the second field of /proc/thread-self/schedstat (ns of runnable waiting),
    read at the moment of the call; time asleep by choice is not in it. (That it grows when
    the machine is busy is the kernel's; bench latency shows it under load.)"""
    def field_s() -> float:
        with open("/proc/thread-self/schedstat") as f:
            return int(f.read().split()[1]) * 1e-9

    with RunQueueClock() as clock:
        first = clock.waited_s()
        if first is None:
            pytest.skip("this kernel keeps no schedstat")  # never on Linux ≥ 2.6 with sched_info
        a = field_s()
        w = clock.waited_s()
        b = field_s()
        assert a <= w <= b and math.isfinite(w)
        before = clock.waited_s()
        time.sleep(0.05)  # asleep by choice: not counted (only the wake-up may wait)
        assert clock.waited_s() - before < 0.04
    assert clock.waited_s() is None  # closed
