"""The strip chart's GL resources in one context (host.render.strip_chart builds what it draws):
one vertex buffer of pixel-space triangles (panels, keys), one of the smooth-edged traces and one
label texture."""

from __future__ import annotations

import numpy as np

from myoarm.host.render.buffers import write_grown
from myoarm.host.render.hud import (
    COLOUR_FRAGMENT,
    PIXEL_VERTEX,
    TEX_FRAGMENT,
    TEX_VERTEX,
    overlay_pass,
)
from myoarm.host.render.strip_chart import ChartLayout, PlotState, chart_layout, labels_image

_LINE_VERTEX = """
#version 330
uniform vec2 u_size;
uniform float u_flip;
in vec2 in_pos;
in vec4 in_colour;
in vec2 in_edge;
out vec4 v_colour;
out vec2 v_edge;
void main() {
    gl_Position = vec4(2.0 * in_pos.x / u_size.x - 1.0,
                       u_flip * (1.0 - 2.0 * in_pos.y / u_size.y), 0, 1);
    v_colour = in_colour;
    v_edge = in_edge;
}
"""

_LINE_FRAGMENT = """
#version 330
in vec4 v_colour;
in vec2 v_edge;  // signed distance from the centre line (px), half width + 0.5
out vec4 f_colour;
void main() {
    // the pixel's covered fraction across the line (strip_chart.smooth_line)
    f_colour = vec4(v_colour.rgb, v_colour.a * clamp(v_edge.y - abs(v_edge.x), 0.0, 1.0));
}
"""


