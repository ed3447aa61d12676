"""Edinburgh Informatics Forum Pedestrian Database (B. Majecka, MSc dissertation, Edinburgh 2009), as
crowdbotp/OpenTraj redistributes it: ``opentraj/Edinburgh/annotations/tracks.<day>.txt``.

One file per day (here ``01Jul``, ``01Aug``; each is one scene), MATLAB-style text::

    % Total number of trajectories in file are  1262
    Properties.R1=[59 95 164 568.49 ...];
     TRACK.R1=[[593 42 95];[588 48 96];...;[264 452 164]];

``Properties.R<n>`` (70 numbers; the first three are the track's length in points, its first and last
frame) comes right before ``TRACK.R<n>``, the points ``[x y frame]``: pixels of the 640x480 overhead
camera, frames of its ~9 fps capture. Every line is checked: a TRACK without its Properties, a
length or frame range that disagrees with them, a point outside the image, a non-numeric value, a
truncated file (fewer tracks than the header declares, a line cut short) are
:class:`~trajprep.errors.InputFormatError` naming the file, the line and the value.

Units and rate, from the dataset's own page (homepages.inf.ed.ac.uk/rbf/FORUMTRACKING): "each pixel
(horizontally and vertically) corresponds to 24.7 mm on the ground", "the capture rate is about 9
frames per second" (it varies with the capture host's load; the frame number is a capture counter).
World metres: ``x = 0.0247 u``, ``y = -0.0247 v`` (image rows grow downwards; the minus makes the
frame right-handed seen from above, so a walker's left is the labels' left). docs/datasets.md compares
this with OpenTraj's loader (a homography fitted to the floor's 9 white dots).

Quirk: 105 points (92 on 01Jul, 13 on 01Aug) repeat a frame of their track with another position
(the tracker gave one target two blobs). The first is kept, as OpenTraj's loader does; the count is
in the scene metadata (``repeated_frames_dropped``).

Resampling: 0.4 s is 3.6 frames at 9 fps, so each track is interpolated linearly on the multiples of
0.4 s inside it (:func:`~trajprep.readers.resample.resample_clock`), never across a gap of more than
``max_gap_s`` (0.8 s, two output steps) and never extrapolated. The track convention
(docs/data-layout.md): ``frame`` counts ticks of a 45 Hz clock (5 per capture frame, so every 0.4 s
instant is a whole tick, 18 apart; ``time_s = frame / 45`` exactly; the capture frame is ``frame / 5``),
scene metadata ``frame_clock`` and ``resampling`` record it. Agent ids are ``track * 1000 + piece``:
the pieces of a track cut at a gap are separate agents, so no 20-step window runs across a gap (the
windows are built on the scene's sampled instants, and in this sparse scene a gap can coincide with
nobody else being in view).

No pixel coordinates: the repository's ``reference.jpg`` is a 1200x901 figure (a frame with tracks
drawn over it and white margins), not a camera frame, so no scene image with a known mapping exists.

Split ``edinburgh-days`` (folds = the days): test on one day, train and validate on the other
days, the first 80 % of each by time for train and the last 20 % for val.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from trajprep.errors import DataRootError, InputFormatError, SplitError
from trajprep.readers.base import Reader, ReaderOptions, SceneRecord, SplitPart, SplitSpec, Tracks, existing_inputs
from trajprep.readers.resample import cut_metadata, frame_clock, resample_clock, resampling_metadata
from trajprep.readers.text import MAX_FRAME, check_whitespace, number_problem, read_text, to_numbers

if TYPE_CHECKING:
    from trajprep.store import TrackStore

BASE = Path("opentraj") / "Edinburgh" / "annotations"
FPS = 9.0                  # "about 9 frames per second" (the dataset's page)
METRES_PER_PIXEL = 0.0247  # "each pixel (horizontally and vertically) corresponds to 24.7 mm"
IMAGE_WH = (640, 480)
DAYS = ("01Jul", "01Aug")  # the days in the repository (01Sep is not), in time order: the split's folds
TRAIN_SHARE = 0.8          # of each training day, by time; the rest is val
STEP_S = 0.4
CLOCK = frame_clock(FPS, STEP_S)  # 45 Hz: 0.4 s is 3.6 capture frames, 18 ticks

_FILE = re.compile(r"tracks\.([0-9]{2}[A-Z][a-z]{2})\.txt")
_HEADER = re.compile(r"%\s*Total number of trajectories in file are\s+([0-9]+)\s*")
_LINE = re.compile(r"(Properties|TRACK)\.R([0-9]+)=\[(.*)\];")
_POINTS = re.compile(r"\[[^\[\];]*\](?:;\[[^\[\];]*\])*")


def day_files(data_root: Path) -> list[tuple[str, Path]]:
    """(day, path) of every ``tracks.<day>.txt``, in time order."""
    folder = data_root / BASE
    if not folder.is_dir():
        raise DataRootError(f"{folder}: missing Edinburgh annotations folder")
    found = [(m.group(1), p) for p in folder.iterdir() if (m := _FILE.fullmatch(p.name))]
    if not found:
        raise DataRootError(f"{folder}: no tracks.<day>.txt file")
    return sorted(found, key=lambda d: (datetime.strptime(d[0], "%d%b").timetuple()[1:3], d[0]))


@dataclass(frozen=True)
class EdinburghTrack:
    """One parsed ``Properties``/``TRACK`` pair: the points as written (repeated frames included)."""

    track: int
    line: int             # the TRACK line
    properties: np.ndarray
    points: np.ndarray    # (n, 3) x, y (pixels), frame


def parse_tracks(path: Path) -> list[EdinburghTrack]:
    """Every track of one day file, validated (module docstring), points as written."""
    text = read_text(path)
    tracks: list[EdinburghTrack] = []
    declared: tuple[int, int] | None = None  # (count, line) of the header
    pending: tuple[int, int, np.ndarray] | None = None  # Properties waiting for its TRACK: (id, line, values)
    seen: set[int] = set()
    for number, raw in enumerate(text.split("\n"), start=1):
        check_whitespace(path, raw, number)
        line = raw.strip()
        if not line:
            continue
        if line.startswith("%"):
            header = _HEADER.fullmatch(line)
            if header and declared is None:
                declared = (int(header.group(1)), number)
            continue
        match = _LINE.fullmatch(line)
        if match is None:
            problem = "line cut short (truncated file?)" if line.startswith(("Properties.R", "TRACK.R")) else "not a Properties.R<n>, TRACK.R<n> or % comment line"
            raise InputFormatError(path, number, line[:80], problem)
        kind, track, body = match.group(1), int(match.group(2)), match.group(3)
        if kind == "Properties":
            if pending is not None:
                raise InputFormatError(path, pending[1], f"Properties.R{pending[0]}", "Properties without its TRACK line")
            values = _numbers(path, number, body.split())
            if values.size < 3:
                raise InputFormatError(path, number, body[:80], "Properties needs at least 3 values (length, first frame, last frame)")
            pending = (track, number, values)
            continue
        if pending is None or pending[0] != track:
            raise InputFormatError(path, number, f"TRACK.R{track}", "TRACK line without its Properties line before it")
        if track in seen:
            raise InputFormatError(path, number, f"TRACK.R{track}", "track id used twice in this file")
        points = _points(path, number, body)
        _check_track(path, number, track, pending[2], points)
        tracks.append(EdinburghTrack(track, number, pending[2], points))
        seen.add(track)
        pending = None
    if pending is not None:
        raise InputFormatError(path, pending[1], f"Properties.R{pending[0]}", "Properties without its TRACK line (truncated file?)")
    if declared is not None and declared[0] != len(tracks):
        raise InputFormatError(path, declared[1], declared[0], f"header declares this many trajectories, the file has {len(tracks)} (truncated file?)")
    if not tracks:
        raise InputFormatError(path, None, "", "no tracks (empty file)")
    return tracks


def _numbers(path: Path, line: int, tokens: list[str]) -> np.ndarray:
    for token in tokens:
        problem = number_problem(token)
        if problem is not None:
            raise InputFormatError(path, line, token, problem)
    return np.asarray([float(t) for t in tokens], dtype=np.float64)


def _points(path: Path, line: int, body: str) -> np.ndarray:
    if not _POINTS.fullmatch(body):  # the outer brackets are the line pattern's
        raise InputFormatError(path, line, body[:80], "TRACK points must be [[x y frame];[x y frame];...]")
    cells = [p.split() for p in body[1:-1].split("];[")]
    for cell in cells:
        if len(cell) != 3:
            raise InputFormatError(path, line, " ".join(cell), f"a point needs 3 values (x y frame), found {len(cell)}")
    return to_numbers(path, cells, np.full(len(cells), line, dtype=np.int64), 3, (2,))


def _check_track(path: Path, line: int, track: int, properties: np.ndarray, points: np.ndarray) -> None:
    length, first, last = properties[:3]
    if length != len(points):
        raise InputFormatError(path, line, f"TRACK.R{track}: {len(points)} points", f"its Properties give {length:g} points")
    frames = points[:, 2]
    if (frames[0], frames[-1]) != (first, last):
        raise InputFormatError(path, line, f"TRACK.R{track}: frames {frames[0]:g}..{frames[-1]:g}", f"its Properties give {first:g}..{last:g}")
    back = np.flatnonzero(np.diff(frames) < 0)
    if back.size:
        raise InputFormatError(path, line, f"TRACK.R{track}: frame {frames[back[0] + 1]:g} after {frames[back[0]]:g}", "frames of this track go backwards")
    bad_frame = np.flatnonzero((frames < 0) | (frames > MAX_FRAME))
    if bad_frame.size:
        raise InputFormatError(path, line, f"{frames[bad_frame[0]]:g}", f"frame outside 0..{MAX_FRAME}")
    w, h = IMAGE_WH
    outside = np.flatnonzero((points[:, 0] < 0) | (points[:, 0] >= w) | (points[:, 1] < 0) | (points[:, 1] >= h))
    if outside.size:
        x, y = points[outside[0], :2]
        raise InputFormatError(path, line, f"TRACK.R{track}: [{x:g} {y:g}]", f"point outside the {w}x{h} camera image")


def track_arrays(tracks: list[EdinburghTrack]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """(track id, frame, pixels (N, 2), line) of every point, repeated frames dropped (the first kept),
    and how many were dropped."""
    if not tracks:
        z = np.zeros(0, dtype=np.int64)
        return z, z, np.zeros((0, 2)), z, 0
    ids = np.concatenate([np.full(len(t.points), t.track, dtype=np.int64) for t in tracks])
    points = np.concatenate([t.points for t in tracks])
    lines = np.concatenate([np.full(len(t.points), t.line, dtype=np.int64) for t in tracks])
    frames = points[:, 2].astype(np.int64)
    repeated = np.concatenate([[False], (ids[1:] == ids[:-1]) & (frames[1:] == frames[:-1])])
    keep = ~repeated
    return ids[keep], frames[keep], points[keep, :2], lines[keep], int(repeated.sum())


def pixels_to_metres(pixels: np.ndarray) -> np.ndarray:
    """The dataset's scale: 24.7 mm per pixel; y negated (image rows grow downwards)."""
    pixels = np.asarray(pixels, dtype=np.float64)
    return np.stack([pixels[:, 0] * METRES_PER_PIXEL, -pixels[:, 1] * METRES_PER_PIXEL], axis=1)


