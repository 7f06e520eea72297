"""The arm and its servos as one physical system: what the emulated servos move.

Forward dynamics of the n-dof arm from an independent rigid-body engine, MuJoCo
(myoarm.sim.rigid_body, docs/method.md §19): M(q) with each servo's armature on the diagonal
and the bias h(q, q̇) are the engine's, not the host's Newton–Euler kernel, so the truth checks
the host's inverse dynamics instead of repeating it:

    (M(q) + diag(armature)) q̈ = τ_motor(pwm, q̇) − h(q, q̇) − friction(q̇)      (eq. E1)

integrated with classical RK4 at dt ≤ 1 ms. The firmware runs once per step and its PWM is held
over the step (a zero-order hold, as the real PWM is); back-EMF and viscous friction follow q̇
inside the RK stages. The gears' dry friction (docs/method.md eq. F1–F2: Coulomb, Stribeck and
load-dependent, myoarm.host.dynamics.friction) acts after them as an impulse on each servo's
joint: the one that would stop the joint, Δq̇ = λ·M⁻¹e_j, its size |λ| at most F_max·dt with
F_max taken at the step's start (speed, the motor's torque and the bias h on that joint). It
spreads over the step, so q moves by ½·dt·Δq̇ with it: an output held by friction stays
exactly where it is (no creep), one that turns loses F_max·dt of momentum a step.

Hard stops at Arm.stop_lower/stop_upper (a margin beyond the joints' ranges, the arm file's
`stop_margin_deg`) are inelastic, an infinitely stiff contact: a joint that passes its stop
is put back on it and the velocity into the stop is removed by a plastic impulse on that joint
alone,
Δq̇ = λ·M⁻¹e_j with λ chosen so q̇_j = 0 (the other joints keep their momentum).

Servo frame: ticks = zero + s·q·4096/2π (+ Homing Offset), s = direction, negated by Drive
Mode bit 0 (reverse mode mirrors about the zero tick). `motor_torque` is reported in the joint's
sign convention (positive drives q up), comparable with `gravity_torque()`.

One numba kernel does a whole step for all servos, the engine called through its C API inside
it (one forward-dynamics call per RK4 stage), so the Python cost per batch of steps is only the
packing of commands and readings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from operator import attrgetter

import numba
import numpy as np

from myoarm.firmware_profiles import Profile
from myoarm.host.dynamics.friction import friction_max, stopping_impulse
from myoarm.host.dynamics.kinematics import joint_positions
from myoarm.host.dynamics.rnea import rnea_params
from myoarm.host.model.arm import Arm, Environment
from myoarm.sim import motor as mo
from myoarm.sim import rigid_body as rb
from myoarm.sim.interface import MotorCommand, MotorReadings
from myoarm.sim.motor import SensorNoise
from myoarm.sim.true_dynamics import servo_rows, true_rows

__all__ = ["Plant", "SensorNoise", "ServoMount"]

_NOISE_BLOCK = 1024  # steps of sensor noise drawn at once


@dataclass(frozen=True)
class ServoMount:
    """A servo on a moving joint: `dof` indexes Arm.moving; ticks = zero + direction·q·K."""

    profile: Profile
    dof: int
    zero_ticks: int = 2048
    direction: int = 1


# ---------------------------------------------------------------------------------------------
# Kernels.


@numba.njit(cache=True)
def _joint_torque(pp, ss, enabled, sign, qd, friction, tq):
    """Motor and viscous torques on the joints at velocity qd, PWM held (ss[:, mo.S_PWM])."""
    for j in range(tq.shape[0]):
        tq[j] = 0.0
    for i in range(pp.shape[0]):
        j = int(pp[i, mo.P_DOF])
        w = qd[j]
        if enabled[i]:
            p = pp[i]
            tq[j] += sign[i] * mo.line_torque(p, ss[i, mo.S_PWM], sign[i] * w, ss[i, mo.S_VOLT])
        if friction:
            p = pp[i]
            tq[j] -= p[mo.P_VISCOUS] * w


@numba.njit(cache=True)
def _friction_limits(eng, pp, ss, enabled, sign, q, qd, h, limits_out, massless):
    """Per servo, F_max (eq. F1) at the step's start, N·m: its speed, the torque its gears
    carry (BAM's |τ_external − τ_motor|, τ_external = −h the engine's bias on its joint)."""
    if massless:  # bare horns: no gravity, no coupling, h = 0 exactly
        h[:] = 0.0
    else:
        rb.bias(eng.mp, eng.dp, eng.qpos, eng.qvel, q, qd, h)
    for i in range(pp.shape[0]):
        p = pp[i]
        j = int(p[mo.P_DOF])
        w = qd[j]
        motor = 0.0
        if enabled[i]:
            motor = sign[i] * mo.line_torque(p, ss[i, mo.S_PWM], sign[i] * w, ss[i, mo.S_VOLT])
        limits_out[i] = friction_max(p[mo.P_COULOMB], p[mo.P_STATIC], p[mo.P_STRIBECK_V],
                                     p[mo.P_STRIBECK_EXP], p[mo.P_LOAD], w, -h[j] - motor)


_FRICTION_SWEEPS = 8  # projected Gauss–Seidel sweeps: joints coupled through M⁻¹


@numba.njit(cache=True)
def _dry_friction(eng, pp, limits_in, q, qd, q0, qd0, dt, armature, massless):
    """The friction impulses of one step (eq. F2) on x = [q, q̇]: each servo's impulse on its
    joint, the total kept within ±F_max·dt, solved for all servos together (projected
    Gauss–Seidel, as rigid-body engines solve contacts with friction). q0, qd0: the state at
    the step's start."""
    dof = q.shape[0]
    ns = pp.shape[0]
    if massless:  # bare horns: M⁻¹ = diag(1/armature), each servo's impulse on its own joint
        total = np.zeros(ns)
        for i in range(ns):
            j = int(pp[i, mo.P_DOF])
            total[i] = stopping_impulse(limits_in[i] * dt, -qd[j] * armature[j])
            qd[j] += total[i] / armature[j]
            q[j] += 0.5 * dt * total[i] / armature[j]
        _hold_still(pp, limits_in, total, q, qd, q0, qd0, dt)
        return
    rb.factor(eng.mp, eng.dp, eng.qpos, q)
    minv = np.empty((dof, dof))  # column j: M⁻¹e_j, how the joints move under an impulse on j
    e = np.empty(dof)
    for j in range(dof):
        for a in range(dof):
            e[a] = 1.0 if a == j else 0.0
        rb.solve_minv(eng.mp, eng.dp, e)
        for a in range(dof):
            minv[a, j] = e[a]
    total = np.zeros(ns)
    for _ in range(_FRICTION_SWEEPS):
        moved = 0.0
        for i in range(ns):
            j = int(pp[i, mo.P_DOF])
            new = stopping_impulse(limits_in[i] * dt, total[i] - qd[j] / minv[j, j])
            delta = new - total[i]
            total[i] = new
            moved = max(moved, abs(delta))
            for a in range(dof):
                qd[a] += delta * minv[a, j]
                q[a] += 0.5 * dt * delta * minv[a, j]
        if moved == 0.0:
            break
    _hold_still(pp, limits_in, total, q, qd, q0, qd0, dt)


