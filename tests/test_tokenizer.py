"""`trajprep tokenizer`: exact streaming counts, training equal to whole-text training, the numeric
pre-split, the Hugging Face directory, the report, and the CLI.

Real data: the golden corpus files in ``shared/golden`` (read in place, never copied into the
repo). The real eth *training* file is not available to tests (~10 GB); where a training file is
needed, the CLI tests link the golden ``eth-test-8-12-meter-multimodal.json`` into a temporary
corpus directory under the training file's name ``eth-train-8-12-meter-multimodal.json`` (and
under its own name, so it is also the evaluation file), and the trainer tests use the golden
train-mini file (the paper's train-phase output for a small hotel fold).
"""

from __future__ import annotations

import gzip
import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import sentencepiece as spm

from trajprep.errors import InputFormatError, MissingInputError
from trajprep.tokenizer.corpus import chunk_text, fast_spans, iter_sentences, training_files
from trajprep.tokenizer.counting import count_pieces, count_pieces_simple
from trajprep.tokenizer.hf import SPM_FILE
from trajprep.tokenizer.options import MODEL_TYPES, REPORT_FILE, TrainOptions
from trajprep.tokenizer.pretokenize import mark_boundaries, mixes_letters_and_digits, mixes_number_and_other, split_numbers
from trajprep.tokenizer.report import rouge1
from trajprep.tokenizer.train import sentencepiece_options, train_sentencepiece

REPO = Path(__file__).resolve().parent.parent
ETH_TEST = "eth-test-8-12-meter-multimodal.json"
NUMBER_TOKEN = re.compile(r"\u2581?-?[0-9.]+")


@pytest.fixture(scope="module")
def golden(shared_root: Path) -> Path:
    return shared_root / "golden"


