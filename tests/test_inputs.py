"""Bad inputs into the real readers and the real ``trajprep ingest`` (issue #11, part 4).

Each test builds a data root (``mirror``: symlinks to the real files, some replaced) or a tiny
synthetic one, runs a reader's ``read`` (or a reader function, or the CLI) and checks the typed
error: its class, file, line and value. Cases: numbers Python's ``float()`` takes but trajprep does
not (Unicode digits, underscores, odd whitespace), underflow/overflow/coordinate bound, homographies
mapping a point to infinity, negative/absurd/off-grid frames, empty files, BOM and CRLF (accepted),
stray files in GCS ``Annotation/`` (skipped with a warning), ``H.json`` numbers as strings, image
pixel limits, unreadable paths.
"""

from __future__ import annotations

import json
import os
import struct
import warnings
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from trajprep.errors import InputFormatError, MissingInputError, SkippedInputWarning, TrajprepError, UnreadableInputError
from trajprep.readers import ReaderOptions, get_reader
from trajprep.readers.base import load_homography_txt
from trajprep.readers.eth import read_destinations, read_groups, read_obsmat
from trajprep.readers.eth_ucy import read_benchmark_file
from trajprep.readers.gcs import load_homography_json, read_all
from trajprep.readers.sdd import estimated_scales, h_sdd_ratios, parse_annotations
from trajprep.readers.text import read_track_table
from trajprep.readers.ucy import parse_vsp

BENCH = "eth-ucy/all_data/biwi_eth.txt"
TRAJNET = "sdd/trajnet-ynet-pixel/test/quad_0.txt"
TRAJNET_FILES = ("sdd/reference/quad", "sdd/H_SDD.txt", "sdd/estimated_scales.yaml")
ETH_FILES = ("eth-official/ewap_dataset", "eth-ucy/image/seq_eth_reference.png", "eth-ucy/image/seq_hotel_reference.png")
SDD_FILES = ("sdd/annotations/quad/video3", "sdd/reference", "sdd/H_SDD.txt", "sdd/estimated_scales.yaml")
SDD_ANN = "sdd/annotations/quad/video3/annotations.txt"
OBSMAT = "eth-official/ewap_dataset/seq_eth/obsmat.txt"
VSP_OK = "1 - the number of splines\n2 - Num of control points\n0 0 0 0\n10 0 10 0\n"
H_SDD_HEADER = "File\tDataset\tNr\tVersion\tFeet\tInch\tMeters\tPixel X\tPixel Y\tPixel Dist\tAverage\tDiff\tRatio\n"


def refused(call: Callable[[], object], path: Path | None, line: int | None, problem: str, value: object = None) -> InputFormatError:
    """Run ``call``; it must raise InputFormatError naming ``path``, ``line``, ``problem`` (and ``value``)."""
    with pytest.raises(InputFormatError) as info:
        call()
    err = info.value
    assert problem in err.problem, str(err)
    assert err.line == line, str(err)
    if path is not None:
        assert err.path == path, str(err)
    if value is not None:
        assert err.value == value, str(err)
    return err


def read(dataset: str, root: Path, **options: object):
    return get_reader(dataset)(**options).read(root)


def bench_root(mirror, content: str | bytes, **more: str | bytes | None) -> Path:
    """The real eth-ucy homographies and images, and one benchmark file (biwi_eth, all_data) replaced."""
    data = content.encode("utf-8") if isinstance(content, str) else content
    return mirror("eth-ucy/homography", "eth-ucy/image", replace={BENCH: data, **more})


def trajnet_root(mirror, content: str, **more: str | bytes | None) -> Path:
    return mirror(*TRAJNET_FILES, replace={TRAJNET: content.encode("utf-8"), **more})


def gcs_root(root: Path, data_root: Path, files: dict[str, str | bytes], h_json: str | bytes | None = None) -> Path:
    """A GCS data root: the real H.json and reference.jpg (unless ``h_json``), synthetic annotation files."""
    (root / "gcs/Annotation").mkdir(parents=True)
    if h_json is None:
        (root / "gcs/H.json").symlink_to(data_root / "gcs/H.json")
    else:
        (root / "gcs/H.json").write_bytes(h_json.encode() if isinstance(h_json, str) else h_json)
    (root / "gcs/reference.jpg").symlink_to(data_root / "gcs/reference.jpg")
    for name, text in files.items():
        (root / "gcs/Annotation" / name).write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return root


GCS_TRACK = "10\n10\n0\n30\n10\n20\n30\n50\n40\n"


def png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width`` x ``height`` (no pixel data: enough for a header check)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", b"") + chunk(b"IEND", b"")


# ------------------------------------------------------------------ numbers float() takes, trajprep does not

NOT_ASCII_NUMBERS = ["١٢", "٣.٥", "１", "８.４６", "1_0.5", "8.4_6", "1e1_0"]


