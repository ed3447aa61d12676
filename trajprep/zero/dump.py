"""trajprep's zero-shot dump: one finished conversation a line, appended durably, read back safely.

``DIR/dump.jsonl`` holds one JSON object per pedestrian whose conversation ended (``complete``: 20
samples; ``gave_up``: fewer, after 20 counted retries of a turn): its target (ids, window, observed
and future points), the model, the four raw replies (``""`` for a turn never answered), the parsed
samples, per-turn call statistics and token usage. Nothing in a line depends on timing, so two runs
against the same deterministic server write the same lines.

Each line is written, flushed and fsynced before the next conversation is recorded: a killed run
loses only the conversations in flight. The only damage a kill can leave is a torn last line
(written in part); readers drop it and say so, and a resumed run also cuts it off the file. Any
other bad line is an error naming the file and the line.

``DIR/run.json`` (written once, atomically) records the model, the prompts directory, the split and
the folds: a resumed run must name the same model (while the dump holds a finished pedestrian). The
API key is never written anywhere.

``DIR/rejected.jsonl`` keeps what the model said when its reply was rejected: one line per
pedestrian that had a rejected call, written (and fsynced) just before its dump line: its
``custom_id``, ``rejected`` (the first N: ``turn`` 1-4, ``call`` within the turn, ``temperature``,
``reason``, ``finish_reason``, ``chars``, ``text`` cut to a bound) and ``more`` (how many were not
kept). A line whose pedestrian is not in the dump (a kill between the two writes) is dropped by the
next run.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import fcntl
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from trajprep import __version__
from trajprep.errors import InputFormatError
from trajprep.integrity import DamagedFileError
from trajprep.outputs import fsync_dir
from trajprep.paths import write_text_atomic
from trajprep.zero.protocol import REASONS, SAMPLES, SYSTEM_PROMPT, TURNS, USER_TEMPLATES
from trajprep.zero.errors import ZeroShotError
from trajprep.zero.targets import MANIFEST, PRED_LEN, PROMPTS_FORMAT, Target, read_points, target_from_dict

DUMP = "dump.jsonl"
REJECTED = "rejected.jsonl"
RUN = "run.json"
LOCK = ".trajprep-zero-shot.lock"
RUN_FORMAT = "trajprep-zero-shot-run"
RUN_VERSION = 1
STATUSES = ("complete", "gave_up")
LINE_DIGEST = "line_sha256"


@dataclass(frozen=True, eq=False)
class DumpRecord:
    """One finished conversation."""

    target: Target
    model: str | None
    status: str                          # complete | gave_up
    replies: list[str]                   # TURNS raw replies, "" where a turn was never answered
    samples: list[list[list[float]]]     # parsed samples, 12 [x, y] each
    turns: list[dict] | None = None      # per turn: calls, counted retries, verdicts (None: imported)
    usage: dict | None = None            # requests, prompt_tokens, completion_tokens (None: imported)

    @property
    def complete(self) -> bool:
        return len(self.samples) >= SAMPLES

    def to_dict(self) -> dict[str, object]:
        return {
            **self.target.to_dict(), "model": self.model, "status": self.status, "replies": self.replies,
            "samples": self.samples, "turns": self.turns, "usage": self.usage,
        }

    def to_line(self) -> str:
        """The dump line: the record's JSON and, last, ``line_sha256`` (of the JSON without it), so
        that a changed digit in a reply or a sample is found on reading (:func:`read_dump`)."""
        return line_with_digest(self.to_dict())


def record_from_dict(d: dict, path: Path | str, line: int | None) -> DumpRecord:
    """A :class:`DumpRecord` from its JSON object, checked (an :class:`InputFormatError` names the line)."""
    target = target_from_dict(d, path, line)
    status, replies, samples = d.get("status"), d.get("replies"), d.get("samples")
    if status not in STATUSES:
        raise InputFormatError(path, line, status, f"status must be one of {', '.join(STATUSES)}")
    if not (isinstance(replies, list) and len(replies) == TURNS and all(isinstance(r, str) for r in replies)):
        raise InputFormatError(path, line, str(replies)[:80], f"replies must be {TURNS} strings")
    if not isinstance(samples, list) or len(samples) > SAMPLES:
        raise InputFormatError(path, line, str(samples)[:80], f"samples must be a list of at most {SAMPLES}")
    checked = read_points(samples, PRED_LEN, path, line, "samples", depth=3).tolist()
    model = d.get("model")
    return DumpRecord(target, None if model is None else str(model), status, replies, checked, d.get("turns"), d.get("usage"))


@dataclass(frozen=True)
class TornTail:
    """The partial last line a killed run left: where it starts and how long it is."""

    offset: int
    size: int

    def message(self, path: Path, action: str) -> str:
        return f"{path}: {action} a torn last line ({self.size} bytes, from an interrupted run); that pedestrian is not in the dump"


def iter_json_lines(path: Path, torn_out: list[TornTail], what: str = "the file") -> Iterator[tuple[int, dict]]:
    """``(line number, object)`` of each line of an appended JSON Lines file (zero-shot's dump,
    predict's predictions), in order, read lazily (so a caller's check of a line comes before the
    next line is read). A missing file has none. The last line is torn when it lacks its newline or
    does not parse: it is not yielded, and its :class:`TornTail` goes to ``torn_out``; a bad line
    anywhere else is an :class:`InputFormatError` naming the line."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ZeroShotError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    offset = 0
    line_no = 0
    while offset < len(data):
        end = data.find(b"\n", offset)
        chunk = data[offset:] if end == -1 else data[offset:end]
        line_no += 1
        try:
            if end == -1:
                raise ValueError("no newline")
            value = json.loads(chunk.decode("utf-8"))
        except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
            if end == -1 or end == len(data) - 1:
                torn_out.append(TornTail(offset, len(data) - offset))  # what a kill mid-write leaves
                return
            raise InputFormatError(path, line_no, chunk[:80].decode("utf-8", "replace"), f"not a JSON line ({exc})") from None
        if not isinstance(value, dict):
            raise InputFormatError(path, line_no, chunk[:80].decode("utf-8", "replace"), "not a JSON object")
        yield line_no, value
        offset = end + 1


