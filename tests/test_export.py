"""``trajprep export``: byte-exact against the paper's files, resumable, atomic, compressed, loadable."""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labels import compute_labels
from trajprep.corpus.assemble import ChunkAssembler, file_context, position_table
from trajprep.corpus.export import ExportOptions, Exporter, PhaseSpec, export_corpus, split_phases
from trajprep.corpus.inputs import PhaseInput, SceneInfo, load_phase, store_captions
from trajprep.corpus.numfmt import FractionTable, NumberFormatter
from trajprep.corpus.reference import reference_lines
from trajprep.corpus.variants import VARIANTS, Variant
from trajprep.errors import SplitError
from trajprep.splits import SplitPart
from trajprep.outputs import TMP_PREFIX
from trajprep.store import TrackStore
from trajprep.windows import WindowOptions, build_windows, concat_windows, prompt_sets

# golden/train-mini/README.md: sha256 of the uncompressed files
TRAIN_MINI_SHA256 = {
    "meter-multimodal": "ced2f6dd19a03997ce28182516ada83ca41e0b4184caf6a79fdbb27b5b6218c7",
    "pixel-multimodal": "fc9ebb555d19e3641de644b5dd3bcf85636bbc1bb7d81a8d2afcccad9e50c7e1",
    "meter-nocontext": "8c7ee07fb459cd302954c78126ab8b2d80a18768daadce0b43fd03f9aa6ad51e",
}


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def eth_test_export(tmp_path_factory: pytest.TempPathFactory, eth_ucy_store: Path, cli) -> Path:
    """Fold eth, phase test, all 8 variants, through the command line (2 worker processes)."""
    out = tmp_path_factory.mktemp("corpus") / "eth-test"
    cli("export", "--store", eth_ucy_store, "--out", out, "--split", "leave-one-out", "--folds", "eth", "--phases", "test", "--jobs", "2")
    return out


# --------------------------------------------------------------------------- golden files


@pytest.mark.parametrize("variant", [v.name for v in VARIANTS])
def test_cli_eth_test_is_byte_identical_to_the_paper(eth_test_export: Path, shared_root: Path, variant: str) -> None:
    name = f"eth-test-8-12-{variant}.json"
    assert (eth_test_export / name).read_bytes() == (shared_root / "golden/eth-test" / name).read_bytes()


