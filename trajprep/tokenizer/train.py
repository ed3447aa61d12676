"""Train the numeric tokenizer (and the paper's comparison types) from one counting pass.

The paper (``InhwanBae/LMTrajectory`` ``utils/tokenizer.py``) writes every ``observation`` and
``forecast`` of ``<fold>-train-8-12-<metric>-multimodal.json`` to a text file and calls
``SentencePieceTrainer.train(vocab_size=1224, model_type=…, character_coverage=1.0,
pad_id=0, bos_id=1, eos_id=2, unk_id=3, control_symbols="[PAD],[UNK],[CLS],[SEP],[MASK]",
train_extremely_large_corpus=True)``. We train on the same sentences with the same trainer and
vocabulary size, through a piece-frequency table (:mod:`trajprep.tokenizer.counting`), and differ
on purpose in (see docs/tokenizer.md):

- ids: ``<pad>`` 0, ``</s>`` 1, ``<unk>`` 2, no ``<s>`` and no control symbols: the layout a T5
  model expects (the paper's ids put ``<s>`` where T5 has ``</s>``);
- the numeric pre-split (bpe, unigram; :mod:`trajprep.tokenizer.pretokenize`);
- normalization rule ``identity`` instead of ``nmt_nfkc`` (no effect on the corpus' ASCII text,
  and it lets ``tokenizer.json`` match the model exactly);
- ``hard_vocab_limit=False``: a corpus too small for the requested size yields a smaller
  vocabulary instead of an error (the size reached is in the report).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import sentencepiece as spm

from trajprep.errors import TrajprepError
from trajprep.outputs import Others, OutputDir
from trajprep.tokenizer import hf
from trajprep.tokenizer.corpus import corpus_file_name, find_corpus_file, training_files
from trajprep.tokenizer.counting import PieceCounts, count_pieces
from trajprep.tokenizer.options import MODEL_TYPES, REPORT_FILE, TrainOptions
from trajprep.tokenizer.pretokenize import DELIMITER, WORD_BOUNDARY, mark_boundaries, split_numbers


class TokenizerTrainError(TrajprepError):
    """sentencepiece refused the training data or options."""


@dataclass
class TrainResult:
    """Counting statistics, the written directories and their reports."""

    counts: PieceCounts
    directories: dict[str, Path] = field(default_factory=dict)
    reports: dict[str, dict[str, object]] = field(default_factory=dict)
    others: Others = Others()  # files of other selections in the directory: kept, or removed (prune)


def sentencepiece_options(model_type: str, options: TrainOptions) -> dict[str, object]:
    """Trainer arguments (besides the input) for ``model_type``."""
    if model_type not in MODEL_TYPES:
        raise TokenizerTrainError(f"unknown tokenizer model {model_type!r} (choose from {', '.join(MODEL_TYPES)})")
    spec: dict[str, object] = {
        "model_type": model_type,
        "vocab_size": options.vocab_size,
        "character_coverage": 1.0,
        "pad_id": hf.PAD_ID,
        "eos_id": hf.EOS_ID,
        "unk_id": hf.UNK_ID,
        "bos_id": -1,
        "pad_piece": hf.PAD,
        "eos_piece": hf.EOS,
        "unk_piece": hf.UNK,
        "normalization_rule_name": "identity",
        "hard_vocab_limit": False,
        # One thread: the unigram EM sums in thread-sized blocks, so the thread count would change
        # the float scores. Training on ~10^5 distinct pieces takes seconds anyway.
        "num_threads": 1,
        "max_sentence_length": 1 << 16,
        "minloglevel": 2,
    }
    if options.numeric_split and model_type in ("bpe", "unigram"):
        spec["pretokenization_delimiter"] = DELIMITER
    return spec


def training_table(counts: dict[str, int], model_type: str, options: TrainOptions) -> str:
    """The ``input_format=tsv`` text: one ``piece<TAB>count`` line per distinct piece, in sorted order,
    with the pre-split boundaries marked when the model uses them."""
    split = options.numeric_split and model_type in ("bpe", "unigram")
    lines = []
    for piece in sorted(counts):
        try:
            text = mark_boundaries(piece) if split else piece
        except ValueError as exc:
            raise TokenizerTrainError(str(exc)) from None
        lines.append(f"{text}\t{counts[piece]}\n")
    return "".join(lines)


def unigram_seeds(counts: dict[str, int], options: TrainOptions, max_length: int = 16, limit: int = 1_000_000) -> list[tuple[str, int]]:
    """Seed pieces for unigram EM, computed from the piece counts: every substring (2 to
    ``max_length`` characters, inside one pre-token, ``▁`` only first, letters not mixed with
    other characters) that occurs at least twice and is right-maximal (followed by two different
    characters or the pre-token's end), scored occurrences × length; the best ``limit``.

    This is the rule sentencepiece applies to the suffix array of the raw text. Left to itself on
    ``tsv`` input, sentencepiece 0.2.x rebuilds that text by repeating every piece by its count
    (~7 GB of characters for a fold: ~7 GB of memory, ~15 minutes), which is what the piece
    counts are there to avoid.
    """
    occurrences: Counter[str] = Counter()
    followers: dict[str, set[str | None]] = {}
    for piece, count in counts.items():
        parts = split_numbers(piece) if options.numeric_split else [piece]
        parts[0] = WORD_BOUNDARY + parts[0]
        for part in parts:
            n = len(part)
            for i in range(n):
                for j in range(i + 2, min(n, i + max_length) + 1):
                    sub = part[i:j]
                    if WORD_BOUNDARY in sub[1:]:
                        break
                    occurrences[sub] += count
                    after = followers.setdefault(sub, set())
                    if len(after) < 2:
                        after.add(part[j] if j < n else None)

    def valid(sub: str) -> bool:
        body = sub[1:] if sub[0] == WORD_BOUNDARY else sub
        return len({c.isalpha() for c in body}) <= 1

    seeds = [
        (sub, freq * len(sub)) for sub, freq in occurrences.items()
        if freq >= 2 and len(followers[sub]) >= 2 and valid(sub)
    ]
    seeds.sort(key=lambda item: (-item[1], item[0]))
    return seeds[:limit]


def train_sentencepiece(counts: dict[str, int], model_type: str, options: TrainOptions) -> bytes:
    """A serialized sentencepiece model trained on the piece frequencies ``counts``."""
    if not counts:
        raise TokenizerTrainError("no text to train on (the corpus has no prompt/answer text)")
    spec = sentencepiece_options(model_type, options)
    with tempfile.TemporaryDirectory(prefix="trajprep-spm-") as tmp:
        table = Path(tmp) / "pieces.tsv"
        table.write_text(training_table(counts, model_type, options), encoding="utf-8")
        if model_type == "unigram":
            seeds = Path(tmp) / "seeds.tsv"
            seeds.write_text("".join(f"{p}\t{s}\n" for p, s in unigram_seeds(counts, options)), encoding="utf-8")
            spec["seed_sentencepieces_file"] = str(seeds)
        model = io.BytesIO()
        try:
            spm.SentencePieceTrainer.train(input=str(table), input_format="tsv", model_writer=model, **spec)
        except RuntimeError as exc:
            raise TokenizerTrainError(f"sentencepiece ({model_type}): {exc}") from None
        # sentencepiece records its input paths in the model: drop the random temporary directory
        # so that the same counts always give the same bytes
        return strip_trainer_paths(model.getvalue(), (tmp + "/").encode())


def _varint(data: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        byte = data[i]
        value |= (byte & 0x7F) << shift
        i += 1
        if byte < 0x80:
            return value, i
        shift += 7


def _encode_varint(value: int) -> bytes:
    out = bytearray()
    while True:
        out.append((value & 0x7F) | (0x80 if value > 0x7F else 0))
        value >>= 7
        if not value:
            return bytes(out)


def _fields(data: bytes) -> list[tuple[int, int, bytes]]:
    """(field number, wire type, raw value bytes) of a serialized protobuf message."""
    out, i = [], 0
    while i < len(data):
        tag, i = _varint(data, i)
        number, wire = tag >> 3, tag & 7
        if wire == 0:
            _, j = _varint(data, i)
        elif wire == 1:
            j = i + 8
        elif wire == 2:
            length, i = _varint(data, i)
            j = i + length
        elif wire == 5:
            j = i + 4
        else:
            raise TokenizerTrainError(f"unexpected protobuf wire type {wire} in the sentencepiece model")
        out.append((number, wire, data[i:j]))
        i = j
    return out


def _message(fields: list[tuple[int, int, bytes]]) -> bytes:
    parts = []
    for number, wire, value in fields:
        parts.append(_encode_varint(number << 3 | wire))
        if wire == 2:
            parts.append(_encode_varint(len(value)))
        parts.append(value)
    return b"".join(parts)


TRAINER_SPEC_FIELD = 2  # ModelProto.trainer_spec (sentencepiece_model.proto)


def strip_trainer_paths(model: bytes, prefix: bytes) -> bytes:
    """``model`` with ``prefix`` removed from the string fields of its trainer spec (the input and
    seed file paths), re-encoded; pieces and normalizer untouched."""
    fields = _fields(model)
    for k, (number, wire, value) in enumerate(fields):
        if number == TRAINER_SPEC_FIELD and wire == 2:
            spec = [(n, w, v[len(prefix):] if w == 2 and v.startswith(prefix) else v) for n, w, v in _fields(value)]
            fields[k] = (number, wire, _message(spec))
    return _message(fields)


def evaluation_file(corpus_dir: Path, fold: str, options: TrainOptions) -> Path | None:
    """The fold's test file (``<fold>-test-8-12-<metric>-multimodal.json``) when the corpus has it."""
    return find_corpus_file(Path(corpus_dir), corpus_file_name(fold, "test", options.metric, "multimodal"))


def train_tokenizers(
    corpus_dir: Path,
    fold: str,
    out: Path,
    model_types: list[str],
    options: TrainOptions = TrainOptions(),
    *,
    workers: int | None = None,
    progress: bool = False,
    evaluate: bool = True,
    eval_file: Path | None = None,
    eval_limit: int = 20_000,
    prune: bool = False,
) -> TrainResult:
    """Count the fold's training text once, then train and write one tokenizer per model type.

    One type: ``out`` is the tokenizer directory. Several: ``out/<type>/`` each, plus
    ``out/tokenizer_report.json`` with every row. ``out`` is an owned output directory
    (:class:`~trajprep.outputs.OutputDir`): each model's files are written durably, all complete
    before any is renamed, its report last; files trajprep did not write are never touched.
    Re-training a slot (the top, or ``out/<type>/``) replaces its files; the other slots' files are
    kept (the top report then lists their rows too), or removed with ``prune``. A directory holds one
    tokenizer at its top or one per type in subdirectories: the other layout is refused unless ``prune``.
    """
    model_types = list(dict.fromkeys(model_types))
    for model_type in model_types:
        sentencepiece_options(model_type, options)  # validate before the long pass
    if not model_types:
        raise TokenizerTrainError("no tokenizer model type given")
    files = training_files(Path(corpus_dir), fold, options.metric, options.variant)
    with OutputDir(Path(out), "tokenizer", protected={"the corpus": Path(corpus_dir)}) as out_dir:  # refuse before the long pass
        if not prune:
            _check_layout(out_dir, len(model_types) == 1)
        return _train_all(out_dir, files, fold, model_types, options, workers, progress, evaluate, eval_file, eval_limit, Path(corpus_dir), prune)


def _check_layout(out_dir: OutputDir, single: bool) -> None:
    """Refuse to mix the two layouts: one tokenizer at the top (whose report is the top report) and
    one per type in subdirectories (with a top report of every row)."""
    owned = [r for r in out_dir.others(()) if r != REPORT_FILE]
    subdirs = sorted({r.split("/", 1)[0] + "/" for r in owned if "/" in r})
    top = [r for r in owned if "/" not in r]
    if single and subdirs:
        raise TokenizerTrainError(
            f"{out_dir.root}: holds one tokenizer per type in {', '.join(subdirs)}; one model is written at the top of its "
            "directory: choose another --out, or --prune to replace them"
        )
    if not single and top:
        raise TokenizerTrainError(
            f"{out_dir.root}: holds a tokenizer at its top ({top[0]}); several models are written into subdirectories: "
            "choose another --out, or --prune to replace it"
        )


def _train_all(
    out_dir: OutputDir, files: list[Path], fold: str, model_types: list[str], options: TrainOptions, workers: int | None,
    progress: bool, evaluate: bool, eval_file: Path | None, eval_limit: int, corpus_dir: Path, prune: bool = False,
) -> TrainResult:
    from trajprep.tokenizer.report import load_eval_sentences

    counts = count_pieces(files, workers=workers, progress=progress)
    if counts.records == 0:
        raise TokenizerTrainError(f"{files[0]}: no records")
    result = TrainResult(counts=counts)
    sentences = None
    eval_source: dict[str, object] = {}
    if evaluate:
        source = eval_file or evaluation_file(Path(corpus_dir), fold, options)
        limit = None if source is not None else eval_limit
        source = source or files[0]
        sentences = load_eval_sentences(source, limit)
        eval_source = {"file": str(source), "records": len(sentences[0]), "limit": limit}
    single = len(model_types) == 1
    mine = {REPORT_FILE}
    for model_type in model_types:
        prefix = "" if single else f"{model_type}/"
        _train_one(out_dir, prefix, model_type, counts, options, sentences, eval_source, fold, result)
        mine |= {prefix + name for name in result.reports[model_type]["files"]} | {prefix + REPORT_FILE}  # type: ignore[union-attr]
    result.others = out_dir.settle(mine, prune)
    if not single:
        rows = dict(result.reports)
        for rel in result.others.kept:  # the kept subdirectories' rows stay in the top report
            model_type, _, name = rel.partition("/")
            if name == REPORT_FILE and model_type not in rows:
                with contextlib.suppress(OSError, ValueError):
                    rows[model_type] = json.loads((out_dir.root / rel).read_text(encoding="utf-8"))
        order = sorted(rows, key=lambda t: (MODEL_TYPES.index(t) if t in MODEL_TYPES else len(MODEL_TYPES), t))
        out_dir.write_text(REPORT_FILE, json.dumps([rows[t] for t in order], indent=2) + "\n")
    return result


def _train_one(
    out_dir: OutputDir, prefix: str, model_type: str, counts: PieceCounts, options: TrainOptions,
    sentences: tuple[list[str], list[str]] | None, eval_source: dict[str, object], fold: str, result: TrainResult,
) -> None:
    """Train one model type and write its files under ``out_dir/prefix``, the report last."""
    from trajprep.tokenizer.report import evaluate_tokenizer

    started = time.perf_counter()
    proto = train_sentencepiece(counts.counts, model_type, options)
    train_seconds = time.perf_counter() - started
    target = out_dir.root / prefix if prefix else out_dir.root
    report: dict[str, object] = {
        "model": model_type,
        "fold": fold,
        "options": options.to_dict(),
        "sentencepiece": {k: v for k, v in sentencepiece_options(model_type, options).items() if k != "minloglevel"},
        "training": {
            "files": counts.files,
            "records": counts.records,
            "sentences": counts.sentences,
            "text_bytes": counts.text_bytes,
            "pieces": counts.pieces,
            "distinct_pieces": len(counts.counts),
            "count_seconds": round(counts.seconds, 3),
            "train_seconds": round(train_seconds, 3),
        },
    }
    tokenizer, files = hf.tokenizer_files(proto, model_type, hf.T5_SENTINELS if options.t5_sentinels else 0)
    if sentences is not None:
        report["evaluation"] = eval_source
        report.update(evaluate_tokenizer(tokenizer, *sentences))
    else:
        report.update(evaluate_tokenizer(tokenizer, [], []))
    # every file complete under a temporary name before any is renamed; the report goes last
    # the report records each file (size, sha256): `tokenizer check` finds a damaged one by it
    report["files"] = {name: {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()} for name, data in files.items()}
    with contextlib.ExitStack() as pending:
        for name, data in files.items():
            pending.enter_context(out_dir.atomic(prefix + name)).write_bytes(data)
    out_dir.write_text(prefix + REPORT_FILE, json.dumps(report, indent=2) + "\n")
    result.directories[model_type] = target
    result.reports[model_type] = report

