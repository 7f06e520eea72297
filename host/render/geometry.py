"""Per-frame instance data of the arm scene: bones, joints, muscle bellies, tendons
(docs/method.md §7).

World frame: z up; a planar arm lives in the y–z plane (x = 0), an arm in 3-D (its own joint
axes, function-based muscles drawn through their path points) where its link frames put it
(geometry3d). Every primitive is drawn from a unit mesh by a model matrix:

- cylinders (bones, tendons): unit radius, axis along local z from -0.5 to 0.5;
- spheres (joints, muscle bellies): unit radius; a belly scales it by (r_b, r_b, r_a) with its
  local z along the muscle line (eq. 19-24 via myoarm.host.muscles.shape).

A muscle's path (docs/method.md §3) is a polyline: on the concave side the straight chord from
origin to insertion, on the convex side along the proximal bone surface, round the joint on an
arc of the insertion link's radius, and along the distal bone surface. The belly is centred half-way
along the path (lifted by BELLY_LIFT·r_b to the muscle's side, so that it lies on the bone);
the tendons run along the path from the attachments to the belly's ends, in TENDON_SEGMENTS
short cylinders each, so a wrapped tendon follows the bend.

Everything is vectorised over frames: arrays (F, …) in, model matrices (F, n, 4, 4) out; the
only Python loops run over the few links and muscles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from myoarm.host.dynamics.kinematics import joint_positions, link_angles
from myoarm.host.model.arm import Arm
from myoarm.host.muscles.flags import MuscleFlag
from myoarm.host.muscles.shape import activation_colour, belly_radii
from myoarm.host.render.geometry3d import (
    frame_matrices,
    joint_points,
    model_matrices,
    motion_bounds_3d,
    muscle_polylines_3d,
    outward_3d,
    spheroid_matrices_3d,
)

ARC_POINTS = 9  # points on a wrapped muscle's arc round the joint
TENDON_SEGMENTS = 8  # cylinders per tendon (proximal and distal each)
TENDON_RADIUS = 0.003  # m
JOINT_SCALE = 1.0  # joint sphere radius / the larger adjacent link radius
BELLY_LIFT = 0.5  # belly centre moved off the path, outwards (to the muscle's side), × r_b

BONE_COLOUR = (0.80, 0.74, 0.60, 1.0)
JOINT_COLOUR = (0.45, 0.47, 0.55, 1.0)
TENDON_COLOUR = (0.92, 0.90, 0.82, 1.0)
NO_STATE_COLOUR = (0.5, 0.5, 0.5, 1.0)  # a muscle without a state (activation NaN)
# A belly's mark rides in its colour's alpha (the scene shader draws it, the frame stays opaque)
MARK_NONE = 1.0
MARK_SATURATED = 0.75  # diagonal hatch: a = 1 does not make the force (the torque is short)
MARK_SLACK = 0.5  # cross-hatch: the path is shorter than the tendon, the muscle carries nothing
_NO_SOLUTION = MuscleFlag.INFEASIBLE | MuscleFlag.TENDON_RUPTURE | MuscleFlag.NO_DATA


def belly_colours(activation: np.ndarray, flags: np.ndarray | None) -> np.ndarray:
    """RGBA per belly (..., m, 4): (1, 1 − a, 1 − a) with the flag's mark in alpha; grey where
    there is no state (NaN activation) or no solution at the joint (infeasible, rupture, a gap),
    except static optimisation's least-violation answer (saturated), which stays hatched red."""
    colour = np.concatenate([activation_colour(activation),
                             np.full(activation.shape + (1,), MARK_NONE)], axis=-1)
    colour = np.where(np.isnan(colour), np.array(NO_STATE_COLOUR), colour)
    if flags is None:
        return colour
    f = np.asarray(flags).astype(np.int64)
    saturated = (f & MuscleFlag.SATURATED) != 0
    none = ((f & _NO_SOLUTION) != 0) & ~saturated
    slack = ((f & MuscleFlag.SLACK) != 0) & ~none
    colour = np.where(none[..., None], np.array(NO_STATE_COLOUR), colour)
    colour[..., 3] = np.where(saturated, MARK_SATURATED, np.where(slack, MARK_SLACK,
                                                                  colour[..., 3]))
    return colour


