"""Streaming a corpus file: chunks of targets, built in order by one or more processes, written atomically.

- :func:`plan_chunks` cuts a file into chunks of about :data:`CHUNK_BYTES` (memory stays bounded by a
  few chunks whatever the corpus size).
- :class:`InlineRunner` builds chunks in this process; :class:`PoolRunner` in ``jobs`` worker
  processes. A worker writes each chunk straight into a shared-memory slot (pipes are far slower than
  the kernel here). A compressed file's worker also compresses its chunk, as one independent zstd
  frame or gzip member (:func:`compress_frame`), into the second half of the slot. The parent takes
  the slots in chunk order: it hashes each one and either writes it at its offset in the output
  file (plain files: with O_DIRECT in whole blocks, on :data:`DIRECT_WRITERS` threads, where the
  filesystem takes it, see :func:`_write_direct`; else handed back to a worker to ``pwrite``), or
  appends its frame. A slot is reused once written, so at most
  ``2 * jobs + DIRECT_WRITERS`` chunks are in memory.
- **Compressed files are frames, one per chunk.** Concatenated zstd frames (RFC 8878 section 3.1)
  and gzip members (RFC 1952 section 2.2) are one valid file whose content is the frames' contents
  in order; every decompressor (``zstd -d``, ``gzip -d``, Python's ``gzip``, ``zstandard``'s
  readers, ``datasets``) reads them all. A frame depends only on its chunk's bytes, and the chunks
  only on :data:`CHUNK_BYTES` (never on the runner, ``--jobs`` or the engine), so the file's bytes
  do not depend on who compressed which frame.
- :class:`FileSink` owns the output: a temporary file beside the target (through the output
  directory's :meth:`~trajprep.outputs.OutputDir.atomic`: ownership, fsync, rename, directory fsync),
  sha256 of the file and of the uncompressed content, optional zstd or gzip.
"""

from __future__ import annotations

import contextlib
import errno
import gzip
import hashlib
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from trajprep.corpus.assemble import ChunkAssembler, FileContext
from trajprep.corpus.chat import CHAT_FORMATS, chat_filename
from trajprep.errors import TrajprepError
from trajprep.outputs import OutputDir

# Aim per chunk (a chunk is whole targets), for every runner and engine: a compressed file has one
# frame per chunk, so its bytes depend on this (and on nothing else of how it was built). Small
# enough that building and writing overlap in-process (see InlineRunner).
CHUNK_BYTES = 16 << 20
INLINE_CACHE_BYTES = 192 << 20
INLINE_BUFFERS = 3                # output buffers in flight in-process (building, hashing, writing)
INLINE_FRAME_BUFFERS = 5          # compressed: also the chunks being compressed on the helper threads
INLINE_COMPRESSORS = 2            # threads compressing frames in-process (zstd and zlib release the GIL)
INLINE_BUFFER_BYTES = 24 << 20    # each holds a whole chunk, usually
SLOT_BYTES = 40 << 20           # one shared-memory slot; a larger chunk overflows through the pipe
FRAME_BYTES = 16 << 20          # after it, room for the chunk's compressed frame (a larger one: the pipe)
RECORD_BYTES_ESTIMATE = 2048    # a forecast line with 5 pedestrians in metres is ~1.8 kB
COMPRESSORS: dict[str, str] = {"zstd": ".zst", "gzip": ".gz"}
ZSTD_LEVEL = 3
GZIP_LEVEL = 6
# Durable files are fsynced before their rename. Flushing every so many bytes on a helper thread
# while the file is still being built keeps the disk busy beside the CPU, so the final fsync only
# waits for the last part (without it the eth train export waited ~15 s for 10.8 GB at the end).
FLUSH_BYTES = 64 << 20
# Plain files built by worker processes are written with O_DIRECT where the filesystem takes it:
# the page-cache copy of a buffered write cost ~1 s of CPU per GB here (10 s of the eth train
# export's 33 s, on a 2-core machine). Direct writes need block-aligned offsets, sizes and memory.
DIRECT_ALIGN = 4096
# threads of the parent writing direct (each write holds a slot): the eth train export took 16.4,
# 16.6 and 15.7 s (medians of three alternating rounds) with 2, 4 and 8 of them, within this disk's
# drift; 4 keeps the memory of 8 slots
DIRECT_WRITERS = 4


