"""What every reader takes and returns.

Each module in :mod:`trajprep.readers` handles one source format and exposes the same three names:

- ``NAME``: the dataset name used on the command line;
- ``inputs(data_root: Path, options: IngestOptions) -> list[Path]``: every file ``read`` will open
  (hashed into the manifest; an unchanged set makes a re-run a no-op);
- ``read(data_root: Path, options: IngestOptions) -> SourceTables``.
"""

from __future__ import annotations

import json
import math
import struct
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from trajprep.errors import InputFormatError, TrajprepError
from trajprep.geometry import apply_homography
from trajprep.readers.text import MAX_ABS_COORDINATE, check_readable, parse_numeric_table
from trajprep.schema import SCENE_SCHEMA, TRACK_SCHEMA, conform

SAMPLE_HZ = 2.5

# Scene images are checked against this many pixels (width * height, from the header) before anything
# decodes them: the real ones are at most 2.2 megapixels. It is below Pillow's own decompression-bomb
# limit (2 * Image.MAX_IMAGE_PIXELS = 179 MP), so trajprep's check, with its message, comes first.
MAX_IMAGE_PIXELS = 150_000_000

# float32 (the corpus stages' type) overflows at 3.4e38; products of coordinates must stay finite.
_LARGEST_COORDINATE_BOUND = 1e30


@dataclass(frozen=True)
class IngestOptions:
    """Options that change what ``ingest`` produces (recorded in the store manifest)."""

    gcs_max_frame: int | None = 100_000   # GCS: the labelled range of the official release
    gcs_frame_step: int = 10              # GCS: 25 fps video, one sample every 10 frames = 2.5 Hz
    ucy_frame_step: int = 10              # UCY .vsp: 25 fps, every 10 frames
    sdd_frame_step: int = 12              # SDD: 30 fps, every 12 frames
    # |x|, |y| in metres or pixels, as read and after every homography: beyond is an input error
    max_abs_coordinate: float = MAX_ABS_COORDINATE
    max_image_pixels: int = MAX_IMAGE_PIXELS  # width * height of a scene image, read from its header

    def __post_init__(self) -> None:
        bound = self.max_abs_coordinate
        if not (isinstance(bound, (int, float)) and not isinstance(bound, bool) and math.isfinite(bound) and 0 < bound <= _LARGEST_COORDINATE_BOUND):
            raise TrajprepError(f"IngestOptions.max_abs_coordinate must be a number in (0, {_LARGEST_COORDINATE_BOUND:g}], not {bound!r}")
        if not (isinstance(self.max_image_pixels, int) and not isinstance(self.max_image_pixels, bool) and self.max_image_pixels > 0):
            raise TrajprepError(f"IngestOptions.max_image_pixels must be a positive integer, not {self.max_image_pixels!r}")

    def to_dict(self, fields: tuple[str, ...] | None = None) -> dict[str, object]:
        """The options (only ``fields``, a reader's ``OPTIONS``, when given), as recorded in the manifest."""
        if fields is None:
            return dict(self.__dict__)
        return {name: getattr(self, name) for name in fields}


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
    check_readable(path, "homography")
    values, lines = parse_numeric_table(path, 3)
    if values.shape != (3, 3):
        raise InputFormatError(path, None, values.shape, "homography must have 3 rows of 3 numbers")
    if abs(np.linalg.det(values)) < 1e-15:
        raise InputFormatError(path, None, values.tolist(), "homography is singular")
    return values


def image_size(path: Path, max_pixels: int = MAX_IMAGE_PIXELS) -> tuple[int, int]:
    """(width, height) of an image, reading only its header; refused beyond ``max_pixels`` pixels."""
    from PIL import Image, UnidentifiedImageError

    check_readable(path, "scene image")
    try:
        with warnings.catch_warnings():
            # Pillow warns above 89 MP; trajprep checks the size itself below (nothing is decoded here).
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as image:
                width, height = image.size
    except Image.DecompressionBombError as exc:
        raise InputFormatError(path, None, path.name, f"image too large to open ({exc})") from exc
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, struct.error) as exc:
        # Pillow's header parsers raise any of these on a truncated or malformed header.
        raise InputFormatError(path, None, path.name, f"unreadable image ({exc})") from exc
    if width <= 0 or height <= 0:
        raise InputFormatError(path, None, f"{width}x{height}", "image with no pixels")
    if width * height > max_pixels:
        raise InputFormatError(
            path, None, f"{width}x{height}", f"image of {width * height:,} pixels exceeds the limit of {max_pixels:,} (IngestOptions.max_image_pixels)"
        )
    return width, height


def check_points(
    path: Path, lines: np.ndarray, points: np.ndarray, max_abs: float, what: str, source: np.ndarray | None = None
) -> None:
    """Raise naming the line of the first (N, 2) point that is not finite or beyond ``max_abs``.

    ``what`` says how the points were made (e.g. "pixels through inv(H)"); ``source`` are the points
    they were made from, named in the error.
    """
    ok = ((points <= max_abs) & (points >= -max_abs)).all(axis=1)  # False for NaN and infinities too
    if ok.all():
        return
    i = int(np.flatnonzero(~ok)[0])
    x, y = points[i]
    value = f"({x:.10g}, {y:.10g})" if source is None else f"({source[i, 0]:.10g}, {source[i, 1]:.10g}) -> ({x:.10g}, {y:.10g})"
    problem = "non-finite" if not np.isfinite(points[i]).all() else f"beyond ±{max_abs:g} (IngestOptions.max_abs_coordinate)"
    raise InputFormatError(path, int(lines[i]), value, f"{what}: {problem}")


def map_points(h: np.ndarray, points: np.ndarray, *, path: Path, lines: np.ndarray, max_abs: float, what: str) -> np.ndarray:
    """``points`` (N, 2) through the homography ``h``, refusing a point it maps to infinity, NaN (the
    line at infinity of a projective map) or beyond ``max_abs``; errors name ``path`` and the point's line."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[0] == 0:
        return np.zeros((0, 2))
    with np.errstate(all="ignore"):  # a zero third coordinate is reported below, not warned about
        mapped = apply_homography(h, points)
    check_points(path, lines, mapped, max_abs, what, source=points)
    return mapped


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
    """``files`` sorted, raising :class:`MissingInputError` for the first one that does not exist and
    :class:`~trajprep.errors.UnreadableInputError` for one that cannot be read (a directory, no
    permission), so ``ingest`` fails with a typed error before hashing."""
    ordered = sorted(set(files))
    for path in ordered:
        check_readable(path, what)
    return ordered