@dataclass(frozen=True)
class FrameInstances:
    """Instances of one frame (or of F frames, with a leading axis F on every array).

    cylinders/spheres: model matrices (…, n, 4, 4) float32, row-major numpy (transpose before
    handing them to GL); *_colour: (…, n, 4) float32 RGBA. bounds: (2, 3) world box that the
    default camera keeps in view (the arm's whole motion range). tubes: (n,) bool, the same in
    every frame, or None (none): the cylinders that are a chain's inner segments (a tendon's),
    both ends inside a neighbour's padding, drawn without their caps.
    """

    cylinders: np.ndarray
    cylinder_colour: np.ndarray
    spheres: np.ndarray
    sphere_colour: np.ndarray
    bounds: np.ndarray
    tubes: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return 1 if self.cylinders.ndim == 3 else self.cylinders.shape[0]

    def frame(self, n: int) -> FrameInstances:
        """Frame n of a batch (a single frame returns itself for n = 0)."""
        if self.cylinders.ndim == 3:
            if n != 0:
                raise IndexError(f"frame {n}: a single frame has only frame 0")
            return self
        return FrameInstances(self.cylinders[n], self.cylinder_colour[n], self.spheres[n],
                              self.sphere_colour[n], self.bounds, self.tubes)


def drawn_planar(arm: Arm) -> bool:
    """True for an arm drawn by the planar (y, z) code: planar (Arm.planar) with surface
    muscles only."""
    return arm.planar and all(m.surface for m in arm.muscles)


def _to3(p: np.ndarray) -> np.ndarray:
    """(…, 2) y,z → (…, 3) x,y,z with x = 0."""
    return np.concatenate([np.zeros(p.shape[:-1] + (1,)), p], axis=-1)


def segment_matrices(a: np.ndarray, b: np.ndarray, radius, pad: float = 0.0) -> np.ndarray:
    """Model matrices (…, 4, 4) of cylinders from a to b (…, 3) in the y–z plane.

    `pad` (m) lengthens each non-empty cylinder at both ends (closes the gaps between the flat
    caps of a bent chain of segments).
    """
    d = b - a
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    u = np.divide(d, length, out=np.zeros_like(d), where=length > 0)
    length = np.where(length > 0, length + 2.0 * pad, 0.0)
    radius = np.broadcast_to(np.asarray(radius, dtype=float), length.shape[:-1])[..., None]
    ex = np.zeros_like(d)
    ex[..., 0] = 1.0
    n = np.cross(u, ex)  # in-plane normal of the axis (zero for a zero-length segment)
    return model_matrices(ex * radius, n * radius, u * length, 0.5 * (a + b))


def spheroid_matrices(centre: np.ndarray, axis: np.ndarray, r_a, r_b) -> np.ndarray:
    """Model matrices of spheroids: semi-axis r_a along the unit in-plane axis, r_b across."""
    r_a = np.asarray(r_a, dtype=float)[..., None]
    r_b = np.asarray(r_b, dtype=float)[..., None]
    ex = np.zeros_like(axis)
    ex[..., 0] = 1.0
    return model_matrices(ex * r_b, np.cross(axis, ex) * r_b, axis * r_a, centre)


def sphere_matrices(centre: np.ndarray, radius) -> np.ndarray:
    ez = np.zeros_like(centre)
    ez[..., 2] = 1.0
    radius = np.broadcast_to(np.asarray(radius, dtype=float), centre.shape[:-1])
    return spheroid_matrices(centre, ez, radius, radius)




