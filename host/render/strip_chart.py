"""The strip chart: the last few seconds of each muscle's activation and, per joint, the
inverse-dynamics torque with the servo-current torque when the source has it, scrolling with the
samples — as the thesis's figures 5.6–5.13 plot them, live, in the same GL pass as the arm.

One panel for the activations (0 … 1) and one per joint (± a round number of N·m that holds the
whole series, so the scale does not jump), side by side in the band the layout gives it
(host.render.layout). Traces are thick lines built as triangles in numpy (GL core profiles draw
1-px lines only) in pixel coordinates, row 0 at the top, with their own anti-aliased edges (no
multisampling needed: smooth_line); one draw call for the panels, one for the traces; the labels
are one text texture, uploaded when they change.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

DEFAULT_SPAN_S = 5.0  # s of history shown
MUSCLE_COLOURS = ((1.00, 0.55, 0.15), (0.30, 0.70, 1.00), (0.45, 0.90, 0.35),
                  (0.95, 0.40, 0.85), (1.00, 0.90, 0.30), (0.40, 0.95, 0.90))
ID_COLOUR = (0.95, 0.95, 0.95)  # inverse-dynamics torque
SERVO_COLOUR = (1.00, 0.60, 0.20)  # torque from the servo's current
PANEL_COLOUR = (0.17, 0.18, 0.22, 1.0)
FRAME_COLOUR = (0.45, 0.47, 0.52, 1.0)
ZERO_COLOUR = (0.32, 0.34, 0.38, 1.0)
GAP = 6  # px between and around the panels
# px between a trace's points at most, when it has more samples than that (a line 3 px wide or
# more, with smooth edges, drawn through every pixel looks the same, at twice the triangles)
TRACE_STEP_PX = 2
NICE_STEPS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)  # a panel's ± range, × 10^k


@dataclass(frozen=True)
class StripSeries:
    """Samples to plot: t (N,) s increasing, activation (N, m), torque (N, dof) N·m the
    inverse-dynamics torque, servo_torque (N, dof) or None; NaN breaks a trace. torque_range
    (dof,) N·m: each joint panel's half-height."""

    t: np.ndarray
    activation: np.ndarray
    torque: np.ndarray
    servo_torque: np.ndarray | None
    muscle_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    torque_range: tuple[float, ...]


@dataclass(frozen=True)
class PlotState:
    """What one frame's strip chart shows: `series` up to `now` (s), `span_s` of it."""

    series: StripSeries
    now: float
    span_s: float = DEFAULT_SPAN_S


def nice_range(peak: float) -> float:
    """The smallest NICE_STEPS × 10^k at or above `peak` (N·m); 1 for no finite peak."""
    if not (math.isfinite(peak) and peak > 0.0):
        return 1.0
    k = math.floor(math.log10(peak))
    for step in NICE_STEPS:
        if step * 10.0 ** k >= peak * (1 - 1e-12):
            return step * 10.0 ** k
    return 10.0 ** (k + 1)


def strip_series(t, activation, torque, servo_torque, muscle_names, joint_names,
                 torque_range=None) -> StripSeries:
    """A StripSeries; the torque panels' ranges from the series' largest |τ| unless given."""
    t = np.asarray(t, dtype=float)
    torque = np.asarray(torque, dtype=float).reshape(t.size, -1)
    servo = None if servo_torque is None else np.asarray(servo_torque, float).reshape(torque.shape)
    if torque_range is None:  # the ID torque's peak; the servo's spikes may leave the panel
        with np.errstate(invalid="ignore"):
            peak = np.nanmax(np.abs(torque), axis=0, initial=0.0) if torque.size else \
                np.zeros(torque.shape[1])
        torque_range = tuple(nice_range(float(p)) for p in peak)
    return StripSeries(t, np.asarray(activation, float).reshape(t.size, -1), torque, servo,
                       tuple(muscle_names), tuple(joint_names), tuple(torque_range))


