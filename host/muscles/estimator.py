"""The muscle state estimator of docs/method.md §6, batch and streaming (thesis §4.3).

Per joint and sample: both (all) muscles passive first; the residual torque picks the agonist
(the muscle whose moment arm has the residual's sign; with more than two muscles the one with
the largest moment arm, i.e. the least force); its tendon force balances the joint (eq. 16);
tendon strain and length (eq. 13, 14), fiber length (eq. 17), fiber velocity (eq. 18) and the
activation follow. At most one muscle per joint is active.

`estimate` takes arrays over time; `StreamingEstimator` takes one sample at a time and keeps
its own history. Both run the kernels of myoarm.host.muscles.kernel on the same numbers and agree
exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from myoarm.host.dynamics.rnea import RneaParams, fixed_angles, rnea_params
from myoarm.host.errors import InputError
from myoarm.host.model.arm import Arm, Environment
from myoarm.host.muscles import general, kernel, opensim_so
from myoarm.host.muscles.curves import FV_HILL, FV_THESIS_EQ8
from myoarm.host.muscles.paths import path_geometry

ForceVelocity = Literal["hill", "thesis-eq8"]
_FV_CODES = {"hill": FV_HILL, "thesis-eq8": FV_THESIS_EQ8}
Method = Literal["thesis", "static-opt", "opensim-so"]
OPENSIM_SO = -1  # never reaches kernel.py: opensim_so.py has its own kernels
_METHOD_CODES = {"thesis": kernel.METHOD_THESIS, "static-opt": kernel.METHOD_STATIC_OPT,
                 "opensim-so": OPENSIM_SO}
_RANGE_TOL = 1e-9  # rad: joint limits are inclusive up to rounding


@dataclass(frozen=True)
class EstimatorOptions:
    """force_velocity: "hill" (default, docs/method.md §5) or "thesis-eq8" (the printed eq. 8);
    estimator: "thesis" (one agonist per joint, §6), "static-opt" (least Σ a², §14) or
    "opensim-so" (OpenSim's StaticOptimization: Thelen curves, rigid tendon, §21)."""

    force_velocity: ForceVelocity = "hill"
    estimator: Method = "thesis"

    @property
    def method_code(self) -> int:
        return _code(_METHOD_CODES, "estimator", self.estimator)

    @property
    def fv_code(self) -> int:
        return _code(_FV_CODES, "force_velocity", self.force_velocity)


def _code(codes: dict[str, int], option: str, value: str) -> int:
    """The kernels' code of an option's value; InputError naming the choices."""
    try:
        return codes[value]
    except KeyError:
        raise InputError(f"{option}: expected one of {sorted(codes)}, got {value!r}") from None


@dataclass(frozen=True)
class MuscleStates:
    """Estimated states over samples; (N, dof) per joint, (N, m) per muscle, SI units."""

    t: np.ndarray  # s
    q: np.ndarray  # rad
    qd: np.ndarray  # rad/s
    qdd: np.ndarray  # rad/s²
    tau: np.ndarray  # N·m, about each joint's +x
    activation: np.ndarray  # a ∈ [0, 1]
    fiber_length: np.ndarray  # l^M, m
    fiber_length_norm: np.ndarray  # l^M / l0^M
    fiber_velocity_norm: np.ndarray  # v^M / v0^M, positive when lengthening
    pennation: np.ndarray  # α, rad
    tendon_length: np.ndarray  # l^T, m
    tendon_strain: np.ndarray  # σ
    tendon_force: np.ndarray  # F^T, N
    moment_arm: np.ndarray  # m: torque about the spanned joint's +x per newton
    musculotendon_length: np.ndarray  # l^MT, m
    flags: np.ndarray  # MuscleFlag bits

    def row(self, n: int) -> MuscleSample:
        """Sample n."""
        return MuscleSample(**{f.name: getattr(self, f.name)[n] for f in fields(self)})


@dataclass(frozen=True)
class MuscleSample:
    """The estimated state of one sample: MuscleStates' fields without the sample axis, (dof,)
    per joint, (m,) per muscle, SI units. What StreamingEstimator.step returns and the live
    view draws."""

    t: float  # s
    q: np.ndarray  # rad
    qd: np.ndarray  # rad/s
    qdd: np.ndarray  # rad/s²
    tau: np.ndarray  # N·m, about each joint's +x
    activation: np.ndarray  # a ∈ [0, 1]
    fiber_length: np.ndarray  # l^M, m
    fiber_length_norm: np.ndarray  # l^M / l0^M
    fiber_velocity_norm: np.ndarray  # v^M / v0^M, positive when lengthening
    pennation: np.ndarray  # α, rad
    tendon_length: np.ndarray  # l^T, m
    tendon_strain: np.ndarray  # σ
    tendon_force: np.ndarray  # F^T, N
    moment_arm: np.ndarray  # m: torque about the spanned joint's +x per newton
    musculotendon_length: np.ndarray  # l^MT, m
    flags: np.ndarray  # MuscleFlag bits


@dataclass(frozen=True, eq=False)
class EstimatorModel:
    """An arm in one environment packed as the kernels read it, once: the frozen half of
    Pinocchio's Model/Data split, shared by every estimate and stream on this arm (the mutable
    half is a stream's _Workspace). Build it with EstimatorModel.of(arm, env)."""

    arm: Arm
    env: Environment
    rnea: RneaParams
    mp: np.ndarray  # (m, N_PARAMS)
    mjoint: np.ndarray  # (m,) full-joint index
    moving: np.ndarray  # (dof,) full-joint indices of the moving joints
    fixed_angles: np.ndarray  # (n_joints,) angles of the fixed joints, 0 elsewhere
    # an arm kernel.py cannot estimate (non-planar, function-based or multi-joint muscles):
    # general.py's kernels take the arm itself; rnea and mp are unused (None, empty)
    general: bool = False

    @classmethod
    def of(cls, arm: Arm, env: Environment) -> EstimatorModel:
        moving = np.array(arm.moving, dtype=np.int64)
        if general.needs_general(arm):
            return cls(arm=arm, env=env, rnea=None, mp=np.zeros((0, kernel.N_PARAMS)),
                       mjoint=np.zeros(0, dtype=np.int64), moving=moving,
                       fixed_angles=fixed_angles(arm), general=True)
        mp = np.zeros((len(arm.muscles), kernel.N_PARAMS))
        for k, m in enumerate(arm.muscles):
            side, r_o, d_o, r_i, h_i = path_geometry(arm, m)
            mp[k, kernel.SIDE] = side
            mp[k, kernel.R_ORIGIN] = r_o
            mp[k, kernel.D_ORIGIN] = d_o
            mp[k, kernel.R_INSERTION] = r_i
            mp[k, kernel.H_INSERTION] = h_i
            mp[k, kernel.F0] = m.max_isometric_force
            mp[k, kernel.L0M] = m.optimal_fiber_length
            mp[k, kernel.L0T] = m.tendon_slack_length
            mp[k, kernel.W] = m.fiber_height
            mp[k, kernel.V0] = m.max_contraction_velocity
        return cls(
            arm=arm, env=env,
            rnea=rnea_params(arm, env),
            mp=mp,
            mjoint=np.array([m.joint for m in arm.muscles], dtype=np.int64),
            moving=np.array(arm.moving, dtype=np.int64),
            fixed_angles=fixed_angles(arm),
        )


def check_samples(arm: Arm, t, q, qd, qdd) -> tuple[np.ndarray, ...]:
    """Shapes, finiteness, joint ranges and increasing time; returns float arrays (N, dof)."""
    t = np.asarray(t, dtype=float)
    arrays = [np.asarray(x, dtype=float) for x in (q, qd, qdd)]
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"t: expected a non-empty 1-D array of times in s, got shape {t.shape}")
    for name, x in zip(("q", "qd", "qdd"), arrays, strict=True):
        if x.shape != (t.size, arm.dof):
            raise InputError(f"{name}: expected shape ({t.size}, {arm.dof}), got {x.shape}")
    for name, x in zip(("t", "q", "qd", "qdd"), [t, *arrays], strict=True):
        bad = ~np.isfinite(x)
        if bad.any():
            n = int(np.argwhere(bad)[0][0])
            raise InputError(f"{name}: expected finite numbers, got {x[n]!r} at sample {n}")
    if t.size > 1 and not np.all(np.diff(t) > 0.0):
        n = int(np.argmax(np.diff(t) <= 0.0)) + 1
        raise InputError(f"t: expected strictly increasing times, got t[{n}] = {t[n]!r} "
                         f"after t[{n - 1}] = {t[n - 1]!r}")
    q = arrays[0]
    # an arm reaches past its software limits up to its mechanical stops
    outside = (q < arm.stop_lower - _RANGE_TOL) | (q > arm.stop_upper + _RANGE_TOL)
    if outside.any():
        n, j = (int(i) for i in np.argwhere(outside)[0])
        name = arm.joint_names[j]
        raise InputError(
            f"q_{name}: expected an angle within the stops [{np.degrees(arm.stop_lower[j]):g}°, "
            f"{np.degrees(arm.stop_upper[j]):g}°], got {np.degrees(q[n, j]):.6g}° at "
            f"t = {t[n]:g} s"
        )
    return t, *arrays


