"""The reader contract: what every dataset reader is, takes and returns.

A reader is one :class:`Reader` subclass (one module in :mod:`trajprep.readers`, listed in
:data:`trajprep.readers.READERS`) with

- ``name``: the dataset name (command line, store, manifest);
- ``Options``: its own frozen options dataclass, extending :class:`ReaderOptions` (the bounds every
  reader checks); the store manifest records each dataset's options, so changing one re-ingests only it;
- ``inputs(data_root) -> list[Path]``: every file ``read`` will open (hashed into the manifest; an
  unchanged set makes a re-run a no-op);
- ``scenes(data_root)``: one ``(SceneRecord, Tracks | None)`` per scene file, in store order;
  :meth:`Reader.read` makes them the store's tables (:class:`SourceTables`);
- ``splits``: the named splits of its dataset (:class:`SplitSpec`), which :func:`trajprep.splits.get_split` finds.
"""

from __future__ import annotations

import contextlib
import json
import math
import struct
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
import polars as pl

from trajprep.arrays import lexsort_unless_sorted
from trajprep.errors import InputFormatError, TrajprepError
from trajprep.geometry import apply_homography
from trajprep.readers.text import MAX_ABS_COORDINATE, check_readable, parse_numeric_table
from trajprep.schema import SCENE_SCHEMA, TRACK_SCHEMA, conform

# Scene images are checked against this many pixels (width * height, from the header) before anything
# decodes them: the real ones are at most 2.2 megapixels. It is below Pillow's own decompression-bomb
# limit (2 * Image.MAX_IMAGE_PIXELS = 179 MP), so trajprep's check, with its message, comes first.
MAX_IMAGE_PIXELS = 150_000_000

# float32 (the corpus stages' type) overflows at 3.4e38; products of coordinates must stay finite.
_LARGEST_COORDINATE_BOUND = 1e30


@dataclass(frozen=True)
class ReaderOptions:
    """Options every reader has; a reader's ``Options`` extends this with its own fields."""

    # |x|, |y| in metres or pixels, as read and after every homography: beyond is an input error
    max_abs_coordinate: float = MAX_ABS_COORDINATE
    max_image_pixels: int = MAX_IMAGE_PIXELS  # width * height of a scene image, read from its header

    def __post_init__(self) -> None:
        bound, pixels, cls = self.max_abs_coordinate, self.max_image_pixels, type(self).__name__
        if not (isinstance(bound, (int, float)) and not isinstance(bound, bool) and math.isfinite(bound) and 0 < bound <= _LARGEST_COORDINATE_BOUND):
            raise TrajprepError(f"{cls}.max_abs_coordinate must be a number in (0, {_LARGEST_COORDINATE_BOUND:g}], not {bound!r}")
        if not (isinstance(pixels, int) and not isinstance(pixels, bool) and pixels > 0):
            raise TrajprepError(f"{cls}.max_image_pixels must be a positive integer, not {pixels!r}")


@dataclass(frozen=True)
class SceneRecord:
    """One row of the scene table as a reader knows it (``Reader.read`` adds dataset, rows and agents).

    ``source_file`` and ``image_path`` are paths under the data root (stored relative to it).
    """

    scene: str
    subset: str
    source_file: Path
    native_fps: float
    frame_step: int
    units: str  # what the source coordinates are: "m" or "px"
    homography: np.ndarray | None = None  # image pixels -> metres
    image_path: Path | None = None
    image_group: str | None = None  # scenes filmed by one camera share an image group
    image_wh: tuple[int, int] | None = None
    metadata: Mapping[str, object] = field(default_factory=dict)

    def row(self, dataset: str, data_root: Path, tracks: pl.DataFrame | None) -> dict[str, object]:
        """The scene-table row (:data:`~trajprep.schema.SCENE_SCHEMA`); rows and agents counted in ``tracks``."""
        wh = self.image_wh
        return {
            "dataset": dataset,
            "scene": self.scene,
            "subset": self.subset,
            "source_file": str(self.source_file.relative_to(data_root)),
            "native_fps": float(self.native_fps),
            "frame_step": int(self.frame_step),
            "units": self.units,
            "homography": None if self.homography is None else [float(v) for v in np.asarray(self.homography).ravel()],
            "image_path": None if self.image_path is None else str(self.image_path.relative_to(data_root)),
            "image_group": self.image_group,
            "image_width": None if wh is None else int(wh[0]),
            "image_height": None if wh is None else int(wh[1]),
            "metadata": json.dumps(dict(self.metadata), sort_keys=True),
            "rows": 0 if tracks is None else tracks.height,
            "agents": 0 if tracks is None else tracks["agent_id"].n_unique(),
        }


