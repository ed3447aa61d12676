"""``trajprep caption``: caption every scene image of a store into ``STORE/captions.parquet``.

>>> run = caption_store("store")                      # doctest: +SKIP
>>> run.computed, run.from_cache                       # doctest: +SKIP
(0, 5)

The store's side of captioning; the captioning itself (cache, published texts, model) is the captions
package's :func:`captions.pipeline.caption_images`. Scenes sharing an image (same sha256) are captioned
once. Every image is checked before anything is looked up — present, and still the bytes ``ingest``
recorded (else :class:`~trajprep.captioning.errors.ImageChangedError`: the store would get a caption
for an image it does not hold) — and ``STORE/captions.parquet`` is written only when every scene has
a caption.

The cache file: ``--cache FILE``, else ``$TRAJPREP_CACHE/captions.parquet`` (``TRAJPREP_CACHE`` names
trajprep's cache *directory*), else ``$XDG_CACHE_HOME/trajprep/captions.parquet``, else
``~/.cache/trajprep/captions.parquet``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

from captions.cache import CACHE_FILE, SOURCE_PAPER, CaptionCache
from captions.keys import GenerationSettings
from captions.pipeline import CaptionRequest, SceneImage, caption_images, relative_name, seed_published
from captions.published import COMPUTABLE
from trajprep.captioning.errors import ImageChangedError, caption_errors
from trajprep.captioning.images import StoreImages
from trajprep.captioning.table import FROM_SPEC, STORE_CAPTIONS_SCHEMA, USER, read_store_captions, write_store_captions
from trajprep.errors import StoreError
from trajprep.integrity import DamagedFileError
from trajprep.paths import cache_dir
from trajprep.store import Scene, TrackStore


def default_cache_path() -> Path:
    """Where the caption cache lives when ``--cache`` is not given (see the module docstring)."""
    return cache_dir() / CACHE_FILE


@dataclass
class DatasetCount:
    scenes: int = 0
    images: int = 0
    from_cache: int = 0
    computed: int = 0
    user: int = 0               # scenes keeping a user caption (``--text`` or the spec's)


@dataclass
class CaptionRun:
    """What a :func:`caption_store` run did (the CLI prints it)."""

    store_file: Path
    cache_file: Path
    images: int                 # distinct images (by sha256)
    from_cache: int             # of which found in the cache
    from_paper: int             # of those, published texts
    computed: int
    per_dataset: dict[str, DatasetCount] = field(default_factory=dict)
    no_image: list[str] = field(default_factory=list)   # scenes without an image (not captioned)
    paper_identical: int = 0    # --recompute: computed captions equal to the published text
    paper_different: int = 0


@dataclass
class _Image:
    sha256: str
    path: Path
    scenes: list[Scene]


def _images(track_store: TrackStore, scenes: list[Scene]) -> dict[str, _Image]:
    """The distinct images of ``scenes`` by sha256 of their bytes now; each must be what ingest recorded."""
    store_images = StoreImages(track_store)
    images: dict[str, _Image] = {}
    for scene in scenes:
        digest = store_images.on_disk(scene)  # MissingInputError naming the file and the scene
        recorded = store_images.recorded(scene)
        if recorded is not None and recorded != digest:
            raise ImageChangedError(
                f"{scene.image_path}: scene image of {scene.dataset}/{scene.scene}/{scene.subset} changed since it was ingested "
                f"(the store recorded sha256 {recorded[:12]}, the file is {digest[:12]}); re-run "
                f"`trajprep ingest --data {track_store.data_root} --out {track_store.root} {scene.dataset}`, then `trajprep caption`"
            )
        images.setdefault(digest, _Image(digest, scene.image_path, [])).scenes.append(scene)
    return images


def _user_rows(track_store: TrackStore, datasets: Sequence[str]) -> dict[tuple[str, str, str], dict]:
    """The user captions ``captions.parquet`` holds for ``datasets`` (none when it is missing; a
    damaged file is left to the write, which names it)."""
    try:
        table = read_store_captions(track_store.root, track_store.manifest)
    except DamagedFileError:
        return {}
    if table is None:
        return {}
    table = table.filter((pl.col("source") == USER) & pl.col("dataset").is_in(list(datasets)))
    return {(r["dataset"], r["scene"], r["subset"]): r for r in table.select(list(STORE_CAPTIONS_SCHEMA)).iter_rows(named=True)}


def caption_store(
    store: str | os.PathLike[str],
    *,
    datasets: Sequence[str] | None = None,
    source: str = COMPUTABLE,
    model: str | None = None,
    revision: str | None = None,
    prompt: str | None = None,
    settings: GenerationSettings = GenerationSettings(),
    batch_size: int = 8,
    device: str | None = None,
    dtype: str | None = None,
    cache: str | os.PathLike[str] | None = None,
    recompute: bool = False,
) -> CaptionRun:
    """Caption the scene images of ``store`` and write ``STORE/captions.parquet``; see the module docstring.

    ``source`` picks the captioner: ``blip2`` (computed with ``model``, default
    ``Salesforce/blip2-opt-6.7b``; the paper's texts serve as cache entries) or a published-only one
    (``chatgpt4``, ``minigpt2``, ``minigpt4``). ``recompute`` ignores cached captions (to compare a
    model run with the paper's texts); what it computes still goes into the cache.
    """
    with caption_errors():
        request = CaptionRequest(
            source=source, model=model, revision=revision, prompt=prompt, settings=settings,
            batch_size=batch_size, device=device, dtype=dtype, recompute=recompute,
        )
        return _caption_store(store, datasets, request, cache)


def _caption_store(store: str | os.PathLike[str], datasets: Sequence[str] | None, request: CaptionRequest, cache: str | os.PathLike[str] | None) -> CaptionRun:
    request.check()  # contradicting options fail before the store is read
    track_store = TrackStore.open(store)
    names = list(dict.fromkeys(datasets)) if datasets else track_store.datasets
    unknown = [d for d in names if d not in track_store.datasets]
    if unknown:
        raise StoreError(f"{track_store.root}: datasets not in the store: {', '.join(unknown)} (have: {', '.join(track_store.datasets)})")

    scenes = [scene for name in names for scene in track_store.scenes(name)]
    # a user caption (--text, the spec's) stays: it is what the user said the scene is; --recompute
    # replaces a --text one where there is an image to caption (the spec's stays: the spec says it)
    kept_user = {
        key: row for key, row in _user_rows(track_store, names).items()
        if not (request.recompute and row["model"] != FROM_SPEC and track_store.scene(*key).image_path is not None)
    }
    scenes_user = [s for s in scenes if (s.dataset, s.scene, s.subset) in kept_user]
    scenes = [s for s in scenes if (s.dataset, s.scene, s.subset) not in kept_user]
    with_image = [s for s in scenes if s.image_path is not None]
    run_no_image = [f"{s.dataset}/{s.scene}/{s.subset}" for s in scenes if s.image_path is None]
    images = _images(track_store, with_image)

    data_root = track_store.data_root
    cache_path = Path(cache) if cache is not None else default_cache_path()
    caption_cache = CaptionCache(cache_path)
    seed_published(caption_cache, data_root)
    result = caption_images(
        [
            SceneImage(digest, image.path, relative_name(image.path, data_root), ", ".join(sorted({f"{s.dataset}/{s.scene}" for s in image.scenes})))
            for digest, image in images.items()
        ],
        request,
        caption_cache,
    )

    rows = []
    per_dataset = {name: DatasetCount() for name in names}
    for scene in scenes_user:
        rows.append(kept_user[(scene.dataset, scene.scene, scene.subset)])
        per_dataset[scene.dataset].scenes += 1
        per_dataset[scene.dataset].user += 1
    for digest, image in images.items():
        entry = result.entry(digest)
        for dataset in {s.dataset for s in image.scenes}:
            count = per_dataset[dataset]
            count.images += 1
            count.computed += digest in result.computed
            count.from_cache += digest in result.found
        for scene in image.scenes:
            per_dataset[scene.dataset].scenes += 1
            rows.append(
                {
                    "dataset": scene.dataset,
                    "scene": scene.scene,
                    "subset": scene.subset,
                    "image_group": scene.image_group,
                    "image_path": relative_name(image.path, data_root),
                    "image_sha256": digest,
                    "caption": entry.caption,
                    "captioner": request.source,
                    "source": entry.source,
                    "model": entry.key.model,
                    "revision": entry.key.revision,
                    "prompt": entry.key.prompt,
                    "settings": entry.key.settings,
                    "dtype": entry.key.dtype,
                    "weights": entry.key.weights,
                    "model_commit": entry.model_commit,
                    "created_at": entry.created_at,
                }
            )
    store_file = write_store_captions(track_store.root, pl.DataFrame(rows, schema=STORE_CAPTIONS_SCHEMA), names)
    return CaptionRun(
        store_file=store_file,
        cache_file=cache_path,
        images=len(images),
        from_cache=len(result.found),
        from_paper=sum(e.source == SOURCE_PAPER for e in result.found.values()),
        computed=len(result.computed),
        per_dataset=per_dataset,
        no_image=run_no_image,
        paper_identical=result.paper_identical,
        paper_different=result.paper_different,
    )
