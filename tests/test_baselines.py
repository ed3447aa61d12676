"""The zero-shot baselines reproduce LMTraj's table on the real ETH/UCY benchmark."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline, interp1d

from trajprep.eval.baselines import cubic, kalman, linear, stop
from trajprep.eval.metrics import MetricError, ade_fde, best_of_k

# LMTraj (CVPR 2024), zero-shot table, ADE/FDE in metres.
PAPER = {
    "stop": {"eth": (2.84, 4.82), "hotel": (1.15, 2.09), "univ": (1.36, 2.47), "zara1": (2.51, 4.61), "zara2": (1.38, 2.53)},
    "linear": {"eth": (1.00, 2.23), "hotel": (0.32, 0.62), "univ": (0.52, 1.17), "zara1": (0.43, 0.96), "zara2": (0.33, 0.73)},
    "kalman": {"eth": (0.94, 2.13), "hotel": (0.26, 0.50), "univ": (0.55, 1.20), "zara1": (0.45, 0.98), "zara2": (0.34, 0.75)},
}
TARGETS = {"eth": 181, "hotel": 1053, "univ": 24334, "zara1": 2253, "zara2": 5833}


def test_cli_reproduces_the_paper_table(eth_ucy_store: Path, cli, tmp_path: Path) -> None:
    out = tmp_path / "baselines.json"
    proc = cli("eval", "baselines", "--store", eth_ucy_store, "--split", "leave-one-out", "--json", out)
    table = json.loads(out.read_text())
    assert table["targets"] == TARGETS and table["units"] == "m"
    for method, folds in PAPER.items():
        for fold, (ade, fde) in folds.items():
            got = table["methods"][method][fold]
            assert (f"{got['ade']:.2f}", f"{got['fde']:.2f}") == (f"{ade:.2f}", f"{fde:.2f}"), (method, fold, got)
        avg = table["methods"][method]["average"]
        assert avg["ade"] == pytest.approx(np.mean([table["methods"][method][f]["ade"] for f in folds]))
    assert "Kalman        0.94/2.13    0.26/0.50   0.55/1.20   0.45/0.98   0.34/0.75" in proc.stdout
    assert "cubic" in table["methods"]  # printed too, though the paper's table has no spline row


def reference_kalman(series: np.ndarray, steps: int) -> np.ndarray:
    """Textbook Kalman filter on one series with full matrices (the paper's simdkalman model)."""
    f = np.array([[1.0, 1.0], [0.0, 1.0]])
    q = np.diag([0.01, 0.01])
    h = np.array([[1.0, 0.0]])
    r = np.array([[1e-3]])
    m, p = np.zeros((2, 1)), np.eye(2) * 25.0
    for y in series:
        s = h @ p @ h.T + r
        k = p @ h.T @ np.linalg.inv(s)
        m = m + k @ (np.array([[y]]) - h @ m)
        p = (np.eye(2) - k @ h) @ p
        m, p = f @ m, f @ p @ f.T + q
    out = []
    for _ in range(steps):
        out.append(float((h @ m)[0, 0]))
        m = f @ m
    return np.array(out)


def test_baselines_match_per_series_references() -> None:
    rng = np.random.default_rng(7)
    obs = np.cumsum(rng.normal(scale=0.4, size=(40, 8, 2)), axis=1) + rng.normal(scale=5, size=(40, 1, 2))
    t, tp = np.arange(8.0), np.arange(8.0, 20.0)
    ref_stop = np.empty((40, 12, 2))
    ref_lin, ref_cub, ref_kal = ref_stop.copy(), ref_stop.copy(), ref_stop.copy()
    for i in range(40):
        for j in range(2):
            v = obs[i, :, j]
            ref_stop[i, :, j] = interp1d(t, v, bounds_error=False, kind="linear", fill_value=(v[0], v[-1]))(tp)
            ref_lin[i, :, j] = interp1d(t, v, fill_value="extrapolate")(tp)
            ref_cub[i, :, j] = CubicSpline(t, v, bc_type="natural")(tp)
            ref_kal[i, :, j] = reference_kalman(v, 12)
    assert np.array_equal(stop(obs), ref_stop)
    assert np.allclose(linear(obs), ref_lin, atol=1e-12)
    assert np.allclose(cubic(obs), ref_cub, atol=1e-12)
    assert np.allclose(kalman(obs), ref_kal, atol=1e-9)


def test_metrics_pool_over_targets_and_take_best_of_k() -> None:
    gt = np.zeros((3, 12, 2))
    pred = gt.copy()
    pred[0, :, 0] = 3.0              # target 0 is 3 m off throughout; targets 1, 2 are exact
    m = ade_fde(pred, gt)
    assert (m.ade, m.fde, m.count) == (1.0, 1.0, 3)
    samples = np.stack([pred, pred + 1.0, gt], axis=1)     # (3, K=3, 12, 2)
    assert best_of_k(samples, gt).ade == 0.0
    # ADE and FDE are minimised separately (sample 0 wins ADE, sample 1 wins FDE)
    a = np.zeros((1, 2, 12, 2))
    a[0, 0, :, 0] = 1.0
    a[0, 0, -1, 0] = 5.0
    a[0, 1, :, 0] = 4.0
    a[0, 1, -1, 0] = 0.0
    m = best_of_k(a, np.zeros((1, 12, 2)))
    assert m.ade == pytest.approx((11 + 5) / 12) and m.fde == 0.0
    valid = np.array([[True, False]])
    assert best_of_k(a, np.zeros((1, 12, 2)), valid).fde == 5.0
    with pytest.raises(MetricError):
        ade_fde(pred[:, :5], gt)
    with pytest.raises(MetricError):
        best_of_k(a, np.zeros((1, 12, 2)), np.array([[False, False]]))


def test_sdd_trajnet_baselines_in_pixels(store_of, cli, tmp_path: Path) -> None:
    """TrajNet SDD test split, in pixels: the paper's loader keeps 1,357 of the 2,829 test trajectories
    (windows with >= 2 pedestrians); ``--min-peds 1`` scores all of them (the TrajNet protocol)."""
    store = store_of("sdd-trajnet")
    expected = {2: (1357, {"linear": (17.86, 36.40), "kalman": (15.68, 32.32)}), 1: (2829, {"linear": (19.74, 40.05), "kalman": (17.24, 35.28)})}
    for min_peds, (targets, figures) in expected.items():
        out = tmp_path / f"sdd{min_peds}.json"
        cli("eval", "baselines", "--store", store, "--split", "trajnet", "--methods", "linear,kalman", "--min-peds", min_peds, "--json", out)
        table = json.loads(out.read_text())
        assert table["units"] == "px" and table["targets"] == {"sdd": targets} and table["min_peds"] == min_peds
        for method, (ade, fde) in figures.items():
            got = table["methods"][method]["sdd"]
            assert (round(got["ade"], 2), round(got["fde"], 2)) == (ade, fde)


def test_gcs_baselines_per_split(store_of, cli, tmp_path: Path) -> None:
    """GCS test windows in pixels, >= 2 pedestrians (the paper's loader), under both registered splits.
    ``gcs-files`` (6:2:2 by pedestrian in annotation-file order, the authors' published script, NPSN #5 /
    LMTrajectory #20) is protocol G3 of docs/sdd-gcs-protocol.md: the paper prints Stop 76.0/138.8,
    Linear 18.9/40.7, Kalman 18.3/39.4 — Stop ADE matched, the rest 0.5-1.7 px high. ``gcs-time`` is G1."""
    store = store_of("gcs")
    expected = {
        "gcs-files": (150_230, {"stop": (76.00, 139.32), "linear": (20.41, 42.44), "kalman": (19.71, 41.00)}),
        "gcs-time": (283_036, {"stop": (63.88, 117.32), "linear": (17.75, 36.79), "kalman": (16.96, 35.23)}),
    }
    for split, (targets, figures) in expected.items():
        out = tmp_path / f"{split}.json"
        cli("eval", "baselines", "--store", store, "--split", split, "--methods", "stop,linear,kalman", "--json", out)
        table = json.loads(out.read_text())
        assert table["units"] == "px" and table["targets"] == {"gcs": targets}
        for method, (ade, fde) in figures.items():
            got = table["methods"][method]["gcs"]
            assert (round(got["ade"], 2), round(got["fde"], 2)) == (ade, fde), (split, method)


def test_gcs_files_phases_partition_the_pedestrians(store_of) -> None:
    """Every GCS pedestrian is in exactly one phase of ``gcs-files``, 60/20/20 by count, in id order."""
    import polars as pl

    from trajprep.splits import get_split, split_tracks
    from trajprep.store import TrackStore

    store = TrackStore.open(store_of("gcs"))
    split = get_split("gcs-files")
    agents = {phase: split_tracks(store, split.parts(store, "gcs", phase)[0], ["agent_id"])["agent_id"].unique().sort().to_list() for phase in split.phases}
    everyone = store.scan("gcs").select(pl.col("agent_id").unique()).collect()["agent_id"].sort().to_list()
    assert agents["train"] + agents["val"] + agents["test"] == everyone
    n = len(everyone)
    assert (len(agents["train"]), len(agents["val"])) == (int(n * 0.6), int(n * 0.8) - int(n * 0.6))
