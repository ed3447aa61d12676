"""PETS 2009 (Ferryman & Shahrokni, PETS workshop 2009) tracking ground truth, as OpenTraj
redistributes it: ``opentraj/PETS-2009/data/``.

``annotations/PETS2009-<seq>.xml`` (A. Milan's ground truth, CVML): ``<frame number=n>`` /
``<objectlist>`` / ``<object id=k>`` / ``<box h w xc yc>``, pixels of camera View_001 (768x576), every
video frame (the annotators interpolated between key frames and smoothed; occluded people are
annotated too). Each sequence has a full file (every visible target) and a ``-cropped`` one (only the
targets inside the tracking area of the authors' experiments); :class:`Pets2009Options` ``cropped``
picks which; the full files are the default (the crop only removes people, and cuts tracks where
they leave the area).

Ground point: the bottom centre of the box ``(xc, yc + h/2)``, back-projected onto the ground plane
``z = 0`` through View_001's Tsai model (``calibration/View_001.xml``: intrinsics, radial distortion
``kappa1``, extrinsics; :mod:`trajprep.readers.tsai`), millimetres -> metres. Checked against the
MOT/TrajNet world coordinates of S2L1 (an independent annotation): median 0.16 m apart.

Rate: 7 fps (the PETS 2009 video; OpenTraj's loader and MOT's ``seqinfo`` use 7 too; the walking
speeds confirm it). 0.4 s is 2.8 video frames, so each track is resampled linearly onto the
multiples of 0.4 s inside its annotated span, never extrapolated and never across a missing frame:
a track with a missing frame is cut there into pieces, each its own agent, ``agent_id = object id *
1000 + piece``. As the track convention (docs/data-layout.md) has it, ``time_s = frame / native_fps``
exactly with integer frames: the store counts time in units of 1/35 s (``native_fps`` 35, ``frame``
= 5 x the video frame; a stored row every 14 units): the scene metadata (``frame_clock``,
``video_fps``, ``resampling``, ``agent_id``) says so.

Pixels: ``px, py`` are the ground point in View_001 pixels (interpolated like the metres). There is
no scene image (``reference.jpg`` is an illustration: a 512x387 picture of S2L1 frame 84 with
boxes and trails drawn on it) and no homography (the radial distortion makes the image-to-ground
map no homography), so pixel corpus variants are refused; ``plot scene`` draws View_001 pixels.

``source_line``: the line of the ``<box>`` element of the sample at or before the row's instant.

Split ``pets2009-sequences`` (fold ``pets2009``): by sequence (:data:`SPLIT_SEQUENCES`), each a
separate recording with its own person ids.
"""

from __future__ import annotations

import xml.parsers.expat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from trajprep.errors import DataRootError, InputFormatError, SplitError, TrajprepError
from trajprep.readers.base import Reader, ReaderOptions, SceneRecord, SplitPart, SplitSpec, Tracks, check_points, existing_inputs
from trajprep.readers.resample import cut_metadata, frame_clock, resample_clock, resampling_metadata
from trajprep.readers.text import MAX_FRAME, number_problem, read_bytes
from trajprep.readers.tsai import TsaiCamera, check_xml_declaration, load_tsai_xml

if TYPE_CHECKING:
    from trajprep.store import TrackStore

BASE = Path("opentraj") / "PETS-2009" / "data"
CALIBRATION = "View_001.xml"
SEQUENCES = ("S1L1-1", "S1L1-2", "S1L2-1", "S1L2-2", "S2L1", "S2L2", "S2L3", "S3MF1")
VIDEO_FPS = 7.0
CLOCK_SCALE = 5                      # store frame units per video frame: 1/35 s
FRAME_CLOCK_HZ = VIDEO_FPS * CLOCK_SCALE
GRID_STEP = 14                       # 0.4 s in 1/35 s units
CLOCK = frame_clock(VIDEO_FPS, 0.4)  # the track convention's clock: 35 Hz, 14 ticks a step

# Phases by sequence: S2L1 (the standard tracking sequence, sparse) and S2L3 (dense) are tested, S1L2
# (high density) validates, the rest trains: about 6:2:2 of the 2.5 Hz rows of the full files.
SPLIT_SEQUENCES: dict[str, tuple[str, ...]] = {
    "train": ("S1L1-1", "S1L1-2", "S2L2", "S3MF1"),
    "val": ("S1L2-1", "S1L2-2"),
    "test": ("S2L1", "S2L3"),
}


def annotation_path(data_root: Path, sequence: str, cropped: bool) -> Path:
    return data_root / BASE / "annotations" / f"PETS2009-{sequence}{'-cropped' if cropped else ''}.xml"


