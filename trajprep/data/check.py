"""Compare a data root with the pinned manifest: per dataset, which expected files are present and
right, missing, or different (and, for known alternative copies, which copy it is).

Sizes are compared first (one ``stat`` per file); sha256 only for files whose size is right, through
the :class:`~trajprep.data.hashcache.HashCache` (outside the data root), so a re-check of an
unchanged root hashes nothing. ``verify="size"`` skips hashing altogether. Files the manifest does not
list are ignored. :func:`require_data` is the one-call form for ``ingest``: it raises
:class:`DataCheckError` naming the first problem.
"""

from __future__ import annotations

import enum
import hashlib
import os
import stat
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from trajprep.data.alternatives import identify
from trajprep.data.hashcache import HashCache, default_cache_path, stat_key
from trajprep.data.manifest import FileEntry, Manifest, load_manifest
from trajprep.errors import TrajprepError


MAX_ANALYSED = 256 << 20  # bytes: a differing file larger than this is not read to describe it


class DataCheckError(TrajprepError):
    """A file a reader needs is missing or differs from the pinned manifest."""

    def __init__(self, dataset: str, report: FileReport, message: str) -> None:
        self.dataset = dataset
        self.report = report
        super().__init__(message)


class State(enum.Enum):
    OK = "ok"  # size and sha256 as pinned
    SIZE_OK = "size ok"  # size as pinned, not hashed (verify="size")
    EQUIVALENT = "equivalent"  # other bytes, same data for the readers (CRLF, BOM, number formatting)
    ALTERNATIVE = "alternative"  # a known alternative copy (named in ``detail``)
    DIFFERENT = "different"
    MISSING = "missing"
    UNREADABLE = "unreadable"  # a directory, FIFO, no permission, I/O error

    @property
    def good(self) -> bool:
        return self in (State.OK, State.SIZE_OK, State.EQUIVALENT)


@dataclass(frozen=True)
class FileReport:
    rel: str
    state: State
    needed: bool
    detail: str = ""

    def line(self) -> str:
        return f"{self.rel}: {self.detail}" if self.detail else self.rel


@dataclass(frozen=True)
class DatasetReport:
    name: str
    files: tuple[FileReport, ...]

    @property
    def ok(self) -> bool:
        """Everything the reader needs is right (optional files may be missing)."""
        return all(f.state.good for f in self.files if f.needed)

    def count(self, state: State, needed: bool | None = None) -> int:
        return sum(1 for f in self.files if f.state is state and (needed is None or f.needed == needed))

    def problems(self, needed: bool | None = None) -> list[FileReport]:
        return [f for f in self.files if not f.state.good and (needed is None or f.needed == needed)]


@dataclass(frozen=True)
class CheckReport:
    root: Path
    datasets: tuple[DatasetReport, ...]
    verify: str
    hashed: int
    cached: int
    seconds: float
    cache_path: Path | None
    cache_problem: str | None = None

    @property
    def ok(self) -> bool:
        return all(d.ok for d in self.datasets)


@dataclass
class Checker:
    """Checks pinned files of one data root, each once (``check_data`` and ``fetch``'s planning use it)."""

    root: Path
    manifest: Manifest
    verify: str
    cache: HashCache | None
    hashed: int = 0
    seen: dict[str, FileReport] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # plain strings, not Path objects: pathlib's joins cost more than a warm check's stats
        self.root_str = str(self.root)
        self.real_root = str(self.root.resolve())

    def file(self, rel: str, needed: bool) -> FileReport:
        if rel not in self.seen:  # a file two datasets share (an eth-ucy image) is checked once
            self.seen[rel] = self._check(self.manifest.files[rel])
        report = self.seen[rel]
        return report if report.needed == needed else FileReport(report.rel, report.state, needed, report.detail)

    def _check(self, pinned: FileEntry) -> FileReport:
        path = os.path.join(self.root_str, pinned.rel)
        try:
            st = os.stat(path)
        except FileNotFoundError:
            return FileReport(pinned.rel, State.MISSING, False, "missing")
        except OSError as exc:
            return FileReport(pinned.rel, State.UNREADABLE, False, f"cannot stat: {exc.strerror or exc}")
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            return FileReport(pinned.rel, State.UNREADABLE, False, f"{kind}, expected a file of {pinned.size:,} bytes")
        if st.st_size != pinned.size:
            return self._different(pinned, path, st.st_size)
        if self.verify == "size":
            return FileReport(pinned.rel, State.SIZE_OK, False)
        try:
            digest = self._sha256(path, pinned.rel, st)
        except OSError as exc:
            return FileReport(pinned.rel, State.UNREADABLE, False, f"cannot read: {exc.strerror or exc}")
        if digest == pinned.sha256:
            return FileReport(pinned.rel, State.OK, False)
        return self._different(pinned, path, st.st_size, digest)

    def _sha256(self, path: str, rel: str, st: os.stat_result) -> str:
        # keyed by the path under the resolved root (resolving each file costs more than hashing it);
        # stat follows symlinks, so a linked file's key is its target's size, mtime and inode
        real = f"{self.real_root}/{rel}"
        key = stat_key(st)
        if self.cache is not None and (known := self.cache.get(real, key)) is not None:
            return known
        digest = hashlib.sha256()
        with open(path, "rb") as handle:
            while block := handle.read(1 << 20):
                digest.update(block)
        self.hashed += 1
        if self.cache is not None:
            self.cache.put(real, key, digest.hexdigest())
        return digest.hexdigest()

    def _different(self, pinned: FileEntry, path: str, size: int, digest: str | None = None) -> FileReport:
        """What differs (size, line count, sha256), and which copy it is where a detector knows."""
        if size > MAX_ANALYSED:  # not one of ours (the largest pinned file is 4 MB): only the size
            return FileReport(pinned.rel, State.DIFFERENT, False, f"different: size {size:,} (pinned {pinned.size:,})")
        try:
            with open(path, "rb") as handle:
                data = handle.read()
        except OSError as exc:
            return FileReport(pinned.rel, State.UNREADABLE, False, f"cannot read: {exc.strerror or exc}")
        digest = digest or hashlib.sha256(data).hexdigest()
        known = identify(pinned.rel, data, pinned.sha256, pinned.table)
        if known is not None and known.kind != "different":
            return FileReport(pinned.rel, State(known.kind), False, known.description)
        parts = [f"size {size:,} (pinned {pinned.size:,})" if size != pinned.size else f"size {size:,} as pinned"]
        if pinned.lines is not None:
            lines = data.count(b"\n")
            parts.append(f"lines {lines:,} (pinned {pinned.lines:,})" if lines != pinned.lines else f"lines {lines:,} as pinned")
        parts.append(f"sha256 {digest[:12]}... (pinned {pinned.sha256[:12]}...)")
        closer = f"; {known.description}" if known is not None else ""
        return FileReport(pinned.rel, State.DIFFERENT, False, "different: " + ", ".join(parts) + closer)


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
        return True
    except ValueError:
        return False


