"""Interchange formats (docs/interchange.md): TrajNet++ ndjson read and written, sgan text written,
checked against the trajnetplusplustools package and the ETH/UCY release files, through the real CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trajnetplusplustools as tnt
from hypothesis import given, settings
from test_readers_fuzz import FUZZ, agrees, contents, encode  # the readers' fuzzing machinery
from trajnetplusplustools import SceneRow, TrackRow, writers

from trajprep.errors import InputFormatError, StoreError, TrajprepError
from trajprep.interchange import parse_trajnetpp_ndjson, trajnetpp
from trajprep.interchange.export import TracksExportOptions, export_dataset_tracks, export_split_tracks
from trajprep.outputs import LOCK, OutputDir, OwnershipError
from trajprep.readers.eth_ucy import benchmark_files
from trajprep.splits import SplitPart, SplitSpec, split_tracks
from trajprep.store import TrackStore
from trajprep.windows import phase_windows

COLUMNS = ("frame", "agent_id", "x", "y")


@pytest.fixture(scope="module")
def trajnetpp_export(eth_ucy_store: Path, tmp_path_factory: pytest.TempPathFactory, cli) -> Path:
    """Fold eth's val and test phases as TrajNet++ ndjson, written by the real CLI."""
    out = tmp_path_factory.mktemp("interchange") / "trajnetpp"
    proc = cli("tracks", "export", "--store", eth_ucy_store, "--split", "leave-one-out", "--folds", "eth",
               "--phases", "val,test", "--format", "trajnetpp", "--out", out)
    assert "trajnetpp files" in proc.stdout
    return out


def test_trajnetpp_files_read_back_by_trajnetplusplustools(trajnetpp_export: Path, eth_ucy_store: Path) -> None:
    """trajnetplusplustools.Reader reads every scene and track row of every written file: the rows are
    the store's part (none lost or added), each position the store's rounded to 2 decimals (within
    0.005 m), each line the package's own writer's text for the store's row; the scenes are the
    corpus's targets (one per pedestrian-window of phase_windows), each primary pedestrian present at
    all 20 frames of its scene."""
    store = TrackStore.open(eth_ucy_store)
    manifest = json.loads((trajnetpp_export / "manifest.json").read_text())
    assert manifest["exports"][-1]["decimals"] == 2 and manifest["format"] == "trajnetpp"
    scenes_by_phase: dict[str, int] = {}
    for rel, entry in manifest["files"].items():
        path = trajnetpp_export / rel
        reader = tnt.Reader(str(path), scene_type="rows")
        rows = [r for frame_rows in reader.tracks_by_frame.values() for r in frame_rows]
        tracks = split_tracks(store, SplitPart(**entry["part"]), COLUMNS).sort("frame", "agent_id")
        assert len(rows) == tracks.height == entry["rows"] > 0, rel
        got = np.array(sorted((r.frame, r.pedestrian, r.x, r.y) for r in rows))
        want = tracks.to_numpy()
        assert np.array_equal(got[:, :2], want[:, :2]), rel
        assert np.abs(got[:, 2:] - want[:, 2:]).max() <= 0.005 + 1e-9
        expected_lines = [writers.trajnet(TrackRow(int(f), int(a), x, y)) for f, a, x, y in tracks.iter_rows()]
        text_lines = path.read_text().splitlines()
        assert [ln for ln in text_lines if ln.startswith('{"track"')] == expected_lines, rel
        assert len(reader.scenes_by_id) == entry["scenes"]
        assert [ln for ln in text_lines if ln.startswith('{"scene"')] == [writers.trajnet(s) for s in reader.scenes_by_id.values()]
        for scene_id, primary, scene_rows in reader.scenes():
            scene = reader.scenes_by_id[scene_id]
            assert scene.fps == 1.5 if "biwi_eth" in rel else scene.fps == 2.5
            own = sorted(r.frame for r in scene_rows if r.pedestrian == primary)
            assert len(own) == 20 and own[0] == scene.start and own[-1] == scene.end, (rel, scene_id)
        phase = rel.split("/")[1]
        scenes_by_phase[phase] = scenes_by_phase.get(phase, 0) + entry["scenes"]
    for phase, count in scenes_by_phase.items():
        assert count == phase_windows(store, "leave-one-out", "eth", phase).num_peds


