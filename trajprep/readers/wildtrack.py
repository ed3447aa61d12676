"""Wildtrack (Chavdarova et al., CVPR 2018), as OpenTraj redistributes it: ``opentraj/Wild-Track/``.

``annotations_positions/NNNNNNNN.json``: one file per annotated instant, a JSON list of
``{"personID": int, "positionID": int, "views": [...]}``. The paper: "7 series of 400 annotated
frames ... at a rate of 2 frames per second"; the 400 names step 5 (0, 5, ..., 1995), so a name
counts tenths of a second (the store's frame clock: ``native_fps`` 10, frame = the file's number).

Position: ``positionID`` indexes a 480 x 1440 ground grid "X-first, with a 2.5 cm spacing", origin
(-3.0 m, -9.0 m) (the dataset's README; the calibration's world unit is the centimetre): column
``positionID % 480``, row ``positionID // 480``, ``x = -3 + 0.025 col``, ``y = -9 + 0.025 row``
metres. The row is the integer quotient: the README's ``ID/480`` (OpenTraj's loader divides as
floats) adds ``col/480`` of a cell to y, a shear of up to 2.5 cm that no grid has
(docs/datasets-wildtrack-pets.md). The per-camera boxes (``views``) are not read.

2.5 Hz: 0.4 s is no whole number of 0.5 s annotation steps, so each track is resampled linearly on
the multiples of 4 frame units (0.4 s) inside its annotated span, never extrapolated and never
across a missing annotation: a step longer than 5 frame units cuts the track into pieces, each its
own agent, ``agent_id = personID * 1000 + piece`` (:func:`~trajprep.readers.resample.resample_clock`;
the track convention of docs/data-layout.md); the scene metadata ``resampling``, ``frame_clock`` and
``agent_id`` record it. Every fifth grid row (frame multiple of 20) falls on an annotation and is exact.

No pixel coordinates: the camera frames are not in the release and ``reference.jpg`` is an
illustration (a 1280x720 picture with boxes and trails drawn on it), so there is no scene image.

``source_line`` of a row: the 1-based position, in the list of frame file
``annotations_positions/<frame of the sample at or before, 8 digits>.json``, of the person's entry.

Split ``wildtrack-time`` (fold ``wildtrack``): train/val/test 6:2:2 by time (one continuous scene of
200 s, so cutting by time keeps every instant of the crowd in one phase).
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from trajprep.errors import DataRootError, InputFormatError, SkippedInputWarning, SplitError, TrajprepError
from trajprep.readers.base import Reader, ReaderOptions, SceneRecord, SplitPart, SplitSpec, Tracks, check_points, existing_inputs
from trajprep.readers.resample import FrameClock, cut_metadata, resample_clock, resampling_metadata
from trajprep.readers.text import MAX_FRAME, read_text

if TYPE_CHECKING:
    from trajprep.store import TrackStore

BASE = Path("opentraj") / "Wild-Track"
SCENE = "wildtrack"
FRAME_CLOCK_HZ = 10.0   # the file names count tenths of a second
ANNOTATION_STEP = 5     # 2 fps
GRID_COLUMNS, GRID_ROWS = 480, 1440
CELL_M = 0.025           # grid_metres computes in whole millimetres: 25 mm cells from (-3000, -9000) mm
ORIGIN_M = (-3.0, -9.0)
RATIOS = (0.6, 0.2, 0.2)

_FILE = re.compile(r"([0-9]{8})\.json")


def scan_folder(data_root: Path) -> tuple[list[tuple[int, Path]], list[Path]]:
    """((frame, path) of every annotation file by frame, sorted paths of the other entries)."""
    folder = data_root / BASE / "annotations_positions"
    if not folder.is_dir():
        raise DataRootError(f"{folder}: missing (the Wildtrack annotation folder; see docs/data-layout.md)")
    found, stray = [], []
    for path in folder.iterdir():
        m = _FILE.fullmatch(path.name)
        if m and path.is_file():
            found.append((int(m.group(1)), path))
        elif m:
            raise InputFormatError(path, None, path.name, "not a regular file")
        else:
            stray.append(path)
    if not found:
        raise DataRootError(f"{folder}: no annotation files (named NNNNNNNN.json)")
    return sorted(found), sorted(stray)


def _integer(path: Path, entry: int, value: object, key: str, upper: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < upper:
        raise InputFormatError(path, None, value, f"entry {entry}: {key!r} must be an integer in 0..{upper - 1}")
    return value


def read_frame_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """One annotation file: (person ids, position ids), int64, in list order."""
    def not_a_number(token: str) -> float:
        raise InputFormatError(path, None, token, "non-finite value")

    def integer(token: str) -> int:
        # int() refuses more than 4,300 digits with a ValueError: no id needs 20
        if len(token.lstrip("-")) > 20:
            raise InputFormatError(path, None, token[:24] + "...", "integer too long")
        return int(token)

    text = read_text(path, "Wildtrack annotation").removeprefix("\ufeff")  # a BOM is accepted, as in every format
    try:
        entries = json.loads(text, parse_constant=not_a_number, parse_int=integer)
    except json.JSONDecodeError as exc:
        raise InputFormatError(path, exc.lineno, exc.msg, "invalid JSON") from exc
    except RecursionError as exc:
        raise InputFormatError(path, None, "", "invalid JSON (nested too deeply)") from exc
    if not isinstance(entries, list):
        raise InputFormatError(path, None, type(entries).__name__, "expected a JSON list of person entries")
    persons = np.empty(len(entries), dtype=np.int64)
    positions = np.empty(len(entries), dtype=np.int64)
    for i, entry in enumerate(entries, start=1):
        if not isinstance(entry, dict) or "personID" not in entry or "positionID" not in entry:
            raise InputFormatError(path, None, entry if not isinstance(entry, dict) else sorted(entry), f"entry {i}: expected an object with 'personID' and 'positionID'")
        persons[i - 1] = _integer(path, i, entry["personID"], "personID", 10**9)
        positions[i - 1] = _integer(path, i, entry["positionID"], "positionID", GRID_COLUMNS * GRID_ROWS)
    _, first, counts = np.unique(persons, return_index=True, return_counts=True)
    if (counts > 1).any():
        dup = int(persons[first[np.argmax(counts > 1)]])
        raise InputFormatError(path, None, dup, "personID listed twice in one frame")
    return persons, positions


def grid_metres(position_ids: np.ndarray) -> np.ndarray:
    """Ground-grid cell centres of ``positionID`` values, metres (N, 2).

    >>> grid_metres(np.array([0, 479, 480, 456826])).tolist()
    [[-3.0, -9.0], [8.975, -9.0], [-3.0, -8.975], [5.65, 14.775]]
    """
    ids = np.asarray(position_ids, dtype=np.int64)
    col, row = ids % GRID_COLUMNS, ids // GRID_COLUMNS
    # whole millimetres first, one division: each value is the double nearest the exact decimal
    return np.stack([col * 25 - 3000, row * 25 - 9000], axis=1) / 1000.0


@dataclass(frozen=True)
class NativeSamples:
    """Every annotation as read, sorted by (person, frame): the rows before resampling."""

    frames: np.ndarray
    persons: np.ndarray
    position_ids: np.ndarray
    metres: np.ndarray
    entries: np.ndarray  # 1-based position in its frame file's list
    files: int


def read_samples(data_root: Path) -> tuple[NativeSamples, list[Path]]:
    """All annotation files (and the skipped other entries of the folder)."""
    files, stray = scan_folder(data_root)
    frames, persons, positions, entries = [], [], [], []
    for frame, path in files:
        if frame % ANNOTATION_STEP or frame > MAX_FRAME:
            raise InputFormatError(path, None, frame, f"frame name not a multiple of {ANNOTATION_STEP} in 0..{MAX_FRAME} (the 2 fps grid)")
        p, q = read_frame_file(path)
        frames.append(np.full(len(p), frame, dtype=np.int64))
        persons.append(p)
        positions.append(q)
        entries.append(np.arange(1, len(p) + 1, dtype=np.int64))
    f, p, q, e = (np.concatenate(v) for v in (frames, persons, positions, entries))
    order = np.lexsort((f, p))
    f, p, q, e = f[order], p[order], q[order], e[order]
    return NativeSamples(f, p, q, grid_metres(q), e, len(files)), stray


def time_boundaries(first: int, last: int, step: int, ratios: tuple[float, float, float] = RATIOS) -> list[int]:
    """Frame boundaries [b0, b1, b2, b3] (phase i: ``b_i <= frame < b_(i+1)``), cut at the given
    fractions of the span and rounded down to the ``step`` grid.

    >>> time_boundaries(0, 1995, 4)
    [0, 1196, 1596, 1996]
    """
    if abs(sum(ratios) - 1.0) > 1e-9 or min(ratios) < 0:
        raise SplitError(f"split ratios must be non-negative and sum to 1 (got {ratios})")
    span = last + 1 - first
    b1 = first + int(span * ratios[0]) // step * step
    b2 = first + int(span * (ratios[0] + ratios[1])) // step * step
    return [first, b1, b2, last + 1]


def wildtrack_time_parts(store: TrackStore, fold: str, phase: str) -> list[SplitPart]:
    """Split ``wildtrack-time``: 6:2:2 by time over the stored frames (tracks cut at two instants)."""
    if fold != "wildtrack":
        raise SplitError(f"wildtrack-time has one fold, 'wildtrack' (got {fold!r})")
    phases = ("train", "val", "test")
    if phase not in phases:
        raise SplitError(f"wildtrack-time has phases train, val, test (got {phase!r})")
    scenes = store.scenes_table().filter(pl.col("dataset") == "wildtrack")
    span = store.scan("wildtrack").select(pl.col("frame").min().alias("lo"), pl.col("frame").max().alias("hi")).collect()
    step = int(scenes["frame_step"][0])
    bounds = time_boundaries(int(span["lo"][0]), int(span["hi"][0]), step)
    i = phases.index(phase)
    return [SplitPart("wildtrack", s, sub, bounds[i], bounds[i + 1]) for s, sub in zip(scenes["scene"], scenes["subset"])]


@dataclass(frozen=True)
class WildtrackOptions(ReaderOptions):
    frame_step: int = 4  # frame units (0.1 s) between two stored rows: 0.4 s, 2.5 Hz

    def __post_init__(self) -> None:
        super().__post_init__()
        step = self.frame_step
        if not (isinstance(step, int) and not isinstance(step, bool) and step > 0):
            raise TrajprepError(f"WildtrackOptions.frame_step must be a positive integer, not {step!r}")


class WildtrackReader(Reader):
    """The 400 annotated instants of Wildtrack, ground-grid metres, resampled to 2.5 Hz."""

    name = "wildtrack"
    Options = WildtrackOptions
    options: WildtrackOptions
    splits = (
        SplitSpec(
            "wildtrack-time", "wildtrack", ("wildtrack",), ("train", "val", "test"), wildtrack_time_parts,
            "Wildtrack 6:2:2 by time (one 200 s scene cut at two instants)",
        ),
    )

    def inputs(self, data_root: Path) -> list[Path]:
        return existing_inputs(p for _, p in scan_folder(data_root)[0])

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks]]:
        step = self.options.frame_step
        samples, stray = read_samples(data_root)
        if stray:
            warnings.warn(
                f"{stray[0].parent}: skipped {len(stray)} entries not named NNNNNNNN.json: {', '.join(p.name for p in stray[:10])}",
                SkippedInputWarning,
                stacklevel=3,
            )
        folder = data_root / BASE / "annotations_positions"
        check_points(folder, samples.entries, samples.metres, self.options.max_abs_coordinate, "grid metres (the line is the entry's position in its frame file)")
        clock = FrameClock(FRAME_CLOCK_HZ, 1, step)  # the file names' clock: 0.4 s is 4 of its tenths
        persons, grid, metres, entries, piece = resample_clock(
            samples.persons, samples.frames, samples.metres, samples.entries, clock, max_gap_frames=ANNOTATION_STEP, path=folder
        )
        metadata = {
            "files": samples.files,
            "annotated_frames": [int(samples.frames.min()), int(samples.frames.max())],
            "frame_clock_hz": FRAME_CLOCK_HZ,
            "annotation_rate_hz": FRAME_CLOCK_HZ / ANNOTATION_STEP,
            "grid": {"columns": GRID_COLUMNS, "rows": GRID_ROWS, "cell_m": CELL_M, "origin_m": list(ORIGIN_M),
                     "rule": "col = positionID % 480, row = positionID // 480"},
            # a multiple of the annotation step keeps annotations only: no value is interpolated
            "resampling": resampling_metadata(
                "subsample" if step % ANNOTATION_STEP == 0 else "linear", ANNOTATION_STEP / FRAME_CLOCK_HZ, step / FRAME_CLOCK_HZ,
                ANNOTATION_STEP / FRAME_CLOCK_HZ, samples.frames.size, grid.size,
            ),
            "frame_clock": clock.metadata(),
            **cut_metadata(persons, piece),
            "source_line": "1-based position of the person's entry in annotations_positions/<frame of the sample at or before>.json",
            "skipped_entries": [p.name for p in stray],
        }
        record = SceneRecord(SCENE, "all", folder, FRAME_CLOCK_HZ, step, "m", metadata=metadata)
        yield record, Tracks(grid, persons, metres, None, entries)
