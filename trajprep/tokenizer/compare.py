"""The paper's tokenizer figures for *any* Hugging Face tokenizer directory (``trajprep tokenizer report``).

A user choosing a base model for the chat corpus wants to know, before training, what its tokenizer
makes of the corpus: how many tokens a prompt and an answer cost, whether numbers come out as
clean pieces or glued to brackets and commas, and whether decoding gives the text back. This module
loads a directory with ``AutoTokenizer.from_pretrained(dir, local_files_only=True)`` (the path a
trainer takes; no hub access, no remote code) and measures the same row as
:func:`trajprep.tokenizer.report.evaluate_tokenizer` — computed by the same code — plus:

- ``number_tokens``: mean tokens a number (``-?D+(.D+)?``) of the sentences is cut into (1.0: every
  number one token; single-digit tokenizers give ~4 for ``-0.18``);
- ``mixed_use``: % of the sentences' tokens that hold a digit and a character that is not part of a
  number (``(4``, ``.87,``): how cleanly numbers split from punctuation *in use*, where
  ``number_mixed`` counts vocabulary entries (a 150k vocabulary may hold many it never uses here).

Vocabulary entries are judged by their decoded text (``convert_tokens_to_string``, leading spaces
dropped as the rules drop ``▁``), so a byte-level ``Ġ(4`` is ``(4`` and sentencepiece's ``▁4.87`` is ``4.87`` (the example tokenisation shows the raw tokens). Decoding is the tokenizer's own
``batch_decode(ids, skip_special_tokens=True)`` with its configured space clean-up: what a serving
engine hands back. Coverage, ``number_tokens`` and ``mixed_use`` need character offsets (a fast
tokenizer); a slow-only one reports them as ``None``.
"""

from __future__ import annotations

import json
from pathlib import Path

from trajprep.errors import MissingInputError, TrajprepError
from trajprep.tokenizer.options import REPORT_FILE
from trajprep.tokenizer.report import TABLE_COLUMNS, Encoded, SentenceStats, _row, entry_stats, sentence_stats

COMPARE_COLUMNS = (
    *TABLE_COLUMNS,
    ("number_tokens", "tok/number", "{:.2f}"),
    ("mixed_use", "mixed use %", "{:.2f}"),
)


class TokenizerDirError(TrajprepError):
    """A directory that ``AutoTokenizer`` cannot load."""


def load_tokenizer_dir(directory: Path):
    """``AutoTokenizer.from_pretrained(directory)`` from local files only (no hub, no remote code)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise MissingInputError(directory, "tokenizer directory (a Hugging Face tokenizer saved with save_pretrained)")
    from transformers import AutoTokenizer

    try:
        return AutoTokenizer.from_pretrained(str(directory), local_files_only=True, trust_remote_code=False)
    except Exception as exc:  # transformers raises OSError, ValueError, KeyError, ... for a directory it cannot read
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TokenizerDirError(f"{directory}: AutoTokenizer cannot load it ({type(exc).__name__}: {first[:300]})") from None


def model_name(directory: Path) -> str:
    """The row's name: the model type trajprep recorded (``bpe``, ...), else the directory's name."""
    saved = Path(directory) / REPORT_FILE
    if saved.is_file():
        try:
            report = json.loads(saved.read_text(encoding="utf-8"))
            if isinstance(report, dict) and report.get("model"):
                return str(report["model"])
        except (OSError, ValueError):
            pass
    return Path(directory).resolve().name


def vocabulary_entries(tokenizer) -> tuple[list[str], int]:
    """The decoded text of every non-special vocabulary entry, and the vocabulary's size (added tokens included)."""
    vocab = tokenizer.get_vocab()
    special = set(tokenizer.all_special_tokens)
    entries = []
    for token in vocab:
        if token in special:
            continue
        try:
            # a leading space is the word-boundary mark (byte-level Ġ), which the rules ignore as they ignore ▁
            entries.append(tokenizer.convert_tokens_to_string([token]).lstrip(" "))
        except Exception:  # a tokenizer whose decoder refuses a lone piece: judge the raw entry
            entries.append(token)
    return entries, len(tokenizer)


def measure_tokenizer(tokenizer, inputs: list[str], outputs: list[str]) -> dict[str, object]:
    """The report row of a Hugging Face tokenizer on prompts ``inputs`` and answers ``outputs``."""
    fast = bool(getattr(tokenizer, "is_fast", False))

    def encode(batch: list[str]) -> list[Encoded]:
        out: list[Encoded] = []
        for start in range(0, len(batch), 256):  # bounded memory on a large evaluation set
            part = batch[start:start + 256]
            if fast:
                enc = tokenizer(part, add_special_tokens=False, return_offsets_mapping=True)
                out += [(list(ids), [tuple(o) for o in offs]) for ids, offs in zip(enc["input_ids"], enc["offset_mapping"])]
            else:
                enc = tokenizer(part, add_special_tokens=False)
                out += [(list(ids), None) for ids in enc["input_ids"]]
        return out

    def decode(ids: list[list[int]]) -> list[str]:
        return tokenizer.batch_decode(ids, skip_special_tokens=True)

    unk = tokenizer.unk_token_id
    ins = sentence_stats(inputs, encode, decode, unk)
    outs = sentence_stats(outputs, encode, decode, unk)
    example = outputs[0] if outputs else (inputs[0] if inputs else None)
    shown = None if example is None else {"text": example, "tokens": tokenizer.tokenize(example, add_special_tokens=False)}
    entries, size = vocabulary_entries(tokenizer)
    row = _row(entry_stats(entries, size), ins, outs, shown)
    row.update(_number_figures(ins, outs))
    row["tokenizer_class"] = type(tokenizer).__name__
    return row


def _number_figures(*parts: SentenceStats) -> dict[str, float | None]:
    if not all(p.offsets for p in parts):
        return {"number_tokens": None, "mixed_use": None}
    numbers = sum(p.numbers for p in parts)
    tokens = sum(p.tokens for p in parts)
    return {
        "number_tokens": round(sum(p.number_tokens for p in parts) / numbers, 4) if numbers else None,
        "mixed_use": round(100.0 * sum(p.mixed_tokens for p in parts) / tokens, 4) if tokens else None,
    }
