"""The LMTraj training stage's data path, as a consumer script (no trajprep import).

Written from the behaviour of the paper's Hugging Face seq2seq trainer (not its code): load the
corpus with ``datasets.load_dataset("json", ...)``, the tokenizer with
``AutoTokenizer.from_pretrained(dir, use_fast=not use_slow_tokenizer)``, tokenize ``observation``
and ``text_target=forecast`` (max lengths 512 / 128, truncation), collate with
``DataCollatorForSeq2Seq``, run ``model(**batch)`` on a T5 and step an optimiser, generate, and
decode either with ``tokenizer.batch_decode`` (fast setting) or with ``tokenizer.sp_model.decode``
after mapping ids >= ``sp_model.get_piece_size()`` to 0 (slow setting).

Run by the tests under each transformers version they check (a second environment holds 4.57.x),
so it must only use what both versions have. Runs every (tokenizer, setting) pair given and
prints a JSON list, one object per run; a stage that raised is reported in its object (stage,
exception), not raised. Exit 0 when every run finished.

    python tests/lmtraj_trainer_path.py --tokenizer DIR [--tokenizer DIR2] --train FILE --val FILE \
        --setting fast --setting slow [--steps N]
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback


def run(args: argparse.Namespace, tokenizer_dir: str, slow: bool) -> dict[str, object]:
    import torch
    import transformers
    from datasets import load_dataset
    from torch.utils.data import DataLoader
    from transformers import AutoTokenizer, DataCollatorForSeq2Seq, T5Config, T5ForConditionalGeneration

    result: dict[str, object] = {"transformers": transformers.__version__, "tokenizer": tokenizer_dir, "use_slow_tokenizer": slow}
    stage = "load tokenizer"
    try:
        tokenizer = AutoTokenizer.from_pretrained(tokenizer_dir, use_fast=not slow)
        result["tokenizer_class"] = type(tokenizer).__name__
        result["model_input_names"] = list(tokenizer.model_input_names)
        result["vocab"] = len(tokenizer)
        result["sentinel_ids"] = tokenizer.convert_tokens_to_ids(["<extra_id_0>", "<extra_id_99>"])

        stage = "load dataset"
        raw = load_dataset("json", data_files={"train": args.train, "validation": args.val})
        train_raw = raw["train"].select(range(min(args.train_records, len(raw["train"]))))
        val_raw = raw["validation"].select(range(min(args.val_records, len(raw["validation"]))))

        def preprocess(batch: dict[str, list]) -> dict[str, list]:
            inputs = tokenizer(batch["observation"], max_length=512, padding=False, truncation=True)
            targets = tokenizer(text_target=batch["forecast"], max_length=128, padding=False, truncation=True)
            inputs["labels"] = targets["input_ids"]
            return inputs

        stage = "tokenize"
        train_set = train_raw.map(preprocess, batched=True, remove_columns=train_raw.column_names)
        val_set = val_raw.map(preprocess, batched=True, remove_columns=val_raw.column_names)
        result["columns"] = sorted(train_set.column_names)
        result["sample_ids"] = val_set["input_ids"][:3] + val_set["labels"][:3]

        torch.manual_seed(0)
        config = T5Config(
            vocab_size=len(tokenizer), d_model=64, d_kv=16, d_ff=128, num_layers=2, num_decoder_layers=2,
            num_heads=4, dropout_rate=0.0, pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id,
            decoder_start_token_id=tokenizer.pad_token_id,
        )
        model = T5ForConditionalGeneration(config)
        collator = DataCollatorForSeq2Seq(tokenizer, model=model, label_pad_token_id=-100)
        loader = DataLoader(train_set, batch_size=16, shuffle=True, collate_fn=collator, generator=torch.Generator().manual_seed(0))
        optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)

        stage = "train"
        fixed = collator([train_set[i] for i in range(16)])
        model.eval()
        with torch.no_grad():
            result["loss_before"] = float(model(**fixed).loss)
        model.train()
        losses = []
        steps = 0
        while steps < args.steps:
            for batch in loader:
                outputs = model(**batch)
                outputs.loss.backward()
                optimizer.step()
                optimizer.zero_grad()
                losses.append(float(outputs.loss.detach()))
                steps += 1
                if steps == args.steps:
                    break
        model.eval()
        with torch.no_grad():
            result["loss_after"] = float(model(**fixed).loss)
        result["steps"] = steps

        stage = "generate"
        val_loader = DataLoader(val_set, batch_size=8, collate_fn=collator)
        decoded_labels: list[str] = []
        decoded_preds: list[str] = []
        for batch in val_loader:
            with torch.no_grad():
                generated = model.generate(
                    input_ids=batch["input_ids"], attention_mask=batch["attention_mask"], max_length=128, num_beams=2
                )
            labels = batch["labels"].clone()
            labels[labels == -100] = tokenizer.pad_token_id
            stage = "decode"
            if slow:
                piece_size = tokenizer.sp_model.get_piece_size()
                generated[generated >= piece_size] = 0
                labels[labels >= piece_size] = 0
                decoded_preds += [tokenizer.sp_model.decode(row) for row in generated.tolist()]
                decoded_labels += [tokenizer.sp_model.decode(row) for row in labels.tolist()]
            else:
                decoded_preds += tokenizer.batch_decode(generated, skip_special_tokens=True)
                decoded_labels += tokenizer.batch_decode(labels, skip_special_tokens=True)
            stage = "generate"
        result["labels_equal_forecast"] = decoded_labels == list(val_raw["forecast"])
        result["first_label"] = decoded_labels[0]
        result["first_prediction"] = decoded_preds[0]
        result["predictions"] = len(decoded_preds)
        result["ok"] = True
    except Exception as exc:  # reported to the test as data: which stage failed, and how
        result.update(ok=False, stage=stage, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc()[-3000:])
    return result


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tokenizer", action="append", required=True)
    parser.add_argument("--train", required=True)
    parser.add_argument("--val", required=True)
    parser.add_argument("--setting", action="append", choices=["fast", "slow"], required=True, help="slow = use_slow_tokenizer: true (the paper's configs)")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--train-records", type=int, default=300)
    parser.add_argument("--val-records", type=int, default=24)
    args = parser.parse_args()
    results = [run(args, directory, setting == "slow") for directory in args.tokenizer for setting in args.setting]
    print(json.dumps(results))
    return 0 if all(r.get("ok") for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
