"""Training datasets over the record stream give a trainer what the exported file gives it.

The reference is the paper's own eth test file (golden) read the way the paper's trainer reads it,
``datasets.load_dataset("json", ...)``, then tokenized (T5's byte tokenizer, which needs no files),
collated by ``DataCollatorForSeq2Seq`` and fed to a tiny T5 for four optimiser steps: the stream must
give the same batches and the same losses, and its shards must reach DataLoader workers and
distributed ranks exactly once.
"""

from __future__ import annotations

import json
from pathlib import Path

import datasets  # a test dependency (pyproject [test])
import pytest
import torch
from datasets.distributed import split_dataset_by_node
from transformers import ByT5Tokenizer, DataCollatorForSeq2Seq

from trajprep.corpus.iterable import TorchRecordDataset, hf_iterable_dataset
from trajprep.splits import SplitPart

FILE = "eth-test-8-12-meter-multimodal.json"


@pytest.fixture(scope="module")
def golden(shared_root: Path) -> list[dict]:
    path = shared_root / "golden" / "eth-test" / FILE
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def key(r: dict) -> tuple[str, int]:
    return r["type"], r["id"]


def test_hf_dataset_yields_the_file_in_order_and_tokenizes_to_the_same_batches(eth_ucy_store: Path, shared_root: Path, golden: list[dict]) -> None:
    ds = hf_iterable_dataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=4)
    assert ds.n_shards == 4
    streamed = list(ds)
    assert streamed == golden

    tokenizer = ByT5Tokenizer()
    collator = DataCollatorForSeq2Seq(tokenizer, label_pad_token_id=-100)

    def tokenize(batch: dict[str, list]) -> dict[str, list]:
        out = tokenizer(batch["observation"], max_length=512, truncation=True)
        out["labels"] = tokenizer(text_target=batch["forecast"], max_length=128, truncation=True)["input_ids"]
        return out

    columns = list(golden[0])
    from_file = datasets.load_dataset("json", data_files=str(shared_root / "golden" / "eth-test" / FILE), split="train")
    file_batches = from_file.map(tokenize, batched=True, remove_columns=columns)
    stream_batches = ds.map(tokenize, batched=True, remove_columns=columns)
    from transformers import T5Config, T5ForConditionalGeneration

    torch.manual_seed(0)
    config = T5Config(vocab_size=len(tokenizer), d_model=32, d_ff=64, num_layers=1, num_heads=2, d_kv=16, dropout_rate=0.0, decoder_start_token_id=tokenizer.pad_token_id)
    model = T5ForConditionalGeneration(config)
    losses: dict[str, list[float]] = {"stream": [], "file": []}
    batches: dict[str, list[dict]] = {"stream": [], "file": []}
    start = {k: v.clone() for k, v in model.state_dict().items()}
    for source in ("stream", "file"):
        model.load_state_dict(start)
        optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
        rows = torch.utils.data.DataLoader(stream_batches, batch_size=16, collate_fn=collator) if source == "stream" else (
            collator([file_batches[j] for j in range(i, i + 16)]) for i in range(0, 64, 16)
        )
        for _, batch in zip(range(4), rows):
            loss = model(**batch).loss  # the trainer's call: input_ids, attention_mask, labels
            loss.backward()
            optimizer.step()
            optimizer.zero_grad()
            losses[source].append(loss.item())
            batches[source].append(batch)
    for got, expected in zip(batches["stream"], batches["file"], strict=True):
        assert set(got) == set(expected) and all(torch.equal(got[k], expected[k]) for k in expected)
    assert losses["stream"] == losses["file"] and len(losses["file"]) == 4


def test_hf_shuffle_and_epochs_follow_the_seed(eth_ucy_store: Path, golden: list[dict]) -> None:
    ds = hf_iterable_dataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter", n_shards=4).shuffle(seed=3, buffer_size=64)
    first = [key(r) for r in ds]
    assert first == [key(r) for r in ds]  # same seed and epoch: same order
    ds.set_epoch(1)
    second = [key(r) for r in ds]
    assert second != first and sorted(second) == sorted(first) == sorted(key(r) for r in golden if r["type"] == "forecast")


