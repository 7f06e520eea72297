"""Recursive Newton–Euler inverse dynamics of the planar serial arm (docs/method.md §4;
thesis App. A, corrected as in docs/method.md §10 item 8).

The textbook algorithm (e.g. Craig, *Introduction to Robotics*, §6.5) specialised to a chain
whose joint axes are all parallel to the world x axis. Everything is expressed in the world
frame; a vector is its (y, z) pair, an angular quantity its x component, and for a scalar ω
about x and a planar r:  ω × r = ω (-r_z, r_y),  ω × (ω × r) = -ω² r,  (r × f)_x = r_y f_z -
r_z f_y. Links are homogeneous solid cylinders (COM on the axis at c_i, inertia I_i about the
transverse axis through the COM); ω × (I ω) vanishes because x is a principal axis.

Outward, from the base (a_0 = -g: gravity as a base acceleration):
    φ_i = φ_{i-1} + θ_i,  ω_i = ω_{i-1} + θ̇_i,  ω̇_i = ω̇_{i-1} + θ̈_i,  u_i = (-sin φ_i, cos φ_i)
    a_{i+1} = a_i + ω̇_i × (l_i u_i) - ω_i² l_i u_i                  (joint J_{i+1})
    a_Ci    = a_i + ω̇_i × (c_i u_i) - ω_i² c_i u_i                  (COM of L_i)
Inward, from the tip (the payload m_p is a point mass at J_{n+1}, f_{n+1} = m_p a_{n+1}):
    f_i = m_i a_Ci + f_{i+1}
    n_i = I_i ω̇_i + (c_i u_i) × (m_i a_Ci) + (l_i u_i) × f_{i+1} + n_{i+1}
f_i, n_i are the force and the moment (about J_i) that L_{i-1} exerts on L_i; the joint torque
is τ_i = n_i — the actuator torque, the same convention as pinocchio.rnea.

The per-sample kernel `rnea_sample` is allocation-free: the outward pass carries only scalars
to the tip and parks φ_i in `tau[i]`; the inward pass walks back, undoing the outward
recursions (ω, ω̇, a) and overwriting `tau[i]` with n_i. It can be called from other njit code;
it is compiled with inline="always" (numba IR inlining into the caller) so that the batch loop
does not pay for a real call per sample.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from myoarm.host.dynamics.chain import scatter_moving
from myoarm.host.model.arm import Arm, Environment

_CHUNK = 512  # samples per parallel work item in the batch kernel


class RneaParams(NamedTuple):
    """The arrays and scalars `rnea_sample` needs, one entry per link (= per joint)."""

    lengths: np.ndarray  # l_i, m
    coms: np.ndarray  # c_i, distance of the COM from J_i along the link, m
    masses: np.ndarray  # m_i, kg
    inertias: np.ndarray  # I_i, transverse, about the COM, kg m²
    gravity_y: float  # m/s², world frame
    gravity_z: float
    payload: float  # point mass at the tip J_{n+1}, kg


def rnea_params(arm: Arm, env: Environment) -> RneaParams:
    """Pack an arm and an environment for `rnea_sample`."""
    links = arm.links
    if not arm.planar:
        raise ValueError(f"{arm.name}: not a planar arm (joint axes or positions, or 3-D link "
                         "inertia given): use myoarm.host.dynamics.rnea3d")
    if len(links) != len(arm.joints):
        raise ValueError(f"{arm.name}: {len(arm.joints)} joints but {len(links)} links")
    return RneaParams(
        lengths=np.array([lk.length for lk in links], dtype=np.float64),
        coms=np.array([lk.com for lk in links], dtype=np.float64),
        masses=np.array([lk.mass for lk in links], dtype=np.float64),
        inertias=np.array([lk.inertia_transverse for lk in links], dtype=np.float64),
        gravity_y=float(env.gravity[1]),
        gravity_z=float(env.gravity[2]),
        payload=float(env.payload_mass),
    )


def fixed_angles(arm: Arm) -> np.ndarray:
    """(n_joints,) rad: the fixed joints' angles, 0 at the moving ones — the full joint array
    into which a sample's moving-joint angles are written (Arm.moving order)."""
    return np.array([j.angle if j.fixed else 0.0 for j in arm.joints], dtype=np.float64)


