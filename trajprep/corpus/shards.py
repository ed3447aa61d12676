"""Shards of a corpus file: the same cut for ``trajprep export --shards``, the record stream and the
cluster engine, so a shard is the same bytes whichever of them writes it."""

from __future__ import annotations

from collections.abc import Sequence

from trajprep.corpus.chat import CHAT_FORMATS
from trajprep.errors import TrajprepError


class ShardError(TrajprepError):
    """A shard that does not exist (index outside 0..count-1)."""


def shard_bounds(total: int, index: int, count: int) -> tuple[int, int]:
    """Records ``[start, stop)`` of shard ``index`` of ``count`` before alignment: contiguous, sizes
    differing by at most 1.

    >>> [shard_bounds(10, i, 3) for i in range(3)]
    [(0, 3), (3, 6), (6, 10)]
    """
    if count < 1 or not 0 <= index < count:
        raise ShardError(f"shard {index} of {count}: need 0 <= index < count")
    return index * total // count, (index + 1) * total // count


def shard_segments(blocks: Sequence[tuple[str, int, int]], index: int, count: int) -> list[tuple[str, int, int]]:
    """The (task type, first target, stop target) runs of shard ``index`` of ``count``.

    ``blocks``: (task type, records per target, targets) of each block of the file. Shards are cut
    at target boundaries (a target's augmented records stay in one shard), at or below the even
    record cut of :func:`shard_bounds`; so every shard is contiguous, they concatenate to the file,
    and the same (index, count) gives the same records on any machine.
    """
    total = sum(per * n for _, per, n in blocks)
    lo, hi = shard_bounds(total, index, count)
    out, first = [], 0
    for kind, per, n in blocks:
        t0 = min(max(lo - first, 0) // per, n) if lo < first + per * n else n
        t1 = n if hi >= first + per * n else max(hi - first, 0) // per
        if t0 < t1:
            out.append((kind, t0, t1))
        first += per * n
    return out


def shard_name(name: str, index: int, count: int) -> str:
    """Hugging Face's shard naming: ``eth-train-8-12-meter.json.zst`` -> ``eth-train-8-12-meter-00003-of-00042.json.zst``.

    >>> shard_name("eth-train-8-12-meter.json.zst", 3, 42)
    'eth-train-8-12-meter-00003-of-00042.json.zst'

    A chat file's form stays before the extension, as in its whole file's name:

    >>> shard_name("eth-train-8-12-meter.messages.json", 3, 42)
    'eth-train-8-12-meter-00003-of-00042.messages.json'
    """
    for extension in (*(f".{form}.json" for form in CHAT_FORMATS), ".json", ".parquet"):
        stem, dot, suffix = name.partition(extension)
        if dot:
            return f"{stem}-{index:05d}-of-{count:05d}{dot}{suffix}"
    raise ShardError(f"{name}: not a .json or .parquet file name")
