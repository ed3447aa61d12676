"""TRL's ``SFTTrainer`` on trajprep's chat corpus, through ``examples/train_sft.py`` (docs/llm-finetuning.md).

The model is a 2-layer Llama built here over a tokenizer trained by trajprep on the same eth corpus
(tests/tiny_chat_model.py: trajprep's BPE with chat turns, SmolLM2's chat template as TRL ships it),
no hub access. Training runs in this process, so the collated batches the model trained on (as the
trainer's ``compute_loss`` received them; the script counts tokens there) can be read back: the
tokens that carry the loss (labels != -100) are decoded and compared, as text, with the records'
assistant answers followed by the template's end of turn ``<|im_end|>\\n`` — nothing of the
prompt, nothing missing.
"""

from __future__ import annotations

import collections
import importlib.util
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_cli
from tiny_chat_model import save_tiny_llama, trajprep_chat_tokenizer

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "train_sft.py"
DOC = REPO / "docs" / "llm-finetuning.md"
# SmolLM2's template ends an assistant turn with these, inside TRL's {% generation %} span
# (messages) and inside the completion (prompt-completion): the model learns to stop
END_OF_TURN = "<|im_end|>\n"
FORMS = ("messages", "prompt-completion")
# a few dozen steps over a few records: 6 epochs of 4 steps, each step 2 records
LIMIT, BATCH, STEPS = 8, 2, 24
# the stream loads the phase at each epoch's start: fewer, longer epochs (2 of 12 steps)
STREAM_LIMIT = 24


