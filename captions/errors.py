"""Typed errors of the captions package (all :class:`trajprep.errors.TrajprepError`, so the CLI prints one line).

A missing or unreadable *image* raises trajprep's own :class:`~trajprep.errors.MissingInputError` /
:class:`~trajprep.errors.InputFormatError` (the same errors ``ingest`` raises for images).
"""

from __future__ import annotations

from trajprep.errors import TrajprepError


class CaptionError(TrajprepError):
    """Base class of the caption errors."""


class ModelNotFoundError(CaptionError):
    """The captioning checkpoint is neither a local directory, nor in the Hugging Face cache, nor downloadable."""


class CaptionModelError(CaptionError):
    """A checkpoint loaded but cannot caption correctly (inconsistent image tokens, empty output, bad option)."""


class MissingCaptionError(CaptionError):
    """A scene has no caption (no image, no caption file, no row in ``captions.parquet``, no published text)."""


class StaleCaptionError(MissingCaptionError):
    """A scene's caption was made for other image bytes than the store's image of it (a re-ingest with a
    changed image, or a published caption file beside a replaced image): ``trajprep caption`` is due."""


class ImageChangedError(CaptionError):
    """A scene image no longer has the bytes the store recorded at ingest: ``trajprep ingest`` is due
    before captioning (else the captions would describe an image the store does not hold)."""
