"""Ingest out of core (docs/out-of-core.md): the store written scene by scene, a big spec file read in
blocks and sorted on disk (trajprep/store.py, trajprep/readers/spec_reader.py, trajprep/readers/spill.py).

The streamed path is forced on small real files (a reader class with ``stream_bytes = 0`` and tiny
blocks and agent ranges, so a file of ~1 MB is dozens of blocks and ranges) and compared byte for
byte with the whole-file path: a generated crowd with gaps (benchmarks/crowds.py), a pixel spec with
a homography, CRLF lines and subsampling, the shipped ETH/UCY spec on the real files, and built-in
readers through the scene-by-scene writer.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from trajprep.errors import InputFormatError
from trajprep.ingest import ingest
from trajprep.readers import READERS, get_reader
from trajprep.readers.spec import load_spec
from trajprep.readers.spec_reader import spec_reader
from trajprep.specs import shipped_spec
from trajprep.store import ROW_GROUP_ROWS, read_manifest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))
from crowds import make_crowd  # noqa: E402


def _streamed(reader: type, spill: Path, block: int = 64 * 1024, rows: int = 4000) -> type:
    """``reader`` with the streamed path forced on every file: blocks of ``block`` bytes, agent ranges
    of ``rows`` rows, its spill directory under ``spill``."""
    spill.mkdir(exist_ok=True)
    return type(f"Streamed_{reader.name}", (reader,), {"stream_bytes": 0, "block_bytes": block, "range_rows": rows, "spill_dir": spill})


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _same_stores(a: Path, b: Path, name: str) -> None:
    for rel in (f"tracks/{name}.parquet", "scenes.parquet"):
        assert _sha(a / rel) == _sha(b / rel), rel
    ma, mb = read_manifest(a), read_manifest(b)
    assert ma["datasets"] == mb["datasets"] and ma["files"] == mb["files"]


@pytest.fixture(scope="module")
def crowd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two crowd files (benchmarks/crowds.py, 20 walkers, 25,000 rows each) with every 97th row
    dropped: tracks with gaps, so every id is cut into pieces."""
    root = tmp_path_factory.mktemp("crowd")
    made = make_crowd(root / "data", 20, 1000, files=2)
    for path in made.files:
        lines = path.read_text().splitlines(keepends=True)
        path.write_text("".join(line for i, line in enumerate(lines) if i == 0 or i % 97 != 5))
    return made.spec


def _crowd_reader(spec: Path) -> type:
    return spec_reader(load_spec(spec))


def test_streamed_crowd_with_gaps_is_the_whole_file_store(crowd: Path, tmp_path: Path) -> None:
    """A crowd with gaps read in ~16 blocks and ~13 agent ranges per file gives the store of the
    whole-file path byte for byte (tracks file, scenes.parquet, manifest records), its scenes'
    metadata counting the cut tracks as that path does; the spill directory is left empty."""
    data = crowd.parent
    whole, streamed = _crowd_reader(crowd), _streamed(_crowd_reader(crowd), tmp_path / "spill")
    ingest(data, tmp_path / "whole", None, readers=(whole,), verify_data="off")
    ingest(data, tmp_path / "streamed", None, readers=(streamed,), verify_data="off")
    _same_stores(tmp_path / "whole", tmp_path / "streamed", "crowd")
    scenes = pl.read_parquet(tmp_path / "streamed" / "scenes.parquet")
    assert scenes.height == 2 and all('"split_tracks"' in m for m in scenes["metadata"])
    assert list((tmp_path / "spill").iterdir()) == []


def test_streamed_pixels_homography_crlf_subsample(tmp_path: Path) -> None:
    """A pixel file (tab-separated, no header, CRLF line ends, a comment line first) at 25 fps with a
    sample every 5 frames from frame 3 (subsampled to every 10th from the scene's first frame) and an
    inline homography: streamed in blocks of 8 kB it gives the whole-file store byte for byte."""
    rng = np.random.default_rng(3)
    agents, frames = np.meshgrid(np.arange(60), np.arange(3, 3 + 5 * 300, 5), indexing="ij")
    keep = rng.random(agents.shape) < 0.9  # gaps
    order = np.lexsort((agents[keep], frames[keep]))  # frame order, as recorded
    f, a = frames[keep][order], agents[keep][order]
    px = rng.uniform(0, 600, size=(f.size, 2))
    (tmp_path / "data").mkdir()
    rows = "".join(f"{fr}\t{ag}\t{x:.3f}\t{y:.3f}\r\n" for fr, ag, (x, y) in zip(f, a, px))
    (tmp_path / "data" / "cam.tsv").write_bytes(("# camera 1\r\n" + rows).encode())
    spec = tmp_path / "cam.toml"
    spec.write_text('name = "cam"\nframe_rate = 25.0\nunits = "px"\n'
                    'homography = { matrix = [[0.02, 0.001, -1.0], [0.0005, 0.025, -2.0], [0.00001, 0.00002, 1.0]], direction = "image_to_world" }\n'
                    '[format]\ndelimiter = "tab"\ncomment = "#"\n[columns]\nframe = 1\nagent = 2\nx = 3\ny = 4\n[[files]]\nglob = "cam.tsv"\n')
    reader = spec_reader(load_spec(spec))
    ingest(tmp_path / "data", tmp_path / "whole", None, readers=(reader,), verify_data="off")
    ingest(tmp_path / "data", tmp_path / "streamed", None, readers=(_streamed(reader, tmp_path / "spill", 8192, 1500),), verify_data="off")
    _same_stores(tmp_path / "whole", tmp_path / "streamed", "cam")
    meta = pl.read_parquet(tmp_path / "streamed" / "scenes.parquet")["metadata"][0]
    assert '"method": "subsample"' in meta and '"split_tracks"' in meta


