"""Static optimisation with muscles that cross several joints (docs/method.md §14, "Coupled
muscles"): one problem per sample over all muscles and joints,

    minimise Σ_k a_k²   subject to   Σ_k r_jk F0_k F̃_k = τ_j  (every joint a muscle crosses),
                                     F̃_k^passive ≤ F̃_k,  a_k(F̃_k) ≤ 1,

with the thesis estimator's Zajac muscle (elastic tendon, passive force, pennation): a_k(F̃) is
the activation at which muscle k carries tendon force F̃ at this sample's path length and the
fiber velocity of its passive state since the sample before (as §14's one-joint split).

The constraints are linear in the forces, so every iterate balances the torques exactly; the
cost is a sum of squares of functions of one force each. Gauss–Newton: linearise each
a_k ≈ α_k + β_k (F̃_k − F̃_k^0) and solve the quadratic programme in y_k (the linearised
activations)

    minimise ½ Σ y_k²   subject to   B y = c,   l_k ≤ y_k ≤ u_k         (eq. S1)

with B = A diag(1/β), A_jk = r_jk F0_k, and l_k, u_k the images of the exact force box
[F̃_k^passive, F̃_k(a = 1)]: the linearised problem has the true one's feasible set. Its
solution is y = clip(Bᵀλ, l, u) (KKT of a separable box QP) with λ maximising the QP's
regularised dual (Newton's method with an Armijo line search). ε (tiny, relative) makes the
maximiser exist always: where no activations in the box make the torques (infeasible), it is
the least-violation answer, minimising ‖By − c‖ with the smallest ‖y‖ among those. Each step
is backtracked until Σ a² falls (beyond its rounding); repeat until a step moves the forces by
no more than _X_TOL. β is the Hill curve's exact slope (static_opt.activation_slope): a finite
difference's error would shift the fixed point, where a_k β_k = (Aᵀλ)_k.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from myoarm.host.dynamics.small_linalg import solve_spd
from myoarm.host.muscles.curves import FV_HILL, MAX_TENDON_FORCE
from myoarm.host.muscles.equilibrium import OK, loaded_geometry
from myoarm.host.muscles.layout import (
    COS,
    F0,
    F_INFEASIBLE,
    F_RUPTURE,
    F_SATURATED,
    F_SLACK,
    FT,
    L0T,
    LM,
    LMT,
    STRAIN,
    W,
)
from myoarm.host.muscles.static_opt import _CANNOT, activation_for, activation_slope

_GN_ITER = 40  # Gauss–Newton steps at most
_NEWTON_ITER = 60  # semismooth Newton steps per QP at most
_X_TOL = 1e-11  # F0: the forces have stopped changing (a step this small is taken, then stop)
_COST_ROUNDING = 1e-13  # relative: what Σ a² can be off by rounding (6 muscles: ~1e-16)
_H = 1e-7  # F0: the step of the slope β
_ROUNDING_STEP = 1e-6  # F0: _balance's largest correction (it only mends rounding)
_CAP_ITER = 64  # bisection halvings of the force at a = 1 (to rounding)
_EPS = 1e-13  # relative regularisation of the QP's multipliers
BALANCE_TOL = 1e-9  # N·m: a torque balanced within this is exact (else: infeasible)


@njit(cache=True)
def _slope(x, a_x, lo, cap, lmt, p, v, fv_model):
    """β = da/dF̃ at x, one-sided inside [lo, cap] and the fiber's range (> 0)."""
    if x + _H <= cap:
        a_hi = activation_for(x + _H, lmt, p, v, fv_model)
        if a_hi < _CANNOT:
            return max((a_hi - a_x) / _H, 1e-12)
    if x - _H >= lo:
        a_lo = activation_for(x - _H, lmt, p, v, fv_model)
        if a_lo < _CANNOT:
            return max((a_x - a_lo) / _H, 1e-12)
    return 1.0  # a box narrower than _H: y's box is a point, any slope keeps B well scaled


@njit(cache=True)
def _linearise(x, lo, cap, lmt, p, v, fv_model):
    """(a, β, over) at x: the Hill curve's exact slope (activation_slope), else a finite one;
    over: the fiber cannot make x (a is then 1, as _activation)."""
    if fv_model == FV_HILL:
        a, slope = activation_slope(x, lmt, p, v)
        if a < _CANNOT:
            return a, max(slope, 1e-12), False
    a = activation_for(x, lmt, p, v, fv_model)
    over = a >= _CANNOT
    if over:
        a = 1.0
    return a, _slope(x, a, lo, cap, lmt, p, v, fv_model), over


