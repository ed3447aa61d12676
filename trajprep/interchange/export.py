"""A store's tracks as interchange files: TrajNet++ ndjson or sgan text, one file per scene file.

What is written: the scene files of a split's folds and phases (:func:`export_split_tracks`; the
files of fold ``F`` phase ``P`` go to ``OUT/F/P/``, the Social-GAN ``datasets/<fold>/<phase>/``
layout) or of whole datasets (:func:`export_dataset_tracks`; ``OUT/<dataset>/<subset>/``). A scene
file is named ``<scene>.<ext>`` for subset ``all`` and ``<scene>_<subset>.<ext>`` otherwise, the
names of the ETH/UCY release (``biwi_eth.txt``, ``biwi_hotel_train.txt``). Each file holds every row
of its split part (its frame and agent bounds applied), sorted by (frame, agent), metres.

TrajNet++ scenes: one ``{"scene": ...}`` row per target window -- each pedestrian present at every
step of a window of :class:`~trajprep.windows.WindowOptions` (8 + 12 steps, windows with >= 2
pedestrians, 1 for the ``trajnet`` split: the corpus export's targets) is the primary pedestrian ``p`` of one scene, ``s`` and ``e`` the
window's first and last frame, ``fps`` the store's sampling rate (native fps / frame step: 2.5, and
1.5 for biwi_eth, whose frame ids step 10 at 15 fps), ``tag`` null (TrajNet++'s trajectory
categories are not computed). Scene ids count from 0 in each file.

Writes go through :class:`~trajprep.outputs.OutputDir` (kind ``tracks``: ledger, lock, atomic and
durable files; a foreign directory or file is refused, never overwritten). Every file is written to
a temporary first and renamed into place only when all are complete, so an error (a part without
metres, say) leaves the directory as it was; ``manifest.json`` goes last and lists every file of the
directory with its part, counts and sha256, and under ``exports`` each selection written there.
A re-run of a selection writes the same bytes; the files of another selection are kept
(``prune=True``: removed once this run's files are in place; docs/reliability.md). One format per
directory: another format is refused unless ``prune``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import polars as pl

from trajprep import __version__
from trajprep.errors import StoreError, TrajprepError
from trajprep.interchange.sgan import sgan_text
from trajprep.interchange.trajnetpp import TRAJNETPP_DECIMALS, TrajnetppScene, trajnetpp_text
from trajprep.outputs import OutputDir
from trajprep.splits import SplitPart, SplitSpec, get_split, split_tracks
from trajprep.store import MANIFEST as STORE_MANIFEST, TrackStore
from trajprep.windows import WindowOptions, build_windows

FORMATS: dict[str, str] = {"trajnetpp": "ndjson", "sgan": "txt"}  # format -> file extension
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 2  # 2: every file of the directory, the selections under "exports"; 1 (read too): one selection
COLUMNS = ("frame", "agent_id", "x", "y")


@dataclass(frozen=True)
class TracksExportOptions:
    """``format``: ``trajnetpp`` or ``sgan``. ``decimals``: positions rounded to this many decimals
    (Python's ``round``); the default is each format's usual: 2 for TrajNet++ (as its writers round),
    None (the float64 as is, exact) for sgan text. ``window``: the windows whose targets are the
    TrajNet++ scenes; None: the corpus export's for the split (``trajnet``: every test trajectory,
    min_peds 1), else :class:`~trajprep.windows.WindowOptions`'s defaults."""

    format: str = "trajnetpp"
    decimals: int | None | str = "default"
    window: WindowOptions | None = None

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise TrajprepError(f"unknown interchange format {self.format!r}; choose from {', '.join(FORMATS)}")
        d = self.decimals
        if d != "default" and d is not None and not (isinstance(d, int) and not isinstance(d, bool) and 0 <= d <= 15):
            raise TrajprepError(f"decimals must be an integer 0..15 or None, not {d!r}")

    @property
    def precision(self) -> int | None:
        if self.decimals == "default":
            return TRAJNETPP_DECIMALS if self.format == "trajnetpp" else None
        return self.decimals  # type: ignore[return-value]


@dataclass(frozen=True)
class WrittenFile:
    """One interchange file: its path under OUT, the part it holds and what it counts."""

    path: str
    part: SplitPart
    rows: int
    agents: int
    scenes: int  # TrajNet++ scene rows (0 for sgan text)


def file_stem(part: SplitPart) -> str:
    """``biwi_eth`` (subset ``all``) or ``biwi_eth_train``: the ETH/UCY release's file names."""
    return part.scene if part.subset == "all" else f"{part.scene}_{part.subset}"


