"""`myoarm replay`: the offline estimator on a log, an angle CSV or an OpenSim .mot."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from myoarm.host.argtypes import parse_size
from myoarm.host.cli.common import (
    PROG,
    SERVO_ARM,
    HelpFormatter,
    add_estimator_argument,
    arm_help,
    check_distinct,
    check_output_dir,
    check_output_file,
    estimator_options,
    folder_outputs,
    one_line,
)
from myoarm.host.cli.render import MAX_FPS, PLOTS_HELP, frame_name, frame_times, parse_times

FALLBACK_ENV = "B"
DEFAULT_SIZE = (1280, 720)
DEFAULT_STEP = 0.1

EPILOG = """\
Inputs (LOG), recognised by content, then by extension:
  myoarm log     the JSON lines written by 'myoarm live' (first bytes {"format":"myoarm-log/1"),
                 any extension; measured angles (rad) with missing samples, and the
                 commanded angles, drawn as a faint ghost
  FILE.csv       header t,q_J1,q_J2 (joint names from the arm file, in its order): time in s,
                 angles in rad, any rate, possibly uneven; an empty field or nan = missing
  FILE.mot       OpenSim motion: time (s) and one column per joint named like it
                 (case-insensitive), degrees unless the header says inDegrees=no
Offline pipeline (docs/method.md §9):
  1. uniform resample at the input's median rate 1/median(dt), at most 1000 Hz; where no
     sample comes for more than 1 s the grid is split, not filled: one nan row, then the
     time jumps to the next sample
  2. missing samples are never zero-filled: gaps up to max(50 ms, 2.5 median intervals) are
     bridged linearly, longer ones stay missing (nan)
  3. zero-phase Savitzky-Golay smoothing (cubic) for angle, velocity and acceleration,
     window round(0.080 s x rate) samples made odd, at least 5 (17 at 200 Hz, 81 at 1 kHz)
  4. the estimator on every stretch where all joints are measured; elsewhere the muscle
     and torque columns are nan and flags 16 (no data); smoothed angles up to 0.5 deg outside a
     joint's range are clipped onto it
Outputs (one of --view, --out, --csv; --mot and --sto may be added to any, or given alone):
  --csv FILE     the columns of 'myoarm estimate' (see 'myoarm estimate --help'), one row
                 per grid sample, SI units (s, rad, rad/s, rad/s^2, N.m, m, N)
  --mot FILE     OpenSim motion of the measured coordinates (the smoothed angles the
                 estimate used), columns time and one per joint named after it, degrees
  --sto FILE     OpenSim storage of the states, with the state paths of the model
                 'myoarm export osim' writes: /jointset/<J>/<J>/value and /speed (rad,
                 rad/s), /forceset/<M>/activation and /forceset/<M>/fiber_length (m);
                 inDegrees=no. Open the model in OpenSim, then the .mot (or the .sto)
                 to play the motion
  --missing      what --mot and --sto do with a sample where a value does not exist (a
                 gap, an infeasible muscle state): 'drop' leaves the row out, the header's
                 rowsLeftOut counts them (default: opensim.Storage, the GUI's reader,
                 stops at the first NaN, whatever its spelling); 'nan' writes NaN (read
                 by opensim.TimeSeriesTable)
  --out DIR      PNG frames DIR/frame_<ms>.png (time in whole ms, zero-padded to 4 digits,
                 as 'myoarm render'); a frame in an unbridged gap shows the last measured
                 pose greyed; --video also writes an MP4
  --view         a live window looping the replay in A, B, C (and --env); keys as in
                 'myoarm view' (space, arrows, 1/2/3, 0, G ghost, R, Esc)
Side files of a log (the torque cross-check, docs/formats.md), named after the output:
  <stem>-torque.csv, <stem>-torque.png, <stem>-torque.json beside --csv FILE (<stem> its
  name without the extension; else beside --sto, else --mot), or DIR/torque.csv, .png, .json
  with --out DIR; none with --view alone. They replace earlier ones of that name.
Inputs are never overwritten: no output may be LOG, the --arm or --env file or the log's
truth file, nor another output (e.g. --csv x.csv --sto x.csv, or --sto x-torque.json with
--csv x.csv). Limits (docs/formats.md, "Input limits"): a log at most 1 GiB and 2,000,000
cycles, a CSV or .mot at most 512 MiB and 12,000,000 rows; the grid at most 20,000,000
samples with --csv, --sto, --mot alone (made and written a chunk at a time, in flat memory),
1,000,000 with --view or --out (held whole). Everything is checked before the first file is
written; all files are written atomically."""


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "replay",
        help="run the offline estimator on a log, angle CSV or .mot; view, render or export it",
        description=(
            "Replay recorded or imported joint angles through the offline pipeline (uniform "
            "resample, gap handling, zero-phase Savitzky-Golay derivatives) and the muscle "
            "estimator, then show the result in a window (--view), render frames into a folder "
            "(--out), or write the 'myoarm estimate' CSV (--csv); --sto also writes the muscle "
            "states as an OpenSim storage file."
        ),
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    parser.add_argument("source", metavar="LOG", type=Path,
                        help="a myoarm log (JSONL), a t,q_<J>... CSV or an OpenSim .mot")
    parser.add_argument("--arm", metavar="NAME|FILE", default=SERVO_ARM, help=arm_help(SERVO_ARM))
    parser.add_argument("--env", metavar="A|B|C|FILE", default=None,
                        help="environment: A no gravity/no load, B gravity (-z, 9.8 m/s^2), C "
                        "gravity and a 1 kg load at the tip, or an environment TOML file "
                        "(default: the log's own environment when its metadata names A, B or C, "
                        f"else {FALLBACK_ENV})")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--view", action="store_true",
                      help="show the replay in a live window (needs a display)")
    mode.add_argument("--out", metavar="DIR", type=Path, default=None,
                      help="render PNG frames into DIR (created if missing), offscreen (EGL)")
    mode.add_argument("--csv", metavar="FILE", type=Path, default=None,
                      help="write the estimate CSV (the 'myoarm estimate' columns)")
    parser.add_argument("--sto", metavar="FILE", type=Path, default=None,
                        help="also write the estimated states as an OpenSim .sto (the state "
                        "paths of 'myoarm export osim')")
    parser.add_argument("--mot", metavar="FILE", type=Path, default=None,
                        help="also write the measured coordinates as an OpenSim .mot, degrees")
    parser.add_argument("--missing", choices=("drop", "nan"), default="drop",
                        help="--mot/--sto: leave a row with a missing value out (default) or "
                        "write NaN")
    parser.add_argument("--times", metavar="START:STOP:STEP", type=parse_times, default=None,
                        help="with --out: frame times in s, STOP inclusive; START/STOP may be "
                        f"empty (default: 0:T:{DEFAULT_STEP:g}, T the input's last time)")
    parser.add_argument("--size", metavar="WxH", type=parse_size, default=None,
                        help="with --out the image size, with --view the window size, in "
                        "pixels (default: 1280x720)")
    parser.add_argument("--video", metavar="FILE.mp4", type=Path, default=None,
                        help="with --out: also write the frames as an H.264 MP4 (needs even "
                        "WxH; 1/STEP frames per second, at least 1, at most "
                        f"{MAX_FPS:g})")
    parser.add_argument("--plots", action="store_true", help="with --out: " + PLOTS_HELP)
    add_estimator_argument(parser)
    parser.set_defaults(func=run)


def default_env(source) -> str:
    """The log's own environment when its metadata names A, B or C, else FALLBACK_ENV."""
    name = getattr(source, "environment", None)
    from myoarm.host.config import BUILTIN_ENVIRONMENTS

    return name if name in BUILTIN_ENVIRONMENTS else FALLBACK_ENV


def env_label(spec: str) -> str:
    from myoarm.host.config import environment_label

    return environment_label(spec)


def _check_arguments(args: argparse.Namespace) -> None:
    from myoarm.host.errors import InputError

    if not (args.view or args.out or args.csv or args.sto or args.mot):
        raise InputError("nothing to do: give one of --view, --out DIR or --csv FILE "
                         "(--mot FILE and --sto FILE may be added to any of them, or given "
                         "alone)")
    if args.out is None:
        for flag, value in (("--times", args.times), ("--video", args.video),
                            ("--plots", args.plots or None)):
            if value is not None:
                raise InputError(f"{flag} only applies with --out DIR")
        if args.size is not None and not args.view:
            raise InputError("--size only applies with --out DIR or --view")
    for path in (args.csv, args.sto, args.mot, args.video):
        if path is not None:
            check_output_file(path)
    check_distinct(named_outputs(args), [("LOG", args.source)])
    if args.out is not None:
        check_output_dir(args.out)
    if args.video is not None:
        width, height = args.size or DEFAULT_SIZE
        if args.video.suffix.lower() != ".mp4":
            raise InputError(f"--video: expected a .mp4 file name, got {str(args.video)!r}")
        if width % 2 or height % 2:
            raise InputError(f"--video needs an even width and height, got {width}x{height}")
    if not args.source.is_file():
        if args.source.is_dir():
            raise InputError(f"{args.source}: is a directory, expected a log, .csv or .mot")
        if not args.source.exists():
            raise FileNotFoundError(2, "No such file or directory", str(args.source))
        # a FIFO or a device: load_source says what it is (and never opens it)


def named_outputs(args: argparse.Namespace) -> list[tuple[str, Path]]:
    """The output files asked for on the command line, (option, path)."""
    return [(flag, path) for flag, path in (("--csv", args.csv), ("--sto", args.sto),
                                            ("--mot", args.mot), ("--video", args.video))
            if path is not None]


def check_all_outputs(args: argparse.Namespace, arm, env, source) -> None:
    """Every output, side files included, against each other and every input (the source,
    the arm and environment files, the log's truth file): before any work."""
    inputs = [("LOG", args.source)]
    inputs += [(what, Path(obj.source)) for what, obj in (("the --arm file", arm),
                                                           ("the --env file", env))
               if getattr(obj, "source", None) is not None]
    outputs = named_outputs(args)
    if source.log is not None:
        truth = source.log.metadata.emulator_truth
        if truth is not None:
            inputs.append(("the log's truth file", source.path.parent / truth))
        outputs += [(f"the torque cross-check's {kind}", path)
                    for kind, path in torque_check_paths(args).items()]
    if args.out is not None:
        outputs += folder_outputs("--out", args.out, frame_names(args.times, source))
    check_distinct(outputs, inputs)


def run(args: argparse.Namespace) -> int:
    from myoarm.host.config import load_arm, load_environment
    from myoarm.host.replay.pipeline import replay
    from myoarm.host.replay.sources import load_source

    _check_arguments(args)
    arm = load_arm(args.arm)
    source = load_source(args.source, arm)
    if source.ignored:
        print(f"{PROG}: note: {args.source}: ignoring {len(source.ignored)} columns that are "
              f"not joints of {arm.name}: {', '.join(source.ignored)}", file=sys.stderr)
    if source.log is not None and source.log.truncated:  # e.g. a run still being written
        print(f"{PROG}: warning: {args.source} is truncated ({source.log.truncation}); "
              "replaying up to its last complete cycle", file=sys.stderr)
    spec = args.env if args.env is not None else default_env(source)
    env = load_environment(spec)
    check_all_outputs(args, arm, env, source)
    if args.view:
        check_view_span(source)
    options = estimator_options(args)
    if not args.view and args.out is None:
        return _run_streamed(arm, env, source, options, args)
    states, extras = replay(arm, env, source, options=options)
    written = []
    if args.out is not None:
        written += render_replay(arm, states, extras, args.out, args.times, args.size,
                                 args.video, env_label(spec), plots=args.plots)
    if args.csv is not None:
        from myoarm.host.recording.estimate_csv import write_estimate_csv

        args.csv.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_estimate_csv(args.csv, arm, states))
    if args.mot is not None:
        from myoarm.host.recording.exchange import write_mot

        args.mot.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_mot(args.mot, arm, states.t, states.q, missing=args.missing))
    if source.log is not None:  # after the outputs that can fail (rendering needs OpenGL)
        written += write_torque_check(arm, env, source.log, args)
    if args.view:
        return view_replay(arm, source, spec, args.size or DEFAULT_SIZE, states, args.sto,
                           options)
    if args.sto is not None:
        written.append(_write_sto(args.sto, arm, states, args.missing))
    for path in written:
        print(path)
    return 0


