"""UKF tracker of the diver's image position (paper Sec. III-C), ROS-free.

The detector hands over, once per frame, a ranked list of :class:`Candidate` (best first);
:class:`DiverTracker` turns that into a :class:`TrackEstimate`:

* an ``UnscentedKalmanFilter`` (filterpy) with ``MerweScaledSigmaPoints`` on the paper's
  2-D state (x, y): 2N+1 = 5 sigma points. The measurement is the candidate centre, so
  h(x) = (x, y) is linear and the gate uses S = H P H^T + R exactly;
* the hand-made nonlinear motion model :class:`DiverMotionModel` (forward drift along the
  diver's heading with a tanh-saturated speed, a pull toward the image interior near the
  borders, process noise anisotropic in the heading frame: forward > vertical > sideways);
* the initial estimate is the centre of the highest-score candidate (the detector ranks by
  low-frequency response), confirmed after ``confirm_hits`` gated detections;
* chi-square gating (2 dof) of every candidate against the predicted measurement; among
  the gated ones the lowest cost ``d^2 + score term + signature term`` wins;
* lifecycle "searching" -> "tracking" -> "lost" -> "searching" driven by the time since
  the last gated measurement (``predict_timeout`` < ``lost_timeout`` < ``forget_timeout``);
  re-acquisition in "lost" prefers candidates whose kick spectrum matches the running
  signature of the lost diver (kick frequency and Bhattacharyya coefficient);
* tracklets of the candidates a confirmed track leaves (other divers, clutter): when the
  track has had no measurement (or only ones under half its running score) for
  ``switch_after_s``, or another tracklet's kick has
  been ``switch_evidence_ratio`` x stronger for that long, the track hands over to the
  best confirmed tracklet (new filter and signature). A diver who stops kicking, swims
  off or is hidden no longer leaves the track waiting for it while another is in view.

Time comes only from the stamps passed in, checked by the shared rule of
:class:`diver_follow.stamps.StampGuard`: dt = 0 updates without predicting; a lone frame
stamped in the past (beyond ``stale_tolerance_s``) or more than 2 x ``forget_timeout`` in
the future is dropped and counted (``stamp_outliers``); only ``stamps.JUMP_CONFIRM``
consecutive such frames consistent with each other (a bag loop) reset the track
(``stamp_jumps``); a dt longer than ``lost_timeout`` is a gap (counted; the mean is only
propagated for ``predict_timeout`` past the last measurement, the covariance grows for the
whole gap).

Measured on generated data (10 Hz frames, detections with 10 px noise per axis, so a raw
detection is 14.1 px RMS off; ``test/test_tracking.py`` re-checks each claim):

* Convergence, the paper's "5-7 UKF iterations suffice". The bare UKF (no gate, default
  initial sigma 20 px, diver at 40 px/s) started E px off; converged = error below
  2 measurement sigmas (20 px) and staying there for 10 frames; 200 runs, updates
  median / 90th percentile: E = 10 px: 0 / 2, 30: 1 / 2, 60: 1 / 3, 100: 2 / 5,
  150: 2 / 7. So 5-7 is an upper bound here (90 % within 7 up to 15 sigma off); 1-3 is
  typical, because R and Q are of the same size and the first gains are large. The full
  tracker (gate, ``confirm_hits`` = 3) does not pull a far start in: the gate rejects the
  next detection and the tentative track restarts on it (3 frames, 90 % <= 3).
* Consistency. 30 Monte Carlo runs x 80 frames (after 20) whose truth follows the
  model's assumptions (40 px/s drift along a random known heading plus the heading-frame
  random walk C dt, no image borders): mean NIS of all measurements 1.98 (99 % band for
  N = 2400: 1.90-2.11; four seed sets: 1.91-2.06), mean NEES 2.01; expected 2. Without
  ``drift_noise_gain`` NIS is 2.15 (the drift input u is itself estimated). Where the
  truth runs into the image border without being pulled back (the pull models the robot
  re-centring the diver) NIS rises to 2.08-2.15.
* State model, 6 manoeuvres (straight, 30 deg/s circle, zigzag, kick surge,
  toward/away wander, random manoeuvre) x 20 runs, position RMSE: 'position' 8.76 px
  (30 % of detections dropped: 9.88), 'velocity' 8.82 (10.23); the 4-D state wins only on
  straight/surging motion (8.0 vs 8.6), loses in turns and toward/away (9.3-9.8 vs
  8.6-8.9), and its NIS on the truth above is 2.61. Not better, so 'position' (the
  paper's) is the default and 'velocity' stays only as a measured alternative.
* Process noise: sigma 20/16/12 px/sqrt(s) (forward/vertical/sideways) gave RMSE 9.17 px
  against 9.24 for an isotropic 18 and 9.63 for 30/15/8: the paper's ordering costs
  nothing, but on this data it buys little.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from .params import ParamSpec, build_config
from .stamps import StampGuard

STATES = ("searching", "tracking", "lost")
MAX_WARNINGS = 100
MAX_TRACKLETS = 8
MAX_COORD_PX = float(1 << 20)   # no image is wider (wire.MAX_IMAGE_SIDE)

# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------

TRACKER_PARAMS: tuple[ParamSpec, ...] = (
    # filter
    ParamSpec("state_model", "position",
              "UKF state: 'position' = (x, y) as in the paper (5 sigma points); "
              "'velocity' = (x, y, vx, vy) (9 sigma points; measured not better)",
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
              "time correlation of u (4 gives NIS ~ 2 on generated data)",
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


# --------------------------------------------------------------------------------------
# Data in and out
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Candidate:
    """One detector response: image centre (px), score (higher is better), the winning
    direction index and its unit image-motion vector ((0, 0) = toward/away from the
    camera), kick frequency (Hz, NaN unknown) and optionally its amplitude spectrum."""

    x: float
    y: float
    score: float
    direction: int = -1
    velocity: tuple[float, float] = (0.0, 0.0)
    kick_hz: float = math.nan
    spectrum: np.ndarray | None = None
    freqs: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class TrackEstimate:
    """The tracker's answer at ``stamp``.

    ``x``, ``y`` (px) and ``cov`` (2x2, px^2) are NaN while ``state`` is "searching" (a
    tentative track is not published). ``confidence`` in [0, 1] is
    ``min(1, meas_noise_px / sigma_max)`` with ``sigma_max`` the 1-sigma length of the
    long axis of the position covariance: 1 means the track is at least as precise as a
    single detection, it decays as the covariance grows while coasting, 0 = no track.
    ``coasting`` is true when no gated measurement corrected the track at this stamp.
    ``velocity`` (px/s) is the track velocity (smoothed posterior motion for the
    'position' model, the state for 'velocity'). ``kick_hz`` is the running signature's
    kick frequency, ``direction`` the last accepted candidate's direction (-1 none).
    """

    stamp: float
    state: str
    x: float
    y: float
    cov: np.ndarray
    confidence: float
    kick_hz: float
    direction: int
    velocity: tuple[float, float]
    coasting: bool
    time_since_update: float

    @property
    def has_track(self) -> bool:
        return self.state != "searching"


def reported_state(est: TrackEstimate, predict_timeout: float) -> str:
    """The state to publish for ``est``: "coasting" for a "tracking" estimate whose last
    measurement is more than ``predict_timeout`` s old (its mean is no longer even
    predicted, only held), else ``est.state``. Consumers count "coasting" as lost."""
    if est.state == "tracking" and est.time_since_update > predict_timeout:
        return "coasting"
    return est.state


# --------------------------------------------------------------------------------------
# Motion model
# --------------------------------------------------------------------------------------

def _rot(c: float, s: float) -> np.ndarray:
    return np.array([[c, -s], [s, c]])


def _sigmoid(z: float) -> float:
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


class DiverMotionModel:
    r"""Hand-made nonlinear transition f(x, dt) and heading-frame process noise Q(dt).

    Inputs held by the track: the smoothed heading h (image vector, |h| <= 1; the
    detector's unit direction vectors low-passed with ``heading_tau_s``, so m = |h| is
    how consistently the diver moves in the image plane, m = 0 toward/away), its unit
    e = h / m (e = (1, 0) when m = 0), and for the 'position' model the smoothed track
    velocity u (posterior displacement / time, low-passed with ``velocity_tau_s``).

    Drift ('position' model), with u_f = (u . e) e and u_p = u - u_f:

        g   = (m + gamma (1 - m)) u_f + gamma u_p           gamma = perp_drift_gain
        v_d = v_max tanh(|g| / v_max) g / |g|               v_max = max_speed_px_s

    Border pull (W, H image size; distance d to a border, negative outside):

        b(d) = v_b sigmoid(4 (M - d) / M)                    v_b = border_pull_px_s,
        b_x  = b(x) - b(W - x),  b_y = b(y) - b(H - y)       M   = border_margin_px

    Transition, Euler sub-steps tau <= integration_step_s over the drift time t_d
    (t_d = dt, except that beyond ``predict_timeout`` after the last measurement the
    mean is held: t_d = the part of dt inside that horizon):

        p <- p + tau (v_d + b(p))                               'position', x = p
        v <- v_f + exp(-m tau / tau_s) v_p                      'velocity', x = (p, v)
        p <- p + tau (v_max tanh(|v| / v_max) v / |v| + b(p))

    (v_f, v_p: v along / across e; tau_s = side_velocity_tau_s). Process noise: a
    heading-frame density C (px^2/s), rotated into image axes by the heading angle
    theta and blended with the toward/away frame (image x = diver sideways, y = up/down):

        C = m Rot(theta) diag(s_f^2, s_perp^2) Rot(theta)^T + (1 - m) diag(s_s^2, s_v^2)
        s_perp^2 = s_v^2 cos^2(theta) + s_s^2 sin^2(theta)

    (a diver heading horizontally in the image moves up/down across the heading, one
    heading vertically moves sideways), s_f >= s_v >= s_s = sigma_forward, _vertical,
    _sideways. 'position': Q = C dt. 'velocity' (white acceleration, A = r^2 C with
    r = accel_noise_rate): Q = [[A dt^3/3, A dt^2/2], [A dt^2/2, A dt]].
    Forward motion is thus the most likely, up/down next and sideways the least, both in
    the mean (gamma < 1) and in the noise.
    """

    def __init__(self, cfg: TrackerConfig) -> None:
        self.cfg = cfg
        self.image_size: tuple[float, float] | None = None

    # --- pieces ------------------------------------------------------------------------
    def border_pull(self, p: np.ndarray) -> np.ndarray:
        if self.image_size is None or self.cfg.border_pull_px_s <= 0.0:
            return np.zeros(2)
        w, h = self.image_size
        m = self.cfg.border_margin_px
        vb = self.cfg.border_pull_px_s

        def b(d: float) -> float:
            return vb * _sigmoid(4.0 * (m - d) / m)

        return np.array([b(p[0]) - b(w - p[0]), b(p[1]) - b(h - p[1])])

    @staticmethod
    def heading_frame(h: np.ndarray) -> tuple[float, np.ndarray]:
        m = float(np.hypot(h[0], h[1]))
        if m < 1e-9:
            return 0.0, np.array([1.0, 0.0])
        return min(m, 1.0), h / m

    def saturate(self, v: np.ndarray) -> np.ndarray:
        s = float(np.hypot(v[0], v[1]))
        if s < 1e-12:
            return np.zeros(2)
        vmax = self.cfg.max_speed_px_s
        return v * (vmax * math.tanh(s / vmax) / s)

    def drift(self, u: np.ndarray, h: np.ndarray) -> np.ndarray:
        m, e = self.heading_frame(h)
        gamma = self.cfg.perp_drift_gain
        uf = float(u @ e) * e
        up = u - uf
        return self.saturate((m + gamma * (1.0 - m)) * uf + gamma * up)

    def drift_jacobian(self, h: np.ndarray) -> np.ndarray:
        """d v_d / d u without the tanh slope (<= 1): maps Cov(u) into the drift."""
        m, e = self.heading_frame(h)
        gamma = self.cfg.perp_drift_gain
        ee = np.outer(e, e)
        return (m + gamma * (1.0 - m)) * ee + gamma * (np.eye(2) - ee)

    # --- f and Q -----------------------------------------------------------------------
    def fx(self, x: np.ndarray, dt: float, drift_dt: float, heading: np.ndarray,
           u: np.ndarray) -> np.ndarray:
        """filterpy transition; ``dt`` is unused (the drift time ``drift_dt`` counts)."""
        x = np.array(x, dtype=float)
        if drift_dt <= 0.0:
            return x
        n = max(1, math.ceil(drift_dt / self.cfg.integration_step_s - 1e-9))
        tau = drift_dt / n
        if x.shape[0] == 2:
            vd = self.drift(u, heading)
            p = x
            for _ in range(n):
                p = p + tau * (vd + self.border_pull(p))
            return p
        m, e = self.heading_frame(heading)
        p, v = x[:2], x[2:]
        decay = math.exp(-m * tau / self.cfg.side_velocity_tau_s)
        for _ in range(n):
            vf = float(v @ e) * e
            v = vf + decay * (v - vf)
            p = p + tau * (self.saturate(v) + self.border_pull(p))
        return np.concatenate([p, v])

    def noise_density(self, heading: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        m, e = self.heading_frame(heading)
        c, s = float(e[0]), float(e[1])
        sf2, sv2, ss2 = cfg.sigma_forward ** 2, cfg.sigma_vertical ** 2, cfg.sigma_sideways ** 2
        sperp2 = sv2 * c * c + ss2 * s * s
        rot = _rot(c, s)
        ch = rot @ np.diag([sf2, sperp2]) @ rot.T
        C = m * ch + (1.0 - m) * np.diag([ss2, sv2])
        return 0.5 * (C + C.T)

    def Q(self, dt: float, heading: np.ndarray, dim_x: int) -> np.ndarray:
        C = self.noise_density(heading)
        if dim_x == 2:
            return C * dt
        A = C * self.cfg.accel_noise_rate ** 2
        block = np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        return np.kron(block, A)


# --------------------------------------------------------------------------------------
# Signature of the tracked diver
# --------------------------------------------------------------------------------------

def _normalised(spectrum: np.ndarray | None) -> np.ndarray | None:
    if spectrum is None:
        return None
    a = np.abs(np.asarray(spectrum, dtype=float).ravel())
    if a.size == 0 or not np.all(np.isfinite(a)):
        return None
    total = float(a.sum())
    if total <= 0.0:
        return None
    return a / total


def bhattacharyya(p: np.ndarray, q: np.ndarray) -> float:
    """Bhattacharyya coefficient of two amplitude spectra (normalised here), in [0, 1]."""
    pn, qn = _normalised(p), _normalised(q)
    if pn is None or qn is None or pn.shape != qn.shape:
        return math.nan
    return float(min(1.0, np.sum(np.sqrt(pn * qn))))


class Signature:
    """Running kick signature: EMA of kick frequency and of the normalised spectrum."""

    def __init__(self) -> None:
        self.kick_hz = math.nan
        self.spectrum: np.ndarray | None = None
        self.freqs: np.ndarray | None = None
        self.updates = 0

    def _on_grid(self, c: Candidate) -> np.ndarray | None:
        spec = _normalised(c.spectrum)
        if spec is None:
            return None
        if self.spectrum is None:
            return spec
        if c.freqs is not None and self.freqs is not None:
            f = np.asarray(c.freqs, dtype=float).ravel()
            if f.shape == spec.shape and np.all(np.isfinite(f)) and np.all(np.diff(f) > 0):
                if f.shape != self.freqs.shape or not np.allclose(f, self.freqs):
                    spec = _normalised(np.interp(self.freqs, f, spec, left=0.0, right=0.0))
                return spec
        return spec if spec.shape == self.spectrum.shape else None

    def update(self, c: Candidate, alpha: float) -> None:
        a = 1.0 if self.updates == 0 else alpha
        if math.isfinite(c.kick_hz) and c.kick_hz > 0.0:
            self.kick_hz = (c.kick_hz if not math.isfinite(self.kick_hz)
                            else self.kick_hz + a * (c.kick_hz - self.kick_hz))
        spec = self._on_grid(c)
        if spec is not None:
            if self.spectrum is None:
                self.spectrum = spec
                if c.freqs is not None and np.shape(c.freqs) == spec.shape:
                    self.freqs = np.asarray(c.freqs, dtype=float).ravel().copy()
            else:
                self.spectrum = (1.0 - a) * self.spectrum + a * spec
        self.updates += 1

    def similarity(self, c: Candidate, kick_sigma_hz: float) -> float:
        """BC(spectra) x exp(-(dkick / kick_sigma)^2 / 2) in [0, 1]; NaN if unknown."""
        parts = []
        if math.isfinite(self.kick_hz) and math.isfinite(c.kick_hz) and c.kick_hz > 0.0:
            parts.append(math.exp(-0.5 * ((c.kick_hz - self.kick_hz) / kick_sigma_hz) ** 2))
        if self.spectrum is not None:
            spec = self._on_grid(c)
            if spec is not None:
                parts.append(float(min(1.0, np.sum(np.sqrt(spec * self.spectrum)))))
        return math.prod(parts) if parts else math.nan


# --------------------------------------------------------------------------------------
# Tracker
# --------------------------------------------------------------------------------------

class FilterFailure(RuntimeError):
    """The UKF produced a non-finite or non positive-definite covariance."""


@dataclass
class _Track:
    ukf: UnscentedKalmanFilter
    t_update: float
    heading: np.ndarray
    t_heading: float
    u: np.ndarray = field(default_factory=lambda: np.zeros(2))
    u_cov: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    w_cov: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    last_post: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    hits: int = 1
    confirmed: bool = False
    lost: bool = False
    direction: int = -1
    signature: Signature = field(default_factory=Signature)
    evidence: float = 0.0   # EMA (time constant switch_after_s) of the measured scores
    t_evidence: float = math.nan
    last_score: float = 0.0
    t_good: float = math.nan  # last measurement scoring at least half the evidence


@dataclass
class _Tracklet:
    """A lightweight track of a candidate the main track does not use (another diver or
    clutter): nearest-neighbour association, smoothed velocity, detection history."""

    x: float
    y: float
    t_first: float
    t_last: float
    last: Candidate
    vx: float = 0.0
    vy: float = 0.0
    hits: int = 1
    evidence: float = 0.0   # EMA (time constant switch_after_s) of the score, 0 when unseen


_STAT_KEYS = ("frames", "updates", "gated_out", "signature_rejected", "invalid_candidates",
              "empty_frames", "acquisitions", "reacquisitions", "lost_events", "forgotten",
              "tentative_dropped", "resets", "gaps", "dt_zero", "stale_frames", "switches",
              "stamp_outliers", "stamp_jumps", "filter_failures")


class DiverTracker:
    """Track one diver's image position from ranked detector candidates.

    ``step(stamp, candidates)`` once per detector frame (predict to ``stamp``, gate,
    update, lifecycle), ``predict_to(stamp)`` for a timer between frames (a look-ahead on
    a copy: the filter itself stays at the last frame's time, so a later frame with an
    older stamp than the timer's does not look like a jump back). ``warnings`` collects
    messages for the caller to log and clear (``drain_warnings()``); ``last_nis`` is the
    normalised innovation squared of the last update (NaN if none). ``stats`` counts:
    frames, updates (gated measurements used), gated_out (candidates outside the gate),
    signature_rejected (inside the gate but unlike a mature signature),
    invalid_candidates (non-finite, or a centre more than an image size outside the
    image), empty_frames, acquisitions (tracks confirmed),
    reacquisitions (lost -> tracking), lost_events, forgotten, tentative_dropped, resets
    (with ``last_reset_reason``), gaps (dt > lost_timeout), dt_zero, stale_frames,
    switches (hand-overs to another diver's tracklet), stamp_outliers (lone frames with
    an outlier stamp, dropped), stamp_jumps (sustained jumps, each a reset),
    filter_failures (numerical failures of the UKF, each a reset).

    Lifecycle, with t = time since the last gated measurement:
    "searching" (no track, or a tentative one with fewer than ``confirm_hits`` hits; a
    tentative track is restarted on the best candidate when nothing passes its gate and
    dropped after ``predict_timeout`` without candidates) -> "tracking" (t <=
    ``lost_timeout``; coasting when not measured at this stamp; the mean is predicted for
    ``predict_timeout`` and then held) -> "lost" (t > ``lost_timeout``; a gated candidate
    or one outside the gate that matches the signature with similarity >=
    ``reacquire_min_similarity`` brings it back to "tracking") -> "searching" (t >
    ``forget_timeout``, track and signature dropped). A confirmed track is handed over
    to another diver's confirmed tracklet when t >= ``switch_after_s`` or when that
    tracklet's kick has been far stronger for that long (``stats["switches"]``).
    """

    def __init__(self, cfg: TrackerConfig | None = None,
                 image_size: tuple[float, float] | None = None) -> None:
        self.cfg = cfg if cfg is not None else TrackerConfig.from_values()
        self.model = DiverMotionModel(self.cfg)
        self.stats: dict[str, int] = {k: 0 for k in _STAT_KEYS}
        self.warnings: list[str] = []
        self.last_reset_reason = ""
        self.last_nis = math.nan
        self._track: _Track | None = None
        self._t: float | None = None
        self._stamps = StampGuard(2.0 * self.cfg.forget_timeout, self.cfg.stale_tolerance_s)
        self._measured = False  # whether the last frame was corrected by a measurement
        self._others: list[_Tracklet] = []   # tracklets of the candidates the track leaves
        self._claimed: set[int] = set()      # ids of this frame's candidates in the gate
        self._set_image_size(image_size)

    # --- public API --------------------------------------------------------------------
    @property
    def state(self) -> str:
        tr = self._track
        if tr is None or not tr.confirmed:
            return "searching"
        return "lost" if tr.lost else "tracking"

    @property
    def time(self) -> float | None:
        """Stamp the filter is at (the last frame's), None before the first frame."""
        return self._t

    def set_config(self, cfg: TrackerConfig) -> None:
        """Swap the settings; a change of ``state_model`` restarts the track."""
        cfg.check()
        old = self.cfg
        self.cfg = cfg
        self.model.cfg = cfg
        if cfg.state_model != old.state_model and self._track is not None:
            self.reset(f"state_model changed {old.state_model} -> {cfg.state_model}")
        elif self._track is not None:
            self._track.ukf.points_fn = self._points()
            self._track.ukf.Wm = self._track.ukf.points_fn.Wm
            self._track.ukf.Wc = self._track.ukf.points_fn.Wc

    def reset(self, reason: str) -> None:
        """Drop the track and its signature; ``reason`` goes to ``warnings``."""
        self._track = None
        self._others = []
        self.stats["resets"] += 1
        self.last_reset_reason = reason
        self._warn(f"tracker reset: {reason}")

    def _guard_stamp(self, stamp: float) -> str:
        """The shared stamp rule (``stamps.StampGuard``) with this config's tolerances."""
        g = self._stamps
        g.max_forward = 2.0 * self.cfg.forget_timeout
        g.back_tolerance = self.cfg.stale_tolerance_s
        if self._t is None:
            g.reset()
        return g.check(stamp)

    def drain_warnings(self) -> list[str]:
        """Return the pending warnings and clear them (the node logs them)."""
        out, self.warnings = self.warnings, []
        return out

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        del self.warnings[:-MAX_WARNINGS]  # bounded if nobody drains them

    def step(self, stamp: float, candidates, image_size=None) -> TrackEstimate:
        """One detector frame: predict to ``stamp``, gate and update, run the lifecycle."""
        self.stats["frames"] += 1
        self._set_image_size(image_size)
        stamp = float(stamp)
        if not math.isfinite(stamp):
            self._warn(f"frame with a non-finite stamp {stamp!r} ignored")
            return self._estimate(self._t if self._t is not None else math.nan,
                                  self._measured)
        cands = self._valid(candidates)
        if not cands:
            self.stats["empty_frames"] += 1

        verdict = self._guard_stamp(stamp)
        if verdict in ("stale", "outlier"):
            if verdict == "stale":
                self.stats["stale_frames"] += 1
            else:
                self.stats["stamp_outliers"] += 1
                self._warn(f"frame stamped {stamp:.3f} s dropped: {stamp - self._t:+.3f} s "
                           "from the stream (a lone outlier stamp)")
            return self._estimate(self._t, self._measured)
        dt = None if self._t is None else stamp - self._t
        if verdict == "jump":
            self.stats["stamp_jumps"] += 1
            self.reset(f"time jumped {'back' if dt < 0 else 'forward'} by {abs(dt):.3f} s "
                       f"for {self._stamps.confirm} frames (bag loop?)")
            dt = None
        if dt is not None and dt > self.cfg.lost_timeout:
            self.stats["gaps"] += 1

        self._claimed = set()
        tr = self._track
        if tr is not None and dt is not None:
            if dt > 0.0:
                if not self._guard(self._predict, tr, dt, stamp):
                    tr = None
            else:
                self.stats["dt_zero"] += 1
        self._t = stamp
        if tr is not None:
            tr = self._lifecycle(tr, stamp)

        measured = False
        if tr is None:
            self._start(cands, stamp)
            measured = self._track is not None
        else:
            measured = self._associate(tr, cands, stamp, refresh_sigmas=(dt == 0.0))
            if self._track is not None and self.state == "searching" and not measured:
                if cands:
                    self._start(cands, stamp)
                    measured = True
                elif stamp - tr.t_update > self.cfg.predict_timeout:
                    self._track = None
                    self.stats["tentative_dropped"] += 1
        if self._follow_others(cands, stamp):
            measured = True
        self._measured = measured
        return self._estimate(stamp, measured)

    def predict_to(self, stamp: float) -> TrackEstimate:
        """Estimate at ``stamp`` without a frame; the filter itself is not advanced."""
        stamp = float(stamp)
        tr = self._track
        if not math.isfinite(stamp):
            return self._estimate(self._t if self._t is not None else stamp,
                                  self._measured)
        if tr is None:
            return self._estimate(stamp if self._t is None else max(stamp, self._t), False)
        if stamp <= self._t:  # nothing to predict: the estimate at the filter's time
            return self._estimate(self._t, self._measured)
        look = copy.copy(tr)
        look.ukf = copy.copy(tr.ukf)  # predict() writes sigmas_f in place: give it its own
        look.ukf.sigmas_f = tr.ukf.sigmas_f.copy()
        try:
            self._predict(look, stamp - self._t, stamp)
            self._check(look)
        except (np.linalg.LinAlgError, ValueError, FilterFailure):
            look = tr
        tsu = stamp - tr.t_update
        state = self._state_at(look, tsu)
        return self._make_estimate(look, stamp, state, False, tsu)

    # --- internals: setup ----------------------------------------------------------------
    def _set_image_size(self, image_size) -> None:
        if image_size is None:
            return
        w, h = float(image_size[0]), float(image_size[1])
        if w > 0 and h > 0 and math.isfinite(w) and math.isfinite(h):
            self.model.image_size = (w, h)

    def _points(self) -> MerweScaledSigmaPoints:
        c = self.cfg
        return MerweScaledSigmaPoints(c.dim_x, alpha=c.ukf_alpha, beta=c.ukf_beta,
                                      kappa=c.ukf_kappa)

    def _new_ukf(self, c: Candidate) -> UnscentedKalmanFilter:
        cfg = self.cfg
        n = cfg.dim_x
        ukf = UnscentedKalmanFilter(dim_x=n, dim_z=2, dt=0.1, hx=lambda s: s[:2],
                                    fx=self.model.fx, points=self._points())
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

    def _valid(self, candidates) -> list[Candidate]:
        out = []
        for c in candidates or ():
            try:
                x, y = float(c.x), float(c.y)
                ok = (math.isfinite(x) and math.isfinite(y) and math.isfinite(float(c.score))
                      and self._in_image(x, y))
            except (TypeError, ValueError, AttributeError):
                ok = False
            if ok:
                out.append(c)
            else:
                self.stats["invalid_candidates"] += 1
        return out

    def _in_image(self, x: float, y: float) -> bool:
        """Inside the image, with a margin of one image size (or within +-MAX_COORD_PX
        before the size is known): a centre further out is garbage, and under a huge mean
        the filter's sigma-point spread vanishes (a singular covariance)."""
        size = self.model.image_size
        if size is None:
            return abs(x) <= MAX_COORD_PX and abs(y) <= MAX_COORD_PX
        w, h = size
        return -w <= x <= 2.0 * w and -h <= y <= 2.0 * h

    def _start(self, cands: list[Candidate], stamp: float) -> None:
        """New tentative track at the highest-score candidate (the paper's initial guess)."""
        if not cands:
            return
        best = max(cands, key=lambda c: float(c.score))
        tr = _Track(ukf=self._new_ukf(best), t_update=stamp,
                    heading=self._unit_velocity(best), t_heading=stamp,
                    direction=int(best.direction))
        tr.last_post = tr.ukf.x[:2].copy()
        tr.last_score = float(best.score)
        tr.signature.update(best, self.cfg.signature_alpha)
        tr.confirmed = self.cfg.confirm_hits <= 1
        if tr.confirmed:
            self.stats["acquisitions"] += 1
        self._track = tr

    @staticmethod
    def _unit_velocity(c: Candidate) -> np.ndarray:
        try:
            v = np.asarray(c.velocity, dtype=float).ravel()[:2]
        except (TypeError, ValueError):
            return np.zeros(2)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            return np.zeros(2)
        n = float(np.hypot(v[0], v[1]))
        return v / n if n > 1.0 else v

    # --- internals: filter -------------------------------------------------------------
    def _predict(self, tr: _Track, dt: float, stamp: float) -> None:
        t_prev = stamp - dt
        horizon = tr.t_update + self.cfg.predict_timeout
        drift_dt = max(0.0, min(stamp, horizon) - t_prev)
        ukf = tr.ukf
        ukf.Q = self.model.Q(dt, tr.heading, self.cfg.dim_x)
        if self.cfg.dim_x == 2 and drift_dt > 0.0:  # the drift input u is itself uncertain
            J = self.model.drift_jacobian(tr.heading)
            ukf.Q = ukf.Q + drift_dt ** 2 * (J @ tr.u_cov @ J.T) * self.cfg.drift_noise_gain
        ukf.predict(dt=dt, drift_dt=drift_dt, heading=tr.heading.copy(), u=tr.u.copy())
        ukf.P = 0.5 * (ukf.P + ukf.P.T)

    def _check(self, tr: _Track) -> None:
        x, P = tr.ukf.x, tr.ukf.P
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise FilterFailure("non-finite state or covariance")
        np.linalg.cholesky(P)  # raises LinAlgError if not positive definite

    def _guard(self, fn, tr: _Track, *args) -> bool:
        """Run a filter step; on a numerical failure reset the track and warn."""
        try:
            fn(tr, *args)
            self._check(tr)
            return True
        except (np.linalg.LinAlgError, ValueError, FilterFailure) as exc:
            self.stats["filter_failures"] += 1
            self.reset(f"numerical failure in the UKF ({type(exc).__name__}: {exc})")
            return False

    def _R(self, c: Candidate, best_score: float) -> np.ndarray:
        cfg = self.cfg
        sigma = cfg.meas_noise_px
        if cfg.meas_noise_score_gain > 0.0 and best_score > 0.0:
            rel = min(1.0, max(0.0, float(c.score) / best_score))
            sigma *= 1.0 + cfg.meas_noise_score_gain * (1.0 - rel)
        return np.eye(2) * sigma ** 2

    # --- internals: association ---------------------------------------------------------
    def _associate(self, tr: _Track, cands: list[Candidate], stamp: float,
                   refresh_sigmas: bool) -> bool:
        cfg = self.cfg
        if not cands:
            return False
        ukf = tr.ukf
        zp = ukf.x[:2]
        Pz = ukf.P[:2, :2]
        best_score = max(float(c.score) for c in cands)
        mature = tr.confirmed and tr.signature.updates >= cfg.signature_min_updates
        w_sig = cfg.reacquire_signature_weight if tr.lost else cfg.signature_weight
        best = None
        reacq = None
        self._claimed = set()
        for c in cands:
            R = self._R(c, best_score)
            y = np.array([c.x, c.y], dtype=float) - zp
            try:
                d2 = float(y @ np.linalg.solve(Pz + R, y))
            except np.linalg.LinAlgError:
                d2 = math.inf
            sim = tr.signature.similarity(c, cfg.kick_sigma_hz) if mature else math.nan
            if d2 <= cfg.gate_chi2 and not tr.lost:
                self._claimed.add(id(c))
            if not d2 <= cfg.gate_chi2:
                self.stats["gated_out"] += 1
                if tr.lost and math.isfinite(sim) and sim >= cfg.reacquire_min_similarity:
                    if reacq is None or (sim, c.score) > (reacq[0], reacq[1].score):
                        reacq = (sim, c)
                continue
            if math.isfinite(sim) and sim < cfg.signature_min_similarity:
                self.stats["signature_rejected"] += 1
                continue
            rel = max(float(c.score) / best_score, 1e-6) if best_score > 0 else 1.0
            cost = d2 + cfg.score_weight * -2.0 * math.log(min(rel, 1.0))
            if math.isfinite(sim):
                cost += w_sig * -2.0 * math.log(max(sim, 1e-6))
            if best is None or cost < best[0]:
                best = (cost, c, R, sim)
        if best is not None:
            _, c, R, sim = best
            was_lost = tr.lost
            if not self._guard(self._update, tr, c, R, stamp, refresh_sigmas, sim):
                return False
            if was_lost:
                self.stats["reacquisitions"] += 1
            return True
        if reacq is not None:
            self._reinit(tr, reacq[1], stamp)
            return True
        return False

    def _update(self, tr: _Track, c: Candidate, R: np.ndarray, stamp: float,
                refresh_sigmas: bool, sim: float = math.nan) -> None:
        cfg = self.cfg
        ukf = tr.ukf
        if refresh_sigmas:  # no predict at this stamp: sigma points from the posterior
            ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
        ukf.update(np.array([c.x, c.y], dtype=float), R=R)
        ukf.P = 0.5 * (ukf.P + ukf.P.T)
        self.last_nis = float(ukf.y @ ukf.SI @ ukf.y)
        self.stats["updates"] += 1
        # smoothed track velocity (drives the 'position' model's drift)
        gap = stamp - tr.t_update
        post = ukf.x[:2].copy()
        if 0.0 < gap <= cfg.predict_timeout and np.all(np.isfinite(tr.last_post)):
            a = 1.0 - math.exp(-gap / cfg.velocity_tau_s)
            r = (post - tr.last_post) / gap - tr.u
            tr.u = tr.u + a * r
            # spread of the raw velocity samples and, from it, of their EMA u
            tr.w_cov = tr.w_cov + a * (np.outer(r, r) - tr.w_cov)
            tr.u_cov = tr.w_cov * (a / (2.0 - a))
        tr.last_post = post
        # smoothed heading from the winning direction's image-motion vector
        a = 1.0 - math.exp(-max(stamp - tr.t_heading, 0.0) / cfg.heading_tau_s)
        tr.heading = tr.heading + a * (self._unit_velocity(c) - tr.heading)
        tr.t_heading = stamp
        tr.direction = int(c.direction)
        # the signature learns only from detections that clearly match it (or while it
        # is young), so a crossing diver accepted once cannot drag it over
        if not (sim < cfg.reacquire_min_similarity):
            tr.signature.update(c, cfg.signature_alpha)
        tr.t_update = stamp
        tr.last_score = float(c.score)
        tr.lost = False
        tr.hits += 1
        if not tr.confirmed and tr.hits >= cfg.confirm_hits:
            tr.confirmed = True
            self.stats["acquisitions"] += 1

    def _reinit(self, tr: _Track, c: Candidate, stamp: float) -> None:
        """Re-acquire a lost track at a signature-matched candidate outside the gate."""
        tr.ukf = self._new_ukf(c)
        tr.u = np.zeros(2)
        tr.last_post = tr.ukf.x[:2].copy()
        tr.heading = self._unit_velocity(c)
        tr.t_heading = stamp
        tr.t_update = stamp
        tr.direction = int(c.direction)
        tr.last_score = float(c.score)
        tr.signature.update(c, self.cfg.signature_alpha)
        tr.lost = False
        self.last_nis = math.nan
        self.stats["reacquisitions"] += 1

    # --- internals: other divers ----------------------------------------------------------
    def _follow_others(self, cands: list[Candidate], stamp: float) -> bool:
        """Keep tracklets of the candidates a confirmed track leaves (outside its gate), and
        hand the track over to one of them (another diver, or the same diver found again
        far from where the track waited) when

        * the track has had no measurement for ``switch_after_s`` (its diver stopped
          kicking, swam off or is hidden) -- a measurement scoring under half the
          track's evidence counts as none (a fading remnant of a detection), or
        * the tracklet's evidence (score EMA, absent frames count 0) exceeds
          ``switch_evidence_ratio`` x the track's (EMA of its measured scores) and it has
          lasted ``switch_after_s`` (a far stronger, lasting kick: the track holds a
          fading diver or clutter),

        and the tracklet was detected in at least ``confirm_hits`` frames, one of them now.
        Returns True when the track switched (it was measured at this stamp)."""
        cfg = self.cfg
        tr = self._track
        if tr is None or not tr.confirmed or cfg.switch_after_s <= 0.0:
            self._others = []
            return False
        measured = tr.t_update == stamp
        if measured:  # the track's own evidence: its scores when measured (absence is
            # judged by switch_after_s, not by this comparison)
            if not math.isfinite(tr.t_good) or tr.last_score >= 0.5 * tr.evidence:
                tr.t_good = stamp
            tr.evidence = self._evidence(tr.evidence, tr.t_evidence, stamp, tr.last_score)
            tr.t_evidence = stamp
        free = [c for c in cands if id(c) not in self._claimed
                and not (measured and self._near_track(tr, c))]
        self._others = [o for o in self._others if stamp - o.t_last <= cfg.predict_timeout]
        used: set[int] = set()
        for c in sorted(free, key=lambda c: -float(c.score)):
            best, best_d = None, math.inf
            for o in self._others:
                if id(o) in used:
                    continue
                dt = stamp - o.t_last
                px, py = o.x + o.vx * dt, o.y + o.vy * dt
                d = math.hypot(float(c.x) - px, float(c.y) - py)
                if d <= cfg.tracklet_gate_px + 0.5 * cfg.max_speed_px_s * dt and d < best_d:
                    best, best_d = o, d
            if best is None:
                o = _Tracklet(float(c.x), float(c.y), stamp, stamp, c)
                o.evidence = self._evidence(0.0, stamp - cfg.integration_step_s, stamp,
                                            float(c.score))
                self._others.append(o)
                used.add(id(o))
                continue
            dt = stamp - best.t_last
            if dt > 0.0:
                a = 1.0 - math.exp(-dt / cfg.velocity_tau_s)
                best.vx += a * ((float(c.x) - best.x) / dt - best.vx)
                best.vy += a * ((float(c.y) - best.y) / dt - best.vy)
                sp = math.hypot(best.vx, best.vy)
                if sp > cfg.max_speed_px_s:
                    best.vx, best.vy = (v * cfg.max_speed_px_s / sp for v in (best.vx, best.vy))
            best.evidence = self._evidence(best.evidence, best.t_last, stamp, float(c.score))
            best.x, best.y, best.t_last, best.last = float(c.x), float(c.y), stamp, c
            best.hits += 1
            used.add(id(best))
        for o in self._others:
            if id(o) not in used:
                o.evidence = self._evidence(o.evidence, o.t_last, stamp, 0.0)
        self._others.sort(key=lambda o: -o.evidence)
        del self._others[MAX_TRACKLETS:]
        # ready: detected now, in confirm_hits frames, and not fading (a remnant of a
        # detection that has moved on keeps a high EMA while its current score is low)
        ready = [o for o in self._others if o.t_last == stamp and o.hits >= cfg.confirm_hits
                 and float(o.last.score) >= 0.5 * o.evidence]
        if not ready:
            return False
        o = ready[0]  # the most evidence
        stale = stamp - min(tr.t_update, tr.t_good) >= cfg.switch_after_s
        stronger = (cfg.switch_evidence_ratio > 0.0
                    and stamp - o.t_first >= cfg.switch_after_s
                    and o.evidence > cfg.switch_evidence_ratio * tr.evidence)
        if not (stale or stronger):
            return False
        self._switch(tr, o, stamp)
        return True

    def _evidence(self, ev: float, t_prev: float, stamp: float, score: float) -> float:
        """EMA of the detection score over time (time constant switch_after_s); frames
        without a detection add 0."""
        if not math.isfinite(t_prev):
            return score
        a = 1.0 - math.exp(-max(stamp - t_prev, 0.0) / max(self.cfg.switch_after_s, 1e-3))
        return ev + a * (score - ev)

    def _near_track(self, tr: _Track, c: Candidate) -> bool:
        """Inside the track's gate right after its update (the diver's other fin)."""
        y = np.array([c.x, c.y], dtype=float) - tr.ukf.x[:2]
        S = tr.ukf.P[:2, :2] + np.eye(2) * self.cfg.meas_noise_px ** 2
        try:
            return float(y @ np.linalg.solve(S, y)) <= self.cfg.gate_chi2
        except np.linalg.LinAlgError:
            return False

    def _switch(self, tr: _Track, o: _Tracklet, stamp: float) -> None:
        """Hand the track over to another diver's tracklet: new filter, velocity and
        signature from the tracklet (the old diver's signature no longer applies)."""
        c = o.last
        tr.ukf = self._new_ukf(c)
        tr.u = np.array([o.vx, o.vy])
        tr.u_cov = np.zeros((2, 2))
        tr.w_cov = np.zeros((2, 2))
        tr.last_post = tr.ukf.x[:2].copy()
        tr.heading = self._unit_velocity(c)
        tr.t_heading = stamp
        tr.t_update = stamp
        tr.direction = int(c.direction)
        tr.signature = Signature()
        tr.signature.update(c, self.cfg.signature_alpha)
        tr.evidence, tr.t_evidence, tr.last_score = o.evidence, stamp, float(c.score)
        tr.t_good = stamp
        tr.lost = False
        self._others = [q for q in self._others if q is not o]
        self.last_nis = math.nan
        self.stats["switches"] += 1

    # --- internals: lifecycle and output --------------------------------------------------
    def _state_at(self, tr: _Track | None, tsu: float) -> str:
        if tr is None or not tr.confirmed or tsu > self.cfg.forget_timeout:
            return "searching"
        return "lost" if tsu > self.cfg.lost_timeout else "tracking"

    def _lifecycle(self, tr: _Track, stamp: float) -> _Track | None:
        tsu = stamp - tr.t_update
        if tr.confirmed and tsu > self.cfg.forget_timeout:
            self._track = None
            self.stats["forgotten"] += 1
            return None
        if tr.confirmed and not tr.lost and tsu > self.cfg.lost_timeout:
            tr.lost = True
            self.stats["lost_events"] += 1
        return tr

    def _estimate(self, stamp: float, measured: bool) -> TrackEstimate:
        tr = self._track
        tsu = (stamp - tr.t_update) if tr is not None else math.nan
        return self._make_estimate(tr, stamp, self.state, measured, tsu)

    def _make_estimate(self, tr: _Track | None, stamp: float, state: str, measured: bool,
                       tsu: float) -> TrackEstimate:
        nan2 = np.full((2, 2), np.nan)
        if tr is None or state == "searching":
            return TrackEstimate(stamp=stamp, state="searching", x=math.nan, y=math.nan,
                                 cov=nan2, confidence=0.0, kick_hz=math.nan, direction=-1,
                                 velocity=(math.nan, math.nan), coasting=False,
                                 time_since_update=math.nan)
        x = tr.ukf.x
        cov = tr.ukf.P[:2, :2].copy()
        try:
            smax = math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 1e-12))
            conf = min(1.0, self.cfg.meas_noise_px / smax)
        except np.linalg.LinAlgError:
            conf = 0.0
        vel = tr.u if x.shape[0] == 2 else x[2:]
        return TrackEstimate(stamp=stamp, state=state, x=float(x[0]), y=float(x[1]), cov=cov,
                             confidence=float(conf), kick_hz=float(tr.signature.kick_hz),
                             direction=tr.direction, velocity=(float(vel[0]), float(vel[1])),
                             coasting=not measured, time_since_update=float(tsu))
