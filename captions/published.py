"""The captions published with the paper (``eth-ucy/image/<group>_caption*.txt``) and caption files in general.

A scene image ``<prefix>reference.<ext>`` has its caption files beside it: ``<prefix>caption.txt``
(BLIP-2) and ``<prefix>caption_<captioner>.txt`` (the other captioners). The ETH/UCY benchmark ships all
four for its five image groups.

A published caption describes the image *as published*, not whatever file sits beside it now: each
is tied to the sha256 of its group's reference image in the paper's release (:data:`PAPER_IMAGES`).
Replace ``seq_eth_reference.png`` and ``seq_eth_caption.txt`` no longer applies to it.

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

# --source value -> (caption file suffix, model name in the cache key). BLIP-2 captions can also be
# computed (any checkpoint, see captions.model); the other three exist only as published text.
SOURCES: dict[str, tuple[str, str]] = {
    "blip2": ("caption.txt", DEFAULT_MODEL),
    "chatgpt4": ("caption_chatgpt4.txt", "chatgpt4"),
    "minigpt2": ("caption_minigpt2.txt", "minigpt2"),
    "minigpt4": ("caption_minigpt4.txt", "minigpt4"),
}
COMPUTABLE = "blip2"
# sha256 of the five reference images the published captions come with (the benchmark release's
# eth-ucy/image/<group>_reference.png): a published caption applies to these bytes only.
PAPER_IMAGES: dict[str, str] = {
    "seq_eth": "be36aa27a7f9a1c0d9b00f1b989b55573d4ac8a03e05f33c0556d3835357afad",
    "seq_hotel": "501c1354ffa3c4abb0764c114661beb379fd2d44fe99211cb2b27a425ae18a9d",
    "students003": "9e236613e24dd349e87e3403db33be218db4cac59ee569ae7c39350ec1132e47",
    "crowds_zara01": "4a39d5218f4bb048d88c643cb5368459c09582d00e782f78d7b510e1a172ad4e",
    "crowds_zara02": "de0a72afc89517c941fae872085b8077939b226e4e5d188e7bae7d49b7d9b489",
}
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


def published_for(caption_path: Path, data_root: Path) -> str | None:
    """The sha256 of the image ``caption_path`` was published for, or ``None`` when it is no published
    caption file (not one of the five groups' files in ``data_root/eth-ucy/image``)."""
    caption_path = Path(caption_path)
    if caption_path.parent != Path(data_root) / ETH_UCY_IMAGES:
        return None
    for group, digest in PAPER_IMAGES.items():
        if any(caption_path.name == f"{group}_{suffix}" for suffix, _ in SOURCES.values()):
            return digest
    return None


@dataclass(frozen=True)
class PublishedCaption:
    """One published caption: which image (by content) and captioner, and the text."""

    key: CaptionKey
    source_name: str       # blip2, chatgpt4, minigpt2, minigpt4
    caption: str
    image_path: Path       # where the image it was made for is in the release (informational)
    caption_path: Path


def published_captions(data_root: Path) -> list[PublishedCaption]:
    """Every published caption under ``data_root/eth-ucy/image`` (empty when the folder is absent).

    Keyed by the image it was published for (:data:`PAPER_IMAGES`), not by the file now beside it, and
    like a computed caption with default settings and no prompt: the BLIP-2 texts were made by
    ``Salesforce/blip2-opt-6.7b`` with ``model.generate(**inputs)`` (the checkpoint's defaults), so a
    default ``trajprep caption`` run finds them instead of recomputing. Dtype and weights are left
    empty (the paper recorded neither), see :meth:`captions.keys.CaptionKey.published`.
    """
    folder = Path(data_root) / ETH_UCY_IMAGES
    if not folder.is_dir():
        return []
    found: list[PublishedCaption] = []
    for group, digest in PAPER_IMAGES.items():
        image = folder / f"{group}_{REFERENCE_STEM}.png"
        for source, (_, model) in SOURCES.items():
            path = caption_file(image, source)
            if path.is_file():
                found.append(PublishedCaption(CaptionKey(digest, model), source, read_caption_file(path), image, path))
    return found
