"""The servo emulator. Importing myoarm.host first keys numba's kernel cache to the sources
(host/__init__.py): the emulator's kernels call the host's."""

import myoarm.host  # noqa: F401
