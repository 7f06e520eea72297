"""An OpenSim muscle's figures and its path's samples, for the importer (osim_import.py): the
arm-file keys of a Thelen2003Muscle, the joints its path crosses, and its length and moment
arms from OpenSim on the fit and check grids over those joints' ranges."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from myoarm.host.errors import ConfigError

MUSCLE_CLASSES = ("Thelen2003Muscle",)  # Millard2012EquilibriumMuscle: its curves not yet


def muscle_figures(osim, muscle) -> dict[str, float | str]:
    """The arm-file keys of one Thelen2003Muscle (SI; angles in degrees)."""
    m = osim.Thelen2003Muscle.safeDownCast(muscle)
    return {
        "max_isometric_force_n": m.getMaxIsometricForce(),
        "optimal_fiber_length_m": m.getOptimalFiberLength(),
        "tendon_slack_length_m": m.getTendonSlackLength(),
        "pennation_deg": math.degrees(m.getPennationAngleAtOptimalFiberLength()),
        "max_contraction_velocity_l0_per_s": m.getMaxContractionVelocity(),
        "curves": "thelen2003",
        "fmax_tendon_strain": m.get_FmaxTendonStrain(),
        "fmax_muscle_strain": m.get_FmaxMuscleStrain(),
        "kshape_active": m.get_KshapeActive(),
        "kshape_passive": m.get_KshapePassive(),
        "af": m.get_Af(),
        "flen": m.get_Flen(),
        "fv_linear_extrap_threshold": m.get_fv_linear_extrap_threshold(),
        "max_pennation_deg": math.degrees(m.getMaximumPennationAngle()),
        "min_activation": m.getMinControl(),  # what OpenSim's static optimisation bounds a by
        "max_activation": m.getMaxControl(),
    }


def _bodies(osim, muscle) -> set[str]:
    """The bodies the path is fixed to: its points' and its wrap surfaces'."""
    geometry = osim.GeometryPath.safeDownCast(muscle.getPath())
    points = geometry.getPathPointSet()
    names = {points.get(i).getParentFrame().findBaseFrame().getName()
             for i in range(points.getSize())}
    wraps = geometry.getWrapSet()
    for i in range(wraps.getSize()):
        names.add(wraps.get(i).getWrapObject().getFrame().findBaseFrame().getName())
    return names


def path_sampler(path: Path, model, state, chain, muscle, joints):
    """(crossed joint indices, sample): the joints between the path's most proximal and most
    distal body, and sample(q (N, d)) → (lengths (N,), moment arms (N, d)) as OpenSim computes
    them at those joints' angles (the others at 0)."""
    import opensim as osim  # only called once osim_import has found it

    order = ["ground"] + [j.getChildFrame().findBaseFrame().getName() for j in chain]
    at = sorted(order.index(b) for b in _bodies(osim, muscle))
    crossed = list(range(at[0], at[-1]))  # joint k moves order[k + 1] against order[k]
    if not crossed:
        raise ConfigError(path, f"forceset/{muscle.getName()}", "a path across a joint",
                          f"a path on {order[at[0]]} alone")
    coords = [chain[k].get_coordinates(0) for k in crossed]

    def sample(q):
        lengths = np.empty(len(q))
        arms = np.empty((len(q), len(coords)))
        for n, values in enumerate(q):
            for c, v in zip(coords, values, strict=True):
                c.setValue(state, float(v), False)
            model.realizePosition(state)
            lengths[n] = muscle.getLength(state)
            for k, c in enumerate(coords):
                arms[n, k] = muscle.computeMomentArm(state, c)
        return lengths, arms

    return crossed, sample
