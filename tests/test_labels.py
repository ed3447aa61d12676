"""The five pseudo-labelers: the paper's labels on its own output, and hand-built edge cases."""

from __future__ import annotations

import dataclasses
import gzip
import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest

from labels import DIRECTIONS, PROFILES, LabelError, Labels, compute_labels
from labels.core import _norm, first_min_masked
from trajprep.eval.groups import same_group, score_group_labels
from trajprep.labelling import label_distribution
from trajprep.readers.eth_ucy import read_benchmark_file
from trajprep.store import TrackStore
from trajprep.windows import PromptSets, Windows, build_windows, phase_windows, prompt_sets

F = np.float32
BOTH = ["lmtraj", "corrected"]


# ---------------------------------------------------------------- the paper's own output (golden)


def golden_labels(path: Path) -> dict[str, list]:
    """Labels as the paper's answer texts state them, per record type, in record order."""
    opener = gzip.open if path.suffix == ".gz" else open
    out: dict[str, list] = {}
    with opener(path, "rt") as handle:
        for line in handle:
            record = json.loads(line)
            kind, answer = record["type"], record["forecast"]
            if kind == "forecast":
                continue
            if kind == "destination":
                value = re.fullmatch(r"Pedestrian 0 will arrive at coordinate \((\S+), (\S+)\) after the next 12 frames\.", answer).groups()
            elif kind == "direction":
                value = DIRECTIONS.index(re.fullmatch(r"Pedestrian 0 will (?:move )?(\w+)\.", answer).group(1))
            else:
                found = re.search(r"with pedestrian (\d)\.$", answer) or re.search(r"similarly to pedestrian (\d)\.$", answer)
                assert found or answer in ("Pedestrian 0 will walk alone.", "Pedestrian 0 has no collision risk."), answer
                value = int(found.group(1)) if found else 0
            out.setdefault(kind, []).append(value)
    return out


def assert_equal_to_golden(windows: Windows, prompts: PromptSets, path: Path) -> None:
    gold = golden_labels(path)
    lab = compute_labels(windows, prompts, "lmtraj")
    assert {k: len(v) for k, v in gold.items()} == {k: windows.num_peds for k in ("destination", "direction", "group", "collision", "mimicry")}
    assert [("{:.2f}".format(x), "{:.2f}".format(y)) for x, y in lab.destination.tolist()] == gold["destination"]
    for kind in ("direction", "group", "collision", "mimicry"):
        assert getattr(lab, kind).tolist() == gold[kind], kind


def test_lmtraj_equals_every_golden_record_eth_test(eth_ucy_store: Path, shared_root: Path) -> None:
    w = phase_windows(TrackStore.open(eth_ucy_store), "leave-one-out", "eth", "test")
    assert_equal_to_golden(w, prompt_sets(w), shared_root / "golden/eth-test/eth-test-8-12-meter-multimodal.json")


def test_lmtraj_equals_every_golden_record_train_mini(shared_root: Path) -> None:
    """Train phase: prompt sets after the seeded shuffle (the labels follow the shuffled positions)."""
    mini = shared_root / "golden/train-mini"
    frames, agents, xy, _ = read_benchmark_file(mini / "input/train/biwi_hotel_train.txt")
    w = build_windows(frames, agents, xy, scene="biwi_hotel")
    assert w.num_peds == 45
    assert_equal_to_golden(w, prompt_sets(w, shuffle_seed=0), mini / "hotel-train-8-12-meter-multimodal.json.gz")


# The paper's code on the five leave-one-out test splits pooled (33,654 targets), in %.
REFERENCE = {
    "direction": {"forward": 61.0, "backward": 1.1, "left": 5.3, "right": 5.7, "stop": 26.9},
    "group": {"alone": 52.7},
    "collision": {"none": 94.0},
    "mimicry": {"alone": 35.7},
}


def pooled_test_labels(store: Path, profile: str):
    st = TrackStore.open(store)
    parts = []
    for fold in ("eth", "hotel", "univ", "zara1", "zara2"):
        w = phase_windows(st, "leave-one-out", fold, "test")
        parts.append(compute_labels(w, prompt_sets(w), profile))
    return Labels(
        destination=np.concatenate([p.destination for p in parts]),
        codes={name: np.concatenate([p[name] for p in parts]) for name in parts[0].names},
    )


