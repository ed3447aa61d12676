"""The Arrow path of the spec reader's delimited files (trajprep/readers/spec_reader.py: ``_arrow_rows``)
against its token path (``read_delimited_tokens``, every line split in Python).

A file of plain numbers is parsed by Arrow's CSV reader and checked over the parsed columns; anything
that check does not accept goes to the token path, which names the error. So for every file the two
must agree: the same rows (values, dtypes, line numbers) or the same typed error (class, file, line,
value, problem). Proven on every short token Arrow could see, on random files (hypothesis: numbers
written many ways, CRLF, blank and comment lines, headers, wrong widths, bad tokens), and on a larger
file with one defect at a known line; and the fast path is really taken for clean files.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from trajprep.errors import TrajprepError
from trajprep.readers.spec import parse_spec
from trajprep.readers.spec_reader import _arrow_rows, read_delimited, read_delimited_tokens
from trajprep.readers.text import NUMBER, read_bytes

SPEC = {"name": "fast", "frame_rate": 2.5, "files": [{"glob": "*.csv"}],
        "format": {"delimiter": "comma", "header": True}, "columns": {"frame": "frame", "agent": "id", "x": "x", "y": "y"}}


def spec_of(delimiter: str = "comma", header: bool = True, comment: str | None = None, clock: str = "frame"):
    fmt = {"delimiter": delimiter, "header": header, **({"comment": comment} if comment else {})}
    columns = {"frame": "frame", "agent": "id", "x": "x", "y": "y"} if header else {"frame": 1, "agent": 2, "x": 3, "y": 4}
    if clock == "time":
        columns = {("time" if k == "frame" else k): ("t" if v == "frame" else v) for k, v in columns.items()}
    return parse_spec({**SPEC, "format": fmt, "columns": columns}, "fast.toml")


def outcome(read, spec, path: Path):
    """What a reader makes of a file: its arrays, or the error it raised (all it says)."""
    try:
        rows = read(spec, path, 1e6)
    except TrajprepError as exc:
        return ("error", type(exc).__name__, str(exc), getattr(exc, "line", None), repr(getattr(exc, "value", None)))
    return ("rows", *((a.dtype.str, a.shape, a.tobytes()) for a in (rows.clock, rows.agents, np.ascontiguousarray(rows.xy), rows.lines)),
            rows.classes, rows.scenes, rows.missing)


def arrow_grammar(token: str) -> float | None:
    """Arrow's float64 of one CSV cell as the spec reader asks for it (None: refused)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        table = pacsv.read_csv(
            pa.py_buffer(f"{token},1\n".encode()),
            read_options=pacsv.ReadOptions(use_threads=False, column_names=["a", "b"]),
            parse_options=pacsv.ParseOptions(delimiter=",", quote_char=False, double_quote=False, escape_char=False, ignore_empty_lines=True),
            convert_options=pacsv.ConvertOptions(column_types={"a": pa.float64(), "b": pa.float64()}, null_values=[],
                                                 strings_can_be_null=False, quoted_strings_can_be_null=False),
        )
    except pa.ArrowInvalid:
        return None
    return None if table.column("a").null_count else table.column("a")[0].as_py()


def test_arrow_accepts_exactly_numbers_on_the_allowed_characters() -> None:
    """Every cell of up to three characters of ``01eE.+-``, space and tab, and of four of ``0e.+-``,
    space and tab: what Arrow accepts is a NUMBER once its spaces and tabs are stripped (as the token
    path strips cells), with float()'s value."""
    short = (chars for n in range(4) for chars in itertools.product("01eE.+- \t", repeat=n))
    for chars in itertools.chain(short, itertools.product("0e.+- \t", repeat=4)):
        token = "".join(chars)
        value = arrow_grammar(token)
        if value is not None:
            assert NUMBER.fullmatch(token.strip()) and value == float(token.strip()), repr(token)
    # the common forms are taken, so plain files stay on the fast path
    assert all(arrow_grammar(t) is not None for t in ("1", "-1", "+1", "1.", ".5", "1e5", "1E+05", "-2.5e-3", " 1 ", "\t1"))


