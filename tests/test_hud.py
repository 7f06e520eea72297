"""The HUD and the replay ghost: activation bars, text, --no-hud, and `myoarm view --log`
showing (and G hiding) the commanded-pose ghost in a real window (Xvfb).

Offscreen tests skip only where no OpenGL context can be created and CI is unset; the window
tests share test_view's Xvfb rules (skip without Xvfb only when CI is unset).
"""

from __future__ import annotations

import numpy as np
import pytest
from builders import cycle_record, write_log
from PIL import Image
from test_render import H, W, rest_pose
from test_view import _env, display, view  # noqa: F401 - the Xvfb fixture

from myoarm.host.animation.frame_sources import frames_from_log
from myoarm.host.cli.main import main
from myoarm.host.config import load_environment
from myoarm.host.dynamics.kinematics import joint_positions
from myoarm.host.recording.log import read_log
from myoarm.host.render import hud as hudmod
from myoarm.host.render.frames import GHOST_OFFSET
from myoarm.host.render.geometry import build_instances
from myoarm.host.render.hud import HudState
from myoarm.host.render.layout import layout_for, scene_pixels
from myoarm.host.render.scene import BACKGROUND, Camera

BG = np.round(np.array(BACKGROUND) * 255)
GW, GH = 640, 360  # the ghost tests' window: room for the arm beside the HUD, above the chart
GHOST_DQ = np.radians(30.0)


def state(arm, activation=(1.0, 0.0, np.nan, 0.5)):
    return HudState(t=0.25, source="computed", env="B",
                    muscle_names=tuple(m.name for m in arm.muscles),
                    activation=np.array(activation), joint_names=tuple(arm.joint_names),
                    torque=np.array([1.5, -0.25]))


def inside(rect):
    """The centre pixel (row, col) of a bar's inside and a pixel on its outline."""
    x0, y0, x1, y1 = rect
    return int((y0 + y1) / 2), int((x0 + x1) / 2)


# ---------------------------------------------------------------- offscreen (EGL)

def test_bars_are_red_when_active_outline_only_when_not(renderer, arm):
    inst = build_instances(arm, rest_pose(arm), np.full(4, 0.07), np.zeros(4))
    s = state(arm)
    image = renderer.frame(inst, hud=s)
    plain = renderer.frame(inst)
    lay = hudmod.layout(s, (W, H))
    assert lay.bars.shape == (4, 4)
    for k, rect in enumerate(lay.bars):
        row, col = inside(rect)
        x0, y0 = int(rect[0]), int(rect[1])
        np.testing.assert_allclose(plain[row, col], BG, atol=2)  # nothing else there
        r, g, b = image[row, col].astype(int)
        outline = image[int((rect[1] + rect[3]) / 2), x0].astype(int)
        assert outline.min() > 180, (k, outline)  # the light outline
        if k == 0:  # a = 1: filled red
            assert r > 200 and g < 40 and b < 40, (k, r, g, b)
        elif k in (1, 2):  # a = 0 and no state: dark inside, outline only
            assert max(r, g, b) < 60, (k, r, g, b)
        else:  # a = 0.5: the left half pink, the right half dark
            left = image[row, x0 + 3].astype(int)
            assert left[0] > 200 and 100 < left[1] < 160, left
            assert image[row, int(rect[2]) - 3].max() < 60
        assert y0 >= hudmod.MARGIN
    # text pixels in the top-left corner (the time line), none without the HUD
    top = slice(hudmod.MARGIN, hudmod.MARGIN + lay.line)
    left = slice(hudmod.MARGIN, hudmod.MARGIN + 120)
    assert (image[top, left].min(axis=-1) > 180).sum() > 30
    assert np.abs(plain[top, left].astype(int) - BG).max() <= 2
    assert np.array_equal(renderer.frame(inst), plain)  # the HUD leaves no state behind


def test_text_texture_is_uploaded_only_when_the_text_changes(renderer, arm):
    inst = build_instances(arm, rest_pose(arm), np.full(4, 0.07), np.zeros(4))
    renderer.frame(inst, hud=state(arm))
    hud = renderer.scene._hud
    key = hud._key
    renderer.frame(inst, hud=state(arm))
    assert hud._key is key
    renderer.frame(inst, hud=state(arm, (0.0, 0.0, 0.0, 0.0)))
    assert hud._key is not key


