"""What connecting to the servos found: plain records, light to import (the log's metadata
carries them)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ServoInfo:
    joint: str
    servo_id: int
    model_name: str
    model_number: int
    firmware: int


@dataclass(frozen=True)
class ConnectReport:
    path: str
    baud: int
    servos: tuple[ServoInfo, ...]  # in joint order
    fast_sync_read: bool  # every servo's profile and firmware allow FAST_SYNC_READ
    warnings: list[str]  # one line each, with the fix
    retries: int  # pings repeated after a lost reply
