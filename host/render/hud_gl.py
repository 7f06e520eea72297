"""The HUD's GL resources in one context (host.render.hud lays it out): what stays while the
names do — the bars' outlines and insides, the names, the legend — apart from what changes
with the values — the bars' fill, the time, values, torques and notes.

The lasting part is one texture the size of the HUD, uploaded when it changes (the offscreen
renderer keeps it drawn in its ground image, host.render.msaa); the changing lines are packed
into a small texture each frame and drawn as one quad per line: a few thousand blended pixels
instead of the HUD's whole box, and no recomposition of the legend (llvmpipe blends every
pixel of a quad, transparent or not).
"""

from __future__ import annotations

import numpy as np

from myoarm.host.render.buffers import write_grown
from myoarm.host.render.hud import (
    COLOUR_FRAGMENT,
    PIXEL_VERTEX,
    TEX_FRAGMENT,
    TEX_VERTEX,
    HudLayout,
    HudState,
    bar_quads,
    column_width,
    layout,
    overlay_pass,
    text_image,
)
from myoarm.host.render.text import _line_image

MAX_LINES = 64  # changing lines drawn from one upload (more grow the quad buffer)


class Hud:
    """`draw` overlays one frame's HUD on the bound framebuffer; `draw_lasting` and
    `draw_changing` are its two parts (lasting_key says when the first changes)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=PIXEL_VERTEX, fragment_shader=COLOUR_FRAGMENT)
        self.tex_program = ctx.program(vertex_shader=TEX_VERTEX, fragment_shader=TEX_FRAGMENT)
        self._bars = ctx.buffer(reserve=6 * 6 * 4 * 3 * 8)
        self._bars_vao = ctx.vertex_array(self.program, [(self._bars, "2f 4f", "in_pos",
                                                          "in_colour")])
        self._quads = ctx.buffer(reserve=6 * 4 * 4 * MAX_LINES)
        self._quads_vao = ctx.vertex_array(self.tex_program, [(self._quads, "2f 2f", "in_pos",
                                                               "in_uv")])
        self._lasting = None  # (key, texture)
        self._texture = None  # the changing lines' texture
        self._key = None  # … and what it holds
        self._quad_data = np.zeros((0, 4), np.float32)

    def draw(self, size: tuple[int, int], state: HudState, flip_y: bool = False) -> None:
        """Draw the HUD into the currently bound framebuffer of `size` (w, h); flip_y: the
        frame is drawn upside down (see Scene.render)."""
        lay = layout(state, size)
        self.draw_lasting(size, state, lay, flip_y)
        self.draw_changing(size, state, lay, flip_y)

    @staticmethod
    def lasting_key(state: HudState, lay: HudLayout) -> tuple:
        """What draw_lasting draws depends on only this (not on the values)."""
        still = tuple(line for k, line in enumerate(lay.text) if k not in lay.changing)
        return (lay.size, lay.font_size, still, lay.legend, lay.marks, lay.legend_width,
                lay.bars.tobytes(), len(state.muscle_names))

    def draw_lasting(self, size, state: HudState, lay: HudLayout, flip_y: bool = False) -> None:
        """The bars' outlines and insides, the names and the legend."""
        with self._state(size, state, flip_y) as uniforms:
            self._bar_parts(state, lay, (0, 1), uniforms)
            key = self.lasting_key(state, lay)
            if self._lasting is None or self._lasting[0] != key:
                image = text_image(lay, [k for k in range(len(lay.text))
                                         if k not in lay.changing])
                texture = self._texture_for(self._lasting and self._lasting[1], lay.size)
                texture.write(np.ascontiguousarray(image).tobytes())
                self._lasting = (key, texture)
            w, h = lay.size
            # texture row 0 is the image's top row: uv v = 0 at the top edge
            self._draw_quads(self._lasting[1], np.array(
                [[0, 0, 0, 0], [w, 0, 1, 0], [w, h, 1, 1], [0, 0, 0, 0], [w, h, 1, 1],
                 [0, h, 0, 1]], dtype=np.float32), uniforms)

    def draw_changing(self, size, state: HudState, lay: HudLayout, flip_y: bool = False,
                      fill: np.ndarray | None = None) -> None:
        """The bars' fill and the lines that change with the values, over draw_lasting's;
        `fill`: prepare_changing's answer for this state and layout, when it was asked before."""
        if fill is None:
            fill = self.prepare_changing(state, lay)
        with self._state(size, state, flip_y) as uniforms:
            self._draw_bars(fill, uniforms)
            if self._quad_data.shape[0]:
                self._draw_quads(self._texture, self._quad_data, uniforms)

    def prepare_changing(self, state: HudState, lay: HudLayout) -> np.ndarray:
        """What draw_changing draws, made ready: the changing lines packed into their texture
        (when they changed), and the bars' fill quads, returned."""
        key = (lay.size, lay.font_size, tuple(lay.text[k] for k in lay.changing))
        if key != self._key:
            self._pack(lay)
            self._key = key
        return bar_quads(state, lay, (2,))

    def _pack(self, lay: HudLayout) -> None:
        """The changing lines, clipped to the HUD's box as text_image clips them, one above
        the other in the texture; a pixel-aligned quad each, texel for pixel."""
        w, h = lay.size
        parts = []
        for k in lay.changing:
            (x, y), text = lay.text[k]
            part = _line_image(text, lay.font_size)
            lh, lw = min(part.shape[0], h - y), min(part.shape[1], w - x)
            if lh > 0 and lw > 0:
                parts.append((x, y, part[:lh, :lw]))
        tw = max([p.shape[1] for _, _, p in parts] + [1])
        th = max(sum(p.shape[0] for _, _, p in parts), 1)
        image = np.zeros((th, tw, 4), np.uint8)
        quads, row = [], 0
        for x, y, part in parts:
            ph, pw = part.shape[:2]
            image[row:row + ph, :pw] = part
            u, v0, v1 = pw / tw, row / th, (row + ph) / th
            quads.append([[x, y, 0, v0], [x + pw, y, u, v0], [x + pw, y + ph, u, v1],
                          [x, y, 0, v0], [x + pw, y + ph, u, v1], [x, y + ph, 0, v1]])
            row += ph
        self._texture = self._texture_for(self._texture, (tw, th))
        self._texture.write(image.tobytes())
        self._quad_data = np.array(quads, np.float32).reshape(-1, 4)

    def _texture_for(self, texture, size):
        """`texture` if it has `size`, else a new one (nearest: texel = pixel)."""
        if texture is not None and texture.size == tuple(size):
            return texture
        if texture is not None:
            texture.release()
        texture = self.ctx.texture(tuple(size), 4)
        texture.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        return texture

    def _bar_parts(self, state, lay, parts, uniforms) -> None:
        self._draw_bars(bar_quads(state, lay, parts), uniforms)

    def _draw_bars(self, quads: np.ndarray, uniforms) -> None:
        import moderngl

        if not quads.shape[0]:
            return
        write_grown(self._bars, quads.tobytes())
        self.program["u_size"].value, self.program["u_flip"].value = uniforms
        self._bars_vao.render(moderngl.TRIANGLES, vertices=quads.shape[0])

    def _draw_quads(self, texture, quads: np.ndarray, uniforms) -> None:
        import moderngl

        write_grown(self._quads, quads.tobytes())
        texture.use(0)
        self.tex_program["u_size"].value, self.tex_program["u_flip"].value = uniforms
        self.tex_program["u_text"].value = 0
        self._quads_vao.render(moderngl.TRIANGLES, vertices=quads.shape[0])

    def _state(self, size, state: HudState, flip_y: bool):
        """The overlay pass, kept to the HUD's column; yields (u_size, u_flip)."""
        return overlay_pass(self.ctx, (0, 0, column_width(state, size), size[1]), size, flip_y)
