"""One streaming pass: how often each whitespace-delimited piece occurs in the prompts and answers.

sentencepiece's trainers first reduce the corpus to exactly this table (``SplitSentencesByWhitespace``)
and never look at sentences again, so training on the table (``input_format=tsv``) gives the model
that training on the whole text gives, with memory bounded by the number of *distinct* pieces
(~10^5) instead of the corpus (~10 GB).

Speed: ~1.5 G pieces per fold, too many for a Python ``Counter`` (~30 MB/s). :class:`CompiledTable`
counts a block of the exporter's lines in one compiled pass (:mod:`trajprep.tokenizer._jit`, ~10x the
numpy counter, so that a cold read of the file, not the counting, sets the time). Where that loop
is not available (``TRAJPREP_NO_JIT=1``, no llvmlite) or a block is not laid out exactly as the
exporter writes it, :class:`PieceTable` counts the block with a dozen numpy passes instead: every piece of at most 16 bytes is its
own exact key (two little-endian 64-bit words, NUL-padded); keys are hashed into a fixed table
whose slots remember the key that owns them, so ``np.bincount`` over the slots counts every
piece whose slot it owns; the few others (slot taken by another key, or pieces over 16 bytes) go
through ``np.unique`` / a dict. Nothing is approximate.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trajprep.errors import InputFormatError, TrajprepError
from trajprep.tokenizer.corpus import TEXT_PAD, chunk_text, compression_of, open_binary

# One block of lines. Small blocks keep numpy's ~15 temporaries (each about the block's size) in
# the allocator's reused heap and in cache: with 32 MiB blocks, page faults alone cost ~1/4 of the
# time; 2 MiB blocks count ~50% faster (measured on the synthetic corpus).
CHUNK_BYTES = 2 << 20
SPLIT_BYTES = 256 << 20       # a plain file is cut into ranges of about this size for the workers
STREAM_BLOCK_BYTES = 8 << 20  # a decompressed file goes to the workers in blocks of this size
READ_AHEAD_BYTES = 16 << 20   # asked of the kernel ahead of each block read (posix_fadvise WILLNEED)
_MASKS = np.array([(1 << (8 * i)) - 1 for i in range(8)] + [(1 << 64) - 1], dtype=np.uint64)
_C1 = np.uint64(0x9E3779B97F4A7C15)
_C2 = np.uint64(0xC2B2AE3D27D4EB4F)


@dataclass
class PieceCounts:
    """Frequencies of the whitespace-delimited pieces of every prompt and answer."""

    counts: dict[str, int]
    records: int = 0
    sentences: int = 0
    text_bytes: int = 0
    files: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def pieces(self) -> int:
        return sum(self.counts.values())


class PieceTable:
    """Exact piece counts of many text blocks (one instance per worker process)."""

    def __init__(self, bits: int = 21) -> None:
        self.bits = bits
        size = 1 << bits
        self._key1 = np.zeros(size, dtype=np.uint64)   # 0 = free slot (a piece is never empty)
        self._key2 = np.zeros(size, dtype=np.uint64)
        # Owned slots get dense ids 0, 1, …: bincount then fills a small, cache-resident array
        # instead of one as large as the table for every block.
        self._dense = np.zeros(size, dtype=np.int64)
        self._counts = np.zeros(0, dtype=np.int64)
        self._owner_slots = np.zeros(0, dtype=np.int64)
        self._overflow: Counter[bytes] = Counter()     # pieces whose slot another key owns, or > 16 bytes
        self._arange = np.arange(0, dtype=np.int32)

    def add(self, text: bytes) -> int:
        """Count the pieces of ``text`` (as :func:`chunk_text` returns it: ends in a space, then
        ``TEXT_PAD`` NULs); return how many there were."""
        n = len(text) - TEXT_PAD
        if n <= 0:
            return 0
        buf = np.frombuffer(text, dtype=np.uint8)
        if len(self._arange) < n:
            self._arange = np.arange(max(n, 2 * len(self._arange)), dtype=np.int32)
        # Boolean indexing of a ready arange is ~1.5x faster than np.flatnonzero here.
        ends = self._arange[:n][buf[:n] == 32]
        starts = np.empty_like(ends)
        starts[0] = 0
        starts[1:] = ends[:-1] + 1
        lengths = ends - starts
        if not lengths.all():  # empty pieces: double or leading spaces (sentencepiece drops them too)
            keep = lengths > 0
            starts, lengths = starts[keep], lengths[keep]
        if len(starts) == 0:
            return 0
        # An unaligned little-endian 8-byte view starting at every byte: word(i) = text[i:i+8].
        words = np.ndarray(shape=(len(buf) - 7,), dtype="<u8", buffer=buf, strides=(1,))
        key1 = words[starts] & _MASKS[np.minimum(lengths, 8)]
        key2 = np.zeros_like(key1)
        longer = np.flatnonzero(lengths > 8)
        if len(longer):
            rest = lengths[longer] - 8
            key2[longer] = words[starts[longer] + 8] & _MASKS[np.minimum(rest, 8)]
            too_long = longer[rest > 8]
            if len(too_long):
                for s, length in zip(starts[too_long].tolist(), lengths[too_long].tolist()):
                    self._overflow[text[s:s + length]] += 1
                keep = np.ones(len(starts), dtype=bool)
                keep[too_long] = False
                key1, key2 = key1[keep], key2[keep]
        # Multiplicative hash: the top bits of a 64-bit product depend on every bit of the key.
        mixed = key2 * _C2
        mixed ^= key1
        mixed *= _C1
        slot = (mixed >> np.uint64(64 - self.bits)).view(np.int64)
        owned = self._key1[slot] == key1
        owned &= self._key2[slot] == key2
        size = len(self._counts)
        dense = self._dense[slot]
        dense[~owned] = size
        self._counts += np.bincount(dense, minlength=size + 1)[:size]
        if not owned.all():
            missed = ~owned
            self._add_unowned(key1[missed], key2[missed], mixed[missed], slot[missed])
        return len(starts)

    def _add_unowned(self, key1: np.ndarray, key2: np.ndarray, mixed: np.ndarray, slot: np.ndarray) -> None:
        """Give new keys a free slot; count keys whose slot another key owns in the overflow dict."""
        unique1, unique2, counts, slots = _unique_keys(key1, key2, mixed, slot)
        free = np.flatnonzero(self._key1[slots] == 0)
        # Several new keys may want the same free slot: the first (in sorted order) gets it.
        _, winner_at = np.unique(slots[free], return_index=True)
        winners = free[winner_at]
        won = slots[winners]
        self._key1[won] = unique1[winners]
        self._key2[won] = unique2[winners]
        first_id = len(self._counts)
        self._dense[won] = np.arange(first_id, first_id + len(won))
        self._counts = np.concatenate([self._counts, counts[winners].astype(np.int64)])
        self._owner_slots = np.concatenate([self._owner_slots, won])
        losers = np.ones(len(unique1), dtype=bool)
        losers[winners] = False
        for index in np.flatnonzero(losers).tolist():
            self._overflow[_key_bytes(int(unique1[index]), int(unique2[index]))] += int(counts[index])

    def export(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[bytes, int]]:
        """``(key1, key2, counts, overflow)`` of the occupied slots, compact enough to send between processes."""
        slots = self._owner_slots
        return self._key1[slots], self._key2[slots], self._counts.copy(), dict(self._overflow)


class CompiledTable:
    """Exact piece counts of blocks of the exporter's lines through the compiled loop.

    :meth:`add` counts a whole block or nothing: a block with a line not laid out as
    :func:`~trajprep.tokenizer.corpus.fast_spans` requires (or holding a backslash, tab, CR or NUL)
    is left to the numpy/json path, which reports broken lines with their file and line number.
    """

    def __init__(self, bits: int = 16) -> None:
        from trajprep.tokenizer import _jit  # compiles on first import (~0.2 s)

        self._jit = _jit
        self.bits = bits
        self._table = np.zeros((1 << bits, _jit.SLOT_WORDS), dtype=np.int64)
        self._arena = np.zeros(1 << 16, dtype=np.uint8)
        self._state = np.zeros(4, dtype=np.int64)  # used slots, arena bytes, pieces, text bytes
        self._block = np.zeros(0, dtype=np.uint8)
        self._spans = np.zeros((0, 4), dtype=np.int64)

    def add(self, chunk: bytes) -> tuple[int, int, int] | None:
        """``(records, text bytes, pieces)`` of a block of whole lines, or ``None`` (nothing counted)."""
        if not chunk or any(chunk.find(c) != -1 for c in (b"\\", b"\t", b"\r", b"\0")):
            return None
        n = len(chunk)
        if self._block.shape[0] < n + 1 + self._jit.SLACK:
            self._block = np.zeros(n + n // 4 + 1 + self._jit.SLACK, dtype=np.uint8)
        self._block[:n] = np.frombuffer(chunk, dtype=np.uint8)
        return self.add_block(self._block, n, checked=True)

    def add_block(self, block: np.ndarray, n: int, checked: bool = False) -> tuple[int, int, int] | None:
        """As :meth:`add` for the lines in ``block[:n]`` (uint8; at least ``SLACK`` + 1 more bytes
        that may be written: a last line without its newline gets one, as :func:`chunk_text` adds)."""
        if n == 0:
            return None
        find = self._jit.find_byte
        if not checked and any(find(block, 0, n, c) != -1 for c in (92, 9, 13, 0)):  # \\ \t \r NUL
            return None
        if block[n - 1] != 10:
            block[n] = 10
            n += 1
        # at most one line per 35 bytes (the shortest line of this layout); bytes.count would cost a pass
        most = n // 35 + 1
        if self._spans.shape[0] < most:
            self._spans = np.zeros((most + most // 4, 4), dtype=np.int64)
        lines = self._jit.find_spans(block, n, self._spans)
        if lines < 0:
            return None
        pieces, text_bytes = int(self._state[2]), int(self._state[3])
        done = 0
        while True:
            done = self._jit.count_spans(block, self._spans, done, lines, self._table, self.bits, self._arena,
                                         self._table.shape[0] // 2, self._state)
            if done == lines:
                break
            span = self._spans[done]
            self._grow(int(span[1] - span[0] + span[3] - span[2]))
        return lines, int(self._state[3]) - text_bytes, int(self._state[2]) - pieces

    def _grow(self, need: int) -> None:
        """Room for a line of ``need`` text bytes: at most half the slots used, arena space for its pieces."""
        while int(self._state[0]) + need > self._table.shape[0] // 2:
            bits = self.bits + 1
            table = np.zeros((1 << bits, self._jit.SLOT_WORDS), dtype=np.int64)
            self._jit.rehash(self._table, table, bits)
            self._table, self.bits = table, bits
        while int(self._state[1]) + need > self._arena.shape[0]:
            self._arena = np.concatenate([self._arena, np.zeros(self._arena.shape[0], dtype=np.uint8)])

    def export(self) -> dict[bytes, int]:
        """``{piece: count}`` of everything counted."""
        rows = self._table[self._table[:, 2] != 0]
        words = np.ascontiguousarray(rows[:, :2]).astype("<i8").view(np.uint8).reshape(-1, 16)
        out: dict[bytes, int] = {}
        for i, (length, count) in enumerate(zip(rows[:, 2].tolist(), rows[:, 3].tolist())):
            if length <= 16:
                out[words[i, :length].tobytes()] = count
            else:
                offset = int(rows[i, 1])
                out[self._arena[offset:offset + length].tobytes()] = count
        return out


def _plain_blocks(task: _Range, chunk_bytes: int) -> Iterator[tuple[np.ndarray, int, int, int, int | None]]:
    """:func:`_range_chunks` for a plain file, read into one reused buffer: ``(buffer, n, on-disk
    bytes, offset, first line number or None)`` with the whole lines in ``buffer[:n]`` (valid until
    the next item) and spare writable bytes after them. No bytes object per block: fresh 2 MiB
    allocations (page faults, zeroed pages) and their copies cost more system time than the read."""
    from trajprep.tokenizer._jit import SLACK, find_byte

    spare = SLACK + 1
    buf = np.empty(2 * chunk_bytes + spare, dtype=np.uint8)
    with open(task.path, "rb", buffering=0) as raw:
        with contextlib.suppress(AttributeError, OSError):  # a larger read-ahead for a sequential range
            os.posix_fadvise(raw.fileno(), task.start, 0 if task.end is None else task.end - task.start, os.POSIX_FADV_SEQUENTIAL)
        pos, have = task.start, 0   # file offset of buf[0], bytes already in buf
        will_need = hasattr(os, "posix_fadvise")
        advised = 0  # file offset up to which the kernel was asked to read ahead
        line = 1 if task.start == 0 else None
        if task.start > 0:  # plain files only: the line that began in the previous range is not ours
            pos = task.start - 1
            raw.seek(pos)
            while True:
                got = raw.readinto(memoryview(buf)[: 2 * chunk_bytes])
                if not got:
                    return
                at = find_byte(buf, 0, got, 10)
                if at != -1:
                    have = got - at - 1
                    buf[:have] = buf[at + 1 : got].copy()
                    pos += at + 1
                    break
                pos += got
        while True:
            if have + chunk_bytes + spare > buf.shape[0]:  # one line longer than the buffer: keep reading
                bigger = np.empty(2 * buf.shape[0], dtype=np.uint8)
                bigger[:have] = buf[:have]
                buf = bigger
            got = raw.readinto(memoryview(buf)[have : have + chunk_bytes])
            total = have + got
            if got and will_need and pos + total + READ_AHEAD_BYTES // 2 > advised:
                # ask the kernel to read the next blocks now, while this one is counted: a cold file
                # then streams at the disk's speed instead of waiting for each read in turn (each
                # page asked for once: the call walks the page cache over its whole range)
                advised = max(advised, pos + total)
                try:
                    os.posix_fadvise(raw.fileno(), advised, READ_AHEAD_BYTES, os.POSIX_FADV_WILLNEED)
                except OSError:
                    will_need = False
                advised += READ_AHEAD_BYTES
            if task.end is not None:
                limit = task.end - pos  # lines starting before buf[limit] are this range's
                if limit <= 0:
                    return
                if limit <= total:
                    at = find_byte(buf, limit - 1, total, 10)
                    if at != -1:
                        yield buf, at + 1, at + 1, pos, line
                        return
            if not got:  # end of file: a last line without its newline is still a line
                if total:
                    yield buf, total, total, pos, line
                return
            cut = find_byte(buf, 0, total, 10, last=True) + 1
            if cut == 0:
                have = total
                continue
            yield buf, cut, cut, pos, line
            line = None  # later blocks: numbered from their offset on an error (no newline count on the way)
            have = total - cut
            buf[:have] = buf[cut:total].copy()
            pos += cut


def compiled_available() -> bool:
    """Whether the compiled counting loop can be used (llvmlite present, ``TRAJPREP_NO_JIT`` unset)."""
    from trajprep.corpus.kernel import jit_disabled

    if jit_disabled():
        return False
    try:
        from trajprep.tokenizer import _jit  # noqa: F401
    except ImportError:
        return False
    return True


class _Counters:
    """A worker's tables: the compiled one for the exporter's blocks (when available), numpy for the rest."""

    def __init__(self, bits: int, compiled: bool) -> None:
        self.table = PieceTable(bits)
        self.compiled = CompiledTable() if compiled else None

    def count(self, stats: dict[str, int], chunk: bytes, path: str, line: int) -> None:
        """Count one block of whole lines (``line``: number of its first line)."""
        if self.compiled is not None and self._took(stats, self.compiled.add(chunk)):
            return
        _count_chunk(self.table, stats, chunk, path, line)

    def count_block(self, stats: dict[str, int], block: np.ndarray, n: int, path: str, line: int) -> None:
        """:meth:`count` of the lines in ``block[:n]`` (as :func:`_plain_blocks` yields them)."""
        if self.compiled is not None and self._took(stats, self.compiled.add_block(block, n)):
            return
        _count_chunk(self.table, stats, block[:n].tobytes(), path, line)

    @staticmethod
    def _took(stats: dict[str, int], got: tuple[int, int, int] | None) -> bool:
        if got is None:
            return False
        records, text_bytes, pieces = got
        stats["pieces"] += pieces
        stats["records"] += records
        stats["sentences"] += 2 * records
        stats["text_bytes"] += text_bytes
        return True

    def export(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[bytes, int]]:
        key1, key2, counts, overflow = self.table.export()
        if self.compiled is not None:
            merged = Counter(overflow)
            merged.update(self.compiled.export())
            overflow = dict(merged)
        return key1, key2, counts, overflow


def _unique_keys(key1: np.ndarray, key2: np.ndarray, mixed: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, ...]:
    """Distinct ``(key1, key2)`` pairs with their counts and slots.

    Groups by the 64-bit hash (a fast integer sort; a structured-array ``np.unique`` is ~50x
    slower) and checks every member equals its group's first; only if two keys share all 64 bits
    does it fall back to sorting the pairs themselves.
    """
    order = np.argsort(mixed, kind="stable")
    sorted_mixed = mixed[order]
    first = np.flatnonzero(np.concatenate(([True], sorted_mixed[1:] != sorted_mixed[:-1])))
    group = np.cumsum(np.concatenate(([False], sorted_mixed[1:] != sorted_mixed[:-1])))
    lead = order[first][group]
    if (key1[order] == key1[lead]).all() and (key2[order] == key2[lead]).all():
        pick = order[first]
        counts = np.diff(np.append(first, len(order)))
        return key1[pick], key2[pick], counts, slot[pick]
    keys = np.empty(len(key1), dtype=[("a", "<u8"), ("b", "<u8")])
    keys["a"], keys["b"] = key1, key2
    unique, pick, counts = np.unique(keys, return_index=True, return_counts=True)
    return unique["a"], unique["b"], counts, slot[pick]


def _key_bytes(key1: int, key2: int) -> bytes:
    return (key1.to_bytes(8, "little") + key2.to_bytes(8, "little")).rstrip(b"\0")


def _decode_piece(piece: bytes, files: list[str]) -> str:
    try:
        return piece.decode("utf-8")
    except UnicodeDecodeError:
        raise InputFormatError(files[0] if len(files) == 1 else ", ".join(files), None, piece[:40], "text is not valid UTF-8") from None


def merge_exports(exports: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray, dict[bytes, int]]], files: list[str]) -> dict[str, int]:
    """Sum the tables of several workers into one ``{piece: count}`` dict."""
    exports = list(exports)
    total: Counter[bytes] = Counter()
    if exports:
        keys = np.empty(sum(len(e[0]) for e in exports), dtype=[("a", "<u8"), ("b", "<u8")])
        keys["a"] = np.concatenate([e[0] for e in exports])
        keys["b"] = np.concatenate([e[1] for e in exports])
        counts = np.concatenate([e[2] for e in exports])
        unique, inverse = np.unique(keys, return_inverse=True)
        # float64 sums are exact far beyond any corpus (2**53 pieces).
        sums = np.rint(np.bincount(inverse.ravel(), weights=counts, minlength=len(unique))).astype(np.int64)
        rows = np.stack([unique["a"], unique["b"]], axis=1).astype("<u8").view(np.uint8).reshape(-1, 16)
        for row, count in zip(rows, sums.tolist()):
            total[row.tobytes().rstrip(b"\0")] += count
        for e in exports:
            total.update(e[3])
    return {_decode_piece(piece, files): count for piece, count in total.items()}


@dataclass(frozen=True)
class _Range:
    """Lines of ``path`` that start at a byte offset in ``[start, end)`` (``end`` None: to the end)."""

    path: str
    start: int
    end: int | None


def _ranges(paths: list[Path], workers: int, split_bytes: int) -> list[list[_Range]]:
    """Spread the files over ``workers`` task lists of about equal size (compressed files whole)."""
    pieces: list[tuple[int, _Range]] = []
    for path in paths:
        size = path.stat().st_size
        if compression_of(path) or size <= split_bytes:
            pieces.append((size, _Range(str(path), 0, None)))
            continue
        parts = max(1, -(-size // split_bytes))
        bounds = [size * i // parts for i in range(parts + 1)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            pieces.append((b - a, _Range(str(path), a, b if b < size else None)))
    # Contiguous shares (not round robin) so each worker reads its part of a file sequentially.
    total = sum(size for size, _ in pieces) or 1
    lists: list[list[_Range]] = [[] for _ in range(workers)]
    done = 0
    for size, part in pieces:
        lists[min(workers - 1, done * workers // total)].append(part)
        done += size
    return [tasks for tasks in lists if tasks]


def _line_number(path: str, offset: int) -> int:
    """1-based number of the line starting at byte ``offset`` of a plain file."""
    lines = 1
    with open(path, "rb") as handle:
        remaining = offset
        while remaining > 0:
            block = handle.read(min(remaining, 1 << 24))
            if not block:
                break
            lines += block.count(b"\n")
            remaining -= len(block)
    return lines


def _range_chunks(task: _Range, chunk_bytes: int) -> Iterator[tuple[bytes, int, int, int | None]]:
    """``(whole lines, on-disk bytes they stand for, offset of their first byte, their first line
    number or None when the range began mid-file)``; the last item may have no lines."""
    stream, raw = open_binary(Path(task.path))
    compressed = stream is not raw
    try:
        data_start = 0
        line = 1 if task.start == 0 else None
        if task.start > 0:  # plain files only: the line that began in the previous range is not ours
            raw.seek(task.start - 1)
            if raw.read(1) != b"\n":
                raw.readline()
            data_start = raw.tell()
        last_pos = raw.tell()
        carry = b""

        def consumed(lines: bytes) -> int:
            nonlocal last_pos
            if not compressed:
                return len(lines)
            now = raw.tell()
            spent, last_pos = now - last_pos, now
            return spent

        while True:
            block = stream.read(chunk_bytes)
            data = carry + block if carry else block
            if not block:  # end of file: a last line without its newline is still a line
                mine = data if (task.end is None or data_start < task.end) else b""
                yield mine, consumed(mine), data_start, line
                return
            if task.end is not None:
                limit = task.end - data_start  # lines starting before data[limit] are this range's
                if limit <= 0:
                    return
                if limit <= len(data):
                    newline = data.find(b"\n", limit - 1)
                    if newline != -1:
                        yield data[: newline + 1], newline + 1, data_start, line
                        return
            cut = data.rfind(b"\n") + 1
            if cut == 0:  # one line longer than the block: keep reading
                carry = data
                continue
            yield data[:cut], consumed(data[:cut]), data_start, line
            if line is not None:
                line += data.count(b"\n", 0, cut)
            carry = data[cut:]
            data_start += cut
    finally:
        stream.close()
        if compressed:
            raw.close()


class _LocalProgress:
    """Stands in for a shared ``multiprocessing.Value`` when counting in-process."""

    def __init__(self) -> None:
        self.value = 0

    def get_lock(self) -> contextlib.AbstractContextManager[None]:
        return contextlib.nullcontext()


def _count_chunk(table: PieceTable, stats: dict[str, int], chunk: bytes, path: str, line: int) -> None:
    """Count one block of whole lines (``line``: number of its first line) into ``table``/``stats``."""
    text, records, text_bytes = chunk_text(chunk, Path(path), line)
    stats["pieces"] += table.add(text)
    stats["records"] += records
    stats["sentences"] += 2 * records
    stats["text_bytes"] += text_bytes


def _new_stats() -> dict[str, int]:
    return {"records": 0, "sentences": 0, "text_bytes": 0, "pieces": 0}


def _count_tasks(tasks: list[_Range], chunk_bytes: int, progress: object, bits: int, compiled: bool) -> tuple[tuple, dict[str, int]]:
    """Count the pieces of every task into one table; ``progress`` (a shared ``Value``) gets on-disk bytes."""
    table = _Counters(bits, compiled)
    stats = _new_stats()
    for task in tasks:
        if table.compiled is not None and not compression_of(Path(task.path)):
            blocks: Iterator[tuple] = _plain_blocks(task, chunk_bytes)
        else:
            blocks = ((chunk, len(chunk), consumed, offset, line) for chunk, consumed, offset, line in _range_chunks(task, chunk_bytes))
        for chunk, n, consumed, offset, line in blocks:
            if n:
                try:
                    if isinstance(chunk, np.ndarray):
                        table.count_block(stats, chunk, n, task.path, line or 1)
                    else:
                        table.count(stats, chunk, task.path, line or 1)
                except InputFormatError as exc:
                    if line is not None or exc.line is None:
                        raise
                    # The range began mid-file: number the line by counting the newlines before it.
                    absolute = _line_number(task.path, offset) + exc.line - 1
                    raise InputFormatError(exc.path, absolute, exc.value, exc.problem) from None
            with progress.get_lock():
                progress.value += consumed
    return table.export(), stats


def _report_failure(results: object) -> None:
    """Put the exception being handled on ``results`` in a form the parent can re-raise."""
    try:
        raise
    except InputFormatError as exc:
        results.put(("format", (str(exc.path), exc.line, exc.value, exc.problem), None))
    except TrajprepError as exc:
        results.put(("trajprep", str(exc), None))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises
        results.put(("crash", traceback.format_exc(), None))


def _stream_worker(blocks: object, results: object, failed: object, chunk_bytes: int, bits: int, compiled: bool) -> None:
    """Process entry point for a compressed file: count the blocks the parent decompresses.

    Blocks are ``(path, whole lines, first line number)``; ``None`` ends the stream. After a
    failure the worker keeps taking blocks (and drops them) so the parent never blocks on a full queue.
    """
    table = _Counters(bits, compiled)
    stats = _new_stats()
    broken = False
    while True:
        item = blocks.get()
        if item is None:
            break
        if broken:
            continue
        path, block, line = item
        try:
            pos = 0
            while pos < len(block):  # cache-sized runs of whole lines
                end = block.find(b"\n", min(len(block), pos + chunk_bytes) - 1)
                end = len(block) if end == -1 else end + 1
                sub = block[pos:end]
                table.count(stats, sub, path, line)
                line += sub.count(b"\n")
                pos = end
        except BaseException:  # noqa: BLE001 - reported to the parent
            broken = True
            failed.set()
            _report_failure(results)
    if not broken:
        results.put(("ok", table.export(), stats))


def _worker(tasks: list[_Range], chunk_bytes: int, bits: int, compiled: bool, progress: object, results: object) -> None:
    """Process entry point: count ``tasks`` and put ``("ok", export, stats)`` or an error on ``results``."""
    try:
        export, stats = _count_tasks(tasks, chunk_bytes, progress, bits, compiled)
        results.put(("ok", export, stats))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises
        _report_failure(results)


def default_workers() -> int:
    """One worker per usable core."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def count_pieces(
    paths: list[Path],
    workers: int | None = None,
    progress: bool | str = False,
    chunk_bytes: int = CHUNK_BYTES,
    split_bytes: int = SPLIT_BYTES,
    bits: int = 21,
    compiled: bool | None = None,
) -> PieceCounts:
    """Frequencies of the whitespace-delimited pieces of every ``observation`` and ``forecast`` in
    ``paths``, counted in parallel over byte ranges (one worker in-process when ``workers == 1``).
    ``progress``: True for :mod:`trajprep.progress`'s default (a bar on a terminal, else lines), or
    one of its modes. ``compiled``: count the exporter's blocks with the compiled loop (default:
    when it is available); the counts are the same either way."""
    started = time.perf_counter()
    if compiled is None:
        compiled = compiled_available()
    if compiled:
        from trajprep.tokenizer import _jit  # noqa: F401 - compiled once here, before the workers fork
    paths = [Path(p) for p in paths]
    files = [str(p) for p in paths]
    workers = workers or default_workers()
    task_lists = _ranges(paths, workers, split_bytes)
    total = sum(p.stat().st_size for p in paths)

    mode = progress if isinstance(progress, str) else ("auto" if progress else "off")

    def make_bar() -> object | None:
        if mode == "off":
            return None
        from trajprep.progress import StageProgress

        return StageProgress("counting pieces", total=total, unit="B", divisor=1024, mode=mode, leave=False)

    compressed = [p for p in paths if compression_of(p)]
    if workers > 1 and compressed:
        # A compressed file cannot be cut into ranges: this process decompresses it and the
        # workers count its blocks.
        plain_lists = _ranges([p for p in paths if not compression_of(p)], workers, split_bytes)
        bar = make_bar()
        exports, stats = [], []
        try:
            for path in compressed:
                e, st = _run_stream(path, workers, chunk_bytes, bits, compiled, bar)
                exports += e
                stats += st
            if plain_lists:
                e, st = _run_workers(plain_lists, chunk_bytes, bits, compiled, lambda: None, bar)
                exports += e
                stats += st
        finally:
            if bar is not None:
                bar.close()
    elif len(task_lists) <= 1:
        bar = make_bar()
        local = _LocalProgress()
        try:
            export, stat = _count_tasks(task_lists[0] if task_lists else [], chunk_bytes, local, bits, compiled)
        finally:
            if bar is not None:
                bar.update(local.value)
                bar.close()
        exports, stats = [export], [stat]
    else:
        exports, stats = _run_workers(task_lists, chunk_bytes, bits, compiled, make_bar)
    counts = merge_exports(exports, files)
    return PieceCounts(
        counts=counts,
        records=sum(s["records"] for s in stats),
        sentences=sum(s["sentences"] for s in stats),
        text_bytes=sum(s["text_bytes"] for s in stats),
        files=files,
        seconds=time.perf_counter() - started,
    )


