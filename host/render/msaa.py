"""Multisampled offscreen frames that pay the 4× samples only where the arm is.

On llvmpipe every pixel of a 4× target costs four in the clear, the fill and the resolve, and
most of the scene's pixels are ground. So the ground (background and grid, multisampled) is
drawn once per camera into `base`; each frame copies it, draws the contact shade over it
single-sampled (a smooth disc), and only the arm is drawn multisampled, into a target the size
of its box on screen (`screen_box`), on transparent black. Its samples averaged (the resolve,
in the pass that blends it), that target holds the arm premultiplied by its coverage, and
blended ONE, ONE_MINUS_SRC_ALPHA over the frame it gives the multisampled picture's edges.
The grid is drawn into the arm's target too, depth only, where parts of the arm reach below the
ground: where a grid line lies in front of the arm there the arm's samples stay empty and the
ground's line shows through.
"""

from __future__ import annotations

import math

import numpy as np

from myoarm.host.render.geometry import FrameInstances
from myoarm.host.render.scene import BACKGROUND, Camera, Scene
from myoarm.host.render.shadow import GROUND_Z

QUANTUM = 64  # px: the arm's target grows in these steps, so a few sizes serve a whole motion
MARGIN_PX = 2  # px round the box: sample positions and rounding
MAX_TARGETS = 12  # arm targets kept (one per size met)

_QUAD_VERTEX = """
#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""

# the arm's samples averaged where they are drawn over the frame: the resolve and the blend in
# one pass (a draw, queued behind the arm; a resolving blit would wait for it)
_RESOLVE_FRAGMENT = """
#version 330
uniform sampler2DMS u_arm;
uniform ivec2 u_origin;  // the arm target's corner in the frame's pixels
out vec4 f_colour;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) - u_origin;
    // the samples' count a constant (SAMPLES, set when the program is built): unrolled, each
    // fetch's sample a constant
    vec4 sum = vec4(0.0);
    for (int k = 0; k < SAMPLES; ++k) sum += texelFetch(u_arm, p, k);
    f_colour = sum * (1.0 / float(SAMPLES));
}
"""


# the eight corners of a box about its centre, as ± its half sizes along x, y, z
_CORNER_SIGNS = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0],
                                     indexing="ij")).reshape(3, -1).T


def primitive_boxes(instances: FrameInstances) -> tuple[np.ndarray, np.ndarray]:
    """World boxes holding every cylinder (unit mesh: radius 1, z ±0.5) and sphere (unit) of
    `instances`, as (centres (n, 3), half sizes (n, 3)): per axis a cylinder reaches half its
    axis column plus its caps' radius across, a spheroid the length of its matrix row."""
    cyl = np.asarray(instances.cylinders, dtype=float).reshape(-1, 4, 4)
    sph = np.asarray(instances.spheres, dtype=float).reshape(-1, 4, 4)
    half_c = 0.5 * np.abs(cyl[:, :3, 2]) + np.sqrt(cyl[:, :3, 0] ** 2 + cyl[:, :3, 1] ** 2)
    half_s = np.sqrt((sph[:, :3, :3] ** 2).sum(axis=-1))
    return (np.concatenate([cyl[:, :3, 3], sph[:, :3, 3]]), np.concatenate([half_c, half_s]))


def screen_box(instances: FrameInstances, view_proj: np.ndarray,
               size: tuple[int, int], below: float | None = None
               ) -> tuple[int, int, int, int] | None:
    """The pixels (x0, y0, x1, y1) of a viewport of `size` (w, h) that the instances can cover
    under `view_proj` (rows as in GL: whatever y the matrix gives), widened by MARGIN_PX and
    clipped to the viewport; None if nothing is in view; the whole viewport if a box reaches
    behind the camera. `below` (m): only the primitives whose boxes reach below that height."""
    centre, half = primitive_boxes(instances)
    if below is not None:
        dips = centre[:, 2] - half[:, 2] < below
        centre, half = centre[dips], half[dips]
    if not centre.shape[0]:
        return None
    w, h = size
    # clip coordinates (x, y, w) of every box's corners: the centre's, ± each half size's
    m = view_proj[[0, 1, 3]]
    clip = (centre @ m[:, :3].T + m[:, 3])[:, None] + \
        (_CORNER_SIGNS[None] * half[:, None]) @ m[:, :3].T  # (n, 8, 3)
    if clip[..., 2].min() <= 1e-9:
        return (0, 0, w, h)
    nx, ny = clip[..., 0] / clip[..., 2], clip[..., 1] / clip[..., 2]
    lx, ly, hx, hy = float(nx.min()), float(ny.min()), float(nx.max()), float(ny.max())
    x0 = max(math.floor((lx + 1.0) * 0.5 * w) - MARGIN_PX, 0)
    y0 = max(math.floor((ly + 1.0) * 0.5 * h) - MARGIN_PX, 0)
    x1 = min(math.ceil((hx + 1.0) * 0.5 * w) + MARGIN_PX, w)
    y1 = min(math.ceil((hy + 1.0) * 0.5 * h) + MARGIN_PX, h)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def grid_depth_box(instances: FrameInstances, cam: Camera, view_proj: np.ndarray,
                   size: tuple[int, int]) -> tuple[int, int, int, int] | None:
    """Where the grid's depth must go into the arm's target (pixels as screen_box's), or None
    for nowhere. Seen from above the ground a ray meets whatever lies above it before the
    ground, so a grid line can hide only the parts below it: the box of the primitives that
    reach below the ground; seen from below, it can hide anything: the whole viewport."""
    if cam.eye[2] <= GROUND_Z:
        return (0, 0, *size)
    return screen_box(instances, view_proj, size, below=GROUND_Z)