class ExportError(TrajprepError):
    """An export could not be completed (bad option, worker failure)."""


@dataclass(frozen=True)
class Chunk:
    """Targets ``start:stop`` of records of type ``kind`` of the file ``key``."""

    key: str
    kind: str
    start: int
    stop: int
    records: int
    # the first part of a chunk of the file's plan that the next chunk ends (a phase in segments:
    # trajprep.corpus.segmented): a compressed file makes one frame of both, as of the whole chunk
    joined: bool = False


def plan_chunks(
    key: str, ctx: FileContext, chunk_bytes: int | None = None, segments: Sequence[tuple[str, int, int]] | None = None
) -> list[Chunk]:
    """The chunks of one file (or of the ``segments`` of a shard: (type, first target, stop target))
    in file order: every type's targets, cut into ~``chunk_bytes`` (default :data:`CHUNK_BYTES`)
    pieces. Every runner and engine writes a file in these chunks (a compressed file: one frame each)."""
    chunk_bytes = CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    chunks = []
    for kind, t0, t1 in segments if segments is not None else [(k, 0, ctx.num_targets) for k in ctx.task_names]:
        per_target = ctx.records_per_target(kind)
        step = max(1, chunk_bytes // (per_target * RECORD_BYTES_ESTIMATE))
        for s in range(t0, t1, step):
            e = min(s + step, t1)
            chunks.append(Chunk(key, kind, s, e, (e - s) * per_target))
    return chunks


# --------------------------------------------------------------------------- sink


def compressed_layout(codec: str | None) -> list | None:
    """What a compressed file's bytes depend on besides its content (part of an export's file key:
    a file written another way, e.g. as one stream before frames, is rebuilt rather than kept).

    >>> compressed_layout("zstd"), compressed_layout(None)
    (['zstd', 'frame per chunk', 16777216, 3], None)
    """
    if codec is None:
        return None
    return [codec, "frame per chunk", CHUNK_BYTES, ZSTD_LEVEL if codec == "zstd" else GZIP_LEVEL]


def compress_frame(data, codec: str) -> bytes:
    """``data`` as one complete zstd frame or gzip member: concatenated in order, frames make a
    valid compressed file of the whole content. The same ``data`` always gives the same bytes
    (zstd level :data:`ZSTD_LEVEL`, one thread, the content size in the header; gzip level
    :data:`GZIP_LEVEL`, mtime 0, no name). Safe to call on several threads or processes at once.

    >>> import gzip, zstandard
    >>> frames = compress_frame(b"a\\n", "zstd") + compress_frame(b"b\\n", "zstd")
    >>> zstandard.ZstdDecompressor().decompressobj(read_across_frames=True).decompress(frames)
    b'a\\nb\\n'
    >>> gzip.decompress(compress_frame(b"a\\n", "gzip") + compress_frame(b"b\\n", "gzip"))
    b'a\\nb\\n'
    """
    if codec == "zstd":
        import zstandard

        # a compressor per frame: one must not be used by two threads at once, and making one is ~10 us
        return zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True).compress(data)
    if codec == "gzip":
        return gzip.compress(data, GZIP_LEVEL, mtime=0)
    raise ExportError(f"unknown compression {codec!r}; choose from {', '.join(COMPRESSORS)}")


@dataclass(frozen=True)
class FileStats:
    bytes: int            # size of the file as written
    sha256: str           # of the file as written
    content_bytes: int    # uncompressed
    content_sha256: str | None   # of the uncompressed lines (None: a compressed file without --content-digest)


