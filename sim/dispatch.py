"""A set of simulated servos on one bus: who executes a packet and who answers, in what order.

`ServoSet.handle` takes one parser event and returns the replies in wire order; the server lays
them out in time (each starts after the previous one's end plus that servo's return delay).

Reply policy (ROBOTIS e-manual, Protocol 2.0 and Status Return Level):
- PING always answers; READ and the sync/bulk/fast reads need Status Return Level ≥ 1; every
  other instruction needs level 2.
- Broadcast (0xFE) answers only PING (every servo, in ID order), SYNC_READ, BULK_READ and the
  fast reads; a broadcast CRC error gets no answer.
- A servo addressed through its Secondary ID executes but never answers.
- ID, Status Return Level, Return Delay Time and the alert bit as they were when the packet
  arrived shape the reply (a write that changes them is answered the old way) (assumed).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable
from dataclasses import dataclass

from myoarm.firmware_profiles import fast_read_min_firmware
from myoarm.firmware_profiles.protocol import BROADCAST_ID, Err, Inst
from myoarm.sim.device import Servo
from myoarm.sim.protocol import (
    CrcError,
    Event,
    InstructionPacket,
    fast_read_segments,
    status_packet,
)

_READS = {Inst.READ, Inst.SYNC_READ, Inst.BULK_READ, Inst.FAST_SYNC_READ, Inst.FAST_BULK_READ}
_GROUP = {Inst.SYNC_READ, Inst.SYNC_WRITE, Inst.BULK_READ, Inst.BULK_WRITE,
          Inst.FAST_SYNC_READ, Inst.FAST_BULK_READ}


@dataclass(frozen=True, slots=True)
class Reply:
    servo_id: int
    data: bytes
    return_delay_s: float  # wait after the previous transmission ends (0 for fast-read blocks)


def _answers(servo: Servo, inst: int) -> bool:
    level = servo.status_return_level
    return inst == Inst.PING or level == 2 or (level == 1 and inst in _READS)


def _u16(b: bytes, k: int) -> int:
    return b[k] | b[k + 1] << 8


class ServoSet:
    def __init__(self, servos: Iterable[Servo]) -> None:
        self.servos = list(servos)

    def servo(self, servo_id: int) -> Servo | None:
        return next((s for s in self.servos if s.id == servo_id), None)

    def handle(self, event: Event, now: float,
               audible_ids: Collection[int] | None = None) -> list[Reply]:
        """Execute `event` on the servos that hear it (`audible_ids`: those at the host's baud
        rate; None = all) and return the replies in wire order."""
        hear = [s for s in self.servos if audible_ids is None or s.id in audible_ids]
        pid = event.id
        if isinstance(event, CrcError):
            # Only the addressed servo can tell: it answers with a CRC error.
            return [self._status(s, s.id, Err.CRC, b"", s.return_delay_s)
                    for s in hear if pid != BROADCAST_ID and s.id == pid
                    and _answers(s, event.instruction)]
        assert isinstance(event, InstructionPacket)
        inst, params = event.instruction, event.params
        if inst == Inst.STATUS:
            return []  # another device's status packet
        for s in hear:
            if pid in (s.id, BROADCAST_ID, s.secondary_id):
                s.note_instruction(now)
        if pid == BROADCAST_ID:
            return self._broadcast(hear, inst, params, now)
        replies = []
        for s in hear:
            primary = s.id == pid
            if not primary and s.secondary_id != pid:
                continue
            # The status goes out before a REBOOT / FACTORY_RESET takes effect.
            sid, answers, delay, alert = s.id, _answers(s, inst), s.return_delay_s, s.error_byte(0)
            err, out = self._execute(s, inst, params, now, broadcast=False)
            if primary and answers:
                replies.append(Reply(sid, status_packet(sid, err | alert, out), delay))
        return replies

    # -----------------------------------------------------------------------------------------

    @staticmethod
    def _status(s: Servo, sid: int, err: int, out: bytes, delay: float) -> Reply:
        return Reply(sid, status_packet(sid, s.error_byte(err), out), delay)

    @staticmethod
    def _execute(s: Servo, inst: int, params: bytes, now: float, *,
                 broadcast: bool) -> tuple[Err, bytes]:
        """One servo's part of a PING/READ/WRITE/REG_WRITE/ACTION/FACTORY_RESET/REBOOT/CLEAR."""
        if inst == Inst.PING:
            return Err.NONE, s.ping()
        if inst == Inst.READ:
            if len(params) != 4:
                return Err.DATA_LENGTH, b""
            return s.read(_u16(params, 0), _u16(params, 2))
        if inst in (Inst.WRITE, Inst.REG_WRITE):
            if len(params) < 3:
                return Err.DATA_LENGTH, b""
            address, data = _u16(params, 0), params[2:]
            err = s.write(address, data, now) if inst == Inst.WRITE else s.reg_write(address, data)
            return err, b""
        if inst == Inst.ACTION:
            return s.action(now), b""
        if inst == Inst.FACTORY_RESET:
            if len(params) != 1:
                return Err.DATA_LENGTH, b""
            if broadcast and params[0] == 0xFF:
                return Err.NONE, b""  # broadcast "reset all" is ignored (FW42+)
            return s.factory_reset(params[0], now), b""
        if inst == Inst.REBOOT:
            return s.reboot(now), b""
        if inst == Inst.CLEAR:
            return s.clear(params), b""
        return Err.INSTRUCTION, b""  # incl. group instructions sent to one ID

    def _broadcast(self, hear: list[Servo], inst: int, params: bytes, now: float) -> list[Reply]:
        if inst == Inst.PING:
            return [self._status(s, s.id, Err.NONE, s.ping(), s.return_delay_s)
                    for s in sorted(hear, key=lambda s: s.id)]
        if inst in _GROUP:
            return self._group(hear, inst, params, now)
        if inst != Inst.READ:  # READ is not executed on broadcast
            for s in hear:
                self._execute(s, inst, params, now, broadcast=True)
        return []

    def _group(self, hear: list[Servo], inst: int, params: bytes, now: float) -> list[Reply]:
        """SYNC/BULK READ and WRITE and the fast reads: one request, listed servos in order."""
        by_id = {}
        for s in hear:
            by_id.setdefault(s.id, s)
        if inst in (Inst.SYNC_READ, Inst.SYNC_WRITE, Inst.FAST_SYNC_READ):
            if len(params) < 4:
                return []
            address, n = _u16(params, 0), _u16(params, 2)
            if inst == Inst.SYNC_WRITE:
                step = 1 + n
                for k in range(4, len(params) - step + 1, step):
                    if (s := by_id.get(params[k])) is not None:
                        s.write(address, params[k + 1:k + step], now)
                return []
            wanted = [(i, address, n) for i in params[4:]]
        elif inst == Inst.BULK_WRITE:
            k = 0
            while k + 5 <= len(params):  # [ID, addr L, addr H, len L, len H, data…] per servo
                i, address, n = params[k], _u16(params, k + 1), _u16(params, k + 3)
                data = params[k + 5:k + 5 + n]
                if len(data) == n and (s := by_id.get(i)) is not None:
                    s.write(address, data, now)
                k += 5 + n
            return []
        else:  # BULK_READ, FAST_BULK_READ: [ID, addr L, addr H, len L, len H] per servo
            wanted = [(params[k], _u16(params, k + 1), _u16(params, k + 3))
                      for k in range(0, len(params) - 4, 5)]
        if inst in (Inst.FAST_SYNC_READ, Inst.FAST_BULK_READ):
            return self._fast(by_id, wanted)
        replies = []
        for i, address, n in wanted:
            s = by_id.get(i)
            if s is None or not _answers(s, inst):
                continue  # a missing servo does not answer; the SDK times out on it
            err, data = s.read(address, n)
            replies.append(self._status(s, i, err, data, s.return_delay_s))
        return replies

    def _fast(self, by_id: dict[int, Servo], wanted: list[tuple[int, int, int]]) -> list[Reply]:
        """One combined reply. Each servo appends its block after the previous one; the chain
        stops at the first servo that cannot answer (absent, silent, or firmware without fast
        reads), leaving a reply shorter than its LEN (the e-manual does not say; assumed)."""
        entries, chain = [], []
        for i, address, n in wanted:
            s = by_id.get(i)
            if s is None or not _has_fast_reads(s) or not _answers(s, Inst.FAST_SYNC_READ):
                break
            err, data = s.read(address, n)
            # Keep the block size fixed so later blocks stay where the host expects them.
            entries.append((s.error_byte(err), i, data if err == Err.NONE else bytes(n)))
            chain.append(s)
        if not entries:
            return []
        length = 1 + sum(n + 4 for _, _, n in wanted)
        segments = fast_read_segments(entries, length)
        return [Reply(s.id, seg, s.return_delay_s if k == 0 else 0.0)
                for k, (s, seg) in enumerate(zip(chain, segments, strict=True))]


def _has_fast_reads(s: Servo) -> bool:
    needed = fast_read_min_firmware(s.profile.model_name)
    return s.profile.fast_sync_read and needed is not None and s.get("Firmware Version") >= needed
