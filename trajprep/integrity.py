"""Damage detection for the files trajprep writes and reads back: size + sha256 records, parquet page
checksums, and the one-line error that names a damaged file and the command that rebuilds it.

A disk or copy fault can change bytes in the middle of a file. A parquet file then either fails to
decompress somewhere, decodes to other numbers, or decodes fine in the columns one happens to read —
so trajprep never relies on the decoder to notice:

- every store file is recorded in the store's ``manifest.json`` (``files``: size and sha256, see
  :mod:`trajprep.store`) and checked against that record before it is read;
- parquet files are written with page checksums (CRC32 per data page); ``trajprep store verify``
  reads every page with their verification on (:func:`read_parquet`, pyarrow). The commands that read
  a store check the whole file's sha256 first and then read it with polars: importing pyarrow on
  that path alone would cost ~0.2 s, a quarter of ``export --phases test`` of a fold, while the
  sha256 already covers every byte (footer included, which page checksums do not); a decoding
  failure after the check (the file changed meanwhile) is still this error (:func:`decoding`);
- a mismatch is :class:`DamagedFileError`: ``PATH: damaged (WHY); run `FIX```, exit 2 from the CLI.

>>> import tempfile, pathlib
>>> p = pathlib.Path(tempfile.mkdtemp()) / "a.bin"
>>> _ = p.write_bytes(b"abc")
>>> record = file_record(p)
>>> check_file(p, record, "re-create it")[:12]
'ba7816bf8f01'
>>> _ = p.write_bytes(b"abd")
>>> check_file(p, record, "re-create it")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
trajprep.integrity.DamagedFileError: ...a.bin: damaged (sha256 ba7816bf8f01... recorded, now a52d159f262b...); re-create it
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import polars as pl

from trajprep.errors import TrajprepError
from trajprep.paths import sha256_file

_SHOWN_HEX = 12  # digits of a sha256 shown in messages
DIGEST_KEY = "manifest_sha256"  # a JSON manifest's digest of itself (see :func:`sealed_json`)


class DamagedFileError(TrajprepError):
    """A file trajprep wrote no longer holds the bytes it wrote (or cannot be decoded): it names the
    file, what differs, and the command that rebuilds it."""

    def __init__(self, path: Path | str, reason: str, fix: str) -> None:
        self.path = Path(path)
        self.reason = reason
        self.fix = fix
        super().__init__(f"{self.path}: damaged ({reason}); {fix}")


def file_record(path: Path) -> dict[str, object]:
    """``{"size": bytes, "sha256": hex}`` of a file as it is now."""
    return {"size": os.stat(path).st_size, "sha256": sha256_file(path)}


def _short(digest: object) -> str:
    return str(digest)[:_SHOWN_HEX] + "..."


def check_size(path: Path, record: dict, fix: str) -> None:
    """The file exists and has its recorded size (a stat: microseconds)."""
    try:
        size = os.stat(path).st_size
    except FileNotFoundError:
        raise DamagedFileError(path, "missing", fix) from None
    if size != record.get("size"):
        raise DamagedFileError(path, f"{size:,} bytes, {record.get('size'):,} recorded", fix)


def check_file(path: Path, record: dict, fix: str) -> str:
    """The file has its recorded size and sha256 (one read of the whole file); returns the sha256."""
    check_size(path, record, fix)
    try:
        digest = sha256_file(path)
    except OSError as exc:
        raise DamagedFileError(path, f"cannot read it: {exc.strerror or exc}", fix) from None
    if digest != record.get("sha256"):
        raise DamagedFileError(path, f"sha256 {_short(record.get('sha256'))} recorded, now {_short(digest)}", fix)
    return digest


def write_parquet(frame: pl.DataFrame, path: Path, *, dictionary: bool | Sequence[str] = True) -> None:
    """Write ``frame`` as zstd parquet with a CRC32 checksum on every data page (pyarrow: polars'
    own writer has no page checksums). ``dictionary``: the columns to dictionary-encode (all: True)."""
    import pyarrow.parquet as pq

    pq.write_table(frame.to_arrow(), path, **parquet_properties(dictionary))


def parquet_properties(dictionary: bool | Sequence[str] = True) -> dict[str, object]:
    """The writer properties of :func:`write_parquet` (``pq.write_table`` and ``pq.ParquetWriter``
    take the same ones: a file appended row group by row group is the file ``write_parquet`` makes)."""
    return {"compression": "zstd", "write_statistics": True, "write_page_checksum": True,
            "use_dictionary": dictionary if isinstance(dictionary, bool) else list(dictionary)}


@contextlib.contextmanager
def parquet_appender(path: Path, *, dictionary: bool | Sequence[str] = True) -> Iterator[Callable[[pl.DataFrame], None]]:
    """A function appending tables of one schema to the parquet file ``path``, one or more row
    groups each, written as :func:`write_parquet` writes (one table appended gives its bytes): a
    table too big for memory goes out piece by piece. The file is complete when the block ends."""
    import pyarrow.parquet as pq

    writer: list[pq.ParquetWriter] = []

    def append(frame: pl.DataFrame) -> None:
        table = frame.to_arrow()
        if not writer:
            writer.append(pq.ParquetWriter(path, table.schema, **parquet_properties(dictionary)))
        writer[0].write_table(table)

    try:
        yield append
    finally:
        if writer:
            writer[0].close()


def read_parquet(
    path: Path, fix: str, *, columns: Sequence[str] | None = None, filters: list[tuple] | None = None
) -> pl.DataFrame:
    """Read a parquet file trajprep wrote with its page checksums verified; any decoding failure is
    :class:`DamagedFileError` (the file was checked or written by trajprep, so it is damage, not a bug)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, columns=list(columns) if columns is not None else None, filters=filters, page_checksum_verification=True)
    except FileNotFoundError:
        raise DamagedFileError(path, "missing", fix) from None
    except (OSError, pa.ArrowException, ValueError) as exc:  # pyarrow: ArrowInvalid, OSError (CRC), ...
        raise DamagedFileError(path, f"unreadable parquet: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", fix) from None
    return pl.from_arrow(table)  # type: ignore[return-value]