def muscle_polylines(arm: Arm, q: np.ndarray, lift: float = TENDON_RADIUS) -> np.ndarray:
    """World points (F, m, K, 3) of every muscle's path, origin first, at angles q (F, dof).

    The path is drawn at `lift` (m) off the bone surface (radius r + lift), so that a tendon of
    that radius lies on the bone and on the joint sphere instead of inside them. An arm that
    is not drawn planar (`drawn_planar`) goes through geometry3d.muscle_polylines_3d.
    """
    if not drawn_planar(arm):
        return muscle_polylines_3d(arm, np.atleast_2d(np.asarray(q, dtype=float)), lift,
                                   ARC_POINTS)
    pos = joint_positions(arm, q)  # (F, J+1, 2)
    phi = link_angles(arm, q)  # (F, J)
    theta = arm.full_angles(q)
    u = np.stack((-np.sin(phi), np.cos(phi)), axis=-1)  # link axes
    v = np.stack((np.cos(phi), np.sin(phi)), axis=-1)  # link +y (side) directions
    k = ARC_POINTS + 3
    w = np.linspace(0.0, 1.0, ARC_POINTS)
    paths = []
    for m in arm.muscles:
        i, j = m.origin.link, m.insertion.link
        s = float(m.side)
        r_o, r_i = arm.links[i].radius + lift, arm.links[j].radius + lift
        origin = pos[:, i] + s * r_o * v[:, i] + m.origin.height * u[:, i]
        insertion = pos[:, j] + s * r_i * v[:, j] + m.insertion.height * u[:, j]
        straight = origin[:, None] + (insertion - origin)[:, None] * np.linspace(0, 1, k)[:, None]
        # convex side: down the proximal bone to the joint's level, round the joint, up the
        # distal bone (docs/method.md §3, the wrapped case)
        psi = phi[:, i, None] + w * (phi[:, j] - phi[:, i])[:, None]  # (F, ARC_POINTS)
        arc = pos[:, j, None] + s * r_i * np.stack((np.cos(psi), np.sin(psi)), axis=-1)
        level = pos[:, j] + s * r_o * v[:, i]
        wrapped = np.concatenate([origin[:, None], level[:, None], arc, insertion[:, None]], 1)
        is_wrapped = (s * theta[:, m.joint] > 0.0)[:, None, None]
        paths.append(np.where(is_wrapped, wrapped, straight))
    return _to3(np.stack(paths, axis=1))


