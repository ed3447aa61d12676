"""``STORE/captions.parquet`` (one caption per scene) and the functions the exporter reads captions with.

Captions come from ``STORE/captions.parquet`` for every dataset it has rows for; a dataset without rows
there falls back to the caption files beside its scene images (``<prefix>caption.txt``, see
:func:`captions.published.caption_file`), read exactly as the paper read them. A scene without a caption
raises :class:`~trajprep.captioning.errors.MissingCaptionError`: never an empty string.

Captions follow the image: a caption is served only if it was made for the image bytes the store holds
for the scene (:class:`trajprep.captioning.images.StoreImages`): a ``captions.parquet`` row's ``image_sha256``
must equal it, and a published caption file is used only beside the image it was published for
(:data:`captions.published.PAPER_IMAGES`). Otherwise :class:`~trajprep.captioning.errors.StaleCaptionError` names
the scenes and the ``trajprep caption`` command that recaptions them.

>>> load_captions("store")[("eth-ucy", "biwi_eth", "all")]                 # doctest: +SKIP
'a view of people walking on the snow covered ground.'
>>> caption_for("store", "eth-ucy", "crowds_zara03", "train")               # doctest: +SKIP
'a group of people standing on the sidewalk next to a building.'
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from captions import errors as library
from captions.keys import DEFAULT_MODEL, GenerationSettings
from captions.published import COMPUTABLE, caption_file, check_source, published_for, read_caption_file
from trajprep.captioning.errors import CaptionError, MissingCaptionError, StaleCaptionError, caption_errors
from trajprep.captioning.images import StoreImages
from trajprep.integrity import DamagedFileError, check_file, decoding, file_record, write_parquet
from trajprep.outputs import OutputDir
from trajprep.store import FILES, Scene, TrackStore, open_store_output, read_manifest, record_file, repair_command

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
    "captioner": pl.Utf8,       # the --source it was asked for: blip2, chatgpt4, minigpt2, minigpt4; user (a user's text)
    "source": pl.Utf8,          # paper (published text) | computed | user (the spec's or `caption --text`)
    "model": pl.Utf8,           # a user caption: "spec" (the spec's caption key) or "--text"
    "revision": pl.Utf8,
    "prompt": pl.Utf8,
    "settings": pl.Utf8,        # JSON of the explicit generation settings
    "dtype": pl.Utf8,           # resolved dtype of a computed caption ("" for a published text)
    "weights": pl.Utf8,         # the checkpoint's commit or directory fingerprint ("" = unknown / published)
    "model_commit": pl.Utf8,
    "created_at": pl.Datetime("us", "UTC"),
}

# A caption a user gave (`trajprep caption --text`, or the spec's `caption` / `[captions]`): recorded
# with captioner and source "user" and, in the model column, where it came from. It needs no image; a
# scene that has one records its sha256, so the caption follows the image like every other.
USER = "user"
FROM_SPEC = "spec"
FROM_TEXT = "--text"

# What a scene without an image needs: a caption in the user's words (the command printed names it)
TEXT_FIX = ("--text", "<caption>")

# Columns a captions.parquet written by an older trajprep lacks: read as null.
LATER_COLUMNS = ("dtype", "weights")
_MAX_LISTED = 8
_SHOWN_HEX = 12  # digits of a sha256 shown in messages


def _open(store: str | os.PathLike[str] | TrackStore) -> TrackStore:
    return store if isinstance(store, TrackStore) else TrackStore.open(store)


def read_store_captions(store_root: Path, manifest: dict | None = None) -> pl.DataFrame | None:
    """``STORE/captions.parquet``, or ``None`` when it does not exist; checked against the store
    manifest's record of it (size, sha256; ``manifest``: the store's, else read). A
    damaged file is a :class:`~trajprep.integrity.DamagedFileError` naming the ``trajprep caption`` run
    that makes it again."""
    path = Path(store_root) / CAPTIONS_FILE
    if not path.is_file():
        return None
    manifest = read_manifest(Path(store_root)) if manifest is None else manifest
    fix = repair_command(Path(store_root), manifest, CAPTIONS_FILE)
    record = manifest.get(FILES, {}).get(CAPTIONS_FILE)
    if record is None:
        raise DamagedFileError(path, "not recorded in the store's manifest.json", fix)
    check_file(path, record, fix)
    with decoding(path, fix):
        table = pl.read_parquet(path)
    table = table.with_columns([pl.lit(None, pl.Utf8).alias(c) for c in LATER_COLUMNS if c not in table.columns])
    missing = set(STORE_CAPTIONS_SCHEMA) - set(table.columns)
    if missing:
        raise CaptionError(f"{path}: not a captions table (missing columns {sorted(missing)})")
    return table


def write_store_captions(store_root: Path, rows: pl.DataFrame, replaced_datasets: Iterable[str]) -> Path:
    """Replace the rows of ``replaced_datasets`` in ``STORE/captions.parquet`` by ``rows``, atomically
    and durably, under the store's lock and ownership ledger (:mod:`trajprep.outputs`)."""
    path = Path(store_root) / CAPTIONS_FILE
    replaced = set(replaced_datasets)
    if rows.filter(pl.col("caption").str.strip_chars() == "").height:
        raise CaptionError(f"{path}: refusing to write an empty caption")  # the pipeline never makes one
    with open_store_output(Path(store_root)) as store_out:
        return _merge_captions(store_out, path, rows, replaced)