@pytest.mark.parametrize("token", NOT_ASCII_NUMBERS)
def test_benchmark_refuses_numbers_only_python_accepts(mirror, token: str) -> None:
    """Arabic-Indic and full-width digits and underscores, which float() and numpy's string conversion
    accept ('1_0.5' is 10.5), are refused in a benchmark coordinate with file, line and token."""
    assert float(token) == np.array([token], dtype=np.float64)[0]  # the trap: both would take it
    root = bench_root(mirror, f"780\t1.0\t8.46\t3.59\n790\t1.0\t{token}\t3.79\n")
    refused(lambda: read("eth-ucy", root), root / BENCH, 2, "not a plain ASCII decimal number", token)


def test_benchmark_refuses_full_width_frame(mirror) -> None:
    """A full-width frame id ('７９０') in the integral frame column is refused, not read as 790."""
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n７９０\t1.0\t9.57\t3.79\n")
    refused(lambda: read("eth-ucy", root), root / BENCH, 2, "not a plain ASCII decimal number", "７９０")


def test_trajnet_refuses_full_width_pixel(mirror) -> None:
    """sdd-trajnet (tab-separated pixels): a full-width digit in x is refused with file:line."""
    root = trajnet_root(mirror, "0\t1\t5.0\t6.0\n12\t1\t１5.0\t7.0\n")
    refused(lambda: read("sdd-trajnet", root), root / TRAJNET, 2, "not a plain ASCII decimal number", "１5.0")


def test_obsmat_refuses_underscore(mirror) -> None:
    """ETH obsmat.txt: '8.4_56' (float() gives 8.456) in pos_x is refused."""
    root = mirror(*ETH_FILES, replace={OBSMAT: "780 1 8.4_56 0 3.5 0 0 0\n"})
    refused(lambda: read("eth", root), root / OBSMAT, 1, "not a plain ASCII decimal number", "8.4_56")


def test_sdd_annotations_refuse_arabic_digits(mirror) -> None:
    """SDD annotations (numbers then a quoted label, the labelled fast path): Arabic-Indic digits in a box corner."""
    root = mirror(*SDD_FILES, replace={SDD_ANN: '0 10 10 20 20 0 0 0 0 "Pedestrian"\n0 ١٠ 10 20 20 12 0 0 0 "Pedestrian"\n'})
    refused(lambda: read("sdd", root), root / SDD_ANN, 2, "not a plain ASCII decimal number", "١٠")


@pytest.mark.parametrize("token", ["١٢", "1_0", "１２"])
def test_gcs_refuses_non_ascii_integers(tmp_path: Path, data_root: Path, token: str) -> None:
    """GCS annotation (one integer a line): Unicode digits and underscores are not integers."""
    root = gcs_root(tmp_path, data_root, {"000001.txt": f"10\n{token}\n0\n"})
    refused(lambda: read("gcs", root), root / "gcs/Annotation/000001.txt", 2, "not an integer", token)


def test_vsp_refuses_arabic_digits_in_point_and_header(tmp_path: Path) -> None:
    """UCY .vsp: Arabic-Indic digits in a control point, and in the spline count (regex \\d is ASCII-only)."""
    path = tmp_path / "x.vsp"
    path.write_text(VSP_OK.replace("10 0 10 0", "١٠ 0 10 0"), encoding="utf-8")
    refused(lambda: parse_vsp(path), path, 4, "not a plain ASCII decimal number", "١٠")
    path.write_text(VSP_OK.replace("1 - the", "١ - the"), encoding="utf-8")
    refused(lambda: parse_vsp(path), path, 1, "the number of splines")


def test_scale_tables_refuse_underscores(tmp_path: Path) -> None:
    """H_SDD.txt's Ratio and estimated_scales.yaml's scale: '0.0_4' (float() and YAML 1.1 take it) is refused,
    and so is a scale written as a quoted string."""
    h = tmp_path / "H_SDD.txt"
    h.write_text(H_SDD_HEADER + "quad_0.jpg\tQuad\t0\tA\t42\t1\t12.827\t293\t26\t294.15\t294.15\t0\t0.0_4\n")
    refused(lambda: h_sdd_ratios(h), h, 2, "not a plain ASCII decimal number", "0.0_4")
    y = tmp_path / "scales.yaml"
    y.write_text("quad:\n  video0:\n    scale: 0.0_4\n    certainty: 1.0\n")
    refused(lambda: estimated_scales(y), y, 3, "not a plain ASCII decimal number", "0.0_4")
    y.write_text('quad:\n  video0:\n    scale: "0.04"\n')
    refused(lambda: estimated_scales(y), y, 3, "must be a plain number", "0.04")


