"""Time and peak memory of training a fold's numeric BPE tokenizer (`trajprep tokenizer train`).

    python benchmarks/tokenizer.py run --corpus CORPUS_DIR [--fold eth] [--metric meter] [--workers N]

CORPUS_DIR must hold the fold's training file, as written by
`trajprep export --store STORE --out CORPUS_DIR --split leave-one-out --folds eth --phases train
--variants meter-multimodal` (~6.1 M records, ~10.8 GB for eth); without it the benchmark says so
and exits with status 1: it never measures a stand-in silently.

Issue #30 goal 4 (the tokenizer at disk speed), on the same file:

    python benchmarks/tokenizer.py cold --corpus CORPUS_DIR [--fold eth] [--reference DIR] [--repeat 2]

drops the training file from the page cache (posix_fadvise DONTNEED: the state an `O_DIRECT` export
leaves it in), times one cold `dd` read of it, drops it again and times the whole `trajprep tokenizer
train` process (a subprocess, as a user runs it), each with the load average before and after; then
checks `tokenizer.json` and `spiece.model` byte for byte against `--reference` (a directory trained
earlier, e.g. with TRAJPREP_NO_JIT=1: the numpy counter) and prints train / dd. The drop needs no
root (it evicts the file's clean pages; pages another process has mapped stay).

A byte-level BPE (GPT-2's scheme, the kind most decoder base models ship) to compare with
`trajprep tokenizer report` (docs/tokenizer.md shows both rows):

    python benchmarks/tokenizer.py byte-bpe --eval-file FILE --out DIR [--vocab-size 1024]
    trajprep tokenizer report --tokenizer TRAJPREP_TOKENIZER --tokenizer DIR --corpus CORPUS_DIR --fold eth

For a measurement before the real corpus exists, `synth` writes a clearly *synthetic* corpus: the
golden train-mini records (../shared/golden/train-mini, 9,225 lines) replicated with every decimal
number perturbed (v -> v * scale + shift, re-printed with 2 decimals; one scale/shift per variant):

    python benchmarks/tokenizer.py synth --out /tmp/synth --fold eth --lines 6110845
    python benchmarks/tokenizer.py run --corpus /tmp/synth --fold eth
    rm -r /tmp/synth
"""

from __future__ import annotations

import argparse
import filecmp
import gzip
import os
import subprocess
import json
import random
import re
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from trajprep.tokenizer.corpus import corpus_file_name, find_corpus_file  # noqa: E402

NUMBER = re.compile(rb"-?\d+\.\d+")


