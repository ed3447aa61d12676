"""The test pedestrians of the zero-shot protocol, and the prompts directory made from them.

Windows as the supervised benchmark builds them (``WindowOptions``: 8 + 12 steps, stride 1, rounded
to 4 decimals, non-linear threshold 0.02) but kept with **one** complete pedestrian (the supervised
corpus needs two). Window *i* of a fold is ``scene_{i:04d}``, its pedestrians in the windows' order.

The coordinates are the float64 values rounded to 4 decimals, as the reference's loader hands them
to its prompts and its dump -- not the float32 the corpus formats: ``2.345`` is ``"2.34"`` in
float64 and ``"2.35"`` in float32, so the prompt strings need the float64 values.

A prompts directory (``trajprep zero-shot prompts``) holds, per fold:

- ``<fold>-requests.jsonl``: the first request of every conversation in the OpenAI Batch API format
  (``custom_id``, ``method``, ``url``, ``body``), sharded as ``<fold>-requests-00000-of-00003.jsonl``
  above :data:`BATCH_MAX_REQUESTS` lines (the Batch API's limit per file);
- ``<fold>-targets.jsonl``: one line per pedestrian (``custom_id``, window, observed and future
  points, non-linear flag) -- what ``trajprep zero-shot run`` converses about and scores against;

and ``manifest.json`` (split, units, counts, files; per fold its model and store), written last.
Prompts of other folds written earlier into the directory are kept (listed in the manifest), or
removed with ``--prune`` (:func:`write_prompts`).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trajprep import __version__
from trajprep.errors import InputFormatError, SplitError, StoreError
from trajprep.outputs import Others, fsync_dir
from trajprep.paths import atomic_path, sha256_file, write_text_atomic
from trajprep.splits import get_split, split_tracks
from trajprep.store import TrackStore
from trajprep.windows import WindowOptions, concat_windows, windows_from_tracks
from trajprep.zero.errors import ZeroShotError
from trajprep.zero.protocol import OBS_LEN, PRED_LEN, SCENE_NAME, TEMPERATURE, first_messages

# Windows with at least one complete pedestrian (the supervised benchmark needs two).
ZERO_SHOT_WINDOWS = WindowOptions(min_peds=1)
DEFAULT_MODEL = "gpt-3.5-turbo"
BATCH_URL = "/v1/chat/completions"
BATCH_MAX_REQUESTS = 50_000
PROMPTS_FORMAT = "trajprep-zero-shot-prompts"
PROMPTS_VERSION = 1
MANIFEST = "manifest.json"


@dataclass(frozen=True, eq=False)
class Target:
    """One test pedestrian of one window: the conversation's subject and its ground truth."""

    custom_id: str
    fold: str
    scene: int             # window index in the fold (scene_{scene:04d})
    ped: int               # index in the window
    num_ped: int           # pedestrians of the window
    scene_name: str | None  # the scene file
    frame: int | None      # first frame of the window
    agent_id: int | None
    obs: np.ndarray        # (8, 2) float64
    pred: np.ndarray       # (12, 2) float64
    non_linear: bool
    units: str = "m"       # of the benchmark coordinates: m or px

    def to_dict(self) -> dict[str, object]:
        return {
            "custom_id": self.custom_id, "fold": self.fold, "scene": self.scene, "ped": self.ped, "num_ped": self.num_ped,
            "scene_name": self.scene_name, "frame": self.frame, "agent_id": self.agent_id, "units": self.units,
            "obs": points_list(self.obs), "pred": points_list(self.pred), "non_linear": self.non_linear,
        }


def custom_id(fold: str, scene: int, ped: int) -> str:
    """``eth/scene_0012/ped_003``: fold, window and pedestrian."""
    return f"{fold}/{SCENE_NAME.format(scene)}/ped_{ped:03d}"


def points_list(points: np.ndarray) -> list[list[float]]:
    """(T, 2) float64 -> nested lists of floats, each the shortest repr of its float64 value."""
    return [[float(x), float(y)] for x, y in np.asarray(points, dtype=np.float64)]