def _context() -> multiprocessing.context.BaseContext:
    # fork where it exists: spawn would re-run `python -m trajprep`'s unguarded __main__ in every worker.
    return multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")


def _check_alive(processes: list) -> None:
    # A worker reports every failure it can; a non-zero exit without a report is a kill (OOM).
    if any(p.exitcode not in (None, 0) for p in processes):
        raise TrajprepError("a counting worker was killed (out of memory?)")


def _collect(processes: list, results: object, poll: Callable[[], None]) -> tuple[list, list]:
    """One result per worker; re-raise the first failure a worker reported."""
    exports, stats, failure = [], [], None
    try:
        for _ in processes:
            while True:
                try:
                    kind, payload, stat = results.get(timeout=0.5)
                    break
                except queue.Empty:
                    poll()
                    _check_alive(processes)
            if kind == "ok":
                exports.append(payload)
                stats.append(stat)
            elif failure is None:
                failure = (kind, payload)
        poll()
    finally:
        for process in processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
    if failure is not None:
        kind, payload = failure
        if kind == "format":
            raise InputFormatError(*payload)
        if kind == "trajprep":
            raise TrajprepError(payload)
        raise RuntimeError(f"counting worker failed:\n{payload}")
    return exports, stats


def _run_workers(
    task_lists: list[list[_Range]], chunk_bytes: int, bits: int, compiled: bool,
    make_bar: Callable[[], object | None], bar: object | None = None,
) -> tuple[list, list]:
    """One process per task list; progress from a shared counter of on-disk bytes."""
    context = _context()
    progress = context.Value("q", 0)
    results = context.Queue()
    processes = [context.Process(target=_worker, args=(tasks, chunk_bytes, bits, compiled, progress, results), daemon=True) for tasks in task_lists]
    for process in processes:
        process.start()
    own_bar = bar is None
    if own_bar:
        bar = make_bar()  # after the fork: tqdm starts a monitor thread
    shown = 0

    def poll() -> None:
        nonlocal shown
        if bar is not None:
            value = progress.value
            bar.update(value - shown)
            shown = value

    try:
        return _collect(processes, results, poll)
    finally:
        if own_bar and bar is not None:
            bar.close()


