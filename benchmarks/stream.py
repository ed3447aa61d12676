"""Records per second and memory of the record stream (issue #13, figure c).

(1) ``CorpusStream.chunks()`` in this process: the stream's own rate (bytes and records per second,
    one core), over the first ``--records`` records of the file;
(2) the Hugging Face ``IterableDataset`` over the stream: in this process, then through a ``torch``
    DataLoader with ``--workers`` worker processes (spawned) three ways — one record dict at a
    time, lists of 64 dicts, and what a trainer does: ``.map(tokenize, batched=True)`` in the
    workers and ``DataCollatorForSeq2Seq`` batches of 64 (T5's byte tokenizer, which needs no
    files) — records per second seen by the trainer (worker start included and excluded) and the
    peak RSS of each worker (sampled every 50 ms from ``/proc``);
(2b) the same through the Arrow path (``arrow=True`` / ``tables=True``): the Arrow-backed HF dataset in
    batches of 1,024 records as tables (``.with_format("arrow").batch(1024)``: one row of list columns
    per batch, the datasets convention) and ``TorchRecordDataset(tables=True)`` (one table per chunk);
(3) for comparison, the file export's per-core rate from ``benchmarks/export.py`` (b) is
    10.78 GB / ~30 s on 2 cores ≈ 0.18 GB/s per core ≈ 100 k records/s per core.

    python benchmarks/stream.py [--store STORE] [--fold eth] [--phase train] [--variant meter-multimodal]
                                [--records 600000] [--workers 2] [--shards 16] [--augment all|sample]

The file baseline ("file_*") writes the first ``--records`` records to a temporary JSON Lines file,
loads it with ``datasets.load_dataset("json")`` (an Arrow table, map-style: note that for it the
tokenization runs up front in ``.map``, outside the timed loop) and reads it through the same
loaders. Without ``--store`` an ETH/UCY store is ingested into a temporary directory first. Every
temporary file is deleted.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.memory import PeakRss  # noqa: E402


def child_pids() -> list[int]:
    import psutil

    return [child.pid for child in psutil.Process().children(recursive=True)]


def as_list(batch: list) -> list:
    return batch


@functools.lru_cache(maxsize=1)
def byte_tokenizer():
    from transformers import ByT5Tokenizer

    return ByT5Tokenizer()


def tokenize(batch: dict[str, list]) -> dict[str, list]:
    tokenizer = byte_tokenizer()
    out = tokenizer(batch["observation"], max_length=512, truncation=True)
    out["labels"] = tokenizer(text_target=batch["forecast"], max_length=128, truncation=True)["input_ids"]
    return out


def collate(rows: list[dict]) -> dict:
    from transformers import DataCollatorForSeq2Seq

    return DataCollatorForSeq2Seq(byte_tokenizer(), label_pad_token_id=-100)(rows)


def timed(loader, records: int, count) -> dict:
    sampler = PeakRss(child_pids)
    sampler.start()
    t0 = time.perf_counter()
    first_at, seen = None, 0
    iterator = iter(loader)
    for item in iterator:
        seen += count(item)
        if first_at is None:
            first_at = time.perf_counter() - t0
        if seen >= records:
            break
    wall = time.perf_counter() - t0
    shutdown = getattr(iterator, "_shutdown_workers", None)
    if shutdown is not None:  # stop the workers before the next loader starts (they are mid-shard)
        shutdown()
    sampler.stop.set()
    sampler.join()
    return {
        "records": seen, "s": round(wall, 2), "first_s": round(first_at or 0.0, 2), "records_per_s": round(seen / wall),
        "records_per_s_after_start": round(seen / max(wall - (first_at or 0.0), 1e-9)),
        "worker_peak_rss_mb": [round(m) for m in sorted(sampler.peak.values(), reverse=True)],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", type=Path, default=None)
    parser.add_argument("--split", default="leave-one-out")
    parser.add_argument("--fold", default="eth")
    parser.add_argument("--phase", default="train")
    parser.add_argument("--variant", default="meter-multimodal")
    parser.add_argument("--records", type=int, default=600_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--shards", type=int, default=16)
    parser.add_argument("--augment", default="all", choices=["all", "sample"])
    args = parser.parse_args(argv)

    import torch.utils.data

    from trajprep.corpus.iterable import TorchRecordDataset, hf_iterable_dataset
    from trajprep.corpus.stream import CorpusStream
    from trajprep.corpus.variants import Variant
    from trajprep.store import TrackStore

    tmp = None
    store = args.store
    if store is None:
        tmp = tempfile.TemporaryDirectory(prefix="trajprep-bench-stream-")
        store = Path(tmp.name) / "store"
        subprocess.run([sys.executable, "-m", "trajprep", "ingest", "--out", str(store), "eth-ucy"], check=True, cwd=ROOT)
    try:
        stream = CorpusStream(TrackStore.open(store), args.split, args.fold, args.phase, Variant.parse(args.variant), augment=args.augment)
        t0 = time.perf_counter()
        total = stream.num_records
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        nbytes = records = 0
        for block in stream.chunks():
            nbytes += len(block)
            records += block.count(b"\n")
            if records >= args.records:
                break
        own_s = time.perf_counter() - t0

        ds = hf_iterable_dataset(store, args.split, args.fold, args.phase, args.variant, n_shards=args.shards, augment=args.augment)
        t0 = time.perf_counter()
        in_process = sum(1 for _ in itertools.islice(iter(ds), min(args.records, 100_000)))
        in_process_rate = in_process / (time.perf_counter() - t0)
        columns = list(next(iter(ds)))
        loaders = {
            "dicts": (torch.utils.data.DataLoader(ds, batch_size=None, num_workers=args.workers, multiprocessing_context="spawn"), lambda item: 1),
            "lists_of_64": (torch.utils.data.DataLoader(ds, batch_size=64, collate_fn=as_list, num_workers=args.workers, multiprocessing_context="spawn"), len),
            "tokenized_batches_of_64": (
                torch.utils.data.DataLoader(ds.map(tokenize, batched=True, remove_columns=columns), batch_size=64, collate_fn=collate, num_workers=args.workers, multiprocessing_context="spawn"),
                lambda batch: int(batch["input_ids"].shape[0]),
            ),
        }
        arrow = hf_iterable_dataset(store, args.split, args.fold, args.phase, args.variant, n_shards=args.shards, augment=args.augment, arrow=True)
        loaders["arrow_hf_batches_of_1024"] = (
            torch.utils.data.DataLoader(arrow.with_format("arrow").batch(1024), batch_size=None, num_workers=args.workers, multiprocessing_context="spawn"),
            lambda table: len(table.column("id")[0]),
        )
        tables = TorchRecordDataset(store, args.split, args.fold, args.phase, args.variant, n_shards=args.shards, augment=args.augment, tables=True)
        loaders["arrow_torch_tables"] = (
            torch.utils.data.DataLoader(tables, batch_size=None, num_workers=args.workers, multiprocessing_context="spawn"), lambda table: table.num_rows,
        )
        # the same records read from a JSON Lines file (what the paper's trainer reads), same loaders
        import datasets

        sample = Path(tempfile.mkdtemp(prefix="trajprep-bench-stream-file-")) / stream.filename
        with open(sample, "wb") as handle:
            written = 0
            for block in stream.chunks():
                handle.write(block)
                written += block.count(b"\n")
                if written >= args.records:
                    break
        from_file = datasets.load_dataset("json", data_files=str(sample), split="train", cache_dir=str(sample.parent / "cache"))
        loaders["file_lists_of_64"] = (torch.utils.data.DataLoader(from_file, batch_size=64, collate_fn=as_list, num_workers=args.workers, multiprocessing_context="spawn"), len)
        loaders["file_tokenized_batches_of_64"] = (
            torch.utils.data.DataLoader(from_file.map(tokenize, batched=True, remove_columns=columns), batch_size=64, collate_fn=collate, num_workers=args.workers, multiprocessing_context="spawn"),
            lambda batch: int(batch["input_ids"].shape[0]),
        )
        loader_figures = {name: timed(loader, args.records, count) for name, (loader, count) in loaders.items()}
        import shutil

        shutil.rmtree(sample.parent, ignore_errors=True)
        print(json.dumps({
            "file": stream.filename, "file_records": total, "augment": args.augment, "phase_load_s": round(load_s, 2),
            "stream_records": records, "stream_s": round(own_s, 2), "stream_records_per_s": round(records / own_s),
            "stream_mb_per_s": round(nbytes / own_s / 1e6, 1),
            "hf_in_process_records_per_s": round(in_process_rate),
            "hf_workers": args.workers, "hf_shards": args.shards, "dataloader": loader_figures,
            "cores": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
        }, indent=2))
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    main()
