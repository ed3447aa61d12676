"""``trajprep predict``'s run: the output folder, the predictions file, and the loop over records.

The output folder (``--out``, a trajprep ``predictions`` directory: ledger, lock, atomic writes,
:mod:`trajprep.outputs`) holds one predictions file per selection, ``<fold>-<phase>-<variant>.jsonl``,
and ``predict.json`` recording each selection's corpus file (path, sha256), request settings,
model and endpoint. Predictions of other selections are kept when another one is run (they are
removed only by an explicit prune).

A predictions file has one JSON line per record whose answers are all in: ``id``, ``type``,
``prediction`` (the ``--samples`` answer texts, the format ``trajprep eval predictions`` reads),
``finish_reasons``, ``verdicts`` (each answer: ``valid``, ``length`` (cut off at the token limit
and unreadable), ``empty`` or ``parse_failed``), ``usage`` and, last, ``line_sha256``. Each line is
fsynced before the next record counts: a killed run loses only the records in flight, a torn last
line is cut off by the next run, which asks only the records not in the file (nothing finished is
asked again). A selection resumed with another corpus file, model, format, sample count or
request settings is refused.

Answers per record: ``n`` = the answers still needed, where the server honours it; a server that
answers fewer choices than asked (``transformers serve`` ignores ``n``) or refuses ``n`` is then
asked one answer per request for the rest of the run. Failed calls are retried (exponential
backoff) through the shared client (:mod:`trajprep.zero.client`: 429 / Retry-After, configuration
errors ending the run at once with the server's message, a dead server ending it after a run of
failures).
"""

from __future__ import annotations

import asyncio
import json
import random
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import httpx

from trajprep import __version__
from trajprep.errors import InputFormatError
from trajprep.eval.answers import AnswerError, parse_answer
from trajprep.outputs import Others, OutputDir
from trajprep.predict.inputs import CorpusFile, Item, PredictError, Selection
from trajprep.zero.client import ApiFailure, ChatClient, Choice, ClientOptions, Event, RunStats, Sleep, run_pool
from trajprep.zero.dump import DumpWriter, TornTail, check_line_digest, cut_torn_tail, iter_json_lines, line_with_digest
from trajprep.zero.errors import EndpointError

RUN = "predict.json"
RUN_FORMAT = "trajprep-predictions"
RUN_VERSION = 1
KIND = "predictions"
VERDICTS: tuple[str, ...] = ("valid", "length", "empty", "parse_failed")
MAX_FAILED_CALLS = 20          # failed calls of one record before the run stops (resumable)
BACKOFF_S = (1.0, 30.0)        # a failed call's wait: 1, 2, 4, ... s (jittered), at most 30, times wait_scale
# what a run stopped by a dead server can say
RESUME_HINT = "finished records are in the predictions file: run the same command again to resume"


@dataclass(frozen=True)
class PredictOptions:
    """The request settings of a selection (recorded in ``predict.json``; a resume must match)."""

    format: str = "chat"               # chat: /chat/completions with messages; t5: /completions with the T5 prompt
    samples: int = 20
    temperature: float = 1.0
    top_p: float | None = None
    limit: int | None = None           # the first N records of each type

    def __post_init__(self) -> None:
        if self.samples < 1 or (self.limit is not None and self.limit < 1):
            raise PredictError("--samples and --limit must be positive")
        if self.temperature < 0 or (self.top_p is not None and not 0 < self.top_p <= 1):
            raise PredictError("--temperature must not be negative and --top-p must be in (0, 1]")


@dataclass(frozen=True)
class Answered:
    """One record's answers: a line of the predictions file."""

    item: Item
    answers: tuple[Choice, ...]
    verdicts: tuple[str, ...]
    usage: dict

    def to_line(self) -> str:
        return line_with_digest({
            "id": self.item.id, "type": self.item.type, "prediction": [a.content for a in self.answers],
            "finish_reasons": [a.finish_reason for a in self.answers], "verdicts": list(self.verdicts), "usage": self.usage,
        })


def verdict(kind: str, answer: Choice, frames: int) -> str:
    """How ``trajprep eval predictions`` will read an answer: ``valid`` when it parses."""
    try:
        parse_answer(kind, answer.content, frames=frames)
    except AnswerError:
        if answer.cut:
            return "length"
        return "empty" if not answer.content.strip() else "parse_failed"
    return "valid"


def predictions_name(selection: Selection) -> str:
    return f"{selection.name}.jsonl"


