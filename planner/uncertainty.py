"""Position-uncertainty algebra of the bounce planner (Sec. III-C, Eq. 6-7).

A 2x2 position covariance (m^2, map frame) is stored as the 3-vector ``(xx, xy, yy)`` so that
batches of covariances are ``(..., 3)`` arrays and every operation here is vectorised.

* **Uncertainty** (m) is the square root of the largest eigenvalue: the 1-sigma semi-major axis
  of the position ellipse, as in the paper.
* **Propagation** along a straight edge driven at constant speed: the EKF prediction of Eq. 6b
  with ``F = I`` (the position is integrated from the commanded velocity) and the odometry
  process noise ``Q`` of :class:`graphbounce.core.noise.OdometryNoise` (shared with the
  estimators), applied at a fixed rate. Because ``F = I`` and ``Q`` is additive in distance and
  time, the fixed-rate steps sum exactly to ``P + Q(L, L / v)`` (:func:`propagate`);
  :func:`propagate_fixed_rate` performs the steps and is used to check that identity. The
  uncertainty grows monotonically along the edge, so its value at the edge end is its maximum.
* **Contact update** (Eq. 7) with ``z = 0``, ``H = n^T`` (the ESDF gradient at contact: the unit
  outward normal) and ``R = sigma_d^2``: ``P+ = (I - K H) P``. In information form this adds
  ``n n^T / R`` only, so it removes uncertainty along the normal and never adds information along
  the tangent.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.geometry import semi_major_sigma
from graphbounce.core.noise import OdometryNoise
from graphbounce.core.types import FloatArray

_ISO = np.array([1.0, 0.0, 1.0])


def cov_to_vec(cov: FloatArray) -> FloatArray:
    """(..., 2, 2) covariance (m^2) -> (..., 3) vector (xx, xy, yy); symmetrises."""
    c = np.asarray(cov, dtype=float)
    return np.stack([c[..., 0, 0], 0.5 * (c[..., 0, 1] + c[..., 1, 0]), c[..., 1, 1]], axis=-1)


def vec_to_cov(vec: FloatArray) -> FloatArray:
    """(..., 3) vector (xx, xy, yy) -> (..., 2, 2) symmetric covariance (m^2)."""
    v = np.asarray(vec, dtype=float)
    out = np.empty(v.shape[:-1] + (2, 2))
    out[..., 0, 0] = v[..., 0]
    out[..., 0, 1] = v[..., 1]
    out[..., 1, 0] = v[..., 1]
    out[..., 1, 1] = v[..., 2]
    return out


def max_eig(vec: FloatArray) -> FloatArray:
    """Largest eigenvalue (m^2) of (..., 3) covariance vectors."""
    v = np.asarray(vec, dtype=float)
    half_tr = 0.5 * (v[..., 0] + v[..., 2])
    half_diff = 0.5 * (v[..., 0] - v[..., 2])
    return half_tr + np.sqrt(half_diff * half_diff + v[..., 1] * v[..., 1])


def uncertainty(vec: FloatArray) -> FloatArray:
    """Uncertainty (m) = sqrt(largest eigenvalue) of (..., 3) covariance vectors."""
    return np.sqrt(np.maximum(max_eig(vec), 0.0))


def process_var_per_metre(noise: OdometryNoise, speed: float) -> float:
    """Isotropic position variance (m^2) added per metre driven at ``speed`` (m/s)."""
    return float(noise.position_cov(1.0, 1.0 / speed)[0, 0])


def propagate(vec: FloatArray, length: FloatArray | float, noise: OdometryNoise, speed: float) -> FloatArray:
    """Covariance after driving ``length`` m straight at ``speed`` m/s (closed form of Eq. 6b).

    Args:
        vec: (..., 3) covariance vectors at the edge start (m^2, map frame).
        length: edge length(s) (m), broadcast against ``vec[..., 0]``.
        noise: the shared odometry noise model.
        speed: constant driving speed (m/s), > 0.

    Returns:
        (..., 3) covariance vectors at the edge end.
    """
    L = np.asarray(length, dtype=float)
    q = noise.position_cov(L, L / speed)  # (..., 2, 2)
    return np.asarray(vec, dtype=float) + cov_to_vec(q)


def propagate_fixed_rate(cov: FloatArray, length: float, noise: OdometryNoise, speed: float, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """Eq. 6b applied step by step at ``rate_hz`` along a straight edge (reference implementation).

    Args:
        cov: 2x2 start covariance (m^2).
        length: edge length (m).
        noise: odometry noise model.
        speed: speed (m/s).
        rate_hz: prediction rate (Hz); the last step is shortened to end exactly at ``length``.

    Returns:
        (P_end (2, 2), uncertainty after every step (n_steps,) in m).
    """
    duration = length / speed
    n = max(int(math.ceil(duration * rate_hz - 1e-12)), 1)
    dts = np.full(n, 1.0 / rate_hz)
    dts[-1] = duration - (n - 1) / rate_hz
    P = np.array(cov, dtype=float)
    F = np.eye(2)
    unc = np.empty(n)
    for k, dt in enumerate(dts):
        P = F @ P @ F.T + noise.position_cov(speed * dt, dt)
        unc[k] = float(semi_major_sigma(P))
    return P, unc


def contact_update(vec: FloatArray, normal: FloatArray, sigma: float) -> FloatArray:
    """EKF contact update (Eq. 7) with ``H = normal^T`` and ``R = sigma^2``.

    Args:
        vec: (..., 3) prior covariance vectors (m^2).
        normal: (..., 2) unit outward contact normals (map frame).
        sigma: contact-distance standard deviation (m), > 0.

    Returns:
        (..., 3) posterior covariance vectors ``(I - K H) P`` (m^2).
    """
    v = np.asarray(vec, dtype=float)
    n = np.asarray(normal, dtype=float)
    nx, ny = n[..., 0], n[..., 1]
    u = v[..., 0] * nx + v[..., 1] * ny  # (P n)_x
    w = v[..., 1] * nx + v[..., 2] * ny  # (P n)_y
    s = nx * u + ny * w + sigma * sigma  # S = H P H^T + R
    out = np.empty(np.broadcast_shapes(v.shape, n.shape[:-1] + (3,)))
    out[..., 0] = v[..., 0] - u * u / s
    out[..., 1] = v[..., 1] - u * w / s
    out[..., 2] = v[..., 2] - w * w / s
    return out


def psd_leq(a: FloatArray, b: FloatArray, tol: float = 1e-10) -> np.ndarray:
    """True where covariance ``a`` <= ``b`` in the PSD (Loewner) order, i.e. ``b - a`` is PSD.

    ``tol`` (m^2) is added to the diagonal of ``b - a`` (ties count as <=). Both propagation and
    the contact update preserve this order, so it is an exact dominance test for label search.
    """
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    dxx = d[..., 0] + tol
    dyy = d[..., 2] + tol
    return (dxx >= 0.0) & (dyy >= 0.0) & (dxx * dyy - d[..., 1] * d[..., 1] >= 0.0)


def iso_vec(sigma: float) -> FloatArray:
    """(3,) covariance vector of an isotropic position sigma (m)."""
    return _ISO * float(sigma) ** 2


def map_frame_position_cov(pose_cov: FloatArray, yaw: float) -> FloatArray:
    """2x2 map-frame position covariance (m^2) from a Pose2 marginal in the body frame.

    GTSAM's Pose2 marginal is (3, 3) over the body-frame tangent (vx, vy, omega); its position
    block rotates into the map frame as ``R(yaw) P R(yaw)^T``. A (2, 2) input is rotated likewise.
    """
    P = np.asarray(pose_cov, dtype=float)[:2, :2]
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    out = R @ P @ R.T
    return 0.5 * (out + out.T)