def export_split_tracks(
    store: TrackStore | Path | str,
    out: Path | str,
    split: str | SplitSpec,
    folds: Sequence[str] | None = None,
    phases: Sequence[str] | None = None,
    options: TracksExportOptions = TracksExportOptions(),
    prune: bool = False,
) -> dict:
    """Write the scene files of ``split``'s ``folds`` × ``phases`` (default: all) to ``OUT/fold/phase/``;
    returns the manifest. The store must hold every part (a :class:`~trajprep.errors.StoreError` names
    a missing one). Files of another selection in ``out`` are kept, or removed with ``prune``."""
    # the corpus export's check of a split's folds and phases against a store, and its windows
    from trajprep.corpus.export import default_window, split_phases

    store = store if isinstance(store, TrackStore) else TrackStore.open(store)
    if options.window is None:
        options = replace(options, window=default_window(get_split(split, store=store).name))
    ext = FORMATS[options.format]
    entries = [
        (f"{spec.fold}/{spec.phase}/{file_stem(part)}.{ext}", part)
        for spec in split_phases(store, split, folds, phases)
        for part in spec.parts
    ]
    selection = {"split": get_split(split, store=store).name, "folds": list(dict.fromkeys(p.split("/")[0] for p, _ in entries)),
                 "phases": list(dict.fromkeys(p.split("/")[1] for p, _ in entries))}
    return _export(store, Path(out), entries, selection, options, prune)


def export_dataset_tracks(
    store: TrackStore | Path | str,
    out: Path | str,
    datasets: Sequence[str] | None = None,
    options: TracksExportOptions = TracksExportOptions(),
    prune: bool = False,
) -> dict:
    """Write every scene file of ``datasets`` (default: all of the store) to ``OUT/dataset/subset/``;
    returns the manifest (files of another selection: as :func:`export_split_tracks`)."""
    store = store if isinstance(store, TrackStore) else TrackStore.open(store)
    if options.window is None:
        options = replace(options, window=WindowOptions())
    datasets = list(datasets) if datasets else store.datasets
    for name in datasets:
        if name not in store.datasets:
            raise StoreError(f"{store.root}: dataset {name!r} not ingested (have: {', '.join(store.datasets)})")
    ext = FORMATS[options.format]
    entries = [
        (f"{s.dataset}/{s.subset}/{file_stem(SplitPart(s.dataset, s.scene, s.subset))}.{ext}", SplitPart(s.dataset, s.scene, s.subset))
        for name in datasets
        for s in store.scenes(name)
    ]
    return _export(store, Path(out), entries, {"datasets": datasets}, options, prune)


def check_part(store: TrackStore, part: SplitPart, tracks: pl.DataFrame | None = None) -> None:
    """Refuse a part with no rows or with rows whose metres are unknown (a StoreError naming it)."""
    tracks = split_tracks(store, part, ("x", "y")) if tracks is None else tracks
    where = f"{store.root}: {part.dataset}/{part.scene}/{part.subset}"
    if tracks.height == 0:
        raise StoreError(f"{where}: no track rows in this part; nothing to write")
    if tracks["x"].null_count() or tracks["y"].null_count():
        raise StoreError(f"{where}: metre coordinates unknown for some rows (no scale or homography); interchange files hold metres")


def part_text(store: TrackStore, part: SplitPart, options: TracksExportOptions) -> tuple[str, WrittenFile]:
    """The text of one part's file in ``options.format`` and what it holds (path left empty)."""
    tracks = split_tracks(store, part, COLUMNS)
    check_part(store, part, tracks)
    frames = tracks["frame"].to_numpy()
    agents = tracks["agent_id"].to_numpy()
    xy = tracks.select("x", "y").to_numpy()
    scenes: list[TrajnetppScene] = []
    if options.format == "trajnetpp":
        scene = store.scene(part.dataset, part.scene, part.subset)
        scenes = target_scenes(frames, agents, xy, part.scene, scene.native_fps / scene.frame_step, options.window or WindowOptions())
        text = trajnetpp_text(frames, agents, xy, scenes, options.precision)
    else:
        text = sgan_text(frames, agents, xy, options.precision)
    return text, WrittenFile("", part, tracks.height, int(np.unique(agents).size), len(scenes))


def target_scenes(frames: np.ndarray, agents: np.ndarray, xy: np.ndarray, scene: str, fps: float,
                  window: WindowOptions = WindowOptions()) -> list[TrajnetppScene]:
    """One TrajNet++ scene per target window of the rows: primary pedestrian, first and last frame.

    >>> f = np.repeat(np.arange(0, 200, 10), 2); a = np.tile([1, 2], 20); xy = np.zeros((40, 2))
    >>> [(s.id, s.p, s.s, s.e) for s in target_scenes(f, a, xy, "toy", 2.5)]
    [(0, 1, 0, 190), (1, 2, 0, 190)]
    """
    w = build_windows(frames, agents, xy, scene=scene, options=window)
    if w.num_peds == 0:
        return []
    unique_frames = np.unique(frames)
    start = w.frame[w.window_index]
    end = unique_frames[np.searchsorted(unique_frames, start) + window.seq_len - 1]
    fps_value = float(fps)
    return [TrajnetppScene(i, p, s, e, fps_value, None, 0) for i, (p, s, e) in enumerate(zip(w.agent_id.tolist(), start.tolist(), end.tolist()))]


