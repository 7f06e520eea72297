"""Multisampled offscreen frames (host.render.msaa): the arm drawn multisampled in its own box
and composited over the ground gives the picture of the whole frame drawn multisampled."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from myoarm.host.config import DEFAULT_MOTION, load_environment, load_motion
from myoarm.host.dynamics.motion import cosine_motion, sample_times
from myoarm.host.muscles.estimator import estimate
from myoarm.host.render.geometry import build_instances
from myoarm.host.render.hud import HudState
from myoarm.host.render.msaa import QUANTUM, grid_depth_box, screen_box, target_window
from myoarm.host.render.offscreen import OffscreenRenderer
from myoarm.host.render.scene import BACKGROUND, Camera
from myoarm.host.render.strip_chart import PlotState, strip_series

SIZE = (640, 360)


@pytest.fixture(scope="module")
def poses(arm):
    motion = load_motion(DEFAULT_MOTION, arm)
    t = sample_times(motion.duration, 4.0)
    q, qd, qdd = cosine_motion(motion, t)
    s = estimate(arm, load_environment("C"), t, q, qd, qdd)
    return build_instances(arm, s.q, s.fiber_length, s.activation)


def _hud(arm) -> HudState:
    return HudState(t=1.0, source="computed", env="C",
                    muscle_names=tuple(m.name for m in arm.muscles),
                    activation=np.linspace(0.0, 1.0, len(arm.muscles)),
                    joint_names=tuple(arm.joint_names), torque=np.zeros(len(arm.joint_names)))


def _whole_frame_multisampled(renderer: OffscreenRenderer, inst, cam, hud,
                              plots=None) -> np.ndarray:
    """The reference: every pass of Scene.render into one 4× target of the image's size."""
    ctx, (w, h) = renderer.ctx, SIZE
    with ctx:
        ms = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4, samples=4)],
                             depth_attachment=ctx.depth_renderbuffer((w, h), samples=4))
        out = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4)])
        renderer.scene.render(ms, inst, cam, hud, flip_y=True, plots=plots)
        ctx.copy_framebuffer(out, ms)
        raw = out.read(components=3, alignment=1)
    return np.frombuffer(raw, np.uint8).reshape(h, w, 3)


def test_the_arm_in_its_box_gives_the_whole_frame_multisampled(arm, poses):
    hud = _hud(arm)
    with OffscreenRenderer(*SIZE, samples=4) as renderer:
        lay = renderer.scene.layout(SIZE, hud)
        assert lay.scene[0] > 0  # the scene beside the HUD: its box is offset twice
        fit = renderer.camera(poses, hud)
        turned = dataclasses.replace(fit, azimuth=0.5, elevation=0.3)  # a new ground
        for n, cam in ((0, fit), (len(poses.spheres) // 2, fit), (len(poses.spheres) - 1, turned)):
            inst = poses.frame(n)
            image = renderer.frame(inst, cam, hud).astype(int)
            want = _whole_frame_multisampled(renderer, inst, cam, hud).astype(int)
            arm_px = (np.abs(want - np.round(np.asarray(BACKGROUND) * 255)).sum(-1) > 60)
            assert arm_px.mean() > 0.02  # the arm and the HUD are there to compare
            diff = np.abs(image - want).sum(axis=-1)
            # the same picture but for ~170 pixels: where a grid line crosses the arm below
            # the ground its edge blends with the ground instead, and a bar's fill ends on a
            # whole pixel (the HUD is drawn single-sampled); the arm drawn one pixel off its
            # box differs in ~2000, along the whole outline
            assert (diff > 30).mean() < 2e-3, ((diff > 30).sum(), n)
            assert diff.mean() < 0.5, (diff.mean(), n)


def test_the_strip_chart_kept_with_the_ground_follows_its_series(arm, poses):
    """The chart's panels and labels live in the ground image: a new range (new labels) must
    replace them, and the traces move every frame."""
    hud = _hud(arm)
    t = np.linspace(0.0, 4.0, 401)
    act = 0.5 + 0.4 * np.sin(np.c_[t, t + 1, t + 2, t + 3][:, :len(arm.muscles)])
    dof = len(arm.joint_names)
    with OffscreenRenderer(*SIZE, samples=4) as renderer:
        cam = renderer.camera(poses, hud, PlotState(strip_series(
            t, act, np.zeros((t.size, dof)), None, [m.name for m in arm.muscles],
            arm.joint_names), 2.0))
        for now, peak in ((2.0, 0.4), (3.0, 0.4), (3.5, 3.0)):
            series = strip_series(t, act, peak * np.sin(np.c_[[t] * dof].T), None,
                                  [m.name for m in arm.muscles], arm.joint_names)
            plot = PlotState(series, now)
            inst = poses.frame(1)
            image = renderer.frame(inst, cam, hud, plot).astype(int)
            want = _whole_frame_multisampled(renderer, inst, cam, hud, plot).astype(int)
            px, py, pw, ph = renderer.scene.layout(SIZE, hud, plot).plots
            band = np.abs(image - want)[py:py + ph, px:px + pw].sum(axis=-1)
            # the traces' smooth edges against 4× coverage: a few levels; stale labels, panels
            # or traces would differ by hundreds over whole glyphs and lines
            assert (band > 90).mean() < 2e-3, ((band > 90).sum(), now)
            assert band.mean() < 1.5, (band.mean(), now)


def test_the_box_holds_every_primitive_and_the_window_stays_in_the_viewport(poses):
    size = (500, 300)
    cam = Camera.fit(poses.bounds, size[0] / size[1])
    view_proj = cam.view_proj(size[0] / size[1])
    inst = poses.frame(3)
    box = screen_box(inst, view_proj, size)
    assert box is not None
    x0, y0, x1, y1 = box
    centres = np.concatenate([inst.cylinders[:, :3, 3], inst.spheres[:, :3, 3]])
    clip = centres @ view_proj[:, :3].T + view_proj[:, 3]
    px = (clip[:, :2] / clip[:, 3:] + 1.0) * 0.5 * np.array(size)
    assert (px[:, 0] >= x0).all() and (px[:, 0] <= x1).all()
    assert (px[:, 1] >= y0).all() and (px[:, 1] <= y1).all()
    assert (x1 - x0) * (y1 - y0) < 0.8 * size[0] * size[1]  # not the whole viewport
    for box in [(10, 20, 75, 90), (450, 250, 500, 300), (0, 0, 500, 300)]:
        wx, wy, ww, wh = target_window(box, size)
        assert 0 <= wx <= box[0] and 0 <= wy <= box[1]
        assert wx + ww >= box[2] and wy + wh >= box[3]
        assert wx + ww <= size[0] and wy + wh <= size[1]
        assert ww % QUANTUM == 0 or ww == size[0]
        assert wh % QUANTUM == 0 or wh == size[1]


def test_single_sampled_frames_over_the_kept_ground_are_scene_renders(arm, poses):
    """Without MSAA the ground (with its depth) is copied and the arm drawn on top: exactly
    Scene.render's frame, the grid still in front of the arm below the ground."""
    hud = _hud(arm)
    t = np.linspace(0.0, 4.0, 401)
    series = strip_series(t, np.full((t.size, len(arm.muscles)), 0.3),
                          np.sin(np.c_[[t] * len(arm.joint_names)].T), None,
                          [m.name for m in arm.muscles], arm.joint_names)
    with OffscreenRenderer(*SIZE) as renderer:
        ctx, (w, h) = renderer.ctx, SIZE
        for n, now in ((0, 2.0), (len(poses.spheres) - 1, 3.0)):
            inst, plot = poses.frame(n), PlotState(series, now)
            cam = renderer.camera(poses, hud, plot)
            image = renderer.frame(inst, cam, hud, plot)
            with ctx:
                fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((w, h), 4)],
                                      depth_attachment=ctx.depth_renderbuffer((w, h)))
                renderer.scene.render(fbo, inst, cam, hud, flip_y=True, plots=plot)
                want = np.frombuffer(fbo.read(components=3, alignment=1), np.uint8)
            np.testing.assert_array_equal(image, want.reshape(h, w, 3))