def _merge_captions(store_out: OutputDir, path: Path, rows: pl.DataFrame, replaced: set[str], drop: pl.Expr | None = None) -> Path:
    """Write the old table's rows but those of ``replaced`` datasets (or, given ``drop``, but the rows
    it selects), and ``rows``."""
    store_root = store_out.root
    manifest = read_manifest(store_root)
    try:
        old = read_store_captions(store_root, manifest)
    except DamagedFileError:
        # a damaged file is replaced only by a run that captions every dataset it held
        held = set(manifest.get(FILES, {}).get(CAPTIONS_FILE, {}).get("datasets") or manifest["datasets"])
        if drop is not None or not held <= replaced:
            raise
        old = None
    parts = [rows.select(list(STORE_CAPTIONS_SCHEMA)).cast(STORE_CAPTIONS_SCHEMA)]
    if old is not None:
        gone = pl.col("dataset").is_in(sorted(replaced)) if drop is None else drop
        parts.insert(0, old.filter(~gone).select(list(STORE_CAPTIONS_SCHEMA)).cast(STORE_CAPTIONS_SCHEMA))
    table = pl.concat(parts).sort("dataset", "scene", "subset")
    with store_out.atomic(CAPTIONS_FILE) as tmp:
        write_parquet(table, tmp)
        record = {**file_record(tmp), "datasets": made_with(table)}
    record_file(store_out, CAPTIONS_FILE, record)
    return path


def write_user_captions(store_root: Path, rows: pl.DataFrame) -> Path:
    """Enter user captions (``rows``, one per scene) in ``STORE/captions.parquet``, replacing what the
    table held for those scenes and nothing else, atomically under the store's lock."""
    with open_store_output(Path(store_root)) as store_out:
        return merge_user_captions(store_out, rows)


def merge_user_captions(store_out: OutputDir, rows: pl.DataFrame, *, spec_dataset: str | None = None) -> Path:
    """:func:`write_user_captions` into a store whose lock is held (``ingest``). ``spec_dataset``:
    the spec's captions of that dataset are all in ``rows``, so its earlier spec captions go too."""
    if rows.filter(pl.col("caption").str.strip_chars() == "").height:
        raise CaptionError(f"{store_out.root / CAPTIONS_FILE}: refusing to write an empty caption")
    keys = pl.concat_str(["dataset", "scene", "subset"], separator="/")
    drop = keys.is_in(rows.select(keys.alias("k"))["k"].to_list())
    if spec_dataset is not None:
        drop = drop | ((pl.col("dataset") == spec_dataset) & (pl.col("source") == USER) & (pl.col("model") == FROM_SPEC))
    return _merge_captions(store_out, store_out.root / CAPTIONS_FILE, rows, set(), drop)


def user_captioned(store: TrackStore, keys: Iterable[SceneKey]) -> set[SceneKey]:
    """The scenes among ``keys`` that have a user caption in ``captions.parquet`` (they need no image)."""
    table = read_store_captions(store.root, store.manifest)
    if table is None:
        return set()
    user = {(r["dataset"], r["scene"], r["subset"]) for r in table.filter(pl.col("source") == USER).select("dataset", "scene", "subset").iter_rows(named=True)}
    return user & set(keys)


def made_with(table: pl.DataFrame) -> dict[str, list[str]]:
    """``{dataset: trajprep caption options}`` of a captions table (its first captioned scene's; a
    user caption's only when the dataset has nothing else), so that the store manifest can say how to
    caption a damaged file's datasets again."""
    out: dict[str, list[str]] = {}
    for row in table.sort(pl.col("source") == USER).iter_rows(named=True):
        if row["dataset"] not in out:
            out[row["dataset"]] = list(caption_options(row))
    return out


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
    with caption_errors():
        if source is not None:
            check_source(source)
        track_store = _open(store)
        names = list(datasets) if datasets is not None else track_store.datasets
        unknown = [d for d in names if d not in track_store.datasets]
        if unknown:
            raise MissingCaptionError(f"{track_store.root}: datasets not in the store: {', '.join(unknown)} (have: {', '.join(track_store.datasets)})")
        scenes = [scene for dataset in names for scene in track_store.scenes(dataset)]
        return _collect(track_store, scenes, source)


