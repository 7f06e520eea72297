"""The distribution: a wheel built from the repository installs (not editable) into a fresh
virtual environment and works from a folder outside the repository — built-in configs and
firmware profiles come from the package, the emulator answers an SDK ping.

Slow (≈ 1 min: the build, and pip installing the dependencies, from its cache when it has
them); `pytest -m "not slow"` leaves it out, `make test` and CI run it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
PING = """
import sys
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler
port = PortHandler(sys.argv[1])
assert port.openPort() and port.setBaudRate(1000000)
for _ in range(5):  # a reply lost to a machine stall is retried, as a driver would
    model, result, error = PacketHandler(2.0).ping(port, 1)
    if result == COMM_SUCCESS:
        break
port.closePort()
print(model, result, error)
"""


def _sources(dest: Path) -> Path:
    """The repository's files (what a clone has) copied to `dest`: no venv, no build output."""
    try:
        listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                                capture_output=True, check=True).stdout.decode().split("\0")
    except (OSError, subprocess.CalledProcessError):
        pytest.fail("the wheel test needs a git checkout to know the repository's files")
    for name in filter(None, listed):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def _installed(tmp: Path) -> Path:
    """The bin folder of a fresh venv in `tmp` with the wheel installed."""
    tmp.mkdir()
    src = _sources(tmp / "src")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w",
                    str(tmp / "dist"), f"{src}{os.sep}"], check=True, cwd=tmp)
    (wheel,) = (tmp / "dist").glob("myoarm-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"myoarm"}, f"the wheel installs more than one top-level name: {tops}"
    assert "myoarm/configs/arm/miyabe1997.toml" in names
    assert "myoarm/firmware_profiles/XM430-W350.toml" in names
    venv.create(tmp / "venv", with_pip=True)
    bin_dir = tmp / "venv" / "bin"
    subprocess.run([bin_dir / "python", "-m", "pip", "install", "--quiet",
                    "--disable-pip-version-check", str(wheel)], check=True, cwd=tmp)
    return bin_dir


def _outside(tmp_path: Path) -> dict:
    # a working directory with nothing of the repository in it, and no path into it
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["HOME"] = str(tmp_path)  # no user site-packages either
    return env


def test_the_installed_wheel_works_from_outside_the_repository(tmp_path):
    """One test, so that one pytest-xdist worker builds and installs the wheel once (≈ 40 s)."""
    installed = _installed(tmp_path / "wheel")
    for check in (_estimate_from_outside_the_repository, _configs_by_name_and_copy,
                  _sim_serve_answers_a_ping_from_outside):
        outside = tmp_path / check.__name__.strip("_")
        outside.mkdir()
        check(installed, outside)


def _estimate_from_outside_the_repository(installed: Path, tmp_path: Path) -> None:
    run = subprocess.run([installed / "myoarm", "estimate", "--env", "B", "--motion", "thesis",
                          "--rate", "200", "--out", "est.csv"], cwd=tmp_path,
                         env=_outside(tmp_path), capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    rows = (tmp_path / "est.csv").read_text().splitlines()
    assert rows[0].startswith("t,q_J1,q_J2") and len(rows) == 1 + 201
    # the package, not the clone: the module files live in the venv
    where = subprocess.run([installed / "python", "-c",
                            "import myoarm.host.config as c; print(c.__file__, c.CONFIG_DIR)"],
                           cwd=tmp_path, env=_outside(tmp_path), capture_output=True, text=True)
    assert str(installed.parent) in where.stdout and str(ROOT) not in where.stdout


def _configs_by_name_and_copy(installed: Path, tmp_path: Path) -> None:
    env = _outside(tmp_path)
    listing = subprocess.run([installed / "myoarm", "configs"], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=60)
    assert listing.returncode == 0, listing.stderr
    for name in ("arm/miyabe1997", "env/B", "motion/servo-demo", "hardware/xm430-pair"):
        assert name in listing.stdout
    copy = subprocess.run([installed / "myoarm", "configs", "copy", "hardware/xm430-pair",
                           "mine.toml"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert copy.returncode == 0, copy.stderr
    assert (tmp_path / "mine.toml").read_text() == (
        ROOT / "configs" / "hardware" / "xm430-pair.toml").read_text()


def _sim_serve_answers_a_ping_from_outside(installed: Path, tmp_path: Path) -> None:
    env = _outside(tmp_path)
    serve = subprocess.Popen([installed / "myoarm", "sim", "serve", "--noise", "0"], cwd=tmp_path,
                             env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        port = serve.stdout.readline().strip()
        assert port.startswith("/dev/"), serve.stderr.read() if serve.poll() is not None else port
        ping = subprocess.run([installed / "python", "-c", PING, port], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=60)
        assert ping.returncode == 0, ping.stderr
        model, result, error = map(int, ping.stdout.split())
        assert (model, result, error) == (1020, 0, 0)  # XM430-W350, COMM_SUCCESS, no error
    finally:
        serve.terminate()
        serve.wait(10)
    assert serve.returncode == 0
