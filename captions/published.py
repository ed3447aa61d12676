"""The captions published with the paper (``eth-ucy/image/<group>_caption*.txt``) and caption files in general.

A scene image ``<prefix>reference.<ext>`` has its caption files beside it: ``<prefix>caption.txt``
(BLIP-2) and ``<prefix>caption_<captioner>.txt`` (the other captioners). The ETH/UCY benchmark ships all
four for its five image groups.

>>> caption_file(Path("eth-ucy/image/seq_eth_reference.png"), "chatgpt4").as_posix()
'eth-ucy/image/seq_eth_caption_chatgpt4.txt'
>>> caption_file(Path("sdd/reference/gates/video2/reference.jpg"), "blip2").as_posix()
'sdd/reference/gates/video2/caption.txt'
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from captions.errors import MissingCaptionError
from captions.keys import DEFAULT_MODEL, CaptionKey
from trajprep.paths import sha256_file

# --source value -> (caption file suffix, model name in the cache key). BLIP-2 captions can also be
# computed (any checkpoint, see captions.model); the other three exist only as published text.
SOURCES: dict[str, tuple[str, str]] = {
    "blip2": ("caption.txt", DEFAULT_MODEL),
    "chatgpt4": ("caption_chatgpt4.txt", "chatgpt4"),
    "minigpt2": ("caption_minigpt2.txt", "minigpt2"),
    "minigpt4": ("caption_minigpt4.txt", "minigpt4"),
}
COMPUTABLE = "blip2"
REFERENCE_STEM = "reference"
ETH_UCY_IMAGES = "eth-ucy/image"


def check_source(source: str) -> None:
    if source not in SOURCES:
        raise MissingCaptionError(f"unknown caption source {source!r}; choose from {', '.join(SOURCES)}")


def caption_file(image_path: Path, source: str = COMPUTABLE) -> Path:
    """The caption file of ``source`` that belongs to the scene image ``image_path``."""
    check_source(source)
    stem = image_path.stem
    prefix = stem[: -len(REFERENCE_STEM)] if stem.endswith(REFERENCE_STEM) else f"{stem}_"
    return image_path.with_name(prefix + SOURCES[source][0])


def read_caption_file(path: Path) -> str:
    """The caption text exactly as the paper's dataloader reads it (``open(path).read()``).

    No stripping and no added period: the published BLIP-2 files already end with one and have no
    trailing newline, and the prompts must match the paper byte for byte. Python's text mode turns the
    CRLF line ends of the chatgpt4/minigpt files into ``\\n``, as it did for the paper.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissingCaptionError(f"{path}: caption file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissingCaptionError(f"{path}: unreadable caption file ({exc})") from exc
    if not text.strip():
        raise MissingCaptionError(f"{path}: empty caption file")
    return text


@dataclass(frozen=True)
class PublishedCaption:
    """One published caption: which image (by content) and captioner, and the text."""

    key: CaptionKey
    source_name: str       # blip2, chatgpt4, minigpt2, minigpt4
    caption: str
    image_path: Path
    caption_path: Path


def published_captions(data_root: Path) -> list[PublishedCaption]:
    """Every published caption under ``data_root/eth-ucy/image`` (empty when the folder is absent).

    Keyed like a computed caption with default settings and no prompt: the BLIP-2 texts were made by
    ``Salesforce/blip2-opt-6.7b`` with ``model.generate(**inputs)`` (the checkpoint's defaults), so a
    default ``trajprep caption`` run finds them instead of recomputing.
    """
    folder = Path(data_root) / ETH_UCY_IMAGES
    if not folder.is_dir():
        return []
    found: list[PublishedCaption] = []
    for image in sorted(folder.glob(f"*_{REFERENCE_STEM}.png")):
        digest = None
        for source, (_, model) in SOURCES.items():
            path = caption_file(image, source)
            if not path.is_file():
                continue
            digest = digest or sha256_file(image)
            found.append(PublishedCaption(CaptionKey(digest, model), source, read_caption_file(path), image, path))
    return found
