"""The estimator on arms beyond the planar surface muscles (docs/method.md §6, §14): muscles
with function-based paths, muscles crossing several joints, non-planar chains. estimator.py
hands such arms here; the planar surface arms keep kernel.py's path (bit for bit).

- `static-opt`: one coupled problem per sample (static_opt_coupled.py).
- `thesis`: the thesis's agonist per joint (§6) needs every muscle to span one joint; an arm
  with a muscle crossing several is refused in one line (`thesis_refusal`). Where a joint has
  several muscles pulling its way, the thesis estimator activates the one with the largest
  moment arm (the least force) and keeps the others passive (`agonist_note` says so).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from myoarm.host.dynamics.rnea import inverse_dynamics, rnea_params
from myoarm.host.dynamics.rnea3d import rnea3d_params
from myoarm.host.errors import InputError
from myoarm.host.model.arm import Arm, Environment, SplinePath
from myoarm.host.muscles import kernel
from myoarm.host.muscles.kernel_general import (
    POLYNOMIAL,
    SPLINE,
    SURFACE,
    general,
    general_stage,
)
from myoarm.host.muscles.paths import (
    MAX_EXPONENT,
    path_geometry,
    polynomial_arrays,
    spline_arrays,
)
from myoarm.host.muscles.static_opt import METHOD_STATIC_OPT_COUPLED, METHOD_THESIS


def needs_general(arm: Arm) -> bool:
    """True for an arm kernel.py cannot estimate: non-planar, or a function-based muscle."""
    return not arm.planar or any(not m.surface for m in arm.muscles)


def thesis_refusal(arm: Arm) -> str | None:
    """The one-line reason the thesis estimator refuses `arm` (None when it accepts it)."""
    multi = [m for m in arm.muscles if len(m.crossed) > 1]
    if not multi:
        return None
    m = multi[0]
    names = ", ".join(arm.joints[j].name for j in m.crossed)
    return (f"{arm.name}: the thesis estimator needs every muscle to span one joint, and "
            f"{m.name} crosses {names} ({len(multi)} such muscles): use --estimator static-opt")


def agonist_note(arm: Arm) -> str | None:
    """One line naming the joints where the thesis estimator picks one of several agonists."""
    crowded = []
    for j in arm.moving:
        one = [m for m in arm.muscles if m.crossed == (j,)]
        if len(one) > 2:
            crowded.append(arm.joints[j].name)
    if not crowded:
        return None
    return (f"{arm.name}: {', '.join(crowded)} have several muscles pulling each way; the "
            "thesis estimator activates the one with the largest moment arm (the least force) "
            "and keeps the others passive (--estimator static-opt shares the torque)")


@dataclass(frozen=True)
class GeneralPacked:
    """The arrays kernel_general reads (one row per muscle unless said)."""

    mp: np.ndarray  # (m, N_PARAMS) as kernel.py's, path columns 0 for polynomial muscles
    kind: np.ndarray  # SURFACE, POLYNOMIAL or SPLINE
    mjoint: np.ndarray  # the one spanned joint (full index), −1 for a multi-joint muscle
    first: np.ndarray  # the first crossed joint (its moment arm goes to MuscleStates)
    ex: np.ndarray  # (terms, max d) exponents of every polynomial, stacked
    co: np.ndarray  # (terms,) coefficients, m
    start: np.ndarray  # (m + 1,) muscle k's terms are start[k]:start[k + 1]
    pj: np.ndarray  # (m, n_joints) crossed joints, full indices
    pd: np.ndarray  # number of crossed joints
    sg: np.ndarray  # (m, 3, n_joints) a spline's grid: lower, step (rad), points per joint
    tb: np.ndarray  # the splines' Hermite tables (paths.spline_table), stacked
    tstart: np.ndarray  # (m + 1,) muscle k's table is tb[tstart[k]:tstart[k + 1]]
    rows: np.ndarray  # the joints the coupled problem balances (those a muscle crosses)
    fixed_angles: np.ndarray
    moving: np.ndarray


def pack_general(arm: Arm) -> GeneralPacked:
    m, nj = len(arm.muscles), len(arm.joints)
    mp = np.zeros((m, kernel.N_PARAMS))
    kind = np.zeros(m, dtype=np.int64)
    mjoint = np.full(m, -1, dtype=np.int64)
    first = np.zeros(m, dtype=np.int64)
    pj = np.zeros((m, nj), dtype=np.int64)
    pd = np.zeros(m, dtype=np.int64)
    start = np.zeros(m + 1, dtype=np.int64)
    exs, cos, tables = [], [], []
    sg = np.zeros((m, 3, nj))
    tstart = np.zeros(m + 1, dtype=np.int64)
    for k, mus in enumerate(arm.muscles):
        tstart[k + 1] = tstart[k]
        if mus.surface:
            side, r_o, d_o, r_i, h_i = path_geometry(arm, mus)
            mp[k, [kernel.SIDE, kernel.R_ORIGIN, kernel.D_ORIGIN, kernel.R_INSERTION,
                   kernel.H_INSERTION]] = side, r_o, d_o, r_i, h_i
            kind[k] = SURFACE
        elif isinstance(mus.path, SplinePath):
            kind[k] = SPLINE
            lower, step, shape, table = spline_arrays(mus.path)
            d = len(shape)
            sg[k, 0, :d], sg[k, 1, :d], sg[k, 2, :d] = lower, step, shape
            tables.append(table)
            tstart[k + 1] = tstart[k] + table.size
        else:
            kind[k] = POLYNOMIAL
            e, c = polynomial_arrays(mus.path)
            exs.append(np.pad(e, ((0, 0), (0, nj - e.shape[1]))))
            cos.append(c)
        start[k + 1] = start[k] + (len(mus.path.coefficients) if kind[k] == POLYNOMIAL else 0)
        if len(mus.crossed) == 1:
            mjoint[k] = mus.crossed[0]
        first[k] = mus.crossed[0]
        pd[k] = len(mus.crossed)
        pj[k, :pd[k]] = mus.crossed
        mp[k, kernel.F0] = mus.max_isometric_force
        mp[k, kernel.L0M] = mus.optimal_fiber_length
        mp[k, kernel.L0T] = mus.tendon_slack_length
        mp[k, kernel.W] = mus.fiber_height
        mp[k, kernel.V0] = mus.max_contraction_velocity
    crossed = sorted({j for mus in arm.muscles for j in mus.crossed})
    return GeneralPacked(
        mp=mp, kind=kind, mjoint=mjoint, first=first,
        ex=np.ascontiguousarray(np.vstack(exs) if exs else np.zeros((0, nj), dtype=np.int64)),
        co=np.concatenate(cos) if cos else np.zeros(0), start=start, pj=pj, pd=pd, sg=sg,
        tb=np.concatenate(tables) if tables else np.zeros(0), tstart=tstart,
        rows=np.array(crossed, dtype=np.int64),
        fixed_angles=np.array([j.angle if j.fixed else 0.0 for j in arm.joints]),
        moving=np.array(arm.moving, dtype=np.int64),
    )


def method_for(arm: Arm, method: int) -> int:
    """The general kernels' method for the estimator's code; InputError when refused."""
    if method == METHOD_THESIS:
        why = thesis_refusal(arm)
        if why:
            raise InputError(why)
        return METHOD_THESIS
    return METHOD_STATIC_OPT_COUPLED


def estimate_general(arm: Arm, env: Environment, t, q, qd, qdd, method: int, fv: int,
                     allocate):
    """(tau, out, flags) for checked samples; `allocate` is estimator._allocate."""
    code = method_for(arm, method)
    p = pack_general(arm)
    tau = inverse_dynamics(arm, env, q, qd, qdd)
    _, out, flags, agonist = allocate(t.size, len(arm.muscles), arm.dof)
    general(p.mp, p.kind, p.mjoint, p.first, p.ex, p.co, p.start, p.pj, p.pd, p.sg, p.tb,
            p.tstart, p.rows, p.fixed_angles, p.moving, t, q, np.ascontiguousarray(tau), out,
            flags, agonist, code, fv)
    kernel.activation(p.mp, fv, t, out, flags, agonist, code)
    return tau, out, flags


class GeneralStream:
    """One sample at a time (StreamingEstimator's general arm): the same kernels as the batch."""

    def __init__(self, arm: Arm, env: Environment, method: int, fv: int) -> None:
        self.arm, self.env, self.fv = arm, env, fv
        self.code = method_for(arm, method)
        self.p = pack_general(arm)
        m, nj = len(arm.muscles), len(arm.joints)
        self.theta = self.p.fixed_angles.copy()
        self.before = self.p.fixed_angles.copy()
        self.tau_full = np.zeros(nj)
        self.scratch = (np.empty(m), np.empty((m, nj)), np.empty(nj),
                        np.empty((nj, MAX_EXPONENT + 1)), np.empty(nj),
                        np.empty(m, dtype=np.int64), np.empty(m), np.empty(m),
                        np.empty(m), np.empty(m))
        self.carried = np.zeros(1, dtype=np.int64)  # the passive states of self.before kept
        # the arm packed for inverse dynamics once, not at every sample
        self.id_params = rnea_params(arm, env) if arm.planar else rnea3d_params(arm, env)
        self.lm_before = np.full(m, np.nan)

    def reset(self) -> None:
        self.lm_before[:] = np.nan
        self.carried[0] = 0

    def step(self, q, qd, qdd, dt: float, allocate):
        """(tau, out, flags) of one sample; dt = 0 for the first."""
        p = self.p
        tau = inverse_dynamics(self.arm, self.env, q[None], qd[None], qdd[None],
                               params=self.id_params)
        _, out, flags, agonist = allocate(1, len(self.arm.muscles), self.arm.dof)
        self.theta[p.moving] = q
        self.tau_full[p.moving] = tau[0]
        general_stage(0, p.mp, p.kind, p.mjoint, p.first, p.ex, p.co, p.start, p.pj, p.pd,
                      p.sg, p.tb, p.tstart, p.rows, self.theta, self.before, dt, self.tau_full,
                      out, flags, agonist, self.code, self.fv, *self.scratch, self.carried)
        kernel.activation_stage(0, p.mp, self.fv, dt, self.lm_before, out, flags, agonist,
                                self.code)
        self.before[p.moving] = q
        self.lm_before[:] = out[0, :, kernel.LM]
        return tau, out, flags
