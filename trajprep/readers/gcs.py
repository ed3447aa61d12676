"""Grand Central Station (Yi et al. 2015), official release: ``gcs/Annotation/NNNNNN.txt``.

One file per pedestrian (agent id = the file number), one integer a line, repeating ``x y frame``:
pixels of the 1920x1080 ``gcs/reference.jpg``, frames of the 25 fps video, annotated every 20 frames.
The paper's recipe resamples each track linearly every ``frame_step`` (10) frames (2.5 Hz, the
multiples of 10 inside the track) and keeps the labelled range (frames <= ``max_frame``, 100,000 by
default; ``None`` keeps all 120,000): :class:`GcsOptions`, ``--gcs-max-frame`` on the command line.

Gaps: about 1.5% of the steps between annotations are longer than 20 frames (up to 69,280), but
across them a pedestrian moves a median 0.3-0.5 m whatever the gap length: the annotators skipped
key frames while people stood still, so linear interpolation across gaps is right and tracks are
not cut.

Other entries of ``Annotation/`` (``.DS_Store``, ``notes.txt``, macOS ``._*`` files, folders: any name
that is not six digits + ``.txt``) are skipped with one :class:`~trajprep.errors.SkippedInputWarning`
and listed in the scene metadata (``skipped_entries``); a folder *named* like an annotation file is an
error.

Metres: ``gcs/H.json``'s ``homog`` maps image pixels to world metres (verified: median walking speed
0.78 m/s, 90th percentile 1.4 m/s, over a 41 m x 73 m concourse; its inverse gives ~300 "m/s").
Pixels are interpolated first and then mapped (the annotation is in pixels).

Split ``gcs-time`` (one fold, ``gcs``): train/val/test 6:2:2 by time (:func:`gcs_time_boundaries`).
Split ``gcs-files``: 6:2:2 by pedestrian in annotation-file order (:func:`gcs_file_boundaries`), the
authors' published recipe and the nearest protocol found to the paper's GCS zero-shot rows.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from trajprep.errors import DataRootError, InputFormatError, SkippedInputWarning, SplitError
from trajprep.geometry import apply_homography
from trajprep.readers.base import Reader, ReaderOptions, SceneRecord, SplitPart, SplitSpec, Tracks, check_points, existing_inputs, image_size
from trajprep.readers.resample import resample_tracks
from trajprep.readers.text import MAX_ABS_COORDINATE, MAX_FRAME, parse_integer_lines, parse_number, read_bytes, read_text

if TYPE_CHECKING:
    from trajprep.store import TrackStore

SCENE = "grand_central"
BASE = Path("gcs")
FPS = 25.0
ANNOTATION_STEP = 20

# The release names every file by its 6-digit agent id. Anything else in Annotation/ (.DS_Store,
# notes.txt, a macOS ._000001.txt, a folder) is not annotation: skipped with a SkippedInputWarning.
_FILE = re.compile(r"([0-9]{6})\.txt")  # fullmatch: "$" would take a trailing newline


def scan_annotation_folder(data_root: Path) -> tuple[list[tuple[int, Path]], list[Path]]:
    """((agent id, path) of every annotation file by agent id, sorted paths of the other entries)."""
    folder = data_root / BASE / "Annotation"
    if not folder.is_dir():
        raise DataRootError(f"{folder}: missing (the GCS annotation folder; see docs/data-layout.md)")
    found: dict[int, Path] = {}
    stray: list[Path] = []
    for path in folder.iterdir():
        m = _FILE.fullmatch(path.name)
        if not m:
            stray.append(path)
            continue
        found[int(m.group(1))] = path  # six digits: two names cannot give one agent id
    if not found:
        raise DataRootError(f"{folder}: no annotation files (named NNNNNN.txt)")
    return sorted(found.items()), sorted(stray)


def annotation_files(data_root: Path) -> list[tuple[int, Path]]:
    """(agent id, path) of every annotation file, by agent id (other entries are ignored here)."""
    return scan_annotation_folder(data_root)[0]


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def load_homography_json(path: Path) -> np.ndarray:
    """``{"homog": 3x3}`` image -> world; every entry a JSON number (not a string), finite, no underflow."""
    def non_finite(constant: str) -> float:
        raise InputFormatError(path, None, constant, "non-finite value")

    try:
        # Python's json takes NaN/Infinity and turns 1e-400 into 0.0 silently: numbers are checked as
        # written (JSON's number grammar is within trajprep's, so only underflow/overflow can fail).
        # Integers too: int() of more than 4300 digits raises a bare ValueError, and one beyond float64
        # an OverflowError later in numpy; as floats they are checked like any other number.
        number = lambda token: parse_number(path, None, token)  # noqa: E731
        tree = json.loads(read_text(path, "GCS homography"), parse_float=number, parse_int=number, parse_constant=non_finite)
    except json.JSONDecodeError as exc:
        raise InputFormatError(path, exc.lineno, exc.msg, "invalid JSON") from exc
    except RecursionError as exc:  # a deeply nested document
        raise InputFormatError(path, None, "", "invalid JSON (nested too deeply)") from exc
    h = tree.get("homog") if isinstance(tree, dict) else None
    shaped = isinstance(h, list) and len(h) == 3 and all(isinstance(r, list) and len(r) == 3 for r in h)
    if not shaped:
        raise InputFormatError(path, None, h, "expected 'homog': a 3x3 matrix of finite numbers")
    for row in h:
        for value in row:
            if not _is_number(value):
                # np.asarray would turn "0.5" into 0.5: a number written as a string is refused
                raise InputFormatError(path, None, value, "homography entry is not a JSON number")
    matrix = np.array(h, dtype=np.float64)
    if not np.isfinite(matrix).all():  # json takes NaN, Infinity and 1e999
        raise InputFormatError(path, None, h, "expected 'homog': a 3x3 matrix of finite numbers")
    if abs(np.linalg.det(matrix)) < 1e-15:
        raise InputFormatError(path, None, matrix.tolist(), "homography is singular")
    return matrix


def read_annotation(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One file: ((n, 3) int64 x y frame, 1-based line of each sample's x, and of its frame)."""
    values, lines = parse_integer_lines(path, read_bytes(path, "GCS annotation"))
    if values.size == 0:
        raise InputFormatError(path, None, "", "empty annotation file")
    if values.size % 3:
        raise InputFormatError(path, int(lines[-1]), int(values[-1]), f"{values.size} integers: not a whole number of 'x y frame' triples")
    return values.reshape(-1, 3), lines[0::3], lines[2::3]


