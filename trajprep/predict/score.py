"""A ``trajprep predict`` folder scored: best-of-N ADE/FDE per fold and AVG, beside the baselines.

Each selection of ``predict.json`` is scored against its own corpus file (checked by sha256) with
:func:`trajprep.eval.predictions.score_predictions` (the paper's rules: an unreadable or missing
answer is "the pedestrian stops", unless ``on_failure="skip"``), on the records the run was asked
for (the first ``limit`` of each type, when it had one). Selections of one phase and variant make
one table: the model's forecast row, then stop / linear / Kalman on the same records' observed
points (metre files; a pixel file's baselines would need the store's homographies and are left
out), and the AVG column (the mean of the folds' figures, the paper's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from trajprep.eval.baselines import BASELINES
from trajprep.eval.benchmark import BaselineTable
from trajprep.eval.metrics import BEST_OF, Metrics, ade_fde
from trajprep.eval.predictions import CorpusRecords, load_corpus, load_predictions, score_predictions
from trajprep.predict.inputs import PredictError, file_sha256
from trajprep.predict.run import RUN, RUN_FORMAT

PAPER_BASELINES = ("stop", "linear", "kalman")


@dataclass(frozen=True)
class FolderScore:
    """One phase and variant of a predict folder: the table and each fold's full report."""

    phase: str
    variant: str
    model: str
    table: BaselineTable | None           # None: no fold had a forecast to score
    reports: dict[str, dict]              # fold -> score_predictions' report

    def format(self, markdown: bool = False) -> str:
        lines = [f"{self.phase} / {self.variant}, model {self.model}"]
        if self.table is not None:
            lines.append(self.table.format(markdown=markdown).rstrip("\n"))
        for fold, report in self.reports.items():
            for kind, t in report["types"].items():
                extra = f", unknown ids {t['unmatched']}" if t["unmatched"] else ""
                figures = ""
                if "accuracy" in t:
                    figures = f" | accuracy {t['accuracy']:.4f}"
                elif "endpoint_error" in t:
                    figures = f" | endpoint error {t['endpoint_error']:.4f}"
                lines.append(
                    f"{fold} {kind}: records {t['records']}, predicted {t['predicted']}, samples {t['samples']}, "
                    f"parse failures {t['parse_failures']}, missing {t['missing']}{extra}{figures}"
                )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, object]:
        return {
            "phase": self.phase, "variant": self.variant, "model": self.model,
            "table": None if self.table is None else self.table.to_dict(), "reports": self.reports,
        }


def is_predict_folder(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / RUN).is_file()


def _first(records: CorpusRecords, limit: int | None) -> CorpusRecords:
    """The records a run with ``--limit`` asked for: the first ``limit`` of each type, in file order."""
    if limit is None:
        return records
    cut = {k: slice(0, limit) for k in records.ids}
    return CorpusRecords(
        records.path, {k: v[cut[k]] for k, v in records.ids.items()}, {k: v[cut[k]] for k, v in records.scene.items()},
        {k: v[cut[k]] for k, v in records.obs.items()}, {k: v[cut[k]] for k, v in records.pred.items()},
        {k: v[: limit] for k, v in records.answer.items()},
    )


def score_folder(
    folder: Path, *, best_of: int = BEST_OF, on_failure: str = "stop", methods: Sequence[str] = PAPER_BASELINES,
) -> list[FolderScore]:
    """Score every selection of a predict folder (see the module docstring)."""
    import json

    folder = Path(folder)
    try:
        run = json.loads((folder / RUN).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PredictError(f"{folder / RUN}: unreadable ({exc})") from None
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT or not isinstance(run.get("selections"), dict):
        raise PredictError(f"{folder / RUN}: not a trajprep predict record")
    unknown = [m for m in methods if m not in BASELINES]
    if unknown:
        raise PredictError(f"unknown baseline(s) {', '.join(unknown)}; choose from {', '.join(BASELINES)}")
    groups: dict[tuple[str, str], list[dict]] = {}
    for entry in run["selections"].values():
        if (folder / entry["file"]).is_file():
            groups.setdefault((entry["phase"], entry["variant"]), []).append(entry)
    if not groups:
        raise PredictError(f"{folder}: no predictions file yet (run `trajprep predict --out {folder}` first)")
    out = []
    for (phase, variant), entries in sorted(groups.items()):
        entries.sort(key=lambda e: e["fold"])
        models = sorted({str(e["model"]) for e in entries})
        model = " + ".join(models)
        k = min(best_of, max(int(e["samples"]) for e in entries))
        row = f"{model} (best of {k})"
        metrics: dict[tuple[str, str], Metrics] = {}
        reports: dict[str, dict] = {}
        folds: list[str] = []
        units = "m"
        for e in entries:
            corpus_path = Path(e["corpus_file"])
            if not corpus_path.is_file():
                raise PredictError(f"{corpus_path}: the corpus file of {e['file']} is gone; score it with `trajprep eval predictions FILE --corpus ...`")
            if file_sha256(corpus_path) != e["corpus_sha256"]:
                raise PredictError(f"{corpus_path}: changed since {e['file']} was predicted (sha256); export it again or predict again")
            records = _first(load_corpus(corpus_path), e.get("limit"))
            pixel = e.get("units") == "pixel"
            if pixel:
                raise PredictError(
                    f"{e['file']}: a pixel selection is scored with `trajprep eval predictions {folder / e['file']} --corpus {corpus_path} --store STORE`"
                )
            report = score_predictions(load_predictions(folder / e["file"]), records, best_of=best_of, on_failure=on_failure)
            report["predictions"] = str(folder / e["file"])
            reports[e["fold"]] = report
            forecast = report["types"].get("forecast")
            if not forecast or "ade" not in forecast:
                continue
            folds.append(e["fold"])
            metrics[(row, e["fold"])] = Metrics(forecast["ade"], forecast["fde"], forecast["scored"])
            obs, pred = records.obs["forecast"], records.pred["forecast"]
            for m in methods:
                metrics[(m, e["fold"])] = ade_fde(BASELINES[m](obs, pred.shape[1]), pred)
        table = BaselineTable(phase, units, tuple(folds), (row, *methods), metrics, min_peds=2) if folds else None
        out.append(FolderScore(phase, variant, model, table, reports))
    return out
