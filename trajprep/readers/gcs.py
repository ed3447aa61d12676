"""Grand Central Station (Yi et al. 2015), official release: ``gcs/Annotation/NNNNNN.txt``.

One file per pedestrian (agent id = the file number), one integer a line, repeating ``x y frame``:
pixels of the 1920x1080 ``gcs/reference.jpg``, frames of the 25 fps video, annotated every 20 frames.
The paper's recipe resamples each track linearly every ``gcs_frame_step`` (10) frames (2.5 Hz, the
multiples of 10 inside the track) and keeps the labelled range (frames <= ``gcs_max_frame``,
100,000 by default; ``None`` keeps all 120,000).

Gaps: about 1.5% of the steps between annotations are longer than 20 frames (up to 69,280), but
across them a pedestrian moves a median 0.3-0.5 m whatever the gap length: the annotators skipped
key frames while people stood still, so linear interpolation across gaps is right and tracks are
not cut.

Metres: ``gcs/H.json``'s ``homog`` maps image pixels to world metres (verified: median walking speed
0.78 m/s, 90th percentile 1.4 m/s, over a 41 m x 73 m concourse; its inverse gives ~300 "m/s").
Pixels are interpolated first and then mapped (the annotation is in pixels).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from trajprep.errors import DataRootError, InputFormatError, MissingInputError
from trajprep.geometry import apply_homography
from trajprep.readers.base import IngestOptions, SourceTables, existing_inputs, image_size, scene_row, scenes_frame, track_table
from trajprep.readers.resample import grid_frames, group_bounds, inside_grid, interpolate, left_sample
from trajprep.readers.text import MAX_FRAME, parse_integer_lines, read_bytes, read_text

NAME = "gcs"
SCENE = "grand_central"
BASE = Path("gcs")
FPS = 25.0
ANNOTATION_STEP = 20

_FILE = re.compile(r"^(\d+)\.txt$")


def annotation_files(data_root: Path) -> list[tuple[int, Path]]:
    """(agent id, path) of every annotation file, by agent id."""
    folder = data_root / BASE / "Annotation"
    if not folder.is_dir():
        raise DataRootError(f"{folder}: missing (the GCS annotation folder; see docs/data-layout.md)")
    found: dict[int, Path] = {}
    for path in folder.iterdir():
        m = _FILE.match(path.name)
        if not m:
            raise InputFormatError(path, None, path.name, "expected an annotation file named NNNNNN.txt")
        agent = int(m.group(1))
        if agent in found:
            raise InputFormatError(path, None, path.name, f"agent id {agent} also in {found[agent].name}")
        found[agent] = path
    if not found:
        raise DataRootError(f"{folder}: no annotation files")
    return sorted(found.items())


def load_homography_json(path: Path) -> np.ndarray:
    """``{"homog": 3x3}`` image -> world."""
    try:
        tree = json.loads(read_text(path, "GCS homography"))
    except json.JSONDecodeError as exc:
        raise InputFormatError(path, exc.lineno, exc.msg, "invalid JSON") from exc
    h = tree.get("homog") if isinstance(tree, dict) else None
    try:
        matrix = np.asarray(h, dtype=np.float64)
    except (TypeError, ValueError):
        matrix = np.zeros(0)
    if matrix.shape != (3, 3) or not np.isfinite(matrix).all():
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


def read_all(data_root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[Path]]:
    """Every file's samples, flat: (file index, (N, 3) x y frame, sample line, agent id per file, paths)."""
    files = annotation_files(data_root)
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
    return file_index, xyf, line, np.array([a for a, _ in files], dtype=np.int64), paths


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


def inputs(data_root: Path, options: IngestOptions) -> list[Path]:
    return existing_inputs([p for _, p in annotation_files(data_root)] + [data_root / BASE / "H.json", data_root / BASE / "reference.jpg"])


def read(data_root: Path, options: IngestOptions) -> SourceTables:
    step = options.gcs_frame_step
    homography = load_homography_json(data_root / BASE / "H.json")
    image = data_root / BASE / "reference.jpg"
    if not image.is_file():
        raise MissingInputError(image, "GCS scene image")
    wh = image_size(image)
    file_index, xyf, line, agent_ids, paths = read_all(data_root)
    start, count = group_bounds(file_index)
    frames = xyf[:, 2]
    first, last = inside_grid(frames[start], frames[start + count - 1], step)
    if options.gcs_max_frame is not None:
        last = np.minimum(last, options.gcs_max_frame // step * step)
    group, grid = grid_frames(first, last, step)
    pixels = interpolate(start, count, frames, xyf[:, :2], group, grid)
    source_line = line[left_sample(start, count, frames, group, grid)]
    metres = apply_homography(homography, pixels)
    agents = agent_ids[file_index[start]][group]
    tracks = track_table(dataset=NAME, scene=SCENE, subset="all", frames=grid, fps=FPS, agents=agents, metres=metres, pixels=pixels, lines=source_line)
    # One source file per agent: the scene row names the folder, rows carry the line in their file.
    scene = scene_row(
        dataset=NAME,
        scene=SCENE,
        subset="all",
        source_file=str((data_root / BASE / "Annotation").relative_to(data_root)),
        native_fps=FPS,
        frame_step=step,
        units="px",
        homography=homography,
        image_path=str(image.relative_to(data_root)),
        image_group=SCENE,
        image_wh=wh,
        rows=tracks.height,
        agents=int(np.unique(agents).size),
        metadata={
            "files": len(paths),
            "annotation_step": ANNOTATION_STEP,
            "max_frame": options.gcs_max_frame,
            "annotated_frames": [int(frames.min()), int(frames.max())],
            "agents_outside_range": int(len(paths) - np.unique(agents).size),
            "homography_source": "gcs/H.json 'homog' (image pixels -> metres)",
            "source_line": "line of the x value of the annotation at or before the row's frame, in <agent id>.txt",
        },
    )
    return SourceTables(tracks, scenes_frame([scene]))
