"""The track store: ``tracks/<dataset>.parquet`` + ``scenes.parquet`` + ``manifest.json`` (zstd parquet).

The manifest records every file written into the store (``files``: tracks, scenes, ``captions.parquet``,
``labels/``) with its size and sha256, and a digest of itself; parquet files carry page checksums.
Opening a store checks the manifest and ``scenes.parquet``; a dataset's tracks are checked when first
read; a damaged file is a :class:`~trajprep.integrity.DamagedFileError` naming it and the command that
rebuilds it (:func:`repair_command`). ``trajprep store verify`` checks every file (:func:`verify_store`).

>>> from trajprep.store import TrackStore          # doctest: +SKIP
>>> store = TrackStore.open("store")                 # doctest: +SKIP
>>> store.tracks("eth-ucy", "biwi_eth", "all")       # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from trajprep import __version__
from trajprep.errors import StoreError, UnreadableInputError, processing
from trajprep.integrity import DamagedFileError, check_file, decoding, file_record, load_sealed, parquet_properties, read_parquet, sealed_json, write_parquet
from trajprep.outputs import OutputDir
from trajprep.paths import sha256_file
from trajprep.readers.base import Reader, SourceTables, TrackParts, check_track_convention, scenes_frame
from trajprep.schema import SCENE_SCHEMA, TRACK_SCHEMA, conform

MANIFEST = "manifest.json"
SCENES = "scenes.parquet"
TRACKS_DIR = "tracks"
# 2: file records (``files``), the manifest's own digest, parquet page checksums.
FORMAT_VERSION = 2
FILES = "files"  # manifest key: {relative path: {"size", "sha256", ...}} of every file written here
# Derived files that stay valid when tracks are re-ingested: captions are keyed by image content.
# Everything else derived from the tracks (labels/) is dropped with the old store, as it may be stale.
CAPTIONS = "captions.parquet"
KEPT_ON_REINGEST = (CAPTIONS,)


def dataset_file(dataset: str) -> str:
    return f"{TRACKS_DIR}/{dataset}.parquet"


def input_record(path: Path, data_root: Path) -> dict[str, str]:
    """The input's path under the data root and its sha256 (an unreadable file is a typed error)."""
    try:
        digest = sha256_file(path)
    except OSError as exc:
        raise UnreadableInputError(path, "input file", exc.strerror or str(exc)) from None
    return {"path": str(path.relative_to(data_root)), "sha256": digest}


def open_store_output(out: Path, data_root: Path | None = None) -> OutputDir:
    """The store directory for writing (ownership ledger, exclusive lock; never inside the data)."""
    return OutputDir(out, "store", protected={"the data root": data_root})


# The track columns parquet dictionary-encodes: those of a few values per file. Tried on coordinates,
# times and lines it is abandoned page by page, a third of the write's CPU (1.92 M crowd rows: 1.09 ->
# 0.70 CPU-s, 26.3 -> 20.7 MB; the ten built-in datasets: 42.1 -> 41.5 MB, eth-ucy's 2-decimal
# positions alone grow, 2.8 -> 3.9 MB).
DICTIONARY_COLUMNS = ("dataset", "scene", "subset", "agent_class", "generated")
TRACK_ORDER = ("scene", "subset", "agent_id", "frame")  # the rows' order in a tracks file


