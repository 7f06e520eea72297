"""`myoarm sim serve --bare`: servos on a bench, at factory settings, for software nobody here
wrote — ROBOTIS' own dynamixel_easy_sdk (shipped with dynamixel-sdk) and the raw SDK."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler
from sdk_retry import REALTIME, expect

from myoarm.sim.bare import MAX_BARE_SERVOS
from myoarm.sim.process import SimProcess

# every test here runs `myoarm sim serve` in real time (see sdk_retry.REALTIME)
pytestmark = REALTIME

SIX_XL330 = ",".join(f"{k}:XL330-M288" for k in range(1, 7))


def test_factory_defaults_one_xm430_at_57600():
    with SimProcess(["--bare", "--noise", "0"]) as sim:
        port = PortHandler(sim.port)
        assert port.openPort() and port.setBaudRate(57600)
        ph = PacketHandler(2.0)
        try:
            model, result, error = ph.ping(port, 1)
            assert (result, error, model) == (COMM_SUCCESS, 0, 1020)
            for address, size, value in ((11, 1, 3), (7, 1, 1), (8, 1, 1), (10, 1, 0)):
                read = (ph.read1ByteTxRx if size == 1 else ph.read4ByteTxRx)(port, 1, address)
                assert read[1:] == (COMM_SUCCESS, 0) and read[0] == value, address
            assert ph.ping(port, 2)[1] != COMM_SUCCESS  # only ID 1 is there
        finally:
            port.closePort()
    state = None
    with SimProcess(["--bare", "--baud", "1000000"]) as sim:
        state = sim.state()
    assert state["q"] == [0.0] and state["stop"] == [0]


def test_robotis_easy_sdk_drives_six_xl330s():
    """ROBOTIS' dynamixel_easy_sdk: broadcast ping, torque, goals, readings, on six XL330s."""
    from dynamixel_easy_sdk import Connector

    with SimProcess(["--bare", "--servos", SIX_XL330, "--noise", "0"]) as sim:
        sim.state()  # serving and warm before the SDK's first broadcast ping
        c = Connector(sim.port, 57600)
        motors = c.createAllMotors()
        assert sorted(m.id for m in motors) == [1, 2, 3, 4, 5, 6]
        for k, m in enumerate(motors):
            assert m.isTorqueOn() == 0 and m.getPresentPosition() == 2048
            m.enableTorque()
            m.setGoalPosition(1000 + 400 * k)
        time.sleep(1.5)
        for k, m in enumerate(motors):
            # the factory gains are P only: gear friction leaves a few ticks of error
            assert abs(m.getPresentPosition() - (1000 + 400 * k)) <= 10
            m.disableTorque()
        # a horn turns freely: no gravity, no stop, nothing holds it
        assert all(abs(v) < 1e-6 for v in sim.state()["gravity_torque"])


def test_bare_refuses_an_arm():
    run = subprocess.run([sys.executable, "-m", "myoarm.host.cli.main", "sim", "serve",
                          "--bare", "--arm", "servo-arm"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    assert "--bare serves servos without an arm: drop --arm" in run.stderr


def test_extended_position_turns_and_clear_multi_turn():
    """Extended Position mode (4): a bare horn turns three times; CLEAR (Clear Multi-Turn)
    brings Present Position back into one turn once it stands still."""
    with SimProcess(["--bare", "--baud", "1000000", "--noise", "0"]) as sim:
        port = PortHandler(sim.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        try:
            assert ph.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)  # Extended Position
            assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
            goal = 2048 + 3 * 4096 + 500
            assert ph.write4ByteTxRx(port, 1, 116, goal) == (COMM_SUCCESS, 0)
            deadline = time.monotonic() + 10.0
            position = 0
            while time.monotonic() < deadline:
                position = ph.read4ByteTxRx(port, 1, 132)[0]
                if abs(position - goal) <= 2 and ph.read1ByteTxRx(port, 1, 122)[0] == 0:
                    break
                time.sleep(0.05)
            assert abs(position - goal) <= 2
            assert ph.write1ByteTxRx(port, 1, 64, 0) == (COMM_SUCCESS, 0)
            time.sleep(0.2)
            assert ph.clearMultiTurn(port, 1) == (COMM_SUCCESS, 0)
            after = ph.read4ByteTxRx(port, 1, 132)[0]
            assert 0 <= after < 4096 and abs(after - (goal % 4096)) <= 3
        finally:
            port.closePort()


def test_clear_multi_turn_as_robotis_example_does_it():
    """ROBOTIS' clear_multi_turn example (DynamixelSDK python/tests/protocol2_0), its register
    sequence through the SDK over the pty: Extended Position at 57600 bit/s, the horn sent
    towards Goal Position 1048575, then (SPACE) Goal Position := the Present Position just
    read, 0.3 s, Clear Multi-Turn. A real horn has stopped by then (its gears' static
    friction holds it), so the count is cleared: Present Position back within one turn."""
    with SimProcess(["--bare", "--baud", "57600"]) as sim:  # default sensor noise
        port = PortHandler(sim.port)
        assert port.openPort() and port.setBaudRate(57600)
        ph = PacketHandler(2.0)
        try:
            assert ph.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)
            assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
            assert ph.write4ByteTxRx(port, 1, 116, 1048575) == (COMM_SUCCESS, 0)
            present = 0
            start = time.monotonic()
            while time.monotonic() - start < 1.5:  # the example prints GoalPos/PresPos
                present, result, _ = ph.read4ByteTxRx(port, 1, 132)
                assert result == COMM_SUCCESS
            assert present > 4096 + 2048  # past one revolution
            assert ph.write4ByteTxRx(port, 1, 116, present) == (COMM_SUCCESS, 0)
            time.sleep(0.3)
            assert ph.clearMultiTurn(port, 1) == (COMM_SUCCESS, 0)
            after = ph.read4ByteTxRx(port, 1, 132)[0]
            assert 0 <= after < 4096
            assert abs(after - present % 4096) <= 40  # where the horn stopped, in one turn
        finally:
            port.closePort()


@pytest.mark.timing  # the idle emulator's CPU: measured alone on the machine
def test_a_full_bus_of_bare_servos_answers_every_ping_and_idles_lightly():
    """Every ID a bus can hold (0…252): the emulator's cost per packet and per physics step
    must not grow with the servos so much that the SDK's ~34 ms ping timeout passes (it
    did from about 100 servos on), and the idle emulator must leave the CPU to the host."""
    servos = ",".join(f"{k}:XL330-M288" for k in range(MAX_BARE_SERVOS))
    with SimProcess(["--bare", "--servos", servos, "--baud", "1000000"],
                    start_timeout_s=120) as sim:
        before = sim.state()
        time.sleep(2.0)
        idle = sim.state()
        port = PortHandler(sim.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        try:
            # a descheduled VM can cost one ping its reply: retried, a slow emulator is not
            answers = [expect(lambda k=k: ph.ping(port, k), COMM_SUCCESS)
                       for k in range(MAX_BARE_SERVOS)]
        finally:
            port.closePort()
    assert [k for k, a in enumerate(answers) if a[1] != COMM_SUCCESS] == []
    assert {a[0] for a in answers} == {1200}  # XL330-M288's model number
    cpu = (idle["cpu_s"] - before["cpu_s"]) / (idle["wall"] - before["wall"])
    assert cpu < 0.6, f"the idle emulator of {MAX_BARE_SERVOS} servos used {cpu:.0%} of a core"
