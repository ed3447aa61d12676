"""Vectorised per-track resampling onto a frame grid (shared by the official-release readers).

Tracks are given as flat arrays sorted by (track, frame) with strictly increasing frames inside a
track; a track is the contiguous block ``start[g] : start[g] + count[g]`` and the blocks tile the
arrays (as :func:`group_bounds` returns them). No Python loop runs over tracks or rows.

>>> import numpy as np
>>> start, count = group_bounds(np.array([1, 1, 2, 2]))
>>> g, q = grid_frames(np.array([0, 20]), np.array([30, 40]), 10)
>>> g.tolist(), q.tolist()
([0, 0, 0, 0, 1, 1, 1], [0, 10, 20, 30, 20, 30, 40])
>>> interpolate(start, count, np.array([0., 30., 20., 40.]), np.array([[0.], [3.], [2.], [4.]]), g, q)[:, 0].tolist()
[0.0, 1.0, 2.0, 3.0, 2.0, 3.0, 4.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from trajprep.arrays import lexsort_unless_sorted


def group_bounds(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first index, length) of each run of equal values in a sorted key array."""
    keys = np.asarray(keys)
    if keys.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    counts = np.diff(np.concatenate([starts, [keys.size]]))
    return starts.astype(np.int64), counts.astype(np.int64)


