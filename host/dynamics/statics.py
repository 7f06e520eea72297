"""What the arm needs to hold still: the largest static joint torques over the joint ranges."""

from __future__ import annotations

import itertools

import numpy as np

from myoarm.host.dynamics.rnea import inverse_dynamics
from myoarm.host.model.arm import Arm, Environment

POINTS_PER_JOINT = 61  # a grid of the joint ranges; random poses above MAX_GRID
MAX_GRID = 250_000


def holding_torques(arm: Arm, env: Environment, seed: int = 0) -> np.ndarray:
    """Per moving joint, the largest |τ| (N·m) at rest anywhere in the joint ranges."""
    lower, upper = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    if POINTS_PER_JOINT ** arm.dof <= MAX_GRID:
        axes = [np.linspace(lo, hi, POINTS_PER_JOINT) for lo, hi in zip(lower, upper, strict=True)]
        q = np.array(list(itertools.product(*axes)))
    else:
        q = np.random.default_rng(seed).uniform(lower, upper, size=(MAX_GRID, arm.dof))
    zero = np.zeros_like(q)
    return np.abs(inverse_dynamics(arm, env, q, zero, zero)).max(axis=0)
