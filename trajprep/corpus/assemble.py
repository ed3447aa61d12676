"""The corpus lines of a range of targets as bytes, assembled without building any record object.

Every record of one task type is the same sequence of pieces: template text, the record's id, a
per-target header, caption and answer, and for each shown point two coordinate pieces —
``(x, `` + ``y), `` in the prompt text, ``[x, `` + ``y], `` in the JSON arrays (the last point of a
trajectory without the trailing ``, ``). A chunk of targets is built in four steps:

1. **Values.** For the track rows the chunk's pedestrians cover (overlapping windows share rows:
   :func:`position_table`), every coordinate an augmentation can produce (each shift, flipped or
   not, per axis) is computed once with the paper's numeric types (float32 metres shifted in place,
   float64 after a flip; int32 pixels) — :func:`coordinate_values`.
2. **Pieces.** Each value is formatted once, vectorised (:mod:`trajprep.corpus.numfmt`), with its
   punctuation, into a byte pool (:class:`trajprep.corpus.kernel.PiecePool`); without augmentation,
   each pedestrian's trajectory segments are assembled once more into whole pieces (:class:`_Segments`).
3. **Index.** Per record, the piece ids in line order, ``pattern[augmentation] + offset[target]``
   (:class:`trajprep.corpus.kernel.Pieces`): an augmentation decides the steps shown (reversed or
   not), which axis comes first (swapped or not) and which shift/flip variant of each value; absent
   prompt members map to the empty piece.
4. **Concatenation.** :class:`trajprep.corpus.kernel.PieceKernel` copies the pieces out in order.

The result is exactly ``json.dumps(round_floats(record)) + "\\n"`` per record
(:mod:`trajprep.corpus.reference`); the tests compare the two byte for byte. A chat record
(``FileContext.chat``, :mod:`trajprep.corpus.chat`) is the same pieces in other constant text: its
turn lists' JSON around the user text (the prompt in the form's framing) and the answer.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from trajprep import prompts
from trajprep.arrays import unique_inverse, unique_sorted
from trajprep.corpus import chat as chat_form
from trajprep.corpus.augment import Augmentations, augmentations
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.inputs import Coordinates, PhaseInput
from trajprep.corpus.kernel import SLACK, PieceKernel, PiecePool, Pieces, PoolData
from trajprep.corpus.layout import CONSTANT, RECORD, TARGET, TEXT, TRAJECTORY, TURN_TEXT, TURNS, TargetValues, context_parts, record_fields, target_values
from trajprep.corpus.numfmt import ByteColumn, NumberFormatter
from trajprep.corpus.variants import Variant
from trajprep.errors import TrajprepError
from trajprep.tasks import POINT, TARGET as TARGET_PED, TASKS, Task, TaskRegistry


def _json_text(text: str) -> bytes:
    """A string's JSON-escaped form without the quotes (text inside a JSON string)."""
    return json.dumps(text)[1:-1].encode("ascii")


class DeferredLabels(Mapping):
    """The label codes of a phase, being computed on a helper thread: a file's first record types
    (forecast, destination) need none, so they are written meanwhile; the first lookup waits."""

    def __init__(self, labels: Future, names: Sequence[str]) -> None:
        self._labels = labels
        self._names = tuple(names)

    def __getitem__(self, name: str) -> np.ndarray:
        return np.asarray(self._labels.result()[name])

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