def read_all(data_root: Path, *, max_abs: float = MAX_ABS_COORDINATE) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[Path]]:
    """Every file's samples, flat: (file index, (N, 3) x y frame, sample line, agent id per file, paths).

    Checked over all files at once: frames (:func:`_check_frames`) and pixels within ``max_abs``.
    """
    return _read_files(annotation_files(data_root), max_abs)


def _read_files(files: list[tuple[int, Path]], max_abs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[Path]]:
    samples, lines, frame_lines = [], [], []
    for _, path in files:
        values, x_lines, f_lines = read_annotation(path)
        samples.append(values)
        lines.append(x_lines)
        frame_lines.append(f_lines)
    counts = np.array([len(s) for s in samples], dtype=np.int64)
    file_index = np.repeat(np.arange(len(files), dtype=np.int64), counts)
    xyf = np.concatenate(samples)
    line = np.concatenate(lines)
    paths = [p for _, p in files]
    _check_frames(paths, file_index, xyf[:, 2], np.concatenate(frame_lines))
    _check_pixels(paths, file_index, xyf, max_abs)
    return file_index, xyf, line, np.array([a for a, _ in files], dtype=np.int64), paths


def _check_pixels(paths: list[Path], file_index: np.ndarray, xyf: np.ndarray, max_abs: float) -> None:
    """|x|, |y| within ``max_abs`` (vectorised over all files; only a failure re-reads its file to name the line)."""
    xy = xyf[:, :2]
    beyond = (xy > max_abs) | (xy < -max_abs)  # no abs(): abs(int64 min) stays negative; no float copy
    if not beyond.any():
        return
    i, col = (int(v) for v in np.argwhere(beyond)[0])
    path = paths[file_index[i]]
    values, lines = parse_integer_lines(path, read_bytes(path, "GCS annotation"))
    k = (i - int(np.searchsorted(file_index, file_index[i]))) * 3 + col
    raise InputFormatError(path, int(lines[k]), int(values[k]), f"coordinate beyond ±{max_abs:g} (ReaderOptions.max_abs_coordinate)")


