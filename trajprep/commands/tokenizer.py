"""``trajprep tokenizer train`` / ``trajprep tokenizer report``."""

from __future__ import annotations

import json
from pathlib import Path

import click

from trajprep.commands.common import prune_option, report_others
from trajprep.errors import MissingInputError
from trajprep.tokenizer.options import MODEL_TYPES, REPORT_FILE, TrainOptions

METRICS = ("meter", "pixel")


@click.group("tokenizer")
def tokenizer() -> None:
    """Train the numeric tokenizer on a fold's corpus, or report on a trained one."""


def _print_rows(rows: list[dict[str, object]]) -> None:
    from trajprep.tokenizer.report import format_table

    click.echo(format_table(rows))
    for row in rows:
        example = row.get("example")
        if example:
            click.echo(f"\n{row['model']}: {example['text']}\n  -> {' | '.join(example['tokens'])}")


@tokenizer.command("train")
@click.option("--corpus", required=True, type=click.Path(file_okay=False), help="Corpus directory (`trajprep export --out`).")
@click.option("--fold", required=True, help="Fold whose training file to read, e.g. eth.")
@click.option(
    "--model", "models", multiple=True, default=("bpe",), show_default=True,
    type=click.Choice([*MODEL_TYPES, "all"]), help="Tokenizer type; repeat (or `all`) to train several from one counting pass.",
)
@click.option("--vocab-size", type=click.IntRange(min=16), default=TrainOptions.vocab_size, show_default=True)
@click.option("--metric", type=click.Choice(METRICS), default=TrainOptions.metric, show_default=True, help="Which training file: metres or pixels.")
@click.option("--variant", default=TrainOptions.variant, show_default=True, help="File name postfix after the metric.")
@click.option("--no-numeric-split", is_flag=True, help="Do not pre-split numbers (the paper's code: numbers may merge with brackets and commas).")
@click.option("--t5-sentinels", is_flag=True, help="Add T5's 100 <extra_id_*> sentinel tokens after the pieces (the paper's tokenizer has them: 1,224 + 100 ids).")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Counting processes (default: one per core).")
@click.option("--eval-file", type=click.Path(dir_okay=False), default=None, help="Corpus file to measure on (default: the fold's test file, else the first --eval-limit training records).")
@click.option("--eval-limit", type=click.IntRange(min=1), default=20_000, show_default=True)
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Tokenizer directory (several models: one subdirectory each).")
@click.option("--quiet", is_flag=True, help="No progress output (errors and the summary remain).")
@prune_option
def train(
    corpus: str, fold: str, models: tuple[str, ...], vocab_size: int, metric: str, variant: str,
    no_numeric_split: bool, t5_sentinels: bool, workers: int | None, eval_file: str | None, eval_limit: int, out: str, quiet: bool,
    prune: bool,
) -> None:
    """Train on the observation and forecast text of CORPUS/<fold>-train-8-12-<metric>-<variant>.json
    (or .json.zst / .json.gz) and write a Hugging Face tokenizer directory plus tokenizer_report.json."""
    from trajprep.tokenizer.train import train_tokenizers

    chosen = list(MODEL_TYPES) if "all" in models else list(dict.fromkeys(models))
    if eval_file is not None and not Path(eval_file).is_file():
        raise MissingInputError(eval_file, "evaluation corpus file")
    options = TrainOptions(vocab_size=vocab_size, metric=metric, variant=variant, numeric_split=not no_numeric_split, t5_sentinels=t5_sentinels)
    result = train_tokenizers(
        Path(corpus), fold, Path(out), chosen, options, workers=workers, progress=not quiet,
        eval_file=Path(eval_file) if eval_file else None, eval_limit=eval_limit, prune=prune,
    )
    counts = result.counts
    click.echo(
        f"counted {counts.pieces:,} pieces ({len(counts.counts):,} distinct) in {counts.records:,} records "
        f"of {', '.join(counts.files)} in {counts.seconds:.1f} s"
    )
    rows = list(result.reports.values())
    evaluation = rows[0].get("evaluation") if rows else None
    if evaluation:
        click.echo(f"measured on {evaluation['records']:,} records of {evaluation['file']}")
    _print_rows(rows)
    for model_type, directory in result.directories.items():
        click.echo(f"{model_type}: {directory}")
    report_others(out, result.others.kept, result.others.removed)


@tokenizer.command("report")
@click.option("--tokenizer", "tokenizer_dirs", required=True, multiple=True, type=click.Path(file_okay=False),
              help="Hugging Face tokenizer directory (trajprep's, or any base model's); repeat to compare several.")
