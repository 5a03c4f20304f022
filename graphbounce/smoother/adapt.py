"""Online noise self-calibration of the smoother's odometry noise.

Two estimates, both optional (``SmootherConfig.noise_measure`` / ``noise_adapt``):
the white odometry noise measured from recent raw odometry (see
:func:`graphbounce.smoother.variance.measure_odometry_noise`), which sets the preintegrator's noise
for later steps; and running odometry variance scales from accepted contacts' innovations.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import wrap_angle
from graphbounce.core.noise import OdometryNoise, noise_from_white
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import body_to_map_cov
from graphbounce.smoother.hypotheses import Hypothesis


class OnlineNoise:
    """The evidence of both estimates and their updates.

    Args:
        esdf: the map's ESDF (surface normals at contacts).
        config: :class:`SmootherConfig`.
        fuse_gyro: the heading comes from the gyro (its noise is not re-measured from the wheels).
    """

    def __init__(self, esdf: ESDF, config: SmootherConfig, fuse_gyro: bool) -> None:
        self.esdf = esdf
        self.cfg = config
        self.fuse_gyro = fuse_gyro
        self._raw_hist: deque[tuple[float, np.ndarray]] = deque(maxlen=1000)
        self._measured_at = -math.inf
        self._scale_sum = np.zeros(2)
        self._scale_n = 0

    def add_odometry(self, t: float, pose_odom: np.ndarray) -> None:
        """One raw odometry pose (3,, ``odom``) at ``t`` (s) for the white-noise measurement."""
        self._raw_hist.append((float(t), pose_odom.copy()))

    def measure_due(self, t: float) -> bool:
        """A re-measurement is due at ``t`` (s): enabled, ``noise_measure_every`` s since the last, 100 samples."""
        return self.cfg.noise_measure and t - self._measured_at >= self.cfg.noise_measure_every and len(self._raw_hist) >= 100

    def measure(self, t: float, base: OdometryNoise) -> OdometryNoise | None:
        """Re-measure the white odometry noise at ``t`` (s); the preintegrator noise for later steps
        (``base`` with the measured per-time terms and scaled per-distance terms), or None."""
        from graphbounce.smoother.variance import measure_odometry_noise

        self._measured_at = t
        hist = list(self._raw_hist)
        m = measure_odometry_noise(np.array([h[0] for h in hist]), np.array([h[1] for h in hist]))
        if m is None:
            return None
        return noise_from_white(base, m, self.cfg.noise_measure_distance, keep_yaw=self.fuse_gyro)

    def contact_scales(self, pred: np.ndarray, c3: np.ndarray, h: Hypothesis, scale: np.ndarray,
                       sigma_n: float | None = None) -> np.ndarray | None:
        """Running estimate of the odometry variance scales (2,) after an accepted contact, or None
        (no usable surface normal).

        The innovation is the offset of the best hypothesis ``h`` from the prediction ``pred`` (3,,
        map; covariance ``c3`` 3x3 body frame) along the surface normal (position, variance
        ``n^T P n + sigma_d^2``) and the heading the force direction requires (variance
        ``P_yaw + sigma_n^2``); ``scale`` is the current estimate; an inverse-gamma prior with
        ``noise_prior_dof`` pseudo-contacts at 1. ``sigma_n``: the contact's normal sigma (rad;
        None: ``contact_normal_sigma``).
        """
        c = self.cfg
        n, _ = self.esdf.normal(h.pose[:2])
        n = np.asarray(n, float).reshape(2)
        nn = float(np.linalg.norm(n))
        if nn < 0.5:
            return None
        n = n / nn
        pm = body_to_map_cov(c3, float(pred[2]))
        vp = float(n @ pm @ n)
        yv = float(c3[2, 2])
        dn = float(n @ (h.pose[:2] - pred[:2]))
        sa2 = (c.contact_normal_sigma if sigma_n is None else sigma_n) ** 2
        dth = float(wrap_angle(h.pose[2] - pred[2])) * (yv + sa2) / max(yv, 1e-12)
        cap = 50.0
        st = scale[0] * min(max(dn**2 - c.contact_distance_sigma**2, 0.0) / max(vp, 1e-12), cap)
        sy = scale[1] * min(max(dth**2 - sa2, 0.0) / max(yv, 1e-12), cap)
        self._scale_sum += (st, sy)
        self._scale_n += 1
        nu = c.noise_prior_dof
        lo, hi = c.noise_scale_bounds
        return np.clip((nu + self._scale_sum) / (nu + self._scale_n), max(lo, c.noise_adapt_floor), hi)
