"""The record stream: the corpus generated on the fly, whole or in shards, equals the exported bytes.

Golden files (the paper's own output) are the reference: every eth test variant, and the train-mini
files (200 augmentations per forecast record). Shards must concatenate to the file and each shard
must assemble only the targets its records come from. The chat forms stream the same records in
their turns (the golden files rewritten by chatspec, tests/test_chat.py).
"""

from __future__ import annotations

import gzip
import hashlib
import json
from pathlib import Path

import pytest

from trajprep.corpus.assemble import ChunkAssembler
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.shards import ShardError, shard_bounds
from trajprep.corpus.stream import CorpusStream, StreamError
from trajprep.corpus.variants import VARIANTS, Variant
from trajprep.splits import SplitPart
from trajprep.store import TrackStore

from test_chat import chat_file, chat_line


@pytest.fixture(scope="module")
def store(eth_ucy_store: Path) -> TrackStore:
    return TrackStore.open(eth_ucy_store)


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_stream_equals_the_papers_eth_test_file(store: TrackStore, shared_root: Path, variant: Variant) -> None:
    stream = CorpusStream(store, "leave-one-out", "eth", "test", variant)
    golden = (shared_root / "golden" / "eth-test" / stream.filename).read_bytes()
    assert b"".join(stream.chunks()) == golden
    assert stream.num_records == golden.count(b"\n")


def test_shards_concatenate_to_the_file(store: TrackStore, shared_root: Path) -> None:
    stream = CorpusStream(store, "leave-one-out", "eth", "test", Variant.parse("meter-multimodal"), chunk_bytes=64 << 10)
    golden = (shared_root / "golden" / "eth-test" / stream.filename).read_bytes().splitlines(keepends=True)
    for n in (2, 7):
        shards = [list(stream.lines((i, n))) for i in range(n)]
        assert [len(s) for s in shards] == [b - a for a, b in (shard_bounds(len(golden), i, n) for i in range(n))]
        assert [line for s in shards for line in s] == golden
    first = next(stream.records((3, 7)))
    assert first == json.loads(golden[shard_bounds(len(golden), 3, 7)[0]])


