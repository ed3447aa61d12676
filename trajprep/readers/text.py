"""Validated parsing of whitespace-separated numeric text files (shared by the text-format readers)."""

from __future__ import annotations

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
    line_numbers = np.asarray(lines, dtype=np.int64)
    if not rows:
        return np.zeros((0, ncols), dtype=np.float64), line_numbers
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
                    raise InputFormatError(path, number, token, "non-numeric value") from None
        raise AssertionError("unreachable: numpy rejected a table that float() accepts")  # pragma: no cover
    finite = np.isfinite(values)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise InputFormatError(path, int(line_numbers[row]), rows[row][col], "non-finite value")
    for col in integral_cols:
        column = values[:, col]
        bad = np.flatnonzero(column != np.round(column))
        if bad.size:
            row = int(bad[0])
            raise InputFormatError(path, int(line_numbers[row]), rows[row][col], f"column {col + 1} must be an integer")
    return values, line_numbers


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
