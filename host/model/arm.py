"""The frozen arm description: joints, links, muscles (docs/method.md §2, §3, §5, §8).

Everything here is immutable once built and in SI units (m, kg, N, rad, s). Algorithms take a
model plus arrays of samples; nothing in this module holds per-sample state.

Geometry (docs/method.md §2): joint J_i rotates about its frame's x axis; link L_i joins J_i to
J_{i+1} along the (rotated) z axis, so the arm moves in the y-z plane. The absolute angle of L_i
is θ_0 + … + θ_i. ``joints[i]`` is the proximal joint of ``links[i]``; the free end J_{n+1} is
``Arm.tip``.

Muscles (docs/method.md §3): muscle k spans joint J_j (a moving joint, j ≥ 1) and attaches to
link L_{j-1} (origin) and link L_j (insertion), both on the same side of the arm: ``side = +1``
is φ = +90° (+y in the link frame), ``side = -1`` is φ = −90°. Heights are measured from each
link's proximal joint along its axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np


def _frozen(values) -> np.ndarray:
    out = np.array(values, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Joint:
    name: str
    fixed: bool = False
    angle: float = 0.0  # rad; the constant angle of a fixed joint (unused when moving)
    lower: float = -math.pi  # rad; range of a moving joint
    upper: float = math.pi


@dataclass(frozen=True)
class Link:
    """A homogeneous solid cylinder (docs/method.md §2): its mass includes the muscles on it."""

    name: str
    length: float  # m, J_i to J_{i+1}
    radius: float  # m
    mass: float  # kg

    @property
    def com(self) -> float:
        """Distance of the centre of mass from the proximal joint, m."""
        return 0.5 * self.length

    @property
    def inertia_transverse(self) -> float:
        """Moment of inertia about a transverse axis through the COM, kg m² (docs/method.md §4)."""
        return self.mass * (3.0 * self.radius**2 + self.length**2) / 12.0

    @property
    def inertia_axial(self) -> float:
        """Moment of inertia about the link axis, kg m² (docs/method.md §4)."""
        return 0.5 * self.mass * self.radius**2


@dataclass(frozen=True)
class Attachment:
    link: int  # index into Arm.links
    side: int  # +1: φ = +90° (+y), -1: φ = -90° (-y)
    height: float  # m from the link's proximal joint along its axis


@dataclass(frozen=True)
class Muscle:
    """One musculotendon unit spanning one joint (Zajac 1989 as in docs/method.md §5)."""

    name: str
    joint: int  # index of the spanned (moving) joint in Arm.joints
    origin: Attachment  # on links[joint - 1]
    insertion: Attachment  # on links[joint]
    max_isometric_force: float  # F0^M, N
    optimal_fiber_length: float  # l0^M, m
    pennation_at_rest: float  # α0, rad
    rest_length: float  # l^MT when relaxed (fiber at l0^M, tendon at slack), m
    rest_angle: float  # angle of the spanned joint at which rest_length holds, rad
    max_contraction_velocity: float  # v0^M, m/s
    tendon_slack_length: float  # l0^T, m

    @property
    def side(self) -> int:
        return self.origin.side

    @property
    def fiber_height(self) -> float:
        """W = l0^M sin α0, the constant height of the pennate fiber (eq. 17), m."""
        return self.optimal_fiber_length * math.sin(self.pennation_at_rest)


@dataclass(frozen=True)
class Arm:
    name: str
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    muscles: tuple[Muscle, ...]
    tip: str = "tip"
    description: str = ""
    source: Path | None = field(default=None, compare=False)

    @cached_property
    def moving(self) -> tuple[int, ...]:
        """Indices of the moving joints, in chain order (the generalized coordinates)."""
        return tuple(i for i, j in enumerate(self.joints) if not j.fixed)

    @property
    def dof(self) -> int:
        return len(self.moving)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the moving joints (CSV columns q_<name>, tau_<name>)."""
        return tuple(self.joints[i].name for i in self.moving)

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    @cached_property
    def lower(self) -> np.ndarray:
        """Lower limits of the moving joints, rad (read-only: the model is frozen)."""
        return _frozen([self.joints[i].lower for i in self.moving])

    @cached_property
    def upper(self) -> np.ndarray:
        """Upper limits of the moving joints, rad (read-only)."""
        return _frozen([self.joints[i].upper for i in self.moving])

    def full_angles(self, q: np.ndarray) -> np.ndarray:
        """Moving-joint angles (..., dof) → all joint angles (..., n_joints), fixed ones filled."""
        q = np.asarray(q, dtype=float)
        out = np.empty(q.shape[:-1] + (len(self.joints),))
        for i, j in enumerate(self.joints):
            if j.fixed:
                out[..., i] = j.angle
        out[..., list(self.moving)] = q
        return out

    def dof_index(self, joint: int) -> int:
        """Position of joint index `joint` among the moving joints."""
        return self.moving.index(joint)


@dataclass(frozen=True)
class Environment:
    """Gravity and a payload carried as a point mass at the tip (docs/method.md §8: A, B, C)."""

    name: str
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s², world frame
    payload_mass: float = 0.0  # kg at the tip J_{n+1}
    description: str = ""
    source: Path | None = field(default=None, compare=False)


@dataclass(frozen=True)
class CosineMotion:
    """The motion of eq. 25 per moving joint: start angle, delta, duration T."""

    name: str
    duration: float  # T, s
    start: tuple[float, ...]  # θ_i(0), rad, per moving joint
    delta: tuple[float, ...]  # Δθ_i, rad
    description: str = ""
    source: Path | None = field(default=None, compare=False)