@dataclass(frozen=True)
class FileContext:
    """Everything needed to produce any chunk of one corpus file (arrays and per-target strings)."""

    variant: Variant
    train: bool
    obs_len: int
    pred_len: int
    traj: np.ndarray            # (P, T, 2) float32 metres or int32 pixels
    flip_centre: np.ndarray     # (P, 2) of each pedestrian row's scene: float64 metres / int32 pixels
    positions: np.ndarray       # (R, 2) the distinct positions: traj[p, t] == positions[first_row[p] + t]
    first_row: np.ndarray       # (P,) int64; overlapping ranges of rows belong to one scene
    members: np.ndarray         # (P, MAX) prompt sets, -1 padded
    size: np.ndarray            # (P,)
    columns: Mapping[str, ByteColumn | tuple[tuple[bytes, ...], np.ndarray]]  # per ``target`` field: its JSON text per target, or (distinct texts, index per target)
    captions: tuple[bytes, ...]  # per scene: the JSON-escaped caption
    target_scene: np.ndarray    # (P,) scene of each target
    labels: Mapping[str, np.ndarray] | None  # label name -> (P,) codes (the coded tasks' labels)
    tasks: TaskRegistry = TASKS
    chat: ChatForm | None = None  # chat records (turns) instead of the paper's observation / forecast
    # the phase's index of target 0 (a segment of a larger phase): record ids count from it
    first_target: int = 0

    @property
    def num_targets(self) -> int:
        return int(self.traj.shape[0])

    @property
    def augmentations(self) -> Augmentations:
        return augmentations(self.train)

    @property
    def task_names(self) -> tuple[str, ...]:
        """The file's task types, in file order."""
        return self.tasks.for_variant(self.variant.multimodal)

    def records_per_target(self, kind: str) -> int:
        return self.augmentations.count if self.tasks[kind].augmented else 1


def _json_column(values: TargetValues, numbers: NumberFormatter) -> ByteColumn | tuple[tuple[bytes, ...], np.ndarray]:
    """A per-target field as JSON text: integers formatted per target, other values once each."""
    if values.integers is not None:
        return numbers.integer(values.integers)
    return tuple(json.dumps(v).encode() for v in values.table), np.asarray(values.index, dtype=np.int64)


def file_context(
    phase: PhaseInput, variant: Variant, captions: Sequence[str] | None, labels: object | None, tasks: TaskRegistry = TASKS,
    chat: ChatForm | None = None, kinds: Sequence[str] | None = None,
) -> FileContext:
    """Gather the arrays and per-target strings of one file (per target, not per record).

    ``kinds``: the task types the context will make chunks of (default: all of the variant's), so
    ``labels`` need hold only theirs (a segmented export builds a context per type and segment)."""
    w = phase.windows
    coords: Coordinates = phase.coordinates(variant.units)
    scene = phase.target_scene
    numbers = NumberFormatter()
    flip_centre = coords.flip_centre[scene] if len(phase.scenes) else np.zeros((0, 2))
    needs_caption = variant.multimodal or variant.context
    if needs_caption and captions is None:
        raise TrajprepError(f"variant {variant.name} needs scene captions")
    escaped = [_json_text(c) for c in captions] if needs_caption else [b""] * len(phase.scenes)
    positions, first_row = position_table(coords.traj, flip_centre, w.track_row)
    label_arrays = None
    needed = [tasks[k].label for k in (tasks.for_variant(variant.multimodal) if kinds is None else kinds) if tasks[k].coded]
    if needed:
        if labels is None:
            raise TrajprepError(f"variant {variant.name} needs labels")
        label_arrays = labels if isinstance(labels, DeferredLabels) else {k: np.asarray(labels[k]) for k in dict.fromkeys(needed)}  # type: ignore[index]
    return FileContext(
        variant=variant,
        train=phase.train,
        obs_len=w.obs_len,
        pred_len=w.pred_len,
        traj=coords.traj,
        flip_centre=flip_centre,
        positions=positions,
        first_row=first_row,
        members=phase.prompts.members,
        size=phase.prompts.size,
        columns={k: _json_column(v, numbers) for k, v in target_values(phase).items()},
        captions=tuple(escaped),
        target_scene=scene,
        labels=label_arrays,
        tasks=tasks,
        chat=chat,
        first_target=phase.first_target,
    )


# Pedestrian-windows per block of the position table's writes and checks (~10 MB of row indices)
POSITION_BLOCK = 1 << 16


