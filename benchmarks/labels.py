"""Time to window and label the leave-one-out univ test split (24,334 targets). Target: <= 1 s.

    python benchmarks/labels.py [--store STORE] [--repeat 5] [--profile lmtraj]

Without ``--store`` the benchmark is ingested into a temporary store first (not timed).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from labels import PROFILES, compute_labels  # noqa: E402
from trajprep.ingest import ingest  # noqa: E402
from trajprep.paths import resolve_data_root  # noqa: E402
from trajprep.readers import IngestOptions  # noqa: E402
from trajprep.store import TrackStore  # noqa: E402
from trajprep.windows import phase_windows, prompt_sets  # noqa: E402


def run_once(store: TrackStore, profile: str) -> tuple[int, dict[str, float]]:
    t0 = time.perf_counter()
    windows = phase_windows(store, "leave-one-out", "univ", "test")
    t1 = time.perf_counter()
    prompts = prompt_sets(windows)
    t2 = time.perf_counter()
    compute_labels(windows, prompts, profile)
    t3 = time.perf_counter()
    return windows.num_peds, {"windows": t1 - t0, "prompt sets": t2 - t1, "labels": t3 - t2, "total": t3 - t0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, default=None)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--profile", choices=list(PROFILES), default="lmtraj")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.store
        if root is None:
            root = Path(tmp) / "store"
            ingest(resolve_data_root(None), root, ["eth-ucy"], IngestOptions(), overwrite=True)
        store = TrackStore.open(root)
        run_once(store, args.profile)  # warm-up (imports, page cache)
        runs = [run_once(store, args.profile) for _ in range(args.repeat)]
    targets = runs[0][0]
    print(f"univ test: {targets} targets, profile {args.profile}, {args.repeat} runs (median / best)")
    for stage in runs[0][1]:
        values = [r[1][stage] for r in runs]
        print(f"  {stage:<12} {statistics.median(values):.3f} s / {min(values):.3f} s")


if __name__ == "__main__":
    main()
