"""A whole corpus file streamed to its end (issue #30: a phase in segments): time, records, bytes,
the content's sha256 and peak RSS of ``CorpusStream(...).chunks()`` in this process.

    PYTHONPATH=CHECKOUT python benchmarks/stream_phase.py STORE --split crowd-big --fold crowd --phase test --variant meter-nocontext [--segment-rows N]

Run it under ``/usr/bin/time -v`` for the whole process's figures. ``trajprep`` is imported from
``PYTHONPATH`` (not from beside this script), so two checkouts' runs can be compared, byte for byte
by the sha256: a checkout without ``segment_rows`` (before the stream in segments) holds the phase whole.
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import resource
import sys
import time
from pathlib import Path

# this folder, first on the path, holds a labels.py that would shadow the labels package
if sys.path and Path(sys.path[0] or ".").resolve() == Path(__file__).resolve().parent:
    sys.path.pop(0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path)
    parser.add_argument("--split", default="crowd-time")
    parser.add_argument("--fold", default="crowd")
    parser.add_argument("--phase", default="test")
    parser.add_argument("--variant", default="meter-nocontext")
    parser.add_argument("--segment-rows", type=int, default=None, help="the stream's row budget (default: trajprep.windows.SEGMENT_ROWS)")
    args = parser.parse_args(argv)

    from trajprep.corpus.stream import CorpusStream
    from trajprep.corpus.variants import Variant
    from trajprep.store import TrackStore

    options = {}
    if args.segment_rows is not None:
        if "segment_rows" not in inspect.signature(CorpusStream).parameters:
            raise SystemExit("this checkout's CorpusStream has no segment_rows")
        options["segment_rows"] = args.segment_rows
    t0 = time.perf_counter()
    stream = CorpusStream(TrackStore.open(args.store), args.split, args.fold, args.phase, Variant.parse(args.variant), **options)
    total = stream.num_records
    counted = time.perf_counter() - t0
    digest, nbytes, records, blocks = hashlib.sha256(), 0, 0, 0
    for block in stream.chunks():
        digest.update(block)
        nbytes += len(block)
        records += block.count(b"\n")
        blocks += 1
    if records != total:
        raise SystemExit(f"streamed {records} records, num_records said {total}")
    elapsed = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"in_segments={getattr(stream, 'in_segments', False)} records={records:,} bytes={nbytes:,} blocks={blocks} sha256={digest.hexdigest()}")
    print(f"num_records after {counted:.1f} s; to the end {elapsed:.1f} s ({nbytes / elapsed / 1e6:.0f} MB/s); peak RSS {peak:,.0f} MiB")


if __name__ == "__main__":
    main()
