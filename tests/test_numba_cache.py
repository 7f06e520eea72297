"""numba's kernel cache is keyed by the kernels' sources (host/__init__.py): numba alone
checks only the file that defines a kernel, so a change to a kernel it calls in another file
would run the old code from the cache."""

from __future__ import annotations

import os
import subprocess
import sys

from myoarm.host import CACHE_PREFIX, kernel_sources_digest


def test_the_digest_follows_the_files_that_use_numba(tmp_path):
    (tmp_path / "pkg").mkdir()
    kernel = tmp_path / "pkg" / "kernel.py"
    callee = tmp_path / "pkg" / "callee.py"
    other = tmp_path / "pkg" / "text.py"
    kernel.write_text("from numba import njit\nfrom pkg.callee import f\n")
    callee.write_text("from numba import njit\n@njit\ndef f(x):\n    return x\n")
    other.write_text("HELP = 'no kernels here'\n")
    before = kernel_sources_digest([tmp_path])
    assert kernel_sources_digest([tmp_path]) == before
    other.write_text("HELP = 'other words'\n")
    assert kernel_sources_digest([tmp_path]) == before  # no kernel changed: the cache stays
    callee.write_text("from numba import njit\n@njit\ndef f(x):\n    return 2 * x\n")
    assert kernel_sources_digest([tmp_path]) != before  # the callee changed: a fresh cache


def _cache_dir_seen(env: dict[str, str], first: str) -> str:
    code = f"{first}\nimport myoarm.host\nimport numba\nprint(numba.config.CACHE_DIR)"
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120, check=True)
    return done.stdout.strip()


def test_numba_uses_the_keyed_folder_imported_before_or_after(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    for first in ("", "import numba"):
        seen = _cache_dir_seen(env, first)
        assert os.path.basename(seen).startswith(CACHE_PREFIX), (first, seen)
    mine = str(tmp_path / "mine")
    assert _cache_dir_seen(dict(env, NUMBA_CACHE_DIR=mine), "") == mine  # the user's choice