class FileSink:
    """One output file, written atomically (temporary file + rename), hashed, optionally compressed.

    Content goes in through :meth:`write` (compressed here, one frame per call), or — plain files
    only — by someone else writing the bytes at the offset :meth:`absorb` returns (``pwrite`` into
    :attr:`path`), or — compressed files — as frames someone else compressed (:meth:`write_frame`).
    """

    def __init__(
        self, out: OutputDir, name: str, compress: str | None = None, whole: "hashlib._Hash | None" = None, content_digest: bool = True
    ) -> None:
        """``whole``: a hash that also gets the content (of a file written in shards, across them).
        ``content_digest`` False: a compressed file's content is not hashed (a plain file's always is:
        it is the file's sha256)."""
        if compress is not None and compress not in COMPRESSORS:
            raise ExportError(f"unknown compression {compress!r}; choose from {', '.join(COMPRESSORS)}")
        self.target = out.root / name
        self.compress = compress
        self._atomic = out.atomic(name)
        self._content = hashlib.sha256() if compress is None or content_digest else None
        self._whole = whole
        self._content_size = 0
        self._file = hashlib.sha256()     # of the frames as written (compressed files)
        self._file_size = 0
        self._frames = 0
        self.stats: FileStats | None = None
        self._unflushed = 0
        self._flusher: ThreadPoolExecutor | None = None
        self._flush: Future | None = None

    @property
    def plain(self) -> bool:
        return self.compress is None

    def __enter__(self) -> "FileSink":
        self.path = self._atomic.__enter__()
        # "r+b", not "wb": the temporary file exists (empty), and truncating it on open makes ext4
        # (auto_da_alloc) start writing the whole file back to disk when it is closed
        self._handle = open(self.path, "r+b")
        return self

    def _written(self, nbytes: int) -> None:
        """Start an fdatasync on the helper thread every :data:`FLUSH_BYTES` (one at a time)."""
        self._unflushed += nbytes
        if self._unflushed >= FLUSH_BYTES and (self._flush is None or self._flush.done()):
            if self._flush is not None:
                self._flush.result()  # an I/O error of the last flush surfaces here
            self._unflushed = 0
            if self._flusher is None:
                self._flusher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajprep-flush")
            self._flush = self._flusher.submit(os.fdatasync, self._handle.fileno())

    def _hash_content(self, view: memoryview) -> None:
        if self._content is not None:
            self._content.update(view)
        if self._whole is not None:
            self._whole.update(view)
        self._content_size += view.nbytes

    def absorb(self, data, flush: bool = True) -> int:
        """Hash the next bytes of a plain file that the caller writes itself; returns their offset.
        ``flush`` False: the caller writes them past the page cache (O_DIRECT), nothing to flush early."""
        if not self.plain:
            raise ExportError("only plain files are written by offset")
        view = memoryview(data)
        offset = self._content_size
        self._hash_content(view)
        if flush:
            self._written(view.nbytes)
        return offset

    def write_at(self, data, offset: int) -> None:
        """Plain files: ``pwrite`` bytes (already passed to :meth:`absorb`) at ``offset``."""
        if not self.plain:
            raise ExportError("only plain files are written by offset")
        view = memoryview(data)
        fd = self._handle.fileno()
        done = 0
        while done < view.nbytes:
            done += os.pwrite(fd, view[done:], offset + done)

    def write_frame(self, content: Sequence, frame) -> None:
        """Compressed files: append ``frame`` (:func:`compress_frame` of the concatenated ``content``
        buffers, compressed elsewhere), hashing the content and the frame in file order."""
        if self.plain:
            raise ExportError("a plain file has no frames")
        for part in content:
            self._hash_content(memoryview(part))  # (counted, and hashed where asked)
        view = memoryview(frame)
        self._file.update(view)
        self._handle.write(view)
        self._file_size += view.nbytes
        self._frames += 1
        self._written(view.nbytes)

    def write(self, data) -> None:
        """Hash and write the next bytes: a plain file's, or (compressed) one frame of them."""
        view = memoryview(data)
        if self.plain:
            offset = self.absorb(view)
            self._handle.seek(offset)
            self._handle.write(view)
            return
        self.write_frame([view], compress_frame(view, self.compress))

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        try:
            if exc_type is None and not self.plain and self._frames == 0:
                self.write(b"")  # an empty file is still one (empty) frame: a valid .zst / .gz
            if self._flusher is not None:
                self._flusher.shutdown(wait=True)
                if self._flush is not None and exc_type is None:
                    self._flush.result()
            self._handle.close()
        finally:
            if exc_type is None:
                content = (self._content_size, self._content.hexdigest() if self._content is not None else None)
                size = os.path.getsize(self.path)
                if self.plain:
                    if size != self._content_size:
                        raise ExportError(f"{self.target}: {size} bytes on disk, {self._content_size} produced")
                    self.stats = FileStats(size, content[1], *content)
                else:
                    if size != self._file_size:
                        raise ExportError(f"{self.target}: {size} bytes on disk, {self._file_size} written")
                    self.stats = FileStats(self._file_size, self._file.hexdigest(), *content)
            self._atomic.__exit__(exc_type, exc, tb)