def _run_streamed(arm, env, source, options, args: argparse.Namespace) -> int:
    """--csv, --sto, --mot without a window or frames: the grid a chunk at a time, in flat
    memory (myoarm.host.replay.pipeline); the same files and bytes as the whole-grid replay."""
    from myoarm.host.replay.pipeline import stream_replay

    paths = stream_replay(arm, env, source, options, csv=args.csv, sto=args.sto, mot=args.mot,
                          missing=args.missing)
    written = [paths[k] for k in ("csv", "mot") if k in paths]
    if source.log is not None:
        written += write_torque_check(arm, env, source.log, args)
    written += [paths["sto"]] if "sto" in paths else []
    for path in written:
        print(path)
    return 0


def torque_check_place(args: argparse.Namespace) -> tuple[Path, str] | None:
    """(folder, stem) of a log's torque cross-check, named after the output: DIR and "torque"
    with --out DIR, else the folder of --csv (or --sto, or --mot) and "<its stem>-torque";
    None with --view alone (the figures are printed)."""
    if args.out is not None:
        return args.out, "torque"
    for path in (args.csv, args.sto, args.mot):
        if path is not None:
            return path.parent, f"{path.stem}-torque"
    return None


def torque_check_paths(args: argparse.Namespace) -> dict[str, Path]:
    """The cross-check's files, by kind (csv, png, json); empty when none are written."""
    place = torque_check_place(args)
    if place is None:
        return {}
    folder, stem = place
    return {kind: folder / f"{stem}.{kind}" for kind in ("csv", "png", "json")}


