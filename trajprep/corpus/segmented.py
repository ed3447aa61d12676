"""A phase exported in segments (issue #30): bounded memory for a phase far larger than memory.

A phase whose scene files hold more than ``SEGMENT_ROWS`` track rows (:func:`trajprep.corpus.inputs.segmented`)
is never held whole. Its windows and prompt sets come in consecutive segments of ~``max_rows`` rows
(:func:`trajprep.corpus.inputs.phase_inputs`); a file is still written in its plan's chunks (type by
type in file order, targets in order: :func:`trajprep.corpus.writer.plan_chunks` over the whole
phase's targets), each chunk built from the :class:`~trajprep.corpus.assemble.FileContext` of the
segment that holds its targets, ids counting from the segment's ``first_target``. A chunk that
straddles two segments is built in two parts; the second ends it (``Chunk.joined``), so a compressed
file still has one frame per planned chunk, and every file has the bytes of a whole-phase export.

Cost: the segments are made again for every task type of a file (file order is type by type), so a
multimodal file (six types) makes the phase's windows and prompt sets six times, plus once to count
its targets (:meth:`SegmentedPhase.layout`: windows without prompt sets); labels are computed per segment for the coded types
only, each type its own labeler. Worker processes (``--jobs``) are not used: they are forked with
the contexts, which here change per segment (the files are built in-process, same bytes).

:class:`trajprep.corpus.stream.CorpusStream` streams such a phase with the same machinery (its own
chunk sizes, cut by :meth:`SegmentedPhase.chunks`; :meth:`SegmentedPhase.layout` only counting).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

from trajprep.corpus.assemble import FileContext, file_context
from trajprep.corpus.augment import Augmentations
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.inputs import PhaseInput, phase_inputs
from trajprep.corpus.variants import Variant
from trajprep.corpus.writer import Chunk, ExportError
from trajprep.splits import SplitPart
from trajprep.store import TrackStore
from trajprep.tasks import TaskRegistry
from trajprep.windows import WindowOptions, phase_prompts


@dataclass(frozen=True)
class FileShape:
    """What writing a file needs of its context beyond its chunks (manifest counts), without the
    arrays: a segmented phase's sample context is dropped before its files are written."""

    task_names: tuple[str, ...]
    augmentations: Augmentations
    num_targets: int
    per_target: tuple[int, ...]  # records per target of each type

    @classmethod
    def of(cls, ctx: FileContext, targets: int) -> "FileShape":
        return cls(ctx.task_names, ctx.augmentations, targets, tuple(ctx.records_per_target(k) for k in ctx.task_names))

    def records_per_target(self, kind: str) -> int:
        return self.per_target[self.task_names.index(kind)]


@dataclass(frozen=True)
class Layout:
    """What one pass over a segmented phase found: each segment's (first target, targets), and what
    the pass's ``sample`` made of the first non-empty segment (e.g. its bytes per target)."""

    segments: tuple[tuple[int, int], ...]
    sampled: Any

    @property
    def targets(self) -> int:
        return sum(n for _, n in self.segments)


@dataclass(frozen=True)
class SegmentedPhase:
    """One fold and phase read in segments; contexts for the chunks of its files."""

    store: TrackStore
    parts: tuple[SplitPart, ...]
    train: bool
    window: WindowOptions
    max_rows: int
    profile: str
    tasks: TaskRegistry
    chat: ChatForm | None

    def inputs(self) -> Iterator[PhaseInput]:
        """The segments, in phase order (made again at every call)."""
        return phase_inputs(self.store, self.parts, train=self.train, options=self.window, max_rows=self.max_rows)

    def layout(self, sample: Callable[[PhaseInput], Any] | None = None) -> Layout:
        """The targets of every segment (one pass over the phase's windows, without prompt sets),
        and ``sample`` of the first non-empty one (made then: one segment is held at a time; None:
        counting only, ``Layout.sampled`` None)."""
        segments, sampled, found = [], None, sample is None
        for seg in phase_inputs(self.store, self.parts, train=self.train, options=self.window, max_rows=self.max_rows, with_prompts=False):
            segments.append((seg.first_target, seg.num_targets))
            if not found and seg.num_targets:
                # the first targets' prompt sets: a fresh train shuffle is where the phase's starts
                sampled, found = sample(replace(seg, prompts=phase_prompts(seg.windows, train=self.train))), True
            del seg
        return Layout(tuple(segments), sampled)

    def context(self, seg: PhaseInput, variant: Variant, captions: Sequence[str] | None, kinds: Sequence[str]) -> FileContext:
        """The context of ``seg`` for chunks of ``kinds``, with the labels (this segment's) of those
        of them that are coded."""
        wanted = {self.tasks[k].label for k in kinds if self.tasks[k].coded}
        labels = None
        if wanted:
            from labels import compute_labels

            labels = compute_labels(seg.windows, seg.prompts, self.profile, tuple((n, f) for n, f in self.tasks.labelers if n in wanted))
        return file_context(seg, variant, captions, labels, self.tasks, self.chat, kinds=kinds)

    def chunks(
        self, plan: Sequence[Chunk], contexts: dict[str, FileContext], make: Callable[[PhaseInput, str], FileContext],
        forget: Callable[[], None] = lambda: None,
    ) -> Iterator[Chunk]:
        """The chunks of ``plan`` (one file's, or one shard's: chunks of the whole phase's targets in
        file order) cut at segment ends, each keyed to its segment's context, which is put in
        ``contexts`` (the runner's) just before its first chunk and replaces the one before (a runner
        builds a chunk before it asks for the next, so one segment's context is alive at a time);
        ``forget``: drop what the runner keeps of the contexts it was given (its assembler's cache)."""
        i = 0
        while i < len(plan):
            j = i
            while j < len(plan) and plan[j].kind == plan[i].kind:
                j += 1
            group, kind, i = plan[i:j], plan[i].kind, j
            lo, hi = group[0].start, group[-1].stop
            c = 0
            for seg in self.inputs():
                f0, f1 = seg.first_target, seg.first_target + seg.num_targets
                if f1 <= lo or f0 == f1:
                    continue
                if f0 >= hi:
                    break
                key = f"{plan[0].key}@{kind}@{f0}"
                ctx = make(seg, kind)
                contexts.clear()
                contexts[key] = ctx
                while c < len(group) and group[c].start < f1:
                    g = group[c]
                    s, e = max(g.start, f0), min(g.stop, f1)
                    per = g.records // (g.stop - g.start)
                    yield Chunk(key, kind, s - f0, e - f0, (e - s) * per, joined=g.stop > f1)
                    if g.stop > f1:
                        break  # its other part is in the next segment
                    c += 1
                # (before the next segment is made: never two segments' contexts at once)
                contexts.clear()
                forget()
                del ctx, seg
            if c < len(group):
                raise ExportError(f"{kind}: the phase's segments end at fewer targets than counted ({group[c].start}); was the store changed during the export?")
        contexts.clear()
