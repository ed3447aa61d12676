"""Stanford Drone Dataset, official raw annotations: ``sdd/annotations/<scene>/video<k>/annotations.txt``.

Each line: ``track xmin ymin xmax ymax frame lost occluded generated "label"`` (pixels of the
reference image, 30 fps, one line per track and frame). The reader takes box centres, keeps the
frames on the 2.5 Hz grid (``frame % 12 == 0``), drops ``lost`` boxes (outside the view), keeps
``generated`` ones (interpolated by the annotation tool; nearly all of them) with the ``generated``
flag set, and cuts a track where it has a gap on that grid (a lost stretch), because the windows
stage treats an agent's rows as one continuous walk.

Agent ids: ``agent_id = track * 1000 + piece`` where ``piece`` counts the pieces of a track from 0
in frame order; ``agent_id // 1000`` is the original track id (the track convention of
docs/data-layout.md, :func:`~trajprep.readers.resample.cut_tracks`). (A track cannot have 1000 pieces in
under 24,000 frames; longer videos with that many gaps are refused rather than renumbered.)

Scene names are ``<scene>_<k>`` (``gates_2``), the TrajNet file names. Metres are pixels times the
per-video scale: the ``Ratio`` of the version-A row of ``sdd/H_SDD.txt`` (the TrajNet table), else
``sdd/estimated_scales.yaml`` (OpenTraj); the scene metadata says which.

Only 10 of the 60 videos have annotations here, but the caption stage wants every reference image:
the other 50 get a scene row too, with ``rows = 0`` and ``metadata.annotated = false`` (their
``source_file`` is the reference image), so the store lists every SDD image with its scale.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from trajprep.errors import DataRootError, InputFormatError, MissingInputError
from trajprep.readers.base import Reader, ReaderOptions, SceneRecord, Tracks, check_points, existing_inputs, image_size
from trajprep.readers.resample import PIECE_ID_STRIDE, cut_metadata, cut_tracks
from trajprep.readers.text import (
    MAX_ABS_COORDINATE,
    check_frame_range,
    check_track_order,
    integer_column,
    parse_labelled_table,
    check_whitespace,
    parse_number,
    read_text,
    split_rows,
)

BASE = Path("sdd")
FPS = 30.0
ID_STRIDE = PIECE_ID_STRIDE

LABELS: dict[str, str] = {
    "Pedestrian": "pedestrian",
    "Biker": "biker",
    "Skater": "skater",
    "Cart": "cart",
    "Car": "car",
    "Bus": "bus",
}

# re.ASCII: \d would otherwise match Unicode digits (and int() would take them).
# fullmatch, not match: "$" would also take a trailing newline.
_VIDEO = re.compile(r"video(\d+)", re.ASCII)
_H_FILE = re.compile(r"(\w+)_(\d+)\.jpg", re.ASCII)
# Scales are metres per pixel: ~0.02-0.05 here; anything not in (0, 1e6) is malformed.
MAX_SCALE = 1e6


@dataclass(frozen=True)
class Scale:
    """Metres per pixel of one video and where it came from."""

    metres_per_pixel: float
    source: str              # "H_SDD.txt" or "estimated_scales.yaml"
    certainty: float | None  # estimated_scales.yaml's certainty (None for H_SDD)

    def homography(self) -> np.ndarray:
        return np.diag([self.metres_per_pixel, self.metres_per_pixel, 1.0])

    def metadata(self) -> dict[str, object]:
        return {"scale": self.metres_per_pixel, "scale_source": self.source, "scale_certainty": self.certainty}


def scene_name(scene: str, video: int) -> str:
    return f"{scene}_{video}"


def h_sdd_ratios(path: Path) -> dict[tuple[str, int], float]:
    """(scene, video) -> ``Ratio`` of the version-A row of the TrajNet ``H_SDD.txt`` table."""
    text = read_text(path, "SDD scale table")
    check_whitespace(path, text)
    lines = text.split("\n")
    if not lines or lines[0].split("\t")[0].strip() != "File":
        raise InputFormatError(path, 1, lines[0] if lines else "", "expected the header 'File\\tDataset\\t...\\tRatio'")
    header = lines[0].split("\t")
    if len(header) < 5 or header[-1].strip() != "Ratio" or header[3].strip() != "Version":
        raise InputFormatError(path, 1, lines[0], "expected columns ... Version ... Ratio")
    rows, numbers = split_rows(path, "\n".join(["", *lines[1:]]), len(header))
    ratios: dict[tuple[str, int], float] = {}
    for parts, number in zip(rows, numbers.tolist()):
        m = _H_FILE.fullmatch(parts[0])
        if not m:
            raise InputFormatError(path, number, parts[0], "expected an image name '<scene>_<k>.jpg'")
        if parts[3] not in ("A", "B"):
            raise InputFormatError(path, number, parts[3], "version must be A or B")
        ratio = parse_number(path, number, parts[-1])
        if not 0 < ratio < MAX_SCALE:
            raise InputFormatError(path, number, parts[-1], f"ratio must be a positive number below {MAX_SCALE:g}")
        key = (m.group(1), int(m.group(2)))
        if parts[3] == "A":
            if key in ratios:
                raise InputFormatError(path, number, parts[0], "two version-A rows for one video")
            ratios[key] = ratio
    if not rows:
        raise InputFormatError(path, None, "", "no data rows below the header (empty table)")
    return ratios


_YAML_NULLS = ("", "~", "null", "Null", "NULL")


def estimated_scales(path: Path) -> dict[tuple[str, int], tuple[float, float | None]]:
    """(scene, video) -> (scale, certainty) of OpenTraj's ``estimated_scales.yaml``.

    Read as a YAML node tree (not constructed), so numbers are checked as written: a plain ASCII
    decimal (YAML 1.1 would take '0.0_4' or '.inf'), never a quoted string; errors name the line.
    """
    import yaml

    text = read_text(path, "SDD estimated scales")
    check_whitespace(path, text)  # YAML would also break lines at a lone CR, NEL or U+2028
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputFormatError(path, None if mark is None else mark.line + 1, str(exc).splitlines()[0], "invalid YAML") from exc

    def line(node: yaml.Node) -> int:
        return node.start_mark.line + 1

    def number(node: yaml.Node | None, what: str) -> float | None:
        if node is None or isinstance(node, yaml.ScalarNode) and node.style is None and node.value in _YAML_NULLS:
            return None
        if not isinstance(node, yaml.ScalarNode) or node.style is not None:
            shown = node.value if isinstance(node, yaml.ScalarNode) else node.id
            raise InputFormatError(path, line(node), shown, f"{what} must be a plain number (not a string, list or mapping)")
        return parse_number(path, line(node), node.value)

    expected = "expected a mapping scene -> video -> {scale, certainty}"
    if not isinstance(root, yaml.MappingNode):
        raise InputFormatError(path, None if root is None else line(root), "" if root is None else root.id, expected)
    out: dict[tuple[str, int], tuple[float, float | None]] = {}
    scenes: set[str] = set()
    for scene_node, videos in root.value:
        scene = scene_node.value if isinstance(scene_node, yaml.ScalarNode) else None
        if scene is None or not isinstance(videos, yaml.MappingNode):
            raise InputFormatError(path, line(scene_node), scene, "expected a mapping of videos under the scene")
        if scene in scenes:  # YAML would silently keep the last one
            raise InputFormatError(path, line(scene_node), scene, "scene listed twice")
        scenes.add(scene)
        for video_node, entry in videos.value:
            m = _VIDEO.fullmatch(video_node.value) if isinstance(video_node, yaml.ScalarNode) else None
            fields = {k.value: v for k, v in entry.value if isinstance(k, yaml.ScalarNode)} if isinstance(entry, yaml.MappingNode) else {}
            scale = number(fields.get("scale"), "scale")
            certainty = number(fields.get("certainty"), "certainty")
            if m is None or scale is None or not 0 < scale < MAX_SCALE or not (certainty is None or abs(certainty) < 1e6):
                raise InputFormatError(
                    path, line(video_node), f"{scene}/{video_node.value}", "expected videoK: {scale: positive number, certainty: number}"
                )
            key = (scene, int(m.group(1)))
            if key in out:
                raise InputFormatError(path, line(video_node), f"{scene}/{video_node.value}", "video listed twice")
            out[key] = (scale, certainty)
    if not out:
        raise InputFormatError(path, None, "", "no scales (empty file)")
    return out


def load_scales(data_root: Path) -> dict[tuple[str, int], Scale]:
    """Scale of every video: H_SDD's version-A ratio where it has one, else the estimated scale."""
    ratios = h_sdd_ratios(data_root / BASE / "H_SDD.txt")
    estimated = estimated_scales(data_root / BASE / "estimated_scales.yaml")
    scales = {key: Scale(value, "estimated_scales.yaml", certainty) for key, (value, certainty) in estimated.items()}
    scales.update({key: Scale(value, "H_SDD.txt", None) for key, value in ratios.items()})
    return scales


