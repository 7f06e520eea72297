"""The frozen arm description: joints, links, muscles (docs/method.md §2, §3, §5, §8).

Everything here is immutable once built and in SI units (m, kg, N, rad, s). Algorithms take a
model plus arrays of samples; nothing in this module holds per-sample state.

Geometry (docs/method.md §2): joint J_i rotates about its frame's x axis; link L_i joins J_i to
J_{i+1} along the (rotated) z axis, so the arm moves in the y-z plane. The absolute angle of L_i
is θ_0 + … + θ_i. ``joints[i]`` is the proximal joint of ``links[i]``; the free end J_{n+1} is
``Arm.tip``.

Arms in 3-D (docs/formats.md "Arm in 3-D"): a joint may turn about an axis of its own and sit
anywhere in its parent link's frame, a link may carry a full centre-of-mass vector and inertia
tensor. At zero angles every link frame is parallel to its parent's. `Arm.planar` tells whether
an arm is the planar case above (then the planar kernels run, bit for bit as before).

Muscles (docs/method.md §3): muscle k spans joint J_j (a moving joint, j ≥ 1) and attaches to
link L_{j-1} (origin) and link L_j (insertion), both on the same side of the arm: ``side = +1``
is φ = +90° (+y in the link frame), ``side = -1`` is φ = −90°. Heights are measured from each
link's proximal joint along its axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path

import numpy as np


def _frozen(values) -> np.ndarray:
    out = np.array(values, dtype=float)
    out.setflags(write=False)
    return out


DEFAULT_STOP_MARGIN = math.radians(3.0)  # a real arm's stops sit a little beyond its range


@dataclass(frozen=True)
class Joint:
    name: str
    fixed: bool = False
    angle: float = 0.0  # rad; the constant angle of a fixed joint (unused when moving)
    lower: float = -math.pi  # rad; range of a moving joint (the software limits)
    upper: float = math.pi
    stop_margin: float = DEFAULT_STOP_MARGIN  # rad: the mechanical stops, beyond the range
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)  # unit, in the parent link's frame
    position: tuple[float, float, float] | None = None  # m in the parent link's frame;
    #                                                      None: (0, 0, parent length)


@dataclass(frozen=True)
class PointMass:
    """A small body fixed on a link's axis, e.g. a servo at the elbow (docs/method.md §16)."""

    at: float  # m from the link's proximal joint along its axis
    mass: float  # kg


@dataclass(frozen=True)
class Link:
    """A link's body plus point masses on its axis (docs/method.md §2, §16).

    The body is the thesis's homogeneous solid cylinder unless the arm file gives its centre of
    mass (`body_com`) or its inertia (`body_inertia`); its mass includes the muscles on it.
    `mass`, `com` and `inertia_transverse` are those of the whole link (body and point masses),
    the figures inverse dynamics uses."""

    name: str
    length: float  # m, J_i to J_{i+1}
    radius: float  # m
    body_mass: float  # kg
    body_com: float | None = None  # m from J_i along the axis; None: length/2
    body_inertia: float | None = None  # kg m², about the body's COM and the joint axis;
    #                                    None: the cylinder's m(3r² + l²)/12
    point_masses: tuple[PointMass, ...] = ()
    body_com_xyz: tuple[float, float, float] | None = None  # m, the body's COM in the link
    #                                                         frame (instead of body_com)
    body_inertia_tensor: tuple[float, ...] | None = None  # kg m², (Ixx, Iyy, Izz, Ixy, Ixz,
    #                                  Iyz) about the body's COM, link-frame axes (instead of
    #                                  body_inertia)

    @property
    def homogeneous(self) -> bool:
        """True for the thesis's plain cylinder (no explicit inertial data, no point mass)."""
        return (self.body_com is None and self.body_inertia is None and not self.point_masses
                and self.body_com_xyz is None and self.body_inertia_tensor is None)

    @property
    def full_inertial(self) -> bool:
        """True when the link gives a COM vector or an inertia tensor (a 3-D link)."""
        return self.body_com_xyz is not None or self.body_inertia_tensor is not None

    @property
    def mass(self) -> float:
        """Mass of the whole link, kg."""
        return self.body_mass + sum(p.mass for p in self.point_masses)

    @property
    def _body_c(self) -> float:
        return 0.5 * self.length if self.body_com is None else self.body_com

    @property
    def first_moment(self) -> float:
        """m·c of the whole link about its proximal joint, kg m."""
        return self.body_mass * self._body_c + sum(p.mass * p.at for p in self.point_masses)

    @property
    def inertia_about_joint(self) -> float:
        """Moment of inertia of the whole link about its proximal joint's axis, kg m²."""
        body_i = self.body_inertia
        if body_i is None:
            body_i = self.body_mass * (3.0 * self.radius**2 + self.length**2) / 12.0
        points = sum(p.mass * p.at**2 for p in self.point_masses)
        return body_i + self.body_mass * self._body_c**2 + points

    @property
    def com(self) -> float:
        """Distance of the whole link's centre of mass from the proximal joint, m (the middle
        of a massless link)."""
        m = self.mass
        return self.first_moment / m if m > 0 else 0.5 * self.length

    @property
    def inertia_transverse(self) -> float:
        """Moment of inertia of the whole link about a transverse axis through its COM, kg m²
        (docs/method.md §4; §16 with point masses or explicit data)."""
        return self.inertia_about_joint - self.mass * self.com**2

    @property
    def inertia_axial(self) -> float:
        """Moment of inertia about the link axis, kg m² (the body as a cylinder; point masses
        on the axis add none). Planar motion never needs it; exports do."""
        return 0.5 * self.body_mass * self.radius**2


