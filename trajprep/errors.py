"""Typed errors. Every failure the user can cause names the file, the line and the problem."""

from __future__ import annotations

from pathlib import Path


class TrajprepError(Exception):
    """Base class of every error trajprep raises on purpose (the CLI prints these without a traceback)."""


class DataRootError(TrajprepError):
    """The dataset root could not be found or does not have the expected layout."""


class MissingInputError(TrajprepError):
    """A file the reader needs (homography, image, annotation) does not exist."""

    def __init__(self, path: Path | str, what: str) -> None:
        self.path = Path(path)
        self.what = what
        super().__init__(f"{self.path}: missing {what}")


class InputFormatError(TrajprepError):
    """A value in an input file is malformed.

    >>> str(InputFormatError("a.txt", 3, "x1", "non-numeric value"))
    "a.txt:3: non-numeric value: 'x1'"
    """

    def __init__(self, path: Path | str, line: int | None, value: object, problem: str) -> None:
        self.path = Path(path)
        self.line = line
        self.value = value
        self.problem = problem
        where = f"{self.path}:{line}" if line is not None else f"{self.path}"
        super().__init__(f"{where}: {problem}: {value!r}")


class StoreError(TrajprepError):
    """The track store is missing, incomplete, or was written by an incompatible version."""


class SplitError(TrajprepError):
    """An unknown split, fold or phase was requested, or a split refers to scenes not in the store."""
