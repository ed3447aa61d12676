"""``trajprep export`` of a phase in segments (issue #30, trajprep.corpus.segmented): with a row budget
small enough to cut the real ETH/UCY scene files into many segments, every file has the bytes, and
its manifest entry the counts and digests, of the export that holds the phase whole."""

from __future__ import annotations

import gzip
import hashlib
import json
from dataclasses import replace
from pathlib import Path

import pytest

from trajprep.corpus import writer
from trajprep.corpus.export import Exporter, ExportOptions, PhaseSpec, export_corpus, split_phases
from trajprep.corpus.inputs import load_phase, phase_inputs, segmented
from trajprep.corpus.variants import Variant
from trajprep.splits import SplitPart
from trajprep.store import TrackStore

VAL_ROWS = 2700    # hotel's val phase: 7 scene files of 481-3,460 rows -> eth and zara01 together, students001 in frame chunks
TRAIN_ROWS = 400   # biwi_eth's train file (3,666 rows) in ~10 segments


def variants(*names: str) -> tuple[Variant, ...]:
    return tuple(Variant.parse(n) for n in names)


def export_both(store: TrackStore, out: Path, spec: PhaseSpec, options: ExportOptions, rows: int) -> tuple[dict, dict]:
    """Export ``spec`` whole and in segments of ``rows``: (name -> bytes, manifest files) of each."""
    runs = []
    for label, budget in (("whole", 10**12), ("segments", rows)):
        export_corpus(store, out / label, [spec], replace(options, segment_rows=budget, trainer_config=False))
        manifest = json.loads((out / label / "manifest.json").read_text())
        files = {}
        for name, entry in manifest["files"].items():
            for file in [s["name"] for s in entry["shards"]] if "shards" in entry else [name]:
                files[file] = (out / label / file).read_bytes()
        runs.append((files, manifest["files"]))
    assert segmented(store, spec.parts, rows) and not segmented(store, spec.parts, 10**12)
    scenes = [set(seg.window_scene.tolist()) for seg in phase_inputs(store, spec.parts, train=spec.train, max_rows=rows)]
    assert any(sum(i in s for s in scenes) > 1 for i in range(len(spec.parts)))  # a scene file really cut into segments
    return runs[0], runs[1]


def assert_same(whole: tuple[dict, dict], parts: tuple[dict, dict]) -> None:
    assert set(whole[0]) == set(parts[0])
    for name in whole[0]:
        assert hashlib.sha256(whole[0][name]).hexdigest() == hashlib.sha256(parts[0][name]).hexdigest(), name
    assert whole[1] == parts[1]  # targets, records per type, bytes, sha256, content digests, key


@pytest.fixture(scope="module")
def store(eth_ucy_store: Path) -> TrackStore:
    return TrackStore.open(eth_ucy_store)


@pytest.fixture(scope="module")
def hotel_val(store: TrackStore) -> PhaseSpec:
    return split_phases(store, "leave-one-out", ["hotel"], ["val"])[0]


@pytest.fixture(scope="module")
def eth_train() -> PhaseSpec:
    return PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_eth", "train"),))


def test_multimodal_val_phase_in_segments_is_the_same(store: TrackStore, hotel_val: PhaseSpec, tmp_path: Path) -> None:
    """Meter and pixel multimodal (labels of each segment, captions, pixels through the homography)
    and meter-nocontext: 5,136 targets of 7 scene files cut into segments give the whole export's
    files and manifest entries (record ids go on across segments)."""
    options = ExportOptions(variants=variants("meter-multimodal", "pixel-multimodal", "meter-nocontext"))
    whole, parts = export_both(store, tmp_path, hotel_val, options, VAL_ROWS)
    assert_same(whole, parts)
    assert any(len(set(seg.window_scene.tolist())) > 1 for seg in phase_inputs(store, hotel_val.parts, train=False, max_rows=VAL_ROWS))
    entry = parts[1]["hotel-val-8-12-meter-multimodal.json"]
    assert entry["targets"] == load_phase(store, hotel_val.parts, train=False).num_targets and entry["records"]["group"] == entry["targets"]