def train_sft():
    """examples/train_sft.py as a module (it is a script, not part of the package)."""
    spec = importlib.util.spec_from_file_location("train_sft", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: the tiny model's matrices are too small to split, and on a shared 2-core machine
    (two pytest workers) two threads waiting on each other made each step ~15x slower (measured)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def script():
    return train_sft()


@pytest.fixture(scope="module")
def corpus(eth_ucy_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """eth test, variant meter, as the paper's JSON and both chat forms (one directory, through the CLI)."""
    out = tmp_path_factory.mktemp("trl") / "corpus"
    for form in ("json", *FORMS):
        run_cli("export", "--store", eth_ucy_store, "--out", out, "--folds", "eth", "--phases", "test", "--variants", "meter", "--format", form, "--quiet")
    return out


@pytest.fixture(scope="module")
def tiny_model(corpus: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny Llama and trajprep's tokenizer (trained on the JSON file's text, vocabulary 1,224 as the paper's)."""
    tokenizer = trajprep_chat_tokenizer(corpus / "eth-test-8-12-meter.json", vocab_size=1224)
    return save_tiny_llama(tokenizer, tmp_path_factory.mktemp("model") / "tiny")


def answers(records: list[dict], form: str) -> list[str]:
    key = "messages" if form == "messages" else "completion"
    out = []
    for r in records:
        (turn,) = [t for t in r[key] if t["role"] == "assistant"]
        out.append(turn["content"])
    return out


def loss_texts(tokenizer, batch: dict) -> list[str]:
    """Per row of a collated batch: the tokens whose labels carry the loss, decoded."""
    ids, labels = batch["input_ids"], batch["labels"]
    rows = []
    for row_ids, row_labels in zip(ids, labels):
        carried = row_labels != -100
        assert (row_labels[carried] == row_ids[carried]).all()  # the loss is on the row's own tokens
        rows.append(tokenizer.decode(row_ids[carried].tolist()))
    return rows


def check_run(summary: dict, count, steps: int) -> None:
    """Every step logged, every loss finite, the last four below the first four; the token count adds up."""
    losses = [loss for _, loss in summary["losses"]]
    assert summary["steps"] == steps and len(losses) == steps
    assert all(math.isfinite(x) for x in losses)
    assert sum(losses[-4:]) / 4 < 0.9 * sum(losses[:4]) / 4, losses
    kept = sum(int((b["labels"] != -100).sum()) for b in count.batches)
    assert summary["loss_tokens"] == count.loss_tokens == kept
    assert summary["tokens"] == sum(int(b["attention_mask"].sum()) for b in count.batches)
    assert 0 < summary["loss_token_share"] < 1


def run_script(script, tmp_path: Path, *argv: str, keep: int = STEPS):
    args = script.parse_args([*map(str, argv), "--out", str(tmp_path / "out"), "--cache-dir", str(tmp_path / "hf")])
    return script.run(args, keep_batches=keep)


@pytest.mark.parametrize("form", FORMS)
def test_file_loss_is_exactly_the_answers(script, corpus: Path, tiny_model: Path, tmp_path: Path, form: str) -> None:
    """From the exported file (eth test, first 8 records, shuffled by the trainer each epoch), 24 steps:
    the loss is finite and falls, and in every epoch the tokens that carry the loss are, as a multiset
    of decoded rows, exactly the 8 records' assistant answers each followed by the end of turn."""
    trainer, summary, count = run_script(
        script, tmp_path, "--corpus", corpus, "--fold", "eth", "--phase", "test", "--variant", "meter", "--format", form, "--model", tiny_model,
        "--limit", LIMIT, "--batch-size", BATCH, "--max-steps", STEPS, "--logging-steps", 1, "--lr", "5e-3",
    )
    check_run(summary, count, STEPS)
    path = corpus / f"eth-test-8-12-meter.{form}.json"
    records = [json.loads(line) for line in path.read_text().splitlines()[:LIMIT]]
    expected = collections.Counter(a + END_OF_TURN for a in answers(records, form))
    per_epoch = LIMIT // BATCH
    for epoch in range(STEPS // per_epoch):
        rows = [t for b in count.batches[epoch * per_epoch:(epoch + 1) * per_epoch] for t in loss_texts(trainer.processing_class, b)]
        assert collections.Counter(rows) == expected, f"epoch {epoch}"
    assert summary["records"] == STEPS * BATCH and summary["source"] == str(path)
    out = tmp_path / "out"
    assert (out / "config.json").is_file() and (out / "tokenizer.json").is_file()
    assert json.loads((out / "train_summary.json").read_text()) == json.loads(json.dumps(summary))


@pytest.mark.parametrize("form", FORMS)
def test_stream_set_epoch_draws_new_answers(script, eth_ucy_store: Path, tiny_model: Path, tmp_path: Path, form: str) -> None:
    """From the store's stream (eth train, ``--augment sample``, the first 24 records of each epoch), 24
    steps = 2 epochs: the trainer's ``set_epoch`` reaches the stream through TRL's maps, so epoch e's
    batches carry, in order, exactly the answers ``CorpusStream(..., augment="sample", epoch=e)``
    draws (each + end of turn), and the epochs' answers differ; the loss is finite and falls."""
    from trajprep.corpus.chat import ChatForm
    from trajprep.corpus.stream import CorpusStream
    from trajprep.corpus.variants import Variant
    from trajprep.store import TrackStore

    trainer, summary, count = run_script(
        script, tmp_path, "--store", eth_ucy_store, "--fold", "eth", "--variant", "meter", "--format", form, "--augment", "sample",
        "--model", tiny_model, "--limit", STREAM_LIMIT, "--batch-size", BATCH, "--max-steps", STEPS, "--logging-steps", 1, "--lr", "5e-3",
    )
    check_run(summary, count, STEPS)
    per_epoch = STREAM_LIMIT // BATCH
    stream = CorpusStream(TrackStore.open(eth_ucy_store), "leave-one-out", "eth", "train", Variant.parse("meter"), augment="sample", chat=ChatForm(form))
    drawn = []
    for epoch in range(STEPS // per_epoch):
        stream.set_epoch(epoch)
        records = [r for _, r in zip(range(STREAM_LIMIT), stream.records())]
        rows = [t for b in count.batches[epoch * per_epoch:(epoch + 1) * per_epoch] for t in loss_texts(trainer.processing_class, b)]
        assert rows == [a + END_OF_TURN for a in answers(records, form)], f"epoch {epoch}"
        drawn.append(tuple(rows))
    assert len(set(drawn)) == len(drawn)  # a new augmentation of each target every epoch


def test_lora_adapter(script, corpus: Path, tiny_model: Path, tmp_path: Path) -> None:
    """``--lora``: a few steps train only a PEFT adapter (its tensors are all ``lora_`` ones, a fraction of
    the model's parameters), the loss finite and still on the answers only; OUT/adapter holds the
    adapter and OUT the merged model, whose logits are the base model's with the saved adapter."""
    import torch
    from peft import PeftModel
    from safetensors.torch import load_file
    from transformers import AutoModelForCausalLM

    trainer, summary, count = run_script(
        script, tmp_path, "--corpus", corpus, "--fold", "eth", "--phase", "test", "--variant", "meter", "--format", "messages", "--model", tiny_model,
        "--lora", "--lora-r", 4, "--limit", 4, "--batch-size", 2, "--max-steps", 4, "--logging-steps", 1, "--lr", "1e-2", keep=4,
    )
    assert summary["steps"] == 4 and all(math.isfinite(x) for _, x in summary["losses"])
    assert 0 < summary["trainable_parameters"] < 0.5 * summary["parameters"]
    records = [json.loads(line) for line in (corpus / "eth-test-8-12-meter.messages.json").read_text().splitlines()[:4]]
    rows = [t for b in count.batches[:2] for t in loss_texts(trainer.processing_class, b)]
    assert collections.Counter(rows) == collections.Counter(a + END_OF_TURN for a in answers(records, "messages"))
    out = tmp_path / "out"
    adapter = load_file(out / "adapter" / "adapter_model.safetensors")
    assert adapter and all("lora_" in k for k in adapter) and sum(v.numel() for v in adapter.values()) == summary["trainable_parameters"]
    assert not (out / "adapter_config.json").exists()  # OUT loads as a plain model, not as an adapter
    merged = AutoModelForCausalLM.from_pretrained(out).eval()
    adapted = PeftModel.from_pretrained(AutoModelForCausalLM.from_pretrained(tiny_model), out / "adapter").eval()
    base = AutoModelForCausalLM.from_pretrained(tiny_model).eval()
    ids, mask = count.batches[0]["input_ids"], count.batches[0]["attention_mask"]
    with torch.no_grad():
        want = adapted(input_ids=ids, attention_mask=mask).logits
        assert torch.allclose(merged(input_ids=ids, attention_mask=mask).logits, want, atol=1e-4)
        assert not torch.allclose(base(input_ids=ids, attention_mask=mask).logits, want, atol=1e-4)


def test_refusals(script, corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Bad input is one line and exit 2, before any model is loaded: a corpus without the file (naming it
    and the export command that writes it), a non-empty --out, --store without --max-steps."""
    missing = script.main(["--corpus", str(corpus), "--fold", "eth", "--variant", "meter-multimodal", "--model", "m", "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err.strip()
    assert missing == 2 and len(err.splitlines()) == 1
    assert "eth-train-8-12-meter-multimodal.messages.json: no such corpus file" in err and "--phases train --variants meter-multimodal --format messages" in err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("a user's file\n")
    full = script.main(["--corpus", str(corpus), "--fold", "eth", "--phase", "test", "--model", "m", "--out", str(tmp_path / "full")])
    assert full == 2 and "not an empty directory" in capsys.readouterr().err
    assert (tmp_path / "full" / "mine.txt").read_text() == "a user's file\n"
    with pytest.raises(SystemExit) as exc:
        script.parse_args(["--store", "s", "--fold", "eth", "--model", "m", "--out", "o"])
    assert exc.value.code == 2 and "give --max-steps" in capsys.readouterr().err


def doc_block(heading: str) -> str:
    """The first ``bash`` block under a ``## heading`` of docs/llm-finetuning.md."""
    text = DOC.read_text()
    m = re.search(rf"^## {re.escape(heading)}\n.*?^```bash\n(.*?)^```", text, re.S | re.M)
    assert m, f"{DOC}: no bash block under '## {heading}'"
    return m.group(1)


@pytest.mark.slow
def test_doc_commands_run_as_written(tiny_model: Path, data_root: Path, tmp_path: Path) -> None:
    """docs/llm-finetuning.md's fewest commands (ingest -> export -> train_sft.py from the stream) run as
    written, by bash, in a fresh folder beside a copy of examples/: ``trajprep`` and ``python`` are this
    checkout's; the model name the page gives resolves to the tiny model saved under that name in the
    folder (a local directory comes before the hub; HF_HUB_OFFLINE=1); STEPS=6, the variable the page
    names for the step count. They leave the eth test chat file (181 records) and a trained model."""
    block = doc_block("The fewest commands")
    firsts = [line.split()[:2] for line in block.splitlines() if line and not line.startswith((" ", "#"))]
    assert firsts == [["trajprep", "ingest"], ["trajprep", "export"], ["python", "examples/train_sft.py"]]
    model_name = re.search(r"--model (\S+)", block).group(1)
    shutil.copytree(tiny_model, tmp_path / model_name)
    (tmp_path / "examples").mkdir()
    shutil.copy(EXAMPLE, tmp_path / "examples" / EXAMPLE.name)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, target in (("python", f'exec "{sys.executable}" "$@"'), ("trajprep", f'exec "{sys.executable}" -m trajprep "$@"')):
        (bin_dir / name).write_text(f"#!/bin/sh\n{target}\n")
        (bin_dir / name).chmod(0o755)
    env = {
        **os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        "TRAJPREP_DATA": str(data_root), "STEPS": "6", "OMP_NUM_THREADS": "1", "HF_HOME": str(tmp_path / "hf"), "HF_HUB_OFFLINE": "1",
    }
    run = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    chat = tmp_path / "corpus" / "eth-test-8-12-meter.messages.json"
    assert len(chat.read_text().splitlines()) == 181
    summary = json.loads((tmp_path / "sft-eth" / "train_summary.json").read_text())
    assert summary["steps"] == 6 and summary["source"].startswith("stream ") and "augment=sample" in summary["source"]
    assert math.isfinite(summary["train_loss"])
    assert (tmp_path / "sft-eth" / "model.safetensors").is_file()
    assert re.search(r"6 steps, .* tokens carry the loss", run.stdout)
