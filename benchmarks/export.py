"""Wall time and peak memory of ``trajprep export`` on the two reference workloads.

(a) fold univ, phase test, meter-multimodal   (paper's code: 42.8 s, 0.97 GB)
(b) fold eth, phase train, meter-multimodal   6,110,845 records, ~10.8 GB (paper's code: ~27 min, ~30 GiB)
(bz)   case (b) with ``--compress zstd`` (the frames are compressed in the worker processes)
(bzd)  case (bz) with ``--content-digest`` (also the sha256 of the uncompressed content: one more
       pass over every byte, in the parent)
(full) every fold, phase and variant of leave-one-out, ``--compress zstd`` (198.7 M records, ~305 GB
       of JSON before compression): ``--cases full``

Each run is the real command line in a subprocess. **Timed runs are never sampled**: memory comes
from one more run of the case, sampled every 20 ms over the whole process tree (the command and its
workers) from ``/proc``: the peak of the summed RSS (shared pages counted once per process, so an
over-estimate) and of the summed PSS (shared pages split between the processes that map them: the
tree's real footprint); ``ru_maxrss`` is the largest single process. On this 2-core machine the
sampler itself (reading ``smaps_rollup`` walks every page table of every process, under their
memory-map locks) took a large share of a core: sampled, eth train in zstd measured 31.3 s and 1.49
cores busy; unsampled, 21.4 s and 1.90. ``--no-memory`` skips the memory runs; case ``full`` has
one only with ``--memory``. Before every run the benchmark waits for the disk to settle (``sync``,
then until ``/proc/meminfo`` has under 64 MB dirty or under writeback), so that one case's
writeback (case b's 10.8 GB, the floor's) is not billed to the next. The output directory is
deleted after each run (case (b) writes ~11 GB).

    python benchmarks/export.py [--store STORE] [--jobs 2] [--cases a,b] [--repeat N] [--keep] [--floor] [--versus-messages]

``--floor`` (after case b): the floor for durable writes — the same number of bytes written to the
same filesystem by a plain loop of 16 MiB ``write`` calls and one ``fdatasync``, timed the same way —
and the export's ratio to it (exports are durable: every file fsynced before its rename).

``--goals``: cases bz (three runs), bzd, then b three times, each followed by the floor (the disk's speed drifts
by ±30 % over minutes: the medians are compared), in one run (issue #23), each goal printed as met or NOT met:
plain eth train within 1.15x of the floor, zstd wall at most the plain wall with at least 1.8 cores
busy (CPU seconds of the process tree / wall), and with ``--cases ...,full`` the whole corpus in zstd
within 600 s. Every figure is printed beside ``/proc/loadavg`` before and after its run: on a machine
shared with other work, a load above ~2 means the figure measures the neighbours too.

``--versus-messages`` (issue #29): each case of ``--cases`` and its chat twin (``am``, ``bm``: the same fold,
phase and variant with ``--format messages``) alternately, ``--repeat`` times each (default: a 7, b 3),
timings only, in one run: records per second of each (median wall), the messages/JSON ratio of the
records per second, of the bytes and of the CPU seconds, beside ``/proc/loadavg``.

Case (a) is short, so it runs 7 times (a fresh process each, memory not sampled) and the median wall
time is reported with the minimum and maximum; one more, sampled run gives its memory figures.

Without ``--store`` an ETH/UCY store is ingested into a temporary directory first.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CASES = {
    "a": {"folds": "univ", "phases": "test", "variants": "meter-multimodal", "paper": "42.8 s, 0.97 GB", "repeat": 7},
    "b": {"folds": "eth", "phases": "train", "variants": "meter-multimodal", "paper": "~27 min, ~30 GiB", "repeat": 1},
    # issue #13 (a): the whole leave-one-out corpus, every fold, phase and variant, zstd (~305 GB as JSON)
    "bz": {"folds": "eth", "phases": "train", "variants": "meter-multimodal", "extra": ["--compress", "zstd"], "paper": "~27 min, ~30 GiB", "repeat": 1},
    "bzd": {"folds": "eth", "phases": "train", "variants": "meter-multimodal", "extra": ["--compress", "zstd", "--content-digest"], "paper": "~27 min, ~30 GiB", "repeat": 1},
    "full": {"args": ["--compress", "zstd"], "paper": "not measured", "repeat": 1},
}
# issue #29: the chat form of a case (``--versus-messages``): the same fold, phase and variant as ``--format messages``
MESSAGES = ["--format", "messages"]
for _name in ("a", "b"):
    CASES[_name + "m"] = {**CASES[_name], "extra": MESSAGES, "paper": "no chat form"}
SETTLED_BYTES = 64 << 20
QUIET_CORES = 0.15
GOAL_REPEATS = {"b": 3, "bz": 3}  # --goals: medians of these (b: each run followed by the floor)
GOALS = {"floor_ratio": 1.15, "zstd_over_plain": 1.0, "zstd_cores": 1.8, "full_s": 600.0}


def _cpu_ticks() -> tuple[int, int]:
    """(all, idle + iowait) jiffies of every CPU so far, from /proc/stat."""
    with open("/proc/stat") as fh:
        values = [int(v) for v in fh.readline().split()[1:]]
    return sum(values), values[3] + values[4]


def settle(limit_s: float = 120.0, cpu_wait_s: float | None = None) -> float:
    """``sync``, then wait until the kernel holds under :data:`SETTLED_BYTES` dirty or under writeback
    and the CPUs are quiet (under :data:`QUIET_CORES` busy over a second: the kernel's own work after
    the last case, freeing a deleted 11 GB file's blocks for one, is not billed to the next); at most
    ``limit_s`` (for the quiet CPUs at most ``cpu_wait_s`` more, where given: on a machine shared
    with other work they are never quiet); returns the seconds waited."""
    t0 = time.perf_counter()
    os.sync()
    while time.perf_counter() - t0 < limit_s:
        with open("/proc/meminfo") as fh:
            kb = {line.split(":")[0]: int(line.split()[1]) for line in fh if line.startswith(("Dirty:", "Writeback:"))}
        if sum(kb.values()) * 1024 < SETTLED_BYTES:
            break
        time.sleep(0.5)
    cores = os.cpu_count() or 1
    cpu_until = time.perf_counter() + cpu_wait_s if cpu_wait_s is not None else t0 + limit_s
    while time.perf_counter() < min(t0 + limit_s, cpu_until):
        before = _cpu_ticks()
        time.sleep(1.0)
        after = _cpu_ticks()
        total = after[0] - before[0]
        if total and cores * (1 - (after[1] - before[1]) / total) < QUIET_CORES:
            break
    return time.perf_counter() - t0


def loadavg() -> str:
    """The first three fields of /proc/loadavg (1, 5, 15 min)."""
    with open("/proc/loadavg") as fh:
        return " ".join(fh.read().split()[:3])


def _children(pid: int) -> list[int] | None:
    """Direct children of ``pid`` from ``/proc/<pid>/task/*/children`` (None where the kernel lacks it)."""
    out: list[int] = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out.extend(int(c) for c in fh.read().split())
    except FileNotFoundError:
        return None if not os.path.exists(f"/proc/{pid}") else out
    except OSError:
        return out
    return out


def _tree(pid: int) -> list[int]:
    """pid and all its descendants (a walk down from pid: cheap enough to sample every 20 ms)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = _children(p)
        if kids is None:
            return _tree_by_scan(pid)
        out.append(p)
        todo.extend(kids)
    return out


def _tree_by_scan(pid: int) -> list[int]:
    """pid and all its descendants, from every process's parent in /proc."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def _memory_kb(pid: int) -> tuple[int, int]:
    """(RSS, PSS) of one process in kB (0 if it is gone)."""
    rss = pss = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Rss:"):
                    rss = int(line.split()[1])
                elif line.startswith("Pss:"):
                    pss = int(line.split()[1])
    except OSError:
        pass
    return rss, pss


class Sampler(threading.Thread):
    def __init__(self, pid: int, period: float = 0.02) -> None:
        super().__init__(daemon=True)
        self.pid, self.period = pid, period
        self.peak_rss = self.peak_pss = 0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            rss = pss = 0
            for p in _tree(self.pid):
                r, s = _memory_kb(p)
                rss, pss = rss + r, pss + s
            self.peak_rss, self.peak_pss = max(self.peak_rss, rss), max(self.peak_pss, pss)
            time.sleep(self.period)


def run_case(name: str, store: Path, jobs: int, keep: bool, sample: bool = True, cpu_wait_s: float | None = None) -> dict:
    """One run of the command; ``sample``: also sample the process tree's memory (reading another
    process's ``smaps_rollup`` takes its memory-map lock, so timing runs go unsampled)."""
    case = CASES[name]
    out = Path(tempfile.mkdtemp(prefix=f"trajprep-bench-{name}-"))
    cmd = [sys.executable, "-m", "trajprep", "export", "--store", str(store), "--out", str(out), "--split", "leave-one-out",
           "--jobs", str(jobs), "--no-progress"]
    cmd += case.get("args") or ["--folds", case["folds"], "--phases", case["phases"], "--variants", case["variants"]]
    cmd += case.get("extra", [])
    try:
        settled = settle(cpu_wait_s=cpu_wait_s)
        load_before = loadavg()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        sampler = Sampler(proc.pid)
        if sample:
            sampler.start()
        stdout, stderr = proc.communicate()
        wall = time.perf_counter() - t0
        if sample:
            sampler.stop.set()
            sampler.join()
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            raise SystemExit(f"case {name} failed ({proc.returncode}):\n{stdout}\n{stderr}")
        files = json.loads((out / "manifest.json").read_text())["files"]
        return {
            "case": name,
            "command": " ".join(cmd[1:]),
            "wall_s": round(wall, 3),
            "records": sum(f["total_records"] for f in files.values()),
            "bytes": sum(f["bytes"] for f in files.values()),
            "content_bytes": sum(f["content_bytes"] for f in files.values()),
            "peak_rss_sum_mb": round(sampler.peak_rss / 1024, 1),
            "peak_pss_sum_mb": round(sampler.peak_pss / 1024, 1),
            "max_process_rss_mb": round(usage.ru_maxrss / 1024, 1),
            "cpu_s": round(usage.ru_utime + usage.ru_stime - before.ru_utime - before.ru_stime, 2),
            "paper": case["paper"],
            "load_avg_1min": os.getloadavg()[0],
            "loadavg_before": load_before,
            "loadavg_after": loadavg(),
            "cores_busy": round((usage.ru_utime + usage.ru_stime - before.ru_utime - before.ru_stime) / wall, 2),
            "sampled": sample,
            "settle_s": round(settled, 1),
            "out": str(out) if keep else None,
        }
    finally:
        if not keep:
            shutil.rmtree(out, ignore_errors=True)  # case (b) wrote ~11 GB


def write_floor(nbytes: int, near: Path, block: int = 16 << 20) -> float:
    """Seconds to write ``nbytes`` (one random 16 MiB block repeated) and fdatasync them, in a file
    beside ``near`` (same filesystem); the file is removed."""
    data = os.urandom(block)
    fd, name = tempfile.mkstemp(prefix="trajprep-bench-floor-", dir=near)
    try:
        t0 = time.perf_counter()
        left = nbytes
        while left > 0:
            left -= os.write(fd, data[: min(block, left)])
        os.fdatasync(fd)
        return time.perf_counter() - t0
    finally:
        os.close(fd)
        os.unlink(name)


def report_goals(results: dict[str, dict]) -> None:
    """Issue #23's goals, each met or NOT met, from the figures of this run."""
    def line(what: str, value: float, goal: float, higher_is_better: bool = False) -> None:
        met = value >= goal if higher_is_better else value <= goal
        print(f"goal: {what} = {value:.2f} ({'>=' if higher_is_better else '<='} {goal}): {'met' if met else 'NOT met'}")

    b, floor, bz = results.get("b"), results.get("floor"), results.get("bz")
    if bz and results.get("bzd"):
        bzd = results["bzd"]
        print(f"(not a goal) zstd with --content-digest: {bzd['wall_s']:.2f} s wall, {bzd['cpu_s']:.1f} CPU s "
              f"({bzd['cpu_s'] - bz['cpu_s']:+.1f} CPU s, {bzd['wall_s'] / bz['wall_s']:.2f}x the wall without it)")
    if b and floor:
        line("plain eth train / write+fdatasync floor", b["wall_s"] / floor["wall_s"], GOALS["floor_ratio"])
    if b and bz:
        line("zstd eth train wall / plain wall", bz["wall_s"] / b["wall_s"], GOALS["zstd_over_plain"])
    if bz:
        line("cores busy during the zstd eth train export", bz["cores_busy"], GOALS["zstd_cores"], higher_is_better=True)
    if "full" in results:
        line("full leave-one-out zstd wall (s)", results["full"]["wall_s"], GOALS["full_s"])


def versus_messages(names: list[str], store: Path, jobs: int, repeat: int, cpu_wait_s: float | None = None) -> None:
    """Each case and its ``--format messages`` twin, alternating (the machine's drift hits both
    alike), timings only; prints records per second of each and the ratios."""
    for name in names:
        twin = name + "m"
        runs: dict[str, list[dict]] = {name: [], twin: []}
        for _ in range(repeat or (7 if name == "a" else 3)):
            for which in (name, twin):
                runs[which].append(run_case(which, store, jobs, False, sample=False, cpu_wait_s=cpu_wait_s))
        figures = {}
        for which, rs in runs.items():
            wall = statistics.median(r["wall_s"] for r in rs)
            cpu = statistics.median(r["cpu_s"] for r in rs)
            figures[which] = {"records": rs[0]["records"], "bytes": rs[0]["bytes"], "wall_s": wall, "cpu_s": cpu, "records_per_s": rs[0]["records"] / wall,
                              "walls": [r["wall_s"] for r in rs], "loadavg": [r["loadavg_before"] for r in rs]}
            print(f"({which}) {'messages' if which == twin else 'json'}: {rs[0]['records']:,} records, {rs[0]['bytes'] / 1e9:.3f} GB: "
                  f"{figures[which]['records_per_s']:,.0f} records/s (median wall {wall:.2f} s of {len(rs)}: "
                  f"{', '.join(format(r['wall_s'], '.2f') for r in rs)}), cpu {cpu:.1f} s "
                  f"[loadavg before each run: {'; '.join(r['loadavg_before'] for r in rs)}]", flush=True)
        j, m = figures[name], figures[twin]
        print(f"({name} vs {twin}) messages / json: records/s {m['records_per_s'] / j['records_per_s']:.3f}x, "
              f"bytes {m['bytes'] / j['bytes']:.3f}x, cpu {m['cpu_s'] / j['cpu_s']:.3f}x [loadavg now {loadavg()}]", flush=True)
        print(json.dumps({"case": name, "json": j, "messages": m}), flush=True)


def compile_sources() -> None:
    """Byte-compile trajprep's packages first, as installing a wheel does: an editable install has no
    ``.pyc`` files, and with ``PYTHONDONTWRITEBYTECODE`` set (as on this machine) every run would
    otherwise compile ~90 ms of sources before doing anything."""
    import compileall
    import importlib.util

    for name in ("trajprep", "labels", "captions"):
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            for folder in spec.submodule_search_locations:
                compileall.compile_dir(folder, quiet=1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", type=Path, default=None)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--cases", default="a,b")
    parser.add_argument("--keep", action="store_true", help="keep the output directory (of the last run)")
    parser.add_argument("--repeat", type=int, default=0, help="runs per case, the median reported (default: a 7, b 1)")
    parser.add_argument("--floor", action="store_true", help="also time a plain write+fdatasync of case b's bytes on the same disk")
    parser.add_argument("--goals", action="store_true", help="cases b, floor, bz and bzd in one run, with issue #23's goals (add ,full to --cases for the 600 s goal)")
    parser.add_argument("--cpu-wait", type=float, default=None, metavar="S",
                        help="--versus-messages: wait at most S seconds for quiet CPUs before a run (default: up to 120 s, as the disk)")
    parser.add_argument("--versus-messages", action="store_true", help="each case against its --format messages twin, alternating: records per second of both (issue #29)")
    memory = parser.add_mutually_exclusive_group()
    memory.add_argument("--memory", action="store_true", help="a sampled memory run for every case, case full too")
    memory.add_argument("--no-memory", action="store_true", help="no memory runs: timings only")
    args = parser.parse_args(argv)
    if args.goals:
        args.floor = True
        extra = [c for c in args.cases.split(",") if c.strip() == "full"]
        # the zstd cases first, on a machine that has not just written and deleted 2 x 11 GB; b and the floor alternate
        args.cases = ",".join(["bz", "bzd", "b", *extra])
    results: dict[str, dict] = {}
    compile_sources()
    tmp = None
    store = args.store
    if store is None:
        tmp = Path(tempfile.mkdtemp(prefix="trajprep-bench-store-"))
        store = tmp / "store"
        subprocess.run([sys.executable, "-m", "trajprep", "ingest", "--out", str(store), "eth-ucy"], check=True, stdout=subprocess.DEVNULL)
    try:
        if args.versus_messages:
            versus_messages([c.strip() for c in args.cases.split(",")], store, args.jobs, args.repeat, args.cpu_wait)
            return
        for name in args.cases.split(","):
            name = name.strip()
            repeat = args.repeat or (GOAL_REPEATS.get(name, 1) if args.goals else CASES[name]["repeat"])
            # timing runs unsampled, then (unless told otherwise) one more run for the memory figures
            sampled = not args.no_memory and (name != "full" or args.memory)
            floors: list[float] = []
            runs = []
            for i in range(repeat):
                runs.append(run_case(name, store, args.jobs, args.keep and not sampled and i == repeat - 1, sample=False))
                if args.floor and name == "b":  # alternating with the export: this disk's speed drifts by ±30 % over minutes
                    settle()
                    floors.append(write_floor(runs[-1]["bytes"], Path(tempfile.gettempdir())))
            memory = [run_case(name, store, args.jobs, args.keep)] if sampled else []
            walls = sorted(r["wall_s"] for r in runs)
            r = dict(runs[len(runs) // 2])
            cpu = statistics.median(x["cpu_s"] for x in runs)
            r.update(
                repeat=repeat,
                wall_s=statistics.median(walls),
                wall_min_s=walls[0],
                wall_max_s=walls[-1],
                peak_rss_sum_mb=max(x["peak_rss_sum_mb"] for x in memory) if memory else None,
                peak_pss_sum_mb=max(x["peak_pss_sum_mb"] for x in memory) if memory else None,
                max_process_rss_mb=max(x["max_process_rss_mb"] for x in runs + memory),
                cpu_s=cpu,
                cores_busy=round(cpu / statistics.median(walls), 2),
                memory_wall_s=memory[0]["wall_s"] if memory else None,
            )
            spread = f" (median of {repeat}: min {walls[0]:.2f}, max {walls[-1]:.2f})" if repeat > 1 else ""
            mem = (f"peak RSS (tree sum) {r['peak_rss_sum_mb']:.0f} MB, peak PSS (tree sum) {r['peak_pss_sum_mb']:.0f} MB "
                   f"(a separate sampled run: {r['memory_wall_s']:.2f} s), " if memory else "memory not sampled, ")
            print(
                f"({r['case']}) {r['records']:,} records, {r['bytes'] / 1e9:.2f} GB: wall {r['wall_s']:.2f} s{spread}, "
                f"cpu {r['cpu_s']:.1f} s ({r['cores_busy']:.2f} cores busy), {mem}largest process {r['max_process_rss_mb']:.0f} MB "
                f"[paper: {r['paper']}; loadavg {r['loadavg_before']} before, {r['loadavg_after']} after]",
                flush=True,
            )
            print(json.dumps(r), flush=True)
            results[name] = r
            if floors:
                floor = statistics.median(floors)
                results["floor"] = {"wall_s": floor, "runs": floors}
                pairs = ", ".join(f"{x['wall_s']:.2f}/{f:.2f}" for x, f in zip(runs, floors))
                print(f"(b floor) plain write + fdatasync of {r['bytes'] / 1e9:.2f} GB on the same disk, after each run of (b): "
                      f"median {floor:.2f} s; durable export / floor = {r['wall_s'] / floor:.2f} (medians; export/floor per pair: {pairs}) "
                      f"[loadavg {loadavg()}]", flush=True)
        if args.goals:
            report_goals(results)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
