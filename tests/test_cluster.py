"""``trajprep export --engine dask``: one task per shard on a Dask cluster (a 2-process LocalCluster on
127.0.0.1 here), the local engine's bytes (shards, manifest, card, ledger), a worker killed mid-shard,
resume across engines, an s3:// output (moto's server on 127.0.0.1), one-line errors."""

from __future__ import annotations

import hashlib
import json
import os
import socket
import warnings
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

GOLDEN = "eth-test-8-12-{}.json"
CRASHED_SHARD = "eth-test-8-12-meter-00001-of-00002.json"


@pytest.fixture(scope="module")
def aws_env():
    """Credentials for moto, set before the cluster starts so that its worker processes inherit them."""
    values = {
        "AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_SESSION_TOKEN": "testing",
        "AWS_DEFAULT_REGION": "us-east-1", "AWS_CONFIG_FILE": os.devnull, "AWS_SHARED_CREDENTIALS_FILE": os.devnull,
        "AWS_EC2_METADATA_DISABLED": "true",
    }
    with pytest.MonkeyPatch.context() as mp:
        for name, value in values.items():
            mp.setenv(name, value)
        yield values


@pytest.fixture(scope="module")
def cluster(aws_env):
    """Two single-threaded worker processes and a client of the test's own (for client.run)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Port .* is already in use")  # another cluster on this machine: a free port instead
        c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1")
    with c, distributed.Client(c, set_as_default=False) as client:
        yield c.scheduler_address, client


def export(cli, store: Path, out: Path | str, *extra: object, variants: str = "meter-multimodal,pixel", check: bool = True, env: dict | None = None):
    return cli(
        "export", "--store", store, "--out", out, "--folds", "eth", "--phases", "test", "--variants", variants,
        "--no-progress", "--no-trainer-config", *extra, check=check, env=env,
    )


def on_dask(address: str) -> list[str]:
    return ["--engine", "dask", "--scheduler", address]


def files_of(out: Path) -> dict[str, bytes]:
    """Every file of a corpus directory but the lock (it names the pid and command that held it)."""
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.name != ".trajprep.lock"}


@pytest.mark.parametrize("compress", [None, "zstd", "gzip"])
def test_dask_engine_writes_the_local_engines_bytes(cli, cluster, eth_ucy_store: Path, shared_root: Path, tmp_path: Path, compress: str | None) -> None:
    address, _ = cluster
    # zstd also with the content digest (the client's read-back of the shards); gzip without (sizes only)
    extra = ["--shards", "3", *(["--compress", compress] if compress else []), *(["--content-digest"] if compress == "zstd" else [])]
    export(cli, eth_ucy_store, tmp_path / "local", *extra)
    export(cli, eth_ucy_store, tmp_path / "dask", *extra, *on_dask(address))
    local, dask = files_of(tmp_path / "local"), files_of(tmp_path / "dask")
    assert sorted(dask) == sorted(local) and len(dask) == 2 * 3 + 3  # shards, manifest, card, ledger
    for name in local:
        assert dask[name] == local[name], name  # shard bytes, manifest.json (entries, digests), README.md, ledger
    golden = (shared_root / "golden/eth-test" / GOLDEN.format("pixel")).read_bytes()
    entry = json.loads(local["manifest.json"])["files"][f"eth-test-8-12-pixel.json{ {None: '', 'zstd': '.zst', 'gzip': '.gz'}[compress] }"]
    if compress is None:
        assert b"".join(dask[f"eth-test-8-12-pixel-{i:05d}-of-00003.json"] for i in range(3)) == golden
    if compress == "gzip":  # compressed without --content-digest: no content sha256, the shards' own sha256 only
        assert entry["content_sha256"] is None and all(s["content_sha256"] is None and len(s["sha256"]) == 64 for s in entry["shards"])
    else:
        assert entry["content_sha256"] == hashlib.sha256(golden).hexdigest()


@pytest.mark.parametrize("extra", [
    ["--format", "messages", "--system-prompt", "Hi.", "--shards", "3", "--compress", "zstd", "--content-digest"],
    ["--format", "prompt-completion", "--chat-framing", "t5", "--shards", "2", "--no-whole-digest"],
], ids=["messages-zstd", "prompt-completion-t5"])
def test_dask_engine_writes_the_local_engines_chat_files(cli, cluster, eth_ucy_store: Path, shared_root: Path, tmp_path: Path, extra: list[str]) -> None:
    """The chat forms on the cluster: the local engine's shard bytes, manifest and card; the joined
    shards are the paper's records in chat form; a local re-run of the cluster's output skips both files."""
    import zstandard

    from test_chat import chat_file

    address, _ = cluster
    export(cli, eth_ucy_store, tmp_path / "local", *extra)
    export(cli, eth_ucy_store, tmp_path / "dask", *extra, *on_dask(address))
    local, dask = files_of(tmp_path / "local"), files_of(tmp_path / "dask")
    assert sorted(dask) == sorted(local)
    for name in local:
        assert dask[name] == local[name], name
    form, framing, system = (extra[1], "t5", None) if extra[1] == "prompt-completion" else (extra[1], "plain", "Hi.")
    entries = json.loads(local["manifest.json"])["files"]
    for variant in ("meter-multimodal", "pixel"):
        entry = entries[f"eth-test-8-12-{variant}.{form}.json" + (".zst" if "zstd" in extra else "")]
        data = b"".join(dask[s["name"]] for s in entry["shards"])
        if "zstd" in extra:
            data = zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True).read()
        golden = (shared_root / "golden/eth-test" / GOLDEN.format(variant)).read_bytes()
        assert data == chat_file(golden, form, framing, system)
        assert (entry["framing"], entry["system_prompt"]) == (framing, system)
    assert "config_name: eth-pixel-" + form in local["README.md"].decode()
    proc = export(cli, eth_ucy_store, tmp_path / "dask", *extra)
    assert "0 written, 2 skipped" in proc.stdout


@pytest.mark.parametrize("extra", [["--compress", "zstd", "--content-digest"], ["--format", "parquet"]], ids=["zstd", "parquet"])
def test_without_the_whole_digest_both_engines_write_the_same_shards(cli, cluster, eth_ucy_store: Path, tmp_path: Path, extra: list[str]) -> None:
    """--no-whole-digest (no serial pass over the content on the client): the engines still agree byte
    for byte, each shard keeps its content sha256, the whole file's is null — and parquet, whose JSON
    content the client cannot read back, can now be written in shards on the cluster."""
    address, _ = cluster
    args = ["--shards", "3", "--no-whole-digest", *extra]
    export(cli, eth_ucy_store, tmp_path / "local", *args)
    export(cli, eth_ucy_store, tmp_path / "dask", *args, *on_dask(address))
    local, dask = files_of(tmp_path / "local"), files_of(tmp_path / "dask")
    assert sorted(dask) == sorted(local) and len(dask) == 2 * 3 + 3
    for name in local:
        assert dask[name] == local[name], name
    entries = json.loads(local["manifest.json"])["files"]
    for entry in entries.values():
        assert entry["content_sha256"] is None and len(entry["shards"]) == 3
        assert all(len(shard["content_sha256"]) == 64 for shard in entry["shards"])
    assert "per shard" in local["README.md"].decode()
    one = ["--shards", "1", "--no-whole-digest", *extra]  # one shard: its content digest is the file's, on both engines
    export(cli, eth_ucy_store, tmp_path / "local-1", *one)
    export(cli, eth_ucy_store, tmp_path / "dask-1", *one, *on_dask(address))
    assert files_of(tmp_path / "local-1") == files_of(tmp_path / "dask-1")
    single = json.loads((tmp_path / "local-1" / "manifest.json").read_text())["files"].values()
    assert all(e["content_sha256"] == e["shards"][0]["content_sha256"] for e in single)
    if extra[0] == "--format":  # with the whole digest, parquet shards stay refused on the cluster
        refused = export(cli, eth_ucy_store, tmp_path / "parquet", "--shards", "3", *extra, *on_dask(address), check=False)
        assert refused.returncode != 0 and "--no-whole-digest" in refused.stderr
        assert not (tmp_path / "parquet").exists() or not any(p.suffix == ".parquet" for p in (tmp_path / "parquet").iterdir())


def _arm_crash(marker: str, shard: str) -> None:
    """On every worker: the first process to finish writing ``shard`` (all its bytes in the temporary
    file, not yet renamed) notes what is on disk and dies without cleaning up (os._exit)."""
    from trajprep.corpus.writer import FileSink

    real = FileSink.__exit__

    def crashing(self, exc_type, exc, tb):
        if exc_type is None and self.target.name == shard:
            try:
                fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass  # crashed once already: write normally
            else:
                seen = {"final_exists": self.target.exists(), "temporary": self.path.name, "temporary_bytes": self.path.stat().st_size}
                os.write(fd, json.dumps(seen).encode())
                os.close(fd)
                os._exit(1)
        return real(self, exc_type, exc, tb)

    crashing.real = real  # type: ignore[attr-defined]
    FileSink.__exit__ = crashing


def _disarm() -> None:
    from trajprep.corpus.writer import FileSink

    FileSink.__exit__ = getattr(FileSink.__exit__, "real", FileSink.__exit__)


def test_a_worker_killed_mid_shard_has_its_shard_redone(cli, cluster, eth_ucy_store: Path, shared_root: Path, tmp_path: Path) -> None:
    address, client = cluster
    marker = tmp_path / "crashed.json"
    out = tmp_path / "corpus"
    client.run(_arm_crash, str(marker), CRASHED_SHARD)
    try:
        export(cli, eth_ucy_store, out, "--shards", "2", *on_dask(address), variants="meter")
    finally:
        client.run(_disarm)
        client.wait_for_workers(2, timeout=60)  # the nanny restarts the dead worker
    seen = json.loads(marker.read_text())
    assert seen["final_exists"] is False and seen["temporary_bytes"] > 0  # died with its bytes under a temporary name only
    golden = (shared_root / "golden/eth-test" / GOLDEN.format("meter")).read_bytes()
    shards = [out / f"eth-test-8-12-meter-{i:05d}-of-00002.json" for i in range(2)]
    assert b"".join(p.read_bytes() for p in shards) == golden  # redone on the other worker
    assert not (out / seen["temporary"]).exists() and not list(out.glob(".trajprep-tmp-*"))
    entry = json.loads((out / "manifest.json").read_text())["files"][GOLDEN.format("meter")]
    assert [s["name"] for s in entry["shards"]] == [p.name for p in shards]


def test_resume_across_engines(cli, cluster, eth_ucy_store: Path, tmp_path: Path) -> None:
    address, _ = cluster
    variants = "meter,pixel"
    export(cli, eth_ucy_store, tmp_path / "a", "--shards", "2", variants=variants)
    before = files_of(tmp_path / "a")
    proc = export(cli, eth_ucy_store, tmp_path / "a", "--shards", "2", *on_dask(address), variants=variants)
    assert "0 written, 2 skipped" in proc.stdout and files_of(tmp_path / "a") == before  # local, resumed on the cluster
    export(cli, eth_ucy_store, tmp_path / "b", "--shards", "2", *on_dask(address), variants=variants)
    proc = export(cli, eth_ucy_store, tmp_path / "b", "--shards", "2", variants=variants)
    assert "0 written, 2 skipped" in proc.stdout and files_of(tmp_path / "b") == before  # and the other way
    # a finished shard corrupted in place, another deleted: found and redone on the cluster
    shard = tmp_path / "b" / "eth-test-8-12-meter-00001-of-00002.json"
    good = shard.read_bytes()
    shard.write_bytes(good[:100].upper() + good[100:])
    (tmp_path / "b" / "eth-test-8-12-pixel-00000-of-00002.json").unlink()
    proc = export(cli, eth_ucy_store, tmp_path / "b", "--shards", "2", *on_dask(address), variants=variants)
    assert "eth-test-8-12-meter.json: bytes differ from manifest.json (sha256), rebuilt" in proc.stderr
    assert files_of(tmp_path / "b") == before


def test_each_worker_loads_a_phase_once(cli, cluster, eth_ucy_store: Path, tmp_path: Path) -> None:
    """Eight shards of two files: each worker process loads the phase (windows, labels) at most once."""
    from trajprep.corpus.cluster import worker_cache

    address, client = cluster

    def loads(dask_worker) -> int:
        return worker_cache(dask_worker).loads

    before = client.run(loads)
    export(cli, eth_ucy_store, tmp_path / "c", "--shards", "4", "--min-peds", "3", *on_dask(address))  # a phase no test loaded before
    after = client.run(loads)
    added = [after[w] - before.get(w, 0) for w in after]
    assert all(n <= 1 for n in added) and sum(added) >= 1, (before, after)


def test_s3_output(cli, cluster, eth_ucy_store: Path, tmp_path: Path, aws_env: dict) -> None:
    """--out s3://bucket/corpus through s3fs (moto's server on 127.0.0.1): the objects are the local files."""
    moto_server = pytest.importorskip("moto.server")
    s3fs = pytest.importorskip("s3fs")
    address, _ = cluster
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        host, port = server.get_host_and_port()
        endpoint = f"http://{host}:{port}"
        fs = s3fs.S3FileSystem(client_kwargs={"endpoint_url": endpoint})
        fs.mkdir("corpus-bucket")
        export(cli, eth_ucy_store, tmp_path / "local", "--shards", "2", variants="meter")
        proc = export(cli, eth_ucy_store, "s3://corpus-bucket/corpus", "--shards", "2", *on_dask(address), variants="meter", env={"FSSPEC_S3_ENDPOINT_URL": endpoint})
        assert "1 written" in proc.stdout
        fs.invalidate_cache()
        names = sorted(p.rsplit("/", 1)[-1] for p in fs.ls("corpus-bucket/corpus"))
        local = files_of(tmp_path / "local")
        assert names == sorted(local)  # no temporary key left
        shards = [f"eth-test-8-12-meter-{i:05d}-of-00002.json" for i in range(2)]
        whole = b"".join(fs.cat_file(f"corpus-bucket/corpus/{s}") for s in shards)
        assert whole == b"".join(local[s] for s in shards) == (tmp_path / "local" / shards[0]).read_bytes() + (tmp_path / "local" / shards[1]).read_bytes()
        for name in ("manifest.json", "README.md", ".trajprep-owned.json"):
            assert fs.cat_file(f"corpus-bucket/corpus/{name}") == local[name], name
        # resumed (the endpoint as a storage option this time): nothing rewritten
        again = export(cli, eth_ucy_store, "s3://corpus-bucket/corpus", "--shards", "2", *on_dask(address), "--storage-option", f"endpoint_url={endpoint}", variants="meter")
        assert "0 written, 1 skipped" in again.stdout
        dry = export(cli, eth_ucy_store, "s3://corpus-bucket/corpus", "--shards", "2", *on_dask(address), "--dry-run", variants="meter", env={"FSSPEC_S3_ENDPOINT_URL": endpoint})
        assert "(finished, would be skipped)" in dry.stdout and "dry run: 0 to write, 1 finished" in dry.stdout
        # a prefix holding someone else's objects is refused
        fs.pipe_file("corpus-bucket/theirs/thesis.tex", b"mine")
        refused = export(cli, eth_ucy_store, "s3://corpus-bucket/theirs", *on_dask(address), variants="meter", check=False, env={"FSSPEC_S3_ENDPOINT_URL": endpoint})
        assert refused.returncode == 2 and "not written by trajprep" in refused.stderr, refused.stderr
    finally:
        server.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cluster_errors_are_one_line(cli, eth_ucy_store: Path, tmp_path: Path) -> None:
    shim = tmp_path / "shim" / "distributed"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError(\"No module named 'distributed'\")\n")
    cases = [
        (["--engine", "spark"], None, "unknown engine 'spark' (choose from local, dask)"),
        (["--scheduler", "tcp://127.0.0.1:1"], None, "--scheduler needs --engine dask"),
        (["--engine", "dask", "--scheduler", f"tcp://127.0.0.1:{_free_port()}"], {"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"}, "cannot reach the Dask scheduler at tcp://127.0.0.1:"),
        (["--engine", "dask", "--scheduler", "tcp://127.0.0.1:1"], {"PYTHONPATH": str(shim.parent)}, "--engine dask needs the Dask distributed package"),
        (["--engine", "dask", "--jobs", "2"], None, "--jobs applies to the local engine"),
    ]
    for extra, env, message in cases:
        proc = export(cli, eth_ucy_store, tmp_path / "x", *extra, variants="meter", check=False, env=env)
        assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    proc = export(cli, eth_ucy_store, "s3://bucket/corpus", variants="meter", check=False)
    assert proc.returncode == 2 and "s3://bucket/corpus: a URL output needs --engine dask" in proc.stderr, proc.stderr
    assert not (tmp_path / "x").exists()