def test_parse_reads_trajnetplusplustools_writer_output(tmp_path: Path, eth_ucy_store: Path) -> None:
    """Files the package's writer functions produce (scene rows with tags, plain track rows, and
    prediction rows) parse to exactly what was written; the vectorised path (the package's layout)
    and the line-by-line path (the same file with CRLF line ends) give the same arrays."""
    tracks = TrackStore.open(eth_ucy_store).tracks("eth-ucy", "biwi_hotel", "val", COLUMNS)
    f, a, xy = tracks["frame"].to_numpy(), tracks["agent_id"].to_numpy(), tracks.select("x", "y").to_numpy()
    scenes = [SceneRow(0, int(a[0]), int(f[0]), int(f[0]) + 190, 2.5, [1, [2, 4]]), SceneRow(1, int(a[-1]), int(f[-1]) - 190, int(f[-1]), 2.5, 3)]
    lines = [writers.trajnet(s) for s in scenes] + [writers.trajnet(TrackRow(int(fi), int(ai), x, y)) for fi, ai, (x, y) in zip(f, a, xy)]
    plain = tmp_path / "plain.ndjson"
    plain.write_text("\n".join(lines) + "\n")
    parsed = parse_trajnetpp_ndjson(plain)
    assert np.array_equal(parsed.frames, f) and np.array_equal(parsed.agents, a)
    assert np.array_equal(parsed.xy, np.vectorize(lambda v: round(v, 2))(xy))
    assert np.array_equal(parsed.lines, np.arange(3, len(lines) + 1))
    assert [(s.id, s.p, s.s, s.e, s.fps, s.tag, s.line) for s in parsed.scenes] == [
        (0, scenes[0].pedestrian, scenes[0].start, scenes[0].end, 2.5, (1, (2, 4)), 1), (1, scenes[1].pedestrian, scenes[1].start, scenes[1].end, 2.5, 3, 2)]
    assert not parsed.has_predictions
    crlf = tmp_path / "crlf.ndjson"
    crlf.write_bytes(plain.read_bytes().replace(b"\n", b"\r\n"))
    careful = parse_trajnetpp_ndjson(crlf)
    for name in ("frames", "agents", "xy", "lines", "prediction_number", "scene_id"):
        assert np.array_equal(getattr(careful, name), getattr(parsed, name)), name
    assert careful.scenes == parsed.scenes
    # a prediction file: the same rows twice, as prediction 0 and 1 of scene 0 (not duplicates)
    pred_rows = [writers.trajnet(TrackRow(int(fi), int(ai), x, y, k, 0)) for k in (0, 1) for fi, ai, (x, y) in zip(f[:50], a[:50], xy[:50])]
    pred = tmp_path / "pred.ndjson"
    pred.write_text("\n".join([writers.trajnet(scenes[0]), *pred_rows]) + "\n")
    p = parse_trajnetpp_ndjson(pred)
    assert p.has_predictions and p.prediction_number.tolist() == [0] * 50 + [1] * 50 and set(p.scene_id.tolist()) == {0}
    assert np.array_equal(p.frames, np.concatenate([f[:50], f[:50]]))


