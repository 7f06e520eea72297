"""The Pinocchio model equivalent to an Arm in an Environment (an independent reference for
myoarm.host.dynamics.rnea; used by `myoarm bench estimator` and the tests).

Mapping (docs/method.md §2, §4): joint J_i sits on the z axis of the previous joint's frame at the
previous link's length; a moving joint is a revolute joint about its own x axis (JointModelRX);
a fixed joint is folded into the placement of what follows it (a constant rotation about x).
Link L_i is a solid cylinder along its frame's z axis, COM at l_i/2, inertia
diag(I_t, I_t, I_axial). The payload is a point mass at the tip. Pinocchio's configuration
vector is then exactly our moving-joint angles in chain order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from myoarm.host.model.arm import Arm, Environment


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def build_pinocchio_model(arm: Arm, env: Environment) -> Any:
    """A pinocchio.Model of `arm` with `env`'s gravity and payload (raises ImportError)."""
    import pinocchio as pin

    model = pin.Model()
    model.gravity.linear = np.asarray(env.gravity, dtype=float)
    parent = 0  # universe
    # Placement of the next joint's frame relative to `parent`'s frame.
    placement = pin.SE3.Identity()
    for i, (joint, link) in enumerate(zip(arm.joints, arm.links, strict=True)):
        if joint.fixed:
            frame = placement * pin.SE3(_rot_x(joint.angle), np.zeros(3))
        else:
            parent = model.addJoint(parent, pin.JointModelRX(), placement, joint.name)
            frame = pin.SE3.Identity()
        # the body (a solid cylinder unless the file gives its COM or inertia) and each point
        # mass as a body of its own, written out here rather than taken from Link's combined
        # figures so the reference stays independent of the code it checks (docs/method.md §4)
        m, r, ln = link.body_mass, link.radius, link.length
        c = ln / 2 if link.body_com is None else link.body_com
        i_t = m * (3.0 * r**2 + ln**2) / 12.0 if link.body_inertia is None else link.body_inertia
        inertia = pin.Inertia(m, np.array([0.0, 0.0, c]), np.diag([i_t, i_t, m * r**2 / 2]))
        model.appendBodyToJoint(parent, inertia, frame)
        for point in link.point_masses:
            at = frame * pin.SE3(np.eye(3), np.array([0.0, 0.0, point.at]))
            model.appendBodyToJoint(parent, pin.Inertia(point.mass, np.zeros(3),
                                                        np.zeros((3, 3))), at)
        # the next joint: l_i further along this link's z axis
        placement = frame * pin.SE3(np.eye(3), np.array([0.0, 0.0, link.length]))
        if i == len(arm.joints) - 1 and env.payload_mass > 0.0:
            point = pin.Inertia(env.payload_mass, np.zeros(3), np.zeros((3, 3)))
            model.appendBodyToJoint(parent, point, placement)
    return model


def pinocchio_rnea_loop(model: Any, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """pin.rnea once per sample in a Python loop; (N, dof) in, (N, dof) out."""
    import pinocchio as pin

    data = model.createData()
    out = np.empty_like(q)
    rnea = pin.rnea
    for i, (qi, vi, ai) in enumerate(zip(q, qd, qdd, strict=True)):
        out[i] = rnea(model, data, qi, vi, ai)
    return out
