"""One `myoarm live` run, from configuration files to a closed log: what the CLI and the
tests call. Everything that can be refused is refused before the bus is opened."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import errno
import math
import os
import select
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from myoarm.firmware_profiles import load_profile
from myoarm.host.bus.bus import open_bus
from myoarm.host.bus.sdk import BusError
from myoarm.host.bus.servos import ArmServos
from myoarm.host.config import builtin_file, load_arm, load_environment, load_motion
from myoarm.host.config.hardware import Hardware, load_hardware, sim_hardware
from myoarm.host.dynamics.motion import motion_range, with_duration
from myoarm.host.errors import InputError
from myoarm.host.live.feasibility import require_feasible
from myoarm.host.live.loop import LiveOptions, LiveResult, Stopped, run_live
from myoarm.host.model import Motion
from myoarm.host.recording.log import LogWriter, software_version
from myoarm.host.recording.metadata import (
    ConfigRecord,
    EnvironmentRecord,
    MotionRecord,
    RunMetadata,
    SoftwareRecord,
)

DEFAULT_LIVE_MOTION = builtin_file("motion", "servo-demo")
DEFAULT_LIVE_ARM = builtin_file("arm", "servo-arm")  # muscles fitted to the servo arm
MAX_WIRE_FRACTION = 0.8  # a cycle may fill at most this much of the wire's time

# Exit statuses of `myoarm live` (and the demo's run); docs/hardware.md, step 9, lists them.
EXIT_COMPLETED = 0
EXIT_RUN_FAILED = 1  # a hardware error, the bus watchdog, a lost port
EXIT_REFUSED = 2  # bad input: nothing moved (host/cli/main.py's status for user errors)
EXIT_FILE_ERROR = 3  # the log or the emulator's truth file could not be written
EXIT_TORQUE_UNCONFIRMED = 4  # a servo did not confirm its torque off: before every other
EXIT_INTERRUPTED = 130

# What a full disk, a read-only file system or a missing permission say (os.strerror): a write
# failing with one of them is the file's fault, not the bus's.
FILE_ERRNOS = (errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT)
EMULATOR_EXIT_WAIT_S = 1.0  # a lost emulator pty: how long its child may take to exit
EMULATOR_STDERR_BYTES = 4096  # of its last words, what is read (the tail is kept)
TORQUE_ADVICE = ("the torque may still be on: keep clear of the arm, switch the servos' supply "
                 "off, then check the cable and the servos (myoarm scan)")


class RunFileError(OSError):
    """A file of the run (the log, the emulator's truth file) could not be created or written:
    disk full, read-only file system, no permission. str() names the file."""

    def __str__(self) -> str:
        return f"{self.filename}: {self.strerror}" if self.filename else str(self.strerror)


@dataclass(frozen=True)
class LiveRequest:
    hardware: str | None = None
    sim: bool = True
    port: str | None = None
    baud: int | None = None
    arm: str | None = None
    env: str = "B"
    motion: str | None = None
    rate_hz: float = 200.0
    duration_s: float | None = None
    log: Path = Path("out/live/live.jsonl")
    sim_args: tuple[str, ...] = ()  # extra `myoarm sim serve` options (tests: faults, seed)
    estimator: str = "thesis"  # what the live view estimates with ("thesis", "static-opt")


@dataclass
class LiveOutcome:
    result: LiveResult
    log: Path
    hardware: Hardware
    file_error: str | None = None  # "<file>: <why>" when the log or truth file was not written
    emulator_gone: bool = False  # the emulator child had exited: no servo holds a torque

    @property
    def torque_confirmed(self) -> bool:
        return all(self.result.torque_off.values())

    @property
    def exit_status(self) -> int:
        """The run's exit status (the EXIT_* above): an unconfirmed torque-off first — unless
        the emulator has exited, when there is no servo left to hold one."""
        stopped = self.result.stopped_by
        if not self.torque_confirmed and not self.emulator_gone:
            return EXIT_TORQUE_UNCONFIRMED
        if self.file_error is not None:
            return EXIT_FILE_ERROR
        if stopped == "completed":
            return EXIT_COMPLETED
        if stopped.startswith(("SIGINT", "SIGTERM", "window closed")):
            return EXIT_INTERRUPTED
        return EXIT_RUN_FAILED


def truth_path(log: Path) -> Path:
    """The emulator's truth file of a sim run: <log stem>.truth.csv beside the log."""
    log = Path(log)
    return log.with_name(f"{log.stem}.truth.csv")


def cycle_bytes(dof: int) -> int:
    """Wire bytes of one cycle: sync write of dof goals (4 B), sync read request, dof replies
    of present current + velocity + position (10 B)."""
    sync_write = 12 + dof * 5 + 2
    sync_read = 12 + dof + 2
    return sync_write + sync_read + dof * (11 + 10)


def max_rate_hz(dof: int, baud: int) -> float:
    return MAX_WIRE_FRACTION * baud / (10 * cycle_bytes(dof))


def _sim_serve_args(hardware: Hardware, env: str, arm_path: str | None,
                    extra: tuple[str, ...]) -> list[str]:
    servos = ",".join(f"{j.servo_id}:{j.model}" for j in hardware.joints)
    args = ["--servos", servos, "--baud", str(hardware.baud), "--env", env]
    if arm_path:
        args += ["--arm", arm_path]
    return args + list(extra)


def _metadata(arm, env, motion, hardware, connect_report, request, baud) -> RunMetadata:
    def text(path):
        return Path(path).read_text() if path else None

    def where(path):
        return str(path) if path else None

    return RunMetadata(
        joints=tuple(arm.joint_names),
        rate_hz=request.rate_hz,
        arm=ConfigRecord(arm.name, where(arm.source), text(arm.source)),
        environment=EnvironmentRecord(env.name, tuple(env.gravity), env.payload_mass,
                                      where(env.source)),
        motion=MotionRecord(motion.name, where(motion.source), text(motion.source),
                            motion.duration),
        hardware=ConfigRecord(hardware.name, where(hardware.source), text(hardware.source)),
        servos=connect_report,
        backend="sim" if request.sim else "serial",
        baud=baud,
        start_utc=dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"),
        start_monotonic=time.monotonic(),
        software=SoftwareRecord(**software_version()),
    )


def _check_limits(hardware: Hardware, motion: Motion) -> None:
    """Refuse a motion that leaves a joint's commanded range, before the bus is opened
    (motion_range: eq. 25's two ends, a Fourier series sampled densely)."""
    import math

    lows, highs = motion_range(motion)
    for j, lo, hi in zip(hardware.joints, lows, highs, strict=True):
        for angle in (float(lo), float(hi)):
            if not j.lower - 1e-9 <= angle <= j.upper + 1e-9:
                raise InputError(
                    f"{motion.source or motion.name}: {j.joint} goes to {math.degrees(angle):.1f}°,"
                    f" outside its limits [{math.degrees(j.lower):.1f}°, "
                    f"{math.degrees(j.upper):.1f}°] in {hardware.source or hardware.name}")


@dataclass(frozen=True)
class _Prepared:
    """A request that has passed every check, ready for the bus."""

    arm: object
    env: object
    motion: Motion
    hardware: Hardware
    profiles: list
    url: str
    baud: int
    sim_args: list[str]
    truth: Path | None  # the emulator's truth file
    own_truth: bool  # … named by this session, beside the log (not a test's --truth)


def run_session(request: LiveRequest, out: TextIO, *, on_cycle=None,
                stop=None) -> LiveOutcome:
    """One run. on_cycle(record) after every cycle and `stop` (a loop.StopRequest) as in
    loop.run_live. A log or truth file that cannot be written before the run is a
    RunFileError; during it, the run stops (torque off) and outcome.file_error says why."""
    run = _prepare(request)
    try:
        return _run_on_bus(request, run, out, on_cycle, stop)
    except BaseException:
        if run.own_truth and not Path(request.log).exists():  # a truth file without its log
            with contextlib.suppress(OSError):
                run.truth.unlink()
        raise


def _prepare(request: LiveRequest) -> _Prepared:
    """Everything that can be refused, refused before the bus is opened."""
    if Path(request.log).exists():  # before the emulator writes its truth file beside it
        raise InputError(f"{request.log}: a log is already there (not overwriting it)")
    arm = load_arm(request.arm or DEFAULT_LIVE_ARM)
    env = load_environment(request.env)
    motion = load_motion(request.motion or DEFAULT_LIVE_MOTION, arm)
    if request.duration_s is not None:  # the same motion, stretched or squeezed to S seconds
        if not (math.isfinite(request.duration_s) and request.duration_s > 0):
            raise InputError(f"--duration: expected a finite number of seconds > 0, got "
                             f"{request.duration_s}")
        motion = with_duration(motion, float(request.duration_s))
    if not (math.isfinite(request.rate_hz) and request.rate_hz > 0):
        raise InputError(f"--rate: expected a finite number of Hz > 0, got {request.rate_hz}")
    if request.hardware:
        hardware = load_hardware(request.hardware, arm)
    else:
        hardware = sim_hardware(arm, baud=request.baud or 1_000_000)
    baud = request.baud or hardware.baud
    profiles = [load_profile(j.model) for j in hardware.joints]
    limit = max_rate_hz(arm.dof, baud)
    if request.rate_hz > limit:
        raise InputError(f"--rate: {request.rate_hz:g} Hz needs more than {MAX_WIRE_FRACTION:.0%} "
                         f"of the wire at {baud} bit/s; at most {limit:.0f} Hz "
                         f"({cycle_bytes(arm.dof)} bytes a cycle)")
    _check_limits(hardware, motion)
    require_feasible(arm, env, motion, profiles, rate_hz=request.rate_hz)
    url = "sim" if request.sim else (request.port or hardware.port)
    extra = tuple(request.sim_args)
    _require_writable(Path(request.log))  # every check before this has passed
    truth = _given_truth(extra)  # a test's own, or none
    own_truth = request.sim and truth is None
    if own_truth:  # the emulator's true state, beside the log
        truth = truth_path(request.log).resolve()
        extra += ("--truth", str(truth))
    sim_args = _sim_serve_args(hardware, request.env, str(arm.source), extra)
    return _Prepared(arm, env, motion, hardware, profiles, url, baud, sim_args, truth,
                     own_truth)


def _run_on_bus(request: LiveRequest, run: _Prepared, out: TextIO, on_cycle,
                stop) -> LiveOutcome:
    hardware = run.hardware
    with _opened(run.url, run.baud, run.sim_args, run.truth) as bus:
        servos = ArmServos(bus, hardware)
        try:
            report = servos.connect()
        except BusError:  # the emulator may have died of its truth file meanwhile
            _raise_emulator_file_error(bus, run.truth)
            raise
        for warning in report.warnings:
            print(f"warning: {warning}", file=out)
        for note in servos.interpolate_goals(1.0 / request.rate_hz):
            print(f"note: {note}", file=out)
        print(f"{bus.kind} bus {bus.path} at {run.baud} bit/s: "
              + ", ".join(f"{j.joint} = ID {j.servo_id} {j.model}" for j in hardware.joints),
              file=out, flush=True)
        meta = _metadata(run.arm, run.env, run.motion, hardware, report, request, run.baud)
        if run.own_truth:  # in the log's folder
            meta = dataclasses.replace(meta, emulator_truth=run.truth.name)
        try:
            log = LogWriter(request.log, meta)
        except FileExistsError:
            raise
        except OSError as err:
            raise RunFileError(err.errno, f"{err.strerror}; nothing moved (the torque was "
                               "not turned on)", str(request.log)) from None
        guard = _LogGuard(log, lambda stopped_by: _emulator_end(bus, run.truth, stopped_by))
        options = LiveOptions(rate_hz=request.rate_hz, watchdog_ms=hardware.watchdog_ms,
                              **_recovery_options(run.arm, run.env, hardware, run.profiles))
        result = run_live(servos, run.motion, guard, options, on_cycle=on_cycle, stop=stop)
    if guard.stopped_by is not None:  # what the log's summary says too
        result.stopped_by = guard.stopped_by
    outcome = LiveOutcome(result, request.log, hardware, file_error=guard.file_error,
                          emulator_gone=guard.emulator_gone)
    if result.recovery:
        print(f"soft start: {result.recovery}", file=out)
    _print_result(outcome, request, out)
    return outcome


def _given_truth(extra: tuple[str, ...]) -> Path | None:
    """The --truth FILE among the emulator's extra options (a test's), if any."""
    for k, word in enumerate(extra[:-1]):
        if word == "--truth":
            return Path(extra[k + 1])
    return None


def _require_writable(log: Path) -> None:
    """Create the log's folder and make sure a file can be made in it, before the bus is
    opened: a read-only or forbidden folder is found before anything moves."""
    folder = log.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise RunFileError(err.errno, f"{err.strerror} (its folder cannot be written); "
                           "nothing moved", str(log)) from None


class _opened:
    """open_bus as a context manager that turns an emulator refusing its truth file at start
    (`myoarm sim serve` exits: "--truth FILE: No space left on device") into a RunFileError."""

    def __init__(self, url: str, baud: int, sim_args: list[str], truth: Path | None) -> None:
        self._args = (url, baud, sim_args)
        self._truth = truth
        self._cm = None

    def __enter__(self):
        from myoarm.sim.process import SimProcessError

        url, baud, sim_args = self._args
        try:
            self._cm = open_bus(url, baud, backend_args=sim_args)
        except SimProcessError as err:
            why = _file_reason(str(err))
            if why is None or self._truth is None:
                raise
            raise RunFileError(_ERRNO_OF[why], f"{why} (the emulator's truth file); nothing "
                               "moved", str(self._truth)) from None
        return self._cm.__enter__()

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


_ERRNO_OF = {os.strerror(e): e for e in FILE_ERRNOS}


def _file_reason(text: str) -> str | None:
    """The file error a message reports (os.strerror of FILE_ERRNOS), if any."""
    return next((why for why in _ERRNO_OF if why in text), None)


class _LogGuard:
    """The LogWriter as the loop sees it, a failed write turned into a stop: the loop then turns
    the torque off and ends as for a stop request. (Left alone, run_live lets the OSError out
    after the torque-off, the summary's write fails the same way and hides it, and no
    "stopped by" nor torque line is printed.) At the summary, `explain(stopped_by)` may put the
    cause in better words: (stopped_by, file error or None, whether the emulator exited)."""

    def __init__(self, log: LogWriter, explain) -> None:
        self._log = log
        self._explain = explain
        self.file_error: str | None = None  # "<file>: <why>"
        self.stopped_by: str | None = None
        self.emulator_gone = False

    def __getattr__(self, name: str):  # metadata, path, cycles …
        return getattr(self._log, name)

    def _failed(self, err: OSError) -> None:
        if self.file_error is None:
            self.file_error = f"{err.filename or self._log.path}: {err.strerror or err}"

    def write_cycle(self, rec) -> None:
        try:
            self._log.write_cycle(rec)
        except OSError as err:
            self._failed(err)
            raise Stopped() from None

    def write_summary(self, summary) -> None:
        summary = dict(summary)
        if self.file_error is not None:
            summary["stopped_by"] = f"log not written: {self.file_error}"
        else:
            summary["stopped_by"], self.file_error, self.emulator_gone = self._explain(
                summary["stopped_by"])
        self.stopped_by = summary["stopped_by"]
        try:
            self._log.write_summary(summary)
        except OSError as err:  # the disk filled up at the last line: the log ends without it
            self._failed(err)

    def close(self) -> None:
        try:
            self._log.close()
        except OSError as err:
            self._failed(err)


def _emulator_end(bus, truth: Path | None, stopped_by: str) -> tuple[str, str | None, bool]:
    """(stopped_by, file error, emulator exited) of a run on the emulator whose port was lost:
    when its child exited because it could not write its truth file, that is the cause."""
    sim = getattr(bus, "sim", None)  # sim.bus_backend.SimBus: the emulator's process
    if sim is None or not stopped_by.startswith("port lost"):
        return stopped_by, None, False
    status, words = _emulator_exit(sim)
    if status is None:  # still serving: it hung up its pty (an injected fault)
        return stopped_by, None, False
    why = _file_reason(words)
    if why is not None:
        where = truth if truth is not None else "its truth file"
        return (f"emulator truth file not written: {where}: {why} (the emulator exited with "
                f"status {status}, the port with it)", f"{where}: {why}", True)
    said = f": {words}" if words else ""
    return f"{stopped_by}; the emulator exited with status {status}{said}", None, True


def _raise_emulator_file_error(bus, truth: Path | None) -> None:
    """Raise a RunFileError if the emulator exited because its truth file could not be
    written (called on a bus error before the run: nothing has moved)."""
    sim = getattr(bus, "sim", None)
    if sim is None:
        return
    status, words = _emulator_exit(sim)
    why = _file_reason(words) if status is not None else None
    if why is not None:
        raise RunFileError(_ERRNO_OF[why], f"{why} (the emulator's truth file; the emulator "
                           f"exited with status {status}); nothing moved",
                           str(truth) if truth is not None else "the emulator's truth file")


def _emulator_exit(sim) -> tuple[int | None, str]:
    """(exit status, last line of its stderr without "myoarm: error: ") of the emulator's child
    once it has exited (it closes its pty first: give it EMULATOR_EXIT_WAIT_S); (None, "") while
    it runs."""
    deadline = time.monotonic() + EMULATOR_EXIT_WAIT_S
    while sim.returncode is None and time.monotonic() < deadline:
        time.sleep(0.02)
    status = sim.returncode
    if status is None:
        return None, ""
    # SimProcess keeps the child's stderr to itself (a pipe); read what is left of it
    stream = getattr(getattr(sim, "_proc", None), "stderr", None)
    text = b""
    if stream is not None and not stream.closed:
        fd = stream.fileno()
        end = time.monotonic() + 0.5
        while time.monotonic() < end and select.select([fd], [], [], 0.05)[0]:
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            text = (text + chunk)[-EMULATOR_STDERR_BYTES:]
    lines = [line.strip() for line in text.decode(errors="replace").splitlines() if line.strip()]
    last = lines[-1] if lines else ""
    last = last.removeprefix("myoarm: error: ")
    return status, "".join(c if c.isprintable() else "?" for c in last)[:300]


RECOVERY_HOLD_FACTOR = 1.5  # Goal PWM while coming off a stop: this much of the holding torque
RECOVERY_EXTRA = 0.1  # … plus this fraction of the stall torque, to move at all


def _recovery_options(arm, env, hardware: Hardware, profiles) -> dict:
    """The stops' margins per hardware joint, and the Goal PWM under which a joint resting past
    its limit is brought back: enough to hold the arm anywhere in its range with room to move,
    no more."""
    from myoarm.host.dynamics.statics import holding_torques

    need = dict(zip(arm.joint_names, holding_torques(arm, env), strict=True))
    margin = {jt.name: jt.stop_margin for jt in arm.joints}
    margins, pwm = [], []
    for j, prof in zip(hardware.joints, profiles, strict=True):
        margins.append(margin[j.joint])
        m = prof.motor
        frac = RECOVERY_HOLD_FACTOR * need[j.joint] / m.stall_torque + RECOVERY_EXTRA
        pwm.append(int(round(m.pwm_max * min(1.0, frac))))
    return {"stop_margin_rad": tuple(margins), "recovery_pwm": tuple(pwm)}


def _print_result(outcome: LiveOutcome, request: LiveRequest, out: TextIO) -> None:
    result = outcome.result
    s = result.summary(request.rate_hz)
    errors = ", ".join(f"{n} {kind}" for kind, n in s["bus_errors"].items()) or "none"
    causes = ", ".join(f"{n} {c}" for c, n in s["overrun_causes"].items() if n) or "none"
    print(f"{s['cycles']} cycles at {s['loop_hz']:.1f} Hz (asked {request.rate_hz:g} Hz), "
          f"jitter p50 {s['jitter_p50_ms']:.3f} ms, p99 {s['jitter_p99_ms']:.3f} ms; "
          f"overruns {s['overruns']} ({causes}); missing samples {s['missing_samples']}; "
          f"retries {s['retries']}; bus errors {errors}", file=out)
    off = ", ".join(f"{k}: {'off' if v else 'NOT CONFIRMED'}" for k, v in s["torque_off"].items())
    if outcome.emulator_gone and not outcome.torque_confirmed:
        off += " (the emulator has exited: no servo holds a torque)"
    print(f"stopped by: {s['stopped_by']}; torque {off}", file=out)
    if outcome.file_error is not None and outcome.file_error not in s["stopped_by"]:
        # the run ended, but its last line (the summary) could not be written
        print(f"log not complete: {outcome.file_error}", file=out)
    print(f"log: {request.log}", file=out, flush=True)
    if outcome.exit_status == EXIT_TORQUE_UNCONFIRMED:
        names = ", ".join(k for k, v in s["torque_off"].items() if not v)
        print(f"WARNING: torque-off not confirmed by {names}: {TORQUE_ADVICE}", file=out,
              flush=True)