def test_homography_txt_refuses_unicode_digits(tmp_path: Path) -> None:
    """A homography text file with an Arabic-Indic digit is refused (line and token)."""
    path = tmp_path / "H.txt"
    path.write_text("1 0 0\n0 ١ 0\n0 0 1\n", encoding="utf-8")
    refused(lambda: load_homography_txt(path), path, 2, "not a plain ASCII decimal number", "١")


@pytest.mark.parametrize("sep", ["\xa0", "\u3000", "\u2003", "\x0b", "\x0c", "\x1c", "\x85", "\r"])
def test_benchmark_refuses_other_whitespace(mirror, sep: str) -> None:
    """Only spaces and tabs separate fields: str.split() would also split on NBSP, ideographic space,
    vertical tab, file separator, NEL, a lone CR... each is refused naming the line and character."""
    root = bench_root(mirror, f"780\t1.0\t8.46\t3.59\n790\t1.0\t9.57{sep}3.79\n")
    refused(lambda: read("eth-ucy", root), root / BENCH, 2, "unexpected whitespace character", sep)


# ------------------------------------------------------------------ finite, underflow, overflow, coordinate bound


@pytest.mark.parametrize(
    "row, value, problem",
    [
        ("790\t1.0\t1e-400\t3.79", "1e-400", "underflows to 0.0"),
        ("790\t1.0\t-2.5E-0400\t3.79", "-2.5E-0400", "underflows to 0.0"),
        ("790\t1.0\t0." + "0" * 330 + "1\t3.79", "0." + "0" * 330 + "1", "underflows to 0.0"),
        ("1e-400\t1.0\t9.57\t3.79", "1e-400", "underflows to 0.0"),  # in the frame column: not frame 0
        ("790\t1.0\t1e999\t3.79", "1e999", "overflows float64"),
        ("790\t1.0\t1e308\t3.79", "1e308", "coordinate beyond ±1e+06"),
        ("790\t1.0\t9.57\t-2000000", "-2000000", "coordinate beyond ±1e+06"),
        ("790\t1.0\tInfinity\t3.79", "Infinity", "non-finite"),
        ("790\t1.0\t-nan\t3.79", "-nan", "non-finite"),
    ],
)
def test_benchmark_refuses_underflow_overflow_and_far_coordinates(mirror, row: str, value: str, problem: str) -> None:
    """A nonzero literal that parses to 0.0, one that overflows, a coordinate beyond 1e6 m (the default
    ReaderOptions.max_abs_coordinate) and non-finite spellings are refused with file:line and the token."""
    root = bench_root(mirror, f"780\t1.0\t8.46\t3.59\n{row}\n")
    refused(lambda: read("eth-ucy", root), root / BENCH, 2, problem, value)


def test_subnormal_is_kept(tmp_path: Path) -> None:
    """'1e-310' is tiny but not zero (a subnormal float64): accepted as written, not an underflow."""
    path = tmp_path / "t.txt"
    path.write_text("0 1 1e-310 2\n10 1 3 4\n")
    assert read_benchmark_file(path)[2][0, 0] == 1e-310


@pytest.mark.parametrize(
    "kind, content, line, value, problem",
    [
        ("obsmat", "780 1 8.4 0 3.5 1e308 0 0\n", 1, "1e308", "coordinate beyond"),  # even an unused velocity
        ("obsmat", "780 1 8.4 0 3.5 1e-400 0 0\n", 1, "1e-400", "underflows"),
        ("destinations", "1 2\n3 4e7\n", 2, "4e7", "coordinate beyond"),
        ("vsp", VSP_OK.replace("10 0 10 0", "1e308 0 10 0"), 4, "1e308", "coordinate beyond"),
        ("vsp", VSP_OK.replace("10 0 10 0", "1e-400 0 10 0"), 4, "1e-400", "underflows"),
        ("vsp", VSP_OK.replace("10 0 10 0", "10 0 10 1e999"), 4, "1e999", "overflows"),
        ("sdd", '0 10 10 20 2e7 0 0 0 0 "Pedestrian"\n', 1, "2e7", "coordinate beyond"),
        ("gcs", "2000000\n10\n0\n", 1, 2000000, "coordinate beyond"),
    ],
)
def test_other_readers_refuse_overflow_and_underflow(tmp_path: Path, kind: str, content: str, line: int, value: object, problem: str) -> None:
    """The same rules in obsmat.txt, destinations.txt, .vsp, SDD annotations and GCS annotations."""
    path = tmp_path / ("000001.txt" if kind == "gcs" else f"{kind}.txt")
    path.write_text(content)
    refused(lambda: read_kind(kind, path, tmp_path), path, line, problem, value)


