"""Captions in the user's words: ``trajprep caption --text`` and the spec's ``caption`` keys.

A scene without an image (Edinburgh, HERMES, Wildtrack, PETS, a spec without ``image``) cannot be
captioned by a model, yet every context variant of the corpus needs only the caption's text. A user
caption is recorded in ``STORE/captions.parquet`` like a published one, with captioner and source
``user`` and, in the ``model`` column, where it came from (:data:`~trajprep.captioning.table.FROM_TEXT`
or :data:`~trajprep.captioning.table.FROM_SPEC`). A scene with an image records the image's sha256, so
the caption follows the image as every caption does (a changed image makes it stale).

>>> check_text("  people cross a hall.  ", "--text")
'people cross a hall.'
>>> check_text("two\\nlines", "--text")
Traceback (most recent call last):
...
trajprep.captioning.errors.CaptionError: --text: a caption is one line of text (it has a line break or another control character)
"""

from __future__ import annotations

import os
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import polars as pl

from trajprep.captioning.errors import CaptionError
from trajprep.captioning.images import StoreImages
from trajprep.captioning.table import (
    CAPTIONS_FILE, FROM_SPEC, FROM_TEXT, STORE_CAPTIONS_SCHEMA, USER, merge_user_captions, read_store_captions, write_user_captions,
)
from trajprep.errors import StoreError
from trajprep.integrity import DamagedFileError
from trajprep.store import Scene, TrackStore

if TYPE_CHECKING:
    from trajprep.outputs import OutputDir

# A caption goes into every context prompt of its scene: the paper's are one sentence of ~60 characters.
MAX_CAPTION_CHARS = 1000


def check_text(text: str, where: str) -> str:
    """``text`` as a caption (stripped): not empty, one line, at most :data:`MAX_CAPTION_CHARS`;
    else a :class:`CaptionError` naming ``where`` (the option, or the spec file and key)."""
    if not isinstance(text, str) or not text.strip():
        raise CaptionError(f"{where}: an empty caption")
    text = text.strip()
    if any(unicodedata.category(c) in ("Cc", "Zl", "Zp") for c in text):
        raise CaptionError(f"{where}: a caption is one line of text (it has a line break or another control character)")
    if len(text) > MAX_CAPTION_CHARS:
        raise CaptionError(f"{where}: a caption of {len(text):,} characters (at most {MAX_CAPTION_CHARS:,})")
    return text


def user_rows(store: TrackStore, scenes: Sequence[Scene], texts: Sequence[str], origin: str) -> pl.DataFrame:
    """The ``captions.parquet`` rows of user captions ``texts`` (one per scene). ``created_at`` is left
    empty: the same text gives the same bytes, run after run."""
    images = StoreImages(store)
    rows = []
    for scene, text in zip(scenes, texts):
        rows.append({
            "dataset": scene.dataset, "scene": scene.scene, "subset": scene.subset, "image_group": scene.image_group,
            "image_path": "" if scene.image_path is None else images.relative(scene.image_path),
            "image_sha256": images.sha256(scene), "caption": text, "captioner": USER, "source": USER, "model": origin,
            "revision": "", "prompt": "", "settings": "{}", "dtype": "", "weights": "", "model_commit": "", "created_at": None,
        })
    return pl.DataFrame(rows, schema=STORE_CAPTIONS_SCHEMA)


@dataclass
class TextRun:
    """What :func:`caption_text` entered: the scenes by dataset, and the file."""

    store_file: Path
    scenes: dict[str, list[str]] = field(default_factory=dict)   # dataset -> dataset/scene/subset


