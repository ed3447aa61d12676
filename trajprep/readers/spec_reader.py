"""The reader of a dataset described by a spec (:mod:`trajprep.readers.spec`): one :class:`Reader`
class per spec, made by :func:`spec_reader`, with the spec's splits as :class:`SplitSpec`\\ s.

A store remembers its spec datasets: ``SpecReader.recorded_options()`` puts the spec (path, sha256,
the parsed TOML) in the store manifest (``datasets.<name>.options.spec``), so that a changed spec
re-ingests that dataset alone and :func:`spec_readers` rebuilds the readers and their splits from a
store without the spec file (``get_split(name, store=store)``, which every stage calls).

What reading does, per scene (a file, or the rows of one value of the scene column):

1. parse the rows (delimited text, parquet or TrajNet++ ndjson), with the readers' typed errors
   (file, line, value); drop rows whose class is not kept; positions written as a missing marker are
   refused, dropped or kept as targets to predict (``format.on_missing``), and counted;
2. resample the source coordinates to the 0.4 s grid (``resample.method``, recorded in the scene's
   ``metadata["resampling"]``): ``none`` when the native step is 0.4 s, ``subsample`` when it divides
   0.4 s, else ``linear`` inside each track, never extrapolating and never across a gap longer than
   ``resample.max_gap_s``; ``time_s`` is exact and ``frame`` counts ticks of the track convention's clock
   (docs/data-layout.md: the native frames where 0.4 s is a whole number of them, else a multiple of
   the rate); a track left with a gap is cut into pieces with their own ids (``track * 1000 + piece``);
3. make metres (units, scale or homography, axis swap/flip) and pixels (through the homography,
   when there is one).
"""

from __future__ import annotations

import csv
import fnmatch
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from dataclasses import replace as dataclass_replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from trajprep.errors import InputFormatError, SplitError, TrajprepError, UnreadableInputError
from trajprep.geometry import apply_homography
from trajprep.readers.base import (
    Reader,
    ReaderOptions,
    SceneRecord,
    SplitPart,
    SplitSpec,
    TrackParts,
    Tracks,
    check_points,
    existing_inputs,
    image_size,
    load_homography_txt,
    map_points,
)
from trajprep.readers.resample import PIECE_ID_SCHEME, cut_metadata, cut_scene_gaps, frame_clock, piece_agent_ids, resample_tracks, track_pieces
from trajprep.readers.spill import AgentRuns
from trajprep.readers.spec import STEP_S, UNITS_TO_METRES, DatasetSpec, FilesSpec, SceneSettings, SpecError, SplitDef, check_matrix, parse_spec
from trajprep.readers.text import (
    MAX_FRAME,
    UTF8_BOM,
    _NOT_NUMERIC_TEXT,
    _fast_path_ok,
    check_frame_range,
    check_readable,
    check_track_order,
    check_whitespace,
    decode_text,
    integer_column,
    read_bytes,
    read_text,
    split_fast,
    split_rows,
    to_numbers,
)

_TOL = 1e-9


@dataclass(frozen=True)
class TimedTracks(Tracks):
    """Tracks whose ``time_s`` is given (exact on the 0.4 s grid) rather than ``frame / fps``."""

    times: np.ndarray | None = None

    def table(self, dataset: str, record: SceneRecord) -> pl.DataFrame:
        table = super().table(dataset, record)
        return table if self.times is None else table.with_columns(pl.Series("time_s", np.asarray(self.times, dtype=np.float64)))


@dataclass
class RawRows:
    """The rows of one file as parsed (before resampling): ``clock`` is frames (int) or seconds."""

    clock: np.ndarray
    agents: np.ndarray
    xy: np.ndarray
    lines: np.ndarray
    classes: np.ndarray | None
    scenes: np.ndarray | None
    missing: int = 0          # rows whose position was a missing marker (dropped or to predict)
    missing_agents: int = 0
    dropped_classes: int = 0

    def take(self, keep: np.ndarray) -> "RawRows":
        pick = lambda a: None if a is None else a[keep]  # noqa: E731
        return RawRows(self.clock[keep], self.agents[keep], self.xy[keep], self.lines[keep], pick(self.classes), pick(self.scenes),
                       self.missing, self.missing_agents, self.dropped_classes)


# ---------------------------------------------------------------- parsing


def _numbers(path: Path, tokens: np.ndarray, lines: np.ndarray, *, integral: bool, bounded: bool, max_abs: float) -> np.ndarray:
    """One column of number tokens as float64 (the readers' checks; a fast path when the tokens allow)."""
    if tokens.size == 0:
        return np.zeros(0)
    careful = not _fast_path_ok("\n".join(tokens.tolist()), _NOT_NUMERIC_TEXT)
    return to_numbers(path, tokens.reshape(-1, 1), lines, 1, (0,) if integral else (), careful=careful,
                      bounded_cols=(0,) if bounded else (), max_abs=max_abs)[:, 0]


def _blank_lines(text: str, comment: str | None, header: bool) -> tuple[str, list[str] | None]:
    """The text with comment lines (and the header row) blanked, line numbers kept; the header's fields."""
    if comment is None and not header:
        return text, None
    lines = text.split("\n")
    head: list[str] | None = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if comment is not None and stripped.startswith(comment):
            lines[i] = ""
        elif header and head is None and stripped:
            head = [stripped]
            lines[i] = ""
    return "\n".join(lines), (head or None)


def _split(path: Path, text: str, delimiter: str | None, fast: bool) -> tuple[np.ndarray, np.ndarray]:
    """(cells (rows, ncols) object array, 1-based lines) of the non-blank lines; every line as many fields.
    ``fast``: the text passed :func:`_fast_path_ok` (its only whitespace is spaces, tabs and newlines)."""
    if delimiter is None:
        if not fast:
            check_whitespace(path, text)
        first = next((line.split() for line in text.split("\n", 64) if line.strip()), None)
        if first is None:
            raise InputFormatError(path, None, "", "no data rows (empty file)")
        ncols = len(first)
        if text.isascii():
            return split_fast(path, text, ncols)
        rows, lines = split_rows(path, text, ncols, careful=False)
        return np.array(rows, dtype=object).reshape(len(rows), ncols), lines
    numbered = [(n, line) for n, line in enumerate(text.split("\n"), start=1) if line.strip()]
    if not numbered:
        raise InputFormatError(path, None, "", "no data rows (empty file)")
    cr = text.find("\r")
    if cr != -1:  # decode_text made CRLFs LFs: this one is alone (the csv module would raise its own error)
        n = text.count("\n", 0, cr) + 1
        raise InputFormatError(path, n, text.split("\n", n)[n - 1].strip(), "carriage return inside a line (line ends are LF or CRLF)")
    rows = list(csv.reader([line for _, line in numbered], delimiter=delimiter))
    ncols = len(rows[0])
    for (n, line), row in zip(numbered, rows):
        if len(row) != ncols:
            raise InputFormatError(path, n, line.strip(), f"expected {ncols} columns, found {len(row)}")
    cells = np.array([[c.strip() for c in row] for row in rows], dtype=object).reshape(len(rows), ncols)
    return cells, np.array([n for n, _ in numbered], dtype=np.int64)


_DELIMITERS: dict[str, str | None] = {"whitespace": None, "comma": ",", "tab": "\t", "semicolon": ";"}


def read_delimited(spec: DatasetSpec, path: Path, max_abs: float) -> RawRows:
    """A delimited text file's rows (``format`` and ``columns`` of ``spec``).

    A comma, tab or semicolon file of plain numbers (no class, scene or missing marker) is parsed by
    Arrow's CSV reader and checked column by column (:func:`_arrow_rows`); anything that check does
    not accept, and every other file, goes through :func:`read_delimited_tokens`, which names the
    file, line and value of an error.
    """
    fmt, cols = spec.format, spec.columns
    delimiter = _DELIMITERS[fmt.delimiter]
    if delimiter is not None and not fmt.missing and "class" not in cols.named() and "scene" not in cols.named():
        rows = _arrow_rows(spec, read_bytes(path), delimiter, max_abs)
        if rows is not None:
            return rows
    return read_delimited_tokens(spec, path, max_abs)


