#!/usr/bin/env python
"""Fine-tune a chat model on trajprep's chat corpus with TRL's ``SFTTrainer`` (docs/llm-finetuning.md).

Two sources of the same records (``trajprep.corpus.stream``: stream = file, byte for byte):

- ``--corpus DIR``: a file of ``trajprep export --format messages|prompt-completion``,
  ``DIR/<fold>-<phase>-8-12-<variant>.<format>.json`` (or ``.json.zst`` / ``.json.gz``);
- ``--store DIR``: the records generated from a track store while training, never written
  (``trajprep.corpus.iterable.hf_iterable_dataset``); ``--augment sample`` shows one drawn
  augmentation of each train target per epoch, drawn anew each epoch (the trainer calls ``set_epoch``).

The loss is on the answers only: ``messages`` trains with TRL's ``assistant_only_loss`` (the chat
template's ``{% generation %}`` span: the answer and its end-of-turn token; TRL swaps in a training
template for the common model families), ``prompt-completion`` with ``completion_only_loss`` (every
token after the prompt's generation prompt). ``--lora`` trains a PEFT LoRA adapter instead of every
weight; OUT then holds the merged model (what a server loads) and OUT/adapter the adapter alone.

OUT gets the model and tokenizer (``save_pretrained``: ``vllm serve OUT`` / ``transformers serve``
read it) and ``train_summary.json``: steps, the logged losses, and how many tokens carried the
loss (counted in every batch trained on). Example::

    python examples/train_sft.py --corpus corpus --fold eth --variant meter --format messages \\
        --model HuggingFaceTB/SmolLM2-135M-Instruct --out sft-eth --max-steps 300
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FORMATS = ("messages", "prompt-completion")
# the turn columns TRL reads; the metadata (ids, trajectories) stays in the file for evaluation
TURN_COLUMNS = {"messages": ["messages"], "prompt-completion": ["prompt", "completion"]}
SUMMARY_FILE = "train_summary.json"
ADAPTER_DIR = "adapter"


class TrainSetupError(Exception):
    """A missing corpus file, an unusable output directory or contradicting options (one line to the user)."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(prog="train_sft.py", description=__doc__.split("\n\n")[0])
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--corpus", type=Path, help="corpus directory of `trajprep export --format messages|prompt-completion`")
    source.add_argument("--store", type=Path, help="track store to stream the records from instead (nothing written)")
    p.add_argument("--split", default="leave-one-out", help="split of --store (default: leave-one-out)")
    p.add_argument("--fold", required=True, help="fold, e.g. eth")
    p.add_argument("--phase", default="train", help="phase to train on (default: train)")
    p.add_argument("--variant", default="meter", help="corpus variant, e.g. meter, meter-multimodal (default: meter)")
    p.add_argument("--format", dest="form", choices=FORMATS, default="messages", help="chat form (default: messages)")
    p.add_argument("--chat-framing", choices=("plain", "t5"), default="plain", help="--store: user text framing, as export's (default: plain)")
    p.add_argument("--system-prompt", default=None, metavar="TEXT|FILE", help="--store: a first system turn, as export's (default: none)")
    p.add_argument("--augment", choices=("all", "sample"), default="all", help="--store: every augmentation (the file's) or one drawn per target and epoch")
    p.add_argument("--shards", type=int, default=16, help="--store: stream shards (default: 16)")
    p.add_argument("--model", required=True, help="base model: a directory or a Hugging Face Hub id (a decoder with a chat template)")
    p.add_argument("--out", required=True, type=Path, help="output directory (new or empty)")
    p.add_argument("--lora", action="store_true", help="train a LoRA adapter (PEFT) instead of every weight")
    p.add_argument("--lora-r", type=int, default=16, help="LoRA rank (default: 16)")
    p.add_argument("--lora-alpha", type=int, default=32, help="LoRA alpha (default: 32)")
    p.add_argument("--max-steps", type=int, default=-1, help="optimizer steps (default: --epochs over the file; required with --store)")
    p.add_argument("--epochs", type=float, default=1.0, help="epochs over a --corpus file (default: 1)")
    p.add_argument("--batch-size", type=int, default=8, help="records per device and step (default: 8)")
    p.add_argument("--grad-accum", type=int, default=1, help="gradient accumulation steps (default: 1)")
    p.add_argument("--lr", type=float, default=None, help="learning rate (default: 2e-5, with --lora 2e-4)")
    # no cut by default: TRL cuts a longer record's end, which is its answer (and then drops it unseen)
    p.add_argument("--max-length", type=int, default=None, help="cut records to N tokens (default: none; a cut record loses its answer)")
    p.add_argument("--logging-steps", type=int, default=10, help="log the loss every N steps (default: 10)")
    p.add_argument("--save-steps", type=int, default=0, help="write a checkpoint every N steps (default: 0, none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trainer and of --augment sample (default: 0)")
    p.add_argument("--shuffle", action="store_true", help="--store: shuffle through a 1,000-record buffer (a --corpus file is always shuffled, by the trainer)")
    p.add_argument("--cache-dir", type=Path, default=None, help="--corpus: the datasets cache of the file's Arrow copy (default: Hugging Face's)")
    p.add_argument("--limit", type=int, default=None, help="only the first N records (a quick trial; --store: the first N of every epoch)")
    args = p.parse_args(argv)
    if args.store is not None and args.max_steps <= 0:
        p.error("--store streams the records: give --max-steps (a stream has no length to count epochs by)")
    if args.corpus is not None and (args.augment != "all" or args.system_prompt is not None or args.chat_framing != "plain" or args.shuffle):
        p.error("--augment, --system-prompt, --chat-framing and --shuffle are for --store; a --corpus file has them fixed by its export")
    for name in ("batch_size", "grad_accum", "logging_steps", "shards", "lora_r", "limit", "max_length"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    return args


def corpus_file(corpus: Path, fold: str, phase: str, variant: str, form: str) -> Path:
    """The exported chat file of (fold, phase, variant, form), plain or compressed."""
    from trajprep.corpus.chat import chat_filename
    from trajprep.corpus.variants import Variant

    name = chat_filename(Variant.parse(variant).filename(fold, phase), form)
    for candidate in (name, name + ".zst", name + ".gz"):
        if (corpus / candidate).is_file():
            return corpus / candidate
    raise TrainSetupError(
        f"{corpus / name}: no such corpus file (nor .zst / .gz); write it with `trajprep export --store STORE --out {corpus} "
        f"--folds {fold} --phases {phase} --variants {variant} --format {form}`"
    )


def file_dataset(path: Path, form: str, limit: int | None = None, cache_dir: Path | None = None) -> Any:
    """The file's records as a ``datasets.Dataset`` of their turn columns (Arrow-backed, memory-mapped;
    the trainer draws them in a random order each epoch)."""
    import datasets

    ds = datasets.load_dataset("json", data_files=str(path), split="train", cache_dir=None if cache_dir is None else str(cache_dir))
    missing = [c for c in TURN_COLUMNS[form] if c not in ds.column_names]
    if missing:
        raise TrainSetupError(f"{path}: records have no {', '.join(missing)} (not a {form} export?)")
    ds = ds.select_columns(TURN_COLUMNS[form])
    return ds if limit is None else ds.select(range(min(limit, len(ds))))


def stream_dataset(args: argparse.Namespace) -> Any:
    """The records generated from the store as a ``datasets.IterableDataset`` (turn columns only)."""
    from trajprep.corpus.chat import ChatForm, read_system_prompt
    from trajprep.corpus.iterable import hf_iterable_dataset

    system = None if args.system_prompt is None else read_system_prompt(args.system_prompt)
    chat = ChatForm(args.form, args.chat_framing, system)
    ds = hf_iterable_dataset(
        args.store, args.split, args.fold, args.phase, args.variant, n_shards=args.shards, augment=args.augment, seed=args.seed, chat=chat,
    )
    ds = ds.select_columns(TURN_COLUMNS[args.form])
    if args.limit is not None:
        ds = ds.take(args.limit)
    # a buffer, not a global shuffle: the stream has no index; set_epoch reseeds it too
    return ds.shuffle(seed=args.seed, buffer_size=1000) if args.shuffle else ds


@dataclass
class LossTokenCount:
    """Tokens of every batch the model trained on: those that carry the loss (label != -100) and all
    real (unpadded) ones."""

    loss_tokens: int = 0
    tokens: int = 0
    records: int = 0
    trainable_parameters: int = 0  # with --lora: the adapter's only
    parameters: int = 0
    batches: list[dict[str, Any]] = field(default_factory=list)
    keep: int = 0  # batches kept (on the CPU) for inspection: tests decode their loss tokens

    def add(self, batch: dict[str, Any]) -> None:
        labels, mask = batch["labels"], batch.get("attention_mask")
        self.loss_tokens += int((labels != -100).sum())
        self.tokens += int(mask.sum()) if mask is not None else int(labels.numel())
        self.records += int(labels.shape[0])
        if len(self.batches) < self.keep:
            self.batches.append({k: v.detach().cpu().clone() for k, v in batch.items() if hasattr(v, "detach")})


def count_trained_batches(trainer: Any, count: LossTokenCount) -> None:
    """Count each batch where the loss is computed on it: the collator also builds the batch the data
    loader fetches ahead, which a run ending at --max-steps never trains on."""
    compute_loss = trainer.compute_loss

    def counted(model: Any, inputs: dict[str, Any], *args: Any, **kwargs: Any) -> Any:
        count.add(inputs)
        return compute_loss(model, inputs, *args, **kwargs)

    trainer.compute_loss = counted


def build_trainer(args: argparse.Namespace, dataset: Any, keep_batches: int = 0) -> tuple[Any, LossTokenCount]:
    """The ``SFTTrainer`` for the parsed arguments and dataset, and the count of what it trains on."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer
    from trl import SFTConfig, SFTTrainer

    tokenizer = AutoTokenizer.from_pretrained(args.model)
    if not getattr(tokenizer, "chat_template", None):
        raise TrainSetupError(f"{args.model}: the tokenizer has no chat template (use an instruct/chat model, or set one)")
    bf16 = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    # every weight trained: float32 weights under bf16 autocast (Adam's updates are lost in bf16
    # weights); LoRA: the frozen base in bf16 halves its memory, the adapter still trains in float32
    model = AutoModelForCausalLM.from_pretrained(args.model, dtype=torch.bfloat16 if bf16 and args.lora else torch.float32)
    config = SFTConfig(
        output_dir=str(args.out),
        max_steps=args.max_steps,
        num_train_epochs=args.epochs,
        per_device_train_batch_size=args.batch_size,
        gradient_accumulation_steps=args.grad_accum,
        learning_rate=args.lr if args.lr is not None else (2e-4 if args.lora else 2e-5),
        max_length=args.max_length,
        # messages: the loss on the template's assistant spans; prompt-completion: on the completion
        assistant_only_loss=args.form == "messages",
        completion_only_loss=True if args.form == "prompt-completion" else None,
        logging_steps=args.logging_steps,
        save_strategy="steps" if args.save_steps > 0 else "no",
        save_steps=args.save_steps if args.save_steps > 0 else 500,
        seed=args.seed,
        data_seed=args.seed,
        bf16=bf16,
        dataloader_pin_memory=torch.cuda.is_available(),
        report_to="none",
    )
    peft_config = None
    if args.lora:
        from peft import LoraConfig

        peft_config = LoraConfig(r=args.lora_r, lora_alpha=args.lora_alpha, lora_dropout=0.0, target_modules="all-linear", task_type="CAUSAL_LM")
    trainer = SFTTrainer(model=model, args=config, train_dataset=dataset, processing_class=tokenizer, peft_config=peft_config)
    count = LossTokenCount(keep=keep_batches)
    count.parameters = sum(p.numel() for p in trainer.model.parameters())
    count.trainable_parameters = sum(p.numel() for p in trainer.model.parameters() if p.requires_grad)
    count_trained_batches(trainer, count)
    return trainer, count


def losses(trainer: Any) -> list[tuple[int, float]]:
    """(step, loss) of each logged training loss."""
    return [(int(e["step"]), float(e["loss"])) for e in trainer.state.log_history if "loss" in e and "step" in e]


def save(trainer: Any, args: argparse.Namespace, count: LossTokenCount, seconds: float, source: str) -> dict[str, Any]:
    """The model (merged, with --lora; the adapter in OUT/adapter), the tokenizer and the summary."""
    tokenizer = trainer.processing_class
    if args.lora:
        trainer.model.save_pretrained(args.out / ADAPTER_DIR)
        trainer.model.merge_and_unload().save_pretrained(args.out)
    else:
        trainer.save_model(str(args.out))
    tokenizer.save_pretrained(args.out)
    logged = losses(trainer)
    summary = {
        "model": args.model,
        "source": source,
        "format": args.form,
        "lora": args.lora,
        "steps": trainer.state.global_step,
        "records": count.records,
        "loss_first": logged[0][1] if logged else None,
        "loss_last": logged[-1][1] if logged else None,
        "losses": logged,
        # the trainer's mean over the whole run (logged even when --logging-steps is above the steps)
        "train_loss": next((float(e["train_loss"]) for e in trainer.state.log_history if "train_loss" in e), None),
        "loss_tokens": count.loss_tokens,
        "tokens": count.tokens,
        "loss_token_share": count.loss_tokens / count.tokens if count.tokens else None,
        "trainable_parameters": count.trainable_parameters,
        "parameters": count.parameters,
        "seconds": round(seconds, 2),
    }
    # temporary name, fsync, rename: a killed run never leaves half a summary
    tmp = args.out / f".{SUMMARY_FILE}.{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(json.dumps(summary, indent=2) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, args.out / SUMMARY_FILE)
    return summary


def check_out(out: Path) -> None:
    """OUT must be new or empty: a model directory's files are never overwritten."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TrainSetupError(f"{out}: exists and is not an empty directory; choose a new --out")


def run(args: argparse.Namespace, keep_batches: int = 0) -> tuple[Any, dict[str, Any], LossTokenCount]:
    """Build the dataset and trainer, train, save; the trainer, the summary and the token count."""
    check_out(args.out)
    if args.corpus is not None:
        path = corpus_file(args.corpus, args.fold, args.phase, args.variant, args.form)
        dataset, source = file_dataset(path, args.form, args.limit, args.cache_dir), str(path)
    else:
        dataset, source = stream_dataset(args), f"stream {args.store} {args.split} {args.fold} {args.phase} {args.variant} augment={args.augment}"
    trainer, count = build_trainer(args, dataset, keep_batches)
    t0 = time.perf_counter()
    trainer.train()
    summary = save(trainer, args, count, time.perf_counter() - t0, source)
    return trainer, summary, count


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        _, s, _ = run(args)
    except TrainSetupError as exc:
        print(f"train_sft.py: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a trajprep error (unknown variant, fold, missing store) is one line too
        from trajprep.errors import TrajprepError

        if isinstance(exc, TrajprepError):
            print(f"train_sft.py: error: {exc}", file=sys.stderr)
            return 2
        raise
    first, last = s["loss_first"], s["loss_last"]
    share = s["loss_token_share"]
    print(
        f"{s['steps']} steps, {s['records']:,} records, loss {first if first is None else f'{first:.4f}'} -> "
        f"{last if last is None else f'{last:.4f}'}, {s['loss_tokens']:,} of {s['tokens']:,} tokens carry the loss "
        f"({'-' if share is None else f'{100 * share:.1f} %'}), {s['seconds']:.1f} s -> {args.out}"
    )
    if last is not None and not math.isfinite(last):
        print("train_sft.py: warning: the last loss is not finite", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
