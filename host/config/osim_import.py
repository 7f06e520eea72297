"""An OpenSim 4 model of a serial chain of revolute coordinates read into an arm file
(`myoarm import osim`, docs/formats.md "Importing an OpenSim model", docs/method.md §20).

OpenSim does the reading: the model is built, every geometric figure is taken from it at the
pose q = 0 (in ground), and each muscle's path is sampled through OpenSim's own path length and
moment arms. OpenSim's y-up ground becomes our z-up world by v_ours = R v_osim (our x, y, z =
OpenSim's z, x, y). At q = 0 each of our link frames is the world's axes at the link's joint, so
a joint's axis, a link's centre of mass and inertia and a path point are their ground figures
rotated by R and shifted to the joint. Each joint is checked to turn its child about one fixed
axis through its origin at one radian per radian of its coordinate; anything else is refused
with one line naming the component. `opensim` is needed only here (the `osim` extra).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from myoarm.host.config.osim_muscles import MUSCLE_CLASSES, muscle_figures, path_sampler
from myoarm.host.errors import ConfigError
from myoarm.host.muscles.path_fit import PathFit, fit_any

R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # OpenSim ground → world
OSIM_MIN_ACTIVATION = 0.01  # OpenSim 4.6: a Thelen2003Muscle's minimum_activation, min_control
_AXIS_TOL = 1e-9  # |ω| − 1, the joint origin's speed (m/s) and the axis drift under rotation
BASE_JOINT = "ground_weld"
BASE_LINK = "base"


@dataclass(frozen=True)
class ImportOptions:
    min_activation: float | None = None  # raise Thelen's minimum_activation/min_control to it
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)  # rad, per coordinate
    name: str | None = None
    # m, per moving link: each body scaled uniformly (OpenSim's Model.scale) to this length
    link_lengths: tuple[float, ...] | None = None
    # the paths: "polynomial", "spline", or "auto" (the polynomial where it meets 1e-4 m)
    path_kind: str = "auto"


@dataclass(frozen=True)
class ImportedJoint:
    name: str  # the coordinate's name
    axis: tuple[float, float, float]  # unit, parent link frame (= world axes at q = 0)
    position: tuple[float, float, float]  # m, in the parent link's frame
    lower: float  # rad
    upper: float
    default: float  # rad, the coordinate's default value


@dataclass(frozen=True)
class ImportedLink:
    name: str  # the body's name
    length: float  # m, to the next joint (or the tip)
    mass: float  # kg
    com: tuple[float, float, float]  # m, link frame
    inertia: tuple[float, ...]  # kg m², Ixx Iyy Izz Ixy Ixz Iyz about the COM, link axes


@dataclass(frozen=True)
class ImportedMuscle:
    name: str
    kind: str  # the OpenSim class
    crossed: tuple[str, ...]  # joint (coordinate) names, chain order
    fit: PathFit
    figures: dict[str, float]  # arm-file keys → values (F0, l0, Thelen parameters, bounds)
    points: tuple[tuple[str, tuple[float, float, float]], ...]  # (link, m in the link frame)


@dataclass(frozen=True)
class ImportedArm:
    name: str
    source: Path
    gravity: tuple[float, float, float]  # m/s², world frame
    joints: tuple[ImportedJoint, ...]  # the moving ones, chain order
    links: tuple[ImportedLink, ...]  # base first
    tip: tuple[float, float, float]  # m, in the last link's frame
    tip_from: str  # what the tip is (a marker's name, or "2 × centre of mass")
    muscles: tuple[ImportedMuscle, ...]
    raised_activation: tuple[str, ...]  # muscles whose activation bounds --min-activation raised
    scale_factors: tuple[float, ...] = ()  # per moving link, with ImportOptions.link_lengths


def opensim_module():
    """The `opensim` package, or a one-line error naming the extra that brings it."""
    try:
        import opensim
    except ImportError:
        raise ConfigError(None, "", "OpenSim for `myoarm import osim`: pip install "
                          "'myoarm[osim]' (OpenSim 4.6; CPython 3.11 on Linux x86_64)",
                          "no module named opensim") from None
    opensim.Logger.setLevelString("off")  # missing display meshes; errors come as exceptions
    return opensim


def _vec(v) -> np.ndarray:
    return np.array([v.get(i) for i in range(3)])


def _rot(rotation) -> np.ndarray:
    return np.array([[rotation.get(i, j) for j in range(3)] for i in range(3)])


def _model(osim, path: Path, options: ImportOptions):
    """The model built and initialised; activation bounds checked (and raised when asked)."""
    if not path.is_file():
        raise ConfigError(path, "", "an OpenSim model file (.osim)", "no such file")
    try:
        model = osim.Model(str(path))
    except RuntimeError as e:
        raise ConfigError(path, "", "an OpenSim 4 model", str(e).splitlines()[0][:200]) from None
    raised = []
    forces = model.getForceSet()
    for i in range(forces.getSize()):
        force = forces.get(i)
        kind = force.getConcreteClassName()
        if kind not in MUSCLE_CLASSES:
            raise ConfigError(path, f"forceset/{force.getName()}",
                              f"a muscle of class {' or '.join(MUSCLE_CLASSES)}", kind)
        path_kind = osim.Muscle.safeDownCast(force).getPath().getConcreteClassName()
        if path_kind != "GeometryPath":  # the fit samples a path of points (and draws them)
            raise ConfigError(path, f"forceset/{force.getName()}/path",
                              "a GeometryPath (path points, via points, wrap surfaces)",
                              path_kind)
        if kind != "Thelen2003Muscle":
            continue
        muscle = osim.Thelen2003Muscle.safeDownCast(force)
        low = min(muscle.getMinimumActivation(), muscle.getMinControl())
        if low >= OSIM_MIN_ACTIVATION:
            continue
        if options.min_activation is None:
            raise ConfigError(
                path, f"forceset/{muscle.getName()}.minimum_activation",
                f"≥ {OSIM_MIN_ACTIVATION} for OpenSim 4.6 (minimum_activation and min_control); "
                f"rerun with --min-activation {OSIM_MIN_ACTIVATION} to raise them (the .osim "
                "is not changed)",
                f"{muscle.getMinimumActivation():g} and {muscle.getMinControl():g}")
        muscle.setMinimumActivation(max(options.min_activation, muscle.getMinimumActivation()))
        muscle.setMinControl(max(options.min_activation, muscle.getMinControl()))
        raised.append(muscle.getName())
    try:
        state = model.initSystem()
    except RuntimeError as e:
        raise ConfigError(path, "", "a model OpenSim 4.6 initialises",
                          " ".join(str(e).split())[:300]) from None
    if model.getConstraintSet().getSize():
        name = model.getConstraintSet().get(0).getName()
        raise ConfigError(path, f"constraintset/{name}", "a model without constraints",
                          "a constraint")
    return model, state, tuple(raised)


def _chain(path: Path, model):
    """The joints from ground outwards: each body has one parent and at most one child."""
    joints = model.getJointSet()
    by_parent: dict[str, list] = {}
    for i in range(joints.getSize()):
        j = joints.get(i)
        parent = j.getParentFrame().findBaseFrame().getName()
        by_parent.setdefault(parent, []).append(j)
    chain, body = [], "ground"
    while body in by_parent:
        children = by_parent.pop(body)
        if len(children) > 1:
            raise ConfigError(path, f"bodyset/{body}", "a serial chain (one child per body)",
                              f"joints {', '.join(c.getName() for c in children)}")
        chain.append(children[0])
        body = children[0].getChildFrame().findBaseFrame().getName()
    if by_parent:
        raise ConfigError(path, f"jointset/{next(iter(by_parent.values()))[0].getName()}",
                          "a joint in the chain from ground", "a joint off the chain")
    for j in chain:
        n = j.numCoordinates()
        if n != 1:
            raise ConfigError(path, f"jointset/{j.getName()}",
                              "a joint with one rotational coordinate", f"{n} coordinates")
        c = j.get_coordinates(0)
        if c.getMotionType() != 1:  # Coordinate::Rotational
            raise ConfigError(path, f"jointset/{j.getName()}/{c.getName()}",
                              "a rotational coordinate", "a translational or coupled one")
        if c.getLocked(model.getWorkingState()):
            raise ConfigError(path, f"jointset/{j.getName()}/{c.getName()}",
                              "an unlocked coordinate", "locked")
    return chain


def _zero_pose(model, state, chain) -> None:
    for j in chain:
        c = j.get_coordinates(0)
        c.setValue(state, 0.0, False)
        c.setSpeedValue(state, 0.0)
    model.realizeVelocity(state)


def _axis(path: Path, model, state, chain, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint k's axis (ground, unit) and origin (ground) at q = 0, checked to be one fixed axis
    through the origin at 1 rad per rad of its coordinate over its range."""
    j = chain[k]
    c = j.get_coordinates(0)
    where = f"jointset/{j.getName()}"
    child = j.getChildFrame()
    origin = _vec(child.getPositionInGround(state))
    if np.abs(origin - _vec(j.getParentFrame().getPositionInGround(state))).max() > _AXIS_TOL:
        raise ConfigError(path, where, "a joint without translation (parent and child frames "
                          "at one point at q = 0)", "frames apart")
    c.setSpeedValue(state, 1.0)
    model.realizeVelocity(state)
    spin = child.getVelocityInGround(state)
    omega, speed = _vec(spin.get(0)), _vec(spin.get(1))
    c.setSpeedValue(state, 0.0)
    if abs(np.linalg.norm(omega) - 1.0) > _AXIS_TOL or np.abs(speed).max() > _AXIS_TOL:
        raise ConfigError(path, where, "a rotation about an axis through the joint at 1 rad "
                          "per rad of its coordinate", f"|ω| = {np.linalg.norm(omega):.6g} "
                          f"rad/s, origin speed {np.abs(speed).max():.3g} m/s")
    rot0 = _rot(child.getTransformInGround(state).R())
    for q in (c.getRangeMin(), 0.5 * (c.getRangeMin() + c.getRangeMax()), c.getRangeMax()):
        c.setValue(state, q, False)
        model.realizePosition(state)
        turned = _rot(child.getTransformInGround(state).R()) @ rot0.T
        expected = _rodrigues(omega, q)
        if np.abs(turned - expected).max() > 1e-7 or np.abs(
                _vec(child.getPositionInGround(state)) - origin).max() > 1e-9:
            raise ConfigError(path, where, "a rotation about one fixed axis by the coordinate's "
                              "angle", f"another motion at {c.getName()} = {q:g} rad")
    _zero_pose(model, state, chain)
    return omega / np.linalg.norm(omega), origin


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _tip(model, state, body, origin) -> tuple[np.ndarray, str]:
    """The free end in ground: the marker on the last body farthest from its joint, else twice
    the body's centre of mass."""
    markers = model.getMarkerSet()
    best, name = None, ""
    for i in range(markers.getSize()):
        mk = markers.get(i)
        if mk.getParentFrame().findBaseFrame().getName() != body.getName():
            continue
        p = _vec(mk.getLocationInGround(state))
        if best is None or np.linalg.norm(p - origin) > np.linalg.norm(best - origin):
            best, name = p, f"marker {mk.getName()}"
    if best is None:
        com = _vec(body.findStationLocationInGround(state, body.getMassCenter()))
        best, name = origin + 2.0 * (com - origin), "2 × centre of mass"
    return best, name


