"""Scoring generated answers against an exported corpus file.

Predictions file: JSON Lines, one object per line, matched to the corpus records by ``(type, id)``::

    {"id": 17, "type": "forecast", "prediction": "Pedestrian 0 will move along the trajectory [...] ..."}
    {"id": 17, "type": "forecast", "prediction": ["<sample 1>", "<sample 2>", ...]}

- ``id``: the corpus record's ``id`` (ids count from 0 within each type); ``type`` defaults to
  ``forecast``; ``prediction``: one answer sentence or a list of K sampled sentences. Several lines
  with the same ``(type, id)`` add their samples together.
- Forecasts are scored with ADE/FDE pooled over all target records; with several samples, the best of
  the first ``best_of`` (20) of them (ADE and FDE each minimised on their own, as the paper does).
- A sentence that does not parse is a *parse failure*; a corpus record without any prediction is
  *missing*. With ``on_failure="stop"`` (the paper's choice) a failed sample, or a missing record,
  counts as "the pedestrian stops" (the last observed point repeated; among K samples it is one of the
  candidates, as in the paper); with ``"skip"`` failed samples are dropped and records left without
  any are not scored. Both counts are always reported.
- Pixel files (``-pixel`` in the name, or ``coords="pixel"``): answers and ground truth are integers
  of a quarter-scale image; both go to metres through the scene's image→world homography from the
  track store (``store``), found by the records' ``scene`` name. The pixel truth is quantised (ADE
  0.14 m between the golden eth pixel and metre answers); ``metre_truth`` (the matching metre file)
  scores against exact metres instead, as the paper does.
- Destination answers are scored by their distance to the last ground-truth point; direction, group,
  collision and mimicry answers by the accuracy of each record's first sample (a parse failure or a
  missing one counts as wrong).
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trajprep.corpus.chat import ChatFormError, assistant_content
from trajprep.eval.answers import ANSWER_TYPES, IMAGE_SCALE, AnswerError, parse_answer
from trajprep.errors import InputFormatError, StoreError, TrajprepError
from trajprep.eval.metrics import BEST_OF, ade_fde, best_of_k
from trajprep.store import TrackStore
from trajprep.tasks import POINT, TASKS, TRAJECTORY, TaskRegistry

ON_FAILURE = ("stop", "skip")
COORDS = ("auto", "meter", "pixel")
MAX_PROBLEMS_SHOWN = 5


@dataclass(frozen=True)
class CorpusRecords:
    """The records of one corpus file, grouped by type (arrays aligned with ``ids[type]``)."""

    path: Path
    ids: dict[str, np.ndarray]          # type -> (N,) record ids
    scene: dict[str, np.ndarray]        # type -> (N,) scene names
    obs: dict[str, np.ndarray]          # type -> (N, T_obs, 2) float64, as written (metres or pixels)
    pred: dict[str, np.ndarray]         # type -> (N, T_pred, 2) float64
    answer: dict[str, list[str]]        # type -> the ground-truth answer sentences

    @property
    def types(self) -> list[str]:
        """The file's record types, the paper's six in their order first."""
        return [t for t in ANSWER_TYPES if t in self.ids] + [t for t in self.ids if t not in ANSWER_TYPES]


def _read_jsonl(path: Path) -> list[tuple[int, dict]]:
    if not path.is_file():
        raise InputFormatError(path, None, str(path), "no such file")
    rows = []
    with open(path, encoding="utf-8") as handle:
        for line_no, line in enumerate(handle, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise InputFormatError(path, line_no, line[:80], f"not JSON ({exc.msg})") from exc
            if not isinstance(obj, dict):
                raise InputFormatError(path, line_no, line[:80], "expected a JSON object")
            rows.append((line_no, obj))
    return rows


def load_corpus(path: Path) -> CorpusRecords:
    """Read an exported corpus file (JSON Lines with ``id, type, scene, obs_traj, pred_traj`` and the
    answer: ``forecast``, or the assistant turn of a chat form, ``messages`` / ``completion``)."""
    path = Path(path)
    grouped: dict[str, list[tuple[int, dict]]] = {}
    for line_no, obj in _read_jsonl(path):
        missing = [k for k in ("id", "type", "scene", "obs_traj", "pred_traj") if k not in obj]
        if not any(k in obj for k in ("forecast", "messages", "completion")):
            missing.append("forecast")
        if missing:
            raise InputFormatError(path, line_no, sorted(obj)[:8], f"corpus record lacks {', '.join(missing)}")
        grouped.setdefault(obj["type"], []).append((line_no, obj))
    if not grouped:
        raise InputFormatError(path, None, str(path), "corpus file holds no records")
    ids, scene, obs, pred, answer = {}, {}, {}, {}, {}
    for kind, rows in grouped.items():
        try:
            ids[kind] = np.array([o["id"] for _, o in rows], dtype=np.int64)
            obs[kind] = np.array([o["obs_traj"] for _, o in rows], dtype=np.float64)
            pred[kind] = np.array([o["pred_traj"] for _, o in rows], dtype=np.float64)
        except (ValueError, TypeError) as exc:
            raise InputFormatError(path, None, kind, f"ragged or non-numeric id/obs_traj/pred_traj ({exc})") from exc
        if obs[kind].ndim != 3 or pred[kind].ndim != 3 or obs[kind].shape[-1] != 2 or pred[kind].shape[-1] != 2:
            raise InputFormatError(path, None, kind, "obs_traj/pred_traj must be lists of (x, y) pairs")
        if len(set(ids[kind].tolist())) != ids[kind].size:
            raise InputFormatError(path, None, kind, "duplicate record ids")
        scene[kind] = np.array([o["scene"] for _, o in rows], dtype=object)
        try:
            answer[kind] = [assistant_content(o) for _, o in rows]
        except ChatFormError as exc:
            raise InputFormatError(path, None, kind, str(exc)) from None
    return CorpusRecords(path, ids, scene, obs, pred, answer)


def load_predictions(path: Path, tasks: TaskRegistry = TASKS) -> dict[tuple[str, int], list[object]]:
    """``(type, id) -> [sentence, ...]`` from a predictions file (format in the module docstring).

    Sentences are kept as given (even non-strings) so that a malformed one is counted as a parse failure.
    """
    path = Path(path)
    out: dict[tuple[str, int], list[object]] = {}
    for line_no, obj in _read_jsonl(path):
        if "id" not in obj or "prediction" not in obj:
            raise InputFormatError(path, line_no, sorted(obj)[:8], "a prediction needs 'id' and 'prediction'")
        kind = obj.get("type", "forecast")
        if kind not in tasks:
            raise InputFormatError(path, line_no, kind, f"unknown type (one of {', '.join(tasks.names)})")
        rid = obj["id"]
        if isinstance(rid, bool) or not isinstance(rid, int):
            raise InputFormatError(path, line_no, rid, "'id' must be an integer")
        pred = obj["prediction"]
        samples = pred if isinstance(pred, list) else [pred]
        if not samples:
            raise InputFormatError(path, line_no, pred, "'prediction' is an empty list")
        out.setdefault((kind, rid), []).extend(samples)
    return out


def corpus_coords(path: Path, coords: str = "auto") -> str:
    """``meter`` or ``pixel``: from ``coords``, else from the corpus file name (``-meter`` / ``-pixel``)."""
    if coords not in COORDS:
        raise TrajprepError(f"coords must be one of {', '.join(COORDS)} (got {coords!r})")
    if coords != "auto":
        return coords
    name = Path(path).name
    found = [c for c in ("meter", "pixel") if f"-{c}" in name]
    if len(found) != 1:
        raise TrajprepError(f"{name}: cannot tell metres from pixels by the file name; pass --coords meter|pixel")
    return found[0]


def scene_homographies(store: TrackStore, scenes: set[str]) -> dict[str, np.ndarray]:
    """Image→world homography of each scene name (all stored subsets of a scene must agree)."""
    table = store.scenes_table()
    out = {}
    for name in sorted(scenes):
        rows = table.filter(table["scene"] == name)
        hs = {tuple(h) for h in rows["homography"].to_list() if h is not None}
        if not hs:
            raise StoreError(f"{store.root}: no homography for scene {name!r} (needed to read pixel answers)")
        if len(hs) > 1:
            raise StoreError(f"{store.root}: scene {name!r} has {len(hs)} different homographies")
        out[name] = np.asarray(hs.pop(), dtype=np.float64).reshape(3, 3)
    return out


def check_same_records(a: CorpusRecords, b: CorpusRecords) -> None:
    """``a`` and ``b`` hold the same records (types, ids, scenes, trajectory shapes), e.g. the pixel and
    metre files of one fold and phase."""
    for kind in a.types:
        same = (
            kind in b.ids
            and np.array_equal(a.ids[kind], b.ids[kind])
            and np.array_equal(a.scene[kind], b.scene[kind])
            and a.pred[kind].shape == b.pred[kind].shape
        )
        if not same:
            raise TrajprepError(f"{b.path.name} does not hold the same {kind} records as {a.path.name}")


@dataclass
class TypeScore:
    """What was scored for one answer type."""

    records: int = 0              # corpus records of this type
    predicted: int = 0            # records with at least one prediction
    samples: int = 0              # sentences read (after the best-of cut)
    parse_failures: int = 0       # sentences that did not parse
    missing: int = 0              # records without any prediction
    unmatched: int = 0            # predictions whose id is not in the corpus
    problems: Counter = field(default_factory=Counter)
    metrics: dict[str, float | int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        return {
            "records": self.records,
            "predicted": self.predicted,
            "samples": self.samples,
            "parse_failures": self.parse_failures,
            "missing": self.missing,
            "unmatched": self.unmatched,
            "problems": dict(self.problems.most_common(MAX_PROBLEMS_SHOWN)),
            **self.metrics,
        }


def _problem_key(exc: AnswerError) -> str:
    return exc.problem if len(exc.problem) <= 60 else exc.problem[:57] + "..."


def score_predictions(
    predictions: dict[tuple[str, int], list[object]],
    corpus: CorpusRecords,
    *,
    coords: str = "meter",
    homographies: dict[str, np.ndarray] | None = None,
    units: str = "m",
    on_failure: str = "stop",
    best_of: int = BEST_OF,
    metre_truth: CorpusRecords | None = None,
    tasks: TaskRegistry = TASKS,
) -> dict[str, object]:
    """Score parsed-or-not predictions against the corpus; returns a JSON-able report.

    ``metre_truth``: for a pixel corpus, the metre file of the same records, whose 6-decimal metres
    replace the pixel ground truth (integers of a quarter-scale image, off by ~0.1 m in ETH): the
    paper scores pixel models against the dataset's metres this way.
    """
    if on_failure not in ON_FAILURE:
        raise TrajprepError(f"on_failure must be one of {', '.join(ON_FAILURE)} (got {on_failure!r})")
    if best_of < 1:
        raise TrajprepError(f"best_of must be at least 1 (got {best_of})")
    pixel = coords == "pixel"
    if pixel and homographies is None:
        raise TrajprepError("pixel answers need the scenes' homographies: pass --store")
    if metre_truth is not None:
        if not pixel:
            raise TrajprepError("metre ground truth replaces the truth of a pixel corpus only")
        check_same_records(corpus, metre_truth)
    report: dict[str, object] = {
        "corpus": str(corpus.path),
        "coords": coords,
        "units": "m" if pixel else units,
        "on_failure": on_failure,
        "best_of": best_of,
        "truth": str(metre_truth.path) if metre_truth is not None else str(corpus.path),
        "types": {},
    }
    by_type: dict[str, dict[int, list[object]]] = {}
    for (kind, rid), samples in predictions.items():
        by_type.setdefault(kind, {})[rid] = samples[:best_of]
    for kind in tasks.names:
        if kind not in corpus.ids and kind not in by_type:
            continue
        score = TypeScore()
        given = by_type.get(kind, {})
        known = set(corpus.ids.get(kind, np.zeros(0, dtype=np.int64)).tolist())
        score.unmatched = sum(1 for rid in given if rid not in known)
        if kind in corpus.ids:
            exact = metre_truth.pred[kind] if metre_truth is not None else None
            _score_type(kind, score, given, corpus, pixel, homographies, on_failure, exact, tasks)
        report["types"][kind] = score.to_dict()  # type: ignore[index]
    return report


def _score_type(
    kind: str,
    score: TypeScore,
    given: dict[int, list[object]],
    corpus: CorpusRecords,
    pixel: bool,
    homographies: dict[str, np.ndarray] | None,
    on_failure: str,
    exact_truth: np.ndarray | None = None,
    tasks: TaskRegistry = TASKS,
) -> None:
    ids, scenes = corpus.ids[kind], corpus.scene[kind]
    geometric = tasks[kind].answer_kind in (TRAJECTORY, POINT)
    obs, pred = corpus.obs[kind], corpus.pred[kind]
    score.records = int(ids.size)
    h_of = (lambda i: homographies[scenes[i]]) if pixel else (lambda i: None)  # type: ignore[index]

    def parse(text: object):
        try:
            return parse_answer(kind, text, frames=pred.shape[1], tasks=tasks)  # type: ignore[arg-type]
        except AnswerError as exc:
            score.parse_failures += 1
            score.problems[_problem_key(exc)] += 1
            return None

    parsed: list[list[object]] = []
    for i, rid in enumerate(ids.tolist()):
        samples = given.get(rid)
        if samples is None:
            score.missing += 1
            parsed.append([])
            continue
        score.predicted += 1
        score.samples += len(samples)
        parsed.append([parse(s) for s in samples])  # None where a sample failed

    if geometric:
        _score_geometric(tasks[kind].answer_kind == TRAJECTORY, score, parsed, obs, pred, pixel, h_of, on_failure, exact_truth)
        if "k" in score.metrics:  # samples offered per record, parsed or not
            score.metrics["k"] = max([len(given[r]) for r in ids.tolist() if r in given] + [1])
    else:
        truth = []
        for text in corpus.answer[kind]:
            truth.append(parse_answer(kind, text, tasks=tasks))
        # one answer per record: the first sample (a failed or missing one is wrong)
        correct = [bool(p) and p[0] is not None and p[0] == t for p, t in zip(parsed, truth)]
        answered = [bool(p) and p[0] is not None for p in parsed]
        score.metrics = {
            "accuracy": float(np.mean(correct)) if correct else float("nan"),
            "accuracy_answered": float(np.sum(correct) / max(1, np.sum(answered))),
            "scored": int(len(correct)),
        }


def _records_to_metres(points: np.ndarray, homographies: np.ndarray) -> np.ndarray:
    """Quarter-scale pixels ``(N, ..., 2)`` → metres with one image→world homography per record ``(N, 3, 3)``."""
    scaled = homographies @ np.diag([1.0, 1.0, IMAGE_SCALE])
    flat = points.reshape(points.shape[0], -1, 2)
    ones = np.ones(flat.shape[:2] + (1,))
    mapped = np.einsum("nij,npj->npi", scaled, np.concatenate([flat, ones], axis=-1))
    return (mapped[..., :2] / mapped[..., 2:3]).reshape(points.shape)


def _score_geometric(trajectory: bool, score, parsed, obs, pred, pixel, h_of, on_failure, exact_truth=None) -> None:
    """ADE/FDE of trajectory answers, or the endpoint error of point answers (``trajectory=False``)."""
    n, t_pred = pred.shape[0], pred.shape[1]
    keep = np.ones(n, dtype=bool)
    k_max = max([len(p) for p in parsed] + [1])
    if trajectory:
        samples = np.zeros((n, k_max, t_pred, 2))
    else:
        samples = np.zeros((n, k_max, 1, 2))
    valid = np.zeros((n, k_max), dtype=bool)
    for i, values in enumerate(parsed):
        if on_failure == "stop":
            # the paper: a failed (or here: missing) answer means "the pedestrian stops", and that
            # stop is one of the record's samples
            stop = np.repeat(obs[i, -1:], samples.shape[2], axis=0)
            values = [stop if v is None else v for v in values] or [stop]
        else:
            values = [v for v in values if v is not None]
        if not values:
            keep[i] = False
            continue
        samples[i, : len(values)] = np.stack([np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in values])
        valid[i, : len(values)] = True
    truth = pred if trajectory else pred[:, -1:, :]
    if pixel:
        hs = np.stack([h_of(i) for i in range(n)]) if n else np.zeros((0, 3, 3))
        samples = _records_to_metres(samples, hs)
        truth = _records_to_metres(truth, hs)
    if exact_truth is not None:
        truth = exact_truth if trajectory else exact_truth[:, -1:, :]
    samples, valid, truth = samples[keep], valid[keep], truth[keep]
    if truth.shape[0] == 0:
        score.metrics = {"scored": 0}
        return
    m = best_of_k(samples, truth, valid) if k_max > 1 else ade_fde(samples[:, 0], truth)
    if trajectory:
        score.metrics = {"ade": m.ade, "fde": m.fde, "scored": m.count, "k": int(k_max)}
    else:
        score.metrics = {"endpoint_error": m.fde, "scored": m.count, "k": int(k_max)}
