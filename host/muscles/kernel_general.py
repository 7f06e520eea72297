"""The estimator's kernels for arms beyond the planar surface muscles of kernel.py: muscles with
function-based paths, muscles that cross several joints, non-planar chains (docs/method.md §6,
§14 "Coupled muscles").

Per sample: every muscle's path (surface, eq. 1–2, polynomial, eq. P1–P2, or spline, eq.
P3–P4) gives its length
and its moment arm about every joint; step 1 (the passive states) as in kernel.py; then either
the thesis's steps 2–5 joint by joint (kernel.joint_stage: every muscle spans one joint) or the
coupled static optimisation (static_opt_coupled.py). Stage 2 is kernel.activation_stage. The
torques come in precomputed (inverse dynamics, rnea.py or rnea3d.py). Batch and streaming call
the same functions on the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from myoarm.host.muscles.equilibrium import OK, passive_equilibrium
from myoarm.host.muscles.kernel import joint_stage, passive_stage
from myoarm.host.muscles.layout import (
    D_ORIGIN,
    H_INSERTION,
    L0M,
    L0T,
    LM,
    R_INSERTION,
    R_ORIGIN,
    SIDE,
    V0,
    W,
)
from myoarm.host.muscles.paths import (
    MAX_EXPONENT,
    path_length_and_moment_arm,
    polynomial_path,
    spline_path,
)
from myoarm.host.muscles.static_opt import METHOD_THESIS
from myoarm.host.muscles.static_opt_coupled import coupled_share

SURFACE = 0
POLYNOMIAL = 1
SPLINE = 2
_CHUNK = 1024


@njit(cache=True)
def all_paths(mp, kind, mjoint, ex, co, start, pj, pd, sg, tb, tstart, theta, lengths, arms,
              qloc, powers, r):
    """lengths (m,) and moment arms (m, n_joints) of every muscle at full joint angles theta;
    sg (m, 3, n_joints): a spline's grid lower, step, shape; tb[tstart[k]:tstart[k + 1]] its
    Hermite table (paths.spline_table)."""
    for k in range(mp.shape[0]):
        for j in range(arms.shape[1]):
            arms[k, j] = 0.0
        if kind[k] == SURFACE:
            p = mp[k]
            length, moment = path_length_and_moment_arm(
                theta[mjoint[k]], p[SIDE], p[R_ORIGIN], p[D_ORIGIN], p[R_INSERTION],
                p[H_INSERTION])  # eq. 1, 2
            lengths[k] = length
            arms[k, mjoint[k]] = moment
        else:
            d = pd[k]
            for i in range(d):
                qloc[i] = theta[pj[k, i]]
            if kind[k] == SPLINE:
                lengths[k] = spline_path(sg[k, 0, :d], sg[k, 1, :d], sg[k, 2, :d],
                                         tb[tstart[k]:tstart[k + 1]], qloc[:d], powers,
                                         r)  # eq. P3, P4
            else:
                lengths[k] = polynomial_path(ex[start[k]:start[k + 1], :d],
                                             co[start[k]:start[k + 1]], qloc[:d], powers,
                                             r)  # eq. P1, P2
            for i in range(d):
                arms[k, pj[k, i]] = r[i]


@njit(cache=True)
def general_stage(n, mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows, theta,
                  theta_before, dt, tau_full, out, flags, agonist, method, fv_model, lengths,
                  arms, qloc, powers, r, pullers, lm_before, vel, carry, passive_now, carried):
    """Stage 1 of sample n (out[n], flags[n], agonist[n]); theta_before: the angles dt before.
    carry (m,): the passive fiber lengths at theta_before (NaN where the equilibrium failed)
    when carried[0] is 1 (the sample before was the last call), else recomputed; on return
    they are this sample's, carried[0] = 1."""
    all_paths(mp, kind, mjoint, ex, co, start, pj, pd, sg, tb, tstart, theta, lengths, arms,
              qloc, powers, r)
    for k in range(mp.shape[0]):
        outcome = passive_stage(n, k, mp, lengths[k], arms[k, first[k]], out, flags, agonist)
        passive_now[k] = out[n, k, LM] if outcome == OK else math.nan
    if method == METHOD_THESIS:
        joint_stage(n, mp, mjoint, theta, tau_full, out, flags, agonist, method, fv_model,
                    theta_before, dt, pullers, lm_before)
        return
    # the fiber velocity each muscle's passive state implies since the sample before (§14)
    for k in range(mp.shape[0]):
        vel[k] = 0.0
    if dt > 0.0:
        if carried[0] == 0:  # else the sample before left them: the same numbers, one path less
            all_paths(mp, kind, mjoint, ex, co, start, pj, pd, sg, tb, tstart, theta_before,
                      lengths, arms, qloc, powers, r)
            for k in range(mp.shape[0]):
                p = mp[k]
                _, lm, _, _, outcome = passive_equilibrium(lengths[k], p[L0M], p[L0T], p[W])
                carry[k] = lm if outcome == OK else math.nan
            all_paths(mp, kind, mjoint, ex, co, start, pj, pd, sg, tb, tstart, theta, lengths,
                      arms, qloc, powers, r)
        for k in range(mp.shape[0]):
            now = out[n, k, LM]
            if not math.isnan(carry[k]) and not math.isnan(now):
                vel[k] = (now - carry[k]) / dt / mp[k, V0]
    coupled_share(n, mp, arms, rows, tau_full, out, flags, agonist, fv_model, vel)
    for k in range(mp.shape[0]):
        carry[k] = passive_now[k]
    carried[0] = 1


