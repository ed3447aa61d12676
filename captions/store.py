"""``STORE/captions.parquet`` (one caption per scene) and the functions the exporter reads captions with.

Captions come from ``STORE/captions.parquet`` for every dataset it has rows for; a dataset without rows
there falls back to the caption files beside its scene images (``<prefix>caption.txt``, see
:func:`captions.published.caption_file`), read exactly as the paper read them. A scene without a caption
raises :class:`~captions.errors.MissingCaptionError`: never an empty string.

>>> load_captions("store")[("eth-ucy", "biwi_eth", "all")]                 # doctest: +SKIP
'a view of people walking on the snow covered ground.'
>>> caption_for("store", "eth-ucy", "crowds_zara03", "train")               # doctest: +SKIP
'a group of people standing on the sidewalk next to a building.'
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import polars as pl

from captions.errors import CaptionError, MissingCaptionError
from captions.published import COMPUTABLE, caption_file, check_source, read_caption_file
from trajprep.paths import atomic_path
from trajprep.store import Scene, TrackStore

CAPTIONS_FILE = "captions.parquet"
SceneKey = tuple[str, str, str]  # (dataset, scene, subset)

STORE_CAPTIONS_SCHEMA: dict[str, pl.DataType] = {
    "dataset": pl.Utf8,
    "scene": pl.Utf8,
    "subset": pl.Utf8,
    "image_group": pl.Utf8,     # scenes of one group share an image (and so a caption)
    "image_path": pl.Utf8,      # relative to the store's data root
    "image_sha256": pl.Utf8,
    "caption": pl.Utf8,
    "captioner": pl.Utf8,       # the --source it was asked for: blip2, chatgpt4, minigpt2, minigpt4
    "source": pl.Utf8,          # paper (published text) | computed
    "model": pl.Utf8,
    "revision": pl.Utf8,
    "prompt": pl.Utf8,
    "settings": pl.Utf8,        # JSON of the explicit generation settings
    "model_commit": pl.Utf8,
    "created_at": pl.Datetime("us", "UTC"),
}

_MAX_LISTED = 8


def _open(store: str | os.PathLike[str] | TrackStore) -> TrackStore:
    return store if isinstance(store, TrackStore) else TrackStore.open(store)


def read_store_captions(store_root: Path) -> pl.DataFrame | None:
    """``STORE/captions.parquet``, or ``None`` when it does not exist."""
    path = Path(store_root) / CAPTIONS_FILE
    if not path.is_file():
        return None
    try:
        table = pl.read_parquet(path)
    except Exception as exc:  # polars raises several exception types for a damaged file
        raise CaptionError(f"{path}: unreadable ({exc}); re-run `trajprep caption --store {store_root}`") from exc
    missing = set(STORE_CAPTIONS_SCHEMA) - set(table.columns)
    if missing:
        raise CaptionError(f"{path}: not a captions table (missing columns {sorted(missing)})")
    return table


def write_store_captions(store_root: Path, rows: pl.DataFrame, replaced_datasets: Iterable[str]) -> Path:
    """Replace the rows of ``replaced_datasets`` in ``STORE/captions.parquet`` by ``rows``, atomically."""
    path = Path(store_root) / CAPTIONS_FILE
    replaced = set(replaced_datasets)
    if rows.filter(pl.col("caption").str.strip_chars() == "").height:
        raise CaptionError(f"{path}: refusing to write an empty caption")  # the pipeline never makes one
    old = read_store_captions(store_root)
    parts = [rows.select(list(STORE_CAPTIONS_SCHEMA)).cast(STORE_CAPTIONS_SCHEMA)]
    if old is not None:
        parts.insert(0, old.filter(~pl.col("dataset").is_in(sorted(replaced))).select(list(STORE_CAPTIONS_SCHEMA)).cast(STORE_CAPTIONS_SCHEMA))
    table = pl.concat(parts).sort("dataset", "scene", "subset")
    with atomic_path(path) as tmp:
        table.write_parquet(tmp, compression="zstd")
    return path


def caption_table(
    store: str | os.PathLike[str] | TrackStore,
    datasets: Iterable[str] | None = None,
    *,
    source: str | None = None,
) -> pl.DataFrame:
    """One row per scene of ``datasets`` (default: all in the store): dataset, scene, subset, caption, origin.

    ``origin`` is ``captions.parquet`` or the caption file a fallback caption was read from. ``source``
    (``blip2``, ``chatgpt4``, ...) requires that captioner; ``None`` accepts whatever ``captions.parquet``
    holds (and ``blip2`` files for the fallback). Raises :class:`MissingCaptionError` naming every scene
    without a caption.
    """
    if source is not None:
        check_source(source)
    track_store = _open(store)
    names = list(datasets) if datasets is not None else track_store.datasets
    unknown = [d for d in names if d not in track_store.datasets]
    if unknown:
        raise MissingCaptionError(f"{track_store.root}: datasets not in the store: {', '.join(unknown)} (have: {', '.join(track_store.datasets)})")
    scenes = [scene for dataset in names for scene in track_store.scenes(dataset)]
    return _collect(track_store, scenes, source)


def _collect(track_store: TrackStore, scenes: list[Scene], source: str | None) -> pl.DataFrame:
    stored = read_store_captions(track_store.root)
    stored_by_key: dict[SceneKey, dict] = {}
    if stored is not None:
        stored_by_key = {(r["dataset"], r["scene"], r["subset"]): r for r in stored.iter_rows(named=True)}
    stored_datasets = {k[0] for k in stored_by_key}
    out: list[dict[str, str]] = []
    missing: list[str] = []
    for scene in scenes:
        key = (scene.dataset, scene.scene, scene.subset)
        name = "/".join(key)
        if scene.dataset in stored_datasets:
            row = stored_by_key.get(key)
            if row is None:
                no_image = "; the scene has no image" if scene.image_path is None else ""
                missing.append(f"{name} (not in {CAPTIONS_FILE}{no_image})")
            elif source is not None and row["captioner"] != source:
                missing.append(f"{name} ({CAPTIONS_FILE} holds a {row['captioner']} caption, not {source})")
            else:
                out.append({"dataset": key[0], "scene": key[1], "subset": key[2], "caption": row["caption"], "origin": CAPTIONS_FILE})
            continue
        text, problem, origin = _fallback(scene, source or COMPUTABLE)
        if text is None:
            missing.append(f"{name} ({problem})")
        else:
            out.append({"dataset": key[0], "scene": key[1], "subset": key[2], "caption": text, "origin": origin})
    if missing:
        listed = "; ".join(missing[:_MAX_LISTED]) + (f"; ... {len(missing) - _MAX_LISTED} more" if len(missing) > _MAX_LISTED else "")
        raise MissingCaptionError(
            f"{track_store.root}: {len(missing)} scene(s) without a caption: {listed}. "
            f"Run `trajprep caption --store {track_store.root}` to caption them."
        )
    return pl.DataFrame(out, schema={"dataset": pl.Utf8, "scene": pl.Utf8, "subset": pl.Utf8, "caption": pl.Utf8, "origin": pl.Utf8})


def _fallback(scene: Scene, source: str) -> tuple[str | None, str, str]:
    if scene.image_path is None:
        return None, f"no image, and no {CAPTIONS_FILE}", ""
    path = caption_file(scene.image_path, source)
    try:
        return read_caption_file(path), "", str(path)
    except MissingCaptionError as exc:
        return None, str(exc), ""


def load_captions(
    store: str | os.PathLike[str] | TrackStore,
    datasets: Iterable[str] | None = None,
    *,
    source: str | None = None,
) -> dict[SceneKey, str]:
    """``{(dataset, scene, subset): caption}`` for every scene of ``datasets``; see :func:`caption_table`."""
    table = caption_table(store, datasets, source=source)
    return {(r["dataset"], r["scene"], r["subset"]): r["caption"] for r in table.iter_rows(named=True)}


def caption_for(
    store: str | os.PathLike[str] | TrackStore,
    dataset: str,
    scene: str,
    subset: str,
    *,
    source: str | None = None,
) -> str:
    """The caption of one scene (``captions.parquet`` if it covers the dataset, else the caption file)."""
    if source is not None:
        check_source(source)
    track_store = _open(store)
    meta = track_store.scene(dataset, scene, subset)  # StoreError if the store has no such scene
    return _collect(track_store, [meta], source)["caption"][0]