BAD_LINES = [
    # (line 2 of a file after one good track row, problem, value named in the error)
    ("{'track': 1}", "not JSON", "{'track': 1}"),
    ('[1, 2]', "not a scene or track row", "[1, 2]"),
    ('{"person": {"f": 0}}', "neither a scene nor a track row", '{"person": {"f": 0}}'),
    ('{"track": {"f": 10, "p": 1, "x": 1.0}}', "track row without key 'y'", '{"track": {"f": 10, "p": 1, "x": 1.0}}'),
    ('{"track": {"f": 10, "p": 1, "x": 1.0, "y": 2, "z": 0}}', "track row with unknown key 'z'", '{"track": {"f": 10, "p": 1, "x": 1.0, "y": 2, "z": 0}}'),
    ('{"track": {"f": 10, "p": 1, "x": "1.0", "y": 2}}', "track 'x' is not a number", "1.0"),
    ('{"track": {"f": 10, "p": 1, "x": true, "y": 2}}', "track 'x' is not a number", True),
    ('{"track": {"f": 10.5, "p": 1, "x": 1.0, "y": 2}}', "track 'f' is not an integer", 10.5),
    ('{"track": {"f": 10, "p": 1, "x": NaN, "y": 2}}', "track position is not finite", "(nan, 2.0)"),
    ('{"track": {"f": 10, "p": 1, "x": 1e999, "y": 2}}', "track position is not finite", "(inf, 2.0)"),
    ('{"track": {"f": 0, "p": 1, "x": 3.0, "y": 4.0}}', "duplicated (frame, pedestrian) track row", "frame 0, pedestrian 1"),
    ('{"track": {"f": -10, "p": 1, "x": 3.0, "y": 4.0}}', "frame outside 0..", "-10"),
    ('{"scene": {"id": 0, "p": 1, "s": 20, "e": 10}}', "scene starts after it ends", "s=20, e=10"),
    ('{"scene": {"id": 0, "p": 1, "s": 0, "e": 10, "fps": 0}}', "scene 'fps' is not a positive finite number", 0.0),
]


@pytest.mark.parametrize("bad, problem, value", BAD_LINES)
def test_bad_ndjson_lines_are_typed_errors(tmp_path: Path, bad: str, problem: str, value: object) -> None:
    """Each malformed line is an InputFormatError naming the file, line 2 and the value -- never a
    skipped row (the duplicate and the negative frame are in the package's layout: they go through
    the vectorised path, the others through the line-by-line one)."""
    path = tmp_path / "bad.ndjson"
    path.write_text('{"track": {"f": 0, "p": 1, "x": 1.0, "y": 2.0}}\n' + bad + "\n")
    with pytest.raises(InputFormatError) as err:
        parse_trajnetpp_ndjson(path)
    assert (err.value.path, err.value.line) == (path, 2)
    assert problem in err.value.problem and (err.value.value == value or str(err.value.value) == str(value))


def test_sgan_text_round_trip_against_the_release(eth_ucy_store: Path, data_root: Path, tmp_path: Path) -> None:
    """The eth-ucy store written back as sgan text (the whole dataset) gives every release file's rows:
    22 of the 24 files byte for byte; all_data/biwi_eth.txt and biwi_hotel.txt write their frame ids as
    integers ("780", not "780.0") and differ only in that token; every position is the source's float
    exactly (max difference 0)."""
    manifest = export_dataset_tracks(eth_ucy_store, tmp_path / "sgan", ["eth-ucy"], TracksExportOptions(format="sgan"))
    assert manifest["exports"][-1]["decimals"] is None and manifest["totals"]["rows"] == 148856
    identical, frame_token_only = [], []
    for source, scene, subset in benchmark_files(data_root):
        written = tmp_path / "sgan" / "eth-ucy" / subset / source.name
        ours, theirs = written.read_text().splitlines(), source.read_text().splitlines()
        assert len(ours) == len(theirs), source.name
        if written.read_bytes() == source.read_bytes():
            identical.append(source.name)
            continue
        a, b = (np.array([ln.split("\t") for ln in rows]) for rows in (ours, theirs))
        assert np.array_equal(a[:, 1:], b[:, 1:]), source.name  # agent and position tokens identical
        assert np.array_equal(a[:, 0].astype(float), b[:, 0].astype(float))
        frame_token_only.append(f"{subset}/{source.name}")
    assert len(identical) == 22 and frame_token_only == ["all/biwi_eth.txt", "all/biwi_hotel.txt"]