def test_arrow_rounds_as_float() -> None:
    """Long, tiny and huge decimals (20+ digits, exponents to +-300, halfway cases): Arrow's value is float()'s."""
    rng = np.random.default_rng(0)
    tokens = ["0.1", "2.5", "1e300", "-1.7976931348623157e308", "2.2250738585072014e-308", "9007199254740993",
              "0.30000000000000000555", "123456789012345678901234567890", "1.00000000000000011102230246251565404236316680908203125"]
    tokens += [f"{m}e{e}" for m, e in zip(rng.integers(1, 10**18, 200), rng.integers(-300, 300, 200))]
    tokens += [repr(float(v)) for v in rng.normal(0, 1e5, 200)]
    for token in tokens:
        assert arrow_grammar(token) == float(token), token


def write(path: Path, text: str) -> Path:
    path.write_bytes(text.encode())
    return path


def crowd_text(rows: int = 3000) -> list[str]:
    rng = np.random.default_rng(1)
    return [f"{i // 10},{i % 10},{rng.uniform(-50, 50):.3f},{rng.uniform(-50, 50):.3f}" for i in range(rows)]


def test_clean_file_takes_the_arrow_path(tmp_path: Path) -> None:
    """A clean CSV (header, LF or CRLF, no trailing newline, blank lines inside) is read by Arrow (not
    None) with exactly the token path's rows and line numbers."""
    lines = crowd_text()
    cases = {"lf": "frame,id,x,y\n" + "\n".join(lines) + "\n", "crlf": "frame,id,x,y\r\n" + "\r\n".join(lines),
             "blanks": "\n\nframe,id,x,y\n\n" + "\n".join(lines[:100]) + "\n\n\n" + "\n".join(lines[100:]) + "\n\n"}
    spec = spec_of()
    for name, text in cases.items():
        path = write(tmp_path / f"{name}.csv", text)
        assert _arrow_rows(spec, read_bytes(path), ",", 1e6) is not None, name
        assert outcome(read_delimited, spec, path) == outcome(read_delimited_tokens, spec, path), name
    rows = read_delimited(spec, tmp_path / "blanks.csv", 1e6)
    assert rows.lines[0] == 5 and rows.lines[100] == 107 and len(rows.lines) == 3000


DEFECTS = {
    "not a number": "10,1,abc,2.0", "empty cell": "10,1,,2.0", "too few columns": "10,1,2.0", "too many": "10,1,2.0,3,4",
    "frame not integral": "10.5,1,1,2", "negative frame": "-10,1,1,2", "frame too large": "100000001,1,1,2",
    "agent not integral": "10,1.5,1,2", "agent too large": "10,1e17,1,2", "beyond the bound": "10,1,1e7,2",
    "nan": "10,1,nan,2", "inf": "10,1,1,inf", "overflow": "10,1,1e400,2", "underflow": "10,1,1e-400,2",
    "zero run underflow": "10,1,0." + "0" * 400 + "1,2", "lone CR": "10,1,1\r,2", "quoted": '10,1,"1",2',
    "a comment after the data": "# late", "spaces only": "   ", "unicode digit": "10,1,\u0661,2", "a dot": "10,1,.,2",
}


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_defect_at_a_known_line_same_error(tmp_path: Path, defect: str) -> None:
    """One defect at line 2,001 of a 3,001-line file: the same outcome as the token path — for a bad
    value the same InputFormatError naming the file, line 2,001 and the value."""
    lines = crowd_text()
    lines[1999] = DEFECTS[defect]
    path = write(tmp_path / "walk.csv", "frame,id,x,y\n" + "\n".join(lines) + "\n")
    spec = spec_of(comment="#")
    got = outcome(read_delimited, spec, path)
    assert got == outcome(read_delimited_tokens, spec, path)
    if defect in ("quoted", "a comment after the data", "spaces only"):  # a quoted number, a skipped line
        assert got[0] == "rows" and len(np.frombuffer(got[4][2], dtype=np.int64)) == 3000 - (defect != "quoted")
    else:
        assert got[0] == "error" and got[3] == 2001 and got[2].startswith(f"{path}:2001: "), got[:4]