def read_predictions(path: Path, *, cut: bool = False) -> tuple[list[tuple[int, dict]], TornTail | None]:
    """The lines of a predictions file (checked against their ``line_sha256``), and its torn last
    line if a kill left one (cut off the file when ``cut``)."""
    torn: list[TornTail] = []
    lines: list[tuple[int, dict]] = []
    seen: dict[tuple[object, object], int] = {}
    for line_no, value in iter_json_lines(path, torn, "the predictions"):
        recorded = value.pop("line_sha256", None)
        check_line_digest(value, recorded, path, line_no, "remove that line: a resumed `trajprep predict` with the same --out asks that record again")
        key = (value.get("type", "forecast"), value.get("id"))
        if not isinstance(value.get("prediction"), list) or key in seen:
            problem = "a record already on line " + str(seen[key]) if key in seen else "a line needs 'id', 'type' and a 'prediction' list"
            raise InputFormatError(path, line_no, key, problem)
        seen[key] = line_no
        lines.append((line_no, value))
    tail = torn[0] if torn else None
    if cut and tail is not None:
        cut_torn_tail(path, tail)
    return lines, tail


def selection_record(
    selection: Selection, source: CorpusFile, options: PredictOptions, client: ClientOptions, form_info: dict | None, records: int,
) -> dict:
    """``predict.json``'s entry of a selection (never the key: only the name of its variable is known to the CLI)."""
    return {
        "fold": selection.fold, "phase": selection.phase, "variant": selection.variant, "file": predictions_name(selection),
        "corpus_file": str(source.path.resolve()), "corpus_sha256": source.sha256, "units": source.entry.get("units"),
        "model": client.model, "endpoint": client.base, "api": client.api, "max_tokens": client.max_tokens,
        "format": options.format, "samples": options.samples, "temperature": options.temperature, "top_p": options.top_p,
        "limit": options.limit, "chat": form_info, "records": records, "trajprep": __version__,
    }


# what must be the same for a resumed selection to add to its file (not --limit: a trial run of the
# first records is continued by the whole one)
_BINDING = ("corpus_sha256", "model", "api", "max_tokens", "format", "samples", "temperature", "top_p", "chat")


def read_run(out: OutputDir) -> dict:
    path = out.root / RUN
    if not path.is_file():
        return {"format": RUN_FORMAT, "version": RUN_VERSION, "selections": {}}
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PredictError(f"{path}: unreadable predict record ({exc}); choose another --out") from None
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT or not isinstance(run.get("selections"), dict):
        raise PredictError(f"{path}: not a trajprep predict record; choose another --out")
    return run


@dataclass
class PredictStats(RunStats):
    """:class:`RunStats` of records: ``done`` records finished, ``reasons`` the answers' verdicts."""

    answers: int = 0
    n_honoured: bool | None = None           # whether the server answered n choices (None: not asked yet)
    others: Others = Others()                # other selections' files in the folder: kept, or removed by --prune


@dataclass
class _State:
    """What the run learns about the server as it goes (one per run, never module-wide)."""

    n_ok: bool | None = None
    announced: bool = False


async def answer_item(
    item: Item, client: ChatClient, options: PredictOptions, stats: PredictStats, state: _State, frames: int,
) -> Answered:
    """Ask until ``options.samples`` answers of ``item`` are in (``n`` when the server honours it)."""
    answers: list[Choice] = []
    verdicts: list[str] = []
    usage = {"requests": 0, "prompt_tokens": 0, "completion_tokens": 0}
    failures = 0
    payload = item.payload()
    while len(answers) < options.samples:
        want = options.samples - len(answers)
        extra: dict[str, object] = {}
        if options.top_p is not None:
            extra["top_p"] = options.top_p
        asked_n = want > 1 and state.n_ok is not False
        if asked_n:
            extra["n"] = want
        try:
            result = await client.complete(payload, options.temperature, usage, extra=extra)
        except EndpointError as exc:
            # n not known to work (another record's request may have found it refused meanwhile)
            if not (asked_n and state.n_ok is not True and exc.status in (400, 422)):
                raise
            # a server that refuses n > 1 (e.g. "n must be 1"): one answer per request from now on;
            # if it was not about n, the same request without n fails the same way and ends the run
            if state.n_ok is None:
                client.event(f"note: {client.options.url} refused n={want} ({exc}): asking one answer per request")
            state.n_ok = False
            stats.n_honoured = False
            continue
        except ApiFailure as exc:
            client.notify()
            stats.reasons["api_error"] = stats.reasons.get("api_error", 0) + 1
            failures += 1
            client.failed(str(exc))  # may end the run (a dead server)
            if failures >= MAX_FAILED_CALLS:
                raise EndpointError(f"{item.type} {item.id}: {failures} calls failed (last: {exc}); {RESUME_HINT}") from None
            wait = client.rng.uniform(0.5, 1.0) * min(BACKOFF_S[1], BACKOFF_S[0] * 2.0 ** (failures - 1)) * client.options.wait_scale
            if wait >= 5.0:
                client.event(f"{item.type} {item.id}: {exc}; retry {failures}/{MAX_FAILED_CALLS} in {wait:.0f} s", key=str(exc)[:80])
            await client.sleep(wait)
            continue
        got = result.choices[:want] if result.choices else (Choice(result.content, result.finish_reason),)
        if asked_n and state.n_ok is None:
            state.n_ok = len(result.choices) >= want
            stats.n_honoured = state.n_ok
            if not state.n_ok and not state.announced:
                state.announced = True
                client.event(f"note: the server answered {len(result.choices)} of n={want} choices: asking one answer per request (requests per record: {options.samples})")
        answers.extend(got)
        for a in got:
            verdicts.append(verdict(item.type, a, frames))
            stats.reasons[verdicts[-1]] = stats.reasons.get(verdicts[-1], 0) + 1
        stats.answers += len(got)
        client.notify()
    return Answered(item, tuple(answers), tuple(verdicts), usage)