def test_cli_refuses_foreign_directory_and_reruns_deterministically(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """A non-empty directory trajprep did not write is refused (exit 2, one line, its file untouched);
    a re-run writes the same bytes; another format into the same directory is refused (one format per
    directory) and, with prune, replaces the earlier files; its ndjson parses back to the store's
    rows, one scene per target of the phase."""
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    proc = cli("tracks", "export", "--store", eth_ucy_store, "--out", foreign, "--dataset", "eth-ucy", check=False)
    assert proc.returncode == 2 and "not written by trajprep" in proc.stderr and proc.stderr.count("\n") == 1
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    out = tmp_path / "out"
    args = ("tracks", "export", "--store", eth_ucy_store, "--out", out)
    cli(*args, "--dataset", "eth-ucy", "--format", "sgan")
    first = {p.relative_to(out): p.read_bytes() for p in out.rglob("*.txt")}
    assert len(first) == 24
    export_dataset_tracks(eth_ucy_store, out, ["eth-ucy"], TracksExportOptions(format="sgan"))  # the library, as the CLI calls it
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*.txt")} == first
    with pytest.raises(TrajprepError, match="holds sgan files .* one format per directory"):
        export_split_tracks(eth_ucy_store, out, "leave-one-out", ["hotel"], ["test"])
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*.txt")} == first
    export_split_tracks(eth_ucy_store, out, "leave-one-out", ["hotel"], ["test"], prune=True)
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and not p.name.startswith(".trajprep"))
    assert written == ["hotel/test/biwi_hotel.ndjson", "manifest.json"]
    store = TrackStore.open(eth_ucy_store)
    parsed = parse_trajnetpp_ndjson(out / "hotel/test/biwi_hotel.ndjson")
    tracks = store.tracks("eth-ucy", "biwi_hotel", "all", COLUMNS).sort("frame", "agent_id")
    assert np.array_equal(parsed.frames, tracks["frame"].to_numpy()) and np.array_equal(parsed.agents, tracks["agent_id"].to_numpy())
    assert np.abs(parsed.xy - tracks.select("x", "y").to_numpy()).max() <= 0.005 + 1e-9
    assert len(parsed.scenes) == phase_windows(store, "leave-one-out", "hotel", "test").num_peds


