"""The dataset spec: a dataset described in one TOML file instead of a :class:`~trajprep.readers.base.Reader` subclass.

:func:`load_spec` reads and checks a spec file; :func:`parse_spec` checks a spec already parsed (the
dict a store manifest records). Every key, its meaning and its default is in docs/own-data.md. A
problem is a :class:`SpecError` naming the spec file and the key (one line, exit status 2 from the CLI).

TOML, not YAML: ``tomllib`` is in the standard library (no dependency for reading), TOML has no
implicit typing (YAML 1.1 reads ``no`` as false and ``1:30`` as 90; a scene called ``NO`` or a column
``010`` would silently change meaning), and its tables map one to one onto the spec's sections.

>>> spec = parse_spec({"name": "toy", "files": [{"glob": "toy/*.csv"}], "frame_rate": 25,
...                    "format": {"delimiter": "comma", "header": True},
...                    "columns": {"frame": "f", "agent": "id", "x": "x", "y": "y"}}, "toy.toml")
>>> spec.name, spec.format.delimiter, spec.columns.frame, spec.scene_settings(spec.files[0], "walk").frame_rate
('toy', 'comma', 'f', 25.0)
>>> [spec.split_name(s.name) for s in spec.splits]  # the default split
['toy-time']
>>> parse_spec({"name": "toy", "files": [{"glob": "*.csv"}], "frame_rat": 25}, "toy.toml")
Traceback (most recent call last):
...
trajprep.readers.spec.SpecError: toy.toml: frame_rat: unknown key (did you mean 'frame_rate'?)
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from trajprep.errors import TrajprepError
from trajprep.readers.text import MAX_FRAME

# The store's sampling step: every stage downstream works on 2.5 Hz tracks (the paper's 8 + 12 steps).
STEP_S = 0.4
DEFAULT_MAX_GAP_S = 2 * STEP_S  # never bridge more than two output steps

UNITS_TO_METRES: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UNITS = (*UNITS_TO_METRES, "px")
DELIMITERS: dict[str, str | None] = {"whitespace": None, "comma": ",", "tab": "\t", "semicolon": ";"}
FORMATS = ("text", "parquet", "ndjson")
ON_MISSING = ("error", "drop", "predict")
RESAMPLE_METHODS = ("auto", "none", "subsample", "linear")
DIRECTIONS = ("image_to_world", "world_to_image")
SPLIT_KINDS = ("scenes", "time", "agents", "leave-one-scene-out")
PHASES = ("train", "val", "test")
DEFAULT_RATIOS = (0.6, 0.2, 0.2)
NAME = re.compile(r"[a-z0-9][a-z0-9_-]{0,63}")
# Bounds that keep frame and millisecond arithmetic in int64 (MAX_FRAME frames at this rate are
# still 100 s; no camera here is faster than 100 fps).
MAX_FRAME_RATE = 1e6
MAX_GAP_S = 1e7

# Settings a files entry or a [scenes.NAME] table may override (most specific wins: scene, files, top).
SCENE_SETTINGS = ("frame_rate", "frame_step", "units", "scale", "homography", "axes", "image", "image_group", "resample", "caption")
TOP_KEYS = ("name", "description", "files", "format", "columns", "keep_classes", "scenes", "captions", "splits", *SCENE_SETTINGS)
# A caption goes into every context prompt of its scene (the paper's are one sentence of ~60 characters).
MAX_CAPTION_CHARS = 1000
FILES_KEYS = ("glob", "exclude", "subset", "scene_pattern", *SCENE_SETTINGS)
FORMAT_KEYS = ("type", "delimiter", "header", "comment", "missing", "on_missing")
COLUMN_KEYS = ("frame", "time", "agent", "x", "y", "class", "scene")
AXES_KEYS = ("swap", "flip_x", "flip_y")
RESAMPLE_KEYS = ("method", "max_gap_s")
HOMOGRAPHY_KEYS = ("matrix", "file", "direction")
SPLIT_KEYS = {
    "scenes": ("kind", "description", "folds", *PHASES),
    "time": ("kind", "description", "ratios"),
    "agents": ("kind", "description", "ratios"),
    "leave-one-scene-out": ("kind", "description"),
}


class SpecError(TrajprepError):
    """A dataset spec that cannot be used: names the spec file and the key.

    >>> str(SpecError("my.toml", "format.delimiter", "must be one of whitespace, comma, tab, semicolon"))
    'my.toml: format.delimiter: must be one of whitespace, comma, tab, semicolon'
    """

    def __init__(self, path: Path | str, key: str, problem: str) -> None:
        self.path, self.key, self.problem = str(path), key, problem
        super().__init__(f"{path}: {key}: {problem}" if key else f"{path}: {problem}")


@dataclass(frozen=True)
class FormatSpec:
    type: str = "text"
    delimiter: str = "whitespace"
    header: bool = False
    comment: str | None = None
    missing: tuple[str, ...] = ()
    on_missing: str = "error"


@dataclass(frozen=True)
class ColumnSpec:
    """Where each field is: a 1-based position (text without a header) or a column name."""

    agent: int | str
    x: int | str
    y: int | str
    frame: int | str | None = None
    time: int | str | None = None
    agent_class: int | str | None = None
    scene: int | str | None = None

    def named(self) -> dict[str, int | str]:
        """The fields given, by role (``class`` for the class column)."""
        roles = {"frame": self.frame, "time": self.time, "agent": self.agent, "x": self.x, "y": self.y, "class": self.agent_class, "scene": self.scene}
        return {k: v for k, v in roles.items() if v is not None}


@dataclass(frozen=True)
class FilesSpec:
    """One ``[[files]]`` entry: a glob under the data root and what its files' scenes are."""

    index: int
    glob: str
    exclude: tuple[str, ...] = ()
    subset: str = "all"
    scene_pattern: str | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)  # the overrides it gives (SCENE_SETTINGS)

    def scene_name(self, stem: str) -> str | None:
        """The scene a file of this stem holds (None: the stem does not match ``scene_pattern``)."""
        if self.scene_pattern is None:
            return stem
        m = re.fullmatch(self.scene_pattern, stem)
        return None if m is None else (m.group(1) if m.groups() else m.group(0))


