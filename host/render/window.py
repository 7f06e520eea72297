"""The live window: moderngl-window with the glfw backend, drawing the same Scene as
the offscreen path into the window's framebuffer and looping the animation at wall-clock speed.

The window is created programmatically (never through moderngl-window's own argument parser).
All environments' frames are computed before the window opens (`Animation`), so switching
environment only switches arrays: the motion stays, the estimate changes.

Keys: space pause/resume; right/left step STEP_S when paused; 1/2/3 (or A/B/C) environment
A/B/C, 0 the first environment (the --env file, when one was given); G ghost (only when the
source has a commanded pose: a replayed log); P the strip chart (shown by default); R reset
the camera; Esc/Q quit. Mouse: drag to
orbit, scroll to zoom, right-drag or shift-drag to pan. The window title shows the time, the
environment and "paused".
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from myoarm.host.render.display import has_display, no_display_message
from myoarm.host.render.geometry import FrameInstances
from myoarm.host.render.scene import Camera, Scene

STEP_S = 0.01  # s: one step of the right/left keys
ORBIT_RAD_PER_PX = 0.01
PAN_PER_PX = 0.0015  # × camera distance
ZOOM_PER_NOTCH = 0.9
MAX_ELEVATION = np.radians(89.0)
NO_DISPLAY = no_display_message("the window", "write frames offscreen with 'myoarm render'")
MSAA_SAMPLES = 4  # the window's multisampling, where the context offers it (llvmpipe does)
SHOWN = ("window: open; Esc or Q closes it, space pauses, P toggles the plots, "
         "1/2/3 pick environment A/B/C")


def say_shown() -> None:
    """The line `view` and `replay --view` print once their first frame is on the screen."""
    print(SHOWN, flush=True)


def environment_keys(keys) -> dict:
    """The keys that pick an environment in every window: 1/2/3 and A/B/C."""
    return {keys.NUMBER_1: "A", keys.NUMBER_2: "B", keys.NUMBER_3: "C",
            keys.A: "A", keys.B: "B", keys.C: "C"}


class WindowError(RuntimeError):
    """No window could be opened (no display, no GLFW, no OpenGL 3.3): one line for the user."""


@dataclass(frozen=True)
class Animation:
    """Precomputed frames of one motion in several environments (same sample times)."""

    times: np.ndarray  # (N,) s, uniform from 0
    names: tuple[str, ...]  # environment labels, in key order
    frames: dict[str, FrameInstances]  # name → batched instances (N frames)
    states: dict | None = None  # name → myoarm.host.render.frames.Frames (HUD data)
    ghosted: dict[str, FrameInstances] | None = None  # with the commanded-pose ghost (a log)
    arm: object = None
    recorded: tuple[str | None, str | None] = (None, None)  # a log's own (env, arm name)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def index(self, t: float) -> int:
        """The sample nearest to time t (clipped to the motion)."""
        n = int(round(float(t) / self.duration * (self.times.size - 1))) if self.duration else 0
        return int(np.clip(n, 0, self.times.size - 1))

    @property
    def has_ghost(self) -> bool:
        return self.ghosted is not None

    def frame(self, name: str, t: float, ghost: bool = False) -> FrameInstances:
        frames = self.ghosted if ghost and self.ghosted is not None else self.frames
        return frames[name].frame(self.index(t))

    def plot(self, name: str, t: float):
        """The strip chart's PlotState at time t in environment `name` (None without one)."""
        if self.states is None:
            return None
        return self.states[name].plot(self.index(t))

    def hud(self, name: str, t: float):
        """The HudState at time t in environment `name` (None without per-frame states)."""
        if self.states is None or self.arm is None:
            return None
        from myoarm.host.render.hud import recording_notes

        notes = recording_notes(name, getattr(self.arm, "name", ""), *self.recorded)
        return self.states[name].hud(self.arm, self.index(t), name, notes)


