"""``trajprep predict``: a corpus selection's records through an OpenAI-compatible server (``docs/predict.md``).

Scoring is ``trajprep eval predictions OUT`` (the folder) or ``... OUT/<selection>.jsonl --corpus``.
"""

from __future__ import annotations

from pathlib import Path

import click

from trajprep.commands.common import ClientProgress, api_key_from_env, client_summary, counts_in_order, prune_option, report_others


@click.command("predict")
@click.option("--corpus", required=True, type=click.Path(file_okay=False), help="Exported corpus directory (its manifest.json names the files).")
@click.option("--fold", required=True, help="Fold of the selection, e.g. eth.")
@click.option("--phase", default="test", show_default=True, help="Phase of the selection.")
@click.option("--variant", required=True, help="Variant of the selection, e.g. meter, meter-multimodal, pixel-nocontext.")
@click.option("--endpoint", required=True, help="OpenAI-compatible base URL, e.g. http://127.0.0.1:8000/v1 or https://api.openai.com/v1.")
@click.option("--model", required=True, help="Model name the server knows.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Predictions folder (one file per selection; others' files are kept).")
@click.option("--samples", type=click.IntRange(min=1), default=20, show_default=True, help="Answers per record (best of N).")
@click.option("--format", "request_format", type=click.Choice(["chat", "t5"]), default="chat", show_default=True,
              help="chat: the chat form to /chat/completions; t5: the paper's T5 prompt to /completions.")
@click.option("--system-prompt", default=None, metavar="TEXT|FILE", help="JSON corpus only: the system turn (a chat corpus sends the one it was exported with).")
@click.option("--chat-framing", type=click.Choice(["plain", "t5"]), default=None, help="JSON corpus only: the user turn's framing (default plain, as export --format messages).")
@click.option("--limit", type=click.IntRange(min=1), default=None, help="Only the first N records of each type (a trial run).")
@click.option("--concurrency", type=click.IntRange(min=1), default=8, show_default=True, help="Records in flight.")
@click.option("--temperature", type=click.FloatRange(min=0), default=1.0, show_default=True, help="Sampling temperature of every request.")
@click.option("--top-p", type=click.FloatRange(min=0, max=1, min_open=True), default=None, help="Send top_p (default: none, the server's).")
@click.option("--max-tokens", type=click.IntRange(min=1), default=None, help="Send max_tokens (an answer's limit). Default: none (the server's own limit).")
@click.option("--api-key-env", default="OPENAI_API_KEY", show_default=True, help="NAME of the environment variable holding the API key (unset: no key is sent).")
@click.option("--max-requests", type=click.IntRange(min=1), default=None, help="Send at most this many HTTP requests in this run, then stop (resumable).")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0, min_open=True), default=120.0, show_default=True, help="Seconds for one call.")
@click.option("--wait-scale", type=click.FloatRange(min=0), default=1.0, show_default=True, help="Multiply the waits after a failed call (0 for a local server in tests).")
@click.option("--max-consecutive-failures", type=click.IntRange(min=1), default=10, show_default=True, help="Stop the run after this many failed calls in a row.")
@click.option("--progress/--no-progress", default=None, help="Progress (default on): a bar on a terminal, else a line per 10 % or 30 s.")
@click.option("--quiet", is_flag=True, help="No progress output (errors and the summary remain).")
@prune_option
def predict(
    corpus: str, fold: str, phase: str, variant: str, endpoint: str, model: str, out: str, samples: int, request_format: str,
    system_prompt: str | None, chat_framing: str | None, limit: int | None, concurrency: int, temperature: float, top_p: float | None,
    max_tokens: int | None, api_key_env: str, max_requests: int | None, timeout_s: float, wait_scale: float,
    max_consecutive_failures: int, progress: bool | None, quiet: bool, prune: bool = False,
) -> None:
    """Ask the server for --samples answers to every record of one corpus selection; resumable.

    Each record's answers are appended to OUT/<fold>-<phase>-<variant>.jsonl at once (fsynced): a
    killed run, run again with the same arguments, asks only the records not in the file.
    Predictions of other selections already in --out are kept; --prune removes them.
    """
    from trajprep.corpus.chat import read_system_prompt
    from trajprep.predict.inputs import Selection, find_corpus_file, read_items, request_form
    from trajprep.predict.run import RESUME_HINT, PredictOptions, predictions_name, run_selection
    from trajprep.progress import progress_mode
    from trajprep.zero.client import ClientOptions

    api_key = api_key_from_env(api_key_env)
    selection = Selection(fold, phase, variant)
    source = find_corpus_file(Path(corpus), selection, request_format)
    form = request_form(source, request_format, chat_framing, read_system_prompt(system_prompt) if system_prompt is not None else None)
    options = PredictOptions(format=request_format, samples=samples, temperature=temperature, top_p=top_p, limit=limit)
    items, counts, known = read_items(source, request_format, form, limit)
    client = ClientOptions(
        endpoint=endpoint, model=model, api_key=api_key, concurrency=concurrency, max_requests=max_requests, timeout_s=timeout_s,
        wait_scale=wait_scale, max_consecutive_failures=max_consecutive_failures, max_tokens=max_tokens, keep_rejected=0,
        api="chat" if request_format == "chat" else "completions", resume_hint=RESUME_HINT,
    )
    form_info = None if form is None else {"framing": form.framing, "system_prompt_sha256": form.system_sha256}
    bar = ClientProgress(
        progress_mode(progress, quiet), "predict", "rec",
        lambda s: f"{s.requests:,} req, {s.tokens:,} tok, {s.reasons.get('valid', 0):,}/{s.answers:,} valid",
    )
    notes: list[str] = []
    target = Path(out) / predictions_name(selection)

    def started(stats) -> None:
        for note in notes:
            click.echo(f"note: {note}", err=True)
        notes.clear()
        click.echo(
            f"{source.path.name}: {stats.already_done:,} records already in {target.name}, {stats.todo:,} to run "
            f"({client.url}, model {model}, {samples} answers each)", err=True,
        )
        bar.start(stats)

    try:
        stats = run_selection(
            items, counts, known, Path(out), selection, source, options, client, form_info=form_info,
            protected={"the corpus": Path(corpus)}, on_start=started, on_update=bar.update, on_event=bar.say, notes=notes,
            prune=prune,
        )
    finally:
        bar.close()
    click.echo(f"{client_summary(f'{stats.done:,} records answered ({stats.answers:,} answers)', stats)} -> {target}")
    if stats.reasons:
        from trajprep.predict.run import VERDICTS

        click.echo("answers: " + counts_in_order(stats.reasons, VERDICTS))
    if stats.n_honoured is not None:
        click.echo(f"n: {'honoured' if stats.n_honoured else 'not honoured (one answer per request)'} by the server")
    if stats.reasons.get("length"):
        limit_text = f"--max-tokens {max_tokens}" if max_tokens else "the server's own limit (no --max-tokens sent)"
        click.echo(f"{stats.reasons['length']:,} answers cut off at the token limit ({limit_text}) and unreadable: raise it if answers need more")
    if stats.stopped == "max_requests":
        click.echo(f"stopped at --max-requests {max_requests}: {stats.todo - stats.done:,} records left; run again to continue", err=True)
    report_others(out, stats.others.kept, stats.others.removed)