def test_another_selection_is_kept_and_pruned_only_on_request(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """Issue #31: `--folds eth --phases test`, then `--folds hotel --phases test` into one --out keeps
    eth/test/ (a note on stderr says so; the manifest lists both selections' files); re-writing hotel
    replaces its own file only; --prune removes eth's file (printed on stdout) and its manifest entry,
    keeps hotel's bytes, and leaves a file trajprep did not write in eth/test/ (and so that folder)."""
    out = tmp_path / "out"
    args = ("tracks", "export", "--store", eth_ucy_store, "--out", out, "--format", "sgan", "--split", "leave-one-out", "--phases", "test")
    cli(*args, "--folds", "eth")
    eth = (out / "eth/test/biwi_eth.txt").read_bytes()
    (out / "eth/test/README.txt").write_text("mine")  # not trajprep's: never removed, --prune included
    proc = cli(*args, "--folds", "hotel")
    assert proc.stdout.startswith("wrote 1 sgan files (6,543 track rows)")
    assert "note: kept 1 file of other selections" in proc.stderr and "removed" not in proc.stdout
    assert (out / "eth/test/biwi_eth.txt").read_bytes() == eth
    manifest = json.loads((out / "manifest.json").read_text())
    assert list(manifest["files"]) == ["eth/test/biwi_eth.txt", "hotel/test/biwi_hotel.txt"] and manifest["totals"]["files"] == 2
    assert [e["selection"]["folds"] for e in manifest["exports"]] == [["eth"], ["hotel"]]
    hotel = (out / "hotel/test/biwi_hotel.txt").read_bytes()
    cli(*args, "--folds", "hotel")
    assert [e["selection"]["folds"] for e in json.loads((out / "manifest.json").read_text())["exports"]] == [["eth"], ["hotel"]]
    proc = cli(*args, "--folds", "hotel", "--prune")
    assert f"removed {out / 'eth/test/biwi_eth.txt'}" in proc.stdout and "note: kept" not in proc.stderr
    assert sorted(p.name for p in (out / "eth").rglob("*")) == ["README.txt", "test"]  # its folder stays for it
    assert (out / "eth/test/README.txt").read_text() == "mine" and (out / "hotel/test/biwi_hotel.txt").read_bytes() == hotel
    manifest = json.loads((out / "manifest.json").read_text())
    assert list(manifest["files"]) == ["hotel/test/biwi_hotel.txt"] and manifest["removed"] == ["eth/test/biwi_eth.txt"]
    assert "eth/test/biwi_eth.txt" not in OutputDir.read_ledger(out)["files"]


def test_outputs_that_are_the_store_the_data_or_a_corpus_are_refused(eth_ucy_store: Path, data_root: Path, tmp_path: Path) -> None:
    """The store itself, a folder inside the data root, and another kind of trajprep directory are
    refused (OwnershipError) with nothing written there."""
    corpus = tmp_path / "corpus"
    with OutputDir(corpus, "corpus") as od:
        od.write_text("a.json", "{}")
    before = {p: p.stat().st_mtime_ns for p in [*eth_ucy_store.rglob("*"), *corpus.rglob("*")]}
    for out, says in ((eth_ucy_store, "the store"), (data_root / "eth-ucy" / "export", "the data root"), (corpus, "a trajprep corpus directory")):
        with pytest.raises(OwnershipError, match=says):
            export_dataset_tracks(eth_ucy_store, out, ["eth-ucy"], TracksExportOptions(format="sgan"))
    assert {p: p.stat().st_mtime_ns for p in [*eth_ucy_store.rglob("*"), *corpus.rglob("*")]} == before
    assert not (data_root / "eth-ucy" / "export").exists()


def test_a_failing_export_leaves_the_directory_as_it_was(eth_ucy_store: Path, tmp_path: Path) -> None:
    """All or nothing: a split whose second part has no rows fails (StoreError naming it) after the
    first part's text is made; nothing is renamed into place -- a first run leaves no directory, a
    re-run leaves the earlier export's files and manifest byte for byte."""
    bad = SplitSpec("bad", "eth-ucy", ("f",), ("test",), lambda store, fold, phase: [
        SplitPart("eth-ucy", "biwi_eth", "all"), SplitPart("eth-ucy", "biwi_hotel", "all", frame_min=10**7)], "second part empty")
    out = tmp_path / "out"
    with pytest.raises(StoreError, match="biwi_hotel/all: no track rows"):
        export_split_tracks(eth_ucy_store, out, bad)
    assert not out.exists()
    export_split_tracks(eth_ucy_store, out, "leave-one-out", ["eth"], ["test"])
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != LOCK}
    with pytest.raises(StoreError):
        export_split_tracks(eth_ucy_store, out, bad)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != LOCK} == before
    assert sorted(str(p.relative_to(out)) for p in before) == [".trajprep-owned.json", "eth/test/biwi_eth.ndjson", "manifest.json"]


# ------------------------------------------------------------------ fuzz (tests/test_readers_fuzz.py's machinery)