def open_window(size: tuple[int, int], title: str = "myoarm", vsync: bool = True,
                samples: int = MSAA_SAMPLES):
    """A visible glfw window with an OpenGL 3.3 core context, multisampled (`samples`) where
    the display offers it, else without (WindowError when no window opens at all)."""
    if not has_display():
        raise WindowError(NO_DISPLAY)
    try:
        with warnings.catch_warnings():  # moderngl-window 3.1 imports PyGLM as "glm"
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            import moderngl_window

        cls = moderngl_window.get_window_cls("moderngl_window.context.glfw.Window")
        try:
            window = cls(title=title, size=size, gl_version=(3, 3), resizable=True, vsync=vsync,
                         visible=True, samples=samples)
        except Exception:  # noqa: BLE001 - no multisampled visual: the plain one
            if not samples:
                raise
            window = cls(title=title, size=size, gl_version=(3, 3), resizable=True, vsync=vsync,
                         visible=True, samples=0)
        moderngl_window.activate_context(window=window)
    except Exception as exc:  # noqa: BLE001 - any failure means "no window here"
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise WindowError(
            f"cannot open a glfw window with OpenGL 3.3 on display "
            f"{os.environ.get('DISPLAY', '')!r}: {reason}; run under 'xvfb-run -a' or use "
            f"'myoarm render'") from exc
    window.exit_key = None  # Esc is ours (quit), handled with Q
    window.fullscreen_key = None
    return window


def display_hz() -> float | None:
    """The primary monitor's refresh rate (Hz), None when the display tells none (Xvfb says
    0 or nothing): a frame more often than this is never seen."""
    import glfw

    monitor = glfw.get_primary_monitor()
    mode = glfw.get_video_mode(monitor) if monitor else None
    rate = float(getattr(mode, "refresh_rate", 0) or 0) if mode else 0.0
    return rate if rate > 0 else None


class _Screen:
    """The window's default framebuffer at its current buffer size (Scene.render's `fbo`)."""

    def __init__(self, window):
        self.window = window

    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.window.buffer_size)

    def use(self) -> None:
        self.window.fbo.use()

    def clear(self, *args, **kwargs) -> None:
        fbo = self.window.fbo
        fbo.viewport = (0, 0, *self.size)
        fbo.clear(*args, viewport=(0, 0, *self.size), **kwargs)

    def read(self) -> np.ndarray:
        """(H, W, 3) uint8, row 0 at the top."""
        w, h = self.size
        raw = self.window.fbo.read(viewport=(0, 0, w, h), components=3, alignment=1)
        return np.ascontiguousarray(np.frombuffer(raw, np.uint8).reshape(h, w, 3)[::-1])