@dataclass(frozen=True)
class Tracks:
    """The rows of one scene file as arrays (``Reader.read`` makes them the store's track table)."""

    frames: np.ndarray
    agents: np.ndarray
    metres: np.ndarray | None  # (N, 2); None: unknown
    pixels: np.ndarray | None  # (N, 2); None: unknown
    lines: np.ndarray          # the 1-based line of each row in its source file
    agent_class: str | np.ndarray | pl.Series = "pedestrian"
    generated: bool | np.ndarray = False

    def table(self, dataset: str, record: SceneRecord) -> pl.DataFrame:
        """Track rows in the store schema; ``time_s = frame / native_fps`` (the track convention)."""
        n = len(self.frames)
        # Unknown coordinates are nulls in the store, never NaN: an unknown pair is all nulls, a NaN is
        # filled only in a column that has one (no NaN table to fill, no second copy of the columns)
        coords: dict[str, np.ndarray | pl.Series] = {}
        for names, values in ((("x", "y"), self.metres), (("px", "py"), self.pixels)):
            array = None if values is None else np.asarray(values, dtype=np.float64)
            for i, name in enumerate(names):
                if array is None:
                    coords[name] = pl.repeat(None, n, dtype=pl.Float64, eager=True)
                else:
                    column = array[:, i]
                    coords[name] = pl.Series(name, column).fill_nan(None) if np.isnan(column).any() else column
        return pl.DataFrame(
            {
                "dataset": dataset,
                "scene": record.scene,
                "subset": record.subset,
                "frame": np.asarray(self.frames, dtype=np.int64),
                "time_s": np.asarray(self.frames, dtype=np.float64) / record.native_fps,
                "agent_id": np.asarray(self.agents, dtype=np.int64),
                "agent_class": self.agent_class,
                **coords,
                "generated": self.generated,
                "source_line": np.asarray(self.lines, dtype=np.int64),
            }
        )


@dataclass(frozen=True)
class TrackParts:
    """One scene's rows as consecutive parts, in store order (agent ranges, each part's rows in
    (agent_id, frame) order, no agent in two parts): what a reader yields for a scene too big to hold
    at once (the spec reader's big files, docs/out-of-core.md). The scene's record is complete when it
    is yielded; ingest writes the parts one by one (``Reader.read`` concatenates them)."""

    parts: Iterable[Tracks]


@dataclass
class SourceTables:
    """The tracks and scenes one reader produced (columns conformed to the store schema)."""

    tracks: pl.DataFrame
    scenes: pl.DataFrame

    def __post_init__(self) -> None:
        self.tracks = conform(self.tracks, TRACK_SCHEMA)
        self.scenes = conform(self.scenes, SCENE_SCHEMA)