def _tuple(v) -> tuple[float, ...]:
    return tuple(float(x) + 0.0 for x in v)  # no −0.0 in the file


def _geometry(path: Path, model, state):
    """(chain, axes, origins, bodies, tip, tip_from) at q = 0, in ground."""
    chain = _chain(path, model)
    if not chain:
        raise ConfigError(path, "jointset", "at least one joint", "none")
    _zero_pose(model, state, chain)
    axes, origins = zip(*(_axis(path, model, state, chain, k) for k in range(len(chain))),
                        strict=True)
    bodies = [j.getChildFrame().findBaseFrame().getName() for j in chain]
    tip, tip_from = _tip(model, state, model.getBodySet().get(bodies[-1]), origins[-1])
    return chain, axes, origins, bodies, tip, tip_from


def _scaled(osim, path: Path, model, state, lengths: tuple[float, ...]):
    """The model with each moving body scaled uniformly (OpenSim's Model.scale, mass
    distribution kept; its muscles' optimal fiber and tendon slack lengths follow their paths'
    change at the default pose, as OpenSim scales them) so that its link is `lengths[k]` long,
    and ground (what is fixed to it: the first joint, attachments, wrap surfaces) by the first
    moving body's factor, so that the attachments about the first joint keep their proportion
    to the first link; (model, state, factors)."""
    chain, _, origins, bodies, tip, _ = _geometry(path, model, state)
    if len(lengths) != len(chain):
        raise ConfigError(path, "jointset", f"{len(lengths)} moving joints (as the arm scaled "
                          "to)", f"{len(chain)}")
    ends = [*origins[1:], tip]
    factors = tuple(float(want / np.linalg.norm(end - start))
                    for want, start, end in zip(lengths, origins, ends, strict=True))
    scales = osim.ScaleSet()
    for body, f in zip(["ground", *bodies], [factors[0], *factors], strict=True):
        s = osim.Scale()
        s.setSegmentName(body)
        s.setScaleFactors(osim.Vec3(f))
        s.setApply(True)
        scales.cloneAndAppend(s)
    if not model.scale(state, scales, True):
        raise ConfigError(path, "bodyset", "a model OpenSim's Model.scale scales", "refused")
    return model, model.initSystem(), factors


