"""`myoarm import osim`: an OpenSim model read into an arm file (docs/formats.md, "Importing an
OpenSim model"; docs/method.md §20)."""

from __future__ import annotations

import argparse
import hashlib
import math
from pathlib import Path

from myoarm.host.cli.common import PROG, HelpFormatter, check_output_file, refuse_existing

TOLERANCE_M = 1e-4  # as host/muscles/path_fit.py (not imported: --help stays light)
DEFAULT_PEAK = 0.7  # --scale-to: room to 1 for tracking overshoot (docs/method.md §20)
DEFAULT_MOTION = "servo-demo"
DEFAULT_ENV = "B"
RATE_HZ = 200.0  # --scale-to: the motion sampled as `myoarm live` plays it
PATH_KINDS = ("auto", "polynomial", "spline")  # as host/muscles/path_fit.py's fit_any
STRENGTH_ESTIMATOR = "static-opt"  # the coupled problem (§14, eq. S1): muscles cross two joints

DESCRIPTION = """\
Read an OpenSim 4 model of a serial chain of revolute coordinates (OpenSim's arm26 and models
like it) and write it as an arm file: bodies (mass, centre of mass, full inertia), joints (axis,
position, range; named after their coordinates, so a .mot of the model replays on the arm), and
each Thelen2003Muscle with its figures (F0, optimal fiber length, tendon slack length,
pennation, maximum contraction velocity, activation bounds, the Thelen curve parameters) and its
path fitted as a function of the angles of the joints it crosses (--path-kind): a polynomial,
the lowest degree whose largest error in length and in moment arm on a grid between the fitted
points is within 1e-4 m, else the degree (up to 12) with the smallest error; or a
tensor-product cubic spline on a regular grid, its step halved along a joint until the largest
errors between the fitted points are within 1e-4 m (up to 257, 65, 17 points per joint for
one, two, three joints). A path that wraps round a surface has corners in its moment arm where
the wrapping starts, which no polynomial follows but a fine enough spline does; where
OpenSim's own length or moment arm jumps (its wrapping does at some poses) neither can. Each
fit's errors are printed and must be within --fit-tolerance, or the import is refused naming
the muscle: narrow the range (--range) or accept the error (--fit-tolerance). OpenSim's y-up
ground becomes our z-up world: our (x, y, z) = OpenSim's (z, x, y). The model's gravity is
reported, not written (an arm file has none: pass it as an environment, e.g. --env B).

Needs OpenSim 4.6 (pip install 'myoarm[osim]'). A constraint, a coordinate that is not a
rotation, a joint that is not one fixed axis, a branching tree, another muscle class or a
conditional or moving path point, or a path that is not a GeometryPath (a FunctionBasedPath,
as `myoarm export osim` writes) is refused with one line naming the component.

With --scale-to ARM (a built-in arm's name or an arm file: a planar arm, a fixed base joint then
as many moving joints as the model has, no actuators or point masses) the model is put on that
arm's links: the output has ARM's joints (their names, so its hardware file and motions work
unchanged), ranges, links and masses, and the model's muscles. OpenSim's Model.scale first
scales each moving body uniformly to ARM's link length, and ground (the first joint's place,
the attachments and wrap surfaces on it) by the first link's factor; mass distribution kept,
optimal fiber and tendon slack lengths following each path's change at the default pose, as
OpenSim scales them. The paths are then fitted as above over ARM's ranges, with q_model =
q_ARM (each model joint must turn about +x within 25°, like ARM's; a range beyond the model's
coordinate range is sampled in OpenSim all the same). For drawing, path points are turned
about x so that the model's first moving link lies along ARM's links (the base's measured from
the first joint, at the top of ARM's base link), and points inside ARM's thicker links moved
out to the muscle's side. Every F0 is then multiplied by one factor: the smallest at which the
most active muscle over --motion in --env at 200 Hz, estimated with static-opt, peaks at
--peak. The header states the factors, the angle mapping and the fits (docs/method.md §20).
"""

EPILOG = f"""\
example — OpenSim's arm26 (OpenSim 4.6 needs minimum activations of at least 0.01):
  {PROG} import osim arm26.osim --min-activation 0.01 --range r_shoulder_elev=-60:50 \\
      --fit-tolerance 0.002 --out arm26.toml
  {PROG} replay arm26_InverseKinematics.mot --arm arm26.toml --env B --estimator opensim-so \\
      --csv arm26.csv
example — arm26's muscles on the servo arm:
  {PROG} import osim arm26.osim --min-activation 0.01 --fit-tolerance 0.002 \\
      --name arm26-servo --scale-to servo-arm --out arm26-servo.toml
  {PROG} live --arm arm26-servo --estimator static-opt
"""


