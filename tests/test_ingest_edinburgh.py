"""The Edinburgh Informatics Forum reader (``edinburgh``) on the two real day files: an independent
re-read of the raw files, the exact 0.4 s grid, the leave-one-day-out split and typed errors."""

from __future__ import annotations

import bisect
import math
import random
import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError
from trajprep.ingest import ingest
from trajprep.readers.edinburgh import BASE, METRES_PER_PIXEL, parse_tracks
from trajprep.splits import get_split
from trajprep.store import TrackStore

DAY_FILES = {"01Jul": "tracks.01Jul.txt", "01Aug": "tracks.01Aug.txt"}
REPEATED = {"01Jul": 92, "01Aug": 13}
# tracks stored as two agents or more (97 and 4 are cut at a gap over 0.8 s; 10 of 01Jul's keep one
# piece with an instant on the 0.4 s grid)
SPLIT_TRACKS = {"01Jul": 87, "01Aug": 4}


@pytest.fixture(scope="module")
def store(store_of) -> TrackStore:
    return TrackStore.open(store_of("edinburgh"))


def plain_tracks(path: Path) -> dict[int, list[tuple[float, float, int]]]:
    """The TRACK lines of a day file with nothing but str methods: {track: [(x, y, frame), ...]}."""
    tracks = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("TRACK.R"):
            name, body = line.split("=", 1)
            points = body.strip("[];").split(";")
            tracks[int(name[len("TRACK.R"):])] = [
                (float(p.strip("[] ").split()[0]), float(p.strip("[] ").split()[1]), int(p.strip("[] ").split()[2])) for p in points
            ]
    return tracks