@dataclass(frozen=True)
class Boxes:
    """One annotation file's boxes in file order."""

    frames: np.ndarray   # video frame numbers
    objects: np.ndarray  # object ids
    boxes: np.ndarray    # (N, 4) xc, yc, w, h
    lines: np.ndarray    # line of each <box>

    @property
    def ground_pixels(self) -> np.ndarray:
        """The bottom centre of each box, ``(xc, yc + h/2)``."""
        return np.stack([self.boxes[:, 0], self.boxes[:, 1] + self.boxes[:, 3] / 2], axis=1)


class _Parse:
    """expat handlers for ``dataset/frame/objectlist/object/box`` (line numbers from the parser)."""

    _PARENT = {"dataset": None, "frame": "dataset", "objectlist": "frame", "object": "objectlist", "box": "object"}

    def __init__(self, path: Path, parser: xml.parsers.expat.XMLParserType) -> None:
        self.path, self.parser = path, parser
        self.stack: list[str] = []
        self.frame: int | None = None
        self.last_frame = -1
        self.object: int | None = None
        self.object_boxes = 0
        self.seen: set[int] = set()
        self.rows: list[tuple[int, int, float, float, float, float, int]] = []

    def fail(self, value: object, problem: str) -> None:
        raise InputFormatError(self.path, self.parser.CurrentLineNumber, value, problem)

    def integer(self, tag: str, attrs: dict[str, str], key: str) -> int:
        token = attrs.get(key)
        if token is None:
            self.fail(f"<{tag}>", f"missing attribute {key!r}")
        assert token is not None
        if not (token.isascii() and token.isdigit()) or int(token) > MAX_FRAME:
            self.fail(token, f"<{tag} {key}=...> must be an integer in 0..{MAX_FRAME}")
        return int(token)

    def start(self, tag: str, attrs: dict[str, str]) -> None:
        parent = self.stack[-1] if self.stack else None
        if tag not in self._PARENT or self._PARENT[tag] != parent:
            self.fail(f"<{tag}>", f"unexpected element inside <{parent}>" if parent else "expected a <dataset> root element")
        self.stack.append(tag)
        if tag == "frame":
            frame = self.integer(tag, attrs, "number")
            if frame <= self.last_frame:
                self.fail(frame, f"frame number not above the previous one ({self.last_frame})")
            self.frame, self.last_frame = frame, frame
            self.seen = set()
        elif tag == "object":
            self.object = self.integer(tag, attrs, "id")
            if self.object in self.seen:
                self.fail(self.object, "object id listed twice in one frame")
            self.seen.add(self.object)
            self.object_boxes = 0
        elif tag == "box":
            self.object_boxes += 1
            if self.object_boxes > 1:
                self.fail("<box>", "a second <box> in one <object>")
            values = []
            for key in ("xc", "yc", "w", "h"):
                token = attrs.get(key)
                if token is None:
                    self.fail("<box>", f"missing attribute {key!r}")
                assert token is not None
                problem = number_problem(token)
                if problem is not None:
                    self.fail(token, f"<box {key}=...>: {problem}")
                values.append(float(token))
            if values[3] < 0 or values[2] < 0:
                self.fail(f"w={values[2]} h={values[3]}", "negative box size")
            assert self.frame is not None and self.object is not None
            self.rows.append((self.frame, self.object, *values, self.parser.CurrentLineNumber))

    def end(self, tag: str) -> None:
        if tag == "object" and self.object_boxes == 0:
            self.fail(f"object {self.object}", "<object> without a <box>")
        self.stack.pop()

    def text(self, data: str) -> None:
        if data.strip():
            self.fail(data.strip()[:40], "unexpected text")


def read_boxes(path: Path) -> Boxes:
    """One PETS annotation file (typed errors name the file, the line and the value)."""
    data = read_bytes(path, "PETS 2009 annotation")
    check_xml_declaration(path, data)
    # UTF-8 whatever the declaration says (checked above): pyexpat would look any other name up in
    # Python's codecs and fail with LookupError, ValueError or UnicodeError
    parser = xml.parsers.expat.ParserCreate(encoding="utf-8")
    handlers = _Parse(path, parser)
    parser.StartElementHandler = handlers.start
    parser.EndElementHandler = handlers.end
    parser.CharacterDataHandler = handlers.text

    def no_doctype(*_: object) -> None:  # no entities, no external references: nothing to expand
        handlers.fail("<!DOCTYPE>", "document type declarations are not accepted")

    parser.StartDoctypeDeclHandler = no_doctype
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise InputFormatError(path, exc.lineno, xml.parsers.expat.ErrorString(exc.code), "invalid XML") from exc
    if not handlers.rows:
        raise InputFormatError(path, None, "", "no <box> in the file")
    rows = np.array([r[:6] for r in handlers.rows], dtype=np.float64)
    lines = np.array([r[6] for r in handlers.rows], dtype=np.int64)
    return Boxes(rows[:, 0].astype(np.int64), rows[:, 1].astype(np.int64), rows[:, 2:6], lines)


