"""Every split phase of a store with metres, exported by the real CLI (``trajprep tracks export``), read
by the rules of the loaders other tools use, gives trajprep's own windows (issue #31):

- sgan text by Social-GAN's ``TrajectoryDataset`` (agrimgupta92/sgan ``sgan/data/trajectories.py``,
  LMTraj's loader), its rules written here from its definition (no code of it in this repository):
  a file's frames are its sorted unique frame values; sequence ``k`` is frames ``k .. k+seq_len-1``
  (``skip`` 1, ``seq_len = obs_len + pred_len`` = 20); a pedestrian counts in it when its first row
  there is at frame ``k`` and its last at ``k+seq_len-1``, and the loader then copies its rows into
  those 20 slots, so it must have exactly one row at each of them (fewer or more is the loader's
  ``could not broadcast`` crash); positions ``numpy.around(_, 4)``; a sequence is kept with more than
  ``min_ped`` (1) such pedestrians;
- TrajNet++ ndjson by ``trajnetplusplustools.Reader``: one scene per target, its primary pedestrian's
  path the window's 20 consecutive frames and positions (2 decimals).

The default test phase of each split runs in the normal suite; every phase of every split under the
``slow`` mark (also part of the default suite and CI).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import trajnetplusplustools as tnt

from trajprep.corpus.export import default_window
from trajprep.splits import SPLITS, SplitPart
from trajprep.store import TrackStore
from trajprep.windows import WindowOptions, part_windows

SPLIT_NAMES = tuple(SPLITS)


def sgan_sequences(path: Path, window: WindowOptions) -> dict[str, np.ndarray]:
    """Social-GAN's sequences of one sgan text file (module docstring), vectorised: the start frame
    of each kept sequence, its pedestrians (ascending id, as ``numpy.unique`` orders them) with
    offsets, their (P, seq_len, 2) positions; and ``crash``, the (frame, pedestrian) pairs at which the
    real loader would fail (a pedestrian at a sequence's first and last frame without exactly one row
    at each frame between)."""
    seq_len, min_ped = window.seq_len, window.min_peds - 1  # trajprep's "at least n" is the loader's "> n - 1"
    data = pl.read_csv(path, separator="\t", has_header=False, schema={c: pl.Float64 for c in "fpxy"}).to_numpy()  # the loader: float(token) of each field
    frames = np.unique(data[:, 0])
    fi = np.searchsorted(frames, data[:, 0])
    order = np.lexsort((fi, data[:, 1]))
    ped, fi, xy = data[order, 1], fi[order], np.around(data[order, 2:4], decimals=4)
    _, pid = np.unique(ped, return_inverse=True)
    key = pid.astype(np.int64) * (frames.size + seq_len) + fi  # sorted: (pedestrian, frame index)
    last = np.searchsorted(key, key + seq_len - 1, side="right") - 1  # the pedestrian's last row inside the sequence from here
    at_end = (last < key.size) & (key[np.minimum(last, key.size - 1)] == key + seq_len - 1)
    first = np.concatenate([[True], key[1:] != key[:-1]])  # its first row at this frame (a duplicate is a second)
    considered = at_end & first
    rows = last - np.arange(key.size) + 1
    crash = considered & (rows != seq_len)
    ok = np.flatnonzero(considered & ~crash)
    ok = ok[np.lexsort((ped[ok], fi[ok]))]  # sequence by sequence, pedestrians ascending
    starts, counts = np.unique(fi[ok], return_counts=True)
    keep = np.isin(fi[ok], starts[counts > min_ped])
    ok = ok[keep]
    kept_starts, kept_counts = np.unique(fi[ok], return_counts=True)
    return {
        "frame": frames[kept_starts].astype(np.int64),
        "offsets": np.concatenate([[0], np.cumsum(kept_counts)]).astype(np.int64),
        "agent_id": ped[ok].astype(np.int64),
        "traj": xy[ok[:, None] + np.arange(seq_len)[None, :]],
        "crash": np.column_stack([frames[fi[crash]], ped[crash]]),
    }


def phases(split: str, all_phases: bool) -> list[str]:
    spec = SPLITS[split]
    return list(spec.phases) if all_phases else ["test"]


def export(cli, store: Path, out: Path, split: str, fmt: str, phase_names: list[str]) -> dict:
    """The real CLI's export of every fold of ``phase_names``; its manifest."""
    cli("tracks", "export", "--store", store, "--split", split, "--phases", ",".join(phase_names), "--format", fmt, "--out", out)
    return json.loads((out / "manifest.json").read_text())


def check_sgan(store_path: Path, out: Path, split: str, phase_names: list[str], cli) -> int:
    """Export as sgan text and hold every file to the loader's rules against trajprep's windows of its
    part; returns the sequences compared."""
    store = TrackStore.open(store_path)
    window = default_window(split)
    manifest = export(cli, store_path, out, split, "sgan", phase_names)
    compared = 0
    for rel, entry in manifest["files"].items():
        got = sgan_sequences(out / rel, window)
        assert got["crash"].size == 0, f"{rel}: the sgan loader would fail at (frame, pedestrian) {got['crash'][:3].tolist()}"
        (want,) = part_windows(store, [SplitPart(**entry["part"])], window)
        assert np.array_equal(got["frame"], want.frame), rel
        assert np.array_equal(got["offsets"], want.offsets) and np.array_equal(got["agent_id"], want.agent_id), rel
        assert np.array_equal(got["traj"].astype(np.float32), want.traj), rel
        compared += want.num_windows
    return compared