def test_ranks_and_workers_see_every_record_once(eth_ucy_store: Path, golden: list[dict]) -> None:
    everything = sorted(key(r) for r in golden)
    ds = hf_iterable_dataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=4)
    by_rank = [[key(r) for r in split_dataset_by_node(ds, rank=r, world_size=2)] for r in range(2)]
    assert not set(by_rank[0]) & set(by_rank[1]) and sorted(by_rank[0] + by_rank[1]) == everything

    seen = []
    for rank in range(2):
        plain = TorchRecordDataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=6, rank=rank, world_size=2)
        # spawn: forking a process that has used polars' thread pool can deadlock the child (polars' advice)
        loader = torch.utils.data.DataLoader(plain, batch_size=None, num_workers=2, multiprocessing_context="spawn")
        seen += [(r["type"], int(r["id"])) for r in loader]
    assert sorted(seen) == everything
    with pytest.raises(ValueError, match="rank"):
        TorchRecordDataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter", rank=2, world_size=2)


@pytest.mark.parametrize("variant", ["meter-multimodal", "pixel"])
def test_arrow_tables_hold_the_files_records(eth_ucy_store: Path, shared_root: Path, variant: str) -> None:
    """The Arrow path (tables cross a DataLoader as buffers): the Arrow-backed HF dataset iterated
    plainly, as tables, by rank, shuffled and tokenized; and TorchRecordDataset(tables=True) through 2 spawned workers —
    all hold the golden file's records, typed as the parquet export types them."""
    import pyarrow as pa

    from trajprep.corpus.parquet import record_schema

    path = shared_root / "golden" / "eth-test" / f"eth-test-8-12-{variant}.json"
    golden = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]
    schema = record_schema("pixel" if variant.startswith("pixel") else "meter")
    ds = hf_iterable_dataset(eth_ucy_store, "leave-one-out", "eth", "test", variant, n_shards=4, arrow=True)
    assert ds.n_shards == 4 and list(ds) == golden
    tables = list(ds.with_format("arrow").iter(batch_size=100))
    assert all(t.num_rows <= 100 for t in tables) and pa.concat_tables(tables).to_pylist() == golden
    by_rank = [[key(r) for r in split_dataset_by_node(ds, rank=r, world_size=2)] for r in range(2)]
    assert not set(by_rank[0]) & set(by_rank[1]) and sorted(by_rank[0] + by_rank[1]) == sorted(key(r) for r in golden)
    shuffled = ds.shuffle(seed=3, buffer_size=64)
    assert [key(r) for r in shuffled] != [key(r) for r in golden] and sorted(key(r) for r in shuffled) == sorted(key(r) for r in golden)

    tokenizer = ByT5Tokenizer()

    def tokenize(batch: dict[str, list]) -> dict[str, list]:
        return {"input_ids": tokenizer(batch["observation"])["input_ids"], "labels": tokenizer(text_target=batch["forecast"])["input_ids"]}

    tokenized = list(ds.map(tokenize, batched=True, remove_columns=list(golden[0])))
    assert tokenized == [{"input_ids": tokenizer(r["observation"])["input_ids"], "labels": tokenizer(text_target=r["forecast"])["input_ids"]} for r in golden]

    plain = TorchRecordDataset(eth_ucy_store, "leave-one-out", "eth", "test", variant, n_shards=5, tables=True)
    loader = torch.utils.data.DataLoader(plain, batch_size=None, num_workers=2, multiprocessing_context="spawn")
    received = list(loader)
    assert all(isinstance(t, pa.Table) and t.schema == schema for t in received)
    assert sorted((row for t in received for row in t.to_pylist()), key=key) == sorted(golden, key=key)


