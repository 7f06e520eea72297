"""GL buffer writes shared by the scene's and the overlays' draws."""

from __future__ import annotations


def write_grown(buffer, data: bytes) -> None:
    """Write `data` at the start of the moderngl `buffer`, first growing it (orphan: new
    storage, the old left to draws still queued) if `data` does not fit."""
    if len(data) > buffer.size:
        buffer.orphan(len(data))
    buffer.write(data)
