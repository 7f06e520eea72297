"""Every example a user is shown runs as shown: the epilogs of `--help` (every subcommand),
README.md and docs/*.md (tests/doc_examples.py finds them).

Each help text and each `## ` section of a document is one session: a fresh folder in which
its examples run in order, as a reader typing them would (a later one reads what an earlier one
wrote). What a reader brings from an earlier section is made the way that section makes it, and
where an example needs servos it gets the emulator:

- `/dev/ttyUSB0` (or `/dev/ttyACM0`, a U2D2's other name) is the port `sim` (an emulator
  started by the command);
- `my-hardware.toml`, the reader's copy of the built-in hardware file, has its port set to
  `sim` (made with `myoarm configs copy hardware/xm430-pair` when the session has none yet);
  `my-arm.toml` given to `--arm` is `myoarm configs copy arm/servo-arm`'s when the session has
  none yet (docs/hardware.md#0-install makes both);
- `<run>` is the session's newest log in out/live (one is recorded with
  `myoarm live --no-view` first when there is none);
- a command that serves or shows a window until it is closed (`sim serve`, `view`,
  `replay --view`, `live` with its window) runs under a virtual X server until it is up (the
  pty's line; `window: open…` once a first frame is shown, and a second more of frames) and
  (live) its run has ended, then gets Ctrl-C;
- a hardware file the session wrote (e.g. by `configs from-lerobot`) has its port set to
  `sim` when a command takes it with `--hardware`;
- `my_koch.json`, a LeRobot calibration file, is written as LeRobot writes one for a Koch
  follower (tests/test_lerobot_calibration.py's) when an example reads it;
- a file or folder the repository ships as test data (tests/data: `arm26.osim`,
  `bam_xl330/`, …), named as a reader names their own copy, is copied into the session, and
  a `*` pattern is expanded as a shell would;
- `make TARGET` is checked with `make -n` in the checkout (the targets build the venv and
  run the whole suite, this test included; their myoarm commands are examples here too);
- a usage line such as `myoarm bench sim [--seconds S]` must name options the command has.
"""

from __future__ import annotations

import os
import re
import select
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from doc_examples import ROOT, Example, all_examples

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
EXAMPLES = all_examples()
SESSIONS = list(dict.fromkeys(example.session for example in EXAMPLES))
HARDWARE_COPY = "my-hardware.toml"
ARM_COPY = "my-arm.toml"
LEROBOT_CALIBRATION = "my_koch.json"
TIMEOUT_S = 900.0
UP_TIMEOUT_S = 240.0
SERVING = "/dev/"    # the first line of sim serve: the pty
SHOWN = "window: open"  # view and replay --view: the first frame is on the screen
LINGER_S = 1.0       # frames drawn after that line before Ctrl-C: a crash in them fails the test


def _env() -> dict[str, str]:
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("DISPLAY", None)
    return env


