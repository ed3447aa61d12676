"""Scene captions of a track store: the store's side of the captions package.

:mod:`captions` captions *images* (the model, the content-keyed cache, the published texts) and
imports nothing from trajprep; this package walks a store's scenes, checks their images against
what ``ingest`` recorded, writes ``STORE/captions.parquet`` and serves it to the exporter. What the
exporter calls (``store`` is a store directory or an open :class:`trajprep.store.TrackStore`)::

    load_captions(store, datasets: Iterable[str] | None = None, *, source: str | None = None)
        -> dict[tuple[str, str, str], str]          # (dataset, scene, subset) -> caption, every scene
    caption_for(store, dataset: str, scene: str, subset: str, *, source: str | None = None) -> str
    caption_table(store, datasets=None, *, source=None) -> polars.DataFrame
        # dataset, scene, subset, caption, origin ("captions.parquet" or the caption file read)
    scene_captions(store, keys: Iterable[tuple[str, str, str]], *, source=None) -> dict[key, str]
        # exactly these scenes (the exporter's call)

Each reads ``STORE/captions.parquet`` (written by ``trajprep caption``) for the datasets it has rows
for, and falls back to the caption files beside the scene images (``eth-ucy/image/<group>_caption.txt``;
``<prefix>caption_<source>.txt`` for ``source`` chatgpt4/minigpt2/minigpt4) for the others. A scene
without a caption raises :class:`MissingCaptionError` — never an empty string. A caption is served only
for the image bytes the store holds for its scene (else :class:`StaleCaptionError`, naming the scenes
and the ``trajprep caption`` to run). Texts are returned exactly as stored (the published BLIP-2 files
byte for byte). Every error is a :class:`~trajprep.errors.TrajprepError` (:mod:`.errors`).

Writing captions: :func:`trajprep.captioning.stage.caption_store` (``trajprep caption``; imported from
there, so that reading captions does not import PIL). A caption in the user's words (``trajprep
caption --text``, a spec's ``caption``) needs no image: :mod:`trajprep.captioning.user`, recorded
with source ``user`` and served for its scene whatever else covers the dataset. See ``docs/captions.md``.

>>> from trajprep.captioning import load_captions                    # doctest: +SKIP
>>> load_captions("store")[("eth-ucy", "biwi_eth", "all")]           # doctest: +SKIP
'a view of people walking on the snow covered ground.'
"""

from trajprep.captioning.errors import (
    CaptionError,
    CaptionModelError,
    ImageChangedError,
    MissingCaptionError,
    ModelNotFoundError,
    StaleCaptionError,
)
from trajprep.captioning.table import caption_for, caption_table, load_captions, scene_captions

__all__ = [
    "CaptionError",
    "CaptionModelError",
    "ImageChangedError",
    "MissingCaptionError",
    "ModelNotFoundError",
    "StaleCaptionError",
    "caption_for",
    "caption_table",
    "load_captions",
    "scene_captions",
]