def video_scale(data_root: Path, scales: dict[tuple[str, int], Scale], scene: str, video: int) -> Scale:
    if (scene, video) not in scales:
        raise MissingInputError(
            data_root / BASE / "H_SDD.txt", f"scale of {scene}/video{video} (in neither H_SDD.txt nor estimated_scales.yaml)"
        )
    return scales[(scene, video)]


def reference_image(data_root: Path, scene: str, video: int) -> Path:
    return data_root / BASE / "reference" / scene / f"video{video}" / "reference.jpg"


def videos(data_root: Path, folder: str) -> list[tuple[str, int]]:
    """(scene, video) of every ``<folder>/<scene>/video<k>/`` directory, sorted by scene then k."""
    base = data_root / BASE / folder
    if not base.is_dir():
        raise DataRootError(f"{base}: missing (see docs/data-layout.md)")
    found = []
    for scene_dir in base.iterdir():
        if not scene_dir.is_dir():
            continue
        for video_dir in scene_dir.iterdir():
            m = _VIDEO.fullmatch(video_dir.name)
            if video_dir.is_dir() and m:
                found.append((scene_dir.name, int(m.group(1))))
    return sorted(found)


@dataclass(frozen=True)
class Annotations:
    """Validated rows of one ``annotations.txt`` (all rows, file order)."""

    track: np.ndarray       # int64
    box: np.ndarray         # float64 (N, 4): xmin ymin xmax ymax
    frame: np.ndarray       # int64
    lost: np.ndarray        # bool
    occluded: np.ndarray    # bool
    generated: np.ndarray   # bool
    agent_class: np.ndarray  # object (lower-case class)
    lines: np.ndarray       # int64


