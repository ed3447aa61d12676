"""Validated reading of input files and parsing of whitespace-separated numeric text (shared by the readers).

What a number is: plain ASCII decimal, ``[+-]digits[.digits][(e|E)[+-]digits]`` (:data:`NUMBER`).
Python's ``float()`` -- and numpy's string conversion, which takes the same -- also takes Unicode digits
('١٢', '１'), underscores ('1_0.5' is 10.5), surrounding Unicode whitespace, 'nan' and 'inf': all
refused here, as are a nonzero literal that underflows to 0.0 ('1e-400') and one that overflows to
infinity ('1e999'). Fields are separated by spaces and tabs only. A UTF-8 BOM at the start of a file and
CRLF line ends are accepted (line numbers are those of ``\\n``-separated lines, as an editor shows them).

Speed: one character-class regex over the whole text decides whether the fast path (numpy converting
every token at once) can only accept such numbers; a file with any other character, or a literal that
could underflow, is checked token by token (slower, and it names the bad token).
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np

from trajprep.errors import InputFormatError, MissingInputError, UnreadableInputError

# Coordinates beyond this (metres or pixels, as read and after every homography) are refused: the real
# scenes span < 2,000 px and < 100 m (ETH's "leaves the map" destinations reach 2.7e5 m), and nothing
# derived from them (sums, squares in float32, which later stages use) can overflow.
# The default of ReaderOptions.max_abs_coordinate.
MAX_ABS_COORDINATE = 1e6

# Frames beyond this are treated as malformed: resampling readers build one grid point per 10
# frames, and a stray huge frame id would otherwise allocate an absurd grid (10**8 frames is 46 days
# at 25 fps, far beyond any recording here).
MAX_FRAME = 10**8

UTF8_BOM = b"\xef\xbb\xbf"

NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NONZERO_MANTISSA = re.compile(r"[+-]?0*\.?0*[1-9]")  # (match) a nonzero digit before any exponent
# Characters of a purely numeric table / of one with text labels. In such text every token float()
# accepts is a NUMBER, or 'nan'/'inf'/'infinity' (labelled tables), which the finite check refuses.
_NOT_NUMERIC_TEXT = re.compile(r"[^0-9eE.+\- \t\n]")
_NOT_LABELLED_TEXT = re.compile(r'[^0-9A-Za-z.+\- \t\n"]')
_BAD_WHITESPACE = re.compile(r"[^\S \t\n]")  # whitespace other than space, tab and the line end
# A literal can only underflow to 0.0 with an exponent <= -100 or a run of >= 200 zeros (below
# 2.5e-324 with a two-digit exponent needs >= 223 leading zeros): such files take the careful path.
_NEG_EXPONENT_3 = re.compile(r"[eE]-0*[1-9][0-9]{2}")
_ZERO_RUN = "0" * 200

UNDERFLOW = "nonzero value underflows to 0.0"


def check_readable(path: Path, what: str = "input file", *, access: bool = True) -> None:
    """Raise :class:`MissingInputError` if ``path`` does not exist, :class:`UnreadableInputError` if it
    is a directory, a FIFO or other non-regular file (reading one could block), or (``access``) not
    readable by this user."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise MissingInputError(path, what) from None
    except OSError as exc:
        raise UnreadableInputError(path, what, exc.strerror or str(exc)) from exc
    if stat.S_ISDIR(mode):
        raise UnreadableInputError(path, what, "is a directory")
    if not stat.S_ISREG(mode):
        raise UnreadableInputError(path, what, "not a regular file")
    if access and not os.access(path, os.R_OK):
        raise UnreadableInputError(path, what, "permission denied")


def read_bytes(path: Path, what: str = "input file") -> bytes:
    """The bytes of a file, without a leading UTF-8 BOM; typed errors for a missing or unreadable file."""
    check_readable(path, what, access=False)  # a PermissionError from the read itself is reported below
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UnreadableInputError(path, what, exc.strerror or str(exc)) from exc
    return data[len(UTF8_BOM) :] if data.startswith(UTF8_BOM) else data


