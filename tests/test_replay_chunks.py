"""`myoarm replay --csv/--sto/--mot` streams the grid in chunks (myoarm.host.replay.pipeline): the
same values as the whole-grid pipeline wherever the seams fall — runs of the filter and
stretches of the estimator across seams, gaps, splits, NaN joints, short runs at a seam — the
same bytes in the files, and a peak memory that does not grow with the input beyond its
compact columns."""

from __future__ import annotations

import dataclasses
import math
import os
import resource
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from myoarm.host.cli.main import main
from myoarm.host.config import load_arm, load_environment
from myoarm.host.errors import InputError
from myoarm.host.motion_estimation.filters import resample_uniform
from myoarm.host.motion_estimation.grid import plan_grid, resample_range
from myoarm.host.muscles.estimator import EstimatorOptions, MuscleStates
from myoarm.host.recording.estimate_csv import write_estimate_csv
from myoarm.host.recording.exchange import write_mot, write_sto
from myoarm.host.replay import pipeline
from myoarm.host.replay.pipeline import replay
from myoarm.host.replay.sources import Source, as_source, load_source

ARM = load_arm("servo-arm")
ENV = load_environment("C")
DEFAULT = EstimatorOptions()
FIELDS = [f.name for f in dataclasses.fields(MuscleStates)]


def source(t, q) -> Source:
    return as_source(Source(path=Path("mem.csv"), kind="csv", joints=("J1", "J2"),
                            t=np.asarray(t, float), q=np.asarray(q, float)), ARM)