def position_table(traj: np.ndarray, centre: np.ndarray, track_row: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(positions (R, 2), first_row (P,)) with ``traj[p, t] == positions[first_row[p] + t]``.

    Overlapping windows of one pedestrian show the same track rows (a window slides one frame at a
    time), so the corpus formats each row once instead of once per window. The rows come from
    ``Windows.track_row``; the table is checked bit for bit against ``traj``, and windows whose rows
    overlap must share a flip centre (one scene). Without ``track_row``, or if a check fails, every
    pedestrian-window gets rows of its own.
    """
    P, T = traj.shape[:2]
    point = np.dtype(f"u{2 * traj.dtype.itemsize}") if 2 * traj.dtype.itemsize in (4, 8) else None
    fallback = (traj.reshape(P * T, 2), np.arange(P, dtype=np.int64) * T)
    if track_row is None or point is None or track_row.shape != (P,) or P == 0 or int(track_row.min()) < 0:
        return fallback
    first = track_row.astype(np.int64)
    R = int(first.max()) + T
    if R > P * T:  # sparser than one row per step: no gain
        return fallback
    points = np.ascontiguousarray(traj).view(point).reshape(P, T)  # one item per (x, y) pair
    table = np.zeros(R, dtype=point)
    steps = np.arange(T)
    # in blocks of pedestrians: the (P, T) row index and gathered copy are never whole (they were a
    # segment's peak memory in export); the table is the same, and every row is checked after all are written
    blocks = [(s, min(P, s + POSITION_BLOCK)) for s in range(0, P, POSITION_BLOCK)]
    for s, e in blocks:
        table[first[s:e, None] + steps] = points[s:e]
    if not all(np.array_equal(table[first[s:e, None] + steps], points[s:e]) for s, e in blocks):
        return fallback
    order = np.argsort(first, kind="stable")
    overlap = first[order][1:] < first[order][:-1] + T
    c = centre[order]
    if not np.array_equal(c[1:][overlap], c[:-1][overlap]):
        return fallback
    return table.view(traj.dtype).reshape(R, 2), first


def coordinate_values(base: np.ndarray, centre: np.ndarray, shifts: np.ndarray | None, flips: np.ndarray) -> np.ndarray:
    """(U, T, 2, NJ, NF): every coordinate each shift and flip makes, in the paper's numeric types.

    Metres: ``a += shift`` keeps float32 (numpy adds in float64 and stores float32), ``-a + centre``
    then gives float64. Pixels stay int32 throughout. ``shifts=None``: the positions as they are —
    not even ``+ 0``, which would turn -0.0 into 0.0 (the paper's forecast records always add a shift,
    its other five types never do).
    """
    is_float = np.issubdtype(base.dtype, np.floating)
    out = np.empty(base.shape + (1 if shifts is None else shifts.size, flips.size), dtype=np.float64 if is_float else np.int64)
    for j, s in enumerate([None] if shifts is None else shifts.tolist()):
        if s is None:
            shifted = base
        elif is_float:
            shifted = (base.astype(np.float64) + s).astype(np.float32)
        else:
            shifted = base + np.int32(s)
        for f, flip in enumerate(flips.tolist()):
            if not flip:
                out[..., j, f] = shifted
            elif is_float:
                out[..., j, f] = (-shifted).astype(np.float64) + centre[:, None, :]
            else:
                out[..., j, f] = -shifted + centre[:, None, :].astype(np.int32)
    return out


@dataclass(frozen=True)
class _CoordPieces:
    """Piece ids of every value of a chunk as the first / second coordinate of a point."""

    first: int    # open + v + ", "
    second: int   # v + close + ", "
    last: int     # v + close (a trajectory's last point)


def _coordinate_pool(text: ByteColumn, js: ByteColumn, n: int) -> tuple[PoolData, _CoordPieces, _CoordPieces]:
    """One pool of the empty piece, then per format the first / second / last forms of ``n`` values.

    ``text`` and ``js`` hold 2n rows each (first forms, then second forms); the last forms are the
    second forms without their trailing separator (same bytes, shorter).
    """
    sep = len(prompts.TRAJ_SEPARATOR)
    blocks = [text.data.ravel(), js.data.ravel(), np.zeros(SLACK, dtype=np.uint8)]
    if text.data.size + js.data.size >= 1 << 31:
        raise ValueError("a chunk's coordinate pool must stay below 2 GiB")
    starts = [np.zeros(1, dtype=np.int32)]
    lengths = [np.zeros(1, dtype=np.int32)]
    ids = []
    offset = 0
    for col in (text, js):
        absolute = (offset + np.arange(2 * n, dtype=np.int64) * col.width + col.start).astype(np.int32)
        length = col.length.astype(np.int32)
        first_id = 1 + sum(s.shape[0] for s in starts[1:])
        ids.append(_CoordPieces(first_id, first_id + n, first_id + 2 * n))
        starts += [absolute, absolute[n:]]
        lengths += [length, length[n:] - sep]
        offset += col.data.size
    pool = PoolData(np.concatenate(blocks), np.concatenate(starts), np.concatenate(lengths))
    return pool, ids[0], ids[1]


def _chunk_rows(first: np.ndarray, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, row0, owner): the position rows that the ranges ``first[u] : first[u] + T`` cover, each
    once, in runs of overlapping ranges; ``rows[row0[u] + t] == first[u] + t``; ``owner`` is one ``u``
    per row whose range covers it (a run is one scene: :func:`position_table`)."""
    order = np.argsort(first, kind="stable")
    s = first[order]
    new = np.ones(s.shape[0], dtype=bool)
    new[1:] = s[1:] >= s[:-1] + T
    run = np.cumsum(new) - 1
    starts = s[new]
    last = np.append(np.flatnonzero(new)[1:], s.shape[0]) - 1
    length = s[last] + T - starts
    local_start = np.cumsum(length) - length
    row0 = np.empty_like(first)
    row0[order] = s - starts[run] + local_start[run]
    rows = np.repeat(starts - local_start, length) + np.arange(int(length.sum()))
    return rows, row0, np.repeat(order[new], length)


@dataclass(frozen=True)
class _Segments:
    """First piece ids of whole trajectory segments, one piece per pedestrian of a chunk (``id + u``).

    Without augmentation every record shows a pedestrian's steps in the same order, so each segment
    (``[x, y], [x, y], ...`` of the observed or future steps, and ``(x, y), ...`` the same in the
    prompt text) is built once per chunk and then copied whole by every record that shows it.
    """

    obs_json: int
    pred_json: int
    obs_text: int
    pred_text: int


def _point_pattern(pc: _CoordPieces, first_off: np.ndarray, second_off: np.ndarray, step: np.ndarray, per_step: int) -> np.ndarray:
    """(A, 2L) piece ids of the points at ``step`` (A, L) relative to a pedestrian's first value:
    two pieces per point, the last point without its trailing separator."""
    A, L = step.shape
    pattern = np.empty((A, 2 * L), dtype=np.int64)
    pattern[:, 0::2] = pc.first + np.reshape(first_off, (-1, 1)) + step * per_step
    pattern[:, 1::2] = pc.second + np.reshape(second_off, (-1, 1)) + step * per_step
    pattern[:, -1] += pc.last - pc.second
    return pattern


@dataclass(frozen=True)
class _Coordinates:
    """The formatted coordinates of a chunk's pedestrians (shared by the chunk's record types)."""

    owner: FileContext       # keeps the context alive while cached (the cache key is its id)
    peds: np.ndarray         # (U,) pedestrian rows
    local: np.ndarray        # (n_t, M) position of each prompt member in ``peds``
    row0: np.ndarray         # (U,) int64: the local position row of each pedestrian's first step
    pool: PoolData
    empty: int
    text: _CoordPieces
    json: _CoordPieces
    segments: _Segments | None  # without augmentation


# Formatted coordinates kept between chunks without augmentation: a file's record types after the
# forecast (and a val/test file's forecast) cover the same targets in the same chunks.
COORDINATE_CACHE_BYTES = 48 << 20   # per worker process (bounds the tree's memory)


@dataclass
class ChunkAssembler:
    """Builds chunks of corpus lines; keeps its number tables, compiled kernel and recent coordinates."""

    numbers: NumberFormatter = field(default_factory=NumberFormatter)
    kernel: PieceKernel = field(default_factory=PieceKernel)
    cache_bytes: int = COORDINATE_CACHE_BYTES
    _cache: dict = field(default_factory=dict, repr=False)

    def forget(self) -> None:
        """Drop the kept coordinates (and the contexts they keep alive)."""
        self._cache.clear()

    def chunk(self, ctx: FileContext, kind: str, start: int, stop: int) -> np.ndarray:
        """(bytes,) uint8: the lines of type ``kind`` for targets ``start:stop``."""
        return self.kernel.to_array(self.pieces(ctx, kind, start, stop))

    def _coordinates(self, ctx: FileContext, start: int, stop: int, aug: Augmentations, shifted: bool) -> _Coordinates:
        key = (id(ctx), start, stop, aug.count, shifted)
        if key in self._cache:
            return self._cache[key]
        if shifted and aug.count == 1 and not np.any(aug.shift):
            # a shift by (0, 0) changes nothing but -0.0: reuse the unshifted coordinates unless one occurs
            plain = self._coordinates(ctx, start, stop, aug, shifted=False)
            base = ctx.traj[plain.peds]
            if not (np.issubdtype(base.dtype, np.floating) and np.any((base == 0) & np.signbit(base))):
                return plain
        members = ctx.members[start:stop]
        present = np.arange(members.shape[1])[None, :] < ctx.size[start:stop, None]
        peds, local = unique_inverse(np.where(present, members, members[:, :1]))
        rows, row0, owner = _chunk_rows(ctx.first_row[peds], ctx.obs_len + ctx.pred_len)
        shifts, flips = unique_sorted(aug.shift), unique_sorted(aug.flip)
        values = coordinate_values(ctx.positions[rows][:, None, :], ctx.flip_centre[peds[owner]], shifts if shifted else None, flips).ravel()
        pixel = ctx.variant.units == "pixel"
        sep = prompts.COORD_SEPARATOR.encode()
        tail = prompts.TRAJ_SEPARATOR.encode()
        text = self.numbers.format(values, "int" if pixel else "fixed2", ((prompts.COORD_PREFIX.encode(), sep), (b"", prompts.COORD_SUFFIX.encode() + tail)))
        js = self.numbers.format(values, "int" if pixel else "json6", ((b"[", b", "), (b"", b"]" + b", ")))
        pool, text_ids, json_ids = _coordinate_pool(text, js, values.size)
        segments = None
        if aug.count == 1 and not (aug.flip[0] or aug.swap[0] or aug.reverse[0] or np.any(aug.shift)):
            pool, segments = self._with_segments(pool, text_ids, json_ids, row0, ctx.obs_len, ctx.obs_len + ctx.pred_len)
        coords = _Coordinates(ctx, peds, local.reshape(members.shape), row0, pool, 0, text_ids, json_ids, segments)
        if aug.count == 1:
            # The six record types visit the same chunks in turn: keep the first ones that fit
            # (evicting would miss every time on that cyclic pattern); forget other files' chunks.
            for other in [k for k in self._cache if k[0] != key[0]]:
                del self._cache[other]
            if sum(c.pool.nbytes for c in self._cache.values()) + coords.pool.nbytes <= self.cache_bytes:
                self._cache[key] = coords
        return coords

    def _with_segments(self, pool: PoolData, text: _CoordPieces, js: _CoordPieces, row0: np.ndarray, obs_len: int, T: int) -> tuple[PoolData, _Segments]:
        """``pool`` extended by the four trajectory segments of every pedestrian (identity augmentation:
        one shift, no flip, so a value's pieces are ``2 * row + axis``)."""
        U = row0.shape[0]
        no_pool = PoolData(np.zeros(SLACK, dtype=np.uint8), np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int32))
        offset = (row0 * 2).astype(np.int32)[:, None]
        size = pool.data.shape[0] - SLACK
        blocks, starts, lengths = [pool.data[:size]], [pool.start], [pool.length]
        first_ids = []
        for pc, lo, hi in ((js, 0, obs_len), (js, obs_len, T), (text, 0, obs_len), (text, obs_len, T)):
            pattern = _point_pattern(pc, np.zeros(1, dtype=np.int64), np.ones(1, dtype=np.int64), np.arange(lo, hi)[None, :], 2)
            segment = Pieces(pool, no_pool, pattern.astype(np.int32), offset, np.zeros(pattern.shape[1], dtype=np.int32), 0)
            data = self.kernel.to_array(segment)
            length = pool.length[pattern + offset].sum(axis=1)
            if int(length.sum()) != data.shape[0]:
                raise TrajprepError("trajectory segments: written bytes differ from their pieces' lengths")
            first_ids.append(pool.count + U * len(first_ids))
            blocks.append(data)
            starts.append((size + np.cumsum(length) - length).astype(np.int32))
            lengths.append(length.astype(np.int32))
            size += data.shape[0]
        if size >= 1 << 31:
            raise ValueError("a chunk's coordinate pool must stay below 2 GiB")
        blocks.append(np.zeros(SLACK, dtype=np.uint8))
        return PoolData(np.concatenate(blocks), np.concatenate(starts), np.concatenate(lengths)), _Segments(*first_ids)

    def pieces(self, ctx: FileContext, kind: str, start: int, stop: int) -> Pieces:
        """The pieces of the lines of type ``kind`` for targets ``start:stop`` (ids continue the file's count)."""
        if not 0 <= start <= stop <= ctx.num_targets:
            raise ValueError(f"targets {start}:{stop} outside 0:{ctx.num_targets}")
        task = ctx.tasks[kind]
        aug = ctx.augmentations if task.augmented else augmentations(False)
        # 1-2. every coordinate value of the chunk's pedestrians, formatted once with its punctuation;
        # only augmented records shift (a shift by 0 still turns -0.0 into 0.0)
        coords = self._coordinates(ctx, start, stop, aug, shifted=task.augmented)
        return _RecordPieces(ctx, task, aug, coords, start, stop, self.numbers).build()