def decode_text(path: Path, data: bytes) -> str:
    """UTF-8 text with CRLF line ends turned into LF (a lone CR stays, and is refused as a separator)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputFormatError(path, line, exc.object[exc.start : exc.end], "not UTF-8 text") from exc
    return text.replace("\r\n", "\n")


def read_text(path: Path, what: str = "input file") -> str:
    return decode_text(path, read_bytes(path, what))


def number_problem(token: str) -> str | None:
    """Why ``token`` is not an accepted number (see the module docstring), or None if it is one."""
    if not NUMBER.fullmatch(token):
        try:
            value = float(token)
        except ValueError:
            return "non-numeric value"
        if not math.isfinite(value):
            return "non-finite value"
        return "not a plain ASCII decimal number (Unicode digits, '_' or spaces in a number are refused)"
    value = float(token)
    if math.isinf(value):
        return "non-finite value (overflows float64)"
    if value == 0.0 and _NONZERO_MANTISSA.match(token):
        return UNDERFLOW
    return None


def parse_number(path: Path, line: int | None, token: str) -> float:
    """One accepted number as a float (typed error naming ``path:line`` and the token otherwise)."""
    problem = number_problem(token)
    if problem is not None:
        raise InputFormatError(path, line, token, problem)
    return float(token)


def check_whitespace(path: Path, text: str, first_line: int = 1) -> None:
    """Refuse whitespace other than spaces, tabs and line ends (``str.split`` would split on ``\\xa0``,
    ``\\x0b``, ``\\u3000``..., and a lone CR is no line end here)."""
    m = _BAD_WHITESPACE.search(text)
    if m:
        line = first_line + text.count("\n", 0, m.start())
        raise InputFormatError(path, line, m.group(), "unexpected whitespace character (fields are separated by spaces or tabs)")


def _fast_path_ok(text: str, alphabet: re.Pattern[str]) -> bool:
    """True when numpy's conversion of every token can only accept NUMBERs (or non-finite values)."""
    if alphabet.search(text):
        return False
    if _ZERO_RUN in text:
        return False
    return not (("e-" in text or "E-" in text) and _NEG_EXPONENT_3.search(text))


def split_rows(path: Path, text: str, ncols: int, *, careful: bool = True) -> tuple[list[list[str]], np.ndarray]:
    """Whitespace-split every non-blank line, requiring ``ncols`` fields: (rows, 1-based line numbers).

    ``careful`` checks each line's separators (skipped when the caller checked the whole text).
    """
    rows: list[list[str]] = []
    lines: list[int] = []
    for number, line in enumerate(text.split("\n"), start=1):
        if careful:
            check_whitespace(path, line, number)
        parts = line.split()
        if not parts:
            continue
        if len(parts) != ncols:
            raise InputFormatError(path, number, line.strip(), f"expected {ncols} columns, found {len(parts)}")
        rows.append(parts)
        lines.append(number)
    return rows, np.asarray(lines, dtype=np.int64)