def split_units(store: TrackStore, split: str, fold: str, phase: str = "test") -> str:
    """``m`` or ``px``: the benchmark units of a fold's scene files (one kind per fold)."""
    parts = get_split(split, store=store).parts(store, fold, phase)
    if not parts:
        raise SplitError(f"the store has no data for {split} fold {fold} phase {phase}; ingest its dataset first")
    units = {store.scene(p.dataset, p.scene, p.subset).units for p in parts}
    if len(units) != 1 or not units <= {"m", "px"}:
        raise StoreError(f"{split} fold {fold}: scene files in units {sorted(units)} (need one of m, px)")
    return units.pop()


def fold_targets(store: TrackStore, split: str, fold: str, *, phase: str = "test", options: WindowOptions = ZERO_SHOT_WINDOWS) -> tuple[list[Target], str]:
    """The fold's pedestrians (window order, then pedestrian order) and their units."""
    units = split_units(store, split, fold, phase)
    pixels = units == "px"
    cols = ("agent_id", "px", "py") if pixels else ("agent_id", "x", "y")
    parts = get_split(split, store=store).parts(store, fold, phase)
    windows, positions = [], []
    for part in parts:
        # part_windows' own steps, keeping each part's rows for their float64 values
        tracks = split_tracks(store, part, cols)
        w = windows_from_tracks(tracks, part.scene, options, pixels=pixels)
        windows.append(w)
        positions.append(_float64_positions(tracks, cols[1:], w.track_row, options.seq_len, part.scene))
        if not np.array_equal(positions[-1].astype(np.float32), w.traj):
            raise StoreError(f"{part.scene}: float64 positions disagree with the windows (a bug in trajprep)")
    w = concat_windows(windows)
    traj = np.concatenate(positions) if positions else np.zeros((0, options.seq_len, 2))
    # plain Python values first: one conversion per array rather than one per pedestrian
    window_index, ped_index = w.window_index.tolist(), w.ped_index.tolist()
    n_ped, scene, frame = w.n_ped.tolist(), w.scene.tolist(), w.frame.tolist()
    agent_id, non_linear = w.agent_id.tolist(), w.non_linear.tolist()
    obs, pred = traj[:, : options.obs_len], traj[:, options.obs_len :]
    out = [
        Target(
            custom_id=custom_id(fold, win, ped), fold=fold, scene=win, ped=ped, num_ped=n_ped[win], scene_name=str(scene[win]),
            frame=frame[win], agent_id=agent_id[p], obs=obs[p], pred=pred[p], non_linear=non_linear[p], units=units,
        )
        for p, (win, ped) in enumerate(zip(window_index, ped_index))
    ]
    return out, units


def _float64_positions(tracks, cols: Sequence[str], track_row: np.ndarray | None, seq_len: int, scene: str) -> np.ndarray:
    """(P, seq_len, 2) positions rounded to 4 decimals in float64, in build_windows' row order
    (agent-major, frame order: the order ``split_tracks`` returns, re-sorted to be sure)."""
    if track_row is None:
        raise StoreError(f"{scene}: windows without track rows")
    frames = tracks["frame"].to_numpy()
    agents = tracks["agent_id"].to_numpy()
    xy = tracks.select(list(cols)).to_numpy().astype(np.float64)
    order = np.lexsort((frames, agents))
    rounded = np.around(xy[order], decimals=4)
    return rounded[track_row[:, None] + np.arange(seq_len)[None, :]]


def batch_request(target: Target, model: str, *, temperature: float = TEMPERATURE) -> dict[str, object]:
    """The conversation's first request as one line of an OpenAI Batch API input file."""
    return {
        "custom_id": target.custom_id,
        "method": "POST",
        "url": BATCH_URL,
        "body": {"model": model, "messages": first_messages(target.obs, pred_len=len(target.pred)), "temperature": temperature},
    }


