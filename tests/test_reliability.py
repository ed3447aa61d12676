"""Trust: outputs trajprep did not write survive, writes are durable and resumable by content, the
disk filling up or going read-only is a one-line error, a second writer is refused, signals clean up.

Every test runs the real CLI in a subprocess on real data (the ETH/UCY benchmark), except the two
that check the order of fsync and rename calls inside one process. Filesystem faults use a real
tmpfs the test mounts (skipped only where mounting is impossible).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from trajprep.outputs import LEDGER, LOCK, TMP_PREFIX

SENTINEL = "a file trajprep did not write\n"


def _content(path: Path) -> bytes:
    if path.name == "tokenizer_report.json":  # measured seconds are the one thing a re-run changes
        rows = json.loads(path.read_text())
        for row in rows if isinstance(rows, list) else [rows]:
            row["training"].pop("count_seconds")
            row["training"].pop("train_seconds")
        return json.dumps(rows).encode()
    return path.read_bytes()


def tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative path -> digest), the lock file excluded, the
    tokenizer reports without their timings."""
    return {
        str(p.relative_to(root)): hashlib.sha256(_content(p)).hexdigest()
        for p in sorted(root.rglob("*")) if p.is_file() and p.name != LOCK
    }


def temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob(f"{TMP_PREFIX}*")] if root.exists() else []


