"""The arm scene in moderngl: instanced drawing of the unit meshes (host.render.meshes),
lighting, ground grid, camera.

One draw call per primitive kind and level of detail met (cylinders — with their caps, or
without: a tendon's inner segments —, spheres; host.render.meshes), and the grid lines; per
instance a mat4 model matrix and an RGBA colour in a "16f 4f/i" buffer. Numpy matrices are
row-major, GL reads column-major: instance matrices are transposed before packing. Lighting:
Lambert with a light near the camera plus ambient. The same code draws into any framebuffer
(offscreen or a window).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from myoarm.host.render.buffers import write_grown
from myoarm.host.render.geometry import FrameInstances
from myoarm.host.render.meshes import (
    CYLINDER_LEVELS,
    SPHERE_LEVELS,
    cylinder_levels,
    cylinder_mesh,
    geodesic_mesh,
    sphere_levels,
)
from myoarm.host.render.scene_glsl import (
    FRAGMENT,
    HATCH_FRAGMENT,
    LINE_FRAGMENT,
    LINE_VERTEX,
    UNMARKED,
    VERTEX,
)

BACKGROUND = (0.13, 0.14, 0.17)
GRID_COLOUR = (0.38, 0.40, 0.45)
GRID_SPACING = 0.05  # m
AMBIENT = 0.35

def grid_lines(half_extent: float, spacing: float = GRID_SPACING, z: float = 0.0) -> np.ndarray:
    """Line segments (2n, 3) of a square grid in the plane z (the ground)."""
    ticks = np.arange(-half_extent, half_extent + 1e-9, spacing)
    n = ticks.size
    e = np.full(n, half_extent)
    zz = np.full(n, z)
    along_x = np.stack([np.stack([-e, ticks, zz], -1), np.stack([e, ticks, zz], -1)], 1)
    along_y = np.stack([np.stack([ticks, -e, zz], -1), np.stack([ticks, e, zz], -1)], 1)
    return np.concatenate([along_x, along_y]).reshape(-1, 3).astype(np.float32)


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / np.tan(0.5 * fov_y)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    eye, target, up = (np.asarray(x, dtype=float) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass(frozen=True)
class Camera:
    """Orbit camera round a target: azimuth about z from +x, elevation above the x–y plane."""

    target: tuple[float, float, float]
    distance: float
    azimuth: float = 0.0  # rad; 0 looks along -x at the y–z plane
    elevation: float = np.radians(12.0)  # rad
    fov_y: float = np.radians(35.0)

    @classmethod
    def fit(cls, bounds: np.ndarray, aspect: float, **kwargs) -> Camera:
        """The default view: along -x at the y–z plane, the whole box `bounds` (2, 3) in view."""
        bounds = np.asarray(bounds, dtype=float)
        centre = bounds.mean(axis=0)
        half = 0.5 * (bounds[1] - bounds[0])
        fov_y = kwargs.get("fov_y", cls.fov_y)
        fov_x = 2.0 * np.arctan(np.tan(0.5 * fov_y) * aspect)
        dist = max(half[1] / np.tan(0.5 * fov_x), half[2] / np.tan(0.5 * fov_y))
        return cls(target=tuple(centre), distance=1.1 * dist + half[0], **kwargs)

    @property
    def eye(self) -> np.ndarray:
        ce, se = np.cos(self.elevation), np.sin(self.elevation)
        d = np.array([ce * np.cos(self.azimuth), ce * np.sin(self.azimuth), se])
        return np.asarray(self.target) + self.distance * d

    def view(self) -> np.ndarray:
        return look_at(self.eye, self.target)

    def view_proj(self, aspect: float) -> np.ndarray:
        """The (4, 4) view-projection, read-only (cached: a frame asks several times)."""
        try:
            return _view_proj(self, float(aspect))
        except TypeError:  # a target given as an array: unhashable, computed each time
            return _view_proj.__wrapped__(self, float(aspect))

    def project(self, points, width: int, height: int) -> np.ndarray:
        """World points (…, 3) → pixel (column, row) in an image whose row 0 is the top."""
        p = np.asarray(points, dtype=float)
        clip = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], -1) @ \
            self.view_proj(width / height).T
        ndc = clip[..., :2] / clip[..., 3:4]
        col = (ndc[..., 0] + 1.0) * 0.5 * width
        row = (1.0 - ndc[..., 1]) * 0.5 * height
        return np.stack([col, row], axis=-1)

    def light(self) -> tuple[float, float, float]:
        """Light direction (towards the light): from the camera, a little above and left
        (cached as view_proj is)."""
        try:
            return _light(self)
        except TypeError:  # a target given as an array
            return _light.__wrapped__(self)


@functools.lru_cache(maxsize=8)
def _view_proj(cam: Camera, aspect: float) -> np.ndarray:
    m = perspective(cam.fov_y, aspect, 0.02 * cam.distance, 10.0 * cam.distance) @ cam.view()
    m.setflags(write=False)
    return m


@functools.lru_cache(maxsize=8)
def _light(cam: Camera) -> tuple[float, float, float]:
    d = cam.eye - np.asarray(cam.target)
    d /= np.linalg.norm(d)
    side = np.cross(d, (0.0, 0.0, 1.0))
    n = np.linalg.norm(side)
    side = side / n if n > 0 else np.zeros(3)
    w = d + 0.35 * np.array([0.0, 0.0, 1.0]) - 0.25 * side
    return tuple(float(x) for x in w / np.linalg.norm(w))


def _gl_matrix(m: np.ndarray) -> bytes:
    """Row-major numpy (…, 4, 4) → column-major float32 bytes."""
    return np.ascontiguousarray(np.swapaxes(m, -1, -2), dtype=np.float32).tobytes()


class Scene:
    """GL resources of the arm scene in one context; `render` draws one frame into a fbo."""

    def __init__(self, ctx, grid_half_extent: float = 0.5):
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
        self.hatch_program = ctx.program(vertex_shader=VERTEX, fragment_shader=HATCH_FRAGMENT)
        self.line_program = ctx.program(vertex_shader=LINE_VERTEX, fragment_shader=LINE_FRAGMENT)
        self._kinds = {}
        meshes = []
        for n in CYLINDER_LEVELS:
            mesh, index = cylinder_mesh(n)
            # a chain's inner segments: the side only, the caps hidden inside the neighbours
            meshes += [(("cylinders", n), (mesh, index)), (("tubes", n), (mesh, index[:6 * n]))]
        meshes += [(("spheres", f), geodesic_mesh(f)) for f in SPHERE_LEVELS]
        for kind, (mesh, index) in meshes:
            vbo = ctx.buffer(mesh.tobytes())
            ibo = ctx.buffer(index.tobytes())
            # a belly's marks: the spheres' kinds also with the hatches
            marked = ((self.hatch_program, ("marked", kind)),) if kind[0] == "spheres" else ()
            for program, name in ((self.program, kind), *marked):
                inst = ctx.buffer(reserve=64 * 80)
                vao = ctx.vertex_array(program, [
                    (vbo, "3f 3f", "in_pos", "in_normal"),
                    (inst, "16f 4f/i", "in_model", "in_colour"),
                ], index_buffer=ibo, index_element_size=4)
                self._kinds[name] = (vao, inst)
        grid = grid_lines(grid_half_extent)
        self._grid_vbo = ctx.buffer(grid.tobytes())
        self._grid = ctx.vertex_array(self.line_program, [(self._grid_vbo, "3f", "in_pos")])
        self._hud = None
        self._strip = None
        # set_view's view-projection (unflipped, whole viewport) and px per unit of clip w:
        # the spheres' size on screen, for their level of detail
        self._px_scale = (np.eye(4), 1.0)
        from myoarm.host.render.shadow import ContactShade

        self._shade = ContactShade(ctx)

    def layout(self, size: tuple[int, int], hud=None, plots=None):
        """Where the scene, the HUD's column and the strip chart go (host.render.layout)."""
        from myoarm.host.render.layout import layout_for

        return layout_for(size, hud, plots)

    def _upload(self, kind: str, models: np.ndarray, colours: np.ndarray) -> int:
        vao, inst = self._kinds[kind]
        n = models.shape[0]
        if n == 0:
            return 0
        write_grown(inst, np.concatenate([
            np.swapaxes(models, -1, -2).reshape(n, 16), colours.reshape(n, 4)
        ], axis=1).astype(np.float32).tobytes())
        return n

    def render(self, fbo, instances: FrameInstances, camera: Camera | None = None,
               hud=None, flip_y: bool = False, plots=None) -> Camera:
        """Clear `fbo` and draw one frame; returns the camera used (the default fits bounds).

        `hud`: a host.render.hud.HudState drawn in its column left of the scene in the same
        pass (None: none); `plots`: a host.render.strip_chart.PlotState drawn below the scene
        (None: none). The scene has its own viewport beside them (Scene.layout): no HUD or
        plot pixel falls on the arm.
        `flip_y`: draw the frame upside down, so that GL's bottom-up read-back gives the top row
        first (offscreen: saves flipping 2.7 MB in numpy every 1280×720 frame); the mirror
        reverses the triangles' winding, so the front faces are the clockwise ones then.
        """
        from myoarm.host.render.layout import gl_viewport

        width, height = fbo.size
        lay = self.layout((width, height), hud, plots)
        cam = camera or Camera.fit(instances.bounds, lay.scene_aspect)
        fbo.use()
        self.ctx.viewport = (0, 0, width, height)
        fbo.clear(*BACKGROUND, 1.0)
        self.draw_scene(instances, cam, gl_viewport(lay.scene, height, flip_y), flip_y)
        self.draw_overlays((width, height), lay, hud, plots, flip_y)
        return cam

    def draw_scene(self, instances: FrameInstances, cam: Camera,
                   viewport: tuple[int, int, int, int], flip_y: bool = False) -> None:
        """The grid, the shade and the arm into the bound framebuffer's GL `viewport`
        (x, y from the bottom, w, h), already cleared; flip_y as in `render`."""
        vp = self.set_view(cam, viewport, flip_y)
        self.draw_grid()
        self.draw_shade(vp, instances)
        self.draw_arm(instances, flip_y)

    def set_view(self, cam: Camera, viewport: tuple[int, int, int, int], flip_y: bool = False,
                 window: tuple[int, int, int, int] | None = None) -> bytes:
        """Set the camera's uniforms and the GL viewport for drawing into `viewport` (x, y from
        the bottom, w, h); returns the view-projection as GL bytes. `window` (x, y relative to
        the viewport's origin, w, h; whole pixels): draw only that part of it, at the bound
        framebuffer's origin — the same pixels, the same samples, in a smaller target."""
        import moderngl

        vx, vy, vw, vh = viewport
        view_proj = cam.view_proj(vw / max(vh, 1))
        self._px_scale = (view_proj, 0.5 * vh / np.tan(0.5 * cam.fov_y))
        if flip_y:
            view_proj = np.diag([1.0, -1.0, 1.0, 1.0]) @ view_proj
        # the hatches' origin (the scene's top-left corner) in the target's pixels
        origin = np.array([vx, vy if flip_y else vy + vh], dtype=float)
        if window is not None:
            wx, wy, ww, wh = window
            # normalised device x of the viewport, (ndc + 1) · vw / 2 − wx pixels, in the window
            sx, sy = vw / ww, vh / wh
            view_proj = np.array([[sx, 0, 0, sx - 2.0 * wx / ww - 1.0],
                                  [0, sy, 0, sy - 2.0 * wy / wh - 1.0],
                                  [0, 0, 1, 0], [0, 0, 0, 1]]) @ view_proj
            origin -= (vx + wx, vy + wy)
            viewport = (0, 0, ww, wh)
        vp = _gl_matrix(view_proj)
        self.ctx.viewport = viewport
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        light = cam.light()
        for program in (self.program, self.hatch_program):
            program["u_view_proj"].write(vp)
            program["u_light"].value = light
            program["u_ambient"].value = AMBIENT
        self.hatch_program["u_origin"].value = (float(origin[0]), float(origin[1]),
                                                1.0 if flip_y else -1.0)
        self.line_program["u_view_proj"].write(vp)
        self.line_program["u_colour"].value = GRID_COLOUR
        return vp

    def draw_grid(self) -> None:
        import moderngl

        self._grid.render(moderngl.LINES)

    def draw_shade(self, vp: bytes, instances: FrameInstances) -> None:
        self._shade.draw(vp, instances.spheres)

    def draw_arm(self, instances: FrameInstances, flip_y: bool = False) -> None:
        """The arm's instances (after set_view)."""
        import moderngl

        # closed meshes wound counter-clockwise outwards, instance matrices without mirroring:
        # back faces are never seen, and llvmpipe shades every fragment it is given
        self.ctx.enable(moderngl.CULL_FACE)
        self.ctx.front_face = "cw" if flip_y else "ccw"
        cyl = instances.cylinders
        tube = np.zeros(cyl.shape[0], dtype=bool) if instances.tubes is None else \
            instances.tubes
        spheres = instances.spheres
        marked = instances.sphere_colour[:, 3] < UNMARKED
        # a group per level of detail and capped or not (cylinders), marked or not (spheres)
        for kind_of, group, models, colours in (
            (_cylinder_kind, 2 * self.cylinder_levels(cyl) + tube, cyl,
             instances.cylinder_colour),
            (_sphere_kind, 2 * self.sphere_levels(spheres) + marked, spheres,
             instances.sphere_colour),
        ):
            for g, some, their in _groups(group, models, colours):
                kind = kind_of(g)
                n = self._upload(kind, some, their)
                if n:
                    self._kinds[kind][0].render(moderngl.TRIANGLES, instances=n)
        self.ctx.disable(moderngl.CULL_FACE)
        self.ctx.front_face = "ccw"

    def cylinder_levels(self, cylinders: np.ndarray) -> np.ndarray:
        """Each cylinder's level of detail (index into meshes.CYLINDER_LEVELS) under the last
        set_view: from its radius (a model matrix column's length) in px at its nearer end's
        depth (as sphere_levels)."""
        m = np.asarray(cylinders, dtype=float).reshape(-1, 4, 4)
        w_ends = 0.5 * np.abs(m[:, :3, 2] @ self._px_scale[0][3, :3])
        radius = np.sqrt((m[:, :3, 0] ** 2).sum(axis=1))
        return cylinder_levels(self._size_px(radius, m[:, :3, 3], -w_ends))

    def sphere_levels(self, spheres: np.ndarray) -> np.ndarray:
        """Each sphere's level of detail (index into meshes.SPHERE_LEVELS) under the last
        set_view: from its largest semi-axis (a model matrix column) in px at its centre's
        depth (perspective: px per m = (viewport height / 2) / tan(fov_y / 2) / clip w)."""
        m = np.asarray(spheres, dtype=float).reshape(-1, 4, 4)
        semi = np.linalg.norm(m[:, :3, :3], axis=1).max(axis=1)
        return sphere_levels(self._size_px(semi, m[:, :3, 3]))

    def _size_px(self, size_m, centre, w_offset=0.0) -> np.ndarray:
        """Sizes (n,) m at points `centre` (n, 3) in px on screen under the last set_view, at
        clip w = the centre's + `w_offset`; behind or at the camera infinite (the finest
        level)."""
        view_proj, scale = self._px_scale
        w = centre @ view_proj[3, :3] + view_proj[3, 3] + w_offset
        return np.where(w > 1e-9, size_m * scale / np.maximum(w, 1e-9), np.inf)

    def draw_overlays(self, size: tuple[int, int], lay, hud=None, plots=None,
                      flip_y: bool = False) -> None:
        """The HUD and the strip chart (`render`'s `hud`, `plots`) where the FrameLayout `lay`
        puts them, into the bound framebuffer of `size` (w, h). Pixel-aligned quads, text and
        lines with their own smooth edges: they need no multisampling, so the offscreen
        renderer draws them after the resolve (host.render.offscreen)."""
        self.ctx.viewport = (0, 0, *size)
        if hud is not None:
            self.hud().draw(size, hud, flip_y)
        if plots is not None and lay.plots is not None:
            self.strip_chart().draw(size, plots, lay.plots, flip_y)

    def hud(self):
        """The HUD's GL resources (host.render.hud_gl.Hud), made on first use."""
        if self._hud is None:
            from myoarm.host.render.hud_gl import Hud

            self._hud = Hud(self.ctx)
        return self._hud

    def strip_chart(self):
        """The strip chart's GL resources (host.render.strip_gl.StripChart), made on first use."""
        if self._strip is None:
            from myoarm.host.render.strip_gl import StripChart

            self._strip = StripChart(self.ctx)
        return self._strip


