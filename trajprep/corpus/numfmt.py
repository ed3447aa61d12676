"""Vectorised number formatting into fixed-width byte tables.

A :class:`NumberFormatter` turns an array of numbers into a :class:`ByteColumn`: one NUL-padded
row of ASCII bytes per number, the text at ``data[i, start[i] : start[i] + length[i]]``, equal to what
Python itself writes:

- :meth:`~NumberFormatter.fixed2` — ``"{:.2f}".format(v)``: the exact binary value correctly rounded
  (ties to even only on exact binary ties), a minus sign kept for negative values that round to zero;
- :meth:`~NumberFormatter.json6` — ``json.dumps(round(float(v), 6))``: ``round`` correctly rounds the
  exact value to 6 decimals, ``repr`` then prints the shortest decimal that reads back, i.e. those
  digits without trailing zeros (``"2.0"``, ``"-0.0"``), in exponent notation below 1e-4;
- :meth:`~NumberFormatter.integer` — ``str(int(v))``.

The digits come from integer arithmetic on ``|v| * 10**d``. That product carries a rounding error of
at most ``|v| * 10**d * 2**-53``, so the rounding direction is certain except within that distance of
a half unit; those rare values (and exponent notation, huge values) are formatted by Python itself.

Each row is two table lookups: the signed integer part, right-aligned (``"-12"``), then the fraction,
left-aligned (``".3456"``), so the text is contiguous where they meet. The fraction table of
:meth:`~NumberFormatter.json6` has one entry per 6-digit fraction; a formatter builds it once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from trajprep.errors import TrajprepError

ASCII_ZERO = 48
MINUS = 45
DOT = 46
# Beyond this the float's integer digits are not all exact after scaling; Python formats those.
_FAST_LIMIT = 1e9
# Integer parts up to this use a lookup table; larger ones are composed digit by digit.
_INT_TABLE_LIMIT = 1 << 20
_POW10 = np.array([10**i for i in range(19)], dtype=np.int64)


@dataclass(frozen=True)
class ByteColumn:
    """Fixed-width text of N numbers: ``data[i, start[i] : start[i] + length[i]]``, NUL elsewhere."""

    data: np.ndarray    # (N, W) uint8
    start: np.ndarray   # (N,) int64
    length: np.ndarray  # (N,) int64

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    def texts(self) -> list[str]:
        """The strings (for tests and small tables)."""
        return [bytes(row[s : s + n]).decode("ascii") for row, s, n in zip(self.data, self.start.tolist(), self.length.tolist())]


def _digit_count(values: np.ndarray) -> np.ndarray:
    """Decimal digits of non-negative integers (0 has one digit)."""
    return 1 + np.searchsorted(_POW10[1:], values, side="right")


def _digits_right(values: np.ndarray, count: np.ndarray, width: int) -> np.ndarray:
    """(N, width) uint8: the ``count`` lowest decimal digits of each value, right-aligned, NUL before."""
    out = np.zeros((values.shape[0], width), dtype=np.uint8)
    rest = values.astype(np.int64, copy=True)
    for r in range(width):
        out[:, width - 1 - r] = np.where(r < count, rest % 10 + ASCII_ZERO, 0)
        rest //= 10
    return out


def _signed_ints(magnitude: np.ndarray, neg: np.ndarray) -> ByteColumn:
    """``[-]digits`` right-aligned, by digits (any size)."""
    n_int = _digit_count(magnitude)
    length = n_int + neg
    width = int(length.max()) if length.size else 0
    data = _digits_right(magnitude, n_int, width)
    rows = np.flatnonzero(neg)
    data[rows, width - 1 - n_int[rows]] = MINUS
    return ByteColumn(data, width - length, length)


def _int_table(limit: int) -> ByteColumn:
    """Signed integer parts for magnitudes 0..limit: row ``neg * (limit + 1) + magnitude``."""
    mags = np.tile(np.arange(limit + 1, dtype=np.int64), 2)
    neg = np.repeat([False, True], limit + 1)
    return _signed_ints(mags, neg)


def _fraction_table(places: int, trim: bool) -> ByteColumn:
    """``.ddd`` for every ``places``-digit fraction, left-aligned; ``trim`` drops trailing zeros (keeping one digit)."""
    frac = np.arange(10**places, dtype=np.int64)
    digits = np.full(frac.shape, places, dtype=np.int64)
    if trim:
        rest = frac.copy()
        for _ in range(places - 1):
            strip = (rest % 10 == 0) & (digits > 1)
            digits -= strip
            rest = np.where(strip, rest // 10, rest)
    data = np.zeros((frac.size, places + 1), dtype=np.uint8)
    data[:, 0] = DOT
    for q in range(places):
        d = (frac // _POW10[places - 1 - q]) % 10
        data[:, 1 + q] = np.where(q < digits, d + ASCII_ZERO, 0)
    return ByteColumn(data, np.zeros(frac.size, dtype=np.int64), digits + 1)


def _scaled(values: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(neg, |v| correctly rounded to ``decimals`` places as an integer, needs-Python mask)."""
    x = np.asarray(values, dtype=np.float64)
    if not np.isfinite(x).all():
        raise TrajprepError("cannot format a non-finite coordinate (NaN or infinity) in the corpus")
    neg = np.signbit(x)
    a = np.abs(x)
    big = a >= _FAST_LIMIT
    a = np.where(big, 0.0, a)
    y = a * float(10**decimals)
    floor = np.floor(y)
    frac = y - floor
    # |y - a*10**d| <= y * 2**-53; allow twice that before trusting the side of the half unit.
    unsure = np.abs(frac - 0.5) <= y * 2.0**-52
    scaled = floor.astype(np.int64) + (frac > 0.5)
    return neg, scaled, unsure | big


