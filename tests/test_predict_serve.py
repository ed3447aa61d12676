"""``trajprep predict`` against a real ``transformers serve`` on 127.0.0.1 (tests/tiny_served.py):
a tiny Llama whose every reply to a prompt ending in ``.`` or ``:`` is one forecast answer in the
corpus's words, then the end of the sequence. The server ignores ``n`` (it says so in its log), so
the client asks one answer per request after the first reply.

Proven here: the chat form of an exported messages corpus goes through the server's chat template
and comes back as readable answers; a run killed with SIGKILL mid-way is resumed without asking any
finished record again (the request count is exactly the missing records' answers, the finished lines
stay byte for byte); `--format t5` through the server's /v1/completions; `eval predictions` scores
the folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tiny_served import EOS, build_bigram_model, serve, wait_healthy

ANSWER = "Pedestrian 0 will move along the trajectory [" + ", ".join(f"({8.0 - 0.5 * i:.2f}, 6.50)" for i in range(12)) + "] for the next 12 frames."
SYSTEM = "You forecast pedestrians' paths."
LIMIT = 20              # records of the killed run
SAMPLES = 3
KILL_AFTER = 2          # finished records before the kill
RUN_LIMIT_S = 240       # bound on any one wait of this module


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory):
    """The tiny model served (pinned) on 127.0.0.1 while the module runs."""
    root = tmp_path_factory.mktemp("predict-serve")
    # "." (a chat prompt's last character) and ":" (the T5 prompt's "answer:") -> the answer -> </s>
    model = build_bigram_model(root / "tiny-forecaster", [ANSWER], {".": ANSWER, ":": ANSWER, ANSWER: EOS})
    with serve(model, root) as (proc, url, log):
        yield proc, model, url, log


@pytest.fixture(scope="module")
def corpus(server, tmp_path_factory: pytest.TempPathFactory, eth_ucy_store: Path, cli) -> Path:
    """eth test, variant meter, as messages with a system prompt (exported while the server starts)."""
    out = tmp_path_factory.mktemp("predict-serve-corpus") / "messages"
    cli("export", "--store", eth_ucy_store, "--split", "leave-one-out", "--folds", "eth", "--phases", "test", "--variants", "meter",
        "--format", "messages", "--system-prompt", SYSTEM, "--out", out)
    return out


@pytest.fixture(scope="module")
def served(server, corpus: Path) -> tuple[Path, str]:
    proc, model, url, log = server
    return model, wait_healthy(proc, url, log)


def args(corpus: Path, endpoint: str, model: Path, out: Path, *extra: object) -> list[str]:
    return ["predict", "--corpus", str(corpus), "--fold", "eth", "--variant", "meter", "--endpoint", endpoint, "--model", str(model),
            "--out", str(out), "--wait-scale", "0", "--no-progress", *map(str, extra)]


def complete_lines(path: Path) -> list[bytes]:
    data = path.read_bytes() if path.exists() else b""
    return data.splitlines(keepends=True)[: data.count(b"\n")]


def test_sigkill_mid_run_then_resume_repeats_nothing(served, corpus: Path, tmp_path: Path, cli) -> None:
    """SIGKILL of `trajprep predict` after a few records, then the same command: the finished
    lines are kept byte for byte, only the missing records are asked (requests = their answers), every
    answer is valid, and `eval predictions` scores all LIMIT records best of SAMPLES."""
    model, endpoint = served
    out = tmp_path / "pred"
    path = out / "eth-test-meter.jsonl"
    command = [sys.executable, "-m", "trajprep", *args(corpus, endpoint, model, out, "--limit", LIMIT, "--samples", SAMPLES, "--concurrency", 1)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + RUN_LIMIT_S
    try:
        while len(complete_lines(path)) < KILL_AFTER:
            assert proc.poll() is None, f"predict ended before the kill:\n{proc.communicate()}"
            assert time.monotonic() < deadline, "no record finished in time"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    kept = complete_lines(path)
    assert KILL_AFTER <= len(kept) < LIMIT
    resumed = cli(*args(corpus, endpoint, model, out, "--limit", LIMIT, "--samples", SAMPLES, "--concurrency", 1))
    left = LIMIT - len(kept)
    assert f"{len(kept)} records already in eth-test-meter.jsonl, {left} to run" in resumed.stderr
    assert f"{left} records answered ({left * SAMPLES} answers), {left * SAMPLES} requests" in resumed.stdout
    assert f"answers: {left * SAMPLES} valid" in resumed.stdout and "n: not honoured" in resumed.stdout
    assert path.read_bytes().startswith(b"".join(kept))
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert sorted(d["id"] for d in lines) == list(range(LIMIT))
    assert all(d["prediction"] == [ANSWER] * SAMPLES and d["finish_reasons"] == ["stop"] * SAMPLES for d in lines)
    report = cli("eval", "predictions", out, "--json", tmp_path / "report.json")
    assert f"{model} (best of {SAMPLES})" in report.stdout
    (score,) = json.loads((tmp_path / "report.json").read_text())["scores"]
    assert score["table"]["targets"] == {"eth": LIMIT}
    forecast = score["reports"]["eth"]["types"]["forecast"]
    assert forecast["parse_failures"] == 0 and forecast["missing"] == 0 and forecast["samples"] == LIMIT * SAMPLES


def test_t5_prompt_through_the_completions_endpoint(served, corpus: Path, tmp_path: Path, cli) -> None:
    """--format t5: the paper's prompt to the server's /v1/completions, answers read back."""
    model, endpoint = served
    result = cli(*args(corpus, endpoint, model, tmp_path / "t5", "--limit", 2, "--samples", 2, "--format", "t5"))
    assert "2 records answered (4 answers), 4 requests" in result.stdout and "answers: 4 valid" in result.stdout
    assert "/v1/completions" in result.stderr
