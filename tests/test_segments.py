"""A phase in segments (``trajprep.windows.phase_segments``): the segments of any size put together
are the whole phase's windows, prompt sets and labels, bit for bit — the ground out-of-core label and
export stand on (docs/out-of-core.md)."""

from __future__ import annotations

import numpy as np
import pytest

from labels import compute_labels
from trajprep.splits import get_split
from trajprep.store import TrackStore
from trajprep.windows import WindowOptions, chunk_starts, concat_windows, phase_prompts, phase_segments, phase_windows


def _joined(store, parts, options, train, max_rows):
    segments = list(phase_segments(store, parts, options, train=train, max_rows=max_rows))
    windows = concat_windows([s.windows for s in segments])
    members = np.concatenate([np.where(s.prompts.members >= 0, s.prompts.members + s.first_target, -1) for s in segments])
    size = np.concatenate([s.prompts.size for s in segments])
    return segments, windows, members, size


def _same_windows(a, b) -> None:
    assert a.num_windows == b.num_windows and a.num_peds == b.num_peds
    for name in ("scene", "frame", "offsets", "agent_id", "non_linear"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.traj.tobytes() == b.traj.tobytes()


@pytest.mark.parametrize("fold, phase, max_rows", [("univ", "train", 3_000), ("hotel", "train", 700), ("zara1", "test", 900), ("eth", "val", 10**9)])
def test_segments_join_into_the_phase(eth_ucy_store, fold: str, phase: str, max_rows: int) -> None:
    """Cut at any row budget (scene files chunked by frames, small ones together), the segments'
    windows, prompt sets (the train shuffle included) and labels equal the whole phase's; the
    segments' first_window / first_target and part index say where each sits."""
    store = TrackStore.open(eth_ucy_store)
    split = get_split("leave-one-out", store=store)
    parts = split.parts(store, fold, phase)
    train = phase == "train"
    whole = phase_windows(store, split, fold, phase)
    prompts = phase_prompts(whole, train=train)
    segments, windows, members, size = _joined(store, parts, WindowOptions(), train, max_rows)
    if max_rows < 10**9:
        assert len(segments) > len(parts)  # the budget really cut scene files
    else:
        assert len(segments) == 1
    _same_windows(windows, whole)
    np.testing.assert_array_equal(members, prompts.members)
    np.testing.assert_array_equal(size, prompts.size)
    starts = np.cumsum([0] + [s.windows.num_windows for s in segments])[:-1]
    assert [s.first_window for s in segments] == list(starts)
    names = np.array([p.scene for p in parts], dtype=object)
    np.testing.assert_array_equal(np.concatenate([names[s.part] for s in segments]), whole.scene)
    labels = compute_labels(whole, prompts)
    for s in segments[:: max(1, len(segments) // 5)]:
        mine = compute_labels(s.windows, s.prompts)
        rows = slice(s.first_target, s.first_target + s.windows.num_peds)
        for name in labels.names:
            np.testing.assert_array_equal(mine[name], labels[name][rows], err_msg=name)


def test_stride_and_chunks(eth_ucy_store) -> None:
    """With a stride, chunks start on its multiples: a chunked scene keeps the windows the whole one
    keeps; a budget smaller than one window's rows still advances one stride at a time."""
    store = TrackStore.open(eth_ucy_store)
    split = get_split("leave-one-out", store=store)
    options = WindowOptions(stride=3)
    parts = split.parts(store, "eth", "test")
    whole = concat_windows([w for w in (phase_windows(store, split, "eth", "test", options),)])
    _, windows, _, _ = _joined(store, parts, options, False, 500)
    _same_windows(windows, whole)
    starts = chunk_starts(np.full(100, 50), options, 10)
    assert starts[0] == 0 and starts[-1] == 100 - 20 + 1 and (np.diff(starts)[:-1] == 3).all() and 0 < starts[-1] - starts[-2] <= 3


def test_label_files_in_segments_hold_the_whole_phase(eth_ucy_store, tmp_path) -> None:
    """`run_label` writes a phase segment by segment: with a budget that cuts univ's scene files into
    many chunks, the file holds the same rows (window index counted over the phase) as the one the
    whole phase gives, with the same distribution; the whole-phase file is byte for byte what one
    `write_parquet` of the table wrote before segments existed (label_table of label_phase)."""
    import shutil

    import polars as pl

    from trajprep.integrity import write_parquet
    from trajprep.labelling import label_phase, label_table, run_label

    root = tmp_path / "store"
    shutil.copytree(eth_ucy_store, root)
    store = TrackStore.open(root)
    (whole,) = run_label(store, "leave-one-out", ["univ"], ["train"], "lmtraj")
    expected = whole.path.read_bytes()
    write_parquet(label_table(*label_phase(store, "leave-one-out", "univ", "train", "lmtraj")), tmp_path / "one.parquet")
    assert (tmp_path / "one.parquet").read_bytes() == expected
    (cut,) = run_label(TrackStore.open(root), "leave-one-out", ["univ"], ["train"], "lmtraj", max_rows=2_000)
    assert cut.targets == whole.targets and cut.distribution == whole.distribution
    got = pl.read_parquet(cut.path)
    assert pl.read_parquet(tmp_path / "one.parquet").equals(got)
    import pyarrow.parquet as pq

    assert pq.ParquetFile(cut.path).num_row_groups > 5  # written in pieces


def test_baselines_scored_in_segments_equal_the_whole_phase(eth_ucy_store, monkeypatch: pytest.MonkeyPatch) -> None:
    """`eval baselines` scores a phase a segment at a time, and a segment a block of targets at a
    time, and pools per-target errors once: cut into many segments and blocks, every fold's ADE/FDE
    of every baseline is the whole phase's to the last bit."""
    from trajprep.eval import benchmark
    from trajprep.eval.benchmark import baseline_table

    store = TrackStore.open(eth_ucy_store)
    whole = baseline_table(store, "leave-one-out", folds=("univ", "zara1"))
    monkeypatch.setattr(benchmark, "SCORE_BLOCK", 777)
    cut = baseline_table(store, "leave-one-out", folds=("univ", "zara1"), max_rows=1_500)
    assert cut.metrics == whole.metrics and cut.metrics[("kalman", "univ")].count > 20_000
