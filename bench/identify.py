"""`myoarm bench identify`: identify an arm unlike the nominal one from the servos alone, on the
emulator, and check what the fitted arm gives (docs/method.md §16; docs/performance.md).

One emulator (`myoarm sim serve --arm TRUE`) serves the servo arm as a real build: a servo's
body at the elbow (--point-kg), another forearm mass (--forearm-kg), and J2's servo with more
friction and a current offset than its profile. Against it, through the serial SDK as on real
servos: `myoarm live` plays identify.toml with the nominal arm, `myoarm identify` fits an arm
to that log, and `myoarm live` plays servo-demo with the fitted arm. The cross-check of that
last run gives the figures, for the fitted arm and, in the same run, the anchors: the nominal
arm with the current taken as torque alone (k · current, what the cross-check did before the
actuator model) and with the profiles' actuator figures, and the true arm file itself (the
measurement's floor).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import tempfile
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager as ContextManager
from pathlib import Path
from typing import Any

DESCRIPTION = ("identify a served arm unlike the nominal from identify.toml and check "
               "servo-demo with the fitted arm, on the emulator (about a minute)")

TARGET_TRUE_PCT = 5.0  # inverse dynamics of the fitted arm vs the emulator's true torque
TARGET_SERVO_PCT = 10.0  # the servos' torque through the fitted actuators vs inverse dynamics
TARGET_BASE_PCT = 5.0  # fitted base parameters vs the true arm's


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--point-kg", type=float, default=0.082, metavar="KG",
                        help="mass at the elbow end of L1 in the served arm, kg (default: "
                             "0.082, an XM430)")
    parser.add_argument("--forearm-kg", type=float, default=0.35, metavar="KG",
                        help="the served forearm's mass, kg (default: 0.35; nominal 0.5)")
    parser.add_argument("--seed", type=int, default=7, help="the emulator's noise seed")
    parser.add_argument("--keep", type=Path, metavar="DIR",
                        help="keep the logs, the truth, the arms and the report in DIR")


def true_arm_text(point_kg: float, forearm_kg: float) -> str:
    """The servo arm's file as a real build (module docstring)."""
    from myoarm.host.config import load_arm

    text = Path(load_arm("servo-arm").source).read_text(encoding="utf-8").replace(
        'name = "servo-arm"', 'name = "true-arm"', 1)
    parts = text.split("[[links]]")
    parts[2] = parts[2].replace(
        "mass_kg = 0.5\n", f"mass_kg = 0.5\npoint_masses = [{{ at_m = 0.20, mass_kg = "
        f"{point_kg:g} }}]\n", 1)
    parts[3] = parts[3].replace("mass_kg = 0.5\n", f"mass_kg = {forearm_kg:g}\n", 1)
    return ("[[links]]".join(parts) + '\n[[actuators]]\njoint = "J2"\n'
            "coulomb_friction_nm = 0.5\nviscous_friction_nm_s = 0.02\ncurrent_offset_a = 0.01\n")


@contextlib.contextmanager
def served_by_sim_serve(true_path: Path, truth_path: Path, seed: int) -> Iterator[str]:
    """`myoarm sim serve --arm TRUE --env B --truth TRUTH --seed SEED` on a pty: its port."""
    from myoarm.sim.process import SimProcess

    with SimProcess(["--arm", str(true_path), "--env", "B", "--truth", str(truth_path),
                     "--force", "--seed", str(seed)]) as sim:
        yield sim.port