# --------------------------------------------------------------------------- runners


class InlineRunner:
    """Builds and writes every chunk in this process, on three threads (four and more compressed).

    The calling thread makes each chunk's pieces (numpy) and copies them out (the compiled loop) into
    one of :data:`INLINE_BUFFERS` reused buffers, while one helper thread hashes the previous
    buffers in order and another ``pwrite``s them at their offsets. A compressed file: each chunk
    (in one buffer, whole) is compressed into its frame by one of :data:`INLINE_COMPRESSORS`
    threads, and the hashing thread appends the frames in order. The compiled loop, hashlib, zstd,
    zlib and file writes all release the GIL, so they overlap on two cores; reusing the buffers
    spares the page faults of fresh memory.
    """

    def __init__(self, contexts: dict[str, FileContext]) -> None:
        self._contexts = contexts
        self._assembler = ChunkAssembler(cache_bytes=INLINE_CACHE_BYTES)
        self._buffers: list[np.ndarray] = []

    def _buffer(self, index: int, at_least: int = 0) -> np.ndarray:
        while len(self._buffers) <= index:
            self._buffers.append(np.empty(0, dtype=np.uint8))
        if self._buffers[index].shape[0] < max(at_least, INLINE_BUFFER_BYTES):
            self._buffers[index] = np.empty(max(at_least, INLINE_BUFFER_BYTES), dtype=np.uint8)
        return self._buffers[index]

    def run(self, chunks: Sequence[Chunk], sink: FileSink) -> Iterator[Chunk]:
        """Write ``chunks`` into ``sink`` in order, yielding each chunk once written."""
        codec = None if sink.plain else getattr(sink, "compress", None)  # (a ParquetSink takes lines)
        if codec is not None:
            yield from self._run_framed(chunks, sink, codec)
            return
        kernel = self._assembler.kernel
        free = list(range(INLINE_BUFFERS))
        parts: deque[tuple[Chunk | None, list[Future], int]] = deque()  # oldest first
        offset = 0

        def finish_oldest() -> Chunk | None:
            chunk, futures, index = parts.popleft()
            for f in futures:
                f.result()
            free.append(index)
            return chunk

        # single-threaded executors keep the hashing (and a parquet sink's lines) in order
        with ThreadPoolExecutor(max_workers=1) as hasher, ThreadPoolExecutor(max_workers=1) as writer:
            for chunk in chunks:
                pieces = self._assembler.pieces(self._contexts[chunk.key], chunk.kind, chunk.start, chunk.stop)
                row, room = 0, 0
                while True:
                    if not free:
                        done = finish_oldest()
                        if done is not None:
                            yield done
                    index = free.pop(0)
                    buffer = self._buffer(index, room)
                    next_row, size = kernel.write_into(pieces, buffer, row)
                    if next_row == row and row < pieces.rows:  # one row longer than the buffer
                        free.insert(0, index)
                        room = 4 * buffer.shape[0]
                        continue
                    view = buffer[:size]
                    if sink.plain:
                        futures = [hasher.submit(sink.absorb, view), writer.submit(sink.write_at, view, offset)]
                    else:
                        futures = [hasher.submit(sink.write, view)]
                    offset += size
                    row, room = next_row, 0
                    last = row >= pieces.rows
                    parts.append((chunk if last else None, futures, index))
                    if last:
                        break
            while parts:
                done = finish_oldest()
                if done is not None:
                    yield done

    def _run_framed(self, chunks: Sequence[Chunk], sink: FileSink, codec: str) -> Iterator[Chunk]:
        """A compressed file: one frame per chunk, compressed on helper threads, appended in order
        (a ``joined`` chunk's bytes wait for the chunk that ends it: one frame of both)."""
        kernel = self._assembler.kernel
        free = list(range(INLINE_FRAME_BUFFERS))
        parts: deque[tuple[list[Chunk], Future, int]] = deque()  # oldest first
        carry: list[np.ndarray] = []
        carried: list[Chunk] = []

        def finish_oldest() -> list[Chunk]:
            done, future, index = parts.popleft()
            future.result()
            free.append(index)
            return done

        def append(content: Sequence, frame: Future) -> None:
            sink.write_frame(content, frame.result())

        with ThreadPoolExecutor(max_workers=INLINE_COMPRESSORS) as compressor, ThreadPoolExecutor(max_workers=1) as hasher:
            for chunk in chunks:
                pieces = self._assembler.pieces(self._contexts[chunk.key], chunk.kind, chunk.start, chunk.stop)
                if chunk.joined:
                    carry.append(kernel.to_array(pieces))
                    carried.append(chunk)
                    continue
                if not free:
                    yield from finish_oldest()
                index = free.pop(0)
                buffer = self._buffer(index)
                row, size = kernel.write_into(pieces, buffer, 0)
                content = buffer[:size]
                if row < pieces.rows:  # the chunk is longer than the buffer: its frame must still be the whole chunk
                    content = np.concatenate([content, kernel.to_array(pieces, row)])
                if carry:
                    content = np.concatenate([*carry, content])
                    carry = []
                frame = compressor.submit(compress_frame, content, codec)
                parts.append(([*carried, chunk], hasher.submit(append, [content], frame), index))
                carried = []
            if carried:
                raise ExportError(f"{sink.target}: the chunk plan ends inside a chunk (targets {carried[0].start}:{carried[-1].stop})")
            while parts:
                yield from finish_oldest()

    def forget(self) -> None:
        """Drop the coordinates kept of the contexts' chunks (a segmented phase replaces its contexts)."""
        self._assembler.forget()

    def close(self, abort: bool = False) -> None:
        self._buffers.clear()


