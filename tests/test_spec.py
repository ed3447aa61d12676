"""Datasets described in a spec file (trajprep/readers/spec.py, spec_reader.py; docs/own-data.md).

Real files: the shipped ETH/UCY spec against the built-in ``eth-ucy`` reader, the shipped TrajNet 2018
spec on the original challenge files; generated CSVs in centimetres at 25 (and 24) fps with a class
column; the docs' worked example through the real CLI.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError, TrajprepError
from trajprep.ingest import ingest
from trajprep.readers import READERS
from trajprep.readers.spec import SpecError, load_spec, parse_spec
from trajprep.readers.spec_reader import spec_reader
from trajprep.specs import shipped_spec
from trajprep.splits import SPLITS, get_split
from trajprep.store import TrackStore
from trajprep.windows import phase_windows

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "docs" / "examples"


def ingest_specs(data_root: Path, out: Path, *specs: Path, datasets: tuple[str, ...] = ()):
    """Ingest spec files (and built-in ``datasets``) through the library, as ``ingest --spec`` does."""
    loaded = [spec_reader(load_spec(s)) for s in specs]
    return ingest(data_root, out, (*datasets, *(r.name for r in loaded)), readers=(*READERS, *loaded))


# ---------------------------------------------------------------- ETH/UCY: spec vs reader


@pytest.fixture(scope="module")
def eth_both(tmp_path_factory: pytest.TempPathFactory, data_root: Path, cli) -> Path:
    """One store with the built-in eth-ucy and the shipped eth-ucy spec, through the CLI."""
    out = tmp_path_factory.mktemp("spec") / "store"
    cli("ingest", "--data", data_root, "--out", out, "--spec", shipped_spec("eth-ucy"), "eth-ucy")
    return out


def test_eth_ucy_spec_gives_the_reader_tracks(eth_both: Path) -> None:
    """The shipped ETH/UCY spec gives the built-in reader's tracks: same rows, same floats (metres and
    pixels through inv(H)), same scene table but for the metadata (the spec records its resampling)."""
    store = TrackStore.open(eth_both)
    reader, spec = store.tracks("eth-ucy").drop("dataset"), store.tracks("eth-ucy-text").drop("dataset")
    assert reader.height == 148_856 and reader.equals(spec)
    scenes = store.scenes_table()
    a = scenes.filter(pl.col("dataset") == "eth-ucy").drop("dataset", "metadata")
    b = scenes.filter(pl.col("dataset") == "eth-ucy-text").drop("dataset", "metadata")
    assert a.equals(b)
    meta = {s.scene: s.metadata["resampling"] for s in store.scenes("eth-ucy-text") if s.subset == "all"}
    assert meta["biwi_eth"]["method"] == "none" and meta["biwi_eth"]["native_step_s"] == pytest.approx(10 / 15)
    assert {m["method"] for m in meta.values()} == {"none"}


def test_eth_ucy_spec_split_is_leave_one_out(eth_both: Path) -> None:
    """The spec's scene-list split, rebuilt from the store manifest alone, lists the parts of the
    built-in leave-one-out split for every fold and phase."""
    store = TrackStore.open(eth_both)
    ours = get_split("eth-ucy-text-leave-one-out", store=store)
    theirs = SPLITS["leave-one-out"]
    assert ours.folds == theirs.folds and ours.phases == theirs.phases
    for fold in theirs.folds:
        for phase in theirs.phases:
            assert [(p.scene, p.subset) for p in ours.parts(store, fold, phase)] == [(p.scene, p.subset) for p in theirs.parts(store, fold, phase)]
    with pytest.raises(TrajprepError, match="unknown split"):
        get_split("eth-ucy-text-leave-one-out")  # without the store: not registered anywhere


def test_spec_export_equals_builtin_export(eth_both: Path, tmp_path: Path, cli) -> None:
    """``export`` of the spec split writes the bytes of the built-in split's file (fold eth, test, a pixel variant)."""
    for split, out in (("leave-one-out", tmp_path / "a"), ("eth-ucy-text-leave-one-out", tmp_path / "b")):
        cli("export", "--store", eth_both, "--out", out, "--split", split, "--folds", "eth", "--phases", "test",
            "--variants", "pixel-nocontext", "--no-trainer-config")
    name = "eth-test-8-12-pixel-nocontext.json"
    assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