def day_parts(store: TrackStore, fold: str, phase: str) -> list[SplitPart]:
    """Split ``edinburgh-days``: test on day ``fold``; train on the first 80 % (by time) of every other
    day, val on the rest."""
    if fold not in DAYS:
        raise SplitError(f"edinburgh-days has folds {', '.join(DAYS)} (got {fold!r})")
    if phase not in ("train", "val", "test"):
        raise SplitError(f"edinburgh-days has phases train, val, test (got {phase!r})")
    stored = store.scenes_table().filter(pl.col("dataset") == EdinburghReader.name)["scene"].to_list()
    if phase == "test":
        return [SplitPart(EdinburghReader.name, fold, "all")] if fold in stored else []
    parts = []
    for day in (d for d in DAYS if d != fold and d in stored):
        span = store.tracks(EdinburghReader.name, day, "all", ["frame"])["frame"]
        lo, hi = int(span.min()), int(span.max())
        cut = lo + int((hi + 1 - lo) * TRAIN_SHARE)
        parts.append(SplitPart(EdinburghReader.name, day, "all", lo, cut) if phase == "train" else SplitPart(EdinburghReader.name, day, "all", cut, hi + 1))
    return parts


@dataclass(frozen=True)
class EdinburghOptions(ReaderOptions):
    max_gap_s: float = 0.8  # a longer gap between two points of a track is never interpolated across


