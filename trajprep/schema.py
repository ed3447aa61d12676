"""Column schemas of the track store's two tables.

``tracks``: one row per (dataset, scene, subset, frame, agent) observation at 2.5 Hz.
``scenes``: one row per (dataset, scene, subset): the source file, frame rate, homography, image.

``subset`` says which file of a scene the rows came from: ``all`` for a whole recording
(``eth-ucy/all_data``, the official releases), ``train``/``val`` for the benchmark cuts, ``train``/``test``
for the TrajNet SDD split. Benchmark coordinates are kept exactly as parsed from the text (float64),
so the exporter can reproduce the paper's rounding.
"""

from __future__ import annotations

import polars as pl

TRACK_SCHEMA: dict[str, pl.DataType] = {
    "dataset": pl.Utf8,
    "scene": pl.Utf8,
    "subset": pl.Utf8,
    "frame": pl.Int64,          # native frame id as written in the source
    "time_s": pl.Float64,       # frame / native fps
    "agent_id": pl.Int64,
    "agent_class": pl.Utf8,     # pedestrian, biker, skater, cart, car, bus
    "x": pl.Float64,            # metres (world frame of the scene's homography); null when unknown
    "y": pl.Float64,
    "px": pl.Float64,           # image pixels of the scene image; null when no image/homography
    "py": pl.Float64,
    "generated": pl.Boolean,    # SDD: interpolated by the annotation tool rather than drawn
    "source_line": pl.Int64,    # 1-based line in source_file of the row (or of its first sample)
}

SCENE_SCHEMA: dict[str, pl.DataType] = {
    "dataset": pl.Utf8,
    "scene": pl.Utf8,
    "subset": pl.Utf8,
    "source_file": pl.Utf8,     # relative to the data root
    "native_fps": pl.Float64,
    "frame_step": pl.Int64,     # native frames between two 2.5 Hz samples
    "units": pl.Utf8,           # units of the benchmark coordinates: "m" or "px"
    "homography": pl.List(pl.Float64),  # 9 values, row-major, image pixels -> world metres
    "image_path": pl.Utf8,      # relative to the data root
    "image_group": pl.Utf8,
    "image_width": pl.Int64,
    "image_height": pl.Int64,
    "metadata": pl.Utf8,        # JSON: dataset-specific extras (ETH groups/destinations, SDD scale source)
    "rows": pl.Int64,
    "agents": pl.Int64,
}

SCENE_KEY = ("dataset", "scene", "subset")


def empty_tracks() -> pl.DataFrame:
    return pl.DataFrame(schema=TRACK_SCHEMA)


def conform(frame: pl.DataFrame, schema: dict[str, pl.DataType]) -> pl.DataFrame:
    """Select ``schema``'s columns in order with its dtypes, adding missing nullable columns as nulls."""
    columns = []
    for name, dtype in schema.items():
        if name in frame.columns:
            columns.append(pl.col(name).cast(dtype))
        else:
            columns.append(pl.lit(None, dtype=dtype).alias(name))
    return frame.select(columns)
