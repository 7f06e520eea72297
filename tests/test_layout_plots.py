"""The picture's layout and the strip chart (docs/method.md §7): the HUD, its legend and the strip
chart never put a pixel on the arm — at 1280×720, at the contact sheet's tile size and in a real
window under Xvfb —, the legend lists only the marks that occur, and the chart's traces sit where
their samples say and move with them. Real frames (EGL offscreen, glfw under Xvfb)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_view import display  # noqa: F401 - the Xvfb fixture

from myoarm.host.animation.frame_sources import frames_from_motion
from myoarm.host.config import load_arm, load_environment, load_motion
from myoarm.host.live.demo import SHEET_TILE
from myoarm.host.render.frames import frame_instances
from myoarm.host.render.layout import frame_layout, layout_for
from myoarm.host.render.legend import legend_image, legend_marks
from myoarm.host.render.offscreen import OffscreenRenderer
from myoarm.host.render.scene import BACKGROUND
from myoarm.host.render.strip_chart import (
    ID_COLOUR,
    MUSCLE_COLOURS,
    PANEL_COLOUR,
    SERVO_COLOUR,
    TRACE_STEP_PX,
    PlotState,
    StripHistory,
    chart_layout,
    nice_range,
    panel_rects,
    plot_area,
    smooth_line,
    strip_series,
    thick_line,
    trace_points,
    with_traces,
)

SERVO = load_arm("servo-arm")
BG = np.round(np.asarray(BACKGROUND) * 255).astype(int)


@pytest.fixture(scope="module")
def demo_c():
    """The servo arm on servo-demo in C (M1 and M3 saturate: the legend has a mark), 7 frames,
    with the strip chart's series."""
    frames = frames_from_motion(SERVO, load_environment("C"), load_motion("servo-demo", SERVO),
                                np.linspace(0.5, 3.0, 6), rate=200.0)
    return frames, frame_instances(SERVO, frames)


def _no_arm(inst):
    return dataclasses.replace(inst, cylinders=inst.cylinders[:0],
                               cylinder_colour=inst.cylinder_colour[:0],
                               spheres=inst.spheres[:0], sphere_colour=inst.sphere_colour[:0])


def _inside(mask, px: int = 2):
    """`mask` without its border: pixels whose neighbours `px` away are all in it."""
    out = mask.copy()
    for dy, dx in ((px, 0), (-px, 0), (0, px), (0, -px)):
        out &= np.roll(mask, (dy, dx), axis=(0, 1))
    return out


def _block_fraction(mask, k: int) -> np.ndarray:
    """The fraction of `mask` set in every k × k block (a box filter, valid part)."""
    c = np.pad(np.cumsum(np.cumsum(mask.astype(float), 0), 1), ((1, 0), (1, 0)))
    return (c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]) / (k * k)


def _check_no_overlay_on_the_arm(size, frames, inst, n, plots):
    hud, plot = frames.hud(SERVO, n, "C"), frames.plot(n) if plots else None
    with OffscreenRenderer(*size, samples=4) as full:
        cam = full.camera(inst, hud, plot)
        image = np.asarray(full.frame(inst.frame(n), cam, hud, plot)).astype(int)
        lay = full.scene.layout(size, hud, plot)
    x, y, w, h = lay.scene
    with OffscreenRenderer(w, h, samples=4) as alone:  # the same scene, no HUD, no chart
        scene = np.asarray(alone.frame(inst.frame(n), cam)).astype(int)
        ground = np.asarray(alone.frame(_no_arm(inst.frame(n)), cam)).astype(int)
    arm = np.abs(scene - ground).sum(axis=-1) > 0  # the arm's pixels (and its shade)
    assert arm.mean() > 0.01
    diff = np.abs(image[y:y + h, x:x + w][arm] - scene[arm]).sum(axis=-1)
    # identical but for a few isolated edge samples (the viewport's offset rounds a few
    # coverage tests differently); a line of text or a legend swatch would be hundreds
    assert (diff > 0).mean() < 0.002 and (diff > 90).sum() == 0, (diff > 0).sum()
    # the HUD and its legend are there, beside the arm: text, bars, the legend's swatches
    column = image[:, :lay.hud[2]]
    assert (np.abs(column - BG).sum(axis=-1) > 200).sum() > 200
    if plots:
        px, py, pw, ph = lay.plots
        assert py >= y + h and px >= lay.hud[2]  # below the scene, right of the HUD
        band = image[py:py + ph, px:px + pw]
        assert (np.abs(band - BG).sum(axis=-1) > 30).mean() > 0.3
    return lay