def _along(points: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit tangents at arc lengths s (…, Q) along polylines points (…, K, 3)."""
    seg = np.diff(points, axis=-2)
    seg_len = np.linalg.norm(seg, axis=-1)  # (…, K-1)
    cum = np.concatenate([np.zeros(seg_len.shape[:-1] + (1,)), np.cumsum(seg_len, -1)], -1)
    idx = np.sum(cum[..., None, :] <= s[..., :, None], axis=-1) - 1
    idx = np.clip(idx, 0, seg.shape[-2] - 1)  # (…, Q)
    start = np.take_along_axis(cum, idx, -1)
    length = np.take_along_axis(seg_len, idx, -1)
    frac = np.divide(s - start, length, out=np.zeros_like(s), where=length > 0)
    a = np.take_along_axis(points, idx[..., None], -2)
    d = np.take_along_axis(seg, idx[..., None], -2)
    tangent = np.divide(d, length[..., None], out=np.zeros_like(d), where=length[..., None] > 0)
    return a + frac[..., None] * d, tangent


def path_lengths(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(points, axis=-2), axis=-1).sum(-1)


_BOUNDS: dict[tuple[int, int], tuple[Arm, np.ndarray]] = {}


def motion_bounds(arm: Arm, steps: int = 9) -> np.ndarray:
    """World box (2, 3) of every joint over a grid of the joints' ranges, widened by radii
    (cached per arm: the live view asks every frame)."""
    hit = _BOUNDS.get((id(arm), steps))
    if hit is not None and hit[0] is arm:
        return hit[1].copy()
    box = _motion_bounds(arm, steps)
    if len(_BOUNDS) > 64:
        _BOUNDS.clear()
    _BOUNDS[(id(arm), steps)] = (arm, box)
    return box.copy()


def _motion_bounds(arm: Arm, steps: int) -> np.ndarray:
    if not drawn_planar(arm):
        return motion_bounds_3d(arm, steps)
    grids = np.meshgrid(*[np.linspace(lo, hi, steps) for lo, hi in zip(arm.lower, arm.upper,
                                                                       strict=True)])
    q = np.stack([g.ravel() for g in grids], axis=-1)
    pos = _to3(joint_positions(arm, q)).reshape(-1, 3)
    margin = 2.0 * max(link.radius for link in arm.links)
    lo, hi = pos.min(0) - margin, pos.max(0) + margin
    lo[0], hi[0] = -margin, margin
    return np.stack([lo, hi])


def build_instances(arm: Arm, q, fiber_length, activation,
                    bounds: np.ndarray | None = None, flags=None) -> FrameInstances:
    """Instances at angles q (F, dof) or (dof,) with fiber lengths l^M (m) and activations
    (F, m) or (m,). NaN fiber length (no state) draws the rest shape (l0^M); NaN activation
    draws the belly grey; `flags` (MuscleFlag bits, like activation) mark bellies (belly_colours).
    """
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    nf = q.shape[0]
    nm = len(arm.muscles)
    lm = np.broadcast_to(np.asarray(fiber_length, dtype=float).reshape(-1, nm), (nf, nm))
    act = np.broadcast_to(np.asarray(activation, dtype=float).reshape(-1, nm), (nf, nm))
    l0 = np.array([m.optimal_fiber_length for m in arm.muscles])
    f0 = np.array([m.max_isometric_force for m in arm.muscles])
    lm = np.where(np.isfinite(lm) & (lm > 0), lm, l0)

    # planar arms keep their (y, z) drawing (pixel for pixel); any other goes through the
    # link frames of docs/method.md §4 "Arms in 3-D" (geometry3d)
    flat = drawn_planar(arm)
    segments = segment_matrices if flat else frame_matrices
    # bones and joints
    pos = _to3(joint_positions(arm, q)) if flat else joint_points(arm, q)  # (F, J+1, 3)
    link_r = np.array([link.radius for link in arm.links])
    bones = segments(pos[:, :-1], pos[:, 1:], link_r)
    joint_r = JOINT_SCALE * np.maximum(np.r_[link_r, 0.0], np.r_[0.0, link_r])
    joints = sphere_matrices(pos, joint_r)

    # muscles: belly half-way along the path, tendons from the attachments to the belly ends
    paths = muscle_polylines(arm, q)  # (F, m, K, 3)
    total = path_lengths(paths)  # (F, m)
    r_a, r_b = belly_radii(lm, l0, f0)
    half = 0.5 * total
    centre, tangent = _along(paths, half[..., None])
    centre, tangent = centre[..., 0, :], tangent[..., 0, :]
    if flat:
        side = np.array([float(m.side) for m in arm.muscles])[:, None]
        outward = side * np.stack([np.zeros_like(r_b), tangent[..., 2], -tangent[..., 1]], -1)
    else:
        outward = outward_3d(arm, q, tangent)
    centre = centre + BELLY_LIFT * r_b[..., None] * outward  # sits on the bone, not in it
    bellies = (spheroid_matrices if flat else spheroid_matrices_3d)(centre, tangent, r_a, r_b)
    lo_end = np.clip(half - r_a, 0.0, None)
    hi_end = np.clip(half + r_a, None, total)
    w = np.linspace(0.0, 1.0, TENDON_SEGMENTS + 1)
    s_prox = lo_end[..., None] * w
    s_dist = hi_end[..., None] + (total - hi_end)[..., None] * w
    p_prox, _ = _along(paths, s_prox)
    p_dist, _ = _along(paths, s_dist)
    tendons = np.concatenate([
        segments(p_prox[..., :-1, :], p_prox[..., 1:, :], TENDON_RADIUS, TENDON_RADIUS),
        segments(p_dist[..., :-1, :], p_dist[..., 1:, :], TENDON_RADIUS, TENDON_RADIUS),
    ], axis=-3).reshape(nf, -1, 4, 4)

    marks = None if flags is None else np.broadcast_to(
        np.asarray(flags).reshape(-1, nm), (nf, nm))
    colour = belly_colours(np.asarray(act, dtype=float), marks)

    cylinders = np.concatenate([bones, tendons], axis=1)
    # each tendon's chain of TENDON_SEGMENTS: all but its first and last are inner segments
    inner = np.ones(TENDON_SEGMENTS, dtype=bool)
    inner[[0, -1]] = False
    tubes = np.concatenate([np.zeros(bones.shape[1], dtype=bool), np.tile(inner, 2 * nm)])
    cyl_colour = np.concatenate([
        np.broadcast_to(BONE_COLOUR, bones.shape[:2] + (4,)),
        np.broadcast_to(TENDON_COLOUR, tendons.shape[:2] + (4,)),
    ], axis=1)
    spheres = np.concatenate([joints, bellies], axis=1)
    sph_colour = np.concatenate([np.broadcast_to(JOINT_COLOUR, joints.shape[:2] + (4,)), colour],
                                axis=1)
    out = [a.astype(np.float32) for a in (cylinders, cyl_colour, spheres, sph_colour)]
    if single:
        out = [a[0] for a in out]
    box = motion_bounds(arm) if bounds is None else np.asarray(bounds, dtype=float)
    return FrameInstances(*out, bounds=box, tubes=tubes)


def belly_index(arm: Arm, muscle: int) -> int:
    """Index of a muscle's belly among FrameInstances.spheres."""
    return len(arm.joints) + 1 + muscle


def bone_index(link: int) -> int:
    """Index of a link's bone among FrameInstances.cylinders."""
    return link
