"""What own data costs as it grows: synthetic crowds through the pipeline, wall time and peak memory.

    python benchmarks/scale.py crowd --out DIR [--walkers 20] [--seconds 38400] [--seed 0]
    python benchmarks/scale.py parse [--walkers 20] [--seconds 38400] [--repeat 5]
    python benchmarks/scale.py run [--sizes 20x600,20x9600,20x38400,1280x600] [--stages ingest,label,export,baselines]
                                   [--keep DIR]

``crowd`` writes ``DIR/crowd.csv`` (``frame,id,x,y``, metres, 2.5 Hz: one frame per 0.4 s, rows in
frame order) and ``DIR/crowd.toml``, its spec (``kind = "time"`` split 6:2:2, registered as
``crowd-time``): ``walkers`` people in view at every instant for ``seconds`` seconds, each walking
straight-ish for 20-120 s and replaced by a new id when they leave (ids increase). 20 x 38,400 s is
1.92 M rows, ~48 MB.

``parse`` times the spec reader's parse of the crowd's CSV in one process and one thread (CPU
seconds, best of ``--repeat``): the Arrow path and, once, the token path it falls back to (issue #30
goal 1: >= 2 M rows/s on one core).

``run`` makes each crowd in a temporary directory and times each stage as its own ``trajprep``
process (what a user runs), whole-process wall time, CPU time (user + system) and peak RSS
(``wait4``'s rusage); ``--src /work/main --src .`` times two checkouts on the same crowds (before /
after):

- ``ingest``: ``trajprep ingest --spec crowd.toml`` into a new store;
- ``label``: ``trajprep label`` of the test phase (windows, prompt sets, the six labels);
- ``export``: ``trajprep export --phases test --variants meter-nocontext``;
- ``baselines``: ``trajprep eval baselines`` (the test phase's windows).

Every figure is printed with ``/proc/loadavg`` before and after (the machine may be shared: compare
CPU seconds there). Goal (issue #30): the 20 x 38,400 s crowd ingests in <= 3 s and <= 600 MiB.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STEP_S = 0.4
SPEC = """# benchmarks/scale.py: a synthetic crowd ({walkers} walkers in view, {seconds:g} s at 2.5 Hz)
name = "crowd"
frame_rate = 2.5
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
glob = "crowd.csv"

[splits.time]
kind = "time"
ratios = [0.6, 0.2, 0.2]
"""


def crowd_arrays(walkers: int, seconds: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frames, ids, xy) of a crowd, in (frame, id) order: ``walkers`` slots, each a succession of
    people walking 20-120 s at 0.8-1.6 m/s with a slowly turning heading inside a 60 m square."""
    rng = np.random.default_rng(seed)
    steps = int(round(seconds / STEP_S))
    frames_l, ids_l, xy_l = [], [], []
    next_id = 0
    for _ in range(walkers):
        start = -int(rng.integers(0, 300))  # slots out of phase: not every walker changes at once
        while start < steps:
            life = int(rng.integers(50, 301))
            lo, hi = max(start, 0), min(start + life, steps)
            if hi > lo:
                n = hi - lo
                heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0, 0.03, n))
                speed = rng.uniform(0.8, 1.6) * STEP_S
                xy = rng.uniform(0, 60, 2) + np.cumsum(np.column_stack([np.cos(heading), np.sin(heading)]) * speed, axis=0)
                frames_l.append(np.arange(lo, hi, dtype=np.int64))
                ids_l.append(np.full(n, next_id, dtype=np.int64))
                xy_l.append(xy)
                next_id += 1
            start += life
    frames, ids, xy = np.concatenate(frames_l), np.concatenate(ids_l), np.concatenate(xy_l)
    order = np.lexsort((ids, frames))
    return frames[order], ids[order], xy[order]


