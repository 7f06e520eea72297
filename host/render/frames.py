"""What each rendered frame shows (`Frames`: joint angles, fiber lengths, activations, the ghost
of the commanded pose, stale marks), and its instances in the scene. Frames are built from a
motion or a recording by myoarm.host.animation; the renderer only draws them.
"""


from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from myoarm.host.muscles.estimator import MuscleSample

GHOST_OFFSET = -0.04  # m along x: the ghost stands behind the measured arm (seen from +x)
GHOST_FADE = 0.7  # ghost colour = (1 − fade) · colour + fade · background
STALE_GREY = 0.55  # a stale frame's colours are mixed with this grey …
STALE_MIX = 0.8  # … by this fraction


@dataclass(frozen=True)
class Frames:
    """F frames: t (F,) s, q (F, dof) rad, fiber_length / activation (F, m) (NaN = no state),
    ghost_q (F, dof) rad or None, stale (F,) bool (a log gap: last pose, greyed), source,
    torque (F, dof) N·m from the estimate (NaN = none) or None, flags (F, m) the estimator's
    MuscleFlag bits (drawn as marks, named on the HUD) or None, series the dense samples the
    strip chart plots (host.render.strip_chart.StripSeries) or None."""

    t: np.ndarray
    q: np.ndarray
    fiber_length: np.ndarray
    activation: np.ndarray
    ghost_q: np.ndarray | None
    stale: np.ndarray
    source: str
    torque: np.ndarray | None = None
    flags: np.ndarray | None = None
    series: object = None  # StripSeries

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def hud(self, arm, n: int, env: str, notes: tuple[str, ...] = ()):
        """The HudState of frame n (host.render.hud) in the environment named `env`; `notes`
        extra lines (a replay shown in another environment than recorded says so)."""
        from myoarm.host.render.hud import HudState

        return HudState(t=float(self.t[n]), source=self.source, env=env, notes=tuple(notes),
                        muscle_names=tuple(m.name for m in arm.muscles),
                        activation=np.asarray(self.activation[n], dtype=float),
                        joint_names=tuple(arm.joint_names),
                        torque=None if self.torque is None else self.torque[n],
                        flags=None if self.flags is None else self.flags[n],
                        marks=self.marks)

    @functools.cached_property
    def marks(self) -> tuple[str, ...]:
        """The legend rows of the marks that occur anywhere in these frames: one legend for
        the whole animation, that lists nothing absent."""
        from myoarm.host.render.legend import legend_marks

        return legend_marks(self.activation, self.flags)

    def plot(self, n: int):
        """The strip chart's PlotState at frame n (None without a series)."""
        if self.series is None:
            return None
        from myoarm.host.render.strip_chart import PlotState

        return PlotState(self.series, float(self.t[n]))


