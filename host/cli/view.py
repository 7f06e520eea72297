"""`myoarm view`: the arm and its muscles in a live window (moderngl-window, glfw backend)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from myoarm.host.argtypes import parse_size
from myoarm.host.cli.common import (
    PROG,
    SERVO_ARM,
    HelpFormatter,
    add_model_arguments,
    check_output_file,
    check_outputs,
    config_inputs,
)

EPILOG = """\
Keys:   space pause/resume · right/left step 10 ms when paused · 1/2/3 (or A/B/C)
        environment A/B/C (the motion stays, the estimate changes) · 0 back to --env ·
        G ghost of the commanded pose (with --log; shown by default) ·
        P strip chart (last 5 s of activations and torques; --no-plots starts without) ·
        R reset the camera · Esc/Q quit
Mouse:  drag orbit · scroll zoom · right-drag or shift-drag pan
The window title shows the time and the environment; the HUD (a column left of the arm,
--no-hud to leave it out) the time, the source (computed or replay), the environment,
per-muscle activation bars and the joint torques. --log LOG replays a recorded run (measured
angles interpolated onto 1 kHz, as in 'myoarm render --log'), the commanded pose as a faint
ghost, in the environment and arm it was recorded with unless --env/--arm say otherwise (the
HUD then names the recording's). Without a display
(DISPLAY unset) run under a virtual X server, e.g. 'xvfb-run -a myoarm view', or write
frames offscreen with 'myoarm render'."""


def seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a time in seconds, got {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"expected a finite time in seconds, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "view",
        help="show the arm and its muscles in a live window (or save one window screenshot)",
        description=(
            "Estimate the motion's (or with --log a recorded run's) muscle states in "
            "environments A, B and C (and --env), then "
            "open a window that loops the animation at wall-clock speed: bones, joints, muscle "
            "bellies coloured by activation (white 0 … red 1), tendons, a ground grid. "
            "With --screenshot, render one frame at --time in the window, save it and exit."
        ),
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    add_model_arguments(parser, env=True, arm=SERVO_ARM, log_defaults=True)
    parser.add_argument("--log", metavar="LOG", type=Path, default=None,
                        help="a recorded run (myoarm-log/1) to replay instead of --motion, "
                        "with the commanded pose as a ghost (G toggles it)")
    parser.add_argument("--no-hud", dest="hud", action="store_false",
                        help="leave out the HUD (time, source, environment, activation bars, "
                        "joint torques)")
    parser.add_argument("--no-plots", dest="plots", action="store_false",
                        help="start without the strip chart below the arm (the last 5 s of "
                        "activations and joint torques; P toggles it)")
    parser.add_argument("--size", metavar="WxH", type=parse_size, default=(1280, 720),
                        help="window size in pixels (default: 1280x720)")
    parser.add_argument("--screenshot", metavar="FILE.png", type=Path, default=None,
                        help="render one frame in the window, save it as PNG (parent folders "
                        "are created) and exit")
    parser.add_argument("--time", metavar="S", type=seconds, default=0.5,
                        help="time of the --screenshot frame (also the start time of the "
                        "animation), s, 0 … T; the nearest sample is shown (default: 0.5)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from myoarm.host.animation.animations import build_animation, build_log_animation
    from myoarm.host.cli.common import load_inputs, log_model
    from myoarm.host.config import load_environments
    from myoarm.host.errors import InputError
    from myoarm.host.render.window import Viewer, WindowError, open_window, say_shown

    if args.screenshot is not None:
        check_output_file(args.screenshot)
    if args.log is not None and args.motion is not None:
        raise InputError("--log and --motion are alternatives: give one")
    log = None
    if args.log is not None:
        from myoarm.host.recording.log import read_log

        log = read_log(args.log)
    model = log_model(args, log)  # with a log: its own environment and arm unless given
    inputs = load_inputs(args, model.arm)
    envs, start = load_environments(model.env)
    if args.screenshot is not None:
        check_outputs([("--screenshot", args.screenshot)],
                      config_inputs(inputs.arm, inputs.motion, envs[start])
                      + ([("--log", args.log)] if args.log is not None else []), force=True)
    if log is not None:
        import dataclasses

        from myoarm.host.animation.frame_sources import log_span

        duration = log_span(log)[1]
        if not 0.0 <= args.time <= duration:
            raise InputError(f"--time {args.time:g} s is outside the log, 0 … {duration:g} s")
        animation = dataclasses.replace(
            build_log_animation(inputs.arm, log, envs, options=inputs.options),
            recorded=(model.recorded_env, model.recorded_arm))
    else:
        duration = inputs.motion.duration
        if not 0.0 <= args.time <= duration:
            raise InputError(f"--time {args.time:g} s is outside the motion, 0 … {duration:g} s")
        animation = build_animation(inputs.arm, inputs.motion, envs, inputs.rate,
                                    options=inputs.options)
    try:
        window = open_window(args.size, title="myoarm", vsync=True)
    except WindowError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    try:
        viewer = Viewer(window, animation, start, args.time, hud=args.hud, plots=args.plots)
        if args.screenshot is not None:
            args.screenshot.parent.mkdir(parents=True, exist_ok=True)
            tmp = args.screenshot.with_name(f".{args.screenshot.name}.tmp")
            viewer.screenshot(tmp)
            os.replace(tmp, args.screenshot)
            print(args.screenshot)
        else:
            viewer.run(shown=say_shown)
    finally:
        window.destroy()
    return 0
