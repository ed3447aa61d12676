"""Find a fold's corpus files and read the prompt (``observation``) and answer (``forecast``) text.

Two readers: :func:`iter_sentences` parses every line with :mod:`json` (small files, evaluation,
tests), and :func:`chunk_text` pulls the two fields out of a whole block of lines at once by the
positions of their quotes (the counting pass over the ~10 GB training file). ``chunk_text`` falls
back to ``json`` for any block whose lines are not laid out exactly as ``json.dumps`` writes the
exporter's records, so both readers see the same text.
"""

from __future__ import annotations

import gzip
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from trajprep.errors import InputFormatError, MissingInputError

# A compressed variant is read only when the plain file is absent (the plain one splits across workers).
COMPRESSED_SUFFIXES = (".zst", ".gz")
PROMPT_FIELD = "observation"
ANSWER_FIELD = "forecast"
# Bytes appended after the joined text so the 8-byte loads of the piece counter never run off the end.
TEXT_PAD = 16


def corpus_file_name(fold: str, phase: str, metric: str = "meter", variant: str = "multimodal") -> str:
    """``<fold>-<phase>-8-12-<metric>[-<variant>].json``, the exporter's (and the paper's) file name."""
    suffix = f"-{variant}" if variant else ""
    return f"{fold}-{phase}-8-12-{metric}{suffix}.json"


def find_corpus_file(corpus_dir: Path, name: str) -> Path | None:
    """``name`` in ``corpus_dir``, else its ``.zst`` / ``.gz`` variant, else ``None``."""
    for candidate in [name, *(name + s for s in COMPRESSED_SUFFIXES)]:
        path = Path(corpus_dir) / candidate
        if path.is_file():
            return path
    return None


def training_files(corpus_dir: Path, fold: str, metric: str = "meter", variant: str = "multimodal") -> list[Path]:
    """The files the tokenizer trains on: the fold's training file (the paper's ``utils/tokenizer.py``
    reads exactly ``<fold>-train-8-12-<metric>-multimodal.json``)."""
    corpus_dir = Path(corpus_dir)
    if not corpus_dir.is_dir():
        raise MissingInputError(corpus_dir, "corpus directory")
    name = corpus_file_name(fold, "train", metric, variant)
    path = find_corpus_file(corpus_dir, name)
    if path is None:
        raise MissingInputError(
            corpus_dir / name,
            f"training corpus (or {name}.zst / .gz); write it with `trajprep export --split leave-one-out "
            f"--folds {fold} --phases train --variants {metric}-{variant}`",
        )
    return [path]


def compression_of(path: Path) -> str:
    """``"zst"``, ``"gz"`` or ``""`` from the file name."""
    name = Path(path).name
    for suffix in COMPRESSED_SUFFIXES:
        if name.endswith(suffix):
            return suffix[1:]
    return ""


def open_binary(path: Path) -> tuple[BinaryIO, BinaryIO]:
    """``(stream, raw)``: the decompressed byte stream and the underlying file (whose ``tell()``
    gives progress in on-disk bytes). Close ``stream`` then ``raw``."""
    raw = open(path, "rb")
    kind = compression_of(path)
    if kind == "gz":
        return gzip.GzipFile(fileobj=raw, mode="rb"), raw
    if kind == "zst":
        import zstandard

        reader = zstandard.ZstdDecompressor().stream_reader(raw, read_across_frames=True)
        return io.BufferedReader(reader, buffer_size=1 << 20), raw
    return raw, raw


def _field_text(record: object, path: Path, line: int, raw: str) -> tuple[str, str]:
    if not isinstance(record, dict):
        raise InputFormatError(path, line, raw[:80], "not a JSON object")
    texts = []
    for field in (PROMPT_FIELD, ANSWER_FIELD):
        value = record.get(field)
        if not isinstance(value, str):
            raise InputFormatError(path, line, raw[:80], f"no string field {field!r}")
        texts.append(value)
    return texts[0], texts[1]


def parse_line(line: bytes | str, path: Path, line_no: int) -> tuple[str, str] | None:
    """``(observation, forecast)`` of one JSON line; ``None`` for a blank line."""
    if not line.strip():
        return None
    try:
        record = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        text = line.decode("utf-8", "replace") if isinstance(line, bytes) else line
        raise InputFormatError(path, line_no, text[:80], f"invalid JSON ({exc})") from None
    text = line.decode("utf-8", "replace") if isinstance(line, bytes) else line
    return _field_text(record, path, line_no, text)