@numba.njit(cache=True)
def _hold_still(pp, limits_in, total, q, qd, q0, qd0, dt):
    """A joint the friction holds (its impulse within the limit) is at rest, exactly; one that
    was at rest already has not moved (the RK4 and impulse shifts differ by rounding and by
    the back-EMF's change within the step, which would make a held joint creep)."""
    for i in range(pp.shape[0]):
        j = int(pp[i, mo.P_DOF])
        if abs(total[i]) < limits_in[i] * dt:
            qd[j] = 0.0
            if qd0[j] == 0.0:
                q[j] = q0[j]


@numba.njit(cache=True)
def _step(eng, limits, pp, ss, cmd, x, noise, inject, out, dt, friction, massless):
    """One physics step of all servos and the arm; x = [q, q̇] is updated in place. massless
    (bare horns: links without mass or inertia, no payload): M = diag(armature) and h = 0
    exactly, so q̈ = τ/armature without the engine, O(dof) a step instead of O(dof³)."""
    dof = limits.shape[1]
    ns = pp.shape[0]
    h = np.empty(dof)
    sign = np.empty(ns)
    enabled = np.empty(ns, dtype=np.bool_)
    q = x[:dof]
    qd = x[dof:]
    # -- firmware: one control step per servo, PWM held over dt
    for i in range(ns):
        sign[i] = pp[i, mo.P_DIR] * (-1.0 if (cmd[i, mo.C_DRIVE] & 1) else 1.0)
        j = int(pp[i, mo.P_DOF])
        pos = pp[i, mo.P_ZERO] + sign[i] * q[j] * mo.TICKS_PER_RAD + cmd[i, mo.C_HOMING]
        vel = sign[i] * qd[j] * mo.TICKS_PER_RAD
        ss[i, mo.S_PWM] = mo.control(pp[i], ss[i], cmd[i], pos, vel, dt)
        enabled[i] = cmd[i, mo.C_TORQUE] != 0
    # -- mechanics: classical RK4 on (q, q̇), q̈ from the rigid-body engine at every stage
    fmax = np.empty(ns)
    q_start = q.copy()
    qd_start = qd.copy()
    if friction:
        _friction_limits(eng, pp, ss, enabled, sign, q, qd, h, fmax, massless)
    tq = np.empty(dof)
    k = np.zeros(dof)
    qs = q.copy()
    vs = qd.copy()
    dq = np.zeros(dof)
    dv = np.zeros(dof)
    for stage in range(4):
        if stage > 0:
            hs = dt if stage == 3 else 0.5 * dt
            for j in range(dof):
                qs[j] = q[j] + hs * vs[j]  # vs, k: the previous stage's slopes
                vs[j] = qd[j] + hs * k[j]
        _joint_torque(pp, ss, enabled, sign, vs, friction, tq)
        if massless:
            for j in range(dof):
                k[j] = tq[j] / limits[2, j]
        else:
            rb.forward(eng.mp, eng.dp, eng.qpos, eng.qvel, qs, vs, tq, k, h)
        w = 1.0 if stage == 0 or stage == 3 else 2.0
        for j in range(dof):
            dq[j] += w * vs[j]
            dv[j] += w * k[j]
    for j in range(dof):
        q[j] += dt / 6.0 * dq[j]
        qd[j] += dt / 6.0 * dv[j]
    # -- the gears' dry friction: the impulse that stops each joint, at most F_max·dt
    if friction:
        _dry_friction(eng, pp, fmax, q, qd, q_start, qd_start, dt, limits[2], massless)
    # -- hard stops: back onto the stop, plastic impulse on that joint
    for j in range(dof):
        into = 0.0
        if q[j] < limits[0, j]:
            q[j] = limits[0, j]
            into = min(qd[j], 0.0)
        elif q[j] > limits[1, j]:
            q[j] = limits[1, j]
            into = max(qd[j], 0.0)
        if into != 0.0 and massless:  # M diagonal: the impulse stops this joint alone
            qd[j] = 0.0
        elif into != 0.0:
            rb.factor(eng.mp, eng.dp, eng.qpos, q)
            e = np.zeros(dof)
            e[j] = 1.0
            rb.solve_minv(eng.mp, eng.dp, e)
            lam = -qd[j] / e[j]
            for a in range(dof):
                qd[a] += lam * e[a]
            qd[j] = 0.0
    # -- electrical, thermal, faults and sensors at the end of the step
    total_amps = 0.0
    for i in range(ns):
        j = int(pp[i, mo.P_DOF])
        total_amps += mo.sense(pp[i], ss[i], cmd[i], sign[i], q[j], qd[j], enabled[i],
                               noise[i], inject[i], out[i], dt)
        inject[i] = 0
    for i in range(ns):  # the shared supply sags with the total current
        ss[i, mo.S_VOLT] = pp[i, mo.P_V_SUPPLY] - pp[i, mo.P_R_SUPPLY] * total_amps
        out[i, mo.R_VOLTAGE] = round(10.0 * ss[i, mo.S_VOLT])


