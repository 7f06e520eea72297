"""The emulator under abuse: it dies with its parent, takes bytes no faster than its wire, and
its control channel refuses values outside their range."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from sdk_retry import REALTIME

from myoarm.firmware_profiles.protocol import Inst
from myoarm.host.bus.sdk import SdkPort
from myoarm.sim.process import SimProcess
from myoarm.sim.protocol import instruction_packet

# every test here runs `myoarm sim serve` in real time (see sdk_retry.REALTIME)
pytestmark = REALTIME

MYOARM = [sys.executable, "-m", "myoarm.host.cli.main"]


def _children(pid: int) -> list[int]:
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            out += [int(c) for c in f.read().split()]
    return out


def _gone(pid: int) -> bool:
    """Exited (a zombie waiting for a reaper counts: it runs no more)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def _wait_for(check, timeout_s: float, step_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if check():
            return True
        time.sleep(step_s)
    return check()


def test_a_killed_live_run_takes_its_emulator_and_truth_file_with_it(tmp_path):
    log = tmp_path / "k.jsonl"
    truth = log.with_name(log.name + ".truth.csv")
    live = subprocess.Popen([*MYOARM, "live", "--sim", "--no-view", "--log", str(log),
                             "--duration", "30"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        assert _wait_for(lambda: truth.exists() and truth.stat().st_size > 20_000, 60)
        emulators = _children(live.pid)
        assert emulators, "the emulator runs as a child of live"
        live.kill()  # SIGKILL: no handler, no finally
        live.wait()
        assert _wait_for(lambda: all(_gone(p) for p in emulators), 1.0)
        size = truth.stat().st_size
        time.sleep(0.5)
        assert truth.stat().st_size == size  # nobody appends to it any more
        assert truth.read_bytes().endswith(b"\n")  # completed on the way out, whole lines
    finally:
        if live.poll() is None:
            live.kill()
            live.wait()
        for pid in _children(live.pid) if live.poll() is None else []:
            os.kill(pid, signal.SIGKILL)


@pytest.mark.timing  # answered within 0.1 s of the flood's end: measured alone on the machine
def test_a_flood_is_taken_at_the_wire_rate_and_stale_requests_are_not_answered():
    read_id1 = instruction_packet(1, Inst.READ, (132).to_bytes(2, "little") + b"\x04\x00")
    with SimProcess(["--seed", "1", "--noise", "0"]) as sim:
        port = SdkPort(sim.port, 1_000_000)  # sets the pty's speed: the servos listen
        flood = os.open(sim.port, os.O_RDWR | os.O_NONBLOCK | os.O_NOCTTY)
        try:
            burst = read_id1 * 300
            written, end = 0, time.monotonic() + 1.0
            while time.monotonic() < end:  # far more than a 1 Mbps wire carries in 1 s
                try:
                    written += os.write(flood, burst)
                except BlockingIOError:
                    time.sleep(1e-4)
                try:
                    while os.read(flood, 65536):
                        pass
                except BlockingIOError:
                    pass
            flood_end = time.monotonic()

            def quiet() -> bool:  # no reply has come for 50 ms
                try:
                    got = os.read(flood, 65536)
                except BlockingIOError:
                    got = b""
                if got:
                    quiet.last = time.monotonic()
                return time.monotonic() - quiet.last > 0.05

            quiet.last = time.monotonic()
            assert _wait_for(quiet, 2.0, 0.005)
            assert quiet.last - flood_end < 0.1  # no backlog answered long after the flood
            stats = sim.state()["stats"]
            wire_bytes = 1.1 * 1_000_000 / 10  # what 1 s at 1 Mbps can carry, and slack
            assert written > 3 * wire_bytes
            assert stats["requests"] * len(read_id1) < wire_bytes + 1100
            assert stats["rx_overflow"] > written - wire_bytes - 1100
        finally:
            os.close(flood)
        assert port.ping(2)[0] == 1020  # and it answers what is asked, at once
        assert len(port.read(1, 132, 4)[0]) == 4
        port.close()


@pytest.mark.parametrize("command, message", [
    ("latency -1", "expected 0…1000 ms"), ("latency nan", "expected 0…1000 ms"),
    ("latency 5", "expected 0…1000 ms"), ("silence 999", "no servo with ID 999"),
    ("unsilence 7", "no servo with ID 7"), ("overload 3", "no servo with ID 3"),
])
def test_the_control_channel_refuses_values_out_of_range(command, message):
    with SimProcess() as sim:
        answer = sim.command(command)
        assert answer["ok"] is False and message in answer["error"]
        assert sim.command("latency 0.002")["ok"] is True
        assert sim.command("silence 2")["ok"] is True


@pytest.mark.parametrize("args, message", [
    (["--latency-ms", "-1"], "--latency-ms: latency: expected 0…1000 ms, got -1 ms"),
    (["--silent", "999"], "--silent: no servo with ID 999 on this bus (IDs: 1, 2)"),
    (["--overload", "5"], "--overload: no servo with ID 5 on this bus (IDs: 1, 2)"),
])
def test_serve_options_out_of_range_are_one_line(args, message):
    proc = subprocess.run([*MYOARM, "sim", "serve", *args], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"myoarm: error: {message}"
