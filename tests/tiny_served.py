"""A tiny Llama whose replies are known, and ``transformers serve`` running it on 127.0.0.1 (no hub access).

The model is a real ``LlamaForCausalLM`` made from a config with random weights, whose embeddings and
head are then set to a bigram table over a character-level tokenizer with a few whole-reply tokens:
the next token depends on the last one only (``rules``: last token -> next token), so what it says is
known while the server does everything as for any model (chat template, sampling, ``max_tokens``,
``finish_reason``, token counts). Used by the zero-shot and the predict tests.
"""

from __future__ import annotations

import contextlib
import os
import socket
import string
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

EOS = "</s>"
STARTUP_S = 120         # the server must answer /health within this (15 s on 2 idle cores, 50 s at load 12)


def build_bigram_model(out: Path, words: list[str], rules: dict[str, str]) -> Path:
    """The tiny Llama and its tokenizer saved as a model directory: ``words`` are added as whole
    tokens; after the token ``a`` it says ``rules[a]`` (``EOS`` ends the reply)."""
    import torch
    from tokenizers import Tokenizer, decoders, models
    from transformers import AddedToken, LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

    chars = [c for c in string.printable if c not in "\t\r\x0b\x0c"]
    vocab = {t: i for i, t in enumerate(["<unk>", "<s>", EOS, *chars])}
    core = Tokenizer(models.BPE(vocab=vocab, merges=[], unk_token="<unk>"))  # no merges: one token a character
    core.decoder = decoders.Fuse()
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=core, unk_token="<unk>", bos_token="<s>", eos_token=EOS)
    tokenizer.add_tokens([AddedToken(w, normalized=False) for w in words])
    # the conversation's texts one after the other: the last character of the prompt picks the reply
    tokenizer.chat_template = "{% for m in messages %}{{ m['content'] }}{% endfor %}"
    torch.manual_seed(0)
    config = LlamaConfig(
        vocab_size=len(tokenizer), hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2,
        num_key_value_heads=2, max_position_embeddings=8192, bos_token_id=1, eos_token_id=2, pad_token_id=0, tie_word_embeddings=False,
    )
    if len(rules) > config.hidden_size:
        raise ValueError(f"at most {config.hidden_size} rules")
    model = LlamaForCausalLM(config)
    ids = tokenizer.convert_tokens_to_ids
    rows = [ids(a) for a in rules]
    with torch.no_grad():
        layer = model.model.layers[0]
        layer.self_attn.o_proj.weight.zero_()   # the layer adds nothing to the residual: logits = f(last token)
        layer.mlp.down_proj.weight.zero_()
        embed, head = model.model.embed_tokens.weight, model.lm_head.weight
        embed[rows] = 0.0
        for axis, row in enumerate(rows):
            embed[row, axis] = 1.0
        head.zero_()
        for axis, after in enumerate(rules.values()):
            head[ids(after), axis] = 40.0
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serve(model: Path, root: Path) -> Iterator[tuple[subprocess.Popen, str, Path]]:
    """``transformers serve MODEL`` (pinned to it) on 127.0.0.1, started (not yet answering: call
    :func:`wait_healthy`); stopped on exit. Yields the process, the base URL and the log."""
    port = free_port()
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "HF_HOME": str(root / "hf-home"), "NO_PROXY": "127.0.0.1"}
    log_path = root / "serve.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "transformers.cli.transformers", "serve", str(model), "--host", "127.0.0.1", "--port", str(port),
             "--device", "cpu", "--log-level", "warning"],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )
    try:
        yield proc, f"http://127.0.0.1:{port}", log_path
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=15)


def wait_healthy(proc: subprocess.Popen, url: str, log: Path, startup_s: float = STARTUP_S) -> str:
    """The ``/v1`` endpoint once the server answers ``/health`` (bounded wait)."""
    deadline = time.monotonic() + startup_s
    while True:
        if proc.poll() is not None:
            raise AssertionError(f"transformers serve exited ({proc.returncode}):\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(url + "/health", timeout=2.0, trust_env=False).status_code == 200:
                return url + "/v1"
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"transformers serve did not answer within {startup_s} s:\n{log.read_text()[-3000:]}")
        time.sleep(0.25)