NDJSON_SAMPLES = {
    # the package's layout (the vectorised path, until an edit leaves it)
    "writer layout": (
        '{"scene": {"id": 0, "p": 1, "s": 0, "e": 20, "fps": 2.5, "tag": [1, [2]]}}\n'
        '{"track": {"f": 0, "p": 1, "x": 8.46, "y": 3.59}}\n'
        '{"track": {"f": 10, "p": 1, "x": 9.57, "y": -3.79}}\n'
        '{"track": {"f": 10, "p": 2, "x": 1, "y": 2.5e-1}}\n'
    ),
    # prediction rows, integral floats: line by line
    "other layout": (
        '{"scene": {"id": 0, "p": 1, "s": 0, "e": 20}}\n'
        '{"track": {"f": 0.0, "p": 1, "x": 8.46, "y": 3.59}}\n'
        '{"track":{"f":10,"p":2,"x":1.5,"y":2.0,"prediction_number":0,"scene_id":0}}\n'
        '{"track": {"f": 10, "p": 2, "x": 1.5, "y": 2.0, "prediction_number": 1, "scene_id": 0}}\n'
    ),
}


def ref_trajnetpp(data: bytes):
    """The rules in plain Python: (frames, agents, xy, lines, scene count), or None where refused."""
    try:
        text = data.decode("utf-8").removeprefix("\ufeff").replace("\r\n", "\n")
    except UnicodeDecodeError:
        return None
    rows, keys, scenes = [], set(), 0

    def integer(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, float) and not v.is_integer()):
            return None
        return int(v) if abs(v) <= 2**53 else None

    for number, line in enumerate(text.split("\n"), 1):
        if not line.strip(" \t\r"):
            continue
        try:
            row = json.loads(line)
        except ValueError:
            return None
        if not isinstance(row, dict) or len(row) != 1 or not isinstance(next(iter(row.values())), dict):
            return None
        kind, body = next(iter(row.items()))
        if kind == "scene":
            if any(integer(body.get(k)) is None for k in ("id", "p", "s", "e")):
                return None
            scenes += 1
        elif kind == "track":
            f, p = integer(body.get("f")), integer(body.get("p"))
            x, y = body.get("x"), body.get("y")
            if f is None or p is None or not 0 <= f <= 10**8 or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in (x, y)):
                return None
            key = (f, p, body.get("prediction_number"), body.get("scene_id"))
            if key in keys:
                return None
            keys.add(key)
            rows.append((f, p, float(x), float(y), number))
        else:
            return None
    return (np.array(rows).reshape(-1, 5), scenes) if rows else None


def _same_as_reference(got, expected) -> None:
    table, scenes = expected
    assert np.array_equal(got.frames, table[:, 0]) and np.array_equal(got.agents, table[:, 1])
    assert np.array_equal(got.xy, table[:, 2:4]) and np.array_equal(got.lines, table[:, 4])
    assert len(got.scenes) == scenes


@pytest.mark.parametrize("sample", list(NDJSON_SAMPLES))
def test_ndjson_parser_agrees_with_reference(tmp_path: Path, sample: str) -> None:
    """Fuzzed ndjson (line and token edits of a valid file, random text): a typed error, or exactly the
    plain-Python reference's rows, whichever path (vectorised or line by line) the file takes; the
    unmutated sample and some of the edits are accepted (the comparison is exercised)."""
    path = tmp_path / "fuzz.ndjson"
    text = NDJSON_SAMPLES[sample]
    path.write_bytes(text.encode())
    assert agrees(lambda: parse_trajnetpp_ndjson(path), ref_trajnetpp(text.encode()), _same_as_reference, b"sample")
    assert (trajnetpp._rows_fast(path, text.encode()) is not None) == (sample == "writer layout")

    accepted = []

    @settings(FUZZ, max_examples=100)
    @given(text=contents(text))
    def check(text: str) -> None:
        data = encode(text)
        path.write_bytes(data)
        accepted.append(agrees(lambda: parse_trajnetpp_ndjson(path), ref_trajnetpp(data), _same_as_reference, data))

    check()
    assert any(accepted)