class _RecordPieces:
    """3. The piece ids of one chunk's records, walking :func:`trajprep.corpus.layout.record_fields`
    (as the reference writer does).

    Row (target i, augmentation a) = ``pattern[a, c] + offset[i, block[c]]`` column by column
    (:class:`trajprep.corpus.kernel.Pieces`); offset column 0 is all zeros, for the constant pieces.
    A value's id is ``((row0[u] + t) * 2 + axis) * NJ * NF + j * NF + f`` (shift j, flip f).
    """

    def __init__(self, ctx: FileContext, task: Task, aug: Augmentations, coords: _Coordinates, start: int, stop: int, numbers: NumberFormatter) -> None:
        self.ctx, self.task, self.coords, self.numbers = ctx, task, coords, numbers
        self.start, self.stop, self.n_t, self.A = start, stop, stop - start, aug.count
        self.pool = PiecePool(coords.pool.count)
        T = ctx.obs_len + ctx.pred_len
        shifts, flips = unique_sorted(aug.shift), unique_sorted(aug.flip)
        NJ, NF = shifts.size, flips.size
        self.per_step = 2 * NJ * NF
        jx, jy = np.searchsorted(shifts, aug.shift[:, 0]), np.searchsorted(shifts, aug.shift[:, 1])
        f = np.searchsorted(flips, aug.flip)
        # swap shows the y column first: y shifted by sy (and flipped about the y centre)
        self.first_off = np.where(aug.swap, NJ * NF + jy * NF, jx * NF) + f   # (A,)
        self.second_off = np.where(aug.swap, jx * NF, NJ * NF + jy * NF) + f
        steps = np.where(aug.reverse[:, None], np.arange(T)[::-1][None, :], np.arange(T)[None, :])
        self.steps = {"obs": steps[:, : ctx.obs_len], "pred": steps[:, ctx.obs_len :]}
        self.present = np.arange(ctx.members.shape[1])[None, :] < ctx.size[start:stop, None]  # (n_t, M)
        self.segments = coords.segments if self.A == 1 else None
        self.patterns: list[np.ndarray] = []   # (A, w) each
        self.offsets: list[np.ndarray] = [np.zeros(self.n_t, dtype=np.int64)]  # (n_t,) each; negative: the empty piece
        self.column_block: list[np.ndarray] = []
        self.pending: list[bytes] = []  # constant text not yet added: adjacent constants become one piece
        self.captions: np.ndarray | None = None

    # -- blocks of columns

    def block(self, pattern: np.ndarray, offset: np.ndarray | None) -> None:
        if self.pending:
            piece = b"".join(self.pending)
            self.pending.clear()
            self.block(np.array([[self.pool.add(piece)]]), None)
        self.patterns.append(np.broadcast_to(pattern, (self.A, pattern.shape[-1])))
        if offset is not None:
            self.offsets.append(offset)
        self.column_block.append(np.full(pattern.shape[-1], len(self.offsets) - 1 if offset is not None else 0, dtype=np.int32))

    def const(self, piece: bytes) -> None:
        self.pending.append(piece)

    def per_target(self, ids: np.ndarray) -> None:
        self.block(np.zeros((1, 1), dtype=np.int64), ids.reshape(self.n_t))

    def points(self, u: np.ndarray, step: np.ndarray, pc: _CoordPieces, show: np.ndarray | None = None) -> None:
        """Two pieces per point of pedestrians ``u`` (n_t,) at ``step`` (A, L)."""
        offset = self.coords.row0[u] * self.per_step
        if show is not None:
            offset = np.where(show, offset, -1)
        self.block(_point_pattern(pc, self.first_off, self.second_off, step, self.per_step), offset)

    def trajectory(self, u: np.ndarray, segment: str, step: np.ndarray, pc: _CoordPieces, show: np.ndarray | None = None) -> None:
        """The points of pedestrians ``u`` at ``step``: one segment piece each where there are segments."""
        if self.segments is None:
            self.points(u, step, pc, show)
            return
        ids = getattr(self.segments, segment) + u
        self.per_target(ids if show is None else np.where(show, ids, -1))

    # -- the record's values

    def target_field(self, name: str) -> None:
        column, s, e = self.ctx.columns[name], self.start, self.stop
        if isinstance(column, ByteColumn):
            self.per_target(self.pool.add_rows(column.data[s:e], column.start[s:e], column.length[s:e]) + np.arange(self.n_t))
        else:
            self.per_target(self.pool.add_bytes(column[0]) + column[1][s:e])

    def histories(self) -> None:
        ctx, local = self.ctx, self.coords.local
        hist_head, hist_tail = prompts.HISTORY_TEMPLATE.split("{text}")
        for k in range(ctx.members.shape[1]):
            show = self.present[:, k]
            lead = "" if k == 0 else " "
            self.per_target(np.where(show, self.pool.add(_json_text(lead + hist_head.format(i=k) + prompts.TRAJ_PREFIX)), -1))
            self.trajectory(local[:, k], "obs_text", self.steps["obs"], self.coords.text, show)
            self.per_target(np.where(show, self.pool.add(_json_text(prompts.TRAJ_SUFFIX + hist_tail.format(obs_len=ctx.obs_len))), -1))

    def prompt(self, framing: str = "t5") -> None:
        """The question and context in ``framing`` (the paper's ``observation``: t5)."""
        head, tail = chat_form.user_frame(self.task.question_text(pred_len=self.ctx.pred_len), framing)
        self.const(_json_text(head))
        for j, part in enumerate(context_parts(self.task, self.ctx.variant.context)):
            if j:
                self.const(b" ")
            if part == "caption":
                if self.captions is None:
                    self.captions = self.pool.add_bytes(self.ctx.captions) + self.ctx.target_scene[self.start : self.stop]
                self.per_target(self.captions)
            else:
                self.histories()
        if tail:
            self.const(_json_text(tail))

    def answer(self) -> None:
        task, ctx, u0, text = self.task, self.ctx, self.coords.local[:, 0], self.coords.text
        fill = {"target": TARGET_PED, "pred_len": ctx.pred_len}
        if task.answer_kind == TRAJECTORY:
            a_head, a_tail = task.answer.split("{text}")
            self.const(_json_text(a_head.format(**fill) + prompts.TRAJ_PREFIX))
            self.trajectory(u0, "pred_text", self.steps["pred"], text)
            self.const(_json_text(prompts.TRAJ_SUFFIX + a_tail.format(**fill)))
        elif task.answer_kind == POINT:
            a_head, a_tail = task.answer.split("{coord}")
            self.const(_json_text(a_head.format(**fill)))
            self.points(u0, np.full((self.A, 1), ctx.obs_len + ctx.pred_len - 1), text)
            self.const(_json_text(a_tail.format(**fill)))
        else:
            if ctx.labels is None:
                raise TrajprepError(f"{task.name} records need labels")
            answers = task.answers()
            codes = ctx.labels[task.label][self.start : self.stop].astype(np.int64)  # type: ignore[index]
            if codes.size and (codes.min() < 0 or codes.max() >= len(answers)):
                raise TrajprepError(f"{task.name} label out of range ({codes.min()}..{codes.max()})")
            self.per_target(self.pool.add_bytes([_json_text(a) for a in answers]) + codes)

    def turns(self, roles: Sequence[str]) -> None:
        """A chat record's turn list: ``[{"role": ..., "content": ...}, ...]``."""
        chat = self.ctx.chat
        if chat is None:
            raise TrajprepError("chat turns in a file without a chat form")
        self.const(b"[")
        for j, role in enumerate(roles):
            self.const((b", " if j else b"") + b'{"role": ' + json.dumps(role).encode() + b', "content": "')
            source = TURN_TEXT[role]
            if source == "system":
                if chat.system_prompt is None:
                    raise TrajprepError("a system turn without a system prompt")
                self.const(_json_text(chat.system_prompt))
            elif source == "user":
                self.prompt(chat.framing)
            else:
                self.answer()
            self.const(b'"}')
        self.const(b"]")

    def build(self) -> Pieces:
        for i, entry in enumerate(record_fields(self.ctx.chat)):
            self.const((b'{"' if i == 0 else b', "') + entry.key.encode() + b'": ')
            if entry.kind == RECORD:
                first = self.ctx.first_target  # a segment's ids go on from the phase's earlier targets
                n = np.arange((first + self.start) * self.A, (first + self.stop) * self.A) if self.task.augmented else np.arange(first + self.start, first + self.stop)
                ids = self.numbers.integer(n)
                self.block(np.arange(self.A)[:, None], self.pool.add_rows(ids.data, ids.start, ids.length) + np.arange(self.n_t) * self.A)
            elif entry.kind == CONSTANT:
                self.const(json.dumps({"type": self.task.name}[entry.source]).encode())
            elif entry.kind == TARGET:
                self.target_field(entry.source)
            elif entry.kind == TRAJECTORY:
                self.const(b"[")
                self.trajectory(self.coords.local[:, 0], entry.source + "_json", self.steps[entry.source], self.coords.json)
                self.const(b"]")
            elif entry.kind == TEXT:
                self.const(b'"')
                self.prompt() if entry.source == "prompt" else self.answer()
                self.const(b'"')
            elif entry.kind == TURNS:
                self.turns(entry.roles)
            else:
                raise TrajprepError(f"record field {entry.key}: unknown kind {entry.kind!r}")
        self.const(b"}\n")
        self.block(np.zeros((1, 0), dtype=np.int64), None)  # adds the pending constant text
        pattern = np.concatenate(self.patterns, axis=1).astype(np.int32)
        offset = np.stack(self.offsets, axis=1).astype(np.int32)
        return Pieces(self.coords.pool, self.pool.freeze(), np.ascontiguousarray(pattern), offset, np.concatenate(self.column_block), self.coords.empty)


def chunk_bytes(ctx: FileContext, kind: str, start: int, stop: int) -> bytes:
    """The lines of type ``kind`` for targets ``start:stop`` (a one-off assembler)."""
    return ChunkAssembler().chunk(ctx, kind, start, stop).tobytes()