def test_train_shards_assemble_only_their_own_targets(train_mini_store: Path, shared_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A train file (200 augmented forecast records per target): shard bytes match the golden file's,
    and a shard's chunks cover only the targets of its records (its cost follows its size)."""
    part = SplitPart("eth-ucy", "biwi_hotel", "train")  # the store holds only this file (golden/train-mini)
    stream = CorpusStream(TrackStore.open(train_mini_store), "custom", "hotel", "train", Variant.parse("meter-multimodal"), chunk_bytes=256 << 10, parts=(part,))
    with gzip.open(shared_root / "golden" / "train-mini" / (stream.filename + ".gz")) as handle:
        golden = handle.read()
    assembled: list[tuple[str, int, int]] = []
    real = ChunkAssembler.chunk

    def counting(self, ctx, kind, start, stop):
        assembled.append((kind, start, stop))
        return real(self, ctx, kind, start, stop)

    monkeypatch.setattr(ChunkAssembler, "chunk", counting)
    n = 5
    parts = []
    for i in range(n):
        assembled.clear()
        parts.append(b"".join(stream.chunks((i, n))))
        lo, hi = shard_bounds(stream.num_records, i, n)
        forecast = stream.blocks()[0][1]
        targets = sum(e - s for kind, s, e in assembled if kind == "forecast")
        if hi <= forecast:  # all of this shard is forecast records: 200 per target, plus the edge targets
            assert targets <= (hi - lo) // 200 + 2
    assert hashlib.sha256(b"".join(parts)).hexdigest() == hashlib.sha256(golden).hexdigest()


def test_bad_shards_are_refused() -> None:
    for index, count in ((0, 0), (3, 3), (-1, 2)):
        with pytest.raises(ShardError, match="shard"):
            shard_bounds(10, index, count)


def test_sampled_augmentation_shows_one_augmented_copy_per_target_and_epoch(train_mini_store: Path, shared_root: Path) -> None:
    """On-the-fly augmentation: each forecast line is the golden file's line of the drawn
    augmentation (same id and bytes); the other task types are unchanged; epochs draw anew; shards
    and chunk sizes do not change the draw."""
    part = SplitPart("eth-ucy", "biwi_hotel", "train")
    store = TrackStore.open(train_mini_store)

    def stream(epoch: int = 0, chunk_bytes: int = 256 << 10) -> CorpusStream:
        return CorpusStream(store, "custom", "hotel", "train", Variant.parse("meter-multimodal"), parts=(part,), augment="sample", epoch=epoch, chunk_bytes=chunk_bytes)

    with gzip.open(shared_root / "golden" / "train-mini" / "hotel-train-8-12-meter-multimodal.json.gz") as handle:
        golden = handle.read().splitlines(keepends=True)
    forecast = {json.loads(line)["id"]: line for line in golden[:9000]}
    lines = list(stream().lines())
    assert len(lines) == 45 * 6 and lines[45:] == golden[9000:]
    ids = [json.loads(line)["id"] for line in lines[:45]]
    assert [i // 200 for i in ids] == list(range(45))  # one record per target, in target order
    assert all(forecast[i] == line for i, line in zip(ids, lines[:45]))
    assert len({i % 200 for i in ids}) > 30  # spread over the augmentations, not one fixed copy
    other = [json.loads(line)["id"] for line in list(stream(epoch=1).lines())[:45]]
    assert other != ids and [i // 200 for i in other] == list(range(45))
    sharded = [line for i in range(4) for line in stream(chunk_bytes=8 << 10).lines((i, 4))]
    assert sharded == lines
    with pytest.raises(StreamError, match="augment"):
        CorpusStream(store, "custom", "hotel", "train", Variant.parse("meter"), parts=(part,), augment="some")


# --------------------------------------------------------------------------- the chat forms (trajprep.corpus.chat)

CHAT = {
    "messages": ChatForm("messages"),
    "prompt-completion-t5-system": ChatForm("prompt-completion", "t5", "Forecast the walk."),
}


@pytest.mark.parametrize("name", list(CHAT))
def test_chat_stream_equals_the_chat_form_of_the_papers_eth_test_files(store: TrackStore, shared_root: Path, name: str) -> None:
    """Every eth test variant streamed in a chat form: the golden file's records rewritten by
    chatspec (tests/test_chat.py), under the export's file name; shards concatenate to it."""
    form = CHAT[name]
    for variant in VARIANTS:
        stream = CorpusStream(store, "leave-one-out", "eth", "test", variant, chat=form, chunk_bytes=64 << 10)
        golden = (shared_root / "golden" / "eth-test" / variant.filename("eth", "test", 8, 12)).read_bytes()
        expected = chat_file(golden, form.format, form.framing, form.system_prompt)
        assert stream.filename == f"eth-test-8-12-{variant.name}.{form.format}.json"
        assert b"".join(stream.chunks()) == expected and stream.num_records == golden.count(b"\n")
        if variant.name == "meter-multimodal":
            assert [line for i in range(7) for line in stream.lines((i, 7))] == expected.splitlines(keepends=True)


def test_chat_train_shards_and_sampled_augmentations_follow_the_json_stream(train_mini_store: Path, shared_root: Path) -> None:
    """golden/train-mini in messages form: 5 shards join to the chat form of the golden file; with
    augment="sample" each epoch draws the JSON stream's augmentations (the same records, in chat form)."""
    part = SplitPart("eth-ucy", "biwi_hotel", "train")
    store = TrackStore.open(train_mini_store)
    form = ChatForm("messages", system_prompt="Hi.")

    def stream(chat: ChatForm | None, **options: object) -> CorpusStream:
        return CorpusStream(store, "custom", "hotel", "train", Variant.parse("meter-multimodal"), parts=(part,), chunk_bytes=256 << 10, chat=chat, **options)

    with gzip.open(shared_root / "golden" / "train-mini" / "hotel-train-8-12-meter-multimodal.json.gz") as handle:
        golden = handle.read()
    whole = stream(form)
    assert b"".join(b"".join(whole.chunks((i, 5))) for i in range(5)) == chat_file(golden, "messages", "plain", "Hi.")
    for epoch in (0, 1):
        paper = list(stream(None, augment="sample", epoch=epoch).lines())
        chat = [line for i in range(3) for line in stream(form, augment="sample", epoch=epoch).lines((i, 3))]
        assert chat == [chat_line(line, "messages", "plain", "Hi.") for line in paper] and len(chat) == 45 * 6