@numba.njit(cache=True, inline="always")
def rnea_sample(lengths, coms, masses, inertias, gy, gz, payload, theta, thetad, thetadd, tau):
    """Joint torques of one sample (docs/method.md §4): writes τ_i (N m) of every joint into `tau`.

    theta, thetad, thetadd: full joint arrays (n_joints,), rad, rad/s, rad/s²; a fixed joint has
    its constant angle and zero rate. `tau` (n_joints,) may not alias the inputs.
    """
    n = theta.shape[0]
    # outward: angles, rates and the acceleration of J_{i+1}, base acceleration -g
    phi = 0.0
    w = 0.0
    wd = 0.0
    ay = -gy
    az = -gz
    for i in range(n):
        phi += theta[i]
        w += thetad[i]
        wd += thetadd[i]
        tau[i] = phi  # scratch: φ_i, read back by the inward pass
        uy = -math.sin(phi)
        uz = math.cos(phi)
        w2 = w * w
        ln = lengths[i]
        ay += ln * (-wd * uz - w2 * uy)  # a_{i+1} = a_i + ω̇ × l u - ω² l u
        az += ln * (wd * uy - w2 * uz)
    # inward: from the payload at the tip back to J_0
    fy = payload * ay  # f_{n+1}: force L_n exerts on the payload
    fz = payload * az
    nx = 0.0
    for i in range(n - 1, -1, -1):
        phi = tau[i]
        uy = -math.sin(phi)
        uz = math.cos(phi)
        w2 = w * w
        ty = -wd * uz - w2 * uy  # (ω̇ × u - ω² u), per unit length along L_i
        tz = wd * uy - w2 * uz
        ln = lengths[i]
        ay -= ln * ty  # undo the outward step: a_i
        az -= ln * tz
        c = coms[i]
        m = masses[i]
        ffy = m * (ay + c * ty)  # m_i a_Ci
        ffz = m * (az + c * tz)
        nx += inertias[i] * wd + c * (uy * ffz - uz * ffy) + ln * (uy * fz - uz * fy)
        fy += ffy
        fz += ffz
        tau[i] = nx
        w -= thetad[i]
        wd -= thetadd[i]


@numba.njit(cache=True)
def _rnea_range(
    lengths, coms, masses, inertias, gy, gz, payload, fixed_angles, moving, q, qd, qdd, out,
    start, stop
):
    """out[k] = moving-joint torques of samples start ≤ k < stop, one after the other."""
    n_joints = fixed_angles.shape[0]
    dof = moving.shape[0]
    theta = fixed_angles.copy()
    thetad = np.zeros(n_joints)
    thetadd = np.zeros(n_joints)
    tau = np.empty(n_joints)
    for k in range(start, stop):
        scatter_moving(theta, thetad, thetadd, moving, q[k], qd[k], qdd[k])
        rnea_sample(
            lengths, coms, masses, inertias, gy, gz, payload, theta, thetad, thetadd, tau
        )
        for j in range(dof):
            out[k, j] = tau[moving[j]]


@numba.njit(parallel=True, cache=True)
def _rnea_batch(
    lengths, coms, masses, inertias, gy, gz, payload, fixed_angles, moving, q, qd, qdd, out
):
    """out[k] = moving-joint torques of sample k; q, qd, qdd, out are (N, dof)."""
    n_samples = q.shape[0]
    n_chunks = (n_samples + _CHUNK - 1) // _CHUNK
    for chunk in numba.prange(n_chunks):
        _rnea_range(lengths, coms, masses, inertias, gy, gz, payload, fixed_angles, moving,
                    q, qd, qdd, out, chunk * _CHUNK, min(n_samples, (chunk + 1) * _CHUNK))


def _as_samples(x: np.ndarray, dof: int, name: str) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dof:
        raise ValueError(f"{name} must have shape (N, {dof}) or ({dof},), got {np.shape(x)}")
    return a


def inverse_dynamics(
    arm: Arm,
    env: Environment,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    params: RneaParams | None = None,
) -> np.ndarray:
    """Moving-joint torques τ (N m) for samples of moving-joint q, q̇, q̈ (rad, rad/s, rad/s²).

    q, qd, qdd: (N, dof) → τ (N, dof); a single sample (dof,) → (dof,). `params` may be passed
    to skip re-packing the arm (it must be `rnea_params(arm, env)`).
    """
    dof = arm.dof
    single = np.ndim(q) == 1
    qs = _as_samples(q, dof, "q")
    qds = _as_samples(qd, dof, "qd")
    qdds = _as_samples(qdd, dof, "qdd")
    if not qs.shape[0] == qds.shape[0] == qdds.shape[0]:
        raise ValueError(
            f"q, qd, qdd hold different sample counts: {qs.shape[0]}, {qds.shape[0]}, "
            f"{qdds.shape[0]}"
        )
    if not arm.planar:  # joint axes not all parallel, or 3-D inertial data: rnea3d.py
        from myoarm.host.dynamics.rnea3d import Rnea3dParams, inverse_dynamics_3d

        p3 = params if isinstance(params, Rnea3dParams) else None
        out = inverse_dynamics_3d(arm, env, qs, qds, qdds, p3)
        return out[0] if single else out
    p = rnea_params(arm, env) if params is None else params
    moving = np.array(arm.moving, dtype=np.int64)
    out = np.empty_like(qs)
    if qs.shape[0] <= _CHUNK:  # one chunk: no parallel region (its start costs more than it)
        _rnea_range(*p, fixed_angles(arm), moving, qs, qds, qdds, out, 0, qs.shape[0])
    else:
        _rnea_batch(*p, fixed_angles(arm), moving, qs, qds, qdds, out)
    return out[0] if single else out
