"""Per-sample numba kernels of the estimator (docs/method.md §6), shared by the batch and
streaming forms.

A sample is estimated in two stages (the steps of docs/method.md §6):
1. `geometry_stage` (steps 1–5): paths, passive equilibrium of every muscle, the agonist of
   each joint and its tendon force, tendon and fiber lengths. Depends on this sample alone.
2. `activation_stage` (steps 6–7): fiber velocity by backward difference on the previous
   sample's fiber length (eq. 18), then the agonist's activation. Depends on stage 1 of this
   sample and the one before.
The batch form runs stage 1 over all samples, then stage 2 (both in parallel over samples);
the streaming form runs both for one sample and keeps the last fiber lengths. Both call the
same functions on the same numbers, so they agree bit for bit.

Muscle parameters come packed in a float matrix (columns below) built by
myoarm.host.muscles.estimator.EstimatorModel; per-sample results go to a float array
out[n, k, field] (fields below), flags[n, k] and agonist[n, k].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from myoarm.host.dynamics.chain import scatter_moving
from myoarm.host.dynamics.rnea import rnea_sample
from myoarm.host.muscles.activation import solve_activation
from myoarm.host.muscles.curves import fiber_velocity, tendon_length
from myoarm.host.muscles.equilibrium import RUPTURE, SLACK, loaded_geometry, passive_equilibrium
from myoarm.host.muscles.layout import (  # noqa: F401 - the kernels' layout, re-exported
    ACT,
    ALPHA,
    ARM,
    COS,
    D_ORIGIN,
    F0,
    F_INFEASIBLE,
    F_RUPTURE,
    F_SATURATED,
    F_SLACK,
    FT,
    H_INSERTION,
    L0M,
    L0T,
    LM,
    LM_NORM,
    LMT,
    LT,
    N_FIELDS,
    N_PARAMS,
    R_INSERTION,
    R_ORIGIN,
    SIDE,
    STRAIN,
    V0,
    VEL,
    W,
)
from myoarm.host.muscles.paths import path_length_and_moment_arm
from myoarm.host.muscles.static_opt import (
    METHOD_STATIC_OPT,
    METHOD_STATIC_OPT_COUPLED,
    METHOD_THESIS,  # noqa: F401 - re-exported for the estimator
    passive_fiber_length,
    share,
)

# A residual torque below this (N·m) is balanced by the passive forces alone.
RESIDUAL_TOL = 1e-12

_CHUNK = 4096  # samples per parallel work item: scratch arrays once per chunk


@njit(cache=True)
def geometry_stage(n, mp, mjoint, theta, tau, out, flags, agonist, method, fv_model,
                   theta_before, dt, pullers, lm_before):
    """Stage 1 for sample n: fills out[n], flags[n], agonist[n] (tau: full-joint torques).

    method: METHOD_THESIS (one agonist per joint) or METHOD_STATIC_OPT (static_opt.py); the
    latter's split among several pulling muscles assumes the fiber velocity of their passive
    state since theta_before (full-joint angles of the sample dt before; dt = 0: none).
    pullers (int) and lm_before (float), one per muscle, are scratch."""
    for k in range(mp.shape[0]):
        p = mp[k]
        length, moment = path_length_and_moment_arm(
            theta[mjoint[k]], p[SIDE], p[R_ORIGIN], p[D_ORIGIN], p[R_INSERTION], p[H_INSERTION]
        )  # eq. 1, 2
        passive_stage(n, k, mp, length, moment, out, flags, agonist)
    joint_stage(n, mp, mjoint, theta, tau, out, flags, agonist, method, fv_model,
                theta_before, dt, pullers, lm_before)


@njit(cache=True)
def passive_stage(n, k, mp, length, moment, out, flags, agonist):
    """Step 1 for muscle k of sample n at path length `length` and moment arm `moment`; returns
    the equilibrium's outcome."""
    p = mp[k]
    o = out[n, k]
    o[LMT] = length
    o[ARM] = moment
    s, l, c, f, outcome = passive_equilibrium(length, p[L0M], p[L0T], p[W])  # step 1
    o[STRAIN] = s
    o[LM] = l
    o[COS] = c
    o[FT] = f * p[F0]
    agonist[n, k] = False
    flags[n, k] = F_SLACK if outcome == SLACK else (F_RUPTURE if outcome == RUPTURE else 0)
    return outcome