@dataclass(frozen=True)
class _Problem:
    """Why one scene gets no caption, and the ``trajprep caption`` options that fix it."""

    scene: str               # dataset/scene/subset
    dataset: str
    reason: str
    stale: bool              # a caption exists, but for other image bytes
    options: tuple[str, ...] = ()


def _short(digest: str | None) -> str:
    return "none" if digest is None else digest[:_SHOWN_HEX]


def caption_options(row: dict) -> tuple[str, ...]:
    """The ``trajprep caption`` options that make captions the way ``row`` (of captions.parquet) was made.

    >>> caption_options({"captioner": "blip2", "model": "/m", "revision": "", "prompt": "", "settings": '{"num_beams":2}', "source": "computed", "dtype": "float32"})
    ('--model', '/m', '--num-beams', '2', '--dtype', 'float32')
    >>> caption_options({"captioner": "user", "source": "user", "model": "--text", "scene": "01Aug", "caption": "a hall."})
    ('--text', 'a hall.', '--scene', '01Aug')
    """
    if row["source"] == USER:
        # the spec's caption is entered again by an ingest of the spec; a --text one by the same --text
        return () if row["model"] == FROM_SPEC else ("--text", row["caption"], "--scene", row["scene"])
    if row["captioner"] != COMPUTABLE:
        return ("--source", row["captioner"])
    options: list[str] = []
    if row["model"] and row["model"] != DEFAULT_MODEL:
        options += ["--model", row["model"]]
    if row["revision"]:
        options += ["--revision", row["revision"]]
    if row["prompt"]:
        options += ["--prompt", row["prompt"]]
    for name, value in GenerationSettings.from_json(row["settings"] or "{}").to_kwargs().items():
        options += [f"--{name.replace('_', '-')}", str(value)]
    if row["source"] != "paper" and row.get("dtype"):
        options += ["--dtype", row["dtype"]]  # the numerics of the caption being replaced
    return tuple(options)


def _commands(root: Path, problems: Sequence[_Problem]) -> str:
    """One ``trajprep caption`` command per distinct set of options, for the datasets that need it."""
    by_options: dict[tuple[str, ...], list[str]] = {}
    for p in problems:
        datasets = by_options.setdefault(p.options, [])
        if p.dataset not in datasets:
            datasets.append(p.dataset)
    commands = []
    for options, datasets in by_options.items():
        args = ["trajprep", "caption", "--store", str(root), "--datasets", ",".join(datasets), *options]
        commands.append("`" + " ".join(shlex.quote(a) for a in args) + "`")
    return " and ".join(commands)


def _listed(problems: Sequence[_Problem]) -> str:
    """Scene names grouped by reason (scenes sharing an image share one), at most ``_MAX_LISTED`` names."""
    groups: dict[str, list[str]] = {}
    for p in problems:
        groups.setdefault(p.reason, []).append(p.scene)
    parts, shown = [], 0
    for reason, names in groups.items():
        if shown >= _MAX_LISTED:
            break
        take = names[: _MAX_LISTED - shown]
        shown += len(take)
        parts.append(f"{', '.join(take)} ({reason})")
    more = len(problems) - shown
    return "; ".join(parts) + (f"; ... {more} more" if more > 0 else "")


def _raise(root: Path, problems: Sequence[_Problem]) -> None:
    stale = [p for p in problems if p.stale]
    missing = [p for p in problems if not p.stale]
    parts = []
    if stale:
        parts.append(f"{len(stale)} scene(s) with a caption made for another image than the store's: {_listed(stale)}")
    if missing:
        parts.append(f"{len(missing)} scene(s) without a caption: {_listed(missing)}")
    message = f"{root}: " + "; and ".join(parts) + f". Run {_commands(root, problems)} to caption them."
    raise (StaleCaptionError if stale else MissingCaptionError)(message)