@njit(cache=True)
def _activation(x, lmt, p, v, fv_model):
    """a(F̃), 1 where the fiber cannot make it (only by rounding at the top of the box)."""
    a = activation_for(x, lmt, p, v, fv_model)
    return 1.0 if a >= _CANNOT else a


@njit(cache=True)
def _cap(ok, bad, lmt, p, v, fv_model):
    """The force at a = 1 by bisection between a force the fiber makes (ok) and one it cannot."""
    for _ in range(_CAP_ITER):
        mid = 0.5 * (ok + bad)
        if mid <= ok or mid >= bad:
            break
        if activation_for(mid, lmt, p, v, fv_model) < _CANNOT:
            ok = mid
        else:
            bad = mid
    return ok


@njit(cache=True)
def _cost(trial, x, t, out, n, var, mp, vel, fv_model, nv, lo, cap, alpha, beta, a_at, b_at,
          over):
    """Σ a² at x + t (trial − x); a, β there into a_at, b_at (the next linearisation), and
    into over whether the fiber cannot make that force. A muscle that does not move keeps
    alpha, beta (a, β at x; x is a force it makes): a passive one, mostly."""
    total = 0.0
    for i in range(nv):
        at = x[i] + t * (trial[i] - x[i])
        if at == x[i]:
            a_at[i] = alpha[i]
            b_at[i] = beta[i]
            over[i] = False
        else:
            k = var[i]
            a_at[i], b_at[i], over[i] = _linearise(at, lo[i], cap[i], out[n, k, LMT], mp[k],
                                                   vel[k], fv_model)
        total += a_at[i] * a_at[i]
    return total


@njit(cache=True)
def _box_qp(b, c, lo, hi, lam, nb, nv, scratch_j, grad, y, step, base):
    """Solve eq. S1: y = clip(Bᵀλ, lo, hi) with λ maximising the concave, once differentiable
    dual D(λ) = λᵀc − Σ_k φ_k((Bᵀλ)_k) − ε|λ|²/2 (φ_k(s) = max_{lo ≤ y ≤ hi} sy − y²/2), by
    Newton's method with an Armijo line search on D. b (nb, nv); λ in/out (warm start);
    step, base (nb,): scratch."""
    scale = 0.0
    for j in range(nb):
        for k in range(nv):
            scale = max(scale, b[j, k] * b[j, k])
    eps = _EPS * (scale + 1e-300)
    tol = 1e-14 * (math.sqrt(scale) + 1.0)
    value = _dual(b, c, lo, hi, lam, nb, nv, eps, grad, y)
    for _ in range(_NEWTON_ITER):
        norm = 0.0
        for j in range(nb):
            norm = max(norm, abs(grad[j]))
        if norm <= tol:
            break
        # −Hessian: B_F B_Fᵀ + εI over the muscles inside their box (closed: λ = 0 moves)
        for i in range(nb):
            for j in range(nb):
                acc = eps if i == j else 0.0
                for k in range(nv):
                    st = 0.0
                    for jj in range(nb):
                        st += b[jj, k] * lam[jj]
                    if lo[k] <= st <= hi[k]:
                        acc += b[i, k] * b[j, k]
                scratch_j[i, j] = acc
        slope = 0.0
        for i in range(nb):
            step[i] = grad[i]
            base[i] = lam[i]
        solve_spd(scratch_j, step, nb)
        for i in range(nb):
            slope += grad[i] * step[i]
        t = 1.0
        accepted = False
        # near the maximiser D's rise (~slope) is below D's rounding: there the full step is
        # taken when it shrinks the gradient (D is piecewise quadratic: Newton's step is exact)
        flat = 0.5 * slope <= 1e-12 * (abs(value) + 1e-300)
        for _ in range(60):
            for i in range(nb):
                lam[i] = base[i] + t * step[i]
            trial = _dual(b, c, lo, hi, lam, nb, nv, eps, grad, y)
            if trial >= value + 1e-4 * t * slope:
                accepted = True
                break
            if flat:
                shrunk = 0.0
                for j in range(nb):
                    shrunk = max(shrunk, abs(grad[j]))
                if shrunk < norm:
                    accepted = True
                    break
            t *= 0.5
        if not accepted:
            for i in range(nb):
                lam[i] = base[i]
            _dual(b, c, lo, hi, lam, nb, nv, eps, grad, y)
            break
        value = trial


