"""The track convention (docs/data-layout.md): every dataset of the store, built-in or spec, keeps one
frame clock (``time_s = frame / native_fps``, consecutive samples of an agent ``frame_step`` apart)
and stores a track with a gap as pieces with their own ids (``track * 1000 + piece``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError
from trajprep.ingest import ingest
from trajprep.readers import DATASETS, READERS, Reader, SceneRecord, Tracks
from trajprep.readers.resample import PIECE_ID_SCHEME, PIECE_ID_STRIDE
from trajprep.store import TrackStore

CUTTING = {"sdd", "edinburgh", "hermes", "wildtrack", "pets2009"}  # readers whose sources have gaps to cut


def convention_breaks(store: TrackStore, dataset: str) -> list[str]:
    """Every way the dataset's scenes break the convention (empty: none), checked from the stored
    tables alone."""
    problems: list[str] = []
    tracks = store.tracks(dataset, columns=["scene", "subset", "agent_id", "frame", "time_s"])
    scenes = store.scenes_table().filter(pl.col("dataset") == dataset).select("scene", "subset", "native_fps", "frame_step")
    t = tracks.join(scenes, on=["scene", "subset"], how="left").sort(["scene", "subset", "agent_id", "frame"])
    if t["native_fps"].null_count():
        problems.append("track rows of a scene the scene table does not list")
    time_error = (t["time_s"] - t["frame"] / t["native_fps"]).abs().max() if t.height else 0.0
    if time_error is not None and time_error > 1e-9:
        problems.append(f"time_s differs from frame / native_fps by up to {time_error:g} s")
    step = t.with_columns(pl.col("frame").diff().over(["scene", "subset", "agent_id"]).alias("step")).drop_nulls("step")
    off = step.filter(pl.col("step") != pl.col("frame_step"))
    if off.height:
        r = off.row(0, named=True)
        problems.append(f"{off.height} steps inside an agent are not frame_step (first: {r['scene']} agent {r['agent_id']} at frame {r['frame']}, step {r['step']})")
    for scene in store.scenes(dataset):
        scheme = scene.metadata.get("agent_id")
        clock = scene.metadata.get("frame_clock")
        if clock is not None and clock["hz"] != scene.native_fps:
            problems.append(f"{scene.scene}: frame_clock {clock['hz']} Hz, native_fps {scene.native_fps}")
        if dataset in CUTTING and scene.rows and scheme != PIECE_ID_SCHEME:
            problems.append(f"{scene.scene}: a cutting reader's scene without the piece id scheme ({scheme!r})")
        if scheme == PIECE_ID_SCHEME and scene.rows:
            # two pieces of one track never touch: each cut is at a gap longer than one step
            own = t.filter((pl.col("scene") == scene.scene) & (pl.col("subset") == scene.subset))
            spans = own.group_by("agent_id").agg(pl.col("frame").min().alias("lo"), pl.col("frame").max().alias("hi")).sort("agent_id")
            spans = spans.with_columns((pl.col("agent_id") // PIECE_ID_STRIDE).alias("track"))
            after = spans.with_columns(pl.col("hi").shift(1).over("track").alias("prev_hi")).drop_nulls("prev_hi")
            touching = after.filter(pl.col("lo") - pl.col("prev_hi") <= scene.frame_step)
            if touching.height:
                problems.append(f"{scene.scene}: {touching.height} pieces start within one step of the previous piece of their track")
            cut = int((spans.group_by("track").len()["len"] > 1).sum())
            if scene.metadata.get("split_tracks") != cut:
                problems.append(f"{scene.scene}: split_tracks {scene.metadata.get('split_tracks')}, {cut} tracks stored as several agents")
    return problems


@pytest.mark.parametrize("dataset", DATASETS)
def test_every_dataset_follows_the_track_convention(dataset: str, store_of, eth_ucy_store: Path) -> None:
    """Each dataset ingestible from the data root, as the session's stores hold it: time_s is
    frame / native_fps, consecutive rows of an agent exactly frame_step apart, the cutting
    readers' scenes name the piece id scheme, no two pieces of a track touch (each cut is at a real
    gap) and split_tracks counts the tracks stored as several agents."""
    store = TrackStore.open(eth_ucy_store if dataset == "eth-ucy" else store_of(dataset))
    assert store.tracks(dataset, columns=["frame"]).height > 0
    assert convention_breaks(store, dataset) == []


GAP_TEXT = "frame agent x y\n" + "".join(f"{f} 1 {f / 10:.1f} 0.0\n{f} 2 {f / 10:.1f} 1.0\n" for f in range(0, 200, 10) if f != 100)


class GappyReader(Reader):
    """A reader that stores agent 1 and 2 across a missing instant (frame 100) under one id each."""

    name = "gappy"

    def inputs(self, data_root: Path) -> list[Path]:
        return [data_root / "gappy.txt"]

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks]]:
        path = data_root / "gappy.txt"
        rows = np.loadtxt(path, skiprows=1)
        lines = np.arange(2, rows.shape[0] + 2)
        yield SceneRecord("walk", "all", path, 25.0, 10, "m"), Tracks(rows[:, 0].astype(int), rows[:, 1].astype(int), rows[:, 2:], None, lines)


def test_a_reader_storing_a_gap_is_refused(tmp_path: Path) -> None:
    """Reader.read holds any reader to the convention: a track kept under one id across a missing
    instant is an InputFormatError naming the file, the line of the row after the gap and both
    frames, and no store is written."""
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "gappy.txt").write_text(GAP_TEXT)
    with pytest.raises(InputFormatError) as err:
        ingest(tmp_path / "data", tmp_path / "store", ("gappy",), readers=(*READERS, GappyReader))
    assert err.value.line == GAP_TEXT.splitlines().index("110 1 11.0 0.0") + 1
    assert "frame 90 then 110" in str(err.value) and "gappy.txt" in str(err.value)
    assert not (tmp_path / "store" / "tracks").exists()


SPEC = """
name = "gappy"
frame_rate = {fps}
[columns]
frame = "frame"
agent = "agent"
x = "x"
y = "y"
[format]
delimiter = "whitespace"
header = true
[[files]]
glob = "gappy.txt"
"""


@pytest.mark.parametrize("fps", [2.5, 9.0])
def test_spec_dataset_follows_the_convention(tmp_path: Path, fps: float, cli) -> None:
    """A spec dataset through the real CLI: a file with a missing instant in both tracks is stored as
    pieces (agent * 1000 + piece, the scheme and split_tracks in the scene metadata) at 2.5 fps; at
    9 fps (0.4 s = 3.6 frames, linear resampling) frames are ticks of the 45 Hz clock, 18 a step, and
    a file without a gap keeps its ids. Both stores pass the convention check."""
    data = tmp_path / "data"
    data.mkdir()
    text = "frame agent x y\n" + "".join(f"{f} 1 {f * 0.4:.1f} 0.0\n{f} 2 {f * 0.4:.1f} 1.0\n" for f in range(20) if f != 10) if fps == 2.5 else "frame agent x y\n" + "".join(f"{f} 1 {f / 9:.4f} 0.0\n{f} 2 {f / 9:.4f} 1.0\n" for f in range(0, 90))
    (data / "gappy.txt").write_text(text)
    (tmp_path / "gappy.toml").write_text(SPEC.format(fps=fps))
    cli("ingest", "--spec", tmp_path / "gappy.toml", "--data", data, "--out", tmp_path / "store")
    store = TrackStore.open(tmp_path / "store")
    (scene,) = store.scenes("gappy")
    t = store.tracks("gappy").sort("agent_id", "frame")
    assert convention_breaks(store, "gappy") == []
    if fps == 2.5:
        assert (scene.native_fps, scene.frame_step) == (2.5, 1)
        assert sorted(set(t["agent_id"].to_list())) == [1000, 1001, 2000, 2001]
        assert scene.metadata["agent_id"] == PIECE_ID_SCHEME and scene.metadata["split_tracks"] == 2
    else:
        assert (scene.native_fps, scene.frame_step) == (45.0, 18)
        assert sorted(set(t["agent_id"].to_list())) == [1, 2] and "agent_id" not in scene.metadata
        assert (t["frame"] % 18 == 0).all() and np.allclose(t["x"].to_numpy()[t["agent_id"].to_numpy() == 1], t["time_s"].to_numpy()[: t.height // 2], atol=1e-4)


@pytest.mark.parametrize("spec", ["trajnet2018", "eth-ucy"])
def test_shipped_specs_follow_the_convention(spec: str, data_root: Path, tmp_path: Path, cli) -> None:
    """The shipped specs (trajprep/specs/), ingested from the data root by the real CLI: every scene
    follows the convention; their sources have no gap, so the file's ids are kept."""
    cli("ingest", "--data", data_root, "--out", tmp_path / "store", "--spec", spec)
    store = TrackStore.open(tmp_path / "store")
    (dataset,) = store.datasets
    assert convention_breaks(store, dataset) == []
    assert not any("agent_id" in s.metadata for s in store.scenes(dataset))