def test_set_epoch_chooses_the_drawn_augmentations(train_mini_store: Path) -> None:
    """augment="sample" (golden/train-mini: 45 targets): ``set_epoch(e)`` draws epoch e's augmentations —
    exactly the records of the dataset built with ``epoch=e`` — on the dataset itself, on ``.map``,
    ``.shuffle`` and ``split_dataset_by_node`` datasets made from it, on the Arrow-backed one (plain
    and as tables), and through 2 spawned DataLoader workers; ``epoch=k`` adds k; an epoch resumes
    from a ``state_dict()`` taken mid-way. (The Trainer and
    persistent workers: tests/test_trainer.py, on datasets 4.0 and 5.x.)"""
    part = SplitPart("eth-ucy", "biwi_hotel", "train")

    def make(**options: object) -> datasets.IterableDataset:
        return hf_iterable_dataset(train_mini_store, "custom", "hotel", "train", "meter-multimodal", n_shards=4, augment="sample", parts=(part,), **options)

    def keys(records) -> list[tuple[str, int]]:  # noqa: ANN001 - any iterable of records
        return sorted((r["type"], int(r["id"])) for r in records)

    drawn = {e: keys(make(epoch=e)) for e in (0, 1, 2)}
    forecast = {e: [i for kind, i in drawn[e] if kind == "forecast"] for e in drawn}
    assert [i // 200 for i in forecast[0]] == list(range(45)) and forecast[0] != forecast[1] != forecast[2]
    assert [k for k in drawn[0] if k[0] != "forecast"] == [k for k in drawn[1] if k[0] != "forecast"]

    ds = make()
    assert keys(ds) == drawn[0]
    ds.set_epoch(1)
    assert keys(ds) == drawn[1]
    mapped = make().map(lambda r: {"chars": len(r["forecast"])})
    mapped.set_epoch(2)
    assert keys(mapped) == drawn[2]
    shuffled = make().shuffle(seed=3, buffer_size=32)
    order = [(r["type"], r["id"]) for r in shuffled]
    shuffled.set_epoch(1)
    assert keys(shuffled) == drawn[1] and [(r["type"], r["id"]) for r in shuffled] != order
    ranks = [split_dataset_by_node(make(), rank=r, world_size=2) for r in range(2)]
    for rank in ranks:
        rank.set_epoch(2)
    halves = [keys(rank) for rank in ranks]
    assert not set(halves[0]) & set(halves[1]) and sorted(halves[0] + halves[1]) == drawn[2]
    arrow = make(arrow=True)
    arrow.set_epoch(1)
    assert keys(arrow) == drawn[1]
    tables = arrow.with_format("arrow")  # a new dataset, at epoch 0 as datasets makes every one
    tables.set_epoch(1)
    assert keys(row for t in tables.iter(batch_size=50) for row in t.to_pylist()) == drawn[1]
    later = make(epoch=1)
    later.set_epoch(1)
    assert keys(later) == drawn[2]
    for arrow_backed in (False, True):  # resumable: state_dict() mid-epoch, load_state_dict() on a new dataset
        first = make(arrow=arrow_backed)
        first.set_epoch(1)
        records = iter(first)
        head = [next(records) for _ in range(70)]
        resumed = make(arrow=arrow_backed)
        resumed.set_epoch(1)
        resumed.load_state_dict(first.state_dict())
        assert keys(head + list(resumed)) == drawn[1] and len(head) + len(list(resumed)) == len(drawn[1])

    workers = make().shuffle(seed=0, buffer_size=16)
    workers.set_epoch(1)
    loader = torch.utils.data.DataLoader(workers, batch_size=None, num_workers=2, multiprocessing_context="spawn")
    assert keys(loader) == drawn[1]


# --------------------------------------------------------------------------- the chat forms (trajprep.corpus.chat)

CHAT_TEMPLATE = "{% for m in messages %}<{{ m['role'] }}>{{ m['content'] }}\n{% endfor %}"


@pytest.fixture(scope="module")
def chat_files(eth_ucy_store: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """eth test meter-multimodal exported in both chat forms (the files a trainer would read)."""
    from trajprep.corpus.chat import CHAT_FORMATS
    from trajprep.corpus.export import ExportOptions, export_corpus, split_phases
    from trajprep.corpus.variants import Variant
    from trajprep.store import TrackStore

    store = TrackStore.open(eth_ucy_store)
    out = tmp_path_factory.mktemp("chat-files")
    for form in CHAT_FORMATS:
        system = "Forecast." if form == "prompt-completion" else None
        options = ExportOptions(variants=(Variant.parse("meter-multimodal"),), format=form, system_prompt=system, trainer_config=False)
        export_corpus(store, out, split_phases(store, "leave-one-out", ["eth"], ["test"]), options)
    return {form: out / f"eth-test-8-12-meter-multimodal.{form}.json" for form in CHAT_FORMATS}


def chat_of(form: str) -> "ChatForm":
    from trajprep.corpus.chat import ChatForm

    return ChatForm(form, system_prompt="Forecast." if form == "prompt-completion" else None)


@pytest.mark.parametrize("form", ["messages", "prompt-completion"])
def test_chat_datasets_yield_the_exported_chat_file(eth_ucy_store: Path, chat_files: dict[str, Path], tmp_path: Path, form: str) -> None:
    """hf_iterable_dataset (plain and Arrow-backed) and TorchRecordDataset (rank 1 of 2's records, through 2
    spawned DataLoader workers for messages; tables) in a chat form: the exported chat file's records, as
    ``load_dataset("json")`` reads them; the turn columns are declared before the first record; a chat
    template renders the stream's conversations as it renders the file's."""
    import pyarrow as pa

    from trajprep.corpus.chat import user_content
    from trajprep.corpus.parquet import record_schema
    from trajprep.corpus.shards import shard_bounds

    chat = chat_of(form)
    records = [json.loads(line) for line in chat_files[form].read_text(encoding="utf-8").splitlines()]
    from_file = datasets.load_dataset("json", data_files=str(chat_files[form]), split="train", cache_dir=str(tmp_path))
    assert from_file.to_list() == records
    turns = ["messages"] if form == "messages" else ["prompt", "completion"]
    for arrow in (False, True):
        ds = hf_iterable_dataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=2, chat=chat, arrow=arrow)
        assert list(ds.features)[-len(turns):] == turns and "observation" not in ds.features
        assert list(ds) == records

    tokenizer = ByT5Tokenizer()
    tokenizer.chat_template = CHAT_TEMPLATE

    def render(batch: dict[str, list]) -> dict[str, list]:
        conversations = batch["messages"] if form == "messages" else [p + c for p, c in zip(batch["prompt"], batch["completion"])]
        texts = [tokenizer.apply_chat_template(c, tokenize=False) for c in conversations]
        return {"text": texts, "input_ids": tokenizer(texts)["input_ids"]}

    plain = hf_iterable_dataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=2, chat=chat)
    streamed = list(plain.map(render, batched=True, remove_columns=list(records[0])))
    assert streamed == from_file.map(render, batched=True, remove_columns=list(records[0])).to_list()
    first = "<system>Forecast.\n<user>" if form == "prompt-completion" else "<user>"
    assert streamed[0]["text"] == first + user_content(records[0]) + "\n<assistant>" + records[0][turns[-1]][-1]["content"] + "\n"

    # the form reaches DataLoader workers (spawned: one phase load each; once, the messages form)
    workers = 2 if form == "messages" else 0
    loader = torch.utils.data.DataLoader(
        TorchRecordDataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=4, rank=1, world_size=2, chat=chat),
        batch_size=None, num_workers=workers, multiprocessing_context="spawn" if workers else None,
    )
    mine = [r for i in (1, 3) for r in records[slice(*shard_bounds(len(records), i, 4))]]  # rank 1 of 2: shards 1 and 3
    assert sorted((r for r in loader), key=key) == sorted(mine, key=key)
    tables = list(TorchRecordDataset(eth_ucy_store, "leave-one-out", "eth", "test", "meter-multimodal", n_shards=2, chat=chat, tables=True))
    assert all(t.schema == record_schema("meter", chat) for t in tables) and pa.concat_tables(tables).to_pylist() == records


def test_chat_set_epoch_draws_the_json_datasets_augmentations(train_mini_store: Path) -> None:
    """augment="sample" in messages form (golden/train-mini): epoch e's records are the JSON dataset's
    of epoch e (same types and ids, assistant = forecast), through ``set_epoch`` on the dataset and
    on an Arrow-backed one."""
    from trajprep.corpus.chat import ChatForm

    part = SplitPart("eth-ucy", "biwi_hotel", "train")
    chat = ChatForm("messages")

    def make(**options: object) -> datasets.IterableDataset:
        return hf_iterable_dataset(train_mini_store, "custom", "hotel", "train", "meter-multimodal", n_shards=3, augment="sample", parts=(part,), **options)

    for epoch in (1, 2):  # (sorted: datasets 5.x reorders the shards at every epoch but 0)
        paper = sorted((key(r), r["forecast"]) for r in make(epoch=epoch))
        for arrow in (False, True):
            ds = make(chat=chat, arrow=arrow)
            ds.set_epoch(epoch)
            assert sorted((key(r), r["messages"][-1]["content"]) for r in ds) == paper, (epoch, arrow)