@pytest.fixture(scope="module")
def train_mini(golden: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The golden train-mini multitask file, decompressed into a temporary directory."""
    out = tmp_path_factory.mktemp("train-mini") / "hotel-train-8-12-meter-multimodal.json"
    out.write_bytes(gzip.open(golden / "train-mini" / "hotel-train-8-12-meter-multimodal.json.gz").read())
    return out


@pytest.fixture(scope="module")
def train_mini_third(train_mini: Path) -> Path:
    """Every third line of train-mini (all six record types; for the slower reference trainings)."""
    out = train_mini.with_name("third.json")
    out.write_bytes(b"".join(train_mini.read_bytes().splitlines(keepends=True)[::3]))
    return out


@pytest.fixture(scope="module")
def golden_sentences(golden: Path) -> list[str]:
    """A third of the prompts and answers of each of the 8 golden eth-test files (metres, pixels,
    with and without context; every record type)."""
    sentences = []
    for path in sorted((golden / "eth-test").glob("*.json")):
        for observation, forecast in list(iter_sentences(path))[::3]:
            sentences += [observation, forecast]
    return sentences


@pytest.fixture(scope="module")
def eth_corpus(golden: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A corpus directory whose eth *training* file is the golden eth-test file (see module docstring)."""
    corpus = tmp_path_factory.mktemp("corpus")
    source = golden / "eth-test" / ETH_TEST
    (corpus / "eth-train-8-12-meter-multimodal.json").symlink_to(source)
    (corpus / ETH_TEST).symlink_to(source)
    return corpus


@pytest.fixture(scope="module")
def cli_runs(eth_corpus: Path, tmp_path_factory: pytest.TempPathFactory, cli) -> dict[str, tuple[Path, str]]:
    """``trajprep tokenizer train`` once per model type: ``{model: (out dir, stdout)}``."""
    runs = {}
    root = tmp_path_factory.mktemp("tokenizers")
    for model in MODEL_TYPES:
        out = root / model
        proc = cli("tokenizer", "train", "--corpus", eth_corpus, "--fold", "eth", "--model", model, "--out", out, "--quiet")
        runs[model] = (out, proc.stdout)
    return runs


# --- counting ------------------------------------------------------------------------------------


def test_counts_equal_a_python_counter(train_mini: Path, train_mini_third: Path, tmp_path: Path) -> None:
    """Parallel, range-split, block-wise counting (plain, .gz, .zst) equals Counter(str.split(" "))."""
    import zstandard

    reference = count_pieces_simple(s for pair in iter_sentences(train_mini) for s in pair)
    data = train_mini.read_bytes()
    (tmp_path / "a.json.gz").write_bytes(gzip.compress(data))
    (tmp_path / "a.json.zst").write_bytes(zstandard.ZstdCompressor().compress(data))
    runs = [
        ([train_mini], dict(workers=2, split_bytes=1 << 20, chunk_bytes=1 << 16)),   # ranges cut mid-line
        ([tmp_path / "a.json.gz"], dict(workers=1)),
        ([tmp_path / "a.json.zst", tmp_path / "a.json.gz"], dict(workers=2, chunk_bytes=1 << 16)),
    ]
    for paths, kwargs in runs:
        result = count_pieces(paths, **kwargs)
        expected = Counter({k: v * len(paths) for k, v in reference.items()})
        assert result.counts == dict(expected), (paths, kwargs)
        assert result.records == 9225 * len(paths)
        assert result.sentences == 2 * result.records
    # A tiny table forces slot collisions: the overflow path must still be exact.
    assert count_pieces([train_mini], workers=1, bits=8).counts == dict(reference)
    # Blocks shorter than a line, ranges that start mid-line.
    third = count_pieces_simple(s for pair in iter_sentences(train_mini_third) for s in pair)
    assert count_pieces([train_mini_third], workers=1, split_bytes=1_000_003, chunk_bytes=1000).counts == dict(third)


def test_fast_and_json_readers_agree(train_mini: Path, tmp_path: Path) -> None:
    """The positional fast path extracts exactly the text json does; lines it cannot vouch for
    (escaped quotes, backslashes, non-ASCII escapes, other key orders) go through json."""
    chunk = train_mini.read_bytes()
    assert fast_spans(chunk) is not None
    fast_text, records, _ = chunk_text(chunk, train_mini)
    pairs = list(iter_sentences(train_mini))
    assert records == len(pairs)
    assert fast_text == " ".join(s for pair in pairs for s in pair).encode() + b" " + b"\0" * 16

    odd = tmp_path / "odd.json"
    rows = [
        {"id": 0, "observation": 'say "hi"  twice ', "forecast": "café \\ naïve"},
        {"forecast": "keys in another order", "observation": "still read"},
        {"id": 2, "observation": "plain (1.50, -2.25)", "forecast": "Pedestrian 0 will move forward."},
    ]
    odd.write_text("".join(json.dumps(r) + "\n" for r in rows) + "\n")  # and a trailing blank line
    assert fast_spans(odd.read_bytes()) is None
    expected = count_pieces_simple([r[k] for r in rows for k in ("observation", "forecast")])
    assert count_pieces([odd], workers=1).counts == dict(expected)
    assert "café" in expected and '"hi"' in expected


def test_bad_line_names_file_and_line(train_mini: Path, tmp_path: Path) -> None:
    """A malformed record deep in the file (in a later range) is reported with its line number."""
    lines = train_mini.read_bytes().split(b"\n")
    lines[7000] = lines[7000][:-5]  # truncated JSON
    bad = tmp_path / "eth-train-8-12-meter-multimodal.json"
    bad.write_bytes(b"\n".join(lines))
    with pytest.raises(InputFormatError) as info:
        count_pieces([bad], workers=1, split_bytes=1 << 20, chunk_bytes=1 << 16)
    assert info.value.line == 7001 and info.value.path == bad
    with pytest.raises(InputFormatError) as info:
        count_pieces([bad], workers=2, split_bytes=1 << 20, chunk_bytes=1 << 16)
    assert info.value.line == 7001
    import zstandard

    packed = tmp_path / "bad.json.zst"
    packed.write_bytes(zstandard.ZstdCompressor().compress(bad.read_bytes()))
    with pytest.raises(InputFormatError) as info:  # decompressed here, counted by 2 workers
        count_pieces([packed], workers=2, chunk_bytes=1 << 16)
    assert info.value.line == 7001 and info.value.path == packed
    lines[7000] = json.dumps({"observation": "no answer"}).encode()
    bad.write_bytes(b"\n".join(lines))
    with pytest.raises(InputFormatError, match="forecast"):
        count_pieces([bad], workers=1)


def test_compiled_counter_equals_numpy_counter_and_counter(train_mini: Path, tmp_path: Path) -> None:
    """The compiled loop (default) and the numpy path (TRAJPREP_NO_JIT) give the same counts and
    statistics as Counter(str.split(" ")): on train-mini split into mid-line ranges, on pieces of
    1 to 40 bytes around its 8- and 16-byte key words, double, leading and trailing spaces and
    UTF-8 text, with a table of 16 slots that must grow (rehash) and an arena that must grow, and on
    a file where one block is not the exporter's layout (that block alone goes through json)."""
    from trajprep.tokenizer.counting import CompiledTable, compiled_available

    assert compiled_available()
    reference = count_pieces_simple(s for pair in iter_sentences(train_mini) for s in pair)
    slow = count_pieces([train_mini], compiled=False, workers=1)  # the numpy path's own splits are tested above
    assert slow.counts == dict(reference)
    for kwargs in (dict(workers=2, split_bytes=1 << 20, chunk_bytes=1 << 16),   # ranges cut mid-line
                   dict(workers=2, split_bytes=100_003, chunk_bytes=1 << 20),   # ranges shorter than a block
                   dict(workers=1, split_bytes=1_000_003, chunk_bytes=1000)):   # blocks shorter than a line
        fast = count_pieces([train_mini], compiled=True, **kwargs)
        assert fast.counts == dict(reference), kwargs
        assert (fast.records, fast.sentences, fast.text_bytes, fast.pieces) == (slow.records, slow.sentences, slow.text_bytes, slow.pieces)

    words = ["x" * n for n in range(1, 41)] + ["(4.87,", "é" * 9, "ü(-0.18,", "8bytes!!", "nine_byte", "sixteen_bytes_16", "seventeen_bytes17"]
    rows = [{"id": i, "observation": "  ".join(words[i % 7:] + words[: i % 7]) + " ", "forecast": " " + " ".join(words[::-1][: i % 40 + 1])}
            for i in range(300)]
    odd = tmp_path / "odd.json"
    odd.write_text("".join(json.dumps(r, ensure_ascii=False) + "\n" for r in rows), encoding="utf-8")
    expected = dict(count_pieces_simple(r[k] for r in rows for k in ("observation", "forecast")))
    table = CompiledTable(bits=4)
    assert table.add(odd.read_bytes()) == (300, sum(len(r[k].encode()) for r in rows for k in ("observation", "forecast")), sum(expected.values()))
    assert table.bits > 4 and {k.decode(): v for k, v in table.export().items()} == expected
    assert count_pieces([odd], workers=1, chunk_bytes=1 << 12).counts == expected

    lines = train_mini.read_bytes().splitlines(keepends=True)
    lines[4000] = json.dumps({"id": 1, "observation": 'an "escaped" quote', "forecast": "then the rest"}).encode() + b"\n"
    mixed = tmp_path / "mixed.json"
    mixed.write_bytes(b"".join(lines))
    expected = count_pieces_simple(s for pair in iter_sentences(mixed) for s in pair)
    assert count_pieces([mixed], workers=1, chunk_bytes=1 << 16).counts == dict(expected)
    assert CompiledTable().add(b"".join(lines[3990:4010])) is None   # nothing counted: json's turn


def test_training_files_are_the_papers(eth_corpus: Path, tmp_path: Path) -> None:
    """The paper trains on <fold>-train-8-12-<metric>-multimodal.json; compressed variants are read too."""
    assert training_files(eth_corpus, "eth") == [eth_corpus / "eth-train-8-12-meter-multimodal.json"]
    (tmp_path / "hotel-train-8-12-pixel-multimodal.json.zst").write_bytes(b"")
    assert training_files(tmp_path, "hotel", "pixel")[0].name.endswith(".json.zst")
    with pytest.raises(MissingInputError, match="eth-train-8-12-meter-multimodal.json"):
        training_files(tmp_path, "eth")


# --- training ------------------------------------------------------------------------------------


def _whole_text_model(sentences: list[str], model_type: str, options: TrainOptions, tmp: Path) -> bytes:
    """The reference: sentencepiece on every sentence at once (the paper's way), same options."""
    spec = sentencepiece_options(model_type, options)
    split = "pretokenization_delimiter" in spec
    text = tmp / f"whole-{model_type}.txt"
    with open(text, "w", encoding="utf-8") as handle:
        for sentence in sentences:
            words = sentence.split(" ")
            handle.write(" ".join(mark_boundaries(w) if split and w else w for w in words) + "\n")
    import io

    model = io.BytesIO()
    spm.SentencePieceTrainer.train(input=str(text), model_writer=model, **spec)
    return model.getvalue()


def _vocab(proto: bytes) -> list[tuple[str, float]]:
    sp = spm.SentencePieceProcessor(model_proto=proto)
    return [(sp.id_to_piece(i), sp.get_score(i)) for i in range(sp.get_piece_size())]


@pytest.mark.parametrize("model_type", ["bpe", "char", "word"])
def test_streaming_equals_whole_text(train_mini: Path, tmp_path: Path, model_type: str) -> None:
    """Training on the streamed piece counts gives the model whole-text training gives: same
    pieces, same scores, same ids for every sentence."""
    sentences = [s for pair in iter_sentences(train_mini) for s in pair]
    options = TrainOptions()
    streamed = train_sentencepiece(count_pieces([train_mini], workers=2, split_bytes=1 << 20).counts, model_type, options)
    whole = _whole_text_model(sentences, model_type, options, tmp_path)
    assert _vocab(streamed) == _vocab(whole)
    a = spm.SentencePieceProcessor(model_proto=streamed)
    b = spm.SentencePieceProcessor(model_proto=whole)
    assert a.encode(sentences) == b.encode(sentences)
    if model_type == "bpe":
        assert a.get_piece_size() == 1224


def test_streaming_unigram_is_close_to_whole_text(train_mini_third: Path, tmp_path: Path) -> None:
    """Unigram is the one type that is not exact: sentencepiece picks its *seed* pieces from a suffix
    array of the raw text, before reducing it to word counts; we compute the seeds from the counts
    with the same rule (``unigram_seeds``) instead of letting sentencepiece rebuild the text. EM and
    pruning then see the exact counts; the vocabulary stays within a few pieces, the token count
    within 2%, of whole-text training."""
    sentences = [s for pair in iter_sentences(train_mini_third) for s in pair]
    streamed = train_sentencepiece(count_pieces([train_mini_third], workers=1).counts, "unigram", TrainOptions())
    whole = _whole_text_model(sentences, "unigram", TrainOptions(), tmp_path)
    a = {p for p, _ in _vocab(streamed)}
    b = {p for p, _ in _vocab(whole)}
    assert len(a & b) >= 0.98 * max(len(a), len(b))
    ta = sum(map(len, spm.SentencePieceProcessor(model_proto=streamed).encode(sentences)))
    tb = sum(map(len, spm.SentencePieceProcessor(model_proto=whole).encode(sentences)))
    assert abs(ta - tb) <= 0.02 * tb


def test_numbers_never_mixed(train_mini: Path, golden_sentences: list[str]) -> None:
    """No learned piece joins a number with letters, brackets or commas (bpe, unigram, char); the
    paper's options (no pre-split) do learn such pieces, which is what the rule prevents."""
    counts = count_pieces([train_mini], workers=1).counts
    for model_type in ("bpe", "unigram", "char"):
        sp = spm.SentencePieceProcessor(model_proto=train_sentencepiece(counts, model_type, TrainOptions()))
        pieces = [sp.id_to_piece(i) for i in range(sp.get_piece_size())]
        assert not [p for p in pieces if mixes_number_and_other(p) or mixes_letters_and_digits(p)], model_type
        for sentence in golden_sentences[::50]:
            for token in sp.encode(sentence, out_type=str):
                if any(c.isdigit() for c in token):
                    assert NUMBER_TOKEN.fullmatch(token), (model_type, token)
    paper = spm.SentencePieceProcessor(model_proto=train_sentencepiece(counts, "bpe", TrainOptions(numeric_split=False)))
    paper_pieces = [paper.id_to_piece(i) for i in range(paper.get_piece_size())]
    assert sum(mixes_number_and_other(p) for p in paper_pieces) > 100
    assert not any(mixes_letters_and_digits(p) for p in paper_pieces)  # unicode-script split, as the paper


def test_pre_split_rule() -> None:
    assert split_numbers("[(-0.18,") == ["[(", "-0.18", ","]
    assert split_numbers("7.16)]") == ["7.16", ")]"]
    assert split_numbers("12") == ["12"] and split_numbers("frames.") == ["frames."]
    assert mark_boundaries("(4.87,") == "(\ue0004.87\ue000,"
    assert mixes_number_and_other("\u2581(4") and not mixes_number_and_other("\u2581-0.18")
    assert mixes_letters_and_digits("a1") and not mixes_letters_and_digits("(1,")


def test_rouge1() -> None:
    assert rouge1("a b c", "a b c") == 1.0
    assert rouge1("a b c", "a b d") == pytest.approx(2 / 3)
    assert rouge1("a a b", "a b b") == pytest.approx(2 / 3)
    assert rouge1("a b", "") == 0.0 and rouge1("", "") == 1.0


# --- the CLI and the Hugging Face directory ------------------------------------------------------


@pytest.mark.parametrize("model_type", MODEL_TYPES)
def test_cli_train_writes_tokenizer_dir(cli_runs: dict[str, tuple[Path, str]], model_type: str) -> None:
    """`trajprep tokenizer train --model X` writes the HF files, the sentencepiece model and the report."""
    out, stdout = cli_runs[model_type]
    for name in ("tokenizer.json", "tokenizer_config.json", "special_tokens_map.json", SPM_FILE, REPORT_FILE):
        assert (out / name).is_file(), name
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no staging leftovers
    report = json.loads((out / REPORT_FILE).read_text())
    for key in ("vocab_size", "mixed", "clarity", "number_mixed", "coverage", "input_tokens", "output_tokens", "rouge1", "exact_decode"):
        assert report[key] is not None, key
    assert report["model"] == model_type and report["fold"] == "eth"
    assert report["training"]["records"] == 1086 and report["training"]["sentences"] == 2172
    assert report["evaluation"]["file"].endswith(ETH_TEST)
    assert report["clarity"] == pytest.approx(100 * (1 - report["mixed"] / report["vocab_size"]), abs=1e-3)
    assert model_type in stdout and "ROUGE-1" in stdout
    if model_type == "bpe":
        assert report["vocab_size"] == 1224 and report["mixed"] == 0 and report["number_mixed"] == 0
        assert report["clarity"] == 100.0 and report["coverage"] == 100.0 and report["rouge1"] == 1.0
        assert report["exact_decode"] == 100.0
        assert report["example"]["tokens"][:3] == ["\u2581Pedestrian", "\u25810", "\u2581will"]
    if model_type == "word":  # whole words: numbers stay glued to brackets, unseen ones are <unk>
        assert report["number_mixed"] > 0


@pytest.mark.parametrize("model_type", MODEL_TYPES)
def test_hf_loaders_agree_with_sentencepiece(cli_runs: dict[str, tuple[Path, str]], golden_sentences: list[str], model_type: str) -> None:
    """AutoTokenizer and PreTrainedTokenizerFast load the directory (this transformers: 5.x) with the
    T5 special ids, give identical ids, equal to the sentencepiece model's (+ ``</s>``), and decode
    losslessly (word: one <unk> per unknown word where sentencepiece fuses a run; not lossless)."""
    from transformers import AutoTokenizer, PreTrainedTokenizerFast, T5Config

    out, _ = cli_runs[model_type]
    auto = AutoTokenizer.from_pretrained(out)
    fast = PreTrainedTokenizerFast.from_pretrained(out)
    report = json.loads((out / REPORT_FILE).read_text())
    for tok in (auto, fast):
        assert (tok.pad_token, tok.eos_token, tok.unk_token) == ("<pad>", "</s>", "<unk>")
        assert (tok.pad_token_id, tok.eos_token_id, tok.unk_token_id) == (0, 1, 2)
        assert (tok.pad_token_id, tok.eos_token_id) == (T5Config().pad_token_id, T5Config().eos_token_id)
        assert tok.bos_token_id is None
        assert len(tok) == report["vocab_size"]
    ids = auto(golden_sentences)["input_ids"]
    assert ids == fast(golden_sentences)["input_ids"]
    assert all(row[-1] == 1 for row in ids)
    sp = spm.SentencePieceProcessor(model_file=str(out / SPM_FILE))
    expected = [row + [1] for row in sp.encode(golden_sentences)]
    if model_type == "word":
        def fuse(row: list[int]) -> list[int]:
            return [t for i, t in enumerate(row) if not (t == 2 and i and row[i - 1] == 2)]

        assert [fuse(r) for r in ids] == expected
        return
    assert ids == expected
    assert auto.batch_decode(ids, skip_special_tokens=True) == golden_sentences


def test_cli_train_all_and_report(eth_corpus: Path, tmp_path: Path, cli) -> None:
    """`--model all` trains every type from one count into subdirectories; `tokenizer report` re-measures."""
    out = tmp_path / "all"
    cli("tokenizer", "train", "--corpus", eth_corpus, "--fold", "eth", "--model", "all", "--out", out, "--quiet", "--workers", "2")
    rows = json.loads((out / REPORT_FILE).read_text())
    assert [r["model"] for r in rows] == list(MODEL_TYPES)
    assert all((out / m / "tokenizer.json").is_file() for m in MODEL_TYPES)
    proc = cli("tokenizer", "report", "--tokenizer", out / "bpe", "--eval-file", eth_corpus / ETH_TEST, "--json")
    row = json.loads(proc.stdout)
    saved = next(r for r in rows if r["model"] == "bpe")
    assert {k: row[k] for k in ("vocab_size", "coverage", "input_tokens", "output_tokens", "rouge1")} == {
        k: saved[k] for k in ("vocab_size", "coverage", "input_tokens", "output_tokens", "rouge1")
    }


def test_cli_errors_name_the_file(tmp_path: Path, cli) -> None:
    """A missing training file is one line naming it (exit 2), and nothing is written."""
    proc = cli("tokenizer", "train", "--corpus", tmp_path, "--fold", "eth", "--out", tmp_path / "tok", check=False)
    assert proc.returncode == 2
    assert "eth-train-8-12-meter-multimodal.json" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "tok").exists()