def read_dump(path: Path) -> tuple[list[DumpRecord], TornTail | None]:
    """Every record of a dump, in file order, and the torn last line if there is one.

    The last line is torn when it lacks its newline or does not parse; a bad line anywhere else, or a
    pedestrian twice, is an :class:`InputFormatError` naming the line."""
    records: list[DumpRecord] = []
    seen: dict[str, int] = {}
    torn: list[TornTail] = []
    for line_no, value in iter_json_lines(path, torn, "the dump"):
        recorded = value.pop(LINE_DIGEST, None)
        record = record_from_dict(value, path, line_no)  # a line of the wrong shape says what is wrong
        check_line_digest(value, recorded, path, line_no)
        cid = record.target.custom_id
        if cid in seen:
            raise InputFormatError(path, line_no, cid, f"pedestrian already recorded on line {seen[cid]}")
        seen[cid] = line_no
        records.append(record)
    return records, (torn[0] if torn else None)


def line_with_digest(value: dict) -> str:
    """The JSON line of ``value`` with, last, ``line_sha256`` of the JSON without it, so that a changed
    digit is found on reading (:func:`check_line_digest`)."""
    body = json.dumps(value, ensure_ascii=False)
    return body[:-1] + f', "{LINE_DIGEST}": "{hashlib.sha256(body.encode()).hexdigest()}"}}\n'


def check_line_digest(value: dict, recorded: str | None, path: Path, line_no: int, fix: str | None = None) -> None:
    """A line written with a ``line_sha256`` (``recorded``) must still match it (lines without one —
    an older trajprep's, or imported by hand — are taken as they are)."""
    if recorded is None:
        return
    body = json.dumps(value, ensure_ascii=False)
    if hashlib.sha256(body.encode()).hexdigest() != recorded:
        raise DamagedFileError(
            f"{path}:{line_no}", f"the line does not match its {LINE_DIGEST}",
            fix or "remove that line: a resumed `trajprep zero-shot run` with the same --out asks that pedestrian again",
        )