def read_osim(path: Path, options: ImportOptions = ImportOptions(),
              progress: Callable[[str, int, int], None] | None = None, *,
              fit: bool = True) -> ImportedArm:
    """Read the .osim at `path` into an ImportedArm (its muscles' paths fitted, none when not
    `fit`); `progress` is told (muscle name, index, count) before each muscle's path is
    sampled. With options.link_lengths the model is scaled first (_scaled)."""
    osim = opensim_module()
    path = Path(path)
    model, state, raised = _model(osim, path, options)
    factors: tuple[float, ...] = ()
    if options.link_lengths is not None:
        model, state, factors = _scaled(osim, path, model, state, options.link_lengths)
    chain, axes, origins, bodies, tip, tip_from = _geometry(path, model, state)
    joints, links = [], []
    ends = [*origins, tip]
    for k, j in enumerate(chain):
        c = j.get_coordinates(0)
        lo, hi = options.ranges.get(c.getName(), (c.getRangeMin(), c.getRangeMax()))
        parent_origin = origins[k - 1] if k else np.zeros(3)
        joints.append(ImportedJoint(c.getName(), _tuple(R @ axes[k]),
                                    _tuple(R @ (origins[k] - parent_origin)), lo, hi,
                                    c.getDefaultValue()))
        body = model.getBodySet().get(bodies[k])
        rb = R @ _rot(body.getTransformInGround(state).R())
        moments, products = body.getInertia().getMoments(), body.getInertia().getProducts()
        tensor = np.diag(_vec(moments))
        tensor[0, 1] = tensor[1, 0] = products.get(0)
        tensor[0, 2] = tensor[2, 0] = products.get(1)
        tensor[1, 2] = tensor[2, 1] = products.get(2)
        ours = rb @ tensor @ rb.T
        com = R @ (_vec(body.findStationLocationInGround(state, body.getMassCenter()))
                   - origins[k])
        links.append(ImportedLink(
            bodies[k], float(np.linalg.norm(ends[k + 1] - origins[k])), body.getMass(),
            _tuple(com), _tuple([ours[0, 0], ours[1, 1], ours[2, 2], ours[0, 1], ours[0, 2],
                                 ours[1, 2]])))
    base = ImportedLink(BASE_LINK, float(np.linalg.norm(origins[0])), 0.0, (0.0,) * 3, ())
    muscles = []
    link_of = {b: b for b in bodies} | {"ground": BASE_LINK}
    count = model.getMuscles().getSize() if fit else 0
    for i in range(count):
        muscle = model.getMuscles().get(i)
        if progress is not None:
            progress(muscle.getName(), i, count)
        crossed, sample = path_sampler(path, model, state, chain, muscle, joints)
        fit = fit_any(sample, [joints[k].lower for k in crossed],
                      [joints[k].upper for k in crossed], options.path_kind)
        _zero_pose(model, state, chain)  # the points in their link frames are read at q = 0
        points = []
        for frame, p in _path_points(path, osim, model, state, muscle):
            k = bodies.index(frame) if frame in bodies else -1
            at = R @ (p - (origins[k] if k >= 0 else np.zeros(3)))
            points.append((link_of[frame], _tuple(at)))
        muscles.append(ImportedMuscle(muscle.getName(), muscle.getConcreteClassName(),
                                      tuple(joints[k].name for k in crossed), fit,
                                      muscle_figures(osim, muscle), tuple(points)))
    g = R @ _vec(model.getGravity())
    return ImportedArm(options.name or model.getName(), path, _tuple(g), tuple(joints),
                       (base, *links), _tuple(R @ (tip - origins[-1])), tip_from,
                       tuple(muscles), raised, factors)


def _path_points(path: Path, osim, model, state, muscle):
    """(body name, ground position at q = 0) of each path point, origin first; only fixed
    PathPoints (conditional and moving ones are refused)."""
    geometry = osim.GeometryPath.safeDownCast(muscle.getPath())
    if geometry is None:
        raise ConfigError(path, f"forceset/{muscle.getName()}/path", "a GeometryPath",
                          muscle.getPath().getConcreteClassName())
    points = geometry.getPathPointSet()
    out = []
    for i in range(points.getSize()):
        pp = points.get(i)
        if pp.getConcreteClassName() != "PathPoint":
            raise ConfigError(path, f"forceset/{muscle.getName()}/{pp.getName()}",
                              "a fixed PathPoint", pp.getConcreteClassName())
        out.append((pp.getParentFrame().findBaseFrame().getName(),
                    _vec(pp.getLocationInGround(state))))
    return out
