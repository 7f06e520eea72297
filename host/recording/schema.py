"""What a myoarm-log/1 file holds: its name, field descriptions, record kinds and its error.

Shared by the writer and the reader (host/recording/log.py documents the format).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from myoarm.host.errors import InputError

FORMAT = "myoarm-log/1"
MAGIC = b'{"format":"myoarm-log/1"'  # the first bytes of every log
PHASES = ("start", "motion", "hold")
BUS_ERROR_KINDS = ("timeout", "corrupt", "status")
PER_JOINT_FIELDS = ("cmd_q", "q", "qd", "cur", "missing")

COLUMNS: dict[str, dict[str, Any]] = {
    "t": {"unit": "s", "description": "host monotonic clock when the sync read whose replies "
          "were kept was sent (the cycle's start when nothing arrived), relative to the run "
          "start (metadata.start_monotonic)"},
    "cycle": {"unit": "", "description": "cycle index k on the deadline grid start + k/rate "
              "(skips slots after an overrun)"},
    "phase": {"unit": "", "description": "start (soft start to the motion's first pose), "
              "motion, or hold (the final pose)"},
    "cmd_q": {"unit": "rad", "per_joint": True, "description": "commanded joint angle"},
    "q": {"unit": "rad", "per_joint": True,
          "description": "measured joint angle (Present Position); null where missing"},
    "qd": {"unit": "rad/s", "per_joint": True,
           "description": "measured joint velocity (Present Velocity); null where missing"},
    "cur": {"unit": "A", "per_joint": True, "description": "measured current (Present "
            "Current), A; on servos without a current sensor the load as a fraction of stall "
            "(Present Load; the servo model in metadata.servos says which); null where missing"},
    "missing": {"unit": "", "per_joint": True,
                "description": "true where the joint's reading did not arrive this cycle"},
    "retries": {"unit": "", "description": "read retries in this cycle"},
    "bus_errors": {"unit": "", "description": "cumulative bus errors since the start, by kind: "
                   "timeout, corrupt, status"},
    "overrun": {"unit": "", "description": "true when the cycle ended after the next deadline"},
}


class LogFormatError(InputError):
    """A file that is not a (readable) myoarm log: names the file and the line."""

    def __init__(self, path: str | os.PathLike[str], line: int, message: str) -> None:
        self.path = Path(path)
        self.line = line
        super().__init__(f"{path}: line {line}: {message}")