@numba.njit(cache=True)
def _steps(n, eng, limits, pp, ss, cmd, x, noise, inject, out, dt, friction, errors_seen, rows,
           massless):
    """Up to n steps with the commands held; stops early after a step whose Hardware Error
    bits differ from errors_seen (the firmware must act on them). rows (n or 0 rows): the
    true state after each step, [q, q̇, each servo's motor torque]. Returns the steps taken."""
    dof = limits.shape[1]
    ns = pp.shape[0]
    for s in range(n):
        _step(eng, limits, pp, ss, cmd, x, noise[s], inject, out, dt, friction, massless)
        if rows.shape[0] > 0:
            for j in range(2 * dof):
                rows[s, j] = x[j]
            for i in range(ns):
                rows[s, 2 * dof + i] = ss[i, mo.S_TAU]
        for i in range(ns):
            if out[i, mo.R_ERROR] != errors_seen[i]:
                return s + 1
    return n


# ---------------------------------------------------------------------------------------------


class Plant:
    """The arm in `env` driven by `servos`, advanced by `step` in dt of simulated time.

    servos: ServoMount or tuples (profile, dof[, zero_ticks=2048[, direction=+1]]), dof the
    index of the moving joint (Arm.moving order). q0: initial moving-joint angles (rad; default
    the middle of each joint's range), at rest. friction=False removes output friction (energy
    checks). noise: SensorNoise (all zero = exact registers), drawn from a seeded RNG.
    supply_v: the servos' supply voltage, V (default: each profile's rated voltage).
    """

    def __init__(self, arm: Arm, env: Environment, servos: Sequence, *, dt: float = 5e-4,
                 noise: SensorNoise | None = None, seed: int | None = None,
                 q0: Sequence[float] | None = None, friction: bool = True,
                 supply_v: float | None = None) -> None:
        if not 0.0 < dt <= 1e-3:
            raise ValueError(f"dt must be in (0, 1 ms] (physics at ≥ 1 kHz), got {dt}")
        self.arm, self.env, self.dt = arm, env, float(dt)
        self.mounts = [s if isinstance(s, ServoMount) else ServoMount(*s) for s in servos]
        dof = arm.dof
        for k, s in enumerate(self.mounts):
            if not 0 <= s.dof < dof:
                raise ValueError(f"servo {k}: dof {s.dof} out of range for {dof} moving joints")
        p = rnea_params(arm, env)  # for the potential energy only (mechanical_energy)
        self._rnea = p
        self._massless = not (p.masses.any() or p.inertias.any() or p.payload)
        self._pp = np.zeros((len(self.mounts), mo.N_PARAMS))
        for k, s in enumerate(self.mounts):
            a = arm.actuator(arm.moving[s.dof])  # the arm file's own figures for this servo
            own = mo.ActuatorOverride(a.rotor_inertia, a.coulomb_friction, a.viscous_friction,
                                      a.current_offset, a.static_friction, a.stribeck_velocity,
                                      a.stribeck_exponent, a.load_friction, a.torque_constant,
                                      a.winding_resistance, a.position_p_divisor)
            self._pp[k] = mo.servo_params(s.profile, s.dof, s.zero_ticks, s.direction, own,
                                          supply_v)
        self._limits = np.zeros((3, dof))  # lower, upper, armature per dof
        self._limits[0], self._limits[1] = arm.stop_lower, arm.stop_upper
        for row in self._pp:
            self._limits[2, int(row[mo.P_DOF])] += row[mo.P_ARMATURE]
        self._body = rb.build_rigid_body(arm, env, self._limits[2])
        self._eng = self._body.engine
        ns = len(self.mounts)
        self._ss = np.zeros((ns, mo.N_STATE))
        self._ss[:, mo.S_TEMP] = mo.AMBIENT_C
        self._ss[:, mo.S_VOLT] = self._pp[:, mo.P_V_SUPPLY]
        self._ss[:, mo.S_MODE] = -1.0
        self._cmd = np.zeros((ns, mo.N_COMMAND), dtype=np.int64)
        self._out = np.zeros((ns, mo.N_READINGS), dtype=np.int64)
        self._inject = np.zeros(ns, dtype=np.int64)
        self._last: list = [None] * ns
        self._get = attrgetter(*mo.COMMAND_FIELDS)
        self._x = np.zeros(2 * dof)
        if q0 is None:  # the middle of each range; 0 for a joint without one (a bare horn)
            with np.errstate(invalid="ignore"):
                mid = 0.5 * (arm.lower + arm.upper)
            q_init = np.where(np.isfinite(mid), mid, 0.0)
        else:
            q_init = np.asarray(q0, dtype=float)
        self._x[:dof] = q_init
        self._friction = bool(friction)
        self.noise = SensorNoise() if noise is None else noise
        self._sigma = np.array([self.noise.position_ticks, self.noise.velocity_units,
                                self.noise.current_units])
        self._rng = np.random.default_rng(seed)
        self._zero_noise = np.zeros((1, ns, 3))
        self._noise_block = self._zero_noise
        self._noise_k = 0
        self._no_rows = np.zeros((0, 2 * dof + ns))
        self._steps = 0

    # -- the step ----------------------------------------------------------------------------

    def step(self, commands: Sequence[MotorCommand]) -> list[MotorReadings]:
        """Advance dt with each servo acting on its command; returns what each servo reads."""
        return self.advance(commands, 1)[1]

    def advance(self, commands: Sequence[MotorCommand], n: int,
                rows: np.ndarray | None = None) -> tuple[int, list[MotorReadings]]:
        """Up to n steps in one call with the commands held (the firmware's own control loop
        still runs every step): (steps taken, what each servo reads after the last). It stops
        early after a step that raises or clears a Hardware Error bit, so that the firmware's
        Shutdown acts on it at once. rows: an (≥ n, 2·dof + servos) array that receives the
        true state after each step (truth_into's layout)."""
        cmd = self._cmd
        if len(commands) != len(cmd):
            raise ValueError(f"{len(cmd)} servos but {len(commands)} commands")
        for i, c in enumerate(commands):
            if c is not self._last[i]:  # a frozen command passed again needs no re-packing
                cmd[i] = self._get(c)
                self._last[i] = c
        errors_seen = self._out[:, mo.R_ERROR].copy()
        taken = _steps(int(n), self._eng, self._limits, self._pp, self._ss, cmd, self._x,
                       self._noise_for(int(n)), self._inject, self._out, self.dt,
                       self._friction, errors_seen, self._no_rows if rows is None else rows,
                       self._massless)
        self._steps += taken
        return taken, [MotorReadings(*r[:6], bool(r[6]), *r[7:]) for r in self._out.tolist()]

    def _noise_for(self, n: int) -> np.ndarray:
        """Sensor noise for the next n steps (n, servos, 3); the draws not used by a batch that
        stops early are simply skipped."""
        if not self._sigma.any():
            if len(self._zero_noise) < n:
                self._zero_noise = np.zeros((n, len(self.mounts), 3))
            return self._zero_noise
        if self._noise_k + n > len(self._noise_block):
            shape = (max(_NOISE_BLOCK, n), len(self.mounts), 3)
            self._noise_block = self._rng.standard_normal(shape) * self._sigma
            self._noise_k = 0
        self._noise_k += n
        return self._noise_block[self._noise_k - n:self._noise_k]

    # -- ground truth ------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self._steps * self.dt

    @property
    def q(self) -> np.ndarray:
        """True moving-joint angles, rad."""
        return self._x[: self.arm.dof].copy()

    @property
    def qd(self) -> np.ndarray:
        """True moving-joint rates, rad/s."""
        return self._x[self.arm.dof:].copy()

    @property
    def motor_torque(self) -> np.ndarray:
        """Output torque of each servo on its joint (joint sign convention), N·m."""
        return self._ss[:, mo.S_TAU].copy()

    @property
    def current(self) -> np.ndarray:
        """True motor current of each servo (servo frame), A."""
        return self._ss[:, mo.S_CURRENT].copy()

    @property
    def temperature(self) -> np.ndarray:
        """True winding temperature of each servo, °C."""
        return self._ss[:, mo.S_TEMP].copy()

    @property
    def voltage(self) -> np.ndarray:
        """True input voltage at each servo (the supply sags with the total current), V."""
        return self._ss[:, mo.S_VOLT].copy()

    @property
    def pwm(self) -> np.ndarray:
        """PWM each servo applied over the last step (servo frame, 885 = 100 %)."""
        return self._ss[:, mo.S_PWM].copy()

    def truth_into(self, row: np.ndarray) -> None:
        """Copy the true state into `row` (2·dof + servos,): q, q̇, then each servo's motor
        torque (joint sign). Cheap enough for every step (myoarm.sim.truth records with it)."""
        n = self._x.shape[0]
        row[:n] = self._x
        row[n:] = self._ss[:, mo.S_TAU]

    def true_dynamics(self, q: np.ndarray, qd: np.ndarray,
                      servo_tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For rows of true q, q̇ (N, dof) and per-servo motor torques (N, servos), as
        `truth_into` gives them: (τ_motor per joint, q̈, τ_arm), each (N, dof).

        q̈ is the instantaneous acceleration of the step's equation of motion at that state,
        (M + diag(armature)) q̈ = τ_motor − friction(q̇) − h(q, q̇), and τ_arm = M(q) q̈ + h(q, q̇)
        = τ_motor − friction − armature·q̈: the torque the servos deliver to the links, i.e. the
        arm's inverse dynamics of the true motion. A joint held on a hard stop has q̈ = 0 (the
        others move with it fixed) and its τ_arm includes the stop's reaction: it is still the
        inverse dynamics of the true motion, no longer what the servo alone delivers."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        qd = np.ascontiguousarray(qd, dtype=np.float64)
        servo_tau = np.ascontiguousarray(servo_tau, dtype=np.float64)
        tau_motor = np.empty_like(q)
        friction = np.empty_like(q)
        bias = np.empty_like(q)
        rb.bias_rows(self._eng, q, qd, bias)
        # the kinetic law (eq. F3): exact while the joint turns
        servo_rows(self._pp, servo_tau, qd, bias, self._friction, tau_motor, friction)
        net = tau_motor - friction
        qdd = np.empty_like(q)
        tau_arm = np.empty_like(q)
        true_rows(self._eng, self._limits, q, qd, net, qdd, tau_arm)
        return tau_motor, qdd, tau_arm

    def contact(self, q: np.ndarray | None = None) -> np.ndarray:
        """Per moving joint, −1 on its lower stop, +1 on its upper stop, 0 off them: of the
        present state, or of rows of true angles q (N, dof) (a joint that reached its stop is
        put exactly on it by the step)."""
        q = self._x[: self.arm.dof] if q is None else np.asarray(q, dtype=float)
        return (q >= self._limits[1]).astype(np.int64) - (q <= self._limits[0])

    def gravity_torque(self) -> np.ndarray:
        """Static torque (N·m) the arm needs at the present q in env (zero rates), per dof."""
        h = np.empty((1, self.arm.dof))
        q = self._x[None, : self.arm.dof].copy()
        rb.bias_rows(self._eng, q, np.zeros_like(q), h)
        return h[0]

    def mechanical_energy(self) -> float:
        """Kinetic (armature included) plus potential energy of the arm, J."""
        dof = self.arm.dof
        qd = self._x[dof:].copy()
        mqd = np.empty(dof)
        rb.factor(self._eng.mp, self._eng.dp, self._eng.qpos, self._x[:dof].copy())
        rb.mul_m(self._eng.mp, self._eng.dp, qd, mqd)
        kinetic = 0.5 * qd @ mqd  # the engine's M, armature included
        pts = joint_positions(self.arm, self._x[:dof])  # (n_joints + 1, 2) world (y, z)
        u = pts[1:] - pts[:-1]
        coms = pts[:-1] + u * (self._rnea.coms / self._rnea.lengths)[:, None]
        g = np.array(self.env.gravity[1:], dtype=float)
        potential = -float(np.sum(self._rnea.masses * (coms @ g)))
        potential -= self.env.payload_mass * float(pts[-1] @ g)
        return float(kinetic) + potential

    # -- test and fault hooks ----------------------------------------------------------------

    def set_state(self, q: Sequence[float], qd: Sequence[float] | None = None) -> None:
        """Place the arm (rad, rad/s); controllers restart from there at the next step."""
        dof = self.arm.dof
        self._x[:dof] = q
        self._x[dof:] = 0.0 if qd is None else qd
        self._ss[:, mo.S_MODE] = -1.0  # re-seed the trajectories at the new pose
        self._ss[:, mo.S_P_TRAJ] = math.nan

    def set_temperature(self, servo: int, celsius: float) -> None:
        self._ss[servo, mo.S_TEMP] = celsius

    def inject_fault(self, servo: int, bits: int) -> None:
        """Raise Hardware Error Status `bits` in servo's next readings (once)."""
        self._inject[servo] |= int(bits)

    def inject_overload(self, servo: int) -> None:
        """Fault: servo reports an overload (bit 5) at the next step; its Shutdown decides."""
        self.inject_fault(servo, mo.ERR_OVERLOAD)

    def saturated_for(self, servo: int) -> float:
        """How long servo's output has been saturated without motion, s (the overload rule)."""
        return float(self._ss[servo, mo.S_OVL_T])
