"""The Dask engine of ``trajprep export``: one task per shard on the workers of a Dask distributed cluster.

``trajprep export --engine dask --scheduler tcp://HOST:8786 --shards N`` writes the same files as the
local engine (``--engine local``, the default) with the same ``--shards`` / ``--shard-size`` and
``--compress``: the same shard bytes, manifest entries and dataset card, so either engine resumes
the other's output.

- **The client** (the ``trajprep`` process) does what the local engine does before writing: it reads
  the manifest, computes each file's key, skips finished files (and checks their sha256 beside the
  work), and claims every shard name in the output's ownership ledger. One *plan* task returns each
  file's record counts (and, for ``--shard-size`` or a tight disk, the size estimate); the client
  then cuts the shards with :func:`~trajprep.corpus.shards.shard_segments` and submits one task per
  shard, in file order.
- **A shard task** opens the store (its path must be readable on every worker: a shared
  filesystem), loads the phase once per worker process (a cache attached to the Dask worker object,
  at most :data:`CACHED_PHASES` phases) and writes its shard with the local engine's own
  :class:`~trajprep.corpus.writer.FileSink` (same zstd/gzip settings, so the same bytes) under a
  temporary name beside the target, fsynced and renamed into place when complete (a URL: built in
  the worker's local directory, uploaded to a temporary key, then moved onto the final key). It
  returns the shard's name, records, bytes and sha256 of the file and of its content.
- **Failures.** A worker that dies mid-shard leaves at most a temporary file; the scheduler gives its
  task to another worker (``distributed.scheduler.allowed-failures`` deaths per task, 3 by default),
  and a task that raises is retried :data:`RETRIES` times. Temporaries of dead workers are removed
  when the phase's files are done (and by the next run). Nothing is ever visible under a final name
  before it is complete.
- **The whole-file digest.** The manifest records the sha256 of a sharded file's whole content (a
  compressed file's only with ``--content-digest``, as on the local engine); no worker can compute it (SHA-256 is sequential), so the client reads the shards back in order as they
  complete (a thread per file) and checks each against what its worker reported. That pass is
  serial: at ~1.7 s per GB of zstd content on one core (decompress + hash) it caps a cluster at about
  the rate of one or two workers. ``--no-whole-digest`` (``ExportOptions.whole_digest=False``) skips
  it: the client then only checks each shard's size as it sees it, and the manifest keeps each
  shard's content sha256 (the whole: null) — the same as the local engine writes with that option.
  Parquet cannot give its JSON content back, so parquet shards need ``--no-whole-digest``.
- **The client writes** ``manifest.json`` and ``README.md`` after each file, as the local engine does.

Outputs: a directory on a filesystem the client and the workers share (ledger, lock and fsync as in
:mod:`trajprep.outputs`), or an fsspec URL such as ``s3://bucket/prefix`` (a ledger object, temporary
keys, no lock: run one export per prefix at a time). Storage options come from fsspec's configuration
on the client (``FSSPEC_S3_ENDPOINT_URL=...`` and the like) and ``--storage-option KEY=VALUE``; they
travel with the tasks, so put no secret there: workers take credentials from their own environment.

>>> engine_problem("dask", None, "corpus", 2)
'--jobs applies to the local engine; the Dask engine runs one shard per worker thread'
>>> is_url("s3://bucket/corpus"), is_url("corpus")
(True, False)
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import posixpath
import shutil
import tempfile
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import CancelledError, Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any, ContextManager

from trajprep.corpus.assemble import FileContext, file_context
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.export import (
    MANIFEST,
    RECORD_BYTES_BOUND,
    ExportOptions,
    Exporter,
    FileResult,
    NoProgress,
    PhaseSpec,
    Progress,
    estimate_bytes,
    free_bytes,
    parse_manifest,
    versions,
    wants_whole_digest,
    whole_content_sha256,
    chat_entry,
)
from trajprep.corpus.inputs import load_phase
from trajprep.corpus.shards import shard_name, shard_segments
from trajprep.corpus.variants import Variant
from trajprep.corpus.writer import ExportError, FileSink, InlineRunner, plan_chunks
from trajprep.outputs import LEDGER, LEDGER_FORMAT, TMP_PREFIX, Others, OutputDir, OutputWriteError, OwnershipError, atomic_file
from trajprep.errors import TrajprepError
from trajprep.splits import SplitPart
from trajprep.store import TrackStore
from trajprep.tasks import TaskRegistry
from trajprep.windows import WindowOptions

if TYPE_CHECKING:
    from distributed import Client

ENGINES = ("local", "dask")
RETRIES = 2                 # a shard task that raises is tried this many more times (a dead worker: see allowed-failures)
CACHED_PHASES = 2           # loaded phases a worker keeps (a phase's files are written one phase at a time)
READ_BYTES = 1 << 17        # read-back block (zstd decompresses fastest in blocks of about this size)
WORKER_CACHE = "_trajprep_cache"  # the attribute of the Dask worker object that holds its cache
# What the bytes of a shard depend on besides the inputs: every worker must run the client's versions.
PINNED = ("trajprep", "numpy", "zstandard", "llvmlite", "pyarrow")
# fsspec protocols whose "directories" are key prefixes (making one would create a bucket)
OBJECT_STORES = frozenset({"s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "adl", "oss", "r2"})


_PARQUET_SHARDS = (
    "{name} in {count} shards: the Dask engine cannot compute the whole file's content sha256 that the manifest records "
    "(it reads the shards back, and parquet does not give back the JSON bytes); add --no-whole-digest, write JSON, or use --engine local"
)


class ClusterError(ExportError):
    """The Dask engine cannot run (dask missing, scheduler unreachable, an option it does not take) or
    a shard task failed on a worker (the message names the shard and the worker)."""


def is_url(out: str | os.PathLike[str]) -> bool:
    """An fsspec URL (``s3://bucket/prefix``, ``file:///path``) rather than a local directory."""
    return "://" in str(out)


def engine_problem(engine: str, scheduler: str | None, out: str | os.PathLike[str], jobs: int) -> str | None:
    """Why these ``trajprep export`` options do not go together, or None."""
    if engine not in ENGINES:
        return f"unknown engine {engine!r} (choose from {', '.join(ENGINES)})"
    if engine == "local":
        if scheduler is not None:
            return "--scheduler needs --engine dask"
        if is_url(out):
            return f"{out}: a URL output needs --engine dask (the local engine writes a directory)"
        return None
    if jobs > 1:
        return "--jobs applies to the local engine; the Dask engine runs one shard per worker thread"
    return None


def _distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ClusterError(f"--engine dask needs the Dask distributed package ({exc}); install it with: pip install 'trajprep[cluster]'") from None
    return distributed


def connect(address: str | None) -> "Client":
    """A client of the scheduler at ``address`` (or dask's ``scheduler-address`` setting), with at
    least one worker, all running the client's versions of what the bytes depend on."""
    distributed = _distributed()
    import dask
    from dask.utils import parse_timedelta

    address = address or dask.config.get("scheduler-address", None)
    if not address:
        raise ClusterError("--engine dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786) or DASK_SCHEDULER_ADDRESS")
    try:
        client = distributed.Client(address, set_as_default=False)
    except (OSError, ValueError, TypeError) as exc:  # a timeout is an OSError
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {_one_line(exc)}") from None
    try:
        timeout = parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"))
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError):
            raise ClusterError(f"the Dask scheduler at {address} has no workers (waited {timeout:.0f} s)") from None
        mine = _pinned_versions()
        for worker, theirs in client.run(_pinned_versions).items():
            for name in PINNED:
                if theirs.get(name) != mine.get(name):
                    raise ClusterError(
                        f"worker {worker} runs {name} {theirs.get(name)}, this client {mine.get(name)}: "
                        "install the same trajprep environment on every worker (the bytes depend on it)"
                    )
    except BaseException:
        client.close()
        raise
    return client


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _pinned_versions() -> dict[str, str]:
    """The versions of :data:`PINNED` in this process (run on every worker by :func:`connect`)."""
    import importlib.metadata

    out = {k: v for k, v in versions().items() if k in PINNED}
    for name in PINNED:
        if name not in out:
            try:
                out[name] = importlib.metadata.version(name)
            except importlib.metadata.PackageNotFoundError:
                out[name] = "none"
    return out