def split_fast(path: Path, text: str, ncols: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`split_rows` for ASCII text whose only whitespace is spaces, tabs and newlines (the caller
    checked): a (rows, ncols) object array of tokens and each row's 1-based line, with no Python loop
    over lines (a token starts where a separator byte ends; its line is the count of newlines before it)."""
    data = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    sep = (data == 32) | (data == 9) | (data == 10)
    starts = np.flatnonzero(~sep & np.concatenate(([True], sep[:-1])))
    line_of = np.searchsorted(np.flatnonzero(data == 10), starts)
    per_line = np.bincount(line_of) if starts.size else np.zeros(0, dtype=np.int64)
    row_lines = np.flatnonzero(per_line)
    wrong = row_lines[per_line[row_lines] != ncols]
    if wrong.size:
        number = int(wrong[0]) + 1
        line = text.split("\n", number)[number - 1]
        raise InputFormatError(path, number, line.strip(), f"expected {ncols} columns, found {int(per_line[wrong[0]])}")
    cells = np.array(text.split(), dtype=object).reshape(-1, ncols)
    return cells, (row_lines + 1).astype(np.int64)


def _first_bad_token(path: Path, cells: np.ndarray, lines: np.ndarray) -> None:
    for parts, number in zip(cells.tolist(), lines.tolist()):
        for token in parts:
            problem = number_problem(token)
            if problem is not None:
                raise InputFormatError(path, number, token, problem)


def to_numbers(
    path: Path,
    rows: list[list[str]] | np.ndarray,
    lines: np.ndarray,
    ncols: int,
    integral_cols: tuple[int, ...] = (),
    *,
    careful: bool = True,
    bounded_cols: tuple[int, ...] = (),
    max_abs: float = MAX_ABS_COORDINATE,
) -> np.ndarray:
    """Convert split rows (all fields numeric; lists or a (rows, ncols) object array of str) to float64,
    naming the line and token of a bad value.

    ``careful`` checks every token with :func:`number_problem` first; without it the caller vouches
    that the text passed :func:`_fast_path_ok`. Values in ``bounded_cols`` must be within ``max_abs``.
    """
    if len(rows) == 0:
        return np.zeros((0, ncols), dtype=np.float64)
    cells = rows if isinstance(rows, np.ndarray) else np.array(rows, dtype=object).reshape(len(rows), ncols)
    if careful:
        _first_bad_token(path, cells, lines)
    try:
        values = cells.astype(np.float64)
    except ValueError:
        _first_bad_token(path, cells, lines)
        raise AssertionError("unreachable: numpy rejected a table of accepted numbers") from None  # pragma: no cover
    finite = np.isfinite(values)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        token = cells[row, col]
        raise InputFormatError(path, int(lines[row]), token, number_problem(token) or "non-finite value")
    for col in integral_cols:
        column = values[:, col]
        bad = np.flatnonzero(column != np.round(column))
        if bad.size:
            row = int(bad[0])
            raise InputFormatError(path, int(lines[row]), cells[row, col], f"column {col + 1} must be an integer")
    if bounded_cols:
        cols = list(bounded_cols)
        check_bound(path, values[:, cols], lines, max_abs, lambda row, col: cells[row, cols[col]])
    return values


def check_bound(
    path: Path, values: np.ndarray, lines: np.ndarray, max_abs: float, token: Callable[[int, int], str] | None = None
) -> None:
    """Raise naming the first line with a value beyond ``max_abs`` in magnitude (the coordinate bound);
    ``token(row, col)`` gives the value as written, for the message."""
    beyond = (values > max_abs) | (values < -max_abs)  # no abs(): abs(int64 min) stays negative
    if beyond.any():
        row, col = (int(i) for i in np.argwhere(beyond)[0])
        value = token(row, col) if token is not None else values[row, col].item()
        raise InputFormatError(path, int(lines[row]), value, f"coordinate beyond ±{max_abs:g} (ReaderOptions.max_abs_coordinate)")


def _parse_table(path: Path, text: str, ncols: int, alphabet: re.Pattern[str]) -> tuple[np.ndarray, np.ndarray, bool]:
    """(cells (rows, ncols) object array, line numbers, whether the fast path applies); no rows is an error."""
    fast = _fast_path_ok(text, alphabet)
    if fast:
        cells, lines = split_fast(path, text, ncols)
    else:
        rows, lines = split_rows(path, text, ncols)
        cells = np.array(rows, dtype=object).reshape(len(rows), ncols)
    if len(lines) == 0:
        raise InputFormatError(path, None, "", "no data rows (empty file)")
    return cells, lines, fast


def parse_numeric_table(
    path: Path,
    ncols: int,
    *,
    integral_cols: tuple[int, ...] = (),
    bounded_cols: tuple[int, ...] = (),
    max_abs: float = MAX_ABS_COORDINATE,
    text: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Parse a table of ``ncols`` numbers per line (tabs or spaces); blank lines are allowed.

    Returns ``(values, line_numbers)``: a float64 array of shape (rows, ncols) and the 1-based line of
    each row. Raises :class:`InputFormatError` naming the line for a wrong column count, a value that
    is not an accepted number (module docstring), a non-finite value, a non-integral value in one of
    ``integral_cols``, a value beyond ``max_abs`` in one of ``bounded_cols``, or a file with no rows.
    """
    if text is None:
        text = read_text(path)
    cells, line_numbers, fast = _parse_table(path, text, ncols, _NOT_NUMERIC_TEXT)
    values = to_numbers(
        path, cells, line_numbers, ncols, integral_cols, careful=not fast, bounded_cols=bounded_cols, max_abs=max_abs
    )
    return values, line_numbers


def parse_labelled_table(
    path: Path,
    ncols: int,
    *,
    integral_cols: tuple[int, ...] = (),
    bounded_cols: tuple[int, ...] = (),
    max_abs: float = MAX_ABS_COORDINATE,
    text: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Like :func:`parse_numeric_table` for lines of ``ncols - 1`` numbers then one text field.

    Returns ``(values (rows, ncols - 1) float64, labels (rows,) str, line_numbers)``.
    """
    if text is None:
        text = read_text(path)
    cells, line_numbers, fast = _parse_table(path, text, ncols, _NOT_LABELLED_TEXT)
    values = to_numbers(
        path, cells[:, :-1], line_numbers, ncols - 1, integral_cols, careful=not fast, bounded_cols=bounded_cols, max_abs=max_abs
    )
    return values, cells[:, -1], line_numbers


_INTEGER = re.compile(r"[+-]?[0-9]{1,19}")
_OTHER_WHITESPACE = (b" ", b"\t", b"\r", b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e", b"\x1f")


def parse_integer_lines(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """One integer per line (blank lines allowed): (int64 values, 1-based line of each value).

    ``data`` is the file's bytes (a UTF-8 BOM already dropped by :func:`read_bytes`). Fast path: one
    ``split`` and one numpy conversion for the whole file, taken only when the bytes show one token a
    line (no other whitespace, no blank line); otherwise, and to locate an error, the lines are
    scanned one by one.
    """
    body = data.replace(b"\r\n", b"\n")
    tokens = body.split()
    one_per_line = (
        not any(w in body for w in _OTHER_WHITESPACE)
        and b"\n\n" not in body
        and not body.startswith(b"\n")
        and b"_" not in body  # Python's int() (behind numpy's) would accept "1_000"
        and body.isascii()  # and, from text, Unicode digits (numpy takes bytes as ASCII; checked anyway)
        and len(tokens) == body.count(b"\n") + (0 if body.endswith(b"\n") or not body else 1)
    )
    if one_per_line:
        try:
            values = np.array(tokens, dtype=np.int64) if tokens else np.zeros(0, dtype=np.int64)
            return values, np.arange(1, len(tokens) + 1, dtype=np.int64)
        except (ValueError, OverflowError):
            pass
    text = decode_text(path, data)
    out: list[int] = []
    lines: list[int] = []
    for number, line in enumerate(text.split("\n"), start=1):
        check_whitespace(path, line, number)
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


def check_track_order(path: Path, frames: np.ndarray, agents: np.ndarray, lines: np.ndarray, order: np.ndarray | None = None) -> None:
    """Raise if an agent has two rows at one frame, or its frames go backwards in file order.
    ``order``: ``np.lexsort((lines, agents))`` when the caller has it (it uses it again)."""
    if frames.size == 0:
        return
    order = np.lexsort((lines, agents)) if order is None else order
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


def check_frame_range(path: Path, frames: np.ndarray, lines: np.ndarray, max_frame: int = MAX_FRAME) -> None:
    """Raise naming the first line whose frame is negative or above ``max_frame``."""
    bad = np.flatnonzero((frames < 0) | (frames > max_frame))
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(path, int(lines[i]), f"{frames[i]:g}", f"frame outside 0..{max_frame}")


def check_frame_grid(path: Path, frames: np.ndarray, lines: np.ndarray, step: int, what: str) -> None:
    """Raise naming the first line whose frame is not a multiple of ``step`` (a benchmark file's grid)."""
    bad = np.flatnonzero(frames % step != 0)
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(path, int(lines[i]), int(frames[i]), f"frame not on the {step}-frame grid ({what})")


def read_track_table(path: Path, *, max_abs: float = MAX_ABS_COORDINATE) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A ``frame ped x y`` file: (frames int64, agent ids int64, xy float64 (N, 2), lines), validated
    (accepted numbers, at least one row, integral and in-range ids and frames, |x|, |y| <= ``max_abs``,
    no duplicated or backwards (frame, agent) rows)."""
    values, lines = parse_numeric_table(path, 4, integral_cols=(0, 1), bounded_cols=(2, 3), max_abs=max_abs)
    frames = integer_column(path, values, lines, 0, "frame")
    check_frame_range(path, frames, lines)
    agents = integer_column(path, values, lines, 1, "agent id")
    check_track_order(path, frames, agents, lines)
    return frames, agents, values[:, 2:4], lines