@dataclass(frozen=True)
class Homography:
    """A 3x3 matrix (inline) or a file of one (``{scene}`` in it is the scene name), and its direction."""

    direction: str
    matrix: np.ndarray | None = None
    file: str | None = None


@dataclass(frozen=True)
class SceneSettings:
    """The settings of one scene (top level, then its files entry, then its ``[scenes.NAME]`` table)."""

    frame_rate: float | None
    frame_step: int | None
    units: str
    scale: float | None
    homography: Homography | None
    swap: bool
    flip_x: bool
    flip_y: bool
    image: str | None
    image_group: str | None
    method: str
    max_gap_s: float
    caption: str | None = None   # the scene's caption in the user's words (stripped)

    def axis_matrix(self) -> np.ndarray | None:
        """The 3x3 map of the axis swap/flip applied to metres (None: identity)."""
        if not (self.swap or self.flip_x or self.flip_y):
            return None
        a = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) if self.swap else np.eye(3)
        return np.diag([-1.0 if self.flip_x else 1.0, -1.0 if self.flip_y else 1.0, 1.0]) @ a


@dataclass(frozen=True)
class SplitDef:
    """One ``[splits.NAME]`` table; ``folds``: fold -> phase -> scene entries (``scenes`` kind)."""

    name: str
    kind: str
    description: str
    ratios: tuple[float, float, float] = DEFAULT_RATIOS
    folds: Mapping[str, Mapping[str, tuple[str, ...]]] = field(default_factory=dict)


