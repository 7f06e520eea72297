"""The joint-torque regressor of the planar arm: τ = Y(q, q̇, q̈) π + τ_payload (docs/method.md
§16, eq. I1–I4).

Inverse dynamics is linear in each link's standard parameters π_i = (J_i, h_i, m_i): its
moment of inertia about its proximal joint J_i, its first moment h_i = m_i c_i along its axis
and its mass (`standard_parameters`). With the outward quantities of the Newton–Euler pass
(myoarm.host.dynamics.rnea: the absolute angle φ_i, ω_i, ω̇_i, the acceleration a_i of J_i with
gravity as a base acceleration, the position p_i of J_i, the unit vector u_i along L_i and
v_i = (−u_z, u_y) across it), link i exerts on the chain the force and the moment about J_i

    F_i = m_i a_i + h_i (ω̇_i v_i − ω_i² u_i),     N_i = J_i ω̇_i + h_i (u_i × a_i)

and the torque at a moving joint j ≤ i collects N_i + (p_i − p_j) × F_i. The payload, a known
point mass at the tip, gives τ_payload. Everything is vectorised over samples; links before the
first moving joint, which nothing moves, get zero columns.
"""

from __future__ import annotations

import numpy as np

from myoarm.host.model.arm import Arm, Environment

PARAMETERS = ("J", "h", "m")  # per link, in this order: kg m² about J_i, kg m, kg


def parameter_names(arm: Arm) -> tuple[str, ...]:
    """`J_L1`, `h_L1`, `m_L1`, … in the order of the regressor's columns."""
    return tuple(f"{p}_{link.name}" for link in arm.links for p in PARAMETERS)


def standard_parameters(arm: Arm) -> np.ndarray:
    """π (3 per link): J_i about the proximal joint, h_i = m_i c_i, m_i (eq. I1)."""
    out = []
    for link in arm.links:
        # eq. I1
        out += [link.inertia_about_joint, link.first_moment, link.mass]
    return np.array(out, dtype=float)


def _cross(ry, rz, fy, fz):
    return ry * fz - rz * fy


def _outward(arm: Arm, env: Environment, q, qd, qdd):
    """Per link i, arrays (N,): φ, ω, ω̇, a_y, a_z (of J_i), p_y, p_z (of J_i); and the tip's
    a and p. Fixed joints keep their angle and add no rate."""
    n = q.shape[0]
    phi = np.zeros(n)
    w = np.zeros(n)
    wd = np.zeros(n)
    ay = np.full(n, -float(env.gravity[1]))
    az = np.full(n, -float(env.gravity[2]))
    py = np.zeros(n)
    pz = np.zeros(n)
    links = []
    k = 0
    for joint, link in zip(arm.joints, arm.links, strict=True):
        if joint.fixed:
            phi = phi + joint.angle
        else:
            phi = phi + q[:, k]
            w = w + qd[:, k]
            wd = wd + qdd[:, k]
            k += 1
        links.append((phi, w, wd, ay, az, py, pz))
        uy, uz = -np.sin(phi), np.cos(phi)
        ln = link.length
        # eq. I2: a_{i+1} = a_i + ω̇ × l u − ω² l u,  p_{i+1} = p_i + l u
        ay = ay + ln * (-wd * uz - w * w * uy)
        az = az + ln * (wd * uy - w * w * uz)
        py = py + ln * uy
        pz = pz + ln * uz
    return links, (ay, az, py, pz)


def joint_torque_regressor(arm: Arm, env: Environment, q, qd, qdd
                           ) -> tuple[np.ndarray, np.ndarray]:
    """(Y, τ_payload) for samples of moving-joint q, q̇, q̈ (N, dof), rad, rad/s, rad/s²:
    Y (N, dof, 3·links) with τ = Y @ standard_parameters(arm) + τ_payload (N, dof), N·m."""
    q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
    n, dof = q.shape
    if dof != arm.dof or qd.shape != q.shape or qdd.shape != q.shape:
        raise ValueError(f"q, qd, qdd must be (N, {arm.dof}), got {q.shape}, {qd.shape}, "
                         f"{qdd.shape}")
    links, (ty, tz, tpy, tpz) = _outward(arm, env, q, qd, qdd)
    y = np.zeros((n, dof, 3 * len(arm.links)))
    payload = np.zeros((n, dof))
    for jd, j in enumerate(arm.moving):
        pjy, pjz = links[j][5], links[j][6]
        for i in range(j, len(arm.links)):
            phi, w, wd, ay, az, py, pz = links[i]
            uy, uz = -np.sin(phi), np.cos(phi)
            ry, rz = py - pjy, pz - pjz
            # eq. I3: columns of J_i, h_i, m_i in τ_j
            y[:, jd, 3 * i] = wd
            y[:, jd, 3 * i + 1] = (_cross(uy, uz, ay, az)
                                   + _cross(ry, rz, -wd * uz - w * w * uy, wd * uy - w * w * uz))
            y[:, jd, 3 * i + 2] = _cross(ry, rz, ay, az)
        # eq. I4: the payload at the tip
        payload[:, jd] = env.payload_mass * _cross(tpy - pjy, tpz - pjz, ty, tz)
    return y, payload