def read_kind(kind: str, path: Path, tmp_path: Path):
    """Parse ``path`` with the reader function of input kind ``kind``."""
    return {
        "trajnet": lambda: read_track_table(path),
        "obsmat": lambda: read_obsmat(path),
        "destinations": lambda: read_destinations(path),
        "groups": lambda: read_groups(path, np.array([1, 2])),
        "sdd": lambda: parse_annotations(path),
        "vsp": lambda: parse_vsp(path),
        "h_sdd": lambda: h_sdd_ratios(path),
        "scales": lambda: estimated_scales(path),
        "homography": lambda: load_homography_txt(path),
        "gcs": lambda: gcs_read_one(tmp_path, path),
    }[kind]()


def gcs_read_one(tmp_path: Path, path: Path):
    root = tmp_path / "gcs-root"
    (root / "gcs/Annotation").mkdir(parents=True, exist_ok=True)
    target = root / "gcs/Annotation" / path.name
    if not target.exists():
        target.symlink_to(path)
    try:
        return read_all(root)
    except InputFormatError as exc:  # report the file as written, not the link
        raise InputFormatError(path, exc.line, exc.value, exc.problem) from exc


def test_coordinate_bound_is_an_option(mirror) -> None:
    """ReaderOptions.max_abs_coordinate sets the bound: 10 m refuses the real biwi_eth (x up to 14.42 m)
    naming the real file's first such line; the default (1e6) keeps every real row."""
    root = mirror("eth-ucy/homography", "eth-ucy/image", BENCH)
    assert read("eth-ucy", root).tracks.height == 5492
    refused(lambda: read("eth-ucy", root, max_abs_coordinate=10.0), root / BENCH, 3, "coordinate beyond ±10", "10.67")


@pytest.mark.parametrize("options", [{"max_abs_coordinate": float("inf")}, {"max_abs_coordinate": 1e300}, {"max_abs_coordinate": 0.0},
                                     {"max_abs_coordinate": float("nan")}, {"max_image_pixels": 0}])
def test_bad_options_are_refused(options: dict[str, object]) -> None:
    """A bound that is not finite, is not positive or would let values overflow float32 later (> 1e30)
    is a typed error, as is a non-positive pixel limit."""
    with pytest.raises(TrajprepError, match=r"ReaderOptions\.max_(abs_coordinate|image_pixels) must be"):
        ReaderOptions(**options)


# ------------------------------------------------------------------ homographies mapping a point to infinity


def test_benchmark_point_mapped_to_infinity(mirror) -> None:
    """biwi_eth's pixels are inv(H) of its metres: a projective H whose inverse sends (1, 2) to the line at
    infinity (third coordinate 0) is an error naming the benchmark file, the line and the point."""
    g = "1 0 0\n0 1 0\n1 0 -1\n"  # an involution: inv(H) = H, third coordinate x - 1
    root = bench_root(mirror, "780\t1.0\t3.0\t2.0\n790\t1.0\t1.0\t2.0\n", **{"eth-ucy/homography/biwi_eth_H.txt": g})
    err = refused(lambda: read("eth-ucy", root), root / BENCH, 2, "pixels through inv(biwi_eth_H.txt): non-finite")
    assert err.value.startswith("(1, 2) -> (")


def test_benchmark_point_mapped_beyond_the_bound(mirror) -> None:
    """The same homography just off the line at infinity: (1.0000001, 2) maps to ~1e7 px, beyond the bound."""
    root = bench_root(mirror, "780\t1.0\t1.0000001\t2.0\n", **{"eth-ucy/homography/biwi_eth_H.txt": "1 0 0\n0 1 0\n1 0 -1\n"})
    refused(lambda: read("eth-ucy", root), root / BENCH, 1, "pixels through inv(biwi_eth_H.txt): beyond ±1e+06")


def test_gcs_pixel_mapped_to_infinity(tmp_path: Path, data_root: Path) -> None:
    """GCS metres are H.json of the interpolated pixels: a homog sending x = 20 px to infinity fails on the row
    at frame 10 (interpolated x = 20), naming the agent's file and the line of the sample before it."""
    homog = {"homog": [[1, 0, 0], [0, 1, 0], [1, 0, -20]]}
    root = gcs_root(tmp_path, data_root, {"000001.txt": GCS_TRACK}, h_json=json.dumps(homog))
    err = refused(lambda: read("gcs", root), root / "gcs/Annotation/000001.txt", 1, "metres through H.json: non-finite")
    assert err.value.startswith("(20, 10) -> (")


def test_ucy_pixel_mapped_to_infinity(mirror) -> None:
    """UCY metres are the students03 matrix of the centred pixels: one sending x = 0 to infinity fails on
    the first resampled point of crowds_zara01, naming the .vsp file and the control point's line."""
    h = "1 0 1\n0 1 0\n1 0 0\n"  # third coordinate = centred x
    root = mirror("ucy-official", "eth-ucy/image", replace={"ucy-official/crowds_zara01.vsp": VSP_OK, "ucy-official/homography-opentraj/students03_H.txt": h})
    refused(lambda: read("ucy", root), root / "ucy-official/crowds_zara01.vsp", 3, "metres through students03_H.txt: non-finite")


