"""Synthetic crowds as a user's own data: CSV files of ``frame,id,x,y`` in metres at 2.5 Hz and a spec.

    python benchmarks/crowds.py OUT --walkers 1280 --seconds 600 [--files 1] [--seed 0] [--side 60]
    python benchmarks/crowds.py OUT --density          # the figures of issue #30 (goal 3), timed

A crowd keeps ``walkers`` people alive at every instant: each of ``walkers`` slots holds one walker
after another, each walking a straight line with a little noise for 40 to 120 samples (16 to 48 s)
inside a ``side`` x ``side`` m square (fixed, so more walkers is a denser crowd); a finished
walker's slot goes to a new one (a new id) at the next sample. Every (walker, sample) is one row, so
the rows are ``walkers x seconds x 2.5``. Positions have 2 decimals, as the ETH/UCY text files, so
equal distances (ties in the neighbour order) occur. The rows are written in frame order, split
over ``files`` files of consecutive frame ranges (one scene each). ``OUT/crowd.toml`` is the spec
(``kind = "time"`` split 6:2:2, ``docs/own-data.md``); the split is ``crowd-time``, its fold
``crowd``.

``--density`` builds the issue's two crowds of equal rows (20 walkers x 38,400 s and 1,280 walkers
x 600 s), runs ``trajprep ingest --spec``, ``export --phases test --variants meter-nocontext`` and
``eval baselines`` on each as a user would (whole processes: wall time and peak RSS), then times
windows, prompt sets, labels and record assembly in-process, and prints a markdown table with
``/proc/loadavg``.

``make_crowd`` is the library function (``tests/`` and other benchmarks import it).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

RATE_HZ = 2.5
MIN_LIFE, MAX_LIFE = 40, 120  # samples a walker lives (both ends included): 16 to 48 s


@dataclass(frozen=True)
class Crowd:
    """What :func:`make_crowd` wrote."""

    spec: Path          # OUT/crowd.toml
    files: list[Path]   # the CSV files, in frame order
    rows: int
    walkers_total: int  # distinct ids


def crowd_rows(walkers: int, frames: int, *, seed: int = 0, side: float = 60.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame, id, xy) of a crowd of ``walkers`` alive at each of ``frames`` samples, in (frame, id) order."""
    rng = np.random.default_rng(seed)
    # lives per slot: enough to cover the frames (each at least MIN_LIFE long)
    per_slot = frames // MIN_LIFE + 2
    life = rng.integers(MIN_LIFE, MAX_LIFE + 1, size=(walkers, per_slot))
    # a random phase so the slots do not all change walker at frame 0
    start = np.cumsum(life, axis=1) - life - rng.integers(0, MAX_LIFE, size=(walkers, 1))
    end = start + life
    alive = (end > 0) & (start < frames)
    slot, k = np.nonzero(alive)
    start, end = np.maximum(start[slot, k], 0), np.minimum(end[slot, k], frames)
    n_life = slot.size
    ids = np.arange(n_life, dtype=np.int64)  # one id per life, numbered in (slot, life) order
    length = end - start
    speed = rng.normal(1.3, 0.25, size=n_life).clip(0.1, 2.5) / RATE_HZ  # metres per sample
    heading = rng.uniform(-np.pi, np.pi, size=n_life)
    origin = rng.uniform(0.0, side, size=(n_life, 2))
    # rows of every life: sample index within the life
    row_life = np.repeat(np.arange(n_life), length)
    step = np.arange(row_life.size) - np.repeat(np.cumsum(length) - length, length)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = origin[row_life] + (step * speed[row_life])[:, None] * direction[row_life]
    xy += rng.normal(0.0, 0.03, size=xy.shape)
    frame = start[row_life] + step
    order = np.lexsort((ids[row_life], frame))
    return frame[order].astype(np.int64), ids[row_life][order], np.round(xy[order], 2)


SPEC = """# benchmarks/crowds.py: a synthetic crowd of {walkers} walkers alive at once, {seconds:g} s at 2.5 Hz
name = "crowd"
description = "synthetic crowd, {walkers} walkers alive, {seconds:g} s"
frame_rate = 2.5
frame_step = 1
units = "m"

[format]
delimiter = "comma"
header = true

[columns]
frame = "frame"
agent = "id"
x = "x"
y = "y"

[[files]]
glob = "crowd-*.csv"

[splits.time]
kind = "time"
ratios = [0.6, 0.2, 0.2]
"""


