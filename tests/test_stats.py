"""``trajprep stats`` against figures computed independently from the raw benchmark text files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from trajprep.stats import format_stats, phase_stats
from trajprep.store import TrackStore

TEST_SCENES = {"eth": ["biwi_eth"], "hotel": ["biwi_hotel"], "univ": ["students001", "students003"], "zara1": ["crowds_zara01"], "zara2": ["crowds_zara02"]}
TEST_TARGETS = {"eth": 181, "hotel": 1053, "univ": 24334, "zara1": 2253, "zara2": 5833}


def raw_figures(data_root: Path, scenes: list[str]) -> dict[str, float]:
    """Agents, minutes, step speeds and peds per frame straight from ``all_data/<scene>.txt``."""
    agents, minutes, speeds, per_frame = 0, 0.0, [], []
    for scene in scenes:
        fps = 15.0 if scene == "biwi_eth" else 25.0  # biwi_eth keeps its 15 fps video's frame numbers
        rows = np.loadtxt(data_root / "eth-ucy" / "all_data" / f"{scene}.txt")
        frame, agent, xy = rows[:, 0], rows[:, 1], rows[:, 2:4]
        agents += np.unique(agent).size
        minutes += (frame.max() - frame.min()) / fps / 60.0
        per_frame.append(np.unique(frame, return_counts=True)[1])
        for a in np.unique(agent):
            sel = agent == a
            f, p = frame[sel], xy[sel]
            order = np.argsort(f)
            f, p = f[order], p[order]
            step = np.diff(f) == 10
            speeds.append(np.linalg.norm(np.diff(p, axis=0), axis=1)[step] / (10 / fps))
    s = np.concatenate(speeds)
    counts = np.concatenate(per_frame)
    return {"agents": agents, "minutes": minutes, "speed_mean": s.mean(), "speed_std": s.std(ddof=1), "ppf": counts.mean(), "ppf_max": counts.max()}


def test_cli_test_phase_rows_match_the_raw_files(eth_ucy_store: Path, data_root: Path, cli, tmp_path: Path) -> None:
    out = tmp_path / "stats.json"
    proc = cli("stats", "--store", eth_ucy_store, "--phases", "test", "--json", out)
    rows = {r["fold"]: r for r in json.loads(out.read_text())}
    assert list(rows) == list(TEST_SCENES)
    for fold, scenes in TEST_SCENES.items():
        r, raw = rows[fold], raw_figures(data_root, scenes)
        assert (r["dataset"], r["split"], r["phase"], r["units"], r["scenes"]) == ("eth-ucy", "leave-one-out", "test", "m", len(scenes))
        assert r["agents"] == raw["agents"] and r["tracks"] >= r["agents"]
        assert r["duration_min"] == pytest.approx(raw["minutes"])
        assert r["speed_mean"] == pytest.approx(raw["speed_mean"]) and r["speed_std"] == pytest.approx(raw["speed_std"])
        assert r["peds_per_frame"] == pytest.approx(raw["ppf"]) and r["peds_per_frame_max"] == raw["ppf_max"]
        assert r["targets"] == TEST_TARGETS[fold]
        assert 0.0 < r["path_efficiency"] <= 1.0 and 0.0 < r["non_linear"] < 1.0
    assert "| " not in proc.stdout and "eth-ucy  leave-one-out  eth" in proc.stdout


def test_non_linear_share_equals_the_golden_flags(eth_ucy_store: Path, shared_root: Path) -> None:
    with open(shared_root / "golden" / "eth-test" / "eth-test-8-12-meter.json", encoding="utf-8") as handle:
        flags = [json.loads(line)["non_linear_ped"] for line in handle]
    row = phase_stats(TrackStore.open(eth_ucy_store), "leave-one-out", "eth", "test")
    assert row.non_linear == pytest.approx(np.mean(flags))


def test_path_efficiency_of_the_train_cuts_and_markdown(eth_ucy_store: Path, data_root: Path) -> None:
    """Train phase: 7 scene cuts; efficiency computed by hand from the windows' straight-line ratio."""
    from trajprep.windows import phase_windows

    store = TrackStore.open(eth_ucy_store)
    row = phase_stats(store, "leave-one-out", "eth", "train")
    w = phase_windows(store, "leave-one-out", "eth", "train")
    t = w.traj.astype(np.float64)
    length = np.array([sum(np.hypot(*(t[i, k + 1] - t[i, k])) for k in range(19)) for i in range(0, w.num_peds, 97)])
    straight = np.hypot(*(t[::97, -1] - t[::97, 0]).T)
    assert row.scenes == 7 and row.targets == w.num_peds
    moving = length > 1e-9
    sample = (straight[moving] / length[moving]).mean()
    assert abs(row.path_efficiency - sample) < 0.05  # a 1-in-97 sample of the same ratio
    table = format_stats([row], markdown=True)
    assert table.startswith("| dataset | split | fold | phase |") and "| eth-ucy | leave-one-out | eth | train | 7 |" in table


def test_unknown_split_is_a_typed_error(eth_ucy_store: Path, cli) -> None:
    proc = cli("stats", "--store", eth_ucy_store, "--splits", "nope", check=False)
    assert proc.returncode == 2 and "unknown split 'nope'" in proc.stderr
    proc = cli("stats", "--store", eth_ucy_store, "--splits", "trajnet", check=False)
    assert proc.returncode == 2 and "error:" in proc.stderr
