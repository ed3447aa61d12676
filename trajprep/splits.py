"""Named splits: which (dataset, scene, subset[, frame range]) parts make each fold's phases.

Each reader registers the splits of its dataset (``Reader.splits``: ``leave-one-out`` in
:mod:`trajprep.readers.eth_ucy`, ``trajnet`` in :mod:`~trajprep.readers.sdd_trajnet`, ``gcs-time`` in
:mod:`~trajprep.readers.gcs`); this module finds them.

>>> [p.scene for p in get_split("leave-one-out").parts(None, "univ", "test")]
['students001', 'students003']
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType

import polars as pl

from trajprep.errors import SplitError
from trajprep.integrity import decoding
from trajprep.readers import READERS, Reader
from trajprep.readers.base import SplitPart, SplitSpec
# Re-exported: the split functions live with the readers that register them.
from trajprep.readers.eth_ucy import ETH_UCY_SCENES, LEAVE_ONE_OUT_TEST, leave_one_out_parts
from trajprep.readers.gcs import GCS_RATIOS, gcs_parts, gcs_time_boundaries
from trajprep.readers.sdd_trajnet import trajnet_parts
from trajprep.schema import TRACK_SCHEMA, conform
from trajprep.store import TrackStore, dataset_file


def registered_splits(readers: Sequence[type[Reader]] = READERS) -> dict[str, SplitSpec]:
    """The splits ``readers`` register, by name, in reader order."""
    found: dict[str, SplitSpec] = {}
    for reader in readers:
        for spec in reader.splits:
            if spec.name in found:
                raise SplitError(f"split {spec.name!r} is registered by two readers ({found[spec.name].dataset}, {reader.name})")
            found[spec.name] = spec
    return found


SPLITS: Mapping[str, SplitSpec] = MappingProxyType(registered_splits())

# The commands' --split help: not a click.Choice, as a spec dataset's splits (``<dataset>-<split>``)
# are known only from the store (get_split(name, store=...) checks the name when the command runs).
SPLIT_HELP = f"A registered split ({', '.join(SPLITS)}) or a spec dataset's split in the store (<dataset>-<split>, docs/own-data.md)."


def get_split(name: str | SplitSpec, readers: Sequence[type[Reader]] = READERS, *, store: TrackStore | None = None) -> SplitSpec:
    """The split ``name`` registered by ``readers``; a :class:`SplitSpec` is its own answer (so a stage
    given one, e.g. :func:`trajprep.windows.phase_windows`, takes a split of readers of its caller's own).
    ``store``: also the splits of the spec datasets it holds (:func:`trajprep.readers.spec_reader.spec_readers`)."""
    if isinstance(name, SplitSpec):
        return name
    if store is not None:
        from trajprep.readers.spec_reader import spec_readers

        readers = (*readers, *spec_readers(store))
    splits = SPLITS if readers is READERS else registered_splits(readers)
    if name not in splits:
        raise SplitError(f"unknown split {name!r}; choose from {', '.join(splits)}")
    return splits[name]


def split_tracks(
    store: TrackStore, part: SplitPart, columns: Sequence[str] | None = None, frames: tuple[int, int] | None = None
) -> pl.DataFrame:
    """The tracks of one split part, sorted by (agent, frame); ``columns``: only these (and ``frame``);
    ``frames``: only the rows of frames ``lo <= frame <= hi`` (read without the rest of the part: the
    file's row-group statistics skip what lies outside where the rows allow it)."""
    if columns is not None:
        needed = ("frame", "agent_id") if part.by_agent else ("frame",)
        columns = (*(c for c in needed if c not in columns), *columns)
    if frames is None:
        return part.select(store.tracks(part.dataset, part.scene, part.subset, columns))
    lo, hi = frames
    lazy = part.select(_scene_scan(store, part).filter(pl.col("frame").is_between(lo, hi)))
    schema = TRACK_SCHEMA if columns is None else {c: TRACK_SCHEMA[c] for c in columns}
    with decoding(store.root / dataset_file(part.dataset), store.repair_command(dataset_file(part.dataset))):
        return conform(lazy.select(list(schema)).collect(), schema)


def _scene_scan(store: TrackStore, part: SplitPart) -> pl.LazyFrame:
    return store.scan(part.dataset).filter((pl.col("scene") == part.scene) & (pl.col("subset") == part.subset))


def part_frame_counts(store: TrackStore, part: SplitPart) -> pl.DataFrame:
    """``frame`` (ascending, distinct) and ``rows`` (track rows at it) of one split part."""
    lazy = part.select(_scene_scan(store, part).select("frame", "agent_id"))
    with decoding(store.root / dataset_file(part.dataset), store.repair_command(dataset_file(part.dataset))):
        return lazy.group_by("frame").agg(pl.len().alias("rows")).sort("frame").collect()


__all__ = [
    "ETH_UCY_SCENES", "GCS_RATIOS", "LEAVE_ONE_OUT_TEST", "SPLITS", "SPLIT_HELP", "SplitPart", "SplitSpec",
    "gcs_parts", "gcs_time_boundaries", "get_split", "leave_one_out_parts", "part_frame_counts", "registered_splits", "split_tracks", "trajnet_parts",
]