def _allocate(n: int, m: int, dof: int):
    return (np.empty((n, dof)), np.empty((n, m, kernel.N_FIELDS)),
            np.zeros((n, m), dtype=np.int64), np.zeros((n, m), dtype=np.bool_))


def _states(t, q, qd, qdd, tau, out, flags, kind=MuscleStates):
    """The kernels' outputs as a `kind` (MuscleStates over samples, or MuscleSample with out
    (m, N_FIELDS))."""
    f = out.__getitem__
    return kind(
        t=t, q=q, qd=qd, qdd=qdd, tau=tau,
        activation=f((..., kernel.ACT)), fiber_length=f((..., kernel.LM)),
        fiber_length_norm=f((..., kernel.LM_NORM)), fiber_velocity_norm=f((..., kernel.VEL)),
        pennation=f((..., kernel.ALPHA)), tendon_length=f((..., kernel.LT)),
        tendon_strain=f((..., kernel.STRAIN)), tendon_force=f((..., kernel.FT)),
        moment_arm=f((..., kernel.ARM)), musculotendon_length=f((..., kernel.LMT)), flags=flags,
    )


def estimate(arm: Arm, env: Environment, t, q, qd, qdd,
             options: EstimatorOptions = EstimatorOptions()) -> MuscleStates:
    """Inverse dynamics and muscle states for samples t (N,), q/qd/qdd (N, dof). Packs the
    model for this one call: a caller estimating the same arm again packs it once
    (EstimatorModel.of) and calls estimate_model."""
    return estimate_model(EstimatorModel.of(arm, env), t, q, qd, qdd, options)


