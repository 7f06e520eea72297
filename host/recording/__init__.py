"""Recording of live runs: the crash-safe JSON Lines log (log.py) and its CSV export."""

from myoarm.host.recording.log import (
    FORMAT,
    Cycles,
    Log,
    LogFormatError,
    LogWriter,
    read_log,
    software_version,
)

__all__ = [
    "FORMAT",
    "Cycles",
    "Log",
    "LogFormatError",
    "LogWriter",
    "read_log",
    "software_version",
]
