"""The paper's tokenizer comparison: vocabulary size, mixed entries, clarity, coverage, tokens per
sentence and ROUGE-1 of the round trip, measured on a set of evaluation sentences.

Definitions (the paper gives names, not formulas; these are ours):

- ``mixed``: vocabulary entries holding a letter and a digit; ``clarity`` = % of entries that
  are not mixed; ``number_mixed``: entries holding a digit and any non-number character
  (bracket, comma, letter; the leading ``▁`` aside), the stricter rule the numeric pre-split enforces;
- ``coverage``: % of the sentences' non-space characters that land in a known token (not ``<unk>``);
- ``input_tokens`` / ``output_tokens``: mean tokens per ``observation`` / ``forecast``, ``</s>`` excluded;
- ``rouge1``: mean unigram F1 between each sentence and the decode of its ids (whitespace-separated
  words, multiset overlap; the paper used the ``evaluate`` package, with stemming and nltk sentence
  splitting, on model outputs); ``exact_decode``: % of sentences that decode to themselves.
"""

from __future__ import annotations

import bisect
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tokenizers import Tokenizer

from trajprep.tokenizer.corpus import iter_sentences
from trajprep.tokenizer.hf import UNK_ID
from trajprep.tokenizer.pretokenize import NUMBER, mixes_letters_and_digits, mixes_number_and_other

TABLE_COLUMNS = (
    ("model", "model", "{}"),
    ("vocab_size", "vocab", "{:d}"),
    ("mixed", "mixed", "{:d}"),
    ("clarity", "clarity %", "{:.2f}"),
    ("number_mixed", "num+other", "{:d}"),
    ("coverage", "coverage %", "{:.2f}"),
    ("input_tokens", "in tok", "{:.1f}"),
    ("output_tokens", "out tok", "{:.1f}"),
    ("rouge1", "ROUGE-1", "{:.4f}"),
    ("exact_decode", "exact %", "{:.2f}"),
)


def load_eval_sentences(path: Path, limit: int | None = None) -> tuple[list[str], list[str]]:
    """Prompts and answers of the first ``limit`` records (all when ``None``) of a corpus file."""
    inputs, outputs = [], []
    for observation, forecast in iter_sentences(Path(path), limit):
        inputs.append(observation)
        outputs.append(forecast)
    return inputs, outputs


def rouge1(reference: str, candidate: str) -> float:
    """Unigram F1 over whitespace-separated words (1.0 when both are empty).

    >>> rouge1("a b c", "a b d")
    0.6666666666666666
    """
    ref, cand = reference.split(), candidate.split()
    if not ref and not cand:
        return 1.0
    if not ref or not cand:
        return 0.0
    overlap = sum((Counter(ref) & Counter(cand)).values())
    if overlap == 0:
        return 0.0
    precision, recall = overlap / len(cand), overlap / len(ref)
    return 2 * precision * recall / (precision + recall)


def vocabulary_stats(tokenizer: Tokenizer) -> dict[str, object]:
    """Size, mixed entries and clarity of the vocabulary (special tokens count in the size only)."""
    vocab = tokenizer.get_vocab(with_added_tokens=True)
    special = {t.content for t in tokenizer.get_added_tokens_decoder().values() if t.special}
    return entry_stats([token for token in vocab if token not in special], len(vocab))


def entry_stats(entries: list[str], size: int) -> dict[str, object]:
    """Mixed entries and clarity of a vocabulary of ``size`` whose non-special entries are ``entries``
    (as text: sentencepiece pieces with their ``▁``, or the decoded text of other tokenizers' tokens)."""
    mixed = sum(mixes_letters_and_digits(t) for t in entries)
    number_mixed = sum(mixes_number_and_other(t) for t in entries)
    return {
        "vocab_size": size,
        "mixed": mixed,
        "clarity": round(100.0 * (1 - mixed / size), 4) if size else 0.0,
        "number_mixed": number_mixed,
        "number_mixed_examples": sorted(t for t in entries if mixes_number_and_other(t))[:10],
    }


# (ids, offsets) of each sentence: character spans of the tokens, or None where the tokenizer gives none
Encoded = tuple[list[int], list[tuple[int, int]] | None]


@dataclass
class SentenceStats:
    """What one set of sentences (prompts or answers) gave."""

    sentences: int = 0
    tokens: int = 0
    unknown: int = 0            # characters inside an unknown token (None: no offsets to tell)
    chars: int = 0              # non-space characters
    rouge: float = 0.0          # summed ROUGE-1 of the round trips
    exact: int = 0              # sentences decoded to themselves
    numbers: int = 0            # numbers (-?D+(.D+)?) in the sentences
    number_tokens: int = 0      # tokens overlapping a number, summed over the numbers
    mixed_tokens: int = 0       # tokens whose text holds a digit and a character that is not part of a number
    offsets: bool = True        # every sentence came with offsets

    @property
    def mean(self) -> float:
        return self.tokens / self.sentences if self.sentences else 0.0