@dataclass(frozen=True)
class SplitPart:
    """Rows of one stored scene file, optionally restricted to ``frame_min <= frame < frame_max`` and
    to the agents ``agent_min <= agent_id < agent_max`` (a split by pedestrian)."""

    dataset: str
    scene: str
    subset: str
    frame_min: int | None = None
    frame_max: int | None = None
    agent_min: int | None = None
    agent_max: int | None = None

    @property
    def by_agent(self) -> bool:
        return self.agent_min is not None or self.agent_max is not None

    def select(self, tracks: pl.DataFrame) -> pl.DataFrame:
        if self.frame_min is not None:
            tracks = tracks.filter(pl.col("frame") >= self.frame_min)
        if self.frame_max is not None:
            tracks = tracks.filter(pl.col("frame") < self.frame_max)
        if self.agent_min is not None:
            tracks = tracks.filter(pl.col("agent_id") >= self.agent_min)
        if self.agent_max is not None:
            tracks = tracks.filter(pl.col("agent_id") < self.agent_max)
        return tracks

    def describe(self) -> dict[str, object]:
        """The part as manifests and export keys record it (the agent bounds only where set, so the
        entries of frame-only splits stay what they were).

        >>> SplitPart("gcs", "grand_central", "all", agent_min=10148).describe()
        {'dataset': 'gcs', 'scene': 'grand_central', 'subset': 'all', 'frame_min': None, 'frame_max': None, 'agent_min': 10148, 'agent_max': None}
        >>> SplitPart("eth", "biwi_eth", "all").describe()
        {'dataset': 'eth', 'scene': 'biwi_eth', 'subset': 'all', 'frame_min': None, 'frame_max': None}
        """
        described = asdict(self)
        if not self.by_agent:
            del described["agent_min"], described["agent_max"]
        return described


@dataclass(frozen=True)
class SplitSpec:
    """A named split of one dataset: ``parts(store, fold, phase)`` lists the fold's phase, in order."""

    name: str
    dataset: str
    folds: tuple[str, ...]
    phases: tuple[str, ...]
    parts: Callable[[Any, str, str], list[SplitPart]]  # (TrackStore, fold, phase): the store imports this module
    description: str


class Reader(ABC):
    """One dataset's reader (see the module docstring); an instance reads with one set of options."""

    name: ClassVar[str]
    Options: ClassVar[type[ReaderOptions]] = ReaderOptions
    splits: ClassVar[tuple[SplitSpec, ...]] = ()

    def __init__(self, options: ReaderOptions | None = None, **changes: Any) -> None:
        """Read with ``options`` (default: ``Options()``), with the fields in ``changes`` replaced."""
        options = self.Options() if options is None else options
        if type(options) is not self.Options:  # a subclass would record fields the reader does not read
            raise TrajprepError(f"{self.name}: options must be {self.Options.__name__}, not {type(options).__name__}")
        self.options = replace(options, **changes) if changes else options

    @abstractmethod
    def inputs(self, data_root: Path) -> list[Path]:
        """Every file ``read`` opens, sorted (:func:`existing_inputs`)."""

    # True: ``scenes`` yields (scene, subset) strictly ascending, each scene's rows in store order, so
    # ingest writes the tracks file scene by scene (bounded memory); ingest checks it and, where it
    # does not hold, reads the dataset again whole. False (most built-in readers yield their scenes in
    # file order): the whole table is sorted and written, as always (their stores' bytes stay).
    scenes_in_store_order: ClassVar[bool] = False

    def in_store_order(self, data_root: Path) -> bool:
        """Whether ``scenes`` yields store order for this data (ingest then writes scene by scene):
        :attr:`scenes_in_store_order`, unless the reader knows better for the data at hand."""
        return self.scenes_in_store_order

    @abstractmethod
    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks | TrackParts | None]]:
        """Each scene file's record and rows (None: a scene without rows; :class:`TrackParts`: rows
        in parts), in store order."""

    def read(self, data_root: Path) -> SourceTables:
        """The track and scene tables of every scene ``scenes`` yields."""
        tracks: list[pl.DataFrame] = []
        rows: list[dict[str, object]] = []
        # closed on an error too: a reader's generator may hold a spill directory to remove
        with contextlib.closing(self.scenes(data_root)) as scenes:
            for record, source in scenes:
                if isinstance(source, TrackParts):
                    tables = [part.table(self.name, record) for part in source.parts]
                    for part in tables:
                        check_track_convention(part, record)
                    # one chunk, as a scene's table from one Tracks is (the parquet pages follow chunks)
                    table = pl.concat(tables, how="vertical_relaxed", rechunk=True) if tables else None
                else:
                    table = None if source is None else source.table(self.name, record)
                    if table is not None:
                        check_track_convention(table, record)
                tracks.extend([] if table is None else [table])
                rows.append(record.row(self.name, data_root, table))
        return SourceTables(pl.concat(tracks, how="vertical_relaxed"), scenes_frame(rows))

    def recorded_options(self) -> dict[str, object]:
        """The options as the manifest records (and ``ingest`` compares) them: the reader's own fields
        first, named ``<dataset>_<field>`` (``gcs_max_frame``), then the shared ones, as stores always had."""
        shared = [f.name for f in fields(ReaderOptions)]
        prefix = self.name.replace("-", "_") + "_"
        own = {prefix + f.name: getattr(self.options, f.name) for f in fields(self.options) if f.name not in shared}
        return {**own, **{name: getattr(self.options, name) for name in shared}}


