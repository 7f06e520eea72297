"""The two error types every layer may raise; the CLI prints either as one line, exit status 2.

ConfigError: a configuration file (or a built-in name) that cannot be read or accepted.
InputError: bad samples handed to the algorithms (NaN/inf, out of range, non-increasing time).
"""

from __future__ import annotations

import errno
from pathlib import Path

# What a full disk, a read-only file system or a missing permission raise on a write: the
# machine's state, not a wrong path or bad data (the live run's and the emulator's exit 3).
UNWRITABLE_ERRNOS = (errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM,
                     errno.EDQUOT)


class ConfigError(ValueError):
    """A configuration file that cannot be read, parsed or accepted.

    ``key`` is a path such as ``muscles[2].origin.link`` ("" when the whole file is at fault);
    ``got`` is the repr of the offending value (or a short description), None when absent.
    """

    def __init__(
        self,
        file: str | Path | None,
        key: str = "",
        expected: str = "",
        got: str | None = None,
    ) -> None:
        self.file = Path(file) if file is not None else None
        self.key = key
        self.expected = expected
        self.got = got
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = [str(p) for p in (self.file, self.key) if p not in (None, "")]
        tail = f"expected {self.expected}" if self.expected else ""
        if self.got is not None:
            tail = f"{tail}, got {self.got}" if tail else f"got {self.got}"
        if tail:
            parts.append(tail)
        # One line whatever the parts contain: the CLI prints it as a single diagnostic.
        return ": ".join(parts).replace("\r", " ").replace("\n", " ")

    def __reduce__(self):
        # ValueError pickles via its args; keep the structured fields (multiprocessing).
        return (type(self), (self.file, self.key, self.expected, self.got))


class InputError(ValueError):
    """Bad samples: NaN/inf, angles outside a joint's range, non-increasing time, bad rate."""