def test_sdd_scale_overflowing_the_bound(mirror) -> None:
    """sdd-trajnet metres are pixels x the H_SDD ratio: a ratio of 1e5 m/px takes 50 px beyond 1e6 m (line 2);
    a ratio of 1e300 is refused in H_SDD.txt itself."""
    row = "quad_0.jpg\tQuad\t0\tA\t42\t1\t12.827\t293\t26\t294.15\t294.15\t0\t{}\n"
    root = trajnet_root(mirror, "0\t1\t5.0\t6.0\n12\t1\t50.0\t7.0\n", **{"sdd/H_SDD.txt": H_SDD_HEADER + row.format("1e5")})
    refused(lambda: read("sdd-trajnet", root), root / TRAJNET, 2, "metres (pixels x scale 100000 from H_SDD.txt): beyond")
    (root / "sdd/H_SDD.txt").write_text(H_SDD_HEADER + row.format("1e300"))
    refused(lambda: read("sdd-trajnet", root), root / "sdd/H_SDD.txt", 2, "ratio must be a positive number below", "1e300")


# ------------------------------------------------------------------ frames


@pytest.mark.parametrize("frame", ["-10", "1000000000", "99999999990"])
def test_benchmark_refuses_negative_and_absurd_frames(mirror, frame: str) -> None:
    """A negative frame or one beyond 10^8 (46 days at 25 fps) in a benchmark file is refused."""
    root = bench_root(mirror, f"780\t1.0\t8.46\t3.59\n{frame}\t2.0\t9.57\t3.79\n")
    refused(lambda: read("eth-ucy", root), root / BENCH, 2, "frame outside 0..100000000")


def test_trajnet_obsmat_vsp_sdd_gcs_refuse_absurd_frames(mirror, tmp_path: Path, data_root: Path) -> None:
    """The frame range holds in every reader: sdd-trajnet (10^9+8, on its 12-grid), obsmat (-6), .vsp (10^9),
    SDD annotations (-12) and GCS (10^9)."""
    root = trajnet_root(mirror, "0\t1\t5.0\t6.0\n1000000008\t1\t5.0\t7.0\n")
    refused(lambda: read("sdd-trajnet", root), root / TRAJNET, 2, "frame outside")
    obsmat = tmp_path / "obsmat.txt"
    obsmat.write_text("-6 1 8.4 0 3.5 0 0 0\n")
    refused(lambda: read_obsmat(obsmat), obsmat, 1, "frame outside")
    vsp = tmp_path / "x.vsp"
    vsp.write_text(VSP_OK.replace("10 0 10 0", "10 0 1000000000 0"))
    refused(lambda: parse_vsp(vsp), vsp, 4, "frame outside")
    sdd = tmp_path / "annotations.txt"
    sdd.write_text('0 10 10 20 20 -12 0 0 0 "Pedestrian"\n')
    refused(lambda: parse_annotations(sdd), sdd, 1, "frame outside")
    root = gcs_root(tmp_path / "gcs", data_root, {"000001.txt": "10\n10\n0\n20\n20\n1000000000\n"})
    refused(lambda: read("gcs", root), root / "gcs/Annotation/000001.txt", 6, "frame outside")


def test_off_grid_benchmark_frame_through_the_cli(mirror, tmp_path: Path, cli) -> None:
    """`trajprep ingest eth-ucy` with frame 785 (not a multiple of 10) exits 2 and names file:line and frame."""
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n785\t1.0\t9.57\t3.79\n")
    proc = cli("ingest", "--data", root, "--out", tmp_path / "store", "eth-ucy", check=False)
    assert proc.returncode == 2
    assert f"{root / BENCH}:2: frame not on the 10-frame grid" in proc.stderr and "785" in proc.stderr


def test_off_grid_trajnet_frame(mirror) -> None:
    """sdd-trajnet frames are on the 12-frame grid: 18 is refused with file:line."""
    root = trajnet_root(mirror, "0\t1\t5.0\t6.0\n18\t1\t5.0\t7.0\n")
    refused(lambda: read("sdd-trajnet", root), root / TRAJNET, 2, "frame not on the 12-frame grid", 18)


def test_every_real_benchmark_file_is_on_its_grid(data_root: Path) -> None:
    """The grid checks refuse no real file: all 24 eth-ucy files (biwi_eth included, whose 15 fps frame
    numbers were resampled every 10) are on the 10-frame grid, all 47 TrajNet files on the 12-frame grid."""
    bench = sorted((data_root / "eth-ucy").glob("*/*.txt"))
    bench = [p for p in bench if p.parent.name in ("all_data", "train", "val")]
    trajnet = sorted((data_root / "sdd/trajnet-ynet-pixel").glob("*/*.txt"))
    assert (len(bench), len(trajnet)) == (24, 47)
    for path in bench:
        read_benchmark_file(path)
    for path in trajnet:
        assert (read_track_table(path)[0] % 12 == 0).all()