class StripHistory:
    """The live view's recent samples (a ring of `capacity`), as a StripSeries on demand; the
    torque ranges only grow, so a trace never leaves its panel and the scale never jumps back."""

    def __init__(self, muscle_names, joint_names, capacity: int = 4096) -> None:
        self.muscle_names, self.joint_names = tuple(muscle_names), tuple(joint_names)
        m, dof = len(self.muscle_names), len(self.joint_names)
        self._t = np.full(capacity, np.nan)
        self._a = np.full((capacity, m), np.nan)
        self._tau = np.full((capacity, dof), np.nan)
        self._servo = np.full((capacity, dof), np.nan)
        self._n = 0
        self._peak = np.zeros(dof)
        self.has_servo = False

    def push(self, t: float, activation, torque, servo_torque=None) -> None:
        if self._n and not t > self._t[(self._n - 1) % self._t.size]:
            return  # the same sample again (a redraw): once only
        k = self._n % self._t.size
        self._t[k] = t
        self._a[k] = activation
        self._tau[k] = torque
        self._servo[k] = np.nan if servo_torque is None else servo_torque
        if servo_torque is not None and np.isfinite(servo_torque).any():
            self.has_servo = True
        self._peak = np.fmax(self._peak, np.abs(self._tau[k]))
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, self._t.size)

    def series(self) -> StripSeries:
        n, cap = len(self), self._t.size
        order = np.arange(self._n - n, self._n) % cap
        return StripSeries(self._t[order], self._a[order], self._tau[order],
                           self._servo[order] if self.has_servo else None,
                           self.muscle_names, self.joint_names,
                           tuple(nice_range(float(p)) for p in self._peak))


def panel_rects(rect, dof: int) -> list[tuple[int, int, int, int]]:
    """The activation panel and one per joint, side by side inside `rect` (x, y, w, h)."""
    x, y, w, h = rect
    n = 1 + dof
    width = (w - GAP * (n + 1)) / n
    return [(int(round(x + GAP + k * (width + GAP))), y + GAP, int(width), h - 2 * GAP)
            for k in range(n)]


def plot_area(panel, line: int) -> tuple[float, float, float, float]:
    """The traces' area inside a panel: below its title line."""
    x, y, w, h = panel
    return (x + 4.0, y + line + 6.0, w - 8.0, h - line - 10.0)


def trace_points(t, values, now: float, span_s: float, area, lo: float, hi: float,
                 max_points: int | None = None) -> np.ndarray:
    """(n, 2) pixel points of one trace: the samples of the last `span_s` before `now` mapped
    onto `area` (x0, y0, w, h), `lo` … `hi` bottom to top, clipped to it; NaN where the value is
    NaN (the line breaks there)."""
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    keep = (t >= now - span_s) & (t <= now)
    t, v = t[keep], v[keep]
    if max_points and t.size > max_points:  # more points than pixels: every k-th
        step = int(math.ceil(t.size / max_points))
        t, v = t[::-step][::-1], v[::-step][::-1]
    x0, y0, w, h = area
    px = x0 + (t - (now - span_s)) / span_s * w
    frac = np.clip((v - lo) / (hi - lo), 0.0, 1.0)
    py = y0 + h - frac * h
    return np.stack([px, np.where(np.isfinite(v), py, np.nan)], axis=-1)


def thick_line(points: np.ndarray, width: float, rgba) -> np.ndarray:
    """Triangles (k·6, 6) [x, y, r, g, b, a] of a polyline `width` px thick; a segment with a NaN
    end is left out."""
    return _strip(points, width, rgba, 6)


def _strip(points, width: float, rgba, columns: int) -> np.ndarray:
    """thick_line's triangles in a float32 array of `columns` (≥ 6) columns, the rest zero."""
    p = np.asarray(points, float)
    if p.shape[0] < 2:
        return np.zeros((0, columns), np.float32)
    a, b = p[:-1], p[1:]
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    return _segments(a[ok], b[ok], width, np.asarray(rgba, float)[None], columns)


def _segments(a, b, width: float, rgba, columns: int) -> np.ndarray:
    """The triangles (k·6, columns) of the k segments a[i] → b[i] (k, 2), `width` px thick,
    segment i in colour rgba[i] (or rgba[0] for all)."""
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    normal = np.empty_like(d)
    normal[:, 0], normal[:, 1] = -d[:, 1], d[:, 0]
    normal *= (0.5 * width / np.maximum(length, 1e-9))[:, None]
    normal[length <= 0] = (0.0, 0.5 * width)
    out = np.zeros((a.shape[0], 6, columns), np.float32)
    for k, (end, sign) in enumerate(((a, 1), (a, -1), (b, 1), (b, 1), (a, -1), (b, -1))):
        out[:, k, :2] = end + sign * normal
    out[:, :, 2:6] = rgba[:, None, :]
    return out.reshape(-1, columns)


def smooth_line(points: np.ndarray, width: float, rgba) -> np.ndarray:
    """thick_line's triangles with their own anti-aliased edges, (k·6, 8) [x, y, r, g, b, a,
    s, e]: the strip half a pixel wider each side, s the signed distance (px) from the centre
    line, e = width / 2 + 0.5; the fragment's coverage is clamp(e − |s|, 0, 1), what 4× MSAA
    gives within a sample's step, drawn without multisampling."""
    return _smooth(_strip(points, width + 1.0, rgba, 8), width)