# ---------------------------------------------------------------- TrajNet 2018


def test_trajnet2018_store_split_windows(tmp_path: Path, data_root: Path, cli) -> None:
    """The TrajNet 2018 files become a store and a split from the shipped spec alone: each file's rows
    and agents are what a plain count of its lines gives (``?`` rows counted as targets to predict,
    not stored); the train phase has 20-step windows, the test files (8 observed steps, then ``?``) none;
    export plans the train corpus (dry run) and data check --store finds every input unchanged."""
    store_dir = tmp_path / "store"
    proc = cli("ingest", "--data", data_root, "--out", store_dir, "--spec", "trajnet2018")  # the shipped spec by its name
    assert "trajnet2018: 59 scene files" in proc.stdout
    store = TrackStore.open(store_dir)
    base = data_root / "opentraj" / "TrajNet"
    for scene in store.scenes("trajnet2018"):
        lines = [line.split() for line in (data_root / scene.source_file).read_text().splitlines() if line.strip()]
        known = [f for f in lines if f[2] != "?"]
        assert scene.rows == len(known) and scene.agents == len({float(f[1]) for f in known}), scene.scene
        targets = [f for f in lines if f[2] == "?"]
        assert scene.metadata.get("missing_positions", {}).get("rows", 0) == len(targets)
        assert scene.subset == ("test" if "/Test/" in scene.source_file else "train")
    assert len(list(base.glob("*/*/*.txt"))) == 59
    split = get_split("trajnet2018-challenge", store=store)
    train = phase_windows(store, split, "challenge", "train")
    test = phase_windows(store, split, "challenge", "test")
    assert train.num_windows > 2000 and test.num_windows == 0
    plan = cli("export", "--store", store_dir, "--out", tmp_path / "corpus", "--split", "trajnet2018-challenge",
               "--phases", "train", "--dry-run")
    assert "challenge-train-8-12-meter-nocontext.json" in plan.stdout and "pixel" not in plan.stdout
    assert not (tmp_path / "corpus").exists()
    assert cli("data", "check", "--store", store_dir).returncode == 0


# ---------------------------------------------------------------- generated CSVs


def write_cm_csv(path: Path, fps: float, seconds: float, *, gap: tuple[float, float] | None = None) -> None:
    """Two walkers and a car, every video frame, centimetres, a class column; walker 1 at 1.2 m/s
    along x from (100 cm, 50 cm) starting at 0.5 s; ``gap``: seconds where walker 1 is not annotated."""
    rows = ["t,who,x,y,kind"]
    for f in range(int(seconds * fps)):
        t = f / fps
        if t >= 0.5 and not (gap and gap[0] < t < gap[1]):
            rows.append(f"{f},1,{100 + 120 * (t - 0.5):.6f},50,ped")
        rows.append(f"{f},2,{300 - 80 * t:.6f},{-20 + 10 * t:.6f},ped")
        rows.append(f"{f},7,{500 * t:.6f},900,car")
    path.write_text("\n".join(rows) + "\n")


CM_SPEC = """
name = "cm"
frame_rate = {fps}
units = "cm"
keep_classes = ["ped"]
{extra}
[format]
delimiter = "comma"
header = true

[columns]
frame = "t"
agent = "who"
x = "x"
y = "y"
class = "kind"

[[files]]
glob = "*.csv"
"""


def cm_store(tmp_path: Path, fps: float, *, extra: str = "", gap=None) -> TrackStore:
    data = tmp_path / "data"
    data.mkdir()
    write_cm_csv(data / "walk.csv", fps, 12.0, gap=gap)
    spec = tmp_path / "cm.toml"
    spec.write_text(CM_SPEC.format(fps=fps, extra=extra))
    ingest_specs(data, tmp_path / "store", spec)
    return TrackStore.open(tmp_path / "store")


