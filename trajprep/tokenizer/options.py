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
    # T5's 100 <extra_id_*> sentinels after the pieces (the paper's tokenizer has them; span
    # corruption pretraining needs them; LMTraj's QA fine-tuning never produces them).
    t5_sentinels: bool = False

    def to_dict(self) -> dict[str, object]:
        return asdict(self)
