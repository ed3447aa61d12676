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
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Protocol
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from trajprep import __version__
from trajprep.corpus.assemble import DeferredLabels, FileContext, file_context
from trajprep.corpus.card import dataset_card
from trajprep.corpus.inputs import SceneInfo, load_phase, store_captions
from trajprep.corpus.kernel import compile_in_background
from trajprep.corpus.variants import VARIANTS, Variant
from trajprep.corpus.writer import Chunk, ExportError, FileSink, Runner, make_runner, output_name, plan_chunks
from trajprep.errors import SplitError
from trajprep.paths import sha256_file, write_text_atomic
from trajprep.splits import SplitPart, get_split
from trajprep.store import TrackStore, dataset_file
from trajprep.windows import WindowOptions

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


@dataclass(frozen=True)
class FileResult:
    name: str
    skipped: bool
    records: int
    bytes: int
    seconds: float


# TrajNet scores every test trajectory, lone pedestrians included; the paper's loader (and so
# leave-one-out) keeps only windows with at least two.
SPLIT_MIN_PEDS: dict[str, int] = {"trajnet": 1}


def default_window(split: str) -> WindowOptions:
    """The window options a split is exported with unless told otherwise."""
    return WindowOptions(min_peds=SPLIT_MIN_PEDS.get(split, WindowOptions.min_peds))