def sort_tracks(tracks: pl.DataFrame) -> pl.DataFrame:
    """``tracks`` in store order (:data:`TRACK_ORDER`): the rows ``tracks.sort(TRACK_ORDER)`` gives.

    Not that sort itself: it compares the scene and subset strings of every row (3 CPU-s of a 1.9 M-row
    spec ingest, more than parsing it). A reader's rows come scene by scene, so the strings are
    ranked once per run of equal (scene, subset) and numpy's stable lexsort orders the integers. The
    keys of a store's rows are unique (the readers refuse a duplicated (frame, agent) row), so any
    correct sort gives the same rows; a null key takes polars' sort, which puts nulls first.
    """
    keys = tracks.select(TRACK_ORDER)
    if tracks.height < 2 or any(keys[name].null_count() for name in TRACK_ORDER):
        return tracks.sort(list(TRACK_ORDER))
    run = keys.select(pl.struct("scene", "subset").rle_id())[:, 0].to_numpy()
    firsts = np.flatnonzero(np.concatenate(([True], run[1:] != run[:-1])))
    names = list(zip(keys["scene"].gather(firsts).to_list(), keys["subset"].gather(firsts).to_list()))
    # Python orders str by code point, polars by UTF-8 bytes: the same order
    rank = {name: i for i, name in enumerate(sorted(set(names)))}
    scene_rank = np.array([rank[name] for name in names], dtype=np.int64)[run]
    frame, agent = keys["frame"].to_numpy(), keys["agent_id"].to_numpy()
    r0, r1, a0, a1, f0, f1 = scene_rank[:-1], scene_rank[1:], agent[:-1], agent[1:], frame[:-1], frame[1:]
    if ((r1 > r0) | ((r1 == r0) & ((a1 > a0) | ((a1 == a0) & (f1 > f0))))).all():
        return tracks  # in order already (the spec reader yields its rows so): no copy of the table
    return tracks[np.lexsort((frame, agent, scene_rank))]


# The row groups of ``pq.write_table`` (pyarrow 26: ``row_group_size=None`` is min(rows, 1024 * 1024)):
# a tracks file streamed scene by scene cuts its row groups at the same rows, so that its bytes are
# those of the whole table written at once.
ROW_GROUP_ROWS = 1024 * 1024


class _OutOfOrder(Exception):
    """A reader that declares ``scenes_in_store_order`` yielded a scene (or part) out of store order."""


class _TrackFile:
    """A dataset's tracks file appended scene by scene in store order, one ``ParquetWriter`` with
    :func:`~trajprep.integrity.write_parquet`'s properties; rows are buffered into row groups of
    exactly :data:`ROW_GROUP_ROWS` (the last one shorter), as ``pq.write_table`` of the whole table.

    Parquet's pages follow the Arrow chunks of a column (the writer takes a chunk in batches), so each
    row group's chunks are the whole table's: one per scene (a scene's table from one ``Tracks`` is
    one chunk; the parts of a :class:`~trajprep.readers.base.TrackParts` scene are joined into one,
    as ``Reader.read`` joins them).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows = 0
        self._writer = None
        self._schema = None
        self._pending: list[tuple[int, object]] = []  # (scene index, pyarrow.Table) not yet in a row group
        self._buffered = 0

    def add(self, scene: int, tracks: pl.DataFrame) -> None:
        import pyarrow.parquet as pq

        table = tracks.to_arrow()
        if self._writer is None:
            self._writer = pq.ParquetWriter(self.path, table.schema, **parquet_properties(DICTIONARY_COLUMNS))
            self._schema = table.schema
        self._pending.append((scene, table))
        self._buffered += table.num_rows
        self.rows += table.num_rows
        while self._buffered >= ROW_GROUP_ROWS:
            self._flush(ROW_GROUP_ROWS)

    def _flush(self, n: int) -> None:
        import pyarrow as pa

        take, left, got = [], [], 0
        for scene, table in self._pending:
            k = min(n - got, table.num_rows)
            if k > 0:
                take.append((scene, table.slice(0, k)))
            if k < table.num_rows:
                left.append((scene, table.slice(k)))
            got += k
        self._pending, self._buffered = left, self._buffered - got
        groups: list[tuple[int, list]] = []
        for scene, table in take:
            if groups and groups[-1][0] == scene:
                groups[-1][1].append(table)
            else:
                groups.append((scene, [table]))
        chunks = [tables[0] if len(tables) == 1 else pa.concat_tables(tables).combine_chunks() for _, tables in groups]
        self._writer.write_table(pa.concat_tables(chunks), row_group_size=n)

    def close(self, empty: pl.DataFrame) -> None:
        """Write the last row group and the footer (``empty``: the table of a dataset without rows,
        which ``pq.write_table`` writes as one row group of none)."""
        import pyarrow.parquet as pq

        if self._writer is None:
            self._writer = pq.ParquetWriter(self.path, empty.to_arrow().schema, **parquet_properties(DICTIONARY_COLUMNS))
        if self._buffered:
            self._flush(self._buffered)
        elif self.rows == 0:
            self._writer.write_table(empty.to_arrow() if self._schema is None else self._schema.empty_table())
        self._writer.close()


def _stream_tracks(od: OutputDir, pending: contextlib.ExitStack, name: str, reader: Reader, data_root: Path) -> tuple[Path, int, list[dict[str, object]]] | None:
    """Write ``reader``'s tracks file scene by scene (a temporary file, renamed with the others by
    ``pending``): (its temporary path, rows, scene-table rows); None, with nothing left behind, when
    the reader's scenes are not in store order (the caller then reads the dataset whole)."""
    rel = dataset_file(name)
    scene_rows: list[dict[str, object]] = []
    last: tuple[str, str] | None = None
    try:
        with contextlib.ExitStack() as mine:
            tmp = mine.enter_context(od.atomic(rel))
            out = _TrackFile(tmp)
            # closed on an error too: the reader may hold a spill directory to remove
            with contextlib.closing(reader.scenes(data_root)) as scenes:
                for index, (record, source) in enumerate(scenes):
                    key = (record.scene, record.subset)  # Python orders str as polars' sort does (code points)
                    if last is not None and key <= last:
                        raise _OutOfOrder
                    last = key
                    parts = source.parts if isinstance(source, TrackParts) else () if source is None else (source,)
                    rows = agents = 0
                    last_agent = None
                    for part in parts:
                        table = sort_tracks(conform(part.table(name, record), TRACK_SCHEMA))
                        check_track_convention(table, record)
                        if table.height:
                            ids = table["agent_id"]
                            if last_agent is not None and ids[0] <= last_agent:
                                raise _OutOfOrder  # the parts of one scene must be agent ranges in order
                            last_agent = ids[-1]
                            agents += ids.n_unique()
                        rows += table.height
                        out.add(index, table)
                    scene_rows.append({**record.row(name, data_root, None), "rows": rows, "agents": agents})
            out.close(conform(pl.DataFrame(), TRACK_SCHEMA))
            pending.push(mine.pop_all())  # renamed when every file of the store is complete
    except _OutOfOrder:
        return None
    return tmp, out.rows, scene_rows


