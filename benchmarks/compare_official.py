"""Print how well the official ETH/UCY releases reproduce the benchmark files (Markdown tables).

    .venv/bin/python benchmarks/compare_official.py [--data DIR] [--alternatives]

``--alternatives`` also scores the conversions that do *not* reproduce the benchmark (for
docs/official-vs-benchmark.md): ETH rows re-indexed (seq_eth step 6 -> 10, seq_hotel frame - 1)
without resampling, the
tracks' own span instead of the nearest-grid span, cubic-spline interpolation of the UCY
control points, and the benchmark's own ``eth-ucy/homography`` for UCY metres.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from trajprep.compare import Comparison, benchmark_resample, compare_tracks, format_table, official_vs_benchmark
from trajprep.geometry import apply_homography
from trajprep.paths import resolve_data_root
from trajprep.readers import eth, ucy
from trajprep.readers.base import load_homography_txt
from trajprep.readers.eth_ucy import read_benchmark_file
from trajprep.readers.resample import grid_frames, group_bounds, inside_grid, interpolate


def _bench(data_root: Path, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    frames, agents, xy, _ = read_benchmark_file(data_root / "eth-ucy" / "all_data" / f"{name}.txt")
    return agents, frames, xy


def eth_reindexed(data_root: Path, seq: str) -> Comparison:
    """obsmat rows as they are, with frame ids re-indexed onto the benchmark's: seq_eth's
    780 + 6k -> 780 + 10k; seq_hotel's 1 + 10k -> 10k (trajnet++'s ``frame - 1`` reading)."""
    frames, agents, xy, _ = eth.read_obsmat(data_root / eth.BASE / seq / "obsmat.txt")
    _, step, bench = eth.SEQUENCES[seq]
    if step == 10:
        mapped = frames - 1
    else:
        mapped = np.round(frames[0] + (frames - frames[0]) * 10 / step).astype(np.int64)
    return compare_tracks(f"eth/{seq} re-indexed", bench, (agents, mapped, xy), _bench(data_root, bench))


def eth_inside(data_root: Path, seq: str) -> Comparison:
    """obsmat interpolated on the multiples of 10 inside each track (no half-step extension)."""
    frames, agents, xy, _ = eth.read_obsmat(data_root / eth.BASE / seq / "obsmat.txt")
    order = np.lexsort((frames, agents))
    agents, frames, xy = agents[order], frames[order].astype(np.float64), xy[order]
    start, count = group_bounds(agents)
    group, grid = grid_frames(*inside_grid(frames[start], frames[start + count - 1], 10), 10)
    values = interpolate(start, count, frames, xy, group, grid)
    bench = eth.SEQUENCES[seq][2]
    return compare_tracks(f"eth/{seq} inside span", bench, (agents[start][group], grid, values), _bench(data_root, bench))


def ucy_cubic(data_root: Path, scene: str) -> Comparison:
    """Control points through a not-a-knot cubic spline per coordinate (linear below 4 points)."""
    from scipy.interpolate import CubicSpline

    vsp = ucy.parse_vsp(data_root / ucy.BASE / f"{scene}.vsp")
    metres = apply_homography(ucy.load_metre_homography(data_root), ucy.centred_to_image(vsp.points[:, :2]))
    agents, grid, linear = benchmark_resample(vsp.spline + 1, vsp.points[:, 2], metres)
    values = linear.copy()
    for s in np.unique(vsp.spline):  # a diagnostic: one scipy spline per track
        rows = vsp.spline == s
        if rows.sum() >= 4:
            q = agents == s + 1
            values[q] = CubicSpline(vsp.points[rows, 2], metres[rows], axis=0)(grid[q])
    return compare_tracks(f"ucy/{scene} cubic", scene, (agents, grid, values), _bench(data_root, scene))


def ucy_benchmark_h(data_root: Path, scene: str) -> Comparison:
    """Image pixels -> metres through ``eth-ucy/homography/<scene>_H.txt`` instead of the UCY scale."""
    vsp = ucy.parse_vsp(data_root / ucy.BASE / f"{scene}.vsp")
    h = load_homography_txt(data_root / "eth-ucy" / "homography" / f"{scene}_H.txt")
    metres = apply_homography(h, ucy.centred_to_image(vsp.points[:, :2]))
    resampled = benchmark_resample(vsp.spline + 1, vsp.points[:, 2], metres)
    return compare_tracks(f"ucy/{scene} eth-ucy H", scene, resampled, _bench(data_root, scene))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, help="dataset root (default: $TRAJPREP_DATA or ../shared/datasets)")
    parser.add_argument("--alternatives", action="store_true", help="also score the conversions that do not match")
    args = parser.parse_args()
    data_root = resolve_data_root(args.data)
    print(format_table(official_vs_benchmark(data_root)), end="")
    if args.alternatives:
        rows = [f(data_root, s) for f in (eth_reindexed, eth_inside) for s in eth.SEQUENCES]
        rows += [f(data_root, s) for f in (ucy_cubic, ucy_benchmark_h) for s in ("crowds_zara01", "crowds_zara02", "students003")]
        print("\nalternatives that do not reproduce the benchmark:\n")
        print(format_table(rows), end="")


if __name__ == "__main__":
    main()
