"""ADE/FDE pooled over all target pedestrians (the benchmark convention, not a mean of window means).

>>> import numpy as np
>>> gt = np.zeros((2, 3, 2)); pred = gt.copy(); pred[1, :, 0] = [1.0, 2.0, 3.0]
>>> m = ade_fde(pred, gt); (m.ade, m.fde, m.count)
(1.0, 1.5, 2)
>>> samples = np.stack([pred, gt], axis=1)          # K = 2: the second sample is perfect
>>> best_of_k(samples, gt).ade
0.0
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from trajprep.errors import TrajprepError

BEST_OF = 20


class MetricError(TrajprepError):
    """Predictions and ground truth do not fit together (shapes, empty sets)."""


@dataclass(frozen=True)
class Metrics:
    ade: float    # mean over targets of the mean displacement over the future steps
    fde: float    # mean over targets of the displacement at the last future step
    count: int    # targets

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


def displacement(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean error per step: ``pred (..., T, 2)`` against ``gt`` broadcastable to it → ``(..., T)``."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape[-1] != 2 or gt.shape[-1] != 2:
        raise MetricError(f"trajectories need a last axis of 2 (got {pred.shape} and {gt.shape})")
    return np.linalg.norm(pred - gt, axis=-1)


def ade_fde(pred: np.ndarray, gt: np.ndarray) -> Metrics:
    """``pred`` and ``gt`` of shape ``(P, T, 2)``: pooled ADE and FDE."""
    if np.shape(pred) != np.shape(gt) or np.ndim(gt) != 3:
        raise MetricError(f"pred {np.shape(pred)} and gt {np.shape(gt)} must both be (P, T, 2)")
    if np.shape(gt)[0] == 0:
        raise MetricError("no target pedestrians to score")
    return pooled_metrics(*target_errors(pred, gt))


def target_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ADE, FDE) of each target, ``(P,)`` each: what :func:`ade_fde` pools (and what a phase scored in
    segments keeps, so that pooling them all at once gives the whole phase's figures exactly)."""
    err = displacement(pred, gt)
    return err.mean(axis=1), err[:, -1].copy()  # a copy: a view would keep every step's errors alive


def pooled_metrics(ade: np.ndarray, fde: np.ndarray) -> Metrics:
    """The mean of per-target ADE and FDE (:func:`target_errors`)."""
    if np.shape(ade)[0] == 0:
        raise MetricError("no target pedestrians to score")
    return Metrics(float(np.mean(ade)), float(np.mean(fde)), int(np.shape(ade)[0]))


def best_of_k(samples: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> Metrics:
    """``samples (P, K, T, 2)`` against ``gt (P, T, 2)``: per target the best ADE and the best FDE over
    its samples (each minimised on its own, as the paper does), then pooled.

    ``valid (P, K)`` marks real samples where targets have fewer than K (the rest never win).
    """
    samples = np.asarray(samples, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if samples.ndim != 4 or gt.ndim != 3 or samples.shape[0] != gt.shape[0] or samples.shape[2:] != gt.shape[1:]:
        raise MetricError(f"samples {samples.shape} must be (P, K, T, 2) for gt {gt.shape} (P, T, 2)")
    if gt.shape[0] == 0 or samples.shape[1] == 0:
        raise MetricError("no target pedestrians or no samples to score")
    err = displacement(samples, gt[:, None])              # (P, K, T)
    ade_k, fde_k = err.mean(axis=2), err[:, :, -1]
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != ade_k.shape or not valid.any(axis=1).all():
            raise MetricError(f"valid {valid.shape} must be (P, K) with at least one sample per target")
        ade_k = np.where(valid, ade_k, np.inf)
        fde_k = np.where(valid, fde_k, np.inf)
    return Metrics(float(ade_k.min(axis=1).mean()), float(fde_k.min(axis=1).mean()), int(gt.shape[0]))
