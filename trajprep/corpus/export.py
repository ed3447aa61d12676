"""Export the corpus: every file of every fold and phase, resumable, with a manifest and a dataset card.

>>> from trajprep.corpus.export import ExportOptions, export_corpus, split_phases    # doctest: +SKIP
>>> store = TrackStore.open("store")                                                  # doctest: +SKIP
>>> export_corpus(store, Path("corpus"), split_phases(store, "leave-one-out", ["eth"]), ExportOptions(jobs=2))  # doctest: +SKIP

A file is skipped when ``DIR/manifest.json`` has an entry for it whose key (a hash of the inputs:
the store's input files and options for the datasets read, the split parts, the captions, the window
and label options, the variant, the compression, the corpus format version) matches, and the file
on disk has the recorded size. Each file is written to a temporary name and renamed when complete,
and the manifest is rewritten (atomically) after every file, so an interrupted export resumes where it
stopped.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Protocol
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from trajprep import __version__
from trajprep.corpus.assemble import DeferredLabels, FileContext, file_context
from trajprep.corpus.card import dataset_card
from trajprep.corpus.chat import CHAT_FORMATS, DEFAULT_FRAMING, ChatForm
from trajprep.corpus.inputs import SceneInfo, load_phase, segmented, store_captions
from trajprep.corpus.kernel import compile_in_background
from trajprep.corpus.variants import VARIANTS, Variant
from trajprep.corpus.shards import shard_name, shard_segments
from trajprep.corpus.writer import FORMATS, Chunk, ExportError, FileSink, PoolRunner, Runner, compressed_layout, make_runner, output_name, plan_chunks
from trajprep.errors import SplitError, processing
from trajprep.outputs import Others, OutputDir
from trajprep.integrity import DamagedFileError, json_object
from trajprep.paths import sha256_file
from trajprep.splits import SplitPart, get_split
from trajprep.store import TrackStore, dataset_file
from trajprep.tasks import TASKS, TaskRegistry
from trajprep.windows import SEGMENT_ROWS, WindowOptions

if TYPE_CHECKING:
    from trajprep.corpus.segmented import FileShape

MANIFEST = "manifest.json"
CARD = "README.md"
CORPUS_FORMAT = "lmtraj-qa-jsonl"
# Bump when the bytes of any file would change for the same inputs (invalidates resumed files).
CORPUS_FORMAT_VERSION = 1

CaptionSource = Callable[[TrackStore, Sequence[SceneInfo]], list[str]]


class Progress(Protocol):
    """Receives the number of records planned and written (e.g. a tqdm bar)."""

    def add_total(self, records: int) -> None: ...

    def update(self, records: int) -> None: ...


class NoProgress:
    def add_total(self, records: int) -> None:
        pass

    def update(self, records: int) -> None:
        pass


@dataclass(frozen=True)
class PhaseSpec:
    """One fold and phase, and the split parts its windows come from (in order)."""

    fold: str
    phase: str
    parts: tuple[SplitPart, ...]

    @property
    def train(self) -> bool:
        return self.phase == "train"


@dataclass(frozen=True)
class ExportOptions:
    variants: tuple[Variant, ...] = VARIANTS
    profile: str = "lmtraj"
    jobs: int = 1
    compress: str | None = None
    window: WindowOptions = field(default_factory=WindowOptions)
    split: str = "custom"       # recorded in the manifest and the card
    # The paper trainer's config (lmtraj-config-<metric>.json) beside the files: its tokenizer
    # directory (default: ``tokenizer`` beside the corpus directory) and use_slow_tokenizer
    # (default: what the installed transformers can run).
    trainer_config: bool = True
    tokenizer_dir: str | None = None
    use_slow_tokenizer: bool | None = None
    dry_run: bool = False          # plan (files, records, bytes) and write nothing
    tasks: TaskRegistry = TASKS    # the task types of the multimodal files (trajprep.tasks)
    # Shards instead of one file per variant (Hugging Face's <name>-00000-of-00042.json naming):
    # a fixed count, or as many as keep each shard near shard_bytes (as written, compressed or not).
    shards: int | None = None
    shard_bytes: int | None = None
    format: str = "json"           # or "parquet": typed columns (trajprep.corpus.parquet); or a chat form (trajprep.corpus.chat)
    chat_framing: str = DEFAULT_FRAMING   # the chat forms' user text: plain or t5 (trajprep.corpus.chat)
    system_prompt: str | None = None      # the chat forms' system turn (none without)
    # The sha256 of a sharded file's whole content (= the single file's): one pass over every byte in
    # order, which no worker can share — off, a cluster's shards are built fully in parallel and the
    # manifest keeps each shard's content sha256 only (content_sha256 of a file in 2+ shards: null).
    whole_digest: bool = True
    # The sha256 of a compressed file's uncompressed content (a plain file's is its own sha256, always
    # recorded): one more pass over every byte of content, in file order, in one process — about a
    # fifth of the CPU of a zstd export (benchmarks/export.py). Off: ``content_sha256`` null for
    # compressed files; their ``sha256`` (of the bytes written) still proves them on resume and at check.
    content_digest: bool = False

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ExportError(f"unknown format {self.format!r}; choose from {', '.join(FORMATS)}")
        if self.format == "parquet" and self.compress is not None:
            raise ExportError("parquet files are compressed inside (zstd): drop --compress")
        if self.shards is not None and self.shard_bytes is not None:
            raise ExportError("choose --shards or --shard-size, not both")
        if (self.shards is not None and self.shards < 1) or (self.shard_bytes is not None and self.shard_bytes < 1):
            raise ExportError("shards and shard size must be positive")
        if self.segment_rows < 1:
            raise ExportError(f"segment_rows must be positive (got {self.segment_rows})")
        if self.format in CHAT_FORMATS:
            self.chat  # noqa: B018  (checks the framing and the system prompt)
        elif self.chat_framing != DEFAULT_FRAMING or self.system_prompt is not None:
            raise ExportError("--chat-framing and --system-prompt apply to --format messages or prompt-completion")

    @property
    def chat(self) -> ChatForm | None:
        """The chat form of the files (None: the paper's records)."""
        return ChatForm(self.format, self.chat_framing, self.system_prompt) if self.format in CHAT_FORMATS else None

    space_check: bool = True       # refuse before writing when the filesystem lacks the room
    # A phase whose scene files hold more track rows is exported in segments of about this many
    # (bounded memory, the same bytes: trajprep.corpus.segmented); the built-in datasets are far below.
    segment_rows: int = SEGMENT_ROWS
    # The files other selections (folds, phases, variants, compressions) wrote into the directory
    # are kept; prune removes them once this run's files are in place (docs/reliability.md).
    prune: bool = False


def chat_entry(options: ExportOptions) -> dict[str, object]:
    """The manifest entry's keys of a chat file (``framing``, ``system_prompt`` and its sha256; the
    form is its ``format``), so a reader rebuilds its :class:`ChatForm`
    (:func:`trajprep.corpus.chat.chat_form_of`); nothing for the paper's files. One rule for both engines."""
    if options.chat is None:
        return {}
    described = options.chat.describe()
    return {k: described[k] for k in ("framing", "system_prompt", "system_prompt_sha256")}


def whole_content_sha256(piece_digests: Sequence[str], running: "hashlib._Hash | None") -> str | None:
    """The manifest's ``content_sha256`` of a file written in these pieces (one file, or its shards):
    a single piece's own content digest (no second pass over its bytes), else the running hash of
    the whole content — None where ``--no-whole-digest`` kept none. One rule for both engines.

    >>> whole_content_sha256(["ab"], None), whole_content_sha256(["ab", "cd"], None)
    ('ab', None)
    """
    if len(piece_digests) == 1:
        return piece_digests[0]
    return None if running is None else running.hexdigest()


def wants_whole_digest(options: ExportOptions) -> bool:
    """Whether a file in several shards gets the sha256 of its whole content (``content_sha256``):
    ``--whole-digest`` (the default), and for a compressed file ``--content-digest`` too. One rule
    for both engines.

    >>> wants_whole_digest(ExportOptions()), wants_whole_digest(ExportOptions(compress="zstd"))
    (True, False)
    """
    return options.whole_digest and (options.compress is None or options.content_digest)


@dataclass(frozen=True)
class PhasePlan:
    """What :meth:`Exporter._plan_phase` found for one fold and phase."""

    caption_texts: Sequence[str] | None
    names: dict[Variant, str]        # the file (or sharded file) each variant is written as
    keys: dict[Variant, str]         # the key that says a finished file is current
    todo: list[Variant]              # variants whose file is to write
    results: dict[Variant, "FileResult"]  # the finished files, skipped


@dataclass(frozen=True)
class FileResult:
    name: str
    skipped: bool
    records: int
    bytes: int                     # written (or, in a dry run, estimated)
    seconds: float
    planned: bool = False          # a dry run's estimate: nothing was written


# Measured throughput of a plain export on this project's 2-core machine (benchmarks/export.py (b):
# 10.78 GB in ~28 s), for the dry run's time estimate.
PLAIN_BYTES_PER_SECOND = 0.38e9
# Room kept free beyond the estimate (the estimate comes from a sample of each file's records).
SPACE_MARGIN = 1.10
# No record comes near this (they are 1-2 kB: 5 pedestrians x 20 points, a template, a caption): when
# the disk has room for this many bytes per record, the sampled estimate is not needed.
RECORD_BYTES_BOUND = 16 << 10
SPACE_RESERVE = 1 << 20
SAMPLE_BLOCKS = 12
SAMPLE_BLOCK = 4


class NoSpaceError(ExportError):
    """The output filesystem cannot hold what the export would write."""


# TrajNet scores every test trajectory, lone pedestrians included; the paper's loader (and so
# leave-one-out) keeps only windows with at least two.
SPLIT_MIN_PEDS: dict[str, int] = {"trajnet": 1}


def default_window(split: str) -> WindowOptions:
    """The window options a split is exported with unless told otherwise."""
    return WindowOptions(min_peds=SPLIT_MIN_PEDS.get(split, WindowOptions.min_peds))


def split_phases(store: TrackStore, split: str, folds: Sequence[str] | None = None, phases: Sequence[str] | None = None) -> list[PhaseSpec]:
    """The (fold, phase) parts of a registered split, checked against what the store holds."""
    spec = get_split(split, store=store)
    folds = list(folds) if folds else list(spec.folds)
    phases = list(phases) if phases else list(spec.phases)
    for f in folds:
        if f not in spec.folds:
            raise SplitError(f"{split} has no fold {f!r}; folds: {', '.join(spec.folds)}")
    for p in phases:
        if p not in spec.phases:
            raise SplitError(f"{split} has no phase {p!r}; phases: {', '.join(spec.phases)}")
    out = []
    for fold in folds:
        for phase in phases:
            parts = tuple(spec.parts(store, fold, phase))
            if not parts:
                raise SplitError(f"the store has no data for {split} fold {fold} phase {phase}; ingest its dataset first")
            for part in parts:
                store.scene(part.dataset, part.scene, part.subset)  # StoreError naming the missing scene
            out.append(PhaseSpec(fold, phase, parts))
    return out


def variant_problems(store: TrackStore, phases: Sequence[PhaseSpec], variants: Sequence[Variant]) -> dict[str, str]:
    """Why each variant the phases' scenes cannot give can't be exported (variant name -> one line).

    Pixel variants need a homography and a scene image (its size): a caption alone makes no pixels.
    Every other variant but ``meter-nocontext`` needs a caption: a scene image to caption, or a
    caption in the user's words (``trajprep caption --text``, the spec's ``caption``), which needs
    no image. A spec dataset's line names its spec file and the key.
    """
    from trajprep.captioning.table import user_captioned

    problems: dict[str, str] = {}
    scenes = {(p.dataset, p.scene, p.subset) for ph in phases for p in ph.parts}
    lacking: dict[str, set[str]] = {"homography": set(), "image": set(), "caption": set()}
    no_image = set()
    for key in sorted(scenes):
        scene = store.scene(*key)
        if scene.homography is None:
            lacking["homography"].add(key[0])
        if scene.image_path is None or scene.image_width is None:
            lacking["image"].add(key[0])
            no_image.add(key)
    if no_image:
        try:
            given = user_captioned(store, no_image)
        except DamagedFileError:
            given = no_image  # the caption loader names the damaged file and its fix (meter-nocontext needs none)
        for key in no_image - given:
            lacking["caption"].add(key[0])

    def where(dataset: str) -> str:
        spec = store.manifest["datasets"].get(dataset, {}).get("options", {}).get("spec")
        return f"the spec {spec['path']} of {dataset}" if spec else f"dataset {dataset}"

    said = {
        "homography": "no homography or scale (key homography / scale)",
        "image": "no scene image (key image)",
        "caption": "no scene image to caption and no caption given",
    }
    for v in variants:
        # the paper puts the caption in every prompt but a -nocontext forecast's (Variant's docstring)
        needs = ("homography", "image") if v.units == "pixel" else ("caption",) if v.context or v.multimodal else ()
        missing = [n for n in needs if lacking[n]]
        if not missing:
            continue
        datasets = sorted(set().union(*(lacking[n] for n in missing)))
        spec_only = all(store.manifest["datasets"].get(d, {}).get("options", {}).get("spec") for d in datasets)
        # a spec's user is told its keys
        told = {**said, "caption": "no scene image to caption (key image) and no caption (key caption / [captions])"} if spec_only else said
        gives = "; ".join(where(d) for d in datasets) + " gives " + " and ".join(told[n] for n in missing)
        if v.units == "pixel":
            problems[v.name] = (
                f"variant {v.name} needs pixel coordinates: {gives}; a pixel variant needs a scene image and a mapping "
                "(a caption alone does not make pixels); the meter variants do not"
            )
        else:
            fix = f"give one: `trajprep caption --store {store.root} --text '...' --dataset {','.join(datasets)}`"
            fix += " or in the spec" if spec_only else ""
            problems[v.name] = f"variant {v.name} needs a caption of the scene: {gives}; {fix}; meter-nocontext needs neither"
    return problems


def _sha(obj: object) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def versions() -> dict[str, str]:
    out = {"trajprep": __version__, "python": sys.version.split()[0], "numpy": np.__version__}
    # the installed version, without importing llvmlite (the piece loop imports it only when used)
    loaded = sys.modules.get("llvmlite")
    if loaded is not None:
        out["llvmlite"] = loaded.__version__
    else:
        import importlib.metadata

        try:
            out["llvmlite"] = importlib.metadata.version("llvmlite")
        except importlib.metadata.PackageNotFoundError:
            out["llvmlite"] = "none"
    return out


def read_manifest(out: Path) -> dict:
    path = out / MANIFEST
    if not path.is_file():
        return {"files": {}}
    return parse_manifest(path.read_bytes(), path)


def parse_manifest(data: bytes, path: Path | str) -> dict:
    """An export's ``manifest.json`` (its bytes, read from ``path``) for resuming. Another format or
    version is a fresh start; a damaged one (not UTF-8 JSON, no ``files`` object) is a
    :class:`~trajprep.integrity.DamagedFileError`: it is what says which files are finished, so
    nothing is resumed — or rewritten — behind the user's back."""
    fix = f"export into a new --out, or remove {path} to write every file again"
    manifest, _ = json_object(data, path, fix)
    if manifest.get("format") != CORPUS_FORMAT or manifest.get("format_version") != CORPUS_FORMAT_VERSION:
        return {"files": {}}
    if not isinstance(manifest.get("files"), dict) or not all(isinstance(e, dict) for e in manifest["files"].values()):
        raise DamagedFileError(path, "its files are not a JSON object of entries", fix)
    return manifest


class Exporter:
    """Writes the files of a list of phases into one directory."""

    def __init__(self, store: TrackStore, out: Path, options: ExportOptions, captions: CaptionSource = store_captions) -> None:
        if options.compress is not None and options.compress not in ("zstd", "gzip"):
            raise ExportError(f"unknown compression {options.compress!r} (zstd, gzip)")
        if options.jobs < 1:
            raise ExportError(f"--jobs must be at least 1 (got {options.jobs})")
        if not options.variants:
            raise ExportError("no variants to export")
        self.store = store
        self.out = Path(out)
        self.options = options
        self.captions = captions
        self.manifest = read_manifest(self.out)
        self._track_hashes: dict[str, str] = {}
        self._out: OutputDir | None = None
        self._verified: set[str] = set()        # finished files whose bytes were checked this run
        self._rebuild: set[str] = set()         # finished files whose bytes did not match
        self._checks: list[tuple[PhaseSpec, str, Future]] = []
        self.notes: list[str] = []              # what the CLI should tell (rebuilt files)
        self.others = Others()                  # files of other selections: kept, or removed (prune)
        self._run_configs: set[str] = set()     # the trainer configs this run wrote

    # ------------------------------------------------------------------ keys

    def _store_inputs(self, parts: Sequence[SplitPart]) -> dict:
        """What the store holds for the datasets read: their input files, options and track table (sha256)."""
        datasets = sorted({p.dataset for p in parts})
        meta = self.store.manifest["datasets"]
        out = {}
        for d in datasets:
            if d not in self._track_hashes:
                self._track_hashes[d] = self.store.sha256(dataset_file(d))  # checked against the store manifest
            out[d] = {"inputs": meta[d].get("inputs"), "options": meta[d].get("options"), "tracks": self._track_hashes[d]}
        return out

    def _key(self, spec: PhaseSpec, variant: Variant, caption_texts: Sequence[str] | None) -> str:
        return _sha(
            {
                "format": [CORPUS_FORMAT, CORPUS_FORMAT_VERSION],
                "store": self._store_inputs(spec.parts),
                "parts": [p.describe() for p in spec.parts],
                "train": spec.train,
                "captions": None if caption_texts is None else list(caption_texts),
                "window": asdict(self.options.window),
                "profile": self.options.profile if variant.multimodal else None,
                "tasks": self.options.tasks.describe() if variant.multimodal else None,
                "variant": variant.name,
                "compress": compressed_layout(self.options.compress),
                "shards": [self.options.shards, self.options.shard_bytes],
                "file_format": self.options.format,
                # (only for chat files: the paper's files keep their keys)
                **({"chat": self.options.chat.describe()} if self.options.chat is not None else {}),
            }
        )

    def _done(self, name: str, key: str) -> bool:
        """Finished by an earlier run: same key, owned, same size. The bytes are then checked against
        the manifest's sha256 in the background (see :meth:`export`)."""
        entry = self.manifest["files"].get(name)
        if name in self._rebuild or not entry or entry.get("key") != key:
            return False
        if self.options.content_digest and entry.get("content_sha256") is None and (
            "shards" not in entry or wants_whole_digest(self.options) or any(s.get("content_sha256") is None for s in entry["shards"])
        ):
            return False  # written without the content digest asked for now: rebuilt, to compute it
        if "shards" in entry:
            return all(self._finished(s["name"], s["bytes"]) for s in entry["shards"])
        return self._finished(name, entry.get("bytes"))

    def _finished(self, name: str, size: object) -> bool:
        if self._out is not None and not self._out.owns(name):
            return False
        path = self.out / name
        return path.is_file() and path.stat().st_size == size

    def _digest(self, name: str) -> str | list[str]:
        """sha256 of a finished file, or of each of its shards."""
        entry = self.manifest["files"][name]
        if "shards" in entry:
            return [sha256_file(self.out / s["name"]) for s in entry["shards"]]
        return sha256_file(self.out / name)

    @staticmethod
    def _recorded_digest(entry: dict) -> str | list[str]:
        return [s["sha256"] for s in entry["shards"]] if "shards" in entry else entry.get("sha256")

    # ------------------------------------------------------------------ export

    def export(self, phases: Sequence[PhaseSpec], progress: Progress | None = None) -> list[FileResult]:
        """Write every variant of every phase (skipping finished files); returns one result per file.

        Files an earlier run finished are skipped when their key and size match; their sha256 is
        computed on a helper thread while the other files are written, and a file whose bytes differ
        from the manifest (corrupted in place) is rebuilt afterwards.
        """
        progress = progress or NoProgress()
        problems = variant_problems(self.store, phases, self.options.variants)
        if problems:  # before the output is touched, not half-way (one line: what the data lacks)
            raise ExportError(next(iter(problems.values())))
        protected = {"the data root": self._data_root(), "the store": self.store.root}
        if self.options.dry_run:
            OutputDir(self.out, "corpus", protected=protected).check()
            return [r for spec in phases for r in self._export_phase(spec, progress)]
        with OutputDir(self.store.root, "store", shared=True), OutputDir(self.out, "corpus", protected=protected) as out, \
                ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajprep-verify") as verifier:
            self._out = out
            self._verifier = verifier
            try:
                results = self._export_phases(phases, progress)
                if self.options.trainer_config and self.options.chat is None:  # (the paper's trainer reads the paper's records)
                    self._write_trainer_configs()
                self._settle_others(results.values())
                self._write_manifest()
            finally:
                self._out = None
        return list(results.values())

    def _settle_others(self, results: Iterable[FileResult]) -> None:
        """Keep the files of other selections, or remove them with ``prune`` (and their manifest
        entries and trainer configs). This run's selection: its files or shards, written or skipped,
        its trainer configs, the manifest and the card."""
        files = self.manifest["files"]
        names = {r.name for r in results}
        mine = {s["name"] for n in names for s in files[n].get("shards", [])} | names
        configs = self._run_configs
        self.others = self._out.settle(mine | configs | {MANIFEST, CARD}, self.options.prune)
        if self.options.prune:
            self.manifest["files"] = {n: e for n, e in files.items() if n in names}
            if "trainer_configs" in self.manifest:
                self.manifest["trainer_configs"] = {n: c for n, c in self.manifest["trainer_configs"].items() if n in configs}

    def _export_phases(self, phases: Sequence[PhaseSpec], progress: Progress) -> dict[tuple[str, str], FileResult]:
        """Every phase (finished files skipped, their sha256 checked meanwhile), then again the phases
        of files whose bytes differ from the manifest. Both engines run this."""
        results: dict[tuple[str, str], FileResult] = {}
        for spec in phases:
            for r in self._export_phase(spec, progress):
                results[(spec.fold, r.name)] = r
        for spec, name, future in self._checks:
            if future.result() != self._recorded_digest(self.manifest["files"][name]):
                self._rebuild.add(name)
                self.notes.append(f"{name}: bytes differ from manifest.json (sha256), rebuilt")
        for spec in {id(s): s for s, name, _ in self._checks if name in self._rebuild}.values():
            for r in self._export_phase(spec, progress):
                results[(spec.fold, r.name)] = r
        return results

    def _data_root(self) -> Path | None:
        root = self.store.manifest.get("data_root")
        return Path(root) if root else None

    def _write_trainer_configs(self) -> None:
        from trajprep.corpus import trainer_config as tc

        tokenizer_dir = Path(self.options.tokenizer_dir) if self.options.tokenizer_dir else self.out.absolute().parent / "tokenizer"
        version = tc.installed_transformers()
        slow = self.options.use_slow_tokenizer
        if slow is None:
            slow = tc.default_use_slow_tokenizer(version)
        configs = {}
        for metric in dict.fromkeys(v.units for v in self.options.variants):
            name = tc.CONFIG_NAME.format(metric=metric)
            self._out.write_text(name, tc.config_text(tc.trainer_config(self.out, metric, tokenizer_dir, slow)))
            configs[name] = {"metric": metric, "tokenizer_name": str(tokenizer_dir.absolute()), "use_slow_tokenizer": slow, "transformers": version}
        # an earlier run's config of another metric stays with its files (until pruned)
        kept = {n: c for n, c in self.manifest.get("trainer_configs", {}).items() if n not in configs and self._out.owns(n)}
        self.manifest["trainer_configs"] = {**kept, **configs}
        self._run_configs = set(configs)

    def _plan_phase(self, spec: PhaseSpec) -> PhasePlan:
        """The phase's captions, file names and keys; which files are finished (their results, and
        their sha256 checked in the background) and which are to write. Both engines start here."""
        variants = self.options.variants
        scenes = [SceneInfo(p.dataset, p.scene, p.subset, None, None) for p in spec.parts]
        needs_caption = [v for v in variants if v.multimodal or v.context]
        caption_texts = self.captions(self.store, scenes) if needs_caption else None
        names = {v: output_name(v.filename(spec.fold, spec.phase), self.options.compress, self.options.format) for v in variants}
        keys = {v: self._key(spec, v, caption_texts if v in needs_caption else None) for v in variants}
        todo = [v for v in variants if not self._done(names[v], keys[v])]
        results: dict[Variant, FileResult] = {}
        for v in variants:
            if v not in todo:
                entry = self.manifest["files"][names[v]]
                results[v] = FileResult(names[v], True, entry["total_records"], entry["bytes"], 0.0)
                if self._out is not None and names[v] not in self._verified:
                    self._verified.add(names[v])
                    self._checks.append((spec, names[v], self._verifier.submit(self._digest, names[v])))
        return PhasePlan(caption_texts, names, keys, todo, results)

    def _export_phase(self, spec: PhaseSpec, progress: Progress) -> list[FileResult]:
        variants = self.options.variants
        plan = self._plan_phase(spec)
        caption_texts, names, keys, todo, results = plan.caption_texts, plan.names, plan.keys, plan.todo, plan.results
        if not todo:
            return [results[v] for v in variants]
        if segmented(self.store, spec.parts, self.options.segment_rows):
            return self._export_segmented(spec, plan, progress)
        # Worker processes pay off for the 200x train files; a val/test file is built faster in-process,
        # where its six record types reuse the same formatted coordinates.
        jobs = self.options.jobs if spec.train else 1
        if jobs == 1:
            compile_in_background()  # (worker processes compile before they fork)
        phase = load_phase(self.store, spec.parts, train=spec.train, options=self.options.window)
        if phase.num_targets == 0:
            raise self._no_windows(spec)
        labels = None
        helper = None
        runner = None
        ok = False
        try:
            if any(v.multimodal for v in todo):
                from labels import compute_labels

                labelers = self.options.tasks.labelers
                if jobs == 1:
                    # computed beside the first record types, which need no labels
                    helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajprep-labels")
                    future = helper.submit(compute_labels, phase.windows, phase.prompts, self.options.profile, labelers)
                    labels = DeferredLabels(future, [name for name, _ in labelers])
                else:
                    labels = compute_labels(phase.windows, phase.prompts, self.options.profile, labelers)
            contexts = {v.name: file_context(phase, v, caption_texts, labels, self.options.tasks, self.options.chat) for v in todo}
            records = {v: sum(contexts[v.name].records_per_target(k) for k in contexts[v.name].task_names) * contexts[v.name].num_targets for v in todo}
            roomy = not self.options.dry_run and sum(records.values()) * RECORD_BYTES_BOUND < free_bytes(self.out)
            needed = self.options.dry_run or (self.options.space_check and not roomy)
            if self.options.dry_run:
                for v in todo:
                    estimate = estimate_bytes(contexts[v.name], self.options.compress)
                    results[v] = FileResult(names[v], False, records[v], estimate, estimate / PLAIN_BYTES_PER_SECOND, planned=True)
                ok = True
                return [results[v] for v in variants]
            runner = make_runner(contexts, jobs)
            plans = {v: self._plan(v, contexts[v.name]) for v in todo}
            if needed:
                if isinstance(runner, PoolRunner) and self.options.format != "parquet":
                    # the workers build the first file's first chunks (in memory) while the sizes are estimated here
                    runner.start(plans[todo[0]][0], self.options.compress)
                self._check_space({names[v]: estimate_bytes(contexts[v.name], self.options.compress) for v in todo})
            progress.add_total(sum(c.records for v in todo for shard in plans[v] for c in shard))
            for v in todo:
                with processing(self.out / names[v]):
                    results[v] = self._write_file(spec, v, names[v], keys[v], contexts[v.name], plans[v], runner, progress)
            ok = True
        finally:
            if runner is not None:
                runner.close(abort=not ok)
            if helper is not None:
                helper.shutdown(wait=True, cancel_futures=True)
        return [results[v] for v in variants]

    def _no_windows(self, spec: PhaseSpec) -> ExportError:
        return ExportError(f"{spec.fold} {spec.phase}: no window has {self.options.window.min_peds} pedestrians present for {self.options.window.seq_len} steps")

    def _export_segmented(self, spec: PhaseSpec, plan: PhasePlan, progress: Progress) -> list[FileResult]:
        """:meth:`_export_phase` for a phase too large to hold (trajprep.corpus.segmented): one pass
        counts its targets exactly (and samples its first segment for the size estimate: that
        segment's sampled bytes per target times the phase's targets), then every file is written
        chunk by chunk from the segments' contexts, in-process."""
        from trajprep.corpus.segmented import FileShape, SegmentedPhase
        from trajprep.corpus.writer import InlineRunner

        options, variants, todo, results = self.options, self.options.variants, plan.todo, plan.results
        phase = SegmentedPhase(self.store, spec.parts, spec.train, options.window, options.segment_rows, options.profile, options.tasks, options.chat)
        # --shard-size counts shards from an estimate (parquet: its zstd bytes), as _plan does
        shard_codec = "zstd" if options.format == "parquet" else options.compress

        def sample(seg) -> dict:
            """Per file, from the first segment's context (one at a time): its shape, and its
            estimated bytes per target written and as --shard-size counts them."""
            out = {}
            for v in todo:
                ctx = phase.context(seg, v, plan.caption_texts, options.tasks.for_variant(v.multimodal))
                written = estimate_bytes(ctx, options.compress) / ctx.num_targets
                shard = written if shard_codec == options.compress else estimate_bytes(ctx, shard_codec) / ctx.num_targets
                out[v] = (FileShape.of(ctx, 0), written, shard)
                del ctx
            return out

        layout = phase.layout(sample)
        targets = layout.targets
        if targets == 0:
            raise self._no_windows(spec)
        shapes = {v: replace(shape, num_targets=targets) for v, (shape, _, _) in layout.sampled.items()}
        estimates = {v: int(written * targets) for v, (_, written, _) in layout.sampled.items()}
        shard_estimates = {v: int(shard * targets) for v, (_, _, shard) in layout.sampled.items()}
        records = {v: sum(shapes[v].per_target) * targets for v in todo}
        if options.dry_run:
            for v in todo:
                results[v] = FileResult(plan.names[v], False, records[v], estimates[v], estimates[v] / PLAIN_BYTES_PER_SECOND, planned=True)
            return [results[v] for v in variants]
        roomy = sum(records.values()) * RECORD_BYTES_BOUND < free_bytes(self.out)
        if options.space_check and not roomy:
            self._check_space({plan.names[v]: estimates[v] for v in todo})
        plans = {v: self._plan(v, shapes[v], targets, shard_estimates[v]) for v in todo}
        progress.add_total(sum(c.records for v in todo for shard in plans[v] for c in shard))
        if options.jobs > 1 and spec.train:
            self.notes.append(f"{spec.fold} {spec.phase}: too large to hold, exported in segments in this process (--jobs applies to phases that fit)")
        compile_in_background()
        contexts: dict[str, FileContext] = {}
        runner = InlineRunner(contexts)
        ok = False
        try:
            for v in todo:
                def make(seg, kind, v=v):
                    return phase.context(seg, v, plan.caption_texts, (kind,))

                def cut(chunks: list[Chunk]):
                    return phase.chunks(chunks, contexts, make, runner.forget)

                with processing(self.out / plan.names[v]):
                    results[v] = self._write_file(spec, v, plan.names[v], plan.keys[v], shapes[v], plans[v], runner, progress, cut)
            ok = True
        finally:
            runner.close(abort=not ok)
        return [results[v] for v in variants]

    def _plan(self, variant: Variant, ctx: "FileContext | FileShape", targets: int | None = None, estimate: int | None = None) -> list[list[Chunk]]:
        """The chunks of each output file of a variant: one list, or one per shard (the same for
        every runner and engine: a compressed file's frames are its chunks). ``targets``, ``estimate``:
        the phase's targets and the file's size (``--shard-size``) where ``ctx`` is one segment's."""
        targets = ctx.num_targets if targets is None else targets
        count = self.options.shards
        if self.options.shard_bytes is not None:
            if estimate is None:
                estimate = estimate_bytes(ctx, "zstd" if self.options.format == "parquet" else self.options.compress)
            count = max(1, -(-estimate // self.options.shard_bytes))
        if count is None:
            return [plan_chunks(variant.name, ctx, None, [(k, 0, targets) for k in ctx.task_names])]
        blocks = [(kind, ctx.records_per_target(kind), targets) for kind in ctx.task_names]
        return [plan_chunks(variant.name, ctx, None, shard_segments(blocks, i, count)) for i in range(count)]

    def _write_file(
        self, spec: PhaseSpec, variant: Variant, name: str, key: str, ctx: "FileContext | FileShape", shards: list[list[Chunk]], runner: Runner,
        progress: Progress, cut: Callable[[list[Chunk]], Iterable[Chunk]] | None = None,
    ) -> FileResult:
        """Write one variant's file, or its shards (``len(shards) > 1`` or an explicit shard count).
        A segmented phase's: ``ctx`` its shape (trajprep.corpus.segmented.FileShape), and ``cut``
        turns a shard's chunks into the segments' ones."""
        t0 = time.perf_counter()
        counts = {kind: 0 for kind in ctx.task_names}
        sharded = self.options.shards is not None or self.options.shard_bytes is not None
        whole = hashlib.sha256() if len(shards) > 1 and wants_whole_digest(self.options) else None
        written = []
        files = [shard_name(name, i, len(shards)) if sharded else name for i in range(len(shards))]
        for file in files:  # a foreign file at any shard's name is refused before a shard is written
            self._out.path(file)
        for i, chunks in enumerate(shards):
            file = shard_name(name, i, len(shards)) if sharded else name
            if self.options.format == "parquet":
                from trajprep.corpus.parquet import ParquetSink

                sink_of = ParquetSink(self._out, file, variant.units, whole=whole)
            else:
                sink_of = FileSink(self._out, file, self.options.compress, whole=whole, content_digest=self.options.content_digest)
            with sink_of as sink:
                for chunk in runner.run(chunks if cut is None else cut(chunks), sink):
                    counts[chunk.kind] += chunk.records
                    progress.update(chunk.records)
            if sink.stats is None:
                raise ExportError(f"{file}: writing did not complete")
            written.append((file, sum(c.records for c in chunks), sink.stats))
        self._forget_replaced(name, {f for f, _, _ in written})
        total = sum(counts.values())
        content_bytes = sum(st.content_bytes for _, _, st in written)
        self.manifest["files"][name] = {
            "fold": spec.fold,
            "phase": spec.phase,
            "variant": variant.name,
            "units": variant.units,
            "multimodal": variant.multimodal,
            "context": variant.context,
            "compress": self.options.compress,
            "format": self.options.format,
            "profile": self.options.profile if variant.multimodal else None,
            "augmentations": ctx.augmentations.count,
            "targets": ctx.num_targets,
            "records": counts,
            "total_records": total,
            "bytes": sum(st.bytes for _, _, st in written),
            "sha256": None if sharded else written[0][2].sha256,
            "content_bytes": content_bytes,
            "content_sha256": whole_content_sha256([st.content_sha256 for _, _, st in written], whole),
            "parts": [p.describe() for p in spec.parts],
            "key": key,
            **chat_entry(self.options),
        }
        if sharded:
            self.manifest["files"][name]["shards"] = [
                {"name": f, "records": n, "bytes": st.bytes, "sha256": st.sha256, "content_bytes": st.content_bytes, "content_sha256": st.content_sha256}
                for f, n, st in written
            ]
        self._write_manifest()
        return FileResult(name, False, total, self.manifest["files"][name]["bytes"], time.perf_counter() - t0)

    def _forget_replaced(self, name: str, kept: set[str]) -> None:
        """Remove the files (owned by this corpus) of an earlier export of ``name`` that the new one
        does not reuse: a single file replaced by shards, or shards of another count."""
        entry = self.manifest["files"].get(name)
        if not entry:
            return
        earlier = [s["name"] for s in entry["shards"]] if "shards" in entry else [name]
        for file in earlier:
            if file not in kept and self._out.owns(file) and (self.out / file).exists():
                self._out.remove(file)

    def _write_manifest(self) -> None:
        files = dict(sorted(self.manifest.get("files", {}).items()))
        previous = self.manifest
        self.manifest = {
            "format": CORPUS_FORMAT,
            "format_version": CORPUS_FORMAT_VERSION,
            "split": self.options.split,
            "store": str(self.store.root.resolve()),
            "options": {
                "profile": self.options.profile,
                "compress": self.options.compress,
                "format": self.options.format,
                "window": asdict(self.options.window),
                "variants": [v.name for v in self.options.variants],
                "tasks": list(self.options.tasks.names),
                **({"chat": self.options.chat.describe()} if self.options.chat is not None else {}),
            },
            "versions": versions(),
            "files": files,
        }
        if "trainer_configs" in previous:
            self.manifest["trainer_configs"] = previous["trainer_configs"]
        self._out.write_text(CARD, dataset_card(self.manifest))
        self._out.write_text(MANIFEST, json.dumps(self.manifest, indent=2) + "\n")

    def _check_space(self, estimates: dict[str, int]) -> None:
        """Refuse before writing when the filesystem of the output lacks room for ``estimates``."""
        need = int(sum(estimates.values()) * SPACE_MARGIN) + SPACE_RESERVE
        free = free_bytes(self.out)
        if need > free:
            largest = max(estimates, key=estimates.get)
            hint = "" if self.options.compress else "; --compress zstd needs ~18x less"
            raise NoSpaceError(
                f"{self.out}: {len(estimates)} file(s) need ~{need / 1e9:,.2f} GB (largest {largest}, "
                f"~{estimates[largest] / 1e9:,.2f} GB), {free / 1e9:,.2f} GB free{hint} "
                "(--dry-run prints the plan; --no-space-check skips this check)"
            )


def free_bytes(path: Path) -> int:
    """Free bytes on the filesystem that holds (or will hold) ``path``."""
    path = Path(path).absolute()
    existing = next((p for p in (path, *path.parents) if p.exists()), Path("/"))
    return shutil.disk_usage(existing).free


def estimate_bytes(ctx: FileContext, compress: str | None, blocks: int = SAMPLE_BLOCKS, block: int = SAMPLE_BLOCK) -> int:
    """The bytes a file will take: per record type, the mean bytes of the records of ``blocks``
    evenly spaced runs of ``block`` targets (all augmentations; windows differ in crowd size, so one
    run from the start is not representative) times its records; a compressed file scales that by
    the sample's own compression ratio."""
    from trajprep.corpus.assemble import ChunkAssembler

    assembler = ChunkAssembler()  # one for every sample: its number tables and coordinates are shared
    n = ctx.num_targets
    if n == 0:
        return 0
    starts = sorted({min(n - 1, (i * n) // blocks) for i in range(blocks)})
    ranges = [(s, min(n, s + block)) for s in starts]
    sampled = sum(e - s for s, e in ranges)
    total = 0.0
    samples = []
    for kind in ctx.task_names:
        data = b"".join(assembler.chunk(ctx, kind, s, e).tobytes() for s, e in ranges)
        samples.append(data)
        total += len(data) / sampled * n
    if compress is not None:
        raw = b"".join(samples)
        if compress == "zstd":
            import zstandard

            packed = zstandard.ZstdCompressor(level=3).compress(raw)
        else:
            import gzip

            packed = gzip.compress(raw, 6, mtime=0)
        total *= len(packed) / max(len(raw), 1)
    return int(total)


def export_corpus(
    store: TrackStore,
    out: Path,
    phases: Sequence[PhaseSpec],
    options: ExportOptions = ExportOptions(),
    progress: Progress | None = None,
) -> list[FileResult]:
    """Export ``phases`` into ``out`` (see :class:`Exporter`)."""
    return Exporter(store, out, options).export(phases, progress)