def test_lmtraj_reference_distribution(eth_ucy_store: Path) -> None:
    dist = label_distribution(pooled_test_labels(eth_ucy_store, "lmtraj"))
    got = {name: {v: round(dist[name][v], 1) for v in values} for name, values in REFERENCE.items()}
    assert got == REFERENCE


def test_corrected_distribution_shifts_as_documented(eth_ucy_store: Path) -> None:
    """Fewer "stop" (12 steps, not 4, must stay within 0.2 m) and fewer similar walkers (standing pairs)."""
    lm = label_distribution(pooled_test_labels(eth_ucy_store, "lmtraj"))
    co = label_distribution(pooled_test_labels(eth_ucy_store, "corrected"))
    assert round(co["direction"]["stop"], 1) == 17.8 and round(co["mimicry"]["alone"], 1) == 49.0
    assert co["group"] == lm["group"] and co["collision"] == lm["collision"]


# ---------------------------------------------------------------- hand-built scenes

T, OBS = 20, 8


def scene(*tracks: np.ndarray) -> Windows:
    """One window of the given (20, 2) tracks (agent ids 1..n)."""
    traj = np.stack([np.asarray(t, dtype=F) for t in tracks])
    n = traj.shape[0]
    return Windows(
        scene=np.array(["toy"], dtype=object),
        frame=np.array([0]),
        offsets=np.array([0, n]),
        agent_id=np.arange(1, n + 1),
        traj=traj,
        non_linear=np.zeros(n, dtype=bool),
    )


def in_order(w: Windows) -> PromptSets:
    """Every target, then the other pedestrians of its window in row order (at most 4)."""
    members = np.full((w.num_peds, 5), -1, dtype=np.int64)
    size = np.zeros(w.num_peds, dtype=np.int64)
    for start, stop in zip(w.offsets[:-1], w.offsets[1:]):
        for p in range(start, stop):
            row = [p] + [q for q in range(start, stop) if q != p][:4]
            members[p, : len(row)], size[p] = row, len(row)
    return PromptSets(members=members, size=size)


def still(x: float, y: float) -> np.ndarray:
    return np.tile(np.array([x, y]), (T, 1))


def walk(x0: float, y0: float, dx: float, dy: float) -> np.ndarray:
    i = np.arange(T)[:, None]
    return np.array([x0, y0]) + i * np.array([dx, dy])


