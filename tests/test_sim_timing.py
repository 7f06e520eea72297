"""Wire timing: round trips through the SDK are never shorter than the bytes' wire time."""

from __future__ import annotations

import time

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler
from sdk_retry import REALTIME, expect

from myoarm.sim.process import SimProcess
from myoarm.sim.wire import transmit_time

# every test here runs `myoarm sim serve` in real time (see sdk_retry.REALTIME) and measures
# its wire timing: alone on the machine (marker timing)
pytestmark = [*REALTIME, pytest.mark.timing]

PING_BYTES = 10 + 14  # request + status (model number, firmware)
SYNC_READ_BYTES = 16 + 2 * (11 + 4)  # request for 2 servos + two 4-byte replies


@pytest.mark.parametrize("baud", [57_600, 1_000_000, 4_000_000])
def test_round_trips_take_at_least_their_wire_time(baud):
    with SimProcess(["--baud", str(baud), "--noise", "0"]) as sim:
        port = PortHandler(sim.port)
        assert port.openPort() and port.setBaudRate(baud)
        ph = PacketHandler(2.0)
        try:
            for sid in (1, 2):  # Return Delay 0 so the floor is the wire alone
                write = lambda s=sid: ph.write1ByteTxRx(port, s, 9, 0)  # noqa: E731
                assert expect(write, COMM_SUCCESS)[0] == COMM_SUCCESS
            reader = GroupSyncRead(port, ph, 132, 4)
            reader.addParam(1)
            reader.addParam(2)
            pings, reads = [], []
            for _ in range(20):
                # a stalled round trip (see sdk_retry) only lengthens: keep the successful ones
                start = time.perf_counter()
                if ph.ping(port, 1)[1] == COMM_SUCCESS:
                    pings.append(time.perf_counter() - start)
                start = time.perf_counter()
                if reader.txRxPacket() == COMM_SUCCESS:
                    reads.append(time.perf_counter() - start)
        finally:
            port.closePort()
    assert len(pings) >= 15 and len(reads) >= 15
    assert min(pings) >= transmit_time(PING_BYTES, baud)
    assert min(reads) >= transmit_time(SYNC_READ_BYTES, baud)
    if baud == 57_600:  # slow enough that the wire dominates: within 2 ms of it
        assert min(reads) <= transmit_time(SYNC_READ_BYTES, baud) + 2e-3


def test_return_delay_adds_to_the_round_trip():
    with SimProcess(["--noise", "0"]) as sim:
        port = PortHandler(sim.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        try:
            times = []
            for _ in range(20):  # factory Return Delay: 250 × 2 µs = 0.5 ms
                start = time.perf_counter()
                if ph.ping(port, 1)[1] == COMM_SUCCESS:
                    times.append(time.perf_counter() - start)
        finally:
            port.closePort()
    assert len(times) >= 15
    assert min(times) >= 0.5e-3 + transmit_time(PING_BYTES, 1_000_000)
