"""The odometry error model shared by every estimator and by the planner (one config).

Position uncertainty grows with distance travelled (wheel slip, scale error) and, slowly, with
time (a floor while the robot turns in place or stands). Heading uncertainty grows likewise.
This is the process noise Q of Eq. 6b of the paper; the planner propagates the same Q along
straight edges at the same rate, so planned and estimated uncertainty agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graphbounce.core import checks
from graphbounce.core.types import FloatArray


@dataclass(frozen=True)
class OdometryNoise:
    """1-sigma odometry error growth.

    Attributes:
        xy_per_sqrt_m: position random walk per distance, m/sqrt(m) (variance grows by xy^2 * metres, per axis).
        xy_per_sqrt_s: position random walk per time, m/sqrt(s) (floor while standing/turning).
        yaw_per_sqrt_m: heading random walk per distance, rad/sqrt(m).
        yaw_per_sqrt_s: heading random walk per time, rad/sqrt(s) (gyro-bias-like drift).
    """

    xy_per_sqrt_m: float = 0.035
    xy_per_sqrt_s: float = 0.002
    yaw_per_sqrt_m: float = 0.01
    yaw_per_sqrt_s: float = 0.002

    def __post_init__(self) -> None:
        checks.nonnegative(self, "xy_per_sqrt_m", unit="m/sqrt(m)")
        checks.nonnegative(self, "xy_per_sqrt_s", unit="m/sqrt(s)")
        checks.nonnegative(self, "yaw_per_sqrt_m", unit="rad/sqrt(m)")
        checks.nonnegative(self, "yaw_per_sqrt_s", unit="rad/sqrt(s)")

    def position_cov(self, distance: float | np.ndarray, dt: float | np.ndarray) -> np.ndarray:
        """Isotropic 2x2 (or (..., 2, 2)) position process covariance (m^2) for a step of ``distance`` m over ``dt`` s."""
        var = self.xy_per_sqrt_m**2 * np.abs(distance) + self.xy_per_sqrt_s**2 * np.asarray(dt)
        return np.asarray(var)[..., None, None] * np.eye(2)

    def yaw_var(self, distance: float | np.ndarray, dt: float | np.ndarray) -> np.ndarray:
        """Heading process variance (rad^2) for a step of ``distance`` m over ``dt`` s."""
        return self.yaw_per_sqrt_m**2 * np.abs(distance) + self.yaw_per_sqrt_s**2 * np.asarray(dt)


@dataclass(frozen=True)
class OdometryWhiteNoise:
    """White noise of an odometry stream measured from its high-frequency content.

    Attributes:
        vel_sigma: per-interval white noise of the linear velocity (m/s; the larger axis of a
            holonomic base, the forward axis of a diff drive); yaw_rate_sigma: of the yaw rate (rad/s).
        dt: median odometry interval (s).
        xy_per_sqrt_s, yaw_per_sqrt_s: the equivalent random-walk densities (m/sqrt(s), rad/sqrt(s)):
            ``sigma * sqrt(dt)``.
        samples: intervals used.
    """

    vel_sigma: float
    yaw_rate_sigma: float
    dt: float
    xy_per_sqrt_s: float
    yaw_per_sqrt_s: float
    samples: int


def measure_odometry_noise(t: FloatArray, pose: FloatArray) -> OdometryWhiteNoise | None:
    """White odometry noise from the second differences of the per-interval body velocity.

    The body-frame velocity of each odometry interval (pose increments / dt) is a smooth signal
    (bounded acceleration) plus white noise; ``v_k - (v_{k-1} + v_{k+1}) / 2`` has variance
    ``1.5 sigma^2`` for white noise, and its median absolute value (x 1.4826) ignores impacts and
    accelerations. Returns None with fewer than 30 intervals.

    Args:
        t: (N,) stamps (s); pose: (N, 3) odom-frame poses (x, y, yaw).
    """
    t = np.asarray(t, float)
    p = np.asarray(pose, float)
    if len(t) < 32:
        return None
    dt = np.diff(t)
    ok = dt > 1e-6
    c, s = np.cos(p[:-1, 2]), np.sin(p[:-1, 2])
    dx, dy = np.diff(p[:, 0]), np.diff(p[:, 1])
    bx = c * dx + s * dy
    by = -s * dx + c * dy
    dth = (np.diff(p[:, 2]) + np.pi) % (2 * np.pi) - np.pi
    safe = np.where(ok, dt, 1.0)
    v = np.stack([bx / safe, by / safe, dth / safe], 1)[ok]
    if len(v) < 30:
        return None
    sig = white_scale(v)
    vel = float(max(sig[0], sig[1]))
    med_dt = float(np.median(dt[ok]))
    return OdometryWhiteNoise(vel, float(sig[2]), med_dt, vel * np.sqrt(med_dt), float(sig[2]) * np.sqrt(med_dt), int(len(v) - 2))


def noise_from_white(base: OdometryNoise, white: OdometryWhiteNoise, distance_factor: float, keep_yaw: bool = False,
                     floor: float = 1e-5) -> OdometryNoise:
    """The odometry noise model ``base`` calibrated by a white-noise measurement.

    The measured random-walk densities replace the per-time terms (``xy_per_sqrt_s`` and, unless
    ``keep_yaw``, ``yaw_per_sqrt_s``; each at least ``floor``); the per-distance terms (the
    unmodelled rest: slip, scale errors) are multiplied by ``distance_factor``. ``keep_yaw``: the
    heading noise comes from elsewhere (e.g. a fused gyro) and ``base``'s is kept.
    """
    return OdometryNoise(
        xy_per_sqrt_m=base.xy_per_sqrt_m * distance_factor,
        xy_per_sqrt_s=max(white.xy_per_sqrt_s, floor),
        yaw_per_sqrt_m=base.yaw_per_sqrt_m * distance_factor,
        yaw_per_sqrt_s=base.yaw_per_sqrt_s if keep_yaw else max(white.yaw_per_sqrt_s, floor),
    )


def white_scale(v: FloatArray) -> np.ndarray:
    """Robust white-noise sigma per column of equally spaced samples ``v`` (n,) or (n, k): the
    median absolute second difference ``v_k - (v_{k-1} + v_{k+1}) / 2`` (variance 1.5 sigma^2 for
    white noise; the median ignores impacts and manoeuvres) scaled to a Gaussian sigma. Second
    differences touching a non-finite sample are left out."""
    v = np.asarray(v, float)
    d = v[1:-1] - 0.5 * (v[:-2] + v[2:])
    if np.isfinite(d).all():
        return np.asarray(1.4826 * np.median(np.abs(d), axis=0) / np.sqrt(1.5))
    return np.asarray(1.4826 * np.nanmedian(np.abs(np.where(np.isfinite(d), d, np.nan)), axis=0) / np.sqrt(1.5))


def effective_samples(residuals: FloatArray) -> float:
    """Effective number of independent samples of a time-ordered residual series (n,): ``n (1 - rho) /
    (1 + rho)`` with ``rho`` its lag-1 autocorrelation clipped to [0, 0.99] (an AR(1) series' variance
    of the mean); ``n`` for white residuals, 0 for an empty series."""
    r = np.asarray(residuals, dtype=float).ravel()
    n = r.size
    if n < 2:
        return float(n)
    r0 = r - r.mean()
    den = float(r0 @ r0)
    rho = float(np.clip((r0[1:] @ r0[:-1]) / den, 0.0, 0.99)) if den > 0 else 0.0
    return float(n * (1.0 - rho) / (1.0 + rho))
