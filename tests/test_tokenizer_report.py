"""``trajprep tokenizer report`` on any Hugging Face tokenizer directory (AutoTokenizer, local files).

Two tokenizers, both built here on the golden eth-test text (no hub): trajprep's own numeric BPE
(``tokenizer train``) and a byte-level BPE (GPT-2's scheme, trained with the ``tokenizers`` library
and saved with ``save_pretrained``, the layout of a base model's tokenizer directory). The report's
figures are checked against the row ``tokenizer train`` saved (same code, other loader) and against
a count made here with the ``tokenizers`` library directly.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from trajprep.tokenizer.corpus import iter_sentences
from trajprep.tokenizer.options import REPORT_FILE

ETH_TEST = "eth-test-8-12-meter-multimodal.json"
SHARED_KEYS = ("vocab_size", "mixed", "clarity", "number_mixed", "sentences", "coverage", "input_tokens", "output_tokens", "rouge1", "exact_decode")
NUMBER = re.compile(r"-?[0-9]+(?:\.[0-9]+)?")


@pytest.fixture(scope="module")
def corpus(shared_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A corpus directory whose eth train and test files are the golden eth-test file."""
    root = tmp_path_factory.mktemp("corpus")
    source = shared_root / "golden" / "eth-test" / ETH_TEST
    (root / "eth-train-8-12-meter-multimodal.json").symlink_to(source)
    (root / ETH_TEST).symlink_to(source)
    return root


@pytest.fixture(scope="module")
def sentences(corpus: Path) -> list[str]:
    return [s for pair in iter_sentences(corpus / ETH_TEST) for s in pair]


@pytest.fixture(scope="module")
def own(corpus: Path, tmp_path_factory: pytest.TempPathFactory, cli) -> Path:
    out = tmp_path_factory.mktemp("own") / "bpe"
    cli("tokenizer", "train", "--corpus", corpus, "--fold", "eth", "--out", out, "--quiet")
    return out


@pytest.fixture(scope="module")
def byte_bpe(sentences: list[str], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A byte-level BPE (vocabulary 1,024) trained on the corpus text, saved as a HF tokenizer directory."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    core = Tokenizer(models.BPE())
    core.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    core.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=1024, special_tokens=["<|endoftext|>"], initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    core.train_from_iterator(sentences, trainer)
    out = tmp_path_factory.mktemp("bbpe") / "byte-bpe"
    PreTrainedTokenizerFast(tokenizer_object=core, eos_token="<|endoftext|>").save_pretrained(out)
    return out


def test_own_tokenizer_through_autotokenizer_equals_its_saved_row(own: Path, corpus: Path, cli) -> None:
    """Loaded by AutoTokenizer (as a trainer loads it), trajprep's tokenizer gives the figures
    `tokenizer train` measured through the tokenizers library; numbers are whole tokens, never glued."""
    row = json.loads(cli("tokenizer", "report", "--tokenizer", own, "--corpus", corpus, "--fold", "eth", "--json").stdout)
    saved = json.loads((own / REPORT_FILE).read_text())
    assert {k: row[k] for k in SHARED_KEYS} == {k: saved[k] for k in SHARED_KEYS}
    assert row["model"] == "bpe" and row["evaluation"]["records"] == 1086 and row["evaluation"]["file"].endswith(ETH_TEST)
    assert row["mixed_use"] == 0.0 and row["number_mixed"] == 0
    assert 1.0 <= row["number_tokens"] < 1.1   # eth-test is its training text: nearly every number one token
    assert row["example"]["tokens"][:3] == ["\u2581Pedestrian", "\u25810", "\u2581will"]


def test_byte_level_bpe_figures_equal_a_direct_count(byte_bpe: Path, corpus: Path, sentences: list[str], cli) -> None:
    """A byte-level BPE directory: tokens per prompt and answer, tokens per number, tokens that
    join digits with punctuation and the round trip, each equal to a count made here with the
    tokenizers library on the same 2,172 sentences."""
    from tokenizers import Tokenizer

    row = json.loads(cli("tokenizer", "report", "--tokenizer", byte_bpe, "--corpus", corpus, "--fold", "eth", "--json").stdout)
    core = Tokenizer.from_file(str(byte_bpe / "tokenizer.json"))
    prompts, answers = sentences[0::2], sentences[1::2]
    encodings = core.encode_batch(sentences, add_special_tokens=False)
    assert row["input_tokens"] == round(sum(len(e.ids) for e in encodings[0::2]) / len(prompts), 3)
    assert row["output_tokens"] == round(sum(len(e.ids) for e in encodings[1::2]) / len(answers), 3)
    numbers = pieces = mixed = tokens = 0
    for sentence, enc in zip(sentences, encodings):
        tokens += len(enc.ids)
        for start, end in enc.offsets:
            text = sentence[start:end].strip()
            mixed += bool(re.search(r"[0-9]", text)) and bool(re.search(r"[^0-9.\-]", text))
        for m in NUMBER.finditer(sentence):
            numbers += 1
            pieces += sum(1 for s, e in enc.offsets if s < m.end() and e > m.start())
    assert row["number_tokens"] == round(pieces / numbers, 4) and row["number_tokens"] > 2   # digits come apart: "4", ".", "87"
    assert row["mixed_use"] == round(100.0 * mixed / tokens, 4)
    decoded = core.decode_batch([e.ids for e in encodings])
    assert row["exact_decode"] == round(100.0 * sum(d == s for d, s in zip(decoded, sentences)) / len(sentences), 4) == 100.0
    assert row["coverage"] == 100.0 and row["model"] == "byte-bpe" and row["example"]["tokens"][1] == "\u01200"   # "Ġ0"


def test_two_tokenizers_side_by_side_and_errors(own: Path, byte_bpe: Path, corpus: Path, tmp_path: Path, cli) -> None:
    """Repeated --tokenizer prints one table row each; a missing directory, a directory AutoTokenizer
    cannot load and a missing corpus file are each one line naming the path (exit 2)."""
    table = cli("tokenizer", "report", "--tokenizer", own, "--tokenizer", byte_bpe, "--corpus", corpus, "--fold", "eth").stdout
    lines = table.splitlines()
    assert lines[0] == f"measured on 1,086 records of {corpus / ETH_TEST}"
    assert lines[1].split()[:3] == ["model", "vocab", "mixed"] and "tok/number" in lines[1] and "mixed use %" in lines[1]
    assert lines[2].startswith("bpe ") and lines[3].startswith("byte-bpe ")
    (tmp_path / "empty").mkdir()
    for args, named in (
        (("--tokenizer", tmp_path / "nope", "--corpus", corpus, "--fold", "eth"), tmp_path / "nope"),
        (("--tokenizer", tmp_path / "empty", "--corpus", corpus, "--fold", "eth"), tmp_path / "empty"),
        (("--tokenizer", own, "--corpus", corpus, "--fold", "hotel"), corpus / "hotel-test-8-12-meter-multimodal.json"),
    ):
        proc = cli("tokenizer", "report", *args, check=False)
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and str(named) in proc.stderr
