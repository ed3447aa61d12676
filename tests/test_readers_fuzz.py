"""Malformed input into every text reader: only trajprep's typed errors may come out.

Each reader gets random edits of a valid sample (drop/duplicate/swap lines, replace a token, cut the
file, insert junk) and random text from the format's alphabet. It must either parse or raise a
:class:`TrajprepError`; any other exception (IndexError, ValueError, OverflowError...) fails.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from trajprep.errors import TrajprepError
from trajprep.readers.eth import read_destinations, read_groups, read_obsmat
from trajprep.readers.eth_ucy import read_benchmark_file
from trajprep.readers.gcs import read_all
from trajprep.readers.sdd import estimated_scales, h_sdd_ratios, parse_annotations
from trajprep.readers.text import read_track_table
from trajprep.readers.ucy import parse_vsp

SAMPLES: dict[str, str] = {
    "benchmark": "780\t1.0\t8.46\t3.59\n790\t1.0\t9.57\t3.79\n790\t2.0\t1.5\t-2\n",
    "trajnet": "0.0\t100.0\t757.0000\t918.5000\n12.0\t100.0\t765.0000\t918.5000\n",
    "obsmat": (
        "   7.8000000e+02   1.0000000e+00   8.4568443e+00   0.0000000e+00   3.5880664e+00   1.6717144e+00   0.0000000e+00   1.7629183e-01\n"
        "   7.8600000e+02   1.0000000e+00   9.1255301e+00   0.0000000e+00   3.6585832e+00   1.6628772e+00   0.0000000e+00   3.2672255e-01\n"
    ),
    "groups": " 1 2\n \n 2\n",
    "destinations": "  -2.0000000e+01   5.8566027e+00\n  -6.5902743e+00   6.5724367e-02\n",
    "vsp": (
        "2 - the number of splines\r\n2 - Num of control points\r\n279.000000 -123.000000 0 87.397438 - (2D point, m_id)\r\n"
        "218.000000 -123.000000 25 90.000000 - (2D point, m_id)\r\n1 - Num of control points\r\n-18.5566 -3.86098 0 148.698715\r\n"
        "1 - number of line obstacles\r\n-379.000000 -300.000000 380.000000 -300.000000 1 - left(x,y) right(x,y), type\r\n"
    ),
    "sdd": '0 793 1035 835 1097 6500 1 0 0 "Pedestrian"\n0 793 1035 835 1097 6501 0 0 1 "Pedestrian"\n1 5 5 9 9 0 0 1 0 "Biker"\n',
    "h_sdd": (
        "File\tDataset\tNr\tVersion\tFeet\tInch\tMeters\tPixel X\tPixel Y\tPixel Dist\tAverage\tDiff\tRatio\n"
        "gates_0.jpg\tGates\t0\tA\t60\t0\t18.288\t446\t112\t459.8478009\t461.1970074\t2.698412999\t0.03976968\n"
        "gates_0.jpg\tGates\t0\tB\t60\t0\t18.288\t450\t107\t462.5462139\t461.1970074\t2.698412999\t0.039537671\n"
    ),
    "scales": "gates:\n   video0:\n      scale: 0.03976968\n      certainty: 1.0\n",
    "gcs": "525\r\n122\r\n0\r\n541\r\n141\r\n20\r\n546\r\n156\r\n40\r\n",
}

JUNK = ["", "nan", "inf", "-1", "1e999", "1.5", "x", '"Horse"', "99999999999999999999999", "-", " - ", "\t", "\r", "1_0", "+-1", "\x00", "é"]


@st.composite
def mutated(draw, sample: str) -> str:
    """A valid sample with a few random line/token edits."""
    lines = sample.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["drop", "dup", "swap", "token", "cut", "insert"]))
        if not lines:
            lines = [draw(st.sampled_from(JUNK)) + "\n"]
            continue
        i = draw(st.integers(0, len(lines) - 1))
        if op == "drop":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap" and len(lines) > 1:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "token":
            tokens = lines[i].split(" ") if " " in lines[i] else lines[i].split("\t")
            k = draw(st.integers(0, len(tokens) - 1))
            tokens[k] = draw(st.sampled_from(JUNK) | st.text(max_size=6))
            lines[i] = (" " if " " in lines[i] else "\t").join(tokens)
        elif op == "cut":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        else:
            lines.insert(i, draw(st.sampled_from(JUNK) | st.text(alphabet="0123456789 .-e\t\n\"", max_size=20)) + "\n")
    return "".join(lines)


def contents(sample: str):
    noise = st.text(alphabet=sorted(set(sample)) + ["\n", "x", "é"], max_size=200)
    return mutated(sample) | noise | st.binary(max_size=40).map(lambda b: b.decode("latin-1"))


def write(path: Path, text: str) -> Path:
    path.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    return path


def only_typed_errors(call: Callable[[], object]) -> None:
    try:
        call()
    except TrajprepError:
        pass


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

READERS: dict[str, Callable[[Path], object]] = {
    "benchmark": read_benchmark_file,
    "trajnet": read_track_table,
    "obsmat": read_obsmat,
    "groups": lambda p: read_groups(p, np.array([1, 2, 3])),
    "destinations": read_destinations,
    "vsp": parse_vsp,
    "sdd": parse_annotations,
    "h_sdd": h_sdd_ratios,
    "scales": estimated_scales,
}


@pytest.mark.parametrize("kind", list(READERS))
def test_text_reader_raises_only_typed_errors(scratch: Path, kind: str) -> None:
    path = scratch / f"{kind}.txt"
    reader = READERS[kind]

    @FUZZ
    @given(text=contents(SAMPLES[kind]))
    def check(text: str) -> None:
        write(path, text)
        only_typed_errors(lambda: reader(path))

    check()


def test_gcs_reader_raises_only_typed_errors(scratch: Path) -> None:
    """Two annotation files, one fuzzed, through the whole-folder reader (frame checks included)."""
    root = scratch / "gcs-root"
    folder = root / "gcs" / "Annotation"
    folder.mkdir(parents=True)
    write(folder / "000001.txt", SAMPLES["gcs"])

    @FUZZ
    @given(text=contents(SAMPLES["gcs"]))
    def check(text: str) -> None:
        write(folder / "000002.txt", text)
        only_typed_errors(lambda: read_all(root))

    check()


def test_valid_samples_parse(scratch: Path) -> None:
    """The unmutated samples are valid (so the fuzzing starts from real formats)."""
    for kind, reader in READERS.items():
        reader(write(scratch / f"ok-{kind}.txt", SAMPLES[kind]))
    root = scratch / "gcs-ok"
    (root / "gcs" / "Annotation").mkdir(parents=True)
    write(root / "gcs/Annotation/000001.txt", SAMPLES["gcs"])
    assert read_all(root)[1].tolist() == [[525, 122, 0], [541, 141, 20], [546, 156, 40]]