def parse_annotations(path: Path, *, max_abs: float = MAX_ABS_COORDINATE) -> Annotations:
    """Validated rows of one ``annotations.txt``: accepted numbers, at least one row, integral fields,
    box corners within ``max_abs`` pixels, flags 0/1, known labels, no duplicated or backwards rows."""
    values, labels, lines = parse_labelled_table(path, 10, integral_cols=tuple(range(9)), bounded_cols=(1, 2, 3, 4), max_abs=max_abs)
    bad = np.flatnonzero((values[:, 0] < 0) | (values[:, 0] >= 10**12))
    if bad.size:
        raise InputFormatError(path, int(lines[bad[0]]), f"{values[bad[0], 0]:g}", "track id outside 0..10^12")
    track = values[:, 0].astype(np.int64)
    frame = integer_column(path, values, lines, 5, "frame")
    check_frame_range(path, frame, lines)
    for col, name in ((6, "lost"), (7, "occluded"), (8, "generated")):
        bad = np.flatnonzero((values[:, col] != 0) & (values[:, col] != 1))
        if bad.size:
            raise InputFormatError(path, int(lines[bad[0]]), f"{values[bad[0], col]:g}", f"{name} flag must be 0 or 1")
    box = values[:, 1:5]
    bad = np.flatnonzero((box[:, 0] > box[:, 2]) | (box[:, 1] > box[:, 3]))
    if bad.size:
        raise InputFormatError(path, int(lines[bad[0]]), box[bad[0]].tolist(), "box with xmin > xmax or ymin > ymax")
    names, inverse = np.unique(labels.astype(str), return_inverse=True)
    classes = []
    for i, quoted in enumerate(names):
        label = quoted[1:-1] if len(quoted) >= 2 and quoted[0] == quoted[-1] == '"' else quoted
        if label not in LABELS:
            row = int(np.flatnonzero(inverse == i)[0])
            raise InputFormatError(path, int(lines[row]), quoted, f"unknown SDD label (known: {', '.join(LABELS)})")
        classes.append(LABELS[label])
    check_track_order(path, frame, track, lines)
    return Annotations(
        track=track,
        box=box,
        frame=frame,
        lost=values[:, 6] == 1,
        occluded=values[:, 7] == 1,
        generated=values[:, 8] == 1,
        agent_class=np.asarray(classes, dtype=object)[inverse] if len(lines) else np.zeros(0, dtype=object),
        lines=lines,
    )


