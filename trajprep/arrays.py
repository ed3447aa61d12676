"""Small sort-based array helpers for the hot paths.

``np.unique`` on numpy 2.x hashes integer input (and its first call in a process costs ~15 ms of
set-up); these sort, which is what the callers need anyway (sorted output, first occurrences).

>>> unique_sorted(np.array([3, 1, 3, 2]))
array([1, 2, 3])
>>> unique_inverse(np.array([30, 10, 30]))
(array([10, 30]), array([1, 0, 1]))
"""

from __future__ import annotations

import numpy as np


def _new_value(s: np.ndarray) -> np.ndarray:
    """(n,) bool: where a sorted array starts a new value."""
    new = np.empty(s.shape[0], dtype=bool)
    new[:1] = True
    np.not_equal(s[1:], s[:-1], out=new[1:])
    return new


def unique_sorted(values: np.ndarray) -> np.ndarray:
    """The distinct values, ascending (``np.unique(values)``)."""
    s = np.sort(np.asarray(values).ravel())
    return s[_new_value(s)]


def unique_inverse(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct values ascending, index of each input element in them), the input flattened."""
    flat = np.asarray(values).ravel()
    order = np.argsort(flat, kind="stable")
    s = flat[order]
    new = _new_value(s)
    inverse = np.empty(flat.shape[0], dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return s[new], inverse


def runs_of_sorted(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(distinct values, index of each one's first occurrence, its count) of an ascending array."""
    s = np.asarray(values).ravel()
    first = np.flatnonzero(_new_value(s))
    return s[first], first, np.diff(np.append(first, s.shape[0]))


def lexsort_unless_sorted(minor: np.ndarray, major: np.ndarray) -> np.ndarray | slice:
    """``np.lexsort((minor, major))``, or ``slice(None)`` when the rows already are in that order
    (strictly increasing ``minor`` within each run of ``major``): readers hand rows over in store
    order (agent, frame), and a 2 M-row lexsort is ~0.15 s a call where this check is ~0.05 s.

    >>> lexsort_unless_sorted(np.array([0, 1, 0]), np.array([1, 1, 2]))
    slice(None, None, None)
    >>> lexsort_unless_sorted(np.array([1, 0]), np.array([1, 1])).tolist()
    [1, 0]
    """
    minor, major = np.asarray(minor), np.asarray(major)
    if minor.size < 2:
        return slice(None)
    up = major[1:] > major[:-1]
    if bool(np.all(up | ((major[1:] == major[:-1]) & (minor[1:] > minor[:-1])))):
        return slice(None)
    return np.lexsort((minor, major))
