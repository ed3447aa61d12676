"""Zero-shot baselines of LMTraj's table (``zero-shot/algorithmic_model_benchmark.py``), vectorised.

Every function maps observed trajectories ``obs (P, T_obs, 2)`` to predictions ``(P, pred_len, 2)``
(float64), treating x and y as independent series on the time axis ``t = 0..T_obs-1``:

- ``stop``: the last observed point (the paper's ``interp1d`` filled with the last value);
- ``linear``: constant velocity from the last two observed points (``interp1d(..., 'extrapolate')``
  extends the last segment);
- ``kalman``: constant-velocity Kalman filter per axis (``simdkalman`` with its defaults: state 0,
  covariance 25·I), updated on the observations, then open-loop predictions;
- ``cubic``: natural cubic spline through the observations, extrapolated with its last piece.

>>> import numpy as np
>>> obs = np.stack([np.arange(8.0), np.zeros(8)], axis=-1)[None]   # 1 m per step along x
>>> linear(obs)[0, :3, 0].tolist()
[8.0, 9.0, 10.0]
>>> stop(obs)[0, -1].tolist()
[7.0, 0.0]
>>> bool(abs(kalman(obs)[0, 0, 0] - 8.0) < 0.05)
True
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

PRED_LEN = 12

# The paper's filter: F = [[1, 1], [0, 1]], Q = diag(0.01, 0.01), H = [1, 0], R = 1e-3; simdkalman
# starts from state 0 with covariance trace(H) * 5**2 * I = 25 * I.
KALMAN_Q = 0.01
KALMAN_R = 1e-3
KALMAN_P0 = 25.0


def _check(obs: np.ndarray, minimum: int) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[-1] != 2 or obs.shape[1] < minimum:
        raise ValueError(f"obs must be (P, T_obs >= {minimum}, 2), got {obs.shape}")
    return obs


def stop(obs: np.ndarray, pred_len: int = PRED_LEN) -> np.ndarray:
    """Repeat the last observed point."""
    obs = _check(obs, 1)
    return np.repeat(obs[:, -1:, :], pred_len, axis=1)


def linear(obs: np.ndarray, pred_len: int = PRED_LEN) -> np.ndarray:
    """Constant velocity from the last two observed points."""
    obs = _check(obs, 2)
    velocity = obs[:, -1] - obs[:, -2]
    steps = np.arange(1, pred_len + 1, dtype=np.float64)
    return obs[:, -1:, :] + steps[None, :, None] * velocity[:, None, :]


def kalman(
    obs: np.ndarray,
    pred_len: int = PRED_LEN,
    *,
    process_noise: float = KALMAN_Q,
    observation_noise: float = KALMAN_R,
    initial_covariance: float = KALMAN_P0,
) -> np.ndarray:
    """Constant-velocity Kalman filter per axis: update on each observation, then predict open loop.

    All ``2P`` series share the model, the initial covariance and a complete observation sequence,
    so the covariance recursion — and hence the gain at each step — is the same for every series: it
    runs once on 2×2 matrices while the means update for all series at once.
    """
    obs = _check(obs, 1)
    n, t_obs, _ = obs.shape
    series = obs.transpose(0, 2, 1).reshape(n * 2, t_obs)      # (2P, T_obs): x and y of every target
    transition = np.array([[1.0, 1.0], [0.0, 1.0]])
    q = np.diag([process_noise, process_noise])
    mean = np.zeros((n * 2, 2))                                 # (position, velocity) per series
    cov = np.eye(2) * initial_covariance
    for t in range(t_obs):
        innovation_var = cov[0, 0] + observation_noise          # H P H^T + R
        gain = cov[:, 0] / innovation_var                       # P H^T / S, shape (2,)
        mean = mean + (series[:, t] - mean[:, 0])[:, None] * gain[None, :]
        cov = cov - np.outer(gain, gain) * innovation_var       # P - K S K^T
        mean = mean @ transition.T
        cov = transition @ cov @ transition.T + q
    out = np.empty((n * 2, pred_len))
    for j in range(pred_len):
        out[:, j] = mean[:, 0]
        mean = mean @ transition.T
    return out.reshape(n, 2, pred_len).transpose(0, 2, 1)


def cubic(obs: np.ndarray, pred_len: int = PRED_LEN) -> np.ndarray:
    """Natural cubic spline through the observations, evaluated past them (scipy's extrapolation)."""
    from scipy.interpolate import CubicSpline

    obs = _check(obs, 3)
    t_obs = obs.shape[1]
    spline = CubicSpline(np.arange(t_obs, dtype=np.float64), obs, axis=1, bc_type="natural")
    return spline(np.arange(t_obs, t_obs + pred_len, dtype=np.float64))


BASELINES: dict[str, Callable[..., np.ndarray]] = {"stop": stop, "linear": linear, "kalman": kalman, "cubic": cubic}
BASELINE_TITLES: dict[str, str] = {"stop": "Stop", "linear": "Linear", "kalman": "Kalman", "cubic": "Cubic spline"}
