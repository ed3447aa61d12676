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

Each row is table lookups: the signed integer part, right-aligned (``"-12"``), then the fraction,
left-aligned (``".3456"``), so the text is contiguous where they meet. The 6-digit fractions of
:meth:`~NumberFormatter.json6` come from two 1000-row tables (:class:`FractionTable`); a formatter
builds its tables once.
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
# Integer parts of up to this many digits use a lookup table (kept per formatter); longer ones are
# composed digit by digit.
_INT_TABLE_DIGITS = 4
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


@dataclass(frozen=True)
class FractionTable:
    """Writes ``.ddd<suffix>`` for fractions ``0 .. 10**places - 1`` from tables of at most 1000 rows.

    A fraction ``hi * 10**b + lo`` is ``.`` + the ``a`` digits of ``hi`` + the ``b`` digits of ``lo``
    (``a = places // 2``) — trimmed: ``lo``'s trailing zeros dropped, and where ``lo`` is 0, ``.`` +
    ``hi`` trimmed (``.0`` for 0). Small tables stay in the CPU cache; one row per fraction would be
    10**6 rows for 6 places.
    """

    places: int
    trim: bool
    suffix: bytes
    high: np.ndarray           # (10**a, 1 + a) uint8: "." + a digits
    low: np.ndarray            # (10**b, b + len(suffix)) uint8: b digits (trimmed) + suffix
    low_length: np.ndarray     # (10**b,) uint8
    alone: np.ndarray | None   # trim and a > 0: (10**a, 1 + a + len(suffix)) "." + hi trimmed + suffix
    alone_length: np.ndarray | None

    @property
    def width(self) -> int:
        return 1 + self.places + len(self.suffix)

    @classmethod
    def build(cls, places: int, trim: bool, suffix: bytes = b"") -> "FractionTable":
        a = places // 2
        b = places - a
        digits, _ = _small_digits(a, False, b"")
        high = np.zeros((10**a, 1 + a), dtype=np.uint8)
        high[:, 0] = DOT
        high[:, 1:] = digits
        low, low_length = _small_digits(b, trim, suffix)
        alone = alone_length = None
        if trim and a:
            rest, rest_length = _small_digits(a, True, suffix)
            alone = np.zeros((10**a, 1 + a + len(suffix)), dtype=np.uint8)
            alone[:, 0] = DOT
            alone[:, 1:] = rest
            alone_length = (1 + rest_length).astype(np.uint8)
        return cls(places, trim, suffix, high, low, (low_length + 1 + a).astype(np.uint8), alone, alone_length)

    def write(self, frac: np.ndarray, out: np.ndarray, length: np.ndarray) -> None:
        """Write each fraction's text at the start of its row of ``out`` (n, width); add its length to ``length``."""
        a = self.places // 2
        hi, lo = np.divmod(frac, 10 ** (self.places - a))
        _take_rows(self.high, hi, out[:, : 1 + a])
        _take_rows(self.low, lo, out[:, 1 + a : 1 + a + self.low.shape[1]])
        added = self.low_length[lo]
        if self.alone is not None:
            zero = np.flatnonzero(lo == 0)
            out[zero, : self.alone.shape[1]] = self.alone[hi[zero]]
            out[zero, self.alone.shape[1] :] = 0
            added[zero] = self.alone_length[hi[zero]]
        length += added


