"""Torque cross-check: servo torque vs inverse dynamics vs the emulator's truth."""

from myoarm.host.crosscheck.plot import plot_crosscheck, write_crosscheck
from myoarm.host.crosscheck.torque import (
    CrossCheck,
    IdTorque,
    Truth,
    crosscheck_log,
    id_torque_of_log,
    profiles_of_log,
    read_truth,
    rms_pct,
    servo_torque,
)

__all__ = [
    "CrossCheck", "IdTorque", "Truth", "crosscheck_log", "id_torque_of_log",
    "plot_crosscheck", "profiles_of_log", "read_truth", "rms_pct", "servo_torque",
    "write_crosscheck",
]
