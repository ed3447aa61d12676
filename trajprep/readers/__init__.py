"""One module per source format; each exposes ``NAME``, ``OPTIONS`` (the :class:`IngestOptions`
fields it reads), ``inputs(data_root, options)`` and ``read(data_root, options) -> SourceTables``
(see :mod:`trajprep.readers.base`)."""

from __future__ import annotations

import importlib
from types import ModuleType

from trajprep.errors import TrajprepError
from trajprep.readers.base import IngestOptions, SourceTables

# dataset name -> module (imported lazily so one broken optional dependency does not hide the others)
READER_MODULES: dict[str, str] = {
    "eth-ucy": "trajprep.readers.eth_ucy",
    "eth": "trajprep.readers.eth",
    "ucy": "trajprep.readers.ucy",
    "sdd": "trajprep.readers.sdd",
    "sdd-trajnet": "trajprep.readers.sdd_trajnet",
    "gcs": "trajprep.readers.gcs",
}

DATASETS: tuple[str, ...] = tuple(READER_MODULES)


def get_reader(name: str) -> ModuleType:
    """The reader module of a dataset (``.NAME``, ``.inputs``, ``.read``)."""
    if name not in READER_MODULES:
        raise TrajprepError(f"unknown dataset {name!r}; choose from {', '.join(DATASETS)}")
    return importlib.import_module(READER_MODULES[name])


__all__ = ["DATASETS", "IngestOptions", "SourceTables", "get_reader"]
