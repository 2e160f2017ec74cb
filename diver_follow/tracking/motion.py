"""The diver's motion model: the nonlinear transition f(x, dt) and the heading-frame
process noise Q(dt) the UKF predicts with."""

from __future__ import annotations

import math

import numpy as np

from .config import TrackerConfig

def _rot(c: float, s: float) -> np.ndarray:
    return np.array([[c, -s], [s, c]])


def _sigmoid(z: float) -> float:
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


#: the most Euler sub-steps one transition takes (the defaults need at most 10)
MAX_SUBSTEPS = 50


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
        """``image_size`` (w, h px) is set by the tracker when known (None: no pull)."""
        self.cfg = cfg
        self.image_size: tuple[float, float] | None = None

    # --- pieces ------------------------------------------------------------------------
    def border_pull(self, p: np.ndarray) -> np.ndarray:
        """Inward pull b(p) (px/s) at image position ``p`` (px); zero without an image size."""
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
        """(m, e) of heading ``h``: m = min(|h|, 1), e its unit vector ((1, 0) when m = 0)."""
        m = float(np.hypot(h[0], h[1]))
        if m < 1e-9:
            return 0.0, np.array([1.0, 0.0])
        return min(m, 1.0), h / m

    def saturate(self, v: np.ndarray) -> np.ndarray:
        """``v`` (px/s) with its speed passed through v_max tanh(|v| / v_max)."""
        s = float(np.hypot(v[0], v[1]))
        if s < 1e-12:
            return np.zeros(2)
        vmax = self.cfg.max_speed_px_s
        return v * (vmax * math.tanh(s / vmax) / s)

    def drift(self, u: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Drift v_d (px/s) of the 'position' model from velocity ``u`` and heading ``h``."""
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
        """filterpy transition; ``dt`` is unused (the drift time ``drift_dt`` counts).
        Euler sub-steps of at most ``integration_step_s``, but never more than
        ``MAX_SUBSTEPS`` of them (a tiny step with a long ``predict_timeout``, both allowed,
        once cost 0.5 s per prediction and starved the node's callbacks)."""
        x = np.array(x, dtype=float)
        if drift_dt <= 0.0:
            return x
        n = min(MAX_SUBSTEPS, max(1, math.ceil(drift_dt / self.cfg.integration_step_s - 1e-9)))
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
        """Heading-frame noise density C (2x2, px^2/s) rotated into image axes."""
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
        """Process noise over ``dt`` s for a ``dim_x``-state (2: px^2; 4: with px/s)."""
        C = self.noise_density(heading)
        if dim_x == 2:
            return C * dt
        A = C * self.cfg.accel_noise_rate ** 2
        block = np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        return np.kron(block, A)