def test_benchmark_refuses_a_missing_corpus(tmp_path: Path) -> None:
    """The benchmark never measures a stand-in silently: no corpus, exit 1 and a message."""
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "tokenizer.py"), "run", "--corpus", str(tmp_path)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 1 and "no training corpus" in proc.stderr


def test_retraining_replaces_only_its_own_files(eth_corpus: Path, tmp_path: Path, cli) -> None:
    """A second run into a tokenizer directory replaces the files trajprep wrote (a char model
    becomes a bpe model) and leaves a file it did not write; a foreign directory is refused."""
    out = tmp_path / "tok"
    cli("tokenizer", "train", "--corpus", eth_corpus, "--fold", "eth", "--model", "char", "--out", out, "--quiet")
    (out / "notes.txt").write_text("mine")
    cli("tokenizer", "train", "--corpus", eth_corpus, "--fold", "eth", "--model", "bpe", "--out", out, "--quiet")
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / REPORT_FILE).read_text())["model"] == "bpe"
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "stale.txt").write_text("old")
    proc = cli("tokenizer", "train", "--corpus", eth_corpus, "--fold", "eth", "--model", "char", "--out", foreign, "--quiet", check=False)
    assert proc.returncode == 2 and "not written by trajprep" in proc.stderr
    assert sorted(p.name for p in foreign.iterdir()) == ["stale.txt"]


