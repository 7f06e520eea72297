"""The scene's unit meshes, indexed (each vertex shaded once however many triangles share it:
llvmpipe shades vertices on the CPU), counter-clockwise seen from outside: the cylinders and the
geodesic spheres of every level of detail, and the level a cylinder or sphere of a given size on
screen needs.

On llvmpipe a multisampled triangle costs its set-up and rasterisation whatever its size (a
cylinder's sides are long slivers), and a belly or joint is 20–40 px across at 1280×720, a bone
15, a tendon 4, a few px in a thumbnail: each is drawn with the coarsest mesh whose outline stays
within SILHOUETTE_PX of the true one. The
geodesic sphere (an icosahedron's faces cut into freq² triangles, pushed onto the sphere) has
nearly even triangles: the 320 of frequency 4 have the same longest edge (18.7°) as a 16 × 24
latitude–longitude sphere's 720.
"""

from __future__ import annotations

import functools

import numpy as np

SPHERE_LEVELS = (2, 3, 4, 5, 6)  # geodesic frequencies: 80, 180, 320, 500, 720 triangles
# px: the largest gap between a level's outline and the true one (the chord's sagitta over its
# longest edge); the 16 × 24 sphere drawn before had 0.23 px at a joint 34 px across
SILHOUETTE_PX = 0.25
CYLINDER_LEVELS = (8, 12, 16, 24, 32, 48)  # sides of a cylinder: its outline's polygon


def cylinder_mesh(segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Unit cylinder (radius 1, z from -0.5 to 0.5) with caps: (vertices (n, 6)
    position+normal rows, triangle indices (k,) uint32: the side's 6 · segments first, then
    the caps')."""
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    c, s = np.cos(a), np.sin(a)
    zero, one = np.zeros_like(a), np.ones_like(a)

    def ring(z, nx, ny, nz):
        return np.stack([c, s, np.full_like(a, z), nx, ny, nz], axis=-1)

    n = segments + 1
    verts = np.concatenate([
        ring(-0.5, c, s, zero), ring(0.5, c, s, zero),  # side: bottom, top rings
        ring(0.5, zero, zero, one), ring(-0.5, zero, zero, -one),  # caps' rings
        [[0, 0, 0.5, 0, 0, 1], [0, 0, -0.5, 0, 0, -1]],  # caps' centres
    ])
    j = np.arange(segments)
    b0, b1, t0, t1 = j, j + 1, n + j, n + j + 1
    side = np.stack([b0, b1, t1, b0, t1, t0], axis=-1).reshape(-1)
    top_c, bottom_c = 4 * n, 4 * n + 1
    top = np.stack([np.full(segments, top_c), 2 * n + j, 2 * n + j + 1], axis=-1).reshape(-1)
    bottom = np.stack([np.full(segments, bottom_c), 3 * n + j + 1, 3 * n + j],
                      axis=-1).reshape(-1)
    return (verts.astype(np.float32),
            np.concatenate([side, top, bottom]).astype(np.uint32))


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    g = 0.5 * (1.0 + 5.0 ** 0.5)
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
                  [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]],
                 dtype=float)
    faces = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                      [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                      [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                      [8, 6, 7], [9, 8, 1]])
    return v / np.linalg.norm(v, axis=1, keepdims=True), faces


@functools.cache
def geodesic_mesh(freq: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere, 20·freq² triangles: (vertices (n, 6) position+normal rows — the normal is
    the position —, triangle indices (k,) uint32); read-only (cached)."""
    if freq < 1:
        raise ValueError(f"geodesic sphere: frequency must be ≥ 1, got {freq}")
    corners, faces = _icosahedron()
    i, j = (g.reshape(-1) for g in np.meshgrid(np.arange(freq + 1), np.arange(freq + 1),
                                               indexing="ij"))
    keep = i + j <= freq
    i, j = i[keep], j[keep]
    at = {(a, b): k for k, (a, b) in enumerate(zip(i.tolist(), j.tolist(), strict=True))}
    local = []  # one face's triangles on its barycentric grid
    for a in range(freq):
        for b in range(freq - a):
            local.append((at[a, b], at[a + 1, b], at[a, b + 1]))
            if a + b + 1 < freq:
                local.append((at[a + 1, b], at[a + 1, b + 1], at[a, b + 1]))
    p0, p1, p2 = (corners[faces[:, k]][:, None] for k in range(3))
    pts = p0 + (p1 - p0) * (i / freq)[None, :, None] + (p2 - p0) * (j / freq)[None, :, None]
    pts = pts.reshape(-1, 3)
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    tri = (np.array(local)[None] + (np.arange(len(faces)) * i.size)[:, None, None]).reshape(-1, 3)
    # the faces' shared edges hold the same points: one vertex each
    verts, which = np.unique(np.round(pts, 9), axis=0, return_inverse=True)
    verts /= np.linalg.norm(verts, axis=1, keepdims=True)
    tri = which.reshape(-1)[tri]
    e1, e2 = verts[tri[:, 1]] - verts[tri[:, 0]], verts[tri[:, 2]] - verts[tri[:, 0]]
    inward = (np.cross(e1, e2) * verts[tri].sum(axis=1)).sum(axis=1) < 0
    tri[inward] = tri[inward][:, ::-1]
    out = (np.concatenate([verts, verts], axis=1).astype(np.float32),
           tri.reshape(-1).astype(np.uint32))
    for arr in out:
        arr.setflags(write=False)
    return out


@functools.cache
def sagitta(freq: int) -> float:
    """The largest gap between the geodesic sphere of `freq` and the unit sphere along an
    outline: 1 − cos(θ/2) over its longest edge θ."""
    verts, index = geodesic_mesh(freq)
    tri = index.reshape(-1, 3)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    p = verts[:, :3].astype(float)
    cos = np.clip((p[edges[:, 0]] * p[edges[:, 1]]).sum(axis=1), -1.0, 1.0)
    return float(1.0 - np.cos(0.5 * np.arccos(cos.min())))


def cylinder_levels(radius_px: np.ndarray) -> np.ndarray:
    """Index into CYLINDER_LEVELS of each cylinder whose radius is `radius_px` (n,) px on
    screen: the fewest sides whose polygon, r·(1 − cos(π / sides)) inside the circle at most,
    stays within SILHOUETTE_PX; the most if none does."""
    gaps = 1.0 - np.cos(np.pi / np.array(CYLINDER_LEVELS, dtype=float))
    fits = np.asarray(radius_px, dtype=float)[:, None] * gaps[None, :] <= SILHOUETTE_PX
    return np.where(fits.any(axis=1), fits.argmax(axis=1), len(CYLINDER_LEVELS) - 1)


def sphere_levels(radius_px: np.ndarray) -> np.ndarray:
    """Index into SPHERE_LEVELS of each sphere whose largest semi-axis is `radius_px` (n,) px
    on screen: the coarsest level within SILHOUETTE_PX, the finest if none is."""
    gaps = np.array([sagitta(f) for f in SPHERE_LEVELS])
    fits = np.asarray(radius_px, dtype=float)[:, None] * gaps[None, :] <= SILHOUETTE_PX
    return np.where(fits.any(axis=1), fits.argmax(axis=1), len(SPHERE_LEVELS) - 1)