@dataclass(frozen=True)
class Frame:
    """One frame drawn from one estimated sample (the live view's): the arm at q (dof,) rad
    with `muscles`' fiber lengths, activations, torques and flags (None: no state yet, the rest
    shape in grey), the ghost at ghost_q (dof,) or None."""

    t: float
    q: np.ndarray
    muscles: MuscleSample | None
    ghost_q: np.ndarray | None
    source: str

    def _muscles(self, arm) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(fiber lengths, activations, flags) (m,); NaN and no flags without a state."""
        s = self.muscles
        if s is None:
            none = np.full(len(arm.muscles), np.nan)
            return none, none, None
        return s.fiber_length, s.activation, s.flags

    def instances(self, arm):
        """FrameInstances of this frame (the ghost, if any, merged in faintly)."""
        from myoarm.host.render.geometry import build_instances

        lm, act, flags = self._muscles(arm)
        if self.ghost_q is None:
            return build_instances(arm, self.q, lm, act, flags=flags)
        # one call for both poses, as frame_instances does
        nm = len(arm.muscles)
        both = build_instances(
            arm, np.stack([self.q, self.ghost_q]), np.stack([lm, np.full(nm, np.nan)]),
            np.stack([act, np.zeros(nm)]),
            flags=None if flags is None else np.stack([flags, np.zeros(nm, flags.dtype)]))
        return _with_ghost(both.frame(0), both.frame(1))

    def hud(self, arm, env: str):
        """The HudState of this frame in the environment named `env` (host.render.hud)."""
        from myoarm.host.render.hud import HudState

        _, act, flags = self._muscles(arm)
        return HudState(t=float(self.t), source=self.source, env=env,
                        muscle_names=tuple(m.name for m in arm.muscles),
                        activation=np.asarray(act, dtype=float),
                        joint_names=tuple(arm.joint_names),
                        torque=None if self.muscles is None else self.muscles.tau, flags=flags)


def frame_instances(arm, frames: Frames):
    """FrameInstances of every frame (leading axis F), the ghost (if any) merged in faintly."""
    from myoarm.host.render.geometry import build_instances

    nf, nm = len(frames), len(arm.muscles)
    q = np.atleast_2d(frames.q)
    lm = np.broadcast_to(frames.fiber_length, (nf, nm))
    act = np.broadcast_to(frames.activation, (nf, nm))
    flags = frames.flags
    ghosted = frames.ghost_q is not None
    if ghosted:  # one call for both poses: building instances costs per call, not per frame
        q = np.concatenate([q, np.atleast_2d(frames.ghost_q)])
        lm = np.concatenate([lm, np.full((nf, nm), np.nan)])
        act = np.concatenate([act, np.zeros((nf, nm))])
        if flags is not None:
            flags = np.concatenate([np.broadcast_to(flags, (nf, nm)),
                                    np.zeros((nf, nm), dtype=np.asarray(flags).dtype)])
    both = build_instances(arm, q, lm, act, flags=flags)
    inst, ghost = _split(both, nf) if ghosted else (both, None)
    if frames.stale.any():  # a log gap: the last measured pose, greyed as a whole
        grey = np.array([STALE_GREY, STALE_GREY, STALE_GREY, 1.0], dtype=np.float32)
        s = frames.stale[:, None, None]

        def greyed(colour):
            return np.where(s, (1 - STALE_MIX) * colour + STALE_MIX * grey, colour).astype(
                np.float32)

        inst = replace(inst, cylinder_colour=greyed(inst.cylinder_colour),
                       sphere_colour=greyed(inst.sphere_colour))
    return inst if ghost is None else _with_ghost(inst, ghost)


def _with_ghost(inst, ghost):
    """`inst` with `ghost`'s instances behind it, faded (one frame or a batch of them)."""
    from myoarm.host.render.scene import BACKGROUND

    bg = np.array([*BACKGROUND, 1.0], dtype=np.float32)

    def fade(colour):
        return ((1.0 - GHOST_FADE) * colour + GHOST_FADE * bg).astype(np.float32)

    def behind(m):
        m = m.copy()
        m[..., 0, 3] += GHOST_OFFSET
        return m

    # the instance axis: (…, n, 4, 4) matrices, (…, n, 4) colours
    return type(inst)(
        cylinders=np.concatenate([inst.cylinders, behind(ghost.cylinders)], axis=-3),
        cylinder_colour=np.concatenate([inst.cylinder_colour, fade(ghost.cylinder_colour)],
                                       axis=-2),
        spheres=np.concatenate([inst.spheres, behind(ghost.spheres)], axis=-3),
        sphere_colour=np.concatenate([inst.sphere_colour, fade(ghost.sphere_colour)], axis=-2),
        bounds=inst.bounds,
        tubes=None if inst.tubes is None or ghost.tubes is None else np.concatenate(
            [inst.tubes, ghost.tubes]),
    )


def _split(inst, nf: int):
    """The first nf frames of a batch and the rest, as two FrameInstances."""
    parts = [(a[:nf], a[nf:]) for a in (inst.cylinders, inst.cylinder_colour, inst.spheres,
                                        inst.sphere_colour)]
    return (type(inst)(*(p[0] for p in parts), bounds=inst.bounds, tubes=inst.tubes),
            type(inst)(*(p[1] for p in parts), bounds=inst.bounds, tubes=inst.tubes))