@pytest.mark.parametrize("samples", [0, 4])
def test_the_hud_kept_with_the_ground_shows_each_frames_values(arm, samples):
    """Offscreen, the bars' frames, the names and the legend live in the ground image and the
    values are drawn over it each frame: a frame after another with other values is the frame
    a fresh renderer draws (no stale value, time or fill), with the ground kept; and the HUD
    in two parts is the one composed image (all lines, text_image) over the bars."""
    from myoarm.host.render.offscreen import OffscreenRenderer

    inst = build_instances(arm, rest_pose(arm), np.full(4, 0.07), np.zeros(4))
    first = state(arm)
    second = HudState(t=1.75, source="computed", env="B", muscle_names=first.muscle_names,
                      activation=np.array([0.2, 0.9, 0.0, np.nan]),
                      joint_names=first.joint_names, torque=np.array([-0.5, 2.25]))
    with OffscreenRenderer(W, H, samples=samples) as kept, \
            OffscreenRenderer(W, H, samples=samples) as fresh:
        kept.frame(inst, hud=first)
        ground = kept._msaa._base[1]
        image = kept.frame(inst, hud=second)
        assert kept._msaa._base[1] is ground  # the same names: the ground not redrawn
        np.testing.assert_array_equal(image, fresh.frame(inst, hud=second))
        assert not np.array_equal(image, kept.frame(inst, hud=first))
    # the two parts against the one image: the lines' pixels the same
    lay = hudmod.layout(second, (W, H))
    whole = hudmod.text_image(lay)
    lasting = hudmod.text_image(lay, [k for k in range(len(lay.text)) if k not in lay.changing])
    changing = hudmod.text_image(lay, lay.changing, legend=False)
    assert lay.changing and np.array_equal(np.maximum(lasting, changing), whole)
    assert not (lasting[..., 3].astype(bool) & changing[..., 3].astype(bool)).any()


def test_layout_shows_a_dash_for_no_state_and_the_torques(arm):
    lay = hudmod.layout(state(arm), (W, H))
    texts = [t for _, t in lay.text]
    # in a narrow image the first line is split to keep the column narrow
    assert texts[:2] == ["t = 0.250 s", "computed   env B"]
    wide = hudmod.layout(state(arm), (1280, 720))
    assert wide.text[0][1] == "t = 0.250 s   computed   env B"
    assert "—" in texts and "1.00" in texts and "0.50" in texts
    assert any(t.startswith("τ J1") and "+1.50 N·m" in t for t in texts)
    assert hudmod.text_image(lay).shape == (lay.size[1], lay.size[0], 4)


def test_render_cli_hud_and_no_hud(tmp_path):
    out, bare = tmp_path / "hud", tmp_path / "bare"
    size = f"{W}x{H}"
    assert main(["render", "--out", str(out), "--size", size, "--times", "0.6:0.6:0.1"]) == 0
    assert main(["render", "--out", str(bare), "--size", size, "--times", "0.6:0.6:0.1",
                 "--no-hud"]) == 0
    a = np.asarray(Image.open(out / "frame_0600.png").convert("RGB"))
    b = np.asarray(Image.open(bare / "frame_0600.png").convert("RGB"))
    corner = (slice(hudmod.MARGIN, hudmod.MARGIN + 60), slice(hudmod.MARGIN, hudmod.MARGIN + 80))
    assert (a[corner].min(axis=-1) > 180).sum() > 50  # text and bar outlines
    assert np.abs(b[corner].astype(int) - BG).max() <= 2  # nothing but background


# ---------------------------------------------------------------- the window (Xvfb)

def write_pose_log(path, arm, q, cmd_q, rate=100.0, duration=1.0):
    """A log holding one measured pose q and a commanded pose cmd_q for `duration` s."""
    t = np.arange(int(duration * rate) + 1) / rate
    write_log(path, {"joints": list(arm.joint_names), "rate_hz": rate},
              (cycle_record(tk, k, q, cmd_q=cmd_q) for k, tk in enumerate(t)))