@dataclass
class _WorkerState:
    """What a pool worker holds: the files' contexts (inherited at fork), its slots, its assembler."""

    contexts: dict[str, FileContext]
    slots: list  # of multiprocessing.shared_memory.SharedMemory
    assembler: ChunkAssembler


# Process-local state of a pool worker, set once by the pool initializer (the multiprocessing
# idiom; the parent process never sets it).
_WORKER: list[_WorkerState] = []


# A worker inherits the parent's signal handlers at fork (trajprep.cli raises Terminated on SIGTERM,
# Ctrl-C reaches the whole process group): stopped by its parent (Pool.terminate sends SIGTERM), a
# worker must die quietly, not print a traceback beside the parent's one-line error. The parent
# blocks these signals while it forks (PoolRunner), so none lands before the worker has reset them.
_WORKER_SIGNALS = ("SIGTERM", "SIGINT")


def _init_worker(contexts: dict[str, FileContext], slot_names: list[str], assembler: ChunkAssembler) -> None:
    import signal
    from multiprocessing import shared_memory

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the pool on Ctrl-C
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {getattr(signal, n) for n in _WORKER_SIGNALS})
    slots = [shared_memory.SharedMemory(name=n) for n in slot_names]
    _WORKER.append(_WorkerState(contexts, slots, assembler))


def _build_chunk(chunk: Chunk, slot: int, codec: str | None = None) -> tuple[int, int, bytes, int, bytes]:
    """In a worker: write the chunk into shared slot ``slot`` and, for a compressed file, its frame
    after :data:`SLOT_BYTES`; returns (slot, bytes in slot, overflow bytes, frame bytes in slot,
    frame overflow: the whole frame where it did not fit)."""
    state = _WORKER[0]
    assembler = state.assembler
    pieces = assembler.pieces(state.contexts[chunk.key], chunk.kind, chunk.start, chunk.stop)
    buf = state.slots[slot].buf
    buffer = np.frombuffer(buf, dtype=np.uint8, count=SLOT_BYTES)
    row, written = assembler.kernel.write_into(pieces, buffer, 0)
    overflow = assembler.kernel.to_array(pieces, row).tobytes() if row < pieces.rows else b""
    framed, frame_overflow = 0, b""
    if codec is not None:
        frame = compress_frame(buffer[:written] if not overflow else buffer[:written].tobytes() + overflow, codec)
        if len(frame) <= FRAME_BYTES:
            buf[SLOT_BYTES : SLOT_BYTES + len(frame)] = frame
            framed = len(frame)
        else:
            frame_overflow = frame
    del buffer  # release the exported buffer before returning
    return slot, written, overflow, framed, frame_overflow