def _cylinder_kind(group: int):
    """draw_arm's cylinder group 2 · level + (1 without caps) → its kind in Scene._kinds."""
    return ("tubes" if group % 2 else "cylinders", CYLINDER_LEVELS[group // 2])


def _sphere_kind(group: int):
    """draw_arm's sphere group 2 · level + (1 if marked) → its kind in Scene._kinds."""
    kind = ("spheres", SPHERE_LEVELS[group // 2])
    return ("marked", kind) if group % 2 else kind


def _groups(group: np.ndarray, models: np.ndarray, colours: np.ndarray):
    """(group, its models, its colours) for each group number met in `group` (n,), smallest
    first, the instances in their order."""
    if not group.size:
        return
    order = np.argsort(group, kind="stable")
    g, models, colours = group[order], models[order], colours[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    for s, e in zip(starts.tolist(), [*starts[1:].tolist(), g.size], strict=True):
        yield int(g[s]), models[s:e], colours[s:e]


def render(ctx, fbo, frame_instances: FrameInstances, camera: Camera | None = None) -> Camera:
    """Draw one frame into `fbo` with the context's Scene (created on first use)."""
    extra = ctx.extra if isinstance(ctx.extra, dict) else {}
    scene = extra.get("myoarm_scene")
    if scene is None:
        scene = extra["myoarm_scene"] = Scene(ctx)
        ctx.extra = extra
    return scene.render(fbo, frame_instances, camera)
