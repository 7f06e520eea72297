"""A soft contact shade on the ground under the arm, so that depth reads: under every joint and
belly (the scene's spheres) a dark disc on the ground plane with a smooth edge, wider and
fainter the higher the sphere stands — what an ambient-occlusion pass would give, for seven
instanced quads.
"""

from __future__ import annotations

import numpy as np

from myoarm.host.render.buffers import write_grown

GROUND_Z = 0.0  # m: the grid's plane
LIFT = 5e-4  # m above the ground: drawn over the grid lines' depth, under everything else
STRENGTH = 0.55  # darkening right under a sphere touching the ground
FALLOFF_M = 0.25  # m of height over which the shade fades by e
SPREAD = 0.35  # the disc's radius grows by this much per metre of height

_VERTEX = """
#version 330
uniform mat4 u_view_proj;
uniform float u_z;
in vec2 in_corner;
in vec4 in_blob;  // centre x, y, radius, strength
out vec2 v_corner;
out float v_strength;
void main() {
    gl_Position = u_view_proj * vec4(in_blob.xy + in_corner * in_blob.z, u_z, 1.0);
    v_corner = in_corner;
    v_strength = in_blob.w;
}
"""

_FRAGMENT = """
#version 330
in vec2 v_corner;
in float v_strength;
out vec4 f_colour;
void main() {
    float r = length(v_corner);
    float a = v_strength * (1.0 - smoothstep(0.0, 1.0, r));
    f_colour = vec4(0.0, 0.0, 0.0, a * a * (3.0 - 2.0 * a));
}
"""


def shade_blobs(spheres: np.ndarray) -> np.ndarray:
    """(n, 4) float32 [x, y, radius, strength] of the shade under sphere model matrices
    (n, 4, 4): centre straight below, radius from the sphere's size and height."""
    m = np.asarray(spheres, dtype=float).reshape(-1, 4, 4)
    centre = m[:, :3, 3]
    size = np.linalg.norm(m[:, :3, :3], axis=1).max(axis=1)  # the largest semi-axis
    height = np.maximum(centre[:, 2] - GROUND_Z, 0.0)
    radius = 1.6 * size + SPREAD * height
    strength = STRENGTH * np.exp(-height / FALLOFF_M)
    return np.c_[centre[:, :2], radius, strength].astype(np.float32)


class ContactShade:
    """GL resources of the shade in one context; `draw` after the grid, before the arm."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, -1], [1, 1], [-1, 1]], np.float32)
        self._vbo = ctx.buffer(corners.tobytes())
        self._inst = ctx.buffer(reserve=16 * 64)
        self._vao = ctx.vertex_array(self.program, [(self._vbo, "2f", "in_corner"),
                                                    (self._inst, "4f/i", "in_blob")])

    def draw(self, view_proj_bytes: bytes, spheres: np.ndarray) -> None:
        import moderngl

        blobs = shade_blobs(spheres)
        if not blobs.shape[0]:
            return
        write_grown(self._inst, blobs.tobytes())
        self.program["u_view_proj"].write(view_proj_bytes)
        self.program["u_z"].value = GROUND_Z + LIFT
        ctx = self.ctx
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        fbo = ctx.fbo  # the bound framebuffer: the shade writes no depth
        fbo.depth_mask = False
        try:
            self._vao.render(moderngl.TRIANGLES, instances=blobs.shape[0])
        finally:
            fbo.depth_mask = True
            ctx.disable(moderngl.BLEND)
