"""The coupled static optimisation as it was before its fast form (docs/method.md §14,
"Coupled muscles", eq. S1): Gauss–Newton with a finite-difference slope β, the force at a = 1
by bisection, every Armijo test on the dual's value. Kept unchanged (but for this docstring)
as the reference tests/test_static_opt_coupled.py checks myoarm.host.muscles.
static_opt_coupled against: same flags, the same activations within the old form's own
accuracy, and a cost Σ a² never above the old form's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from myoarm.host.dynamics.small_linalg import solve_spd
from myoarm.host.muscles.curves import MAX_TENDON_FORCE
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
from myoarm.host.muscles.static_opt import _CANNOT, activation_for

_GN_ITER = 40  # Gauss–Newton steps at most
_NEWTON_ITER = 60  # semismooth Newton steps per QP at most
_X_TOL = 1e-13  # F0: the forces have stopped changing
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
def _cost(trial, x, t, out, n, var, mp, vel, fv_model, nv):
    """Σ a² at x + t (trial − x)."""
    total = 0.0
    for i in range(nv):
        k = var[i]
        a = _activation(x[i] + t * (trial[i] - x[i]), out[n, k, LMT], mp[k], vel[k], fv_model)
        total += a * a
    return total


@njit(cache=True)
def _box_qp(b, c, lo, hi, lam, nb, nv, scratch_j, grad, y):
    """Solve eq. S1: y = clip(Bᵀλ, lo, hi) with λ maximising the concave, once differentiable
    dual D(λ) = λᵀc − Σ_k φ_k((Bᵀλ)_k) − ε|λ|²/2 (φ_k(s) = max_{lo ≤ y ≤ hi} sy − y²/2), by
    Newton's method with an Armijo line search on D. b (nb, nv); λ in/out (warm start)."""
    scale = 0.0
    for j in range(nb):
        for k in range(nv):
            scale = max(scale, b[j, k] * b[j, k])
    eps = _EPS * (scale + 1e-300)
    tol = 1e-14 * (math.sqrt(scale) + 1.0)
    value = _dual(b, c, lo, hi, lam, nb, nv, eps, grad, y)
    step = np.empty(nb)
    base = np.empty(nb)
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
        for _ in range(60):
            for i in range(nb):
                lam[i] = base[i] + t * step[i]
            trial = _dual(b, c, lo, hi, lam, nb, nv, eps, grad, y)
            if trial >= value + 1e-4 * t * slope:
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
def reference_coupled_share(n, mp, arms, rows, tau, out, flags, agonist, fv_model, vel):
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
    x = np.empty(nv)
    lo = np.empty(nv)
    cap = np.empty(nv)
    alpha = np.empty(nv)
    beta = np.empty(nv)
    ylo = np.empty(nv)
    yhi = np.empty(nv)
    y = np.empty(nv)
    trial = np.empty(nv)
    known = np.empty(nv, dtype=np.bool_)
    a_mat = np.empty((nb, nv))
    b_mat = np.empty((nb, nv))
    c = np.empty(nb)
    lam = np.zeros(nb)
    jac = np.empty((nb, nb))
    res = np.empty(nb)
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
    for _ in range(_GN_ITER + m):
        for i in range(nv):
            k = var[i]
            a_x = _activation(x[i], out[n, k, LMT], mp[k], vel[k], fv_model)
            alpha[i] = a_x
            beta[i] = _slope(x[i], a_x, lo[i], cap[i], out[n, k, LMT], mp[k], vel[k], fv_model)
            ylo[i] = a_x + beta[i] * (lo[i] - x[i])
            yhi[i] = a_x + beta[i] * (cap[i] - x[i])
        for j in range(nb):
            s = tau[rows[j]]
            for i in range(nv):
                b_mat[j, i] = a_mat[j, i] / beta[i]
                s += a_mat[j, i] * (alpha[i] / beta[i] - x[i])
            c[j] = s
        _box_qp(b_mat, c, ylo, yhi, lam, nb, nv, jac, res, y)
        found = False
        for i in range(nv):
            trial[i] = min(cap[i], max(lo[i], x[i] + (y[i] - alpha[i]) / beta[i]))
            k = var[i]
            if not known[i] and activation_for(trial[i], out[n, k, LMT], mp[k], vel[k],
                                               fv_model) >= _CANNOT:
                cap[i] = _cap(x[i], trial[i], out[n, k, LMT], mp[k], vel[k], fv_model)
                known[i] = True
                found = True
        if found:  # a smaller box: solve again from the same x
            fresh = True
            continue
        # once x balances, every iterate makes the same torques (or the same least
        # violation): backtracking along the segment keeps that and makes Σ a² fall
        t = 1.0
        new_cost = _cost(trial, x, t, out, n, var, mp, vel, fv_model, nv)
        while not fresh and new_cost > cost and t > 1e-6:
            t *= 0.5
            new_cost = _cost(trial, x, t, out, n, var, mp, vel, fv_model, nv)
        fresh = False
        change = 0.0
        for i in range(nv):
            new = x[i] + t * (trial[i] - x[i])
            change = max(change, abs(new - x[i]))
            x[i] = new
        cost = new_cost
        steps += 1
        if change <= _X_TOL or steps >= _GN_ITER:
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