def _run_stream(path: Path, workers: int, chunk_bytes: int, bits: int, compiled: bool, bar: object | None) -> tuple[list, list]:
    """Decompress ``path`` here and fan its blocks out to ``workers`` counting processes."""
    context = _context()
    blocks = context.Queue(maxsize=2 * workers)  # bounds the blocks in flight (memory)
    results = context.Queue()
    failed = context.Event()
    processes = [context.Process(target=_stream_worker, args=(blocks, results, failed, chunk_bytes, bits, compiled), daemon=True) for _ in range(workers)]
    for process in processes:
        process.start()

    def put(item: object) -> None:
        while True:
            try:
                blocks.put(item, timeout=0.5)
                return
            except queue.Full:
                _check_alive(processes)

    try:
        for block, consumed, _, line in _range_chunks(_Range(str(path), 0, None), STREAM_BLOCK_BYTES):
            if failed.is_set():
                break
            if block:
                put((str(path), block, line))
            if bar is not None:
                bar.update(consumed)
        for _ in processes:
            put(None)
    except BaseException:
        for process in processes:
            process.terminate()
        raise
    return _collect(processes, results, lambda: None)


def count_pieces_simple(sentences: Iterable[str]) -> Counter[str]:
    """Reference implementation: ``Counter`` of ``str.split(" ")`` pieces (empty pieces dropped)."""
    counts: Counter[str] = Counter()
    for sentence in sentences:
        counts.update(piece for piece in sentence.split(" ") if piece)
    return counts