def _small_digits(places: int, trim: bool, suffix: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(10**places, places + len(suffix)) uint8: the digits of 0 .. 10**places - 1 (zero-padded) + suffix,
    NUL after; and their lengths. ``trim`` drops trailing zeros (0 keeps one digit)."""
    count = 10**places
    value = np.arange(count, dtype=np.int64)
    if places == 0:
        ndig = np.zeros(1, dtype=np.int64)
        digit = np.zeros((1, 0), dtype=np.uint8)
    else:
        digit = np.stack([(value // 10 ** (places - 1 - q)) % 10 for q in range(places)], axis=1).astype(np.uint8)
        if trim:
            zeros = np.zeros(count, dtype=np.int64)
            for q in range(1, places):
                zeros += value % 10**q == 0
            ndig = np.where(value == 0, 1, places - zeros)
        else:
            ndig = np.full(count, places, dtype=np.int64)
    out = np.zeros((count, places + len(suffix)), dtype=np.uint8)
    out[:, :places] = np.where(np.arange(places)[None, :] < ndig[:, None], digit + ASCII_ZERO, 0)
    rows = np.arange(count)
    for j, ch in enumerate(suffix):
        out[rows, ndig + j] = ch
    return out, ndig + len(suffix)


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


def _with_prefix(col: ByteColumn, prefix: bytes) -> ByteColumn:
    """``prefix`` written just before each (right-aligned) text."""
    if not prefix:
        return col
    n, w = col.data.shape
    p = len(prefix)
    data = np.zeros((n, w + p), dtype=np.uint8)
    data[:, p:] = col.data
    flat = data.ravel()
    rows = np.arange(n) * (w + p)
    for j, ch in enumerate(prefix):
        flat[rows + col.start + j] = ch
    return ByteColumn(data, col.start, col.length + p)


def _with_suffix(col: ByteColumn, suffix: bytes) -> ByteColumn:
    """``suffix`` written just after each text (right after ``start + length``)."""
    if not suffix:
        return col
    n, w = col.data.shape
    data = np.zeros((n, w + len(suffix)), dtype=np.uint8)
    data[:, :w] = col.data
    flat = data.ravel()
    ends = np.arange(n) * data.shape[1] + col.start + col.length
    for j, ch in enumerate(suffix):
        flat[ends + j] = ch
    return ByteColumn(data, col.start, col.length + len(suffix))


STYLES: tuple[str, ...] = ("fixed2", "json6", "int")
Affixes = tuple[tuple[bytes, bytes], ...]


@dataclass
class NumberFormatter:
    """Formats arrays of numbers as the corpus writes them; keeps its fraction tables between calls."""

    _fractions: dict[tuple[int, bool, bytes], FractionTable] = field(default_factory=dict, repr=False)
    _integers: dict[tuple[int, bytes, bytes], ByteColumn] = field(default_factory=dict, repr=False)

    def _fraction(self, places: int, trim: bool, suffix: bytes = b"") -> FractionTable:
        """``.ddd<suffix>`` for every ``places``-digit fraction (built once per formatter)."""
        key = (places, trim, suffix)
        if key not in self._fractions:
            self._fractions[key] = FractionTable.build(places, trim, suffix)
        return self._fractions[key]

    def _integer_part(self, digits: int, prefix: bytes, suffix: bytes) -> ByteColumn:
        """``prefix + [-]int + suffix`` for magnitudes below ``10**digits``: row ``neg * 10**digits + magnitude``."""
        key = (digits, prefix, suffix)
        if key not in self._integers:
            self._integers[key] = _with_suffix(_with_prefix(_int_table(10**digits - 1), prefix), suffix)
        return self._integers[key]

    def format(self, values: np.ndarray, style: str, affixes: Affixes = ((b"", b""),)) -> ByteColumn:
        """``prefix + text + suffix`` of each value, one block of ``len(values)`` rows per affix pair.

        ``style``: ``fixed2`` (``"{:.2f}"``), ``json6`` (``json.dumps(round(v, 6))``) or ``int``
        (``str``). Each row is the signed integer part with the prefix, right-aligned, then the
        fraction with the suffix, left-aligned (two table lookups); values Python must format itself
        (near-ties, exponent notation, huge values) are patched in afterwards.

        >>> NumberFormatter().format(np.array([1.5, -0.004]), "fixed2", ((b"(", b", "), (b"", b")"))).texts()
        ['(1.50, ', '(-0.00, ', '1.50)', '-0.00)']
        """
        if style not in STYLES:
            raise ValueError(f"unknown number style {style!r}")
        n = int(np.size(values))
        if style == "int":
            v = np.asarray(values).ravel().astype(np.int64)
            neg, magnitude, frac, python = v < 0, np.abs(v), None, np.zeros(n, dtype=bool)
        else:
            x = np.asarray(values, dtype=np.float64).ravel()
            places = 2 if style == "fixed2" else 6
            neg, scaled, python = _scaled(x, places)
            magnitude, frac = scaled // 10**places, scaled % 10**places
            if style == "json6":
                # repr switches to exponent notation below 1e-4 (a non-zero result under 100 millionths)
                python = python | ((scaled > 0) & (scaled < 100))
        top = int(magnitude.max()) if n else 0
        # integer parts of up to _INT_TABLE_DIGITS digits from a table kept by the formatter, longer
        # ones digit by digit
        digits = len(str(top))
        row = signed = None
        if digits <= _INT_TABLE_DIGITS:
            row = neg * 10**digits + magnitude
        else:
            signed = _signed_ints(magnitude, neg)
        parts: list[tuple[ByteColumn, FractionTable | None]] = []
        for prefix, suffix in affixes:
            int_suffix = suffix if frac is None else b""
            if signed is None:
                ints = self._integer_part(digits, prefix, int_suffix)
            else:
                ints = _with_suffix(_with_prefix(signed, prefix), int_suffix)
            parts.append((ints, self._fraction(places, style == "json6", suffix) if frac is not None else None))
        # integer parts right-aligned at one column, fractions left-aligned from it; rows are copied
        # as whole void items (one memcpy each) straight into place
        wi = max(i.width for i, _ in parts)
        wf = max((f.width for _, f in parts if f is not None), default=0)
        data = np.zeros((n * len(parts), wi + wf), dtype=np.uint8)
        start = np.empty(n * len(parts), dtype=np.int64)
        length = np.empty(n * len(parts), dtype=np.int64)
        for k, (ints, fracs) in enumerate(parts):
            rows = slice(k * n, (k + 1) * n)
            lo = wi - ints.width
            if row is None:
                data[rows, lo:wi] = ints.data
                start[rows], length[rows] = ints.start + lo, ints.length
            else:
                _take_rows(ints.data, row, data[rows, lo:wi])
                start[rows], length[rows] = ints.start[row] + lo, ints.length[row]
            if fracs is not None:
                fracs.write(frac, data[rows, wi : wi + fracs.width], length[rows])
        column = ByteColumn(data, start, length)
        where = np.flatnonzero(python)
        if where.size:
            texts = [_python_text(float(x[i]), style) for i in where.tolist()]
            rows = np.concatenate([where + k * n for k in range(len(affixes))])
            column = _patch(column, rows, [p.decode() + t + s.decode() for p, s in affixes for t in texts])
        return column

    def fixed2(self, values: np.ndarray) -> ByteColumn:
        """``"{:.2f}".format(v)`` of each value (float32 values through their exact double).

        >>> NumberFormatter().fixed2(np.array([1.005, -0.001, 2.675, 0.125, 10.3125])).texts()
        ['1.00', '-0.00', '2.67', '0.12', '10.31']
        """
        return self.format(values, "fixed2")

    def json6(self, values: np.ndarray) -> ByteColumn:
        """``json.dumps(round(float(v), 6))`` of each value.

        >>> NumberFormatter().json6(np.array([10.3100004196167, 2.0, -1e-7, 0.0078125, 1.2e-05, -3.25])).texts()
        ['10.31', '2.0', '-0.0', '0.007812', '1.2e-05', '-3.25']
        """
        return self.format(values, "json6")

    def integer(self, values: np.ndarray) -> ByteColumn:
        """``str(int(v))`` of each integer value.

        >>> NumberFormatter().integer(np.array([0, -7, 1234], dtype=np.int32)).texts()
        ['0', '-7', '1234']
        """
        return self.format(values, "int")


def _take_rows(table: np.ndarray, index: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = table[index]`` for (R, W) uint8 tables, each row one void item."""
    w = table.shape[1]
    if w == 0:
        return
    items = np.ascontiguousarray(table).view(f"V{w}").ravel()
    out.view(f"V{w}")[:, 0] = items[index]


def _python_text(v: float, style: str) -> str:
    return format(v, ".2f") if style == "fixed2" else repr(round(v, 6))


def fixed_decimal(values: np.ndarray) -> ByteColumn:
    """``"{:.2f}".format(v)`` of each value (a one-off formatter)."""
    return NumberFormatter().fixed2(values)


def json_round6(values: np.ndarray) -> ByteColumn:
    """``json.dumps(round(float(v), 6))`` of each value (a one-off formatter; builds its tables)."""
    return NumberFormatter().json6(values)


def integer(values: np.ndarray) -> ByteColumn:
    """``str(int(v))`` of each integer value."""
    return NumberFormatter().integer(values)