def test_train_phase_is_byte_identical_to_the_paper(train_mini_store: Path, shared_root: Path, tmp_path: Path) -> None:
    """200x augmentation and the seeded neighbour shuffle: the golden train files, from explicit split parts."""
    store = TrackStore.open(train_mini_store)
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    variants = tuple(Variant.parse(v) for v in TRAIN_MINI_SHA256)
    results = export_corpus(store, tmp_path, [spec], ExportOptions(variants=variants, jobs=2))
    assert {r.name for r in results} == {f"hotel-train-8-12-{v}.json" for v in TRAIN_MINI_SHA256}
    for v, digest in TRAIN_MINI_SHA256.items():
        name = f"hotel-train-8-12-{v}.json"
        data = (tmp_path / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest
        assert data == gzip.decompress((shared_root / "golden/train-mini" / f"{name}.gz").read_bytes())
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    entry = manifest["files"]["hotel-train-8-12-meter-multimodal.json"]
    assert entry["records"] == {"forecast": 9000, "destination": 45, "direction": 45, "group": 45, "collision": 45, "mimicry": 45}
    assert entry["sha256"] == TRAIN_MINI_SHA256["meter-multimodal"] and entry["augmentations"] == 200


# --------------------------------------------------------------------------- fast path = reference


def random_phase(seed: int, *, train: bool, min_peds: int = 1) -> PhaseInput:
    """Random scenes with 1..7 pedestrians per window, coordinates chosen to hit formatting edge cases."""
    rng = np.random.default_rng(seed)
    options = WindowOptions(min_peds=min_peds)
    parts, scenes = [], []
    for s, name in enumerate(["biwi_eth", "biwi_hotel", 'odd "scene"\\name']):
        rows = []
        for agent in range(int(rng.integers(2, 9))):
            first = int(rng.integers(0, 6)) * 10
            steps = int(rng.integers(20, 26))
            start = rng.normal(0, 8, 2)
            walk = np.cumsum(rng.normal(0, 0.4, (steps, 2)), axis=0) + start
            kind = rng.integers(0, 4)
            if kind == 1:    # half-cent values: exact binary ties after a shift or flip
                walk = np.round(walk * 8) / 8
            elif kind == 2:  # just below zero, and far from it
                walk = np.where(rng.random(walk.shape) < 0.5, -rng.random(walk.shape) * 0.006, walk * 12)
            elif kind == 3:  # standing still
                walk = np.repeat(walk[:1], steps, axis=0)
            for k in range(steps):
                rows.append((first + 10 * k, agent, walk[k, 0], walk[k, 1]))
        rows = np.array(rows)
        parts.append(build_windows(rows[:, 0], rows[:, 1], rows[:, 2:], scene=name, options=options))
        h = np.array([[0.03 + 0.01 * s, 0.002, -4.0], [0.001, 0.028, -3.0], [1e-5, 2e-5, 0.5 + 0.1 * s]])
        scenes.append(SceneInfo("synthetic", name, "all", h, (640 + 16 * s, 480)))
    windows = concat_windows(parts)
    window_scene = np.concatenate([np.full(p.num_windows, i) for i, p in enumerate(parts)])
    prompts = prompt_sets(windows, shuffle_seed=0 if train else None)
    return PhaseInput(windows, prompts, window_scene, tuple(scenes), train)


CAPTIONS = ["a view of people walking on the snow covered ground.", 'café “quoted” \\ back\nslash\ttab "x"', ""]


def assembled(phase: PhaseInput, variant: Variant, labels, chunk: int) -> bytes:
    ctx = file_context(phase, variant, CAPTIONS, labels)
    asm = ChunkAssembler()
    return b"".join(
        asm.chunk(ctx, kind, s, min(s + chunk, ctx.num_targets)).tobytes() for kind in ctx.task_names for s in range(0, ctx.num_targets, chunk)
    )


@pytest.mark.parametrize("jit", [True, False], ids=["llvm", "join"])
@pytest.mark.parametrize("seed", [1, 2])
def test_assembled_lines_equal_json_dumps_of_the_records(seed: int, jit: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every variant, val/test phase: the byte assembler writes json.dumps(round_floats(record)) exactly."""
    if not jit:
        monkeypatch.setenv("TRAJPREP_NO_JIT", "1")
    phase = random_phase(seed, train=False)
    assert {1, 5} <= set(phase.prompts.size.tolist())  # lone pedestrians and full prompt sets
    labels = compute_labels(phase.windows, phase.prompts, "lmtraj")
    for variant in VARIANTS:
        expected = "".join(reference_lines(phase, variant, CAPTIONS, labels)).encode()
        assert assembled(phase, variant, labels, chunk=1 + seed * 3) == expected, variant.name


@pytest.mark.parametrize("name", ["meter-multimodal", "pixel-multimodal-nocontext"])
def test_assembled_train_lines_equal_json_dumps_of_the_records(name: str) -> None:
    """Train phase: 200 augmentations (float32 shifts, float64 flips, swaps, reversal) on random data."""
    phase = random_phase(7, train=True, min_peds=2)
    keep = int(phase.windows.offsets[4])  # the first 4 windows keep the reference quick
    w = phase.windows
    small = type(w)(w.scene[:4], w.frame[:4], w.offsets[:5], w.agent_id[:keep], w.traj[:keep], w.non_linear[:keep], w.obs_len)
    phase = PhaseInput(small, prompt_sets(small, shuffle_seed=0), phase.window_scene[:4], phase.scenes, True)
    labels = compute_labels(phase.windows, phase.prompts, "lmtraj")
    variant = Variant.parse(name)
    expected = "".join(reference_lines(phase, variant, CAPTIONS, labels)).encode()
    assert assembled(phase, variant, labels, chunk=3) == expected


FORMATTER = NumberFormatter()  # keeps its fraction tables across examples


@settings(max_examples=250, deadline=None)
@given(st.lists(st.floats(min_value=-1e7, max_value=1e7, allow_nan=False, width=64), min_size=1, max_size=40))
def test_number_formats_equal_python(values: list[float]) -> None:
    x = np.array(values + [np.float32(v).item() for v in values] + [round(v, 3) + 0.005 for v in values])
    fmt = FORMATTER
    assert fmt.fixed2(x).texts() == [format(v, ".2f") for v in x.tolist()]
    assert fmt.json6(x).texts() == [json.dumps(round(v, 6)) for v in x.tolist()]
    ints = np.round(x).astype(np.int64)
    assert fmt.integer(ints).texts() == [str(v) for v in ints.tolist()]


def test_fraction_tables_cover_every_fraction() -> None:
    """The composed fraction tables (two 1000-row tables, not one 10**6-row table) write every fraction as Python would."""
    for places, trim, suffix in ((6, True, b"], "), (2, False, b", "), (5, True, b"")):
        table = FractionTable.build(places, trim, suffix)
        frac = np.arange(10**places)
        out = np.zeros((frac.size, table.width), dtype=np.uint8)
        length = np.zeros(frac.size, dtype=np.int64)
        table.write(frac, out, length)
        expected = [("." + ((str(f).zfill(places).rstrip("0") or "0") if trim else str(f).zfill(places))).encode() + suffix for f in range(10**places)]
        assert [bytes(row[:n]) for row, n in zip(out, length.tolist())] == expected


def test_each_track_row_is_formatted_once_and_a_wrong_row_table_falls_back() -> None:
    """Overlapping windows share their track rows; a track_row that disagrees with the positions is not trusted."""
    phase = random_phase(3, train=False)
    w = phase.windows
    T = w.traj.shape[1]
    positions, first = position_table(w.traj, np.zeros((w.num_peds, 2)), w.track_row)
    assert positions.shape[0] < w.num_peds * T  # shared rows
    assert np.array_equal(positions[first[:, None] + np.arange(T)], w.traj)
    wrong = w.track_row.copy()
    wrong[1] = wrong[0] + 1  # claims the rows of another pedestrian-window, one step on
    assert wrong[1] != w.track_row[1]
    positions, first = position_table(w.traj, np.zeros((w.num_peds, 2)), wrong)
    assert np.array_equal(first, np.arange(w.num_peds) * T)  # every window on its own rows
    # windows that share rows must share a scene (flip centre)
    centres = np.zeros((w.num_peds, 2))
    centres[0] = 1.0
    assert np.any(np.abs(w.track_row[1:] - w.track_row[0]) < T)  # window 0's first pedestrian walks on
    _, first = position_table(w.traj, centres, w.track_row)
    assert np.array_equal(first, np.arange(w.num_peds) * T)
    tampered = type(w)(w.scene, w.frame, w.offsets, w.agent_id, w.traj, w.non_linear, w.obs_len, wrong)
    phase = PhaseInput(tampered, phase.prompts, phase.window_scene, phase.scenes, False)
    labels = compute_labels(phase.windows, phase.prompts, "lmtraj")
    variant = Variant.parse("meter-multimodal")
    assert assembled(phase, variant, labels, chunk=5) == "".join(reference_lines(phase, variant, CAPTIONS, labels)).encode()


def test_in_process_writer_splits_chunks_over_small_buffers(eth_ucy_store: Path, shared_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The in-process writer with buffers smaller than a chunk (and than one record): same bytes as the paper's file."""
    from trajprep.corpus import writer

    monkeypatch.setattr(writer, "INLINE_BUFFER_BYTES", 700)  # a record line is ~1.5 kB: every buffer grows once
    store = TrackStore.open(eth_ucy_store)
    options = ExportOptions(variants=(Variant.parse("meter-multimodal"),), jobs=1)
    Exporter(store, tmp_path, options).export(split_phases(store, "leave-one-out", ["eth"], ["test"]))
    name = "eth-test-8-12-meter-multimodal.json"
    assert sha256(tmp_path / name) == sha256(shared_root / "golden/eth-test" / name)


# --------------------------------------------------------------------------- files: resume, atomic, compress


def test_manifest_and_card(eth_test_export: Path) -> None:
    manifest = json.loads((eth_test_export / "manifest.json").read_text())
    assert manifest["split"] == "leave-one-out" and set(manifest["versions"]) >= {"trajprep", "numpy"}
    assert len(manifest["files"]) == 8
    for name, entry in manifest["files"].items():
        path = eth_test_export / name
        assert entry["sha256"] == sha256(path) and entry["bytes"] == path.stat().st_size
        assert entry["total_records"] == len(path.read_bytes().splitlines()) == sum(entry["records"].values())
        assert entry["records"]["forecast"] == 181
    card = (eth_test_export / "README.md").read_text()
    assert card.startswith("---\n") and "config_name: eth-test-8-12-meter-multimodal" in card


def test_resume_skips_finished_files(eth_ucy_store: Path, cli, tmp_path: Path) -> None:
    args = ["export", "--store", eth_ucy_store, "--out", tmp_path, "--folds", "eth", "--phases", "test", "--variants", "meter-multimodal,meter,pixel"]
    cli(*args)
    stamp = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("eth-*.json")}
    again = cli(*args)
    assert "0 written, 3 skipped" in again.stdout
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("eth-*.json")} == stamp
    (tmp_path / "eth-test-8-12-meter.json").unlink()
    (tmp_path / "eth-test-8-12-pixel.json").write_bytes(b"truncated")  # wrong size: redone
    third = cli(*args)
    assert "2 written, 1 skipped" in third.stdout
    assert (tmp_path / "eth-test-8-12-meter-multimodal.json").stat().st_mtime_ns == stamp["eth-test-8-12-meter-multimodal.json"]
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert all(e["sha256"] == sha256(tmp_path / n) for n, e in manifest["files"].items())
    # a changed option (the label profile) redoes only the files it affects
    fourth = cli(*args, "--profile", "corrected")
    assert "1 written, 2 skipped" in fourth.stdout


