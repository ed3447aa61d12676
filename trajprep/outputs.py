"""Output directories trajprep owns: recognised by a ledger, locked, written durably.

Every command that writes a directory (ingest, caption and label into the store, export, tokenizer
train) goes through :class:`OutputDir`:

- **Ownership.** ``DIR/.trajprep-owned.json`` (the ledger) names the directory's kind (``store``,
  ``corpus``, ``tokenizer``, ``tracks``, ``predictions``) and every file trajprep wrote there. A new or empty directory is claimed;
  a non-empty one without a ledger, or with another kind's ledger, is refused. A file that exists
  but is not in the ledger is never overwritten or deleted (:class:`OwnershipError` names it). A file
  is entered in the ledger *before* it is renamed into place, so a crash can leave a ledger entry
  without its file (harmless) but never a file trajprep wrote without its entry.
- **Places that are never outputs**: the data root (or anything inside it), the store (for a
  command that reads it), and symlinks that resolve to them.
- **Durability.** :meth:`OutputDir.atomic` writes a temporary file in the same directory
  (``.trajprep-tmp-*``), fsyncs it, renames it onto the target and fsyncs the directory. Temporary
  files of a killed run are removed by the next run that holds the lock.
- **Locking.** ``DIR/.trajprep.lock`` is held with ``flock`` (exclusive to write, shared to read)
  while a command works: a second writer is refused with the holder's pid and command; the kernel
  drops the lock of a process that dies, so a stale lock is simply taken over.
- **Other selections** (the one rule of docs/reliability.md). A run replaces the files of its own
  selection (folds, phases, variants, model types...) and keeps what trajprep wrote there for
  another; ``--prune`` removes those, each printed. A command that writes an output folder (a new
  one, e.g. predictions, too) does, with ``mine`` its selection's relative paths::

      with OutputDir(out, "predictions", protected={"the store": store}) as od:
          for rel in mine:
              od.write_text(rel, text_of(rel))                   # or od.atomic(rel)
          others = od.settle({*mine, MANIFEST}, prune)           # Others(kept=...) or Others(removed=...)
          od.write_text(MANIFEST, manifest_of(mine, others.kept))  # list the kept files too
      report_others(out, others.kept, others.removed)            # trajprep.commands.common

  and takes ``@prune_option`` (``trajprep.commands.common``) on its click command. ``settle`` never
  touches a file outside the ledger.

>>> import tempfile, pathlib
>>> root = pathlib.Path(tempfile.mkdtemp()) / "out"
>>> with OutputDir(root, "corpus") as out:
...     with out.atomic("a.txt") as tmp:
...         _ = tmp.write_text("hi")
>>> sorted(OutputDir.read_ledger(root)["files"])
['a.txt']
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from trajprep.errors import TrajprepError

LEDGER = ".trajprep-owned.json"
LOCK = ".trajprep.lock"
TMP_PREFIX = ".trajprep-tmp-"
LEDGER_FORMAT = 1
KINDS = ("store", "corpus", "tokenizer", "tracks", "predictions")  # tracks: interchange files (trajprep tracks export); predictions: trajprep predict


@dataclass(frozen=True)
class Others:
    """What a run did with the files another selection wrote in its output directory (the one rule of
    docs/reliability.md): ``kept`` (the default) or ``removed`` (``--prune``), relative paths, sorted."""

    kept: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()


class OwnershipError(TrajprepError):
    """An output path is not trajprep's to write (a foreign directory or file, the data, the store)."""


class LockedError(TrajprepError):
    """Another trajprep process is writing (or reading) the directory."""


class OutputWriteError(TrajprepError):
    """The filesystem refused a write (full, quota, read-only, permission)."""


# errno -> what the user should know; anything else is reported with its strerror
WRITE_ERRORS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EROFS: "read-only filesystem",
}


def write_error(path: Path | str, exc: OSError) -> OutputWriteError:
    """A one-line error naming ``path`` for an OSError raised while writing it."""
    what = WRITE_ERRORS.get(exc.errno or 0, exc.strerror or str(exc))
    return OutputWriteError(f"{path}: cannot write: {what}")


