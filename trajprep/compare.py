"""How well the official ETH/UCY releases reproduce the benchmark files (``eth-ucy/all_data``).

The benchmark (Social-GAN release) was cut from the official annotations by resampling every
track on the multiples of 10 frames (of the official frame numbering) from its first to its last
frame, each rounded half up to the nearest multiple of 10, by linear interpolation, extending the
end segments linearly where the rounding steps outside the track (at most half a step). ETH values
were then written with 2 decimals; UCY values with 10. :func:`benchmark_resample` re-does that;
:func:`official_vs_benchmark` measures the agreement per scene.

Agreement counts a benchmark row as reproduced when both coordinates are within ``tol`` (0.005 m,
the 2-decimal rounding bound; a Euclidean 0.005 m disc covers only pi/4 of the rounding square).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from trajprep.geometry import apply_homography
from trajprep.readers import eth, ucy
from trajprep.readers.eth_ucy import read_benchmark_file
from trajprep.readers.resample import grid_frames, group_bounds, interpolate, nearest_grid

BENCHMARK_STEP = 10
TOLERANCE_M = 0.005
# The benchmark's 2-decimal values are not exact in binary: allow a rounding bound plus float noise.
_FLOAT_SLACK = 1e-9


@dataclass(frozen=True)
class Comparison:
    """Agreement of one official scene, resampled, with its benchmark file."""

    official: str           # e.g. "eth/seq_eth"
    benchmark: str          # e.g. "biwi_eth"
    benchmark_rows: int
    resampled_rows: int
    matched_rows: int       # benchmark rows whose (agent, frame) the resampling produced
    within: int             # matched rows with |dx| and |dy| <= tolerance
    within_euclidean: int   # matched rows with a distance <= tolerance
    median_m: float         # distance over matched rows
    p95_m: float
    max_m: float
    tolerance_m: float = TOLERANCE_M

    @property
    def share_within(self) -> float:
        return self.within / self.benchmark_rows if self.benchmark_rows else float("nan")

    @property
    def share_within_euclidean(self) -> float:
        return self.within_euclidean / self.benchmark_rows if self.benchmark_rows else float("nan")


def benchmark_resample(
    agents: np.ndarray, frames: np.ndarray, xy: np.ndarray, step: int = BENCHMARK_STEP
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample tracks as the benchmark was made: (agent ids, frames, xy) on the nearest-grid span.

    Input rows must be sorted by (agent, frame) with increasing frames per agent. Agents with a
    single sample are dropped (the benchmark cannot interpolate them and does not list them).
    """
    start, count = group_bounds(agents)
    rows = np.repeat(count >= 2, count)
    agents, frames, xy = agents[rows], np.asarray(frames, dtype=np.float64)[rows], np.asarray(xy)[rows]
    start, count = group_bounds(agents)
    first, last = nearest_grid(frames[start], frames[start + count - 1], step)
    group, grid = grid_frames(first, last, step)
    values = interpolate(start, count, frames, xy, group, grid, extrapolate=True)
    return agents[start][group], grid, values


def compare_tracks(
    official: str,
    benchmark: str,
    resampled: tuple[np.ndarray, np.ndarray, np.ndarray],
    bench: tuple[np.ndarray, np.ndarray, np.ndarray],
    tol: float = TOLERANCE_M,
) -> Comparison:
    """Join resampled official rows to benchmark rows on (agent, frame) and measure the distances."""
    ours = pl.DataFrame({"agent": resampled[0], "frame": resampled[1], "x": resampled[2][:, 0], "y": resampled[2][:, 1]})
    theirs = pl.DataFrame({"agent": bench[0], "frame": bench[1], "bx": bench[2][:, 0], "by": bench[2][:, 1]})
    joined = theirs.join(ours, on=["agent", "frame"], how="inner")
    dx = (joined["x"] - joined["bx"]).abs().to_numpy()
    dy = (joined["y"] - joined["by"]).abs().to_numpy()
    dist = np.hypot(dx, dy)
    bound = tol + _FLOAT_SLACK
    return Comparison(
        official=official,
        benchmark=benchmark,
        benchmark_rows=theirs.height,
        resampled_rows=ours.height,
        matched_rows=joined.height,
        within=int(((dx <= bound) & (dy <= bound)).sum()),
        within_euclidean=int((dist <= bound).sum()),
        median_m=float(np.median(dist)) if dist.size else float("nan"),
        p95_m=float(np.percentile(dist, 95)) if dist.size else float("nan"),
        max_m=float(dist.max()) if dist.size else float("nan"),
        tolerance_m=tol,
    )


def _sorted(agents: np.ndarray, frames: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    order = np.lexsort((frames, agents))
    return agents[order], frames[order], xy[order]


def eth_vs_benchmark(data_root: Path, seq: str) -> Comparison:
    """``eth-official/.../<seq>/obsmat.txt`` resampled vs ``eth-ucy/all_data/biwi_<...>.txt``."""
    benchmark = eth.SEQUENCES[seq][2]
    frames, agents, xy, _ = eth.read_obsmat(data_root / eth.BASE / seq / "obsmat.txt")
    resampled = benchmark_resample(*_sorted(agents, frames, xy))
    b_frames, b_agents, b_xy, _ = read_benchmark_file(data_root / "eth-ucy" / "all_data" / f"{benchmark}.txt")
    return compare_tracks(f"eth/{seq}", benchmark, resampled, (b_agents, b_frames, b_xy))


def ucy_vs_benchmark(data_root: Path, scene: str) -> Comparison:
    """``ucy-official/<scene>.vsp`` control points in metres, resampled, vs ``eth-ucy/all_data/<scene>.txt``."""
    vsp = ucy.parse_vsp(data_root / ucy.BASE / f"{scene}.vsp")
    h = ucy.load_metre_homography(data_root)
    metres = apply_homography(h, ucy.centred_to_image(vsp.points[:, :2]))
    resampled = benchmark_resample(vsp.spline + 1, vsp.points[:, 2], metres)
    b_frames, b_agents, b_xy, _ = read_benchmark_file(data_root / "eth-ucy" / "all_data" / f"{scene}.txt")
    return compare_tracks(f"ucy/{scene}", scene, resampled, (b_agents, b_frames, b_xy))


def official_vs_benchmark(data_root: Path) -> list[Comparison]:
    """Every official scene that has a benchmark file: ETH's two sequences, then the six UCY scenes."""
    return [eth_vs_benchmark(data_root, s) for s in eth.SEQUENCES] + [
        ucy_vs_benchmark(data_root, s) for s in ucy.BENCHMARK_SCENES
    ]


def format_table(rows: list[Comparison]) -> str:
    """A Markdown table of the comparisons."""
    head = (
        "| official | benchmark | benchmark rows | matched | within 0.005 m (per coord.) | within 0.005 m (distance) "
        "| median error (m) | p95 error (m) | max error (m) |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|\n"
    )
    body = "".join(
        f"| {r.official} | {r.benchmark} | {r.benchmark_rows} | {r.matched_rows} | {100 * r.share_within:.2f}% "
        f"| {100 * r.share_within_euclidean:.2f}% | {r.median_m:.2e} | {r.p95_m:.2e} | {r.max_m:.2e} |\n"
        for r in rows
    )
    return head + body