def write_store(
    out: Path | OutputDir,
    produced: dict[str, SourceTables | Reader],
    *,
    data_root: Path,
    options: dict[str, dict[str, object]],
    input_hashes: dict[str, list[dict[str, str]]],
    fresh: bool = False,
) -> dict[str, object]:
    """Write (or extend) the store at ``out`` with the datasets in ``produced``.

    ``produced``: each dataset's tables, or its reader, which is read here one dataset at a time: a
    reader whose scenes come in store order (``Reader.in_store_order``) is written scene by
    scene, part by part, never held whole (docs/out-of-core.md); another is read whole
    (``Reader.read``), sorted and written, as a table given is.

    Datasets already in the store and not in ``produced`` are kept as they are, unless ``fresh``.
    ``options``: what each dataset was read with, ``{dataset: {option: value}}`` (a dataset missing
    from it records ``{}``). Every new file is written and fsynced under a temporary name first; only when all are complete
    are they renamed into place, and the manifest goes last, so an interrupted run leaves the old
    store readable (its manifest still describes it). Files trajprep did not write are left alone.
    """
    if not isinstance(out, OutputDir):
        with open_store_output(Path(out), data_root) as od:
            return write_store(od, produced, data_root=data_root, options=options, input_hashes=input_hashes, fresh=fresh)
    od = out
    root = od.root
    previous = read_manifest(root) if not fresh and od.owns(MANIFEST) and (root / MANIFEST).is_file() else None
    datasets_meta: dict[str, object] = dict(previous["datasets"]) if previous else {}
    files: dict[str, dict] = dict(previous[FILES]) if previous else {}
    kept_scenes: list[pl.DataFrame] = []
    if previous and any(name not in produced for name in datasets_meta):
        scenes_path = root / SCENES
        fix = repair_command(root, previous, SCENES)
        check_file(scenes_path, files.get(SCENES, {}), fix)
        with decoding(scenes_path, fix):
            old_scenes = pl.read_parquet(scenes_path)
        kept_scenes = [old_scenes.filter(pl.col("dataset") == name) for name in datasets_meta if name not in produced]
    with contextlib.ExitStack() as pending:  # renames happen when every file is complete
        for name, source in produced.items():
            streamed = None
            if isinstance(source, Reader):
                with processing(data_root / name):
                    streamed = _stream_tracks(od, pending, name, source, data_root) if source.in_store_order(data_root) else None
                    tables = source.read(data_root) if streamed is None else None
            else:
                tables = source
            if streamed is None:
                tracks = sort_tracks(tables.tracks)
                tmp = pending.enter_context(od.atomic(dataset_file(name)))
                write_parquet(tracks, tmp, dictionary=DICTIONARY_COLUMNS)
                rows, dataset_scenes = tracks.height, tables.scenes
                del tracks, tables
            else:
                tmp, rows, scene_rows = streamed
                dataset_scenes = conform(scenes_frame(scene_rows), SCENE_SCHEMA)
            files[dataset_file(name)] = file_record(tmp)
            datasets_meta[name] = {
                "file": dataset_file(name),
                "rows": rows,
                "scenes": dataset_scenes.height,
                "agents": int(dataset_scenes["agents"].sum()),
                "inputs": input_hashes[name],
                "options": options.get(name, {}),
            }
            kept_scenes.append(dataset_scenes)
        scenes = pl.concat([conform(s, SCENE_SCHEMA) for s in kept_scenes]).sort(["dataset", "scene", "subset"])
        tmp = pending.enter_context(od.atomic(SCENES))
        write_parquet(scenes, tmp)
        files[SCENES] = file_record(tmp)
    # Now stale: tracks of datasets dropped by `fresh`, and everything derived from tracks except
    # the captions (keyed by image content).
    current = {MANIFEST, SCENES, *KEPT_ON_REINGEST, *(dataset_file(d) for d in datasets_meta)}
    for rel in KEPT_ON_REINGEST:
        if rel not in files and od.owns(rel) and (root / rel).is_file():
            files.update(_kept_record(od, rel))
    manifest = {
        "format_version": FORMAT_VERSION,
        "trajprep_version": __version__,
        "data_root": str(data_root),
        "datasets": dict(sorted(datasets_meta.items())),
        FILES: {rel: record for rel, record in sorted(files.items()) if rel in current},
    }
    manifest = write_manifest(od, manifest)
    for rel in od.owned():
        if rel not in current:
            od.remove(rel)
    return manifest