def _write_slot(slot: int, size: int, path: str, offset: int) -> int:
    """In a worker: ``pwrite`` the first ``size`` bytes of a slot at ``offset`` of ``path``."""
    view = _WORKER[0].slots[slot].buf[:size]
    try:
        fd = os.open(path, os.O_WRONLY)
        try:
            done = 0
            while done < size:
                done += os.pwrite(fd, view[done:], offset + done)
        finally:
            os.close(fd)
    finally:
        view.release()
    return slot


def _write_direct(fd: int, fallback: str, staging: "queue.SimpleQueue", head: bytes, source: memoryview, length: int, offset: int) -> None:
    """On a writer thread: ``pwrite`` to the O_DIRECT ``fd`` ``length`` bytes (a multiple of
    :data:`DIRECT_ALIGN`) at the aligned ``offset``: ``head`` (the end of the previous chunks that
    did not fill a block), then the first bytes of ``source`` (a slot). They go through an aligned
    staging buffer taken from ``staging`` (a 16 MiB memory copy costs far less than the page cache's)."""
    import mmap

    buffer = staging.get() if not staging.empty() else mmap.mmap(-1, SLOT_BYTES + DIRECT_ALIGN)  # page-aligned
    if len(buffer) < length:
        buffer = mmap.mmap(-1, length)
    view = memoryview(buffer)
    try:
        view[: len(head)] = head
        # numpy's copy releases the GIL (a memoryview's holds it ~3 ms per chunk, while the parent's
        # thread waits to hash the next one)
        np.copyto(np.frombuffer(buffer, np.uint8, length - len(head), len(head)), np.frombuffer(source, np.uint8, length - len(head)))
        done = 0
        while done < length:
            try:
                done += os.pwrite(fd, view[done:length], offset + done)
            except OSError as exc:
                if exc.errno != errno.EINVAL:
                    raise
                # a filesystem that opens O_DIRECT but wants another alignment: the same bytes, buffered
                plain = os.open(fallback, os.O_WRONLY)
                try:
                    while done < length:
                        done += os.pwrite(plain, view[done:length], offset + done)
                finally:
                    os.close(plain)
    finally:
        view.release()
        staging.put(buffer)


class _Write:
    """A direct write in flight on a parent thread: the slot it frees (``ready``/``get`` as a pool result)."""

    def __init__(self, future: Future, slot: int, source: memoryview) -> None:
        self.future, self.slot, self.source = future, slot, source

    def ready(self) -> bool:
        return self.future.done()

    def get(self) -> int:
        try:
            self.future.result()
        finally:
            self.source.release()
        return self.slot


def takes_direct_writes(path: str | os.PathLike[str]) -> bool:
    """Whether the filesystem of ``path`` (an existing file) opens it with O_DIRECT (``TRAJPREP_NO_DIRECT=1``:
    never, the buffered writes of before)."""
    flag = getattr(os, "O_DIRECT", 0)
    if not flag or os.environ.get("TRAJPREP_NO_DIRECT") == "1":
        return False
    try:
        os.close(os.open(path, os.O_WRONLY | flag))
    except OSError:
        return False
    return True


