"""What identifies a caption: image content, model, revision, prompt and generation settings.

>>> key = CaptionKey("ab" * 32, "Salesforce/blip2-opt-6.7b")
>>> key.settings, key.prompt, key.revision
('{}', '', '')
>>> len(key.digest)
64
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

DEFAULT_MODEL = "Salesforce/blip2-opt-6.7b"


@dataclass(frozen=True)
class GenerationSettings:
    """Generation options passed to ``model.generate``; ``None`` leaves the checkpoint's own default.

    Only deterministic decoding (greedy or beam search) is offered: a sampled caption would not be a
    function of its key, so caching it would be wrong.

    >>> GenerationSettings().to_json()
    '{}'
    >>> GenerationSettings(max_new_tokens=30, num_beams=3).to_json()
    '{"max_new_tokens":30,"num_beams":3}'
    """

    max_new_tokens: int | None = None
    min_new_tokens: int | None = None
    num_beams: int | None = None
    length_penalty: float | None = None
    repetition_penalty: float | None = None
    no_repeat_ngram_size: int | None = None

    def to_kwargs(self) -> dict[str, int | float]:
        """The explicitly set options, as ``generate`` keyword arguments."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    def to_json(self) -> str:
        """Canonical JSON of the explicit options (the form stored in the cache and in the key)."""
        return json.dumps(self.to_kwargs(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "GenerationSettings":
        values = json.loads(text)
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown generation settings {sorted(unknown)}")
        return cls(**values)


def model_identity(model: str) -> str:
    """The name a model has in cache keys: a hub id as written, a local directory as an absolute path.

    A string that exists as a directory, or starts like a path (``/``, ``./``, ``../``, ``~``), is a local
    directory — even when it no longer exists, so a full cache hit never needs the weights.

    >>> model_identity("Salesforce/blip2-opt-6.7b")
    'Salesforce/blip2-opt-6.7b'
    >>> model_identity("/models/blip2")
    '/models/blip2'
    """
    if is_local_model(model):
        return str(Path(model).expanduser().resolve())
    return model


def is_local_model(model: str) -> bool:
    return Path(model).expanduser().is_dir() or model.startswith(("/", "./", "../", "~", "." + os.sep))


@dataclass(frozen=True)
class CaptionKey:
    """The cache key of one caption. ``model`` is :func:`model_identity`; empty strings mean "none"."""

    image_sha256: str
    model: str
    revision: str = ""
    prompt: str = ""
    settings: str = "{}"

    @property
    def digest(self) -> str:
        """sha256 of the canonical JSON of all five fields."""
        canonical = json.dumps(asdict(self), sort_keys=True, separators=(",", ":"), ensure_ascii=False)
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()
