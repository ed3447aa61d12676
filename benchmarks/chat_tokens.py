"""Tokens and requests per target of a chat corpus file: what training and prediction cost.

For one file of ``trajprep export --format messages`` (or ``prompt-completion``), per record type:
records, records per target, and the mean tokens of the prompt (the chat template's rendering up to
the assistant's generation prompt) and of the answer (the assistant content and the template's end
of turn); then per target: training tokens (every record of the target once) and what predicting
costs at 20 samples — one request with ``n=20`` (prompt once, 20 answers) or 20 requests (prompt 20
times). Counted three ways:

- ``--tokenizer DIR``: a Hugging Face tokenizer directory with a chat template (the base model's);
- ``openai-like``: the rule of trajprep's fake server (trajprep/zero/fake_server.py: each word, each
  run of at most 3 digits, each other non-space character one token, + 3 per message and 3 per
  reply), close to OpenAI's cl100k/o200k on this text;
- ``digit-each``: the same with every digit a token (tokenizers that split numbers into digits).

    python benchmarks/chat_tokens.py FILE [--tokenizer DIR] [--limit N] [--samples 20]
"""

from __future__ import annotations

import argparse
import collections
import json
import re
from pathlib import Path

from trajprep.zero.fake_server import TOKENS_PER_MESSAGE, TOKENS_PER_REPLY, count_tokens

DIGIT_EACH = re.compile(r" ?[A-Za-z]+| ?[0-9]| ?[^\sA-Za-z0-9]|\s+")


def turns(record: dict) -> tuple[list[dict], dict]:
    """(prompt turns, the assistant turn) of a record of either chat form."""
    if "messages" in record:
        return record["messages"][:-1], record["messages"][-1]
    return record["prompt"], record["completion"][0]


def rule_counts(prompt: list[dict], answer: dict, count) -> tuple[int, int]:
    return sum(TOKENS_PER_MESSAGE + count(m["content"]) for m in prompt) + TOKENS_PER_REPLY, count(answer["content"])


def tokenizer_counts(tokenizer, prompt: list[dict], answer: dict) -> tuple[int, int]:
    head = tokenizer.apply_chat_template(prompt, tokenize=True, add_generation_prompt=True, return_dict=True)["input_ids"]
    whole = tokenizer.apply_chat_template([*prompt, answer], tokenize=True, return_dict=True)["input_ids"]
    return len(head), len(whole) - len(head)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("file", type=Path)
    p.add_argument("--tokenizer", type=Path, default=None)
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--samples", type=int, default=20)
    args = p.parse_args()
    counters = {"openai-like": lambda r: rule_counts(*turns(r), count_tokens), "digit-each": lambda r: rule_counts(*turns(r), lambda t: len(DIGIT_EACH.findall(t)))}
    if args.tokenizer is not None:
        from transformers import AutoTokenizer

        tok = AutoTokenizer.from_pretrained(args.tokenizer)
        counters = {str(args.tokenizer): lambda r: tokenizer_counts(tok, *turns(r)), **counters}
    sums: dict[str, dict[str, list[int]]] = {name: collections.defaultdict(lambda: [0, 0, 0]) for name in counters}
    targets: set[tuple] = set()
    with open(args.file) as f:
        for i, line in enumerate(f):
            if args.limit is not None and i >= args.limit:
                break
            r = json.loads(line)
            targets.add((r["scene"], r["frame"], r["ped_id"]))
            for name, counter in counters.items():
                prompt, answer = counter(r)
                s = sums[name][r["type"]]
                s[0] += 1
                s[1] += prompt
                s[2] += answer
    n_targets = len(targets)
    print(f"{args.file.name}: {n_targets:,} targets")
    for name, by_type in sums.items():
        print(f"\n[{name}]")
        print(f"{'type':12} {'records':>8} {'per target':>10} {'prompt':>8} {'answer':>8}")
        train = 0
        for kind, (n, prompt, answer) in by_type.items():
            print(f"{kind:12} {n:8,} {n / n_targets:10.2f} {prompt / n:8.1f} {answer / n:8.1f}")
            train += prompt + answer
        n, prompt, answer = by_type["forecast"]
        one, ans = prompt / n, answer / n
        print(f"training: {train / n_targets:,.0f} tokens per target (every record once)")
        print(f"predict, {args.samples} samples: n={args.samples}: 1 request, {one + args.samples * ans:,.0f} tokens per target "
              f"({one:,.0f} prompt + {args.samples * ans:,.0f} completion); without n: {args.samples} requests, "
              f"{args.samples * (one + ans):,.0f} tokens")


if __name__ == "__main__":
    main()
