"""Odometry preintegration between keyframes and dense trajectory interpolation (numpy only).

The relative pose between two keyframes is the composition of the odometry steps between them
(exact for wheel odometry: its poses are in the ``odom`` frame). Its covariance is propagated in
the right-perturbation tangent of gtsam's ``Pose2`` (vx, vy, omega at the *end* frame), step by
step from the shared :class:`~graphbounce.core.noise.OdometryNoise`:
``Sigma <- Ad(S^-1) Sigma Ad(S^-1)^T + Q(step)``. The same recursion carries the Jacobian of the
preintegrated pose with respect to wheel-scale and yaw-rate-scale corrections.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.geometry import between, compose, wrap_angle
from graphbounce.core.noise import OdometryNoise
from graphbounce.core.types import FloatArray


N_CALIB = 4  # forward scale, lateral scale, yaw-rate scale, yaw-rate bias


def corrected_delta(delta: FloatArray, calib_jac: FloatArray, c: FloatArray) -> FloatArray:
    """First-order calibrated relative pose Z0 * Exp(J c) (Expmap ~ compose for small corrections)."""
    d = np.asarray(calib_jac) @ np.asarray(c)
    return compose(delta, d)


def adjoint_inverse(step: FloatArray) -> FloatArray:
    """Ad(S^-1) (3x3) for a Pose2 step S = (x, y, theta): maps a tangent at S's start to its end."""
    x, y, th = float(step[0]), float(step[1]), float(step[2])
    c, s = math.cos(th), math.sin(th)
    # S^-1 = (-R^T t, -theta); Ad(T) = [[R, [ty, -tx]^T], [0, 1]]
    ix = -(c * x + s * y)
    iy = -(-s * x + c * y)
    return np.array([[c, s, iy], [-s, c, -ix], [0.0, 0.0, 1.0]])


def _propagate(cv: list[float], c: float, s: float, ix: float, iy: float, qxx: float, qxy: float, qyy: float, qtt: float) -> list[float]:
    """One step of ``Sigma <- A Sigma A^T + Q`` for a symmetric 3x3 stored as (xx, xy, xt, yy, yt, tt),
    A = Ad(S^-1) = [[c, s, iy], [-s, c, -ix], [0, 0, 1]], Q with xy block (qxx, qxy, qyy) and yaw qtt."""
    xx, xy, xt, yy, yt, tt = cv
    m00 = c * xx + s * xy + iy * xt
    m01 = c * xy + s * yy + iy * yt
    m02 = c * xt + s * yt + iy * tt
    m10 = -s * xx + c * xy - ix * xt
    m11 = -s * xy + c * yy - ix * yt
    m12 = -s * xt + c * yt - ix * tt
    return [
        m00 * c + m01 * s + m02 * iy + qxx,
        -m00 * s + m01 * c - m02 * ix + qxy,
        m02,
        -m10 * s + m11 * c - m12 * ix + qyy,
        m12,
        tt + qtt,
    ]


def _mat(cv: list[float]) -> np.ndarray:
    xx, xy, xt, yy, yt, tt = cv
    return np.array([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])