def _collect(track_store: TrackStore, scenes: list[Scene], source: str | None) -> pl.DataFrame:
    stored = read_store_captions(track_store.root, track_store.manifest)
    stored_by_key: dict[SceneKey, dict] = {}
    if stored is not None:
        stored_by_key = {(r["dataset"], r["scene"], r["subset"]): r for r in stored.iter_rows(named=True)}
    # a dataset a caption run covered: each scene's row or a problem (no published file mixed in);
    # a user caption is its scene's whatever covers the dataset
    stored_datasets = {k[0] for k, r in stored_by_key.items() if r["source"] != USER}
    images = StoreImages(track_store)  # one per call: a file without an ingest record is hashed once
    out: list[dict[str, str]] = []
    problems: list[_Problem] = []
    for scene in scenes:
        key = (scene.dataset, scene.scene, scene.subset)
        name = "/".join(key)
        row = stored_by_key.get(key)
        if row is not None and row["source"] == USER:
            if source is not None and source != USER:
                problems.append(_Problem(name, scene.dataset, f"{CAPTIONS_FILE} holds a user caption, not {source}", False, ("--source", source)))
            elif (current := images.sha256(scene)) != row["image_sha256"]:
                now = "the store has no image for it" if scene.image_path is None else f"the store's {images.relative(scene.image_path)} is {_short(current)}"
                reason = f"{CAPTIONS_FILE} user caption given for image {_short(row['image_sha256'])}, {now}"
                problems.append(_Problem(name, scene.dataset, reason, True, caption_options(row)))
            else:
                out.append({"dataset": key[0], "scene": key[1], "subset": key[2], "caption": row["caption"], "origin": CAPTIONS_FILE})
            continue
        if scene.dataset in stored_datasets:
            if row is None:
                no_image = "; the scene has no image" if scene.image_path is None else ""
                problems.append(_Problem(name, scene.dataset, f"not in {CAPTIONS_FILE}{no_image}", False, TEXT_FIX if scene.image_path is None else ()))
            elif source is not None and row["captioner"] != source:
                problems.append(_Problem(name, scene.dataset, f"{CAPTIONS_FILE} holds a {row['captioner']} caption, not {source}", False, ("--source", source)))
            elif (current := images.sha256(scene)) != row["image_sha256"]:
                now = "the store has no image for it" if scene.image_path is None else f"the store's {images.relative(scene.image_path)} is {_short(current)}"
                reason = f"{CAPTIONS_FILE} caption made for image {_short(row['image_sha256'])}, {now}"
                problems.append(_Problem(name, scene.dataset, reason, True, caption_options(row)))
            else:
                out.append({"dataset": key[0], "scene": key[1], "subset": key[2], "caption": row["caption"], "origin": CAPTIONS_FILE})
            continue
        text, problem, origin = _fallback(track_store, images, scene, source or COMPUTABLE)
        if text is None:
            problems.append(problem)
        else:
            out.append({"dataset": key[0], "scene": key[1], "subset": key[2], "caption": text, "origin": origin})
    if problems:
        _raise(track_store.root, problems)
    return pl.DataFrame(out, schema={"dataset": pl.Utf8, "scene": pl.Utf8, "subset": pl.Utf8, "caption": pl.Utf8, "origin": pl.Utf8})


def _fallback(track_store: TrackStore, images: StoreImages, scene: Scene, source: str) -> tuple[str | None, _Problem | None, str]:
    """The caption file beside the scene's image, if it was published for the image the store holds."""
    name = f"{scene.dataset}/{scene.scene}/{scene.subset}"
    options = () if source == COMPUTABLE else ("--source", source)
    if scene.image_path is None:
        return None, _Problem(name, scene.dataset, f"no image, and no {CAPTIONS_FILE}", False, TEXT_FIX), ""
    path = caption_file(scene.image_path, source)
    try:
        text = read_caption_file(path)
    except library.MissingCaptionError as exc:
        return None, _Problem(name, scene.dataset, str(exc), False, options), ""
    made_for = published_for(path, track_store.data_root)
    if made_for is None:
        # A caption file that is not one of the published ones: nothing says which image it describes.
        return None, _Problem(name, scene.dataset, f"{path}: not a published caption, no record of which image it describes", False, options), ""
    current = images.sha256(scene)
    if current != made_for:
        reason = f"{images.relative(path)} was published for image {_short(made_for)}, the store's {images.relative(scene.image_path)} is {_short(current)}"
        return None, _Problem(name, scene.dataset, reason, True, options), ""
    return text, None, str(path)


def load_captions(
    store: str | os.PathLike[str] | TrackStore,
    datasets: Iterable[str] | None = None,
    *,
    source: str | None = None,
) -> dict[SceneKey, str]:
    """``{(dataset, scene, subset): caption}`` for every scene of ``datasets``; see :func:`caption_table`."""
    table = caption_table(store, datasets, source=source)
    return {(r["dataset"], r["scene"], r["subset"]): r["caption"] for r in table.iter_rows(named=True)}


def scene_captions(
    store: str | os.PathLike[str] | TrackStore,
    keys: Iterable[SceneKey],
    *,
    source: str | None = None,
) -> dict[SceneKey, str]:
    """``{(dataset, scene, subset): caption}`` for exactly these scenes, each checked against the store's
    image of it; one error names every scene without a (current) caption. The exporter's entry point."""
    with caption_errors():
        if source is not None:
            check_source(source)
        track_store = _open(store)
        wanted = list(dict.fromkeys(keys))
        metas = [track_store.scene(*key) for key in wanted]  # StoreError if the store has no such scene
        table = _collect(track_store, metas, source)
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
    return scene_captions(store, [(dataset, scene, subset)], source=source)[(dataset, scene, subset)]