def test_no_hud_legend_or_chart_pixel_falls_on_the_arm_at_1280x720(demo_c):
    frames, inst = demo_c
    assert "saturated" in frames.marks  # the legend has a mark to list
    for n in (1, 4):
        lay = _check_no_overlay_on_the_arm((1280, 720), frames, inst, n, plots=True)
        assert lay.scene[2] > 600 and lay.scene[3] > 400  # the arm keeps most of the frame


@pytest.mark.parametrize("size", [SHEET_TILE, (320, 240)])
def test_no_hud_or_legend_pixel_falls_on_the_arm_in_a_thumbnail(demo_c, size):
    frames, inst = demo_c
    lay = _check_no_overlay_on_the_arm(size, frames, inst, 2, plots=False)
    assert lay.scene[2] >= 0.55 * size[0]


def test_a_1280x720_window_frame_has_no_overlay_on_the_arm(display, monkeypatch, demo_c):  # noqa: F811
    from myoarm.host.animation.animations import build_animation
    from myoarm.host.render.window import Viewer, open_window

    monkeypatch.setenv("DISPLAY", display)
    animation = build_animation(SERVO, load_motion("servo-demo", SERVO),
                                {"C": load_environment("C")}, rate=200.0)
    window = open_window((1280, 720), vsync=False)
    try:
        viewer = Viewer(window, animation, "C", 2.0)
        assert viewer.hud and viewer.plots
        w, h = viewer.screen.size
        viewer.draw()
        image = viewer.screen.read().astype(int)
        hud, plot = animation.hud("C", 2.0), animation.plot("C", 2.0)
        lay = layout_for((w, h), hud, plot)
        x, y, sw, sh = lay.scene
        inst = animation.frame("C", 2.0)
        viewer.hud = viewer.plots = False  # the same camera and the scene alone, offscreen
        with OffscreenRenderer(sw, sh, samples=4) as alone:
            scene = np.asarray(alone.frame(inst, viewer.camera)).astype(int)
            ground = np.asarray(alone.frame(_no_arm(inst), viewer.camera)).astype(int)
        # away from the edges, where the window's and EGL's anti-aliasing may differ, and off
        # the hatched bellies, whose stripes' phase is the framebuffer's
        hatched = scene[..., 0] > scene[..., 1] + 60
        lines = np.abs(ground - BG).sum(axis=-1) > 30  # the grid: its lines rasterise alike
        arm = _inside((np.abs(scene - ground).sum(axis=-1) > 30) & ~hatched & ~lines, 3)
        assert arm.mean() > 0.01
        differs = (np.abs(image[y:y + sh, x:x + sw] - scene).sum(axis=-1) > 30) & arm
        # what differs is thin: seams where primitives meet (the window's depth buffer is not
        # EGL's); a line of text, a bar or a legend swatch over the arm would fill 7×7 blocks
        assert differs.sum() < 0.05 * arm.sum()
        assert _block_fraction(differs, 7).max() < 0.4
        px, py, pw, ph = lay.plots
        assert (np.abs(image[py:py + ph, px:px + pw] - BG).sum(axis=-1) > 30).mean() > 0.3
        # P toggles the chart: its panels in the band, then gone (the scene takes the band)
        panel = np.round(np.asarray(PANEL_COLOUR[:3]) * 255)
        for shown in (True, False):
            viewer.on_key(window.keys.P, window.keys.ACTION_PRESS, window.modifiers)
            assert viewer.plots is shown
            viewer.draw()
            band = viewer.screen.read().astype(int)[py:py + ph, px:px + pw]
            filled = (np.abs(band - panel).sum(axis=-1) < 8).mean()
            assert filled > 0.3 if shown else filled < 0.02, (shown, filled)
    finally:
        window.destroy()


