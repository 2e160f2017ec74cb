"""The tracker's parameter table ``TRACKER_PARAMS`` and the immutable ``TrackerConfig`` built
from it (names, defaults, units and ranges in one place; ``config_tables`` and the node
declare ROS parameters from the same table)."""

from __future__ import annotations

from dataclasses import dataclass

from ..params import ParamSpec, build_config

TRACKER_PARAMS: tuple[ParamSpec, ...] = (
    # filter
    ParamSpec("state_model", "position",
              "UKF state: 'position' = (x, y) as in the paper (5 sigma points); "
              "'velocity' = (x, y, vx, vy) (9 sigma points)",
              choices=("position", "velocity")),
    ParamSpec("ukf_alpha", 1.0, "Merwe sigma-point spread alpha (small state: 0.1-1)",
              lo=0.1, hi=1.0),
    ParamSpec("ukf_beta", 2.0, "Merwe beta (2 is optimal for Gaussians)", lo=0.0, hi=4.0),
    ParamSpec("ukf_kappa", 1.0, "Merwe kappa (3 - N = 1 for the 2-D state)", lo=0.0, hi=3.0),
    ParamSpec("meas_noise_px", 10.0, "1-sigma noise of a detection centre, per axis",
              unit="px", lo=0.5, hi=500.0),
    ParamSpec("meas_noise_score_gain", 0.0,
              "R scaling by score: sigma = meas_noise_px * (1 + gain * (1 - score/best))",
              lo=0.0, hi=10.0),
    ParamSpec("init_sigma_px", 20.0, "1-sigma of the initial position (from one detection)",
              unit="px", lo=0.5, hi=1000.0),
    ParamSpec("init_speed_sigma_px_s", 60.0,
              "1-sigma of the initial velocity ('velocity' model only)",
              unit="px/s", lo=0.1, hi=5000.0),
    # motion model
    ParamSpec("sigma_forward", 20.0,
              "process noise density along the diver's heading (position random walk)",
              unit="px/sqrt(s)", lo=0.0, hi=1000.0),
    ParamSpec("sigma_vertical", 16.0,
              "process noise density for the diver's up/down motion",
              unit="px/sqrt(s)", lo=0.0, hi=1000.0),
    ParamSpec("sigma_sideways", 12.0,
              "process noise density for the diver's sideways motion",
              unit="px/sqrt(s)", lo=0.01, hi=1000.0),
    ParamSpec("accel_noise_rate", 2.0,
              "'velocity' model: acceleration density = sigma_* x this rate",
              unit="1/s", lo=0.01, hi=100.0),
    ParamSpec("max_speed_px_s", 150.0, "speed at which the drift saturates (tanh)",
              unit="px/s", lo=1.0, hi=10000.0),
    ParamSpec("perp_drift_gain", 0.3,
              "share of the velocity across the heading kept in the drift (forward = 1)",
              lo=0.0, hi=1.0),
    ParamSpec("drift_noise_gain", 4.0,
              "'position' model: Q += gain x drift_dt^2 x Cov(drift input u); > 1 for the "
              "time correlation of u",
              lo=0.0, hi=100.0),
    ParamSpec("side_velocity_tau_s", 1.0,
              "'velocity' model: decay time of the velocity across the heading",
              unit="s", lo=0.01, hi=1000.0),
    ParamSpec("border_margin_px", 40.0, "width of the border zone that pulls inward",
              unit="px", lo=1.0, hi=10000.0),
    ParamSpec("border_pull_px_s", 40.0, "inward pull speed at the image border",
              unit="px/s", lo=0.0, hi=10000.0),
    ParamSpec("heading_tau_s", 0.5, "smoothing time of the detector's direction vector",
              unit="s", lo=0.01, hi=60.0),
    ParamSpec("velocity_tau_s", 0.5,
              "'position' model: smoothing time of the track velocity that drives the drift",
              unit="s", lo=0.01, hi=60.0),
    ParamSpec("integration_step_s", 0.05, "longest Euler sub-step inside f(x, dt)",
              unit="s", lo=0.001, hi=1.0),
    # association
    ParamSpec("gate_chi2", 9.21,
              "Mahalanobis gate d^2 on the 2-D innovation (9.21 = chi-square 2 dof, 99 %)",
              lo=0.1, hi=1000.0),
    ParamSpec("score_weight", 1.0, "cost weight of -2 ln(score/best score) in the selection",
              lo=0.0, hi=100.0),
    ParamSpec("signature_weight", 1.0,
              "cost weight of -2 ln(signature similarity) while tracking", lo=0.0, hi=100.0),
    ParamSpec("reacquire_signature_weight", 4.0,
              "cost weight of -2 ln(signature similarity) while lost", lo=0.0, hi=100.0),
    ParamSpec("signature_min_similarity", 0.1,
              "gated candidates less similar than this to a mature signature are rejected",
              lo=0.0, hi=1.0),
    ParamSpec("reacquire_min_similarity", 0.5,
              "a lost track re-acquires a candidate outside the gate above this similarity",
              lo=0.0, hi=1.0),
    ParamSpec("signature_alpha", 0.1, "running-signature update weight per measurement",
              lo=0.001, hi=1.0),
    ParamSpec("signature_min_updates", 5, "updates before the signature is used", lo=1,
              hi=10000),
    ParamSpec("kick_sigma_hz", 0.3, "kick-frequency tolerance in the similarity",
              unit="Hz", lo=0.01, hi=10.0),
    # lifecycle
    ParamSpec("confirm_hits", 3, "gated detections (incl. the first) that confirm a track",
              lo=1, hi=1000),
    ParamSpec("predict_timeout", 0.5,
              "without a measurement the mean is predicted this long, then held",
              unit="s", lo=0.0, hi=3600.0),
    ParamSpec("lost_timeout", 2.0, "without a measurement this long the track is 'lost'",
              unit="s", lo=0.001, hi=3600.0),
    ParamSpec("forget_timeout", 6.0, "without a measurement this long the track is dropped",
              unit="s", lo=0.001, hi=36000.0),
    ParamSpec("switch_after_s", 1.2,
              "a confirmed track without a gated measurement this long hands over to another "
              "diver's confirmed tracklet (0 = never switch)", unit="s", lo=0.0, hi=3600.0),
    ParamSpec("switch_evidence_ratio", 3.0,
              "a tracklet lasting switch_after_s with this many times the track's evidence "
              "(score EMA) takes the track over (0 = only when the track is stale)",
              lo=0.0, hi=1000.0),
    ParamSpec("tracklet_gate_px", 60.0,
              "association radius of the other divers' tracklets (plus their motion)",
              unit="px", lo=1.0, hi=10000.0),
    ParamSpec("stale_tolerance_s", 0.0,
              "a frame at most this much older than the last is ignored quietly; an older "
              "one is a stamp outlier, dropped and counted (only a sustained jump resets)",
              unit="s", lo=0.0, hi=10.0),
)


