"""The UKF around the motion model (filterpy's ``UnscentedKalmanFilter`` with
``MerweScaledSigmaPoints``): build one at a detection, predict, update, check.

The measurement is the candidate centre, h(x) = (x, y); every step leaves P symmetric.
A numerical failure raises :class:`FilterFailure` or ``numpy.linalg.LinAlgError`` (the
caller resets the track).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from .config import TrackerConfig
from .estimate import Candidate
from .motion import DiverMotionModel

FILTER_ERRORS = (np.linalg.LinAlgError, ValueError)


class FilterFailure(RuntimeError):
    """The UKF produced a non-finite or non positive-definite covariance."""


def sigma_points(cfg: TrackerConfig) -> MerweScaledSigmaPoints:
    """Merwe sigma points (2 ``dim_x`` + 1) with the config's alpha, beta, kappa."""
    return MerweScaledSigmaPoints(cfg.dim_x, alpha=cfg.ukf_alpha, beta=cfg.ukf_beta,
                                  kappa=cfg.ukf_kappa)


def set_points(ukf: UnscentedKalmanFilter, cfg: TrackerConfig) -> None:
    """Swap a running filter's sigma points (and weights) for the config's."""
    ukf.points_fn = sigma_points(cfg)
    ukf.Wm = ukf.points_fn.Wm
    ukf.Wc = ukf.points_fn.Wc


def new_ukf(cfg: TrackerConfig, model: DiverMotionModel, c: Candidate) -> UnscentedKalmanFilter:
    """A filter at candidate ``c``'s centre (px), 1-sigma ``init_sigma_px`` per axis (and
    ``init_speed_sigma_px_s`` on the velocity of the 'velocity' model)."""
    n = cfg.dim_x
    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=2, dt=0.1, hx=lambda s: s[:2],
                                fx=model.fx, points=sigma_points(cfg))
    x0 = np.zeros(n)
    x0[:2] = (c.x, c.y)
    P0 = np.eye(n) * cfg.init_sigma_px ** 2
    if n == 4:
        P0[2:, 2:] = np.eye(2) * cfg.init_speed_sigma_px_s ** 2
    ukf.x = x0
    ukf.P = P0
    ukf.R = np.eye(2) * cfg.meas_noise_px ** 2
    ukf.Q = np.eye(n) * 1e-9
    return ukf


def predict(ukf: UnscentedKalmanFilter, model: DiverMotionModel, dt: float, drift_dt: float,
            heading: np.ndarray, u: np.ndarray, u_cov: np.ndarray) -> None:
    """Predict ``dt`` s ahead (Q over ``dt``), drifting the mean for ``drift_dt`` s with
    the smoothed heading and track velocity ``u`` (px/s); for the 'position' model Q also
    carries the drift input's covariance ``u_cov`` ((px/s)^2) over ``drift_dt``."""
    cfg = model.cfg
    ukf.Q = model.Q(dt, heading, cfg.dim_x)
    if cfg.dim_x == 2 and drift_dt > 0.0:  # the drift input u is itself uncertain
        J = model.drift_jacobian(heading)
        ukf.Q = ukf.Q + drift_dt ** 2 * (J @ u_cov @ J.T) * cfg.drift_noise_gain
    ukf.predict(dt=dt, drift_dt=drift_dt, heading=heading.copy(), u=u.copy())
    ukf.P = 0.5 * (ukf.P + ukf.P.T)


def update(ukf: UnscentedKalmanFilter, c: Candidate, R: np.ndarray) -> float:
    """Correct with candidate ``c``'s centre under noise ``R`` (px^2); returns the NIS.
    A predict has run at this stamp (the tracker never updates twice at one stamp), so
    the sigma points are the predicted ones."""
    ukf.update(np.array([c.x, c.y], dtype=float), R=R)
    ukf.P = 0.5 * (ukf.P + ukf.P.T)
    return float(ukf.y @ ukf.SI @ ukf.y)


def check(ukf: UnscentedKalmanFilter) -> None:
    """Raise :class:`FilterFailure` (non-finite) or ``LinAlgError`` (P not positive
    definite)."""
    x, P = ukf.x, ukf.P
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
        raise FilterFailure("non-finite state or covariance")
    np.linalg.cholesky(P)  # raises LinAlgError if not positive definite


def meas_cov(cfg: TrackerConfig, score: float, best_score: float) -> np.ndarray:
    """R (px^2) of a detection scoring ``score`` when the frame's best scores
    ``best_score``: ``meas_noise_px`` per axis, widened by ``meas_noise_score_gain``."""
    sigma = cfg.meas_noise_px
    if cfg.meas_noise_score_gain > 0.0 and best_score > 0.0:
        rel = min(1.0, max(0.0, float(score) / best_score))
        sigma *= 1.0 + cfg.meas_noise_score_gain * (1.0 - rel)
    return np.eye(2) * sigma ** 2


def confidence(cov: np.ndarray, meas_noise_px: float) -> float:
    """``min(1, meas_noise_px / sigma_max)``, sigma_max the 1-sigma length (px) of the
    long axis of the 2x2 position covariance ``cov``; 0 if it cannot be computed."""
    try:
        smax = math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 1e-12))
        return min(1.0, meas_noise_px / smax)
    except np.linalg.LinAlgError:
        return 0.0