def test_the_grid_hides_the_arm_only_where_it_reaches_below_the_ground(poses):
    """The grid's depth goes into the arm's target only round the parts below the ground when
    the camera is above it (the arm's base here), nowhere when the whole arm is above it, and
    everywhere from below."""
    size = (500, 300)
    cam = Camera.fit(poses.bounds, size[0] / size[1])
    view_proj = cam.view_proj(size[0] / size[1])
    inst = poses.frame(3)
    whole = screen_box(inst, view_proj, size)
    dips = grid_depth_box(inst, cam, view_proj, size)
    assert dips is not None and whole is not None
    # every point of the primitives below the ground (their boxes' lower corners) is in it
    below = np.concatenate([inst.cylinders[:, :3, 3], inst.spheres[:, :3, 3]])
    radius = np.concatenate([np.linalg.norm(inst.cylinders[:, :3, 0], axis=1),
                             np.linalg.norm(inst.spheres[:, :3, :3], axis=1).max(axis=1)])
    low = below[below[:, 2] - radius < 0.0]
    assert low.shape[0] > 0  # the base dips below the ground
    clip = low @ view_proj[:, :3].T + view_proj[:, 3]
    px = (clip[:, :2] / clip[:, 3:] + 1.0) * 0.5 * np.array(size)
    assert (px[:, 0] >= dips[0]).all() and (px[:, 0] <= dips[2]).all()
    assert (px[:, 1] >= dips[1]).all() and (px[:, 1] <= dips[3]).all()
    area = (dips[2] - dips[0]) * (dips[3] - dips[1])
    assert area < 0.5 * (whole[2] - whole[0]) * (whole[3] - whole[1])
    lifted = dataclasses.replace(inst, cylinders=inst.cylinders + _up(0.5),
                                 spheres=inst.spheres + _up(0.5))
    assert grid_depth_box(lifted, cam, view_proj, size) is None
    under = dataclasses.replace(cam, elevation=-0.5)
    assert under.eye[2] < 0.0
    assert grid_depth_box(lifted, under, under.view_proj(size[0] / size[1]), size) == \
        (0, 0, *size)


def _up(dz: float) -> np.ndarray:
    """What added to model matrices moves them up by dz."""
    m = np.zeros((4, 4), np.float32)
    m[2, 3] = dz
    return m