@dataclass(frozen=True)
class Attachment:
    link: int  # index into Arm.links
    side: int  # +1: φ = +90° (+y), -1: φ = -90° (-y)
    height: float  # m from the link's proximal joint along its axis


@dataclass(frozen=True)
class PolynomialPath:
    """A function-based path (docs/formats.md "Arm in 3-D"): over the crossed joints' angles
    q_1 … q_d (rad), l^MT(q) = Σ_t c_t Π_k q_k^e_tk (m); moment arms r_k = −∂l^MT/∂q_k."""

    exponents: tuple[tuple[int, ...], ...]  # e_tk: per term t, per crossed joint k
    coefficients: tuple[float, ...]  # c_t, m


@dataclass(frozen=True)
class SplinePath:
    """A function-based path (docs/formats.md "Arm in 3-D", docs/method.md §20 eq. P3): l^MT
    is the tensor-product not-a-knot cubic spline through `values` on the regular grid
    q_k = lower_k + i_k step_k, i_k = 0 … shape_k − 1, of the crossed joints (rad); beyond the
    grid the edge cells' cubics go on. Moment arms r_k = −∂l^MT/∂q_k."""

    lower: tuple[float, ...]  # rad, per crossed joint
    step: tuple[float, ...]  # rad, > 0
    shape: tuple[int, ...]  # grid points per crossed joint, ≥ 4
    values: tuple[float, ...]  # m, l^MT at the grid points, C order (the last joint fastest)


@dataclass(frozen=True)
class PathPoint:
    """A point a muscle's drawn path passes (origin, via point, insertion), fixed to a link."""

    link: int  # index into Arm.links
    position: tuple[float, float, float]  # m, in the link's frame


@dataclass(frozen=True)
class ThelenCurves:
    """The curve parameters of OpenSim's Thelen2003Muscle (docs/method.md §20); the defaults are
    OpenSim's."""

    fmax_tendon_strain: float = 0.04  # ε0^T: tendon strain at F0
    fmax_muscle_strain: float = 0.6  # ε0^M: fiber strain at F0 (passive)
    kshape_active: float = 0.45  # γ: the force-length Gaussian's width
    kshape_passive: float = 5.0  # k_PE: the passive curve's shape
    af: float = 0.25  # A_f: the force-velocity shape
    flen: float = 1.4  # F_len: eccentric force at the limit, F0
    fv_linear_extrap_threshold: float = 0.95  # of F_len where the curve goes on linearly
    max_pennation: float = math.acos(0.1)  # α_max, rad

    @property
    def values(self) -> tuple[float, ...]:
        return tuple(getattr(self, f.name) for f in fields(self))


