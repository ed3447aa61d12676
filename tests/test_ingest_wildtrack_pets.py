"""The Wildtrack (``wildtrack``) and PETS 2009 (``pets2009``) readers on the real files of
``../shared/datasets/opentraj/``: units, rates, resampling, splits, independent parses, bad input."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError, MissingInputError
from trajprep.ingest import ingest
from trajprep.splits import get_split
from trajprep.store import TrackStore

WT = Path("opentraj/Wild-Track")
PETS = Path("opentraj/PETS-2009/data")


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> TrackStore:
    out = tmp_path_factory.mktemp("store") / "wt-pets"
    ingest(data_root, out, ("wildtrack", "pets2009"))
    return TrackStore.open(out)


def _speeds(tracks: pl.DataFrame, step: int) -> np.ndarray:
    d = tracks.sort(["scene", "agent_id", "frame"]).with_columns(
        *(pl.col(c).diff().over(["scene", "agent_id"]).alias("d" + c) for c in ("frame", "time_s", "x", "y"))
    ).filter(pl.col("dframe") == step)
    return ((d["dx"] ** 2 + d["dy"] ** 2).sqrt() / d["dtime_s"]).to_numpy()


@pytest.mark.parametrize("dataset, step", [("wildtrack", 4), ("pets2009", 14)])
def test_physics_unit_check(store: TrackStore, dataset: str, step: int) -> None:
    """Metres and seconds are right: the median pedestrian speed lies in 0.5..2 m/s and fewer than
    0.1 % of the 0.4 s steps exceed 8 m/s (a wrong rate or scale fails this: Wildtrack's names read
    as 60 fps frames would give ~5 m/s, PETS's millimetres as metres 1000x)."""
    speeds = _speeds(store.tracks(dataset), step)
    assert speeds.size > 10_000
    assert 0.5 <= float(np.median(speeds)) <= 2.0
    assert float((speeds > 8.0).mean()) < 1e-3


def test_wildtrack_grid_clock_and_resampling(store: TrackStore) -> None:
    """2.5 Hz rows on a 0.1 s frame clock (frames multiples of 4, time exact), every track inside
    its annotated span, and the resampling recorded in the scene metadata."""
    meta = store.scene("wildtrack", "wildtrack", "all")
    assert (meta.native_fps, meta.frame_step, meta.units) == (10.0, 4, "m")
    t = store.tracks("wildtrack")
    assert (t["frame"] % 4 == 0).all() and np.array_equal(t["time_s"].to_numpy(), t["frame"].to_numpy() / 10.0)
    assert t["px"].null_count() == t.height and meta.image_path is None
    r = meta.metadata["resampling"]
    assert r["method"] == "linear" and r["native_step_s"] == 0.5 and r["step_s"] == pytest.approx(0.4) and r["max_gap_s"] == 0.5
    assert (r["rows_in"], r["rows_out"]) == (9518, t.height)
    assert 0 <= t["frame"].min() and t["frame"].max() <= 1995


def _raw_wildtrack(data_root: Path, names: list[str]) -> dict[tuple[int, int], tuple[float, float]]:
    """Plain-Python reading of a few annotation files: (frame, person) -> metres."""
    out = {}
    for name in names:
        for entry in json.loads((data_root / WT / "annotations_positions" / name).read_text()):
            col, row = divmod(entry["positionID"], 480)[::-1]
            out[(int(name[:8]), entry["personID"])] = (-3.0 + 0.025 * col, -9.0 + 0.025 * row)
    return out


def test_wildtrack_independent_parse(store: TrackStore, data_root: Path) -> None:
    """A sample of raw files read with json and the README's grid rule: the reader's native samples
    equal them within 1e-6 m, and so do the stored rows at the instants where the 0.4 s grid meets
    the 0.5 s annotations (every 2 s), where interpolation returns the annotation itself."""
    from trajprep.readers.wildtrack import read_samples

    names = [f"{f:08d}.json" for f in (0, 20, 500, 1000, 1500, 1980)]
    raw = _raw_wildtrack(data_root, names)
    samples, _ = read_samples(data_root)
    native = {(int(f), int(p)): xy for f, p, xy in zip(samples.frames, samples.persons, samples.metres)}
    assert max(math.dist(native[k], v) for k, v in raw.items()) < 1e-6
    t = store.tracks("wildtrack").filter(pl.col("frame").is_in([int(n[:8]) for n in names]))
    stored = {(f, a // 1000): (x, y) for f, a, x, y in t.select("frame", "agent_id", "x", "y").iter_rows()}  # personID * 1000 + piece
    common = set(stored) & set(raw)
    assert len(common) > 0.8 * len(raw)  # the others: a person's first or last sample off the grid
    assert max(math.dist(stored[k], raw[k]) for k in common) < 1e-6


def test_wildtrack_row_is_the_integer_quotient_by_the_cameras(data_root: Path) -> None:
    """The grid rule against the dataset's own calibration: ground points projected into each of the
    7 undistorted camera views (extrinsic + intrinsic_zero, world in cm) land on the bottom centre of
    the person's box in that view (median within 16 px of 1920x1080); with rows and columns swapped
    they land hundreds of pixels off. (Float division, OpenTraj's, moves y by < 2.5 cm: the boxes
    cannot tell it apart; docs/datasets-wildtrack-pets.md.)"""
    cams = ["CVLab1", "CVLab2", "CVLab3", "CVLab4", "IDIAP1", "IDIAP2", "IDIAP3"]
    entries = [e for f in (0, 400, 800, 1200, 1600) for e in json.loads((data_root / WT / f"annotations_positions/{f:08d}.json").read_text())]
    for view, cam in enumerate(cams):
        extr = ET.parse(data_root / WT / f"calibrations/extrinsic/extr_{cam}.xml").getroot()
        rvec = np.array(extr.find("rvec").text.split(), float)
        tvec = np.array(extr.find("tvec").text.split(), float)
        k = np.array(ET.parse(data_root / WT / f"calibrations/intrinsic_zero/intr_{cam}.xml").getroot().find("camera_matrix/data").text.split(), float).reshape(3, 3)
        theta = np.linalg.norm(rvec)
        a = rvec / theta
        cross = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        rot = np.eye(3) + math.sin(theta) * cross + (1 - math.cos(theta)) * cross @ cross  # Rodrigues
        errors = {"int": [], "swapped": []}
        for e in entries:
            box = e["views"][view]
            if box["xmin"] < 0:
                continue
            foot = np.array([(box["xmin"] + box["xmax"]) / 2, box["ymax"]])
            for rule, (col, row) in {"int": (e["positionID"] % 480, e["positionID"] // 480), "swapped": (e["positionID"] // 480, e["positionID"] % 480)}.items():
                cam_xyz = rot @ np.array([-300 + 2.5 * col, -900 + 2.5 * row, 0.0]) + tvec
                uvw = k @ cam_xyz
                errors[rule].append(np.hypot(*(uvw[:2] / uvw[2] - foot)))
        assert np.median(errors["int"]) < 16, (cam, np.median(errors["int"]))
        assert np.median(errors["swapped"]) > 300, cam


def test_wildtrack_never_bridges_a_missing_annotation(store: TrackStore, data_root: Path) -> None:
    """Where a person misses annotations (a step > 0.5 s), no stored row lies strictly inside the gap,
    and the rows before and after it are two agents (personID * 1000 + piece: the track convention)."""
    from trajprep.readers.wildtrack import read_samples

    s, _ = read_samples(data_root)
    same = s.persons[1:] == s.persons[:-1]
    gaps = np.flatnonzero(same & (np.diff(s.frames) > 5))
    assert gaps.size >= 20
    t = store.tracks("wildtrack")
    for i in gaps:
        person, lo, hi = int(s.persons[i]), int(s.frames[i]), int(s.frames[i + 1])
        rows = t.filter(pl.col("agent_id") // 1000 == person)
        assert rows.filter((pl.col("frame") > lo) & (pl.col("frame") < hi)).height == 0, (person, lo, hi)
        before = set(rows.filter(pl.col("frame") <= lo)["agent_id"].to_list())
        after = set(rows.filter(pl.col("frame") >= hi)["agent_id"].to_list())
        assert not before & after, (person, lo, hi)


def test_pets_clock_and_sequences(store: TrackStore) -> None:
    """Eight sequences, 2.5 Hz rows on a 1/35 s clock (frame = 5 x video frame, multiples of 14),
    time exact, frames strictly increasing per person, View_001 pixels kept, no image."""
    scenes = store.scenes_table().filter(pl.col("dataset") == "pets2009")
    assert scenes["scene"].to_list() == ["S1L1-1", "S1L1-2", "S1L2-1", "S1L2-2", "S2L1", "S2L2", "S2L3", "S3MF1"]
    assert set(scenes["native_fps"]) == {35.0} and set(scenes["frame_step"]) == {14} and set(scenes["units"]) == {"m"}
    meta = store.scene("pets2009", "S2L1", "all")
    assert (meta.image_width, meta.image_height, meta.image_path, meta.homography) == (768, 576, None, None)
    assert meta.metadata["video_fps"] == 7.0 and meta.metadata["resampling"]["max_gap_s"] == pytest.approx(1 / 7)
    t = store.tracks("pets2009")
    assert (t["frame"] % 14 == 0).all() and np.allclose(t["time_s"].to_numpy() * 2.5, t["frame"].to_numpy() // 14)
    assert np.array_equal(t["time_s"].to_numpy(), t["frame"].to_numpy() / 35.0)
    steps = t.sort(["scene", "agent_id", "frame"]).select(pl.col("frame").diff().over(["scene", "agent_id"]).drop_nulls())["frame"]
    assert (steps > 0).all()
    assert t["px"].null_count() == 0


def _tsai_forward(calib: Path):
    """An independent forward Tsai model (world mm on z=0 -> pixels), written from the PETS file's
    parameters: rotation as the product of the three axis rotations, distortion inverted by
    fixed-point iteration."""
    root = ET.parse(calib).getroot()
    g, i, e = (root.find(n).attrib for n in ("Geometry", "Intrinsic", "Extrinsic"))
    f, k1, cx, cy, sx = (float(i[n]) for n in ("focal", "kappa1", "cx", "cy", "sx"))
    dpx, dpy = float(g["dpx"]), float(g["dpy"])
    a, b, c = (float(e[n]) for n in ("rx", "ry", "rz"))
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    rot, t = rz @ ry @ rx, np.array([float(e[n]) for n in ("tx", "ty", "tz")])

    def project(xw: float, yw: float) -> np.ndarray:
        x, y, z = rot @ np.array([xw, yw, 0.0]) + t
        xu, yu = f * x / z, f * y / z
        xd, yd = xu, yu
        for _ in range(100):
            factor = 1 + k1 * (xd * xd + yd * yd)
            xd, yd = xu / factor, yu / factor
        return np.array([xd * sx / dpx + cx, yd / dpy + cy])

    return project


def test_pets_independent_parse(store: TrackStore, data_root: Path) -> None:
    """S2L1 and S1L2-1 read with xml.etree: at the instants where the 0.4 s grid meets a video frame
    (every 14th frame) the stored pixels are the box bottom centres, and the stored metres, found
    again from those pixels by Newton steps on an independent forward Tsai model, agree within 1e-6 m."""
    project = _tsai_forward(data_root / PETS / "calibration/View_001.xml")
    for seq in ("S2L1", "S1L2-1"):
        raw = {}
        for frame in ET.parse(data_root / PETS / f"annotations/PETS2009-{seq}.xml").getroot():
            n = int(frame.get("number"))
            if n % 14 or n > 200:
                continue
            for obj in frame.find("objectlist"):
                box = obj.find("box")
                raw[(5 * n, int(obj.get("id")))] = (float(box.get("xc")), float(box.get("yc")) + float(box.get("h")) / 2)
        t = store.tracks("pets2009", seq, "all").filter(pl.col("frame") <= 1000)
        stored = {(f, a // 1000): (x, y, px, py) for f, a, x, y, px, py in t.select("frame", "agent_id", "x", "y", "px", "py").iter_rows()}
        common = sorted(set(raw) & set(stored))
        assert len(common) > 0.8 * len(raw) and len(common) > 50
        for key in common[:: max(1, len(common) // 40)]:
            x, y, px, py = stored[key]
            assert math.dist((px, py), raw[key]) < 1e-6
            ground = np.array([x, y]) * 1000.0
            for _ in range(8):  # Newton on the forward model, from the stored point
                r = project(*ground) - np.array(raw[key])
                jac = np.column_stack([(project(*(ground + d)) - project(*ground)) / 1e-3 for d in (np.array([1e-3, 0]), np.array([0, 1e-3]))])
                ground = ground - np.linalg.solve(jac, r)
            assert math.dist(ground / 1000.0, (x, y)) < 1e-6, key


def test_pets_metres_agree_with_an_independent_annotation(store: TrackStore, data_root: Path) -> None:
    """TrajNet's PETS09-S2L1 (metres from the MOT world ground truth, another annotation of the same
    video, same frame numbers): every TrajNet point of the first 200 frames has a stored S2L1 person
    near it (median 0.16 m here; any error of axes, origin, scale or frame numbering is metres)."""
    tn = np.loadtxt(data_root / "opentraj/TrajNet/Train/mot/PETS09-S2L1.txt")
    t = store.tracks("pets2009", "S2L1", "all")
    distances = []
    for frame in np.unique(tn[:, 0]):
        if frame > 200 or (5 * frame) % 14:
            continue
        ours = t.filter(pl.col("frame") == int(5 * frame)).select("x", "y").to_numpy()
        theirs = tn[tn[:, 0] == frame][:, 2:]
        if len(ours):
            distances += list(np.linalg.norm(theirs[:, None] - ours[None], axis=2).min(axis=1))
    assert len(distances) > 50 and np.median(distances) < 0.3


def test_splits_cover_each_dataset_once(store: TrackStore) -> None:
    """wildtrack-time: three consecutive frame ranges covering every row once, 6:2:2 of the span;
    pets2009-sequences: every sequence in exactly one phase."""
    wt = get_split("wildtrack-time")
    parts = [wt.parts(store, "wildtrack", p)[0] for p in ("train", "val", "test")]
    assert [(p.frame_min, p.frame_max) for p in parts] == [(0, 1192), (1192, 1592), (1592, 1993)]
    t = store.tracks("wildtrack")
    assert sum(p.select(t).height for p in parts) == t.height
    pets = get_split("pets2009-sequences")
    seqs = [p.scene for ph in ("train", "val", "test") for p in pets.parts(store, "pets2009", ph)]
    assert sorted(seqs) == sorted(store.scenes_table().filter(pl.col("dataset") == "pets2009")["scene"].to_list())


def test_downstream_stages_run(store: TrackStore, tmp_path: Path, cli) -> None:
    """stats, labels, a meter export, baselines, zero-shot prompts and the scene plot run on both
    test phases through the CLI; pixel variants of a scene without a homography are refused."""
    root = store.root
    table = cli("stats", "--store", root, "--splits", "wildtrack-time,pets2009-sequences", "--markdown").stdout
    assert "| wildtrack | wildtrack-time | wildtrack | test |" in table and "| pets2009 | pets2009-sequences | pets2009 | test |" in table
    for split, fold in (("wildtrack-time", "wildtrack"), ("pets2009-sequences", "pets2009")):
        cli("label", "--store", root, "--split", split, "--phases", "test")
        out = tmp_path / f"corpus-{fold}"
        cli("export", "--store", root, "--split", split, "--phases", "test", "--variants", "meter-nocontext", "--out", out)
        first = json.loads((out / f"{fold}-test-8-12-meter-nocontext.json").read_text().split("\n", 1)[0])
        assert len(first["obs_traj"]) == 8 and len(first["pred_traj"]) == 12
        assert "| Linear |" in cli("eval", "baselines", "--store", root, "--split", split, "--markdown").stdout
        cli("zero-shot", "prompts", "--store", root, "--split", split, "--out", tmp_path / f"prompts-{fold}")
        assert (tmp_path / f"prompts-{fold}/{fold}-requests.jsonl").stat().st_size > 0
    refused = cli("export", "--store", root, "--split", "pets2009-sequences", "--phases", "test", "--variants", "pixel-nocontext", "--out", tmp_path / "px", check=False)
    assert refused.returncode == 2 and "variant pixel-nocontext needs pixel coordinates: dataset pets2009 gives no homography" in refused.stderr
    assert not (tmp_path / "px").exists()  # refused before anything is written
    cli("plot", "scene", "--store", root, "--scene", "S2L1", "--out", tmp_path / "s2l1.png")
    assert (tmp_path / "s2l1.png").stat().st_size > 10_000


def _ingest_fails(data_root: Path, out: Path, dataset: str) -> InputFormatError | MissingInputError:
    with pytest.raises((InputFormatError, MissingInputError)) as info:
        ingest(data_root, out, (dataset,))
    assert not out.exists()  # all or nothing
    return info.value


WT_FILE = str(WT / "annotations_positions/00000005.json")
PETS_FILE = str(PETS / "annotations/PETS2009-S3MF1.xml")


@pytest.mark.parametrize(
    "content, problem",
    [
        ('{"personID": 1, "positionID": 2}', "expected a JSON list"),
        ('[{"personID": 1, "positionID": "abc"}]', "'positionID' must be an integer"),
        ('[{"personID": 1, "positionID": 1e3}]', "'positionID' must be an integer"),
        ('[{"personID": 1, "positionID": 691200}]', "'positionID' must be an integer in 0..691199"),
        ('[{"personID": 1, "positionID": 2}, {"personID": 1, "positionID": 3}]', "listed twice"),
        ('[{"personID": 1, "positionID": 2}', "invalid JSON"),
        ('[{"personID": 1, "positionID": ' + "9" * 5000 + "}]", "integer too long"),
    ],
)
def test_wildtrack_bad_input(mirror, tmp_path: Path, content: str, problem: str) -> None:
    """A malformed frame file is a typed error naming the file (and the JSON line or the entry) and
    the value; nothing is written."""
    root = mirror(str(WT / "annotations_positions"), replace={WT_FILE: content})
    err = _ingest_fails(root, tmp_path / "out", "wildtrack")
    assert isinstance(err, InputFormatError) and err.path.name == "00000005.json" and problem in str(err)


def _pets_root(data_root: Path, dest: Path, replace: dict[str, str | None]) -> Path:
    """A data root of symlinks to the PETS annotations and View_001.xml, some files replaced (None: removed)."""
    for src in [*sorted((data_root / PETS / "annotations").iterdir()), data_root / PETS / "calibration/View_001.xml"]:
        rel = src.relative_to(data_root)
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        if str(rel) in replace:
            if replace[str(rel)] is not None:
                (dest / rel).write_text(replace[str(rel)])
        else:
            (dest / rel).symlink_to(src)
    return dest


def test_pets_bad_input(tmp_path: Path, data_root: Path) -> None:
    """Truncated XML, a non-numeric box value, a box outside its object, a missing or truncated
    calibration, a non-numeric calibration value: typed errors with file, line or element, value;
    nothing is written."""
    text = (data_root / PETS_FILE).read_text()
    lines = text.split("\n")
    cases = [
        ({PETS_FILE: text[: len(text) // 2]}, InputFormatError, "invalid XML", True),
        ({PETS_FILE: text.replace('xc="', 'xc="x', 1)}, InputFormatError, "<box xc=...>", True),
        ({PETS_FILE: text.replace("<objectlist>", "<objectlist><box h='1' w='1' xc='1' yc='1'/>", 1)}, InputFormatError, "unexpected element", True),
        ({PETS_FILE: text.replace('encoding="utf-8"', 'encoding="tf-8"', 1)}, InputFormatError, "other than UTF-8", True),
        ({str(PETS / "calibration/View_001.xml"): None}, MissingInputError, "missing", False),
        ({str(PETS / "calibration/View_001.xml"): (data_root / PETS / "calibration/View_001.xml").read_text().replace('encoding="UTF-8"', 'encoding="no-such"', 1)}, InputFormatError, "other than UTF-8", True),
        ({str(PETS / "calibration/View_001.xml"): (data_root / PETS / "calibration/View_001.xml").read_text()[:300]}, InputFormatError, "invalid XML", True),
        ({str(PETS / "calibration/View_001.xml"): (data_root / PETS / "calibration/View_001.xml").read_text().replace('kappa1="', 'kappa1="k', 1)}, InputFormatError, "<Intrinsic kappa1=...>", False),
    ]
    for i, (replace, kind, problem, has_line) in enumerate(cases):
        err = _ingest_fails(_pets_root(data_root, tmp_path / f"data{i}", replace), tmp_path / f"out{i}", "pets2009")
        assert isinstance(err, kind) and problem in str(err), str(err)
        if has_line:
            assert err.line is not None and 1 <= err.line <= len(lines)
    # the second case: the line of the first <box>, named with its value
    err = _ingest_fails(_pets_root(data_root, tmp_path / "data-again", cases[1][0]), tmp_path / "again", "pets2009")
    first_box = next(n for n, line in enumerate(lines, start=1) if "<box" in line)
    assert err.line == first_box and str(err.value).startswith("x")


def test_options_and_the_cropped_files(data_root: Path) -> None:
    """Options are checked when made; ``cropped=True`` reads the -cropped files (fewer people, the
    same ground model); a Wildtrack step of 5 (2 Hz) keeps the annotations as they are (subsample)."""
    from trajprep.errors import TrajprepError
    from trajprep.readers.pets2009 import Pets2009Reader
    from trajprep.readers.wildtrack import WildtrackOptions, WildtrackReader

    with pytest.raises(TrajprepError, match="frame_step must be a positive integer"):
        WildtrackOptions(frame_step=0)
    with pytest.raises(TrajprepError, match="cropped must be a bool"):
        Pets2009Reader(cropped="yes")
    cropped = Pets2009Reader(cropped=True)
    assert all(p.name.endswith("-cropped.xml") for p in cropped.inputs(data_root) if p.suffix == ".xml" and "annotations" in p.parts)
    tables = cropped.read(data_root)
    assert 8_000 < tables.tracks.height < 13_423
    assert json.loads(tables.scenes["metadata"][0])["cropped"] is True
    five = WildtrackReader(frame_step=5).read(data_root)
    meta = json.loads(five.scenes["metadata"][0])["resampling"]
    assert meta["method"] == "subsample" and meta["rows_out"] == five.tracks.height == 9_518  # every annotation kept, none interpolated