def cut_torn_tail(path: Path, torn: TornTail) -> None:
    """Truncate the dump to its last complete line (durably)."""
    with open(path, "r+b") as f:
        f.truncate(torn.offset)
        f.flush()
        os.fsync(f.fileno())


class DumpWriter:
    """Appends records to ``dump.jsonl``: each one written, flushed and fsynced before it counts."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        new = not self.path.exists()
        self._file = open(self.path, "a", encoding="utf-8")
        if new:
            fsync_dir(self.path.parent)  # the file's name is durable too

    def append(self, record: DumpRecord) -> None:
        """Write ``record.to_line()`` (a :class:`DumpRecord`, or any line-writing record such as
        predict's) durably."""
        self._file.write(record.to_line())
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "DumpWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RejectedWriter:
    """Appends pedestrians' rejected replies to ``rejected.jsonl`` (opened at the first line), each line fsynced."""

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / REJECTED
        self._file = None

    def append(self, line: dict) -> None:
        if self._file is None:
            new = not self.path.exists()
            self._file = open(self.path, "a", encoding="utf-8")
            if new:
                fsync_dir(self.path.parent)
        self._file.write(json.dumps(line, ensure_ascii=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()

    def __enter__(self) -> "RejectedWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_rejected(root: Path) -> tuple[list[dict], bool]:
    """The lines of ``root/rejected.jsonl`` (none when it is missing) and whether the last was torn
    (dropped). A bad line elsewhere is an :class:`InputFormatError`."""
    path = Path(root) / REJECTED
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], False
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    out: list[dict] = []
    for number, raw in enumerate(lines, 1):
        try:
            value = json.loads(raw.decode("utf-8"))
        except ValueError as exc:
            raise InputFormatError(path, number, raw[:80].decode("utf-8", "replace"), f"not a JSON line ({exc})") from None
        if not (isinstance(value, dict) and isinstance(value.get("custom_id"), str) and isinstance(value.get("rejected"), list)):
            raise InputFormatError(path, number, raw[:80].decode("utf-8", "replace"), "not a rejected-replies line (custom_id, rejected)")
        out.append(value)
    return out, bool(tail)


def drop_orphan_rejected(root: Path, done: set[str]) -> int:
    """Rewrite ``rejected.jsonl`` without the lines of pedestrians not in ``done`` (and a torn last
    line), atomically; the number of lines dropped (0: the file is left as it is)."""
    lines, torn = read_rejected(root)
    keep = [line for line in lines if line["custom_id"] in done]
    if len(keep) == len(lines) and not torn:
        return 0
    write_text_atomic(Path(root) / REJECTED, "".join(json.dumps(line, ensure_ascii=False) + "\n" for line in keep))
    return len(lines) - len(keep) + torn


def prune_dump(root: Path, keep: set[str]) -> dict[str, int]:
    """Rewrite ``root/dump.jsonl`` with only the lines of the pedestrians in ``keep`` (their bytes as
    they are), atomically, and drop the others' rejected replies: what ``zero-shot run --prune``
    does to the pedestrians of other selections. Returns how many lines went, by fold."""
    path = Path(root) / DUMP
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return {}
    kept: list[bytes] = []
    removed: dict[str, int] = {}
    for line in data.splitlines(keepends=True):
        value = json.loads(line)  # the run read and wrote every line of it under the lock
        if value["custom_id"] in keep:
            kept.append(line)
        else:
            removed[str(value["fold"])] = removed.get(str(value["fold"]), 0) + 1
    if removed:
        write_text_atomic(path, b"".join(kept).decode("utf-8"))
        drop_orphan_rejected(root, keep)
    return removed


def verdict_lines(records: list[DumpRecord], rejected: list[dict], *, examples: int = 2, width: int = 160) -> list[str]:
    """What the model's calls were judged (summed over the dump's turns), then up to ``examples``
    kept rejected replies per verdict (``rejected.jsonl``, only pedestrians in the dump).

    >>> verdict_lines([], [])
    []
    """
    counts: dict[str, int] = {}
    calls = 0
    for record in records:
        for turn in record.turns or ():
            calls += int(turn.get("calls", 0))
            for reason, n in (turn.get("reasons") or {}).items():
                counts[reason] = counts.get(reason, 0) + int(n)
    if not counts:
        return []
    order = sorted(counts, key=lambda r: (REASONS.index(r) if r in REASONS else len(REASONS), r))
    lines = [f"verdicts ({len(records):,} pedestrians, {calls:,} calls): " + ", ".join(f"{counts[r]:,} {r}" for r in order)]
    if examples <= 0:
        return lines
    in_dump = {r.target.custom_id for r in records}
    kept: dict[str, list[tuple[str, dict]]] = {}
    for line in rejected:
        if line["custom_id"] in in_dump:
            for item in line["rejected"]:
                kept.setdefault(str(item.get("reason")), []).append((line["custom_id"], item))
    for reason in order:
        if reason == "valid" or reason not in kept:
            continue
        lines.append(f"  {reason}: {counts[reason]:,} ({len(kept[reason]):,} kept in {REJECTED}), e.g.")
        for cid, item in kept[reason][:examples]:
            text = item.get("text", "")
            shown = repr(text if len(text) <= width else text[:width] + "...")
            lines.append(
                f"    {cid} turn {item.get('turn')} call {item.get('call')} T={item.get('temperature')}"
                f" ({item.get('chars', len(text)):,} chars, finish_reason {item.get('finish_reason')}): {shown}"
            )
    return lines


def resolve_dump(path: Path | str) -> Path:
    """A dump file, or the run directory holding ``dump.jsonl``."""
    path = Path(path)
    if path.is_dir():
        path = path / DUMP
    if not path.is_file():
        raise ZeroShotError(f"{path}: no such dump (a run directory's {DUMP}, or the file itself)")
    return path


def read_run(root: Path) -> dict | None:
    """``run.json`` of a run directory, or None when it has none."""
    path = Path(root) / RUN
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise ZeroShotError(f"{path}: unreadable run record ({exc})") from None
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT:
        raise ZeroShotError(f"{path}: not a trajprep zero-shot run record")
    return run


def new_run(model: str | None, split: str | None, folds: dict[str, int], *, prompts: str | None, source: str) -> dict[str, object]:
    """The ``run.json`` of a new run directory (no endpoint credentials: the key is never recorded)."""
    return {
        "format": RUN_FORMAT, "version": RUN_VERSION, "trajprep": __version__, "source": source,
        "model": model, "split": split, "prompts": prompts, "folds": folds,
        "protocol": {"system": SYSTEM_PROMPT, "user_templates": list(USER_TEMPLATES)},
    }


def write_run(root: Path, run: dict) -> None:
    write_text_atomic(Path(root) / RUN, json.dumps(run, indent=2) + "\n")


def check_run_dir(root: Path) -> None:
    """A run directory may be new, empty, a prompts directory, or one with our ``run.json``."""
    if root.exists() and not root.is_dir():
        raise ZeroShotError(f"{root}: exists and is not a directory")
    if not root.is_dir() or read_run(root) is not None:
        return
    names = [p.name for p in root.iterdir() if p.name != LOCK]
    if not names:
        return
    with contextlib.suppress(OSError, ValueError, AttributeError):
        if json.loads((root / MANIFEST).read_text(encoding="utf-8")).get("format") == PROMPTS_FORMAT and DUMP not in names:
            return
    raise ZeroShotError(f"{root}: not empty and not a trajprep zero-shot run or prompts directory (holds e.g. {sorted(names)[0]!r}); choose another --out")


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """Hold the run directory's lock (one run per dump); the kernel drops it when a process dies."""
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise ZeroShotError(f"{root}: another trajprep zero-shot run is writing this dump; wait for it to finish") from None
            raise
        yield
    finally:
        os.close(fd)
