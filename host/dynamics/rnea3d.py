"""Recursive Newton–Euler inverse dynamics of a serial chain whose joint axes need not be
parallel (docs/method.md §4, "Arms in 3-D"; Craig, *Introduction to Robotics*, §6.5).

Joint i turns links[i] about its unit axis a_i (fixed in the parent link's frame) and sits at
p_i in that frame; at zero angles every link frame is parallel to its parent's. Everything is
computed in the world frame, per sample:

Outward (a_0 = −g: gravity as a base acceleration), with R_i the world rotation of link i,
z_i = R_{i−1} a_i its joint's world axis and d_i = R_{i−1} p_i:
    R_i = R_{i−1} Rot(a_i, θ_i),   ω_i = ω_{i−1} + z_i θ̇_i
    ω̇_i = ω̇_{i−1} + z_i θ̈_i + ω_{i−1} × z_i θ̇_i
    a_i = a_{i−1} + ω̇_{i−1} × d_i + ω_{i−1} × (ω_{i−1} × d_i)        (origin of link i)
    a_Ci = a_i + ω̇_i × c_i + ω_i × (ω_i × c_i),   c_i = R_i c_i^local  (its centre of mass)
Inward (the payload m_p at the tip: f_{n+1} = m_p a_tip, n_{n+1} = 0):
    f_i = m_i a_Ci + f_{i+1}
    n_i = I_i ω̇_i + ω_i × I_i ω_i + c_i × m_i a_Ci + d_{i+1} × f_{i+1} + n_{i+1}
    τ_i = z_i · n_i                                       (I_i = R_i I_i^local R_iᵀ)
the actuator torque about the joint's axis, pinocchio.rnea's convention. On a planar arm this
is the planar algorithm of rnea.py, which the planar arms keep (bit for bit).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from myoarm.host.dynamics.chain import scatter_moving
from myoarm.host.model.arm import Arm, Environment

_CHUNK = 256


class Rnea3dParams(NamedTuple):
    axes: np.ndarray  # (n, 3) unit, parent frame
    offsets: np.ndarray  # (n, 3) m, joint i in link i-1's frame (joint 0: world)
    tip: np.ndarray  # (3,) m, the tip in the last link's frame
    coms: np.ndarray  # (n, 3) m, link frame
    inertias: np.ndarray  # (n, 3, 3) kg m², about the COM, link axes
    masses: np.ndarray  # (n,) kg
    gravity: np.ndarray  # (3,) m/s², world
    payload: float  # kg at the tip


def rnea3d_params(arm: Arm, env: Environment) -> Rnea3dParams:
    """Pack an arm and an environment for `rnea3d_sample`."""
    return Rnea3dParams(
        axes=np.ascontiguousarray(arm.joint_axes, dtype=np.float64),
        offsets=np.ascontiguousarray(arm.joint_offsets, dtype=np.float64),
        tip=np.ascontiguousarray(arm.tip_offset, dtype=np.float64),
        coms=np.ascontiguousarray(arm.link_com_vectors, dtype=np.float64),
        inertias=np.ascontiguousarray(arm.link_inertia_tensors, dtype=np.float64),
        masses=np.array([lk.mass for lk in arm.links], dtype=np.float64),
        gravity=np.array(env.gravity, dtype=np.float64),
        payload=float(env.payload_mass),
    )


@numba.njit(cache=True, inline="always")
def _cross_into(a0, a1, a2, b0, b1, b2, out, i):
    out[i, 0] = a1 * b2 - a2 * b1
    out[i, 1] = a2 * b0 - a0 * b2
    out[i, 2] = a0 * b1 - a1 * b0


@numba.njit(cache=True)
def rnea3d_sample(axes, offsets, tip, coms, inertias, masses, gravity, payload,
                  theta, thetad, thetadd, tau, scratch):
    """Joint torques τ_i (N m, about each joint's axis) of one sample into `tau` (n,).

    theta, thetad, thetadd: full joint arrays (n,); scratch: (n + 1, 24) floats."""
    n = theta.shape[0]
    # scratch columns: R (9), ω (3), ω̇ (3), a (3), z (3), d (3) per joint; row n: the tip
    rw = np.eye(3)
    w = np.zeros(3)
    wd = np.zeros(3)
    acc = np.zeros(3)
    for k in range(3):
        acc[k] = -gravity[k]
    rot = np.empty((3, 3))
    for i in range(n + 1):
        # d_i = R_{i−1} p_i (the tip after the last link), a_i from the parent's motion
        p0, p1, p2 = (offsets[i, 0], offsets[i, 1], offsets[i, 2]) if i < n else \
            (tip[0], tip[1], tip[2])
        d0 = rw[0, 0] * p0 + rw[0, 1] * p1 + rw[0, 2] * p2
        d1 = rw[1, 0] * p0 + rw[1, 1] * p1 + rw[1, 2] * p2
        d2 = rw[2, 0] * p0 + rw[2, 1] * p1 + rw[2, 2] * p2
        c0 = wd[1] * d2 - wd[2] * d1
        c1 = wd[2] * d0 - wd[0] * d2
        c2 = wd[0] * d1 - wd[1] * d0
        e0 = w[1] * d2 - w[2] * d1
        e1 = w[2] * d0 - w[0] * d2
        e2 = w[0] * d1 - w[1] * d0
        acc[0] += c0 + w[1] * e2 - w[2] * e1
        acc[1] += c1 + w[2] * e0 - w[0] * e2
        acc[2] += c2 + w[0] * e1 - w[1] * e0
        s = scratch[i]
        s[21], s[22], s[23] = d0, d1, d2
        s[15], s[16], s[17] = acc[0], acc[1], acc[2]
        if i == n:
            break
        a0, a1, a2 = axes[i, 0], axes[i, 1], axes[i, 2]
        z0 = rw[0, 0] * a0 + rw[0, 1] * a1 + rw[0, 2] * a2
        z1 = rw[1, 0] * a0 + rw[1, 1] * a1 + rw[1, 2] * a2
        z2 = rw[2, 0] * a0 + rw[2, 1] * a1 + rw[2, 2] * a2
        qd = thetad[i]
        # ω̇_i = ω̇_{i−1} + z θ̈ + ω_{i−1} × z θ̇, then ω_i
        wd[0] += z0 * thetadd[i] + (w[1] * z2 - w[2] * z1) * qd
        wd[1] += z1 * thetadd[i] + (w[2] * z0 - w[0] * z2) * qd
        wd[2] += z2 * thetadd[i] + (w[0] * z1 - w[1] * z0) * qd
        w[0] += z0 * qd
        w[1] += z1 * qd
        w[2] += z2 * qd
        # R_i = R_{i−1} Rot(a_i, θ_i) (Rodrigues)
        ct = math.cos(theta[i])
        st = math.sin(theta[i])
        vt = 1.0 - ct
        rot[0, 0] = ct + a0 * a0 * vt
        rot[0, 1] = a0 * a1 * vt - a2 * st
        rot[0, 2] = a0 * a2 * vt + a1 * st
        rot[1, 0] = a1 * a0 * vt + a2 * st
        rot[1, 1] = ct + a1 * a1 * vt
        rot[1, 2] = a1 * a2 * vt - a0 * st
        rot[2, 0] = a2 * a0 * vt - a1 * st
        rot[2, 1] = a2 * a1 * vt + a0 * st
        rot[2, 2] = ct + a2 * a2 * vt
        rw = rw @ rot
        for r in range(3):
            for c in range(3):
                s[3 * r + c] = rw[r, c]
        s[9], s[10], s[11] = w[0], w[1], w[2]
        s[12], s[13], s[14] = wd[0], wd[1], wd[2]
        s[18], s[19], s[20] = z0, z1, z2
    # inward
    tipa = scratch[n]
    f = np.empty(3)
    nm = np.zeros(3)
    for k in range(3):
        f[k] = payload * tipa[15 + k]
    iw = np.empty((3, 3))
    for i in range(n - 1, -1, -1):
        s = scratch[i]
        r = s[0:9].reshape(3, 3)
        cl = coms[i]
        c = r @ cl
        wv = s[9:12]
        wdv = s[12:15]
        ai = s[15:18]
        ca0 = wdv[1] * c[2] - wdv[2] * c[1] + wv[1] * (wv[0] * c[1] - wv[1] * c[0]) \
            - wv[2] * (wv[2] * c[0] - wv[0] * c[2])
        ca1 = wdv[2] * c[0] - wdv[0] * c[2] + wv[2] * (wv[1] * c[2] - wv[2] * c[1]) \
            - wv[0] * (wv[0] * c[1] - wv[1] * c[0])
        ca2 = wdv[0] * c[1] - wdv[1] * c[0] + wv[0] * (wv[2] * c[0] - wv[0] * c[2]) \
            - wv[1] * (wv[1] * c[2] - wv[2] * c[1])
        m = masses[i]
        fi0 = m * (ai[0] + ca0)
        fi1 = m * (ai[1] + ca1)
        fi2 = m * (ai[2] + ca2)
        iw[:, :] = r @ inertias[i] @ r.T
        l0 = iw[0, 0] * wv[0] + iw[0, 1] * wv[1] + iw[0, 2] * wv[2]
        l1 = iw[1, 0] * wv[0] + iw[1, 1] * wv[1] + iw[1, 2] * wv[2]
        l2 = iw[2, 0] * wv[0] + iw[2, 1] * wv[1] + iw[2, 2] * wv[2]
        dn = scratch[i + 1, 21:24]  # d_{i+1}: from this link's origin to the next
        for k in range(3):
            nm[k] += iw[k, 0] * wdv[0] + iw[k, 1] * wdv[1] + iw[k, 2] * wdv[2]
        nm[0] += wv[1] * l2 - wv[2] * l1 + c[1] * fi2 - c[2] * fi1 + dn[1] * f[2] - dn[2] * f[1]
        nm[1] += wv[2] * l0 - wv[0] * l2 + c[2] * fi0 - c[0] * fi2 + dn[2] * f[0] - dn[0] * f[2]
        nm[2] += wv[0] * l1 - wv[1] * l0 + c[0] * fi1 - c[1] * fi0 + dn[0] * f[1] - dn[1] * f[0]
        f[0] += fi0
        f[1] += fi1
        f[2] += fi2
        tau[i] = s[18] * nm[0] + s[19] * nm[1] + s[20] * nm[2]


@numba.njit(cache=True)
def _rnea3d_range(axes, offsets, tip, coms, inertias, masses, gravity, payload,
                  fixed_angles, moving, q, qd, qdd, out, start, stop):
    """out[k] for samples start ≤ k < stop, one after the other."""
    nj = fixed_angles.shape[0]
    dof = moving.shape[0]
    theta = fixed_angles.copy()
    thetad = np.zeros(nj)
    thetadd = np.zeros(nj)
    tau = np.empty(nj)
    scratch = np.empty((nj + 1, 24))
    for k in range(start, stop):
        scatter_moving(theta, thetad, thetadd, moving, q[k], qd[k], qdd[k])
        rnea3d_sample(axes, offsets, tip, coms, inertias, masses, gravity, payload,
                      theta, thetad, thetadd, tau, scratch)
        for j in range(dof):
            out[k, j] = tau[moving[j]]


@numba.njit(parallel=True, cache=True)
def _rnea3d_batch(axes, offsets, tip, coms, inertias, masses, gravity, payload,
                  fixed_angles, moving, q, qd, qdd, out):
    n_samples = q.shape[0]
    n_chunks = (n_samples + _CHUNK - 1) // _CHUNK
    for chunk in numba.prange(n_chunks):
        _rnea3d_range(axes, offsets, tip, coms, inertias, masses, gravity, payload,
                      fixed_angles, moving, q, qd, qdd, out, chunk * _CHUNK,
                      min(n_samples, (chunk + 1) * _CHUNK))


def inverse_dynamics_3d(arm: Arm, env: Environment, q: np.ndarray, qd: np.ndarray,
                        qdd: np.ndarray, params: Rnea3dParams | None = None) -> np.ndarray:
    """Moving-joint torques (N, dof) for contiguous float arrays q, qd, qdd (N, dof)."""
    p = rnea3d_params(arm, env) if params is None else params
    fixed = np.array([j.angle if j.fixed else 0.0 for j in arm.joints], dtype=np.float64)
    moving = np.array(arm.moving, dtype=np.int64)
    out = np.empty_like(q)
    if q.shape[0] <= _CHUNK:  # one chunk: no parallel region (its start costs more than it)
        _rnea3d_range(*p, fixed, moving, q, qd, qdd, out, 0, q.shape[0])
    else:
        _rnea3d_batch(*p, fixed, moving, q, qd, qdd, out)
    return out