@dataclass(frozen=True)
class DatasetSpec:
    """A checked spec. ``raw`` is the TOML as parsed (what the store manifest records), ``sha256``
    the spec file's digest (of its bytes; of the canonical JSON of ``raw`` when it has no file)."""

    name: str
    description: str
    path: str
    sha256: str
    raw: Mapping[str, Any]
    files: tuple[FilesSpec, ...]
    format: FormatSpec
    columns: ColumnSpec
    keep_classes: tuple[str, ...] | None
    settings: Mapping[str, Any]                    # the top level's SCENE_SETTINGS
    scenes: Mapping[str, Mapping[str, Any]]        # [scenes.NAME] overrides
    splits: tuple[SplitDef, ...]
    captions: Mapping[str, str] = field(default_factory=dict)  # [captions]: image group (or scene) -> caption

    def scene_caption(self, files: FilesSpec, scene: str, group: str) -> tuple[str, str] | None:
        """The caption of ``scene`` (image group ``group``: its own name when it has none) and the key
        that gives it: its ``[scenes.NAME]`` table, then ``[captions]``, then its files entry, then the
        top level (most specific first)."""
        own = self.scenes.get(scene, {}).get("caption")
        if own is not None:
            return own.strip(), f"scenes.{scene}.caption"
        if group in self.captions:
            return self.captions[group], f"captions.{group}"
        if "caption" in files.settings:
            return files.settings["caption"].strip(), f"files[{files.index}].caption"
        if "caption" in self.settings:
            return self.settings["caption"].strip(), "caption"
        return None

    def scene_settings(self, files: FilesSpec, scene: str) -> SceneSettings:
        """The settings of ``scene`` read through ``files`` (checked at parse time for every combination)."""
        return _resolve(self.path, {**self.settings, **files.settings, **self.scenes.get(scene, {})}, f"files[{files.index}]")

    def split_name(self, split: str) -> str:
        """The registered name of one of its splits: ``<dataset>-<split>`` (as ``gcs-time``)."""
        return f"{self.name}-{split}"

    def recorded(self) -> dict[str, object]:
        """What the store manifest records of the spec (all a later command needs to rebuild it)."""
        return {"path": self.path, "sha256": self.sha256, "parsed": json.loads(json.dumps(self.raw))}