def _check_frames(paths: list[Path], file_index: np.ndarray, frames: np.ndarray, lines: np.ndarray) -> None:
    """Frames within 0..MAX_FRAME and strictly increasing within each file (vectorised over all files).

    ``lines`` are the lines of the frame values.
    """
    bad = np.flatnonzero((frames < 0) | (frames > MAX_FRAME))
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(paths[file_index[i]], int(lines[i]), int(frames[i]), f"frame outside 0..{MAX_FRAME}")
    same = file_index[1:] == file_index[:-1]
    step = np.diff(frames)
    bad = np.flatnonzero(same & (step <= 0))
    if bad.size:
        i = int(bad[0]) + 1
        problem = "duplicated frame" if step[i - 1] == 0 else "frames go backwards"
        raise InputFormatError(paths[file_index[i]], int(lines[i]), f"frame {frames[i]} after {frames[i - 1]}", problem)


def _map_per_file(
    homography: np.ndarray, pixels: np.ndarray, path_of_row: Callable[[int], Path], lines: np.ndarray, max_abs: float
) -> np.ndarray:
    """Pixels -> metres through ``homography`` in one vectorised pass, refusing a point mapped to
    infinity, NaN or beyond ``max_abs``; the error names the row's own annotation file and line."""
    with np.errstate(all="ignore"):  # a zero third coordinate is reported below, not warned about
        metres = apply_homography(homography, pixels) if len(pixels) else np.zeros((0, 2))
    ok = ((metres <= max_abs) & (metres >= -max_abs)).all(axis=1)  # False for NaN and infinities too
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        check_points(path_of_row(i), lines[i : i + 1], metres[i : i + 1], max_abs, "metres through H.json", source=pixels[i : i + 1])
    return metres


GCS_RATIOS = (0.6, 0.2, 0.2)


def _check_ratios(ratios: tuple[float, float, float]) -> None:
    if abs(sum(ratios) - 1.0) > 1e-9 or min(ratios) < 0:
        raise SplitError(f"GCS split ratios must be non-negative and sum to 1 (got {ratios})")


def gcs_time_boundaries(first_frame: int, last_frame: int, ratios: tuple[float, float, float] = GCS_RATIOS) -> list[int]:
    """Frame boundaries [b0, b1, b2, b3] so that phase i covers ``b_i <= frame < b_(i+1)``.

    Cut by time (not by pedestrian) so that no moment of the crowd is in two phases; a track that
    crosses a boundary is cut there. Boundaries are rounded down to the 10-frame sampling grid.
    """
    _check_ratios(ratios)
    span = last_frame + 1 - first_frame
    b1 = first_frame + int(span * ratios[0]) // 10 * 10
    b2 = first_frame + int(span * (ratios[0] + ratios[1])) // 10 * 10
    return [first_frame, b1, b2, last_frame + 1]


def gcs_parts(store: TrackStore, fold: str, phase: str, ratios: tuple[float, float, float] = GCS_RATIOS) -> list[SplitPart]:
    i = _check_phase("gcs-time", fold, phase)
    frames = store.scan("gcs").select(pl.col("frame").min().alias("lo"), pl.col("frame").max().alias("hi")).collect()
    bounds = gcs_time_boundaries(int(frames["lo"][0]), int(frames["hi"][0]), ratios)
    scenes = store.scenes_table().filter(pl.col("dataset") == "gcs")
    return [SplitPart("gcs", s, sub, bounds[i], bounds[i + 1]) for s, sub in zip(scenes["scene"], scenes["subset"])]


def _check_phase(split: str, fold: str, phase: str) -> int:
    if fold != "gcs":
        raise SplitError(f"{split} has one fold, 'gcs' (got {fold!r})")
    phases = ("train", "val", "test")
    if phase not in phases:
        raise SplitError(f"{split} has phases train, val, test (got {phase!r})")
    return phases.index(phase)


def gcs_file_boundaries(agent_ids: np.ndarray, ratios: tuple[float, float, float] = GCS_RATIOS) -> list[int]:
    """Agent-id boundaries [a0, a1, a2, a3] so that phase i holds the agents ``a_i <= id < a_(i+1)``:
    the first 60 % of the pedestrians in file order, the next 20 %, the last 20 %, cut at
    ``sorted_ids[int(n * ratio)]`` as the authors' script indexes its pedestrians.

    >>> gcs_file_boundaries(np.arange(1, 11))
    [1, 7, 9, 11]
    """
    _check_ratios(ratios)
    ids = np.unique(agent_ids)
    if len(ids) == 0:
        raise SplitError("gcs-files: the store holds no GCS pedestrian")
    n = len(ids)
    return [int(ids[0]), int(ids[int(n * ratios[0])]), int(ids[int(n * (ratios[0] + ratios[1]))]), int(ids[-1]) + 1]


