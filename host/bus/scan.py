"""`myoarm scan`: which servos answer on a port, at which baud rates.

At each baud rate one broadcast PING asks every servo at once (each answers in turn, ~1 s at
1 Mbps: the SDK waits out the whole window). Where it finds nothing — or its replies came back
damaged — IDs 0…252 are pinged one by one (about 9 s per rate: 34 ms per silent ID).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from myoarm.firmware_profiles import decode, known_models, load_profile, profile_by_number
from myoarm.host.bus.bus import open_bus
from myoarm.host.bus.sdk import MAX_ID, CommCorrupt, CommTimeout, StatusError, sdk_supports_baud

BROADCAST_TRIES = 2


@dataclass(frozen=True)
class Found:
    baud: int
    id: int
    model_name: str  # the profile's name, or "model N" for a model without a profile
    firmware: int
    method: str  # "broadcast" or "unicast" (the one-by-one fallback)
    # Present Position, raw ticks, when the model has a profile and the read came back (the
    # hardware file's zero_ticks: put the joint at 0 rad by hand, torque off, and scan)
    position_ticks: int | None = None


def default_bauds() -> list[int]:
    """Every rate in the X-series profiles' Baud Rate tables, ascending."""
    rates = {bps for name in known_models() for bps in load_profile(name).baud_rates.values()}
    return sorted(rates)


def model_name(number: int) -> str:
    try:
        return profile_by_number(number).model_name
    except KeyError:
        return f"model {number}"


def _position(bus, sid: int, model_number: int) -> int | None:
    """Present Position of a found servo, raw ticks (None: no profile, or no reply)."""
    try:
        item = profile_by_number(model_number).item("Present Position")
    except KeyError:
        return None
    for _ in range(2):
        try:
            raw, _ = bus.read(sid, item.address, item.size)
            return decode(item, raw)
        except (CommTimeout, CommCorrupt, StatusError):
            continue
    return None


def scan(port_path: str, bauds: Iterable[int] | None = None, *,
         on_event: Callable[[str], None] | None = None,
         on_progress: Callable[[int, int, int], None] | None = None) -> list[Found]:
    """Servos on `port_path` (a device path or bus URL, see open_bus) at each of `bauds`
    (default: default_bauds()). `on_event(text)` hears what happens at each rate (skipped,
    found, fallback); `on_progress(baud, done, total)` is (baud, 0, 1) / (baud, 1, 1) around
    the broadcast ping and counts IDs during the fallback (total 253)."""
    say = on_event or (lambda text: None)
    tick = on_progress or (lambda baud, done, total: None)
    rates = list(default_bauds() if bauds is None else bauds)
    usable = [b for b in rates if sdk_supports_baud(b)]
    for b in rates:
        if b not in usable:
            say(f"{b} bit/s: skipped (dynamixel-sdk cannot set this rate)")
    found: list[Found] = []
    if not usable:
        return found
    with open_bus(port_path, usable[0]) as bus:
        for baud in usable:
            bus.set_baud(baud)
            tick(baud, 0, 1)
            replies: dict[int, tuple[int, int]] = {}
            damaged = False
            for _ in range(BROADCAST_TRIES):
                try:
                    replies = bus.broadcast_ping()
                    damaged = False
                    break
                except CommCorrupt as err:
                    replies, damaged = err.found, True
            tick(baud, 1, 1)
            if replies and not damaged:
                found += [Found(baud, sid, model_name(m), fw, "broadcast",
                                _position(bus, sid, m))
                          for sid, (m, fw) in sorted(replies.items())]
                say(f"{baud} bit/s: broadcast ping found {len(replies)} servo(s)")
                continue
            why = "damaged replies" if damaged else "nothing"
            say(f"{baud} bit/s: broadcast ping found {why}; pinging IDs 0–{MAX_ID} one by one")
            for sid in range(MAX_ID + 1):
                try:
                    m, fw = bus.ping(sid)
                    found.append(Found(baud, sid, model_name(m), fw, "unicast",
                                       _position(bus, sid, m)))
                except (CommTimeout, CommCorrupt):
                    pass  # nobody there (a lost reply is not retried: 253 IDs × 34 ms already)
                tick(baud, sid + 1, MAX_ID + 1)
    return found