def read_delimited_tokens(spec: DatasetSpec, path: Path, max_abs: float) -> RawRows:
    """:func:`read_delimited` through the token path alone: each line split into cells, every error
    named with its line and value (what the Arrow path falls back to, and what it is tested against)."""
    return _tokens_from_text(spec, path, read_text(path), max_abs)


def _tokens_from_text(spec: DatasetSpec, path: Path, text: str, max_abs: float) -> RawRows:
    """:func:`read_delimited_tokens` of ``text`` (the file's, or a block's with the file's first lines)."""
    fmt, cols = spec.format, spec.columns
    delimiter = _DELIMITERS[fmt.delimiter]
    text, head = _blank_lines(text, fmt.comment, fmt.header)
    if fmt.header:
        if head is None:
            raise InputFormatError(path, None, "", "no header row (format.header = true)")
        names = head[0].split() if delimiter is None else [c.strip() for c in next(csv.reader(head, delimiter=delimiter))]
        index = {}
        for role, name in cols.named().items():
            if name not in names:
                raise SpecError(spec.path, f"columns.{role}", f"{path} has no column {name!r} (its header: {', '.join(names)})")
            index[role] = names.index(name)
    else:
        index = {role: int(pos) - 1 for role, pos in cols.named().items()}
    if not text.strip():
        raise InputFormatError(path, None, "", "no data rows (empty file)")
    # one look at the whole text decides, as for the readers, whether every token is a plain number
    fast = _fast_path_ok(text, _NOT_NUMERIC_TEXT if delimiter is None else re.compile(rf"[^0-9eE.+\- \t\n{re.escape(delimiter)}]"))
    cells, lines = _split(path, text, delimiter, fast)
    if fmt.header and cells.shape[1] != len(names):
        raise InputFormatError(path, int(lines[0]), " ".join(cells[0].tolist()), f"expected {len(names)} columns (the header's), found {cells.shape[1]}")
    if not fmt.header:
        for role, col in index.items():
            if col >= cells.shape[1]:
                raise SpecError(spec.path, f"columns.{role}", f"{path} has {cells.shape[1]} columns, not {col + 1}")
    if fast and not fmt.missing and "class" not in index and "scene" not in index:
        return _numeric_rows(spec, path, cells, index, lines, max_abs)
    return _rows_from_tokens(spec, path, {role: cells[:, col] for role, col in index.items()}, lines, max_abs)


_PREFIX_LINES = 1000  # comment, blank and header lines looked at one by one before the data


def _data_start(data: bytes, comment: str | None, header: bool) -> tuple[int, int, str | None] | None:
    """(byte offset, 1-based line) of the first data line and the header line (stripped), as
    :func:`_blank_lines` sees them in :func:`~trajprep.readers.text.decode_text`'s text; None when the
    data does not start within ``_PREFIX_LINES`` lines or a line before it is no UTF-8 (the token path
    names the error)."""
    pos, line, head = 0, 1, None
    for _ in range(_PREFIX_LINES):
        if pos >= len(data):
            return None
        end = data.find(b"\n", pos)
        end = len(data) if end == -1 else end
        try:
            # strip() drops the CR of a CRLF as decode_text does; a lone CR is stripped as whitespace there too
            stripped = data[pos:end].decode("utf-8").strip()
        except UnicodeDecodeError:
            return None
        if comment is not None and stripped.startswith(comment):
            pass
        elif header and head is None and stripped:
            head = stripped
        elif stripped:
            return pos, line, head
        pos, line = end + 1, line + 1
    return None


def _plain_numbers(data: bytes, start: int, delimiter: str) -> bool:
    """:func:`_fast_path_ok` of the token path on ``data[start:]`` (no copy of it is made): only
    digits, ``eE.+-``, spaces, tabs, newlines and the delimiter (so ASCII, and no CR), and no literal
    that could underflow."""
    allowed = b"0123456789eE.+- \t\n" + delimiter.encode()
    # what is left of the whole file once the allowed bytes are deleted is what is left of its prefix
    if data.translate(None, allowed) != data[:start].translate(None, allowed):
        return False
    if data.find(_ZERO_RUN_BYTES, start) != -1:
        return False
    # a one-byte find is a memchr; the two-byte "e-" is searched for only where there is an exponent
    if data.find(b"e", start) == -1 and data.find(b"E", start) == -1:
        return True
    return _NEG_EXPONENT_3_BYTES.search(data, start) is None


_ZERO_RUN_BYTES = b"0" * 200
_NEG_EXPONENT_3_BYTES = re.compile(rb"[eE]-0*[1-9][0-9]{2}")