@njit(cache=True)
def joint_stage(n, mp, mjoint, theta, tau, out, flags, agonist, method, fv_model,
                theta_before, dt, pullers, lm_before):
    """Steps 2–5 for sample n, joint by joint (each muscle spans the one joint mjoint[k]),
    from the passive states in out[n]."""
    n_muscles = mp.shape[0]
    for j in range(tau.shape[0]):
        spans = False
        ruptured = False
        passive_torque = 0.0
        for k in range(n_muscles):
            if mjoint[k] == j:
                spans = True
                if flags[n, k] & F_RUPTURE:
                    ruptured = True
                else:
                    passive_torque += out[n, k, ARM] * out[n, k, FT]  # eq. 10, 11
        if not spans:
            continue
        if ruptured:  # the passive state itself does not exist: nothing to balance with
            for k in range(n_muscles):
                if mjoint[k] == j:
                    flags[n, k] |= F_INFEASIBLE
            continue
        residual = tau[j] - passive_torque
        if abs(residual) <= RESIDUAL_TOL:
            continue  # passive forces alone balance the joint (step 2)
        best = -1
        best_arm = 0.0
        count = 0
        for k in range(n_muscles):  # least force: the largest moment arm pulling the right way
            arm_k = out[n, k, ARM]
            if mjoint[k] == j and arm_k * residual > 0.0:
                if method == METHOD_STATIC_OPT:
                    if flags[n, k] & F_SLACK:
                        continue  # a slack tendon carries nothing, however active the fiber
                    pullers[count] = k
                    count += 1
                if abs(arm_k) > best_arm:
                    best = k
                    best_arm = abs(arm_k)
        if method == METHOD_STATIC_OPT and count != 1:
            if count == 0:
                best = -1  # nothing can pull that way: infeasible, all passive (below)
            else:
                others = 0.0  # the torque of the joint's other, passive muscles
                for k in range(n_muscles):
                    if mjoint[k] == j and not out[n, k, ARM] * residual > 0.0:
                        others += out[n, k, ARM] * out[n, k, FT]
                need = abs(tau[j] - others)
                for i in range(count):
                    k = pullers[i]
                    lm_before[k] = (passive_fiber_length(mp[k], theta_before[mjoint[k]])
                                    if dt > 0.0 else math.nan)
                feasible = share(n, pullers, count, need, mp, out, fv_model, lm_before, dt)
                for i in range(count):
                    agonist[n, pullers[i]] = True
                    flags[n, pullers[i]] = 0 if feasible else F_INFEASIBLE | F_SATURATED
                continue
        elif method == METHOD_STATIC_OPT:
            best = pullers[0]
        if best < 0:
            for k in range(n_muscles):
                if mjoint[k] == j:
                    flags[n, k] |= F_INFEASIBLE
            continue
        p = mp[best]
        o = out[n, best]
        others = passive_torque - o[ARM] * o[FT]
        force = (tau[j] - others) / o[ARM]  # eq. 16, N
        o[FT] = force
        agonist[n, best] = True
        s, l, c, outcome = loaded_geometry(force / p[F0], o[LMT], p[L0T], p[W])  # eq. 13-17
        o[STRAIN] = s
        o[LM] = l
        o[COS] = c
        if outcome == RUPTURE:
            flags[n, best] = F_RUPTURE | F_INFEASIBLE
        elif outcome == SLACK:
            flags[n, best] = F_SLACK | F_INFEASIBLE
        else:
            flags[n, best] = 0


@njit(cache=True)
def activation_stage(n, mp, fv_model, dt, lm_before, out, flags, agonist, method):
    """Stage 2 for sample n: fiber velocity (eq. 18), activation (step 7), derived lengths.

    lm_before: the fiber lengths of the sample before (NaN where unknown or none), dt the time
    since it (0 for the first sample). Static optimisation marks a torque its muscles cannot
    make INFEASIBLE as well as SATURATED, with a = 1 on the muscles pulling (least violation).
    """
    for k in range(mp.shape[0]):
        p = mp[k]
        o = out[n, k]
        lm = o[LM]
        v = 0.0  # first sample, or after a sample without a fiber length: no history
        if dt > 0.0 and not math.isnan(lm_before[k]) and not math.isnan(lm):
            v = fiber_velocity(lm, lm_before[k], dt) / p[V0]  # eq. 18, normalised by v0
        o[VEL] = v if not math.isnan(lm) else math.nan
        o[LM_NORM] = lm / p[L0M]
        o[LT] = tendon_length(o[STRAIN], p[L0T])  # eq. 14
        o[ALPHA] = math.acos(min(1.0, o[COS])) if not math.isnan(lm) else math.nan
        if agonist[n, k]:
            if flags[n, k] & F_SATURATED:
                o[ACT] = 1.0  # static optimisation's least-violation answer
            elif flags[n, k] & F_INFEASIBLE and (method != METHOD_STATIC_OPT_COUPLED
                                                 or math.isnan(lm)):
                o[ACT] = math.nan  # no fiber state exists that makes this force
            else:  # (coupled: a least-violation answer's muscles inside their range too)
                a, saturated = solve_activation(o[FT] / p[F0], o[LM_NORM], o[COS], v, fv_model)
                o[ACT] = a
                if saturated:
                    flags[n, k] |= F_SATURATED
                    if method == METHOD_STATIC_OPT or method == METHOD_STATIC_OPT_COUPLED:
                        flags[n, k] |= F_INFEASIBLE
        elif flags[n, k] & F_RUPTURE:
            o[ACT] = math.nan
        else:
            o[ACT] = 0.0  # passive (also when slack: it carries no force)