def path(*steps: tuple[float, float], start: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A track from its 19 displacements (a shorter list repeats its last step)."""
    d = list(steps) + [steps[-1]] * (T - 1 - len(steps))
    return np.vstack([start, start + np.cumsum(np.array(d), axis=0)])


def labels_of(*tracks: np.ndarray, profile: str = "lmtraj"):
    w = scene(*tracks)
    return compute_labels(w, in_order(w), profile)


def direction_of(track: np.ndarray, profile: str) -> str:
    return DIRECTIONS[labels_of(track, still(50, 50), profile=profile).direction[0]]


# direction ------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", BOTH)
def test_direction_straight_and_exact_angles(profile: str) -> None:
    """Heading exactly +x: a future exactly +y is 90.0 degrees, i.e. left, not backward; -y is right."""
    k = 8 if profile == "lmtraj" else 7  # +x steps up to the profile's heading, then the future step
    assert direction_of(walk(0, 0, 0.5, 0), profile) == "forward"
    assert direction_of(path(*[(0.5, 0)] * k, (0, 0.5)), profile) == "left"
    assert direction_of(path(*[(0.5, 0)] * k, (0, -0.5)), profile) == "right"
    assert direction_of(path(*[(0.5, 0)] * k, (-0.5, 0)), profile) == "backward"
    assert direction_of(path(*[(0.5, 0)] * k, (-0.5, 0.5)), profile) == "backward"   # 135 degrees
    assert direction_of(path(*[(0.5, 0)] * k, (0.5, 0.5)), profile) == "left"        # 45 degrees
    assert direction_of(path(*[(0.5, 0)] * k, (0.5, -0.5)), profile) == "right"
    assert direction_of(path(*[(0.5, 0)] * k, (0.5, 0.25)), profile) == "forward"    # 26.6 degrees


def test_direction_heading_uses_a_future_point_in_lmtraj_only() -> None:
    """A 50-degree left turn right after the last observation: the paper's heading (step 6 -> 8)
    already points half-way into the turn (25 degrees), so the turn looks like "forward"."""
    c, s = np.cos(np.radians(50)), np.sin(np.radians(50))
    turn = path(*[(0.5, 0)] * 7, (0.5 * c, 0.5 * s))
    assert direction_of(turn, "lmtraj") == "forward"
    assert direction_of(turn, "corrected") == "left"


def test_direction_stop_compares_steps_8_and_12_in_lmtraj() -> None:
    """A pause over steps 8..12 then walking on is "stop" for the paper, "forward" once fixed."""
    pause = path(*[(0.5, 0)] * 8, (0, 0), (0, 0), (0, 0), (0, 0), (0.5, 0))
    assert direction_of(pause, "lmtraj") == "stop"
    assert direction_of(pause, "corrected") == "forward"
    # Stopping for good after the observation is "stop" for both.
    halt = path(*[(0.5, 0)] * 7, (0, 0))
    assert direction_of(halt, "lmtraj") == direction_of(halt, "corrected") == "stop"


def test_direction_stop_threshold_is_strict() -> None:
    """Exactly 0.2 m (float32) between the compared steps is not "stop"; 0.1999 m is."""
    for moved, expected in ((0.2, "forward"), (0.1999, "stop")):
        lm = walk(-8 * 0.5, 0, 0.5, 0)
        lm[8:] = 0.0
        lm[12:] = [moved, 0.0]
        lm[13:, 0] += np.arange(1, 8) * 0.5
        assert direction_of(lm, "lmtraj") == expected
        co = walk(-7 * 0.5, 0, 0.5, 0)
        co[7:] = 0.0
        co[9] = [1.0, 0.0]      # wanders off and comes back to within ``moved`` of step 7
        co[19] = [moved, 0.0]
        assert direction_of(co, "corrected") == expected


def test_direction_first_future_step() -> None:
    """A side step right after the observation: corrected averages it with the 11 steps after it;
    lmtraj leaves it out of the mean but puts it into the heading (step 6 -> 8)."""
    jump = path(*[(0.5, 0)] * 7, (0, 3.0), (0.5, 0))   # mean (5.5, 3) / 12: 28.6 degrees
    big = path(*[(0.5, 0)] * 7, (0, 6.0), (0.5, 0))    # mean (5.5, 6) / 12: 47.5 degrees
    assert direction_of(jump, "corrected") == "forward"
    assert direction_of(big, "corrected") == "left"
    # lmtraj: heading (0.5, 3) or (0.5, 6) is ~80 degrees left of the +x steps that follow
    assert direction_of(jump, "lmtraj") == direction_of(big, "lmtraj") == "right"


def test_direction_zero_heading_is_unrotated() -> None:
    """Standing through the heading steps, then walking -x: no rotation, so "backward"."""
    t = np.zeros((T, 2))
    t[9:, 0] = -0.5 * np.arange(1, T - 8)
    assert direction_of(t, "lmtraj") == "backward"
    t2 = np.zeros((T, 2))
    t2[8:, 0] = -0.5 * np.arange(1, T - 7)
    assert direction_of(t2, "corrected") == "backward"


# group ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", BOTH)
def test_group_radius_is_strict(profile: str) -> None:
    target = walk(0, 0, 0.5, 0)
    assert labels_of(target, walk(0, 1.0, 0.5, 0), profile=profile).group.tolist() == [0, 0]
    assert labels_of(target, walk(0, 0.9999, 0.5, 0), profile=profile).group.tolist() == [1, 1]


@pytest.mark.parametrize("profile", BOTH)
def test_group_needs_every_step_and_takes_the_nearest_on_average(profile: str) -> None:
    target = walk(0, 0, 0.5, 0)
    leaves = walk(0, 0.5, 0.5, 0)
    leaves[-1, 1] = 1.5                       # one step out of 1 m: not a group
    far = walk(0, 0.75, 0.5, 0)
    near = walk(0, -0.5, 0.5, 0)
    lab = labels_of(target, leaves, far, near, profile=profile)
    assert lab.group[0] == 3                  # "near", listed last, is nearest on average
    assert labels_of(target, leaves, profile=profile).group.tolist() == [0, 0]


def test_group_ties() -> None:
    """Two neighbours at the same mean distance: corrected names the first listed; lmtraj the
    first in numpy's default argsort order, as the paper's loop (which may differ on ties)."""
    target = still(0, 0)
    pair = [still(0.75, 0), still(-0.75, 0), still(0, 0.5), still(0, -0.5)]  # means 0.75, 0.75, 0.5, 0.5
    assert labels_of(target, *pair, profile="corrected").group[0] == 3
    order = np.argsort(np.array([0.75, 0.75, 0.5, 0.5], dtype=F))
    assert labels_of(target, *pair, profile="lmtraj").group[0] == order[0] + 1
    assert labels_of(target, still(0.5, 0), still(-0.5, 0), profile="corrected").group[0] == 1


# collision ------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", BOTH)
def test_collision_radius_is_strict_and_future_only(profile: str) -> None:
    target = walk(0, 0, 0.5, 0)
    at = walk(0, 0.3, 0.5, 0)
    assert np.sqrt(F(0.3) * F(0.3)) == F(0.3)  # the neighbour is exactly at the (float32) radius
    assert labels_of(target, at, profile=profile).collision.tolist() == [0, 0]
    assert labels_of(target, walk(0, 0.2999, 0.5, 0), profile=profile).collision.tolist() == [1, 1]
    crossing_in_obs = walk(0, 5.0, 0.5, 0)
    crossing_in_obs[3] = target[3] + [0, 0.05]
    assert labels_of(target, crossing_in_obs, profile=profile).collision.tolist() == [0, 0]
    crossing_in_future = walk(0, 5.0, 0.5, 0)
    crossing_in_future[OBS] = target[OBS] + [0, 0.25]
    assert labels_of(target, crossing_in_future, profile=profile).collision.tolist() == [1, 1]


@pytest.mark.parametrize("profile", BOTH)
def test_collision_takes_the_smallest_minimum(profile: str) -> None:
    target = walk(0, 0, 0.5, 0)
    a, b, c = (walk(0, 5.0, 0.5, 0) for _ in range(3))
    a[10] = target[10] + [0, 0.25]
    b[15] = target[15] + [0, 0.125]
    c[19] = target[19] + [0, 0.5]
    assert labels_of(target, a, b, c, profile=profile).collision[0] == 2


# mimicry ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", BOTH)
def test_mimicry_parallel_walkers(profile: str) -> None:
    lab = labels_of(walk(0, 0, 0.5, 0), walk(0, 3, 0.5, 0), walk(0, -3, -0.5, 0), profile=profile)
    assert lab.mimicry.tolist() == [1, 1, 0]


def test_mimicry_standing_pair() -> None:
    """Two pedestrians standing still (a window of 2): similar walkers for the paper, not once fixed."""
    pair = (still(1, 1), still(4, 4))
    assert labels_of(*pair, profile="lmtraj").mimicry.tolist() == [1, 1]
    assert labels_of(*pair, profile="corrected").mimicry.tolist() == [0, 0]


def test_mimicry_still_threshold() -> None:
    """corrected: "standing" = mean step below 0.05 m; one slow walker with one standing is similar."""
    assert PROFILES["corrected"].still_step == 0.05
    standing = still(0, 0)
    creeping = walk(3, 0, 0.03125, 0)    # both below 0.05 m per step
    slow = walk(3, 0, 0.0625, 0)         # above it, and 0.0625 < 0.1 from the standing one
    assert labels_of(standing, creeping, profile="corrected").mimicry.tolist() == [0, 0]
    assert labels_of(standing, slow, profile="corrected").mimicry.tolist() == [1, 1]
    assert labels_of(standing, creeping, profile="lmtraj").mimicry.tolist() == [1, 1]


def test_mimicry_ties_between_standing_neighbours() -> None:
    """lmtraj: four standing neighbours of a standing target tie at 0: the paper's argsort order."""
    peds = [still(0, 0)] + [still(k, 0) for k in range(1, 5)]
    order = np.argsort(np.zeros(4, dtype=F))
    assert labels_of(*peds, profile="lmtraj").mimicry[0] == order[0] + 1
    assert labels_of(*peds, profile="corrected").mimicry[0] == 0


# selection, inputs ---------------------------------------------------------------------------------


def test_first_min_masked_is_the_papers_loop() -> None:
    """Every pattern of 4 values in {0, 1, 2} and every mask: the paper's loop over argsort order
    (without ``stable``), the lowest index of the masked minimum (with it)."""
    values = np.array(list(itertools.product([0, 1, 2], repeat=4)), dtype=F)
    masks = np.array(list(itertools.product([False, True], repeat=4)))
    v = np.repeat(values, len(masks), axis=0)
    m = np.tile(masks, (len(values), 1))
    paper = np.array([next((i + 1 for i in np.argsort(row) if mk[i]), 0) for row, mk in zip(v, m)])
    lowest = np.array([(np.flatnonzero(mk & (row == row[mk].min()))[0] + 1) if mk.any() else 0 for row, mk in zip(v, m)])
    assert first_min_masked(v, m, stable=False).tolist() == paper.tolist()
    assert first_min_masked(v, m, stable=True).tolist() == lowest.tolist()


def test_norm_rounds_as_numpy_linalg_norm() -> None:
    rng = np.random.default_rng(5)
    v = (rng.normal(size=(20000, 2)) * 10.0 ** rng.uniform(-4, 3, size=(20000, 1))).astype(F)
    assert np.array_equal(_norm(v), np.linalg.norm(v, ord=2, axis=-1))


def test_labels_are_per_target_whatever_the_batch() -> None:
    """Windows of 2..6 pedestrians in one batch give the labels each window gets on its own."""
    rng = np.random.default_rng(7)
    frames, agents, xy = [], [], []
    for k, n in enumerate(range(2, 7)):
        base = rng.normal(scale=2.0, size=(n, 2)) + 100 * k
        vel = rng.normal(scale=0.3, size=(n, 2))
        for i in range(T):
            frames += [1000 * k + 10 * i] * n
            agents += list(range(10 * k, 10 * k + n))
            xy += list(base + i * vel + rng.normal(scale=0.05, size=(n, 2)))
    w = build_windows(np.array(frames), np.array(agents), np.array(xy), scene="toy")
    whole = compute_labels(w, prompt_sets(w), "lmtraj")
    assert w.num_windows == 5 and sorted(set(prompt_sets(w).size.tolist())) == [2, 3, 4, 5]
    for k in range(w.num_windows):
        a, b = w.offsets[k], w.offsets[k + 1]
        one = scene(*w.traj[a:b])
        alone = compute_labels(one, prompt_sets(one), "lmtraj")
        for name in ("direction", "group", "collision", "mimicry"):
            assert getattr(alone, name).tolist() == getattr(whole, name)[a:b].tolist()


@pytest.mark.parametrize("fold", ["univ", "hotel"])
def test_blocks_of_windows_give_the_phase_labels(eth_ucy_store: Path, fold: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The labelers run on blocks of whole windows (bounded memory): on a real train phase with its
    shuffled prompt sets, blocks of ~500 and ~497 targets give every code and destination of both
    profiles bit for bit as one call over the whole phase."""
    import labels.core as core

    w = phase_windows(TrackStore.open(eth_ucy_store), "leave-one-out", fold, "train")
    ps = prompt_sets(w, shuffle_seed=0)
    for profile in BOTH:
        monkeypatch.setattr(core, "LABEL_BLOCK", 10**9)
        whole = compute_labels(w, ps, profile)
        for block in (500, 497):
            monkeypatch.setattr(core, "LABEL_BLOCK", block)
            assert len(core.label_blocks(w.window_index, block)) > 5
            blocked = compute_labels(w, ps, profile)
            assert np.array_equal(blocked.destination, whole.destination)
            assert all(np.array_equal(blocked.codes[k], whole.codes[k]) for k in whole.codes), (profile, block)


def test_label_blocks_cut_at_window_starts() -> None:
    """Blocks cover every target once, in order, cut only where a window starts (so a window larger
    than a block is one block), none shorter than half a block (a short last one is merged)."""
    from labels.core import label_blocks

    window_index = np.repeat(np.arange(8), [3, 5, 1, 40, 2, 2, 7, 4])
    starts = set(np.flatnonzero(np.diff(window_index, prepend=-1)).tolist())
    for block in (1, 4, 10, 30, 64, 1000):
        blocks = label_blocks(window_index, block)
        assert blocks[0][0] == 0 and blocks[-1][1] == window_index.size
        assert all(a < b and b == c for (a, b), (c, _) in zip(blocks, blocks[1:] + [(window_index.size, None)]))
        assert all(a in starts for a, _ in blocks)
        assert all(b - a >= min(block // 2, window_index.size) for a, b in blocks)
    # the first window start at or after each block's start + 10; the last 4 targets join the block before
    assert label_blocks(window_index, 10) == [(0, 49), (49, 64)]
    assert label_blocks(window_index, 4) == [(0, 8), (8, 49), (49, 53), (53, 60), (60, 64)]


def test_bad_inputs_raise_typed_errors() -> None:
    w = scene(walk(0, 0, 0.5, 0), walk(0, 1, 0.5, 0))
    good = in_order(w)
    with pytest.raises(LabelError, match="unknown label profile"):
        compute_labels(w, good, "paper")
    with pytest.raises(LabelError, match="start with their target"):
        compute_labels(w, PromptSets(members=good.members[::-1].copy(), size=good.size), "lmtraj")
    with pytest.raises(LabelError, match="prompt sets of 1 targets"):
        compute_labels(w, PromptSets(members=good.members[:1], size=good.size[:1]), "lmtraj")
    two = scene(walk(0, 0, 0.5, 0), walk(0, 1, 0.5, 0), walk(0, 2, 0.5, 0))
    w2 = Windows(two.scene.repeat(2), np.array([0, 10]), np.array([0, 1, 3]), two.agent_id, two.traj, two.non_linear)
    mixed = PromptSets(members=np.array([[0, 1, -1, -1, -1], [1, 2, -1, -1, -1], [2, 1, -1, -1, -1]]), size=np.array([2, 2, 2]))
    with pytest.raises(LabelError, match="different windows"):
        compute_labels(w2, mixed, "lmtraj")


def test_profiles_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PROFILES["lmtraj"].group_radius = 2.0  # type: ignore[misc]


# group score ---------------------------------------------------------------------------------------


def test_same_group_with_ids_in_two_groups() -> None:
    groups = [[5, 4], [6, 3, 2], [238, 240, 238], [4, 9]]
    a = np.array([5, 4, 6, 2, 238, 5, 9, 7, 7])
    b = np.array([4, 9, 3, 6, 240, 9, 4, 8, 7])
    assert same_group(groups, a, b).tolist() == [True, True, True, True, True, False, True, False, False]


def test_score_group_labels_counts() -> None:
    w = scene(walk(0, 0, 0.5, 0), walk(0, 0.5, 0.5, 0), walk(0, 5, 0.5, 0))  # agents 1, 2, 3
    ps = in_order(w)
    group = np.array([1, 1, 0], dtype=np.int8)  # 1 with 2, 2 with 1, 3 alone
    s = score_group_labels(w, ps, group, [[1, 3]], profile="lmtraj", scene="toy")
    # annotated mates in prompt sets: 1 (with 3), 3 (with 1); predicted: 1 (wrong mate), 2 (not annotated)
    assert (s.targets, s.annotated, s.predicted, s.true_positive) == (3, 2, 2, 0)
    s2 = score_group_labels(w, ps, group, [[1, 2]], profile="lmtraj", scene="toy")
    assert (s2.annotated, s2.predicted, s2.true_positive, s2.precision, s2.recall) == (2, 2, 2, 1.0, 1.0)


def test_every_stage_labels_a_train_phase_alike(eth_ucy_store: Path) -> None:
    """The label stage, the label plots and the export take a phase's windows and prompt sets from
    one loader (trajprep.windows): on a train phase — where the neighbours are shuffled with the
    paper's seed — the plotted label codes equal the label stage's and the exporter's (they used to
    be computed from un-shuffled prompt sets)."""
    from trajprep.labelling import label_phase
    from trajprep.corpus.export import split_phases
    from trajprep.corpus.inputs import load_phase
    from trajprep.plots.labels import fold_labels

    store = TrackStore.open(eth_ucy_store)
    _, _, staged = label_phase(store, "leave-one-out", "zara1", "train", "lmtraj")
    plotted = fold_labels(store, "leave-one-out", "zara1", "train", "lmtraj")
    phase = load_phase(store, split_phases(store, "leave-one-out", ["zara1"], ["train"])[0].parts, train=True)
    exported = compute_labels(phase.windows, phase.prompts, "lmtraj")
    shuffled = 0
    assert list(plotted) == ["direction", "group", "collision", "mimicry"]
    for name in plotted:
        assert np.array_equal(plotted[name], np.asarray(getattr(staged, name))), name
        assert np.array_equal(plotted[name], np.asarray(getattr(exported, name))), name
    unshuffled = compute_labels(phase.windows, prompt_sets(phase.windows), "lmtraj")
    shuffled = sum(not np.array_equal(getattr(unshuffled, n), getattr(exported, n)) for n in ("group", "collision", "mimicry"))
    assert shuffled > 0  # the shuffle matters for the neighbour labels, so the test can fail
