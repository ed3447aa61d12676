"""What every reader takes and returns.

Each module in :mod:`trajprep.readers` handles one source format and exposes the same three names:

- ``NAME``: the dataset name used on the command line;
- ``inputs(data_root: Path, options: IngestOptions) -> list[Path]``: every file ``read`` will open
  (hashed into the manifest; an unchanged set makes a re-run a no-op);
- ``read(data_root: Path, options: IngestOptions) -> SourceTables``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from trajprep.errors import InputFormatError, MissingInputError
from trajprep.schema import SCENE_SCHEMA, TRACK_SCHEMA, conform

SAMPLE_HZ = 2.5


@dataclass(frozen=True)
class IngestOptions:
    """Options that change what ``ingest`` produces (recorded in the store manifest)."""

    gcs_max_frame: int | None = 100_000   # GCS: the labelled range of the official release
    gcs_frame_step: int = 10              # GCS: 25 fps video, one sample every 10 frames = 2.5 Hz
    ucy_frame_step: int = 10              # UCY .vsp: 25 fps, every 10 frames
    sdd_frame_step: int = 12              # SDD: 30 fps, every 12 frames

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


@dataclass
class SourceTables:
    """The tracks and scenes one reader produced (columns conformed to the store schema)."""

    tracks: pl.DataFrame
    scenes: pl.DataFrame

    def __post_init__(self) -> None:
        self.tracks = conform(self.tracks, TRACK_SCHEMA)
        self.scenes = conform(self.scenes, SCENE_SCHEMA)


def load_homography_txt(path: Path) -> np.ndarray:
    """A 3x3 matrix written as three lines of three numbers."""
    from trajprep.readers.text import parse_numeric_table

    if not path.is_file():
        raise MissingInputError(path, "homography")
    values, lines = parse_numeric_table(path, 3)
    if values.shape != (3, 3):
        raise InputFormatError(path, None, values.shape, "homography must have 3 rows of 3 numbers")
    if abs(np.linalg.det(values)) < 1e-15:
        raise InputFormatError(path, None, values.tolist(), "homography is singular")
    return values


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image, reading only its header."""
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise MissingInputError(path, "scene image")
    try:
        with Image.open(path) as image:
            return image.size
    except (UnidentifiedImageError, OSError) as exc:
        raise InputFormatError(path, None, path.name, f"unreadable image ({exc})") from exc


def scene_row(
    *,
    dataset: str,
    scene: str,
    subset: str,
    source_file: str,
    native_fps: float,
    frame_step: int,
    units: str,
    homography: np.ndarray | None,
    image_path: str | None,
    image_group: str | None,
    image_wh: tuple[int, int] | None,
    rows: int,
    agents: int,
    metadata: dict[str, object] | None = None,
) -> dict[str, object]:
    return {
        "dataset": dataset,
        "scene": scene,
        "subset": subset,
        "source_file": source_file,
        "native_fps": float(native_fps),
        "frame_step": int(frame_step),
        "units": units,
        "homography": None if homography is None else [float(v) for v in np.asarray(homography).ravel()],
        "image_path": image_path,
        "image_group": image_group,
        "image_width": None if image_wh is None else int(image_wh[0]),
        "image_height": None if image_wh is None else int(image_wh[1]),
        "metadata": json.dumps(metadata or {}, sort_keys=True),
        "rows": int(rows),
        "agents": int(agents),
    }


def track_table(
    *,
    dataset: str,
    scene: str,
    subset: str,
    frames: np.ndarray,
    fps: float,
    agents: np.ndarray,
    metres: np.ndarray | None,
    pixels: np.ndarray | None,
    lines: np.ndarray,
    agent_class: str | np.ndarray = "pedestrian",
    generated: bool | np.ndarray = False,
) -> pl.DataFrame:
    """Track rows of one scene file in the store schema; ``metres``/``pixels`` are (N, 2) or None (unknown)."""
    n = len(frames)
    unknown = np.full((n, 2), np.nan)
    metres = unknown if metres is None else np.asarray(metres, dtype=np.float64)
    pixels = unknown if pixels is None else np.asarray(pixels, dtype=np.float64)
    table = pl.DataFrame(
        {
            "dataset": dataset,
            "scene": scene,
            "subset": subset,
            "frame": np.asarray(frames, dtype=np.int64),
            "time_s": np.asarray(frames, dtype=np.float64) / fps,
            "agent_id": np.asarray(agents, dtype=np.int64),
            "agent_class": agent_class,
            "x": metres[:, 0],
            "y": metres[:, 1],
            "px": pixels[:, 0],
            "py": pixels[:, 1],
            "generated": generated,
            "source_line": np.asarray(lines, dtype=np.int64),
        }
    )
    # Unknown coordinates are nulls in the store, never NaN.
    return table.with_columns(pl.col("x", "y", "px", "py").fill_nan(None))


def scenes_frame(rows: list[dict[str, object]]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=SCENE_SCHEMA)


def existing_inputs(files: Iterable[Path], what: str = "input file") -> list[Path]:
    """``files`` sorted, raising :class:`MissingInputError` for the first one that does not exist
    (so ``ingest`` fails with a typed error before hashing)."""
    ordered = sorted(set(files))
    for path in ordered:
        if not path.is_file():
            raise MissingInputError(path, what)
    return ordered
