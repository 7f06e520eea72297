"""Reading a myoarm-log/1 file, also one cut at any byte (format: docs/formats.md, "Live log")."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from myoarm.host.recording.metadata import MetadataError, RunMetadata
from myoarm.host.recording.schema import (
    BUS_ERROR_KINDS,
    FORMAT,
    MAGIC,
    PER_JOINT_FIELDS,
    LogFormatError,
)


@dataclass(frozen=True)
class Cycles:
    """The cycle records as arrays: N cycles, dof joints (metadata.joints order)."""

    t: np.ndarray  # (N,) s
    cycle: np.ndarray  # (N,) int
    phase: np.ndarray  # (N,) str
    cmd_q: np.ndarray  # (N, dof) rad
    q: np.ndarray  # (N, dof) rad, NaN where missing
    qd: np.ndarray  # (N, dof) rad/s, NaN where missing
    cur: np.ndarray  # (N, dof) A or fraction of stall, NaN where missing
    missing: np.ndarray  # (N, dof) bool
    retries: np.ndarray  # (N,) int
    overrun: np.ndarray  # (N,) bool
    bus_errors: dict[str, np.ndarray]  # kind → (N,) int, cumulative

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class Log:
    path: Path
    format: str
    columns: dict[str, Any]  # the file's own description of the cycle fields
    metadata: RunMetadata
    joints: tuple[str, ...]
    cycles: Cycles
    summary: dict[str, Any] | None  # None when the run wrote none
    truncated: bool  # the last line is incomplete or the summary is missing
    truncation: str  # why it is truncated ("" when not)


def recorded_arm(metadata: RunMetadata):
    """The arm a live log was recorded with: its file when it is still there, else the copy of
    its text the log carries (a log from another machine); the thesis arm without either."""
    from myoarm.host.config import DEFAULT_ARM, load_arm

    rec = metadata.arm
    if rec is None or rec.path is None and rec.toml is None:
        return load_arm(DEFAULT_ARM)
    if rec.toml is not None and (rec.path is None or not Path(rec.path).is_file()):
        return load_arm(rec.path or f"<arm recorded in the log: {rec.name}>", text=rec.toml)
    return load_arm(rec.path)


def _header(path: Path, raw: bytes) -> dict[str, Any]:
    try:
        obj = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        obj = None
    if not isinstance(obj, dict) or "format" not in obj:
        raise LogFormatError(path, 1, f'not a myoarm log: expected a {{"format": "{FORMAT}", '
                             '…} header')
    if obj["format"] != FORMAT:
        raise LogFormatError(path, 1, f"format {obj['format']!r} is not {FORMAT!r}")
    meta = obj.get("metadata")
    joints = meta.get("joints") if isinstance(meta, dict) else None
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise LogFormatError(path, 1, "the header's metadata has no 'joints' list of names")
    try:
        obj["metadata"] = RunMetadata.from_json(meta)
    except MetadataError as err:
        raise LogFormatError(path, 1, str(err)) from None
    if not isinstance(obj.get("columns", {}), dict):
        raise LogFormatError(path, 1, "the header's 'columns' is not an object")
    return obj


def _cycle(obj: dict[str, Any], dof: int) -> tuple:
    """The fields of one cycle record, checked; ValueError/KeyError/TypeError otherwise."""
    per = []
    for name in PER_JOINT_FIELDS:
        values = obj[name]
        if not isinstance(values, list) or len(values) != dof:
            raise ValueError(f"{name!r} is not a list of {dof} values")
        kinds = bool if name == "missing" else (int, float, type(None))
        if not all(isinstance(v, kinds) for v in values):
            raise ValueError(f"{name!r} holds a value that is not a number or null")
        per.append(values)
    t = obj["t"]
    errors = obj["bus_errors"]
    if not isinstance(t, int | float) or not isinstance(errors, dict):
        raise ValueError("'t' is not a number or 'bus_errors' not an object")
    return (float(t), int(obj["cycle"]), str(obj["phase"]), *per, int(obj["retries"]),
            bool(obj["overrun"]), errors)


def read_log(path: str | os.PathLike[str]) -> Log:
    """Load a log written by LogWriter, also one cut at any byte (format: host/recording/log.py)."""
    path = Path(path)
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a complete line
    why = ""
    if not lines:  # no complete line: at most a partial header
        if not (MAGIC.startswith(tail) or tail.startswith(MAGIC)):
            raise LogFormatError(path, 1, f'not a myoarm log: it does not start with {{"format":'
                                 f'"{FORMAT}"')
        try:
            header = _header(path, tail)
            lines, tail = [tail], b""
        except LogFormatError:
            return Log(path, FORMAT, {}, RunMetadata(joints=()), (), _arrays([], 0), None, True,
                       f"cut inside the header ({len(tail)} bytes)")
        why = "the header line is not ended"
    else:
        header = _header(path, lines[0])
    meta = header["metadata"]
    joints = meta.joints
    dof = len(joints)
    rows: list[tuple] = []
    summary = None
    candidates = [(i + 2, raw, True) for i, raw in enumerate(lines[1:])]
    if tail:
        candidates.append((len(lines) + 1, tail, False))
    for lineno, raw, complete in candidates:
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw.decode("utf-8"))
            if summary is not None:
                raise LogFormatError(path, lineno, "a record after the summary line")
            if isinstance(obj, dict) and set(obj) == {"summary"}:
                if not isinstance(obj["summary"], dict):
                    raise ValueError("'summary' is not an object")
                summary = obj["summary"]
            elif isinstance(obj, dict):
                rows.append(_cycle(obj, dof))
            else:
                raise ValueError("not a JSON object")
        except LogFormatError:
            raise
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError,
                ValueError) as err:
            if not complete:  # the line being written when the file was cut
                why = f"line {lineno} is incomplete ({len(raw)} bytes), dropped"
                break
            detail = f"missing field {err}" if isinstance(err, KeyError) else str(err)
            raise LogFormatError(path, lineno, f"not a cycle record: {detail}") from None
        else:
            if not complete:
                why = f"line {lineno} is complete but not ended"
    if not why and summary is None:
        why = "no summary line: the run did not end normally"
    return Log(path, header["format"], header.get("columns", {}), meta, joints,
               _arrays(rows, dof), summary, bool(why), why)


def _arrays(rows: list[tuple], dof: int) -> Cycles:
    n = len(rows)
    cols = list(zip(*rows, strict=True)) if rows else [()] * 11

    def per_joint(k: int) -> np.ndarray:  # None → NaN by numpy's float conversion
        return np.array(cols[k], dtype=np.float64).reshape(n, dof)

    kinds = list(BUS_ERROR_KINDS)
    for errors in cols[10]:
        kinds += [k for k in errors if k not in kinds]
    return Cycles(
        t=np.array(cols[0], dtype=np.float64),
        cycle=np.array(cols[1], dtype=np.int64),
        phase=np.array(cols[2], dtype=str),
        cmd_q=per_joint(3), q=per_joint(4), qd=per_joint(5), cur=per_joint(6),
        missing=np.array(cols[7], dtype=bool).reshape(n, dof),
        retries=np.array(cols[8], dtype=np.int64),
        overrun=np.array(cols[9], dtype=bool),
        bus_errors={k: np.array([int(e.get(k, 0)) for e in cols[10]], dtype=np.int64)
                    for k in kinds},
    )