def _tolerance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a length in m, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a length in m > 0, got {text!r}")
    return value


def _activation(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an activation, got {text!r}") from None
    if not (math.isfinite(value) and 0.01 <= value < 1.0):
        raise argparse.ArgumentTypeError(f"expected an activation in [0.01, 1) (OpenSim 4.6's "
                                         f"lowest is 0.01), got {text!r}")
    return value


def _range(text: str) -> tuple[str, float, float]:
    name, _, span = text.partition("=")
    try:
        lo, hi = (float(x) for x in span.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COORDINATE=LOW:HIGH in degrees, e.g. "
                                         f"r_shoulder_elev=-90:90, got {text!r}") from None
    if not (name and math.isfinite(lo) and math.isfinite(hi) and -180.0 <= lo < hi <= 180.0):
        raise argparse.ArgumentTypeError(f"expected COORDINATE=LOW:HIGH with -180 ≤ LOW < "
                                         f"HIGH ≤ 180 degrees, got {text!r}")
    return name, math.radians(lo), math.radians(hi)


def _peak(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an activation, got {text!r}") from None
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise argparse.ArgumentTypeError(f"expected an activation in (0, 1), got {text!r}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("import", help="import a model from other tools (OpenSim)",
                            description="Import a model from other tools as an arm file.")
    kinds = parser.add_subparsers(dest="import_kind", metavar="FORMAT", required=True)
    osim = kinds.add_parser("osim", help="an OpenSim model (.osim) as an arm file",
                            description=DESCRIPTION, epilog=EPILOG,
                            formatter_class=HelpFormatter)
    osim.add_argument("model", metavar="MODEL.osim", type=Path, help="the OpenSim model")
    osim.add_argument("--out", metavar="ARM.toml", type=Path, required=True,
                      help="the arm file to write (an existing file only with --force)")
    osim.add_argument("--force", action="store_true", help="replace an existing --out")
    osim.add_argument("--min-activation", metavar="A", type=_activation,
                      help="raise every Thelen2003Muscle's minimum_activation and min_control "
                           "below A to A (OpenSim 4.6 refuses values below 0.01; the .osim is "
                           "not changed; default: refuse such a model, saying so)")
    osim.add_argument("--range", metavar="COORDINATE=LOW:HIGH", type=_range, action="append",
                      default=[], help="fit the paths over, and give the joint, this range in "
                                       "degrees instead of the coordinate's range in the model "
                                       "(repeatable)")
    osim.add_argument("--fit-tolerance", metavar="M", type=_tolerance, default=TOLERANCE_M,
                      help="largest path-fit error accepted, in length and in moment arm, m "
                           f"(default: {TOLERANCE_M:g})")
    osim.add_argument("--path-kind", choices=PATH_KINDS, default="auto",
                      help="auto: a polynomial where it meets 1e-4 m in length and moment arm, "
                           "else a spline where it does, else the one with the smaller largest "
                           "error; polynomial or spline: always that kind (default: auto)")
    osim.add_argument("--name", metavar="NAME",
                      help="the arm's name (default: the model's; with --scale-to, MODEL-on-ARM)")
    osim.add_argument("--scale-to", metavar="ARM", help="put the model's muscles on this "
                      "planar arm (a built-in name or a file), scaled to its links (see above)")
    osim.add_argument("--peak", metavar="A", type=_peak, default=None,
                      help=f"--scale-to: the most active muscle's peak activation "
                           f"(default: {DEFAULT_PEAK:g})")
    osim.add_argument("--motion", metavar="NAME|FILE", default=None,
                      help=f"--scale-to: the motion F0 is scaled on (default: {DEFAULT_MOTION})")
    osim.add_argument("--env", metavar="A|B|C|FILE", default=None,
                      help=f"--scale-to: its environment (default: {DEFAULT_ENV})")
    osim.set_defaults(func=run)


def _command(args) -> str:
    parts = [f"{PROG} import osim {args.model.name}"]
    if args.min_activation is not None:
        parts.append(f"--min-activation {args.min_activation:g}")
    parts += [f"--range {n}={math.degrees(lo):g}:{math.degrees(hi):g}"
              for n, lo, hi in args.range]
    if args.fit_tolerance != TOLERANCE_M:
        parts.append(f"--fit-tolerance {args.fit_tolerance:g}")
    if args.path_kind != "auto":
        parts.append(f"--path-kind {args.path_kind}")
    if args.name:
        parts.append(f"--name {args.name}")
    if args.scale_to:
        parts.append(f"--scale-to {args.scale_to}")
        for key, value in (("peak", args.peak), ("motion", args.motion), ("env", args.env)):
            if value is not None:
                parts.append(f"--{key} {value:g}" if key == "peak" else f"--{key} {value}")
    return " ".join(parts) + " --out " + args.out.name


def checked_header(args: argparse.Namespace, osim, arm) -> list[str]:
    """Print each path fit, refuse a fit beyond --fit-tolerance naming the muscle, and return
    the header's first lines: what made the file from what, the raised activation bounds."""
    from myoarm.host.config.osim_writer import HEADER_MARK, fit_lines
    from myoarm.host.errors import ConfigError
    from myoarm.host.recording.log import software_version

    for line in fit_lines(arm):
        print(f"path fit {line}")
    unmet = [m for m in arm.muscles
             if max(m.fit.length_error, m.fit.arm_error) > args.fit_tolerance]
    if unmet:
        m = max(unmet, key=lambda m: max(m.fit.length_error, m.fit.arm_error))
        narrow = "" if args.scale_to else "narrow them with --range, or "
        kind = (f"a polynomial of degree ≤ {m.fit.degree}" if m.fit.spline is None
                else "a cubic spline of up to 257, 65, 17 points per joint")
        raise ConfigError(args.model, f"forceset/{m.name}/path", f"a path {kind} fits within "
                          f"{args.fit_tolerance:g} m over the joints' ranges ({narrow}"
                          f"accept more with --fit-tolerance)",
                          f"{m.fit.length_error:.2e} m in length, "
                          f"{m.fit.arm_error:.2e} m in moment arm ({len(unmet)} muscles above)")
    digest = hashlib.sha256(args.model.read_bytes()).hexdigest()[:12]
    header = [f"{HEADER_MARK[2:]} (myoarm {software_version()['myoarm'] or 'unknown'}, "
              f"OpenSim {osim.__version__}) from {args.model.name} (sha256 {digest}).",
              f"Made with: {_command(args)}"]
    if arm.raised_activation:
        header.append(f"minimum_activation and min_control raised to {args.min_activation:g} "
                      f"(OpenSim 4.6's lowest) on {', '.join(arm.raised_activation)}.")
    return header


def run(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from myoarm.host.config.osim_import import ImportOptions, opensim_module, read_osim
    from myoarm.host.config.osim_writer import arm_text
    from myoarm.host.errors import ConfigError
    from myoarm.host.files.atomic import atomic_write

    check_output_file(args.out)
    refuse_existing(args.out, args.force)
    given = [k for k in ("peak", "motion", "env") if getattr(args, k) is not None]
    if args.scale_to is None and given:
        raise ConfigError(None, f"--{given[0]}", "--scale-to (it applies only there)",
                          "no --scale-to")
    if args.scale_to is not None and args.range:
        raise ConfigError(None, "--range", "no --range with --scale-to (the ranges are the "
                          f"arm's, {args.scale_to})", "--range " + args.range[0][0])
    osim = opensim_module()
    if args.scale_to is not None:
        return run_scaled(args, osim)
    options = ImportOptions(min_activation=args.min_activation,
                            ranges={n: (lo, hi) for n, lo, hi in args.range}, name=args.name,
                            path_kind=args.path_kind)
    with Progress(transient=True) as bar:
        task = bar.add_task("fitting paths", total=None)

        def progress(name: str, i: int, count: int) -> None:
            bar.update(task, total=count, completed=i, description=f"fitting {name}'s path")

        arm = read_osim(args.model, options, progress)
    unknown = sorted(set(options.ranges) - {j.name for j in arm.joints})
    if unknown:
        raise ConfigError(None, "--range", "a coordinate of the model "
                          f"({', '.join(j.name for j in arm.joints)})", repr(unknown[0]))
    header = checked_header(args, osim, arm)
    text = arm_text(arm, header, f"{arm.name}, imported from the OpenSim model "
                                 f"{args.model.name}: {len(arm.joints)} moving joints, "
                                 f"{len(arm.muscles)} muscles")
    with atomic_write(args.out) as fh:
        fh.write(text)
    print(f"wrote {args.out} (arm {arm.name!r}); use it with --arm {args.out}")
    return 0


def run_scaled(args: argparse.Namespace, osim) -> int:
    """--scale-to: the model scaled onto the arm's links, F0 by one factor (docs/method.md §20,
    "Scaled onto another arm"; host/config/osim_scale.py)."""
    from rich.progress import Progress

    from myoarm.host.config import load_arm, load_environment, load_motion, resolve
    from myoarm.host.config.osim_import import ImportOptions, read_osim
    from myoarm.host.config.osim_scale import check_target, ranges_for, scaled_arm, scaled_text
    from myoarm.host.config.osim_writer import fit_lines
    from myoarm.host.dynamics.motion import motion_samples, sample_times
    from myoarm.host.files.atomic import atomic_write
    from myoarm.host.muscles.estimator import EstimatorOptions
    from myoarm.host.muscles.strength import common_factor

    target = load_arm(args.scale_to)
    check_target(target, target.source)
    peak = DEFAULT_PEAK if args.peak is None else args.peak
    motion_name = args.motion or DEFAULT_MOTION
    env_name = args.env or DEFAULT_ENV
    env = load_environment(env_name)
    motion = load_motion(resolve("motion", motion_name), target)
    lengths = tuple(link.length for link in target.links[1:])
    options = ImportOptions(min_activation=args.min_activation, link_lengths=lengths)
    geometry = read_osim(args.model, options, fit=False)
    options = ImportOptions(min_activation=args.min_activation, link_lengths=lengths,
                            ranges=ranges_for(target, geometry, target.source),
                            path_kind=args.path_kind)
    with Progress(transient=True) as bar:
        task = bar.add_task("fitting paths", total=None)

        def progress(name: str, i: int, count: int) -> None:
            bar.update(task, total=count, completed=i, description=f"fitting {name}'s path")

        model = read_osim(args.model, options, progress)
    header = checked_header(args, osim, model)
    name = args.name or f"{model.name}-on-{target.name}"
    unit = scaled_arm(target, model, name)
    description = (f"{target.name}'s links and joints with the {len(model.muscles)} muscles of "
                   f"the OpenSim model {args.model.name}, scaled to them")
    trial = load_arm(args.out, text=scaled_text(unit, [], description))
    t = sample_times(motion.duration, RATE_HZ)
    what = f"the motion {motion_name!r} in env {env_name}"
    factor = common_factor(trial, env, (t, *motion_samples(motion, t)), peak,
                           EstimatorOptions(estimator=STRENGTH_ESTIMATOR), what)
    arm = scaled_arm(target, model, name, factor)
    factors = ", ".join(f"{link.name} × {f:.6g}" for link, f in
                        zip(model.links[1:], model.scale_factors, strict=True))
    header += [
        f"Scaled onto the arm {target.name!r} ({target.source.name}): its joints, ranges, links "
        "and masses;",
        f"OpenSim's Model.scale first scaled the bodies uniformly to its links' lengths "
        f"({factors}; ground, with the first joint and the attachments on it, × "
        f"{model.scale_factors[0]:.6g} as the first link).",
        "Joint angles: " + ", ".join(f"{jm.name} = {jt.name}" for jm, jt in
                                     zip(model.joints, target.joints[1:], strict=True))
        + " (same sign: both turn the distal link about +x).",
        f"Path points turned by {math.degrees(arm.theta):.4g}° about x into the links' frames "
        "(the base's measured from the first moving joint, at the top of the base link).",
        f"Every F0 is the scaled model's × {factor:.6g}: over {what} at {RATE_HZ:g} Hz, with "
        f"--estimator {STRENGTH_ESTIMATOR}, the most active muscle peaks at a = {peak:g}.",
        "",
        "Path fits (largest error on the check grid between the fit's points), over the ranges:",
        *(f"  {line}" for line in fit_lines(model)),
        "Units are in the key names (docs/formats.md).",
    ]
    with atomic_write(args.out) as fh:
        fh.write(scaled_text(arm, header, description))
    print(f"wrote {args.out} (arm {name!r}, F0 × {factor:.4g}); use it with --arm {args.out}")
    return 0
