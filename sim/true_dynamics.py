"""The emulator's true joint accelerations and link torques (sim/truth.py records them): one
numba kernel over rows of the true state, with the hard stops' reactions (see `true_rows`)."""

from __future__ import annotations

import numba
import numpy as np

from myoarm.host.dynamics.rnea import rnea_sample
from myoarm.sim.mass_matrix import mass_matrix, solve_spd

_REST_RATE = 1e-2  # rad/s: a joint on its stop this slow is at rest there


@numba.njit(cache=True)
def true_rows(geom, env, moving, limits, q, qd, tq, qdd, tau_arm):
    """Per row of q, q̇, tq (N, dof): the true q̈ and τ_arm = M(q) q̈ + h(q, q̇) into qdd, tau_arm.

    (M + A) q̈ = tq − h, except for joints held on a hard stop: a joint exactly on its stop
    (the step kernel puts it back there), not leaving it, is held (q̈ = 0) while the stop has
    to push (its reaction (M + A) q̈ + h − tq points out of the stop); the held set is found by
    a small active-set iteration. τ_arm of a held joint includes the stop's reaction."""
    nj = geom.shape[0]
    dof = moving.shape[0]
    theta = geom[:, 4].copy()
    scratch = np.empty((3, nj))
    mfull = np.empty((dof, dof))
    m = np.empty((dof, dof))
    h = np.empty(dof)
    k = np.empty(dof)
    held = np.zeros(dof, dtype=np.bool_)
    side = np.zeros(dof)  # -1 on the lower stop, +1 on the upper, 0 off the stops
    vel = np.zeros(nj)
    acc = np.zeros(nj)
    tau = np.empty(nj)
    for r in range(q.shape[0]):
        mass_matrix(geom, env, moving, limits[2], theta, q[r], mfull, scratch)
        for i in range(nj):
            vel[i] = 0.0
            acc[i] = 0.0
        for j in range(dof):
            vel[moving[j]] = qd[r, j]
        rnea_sample(geom[:, 0], geom[:, 1], geom[:, 2], geom[:, 3], env[0], env[1], env[2],
                    theta, vel, acc, tau)
        for j in range(dof):
            h[j] = tau[moving[j]]
            held[j] = False
            side[j] = 0.0
            if q[r, j] == limits[0, j] and qd[r, j] <= _REST_RATE:
                side[j] = -1.0
            elif q[r, j] == limits[1, j] and qd[r, j] >= -_REST_RATE:
                side[j] = 1.0
        for _ in range(2 * dof + 1):
            for i in range(dof):
                k[i] = 0.0 if held[i] else tq[r, i] - h[i]
                for j in range(dof):
                    m[i, j] = 0.0 if held[i] or held[j] else mfull[i, j]
                if held[i]:
                    m[i, i] = 1.0
            solve_spd(m, k, dof)
            changed = False
            for j in range(dof):
                if side[j] == 0.0:
                    continue
                if not held[j] and k[j] * side[j] > 0.0:  # accelerating into the stop
                    held[j] = True
                    changed = True
                elif held[j]:
                    lam = h[j] - tq[r, j]
                    for i in range(dof):
                        lam += mfull[j, i] * k[i]
                    if lam * side[j] > 0.0:  # the stop would have to pull: released
                        held[j] = False
                        changed = True
            if not changed:
                break
        for j in range(dof):
            qdd[r, j] = k[j]
            acc[moving[j]] = k[j]
        rnea_sample(geom[:, 0], geom[:, 1], geom[:, 2], geom[:, 3], env[0], env[1], env[2],
                    theta, vel, acc, tau)
        for j in range(dof):
            tau_arm[r, j] = tau[moving[j]]