def test_the_layout_keeps_the_scene_beside_and_above_the_overlays():
    lay = frame_layout((1280, 720), 300, plots=True)
    assert lay.hud == (0, 0, 300, 720) and lay.scene == (300, 0, 980, 720 - 245)
    assert lay.plots == (300, 475, 980, 245)
    assert frame_layout((1280, 720)).scene == (0, 0, 1280, 720)
    assert frame_layout((200, 150), 190, plots=True).scene[2] >= 32  # never squeezed away
    assert frame_layout((320, 100), None, plots=True).plots is None  # too low for a chart


def test_the_legend_lists_only_the_marks_that_occur():
    act = np.array([[0.2, 1.0], [0.3, 0.5]])
    assert legend_marks(act, np.zeros((2, 2), int)) == ()
    assert legend_marks(act, np.array([[0, 1], [0, 0]])) == ("saturated",)
    assert legend_marks(np.array([np.nan, 0.2]), np.array([8, 0])) == ("slack", "grey")
    rows = {marks: legend_image(12, marks).shape[0] for marks in ((), ("saturated",), None)}
    assert rows[()] < rows[("saturated",)] < rows[None]  # one line per listed mark
    assert legend_image(12, None, 120).shape[1] <= 122  # wrapped to the HUD's column


# ---------------------------------------------------------------- the strip chart


def test_nice_ranges_and_trace_points_at_known_values():
    assert [nice_range(p) for p in (0.46, 2.29, 5.0, 0.0, float("nan"))] == \
        [0.5, 2.5, 5.0, 1.0, 1.0]
    area = (100.0, 50.0, 200.0, 100.0)  # x0, y0, w, h
    pts = trace_points([0.0, 2.5, 5.0, 6.0], [0.0, 0.5, 1.0, np.nan], 5.0, 5.0, area, 0.0, 1.0)
    np.testing.assert_allclose(pts[:3], [[100, 150], [200, 100], [300, 50]])
    assert pts.shape == (3, 2)  # the sample after `now` is not shown
    gap = trace_points([0, 1, 2], [0.2, np.nan, 0.2], 2.0, 2.0, area, 0.0, 1.0)
    assert thick_line(gap, 2.0, (1, 1, 1, 1)).shape[0] == 0  # a NaN breaks the line
    line = thick_line(np.array([[0.0, 10.0], [10.0, 10.0]]), 4.0, (1, 0, 0, 1))
    assert line.shape == (6, 6) and set(line[:, 1]) == {8.0, 12.0}  # 4 px thick, centred


