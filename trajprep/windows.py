"""Fixed-length windows of a scene (8 observed + 12 future steps), as flat arrays plus offsets.

This reproduces the Social-GAN loader that LMTraj uses (``../shared/spec/lmtraj-corpus.md`` §1–2):
window ``k`` of a scene file covers the sorted unique frame ids ``frames[k : k+20]``; a pedestrian
belongs to it when present at all 20 of them; positions are rounded to 4 decimals and stored as
float32; a window is kept with at least 2 such pedestrians.

>>> import numpy as np
>>> frames = np.repeat(np.arange(0, 200, 10), 2); agents = np.tile([1, 2], 20)
>>> xy = np.stack([np.arange(40) * 0.1, np.zeros(40)], axis=1)
>>> w = build_windows(frames, agents, xy, scene="toy")
>>> w.num_windows, w.num_peds, w.traj.shape
(1, 2, (2, 20, 2))
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from trajprep.arrays import runs_of_sorted, unique_sorted

if TYPE_CHECKING:
    from trajprep.readers.base import SplitSpec

OBS_LEN = 8
PRED_LEN = 12
NON_LINEAR_THRESHOLD = 0.02
MAX_PROMPT_PEDS = 5  # the target and its 4 nearest neighbours


@dataclass(frozen=True)
class WindowOptions:
    obs_len: int = OBS_LEN
    pred_len: int = PRED_LEN
    stride: int = 1
    min_peds: int = 2
    non_linear_threshold: float = NON_LINEAR_THRESHOLD

    @property
    def seq_len(self) -> int:
        return self.obs_len + self.pred_len


@dataclass(frozen=True)
class Windows:
    """All target-windows of a phase. ``P`` pedestrian-windows grouped into ``W`` windows.

    Pedestrians of window ``w`` are rows ``offsets[w]:offsets[w+1]`` (ascending agent id), like
    Social-GAN's ``seq_start_end``. Every pedestrian of a window is a target once.
    """

    scene: np.ndarray       # (W,) str: scene name of each window
    frame: np.ndarray       # (W,) int64: first frame id of each window
    offsets: np.ndarray     # (W + 1,) int64
    agent_id: np.ndarray    # (P,) int64
    traj: np.ndarray        # (P, obs_len + pred_len, 2) float32, metres (or the file's units)
    non_linear: np.ndarray  # (P,) bool
    obs_len: int = OBS_LEN
    # (P,) where each pedestrian-window's first position sits in the phase's table of track rows
    # (agent-major, frame order; parts one after another): step t is row track_row + t, so windows
    # that overlap share rows (the corpus formats each row once). None: not known.
    track_row: np.ndarray | None = None

    @property
    def num_windows(self) -> int:
        return int(self.frame.shape[0])

    @property
    def num_peds(self) -> int:
        return int(self.agent_id.shape[0])

    @property
    def pred_len(self) -> int:
        return int(self.traj.shape[1]) - self.obs_len

    @property
    def n_ped(self) -> np.ndarray:
        """(W,) pedestrians per window."""
        return np.diff(self.offsets)

    @property
    def window_index(self) -> np.ndarray:
        """(P,) the window of each pedestrian row."""
        return np.repeat(np.arange(self.num_windows), self.n_ped)

    @property
    def ped_index(self) -> np.ndarray:
        """(P,) each pedestrian's index within its window."""
        return np.arange(self.num_peds) - np.repeat(self.offsets[:-1], self.n_ped)

    @property
    def obs(self) -> np.ndarray:
        return self.traj[:, : self.obs_len]

    @property
    def pred(self) -> np.ndarray:
        return self.traj[:, self.obs_len :]


def empty_windows(options: WindowOptions = WindowOptions()) -> Windows:
    return Windows(
        scene=np.zeros(0, dtype=object),
        frame=np.zeros(0, dtype=np.int64),
        offsets=np.zeros(1, dtype=np.int64),
        agent_id=np.zeros(0, dtype=np.int64),
        traj=np.zeros((0, options.seq_len, 2), dtype=np.float32),
        non_linear=np.zeros(0, dtype=bool),
        obs_len=options.obs_len,
        track_row=np.zeros(0, dtype=np.int64),
    )


def polyfit_residuals(values: np.ndarray) -> np.ndarray:
    """Sum of squared residuals of a degree-2 least-squares fit along axis 1, for each row.

    The vectorised equivalent of ``np.polyfit(t, v, 2, full=True)[1]`` with ``t = 0..n-1``.
    """
    n = values.shape[1]
    t = np.arange(n, dtype=np.float64)
    basis = np.vander(t, 3)
    q, _ = np.linalg.qr(basis)
    fitted = (values @ q) @ q.T
    return ((values - fitted) ** 2).sum(axis=1)