def _kept_record(od: OutputDir, rel: str) -> dict[str, dict]:
    """The record of a file a rebuild of the store keeps (``--overwrite``): the old manifest's when
    the file still matches it; a new one for a file of a store written before files were recorded
    (format 1, so nothing to check it against) if it decodes; none for a file that does not match its
    old record — reading it then says it is not recorded, with the command that makes it again."""
    path = od.root / rel
    try:
        old = read_manifest(od.root)
    except (StoreError, DamagedFileError):  # none, format 1, or damaged
        old = None
    if old is not None:
        record = old.get(FILES, {}).get(rel)
        return {} if record is None or damage(od.root, old, rel) is not None else {rel: record}
    try:
        pl.read_parquet_schema(path)
    except Exception:  # noqa: BLE001 - any decoding failure: left unrecorded (see above)
        return {}
    return {rel: file_record(path)}


def damage(store: Path, manifest: dict, rel: str) -> DamagedFileError | None:
    """Why the store file ``rel`` does not match its record (size and sha256), or None."""
    record = manifest.get(FILES, {}).get(rel)
    fix = repair_command(store, manifest, rel)
    if record is None:
        return DamagedFileError(Path(store) / rel, f"not recorded in {Path(store) / MANIFEST}", fix)
    try:
        check_file(Path(store) / rel, record, fix)
    except DamagedFileError as exc:
        return exc
    return None


def write_manifest(od: OutputDir, manifest: dict) -> dict:
    """Write the store's manifest (sealed with its own digest) atomically; returns what was written."""
    text, sealed = sealed_json(manifest)
    od.write_text(MANIFEST, text)
    return sealed


