"""trajprep: pedestrian-trajectory datasets → the LMTraj question-answering corpus."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("trajprep")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.1.0"

__all__ = ["__version__"]
