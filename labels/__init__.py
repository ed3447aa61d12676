"""Heuristic pseudo-labelers for the LMTraj auxiliary questions (vectorised, per-profile thresholds).

>>> from labels import compute_labels, Labels, PROFILES   # doctest: +SKIP
>>> labels = compute_labels(windows, prompts, profile="lmtraj")   # doctest: +SKIP
"""

from labels.core import DIRECTIONS, Labels, compute_labels
from labels.thresholds import PROFILES, LabelError, LabelThresholds, get_profile

__all__ = ["DIRECTIONS", "PROFILES", "LabelError", "LabelThresholds", "Labels", "compute_labels", "get_profile"]