@dataclass(frozen=True)
class TrackerConfig:
    """Immutable tracker settings; fields and meaning are ``TRACKER_PARAMS``.

    Build with :meth:`from_values` (or ``build_config(TrackerConfig, TRACKER_PARAMS, d)``),
    which validates types and ranges and runs :meth:`check`.
    """

    state_model: str
    ukf_alpha: float
    ukf_beta: float
    ukf_kappa: float
    meas_noise_px: float
    meas_noise_score_gain: float
    init_sigma_px: float
    init_speed_sigma_px_s: float
    sigma_forward: float
    sigma_vertical: float
    sigma_sideways: float
    accel_noise_rate: float
    max_speed_px_s: float
    perp_drift_gain: float
    drift_noise_gain: float
    side_velocity_tau_s: float
    border_margin_px: float
    border_pull_px_s: float
    heading_tau_s: float
    velocity_tau_s: float
    integration_step_s: float
    gate_chi2: float
    score_weight: float
    signature_weight: float
    reacquire_signature_weight: float
    signature_min_similarity: float
    reacquire_min_similarity: float
    signature_alpha: float
    signature_min_updates: int
    kick_sigma_hz: float
    confirm_hits: int
    predict_timeout: float
    lost_timeout: float
    forget_timeout: float
    switch_after_s: float
    switch_evidence_ratio: float
    tracklet_gate_px: float
    stale_tolerance_s: float

    def check(self) -> None:
        """Cross-field rules; raise ValueError with the reason."""
        if not self.predict_timeout < self.lost_timeout < self.forget_timeout:
            raise ValueError(
                "need predict_timeout < lost_timeout < forget_timeout, got "
                f"{self.predict_timeout:g} / {self.lost_timeout:g} / {self.forget_timeout:g} s")
        if not self.sigma_forward >= self.sigma_vertical >= self.sigma_sideways:
            raise ValueError(
                "the motion model needs sigma_forward >= sigma_vertical >= sigma_sideways, "
                f"got {self.sigma_forward:g} / {self.sigma_vertical:g} / "
                f"{self.sigma_sideways:g} px/sqrt(s)")
        if self.reacquire_min_similarity < self.signature_min_similarity:
            raise ValueError(
                "reacquire_min_similarity must be >= signature_min_similarity, got "
                f"{self.reacquire_min_similarity:g} < {self.signature_min_similarity:g}")
        if self.integration_step_s > self.lost_timeout:
            raise ValueError("integration_step_s must not exceed lost_timeout")

    @property
    def dim_x(self) -> int:
        return 2 if self.state_model == "position" else 4

    @classmethod
    def from_values(cls, values: dict | None = None) -> TrackerConfig:
        return build_config(cls, TRACKER_PARAMS, values)

