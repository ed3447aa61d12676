"""trajprep: pedestrian-trajectory datasets → the LMTraj question-answering corpus."""

# The package version (pyproject.toml reads it from here). A literal, not importlib.metadata: that
# import costs ~30 ms at every start of the command line.
__version__ = "0.1.0"

__all__ = ["__version__"]
