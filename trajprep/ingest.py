"""Raw files -> track store."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from trajprep import __version__
from trajprep.errors import DataCheckWarning, TrajprepError
from trajprep.readers import READERS, IngestOptions, Reader, get_reader
from trajprep.store import MANIFEST, SCENES, StoreFormatError, damage, dataset_file, input_record, open_store_output, read_manifest, write_store


VERIFY_MODES: tuple[str, ...] = ("note", "error", "off")


@dataclass(frozen=True)
class IngestResult:
    store: Path
    ingested: tuple[str, ...]   # datasets (re)built by this run
    unchanged: tuple[str, ...]  # datasets whose inputs, options and version matched the manifest
    manifest: dict


def ingest(
    data_root: Path,
    out: Path,
    datasets: Sequence[str] | None = None,
    options: IngestOptions = IngestOptions(),
    *,
    overwrite: bool = False,
    readers: Sequence[type[Reader]] = READERS,
    verify_data: str = "note",
) -> IngestResult:
    """Read ``datasets`` (default: every one of ``readers``) from ``data_root`` into the store at
    ``out`` (all or nothing).

    A dataset whose input files (by sha256), options and trajprep version match the manifest is left
    as it is unless ``overwrite``; ``overwrite`` also drops datasets not named. ``readers``: the
    registry to find datasets in (:data:`~trajprep.readers.READERS`, or a tuple with readers of one's own).
    ``verify_data``: first compare the files the readers need with the pinned manifest
    (:func:`trajprep.data.check.require_data`, sizes only: milliseconds) and name the first problem —
    as a :class:`~trajprep.errors.DataCheckWarning` (``"note"``: a copy of one's own may differ on
    purpose; the readers then judge it), as the error (``"error"``: datasets without a pinned manifest,
    a spec's, are then named in a warning as not verified), or not at all (``"off"``).
    """
    if verify_data not in VERIFY_MODES:
        raise TrajprepError(f"verify_data must be one of {', '.join(VERIFY_MODES)}, not {verify_data!r}")
    out = Path(out)
    for name in options.datasets:  # options for a dataset no reader has are a mistake, not ignored
        get_reader(name, readers)
    names = tuple(dict.fromkeys((r.name for r in readers) if datasets is None else datasets))
    chosen = {name: get_reader(name, readers)(options.datasets.get(name)) for name in names}
    if verify_data != "off":
        from trajprep.data.check import DataCheckError, require_data

        try:
            unpinned = require_data(data_root, names)
        except DataCheckError as exc:
            if verify_data == "error":
                raise
            warnings.warn(f"data check: {exc}", DataCheckWarning, stacklevel=2)
        else:
            if verify_data == "error" and unpinned:  # asked to verify: say what could not be
                warnings.warn(
                    f"data check: {', '.join(unpinned)}: no pinned manifest (a spec or a reader of one's own), files not verified; "
                    "the store records their sha256 (`trajprep data check --store STORE` compares them later)",
                    DataCheckWarning, stacklevel=2,
                )
    # every reader's input list first: a spec's glob matching nothing, a missing file... fail before
    # the store directory is touched
    inputs = {name: reader.inputs(data_root) for name, reader in chosen.items()}
    with open_store_output(out, data_root) as od:
        try:
            previous = None if overwrite or not od.owns(MANIFEST) or not (out / MANIFEST).is_file() else read_manifest(out)
        except StoreFormatError as exc:
            # a store of an older format is rebuilt by a run that reads every dataset it holds
            if any(d not in chosen for d in exc.datasets):
                raise
            previous, overwrite = None, True
        hashes: dict[str, list[dict[str, str]]] = {}
        todo: list[str] = []
        unchanged: list[str] = []
        used: dict[str, dict[str, object]] = {}
        for name, reader in chosen.items():
            hashes[name] = [input_record(p, data_root) for p in inputs[name]]
            used[name] = reader.recorded_options()  # only this reader's: another reader's option does not re-ingest it
            old = previous["datasets"].get(name) if previous else None
            same = (
                old is not None
                and previous.get("trajprep_version") == __version__
                and old.get("inputs") == hashes[name]
                and old.get("options") == used[name]
            )
            # a damaged tracks file (not the bytes ingest wrote) is rebuilt, not kept as "unchanged"
            same = same and damage(out, previous, dataset_file(name)) is None
            (unchanged if same else todo).append(name)
        if previous and unchanged and (hurt := damage(out, previous, SCENES)) is not None:
            # scenes.parquet holds every dataset's scenes: rebuilt only by reading them all again
            if any(d not in chosen for d in previous["datasets"]):
                raise hurt
            todo, unchanged = [*todo, *unchanged], []
        if not todo:
            return IngestResult(out, (), tuple(unchanged), previous)
        # the readers themselves: write_store reads one dataset at a time, scene by scene where the
        # reader yields its scenes in store order, so no dataset is held whole (docs/out-of-core.md)
        produced = {name: chosen[name] for name in todo}
        manifest = write_store(
            od, produced, data_root=data_root, options=used, input_hashes=hashes, fresh=overwrite
        )
        if any("spec" in used[name] for name in produced):
            from trajprep.captioning.user import enter_spec_captions

            # a spec's captions go where every caption is, source user (docs/own-data.md)
            if enter_spec_captions(od, [n for n in produced if "spec" in used[n]]):
                manifest = read_manifest(out)  # it records captions.parquet now
    return IngestResult(out, tuple(todo), tuple(unchanged), manifest)
