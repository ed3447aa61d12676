"""The zero-shot baseline table of a split: every fold's test windows, every baseline, ADE/FDE.

The paper's script (``zero-shot/algorithmic_model_benchmark.py``) loads each fold's test folder with
its own copy of the Social-GAN loader: ``min_ped=1`` tested as ``num_peds_considered > min_ped``, i.e.
windows with at least 2 complete pedestrians (``WindowOptions()``'s default), positions rounded to 4
decimals. Its ADE/FDE are means over all target pedestrians of the fold.

>>> table = BaselineTable("toy", "m", ("a",), ("stop",), {("stop", "a"): Metrics(1.0, 2.0, 3)})
>>> print(table.format())
method  a
------  ---------
Stop    1.00/2.00
<BLANKLINE>
ADE/FDE in m; targets: a 3
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from trajprep.errors import SplitError, StoreError
from trajprep.eval.baselines import BASELINE_TITLES, BASELINES
from trajprep.eval.metrics import Metrics, pooled_metrics, target_errors
from trajprep.splits import get_split
from trajprep.store import TrackStore
from trajprep.windows import SEGMENT_ROWS, WindowOptions, Windows, WindowSegment, concat_windows, phase_segments

PAPER_METHODS: tuple[str, ...] = ("stop", "linear", "kalman")
UNIT_NAMES = {"m": "m", "px": "px"}
SCORE_BLOCK = 1 << 16  # targets scored at once (every baseline treats each target on its own)


def benchmark_windows(
    store: TrackStore, split: str, fold: str, phase: str, options: WindowOptions = WindowOptions()
) -> tuple[Windows, str]:
    """The windows of a split's fold and phase in the benchmark's own units, and those units.

    Metres where the scenes' benchmark coordinates are metres (ETH/UCY, GCS), image pixels where they
    are pixels (SDD TrajNet: ADE/FDE are reported in pixels there).
    """
    segments, unit = benchmark_segments(store, split, fold, phase, options)
    return concat_windows([s.windows for s in segments]), unit  # (benchmark_segments refuses none)


def benchmark_segments(
    store: TrackStore, split: str, fold: str, phase: str, options: WindowOptions = WindowOptions(), *, max_rows: int = SEGMENT_ROWS
) -> tuple[Iterator[WindowSegment], str]:
    """:func:`benchmark_windows` a bounded segment at a time (:func:`trajprep.windows.phase_segments`),
    and the units; a phase without a complete window is a SplitError once its segments are read."""
    spec = get_split(split, store=store)
    parts = spec.parts(store, fold, phase)
    if not parts:
        raise SplitError(f"split {split!r} fold {fold!r} phase {phase!r} has no scene files in {store.root}")
    units = {store.scene(p.dataset, p.scene, p.subset).units for p in parts}
    if len(units) != 1:
        raise StoreError(f"split {split!r} fold {fold!r} mixes units {sorted(units)}")
    unit = units.pop()
    if unit not in UNIT_NAMES:
        raise StoreError(f"split {split!r} fold {fold!r}: unknown units {unit!r} (expected m or px)")
    pixels = unit == "px"
    segments = phase_segments(store, parts, options, train=False, pixels=pixels, max_rows=max_rows, with_prompts=False,
                              columns=("frame", "agent_id", "px", "py") if pixels else ("frame", "agent_id", "x", "y"))
    return _with_windows(segments, f"split {split!r} fold {fold!r} phase {phase!r}: no complete 20-step window"), unit


def _with_windows(segments: Iterator[WindowSegment], problem: str) -> Iterator[WindowSegment]:
    """The segments that hold targets; none at all is ``problem`` (a SplitError, after the last one)."""
    any_targets = False
    for segment in segments:
        if segment.windows.num_peds:
            any_targets = True
            yield segment
    if not any_targets:
        raise SplitError(problem)


@dataclass(frozen=True)
class BaselineTable:
    """ADE/FDE of each (method, fold); the average column is the mean of the folds' figures."""

    split: str
    units: str
    folds: tuple[str, ...]
    methods: tuple[str, ...]
    metrics: dict[tuple[str, str], Metrics]
    min_peds: int = WindowOptions.min_peds

    def average(self, method: str) -> tuple[float, float]:
        cells = [self.metrics[(method, f)] for f in self.folds]
        return float(np.mean([c.ade for c in cells])), float(np.mean([c.fde for c in cells]))

    def to_dict(self) -> dict[str, object]:
        return {
            "split": self.split,
            "units": self.units,
            "min_peds": self.min_peds,
            "folds": list(self.folds),
            "targets": {f: self.metrics[(self.methods[0], f)].count for f in self.folds},
            "methods": {
                m: {
                    **{f: {"ade": self.metrics[(m, f)].ade, "fde": self.metrics[(m, f)].fde} for f in self.folds},
                    "average": dict(zip(("ade", "fde"), self.average(m))),
                }
                for m in self.methods
            },
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def format(self, markdown: bool = False) -> str:
        show_avg = len(self.folds) > 1  # one fold: its figures are the average
        header = ["method", *self.folds] + (["AVG"] if show_avg else [])
        rows = []
        for m in self.methods:
            cells = [f"{self.metrics[(m, f)].ade:.2f}/{self.metrics[(m, f)].fde:.2f}" for f in self.folds]
            if show_avg:
                a, b = self.average(m)
                cells.append(f"{a:.2f}/{b:.2f}")
            rows.append([BASELINE_TITLES.get(m, m), *cells])
        note = f"ADE/FDE in {self.units}; targets: " + ", ".join(
            f"{f} {self.metrics[(self.methods[0], f)].count}" for f in self.folds
        )
        return _table(header, rows, markdown) + "\n" + note

    def cell(self, method: str, fold: str) -> tuple[float, float]:
        m = self.metrics[(method, fold)]
        return m.ade, m.fde


def _table(header: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
    return "\n".join([ln.rstrip() for ln in lines] + [fmt.format(*r).rstrip() for r in rows]) + "\n"


def baseline_table(
    store: TrackStore,
    split: str,
    *,
    folds: tuple[str, ...] | None = None,
    methods: tuple[str, ...] = PAPER_METHODS,
    phase: str = "test",
    options: WindowOptions = WindowOptions(),
    max_rows: int = SEGMENT_ROWS,
) -> BaselineTable:
    """Score ``methods`` on the ``phase`` windows of every fold of ``split`` (default: all folds), a
    segment of at most ~``max_rows`` track rows at a time."""
    spec = get_split(split, store=store)
    folds = tuple(folds or spec.folds)
    unknown = [m for m in methods if m not in BASELINES]
    if unknown:
        raise SplitError(f"unknown baseline(s) {', '.join(unknown)}; choose from {', '.join(BASELINES)}")
    bad = [f for f in folds if f not in spec.folds]
    if bad:
        raise SplitError(f"split {split!r} has no fold(s) {', '.join(bad)}; folds: {', '.join(spec.folds)}")
    metrics: dict[tuple[str, str], Metrics] = {}
    units: set[str] = set()
    for fold in folds:
        segments, unit = benchmark_segments(store, split, fold, phase, options, max_rows=max_rows)
        units.add(unit)
        # per target ADE and FDE, segment by segment; pooled once at the end, so a phase in segments
        # scores exactly what it scores whole (the mean of the same per-target values)
        errors: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {method: [] for method in methods}
        for segment in segments:
            windows = segment.windows
            # a block of targets at a time: a baseline's float64 copies and forecasts cost ~1 kB a target
            for start in range(0, windows.num_peds, SCORE_BLOCK):
                traj = windows.traj[start : start + SCORE_BLOCK]
                obs = traj[:, : windows.obs_len].astype(np.float64)
                gt = traj[:, windows.obs_len :].astype(np.float64)
                for method in methods:
                    errors[method].append(target_errors(BASELINES[method](obs, windows.pred_len), gt))
        for method in methods:
            metrics[(method, fold)] = pooled_metrics(*(np.concatenate(e) for e in zip(*errors[method])))
    return BaselineTable(split, "/".join(sorted(units)), folds, tuple(methods), metrics, options.min_peds)
