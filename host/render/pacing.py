"""When the live view draws: paced by new samples and the display, not by a free-running timer.

A frame is worth drawing only when it would show something new: a sample not shown yet, or a
change the UI asked for (a key, a resize, an expose). It is drawn as soon as that happens if the
last frame is at least one display period old, else at the end of that period — so a burst of
samples costs at most one frame per period, a sample after an idle stretch is drawn at once, and
with nothing new the view draws nothing (and takes no CPU from the bus loop).

`FramePacer` is only the decision (pure, on times the caller passes in), so it is tested without
a clock; `StageTimes` keeps where each frame's time went.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

import numpy as np

DISPLAY_HZ = 60.0  # a display's refresh rate when it tells none (Xvfb, offscreen)
STAGES = ("receive", "estimate", "geometry", "draw", "present")
KEPT_FRAMES = 36_000  # StageTimes keeps the newest this many frames (10 min at 60 frames/s)


@dataclass
class FramePacer:
    """period: the display period (s); 0 draws every time something is new."""

    period: float
    last_frame: float | None = None  # start of the newest frame (s, the caller's clock)

    def wait_s(self, now: float, news: bool) -> float | None:
        """Seconds until the next frame may start (0: now), None while nothing new is there to
        show (`news`: an unshown sample or a UI change)."""
        if not news:
            return None
        if self.last_frame is None:
            return 0.0
        return max(0.0, self.last_frame + self.period - now)

    def drawn(self, started: float) -> None:
        """A frame started at `started`."""
        self.last_frame = started


@dataclass
class StageTimes:
    """Seconds each stage took, per frame: receive (read and parse the log lines), estimate
    (the live estimator on each sample), geometry (instances and the HUD state), draw (the GL
    calls; llvmpipe shades vertices here), present (swap or glFinish: the rasteriser). Receive
    and estimate are summed over the samples a frame shows — most are taken while the view
    waits for the period to end, off the frame's own path."""

    rows: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=KEPT_FRAMES))
    _open: dict[str, float] = field(default_factory=dict)

    def add(self, stage: str, seconds: float) -> None:
        self._open[stage] = self._open.get(stage, 0.0) + seconds

    def frame_done(self) -> None:
        self.rows.append(tuple(self._open.get(s, 0.0) for s in STAGES))
        self._open.clear()

    def median_ms(self) -> dict[str, float | None]:
        """Median milliseconds of each stage over the kept frames (None before any frame)."""
        if not self.rows:
            return {s: None for s in STAGES}
        med = np.median(np.asarray(self.rows), axis=0) * 1e3
        return {s: float(v) for s, v in zip(STAGES, med, strict=True)}
