"""Muscle paths: musculotendon length and moment arm about the spanned joint (eq. 1, 2, 10-12).

Everything is computed in the frame of the spanned joint J_j (origin at the joint, axes of the
proximal link L_{j-1}), with θ the joint's own angle: both attachments live on the two links
next to it, so earlier joints do not matter. Points are (y, z).

- origin on L_{j-1}:    c_o = (s r_o, -(l_{j-1} - h_o))
- insertion on L_j:     c_i = Rot(θ) (s r_i, h_i)
- A positive θ bends L_j towards -y, so a muscle on side s is on the concave side (a straight
  chord) when s·θ ≤ 0 and on the convex side (wrapped round the joint) when s·θ > 0.
- Moment arm = torque about +x on the distal link per newton of tendon force,
  ((c_i × u)·x) with u the unit pull from c_i towards c_o (eq. 10-12: its magnitude is
  sqrt(|c'|² - (c'·u)²)). Wrapped, the pull runs along L_j's axis at the surface: -s r_i.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from myoarm.host.model.arm import Arm, Muscle, PolynomialPath, SplinePath

MAX_EXPONENT = 12  # per joint in a path polynomial (docs/formats.md "Arm in 3-D")
MIN_SPLINE_POINTS = 4  # per joint: not-a-knot needs four points for a cubic


@njit(cache=True)
def path_length_and_moment_arm(theta, side, r_origin, d_origin, r_insertion, h_insertion):
    """Musculotendon length l^MT (m) and signed moment arm (m) at joint angle theta (rad).

    d_origin is the origin's distance from the spanned joint along the proximal link
    (l_{j-1} - h_o); h_insertion the insertion's height on the distal link.  # eq. 1, 2
    """
    if side * theta > 0.0:
        # convex side: along the proximal bone, round the joint (arc r·|θ|), along the distal bone
        # (eq. 1 corrected: θ in radians, no 1/π; docs/method.md §10 item 1)
        length = d_origin + h_insertion + r_insertion * abs(theta)
        return length, -side * r_insertion
    c = math.cos(theta)
    s = math.sin(theta)
    yi = side * r_insertion * c - h_insertion * s
    zi = side * r_insertion * s + h_insertion * c
    dy = side * r_origin - yi
    dz = -d_origin - zi
    length = math.sqrt(dy * dy + dz * dz)
    return length, (yi * dz - zi * dy) / length


def path_geometry(arm: Arm, muscle: Muscle) -> tuple[int, float, float, float, float]:
    """The constants of path_length_and_moment_arm for one muscle of an arm."""
    prox = arm.links[muscle.origin.link]
    dist = arm.links[muscle.insertion.link]
    return (
        muscle.side,
        prox.radius,
        prox.length - muscle.origin.height,
        dist.radius,
        muscle.insertion.height,
    )


def muscle_path(arm: Arm, muscle: Muscle, theta) -> tuple[np.ndarray, np.ndarray]:
    """Length (m) and moment arm (m) of one muscle at angles theta (rad) of its joint."""
    theta = np.asarray(theta, dtype=float)
    geom = path_geometry(arm, muscle)
    flat = theta.ravel()
    length = np.empty_like(flat)
    moment = np.empty_like(flat)
    for n, th in enumerate(flat):
        length[n], moment[n] = path_length_and_moment_arm(th, *geom)
    return length.reshape(theta.shape), moment.reshape(theta.shape)


# ---------------------------------------------------------------------------------------------
# Function-based paths (docs/formats.md "Arm in 3-D", docs/method.md §3).


@njit(cache=True)
def polynomial_path(exponents, coefficients, q, powers, arms):
    """l^MT(q) = Σ_t c_t Π_k q_k^e_tk (m) and the moment arms r_k = −∂l^MT/∂q_k (m) into
    `arms` (d,), at the crossed joints' angles q (d,) rad. exponents (T, d) int, coefficients
    (T,); powers (d, MAX_EXPONENT + 1) is scratch.  # eq. P1, P2"""
    d = q.shape[0]
    top = 0
    for t in range(exponents.shape[0]):
        for k in range(d):
            top = max(top, exponents[t, k])
    for k in range(d):  # q_k^0 … q_k^top, by products (0^0 = 1)
        powers[k, 0] = 1.0
        for e in range(1, top + 1):
            powers[k, e] = powers[k, e - 1] * q[k]
        arms[k] = 0.0
    length = 0.0
    for t in range(exponents.shape[0]):
        c = coefficients[t]
        term = c
        for k in range(d):
            term *= powers[k, exponents[t, k]]
        length += term  # eq. P1
        for k in range(d):
            e = exponents[t, k]
            if e == 0:
                continue
            g = c * e * powers[k, e - 1]
            for kk in range(d):
                if kk != k:
                    g *= powers[kk, exponents[t, kk]]
            arms[k] -= g  # eq. P2: r_k = −∂l^MT/∂q_k
    return length


def polynomial_arrays(path: PolynomialPath) -> tuple[np.ndarray, np.ndarray]:
    """The (T, d) exponents and (T,) coefficients of a path, as polynomial_path reads them."""
    return (np.array(path.exponents, dtype=np.int64).reshape(len(path.coefficients), -1),
            np.array(path.coefficients, dtype=np.float64))


