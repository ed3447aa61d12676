"""A trained sentencepiece model as a Hugging Face tokenizer directory.

Written by hand from the model's pieces (no ``transformers`` converter: it needs protobuf and has no
``char``/``word`` path) so that ``tokenizer.json`` encodes exactly as the sentencepiece model does:

- normalizer: sentencepiece's ``remove_extra_whitespaces`` (strip, collapse runs of spaces), rule
  ``identity`` (no NFKC);
- then spaces become ``▁`` and one ``▁`` is prepended (``add_dummy_prefix``); pre-tokenizer
  ``Metaspace`` splits before each ``▁``; decoder ``Metaspace`` turns them back into spaces;
- model: ``bpe`` → BPE whose merges are every split of every learned piece into two vocabulary
  pieces, ranked by the piece's score (sentencepiece merges the adjacent pair whose concatenation
  scores highest; ties leftmost); ``unigram`` → Unigram with the same scores (Viterbi);
  ``char`` → BPE without merges; ``word`` → WordLevel. Unknown characters become ``<unk>``; runs
  of them fuse into one, as in sentencepiece (``word`` excepted: WordLevel gives one ``<unk>`` per
  unknown word where sentencepiece fuses a run of unknown words);
- post-processor: append ``</s>``, as ``T5Tokenizer`` does.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import sentencepiece as spm
from tokenizers import AddedToken, Regex, Tokenizer, decoders, models, normalizers, pre_tokenizers, processors

PAD, EOS, UNK = "<pad>", "</s>", "<unk>"
PAD_ID, EOS_ID, UNK_ID = 0, 1, 2
SPM_FILE = "spiece.model"  # T5Tokenizer's file name: `T5Tokenizer.from_pretrained(dir)` finds it
SPECIAL_TOKENS_MAP = {"eos_token": EOS, "unk_token": UNK, "pad_token": PAD}


@dataclass(frozen=True)
class Piece:
    """One vocabulary entry of a sentencepiece model."""

    text: str
    score: float
    special: bool   # control or unknown (never produced from plain text by sentencepiece)


def spm_pieces(model_proto: bytes) -> list[Piece]:
    """The vocabulary of a serialized sentencepiece model, in id order."""
    sp = spm.SentencePieceProcessor(model_proto=model_proto)
    return [
        Piece(sp.id_to_piece(i), float(sp.get_score(i)), bool(sp.is_control(i) or sp.is_unknown(i)))
        for i in range(sp.get_piece_size())
    ]


def _bpe_merges(pieces: list[Piece]) -> list[tuple[str, str]]:
    vocab = {p.text for p in pieces}
    ranked = sorted(
        ((i, p) for i, p in enumerate(pieces) if not p.special and len(p.text) > 1),
        key=lambda item: (-item[1].score, item[0]),
    )
    merges = []
    for _, piece in ranked:
        for cut in range(1, len(piece.text)):
            left, right = piece.text[:cut], piece.text[cut:]
            if left in vocab and right in vocab:
                merges.append((left, right))
    return merges


def build_tokenizer(model_proto: bytes, model_type: str) -> Tokenizer:
    """The ``tokenizers`` equivalent of a sentencepiece model of type ``model_type``."""
    pieces = spm_pieces(model_proto)
    if [p.text for p in pieces[:3]] != [PAD, EOS, UNK]:
        raise ValueError(f"expected {PAD}, {EOS}, {UNK} at ids 0-2, got {[p.text for p in pieces[:3]]}")
    vocab = {p.text: i for i, p in enumerate(pieces)}
    if model_type == "bpe":
        model = models.BPE(vocab=vocab, merges=_bpe_merges(pieces), unk_token=UNK, fuse_unk=True, byte_fallback=False)
    elif model_type == "char":
        model = models.BPE(vocab=vocab, merges=[], unk_token=UNK, fuse_unk=True, byte_fallback=False)
    elif model_type == "unigram":
        model = models.Unigram([(p.text, p.score) for p in pieces], unk_id=UNK_ID, byte_fallback=False)
    elif model_type == "word":
        model = models.WordLevel(vocab=vocab, unk_token=UNK)
    else:
        raise ValueError(f"unknown model type {model_type!r}")
    tokenizer = Tokenizer(model)
    # The dummy prefix is prepended in the normalizer, not by Metaspace: Metaspace skips it when the
    # text already starts with "▁", sentencepiece does not.
    tokenizer.normalizer = normalizers.Sequence(
        [
            normalizers.Replace(Regex("^ +| +$"), ""),
            normalizers.Replace(Regex(" {2,}"), " "),
            normalizers.Prepend("\u2581"),
            normalizers.Replace(" ", "\u2581"),
        ]
    )
    tokenizer.pre_tokenizer = pre_tokenizers.Metaspace(replacement="\u2581", prepend_scheme="never", split=True)
    tokenizer.decoder = decoders.Metaspace(replacement="\u2581", prepend_scheme="always", split=True)
    tokenizer.post_processor = processors.TemplateProcessing(
        single=f"$A {EOS}", pair=f"$A {EOS} $B {EOS}", special_tokens=[(EOS, EOS_ID)]
    )
    tokenizer.add_special_tokens([AddedToken(t, special=True, normalized=False) for t in (PAD, EOS, UNK)])
    return tokenizer


def tokenizer_config() -> dict[str, object]:
    """``tokenizer_config.json``: loads as ``PreTrainedTokenizerFast`` (over ``tokenizer.json``) on
    transformers 4.x and 5.x; the T5Tokenizer-only keys make ``T5Tokenizer.from_pretrained(dir)``
    (4.x) read ``spiece.model`` without extra ids and without the protobuf-only non-legacy path."""
    return {
        "tokenizer_class": "PreTrainedTokenizerFast",
        **SPECIAL_TOKENS_MAP,
        "clean_up_tokenization_spaces": False,
        "extra_ids": 0,
        "legacy": True,
        "added_tokens_decoder": {
            str(i): {"content": t, "lstrip": False, "normalized": False, "rstrip": False, "single_word": False, "special": True}
            for i, t in enumerate((PAD, EOS, UNK))
        },
    }


def write_tokenizer_dir(directory: Path, model_proto: bytes, model_type: str) -> Tokenizer:
    """Write ``tokenizer.json``, ``tokenizer_config.json``, ``special_tokens_map.json`` and
    ``spiece.model`` into ``directory`` (an existing, empty staging directory)."""
    tokenizer = build_tokenizer(model_proto, model_type)
    tokenizer.save(str(directory / "tokenizer.json"))
    (directory / "tokenizer_config.json").write_text(json.dumps(tokenizer_config(), indent=2) + "\n", encoding="utf-8")
    (directory / "special_tokens_map.json").write_text(json.dumps(SPECIAL_TOKENS_MAP, indent=2) + "\n", encoding="utf-8")
    (directory / SPM_FILE).write_bytes(model_proto)
    return tokenizer
