"""Is there a screen to open a window on? One check for every command that may open one."""

from __future__ import annotations

import os

DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY")


def has_display() -> bool:
    """True when an X server or a Wayland compositor is named in the environment."""
    return any(os.environ.get(name) for name in DISPLAY_VARIABLES)


def no_display_message(window: str, instead: str) -> str:
    """The one-line error of a command that needs a window and has no display: `window` says
    which window, `instead` what to do without one (besides a virtual X server)."""
    return (f"no display for {window} (DISPLAY is unset): {instead}, or run under a virtual X "
            "server, e.g. 'xvfb-run -a myoarm …'")
