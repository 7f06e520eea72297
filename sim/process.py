"""The emulator in a child process (`myoarm sim serve`), driven through its control channel.

Used by the tests and by the host's bus factory: the host then opens `port` exactly as it
would open a real serial adapter.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

START_TIMEOUT_S = 60.0  # first start compiles the numba kernels (cached afterwards)
STDERR_TAIL_BYTES = 4096  # of the emulator's last words, what exit_report keeps


class SimProcessError(RuntimeError):
    pass


class SimProcess:
    """`with SimProcess(["--env", "A"]) as sim: PortHandler(sim.port) …`"""

    def __init__(self, args: Sequence[str] = (), *, start_timeout_s: float = START_TIMEOUT_S):
        # --with-parent: the emulator ends with us, even when we are killed (SIGKILL, OOM)
        cmd = [sys.executable, "-m", "myoarm.host.cli.main", "sim", "serve", "--with-parent",
               *args]
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            start_new_session=True,  # a Ctrl-C of the parent reaches it only through close()
        )
        self.args = list(args)
        line = self._readline(start_timeout_s)
        if not line:
            err = self._proc.stderr.read().decode(errors="replace").strip() if self._proc.poll() \
                is not None else "no device path within the start timeout"
            self.close()
            raise SimProcessError(f"myoarm sim serve {' '.join(args)}: {err}")
        self.port = line.strip()

    def _readline(self, timeout_s: float) -> str:
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        buf = b""
        while not buf.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0 or self._proc.poll() is not None and not select.select([fd], [], [], 0)[0]:
                return buf.decode()
            ready, _, _ = select.select([fd], [], [], min(left, 0.5))
            if ready:
                chunk = os.read(fd, 1)
                if not chunk:
                    return buf.decode()
                buf += chunk
        return buf.decode()

    def command(self, line: str, timeout_s: float = 5.0) -> dict:
        """Send one control command; returns its JSON answer."""
        if self._proc.poll() is not None:
            raise SimProcessError(f"the emulator has exited ({self._proc.returncode})")
        self._proc.stdin.write((line + "\n").encode())
        self._proc.stdin.flush()
        answer = self._readline(timeout_s)
        if not answer:
            raise SimProcessError(f"no answer to {line!r}")
        return json.loads(answer)

    def state(self) -> dict:
        return self.command("state")

    @property
    def returncode(self) -> int | None:
        return self._proc.poll()

    def exit_report(self, timeout_s: float = 1.0) -> tuple[int | None, str]:
        """(exit status, its last stderr line without "myoarm: error: ", control characters
        replaced) once the emulator has exited, waiting up to timeout_s for it (a lost pty: it
        closes the pty first); (None, "") while it still runs."""
        try:
            status = self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None, ""
        text = b""
        stream = self._proc.stderr
        if stream is not None and not stream.closed:
            fd = stream.fileno()
            while select.select([fd], [], [], 0.05)[0]:
                chunk = os.read(fd, 65536)
                if not chunk:
                    break
                text = (text + chunk)[-STDERR_TAIL_BYTES:]
        lines = [x.strip() for x in text.decode(errors="replace").splitlines() if x.strip()]
        last = lines[-1].removeprefix("myoarm: error: ") if lines else ""
        return status, "".join(c if c.isprintable() else "?" for c in last)[:300]

    def close(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, wait; returns the exit status (killed if it does not stop)."""
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            if stream:
                stream.close()
        return self._proc.returncode

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