@njit(cache=True)
def _dual(b, c, lo, hi, lam, nb, nv, eps, grad, y):
    """D(λ) of _box_qp; its gradient c − B y − ελ into grad, y = clip(Bᵀλ) into y."""
    total = 0.0
    for j in range(nb):
        total += lam[j] * (c[j] - 0.5 * eps * lam[j])
    for k in range(nv):
        s = 0.0
        for j in range(nb):
            s += b[j, k] * lam[j]
        yk = min(hi[k], max(lo[k], s))
        y[k] = yk
        total -= s * yk - 0.5 * yk * yk  # φ_k(s)
    for j in range(nb):
        g = c[j] - eps * lam[j]
        for k in range(nv):
            g -= b[j, k] * y[k]
        grad[j] = g
    return total


@njit(cache=True)
def coupled_share(n, mp, arms, rows, tau, out, flags, agonist, fv_model, vel):
    """Solve the coupled problem of sample n from the passive states in out[n], flags[n].

    arms (m, n_joints): moment arms, m; rows: the joints to balance (those a muscle crosses);
    tau (n_joints,): their torques, N m; vel (m,): each muscle's normalised fiber velocity of
    its passive state (0 without history). Writes forces and loaded geometry of the muscles
    it activates (agonist), the flags; returns True when the torques are balanced."""
    m = mp.shape[0]
    nb = rows.shape[0]
    for k in range(m):
        if flags[n, k] & F_RUPTURE:  # a passive state that does not exist: nothing balances
            for kk in range(m):
                flags[n, kk] |= F_INFEASIBLE
            return False
    var = np.empty(m, dtype=np.int64)  # the muscles that can pull (not slack)
    nv = 0
    for k in range(m):
        if not flags[n, k] & F_SLACK:
            var[nv] = k
            nv += 1
    # one allocation each for the vectors (per sample, several are a measurable share)
    work = np.empty((11, nv))
    x, lo, cap, alpha, beta, ylo, yhi, y, trial, a_try, b_try = (
        work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7], work[8],
        work[9], work[10])
    marks = np.empty((2, nv), dtype=np.bool_)
    over, known = marks[0], marks[1]
    mats = np.empty((2, nb, nv))
    a_mat, b_mat = mats[0], mats[1]
    small = np.zeros((5, nb))
    c, lam, res, step, base = small[0], small[1], small[2], small[3], small[4]
    jac = np.empty((nb, nb))
    for i in range(nv):
        k = var[i]
        lo[i] = out[n, k, FT] / mp[k, F0]
        x[i] = lo[i]
        # the exact force box: a ≤ 1 is F̃ ≤ its force at a = 1 (found when an iterate first
        # passes it: until then the box's top cannot matter), so the linearised problem has the
        # true problem's feasible set and least violation; Gauss–Newton moves the cost only
        cap[i] = MAX_TENDON_FORCE
        known[i] = activation_for(cap[i], out[n, k, LMT], mp[k], vel[k], fv_model) < _CANNOT
        for j in range(nb):
            a_mat[j, i] = arms[k, rows[j]] * mp[k, F0]
    cost = math.inf
    fresh = True  # the next step is taken whole: x does not yet balance (or least-violate)
    steps = 0
    ready = False  # alpha, beta hold a and β at x (from the cost of the step that made x)
    for _ in range(_GN_ITER + m):
        for i in range(nv):
            if not ready:
                k = var[i]
                alpha[i], beta[i], _ = _linearise(x[i], lo[i], cap[i], out[n, k, LMT], mp[k],
                                                  vel[k], fv_model)
            ylo[i] = alpha[i] + beta[i] * (lo[i] - x[i])
            yhi[i] = alpha[i] + beta[i] * (cap[i] - x[i])
        ready = False
        for j in range(nb):
            s = tau[rows[j]]
            for i in range(nv):
                b_mat[j, i] = a_mat[j, i] / beta[i]
                s += a_mat[j, i] * (alpha[i] / beta[i] - x[i])
            c[j] = s
        _box_qp(b_mat, c, ylo, yhi, lam, nb, nv, jac, res, y, step, base)
        for i in range(nv):
            trial[i] = min(cap[i], max(lo[i], x[i] + (y[i] - alpha[i]) / beta[i]))
        t = 1.0
        new_cost = _cost(trial, x, t, out, n, var, mp, vel, fv_model, nv, lo, cap, alpha, beta,
                         a_try, b_try, over)
        found = False
        for i in range(nv):
            k = var[i]
            if not known[i] and over[i]:
                cap[i] = _cap(x[i], trial[i], out[n, k, LMT], mp[k], vel[k], fv_model)
                known[i] = True
                found = True
        if found:  # a smaller box: solve again from the same x
            fresh = True
            continue
        full = 0.0
        for i in range(nv):
            full = max(full, abs(trial[i] - x[i]))
        if full <= _X_TOL:  # Gauss–Newton's steps shrink ~100-fold each: the rest is rounding
            for i in range(nv):
                x[i] = trial[i]
            break
        # once x balances, every iterate makes the same torques (or the same least
        # violation): backtracking along the segment keeps that and makes Σ a² fall (a rise
        # within Σ a²'s rounding is no rise: there the steps are ~1e-7 F0 and Gauss–Newton
        # converges on its own; backtracking them on rounding noise would stall it)
        while not fresh and new_cost > cost * (1.0 + _COST_ROUNDING) and t > 1e-6:
            t *= 0.5
            new_cost = _cost(trial, x, t, out, n, var, mp, vel, fv_model, nv, lo, cap, alpha,
                             beta, a_try, b_try, over)
        fresh = False
        for i in range(nv):
            x[i] = x[i] + t * (trial[i] - x[i])
            alpha[i] = a_try[i]
            beta[i] = b_try[i]
        cost = new_cost
        ready = True
        steps += 1
        if steps >= _GN_ITER:
            break
    balanced = _balance(x, lo, a_mat, tau, rows, nb, nv, jac, res, var, out, n, mp, vel,
                        fv_model)
    for i in range(nv):
        k = var[i]
        if x[i] <= lo[i]:
            continue  # passive: a = 0, its passive state stands
        o = out[n, k]
        o[FT] = x[i] * mp[k, F0]
        strain, lm, cos_a, outcome = loaded_geometry(x[i], o[LMT], mp[k, L0T], mp[k, W])
        o[STRAIN] = strain
        o[LM] = lm
        o[COS] = cos_a
        agonist[n, k] = True
        if outcome != OK:
            flags[n, k] |= F_INFEASIBLE
    if not balanced:
        for k in range(m):
            flags[n, k] |= F_INFEASIBLE
        for i in range(nv):
            k = var[i]
            if agonist[n, k] and activation_for(x[i], out[n, k, LMT], mp[k], vel[k],
                                                fv_model) >= 1.0 - 1e-9:
                flags[n, k] |= F_SATURATED
    return balanced