def _arrow_rows(spec: DatasetSpec, data: bytes, delimiter: str, max_abs: float,
                start: tuple[int, int, str | None] | None = None, ncols: int | None = None) -> RawRows | None:
    """The rows of a delimited file of plain numbers (``data``: its bytes, BOM removed), parsed by
    Arrow, or None when the token path must look (it raises the error, or takes what this does not:
    quotes, blank-only lines, comments after the data, a header that names no column...).

    The same values as the token path: Arrow's float parser rounds correctly, as ``float()`` does, and
    on the characters allowed here it accepts exactly the tokens :data:`~trajprep.readers.text.NUMBER`
    does, spaces and tabs around them trimmed as the token path's ``strip()`` (tests/test_spec_fast.py);
    every check of :func:`_numeric_rows` runs over the parsed columns.

    ``start``, ``ncols``: for a block of a big file after its first (:meth:`SpecReader._blocks`), the
    block's (0, its first line, the file's header line) and the file's number of columns (a block
    whose rows have another width goes to the token path, which names the line).
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    fmt = spec.format
    start = _data_start(data, fmt.comment, fmt.header) if start is None else start
    if start is None:
        return None
    offset, first_line, head = start
    # the body data[offset:] is read in place (offsets, a buffer slice): a copy of a large file costs
    # as much as the checks
    if data.find(b"\r", offset) != -1:
        # CRLF line ends, as decode_text reads them; a lone CR (refused there) stays and fails the check below
        body = data[offset:]
        if body.count(b"\r") != body.count(b"\r\n"):
            return None
        data, offset = body.replace(b"\r\n", b"\n"), 0
        del body
    if not _plain_numbers(data, offset, delimiter) or (fmt.comment is not None and data.find(fmt.comment.encode(), offset) != -1):
        return None
    first_end = data.find(b"\n", offset)
    width = data.count(delimiter.encode(), offset, len(data) if first_end == -1 else first_end) + 1
    if ncols is not None and width != ncols:
        return None
    ncols = width
    named = spec.columns.named()
    if fmt.header:
        names = [c.strip() for c in next(csv.reader([head], delimiter=delimiter))]
        if len(names) != ncols or any(name not in names for name in named.values()):
            return None
        index = {role: names.index(name) for role, name in named.items()}
    else:
        index = {role: int(pos) - 1 for role, pos in named.items()}
        if any(col >= ncols for col in index.values()):
            return None
    clock_role = "frame" if "frame" in index else "time"
    roles = (clock_role, "agent", "x", "y")
    used = sorted(set(index[r] for r in roles))
    try:
        table = pacsv.read_csv(
            pa.py_buffer(data).slice(offset),
            read_options=pacsv.ReadOptions(use_threads=False, column_names=[f"c{i}" for i in range(ncols)]),
            parse_options=pacsv.ParseOptions(delimiter=delimiter, quote_char=False, double_quote=False, escape_char=False,
                                             newlines_in_values=False, ignore_empty_lines=True),
            convert_options=pacsv.ConvertOptions(include_columns=[f"c{i}" for i in used], column_types={f"c{i}": pa.float64() for i in used},
                                                 null_values=[], strings_can_be_null=False, quoted_strings_can_be_null=False),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None  # a row of another width, a token that is no number...: the token path names it
    n = table.num_rows
    body_lines = data.count(b"\n", offset) + (0 if data.endswith(b"\n") else 1)
    if n == 0:
        return None
    if n == body_lines:  # no empty line: each line a row (the common case, no per-byte pass)
        lines = np.arange(first_line, first_line + n, dtype=np.int64)
    else:
        # the 1-based line of each row: Arrow skips empty lines (a line of spaces is a row, refused above)
        size = len(data) - offset
        newlines = np.flatnonzero(np.frombuffer(data, dtype=np.uint8, offset=offset) == 10)
        ends = np.append(newlines, size) if not data.endswith(b"\n") else newlines
        starts = np.concatenate(([0], newlines[: len(ends) - 1] + 1))
        lines = (np.flatnonzero(ends > starts) + first_line).astype(np.int64)
        if len(lines) != n:
            return None
    del data
    columns = {}
    for role in roles:
        column = table.column(f"c{index[role]}")
        if column.null_count:
            return None
        columns[role] = _float_column(column)
    del table
    clock, agents, x, y = (columns[r] for r in roles)
    if not (np.isfinite(clock).all() and np.isfinite(agents).all()):
        return None
    if ((x > max_abs) | (x < -max_abs) | (y > max_abs) | (y < -max_abs)).any() or not (np.isfinite(x).all() and np.isfinite(y).all()):
        return None
    for column in (clock, agents) if clock_role == "frame" else (agents,):
        if (column != np.round(column)).any() or (np.abs(column) > 2**53).any():
            return None
    if (clock < 0).any() or (clock_role == "frame" and (clock > MAX_FRAME).any()):
        return None
    clock = clock.astype(np.int64) if clock_role == "frame" else clock
    return RawRows(clock, agents.astype(np.int64), np.column_stack([x, y]), lines, None, None)


def _float_column(column: Any) -> np.ndarray:
    """A null-free float64 Arrow column as one writable numpy array (as the token path's arrays are),
    copied from its buffers: ``Array.to_numpy`` would import pandas, a second of a CLI run."""
    out = np.empty(len(column), dtype=np.float64)
    pos = 0
    for chunk in column.chunks:
        n = len(chunk)
        out[pos : pos + n] = np.frombuffer(chunk.buffers()[1], dtype=np.float64, count=n, offset=chunk.offset * 8)
        pos += n
    return out


def _numeric_rows(spec: DatasetSpec, path: Path, cells: np.ndarray, index: dict[str, int], lines: np.ndarray, max_abs: float) -> RawRows:
    """All four fields numbers (the text passed the fast-path check): one conversion, as the readers do."""
    clock_role = "frame" if "frame" in index else "time"
    cols = [index[clock_role], index["agent"], index["x"], index["y"]]
    integral = (0, 1) if clock_role == "frame" else (1,)
    values = to_numbers(path, cells[:, cols], lines, 4, integral, careful=False, bounded_cols=(2, 3), max_abs=max_abs)
    if clock_role == "frame":
        clock = integer_column(path, values, lines, 0, "frame")
        check_frame_range(path, clock, lines)
    else:
        clock = values[:, 0]
        bad = np.flatnonzero(clock < 0)
        if bad.size:
            raise InputFormatError(path, int(lines[bad[0]]), cells[bad[0], cols[0]], "negative time")
    agents = integer_column(path, values, lines, 1, "agent id")
    return RawRows(clock, agents, values[:, 2:4], lines, None, None)


def _rows_from_tokens(spec: DatasetSpec, path: Path, tokens: dict[str, np.ndarray], lines: np.ndarray, max_abs: float) -> RawRows:
    markers = spec.format.missing
    miss = {role: (np.isin(t, markers) if markers else np.zeros(len(t), dtype=bool)) for role, t in tokens.items()}
    for role in ("frame", "time", "agent"):
        if role in miss and miss[role].any():
            i = int(np.flatnonzero(miss[role])[0])
            raise InputFormatError(path, int(lines[i]), tokens[role][i], f"missing value in the {role} column (only positions may be missing)")
    gone = miss["x"] | miss["y"]
    missing_agents = 0
    if gone.any():
        i = int(np.flatnonzero(gone)[0])
        if spec.format.on_missing == "error":
            raise InputFormatError(path, int(lines[i]), f"{tokens['x'][i]} {tokens['y'][i]}", "missing position (format.on_missing = 'error')")
        # the agent ids of the dropped rows, checked like any other id, for the count
        missing_agents = len(np.unique(_numbers(path, tokens["agent"][gone], lines[gone], integral=True, bounded=False, max_abs=max_abs)))
    keep = ~gone
    kept_lines = lines[keep]
    clock_role = "frame" if "frame" in tokens else "time"
    clock = _numbers(path, tokens[clock_role][keep], kept_lines, integral=clock_role == "frame", bounded=False, max_abs=max_abs)
    if clock_role == "frame":
        clock = integer_column(path, clock.reshape(-1, 1), kept_lines, 0, "frame")
        check_frame_range(path, clock, kept_lines)
    else:
        bad = np.flatnonzero(clock < 0)
        if bad.size:
            raise InputFormatError(path, int(kept_lines[bad[0]]), tokens["time"][keep][bad[0]], "negative time")
    agents = integer_column(path, _numbers(path, tokens["agent"][keep], kept_lines, integral=True, bounded=False, max_abs=max_abs).reshape(-1, 1), kept_lines, 0, "agent id")
    x = _numbers(path, tokens["x"][keep], kept_lines, integral=False, bounded=True, max_abs=max_abs)
    y = _numbers(path, tokens["y"][keep], kept_lines, integral=False, bounded=True, max_abs=max_abs)
    classes = None if "class" not in tokens else tokens["class"][keep].astype(str)
    scenes = None if "scene" not in tokens else tokens["scene"][keep].astype(str)
    return RawRows(clock, agents, np.column_stack([x, y]), kept_lines, classes, scenes, int(gone.sum()), missing_agents)


def read_parquet_rows(spec: DatasetSpec, path: Path, max_abs: float) -> RawRows:
    """A parquet file's rows; a row's "line" is its 1-based row number. Nulls are missing values."""
    try:
        schema = pl.read_parquet_schema(path)
    except Exception as exc:  # polars raises its own ComputeError/OSError variants on a bad file
        raise InputFormatError(path, None, path.name, f"unreadable parquet ({exc})") from None
    named = spec.columns.named()
    for role, name in named.items():
        if name not in schema:
            raise SpecError(spec.path, f"columns.{role}", f"{path} has no column {name!r} (its columns: {', '.join(schema)})")
    table = pl.read_parquet(path, columns=list(dict.fromkeys(named.values())))
    lines = np.arange(1, table.height + 1, dtype=np.int64)
    markers = tuple(m for m in spec.format.missing if m != "")
    tokens: dict[str, np.ndarray] = {}
    for role, name in named.items():
        column = table[name]
        if role in ("class", "scene"):
            tokens[role] = column.cast(pl.Utf8).fill_null("").to_numpy().astype(object)
            continue
        # numbers go through the text checks: one rule for what a value is, whatever the container
        as_text = column.cast(pl.Utf8) if column.dtype != pl.Utf8 else column
        null_token = markers[0] if markers else ""
        values = as_text.fill_null(null_token).to_numpy().astype(object)
        if column.dtype.is_float():
            values = np.where(values == "NaN", "nan", values)
        tokens[role] = values
    spec_missing = spec.format
    if not spec_missing.missing and any(table[n].null_count() for n in named.values()):
        role, name = next((r, n) for r, n in named.items() if table[n].null_count())
        i = int(np.flatnonzero(table[name].is_null().to_numpy())[0])
        raise InputFormatError(path, i + 1, None, f"null in column {name!r} (columns.{role}); format.missing names no marker")
    if table.height == 0:
        raise InputFormatError(path, None, "", "no data rows (empty file)")
    return _rows_from_tokens(spec, path, tokens, lines, max_abs)


def read_ndjson_rows(spec: DatasetSpec, path: Path, max_abs: float) -> RawRows:
    """A TrajNet++ ndjson file's track rows, through :func:`trajprep.interchange.trajnetpp.parse_trajnetpp_ndjson`."""
    try:
        from trajprep.interchange.trajnetpp import parse_trajnetpp_ndjson
    except ImportError:
        raise SpecError(spec.path, "format.type", "'ndjson' needs trajprep.interchange.trajnetpp, which this installation lacks") from None
    parsed = parse_trajnetpp_ndjson(path)
    if parsed.has_predictions:
        i = int(np.flatnonzero(parsed.prediction_number >= 0)[0])
        raise InputFormatError(path, int(parsed.lines[i]), "prediction_number", "a TrajNet++ prediction file, not a dataset (track rows with prediction_number)")
    if parsed.num_rows == 0:
        raise InputFormatError(path, None, "", "no track rows")
    xy = np.asarray(parsed.xy, dtype=np.float64).reshape(-1, 2)
    check_points(path, parsed.lines, xy, max_abs, "position")
    # the scene rows are windows over the file's tracks (TrajNet++ reads them so): the file is the scene
    return RawRows(parsed.frames, parsed.agents, xy, parsed.lines, None, None)


READ_FORMAT = {"text": read_delimited, "parquet": read_parquet_rows, "ndjson": read_ndjson_rows}


# ---------------------------------------------------------------- resampling


def _native_step(frames: np.ndarray, agents: np.ndarray, given: int | None, order: np.ndarray | None = None) -> int:
    """Native frames between samples: the spec's ``frame_step``, else the gcd of each track's steps
    (``order``: the rows' (agent, frame) order, if the caller has it)."""
    if given is not None:
        return given
    order = np.lexsort((frames, agents)) if order is None else order
    f, a = frames[order], agents[order]
    steps = (f[1:] - f[:-1])[a[1:] == a[:-1]]
    steps = steps[steps > 0]
    return int(np.gcd.reduce(steps)) if steps.size else 1


def resample_scene(rows: RawRows, s: SceneSettings, clock_is_frame: bool, spec_path: str, key: str,
                   order: np.ndarray | None = None, origin: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any], float, int]:
    """``rows`` on the 0.4 s grid: (arrays frames/times/agents/xy/lines/generated/classes, the record
    of what was done, native fps, frame step). ``order``: the rows' (agent, clock) order when the caller
    has it (``np.lexsort((lines, agents))`` of rows that passed :func:`check_track_order`: the same
    permutation), so that it is not sorted again. ``origin``: the scene's first frame, when ``rows``
    are a part of the scene (``subsample`` keeps the frames on the grid it sets)."""
    given_order = order
    clock, agents, xy, lines, classes = rows.clock, rows.agents, rows.xy, rows.lines, rows.classes
    fps = s.frame_rate
    if clock_is_frame:
        step = _native_step(clock, agents, s.frame_step, given_order)
        native_s = step / fps
    else:
        fps = fps or 1.0 / STEP_S
        step = 1
        order = np.lexsort((clock, agents)) if given_order is None else given_order
        diffs = np.diff(clock[order])[agents[order][1:] == agents[order][:-1]]
        diffs = diffs[diffs > 0]
        native_s = float(diffs.min()) if diffs.size else STEP_S
    ratio = STEP_S / native_s
    method = s.method
    on_grid = clock_is_frame or bool(np.all(np.abs(clock / STEP_S - np.round(clock / STEP_S)) < 1e-6))
    if method == "auto":
        if abs(ratio - 1) < _TOL and on_grid:
            method = "none"
        elif clock_is_frame and ratio > 1 and abs(ratio - round(ratio)) < _TOL:
            method = "subsample"
        elif ratio < 1 - _TOL:
            raise SpecError(spec_path, f"{key}.resample.method", f"the native step ({native_s:g} s) is longer than 0.4 s: "
                            "interpolating would invent samples; set resample.method = 'none' to keep the native grid, or 'linear'")
        else:
            method = "linear"
    if method == "subsample" and not (clock_is_frame and ratio >= 1 - _TOL and abs(ratio - round(ratio)) < _TOL):
        raise SpecError(spec_path, f"{key}.resample.method", f"'subsample' needs a native step ({native_s:g} s) dividing 0.4 s")
    n_in = int(clock.size)
    generated = np.zeros(n_in, dtype=bool)
    times = None
    if method == "none":
        frames = clock if clock_is_frame else np.round(clock * fps).astype(np.int64)
        times = None if clock_is_frame else clock.astype(np.float64)
        frame_step = step if clock_is_frame else max(1, round(STEP_S * fps))
    elif method == "subsample":
        k = int(round(ratio)) * step
        origin = (int(clock.min()) if clock.size else 0) if origin is None else origin
        keep = (clock - origin) % k == 0  # the scene's first frame sets the grid's phase
        frames, agents, xy, lines = clock[keep], agents[keep], xy[keep], lines[keep]
        classes = None if classes is None else classes[keep]
        generated = generated[keep]
        frame_step = k
    else:
        order = np.lexsort((clock, agents)) if given_order is None else given_order  # resample_tracks takes each track's rows in time order
        clock, agents, xy, lines = clock[order], agents[order], xy[order], lines[order]
        classes = None if classes is None else classes[order]
        grid_frames = STEP_S * fps
        if clock_is_frame and abs(grid_frames - round(grid_frames)) < _TOL:
            unit, grid, gap = clock.astype(np.float64), int(round(grid_frames)), s.max_gap_s * fps  # native frames
        else:
            unit = (clock / fps if clock_is_frame else clock) * 1000.0  # milliseconds
            grid, gap = int(round(STEP_S * 1000)), s.max_gap_s * 1000.0
        index = np.arange(n_in, dtype=np.int64)
        agents_out, grid_out, xy_out, left = resample_tracks(agents, unit, xy, index, grid, max_gap=gap)
        generated = grid_out != unit[left]
        if grid == int(round(STEP_S * 1000)) and not (clock_is_frame and abs(grid_frames - round(grid_frames)) < _TOL):
            times = grid_out / 1000.0
            frames = np.round(times * fps).astype(np.int64)
        else:
            frames = grid_out.astype(np.int64)
        agents, xy, lines = agents_out, xy_out, lines[left]
        classes = None if classes is None else classes[left]
        frame_step = max(1, round(grid_frames))
    if times is not None:  # the track convention's clock (docs/data-layout.md): time_s = frame / fps, frames a whole step apart
        clock_ticks = frame_clock(fps)
        frames, fps, frame_step = np.round(times * clock_ticks.hz).astype(np.int64), clock_ticks.hz, clock_ticks.step
    record = {
        "method": method, "native_step_s": round(native_s, 12), "max_gap_s": s.max_gap_s if method == "linear" else None,
        "rows_in": n_in, "rows_out": int(len(frames)), "interpolated_rows": int(generated.sum()),
    }
    out = {"frames": np.asarray(frames, dtype=np.int64), "times": times, "agents": agents, "xy": xy, "lines": lines,
           "generated": generated, "classes": classes}
    return out, record, float(fps), int(frame_step)