def grid_frames(first: np.ndarray, last: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Every ``first[g] + k*step <= last[g]`` for each group g: (group index, frame), group-major.

    ``first`` and ``last`` are integer grid end points (already on the grid); empty where last < first.
    """
    first = np.asarray(first, dtype=np.int64)
    last = np.asarray(last, dtype=np.int64)
    counts = np.maximum((last - first) // step + 1, 0)
    group = np.repeat(np.arange(first.size, dtype=np.int64), counts)
    within = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    return group, first[group] + within * step


def inside_grid(first_frame: np.ndarray, last_frame: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid end points of the multiples of ``step`` inside [first_frame, last_frame] (no extrapolation)."""
    first_frame = np.asarray(first_frame, dtype=np.float64)
    last_frame = np.asarray(last_frame, dtype=np.float64)
    return (np.ceil(first_frame / step) * step).astype(np.int64), (np.floor(last_frame / step) * step).astype(np.int64)


def nearest_grid(first_frame: np.ndarray, last_frame: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid end points rounded half up to the nearest multiple of ``step``.

    This is how the ETH/UCY benchmark files were cut from the official annotations (a track's first
    and last frame snap to the nearest 10-frame instant, so up to half a step is extrapolated).
    """
    first_frame = np.asarray(first_frame, dtype=np.float64)
    last_frame = np.asarray(last_frame, dtype=np.float64)
    return (np.floor(first_frame / step + 0.5) * step).astype(np.int64), (np.floor(last_frame / step + 0.5) * step).astype(np.int64)


def interpolate(
    start: np.ndarray,
    count: np.ndarray,
    frames: np.ndarray,
    values: np.ndarray,
    query_group: np.ndarray,
    query_frames: np.ndarray,
    *,
    extrapolate: bool = False,
) -> np.ndarray:
    """Piecewise-linear value of each query (group, frame) from that group's samples.

    ``values`` is (N, k). Outside a group's frame range the end segment is extended linearly when
    ``extrapolate``, else held at the end sample. A one-sample group yields its sample.
    Returns (M, k) float64.
    """
    return _interpolate(start, count, frames, values, query_group, query_frames, extrapolate)[0]


def left_sample(
    start: np.ndarray, count: np.ndarray, frames: np.ndarray, query_group: np.ndarray, query_frames: np.ndarray
) -> np.ndarray:
    """Row index of the last sample at or before each query frame (the group's first sample if none)."""
    idx, _ = _segments(start, count, frames, query_group, query_frames)
    frames = np.asarray(frames, dtype=np.float64)
    q = np.asarray(query_frames, dtype=np.float64)
    nxt = np.minimum(idx + 1, start[query_group] + count[query_group] - 1)
    return np.where(frames[nxt] <= q, nxt, idx)


def resample_tracks(
    keys: np.ndarray,
    frames: np.ndarray,
    values: np.ndarray,
    lines: np.ndarray,
    step: int,
    max_frame: int | None = None,
    *,
    max_gap: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each track (a run of equal ``keys``) linearly on the multiples of ``step`` inside its frame range
    (and <= ``max_frame``): (key, frame, values (M, k), line of the sample at or before) per grid row.

    With ``max_gap``, a track is cut where two consecutive samples lie more than ``max_gap`` frames
    apart and each piece is resampled alone: no grid row is ever bridged across such a gap.

    >>> k, f, v, _ = resample_tracks(np.array([1, 1, 1, 1]), np.array([0, 5, 10, 40]),
    ...                              np.array([[0.], [.5], [1.], [4.]]), np.arange(4), 10, max_gap=20)
    >>> f.tolist(), v[:, 0].tolist()
    ([0, 10, 40], [0.0, 1.0, 4.0])
    """
    keys = np.asarray(keys)
    pieces = keys if max_gap is None else gap_pieces(keys, frames, max_gap)
    start, count = group_bounds(pieces)
    first, last = inside_grid(frames[start], frames[start + count - 1], step)
    if max_frame is not None:
        last = np.minimum(last, max_frame // step * step)
    group, grid = grid_frames(first, last, step)
    values = interpolate(start, count, frames, values, group, grid)
    return keys[start][group], grid, values, np.asarray(lines)[left_sample(start, count, frames, group, grid)]


def gap_pieces(keys: np.ndarray, frames: np.ndarray, max_gap: float) -> np.ndarray:
    """A piece number per row, sorted like the rows: a new piece starts with each new key and after
    every gap of more than ``max_gap`` frames between consecutive samples of one key.

    >>> gap_pieces(np.array([7, 7, 7, 8]), np.array([0, 1, 9, 9]), 2).tolist()
    [0, 0, 1, 2]
    """
    keys = np.asarray(keys)
    frames = np.asarray(frames, dtype=np.float64)
    if keys.size == 0:
        return np.zeros(0, dtype=np.int64)
    new = np.concatenate([[False], (keys[1:] != keys[:-1]) | (np.diff(frames) > max_gap)])
    return np.cumsum(new).astype(np.int64)


def _segments(
    start: np.ndarray, count: np.ndarray, frames: np.ndarray, query_group: np.ndarray, query_frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each query, the index i of its segment [i, i+1] (clamped into the group) and the group end."""
    frames = np.asarray(frames, dtype=np.float64)
    start = np.asarray(start, dtype=np.int64)
    count = np.asarray(count, dtype=np.int64)
    qg = np.asarray(query_group, dtype=np.int64)
    q = np.asarray(query_frames, dtype=np.float64)
    if frames.size == 0:
        return np.zeros(q.size, dtype=np.int64), np.zeros(q.size, dtype=np.int64)
    # One monotonic key over all groups: group g's frames live in [g*span, (g+1)*span).
    if int(count.sum()) != frames.size:
        raise ValueError("resample: groups must tile the sample arrays")
    lo = frames.min()
    span = frames.max() - lo + 1.0
    gid = np.repeat(np.arange(start.size, dtype=np.float64), count)
    keys = gid * span + (frames - lo)
    qkey = qg * span + np.clip(q - lo, 0.0, span - 1.0)
    idx = np.searchsorted(keys, qkey, side="right") - 1
    first = start[qg]
    last = first + count[qg] - 1
    idx = np.clip(idx, first, np.maximum(last - 1, first))
    return idx, last


def _interpolate(
    start: np.ndarray,
    count: np.ndarray,
    frames: np.ndarray,
    values: np.ndarray,
    query_group: np.ndarray,
    query_frames: np.ndarray,
    extrapolate: bool,
) -> tuple[np.ndarray, np.ndarray]:
    values = np.asarray(values, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.float64)
    q = np.asarray(query_frames, dtype=np.float64)
    if q.size == 0:
        return np.zeros((0,) + values.shape[1:]), np.zeros(0, dtype=np.int64)
    idx, last = _segments(start, count, frames, query_group, query_frames)
    nxt = np.minimum(idx + 1, last)
    f0, f1 = frames[idx], frames[nxt]
    width = f1 - f0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(width > 0, (q - f0) / np.where(width > 0, width, 1.0), 0.0)
    if not extrapolate:
        t = np.clip(t, 0.0, 1.0)
    v0, v1 = values[idx], values[nxt]
    return v0 + t[:, None] * (v1 - v0), idx


@dataclass(frozen=True)
class FrameClock:
    """The frame clock of a scene (docs/data-layout.md, "The track convention"): ``frame`` counts
    ticks of ``hz = source_fps * ticks_per_frame``, the coarsest clock on which every multiple of the
    sampling period is a whole tick, so ``time_s = frame / hz`` exactly and two consecutive samples
    of a track are ``step`` ticks apart.

    >>> c = frame_clock(9.0); (c.ticks_per_frame, c.hz, c.step)
    (5, 45.0, 18)
    >>> c = frame_clock(25.0); (c.ticks_per_frame, c.hz, c.step)
    (1, 25.0, 10)
    """

    source_fps: float     # frames per second of the source's own frame numbers
    ticks_per_frame: int  # clock ticks per source frame (1: the source's frame numbers themselves)
    step: int             # ticks per sampling period

    @property
    def hz(self) -> float:
        return float(self.source_fps * self.ticks_per_frame)

    def metadata(self) -> dict[str, object]:
        """The scene metadata entry ``frame_clock``."""
        return {
            "hz": self.hz,
            "source_fps": float(self.source_fps),
            "ticks_per_source_frame": int(self.ticks_per_frame),
            "source_frame": "frame" if self.ticks_per_frame == 1 else f"frame / {self.ticks_per_frame}",
        }


def frame_clock(fps: float, period_s: float = 0.4) -> FrameClock:
    """The frame clock of a source at ``fps`` sampled every ``period_s`` (:class:`FrameClock`).

    >>> frame_clock(16.0).hz, frame_clock(7.0).step, frame_clock(2.5).step
    (80.0, 14, 1)
    """
    step = Fraction(fps).limit_denominator(10**6) * Fraction(period_s).limit_denominator(10**6)
    if step <= 0:
        raise ValueError(f"frame_clock: no clock for {fps} fps and a {period_s} s period")
    return FrameClock(float(fps), step.denominator, step.numerator)


# Agent ids of tracks cut at gaps, as every cutting reader numbers them: ``track * 1000 + piece``.
PIECE_ID_STRIDE = 1000
PIECE_ID_SCHEME = "track * 1000 + piece (pieces of a track cut at gaps, from 0 in time order; agent_id // 1000 is the track)"
_MAX_TRACK_ID = (2**63 - 1) // PIECE_ID_STRIDE - 1


def track_pieces(keys: np.ndarray, frames: np.ndarray, max_step: float) -> np.ndarray:
    """The piece of each row inside its track (from 0 in time order), rows sorted by (key, frame):
    a new piece starts after every step of more than ``max_step`` between two samples of one key.

    >>> track_pieces(np.array([7, 7, 7, 8]), np.array([0, 1, 9, 9]), 2).tolist()
    [0, 0, 1, 0]
    """
    keys = np.asarray(keys)
    if keys.size == 0:
        return np.zeros(0, dtype=np.int64)
    pieces = gap_pieces(keys, frames, max_step)
    key_start, key_count = group_bounds(keys)
    return (pieces - np.repeat(pieces[key_start], key_count)).astype(np.int64)


def piece_agent_ids(key: np.ndarray, piece: np.ndarray, *, path: Path | None = None, lines: np.ndarray | None = None) -> np.ndarray:
    """``key * 1000 + piece`` (``agent_id // 1000`` is the source's track id; monotone in (key, piece),
    so pedestrians keep their order). A track id beyond ±9.2e15 or a track cut into 1000 pieces or
    more is refused: an :class:`~trajprep.errors.InputFormatError` naming ``path`` and the row's line
    when ``path`` is given, else a ValueError.

    >>> piece_agent_ids(np.array([7, 7, 8]), np.array([0, 1, 0])).tolist()
    [7000, 7001, 8000]
    """
    key, piece = np.asarray(key, dtype=np.int64), np.asarray(piece, dtype=np.int64)
    bad = np.flatnonzero((piece >= PIECE_ID_STRIDE) | (np.abs(key) > _MAX_TRACK_ID))
    if bad.size:
        i = int(bad[0])
        problem = (f"track cut into more than {PIECE_ID_STRIDE} pieces" if piece[i] >= PIECE_ID_STRIDE
                   else f"track id beyond ±{_MAX_TRACK_ID} (agent ids are track * {PIECE_ID_STRIDE} + piece)")
        if path is None:
            raise ValueError(f"track {int(key[i])}: {problem}")
        from trajprep.errors import InputFormatError

        raise InputFormatError(path, None if lines is None else int(np.asarray(lines)[i]), f"track {int(key[i])}", problem)
    return key * PIECE_ID_STRIDE + piece


def cut_tracks(keys: np.ndarray, frames: np.ndarray, step: int, *, path: Path | None = None, lines: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(agent id, piece) of rows already on their grid, sorted by (key, frame): each stretch between
    two missing grid instants (a step of more than ``step`` frames) is its own agent,
    ``key * 1000 + piece`` (:func:`piece_agent_ids`).

    >>> cut_tracks(np.array([3, 3, 3, 4]), np.array([0, 10, 30, 0]), 10)[0].tolist()
    [3000, 3000, 3001, 4000]
    """
    piece = track_pieces(keys, frames, step)
    return piece_agent_ids(keys, piece, path=path, lines=lines), piece


def cut_scene_gaps(frames: np.ndarray, agents: np.ndarray, step: int, *, path: Path | None = None,
                   lines: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The track convention's cut (docs/data-layout.md) on one scene's rows in any order: where some
    agent has two consecutive rows more than ``step`` frames apart, every agent of the scene becomes
    ``agent * 1000 + piece`` and (ids, piece) is returned, rows in their order; else (``agents``, None)
    (a scene without a gap keeps its source ids, so stores of gap-free sources do not change).

    >>> cut_scene_gaps(np.array([20, 0, 10, 0]), np.array([1, 1, 1, 2]), 10)[1] is None
    True
    >>> cut_scene_gaps(np.array([30, 0, 10, 0]), np.array([1, 1, 1, 2]), 10)[0].tolist()
    [1001, 1000, 1000, 2000]
    """
    frames, agents = np.asarray(frames), np.asarray(agents)
    order = lexsort_unless_sorted(frames, agents)
    sorted_piece = track_pieces(agents[order], frames[order], step)
    if not sorted_piece.any():
        return agents, None
    piece = np.empty_like(sorted_piece)
    piece[order] = sorted_piece
    return piece_agent_ids(agents, piece, path=path, lines=lines), piece


def resample_clock(
    keys: np.ndarray,
    frames: np.ndarray,
    values: np.ndarray,
    lines: np.ndarray,
    clock: FrameClock,
    *,
    max_gap_frames: float | None = None,
    max_frame: int | None = None,
    path: Path | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each track (a run of equal ``keys``, rows in time order) linearly on the multiples of the
    period on ``clock``, cut where two samples lie more than ``max_gap_frames`` source frames apart
    (each piece resampled alone: never bridged, never extrapolated). ``frames`` are source frames
    (integers; floats for a clock of seconds times fps); ``max_frame`` bounds the ticks.

    Returns (agent id ``key * 1000 + piece``, frame in ticks of ``clock``, values (M, k), line of
    the sample at or before, piece) per row.

    >>> a, f, v, _, _ = resample_clock(np.array([1, 1, 1]), np.array([0, 16, 96]), np.array([[0.], [1.], [6.]]),
    ...                                np.arange(3), frame_clock(16.0), max_gap_frames=20)
    >>> a.tolist(), f.tolist(), v[:, 0].tolist()
    ([1000, 1000, 1000, 1001], [0, 32, 64, 480], [0.0, 0.4, 0.8, 6.0])
    """
    keys = np.asarray(keys)
    frames = np.asarray(frames)
    integral = np.issubdtype(frames.dtype, np.integer)
    ticks = frames.astype(np.int64) * clock.ticks_per_frame if integral else frames.astype(np.float64) * clock.ticks_per_frame
    gap = np.inf if max_gap_frames is None else max_gap_frames * clock.ticks_per_frame
    pieces = gap_pieces(keys, ticks, gap)  # numbered 0, 1, ... in row order: piece i starts at start[i]
    piece_grid, grid, out, line = resample_tracks(pieces, ticks, values, lines, clock.step, max_frame)
    start, _ = group_bounds(pieces)
    key_start, key_count = group_bounds(keys)
    within = pieces - np.repeat(pieces[key_start], key_count)
    key, piece = keys[start][piece_grid], within[start][piece_grid]
    return piece_agent_ids(key, piece, path=path, lines=line), np.asarray(grid, dtype=np.int64), out, line, piece


def cut_metadata(agents: np.ndarray, piece: np.ndarray) -> dict[str, object]:
    """The scene metadata of a cutting reader: its id scheme and ``split_tracks``, the tracks stored as
    two agents or more (a piece without an instant on the grid stores nothing)."""
    agents = np.unique(np.asarray(agents))
    tracks, per_track = np.unique(agents // PIECE_ID_STRIDE, return_counts=True)
    return {"agent_id": PIECE_ID_SCHEME, "split_tracks": int((per_track > 1).sum())}


def resampling_metadata(method: str, native_step_s: float, step_s: float, max_gap_s: float | None, rows_in: int, rows_out: int) -> dict[str, object]:
    """The scene metadata entry ``resampling``: how a reader put its native samples on the 0.4 s grid.

    >>> resampling_metadata("linear", 0.5, 0.4, 0.5, 10, 12)["method"]
    'linear'
    """
    return {
        "method": method,
        "native_step_s": float(native_step_s),
        "step_s": float(step_s),
        "max_gap_s": None if max_gap_s is None else float(max_gap_s),
        "rows_in": int(rows_in),
        "rows_out": int(rows_out),
    }
