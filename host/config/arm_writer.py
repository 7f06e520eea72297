"""An arm file with new muscle parameters, written from the file it came from: the same tables,
keys and comments (tomlkit keeps them), each muscle's fitted values set on the muscle itself,
and a header that says how and from what the file was made."""

from __future__ import annotations

import hashlib

import tomlkit
from tomlkit.items import Table

from myoarm.host.muscles.fitting import FittedMuscle

HEADER_MARK = "# Fitted by `myoarm fit-muscles`"
_FITTED_KEYS = ("optimal_fiber_length_m", "tendon_slack_length_m", "max_isometric_force_n")


def source_digest(text: str) -> str:
    """A short fingerprint of the source file's text (sha256, 12 hex digits)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def _number(x: float) -> float:
    return float(f"{x:.9g}")  # nanometres: far below what the loader or the fit resolve


def _without_old_header(text: str) -> str:
    """A file fitted before keeps its source's text, not the earlier fit's header (the comment
    block on top that starts with HEADER_MARK, up to the first blank line)."""
    lines = text.splitlines(keepends=True)
    if not lines or not lines[0].startswith(HEADER_MARK):
        return text
    n = 0
    while n < len(lines) and lines[n].startswith("#"):
        n += 1
    while n < len(lines) and not lines[n].strip():
        n += 1
    return "".join(lines[n:])


def fitted_arm_text(source_text: str, fitted: list[FittedMuscle], *, name: str,
                    description: str, header: list[str]) -> str:
    """The source arm's TOML with `fitted` muscle values, a new name and description, and
    `header` (comment lines, without "# ") on top."""
    doc = tomlkit.parse(_without_old_header(source_text))
    by_name = {f.name: f for f in fitted}
    for table in doc.get("muscles", []):
        f = by_name.get(str(table["name"]))
        if f is None:
            continue
        values = (f.optimal_fiber_length, f.tendon_slack_length, f.max_isometric_force)
        for key, value in zip(_FITTED_KEYS, values, strict=True):
            table[key] = _number(value)
        lo, hi = f.fiber_range
        item = table["optimal_fiber_length_m"]
        item.comment(f"fitted: l/l0 {lo:.3f}…{hi:.3f} over the range, "
                     f"passive ≤ {f.passive_max:.3f} F0")
        item.trivia.comment_ws = "  "
    defaults = doc.get("muscle_defaults")
    if isinstance(defaults, Table):  # every muscle has its own now: no stale defaults
        for key in _FITTED_KEYS:
            if key in defaults and all(str(t["name"]) in by_name for t in doc["muscles"]):
                del defaults[key]
    doc["name"] = name
    doc["description"] = description
    text = tomlkit.dumps(doc)
    top = "\n".join(f"# {line}".rstrip() for line in header)
    return f"{top}\n{text if text.startswith(chr(10)) else chr(10) + text}"