def _join(ints: ByteColumn, fracs: ByteColumn | None) -> ByteColumn:
    """Integer part right-aligned, then the fraction left-aligned: one contiguous text per row."""
    if fracs is None:
        return ints
    data = np.concatenate([ints.data, fracs.data], axis=1)
    return ByteColumn(data, ints.start, ints.length + fracs.length.astype(np.int64))


def _patch(column: ByteColumn, where: np.ndarray, texts: list[str]) -> ByteColumn:
    """Replace the rows ``where`` by ``texts`` (right-aligned; the table widens if needed)."""
    if where.size == 0:
        return column
    encoded = [t.encode("ascii") for t in texts]
    width = max(column.width, max(len(e) for e in encoded))
    data = np.zeros((column.data.shape[0], width), dtype=np.uint8)
    data[:, : column.width] = column.data
    start, length = column.start.copy(), column.length.copy()
    for i, e in zip(where.tolist(), encoded):
        data[i, :] = 0
        data[i, width - len(e) :] = np.frombuffer(e, dtype=np.uint8)
        start[i], length[i] = width - len(e), len(e)
    return ByteColumn(data, start, length)


@dataclass
class NumberFormatter:
    """Formats arrays of numbers as the corpus writes them; keeps its fraction tables between calls."""

    _fractions: dict[tuple[int, bool], ByteColumn] = field(default_factory=dict, repr=False)

    def _fraction(self, places: int, trim: bool) -> ByteColumn:
        key = (places, trim)
        if key not in self._fractions:
            table = _fraction_table(places, trim)
            # kept for the formatter's life: small integer types (the 6-place table has 10**6 rows)
            self._fractions[key] = ByteColumn(table.data, table.start.astype(np.uint8), table.length.astype(np.uint8))
        return self._fractions[key]

    def _signed(self, neg: np.ndarray, magnitude: np.ndarray) -> ByteColumn:
        top = int(magnitude.max()) if magnitude.size else 0
        # a table pays off when it is not much larger than the input (coordinates: a few hundred rows)
        if top > min(_INT_TABLE_LIMIT, 4 * magnitude.size + 4096):
            return _signed_ints(magnitude, neg)
        table = _int_table(top)
        row = neg * (top + 1) + magnitude
        return ByteColumn(table.data[row], table.start[row], table.length[row])

    def _decimal(self, values: np.ndarray, places: int, trim: bool) -> tuple[ByteColumn, np.ndarray]:
        neg, scaled, unsure = _scaled(values, places)
        scale = 10**places
        fracs = self._fraction(places, trim)
        f = scaled % scale
        column = _join(self._signed(neg, scaled // scale), ByteColumn(fracs.data[f], fracs.start[f], fracs.length[f]))
        return column, unsure

    def fixed2(self, values: np.ndarray) -> ByteColumn:
        """``"{:.2f}".format(v)`` of each value (float32 values through their exact double).

        >>> NumberFormatter().fixed2(np.array([1.005, -0.001, 2.675, 0.125, 10.3125])).texts()
        ['1.00', '-0.00', '2.67', '0.12', '10.31']
        """
        x = np.asarray(values, dtype=np.float64).ravel()
        column, unsure = self._decimal(x, 2, trim=False)
        where = np.flatnonzero(unsure)
        return _patch(column, where, [format(float(x[i]), ".2f") for i in where.tolist()])

    def json6(self, values: np.ndarray) -> ByteColumn:
        """``json.dumps(round(float(v), 6))`` of each value.

        >>> NumberFormatter().json6(np.array([10.3100004196167, 2.0, -1e-7, 0.0078125, 1.2e-05, -3.25])).texts()
        ['10.31', '2.0', '-0.0', '0.007812', '1.2e-05', '-3.25']
        """
        x = np.asarray(values, dtype=np.float64).ravel()
        column, unsure = self._decimal(x, 6, trim=True)
        _, scaled, _ = _scaled(x, 6)
        # repr switches to exponent notation below 1e-4 (a non-zero result under 100 millionths)
        tiny = (scaled > 0) & (scaled < 100)
        where = np.flatnonzero(unsure | tiny)
        return _patch(column, where, [repr(round(float(x[i]), 6)) for i in where.tolist()])

    def integer(self, values: np.ndarray) -> ByteColumn:
        """``str(int(v))`` of each integer value.

        >>> NumberFormatter().integer(np.array([0, -7, 1234], dtype=np.int32)).texts()
        ['0', '-7', '1234']
        """
        v = np.asarray(values).ravel().astype(np.int64)
        return self._signed(v < 0, np.abs(v))


def fixed_decimal(values: np.ndarray) -> ByteColumn:
    """``"{:.2f}".format(v)`` of each value (a one-off formatter)."""
    return NumberFormatter().fixed2(values)


def json_round6(values: np.ndarray) -> ByteColumn:
    """``json.dumps(round(float(v), 6))`` of each value (a one-off formatter; builds its tables)."""
    return NumberFormatter().json6(values)


def integer(values: np.ndarray) -> ByteColumn:
    """``str(int(v))`` of each integer value."""
    return NumberFormatter().integer(values)
