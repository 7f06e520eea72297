"""Shared test settings."""

import os

# Under pytest-xdist each worker has a core of its own: numba's parallel kernels with a thread per
# core would put two threads per core, and OpenMP's spinning waiters take CPU from the other
# worker. One thread each (children inherit it); test_cli's bench run uses every core.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# numba compiles on first call (cached afterwards): wall-clock deadlines would only measure that.
settings.register_profile("myoarm", deadline=None, max_examples=100)
settings.register_profile("ci", deadline=None, max_examples=200, derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "myoarm")


RENDER_SIZE = (320, 240)  # small frames keep the EGL tests fast (test_render's W, H)


@pytest.fixture(scope="module")
def gl():
    """An OpenGL context can be made (EGL); skipped only where none exists and CI is unset."""
    from myoarm.host.render.offscreen import RenderError, create_context

    try:
        create_context().release()
    except RenderError as exc:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"no OpenGL context (CI unset): {exc}")


@pytest.fixture(scope="module")
def renderer():
    """An offscreen EGL renderer; skipped only where no OpenGL exists and CI is unset."""
    from myoarm.host.render.offscreen import OffscreenRenderer, RenderError

    try:
        r = OffscreenRenderer(*RENDER_SIZE)
    except RenderError as exc:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"no OpenGL context (CI unset): {exc}")
    yield r
    r.release()


@pytest.fixture
def clock(monkeypatch):
    """A virtual clock that the host's live loop, servo driver and log writer keep time on
    for this test (tests/virtual_bus.py); an emulator made on it runs in-process."""
    from virtual_bus import virtual_time

    from myoarm.sim.virtual import VirtualClock

    c = VirtualClock()
    virtual_time(monkeypatch, c)
    return c


@pytest.fixture(scope="session")
def arm():
    """The thesis arm (configs/arm/miyabe1997.toml); an Arm is frozen, so one serves all."""
    from myoarm.host.config import DEFAULT_ARM, load_arm

    return load_arm(DEFAULT_ARM)


@pytest.fixture(scope="session")
def servo_arm():
    """The two-servo demonstrator arm (configs/arm/servo-arm.toml)."""
    from myoarm.host.config import load_arm

    return load_arm("servo-arm")


@pytest.fixture
def one_error(capsys):
    """Reads what a refused command printed on stderr, checking that it is the one line
    "myoarm: error: …" (the project's rule for bad input), and returns it."""
    def read() -> str:
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("myoarm: error:"), err
        return err
    return read


def pytest_collection_modifyitems(config, items):  # noqa: ARG001 - pytest's hook signature
    """Long tests first, so that pytest-xdist's workers do not end on one of them alone: the
    modules that hold `slow` tests before the others (each module's tests kept together and in
    order, for its fixtures; a module of slow tests only first of all), and the examples'
    sessions by their number of commands."""
    modules: dict[str, list] = {}
    for item in items:
        modules.setdefault(item.nodeid.split("::")[0], []).append(item)

    def session_size(item) -> int:
        session = item.callspec.params.get("session") if hasattr(item, "callspec") else None
        if session is None:
            return 0
        return -sum(1 for e in item.module.EXAMPLES if e.session == session)

    def rank(group) -> tuple[bool, bool]:  # a module of slow tests only first of all
        slow = [bool(i.get_closest_marker("slow")) for i in group]
        return not all(slow), not any(slow)

    ordered = sorted(modules.values(), key=rank)
    items[:] = [item for group in ordered
                for item in (sorted(group, key=session_size)
                             if group[0].nodeid.startswith("tests/test_examples.py") else group)]