class PoolRunner:
    """Builds (and writes plain files, compresses compressed ones) chunks in ``jobs`` forked worker processes."""

    def __init__(self, contexts: dict[str, FileContext], jobs: int) -> None:
        if jobs < 2:
            raise ExportError("PoolRunner needs at least 2 jobs (use InlineRunner)")
        # imported here: a val/test export never starts workers
        import multiprocessing
        from multiprocessing import shared_memory

        # a slot: the chunk, then its frame (untouched pages of shared memory cost nothing)
        # two per job (one being built, one waiting to be hashed), and one per direct write in flight
        self._slots = [shared_memory.SharedMemory(create=True, size=SLOT_BYTES + FRAME_BYTES) for _ in range(2 * jobs + DIRECT_WRITERS)]
        assembler = ChunkAssembler()
        assembler.kernel.warm_up()  # compile once here; the forked workers inherit the machine code
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        import signal

        # (the pool's own threads, started here, keep them blocked: a worker they fork later unblocks them too)
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {getattr(signal, n) for n in _WORKER_SIGNALS})
        try:
            self._pool = multiprocessing.get_context(method).Pool(
                jobs, initializer=_init_worker, initargs=(contexts, [s.name for s in self._slots], assembler)
            )
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        self._closed = False
        self._started: tuple[Sequence[Chunk], str | None, deque, list, Iterator[Chunk]] | None = None

    def start(self, chunks: Sequence[Chunk], codec: str | None) -> None:
        """Start building the first chunks of the next :meth:`run` (into every free slot) before it is
        called: the workers build while this process does the rest of its preparation (the space
        check). Nothing reaches the disk before :meth:`run`."""
        self._started = self._begin(chunks, codec)

    def _begin(self, chunks: Sequence[Chunk], codec: str | None) -> tuple[Sequence[Chunk], str | None, deque, list, Iterator[Chunk]]:
        """Submit the first chunks, one per slot: (chunks, codec, builds in flight, free slots, the rest)."""
        building: deque = deque()
        free = list(range(len(self._slots)))
        todo = iter(chunks)
        self._submit(building, free, todo, codec)
        return chunks, codec, building, free, todo

    def _submit(self, building: deque, free: list, todo: Iterator[Chunk], codec: str | None) -> None:
        """Hand the next chunks of ``todo`` to the workers, one per free slot."""
        while free:
            chunk = next(todo, None)
            if chunk is None:
                return
            slot = free.pop()
            building.append((chunk, self._pool.apply_async(_build_chunk, (chunk, slot, codec))))

    def run(self, chunks: Sequence[Chunk], sink: FileSink) -> Iterator[Chunk]:
        """Write ``chunks`` into ``sink`` in order, yielding each chunk once it is hashed and handed on."""
        codec = None if sink.plain else getattr(sink, "compress", None)  # (a ParquetSink takes lines)
        # plain files: direct writes where the filesystem takes them, on DIRECT_WRITERS threads here
        # (the workers only build, and the disk always has the next write queued)
        if not (sink.plain and isinstance(sink, FileSink) and takes_direct_writes(sink.path)):
            yield from self._run(chunks, sink, codec, None)
            return
        import queue

        fd = os.open(sink.path, os.O_WRONLY | os.O_DIRECT)
        writers = ThreadPoolExecutor(max_workers=DIRECT_WRITERS, thread_name_prefix="trajprep-direct")
        try:
            yield from self._run(chunks, sink, codec, (fd, writers, queue.SimpleQueue()))
        finally:
            writers.shutdown(wait=True)
            os.close(fd)

    def _run(self, chunks: Sequence[Chunk], sink: FileSink, codec: str | None, direct: tuple | None) -> Iterator[Chunk]:
        """:meth:`run`; ``direct``: (O_DIRECT fd, writer threads, staging buffers) or None."""
        started, self._started = self._started, None
        if started is not None and (started[0] is not chunks or started[1] != codec):
            for _, result in started[2]:  # started for another file: let those builds end, unused
                result.wait()
            started = None
        _, _, building, free, todo = started if started is not None else self._begin(chunks, codec)
        writing: deque = deque()

        def submit() -> None:
            self._submit(building, free, todo, codec)

        def reclaim(block: bool) -> None:
            """Free the slots of the writes done; ``block``: first wait for the oldest one."""
            if block and writing:
                free.append(writing.popleft().get())
            while writing and writing[0].ready():
                free.append(writing.popleft().get())

        try:
            yield from self._loop(submit, reclaim, building, writing, free, sink, codec, direct)
        except BaseException:
            for write in writing:  # let the direct writes in flight end before their slots go
                if isinstance(write, _Write):
                    with contextlib.suppress(BaseException):
                        write.get()
            raise

    def _loop(self, submit: Callable[[], None], reclaim: Callable[[bool], None], building: deque, writing: deque, free: list,
              sink: FileSink, codec: str | None, direct: tuple | None) -> Iterator[Chunk]:
        """Take the built slots in chunk order: write (plain; a direct write is handed to a writer
        thread first and the slot hashed beside it), append the frame (compressed) or hand the lines
        on (parquet), hashing each; free each slot once it is written."""
        if direct is not None:
            direct_fd, writers, staging = direct
        pending, aligned = b"", 0
        submit()
        while building:
            chunk, result = building.popleft()
            slot, size, overflow, framed, frame_overflow = result.get()
            buf = self._slots[slot].buf
            view = buf[:size]
            frame = buf[SLOT_BYTES : SLOT_BYTES + framed] if framed else None
            try:
                if direct:
                    length = (len(pending) + size) // DIRECT_ALIGN * DIRECT_ALIGN
                    if length >= len(pending) and length > 0:
                        # the write first, then the hash (of the same slot, beside it): the disk gets
                        # the chunk as soon as it is built
                        source = buf[:size]
                        future = writers.submit(_write_direct, direct_fd, str(sink.path), staging, pending, source, length, aligned)
                        writing.append(_Write(future, slot, source))
                        pending, aligned = bytes(view[length - len(pending) :]), aligned + length
                        sink.absorb(view, flush=False)
                    else:  # less than a block in all: nothing to write yet
                        sink.absorb(view, flush=False)
                        pending += bytes(view)
                        free.append(slot)
                    if overflow:
                        sink.absorb(overflow, flush=False)
                        pending += overflow
                        whole = len(pending) // DIRECT_ALIGN * DIRECT_ALIGN
                        if whole:  # (rare: a chunk longer than its slot) buffered, block-aligned
                            sink.write_at(pending[:whole], aligned)
                            pending, aligned = pending[whole:], aligned + whole
                elif sink.plain:
                    offset = sink.absorb(view)
                    writing.append(self._pool.apply_async(_write_slot, (slot, size, str(sink.path), offset)))
                    if overflow:
                        sink.write(overflow)
                elif codec is not None:
                    sink.write_frame([view, overflow], frame if frame is not None else frame_overflow)
                    free.append(slot)
                else:
                    sink.write(view)
                    if overflow:
                        sink.write(overflow)
                    free.append(slot)
            finally:
                view.release()
                if frame is not None:
                    frame.release()
            # wait for a write only when the workers have nothing left to build: while built chunks
            # wait here, hashing the next one beside the writes keeps several writes in flight
            reclaim(block=not free and not building)
            submit()
            yield chunk
        while writing:
            reclaim(block=True)
        if pending:  # the last partial block, buffered (the sink fsyncs the file before its rename)
            sink.write_at(pending, aligned)


    def close(self, abort: bool = False) -> None:
        if self._closed:
            return
        self._closed = True
        if abort:
            self._pool.terminate()
        else:
            self._pool.close()
        self._pool.join()
        for s in self._slots:
            s.close()
            s.unlink()


Runner = InlineRunner | PoolRunner


def make_runner(contexts: dict[str, FileContext], jobs: int) -> Runner:
    if jobs < 1:
        raise ExportError(f"--jobs must be at least 1 (got {jobs})")
    return InlineRunner(contexts) if jobs == 1 else PoolRunner(contexts, jobs)


# json: the paper's records; parquet: the same in typed columns; messages / prompt-completion: chat
# records in JSON Lines (trajprep.corpus.chat)
FORMATS: tuple[str, ...] = ("json", "parquet", *CHAT_FORMATS)


def output_name(name: str, compress: str | None, format: str = "json") -> str:
    """The file a variant's ``<...>.json`` name is written as: ``.json[.zst|.gz]``, ``.parquet``, or
    a chat form's ``.<form>.json[.zst|.gz]`` (beside the paper's files without clashing)."""
    if format == "parquet":
        return name.removesuffix(".json") + ".parquet"
    if format in CHAT_FORMATS:
        name = chat_filename(name, format)
    return name + (COMPRESSORS[compress] if compress else "")
