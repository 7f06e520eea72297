"""The live overlay: the newest estimated muscles on the measured pose, every frame.

`LiveView` is target-agnostic: each `step` takes the cycles that reached the run's log since
the last frame (a log follower), feeds them one by one to the live estimator, draws the
newest state with the same Scene as every other output, and presents the frame (a window's
swap, or an offscreen context's finish). It records, for every sample it consumed,
the latency from the sample's bus timestamp to the end of the frame that first showed it, and
paces itself to at most `max_fps` so a window under Xvfb (no vsync) does not take the CPU the
bus loop needs.

`LiveWindowViewer` adds the window's keys and mouse to it: 1/2/3 (or A/B/C) environment,
space pause the view (the estimate keeps up underneath; the bus never waits), G ghost of the
commanded pose, R camera, Esc/Q close (which stops the run).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from myoarm.host.render.frames import Frames, frame_instances
from myoarm.host.render.hud import HudState
from myoarm.host.render.scene import Camera
from myoarm.host.render.window import Viewer, _Screen, environment_keys

MAX_FPS = 60.0


class LiveView:
    """Draws `estimate` (a live estimate: feed, latest, hud_notes, switch) fed from `feed`
    (a log follower: poll, ended) into `screen`; `origin` is the host monotonic clock at the
    log's t = 0."""

    def __init__(self, scene, screen, present, arm, estimate, feed, origin: float, env: str,
                 hud: bool = True, max_fps: float = MAX_FPS, read=None) -> None:
        self.scene, self.screen, self._present, self._read = scene, screen, present, read
        self.arm, self.estimate, self.feed = arm, estimate, feed
        self.origin = float(origin)
        estimate.switch(env)
        self.hud = hud
        self.ghost = True
        self.paused = False
        self.finished = False  # set by the caller when the run has ended
        self.period = 1.0 / max_fps if max_fps and max_fps > 0 else 0.0
        self.latencies_s: list[float] = []
        self.frames = 0
        self.first_frame: float | None = None
        self.last_frame: float | None = None
        self._next = 0.0
        self._shown = None  # the instances of the newest drawn frame
        self.camera = self.default_camera()

    @property
    def env(self) -> str:
        return self.estimate.active

    @env.setter
    def env(self, name: str) -> None:
        self.estimate.switch(name)

    def default_camera(self) -> Camera:
        from myoarm.host.render.geometry import motion_bounds

        w, h = self.screen.size
        return Camera.fit(motion_bounds(self.arm), w / max(h, 1))

    def instances(self):
        """FrameInstances of the newest estimate in the shown environment (ghost merged)."""
        sample = self.estimate.latest()
        nm = len(self.arm.muscles)
        s = sample.states
        q = sample.q if np.isfinite(sample.q).all() else sample.cmd_q
        if not np.isfinite(q).all():
            q = np.zeros(self.arm.dof)
        frames = Frames(
            t=np.array([sample.t]), q=q[None],
            fiber_length=(s.fiber_length if s is not None else np.full(nm, np.nan))[None],
            activation=(s.activation if s is not None else np.full(nm, np.nan))[None],
            ghost_q=sample.cmd_q[None] if self.ghost and np.isfinite(sample.cmd_q).all()
            else None,
            stale=np.array([False]), source="live",
            torque=None if s is None else s.tau[None],
            flags=None if s is None else s.flags[None])
        return frame_instances(self.arm, frames).frame(0), frames

    def hud_state(self, frames: Frames) -> HudState:
        state = frames.hud(self.arm, 0, self.env)  # source "live": the Frames say so
        return dataclasses.replace(
            state, t=state.t if np.isfinite(state.t) else 0.0,
            notes=self.estimate.hud_notes()
            + (("run finished — Q to close",) if self.finished else ()))

    def step(self) -> int:
        """One frame: drain, feed, draw, present. Returns the samples consumed."""
        if self.period:
            wait = self._next - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self._next = max(self._next + self.period, time.monotonic())
        items = self.feed.poll()
        for record in items:
            self.estimate.feed(record)
        if not self.paused or self._shown is None:
            self._shown = self.instances()
        instances, frames = self._shown
        self.scene.render(self.screen, instances, self.camera,
                          self.hud_state(frames) if self.hud else None)
        self._present()
        shown = time.monotonic()
        if not self.paused:
            self.latencies_s.extend(shown - (self.origin + float(r["t"])) for r in items)
        self.frames += 1
        self.first_frame = shown if self.first_frame is None else self.first_frame
        self.last_frame = shown
        return len(items)

    def capture(self) -> np.ndarray:
        """The newest frame drawn again and read back: (H, W, 3) uint8, row 0 at the top."""
        instances, frames = self._shown if self._shown is not None else self.instances()
        self.scene.render(self.screen, instances, self.camera,
                          self.hud_state(frames) if self.hud else None)
        self.scene.ctx.finish()
        return self._read()

    @property
    def frame_hz(self) -> float:
        if self.frames < 2 or self.first_frame is None or self.last_frame is None:
            return float("nan")
        return (self.frames - 1) / (self.last_frame - self.first_frame)


