"""``trajprep zero-shot``: the LMTraj-ZERO protocol (prompts, run, dump conversion, a fake server).

Scoring is ``trajprep eval zero-shot DUMP``. See ``docs/zero-shot.md``.
"""

from __future__ import annotations

from pathlib import Path

import click

from trajprep.commands.common import ClientProgress, api_key_from_env, client_summary, counts_in_order, names, prune_option, report_others, store_option
from trajprep.splits import SPLIT_HELP



@click.group("zero-shot")
def zero_shot() -> None:
    """LMTraj-ZERO: ask a chat model for 5+5+5+5 continuations of each test pedestrian (best of 20).

    prompts -> run (against any OpenAI-compatible server) -> `trajprep eval zero-shot DUMP`.
    """


@zero_shot.command("prompts")
@store_option
@click.option("--split", metavar="SPLIT", default="leave-one-out", show_default=True, help="Split whose folds' test phases to prompt. " + SPLIT_HELP)
@click.option("--folds", multiple=True, help="Folds (repeat or comma-separate; default: all of the split).")
@click.option("--model", default=None, help="Model named in the batch request bodies (default: gpt-3.5-turbo; `run` sends its own --model).")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Prompts directory to write.")
@prune_option
def prompts(store: str, split: str, folds: tuple[str, ...], model: str | None, out: str, prune: bool) -> None:
    """Write every test pedestrian's first request (OpenAI Batch API JSON Lines) and its targets.

    Files: <fold>-requests.jsonl (custom_id <fold>/scene_XXXX/ped_NNN), <fold>-targets.jsonl and
    manifest.json. Windows keep every complete pedestrian (at least 1 a window). Prompts of other
    folds already in --out are kept (in the manifest); --prune removes them.
    """
    from trajprep.corpus.export import split_phases
    from trajprep.store import TrackStore
    from trajprep.zero.targets import DEFAULT_MODEL, write_prompts

    track_store = TrackStore.open(store)
    specs = split_phases(track_store, split, names(folds) or None, ["test"])
    chosen = [s.fold for s in specs]
    manifest, others = write_prompts(track_store, split, chosen, Path(out), model=model or DEFAULT_MODEL, prune=prune)
    total = 0
    for fold in chosen:
        info = manifest["folds"][fold]
        total += info["pedestrians"]
        click.echo(f"{fold}: {info['windows']:,} windows, {info['pedestrians']:,} pedestrians ({info['units']}) -> {', '.join(info['requests'])}, {info['targets']}")
    click.echo(f"{total:,} conversations in {len(chosen)} fold(s) -> {out}")
    report_others(out, others.kept, others.removed)


def _bar(mode: str) -> ClientProgress:
    return ClientProgress(mode, "zero-shot", "ped", lambda s: f"{s.requests:,} req, {s.tokens:,} tok, {s.gave_up} gave up")


@zero_shot.command("run")
@click.option("--endpoint", required=True, help="OpenAI-compatible base URL, e.g. https://api.openai.com/v1 or http://127.0.0.1:8000/v1.")
@click.option("--model", required=True, help="Model name the server knows.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Run directory: dump.jsonl and run.json (resumed when it has them).")
@click.option("--prompts", "prompts_dir", type=click.Path(file_okay=False), default=None, help="Prompts directory (default: --out).")
@click.option("--folds", multiple=True, help="Folds of the prompts (default: all).")
@click.option("--api-key-env", default="OPENAI_API_KEY", show_default=True, help="NAME of the environment variable holding the API key (unset: no key is sent).")
@click.option("--concurrency", type=click.IntRange(min=1), default=8, show_default=True, help="Conversations in flight.")
@click.option("--max-requests", type=click.IntRange(min=1), default=None, help="Send at most this many HTTP requests in this run, then stop (resumable).")
@click.option("--limit", type=click.IntRange(min=1), default=None, help="Only the first N pedestrians of each fold (a trial run).")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0, min_open=True), default=120.0, show_default=True, help="Seconds for one call.")
@click.option("--wait-scale", type=click.FloatRange(min=0), default=1.0, show_default=True, help="Multiply the protocol's waits (30-60 s after a failed call, 20-40 s after 'Rate limit reached'); 0 for a local server.")
@click.option("--max-consecutive-failures", type=click.IntRange(min=1), default=10, show_default=True, help="Stop the run after this many failed calls in a row.")
@click.option("--max-tokens", type=click.IntRange(min=1), default=None, help="Send max_tokens (the reply's limit). Default: none, as the paper did (the server's own limit applies).")
@click.option("--keep-rejected", type=click.IntRange(min=0), default=5, show_default=True, help="Rejected replies kept per pedestrian in OUT/rejected.jsonl (0: none).")
@click.option("--progress/--no-progress", default=None, help="Progress (default on): a bar on a terminal, else a line per 10 % or 30 s; the notices and the summary print either way.")
@click.option("--quiet", is_flag=True, help="No progress output (errors and the summary remain).")
@click.option("--prune", is_flag=True, help="After this run, remove from the dump the pedestrians of other selections "
              "(other folds, or beyond --limit), each fold's count printed. Default: keep them.")