def test_csv_cm_25fps_subsampled(tmp_path: Path) -> None:
    """25 fps every frame: subsampled to every 10th frame (no interpolation), metres = cm / 100, the
    car dropped by keep_classes, time_s = frame / 25, what was done recorded in the metadata."""
    store = cm_store(tmp_path, 25.0)
    tracks = store.tracks("cm")
    assert set(tracks["agent_class"]) == {"ped"} and set(tracks["agent_id"]) == {1, 2}
    assert (tracks["frame"] % 10 == 0).all()
    w2 = tracks.filter(pl.col("agent_id") == 2)
    t = w2["frame"].to_numpy() / 25
    np.testing.assert_allclose(w2["time_s"].to_numpy(), t)
    np.testing.assert_allclose(w2["x"].to_numpy(), (300 - 80 * t) / 100, atol=1e-8)
    assert not tracks["generated"].any()
    scene = store.scenes("cm")[0]
    assert scene.metadata["resampling"] == {"method": "subsample", "native_step_s": 0.04, "max_gap_s": None,
                                             "rows_in": 300 + 287, "rows_out": w2.height + tracks.filter(pl.col("agent_id") == 1).height,
                                             "interpolated_rows": 0}
    assert scene.metadata["dropped_classes_rows"] == 300 and scene.frame_step == 10 and scene.homography is None


