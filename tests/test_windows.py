"""Windows and neighbour sets reproduce the paper's (Social-GAN) loader on the real benchmark."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from trajprep import windows as windows_module
from trajprep.store import TrackStore
from trajprep.windows import Windows, WindowOptions, build_windows, phase_windows, polyfit_residuals, prompt_sets

# The acceptance figures of the leave-one-out test splits (windows, target trajectories).
TEST_COUNTS = {"eth": (70, 181), "hotel": (301, 1053), "univ": (947, 24334), "zara1": (602, 2253), "zara2": (921, 5833)}


@pytest.mark.parametrize("fold", list(TEST_COUNTS))
def test_leave_one_out_test_counts(eth_ucy_store: Path, fold: str) -> None:
    w = phase_windows(TrackStore.open(eth_ucy_store), "leave-one-out", fold, "test")
    assert (w.num_windows, w.num_peds) == TEST_COUNTS[fold]
    assert (w.n_ped >= 2).all() and w.offsets[-1] == w.num_peds


def test_golden_trajectories_and_flags(eth_ucy_store: Path, shared_root: Path) -> None:
    """Target order, frames, 4-decimal float32 positions and non-linear flags equal the paper's records."""
    w = phase_windows(TrackStore.open(eth_ucy_store), "leave-one-out", "eth", "test")
    gold = [json.loads(line) for line in open(shared_root / "golden/eth-test/eth-test-8-12-meter.json")]
    assert [g["frame"] for g in gold] == np.repeat(w.frame, w.n_ped).tolist()
    assert [g["n_ped"] for g in gold] == np.repeat(w.n_ped, w.n_ped).tolist()
    assert [g["ped_id"] for g in gold] == w.ped_index.tolist()
    assert [g["non_linear_ped"] for g in gold] == w.non_linear.tolist()
    obs = np.array([g["obs_traj"] for g in gold])
    assert np.array_equal(obs, np.round(w.obs.astype(np.float64), 6))


def test_neighbours_follow_distance_order_in_golden_prompts(eth_ucy_store: Path, shared_root: Path) -> None:
    """The prompt's pedestrians 1..4 are the targets' nearest neighbours in the paper's order."""
    w = phase_windows(TrackStore.open(eth_ucy_store), "leave-one-out", "eth", "test")
    ps = prompt_sets(w)
    gold = [json.loads(line) for line in open(shared_root / "golden/eth-test/eth-test-8-12-meter-nocontext.json")]
    for p, record in enumerate(gold):
        members = ps.members[p, : ps.size[p]]
        texts = ["[" + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in w.obs[m]) + "]" for m in members]
        expected = " ".join(f"Pedestrian {i} moved along the trajectory {t} for 8 frames." for i, t in enumerate(texts))
        assert expected in record["observation"]


def test_gap_and_min_peds() -> None:
    """A pedestrian with a missing frame is not in the windows that span the gap; lone pedestrians drop the window."""
    frames = np.arange(0, 250, 10)  # 25 frames
    a1 = np.stack([frames, np.ones_like(frames)], 1)
    f2 = np.delete(frames, 12)      # agent 2 misses the 13th frame
    a2 = np.stack([f2, np.full_like(f2, 2)], 1)
    rows = np.concatenate([a1, a2])
    xy = np.random.default_rng(0).normal(size=(rows.shape[0], 2))
    w = build_windows(rows[:, 0], rows[:, 1], xy, scene="s")
    assert w.num_windows == 0  # agent 2 is never complete, agent 1 alone is not enough
    w1 = build_windows(rows[:, 0], rows[:, 1], xy, scene="s", options=WindowOptions(min_peds=1))
    assert w1.num_windows == 6 and set(w1.agent_id.tolist()) == {1}


def test_polyfit_residuals_match_numpy() -> None:
    rng = np.random.default_rng(1)
    values = rng.normal(size=(50, 12)) * 3
    expected = np.array([np.polyfit(np.arange(12.0), v, 2, full=True)[1][0] for v in values])
    assert np.allclose(polyfit_residuals(values), expected, rtol=1e-10, atol=1e-12)


def test_train_shuffle_replays_numpy_legacy_rng() -> None:
    """The seeded shuffle equals calling np.random.shuffle(near[1:]) per target after np.random.seed(0)."""
    rng = np.random.default_rng(3)
    frames = np.repeat(np.arange(0, 200, 10), 6)
    agents = np.tile(np.arange(6), 20)
    w = build_windows(frames, agents, rng.normal(size=(120, 2)), scene="s")
    plain, shuffled = prompt_sets(w), prompt_sets(w, shuffle_seed=0)
    np.random.seed(0)
    for p in range(w.num_peds):
        near = plain.members[p, 1 : plain.size[p]].copy()
        np.random.shuffle(near[1:])
        assert shuffled.members[p, 1 : shuffled.size[p]].tolist() == near.tolist()


def _all_dense(monkeypatch: pytest.MonkeyPatch, w, **kw):
    """The prompt sets with every window on the paper's full distance sort (no k-d tree)."""
    with monkeypatch.context() as m:
        m.setattr(windows_module, "TREE_MIN_PEDS", 10**9)
        return prompt_sets(w, **kw)


