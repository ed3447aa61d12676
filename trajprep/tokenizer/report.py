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

from collections import Counter
from pathlib import Path

from tokenizers import Tokenizer

from trajprep.tokenizer.corpus import iter_sentences
from trajprep.tokenizer.hf import UNK_ID
from trajprep.tokenizer.pretokenize import mixes_letters_and_digits, mixes_number_and_other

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
    entries = [token for token in vocab if token not in special]
    mixed = sum(mixes_letters_and_digits(t) for t in entries)
    number_mixed = sum(mixes_number_and_other(t) for t in entries)
    size = len(vocab)
    return {
        "vocab_size": size,
        "mixed": mixed,
        "clarity": round(100.0 * (1 - mixed / size), 4) if size else 0.0,
        "number_mixed": number_mixed,
        "number_mixed_examples": sorted(t for t in entries if mixes_number_and_other(t))[:10],
    }


def _sentence_stats(tokenizer: Tokenizer, sentences: list[str]) -> tuple[float, int, int, float, int]:
    """(mean tokens, unknown chars, chars, summed ROUGE-1, exact round trips)."""
    if not sentences:
        return 0.0, 0, 0, 0.0, 0
    encodings = tokenizer.encode_batch(sentences, add_special_tokens=False)
    decoded = tokenizer.decode_batch([e.ids for e in encodings], skip_special_tokens=True)
    tokens = unknown = chars = exact = 0
    rouge = 0.0
    for sentence, encoding, text in zip(sentences, encodings, decoded):
        tokens += len(encoding.ids)
        chars += len(sentence) - sentence.count(" ")
        for token_id, (start, end) in zip(encoding.ids, encoding.offsets):
            if token_id == UNK_ID:
                unknown += end - start - sentence.count(" ", start, end)
        if text == sentence:
            exact += 1
            rouge += 1.0
        else:
            rouge += rouge1(sentence, text)
    return tokens / len(sentences), unknown, chars, rouge, exact


def evaluate_tokenizer(tokenizer: Tokenizer, inputs: list[str], outputs: list[str]) -> dict[str, object]:
    """The report row of ``tokenizer`` on prompts ``inputs`` and answers ``outputs``."""
    row = vocabulary_stats(tokenizer)
    in_mean, in_unk, in_chars, in_rouge, in_exact = _sentence_stats(tokenizer, inputs)
    out_mean, out_unk, out_chars, out_rouge, out_exact = _sentence_stats(tokenizer, outputs)
    n = len(inputs) + len(outputs)
    chars = in_chars + out_chars
    example = outputs[0] if outputs else (inputs[0] if inputs else None)
    row.update(
        {
            "example": None if example is None else {
                "text": example, "tokens": tokenizer.encode(example, add_special_tokens=False).tokens,
            },
            "sentences": n,
            "coverage": round(100.0 * (1 - (in_unk + out_unk) / chars), 4) if chars else None,
            "input_tokens": round(in_mean, 3) if inputs else None,
            "output_tokens": round(out_mean, 3) if outputs else None,
            "rouge1": round((in_rouge + out_rouge) / n, 6) if n else None,
            "exact_decode": round(100.0 * (in_exact + out_exact) / n, 4) if n else None,
        }
    )
    return row


def format_table(rows: list[dict[str, object]]) -> str:
    """The report rows as a fixed-width text table (missing values as ``-``)."""
    header = [title for _, title, _ in TABLE_COLUMNS]
    body = []
    for row in rows:
        cells = []
        for key, _, fmt in TABLE_COLUMNS:
            value = row.get(key)
            cells.append("-" if value is None else fmt.format(value))
        body.append(cells)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))) for cells in [header, *body]]
    return "\n".join(lines)