def record_file(od: OutputDir, rel: str, record: dict[str, object]) -> dict:
    """Enter ``rel`` (just written into the store ``od``, whose exclusive lock is held) in the
    manifest's file records; ``record``: :func:`~trajprep.integrity.file_record` and any extras."""
    manifest = read_manifest(od.root)
    manifest[FILES] = dict(sorted({**manifest.get(FILES, {}), rel: record}.items()))
    return write_manifest(od, manifest)


def _quoted(args: Sequence[str]) -> str:
    import shlex

    return "`" + " ".join(shlex.quote(str(a)) for a in args) + "`"


def repair_command(store: Path, manifest: dict, rel: str) -> str:
    """What to run when the store file ``rel`` is damaged (the tail of a :class:`DamagedFileError`)."""
    store = Path(store)
    datasets = list(manifest.get("datasets", {}))

    def recorded(name: str) -> dict:
        return manifest["datasets"].get(name, {}).get("options", {})

    def ingest(*names: str) -> list[object]:
        # the reader options the CLI has, as recorded, so that the rebuild reads what was read
        options = [f"--gcs-max-frame={o['gcs_max_frame']}" for d in names if "gcs_max_frame" in (o := recorded(d))]
        return ["trajprep", "ingest", "--data", manifest.get("data_root", "DATA"), "--out", store, *options[:1]]

    def named(*names: str) -> list[object]:
        # a spec dataset is named by its spec file (as recorded), a built-in one by its name
        return [f"--spec={recorded(d)['spec']['path']}" if isinstance(recorded(d).get("spec"), dict) else d for d in names]

    if rel.startswith(f"{TRACKS_DIR}/"):
        # ingest rebuilds a dataset whose tracks file does not match its record
        return f"run {_quoted([*ingest(Path(rel).stem), *named(Path(rel).stem)])} to rebuild it"
    if rel == CAPTIONS:
        made = manifest.get(FILES, {}).get(rel, {}).get("datasets") or {}
        caption = ["trajprep", "caption", "--store", store, "--datasets"]
        by_options: dict[tuple[str, ...], list[str]] = {}
        for dataset, options in made.items():
            by_options.setdefault(tuple(options), []).append(dataset)
        if len(by_options) == 1:
            (options, held), = by_options.items()
            return f"run {_quoted([*caption, ','.join(held), *options])} to caption them again"
        # one run must cover every dataset the file held (it replaces the file); then each option set
        first = _quoted([*caption, ",".join(made or datasets)])
        rest = [_quoted([*caption, ",".join(ds), *opts]) for opts, ds in by_options.items() if opts]
        return f"run {first}" + (f", then {' and '.join(rest)}" if rest else "") + " to caption them again"
    if rel.startswith("labels/"):
        parts = Path(rel).parts  # labels/<split>/<profile>/<fold>-<phase>.parquet
        if len(parts) == 4:
            fold, _, phase = Path(parts[3]).stem.rpartition("-")
            return f"run {_quoted(['trajprep', 'label', '--store', store, '--split', parts[1], '--profile', parts[2], '--folds', fold, '--phases', phase])} to write it again"
    return f"run {_quoted([*ingest(*datasets), '--overwrite', *named(*datasets)])} to rebuild the store"


class StoreFormatError(StoreError):
    """The store was written by a trajprep of another store format; ``datasets``: the ones it holds."""

    def __init__(self, message: str, datasets: list[str]) -> None:
        super().__init__(message)
        self.datasets = datasets


def read_manifest(store: Path) -> dict:
    """The store's manifest, checked against its own digest (a damaged one names the fix)."""
    path = Path(store) / MANIFEST
    if not path.is_file():
        raise StoreError(f"{store}: not a track store (no {MANIFEST}); run `trajprep ingest --out {store}` first")
    manifest = load_sealed(path, lambda: _manifest_fix(Path(store)), required=False)
    if manifest.get("format_version") != FORMAT_VERSION:
        datasets = list(manifest.get("datasets", {})) or ["DATASET"]
        again = _quoted(["trajprep", "ingest", "--data", manifest.get("data_root", "DATA"), "--out", store, "--overwrite", *datasets])
        raise StoreFormatError(f"{path}: store format {manifest.get('format_version')}, this trajprep reads {FORMAT_VERSION}; run {again}", list(manifest.get("datasets", {})))
    if manifest.get("manifest_sha256") is None:
        raise DamagedFileError(path, "no manifest_sha256", _manifest_fix(Path(store)))
    return manifest