@njit(cache=True)
def general_range(mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows,
                  fixed_angles, moving, t, q, tau, out, flags, agonist, method, fv_model,
                  lo, hi):
    """Stage 1 of samples lo ≤ n < hi, one after the other."""
    nj = fixed_angles.shape[0]
    m = mp.shape[0]
    theta = fixed_angles.copy()
    before = fixed_angles.copy()
    tau_full = np.zeros(nj)
    lengths = np.empty(m)
    arms = np.empty((m, nj))
    qloc = np.empty(nj)
    powers = np.empty((nj, MAX_EXPONENT + 1))
    r = np.empty(nj)
    pullers = np.empty(m, dtype=np.int64)
    lm_before = np.empty(m)
    vel = np.empty(m)
    carry = np.empty(m)
    passive_now = np.empty(m)
    carried = np.zeros(1, dtype=np.int64)  # the first sample computes its own
    for n in range(lo, hi):
        dt = 0.0
        for j in range(moving.shape[0]):
            theta[moving[j]] = q[n, j]
            tau_full[moving[j]] = tau[n, j]
            if n > 0:
                before[moving[j]] = q[n - 1, j]
        if n > 0:
            dt = t[n] - t[n - 1]
        general_stage(n, mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows,
                      theta, before, dt, tau_full, out, flags, agonist, method, fv_model,
                      lengths, arms, qloc, powers, r, pullers, lm_before, vel, carry,
                      passive_now, carried)


@njit(cache=True, parallel=True)
def general_batch(mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows,
                  fixed_angles, moving, t, q, tau, out, flags, agonist, method, fv_model):
    """Stage 1 over all samples; q, tau (N, dof): angles and (precomputed) torques."""
    n_samples = q.shape[0]
    n_chunks = (n_samples + _CHUNK - 1) // _CHUNK
    for chunk in prange(n_chunks):
        general_range(mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows,
                      fixed_angles, moving, t, q, tau, out, flags, agonist, method, fv_model,
                      chunk * _CHUNK, min(n_samples, (chunk + 1) * _CHUNK))


def general(mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows,
            fixed_angles, moving, t, q, tau, out, flags, agonist, method, fv_model) -> None:
    """general_batch's work; one chunk or less without a parallel region (kernel.geometry)."""
    args = (mp, kind, mjoint, first, ex, co, start, pj, pd, sg, tb, tstart, rows,
            fixed_angles, moving, t, q, tau, out, flags, agonist, method, fv_model)
    if q.shape[0] <= _CHUNK:
        general_range(*args, 0, q.shape[0])
    else:
        general_batch(*args)
