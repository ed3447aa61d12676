"""``trajprep export --engine dask`` on a LocalCluster of 1 and 2 workers vs the local engine (issue #13, figure b).

The workload (default): GCS, split ``gcs-time``, phase train, variant ``meter-nocontext``, ``--compress
zstd --shards 16`` — 98.7 M records, ~196 GB of JSON content. Each run is the real command line in a
subprocess, writing to a temporary directory that is deleted after the run:

- ``local-jobs-N``: ``--engine local --jobs N`` (the default engine);
- ``dask-N``: ``--engine dask`` on a fresh ``LocalCluster(n_workers=N, threads_per_worker=1)``,
  with the whole-content sha256 (``--whole-digest``, the default: the client reads every shard back,
  in order, while the workers go on) and without it (``--no-whole-digest``: shards only);

and prints, per run: wall seconds, bytes written, the peak RSS of each worker process (sampled every
50 ms from ``/proc``) and of the client process; then the speed-up from 1 to 2 workers.

    python benchmarks/cluster.py [--store STORE] [--split gcs-time] [--fold gcs] [--phase train]
                                 [--variant meter-nocontext] [--shards 16] [--runs local-jobs-2,dask-1,dask-2]
                                 [--digest both|whole|none]

Without ``--store`` the named dataset (GCS by default) is ingested into a temporary directory first.
On this machine (2 cores) the workers of ``dask-2`` and the client share the same two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The cluster's worker processes inherit sys.path: the benchmarks directory first would make its
# labels.py shadow the labels package.
sys.path[:] = [str(ROOT), *(p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent)]

from benchmarks.memory import PeakRss  # noqa: E402


def tree(pid: int) -> list[int]:
    import psutil

    try:
        parent = psutil.Process(pid)
        return [pid, *(c.pid for c in parent.children(recursive=True))]
    except psutil.NoSuchProcess:
        return []


def du(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def export_run(store: Path, out: Path, args: argparse.Namespace, extra: list[str], worker_pids=lambda: []) -> dict:
    command = [
        sys.executable, "-m", "trajprep", "export", "--store", str(store), "--out", str(out), "--split", args.split,
        "--folds", args.fold, "--phases", args.phase, "--variants", args.variant, "--compress", "zstd",
        "--shards", str(args.shards), "--no-progress", "--no-trainer-config", *extra,
    ]
    t0 = time.perf_counter()
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = PeakRss(lambda: tree(process.pid))
    workers = PeakRss(worker_pids)
    client.start()
    workers.start()
    stdout, stderr = process.communicate()
    wall = time.perf_counter() - t0
    client.stop.set()
    workers.stop.set()
    if process.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({process.returncode}):\n{stderr}")
    manifest = json.loads((out / "manifest.json").read_text())
    entry = next(iter(manifest["files"].values()))
    return {
        "wall_s": round(wall, 1), "records": entry["total_records"], "bytes_written": du(out), "content_bytes": entry["content_bytes"],
        "whole_content_sha256": entry["content_sha256"], "client_tree_peak_rss_mb": round(sum(client.peak.values())),
        "worker_peak_rss_mb": [round(v) for v in sorted(workers.peak.values(), reverse=True)],
        "load_avg_1min_after": round(os.getloadavg()[0], 2),
    }


def dask_run(store: Path, out: Path, args: argparse.Namespace, workers: int, whole: bool) -> dict:
    import distributed

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Port .* is already in use")
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1")
    with cluster, distributed.Client(cluster, set_as_default=False) as client:
        pids = lambda: list(client.run(os.getpid).values())  # noqa: E731  (a restarted worker has a new pid)
        fixed = pids()
        extra = ["--engine", "dask", "--scheduler", cluster.scheduler_address, "--whole-digest" if whole else "--no-whole-digest"]
        return export_run(store, out, args, extra, lambda: fixed)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", type=Path, default=None)
    parser.add_argument("--dataset", default="gcs", help="what to ingest without --store")
    parser.add_argument("--split", default="gcs-time")
    parser.add_argument("--fold", default="gcs")
    parser.add_argument("--phase", default="train")
    parser.add_argument("--variant", default="meter-nocontext")
    parser.add_argument("--shards", type=int, default=16)
    parser.add_argument("--runs", default="local-jobs-2,dask-1,dask-2")
    parser.add_argument("--digest", default="both", choices=["both", "whole", "none"])
    args = parser.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="trajprep-bench-cluster-"))
    try:
        store = args.store
        if store is None:
            store = tmp / "store"
            subprocess.run([sys.executable, "-m", "trajprep", "ingest", "--out", str(store), args.dataset], check=True, cwd=ROOT)
        digests = {"both": [True, False], "whole": [True], "none": [False]}[args.digest]
        figures: dict[str, dict] = {}
        for run in args.runs.split(","):
            for whole in digests if run.startswith("dask-") else [True]:
                name = run if run.startswith("local") else f"{run}-{'whole-digest' if whole else 'no-whole-digest'}"
                out = tmp / "corpus"
                if run.startswith("local-jobs-"):
                    figures[name] = export_run(store, out, args, ["--jobs", run.removeprefix("local-jobs-")])
                else:
                    figures[name] = dask_run(store, out, args, int(run.removeprefix("dask-")), whole)
                shutil.rmtree(out)
                print(name, json.dumps(figures[name]), flush=True)
        speedups = {}
        for suffix in ("whole-digest", "no-whole-digest"):
            one, two = figures.get(f"dask-1-{suffix}"), figures.get(f"dask-2-{suffix}")
            if one and two:
                speedups[suffix] = round(one["wall_s"] / two["wall_s"], 2)
        print(json.dumps({
            "workload": f"{args.split} {args.fold} {args.phase} {args.variant} --compress zstd --shards {args.shards}",
            "runs": figures, "speedup_1_to_2_workers": speedups, "cores": os.cpu_count(),
        }, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
