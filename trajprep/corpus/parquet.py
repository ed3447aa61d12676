"""Corpus files as typed parquet (``trajprep export --format parquet``): the same records, one row each.

Columns follow the record layout (:data:`trajprep.corpus.layout.RECORD_FIELDS`): integers, strings,
a boolean, and the trajectories as list columns of ``[x, y]`` pairs (float64 metres — the JSON file's
6-decimal values — or int64 pixels). Each chunk of lines the export builds becomes one row group,
parsed from the very bytes a JSON file would hold, so the manifest's ``content_sha256`` of a parquet
file is the sha256 of the JSON Lines file with the same records. Row groups are cut every
:data:`ROW_GROUP_BYTES` of that content, so the bytes are the same for any ``--jobs``. Compression is
parquet's own zstd.

>>> record_schema("pixel").field("obs_traj").type
ListType(list<item: list<item: int64>>)
"""

from __future__ import annotations

import hashlib
import io
import os
from types import TracebackType

import pyarrow as pa

from trajprep.corpus.chat import ChatForm
from trajprep.corpus.layout import TURNS, record_fields
from trajprep.corpus.writer import ExportError, FileStats
from trajprep.outputs import OutputDir

PARQUET_COMPRESSION = "zstd"
PARQUET_COMPRESSION_LEVEL = 3
# A row group holds the lines of about this many bytes of JSON, cut at the first line end past it:
# the cut depends on the content only, never on how the runners hand the bytes over (--jobs).
ROW_GROUP_BYTES = 16 << 20


# a chat record's turn list (trajprep.corpus.chat)
TURNS_TYPE = pa.list_(pa.struct([("role", pa.string()), ("content", pa.string())]))


def record_schema(units: str, chat: ChatForm | None = None) -> pa.Schema:
    """The columns of a corpus file's records in ``units`` (``meter`` or ``pixel``); a chat form's
    records have lists of ``{role, content}`` structs instead of the two texts."""
    coordinate = pa.float64() if units == "meter" else pa.int64()
    types = {
        "id": pa.int64(), "type": pa.string(), "scene": pa.string(), "frame": pa.int64(), "n_ped": pa.int64(),
        "ped_id": pa.int64(), "non_linear_ped": pa.bool_(), "obs_traj": pa.list_(pa.list_(coordinate)),
        "pred_traj": pa.list_(pa.list_(coordinate)), "observation": pa.string(), "forecast": pa.string(),
    }
    fields = record_fields(chat)
    if any(f.kind != TURNS and f.key not in types for f in fields):
        raise ExportError("the parquet schema does not match the record layout")
    return pa.schema([(f.key, TURNS_TYPE if f.kind == TURNS else types[f.key]) for f in fields])


def json_lines_table(lines: bytes | bytearray | memoryview, schema: pa.Schema, block_bytes: int = 1 << 20, threads: bool = True) -> pa.Table:
    r"""Whole JSON lines of corpus records as a table of ``schema`` (a key outside it is an error).

    ``block_bytes``: pyarrow parses in blocks of about this size (1 MiB: ~120 k records/s on one core
    here, against ~105 k/s for one block of 4 MiB); ``threads=False`` keeps to the calling thread.

    >>> json_lines_table(b'{"id": 0, "type": "forecast", "scene": "s", "frame": 0, "n_ped": 1, "ped_id": 0, "non_linear_ped": false, '
    ...                  b'"obs_traj": [[1.5, 2.0]], "pred_traj": [], "observation": "o", "forecast": "f"}\n', record_schema("meter")).num_rows
    1
    """
    import pyarrow.json as pj

    options = pj.ParseOptions(explicit_schema=schema, unexpected_field_behavior="error")
    read = pj.ReadOptions(block_size=block_bytes, use_threads=threads)
    return pj.read_json(io.BytesIO(lines), read_options=read, parse_options=options).select(schema.names).cast(schema)


class ParquetSink:
    """One parquet file, written atomically and durably (like :class:`trajprep.corpus.writer.FileSink`),
    from whole JSON lines handed to :meth:`write`."""

    plain = False  # the runners hand over bytes with write(), never by offset

    def __init__(self, out: OutputDir, name: str, units: str, whole: "hashlib._Hash | None" = None) -> None:
        self.target = out.root / name
        self.schema = record_schema(units)
        self._atomic = out.atomic(name)
        self._content = hashlib.sha256()
        self._whole = whole
        self._content_size = 0
        self._pending = bytearray()
        self.stats: FileStats | None = None

    def __enter__(self) -> "ParquetSink":
        import pyarrow.parquet as pq

        self.path = self._atomic.__enter__()
        self._writer = pq.ParquetWriter(
            self.path, self.schema, compression=PARQUET_COMPRESSION, compression_level=PARQUET_COMPRESSION_LEVEL, write_statistics=True
        )
        return self

    def write(self, data) -> None:
        """Hash the lines (the JSON content); every :data:`ROW_GROUP_BYTES` of them become a row group."""
        view = memoryview(data)
        self._content.update(view)
        if self._whole is not None:
            self._whole.update(view)
        self._content_size += view.nbytes
        self._pending += view
        while len(self._pending) > ROW_GROUP_BYTES:
            end = self._pending.find(b"\n", ROW_GROUP_BYTES - 1)
            if end < 0:
                break
            self._row_group(self._pending[: end + 1])
            del self._pending[: end + 1]

    def _row_group(self, lines: bytes | bytearray) -> None:
        # one parse block per row group (the files' bytes were fixed with it)
        self._writer.write_table(json_lines_table(lines, self.schema, block_bytes=max(1 << 20, len(lines) + 1)))

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        try:
            if exc_type is None and self._pending:
                self._row_group(bytes(self._pending))
            self._writer.close()
            if exc_type is None:  # (OutputDir.atomic fsyncs the file before its rename)
                digest = hashlib.sha256()
                with open(self.path, "rb") as handle:
                    for block in iter(lambda: handle.read(1 << 20), b""):
                        digest.update(block)
                self.stats = FileStats(os.path.getsize(self.path), digest.hexdigest(), self._content_size, self._content.hexdigest())
        finally:
            self._atomic.__exit__(exc_type, exc, tb)