@contextlib.contextmanager
def decoding(path: Path, fix: str) -> Iterator[None]:
    """Reading a file that was checked (or written) by trajprep: a decoder error is damage (the file
    changed after the check), not a bug — :class:`DamagedFileError`."""
    try:
        yield
    except FileNotFoundError:
        raise DamagedFileError(path, "missing", fix) from None
    except (pl.exceptions.PolarsError, OSError) as exc:
        raise DamagedFileError(path, f"unreadable parquet: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", fix) from None


def _marker() -> str:
    return f',\n  "{DIGEST_KEY}": "'


def sealed_json(manifest: dict) -> tuple[str, dict]:
    """The text of ``manifest`` (indented JSON) sealed with :data:`DIGEST_KEY`, the sha256 of the
    text without that last entry — so a changed byte that still parses as JSON (a digit of a
    recorded sha256, a size) is detected too (:func:`load_sealed`), and checking it costs one hash of
    the bytes, no second serialisation; and the manifest as sealed.

    >>> text, sealed = sealed_json({"a": 1})
    >>> text.splitlines()[-2].startswith('  "manifest_sha256": "')
    True
    """
    body = {k: v for k, v in manifest.items() if k != DIGEST_KEY}
    plain = json.dumps(body, indent=2)
    digest = hashlib.sha256(plain.encode()).hexdigest()
    return f'{plain[:-2]}{_marker()}{digest}"\n}}\n', {**body, DIGEST_KEY: digest}


def load_sealed(path: Path, fix: str | Callable[[], str], *, required: bool = True) -> dict:
    """A JSON manifest written with :func:`sealed_json`, checked; a damaged one is :class:`DamagedFileError`
    (``fix``: its advice, or a function making it — called only then).
    ``required=False``: a manifest without the digest (written by an older trajprep) is accepted."""
    try:
        return _load_sealed(path, "" if callable(fix) else fix, required)
    except DamagedFileError as exc:
        if callable(fix):
            raise DamagedFileError(exc.path, exc.reason, fix()) from None
        raise


def json_object(data: bytes, path: Path | str, fix: str) -> tuple[dict, str]:
    """The JSON object a file's bytes hold, and its text; a :class:`DamagedFileError` (with ``fix``)
    where they are not UTF-8, not JSON or not an object."""
    try:
        text = data.decode("utf-8")
        value = json.loads(text)
    except UnicodeDecodeError as exc:
        raise DamagedFileError(Path(path), f"not UTF-8 text at byte {exc.start}", fix) from None
    except json.JSONDecodeError as exc:
        raise DamagedFileError(Path(path), f"not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", fix) from None
    if not isinstance(value, dict):
        raise DamagedFileError(Path(path), "not a JSON object", fix)
    return value, text


def _load_sealed(path: Path, fix: str, required: bool) -> dict:
    manifest, text = json_object(path.read_bytes(), path, fix)
    recorded = manifest.get(DIGEST_KEY)
    if recorded is None:
        if required:
            raise DamagedFileError(path, f"no {DIGEST_KEY}", fix)
        return manifest
    at = text.rfind(_marker())
    if at < 0 or recorded != hashlib.sha256((text[:at] + "\n}").encode()).hexdigest():
        raise DamagedFileError(path, f"its content does not match its {DIGEST_KEY}", fix)
    return manifest