def measure(folder: Path, point_kg: float, forearm_kg: float, seed: int = 7,
            serve: Callable[[Path, Path, int], ContextManager[str]] = served_by_sim_serve,
            ) -> dict[str, Any]:
    """Run the whole chain in `folder`; the figures (see run()). `serve(true arm file, truth
    file, seed)` serves the true arm in env B, recording its truth, and gives the bus port."""
    import numpy as np

    from myoarm.host.config import load_arm, load_environment
    from myoarm.host.config.arm_writer import identified_arm_text
    from myoarm.host.crosscheck.torque import crosscheck_log, read_truth
    from myoarm.host.dynamics.regressor import standard_parameters
    from myoarm.host.identify.fit import identify
    from myoarm.host.identify.report import write_report
    from myoarm.host.identify.runs import run_of_log
    from myoarm.host.live.session import LiveRequest, run_session
    from myoarm.host.live.stopped import StopCause
    from myoarm.host.model.arm import Actuator
    from myoarm.host.recording.reader import read_log

    folder.mkdir(parents=True, exist_ok=True)
    true_path = folder / "true.toml"
    true_path.write_text(true_arm_text(point_kg, forearm_kg), encoding="utf-8")
    truth_path = folder / "truth.csv"
    nominal = load_arm("servo-arm")
    fitted_path = folder / "fitted.toml"
    chatter = io.StringIO()
    with serve(true_path, truth_path, seed) as port:
        for motion, arm, log in (("identify", "servo-arm", "identify.jsonl"),
                                 ("servo-demo", None, "demo.jsonl")):
            if arm is None:  # the second run: with the arm just fitted
                ident = identify(nominal, [run_of_log(nominal, folder / "identify.jsonl")])
                text = identified_arm_text(
                    Path(nominal.source).read_text(encoding="utf-8"), ident.arm,
                    name="servo-arm-identified", description="identified by bench identify",
                    header=["Identified by `myoarm identify` (myoarm bench identify)"])
                fitted_path.write_text(text, encoding="utf-8")
                (folder / "report").mkdir(exist_ok=True)
                write_report(ident, folder / "report" / "identify.json",
                             folder / "report" / "current.png", fitted_path)
                arm = str(fitted_path)
            outcome = run_session(LiveRequest(sim=False, port=port, arm=arm, env="B",
                                              motion=motion, log=folder / log), chatter)
            if outcome.result.stopped_by.cause is not StopCause.COMPLETED:
                raise RuntimeError(f"the {motion} run stopped: {outcome.result.stopped_by}")
    env = load_environment("B")
    log = read_log(folder / "demo.jsonl")
    # the anchors: the nominal arm with the profiles' actuator figures, the nominal arm with
    # the current taken as torque alone (k · current, no actuator model), the served file
    bare = dataclasses.replace(nominal, actuators=tuple(
        Actuator(j, 0.0, 0.0, 0.0, 0.0) for j in nominal.moving))
    arms = {"fitted": load_arm(fitted_path), "nominal": nominal, "bare": bare,
            "true": load_arm(true_path)}
    checks = {label: crosscheck_log(arm, env, log, read_truth(truth_path, arm))
              for label, arm in arms.items()}
    want = ident.base.of(standard_parameters(load_arm(true_path)))
    got = ident.base.of(standard_parameters(load_arm(fitted_path)))
    base_err = 100.0 * (got / want - 1.0)
    joints = checks["fitted"].joints
    return {
        "bench": "identify", "point_kg": point_kg, "forearm_kg": forearm_kg, "seed": seed,
        "samples": ident.samples, "condition_number": ident.condition,
        "base_parameters": list(ident.base.names),
        "base_error_pct": [float(x) for x in base_err],
        "base_error_max_pct": float(np.max(np.abs(base_err))),
        **{f"rms_true_pct_{k}": {j: float(c.rms_true_pct[j]) for j in joints}
           for k, c in checks.items()},
        **{f"rms_servo_pct_{k}": {j: float(c.rms_servo_pct[j]) for j in joints}
           for k, c in checks.items()},
    }


def run(args: argparse.Namespace, console: Any) -> dict[str, Any]:
    from rich.table import Table

    if args.keep is not None:
        result = measure(args.keep, args.point_kg, args.forearm_kg, args.seed)
    else:
        with tempfile.TemporaryDirectory(prefix="myoarm-bench-identify-") as tmp:
            result = measure(Path(tmp), args.point_kg, args.forearm_kg, args.seed)
    joints = list(result["rms_true_pct_fitted"])
    table = Table(title=f"identify: served arm with {args.point_kg:g} kg at the elbow and a "
                        f"{args.forearm_kg:g} kg forearm; servo-demo with the fitted arm",
                  title_justify="left")
    table.add_column("% RMS of peak")
    for label in ("nominal k·i", "nominal", "fitted", "true (floor)"):
        table.add_column(label, justify="right")
    for kind, what in (("true", "ID vs truth"), ("servo", "servo vs ID")):
        for j in joints:
            table.add_row(f"{what}, {j}", *(f"{result[f'rms_{kind}_pct_{k}'][j]:.1f}"
                                            for k in ("bare", "nominal", "fitted", "true")))
    console.print(table)
    console.print("fitted base parameters vs the true arm's: " + ", ".join(
        f"{n} {e:+.1f} %" for n, e in zip(result["base_parameters"], result["base_error_pct"],
                                           strict=True))
        + f"  (condition number {result['condition_number']:.1f}, "
        f"{result['samples']} rows)")
    ok = (result["base_error_max_pct"] <= TARGET_BASE_PCT
          and all(v <= TARGET_TRUE_PCT for v in result["rms_true_pct_fitted"].values())
          and all(v <= TARGET_SERVO_PCT for v in result["rms_servo_pct_fitted"].values()))
    result["targets"] = {"base_pct": TARGET_BASE_PCT, "true_pct": TARGET_TRUE_PCT,
                         "servo_pct": TARGET_SERVO_PCT}
    result["pass"] = ok
    console.print(f"targets (base ≤ {TARGET_BASE_PCT:g} %, ID vs truth ≤ {TARGET_TRUE_PCT:g} %, "
                  f"servo vs ID ≤ {TARGET_SERVO_PCT:g} %): {'pass' if ok else 'FAIL'}")
    return result