def _all_tree(monkeypatch: pytest.MonkeyPatch, w, **kw):
    """The prompt sets with every window big enough for it (> max_peds + TREE_SPARE) on the k-d tree
    path, the full-sort fallback in blocks of a few rows (as a huge window's would be)."""
    with monkeypatch.context() as m:
        m.setattr(windows_module, "TREE_MIN_PEDS", 1)
        m.setattr(windows_module, "FALLBACK_BLOCK", 500)
        return prompt_sets(w, **kw)


def _crowd(n: int, *, decimals: int, seed: int, duplicates: int = 0) -> Windows:
    """One 20-step window of ``n`` walkers in a 10 m square, positions rounded to ``decimals`` (ties
    in the distance order at coarse rounding); ``duplicates`` walkers copy another's path exactly."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, 10, size=(n, 1, 2))
    xy = start + np.cumsum(rng.normal(0, 0.3, size=(n, 20, 2)), axis=1)
    xy[n - duplicates :] = xy[:duplicates]
    frames = np.tile(np.arange(0, 200, 10), n)
    agents = np.repeat(np.arange(n), 20)
    return build_windows(frames, agents, np.round(xy.reshape(-1, 2), decimals), scene="crowd")


def test_tree_prompts_equal_full_sort_on_univ(eth_ucy_store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """On univ's real test windows (up to 60+ pedestrians, 2-decimal positions, so equal distances
    occur), the k-d tree path gives every window of 9+ pedestrians the same neighbours in the same
    order as the paper's full sort, with and without the train shuffle."""
    w = phase_windows(TrackStore.open(eth_ucy_store), "leave-one-out", "univ", "test")
    assert (w.n_ped > windows_module.MAX_PROMPT_PEDS + windows_module.TREE_SPARE).mean() > 0.9
    for seed in (None, 0):
        tree, dense = _all_tree(monkeypatch, w, shuffle_seed=seed), _all_dense(monkeypatch, w, shuffle_seed=seed)
        assert np.array_equal(tree.members, dense.members) and np.array_equal(tree.size, dense.size)


@pytest.mark.parametrize(("n", "decimals", "duplicates"), [(70, 2, 0), (300, 1, 0), (200, 0, 0), (150, 2, 20)])
def test_tree_prompts_break_ties_as_numpy_sort(n: int, decimals: int, duplicates: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Dense windows with many exactly equal distances (positions on a 0.1 m or 1 m grid, walkers on
    top of each other): the tree path names the neighbours numpy's default (unstable) argsort of the
    whole row names, i.e. ties fall back to that sort rather than to the tree's or a stable order."""
    for seed in range(3):
        w = _crowd(n, decimals=decimals, seed=seed, duplicates=duplicates)
        tree, dense = _all_tree(monkeypatch, w), _all_dense(monkeypatch, w)
        assert np.array_equal(tree.members, dense.members)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_tree_prompts_non_finite_positions(monkeypatch: pytest.MonkeyPatch) -> None:
    """A window holding a NaN or infinite position (a hand-built ``Windows``; stores reject them) gets
    the paper's full sort, NaN last as numpy sorts it, instead of a k-d tree over non-finite points."""
    w = _crowd(80, decimals=2, seed=5)
    w.traj[3, w.obs_len - 1] = np.nan
    w.traj[7, w.obs_len - 1, 0] = np.inf
    tree, dense = _all_tree(monkeypatch, w), _all_dense(monkeypatch, w)
    assert np.array_equal(tree.members, dense.members)


def test_tree_prompts_outsider_tied_in_float32(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pedestrian outside the tree's candidates (9th by float64 distance) whose float32 distance
    equals the 5th-ranked candidate's: the candidates alone look tie-free, yet numpy's full sort may
    name the outsider (here: the lower row, on this machine's numpy). The float64 bound sends such a
    target to the full sort, so it gets the paper's neighbour whichever way the sort breaks the tie
    (both row orders are tried). Positions are float32 values on the unit circle around the target
    where the float32 distance rounds to 0.99999994 or 1.0 and the float64 order differs."""
    f = np.float32
    outsider, fourth = (f(0.055721585), f(0.99844635)), (f(0.69368804), f(0.7202755))
    on_circle = [(f(0.5438083), f(0.83920944)), (f(0.8375073), f(0.54642606)), (f(0.6703264), f(0.7420663))]
    d32 = [np.sqrt(x * x + y * y) for x, y in (outsider, fourth, *on_circle)]
    d64 = [np.hypot(float(x), float(y)) for x, y in (outsider, fourth, *on_circle)]
    assert d32[0] == d32[1] < min(d32[2:]) and d64[0] > max(d64[1:])  # tied in float32, last in float64
    near = [(0.5, 0.0), (0.0, -0.6), (-0.7, 0.0)]
    far = [(100.0 + i, 100.0 + 2 * i) for i in range(60)]
    for rows in ([(0.0, 0.0), outsider, *near, fourth, *on_circle, *far], [(0.0, 0.0), *near, fourth, *on_circle, *far, outsider]):
        pos = np.array(rows, dtype=np.float32)
        n = pos.shape[0]
        w = Windows(scene=np.array(["s"], dtype=object), frame=np.zeros(1, dtype=np.int64), offsets=np.array([0, n]),
                    agent_id=np.arange(n), traj=np.repeat(pos[:, None, :], 20, axis=1), non_linear=np.zeros(n, dtype=bool))
        tree, dense = _all_tree(monkeypatch, w), _all_dense(monkeypatch, w)
        assert np.array_equal(tree.members, dense.members)
