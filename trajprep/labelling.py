"""The ``label`` stage: label a split's phases, write windows + labels as parquet next to the store, summarise them.

The labelers (``labels/``) work on arrays; this stage loads the windows (the same phase loader as the
export, so the labels here are the ones the corpus answers from) and writes one column per label of
the task registry (:mod:`trajprep.tasks`).

``STORE/labels/<split>/<profile>/<fold>-<phase>.parquet``: one row per target-window.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from labels import Labels, LabelThresholds, compute_labels, get_profile
from trajprep.outputs import OutputDir
from trajprep.integrity import file_record, parquet_appender
from trajprep.store import TrackStore, open_store_output, record_file
from trajprep.tasks import NEIGHBOUR, TASKS, TaskRegistry
from trajprep.splits import get_split
from trajprep.windows import SEGMENT_ROWS, PromptSets, WindowSegment, Windows, phase_prompts, phase_segments, phase_windows

LABELS_DIR = "labels"


def value_names(tasks: TaskRegistry = TASKS) -> dict[str, tuple[str, ...]]:
    """label -> names of its values in a summary, in code order (neighbour labels: 0 vs any of 1..4)."""
    out: dict[str, tuple[str, ...]] = {}
    for t in tasks.coded:
        out.setdefault(t.label, t.summary_names)  # type: ignore[arg-type]
    return out


def _summarised_as_any(tasks: TaskRegistry) -> set[str]:
    return {t.label for t in tasks.coded if t.answer_kind == NEIGHBOUR}  # type: ignore[misc]


def label_path(store_root: Path, split: str, profile: str, fold: str, phase: str) -> Path:
    return Path(store_root) / LABELS_DIR / split / profile / f"{fold}-{phase}.parquet"


def label_phase(
    store: TrackStore, split: str, fold: str, phase: str, profile: str | LabelThresholds, tasks: TaskRegistry = TASKS
) -> tuple[Windows, PromptSets, Labels]:
    """The windows, prompt sets and labels of one phase, as the export computes them."""
    windows = phase_windows(store, split, fold, phase)
    prompts = phase_prompts(windows, train=phase == "train")
    return windows, prompts, compute_labels(windows, prompts, profile, tasks.labelers)


def label_segments(
    store: TrackStore, split: str, fold: str, phase: str, profile: str | LabelThresholds, tasks: TaskRegistry = TASKS,
    *, max_rows: int = SEGMENT_ROWS,
) -> Iterator[tuple[WindowSegment, Labels]]:
    """The phase's windows, prompt sets and labels in segments (:func:`trajprep.windows.phase_segments`):
    what :func:`label_phase` gives, a bounded piece at a time (one piece when the phase fits)."""
    th = get_profile(profile)
    parts = get_split(split, store=store).parts(store, fold, phase)
    for segment in phase_segments(store, parts, train=phase == "train", columns=("frame", "agent_id", "x", "y"), max_rows=max_rows):
        yield segment, compute_labels(segment.windows, segment.prompts, th, tasks.labelers)


def label_table(windows: Windows, prompts: PromptSets, labels: Labels, first_window: int = 0) -> pl.DataFrame:
    """One row per target-window: where it is, its trajectory, its prompt set (agent ids) and labels
    (``first_window``: the phase's index of the first window, for a segment of it)."""
    P = windows.num_peds
    T = windows.traj.shape[1]
    win = windows.window_index
    members = np.where(prompts.members >= 0, windows.agent_id[prompts.members.clip(min=0)], -1)
    return pl.DataFrame(
        [
            pl.Series("scene", windows.scene[win].astype(str), dtype=pl.String),
            pl.Series("frame", windows.frame[win], dtype=pl.Int64),
            pl.Series("window", win + first_window, dtype=pl.Int64),
            pl.Series("ped_index", windows.ped_index, dtype=pl.Int64),
            pl.Series("n_ped", windows.n_ped[win], dtype=pl.Int64),
            pl.Series("agent_id", windows.agent_id, dtype=pl.Int64),
            pl.Series("non_linear", windows.non_linear, dtype=pl.Boolean),
            pl.Series("members", members, dtype=pl.Array(pl.Int64, members.shape[1])),
            pl.Series("prompt_size", prompts.size, dtype=pl.Int64),
            pl.Series("traj", windows.traj.reshape(P, T, 2), dtype=pl.Array(pl.Float32, (T, 2))),
            pl.Series("destination_x", labels.destination[:, 0], dtype=pl.Float32),
            pl.Series("destination_y", labels.destination[:, 1], dtype=pl.Float32),
        ]
        + [pl.Series(name, labels[name], dtype=pl.Int8) for name in labels.names]
    ).with_columns(
        # prompt members as a list of agent ids, target first (the padding dropped)
        pl.col("members").arr.to_list().list.head(pl.col("prompt_size"))
    ).drop("prompt_size")


def write_label_table(table: pl.DataFrame, store_out: OutputDir, path: Path) -> None:
    """Write into the store atomically and durably (a reader sees the old file or the whole new one),
    with page checksums, and record it in the store's manifest (size, sha256)."""
    write_label_tables(iter([table]), store_out, path)


def write_label_tables(tables: Iterator[pl.DataFrame], store_out: OutputDir, path: Path) -> None:
    """:func:`write_label_table` of the tables one after another (a phase's segments): one file, in
    bounded memory; a single table gives the same bytes as :func:`write_label_table`."""
    rel = path.relative_to(store_out.root).as_posix()
    with store_out.atomic(rel) as tmp:
        with parquet_appender(tmp) as append:
            for table in tables:
                append(table)
        record = file_record(tmp)
    record_file(store_out, rel, record)


def label_value_counts(labels: Labels, tasks: TaskRegistry = TASKS) -> dict[str, np.ndarray]:
    """Targets per label value (neighbour labels: none vs any neighbour), in value order."""
    out: dict[str, np.ndarray] = {}
    as_any = _summarised_as_any(tasks)
    for name, values in value_names(tasks).items():
        codes = labels[name].astype(np.int64)
        if name in as_any:
            codes = (codes > 0).astype(np.int64)
        out[name] = np.bincount(codes, minlength=len(values))
    return out


def counts_distribution(counts: dict[str, np.ndarray], targets: int, tasks: TaskRegistry = TASKS) -> dict[str, dict[str, float]]:
    """:func:`label_value_counts` (summed over segments) as percentages of ``targets``."""
    n = max(targets, 1)
    return {name: {v: 100.0 * float(c) / n for v, c in zip(values, counts[name])} for name, values in value_names(tasks).items()}


def label_distribution(labels: Labels, tasks: TaskRegistry = TASKS) -> dict[str, dict[str, float]]:
    """Percentage of targets per label value (neighbour labels: none vs any neighbour)."""
    return counts_distribution(label_value_counts(labels, tasks), labels.num_targets, tasks)


def format_distribution(dist: dict[str, dict[str, float]]) -> list[str]:
    return [f"  {name:<10}" + "  ".join(f"{v} {p:.1f}" for v, p in values.items()) for name, values in dist.items()]


@dataclass(frozen=True)
class PhaseLabels:
    """What labelling one phase wrote: its file, its target count and the label distribution."""

    fold: str
    phase: str
    path: Path
    targets: int
    distribution: dict[str, dict[str, float]]


def run_label(
    store: TrackStore, split: str, folds: list[str], phases: list[str], profile: str | LabelThresholds, tasks: TaskRegistry = TASKS,
    *, max_rows: int = SEGMENT_ROWS,
) -> list[PhaseLabels]:
    """Label every (fold, phase) and write its table, a segment at a time (bounded memory: a phase
    larger than ``max_rows`` track rows is never whole in memory); in order."""
    th = get_profile(profile)
    done = []
    with open_store_output(store.root) as store_out:
        for fold in folds:
            for phase in phases:
                counts: dict[str, np.ndarray] = {}
                targets = [0]

                def tables() -> Iterator[pl.DataFrame]:
                    for segment, labels in label_segments(store, split, fold, phase, th, tasks, max_rows=max_rows):
                        for name, c in label_value_counts(labels, tasks).items():
                            counts[name] = counts[name] + c if name in counts else c
                        targets[0] += labels.num_targets
                        yield label_table(segment.windows, segment.prompts, labels, segment.first_window)

                path = label_path(store.root, split, th.name, fold, phase)
                write_label_tables(tables(), store_out, path)
                done.append(PhaseLabels(fold, phase, path, targets[0], counts_distribution(counts, targets[0], tasks)))
    return done