# ------------------------------------------------------------------ empty files


def test_empty_benchmark_file_through_the_cli(mirror, tmp_path: Path, cli) -> None:
    """An empty benchmark file is an error (exit 2, names the file), not '0 rows' and exit 0."""
    root = bench_root(mirror, "")
    proc = cli("ingest", "--data", root, "--out", tmp_path / "store", "eth-ucy", check=False)
    assert proc.returncode == 2
    assert f"{root / BENCH}: no data rows (empty file)" in proc.stderr


@pytest.mark.parametrize(
    "kind, content, problem",
    [
        ("trajnet", "\n\n  \t\n", "no data rows"),
        ("obsmat", "", "no data rows"),
        ("destinations", "\n", "no data rows"),
        ("groups", "\n \n", "no groups"),
        ("sdd", "", "no data rows"),
        ("vsp", "0 - the number of splines\n", "no splines"),
        ("vsp", "", "empty spline file"),
        ("h_sdd", H_SDD_HEADER, "no data rows"),
        ("scales", "{}\n", "no scales"),
        ("homography", "\n", "no data rows"),
        ("gcs", "", "empty annotation file"),
    ],
)
def test_empty_files_are_errors(tmp_path: Path, kind: str, content: str, problem: str) -> None:
    """Every input kind without a data row (empty, blank lines only, a header only, zero splines) is refused."""
    path = tmp_path / ("000001.txt" if kind == "gcs" else f"{kind}.txt")
    path.write_text(content)
    with pytest.raises(InputFormatError) as info:
        read_kind(kind, path, tmp_path)
    assert info.value.path == path and problem in info.value.problem


def test_empty_sdd_annotations_through_the_reader(mirror) -> None:
    """An empty SDD annotations.txt stops the sdd reader (it used to give a scene with 0 rows)."""
    root = mirror(*SDD_FILES, replace={SDD_ANN: ""})
    refused(lambda: read("sdd", root), root / SDD_ANN, None, "no data rows")


# ------------------------------------------------------------------ BOM and CRLF are accepted


def test_benchmark_bom_and_crlf_give_the_same_tracks(mirror, tmp_path: Path) -> None:
    """A UTF-8 BOM and CRLF line ends change nothing: same rows, values and line numbers as plain LF."""
    text = "780\t1.0\t8.46\t3.59\n790\t1.0\t9.57\t3.79\n\n800\t1.0\t10.67\t3.99\n"
    root = bench_root(mirror, text)
    plain = read("eth-ucy", root).tracks
    (root / BENCH).write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    dressed = read("eth-ucy", root).tracks
    assert dressed.equals(plain) and dressed["source_line"].to_list() == [1, 2, 4]


@pytest.mark.parametrize("kind", ["obsmat", "vsp", "sdd", "h_sdd", "scales", "h_json", "gcs", "homography", "groups"])
def test_bom_and_crlf_accepted_by_every_reader(tmp_path: Path, data_root: Path, kind: str) -> None:
    """Each reader takes its (small valid) input with a BOM and CRLF: the values are those of the plain file."""
    samples = {
        "obsmat": ("780 1 8.4 0 3.5 0 0 0\n786 1 9.1 0 3.6 0 0 0\n", lambda p: read_obsmat(p)[2].tolist()),
        "vsp": (VSP_OK, lambda p: parse_vsp(p).points.tolist()),
        "sdd": ('0 10 10 20 20 0 0 0 0 "Pedestrian"\n', lambda p: parse_annotations(p).box.tolist()),
        "h_sdd": (H_SDD_HEADER + "quad_0.jpg\tQuad\t0\tA\t42\t1\t12.8\t293\t26\t294.1\t294.1\t0\t0.0436\n", h_sdd_ratios),
        "scales": ("quad:\n  video0:\n    scale: 0.04\n    certainty: 1.0\n", estimated_scales),
        "h_json": ('{"homog": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', lambda p: load_homography_json(p).tolist()),
        "gcs": (GCS_TRACK, lambda p: gcs_read_one(tmp_path / p.stem, p)[1].tolist()),
        "homography": ("1 0 0\n0 1 0\n0 0 1\n", lambda p: load_homography_txt(p).tolist()),
        "groups": ("1 2\n\n3\n", lambda p: read_groups(p, np.array([1, 2, 3]))),
    }
    text, parse = samples[kind]
    plain, dressed = tmp_path / "000001.txt", tmp_path / "000002.txt"
    plain.write_text(text)
    dressed.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    assert parse(dressed) == parse(plain)


# ------------------------------------------------------------------ stray files in GCS Annotation/