def peak_rss_mib() -> tuple[float, float]:
    """Peak resident memory of this process and of its largest finished child (MiB; Linux KiB units)."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, children


def run(args: argparse.Namespace) -> int:
    corpus = Path(args.corpus)
    name = corpus_file_name(args.fold, "train", args.metric, "multimodal")
    path = find_corpus_file(corpus, name) if corpus.is_dir() else None
    if path is None:
        print(
            f"benchmark: no training corpus {corpus / name} (nor .zst/.gz): write it with `trajprep export "
            f"--store STORE --out {corpus} --split leave-one-out --folds {args.fold} --phases train "
            f"--variants {args.metric}-multimodal`, or run `synth` for a synthetic stand-in.",
            file=sys.stderr,
        )
        return 1
    from trajprep.tokenizer.train import TrainOptions, train_tokenizers

    size = path.stat().st_size
    with tempfile.TemporaryDirectory(prefix="tokbench-") as tmp:
        started = time.perf_counter()
        result = train_tokenizers(
            corpus, args.fold, Path(tmp) / "bpe", ["bpe"], TrainOptions(vocab_size=args.vocab_size, metric=args.metric),
            workers=args.workers, progress=False, evaluate=False,
        )
        seconds = time.perf_counter() - started
    own, children = peak_rss_mib()
    counts = result.counts
    print(f"corpus         {path} ({size / 1e9:.2f} GB on disk, {counts.records:,} records, {counts.sentences:,} sentences)")
    print(f"pieces         {counts.pieces:,} whitespace-delimited, {len(counts.counts):,} distinct")
    print(f"count pass     {counts.seconds:.1f} s ({size / counts.seconds / 1e6:.0f} MB/s)")
    print(f"total          {seconds:.1f} s (count + sentencepiece BPE + tokenizer.json)")
    print(f"peak RSS       {own:.0f} MiB main process, {children:.0f} MiB largest worker")
    return 0


def load() -> str:
    """The 1/5/15-minute load averages (other sessions share the cores: report them with every figure)."""
    return "load %.2f %.2f %.2f" % os.getloadavg()


def drop_cache(path: Path) -> None:
    """Evict ``path``'s pages from the page cache (clean pages only: sync first)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def timed(command: list[str], env: dict[str, str] | None = None) -> tuple[float, float, str, str]:
    """(wall seconds, CPU seconds of the child, load before, load after) of one process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before = load()
    started = time.perf_counter()
    subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, load_before, load()


def cold(args: argparse.Namespace) -> int:
    corpus = Path(args.corpus)
    name = corpus_file_name(args.fold, "train", args.metric, "multimodal")
    path = corpus / name
    if not path.is_file():
        print(f"benchmark: no plain training file {path} (export it first; see the module docstring)", file=sys.stderr)
        return 1
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    size = path.stat().st_size
    print(f"file      {path} ({size / 1e9:.2f} GB), {os.cpu_count()} cores")
    ratios = []
    for attempt in range(args.repeat):
        drop_cache(path)
        dd_wall, dd_cpu, dd_l0, dd_l1 = timed(["dd", f"if={path}", "of=/dev/null", "bs=1M", "status=none"])
        drop_cache(path)
        with tempfile.TemporaryDirectory(prefix="tokbench-", dir=args.tmp) as tmp:
            out = Path(tmp) / "bpe"
            command = [sys.executable, "-m", "trajprep", "tokenizer", "train", "--corpus", str(corpus), "--fold", args.fold,
                       "--metric", args.metric, "--out", str(out), "--quiet"]
            wall, cpu, l0, l1 = timed(command, env)
            same = None
            if args.reference:
                same = all(filecmp.cmp(out / f, Path(args.reference) / f, shallow=False) for f in ("tokenizer.json", "spiece.model"))
        ratio = wall / dd_wall
        ratios.append(ratio)
        print(f"run {attempt + 1}: dd cold {dd_wall:.2f} s ({size / dd_wall / 1e9:.2f} GB/s; {dd_l0} -> {dd_l1})")
        print(f"       tokenizer train cold {wall:.2f} s, {cpu:.1f} CPU-s ({l0} -> {l1})")
        print(f"       train / dd = {ratio:.2f} (goal <= 2.5)"
              + ("" if same is None else f"; tokenizer.json and spiece.model {'IDENTICAL to' if same else 'DIFFER from'} {args.reference}"))
        if same is False:
            return 1
    print(f"best train / dd {min(ratios):.2f}, worst {max(ratios):.2f}")
    return 0


def byte_bpe(args: argparse.Namespace) -> int:
    """Train a byte-level BPE on the prompts and answers of a corpus file, saved as a HF tokenizer directory."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    from trajprep.tokenizer.corpus import iter_sentences

    sentences = [s for pair in iter_sentences(Path(args.eval_file), args.limit) for s in pair]
    core = Tokenizer(models.BPE())
    core.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    core.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=args.vocab_size, special_tokens=["<|endoftext|>"],
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    core.train_from_iterator(sentences, trainer)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        print(f"benchmark: {out} exists and is not empty; give a new directory", file=sys.stderr)
        return 1
    PreTrainedTokenizerFast(tokenizer_object=core, eos_token="<|endoftext|>").save_pretrained(out)
    print(f"byte-level BPE (vocabulary {core.get_vocab_size()}) trained on {len(sentences):,} sentences of {args.eval_file} -> {out}")
    return 0