class OffscreenTarget:
    """An offscreen EGL framebuffer as a LiveView target (benchmarks and tests)."""

    def __init__(self, size: tuple[int, int]) -> None:
        from myoarm.host.render.offscreen import OffscreenRenderer

        self.renderer = OffscreenRenderer(*size)
        self.ctx = self.renderer.ctx
        self.scene = self.renderer.scene
        self.screen = self.renderer.fbo

    def present(self) -> None:
        self.ctx.finish()

    def read(self) -> np.ndarray:
        raw = self.screen.read(components=3, alignment=1)
        w, h = self.screen.size
        return np.ascontiguousarray(np.frombuffer(raw, np.uint8).reshape(h, w, 3)[::-1])

    def release(self) -> None:
        self.renderer.release()


class LiveWindowViewer(Viewer):
    """A window around a LiveView: the keys and mouse of `myoarm view`, live."""

    def __init__(self, window, arm, estimate, feed, origin: float, env: str,
                 hud: bool = True, scene=None) -> None:
        # not Viewer.__init__: the state (camera, environment, pause) is the LiveView's
        from myoarm.host.render.scene import Scene

        self.window = window
        screen = _Screen(window)
        self.view = LiveView(scene or Scene(window.ctx), screen, window.swap_buffers, arm,
                             estimate, feed, origin, env, hud, read=screen.read)
        self._title = ""
        window.key_event_func = self.on_key
        window.mouse_drag_event_func = self.on_drag
        window.mouse_scroll_event_func = self.on_scroll

    @property
    def camera(self) -> Camera:
        return self.view.camera

    @camera.setter
    def camera(self, value: Camera) -> None:
        self.view.camera = value

    def step(self) -> None:
        self.view.step()
        v = self.view
        title = (f"myoarm live — t = {v.estimate.t:.2f} s — {v.estimate.phase or 'waiting'} — "
                 f"env {v.env}" + (" — paused" if v.paused else "")
                 + (" — finished" if v.finished else ""))
        if title != self._title:
            self.window.title = self._title = title

    def on_key(self, key, action, modifiers) -> None:
        keys = self.window.keys
        if action != keys.ACTION_PRESS:
            return
        env_keys = environment_keys(keys)
        v = self.view
        if key in (keys.ESCAPE, keys.Q):
            self.window.close()
        elif key == keys.SPACE:
            v.paused = not v.paused
        elif key in env_keys and env_keys[key] in v.estimate.names:
            v.env = env_keys[key]
        elif key == keys.NUMBER_0:
            v.env = v.estimate.names[0]
        elif key == keys.G:
            v.ghost = not v.ghost
        elif key == keys.R:
            v.camera = v.default_camera()
