"""Offscreen rendering without a display: an EGL standalone context and its own framebuffer.

MYOARM_GL names the moderngl standalone backend (default "egl"; Mesa llvmpipe works without a
GPU or display). The renderer never touches ctx.screen. llvmpipe allows at most 4 MSAA samples,
so `samples` is 0 or 4.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from myoarm.host.render.geometry import FrameInstances
from myoarm.host.render.scene import Camera, Scene

GL_ENV = "MYOARM_GL"
DEFAULT_BACKEND = "egl"


class RenderError(RuntimeError):
    """No OpenGL context could be created (the message names the backend and the fix)."""


def gl_backend() -> str:
    return os.environ.get(GL_ENV, "").strip() or DEFAULT_BACKEND


def create_context():
    """A moderngl standalone context (GL ≥ 3.3) on the backend named by MYOARM_GL."""
    backend = gl_backend()
    try:
        import moderngl

        return moderngl.create_standalone_context(backend=backend, require=330)
    except Exception as exc:  # noqa: BLE001 - any failure means "no usable GL here"
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise RenderError(
            f"cannot create an OpenGL 3.3 context with backend {backend!r} ({GL_ENV}): "
            f"{reason}; install moderngl and Mesa EGL (Debian: libegl1 libgl1-mesa-dri) "
            f"or set {GL_ENV} to another moderngl backend"
        ) from exc


_HELPER = None  # one worker thread: the first half of rgb_of's copy (numpy lets go of the GIL)
SPLIT_PIXELS = 1 << 16  # smaller images are copied in one go


def _helper():
    global _HELPER
    if _HELPER is None:
        from concurrent.futures import ThreadPoolExecutor

        _HELPER = ThreadPoolExecutor(1, thread_name_prefix="myoarm-rgb")
    return _HELPER


def rgb_of(rgba, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8, read-only, new memory: the RGB of `rgba` (W·H·4 bytes). Each pixel's
    4 bytes are written as one uint32 at a 3-byte step, in order, so the next pixel's red
    overwrites its alpha (the last one's lands in a spare byte): 0.4 ms at 1280×720, where
    numpy's copy of [..., :3] takes 5.5 ms and PIL's RGBX decoder 0.7. A large image's two
    halves are copied at once, the first by a helper thread (the frame's other core is free
    by then); the pixel after the first half, whose red that half's last alpha may overwrite,
    is written again."""
    n = width * height
    out = np.empty(3 * n + 1, dtype=np.uint8)
    steps = np.ndarray((n,), dtype=np.uint32, buffer=out, strides=(3,))
    src = np.frombuffer(rgba, dtype=np.uint32, count=n)
    if n < SPLIT_PIXELS:
        steps[:] = src
    else:
        half = n // 2
        first = _helper().submit(steps[:half].__setitem__, slice(None), src[:half])
        steps[half:] = src[half:]
        first.result()
        out[3 * half:3 * half + 3] = np.frombuffer(rgba, dtype=np.uint8, count=3,
                                                   offset=4 * half)
    rgb = out[:-1].reshape(height, width, 3)
    rgb.setflags(write=False)
    return rgb