@njit(cache=True)
def _balance(x, lo, a_mat, tau, rows, nb, nv, jac, res, var, out, n, mp, vel, fv_model):
    """What rounding leaves of the torques goes to the muscles strictly inside their bounds
    (a least-norm step); True when the torques then balance within BALANCE_TOL."""
    free = np.zeros(nv, dtype=np.bool_)
    step = np.empty(nv)
    for i in range(nv):
        k = var[i]
        inside = x[i] > lo[i]
        if inside and activation_for(x[i], out[n, k, LMT], mp[k], vel[k],
                                     fv_model) >= 1.0 - 1e-12:
            inside = False
        free[i] = inside
    worst = 0.0
    for _ in range(3):
        worst = 0.0
        for j in range(nb):
            s = tau[rows[j]]
            for i in range(nv):
                s -= a_mat[j, i] * x[i]
            res[j] = s
            worst = max(worst, abs(s))
        if worst <= BALANCE_TOL * 1e-3:
            return True
        scale = 0.0
        for i in range(nb):
            for j in range(nb):
                s = 0.0
                for k in range(nv):
                    if free[k]:
                        s += a_mat[i, k] * a_mat[j, k]
                jac[i, j] = s
            scale = max(scale, jac[i, i])
        if scale == 0.0:
            break  # no muscle is free to take it
        for i in range(nb):  # relative: a joint no free muscle crosses makes jac singular
            jac[i, i] += 1e-13 * scale
        sol = res.copy()
        solve_spd(jac, sol, nb)
        for k in range(nv):
            step[k] = 0.0
            if free[k]:
                for j in range(nb):
                    step[k] += a_mat[j, k] * sol[j]
                if not abs(step[k]) <= _ROUNDING_STEP:
                    return worst <= BALANCE_TOL  # not rounding: leave the solver's answer
        for k in range(nv):
            if free[k]:
                x[k] = max(lo[k], x[k] + step[k])
    return worst <= BALANCE_TOL