@pytest.fixture(scope="module")
def pose_log(tmp_path_factory, arm):
    q = np.array([0.0, np.radians(60.0)])
    cmd = q + [GHOST_DQ, GHOST_DQ]
    path = tmp_path_factory.mktemp("log") / "pose.jsonl"
    write_pose_log(path, arm, q, cmd)
    return path, q, cmd


def window_layout(arm, pose_log):
    """The layout of the window's frame at 0.5 s of the pose log in B (HUD and strip chart)."""
    from myoarm.host.animation.animations import build_log_animation

    animation = build_log_animation(arm, read_log(pose_log[0]), {"B": load_environment("B")})
    return layout_for((GW, GH), animation.hud("B", 0.5), animation.plot("B", 0.5))


def ghost_point(arm, q, cmd, lay):
    """The ghost's midpoint (column, row) in a frame laid out as `lay`: the commanded distal
    link's midpoint, where the measured arm is not."""
    inst = build_instances(arm, q, np.full(4, 0.07), np.zeros(4))
    cam = Camera.fit(inst.bounds, lay.scene_aspect)
    pg = joint_positions(arm, cmd)
    uv = scene_pixels(cam, [GHOST_OFFSET, *(0.5 * (pg[-2] + pg[-1]))], lay)
    pm = joint_positions(arm, q)
    seg = scene_pixels(cam, np.c_[np.zeros(len(pm)), pm], lay)
    samples = np.concatenate([np.linspace(seg[i], seg[i + 1], 50) for i in range(len(pm) - 1)])
    assert np.min(np.linalg.norm(samples - uv, axis=-1)) > 25  # the measured arm is elsewhere
    return uv


def is_ghost(rgb):
    """Faint bone: warmer than the background, far darker than a lit bone."""
    rgb = np.asarray(rgb, dtype=int)
    return rgb[0] - BG[0] > 12 and rgb[0] > rgb[2] and rgb[0] < 150


def test_view_log_screenshot_shows_the_ghost(display, tmp_path, arm, pose_log):  # noqa: F811
    path, q, cmd = pose_log
    uv = ghost_point(arm, q, cmd, window_layout(arm, pose_log))
    shot = tmp_path / "ghost.png"
    done = view("--log", path, "--env", "B", "--screenshot", shot, "--size", f"{GW}x{GH}",
                "--time", 0.5, env=_env(DISPLAY=display))
    assert done.returncode == 0, done.stderr
    image = np.asarray(Image.open(shot).convert("RGB"))
    col, row = (int(round(float(v))) for v in uv)
    assert is_ghost(image[row, col]), image[row, col]
    # the HUD says replay: text pixels in the corner
    assert (image[8:22, 8:120].min(axis=-1) > 180).sum() > 30


def test_g_toggles_the_ghost_in_the_window(display, monkeypatch, arm, pose_log):  # noqa: F811
    from myoarm.host.animation.animations import build_log_animation
    from myoarm.host.render.window import Viewer, open_window

    path, q, cmd = pose_log
    uv = ghost_point(arm, q, cmd, window_layout(arm, pose_log))
    col, row = (int(round(float(v))) for v in uv)
    monkeypatch.setenv("DISPLAY", display)
    log = read_log(path)
    animation = build_log_animation(arm, log, {"B": load_environment("B")})
    assert animation.states["B"].source == "replay"
    window = open_window((GW, GH), vsync=False)
    try:
        viewer = Viewer(window, animation, "B", 0.5)
        assert viewer.ghost
        viewer.draw()
        assert is_ghost(viewer.screen.read()[row, col])
        viewer.on_key(window.keys.G, window.keys.ACTION_PRESS, window.modifiers)
        assert not viewer.ghost
        viewer.draw()
        np.testing.assert_allclose(viewer.screen.read()[row, col], BG, atol=3)
    finally:
        window.destroy()


def test_frames_from_log_carry_the_estimated_torques(arm, pose_log):
    path, q, _ = pose_log
    frames = frames_from_log(arm, load_environment("B"), read_log(path), [0.2, 0.5])
    assert frames.torque.shape == (2, 2) and np.isfinite(frames.torque).all()
    assert frames.hud(arm, 1, "B").source == "replay"
