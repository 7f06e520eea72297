"""A general arm (docs/formats.md "Arm in 3-D") as an OpenSim 4 model file, written without
OpenSim: the counterpart of `myoarm import osim` (docs/formats.md "OpenSim model").

- OpenSim's ground is y-up: every vector of ours goes in as v_osim = Rᵀ v_ours and every
  inertia tensor as Rᵀ I R, with R the importer's rotation (our x, y, z = OpenSim's z, x, y),
  so importing the file gives back our figures.
- Body frames are parallel to their parent's at q = 0, as ours are. Joint i's two offset frames
  turn OpenSim's z axis onto the joint's axis; the parent's sits at the joint's position, the
  child's at the body's origin, so a PinJoint's angle is q_i about axis_i and
  X_i = X_{i-1}·Trans(position_i)·Rot(axis_i, q_i) holds exactly. A fixed joint is a WeldJoint
  turned by its angle about its axis.
- Each body has the whole link's mass, centre of mass and inertia tensor about it
  (docs/method.md §4), point masses included.
- A polynomial muscle's path is a FunctionBasedPath over its crossed coordinates, its length a
  MultivariatePolynomialFunction: OpenSim's terms are every monomial of total degree ≤ the
  order, the first coordinate's exponent varying slowest (e = (0,0), (0,1), …, (0,n), (1,0), …),
  so each of our terms goes to its slot and the rest are 0. OpenSim takes the moment arms as
  −∂l/∂q of that function, ours (eq. P2).
- A spline muscle (path_kind = "spline", eq. P3): OpenSim 4.6 has no multivariate spline
  Function, so its length is exported as the polynomial path_fit.fit_path fits to the spline
  over the crossed joints' ranges (the importer's grids, degree ≤ 12); one line on stderr per
  such muscle gives that polynomial's largest errors against the spline.
- A surface muscle keeps the planar path (attachment points and wrap cylinder, export.py) and is
  exported only where the arm's geometry is the planar one (every axis +x, joints and tip at
  their default positions): elsewhere the path of eq. 1 is not a 3-D path OpenSim can draw.
- curves = "thelen2003": a Thelen2003Muscle with its parameters and activation bounds; Zajac's
  curves: a Millard2012EquilibriumMuscle set as for the planar arms (docs/method.md §15).
"""

from __future__ import annotations

import math
import sys
from math import comb
from xml.etree import ElementTree as ET

import numpy as np

# the importer's rotation (OpenSim ground → ours) and OpenSim 4.6's lowest minimum_activation
from myoarm.host.config.osim_import import OSIM_MIN_ACTIVATION, R
from myoarm.host.errors import InputError
from myoarm.host.model.arm import Arm, Environment, Muscle, PolynomialPath, SplinePath
from myoarm.host.muscles.path_fit import fit_path, grids
from myoarm.host.muscles.paths import function_path
from myoarm.host.opensim.xml_tree import coordinate
from myoarm.host.opensim.xml_tree import sub as _sub

MAX_TERMS = 20000  # OpenSim's polynomial holds every term up to its order: bound the file


def _vec(values) -> str:
    return " ".join(repr(float(v) + 0.0) for v in values)


def to_osim(v) -> np.ndarray:
    """Our vector → OpenSim's ground axes."""
    return R.T @ np.asarray(v, dtype=float)


