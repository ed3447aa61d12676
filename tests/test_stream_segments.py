"""The record stream of a phase in segments (issue #30, trajprep.corpus.stream over
trajprep.corpus.segmented): with a row budget small enough to cut the real ETH/UCY scene files into
segments, the stream never loads the whole phase, and its lines (whole, per shard, sampled, in chat
form, as tables, through the iterable datasets) are those of the stream that holds the phase and of
the file ``trajprep export`` writes."""

from __future__ import annotations

import gzip
from pathlib import Path

import pyarrow as pa
import pytest

from trajprep.corpus import stream as stream_module
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.export import ExportOptions, PhaseSpec, export_corpus, split_phases
from trajprep.corpus.inputs import phase_inputs
from trajprep.corpus.stream import CorpusStream, SegmentedStreamError, StreamError
from trajprep.corpus.variants import Variant
from trajprep.splits import SplitPart
from trajprep.store import TrackStore

VAL_ROWS = 2700   # hotel's val phase: 7 scene files of 481-3,460 rows -> eth and zara01 together, students001 in frame chunks
TRAIN_ROWS = 150  # golden/train-mini's one scene file (biwi_hotel train) in several segments
WHOLE = 10**12
HOTEL_TRAIN = SplitPart("eth-ucy", "biwi_hotel", "train")


@pytest.fixture(scope="module")
def store(eth_ucy_store: Path) -> TrackStore:
    return TrackStore.open(eth_ucy_store)


@pytest.fixture(scope="module")
def hotel_val(store: TrackStore) -> PhaseSpec:
    return split_phases(store, "leave-one-out", ["hotel"], ["val"])[0]


@pytest.fixture
def whole_loads(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The streams' whole-phase loads (``load_phase`` calls, each's target count): a segmented
    stream must make none."""
    loads: list[int] = []
    real = stream_module.load_phase

    def counting(*args: object, **kwargs: object):
        phase = real(*args, **kwargs)
        loads.append(phase.num_targets)
        return phase

    monkeypatch.setattr(stream_module, "load_phase", counting)
    return loads


def val_stream(store: TrackStore, rows: int, **options: object) -> CorpusStream:
    # chunks of ~256 forecast targets: several per segment, some straddling a segment end
    return CorpusStream(store, "leave-one-out", "hotel", "val", Variant.parse("meter-multimodal"), chunk_bytes=512 << 10, segment_rows=rows, **options)


def train_stream(train_mini_store: Path, rows: int, **options: object) -> CorpusStream:
    return CorpusStream(
        TrackStore.open(train_mini_store), "custom", "hotel", "train", Variant.parse("meter-multimodal"), parts=(HOTEL_TRAIN,), chunk_bytes=256 << 10,
        segment_rows=rows, **options,
    )


def test_val_stream_in_segments_is_the_exported_file(store: TrackStore, hotel_val: PhaseSpec, tmp_path: Path, whole_loads: list[int]) -> None:
    """hotel val meter-multimodal (5,136 targets, 7 scene files, a file cut across segments, six task
    types with labels and captions): the segmented stream's lines are the file ``export`` writes (in
    segments, the same bytes as whole: tests/test_export_segments.py), its counts exact from the
    counting pass, shards (i, 7) concatenate to the file with the sizes of the whole stream's shards,
    chunks straddling a segment end come in two blocks, and ``context`` is refused with the remedy."""
    export_corpus(store, tmp_path, [hotel_val], ExportOptions(variants=(Variant.parse("meter-multimodal"),), segment_rows=VAL_ROWS, trainer_config=False))
    stream = val_stream(store, VAL_ROWS)
    assert stream.in_segments and sum(1 for _ in phase_inputs(store, hotel_val.parts, train=False, max_rows=VAL_ROWS)) > 2
    exported = (tmp_path / stream.filename).read_bytes()
    chunks = list(stream.chunks())
    assert b"".join(chunks) == exported and stream.num_records == exported.count(b"\n")
    shards = [list(stream.lines((i, 7))) for i in range(7)]
    assert [line for s in shards for line in s] == exported.splitlines(keepends=True)
    assert whole_loads == []  # never the whole phase
    whole = val_stream(store, WHOLE)
    assert not whole.in_segments
    assert whole.blocks() == stream.blocks() and [whole.shard_records((i, 7)) for i in range(7)] == [stream.shard_records((i, 7)) for i in range(7)] == [len(s) for s in shards]
    assert len(chunks) > len(list(whole.chunks())) and whole_loads == [5136]  # some chunks were cut at a segment end
    with pytest.raises(SegmentedStreamError, match="segment_rows=2,700"):
        stream.context  # noqa: B018


def test_train_stream_in_segments_is_the_papers_file_and_samples_the_same(train_mini_store: Path, shared_root: Path, whole_loads: list[int]) -> None:
    """golden/train-mini (45 targets, 200 augmented forecast records each, the seeded neighbour
    shuffle going on across segments): the segmented stream's 5 shards join to the paper's file;
    ``augment="sample"`` draws, in epochs 0 and 1 and in shards (i, 3), exactly the unsegmented
    stream's records (the phase's target index, not a segment's, picks the augmentation)."""
    with gzip.open(shared_root / "golden" / "train-mini" / "hotel-train-8-12-meter-multimodal.json.gz") as handle:
        golden = handle.read()
    stream = train_stream(train_mini_store, TRAIN_ROWS)
    assert stream.in_segments and stream.num_records == golden.count(b"\n") == 45 * 205
    assert b"".join(b"".join(stream.chunks((i, 5))) for i in range(5)) == golden
    sampled = {}
    for epoch in (0, 1):
        parts = train_stream(train_mini_store, TRAIN_ROWS, augment="sample")
        parts.set_epoch(epoch)
        sampled[epoch] = [line for i in range(3) for line in parts.lines((i, 3))]
        assert parts.num_records == 45 * 6
    assert sampled[0] != sampled[1] and whole_loads == []
    for epoch in (0, 1):
        whole = train_stream(train_mini_store, WHOLE, augment="sample", epoch=epoch)
        assert not whole.in_segments and list(whole.lines()) == sampled[epoch]