def test_other_selections_are_kept_and_pruned_only_on_request(eth_ucy_store: Path, cli, tmp_path: Path) -> None:
    """Issue #31's one rule: an export of other folds, phases or variants into one --out keeps the
    earlier files, their manifest entries and trainer config (a note says how many); --prune removes
    exactly those (each printed), drops their entries and config, and leaves this selection's bytes
    and a file trajprep did not write."""
    base = ["export", "--store", eth_ucy_store, "--out", tmp_path, "--phases", "test"]
    cli(*base, "--folds", "eth", "--variants", "pixel-nocontext")
    eth = (tmp_path / "eth-test-8-12-pixel-nocontext.json").read_bytes()
    (tmp_path / "notes.txt").write_text("mine")  # not trajprep's: never removed, --prune included
    proc = cli(*base, "--folds", "hotel", "--variants", "meter-nocontext")
    assert "note: kept 2 files of other selections" in proc.stderr and "removed" not in proc.stdout
    assert (tmp_path / "eth-test-8-12-pixel-nocontext.json").read_bytes() == eth
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert list(manifest["files"]) == ["eth-test-8-12-pixel-nocontext.json", "hotel-test-8-12-meter-nocontext.json"]
    assert sorted(manifest["trainer_configs"]) == ["lmtraj-config-meter.json", "lmtraj-config-pixel.json"]
    hotel = (tmp_path / "hotel-test-8-12-meter-nocontext.json").read_bytes()
    proc = cli(*base, "--folds", "hotel", "--variants", "meter-nocontext", "--prune")
    assert "0 written, 1 skipped" in proc.stdout and "note: kept" not in proc.stderr
    removed = sorted(line for line in proc.stdout.splitlines() if line.startswith("removed "))
    assert removed == [f"removed {tmp_path / 'eth-test-8-12-pixel-nocontext.json'}", f"removed {tmp_path / 'lmtraj-config-pixel.json'}"]
    assert (tmp_path / "hotel-test-8-12-meter-nocontext.json").read_bytes() == hotel
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".trajprep")) == [
        "README.md", "hotel-test-8-12-meter-nocontext.json", "lmtraj-config-meter.json", "manifest.json", "notes.txt"]
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert list(manifest["files"]) == ["hotel-test-8-12-meter-nocontext.json"] and list(manifest["trainer_configs"]) == ["lmtraj-config-meter.json"]