def popen(*args: object) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "trajprep", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def kill_when(proc: subprocess.Popen, ready: Callable[[], bool], sig: int = signal.SIGKILL, timeout: float = 60.0) -> bool:
    """Send ``sig`` as soon as ``ready()`` holds; False when the process ended first."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        if ready():
            proc.send_signal(sig)
            proc.communicate()
            return True
        time.sleep(0.001)
    proc.kill()
    raise AssertionError("the process neither finished nor reached the kill point")


@pytest.fixture(scope="module")
def small_train_store(tmp_path_factory: pytest.TempPathFactory, data_root: Path, cli) -> Path:
    """The ETH/UCY benchmark with every *_train.txt cut to its first 3 % of lines (so a 200x train
    export takes about a second): the real files otherwise, linked."""
    root = tmp_path_factory.mktemp("small-train")
    data = root / "data" / "eth-ucy"
    data.mkdir(parents=True)
    for folder in ("all_data", "val", "homography", "image"):
        (data / folder).symlink_to(data_root / "eth-ucy" / folder)
    (data / "train").mkdir()
    for path in sorted((data_root / "eth-ucy" / "train").glob("*_train.txt")):
        lines = path.read_text().splitlines(keepends=True)
        (data / "train" / path.name).write_text("".join(lines[: max(200, len(lines) * 3 // 100)]))
    cli("ingest", "--data", root / "data", "--out", root / "store", "eth-ucy")
    return root / "store"


# ------------------------------------------------------------------------------------ ownership


def test_foreign_directories_are_refused_by_every_command(eth_ucy_store: Path, tmp_path: Path, data_root: Path, shared_root: Path, cli) -> None:
    """ingest, export and tokenizer train refuse a non-empty directory that is not trajprep's
    (exit 2, one line naming it) and leave every file in it as it was."""
    foreign = tmp_path / "thesis"
    (foreign / "sub").mkdir(parents=True)
    (foreign / "sub" / "thesis.tex").write_text(SENTINEL)
    (foreign / "README.md").write_text(SENTINEL)
    before = tree(foreign)
    corpus = tmp_path / "corpus"
    cli("export", "--store", eth_ucy_store, "--out", corpus, "--folds", "eth", "--phases", "test", "--variants", "meter-multimodal")
    (corpus / "eth-train-8-12-meter-multimodal.json").symlink_to(corpus / "eth-test-8-12-meter-multimodal.json")
    runs = [
        ("ingest", "--data", data_root, "--out", foreign, "eth-ucy"),
        ("ingest", "--data", data_root, "--out", foreign, "--overwrite", "eth-ucy"),
        ("export", "--store", eth_ucy_store, "--out", foreign, "--folds", "eth", "--phases", "test"),
        ("tokenizer", "train", "--corpus", corpus, "--fold", "eth", "--out", foreign, "--quiet"),
    ]
    for args in runs:
        proc = cli(*args, check=False)
        assert proc.returncode == 2, (args, proc.stderr)
        assert "not written by trajprep" in proc.stderr and str(foreign) in proc.stderr and proc.stderr.count("\n") == 1
        assert tree(foreign) == before and not (foreign / LOCK).exists()


def test_outputs_that_are_the_data_or_the_store_are_refused(eth_ucy_store: Path, tmp_path: Path, data_root: Path, cli) -> None:
    """An output that is the data root, inside it, the store itself, a symlink to them, or another
    kind of trajprep directory is refused before anything is written."""
    link = tmp_path / "link-to-data"
    link.symlink_to(data_root)
    store_link = tmp_path / "link-to-store"
    store_link.symlink_to(eth_ucy_store)
    cases = [
        (("ingest", "--data", data_root, "--out", data_root, "eth-ucy"), "is the data root"),
        (("ingest", "--data", data_root, "--out", data_root / "eth-ucy" / "new", "eth-ucy"), "inside the data root"),
        (("ingest", "--data", data_root, "--out", link / "x", "eth-ucy"), "through the symlink"),
        (("export", "--store", eth_ucy_store, "--out", eth_ucy_store, "--folds", "eth", "--phases", "test"), "is the store"),
        (("export", "--store", eth_ucy_store, "--out", store_link, "--folds", "eth", "--phases", "test"), "is the store"),
        (("export", "--store", eth_ucy_store, "--out", data_root / "corpus", "--folds", "eth", "--phases", "test"), "inside the data root"),
    ]
    before = tree(eth_ucy_store)
    for args, message in cases:
        proc = cli(*args, check=False)
        assert proc.returncode == 2 and message in proc.stderr, (args, proc.stderr)
    assert tree(eth_ucy_store) == before
    assert not (data_root / "eth-ucy" / "new").exists() and not (data_root / "corpus").exists()
    corpus = tmp_path / "corpus"
    cli("export", "--store", eth_ucy_store, "--out", corpus, "--folds", "eth", "--phases", "test", "--variants", "meter")
    proc = cli("ingest", "--data", data_root, "--out", corpus, "eth-ucy", check=False)
    assert proc.returncode == 2 and "a trajprep corpus directory, not a store" in proc.stderr


def test_sentinels_beside_and_inside_outputs_survive_every_command(tmp_path: Path, data_root: Path, cli) -> None:
    """ingest (again, and with --overwrite), caption, label, export (again) and tokenizer train (again)
    never delete or overwrite a file they did not write, beside or inside their outputs; a foreign
    file at a name trajprep is about to write is refused, naming that file."""
    root = tmp_path / "work"
    root.mkdir()
    (root / "beside.txt").write_text(SENTINEL)
    store, corpus, tok = root / "store", root / "datasets" / "preprocessed", root / "tokenizer"
    cli("ingest", "--data", data_root, "--out", store, "eth-ucy")
    (store / "mine.txt").write_text(SENTINEL)
    (store / "tracks" / "notes.md").write_text(SENTINEL)
    cli("ingest", "--data", data_root, "--out", store, "eth-ucy")
    cli("ingest", "--data", data_root, "--out", store, "--overwrite", "eth-ucy")
    cli("caption", "--store", store, "--datasets", "eth-ucy")
    cli("label", "--store", store, "--split", "leave-one-out", "--folds", "eth", "--phases", "test")
    (store / "labels" / "keep.txt").write_text(SENTINEL)
    cli("label", "--store", store, "--split", "leave-one-out", "--folds", "eth", "--phases", "test")
    cli("ingest", "--data", data_root, "--out", store, "--overwrite", "eth-ucy")  # drops its stale labels
    assert (store / "labels" / "keep.txt").read_text() == SENTINEL
    assert not list((store / "labels").rglob("*.parquet"))
    cli("export", "--store", store, "--out", corpus, "--folds", "eth", "--phases", "test", "--variants", "meter")
    (corpus / "mine.json").write_text(SENTINEL)
    (corpus / "eth-test-8-12-meter-nocontext.json").write_text(SENTINEL)  # a name export will want
    proc = cli("export", "--store", store, "--out", corpus, "--folds", "eth", "--phases", "test", "--variants", "meter,meter-nocontext", check=False)
    assert proc.returncode == 2 and "eth-test-8-12-meter-nocontext.json: exists and was not written by trajprep" in proc.stderr
    assert (corpus / "eth-test-8-12-meter-nocontext.json").read_text() == SENTINEL
    (corpus / "eth-test-8-12-meter-nocontext.json").unlink()
    cli("export", "--store", store, "--out", corpus, "--folds", "eth", "--phases", "test", "--variants", "meter,meter-nocontext")
    (corpus / "eth-train-8-12-meter-multimodal.json").write_bytes((data_root.parent / "golden/eth-test/eth-test-8-12-meter-multimodal.json").read_bytes())
    cli("tokenizer", "train", "--corpus", corpus, "--fold", "eth", "--model", "char", "--out", tok, "--quiet")
    (tok / "notes.txt").write_text(SENTINEL)
    cli("tokenizer", "train", "--corpus", corpus, "--fold", "eth", "--model", "bpe", "--out", tok, "--quiet")
    for path in (root / "beside.txt", store / "mine.txt", store / "tracks" / "notes.md", corpus / "mine.json", tok / "notes.txt"):
        assert path.read_text() == SENTINEL, path
    assert (corpus / "eth-train-8-12-meter-multimodal.json").is_file()  # the user's copy, not in the ledger
    ledger = json.loads((corpus / LEDGER).read_text())
    assert "eth-train-8-12-meter-multimodal.json" not in ledger["files"] and "mine.json" not in ledger["files"]


# ------------------------------------------------------------------------------------ durability


def test_every_file_is_fsynced_before_its_rename_and_the_directory_after(eth_ucy_store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Export in-process with os.fsync/os.replace recorded: each corpus file, the manifest and the
    card are fsynced (their inode) before the rename, and their directory is fsynced after it; the
    manifest is renamed last."""
    from trajprep.corpus.export import ExportOptions, Exporter, split_phases
    from trajprep.corpus.variants import Variant
    from trajprep.store import TrackStore

    events: list[tuple[str, object]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        events.append(("fsync", os.fstat(fd).st_ino))
        real_fsync(fd)

    def replace(src, dst) -> None:
        events.append(("replace", (os.stat(src).st_ino, Path(dst).name)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    store = TrackStore.open(eth_ucy_store)
    out = tmp_path / "corpus"
    options = ExportOptions(variants=(Variant.parse("meter"), Variant.parse("meter-multimodal")), trainer_config=False)
    Exporter(store, out, options).export(split_phases(store, "leave-one-out", ["eth"], ["test"]))
    renames = [(i, v) for i, (k, v) in enumerate(events) if k == "replace"]
    dir_inode = os.stat(out).st_ino
    for index, (inode, name) in renames:
        assert ("fsync", inode) in events[:index], name
        assert ("fsync", dir_inode) in events[index + 1 :], name
    named = [name for _, (_, name) in renames if not name.startswith(".")]
    assert named[-1] == "manifest.json" and {"eth-test-8-12-meter.json", "eth-test-8-12-meter-multimodal.json", "README.md"} <= set(named)


def test_a_finished_file_corrupted_in_place_is_rebuilt(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """Resume checks finished files by content: a byte flipped in place (same size) is found by
    its sha256 against the manifest, the file is rebuilt to the same bytes as before, and said so."""
    out = tmp_path / "corpus"
    args = ("export", "--store", eth_ucy_store, "--out", out, "--folds", "eth", "--phases", "val,test", "--variants", "meter,meter-multimodal")
    cli(*args)
    good = tree(out)
    victim = out / "eth-val-8-12-meter-multimodal.json"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0x01
    victim.write_bytes(bytes(data))
    proc = cli(*args)
    assert "eth-val-8-12-meter-multimodal.json: bytes differ from manifest.json (sha256), rebuilt" in proc.stderr
    assert "eth-test-8-12-meter.json: 181 records, 0.2 MB (unchanged, skipped)" in proc.stdout
    assert tree(out) == good
    proc = cli(*args)  # and now everything is skipped, nothing noted
    assert "rebuilt" not in proc.stderr and "4 skipped" in proc.stdout


# ------------------------------------------------------------------------------------ crashes


def _has_temporary(out: Path) -> bool:
    return bool(temporaries(out))


def test_sigkill_during_ingest_then_rerun(tmp_path: Path, data_root: Path, cli) -> None:
    """ingest of every dataset killed while writing its files (and again right at the start): the
    re-run gives the reference store byte for byte and leaves no temporary file."""
    reference = tmp_path / "reference"
    cli("ingest", "--data", data_root, "--out", reference)
    out = tmp_path / "store"
    landed = 0
    for ready in (lambda: (out / LEDGER).exists(), lambda: bool(temporaries(out))):
        landed += kill_when(popen("ingest", "--data", data_root, "--out", out), ready)
        cli("ingest", "--data", data_root, "--out", out)
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["data_root"] == json.loads((reference / "manifest.json").read_text())["data_root"]
        assert tree(out) == tree(reference) and not temporaries(out)
    assert landed >= 1


def test_sigkill_during_export_train_and_test_then_rerun(small_train_store: Path, tmp_path: Path, cli) -> None:
    """export of a 200x train phase (two worker processes) and of val/test, killed mid-file and
    between files: each re-run finishes with the reference bytes and no temporary file."""
    base = ("export", "--store", small_train_store, "--folds", "eth", "--variants", "meter,meter-multimodal", "--no-progress")
    for phases, jobs in (("train", "2"), ("val,test", "1")):
        args = (*base, "--phases", phases, "--jobs", jobs)
        reference = tmp_path / f"reference-{jobs}"
        cli(*args, "--out", reference)
        out = tmp_path / f"corpus-{jobs}"
        first = next(iter(sorted(p.name for p in reference.glob("eth-*.json"))))
        points = [_has_temporary, lambda o, f=first: (o / "manifest.json").exists() and bool(temporaries(o))]
        landed = 0
        for ready in points:
            landed += kill_when(popen(*args, "--out", out), lambda: ready(out))
            cli(*args, "--out", out)
            assert tree(out) == tree(reference), phases
            assert not temporaries(out)
        assert landed >= 1, phases


def test_sigkill_during_tokenizer_training_then_rerun(tmp_path: Path, shared_root: Path, cli) -> None:
    """tokenizer train (all four models) killed while writing: the re-run equals a clean run."""
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    (corpus / "eth-train-8-12-meter-multimodal.json").symlink_to(shared_root / "golden/eth-test/eth-test-8-12-meter-multimodal.json")
    args = ("tokenizer", "train", "--corpus", corpus, "--fold", "eth", "--model", "all", "--quiet")
    cli(*args, "--out", tmp_path / "reference")
    out = tmp_path / "tok"
    landed = 0
    for ready in (lambda: (out / LEDGER).exists(), lambda: (out / "bpe" / "tokenizer.json").exists()):
        landed += kill_when(popen(*args, "--out", out), ready)
        cli(*args, "--out", out)
        assert tree(out) == tree(tmp_path / "reference") and not temporaries(out)
    assert landed >= 1


# ------------------------------------------------------------------------------------ signals, locks


@pytest.mark.parametrize("jobs", ["1", "2"])
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_and_terminate_remove_temporaries(small_train_store: Path, tmp_path: Path, sig: int, code: int, jobs: str) -> None:
    """Ctrl-C (SIGINT) and SIGTERM during a train export: exit 130 / 143, no temporary file left, no
    traceback — with worker processes too (stopped by the parent, they die quietly: they do not
    keep the parent's SIGTERM handler, which raises)."""
    out = tmp_path / "corpus"
    proc = popen("export", "--store", small_train_store, "--out", out, "--folds", "eth", "--phases", "train", "--variants", "meter", "--jobs", jobs)
    end = time.monotonic() + 60
    while not [p for p in temporaries(out) if "eth-train" in p.name] and proc.poll() is None and time.monotonic() < end:
        time.sleep(0.001)
    assert proc.poll() is None, "the export finished before it could be interrupted"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert not temporaries(out) and "Traceback" not in err


def test_a_second_writer_is_refused_while_the_first_runs(small_train_store: Path, tmp_path: Path, cli) -> None:
    """Real processes at once: while a first export is paused mid-file (SIGSTOP: it keeps its locks),
    a second export into the same --out and an ingest into the store it reads are refused (exit 2;
    the writer's pid named); the first one then finishes normally, and a later export proceeds."""
    store = tmp_path / "store"
    cli("ingest", "--data", small_train_store.parent / "data", "--out", store, "eth-ucy")
    out = tmp_path / "corpus"
    first = popen("export", "--store", store, "--out", out, "--folds", "eth", "--phases", "train", "--jobs", "1",
                  "--variants", "meter,meter-multimodal")
    end = time.monotonic() + 60
    while not temporaries(out) and first.poll() is None and time.monotonic() < end:
        time.sleep(0.001)
    assert first.poll() is None, "the first export ended before it could be paused"
    first.send_signal(signal.SIGSTOP)  # paused mid-file, still holding its locks: no race with the others
    try:
        second = popen("export", "--store", store, "--out", out, "--folds", "eth", "--phases", "test")
        ingest = popen("ingest", "--data", small_train_store.parent / "data", "--out", store, "--overwrite", "eth-ucy")
        second_err, ingest_err = second.communicate(timeout=120)[1], ingest.communicate(timeout=120)[1]
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert second.returncode == 2 and f"another trajprep process is writing it (pid {first.pid}: trajprep export)" in second_err, second_err
    assert ingest.returncode == 2 and "another trajprep process is reading it" in ingest_err, ingest_err
    cli("export", "--store", store, "--out", out, "--folds", "eth", "--phases", "test", "--variants", "meter")


# ------------------------------------------------------------------------------------ disk faults


@pytest.fixture
def small_fs(tmp_path: Path):
    """A real 24 MiB tmpfs mounted for the test (skipped where mounting is not allowed)."""
    mount = tmp_path / "fs"
    mount.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mount)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_export_refuses_when_the_disk_lacks_the_space(eth_ucy_store: Path, small_fs: Path, cli) -> None:
    """Before writing, export estimates each file's bytes and refuses (exit 2) when the filesystem
    cannot hold them, saying how much is needed and that zstd needs ~18x less; --dry-run prints the
    plan and writes nothing; with --compress zstd the same export fits."""
    out = small_fs / "corpus"
    args = ("export", "--store", eth_ucy_store, "--out", out, "--folds", "eth", "--phases", "val", "--variants", "meter-multimodal")
    proc = cli(*args, "--dry-run")
    estimate = re.search(r"eth-val-8-12-meter-multimodal.json: 32,094 records \(~([0-9.]+) MB", proc.stdout)
    assert estimate and abs(float(estimate.group(1)) - 50.5) < 0.1 * 50.5, proc.stdout  # the real file: 50.5 MB
    assert "nothing written" in proc.stdout and not out.exists()
    proc = cli(*args, check=False)
    assert proc.returncode == 2 and "need ~0.05 GB" in proc.stderr and "--compress zstd needs ~18x less" in proc.stderr
    assert not list(out.glob("eth-*"))
    cli(*args, "--compress", "zstd")
    assert (out / "eth-val-8-12-meter-multimodal.json.zst").is_file()


def test_train_export_with_workers_refuses_before_writing(small_train_store: Path, small_fs: Path, cli) -> None:
    """A train file built by 2 worker processes: they start building its first chunks (in memory)
    while the parent estimates the sizes; the refusal still comes before a byte is written, with the
    same one line, and the rerun with zstd writes the reference file (the same bytes as on a roomy disk)."""
    out = small_fs / "corpus"
    args = ("export", "--store", small_train_store, "--folds", "eth", "--phases", "train", "--variants", "meter", "--jobs", "2", "--no-progress")
    proc = cli(*args, "--out", out, check=False)
    assert proc.returncode == 2 and "--compress zstd needs ~18x less" in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == [line for line in proc.stderr.strip().splitlines() if line.startswith("error: ")]
    assert not list(out.glob("eth-*")) and not temporaries(out)
    cli(*args, "--out", out, "--compress", "zstd")
    reference = small_fs.parent / "roomy"
    cli(*args, "--out", reference, "--compress", "zstd", "--no-space-check")
    name = "eth-train-8-12-meter.json.zst"
    assert (out / name).read_bytes() == (reference / name).read_bytes()


def test_failed_first_ingest_leaves_no_directory(data_root: Path, small_fs: Path, cli) -> None:
    """The disk fills while a new store's first files are written (the tmpfs filled by the test's own
    file but for 64 KiB): exit 2 with one line, and no store directory is left behind, not even the
    empty ``tracks/`` that the tracks file was being written into."""
    filler = small_fs / "filler"
    with filler.open("wb") as f:
        f.write(b"\0" * (os.statvfs(small_fs).f_bavail * os.statvfs(small_fs).f_frsize - (64 << 10)))
    store = small_fs / "store"
    proc = cli("ingest", "--data", data_root, "--out", store, "eth-ucy", check=False)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.strip().splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "no space left on the device" in errors[0], proc.stderr
    assert not store.exists(), sorted(str(p.relative_to(small_fs)) for p in store.rglob("*"))


def test_disk_full_in_a_train_file_of_worker_processes_is_one_line(small_train_store: Path, small_fs: Path, cli) -> None:
    """The plain train file of 2 workers, written direct by the parent's threads: on a 24 MiB tmpfs
    the disk fills in the middle of the file (space check off), exit 2 with one line naming it, no
    temporary file left, no file in its place."""
    out = small_fs / "corpus"
    proc = cli("export", "--store", small_train_store, "--out", out, "--folds", "eth", "--phases", "train", "--variants", "meter",
               "--jobs", "2", "--no-progress", "--no-space-check", check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: {out / 'eth-train-8-12-meter.json'}: cannot write: no space left on the device"]
    assert not temporaries(out) and not (out / "eth-train-8-12-meter.json").exists()


def test_disk_full_while_writing_is_one_line_and_keeps_earlier_files(eth_ucy_store: Path, small_fs: Path, cli) -> None:
    """ENOSPC in the middle of a file (space check off): exit 2 with one line naming the file, its
    temporary file removed, the file finished before it intact and in the manifest."""
    out = small_fs / "corpus"
    proc = cli("export", "--store", eth_ucy_store, "--out", out, "--folds", "eth", "--phases", "test,val", "--variants", "meter-multimodal",
               "--no-space-check", check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    progress = [line for line in lines if line.startswith("export: ")]  # stderr is a pipe: progress as lines (trajprep.progress)
    assert progress[-1].startswith("export: stopped at ")  # short of the total, not "done"
    assert [line for line in lines if line not in progress] == [f"error: {out / 'eth-val-8-12-meter-multimodal.json'}: cannot write: no space left on the device"]
    assert not temporaries(out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert list(manifest["files"]) == ["eth-test-8-12-meter-multimodal.json"]
    data = (out / "eth-test-8-12-meter-multimodal.json").read_bytes()
    assert hashlib.sha256(data).hexdigest() == manifest["files"]["eth-test-8-12-meter-multimodal.json"]["sha256"]


def test_read_only_filesystem_is_one_line(eth_ucy_store: Path, small_fs: Path, cli) -> None:
    """EROFS: an export into a corpus on a filesystem remounted read-only fails with one line naming
    the path, and the files already there are unchanged."""
    out = small_fs / "corpus"
    args = ("export", "--store", eth_ucy_store, "--out", out, "--folds", "eth", "--phases", "test")
    cli(*args, "--variants", "meter")
    before = tree(out)
    subprocess.run(["mount", "-o", "remount,ro", str(small_fs)], check=True)
    proc = cli(*args, "--variants", "meter,pixel", check=False)
    assert proc.returncode == 2 and "read-only filesystem" in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert tree(out) == before


# ------------------------------------------------------------------------------------ bugs


def test_an_unexpected_exception_is_one_line_and_exit_1(eth_ucy_store: Path, tmp_path: Path) -> None:
    """A bug (here: an exception planted in the export's file writer) prints one line naming the
    command, the file being written and "this is a bug", exit 1; --debug adds the traceback."""
    plant = (
        "import sys, trajprep.corpus.export as e\n"
        "def boom(*a, **k):\n    raise ZeroDivisionError('planted')\n"
        "e.Exporter._write_file = boom\n"
        "from trajprep.cli import main\nmain(sys.argv[1:])\n"
    )
    args = ["export", "--store", str(eth_ucy_store), "--out", str(tmp_path / "c"), "--folds", "eth", "--phases", "test", "--variants", "meter"]
    proc = subprocess.run([sys.executable, "-c", plant, *args], capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        f"error: trajprep export: unexpected ZeroDivisionError: planted (while processing {tmp_path / 'c' / 'eth-test-8-12-meter.json'}) "
        "-- this is a bug in trajprep; re-run with --debug for the traceback"
    ]
    proc = subprocess.run([sys.executable, "-c", plant, *args, "--debug"], capture_output=True, text=True)
    assert proc.returncode == 1 and "Traceback (most recent call last)" in proc.stderr and "the traceback is above" in proc.stderr
