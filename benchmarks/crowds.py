"""Synthetic crowds as a user's own data: CSV files of ``frame,id,x,y`` in metres at 2.5 Hz and a spec.

    python benchmarks/crowds.py OUT --walkers 1280 --seconds 600 [--files 1] [--seed 0] [--side 60]
    python benchmarks/crowds.py OUT --density          # the figures of issue #30 (goal 3), timed
    python benchmarks/crowds.py --prompts              # prompt sets per target: full sort vs k-d tree, by window size
    python benchmarks/crowds.py [TMP] --scale 1,4,16,64    # goal 2: 781,250 x N rows through ingest, label, export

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

``--prompts`` times the two neighbour paths of :func:`trajprep.windows.prompt_sets` (the paper's full
distance sort, the k-d tree) on windows of 16 to 1,024 walkers at the dense crowd's density, in CPU
microseconds per target: where they cross is ``trajprep.windows.TREE_MIN_PEDS``.

``make_crowd`` is the library function (``tests/`` and other benchmarks import it).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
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


def _lives(walkers: int, frames: int, rng: np.random.Generator, side: float) -> tuple[np.ndarray, ...]:
    """(start, end, speed, heading, origin) of every walker's life, ids in (slot, life) order."""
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
    speed = rng.normal(1.3, 0.25, size=n_life).clip(0.1, 2.5) / RATE_HZ  # metres per sample
    heading = rng.uniform(-np.pi, np.pi, size=n_life)
    origin = rng.uniform(0.0, side, size=(n_life, 2))
    return start, end, speed, heading, origin


def _rows(lives: tuple[np.ndarray, ...], which: np.ndarray, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame, id, xy) of lives ``which`` over frames ``lo:hi`` (each), in (frame, id) order."""
    start, _, speed, heading, origin = lives
    length = hi - lo
    row_life = np.repeat(which, length)
    # sample index within the life
    step = np.repeat(lo - start[which], length) + np.arange(row_life.size) - np.repeat(np.cumsum(length) - length, length)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = origin[row_life] + (step * speed[row_life])[:, None] * direction[row_life]
    xy += rng.normal(0.0, 0.03, size=xy.shape)
    frame = start[row_life] + step
    order = np.lexsort((row_life, frame))
    return frame[order].astype(np.int64), row_life[order].astype(np.int64), np.round(xy[order], 2)


def crowd_rows(walkers: int, frames: int, *, seed: int = 0, side: float = 60.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame, id, xy) of a crowd of ``walkers`` alive at each of ``frames`` samples, in (frame, id) order."""
    rng = np.random.default_rng(seed)
    lives = _lives(walkers, frames, rng, side)
    start, end = lives[0], lives[1]
    return _rows(lives, np.arange(start.size), start, end, rng)


