"""The README's chain through the real CLI: ingest -> caption -> export, captions taken from the store."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl


def test_captions_from_the_store_reach_the_prompts(tmp_path: Path, data_root: Path, shared_root: Path, cli) -> None:
    """Default captions (the paper's, from the seeded cache, no weights) give the golden file byte for
    byte; switching the store to chatgpt4 captions changes exactly the caption in every prompt."""
    store, cache = tmp_path / "store", tmp_path / "cache.parquet"
    cli("ingest", "--data", data_root, "--out", store, "eth-ucy")
    cli("caption", "--store", store, "--datasets", "eth-ucy", "--cache", cache)
    captions = pl.read_parquet(store / "captions.parquet")
    eth = captions.filter(pl.col("scene") == "biwi_eth")["caption"].unique().to_list()
    assert eth == [(data_root / "eth-ucy/image/seq_eth_caption.txt").read_text()]

    paper = tmp_path / "paper"
    cli("export", "--store", store, "--out", paper, "--split", "leave-one-out", "--folds", "eth",
        "--phases", "test", "--variants", "meter", "--no-progress")
    golden = shared_root / "golden/eth-test/eth-test-8-12-meter.json"
    assert (paper / "eth-test-8-12-meter.json").read_bytes() == golden.read_bytes()

    cli("caption", "--store", store, "--datasets", "eth-ucy", "--source", "chatgpt4", "--cache", cache)
    alt_text = pl.read_parquet(store / "captions.parquet").filter(pl.col("scene") == "biwi_eth")["caption"][0]
    other = tmp_path / "chatgpt4"
    cli("export", "--store", store, "--out", other, "--split", "leave-one-out", "--folds", "eth",
        "--phases", "test", "--variants", "meter", "--no-progress")
    old_lines = golden.read_text().splitlines()
    new_lines = (other / "eth-test-8-12-meter.json").read_text().splitlines()
    assert len(new_lines) == len(old_lines) == 181
    for old, new in zip(old_lines, new_lines):
        o, n = json.loads(old), json.loads(new)
        assert n["observation"] == o["observation"].replace(eth[0], alt_text)
        assert alt_text in n["observation"] and n["forecast"] == o["forecast"]
