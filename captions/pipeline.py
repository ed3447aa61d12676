"""Caption every scene image of a store: hash, look up the cache, compute the misses in batches, write.

>>> run = caption_store("store")                      # doctest: +SKIP
>>> run.computed, run.from_cache                       # doctest: +SKIP
(0, 5)

Scenes sharing an image (same sha256) are captioned once. The model is loaded only when some image
has no cached caption, so a full cache hit needs no weights (and no torch, unless a computed caption
must be looked up with ``--dtype auto --device auto``: which dtype that means depends on CUDA). Every
image is checked before the model loads — present, readable, and still the bytes ``ingest`` recorded
(else :class:`~captions.errors.ImageChangedError`: the store would get a caption for an image it does
not hold) — and ``STORE/captions.parquet`` is written only when every scene has a caption.

Lookup order for ``--source blip2``: a published text for the request (default model, no revision,
no prompt, default settings; only with ``--dtype auto``, as its numerics and weights were not
published), then a computed caption for the full key (with the resolved dtype and the weights'
:func:`~captions.keys.weights_revision`; when the weights cannot be identified here, a computed
caption for any weights, if they all agree).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import polars as pl
from PIL import Image, UnidentifiedImageError

from captions.cache import SOURCE_COMPUTED, SOURCE_PAPER, CacheEntry, CaptionCache, default_cache_path
from captions.errors import CaptionError, ImageChangedError, MissingCaptionError
from captions.images import StoreImages
from captions.keys import DEFAULT_MODEL, CaptionKey, GenerationSettings, model_identity, resolve_dtype_name, weights_revision
from captions.locate import locate_model
from captions.published import COMPUTABLE, SOURCES, check_source, published_captions
from captions.store import STORE_CAPTIONS_SCHEMA, write_store_captions
from trajprep.errors import InputFormatError, MissingInputError, StoreError
from trajprep.store import Scene, TrackStore


def open_image(path: Path) -> Image.Image:
    """The image at ``path`` decoded as RGB; a missing or unreadable file raises naming it."""
    if not path.is_file():
        raise MissingInputError(path, "scene image")
    try:
        with Image.open(path) as image:
            image.load()
            return image.convert("RGB")
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
        raise InputFormatError(path, None, path.name, f"unreadable image ({exc})") from exc


def batches(items: Sequence, size: int) -> Iterator[Sequence]:
    for start in range(0, len(items), size):
        yield items[start : start + size]


@dataclass
class DatasetCount:
    scenes: int = 0
    images: int = 0
    from_cache: int = 0
    computed: int = 0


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


def _check_request(source: str, model: str | None, revision: str | None, prompt: str | None, settings: GenerationSettings, batch_size: int, recompute: bool) -> None:
    check_source(source)
    if batch_size < 1:
        raise CaptionError(f"--batch-size {batch_size}: must be at least 1")
    if source != COMPUTABLE:
        given = [name for name, value in (("--model", model), ("--revision", revision), ("--prompt", prompt)) if value]
        given += ["generation settings"] if settings.to_kwargs() else []
        given += ["--recompute"] if recompute else []
        if given:
            raise CaptionError(f"--source {source}: published captions only; {', '.join(given)} apply to --source {COMPUTABLE}")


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


def _relative(path: Path, root: Path) -> str:
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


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
    prompt = prompt or None
    _check_request(source, model, revision, prompt, settings, batch_size, recompute)
    model = model or DEFAULT_MODEL
    track_store = TrackStore.open(store)
    names = list(dict.fromkeys(datasets)) if datasets else track_store.datasets
    unknown = [d for d in names if d not in track_store.datasets]
    if unknown:
        raise StoreError(f"{track_store.root}: datasets not in the store: {', '.join(unknown)} (have: {', '.join(track_store.datasets)})")

    scenes = [scene for name in names for scene in track_store.scenes(name)]
    with_image = [s for s in scenes if s.image_path is not None]
    run_no_image = [f"{s.dataset}/{s.scene}/{s.subset}" for s in scenes if s.image_path is None]
    images = _images(track_store, with_image)

    cache_path = Path(cache) if cache is not None else default_cache_path()
    caption_cache = CaptionCache(cache_path)
    seeds = published_captions(track_store.data_root)
    stale = [p for p in seeds if (hit := caption_cache.lookup(p.key, (SOURCE_PAPER,))) is None or hit.caption != p.caption]
    caption_cache.add(
        CacheEntry(p.key, SOURCE_PAPER, p.caption, image_path=_relative(p.image_path, track_store.data_root)) for p in stale
    )

    model_key = model_identity(model) if source == COMPUTABLE else SOURCES[source][1]
    keys = {
        digest: CaptionKey(digest, model_key, revision or "", prompt or "", settings.to_json()) for digest in images
    }
    found: dict[str, CacheEntry] = {}
    if not recompute and (source != COMPUTABLE or dtype in (None, "auto")):
        # A published text stands for its configuration whatever the local dtype and weights (the paper
        # recorded neither); an explicitly chosen dtype asks for those numerics, so it is computed.
        for digest, key in keys.items():
            if (hit := caption_cache.lookup(key, (SOURCE_PAPER,))) is not None:
                found[digest] = hit
    pending = [d for d in images if d not in found]
    dtype_name = ""
    if pending and source == COMPUTABLE:
        dtype_name = resolve_dtype_name(dtype, device)
        weights = weights_revision(model, revision)
        keys.update({d: replace(keys[d], dtype=dtype_name, weights=weights) for d in pending})
        if not recompute:
            for digest in pending:
                key = keys[digest]
                # Weights unknown here (deleted directory, hub id not in the HF cache): any weights'
                # caption serves if they agree, so a full cache hit still needs no checkpoint.
                hit = caption_cache.lookup(key, (SOURCE_COMPUTED,)) if weights else caption_cache.lookup_any_weights(key)
                if hit is not None:
                    found[digest] = hit
    todo = [images[d] for d in images if d not in found]

    if todo and source != COMPUTABLE:
        listed = "; ".join(
            f"{_relative(i.path, track_store.data_root)} ({', '.join(sorted({s.dataset + '/' + s.scene for s in i.scenes}))})" for i in todo[:8]
        )
        raise MissingCaptionError(
            f"no published {source} caption for {len(todo)} image(s): {listed}. Published {source} captions exist "
            f"only for the five ETH/UCY image groups; use --source {COMPUTABLE} (or --datasets) for the others."
        )
    computed: dict[str, CacheEntry] = {}
    if todo:
        for image in todo:
            open_image(image.path)  # fail on a bad image before spending minutes loading the model
        location = locate_model(model, revision)  # a missing model fails here, before torch is imported
        from captions.model import Captioner  # torch + transformers: only when something must be computed

        captioner = Captioner.load(
            model, revision=revision, device=device, dtype=dtype_name, prompt=prompt, settings=settings, location=location
        )
        # Now the weights are on disk: the commit the hub served, or the directory's fingerprint.
        weights = location.commit or weights_revision(model, revision)
        for batch in batches(todo, batch_size):
            texts = captioner.caption([open_image(i.path) for i in batch], names=[str(i.path) for i in batch])
            entries = [
                CacheEntry(
                    replace(keys[i.sha256], weights=weights), SOURCE_COMPUTED, text, captioner.commit, captioner.software,
                    _relative(i.path, track_store.data_root),
                )
                for i, text in zip(batch, texts)
            ]
            caption_cache.add(entries)  # after every batch: an interrupted run keeps what it computed
            computed.update({e.key.image_sha256: e for e in entries})

    rows = []
    per_dataset = {name: DatasetCount() for name in names}
    for digest, image in images.items():
        entry = computed.get(digest) or found[digest]
        for dataset in {s.dataset for s in image.scenes}:
            count = per_dataset[dataset]
            count.images += 1
            count.computed += digest in computed
            count.from_cache += digest in found
        for scene in image.scenes:
            per_dataset[scene.dataset].scenes += 1
            rows.append(
                {
                    "dataset": scene.dataset,
                    "scene": scene.scene,
                    "subset": scene.subset,
                    "image_group": scene.image_group,
                    "image_path": _relative(image.path, track_store.data_root),
                    "image_sha256": digest,
                    "caption": entry.caption,
                    "captioner": source,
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

    identical = different = 0
    if recompute:
        for digest, entry in computed.items():
            paper = caption_cache.lookup(entry.key.published(), (SOURCE_PAPER,))
            if paper is not None:
                identical += paper.caption == entry.caption
                different += paper.caption != entry.caption
    return CaptionRun(
        store_file=store_file,
        cache_file=cache_path,
        images=len(images),
        from_cache=len(found),
        from_paper=sum(e.source == SOURCE_PAPER for e in found.values()),
        computed=len(computed),
        per_dataset=per_dataset,
        no_image=run_no_image,
        paper_identical=identical,
        paper_different=different,
    )