def crowd_chunks(walkers: int, frames: int, cuts: np.ndarray, *, seed: int = 0, side: float = 60.0) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The rows of a crowd like :func:`crowd_rows`'s (same lives and ids; other noise draws), one
    frame range ``cuts[c] : cuts[c + 1]`` at a time, so a crowd of any size is written in bounded
    memory (~100 bytes per row of a range)."""
    rng = np.random.default_rng(seed)
    lives = _lives(walkers, frames, rng, side)
    start, end = lives[0], lives[1]
    by_start = np.argsort(start, kind="stable")
    for c, (f0, f1) in enumerate(zip(cuts[:-1], cuts[1:])):
        # lives that start before f1 (a prefix of by_start) and end after f0
        first = by_start[: np.searchsorted(start[by_start], f1)]
        which = np.sort(first[end[first] > f0])
        yield _rows(lives, which, np.maximum(start[which], f0), np.minimum(end[which], f1), np.random.default_rng([seed, 1, c]))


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


def make_crowd(out: Path, walkers: int, seconds: float, *, files: int = 1, seed: int = 0, side: float = 60.0,
               chunk_frames: int | None = None) -> Crowd:
    """Write the crowd's CSV files ``OUT/crowd-NNNN.csv`` (consecutive frame ranges) and its spec
    ``OUT/crowd.toml``. With ``chunk_frames`` the rows are made and appended that many frames at a
    time (:func:`crowd_chunks`: any size in bounded memory, other noise than the default's)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = int(round(seconds * RATE_HZ))
    file_cuts = np.linspace(0, frames, files + 1).round().astype(np.int64)
    paths = [out / f"crowd-{i:04d}.csv" for i in range(files)]
    rows, ids_seen = 0, 0
    if chunk_frames is None:
        frame, ids, xy = crowd_rows(walkers, frames, seed=seed, side=side)
        cuts = np.searchsorted(frame, file_cuts)
        for i, path in enumerate(paths):
            lo, hi = cuts[i], cuts[i + 1]
            pl.DataFrame({"frame": frame[lo:hi], "id": ids[lo:hi], "x": xy[lo:hi, 0], "y": xy[lo:hi, 1]}).write_csv(path, float_precision=2)
        rows, ids_seen = int(frame.size), int(np.unique(ids).size)
    else:
        cuts = np.union1d(file_cuts, np.arange(0, frames, chunk_frames))
        file_of = np.searchsorted(file_cuts, cuts[:-1], side="right") - 1  # the file each range goes to
        handles = {}
        try:
            for c, (frame, ids, xy) in enumerate(crowd_chunks(walkers, frames, cuts, seed=seed, side=side)):
                i = int(file_of[c])
                first = i not in handles
                if first:
                    handles[i] = open(paths[i], "wb")
                table = pl.DataFrame({"frame": frame, "id": ids, "x": xy[:, 0], "y": xy[:, 1]})
                table.write_csv(handles[i], include_header=first, float_precision=2)
                rows += int(frame.size)
                ids_seen = max(ids_seen, int(ids.max()) + 1 if ids.size else 0)
        finally:
            for h in handles.values():
                h.close()
        for path in paths:  # a file whose frame range held no row still gets its header
            if not path.exists():
                pl.DataFrame({"frame": [], "id": [], "x": [], "y": []}, schema={"frame": pl.Int64, "id": pl.Int64, "x": pl.Float64, "y": pl.Float64}).write_csv(path)
    spec = out / "crowd.toml"
    spec.write_text(SPEC.format(walkers=walkers, seconds=seconds))
    return Crowd(spec, paths, rows, ids_seen)


def loadavg() -> str:
    """The 1, 5 and 15 minute load averages, as /proc/loadavg gives them."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def timed(cmd: list[str]) -> tuple[float, int, float]:
    """Wall seconds, peak RSS (MiB) and CPU seconds (user + system) of one trajprep command, run as
    a user runs it. On a loaded machine the CPU seconds compare better than the wall time."""
    t0 = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "trajprep", *cmd], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)  # this child's own rusage (RUSAGE_CHILDREN is a running max)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise SystemExit(f"trajprep {' '.join(cmd)}: exit {child.returncode}")
    return time.perf_counter() - t0, usage.ru_maxrss // 1024, usage.ru_utime + usage.ru_stime


def stage_times(store_root: Path) -> dict[str, float]:
    """In-process wall and CPU seconds of the test phase's windows, prompt sets and labels."""
    from labels import compute_labels
    from trajprep.store import TrackStore
    from trajprep.windows import phase_prompts, phase_windows

    store = TrackStore.open(store_root)
    clocks = [(time.perf_counter(), time.process_time())]
    windows = phase_windows(store, "crowd-time", "crowd", "test")
    clocks.append((time.perf_counter(), time.process_time()))
    prompts = phase_prompts(windows, train=False)
    clocks.append((time.perf_counter(), time.process_time()))
    compute_labels(windows, prompts)
    clocks.append((time.perf_counter(), time.process_time()))
    out: dict[str, float] = {"targets": windows.num_peds, "mean walkers per window": float(windows.n_ped.mean())}
    for name, (w0, c0), (w1, c1) in zip(("windows", "prompt sets", "labels"), clocks, clocks[1:]):
        out[name], out[name + " cpu"] = w1 - w0, c1 - c0
    return out


def density(work: Path, cases: list[tuple[int, float]], repeat: int = 3) -> None:
    """Ingest each crowd (a no-op when ``work`` already holds it), then export its test phase
    ``repeat`` times, the crowds alternating so that both see the same load; medians."""
    stores, made = [], []
    for walkers, seconds in cases:
        d = work / f"c{walkers}x{seconds:g}"
        crowd = make_crowd(d / "data", walkers, seconds)
        if (d / "store" / "manifest.json").exists():
            # a store this benchmark built before: its ingest time is not measured again (a no-op
            # re-ingest still hashes the inputs)
            ingest = (float("nan"), 0, float("nan"))
        else:
            ingest = timed(["ingest", "--spec", str(crowd.spec), "--data", str(d / "data"), "--out", str(d / "store")])
        stores.append(d)
        made.append((crowd, ingest))
    exports: list[list[tuple[float, int, float]]] = [[] for _ in cases]
    loads = []
    for r in range(repeat):
        for i, d in enumerate(stores):
            corpus = d / f"corpus-{r}"
            loads.append(loadavg())
            exports[i].append(timed(["export", "--store", str(d / "store"), "--split", "crowd-time", "--phases", "test",
                                     "--variants", "meter-nocontext", "--out", str(corpus), "--quiet"]))
            subprocess.run(["rm", "-rf", str(corpus)], check=True)  # the corpus this run wrote
    rows = []
    for (walkers, seconds), d, (crowd, ingest), ex in zip(cases, stores, made, exports):
        base = timed(["eval", "baselines", "--store", str(d / "store"), "--split", "crowd-time"])
        st = stage_times(d / "store")
        wall = float(np.median([e[0] for e in ex]))
        cpu = float(np.median([e[2] for e in ex]))
        rss = max(e[1] for e in ex)
        rows.append((walkers, seconds, crowd.rows, st, ingest, wall, cpu, rss, base))
    print(f"export medians of {repeat}, crowds alternating; load (1/5/15 min) before each export: {'; '.join(loads)}\n")
    print("| walkers alive × seconds | rows | test targets | walkers / window | ingest | export test: wall, CPU, peak RSS | µs / target wall, CPU "
          "| baselines | windows | prompt sets | labels (wall / CPU) |")
    print("|---|---:|---:|---:|---|---|---|---|---|---|---|")
    for walkers, seconds, n, st, ingest, wall, cpu, rss, base in rows:
        t = st["targets"]
        ing = "store re-used" if ingest[0] != ingest[0] else f"{ingest[0]:.2f} s, {ingest[1]:,} MiB"
        print(f"| {walkers:,} × {seconds:,g} | {n:,} | {t:,} | {st['mean walkers per window']:.0f} | {ing} "
              f"| {wall:.2f} s, {cpu:.2f} s, {rss:,} MiB | {wall / t * 1e6:.1f}, {cpu / t * 1e6:.1f} | {base[0]:.2f} s "
              f"| {st['windows']:.2f} / {st['windows cpu']:.2f} s | {st['prompt sets']:.2f} / {st['prompt sets cpu']:.2f} s "
              f"| {st['labels']:.2f} / {st['labels cpu']:.2f} s |")
    if len(rows) == 2:
        (_, _, _, s0, _, w0, c0, *_), (_, _, _, s1, _, w1, c1, *_) = rows
        t0, t1 = s0["targets"], s1["targets"]
        print(f"\nexport per target, dense / sparse: wall {(w1 / t1) / (w0 / t0):.2f}x, CPU {(c1 / t1) / (c0 / t0):.2f}x (goal <= 1.5x); load now {loadavg()}")


def prompt_paths(sizes: tuple[int, ...] = (16, 32, 48, 64, 96, 128, 256, 1024), targets: int = 60_000, repeat: int = 3) -> None:
    """CPU µs per target of the full-sort and the k-d tree prompt sets, by window size (best of ``repeat``)."""
    from trajprep import windows as tw

    rng = np.random.default_rng(0)
    print(f"load {loadavg()}")
    print("| walkers per window | full sort µs / target | k-d tree µs / target |")
    print("|---:|---:|---:|")
    for n in sizes:
        count = max(1, targets // n)
        side = 60.0 * np.sqrt(n / 1280)  # the dense crowd's 1,280 walkers per 60 x 60 m
        pos = np.round(rng.uniform(0, side, size=(count * n, 2)), 2).astype(np.float32)
        offsets = np.arange(count + 1, dtype=np.int64) * n
        paths = {
            "dense": lambda: tw._nearest_dense(pos.reshape(count, n, 2), tw.MAX_PROMPT_PEDS),
            "tree": lambda: tw._nearest_tree(pos, offsets, np.arange(count), tw.MAX_PROMPT_PEDS),
        }
        best = {}
        for name, run in paths.items():
            times = []
            for _ in range(repeat):
                t0 = time.process_time()
                run()
                times.append(time.process_time() - t0)
            best[name] = min(times) / (count * n) * 1e6
        print(f"| {n:,} | {best['dense']:.2f} | {best['tree']:.2f} |")
    print(f"TREE_MIN_PEDS = {tw.TREE_MIN_PEDS}; load {loadavg()}")


SCALE_BASE_ROWS = 50_000_000 // 64  # goal 2's 64x is the 50 M-row dataset


SCALE_STAGES = ("ingest", "label", "export", "baselines")


def scale(work: Path, factors: list[int], layouts: list[str], walkers: int = 20, stages: tuple[str, ...] = SCALE_STAGES) -> None:
    """Goal 2's table: a ``walkers`` crowd of ``SCALE_BASE_ROWS`` x factor rows, as many files (one per
    ~781 k rows) or one big file, through ingest, label (train phase: the largest) and export
    (test phase) and eval baselines (the test windows) as a user runs them; wall, CPU and peak RSS of
    each process, and the test phase's targets (from the corpus manifest). ``stages``: the ones to
    run (in this order; a stage left out shows "-", and the ones after it need it: ingest first)."""
    print(f"load before: {loadavg()}")
    print("| rows | layout | files | generate | ingest: wall, CPU, peak RSS | label train: wall, CPU, peak RSS | export test: wall, CPU, peak RSS | test targets | baselines test: wall, CPU, peak RSS | load after |")
    print("|---:|---|---:|---|---|---|---|---:|---|---|")
    for factor in factors:
        rows = SCALE_BASE_ROWS * factor
        seconds = rows / (walkers * RATE_HZ)
        for layout in layouts:
            d = work / f"x{factor}-{layout}"
            files = factor if layout == "many" else 1
            t0 = time.perf_counter()
            crowd = make_crowd(d / "data", walkers, seconds, files=files, chunk_frames=100_000)
            gen = time.perf_counter() - t0
            store = d / "store"
            cells = []
            for cmd in (["ingest", "--spec", str(crowd.spec), "--data", str(d / "data"), "--out", str(store)],
                        ["label", "--store", str(store), "--split", "crowd-time", "--phases", "train"],
                        ["export", "--store", str(store), "--split", "crowd-time", "--phases", "test",
                         "--variants", "meter-nocontext", "--out", str(d / "corpus"), "--quiet"],
                        ["eval", "baselines", "--store", str(store), "--split", "crowd-time"]):
                if cmd[0] == "eval":
                    cells.append(_corpus_targets(d / "corpus"))
                    stage = "baselines"
                else:
                    stage = cmd[0]
                if stage not in stages:
                    cells.append("-")
                    continue
                try:
                    wall, rss, cpu = timed(cmd)
                    cells.append(f"{wall:.1f} s, {cpu:.1f} s, {rss:,} MiB")
                except SystemExit as exc:  # a stage that fails (memory) ends this size's row
                    cells.append(f"failed: {exc}")
                    break
            cells += ["-"] * (5 - len(cells))
            print(f"| {crowd.rows:,} | {layout} | {files} | {gen:.1f} s | {' | '.join(cells)} | {loadavg()} |", flush=True)
            subprocess.run(["rm", "-rf", str(d)], check=True)  # the data, store and corpus this run made


def _corpus_targets(corpus: Path) -> str:
    """The exported test file's targets, as its corpus manifest records them ("-" without one)."""
    import json

    try:
        files = json.loads((corpus / "manifest.json").read_text())["files"]
    except (OSError, ValueError, KeyError):
        return "-"
    return f"{sum(entry['targets'] for entry in files.values()):,}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, nargs="?", default=None, help="folder for the CSV files and crowd.toml")
    parser.add_argument("--walkers", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--files", type=int, default=1)
    parser.add_argument("--chunk-frames", type=int, default=None, help="make and append the rows this many frames at a time (any size in bounded memory)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--side", type=float, default=60.0, help="side of the square the crowd walks in, metres")
    parser.add_argument("--density", action="store_true", help="time the issue's sparse and dense crowds end to end")
    parser.add_argument("--repeat", type=int, default=3, help="--density: exports per crowd (medians)")
    parser.add_argument("--prompts", action="store_true", help="time the full-sort and k-d tree prompt sets by window size")
    parser.add_argument("--scale", default=None, metavar="1,4,16,64", help="goal 2: crowds of 781,250 x these rows through ingest, label, export")
    parser.add_argument("--layouts", default="many,one", help="--scale: many files, one big file, or both")
    parser.add_argument("--stages", default=",".join(SCALE_STAGES), help="--scale: the stages to time (ingest,label,export; ingest is needed by the others)")
    args = parser.parse_args()
    if args.scale:
        factors, layouts = [int(f) for f in args.scale.split(",")], args.layouts.split(",")
        with tempfile.TemporaryDirectory(dir=args.out) as tmp:
            scale(Path(tmp), factors, layouts, stages=tuple(args.stages.split(",")))
        return
    if args.prompts:
        prompt_paths()
        return
    if args.density:
        cases = [(20, 38_400.0), (1_280, 600.0)]
        if args.out is not None:  # kept: a second run re-uses the stores (ingest is then a no-op)
            density(args.out, cases, args.repeat)
            return
        with tempfile.TemporaryDirectory() as tmp:
            density(Path(tmp), cases, args.repeat)
        return
    if args.out is None:
        parser.error("OUT is required without --density")
    crowd = make_crowd(args.out, args.walkers, args.seconds, files=args.files, seed=args.seed, side=args.side, chunk_frames=args.chunk_frames)
    print(f"{crowd.rows:,} rows, {crowd.walkers_total:,} walkers, {len(crowd.files)} files; spec {crowd.spec}")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