def run(
    endpoint: str, model: str, out: str, prompts_dir: str | None, folds: tuple[str, ...], api_key_env: str, concurrency: int,
    max_requests: int | None, limit: int | None, timeout_s: float, wait_scale: float, max_consecutive_failures: int,
    max_tokens: int | None, keep_rejected: int, progress: bool | None, quiet: bool = False, prune: bool = False,
) -> None:
    """Run the four-turn protocol for every pedestrian of the prompts not yet in the dump.

    Each finished conversation is appended to OUT/dump.jsonl at once (fsynced): a killed run, run
    again with the same arguments, redoes nothing finished. Pedestrians of other folds already in the
    dump are kept; --prune removes them.
    """
    from trajprep.zero.client import ClientOptions, prompt_targets, run_targets
    from trajprep.zero.dump import new_run
    from trajprep.zero.errors import ZeroShotError
    from trajprep.zero.targets import read_prompts

    api_key = api_key_from_env(api_key_env)
    source = Path(prompts_dir) if prompts_dir else Path(out)
    prompt_set = read_prompts(source)
    targets, counts = prompt_targets(prompt_set, names(folds) or None, limit)
    options = ClientOptions(
        endpoint=endpoint, model=model, api_key=api_key, concurrency=concurrency, max_requests=max_requests,
        timeout_s=timeout_s, wait_scale=wait_scale, max_consecutive_failures=max_consecutive_failures,
        max_tokens=max_tokens, keep_rejected=keep_rejected,
    )
    record = new_run(model, prompt_set.split, counts, prompts=str(source.resolve()), source="run")
    notes: list[str] = []
    from trajprep.progress import progress_mode

    bar = _bar(progress_mode(progress, quiet))

    def started(stats) -> None:
        for note in notes:
            click.echo(f"note: {note}", err=True)
        notes.clear()
        click.echo(f"{stats.already_done:,} pedestrians already in the dump, {stats.todo:,} to run ({options.url}, model {model})", err=True)
        bar.start(stats)

    try:
        stats = run_targets(
            targets, Path(out), options, run_record=record, on_start=started, on_update=bar.update, on_event=bar.say, notes=notes,
            prune=prune,
        )
    finally:
        bar.close()
    click.echo(f"{client_summary(f'{stats.done:,} conversations finished ({stats.gave_up:,} given up)', stats)} -> {Path(out) / 'dump.jsonl'}")
    if stats.reasons:
        from trajprep.zero.protocol import REASONS

        click.echo("verdicts: " + counts_in_order(stats.reasons, REASONS))
    if stats.length_cut:
        limit = f"--max-tokens {max_tokens}" if max_tokens else "the server's own limit (no --max-tokens sent)"
        click.echo(
            f"{stats.length_cut:,} replies cut off at the token limit (finish_reason 'length', {limit}); "
            f"{stats.reasons.get('length', 0):,} of them rejected and counted as retries (verdict 'length')"
        )
    if stats.stopped == "max_requests":
        left = stats.todo - stats.done
        click.echo(f"stopped at --max-requests {max_requests}: {left:,} pedestrians left; run again to continue", err=True)
    dump = Path(out) / "dump.jsonl"
    for fold, count in stats.others_removed.items():  # the dump is one file: what left it, fold by fold
        click.echo(f"removed {count:,} pedestrians of fold {fold} from {dump}")
    if stats.others_kept:
        kept = sum(stats.others_kept.values())
        click.echo(f"note: kept {kept:,} pedestrians of other selections in {dump} (fold {', '.join(stats.others_kept)}; --prune removes them)", err=True)


