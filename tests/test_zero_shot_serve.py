"""``trajprep zero-shot run`` against a real OpenAI-compatible server: ``transformers serve`` (the
``transformers[serving]`` extra) on 127.0.0.1, serving a tiny Llama built here (no hub access).

The model is a real ``LlamaForCausalLM`` made from a config with random weights, whose embeddings and
head are then set to a bigram table over a character-level tokenizer with two whole-reply tokens, so
that what it says is known while the server does everything as for any model (chat template,
sampling at the protocol's temperatures, ``max_tokens``, ``finish_reason``, token counts):

- a prompt ending in ``]`` (turn 1: the observed points) gets ``la la la ...`` until the token limit
  (``finish_reason`` ``length``);
- a prompt ending in ``.`` (turn 1 once the first hint is appended at the 5th counted retry, and
  turns 2-4) gets five valid lists of 12 points in one token, then the end-of-sequence token.

So each pedestrian takes exactly 6 + 1 + 1 + 1 calls: 5 cut-off replies (verdict ``length``), then 4
valid ones. The tests prove that the client works with this server: the dump, the server's token
counts (checked against the tokenizer's own count of each rendered prompt), the length-cut counts
and the rejected replies; and that a wrong ``--model`` stops at once with the server's message and
leaves nothing that blocks the corrected command.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from tiny_served import EOS, build_bigram_model, serve, wait_healthy

from trajprep.zero.protocol import HINTS, TURNS, Conversation

MAX_TOKENS = 8          # the cut-off replies' length (--max-tokens)
CUT = "la "             # the token of the cut-off replies
# the valid reply: 5 lists of 12 points, one token of the vocabulary
VALID = "\n".join("[" + ", ".join(f"({0.1 * k + 0.3 * s:.2f}, {1.0 + 0.2 * s:.2f})" for s in range(1, 13)) + "]" for k in range(5))
STARTUP_S = 120         # the server must answer /health within this (15 s on 2 idle cores, 50 s at load 12)


def build_model(root: Path) -> Path:
    """The tiny Llama and its tokenizer, saved as a local model directory."""
    # "]" -> "la ", "la " -> "la ", "." -> the valid reply, the valid reply -> </s>
    return build_bigram_model(root / "tiny-llama", [VALID, CUT], {"]": CUT, ".": VALID, VALID: EOS, CUT: CUT})


@pytest.fixture(scope="module")
def server_process(tmp_path_factory: pytest.TempPathFactory):
    """``transformers serve MODEL`` (pinned to the tiny model) on 127.0.0.1, started (not yet
    answering: the prompts are built meanwhile); stopped after the module."""
    root = tmp_path_factory.mktemp("serve")
    model = build_model(root)
    with serve(model, root) as (proc, url, log):
        yield proc, model, url, log


@pytest.fixture(scope="module")
def eth_prompts(server_process, tmp_path_factory: pytest.TempPathFactory, eth_ucy_store: Path, cli) -> Path:
    out = tmp_path_factory.mktemp("serve-prompts") / "prompts"
    cli("zero-shot", "prompts", "--store", eth_ucy_store, "--folds", "eth", "--out", out)
    return out


@pytest.fixture(scope="module")
def served(server_process, eth_prompts: Path) -> tuple[Path, str]:
    """The model directory and the endpoint, once the server answers ``/health`` (bounded wait)."""
    proc, model, url, log = server_process
    return model, wait_healthy(proc, url, log, STARTUP_S)


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def expected_prompt_tokens(model: Path, obs: list) -> int:
    """The prompt tokens of one pedestrian's 9 calls, as the model's own tokenizer counts the
    rendered conversation (the protocol replayed with the replies the model gives)."""
    from transformers import AutoTokenizer

    tokenizer = AutoTokenizer.from_pretrained(model)
    conv = Conversation(np.asarray(obs))
    total = 0
    while not conv.finished:
        messages, _ = conv.next_request()
        total += len(tokenizer.apply_chat_template(messages, tokenize=True, return_dict=True)["input_ids"])
        ends_with_dot = messages[-1]["content"].endswith(".")
        conv.feed(VALID if ends_with_dot else CUT * MAX_TOKENS, cut=not ends_with_dot)
    return total


def test_run_against_transformers_serve(served, eth_prompts: Path, tmp_path: Path, cli) -> None:
    """Three eth pedestrians through the real CLI: the dump, the server's token counts, the
    length-cut replies counted apart (summary, notice, dump, rejected.jsonl) and `eval zero-shot`."""
    model, endpoint = served
    out = tmp_path / "run"
    result = cli("zero-shot", "run", "--prompts", eth_prompts, "--folds", "eth", "--limit", "3", "--endpoint", endpoint,
                 "--model", model, "--max-tokens", MAX_TOKENS, "--concurrency", "2", "--wait-scale", "0", "--no-progress", "--out", out)
    assert "3 conversations finished (0 given up), 27 requests" in result.stdout
    assert "verdicts: 15 length, 12 valid" in result.stdout
    assert "15 replies cut off at the token limit (finish_reason 'length', --max-tokens 8); 15 of them rejected" in result.stdout
    assert "does not list" not in result.stderr
    (warning,) = [line for line in result.stderr.splitlines() if line.startswith("warning: ")]
    assert f"cut off at the token limit ({MAX_TOKENS} tokens, finish_reason 'length', --max-tokens {MAX_TOKENS})" in warning

    valid = [[[float(f"{0.1 * k + 0.3 * s:.2f}"), float(f"{1.0 + 0.2 * s:.2f}")] for s in range(1, 13)] for k in range(5)]
    targets = read_jsonl(eth_prompts / "eth-targets.jsonl")[:3]
    lines = {d["custom_id"]: d for d in read_jsonl(out / "dump.jsonl")}
    assert sorted(lines) == sorted(t["custom_id"] for t in targets)
    for target in targets:
        d = lines[target["custom_id"]]
        assert d["status"] == "complete" and d["model"] == str(model) and d["samples"] == valid * TURNS
        assert d["replies"] == [VALID] * TURNS
        assert d["turns"] == [{"calls": 6, "retries": 5, "reasons": {"length": 5, "valid": 1}}] + [{"calls": 1, "retries": 0, "reasons": {"valid": 1}}] * 3
        # the server's counts: 8 tokens a cut-off reply; the valid reply and </s> are 2
        assert d["usage"] == {"requests": 9, "prompt_tokens": expected_prompt_tokens(model, target["obs"]),
                              "completion_tokens": 5 * MAX_TOKENS + 4 * 2, "length_cut": 5}
    assert HINTS[0][0] == 5   # why turn 1 takes 6 calls: the first hint ends the prompt with "."
    rejected = {r["custom_id"]: r for r in read_jsonl(out / "rejected.jsonl")}
    assert sorted(rejected) == sorted(lines)
    for r in rejected.values():
        assert r["more"] == 0 and [(x["turn"], x["call"], x["temperature"], x["reason"], x["finish_reason"], x["text"]) for x in r["rejected"]] == [
            (1, call, 0.7, "length", "length", CUT * MAX_TOKENS) for call in range(1, 6)
        ]
    report = cli("eval", "zero-shot", out, "--methods", "")
    assert "verdicts (3 pedestrians, 27 calls): 15 length, 12 valid" in report.stdout
    assert "  length: 15 (15 kept in rejected.jsonl), e.g." in report.stdout and f"(24 chars, finish_reason length): '{CUT * MAX_TOKENS}'" in report.stdout


def test_wrong_model_stops_at_once_and_the_corrected_command_runs(served, eth_prompts: Path, tmp_path: Path, cli) -> None:
    """The server is pinned to the tiny model: another --model gets HTTP 400, which ends the run at
    once with the server's words and what to fix; the same --out then takes the right model."""
    model, endpoint = served
    out = tmp_path / "run"
    args = ("zero-shot", "run", "--prompts", eth_prompts, "--folds", "eth", "--limit", "1", "--endpoint", endpoint,
            "--max-tokens", MAX_TOKENS, "--wait-scale", "1", "--no-progress", "--out", out)
    started = time.monotonic()
    wrong = cli(*args, "--model", "gpt-4o-mini", check=False)
    assert wrong.returncode == 2 and time.monotonic() - started < 5 + 10   # no 30-60 s retry wait (10 s: starting Python)
    assert f"note: the server does not list model 'gpt-4o-mini' (it lists: {model})" in wrong.stderr
    error = wrong.stderr.strip().splitlines()[-1]
    assert error.startswith("error: ") and f"HTTP 400 (check --model; the server it lists: {model}): Server is pinned to '{model}'; requested 'gpt-4o-mini'." in error
    fixed = cli(*args, "--model", model)
    assert "1 conversations finished (0 given up), 9 requests" in fixed.stdout and "now records" in fixed.stderr
    (line,) = read_jsonl(out / "dump.jsonl")
    assert line["status"] == "complete" and line["model"] == str(model)
