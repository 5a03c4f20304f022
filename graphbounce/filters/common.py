"""Shared pieces of the filter baselines: odometry increments, the initial pose, contact steps.

Every filter consumes wheel odometry as body-frame increments ``between(odom[k-1], odom[k])``
(so that, without contacts, each one reproduces dead reckoning exactly), and contacts as
``(odometry step index, body-frame force direction)`` pairs. The contacts themselves come from the
one resolver, :func:`graphbounce.contacts.resolve_contacts`, like every other estimator's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graphbounce.core.geometry import between, compose, inverse, wrap_angle
from graphbounce.core.impact import SlipRemoval, remove_slip
from graphbounce.core.gyro import GyroIntegrator, white_density
from graphbounce.core.noise import OdometryNoise, measure_odometry_noise, noise_from_white
from graphbounce.errors import RunError
from graphbounce.run import Contacts, Run


@dataclass(frozen=True)
class OdometrySteps:
    """Odometry as increments.

    Attributes:
        t: (N,) stamps (s).
        delta: (N, 3) body-frame increment from step k-1 to k (dx, dy m; dyaw rad); delta[0] = 0.
        dist: (N,) travelled distance of each increment (m).
        dt: (N,) time of each increment (s); dt[0] = 0.
    """

    t: np.ndarray
    delta: np.ndarray
    dist: np.ndarray
    dt: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


def odometry_steps(run: Run) -> OdometrySteps:
    """Body-frame odometry increments of ``run`` (see :class:`OdometrySteps`).

    Raises:
        RunError: if the run has fewer than two odometry messages.
    """
    pose = np.asarray(run.odom.pose, dtype=float)
    t = np.asarray(run.odom.t, dtype=float)
    if pose.ndim != 2 or pose.shape[0] < 2 or pose.shape[1] != 3:
        raise RunError(f"{run.source}: odometry needs at least 2 poses of (x, y, yaw), got shape {pose.shape}")
    delta = np.zeros_like(pose)
    delta[1:] = between(pose[:-1], pose[1:])
    dt = np.zeros_like(t)
    dt[1:] = np.diff(t)
    return OdometrySteps(t=t, delta=delta, dist=np.hypot(delta[:, 0], delta[:, 1]), dt=dt)


def initial_pose(run: Run, override: np.ndarray | None = None) -> np.ndarray:
    """The known start pose (x, y, yaw) in ``map``: ``override`` if given, else ``run.initial_pose``.

    Raises:
        RunError: if neither is available.
    """
    p = override if override is not None else run.initial_pose
    if p is None:
        raise RunError(f"{run.source}: the run has no initial pose (no /initialpose; pass --initial-pose X Y YAW)")
    p = np.asarray(p, dtype=float).reshape(3)
    if not np.all(np.isfinite(p)):
        raise RunError(f"{run.source}: initial pose is not finite: {p.tolist()}")
    return p


def dead_reckoned_poses(run: Run, start: np.ndarray) -> np.ndarray:
    """Odometry composed from ``start``: ``map_T_base(k) = start * odom_T(0)^-1 * odom_T(k)``; (N, 3)."""
    pose = np.asarray(run.odom.pose, dtype=float)
    map_T_odom = compose(start, inverse(pose[0]))
    return compose(np.broadcast_to(map_T_odom, pose.shape), pose)


def contact_steps(t_odom: np.ndarray, contacts: Contacts, max_gap: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Assign each contact to its nearest odometry step.

    Returns:
        (steps, keep): steps (K',) int odometry indices of the kept contacts (sorted); keep (K,) bool
        over the input contacts (False when no odometry stamp lies within ``max_gap`` s).
    """
    tc = np.asarray(contacts.t, dtype=float)
    if tc.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    j = np.clip(np.searchsorted(t_odom, tc), 1, len(t_odom) - 1)
    left = t_odom[j - 1]
    right = t_odom[j]
    idx = np.where(np.abs(tc - left) <= np.abs(right - tc), j - 1, j)
    keep = np.abs(t_odom[idx] - tc) <= max_gap
    return idx[keep].astype(np.int64), keep


def circular_mean(theta: np.ndarray, w: np.ndarray) -> float:
    """Weighted circular mean of angles ``theta`` (N,) rad with weights ``w`` (N,) summing to 1."""
    return float(wrap_angle(float(np.arctan2(w @ np.sin(theta), w @ np.cos(theta)))))


def slip_corrected_steps(steps: OdometrySteps, odom_yaw: np.ndarray, contact_t: np.ndarray, cdir: np.ndarray,
                         max_window: float, mode: str = "auto", slip_speed: float = 0.03, span: float = 0.06) -> SlipRemoval:
    """Odometry increments with the wheel slip after each contact removed: the smoother's impact
    windows (:func:`graphbounce.core.impact.remove_slip`, the online smoother's rules over a whole run;
    :mod:`graphbounce.core.impact` says where the two differ).

    Args:
        steps: the odometry increments.
        odom_yaw: (N,) odometry heading at each step (rad, ``odom`` frame).
        contact_t: (K,) contact stamps (s); cdir: (K, 2) unit force directions in ``base_link``.
        max_window: the longest window (s); 0 disables the correction.
        mode: "auto" (a window ends when its slip tail, the mean speed into the obstacle over the
            last ``span`` s, is slower than ``slip_speed`` m/s) or "fixed".
        slip_speed: that speed (m/s).
        span: the "auto" mode's averaging span (s; the filters' ``slip_span``).

    Returns:
        :class:`graphbounce.core.impact.SlipRemoval` (increments, removed variance and its direction per step).
    """
    return remove_slip(steps.t, steps.delta, odom_yaw, contact_t, cdir, max_window, mode, slip_speed, span)


