"""Validated parsing of whitespace-separated numeric text files (shared by the text-format readers)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from trajprep.errors import InputFormatError, MissingInputError


def read_text(path: Path, what: str = "input file") -> str:
    if not path.is_file():
        raise MissingInputError(path, what)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputFormatError(path, None, exc.object[exc.start : exc.end], "not UTF-8 text") from exc


def read_bytes(path: Path, what: str = "input file") -> bytes:
    if not path.is_file():
        raise MissingInputError(path, what)
    return path.read_bytes()


def split_rows(path: Path, text: str, ncols: int) -> tuple[list[list[str]], np.ndarray]:
    """Whitespace-split every non-blank line, requiring ``ncols`` fields: (rows, 1-based line numbers)."""
    rows: list[list[str]] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != ncols:
            raise InputFormatError(path, number, line.strip(), f"expected {ncols} columns, found {len(parts)}")
        rows.append(parts)
        lines.append(number)
    return rows, np.asarray(lines, dtype=np.int64)


def to_numbers(
    path: Path,
    rows: list[list[str]],
    lines: np.ndarray,
    ncols: int,
    integral_cols: tuple[int, ...] = (),
) -> np.ndarray:
    """Convert split rows (all fields numeric) to float64, naming the line of a bad value."""
    if not rows:
        return np.zeros((0, ncols), dtype=np.float64)
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        values = None
    if values is None:
        for parts, number in zip(rows, lines):
            for token in parts:
                try:
                    float(token)
                except ValueError:
                    raise InputFormatError(path, int(number), token, "non-numeric value") from None
        raise AssertionError("unreachable: numpy rejected a table that float() accepts")  # pragma: no cover
    finite = np.isfinite(values)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise InputFormatError(path, int(lines[row]), rows[row][col], "non-finite value")
    for col in integral_cols:
        column = values[:, col]
        bad = np.flatnonzero(column != np.round(column))
        if bad.size:
            row = int(bad[0])
            raise InputFormatError(path, int(lines[row]), rows[row][col], f"column {col + 1} must be an integer")
    return values


def parse_numeric_table(
    path: Path,
    ncols: int,
    *,
    integral_cols: tuple[int, ...] = (),
    text: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Parse a table of ``ncols`` numbers per line (tabs or spaces); blank lines are allowed.

    Returns ``(values, line_numbers)``: a float64 array of shape (rows, ncols) and the 1-based line of
    each row. Raises :class:`InputFormatError` naming the line for a wrong column count, a non-numeric
    or non-finite value, or a non-integral value in one of ``integral_cols``.
    """
    if text is None:
        text = read_text(path)
    rows, line_numbers = split_rows(path, text, ncols)
    return to_numbers(path, rows, line_numbers, ncols, integral_cols), line_numbers