STRAYS: dict[str, bytes] = {".DS_Store": b"\x00\x00\x00\x01Bud1\x00", "notes.txt": b"annotated by hand\n", "._000001.txt": b"\x00\x05\x16\x07", "1.txt": b"1\n2\n0\n"}


def test_gcs_skips_stray_files_with_a_warning(tmp_path: Path, data_root: Path) -> None:
    """.DS_Store, notes.txt, a macOS '._' file, a non-six-digit name and a folder in Annotation/ are skipped
    with one SkippedInputWarning naming them (recorded in the scene metadata); the tracks are unchanged."""
    clean = read("gcs", gcs_root(tmp_path / "clean", data_root, {"000001.txt": GCS_TRACK}))
    root = gcs_root(tmp_path / "stray", data_root, {"000001.txt": GCS_TRACK, **STRAYS})
    (root / "gcs/Annotation/__MACOSX").mkdir()
    with pytest.warns(SkippedInputWarning, match="skipped 5 entries not named NNNNNN.txt") as record:
        out = read("gcs", root)
    message = str(record[0].message)
    assert all(name in message for name in [*STRAYS, "__MACOSX"])
    assert out.tracks.equals(clean.tracks)
    assert json.loads(out.scenes["metadata"][0])["skipped_entries"] == sorted([*STRAYS, "__MACOSX"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean folder warns about nothing
        read("gcs", gcs_root(tmp_path / "clean2", data_root, {"000001.txt": GCS_TRACK}))


def test_gcs_stray_file_note_through_the_cli(tmp_path: Path, data_root: Path, cli) -> None:
    """`trajprep ingest gcs` with a .DS_Store in Annotation/ succeeds and shows the skip on stderr."""
    root = gcs_root(tmp_path / "data", data_root, {"000001.txt": GCS_TRACK, ".DS_Store": STRAYS[".DS_Store"]})
    proc = cli("ingest", "--data", root, "--out", tmp_path / "store", "gcs")
    assert "gcs: 1 scene files, 1 agents, 5 rows" in proc.stdout
    assert proc.stderr.startswith("note: ") and ".DS_Store" in proc.stderr and "Warning" not in proc.stderr


def test_gcs_annotation_named_folder_is_an_error(tmp_path: Path, data_root: Path) -> None:
    """A folder named like an annotation file (000002.txt) is not skipped: it is an unreadable input."""
    root = gcs_root(tmp_path, data_root, {"000001.txt": GCS_TRACK})
    (root / "gcs/Annotation/000002.txt").mkdir()
    with pytest.raises(UnreadableInputError, match="000002.txt: cannot read .*is a directory"):
        read("gcs", root)
    with pytest.raises(UnreadableInputError):
        get_reader("gcs")().inputs(root)


# ------------------------------------------------------------------ H.json


@pytest.mark.parametrize(
    "homog, value, problem",
    [
        ([["1.0", 0, 0], [0, 1, 0], [0, 0, 1]], "1.0", "not a JSON number"),
        ([[1, 0, 0], [0, 1, "0"], [0, 0, 1]], "0", "not a JSON number"),
        ([[True, 0, 0], [0, 1, 0], [0, 0, 1]], True, "not a JSON number"),
        ([[1, 0, 0], [0, 1, 0], [0, 0, None]], None, "not a JSON number"),
        ([[1, 0], [0, 1], [0, 0]], None, "3x3 matrix"),
    ],
)
def test_h_json_refuses_strings_and_non_numbers(tmp_path: Path, data_root: Path, homog: object, value: object, problem: str) -> None:
    """H.json 'homog' entries given as strings (np.asarray would parse "1.0"), booleans or null are refused."""
    root = gcs_root(tmp_path, data_root, {"000001.txt": GCS_TRACK}, h_json=json.dumps({"homog": homog}))
    err = refused(lambda: read("gcs", root), root / "gcs/H.json", None, problem)
    if value is not None:
        assert err.value == value


@pytest.mark.parametrize(
    "entry, problem",
    [("1e999", "overflows"), ("NaN", "non-finite"), ("-Infinity", "non-finite"), ("1" + "0" * 400, "overflows"), ("1" + "0" * 5000, "overflows"),
     ("1e-400", "underflows")],
    ids=["1e999", "NaN", "-Infinity", "401-digit-integer", "5001-digit-integer", "1e-400"],
)
def test_h_json_refuses_non_finite_overflowing_and_underflowing_numbers(tmp_path: Path, entry: str, problem: str) -> None:
    """JSON numbers that overflow (1e999; a 401-digit integer, an OverflowError in numpy; a 5001-digit
    one, beyond the 4300 digits Python's int() takes), NaN/Infinity (which Python's json takes) and
    1e-400 (which it turns into 0.0) are typed errors."""
    path = tmp_path / "H.json"
    path.write_text('{"homog": [[%s, 0, 0], [0, 1, 0], [0, 0, 1]]}' % entry)
    with pytest.raises(InputFormatError) as info:
        load_homography_json(path)
    assert info.value.path == path and problem in info.value.problem


# ------------------------------------------------------------------ images


def test_decompression_bomb_header_is_a_typed_error(mirror) -> None:
    """A scene image whose header claims 20000 x 20000 px (Pillow's DecompressionBombError territory) is an
    InputFormatError naming the image, never a traceback."""
    image = "eth-ucy/image/seq_eth_reference.png"
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n", **{image: png_header(20000, 20000)})
    err = refused(lambda: read("eth-ucy", root), root / image, None, "too large")
    assert err.value == "seq_eth_reference.png"


def test_image_header_over_the_pixel_limit(mirror) -> None:
    """13000 x 12000 = 156 MP (under Pillow's limit) exceeds trajprep's 150 MP, checked from the header."""
    image = "eth-ucy/image/seq_eth_reference.png"
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n", **{image: png_header(13000, 12000)})
    refused(lambda: read("eth-ucy", root), root / image, None, "exceeds the limit of 150,000,000", "13000x12000")


def test_pixel_limit_is_an_option(tmp_path: Path, data_root: Path) -> None:
    """ReaderOptions.max_image_pixels = 1e6 refuses the real 1920x1080 GCS image."""
    root = gcs_root(tmp_path, data_root, {"000001.txt": GCS_TRACK})
    refused(lambda: read("gcs", root, max_image_pixels=1_000_000), root / "gcs/reference.jpg", None, "exceeds the limit of 1,000,000", "1920x1080")


def test_garbage_image_is_a_typed_error(mirror) -> None:
    """A scene image that is not an image (text, a truncated PNG signature) is an InputFormatError."""
    image = "eth-ucy/image/seq_eth_reference.png"
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n", **{image: b""})
    for content in (b"not an image\n", b"\x89PNG\r\n\x1a\n\x00\x00", b""):
        (root / image).write_bytes(content)
        refused(lambda: read("eth-ucy", root), root / image, None, "unreadable image")


# ------------------------------------------------------------------ unreadable files


def test_directory_instead_of_benchmark_file_through_the_cli(mirror, tmp_path: Path, cli) -> None:
    """A folder where a benchmark file is expected (all_data/biwi_eth.txt/) exits 2 with a typed error naming it
    (hashing the inputs would otherwise raise IsADirectoryError)."""
    root = mirror("eth-ucy/homography", "eth-ucy/image", "eth-ucy/all_data/biwi_hotel.txt")
    (root / BENCH).mkdir()
    proc = cli("ingest", "--data", root, "--out", tmp_path / "store", "eth-ucy", check=False)
    assert proc.returncode == 2
    assert f"{root / BENCH}: cannot read input file: is a directory" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("rel, dataset", [("gcs/H.json", "gcs"), ("gcs/reference.jpg", "gcs")])
def test_directory_instead_of_gcs_inputs(tmp_path: Path, data_root: Path, rel: str, dataset: str) -> None:
    """A folder in place of H.json or the scene image is an UnreadableInputError naming it, in inputs() and read()."""
    root = gcs_root(tmp_path, data_root, {"000001.txt": GCS_TRACK})
    (root / rel).unlink()
    (root / rel).mkdir()
    for call in (lambda: get_reader(dataset)().inputs(root), lambda: read(dataset, root)):
        with pytest.raises(UnreadableInputError) as info:
            call()
        assert info.value.path == root / rel and info.value.reason == "is a directory"


def test_directory_instead_of_text_inputs(tmp_path: Path) -> None:
    """The text readers' functions refuse a folder with UnreadableInputError (not IsADirectoryError)."""
    folder = tmp_path / "obsmat.txt"
    folder.mkdir()
    for call in (read_track_table, read_obsmat, parse_vsp, parse_annotations, h_sdd_ratios, estimated_scales, load_homography_txt):
        with pytest.raises(UnreadableInputError, match="is a directory"):
            call(folder)


def test_broken_symlink_is_missing(mirror) -> None:
    """A dangling symlink for the homography is a MissingInputError, like a missing file."""
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n")
    link = root / "eth-ucy/homography/biwi_eth_H.txt"
    link.unlink()
    link.symlink_to(root / "nowhere")
    with pytest.raises(MissingInputError, match="biwi_eth_H.txt: missing"):
        read("eth-ucy", root)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads any file: permissions cannot fail")
def test_unreadable_file_is_a_typed_error(mirror) -> None:
    """A benchmark file without read permission is an UnreadableInputError naming it (only as a non-root user)."""
    root = bench_root(mirror, "780\t1.0\t8.46\t3.59\n")
    (root / BENCH).chmod(0)
    with pytest.raises(UnreadableInputError, match="permission denied"):
        read("eth-ucy", root)