@njit(cache=True)
def spline_path(lower, step, shape, table, q, weights, arms):
    """l^MT(q) of a tensor-product cubic spline (m) and r_k = −∂l^MT/∂q_k into `arms` (d,), at
    the crossed joints' angles q (d,) rad. lower, step (d,) rad; shape (d,) points (int or
    whole floats); table: per
    grid point (C order) its 2^d Hermite data, the value and the derivatives along each
    subset of joints (bit k: joint k) in grid units (spline_table); weights (d, ≥ 10) is
    scratch (no allocation per call). Beyond the grid the edge cell's cubic goes on.
    # eq. P3, P4"""
    d = q.shape[0]
    s = 1
    for k in range(d - 1, -1, -1):
        weights[k, 9] = s  # the grid's stride along joint k (exact in a float)
        s *= int(shape[k])
    for k in range(d):  # cubic Hermite basis on the cell [i, i + 1], t in grid units
        u = (q[k] - lower[k]) / step[k]
        i = min(max(int(math.floor(u)), 0), int(shape[k]) - 2)
        t = u - i
        weights[k, 8] = i
        t2 = t * t
        t3 = t2 * t
        weights[k, 0] = 2.0 * t3 - 3.0 * t2 + 1.0  # value at i
        weights[k, 1] = t3 - 2.0 * t2 + t  # slope at i
        weights[k, 2] = -2.0 * t3 + 3.0 * t2  # value at i + 1
        weights[k, 3] = t3 - t2  # slope at i + 1
        weights[k, 4] = (6.0 * t2 - 6.0 * t) / step[k]  # their derivatives, per rad
        weights[k, 5] = (3.0 * t2 - 4.0 * t + 1.0) / step[k]
        weights[k, 6] = (-6.0 * t2 + 6.0 * t) / step[k]
        weights[k, 7] = (3.0 * t2 - 2.0 * t) / step[k]
        arms[k] = 0.0
    n_data = 1 << d
    length = 0.0
    for combo in range(4 ** d):  # digit c_k: node i + (c_k >> 1), datum (c_k & 1)
        node = 0
        mask = 0
        c = combo
        for k in range(d):
            digit = c & 3
            c >>= 2
            node += (int(weights[k, 8]) + (digit >> 1)) * int(weights[k, 9])
            mask |= (digit & 1) << k
        datum = table[node * n_data + mask]
        if datum == 0.0:
            continue
        w = datum
        c = combo
        for k in range(d):
            w *= weights[k, _basis(c & 3)]
            c >>= 2
        length += w  # eq. P3
        for k in range(d):
            g = datum
            c = combo
            for kk in range(d):
                b = _basis(c & 3)
                g *= weights[kk, b + 4] if kk == k else weights[kk, b]
                c >>= 2
            arms[k] -= g  # eq. P4: r_k = −∂l^MT/∂q_k
    return length


@njit(cache=True)
def _basis(digit):
    """The weights column of a digit: value at i (0), slope at i (1), at i + 1 (2, 3)."""
    return (digit >> 1) * 2 + (digit & 1)


def not_a_knot_slopes(n: int) -> np.ndarray:
    """(n, n): the slopes at the points (per grid unit) of the not-a-knot cubic spline through
    n equally spaced values, as a linear map of the values."""
    from scipy.interpolate import CubicSpline

    x = np.arange(float(n))
    return CubicSpline(x, np.eye(n), bc_type="not-a-knot")(x, 1)


def spline_table(path: SplinePath) -> np.ndarray:
    """The flat Hermite table spline_path reads: per grid point, for each subset of the joints
    (bit k: joint k), the values differentiated along those joints (grid units). A tensor
    product of 1-D splines is the product of each joint's slope map (docs/method.md §20)."""
    shape = tuple(path.shape)
    d = len(shape)
    values = np.array(path.values, dtype=np.float64).reshape(shape)
    slopes = [not_a_knot_slopes(n) for n in shape]
    table = np.empty(values.shape + (1 << d,))
    for mask in range(1 << d):
        a = values
        for k in range(d):
            if mask >> k & 1:
                a = np.moveaxis(np.tensordot(slopes[k], a, axes=(1, k)), 0, k)
        table[..., mask] = a
    return np.ascontiguousarray(table.ravel())


def spline_arrays(path: SplinePath) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lower, step, shape, table) as spline_path reads them."""
    return (np.array(path.lower, dtype=np.float64), np.array(path.step, dtype=np.float64),
            np.array(path.shape, dtype=np.int64), spline_table(path))


def function_path(path, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """l^MT (N,) and moment arms (N, d) of a function-based path (either kind) at the crossed
    joints' angles q (N, d) rad."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n, d = q.shape
    lengths = np.empty(n)
    arms = np.empty((n, d))
    scratch = np.empty((d, MAX_EXPONENT + 1))
    if isinstance(path, SplinePath):
        lower, step, shape, table = spline_arrays(path)
        for i in range(n):
            lengths[i] = spline_path(lower, step, shape, table, q[i], scratch, arms[i])
    else:
        ex, co = polynomial_arrays(path)
        for i in range(n):
            lengths[i] = polynomial_path(ex, co, q[i], scratch, arms[i])
    return lengths, arms


def muscle_lengths_and_arms(arm: Arm, q) -> tuple[np.ndarray, np.ndarray]:
    """Every muscle's l^MT (N, m) and moment arms about every moving joint (N, m, dof), m, at
    moving-joint angles q (N, dof) rad (zero where a muscle does not cross the joint)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    theta = arm.full_angles(q)
    n, m = q.shape[0], len(arm.muscles)
    lengths = np.empty((n, m))
    arms = np.zeros((n, m, arm.dof))
    for k, mus in enumerate(arm.muscles):
        if mus.surface:
            lengths[:, k], arms[:, k, arm.dof_index(mus.joint)] = muscle_path(
                arm, mus, theta[:, mus.joint])
            continue
        cols = list(mus.crossed)
        dofs = [arm.dof_index(j) for j in cols]
        lengths[:, k], arms[:, k, dofs] = function_path(mus.path, theta[:, cols])
    return lengths, arms