def test_csv_24fps_linear_exact_times_no_bridge(tmp_path: Path) -> None:
    """24 fps (0.4 s is 9.6 frames): linear interpolation inside each track, on exact multiples of
    0.4 s, frames the ticks of the track convention's 120 Hz clock (5 a native frame, 48 a step;
    docs/data-layout.md), never before a track starts or after it ends, never across the 1.5 s gap
    (longer than the default 0.8 s), the two sides of the gap stored as two agents (track * 1000 +
    piece); positions exact for straight walks."""
    store = cm_store(tmp_path, 24.0, gap=(4.0, 5.5))
    w1 = store.tracks("cm").filter(pl.col("agent_id") // 1000 == 1).sort("frame")
    times = w1["time_s"].to_numpy()
    k = np.round(times / 0.4)
    assert np.array_equal(times, k * 400 / 1000)  # exact grid values
    assert np.array_equal(w1["frame"].to_numpy(), (k * 48).astype(np.int64)) and np.allclose(times, w1["frame"].to_numpy() / 120.0, rtol=0, atol=1e-12)
    assert sorted(set(w1["agent_id"].to_list())) == [1000, 1001]
    assert w1.filter(pl.col("time_s") < 4.0)["agent_id"].unique().to_list() == [1000]
    scene = store.scenes("cm")[0]
    assert (scene.native_fps, scene.frame_step, scene.metadata["split_tracks"]) == (120.0, 48, 1)
    assert times.min() >= 0.5 and times.max() <= (12 * 24 - 1) / 24
    assert not ((times > 4.0) & (times < 5.5)).any()  # the gap is not bridged
    np.testing.assert_allclose(w1["x"].to_numpy(), (100 + 120 * (times - 0.5)) / 100, atol=1e-9)
    assert w1["generated"].any()
    meta = store.scenes("cm")[0].metadata["resampling"]
    assert meta["method"] == "linear" and meta["max_gap_s"] == 0.8 and meta["native_step_s"] == pytest.approx(1 / 24)


def test_csv_pixels_scale_axes_image(tmp_path: Path, data_root: Path) -> None:
    """Pixels with a scale and an axis swap: metres = swap(px * scale), the stored homography maps
    the pixels to those metres; with a scene image the pixel variants are allowed (and refused without)."""
    from PIL import Image

    from trajprep.corpus.export import split_phases, variant_problems
    from trajprep.corpus.variants import VARIANTS

    data = tmp_path / "data"
    data.mkdir()
    (data / "walk.csv").write_text("f id u v\n" + "".join(f"{f} 1 {10 + f} {20 + 2 * f}\n{f} 2 {5 * f} 7\n" for f in range(0, 400, 2)))
    Image.new("RGB", (640, 480)).save(data / "walk.png")
    spec = tmp_path / "px.toml"
    spec.write_text('name = "px"\nframe_rate = 5.0\nunits = "px"\nscale = 0.05\naxes = { swap = true }\nimage = "{scene}.png"\n'
                    '[format]\nheader = true\n[columns]\nframe = "f"\nagent = "id"\nx = "u"\ny = "v"\n[[files]]\nglob = "*.csv"\n')
    ingest_specs(data, tmp_path / "store", spec)
    store = TrackStore.open(tmp_path / "store")
    t = store.tracks("px").filter(pl.col("agent_id") == 1)
    np.testing.assert_allclose(t["x"].to_numpy(), t["py"].to_numpy() * 0.05)
    np.testing.assert_allclose(t["y"].to_numpy(), t["px"].to_numpy() * 0.05)
    scene = store.scenes("px")[0]
    assert scene.units == "px" and scene.image_width == 640
    np.testing.assert_allclose(scene.homography, [[0, 0.05, 0], [0.05, 0, 0], [0, 0, 1]])
    phases = split_phases(store, "px-time")
    assert variant_problems(store, phases, VARIANTS) == {}


def test_parquet_and_scene_column_match_text(tmp_path: Path) -> None:
    """The same rows as parquet with a scene column give the text spec's tracks, scene by scene."""
    data = tmp_path / "data"
    data.mkdir()
    write_cm_csv(data / "a.csv", 25.0, 10.0)
    table = pl.read_csv(data / "a.csv")
    both = pl.concat([table.with_columns(pl.lit("left").alias("place")), table.with_columns(pl.lit("right").alias("place"), pl.col("x") + 1)])
    both.write_parquet(data / "all.parquet")
    spec = tmp_path / "pq.toml"
    spec.write_text('name = "pq"\nframe_rate = 25.0\nunits = "cm"\nkeep_classes = ["ped"]\n[format]\ntype = "parquet"\n'
                    '[columns]\nframe = "t"\nagent = "who"\nx = "x"\ny = "y"\nclass = "kind"\nscene = "place"\n[[files]]\nglob = "*.parquet"\n')
    text = tmp_path / "txt.toml"
    text.write_text(CM_SPEC.format(fps=25.0, extra="").replace('name = "cm"', 'name = "txt"'))
    ingest_specs(data, tmp_path / "store", spec)
    store = TrackStore.open(tmp_path / "store")
    assert [s.scene for s in store.scenes("pq")] == ["left", "right"]
    left = store.tracks("pq", "left").drop("dataset", "scene", "source_line")
    shutil.move(data / "all.parquet", tmp_path / "all.parquet")
    ingest_specs(data, tmp_path / "store2", text)
    ref = TrackStore.open(tmp_path / "store2").tracks("txt").drop("dataset", "scene", "source_line")
    assert left.equals(ref)


# ---------------------------------------------------------------- store, manifest, data check


def test_store_records_specs_and_reingests_one(tmp_path: Path, cli) -> None:
    """The manifest records the spec (path, sha256, parsed) and the inputs; a re-run is a no-op; a
    changed spec re-ingests that dataset alone beside another spec dataset; later commands find the
    splits from the store alone; data check --store notices a changed input file (exit 1)."""
    data = tmp_path / "data"
    shutil.copytree(EXAMPLES, data)
    other = tmp_path / "other.toml"
    other.write_text((EXAMPLES / "walk.toml").read_text().replace('name = "walk"', 'name = "walk2"'))
    store = tmp_path / "store"
    cli("ingest", "--data", data, "--out", store, "--spec", data / "walk.toml", "--spec", other)
    manifest = json.loads((store / "manifest.json").read_text())
    spec = manifest["datasets"]["walk"]["options"]["spec"]
    assert spec["sha256"] == hashlib.sha256((data / "walk.toml").read_bytes()).hexdigest()
    assert spec["parsed"]["columns"]["x"] == "x_cm"
    assert [i["path"] for i in manifest["datasets"]["walk"]["inputs"]] == ["walk.csv"]
    again = cli("ingest", "--data", data, "--out", store, "--spec", data / "walk.toml", "--spec", other)
    assert "walk: inputs unchanged" in again.stdout and "walk2: inputs unchanged" in again.stdout
    other.write_text(other.read_text().replace("ratios = [0.3, 0.2, 0.5]", "ratios = [0.4, 0.2, 0.4]"))
    changed = cli("ingest", "--data", data, "--out", store, "--spec", data / "walk.toml", "--spec", other)
    assert "walk: inputs unchanged" in changed.stdout and "walk2: 1 scene files" in changed.stdout
    stats = cli("stats", "--store", store).stdout
    assert "walk-time" in stats and "walk2-time" in stats
    assert cli("data", "check", "--store", store, "walk").returncode == 0
    with (data / "walk.csv").open("a") as f:
        f.write("1500,1,0.0,0.0,pedestrian\n")
    proc = cli("data", "check", "--store", store, check=False)
    assert proc.returncode == 1 and "different  input walk.csv" in proc.stdout


def test_verify_data_error_names_a_spec_dataset_as_not_verified(tmp_path: Path, cli) -> None:
    """``--verify-data error`` asks for the pinned check, which a spec dataset has none of: the ingest
    goes on and says in one note that its files were not verified and how to compare them later; the
    default mode says nothing of it."""
    data = tmp_path / "data"
    shutil.copytree(EXAMPLES, data)
    asked = cli("ingest", "--data", data, "--out", tmp_path / "store", "--spec", data / "walk.toml", "--verify-data", "error")
    notes = [line for line in asked.stderr.splitlines() if "data check" in line]
    assert notes == ["note: data check: walk: no pinned manifest (a spec or a reader of one's own), files not verified; "
                     "the store records their sha256 (`trajprep data check --store STORE` compares them later)"], asked.stderr
    plain = cli("ingest", "--data", data, "--out", tmp_path / "store2", "--spec", data / "walk.toml")
    assert "data check" not in plain.stderr


def test_damaged_spec_tracks_name_the_spec_rebuild(tmp_path: Path, cli) -> None:
    """A spec dataset's damaged tracks file is named with the ingest that rebuilds it, which names the
    dataset by its recorded spec file (a spec dataset is not a built-in name); running that command
    as printed rebuilds the file and the store verifies again."""
    import shlex

    data = tmp_path / "data"
    shutil.copytree(EXAMPLES, data)
    store = tmp_path / "store"
    cli("ingest", "--data", data, "--out", store, "--spec", data / "walk.toml")
    tracks = store / "tracks" / "walk.parquet"
    raw = bytearray(tracks.read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 8] = b"\xde\xad\xbe\xef\x00\x11\x22\x33"
    tracks.write_bytes(bytes(raw))
    proc = cli("stats", "--store", store, check=False)
    (line,) = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and f"{tracks}: damaged" in line and f"--spec={data / 'walk.toml'}" in line, line
    command = line.split("run `", 1)[1].rsplit("` to rebuild it", 1)[0]
    args = shlex.split(command)
    assert args[:2] == ["trajprep", "ingest"]
    cli(*args[1:])
    assert cli("store", "verify", store).returncode == 0


# ---------------------------------------------------------------- bad specs, bad rows


GOOD = {"name": "toy", "frame_rate": 25.0, "files": [{"glob": "walk.csv"}],
        "format": {"delimiter": "comma", "header": True}, "columns": {"frame": "frame", "agent": "track", "x": "x_cm", "y": "y_cm"}}


def _with(change):
    spec = json.loads(json.dumps(GOOD))
    change(spec)
    return spec


BAD_SPECS = {
    "unknown key, nearest suggested": (lambda s: s.update(frame_rat=2), "frame_rat", "did you mean 'frame_rate'"),
    "missing required key": (lambda s: s["columns"].pop("agent"), "columns.agent", "missing required key"),
    "frame rate <= 0": (lambda s: s.update(frame_rate=0), "frame_rate", "must be > 0"),
    "homography not 3x3": (lambda s: s.update(units="px", homography={"matrix": [[1, 0], [0, 1]], "direction": "image_to_world"}), "homography.matrix", "3 rows of 3"),
    "homography singular": (lambda s: s.update(units="px", homography={"matrix": [[1, 2, 3], [2, 4, 6], [0, 0, 1]], "direction": "image_to_world"}), "homography.matrix", "singular"),
    "homography non-finite": (lambda s: s.update(units="px", homography={"matrix": [[1, 0, 0], [0, float("nan"), 0], [0, 0, 1]], "direction": "image_to_world"}), "homography.matrix", "non-finite"),
    "scale with homography": (lambda s: s.update(units="px", scale=0.1, homography={"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "direction": "image_to_world"}), "scale", "not both"),
    "homography without direction": (lambda s: s.update(homography={"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}), "homography.direction", "missing required key"),
    "unknown nested key": (lambda s: s["format"].update(delimeter="tab"), "format.delimeter", "did you mean 'delimiter'"),
}


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_spec_is_one_error_naming_file_and_key(case: str) -> None:
    """Each bad spec raises SpecError naming the spec file and the key (the CLI prints it, exit 2)."""
    change, key, text = BAD_SPECS[case]
    with pytest.raises(SpecError) as err:
        parse_spec(_with(change), "my-data.toml")
    assert err.value.key == key and text in str(err.value) and str(err.value).startswith(f"my-data.toml: {key}: ")


def test_spec_names_clashing_with_builtins_refused() -> None:
    """A spec may not take a built-in dataset's name, nor register a built-in split's name."""
    with pytest.raises(SpecError, match="built-in dataset") as err:
        spec_reader(parse_spec({**GOOD, "name": "eth-ucy"}, "my.toml"))
    assert err.value.key == "name"
    clash = {**GOOD, "name": "gcs-x", "splits": {"y": {"kind": "time"}}}
    spec_reader(parse_spec(clash, "my.toml"))
    with pytest.raises(SpecError, match="built-in split") as err:
        spec_reader(parse_spec({**GOOD, "name": "leave", "splits": {"one-out": {"kind": "time"}}}, "my.toml"))
    assert err.value.key == "splits.one-out"


@pytest.mark.parametrize("case,edit,key,text", [
    ("glob matching nothing", lambda s: s.replace('glob = "walk.csv"', 'glob = "nope/*.csv"'), "files[0].glob", "matches no file"),
    ("a column the file lacks", lambda s: s.replace('x = "x_cm"', 'x = "x_mm"'), "columns.x", "has no column 'x_mm'"),
    ("homography file not 3x3", lambda s: s.replace('units = "cm"', 'units = "cm"\nhomography = { file = "walk.csv", direction = "image_to_world" }'), "files[0].homography.file", "walk.csv"),
])
def test_bad_spec_cli_exit_2_nothing_written(tmp_path: Path, cli, case: str, edit, key: str, text: str) -> None:
    """Through the CLI: one line naming the spec file and the key, exit 2, no store directory made."""
    spec = tmp_path / "bad.toml"
    spec.write_text(edit((EXAMPLES / "walk.toml").read_text()))
    proc = cli("ingest", "--data", EXAMPLES, "--out", tmp_path / "store", "--spec", spec, check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: {spec}: {key}: ") or (key in lines[0] and str(spec) in lines[0]), lines[0]
    assert text in lines[0]
    assert not (tmp_path / "store").exists()


def test_bad_rows_typed_errors(tmp_path: Path) -> None:
    """Bad rows get the readers' typed errors naming file, line and value; a `?` position is refused
    unless format.on_missing says what it means."""
    data = tmp_path / "data"
    data.mkdir()
    spec = parse_spec({**GOOD, "units": "cm"}, "toy.toml")
    reader = spec_reader(spec)()
    (data / "walk.csv").write_text("frame,track,x_cm,y_cm\n0,1,1.0,2.0\n10,1,abc,2.0\n")
    with pytest.raises(InputFormatError) as err:
        reader.inputs(data)
    assert err.value.line == 3 and err.value.value == "abc"
    (data / "walk.csv").write_text("frame,track,x_cm,y_cm\n0,1,1.0,2.0\n10,1,?,?\n")
    spec = parse_spec({**GOOD, "format": {**GOOD["format"], "missing": ["?"]}}, "toy.toml")
    with pytest.raises(InputFormatError, match="missing position") as err:
        spec_reader(spec)().inputs(data)
    assert err.value.line == 3
    (data / "walk.csv").write_text("frame,track,x_cm,y_cm\n0,1,1.0,2.0\n0,1,1.5,2.0\n")
    with pytest.raises(InputFormatError, match="duplicated"):
        list(spec_reader(parse_spec(GOOD, "toy.toml"))().scenes(data))


# ---------------------------------------------------------------- the docs' worked example, end to end


def doc_commands() -> list[list[str]]:
    text = (REPO / "docs" / "own-data.md").read_text()
    block = re.search(r"```sh\n(.*?)```", text, re.S).group(1)
    return [line.split()[1:] for line in block.splitlines() if line.startswith("trajprep ")]


def test_docs_example_end_to_end(tmp_path: Path, cli) -> None:
    """docs/own-data.md's worked example: its spec is docs/examples/walk.toml, and its commands run as
    written (no Python beyond the spec): ingest -> export -> tokenizer train -> eval baselines ->
    zero-shot prompts -> stats -> plot, each leaving what it says."""
    doc = (REPO / "docs" / "own-data.md").read_text()
    toml_block = re.search(r"```toml\n(.*?)```", doc, re.S).group(1)
    assert toml_block == (EXAMPLES / "walk.toml").read_text()
    shutil.copytree(EXAMPLES, tmp_path / "docs" / "examples")
    commands = doc_commands()
    assert [c[0] for c in commands][:5] == ["ingest", "export", "tokenizer", "eval", "zero-shot"]
    out = [cli(*c, cwd=tmp_path).stdout for c in commands]
    assert "walk: 1 scene files, 4 agents, 299 rows" in out[0]  # pedestrian 2's gap at frame 400: two agents
    assert (tmp_path / "walk-corpus" / "walk-test-8-12-meter-nocontext.json").stat().st_size > 0
    assert (tmp_path / "walk-tokenizer" / "tokenizer.json").is_file()
    assert re.search(r"Linear\s+\d+\.\d+/\d+\.\d+", out[3])
    assert (tmp_path / "walk-prompts" / "walk-requests.jsonl").stat().st_size > 0
    assert any((tmp_path / p).suffix == ".png" for c in commands for p in c)


# ---------------------------------------------------------------- TrajNet++ ndjson as a spec format


def test_ndjson_spec_reads_tracks_export_back(eth_both: Path, tmp_path: Path, cli) -> None:
    """A store's tracks written as TrajNet++ ndjson (``tracks export``, exact decimals) and read back
    through an ndjson spec (trajprep.interchange's parser) give the same frames, agents and metres;
    a prediction file is refused as a dataset."""
    out = tmp_path / "nd"
    cli("tracks", "export", "--store", eth_both, "--out", out, "--dataset", "eth-ucy-text", "--decimals", "exact")
    spec = tmp_path / "nd.toml"
    spec.write_text('name = "nd"\nframe_rate = 25.0\n[format]\ntype = "ndjson"\n[[files]]\nglob = "eth-ucy-text/all/*.ndjson"\n'
                    '[scenes.biwi_eth]\nframe_rate = 15.0\nresample = { method = "none" }\n')
    ingest_specs(out, tmp_path / "store", spec)
    cols = ["scene", "frame", "agent_id", "x", "y"]
    back = TrackStore.open(tmp_path / "store").tracks("nd").select(cols)
    ref = TrackStore.open(eth_both).tracks("eth-ucy-text", subset="all").select(cols)
    assert back.height == ref.height > 0 and back.equals(ref)
    bad = tmp_path / "pred"
    bad.mkdir()
    (bad / "p.ndjson").write_text('{"track": {"f": 0, "p": 1, "x": 1.0, "y": 2.0, "prediction_number": 0, "scene_id": 0}}\n')
    spec.write_text('name = "nd"\nframe_rate = 25.0\n[format]\ntype = "ndjson"\n[[files]]\nglob = "*.ndjson"\n')
    with pytest.raises(InputFormatError, match="prediction file"):
        ingest_specs(bad, tmp_path / "store2", spec)


# ---------------------------------------------------------------- time column, split kinds


def test_time_column_and_split_kinds(tmp_path: Path) -> None:
    """A time column in seconds (0.3 s steps, no frame rate): linear onto exact multiples of 0.4 s,
    frame = the 0.4 s step's number. Split kinds: leave-one-scene-out folds are the scenes; ``agents``
    cuts each scene's ids by the ratios; ``scenes`` takes glob entries."""
    data = tmp_path / "data"
    data.mkdir()
    for name, offset in (("a", 0), ("b", 100)):
        rows = "".join(f"{0.3 * k:.1f} {offset + a} {a + 0.1 * k} {0.05 * k}\n" for k in range(60) for a in range(1, 11))
        (data / f"{name}.txt").write_text(rows)
    spec = tmp_path / "t.toml"
    spec.write_text('name = "ts"\n[columns]\ntime = 1\nagent = 2\nx = 3\ny = 4\n[[files]]\nglob = "*.txt"\n'
                    '[splits.loo]\nkind = "leave-one-scene-out"\n[splits.ids]\nkind = "agents"\nratios = [0.5, 0.2, 0.3]\n'
                    '[splits.lists]\nkind = "scenes"\ntrain = ["a*"]\ntest = ["b/all"]\n')
    ingest_specs(data, tmp_path / "store", spec)
    store = TrackStore.open(tmp_path / "store")
    t = store.tracks("ts", "a").filter(pl.col("agent_id") == 1)
    assert np.array_equal(t["time_s"].to_numpy(), np.arange(45) * 400 / 1000)  # 0 .. 17.6 s inside 0 .. 17.7 s
    assert np.array_equal(t["frame"].to_numpy(), np.arange(45))
    np.testing.assert_allclose(t["x"].to_numpy(), 1 + 0.1 * t["time_s"].to_numpy() / 0.3, atol=1e-9)
    loo = get_split("ts-loo", store=store)
    assert loo.folds == ("a", "b") and loo.phases == ("train", "test")
    assert [p.scene for p in loo.parts(store, "a", "test")] == ["a"] and [p.scene for p in loo.parts(store, "a", "train")] == ["b"]
    ids = get_split("ts-ids", store=store)
    parts = {ph: ids.parts(store, "ts", ph) for ph in ids.phases}
    assert [(p.agent_min, p.agent_max) for p in parts["train"]] == [(1, 6), (101, 106)]
    assert [(p.agent_min, p.agent_max) for p in parts["test"]] == [(8, 11), (108, 111)]
    lists = get_split("ts-lists", store=store)
    assert [p.scene for p in lists.parts(store, "lists", "train")] == ["a"]
    with pytest.raises(TrajprepError, match="no phase 'val'"):
        lists.parts(store, "lists", "val")


def test_library_export_refuses_what_the_data_lacks(tmp_path: Path) -> None:
    """export_corpus with a pixel (or captioned) variant of a dataset without image or homography
    raises one ExportError naming the spec file and keys, before the output directory exists."""
    from trajprep.corpus.export import ExportOptions, export_corpus, split_phases
    from trajprep.corpus.variants import Variant
    from trajprep.corpus.writer import ExportError

    ingest_specs(EXAMPLES, tmp_path / "store", EXAMPLES / "walk.toml")
    store = TrackStore.open(tmp_path / "store")
    phases = split_phases(store, "walk-time", phases=["test"])
    for name, key in (("pixel-nocontext", "key homography / scale"), ("meter-multimodal-nocontext", "key image")):
        with pytest.raises(ExportError, match=re.escape(key)) as err:
            export_corpus(store, tmp_path / "corpus", phases, ExportOptions(variants=(Variant.parse(name),)))
        assert str(EXAMPLES / "walk.toml") in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "corpus").exists()
    export_corpus(store, tmp_path / "corpus", phases, ExportOptions(variants=(Variant.parse("meter-nocontext"),), trainer_config=False))
    assert (tmp_path / "corpus" / "walk-test-8-12-meter-nocontext.json").stat().st_size > 0