def ground_metres(camera: TsaiCamera, pixels: np.ndarray, *, path: Path, lines: np.ndarray, max_abs: float) -> np.ndarray:
    """Ground points (N, 2), metres, of View_001 pixels; a point whose ray misses the ground in front
    of the camera (above the horizon) or lands beyond ``max_abs`` is an error naming its line."""
    metres = camera.image_to_ground(pixels) / 1000.0
    check_points(path, lines, metres, max_abs, "box bottom through the Tsai model of View_001", source=pixels)
    return metres


def pets_sequence_parts(store: TrackStore, fold: str, phase: str) -> list[SplitPart]:
    """Split ``pets2009-sequences``: the phase's sequences (:data:`SPLIT_SEQUENCES`), each whole."""
    if fold != "pets2009":
        raise SplitError(f"pets2009-sequences has one fold, 'pets2009' (got {fold!r})")
    if phase not in SPLIT_SEQUENCES:
        raise SplitError(f"pets2009-sequences has phases train, val, test (got {phase!r})")
    stored = set(store.scenes_table().filter(pl.col("dataset") == "pets2009")["scene"].to_list())
    missing = [s for s in SPLIT_SEQUENCES[phase] if s not in stored]
    if missing:
        raise SplitError(f"pets2009-sequences {phase}: sequences {missing} are not in the store")
    return [SplitPart("pets2009", s, "all") for s in SPLIT_SEQUENCES[phase]]


@dataclass(frozen=True)
class Pets2009Options(ReaderOptions):
    cropped: bool = False  # read the -cropped files (targets inside the tracking area only)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.cropped, bool):
            raise TrajprepError(f"Pets2009Options.cropped must be a bool, not {self.cropped!r}")


class Pets2009Reader(Reader):
    """Eight PETS 2009 sequences of View_001, ground metres through the Tsai model, at 2.5 Hz."""

    name = "pets2009"
    Options = Pets2009Options
    options: Pets2009Options
    splits = (
        SplitSpec(
            "pets2009-sequences", "pets2009", ("pets2009",), ("train", "val", "test"), pets_sequence_parts,
            "PETS 2009 by sequence: train S1L1-1/2, S2L2, S3MF1; val S1L2-1/2; test S2L1, S2L3",
        ),
    )

    def _files(self, data_root: Path) -> list[Path]:
        if not (data_root / BASE).is_dir():
            raise DataRootError(f"{data_root / BASE}: missing (the PETS 2009 folder; see docs/data-layout.md)")
        return [annotation_path(data_root, s, self.options.cropped) for s in SEQUENCES]

    def inputs(self, data_root: Path) -> list[Path]:
        return existing_inputs([*self._files(data_root), data_root / BASE / "calibration" / CALIBRATION])

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks]]:
        files = self._files(data_root)
        calibration = data_root / BASE / "calibration" / CALIBRATION
        existing_inputs([calibration], "Tsai calibration")
        camera, wh = load_tsai_xml(calibration)
        bound = self.options.max_abs_coordinate
        for sequence, path in zip(SEQUENCES, files):
            boxes = read_boxes(path)
            check_points(path, boxes.lines, boxes.boxes[:, :2], bound, "box centre")
            pixels = boxes.ground_pixels
            metres = ground_metres(camera, pixels, path=path, lines=boxes.lines, max_abs=bound)
            order = np.lexsort((boxes.frames, boxes.objects))
            objects, grid, values, lines, piece = resample_clock(
                boxes.objects[order], boxes.frames[order], np.hstack([metres, pixels])[order], boxes.lines[order], CLOCK, max_gap_frames=1, path=path
            )
            metadata = {
                "sequence": sequence,
                "cropped": self.options.cropped,
                "video_fps": VIDEO_FPS,
                "frame_clock_hz": FRAME_CLOCK_HZ,
                "video_frame": f"frame / {CLOCK_SCALE} (grid instants can fall between video frames)",
                "annotated_frames": [int(boxes.frames.min()), int(boxes.frames.max())],
                "ground_point": "box bottom centre (xc, yc + h/2) through the Tsai model of calibration/View_001.xml onto z = 0, mm / 1000",
                "calibration": str(calibration.relative_to(data_root)),
                "resampling": resampling_metadata("linear", 1.0 / VIDEO_FPS, GRID_STEP / FRAME_CLOCK_HZ, 1.0 / VIDEO_FPS, boxes.frames.size, grid.size),
                "frame_clock": CLOCK.metadata(),
                **cut_metadata(objects, piece),
                "source_line": "line of the <box> of the sample at or before the row's instant",
            }
            record = SceneRecord(sequence, "all", path, FRAME_CLOCK_HZ, GRID_STEP, "m", image_wh=wh, metadata=metadata)
            yield record, Tracks(grid, objects, values[:, :2], values[:, 2:], lines)
