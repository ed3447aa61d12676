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

**A phase larger than memory** (issue #30): where its scene files hold more than ``segment_rows``
track rows (:func:`trajprep.corpus.inputs.segmented`, the rule ``trajprep export`` follows, and its
default :data:`~trajprep.windows.SEGMENT_ROWS`), the stream never holds the phase: one counting pass
over its windows gives :meth:`CorpusStream.blocks` (so ``num_records`` and ``shard_records`` are
exact), and each chunk is built from the context of the segment holding its targets, per task type
(:class:`trajprep.corpus.segmented.SegmentedPhase`, the export's machinery: record ids go on from the
segment's first target, a chunk straddling a segment end comes in two blocks). The lines are the
same bytes, shards the same cut, ``augment="sample"`` the same draw (by the phase's target index);
only :attr:`CorpusStream.context`, the whole phase's arrays, is refused (:class:`SegmentedStreamError`).
Cost: the segments' windows are made again for each task type and each shard (as for export).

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
from trajprep.corpus.augment import augmentations, sampled_augmentations
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.inputs import SceneInfo, load_phase, phase_rows, segmented, store_captions
from trajprep.corpus.variants import Variant
from trajprep.corpus.shards import shard_segments
from trajprep.corpus.writer import CHUNK_BYTES, RECORD_BYTES_ESTIMATE, Chunk, output_name
from trajprep.errors import TrajprepError
from trajprep.splits import SplitPart
from trajprep.store import TrackStore
from trajprep.tasks import TASKS, TaskRegistry
from trajprep.windows import SEGMENT_ROWS, WindowOptions

if TYPE_CHECKING:
    import pyarrow as pa

    from trajprep.corpus.export import PhaseSpec
    from trajprep.corpus.segmented import Layout, SegmentedPhase

AUGMENT_MODES: tuple[str, ...] = ("all", "sample")


class StreamError(TrajprepError):
    """A phase with nothing to stream, or an unknown augmentation mode."""


class SegmentedStreamError(StreamError):
    """The whole phase's :class:`~trajprep.corpus.assemble.FileContext` was asked of a stream that
    reads its phase in segments (it is never held whole)."""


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
    # a phase whose scene files hold more track rows is streamed in segments of about this many
    # (bounded memory, the same lines: see the module docstring); as ExportOptions.segment_rows
    segment_rows: int = SEGMENT_ROWS
    _ctx: FileContext | None = field(default=None, repr=False)
    _spec: "PhaseSpec | None" = field(default=None, repr=False)
    _segmented: bool | None = field(default=None, repr=False)
    _layout: "Layout | None" = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.augment not in AUGMENT_MODES:
            raise StreamError(f"augment must be one of {', '.join(AUGMENT_MODES)}, not {self.augment!r}")
        if self.segment_rows < 1:
            raise StreamError(f"segment_rows must be positive (got {self.segment_rows})")

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose augmentations ``augment="sample"`` draws."""
        self.epoch = int(epoch)

    def _sampled(self, kind: str) -> bool:
        return self.augment == "sample" and self._records_per_target(kind) > 1

    def _phase_spec(self) -> "PhaseSpec":
        if self._spec is None:
            from trajprep.corpus.export import PhaseSpec, split_phases  # export imports this module's neighbours

            if self.parts is None:
                self._spec = split_phases(self.store, self.split, [self.fold], [self.phase])[0]
            else:
                self._spec = PhaseSpec(self.fold, self.phase, tuple(self.parts))
        return self._spec

    @property
    def in_segments(self) -> bool:
        """Whether the phase is streamed in segments (its scene files hold more than
        ``segment_rows`` track rows: :func:`trajprep.corpus.inputs.segmented`, export's rule)."""
        if self._segmented is None:
            self._segmented = segmented(self.store, self._phase_spec().parts, self.segment_rows)
        return self._segmented

    def _captions(self) -> list[str] | None:
        if not (self.variant.multimodal or self.variant.context):
            return None
        return store_captions(self.store, [SceneInfo(p.dataset, p.scene, p.subset, None, None) for p in self._phase_spec().parts])

    def _records_per_target(self, kind: str) -> int:
        if not self.in_segments:
            return self.context.records_per_target(kind)
        # FileContext.records_per_target without a context (no segment is made to count)
        return augmentations(self._phase_spec().train).count if self.tasks[kind].augmented else 1

    @property
    def context(self) -> FileContext:
        """The file's arrays (loaded on first use; one phase, never the records). A phase streamed in
        segments has none: :class:`SegmentedStreamError` (use the chunks, lines, records or tables)."""
        if self._ctx is None:
            from labels import compute_labels

            spec = self._phase_spec()
            if self.in_segments:
                rows = phase_rows(self.store, spec.parts)
                raise SegmentedStreamError(
                    f"{self.fold} {self.phase}: {rows:,} track rows (more than segment_rows={self.segment_rows:,}) are streamed in "
                    "segments, never held whole, so the stream has no whole-phase FileContext; use its blocks(), chunks(), lines(), "
                    "records() or tables() (the same records), or pass a larger segment_rows to hold the phase whole"
                )
            phase = load_phase(self.store, spec.parts, train=spec.train, options=self.window)
            if phase.num_targets == 0:
                raise StreamError(f"{self.fold} {self.phase}: no window to stream")
            captions = self._captions()
            labels = compute_labels(phase.windows, phase.prompts, self.profile, self.tasks.labelers) if self.variant.multimodal else None
            self._ctx = file_context(phase, self.variant, captions, labels, self.tasks, self.chat)
        return self._ctx

    def _segments(self) -> "SegmentedPhase":
        from trajprep.corpus.segmented import SegmentedPhase

        spec = self._phase_spec()
        return SegmentedPhase(self.store, spec.parts, spec.train, self.window, self.segment_rows, self.profile, self.tasks, self.chat)

    def _targets(self) -> int:
        """The phase's targets, counted once in one pass over its segments' windows."""
        if self._layout is None:
            layout = self._segments().layout()
            if layout.targets == 0:
                raise StreamError(f"{self.fold} {self.phase}: no window to stream")
            self._layout = layout
        return self._layout.targets

    @property
    def filename(self) -> str:
        name = self.variant.filename(self.fold, self.phase, self.window.obs_len, self.window.pred_len)
        return name if self.chat is None else output_name(name, None, self.chat.format)

    def blocks(self) -> list[tuple[str, int, int]]:
        """(task type, records per target, targets) of each block of the file, in file order."""
        if self.in_segments:
            targets = self._targets()
            return [(kind, 1 if self._sampled(kind) else self._records_per_target(kind), targets) for kind in self.tasks.for_variant(self.variant.multimodal)]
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
        if self.in_segments:
            yield from self._segment_chunks(shard)
            return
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

    def _segment_chunks(self, shard: tuple[int, int]) -> Iterator[bytes]:
        """:meth:`chunks` of a phase in segments: the same chunks over the phase's targets, each cut
        at segment ends and built from its segment's context (one segment's alive at a time)."""
        blocks = self.blocks()
        per = {kind: p for kind, p, _ in blocks}
        plan = []
        for kind, t0, t1 in shard_segments(blocks, *shard):
            step = max(1, self.chunk_bytes // (per[kind] * RECORD_BYTES_ESTIMATE))
            plan.extend(Chunk(self.filename, kind, s, min(s + step, t1), (min(s + step, t1) - s) * per[kind]) for s in range(t0, t1, step))
        phase, captions = self._segments(), self._captions()
        assembler = ChunkAssembler()
        contexts: dict[str, FileContext] = {}

        def make(seg, kind: str) -> FileContext:
            return phase.context(seg, self.variant, captions, (kind,))

        for c in phase.chunks(plan, contexts, make, assembler.forget):
            ctx = contexts[c.key]
            if self._sampled(c.kind):
                pieces = assembler.pieces(ctx, c.kind, c.start, c.stop)
                # drawn by the phase's target index, as the whole phase's stream draws them
                chosen = sampled_augmentations(self.seed, self.epoch, ctx.first_target + np.arange(c.start, c.stop), ctx.records_per_target(c.kind))
                yield assembler.kernel.to_array(pieces.select(chosen)).tobytes()
            else:
                yield assembler.chunk(ctx, c.kind, c.start, c.stop).tobytes()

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
