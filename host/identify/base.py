"""The base parameters of an arm: the combinations of its standard parameters that its joint
torques determine (docs/method.md §16, "Base parameters").

Found numerically (Gautier 1990): the regressor is sampled at random states in the arm's range
and environment, and its columns are taken in the order of `standard_parameters` (links from
the base, per link J, h, m). A column that adds nothing to the span of those before it is
dependent: its parameter regroups onto the kept ones, β = π_kept + K π_dependent. Taking the
columns in this order gives the textbook grouping for a planar chain: each link's mass moves
onto the link before it (J_{i−1} + l²m_i, h_{i−1} + l m_i), and what nothing moves drops out
(the first moving link's mass; its first moment too when gravity is not in the plane).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from myoarm.host.dynamics.regressor import joint_torque_regressor, parameter_names
from myoarm.host.model.arm import Arm, Environment

_SAMPLES = 64  # random states; a few times the number of parameters is plenty
_RANK_TOL = 1e-6  # relative: a column whose residual is below this is dependent


@dataclass(frozen=True)
class BaseParameters:
    """β = grouping @ π (π: standard_parameters of the arm)."""

    names: tuple[str, ...]  # how each β is made, e.g. "J_L1 + 0.04·m_L2"
    kept: tuple[int, ...]  # the standard parameter each β is named after (its column)
    grouping: np.ndarray  # (r, P)

    def of(self, pi: np.ndarray) -> np.ndarray:
        return self.grouping @ pi


def random_states(arm: Arm, n: int = _SAMPLES, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(arm.lower, arm.upper, (n, arm.dof))
    qd = rng.normal(0.0, 2.0, (n, arm.dof))
    qdd = rng.normal(0.0, 10.0, (n, arm.dof))
    return q, qd, qdd


def independent_columns(w: np.ndarray, start: int = 0, kept: list[int] | None = None
                        ) -> tuple[list[int], list[int]]:
    """Columns of w (rows, P), in order from `start`, that add to the span of `kept` and those
    kept before them; (kept, dependent)."""
    kept = [] if kept is None else list(kept)
    dependent = []
    scale = np.linalg.norm(w, axis=0)
    top = float(scale.max()) if scale.size else 0.0
    for c in range(start, w.shape[1]):
        col = w[:, c]
        if scale[c] <= 1e-12 * top:  # a zero column: nothing moves with this parameter
            dependent.append(c)
            continue
        if kept:
            coef, *_ = np.linalg.lstsq(w[:, kept], col, rcond=None)
            resid = np.linalg.norm(col - w[:, kept] @ coef)
        else:
            resid = scale[c]
        (kept if resid > _RANK_TOL * scale[c] else dependent).append(c)
    return kept, dependent


def base_parameters(arm: Arm, envs: Environment | Sequence[Environment]) -> BaseParameters:
    """The arm's base parameters over runs in `envs` (gravity in the plane decides whether the
    first moving link's first moment counts)."""
    envs = [envs] if isinstance(envs, Environment) else list(envs)
    states = random_states(arm)
    w = np.concatenate([joint_torque_regressor(arm, env, *states)[0].reshape(-1, 3 * len(
        arm.links)) for env in envs])
    kept, dependent = independent_columns(w)
    grouping = np.zeros((len(kept), w.shape[1]))
    for r, c in enumerate(kept):
        grouping[r, c] = 1.0
    if dependent:
        k, *_ = np.linalg.lstsq(w[:, kept], w[:, dependent], rcond=None)
        k[np.abs(k) < 1e-9] = 0.0
        grouping[:, dependent] = k
    names = parameter_names(arm)
    labels = []
    for r, c in enumerate(kept):
        terms = [names[c]]
        for d in dependent:
            if grouping[r, d] != 0.0:
                coef = grouping[r, d]
                terms.append(f"{coef:.6g}·{names[d]}" if coef > 0 else f"− {-coef:.6g}·{names[d]}")
        labels.append(" + ".join(terms).replace("+ −", "−"))
    return BaseParameters(tuple(labels), tuple(kept), grouping)
