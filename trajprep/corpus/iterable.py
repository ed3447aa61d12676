"""Training datasets over the record stream: records generated while training, never written.

- :func:`hf_iterable_dataset`: a Hugging Face ``datasets.IterableDataset`` with ``n_shards`` shards of
  the file (:mod:`trajprep.corpus.stream`); DataLoader workers and ``split_dataset_by_node`` ranks each
  take whole shards, and ``.map`` / ``.shuffle(seed, buffer_size)`` / ``set_epoch`` are the library's.
- :class:`TorchRecordDataset`: a plain ``torch.utils.data.IterableDataset`` for users without
  ``datasets``; each DataLoader worker (and each rank, given ``rank`` / ``world_size``) streams its
  own shards.

Records come in file order within a shard, as dicts with the exported file's keys and values
(``json.loads`` of its lines), so a trainer sees what ``load_dataset("json", data_files=FILE)``
would give it. The 200 augmentations of a train file are all generated, as the paper's recipe has
them, unless ``augment="sample"`` asks for one drawn augmentation per target and epoch; the epoch
is that of the dataset being iterated (``set_epoch``, which the Hugging Face Trainer calls), this
one or one made from it (``.map``, ``.shuffle``, ``remove_columns``, ``split_dataset_by_node``), in
the main process and in DataLoader workers (:mod:`trajprep.corpus.hf_shards`).

**Arrow** (``arrow=True`` / ``tables=True``): the same records as typed Arrow tables, one per chunk
(:meth:`~trajprep.corpus.stream.CorpusStream.tables`). A DataLoader's main process must rebuild every
Python object its workers send: dicts of nested float lists cross at ~20 k records/s at best (in
lists of 64; ~3 k/s one at a time) however many workers there are, tables at ~100 k/s with two
workers on two cores (``benchmarks/stream.py``): they cross as buffers. The Hugging Face dataset
is then Arrow-backed: ``.with_format("arrow")``, ``.iter(batch_size=...)``, ``.batch(...)`` and
``.map(..., batched=True)`` on it work on tables; iterating it plainly still gives the dicts.

**A phase larger than memory** (its scene files above ``segment_rows`` track rows, 2 M by default):
each process's stream reads it in segments (:mod:`trajprep.corpus.stream`), the same records, the
whole phase never in memory.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from trajprep.corpus.chat import ChatForm
from trajprep.corpus.stream import CorpusStream
from trajprep.corpus.variants import Variant
from trajprep.splits import SplitPart
from trajprep.store import TrackStore
from trajprep.tasks import TASKS, TaskRegistry
from trajprep.windows import SEGMENT_ROWS

if TYPE_CHECKING:
    import datasets
    import pyarrow as pa

DEFAULT_SHARDS = 16
# Chunks of 4 MiB, not the export's 16: a DataLoader worker then peaks at ~480 MB instead of ~530 MB
# (imports of torch + datasets alone: ~340 MB), at the same records per second (benchmarks/stream.py).
WORKER_CHUNK_BYTES = 4 << 20


def _worker_stream(
    store: str, split: str, fold: str, phase: str, variant: str, profile: str, tasks: TaskRegistry, augment: str, seed: int, epoch: int = 0,
    parts: tuple[SplitPart, ...] | None = None, chat: ChatForm | None = None, segment_rows: int = SEGMENT_ROWS,
) -> CorpusStream:
    return CorpusStream(
        TrackStore.open(Path(store)), split, fold, phase, Variant.parse(variant), profile=profile, tasks=tasks, augment=augment, seed=seed, epoch=epoch,
        chunk_bytes=WORKER_CHUNK_BYTES, parts=parts, chat=chat, segment_rows=segment_rows,
    )


def _shard_records(
    shards: list[tuple[int, int]], store: str, split: str, fold: str, phase: str, variant: str, profile: str, tasks: TaskRegistry,
    augment: str = "all", seed: int = 0, epoch: int = 0, parts: tuple[SplitPart, ...] | None = None, chat: ChatForm | None = None,
    segment_rows: int = SEGMENT_ROWS,
) -> Iterator[dict]:
    stream = _worker_stream(store, split, fold, phase, variant, profile, tasks, augment, seed, epoch, parts, chat, segment_rows)
    for shard in shards:
        yield from stream.records(tuple(shard))  # type: ignore[arg-type]


def _shard_tables(
    shards: list[tuple[int, int]], store: str, split: str, fold: str, phase: str, variant: str, profile: str, tasks: TaskRegistry,
    augment: str = "all", seed: int = 0, epoch: int = 0, parts: tuple[SplitPart, ...] | None = None, chat: ChatForm | None = None,
    segment_rows: int = SEGMENT_ROWS,
) -> Iterator[tuple[str, "pa.Table"]]:
    stream = _worker_stream(store, split, fold, phase, variant, profile, tasks, augment, seed, epoch, parts, chat, segment_rows)
    for shard in shards:
        for k, table in enumerate(stream.tables(tuple(shard))):  # type: ignore[arg-type]
            yield f"{shard[0]}-{k}", table


def hf_iterable_dataset(
    store: Path | str,
    split: str,
    fold: str,
    phase: str,
    variant: str,
    *,
    n_shards: int = DEFAULT_SHARDS,
    profile: str = "lmtraj",
    tasks: TaskRegistry = TASKS,
    augment: str = "all",
    seed: int = 0,
    epoch: int = 0,
    arrow: bool = False,
    parts: tuple[SplitPart, ...] | None = None,
    chat: ChatForm | None = None,
    segment_rows: int = SEGMENT_ROWS,
) -> "datasets.IterableDataset":
    """The records of ``<fold>-<phase>-8-12-<variant>.json`` as a ``datasets.IterableDataset``.

    ``augment="sample"``: one drawn augmentation per train forecast target (see
    :mod:`trajprep.corpus.stream`), that of epoch ``epoch + ds.epoch``: ``set_epoch(e)`` on this
    dataset or on any dataset made from it (``.map``, ``.shuffle``, ``split_dataset_by_node``, ...)
    draws epoch e's augmentations (:mod:`trajprep.corpus.hf_shards`); the Hugging Face Trainer calls it.
    ``arrow=True``: Arrow-backed, with the parquet export's features (see the module docstring) — for
    table formats and batches across a DataLoader. ``parts``: explicit split parts instead of the
    split's (as :class:`~trajprep.corpus.stream.CorpusStream`). ``chat``: the chat records of
    ``export --format messages`` / ``prompt-completion`` (:class:`~trajprep.corpus.chat.ChatForm`),
    with their turn columns declared, so a trainer sees the columns before the first record.
    ``segment_rows``: a phase whose scene files hold more track rows is streamed in segments, never
    held whole (each worker's stream: :mod:`trajprep.corpus.stream`; the same records).

    >>> ds = hf_iterable_dataset("out/store", "leave-one-out", "eth", "test", "meter")   # doctest: +SKIP
    >>> ds.n_shards, next(iter(ds))["type"]                                                 # doctest: +SKIP
    (16, 'forecast')
    """
    import datasets

    from trajprep.corpus.hf_shards import StreamShards

    open_stream = partial(
        _worker_stream, str(store), split, fold, phase, variant, profile, tasks, augment, seed, parts=None if parts is None else tuple(parts), chat=chat,
        segment_rows=segment_rows,
    )
    shards = StreamShards(open_stream, [(i, n_shards) for i in range(n_shards)], epoch, arrow=arrow)
    if not arrow and chat is None:
        return datasets.IterableDataset(shards, info=datasets.DatasetInfo(), split=datasets.Split.TRAIN)
    from trajprep.corpus.parquet import record_schema

    features = datasets.Features.from_arrow_schema(record_schema(Variant.parse(variant).units, chat))
    return datasets.IterableDataset(shards, info=datasets.DatasetInfo(features=features), split=datasets.Split.TRAIN)


def _torch_base() -> type:
    import torch.utils.data

    return torch.utils.data.IterableDataset


class TorchRecordDataset(_torch_base()):  # type: ignore[misc]
    """The records of one corpus file for a ``torch.utils.data.DataLoader``.

    The file is cut into ``n_shards`` shards; shard ``s`` goes to rank ``s % world_size`` and, within
    a rank, to DataLoader worker ``(s // world_size) % num_workers``. Every record is seen once per
    pass over all ranks and workers. Start the workers with ``multiprocessing_context="spawn"`` (or
    ``"forkserver"``): a worker forked from a process that has used polars' thread pool can hang.
    ``tables=True``: each item is a ``pyarrow.Table`` of one chunk's records (use ``batch_size=None``).
    ``segment_rows``: a phase whose scene files hold more track rows is streamed in segments, never
    held whole (:mod:`trajprep.corpus.stream`; the same records).
    """

    def __init__(
        self,
        store: Path | str,
        split: str,
        fold: str,
        phase: str,
        variant: str,
        *,
        n_shards: int = DEFAULT_SHARDS,
        rank: int = 0,
        world_size: int = 1,
        profile: str = "lmtraj",
        tasks: TaskRegistry = TASKS,
        augment: str = "all",
        seed: int = 0,
        tables: bool = False,
        parts: tuple[SplitPart, ...] | None = None,
        chat: ChatForm | None = None,
        segment_rows: int = SEGMENT_ROWS,
    ) -> None:
        super().__init__()
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside 0..{world_size - 1}")
        self.args = (str(store), split, fold, phase, variant, profile, tasks)
        self.n_shards, self.rank, self.world_size = n_shards, rank, world_size
        self.augment, self.seed, self.epoch = augment, seed, 0
        self.tables = tables
        self.parts = None if parts is None else tuple(parts)
        self.chat = chat
        self.segment_rows = segment_rows

    def set_epoch(self, epoch: int) -> None:
        """Call before each epoch (as with ``DistributedSampler``): ``augment="sample"`` draws anew."""
        self.epoch = int(epoch)

    def shards(self, worker: int = 0, num_workers: int = 1) -> list[tuple[int, int]]:
        mine = [s for s in range(self.n_shards) if s % self.world_size == self.rank]
        return [(s, self.n_shards) for j, s in enumerate(mine) if j % num_workers == worker]

    def __iter__(self) -> "Iterator[dict | pa.Table]":
        import torch.utils.data

        info = torch.utils.data.get_worker_info()
        worker, count = (0, 1) if info is None else (info.id, info.num_workers)
        shards = self.shards(worker, count)
        if self.tables:
            for _, table in _shard_tables(shards, *self.args, self.augment, self.seed, self.epoch, self.parts, self.chat, self.segment_rows):
                yield table
        else:
            yield from _shard_records(shards, *self.args, self.augment, self.seed, self.epoch, self.parts, self.chat, self.segment_rows)
