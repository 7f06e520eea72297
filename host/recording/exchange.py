"""Motion import and muscle-state export for other tools (docs/formats.md: "Angle CSV input",
"OpenSim `.mot` input", "OpenSim `.sto` output").

- `read_angles_csv`: a plain CSV with the header ``t,q_<J1>,q_<J2>`` (joint names from the arm
  file, in the arm's order; time in s, angles in rad), any rate, possibly uneven; empty fields
  or ``nan`` mark missing angles.
- `read_mot`: an OpenSim ``.mot`` motion: header lines up to ``endheader``, then a tab- or
  space-separated table whose first row names the columns. The ``time`` column and one column
  per moving joint are used; a joint's column is named after the joint (the coordinate) or is
  the coordinate's value path ``/jointset/<J>/<J>/value`` (OpenSim 4's STOFileAdapter), compared
  case-insensitively (other columns are ignored). Angles are degrees when the header says
  ``inDegrees=yes`` (the OpenSim default when absent is taken as yes), radians when ``no``.
- `write_mot`: measured coordinates as an OpenSim motion (degrees, columns named after the
  coordinates of the exported model, docs/formats.md).
- `write_sto`: estimated states as an OpenSim storage file with the exported model's state
  paths: ``/jointset/<J>/<J>/value`` and ``/speed`` (rad, rad/s), ``/forceset/<M>/activation``
  and ``/forceset/<M>/fiber_length`` (m).

Both writers write the header ``<name>``, ``version=1``, ``nRows``, ``nColumns``,
``inDegrees``, ``rowsLeftOut``, ``endheader``, then tab-separated rows, atomically. A value that
does not exist is never made up: by default (``missing="drop"``) its row is left out (the header
counts them), because ``opensim.Storage`` — the GUI and OpenSim's tools — cannot read a NaN in
any spelling and stops at the first; ``missing="nan"`` keeps every row and writes ``NaN``, which
``opensim.TimeSeriesTable`` reads.

Every reading error is an InputError naming the file and, where it applies, line and column.
Times must be finite and strictly increasing.
"""

from __future__ import annotations

import math
import os
from array import array
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from myoarm.host.errors import InputError
from myoarm.host.io.atomic import atomic_write
from myoarm.host.io.limits import MAX_TABLE_BYTES, MAX_TABLE_ROWS, count_lines, input_file
from myoarm.host.model.arm import Arm

HEADER_ALLOWANCE = 1000  # lines of a table that are not samples: the header, blank lines
MAX_MOT_HEADER_LINES = HEADER_ALLOWANCE  # a .mot without 'endheader' by then is none

# (state name in the model, MuscleStates field) per muscle: Millard2012EquilibriumMuscle's
STO_FIELDS: tuple[tuple[str, str], ...] = (
    ("activation", "activation"),
    ("fiber_length", "fiber_length"),
)


def angles_csv_columns(arm: Arm) -> list[str]:
    """The header `read_angles_csv` expects for `arm`."""
    return ["t"] + [f"q_{j}" for j in arm.joint_names]


def _number(path: Path, lineno: int, col: str, text: str) -> float:
    text = text.strip()
    if text == "" and col != "t":
        return math.nan
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{path}: line {lineno}, column {col!r}: {text!r} is not a number") \
            from None
    if math.isinf(v) or (col == "t" and math.isnan(v)):
        raise InputError(f"{path}: line {lineno}, column {col!r}: {text!r} is not finite")
    return v


def _check_time(path: Path, t: np.ndarray, linenos, col: str) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"{path}: line {linenos[i]}, column {col!r}: time {float(t[i])!r} "
                         f"does not increase (previous {float(t[i - 1])!r})")