def write_crowd(out: Path, walkers: int, seconds: float, seed: int = 0) -> tuple[Path, int]:
    """``out/crowd.csv`` and ``out/crowd.toml``; (the spec's path, rows)."""
    import polars as pl

    frames, ids, xy = crowd_arrays(walkers, seconds, seed)
    out.mkdir(parents=True, exist_ok=True)
    table = pl.DataFrame({"frame": frames, "id": ids, "x": np.round(xy[:, 0], 3), "y": np.round(xy[:, 1], 3)})
    table.write_csv(out / "crowd.csv", float_precision=3)
    spec = out / "crowd.toml"
    spec.write_text(SPEC.format(walkers=walkers, seconds=seconds))
    return spec, len(frames)


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float, float, str]:
    """(wall s, CPU s (user + system), peak RSS MiB, output) of one process (``wait4``'s rusage: its
    children's are not included). CPU seconds are the figure to compare on a loaded machine."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    out = proc.stdout.read().decode() if proc.stdout else ""
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{out}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, out


def stage_commands(stage: str, data: Path, store: Path, work: Path) -> list[str]:
    tp = [sys.executable, "-m", "trajprep"]
    if stage == "ingest":
        return [*tp, "ingest", "--spec", str(data / "crowd.toml"), "--data", str(data), "--out", str(store)]
    if stage == "label":
        return [*tp, "label", "--store", str(store), "--split", "crowd-time", "--phases", "test"]
    if stage == "export":
        return [*tp, "export", "--store", str(store), "--split", "crowd-time", "--phases", "test",
                "--variants", "meter-nocontext", "--out", str(work / "corpus"), "--quiet"]
    if stage == "baselines":
        return [*tp, "eval", "baselines", "--store", str(store), "--split", "crowd-time"]
    raise SystemExit(f"unknown stage {stage!r}")


def run(args: argparse.Namespace) -> int:
    stages = [s for s in args.stages.split(",") if s]
    sources = [Path(p).resolve() for p in (args.src or [str(ROOT)])]
    print(f"# benchmarks/scale.py run, python {sys.version.split()[0]}, {os.cpu_count()} CPUs, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    for size in args.sizes.split(","):
        walkers, seconds = size.split("x")
        tmp = Path(tempfile.mkdtemp(prefix="trajprep-scale-", dir=args.keep))
        try:
            data = tmp / "data"
            _, rows = write_crowd(data, int(walkers), float(seconds), args.seed)
            mb = (data / "crowd.csv").stat().st_size / 1e6
            print(f"crowd {walkers} walkers x {float(seconds):,.0f} s: {rows:,} rows, {mb:.1f} MB of CSV")
            for src in sources:  # each checkout in turn on the same crowd (before / after)
                env = {**os.environ, "PYTHONPATH": str(src) + os.pathsep + os.environ.get("PYTHONPATH", "")}
                work = tmp / src.name
                store = work / "store"
                for stage in stages:
                    before = loadavg()
                    wall, cpu, rss, out = timed(stage_commands(stage, data, store, work), env)
                    extra = f"  {rows / wall / 1e6:.2f} M rows/s whole process" if stage == "ingest" else ""
                    found = re.search(r"(\d+) targets", out)
                    extra += f"  {int(found.group(1)):,} targets" if stage == "label" and found else ""
                    print(f"  {src.name:14s} {stage:10s} {wall:7.2f} s  {cpu:6.2f} CPU-s  peak RSS {rss:6.0f} MiB{extra}  (load {before} -> {loadavg()})")
                    if args.verbose:
                        print("    " + out.strip().replace("\n", "\n    "))
                shutil.rmtree(work, ignore_errors=True)
        finally:
            if args.keep is None:
                shutil.rmtree(tmp, ignore_errors=True)
    return 0


def parse(args: argparse.Namespace) -> int:
    """The spec reader's parse of one crowd CSV in this process, one thread: the Arrow path
    (``read_delimited``) and the token path (``read_delimited_tokens``), CPU seconds, best of N."""
    sys.path.insert(0, str(ROOT))
    from trajprep.readers.spec import load_spec
    from trajprep.readers.spec_reader import read_delimited, read_delimited_tokens

    with tempfile.TemporaryDirectory(prefix="trajprep-scale-") as tmp:
        spec_path, rows = write_crowd(Path(tmp), args.walkers, args.seconds, args.seed)
        spec, csv_path = load_spec(spec_path), Path(tmp) / "crowd.csv"
        print(f"# benchmarks/scale.py parse, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: crowd {args.walkers} x {args.seconds:,.0f} s, "
              f"{rows:,} rows, {csv_path.stat().st_size / 1e6:.1f} MB (load {loadavg()})")
        read_delimited(spec, csv_path, 1e6)  # imports pyarrow.csv, warms the page cache
        for name, read in (("arrow path", read_delimited), ("token path", read_delimited_tokens)):
            best = float("inf")
            for _ in range(args.repeat if name == "arrow path" else 1):
                start = time.process_time()
                out = read(spec, csv_path, 1e6)
                best = min(best, time.process_time() - start)
            assert len(out.clock) == rows
            print(f"  {name}: {best:.3f} CPU-s, {rows / best / 1e6:.2f} M rows/s  (load {loadavg()})")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_crowd = sub.add_parser("crowd", help="write a synthetic crowd CSV and its spec")
    p_crowd.add_argument("--out", required=True)
    p_crowd.add_argument("--walkers", type=int, default=20)
    p_crowd.add_argument("--seconds", type=float, default=38_400)
    p_crowd.add_argument("--seed", type=int, default=0)
    p_run = sub.add_parser("run", help="time the pipeline's stages on crowds of several sizes")
    p_run.add_argument("--sizes", default="20x600,20x9600,20x38400,1280x600")
    p_run.add_argument("--stages", default="ingest,label,export,baselines")
    p_run.add_argument("--seed", type=int, default=0)
    p_run.add_argument("--keep", default=None, help="make the temporary directories here and keep them")
    p_run.add_argument("--verbose", action="store_true", help="print each command's output")
    p_run.add_argument("--src", action="append", help="a trajprep checkout to time (repeat: each in turn on the same crowd; default this one)")
    p_parse = sub.add_parser("parse", help="time the spec reader's parse of one crowd CSV (Arrow path, token path)")
    p_parse.add_argument("--walkers", type=int, default=20)
    p_parse.add_argument("--seconds", type=float, default=38_400)
    p_parse.add_argument("--seed", type=int, default=0)
    p_parse.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    if args.cmd == "parse":
        return parse(args)
    if args.cmd == "crowd":
        spec, rows = write_crowd(Path(args.out), args.walkers, args.seconds, args.seed)
        print(f"wrote {spec.parent / 'crowd.csv'} ({rows:,} rows) and {spec}")
        return 0
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