@click.option("--corpus", type=click.Path(file_okay=False), default=None, help="Corpus directory (`trajprep export --out`): measure on a fold's file.")
@click.option("--fold", default=None, help="With --corpus: the fold whose file to read, e.g. eth.")
@click.option("--phase", default="test", show_default=True, help="With --corpus: the phase.")
@click.option("--metric", type=click.Choice(METRICS), default="meter", show_default=True, help="With --corpus: metres or pixels.")
@click.option("--variant", default="multimodal", show_default=True, help="With --corpus: file name postfix after the metric.")
@click.option("--eval-file", type=click.Path(dir_okay=False), default=None, help="Corpus file to measure on (instead of --corpus/--fold).")
@click.option("--eval-limit", type=click.IntRange(min=1), default=None, help="Only the first N records.")
@click.option("--json", "as_json", is_flag=True, help="Print the rows as JSON instead of a table (one object for one tokenizer).")
def report(
    tokenizer_dirs: tuple[str, ...], corpus: str | None, fold: str | None, phase: str, metric: str, variant: str,
    eval_file: str | None, eval_limit: int | None, as_json: bool,
) -> None:
    """Measure tokenizers on a corpus file: vocabulary (mixed entries, clarity), coverage, tokens per
    prompt and answer, tokens per number, tokens mixing digits with punctuation, ROUGE-1 and exact
    decode round trip. Any directory AutoTokenizer loads (local files only)."""
    from trajprep.tokenizer.compare import COMPARE_COLUMNS, load_tokenizer_dir, measure_tokenizer, model_name
    from trajprep.tokenizer.corpus import corpus_file_name, find_corpus_file
    from trajprep.tokenizer.report import format_table, load_eval_sentences

    if (eval_file is None) == (corpus is None):
        raise click.UsageError("give either --corpus DIR --fold F (a fold's file) or --eval-file FILE")
    if corpus is not None:
        if not fold:
            raise click.UsageError("--corpus needs --fold")
        if not Path(corpus).is_dir():
            raise MissingInputError(corpus, "corpus directory")
        name = corpus_file_name(fold, phase, metric, variant)
        found = find_corpus_file(Path(corpus), name)
        if found is None:
            raise MissingInputError(Path(corpus) / name, f"corpus file (or .zst / .gz); export it with `trajprep export ... --folds {fold} --phases {phase}`")
        source = found
    else:
        source = Path(eval_file)
        if not source.is_file():
            raise MissingInputError(eval_file, "evaluation corpus file")
    sentences = load_eval_sentences(source, eval_limit)
    rows = []
    for directory in tokenizer_dirs:
        row: dict[str, object] = {"model": model_name(Path(directory)), "tokenizer": str(directory)}
        row.update(measure_tokenizer(load_tokenizer_dir(Path(directory)), *sentences))
        row["evaluation"] = {"file": str(source), "records": len(sentences[0]), "limit": eval_limit}
        rows.append(row)
    if as_json:
        click.echo(json.dumps(rows[0] if len(rows) == 1 else rows, indent=2))
        return
    names = [str(row["model"]) for row in rows]
    for row, name in zip(rows, names):
        if names.count(name) > 1:  # two `bpe` rows: tell them apart by their directories
            row["model"] = f"{name} ({Path(str(row['tokenizer'])).name})"
    click.echo(f"measured on {len(sentences[0]):,} records of {source}")
    click.echo(format_table(rows, COMPARE_COLUMNS))
    for row in rows:
        example = row.get("example")
        if example:
            click.echo(f"\n{row['model']} ({row['tokenizer_class']}): {example['text']}\n  -> {' | '.join(example['tokens'])}")


@tokenizer.command("check")
@click.option("--config", "config_path", required=True, type=click.Path(dir_okay=False), help="Trainer config (`lmtraj-config-<metric>.json` from `trajprep export`).")
@click.option("--fold", required=True, help="Fold the trainer will be run with (trainval.py --dataset).")
@click.option("--records", type=click.IntRange(min=1), default=2000, show_default=True, help="Records of each file to tokenize (spread evenly over the file).")
def check(config_path: str, fold: str, records: int) -> None:
    """Before training: load the config's tokenizer as the paper's trainer does on this transformers,
    tokenize the fold's train and val files with its max lengths, and decode the val answers with the
    configured branch (sp_model or batch_decode). Exit 2 on anything the trainer would trip over."""
    from trajprep.tokenizer.check import TrainerConfigError, check_trainer_config

    import transformers

    r = check_trainer_config(Path(config_path), fold, records)
    click.echo(
        f"transformers {transformers.__version__}: {r.tokenizer_class} (use_slow_tokenizer {str(r.use_slow_tokenizer).lower()}); "
        f"{r.records:,} records of {r.train_file.name}, {r.val_file.name}; longest prompt {r.longest_source} tokens, "
        f"longest answer {r.longest_target}; {r.decode_mismatches} decode mismatches"
    )
    if r.problems:
        raise TrainerConfigError(f"{config_path}: " + "; ".join(r.problems))
    click.echo("ok")
