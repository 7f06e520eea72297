"""The benchmarks (`myoarm bench NAME`). Importing myoarm.host first keys numba's kernel cache
to the sources (host/__init__.py)."""

import myoarm.host  # noqa: F401