def estimate_model(model: EstimatorModel, t, q, qd, qdd,
                   options: EstimatorOptions = EstimatorOptions()) -> MuscleStates:
    """estimate() on a packed model."""
    fv, method = options.fv_code, options.method_code
    arm = model.arm
    t, q, qd, qdd = check_samples(arm, t, q, qd, qdd)
    arm, env = model.arm, model.env
    if method == OPENSIM_SO:
        return _states(t, q, qd, qdd, *opensim_so.estimate_so(arm, env, t, q, qd, qdd, _allocate))
    if model.general:  # function-based or multi-joint muscles, a 3-D chain
        tau, out, flags = general.estimate_general(arm, env, t, q, qd, qdd, method, fv, _allocate)
        return _states(t, q, qd, qdd, tau, out, flags)
    p, r = model, model.rnea
    tau, out, flags, agonist = _allocate(t.size, len(arm.muscles), arm.dof)
    kernel.geometry(r.lengths, r.coms, r.masses, r.inertias, r.gravity_y, r.gravity_z,
                    r.payload, p.mp, p.mjoint, p.fixed_angles, p.moving, t, q, qd, qdd, tau,
                    out, flags, agonist, method, fv)
    kernel.activation(p.mp, fv, t, out, flags, agonist, method)
    return _states(t, q, qd, qdd, tau, out, flags)


class _Workspace:
    """A stream's mutable half (the Data of Model/Data): the full-joint scratch arrays the
    kernel writes every sample, and the history eq. 18 needs (previous fiber lengths, angles
    and time)."""

    def __init__(self, model: EstimatorModel) -> None:
        n_joints, m = model.fixed_angles.shape[0], model.mp.shape[0]
        self.theta = model.fixed_angles.copy()
        self.theta_before = model.fixed_angles.copy()
        self.pullers = np.empty(m, dtype=np.int64)
        self.lm_scratch = np.empty(m)
        self.thetad = np.zeros(n_joints)
        self.thetadd = np.zeros(n_joints)
        self.tau_full = np.empty(n_joints)
        self.lm_before = np.full(m, np.nan)
        self.t_before: float | None = None