def iter_sentences(path: Path, limit: int | None = None) -> Iterator[tuple[str, str]]:
    """``(observation, forecast)`` of each record of a corpus file (plain or compressed), in order."""
    stream, raw = open_binary(path)
    try:
        for line_no, line in enumerate(stream, 1):
            if limit is not None and line_no > limit:
                break
            pair = parse_line(line, path, line_no)
            if pair is not None:
                yield pair
    finally:
        stream.close()
        raw.close()


def _byte_at(buf: np.ndarray, index: np.ndarray, char: str) -> np.ndarray:
    return buf[index] == ord(char)


def fast_spans(chunk: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """Start and end offsets of every prompt and answer value in ``chunk`` (whole lines, each ending in
    ``\\n``), interleaved prompt, answer, prompt, …; ``None`` when any line is not laid out as
    ``{…, "observation": "…", "forecast": "…"}`` with no escapes (the caller then parses with json).

    The two fields are the last two of every record (spec §5), so they sit between the line's last
    eight quotes; a backslash anywhere means an escaped quote may hide among them.
    """
    # A backslash may hide an escaped quote; a raw tab, CR or NUL is invalid JSON that json must
    # report (and a NUL would also break the counter's NUL-padded keys).
    if not chunk or any(chunk.find(c) != -1 for c in (b"\\", b"\t", b"\r", b"\0")):
        return None
    buf = np.frombuffer(chunk, dtype=np.uint8)
    nl = np.flatnonzero(buf == 10)
    if len(nl) == 0 or nl[-1] != len(buf) - 1:
        return None
    quotes = np.flatnonzero(buf == 34)
    last = np.searchsorted(quotes, nl) - 1
    if len(quotes) == 0 or int(last.min()) < 7:
        return None
    q = [quotes[last - i] for i in range(8)]  # q[0] = closing quote of the answer, q[7] = opening quote of "observation"
    prev_nl = np.concatenate(([-1], nl[:-1]))
    ok = (q[0] == nl - 2) & _byte_at(buf, nl - 1, "}") & (q[7] > prev_nl) & _byte_at(buf, prev_nl + 1, "{")
    ok &= (q[6] - q[7] == 1 + len(PROMPT_FIELD)) & (q[2] - q[3] == 1 + len(ANSWER_FIELD))
    ok &= (q[5] - q[6] == 3) & (q[3] - q[4] == 3) & (q[1] - q[2] == 3)
    for at, char in ((q[6] + 1, ":"), (q[6] + 2, " "), (q[4] + 1, ","), (q[4] + 2, " "), (q[2] + 1, ":"), (q[2] + 2, " ")):
        ok &= _byte_at(buf, at, char)
    for opening, name in ((q[7], PROMPT_FIELD), (q[3], ANSWER_FIELD)):
        for j, char in enumerate(name):
            ok &= _byte_at(buf, opening + 1 + j, char)
    if not ok.all():
        return None
    starts = np.stack([q[5] + 1, q[1] + 1], axis=1).ravel()
    ends = np.stack([q[4], q[0]], axis=1).ravel()
    return starts, ends


def chunk_text(chunk: bytes, path: Path, first_line: int = 1) -> tuple[bytes, int, int]:
    """The prompt and answer text of whole lines, joined by single spaces, with a trailing space and
    ``TEXT_PAD`` NUL bytes: ``(text, records, text_bytes)`` (``text_bytes``: the fields' own bytes).

    ``first_line`` is the number of the chunk's first line, used in error messages.
    """
    if chunk and not chunk.endswith(b"\n"):
        chunk += b"\n"
    spans = fast_spans(chunk)
    if spans is not None:
        view = memoryview(chunk)
        starts, ends = spans
        parts: list[bytes | memoryview] = [view[a:b] for a, b in zip(starts.tolist(), ends.tolist())]
        records = len(parts) // 2
        text_bytes = int((ends - starts).sum())
    else:
        parts = []
        for offset, line in enumerate(chunk.split(b"\n")[:-1]):
            pair = parse_line(line, path, first_line + offset)
            if pair is not None:
                for text in pair:
                    if any(c in text for c in "\t\n\r"):
                        raise InputFormatError(
                            path, first_line + offset, text[:80],
                            "tab or line break inside a text field (the tokenizer splits on spaces only)",
                        )
                    parts.append(text.encode("utf-8"))
        records = len(parts) // 2
        text_bytes = sum(len(p) for p in parts)
    parts.append(b"\0" * TEXT_PAD)
    return b" ".join(parts), records, text_bytes
