"""Find a checkpoint without hanging and without torch: a local directory, the HF cache, or the hub.

Kept apart from :mod:`captions.model` so a missing model is reported in a fraction of a second,
before torch and transformers are imported.

>>> locate_model("/no/such/dir")
Traceback (most recent call last):
...
captions.errors.ModelNotFoundError: --model /no/such/dir: no such directory (/no/such/dir); pass a directory holding config.json and the weights, or a hub id
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from captions.errors import CaptionModelError, ModelNotFoundError
from captions.keys import is_local_model


def _env_offline() -> bool:
    return any(os.environ.get(v, "").lower() in ("1", "true", "yes", "on") for v in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE"))


@dataclass(frozen=True)
class ModelLocation:
    """What to hand ``from_pretrained``: a directory or hub id, whether to stay off the network, the commit."""

    source: str
    local_files_only: bool
    commit: str | None


def how_to_fix(model: str) -> str:
    name = model.rstrip("/").split("/")[-1]
    return (
        f"download it where there is network (`hf download {model} --local-dir {name}`), copy the folder "
        f"here and pass `--model /path/to/{name}`, or point HF_HOME at a Hugging Face cache that holds it"
    )


def locate_model(model: str, revision: str | None = None) -> ModelLocation:
    """Find a checkpoint without hanging: a local directory, else the HF cache, else the hub if reachable.

    Everything found locally is loaded with ``local_files_only=True``, so no network call is made; the hub
    is asked (with a short timeout) only when the checkpoint is not on disk and ``HF_HUB_OFFLINE`` is unset.
    """
    if is_local_model(model):
        path = Path(model).expanduser()
        if revision:
            raise CaptionModelError(f"--revision {revision}: only applies to a hub id, not to the local directory {path}")
        if not path.is_dir():
            raise ModelNotFoundError(f"--model {model}: no such directory ({path.resolve()}); pass a directory holding config.json and the weights, or a hub id")
        if not (path / "config.json").is_file():
            raise ModelNotFoundError(f"--model {model}: {path.resolve()} has no config.json (not a saved transformers checkpoint)")
        return ModelLocation(str(path), True, None)

    from huggingface_hub import HfApi, constants, try_to_load_from_cache
    from huggingface_hub.errors import HFValidationError, RepositoryNotFoundError, RevisionNotFoundError

    try:
        cached = try_to_load_from_cache(model, "config.json", revision=revision)
    except HFValidationError as exc:
        raise ModelNotFoundError(f"--model {model}: not a local directory and not a valid hub id ({exc})") from exc
    if isinstance(cached, str):
        return ModelLocation(model, True, Path(cached).parent.name)
    cache_dir = Path(constants.HF_HUB_CACHE) / f"models--{model.replace('/', '--')}"
    looked = f"looked in: ./{model} (no such directory); the Hugging Face cache {cache_dir} (not there)"
    if _env_offline():
        raise ModelNotFoundError(f"model {model!r} not found; {looked}; the hub was not asked (HF_HUB_OFFLINE is set). To fix: {how_to_fix(model)}")
    try:
        info = HfApi().model_info(model, revision=revision, timeout=10)
    except (RepositoryNotFoundError, RevisionNotFoundError) as exc:
        raise ModelNotFoundError(f"model {model!r} (revision {revision or 'main'}) is not on the hub ({type(exc).__name__}); {looked}") from exc
    except Exception as exc:  # no network: DNS, connect timeout, proxy refusal all surface differently
        raise ModelNotFoundError(
            f"model {model!r} not found; {looked}; the hub is unreachable ({type(exc).__name__}: {exc}). To fix: {how_to_fix(model)}"
        ) from exc
    return ModelLocation(model, False, info.sha)
