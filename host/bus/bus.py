"""The bus interface and its factory: a real serial port, or the emulator in a child process.

`open_bus(url, baud)` picks the backend from the URL, as pySerial's `serial_for_url` does:

    sim                          the emulator (`myoarm sim serve`) in a child process
    sim:?env=B&seed=3&noise=0    the same with serve options (see SIM_OPTIONS)
    /dev/ttyUSB0, /dev/pts/4 …   a device path: a U2D2, or a pty served by `myoarm sim serve`

Both backends go through the same `SerialBus` code: the emulator's pty is opened exactly as
a U2D2 would be. Every method raises `host.bus.sdk.BusError` subclasses; one thread owns a bus.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Literal
from urllib.parse import parse_qsl

from myoarm.host.bus.sdk import SdkPort, SyncResult

URL_FORMS = "'sim', 'sim:?KEY=VALUE&…' or a device path such as /dev/ttyUSB0"
# Query keys of a sim: URL → `myoarm sim serve` options (repeatable ones may appear twice).
SIM_OPTIONS = {
    "arm": "--arm", "env": "--env", "servos": "--servos", "seed": "--seed", "noise": "--noise",
    "drop": "--drop", "corrupt": "--corrupt", "latency_ms": "--latency-ms",
    "silent": "--silent", "overload": "--overload", "hangup_after": "--hangup-after",
}
_REPEATABLE = {"silent", "overload"}


class Bus:
    """A Protocol 2.0 bus: the `SdkPort` calls plus where it is (`path`, `baud`, `kind`)."""

    kind: Literal["serial", "sim"] = "serial"

    def __init__(self, port: SdkPort) -> None:
        self._port = port

    @property
    def path(self) -> str:
        return self._port.path

    @property
    def baud(self) -> int:
        return self._port.baud

    @property
    def closed(self) -> bool:
        return self._port.closed

    def close(self) -> None:
        self._port.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.path!r}, {self.baud})"

    # -- the SdkPort calls (see host/bus/sdk.py) ---------------------------------------------

    def set_baud(self, bps: int) -> None:
        self._port.set_baud(bps)

    def ping(self, sid: int) -> tuple[int, int]:
        return self._port.ping(sid)

    def broadcast_ping(self) -> dict[int, tuple[int, int]]:
        return self._port.broadcast_ping()

    def read(self, sid: int, addr: int, size: int) -> tuple[bytes, bool]:
        return self._port.read(sid, addr, size)

    def write(self, sid: int, addr: int, size: int, value: int) -> bool:
        return self._port.write(sid, addr, size, value)

    def write_no_reply(self, sid: int, addr: int, size: int, value: int) -> None:
        self._port.write_no_reply(sid, addr, size, value)

    def sync_write(self, addr: int, size: int, values: dict[int, bytes]) -> None:
        self._port.sync_write(addr, size, values)

    def sync_write_packet(self, addr: int, size: int, values: dict[int, bytes]) -> bytes:
        return self._port.sync_write_packet(addr, size, values)

    def send_packet(self, packet: bytes) -> None:
        self._port.send_packet(packet)

    def sync_read(self, addr: int, size: int, ids: Iterable[int], fast: bool) -> SyncResult:
        return self._port.sync_read(addr, size, ids, fast)

    def reboot(self, sid: int) -> None:
        self._port.reboot(sid)

    def factory_reset(self, sid: int, option: int) -> None:
        self._port.factory_reset(sid, option)


class SerialBus(Bus):
    """A serial device: a U2D2 / USB adapter, or any pty (e.g. `myoarm sim serve`)."""

    kind = "serial"

    def __init__(self, path: str, baud: int) -> None:
        super().__init__(SdkPort(path, baud))


class SimBus(SerialBus):
    """The emulator started in a child process (`myoarm sim serve SERVE_ARGS --baud BAUD`),
    opened through its pty like any serial device. `.sim` is the SimProcess (ground truth,
    faults); close() also stops the child."""

    kind = "sim"

    def __init__(self, serve_args: Sequence[str] = (), baud: int = 1_000_000) -> None:
        from myoarm.sim.process import SimProcess

        self.sim = SimProcess([*serve_args, "--baud", str(baud)])
        try:
            super().__init__(self.sim.port, baud)
        except BaseException:
            self.sim.close()
            raise

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.sim.close()


def parse_sim_url(url: str) -> list[str] | None:
    """`myoarm sim serve` arguments of a sim URL; None when `url` is not one."""
    if url == "sim":
        return []
    if not url.startswith("sim:"):
        return None
    rest = url[4:]
    if rest and not rest.startswith("?"):
        raise ValueError(f"bus URL {url!r}: expected {URL_FORMS}")
    args: list[str] = []
    seen: set[str] = set()
    try:
        pairs = parse_qsl(rest[1:], keep_blank_values=True, strict_parsing=bool(rest[1:]))
    except ValueError:
        raise ValueError(f"bus URL {url!r}: expected {URL_FORMS}") from None
    for key, value in pairs:
        name = key.replace("-", "_")
        if name not in SIM_OPTIONS:
            raise ValueError(f"bus URL {url!r}: unknown option {key!r} (known: "
                             f"{', '.join(SIM_OPTIONS)}; the baud rate is the bus's own)")
        if name in seen and name not in _REPEATABLE:
            raise ValueError(f"bus URL {url!r}: option {key!r} given twice")
        if not value:
            raise ValueError(f"bus URL {url!r}: option {key!r} needs a value")
        seen.add(name)
        args += [SIM_OPTIONS[name], value]
    return args


def open_bus(url: str, baud: int, *, sim_args: Sequence[str] = ()) -> Bus:
    """The bus at `url` (see the module docstring) at `baud` bit/s. For the emulator, the
    servos start at `baud` and `sim_args` are appended to the URL's serve options."""
    if not isinstance(url, str) or not url.strip():
        raise ValueError(f"bus URL {url!r}: expected {URL_FORMS}")
    serve = parse_sim_url(url)
    if serve is not None:
        return SimBus([*serve, *sim_args], baud)
    if "://" in url:  # pySerial's socket:// rfc2217:// … are not served here
        raise ValueError(f"bus URL {url!r}: expected {URL_FORMS}")
    return SerialBus(url, baud)