class Preintegrator:
    """Accumulates odometry steps since the last keyframe.

    The covariance is kept in three additive components (the propagation is linear in Q), so the
    smoother can rescale the odometry noise after the fact (noise self-calibration):
    ``cov_t`` from the translation noise (``xy_per_sqrt_m``, ``xy_per_sqrt_s``), ``cov_y`` from the
    heading noise (``yaw_per_sqrt_m``, ``yaw_per_sqrt_s``) and ``cov_i`` from impact windows (odometry
    along a contact normal that is not trusted; never rescaled). ``cov`` is their sum.

    Attributes:
        t0, odom0: stamp (s) and ``odom``-frame pose of the keyframe the integration starts from.
        t, odom: latest stamp and odom pose.
        delta: (3,) relative pose keyframe -> latest (x, y, yaw) in the keyframe's body frame.
        cov: (3, 3) its covariance in the right tangent (m^2, rad^2).
        calib_jac: (3, 4) d delta / d c in the right tangent, c = (forward scale, lateral scale,
            yaw-rate scale, yaw-rate bias (rad/s)) corrections: a corrected step is
            (dx (1 + c0), dy (1 + c1), dyaw (1 + c2) + c3 dt).
        distance: path length (m); rotation: absolute yaw travelled (rad).
    """

    def __init__(self, t0: float, odom0: FloatArray, noise: OdometryNoise) -> None:
        self.noise = noise
        self.reset(t0, odom0)

    def reset(self, t0: float, odom0: FloatArray) -> None:
        """Start integrating anew from a keyframe at ``t0`` with odom pose ``odom0``."""
        self.t0 = float(t0)
        self.odom0 = np.asarray(odom0, dtype=float).copy()
        self.t = self.t0
        self._o = [float(v) for v in self.odom0]
        self._d = [0.0, 0.0, 0.0]
        self._ct = [0.0] * 6  # xx, xy, xt, yy, yt, tt
        self._cy = [0.0] * 6
        self._ci = [0.0] * 6
        self._j = [[0.0] * N_CALIB for _ in range(3)]
        self.distance = 0.0
        self.rotation = 0.0

    @property
    def odom(self) -> np.ndarray:
        """(3,) latest odom pose."""
        return np.array(self._o)

    @property
    def delta(self) -> np.ndarray:
        """(3,) relative pose keyframe -> latest (keyframe body frame)."""
        return np.array(self._d)

    @property
    def cov(self) -> np.ndarray:
        """(3, 3) covariance of :attr:`delta` (right tangent): the sum of the three components."""
        return _mat(self._ct) + _mat(self._cy) + _mat(self._ci)

    @property
    def cov_t(self) -> np.ndarray:
        """(3, 3) covariance component from the translation noise."""
        return _mat(self._ct)

    @property
    def cov_y(self) -> np.ndarray:
        """(3, 3) covariance component from the heading noise."""
        return _mat(self._cy)

    @property
    def cov_i(self) -> np.ndarray:
        """(3, 3) covariance component from impact windows (untrusted motion along contact normals)."""
        return _mat(self._ci)

    def scaled_cov(self, scale_t: float = 1.0, scale_y: float = 1.0) -> np.ndarray:
        """(3, 3) ``scale_t cov_t + scale_y cov_y + cov_i`` (variance scales)."""
        return scale_t * _mat(self._ct) + scale_y * _mat(self._cy) + _mat(self._ci)

    @property
    def calib_jac(self) -> np.ndarray:
        """(3, 4) d delta / d calibration corrections (right tangent)."""
        return np.array(self._j)

    def add(self, t: float, odom: FloatArray, impact_var: float = 0.0, impact_dir: tuple[float, float] | None = None) -> None:
        """Integrate the odometry step to the pose ``odom`` (odom frame) at stamp ``t`` (s).

        Args:
            t: stamp (s).
            odom: (3,) odom pose at ``t``.
            impact_var: extra variance (m^2) of this step along ``impact_dir`` (a unit vector in the
                step's body frame): motion the odometry reported along a contact normal that is not trusted.

        Scalar arithmetic throughout (called at the odometry rate)."""
        ox, oy, oth = float(odom[0]), float(odom[1]), float(odom[2])
        px, py, pth = self._o
        cp, sp = math.cos(pth), math.sin(pth)
        dxw, dyw = ox - px, oy - py
        sx = cp * dxw + sp * dyw
        sy = -sp * dxw + cp * dyw
        sth = (oth - pth + math.pi) % (2.0 * math.pi) - math.pi
        dt = float(t) - self.t
        if dt < 0.0:
            dt = 0.0
        d = math.hypot(sx, sy)
        c, s = math.cos(sth), math.sin(sth)
        ix = -(c * sx + s * sy)
        iy = -(-s * sx + c * sy)
        nz = self.noise
        pv = nz.xy_per_sqrt_m**2 * d + nz.xy_per_sqrt_s**2 * dt + 1e-12
        yv = nz.yaw_per_sqrt_m**2 * d + nz.yaw_per_sqrt_s**2 * dt + 1e-12
        self._ct = _propagate(self._ct, c, s, ix, iy, pv, 0.0, pv, 0.0)
        self._cy = _propagate(self._cy, c, s, ix, iy, 0.0, 0.0, 0.0, yv)
        if impact_var > 0.0 and impact_dir is not None:
            nx, ny = impact_dir
            self._ci = _propagate(self._ci, c, s, ix, iy, impact_var * nx * nx, impact_var * nx * ny, impact_var * ny * ny, 0.0)
        elif any(self._ci):
            self._ci = _propagate(self._ci, c, s, ix, iy, 0.0, 0.0, 0.0, 0.0)
        # S^-1 S(c): translation change R^T (dx c0, dy c1) in the step's end frame, rotation change
        # (dyaw c2 + dt c3);  J <- A J + B
        (a0, a1, a2, a3), (b0, b1, b2, b3), j2 = self._j  # N_CALIB = 4 columns, unrolled
        g0, g1, g2, g3 = j2
        self._j = [
            [c * a0 + s * b0 + iy * g0 + c * sx, c * a1 + s * b1 + iy * g1 + s * sy, c * a2 + s * b2 + iy * g2, c * a3 + s * b3 + iy * g3],
            [-s * a0 + c * b0 - ix * g0 - s * sx, -s * a1 + c * b1 - ix * g1 + c * sy, -s * a2 + c * b2 - ix * g2, -s * a3 + c * b3 - ix * g3],
            [g0, g1, g2 + sth, g3 + dt],
        ]
        qx, qy, qth = self._d
        cq, sq = math.cos(qth), math.sin(qth)
        self._d = [qx + cq * sx - sq * sy, qy + sq * sx + cq * sy, (qth + sth + math.pi) % (2.0 * math.pi) - math.pi]
        self.distance += d
        self.rotation += abs(sth)
        self.t = float(t)
        self._o = [ox, oy, oth]