@dataclass(frozen=True)
class Muscle:
    """One musculotendon unit (Zajac 1989 as in docs/method.md §5). A surface muscle spans one
    joint with attachments on the links beside it (§3); a polynomial muscle (`path` set) crosses
    the joints `crossed` with a function-based path, and `points` only draw it."""

    name: str
    joint: int | None  # index of the spanned (moving) joint in Arm.joints; None: polynomial
    origin: Attachment | None  # on links[joint - 1]; None: polynomial
    insertion: Attachment | None  # on links[joint]
    max_isometric_force: float  # F0^M, N
    optimal_fiber_length: float  # l0^M, m
    pennation_at_rest: float  # α0, rad
    rest_length: float | None  # l^MT when relaxed (fiber at l0^M, tendon at slack), m
    rest_angle: float | None  # angle of the spanned joint at which rest_length holds, rad
    max_contraction_velocity: float  # v0^M, m/s
    tendon_slack_length: float  # l0^T, m
    path: PolynomialPath | SplinePath | None = None
    crossed: tuple[int, ...] = ()  # indices in Arm.joints of the crossed joints, chain order
    points: tuple[PathPoint, ...] = ()  # drawing only (polynomial muscles)
    thelen: ThelenCurves | None = None  # curves = "thelen2003"; None: Zajac's (§5)
    min_activation: float = 0.0  # the activation (control) bounds opensim-so keeps a within
    max_activation: float = 1.0

    def __post_init__(self) -> None:
        if self.path is None and not self.crossed:
            object.__setattr__(self, "crossed", (self.joint,))

    @property
    def surface(self) -> bool:
        """True for a muscle on the link surfaces (§3), False for a function-based path."""
        return self.path is None

    @property
    def side(self) -> int:
        """+1 / −1 for a surface muscle's side; 0 for a polynomial muscle (no side)."""
        return self.origin.side if self.origin is not None else 0

    @property
    def fiber_height(self) -> float:
        """W = l0^M sin α0, the constant height of the pennate fiber (eq. 17), m."""
        return self.optimal_fiber_length * math.sin(self.pennation_at_rest)


@dataclass(frozen=True)
class Actuator:
    """What a joint's servo adds between its current and the link (docs/method.md §16): the
    rotor's reflected inertia, the gear's friction and the current sensor's offset. None keeps
    the servo model's figure (its firmware profile)."""

    joint: int  # index of the moving joint in Arm.joints
    rotor_inertia: float | None = None  # kg m²
    coulomb_friction: float | None = None  # N·m, as seen in torque_per_amp × current
    viscous_friction: float | None = None  # N·m·s/rad
    current_offset: float = 0.0  # A, read at zero torque
    static_friction: float | None = None  # N·m, F_s (docs/method.md eq. F1)
    stribeck_velocity: float | None = None  # rad/s, ω_s
    stribeck_exponent: float | None = None  # α
    load_friction: float | None = None  # μ, N·m per N·m the gears carry
    torque_constant: float | None = None  # N·m/A at the output (the motor's kt, back-EMF V·s/rad)
    winding_resistance: float | None = None  # Ω
    position_p_divisor: float | None = None  # the firmware's KPP = Position P Gain / this


@dataclass(frozen=True)
class Arm:
    name: str
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    muscles: tuple[Muscle, ...]
    actuators: tuple[Actuator, ...] = ()
    tip: str = "tip"
    description: str = ""
    source: Path | None = field(default=None, compare=False)
    tip_position: tuple[float, float, float] | None = None  # m in the last link's frame;
    #                                                         None: (0, 0, its length)

    @cached_property
    def planar(self) -> bool:
        """True for the planar arm of docs/method.md §2: every axis exactly +x, every joint and
        the tip at their default positions, no link with a COM vector or inertia tensor."""
        return (all(j.axis == (1.0, 0.0, 0.0) and j.position is None for j in self.joints)
                and self.tip_position is None
                and not any(lk.full_inertial for lk in self.links))

    @cached_property
    def coupled(self) -> bool:
        """True when some muscle crosses more than one joint."""
        return any(len(m.crossed) > 1 for m in self.muscles)

    @cached_property
    def joint_axes(self) -> np.ndarray:
        """(n_joints, 3) unit axes, each in its parent link's frame (read-only)."""
        return _frozen([j.axis for j in self.joints])

    @cached_property
    def joint_offsets(self) -> np.ndarray:
        """(n_joints, 3) position of joint i in links[i-1]'s frame (joints[0]: the world's), m,
        defaults resolved (read-only)."""
        out = []
        for i, j in enumerate(self.joints):
            if j.position is not None:
                out.append(j.position)
            else:
                out.append((0.0, 0.0, self.links[i - 1].length if i > 0 else 0.0))
        return _frozen(out)

    @cached_property
    def tip_offset(self) -> np.ndarray:
        """(3,) the tip in the last link's frame, m (read-only)."""
        tip = self.tip_position or (0.0, 0.0, self.links[-1].length)
        return _frozen(tip)

    @cached_property
    def link_axes(self) -> np.ndarray:
        """(n_links, 3) unit vector of each link from its joint to the next joint (or the tip),
        in its own frame: the direction of scalar heights (com_m, at_m, height_m)."""
        ends = list(self.joint_offsets[1:]) + [self.tip_offset]
        out = []
        for e in ends:
            n = float(np.linalg.norm(e))
            out.append(np.asarray(e) / n if n > 0 else np.array([0.0, 0.0, 1.0]))
        return _frozen(out)

    @cached_property
    def link_com_vectors(self) -> np.ndarray:
        """(n_links, 3) the whole link's centre of mass in its frame, m (docs/method.md §4)."""
        out = []
        for lk, u in zip(self.links, self.link_axes, strict=True):
            out.append(_link_inertial(lk, u)[0])
        return _frozen(out)

    @cached_property
    def link_inertia_tensors(self) -> np.ndarray:
        """(n_links, 3, 3) the whole link's inertia tensor about its COM, link axes, kg m²."""
        return _frozen([_link_inertial(lk, u)[1]
                        for lk, u in zip(self.links, self.link_axes, strict=True)])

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

    @cached_property
    def stop_lower(self) -> np.ndarray:
        """The mechanical stops of the moving joints below their range, rad (read-only)."""
        return _frozen([self.joints[i].lower - self.joints[i].stop_margin for i in self.moving])

    @cached_property
    def stop_upper(self) -> np.ndarray:
        """The mechanical stops above their range, rad (read-only)."""
        return _frozen([self.joints[i].upper + self.joints[i].stop_margin for i in self.moving])

    def full_angles(self, q: np.ndarray) -> np.ndarray:
        """Moving-joint angles (..., dof) → all joint angles (..., n_joints), fixed ones filled."""
        q = np.asarray(q, dtype=float)
        out = np.empty(q.shape[:-1] + (len(self.joints),))
        for i, j in enumerate(self.joints):
            if j.fixed:
                out[..., i] = j.angle
        out[..., list(self.moving)] = q
        return out

    def actuator(self, joint: int) -> Actuator:
        """The actuator entry of joint index `joint` (an empty one when the file has none)."""
        for a in self.actuators:
            if a.joint == joint:
                return a
        return Actuator(joint)

    def dof_index(self, joint: int) -> int:
        """Position of joint index `joint` among the moving joints."""
        return self.moving.index(joint)