def build_windows(
    frames: np.ndarray,
    agents: np.ndarray,
    xy: np.ndarray,
    *,
    scene: str,
    options: WindowOptions = WindowOptions(),
    window_limit: int | None = None,
) -> Windows:
    """Windows of one scene file from its rows (any order; at most one row per (frame, agent)).

    Vectorised: each agent's maximal runs of consecutive frame indices yield its windows directly.
    ``window_limit``: only the windows starting at the first ``window_limit`` frames (a chunk of a
    scene, whose rows reach ``seq_len - 1`` frames further: :func:`phase_segments`).
    """
    frames = np.asarray(frames, dtype=np.int64)
    agents = np.asarray(agents, dtype=np.int64)
    xy = np.asarray(xy, dtype=np.float64)
    seq_len = options.seq_len
    if frames.size == 0:
        return empty_windows(options)
    unique_frames = unique_sorted(frames)
    frame_idx = np.searchsorted(unique_frames, frames)
    order = np.lexsort((frame_idx, agents))
    agents_s, fidx_s, xy_s = agents[order], frame_idx[order], xy[order]
    # A run breaks where the agent changes or a frame index is skipped.
    breaks = np.flatnonzero((agents_s[1:] != agents_s[:-1]) | (fidx_s[1:] != fidx_s[:-1] + 1)) + 1
    run_start = np.concatenate([[0], breaks])
    run_len = np.diff(np.concatenate([run_start, [agents_s.size]]))
    per_run = np.maximum(run_len - seq_len + 1, 0)  # windows fully covered by each run
    has = per_run > 0
    run_start, per_run = run_start[has], per_run[has]
    total = int(per_run.sum())
    if total == 0:
        return empty_windows(options)
    # (window k, first row) for every (run, covered window)
    within = np.arange(total) - np.repeat(np.cumsum(per_run) - per_run, per_run)
    first_row = np.repeat(run_start, per_run) + within
    k = fidx_s[first_row]
    if window_limit is not None:
        keep = k < window_limit
        first_row, k = first_row[keep], k[keep]
    if options.stride > 1:
        keep = k % options.stride == 0
        first_row, k = first_row[keep], k[keep]
    ped_agent = agents_s[first_row]
    by_window = np.lexsort((ped_agent, k))
    first_row, k, ped_agent = first_row[by_window], k[by_window], ped_agent[by_window]
    window_ids, _, counts = runs_of_sorted(k)  # k ascending (sorted by window above)
    keep_window = counts >= options.min_peds
    keep_ped = np.repeat(keep_window, counts)
    first_row, ped_agent = first_row[keep_ped], ped_agent[keep_ped]
    window_ids, counts = window_ids[keep_window], counts[keep_window]
    if first_row.size == 0:
        return empty_windows(options)
    rows = first_row[:, None] + np.arange(seq_len)[None, :]
    # The paper rounds the float64 values to 4 decimals before its float32 cast, and fits the
    # non-linearity polynomial on the rounded float64 values. Elementwise, so each track row is
    # rounded (and cast) once and gathered per window in float32: the float64 windows are never
    # made whole (a third of a segment's peak memory), only their future x and y for the fit.
    rounded = np.around(xy_s, decimals=4)
    future = rows[:, -options.pred_len :]
    residual = polyfit_residuals(rounded[future, 0]) + polyfit_residuals(rounded[future, 1])
    traj = rounded.astype(np.float32)[rows]
    return Windows(
        scene=np.full(window_ids.size, scene, dtype=object),
        frame=unique_frames[window_ids],
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        agent_id=ped_agent,
        traj=traj,
        non_linear=residual >= options.non_linear_threshold,
        obs_len=options.obs_len,
        track_row=first_row.astype(np.int64),
    )