def check_view_span(source) -> None:
    """The window animates the source from t = 0 at 200 frames/s: at most MAX_VIEW_SECONDS."""
    from myoarm.host.errors import InputError
    from myoarm.host.files.limits import MAX_VIEW_SECONDS

    last = float(source.t[-1])
    if last > MAX_VIEW_SECONDS:
        raise InputError(f"{source.path}: --view animates 0 … {last:g} s; at most "
                         f"{MAX_VIEW_SECONDS:g} s (docs/formats.md, \"Input limits\"): "
                         "use --csv or --out with --times")


def _pct(value: float) -> str:
    """A cross-check figure; NaN when no stretch of the motion could be compared (a log cut
    short in its motion, or too many missing samples)."""
    return f"{value:.1f} %" if math.isfinite(value) else "none (no stretch of the motion to " \
        "compare)"


def write_torque_check(arm, env, log, args: argparse.Namespace) -> list[Path]:
    """The torque cross-check of a replayed log (myoarm.host.crosscheck), in the files of
    `torque_check_paths` — against the emulator's truth when the log names one (sim runs
    record it)."""
    from myoarm.host.crosscheck import crosscheck_log, read_truth, write_crosscheck
    from myoarm.host.errors import InputError

    truth = None
    name = log.metadata.emulator_truth
    if name is not None and (log.path.parent / name).is_file():
        try:
            truth = read_truth(log.path.parent / name, arm)
        except InputError as err:  # damaged or cut short: the check goes on without it
            print(f"{PROG}: warning: the emulator's truth file is not used: {one_line(err)}",
                  file=sys.stderr)
    try:
        check = crosscheck_log(arm, env, log, truth)
    except InputError as err:  # e.g. a log without servo models: no check, say why
        print(f"{PROG}: note: no torque cross-check: {err}", file=sys.stderr)
        return []
    figures = "; ".join(
        f"{j}: servo {_pct(check.rms_servo_pct[j])}" + (
            f", emulator truth {_pct(check.rms_true_pct[j])}" if check.rms_true_pct else "")
        for j in check.joints)
    print(f"torque cross-check (RMS of ID torque minus the other, % of peak): {figures}",
          file=sys.stderr)
    place = torque_check_place(args)
    if place is None:
        return []
    paths = write_crosscheck(check, place[0], stem=place[1],
                             title=f"{log.path.name}: torque cross-check")
    return [paths["png"], paths["csv"], paths["json"]]