def inertia_matrix(six) -> np.ndarray:
    """(Ixx, Iyy, Izz, Ixy, Ixz, Iyz) → the symmetric 3 × 3 tensor (entries as given)."""
    xx, yy, zz, xy, xz, yz = (float(v) for v in six)
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def _link_inertial(link: Link, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The whole link's COM vector (3,) and inertia tensor about it (3, 3), in its frame; u is
    the link's unit axis (scalar heights and the cylinder's axis)."""
    u = np.asarray(u, dtype=float)
    m_body = link.body_mass
    c_body = (np.asarray(link.body_com_xyz, dtype=float) if link.body_com_xyz is not None
              else link._body_c * u)
    if link.body_inertia_tensor is not None:
        i_body = inertia_matrix(link.body_inertia_tensor)
    else:
        it = (link.body_inertia if link.body_inertia is not None
              else link.body_mass * (3.0 * link.radius**2 + link.length**2) / 12.0)
        ia = link.inertia_axial
        uu = np.outer(u, u)
        i_body = it * (np.eye(3) - uu) + ia * uu
    bodies = [(m_body, c_body, i_body)] + [(p.mass, p.at * u, np.zeros((3, 3)))
                                           for p in link.point_masses]
    mass = sum(b[0] for b in bodies)
    com = (sum(b[0] * b[1] for b in bodies) / mass) if mass > 0 else 0.5 * link.length * u
    total = np.zeros((3, 3))
    for m, c, i_c in bodies:  # parallel axes: I + m (|d|² 1 − d dᵀ)
        d = c - com
        total += i_c + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return com, total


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


@dataclass(frozen=True)
class FourierMotion:
    """A finite Fourier series per moving joint (Swevers et al. 1997), repeated `periods` times:
    q_j(t) = offset_j + Σ_k [a_jk sin(kωt) + b_jk cos(kωt)], k = 1…H, ω = 2π / period."""

    name: str
    period: float  # T_f, s: the base period
    periods: int  # how many times the period is played
    offset: tuple[float, ...]  # q_j offset, rad, per moving joint
    sin: tuple[tuple[float, ...], ...]  # a_jk, rad: per joint, per harmonic k = 1…H
    cos: tuple[tuple[float, ...], ...]  # b_jk, rad
    description: str = ""
    source: Path | None = field(default=None, compare=False)

    @property
    def duration(self) -> float:
        """The whole motion, s: period · periods."""
        return float(self.period) * int(self.periods)

    @property
    def harmonics(self) -> int:
        """H, the number of harmonics (the same for every joint)."""
        return max((len(b) for b in self.cos), default=0)

    @property
    def start(self) -> tuple[float, ...]:
        """The pose at t = 0, rad: offset_j + Σ_k b_jk."""
        return tuple(float(o) + math.fsum(b) for o, b in zip(self.offset, self.cos, strict=True))
