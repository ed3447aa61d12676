"""TRL's ``SFTTrainer`` on trajprep's chat corpus, through ``examples/train_sft.py`` (docs/llm-finetuning.md).

The model is a 2-layer Llama built here over a tokenizer trained by trajprep on the same eth corpus
(tests/tiny_chat_model.py: trajprep's BPE with chat turns, SmolLM2's chat template as TRL ships it),
no hub access. Training runs in this process, so the collated batches the model trained on (as the
trainer's ``compute_loss`` received them; the script counts tokens there) can be read back: the
tokens that carry the loss (labels != -100) are decoded and compared, as text, with the records'
assistant answers followed by the template's end of turn ``<|im_end|>\\n`` — nothing of the
prompt, nothing missing. The page's two bash blocks run as written: store -> export -> train_sft.py,
then, on the model that trained, ``transformers serve`` -> ``trajprep predict`` -> ``eval predictions``.
"""

from __future__ import annotations

import collections
import importlib.util
import json
import math
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import run_cli
from tiny_chat_model import save_tiny_llama, trajprep_chat_tokenizer
from tiny_served import free_port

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
# bound on the serving block: the server's start (15-60 s) and 181 requests of 8 tokens (~0.3 s each at load 12)
SERVE_BLOCK_S = 600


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


def doc_env(folder: Path, data_root: Path, **extra: str) -> dict[str, str]:
    """The environment the doc's blocks run in: ``trajprep``, ``python`` and ``transformers`` on PATH are
    this checkout's (wrappers in FOLDER/bin), the data is the shared one, the hub is offline."""
    bin_dir = folder / "bin"
    bin_dir.mkdir(exist_ok=True)
    wrappers = {
        "python": f'exec "{sys.executable}" "$@"',
        "trajprep": f'exec "{sys.executable}" -m trajprep "$@"',
        "transformers": f'exec "{sys.executable}" -m transformers.cli.transformers "$@"',
    }
    for name, target in wrappers.items():
        (bin_dir / name).write_text(f"#!/bin/sh\n{target}\n")
        (bin_dir / name).chmod(0o755)
    return {
        **os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        "TRAJPREP_DATA": str(data_root), "OMP_NUM_THREADS": "1", "HF_HOME": str(folder / "hf"), "HF_HUB_OFFLINE": "1",
        "TRANSFORMERS_OFFLINE": "1", "NO_PROXY": "127.0.0.1", **extra,
    }


@pytest.fixture(scope="module")
def first_block(tiny_model: Path, data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, subprocess.CompletedProcess]:
    """docs/llm-finetuning.md's first block run as written, by bash, in a fresh folder beside a copy of
    examples/ (the folder, the block, the run); the page's model name is the tiny model saved under it."""
    folder = tmp_path_factory.mktemp("doc")
    block = doc_block("The fewest commands")
    model_name = re.search(r"--model (\S+)", block).group(1)
    shutil.copytree(tiny_model, folder / model_name)
    (folder / "examples").mkdir()
    shutil.copy(EXAMPLE, folder / "examples" / EXAMPLE.name)
    env = doc_env(folder, data_root, STEPS="6")
    run = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=folder, env=env, capture_output=True, text=True, timeout=900)
    return folder, block, run


@pytest.mark.slow
def test_doc_commands_run_as_written(first_block: tuple[Path, str, subprocess.CompletedProcess]) -> None:
    """docs/llm-finetuning.md's fewest commands (ingest -> export -> train_sft.py from the stream) run as
    written, by bash, in a fresh folder beside a copy of examples/: ``trajprep`` and ``python`` are this
    checkout's; the model name the page gives resolves to the tiny model saved under that name in the
    folder (a local directory comes before the hub; HF_HUB_OFFLINE=1); STEPS=6, the variable the page
    names for the step count. They leave the eth test chat file (181 records) and a trained model."""
    folder, block, run = first_block
    firsts = [line.split()[:2] for line in block.splitlines() if line and not line.startswith((" ", "#"))]
    assert firsts == [["trajprep", "ingest"], ["trajprep", "export"], ["python", "examples/train_sft.py"]]
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    chat = folder / "corpus" / "eth-test-8-12-meter.messages.json"
    assert len(chat.read_text().splitlines()) == 181
    summary = json.loads((folder / "sft-eth" / "train_summary.json").read_text())
    assert summary["steps"] == 6 and summary["source"].startswith("stream ") and "augment=sample" in summary["source"]
    assert math.isfinite(summary["train_loss"])
    assert (folder / "sft-eth" / "model.safetensors").is_file()
    assert re.search(r"6 steps, .* tokens carry the loss", run.stdout)