def plain_grid(points: list[tuple[float, float, int]]) -> list[tuple[float, float, float, int]]:
    """(time, x m, y m, piece) on the multiples of 0.4 s inside each piece of a track (repeated frames:
    the first; a gap over 0.8 s cuts the track), by linear interpolation written out."""
    kept = [p for i, p in enumerate(points) if i == 0 or p[2] != points[i - 1][2]]
    pieces, piece = [], [kept[0]]
    for a, b in zip(kept, kept[1:]):
        if (b[2] - a[2]) / 9.0 > 0.8:
            pieces.append(piece)
            piece = []
        piece.append(b)
    pieces.append(piece)
    out = []
    for number, piece in enumerate(pieces):
        frames = [p[2] for p in piece]
        # instants k * 0.4 s = frame 3.6 k: 18 k >= 5 * first frame and 18 k <= 5 * last frame
        for k in range(-(-5 * piece[0][2] // 18), 5 * piece[-1][2] // 18 + 1):
            f = 3.6 * k
            i = bisect.bisect_right(frames, f + 1e-9) - 1
            j = min(i + 1, len(piece) - 1)
            w = 0.0 if j == i else (f - piece[i][2]) / (piece[j][2] - piece[i][2])
            x = piece[i][0] + w * (piece[j][0] - piece[i][0])
            y = piece[i][1] + w * (piece[j][1] - piece[i][1])
            out.append((0.4 * k, x * 0.0247, -y * 0.0247, number))
    return out


def test_independent_parse_of_a_sample(store: TrackStore, data_root: Path) -> None:
    """40 random tracks of each day, re-read with str methods: the parser's points equal them (within
    1e-6 m), and the store's rows are their linear interpolation on the 0.4 s grid (within 1e-6 m),
    each piece of a track cut at a gap under its own agent id, track * 1000 + piece."""
    rng = random.Random(22)
    for day, name in DAY_FILES.items():
        path = data_root / BASE / name
        plain = plain_tracks(path)
        parsed = {t.track: t.points for t in parse_tracks(path)}
        assert sorted(parsed) == sorted(plain)
        rows = store.tracks("edinburgh", day, "all").with_columns((pl.col("agent_id") // 1000).alias("track")).partition_by("track", as_dict=True)
        for track in rng.sample(sorted(plain), 40):
            assert np.abs((parsed[track][:, :2] - np.array(plain[track])[:, :2]) * METRES_PER_PIXEL).max() < 1e-6
            assert parsed[track][:, 2].tolist() == [p[2] for p in plain[track]]
            mine = rows[(track,)].sort("time_s").select("time_s", "x", "y", pl.col("agent_id") % 1000).to_numpy()
            expected = np.array(plain_grid(plain[track]))
            assert mine.shape == expected.shape, (day, track)
            assert np.abs(mine[:, 0] - expected[:, 0]).max() < 1e-9 and (mine[:, 3] == expected[:, 3]).all()
            assert np.abs(mine[:, 1:3] - expected[:, 1:3]).max() < 1e-6, (day, track)


def test_counts_grid_and_metadata(store: TrackStore) -> None:
    """Two scenes; every time an exact multiple of 0.4 s on the track convention's 45 Hz clock
    (time_s = frame / 45, rows of an agent 18 ticks apart); the resampling, the clock and the cut
    tracks recorded in the scene metadata."""
    expected = {"01Jul": (1262, 1355, 31957, 111230), "01Aug": (146, 150, 6312, 22195)}
    for day, (tracks, agents, rows, raw) in expected.items():
        meta = store.scene("edinburgh", day, "all")
        assert (meta.agents, meta.rows, meta.native_fps, meta.units, meta.image_path) == (agents, rows, 45.0, "m", None)
        r = meta.metadata["resampling"]
        assert r == {
            "method": "linear", "native_step_s": 1 / 9, "step_s": 0.4, "max_gap_s": 0.8,
            "rows_in": raw - REPEATED[day], "rows_out": rows,
        }
        assert meta.metadata["split_tracks"] == SPLIT_TRACKS[day] and meta.frame_step == 18
        assert meta.metadata["frame_clock"] == {"hz": 45.0, "source_fps": 9.0, "ticks_per_source_frame": 5, "source_frame": "frame / 5"}
        assert meta.metadata["tracks"] == tracks and meta.metadata["agent_id"].startswith("track * 1000 + piece")
        assert meta.metadata["repeated_frames_dropped"] == REPEATED[day] and meta.sample_step_s == 0.4
        t = store.tracks("edinburgh", day, "all")
        k = t["time_s"].to_numpy() / 0.4
        assert np.abs(k - np.round(k)).max() < 1e-9
        assert (t["frame"].to_numpy() == np.round(k) * 18).all() and np.array_equal(t["time_s"].to_numpy(), t["frame"].to_numpy() / 45.0)
        steps = t.sort(["agent_id", "time_s"]).select(pl.col("frame").diff().over("agent_id").drop_nulls())["frame"]
        assert steps.unique().to_list() == [18] and t["px"].null_count() == t.height
        gaps = t.sort(["agent_id", "time_s"]).select(pl.col("time_s").diff().over("agent_id").drop_nulls())["time_s"]
        assert gaps.max() < 0.4 + 1e-9  # an agent is one piece: every step is one 0.4 s step


def test_leave_one_day_out(store: TrackStore) -> None:
    """edinburgh-days: each fold tests on its day and trains/validates 8:2 by time on the other day."""
    spec = get_split("edinburgh-days")
    assert spec.folds == ("01Jul", "01Aug")
    for fold, other in (("01Jul", "01Aug"), ("01Aug", "01Jul")):
        (test,) = spec.parts(store, fold, "test")
        (train,) = spec.parts(store, fold, "train")
        (val,) = spec.parts(store, fold, "val")
        assert test.scene == fold and train.scene == other == val.scene
        frames = store.tracks("edinburgh", other, "all")["frame"]
        assert train.frame_min == frames.min() and train.frame_max == val.frame_min and val.frame_max == frames.max() + 1
        share = (train.frame_max - train.frame_min) / (val.frame_max - train.frame_min)
        assert math.isclose(share, 0.8, abs_tol=1e-3)


HEAD = "% Total number of trajectories in file are  {n} \n\n"


def small_file(data_root: Path, n: int = 3) -> list[str]:
    """The header and first ``n`` tracks of the real 01Aug file, as lines (Properties, TRACK alternate)."""
    lines = [ln for ln in (data_root / BASE / "tracks.01Aug.txt").read_text().splitlines() if ln.strip().startswith(("Properties", "TRACK"))]
    return lines[: 2 * n]


BAD_CASES = {
    # name: (edit of the 3-track file's lines, expected line, value part, problem part)
    "track without properties": (lambda ls: [ls[0], ls[1], ls[3], ls[4], ls[5]], 5, "TRACK.R2", "without its Properties"),
    "non-numeric": (lambda ls: ls[:3] + [ls[3].replace("=[[", "=[[4x", 1)] + ls[4:], 6, "4x", "non-numeric"),
    "cut mid-line": (lambda ls: ls[:5] + [ls[5][: len(ls[5]) // 2]], 8, "TRACK.R3", "cut short"),
    "missing last track": (lambda ls: ls[:4], 1, 3, "header declares"),
    "length disagrees": (lambda ls: [ls[0].replace("[53 ", "[54 ", 1)] + ls[1:], 4, "53 points", "Properties give 54"),
    "point outside the image": (lambda ls: ls[:5] + [re.sub(r"=\[\[[0-9]+", "=[[700", ls[5], count=1)], 8, "700", "outside the 640x480"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_is_a_typed_error_and_nothing_is_written(case: str, data_root: Path, mirror, tmp_path: Path) -> None:
    """Each broken file stops ingest with an InputFormatError naming the file, line and value; no
    store is written."""
    edit, line, value, problem = BAD_CASES[case]
    lines = small_file(data_root)
    assert lines[0].startswith("Properties.R1=[53 ")
    text = HEAD.format(n=3) + "\n".join(edit(lines)) + "\n"
    root = mirror(replace={f"{BASE}/tracks.01Jul.txt": text})
    out = tmp_path / "store"
    with pytest.raises(InputFormatError) as err:
        ingest(root, out, ("edinburgh",), verify_data="off")
    assert err.value.path.name == "tracks.01Jul.txt" and err.value.line == line, str(err.value)
    assert str(value) in str(err.value.value) and problem in err.value.problem, str(err.value)
    assert not (out / "manifest.json").exists() and not list(out.glob("tracks/*"))


def test_downstream_commands_run(store_of, cli, tmp_path: Path) -> None:
    """The real CLI on the Edinburgh store: stats, label, export (the caption-free variant), eval
    baselines, zero-shot prompts and plot scene --metres all run on the edinburgh-days split."""
    store = store_of("edinburgh")
    split = ("--split", "edinburgh-days")
    stats = cli("stats", "--store", store).stdout
    assert re.search(r"^edinburgh\s+edinburgh-days\s+01Aug\s+test\s+1\s+150\s", stats, re.M)
    assert "1193 targets" in cli("label", "--store", store, *split, "--folds", "01Aug", "--phases", "test").stdout.replace(",", "")
    out = tmp_path / "corpus"
    cli("export", "--store", store, "--out", out, *split, "--folds", "01Aug", "--phases", "test", "--variants", "meter-nocontext", "--no-progress")
    records = (out / "01Aug-test-8-12-meter-nocontext.json").read_text().splitlines()
    assert len(records) == 1193 and '"scene": "01Aug"' in records[0]
    baselines = cli("eval", "baselines", "--store", store, *split).stdout
    assert re.search(r"^Linear\s+\d+\.\d\d/\d+\.\d\d", baselines, re.M) and "targets: 01Jul 3734, 01Aug 1193" in baselines
    cli("zero-shot", "prompts", "--store", store, *split, "--folds", "01Aug", "--out", tmp_path / "prompts")
    assert (tmp_path / "prompts" / "01Aug-requests.jsonl").stat().st_size > 0
    png = tmp_path / "01Aug.png"
    cli("plot", "scene", "--store", store, "--scene", "01Aug", "--metres", "--out", png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    refused = cli("plot", "scene", "--store", store, "--scene", "01Aug", "--out", tmp_path / "px.png", check=False)
    assert refused.returncode == 2 and "--metres" in refused.stderr and not (tmp_path / "px.png").exists()
