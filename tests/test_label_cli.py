"""``trajprep label`` on the real ETH/UCY benchmark and the official ETH release."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from labels import compute_labels
from trajprep.store import TrackStore
from trajprep.windows import phase_windows, prompt_sets


@pytest.fixture(scope="module")
def store_with_eth(tmp_path_factory: pytest.TempPathFactory, data_root: Path, cli) -> Path:
    """A store with the benchmark and the official ETH release (its group annotations)."""
    out = tmp_path_factory.mktemp("label-store") / "store"
    cli("ingest", "--data", data_root, "--out", out, "eth-ucy", "eth")
    return out


def test_label_cli_tables_distributions_and_group_scores(store_with_eth: Path, cli) -> None:
    proc = cli("label", "--store", store_with_eth, "--split", "leave-one-out", "--folds", "eth", "--phases", "test,train", "--score")
    out = proc.stdout
    base = store_with_eth / "labels" / "leave-one-out" / "lmtraj"
    assert f"eth test: 181 targets (lmtraj) -> {base / 'eth-test.parquet'}" in out
    assert f"eth train: 29809 targets (lmtraj) -> {base / 'eth-train.parquet'}" in out
    # the distribution of the paper's own labels on its eth test file (checked against the golden)
    assert "  direction forward 64.6  backward 11.6  left 3.3  right 1.7  stop 18.8\n" in out
    assert "  group     alone 72.4  with 27.6\n  collision none 100.0  risk 0.0\n  mimicry   alone 55.2  with 44.8\n" in out

    store = TrackStore.open(store_with_eth)
    for phase, seed in (("test", None), ("train", 0)):
        table = pl.read_parquet(base / f"eth-{phase}.parquet")
        w = phase_windows(store, "leave-one-out", "eth", phase)
        ps = prompt_sets(w, shuffle_seed=seed)
        lab = compute_labels(w, ps, "lmtraj")
        assert table.height == w.num_peds
        assert table.columns == [
            "scene", "frame", "window", "ped_index", "n_ped", "agent_id", "non_linear", "members", "traj",
            "destination_x", "destination_y", "direction", "group", "collision", "mimicry",
        ]
        for name in ("direction", "group", "collision", "mimicry"):
            assert table[name].to_numpy().tolist() == getattr(lab, name).tolist()
        assert table["agent_id"].to_list() == w.agent_id.tolist()
        assert table["frame"].to_list() == np.repeat(w.frame, w.n_ped).tolist()
        assert np.array_equal(np.stack(table["traj"].to_numpy()), w.traj)
        # members are agent ids, target first; the train phase has the shuffled neighbour order
        expected = [w.agent_id[ps.members[p, : ps.size[p]]].tolist() for p in range(w.num_peds)]
        assert table["members"].to_list() == expected

    # group score table: both profiles, both ETH sequences and their total
    rows = re.findall(r"^  (lmtraj|corrected) +(seq_eth|seq_hotel|all) +(\d+) +(\d+) +(\d+) +(\d+) +([\d.]+)% +([\d.]+)%$", out, re.M)
    assert [(r[0], r[1]) for r in rows] == [(p, s) for p in ("lmtraj", "corrected") for s in ("seq_eth", "seq_hotel", "all")]
    by = {(r[0], r[1]): tuple(map(int, r[2:6])) + (float(r[6]), float(r[7])) for r in rows}
    targets, annotated, predicted, tp, precision, recall = by[("lmtraj", "all")]
    assert targets == by[("lmtraj", "seq_eth")][0] + by[("lmtraj", "seq_hotel")][0]
    assert by[("lmtraj", "seq_hotel")][0] == 1053  # the same recording as the benchmark's biwi_hotel
    assert round(100 * tp / predicted, 1) == precision and round(100 * tp / annotated, 1) == recall
    assert (annotated, predicted, tp) == (1509, 910, 744)


def test_label_cli_corrected_profile_and_errors(store_with_eth: Path, eth_ucy_store: Path, cli) -> None:
    proc = cli("label", "--store", store_with_eth, "--folds", "eth", "--phases", "test", "--profile", "corrected")
    assert "eth test: 181 targets (corrected)" in proc.stdout
    assert (store_with_eth / "labels/leave-one-out/corrected/eth-test.parquet").is_file()

    bad = cli("label", "--store", eth_ucy_store, "--folds", "eth", "--phases", "test", "--score", check=False)
    assert bad.returncode == 2 and "trajprep ingest" in bad.stderr and "eth" in bad.stderr
    assert not (eth_ucy_store / "labels").exists()  # failed before labelling anything
    bad = cli("label", "--store", store_with_eth, "--folds", "eth,nope", check=False)
    assert bad.returncode == 2 and "no fold 'nope'" in bad.stderr