def test_streamed_shipped_eth_ucy_spec(data_root: Path, tmp_path: Path) -> None:
    """The shipped ETH/UCY spec (whitespace files: the token path block by block; homography files;
    biwi_eth linearly resampled) on the real files, streamed, gives the whole-file store byte for byte."""
    reader = spec_reader(load_spec(shipped_spec("eth-ucy")))
    ingest(data_root, tmp_path / "whole", None, readers=(reader,), verify_data="off")
    ingest(data_root, tmp_path / "streamed", None, readers=(_streamed(reader, tmp_path / "spill", 256 * 1024, 20_000),), verify_data="off")
    _same_stores(tmp_path / "whole", tmp_path / "streamed", reader.name)


def _crowd_copy(crowd: Path, tmp_path: Path) -> Path:
    data = tmp_path / "data"
    shutil.copytree(crowd.parent, data)
    return data


@pytest.mark.parametrize("defect", ["token", "backwards"])
def test_error_in_a_later_block_names_file_and_line(crowd: Path, tmp_path: Path, defect: str) -> None:
    """A bad number, or an agent's frame going backwards, at line 20,001 of a file (the 17th of ~32
    blocks, a middle agent range) is the same typed error, file and line as the whole-file path's; the
    old store is left as it was, no temporary file in it, and the spill directory is removed."""
    data = _crowd_copy(crowd, tmp_path)
    path = data / "crowd-0001.csv"
    lines = path.read_text().splitlines(keepends=True)
    frame, agent, x, y = lines[20000].strip().split(",")
    lines[20000] = f"{frame},{agent},1.5e,{y}\n" if defect == "token" else f"{int(frame) - 3},{agent},{x},{y}\n"
    good = _crowd_reader(crowd)
    ingest(data, tmp_path / "store", None, readers=(good,), verify_data="off")  # the store before
    before = {p.name: _sha(p) for p in (tmp_path / "store").rglob("*") if p.is_file()}
    path.write_text("".join(lines))
    errors = []
    for reader in (good, _streamed(good, tmp_path / "spill")):
        with pytest.raises(InputFormatError) as err:
            ingest(data, tmp_path / "store", None, readers=(reader,), verify_data="off", overwrite=True)
        errors.append(err.value)
    whole, streamed = errors
    assert (streamed.path, streamed.line, streamed.problem) == (whole.path, whole.line, whole.problem) == (path, 20001, whole.problem)
    assert str(streamed) == str(whole)
    assert {p.name: _sha(p) for p in (tmp_path / "store").rglob("*") if p.is_file()} == before
    assert list((tmp_path / "spill").iterdir()) == []


def test_earliest_line_of_several_ranges_is_raised(crowd: Path, tmp_path: Path) -> None:
    """A row copied to two places of a file, in two agent ranges (an agent going back to a frame it
    had): the streamed error names the earlier line, as the whole-file path does."""
    data = _crowd_copy(crowd, tmp_path)
    path = data / "crowd-0000.csv"
    lines = path.read_text().splitlines(keepends=True)
    # agents are ~50 ids apart between the two lines: other ranges of 4000 rows
    lines.insert(22000, lines[21000])
    lines.insert(3000, lines[2000])
    path.write_text("".join(lines))
    errors = []
    for reader in (_crowd_reader(crowd), _streamed(_crowd_reader(crowd), tmp_path / "spill")):
        with pytest.raises(InputFormatError) as err:
            ingest(data, tmp_path / "store", None, readers=(reader,), verify_data="off")
        errors.append(err.value)
    assert errors[1].line == 3001 and "backwards" in errors[1].problem and str(errors[1]) == str(errors[0])
    assert list((tmp_path / "spill").iterdir()) == []


@pytest.mark.parametrize("name", ["pets2009", "ucy"])
def test_builtin_reader_through_the_scene_writer(data_root: Path, tmp_path: Path, name: str) -> None:
    """A built-in reader declared in store order goes through the scene-by-scene writer: pets2009
    (8 scenes in order) gives the bytes of the whole-table write; ucy, whose scenes come out of
    store order, is noticed and read again whole: the same bytes too."""
    base = get_reader(name, READERS)
    ordered = type(f"Ordered_{name}", (base,), {"scenes_in_store_order": True})
    ingest(data_root, tmp_path / "whole", [name], readers=(base,), verify_data="off")
    ingest(data_root, tmp_path / "scenes", [name], readers=(ordered,), verify_data="off")
    _same_stores(tmp_path / "whole", tmp_path / "scenes", name)


