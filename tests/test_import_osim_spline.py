"""`myoarm import osim --path-kind spline` (docs/method.md §20, docs/formats.md "Arm in 3-D"):
every muscle a spline, over one joint or two; the command in the header; and, where OpenSim's
path has no jump, its lengths and moment arms within 1e-4 m of OpenSim's at random poses."""

from __future__ import annotations

import numpy as np
import pytest
from arm26_osim import COORDINATES, OSIM, load

from myoarm.host.cli.main import main
from myoarm.host.config import load_arm
from myoarm.host.model.arm import SplinePath
from myoarm.host.muscles.paths import muscle_lengths_and_arms

SMOOTH = ("TRIlat", "TRImed", "BICshort", "BRA")  # OpenSim's TRIlong and BIClong jump


@pytest.mark.slow  # an import end to end: `make test`, not the unit tier
def test_every_path_a_spline_and_within_1e4_of_opensim(tmp_path, capsys):
    out = tmp_path / "a.toml"
    args = ["--min-activation", "0.01", "--range", "r_shoulder_elev=-60:50",
            "--fit-tolerance", "0.002", "--path-kind", "spline"]
    assert main(["import", "osim", str(OSIM), *args, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.count("cubic spline on") == 6, printed
    head = out.read_text().splitlines()[1]
    assert head.endswith(" ".join(["arm26.osim", *args, "--out", "a.toml"])), head
    arm = load_arm(out)
    assert all(isinstance(m.path, SplinePath) for m in arm.muscles)
    assert {len(m.path.shape) for m in arm.muscles} == {1, 2}
    rng = np.random.default_rng(11)
    q = rng.uniform(arm.lower, arm.upper, (40, 2))
    lengths, arms = muscle_lengths_and_arms(arm, q)
    model, state = load()
    coords = [model.getCoordinateSet().get(c) for c in COORDINATES]
    for n, qn in enumerate(q):
        for c, v in zip(coords, qn, strict=True):
            c.setValue(state, float(v), False)
        model.realizePosition(state)
        for k, m in enumerate(arm.muscles):
            if m.name not in SMOOTH:
                continue
            mus = model.getMuscles().get(m.name)
            assert abs(mus.getLength(state) - lengths[n, k]) <= 1e-4, (m.name, qn)
            for j, c in enumerate(coords):
                assert abs(mus.computeMomentArm(state, c) - arms[n, k, j]) <= 1e-4, (m.name, qn)
