"""The vectorised per-track resampling against a per-track reference (numpy.interp)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from trajprep.readers.resample import grid_frames, group_bounds, inside_grid, interpolate, left_sample, nearest_grid, resample_tracks

tracks = st.lists(
    st.lists(st.integers(0, 400), min_size=1, max_size=12, unique=True).map(sorted), min_size=1, max_size=8
)


@settings(max_examples=100, deadline=None)
@given(tracks=tracks, step=st.sampled_from([5, 10, 12]), extrapolate=st.booleans())
def test_interpolate_matches_per_track_interp(tracks: list[list[int]], step: int, extrapolate: bool) -> None:
    group_of = np.repeat(np.arange(len(tracks)), [len(t) for t in tracks])
    frames = np.concatenate([np.asarray(t, dtype=np.float64) for t in tracks])
    values = np.column_stack([np.sin(frames) * 10, frames * 0.5 + group_of])
    start, count = group_bounds(group_of)
    first, last = (nearest_grid if extrapolate else inside_grid)(frames[start], frames[start + count - 1], step)
    group, grid = grid_frames(first, last, step)
    got = interpolate(start, count, frames, values, group, grid, extrapolate=extrapolate)
    left = left_sample(start, count, frames, group, grid)
    for g, t in enumerate(tracks):
        f = np.asarray(t, dtype=np.float64)
        q = grid[group == g]
        assert np.all(q % step == 0)
        if not extrapolate:
            assert q.tolist() == [m for m in range(0, 401, step) if f[0] <= m <= f[-1]]
        v = values[group_of == g]
        for k in range(2):
            ref = np.interp(q, f, v[:, k])
            if extrapolate and f.size >= 2:
                lo, hi = q < f[0], q > f[-1]
                ref[lo] = v[0, k] + (q[lo] - f[0]) * (v[1, k] - v[0, k]) / (f[1] - f[0])
                ref[hi] = v[-1, k] + (q[hi] - f[-1]) * (v[-1, k] - v[-2, k]) / (f[-1] - f[-2])
            assert np.allclose(got[group == g, k], ref, atol=1e-9)
        rows = left[group == g] - start[g]
        inside = q >= f[0]
        assert np.all(f[rows[inside]] <= q[inside]) and np.all((rows[inside] + 1 >= f.size) | (f[np.minimum(rows[inside] + 1, f.size - 1)] > q[inside]))


def test_empty_grid_where_a_track_misses_every_multiple() -> None:
    first, last = inside_grid(np.array([3.0, 0.0]), np.array([7.0, 20.0]), 10)
    group, grid = grid_frames(first, last, 10)
    assert group.tolist() == [1, 1, 1] and grid.tolist() == [0, 10, 20]


@settings(max_examples=50, deadline=None)
@given(tracks=tracks, step=st.sampled_from([5, 10]), max_frame=st.one_of(st.none(), st.integers(0, 400)))
def test_resample_tracks_is_the_readers_pipeline(tracks: list[list[int]], step: int, max_frame: int | None) -> None:
    """resample_tracks (GCS, UCY) = the grid inside each track, cut at max_frame, interpolated, with the left sample's line."""
    keys = np.repeat(np.arange(len(tracks)) * 7, [len(t) for t in tracks])  # any sorted keys, not 0..n-1
    frames = np.concatenate([np.asarray(t, dtype=np.int64) for t in tracks])
    values, lines = np.column_stack([frames * 2.0, -frames * 1.0]), np.arange(frames.size) + 1
    key, grid, got, line = resample_tracks(keys, frames, values, lines, step, max_frame)
    for k, t in zip(np.unique(keys), tracks):
        q = grid[key == k]
        assert q.tolist() == [m for m in range(0, 401, step) if t[0] <= m <= t[-1] and (max_frame is None or m <= max_frame)]
        assert np.allclose(got[key == k], np.column_stack([q * 2.0, -q * 1.0]))  # linear values stay linear
        own = lines[keys == k]
        assert np.array_equal(line[key == k], [own[np.searchsorted(t, m, side="right") - 1] for m in q])


def test_resample_clock_on_a_fractional_grid() -> None:
    """resample_clock at 9 fps (0.4 s = 3.6 frames): the track convention's 45 Hz clock (5 ticks a
    frame, 18 a step), exact 0.4 s instants inside each piece only, each piece of a track cut at a gap
    over max_gap its own agent id (track * 1000 + piece), linear values, no row inside a gap or beyond
    a track's ends; the line of the sample at or before each instant."""
    from trajprep.readers.resample import frame_clock, resample_clock

    keys = np.array([5, 5, 5, 5, 5, 5, 8, 8])
    frames = np.array([0, 4, 8, 12, 36, 40, 4, 5])  # 12 -> 36 is 2.7 s: a gap; agent 8 holds no 0.4 s instant
    values = np.stack([frames * 0.1, np.zeros(8)], axis=1)
    clock = frame_clock(9.0)
    assert (clock.hz, clock.ticks_per_frame, clock.step) == (45.0, 5, 18)
    agent, frame, out, line, piece = resample_clock(keys, frames, values, np.arange(1, 9), clock, max_gap_frames=0.8 * 9)
    assert agent.tolist() == [5000] * 4 + [5001] * 2 and piece.tolist() == [0, 0, 0, 0, 1, 1]
    assert frame.tolist() == [0, 18, 36, 54, 180, 198] and np.allclose(out[:, 0], frame / clock.hz * 0.9)
    assert line.tolist() == [1, 1, 2, 3, 5, 5]  # the sample at or before each instant
    agent10, frame10, _, _, _ = resample_clock(np.zeros(3, int), np.array([0, 10, 20]), np.zeros((3, 2)), np.arange(3), frame_clock(25.0))
    assert frame10.tolist() == [0, 10, 20] and agent10.tolist() == [0, 0, 0] and frame_clock(25.0).ticks_per_frame == 1


def test_cut_scene_gaps_keeps_gap_free_ids() -> None:
    """cut_scene_gaps (the spec path's cut): a scene without a gap keeps its ids and rows untouched;
    one gap makes every agent of the scene track * 1000 + piece, rows in their given order."""
    from trajprep.readers.resample import cut_scene_gaps

    frames, agents = np.array([10, 0, 20, 0, 10]), np.array([3, 3, 3, 4, 4])
    same, piece = cut_scene_gaps(frames, agents, 10)
    assert piece is None and same is agents
    cut, piece = cut_scene_gaps(np.array([40, 0, 10, 0, 10]), agents, 10)
    assert cut.tolist() == [3001, 3000, 3000, 4000, 4000] and piece.tolist() == [1, 0, 0, 0, 0]