def _table_lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of an angle CSV or .mot, a line at a time, after the checks of
    docs/formats.md, "Input limits": a regular file of at most MAX_TABLE_BYTES and
    MAX_TABLE_ROWS lines (counted before a row is parsed)."""
    input_file(path, f"{path.suffix or 'table'} file", MAX_TABLE_BYTES)
    lines = count_lines(path)
    if lines > MAX_TABLE_ROWS + HEADER_ALLOWANCE:
        raise InputError(f"{path}: {lines:,} lines; at most {MAX_TABLE_ROWS:,} rows of samples "
                         "(docs/formats.md, \"Input limits\")")
    try:
        with open(path, encoding="utf-8", newline=None) as fh:
            yield from enumerate((line.rstrip("\n") for line in fh), start=1)
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None


def read_angles_csv(path: str | os.PathLike[str], arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """(t (N,) s, q (N, dof) rad, NaN where missing) from a ``t,q_<J>…`` CSV."""
    path = Path(path)
    want = angles_csv_columns(arm)
    lines = _table_lines(path)
    first = next(lines, (1, ""))[1]
    if not first.strip():
        raise InputError(f"{path}: line 1: empty, expected the header {','.join(want)}")
    header = [c.strip() for c in first.lstrip("\ufeff").split(",")]
    if header != want:
        raise InputError(f"{path}: line 1: header {','.join(header)!r} is not "
                         f"{','.join(want)!r} (joint names from the arm file)")
    values, linenos = array("d"), array("q")
    for k, line in lines:
        if not line.strip():
            continue
        fields = line.split(",")
        if len(fields) != len(want):
            raise InputError(f"{path}: line {k}: {len(fields)} values, the header has "
                             f"{len(want)}")
        values.extend(_number(path, k, c, f) for c, f in zip(want, fields, strict=True))
        linenos.append(k)
    data = np.frombuffer(values, dtype=float).reshape(len(linenos), len(want))
    _check_time(path, data[:, 0], linenos, "t")
    return data[:, 0].copy(), data[:, 1:].copy()


def read_mot(path: str | os.PathLike[str], arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """(t (N,) s, q (N, dof) rad) from an OpenSim .mot file (see the module docstring)."""
    path = Path(path)
    lines = _table_lines(path)
    in_degrees = True
    end = None
    for k, line in lines:
        s = line.strip()
        if s.lower() == "endheader":
            end = k
            break
        if s.lower().startswith("indegrees="):
            val = s.split("=", 1)[1].strip().lower()
            if val not in ("yes", "no"):
                raise InputError(f"{path}: line {k + 1}: inDegrees must be yes or no, got "
                                 f"{val!r}")
            in_degrees = val == "yes"
        if k > MAX_MOT_HEADER_LINES:
            break
    if end is None:
        raise InputError(f"{path}: no 'endheader' line: not an OpenSim .mot file")
    names = None
    for k, line in lines:
        if line.strip():
            names, header_line = line.split(), k
            break
    if names is None:
        raise InputError(f"{path}: line {end + 1}: no column-name row after endheader")
    lower = [n.lower() for n in names]
    if "time" not in lower:
        raise InputError(f"{path}: line {header_line}: no 'time' column in {names}")
    index = [lower.index("time")]
    for j in arm.joint_names:
        labels = (j.lower(), f"/jointset/{j}/{j}/value".lower())
        hits = [i for i, n in enumerate(lower) if n in labels]
        if len(hits) != 1:
            what = "no" if not hits else "more than one"
            raise InputError(f"{path}: line {header_line}: {what} column named {j!r} or "
                             f"'/jointset/{j}/{j}/value' (case-insensitive) among {names}")
        index.append(hits[0])
    values, linenos = array("d"), array("q")
    for n, line in lines:
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != len(names):
            raise InputError(f"{path}: line {n}: {len(fields)} values, {len(names)} columns")
        values.extend(_number(path, n, "t" if i == index[0] else names[i], fields[i])
                      for i in index)
        linenos.append(n)
    data = np.frombuffer(values, dtype=float).reshape(len(linenos), len(index))
    _check_time(path, data[:, 0], linenos, names[index[0]])
    q = data[:, 1:].copy()
    if in_degrees:
        q = np.radians(q)
    return data[:, 0].copy(), q


def sto_columns(arm: Arm) -> list[str]:
    """The .sto column labels for `arm`, in file order (the exported model's state paths)."""
    return (["time"]
            + [f"/jointset/{j}/{j}/{v}" for j in arm.joint_names for v in ("value", "speed")]
            + [f"/forceset/{m}/{label}" for m in arm.muscle_names for label, _ in STO_FIELDS])


def mot_columns(arm: Arm) -> list[str]:
    """The .mot column labels for `arm`: time and the coordinates (named after the joints)."""
    return ["time", *arm.joint_names]


MISSING = ("drop", "nan")  # what a row with a missing value becomes


def _storage_text(name: str, columns: list[str], data: np.ndarray, in_degrees: bool,
                  missing: str) -> str:
    if missing not in MISSING:
        raise ValueError(f"missing: expected one of {MISSING}, got {missing!r}")
    left_out = 0
    if missing == "drop":
        whole = np.isfinite(data).all(axis=1)
        left_out = int((~whole).sum())
        data = data[whole]
    lines = [name, "version=1", f"nRows={data.shape[0]}", f"nColumns={len(columns)}",
             f"inDegrees={'yes' if in_degrees else 'no'}", f"rowsLeftOut={left_out}",
             "endheader", "\t".join(columns)]
    lines += ["\t".join("NaN" if v != v else repr(v) for v in row) for row in data.tolist()]
    return "\n".join(lines) + "\n"


def _write(path: str | os.PathLike[str], text: str) -> Path:
    path = Path(path)
    with atomic_write(path, "w", newline="\n") as fh:
        fh.write(text)
    return path


def write_sto(path: str | os.PathLike[str], arm: Arm, states: Any,
              name: str = "myoarm_states", missing: str = "drop") -> Path:
    """Write the estimated states (a MuscleStates) as an OpenSim storage file, atomically."""
    t = np.asarray(states.t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"states.t must be 1-D, got shape {t.shape}")
    n, nm, dof = t.shape[0], len(arm.muscle_names), arm.dof
    coords = [np.asarray(x, dtype=float) for x in (states.q, states.qd)]
    for x in coords:
        if x.shape != (n, dof):
            raise ValueError(f"states.q/qd have shape {x.shape}, expected {(n, dof)}")
    joints = np.stack(coords, axis=2).reshape(n, 2 * dof)
    blocks = []
    for _, field in STO_FIELDS:
        arr = np.asarray(getattr(states, field), dtype=float)
        if arr.shape != (n, nm):
            raise ValueError(f"states.{field} has shape {arr.shape}, expected {(n, nm)}")
        blocks.append(arr)
    muscles = np.stack(blocks, axis=2).reshape(n, nm * len(STO_FIELDS))
    data = np.concatenate([t[:, None], joints, muscles], axis=1)
    return _write(path, _storage_text(name, sto_columns(arm), data, False, missing))


def write_mot(path: str | os.PathLike[str], arm: Arm, t, q,
              name: str = "myoarm_coordinates", missing: str = "drop") -> Path:
    """Write joint angles q (N, dof) rad at times t (N,) s as an OpenSim motion in degrees."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or q.shape != (t.shape[0], arm.dof):
        raise ValueError(f"t {t.shape} and q {q.shape}: expected (N,) and (N, {arm.dof})")
    data = np.concatenate([t[:, None], np.degrees(q)], axis=1)
    return _write(path, _storage_text(name, mot_columns(arm), data, True, missing))