def split_phases(store: TrackStore, split: str, folds: Sequence[str] | None = None, phases: Sequence[str] | None = None) -> list[PhaseSpec]:
    """The (fold, phase) parts of a registered split, checked against what the store holds."""
    spec = get_split(split)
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
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        return {"files": {}}  # a damaged manifest: redo everything (files are replaced atomically)
    if manifest.get("format") != CORPUS_FORMAT or manifest.get("format_version") != CORPUS_FORMAT_VERSION:
        return {"files": {}}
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

    # ------------------------------------------------------------------ keys

    def _store_inputs(self, parts: Sequence[SplitPart]) -> dict:
        """What the store holds for the datasets read: their input files, options and track table (sha256)."""
        datasets = sorted({p.dataset for p in parts})
        meta = self.store.manifest["datasets"]
        out = {}
        for d in datasets:
            if d not in self._track_hashes:
                self._track_hashes[d] = sha256_file(self.store.root / dataset_file(d))
            out[d] = {"inputs": meta[d].get("inputs"), "options": meta[d].get("options"), "tracks": self._track_hashes[d]}
        return out

    def _key(self, spec: PhaseSpec, variant: Variant, caption_texts: Sequence[str] | None) -> str:
        return _sha(
            {
                "format": [CORPUS_FORMAT, CORPUS_FORMAT_VERSION],
                "store": self._store_inputs(spec.parts),
                "parts": [asdict(p) for p in spec.parts],
                "train": spec.train,
                "captions": None if caption_texts is None else list(caption_texts),
                "window": asdict(self.options.window),
                "profile": self.options.profile if variant.multimodal else None,
                "variant": variant.name,
                "compress": self.options.compress,
            }
        )

    def _done(self, name: str, key: str) -> bool:
        entry = self.manifest["files"].get(name)
        path = self.out / name
        return bool(entry) and entry.get("key") == key and path.is_file() and path.stat().st_size == entry.get("bytes")

    # ------------------------------------------------------------------ export

    def export(self, phases: Sequence[PhaseSpec], progress: Progress | None = None) -> list[FileResult]:
        """Write every variant of every phase (skipping finished files); returns one result per file."""
        self.out.mkdir(parents=True, exist_ok=True)
        progress = progress or NoProgress()
        results: list[FileResult] = []
        for spec in phases:
            results.extend(self._export_phase(spec, progress))
        if self.options.trainer_config:
            self._write_trainer_configs()
        self._write_manifest()
        return results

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
            write_text_atomic(self.out / name, tc.config_text(tc.trainer_config(self.out, metric, tokenizer_dir, slow)))
            configs[name] = {"metric": metric, "tokenizer_name": str(tokenizer_dir.absolute()), "use_slow_tokenizer": slow, "transformers": version}
        self.manifest["trainer_configs"] = configs

    def _export_phase(self, spec: PhaseSpec, progress: Progress) -> list[FileResult]:
        variants = self.options.variants
        scenes = [SceneInfo(p.dataset, p.scene, p.subset, None, None) for p in spec.parts]
        needs_caption = [v for v in variants if v.multimodal or v.context]
        caption_texts = self.captions(self.store, scenes) if needs_caption else None
        names = {v: output_name(v.filename(spec.fold, spec.phase), self.options.compress) for v in variants}
        keys = {v: self._key(spec, v, caption_texts if v in needs_caption else None) for v in variants}
        todo = [v for v in variants if not self._done(names[v], keys[v])]
        results: dict[Variant, FileResult] = {}
        for v in variants:
            if v not in todo:
                entry = self.manifest["files"][names[v]]
                results[v] = FileResult(names[v], True, entry["total_records"], entry["bytes"], 0.0)
        if not todo:
            return [results[v] for v in variants]
        # Worker processes pay off for the 200x train files; a val/test file is built faster in-process,
        # where its six record types reuse the same formatted coordinates.
        jobs = self.options.jobs if spec.train else 1
        if jobs == 1:
            compile_in_background()  # (worker processes compile before they fork)
        phase = load_phase(self.store, spec.parts, train=spec.train, options=self.options.window)
        if phase.num_targets == 0:
            raise ExportError(f"{spec.fold} {spec.phase}: no window has {self.options.window.min_peds} pedestrians present for {self.options.window.seq_len} steps")
        labels = None
        helper = None
        runner = None
        ok = False
        try:
            if any(v.multimodal for v in todo):
                from labels import compute_labels

                if jobs == 1:
                    # computed beside the first record types, which need no labels
                    helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trajprep-labels")
                    labels = DeferredLabels(helper.submit(compute_labels, phase.windows, phase.prompts, self.options.profile))
                else:
                    labels = compute_labels(phase.windows, phase.prompts, self.options.profile)
            contexts = {v.name: file_context(phase, v, caption_texts, labels) for v in todo}
            runner = make_runner(contexts, jobs)
            plans = {v: plan_chunks(v.name, contexts[v.name], runner.chunk_bytes) for v in todo}
            progress.add_total(sum(c.records for v in todo for c in plans[v]))
            for v in todo:
                results[v] = self._write_file(spec, v, names[v], keys[v], contexts[v.name], plans[v], runner, progress)
            ok = True
        finally:
            if runner is not None:
                runner.close(abort=not ok)
            if helper is not None:
                helper.shutdown(wait=True, cancel_futures=True)
        return [results[v] for v in variants]

    def _write_file(
        self, spec: PhaseSpec, variant: Variant, name: str, key: str, ctx: FileContext, chunks: list[Chunk], runner: Runner, progress: Progress
    ) -> FileResult:
        t0 = time.perf_counter()
        for stale in self.out.glob(f".{name}.*.tmp"):  # left by a killed run (a normal failure removes its own)
            stale.unlink()
        counts = {kind: 0 for kind in variant.tasks}
        with FileSink(self.out / name, self.options.compress) as sink:
            for chunk in runner.run(chunks, sink):
                counts[chunk.kind] += chunk.records
                progress.update(chunk.records)
        stats = sink.stats
        if stats is None:
            raise ExportError(f"{name}: writing did not complete")
        total = sum(counts.values())
        self.manifest["files"][name] = {
            "fold": spec.fold,
            "phase": spec.phase,
            "variant": variant.name,
            "units": variant.units,
            "multimodal": variant.multimodal,
            "context": variant.context,
            "compress": self.options.compress,
            "profile": self.options.profile if variant.multimodal else None,
            "augmentations": ctx.augmentations.count,
            "targets": ctx.num_targets,
            "records": counts,
            "total_records": total,
            "bytes": stats.bytes,
            "sha256": stats.sha256,
            "content_bytes": stats.content_bytes,
            "content_sha256": stats.content_sha256,
            "parts": [asdict(p) for p in spec.parts],
            "key": key,
        }
        self._write_manifest()
        return FileResult(name, False, total, stats.bytes, time.perf_counter() - t0)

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
                "window": asdict(self.options.window),
                "variants": [v.name for v in self.options.variants],
            },
            "versions": versions(),
            "files": files,
        }
        if "trainer_configs" in previous:
            self.manifest["trainer_configs"] = previous["trainer_configs"]
        write_text_atomic(self.out / MANIFEST, json.dumps(self.manifest, indent=2) + "\n")
        write_text_atomic(self.out / CARD, dataset_card(self.manifest))


def export_corpus(
    store: TrackStore,
    out: Path,
    phases: Sequence[PhaseSpec],
    options: ExportOptions = ExportOptions(),
    progress: Progress | None = None,
) -> list[FileResult]:
    """Export ``phases`` into ``out`` (see :class:`Exporter`)."""
    return Exporter(store, out, options).export(phases, progress)