def gcs_file_parts(store: TrackStore, fold: str, phase: str, ratios: tuple[float, float, float] = GCS_RATIOS) -> list[SplitPart]:
    """Split ``gcs-files``: 6:2:2 by pedestrian in the order of the annotation files (the authors'
    published GCS script reads ``sorted(os.listdir(...))`` and appends the files one after another:
    NPSN issue #5, LMTrajectory issue #20). Every track stays whole; a phase's windows hold only its
    own pedestrians. The closest protocol found to the paper's GCS zero-shot rows
    (docs/sdd-gcs-protocol.md, G3), not an exact match."""
    i = _check_phase("gcs-files", fold, phase)
    agents = store.scan("gcs").select(pl.col("agent_id").unique()).collect()["agent_id"].to_numpy()
    bounds = gcs_file_boundaries(agents, ratios)
    scenes = store.scenes_table().filter(pl.col("dataset") == "gcs")
    return [SplitPart("gcs", s, sub, agent_min=bounds[i], agent_max=bounds[i + 1]) for s, sub in zip(scenes["scene"], scenes["subset"])]


@dataclass(frozen=True)
class GcsOptions(ReaderOptions):
    max_frame: int | None = 100_000  # the labelled range of the official release; None keeps every frame
    frame_step: int = 10             # 25 fps video, one sample every 10 frames = 2.5 Hz


class GcsReader(Reader):
    """The per-pedestrian annotation files, resampled to 2.5 Hz; metres through ``H.json``."""

    name = "gcs"
    Options = GcsOptions
    options: GcsOptions
    splits = (
        SplitSpec("gcs-time", "gcs", ("gcs",), ("train", "val", "test"), gcs_parts, "GCS 6:2:2 by time (frames cut at two instants)"),
        SplitSpec(
            "gcs-files", "gcs", ("gcs",), ("train", "val", "test"), gcs_file_parts,
            "GCS 6:2:2 by pedestrian in annotation-file order (the authors' published script; nearest to the paper's zero-shot rows)",
        ),
    )

    def inputs(self, data_root: Path) -> list[Path]:
        return existing_inputs([p for _, p in annotation_files(data_root)] + [data_root / BASE / "H.json", data_root / BASE / "reference.jpg"])

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks]]:
        step, bound, max_frame = self.options.frame_step, self.options.max_abs_coordinate, self.options.max_frame
        homography = load_homography_json(data_root / BASE / "H.json")
        image = data_root / BASE / "reference.jpg"
        wh = image_size(image, self.options.max_image_pixels)
        files, stray = scan_annotation_folder(data_root)
        if stray:
            names = ", ".join(p.name for p in stray[:10]) + (f", ... ({len(stray)} in all)" if len(stray) > 10 else "")
            warnings.warn(
                f"{stray[0].parent}: skipped {len(stray)} entries not named NNNNNN.txt (not annotation files): {names}",
                SkippedInputWarning,
                stacklevel=3,
            )
        file_index, xyf, line, agent_ids, paths = _read_files(files, bound)
        frames = xyf[:, 2]
        row_file, grid, pixels, source_line = resample_tracks(file_index, frames, xyf[:, :2], line, step, max_frame)
        agents = agent_ids[row_file]
        # a row's file is its agent's: the homography check names the first bad row's file and line
        metres = _map_per_file(homography, pixels, lambda i: paths[row_file[i]], source_line, bound)
        metadata = {
            "files": len(paths),
            "annotation_step": ANNOTATION_STEP,
            "max_frame": max_frame,
            "annotated_frames": [int(frames.min()), int(frames.max())],
            "agents_outside_range": int(len(paths) - np.unique(agents).size),
            "homography_source": "gcs/H.json 'homog' (image pixels -> metres)",
            "source_line": "line of the x value of the annotation at or before the row's frame, in <agent id>.txt",
            "skipped_entries": [p.name for p in stray],
        }
        # One source file per agent: the scene row names the folder, rows carry the line in their file.
        record = SceneRecord(
            SCENE, "all", data_root / BASE / "Annotation", FPS, step, "px", homography, image_path=image, image_group=SCENE, image_wh=wh, metadata=metadata
        )
        yield record, Tracks(grid, agents, metres, pixels, source_line)