@njit(cache=True)
def geometry_range(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload,
                   mp, mjoint, fixed_angles, moving, t, q, qd, qdd, tau, out, flags, agonist,
                   method, fv_model, start, stop):
    """Inverse dynamics and stage 1 of samples start ≤ n < stop, one after the other."""
    n_joints = fixed_angles.shape[0]
    n_muscles = mp.shape[0]
    theta = fixed_angles.copy()
    theta_before = fixed_angles.copy()
    thetad = np.zeros(n_joints)
    thetadd = np.zeros(n_joints)
    tau_full = np.empty(n_joints)
    pullers = np.empty(n_muscles, dtype=np.int64)
    lm_before = np.empty(n_muscles)
    for n in range(start, stop):
        scatter_moving(theta, thetad, thetadd, moving, q[n], qd[n], qdd[n])
        dt = 0.0
        if n > 0:
            dt = t[n] - t[n - 1]
            for j in range(moving.shape[0]):
                theta_before[moving[j]] = q[n - 1, j]
        rnea_sample(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload,
                    theta, thetad, thetadd, tau_full)
        geometry_stage(n, mp, mjoint, theta, tau_full, out, flags, agonist, method,
                       fv_model, theta_before, dt, pullers, lm_before)
        for j in range(moving.shape[0]):
            tau[n, j] = tau_full[moving[j]]


@njit(cache=True, parallel=True)
def batch_geometry(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload,
                   mp, mjoint, fixed_angles, moving, t, q, qd, qdd, tau, out, flags, agonist,
                   method, fv_model):
    """Inverse dynamics and stage 1 over all samples; tau (N, dof) gets the moving joints'."""
    n_samples = q.shape[0]
    n_chunks = (n_samples + _CHUNK - 1) // _CHUNK
    for chunk in prange(n_chunks):
        geometry_range(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload, mp,
                       mjoint, fixed_angles, moving, t, q, qd, qdd, tau, out, flags, agonist,
                       method, fv_model, chunk * _CHUNK, min(n_samples, (chunk + 1) * _CHUNK))


def geometry(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload, mp, mjoint,
             fixed_angles, moving, t, q, qd, qdd, tau, out, flags, agonist, method,
             fv_model) -> None:
    """batch_geometry's work; one chunk or less without a parallel region, whose start costs
    more than such work."""
    args = (rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload, mp, mjoint,
            fixed_angles, moving, t, q, qd, qdd, tau, out, flags, agonist, method, fv_model)
    if q.shape[0] <= _CHUNK:
        geometry_range(*args, 0, q.shape[0])
    else:
        batch_geometry(*args)


@njit(cache=True)
def activation_range(mp, fv_model, t, out, flags, agonist, method, start, stop):
    """Stage 2 of samples start ≤ n < stop, one after the other."""
    before = np.empty(mp.shape[0])
    for n in range(start, stop):
        if n == 0:
            before[:] = math.nan
            dt = 0.0
        else:
            before[:] = out[n - 1, :, LM]
            dt = t[n] - t[n - 1]
        activation_stage(n, mp, fv_model, dt, before, out, flags, agonist, method)


@njit(cache=True, parallel=True)
def batch_activation(mp, fv_model, t, out, flags, agonist, method):
    n_samples = t.shape[0]
    n_chunks = (n_samples + _CHUNK - 1) // _CHUNK
    for chunk in prange(n_chunks):
        activation_range(mp, fv_model, t, out, flags, agonist, method, chunk * _CHUNK,
                         min(n_samples, (chunk + 1) * _CHUNK))


def activation(mp, fv_model, t, out, flags, agonist, method) -> None:
    """batch_activation's work; one chunk or less without a parallel region (as geometry)."""
    if t.shape[0] <= _CHUNK:
        activation_range(mp, fv_model, t, out, flags, agonist, method, 0, t.shape[0])
    else:
        batch_activation(mp, fv_model, t, out, flags, agonist, method)


@njit(cache=True)
def stream_sample(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload,
                  mp, mjoint, moving, fv_model, method, dt, lm_before, theta_before,
                  theta, thetad, thetadd, tau_full, q, qd, qdd, tau, out, flags, agonist,
                  pullers, lm_scratch):
    """Both stages for one sample (row 0 of tau, out, flags, agonist); updates lm_before (the
    fiber lengths) and theta_before (the joint angles) for the next."""
    scatter_moving(theta, thetad, thetadd, moving, q, qd, qdd)
    rnea_sample(rp_lengths, rp_coms, rp_masses, rp_inertias, gy, gz, payload,
                theta, thetad, thetadd, tau_full)
    geometry_stage(0, mp, mjoint, theta, tau_full, out, flags, agonist, method, fv_model,
                   theta_before, dt, pullers, lm_scratch)
    activation_stage(0, mp, fv_model, dt, lm_before, out, flags, agonist, method)
    for j in range(moving.shape[0]):
        tau[0, j] = tau_full[moving[j]]
        theta_before[moving[j]] = q[j]
    for k in range(mp.shape[0]):
        lm_before[k] = out[0, k, LM]