def _myoarm(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run([str(BIN / "myoarm"), *args], cwd=cwd, env=_env(), text=True,
                          capture_output=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, f"myoarm {shlex.join(args)}: {done.stderr[-2000:]}"
    return done


def _point_hardware_at_emulator(cwd: Path, name: str = HARDWARE_COPY) -> None:
    path = cwd / name
    text = path.read_text(encoding="utf-8")
    text, count = re.subn(r'(?m)^port = "[^"]*"', 'port = "sim"', text)
    assert count == 1, f"{path}: no port line to point at the emulator"
    path.write_text(text, encoding="utf-8")


def _newest_run(cwd: Path) -> Path | None:
    runs = sorted((cwd / "out" / "live").glob("*.jsonl"), key=lambda p: p.stat().st_mtime)
    return runs[-1] if runs else None


def _prepare(command: str, cwd: Path) -> list[str]:
    """The example's argv with the substitutions of the module docstring."""
    if HARDWARE_COPY in command and not (cwd / HARDWARE_COPY).exists() \
            and "configs copy" not in command:
        _myoarm(["configs", "copy", "hardware/xm430-pair", HARDWARE_COPY], cwd)
        _point_hardware_at_emulator(cwd)
    if re.search(rf"--arm\s+{re.escape(ARM_COPY)}(\s|$)", command) \
            and not (cwd / ARM_COPY).exists():
        _myoarm(["configs", "copy", "arm/servo-arm", ARM_COPY], cwd)
    for name in re.findall(r"--hardware\s+(\S+\.toml)", command):  # a file the session wrote
        if (cwd / name).is_file() and 'port = "sim"' not in (cwd / name).read_text("utf-8"):
            _point_hardware_at_emulator(cwd, name)
    if LEROBOT_CALIBRATION in command and not (cwd / LEROBOT_CALIBRATION).exists():
        import json

        from test_lerobot_calibration import CALIB

        (cwd / LEROBOT_CALIBRATION).write_text(json.dumps(CALIB, indent=4), encoding="utf-8")
    if "<run>" in command:
        if _newest_run(cwd) is None:
            _myoarm(["live", "--no-view"], cwd)
        run = _newest_run(cwd)
        command = re.sub(r"\S*<run>\S*", str(run.relative_to(cwd)), command)
    argv = shlex.split(re.sub(r"/dev/tty(USB|ACM)0", "sim", command).replace("~", str(Path.home())))
    return [word for arg in argv for word in _with_test_data(arg, cwd)]


DATA = ROOT / "tests" / "data"


def _with_test_data(word: str, cwd: Path) -> list[str]:
    """`word`, with the test data it names copied into cwd, and a * pattern expanded."""
    import shutil

    head = Path(word).parts[0] if word and not word.startswith("-") else ""
    if head and not (cwd / head).exists():
        shipped = next(DATA.rglob(head), None)
        if shipped is not None and shipped.is_dir():
            shutil.copytree(shipped, cwd / head)
        elif shipped is not None:
            shutil.copyfile(shipped, cwd / head)
    if "*" in word:
        return sorted(str(p.relative_to(cwd)) for p in cwd.glob(word)) or [word]
    return [word]


def _windowed(argv: list[str]) -> bool:
    words = set(argv)
    if "myoarm" not in argv[:3] and not argv[0].endswith("myoarm"):
        return False
    if "view" in words and "--screenshot" not in words:
        return True
    if "replay" in words and "--view" in words:
        return True
    return "live" in words and not words & {"--no-view", "--screenshot"}


def _until_up(argv: list[str], cwd: Path, up: str) -> str:
    """Start a command that runs until stopped (under a virtual X server when it opens a
    window); wait until `up` is in its output (and LINGER_S more for a window); Ctrl-C."""
    if up != SERVING and argv[0] != "xvfb-run":
        argv = ["xvfb-run", "-a", *argv]
    process = subprocess.Popen(argv, cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, start_new_session=True)
    fd = process.stdout.fileno()
    out = b""
    start = time.monotonic()

    def read(timeout_s: float) -> bytes:
        ready, _, _ = select.select([fd], [], [], timeout_s)
        return os.read(fd, 65536) if ready else b""

    try:
        while process.poll() is None:
            out += read(0.2)
            if up.encode() in out:
                if up == SHOWN:
                    lingered = time.monotonic() + LINGER_S
                    while process.poll() is None and time.monotonic() < lingered:
                        out += read(0.1)
                break
            waited = time.monotonic() - start
            assert waited < UP_TIMEOUT_S, f"not up after {UP_TIMEOUT_S:g} s: {out.decode()}"
        assert process.poll() is None, \
            f"exited {process.returncode}: {out.decode(errors='replace')[-2000:]}"
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    while chunk := read(0):
        out += chunk
    return out.decode(errors="replace")


def _synopsis_holds(argv_text: str) -> None:
    words = argv_text.split()
    command = [w for w in words[1:] if not w.startswith("[")][:2]
    help_text = _myoarm([*command, "--help"], ROOT).stdout
    for option in re.findall(r"\[(--[\w-]+)", argv_text):
        assert option in help_text, f"{argv_text}: myoarm {' '.join(command)} has no {option}"


def _run(example: Example, cwd: Path) -> None:
    command = example.command
    if command.startswith("make "):
        done = subprocess.run(["make", "-n", "-C", str(ROOT), *shlex.split(command)[1:]],
                              text=True, capture_output=True, timeout=60)
        assert done.returncode == 0, done.stderr
        return
    if " [" in command:
        _synopsis_holds(command)
        return
    argv = _prepare(command, cwd)
    if "sim" in argv and "serve" in argv:
        _until_up(argv, cwd, SERVING)
    elif _windowed(argv):
        before = _newest_run(cwd)
        out = _until_up(argv, cwd, "log: " if "live" in argv else SHOWN)
        if "live" in argv:
            assert _newest_run(cwd) != before, out
    else:
        done = subprocess.run(argv, cwd=cwd, env=_env(), text=True, capture_output=True,
                              timeout=TIMEOUT_S)
        assert done.returncode == 0, f"exit {done.returncode}: {done.stderr[-2000:]}"
    if (cwd / HARDWARE_COPY).exists() and 'port = "sim"' not in \
            (cwd / HARDWARE_COPY).read_text(encoding="utf-8"):
        _point_hardware_at_emulator(cwd)


# commands that run on the wall clock: servos (the emulator), a window, or a timed bench
WALL_CLOCK = ("live", "demo", "scan", "setup-servos", "view")


def _on_the_wall_clock(command: str) -> bool:
    if " [" in command:  # a usage line: checked, not run
        return False
    words = command.split()
    return ("<run>" in command or "--view" in words or "xvfb-run" in words
            or any(w in words[1:2] for w in WALL_CLOCK)
            or words[1:3] in (["sim", "serve"], ["bench", "sim"], ["bench", "bus"],
                              ["bench", "latency"]))


def _session_param(session: str):
    """A session with such a command is `realtime` (the serial tier); the others run beside
    the unit tests."""
    timed = any(_on_the_wall_clock(e.command) for e in EXAMPLES if e.session == session)
    return pytest.param(session, marks=[pytest.mark.realtime] if timed else [])


@pytest.mark.parametrize("session", [_session_param(s) for s in SESSIONS])
def test_examples_run_as_shown(session, tmp_path):
    failures = []
    for example in (e for e in EXAMPLES if e.session == session):
        try:
            _run(example, tmp_path)
        except (AssertionError, subprocess.TimeoutExpired) as err:
            failures.append(f"{example.where}: {example.command}\n    {err}")
    assert not failures, "\n".join(failures)


def test_examples_are_found():
    """The finder sees each kind of example (a finder that sees none would pass the above)."""
    wheres = {example.where.split(":")[0] for example in EXAMPLES}
    assert {"README.md", "docs/hardware.md", "myoarm fit-muscles --help",
            "myoarm configs --help", "myoarm export osim --help"} <= wheres
    assert "docs/hardware.md#9-first-run" in SESSIONS  # a document's section is a session
    commands = [example.command for example in EXAMPLES]
    assert "myoarm configs show env/B" in commands   # an epilog line, its description cut
    assert all("  " not in c and "&&" not in c and "#" not in c for c in commands), commands
