"""The examples iterable behind :func:`trajprep.corpus.iterable.hf_iterable_dataset`: the stream's
shards as a ``datasets`` data source that knows the epoch of the dataset iterating it.

``datasets`` keeps the epoch on the dataset object (``IterableDataset.set_epoch``) and gives it to no
generator: 4.x uses it only to reseed ``.shuffle``, 5.x also reorders the shards and calls
``shift_rngs(epoch)`` on the examples iterables. ``.map``, ``.shuffle``, ``remove_columns``,
``with_format`` and ``split_dataset_by_node`` each return a new dataset (at epoch 0), and the Hugging
Face Trainer calls ``set_epoch`` on the one it is given, rarely the one trajprep built; what they all
pass on is this examples iterable. So the epoch ``augment="sample"`` draws is read where ``datasets`` calls into it
(:func:`iterating_dataset_epoch`):

- when an iteration starts (``__iter__`` / ``iter_arrow()``, plain methods, so they run where the
  iterator is made, not where it is first advanced): the dataset being iterated is on the call
  stack — datasets 4.x always, 5.x unless a shuffle or an interleave pulls its sources in threads;
- in ``shift_rngs``, which datasets 5.x calls from the dataset's own ``_prepare_ex_iterable_for_iteration``
  / ``_iter_pytorch`` whenever the epoch is not 0 (and in each DataLoader worker), before any thread.

Neither (a 5.x thread at epoch 0, which 5.x shifts for every other epoch) means epoch 0. In a
DataLoader worker the dataset is the worker's copy, whose epoch datasets keeps in shared memory, so
``persistent_workers=True`` follows ``set_epoch`` too. ``datasets`` has no public constructor for a
data source; this class follows its ``_BaseExamplesIterable`` contract of 4.0 and 5.2 (shuffle,
shard, reshard, resumable state), checked by tests/test_iterable.py and tests/test_trainer.py on both.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from copy import copy, deepcopy
from typing import Any

import datasets
import numpy as np
from datasets.iterable_dataset import _BaseExamplesIterable


def iterating_dataset_epoch() -> int | None:
    """The epoch (``set_epoch``) of the ``datasets.IterableDataset`` whose iteration runs the caller:
    the nearest frame of ``datasets.iterable_dataset`` whose ``self`` is one (its ``__iter__``,
    ``_iter_pytorch``, ``iter``, ``_prepare_ex_iterable_for_iteration``); None outside one."""
    frame = sys._getframe(1)
    while frame is not None:
        if frame.f_globals.get("__name__") == "datasets.iterable_dataset":
            owner = frame.f_locals.get("self")
            if isinstance(owner, datasets.IterableDataset):
                return owner.epoch
        frame = frame.f_back
    return None


class StreamShards(_BaseExamplesIterable):
    """Shards ``(i, n)`` of one corpus stream as a ``datasets`` examples iterable.

    ``open_stream(epoch=e)`` gives the :class:`~trajprep.corpus.stream.CorpusStream` (opened once per
    iteration: one phase load per DataLoader worker; a phase in segments is never loaded whole, one
    counting pass instead); its ``records(shard)`` or, with ``arrow``,
    ``tables(shard)`` are the shards' contents. The epoch is ``first_epoch`` plus the iterating
    dataset's.
    """

    def __init__(self, open_stream: Callable[..., Any], shards: list[tuple[int, int]], first_epoch: int = 0, *, arrow: bool = False) -> None:
        super().__init__()
        self.open_stream, self.shards, self.first_epoch, self.arrow = open_stream, list(shards), int(first_epoch), arrow
        self.dataset_epoch: int | None = None  # told by shift_rngs (datasets 5.x)
        self._sleep_on_threads_shutdown = False  # datasets 5.x asks every source

    def _derived(self, shards: list[tuple[int, int]]) -> "StreamShards":
        other = copy(self)
        other.shards, other._state_dict = list(shards), None
        return other

    @property
    def num_shards(self) -> int:
        return len(self.shards)

    def shuffle_data_sources(self, generator: np.random.Generator) -> "StreamShards":
        order = deepcopy(generator).permutation(len(self.shards))
        return self._derived([self.shards[i] for i in order])

    def shard_data_sources(self, num_shards: int, index: int, contiguous: bool = True) -> "StreamShards":
        return self._derived([self.shards[i] for i in self.split_shard_indices_by_worker(num_shards, index, contiguous=contiguous)])

    def reshard_data_sources(self) -> "StreamShards":
        return self._derived(self.shards)  # a stream shard is not cut further

    def shift_rngs(self, value: int) -> "StreamShards":
        # datasets 5.x: value is the epoch, or in a worker also the worker's index; the epoch itself
        # is read from the dataset calling us, so the two never add up
        other = self._derived(self.shards)
        other._state_dict = self._state_dict
        found = iterating_dataset_epoch()
        other.dataset_epoch = found if found is not None else (self.dataset_epoch or 0) + value
        return other

    def _init_state_dict(self) -> dict:
        self._state_dict = {"shard_idx": 0, "shard_example_idx": 0, "type": self.__class__.__name__}
        return self._state_dict

    def _epoch(self) -> int:
        found = iterating_dataset_epoch()
        current = found if found is not None else (self.dataset_epoch or 0)
        return self.first_epoch + current

    def __iter__(self) -> Iterator[tuple[str, dict]]:
        # not a generator: the epoch is read now, where the iterator is made
        return self._walk(self._epoch(), tables=False)

    @property
    def iter_arrow(self) -> Callable[[], Iterator[tuple[str, Any]]] | None:
        return self._iter_arrow if self.arrow else None

    def _iter_arrow(self) -> Iterator[tuple[str, Any]]:
        return self._walk(self._epoch(), tables=True)

    def _walk(self, epoch: int, tables: bool) -> Iterator[tuple[str, Any]]:
        """The shards' records (or tables) from the saved position on, counting progress in
        ``_state_dict`` (shard, rows into it) as datasets' own sources do."""
        state = self._state_dict
        start, skip = (state["shard_idx"], state["shard_example_idx"]) if state else (0, 0)
        if start >= len(self.shards):
            return
        stream = self.open_stream(epoch=epoch)
        for shard in self.shards[start:]:
            row = 0
            chunks = stream.tables(shard) if self.arrow else ([record] for record in stream.records(shard))
            for k, chunk in enumerate(chunks):
                size = chunk.num_rows if self.arrow else 1
                if row + size <= skip:
                    row += size
                    continue
                if row < skip:
                    chunk, row = chunk.slice(skip - row), skip
                if tables:
                    row += chunk.num_rows
                    if state:
                        state["shard_example_idx"] = row
                    yield f"{shard[0]}-{k}", chunk
                    continue
                for record in chunk.to_pylist() if self.arrow else chunk:
                    if state:
                        state["shard_example_idx"] = row + 1
                    yield f"{shard[0]}-{row}", record
                    row += 1
            skip = 0
            if state:
                state["shard_idx"] += 1
                state["shard_example_idx"] = 0