def concat_windows(parts: list[Windows]) -> Windows:
    """Windows of several scene files, in the given order."""
    parts = [p for p in parts if p.num_windows] or parts[:1]
    if not parts:
        return empty_windows()
    sizes = np.array([p.num_peds for p in parts])
    shifts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    track_row = None
    if all(p.track_row is not None for p in parts):
        # each part's rows after the previous part's last one
        extent = [int(p.track_row.max()) + p.traj.shape[1] if p.num_peds else 0 for p in parts]
        row_shift = np.concatenate([[0], np.cumsum(extent)[:-1]])
        track_row = np.concatenate([p.track_row + r for p, r in zip(parts, row_shift)]).astype(np.int64)
    return Windows(
        scene=np.concatenate([p.scene for p in parts]),
        frame=np.concatenate([p.frame for p in parts]),
        offsets=np.concatenate([[0]] + [p.offsets[1:] + s for p, s in zip(parts, shifts)]).astype(np.int64),
        agent_id=np.concatenate([p.agent_id for p in parts]),
        traj=np.concatenate([p.traj for p in parts]),
        non_linear=np.concatenate([p.non_linear for p in parts]),
        obs_len=parts[0].obs_len,
        track_row=track_row,
    )


def windows_from_tracks(
    tracks: pl.DataFrame, scene: str, options: WindowOptions = WindowOptions(), *, pixels: bool = False, window_limit: int | None = None
) -> Windows:
    """Windows of one stored scene file (track-store rows), in metres or (``pixels``) image pixels
    (``window_limit``: of a chunk of it, :func:`build_windows`)."""
    cols = ("px", "py") if pixels else ("x", "y")
    xy = tracks.select(cols).to_numpy()
    if xy.size and np.isnan(xy).any():
        from trajprep.errors import StoreError

        raise StoreError(f"scene {scene}: {'pixel' if pixels else 'metre'} coordinates unknown for some rows")
    return build_windows(tracks["frame"].to_numpy(), tracks["agent_id"].to_numpy(), xy, scene=scene, options=options, window_limit=window_limit)


def part_windows(store, parts, options: WindowOptions = WindowOptions(), *, pixels: bool = False, columns=None) -> list[Windows]:
    """The windows of each split part (scene file), in order: the one way every stage (export,
    labels, eval, stats, plots) turns a phase's parts into windows."""
    from trajprep.splits import split_tracks

    args = () if columns is None else (columns,)
    return [windows_from_tracks(split_tracks(store, part, *args), part.scene, options, pixels=pixels) for part in parts]


def phase_windows(store, split: "str | SplitSpec", fold: str, phase: str, options: WindowOptions = WindowOptions(), *, pixels: bool = False) -> Windows:
    """All windows of a split's fold and phase, scene files in the split's order."""
    from trajprep.splits import get_split

    return concat_windows(part_windows(store, get_split(split, store=store).parts(store, fold, phase), options, pixels=pixels))


# Track rows one segment of a phase reads at most (plus one chunk's seq_len - 1 frames of overlap):
# ~1 kB of windows, prompt sets and labels per target and ~0.8 targets per row of a crowd keep a
# segment's working set near 2-3 GiB at most; a scene file under it is read whole, as always.
SEGMENT_ROWS = 2_000_000


@dataclass(frozen=True)
class WindowSegment:
    """Consecutive windows of a phase with their prompt sets: the phase, or a piece of it.

    ``part[w]`` is window ``w``'s index in the phase's parts; ``first_window`` / ``first_target``: where
    its first window / pedestrian-window sits in the whole phase (its rows are local: ``prompts``
    and ``track_row`` count from the segment's own first row).
    """

    windows: Windows
    prompts: "PromptSets | None"
    part: np.ndarray
    first_window: int
    first_target: int


def part_frame_rows(store, part) -> tuple[np.ndarray, np.ndarray]:
    """(the part's sorted distinct frames, rows at each): what cutting it into chunks needs, read
    from its frame (and agent) column alone."""
    from trajprep.splits import part_frame_counts

    counts = part_frame_counts(store, part)
    return counts["frame"].to_numpy(), counts["rows"].to_numpy()