# ---------------------------------------------------------------- the reader


def _track_order(frames: np.ndarray, agents: np.ndarray, known: np.ndarray | None = None) -> np.ndarray | None:
    """The permutation putting rows in (agent, frame) order (``known``: it, if the caller has it), or
    None when they are in it already (the resampled rows of ``linear`` are; a file in frame order is not)."""
    if len(frames) < 2:
        return None
    if known is not None:
        return None if np.array_equal(known, np.arange(len(known))) else known
    a0, a1, f0, f1 = agents[:-1], agents[1:], frames[:-1], frames[1:]
    if ((a1 > a0) | ((a1 == a0) & (f1 > f0))).all():
        return None
    return np.lexsort((frames, agents))


# Files of this many bytes or more are read out of core (docs/out-of-core.md): below it the whole-file
# path (~0.3 kB of memory per row, ~25 bytes a row of text: ~1.5 GiB at the threshold) is faster and
# keeps its exact error order; above it memory grows with the file and a 50 M-row file would need
# ~15-35 GiB. A class attribute of SpecReader (``stream_bytes``), so that tests can stream small files.
STREAM_BYTES = 128 * 1024 * 1024
# A block of a streamed file: Arrow parses ~0.6 M rows of it at a time (~30 MB of arrays); the token
# path, where a block needs it, ~0.7 kB a row (~450 MB).
BLOCK_BYTES = 16 * 1024 * 1024
# The rows of one agent range of a streamed file, checked, resampled and written at once (~0.5 kB a
# row at the peak of the last pass): ~500 MB.
RANGE_ROWS = 1024 * 1024