@pytest.mark.parametrize("codec", ["zstd", "gzip"])
def test_compressed_train_phase_in_segments_is_the_same(store: TrackStore, eth_train: PhaseSpec, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, codec: str) -> None:
    """A train file (200 augmentations, the seeded neighbour shuffle going on across segments),
    compressed, with chunks of 2 targets so that many chunks straddle a segment end: each is still
    one frame (built in two parts), and the file has the whole export's bytes; --jobs 2 on a
    segmented phase builds in-process, the same bytes, and says so."""
    monkeypatch.setattr(writer, "CHUNK_BYTES", 1 << 20)
    options = ExportOptions(variants=variants("meter-nocontext"), compress=codec, jobs=2, content_digest=True)
    whole, parts = export_both(store, tmp_path, eth_train, options, TRAIN_ROWS)
    assert_same(whole, parts)
    assert any(seg.first_target % 2 for seg in phase_inputs(store, eth_train.parts, train=True, max_rows=TRAIN_ROWS))  # chunks straddle segment ends
    entry = parts[1][f"hotel-train-8-12-meter-nocontext.json{writer.COMPRESSORS[codec]}"]
    assert entry["augmentations"] == 200 and entry["records"]["forecast"] == 200 * entry["targets"]
    if codec == "zstd":  # the user is told that --jobs did not start workers
        exporter = Exporter(store, tmp_path / "told", replace(options, segment_rows=TRAIN_ROWS, trainer_config=False))
        exporter.export([eth_train])
        assert exporter.notes == ["hotel train: too large to hold, exported in segments in this process (--jobs applies to phases that fit)"]


def test_train_golden_file_in_segments(train_mini_store: Path, shared_root: Path, tmp_path: Path) -> None:
    """The paper's train-mini file (golden bytes), exported from a budget that cuts its one scene
    file into several segments."""
    store = TrackStore.open(train_mini_store)
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    assert sum(1 for _ in phase_inputs(store, spec.parts, train=True, max_rows=150)) > 2
    export_corpus(store, tmp_path, [spec], ExportOptions(variants=variants("meter-multimodal"), segment_rows=150, trainer_config=False))
    name = "hotel-train-8-12-meter-multimodal.json"
    assert (tmp_path / name).read_bytes() == gzip.decompress((shared_root / "golden/train-mini" / f"{name}.gz").read_bytes())


@pytest.mark.parametrize("form", [{"format": "messages"}, {"format": "parquet"}, {"shards": 3}], ids=["messages", "parquet", "shards"])
def test_other_forms_in_segments_are_the_same(store: TrackStore, hotel_val: PhaseSpec, tmp_path: Path, form: dict) -> None:
    """Chat records (--format messages), typed parquet (row groups cut by content) and --shards 3
    (each shard's ranges of each type cut at segment ends) of a segmented multimodal phase: the
    whole export's files."""
    options = ExportOptions(variants=variants("meter-multimodal"), **form)
    whole, parts = export_both(store, tmp_path, hotel_val, options, VAL_ROWS)
    assert_same(whole, parts)


def test_dry_run_of_a_segmented_phase(store: TrackStore, hotel_val: PhaseSpec, tmp_path: Path) -> None:
    """--dry-run counts a segmented phase's records exactly (one pass over its segments) and
    estimates its bytes from the first segment, scaled by the targets: within a factor 1.5 of the
    file written; nothing is written."""
    options = ExportOptions(variants=variants("meter-multimodal"), trainer_config=False)
    planned = export_corpus(store, tmp_path / "plan", [hotel_val], replace(options, dry_run=True, segment_rows=VAL_ROWS))
    written = export_corpus(store, tmp_path / "out", [hotel_val], options)
    assert not (tmp_path / "plan").exists()
    assert [r.records for r in planned] == [r.records for r in written] and planned[0].planned
    assert 1 / 1.5 < planned[0].bytes / written[0].bytes < 1.5


def test_position_table_in_blocks(store: TrackStore, hotel_val: PhaseSpec, monkeypatch: pytest.MonkeyPatch) -> None:
    """The position table written and checked in blocks of 7 pedestrian-windows is the one made in
    a single block (hotel's val phase, 5,136 windows of 7 scene files), and a wrong row still sends
    every window to rows of its own."""
    import numpy as np

    from trajprep.corpus import assemble

    phase = load_phase(store, hotel_val.parts, train=False)
    traj, centre, rows = phase.windows.traj, np.zeros((phase.num_targets, 2)), phase.windows.track_row
    whole = assemble.position_table(traj, centre, rows)
    monkeypatch.setattr(assemble, "POSITION_BLOCK", 7)
    blocked = assemble.position_table(traj, centre, rows)
    assert whole[0].tobytes() == blocked[0].tobytes() and np.array_equal(whole[1], blocked[1])
    assert whole[0].shape[0] < traj.shape[0] * traj.shape[1]  # rows really shared
    wrong = rows.copy()
    wrong[-1] -= 1  # the last window's rows shifted onto its neighbour's: the check fails in its block
    positions, first = assemble.position_table(traj, centre, wrong)
    assert np.array_equal(first, np.arange(phase.num_targets) * traj.shape[1])
