#!/usr/bin/env bash
# The main job, end to end on the ETH/UCY benchmark, fold eth:
#   ingest -> caption (the paper's captions, from the cache) -> label -> export -> tokenizer.
# Outputs: out/store (track store, captions, labels),
#          out/datasets/preprocessed (QA JSONL + manifest + card + the paper trainer's config
#            lmtraj-config-meter.json; the layout its trainval.py reads: <dataset_path>/preprocessed/),
#          out/tokenizer (Hugging Face tokenizer dir + sentencepiece model + report).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
VENV=${TRAJPREP_VENV:-.venv}
T="$VENV/bin/trajprep"
OUT=${TRAJPREP_OUT:-out}
FOLD=${TRAJPREP_FOLD:-eth}
"$T" ingest --out "$OUT/store" eth-ucy
"$T" caption --store "$OUT/store" --datasets eth-ucy
"$T" label --store "$OUT/store" --split leave-one-out --folds "$FOLD"
# The two files the paper's trainer reads (train: all six tasks, 200x augmented; val: forecast),
# plus the test files for evaluation. Every fold and variant: drop --folds/--phases/--variants.
CORPUS="$OUT/datasets/preprocessed"
"$T" export --store "$OUT/store" --out "$CORPUS" --split leave-one-out --folds "$FOLD" \
  --phases train --variants meter-multimodal --jobs 2 --tokenizer "$OUT/tokenizer"
"$T" export --store "$OUT/store" --out "$CORPUS" --split leave-one-out --folds "$FOLD" \
  --phases val,test --variants meter,meter-multimodal --jobs 2 --tokenizer "$OUT/tokenizer"
"$T" tokenizer train --corpus "$CORPUS" --fold "$FOLD" --model bpe --vocab-size 1224 --out "$OUT/tokenizer"
# What the paper's trainer will do with them, on this transformers, before any training.
"$T" tokenizer check --config "$CORPUS/lmtraj-config-meter.json" --fold "$FOLD"
echo "done: $CORPUS, $OUT/tokenizer (trainer config: $CORPUS/lmtraj-config-meter.json)"