class StripChart:
    """`draw` puts one frame's chart into its rectangle of the bound framebuffer."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=PIXEL_VERTEX, fragment_shader=COLOUR_FRAGMENT)
        self.tex_program = ctx.program(vertex_shader=TEX_VERTEX, fragment_shader=TEX_FRAGMENT)
        self._vbo = ctx.buffer(reserve=6 * 4 * 6 * 4096)
        self._vao = ctx.vertex_array(self.program, [(self._vbo, "2f 4f", "in_pos", "in_colour")])
        self.line_program = ctx.program(vertex_shader=_LINE_VERTEX,
                                        fragment_shader=_LINE_FRAGMENT)
        self._lines = ctx.buffer(reserve=6 * 4 * 8 * 4096)
        self._lines_vao = ctx.vertex_array(self.line_program, [
            (self._lines, "2f 4f 2f", "in_pos", "in_colour", "in_edge")])
        self._quad = ctx.buffer(reserve=6 * 4 * 4)
        self._quad_vao = ctx.vertex_array(self.tex_program, [(self._quad, "2f 2f", "in_pos",
                                                              "in_uv")])
        self._texture = None
        self._key = None
        self._box = None

    def _labels(self, labels, rect, fs: int):
        """The labels' texture and where it goes (x, y, w, h): only their box (the panels'
        title lines), not the whole band, so the blended quad covers only text."""
        key = (labels, tuple(rect), fs)
        if key != self._key:
            self._box = box = _label_box(labels, rect, fs)
            image = labels_image(labels, box[2:], box[:2], fs)
            if self._texture is None or self._texture.size != box[2:]:
                if self._texture is not None:
                    self._texture.release()
                self._texture = self.ctx.texture(box[2:], 4)
                self._texture.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._texture.write(np.ascontiguousarray(image).tobytes())
            self._key = key
        return self._texture, self._box

    def draw(self, size: tuple[int, int], plot: PlotState, rect, flip_y: bool = False) -> None:
        """Draw `plot` into `rect` (x, y, w, h, row 0 at the top) of the bound framebuffer of
        `size`; flip_y as Scene.render's."""
        if rect is None or rect[2] <= 0 or rect[3] <= 0:
            return
        chart, fs = self.prepare(plot, rect)
        self.draw_static(size, chart, rect, fs, flip_y)
        self.draw_traces(size, chart, rect, flip_y)

    @staticmethod
    def prepare(plot: PlotState, rect, traces: bool = True) -> tuple[ChartLayout, int]:
        """What `draw` draws in `rect`: the chart's layout and its font size; `traces` False:
        without the traces (strip_chart.with_traces adds them)."""
        fs = max(10, min(16, int(round(rect[3] / 14))))
        return chart_layout(plot, rect, fs, traces), fs

    @staticmethod
    def static_key(chart: ChartLayout, rect, fs: int) -> tuple:
        """What `draw_static` draws depends on only this (not on the samples)."""
        return (chart.triangles.tobytes(), chart.swatches.tobytes(), chart.labels,
                tuple(rect), fs)

    def draw_static(self, size, chart: ChartLayout, rect, fs: int, flip_y: bool = False) -> None:
        """The panels, frames, zero lines, keys and labels: the same every frame of a series
        (the offscreen renderer keeps them in its ground image, host.render.msaa)."""
        import moderngl

        ctx = self.ctx
        with self._state(size, rect, flip_y) as (u_size, flip):
            tris = np.concatenate([chart.triangles, chart.swatches])
            write_grown(self._vbo, tris.tobytes())
            self.program["u_size"].value = u_size
            self.program["u_flip"].value = flip
            ctx.disable(moderngl.BLEND)  # panels, frames and keys are opaque
            self._vao.render(moderngl.TRIANGLES, vertices=tris.shape[0])
            ctx.enable(moderngl.BLEND)
            texture, (x, y, w, h) = self._labels(chart.labels, rect, fs)
            quad = np.array([[x, y, 0, 0], [x + w, y, 1, 0], [x + w, y + h, 1, 1],
                             [x, y, 0, 0], [x + w, y + h, 1, 1], [x, y + h, 0, 1]],
                            dtype=np.float32)
            self._quad.write(quad.tobytes())
            texture.use(0)
            self.tex_program["u_size"].value = u_size
            self.tex_program["u_flip"].value = flip
            self.tex_program["u_text"].value = 0
            self._quad_vao.render(moderngl.TRIANGLES)

    def draw_traces(self, size, chart: ChartLayout, rect, flip_y: bool = False) -> None:
        """The traces, over what draw_static drew (they keep below the titles)."""
        import moderngl

        if not chart.traces.shape[0]:
            return
        with self._state(size, rect, flip_y) as (u_size, flip):
            write_grown(self._lines, chart.traces.tobytes())
            self.line_program["u_size"].value = u_size
            self.line_program["u_flip"].value = flip
            self._lines_vao.render(moderngl.TRIANGLES, vertices=chart.traces.shape[0])

    def _state(self, size, rect, flip_y: bool):
        """The overlay pass, kept to `rect` (x, y, w, h from the frame's top left; the scissor's
        rows counted from the bottom unless the frame is drawn upside down, flip_y); yields
        (u_size, u_flip)."""
        x, y, w, h = rect
        return overlay_pass(self.ctx, (x, y if flip_y else size[1] - y - h, w, h), size, flip_y)


def _label_box(labels, rect, fs: int) -> tuple[int, int, int, int]:
    """The box (x, y, w, h) round every label's line image, inside `rect`; a pixel when there
    are none."""
    from myoarm.host.render.text import _line_image

    x, y, w, h = (int(v) for v in rect)
    if not labels:
        return (x, y, 1, 1)
    parts = [(lx, ly, _line_image(text, fs).shape) for (lx, ly), text in labels]
    x0 = max(x, min(lx for lx, _, _ in parts))
    y0 = max(y, min(ly for _, ly, _ in parts))
    x1 = min(x + w, max(lx + shape[1] for lx, _, shape in parts))
    y1 = min(y + h, max(ly + shape[0] for _, ly, shape in parts))
    return (x0, y0, max(1, x1 - x0), max(1, y1 - y0))
