"""The HERMES reader (``hermes``) on the 48 real run files: an independent re-read of a sample, the
exact 0.4 s grid of a 16 fps recording, the split by experiment family and typed errors."""

from __future__ import annotations

import bisect
import random
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError
from trajprep.ingest import ingest
from trajprep.readers.hermes import BASE, read_run
from trajprep.splits import get_split
from trajprep.store import TrackStore

SAMPLE_FILES = ("Corridor-1D/uo-050-180-180.txt", "Corridor-1D/uo-300-300-200.txt", "Corridor-2D/bot-300-050-050.txt", "Corridor-2D/boa-300-frei.txt")


@pytest.fixture(scope="module")
def store(store_of) -> TrackStore:
    return TrackStore.open(store_of("hermes"))


def plain_rows(path: Path) -> dict[int, list[tuple[int, float, float]]]:
    """{id: [(frame, x cm, y cm), ...]} with str methods only."""
    out: dict[int, list[tuple[int, float, float]]] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            i, f, x, y, _ = line.split()
            out.setdefault(int(i), []).append((int(f), float(x), float(y)))
    return out


def plain_grid(rows: list[tuple[int, float, float]]) -> list[tuple[float, int, float, float]]:
    """(time, frame, x m, y m) at every k * 0.4 s inside the track (recording frame 6.4 k, frame 32 k of
    the store's 80 Hz clock), linear."""
    rows = sorted(rows)
    frames = [r[0] for r in rows]
    out = []
    for k in range(-(-5 * frames[0] // 32), 5 * frames[-1] // 32 + 1):
        f = 6.4 * k
        i = bisect.bisect_right(frames, f + 1e-9) - 1
        j = min(i + 1, len(rows) - 1)
        w = 0.0 if j == i else (f - frames[i]) / (frames[j] - frames[i])
        out.append((0.4 * k, 32 * k, (rows[i][1] + w * (rows[j][1] - rows[i][1])) / 100, (rows[i][2] + w * (rows[j][2] - rows[i][2])) / 100))
    return out


def test_independent_parse_of_a_sample(store: TrackStore, data_root: Path) -> None:
    """Four runs re-read with str methods: the parser's metres equal cm / 100 (within 1e-6 m) for every
    row, and 15 random pedestrians' stored rows are their linear interpolation at 0.4 s (1e-6 m)."""
    rng = random.Random(22)
    for rel in SAMPLE_FILES:
        path = data_root / BASE / rel
        plain = plain_rows(path)
        agents, frames, metres, _ = read_run(path, 1e6)
        ids = sorted(plain)
        expected = np.array([(i, f, x / 100, y / 100) for i in ids for f, x, y in sorted(plain[i])])
        assert (agents == expected[:, 0]).all() and (frames == expected[:, 1]).all()
        assert np.abs(metres - expected[:, 2:]).max() < 1e-6
        stored = store.tracks("hermes", path.stem, "all")
        assert (stored["agent_id"] % 1000 == 0).all()  # id * 1000 + piece: no track is cut
        rows = stored.with_columns(pl.col("agent_id") // 1000).partition_by("agent_id", as_dict=True)
        assert sorted(k[0] for k in rows) == ids
        for agent in rng.sample(ids, 15):
            mine = rows[(agent,)].sort("time_s").select("time_s", "frame", "x", "y").to_numpy()
            grid = np.array(plain_grid(plain[agent]))
            assert mine.shape == grid.shape, (rel, agent)
            assert np.abs(mine[:, 0] - grid[:, 0]).max() < 1e-9 and (mine[:, 1] == grid[:, 1]).all()
            assert np.abs(mine[:, 2:] - grid[:, 2:]).max() < 1e-6, (rel, agent)


def test_every_run_file_against_an_independent_read(store: TrackStore, data_root: Path) -> None:
    """Every one of the 48 run files, re-read with str methods: its pedestrian ids are the stored ones,
    and 3 random pedestrians of each have exactly the stored rows of their linear interpolation at
    0.4 s (within 1e-6 m)."""
    rng = random.Random(48)
    files = sorted((data_root / BASE).glob("Corridor-*/*.txt"))
    assert len(files) == 48
    tracks = store.tracks("hermes", columns=["scene", "agent_id", "time_s", "frame", "x", "y"])
    tracks = tracks.with_columns(pl.col("agent_id") // 1000).partition_by(["scene", "agent_id"], as_dict=True)
    for path in files:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
        first = [ln.split(" ", 1)[0] for ln in lines]
        ids = sorted({int(i) for i in first})
        assert ids == sorted(a for s, a in tracks if s == path.stem), path.name
        for agent in rng.sample(ids, 3):
            rows = [(int(f), float(x), float(y)) for ln, i in zip(lines, first) if i == str(agent) for _, f, x, y, _ in [ln.split()]]
            mine = tracks[(path.stem, agent)].sort("time_s").select("time_s", "frame", "x", "y").to_numpy()
            grid = np.array(plain_grid(rows))
            assert mine.shape == grid.shape and (mine[:, 1] == grid[:, 1]).all(), (path.name, agent)
            assert np.abs(mine[:, 2:] - grid[:, 2:]).max() < 1e-6, (path.name, agent)


def test_counts_grid_and_metadata(store: TrackStore) -> None:
    """48 runs (25 1D, 23 2D), 8,972 pedestrians, 347,694 rows; 16 fps resampled linearly at exactly
    0.4 s on the track convention's 80 Hz clock (time_s = frame / 80, rows of an agent 32 ticks apart),
    recorded in each scene's metadata; no track cut, no pixels."""
    scenes = store.scenes("hermes")
    assert len(scenes) == 48 and sum(s.metadata["family"] == "1d" for s in scenes) == 25
    assert (sum(s.agents for s in scenes), sum(s.rows for s in scenes)) == (8972, 347694)
    meta = store.scene("hermes", "uo-300-300-200", "all")
    r = meta.metadata["resampling"]
    assert (r["method"], r["native_step_s"], r["step_s"], r["max_gap_s"], r["rows_in"], r["rows_out"]) == ("linear", 1 / 16, 0.4, 0.8, 118714, meta.rows)
    assert sum(s.metadata["split_tracks"] for s in scenes) == 0 and {(s.native_fps, s.frame_step) for s in scenes} == {(80.0, 32)}
    assert meta.metadata["frame_clock"] == {"hz": 80.0, "source_fps": 16.0, "ticks_per_source_frame": 5, "source_frame": "frame / 5"}
    t = store.tracks("hermes")
    k = t["time_s"].to_numpy() / 0.4
    assert np.abs(k - np.round(k)).max() < 1e-9 and t["px"].null_count() == t.height
    assert np.array_equal(t["time_s"].to_numpy(), t["frame"].to_numpy() / 80.0)
    steps = t.sort(["scene", "agent_id", "time_s"]).select(pl.col("frame").diff().over(["scene", "agent_id"]).drop_nulls())["frame"]
    assert sorted(steps.unique().to_list()) == [32]


def test_split_by_family(store: TrackStore) -> None:
    """hermes-families: fold 1d tests on the 25 uo runs and trains on 19 / validates on 4 of the 23
    2D runs (every fifth); fold 2d the other way round; no run in two phases."""
    spec = get_split("hermes-families")
    for fold, sizes in (("1d", (19, 4, 25)), ("2d", (20, 5, 23))):
        parts = {p: [x.scene for x in spec.parts(store, fold, p)] for p in ("train", "val", "test")}
        assert tuple(len(parts[p]) for p in ("train", "val", "test")) == sizes
        assert all(s.startswith("uo-") == (fold == "1d") for s in parts["test"])
        assert all(s.startswith("uo-") != (fold == "1d") for s in parts["train"] + parts["val"])
        assert len(set(parts["train"]) | set(parts["val"]) | set(parts["test"])) == sum(sizes)


GOOD = "1 43 79.035 774.009 183.02\n1 44 79.0777 764.568 183.02\n2 40 10.5 700.25 170.1\n"
BAD_CASES = {
    "non-numeric": (GOOD.replace("764.568", "76x.568"), 2, "76x.568", "non-numeric"),
    "cut mid-line": (GOOD + "2 41 10.7", 4, "2 41 10.7", "expected 5 columns"),
    "duplicated row": (GOOD + "1 44 79.1 764.0 183.0\n", 4, "frame 44, agent 1", "duplicated"),
    "frames go backwards": (GOOD + "1 42 79.1 764.0 183.0\n", 4, "frame 42, agent 1", "backwards"),
    "fractional frame": (GOOD.replace("2 40 ", "2 40.5 "), 3, "40.5", "integer"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_is_a_typed_error_and_nothing_is_written(case: str, mirror, tmp_path: Path) -> None:
    """Each broken run file stops ingest with an InputFormatError naming the file, line and value; no
    store is written."""
    text, line, value, problem = BAD_CASES[case]
    root = mirror(f"{BASE}/Corridor-2D/bo-360-050-050.txt", replace={f"{BASE}/Corridor-1D/uo-050-180-180.txt": text})
    out = tmp_path / "store"
    with pytest.raises(InputFormatError) as err:
        ingest(root, out, ("hermes",), verify_data="off")
    assert err.value.path.name == "uo-050-180-180.txt" and err.value.line == line, str(err.value)
    assert value in str(err.value.value) and problem in err.value.problem, str(err.value)
    assert not (out / "manifest.json").exists() and not list(out.glob("tracks/*"))
