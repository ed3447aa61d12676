"""Windows and neighbour sets reproduce the paper's (Social-GAN) loader on the real benchmark."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from trajprep.store import TrackStore
from trajprep.windows import WindowOptions, build_windows, phase_windows, polyfit_residuals, prompt_sets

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