def chunk_starts(rows_per_frame: np.ndarray, options: WindowOptions, max_rows: int) -> np.ndarray:
    """The first window (frame index) of each chunk of a scene file, then the end: chunk ``c`` holds
    the windows starting at frames ``[s[c], s[c+1])`` and reads their rows up to ``seq_len - 1``
    frames further, at most ``max_rows`` of them (or one stride of windows where a single one
    needs more). Chunks start at multiples of the stride, so a chunk keeps the windows the whole
    file keeps."""
    F = rows_per_frame.size
    last = F - options.seq_len + 1  # windows start at frame indices 0 .. last - 1
    if last <= 0:
        return np.array([0, 0], dtype=np.int64)
    cum = np.concatenate([[0], np.cumsum(rows_per_frame, dtype=np.int64)])
    starts = [0]
    while starts[-1] < last:
        k0 = starts[-1]
        reach = int(np.searchsorted(cum, cum[k0] + max_rows, side="right")) - 1  # frames k0..reach-1 fit
        k1 = reach - (options.seq_len - 1)
        k1 = k0 + max(options.stride, (k1 - k0) // options.stride * options.stride)
        starts.append(min(k1, last))
    return np.asarray(starts, dtype=np.int64)


def phase_segments(
    store, parts, options: WindowOptions = WindowOptions(), *, train: bool, pixels: bool = False,
    columns=None, max_rows: int = SEGMENT_ROWS, with_prompts: bool = True,
) -> Iterator[WindowSegment]:
    """The windows and prompt sets of a phase's ``parts`` in segments of at most ~``max_rows`` track
    rows, in phase order: whole scene files together while they fit, a larger one in chunks of frames
    (``seq_len - 1`` frames of overlap, so a chunk has exactly the whole file's windows that start
    in it). Concatenated, the segments are the whole phase's windows and prompt sets bit for bit
    (the train shuffle draws from one generator across segments); labels, which read only their own
    window, are the phase's too. One segment when the phase fits: then the same arrays as
    :func:`phase_windows` + :func:`phase_prompts`. ``with_prompts=False``: windows only (``prompts`` None).
    """
    from trajprep.splits import split_tracks

    args = () if columns is None else (columns,)
    rng = np.random.RandomState(TRAIN_SHUFFLE_SEED) if train else None
    pending: list[tuple[int, Windows]] = []
    pending_rows = 0
    first_window = first_target = 0

    def segment(pieces: list[tuple[int, Windows]]) -> WindowSegment:
        nonlocal first_window, first_target
        windows = concat_windows([w for _, w in pieces])
        part = np.concatenate([np.full(w.num_windows, i, dtype=np.int64) for i, w in pieces]) if pieces else np.zeros(0, dtype=np.int64)
        prompts = phase_prompts(windows, train=train, rng=rng) if with_prompts else None
        out = WindowSegment(windows, prompts, part, first_window, first_target)
        first_window += windows.num_windows
        first_target += windows.num_peds
        return out

    for i, part in enumerate(parts):
        scene_rows = store.scene(part.dataset, part.scene, part.subset).rows
        if scene_rows <= max_rows:
            if pending and pending_rows + scene_rows > max_rows:
                yield segment(pending)
                pending, pending_rows = [], 0
            pending.append((i, windows_from_tracks(split_tracks(store, part, *args), part.scene, options, pixels=pixels)))
            pending_rows += scene_rows
            continue
        if pending:
            yield segment(pending)
            pending, pending_rows = [], 0
        frames, rows = part_frame_rows(store, part)
        starts = chunk_starts(rows, options, max_rows)
        for k0, k1 in zip(starts[:-1], starts[1:]):
            hi = frames[min(int(k1) + options.seq_len - 2, frames.size - 1)]
            tracks = split_tracks(store, part, *args, frames=(int(frames[k0]), int(hi)))
            yield segment([(i, windows_from_tracks(tracks, part.scene, options, pixels=pixels, window_limit=int(k1 - k0)))])
    if pending or first_window == 0:
        yield segment(pending)


@dataclass(frozen=True)
class PromptSets:
    """For each target: the target and its nearest neighbours, as rows of the ``Windows`` arrays.

    ``members[p, :size[p]]`` are global pedestrian rows; ``members[p, 0] == p``; padding is -1.
    """

    members: np.ndarray  # (P, MAX_PROMPT_PEDS) int64
    size: np.ndarray     # (P,) int64


# The paper seeds numpy once per output file and shuffles the neighbours of train prompt sets only.
TRAIN_SHUFFLE_SEED = 0


def phase_prompts(windows: Windows, *, train: bool, rng: np.random.RandomState | None = None) -> PromptSets:
    """Prompt sets as the corpus has them: the seeded neighbour shuffle in the train phase only
    (labels, plots and export all take them from here, so their labels agree). ``rng``: the phase's
    shuffle generator where the phase comes in segments (:func:`phase_segments`), else a fresh one."""
    if not train:
        return prompt_sets(windows)
    return prompt_sets(windows, shuffle_seed=TRAIN_SHUFFLE_SEED if rng is None else rng)


def prompt_sets(windows: Windows, *, shuffle_seed: int | np.random.RandomState | None = None, max_peds: int = MAX_PROMPT_PEDS) -> PromptSets:
    """Neighbours ranked by distance at the last observed step (the paper's order).

    The paper takes ``argsort(dist)[1:max_peds]`` with numpy's default sort on float32 distances
    and prepends the target. Windows of fewer than ``TREE_MIN_PEDS`` pedestrians do exactly that
    (:func:`_nearest_dense`); larger ones take candidates from one k-d tree and fall back to the
    paper's full sort only for targets whose nearest ranks are not certain (:func:`_nearest_tree`),
    so a target costs about the same in a crowd of 1,000 as in one of 20. With ``shuffle_seed`` (the
    train phase), ``np.random.shuffle(near[1:])`` is replayed with the legacy global RNG seeded
    once: one call per target, in target order (a ``RandomState`` instead of a seed goes on from where
    it is: the segments of one phase, :func:`phase_segments`, draw what the whole phase would).
    """
    P = windows.num_peds
    members = np.full((P, max_peds), -1, dtype=np.int64)
    size = np.zeros(P, dtype=np.int64)
    last_obs = windows.traj[:, windows.obs_len - 1, :]  # float32
    n_ped = windows.n_ped
    starts = windows.offsets[:-1]
    tree = n_ped >= max(TREE_MIN_PEDS, max_peds + TREE_SPARE + 1)
    if tree.any():
        # a window with a non-finite position keeps the paper's sort (NaN last), not a tree over it
        tree[windows.window_index[~np.isfinite(last_obs).all(axis=1)]] = False
    for n in unique_sorted(n_ped[~tree]):
        win = np.flatnonzero((n_ped == n) & ~tree)
        peds = starts[win][:, None] + np.arange(n)[None, :]  # (Wn, n) rows of each window
        near = _nearest_dense(last_obs[peds], max_peds)      # (Wn, n, m) positions within each window
        targets = peds.reshape(-1)
        m = near.shape[-1]
        members[targets, 0] = targets
        members[targets, 1 : 1 + m] = np.take_along_axis(
            np.broadcast_to(peds[:, None, :], (win.size, n, n)), near, axis=-1
        ).reshape(targets.size, m)  # explicit rows: m is 0 for lone pedestrians (min_peds=1)
        size[targets] = 1 + m
    if tree.any():
        targets, near = _nearest_tree(last_obs, windows.offsets, np.flatnonzero(tree), max_peds)
        members[targets, 0] = targets
        members[targets, 1:] = near
        size[targets] = max_peds
    if shuffle_seed is not None:
        shuffle_neighbours(members, size, shuffle_seed)
    return PromptSets(members=members, size=size)


# Windows of at least this many pedestrians take their neighbour candidates from the k-d tree; below
# it the whole distance matrix costs less per target (benchmarks/crowds.py --prompts measures both).
TREE_MIN_PEDS = 80
# Candidates the tree returns per target beyond the max_peds ranks the prompt set needs: one, the
# next rank, which must be strictly farther (more spares cost ~10 % more query time each and spare
# only the rare target whose next distances agree to 1e-6).
TREE_SPARE = 1
# Relative error bound of a float32 distance (rounded difference, squares, sum, root: < 4 * 2**-24)
# with a wide margin: a candidate set is certain when every other pedestrian's float64 distance,
# shrunk by it, still exceeds the last rank's float32 distance.
F32_DISTANCE_SLACK = 1e-6
# Distances per block of fallback rows (float32 + int64 argsort: ~50 MB)
FALLBACK_BLOCK = 1 << 22


def _dense_distances(pos: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(..., t, n) float32 distances from ``targets`` (..., t, 2) to every ``pos`` (..., n, 2), rounded
    as ``np.linalg.norm`` rounds them: a square per axis, one sum, the root (the sum over an axis
    of 2 written out). Element [.., i, j] is ``|pos[j] - targets[i]|`` as the paper computes it."""
    dx = pos[..., None, :, 0] - targets[..., :, None, 0]
    dy = pos[..., None, :, 1] - targets[..., :, None, 1]
    return np.sqrt(dx * dx + dy * dy)


def _nearest_dense(pos: np.ndarray, max_peds: int) -> np.ndarray:
    """(Wn, n, m) the paper's neighbours of every pedestrian of ``Wn`` windows, positions ``pos`` (Wn, n, 2).

    Each row of the (Wn * n, n) distance matrix goes through the same 1-D ``np.argsort`` a
    per-window sort would use (identical tie handling)."""
    wn, n, _ = pos.shape
    order = np.argsort(_dense_distances(pos, pos).reshape(-1, n), axis=-1).reshape(wn, n, n)
    return order[:, :, 1:max_peds]


def _nearest_tree(pos: np.ndarray, offsets: np.ndarray, win: np.ndarray, max_peds: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows (R,), their neighbours (R, max_peds - 1) as rows): the paper's neighbours of every
    pedestrian of windows ``win`` (each with more than ``max_peds + TREE_SPARE`` finite positions
    ``pos`` (P, 2) float32), in O(log n) per target.

    One k-d tree over all of them gives each target its ``k = max_peds + TREE_SPARE`` nearest
    candidates (float64). The windows lie in one 3-D space, window ``i`` in the plane
    ``z = i * sep`` with ``sep`` beyond every window's diameter: distances within a window are
    exactly the 2-D ones (dz = 0) and every other window is farther than the whole own window, which
    holds more than ``k`` points. The candidates' float32 distances are computed as the paper's.
    The paper's ``argsort(dist)[:max_peds]`` is then known without sorting the whole row when the
    first ``max_peds + 1`` sorted candidate distances are strictly increasing (no tie, so any sort
    orders them alike) and every pedestrian outside the candidates is provably farther (its float64
    distance is at least the last candidate's, its float32 one within ``F32_DISTANCE_SLACK`` of
    that). Any other target (an exact tie, a float32 rounding near the edge) gets the paper's full
    row and ``np.argsort``, so ties are broken exactly as the paper's sort breaks them.
    """
    from scipy.spatial import cKDTree

    lo, n = offsets[win], offsets[win + 1] - offsets[win]
    first = np.cumsum(n) - n                               # each window's first entry in ``rows``
    rows = np.repeat(lo - first, n) + np.arange(int(n.sum()))
    local = np.repeat(np.arange(win.size), n)              # which of ``win`` each row is in
    p = pos[rows]                                          # (R, 2) float32
    p64 = p.astype(np.float64)
    extent = np.maximum.reduceat(p64, first, axis=0) - np.minimum.reduceat(p64, first, axis=0)
    # a power of two: i * sep is exact, so all points of a window share one z bit for bit
    sep = 2.0 ** np.ceil(np.log2(2.0 * float(np.hypot(extent[:, 0], extent[:, 1]).max()) + 1.0))
    points = np.column_stack([p64, local * sep])
    k = max_peds + TREE_SPARE
    # unbalanced, uncompacted: half the build time and a slightly faster query on such point sets
    bound, cand = cKDTree(points, balanced_tree=False, compact_nodes=False).query(points, k=k)      # cand: indices into ``rows``
    d32 = np.sqrt(np.square(p[cand, 0] - p[:, None, 0]) + np.square(p[cand, 1] - p[:, None, 1]))  # (R, k)
    rank = np.argsort(d32, axis=-1, kind="stable")
    ranked = np.take_along_axis(d32, rank, axis=-1)
    certain = (ranked[:, 1 : max_peds + 1] > ranked[:, :max_peds]).all(axis=-1)
    certain &= ranked[:, max_peds - 1] < bound[:, -1] * (1 - F32_DISTANCE_SLACK)
    near = rows[np.take_along_axis(cand, rank[:, 1:max_peds], axis=-1)]
    unsure = np.flatnonzero(~certain)  # ascending, so each window's unsure targets are one run
    groups = np.flatnonzero(np.diff(local[unsure])) + 1
    for mine in np.split(unsure, groups) if unsure.size else ():
        # the paper's whole rows for this window's unsure targets, a block of rows at a time (a
        # window where every target ties costs the full sort, but not its whole matrix at once)
        w = local[mine[0]]
        peds = p[first[w] : first[w] + n[w]]
        for block in np.array_split(mine, -(-mine.size * int(n[w]) // FALLBACK_BLOCK)):
            order = np.argsort(_dense_distances(peds, p[block]), axis=-1)
            near[block] = rows[first[w] + order[:, 1:max_peds]]
    return rows, near


def shuffle_neighbours(members: np.ndarray, size: np.ndarray, seed: int | np.random.RandomState) -> None:
    """In place: for each target in order, ``np.random.shuffle(near[1:])`` under ``np.random.seed(seed)``
    (or with ``seed``, a ``RandomState``, as it is)."""
    rng = seed if isinstance(seed, np.random.RandomState) else np.random.RandomState(seed)
    for p in range(members.shape[0]):
        tail = members[p, 2 : size[p]]
        rng.shuffle(tail)