class _WholeFile(Exception):
    """A big file the streamed path cannot start on."""


def _earliest(errors: Sequence[InputFormatError]) -> InputFormatError:
    """Of several ranges' errors, the one of the earliest line (errors without a line last)."""
    return min(errors, key=lambda e: (e.line is None, e.line or 0))


@dataclass(frozen=True)
class SceneFile:
    """One scene of a spec dataset: its file, files entry and name (and its rows' selector in the file)."""

    path: Path
    files: FilesSpec
    scene: str


def _fill(pattern: str, scene: str, group: str) -> str:
    return pattern.replace("{scene}", scene).replace("{image_group}", group)


class SpecReader(Reader):
    """The reader of one spec (a subclass per spec is made by :func:`spec_reader`; ``spec`` is its spec)."""

    name = "spec"
    spec: DatasetSpec
    stream_bytes: int = STREAM_BYTES  # see the constants (class attributes: tests stream small files)
    block_bytes: int = BLOCK_BYTES
    range_rows: int = RANGE_ROWS
    spill_dir: Path | None = None  # where the spill directory of a big file goes (None: the system's temporary directory)
    def in_store_order(self, data_root: Path) -> bool:
        """Whether the scenes come in store order: scene_files' order (files sorted, then scene names)
        is the store's for most specs; where it is not, ingest sorts and writes the dataset whole
        (as always: the same bytes), unless a file is big (then they are yielded sorted)."""
        keys = [(sf.scene, sf.files.subset) for sf in self._scene_order(data_root)]
        return all(a < b for a, b in zip(keys, keys[1:]))

    def _scene_order(self, data_root: Path) -> list[SceneFile]:
        """The scenes in the order ``scenes`` yields them: scene_files' (the order errors always came
        in), or, where a file is big, store order, so that no scene needs holding whole."""
        scene_files = self.scene_files(data_root)
        if any(self._streams(sf.path) for sf in scene_files):
            return sorted(scene_files, key=lambda sf: (sf.scene, sf.files.subset))
        return scene_files

    def __init__(self, options: ReaderOptions | None = None, **changes: Any) -> None:
        super().__init__(options, **changes)
        self._rows: dict[Path, RawRows] = {}  # files parsed by inputs(), read by scenes() (one ingest)
        self._matrices: dict[Path, np.ndarray] = {}
        self._scene_files: dict[Path, list[SceneFile]] = {}

    # -- files
    def files(self, data_root: Path) -> list[tuple[Path, FilesSpec]]:
        """Every data file, with the files entry that matched it (glob order: sorted)."""
        spec, taken, out = self.spec, {}, []
        for entry in spec.files:
            matched = sorted(p for p in data_root.glob(entry.glob) if not any(p.match(x) for x in entry.exclude))
            if not matched:
                raise SpecError(spec.path, f"files[{entry.index}].glob", f"{entry.glob!r} matches no file under {data_root}")
            for path in matched:
                if path in taken:
                    raise SpecError(spec.path, f"files[{entry.index}].glob", f"{path} is matched by files[{taken[path]}] too")
                taken[path] = entry.index
                if entry.scene_name(path.stem) is None:
                    raise SpecError(spec.path, f"files[{entry.index}].scene_pattern", f"{entry.scene_pattern!r} does not match the file name {path.stem!r}")
                out.append((path, entry))
        return out

    def _read_rows(self, path: Path) -> RawRows:
        if path not in self._rows:
            spec = self.spec
            rows = READ_FORMAT[spec.format.type](spec, path, self.options.max_abs_coordinate)
            if spec.keep_classes is not None:
                keep = np.isin(rows.classes, spec.keep_classes)
                dropped = int((~keep).sum())
                rows = rows.take(keep)
                rows.dropped_classes = dropped
            self._rows[path] = rows
        return self._rows[path]

    def scene_files(self, data_root: Path) -> list[SceneFile]:
        """Every scene, in file then scene-name order; (scene, subset) unique."""
        if data_root not in self._scene_files:
            self._scene_files[data_root] = self._find_scene_files(data_root)
        return self._scene_files[data_root]

    def _find_scene_files(self, data_root: Path) -> list[SceneFile]:
        out: list[SceneFile] = []
        seen: dict[tuple[str, str], Path] = {}
        for path, entry in self.files(data_root):
            if self.spec.columns.scene is not None:
                names = sorted(set(self._read_rows(path).scenes.tolist()))
            else:
                names = [entry.scene_name(path.stem)]
            for scene in names:
                if (scene, entry.subset) in seen:
                    raise SpecError(self.spec.path, f"files[{entry.index}]", f"scene {scene!r} subset {entry.subset!r} comes from {seen[scene, entry.subset]} and {path}")
                seen[scene, entry.subset] = path
                out.append(SceneFile(path, entry, scene))
        return out

    def _homography(self, data_root: Path, s: SceneSettings, scene: str, group: str, key: str) -> np.ndarray | None:
        """The homography image pixels -> source metres (before the axis map), or None."""
        h = s.homography
        if h is None:
            return None
        if h.file is not None:
            path = data_root / _fill(h.file, scene, group)
            if path not in self._matrices:
                try:
                    m = load_homography_txt(path)
                except InputFormatError as exc:
                    raise SpecError(self.spec.path, f"{key}.homography.file", f"{path}: {exc.problem}") from None
                self._matrices[path] = check_matrix(self.spec.path, f"{key}.homography.file ({path})", m)
            m = self._matrices[path]
        else:
            m = h.matrix
        return m if h.direction == "image_to_world" else np.linalg.inv(m)

    def _scene_paths(self, data_root: Path, sf: SceneFile) -> tuple[SceneSettings, str | None, Path | None, Path | None]:
        s = self.spec.scene_settings(sf.files, sf.scene)
        group = s.image_group or sf.scene
        h_file = None if s.homography is None or s.homography.file is None else data_root / _fill(s.homography.file, sf.scene, group)
        image = None if s.image is None else data_root / _fill(s.image, sf.scene, group)
        return s, (group if s.image is not None or s.image_group is not None else None), h_file, image

    def inputs(self, data_root: Path) -> list[Path]:
        """Every data file, homography file and image; parses the data (typed errors before the store
        is touched), except a big file (read in blocks when its scene is written) and the files past
        ``stream_bytes`` of parsed text (parsed one at a time then, so that they are not all held)."""
        files: set[Path] = set()
        held = 0
        for sf in self.scene_files(data_root):
            s, group, h_file, image = self._scene_paths(data_root, sf)
            files.add(sf.path)
            files |= {p for p in (h_file, image) if p is not None}
            self._homography(data_root, s, sf.scene, group or sf.scene, f"files[{sf.files.index}]")
            if sf.path in self._rows or self._streams(sf.path):
                continue  # a big file is parsed block by block when the store is written
            held += sf.path.stat().st_size
            # parsed files are held until their scene is written: past stream_bytes of them (many
            # files), the rest is parsed then, one at a time (still before the store's files are renamed)
            if held <= self.stream_bytes:
                self._read_rows(sf.path)
        have = {(sf.scene, sf.files.subset) for sf in self.scene_files(data_root)}
        for split in self.spec.splits:
            self._check_split_scenes(split, have)
        groups = {self.spec.scene_settings(sf.files, sf.scene).image_group or sf.scene for sf in self.scene_files(data_root)}
        for group in self.spec.captions:
            if group not in groups:
                raise SpecError(self.spec.path, f"captions.{group}", f"no scene has the image group (or, without one, the name) {group!r} (have: {', '.join(sorted(groups))})")
        return existing_inputs(files)

    def _check_split_scenes(self, split: SplitDef, have: set[tuple[str, str]]) -> None:
        scenes = {s for s, _ in have}
        for fold, lists in split.folds.items():
            for phase, entries in lists.items():
                for entry in entries:
                    if not _matching(entry, sorted(have)):
                        raise SpecError(self.spec.path, f"splits.{split.name}", f"fold {fold} phase {phase}: no scene {entry!r} in the files (scenes: {', '.join(sorted(scenes))})")

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks | TrackParts]]:
        spec = self.spec
        scene_files = self._scene_order(data_root)
        last_use = {sf.path: i for i, sf in enumerate(scene_files)}
        for i, sf in enumerate(scene_files):
            if self._streams(sf.path):  # a big file: read in blocks, sorted on disk, yielded in parts
                with AgentRuns(self.spill_dir) as runs:
                    yield from self._streamed_scene(data_root, sf, runs)
                continue
            rows = self._read_rows(sf.path)
            if last_use[sf.path] == i:  # its last scene: the parsed file is not held while the store is written
                del self._rows[sf.path]
            if spec.columns.scene is not None:
                rows = rows.take(rows.scenes == sf.scene)
            scene = self._scene_from_rows(data_root, sf, rows)
            del rows  # the parsed rows are not held while the store writes the scene
            yield scene
            del scene

    def _scene_from_rows(self, data_root: Path, sf: SceneFile, rows: RawRows) -> tuple[SceneRecord, TimedTracks]:
        """One scene from its parsed rows, whole (the path of every file below ``stream_bytes``)."""
        spec = self.spec
        clock_is_frame = spec.columns.frame is not None
        key = f"files[{sf.files.index}]"
        s, group, _, image = self._scene_paths(data_root, sf)
        if rows.clock.size == 0:
            raise InputFormatError(sf.path, None, sf.scene, "no rows left for this scene (after keep_classes / missing positions)")
        # one sort of the rows by (agent, line): the order check, the native step, the resampling
        # and the store's row order all use it (on rows that pass the check, it is (agent, clock))
        by_agent = np.lexsort((rows.lines, rows.agents))
        check_track_order(sf.path, rows.clock, rows.agents, rows.lines, by_agent)
        out, resampling, fps, frame_step = resample_scene(rows, s, clock_is_frame, spec.path, key, by_agent)
        out["agents"], piece = cut_scene_gaps(out["frames"], out["agents"], frame_step, path=sf.path, lines=out["lines"])
        h_store, wh, tracks = self._placed(data_root, sf, s, group, image, out, resampling, by_agent if resampling["method"] == "none" else None)
        metadata: dict[str, Any] = {"resampling": resampling}
        if piece is not None:  # a track with a gap: pieces with their own ids (the track convention)
            metadata.update(cut_metadata(out["agents"], piece))
        if rows.missing:
            metadata["missing_positions"] = {"rows": rows.missing, "agents": rows.missing_agents, "meaning": spec.format.on_missing}
        if rows.dropped_classes:
            metadata["dropped_classes_rows"] = rows.dropped_classes
        return self._record(sf, s, group, image, wh, fps, frame_step, h_store, metadata), tracks

    def _record(self, sf: SceneFile, s: SceneSettings, group: str | None, image: Path | None, wh: tuple[int, int] | None,
                fps: float, frame_step: int, h_store: np.ndarray | None, metadata: dict[str, Any]) -> SceneRecord:
        """The scene's record; ``metadata``: what the rows told (resampling, pieces, missing rows...)."""
        metadata = {"resampling": metadata["resampling"], "spec": {"dataset": self.spec.name, "files": sf.files.index}, **metadata}
        if s.units != "m" and s.units != "px":
            metadata["source_units"] = s.units
        caption = self.spec.scene_caption(sf.files, sf.scene, s.image_group or sf.scene)
        if caption is not None:  # ingest enters it in captions.parquet (source user)
            metadata["caption"] = {"text": caption[0], "key": caption[1]}
        return SceneRecord(sf.scene, sf.files.subset, sf.path, fps, frame_step, "px" if s.units == "px" else "m", h_store,
                           image_path=image, image_group=group, image_wh=wh, metadata=metadata)

    def _h_store(self, data_root: Path, sf: SceneFile, s: SceneSettings, group: str | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(pixels -> source metres, pixels -> stored metres) of a scene, or Nones."""
        h_world = self._homography(data_root, s, sf.scene, group or sf.scene, f"files[{sf.files.index}]")
        if s.units == "px" and h_world is None:  # a scale: metres per pixel
            h_world = np.diag([s.scale, s.scale, 1.0])
        axes = s.axis_matrix()
        return h_world, None if h_world is None else (h_world if axes is None else axes @ h_world)

    def _placed(self, data_root: Path, sf: SceneFile, s: SceneSettings, group: str | None, image: Path | None,
                out: dict[str, np.ndarray], resampling: dict[str, Any],
                known_order: np.ndarray | None) -> tuple[np.ndarray | None, tuple[int, int] | None, TimedTracks]:
        """Resampled rows (``out``, ids cut) in metres and pixels, checked, in store order: (the stored
        homography, the image's size, the rows). ``known_order``: their (agent, frame) order, if the
        caller has it. (The checks in the order they always ran: an error names what it always did.)"""
        bound = self.options.max_abs_coordinate
        h_world, h_store = self._h_store(data_root, sf, s, group)
        axes = s.axis_matrix()
        raw = out["xy"]
        if s.units == "px":
            pixels = raw
            if s.homography is None:
                metres = raw * s.scale
            else:
                metres = map_points(h_world, raw, path=sf.path, lines=out["lines"], max_abs=bound, what="metres through the homography")
            if axes is not None:
                metres = apply_homography(axes, metres)
        else:
            factor = UNITS_TO_METRES[s.units]
            metres = raw if factor == 1.0 else raw * factor
            if axes is not None:
                metres = apply_homography(axes, metres)
            pixels = None
        check_points(sf.path, out["lines"], metres, bound, "metres")
        if pixels is None and h_store is not None:
            pixels = map_points(np.linalg.inv(h_store), metres, path=sf.path, lines=out["lines"], max_abs=bound, what="pixels through inv(homography)")
        wh = None if image is None else image_size(image, self.options.max_image_pixels)
        if resampling["method"] == "linear":  # rounded native frames: still one row per (agent, frame), in time order
            check_track_order(sf.path, out["frames"], out["agents"], np.arange(len(out["frames"])))
        # the store's row order, on these arrays: write_store's sort then finds the rows in order
        # and copies no table (every check above has named its first bad row in file order)
        order = _track_order(out["frames"], out["agents"], known_order)
        if order is not None:
            out = {name: None if a is None else a[order] for name, a in out.items()}
            metres, pixels = metres[order], None if pixels is None else pixels[order]
        agent_class = "pedestrian" if out["classes"] is None else out["classes"]
        return h_store, wh, TimedTracks(out["frames"], out["agents"], metres, pixels, out["lines"], agent_class, out["generated"], times=out["times"])

    # -- big files (docs/out-of-core.md)
    def _streams(self, path: Path) -> bool:
        """Whether ``path`` is read out of core: a text file of ``stream_bytes`` or more, and a spec
        whose features the streamed path has (a frame column; no class, scene or missing-marker column,
        no keep_classes). Anything else, and every smaller file, is read whole as always."""
        spec, fmt = self.spec, self.spec.format
        named = spec.columns.named()
        return (fmt.type == "text" and not fmt.missing and spec.columns.frame is not None
                and "class" not in named and "scene" not in named and spec.keep_classes is None
                and path.stat().st_size >= self.stream_bytes)

    def _blocks(self, path: Path) -> Iterator[RawRows]:
        """The rows of ``path`` block by block (``block_bytes``, cut after a line end), each block parsed
        by the Arrow path (comma, tab, semicolon) or, where it refuses the block or the file is
        whitespace-delimited, by the token path, lines numbered in the
        file: an error names the file's line. The token path sees a block after the file's first
        lines (comments, header and first data row: the header names the columns, the first row sets
        the width), and its lines are shifted back."""
        delimiter = _DELIMITERS[self.spec.format.delimiter]
        bound = self.options.max_abs_coordinate
        check_readable(path, "input file", access=False)
        try:
            with open(path, "rb") as f:
                carry, line, context, start = b"", 1, None, None
                while True:
                    chunk = f.read(self.block_bytes)
                    data = carry + chunk
                    if not data:
                        return
                    cut = data.rfind(b"\n") + 1 if chunk else len(data)  # the last block ends where the file does
                    if cut == 0:
                        carry = data  # no line end yet: read on
                        continue
                    block, carry = data[:cut], data[cut:]
                    if context is None:  # the first block: what comes before the data, the width
                        block = block[len(UTF8_BOM):] if block.startswith(UTF8_BOM) else block
                        start = _data_start(block, self.spec.format.comment, self.spec.format.header)
                        if start is None:
                            raise _WholeFile
                        end = block.find(b"\n", start[0])
                        first_row = block[start[0] : len(block) if end == -1 else end + 1]
                        ncols = None if delimiter is None else first_row.rstrip(b"\r\n").count(delimiter.encode()) + 1
                        context = (block[: start[0]], ncols, first_row)
                        rows = None if delimiter is None else _arrow_rows(self.spec, block, delimiter, bound)
                        if rows is None:
                            rows = _tokens_from_text(self.spec, path, decode_text(path, block), bound)
                    else:
                        prefix, ncols, first_row = context
                        rows = None if delimiter is None else _arrow_rows(self.spec, block, delimiter, bound, start=(0, line, start[2]), ncols=ncols)
                        if rows is None:
                            rows = self._token_block(path, prefix + first_row, block, line)
                    if rows is not None:
                        yield rows
                    line += block.count(b"\n")
        except OSError as exc:
            raise UnreadableInputError(path, "input file", exc.strerror or str(exc)) from exc

    def _token_block(self, path: Path, head: bytes, block: bytes, line: int) -> RawRows | None:
        """A block (its first line ``line`` of the file) through the token path after ``head`` (the
        file's lines up to its first data row); None: no data row in it."""
        head_lines = head.count(b"\n")
        shift = line - 1 - head_lines  # a line of the text read here is that many lines earlier in the file
        try:
            rows = _tokens_from_text(self.spec, path, decode_text(path, head + block), self.options.max_abs_coordinate)
        except InputFormatError as exc:
            if exc.line is None or exc.line <= head_lines:
                if exc.line is None and exc.problem.startswith("no data rows"):
                    return None
                raise
            raise InputFormatError(exc.path, exc.line + shift, exc.value, exc.problem) from None
        rows = rows.take(rows.lines > head_lines)  # not the file's first row again
        rows.lines = rows.lines + shift
        return rows if rows.clock.size else None

    def _streamed_scene(self, data_root: Path, sf: SceneFile, runs: AgentRuns) -> Iterator[tuple[SceneRecord, TrackParts]]:
        """One big file's scene: its blocks spilled as runs sorted by (agent, line), then three passes
        over agent ranges of ``range_rows`` rows (every agent's rows in one range): the order check
        and the native step; the resampling and the gap cut's facts (whether any track has a gap,
        the rows out); then the parts yielded, in store order. The scene's record is the whole
        file's, as the whole-file path makes it. Where several ranges have errors, the one of the
        earliest line is raised (the whole-file path raises the first by kind: order, resampling,
        points), after the ranges before it were yielded (ingest writes to a temporary file)."""
        spec = self.spec
        key = f"files[{sf.files.index}]"
        s, group, _, image = self._scene_paths(data_root, sf)
        origin = None
        try:
            for rows in self._blocks(sf.path):
                runs.add(rows.agents, rows.lines, rows.clock, rows.xy)
                low = int(rows.clock.min())
                origin = low if origin is None else min(origin, low)
                del rows
        except _WholeFile:
            # the data does not start within the first lines, or a line before it is no UTF-8: the
            # whole-file path reads it (and names the error, if there is one)
            yield self._scene_from_rows(data_root, sf, self._read_rows(sf.path))
            del self._rows[sf.path]
            return
        if runs.rows == 0:
            raise InputFormatError(sf.path, None, "", "no data rows (empty file)")
        ranges = runs.ranges(self.range_rows)

        def raw(first: int, last: int) -> RawRows:
            r = runs.load(first, last)
            return RawRows(r.clock, r.agents, r.xy, r.lines, None, None)

        # pass 1: the order check of every track; the native step (the gcd of every track's steps)
        errors: list[InputFormatError] = []
        step_gcd = 0
        for first, last in ranges:
            rows = raw(first, last)
            try:
                check_track_order(sf.path, rows.clock, rows.agents, rows.lines, np.arange(rows.clock.size))
            except InputFormatError as exc:
                errors.append(exc)
                continue
            same = rows.agents[1:] == rows.agents[:-1]
            steps = (rows.clock[1:] - rows.clock[:-1])[same]
            if steps.size:
                step_gcd = int(np.gcd(step_gcd, np.gcd.reduce(steps)))
        if errors:
            raise _earliest(errors)
        settings = s if s.frame_step is not None else dataclass_replace(s, frame_step=step_gcd or 1)

        def resampled(rows: RawRows) -> tuple[dict[str, np.ndarray], dict[str, Any], float, int]:
            return resample_scene(rows, settings, True, spec.path, key, np.arange(rows.clock.size), origin=origin)

        # pass 2: whether any track has a gap (then every id of the scene is cut), the record's counts
        cut, split_tracks, rows_out, interpolated, resampling, fps, frame_step = False, 0, 0, 0, None, 0.0, 1
        for first, last in ranges:
            out, resampling, fps, frame_step = resampled(raw(first, last))
            try:
                ids, piece = cut_scene_gaps(out["frames"], out["agents"], frame_step, path=sf.path, lines=out["lines"])
            except InputFormatError as exc:
                errors.append(exc)
                continue
            if piece is not None:
                cut, split_tracks = True, split_tracks + int(cut_metadata(ids, piece)["split_tracks"])
            rows_out, interpolated = rows_out + resampling["rows_out"], interpolated + resampling["interpolated_rows"]
        if errors:
            raise _earliest(errors)
        resampling = {**resampling, "rows_in": runs.rows, "rows_out": rows_out, "interpolated_rows": interpolated}
        metadata: dict[str, Any] = {"resampling": resampling}
        if cut:
            metadata.update({"agent_id": PIECE_ID_SCHEME, "split_tracks": split_tracks})
        h_store = self._h_store(data_root, sf, s, group)[1]
        wh = None if image is None else image_size(image, self.options.max_image_pixels)
        record = self._record(sf, s, group, image, wh, fps, frame_step, h_store, metadata)

        def parts() -> Iterator[TimedTracks]:  # pass 3
            failed: list[InputFormatError] = []
            for first, last in ranges:
                out, part_resampling, _, _ = resampled(raw(first, last))
                try:
                    if cut:  # every track of the scene, as cut_scene_gaps cuts a scene with a gap
                        piece = track_pieces(out["agents"], out["frames"], frame_step)
                        out["agents"] = piece_agent_ids(out["agents"], piece, path=sf.path, lines=out["lines"])
                    _, _, tracks = self._placed(data_root, sf, s, group, None, out, part_resampling, None)
                except InputFormatError as exc:
                    failed.append(exc)  # the later ranges are checked, not yielded: the earliest line is raised
                    continue
                if not failed:
                    yield tracks
                del out, tracks
            if failed:
                raise _earliest(failed)

        yield record, TrackParts(parts())

    def recorded_options(self) -> dict[str, object]:
        """The spec (path, sha256, parsed TOML) and the shared bounds: a changed spec re-ingests this dataset."""
        return {"spec": self.spec.recorded(), **{f.name: getattr(self.options, f.name) for f in fields(ReaderOptions)}}


# ---------------------------------------------------------------- splits


def _store_scenes(store: Any, dataset: str) -> pl.DataFrame:
    return store.scenes_table().filter(pl.col("dataset") == dataset).sort(["scene", "subset"])


def _scene_list_parts(store: Any, spec: DatasetSpec, split: SplitDef, fold: str, phase: str) -> list[SplitPart]:
    lists = split.folds[fold]
    if phase not in lists:
        raise SplitError(f"{spec.split_name(split.name)} has no phase {phase!r}; phases: {', '.join(lists)}")
    table = _store_scenes(store, spec.name)
    have = list(zip(table["scene"], table["subset"]))
    parts = []
    for entry in lists[phase]:
        matched = _matching(entry, have)
        if not matched:
            raise SplitError(f"{spec.split_name(split.name)}: the store has no scene {entry!r} of {spec.name}")
        parts += [SplitPart(spec.name, sc, sub) for sc, sub in matched]
    return parts


def _matching(entry: str, have: Sequence[tuple[str, str]]) -> list[tuple[str, str]]:
    """The (scene, subset)s an entry names: ``scene`` (every subset) or ``scene/subset``, either part
    maybe a glob pattern (``*/train``), in ``have``'s order."""
    scene, _, subset = entry.partition("/")
    return [(sc, sub) for sc, sub in have if fnmatch.fnmatchcase(sc, scene) and (not subset or fnmatch.fnmatchcase(sub, subset))]


def _phase_index(spec: DatasetSpec, split: SplitDef, fold: str, phase: str, folds: Sequence[str], phases: Sequence[str]) -> int:
    name = spec.split_name(split.name)
    if fold not in folds:
        raise SplitError(f"{name} has no fold {fold!r}; folds: {', '.join(folds)}")
    if phase not in phases:
        raise SplitError(f"{name} has no phase {phase!r}; phases: {', '.join(phases)}")
    return list(phases).index(phase)


def _time_parts(store: Any, spec: DatasetSpec, split: SplitDef, fold: str, phase: str) -> list[SplitPart]:
    """Each scene cut at two instants (its own span, ratios of its frames, on its sampling grid)."""
    i = _phase_index(spec, split, fold, phase, (spec.name,), ("train", "val", "test"))
    r = split.ratios
    spans = store.scan(spec.name).group_by("scene", "subset").agg(pl.col("frame").min().alias("lo"), pl.col("frame").max().alias("hi"))
    spans = spans.collect().join(_store_scenes(store, spec.name).select("scene", "subset", "frame_step"), on=["scene", "subset"]).sort(["scene", "subset"])
    parts = []
    for scene, subset, lo, hi, step in spans.iter_rows():
        span = hi + 1 - lo
        b = [lo, lo + int(span * r[0]) // step * step, lo + int(span * (r[0] + r[1])) // step * step, hi + 1]
        parts.append(SplitPart(spec.name, scene, subset, b[i], b[i + 1]))
    return parts


def _agent_parts(store: Any, spec: DatasetSpec, split: SplitDef, fold: str, phase: str) -> list[SplitPart]:
    """Each scene's agents in id order, cut by the ratios (as ``gcs-files`` cuts GCS's pedestrians)."""
    i = _phase_index(spec, split, fold, phase, (spec.name,), ("train", "val", "test"))
    r = split.ratios
    ids = store.scan(spec.name).group_by("scene", "subset").agg(pl.col("agent_id").unique().sort()).collect().sort(["scene", "subset"])
    parts = []
    for scene, subset, agents in ids.iter_rows():
        n = len(agents)
        b = [agents[0], agents[min(int(n * r[0]), n - 1)] if r[1] + r[2] > 0 else agents[-1] + 1,
             agents[min(int(n * (r[0] + r[1])), n - 1)] if r[2] > 0 else agents[-1] + 1, agents[-1] + 1]
        parts.append(SplitPart(spec.name, scene, subset, agent_min=b[i], agent_max=b[i + 1]))
    return parts


def _loo_parts(store: Any, spec: DatasetSpec, split: SplitDef, folds: Sequence[str], fold: str, phase: str) -> list[SplitPart]:
    _phase_index(spec, split, fold, phase, folds, ("train", "test"))
    table = _store_scenes(store, spec.name)
    chosen = table.filter((pl.col("scene") == fold) if phase == "test" else (pl.col("scene") != fold))
    return [SplitPart(spec.name, sc, sub) for sc, sub in zip(chosen["scene"], chosen["subset"])]


def split_specs(spec: DatasetSpec, scenes: Sequence[str] = ()) -> tuple[SplitSpec, ...]:
    """The spec's splits as registered :class:`SplitSpec`\\ s; ``scenes``: the dataset's scene names
    (the folds of a leave-one-scene-out split; known once ingested)."""
    out = []
    for split in spec.splits:
        name = spec.split_name(split.name)
        if split.kind == "scenes":
            folds = tuple(split.folds)
            phases = tuple(next(iter(split.folds.values())))
            parts = lambda store, fold, phase, split=split: _scene_list_parts(store, spec, split, fold, phase)  # noqa: E731
        elif split.kind == "leave-one-scene-out":
            folds, phases = tuple(sorted(set(scenes))), ("train", "test")
            parts = lambda store, fold, phase, split=split, folds=folds: _loo_parts(store, spec, split, folds, fold, phase)  # noqa: E731
        else:
            folds, phases = (spec.name,), ("train", "val", "test")
            fn = _time_parts if split.kind == "time" else _agent_parts
            parts = lambda store, fold, phase, split=split, fn=fn: fn(store, spec, split, fold, phase)  # noqa: E731
        out.append(SplitSpec(name, spec.name, folds, phases, parts, split.description))
    return tuple(out)


def spec_reader(spec: DatasetSpec, scenes: Sequence[str] = ()) -> type[SpecReader]:
    """The :class:`Reader` class of ``spec`` (its ``name`` the spec's, its ``splits`` the spec's).

    A spec may not take a built-in dataset's name (the store keeps one track file per name).
    """
    from trajprep.readers import READERS

    if spec.name in {r.name for r in READERS}:
        raise SpecError(spec.path, "name", f"{spec.name!r} is a built-in dataset; give the spec another name")
    builtin = {split.name for r in READERS for split in r.splits}
    for split in spec.splits:
        if spec.split_name(split.name) in builtin:
            raise SpecError(spec.path, f"splits.{split.name}", f"registered as {spec.split_name(split.name)!r}, a built-in split's name")
    return type(f"SpecReader_{spec.name}", (SpecReader,), {"name": spec.name, "spec": spec, "splits": split_specs(spec, scenes)})


def spec_readers(store: Any) -> tuple[type[SpecReader], ...]:
    """The readers of the spec datasets a store holds, rebuilt from its manifest (no spec file needed)."""
    out = []
    scenes = store.scenes_table()
    for name, meta in store.manifest.get("datasets", {}).items():
        recorded = meta.get("options", {}).get("spec")
        if not recorded:
            continue
        try:
            spec = parse_spec(recorded["parsed"], recorded["path"], sha256=recorded["sha256"])
        except (KeyError, TypeError) as exc:
            raise TrajprepError(f"{store.root}: the manifest's spec of {name} is damaged ({exc}); re-run ingest --spec") from None
        names = scenes.filter(pl.col("dataset") == name)["scene"].to_list()
        out.append(spec_reader(spec, names))
    return tuple(out)
