"""Tokenizer options and names, importable without loading sentencepiece or tokenizers (the CLI)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

MODEL_TYPES = ("bpe", "unigram", "char", "word")
REPORT_FILE = "tokenizer_report.json"


@dataclass(frozen=True)
class TrainOptions:
    """What shapes the vocabulary (recorded in the report)."""

    vocab_size: int = 1224
    metric: str = "meter"
    variant: str = "multimodal"
    numeric_split: bool = True

    def to_dict(self) -> dict[str, object]:
        return asdict(self)