class StreamingEstimator:
    """One sample at a time, for the live loop: a packed model (shared; `model=`, else packed
    here) and a workspace of its own that keeps the previous fiber lengths (eq. 18)."""

    def __init__(self, arm: Arm, env: Environment,
                 options: EstimatorOptions = EstimatorOptions(), *,
                 model: EstimatorModel | None = None) -> None:
        if model is not None and (model.arm is not arm or model.env is not env):
            raise ValueError("StreamingEstimator: the model is packed for another arm or "
                             "environment")
        self.arm = arm
        self.env = env
        self._fv = options.fv_code
        self._method = options.method_code
        self._p = EstimatorModel.of(arm, env) if model is None else model
        self._w = _Workspace(self._p)
        self._so = opensim_so.SoStream(arm, env) if self._method == OPENSIM_SO else None
        self._general = (general.GeneralStream(arm, env, self._method, self._fv)
                         if self._so is None and self._p.general else None)
        self._lower = arm.stop_lower.tolist()  # the arm reaches its stops, past its limits
        self._upper = arm.stop_upper.tolist()

    def reset(self) -> None:
        """Forget the history: the next sample is treated as the first."""
        self._w.lm_before[:] = np.nan
        self._w.t_before = None
        if self._general is not None:
            self._general.reset()

    def _check(self, t: float, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        dof = self.arm.dof
        if q.shape != (dof,) or qd.shape != (dof,) or qdd.shape != (dof,):
            raise InputError(f"q, qd, qdd: expected {dof} values each, got "
                             f"{q.shape}, {qd.shape}, {qdd.shape}")
        if not (math.isfinite(t) and np.isfinite(q).all() and np.isfinite(qd).all()
                and np.isfinite(qdd).all()):
            raise InputError(f"sample at t = {t!r}: expected finite numbers, got "
                             f"q={q.tolist()}, qd={qd.tolist()}, qdd={qdd.tolist()}")
        if self._w.t_before is not None and not t > self._w.t_before:
            raise InputError(f"t: expected a time after {self._w.t_before!r} s, got {t!r}")
        for j, x in enumerate(q.tolist()):
            if not self._lower[j] - _RANGE_TOL <= x <= self._upper[j] + _RANGE_TOL:
                raise InputError(
                    f"q_{self.arm.joint_names[j]}: expected an angle within the stops "
                    f"[{math.degrees(self._lower[j]):g}°, {math.degrees(self._upper[j]):g}°], "
                    f"got {math.degrees(x):.6g}° at t = {t:g} s")

    def step(self, t: float, q, qd, qdd) -> MuscleSample:
        """Estimate one sample (q, qd, qdd of length dof, SI)."""
        t = float(t)
        q = np.array(q, dtype=float)  # copies: the record must not alias the caller's arrays
        qd = np.array(qd, dtype=float)
        qdd = np.array(qdd, dtype=float)
        self._check(t, q, qd, qdd)
        dt = 0.0 if self._w.t_before is None else t - self._w.t_before
        if self._so is not None or self._general is not None:  # their own kernels, one sample
            if self._so is not None:
                tau1, out1, flags1 = self._so.step(q, qd, qdd, _allocate)
            else:
                tau1, out1, flags1 = self._general.step(q, qd, qdd, dt, _allocate)
            self._w.t_before = t
            return _states(t, q, qd, qdd, tau1[0], out1[0], flags1[0], MuscleSample)
        p, r, w = self._p, self._p.rnea, self._w
        tau, out, flags, agonist = _allocate(1, len(self.arm.muscles), self.arm.dof)
        kernel.stream_sample(
            r.lengths, r.coms, r.masses, r.inertias, r.gravity_y, r.gravity_z, r.payload,
            p.mp, p.mjoint, p.moving, self._fv, self._method, dt, w.lm_before,
            w.theta_before, w.theta, w.thetad, w.thetadd, w.tau_full, q, qd,
            qdd, tau, out, flags, agonist, w.pullers, w.lm_scratch)
        w.t_before = t
        # the kernel fills row 0 of its one-sample arrays
        return _states(t, q, qd, qdd, tau[0], out[0], flags[0], MuscleSample)