class Viewer:
    """The live viewer: state (time, environment, camera) and its key and mouse handlers."""

    def __init__(self, window, animation: Animation, env: str, t: float = 0.0,
                 hud: bool = True, plots: bool = True):
        self.window = window
        self.animation = animation
        self.env = env
        self.t = float(t)
        self.paused = False
        self.ghost = animation.has_ghost  # shown by default when there is one
        self.hud = hud
        self.plots = plots
        self.scene = Scene(window.ctx)
        self.screen = _Screen(window)
        self.camera = self.default_camera()
        self._title = ""
        window.key_event_func = self.on_key
        window.mouse_drag_event_func = self.on_drag
        window.mouse_scroll_event_func = self.on_scroll

    def _overlays(self):
        hud = self.animation.hud(self.env, self.t) if self.hud else None
        plots = self.animation.plot(self.env, self.t) if self.plots else None
        return hud, plots

    def default_camera(self) -> Camera:
        lay = self.scene.layout(self.screen.size, *self._overlays())
        return Camera.fit(self.animation.frames[self.env].bounds, lay.scene_aspect)

    # ------------------------------------------------------------------ drawing

    def draw(self) -> None:
        hud, plots = self._overlays()
        self.scene.render(self.screen, self.animation.frame(self.env, self.t, self.ghost),
                          self.camera, hud, plots=plots)
        title = (f"myoarm — t = {self.animation.times[self.animation.index(self.t)]:.3f} s — "
                 f"env {self.env}" + (" — paused" if self.paused else ""))
        if title != self._title:
            self.window.title = self._title = title

    def screenshot(self, path) -> Path:
        """Draw the current frame in the window, read the window's framebuffer, save a PNG."""
        from myoarm.host.render.offscreen import OffscreenRenderer

        self.draw()
        self.window.ctx.finish()
        image = self.screen.read()
        self.window.swap_buffers()
        return OffscreenRenderer.save_png(path, image)

    def run(self, shown=None) -> None:
        """Loop the animation at wall-clock speed until the window closes; `shown()` is
        called once, when the first frame is on the screen."""
        last = time.perf_counter()
        while not self.window.is_closing:
            now = time.perf_counter()
            if not self.paused:
                self.t = (self.t + now - last) % (self.animation.duration or 1.0)
            last = now
            self.draw()
            self.window.swap_buffers()
            if shown is not None:
                shown()
                shown = None

    # ------------------------------------------------------------------ input

    def on_key(self, key, action, modifiers) -> None:
        keys = self.window.keys
        if action != keys.ACTION_PRESS:
            return
        env_keys = environment_keys(keys)
        if key in (keys.ESCAPE, keys.Q):
            self.window.close()
        elif key == keys.SPACE:
            self.paused = not self.paused
        elif key in (keys.RIGHT, keys.LEFT) and self.paused:
            step = STEP_S if key == keys.RIGHT else -STEP_S
            self.t = float(np.clip(self.t + step, 0.0, self.animation.duration))
        elif key in env_keys and env_keys[key] in self.animation.frames:
            self.env = env_keys[key]
        elif key == keys.NUMBER_0 and self.animation.names:
            self.env = self.animation.names[0]
        elif key == keys.G:
            self.ghost = not self.ghost  # drawn only when the source has a commanded pose
        elif key == keys.P:
            self.plots = not self.plots  # the camera stays (R fits it to the new layout)
        elif key == keys.R:
            self.camera = self.default_camera()

    def on_drag(self, x, y, dx, dy) -> None:
        buttons, mods = self.window.mouse_states, self.window.modifiers
        if buttons.right or buttons.middle or mods.shift:
            self.pan(dx, dy)
        elif buttons.left:
            self.orbit(dx, dy)

    def on_scroll(self, x_offset, y_offset) -> None:
        self.zoom(y_offset)

    def orbit(self, dx: float, dy: float) -> None:
        c = self.camera
        elevation = float(np.clip(c.elevation + dy * ORBIT_RAD_PER_PX, -MAX_ELEVATION,
                                  MAX_ELEVATION))
        self.camera = dataclasses.replace(c, azimuth=c.azimuth - dx * ORBIT_RAD_PER_PX,
                                          elevation=elevation)

    def zoom(self, notches: float) -> None:
        c = self.camera
        self.camera = dataclasses.replace(c, distance=c.distance * ZOOM_PER_NOTCH ** notches)

    def pan(self, dx: float, dy: float) -> None:
        c = self.camera
        view = c.view()
        right, up = view[0, :3], view[1, :3]
        shift = (-dx * right + dy * up) * PAN_PER_PX * c.distance
        self.camera = dataclasses.replace(c, target=tuple(np.asarray(c.target) + shift))


def measure_fps(viewer: Viewer, frames: int = 300) -> float:
    """Frames per second of draw + swap over `frames` frames (open the window with vsync off)."""
    viewer.draw()
    viewer.window.swap_buffers()
    start = time.perf_counter()
    for n in range(frames):
        viewer.t = (n / frames) * viewer.animation.duration
        viewer.draw()
        viewer.window.swap_buffers()
    viewer.window.ctx.finish()
    return frames / (time.perf_counter() - start)