def select_scenes(store: TrackStore, datasets: Sequence[str], scenes: Sequence[str] = (), image_groups: Sequence[str] = ()) -> list[Scene]:
    """The scenes of ``datasets`` named by ``scenes`` (scene names, every subset) or ``image_groups``
    (default: all of them); a name that matches nothing is a :class:`~trajprep.errors.StoreError`
    listing what the datasets have."""
    unknown = [d for d in datasets if d not in store.datasets]
    if unknown:
        raise StoreError(f"{store.root}: datasets not in the store: {', '.join(unknown)} (have: {', '.join(store.datasets)})")
    every = [s for d in datasets for s in store.scenes(d)]
    if not scenes and not image_groups:
        return every
    for name in scenes:
        if not any(s.scene == name for s in every):
            have = ", ".join(dict.fromkeys(s.scene for s in every))
            raise StoreError(f"{store.root}: no scene {name!r} in {', '.join(datasets)} (scenes: {have})")
    for group in image_groups:
        if not any(s.image_group == group for s in every):
            have = ", ".join(dict.fromkeys(s.image_group for s in every if s.image_group)) or "none: its scenes have no image group; use --scene"
            raise StoreError(f"{store.root}: no image group {group!r} in {', '.join(datasets)} (image groups: {have})")
    return [s for s in every if s.scene in scenes or s.image_group in image_groups]


def caption_text(
    store: str | os.PathLike[str] | TrackStore,
    text: str,
    datasets: Sequence[str],
    *,
    scenes: Sequence[str] = (),
    image_groups: Sequence[str] = (),
) -> TextRun:
    """Record ``text`` as the caption of the chosen scenes (:func:`select_scenes`) in
    ``STORE/captions.parquet`` (source ``user``), replacing their earlier captions and nothing else.
    A scene whose caption the spec gives is refused: the spec is changed, and ingested again."""
    track_store = store if isinstance(store, TrackStore) else TrackStore.open(store)
    text = check_text(text, "--text")
    if not datasets:
        raise CaptionError("--text needs --dataset: the dataset whose scenes it captions")
    chosen = select_scenes(track_store, datasets, scenes, image_groups)
    table = read_store_captions(track_store.root, track_store.manifest)
    if table is not None:
        spec_given = table.filter((pl.col("source") == USER) & (pl.col("model") == FROM_SPEC))
        given = {(r["dataset"], r["scene"], r["subset"]) for r in spec_given.iter_rows(named=True)}
        clash = [f"{s.dataset}/{s.scene}/{s.subset}" for s in chosen if (s.dataset, s.scene, s.subset) in given]
        if clash:
            spec = track_store.manifest["datasets"].get(chosen[0].dataset, {}).get("options", {}).get("spec", {})
            raise CaptionError(
                f"{clash[0]}: its caption is given by the spec {spec.get('path', '')} (key caption / [captions]); "
                "change it there and ingest again"
            )
    path = write_user_captions(track_store.root, user_rows(track_store, chosen, [text] * len(chosen), FROM_TEXT))
    run = TextRun(path)
    for s in chosen:
        run.scenes.setdefault(s.dataset, []).append(f"{s.dataset}/{s.scene}/{s.subset}")
    return run


def enter_spec_captions(store_out: "OutputDir", datasets: Sequence[str]) -> int:
    """Enter the captions the specs of ``datasets`` give (scene metadata ``caption``, written by the
    spec reader) in ``captions.parquet`` of the store being written (``ingest``, lock held): each
    replaces its scene's caption, and the spec captions an earlier ingest entered for the dataset
    go. Returns how many datasets' captions it wrote; a dataset that is not a spec's is left alone."""
    track_store = TrackStore.open(store_out.root)
    entered = 0
    for name in datasets:
        if "spec" not in track_store.manifest["datasets"].get(name, {}).get("options", {}):
            continue
        scenes = [s for s in track_store.scenes(name) if isinstance(s.metadata.get("caption"), dict)]
        try:
            table = read_store_captions(track_store.root)
        except DamagedFileError:
            if not scenes:
                continue  # nothing to enter: a damaged table is `trajprep caption`'s to repair, not ingest's
            raise
        had = table is not None and table.filter(
            (pl.col("dataset") == name) & (pl.col("source") == USER) & (pl.col("model") == FROM_SPEC)).height > 0
        if not scenes and not had:
            continue
        texts = [check_text(s.metadata["caption"]["text"], f"{s.metadata['caption']['key']} of {name}") for s in scenes]
        merge_user_captions(store_out, user_rows(track_store, scenes, texts, FROM_SPEC), spec_dataset=name)
        entered += 1
    return entered


__all__ = ["CAPTIONS_FILE", "MAX_CAPTION_CHARS", "TextRun", "caption_text", "check_text", "enter_spec_captions", "select_scenes", "user_rows"]