def _manifest_fix(store: Path) -> str:
    """The fix of a damaged manifest: re-ingest the datasets whose tracks the ledger lists (the
    manifest itself cannot be trusted for their names, nor for the data root)."""
    try:
        owned = (OutputDir.read_ledger(store) or {}).get("files", [])
    except Exception:  # noqa: BLE001 - an unreadable ledger only loses the dataset names
        owned = []
    datasets = [Path(r).stem for r in owned if r.startswith(f"{TRACKS_DIR}/") and r.endswith(".parquet")] or ["DATASET"]
    return f"run {_quoted(['trajprep', 'ingest', '--out', store, '--overwrite', *datasets])} (with --data if it was ingested with it) to rebuild the store"


@dataclass(frozen=True)
class Scene:
    """One (dataset, scene, subset) of the store with its metadata."""

    dataset: str
    scene: str
    subset: str
    source_file: str
    native_fps: float
    frame_step: int
    units: str
    homography: np.ndarray | None
    image_path: Path | None
    image_group: str | None
    image_width: int | None
    image_height: int | None
    metadata: dict
    rows: int
    agents: int

    @property
    def sample_step_s(self) -> float:
        """Seconds between two consecutive samples of a track: ``frame_step / native_fps``, or the
        resampling period where the grid is not a whole number of native frames (metadata ``resampling``)."""
        resampling = self.metadata.get("resampling")
        if isinstance(resampling, dict) and resampling.get("step_s"):
            return float(resampling["step_s"])
        return self.frame_step / self.native_fps


