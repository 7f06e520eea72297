"""The emulator's true joint accelerations and link torques (sim/truth.py records them): one
numba kernel over rows of the true state, with the hard stops' reactions (see `true_rows`).
M and h are the rigid-body engine's (sim/rigid_body.py), as in the step itself."""

from __future__ import annotations

import numba
import numpy as np

from myoarm.host.dynamics.friction import kinetic_friction
from myoarm.host.dynamics.small_linalg import solve_spd
from myoarm.sim import motor as mo
from myoarm.sim import rigid_body as rb

_REST_RATE = 1e-2  # rad/s: a joint on its stop this slow is at rest there


@numba.njit(cache=True)
def servo_rows(pp, servo_tau, qd, bias, with_friction, tau_motor, friction):
    """Per row of q̇, h (N, dof) and per-servo motor torques (N, servos): each joint's motor
    torque (the sum over its servos) into tau_motor and its servos' kinetic friction (eq. F3,
    the gears carrying −h − τ_servo; zero without friction) into friction, both (N, dof) and
    zeroed here. One call instead of a numpy broadcast per servo and truth block."""
    tau_motor[:] = 0.0
    friction[:] = 0.0
    for i in range(pp.shape[0]):
        j = int(pp[i, mo.P_DOF])
        for r in range(qd.shape[0]):
            tau_motor[r, j] += servo_tau[r, i]
            if with_friction:  # eq. F3
                friction[r, j] += kinetic_friction(
                    pp[i, mo.P_COULOMB], pp[i, mo.P_STATIC], pp[i, mo.P_STRIBECK_V],
                    pp[i, mo.P_STRIBECK_EXP], pp[i, mo.P_LOAD], pp[i, mo.P_VISCOUS],
                    pp[i, mo.P_W_SMOOTH], qd[r, j], -bias[r, j] - servo_tau[r, i])


@numba.njit(cache=True)
def true_rows(eng, limits, q, qd, tq, qdd, tau_arm):
    """Per row of q, q̇, tq (N, dof): the true q̈ and τ_arm = M(q) q̈ + h(q, q̇) into qdd, tau_arm
    (M without the servos' armature, limits[2]: the links' own inertia).

    (M + A) q̈ = tq − h, except for joints held on a hard stop: a joint exactly on its stop
    (the step kernel puts it back there), not leaving it, is held (q̈ = 0) while the stop has
    to push (its reaction (M + A) q̈ + h − tq points out of the stop); the held set is found by
    a small active-set iteration. τ_arm of a held joint includes the stop's reaction."""
    dof = limits.shape[1]
    mfull = np.empty((dof, dof))
    m = np.empty((dof, dof))
    h = np.empty(dof)
    k = np.empty(dof)
    e = np.empty(dof)
    col = np.empty(dof)
    held = np.zeros(dof, dtype=np.bool_)
    side = np.zeros(dof)  # -1 on the lower stop, +1 on the upper, 0 off the stops
    for r in range(q.shape[0]):
        rb.bias(eng.mp, eng.dp, eng.qpos, eng.qvel, q[r], qd[r], h)
        for c in range(dof):  # M + A column by column
            for j in range(dof):
                e[j] = 1.0 if j == c else 0.0
            rb.mul_m(eng.mp, eng.dp, e, col)
            for j in range(dof):
                mfull[j, c] = col[j]
        for j in range(dof):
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
            tau_arm[r, j] = h[j] - limits[2, j] * k[j]
            for i in range(dof):
                tau_arm[r, j] += mfull[j, i] * k[i]