def _write_sto(path: Path, arm, states, missing: str = "drop") -> Path:
    from myoarm.host.recording.exchange import write_sto

    path.parent.mkdir(parents=True, exist_ok=True)
    return write_sto(path, arm, states, missing=missing)


def frame_names(times_arg, source) -> list[str]:
    """The frame files --out DIR gets at --times over the source (distinct, or InputError)."""
    from myoarm.host.animation.frame_sources import log_span
    from myoarm.host.errors import InputError

    start, stop, step = times_arg if times_arg is not None else (None, None, DEFAULT_STEP)
    names = [frame_name(t) for t in frame_times(start, stop, step, log_span(source)[1])]
    if len(set(names)) != len(names):
        raise InputError("--times: two frames fall on the same millisecond")
    return names


def render_replay(arm, states, extras, out: Path, times_arg, size, video_path,
                  env_name: str, plots: bool = False) -> list[Path]:
    """Render the replay's frames at --times into out/frame_<ms>.png (and the MP4)."""
    from myoarm.host.animation.frame_sources import frames_from_replay, log_span

    start, stop, step = times_arg if times_arg is not None else (None, None, DEFAULT_STEP)
    times = frame_times(start, stop, step, log_span(extras.source)[1])
    names = frame_names(times_arg, extras.source)
    frames = frames_from_replay(states, extras, times, arm=arm)
    fps = min(MAX_FPS, max(1.0, 1.0 / step))
    from myoarm.host.render.output import render_frames

    return render_frames(arm, frames, names, out, size or DEFAULT_SIZE, video_path, fps,
                         env_name, plots=plots)