def _smooth(strip: np.ndarray, width: float) -> np.ndarray:
    """smooth_line's edge columns filled into `strip` (k·6, 8), drawn width + 1 px wide."""
    tris = strip.reshape(-1, 6, 8)
    edge = 0.5 * width + 0.5
    tris[:, :, 6] = (edge, -edge, edge, edge, -edge, -edge)  # the corners' sides, as in _strip
    tris[:, :, 7] = edge
    return tris.reshape(-1, 8)


def rect_triangles(rects, rgba) -> np.ndarray:
    """Triangles (n·6, 6) of filled rectangles (x, y, w, h) in one colour."""
    r = np.asarray(rects, float).reshape(-1, 4)
    x0, y0, x1, y1 = r[:, 0], r[:, 1], r[:, 0] + r[:, 2], r[:, 1] + r[:, 3]
    out = np.empty((r.shape[0], 6, 6), np.float32)
    for k, (x, y) in enumerate(((x0, y0), (x1, y0), (x1, y1), (x0, y0), (x1, y1), (x0, y1))):
        out[:, k, 0], out[:, k, 1] = x, y
    out[:, :, 2:] = rgba
    return out.reshape(-1, 6)


def _outline(rect, px: float = 1.0) -> list[tuple[float, float, float, float]]:
    x, y, w, h = rect
    return [(x, y, w, px), (x, y + h - px, w, px), (x, y, px, h), (x + w - px, y, px, h)]


@dataclass(frozen=True)
class ChartLayout:
    """The triangles of one frame's chart and its labels: ((x, y), text, rgb or None)."""

    triangles: np.ndarray  # panels, frames, zero lines
    labels: tuple[tuple[tuple[int, int], str], ...]
    swatches: np.ndarray  # triangles of the coloured keys beside the labels
    traces: np.ndarray  # smooth_line triangles (k·6, 8), drawn over the panels
    areas: tuple = ()  # each panel's trace area (x0, y0, w, h): plot_area


def chart_layout(plot: PlotState, rect, font_size: int, traces: bool = True) -> ChartLayout:
    """Everything the chart draws in `rect` (x, y, w, h) for `plot`; `traces` False: all but
    the traces (empty; with_traces adds them), what stays while the series' names and ranges
    do."""
    s = plot.series
    tris, labels, swatches, areas = _chart_frame(
        s.muscle_names, s.joint_names, tuple(s.torque_range), s.servo_torque is not None,
        float(plot.span_s), tuple(rect), font_size)
    chart = ChartLayout(tris, labels, swatches, np.zeros((0, 8), np.float32), areas)
    return with_traces(chart, plot, font_size) if traces else chart


def with_traces(chart: ChartLayout, plot: PlotState, font_size: int) -> ChartLayout:
    """`chart` with the traces of `plot`: each muscle's activation (0 … 1), then per joint
    the servo torque (when the source has it) and the inverse-dynamics torque (± the joint's
    range), trace_points and smooth_line of every trace at once (one numpy pass, not one per
    trace: the same triangles)."""
    s, areas = plot.series, chart.areas
    width = max(2.0, font_size / 6.0)
    t = np.asarray(s.t, float)
    idx = np.flatnonzero((t >= plot.now - plot.span_s) & (t <= plot.now))
    n_pts = int(areas[0][2] // TRACE_STEP_PX)
    if n_pts and idx.size > n_pts:  # more points than that: every k-th, as trace_points
        idx = idx[::-int(math.ceil(idx.size / n_pts))][::-1]
    m = s.activation.shape[1]
    rows = [np.asarray(s.activation, float)[idx].T]
    lohi, area_of = [(0.0, 1.0)] * m, [areas[0]] * m
    colours = [(*MUSCLE_COLOURS[k % len(MUSCLE_COLOURS)], 1.0) for k in range(m)]
    for j, area in enumerate(areas[1:]):
        r = s.torque_range[j]
        for values, rgb in (((s.servo_torque, SERVO_COLOUR),) if s.servo_torque is not None
                            else ()) + ((s.torque, ID_COLOUR),):
            rows.append(np.asarray(values, float)[idx, j][None])
            lohi.append((-r, r))
            area_of.append(area)
            colours.append((*rgb, 1.0))
    v = np.concatenate(rows)  # (traces, samples)
    x0, y0, w, h = (np.array(c, float)[:, None] for c in zip(*area_of, strict=True))
    lo, hi = (np.array(c, float)[:, None] for c in zip(*lohi, strict=True))
    px = x0 + (t[idx] - (plot.now - plot.span_s)) / plot.span_s * w
    frac = np.clip((v - lo) / (hi - lo), 0.0, 1.0)
    py = np.where(np.isfinite(v), y0 + h - frac * h, np.nan)
    pts = np.stack([np.broadcast_to(px, py.shape), py], axis=-1)
    a, b = pts[:, :-1], pts[:, 1:]
    ok = np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1)
    rgba = np.repeat(np.array(colours, float), ok.sum(axis=1), axis=0)
    traces = _smooth(_segments(a[ok], b[ok], width + 1.0, rgba, 8), width)
    return dataclasses.replace(chart, traces=traces)