class _Interrupt(Exception):
    pass


class _StopAfter:
    """A progress receiver that interrupts the export after ``n`` chunks."""

    def __init__(self, n: int) -> None:
        self.n = n

    def add_total(self, records: int) -> None:
        pass

    def update(self, records: int) -> None:
        self.n -= 1
        if self.n < 0:
            raise _Interrupt


@pytest.mark.parametrize("jobs", [1, 2])
def test_interrupted_export_leaves_no_partial_file_and_resumes(train_mini_store: Path, tmp_path: Path, jobs: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Interrupted inside its second file: no partial file, no temporary, the first file in the
    manifest, no shared-memory slot left behind (those this export made: other tests may run beside
    it); the rerun keeps the first file and writes the paper's second."""
    from multiprocessing import shared_memory

    created: list[str] = []

    class Recorded(shared_memory.SharedMemory):
        def __init__(self, name: str | None = None, create: bool = False, size: int = 0) -> None:
            super().__init__(name=name, create=create, size=size)
            if create:
                created.append(self.name)

    monkeypatch.setattr(shared_memory, "SharedMemory", Recorded)
    store = TrackStore.open(train_mini_store)
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    options = ExportOptions(variants=(Variant.parse("meter"), Variant.parse("meter-multimodal")), jobs=jobs)
    with pytest.raises(_Interrupt):
        Exporter(store, tmp_path, options).export([spec], _StopAfter(2))  # inside the second file
    names = sorted(p.name for p in tmp_path.iterdir())
    assert "hotel-train-8-12-meter-multimodal.json" not in names
    assert not [n for n in names if n.startswith(TMP_PREFIX)]
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert list(manifest["files"]) == ["hotel-train-8-12-meter.json"]
    assert bool(created) == (jobs > 1)
    if os.path.isdir("/dev/shm"):
        assert not set(created) & set(os.listdir("/dev/shm"))  # the shared-memory slots are gone
    (tmp_path / f"{TMP_PREFIX}hotel-train-8-12-meter-multimodal.json-1-abcd").write_bytes(b"left by a killed run")
    results = Exporter(store, tmp_path, options).export([spec])
    assert [r.skipped for r in results] == [True, False]
    assert sha256(tmp_path / "hotel-train-8-12-meter-multimodal.json") == TRAIN_MINI_SHA256["meter-multimodal"]
    assert not list(tmp_path.glob(f"{TMP_PREFIX}*"))


@pytest.mark.parametrize("codec", ["zstd", "gzip"])
@pytest.mark.parametrize("content_digest", [False, True], ids=["file-digest", "content-digest"])
def test_compressed_output_decompresses_to_the_same_bytes(eth_ucy_store: Path, eth_test_export: Path, cli, tmp_path: Path, codec: str, content_digest: bool) -> None:
    """A compressed file decompresses to the plain file; the manifest has the sha256 of the bytes
    written, and the content's sha256 only with --content-digest (null without: not computed)."""
    cli("export", "--store", eth_ucy_store, "--out", tmp_path, "--folds", "eth", "--phases", "test", "--variants", "pixel-multimodal", "--compress", codec,
        *(["--content-digest"] if content_digest else []))
    suffix = {"zstd": ".zst", "gzip": ".gz"}[codec]
    packed = tmp_path / f"eth-test-8-12-pixel-multimodal.json{suffix}"
    if codec == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().stream_reader(packed.open("rb")).read()
    else:
        data = gzip.decompress(packed.read_bytes())
    plain = eth_test_export / "eth-test-8-12-pixel-multimodal.json"
    assert data == plain.read_bytes()
    entry = json.loads((tmp_path / "manifest.json").read_text())["files"][packed.name]
    assert entry["content_sha256"] == (sha256(plain) if content_digest else None) and entry["sha256"] == sha256(packed)
    assert entry["content_bytes"] == plain.stat().st_size
    if not content_digest:  # asked for later: the file is rebuilt, to compute it, to the same bytes
        before = packed.read_bytes()
        cli("export", "--store", eth_ucy_store, "--out", tmp_path, "--folds", "eth", "--phases", "test", "--variants", "pixel-multimodal", "--compress", codec,
            "--content-digest")
        entry = json.loads((tmp_path / "manifest.json").read_text())["files"][packed.name]
        assert entry["content_sha256"] == sha256(plain) and packed.read_bytes() == before


def frame_contents(data: bytes, codec: str) -> list[bytes]:
    """The content of each zstd frame / gzip member of ``data``, in order (each decompressed alone)."""
    import zlib

    import zstandard

    out = []
    while data:
        inflate = zstandard.ZstdDecompressor().decompressobj() if codec == "zstd" else zlib.decompressobj(wbits=31)
        out.append(inflate.decompress(data))
        assert inflate.eof, "a truncated frame"
        data = inflate.unused_data
    return out


@pytest.mark.parametrize("codec", ["zstd", "gzip"])
def test_compressed_bytes_do_not_depend_on_jobs(train_mini_store: Path, shared_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, codec: str) -> None:
    """A compressed train file is one independent frame per chunk, whoever compresses it: in-process
    (helper threads; also with buffers smaller than a chunk), in 2 worker processes (also with chunks
    and frames larger than their shared-memory slots, through the pipe) — the same bytes every time,
    several frames, each decompressing alone, together the paper's file (content sha256 as before)."""
    from trajprep.corpus import writer

    store = TrackStore.open(train_mini_store)
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    options = ExportOptions(variants=(Variant.parse("meter-multimodal"),), compress=codec, trainer_config=False)
    name = f"hotel-train-8-12-meter-multimodal.json{writer.COMPRESSORS[codec]}"
    monkeypatch.setattr(writer, "CHUNK_BYTES", 1 << 20)  # ~15 frames
    runs = {}
    for label, jobs, patch in [("inline", 1, {}), ("inline-small-buffers", 1, {"INLINE_BUFFER_BYTES": 64 << 10}),
                               ("pool", 2, {}), ("pool-small-slots", 2, {"SLOT_BYTES": 256 << 10, "FRAME_BYTES": 16 << 10})]:
        with monkeypatch.context() as m:
            for attr, value in patch.items():
                m.setattr(writer, attr, value)
            # the pool's run with the content digest, the others without: the bytes do not depend on it either
            export_corpus(store, tmp_path / label, [spec], replace(options, jobs=jobs, content_digest=label == "pool"))
        runs[label] = (tmp_path / label / name).read_bytes()
    assert len(set(runs.values())) == 1, {k: hashlib.sha256(v).hexdigest() for k, v in runs.items()}
    frames = frame_contents(runs["pool"], codec)
    golden = gzip.decompress((shared_root / "golden/train-mini" / "hotel-train-8-12-meter-multimodal.json.gz").read_bytes())
    assert len(frames) > 5 and b"".join(frames) == golden and all(f.endswith(b"\n") for f in frames)
    entry = json.loads((tmp_path / "pool" / "manifest.json").read_text())["files"][name]
    assert entry["content_sha256"] == TRAIN_MINI_SHA256["meter-multimodal"] and entry["sha256"] == hashlib.sha256(runs["pool"]).hexdigest()
    inline = json.loads((tmp_path / "inline" / "manifest.json").read_text())["files"][name]
    assert inline["content_sha256"] is None and inline["sha256"] == entry["sha256"] and inline["content_bytes"] == len(golden)


@pytest.mark.parametrize("direct", [True, False], ids=["direct", "buffered"])
def test_direct_writes_of_worker_processes_give_the_papers_file(train_mini_store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, direct: bool) -> None:
    """Plain files from 2 worker processes are written with O_DIRECT in whole blocks, the end of each
    chunk carried into the next one's first block: chunks far smaller than a block, chunks longer
    than their slot (the pipe), and the usual size all give the paper's file; so do the buffered
    writes of a filesystem without O_DIRECT (none here — ext4 and, since Linux 6.6, tmpfs take it —
    so the probe is told no)."""
    from trajprep.corpus import writer

    probe = tmp_path / "probe"
    probe.write_bytes(b"")
    assert writer.takes_direct_writes(probe) == hasattr(os, "O_DIRECT")
    if not direct:
        monkeypatch.setattr(writer, "takes_direct_writes", lambda path: False)
    store = TrackStore.open(train_mini_store)
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    options = ExportOptions(variants=(Variant.parse("meter-multimodal"),), jobs=2, trainer_config=False)
    cases = [{}, {"CHUNK_BYTES": 1500}, {"CHUNK_BYTES": 1 << 20, "SLOT_BYTES": 200_000}] if direct else [{"CHUNK_BYTES": 1 << 20}]
    for i, patch in enumerate(cases):
        out = tmp_path / f"out{i}"
        try:
            with monkeypatch.context() as m:
                for attr, value in patch.items():
                    m.setattr(writer, attr, value)
                export_corpus(store, out, [spec], options)
            assert sha256(out / "hotel-train-8-12-meter-multimodal.json") == TRAIN_MINI_SHA256["meter-multimodal"], patch
        finally:
            shutil.rmtree(out, ignore_errors=True)


def test_parent_keeps_several_direct_writes_in_flight(train_mini_store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With a slow disk (every direct write made to take 50 ms) and chunks built faster than they
    are written, the parent goes on hashing the built chunks and hands each to a writer thread:
    nearly every write starts while others are in flight, up to DIRECT_WRITERS at once (it used to
    wait for every write before taking the next chunk: the disk was idle while the parent hashed,
    ~0.5 GB/s where it takes ~0.7), and the file is still the paper's bytes."""
    import threading
    import time

    from trajprep.corpus import writer

    probe = tmp_path / "probe"
    probe.write_bytes(b"")
    if not writer.takes_direct_writes(probe):
        pytest.skip("this filesystem takes no O_DIRECT writes")
    lock, state = threading.Lock(), {"now": 0, "most": 0, "writes": 0, "overlapping": 0}
    real = writer._write_direct

    def slow_write(*args: object) -> None:
        with lock:
            state["now"] += 1
            state["most"] = max(state["most"], state["now"])
            state["writes"] += 1
            state["overlapping"] += state["now"] > 1
        try:
            time.sleep(0.05)
            real(*args)
        finally:
            with lock:
                state["now"] -= 1

    monkeypatch.setattr(writer, "_write_direct", slow_write)
    monkeypatch.setattr(writer, "CHUNK_BYTES", 1 << 20)  # ~20 chunks
    store = TrackStore.open(train_mini_store)
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    export_corpus(store, tmp_path / "out", [spec], ExportOptions(variants=(Variant.parse("meter-multimodal"),), jobs=2, trainer_config=False))
    assert sha256(tmp_path / "out" / "hotel-train-8-12-meter-multimodal.json") == TRAIN_MINI_SHA256["meter-multimodal"]
    # (before: one write at a time but for the last few, once no chunk was left to build)
    assert state["writes"] >= 20 and state["most"] == writer.DIRECT_WRITERS, state
    assert state["overlapping"] >= 0.8 * state["writes"], state


def test_load_dataset_reads_an_exported_file(eth_test_export: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    datasets = pytest.importorskip("datasets")
    path = eth_test_export / "eth-test-8-12-meter-multimodal.json"
    ds = datasets.load_dataset("json", data_files=str(path), split="train", cache_dir=str(tmp_path))
    lines = path.read_text().splitlines()
    assert ds.num_rows == len(lines) == 1086
    assert ds.column_names == list(json.loads(lines[0]))
    assert ds[0] == json.loads(lines[0]) and ds[1085] == json.loads(lines[-1])


# --------------------------------------------------------------------------- profiles, splits, errors


def test_corrected_profile_changes_only_labels(eth_ucy_store: Path, eth_test_export: Path, cli, tmp_path: Path) -> None:
    cli("export", "--store", eth_ucy_store, "--out", tmp_path, "--folds", "eth", "--phases", "test", "--variants", "meter-multimodal", "--profile", "corrected")
    name = "eth-test-8-12-meter-multimodal.json"
    new = [json.loads(x) for x in (tmp_path / name).read_text().splitlines()]
    old = [json.loads(x) for x in (eth_test_export / name).read_text().splitlines()]
    assert len(new) == len(old)
    changed = {r["type"] for r, o in zip(new, old) if r != o}
    assert changed and changed <= {"direction", "group", "collision", "mimicry"}
    for r, o in zip(new, old):
        assert {k: v for k, v in r.items() if k != "forecast"} == {k: v for k, v in o.items() if k != "forecast"}
    store = TrackStore.open(eth_ucy_store)
    spec = split_phases(store, "leave-one-out", ["eth"], ["test"])[0]
    phase = load_phase(store, spec.parts, train=False)
    lab = compute_labels(phase.windows, phase.prompts, "corrected")
    expected = "".join(reference_lines(phase, Variant.parse("meter-multimodal"), store_captions(store, phase.scenes), lab))
    assert (tmp_path / name).read_text() == expected


def test_trajnet_split_exports_every_test_trajectory(tmp_path: Path, data_root: Path, cli) -> None:
    """sdd-trajnet: metres through the TrajNet ratio, quarter pixels; lone pedestrians kept (min_peds 1)."""
    if not (data_root / "sdd/trajnet-ynet-pixel").is_dir():
        pytest.skip("no TrajNet SDD split in the data root")
    cli("ingest", "--data", data_root, "--out", tmp_path / "store", "sdd-trajnet")
    cli("export", "--store", tmp_path / "store", "--out", tmp_path / "out", "--split", "trajnet", "--phases", "test", "--variants", "meter-nocontext,pixel-nocontext")
    store = TrackStore.open(tmp_path / "store")
    spec = split_phases(store, "trajnet", None, ["test"])[0]
    phase = load_phase(store, spec.parts, train=False, options=WindowOptions(min_peds=1))
    assert phase.num_targets == 2829  # the benchmark's test trajectories
    for v in ("meter-nocontext", "pixel-nocontext"):
        got = (tmp_path / "out" / f"sdd-test-8-12-{v}.json").read_text()
        assert got == "".join(reference_lines(phase, Variant.parse(v), None, None))


def test_cli_errors_are_one_line(eth_ucy_store: Path, cli, tmp_path: Path) -> None:
    bad_variant = cli("export", "--store", eth_ucy_store, "--out", tmp_path, "--variants", "meter-fancy", check=False)
    assert bad_variant.returncode == 2 and "unknown corpus variant 'meter-fancy'" in bad_variant.stderr
    bad_fold = cli("export", "--store", eth_ucy_store, "--out", tmp_path, "--folds", "mars", check=False)
    assert bad_fold.returncode == 2 and "no fold 'mars'" in bad_fold.stderr
    missing = cli("export", "--store", eth_ucy_store, "--out", tmp_path, "--split", "gcs-time", check=False)
    assert missing.returncode == 2 and "error:" in missing.stderr and "Traceback" not in missing.stderr
    with pytest.raises(SplitError):
        split_phases(TrackStore.open(eth_ucy_store), "trajnet")


def test_piece_ids_out_of_range_are_refused_before_the_native_loop() -> None:
    """The compiled loop indexes the pools without bounds checks: an id past the pools (or below 0)
    is a ValueError from the range check, on both paths, never a read outside memory."""
    from trajprep.corpus.kernel import PieceKernel, PiecePool, Pieces

    first = PiecePool()
    first.add_bytes([b"", b"ab"])
    second = PiecePool(first.count)
    second.add(b"c")
    block = np.zeros(2, dtype=np.int32)
    ok = Pieces(first.freeze(), second.freeze(), np.array([[1, 2]], dtype=np.int32), np.zeros((2, 1), dtype=np.int32), block, 0)
    kernel = PieceKernel()
    assert kernel.to_array(ok).tobytes() == b"abcabc"
    for pattern, offset in (([[1, 3]], [[0], [0]]), ([[1, 2]], [[0], [5]]), ([[-2, 2]], [[0], [0]])):
        bad = Pieces(first.freeze(), second.freeze(), np.array(pattern, dtype=np.int32), np.array(offset, dtype=np.int32), block, 0)
        with pytest.raises(ValueError, match="outside the pools"):
            kernel.to_array(bad)
