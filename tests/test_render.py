"""The renderer: instance geometry, and real offscreen frames through EGL (llvmpipe).

Offscreen tests skip only where no OpenGL context can be created and CI is unset; in CI a
missing context fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from myoarm.host.config import DEFAULT_MOTION, load_arm, load_environment, load_motion
from myoarm.host.dynamics.kinematics import joint_positions
from myoarm.host.dynamics.motion import cosine_motion, sample_times
from myoarm.host.muscles.estimator import estimate
from myoarm.host.muscles.shape import belly_radii
from myoarm.host.render import geometry
from myoarm.host.render.geometry import BONE_COLOUR, NO_STATE_COLOUR, build_instances
from myoarm.host.render.meshes import (
    CYLINDER_LEVELS,
    SILHOUETTE_PX,
    SPHERE_LEVELS,
    cylinder_levels,
    geodesic_mesh,
    sagitta,
    sphere_levels,
)
from myoarm.host.render.offscreen import OffscreenRenderer, RenderError
from myoarm.host.render.scene import BACKGROUND, Camera

W, H = 320, 240


@pytest.fixture(scope="module")
def thesis(arm):
    """The thesis motion in environment B at 10 Hz with its estimated muscle states."""
    motion = load_motion(DEFAULT_MOTION, arm)
    t = sample_times(motion.duration, 10.0)
    q, qd, qdd = cosine_motion(motion, t)
    return estimate(arm, load_environment("B"), t, q, qd, qdd)


def rest_pose(arm):
    return np.array([0.5 * (lo + hi) for lo, hi in zip(arm.lower, arm.upper, strict=True)])


# ---------------------------------------------------------------- geometry (no GL needed)

def test_bones_span_the_joints_with_the_link_radius(arm):
    q = np.array([[0.3, 1.0], [-0.5, 0.2]])
    inst = build_instances(arm, q, np.full((2, 4), 0.07), np.zeros((2, 4)))
    pos = joint_positions(arm, q)
    for n in range(2):
        for i, link in enumerate(arm.links):
            m = inst.cylinders[n, geometry.bone_index(i)].astype(float)
            a = m @ [0, 0, -0.5, 1]
            b = m @ [0, 0, 0.5, 1]
            np.testing.assert_allclose(a[1:3], pos[n, i], atol=1e-6)
            np.testing.assert_allclose(b[1:3], pos[n, i + 1], atol=1e-6)
            np.testing.assert_allclose(np.linalg.norm(m[:3, 0]), link.radius, rtol=1e-6)
            np.testing.assert_allclose(np.linalg.norm(m[:3, 1]), link.radius, rtol=1e-6)


def test_bellies_are_the_constant_volume_spheroids(arm):
    lm = np.array([0.05, 0.07, 0.09, np.nan])
    inst = build_instances(arm, rest_pose(arm), lm, [0.0, 1.0, 0.5, np.nan])
    l0 = np.array([m.optimal_fiber_length for m in arm.muscles])
    f0 = np.array([m.max_isometric_force for m in arm.muscles])
    r_a, r_b = belly_radii(np.where(np.isnan(lm), l0, lm), l0, f0)
    for k in range(4):
        m = inst.spheres[geometry.belly_index(arm, k)].astype(float)
        np.testing.assert_allclose(np.linalg.norm(m[:3, :3], axis=0), [r_b[k], r_b[k], r_a[k]],
                                   rtol=1e-5)
        assert abs(m[0, 3]) < 1e-9  # in the y-z plane
    colours = inst.sphere_colour[[geometry.belly_index(arm, k) for k in range(4)]]
    np.testing.assert_allclose(colours[:3, :3], [[1, 1, 1], [1, 0, 0], [1, 0.5, 0.5]])
    np.testing.assert_allclose(colours[3], NO_STATE_COLOUR)


def test_tendons_reach_the_attachments_and_a_wrapped_one_follows_the_bend(arm):
    # M3 (+y side, J2) is on the convex side at a positive elbow angle: it wraps round J2
    q = np.array([0.0, np.radians(120.0)])
    inst = build_instances(arm, q, np.full(4, 0.06), np.zeros(4))
    paths = geometry.muscle_polylines(arm, q[None])[0]
    tendons = inst.cylinders[len(arm.links):].astype(float).reshape(
        4, 2, geometry.TENDON_SEGMENTS, 4, 4)
    ends = tendons @ np.array([[0, 0, -0.5, 1], [0, 0, 0.5, 1]]).T  # (..., 4, 2)
    pad = geometry.TENDON_RADIUS  # each tendon cylinder overlaps its neighbours by this much
    for k in range(4):
        np.testing.assert_allclose(ends[k, 0, 0, :3, 0], paths[k, 0], atol=pad + 1e-6)  # origin
        np.testing.assert_allclose(ends[k, 1, -1, :3, 1], paths[k, -1], atol=pad + 1e-6)
    # the wrapped distal tendon stays on the bone surface: every segment end at distance ≥ r
    # from the bone axes (never cutting through the joint)
    j2 = joint_positions(arm, q)[2]
    radius = arm.links[2].radius
    dist_pts = ends[3, 1, :, 1:3, 1]
    inside = np.linalg.norm(dist_pts - j2, axis=-1)
    assert np.all(inside >= radius * np.cos(np.pi / geometry.ARC_POINTS) - 1e-9)
    direction = ends[3, 1, :, 1:3, 1] - ends[3, 1, :, 1:3, 0]
    turns = np.abs(np.diff(np.arctan2(direction[:, 1], direction[:, 0])))
    assert turns.max() > 1e-3  # not a straight line: it bends at the joint


# ---------------------------------------------------------------- offscreen frames (EGL)

def pixel(image, uv):
    col, row = (int(round(float(x))) for x in uv)
    assert 0 <= col < W and 0 <= row < H, f"({col}, {row}) outside the {W}x{H} image"
    return image[row, col].astype(int)


def test_background_where_nothing_is(renderer, arm, thesis):
    inst = build_instances(arm, thesis.q[0], thesis.fiber_length[0], thesis.activation[0])
    image = renderer.frame(inst)
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    expected = np.round(np.array(BACKGROUND) * 255)
    for uv in ((3, 3), (W - 4, 3)):  # top corners: above the arm's whole motion range
        np.testing.assert_allclose(pixel(image, uv), expected, atol=2)


def test_bone_pixels_at_the_link_midpoints(renderer, arm, thesis):
    for n in (0, 5, 10):
        inst = build_instances(arm, thesis.q[n], thesis.fiber_length[n], thesis.activation[n])
        image = renderer.frame(inst)
        cam = renderer.camera(inst)
        pos = joint_positions(arm, thesis.q[n])
        mid = np.c_[np.zeros(len(arm.links)), 0.5 * (pos[:-1] + pos[1:])]
        for i, uv in enumerate(cam.project(mid, W, H)):
            rgb = pixel(image, uv) / 255.0
            k = rgb[0] / BONE_COLOUR[0]  # the shading factor, ambient … 1
            assert 0.3 < k <= 1.01, f"frame {n}, link {i}: {rgb}"
            np.testing.assert_allclose(rgb, k * np.array(BONE_COLOUR[:3]), atol=0.06,
                                       err_msg=f"frame {n}, link {i}")


@pytest.mark.parametrize("activation", [0.0, 1.0])
def test_belly_colour_white_at_rest_red_when_active(renderer, arm, activation):
    q = rest_pose(arm)
    inst = build_instances(arm, q, np.full(4, 0.07), np.full(4, activation))
    image = renderer.frame(inst)
    cam = renderer.camera(inst)
    centres = inst.spheres[[geometry.belly_index(arm, k) for k in range(4)], :3, 3]
    for k, uv in enumerate(cam.project(centres, W, H)):
        r, g, b = pixel(image, uv)
        if activation == 0.0:
            assert min(r, g, b) > 170 and max(r, g, b) - min(r, g, b) < 20, (k, r, g, b)
        else:
            assert r > 150 and g < 60 and b < 60, (k, r, g, b)


def test_frames_at_different_times_differ(renderer, arm, thesis):
    inst = build_instances(arm, thesis.q, thesis.fiber_length, thesis.activation)
    a, b = renderer.frame(inst.frame(0)), renderer.frame(inst.frame(5))
    assert np.any(a != b, axis=-1).sum() > 500


def test_multisampled_renderer_and_png(tmp_path, renderer, arm, thesis):
    inst = build_instances(arm, thesis.q[5], thesis.fiber_length[5], thesis.activation[5])
    with OffscreenRenderer(W, H, samples=4) as msaa:
        image = msaa.frame(inst)
    plain = renderer.frame(inst)
    assert np.mean(np.abs(image.astype(int) - plain)) < 8  # the same picture, smoother edges
    path = renderer.save_png(tmp_path / "sub" / "frame_0500.png", image)
    from PIL import Image

    np.testing.assert_array_equal(np.asarray(Image.open(path).convert("RGB")), image)


def test_missing_gl_backend_is_one_clear_line(monkeypatch):
    monkeypatch.setenv("MYOARM_GL", "no-such-backend")
    with pytest.raises(RenderError) as info:
        OffscreenRenderer(8, 8)
    message = str(info.value)
    assert "\n" not in message and "MYOARM_GL" in message and "no-such-backend" in message


@pytest.mark.parametrize("radius_px", [2.0, 14.0, 60.0])
def test_a_cylinder_fills_its_true_outline_at_every_level(radius_px):
    """A cylinder across the view, rendered 4× multisampled with the sides its on-screen
    radius asks for (a tendon's few, a bone's more, a close-up's most), fills the band of its
    true width in its own colour: every pixel more than a pixel inside is lit, every pixel more
    than a pixel outside is background, whatever its turn about its own axis."""
    from myoarm.host.render.geometry import FrameInstances, segment_matrices

    size = 8 * int(radius_px) + 16
    # a narrow view, so that perspective does not widen the polygon's near faces past it
    camera = Camera(target=(0.0, 0.0, 5.0), distance=10.0, elevation=0.0,
                    fov_y=np.radians(2.0))
    # the outline's tangent from the eye: r / √(d² − r²) · (size / 2) / tan(fov / 2) px
    k = radius_px / (0.5 * size / np.tan(0.5 * camera.fov_y))
    r = camera.distance * k / np.sqrt(1.0 + k * k)
    colour = np.array([[0.2, 0.8, 0.3, 1.0]], dtype=np.float32)
    bg = np.asarray(BACKGROUND) * 255
    rows = np.arange(size) + 0.5
    sides = CYLINDER_LEVELS[cylinder_levels(np.array([radius_px]))[0]]
    for turn in (0.0, np.pi / sides):  # a vertex at the outline, then a face's middle
        model = segment_matrices(np.array([[0.0, -5.0, 5.0]]), np.array([[0.0, 5.0, 5.0]]),
                                 r).astype(float)[0]
        c, s = np.cos(turn), np.sin(turn)
        model[:3, :2] = model[:3, :2] @ np.array([[c, -s], [s, c]])  # about the axis
        inst = FrameInstances(model.astype(np.float32)[None], colour,
                              np.zeros((0, 4, 4), np.float32), np.zeros((0, 4), np.float32),
                              np.array([[-r, -5.0, 5 - r], [r, 5.0, 5 + r]]))
        with OffscreenRenderer(size, size, samples=4) as renderer:
            image = renderer.frame(inst, camera).astype(float)
            renderer.scene.set_view(camera, (0, 0, size, size))
            level = renderer.scene.cylinder_levels(model[None])[0]
        assert CYLINDER_LEVELS[level] == sides
        column = image[:, size // 2]  # across the cylinder, at its middle
        off = np.abs(column - bg).max(axis=-1)
        dist = np.abs(rows - 0.5 * size)
        assert (off[dist > radius_px + 1.0] <= 1).all(), (radius_px, turn)
        assert (off[dist < radius_px - 1.0] > 20).all(), (radius_px, turn)
        lit = column[dist < radius_px - 1.0] / 255.0
        k = lit[:, 1] / colour[0, 1]
        np.testing.assert_allclose(lit, k[:, None] * colour[0, :3], atol=0.06)


def test_the_cylinder_level_is_the_fewest_sides_within_the_outline_tolerance():
    gaps = 1.0 - np.cos(np.pi / np.array(CYLINDER_LEVELS, dtype=float))
    radius = np.array([1.0, 2.0, 8.0, 14.0, 27.0, 60.0, 1e4])
    level = cylinder_levels(radius)
    assert (np.diff(level) >= 0).all() and level[-1] == len(CYLINDER_LEVELS) - 1
    for r, k in zip(radius[:-1], level[:-1], strict=True):
        assert r * gaps[k] <= SILHOUETTE_PX
        assert k == 0 or r * gaps[k - 1] > SILHOUETTE_PX
    assert CYLINDER_LEVELS[level[1]] == 8  # a tendon, 4 px across at 1280×720
    assert CYLINDER_LEVELS[level[4]] == 24  # a bone


@pytest.mark.parametrize("freq", SPHERE_LEVELS)
def test_geodesic_spheres_are_closed_unit_meshes_wound_outwards(freq):
    verts, index = geodesic_mesh(freq)
    tri = index.reshape(-1, 3)
    assert tri.shape[0] == 20 * freq ** 2
    p = verts[:, :3].astype(float)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(verts[:, 3:], verts[:, :3])  # the normal is the position
    # closed: every directed edge once, its reverse once (a neighbour wound the same way)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    assert len({tuple(e) for e in edges}) == len(edges)
    assert {tuple(e) for e in edges} == {(b, a) for a, b in edges}
    normal = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    assert ((normal * p[tri].mean(axis=1)).sum(axis=1) > 0).all()  # counter-clockwise outside


def test_the_sphere_level_is_the_coarsest_within_the_outline_tolerance():
    gaps = np.array([sagitta(f) for f in SPHERE_LEVELS])
    assert (np.diff(gaps) < 0).all()
    radius = np.array([2.0, 6.0, 17.0, 20.0, 40.0, 1e4])
    level = sphere_levels(radius)
    assert (np.diff(level) >= 0).all() and level[-1] == len(SPHERE_LEVELS) - 1
    for r, k in zip(radius[:-1], level[:-1], strict=True):
        assert r * gaps[k] <= SILHOUETTE_PX  # within the tolerance …
        assert k == 0 or r * gaps[k - 1] > SILHOUETTE_PX  # … and the next coarser is not
    assert SPHERE_LEVELS[level[2]] == 4  # a 34-px joint at 1280×720: 320 triangles


@pytest.mark.parametrize("radius_px", [5.0, 17.0, 60.0])
def test_a_sphere_fills_its_true_outline_at_every_level(radius_px):
    """A sphere rendered 4× multisampled covers the true circle of its projected radius: every
    pixel more than a pixel inside is lit, every pixel more than a pixel outside is background,
    and the covered area is π r² within the outline tolerance."""
    from myoarm.host.render.geometry import FrameInstances

    size = 4 * int(radius_px) + 16
    # far above the ground: no grid line, no shade in view
    camera = Camera(target=(0.0, 0.0, 5.0), distance=1.0, elevation=0.0)
    # a sphere at the target of radius r m is r / (d tan(fov/2)) · size / 2 px across… solved
    # for the radius in m that gives radius_px (perspective: the outline's tangent cone)
    k = radius_px / (0.5 * size / np.tan(0.5 * camera.fov_y))
    r = k / np.sqrt(1.0 + k * k)
    model = np.diag([r, r, r, 1.0])
    model[2, 3] = 5.0
    model = model.astype(np.float32)[None]
    colour = np.array([[0.9, 0.9, 0.9, 1.0]], dtype=np.float32)
    inst = FrameInstances(np.zeros((0, 4, 4), np.float32), np.zeros((0, 4), np.float32),
                          model, colour, np.array([[-r, -r, 5 - r], [r, r, 5 + r]]))
    with OffscreenRenderer(size, size, samples=4) as renderer:
        image = renderer.frame(inst, camera).astype(float)
        assert SPHERE_LEVELS[renderer.scene.sphere_levels(model)[0]] == \
            SPHERE_LEVELS[sphere_levels(np.array([radius_px]))[0]]
    bg = np.asarray(BACKGROUND) * 255
    away = np.abs(image - bg).max(axis=-1)  # the unlit side still has the ambient light
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    dist = np.hypot(xx - 0.5 * size, yy - 0.5 * size)
    assert (np.abs(image[dist > radius_px + 1.0] - bg) <= 1).all()
    assert (away[dist < radius_px - 1.0] > 20).all()
    lit = (away > 4).sum()
    assert abs(lit - np.pi * radius_px ** 2) <= 2 * np.pi * radius_px * 1.0 + 4


@pytest.mark.parametrize("size", [(1, 1), (3, 2), (7, 5), (320, 240), (1280, 720)])
def test_the_rgb_of_an_rgba_read_back_drops_alpha_only(size):
    from myoarm.host.render.offscreen import rgb_of

    w, h = size
    rgba = np.random.default_rng(w * h).integers(0, 256, (h, w, 4), dtype=np.uint8)
    rgb = rgb_of(bytearray(rgba.tobytes()), w, h)
    assert rgb.shape == (h, w, 3) and rgb.flags.c_contiguous and not rgb.flags.writeable
    np.testing.assert_array_equal(rgb, rgba[..., :3])


def test_a_frame_is_gls_own_rgb_read_back(renderer, arm, thesis):
    """frame() reads RGBA and drops alpha itself: the pixels GL's RGB read-back gives."""
    inst = build_instances(arm, thesis.q[3], thesis.activation[3], np.zeros(len(arm.muscles)))
    image = renderer.frame(inst)
    with renderer.ctx:
        want = renderer.fbo.read(components=3, alignment=1)
    np.testing.assert_array_equal(image, np.frombuffer(want, np.uint8).reshape(image.shape))


def _meeting_ends(models: np.ndarray, tol: float = 1e-5) -> np.ndarray:
    """(n,) bool: cylinders (unit mesh) both of whose unpadded ends (the end less its radius,
    as geometry.segment_matrices pads) lie within `tol` m of another one's end."""
    m = np.asarray(models, dtype=float).reshape(-1, 4, 4)
    axis, centre = m[:, :3, 2], m[:, :3, 3]
    length = np.linalg.norm(axis, axis=1)
    radius = np.linalg.norm(m[:, :3, 0], axis=1)
    unit = axis / np.where(length > 0, length, 1.0)[:, None]
    half = np.maximum(0.5 * length - radius, 0.0)[:, None] * unit
    ends = np.concatenate([centre - half, centre + half])
    d = np.linalg.norm(ends[:, None] - ends[None], axis=-1)
    same = np.arange(2 * len(m)) % len(m)
    d[same[:, None] == same[None, :]] = np.inf
    met = (d <= tol).any(axis=1)
    return met[:len(m)] & met[len(m):]


@pytest.mark.parametrize("arm_name", ["miyabe1997", "servo-arm", "arm26", "koch-v1.1"])
def test_only_a_tendons_inner_segments_go_without_caps(arm_name):
    """The cylinders build_instances draws without caps (FrameInstances.tubes) are exactly the
    segments of a tendon both of whose ends meet another segment's of that tendon, over a
    motion: no bone, no tendon's end (a cap that shows) is among them — not even where another
    muscle's tendon starts at the same point. (A tendon of no length, its belly as long as
    the path, draws nothing either way.)"""
    from myoarm.host.render.geometry import TENDON_SEGMENTS, bone_index

    arm = load_arm(arm_name)
    q = np.linspace(arm.lower, arm.upper, 7)[1:-1]
    nm = len(arm.muscles)
    inst = build_instances(arm, q, np.full(nm, np.nan), np.zeros(nm))
    bones = bone_index(len(arm.links) - 1) + 1
    assert inst.tubes.shape == (inst.cylinders.shape[1],) and not inst.tubes[:bones].any()
    for frame in range(q.shape[0]):
        chains = inst.cylinders[frame, bones:].reshape(-1, TENDON_SEGMENTS, 4, 4)
        met = np.concatenate([_meeting_ends(chain) for chain in chains])
        drawn = np.linalg.norm(chains[..., :3, 2], axis=-1).ravel() > 0
        np.testing.assert_array_equal(inst.tubes[bones:][drawn], met[drawn])
    assert inst.tubes.any()