def test_other_model_types_are_kept_and_pruned_only_on_request(eth_corpus: Path, tmp_path: Path, cli) -> None:
    """Issue #31's one rule: training other types into a directory of subdirectories keeps the
    earlier ones (a note says so; the top report lists every row), re-training a type replaces its
    own files; one model at the top of such a directory is refused (exit 2, nothing changed); --prune
    removes the other types' files (each printed) and their emptied subdirectory, never a file
    trajprep did not write."""
    out = tmp_path / "tok"
    train = ("tokenizer", "train", "--corpus", eth_corpus, "--fold", "eth", "--out", out, "--quiet", "--workers", "1")
    cli(*train, "--model", "char", "--model", "word")
    word = (out / "word" / "tokenizer.json").read_bytes()
    (out / "notes.txt").write_text("mine")  # not trajprep's: never removed, --prune included
    proc = cli(*train, "--model", "bpe", "--model", "char")
    assert "note: kept 5 files of other selections" in proc.stderr
    assert [r["model"] for r in json.loads((out / REPORT_FILE).read_text())] == ["bpe", "char", "word"]
    assert (out / "word" / "tokenizer.json").read_bytes() == word
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and not p.name.startswith(".trajprep")}
    proc = cli(*train, "--model", "bpe", check=False)
    assert proc.returncode == 2 and "one model is written at the top" in proc.stderr and proc.stderr.count("\n") == 1
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and not p.name.startswith(".trajprep")} == before
    proc = cli(*train, "--model", "bpe", "--model", "char", "--prune")
    removed = sorted(line for line in proc.stdout.splitlines() if line.startswith("removed "))
    assert removed == [f"removed {out / 'word' / name}" for name in sorted(["special_tokens_map.json", "spiece.model", "tokenizer.json", "tokenizer_config.json", REPORT_FILE])]
    assert not (out / "word").exists() and "note: kept" not in proc.stderr and (out / "notes.txt").read_text() == "mine"
    assert [r["model"] for r in json.loads((out / REPORT_FILE).read_text())] == ["bpe", "char"]
