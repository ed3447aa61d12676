"""``trajprep eval baselines``, ``trajprep eval predictions`` and ``trajprep eval zero-shot``."""

from __future__ import annotations

import json
from pathlib import Path

import click

from trajprep.commands.common import store_option
from trajprep.errors import TrajprepError
from trajprep.eval.baselines import BASELINES
from trajprep.eval.metrics import BEST_OF
from trajprep.paths import write_text_atomic
from trajprep.splits import SPLIT_HELP
from trajprep.store import TrackStore
from trajprep.windows import WindowOptions



@click.group("eval")
def eval_group() -> None:
    """Score trajectories: zero-shot baselines on a split, generated answers against a corpus, or a zero-shot LLM dump."""


def _csv(value: str | None) -> tuple[str, ...] | None:
    return tuple(v.strip() for v in value.split(",") if v.strip()) if value else None


@eval_group.command("baselines")
@store_option
@click.option("--split", metavar="SPLIT", default="leave-one-out", show_default=True, help=SPLIT_HELP)
@click.option("--folds", default=None, help="Comma-separated folds (default: all folds of the split).")
@click.option(
    "--methods",
    default="stop,linear,kalman,cubic",
    show_default=True,
    help=f"Comma-separated baselines ({', '.join(BASELINES)}).",
)
@click.option(
    "--min-peds",
    type=click.IntRange(1),
    default=WindowOptions.min_peds,
    show_default=True,
    help="Windows need this many complete pedestrians (2: the paper's loader; 1: every trajectory, TrajNet's protocol).",
)
@click.option("--markdown", is_flag=True, help="Print a Markdown table.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="Also write the table as JSON.")
def baselines(
    store: str, split: str, folds: str | None, methods: str, min_peds: int, markdown: bool, json_out: str | None
) -> None:
    """ADE/FDE of the zero-shot baselines on every fold's test windows, and their average."""
    from trajprep.eval.benchmark import baseline_table

    options = WindowOptions(min_peds=min_peds)
    table = baseline_table(TrackStore.open(store), split, folds=_csv(folds), methods=_csv(methods) or (), options=options)
    click.echo(f"split {split}, test windows (8 observed + 12 predicted steps, at least {min_peds} pedestrian(s) per window)")
    click.echo(table.format(markdown=markdown))
    if json_out:
        write_text_atomic(Path(json_out), table.to_json())
        click.echo(f"wrote {json_out}")


def _resolve_corpus(corpus: str, corpus_file: str | None) -> Path:
    path = Path(corpus)
    if path.is_file():
        return path
    if not path.is_dir():
        raise TrajprepError(f"--corpus {corpus}: no such file or directory")
    if corpus_file:
        target = path / corpus_file
        if not target.is_file():
            raise TrajprepError(f"{target}: no such corpus file")
        return target
    files = sorted(p for p in path.iterdir() if p.suffix in (".json", ".jsonl") and p.is_file() and p.name != "manifest.json")
    if len(files) != 1:
        names = ", ".join(p.name for p in files[:8]) or "none"
        raise TrajprepError(f"--corpus {corpus}: {len(files)} corpus files ({names}); name one with --corpus-file")
    return files[0]


@eval_group.command("predictions")
@click.argument("predictions", type=click.Path())
@click.option("--corpus", default=None, type=click.Path(), help="Exported corpus file, or its directory (with --corpus-file); not for a predict folder.")
@click.option("--corpus-file", default=None, help="File name inside --corpus, e.g. eth-test-8-12-pixel-multimodal.json.")
@click.option("--store", "store", type=click.Path(file_okay=False), default=None, help="Track store: homographies for pixel files.")
@click.option("--coords", type=click.Choice(["auto", "meter", "pixel"]), default="auto", show_default=True, help="Coordinates of the corpus file (auto: from its name).")
@click.option("--on-failure", type=click.Choice(["stop", "skip"]), default="stop", show_default=True, help="An unparsable or missing forecast counts as 'stops' (the paper) or is left out.")
@click.option("--metre-truth", type=click.Path(dir_okay=False), default=None, help="Pixel corpus: score against the exact metres of this metre file of the same records (the paper's way).")
@click.option("--best-of", type=int, default=BEST_OF, show_default=True, help="Use at most this many samples per record.")
@click.option("--methods", default="stop,linear,kalman", show_default=True, help=f"A predict folder: baselines beside the model ({', '.join(BASELINES)}; empty: none).")
@click.option("--markdown", is_flag=True, help="A predict folder: Markdown tables.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="Also write the report as JSON.")
def predictions(
    predictions: str,
    corpus: str | None,
    corpus_file: str | None,
    store: str | None,
    coords: str,
    on_failure: str,
    metre_truth: str | None,
    best_of: int,
    methods: str,
    markdown: bool,
    json_out: str | None,
) -> None:
    """Score a JSONL of generated answers ({"id", "type", "prediction": sentence or [K sentences]}),
    or a `trajprep predict` folder: every selection against its own corpus file, best of N per fold
    and AVG beside the baselines."""
    from trajprep.eval.predictions import corpus_coords, load_corpus, load_predictions, scene_homographies, score_predictions
    from trajprep.predict.score import is_predict_folder, score_folder

    if is_predict_folder(Path(predictions)):
        if corpus is not None or corpus_file is not None or store is not None or metre_truth is not None or coords != "auto":
            raise TrajprepError(f"{predictions}: a predict folder names its corpus files; drop --corpus/--corpus-file/--store/--coords/--metre-truth")
        scores = score_folder(Path(predictions), best_of=best_of, on_failure=on_failure, methods=_csv(methods) or ())
        click.echo("\n\n".join(s.format(markdown=markdown) for s in scores))
        if json_out:
            write_text_atomic(Path(json_out), json.dumps({"predictions": str(predictions), "scores": [s.to_dict() for s in scores]}, indent=2) + "\n")
            click.echo(f"wrote {json_out}")
        return
    if corpus is None:
        raise TrajprepError(f"{predictions}: a predictions file is scored against --corpus (a file, or its directory with --corpus-file)")
    path = _resolve_corpus(corpus, corpus_file)
    kind = corpus_coords(path, coords)
    records = load_corpus(path)
    homographies = None
    units = "m"
    if store is not None:
        track_store = TrackStore.open(store)
        scenes = set().union(*(set(s.tolist()) for s in records.scene.values()))
        if kind == "pixel":
            homographies = scene_homographies(track_store, scenes)
        table = track_store.scenes_table()
        stored_units = set(table.filter(table["scene"].is_in(sorted(scenes)))["units"].to_list())
        if len(stored_units) == 1:
            units = stored_units.pop()
    elif kind == "pixel":
        raise TrajprepError(f"{path.name} is a pixel file: pass --store to convert its answers to metres")
    report = score_predictions(
        load_predictions(Path(predictions)),
        records,
        coords=kind,
        homographies=homographies,
        units=units,
        on_failure=on_failure,
        best_of=best_of,
        metre_truth=load_corpus(Path(metre_truth)) if metre_truth else None,
    )
    report["predictions"] = str(predictions)
    click.echo(format_report(report))
    if json_out:
        write_text_atomic(Path(json_out), json.dumps(report, indent=2) + "\n")
        click.echo(f"wrote {json_out}")


def format_report(report: dict) -> str:
    """A short human-readable summary of :func:`score_predictions`'s report."""
    lines = [
        f"corpus {report['corpus']} ({report['coords']}; errors in {report['units']}"
        f"{'' if report['truth'] == report['corpus'] else ', truth from ' + report['truth']}); "
        f"failed/missing answers: {report['on_failure']}; best of {report['best_of']}"
    ]
    for kind in report["types"]:
        t = report["types"].get(kind)
        if t is None:
            continue
        head = (
            f"{kind:<11} records {t['records']}, predicted {t['predicted']}, samples {t['samples']}, "
            f"parse failures {t['parse_failures']}, missing {t['missing']}"
        )
        if t["unmatched"]:
            head += f", unknown ids {t['unmatched']}"
        if "ade" in t:
            head += f" | ADE {t['ade']:.4f} FDE {t['fde']:.4f} (K={t['k']}, {t['scored']} scored)"
        elif "endpoint_error" in t:
            head += f" | endpoint error {t['endpoint_error']:.4f} ({t['scored']} scored)"
        elif "accuracy" in t:
            head += f" | accuracy {t['accuracy']:.4f} (of answered {t['accuracy_answered']:.4f})"
        lines.append(head)
        for problem, count in t["problems"].items():
            lines.append(f"{'':<11}   {count} x {problem}")
    return "\n".join(lines)


@eval_group.command("zero-shot")
@click.argument("dump", type=click.Path())
@click.option("--best-of", type=click.IntRange(min=1), default=BEST_OF, show_default=True, help="K: the first K samples of each pedestrian.")
@click.option("--include-incomplete", is_flag=True, help="Score every pedestrian on the samples it has (default: only those with K).")
@click.option("--methods", default="stop,linear,kalman", show_default=True, help=f"Baselines beside the model ({', '.join(BASELINES)}; empty: none).")
@click.option("--markdown", is_flag=True, help="Print a Markdown table.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, help="Also write the report as JSON.")
@click.option("--examples", type=click.IntRange(min=0), default=2, show_default=True, help="Rejected replies shown per verdict (from rejected.jsonl beside the dump; 0: none).")
def zero_shot(dump: str, best_of: int, include_incomplete: bool, methods: str, markdown: bool, json_out: str | None, examples: int) -> None:
    """Best-of-K ADE/FDE of a zero-shot dump (`trajprep zero-shot run`/`import-dump`) per fold and
    averaged, beside the baselines on the same pedestrians; then the calls' verdicts and a few
    rejected replies of each."""
    from trajprep.zero.dump import read_dump, read_rejected, read_run, resolve_dump, verdict_lines
    from trajprep.zero.score import score_dump

    path = resolve_dump(dump)
    records, torn = read_dump(path)
    if torn is not None:
        click.echo(f"note: {torn.message(path, 'ignored')}", err=True)
    run = read_run(path.parent) or {}
    expected = run.get("folds") or None
    report = score_dump(
        records, best_of=best_of, include_incomplete=include_incomplete, methods=_csv(methods) or (),
        expected=expected, folds=list(expected or ()),
    )
    click.echo(report.format(markdown=markdown))
    rejected, torn_rejected = read_rejected(path.parent)
    if torn_rejected:
        click.echo(f"note: {path.parent / 'rejected.jsonl'}: ignored a torn last line (from an interrupted run)", err=True)
    verdicts = verdict_lines(records, rejected, examples=examples)
    if verdicts:
        click.echo("\n" + "\n".join(verdicts))
    if json_out:
        write_text_atomic(Path(json_out), json.dumps({"dump": str(path), **report.to_dict()}, indent=2) + "\n")
        click.echo(f"wrote {json_out}")