def replay_animation(arm, source, spec: str, options=None):
    """The window's Animation: the source replayed in A, B, C (and the --env file), 200 frames/s
    (myoarm.host.animation.animations.build_log_animation); no ghost unless the source is a log."""
    import dataclasses

    from myoarm.host.animation.animations import DEFAULT_OPTIONS, build_log_animation
    from myoarm.host.config import load_environments

    envs, _ = load_environments(spec)
    animation = build_log_animation(arm, source, envs, options=options or DEFAULT_OPTIONS)
    if source.cmd_q is None:
        animation = dataclasses.replace(animation, ghosted=None)
    log = getattr(source, "log", None)  # a myoarm log: the HUD names where it differs
    arm_record = log.metadata.arm if log is not None else None
    own = getattr(source, "environment", None)
    return dataclasses.replace(animation, recorded=(
        own if own is not None and default_env(source) == own else None,
        arm_record.name if arm_record is not None else None))


def view_replay(arm, source, spec: str, size: tuple[int, int], states, sto: Path | None,
                options=None) -> int:
    """--view: build the animation, open the window (exit 2 when impossible), write --sto,
    loop until the window closes."""
    import sys

    from myoarm.host.render.window import Viewer, WindowError, open_window, say_shown

    animation = replay_animation(arm, source, spec, options)
    try:
        window = open_window(size, title="myoarm replay", vsync=True)
    except WindowError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    try:
        if sto is not None:
            print(_write_sto(sto, arm, states))
        Viewer(window, animation, env_label(spec), 0.0).run(shown=say_shown)
    finally:
        window.destroy()
    return 0