def test_time_clock_and_no_header(tmp_path: Path) -> None:
    """Seconds as the clock (a float column, negative refused) and columns by position, tab- and
    semicolon-delimited: the Arrow path's rows are the token path's."""
    lines = [f"{i * 0.4:.1f}\t{i % 7}\t{i * 0.1:.2f}\t{-i * 0.2:.2f}" for i in range(500)]
    for delimiter, sep in (("tab", "\t"), ("semicolon", ";")):
        spec = spec_of(delimiter, header=False, clock="time")
        path = write(tmp_path / f"{delimiter}.csv", "\n".join(line.replace("\t", sep) for line in lines))
        assert _arrow_rows(spec, read_bytes(path), sep, 1e6) is not None
        assert outcome(read_delimited, spec, path) == outcome(read_delimited_tokens, spec, path)
        write(path, "\n".join(lines[:3]).replace("\t", sep) + f"\n-1{sep}1{sep}1{sep}1\n")
        got = outcome(read_delimited, spec, path)
        assert got == outcome(read_delimited_tokens, spec, path) and got[0] == "error" and got[3] == 4


good_number = st.one_of(
    st.integers(-5, 10**6).map(str),
    st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: f"{v:.3f}"),
    st.floats(-1e6, 1e6, allow_nan=False).filter(lambda v: v == 0 or abs(v) > 1e-90).map(repr),
    st.sampled_from(["0", "-0", "+1", "1.", ".5", "1e5", "1E+05", "2.5e-3", " 3 ", "\t4", "00000000000000000000001", "1" * 25]),
)
bad_cell = st.one_of(  # or doubtful: exponents <= -100 take the token path, which checks for underflow
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["1e-400", "1e400", "e5", ".", "-", "+", "1e", "1-2", "", "x", "nan", "0." + "0" * 210 + "1", '"7"', "1 2", "2.5"]),
)


@st.composite
def csv_files(draw, clock: str):
    """(text, header, delimiter name, comment): rows of good numbers, and in about half the files a
    defect or two (a bad cell, a short row, a blank or comment line)."""
    delimiter = draw(st.sampled_from(["comma", "tab", "semicolon"]))
    sep = {"comma": ",", "tab": "\t", "semicolon": ";"}[delimiter]
    header = draw(st.booleans())
    ncols = draw(st.sampled_from([4, 4, 4, 5, 3]))
    rows = [[str(i), str(draw(st.integers(0, 3))), *(draw(good_number) for _ in range(ncols - 2))] for i in range(draw(st.integers(0, 12)))]
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 2])) if rows else 0):
        row = draw(st.integers(0, len(rows) - 1))
        kind = draw(st.sampled_from(["cell", "cell", "short", "line"]))
        if kind == "cell" and len(rows[row]) == ncols:
            rows[row][draw(st.integers(0, ncols - 1))] = draw(bad_cell)
        elif kind == "short" and len(rows[row]) > 1:
            rows[row] = rows[row][: draw(st.integers(0, ncols - 1))]
        elif kind == "line":
            rows.insert(row, [draw(st.sampled_from(["", " ", "# c", "\t"]))])
    names = ["frame" if clock == "frame" else "t", "id", "x", "y", "extra"][:ncols]
    prefix = draw(st.sampled_from(["", "# note\n", "\n", "#\n\n"])) + (sep.join(names) + "\n" if header else "")
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    text = prefix.replace("\n", newline) + newline.join(sep.join(row) for row in rows) + draw(st.sampled_from(["", newline, newline * 2]))
    return text, header, delimiter, draw(st.sampled_from([None, "#"]))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), clock=st.sampled_from(["frame", "time"]))
def test_random_files_same_as_token_path(data, clock: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    """Random delimited files: read_delimited (Arrow first) gives exactly what the token path gives —
    the same rows and lines, or the same error."""
    text, header, delimiter, comment = data.draw(csv_files(clock))
    spec = spec_of(delimiter, header, comment, clock)
    path = write(tmp_path_factory.mktemp("fast") / "a.csv", text)
    assert outcome(read_delimited, spec, path) == outcome(read_delimited_tokens, spec, path)
