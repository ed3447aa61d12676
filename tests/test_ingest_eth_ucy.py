"""The ETH/UCY benchmark reader and the store, through the CLI on the real files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError
from trajprep.geometry import image_to_world
from trajprep.readers.eth_ucy import read_benchmark_file
from trajprep.store import TrackStore


def test_benchmark_counts(eth_ucy_store: Path) -> None:
    """Scene files and agent counts match the benchmark files (biwi_eth has 360 pedestrians)."""
    store = TrackStore.open(eth_ucy_store)
    scenes = store.scenes_table()
    assert scenes.height == 24  # 8 scenes x (all, train, val)
    counts = {(r["scene"], r["subset"]): r["agents"] for r in scenes.iter_rows(named=True)}
    assert counts[("biwi_eth", "all")] == 360
    assert counts[("biwi_hotel", "all")] == 389
    assert store.tracks("eth-ucy", "biwi_eth", "all").height == 5492
    manifest = json.loads((eth_ucy_store / "manifest.json").read_text())
    assert manifest["datasets"]["eth-ucy"]["rows"] == 148856
    assert all(len(i["sha256"]) == 64 for i in manifest["datasets"]["eth-ucy"]["inputs"])


def test_frame_step_and_time(eth_ucy_store: Path) -> None:
    """Every agent is sampled on the 10-frame (0.4 s) grid of the benchmark."""
    t = TrackStore.open(eth_ucy_store).tracks("eth-ucy", "crowds_zara01", "all")
    steps = t.select(pl.col("frame").diff().over("agent_id").drop_nulls().unique())["frame"].to_list()
    assert steps == [10]
    assert np.allclose(t["time_s"].to_numpy(), t["frame"].to_numpy() / 25.0)


def test_biwi_eth_runs_on_its_15_fps_clock(eth_ucy_store: Path) -> None:
    """biwi_eth keeps the 15 fps frame numbers of its video: a 10-frame step is 0.667 s."""
    meta = TrackStore.open(eth_ucy_store).scene("eth-ucy", "biwi_eth", "all")
    assert (meta.native_fps, meta.frame_step) == (15.0, 10)


def test_coordinates_kept_as_written(eth_ucy_store: Path, data_root: Path) -> None:
    """Stored metres equal the file's values exactly (the exporter relies on the paper's rounding)."""
    t = TrackStore.open(eth_ucy_store).tracks("eth-ucy", "students001", "train").sort("source_line")
    raw = np.loadtxt(data_root / "eth-ucy/train/students001_train.txt")
    assert np.array_equal(t.select("x", "y").to_numpy(), raw[:, 2:4])


@pytest.mark.parametrize("scene", ["biwi_eth", "biwi_hotel", "crowds_zara01", "students003"])
def test_pixel_metre_round_trip(eth_ucy_store: Path, scene: str) -> None:
    """Pixels computed through inv(H) map back to the metres through H (1e-9 m)."""
    store = TrackStore.open(eth_ucy_store)
    meta = store.scene("eth-ucy", scene, "all")
    t = store.tracks("eth-ucy", scene, "all")
    back = image_to_world(meta.homography, t.select("px", "py").to_numpy())
    assert np.abs(back - t.select("x", "y").to_numpy()).max() < 1e-9


def test_rerun_is_noop_and_overwrite_rebuilds(tmp_path: Path, data_root: Path, cli) -> None:
    out = tmp_path / "s"
    first = cli("ingest", "--data", data_root, "--out", out, "eth-ucy")
    assert "24 scene files" in first.stdout
    again = cli("ingest", "--data", data_root, "--out", out, "eth-ucy")
    assert "unchanged" in again.stdout
    forced = cli("ingest", "--data", data_root, "--out", out, "--overwrite", "eth-ucy")
    assert "24 scene files" in forced.stdout


def test_bad_file_fails_without_partial_store(tmp_path: Path, data_root: Path, cli) -> None:
    """A malformed line makes ingest exit non-zero, name the file and line, and write nothing."""
    root = tmp_path / "data"
    (root / "eth-ucy").mkdir(parents=True)
    for sub in ("homography", "image"):
        (root / "eth-ucy" / sub).symlink_to(data_root / "eth-ucy" / sub)
    (root / "eth-ucy/all_data").mkdir()
    bad = root / "eth-ucy/all_data/biwi_eth.txt"
    bad.write_text("780\t1.0\t8.46\t3.59\n790\t1.0\tabc\t3.79\n")
    out = tmp_path / "store"
    proc = cli("ingest", "--data", root, "--out", out, "eth-ucy", check=False)
    assert proc.returncode == 2
    assert f"{bad}:2: non-numeric value: 'abc'" in proc.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [root]


@pytest.mark.parametrize(
    "content, line, problem",
    [
        ("1 1 0.5 0.5\n2 1 0.5\n", 2, "expected 4 columns"),
        ("1 1 0.5 0.5\n2 1 nan 0.5\n", 2, "non-finite"),
        ("1 1 0.5 0.5\n1 1 0.7 0.5\n", 2, "duplicated (frame, agent)"),
        ("2 1 0.5 0.5\n1 1 0.7 0.5\n", 2, "go backwards"),
        ("1.5 1 0.5 0.5\n", 1, "must be an integer"),
    ],
)
def test_reader_errors_name_the_line(tmp_path: Path, content: str, line: int, problem: str) -> None:
    path = tmp_path / "scene.txt"
    path.write_text(content)
    with pytest.raises(InputFormatError) as info:
        read_benchmark_file(path)
    assert info.value.line == line and problem in info.value.problem