class TrackStore:
    """Read access to a track store directory."""

    def __init__(self, root: Path, manifest: dict) -> None:
        self.root = Path(root)
        self.manifest = manifest
        self.data_root = Path(manifest["data_root"])
        self._verified: dict[str, str] = {}  # relative path -> sha256, checked against the manifest
        with decoding(self.root / SCENES, self.repair_command(SCENES)):
            self._scenes = pl.read_parquet(self.verified(SCENES))

    def repair_command(self, rel: str) -> str:
        return repair_command(self.root, self.manifest, rel)

    def record(self, rel: str) -> dict | None:
        """The manifest's record (size, sha256) of the store file ``rel``, or None if it has none."""
        return self.manifest.get(FILES, {}).get(rel)

    def verified(self, rel: str) -> Path:
        """The path of the store file ``rel`` once its size and sha256 equal the manifest's record
        (checked once per :class:`TrackStore`; a file this store reads is small next to the work on it)."""
        path = self.root / rel
        if rel not in self._verified:
            record = self.record(rel)
            if record is None:
                raise DamagedFileError(path, f"not recorded in {self.root / MANIFEST}", self.repair_command(rel))
            self._verified[rel] = check_file(path, record, self.repair_command(rel))
        return path

    def sha256(self, rel: str) -> str:
        """The sha256 of the store file ``rel``, checked (see :meth:`verified`)."""
        self.verified(rel)
        return self._verified[rel]

    @classmethod
    def open(cls, root: str | os.PathLike[str]) -> "TrackStore":
        return cls(Path(root), read_manifest(Path(root)))

    @property
    def datasets(self) -> list[str]:
        return list(self.manifest["datasets"])

    def scenes_table(self) -> pl.DataFrame:
        return self._scenes

    def scenes(self, dataset: str | None = None) -> list[Scene]:
        table = self._scenes if dataset is None else self._scenes.filter(pl.col("dataset") == dataset)
        return [self._scene_from_row(row) for row in table.iter_rows(named=True)]

    def scene(self, dataset: str, scene: str, subset: str) -> Scene:
        table = self._scenes.filter(
            (pl.col("dataset") == dataset) & (pl.col("scene") == scene) & (pl.col("subset") == subset)
        )
        if table.height != 1:
            raise StoreError(f"{self.root}: no scene {dataset}/{scene}/{subset} in the store")
        return self._scene_from_row(table.row(0, named=True))

    def _scene_from_row(self, row: dict) -> Scene:
        h = row["homography"]
        image = row["image_path"]
        return Scene(
            dataset=row["dataset"],
            scene=row["scene"],
            subset=row["subset"],
            source_file=row["source_file"],
            native_fps=row["native_fps"],
            frame_step=row["frame_step"],
            units=row["units"],
            homography=None if h is None else np.asarray(h, dtype=np.float64).reshape(3, 3),
            image_path=None if image is None else self.data_root / image,
            image_group=row["image_group"],
            image_width=row["image_width"],
            image_height=row["image_height"],
            metadata=json.loads(row["metadata"]),
            rows=row["rows"],
            agents=row["agents"],
        )

    def scan(self, dataset: str) -> pl.LazyFrame:
        if dataset not in self.manifest["datasets"]:
            raise StoreError(f"{self.root}: dataset {dataset!r} not ingested (have: {', '.join(self.datasets)})")
        return pl.scan_parquet(self.verified(dataset_file(dataset)))

    def tracks(self, dataset: str, scene: str | None = None, subset: str | None = None, columns: Sequence[str] | None = None) -> pl.DataFrame:
        """Rows of one dataset (optionally one scene/subset), in (scene, subset, agent, frame) order;
        ``columns``: only these (read from the file alone: far quicker than every column)."""
        lazy = self.scan(dataset)
        if scene is not None:
            lazy = lazy.filter(pl.col("scene") == scene)
        if subset is not None:
            lazy = lazy.filter(pl.col("subset") == subset)
        schema = TRACK_SCHEMA
        if columns is not None:
            unknown = [c for c in columns if c not in TRACK_SCHEMA]
            if unknown:
                raise StoreError(f"{self.root / dataset_file(dataset)}: no track column {', '.join(unknown)} (columns: {', '.join(TRACK_SCHEMA)})")
            schema = {c: TRACK_SCHEMA[c] for c in columns}
            stored = lazy.collect_schema()
            lazy = lazy.select([c for c in columns if c in stored])
        with decoding(self.root / dataset_file(dataset), self.repair_command(dataset_file(dataset))):
            return conform(lazy.collect(), schema)


@dataclass(frozen=True)
class FileCheck:
    """One file of a store as :func:`verify_store` found it: ``problem`` is None when it is intact."""

    rel: str
    size: int | None
    problem: DamagedFileError | None


def verify_store(store: str | os.PathLike[str]) -> list[FileCheck]:
    """Check every file of a store: the manifest against its own digest, each recorded file's size and
    sha256, every parquet file decoded in full with its page checksums verified, and that every file
    trajprep's ledger lists is recorded. A damaged manifest raises (nothing else can be checked)."""
    root = Path(store)
    with OutputDir(root, "store", shared=True):  # no writer (ingest, caption, label) meanwhile
        return _verify_store(root)


def _verify_store(root: Path) -> list[FileCheck]:
    manifest = read_manifest(root)
    checks = [FileCheck(MANIFEST, (root / MANIFEST).stat().st_size, None)]
    records = manifest.get(FILES, {})
    for rel in sorted(records):
        problem = damage(root, manifest, rel)
        if problem is None and rel.endswith(".parquet"):
            try:
                read_parquet(root / rel, repair_command(root, manifest, rel))
            except DamagedFileError as exc:
                problem = exc
        size = (root / rel).stat().st_size if (root / rel).is_file() else None
        checks.append(FileCheck(rel, size, problem))
    ledger = OutputDir.read_ledger(root) or {"files": []}
    for rel in ledger["files"]:
        if rel not in records and rel != MANIFEST and (root / rel).is_file():
            problem = DamagedFileError(root / rel, f"not recorded in {root / MANIFEST}", repair_command(root, manifest, rel))
            checks.append(FileCheck(rel, (root / rel).stat().st_size, problem))
    return checks
