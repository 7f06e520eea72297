"""Run ROBOTIS' own Protocol 2.0 example scripts against `myoarm sim serve --bare`.

    python tests/sdk_examples.py PATH/TO/DynamixelSDK        (or: make sdk-examples SDK=PATH)

Each example runs unmodified but for its port (a temporary copy with '/dev/ttyUSB0' replaced by
the emulator's pty), against a fresh emulator serving two bare XM430-W350s with IDs 1 and 2 at
the baud rate the example itself sets, and is answered at its "press any key" prompts as a
person would. It passes when it prints what it prints on real servos and no communication or
packet error. The SDK's examples are not on PyPI and may not be copied into this repository, so
this is a script to run by hand on a checkout, not part of `make test` (docs/hardware.md).
"""

from __future__ import annotations

import argparse
import math
import os
import pty
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

EXAMPLES_DIR = Path("python/tests/protocol2_0")
ESC, SPACE, KEY = b"\x1b", b" ", b"a"
ERRORS = re.compile(r"\[TxRxResult\]|\[RxPacketError\]|failed|Failed|unavailable|Aborted")


@dataclass(frozen=True)
class Example:
    name: str
    expect: tuple[str, ...]  # regexes the output must contain
    presses: int = 2  # prompts answered with a key before ESC
    baud: int = 57600  # the rate the example opens the port at
    space_after_s: float | None = None  # press SPACE this long after its SPACE prompt
    models: tuple[str, ...] = field(default=("XM430-W350", "XM430-W350"))


EXAMPLES = (
    Example("ping", (r"\[ID:001\] ping Succeeded\. Dynamixel model number : 1020",), presses=0),
    Example("broadcast_ping", (r"\[ID:001\] model version : 1020", r"\[ID:002\] model version"),
            presses=0),
    Example("read_write", (r"\[ID:001\] GoalPos:4095  PresPos:40\d\d",
                           r"GoalPos:000  PresPos:0\d")),
    Example("sync_read_write", (r"\[ID:001\] GoalPos:4095  PresPos:40\d\d"
                                r"\s+\[ID:002\] GoalPos:4095",)),
    Example("bulk_read_write", (r"\[ID:001\] Present Position : 40\d\d"
                                r"\s+\[ID:002\] LED Value: 1",)),
    Example("fast_sync_read", (r"\[ID:001\] GoalPos:\d+\s+PresPos:\d+",), baud=1_000_000),
    Example("fast_bulk_read", (r"\[ID:001\] Present Position: \d+\s+\[ID:002\] LED Value: \d",),
            baud=1_000_000),
    Example("indirect_address", (r"\[ID:001\] GoalPos:\d+  PresPos:\d+  IsMoving:[01]",)),
    Example("clear_multi_turn", (r"Operating mode changed to extended position",
                                 r"Present Position has been reset\. : \d{1,4}\b"),
            presses=1, space_after_s=1.5),
    Example("reboot", (r"\[ID:001\] reboot Succeeded",), presses=1),
    Example("factory_reset", (r"\[ID:001\] factoryReset Success!",
                              r"\[ID:001\] Dynamixel Baudnum is now : \d"), presses=0),
)


def serve(myoarm: str, example: Example, link: Path) -> subprocess.Popen:
    servos = ",".join(f"{i + 1}:{m}" for i, m in enumerate(example.models))
    proc = subprocess.Popen(
        [myoarm, "sim", "serve", "--bare", "--servos", servos, "--baud", str(example.baud),
         "--link", str(link)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.readline()  # the device path: the emulator is listening
    return proc


def drive(script: Path, example: Example, timeout_s: float = 60.0) -> tuple[int, str]:
    """Run the example on a terminal of its own, answer its prompts, return (status, output)."""
    pid, fd = pty.fork()
    if pid == 0:  # the example reads keys from its terminal with termios, so it needs one
        os.execv(sys.executable, [sys.executable, str(script)])
    out, answered, deadline = b"", 0, time.monotonic() + timeout_s
    space_due: float | None = None  # when to press SPACE; inf once pressed
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # the example exited and closed its terminal
                chunk = b""
            if not chunk:
                break
            out += chunk
        if example.space_after_s is not None and space_due is None and b"Press SPACE" in out:
            space_due = time.monotonic() + example.space_after_s
        if space_due is not None and time.monotonic() >= space_due:
            os.write(fd, SPACE)
            space_due = math.inf
        while out.count(b"ress any key") > answered:
            answered += 1
            time.sleep(0.2)
            os.write(fd, KEY if answered <= example.presses else ESC)
    else:
        os.kill(pid, 9)
    _, code = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(code), out.decode(errors="replace")


def run(sdk: Path, example: Example, myoarm: str, work: Path) -> list[str]:
    """Run one example; return what went wrong (empty when it passed)."""
    source = (sdk / EXAMPLES_DIR / f"{example.name}.py").read_text()
    link = work / f"tty-{example.name}"
    script = work / f"{example.name}.py"
    script.write_text(source.replace("'/dev/ttyUSB0'", repr(str(link))))
    server = serve(myoarm, example, link)
    try:
        status, output = drive(script, example)
    finally:
        server.terminate()
        server.communicate(timeout=10)
    problems = [f"missing /{pattern}/" for pattern in example.expect
                if not re.search(pattern, output)]
    problems += [f"printed: {line.strip()}" for line in output.splitlines() if ERRORS.search(line)]
    if status != 0:
        problems.append(f"exit status {status}")
    if problems:
        problems.append("output:\n" + output)
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sdk", type=Path, help="a checkout of ROBOTIS-GIT/DynamixelSDK")
    parser.add_argument("--only", nargs="*", default=None, help="example names to run")
    args = parser.parse_args(argv)
    if not (args.sdk / EXAMPLES_DIR).is_dir():
        parser.error(f"{args.sdk / EXAMPLES_DIR}: no such folder (give a DynamixelSDK checkout)")
    myoarm = shutil.which("myoarm") or str(Path(sys.executable).with_name("myoarm"))
    failed = ran = 0
    with tempfile.TemporaryDirectory(prefix="sdk-examples-") as tmp:
        for example in EXAMPLES:
            if args.only and example.name not in args.only:
                continue
            started = time.monotonic()
            problems = run(args.sdk, example, myoarm, Path(tmp))
            verdict = "ok" if not problems else "FAILED"
            print(f"{example.name:18} {verdict:6} {time.monotonic() - started:5.1f} s", flush=True)
            for problem in problems:
                print("    " + problem.replace("\n", "\n    "))
            failed += bool(problems)
            ran += 1
    print(f"{ran - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