def sentence_stats(
    sentences: list[str], encode: Callable[[list[str]], list[Encoded]], decode: Callable[[list[list[int]]], list[str]],
    unk_id: int | None,
) -> SentenceStats:
    """Tokens, unknown characters, round trip and number splits of ``sentences``, through any tokenizer's
    ``encode`` (special tokens left out) and ``decode`` (special tokens skipped)."""
    stats = SentenceStats(sentences=len(sentences))
    if not sentences:
        return stats
    encodings = encode(sentences)
    decoded = decode([ids for ids, _ in encodings])
    mixed: dict[str, bool] = {}  # token text -> mixes a number with other characters (~10^3 distinct texts)
    for sentence, (ids, offsets), text in zip(sentences, encodings, decoded):
        stats.tokens += len(ids)
        stats.chars += len(sentence) - sentence.count(" ")
        if offsets is None:
            stats.offsets = False
        else:
            if unk_id is not None:
                for token_id, (start, end) in zip(ids, offsets):
                    if token_id == unk_id:
                        stats.unknown += end - start - sentence.count(" ", start, end)
            _number_splits(sentence, offsets, stats, mixed)
        if text == sentence:
            stats.exact += 1
            stats.rouge += 1.0
        else:
            stats.rouge += rouge1(sentence, text)
    return stats


def _number_splits(sentence: str, offsets: list[tuple[int, int]], stats: SentenceStats, mixed: dict[str, bool] | None = None) -> None:
    """Count the tokens each number of ``sentence`` is cut into, and the tokens that join a digit
    with a bracket, comma, letter, ... (their text from the offsets, blanks aside). ``mixed``: the
    verdicts of token texts seen before (the same few texts recur millions of times: a dict lookup
    instead of a character scan each, 2/3 of ``tokenizer train``'s time after counting)."""
    spans = [(s, e) for s, e in offsets if e > s]
    seen = {} if mixed is None else mixed
    for start, end in spans:
        piece = sentence[start:end]
        verdict = seen.get(piece)
        if verdict is None:
            verdict = seen[piece] = mixes_number_and_other(piece.strip())
        stats.mixed_tokens += verdict
    starts = [s for s, _ in spans]  # tokens come in text order
    for match in NUMBER.finditer(sentence):
        a, b = match.span()
        stats.numbers += 1
        i = max(bisect.bisect_right(starts, a) - 1, 0)
        while i < len(spans) and spans[i][0] < b:
            stats.number_tokens += spans[i][1] > a
            i += 1


def _row(vocab: dict[str, object], inputs: SentenceStats, outputs: SentenceStats, example: dict | None) -> dict[str, object]:
    n = inputs.sentences + outputs.sentences
    chars = inputs.chars + outputs.chars
    known_offsets = inputs.offsets and outputs.offsets
    row = dict(vocab)
    row.update(
        {
            "example": example,
            "sentences": n,
            "coverage": round(100.0 * (1 - (inputs.unknown + outputs.unknown) / chars), 4) if chars and known_offsets else None,
            "input_tokens": round(inputs.mean, 3) if inputs.sentences else None,
            "output_tokens": round(outputs.mean, 3) if outputs.sentences else None,
            "rouge1": round((inputs.rouge + outputs.rouge) / n, 6) if n else None,
            "exact_decode": round(100.0 * (inputs.exact + outputs.exact) / n, 4) if n else None,
        }
    )
    return row


def evaluate_tokenizer(tokenizer: Tokenizer, inputs: list[str], outputs: list[str]) -> dict[str, object]:
    """The report row of ``tokenizer`` on prompts ``inputs`` and answers ``outputs`` (the row
    ``tokenizer train`` saves in ``tokenizer_report.json``)."""

    def encode(batch: list[str]) -> list[Encoded]:
        return [(e.ids, e.offsets) for e in tokenizer.encode_batch(batch, add_special_tokens=False)]

    def decode(ids: list[list[int]]) -> list[str]:
        return tokenizer.decode_batch(ids, skip_special_tokens=True)

    example = outputs[0] if outputs else (inputs[0] if inputs else None)
    shown = None if example is None else {"text": example, "tokens": tokenizer.encode(example, add_special_tokens=False).tokens}
    return _row(vocabulary_stats(tokenizer), sentence_stats(inputs, encode, decode, UNK_ID),
                sentence_stats(outputs, encode, decode, UNK_ID), shown)


def format_table(rows: list[dict[str, object]], columns: tuple[tuple[str, str, str], ...] = TABLE_COLUMNS) -> str:
    """The report rows as a fixed-width text table (missing values as ``-``)."""
    header = [title for _, title, _ in columns]
    body = []
    for row in rows:
        cells = []
        for key, _, fmt in columns:
            value = row.get(key)
            cells.append("-" if value is None else fmt.format(value))
        body.append(cells)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))) for cells in [header, *body]]
    return "\n".join(lines)