def compose_increments(start: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Poses (N, 3) in ``map`` from ``start`` and body-frame increments ``delta`` (delta[0] ignored)."""
    th = start[2] + np.concatenate([[0.0], np.cumsum(delta[1:, 2])])
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    dx = c * delta[1:, 0] - s * delta[1:, 1]
    dy = s * delta[1:, 0] + c * delta[1:, 1]
    out = np.empty((delta.shape[0], 3))
    out[0] = start
    out[1:, 0] = start[0] + np.cumsum(dx)
    out[1:, 1] = start[1] + np.cumsum(dy)
    out[:, 2] = np.asarray(wrap_angle(th))
    return out


def calibrated_noise(run: Run, noise: OdometryNoise, mode: str, distance_factor: float,
                     floor: float = 1e-5) -> tuple[OdometryNoise, dict[str, float] | None]:
    """The process noise of a filter, calibrated from the run's own odometry.

    ``mode="measured"``: the white odometry noise is measured from the odometry's high-frequency
    content (:func:`graphbounce.core.noise.measure_odometry_noise`, the smoother's measurement);
    it replaces the per-time terms (``xy_per_sqrt_s``, ``yaw_per_sqrt_s``, at least ``floor``),
    and the per-distance terms (the unmodelled rest: slip, lateral scale) are multiplied by
    ``distance_factor``. ``mode="profile"`` (or too few odometry messages to measure): ``noise``
    unchanged.

    Returns:
        (noise, measured): the model to use and the measured values (None when not measured).
    """
    if mode == "profile":
        return noise, None
    m = measure_odometry_noise(np.asarray(run.odom.t, dtype=float), np.asarray(run.odom.pose, dtype=float))
    if m is None:
        return noise, None
    out = noise_from_white(noise, m, distance_factor, floor=floor)
    return out, {"vel_sigma": m.vel_sigma, "yaw_rate_sigma": m.yaw_rate_sigma, "dt": m.dt,
                 "xy_per_sqrt_s": out.xy_per_sqrt_s, "yaw_per_sqrt_s": out.yaw_per_sqrt_s,
                 "xy_per_sqrt_m": out.xy_per_sqrt_m, "yaw_per_sqrt_m": out.yaw_per_sqrt_m}


#: the filters' heading sources: "auto" (resolved by :func:`graphbounce.methods.localize` with the
#: one decision, :func:`graphbounce.core.heading.decide_heading`; a direct call keeps the odometry heading), "wheels" (the odometry heading
#: comes from the wheels: the IMU yaw rate replaces its increments) or "gyro" (the odometry heading
#: already integrates the gyro: keep it, never fuse the gyro twice)
HEADING_SOURCES = ("auto", "wheels", "gyro")


@dataclass(frozen=True)
class FusedGyro:
    """The odometry's yaw increments replaced by the integrated IMU yaw rate.

    Attributes:
        dyaw: (N,) yaw increment of each odometry step (rad; dyaw[0] = 0): the gyro's integral over
            the step where the IMU covers it, the odometry's elsewhere (outside the IMU's span and
            across a gap in its samples, :data:`graphbounce.core.gyro.GYRO_MAX_GAP_S`).
        density: the gyro's white noise density (rad/sqrt(s)), measured from its samples.
        covered: odometry steps whose increment came from the gyro.
    """

    dyaw: np.ndarray
    density: float
    covered: int


def gyro_heading(run: Run, steps: OdometrySteps, bias: float = 0.0, min_density: float = 1e-5) -> FusedGyro | None:
    """Yaw increments from the IMU gyro (z, ``base_link`` yaw rate in rad/s) of ``run``, less ``bias``
    (rad/s), over each odometry interval: :class:`graphbounce.core.gyro.GyroIntegrator` (the
    smoother's integrator and gap rule: a step the samples do not cover keeps the wheels'
    increment), and the gyro's white noise density (:func:`graphbounce.core.gyro.white_density`,
    at least ``min_density``). None when the run has fewer than 32 finite IMU samples."""
    ti = np.asarray(run.imu.t, dtype=float)
    wz = np.asarray(run.imu.gyro, dtype=float)[:, 2] if ti.size else np.zeros(0)
    ok = np.isfinite(wz) & np.isfinite(ti)
    ti, wz = ti[ok], wz[ok]
    if ti.size < 32:
        return None
    density = white_density(ti, wz)
    if not math.isfinite(density):
        return None
    integ = GyroIntegrator(keep_s=math.inf)
    integ.add(ti, wz - bias, t_keep=-math.inf)
    g, inside = integ.increments(steps.t)
    dyaw = steps.delta[:, 2].copy()
    dyaw[1:][inside] = g[inside]
    return FusedGyro(dyaw=dyaw, density=max(density, min_density), covered=int(inside.sum()))


def fuse_heading(run: Run, steps: OdometrySteps, source: str, bias: float | None = 0.0) -> tuple[OdometrySteps, FusedGyro | None]:
    """``steps`` with the gyro's yaw increments (its yaw rate less ``bias`` rad/s; None: 0) when ``source``
    is "wheels" (and the run has an IMU), else unchanged; and the :class:`FusedGyro` used (None: not fused)."""
    if source != "wheels":
        return steps, None
    gh = gyro_heading(run, steps, 0.0 if bias is None else bias)
    if gh is None:
        return steps, None
    delta = steps.delta.copy()
    delta[:, 2] = gh.dyaw
    return OdometrySteps(t=steps.t, delta=delta, dist=steps.dist, dt=steps.dt), gh