def test_row_groups_are_those_of_write_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With row groups of 7,000 rows (1 Mi in use), a crowd of 5 scenes of 12,000 rows written scene
    by scene has row groups of exactly that many rows (then the rest), cut inside and across scenes,
    and the bytes of ``pq.write_table`` of the whole table (each scene one chunk, as ingest's concat)."""
    import pyarrow.parquet as pq

    data = tmp_path / "data"
    make_crowd(data, 20, 1200, files=5)  # 60,000 rows in 5 scenes
    import trajprep.store as store_module

    assert ROW_GROUP_ROWS == 1024 * 1024  # pq.write_table's own
    monkeypatch.setattr(store_module, "ROW_GROUP_ROWS", 7000)  # several row groups, cut inside scenes
    ingest(data, tmp_path / "scenes", None, readers=(_crowd_reader(data / "crowd.toml"),), verify_data="off")
    got = pq.ParquetFile(tmp_path / "scenes" / "tracks" / "crowd.parquet")
    sizes = [got.metadata.row_group(i).num_rows for i in range(got.num_row_groups)]
    assert sizes == [7000] * 8 + [4000]
    table = pl.read_parquet(tmp_path / "scenes" / "tracks" / "crowd.parquet")
    from trajprep.integrity import parquet_properties
    from trajprep.store import DICTIONARY_COLUMNS

    # the same rows as one table with each scene one chunk (the whole path's concat of scene tables)
    parts = [table.filter(pl.col("scene") == s) for s in sorted(set(table["scene"]))]
    pq.write_table(pl.concat(parts).to_arrow(), tmp_path / "whole.parquet", row_group_size=7000, **parquet_properties(DICTIONARY_COLUMNS))
    assert _sha(tmp_path / "whole.parquet") == _sha(tmp_path / "scenes" / "tracks" / "crowd.parquet")


def test_spec_files_out_of_store_order_and_past_the_parse_budget(crowd: Path, tmp_path: Path) -> None:
    """A spec whose files come in the reverse of store order (two files entries, crowd-0001 first) is
    read whole and sorted (``in_store_order`` is False: no scene writer, no second parse); one whose
    files are each below stream_bytes
    but together above it has the later ones parsed when their scene is written, not by inputs():
    both give the bytes of the whole-table path (a reader not declared in store order)."""
    text = crowd.read_text().replace('[[files]]\nglob = "crowd-*.csv"\n', '[[files]]\nglob = "crowd-0001.csv"\n\n[[files]]\nglob = "crowd-0000.csv"\n')
    assert text != crowd.read_text()
    reversed_spec = tmp_path / "reversed.toml"
    reversed_spec.write_text(text)
    data, size = crowd.parent, (crowd.parent / "crowd-0000.csv").stat().st_size
    for spec in (reversed_spec, crowd):
        reader = _crowd_reader(spec)
        table_path = type("TablePath", (reader,), {"in_store_order": lambda self, data_root: False})
        budget = type("Budget", (reader,), {"stream_bytes": size + 1})  # no file streamed; one parsed by inputs()
        ingest(data, tmp_path / f"{spec.stem}-whole", None, readers=(table_path,), verify_data="off")
        assert reader().in_store_order(data) == (spec == crowd)
        for variant in (reader, budget):
            out = tmp_path / f"{spec.stem}-{variant.__name__}"
            ingest(data, out, None, readers=(variant,), verify_data="off")
            _same_stores(tmp_path / f"{spec.stem}-whole", out, "crowd")


def test_big_file_whose_data_starts_late_is_read_whole(tmp_path: Path) -> None:
    """A file to stream whose data starts after 1,000 comment lines (past what the block reader looks
    at) is read by the whole-file path instead: the same store, its lines counted from the top."""
    data = tmp_path / "data"
    made = make_crowd(data, 5, 200, files=1)
    path = made.files[0]
    path.write_text("".join(f"# note {i}\n" for i in range(1001)) + path.read_text())
    spec = made.spec
    spec.write_text(spec.read_text().replace('header = true', 'header = true\ncomment = "#"'))
    reader = _crowd_reader(spec)
    ingest(data, tmp_path / "whole", None, readers=(reader,), verify_data="off")
    ingest(data, tmp_path / "streamed", None, readers=(_streamed(reader, tmp_path / "spill"),), verify_data="off")
    _same_stores(tmp_path / "whole", tmp_path / "streamed", "crowd")
    assert pl.read_parquet(tmp_path / "streamed" / "tracks" / "crowd.parquet")["source_line"].min() == 1003
    assert list((tmp_path / "spill").iterdir()) == []
