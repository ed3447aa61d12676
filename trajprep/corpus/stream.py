"""The records of one corpus file, generated on the fly from the track store, whole or in shards.

``CorpusStream(store, split, fold, phase, variant)`` loads the phase (windows, prompt sets, labels,
captions: per target, not per record) and then produces the file's lines in file order with the
export's own assembler, so joining them gives exactly the bytes ``trajprep export`` writes. A shard
``(i, n)`` is the i-th of n contiguous runs of records of nearly equal size, cut between targets
(:func:`shard_segments`, the same cut as ``trajprep export --shards``); the shards concatenate to the
file, and a shard assembles only its own targets.

``augment="sample"`` (on-the-fly augmentation, a change to the paper's recipe): instead of all 200
augmented copies of a train forecast record, each epoch shows one per target, drawn from
``(seed, epoch, target)`` (:func:`trajprep.corpus.augment.sampled_augmentations`); the line is
byte for byte the file's line for that augmentation (same id), so a model sees 1/200 of the
file per epoch, a different augmentation of every target each epoch.

>>> from trajprep.corpus.variants import Variant                      # doctest: +SKIP
>>> s = CorpusStream(TrackStore.open("out/store"), "leave-one-out", "eth", "test", Variant.parse("meter"))  # doctest: +SKIP
>>> s.num_records, next(s.records())["type"]                            # doctest: +SKIP
(364, 'forecast')
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from trajprep.corpus.assemble import ChunkAssembler, FileContext, file_context
from trajprep.corpus.augment import sampled_augmentations
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.inputs import SceneInfo, load_phase, store_captions
from trajprep.corpus.variants import Variant
from trajprep.corpus.shards import shard_segments
from trajprep.corpus.writer import CHUNK_BYTES, RECORD_BYTES_ESTIMATE, output_name
from trajprep.errors import TrajprepError
from trajprep.splits import SplitPart
from trajprep.store import TrackStore
from trajprep.tasks import TASKS, TaskRegistry
from trajprep.windows import WindowOptions

if TYPE_CHECKING:
    import pyarrow as pa

AUGMENT_MODES: tuple[str, ...] = ("all", "sample")


class StreamError(TrajprepError):
    """A phase with nothing to stream, or an unknown augmentation mode."""


@dataclass
class CorpusStream:
    """The records of ``<fold>-<phase>-8-12-<variant>.json``, or with ``chat`` of its chat form's
    ``<...>.<form>.json`` (see the module docstring)."""

    store: TrackStore
    split: str
    fold: str
    phase: str
    variant: Variant
    profile: str = "lmtraj"
    tasks: TaskRegistry = TASKS
    window: WindowOptions = field(default_factory=WindowOptions)
    chunk_bytes: int = CHUNK_BYTES
    parts: tuple[SplitPart, ...] | None = None  # explicit split parts instead of the split's (as ``PhaseSpec``)
    # "all": every augmentation of every forecast record (the paper's files); "sample": one per target
    # and epoch, drawn by corpus.augment.sampled_augmentations(seed, epoch, target) — not the paper's recipe
    augment: str = "all"
    seed: int = 0
    epoch: int = 0
    chat: ChatForm | None = None  # chat records (trajprep.corpus.chat), as export --format messages / prompt-completion
    _ctx: FileContext | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.augment not in AUGMENT_MODES:
            raise StreamError(f"augment must be one of {', '.join(AUGMENT_MODES)}, not {self.augment!r}")

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose augmentations ``augment="sample"`` draws."""
        self.epoch = int(epoch)

    def _sampled(self, kind: str) -> bool:
        return self.augment == "sample" and self.context.records_per_target(kind) > 1

    @property
    def context(self) -> FileContext:
        """The file's arrays (loaded on first use; one phase, never the records)."""
        if self._ctx is None:
            from labels import compute_labels

            from trajprep.corpus.export import split_phases  # export imports this module's neighbours

            from trajprep.corpus.export import PhaseSpec

            if self.parts is None:
                spec = split_phases(self.store, self.split, [self.fold], [self.phase])[0]
            else:
                spec = PhaseSpec(self.fold, self.phase, tuple(self.parts))
            phase = load_phase(self.store, spec.parts, train=spec.train, options=self.window)
            if phase.num_targets == 0:
                raise StreamError(f"{self.fold} {self.phase}: no window to stream")
            captions = None
            if self.variant.multimodal or self.variant.context:
                captions = store_captions(self.store, [SceneInfo(p.dataset, p.scene, p.subset, None, None) for p in spec.parts])
            labels = compute_labels(phase.windows, phase.prompts, self.profile, self.tasks.labelers) if self.variant.multimodal else None
            self._ctx = file_context(phase, self.variant, captions, labels, self.tasks, self.chat)
        return self._ctx

    @property
    def filename(self) -> str:
        name = self.variant.filename(self.fold, self.phase, self.window.obs_len, self.window.pred_len)
        return name if self.chat is None else output_name(name, None, self.chat.format)

    def blocks(self) -> list[tuple[str, int, int]]:
        """(task type, records per target, targets) of each block of the file, in file order."""
        ctx = self.context
        return [(kind, 1 if self._sampled(kind) else ctx.records_per_target(kind), ctx.num_targets) for kind in ctx.task_names]

    @property
    def num_records(self) -> int:
        return sum(per * n for _, per, n in self.blocks())

    def shard_records(self, shard: tuple[int, int]) -> int:
        per = {kind: p for kind, p, _ in self.blocks()}
        return sum(per[kind] * (t1 - t0) for kind, t0, t1 in shard_segments(self.blocks(), *shard))

    def chunks(self, shard: tuple[int, int] = (0, 1)) -> Iterator[bytes]:
        """The shard's lines in file order, as blocks of whole lines (fast: one ``bytes`` per chunk)."""
        ctx = self.context
        assembler = ChunkAssembler()
        per = {kind: p for kind, p, _ in self.blocks()}
        for kind, t0, t1 in shard_segments(self.blocks(), *shard):
            step = max(1, self.chunk_bytes // (per[kind] * RECORD_BYTES_ESTIMATE))
            for s in range(t0, t1, step):
                e = min(s + step, t1)
                if self._sampled(kind):
                    pieces = assembler.pieces(ctx, kind, s, e)
                    chosen = sampled_augmentations(self.seed, self.epoch, np.arange(s, e), ctx.records_per_target(kind))
                    yield assembler.kernel.to_array(pieces.select(chosen)).tobytes()
                else:
                    yield assembler.chunk(ctx, kind, s, e).tobytes()

    def lines(self, shard: tuple[int, int] = (0, 1)) -> Iterator[bytes]:
        """The shard's records as JSON lines (each ending in ``\\n``), in file order."""
        for block in self.chunks(shard):
            yield from block.splitlines(keepends=True)

    def records(self, shard: tuple[int, int] = (0, 1)) -> Iterator[dict]:
        """The shard's records as dicts (``json.loads`` of each line)."""
        for line in self.lines(shard):
            yield json.loads(line)

    def tables(self, shard: tuple[int, int] = (0, 1), threads: bool = False) -> Iterator["pa.Table"]:
        """The shard's records as Arrow tables, one per chunk, typed as ``export --format parquet``
        writes them (:func:`trajprep.corpus.parquet.record_schema`): the values of :meth:`records`,
        in columns a process can hand to another without rebuilding Python objects."""
        from trajprep.corpus.parquet import json_lines_table, record_schema

        schema = record_schema(self.variant.units, self.chat)
        for block in self.chunks(shard):
            yield json_lines_table(block, schema, threads=threads)