def make_crowd(out: Path, walkers: int, seconds: float, *, files: int = 1, seed: int = 0, side: float = 60.0) -> Crowd:
    """Write the crowd's CSV files ``OUT/crowd-NNNN.csv`` and its spec ``OUT/crowd.toml``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = int(round(seconds * RATE_HZ))
    frame, ids, xy = crowd_rows(walkers, frames, seed=seed, side=side)
    cuts = np.searchsorted(frame, np.linspace(0, frames, files + 1).round().astype(np.int64))
    paths = []
    for i in range(files):
        lo, hi = cuts[i], cuts[i + 1]
        path = out / f"crowd-{i:04d}.csv"
        table = pl.DataFrame({"frame": frame[lo:hi], "id": ids[lo:hi], "x": xy[lo:hi, 0], "y": xy[lo:hi, 1]})
        table.write_csv(path, float_precision=2)
        paths.append(path)
    spec = out / "crowd.toml"
    spec.write_text(SPEC.format(walkers=walkers, seconds=seconds))
    return Crowd(spec, paths, int(frame.size), int(np.unique(ids).size))


def loadavg() -> str:
    """The 1, 5 and 15 minute load averages, as /proc/loadavg gives them."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def timed(cmd: list[str]) -> tuple[float, int]:
    """Wall seconds and peak RSS (MiB) of one trajprep command, run as a user runs it."""
    t0 = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "trajprep", *cmd], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)  # this child's own rusage (RUSAGE_CHILDREN is a running max)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise SystemExit(f"trajprep {' '.join(cmd)}: exit {child.returncode}")
    return time.perf_counter() - t0, usage.ru_maxrss // 1024


def stage_times(store_root: Path) -> dict[str, float]:
    """In-process seconds of the test phase's windows, prompt sets, labels and record assembly."""
    from labels import compute_labels
    from trajprep.store import TrackStore
    from trajprep.windows import phase_prompts, phase_windows

    store = TrackStore.open(store_root)
    t0 = time.perf_counter()
    windows = phase_windows(store, "crowd-time", "crowd", "test")
    t1 = time.perf_counter()
    prompts = phase_prompts(windows, train=False)
    t2 = time.perf_counter()
    compute_labels(windows, prompts)
    t3 = time.perf_counter()
    return {"targets": windows.num_peds, "windows": t1 - t0, "prompt sets": t2 - t1, "labels": t3 - t2}


def density(work: Path, cases: list[tuple[int, float]]) -> None:
    rows = []
    for walkers, seconds in cases:
        d = work / f"c{walkers}x{seconds:g}"
        crowd = make_crowd(d / "data", walkers, seconds)
        store, corpus = d / "store", d / "corpus"
        ingest = timed(["ingest", "--spec", str(crowd.spec), "--data", str(d / "data"), "--out", str(store)])
        load_e = loadavg()
        export = timed(["export", "--store", str(store), "--split", "crowd-time", "--phases", "test",
                        "--variants", "meter-nocontext", "--out", str(corpus), "--quiet"])
        base = timed(["eval", "baselines", "--store", str(store), "--split", "crowd-time"])
        st = stage_times(store)
        rows.append((walkers, seconds, crowd.rows, st, ingest, export, base, load_e))
    print("| walkers alive × seconds | rows | test targets | ingest | export test | µs / target | baselines | windows | prompt sets | labels | load (1/5/15 min) |")
    print("|---|---:|---:|---|---|---:|---|---:|---:|---:|---|")
    for walkers, seconds, n, st, ingest, export, base, load_e in rows:
        per = export[0] / st["targets"] * 1e6
        print(f"| {walkers:,} × {seconds:,g} | {n:,} | {st['targets']:,} | {ingest[0]:.2f} s, {ingest[1]:,} MiB | {export[0]:.2f} s, {export[1]:,} MiB "
              f"| {per:.1f} | {base[0]:.2f} s | {st['windows']:.2f} s | {st['prompt sets']:.2f} s | {st['labels']:.2f} s | {load_e} |")
    if len(rows) == 2:
        per = [r[5][0] / r[3]["targets"] for r in rows]
        print(f"\nexport per target, dense / sparse: {per[1] / per[0]:.2f}x (goal <= 1.5x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, nargs="?", default=None, help="folder for the CSV files and crowd.toml")
    parser.add_argument("--walkers", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--files", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--side", type=float, default=60.0, help="side of the square the crowd walks in, metres")
    parser.add_argument("--density", action="store_true", help="time the issue's sparse and dense crowds end to end")
    args = parser.parse_args()
    if args.density:
        with tempfile.TemporaryDirectory(dir=args.out) as tmp:
            density(Path(tmp), [(20, 38_400.0), (1_280, 600.0)])
        return
    if args.out is None:
        parser.error("OUT is required without --density")
    crowd = make_crowd(args.out, args.walkers, args.seconds, files=args.files, seed=args.seed, side=args.side)
    print(f"{crowd.rows:,} rows, {crowd.walkers_total:,} walkers, {len(crowd.files)} files; spec {crowd.spec}")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