def open_cache(root: Path, cache_path: Path | None = None) -> HashCache | None:
    """The hash cache for ``root`` (None where it would lie inside the data root: never write there)."""
    path = default_cache_path() if cache_path is None else Path(cache_path)
    if _inside(path, root):
        return None
    return HashCache(path, root)


def check_data(
    root: Path,
    datasets: Sequence[str] | None = None,
    *,
    verify: str = "sha256",
    cache: HashCache | None | bool = True,
    manifest: Manifest | None = None,
) -> CheckReport:
    """Check ``datasets`` (default: every pinned one) of data root ``root`` against the manifest.

    ``verify``: ``"sha256"`` (default) or ``"size"`` (stat only). ``cache``: True for the default hash
    cache, False for none, or a :class:`HashCache`.
    """
    if verify not in ("sha256", "size"):
        raise ValueError(f"verify must be 'sha256' or 'size', not {verify!r}")
    manifest = manifest or load_manifest()
    names = list(datasets) if datasets else list(manifest.datasets)
    for name in names:
        manifest.dataset(name)  # unknown names fail before any work
    started = time.perf_counter()
    hash_cache = open_cache(root) if cache is True else (cache or None)
    checker = Checker(Path(root), manifest, verify, hash_cache if verify == "sha256" else None)
    reports = []
    for name in names:
        files = manifest.dataset(name)
        needed = set(files.needed)
        reports.append(DatasetReport(name, tuple(checker.file(rel, rel in needed) for rel in files.all)))
    if hash_cache is not None:
        hash_cache.flush()
    return CheckReport(
        Path(root),
        tuple(reports),
        verify,
        checker.hashed,
        0 if hash_cache is None else hash_cache.hits,
        time.perf_counter() - started,
        None if hash_cache is None else hash_cache.path,
        None if hash_cache is None else hash_cache.problem,
    )


def require_data(data_root: Path, datasets: Iterable[str], *, verify: str = "size", manifest: Manifest | None = None) -> tuple[str, ...]:
    """Raise :class:`DataCheckError` naming the first file a reader of ``datasets`` needs that is missing,
    unreadable or different from the pinned manifest. Datasets the manifest does not know (a spec, a
    reader of the caller's own) are not checked: returns their names. ``verify="size"`` (default)
    only stats the files (milliseconds); ``"sha256"`` also hashes them (through the hash cache)."""
    manifest = manifest or load_manifest()
    datasets = list(datasets)
    known = [d for d in datasets if d in manifest.datasets]
    unpinned = tuple(d for d in datasets if d not in manifest.datasets)
    if not known:
        return unpinned
    report = check_data(Path(data_root), known, verify=verify, cache=verify == "sha256", manifest=manifest)
    for dataset in report.datasets:
        bad = dataset.problems(needed=True)
        if bad:
            first = bad[0]
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise DataCheckError(
                dataset.name,
                first,
                f"{Path(data_root) / first.rel}: {first.detail or first.state.value}{more}; {dataset.name} needs it "
                f"(run `trajprep data check {dataset.name}` for the list, `trajprep data fetch {dataset.name}` to get it)",
            )
    return unpinned