def run_selection(
    items: list[Item],
    counts: dict[str, int],
    known: set[tuple[str, int]],
    out: Path,
    selection: Selection,
    source: CorpusFile,
    options: PredictOptions,
    client: ClientOptions,
    *,
    form_info: dict | None = None,
    frames: int = 12,
    protected: dict[str, Path] | None = None,
    sleep: Sleep | None = None,
    rng: random.Random | None = None,
    transport: httpx.AsyncBaseTransport | None = None,
    on_start: Callable[[PredictStats], None] | None = None,
    on_update: Callable[[RunStats, bool], None] | None = None,
    on_event: Event | None = None,
    notes: list[str] | None = None,
    prune: bool = False,
) -> PredictStats:
    """Answer every item not yet in ``out``'s predictions file of ``selection``, resumably.

    ``counts``: the corpus file's records per type; ``known``: every record's ``(type, id)`` (a
    resumed file may hold records a smaller ``--limit`` now leaves out: they are kept). Files of
    other selections in ``out`` are kept; ``prune`` removes them (and their entries in
    ``predict.json``) once this run ended without an error (docs/reliability.md, the one rule)."""
    with OutputDir(out, KIND, protected=protected, command="trajprep predict") as folder:
        run = read_run(folder)
        name = predictions_name(selection)
        path = folder.claim(name)
        record = selection_record(selection, source, options, client, form_info, sum(min(c, options.limit or c) for c in counts.values()))
        lines, torn = read_predictions(path)
        earlier = run["selections"].get(selection.name)
        if lines and earlier is None:
            raise PredictError(f"{path}: holds {len(lines):,} records but {folder.root / RUN} does not say how they were asked; use another --out")
        if lines:
            changed = [k for k in _BINDING if earlier.get(k) != record[k]]
            if changed:
                shown = ", ".join(f"{k} {earlier.get(k)!r} -> {record[k]!r}" for k in changed[:3])
                raise PredictError(
                    f"{path}: holds {len(lines):,} records predicted with other settings ({shown}); "
                    "use another --out, or the same settings to resume"
                )
        for line_no, value in lines:
            if (value.get("type", "forecast"), value.get("id")) not in known:
                raise PredictError(f"{path}:{line_no}: record {value.get('type')} {value.get('id')} is not in {source.path.name} (another corpus?); use another --out")
        if torn is not None:
            cut_torn_tail(path, torn)
            if notes is not None:
                notes.append(f"{path}: dropped a torn last line ({torn.size} bytes, from an interrupted run); that record is asked again")
        # other selections' entries stay as they are (their files are kept)
        run["selections"][selection.name] = record
        folder.write_text(RUN, json.dumps(run, indent=2) + "\n")
        done = {(v.get("type", "forecast"), v.get("id")) for _, v in lines}
        todo = [item for item in items if item.key not in done]
        stats = PredictStats(todo=len(todo), already_done=len(done))
        if on_start:
            on_start(stats)
        if todo:
            _answer(todo, path, client, options, stats, frames, sleep, rng, transport, on_update, on_event)
        stats.others = folder.settle({name, RUN}, prune)
        if stats.others.removed:
            run["selections"] = {selection.name: record}
            folder.write_text(RUN, json.dumps(run, indent=2) + "\n")
    return stats


def _answer(
    todo: list[Item], path: Path, client: ClientOptions, options: PredictOptions, stats: PredictStats, frames: int,
    sleep: Sleep | None, rng: random.Random | None, transport: httpx.AsyncBaseTransport | None,
    on_update: Callable[[RunStats, bool], None] | None, on_event: Event | None,
) -> None:
    """Ask the server for every item of ``todo``, each answered record appended to ``path`` durably."""
    state = _State()
    with DumpWriter(path) as writer:
        async def handle(item: Item, chat_client: ChatClient) -> None:
            answered = await answer_item(item, chat_client, options, stats, state, frames)
            writer.append(answered)  # durable before the record counts
            stats.done += 1
            if on_update:
                on_update(stats, True)

        asyncio.run(run_pool(
            todo, handle, client, stats, sleep=sleep or asyncio.sleep, rng=rng, transport=transport,  # type: ignore[arg-type]
            on_update=on_update, on_event=on_event,
        ))