@functools.lru_cache(maxsize=32)
def _chart_frame(muscle_names, joint_names, torque_range, servo: bool, span_s: float, rect,
                 font_size: int):
    """What the chart draws whatever the samples (cached: the same every frame of a series):
    (panel, frame and zero-line triangles, labels, key swatches, each panel's trace area)."""
    from myoarm.host.render.text import _line_image

    line = font_size + 4
    panels = panel_rects(rect, len(joint_names))
    tris = [rect_triangles(panels, PANEL_COLOUR),
            rect_triangles([side for p in panels for side in _outline(p)], FRAME_COLOUR)]
    labels: list[tuple[tuple[int, int], str]] = []
    keys = []

    def title(panel, head: str, entries) -> int:
        """The panel's title and its traces' keys (wrapped within the panel); lines used."""
        x0, right = panel[0] + 6, panel[0] + panel[2] - 4
        x, y = x0, panel[1] + 3
        labels.append(((x, y), head))
        x += _line_image(head, font_size).shape[1] + font_size
        lines = 1
        for name, rgb in entries:
            room = font_size + font_size // 3 + _line_image(name, font_size).shape[1]
            if x + room > right and x > x0:
                x, y, lines = x0, y + line, lines + 1
            keys.append(((x, y + font_size // 2 - 1, font_size, max(3, font_size // 4)), rgb))
            x += font_size + font_size // 3
            labels.append(((x, y), name))
            x += _line_image(name, font_size).shape[1] + font_size // 2 + 2
        return lines

    # activations: 0 … 1
    lines = title(panels[0], f"activation, last {span_s:g} s",
                  [(n, MUSCLE_COLOURS[k % len(MUSCLE_COLOURS)])
                   for k, n in enumerate(muscle_names)])
    areas = [plot_area(panels[0], line * lines)]
    for level in (0.5,):
        a = areas[0]
        tris.append(rect_triangles([(a[0], _row(a[1] + a[3] * (1 - level)), a[2], 1)],
                                   ZERO_COLOUR))
    # per joint: ± the joint's range
    for j, name in enumerate(joint_names):
        entries = [("ID", ID_COLOUR)] + ([("servo", SERVO_COLOUR)] if servo else [])
        a = plot_area(panels[1 + j],
                      line * title(panels[1 + j], f"τ {name} ±{torque_range[j]:g} N·m", entries))
        areas.append(a)
        tris.append(rect_triangles([(a[0], _row(a[1] + 0.5 * a[3]), a[2], 1)], ZERO_COLOUR))
    swatches = [rect_triangles([k], (*rgb, 1.0)) for k, rgb in keys]
    out = (np.concatenate(tris),
           np.concatenate(swatches) if swatches else np.zeros((0, 6), np.float32))
    for arr in out:
        arr.setflags(write=False)  # cached, shared by every frame
    return out[0], tuple(labels), out[1], tuple(areas)


def _row(y: float) -> float:
    """A 1-px line's top edge on a whole pixel row: one crisp row, not two half-covered."""
    return float(np.floor(y + 0.5))


def labels_image(labels, size: tuple[int, int], origin, font_size: int) -> np.ndarray:
    """(h, w, 4) uint8 RGBA of the labels, for a texture placed at `origin` (x, y)."""
    from myoarm.host.render.text import _line_image

    w, h = size
    image = np.zeros((h, w, 4), dtype=np.uint8)
    for (x, y), text in labels:
        part = _line_image(text, font_size)
        x, y = x - origin[0], y - origin[1]
        ph, pw = min(part.shape[0], h - y), min(part.shape[1], w - x)
        if ph > 0 and pw > 0 and x >= 0 and y >= 0:
            np.maximum(image[y:y + ph, x:x + pw], part[:ph, :pw],
                       out=image[y:y + ph, x:x + pw])
    return image
