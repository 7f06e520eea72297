"""myoarm's host side. Importing it (the emulator and the benches import it too) points numba's
kernel cache at a folder named for the kernels' sources.

Why: numba reuses a cached kernel while the file that defines it is unchanged, even when a
kernel it calls, defined in another file, has changed; an edit or an upgrade would then run the
old code. The folder is named for a digest of every source file that uses numba, so any change
to one of them starts a fresh cache. NUMBA_CACHE_DIR, when set, is left as it is.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import sys
import time
from pathlib import Path

CACHE_PREFIX = "numba-"
_STALE_S = 24 * 3600  # another digest's folder unused this long is removed


def kernel_sources_digest(folders) -> str:
    """A digest of the contents of every .py file under `folders` that mentions numba."""
    h = hashlib.sha256()
    for folder in folders:
        for path in sorted(Path(folder).rglob("*.py")):
            data = path.read_bytes()
            if b"numba" in data:
                h.update(path.relative_to(folder).as_posix().encode() + b"\0" + data)
    return h.hexdigest()[:16]


def _package_folders() -> list[Path]:
    folders = [Path(__file__).parent]
    for name in ("myoarm.sim", "myoarm.bench"):
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            folders.extend(Path(p) for p in spec.submodule_search_locations)
    return folders


def _use_source_keyed_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    folders = _package_folders()
    root = folders[0] / "__pycache__"
    cache = root / f"{CACHE_PREFIX}{kernel_sources_digest(folders)}"
    os.environ["NUMBA_CACHE_DIR"] = str(cache)
    if "numba" in sys.modules:  # imported before us: its config has read the environment
        sys.modules["numba"].config.CACHE_DIR = str(cache)
    try:
        for old in root.glob(f"{CACHE_PREFIX}*"):
            if old != cache and time.time() - old.stat().st_mtime > _STALE_S:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:  # a read-only install: nothing to tidy
        pass


_use_source_keyed_cache()