def _rotation(axis, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by `angle` about the unit `axis`."""
    a = np.asarray(axis, dtype=float)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def xyz_euler(m: np.ndarray) -> tuple[float, float, float]:
    """Body-fixed x-y-z angles (OpenSim's `orientation`) of m = Rx(a)·Ry(b)·Rz(c)."""
    b = math.asin(max(-1.0, min(1.0, m[0, 2])))
    if math.hypot(m[0, 0], m[0, 1]) < 1e-12:  # gimbal lock: c folded into a
        return math.atan2(m[2, 1], m[1, 1]), b, 0.0
    return math.atan2(-m[1, 2], m[2, 2]), b, math.atan2(-m[0, 1], m[0, 0])


def z_onto(axis) -> np.ndarray:
    """A rotation whose third column (z) is the unit `axis` (OpenSim axes)."""
    a = np.asarray(axis, dtype=float)
    ry = math.atan2(a[0], math.hypot(a[1], a[2]))
    rx = math.atan2(-a[1], a[2])
    return _rotation((1.0, 0.0, 0.0), rx) @ _rotation((0.0, 1.0, 0.0), ry)


def term_index(exponents: tuple[int, ...], order: int) -> int:
    """The slot of the monomial Π q_k^e_k among OpenSim's MultivariatePolynomialFunction
    coefficients of that order (terms of total degree ≤ order, first exponent slowest)."""
    index, left = 0, order
    for k, e in enumerate(exponents):
        rest = len(exponents) - k - 1  # variables after this one
        for smaller in range(e):  # every block with a smaller exponent here comes first
            index += comb(left - smaller + rest, rest)
        left -= e
    return index


def spline_as_polynomial(arm: Arm, m: Muscle) -> tuple[PolynomialPath, float, float]:
    """(polynomial, its largest length and moment-arm errors, m) fitted to a spline muscle's
    path over its crossed joints' ranges, as the importer fits OpenSim's (path_fit.fit_path)."""
    lower = [arm.joints[j].lower for j in m.crossed]
    upper = [arm.joints[j].upper for j in m.crossed]
    fit_q, check_q = grids(lower, upper)
    fit = fit_path(*((q, *function_path(m.path, q)) for q in (fit_q, check_q)))
    return fit.path, fit.length_error, fit.arm_error


def exported_path(arm: Arm, m: Muscle) -> PolynomialPath:
    """The polynomial OpenSim gets for a function-based muscle: its own, or for a spline the
    fitted one (said in one line on stderr)."""
    if not isinstance(m.path, SplinePath):
        return m.path
    path, err_l, err_r = spline_as_polynomial(arm, m)
    degree = max(sum(e) for e in path.exponents)
    print(f"{arm.source or arm.name}: muscle {m.name}: its spline path goes to OpenSim 4.6 (no "
          f"multivariate spline Function) as a polynomial of degree {degree}: length within "
          f"{err_l:.2e} m, moment arm within {err_r:.2e} m of the spline", file=sys.stderr)
    return path


def polynomial_coefficients(arm: Arm, m: Muscle,
                            path: PolynomialPath | None = None) -> tuple[int, list[float]]:
    """(order, OpenSim's coefficient list) of a polynomial muscle's length (eq. P1); `path`
    instead of the muscle's own (a spline's exported_path)."""
    path = path or m.path
    d = len(m.crossed)
    order = max(sum(e) for e in path.exponents)
    size = comb(order + d, d)
    if size > MAX_TERMS:
        raise InputError(f"{arm.source or arm.name}: muscle {m.name}: its path polynomial of "
                         f"order {order} over {d} joints is {size} terms in OpenSim's "
                         f"MultivariatePolynomialFunction (every term up to the order), more "
                         f"than the {MAX_TERMS} the export writes")
    coefficients = [0.0] * size
    for e, c in zip(path.exponents, path.coefficients, strict=True):
        coefficients[term_index(tuple(e), order)] += c  # terms given twice add up
    return order, coefficients


def surface_geometry_ok(arm: Arm) -> bool:
    """The arm's joints and tip are where the planar surface paths (eq. 1) assume them."""
    return (all(j.axis == (1.0, 0.0, 0.0) and j.position is None for j in arm.joints)
            and arm.tip_position is None)


def folded_base(arm: Arm) -> bool:
    """A massless base link welded to the world, with no surface muscle on it, is OpenSim's
    ground itself (as `myoarm import osim` reads arm26's ground): its first moving joint hangs
    from ground, so the file imports back to the same chain."""
    return (len(arm.joints) > 1 and arm.joints[0].fixed and not arm.joints[1].fixed
            and arm.links[0].mass == 0.0
            and not any(m.surface and m.origin.link == 0 for m in arm.muscles))


def _frame(frames: ET.Element, name: str, parent: str, translation, rotation) -> None:
    f = _sub(frames, "PhysicalOffsetFrame", name=name)
    _sub(f, "socket_parent", parent)
    _sub(f, "translation", _vec(translation))
    _sub(f, "orientation", _vec(xyz_euler(rotation)))


def bodies_and_joints(model: ET.Element, arm: Arm, env: Environment,
                      payload: str) -> list[ET.Element | None]:
    """BodySet and JointSet of a general arm (and the payload at the tip, if any); returns the
    links' Body elements (None for a base folded into ground)."""
    bodies = _sub(_sub(model, "BodySet", name="bodyset"), "objects")
    out = []
    for k, link in enumerate(arm.links):
        if k == 0 and folded_base(arm):
            out.append(None)
            continue
        body = _sub(bodies, "Body", name=link.name)
        out.append(body)
        _sub(body, "mass", repr(float(link.mass)))
        _sub(body, "mass_center", _vec(to_osim(arm.link_com_vectors[k])))
        i = R.T @ arm.link_inertia_tensors[k] @ R
        _sub(body, "inertia", _vec((i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2])))
    if env.payload_mass > 0.0:
        body = _sub(bodies, "Body", name=payload)
        _sub(body, "mass", repr(float(env.payload_mass)))
        _sub(body, "mass_center", _vec((0.0, 0.0, 0.0)))
        _sub(body, "inertia", _vec((0.0,) * 6))  # a point mass, as in docs/method.md §4
    joints = _sub(_sub(model, "JointSet", name="jointset"), "objects")
    base = folded_base(arm)
    for i, (joint, link) in enumerate(zip(arm.joints, arm.links, strict=True)):
        if base and i == 0:
            continue
        parent = "/ground" if i == int(base) else f"/bodyset/{arm.links[i - 1].name}"
        pname = "ground" if i == int(base) else arm.links[i - 1].name
        at = to_osim(arm.joint_offsets[i])
        turn = z_onto(to_osim(arm.joint_axes[i]))
        placed = turn  # the parent frame's turn, in the parent body
        if base and i == 1:  # on ground, where the base link's frame is
            spin = _rotation(to_osim(arm.joint_axes[0]), arm.joints[0].angle)
            at = to_osim(arm.joint_offsets[0]) + spin @ at
            placed = spin @ turn
        el = _sub(joints, "WeldJoint" if joint.fixed else "PinJoint", name=joint.name)
        _sub(el, "socket_parent_frame", f"{pname}_offset")
        _sub(el, "socket_child_frame", f"{link.name}_offset")
        if joint.fixed:  # the parent's frame turned by the angle about the axis
            parent_rot = _rotation(to_osim(arm.joint_axes[i]), joint.angle)
            child_rot = np.eye(3)
        else:
            parent_rot, child_rot = placed, turn
            coordinate(el, joint, _vec)
        frames = _sub(el, "frames")
        _frame(frames, f"{pname}_offset", parent, at, parent_rot)
        _frame(frames, f"{link.name}_offset", f"/bodyset/{link.name}", (0.0, 0.0, 0.0), child_rot)
    if env.payload_mass > 0.0:
        tip = arm.links[-1]
        el = _sub(joints, "WeldJoint", name=f"{payload}_weld")
        _sub(el, "socket_parent_frame", f"{tip.name}_offset")
        _sub(el, "socket_child_frame", f"{payload}_offset")
        frames = _sub(el, "frames")
        _frame(frames, f"{tip.name}_offset", f"/bodyset/{tip.name}", to_osim(arm.tip_offset),
               np.eye(3))
        _frame(frames, f"{payload}_offset", f"/bodyset/{payload}", (0.0, 0.0, 0.0), np.eye(3))
    return out


def surface_path(el: ET.Element, arm: Arm, m: Muscle, wrapped: bool) -> None:
    """The planar path of a surface muscle (attachments, wrap), in OpenSim's axes."""
    path = _sub(el, "GeometryPath", name="path")
    points = _sub(_sub(path, "PathPointSet"), "objects")
    for end, attach in (("origin", m.origin), ("insertion", m.insertion)):
        link = arm.links[attach.link]
        p = _sub(points, "PathPoint", name=f"{m.name}_{end}")
        _sub(p, "socket_parent_frame", f"/bodyset/{link.name}")
        _sub(p, "location", _vec(to_osim((0.0, attach.side * link.radius, attach.height))))
    if wrapped:
        wrap = _sub(_sub(_sub(path, "PathWrapSet"), "objects"), "PathWrap",
                    name=f"{m.name}_pathwrap")
        _sub(wrap, "wrap_object", f"{m.name}_wrap")
        _sub(wrap, "method", "hybrid")


def wrap_cylinder(objects: ET.Element, arm: Arm, m: Muscle, length_factor: float) -> None:
    """The surface muscle's wrap cylinder on its proximal link: its axis (z) is our x, which is
    OpenSim's z, so it needs no turn; our ±y side is OpenSim's ±x."""
    cyl = _sub(objects, "WrapCylinder", name=f"{m.name}_wrap")
    _sub(cyl, "xyz_body_rotation", _vec((0.0, 0.0, 0.0)))
    _sub(cyl, "translation", _vec(to_osim((0.0, 0.0, arm.links[m.origin.link].length))))
    _sub(cyl, "quadrant", "+x" if m.side > 0 else "-x")
    radius = arm.links[m.insertion.link].radius
    _sub(cyl, "radius", repr(float(radius)))
    _sub(cyl, "length", repr(float(length_factor * radius)))


def polynomial_path(el: ET.Element, arm: Arm, m: Muscle) -> None:
    """A FunctionBasedPath whose length is the muscle's polynomial (eq. P1), or a spline's
    (eq. P3) fitted polynomial (exported_path)."""
    order, coefficients = polynomial_coefficients(arm, m, exported_path(arm, m))
    path = _sub(el, "FunctionBasedPath", name="path")
    names = [arm.joints[j].name for j in m.crossed]
    _sub(path, "coordinate_paths", " ".join(f"/jointset/{n}/{n}" for n in names))
    fn = _sub(_sub(path, "length_function"), "MultivariatePolynomialFunction")
    _sub(fn, "coefficients", _vec(coefficients))
    _sub(fn, "dimension", str(len(names)))
    _sub(fn, "order", str(order))


def thelen_muscle(forces: ET.Element, arm: Arm, m: Muscle) -> ET.Element:
    """A Thelen2003Muscle with our figures and curve parameters (docs/method.md §20)."""
    if m.min_activation < OSIM_MIN_ACTIVATION:
        raise InputError(f"{arm.source or arm.name}: muscle {m.name}: min_activation = "
                         f"{m.min_activation:g} is below {OSIM_MIN_ACTIVATION:g}, the lowest "
                         "minimum_activation of OpenSim 4.6's Thelen2003Muscle")
    el = _sub(forces, "Thelen2003Muscle", name=m.name)
    _sub(el, "min_control", repr(float(m.min_activation)))
    _sub(el, "max_control", repr(float(m.max_activation)))
    return el


def thelen_figures(el: ET.Element, m: Muscle) -> None:
    t = m.thelen
    for tag, value in (("FmaxTendonStrain", t.fmax_tendon_strain),
                       ("FmaxMuscleStrain", t.fmax_muscle_strain),
                       ("KshapeActive", t.kshape_active), ("KshapePassive", t.kshape_passive),
                       ("Af", t.af), ("Flen", t.flen),
                       ("fv_linear_extrap_threshold", t.fv_linear_extrap_threshold),
                       ("maximum_pennation_angle", t.max_pennation),
                       ("minimum_activation", m.min_activation)):
        _sub(el, tag, repr(float(value)))
