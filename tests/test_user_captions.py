"""Captions in the user's words (issue #31 part 3): `trajprep caption --text` for a built-in dataset
without a scene image, a spec's `caption` / `[captions]`, and the meter context variants they make
possible; pixel variants still need an image and a mapping."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import polars as pl
import pytest

from trajprep.captioning.user import caption_text
from trajprep.errors import TrajprepError
from trajprep.ingest import ingest
from trajprep.store import TrackStore

EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "examples"
CAPTION = "an aerial view of a paved square with people walking."
METER = ["meter-multimodal", "meter", "meter-multimodal-nocontext", "meter-nocontext"]


def records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def test_caption_text_gives_a_dataset_without_image_its_meter_context_variants(data_root: Path, tmp_path: Path, cli) -> None:
    """Wildtrack has no scene image: the meter context variants are refused (the error names the fix),
    `caption --text` records the text in captions.parquet (source user), a model run keeps it (the
    same bytes), every meter variant then exports with that caption in exactly the
    prompts the paper captions, and a pixel variant is still refused, saying it needs an image and a mapping."""
    store, out = tmp_path / "store", tmp_path / "corpus"
    ingest(data_root, store, ("wildtrack",))
    export = ("export", "--store", store, "--split", "wildtrack-time", "--phases", "test", "--out", out)
    refused = cli(*export, "--variants", "meter", check=False)
    assert refused.returncode == 2 and "variant meter needs a caption of the scene: dataset wildtrack gives no scene image" in refused.stderr
    assert f"trajprep caption --store {store} --text '...' --dataset wildtrack" in refused.stderr and not out.exists()

    proc = cli("caption", "--store", store, "--text", f"  {CAPTION} ", "--dataset", "wildtrack")
    assert "wildtrack: 1 scenes captioned with your text (source user): wildtrack/wildtrack/all" in proc.stdout
    first = (store / "captions.parquet").read_bytes()
    model_run = cli("caption", "--store", store, "--datasets", "wildtrack", env={"TRAJPREP_CACHE": str(tmp_path / "cache")})
    assert "1 keep a user caption" in model_run.stdout
    row = pl.read_parquet(store / "captions.parquet").row(0, named=True)
    assert (row["caption"], row["captioner"], row["source"], row["model"], row["image_sha256"]) == (CAPTION, "user", "user", "--text", None)
    assert (store / "captions.parquet").read_bytes() == first  # the model run wrote the same bytes: no timestamp in a user row

    cli(*export)  # no --variants: every variant the data allows
    written = sorted(p.name for p in out.glob("wildtrack-*.json"))
    assert written == sorted(f"wildtrack-test-8-12-{v}.json" for v in METER)
    for variant in METER:
        recs = records(out / f"wildtrack-test-8-12-{variant}.json")
        captioned = [r for r in recs if r["type"] != "forecast" or not variant.endswith("nocontext")]
        assert captioned or variant == "meter-nocontext"
        assert all(CAPTION in r["observation"] for r in captioned)
        assert all(r["observation"].endswith(f"{CAPTION} answer:") for r in captioned if r["type"] == "forecast")
        assert not any(CAPTION in r["observation"] for r in recs if r not in captioned)
    pixel = cli(*export, "--variants", "pixel-nocontext", check=False)
    assert pixel.returncode == 2 and "variant pixel-nocontext needs pixel coordinates" in pixel.stderr
    assert "needs a scene image and a mapping (a caption alone does not make pixels)" in pixel.stderr


def test_caption_text_chooses_scenes_and_refuses_bad_input(data_root: Path, tmp_path: Path, cli) -> None:
    """--scene and --image-group name what the dataset has (else the error lists it), a caption is one
    non-empty line, and the selection options need --text; nothing is written on a refusal."""
    store = tmp_path / "store"
    ingest(data_root, store, ("wildtrack",))
    cases = [
        ({"datasets": ["wildtrack"], "scenes": ["nope"]}, "no scene 'nope' in wildtrack (scenes: wildtrack)"),
        ({"datasets": ["wildtrack"], "image_groups": ["g"]}, "no image group 'g' in wildtrack (image groups: none"),
        ({"datasets": ["nowhere"]}, "datasets not in the store: nowhere"),
        ({"datasets": []}, "--text needs --dataset"),
        ({"datasets": ["wildtrack"], "text": "two\nlines"}, "--text: a caption is one line of text"),
        ({"datasets": ["wildtrack"], "text": "   "}, "--text: an empty caption"),
    ]
    for case, message in cases:
        text = case.pop("text", "x")
        with pytest.raises(TrajprepError, match=re.escape(message)):
            caption_text(store, text, case.pop("datasets"), **case)
    assert not (store / "captions.parquet").exists()
    proc = cli("caption", "--store", store, "--scene", "wildtrack", check=False)
    assert proc.returncode == 2 and "--scene and --image-group choose the scenes of a --text caption" in proc.stderr
    proc = cli("caption", "--store", store, "--text", "x", "--dataset", "wildtrack", "--model", "m", check=False)
    assert proc.returncode == 2 and "--text records your own caption; --model choose how a model captions images" in proc.stderr
    cli("caption", "--store", store, "--text", "a square.", "--dataset", "wildtrack", "--scene", "wildtrack")
    assert pl.read_parquet(store / "captions.parquet")["caption"].to_list() == ["a square."]


def _two_scene_spec(tmp_path: Path, captions: str) -> Path:
    """walk.csv twice (scenes a_walk and b_walk; b_walk in image group hall, without an image) and the
    example spec with ``captions`` appended."""
    data = tmp_path / "data"
    data.mkdir(parents=True, exist_ok=True)
    for name in ("a_walk.csv", "b_walk.csv"):
        shutil.copy(EXAMPLES / "walk.csv", data / name)
    spec = (EXAMPLES / "walk.toml").read_text().replace('glob = "walk.csv"', 'glob = "*_walk.csv"')
    (data / "walk.toml").write_text(spec + "\n[scenes.b_walk]\nimage_group = \"hall\"\n" + captions)
    return data


def test_spec_captions_per_scene_and_per_image_group(tmp_path: Path, cli) -> None:
    """A spec's `[scenes.NAME] caption` and `[captions] GROUP` are entered in captions.parquet at
    ingest (source user, model spec), reach the meter context variants, are replaced by a re-ingest of
    a changed spec (and removed with it), and `caption --text` on such a scene is refused (the spec gives it)."""
    data = _two_scene_spec(tmp_path, '[scenes.a_walk]\ncaption = "a quiet corridor."\n\n[captions]\nhall = "a hall with a glass roof."\n')
    store, out = tmp_path / "store", tmp_path / "corpus"
    cli("ingest", "--spec", data / "walk.toml", "--data", data, "--out", store)
    table = pl.read_parquet(store / "captions.parquet").sort("scene")
    assert table.select("scene", "caption", "source", "model").rows() == [
        ("a_walk", "a quiet corridor.", "user", "spec"), ("b_walk", "a hall with a glass roof.", "user", "spec")]
    cli("export", "--store", store, "--split", "walk-time", "--phases", "test", "--variants", "meter", "--out", out)
    by_scene = {r["scene"]: r["observation"] for r in records(out / "walk-test-8-12-meter.json")}
    assert by_scene["a_walk"].endswith("a quiet corridor. answer:") and by_scene["b_walk"].endswith("a hall with a glass roof. answer:")
    refused = cli("caption", "--store", store, "--text", "x", "--dataset", "walk", "--scene", "a_walk", check=False)
    assert refused.returncode == 2 and "its caption is given by the spec" in refused.stderr and "change it there and ingest again" in refused.stderr

    (data / "walk.toml").write_text((data / "walk.toml").read_text().replace('caption = "a quiet corridor."\n', ""))
    cli("ingest", "--spec", data / "walk.toml", "--data", data, "--out", store)
    assert pl.read_parquet(store / "captions.parquet")["scene"].to_list() == ["b_walk"]  # a_walk's spec caption went with it
    proc = cli("export", "--store", store, "--split", "walk-time", "--phases", "test", "--variants", "meter", "--out", tmp_path / "c2", check=False)
    assert proc.returncode == 2 and "variant meter needs a caption of the scene: the spec" in proc.stderr and "(key caption / [captions])" in proc.stderr


def test_spec_caption_errors_name_the_key(tmp_path: Path, cli) -> None:
    """A `[captions]` entry naming no image group or scene, and a caption of two lines, are refused
    before the store is written, naming the spec file and the key."""
    for captions, key, problem in (
        ('[captions]\nlobby = "a lobby."\n', "captions.lobby", "no scene has the image group (or, without one, the name) 'lobby' (have: a_walk, hall)"),
        ('[captions]\nhall = "two\\nlines"\n', "captions.hall", "a caption is one line of text"),
        ('caption = ""\n', "scenes.b_walk.caption", "must be a non-empty string"),
    ):
        data = _two_scene_spec(tmp_path / key, captions)
        proc = cli("ingest", "--spec", data / "walk.toml", "--data", data, "--out", tmp_path / key / "store", check=False)
        assert proc.returncode == 2 and f"walk.toml: {key}: {problem}" in proc.stderr, proc.stderr
        assert not (tmp_path / key / "store").exists()


def test_text_caption_of_a_scene_with_an_image_follows_it_and_outlives_a_model_run(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """On a dataset with images (ETH/UCY), `--text --scene biwi_eth` records that image's sha256;
    the default caption run (the paper's texts, no weights) captions the other scenes and keeps the
    user's, which is then what the exporter's loader serves for that scene only."""
    from trajprep.captioning import load_captions

    store = tmp_path / "store"
    shutil.copytree(eth_ucy_store, store)
    cli("caption", "--store", store, "--text", "my own words.", "--dataset", "eth-ucy", "--scene", "biwi_eth")
    proc = cli("caption", "--store", store, env={"TRAJPREP_CACHE": str(tmp_path / "cache")})
    assert "3 keep a user caption" in proc.stdout  # biwi_eth's three subsets (all, and its train/val cuts)
    table = pl.read_parquet(store / "captions.parquet")
    user = table.filter(pl.col("source") == "user")
    assert set(user.select("scene", "model").rows()) == {("biwi_eth", "--text")} and user.height == 3
    image = TrackStore.open(store).data_root / user["image_path"][0]
    assert set(user["image_sha256"]) == {hashlib.sha256(image.read_bytes()).hexdigest()}  # the image it was given for
    captions = load_captions(store)
    assert captions[("eth-ucy", "biwi_eth", "all")] == "my own words."
    hotel = table.filter(pl.col("scene") == "biwi_hotel").row(0, named=True)
    assert hotel["source"] == "paper" and captions[("eth-ucy", "biwi_hotel", "all")] == hotel["caption"] != "my own words."
    assert set(table.filter(pl.col("scene") != "biwi_eth")["source"]) == {"paper"}