def storage_options_for(url: str, given: Mapping[str, object] | None = None) -> dict[str, object]:
    """fsspec's configuration for the URL's protocol on this machine (``FSSPEC_S3_ENDPOINT_URL`` …),
    updated with ``given``: the options every worker opens the URL with."""
    import fsspec.config
    from fsspec.utils import get_protocol

    return {**fsspec.config.conf.get(get_protocol(url), {}), **(given or {})}


def parse_storage_options(items: Sequence[str]) -> dict[str, object]:
    """``["endpoint_url=http://127.0.0.1:9000", "anon=false"]`` -> options (JSON values where they parse).

    >>> parse_storage_options(["endpoint_url=http://127.0.0.1:9000", "anon=false"])
    {'endpoint_url': 'http://127.0.0.1:9000', 'anon': False}
    """
    out: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ClusterError(f"--storage-option {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


# --------------------------------------------------------------------------- where shards go


@dataclass(frozen=True)
class Destination:
    """Where the files go, as the workers see it: an absolute directory or an fsspec URL."""

    root: str
    storage_options: Mapping[str, object] = field(default_factory=dict)

    @property
    def remote(self) -> bool:
        return is_url(self.root)

    def filesystem(self) -> tuple[Any, str]:
        """(fsspec filesystem, path of the root inside it) of a URL."""
        import fsspec.core

        fs, path = fsspec.core.url_to_fs(self.root, **self.storage_options)
        return fs, path.rstrip("/")

    def open(self, name: str) -> IO[bytes]:
        """The file ``name`` for reading."""
        if not self.remote:
            return open(Path(self.root) / name, "rb")
        fs, path = self.filesystem()
        return fs.open(f"{path}/{name}", "rb", block_size=8 << 20)

    def url(self, name: str) -> str:
        return f"{self.root.rstrip('/')}/{name}" if self.remote else str(Path(self.root) / name)

    def size(self, name: str) -> int:
        """The size of the file ``name``, as this process sees it."""
        if not self.remote:
            return os.path.getsize(Path(self.root) / name)
        fs, path = self.filesystem()
        return int(fs.size(f"{path}/{name}"))


class _ShardDir:
    """What :class:`FileSink` needs of an :class:`~trajprep.outputs.OutputDir` on a worker: a root and
    :meth:`atomic`, without the ledger (the client entered every shard in it before submitting)."""

    def __init__(self, root: Path, durable: bool = True) -> None:
        self.root = root
        self.durable = durable

    def atomic(self, rel: str) -> ContextManager[Path]:
        """A temporary file beside ``root/rel``; on success fsynced and renamed onto it (as ``OutputDir.atomic``)."""
        return atomic_file(self.root / rel, self.durable)


# --------------------------------------------------------------------------- worker side


@dataclass(frozen=True)
class PhaseJob:
    """What a worker needs to build the files of one fold and phase (sent with every task)."""

    store: str                      # absolute path of the store, readable on every worker
    fold: str
    phase: str
    train: bool
    parts: tuple[SplitPart, ...]
    window: WindowOptions
    profile: str
    tasks: TaskRegistry
    captions: tuple[str, ...] | None
    token: str                      # hash of all of the above and of the store's inputs: the cache key
    chat: ChatForm | None = None    # chat records (not in the token: a phase's cached arrays serve every form)


@dataclass(frozen=True)
class FilePlan:
    """One file's shape, from the plan task: its task types, records per target, targets."""

    task_names: tuple[str, ...]
    per_target: tuple[int, ...]
    targets: int
    augmentations: int
    estimate: int | None            # bytes as written (sampled), when asked for

    @property
    def blocks(self) -> list[tuple[str, int, int]]:
        return [(kind, per, self.targets) for kind, per in zip(self.task_names, self.per_target)]

    @property
    def records(self) -> int:
        return sum(self.per_target) * self.targets


@dataclass(frozen=True)
class ShardResult:
    """What a shard task returns: the file it wrote and its digests."""

    name: str
    records: int
    bytes: int
    sha256: str
    content_bytes: int
    content_sha256: str | None
    worker: str


@dataclass
class _PhaseEntry:
    lock: threading.Lock
    phase: Any = None               # PhaseInput
    labels: Any = None
    contexts: dict[tuple[str, ChatForm | None], FileContext] = field(default_factory=dict)  # (variant, chat form)


@dataclass
class WorkerCache:
    """A worker process's loaded phases (attached to its Dask worker object as :data:`WORKER_CACHE`)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    phases: OrderedDict[str, _PhaseEntry] = field(default_factory=OrderedDict)
    loads: int = 0                  # phases loaded so far (tests: once per worker and phase)

    def entry(self, token: str) -> _PhaseEntry:
        with self.lock:
            if token in self.phases:
                self.phases.move_to_end(token)
            else:
                self.phases[token] = _PhaseEntry(threading.Lock())
                while len(self.phases) > CACHED_PHASES:
                    self.phases.popitem(last=False)
            return self.phases[token]


def _worker() -> Any | None:
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def worker_cache(worker: Any | None = None) -> WorkerCache:
    """The cache of this worker process (a fresh one outside a Dask worker: nothing is kept)."""
    worker = worker if worker is not None else _worker()
    if worker is None:
        return WorkerCache()
    return worker.__dict__.setdefault(WORKER_CACHE, WorkerCache())  # setdefault: atomic between worker threads


def _worker_name() -> str:
    worker = _worker()
    return str(worker.address) if worker is not None else f"pid {os.getpid()}"


def _context(job: PhaseJob, variant: Variant) -> FileContext:
    """The file's context, built once per worker (the phase and its labels once for all its files)."""
    cache = worker_cache()
    entry = cache.entry(job.token)
    with entry.lock:
        if entry.phase is None:
            store = TrackStore.open(job.store)
            phase = load_phase(store, job.parts, train=job.train, options=job.window)
            if phase.num_targets == 0:
                raise ExportError(f"{job.fold} {job.phase}: no window has {job.window.min_peds} pedestrians present for {job.window.seq_len} steps")
            entry.phase = phase
            cache.loads += 1
        key = (variant.name, job.chat)
        if key not in entry.contexts:
            labels = None
            if variant.multimodal:
                if entry.labels is None:
                    from labels import compute_labels

                    entry.labels = compute_labels(entry.phase.windows, entry.phase.prompts, job.profile, job.tasks.labelers)
                labels = entry.labels
            captions = list(job.captions) if job.captions is not None else None
            entry.contexts[key] = file_context(entry.phase, variant, captions, labels, job.tasks, job.chat)
        return entry.contexts[key]


@contextlib.contextmanager
def _on_worker(what: str) -> Iterator[None]:
    """trajprep's errors on a worker become a :class:`ClusterError` naming the shard and the worker
    (one picklable line for the client)."""
    try:
        yield
    except TrajprepError as exc:
        raise ClusterError(f"{what} (worker {_worker_name()}): {exc}") from None


def plan_task(job: PhaseJob, variants: tuple[str, ...], compress: str | None, free: int | None, estimate: bool, file_format: str = "json") -> dict[str, FilePlan]:
    """On a worker: each file's shape; its size estimate when ``estimate`` or when ``free`` bytes
    (the output's free space, None: not checked) may not hold every record at its bound."""
    from trajprep.corpus.kernel import compile_in_background

    compile_in_background()  # the copy loop compiles while the phase loads
    with _on_worker(f"{job.fold} {job.phase}"):
        contexts = {name: _context(job, Variant.parse(name)) for name in variants}
        total = sum(sum(c.records_per_target(k) for k in c.task_names) * c.num_targets for c in contexts.values())
        estimate = estimate or (free is not None and total * RECORD_BYTES_BOUND >= free)
        return {
            name: FilePlan(
                ctx.task_names, tuple(ctx.records_per_target(k) for k in ctx.task_names), ctx.num_targets, ctx.augmentations.count,
                estimate_bytes(ctx, "zstd" if file_format == "parquet" else compress) if estimate else None,
            )
            for name, ctx in contexts.items()
        }


def _sink(out: _ShardDir, name: str, compress: str | None, file_format: str, units: str, content_digest: bool = False) -> Any:
    """The local engine's sink for the file (so the same bytes): JSON Lines (plain, zstd, gzip) or parquet."""
    if file_format == "parquet":
        from trajprep.corpus.parquet import ParquetSink

        return ParquetSink(out, name, units)  # type: ignore[arg-type]
    return FileSink(out, name, compress, content_digest=content_digest)  # type: ignore[arg-type]


def write_shard(
    job: PhaseJob, variant: str, segments: Sequence[tuple[str, int, int]], name: str, dest: Destination, compress: str | None, file_format: str = "json",
    content_digest: bool = False,
) -> ShardResult:
    """On a worker: build one shard (or a whole file) and put it in place atomically."""
    with _on_worker(name):
        v = Variant.parse(variant)
        ctx = _context(job, v)
        chunks = plan_chunks(variant, ctx, None, segments)  # the local engine's chunks: the same frames and parquet row groups
        runner = InlineRunner({variant: ctx})
        try:
            if dest.remote:
                stats = _write_remote(runner, chunks, name, dest, _sink, (compress, file_format, v.units, content_digest))
            else:
                root = Path(dest.root)
                if not root.is_dir():
                    raise ClusterError(f"{root}: no such directory here: --out must be on a filesystem the client and every worker share, or an fsspec URL")
                with _sink(_ShardDir(root), name, compress, file_format, v.units, content_digest) as sink:
                    for _ in runner.run(chunks, sink):
                        pass
                stats = sink.stats
        finally:
            runner.close()
        if stats is None:
            raise ExportError(f"{name}: writing did not complete")
        return ShardResult(name, sum(c.records for c in chunks), stats.bytes, stats.sha256, stats.content_bytes, stats.content_sha256, _worker_name())


def _write_remote(runner: InlineRunner, chunks: Sequence, name: str, dest: Destination, sink_of: Any, how: tuple) -> Any:
    """Build the shard in the worker's local directory, upload it to a temporary key, move it onto its name."""
    worker = _worker()
    scratch = Path(tempfile.mkdtemp(prefix="trajprep-shard-", dir=getattr(worker, "local_directory", None)))
    try:
        with sink_of(_ShardDir(scratch, durable=False), name, *how) as sink:
            for _ in runner.run(chunks, sink):
                pass
        fs, root = dest.filesystem()
        tmp = f"{root}/{TMP_PREFIX}{name}-{os.getpid()}-{os.urandom(4).hex()}"
        try:
            fs.put_file(str(scratch / name), tmp)
            fs.mv(tmp, f"{root}/{name}")
        except OSError as exc:
            with contextlib.suppress(Exception):
                fs.rm(tmp)
            raise OutputWriteError(f"{dest.url(name)}: cannot write: {_one_line(exc)}") from None
        return sink.stats
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# --------------------------------------------------------------------------- client side


def _blocks(raw: IO[bytes], compress: str | None) -> Iterator[bytes]:
    """The content of a file being read (``raw`` yields its bytes as written): every frame of a
    compressed file (one per chunk, see :mod:`trajprep.corpus.writer`), in order."""
    if compress == "zstd":
        import zstandard

        inflate = zstandard.ZstdDecompressor().decompressobj(read_across_frames=True)
        while block := raw.read(READ_BYTES):
            yield inflate.decompress(block)
    elif compress == "gzip":
        import zlib

        inflate = zlib.decompressobj(wbits=31)
        while block := raw.read(READ_BYTES):
            while block:
                yield inflate.decompress(block)
                if not inflate.eof:
                    break
                block = inflate.unused_data  # the next gzip member starts here
                inflate = zlib.decompressobj(wbits=31)
        yield inflate.flush()
    else:
        while block := raw.read(8 * READ_BYTES):
            yield block


def _ahead(blocks: Iterator[bytes], depth: int = 16) -> Iterator[bytes]:
    """``blocks``, produced on a helper thread (decompression and hashing both release the GIL, so
    they run side by side on two cores)."""
    import queue

    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def produce() -> None:
        try:
            for block in blocks:
                if stop.is_set():
                    return
                q.put(block)
            q.put(done)
        except BaseException as exc:  # handed to the consumer
            q.put(exc)

    thread = threading.Thread(target=produce, name="trajprep-decompress", daemon=True)
    thread.start()
    try:
        while (item := q.get()) is not done:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        with contextlib.suppress(Exception):
            while True:
                q.get_nowait()
        thread.join()


class _HashingReader:
    """A binary reader that counts (and, asked to, hashes) what is read through it."""

    def __init__(self, handle: IO[bytes], hashing: bool) -> None:
        self._handle = handle
        self.digest = hashlib.sha256() if hashing else None
        self.size = 0

    def read(self, n: int = -1) -> bytes:
        data = self._handle.read(n)
        if self.digest is not None:
            self.digest.update(data)
        self.size += len(data)
        return data


def read_back(dest: Destination, result: ShardResult, compress: str | None, whole: "hashlib._Hash | None") -> None:
    """Add a shard's content to ``whole`` (the file's running sha256), checking it is what its worker
    wrote: the size, and for a compressed file its sha256 as written and the size of its content (a
    plain file's own sha256 would be a second pass over the same bytes). ``whole`` None: only the
    size of the file as the client sees it."""
    if whole is None:
        seen = dest.size(result.name)
        if seen != result.bytes:
            raise ClusterError(
                f"{dest.url(result.name)}: {seen:,} bytes as the client sees it, not the {result.bytes:,} worker {result.worker} "
                "wrote: is --out the same storage for the client and the workers?"
            )
        return
    size = 0
    with dest.open(result.name) as handle:
        raw = _HashingReader(handle, hashing=compress is not None)
        blocks = _blocks(raw, compress)
        for block in _ahead(blocks) if compress is not None else blocks:
            whole.update(block)
            size += len(block)
    written = (raw.size, raw.digest.hexdigest() if raw.digest is not None else result.sha256, size)
    if written != (result.bytes, result.sha256, result.content_bytes):
        raise ClusterError(
            f"{dest.url(result.name)}: the bytes read back ({raw.size:,} bytes, {size:,} of content) are not those worker "
            f"{result.worker} wrote ({result.bytes:,}, {result.content_bytes:,}): is --out the same storage for the client and the workers?"
        )


@dataclass
class _File:
    """One file being written on the cluster: its shards' results as they arrive, its whole-content digest."""

    variant: Variant
    name: str
    key: str
    plan: FilePlan
    files: list[str]
    segments: list[list[tuple[str, int, int]]]
    sharded: bool
    started: float
    results: list[ShardResult | None] = field(default_factory=list)
    whole: Any = None               # the running sha256 of the whole content (None: --no-whole-digest)
    released: int = 0               # shards handed to the read-back thread, in order
    reads: list[Future] = field(default_factory=list)
    reader: ThreadPoolExecutor | None = None  # one thread per file: its shards are read in order
    finished: bool = False
    result: FileResult | None = None

    def arrived(self, index: int, result: ShardResult, dest: Destination, compress: str | None) -> None:
        """Shard ``index`` is in place: read back, in order, every shard up to the first still missing."""
        self.results[index] = result
        while self.released < len(self.files) and self.results[self.released] is not None:
            if len(self.files) > 1:  # one shard: its content digest is the file's
                if self.reader is None:
                    self.reader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajprep-read-back")
                self.reads.append(self.reader.submit(read_back, dest, self.results[self.released], compress, self.whole))
            self.released += 1

    def close(self) -> None:
        if self.reader is not None:
            self.reader.shutdown(wait=True, cancel_futures=True)

    def ready(self) -> bool:
        return not self.finished and self.released == len(self.files) and all(f.done() for f in self.reads)


class RemoteDir:
    """An fsspec URL written as :class:`~trajprep.outputs.OutputDir` writes a directory: a ledger of the
    objects trajprep wrote (``.trajprep-owned.json``; a prefix holding other objects is refused, an
    object not in it never overwritten or removed), each object written to a temporary key and moved
    onto its name. There is no lock: run one export per prefix at a time."""

    def __init__(self, url: str, storage_options: Mapping[str, object] | None = None) -> None:
        self.url = url.rstrip("/")
        self.dest = Destination(self.url, dict(storage_options or {}))
        from fsspec.utils import get_protocol

        self.protocol = get_protocol(self.url)
        self.fs, self.path = self.dest.filesystem()
        self._files: dict[str, None] = {}
        self._sizes: dict[str, int] | None = None

    def _error(self, rel: str, exc: OSError) -> OutputWriteError:
        return OutputWriteError(f"{self.url}/{rel}: cannot write: {_one_line(exc)}")

    def sizes(self) -> dict[str, int]:
        """Name -> size of the objects directly under the prefix."""
        if self._sizes is None:
            self.fs.invalidate_cache(self.path)
            try:
                listing = self.fs.ls(self.path, detail=True)
            except FileNotFoundError:
                listing = []
            self._sizes = {posixpath.basename(e["name"].rstrip("/")): int(e.get("size") or 0) for e in listing if e.get("type") == "file"}
        return self._sizes

    def size(self, rel: str) -> int | None:
        return self.sizes().get(rel)

    def _read(self, rel: str) -> bytes | None:
        if rel not in self.sizes():
            return None
        return self.fs.cat_file(f"{self.path}/{rel}")

    def check(self) -> None:
        """Refuse a prefix trajprep does not own (objects but no ledger, or another kind's ledger)."""
        text = self._read(LEDGER)
        if text is None:
            foreign = sorted(n for n in self.sizes() if not n.startswith(TMP_PREFIX))
            if foreign:
                raise OwnershipError(f"{self.url}: not empty and not written by trajprep (no {LEDGER}; holds e.g. {foreign[0]!r}); choose a new or empty prefix")
            self._files = {}
            return
        try:
            ledger = json.loads(text)
        except ValueError:
            raise OwnershipError(f"{self.url}/{LEDGER}: unreadable ownership ledger; choose another prefix") from None
        if not isinstance(ledger, dict) or ledger.get("format") != LEDGER_FORMAT or not isinstance(ledger.get("files"), list):
            raise OwnershipError(f"{self.url}/{LEDGER}: not a trajprep ownership ledger")
        if ledger.get("kind") != "corpus":
            raise OwnershipError(f"{self.url}: a trajprep {ledger.get('kind')} directory, not a corpus; choose another prefix")
        self._files = dict.fromkeys(ledger["files"])

    def open(self) -> "RemoteDir":
        """Claim the prefix (:meth:`check`, then a ledger) and remove temporaries of a killed run."""
        self.check()
        if self.protocol not in OBJECT_STORES:
            try:
                self.fs.makedirs(self.path, exist_ok=True)
            except OSError as exc:
                raise self._error("", exc) from None
        self.remove_temporaries([""])
        if self.size(LEDGER) is None:
            self._save_ledger()
        return self

    def read_manifest(self) -> dict:
        """``manifest.json`` of the prefix (as :func:`trajprep.corpus.export.read_manifest`)."""
        text = self._read(MANIFEST)
        if text is None:
            return {"files": {}}
        return parse_manifest(text.encode("utf-8") if isinstance(text, str) else text, f"{self.path}/{MANIFEST}")

    def _put(self, rel: str, data: bytes) -> None:
        tmp = f"{self.path}/{TMP_PREFIX}{rel}-{os.getpid()}-{os.urandom(4).hex()}"
        try:
            self.fs.pipe_file(tmp, data)
            self.fs.mv(tmp, f"{self.path}/{rel}")
        except OSError as exc:
            with contextlib.suppress(Exception):
                self.fs.rm(tmp)
            raise self._error(rel, exc) from None
        finally:
            self._sizes = None

    def _save_ledger(self) -> None:
        ledger = {"format": LEDGER_FORMAT, "kind": "corpus", "files": sorted(self._files)}
        self._put(LEDGER, (json.dumps(ledger, indent=1) + "\n").encode())

    def owns(self, rel: str) -> bool:
        return rel in self._files

    def claim_all(self, names: Sequence[str]) -> None:
        """Enter ``names`` in the ledger before they are written; refuse one that exists and is not ours."""
        new = [n for n in names if n not in self._files]
        for n in new:
            if self.size(n) is not None:
                raise OwnershipError(f"{self.url}/{n}: exists and was not written by trajprep (not in {LEDGER}); move it away, trajprep will not overwrite it")
        if new:
            self._files.update(dict.fromkeys(new))
            self._save_ledger()

    def claim(self, rel: str) -> None:
        self.claim_all([rel])

    def write_text(self, rel: str, text: str) -> str:
        self.claim(rel)
        self._put(rel, text.encode("utf-8"))
        return f"{self.url}/{rel}"

    def remove(self, rel: str) -> None:
        """Delete an object trajprep wrote (and drop it from the ledger); never any other."""
        if rel not in self._files:
            raise OwnershipError(f"{self.url}/{rel}: not written by trajprep; not removing it")
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm(f"{self.path}/{rel}")
        self._sizes = None
        del self._files[rel]
        self._save_ledger()

    def settle(self, keep: Iterable[str], prune: bool) -> Others:
        """As :meth:`trajprep.outputs.OutputDir.settle`: the objects of other selections kept, or removed with ``prune``."""
        keep = set(keep)
        present = self.sizes()
        others = tuple(sorted(r for r in self._files if r not in keep and r in present))
        if not prune:
            return Others(kept=others)
        for rel in sorted(set(self._files) - keep):
            self.remove(rel)
        return Others(removed=others)

    def remove_temporaries(self, names: Sequence[str]) -> None:
        """Temporary objects (our prefix) of the files ``names`` ("" : all of them)."""
        prefixes = tuple(TMP_PREFIX + n for n in names)
        stale = [n for n in self.sizes() if n.startswith(prefixes)]
        for n in stale:
            with contextlib.suppress(FileNotFoundError):
                self.fs.rm(f"{self.path}/{n}")
        if stale:
            self._sizes = None

    def sha256(self, rel: str) -> str:
        digest = hashlib.sha256()
        with self.dest.open(rel) as handle:
            while block := handle.read(8 << 20):
                digest.update(block)
        return digest.hexdigest()


class DaskExporter(Exporter):
    """:class:`~trajprep.corpus.export.Exporter` whose files are written by the tasks of a Dask
    cluster, one per shard (see the module docstring); the same files, manifest and card.

    ``scheduler``: the scheduler's address (connected on first use, closed by :meth:`close`) or a
    connected ``distributed.Client`` (left open). ``out``: a directory the workers share, or a URL.
    """

    def __init__(
        self, store: TrackStore, out: str | os.PathLike[str], options: ExportOptions, scheduler: "str | Client | None" = None,
        storage_options: Mapping[str, object] | None = None, retries: int = RETRIES,
    ) -> None:
        remote = is_url(out)
        super().__init__(store, Path(out), options)
        if options.format == "parquet" and (options.shards or 1) > 1 and options.whole_digest:
            raise ClusterError(_PARQUET_SHARDS.format(name="parquet files", count=options.shards))
        self.retries = retries
        self._scheduler = scheduler
        self._client: Client | None = None if scheduler is None or isinstance(scheduler, str) else scheduler
        self._owns_client = self._client is None
        if remote:
            try:
                self._remote: RemoteDir | None = RemoteDir(str(out), storage_options_for(str(out), storage_options))
            except (ImportError, ValueError) as exc:  # fsspec or the protocol's package missing, an unknown protocol
                raise ClusterError(f"{out}: {_one_line(exc)} (a URL output needs fsspec and its protocol's package: pip install 'trajprep[cluster]')") from None
            self.dest = self._remote.dest
            self.manifest = {"files": {}}  # read in export()
        else:
            if storage_options:
                raise ClusterError("--storage-option applies to a URL output (--out s3://...)")
            self._remote = None
            self.dest = Destination(str(self.out.absolute()))

    # ------------------------------------------------------------------ connection

    @property
    def client(self) -> "Client":
        if self._client is None:
            self._client = connect(self._scheduler if isinstance(self._scheduler, str) else None)
        return self._client

    def close(self) -> None:
        """Close the connection this exporter opened (a client it was given stays open)."""
        if self._client is not None and self._owns_client:
            self._client.close()
            self._client = None

    def __enter__(self) -> "DaskExporter":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------ export

    def export(self, phases: Sequence[PhaseSpec], progress: Progress | None = None) -> list[FileResult]:
        """Write every variant of every phase on the cluster (skipping finished files)."""
        if self._remote is None:
            return super().export(phases, progress)
        progress = progress or NoProgress()
        remote = self._remote
        if self.options.dry_run:
            remote.check()
            self.manifest = remote.read_manifest()
            return [r for spec in phases for r in self._export_phase(spec, progress)]
        with OutputDir(self.store.root, "store", shared=True), ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajprep-verify") as verifier:
            remote.open()
            self.manifest = remote.read_manifest()
            self._out = remote  # type: ignore[assignment]  # what the Exporter's manifest and card writes use
            self._verifier = verifier
            try:
                results = self._export_phases(phases, progress)
                if self.options.trainer_config and self.options.chat is None:
                    self.notes.append("no trainer config (lmtraj-config-*.json) for a URL output: the paper's trainer reads local files")
                self._settle_others(results.values())
                self._write_manifest()
            finally:
                self._out = None
        return list(results.values())

    # the Exporter's checks of finished files, through fsspec for a URL

    def _finished(self, name: str, size: object) -> bool:
        if self._remote is None:
            return super()._finished(name, size)
        if self._out is not None and not self._out.owns(name):
            return False
        return self._remote.size(name) == size

    def _digest(self, name: str) -> str | list[str]:
        if self._remote is None:
            return super()._digest(name)
        entry = self.manifest["files"][name]
        if "shards" in entry:
            return [self._remote.sha256(s["name"]) for s in entry["shards"]]
        return self._remote.sha256(name)

    def _forget_replaced(self, name: str, kept: set[str]) -> None:
        if self._remote is None:
            return super()._forget_replaced(name, kept)
        entry = self.manifest["files"].get(name)
        if not entry:
            return
        for file in [s["name"] for s in entry["shards"]] if "shards" in entry else [name]:
            if file not in kept and self._remote.owns(file) and self._remote.size(file) is not None:
                self._remote.remove(file)

    def _job(self, spec: PhaseSpec, caption_texts: Sequence[str] | None) -> PhaseJob:
        o = self.options
        captions = None if caption_texts is None else tuple(caption_texts)
        store = str(self.store.root.resolve())
        token = hashlib.sha256(json.dumps({
            "store": store, "inputs": self._store_inputs(spec.parts), "parts": [p.describe() for p in spec.parts], "train": spec.train,
            "window": asdict(o.window), "profile": o.profile, "tasks": o.tasks.describe(), "captions": captions,
        }, sort_keys=True, default=str).encode()).hexdigest()
        return PhaseJob(store, spec.fold, spec.phase, spec.train, tuple(spec.parts), o.window, o.profile, o.tasks, captions, token, o.chat)

    def _export_phase(self, spec: PhaseSpec, progress: Progress) -> list[FileResult]:
        """One fold and phase: finished files skipped (as the local engine), the others on the cluster."""
        if self.options.dry_run:
            return super()._export_phase(spec, progress)  # the plan is the local engine's (nothing is written)
        plan = self._plan_phase(spec)
        results = dict(plan.results)
        if plan.todo:
            for f in self._write_on_cluster(spec, plan.todo, plan.names, plan.keys, plan.caption_texts, progress):
                results[f.variant] = f.result
        return [results[v] for v in self.options.variants]

    def _write_on_cluster(self, spec: PhaseSpec, todo: list[Variant], names: dict[Variant, str], keys: dict[Variant, str],
                          caption_texts: Sequence[str] | None, progress: Progress) -> list[Any]:
        distributed = _distributed()
        client = self.client
        o = self.options
        job = self._job(spec, caption_texts)
        free = None if self._remote is not None or not o.space_check else free_bytes(self.out)
        plans: dict[str, FilePlan] = self._gather(client.submit(
            plan_task, job, tuple(v.name for v in todo), o.compress, free, o.shard_bytes is not None, o.format,
            key=f"trajprep-plan-{spec.fold}-{spec.phase}-{uuid.uuid4().hex[:8]}", pure=False, retries=self.retries, priority=1 << 20,
        ), f"{spec.fold} {spec.phase}")
        if free is not None and sum(p.records for p in plans.values()) * RECORD_BYTES_BOUND >= free:
            self._check_space({names[v]: int(plans[v.name].estimate or 0) for v in todo})  # as the local engine: before writing
        sharded = o.shards is not None or o.shard_bytes is not None
        files: list[_File] = []
        t0 = time.perf_counter()
        for v in todo:
            plan = plans[v.name]
            count = o.shards or 1
            if o.shard_bytes is not None:
                count = max(1, -(-int(plan.estimate or 0) // o.shard_bytes))
            shard_files = [shard_name(names[v], i, count) if sharded else names[v] for i in range(count)]
            segments = [shard_segments(plan.blocks, i, count) for i in range(count)]
            if count > 1 and o.format == "parquet" and o.whole_digest:
                raise ClusterError(_PARQUET_SHARDS.format(name=names[v], count=count))
            whole = hashlib.sha256() if count > 1 and wants_whole_digest(o) else None
            files.append(_File(v, names[v], keys[v], plan, shard_files, segments, sharded, t0, [None] * count, whole))
        for f in files:  # in the ledger before any worker writes (a foreign file of that name is refused here)
            if self._remote is not None:
                self._remote.claim_all(f.files)
            else:
                for file in f.files:
                    self._out.claim(file)
        progress.add_total(sum(f.plan.records for f in files))
        futures: dict[Any, tuple[_File, int]] = {}
        order = 0
        for f in files:
            for i, (file, segs) in enumerate(zip(f.files, f.segments)):
                future = client.submit(
                    write_shard, job, f.variant.name, segs, file, self.dest, o.compress, o.format, o.content_digest,
                    key=f"trajprep-shard-{file}-{uuid.uuid4().hex[:8]}", pure=False, retries=self.retries, priority=-order,
                )
                futures[future] = (f, i)
                order += 1
        try:
            for future in distributed.as_completed(list(futures), loop=client.loop):
                f, i = futures[future]
                result: ShardResult = self._gather(future, f.files[i])
                f.arrived(i, result, self.dest, o.compress)
                progress.update(result.records)
                for g in files:
                    if g.ready():
                        self._finish(spec, g)
            for g in files:
                for read in g.reads:
                    read.result()
                if not g.finished:
                    self._finish(spec, g)
        except BaseException:
            with contextlib.suppress(Exception):  # (the connection may be what failed)
                client.cancel(list(futures))
            raise
        finally:
            for f in files:
                f.close()
            self._remove_temporaries([file for f in files for file in f.files])
        return files

    def _gather(self, future: Any, what: str) -> Any:
        """A task's result; a task that killed its workers or was cancelled becomes a :class:`ClusterError`."""
        from distributed import KilledWorker

        try:
            return future.result()
        except KilledWorker as exc:
            raise ClusterError(f"{what}: the task killed the workers that ran it ({_one_line(exc)}); see the workers' logs") from None
        except CancelledError:
            raise ClusterError(f"{what}: the task was cancelled (the scheduler restarted, or the connection to it was lost)") from None

    def _finish(self, spec: PhaseSpec, f: _File) -> None:
        """Record a file whose shards are all in place: the manifest entry the local engine writes."""
        for read in f.reads:
            read.result()  # a shard read back differently raises here
        shards: list[ShardResult] = [r for r in f.results if r is not None]
        counts = {kind: 0 for kind in f.plan.task_names}
        for segs in f.segments:
            for kind, t0, t1 in segs:
                counts[kind] += f.plan.per_target[f.plan.task_names.index(kind)] * (t1 - t0)
        whole = whole_content_sha256([r.content_sha256 for r in shards], f.whole)
        self._forget_replaced(f.name, set(f.files))
        v = f.variant
        o = self.options
        total = sum(counts.values())
        self.manifest["files"][f.name] = {
            "fold": spec.fold,
            "phase": spec.phase,
            "variant": v.name,
            "units": v.units,
            "multimodal": v.multimodal,
            "context": v.context,
            "compress": o.compress,
            "format": o.format,
            "profile": o.profile if v.multimodal else None,
            "augmentations": f.plan.augmentations,
            "targets": f.plan.targets,
            "records": counts,
            "total_records": total,
            "bytes": sum(r.bytes for r in shards),
            "sha256": None if f.sharded else shards[0].sha256,
            "content_bytes": sum(r.content_bytes for r in shards),
            "content_sha256": whole,
            "parts": [p.describe() for p in spec.parts],
            "key": f.key,
            **chat_entry(o),
        }
        if f.sharded:
            self.manifest["files"][f.name]["shards"] = [
                {"name": r.name, "records": r.records, "bytes": r.bytes, "sha256": r.sha256, "content_bytes": r.content_bytes, "content_sha256": r.content_sha256}
                for r in shards
            ]
        self._write_manifest()
        f.finished = True
        f.result = FileResult(f.name, False, total, self.manifest["files"][f.name]["bytes"], time.perf_counter() - f.started)

    def _remove_temporaries(self, files: Sequence[str]) -> None:
        """Temporary files that workers which died mid-shard left beside these files' names."""
        if self._remote is not None:
            self._remote.remove_temporaries(files)
            return
        prefixes = tuple(f"{TMP_PREFIX}{name}-" for name in files)
        with contextlib.suppress(OSError):
            for p in self.out.iterdir():
                if p.name.startswith(prefixes) and p.is_file():
                    with contextlib.suppress(FileNotFoundError):
                        p.unlink()


@contextlib.contextmanager
def open_exporter(
    engine: str, store: TrackStore, out: str | os.PathLike[str], options: ExportOptions, scheduler: str | None = None,
    storage_options: Mapping[str, object] | None = None,
) -> Iterator[Exporter]:
    """The exporter of ``engine`` (``local``: :class:`Exporter`; ``dask``: :class:`DaskExporter`),
    closed on exit; refuses options that do not go together (:func:`engine_problem`)."""
    problem = engine_problem(engine, scheduler, out, options.jobs)
    if problem is not None:
        raise ClusterError(problem)
    if engine == "local":
        if storage_options:
            raise ClusterError("--storage-option applies to a URL output, which needs --engine dask")
        yield Exporter(store, Path(out), options)
        return
    if not options.dry_run:
        _distributed()  # before anything is written
    with DaskExporter(store, out, options, scheduler, storage_options) as exporter:
        yield exporter
