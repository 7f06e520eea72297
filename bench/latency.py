"""`myoarm bench latency`: sample-to-frame latency of the live view in a live sim run.

One `myoarm live` run of the servo-demo motion against the emulator at 200 Hz, env B, with its
view: a real window when DISPLAY is set (under Xvfb, or a desktop), else the same view drawing
offscreen (EGL) — `view` in the JSON says which. For every bus sample the view records the time
from the sample's host timestamp (when its sync read went out) to the end of the frame that
first showed it (swap, or glFinish offscreen); frame_hz is the view's frame rate over the run.
The anchors, in the same run: the target of 2 frames at 60 fps (33.3 ms) as a ratio; the bus
loop's overruns beside the view (the view must not cost bus cycles); and the same view alone,
following a log that a plain writer fills at 200 Hz with the recorded run's samples (no bus, no
emulator: what the view costs by itself on this machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import tempfile
from pathlib import Path
from typing import Any

DESCRIPTION = ("sample-to-frame latency (median, p99) and frame rate of the live view during a "
               "200 Hz live run against the emulator")
EPILOG = """\
JSON keys (last line of stdout): latency_ms_median, latency_ms_p99, frame_hz, frames, samples,
view ("window" or "offscreen"), size, target_latency_ms (2 frames at 60 fps), latency_ratio_p99
(p99 / target), bus_overruns, bus_overrun_causes, bus_cycles, stopped_by, alone_latency_ms_median,
alone_latency_ms_p99, alone_frame_hz (the view alone), targets, pass, all_pass."""

TARGET_FPS = 60.0
TARGETS = {"latency_ms_p99": 2 * 1000.0 / TARGET_FPS}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from myoarm.host.io.argtypes import parse_size

    parser.add_argument("--size", metavar="WxH", type=parse_size, default=(1280, 720),
                        help="view size in pixels (default: 1280x720, the live window's)")
    parser.add_argument("--view", choices=("auto", "window", "offscreen"), default="auto",
                        help="auto: a window when DISPLAY is set, else offscreen (default)")


def run(args: argparse.Namespace, console: Any) -> dict[str, Any]:
    from myoarm.host.live.session import LiveRequest
    from myoarm.host.live.with_view import run_viewed

    view = args.view
    if view == "auto":
        from myoarm.host.render.display import has_display

        view = "window" if has_display() else "offscreen"
    console.print(f"[dim]a 200 Hz live run of the servo-demo motion with the {view} view at "
                  f"{args.size[0]}x{args.size[1]}…[/dim]")
    with tempfile.TemporaryDirectory(prefix="myoarm-bench-") as tmp:
        outcome, stats = run_viewed(LiveRequest(log=Path(tmp) / "bench.jsonl"), io.StringIO(),
                                    target=view, size=args.size, exit_at_end=True)
        alone = view_alone(Path(tmp) / "bench.jsonl", Path(tmp), view, args.size)
    s = outcome.result.summary(200.0)
    target = TARGETS["latency_ms_p99"]
    p99 = stats.latency_ms_p99
    result = {
        "bench": "latency", "latency_ms_median": stats.latency_ms_median,
        "latency_ms_p99": p99, "frame_hz": stats.frame_hz, "frames": stats.frames,
        "samples": stats.samples, "view": view, "size": f"{args.size[0]}x{args.size[1]}",
        "target_latency_ms": target,
        "latency_ratio_p99": None if p99 is None else p99 / target,
        "bus_overruns": s["overruns"], "bus_overrun_causes": s["overrun_causes"],
        "bus_cycles": s["cycles"], "stopped_by": s["stopped_by"],
        "alone_latency_ms_median": alone.latency_ms_median,
        "alone_latency_ms_p99": alone.latency_ms_p99, "alone_frame_hz": alone.frame_hz,
        "targets": TARGETS,
    }
    result["pass"] = {"latency_ms_p99": None if p99 is None else p99 <= target}
    result["all_pass"] = result["pass"]["latency_ms_p99"]
    causes = ", ".join(f"{n} {c}" for c, n in s["overrun_causes"].items() if n) or "none"
    fmt = "—" if p99 is None else f"{stats.latency_ms_median:.1f} / {p99:.1f} ms"
    console.print(f"sample-to-frame latency median / p99: {fmt} (target p99 ≤ {target:.1f} ms = "
                  f"2 frames at 60 fps); view {stats.frame_hz or 0:.1f} fps over "
                  f"{stats.frames} frames; bus: {s['cycles']} cycles, {s['overruns']} overruns "
                  f"({causes}) — " + ("met" if result["all_pass"] else "NOT met"))
    console.print(f"the view alone (a 200 Hz log writer, no bus, no emulator): median / p99 "
                  f"{_ms(alone.latency_ms_median)} / {_ms(alone.latency_ms_p99)}, "
                  f"{alone.frame_hz or 0:.1f} fps")
    return result


def _ms(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f} ms"


def view_alone(recorded: Path, tmp: Path, view: str, size: tuple[int, int]):
    """The view following a log written at the recorded run's pace by a plain loop: the
    recorded cycle records with their times re-stamped from this writer's own start."""
    import json
    import subprocess
    import time

    from myoarm.host.live.with_view import ViewStats, start_view
    from myoarm.host.recording.follower import LogFollower
    from myoarm.host.recording.log import LogWriter

    follower = LogFollower(recorded)
    records = follower.poll()
    follower.close()
    path, stats_path = tmp / "alone.jsonl", tmp / "alone.json"
    proc = start_view(path, target=view, size=size, exit_at_end=True, stats=stats_path)
    try:
        meta = dataclasses.replace(follower.metadata, start_monotonic=None)
        with LogWriter(path, meta) as log:
            origin = log.metadata.start_monotonic
            t_first = records[0]["t"]
            for rec in records:
                t = rec["t"] - t_first + 0.05  # the same spacing, from 50 ms after the start
                while time.monotonic() < origin + t:
                    time.sleep(max(0.0, origin + t - time.monotonic() - 2e-4))
                log.write_cycle({**rec, "t": time.monotonic() - origin})
            log.write_summary({"writer": "bench latency: the view alone"})
        proc.wait(60)
    except (OSError, subprocess.TimeoutExpired):
        proc.kill()
        raise
    return ViewStats(**json.loads(stats_path.read_text()))