class EdinburghReader(Reader):
    """One scene per day file, metres at 2.5 Hz (module docstring)."""

    name = "edinburgh"
    Options = EdinburghOptions
    options: EdinburghOptions
    splits = (
        SplitSpec(
            "edinburgh-days", "edinburgh", DAYS, ("train", "val", "test"), day_parts,
            "Edinburgh leave one day out: test on one day, train/val 8:2 by time on the other",
        ),
    )

    def inputs(self, data_root: Path) -> list[Path]:
        return existing_inputs([p for _, p in day_files(data_root)])

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks]]:
        for day, path in day_files(data_root):
            tracks = parse_tracks(path)
            ids, frames, pixels, lines, repeated = track_arrays(tracks)
            agents, frame, grid_pixels, line, piece = resample_clock(ids, frames, pixels, lines, CLOCK, max_gap_frames=self.options.max_gap_s * FPS, path=path)
            metres = pixels_to_metres(grid_pixels)
            resampling = resampling_metadata("linear", 1.0 / FPS, STEP_S, self.options.max_gap_s, frames.size, frame.size)
            metadata = {
                "tracks": len(tracks),
                "repeated_frames_dropped": repeated,
                "metres_per_pixel": METRES_PER_PIXEL,
                "units_source": "px",
                "camera_image_wh": list(IMAGE_WH),
                "world_frame": "x = 0.0247 u, y = -0.0247 v (camera pixels u right, v down)",
                "pixels": "none: no camera frame of the scene is distributed (reference.jpg is a figure)",
                "resampling": resampling,
                "frame_clock": CLOCK.metadata(),
                **cut_metadata(agents, piece),
                "source_line": "the TRACK.R<n> line of the track",
            }
            record = SceneRecord(day, "all", path, CLOCK.hz, CLOCK.step, "m", metadata=metadata)
            yield record, Tracks(frame, agents, metres, None, line)
