"""``trajprep export``: a thin shell over :mod:`trajprep.corpus.export`."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import click

from labels import PROFILES
from trajprep.commands.common import names, prune_option, report_others, store_option
from trajprep.corpus.chat import DEFAULT_FRAMING, FRAMINGS, read_system_prompt
from trajprep.corpus.export import PLAIN_BYTES_PER_SECOND, ExportOptions, default_window, free_bytes, split_phases, variant_problems
from trajprep.corpus.variants import VARIANTS, Variant
from trajprep.corpus.writer import COMPRESSORS, FORMATS
from trajprep.progress import StageProgress, progress_mode
from trajprep.splits import SPLIT_HELP
from trajprep.store import TrackStore


@click.command("export")
@store_option
@click.option("--out", "out", type=click.Path(file_okay=False), default="corpus", show_default=True, help="Output directory (files, manifest.json, README.md).")
@click.option("--split", metavar="SPLIT", default="leave-one-out", show_default=True, help="Split whose folds and phases to export. " + SPLIT_HELP)
@click.option("--folds", multiple=True, help="Folds (repeat or comma-separate; default: all of the split).")
@click.option("--phases", multiple=True, help="Phases (repeat or comma-separate; default: all of the split).")
@click.option("--variants", multiple=True, help=f"File variants (default: all 8): {', '.join(v.name for v in VARIANTS)}.")
@click.option("--profile", type=click.Choice(list(PROFILES)), default="lmtraj", show_default=True, help="Pseudo-label thresholds of the multimodal files.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes building chunks.")
@click.option("--compress", type=click.Choice(list(COMPRESSORS)), default=None, help="Write .json.zst or .json.gz instead of .json.")
@click.option("--format", "file_format", type=click.Choice(list(FORMATS)), default="json", show_default=True,
              help="json: JSON Lines (the paper's); parquet: typed columns, zstd inside (no --compress); messages / prompt-completion: chat records for TRL and other fine-tuning tools, <name>.<form>.json (docs/export.md 'The chat corpus', docs/llm-finetuning.md).")
@click.option("--chat-framing", type=click.Choice(list(FRAMINGS)), default=DEFAULT_FRAMING, show_default=True,
              help="Chat forms: the user text is the question, a newline and the context (plain), or the paper's T5 prompt 'question: ... context: ... answer:' (t5).")
@click.option("--system-prompt", default=None, metavar="TEXT|FILE", help="Chat forms: a first system turn with this text (or this file's; default: no system turn).")
@click.option("--shards", type=click.IntRange(min=1), default=None, help="Write each file as this many shards, <name>-00000-of-0000N.json[.zst] (they concatenate to the file).")
@click.option("--shard-size", default=None, help="Write each file in shards of about this size as written, e.g. 1GB, 500MB (instead of --shards).")
@click.option("--whole-digest/--no-whole-digest", default=True, show_default=True, help="Record the sha256 of a sharded file's whole content (one sequential pass; off: each shard's only, so a cluster builds shards fully in parallel).")
@click.option("--content-digest", is_flag=True, help="Also record the sha256 of a compressed file's uncompressed content (one more pass over every byte, about a fifth of the CPU of a zstd export; plain files always have it).")
@click.option("--min-peds", type=click.IntRange(min=1), default=None, help="Keep windows with at least this many pedestrians (default: 2, the paper's; trajnet: 1, every test trajectory).")
@click.option("--tokenizer", "tokenizer_dir", type=click.Path(file_okay=False), default=None, help="Tokenizer directory the trainer config names (default: `tokenizer` beside --out).")
@click.option("--use-slow-tokenizer/--use-fast-tokenizer", "use_slow_tokenizer", default=None, help="use_slow_tokenizer in the trainer config (default: slow on transformers 4.x, as the paper; fast on 5.x).")
@click.option("--trainer-config/--no-trainer-config", default=True, show_default=True, help="Write lmtraj-config-<metric>.json for the paper's trainval.py.")
@click.option("--dry-run", is_flag=True, help="Print the plan (files, records, estimated bytes and time) and write nothing.")
@click.option("--space-check/--no-space-check", default=True, show_default=True, help="Refuse before writing when the output filesystem lacks the estimated space.")
@click.option("--progress/--no-progress", default=None, help="Progress (default on): a bar on a terminal, else a line per 10 % or 30 s.")
@click.option("--quiet", is_flag=True, help="No progress output (errors and the summary remain).")
@click.option("--engine", default="local", show_default=True, help="Where the files are built: local (this machine) or dask (one task per shard on a Dask cluster; see docs/export.md).")
@click.option("--scheduler", default=None, help="Address of the Dask scheduler for --engine dask, e.g. tcp://10.0.0.5:8786 (default: DASK_SCHEDULER_ADDRESS).")
@click.option("--storage-option", "storage_options", multiple=True, metavar="KEY=VALUE", help="fsspec option of a URL --out (s3://bucket/prefix), e.g. endpoint_url=http://host:9000 (repeat; also FSSPEC_S3_ENDPOINT_URL and the like).")
@prune_option
def export(
    store: str,
    out: str,
    split: str,
    folds: tuple[str, ...],
    phases: tuple[str, ...],
    variants: tuple[str, ...],
    profile: str,
    jobs: int,
    compress: str | None,
    file_format: str,
    chat_framing: str,
    system_prompt: str | None,
    shards: int | None,
    shard_size: str | None,
    whole_digest: bool,
    content_digest: bool,
    min_peds: int | None,
    tokenizer_dir: str | None,
    use_slow_tokenizer: bool | None,
    trainer_config: bool,
    dry_run: bool,
    space_check: bool,
    progress: bool | None,
    quiet: bool,
    engine: str,
    scheduler: str | None,
    storage_options: tuple[str, ...],
    prune: bool,
) -> None:
    """Write the LMTraj question-answering corpus of a split: every variant of every fold and phase.

    Files are <fold>-<phase>-8-12-<meter|pixel>[-multimodal][-nocontext].json (chat forms:
    .messages.json, .prompt-completion.json), plus manifest.json and a dataset card README.md. Finished files (same inputs and options in the manifest) are skipped.
    Files of other folds, phases or variants already in --out are kept; --prune removes them.
    With --engine dask the shards are built on the workers of a Dask cluster (the same bytes), and
    --out may be an fsspec URL such as s3://bucket/prefix.
    """
    from trajprep.corpus.cluster import ClusterError, engine_problem, is_url, open_exporter, parse_storage_options

    problem = engine_problem(engine, scheduler, out, jobs)
    if problem is not None:
        raise ClusterError(problem)
    url = is_url(out)
    track_store = TrackStore.open(store)
    chosen = tuple(Variant.parse(n) for n in names(variants)) or VARIANTS
    specs = split_phases(track_store, split, names(folds) or None, names(phases) or None)
    # every variant the data allows: asked for, one the data cannot give is refused; by default it is left out
    problems = variant_problems(track_store, specs, chosen)
    if problems and variants:
        from trajprep.corpus.writer import ExportError

        raise ExportError(next(iter(problems.values())))
    if problems:
        chosen = tuple(v for v in chosen if v.name not in problems)
        click.echo(f"note: left out {', '.join(problems)} (the data has no homography or scene image, or no caption, for them; see --variants)", err=True)
    window = default_window(split) if min_peds is None else replace(default_window(split), min_peds=min_peds)
    options = ExportOptions(
        variants=chosen, profile=profile, jobs=jobs, compress=compress, window=window, split=split,
        trainer_config=trainer_config, tokenizer_dir=tokenizer_dir, use_slow_tokenizer=use_slow_tokenizer,
        dry_run=dry_run, space_check=space_check, shards=shards, shard_bytes=None if shard_size is None else parse_size(shard_size),
        format=file_format, whole_digest=whole_digest, content_digest=content_digest, prune=prune,
        chat_framing=chat_framing, system_prompt=None if system_prompt is None else read_system_prompt(system_prompt),
    )
    bar = StageProgress("export", unit="rec", mode="off" if dry_run else progress_mode(progress, quiet))
    t0 = time.perf_counter()
    try:
        with open_exporter(engine, track_store, out, options, scheduler, parse_storage_options(storage_options)) as exporter:
            results = exporter.export(specs, bar)
    finally:
        bar.close()
    if dry_run:
        planned = [r for r in results if r.planned]
        for r in results:
            state = "finished, would be skipped" if r.skipped else f"~{r.bytes / 1e6:,.1f} MB, ~{r.seconds:.0f} s"
            click.echo(f"{r.name}: {r.records:,} records ({state})")
        free = "" if url else f"; {free_bytes(Path(out)) / 1e9:,.2f} GB free"
        click.echo(
            f"dry run: {len(planned)} to write, {len(results) - len(planned)} finished; ~{sum(r.bytes for r in planned) / 1e9:,.2f} GB, "
            f"~{sum(r.seconds for r in planned) / 60:,.1f} min at {PLAIN_BYTES_PER_SECOND / 1e9:.2f} GB/s{free}; nothing written"
        )
        return
    for note in exporter.notes:
        click.echo(f"note: {note}", err=True)
    written = [r for r in results if not r.skipped]
    for r in results:
        state = "unchanged, skipped" if r.skipped else f"{r.seconds:.1f} s"
        click.echo(f"{r.name}: {r.records:,} records, {r.bytes / 1e6:,.1f} MB ({state})")
    total = sum(r.bytes for r in written)
    click.echo(f"{len(written)} written, {len(results) - len(written)} skipped, {total / 1e9:.2f} GB in {time.perf_counter() - t0:.1f} s -> {out}")
    report_others(out, exporter.others.kept, exporter.others.removed)
    if trainer_config and not url and options.chat is None:
        from trajprep.corpus.trainer_config import layout_problem

        problem = layout_problem(Path(out))
        if problem:
            click.echo(f"note: {problem}", err=True)


SIZE_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12, "KIB": 2**10, "MIB": 2**20, "GIB": 2**30}


def parse_size(text: str) -> int:
    """``1GB`` -> 10**9, ``512MiB`` -> 2**29, ``1000`` -> 1000.

    >>> parse_size("1.5GB"), parse_size("64 MiB")
    (1500000000, 67108864)
    """
    import re

    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([A-Za-z]*)\s*", text)
    if match is None or match.group(2).upper() not in SIZE_UNITS or float(match.group(1)) <= 0:
        raise click.BadParameter(f"{text!r}: a size such as 1GB, 500MB or 64MiB", param_hint="--shard-size")
    return int(float(match.group(1)) * SIZE_UNITS[match.group(2).upper()])