def _export(store: TrackStore, out: Path, entries: list[tuple[str, SplitPart]], selection: dict, options: TracksExportOptions, prune: bool) -> dict:
    names = [rel for rel, _ in entries]
    if len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise TrajprepError(f"{out / twice}: two parts of the selection would be written to one file")
    protected = {"the store": store.root, "the data root": store.data_root}
    with OutputDir(store.root, "store", shared=True):
        for _, part in entries:
            check_part(store, part)  # before the output is touched (a directory made, a file claimed)
        with OutputDir(out, "tracks", protected=protected) as od:
            earlier = _earlier(od, options, prune)
            written = _write_files(store, od, entries, options)
            others = od.settle({*names, MANIFEST}, prune)
            export = _export_record(store, options, selection, written)
            manifest = _manifest(od, options, earlier, export, written, others.removed)
            od.write_text(MANIFEST, json.dumps(manifest, indent=1) + "\n")
    return manifest


def _earlier(od: OutputDir, options: TracksExportOptions, prune: bool) -> dict:
    """The manifest of the directory's earlier exports (as version 2), or an empty one. Another
    format than this run's is refused (one format per directory: a loader reads every file of a
    phase folder) unless ``prune``, which replaces it."""
    empty = {"exports": [], "files": {}}
    if not od.owns(MANIFEST) or not (od.root / MANIFEST).is_file():
        return empty
    path = od.root / MANIFEST
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        version = old["format_version"]
        files = old["files"]
        if version == 1:
            keys = ("selection", "decimals", "window", "store", "store_manifest_sha256")
            old["exports"] = [{**{k: old[k] for k in keys if k in old}, "files": list(files)}]
        elif version != MANIFEST_FORMAT:
            raise ValueError(f"format_version {version}")
        exports = old["exports"]
        if not isinstance(files, dict) or not isinstance(exports, list):
            raise ValueError("files or exports of the wrong type")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        if prune:
            return empty
        raise TrajprepError(f"{path}: unreadable tracks manifest ({exc}); choose another --out, or --prune to replace the directory's files") from None
    if old.get("format") != options.format:
        if prune:
            return empty
        raise TrajprepError(
            f"{od.root}: holds {old.get('format')} files ({len(files)}); one format per directory: "
            f"choose another --out for {options.format}, or --prune to replace them"
        )
    return {"exports": exports, "files": files}


def _write_files(store: TrackStore, od: OutputDir, entries: list[tuple[str, SplitPart]], options: TracksExportOptions) -> list[tuple[WrittenFile, str]]:
    """Every entry's file (renamed into place when all are complete; the old manifest removed first,
    as it does not describe them); (file, sha256) of each."""
    written = []
    with contextlib.ExitStack() as pending:  # the renames happen when every file is complete
        for rel, part in entries:
            text, info = part_text(store, part, options)
            data = text.encode("utf-8")
            with open(pending.enter_context(od.atomic(rel)), "wb") as f:
                f.write(data)
            written.append((WrittenFile(rel, part, info.rows, info.agents, info.scenes), hashlib.sha256(data).hexdigest()))
        if od.owns(MANIFEST):
            od.remove(MANIFEST)  # the old manifest does not describe the files renamed next
    return written


def _totals(entries: list[dict]) -> dict:
    return {"files": len(entries), "rows": sum(e["rows"] for e in entries), "scenes": sum(e.get("scenes", 0) for e in entries)}


def _export_record(store: TrackStore, options: TracksExportOptions, selection: dict, written: list[tuple[WrittenFile, str]]) -> dict:
    """One selection's record under ``exports``: what was asked, from which store, its files."""
    return {
        "selection": selection,
        "decimals": options.precision,
        **({"window": asdict(options.window)} if options.format == "trajnetpp" else {}),
        "store": str(store.root.absolute()),
        "store_manifest_sha256": hashlib.sha256((store.root / STORE_MANIFEST).read_bytes()).hexdigest(),
        "totals": {"files": len(written), "rows": sum(w.rows for w, _ in written), "scenes": sum(w.scenes for w, _ in written)},
        "files": [w.path for w, _ in written],
    }


def _manifest(od: OutputDir, options: TracksExportOptions, earlier: dict, export: dict, written: list[tuple[WrittenFile, str]], removed: Sequence[str]) -> dict:
    """What ``manifest.json`` records (module docstring): this run's files and the earlier
    selections' files still in the directory (an earlier export whose files were all written again
    or removed is dropped), this run's export last."""
    files = {
        w.path: {"part": w.part.describe(), "rows": w.rows, "agents": w.agents, **({"scenes": w.scenes} if options.format == "trajnetpp" else {}), "sha256": digest}
        for w, digest in written
    }
    exports = []
    for old in earlier["exports"]:
        left = [f for f in old.get("files", []) if f not in files and f in earlier["files"] and od.owns(f) and (od.root / f).is_file()]
        if left:
            exports.append({**old, "files": left, "totals": _totals([earlier["files"][f] for f in left])})
            files.update({f: earlier["files"][f] for f in left})
    exports.append(export)
    files = dict(sorted(files.items()))
    return {
        "format_version": MANIFEST_FORMAT,
        "trajprep_version": __version__,
        "format": options.format,
        "units": "m",
        "totals": _totals(list(files.values())),
        "exports": exports,
        "removed": list(removed),
        "files": files,
    }
