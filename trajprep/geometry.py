"""Homography helpers (image pixels <-> world metres)."""

from __future__ import annotations

import numpy as np


def apply_homography(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map (N, 2) points through a 3x3 homography, dividing by the third coordinate.

    >>> apply_homography(np.eye(3) * 2, np.array([[1.0, 2.0]]))
    array([[1., 2.]])
    """
    points = np.asarray(points, dtype=np.float64)
    ones = np.ones((points.shape[0], 1))
    mapped = np.hstack([points, ones]) @ np.asarray(h, dtype=np.float64).T
    return mapped[:, :2] / mapped[:, 2:3]


def world_to_image(h_image_to_world: np.ndarray, points: np.ndarray) -> np.ndarray:
    return apply_homography(np.linalg.inv(h_image_to_world), points)


def image_to_world(h_image_to_world: np.ndarray, points: np.ndarray) -> np.ndarray:
    return apply_homography(h_image_to_world, points)
