"""The store's row order (trajprep/store.py: ``sort_tracks``): numpy's lexsort with each run of one
(scene, subset) ranked once must give exactly the rows polars' ``sort(TRACK_ORDER)`` gives, for
scenes in and out of order, names polars and Python might order differently (non-ASCII, a prefix, a
space, empty), and null keys; a table already in order is returned as it is (not copied)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from trajprep.store import TRACK_ORDER, sort_tracks

NAMES = ["b", "a", "é", "ab", "a b", "Z", "zé", "\U0001F600", "", "a\u0301"]


def table(n: int, rng: np.random.Generator, *, runs: bool) -> pl.DataFrame:
    scenes, subsets = rng.choice(NAMES, size=n), rng.choice(["all", "train", "x"], size=n)
    if runs:  # a reader's rows: scene by scene (in no particular scene order)
        order = np.argsort(rng.permutation(len(NAMES))[np.searchsorted(sorted(NAMES), scenes)], kind="stable")
        scenes, subsets = scenes[order], subsets[order]
    frame = pl.DataFrame({"dataset": "d", "scene": scenes, "subset": subsets, "frame": rng.integers(0, 10**6, n),
                          "agent_id": rng.integers(-5, 10**4, n), "x": rng.normal(size=n), "source_line": np.arange(n)})
    return frame.unique(list(TRACK_ORDER), maintain_order=True)  # a store's keys are unique


@pytest.mark.parametrize("runs", [True, False])
def test_same_rows_as_polars_sort(runs: bool) -> None:
    """Random tables (unique keys, as a store's): the same rows in the same order as polars' sort."""
    rng = np.random.default_rng(int(runs))
    for _ in range(5):
        tracks = table(20_000, rng, runs=runs)
        assert sort_tracks(tracks).equals(tracks.sort(list(TRACK_ORDER)))


def test_sorted_table_is_returned_and_nulls_take_polars_sort() -> None:
    """A table in store order comes back as the same object; a null key is sorted by polars (nulls first)."""
    rng = np.random.default_rng(2)
    tracks = table(5_000, rng, runs=True).sort(list(TRACK_ORDER))
    assert sort_tracks(tracks) is tracks
    with_null = tracks.with_columns(pl.when(pl.col("source_line") == 7).then(None).otherwise(pl.col("agent_id")).alias("agent_id"))
    assert sort_tracks(with_null).equals(with_null.sort(list(TRACK_ORDER)))
    assert sort_tracks(tracks.head(1)).equals(tracks.head(1)) and sort_tracks(tracks.head(0)).height == 0