def request_file_names(fold: str, count: int, per_file: int = BATCH_MAX_REQUESTS) -> list[str]:
    """``<fold>-requests.jsonl``, or shards of at most ``per_file`` requests."""
    shards = max(1, -(-count // per_file))
    if shards == 1:
        return [f"{fold}-requests.jsonl"]
    return [f"{fold}-requests-{k:05d}-of-{shards:05d}.jsonl" for k in range(shards)]


def _earlier_manifest(out: Path) -> dict | None:
    """The manifest of a prompts directory already at ``out`` (None: new or empty); a non-empty
    directory without our manifest is refused (trajprep did not write it)."""
    if out.exists() and not out.is_dir():
        raise ZeroShotError(f"{out}: exists and is not a directory")
    if not out.is_dir() or not any(out.iterdir()):
        return None
    manifest = out / MANIFEST
    try:
        old = json.loads(manifest.read_text(encoding="utf-8"))
        ours = old.get("format") == PROMPTS_FORMAT and isinstance(old.get("folds"), dict)
    except (OSError, ValueError, AttributeError):
        ours = False
    if not ours:
        raise ZeroShotError(f"{out}: not empty and not a trajprep zero-shot prompts directory (no {MANIFEST} of ours); choose a new or empty directory")
    return old


def _unchanged(out: Path, name: str, recorded: dict[str, str]) -> None:
    """Refuse to replace or remove ``out/name`` when it is not the file trajprep wrote there (its
    sha256 differs from the manifest's; manifests written before the digests name no digest)."""
    digest = recorded.get(name)
    if digest is not None and (out / name).is_file() and sha256_file(out / name) != digest:
        raise ZeroShotError(f"{out / name}: changed since trajprep wrote it (sha256 differs from {out / MANIFEST}); move it away, trajprep will not replace or remove it")


def _fold_files(info: object) -> list[str]:
    """The files a manifest's fold entry names (its request shards and targets): what trajprep
    wrote for that fold. Plain names only: a manifest edited to point elsewhere names nothing."""
    if not isinstance(info, dict):
        return []
    names = [*(info.get("requests") or []), info.get("targets")]
    return [n for n in names if isinstance(n, str) and n and "/" not in n and n not in (MANIFEST, ".", "..")]


def write_prompts(
    store: TrackStore, split: str, folds: Sequence[str], out: Path, *, model: str = DEFAULT_MODEL, per_file: int = BATCH_MAX_REQUESTS,
    prune: bool = False,
) -> tuple[dict[str, object], Others]:
    """Write the prompts directory for ``folds`` of ``split`` (see the module docstring); returns the
    manifest and what became of other folds' files. Each file is written to a temporary name,
    fsynced and renamed; the manifest goes last.

    The one rule for output folders (docs/reliability.md): the folds another run wrote into ``out``
    stay, with their manifest entries (``Others.kept`` names their files); with ``prune`` their
    files are removed once this run's are in place (``Others.removed``). Only files a manifest
    of ours names are ever removed. One split per directory: prompts of another split are refused
    unless ``prune``. A fold written again replaces its own files."""
    earlier = _earlier_manifest(out)
    if earlier is not None and earlier.get("split") != split and not prune:
        raise ZeroShotError(
            f"{out}: holds prompts of split {earlier.get('split')!r} (folds {', '.join(earlier['folds'])}); one split per directory: "
            f"choose another --out for {split!r}, or --prune to replace them"
        )
    # every fold's targets first: a store that cannot be read (damaged, a missing scene) leaves no
    # directory behind
    per_fold = {fold: fold_targets(store, split, fold) for fold in folds}
    ours = {n for info in (earlier or {}).get("folds", {}).values() for n in _fold_files(info)} | {MANIFEST}
    recorded = {n: d for info in (earlier or {}).get("folds", {}).values() if isinstance(info, dict) for n, d in (info.get("sha256") or {}).items()}
    for fold, (targets, _) in per_fold.items():
        for name in [*request_file_names(fold, len(targets), per_file), f"{fold}-targets.jsonl"]:
            if name not in ours and ((out / name).exists() or (out / name).is_symlink()):
                raise ZeroShotError(f"{out / name}: exists and was not written by trajprep (not in {out / MANIFEST}); move it away, trajprep will not overwrite it")
            _unchanged(out, name, recorded)
    planned = {n for fold, (targets, _) in per_fold.items() for n in [*request_file_names(fold, len(targets), per_file), f"{fold}-targets.jsonl"]}
    for fold, info in ((earlier or {}).get("folds") or {}).items():
        if fold in per_fold or prune:  # files this run removes: checked before anything is written
            for name in _fold_files(info):
                if name not in planned:
                    _unchanged(out, name, recorded)
    out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, object] = {
        "format": PROMPTS_FORMAT, "version": PROMPTS_VERSION, "trajprep": __version__, "split": split,
        "store": str(store.root), "model": model, "windows": {"min_peds": ZERO_SHOT_WINDOWS.min_peds, "obs_len": ZERO_SHOT_WINDOWS.obs_len, "pred_len": ZERO_SHOT_WINDOWS.pred_len},
        "folds": {},
    }
    written: dict[str, dict[str, object]] = {}
    for fold, (targets, units) in per_fold.items():
        names = request_file_names(fold, len(targets), per_file)
        for k, name in enumerate(names):
            with atomic_path(out / name) as tmp, open(tmp, "w", encoding="utf-8") as f:
                for t in targets[k * per_file : (k + 1) * per_file]:
                    f.write(json.dumps(batch_request(t, model), ensure_ascii=False) + "\n")
        targets_name = f"{fold}-targets.jsonl"
        with atomic_path(out / targets_name) as tmp, open(tmp, "w", encoding="utf-8") as f:
            for t in targets:
                f.write(json.dumps(t.to_dict(), ensure_ascii=False) + "\n")
        written[fold] = {
            "units": units, "windows": len({t.scene for t in targets}), "pedestrians": len(targets),
            "requests": names, "targets": targets_name, "model": model, "store": str(store.root),
            # what trajprep wrote: a file changed since (by hand) is neither replaced nor pruned
            "sha256": {name: sha256_file(out / name) for name in [*names, targets_name]},
        }
    mine = {name for info in written.values() for name in _fold_files(info)}
    old_folds = dict(earlier["folds"]) if earlier is not None else {}
    kept_folds: dict[str, object] = {}
    replaced: list[str] = []  # a re-written fold's old files it no longer has (fewer request shards)
    other_files: list[str] = []
    for fold, info in old_folds.items():
        files = [n for n in _fold_files(info) if n not in mine and (out / n).is_file()]
        complete = len(files) == len(_fold_files(info))  # a fold missing a file cannot be read: its entry goes
        if fold in written:
            replaced += files
        elif not prune and complete and earlier is not None and earlier.get("split") == split:
            kept_folds[fold] = {**info, "model": info.get("model", earlier.get("model")), "store": info.get("store", earlier.get("store"))}
            other_files += files
        else:
            other_files += files
    manifest["folds"] = {**kept_folds, **written}
    others = Others(removed=tuple(sorted(other_files))) if prune else Others(kept=tuple(sorted(other_files)))
    # the manifest first, so that no manifest ever names a removed file
    write_text_atomic(out / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    for name in sorted(replaced + (other_files if prune else [])):
        (out / name).unlink(missing_ok=True)
    if replaced or (prune and other_files):
        fsync_dir(out)
    return manifest, others


@dataclass(frozen=True)
class Prompts:
    """A prompts directory as read back: its manifest and each fold's targets file."""

    root: Path
    manifest: dict

    @property
    def split(self) -> str:
        return str(self.manifest["split"])

    @property
    def folds(self) -> list[str]:
        return list(self.manifest["folds"])

    def units(self, fold: str) -> str:
        return str(self.manifest["folds"][fold]["units"])

    def count(self, fold: str) -> int:
        return int(self.manifest["folds"][fold]["pedestrians"])

    def targets(self, fold: str) -> Iterator[Target]:
        """The fold's targets, in order; a malformed line is an :class:`InputFormatError` naming it."""
        path = self.root / self.manifest["folds"][fold]["targets"]
        try:
            handle = open(path, encoding="utf-8")
        except OSError as exc:
            raise ZeroShotError(f"{path}: cannot read the targets: {exc.strerror or exc}") from None
        with handle:
            for line_no, line in enumerate(handle, 1):
                yield target_from_dict(_json_line(path, line_no, line), path, line_no)


def _json_line(path: Path, line_no: int, line: str) -> dict:
    try:
        value = json.loads(line)
    except ValueError as exc:
        raise InputFormatError(path, line_no, line[:80], f"not JSON ({exc.msg})") from None
    if not isinstance(value, dict):
        raise InputFormatError(path, line_no, line[:80], "not a JSON object")
    return value


def read_points(value: object, length: int | None, path: Path | str, line: int | None, what: str, *, depth: int = 2) -> np.ndarray:
    """``value`` as a float64 array of shape ``(length, 2)`` (``depth=3``: ``(k, length, 2)``, samples) of
    finite numbers; anything else is an :class:`InputFormatError` naming the file and line."""
    try:
        arr = np.array(value)  # one C pass; ragged nesting raises, text or booleans show in the dtype
    except (ValueError, TypeError):
        arr = None
    if depth == 3 and isinstance(value, list) and not value:
        return np.zeros((0, length or 0, 2))
    shape_ok = arr is not None and arr.ndim == depth and arr.shape[-2:] == (length, 2)
    if not shape_ok or arr.dtype.kind not in "iuf" or not np.isfinite(arr).all():
        shape = f"{length} [x, y] pairs" if depth == 2 else f"lists of {length} [x, y] pairs"
        raise InputFormatError(path, line, str(value)[:80], f"{what} must be {shape} of finite numbers")
    return arr.astype(np.float64)


def target_from_dict(d: dict, path: Path | str, line: int | None) -> Target:
    """A :class:`Target` from its JSON object (a targets line or a dump line)."""
    try:
        fold, cid = str(d["fold"]), str(d["custom_id"])
        scene, ped, num_ped = int(d["scene"]), int(d["ped"]), int(d["num_ped"])
        obs, pred = d["obs"], d["pred"]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFormatError(path, line, str(d)[:80], f"missing or bad field {exc}") from None
    return Target(
        custom_id=cid, fold=fold, scene=scene, ped=ped, num_ped=num_ped,
        scene_name=d.get("scene_name"), frame=d.get("frame"), agent_id=d.get("agent_id"),
        obs=read_points(obs, OBS_LEN, path, line, "obs"), pred=read_points(pred, PRED_LEN, path, line, "pred"),
        non_linear=bool(d.get("non_linear", False)), units=str(d.get("units", "m")),
    )


def read_prompts(root: Path) -> Prompts:
    """The prompts directory at ``root`` (written by :func:`write_prompts`)."""
    path = Path(root) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ZeroShotError(f"{root}: no {MANIFEST}; write the prompts first (trajprep zero-shot prompts --out {root})") from None
    except (OSError, ValueError) as exc:
        raise ZeroShotError(f"{path}: unreadable prompts manifest ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != PROMPTS_FORMAT or not isinstance(manifest.get("folds"), dict):
        raise ZeroShotError(f"{path}: not a trajprep zero-shot prompts manifest")
    if manifest.get("version") != PROMPTS_VERSION:
        raise ZeroShotError(f"{path}: prompts format version {manifest.get('version')} (this trajprep reads {PROMPTS_VERSION}); write them again")
    return Prompts(Path(root), manifest)