def test_chat_form_and_tables_in_segments(store: TrackStore, hotel_val: PhaseSpec, tmp_path: Path) -> None:
    """``--format messages``: the segmented stream in chat form is the file export writes; its
    ``tables()`` of a shard (typed as the parquet export) hold the whole stream's shard's rows, in order."""
    export_corpus(store, tmp_path, [hotel_val], ExportOptions(variants=(Variant.parse("meter-multimodal"),), format="messages", trainer_config=False))
    form = ChatForm("messages")
    stream = val_stream(store, VAL_ROWS, chat=form)
    assert stream.in_segments
    assert b"".join(stream.chunks()) == (tmp_path / stream.filename).read_bytes()
    segmented_tables = pa.concat_tables(list(val_stream(store, VAL_ROWS).tables((1, 3))))
    whole_tables = pa.concat_tables(list(val_stream(store, WHOLE).tables((1, 3))))
    assert segmented_tables.num_rows == 5136 * 6 // 3 and segmented_tables.equals(whole_tables)


def test_empty_segmented_phase_and_bad_budget(store: TrackStore) -> None:
    """A segmented phase without a window is refused as the whole one is (typed, naming the phase),
    and a non-positive row budget is refused."""
    with pytest.raises(StreamError, match="segment_rows must be positive"):
        val_stream(store, 0)
    from trajprep.windows import WindowOptions

    empty = val_stream(store, VAL_ROWS, window=WindowOptions(min_peds=10**6))
    assert empty.in_segments
    with pytest.raises(StreamError, match="hotel val: no window to stream"):
        empty.num_records  # noqa: B018


def test_iterable_datasets_over_a_segmented_phase(eth_ucy_store: Path, train_mini_store: Path, whole_loads: list[int]) -> None:
    """hf_iterable_dataset (4 shards) and TorchRecordDataset (3 shards, in-process) over hotel val
    (meter: forecast records with the scene's caption) in segments yield the records of the
    unsegmented dataset, in the same order; the Torch dataset
    with augment="sample" and set_epoch(1) over golden/train-mini in segments, the unsegmented one's."""
    import torch.utils.data

    from trajprep.corpus.iterable import TorchRecordDataset, hf_iterable_dataset

    args = (eth_ucy_store, "leave-one-out", "hotel", "val", "meter")
    segmented_hf = list(hf_iterable_dataset(*args, n_shards=4, segment_rows=VAL_ROWS))
    segmented_torch = list(TorchRecordDataset(*args, n_shards=3, segment_rows=VAL_ROWS))
    train_args = (train_mini_store, "custom", "hotel", "train", "meter-multimodal")
    sampled = {}
    for rows in (TRAIN_ROWS, WHOLE):
        ds = TorchRecordDataset(*train_args, n_shards=3, augment="sample", parts=(HOTEL_TRAIN,), segment_rows=rows)
        ds.set_epoch(1)
        sampled[rows] = list(torch.utils.data.DataLoader(ds, batch_size=None))  # (in this process: load_phase is watched)
        if rows == TRAIN_ROWS:
            assert whole_loads == []
    assert sampled[TRAIN_ROWS] == sampled[WHOLE] and len(sampled[WHOLE]) == 45 * 6
    assert segmented_hf == list(hf_iterable_dataset(*args, n_shards=4)) == segmented_torch and len(segmented_hf) == 5136
