"""Named splits: which (dataset, scene, subset[, frame range]) parts make each fold's phases.

>>> from trajprep.splits import leave_one_out_parts
>>> [p.scene for p in leave_one_out_parts("univ", "test")]
['students001', 'students003']
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import polars as pl

from trajprep.errors import SplitError
from trajprep.store import TrackStore

ETH_UCY_SCENES: tuple[str, ...] = (
    "biwi_eth",
    "biwi_hotel",
    "crowds_zara01",
    "crowds_zara02",
    "crowds_zara03",
    "students001",
    "students003",
    "uni_examples",
)

# Fold -> test scenes (the benchmark's leave-one-out convention).
LEAVE_ONE_OUT_TEST: dict[str, tuple[str, ...]] = {
    "eth": ("biwi_eth",),
    "hotel": ("biwi_hotel",),
    "univ": ("students001", "students003"),
    "zara1": ("crowds_zara01",),
    "zara2": ("crowds_zara02",),
}


@dataclass(frozen=True)
class SplitPart:
    """Rows of one stored scene file, optionally restricted to ``frame_min <= frame < frame_max``."""

    dataset: str
    scene: str
    subset: str
    frame_min: int | None = None
    frame_max: int | None = None

    def select(self, tracks: pl.DataFrame) -> pl.DataFrame:
        if self.frame_min is not None:
            tracks = tracks.filter(pl.col("frame") >= self.frame_min)
        if self.frame_max is not None:
            tracks = tracks.filter(pl.col("frame") < self.frame_max)
        return tracks


def leave_one_out_parts(fold: str, phase: str) -> list[SplitPart]:
    """ETH/UCY: test on the fold's scenes (whole files), train/val on the cuts of every other scene.

    Parts come in sorted file-name order, as the paper's loader lists a split folder.
    """
    if fold not in LEAVE_ONE_OUT_TEST:
        raise SplitError(f"leave-one-out has no fold {fold!r}; folds: {', '.join(LEAVE_ONE_OUT_TEST)}")
    test = LEAVE_ONE_OUT_TEST[fold]
    if phase == "test":
        return [SplitPart("eth-ucy", s, "all") for s in test]
    if phase in ("train", "val"):
        return [SplitPart("eth-ucy", s, phase) for s in ETH_UCY_SCENES if s not in test]
    raise SplitError(f"leave-one-out has no phase {phase!r}; phases: train, val, test")


def trajnet_parts(store: TrackStore, fold: str, phase: str) -> list[SplitPart]:
    """SDD TrajNet/Y-Net: the files of ``sdd-trajnet/train`` and ``sdd-trajnet/test`` (one fold, ``sdd``)."""
    if fold != "sdd":
        raise SplitError(f"trajnet has one fold, 'sdd' (got {fold!r})")
    if phase not in ("train", "test"):
        raise SplitError(f"trajnet has phases train and test (got {phase!r})")
    scenes = store.scenes_table().filter((pl.col("dataset") == "sdd-trajnet") & (pl.col("subset") == phase))
    return [SplitPart("sdd-trajnet", s, phase) for s in sorted(scenes["scene"].to_list())]


GCS_RATIOS = (0.6, 0.2, 0.2)


def gcs_time_boundaries(first_frame: int, last_frame: int, ratios: tuple[float, float, float] = GCS_RATIOS) -> list[int]:
    """Frame boundaries [b0, b1, b2, b3] so that phase i covers ``b_i <= frame < b_(i+1)``.

    Cut by time (not by pedestrian) so that no moment of the crowd is in two phases; a track that
    crosses a boundary is cut there. Boundaries are rounded down to the 10-frame sampling grid.
    """
    if abs(sum(ratios) - 1.0) > 1e-9 or min(ratios) < 0:
        raise SplitError(f"GCS split ratios must be non-negative and sum to 1 (got {ratios})")
    span = last_frame + 1 - first_frame
    b1 = first_frame + int(span * ratios[0]) // 10 * 10
    b2 = first_frame + int(span * (ratios[0] + ratios[1])) // 10 * 10
    return [first_frame, b1, b2, last_frame + 1]


def gcs_parts(store: TrackStore, fold: str, phase: str, ratios: tuple[float, float, float] = GCS_RATIOS) -> list[SplitPart]:
    if fold != "gcs":
        raise SplitError(f"gcs-time has one fold, 'gcs' (got {fold!r})")
    phases = ("train", "val", "test")
    if phase not in phases:
        raise SplitError(f"gcs-time has phases train, val, test (got {phase!r})")
    frames = store.scan("gcs").select(pl.col("frame").min().alias("lo"), pl.col("frame").max().alias("hi")).collect()
    bounds = gcs_time_boundaries(int(frames["lo"][0]), int(frames["hi"][0]), ratios)
    i = phases.index(phase)
    scenes = store.scenes_table().filter(pl.col("dataset") == "gcs")
    return [SplitPart("gcs", s, sub, bounds[i], bounds[i + 1]) for s, sub in zip(scenes["scene"], scenes["subset"])]


@dataclass(frozen=True)
class SplitSpec:
    name: str
    folds: tuple[str, ...]
    phases: tuple[str, ...]
    parts: Callable[[TrackStore, str, str], list[SplitPart]]
    description: str


SPLITS: dict[str, SplitSpec] = {
    "leave-one-out": SplitSpec(
        "leave-one-out",
        tuple(LEAVE_ONE_OUT_TEST),
        ("train", "val", "test"),
        lambda store, fold, phase: leave_one_out_parts(fold, phase),
        "ETH/UCY benchmark: test on one scene group, train/val on the cuts of all others",
    ),
    "trajnet": SplitSpec(
        "trajnet", ("sdd",), ("train", "test"), trajnet_parts, "SDD TrajNet/Y-Net split (30 train / 17 test scenes)"
    ),
    "gcs-time": SplitSpec(
        "gcs-time", ("gcs",), ("train", "val", "test"), gcs_parts, "GCS 6:2:2 by time (frames cut at two instants)"
    ),
}


def get_split(name: str) -> SplitSpec:
    if name not in SPLITS:
        raise SplitError(f"unknown split {name!r}; choose from {', '.join(SPLITS)}")
    return SPLITS[name]


def split_tracks(store: TrackStore, part: SplitPart, columns: Sequence[str] | None = None) -> pl.DataFrame:
    """The tracks of one split part, sorted by (agent, frame); ``columns``: only these (and ``frame``)."""
    if columns is not None and "frame" not in columns:
        columns = ("frame", *columns)
    return part.select(store.tracks(part.dataset, part.scene, part.subset, columns))
