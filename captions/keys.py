"""What identifies a caption: image content, model, revision, prompt, generation settings, numerics, weights.

>>> key = CaptionKey("ab" * 32, "Salesforce/blip2-opt-6.7b")
>>> key.settings, key.prompt, key.revision, key.dtype, key.weights
('{}', '', '', '', '')
>>> len(key.digest)
64
>>> key.digest == CaptionKey("ab" * 32, "Salesforce/blip2-opt-6.7b", dtype="float16").digest
False
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from captions.errors import CaptionModelError

DEFAULT_MODEL = "Salesforce/blip2-opt-6.7b"
DTYPE_NAMES = ("float16", "bfloat16", "float32")
# Fields added to the key after the first release: left out of the digest while empty, so the digests
# of older cache rows and of the published texts (which have neither) stay what they were.
_LATER_FIELDS = ("dtype", "weights")
_COMMIT = re.compile(r"[0-9a-f]{40}")
# Files at least this large are weights: fingerprinted by name and size, never read (a BLIP-2 6.7b
# shard is ~10 GB: reading it would take longer than a cache hit should). Smaller files (config,
# generation config, tokenizer, processor: they decide the decoding defaults) are hashed by content.
_READ_LIMIT = 16 << 20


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


def directory_fingerprint(path: Path) -> str:
    """``files:<sha256>`` of a checkpoint directory's files: relative name and size of every file, plus
    the content of the small ones (see ``_READ_LIMIT``); hidden files and folders are skipped.

    Cheap (a ``stat`` per weights file, a few MB read) and stable under copying (no mtimes: ``cp -r``
    or ``scp`` to an offline node would change those without changing a byte). Retrained weights saved
    over the same files with the same shapes keep their sizes and so their fingerprint: save them to
    a new directory (the path is in the key too) or use ``--recompute``.
    """
    digest = hashlib.sha256()
    root = Path(path)
    for file in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = file.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue  # e.g. `hf download --local-dir`'s .cache/ bookkeeping, which changes on every download
        size = file.stat().st_size
        digest.update(f"{rel.as_posix()}\0{size}\0".encode())
        if size < _READ_LIMIT:
            digest.update(hashlib.sha256(file.read_bytes()).digest())
    return "files:" + digest.hexdigest()


def weights_revision(model: str, revision: str | None = None) -> str:
    """Which weights ``model`` names on this machine, without torch and without the network; ``""`` if unknown.

    - a Hugging Face cache snapshot directory (``.../snapshots/<commit>``) or a hub id found in the HF
      cache: the 40-hex commit (exact, free);
    - a hub id not in the cache: ``--revision`` when it is a full commit, else unknown (the hub is not
      asked: a lookup must not hang offline);
    - any other local directory: :func:`directory_fingerprint`; a directory that no longer exists: unknown.
    """
    if is_local_model(model):
        path = Path(model).expanduser().resolve()
        if not path.is_dir():
            return ""
        if path.parent.name == "snapshots" and _COMMIT.fullmatch(path.name):
            return path.name
        return directory_fingerprint(path)
    from huggingface_hub import try_to_load_from_cache
    from huggingface_hub.errors import HFValidationError

    try:
        cached = try_to_load_from_cache(model, "config.json", revision=revision)
    except HFValidationError:
        return ""  # not a valid hub id: locate_model reports that when the weights are needed
    if isinstance(cached, str):
        return Path(cached).parent.name
    return revision if revision and _COMMIT.fullmatch(revision) else ""


def resolve_dtype_name(dtype: str | None, device: str | None) -> str:
    """The dtype a caption is computed in (``auto``: float16 on CUDA, float32 elsewhere), as a name.

    Imports torch only for ``--dtype auto --device auto`` (to see whether CUDA is there); an explicit
    dtype or device needs no torch.
    """
    if dtype not in (None, "auto"):
        if dtype not in DTYPE_NAMES:
            raise CaptionModelError(f"--dtype {dtype}: choose from auto, {', '.join(DTYPE_NAMES)}")
        return dtype
    if device in (None, "auto"):
        import torch

        device = "cuda" if torch.cuda.is_available() else "cpu"
    return "float16" if device.startswith("cuda") else "float32"


@dataclass(frozen=True)
class CaptionKey:
    """The cache key of one caption. ``model`` is :func:`model_identity`; empty strings mean "none".

    ``dtype`` is the resolved dtype a computed caption was made in and ``weights`` the
    :func:`weights_revision` of its checkpoint. Both are empty for a published text: its numerics and
    weights commit were not published, and it stands for the configuration it was made with
    (see :meth:`published`).
    """

    image_sha256: str
    model: str
    revision: str = ""
    prompt: str = ""
    settings: str = "{}"
    dtype: str = ""
    weights: str = ""

    @property
    def digest(self) -> str:
        """sha256 of the canonical JSON of the fields (the later ones only when set)."""
        values = {k: v for k, v in asdict(self).items() if v or k not in _LATER_FIELDS}
        canonical = json.dumps(values, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()

    def published(self) -> "CaptionKey":
        """The key a published text for this request has: the same, without dtype and weights."""
        return replace(self, dtype="", weights="")