@pytest.mark.parametrize("now", [0.0, 0.01, 2.0, 6.0, 40.0])
def test_all_traces_at_once_are_each_trace_drawn_alone(now):
    """with_traces builds every trace in one numpy pass: the same triangles, in the same
    order, as trace_points and smooth_line trace by trace (NaN breaks, servo torques, more
    samples than pixels, a window before or after the samples)."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 6.0, 1500)
    act = np.where(rng.random((t.size, 3)) < 0.05, np.nan, rng.random((t.size, 3)))
    servo = np.where(rng.random((t.size, 2)) < 0.1, np.nan, rng.normal(size=(t.size, 2)))
    series = strip_series(t, act, rng.normal(size=(t.size, 2)), servo, ["a", "b", "c"],
                          ["J1", "J2"])
    rect, fs = (300, 470, 960, 240), 14
    plot = PlotState(series, now)
    chart = chart_layout(plot, rect, fs, traces=False)
    assert chart.traces.shape == (0, 8)
    width, n_pts = max(2.0, fs / 6.0), int(chart.areas[0][2] // TRACE_STEP_PX)
    want = [smooth_line(trace_points(t, act[:, k], now, 5.0, chart.areas[0], 0.0, 1.0, n_pts),
                        width, (*MUSCLE_COLOURS[k], 1.0)) for k in range(3)]
    for j, area in enumerate(chart.areas[1:]):
        r = series.torque_range[j]
        for values, rgb in ((servo, SERVO_COLOUR), (series.torque, ID_COLOUR)):
            want.append(smooth_line(trace_points(t, values[:, j], now, 5.0, area, -r, r, n_pts),
                                    width, (*rgb, 1.0)))
    got = with_traces(chart, plot, fs).traces
    assert np.array_equal(got, np.concatenate(want))
    assert np.array_equal(chart_layout(plot, rect, fs).traces, got)
    assert (got.shape[0] > 0) == (0.0 < now < 40.0)


def test_the_history_keeps_the_newest_samples_once_each():
    h = StripHistory(["M0"], ["J1"], capacity=4)
    for k in range(6):
        h.push(0.1 * k, [0.1 * k], [k - 3.0])
        h.push(0.1 * k, [9.9], [99.0])  # the same sample drawn again: once only
    s = h.series()
    np.testing.assert_allclose(s.t, [0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(s.activation[:, 0], [0.2, 0.3, 0.4, 0.5])
    assert s.servo_torque is None and s.torque_range == (3.0,)  # the largest |τ| so far


def _pulse_series(t0: float = 2.0):
    t = np.arange(0.0, 6.0 + 1e-9, 0.005)
    act = np.full((t.size, 2), 0.05)
    act[np.abs(t - t0) <= 0.05, 0] = 0.95  # M0: one pulse at t0
    tau = np.full((t.size, 1), 0.5)
    return strip_series(t, act, tau, None, ("M0", "M1"), ("J1",))


def _pulse_column(image, area, rgb) -> float:
    """The mean column of the pixels of colour `rgb` in the top quarter of `area`."""
    x0, y0, w, h = (int(round(v)) for v in area)
    top = image[y0:y0 + h // 4, x0:x0 + w].astype(int)
    hit = np.abs(top - np.round(np.asarray(rgb) * 255)).sum(axis=-1) < 40
    cols = np.nonzero(hit.any(axis=0))[0]
    assert cols.size, "no trace pixel in the top quarter"
    return x0 + cols.mean()


def test_the_strip_chart_traces_move_with_the_samples(renderer):
    series = _pulse_series(2.0)
    size = (renderer.width, renderer.height)
    lay = renderer.scene.layout(size, None, PlotState(series, 3.0))
    fs = max(10, min(16, int(round(lay.plots[3] / 14))))
    panel, joint = panel_rects(lay.plots, 1)
    labels = chart_layout(PlotState(series, 3.0), lay.plots, fs).labels

    def area_of(p):  # below the panel's title, whose keys may wrap onto more lines
        rows = {y for (x, y), _ in labels if p[0] <= x < p[0] + p[2]}
        return plot_area(p, (fs + 4) * len(rows))

    area = area_of(panel)
    from test_render import rest_pose

    from myoarm.host.render.geometry import build_instances

    arm = load_arm("miyabe1997")
    inst = build_instances(arm, rest_pose(arm), np.full(4, 0.07), np.zeros(4))
    seen, images = [], []
    for now in (3.0, 4.0, 5.5):
        images.append(image := np.asarray(renderer.frame(inst, plots=PlotState(series, now))))
        seen.append(_pulse_column(image, area, MUSCLE_COLOURS[0]))
        want = area[0] + (2.0 - (now - 5.0)) / 5.0 * area[2]  # where t = 2 s is at `now`
        assert abs(seen[-1] - want) <= 2.0, (now, seen[-1], want)
    step = area[2] / 5.0  # one second of the chart's width
    assert seen[0] - seen[1] == pytest.approx(step, abs=2.0)
    assert seen[1] - seen[2] == pytest.approx(1.5 * step, abs=2.0)
    # the ID torque, constant 0.5 N·m on a ±0.5 N·m panel, runs along the top of its area
    # from the series' start (t = 0: 0.4 of the width in at now = 3, the left edge at 5.5) to
    # the right edge
    assert series.torque_range == (0.5,)
    x0, y0, w, h = (int(round(v)) for v in area_of(joint))
    for image, start in ((images[0], 0.4 * w), (images[2], 0.0)):
        white = (np.abs(image[y0 - 2:y0 + 3, x0:x0 + w].astype(int)
                        - np.round(np.asarray(ID_COLOUR) * 255)).sum(axis=-1) < 40).any(axis=0)
        cols = np.nonzero(white)[0]
        assert cols.size and abs(cols[0] - start) <= 3 and cols[-1] >= w - 3, (start, cols)