class OffscreenRenderer:
    """Renders FrameInstances into (H, W, 3) uint8 images, top row first."""

    def __init__(self, width: int, height: int, samples: int = 0):
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        if samples not in (0, 4):
            raise ValueError(f"samples: expected 0 or 4 (llvmpipe's limit), got {samples}")
        self.width, self.height, self.samples = int(width), int(height), samples
        self.ctx = create_context()
        size = (self.width, self.height)
        # the image: single-sampled; with MSAA the scene is drawn multisampled elsewhere and
        # resolved into it (host.render.msaa)
        self.fbo = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer(size, 4)],
            depth_attachment=self.ctx.depth_renderbuffer(size) if samples == 0 else None,
        )
        self._rgba = bytearray(4 * self.width * self.height)  # the read-back's buffer, reused
        self.scene = Scene(self.ctx)
        self._msaa = None  # host.render.msaa.MultisampledScene, made on first use

    def camera(self, instances: FrameInstances, hud=None, plots=None) -> Camera:
        """The default camera for these instances in the scene's part of this image (beside
        the HUD `hud` and the strip chart `plots`, when given: Scene.layout)."""
        lay = self.scene.layout((self.width, self.height), hud, plots)
        return Camera.fit(instances.bounds, lay.scene_aspect)

    def frame(self, instances: FrameInstances, camera: Camera | None = None,
              hud=None, plots=None) -> np.ndarray:
        """Render one frame: (H, W, 3) uint8, row 0 at the top, read-only; `hud` a HudState or
        None, `plots` a strip chart PlotState or None."""
        with self.ctx:  # make this context current (several renderers may coexist)
            # drawn upside down: GL reads rows bottom-up, so the image comes back top first
            self._render_over_ground(instances, camera, hud, plots)
            # RGBA is llvmpipe's own layout (a copy, 0.2–0.3 ms at 1280×720; RGB: a per-pixel
            # conversion, 1.5 ms)
            self.fbo.read_into(self._rgba, components=4, alignment=1)
        return rgb_of(self._rgba, self.width, self.height)

    def _render_over_ground(self, instances, camera, hud, plots) -> None:
        """Scene.render's picture over a ground image kept from frame to frame (background,
        grid, the strip chart's panels: host.render.msaa), with MSAA the 4× samples only where
        the arm is; the HUD, the legend and the strip chart (pixel-aligned quads, text, lines
        with smooth edges) look the same drawn single-sampled."""
        from myoarm.host.render.hud import layout
        from myoarm.host.render.layout import gl_viewport
        from myoarm.host.render.msaa import MultisampledScene
        from myoarm.host.render.strip_chart import with_traces

        size = (self.width, self.height)
        lay = self.scene.layout(size, hud, plots)
        if self._msaa is None:
            self._msaa = MultisampledScene(self.ctx, self.scene, self.samples)
        cam = camera or Camera.fit(instances.bounds, lay.scene_aspect)
        # what changes only with the names, the series' ranges and the legend's marks — the
        # HUD's bars' frames, names and legend, the chart's panels, frames and labels — is
        # kept in the ground image, as the grid is; each frame draws the rest over it
        keys, lasting = [], []
        if hud is not None:
            hud_gl = self.scene.hud()
            hud_lay = layout(hud, size)
            keys.append(hud_gl.lasting_key(hud, hud_lay))
            lasting.append(lambda: hud_gl.draw_lasting(size, hud, hud_lay, flip_y=True))
        strip = None
        if plots is not None and lay.plots is not None:
            strip = self.scene.strip_chart()
            chart, fs = strip.prepare(plots, lay.plots, traces=False)
            keys.append(strip.static_key(chart, lay.plots, fs))
            lasting.append(lambda: strip.draw_static(size, chart, lay.plots, fs, flip_y=True))

        def overlays():  # outside the scene's viewport: made ready while the arm rasterises
            fill = None if hud is None else hud_gl.prepare_changing(hud, hud_lay)
            traced = None if strip is None else with_traces(chart, plots, fs)

            def draw() -> None:  # … and drawn with the arm's resolve
                self.ctx.viewport = (0, 0, *size)
                if hud is not None:
                    hud_gl.draw_changing(size, hud, hud_lay, flip_y=True, fill=fill)
                if strip is not None:
                    strip.draw_traces(size, traced, lay.plots, flip_y=True)
            return draw

        ground = (tuple(keys), lambda: [draw() for draw in lasting]) if keys else None
        self._msaa.draw(self.fbo, gl_viewport(lay.scene, self.height, True), instances, cam,
                        overlays, ground)

    @staticmethod
    def save_png(path, image: np.ndarray) -> Path:
        """Write an (H, W, 3) uint8 image as PNG; parent folders are created."""
        from PIL import Image

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.asarray(image, dtype=np.uint8), mode="RGB").save(path, format="PNG")
        return path

    def release(self) -> None:
        self.ctx.release()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