def parse_labelled_table(
    path: Path,
    ncols: int,
    *,
    integral_cols: tuple[int, ...] = (),
    text: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Like :func:`parse_numeric_table` for lines of ``ncols - 1`` numbers then one text field.

    Returns ``(values (rows, ncols - 1) float64, labels (rows,) str, line_numbers)``.
    """
    if text is None:
        text = read_text(path)
    rows, line_numbers = split_rows(path, text, ncols)
    labels = np.array([r[-1] for r in rows], dtype=object)
    numeric = [r[:-1] for r in rows]
    return to_numbers(path, numeric, line_numbers, ncols - 1, integral_cols), labels, line_numbers


_INTEGER = re.compile(r"[+-]?[0-9]{1,19}")
_OTHER_WHITESPACE = (b" ", b"\t", b"\r", b"\x0b", b"\x0c")


def parse_integer_lines(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """One integer per line (blank lines allowed): (int64 values, 1-based line of each value).

    Fast path: one ``split`` and one numpy conversion for the whole file, taken only when the bytes
    show one token a line (no other whitespace, no blank line); otherwise, and to locate an error,
    the lines are scanned one by one.
    """
    body = data.replace(b"\r\n", b"\n")
    tokens = body.split()
    one_per_line = (
        not any(w in body for w in _OTHER_WHITESPACE)
        and b"\n\n" not in body
        and not body.startswith(b"\n")
        and b"_" not in body  # Python's int() (behind numpy's) would accept "1_000"
        and len(tokens) == body.count(b"\n") + (0 if body.endswith(b"\n") or not body else 1)
    )
    if one_per_line:
        try:
            values = np.array(tokens, dtype=np.int64) if tokens else np.zeros(0, dtype=np.int64)
            return values, np.arange(1, len(tokens) + 1, dtype=np.int64)
        except (ValueError, OverflowError):
            pass
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFormatError(path, None, exc.object[exc.start : exc.end], "not UTF-8 text") from exc
    out: list[int] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 1:
            raise InputFormatError(path, number, line.strip(), f"expected one integer per line, found {len(parts)} fields")
        token = parts[0]
        if not _INTEGER.fullmatch(token):
            raise InputFormatError(path, number, token, "not an integer")
        value = int(token)
        if not -(2**63) <= value < 2**63:
            raise InputFormatError(path, number, token, "integer out of range")
        out.append(value)
        lines.append(number)
    return np.asarray(out, dtype=np.int64), np.asarray(lines, dtype=np.int64)


def integer_column(path: Path, values: np.ndarray, lines: np.ndarray, col: int, what: str) -> np.ndarray:
    """Column ``col`` of an integral float table as int64, refusing values beyond 2**53 (not exact)."""
    column = values[:, col]
    bad = np.flatnonzero(np.abs(column) > 2**53)
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(path, int(lines[i]), f"{column[i]:g}", f"{what} out of range")
    return column.astype(np.int64)


def check_track_order(path: Path, frames: np.ndarray, agents: np.ndarray, lines: np.ndarray) -> None:
    """Raise if an agent has two rows at one frame, or its frames go backwards in file order."""
    if frames.size == 0:
        return
    order = np.lexsort((lines, agents))
    a, f, ln = agents[order], frames[order], lines[order]
    same_agent = a[1:] == a[:-1]
    step = f[1:] - f[:-1]
    duplicate = np.flatnonzero(same_agent & (step == 0))
    backwards = np.flatnonzero(same_agent & (step < 0))
    first_dup = int(duplicate[0]) if duplicate.size else None
    first_back = int(backwards[0]) if backwards.size else None
    candidates = []
    if first_dup is not None:
        candidates.append((int(ln[first_dup + 1]), "duplicated (frame, agent) row", first_dup))
    if first_back is not None:
        candidates.append((int(ln[first_back + 1]), "frames of this agent go backwards", first_back))
    if candidates:
        line, problem, i = min(candidates)
        raise InputFormatError(path, line, f"frame {f[i + 1]:g}, agent {a[i + 1]:g}", problem)


# Frames beyond this are treated as malformed: resampling readers build one grid point per 10
# frames, and a stray huge frame id would otherwise allocate an absurd grid (10**8 frames is 46 days
# at 25 fps, far beyond any recording here).
MAX_FRAME = 10**8


def check_frame_range(path: Path, frames: np.ndarray, lines: np.ndarray, max_frame: int = MAX_FRAME) -> None:
    """Raise naming the first line whose frame is negative or above ``max_frame``."""
    bad = np.flatnonzero((frames < 0) | (frames > max_frame))
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(path, int(lines[i]), f"{frames[i]:g}", f"frame outside 0..{max_frame}")


def read_track_table(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A ``frame ped x y`` file: (frames int64, agent ids int64, xy float64 (N, 2), lines), validated
    (integral and in-range ids and frames, no duplicated or backwards (frame, agent) rows)."""
    values, lines = parse_numeric_table(path, 4, integral_cols=(0, 1))
    frames = integer_column(path, values, lines, 0, "frame")
    agents = integer_column(path, values, lines, 1, "agent id")
    check_track_order(path, frames, agents, lines)
    return frames, agents, values[:, 2:4], lines