def fsync_dir(path: Path) -> None:
    """Make a rename in ``path`` durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _inside(path: Path, other: Path) -> bool:
    return path == other or other in path.parents


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(target: Path, durable: bool = True) -> Iterator[Path]:
    """A temporary file beside ``target`` (its directory exists); on success fsynced and renamed onto
    it, then the directory fsynced (``durable=False``: renamed only). An OSError of the filesystem
    becomes :class:`OutputWriteError` naming the file. No ownership check: :meth:`OutputDir.atomic` does that."""
    tmp = target.parent / f"{TMP_PREFIX}{target.name}-{os.getpid()}-{os.urandom(4).hex()}"
    try:
        try:
            tmp.touch(0o666 & ~_umask())
            yield tmp
            if durable:
                fsync_file(tmp)
            os.replace(tmp, target)
            if durable:
                fsync_dir(target.parent)
        except OSError as exc:
            if exc.errno in WRITE_ERRORS:
                raise write_error(target, exc) from None
            raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


class OutputDir:
    """A directory trajprep writes (see the module docstring).

    ``kind``: what it holds. ``protected``: ``{description: path}`` of places that must not be (or
    contain) the output, e.g. ``{"the data root": root, "the store": store}``. ``shared=True`` takes
    the lock shared (readers of a store) and claims nothing.
    """

    def __init__(self, root: Path | str, kind: str, *, protected: Mapping[str, Path | None] | None = None,
                 shared: bool = False, command: str | None = None) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown output kind {kind!r}")
        self.root = Path(root)
        self.kind = kind
        self.shared = shared
        self.command = command or " ".join(["trajprep", *sys.argv[1:2]])
        self._protected = {k: Path(v) for k, v in (protected or {}).items() if v is not None}
        self._lock_fd: int | None = None
        self._files: dict[str, None] = {}
        self._created: list[Path] = []
        self._subdirs: list[Path] = []  # directories under root this run made for its files

    # ------------------------------------------------------------------ ledger

    @staticmethod
    def read_ledger(root: Path | str) -> dict | None:
        """The ledger of ``root``, or None when it has none (or an unreadable one)."""
        path = Path(root) / LEDGER
        try:
            ledger = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            raise OwnershipError(f"{path}: unreadable ownership ledger; move the directory aside") from None
        if not isinstance(ledger, dict) or ledger.get("format") != LEDGER_FORMAT or not isinstance(ledger.get("files"), list):
            raise OwnershipError(f"{path}: not a trajprep ownership ledger")
        return ledger

    def _save_ledger(self) -> None:
        ledger = {"format": LEDGER_FORMAT, "kind": self.kind, "files": sorted(self._files)}
        target = self.root / LEDGER
        tmp = self.root / f"{TMP_PREFIX}ledger-{os.getpid()}"
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(json.dumps(ledger, indent=1) + "\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
            fsync_dir(self.root)
        except OSError as exc:
            raise write_error(target, exc) from None
        finally:
            with contextlib.suppress(OSError):
                tmp.unlink()

    # ------------------------------------------------------------------ claim

    def _check_place(self) -> None:
        real = self.root.resolve()
        for what, path in self._protected.items():
            other = path.resolve()
            if _inside(real, other):
                where = "is" if real == other else "is inside"
                link = f" (through the symlink {self.root})" if self.root.absolute() != real else ""
                raise OwnershipError(f"{self.root}: the output {where} {what} {path}{link}; choose another --out")
        if self.root.exists() and not self.root.is_dir():
            raise OwnershipError(f"{self.root}: exists and is not a directory")

    def _claim(self) -> None:
        ledger = self.read_ledger(self.root)
        if ledger is None:
            # our lock and temporaries are what a run killed before its first ledger leaves behind
            foreign = [p.name for p in self.root.iterdir() if p.name != LOCK and not p.name.startswith(TMP_PREFIX)]
            if foreign:
                raise OwnershipError(
                    f"{self.root}: not empty and not written by trajprep (no {LEDGER}; holds e.g. {sorted(foreign)[0]!r}); "
                    "choose a new or empty directory"
                )
        elif ledger.get("kind") != self.kind:
            raise OwnershipError(f"{self.root}: a trajprep {ledger.get('kind')} directory, not a {self.kind}; choose another directory")
        else:
            self._files = dict.fromkeys(ledger["files"])

    def check(self) -> None:
        """The ownership checks of :meth:`__enter__` alone: no directory made, no lock (dry runs)."""
        self._check_place()
        if self.root.is_dir():
            self._claim()

    def __enter__(self) -> "OutputDir":
        self._check_place()
        if self.shared:
            if not self.root.is_dir():
                raise OwnershipError(f"{self.root}: no such directory")
        else:
            missing = [d for d in (self.root, *self.root.parents) if not d.exists()]
            try:
                self.root.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise write_error(self.root, exc) from None
            self._created = missing  # removed again if the command fails before writing a file
            self._claim()  # refuse a foreign directory before putting a lock file in it
        self._lock()
        try:
            if not self.shared:
                self._claim()  # again, under the lock: another process may have written meanwhile
                self._remove_stale_temporaries()
                if not (self.root / LEDGER).exists():
                    self._save_ledger()
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *rest: object) -> None:
        try:
            if exc_type is not None:
                # a failed run leaves no empty directory of its own making (rmdir takes only empty ones)
                for d in sorted(self._subdirs, key=lambda d: len(d.parts), reverse=True):
                    with contextlib.suppress(OSError):
                        d.rmdir()
            if exc_type is not None and self._created and not any((self.root / r).exists() for r in self._files):
                # a failed first run leaves no empty output behind (nothing was written but our marks)
                for name in (LEDGER, LOCK):
                    with contextlib.suppress(FileNotFoundError):
                        (self.root / name).unlink()
                for d in self._created:
                    with contextlib.suppress(OSError):
                        d.rmdir()
        finally:
            self._unlock()

    # ------------------------------------------------------------------ lock

    def _lock(self) -> None:
        path = self.root / LOCK
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
        except OSError as exc:
            if not self.shared:
                raise write_error(path, exc) from None
            # a reader of a read-only store: lock the existing file, or there is no writer to fear
            try:
                fd = os.open(path, os.O_RDONLY)
            except OSError:
                return
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            raise self._busy(fd) from None
        if not self.shared:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"pid {os.getpid()}: {self.command}\n".encode(), 0)
        self._lock_fd = fd

    def _busy(self, fd: int) -> LockedError:
        """Why the lock was refused: a writer holds it (its pid and command are in the file), or —
        for a writer asking — readers share it (they leave no record)."""
        readers_only = False
        if not self.shared:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
                readers_only = True
            except BlockingIOError:
                pass
        holder = ""
        with contextlib.suppress(OSError, UnicodeDecodeError):
            holder = os.pread(fd, 512, 0).decode().strip()
        os.close(fd)
        if readers_only:
            return LockedError(f"{self.root}: another trajprep process is reading it (e.g. an export of this store); wait for it to finish")
        return LockedError(f"{self.root}: another trajprep process is writing it ({holder or 'pid unknown'}); wait for it to finish")

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing drops the flock
            self._lock_fd = None

    # ------------------------------------------------------------------ files

    def _remove_stale_temporaries(self) -> None:
        """Temporary files of a killed run (our naming, in directories we own)."""
        dirs = {self.root} | {(self.root / rel).parent for rel in self._files}
        for d in dirs:
            if d.is_dir():
                for p in d.iterdir():
                    if p.name.startswith(TMP_PREFIX) and p.is_file():
                        p.unlink()

    def owns(self, rel: str) -> bool:
        return rel in self._files

    def owned(self, prefix: str = "") -> list[str]:
        """Files of the ledger under ``prefix`` (a relative directory), sorted."""
        return sorted(r for r in self._files if r.startswith(prefix))

    def path(self, rel: str) -> Path:
        """``root/rel`` after checking it may be written: free, or a file trajprep wrote."""
        if self.shared:
            raise OwnershipError(f"{self.root}: opened for reading only")
        target = self.root / rel
        if rel not in self._files and (target.exists() or target.is_symlink()):
            raise OwnershipError(
                f"{target}: exists and was not written by trajprep (not in {self.root / LEDGER}); "
                "move it away, trajprep will not overwrite it"
            )
        return target

    def claim(self, rel: str) -> Path:
        """Enter ``rel`` in the ledger (durably) before it is written; returns its path."""
        target = self.path(rel)
        if rel not in self._files:
            self._files[rel] = None
            self._save_ledger()
        return target

    @contextlib.contextmanager
    def atomic(self, rel: str) -> Iterator[Path]:
        """Yield a temporary path; on success it is fsynced and renamed onto ``root/rel`` (durable).
        An OSError of the filesystem becomes :class:`OutputWriteError` naming the file."""
        target = self.claim(rel)
        missing = [d for d in (target.parent, *target.parent.parents) if _inside(d, self.root) and d != self.root and not d.exists()]
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise write_error(target.parent, exc) from None
        self._subdirs.extend(missing)
        with atomic_file(target) as tmp:
            yield tmp

    def write_text(self, rel: str, text: str) -> Path:
        with self.atomic(rel) as tmp:
            tmp.write_text(text, encoding="utf-8")
        return self.root / rel

    def remove(self, rel: str) -> None:
        """Delete a file trajprep wrote (and drop it from the ledger); never any other."""
        if rel not in self._files:
            raise OwnershipError(f"{self.root / rel}: not written by trajprep; not removing it")
        with contextlib.suppress(FileNotFoundError):
            (self.root / rel).unlink()
        del self._files[rel]
        self._save_ledger()

    def others(self, keep: Iterable[str]) -> list[str]:
        """Files of the ledger, present on disk, that are not in ``keep`` (this run's selection and
        bookkeeping): what another selection wrote. Sorted."""
        keep = set(keep)
        return [rel for rel in sorted(self._files) if rel not in keep and (self.root / rel).is_file()]

    def settle(self, keep: Iterable[str], prune: bool) -> Others:
        """Apply the rule for files of other selections once this run's files are in place: keep
        them, or with ``prune`` remove each (and the directories that leaves empty; a directory
        holding anything else stays). Ledger entries whose file is gone are dropped either way."""
        keep = set(keep)
        others = self.others(keep)
        if not prune:
            return Others(kept=tuple(others))
        for rel in sorted(set(self._files) - keep):
            self.remove(rel)
            parent = (self.root / rel).parent
            while parent != self.root and _inside(parent, self.root):
                try:
                    parent.rmdir()  # only an empty directory
                except OSError:
                    break
                parent = parent.parent
        if others:
            fsync_dir(self.root)
        return Others(removed=tuple(others))
