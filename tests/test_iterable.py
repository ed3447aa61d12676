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