def check_trajnetpp(store_path: Path, out: Path, split: str, phase_names: list[str], cli) -> int:
    """Export as TrajNet++ ndjson, read with trajnetplusplustools: one scene per target of trajprep's
    windows, in order, each spanning the window's 20 consecutive frames of the file (no frame of the
    file strictly between), its primary's path those 20 frames at the window's positions (2
    decimals), fps = native_fps / frame_step; ``Reader.scene`` and ``paths_to_xy`` on a sample of
    scenes give the same primary path. Returns the scenes compared."""
    store = TrackStore.open(store_path)
    window = default_window(split)
    manifest = export(cli, store_path, out, split, "trajnetpp", phase_names)
    compared = 0
    for rel, entry in manifest["files"].items():
        part = SplitPart(**entry["part"])
        (want,) = part_windows(store, [part], window)
        scene_meta = store.scene(part.dataset, part.scene, part.subset)
        reader = tnt.Reader(str(out / rel), scene_type="paths")
        rows = np.array([(r.frame, r.pedestrian, r.x, r.y) for frame_rows in reader.tracks_by_frame.values() for r in frame_rows]).reshape(-1, 4)
        frames = np.unique(rows[:, 0]).astype(np.int64)
        scenes = list(reader.scenes_by_id.values())
        assert len(scenes) == want.num_peds, rel
        if not scenes:  # a run file without a window: its rows are written, no scene
            continue
        start = np.array([s.start for s in scenes], dtype=np.int64)
        end = np.array([s.end for s in scenes], dtype=np.int64)
        primary = np.array([s.pedestrian for s in scenes], dtype=np.int64)
        assert np.array_equal(start, want.frame[want.window_index]) and np.array_equal(primary, want.agent_id), rel
        k = np.searchsorted(frames, start)
        assert np.array_equal(frames[k + window.seq_len - 1], end), rel  # 20 consecutive frames of the file
        assert {s.fps for s in scenes} <= {scene_meta.native_fps / scene_meta.frame_step}, rel
        # every primary at all 20 frames, at the window's positions
        order = np.lexsort((rows[:, 0], rows[:, 1]))
        by_key = rows[order]
        span = int(frames.max()) + 1
        keys = by_key[:, 1].astype(np.int64) * span + by_key[:, 0].astype(np.int64)
        q = primary[:, None] * span + frames[k[:, None] + np.arange(window.seq_len)[None, :]]
        idx = np.minimum(np.searchsorted(keys, q), keys.size - 1)
        assert (keys[idx] == q).all(), rel
        assert np.abs(by_key[idx][:, :, 2:] - want.traj).max() <= 0.005 + 1e-4, rel
        for i in range(0, len(scenes), max(1, len(scenes) // 20)):  # the package's own scene reading
            _, paths = reader.scene(scenes[i].scene)
            path_xy = tnt.Reader.paths_to_xy(paths)[:, 0]
            assert np.array_equal(path_xy, by_key[idx[i]][:, 2:]), (rel, i)
        compared += len(scenes)
    return compared


@pytest.fixture(scope="module")
def split_store(store_of, eth_ucy_store: Path):
    """``split_store(split)``: the session's store of the split's dataset."""

    def get(split: str) -> Path:
        dataset = SPLITS[split].dataset
        return eth_ucy_store if dataset == "eth-ucy" else store_of(dataset)

    return get


@pytest.mark.parametrize("split", SPLIT_NAMES)
def test_sgan_text_meets_the_sgan_loader_default_test_phase(split: str, split_store, tmp_path: Path, cli) -> None:
    """The default test phase (every fold) of each split as sgan text: no pedestrian the Social-GAN
    loader would crash on, and its sequences, pedestrians and positions (4 decimals, float32) equal
    trajprep's windows of each file's part."""
    assert check_sgan(split_store(split), tmp_path / "sgan", split, phases(split, False), cli) > 0


@pytest.mark.parametrize("split", SPLIT_NAMES)
def test_trajnetpp_meets_trajnetplusplustools_default_test_phase(split: str, split_store, tmp_path: Path, cli) -> None:
    """The default test phase of each split as TrajNet++ ndjson, read by trajnetplusplustools: one
    scene per trajprep target, over 20 consecutive frames, primary positions the window's."""
    assert check_trajnetpp(split_store(split), tmp_path / "tnt", split, phases(split, False), cli) > 0


@pytest.mark.slow
@pytest.mark.parametrize("split", SPLIT_NAMES)
def test_every_phase_meets_both_loaders(split: str, split_store, tmp_path: Path, cli) -> None:
    """Every phase of every fold of each split, sgan text and TrajNet++ ndjson, by the same rules."""
    assert check_sgan(split_store(split), tmp_path / "sgan", split, phases(split, True), cli) > 0
    assert check_trajnetpp(split_store(split), tmp_path / "tnt", split, phases(split, True), cli) > 0