def target_window(box: tuple[int, int, int, int], size: tuple[int, int]
                  ) -> tuple[int, int, int, int]:
    """The arm target's part of a viewport of `size` (x, y, w, h): `box` grown to whole
    QUANTUM steps (at most the viewport), moved back inside the viewport where it sticks out."""
    x0, y0, x1, y1 = box
    w = min(size[0], -(-(x1 - x0) // QUANTUM) * QUANTUM)
    h = min(size[1], -(-(y1 - y0) // QUANTUM) * QUANTUM)
    return (min(x0, size[0] - w), min(y0, size[1] - h), w, h)


class _Target:
    """A multisampled colour texture + depth target of `size` (its samples read by the
    resolving pass)."""

    def __init__(self, ctx, size: tuple[int, int], samples: int):
        self.texture = ctx.texture(size, 4, samples=samples)
        self._depth = ctx.depth_renderbuffer(size, samples=samples)
        self.fbo = ctx.framebuffer(color_attachments=[self.texture],
                                   depth_attachment=self._depth)

    def release(self) -> None:
        for obj in (self.fbo, self.texture, self._depth):
            obj.release()


class MultisampledScene:
    """Draws the scene of one OffscreenRenderer into its image fbo over the cached ground:
    multisampled with `samples` 4 (the arm in its box), single-sampled with 0 (the ground's
    colour and depth copied, the arm drawn on top)."""

    def __init__(self, ctx, scene: Scene, samples: int):
        self.ctx, self.scene, self.samples = ctx, scene, samples
        self._base = None  # (key, fbo, renderbuffer): the ground of one camera and layout
        self._targets: dict[tuple[int, int], _Target] = {}
        self.resolve = ctx.program(
            vertex_shader=_QUAD_VERTEX,
            fragment_shader=_RESOLVE_FRAGMENT.replace(
                "#version 330\n", f"#version 330\n#define SAMPLES {max(samples, 1)}\n", 1))
        corners = np.array([-1, -1, 1, -1, 1, 1, -1, -1, 1, 1, -1, 1], dtype=np.float32)
        self._vbo = ctx.buffer(corners.tobytes())
        self._resolve_vao = ctx.vertex_array(self.resolve, [(self._vbo, "2f", "in_pos")])

    def draw(self, image, viewport: tuple[int, int, int, int], instances: FrameInstances,
             cam: Camera, overlays=None, ground=None) -> None:
        """Background, grid, shade and arm into the fbo `image` (single-sampled), the scene in
        its GL `viewport`, drawn upside down (Scene.render's flip_y). `overlays()` (or None)
        makes ready what goes into `image` outside the viewport (the HUD, the strip chart)
        while llvmpipe's threads rasterise the arm, and returns what draws it, called with the
        arm's resolve: the ground is copied first, then the arm drawn, and nothing after it is
        a blit (llvmpipe's blits wait for every queued draw). The resolve waits for the arm
        (llvmpipe finishes a texture's drawing before it is sampled); the overlays drawn in
        the same pass as it are rasterised with it. `ground`: None or (key, draw) — `draw()`
        adds to the ground image what stays the same while `key` does (the HUD's frames and
        names, the strip chart's panels)."""
        import moderngl

        ctx, scene = self.ctx, self.scene
        ground = self._ground(image.size, viewport, cam, ground)

        # llvmpipe's blit is a copy made at once (drawing the ground as a textured quad costs
        # several times more), waiting for every draw queued: first, before any
        ctx.copy_framebuffer(image, ground)

        def over_ground():  # the image: the shade over the ground; the overlays made ready,
            image.use()     # and what draws them returned
            scene.draw_shade(scene.set_view(cam, viewport, flip_y=True), instances)
            return (lambda: None) if overlays is None else overlays()

        if not self.samples:  # the ground's depth came with it: the arm straight on top
            draw_overlays = over_ground()
            scene.draw_arm(instances, flip_y=True)
            draw_overlays()
            return
        view_proj = np.diag([1.0, -1.0, 1.0, 1.0]) @ cam.view_proj(viewport[2] / viewport[3])
        box = screen_box(instances, view_proj, viewport[2:])
        if box is None:
            over_ground()()
            return
        # the arm first: llvmpipe's threads rasterise it while the image is composed
        window = target_window(box, viewport[2:])
        target = self._target(window[2:])
        target.fbo.use()
        ctx.viewport = (0, 0, *window[2:])
        target.fbo.clear(0.0, 0.0, 0.0, 0.0, 1.0)  # whole: llvmpipe clears whole tiles faster
        scene.set_view(cam, viewport, flip_y=True, window=window)
        dips = grid_depth_box(instances, cam, view_proj, viewport[2:])
        if dips is not None:
            wx, wy = window[:2]
            ctx.scissor = (dips[0] - wx, dips[1] - wy, dips[2] - dips[0], dips[3] - dips[1])
            target.fbo.color_mask = (False, False, False, False)  # the grid's depth only
            target.fbo.use()  # moderngl sets the mask when the fbo is bound
            scene.draw_grid()
            target.fbo.color_mask = (True, True, True, True)
            target.fbo.use()
            ctx.scissor = None
        scene.draw_arm(instances, flip_y=True)
        draw_overlays = over_ground()
        image.use()
        origin = (viewport[0] + window[0], viewport[1] + window[1])
        ctx.viewport = (*origin, *window[2:])
        ctx.disable(moderngl.DEPTH_TEST)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA  # premultiplied
        target.texture.use(0)
        self.resolve["u_arm"].value = 0
        self.resolve["u_origin"].value = origin
        # only the box is resolved (≈ 4/5 of the window): nothing is drawn outside it
        ctx.scissor = (viewport[0] + box[0], viewport[1] + box[1], box[2] - box[0],
                       box[3] - box[1])
        self._resolve_vao.render(moderngl.TRIANGLES)
        ctx.scissor = None
        ctx.disable(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        ctx.enable(moderngl.DEPTH_TEST)
        draw_overlays()

    def _ground(self, size, viewport, cam: Camera, extra=None):
        """The image with the background and, in `viewport`, the grid (multisampled, resolved),
        and what `extra` (key, draw) draws over it single-sampled: made once per camera, size,
        viewport and extra key."""
        key = (tuple(size), tuple(viewport), cam, None if extra is None else extra[0])
        if self._base is not None and self._base[0] == key:
            return self._base[1]
        if self._base is not None:
            for obj in self._base[1:]:
                obj.release()
        ctx = self.ctx
        colour = ctx.renderbuffer(size, 4, samples=self.samples)
        depth = ctx.depth_renderbuffer(size, samples=self.samples)
        drawn = ctx.framebuffer(color_attachments=[colour], depth_attachment=depth)
        drawn.use()
        ctx.viewport = (0, 0, *size)
        drawn.clear(*BACKGROUND, 1.0)
        self.scene.set_view(cam, viewport, flip_y=True)
        self.scene.draw_grid()
        if self.samples:
            rb = ctx.renderbuffer(size, 4)
            base = ctx.framebuffer(color_attachments=[rb])
            ctx.copy_framebuffer(base, drawn)
            for obj in (drawn, colour, depth):
                obj.release()
            kept = (base, rb)
        else:  # single-sampled, the ground keeps its depth: copied with it, the grid still
            #    hides what lies below the ground behind its lines
            base, kept = drawn, (drawn, colour, depth)
        if extra is not None:
            base.use()
            ctx.viewport = (0, 0, *size)
            extra[1]()
        self._base = (key, *kept)
        return base

    def _target(self, size: tuple[int, int]) -> _Target:
        size = (int(size[0]), int(size[1]))
        if size not in self._targets:
            if len(self._targets) >= MAX_TARGETS:
                self.release_targets()
            self._targets[size] = _Target(self.ctx, size, self.samples)
        return self._targets[size]

    def release_targets(self) -> None:
        for target in self._targets.values():
            target.release()
        self._targets.clear()