def motion(n: int, rate: float = 200.0, seed: int = 0):
    """n samples at `rate` of a smooth motion well inside the range, with jitter."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + rng.uniform(0, 0.2 / rate, n)
    q = np.column_stack([0.2 + 0.4 * np.sin(1.3 * t), 1.0 + 0.3 * np.cos(0.9 * t)])
    return t, q + rng.normal(0, 1e-4, q.shape)


def streamed(src, chunk: int, options=DEFAULT) -> dict[str, np.ndarray]:
    parts = list(pipeline.replay_chunks(ARM, ENV, src, options, chunk=chunk))
    assert all(p.t.size <= chunk for p in parts)
    return {f: np.concatenate([getattr(p, f) for p in parts]) for f in FIELDS}


def assert_same(src, chunk: int, options=DEFAULT) -> None:
    whole, _ = replay(ARM, ENV, src, options=options)
    parts = streamed(src, chunk, options)
    for f in FIELDS:
        # bitwise: the same floats from the same operations on the same samples
        np.testing.assert_array_equal(parts[f], getattr(whole, f), err_msg=f)


def with_holes(t, q):
    """Every case at once: a bridged gap, an unbridged one, a joint missing alone, a split (a
    2 s pause), short runs (of 3 and 9 samples) between gaps."""
    q = q.copy()
    q[40:43, 0] = np.nan  # 15 ms: bridged
    q[100:130, 1] = np.nan  # 150 ms of one joint: not bridged
    q[200:203] = np.nan
    q[206:240] = np.nan  # a 3-sample run between two gaps: NaN after the filter
    q[249:280, 0] = np.nan  # a 9-sample run of J1 (window 17): the largest odd window it holds
    t = t.copy()
    t[300:] += 2.0  # a split
    return t, q


@pytest.mark.parametrize("chunk", [1, 2, 5, 16, 17, 18, 50, 101, 10_000])
def test_chunks_give_the_whole_grids_values(chunk):
    assert_same(source(*with_holes(*motion(420))), chunk)


def test_static_optimisation_carries_its_previous_sample_across_seams():
    # static-opt's geometry looks at sample n - 1 too: CARRY = 2
    options = EstimatorOptions(estimator="static-opt", force_velocity="thesis-eq8")
    for chunk in (1, 3, 37):
        assert_same(source(*with_holes(*motion(300, seed=3))), chunk, options)


@pytest.mark.slow  # millions of rows, or many grids: the whole suite's, not the fast tier's
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_seams_and_gaps_give_the_whole_grids_values(data):
    n = data.draw(st.integers(30, 260), label="samples")
    t, q = motion(n, rate=data.draw(st.sampled_from([50.0, 200.0, 1000.0]), label="rate"),
                  seed=data.draw(st.integers(0, 9), label="seed"))
    for _ in range(data.draw(st.integers(0, 5), label="gaps")):
        a = data.draw(st.integers(0, n - 1))
        length = data.draw(st.integers(1, 40))
        joints = data.draw(st.sampled_from([[0], [1], [0, 1]]))
        q[a:a + length, joints] = np.nan
    for cut in data.draw(st.lists(st.integers(1, n - 1), max_size=2), label="splits"):
        t[cut:] += 1.5
    q[0] = q[-1] = (0.2, 1.0)  # every joint measured somewhere
    chunk = data.draw(st.integers(1, n + 5), label="chunk")
    src = source(t, q)
    try:
        replay(ARM, ENV, src)
    except InputError as err:  # e.g. nothing left to estimate: the stream says the same
        with pytest.raises(InputError, match=re_escape(err)):
            streamed(src, chunk)
        return
    assert_same(src, chunk)


def re_escape(err) -> str:
    import re

    return re.escape(str(err))


@given(data=st.data())
@settings(max_examples=60, deadline=None)
def test_a_range_of_the_grid_is_the_whole_grids_range(data):
    # the grid and its bridging: any [g0, g1) holds the whole grid's floats bitwise
    n = data.draw(st.integers(2, 120))
    t, q = motion(n, rate=data.draw(st.sampled_from([30.0, 200.0])))
    q[data.draw(st.integers(0, n - 1)):][:data.draw(st.integers(0, 10)), 0] = np.nan
    for cut in data.draw(st.lists(st.integers(1, n - 1), max_size=3)):
        t[cut:] += 1.2
    rate, gap = 200.0, 0.05
    t_u, q_u, _ = resample_uniform(t, q, rate, max_gap_s=gap)
    plan = plan_grid(t, rate, 1.0)
    assert plan.total == t_u.size
    g0 = data.draw(st.integers(0, t_u.size - 1))
    g1 = data.draw(st.integers(g0, t_u.size))
    t_r, q_r = resample_range(t, q, plan, g0, g1, gap)
    np.testing.assert_array_equal(t_r, t_u[g0:g1])
    np.testing.assert_array_equal(q_r, q_u[g0:g1])


def test_a_run_just_past_a_seam_is_filtered_as_one():
    # a long run that ends 2 samples after the seam: its last samples use the fit of its last
    # full window, reaching a whole window back across the seam (half a window would not do)
    t, q = motion(200)
    q[102:] = np.nan
    q[150:] = (0.3, 1.1)  # a second run, for the estimator
    assert_same(source(t, q), 100)


def test_files_are_the_whole_grids_bytes(tmp_path, monkeypatch):
    t, q = with_holes(*motion(700, seed=5))
    csv = tmp_path / "in.csv"
    lines = [f"{a!r},{'' if math.isnan(b) else repr(b)},{c!r}" for a, b, c in
             np.column_stack([t, q]).tolist()]
    csv.write_text("t,q_J1,q_J2\n" + "\n".join(lines).replace("nan", "") + "\n")
    whole, _ = replay(ARM, load_environment("B"), as_source(
        Source(path=csv, kind="csv", joints=("J1", "J2"), t=t, q=q), ARM))
    for missing in ("drop", "nan"):
        ref = {"csv": write_estimate_csv(tmp_path / f"ref-{missing}.csv", ARM, whole),
               "sto": write_sto(tmp_path / f"ref-{missing}.sto", ARM, whole, missing=missing),
               "mot": write_mot(tmp_path / f"ref-{missing}.mot", ARM, whole.t, whole.q,
                                missing=missing)}
        monkeypatch.setattr(pipeline, "CHUNK_SAMPLES", 64)
        out = {k: tmp_path / f"out-{missing}.{k}" for k in ref}
        assert main(["replay", str(csv), "--env", "B", "--missing", missing,
                     *(x for k, p in out.items() for x in (f"--{k}", str(p)))]) == 0
        for k in ref:
            assert out[k].read_bytes() == ref[k].read_bytes(), k
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_an_error_in_a_later_chunk_leaves_no_file(tmp_path, monkeypatch, capsys):
    t, q = motion(600)
    q[500:520, 0] = 3.0  # beyond the stop, after two chunks were written
    src = tmp_path / "far.csv"
    src.write_text("t,q_J1,q_J2\n" + "".join(f"{a!r},{b!r},{c!r}\n"
                                               for a, b, c in np.column_stack([t, q]).tolist()))
    with pytest.raises(InputError) as whole:
        replay(ARM, ENV, load_source(src, ARM))
    monkeypatch.setattr(pipeline, "CHUNK_SAMPLES", 200)
    assert main(["replay", str(src), "--env", "C", "--csv", str(tmp_path / "o.csv"),
                 "--sto", str(tmp_path / "o.sto")]) == 2
    err = capsys.readouterr().err
    assert str(whole.value) in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.csv"]  # no output, no temp


# ---------------------------------------------------------------------------------- memory

CHILD = """
import resource, sys
from myoarm.host.cli.main import main
status = main(sys.argv[1:])
print("maxrss_kb", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
sys.exit(status)
"""


def peak_rss_mb(argv: list[str], cache: Path, cap: int = 2 << 30) -> float:
    """`myoarm ARGV` in a child capped at `cap` bytes of address space, with numba's cache in
    the folder `cache`: its peak RSS in MB."""
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    proc = subprocess.run([sys.executable, "-c", CHILD, *argv], capture_output=True, text=True,
                          timeout=900, preexec_fn=limit, env=env)
    assert proc.returncode == 0, proc.stderr
    return int(proc.stderr.split("maxrss_kb")[-1]) / 1024


def angle_csv(path: Path, n: int) -> Path:
    t = np.arange(n) / 200.0
    data = np.column_stack([t, 0.2 + 0.3 * np.sin(t), 1.0 + 0.3 * np.cos(0.7 * t)])
    np.savetxt(path, data, fmt=["%.3f", "%.6f", "%.6f"], delimiter=",", header="t,q_J1,q_J2",
               comments="")
    return path


@pytest.mark.slow  # millions of rows, or many grids: the whole suite's, not the fast tier's
def test_peak_memory_does_not_grow_with_the_input(tmp_path):
    # 0.5 M and 1.25 M rows through the stream and the .sto writer. Below ≈ 0.4 M rows the peak
    # still climbs to its plateau (the reader's and the stream's buffers filling: 344 MB at 0.1 M
    # rows, 498 at 0.4 M, 513 at 0.8 M, 545 at 2 M), so both sizes are past it; from there the
    # peak grows by the 0.75 M rows' compact columns (24 bytes a row, 18 MB) and little more,
    # plus an allocator effect of up to ≈ 20 MB seen inside the whole suite with the other
    # worker busy; a whole-grid replay grows by ≈ 2 kB a row (1.5 GB). The bound leaves room for
    # that effect: it catches a grid held whole, not one more copy of the columns
    # a kernel numba compiles inside a measured run costs ≈ 90 MB there, so the children get a
    # cache of their own (no other worker rewrites its index), filled by a small run first
    cache = tmp_path / "numba-cache"
    small = angle_csv(tmp_path / "warm.csv", 2_000)
    peak_rss_mb(["replay", str(small), "--sto", str(tmp_path / "warm.sto")], cache)
    peaks = {}
    for n in (500_000, 1_250_000):
        src = angle_csv(tmp_path / f"a{n}.csv", n)
        out = tmp_path / f"o{n}.sto"
        peaks[n] = peak_rss_mb(["replay", str(src), "--sto", str(out)], cache)
        with open(out) as fh:
            rows = sum(1 for _ in fh) - 8
        assert n - 1 <= rows <= n  # the grid's last sample may round below the last time
        out.unlink()
    columns_mb = 750_000 * 3 * 8 / 1e6
    assert peaks[1_250_000] - peaks[500_000] < 2.0 * columns_mb + 20, peaks


@pytest.mark.slow  # millions of rows, or many grids: the whole suite's, not the fast tier's
def test_the_estimate_csv_writer_keeps_memory_flat(tmp_path, monkeypatch):
    # the CSV writer (the slowest, so in process and small): 4 × the rows, the same peak
    monkeypatch.setattr(pipeline, "CHUNK_SAMPLES", 5_000)
    peaks = {}
    for n in (20_000, 80_000):
        src = source(*motion(n))
        tracemalloc.start()
        pipeline.stream_replay(ARM, ENV, src, csv=tmp_path / f"e{n}.csv")
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peaks[80_000] < 1.2 * peaks[20_000], peaks
