"""The HUD: time, source, environment, per-muscle activation bars and
joint torques, drawn in screen space in its own column left of the scene, in the same GL pass.

Text is rendered with PIL into RGBA images (host.render.hud_gl draws them: the lines that stay
while the names do as one texture, the values' lines from a small one each frame); the bars
(outline, dark inside, fill in the muscle colour (1, 1 − a, 1 − a)) are quads. Layout in
pixels, row 0 at the top, anchored MARGIN px from the top-left corner; the font size follows the
image height.
The column's width (`column_width`) depends on the names and the image size, never on the
values, so the scene beside it stays put from frame to frame; what would not fit is wrapped
(notes) or clipped to the column (scissor), never drawn over the arm.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

import numpy as np

from myoarm.host.render.legend import legend_image
from myoarm.host.render.text import _clusters, _line_image, wrap_px  # noqa: F401 - its text

MARGIN = 8  # px from the top-left corner
OUTLINE_COLOUR = (0.85, 0.85, 0.85, 1.0)
BAR_INSIDE = (0.08, 0.08, 0.10, 1.0)

PIXEL_VERTEX = _VERTEX = """
#version 330
uniform vec2 u_size;
uniform float u_flip;  // -1: the image is drawn upside down (offscreen, read back top first)
in vec2 in_pos;
in vec4 in_colour;
out vec4 v_colour;
void main() {
    gl_Position = vec4(2.0 * in_pos.x / u_size.x - 1.0,
                       u_flip * (1.0 - 2.0 * in_pos.y / u_size.y), 0, 1);
    v_colour = in_colour;
}
"""

COLOUR_FRAGMENT = _FRAGMENT = """
#version 330
in vec4 v_colour;
out vec4 f_colour;
void main() { f_colour = v_colour; }
"""

TEX_VERTEX = _TEX_VERTEX = """
#version 330
uniform vec2 u_size;
uniform float u_flip;
in vec2 in_pos;
in vec2 in_uv;
out vec2 v_uv;
void main() {
    gl_Position = vec4(2.0 * in_pos.x / u_size.x - 1.0,
                       u_flip * (1.0 - 2.0 * in_pos.y / u_size.y), 0, 1);
    v_uv = in_uv;
}
"""

TEX_FRAGMENT = _TEX_FRAGMENT = """
#version 330
uniform sampler2D u_text;
in vec2 v_uv;
out vec4 f_colour;
void main() { f_colour = texture(u_text, v_uv); }
"""


@contextlib.contextmanager
def overlay_pass(ctx, scissor: tuple[int, int, int, int], size, flip_y: bool):
    """A 2-D overlay's GL state (the HUD, the strip chart): blending on, no depth test, drawing
    kept to `scissor` (x, y, w, h, OpenGL's bottom-up pixels); yields the pixel shaders'
    (u_size, u_flip). Everything is put back on the way out."""
    import moderngl

    ctx.disable(moderngl.DEPTH_TEST)
    ctx.enable(moderngl.BLEND)
    ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
    ctx.scissor = scissor
    try:
        yield (float(size[0]), float(size[1])), (-1.0 if flip_y else 1.0)
    finally:
        ctx.scissor = None
        ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)


@dataclass(frozen=True)
class HudState:
    """What the HUD shows for one frame (activation NaN = no state, shown as "—")."""

    t: float
    source: str  # "computed", "replay" or "live"
    env: str
    muscle_names: tuple[str, ...]
    activation: np.ndarray  # (m,)
    joint_names: tuple[str, ...] = ()
    torque: np.ndarray | None = None  # (dof,) N·m
    notes: tuple[str, ...] = ()  # extra lines below (live: the torque cross-check, the lag)
    flags: np.ndarray | None = None  # (m,) MuscleFlag bits: named beside the bars
    legend: bool = True  # the key to the colours and marks, below the lines
    marks: tuple[str, ...] | None = None  # legend rows to list (LEGEND_ENTRIES names): the
    #                                       marks that occur; None lists them all


@dataclass(frozen=True)
class HudLayout:
    """Pixel positions (x0, y0, x1, y1), row 0 at the top: the bars' outlines and the text."""

    font_size: int
    line: int
    bars: np.ndarray  # (m, 4) outline rectangles
    text: list[tuple[tuple[int, int], str]]  # ((x, y), text)
    size: tuple[int, int]  # (w, h) of the text image, anchored at (0, 0)
    legend: tuple[int, int] | None = None  # where the legend image goes in the text image
    marks: tuple[str, ...] | None = None  # the legend's rows (None: all)
    legend_width: int | None = None  # px the legend's labels wrap to
    changing: tuple[int, ...] = ()  # indices into `text` of the lines that change with the
    #                                 values (time, values, torques, notes): Hud draws them
    #                                 apart from the rest, which stays while the names do


def font_size(height: int) -> int:
    return int(np.clip(round(height / 32), 10, 18))


# What a flagged muscle's value says: the word of every bit set, in this order.
FLAG_WORDS = ((16, "no data"), (4, "rupture"), (8, "slack"), (1, "saturated"),
              (2, "infeasible"))


def flag_word(flags: int) -> str:
    """The HUD's words for a muscle's MuscleFlag bits ("" for none), e.g. "slack, infeasible"."""
    return ", ".join(word for bit, word in FLAG_WORDS if int(flags) & bit)


def recording_notes(env: str, arm: str, recorded_env: str | None,
                    recorded_arm: str | None) -> tuple[str, ...]:
    """The HUD's lines for a replayed log shown in another environment or arm than it was
    recorded in (none when they agree or the log does not say)."""
    notes = []
    if recorded_env is not None and env != recorded_env:
        notes.append(f"recorded in env {recorded_env}, shown in {env}")
    if recorded_arm is not None and arm != recorded_arm:
        notes.append(f"recorded with arm {recorded_arm}")
    return tuple(notes)


def layout(state: HudState, image_size: tuple[int, int]) -> HudLayout:
    """Where every bar and text line goes in an image of `image_size` (w, h)."""
    fs = font_size(image_size[1])
    line = fs + 4
    column, split, bar_w = _plan(state, image_size)
    x, y = MARGIN, MARGIN
    when, where = f"t = {state.t:.3f} s", f"{state.source}   env {state.env}"
    text = [((x, y), when), ((x, y + line), where)] if split else \
        [((x, y), f"{when}   {where}")]
    changing = [0]  # the time; the values, torques and notes below
    y += line * len(text)
    name_w = fs * max([2, *(len(n) for n in state.muscle_names)]) * 0.65 + fs // 2
    bar_x0 = int(x + name_w)
    bars = []
    flags = (np.zeros(len(state.muscle_names), dtype=np.int64) if state.flags is None
             else np.asarray(state.flags, dtype=np.int64))
    for name, a, f in zip(state.muscle_names, np.asarray(state.activation, float), flags,
                          strict=True):
        text.append(((x, y), name))
        bars.append((bar_x0, y + 2, bar_x0 + bar_w, y + fs))
        value = "—" if not np.isfinite(a) else f"{a:.2f}"
        word = flag_word(f)
        value = f"{value}  {word}" if word else value
        changing.append(len(text))
        text.append(((bar_x0 + bar_w + fs // 2, y), value))
        y += line
    if state.torque is not None:
        for name, tau in zip(state.joint_names, np.asarray(state.torque, float), strict=True):
            value = "—" if not np.isfinite(tau) else f"{tau:+.2f} N·m"
            changing.append(len(text))
            text.append(((x, y), f"τ {name}  {value}"))
            y += line
    for note in state.notes:  # wrapped to the column: a long note never reaches the scene
        for part in wrap_px(note, fs, column - x - MARGIN):
            changing.append(len(text))
            text.append(((x, y), part))
            y += line
    legend = None
    marks = None if state.marks is None else tuple(state.marks)
    if state.legend:
        legend = (x, y + line // 3)
        lh, _ = legend_image(fs, marks, column - 2 * MARGIN).shape[:2]
        y = legend[1] + lh
    return HudLayout(font_size=fs, line=line, bars=np.array(bars, dtype=float).reshape(-1, 4),
                     text=text, size=(column, y + MARGIN), legend=legend, marks=marks,
                     legend_width=column - 2 * MARGIN, changing=tuple(changing))


VALUE_ROOM = "0.00  saturated"  # what the column keeps beside a bar (longer words are clipped)
COLUMN_MAX = 0.45  # of the image width: the HUD's column at most (the scene keeps the rest)


@functools.lru_cache(maxsize=64)
def _column_plan(names: tuple[str, ...], joints: tuple[str, ...], source: str, env: str,
                 fs: int, cap: int) -> tuple[int, bool, int]:
    def px(text: str) -> int:
        return _line_image(text, fs).shape[1]

    when, where = "t = 000.000 s", f"{source}   env {env}"
    first = px(f"{when}   {where}")
    split = 2 * MARGIN + first > cap
    if split:
        first = max(px(when), px(where))
    name_w = int(fs * max([2, *(len(n) for n in names)]) * 0.65 + fs // 2)
    room = px(VALUE_ROOM) + fs // 2
    bar_w = int(np.clip(cap - 2 * MARGIN - name_w - room, 3 * fs, 6 * fs))
    torques = [px(f"τ {j}  +00.00 N·m") for j in joints]
    natural = 2 * MARGIN + max(first, name_w + bar_w + room, *torques)
    return min(natural, cap), split, bar_w


def _plan(state: HudState, image_size: tuple[int, int]) -> tuple[int, bool, int]:
    """(column width px, first line split in two, bar width px)."""
    fs = font_size(image_size[1])
    return _column_plan(tuple(state.muscle_names), tuple(state.joint_names), state.source,
                        state.env, fs, int(COLUMN_MAX * image_size[0]))


def column_width(state: HudState, image_size: tuple[int, int]) -> int:
    """The HUD column's width (px) in an image of `image_size`: from the names, the source and
    environment and the font size, never from the values (a stable layout), at most
    COLUMN_MAX of the width; the legend and notes wrap to it."""
    return _plan(state, image_size)[0]


def text_image(lay: HudLayout, lines=None, legend: bool = True) -> np.ndarray:
    """(h, w, 4) uint8 RGBA: the HUD's text on transparent black (lines composed from the
    per-line cache) — the lines of index `lines` (None: all) —, and the legend."""
    w, h = lay.size
    image = np.zeros((h, w, 4), dtype=np.uint8)
    parts = [(pos, _line_image(text, lay.font_size))
             for k, (pos, text) in enumerate(lay.text) if lines is None or k in lines]
    if legend and lay.legend is not None:
        parts.append((lay.legend, legend_image(lay.font_size, lay.marks, lay.legend_width)))
    for (x, y), part in parts:
        lh, lw = min(part.shape[0], h - y), min(part.shape[1], w - x)
        if lh > 0 and lw > 0:
            np.maximum(image[y:y + lh, x:x + lw], part[:lh, :lw], out=image[y:y + lh, x:x + lw])
    return image


def bar_quads(state: HudState, lay: HudLayout, parts: tuple[int, ...] = (0, 1, 2)
              ) -> np.ndarray:
    """Triangles (n·6, 6) [x, y, r, g, b, a] of the bars: outline, inside, fill (`parts` of
    them, in this order: 0 outline, 1 inside, 2 fill)."""
    a = np.asarray(state.activation, dtype=float)
    m = a.size
    if m == 0:
        return np.zeros((0, 6), np.float32)
    outline = lay.bars
    inside = outline + [1, 1, -1, -1]
    filled = np.where(np.isfinite(a), np.clip(a, 0.0, 1.0), 0.0)
    fill = inside.copy()
    fill[:, 2] = inside[:, 0] + filled * (inside[:, 2] - inside[:, 0])
    rects = np.concatenate([(outline, inside, fill)[k] for k in parts])
    colours = np.concatenate([(
        np.tile(OUTLINE_COLOUR, (m, 1)), np.tile(BAR_INSIDE, (m, 1)),
        np.stack([np.ones(m), 1 - filled, 1 - filled, np.ones(m)], axis=-1))[k] for k in parts])
    out = np.empty((rects.shape[0], 6, 6), np.float32)
    # the corners (x0, y0), (x1, y0), (x1, y1); (x0, y0), (x1, y1), (x0, y1)
    out[:, :, :2] = rects[:, _QUAD_CORNERS].reshape(-1, 6, 2)
    out[:, :, 2:] = colours[:, None, :]
    return out.reshape(-1, 6)


_QUAD_CORNERS = np.array([0, 1, 2, 1, 2, 3, 0, 1, 2, 3, 0, 3])
