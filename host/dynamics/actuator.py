"""The servos between current and link: what a servo's sensed current says about the torque it
delivers to the arm (docs/method.md §16, eq. I5–I6).

Per moving joint j, with k_j the servo's torque per amp (or its stall torque, for a servo that
reports load instead of current) and c_j its logged `cur`:

    k_j c_j = τ_arm,j + I_a,j q̈_j + F_c,j tanh(q̇_j / ε_j) + F_v,j q̇_j + k_j i_0,j      (eq. I5)

the rotor's reflected inertia I_a, Coulomb friction F_c as it shows in the current (the gear's
friction plus the no-load current's share), viscous friction F_v and the sensor's offset i_0.
So the torque the servo delivers to the link is

    τ_servo,j = k_j (c_j − i_0,j) − F_c,j tanh(q̇_j / ε_j) − F_v,j q̇_j − I_a,j q̈_j      (eq. I6)

The figures come from the arm file's [[actuators]] (fitted by `myoarm identify`) and, for what
it leaves out, the servo's firmware profile.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from myoarm.firmware_profiles import Profile, torque_factors
from myoarm.host.model.arm import Arm

ACTUATOR_PARAMETERS = ("rotor_inertia", "coulomb", "viscous", "offset")  # kg m², N·m, N·m·s, A
ACTUATOR_UNITS = ("kg m²", "N·m", "N·m·s/rad", "A")


def _frozen(values) -> np.ndarray:
    out = np.array(values, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Actuators:
    """Per moving joint (arrays of length dof): the figures of eq. I5."""

    joints: tuple[str, ...]
    factor: np.ndarray  # k_j: N·m per unit of `cur` (A, or fraction of stall)
    torque_per_amp: np.ndarray  # N·m/A: what the offset in A is worth
    rotor_inertia: np.ndarray  # kg m²
    coulomb: np.ndarray  # N·m
    viscous: np.ndarray  # N·m·s/rad
    offset: np.ndarray  # A
    smoothing: np.ndarray  # ε, rad/s

    def servo_torque(self, cur, qd, qdd) -> np.ndarray:
        """τ_servo (…, dof), N·m: the torque delivered to the links (eq. I6); NaN stays NaN."""
        cur, qd, qdd = (np.asarray(x, dtype=float) for x in (cur, qd, qdd))
        # eq. I6
        return (self.factor * cur - self.torque_per_amp * self.offset
                - self.coulomb * np.tanh(qd / self.smoothing) - self.viscous * qd
                - self.rotor_inertia * qdd)

    def regressor(self, qd, qdd) -> np.ndarray:
        """(N, dof, 4·dof): the columns of eq. I5's actuator terms, parameters ordered per
        joint as ACTUATOR_PARAMETERS; times `vector()` it gives k c − τ_arm."""
        qd, qdd = np.atleast_2d(qd), np.atleast_2d(qdd)
        n, dof = qd.shape
        out = np.zeros((n, dof, 4 * dof))
        for j in range(dof):
            # eq. I5
            out[:, j, 4 * j] = qdd[:, j]
            out[:, j, 4 * j + 1] = np.tanh(qd[:, j] / self.smoothing[j])
            out[:, j, 4 * j + 2] = qd[:, j]
            out[:, j, 4 * j + 3] = self.torque_per_amp[j]
        return out

    def vector(self) -> np.ndarray:
        """The figures as one vector in `regressor`'s column order."""
        return np.column_stack([self.rotor_inertia, self.coulomb, self.viscous,
                                self.offset]).ravel()


def actuators_of(arm: Arm, profiles: Sequence[Profile]) -> Actuators:
    """The arm's [[actuators]] over its servos' profiles (one profile per moving joint)."""
    if len(profiles) != arm.dof:
        raise ValueError(f"{arm.name}: {arm.dof} moving joints but {len(profiles)} profiles")
    rows = []
    for j, p in zip(arm.moving, profiles, strict=True):
        a, m = arm.actuator(j), p.motor

        def own(value, default):
            return default if value is None else value

        rows.append((own(a.rotor_inertia, m.rotor_inertia),
                     own(a.coulomb_friction, m.coulomb_current_equivalent),
                     own(a.viscous_friction, m.viscous_friction), a.current_offset,
                     m.coulomb_smoothing, m.torque_per_amp))
    r = np.array(rows, dtype=float)
    return Actuators(tuple(arm.joint_names), _frozen(torque_factors(profiles)), _frozen(r[:, 5]),
                     _frozen(r[:, 0]), _frozen(r[:, 1]), _frozen(r[:, 2]), _frozen(r[:, 3]),
                     _frozen(r[:, 4]))