def port_closed(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def stop_group(proc: subprocess.Popen) -> None:
    """End the block's process group (bash, and the server it put in the background), bounded."""
    for sig, wait_s in ((signal.SIGTERM, 20), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.2)
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)


@pytest.mark.slow
def test_doc_serving_commands_run_as_written(
    script, first_block: tuple[Path, str, subprocess.CompletedProcess], data_root: Path,
) -> None:
    """docs/llm-finetuning.md's second block (serve -> predict -> eval -> stop) runs as written, by bash, in
    the first block's folder on the model it trained: ``transformers serve sft-eth`` on 127.0.0.1 at a
    free PORT, SAMPLES=1 and MAX_TOKENS=8 (the variables the page names). Proven: the exported test file
    asks what the model was trained on (train_sft.py's own stream, built from the page's training
    command, yields on the test phase exactly the file's turns, and its train records have the same
    turn roles and framing); the predictions file has one line per test record (ids those of the file,
    SAMPLES answers each); eval prints eth's ADE/FDE for the model beside Stop, Linear and Kalman;
    the block's `kill` stopped the server (the port is closed). The server is killed in any case."""
    folder, first, first_run = first_block
    assert first_run.returncode == 0, first_run.stderr[-4000:]
    block = doc_block("Serving, predicting, scoring")
    firsts = [line.split()[:2] for line in block.splitlines() if line and not line.startswith((" ", "#"))]
    assert [f for f in firsts if f[0] in ("transformers", "trajprep", "kill")] == [
        ["transformers", "serve"], ["trajprep", "predict"], ["trajprep", "eval"], ["kill", '"$server"']]
    assert re.search(r"^transformers serve sft-eth --host 127\.0\.0\.1 ", block, re.M)  # loopback only

    # the test file's framing and system prompt are the training stream's: train_sft.py's own dataset
    train_command = " ".join(line.rstrip("\\ ") for line in first.splitlines() if "train_sft.py" in line or line.startswith(" "))
    words = [w.replace("${STEPS:-3000}", "6") for w in shlex.split(train_command)[2:]]
    args = script.parse_args([*[w if w != "store" else str(folder / "store") for w in words]])
    exported = [json.loads(line) for line in (folder / "corpus" / "eth-test-8-12-meter.messages.json").read_text().splitlines()]
    args.phase = "test"
    assert [r["messages"] for r in script.stream_dataset(args)] == [r["messages"] for r in exported]
    args.phase, args.limit = "train", 3
    trained = [r["messages"] for r in script.stream_dataset(args)]
    assert {tuple(t["role"] for t in m) for m in trained} == {tuple(t["role"] for t in m) for m in (r["messages"] for r in exported)} == {("user", "assistant")}
    question = exported[0]["messages"][0]["content"].split("\n")[0]
    assert all(m[0]["content"].split("\n")[0] == question for m in trained)  # plain framing: question, newline, context

    assert shutil.which("curl"), "the block waits for the server with curl"
    port = free_port()
    env = doc_env(folder, data_root, PORT=str(port), SAMPLES="1", MAX_TOKENS="8")
    # its own process group: the server the block puts in the background is ended with it
    proc = subprocess.Popen(["bash", "-euo", "pipefail", "-c", block], cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=SERVE_BLOCK_S)
        assert proc.returncode == 0, out[-3000:] + err[-5000:]
        deadline = time.monotonic() + 30
        while not port_closed(port):
            assert time.monotonic() < deadline, "the block's kill left the server listening"
            time.sleep(0.2)
    finally:
        stop_group(proc)
    lines = [json.loads(line) for line in (folder / "preds" / "eth-test-meter.jsonl").read_text().splitlines()]
    assert len(lines) == len(exported) == 181
    assert sorted(d["id"] for d in lines) == sorted(r["id"] for r in exported)
    assert all(len(d["prediction"]) == 1 for d in lines)
    # what predict recorded sending: the training command's framing and (no) system prompt
    (selection,) = json.loads((folder / "preds" / "predict.json").read_text())["selections"].values()
    assert args.system_prompt is None and selection["chat"] == {"framing": args.chat_framing, "system_prompt_sha256": None}
    assert selection["model"] == "sft-eth" and selection["endpoint"] == f"http://127.0.0.1:{port}/v1"
    assert "181 records answered (181 answers), 181 requests" in out
    table = {m.group(1).strip(): m.group(2) for m in re.finditer(r"^(.+?)\s+(\d+\.\d+/\d+\.\d+)\s*$", out, re.M)}
    assert set(table) == {"sft-eth (best of 1)", "Stop", "Linear", "Kalman"}, out
    assert re.search(r"^method\s+eth\s*$", out, re.M) and "targets: eth 181" in out