def interpolate_odometry(t_query: float, t: FloatArray, odom: FloatArray) -> FloatArray:
    """Odometry pose (odom frame) at ``t_query`` by SE(2) interpolation of samples (t (N,), odom (N, 3)); clamped."""
    i = int(np.searchsorted(t, t_query))
    if i <= 0:
        return np.asarray(odom[0], float).copy()
    if i >= len(t):
        return np.asarray(odom[-1], float).copy()
    a = (t_query - t[i - 1]) / max(t[i] - t[i - 1], 1e-12)
    rel = between(odom[i - 1], odom[i])
    return compose(odom[i - 1], a * rel)


def densify(
    kf_t: FloatArray, kf_pose: FloatArray, kf_odom: FloatArray, t: FloatArray, odom: FloatArray
) -> FloatArray:
    """Poses at every odometry stamp from keyframe poses, using odometry between keyframes.

    Between keyframes k and k+1 the pose is ``X_k * (odom_k^-1 odom_i)``, with the mismatch at
    k+1 (``(X_k * odom_k^-1 odom_{k+1})^-1 X_{k+1}``) spread linearly in time. Before the first /
    after the last keyframe, odometry continues from the nearest keyframe.

    Args:
        kf_t: (K,) keyframe stamps (s), increasing; kf_pose (K, 3) map frame; kf_odom (K, 3) odom frame.
        t: (N,) odometry stamps; odom (N, 3) odom poses.

    Returns:
        (N, 3) map-frame poses.
    """
    kf_t = np.asarray(kf_t, float)
    k = np.clip(np.searchsorted(kf_t, t, side="right") - 1, 0, len(kf_t) - 1)
    rel = between(kf_odom[k], odom)
    pred = compose(kf_pose[k], rel)
    kn = np.minimum(k + 1, len(kf_t) - 1)
    end_pred = compose(kf_pose[k], between(kf_odom[k], kf_odom[kn]))
    mis = between(end_pred, kf_pose[kn])
    span = kf_t[kn] - kf_t[k]
    alpha = np.where(span > 0, np.clip((t - kf_t[k]) / np.where(span > 0, span, 1.0), 0.0, 1.0), 0.0)
    out = compose(pred, alpha[:, None] * mis)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def densify_cov(kf_t: FloatArray, kf_cov: FloatArray, t: FloatArray) -> FloatArray:
    """(N, 2, 2) position covariances at stamps ``t`` by linear interpolation of keyframe covariances (K, 2, 2)."""
    out = np.empty((len(t), 2, 2))
    for i in range(2):
        for j in range(2):
            out[:, i, j] = np.interp(t, kf_t, kf_cov[:, i, j])
    return out