def test_worker_errors_name_the_shard_and_the_worker(eth_ucy_store: Path, tmp_path: Path) -> None:
    """A store or an output the worker cannot see: a ClusterError naming the shard, the worker and the path."""
    from trajprep.corpus.cluster import ClusterError, Destination, PhaseJob, write_shard
    from trajprep.corpus.export import split_phases
    from trajprep.store import TrackStore
    from trajprep.tasks import TASKS
    from trajprep.windows import WindowOptions

    spec = split_phases(TrackStore.open(eth_ucy_store), "leave-one-out", ["eth"], ["test"])[0]
    name = "eth-test-8-12-meter-nocontext.json"
    for store, out, message in (
        (tmp_path / "elsewhere", tmp_path, r"elsewhere: not a track store"),
        (eth_ucy_store, tmp_path / "not-shared", r"not-shared: no such directory here: --out must be on a filesystem the client and every worker share"),
    ):
        job = PhaseJob(str(store), "eth", "test", False, spec.parts, WindowOptions(), "lmtraj", TASKS, None, f"token-{store}")
        with pytest.raises(ClusterError, match=rf"{name} \(worker pid \d+\): .*{message}"):
            write_shard(job, "meter-nocontext", [("forecast", 0, 3)], name, Destination(str(out)), None)