@dataclass(frozen=True)
class IngestOptions:
    """What ``ingest`` reads each dataset with: reader options by dataset name (a dataset not named
    is read with its reader's defaults)."""

    datasets: Mapping[str, ReaderOptions] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "datasets", MappingProxyType(dict(self.datasets)))  # frozen means frozen


def check_track_convention(tracks: pl.DataFrame, record: SceneRecord) -> None:
    """Refuse a scene whose rows break the track convention (docs/data-layout.md): two consecutive
    rows of one agent id exactly ``frame_step`` frames apart, so that no agent has a gap (a reader
    cuts such a track into pieces, each its own agent id). An :class:`InputFormatError` names the
    source file, the later row's line and the two frames."""
    if tracks.height < 2:
        return
    frames = tracks["frame"].to_numpy()
    agents = tracks["agent_id"].to_numpy()
    order = lexsort_unless_sorted(frames, agents)
    f, a = frames[order], agents[order]
    same = a[1:] == a[:-1]
    bad = np.flatnonzero(same & (f[1:] - f[:-1] != record.frame_step))
    if bad.size:
        i = int(bad[0])
        line = int(tracks["source_line"].to_numpy()[order][i + 1])
        raise InputFormatError(
            record.source_file, line, f"agent {int(a[i])}: frame {int(f[i])} then {int(f[i + 1])}",
            f"two rows of one agent {int(f[i + 1] - f[i])} frames apart, not one step ({record.frame_step}): "
            "a gap inside one track must be cut into pieces with their own agent ids (docs/data-layout.md, the track convention)",
        )


def scene_row(*, dataset: str, rows: int, agents: int, source_file: str, image_path: str | None, **record: Any) -> dict[str, object]:
    """A scene-table row from :class:`SceneRecord`'s fields, paths given as stored (to build a store by hand)."""
    image = None if image_path is None else Path(image_path)
    row = SceneRecord(source_file=Path(source_file), image_path=image, **record).row(dataset, Path(), None)
    return {**row, "rows": int(rows), "agents": int(agents)}


def scenes_frame(rows: list[dict[str, object]]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=SCENE_SCHEMA)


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
            path, None, f"{width}x{height}", f"image of {width * height:,} pixels exceeds the limit of {max_pixels:,} (ReaderOptions.max_image_pixels)"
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
    problem = "non-finite" if not np.isfinite(points[i]).all() else f"beyond ±{max_abs:g} (ReaderOptions.max_abs_coordinate)"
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


def existing_inputs(files: Iterable[Path], what: str = "input file") -> list[Path]:
    """``files`` sorted, raising :class:`MissingInputError` for the first one that does not exist and
    :class:`~trajprep.errors.UnreadableInputError` for one that cannot be read (a directory, no
    permission), so ``ingest`` fails with a typed error before hashing."""
    ordered = sorted(set(files))
    for path in ordered:
        check_readable(path, what)
    return ordered