def scaled_metres(path: Path, pixels: np.ndarray, lines: np.ndarray, scale: Scale, max_abs: float) -> np.ndarray:
    """Pixels times the video's metres-per-pixel scale, each point checked against ``max_abs``."""
    metres = pixels * scale.metres_per_pixel
    check_points(path, lines, metres, max_abs, f"metres (pixels x scale {scale.metres_per_pixel:g} from {scale.source})", source=pixels)
    return metres


def video_tracks(path: Path, scale: Scale, step: int, max_abs: float = MAX_ABS_COORDINATE) -> tuple[Tracks, dict[str, object]]:
    """Store rows of one annotated video and the facts for its metadata."""
    ann = parse_annotations(path, max_abs=max_abs)
    keep = ~ann.lost & (ann.frame % step == 0)
    order = np.flatnonzero(keep)[np.lexsort((ann.frame[keep], ann.track[keep]))]
    track, frame, lines = ann.track[order], ann.frame[order], ann.lines[order]
    agent, piece = cut_tracks(track, frame, step, path=path, lines=lines)
    box = ann.box[order]
    pixels = np.stack([(box[:, 0] + box[:, 2]) / 2, (box[:, 1] + box[:, 3]) / 2], axis=1)
    classes = ann.agent_class[order]
    metres = scaled_metres(path, pixels, lines, scale, max_abs)
    tracks = Tracks(frame, agent, metres, pixels, lines, pl.Series(classes.tolist(), dtype=pl.Utf8), ann.generated[order])
    facts = {
        "annotated": True,
        "tracks": int(np.unique(ann.track).size),
        **cut_metadata(agent, piece),
        "lost_rows_dropped": int((ann.lost & (ann.frame % step == 0)).sum()),
        "generated_rows": int(ann.generated[order].sum()),
        "class_agents": {c: int(np.unique(agent[classes == c]).size) for c in sorted(set(classes.tolist()))},
    }
    return tracks, facts


@dataclass(frozen=True)
class SddOptions(ReaderOptions):
    frame_step: int = 12  # 30 fps video, one sample every 12 frames = 2.5 Hz


class SddReader(Reader):
    """Box centres of the raw annotations on the 2.5 Hz grid, tracks cut at gaps; every video's image."""

    name = "sdd"
    Options = SddOptions
    options: SddOptions

    def inputs(self, data_root: Path) -> list[Path]:
        files = {data_root / BASE / "H_SDD.txt", data_root / BASE / "estimated_scales.yaml"}
        files |= {data_root / BASE / "annotations" / s / f"video{v}" / "annotations.txt" for s, v in videos(data_root, "annotations")}
        files |= {reference_image(data_root, s, v) for s, v in videos(data_root, "reference")}
        return existing_inputs(files)

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks | None]]:
        step = self.options.frame_step
        scales = load_scales(data_root)
        annotated = set(videos(data_root, "annotations"))
        for scene, video in sorted(annotated | set(videos(data_root, "reference"))):
            scale = video_scale(data_root, scales, scene, video)
            image = reference_image(data_root, scene, video)
            wh = image_size(image, self.options.max_image_pixels)
            tracks, facts, source = None, {"annotated": False}, image  # an image without annotations: a scene without rows
            if (scene, video) in annotated:
                source = data_root / BASE / "annotations" / scene / f"video{video}" / "annotations.txt"
                tracks, facts = video_tracks(source, scale, step, self.options.max_abs_coordinate)
            name = scene_name(scene, video)
            metadata = {**facts, **scale.metadata(), "video": f"{scene}/video{video}"}
            yield SceneRecord(name, "all", source, FPS, step, "px", scale.homography(), image, name, wh, metadata), tracks
        if not annotated:
            raise DataRootError(f"{data_root / BASE / 'annotations'}: no annotations.txt found (see docs/data-layout.md)")