@zero_shot.command("export-dump")
@click.argument("dump", type=click.Path())
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Directory for <fold>_chatgpt_api_dump.json.")
@click.option("--overwrite", is_flag=True, help="Replace existing files of the same names.")
def export_dump(dump: str, out: str, overwrite: bool) -> None:
    """Write a trajprep dump (file or run directory) as the reference implementation's per-fold JSON."""
    from trajprep.zero.dump import read_dump, resolve_dump
    from trajprep.zero.reference import export_reference

    path = resolve_dump(dump)
    records, torn = read_dump(path)
    if torn is not None:
        click.echo(f"note: {torn.message(path, 'ignored')}", err=True)
    Path(out).mkdir(parents=True, exist_ok=True)
    for f in export_reference(records, Path(out), overwrite=overwrite):
        extra = f" ({f.scenes_left_out} scenes left out: some pedestrian not in the dump)" if f.scenes_left_out else ""
        click.echo(f"{f.fold}: {f.scenes:,} scenes, {f.pedestrians:,} pedestrians -> {f.path}{extra}")


@zero_shot.command("import-dump")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="New run directory for dump.jsonl.")
def import_dump(files: tuple[str, ...], out: str) -> None:
    """Read reference dumps (per-fold files or per-scene fragments) into a trajprep run directory."""
    from trajprep.paths import atomic_path
    from trajprep.zero.dump import DUMP, check_run_dir, locked, new_run, write_run
    from trajprep.zero.reference import import_reference
    from trajprep.zero.errors import ZeroShotError

    records = import_reference([Path(f) for f in files])
    root = Path(out)
    check_run_dir(root)
    with locked(root):
        if (root / DUMP).exists():
            raise ZeroShotError(f"{root / DUMP}: exists; import into a new directory")
        counts: dict[str, int] = {}
        for r in records:
            counts[r.target.fold] = counts.get(r.target.fold, 0) + 1
        model = records[0].model if records else None
        with atomic_path(root / DUMP) as tmp, open(tmp, "w", encoding="utf-8") as f:
            for r in records:
                f.write(r.to_line())
        write_run(root, new_run(model, None, counts, prompts=None, source="import: " + ", ".join(files)))
    complete = sum(r.status == "complete" for r in records)
    click.echo(f"{len(records):,} pedestrians ({complete:,} complete) in {len(counts)} fold(s), model {model} -> {root / DUMP}")


@zero_shot.command("serve-fake")
@click.option("--port", type=click.IntRange(0, 65535), default=8000, show_default=True, help="Port on 127.0.0.1 (0: any free one).")
@click.option("--delay", type=click.FloatRange(min=0), default=0.0, show_default=True, help="Seconds before each reply.")
@click.option("--max-requests", type=click.IntRange(min=1), default=10**9, show_default=True, help="Answer 503 after this many requests.")
def serve_fake(port: int, delay: float, max_requests: int) -> None:
    """A fake OpenAI-compatible server on 127.0.0.1 whose every reply is valid (Ctrl-C to stop):
    rehearse a run, or count its requests and tokens, without a model."""
    import time

    from trajprep.zero.fake_server import FakeChatServer, FakeResponse, valid_reply

    from trajprep.zero.errors import ZeroShotError

    try:
        server = FakeChatServer(lambda r: FakeResponse(valid_reply(r), delay_s=delay), port=port, max_requests=max_requests)
    except OSError as exc:
        raise ZeroShotError(f"127.0.0.1:{port}: cannot listen ({exc.strerror or exc}); choose another --port") from None
    with server:
        click.echo(f"serving on {server.url} (Ctrl-C to stop)", err=True)
        try:
            while True:
                time.sleep(1.0)
        finally:
            prompt, completion = server.tokens()
            click.echo(f"{server.count:,} requests, {prompt:,} prompt + {completion:,} completion tokens", err=True)