def load_spec(path: Path | str) -> DatasetSpec:
    """Read and check the spec file at ``path`` (TOML)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SpecError(path, "", f"cannot read the spec ({exc.strerror or exc})") from None
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SpecError(path, "", f"not a TOML file ({exc})") from None
    return parse_spec(raw, str(path.resolve()), sha256=hashlib.sha256(data).hexdigest())


def parse_spec(raw: Mapping[str, Any], path: str | Path = "<spec>", *, sha256: str | None = None) -> DatasetSpec:
    """Check a parsed spec (``raw``: TOML tables as dicts) and return it typed; ``path`` names it in errors."""
    p = str(path)
    if not isinstance(raw, Mapping):
        raise SpecError(p, "", "a spec is a table of keys")
    _known(p, "", raw, TOP_KEYS)
    _jsonable(p, "", raw)
    name = _require(p, raw, "name", "")
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise SpecError(p, "name", f"must be 1-64 lowercase letters, digits, '-' or '_', starting with a letter or digit (got {name!r})")
    description = _string(p, "description", raw.get("description", ""))
    fmt = _format(p, raw.get("format", {}))
    columns = _columns(p, fmt, raw.get("columns"))
    keep = raw.get("keep_classes")
    if keep is not None:
        if columns.agent_class is None:
            raise SpecError(p, "keep_classes", "needs a class column (columns.class)")
        keep = tuple(_string_list(p, "keep_classes", keep, nonempty=True))
    top = _settings(p, "", raw)
    files_raw = _require(p, raw, "files", "")
    if not isinstance(files_raw, list) or not files_raw:
        raise SpecError(p, "files", "must be a list of one or more [[files]] tables")
    files = tuple(_files(p, i, entry) for i, entry in enumerate(files_raw))
    scenes_raw = raw.get("scenes", {})
    if not isinstance(scenes_raw, Mapping):
        raise SpecError(p, "scenes", "must be a table of [scenes.NAME] tables")
    scenes: dict[str, dict[str, Any]] = {}
    for scene, table in scenes_raw.items():
        if not isinstance(table, Mapping):
            raise SpecError(p, f"scenes.{scene}", "must be a table of settings")
        _known(p, f"scenes.{scene}.", table, SCENE_SETTINGS)
        scenes[scene] = _settings(p, f"scenes.{scene}.", table)
    # every combination a scene can be read with, checked now (not half-way through an ingest)
    for entry in files:
        for extra in [{}, *scenes.values()]:
            merged = {**top, **entry.settings, **extra}
            _resolve(p, merged, f"files[{entry.index}]")
            if columns.time is None and merged.get("frame_rate") is None:
                raise SpecError(p, "frame_rate", "missing required key (a frame column needs the frame rate; or give columns.time in seconds)")
    splits = _splits(p, raw.get("splits"), name)
    captions_raw = raw.get("captions", {})
    if not isinstance(captions_raw, Mapping):
        raise SpecError(p, "captions", 'must be a table of image group (or scene) = "caption"')
    captions = {str(group): _caption(p, f"captions.{group}", text) for group, text in captions_raw.items()}
    digest = sha256 or hashlib.sha256(json.dumps(raw, sort_keys=True).encode()).hexdigest()
    return DatasetSpec(name, description, p, digest, raw, files, fmt, columns, keep, top, scenes, splits, captions)


def _caption(p: str, key: str, value: Any) -> str:
    """A caption: one line of text, not empty, at most MAX_CAPTION_CHARS (returned stripped)."""
    text = _string(p, key, value, nonempty=True).strip()
    if not text:
        raise SpecError(p, key, "an empty caption")
    if any(ord(c) < 32 or ord(c) == 127 or c in "\u2028\u2029\x85" for c in text):
        raise SpecError(p, key, "a caption is one line of text (it has a line break or another control character)")
    if len(text) > MAX_CAPTION_CHARS:
        raise SpecError(p, key, f"a caption of {len(text):,} characters (at most {MAX_CAPTION_CHARS:,})")
    return text


# ---------------------------------------------------------------- pieces


def _known(p: str, prefix: str, table: Mapping[str, Any], keys: tuple[str, ...]) -> None:
    for key in table:
        if key not in keys:
            near = difflib.get_close_matches(str(key), keys, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]!r}?)" if near else f" (known: {', '.join(keys)})"
            raise SpecError(p, f"{prefix}{key}", f"unknown key{hint}")


def _jsonable(p: str, key: str, value: Any) -> None:
    """TOML dates and times have no meaning in a spec (and the manifest records it as JSON)."""
    if isinstance(value, Mapping):
        for k, v in value.items():
            _jsonable(p, f"{key}.{k}" if key else str(k), v)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _jsonable(p, f"{key}[{i}]", v)
    elif not isinstance(value, (str, int, float, bool)):
        raise SpecError(p, key, f"unsupported value {value!r} (strings, numbers, booleans, lists, tables)")


def _require(p: str, table: Mapping[str, Any], key: str, prefix: str) -> Any:
    if key not in table:
        raise SpecError(p, f"{prefix}{key}", "missing required key")
    return table[key]


def _string(p: str, key: str, value: Any, *, nonempty: bool = False) -> str:
    if not isinstance(value, str) or (nonempty and not value):
        raise SpecError(p, key, f"must be a{' non-empty' if nonempty else ''} string (got {value!r})")
    return value


def _string_list(p: str, key: str, value: Any, *, nonempty: bool = False) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or (nonempty and not value):
        raise SpecError(p, key, f"must be a list of strings (got {value!r})")
    return value


def _bool(p: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise SpecError(p, key, f"must be true or false (got {value!r})")
    return value


def _number(p: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(p, key, f"must be a finite number (got {value!r})")
    return float(value)


def _choice(p: str, key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise SpecError(p, key, f"must be one of {', '.join(choices)} (got {value!r})")
    return value


def _format(p: str, table: Any) -> FormatSpec:
    if not isinstance(table, Mapping):
        raise SpecError(p, "format", "must be a table")
    _known(p, "format.", table, FORMAT_KEYS)
    kind = _choice(p, "format.type", table.get("type", "text"), FORMATS)
    delimiter = _choice(p, "format.delimiter", table.get("delimiter", "whitespace"), tuple(DELIMITERS))
    header = _bool(p, "format.header", table.get("header", False))
    comment = table.get("comment")
    if comment is not None:
        comment = _string(p, "format.comment", comment, nonempty=True)
    missing = tuple(_string_list(p, "format.missing", table.get("missing", [])))
    on_missing = _choice(p, "format.on_missing", table.get("on_missing", "error"), ON_MISSING)
    if kind != "text":
        for key in ("delimiter", "header", "comment"):
            if key in table:
                raise SpecError(p, f"format.{key}", f"only for format.type = 'text' (this spec reads {kind})")
    if delimiter == "whitespace" and "" in missing:
        raise SpecError(p, "format.missing", "an empty field cannot be told apart from a separator in whitespace-delimited text")
    return FormatSpec(kind, delimiter, header, comment, missing, on_missing)


def _columns(p: str, fmt: FormatSpec, table: Any) -> ColumnSpec:
    if fmt.type == "ndjson":
        if table is not None:
            raise SpecError(p, "columns", "TrajNet++ ndjson defines its own fields (frame, agent, x, y): no columns table")
        return ColumnSpec(agent="p", x="x", y="y", frame="f")
    if table is None:
        raise SpecError(p, "columns", "missing required key")
    if not isinstance(table, Mapping):
        raise SpecError(p, "columns", "must be a table")
    _known(p, "columns.", table, COLUMN_KEYS)
    positional = fmt.type == "text" and not fmt.header
    for role in ("agent", "x", "y"):
        _require(p, table, role, "columns.")
    if ("frame" in table) == ("time" in table):
        raise SpecError(p, "columns.frame", "give exactly one of columns.frame (frame numbers) and columns.time (seconds)")
    seen: dict[object, str] = {}
    for role, where in table.items():
        key = f"columns.{role}"
        if positional:
            if isinstance(where, bool) or not isinstance(where, int) or where < 1:
                raise SpecError(p, key, f"must be a 1-based column number: the file has no header row (got {where!r})")
        elif not isinstance(where, str) or not where:
            raise SpecError(p, key, f"must be a column name (got {where!r})")
        if where in seen:
            raise SpecError(p, key, f"column {where!r} is already columns.{seen[where]}")
        seen[where] = role
    return ColumnSpec(
        agent=table["agent"], x=table["x"], y=table["y"], frame=table.get("frame"), time=table.get("time"),
        agent_class=table.get("class"), scene=table.get("scene"),
    )


def _settings(p: str, prefix: str, table: Mapping[str, Any]) -> dict[str, Any]:
    """The SCENE_SETTINGS of one level, each checked alone (combinations in :func:`_resolve`)."""
    out: dict[str, Any] = {}
    for key in SCENE_SETTINGS:
        if key not in table:
            continue
        value, k = table[key], f"{prefix}{key}"
        if key == "frame_rate":
            if _number(p, k, value) <= 0:
                raise SpecError(p, k, f"must be > 0 frames per second (got {value!r})")
            if value > MAX_FRAME_RATE:
                raise SpecError(p, k, f"must be at most {MAX_FRAME_RATE:g} frames per second (got {value!r})")
        elif key == "frame_step":
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_FRAME:
                raise SpecError(p, k, f"must be a whole number of frames in 1..{MAX_FRAME} (got {value!r})")
        elif key == "units":
            _choice(p, k, value, UNITS)
        elif key == "scale":
            if _number(p, k, value) <= 0:
                raise SpecError(p, k, f"must be > 0 metres per pixel (got {value!r})")
        elif key == "homography":
            value = _homography(p, k, value)
        elif key == "axes":
            if not isinstance(value, Mapping):
                raise SpecError(p, k, "must be a table {swap, flip_x, flip_y}")
            _known(p, f"{k}.", value, AXES_KEYS)
            for a, v in value.items():
                _bool(p, f"{k}.{a}", v)
        elif key in ("image", "image_group"):
            _string(p, k, value, nonempty=True)
        elif key == "caption":
            _caption(p, k, value)
        elif key == "resample":
            if not isinstance(value, Mapping):
                raise SpecError(p, k, "must be a table {method, max_gap_s}")
            _known(p, f"{k}.", value, RESAMPLE_KEYS)
            _choice(p, f"{k}.method", value.get("method", "auto"), RESAMPLE_METHODS)
            if "max_gap_s" in value and not 0 < _number(p, f"{k}.max_gap_s", value["max_gap_s"]) <= MAX_GAP_S:
                raise SpecError(p, f"{k}.max_gap_s", f"must be in (0, {MAX_GAP_S:g}] seconds (got {value['max_gap_s']!r})")
        out[key] = value
    return out


def _homography(p: str, key: str, value: Any) -> Homography:
    if not isinstance(value, Mapping):
        raise SpecError(p, key, "must be a table {matrix = [[...], [...], [...]] or file = \"...\", direction = \"image_to_world\" | \"world_to_image\"}")
    _known(p, f"{key}.", value, HOMOGRAPHY_KEYS)
    direction = _choice(p, f"{key}.direction", _require(p, value, "direction", f"{key}."), DIRECTIONS)
    if ("matrix" in value) == ("file" in value):
        raise SpecError(p, key, "give exactly one of matrix (inline) and file")
    if "file" in value:
        return Homography(direction, file=_string(p, f"{key}.file", value["file"], nonempty=True))
    return Homography(direction, matrix=check_matrix(p, f"{key}.matrix", value["matrix"]))


def check_matrix(p: str, key: str, value: Any) -> np.ndarray:
    """A 3x3 finite, non-singular homography from nested lists (or an array)."""
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SpecError(p, key, "homography must be 3 rows of 3 numbers") from None
    if m.shape != (3, 3) or (isinstance(value, list) and any(isinstance(v, bool) for row in value if isinstance(row, list) for v in row)):
        raise SpecError(p, key, f"homography must be 3 rows of 3 numbers (got shape {'x'.join(map(str, m.shape)) or 'scalar'})")
    if not np.isfinite(m).all():
        raise SpecError(p, key, "homography has a non-finite value")
    if abs(np.linalg.det(m)) < 1e-15 or np.linalg.cond(m) > 1e15:
        raise SpecError(p, key, "homography is singular")
    return m


def _resolve(p: str, merged: Mapping[str, Any], where: str) -> SceneSettings:
    units = merged.get("units", "m")
    scale, h = merged.get("scale"), merged.get("homography")
    if scale is not None and h is not None:
        raise SpecError(p, "scale", f"give a scale or a homography, not both ({where})")
    if scale is not None and units != "px":
        raise SpecError(p, "scale", f"metres per pixel: only with units = 'px' (units is {units!r}; {where})")
    if units == "px" and scale is None and h is None:
        raise SpecError(p, "units", f"'px' needs a scale (metres per pixel) or a homography to make metres ({where})")
    axes = merged.get("axes", {})
    resample = merged.get("resample", {})
    rate = merged.get("frame_rate")
    return SceneSettings(
        frame_rate=None if rate is None else float(rate),
        frame_step=merged.get("frame_step"),
        units=units,
        scale=None if scale is None else float(scale),
        homography=h,
        swap=axes.get("swap", False),
        flip_x=axes.get("flip_x", False),
        flip_y=axes.get("flip_y", False),
        image=merged.get("image"),
        image_group=merged.get("image_group"),
        method=resample.get("method", "auto"),
        max_gap_s=float(resample.get("max_gap_s", DEFAULT_MAX_GAP_S)),
        caption=None if merged.get("caption") is None else merged["caption"].strip(),
    )


def _files(p: str, i: int, entry: Any) -> FilesSpec:
    prefix = f"files[{i}]."
    if not isinstance(entry, Mapping):
        raise SpecError(p, f"files[{i}]", "must be a table (glob = ...)")
    _known(p, prefix, entry, FILES_KEYS)
    glob = _string(p, f"{prefix}glob", _require(p, entry, "glob", prefix), nonempty=True)
    if Path(glob).is_absolute() or ".." in Path(glob).parts:
        raise SpecError(p, f"{prefix}glob", f"must be relative to the data root, without '..' (got {glob!r})")
    exclude = tuple(_string_list(p, f"{prefix}exclude", entry.get("exclude", [])))
    subset = _string(p, f"{prefix}subset", entry.get("subset", "all"), nonempty=True)
    pattern = entry.get("scene_pattern")
    if pattern is not None:
        _string(p, f"{prefix}scene_pattern", pattern, nonempty=True)
        try:
            compiled = re.compile(pattern)
        except re.error as exc:
            raise SpecError(p, f"{prefix}scene_pattern", f"not a regular expression ({exc})") from None
        if compiled.groups > 1:
            raise SpecError(p, f"{prefix}scene_pattern", "at most one group (the scene name)")
    return FilesSpec(i, glob, exclude, subset, pattern, _settings(p, prefix, entry))


def _ratios(p: str, key: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise SpecError(p, key, f"must be three numbers (train, val, test) (got {value!r})")
    r = tuple(_number(p, key, v) for v in value)
    if min(r) < 0 or abs(sum(r) - 1.0) > 1e-9 or r[0] == 0:
        raise SpecError(p, key, f"must be non-negative, sum to 1, with a train share (got {value!r})")
    return r  # type: ignore[return-value]


def _splits(p: str, table: Any, dataset: str) -> tuple[SplitDef, ...]:
    if table is None:  # the default: one fold cut 6:2:2 by time (works for any data, one scene too)
        return (SplitDef("time", "time", "6:2:2 by time in each scene (the default split: the spec names none)"),)
    if not isinstance(table, Mapping) or not table:
        raise SpecError(p, "splits", "must be a table of one or more [splits.NAME] tables")
    out = []
    for name, split in table.items():
        key = f"splits.{name}"
        if not NAME.fullmatch(name):
            raise SpecError(p, key, "a split name is lowercase letters, digits, '-' or '_'")
        if not isinstance(split, Mapping):
            raise SpecError(p, key, "must be a table (kind = ...)")
        kind = _choice(p, f"{key}.kind", _require(p, split, "kind", f"{key}."), SPLIT_KINDS)
        _known(p, f"{key}.", split, SPLIT_KEYS[kind])
        description = _string(p, f"{key}.description", split.get("description", f"{kind} split of {dataset}"))
        if kind in ("time", "agents"):
            out.append(SplitDef(name, kind, description, _ratios(p, f"{key}.ratios", split.get("ratios", list(DEFAULT_RATIOS)))))
        elif kind == "leave-one-scene-out":
            out.append(SplitDef(name, kind, description))
        else:
            folds_raw = split.get("folds")
            direct = {ph: split[ph] for ph in PHASES if ph in split}
            if (folds_raw is None) == (not direct):
                raise SpecError(p, key, "give the phases' scene lists (train = [...], test = [...]) or folds (folds.NAME.train = [...]), one of them")
            folds_raw = {name: direct} if folds_raw is None else folds_raw
            if not isinstance(folds_raw, Mapping) or not folds_raw:
                raise SpecError(p, f"{key}.folds", "must be a table of folds")
            folds: dict[str, dict[str, tuple[str, ...]]] = {}
            phases: tuple[str, ...] | None = None
            for fold, lists in folds_raw.items():
                fkey = f"{key}.folds.{fold}" if "folds" in split else key
                if not isinstance(lists, Mapping):
                    raise SpecError(p, fkey, "must be a table of phase = [scenes]")
                _known(p, f"{fkey}.", lists, PHASES)
                these = tuple(ph for ph in PHASES if ph in lists)
                if not these:
                    raise SpecError(p, fkey, "names no phase (train, val, test)")
                if phases is not None and these != phases:
                    raise SpecError(p, fkey, f"every fold has the same phases ({', '.join(phases)})")
                phases = these
                folds[fold] = {ph: tuple(_string_list(p, f"{fkey}.{ph}", lists[ph], nonempty=True)) for ph in these}
            out.append(SplitDef(name, kind, description, folds=folds))
    return tuple(out)