def synth(args: argparse.Namespace) -> int:
    golden = Path(args.golden) / "hotel-train-8-12-meter-multimodal.json.gz"
    base = gzip.open(golden).read().split(b"\n")[:-1]
    # Cut the base once into literal text and numbers; each variant re-prints only the numbers.
    segments, numbers = [], []
    for line in base:
        last = 0
        for match in NUMBER.finditer(line):
            segments.append(line[last:match.start()])
            numbers.append(float(match.group()))
            last = match.end()
        segments.append(line[last:] + b"\n")
        numbers.append(None)
    rng = random.Random(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / corpus_file_name(args.fold, "train", "meter", "multimodal")
    variants = []
    for _ in range(args.variants):
        scale, shift = rng.uniform(0.6, 1.6), rng.uniform(-9.0, 9.0)
        parts = []
        for text, value in zip(segments, numbers):
            parts.append(text)
            if value is not None:
                parts.append(b"%.2f" % (value * scale + shift))
        variants.append(b"".join(parts))
    written = 0
    with open(target, "wb") as handle:
        while written < args.lines:
            for blob in variants:
                take = min(len(base), args.lines - written)
                if take == len(base):
                    handle.write(blob)
                else:
                    handle.write(b"\n".join(blob.split(b"\n")[:take]) + b"\n")
                written += take
                if written >= args.lines:
                    break
    meta = {"synthetic": True, "source": str(golden), "lines": written, "variants": args.variants, "seed": args.seed}
    (out / "SYNTHETIC.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote SYNTHETIC corpus {target}: {written:,} lines, {target.stat().st_size / 1e9:.2f} GB")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_run = sub.add_parser("run", help="time `tokenizer train` (BPE) on a corpus directory")
    p_run.add_argument("--corpus", required=True)
    p_run.add_argument("--fold", default="eth")
    p_run.add_argument("--metric", default="meter", choices=["meter", "pixel"])
    p_run.add_argument("--vocab-size", type=int, default=1224)
    p_run.add_argument("--workers", type=int, default=None)
    p_cold = sub.add_parser("cold", help="issue #30 goal 4: cold `tokenizer train` against one cold dd read of its file")
    p_cold.add_argument("--corpus", required=True)
    p_cold.add_argument("--fold", default="eth")
    p_cold.add_argument("--metric", default="meter", choices=["meter", "pixel"])
    p_cold.add_argument("--reference", default=None, help="tokenizer directory whose tokenizer.json and spiece.model must match byte for byte")
    p_cold.add_argument("--repeat", type=int, default=1)
    p_cold.add_argument("--tmp", default=None, help="where the trained tokenizer goes (a temporary directory)")
    p_bb = sub.add_parser("byte-bpe", help="train a byte-level BPE on a corpus file (to compare with `tokenizer report`)")
    p_bb.add_argument("--eval-file", required=True)
    p_bb.add_argument("--out", required=True)
    p_bb.add_argument("--vocab-size", type=int, default=1024)
    p_bb.add_argument("--limit", type=int, default=None, help="only the first N records")
    p_syn = sub.add_parser("synth", help="write a SYNTHETIC corpus from the golden train-mini records")
    p_syn.add_argument("--out", required=True)
    p_syn.add_argument("--fold", default="eth")
    p_syn.add_argument("--lines", type=int, default=6_110_845)
    p_syn.add_argument("--variants", type=int, default=64)
    p_syn.add_argument("--seed", type=int, default=0)
    p_syn.add_argument("--golden", default=str(REPO.parent / "shared" / "golden" / "train-mini"))
    args = parser.parse_args()
    return {"run": run, "cold": cold, "byte-bpe": byte_bpe, "synth": synth}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
