"""The simulator's sensor models: wheel odometry, IMU and bumper, read from the per-step truth buffer.

:class:`~graphbounce.sim.simulator.Simulator` integrates the physics and writes one row per physics
step into a buffer whose columns are named here (true pose and velocity, the measured twist and the
dead-reckoned ``odom`` pose, a contact flag); :class:`SensorModel` turns those rows into messages.

* Odometry (``odom_rate_hz``): the dead-reckoned pose in ``odom`` (integrated at the physics rate
  from the measured twist) and the mean measured twist over the interval in ``base_link``. Measured
  twist = wheel twist with per-run scale errors (clipped to ``scale_error_limit``), white noise held
  per odometry interval and, with a gyro-fused heading (``heading_source``), the gyro bias on yaw;
  diff drive measures no lateral velocity.
* IMU (``imu_rate_hz``): the mean body-frame acceleration over the sample period, plus the chassis
  ringing after each impact, bias, white noise and rolling vibration (noise growing with speed),
  z = +gravity; gyro z = true yaw rate + the same bias + noise. Off the centre (``imu_lever_arm``)
  the turning accelerations at the mount are added; the stamps may carry a constant offset
  against the odometry and a white jitter (``imu_time_offset``, ``imu_stamp_jitter``).
* Bumper: the true contacts at their onset, direction in ``base_link``, no magnitude.

Noise is indexed by sample number (:class:`BlockNoise`), so the messages do not depend on how
often the simulator is polled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from graphbounce.run import Contacts, ImuSeries, OdomSeries
from graphbounce.sim.config import SimConfig

# Columns of the per-step buffer (one row per physics step; row 0 is the start): true pose (map; m,
# rad), true world velocity (m/s) and yaw rate (rad/s), dead-reckoned odom pose, measured body twist,
# contact flag (1.0 while an impact is in progress or the robot rests against a surface).
PX, PY, TH, VX, VY, W, OX, OY, OTH, MVX, MVY, MW, FLAG = range(13)
NCOL = 13


@dataclass(frozen=True)
class OdometryErrors:
    """The per-run odometry/IMU error constants drawn at construction (fractions, rad/s, m/s^2)."""

    wheel_scale: float
    lateral_scale: float
    yaw_scale: float
    gyro_bias: float
    acc_bias_x: float
    acc_bias_y: float

    @classmethod
    def draw(cls, cfg: SimConfig, rng: np.random.Generator) -> OdometryErrors:
        """One run's errors: scale errors N(0, sigma) clipped to ``cfg.scale_error_limit``, biases N(0, sigma)."""
        e = rng.standard_normal(6)
        lim = cfg.scale_error_limit
        return cls(
            wheel_scale=float(np.clip(cfg.wheel_scale_sigma * e[0], -lim, lim)),
            lateral_scale=float(np.clip(cfg.lateral_scale_sigma * e[1], -lim, lim)),
            yaw_scale=float(np.clip(cfg.yaw_scale_sigma * e[2], -lim, lim)),
            gyro_bias=cfg.gyro_bias_sigma * e[3],
            acc_bias_x=cfg.imu_acc_bias_sigma * e[4],
            acc_bias_y=cfg.imu_acc_bias_sigma * e[5],
        )


class BlockNoise:
    """Standard-normal noise indexed by sample number, generated in order in blocks (reproducible
    whatever the polling pattern)."""

    def __init__(self, rng: np.random.Generator, width: int, block: int = 4096, uniform: bool = False) -> None:
        self._rng = rng
        self._width = width
        self._block = block
        self._uniform = uniform  # uniform [0, 1) draws instead of standard normal ones
        self._data = np.zeros((0, width))

    def get(self, idx: np.ndarray) -> np.ndarray:
        """(len(idx), width) noise rows for sample numbers ``idx`` (the same rows for the same numbers)."""
        need = int(idx.max()) + 1 if idx.size else 0
        while self._data.shape[0] < need:
            draw = self._rng.random if self._uniform else self._rng.standard_normal
            self._data = np.concatenate([self._data, draw((self._block, self._width))])
        return self._data[idx]


class SensorModel:
    """Odometry, IMU and bumper of one simulated robot.

    Args:
        config: simulator parameters (rates, noise levels, ringing).
        errors: the run's odometry/IMU error constants.
        odom_rng, imu_rng: the noise streams of odometry and IMU.
        drive: "omni" or "diff" (diff measures no lateral velocity).
        jitter_rng: the stream of the IMU stamp jitter (needed when ``config.imu_stamp_jitter`` > 0).
    """

    def __init__(self, config: SimConfig, errors: OdometryErrors, odom_rng: np.random.Generator,
                 imu_rng: np.random.Generator, drive: str, jitter_rng: np.random.Generator | None = None) -> None:
        self.config = config
        self.errors = errors
        self.drive = drive
        self.dt = 1.0 / config.physics_rate_hz
        self.odom_every = int(round(config.physics_rate_hz / config.odom_rate_hz))
        self._odom_noise = BlockNoise(odom_rng, 3)
        self._imu_noise = BlockNoise(imu_rng, 6)
        self._jitter_rng = jitter_rng
        self._stamp_noise: BlockNoise | None = None
        self.rings: list[tuple[float, float, float, float]] = []  # (t_rel start (s), amplitude (m/s^2), dir x, dir y)

    def add_ring(self, t_rel: float, amplitude: float, dx: float, dy: float) -> None:
        """A decaying chassis ringing seen by the IMU from ``t_rel`` (s since t0), along the map-frame unit (dx, dy)."""
        self.rings.append((t_rel, amplitude, dx, dy))

    def measure_twist(self, k0: int, vbx: np.ndarray, vby: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The wheels' measured body twist (m/s, m/s, rad/s) for the steps ``k0 .. k0 + m - 1`` whose true
        wheel twist is (vbx, vby, w): scale errors, noise held per odometry interval, gyro bias if gyro-fused."""
        cfg = self.config
        e = self.errors
        m = vbx.shape[0]
        idx = (np.arange(k0, k0 + m)) // self.odom_every  # odometry interval of each step
        nz = self._odom_noise.get(idx)
        mvx = (1.0 + e.wheel_scale) * vbx + cfg.odom_vel_noise * nz[:, 0]
        if self.drive == "diff":
            mvy = np.zeros(m)
        else:
            mvy = (1.0 + e.lateral_scale) * vby + cfg.odom_vel_noise * nz[:, 1]
        bias = e.gyro_bias if cfg.heading_source == "gyro-fused" else 0.0
        mw = (1.0 + e.yaw_scale) * w + bias + cfg.odom_yaw_rate_noise * nz[:, 2]
        return mvx, mvy, mw

    def available(self, k: int) -> tuple[int, int]:
        """(odometry messages, IMU samples) that can be produced from the first ``k`` physics steps."""
        n_odom = k // self.odom_every + 1
        period = 1.0 / self.config.imu_rate_hz
        # one physics step of margin so that a sample never depends on a step not yet taken
        n_imu = int(math.floor(((k - 1) * self.dt) / period + 1e-9)) + 1 if k >= 1 else 0
        return n_odom, max(n_imu, 0)

    def odom_messages(self, buf: np.ndarray, j0: int, j1: int) -> OdomSeries:
        """Odometry messages ``j0 .. j1 - 1`` (pose in ``odom``, mean measured twist in ``base_link``)."""
        cfg = self.config
        js = np.arange(j0, j1)
        ks = js * self.odom_every
        b = buf
        pose = b[ks][:, [OX, OY, OTH]].copy()
        pose[:, 2] = (pose[:, 2] + np.pi) % (2 * np.pi) - np.pi
        twist = np.zeros((js.size, 3))
        pos = js >= 1  # message 0 (at t0) reports zero twist
        if np.any(pos):
            r = self.odom_every
            j_first = int(js[pos][0])
            j_last = int(js[-1])
            rows = b[(j_first - 1) * r + 1 : j_last * r + 1, MVX:MW + 1]
            twist[pos] = rows.reshape(-1, r, 3).mean(axis=1)  # mean measured twist over each interval
        return OdomSeries(t=cfg.t0 + ks * self.dt, pose=pose, twist=twist)

    def imu_samples(self, buf: np.ndarray, k: int, j0: int, j1: int) -> ImuSeries:
        """IMU samples ``j0 .. j1 - 1`` (base_link acceleration in m/s^2, gyro in rad/s) from the first ``k`` steps."""
        cfg = self.config
        dt = self.dt
        js = np.arange(j0, j1)
        period = 1.0 / cfg.imu_rate_hz
        r = js * period  # time since t0
        if js.size == 0:
            return ImuSeries(t=np.zeros(0), acc=np.zeros((0, 3)), gyro=np.zeros((0, 3)))
        klo = max(int((r[0] - period) / dt) - 3, 0)
        khi = min(int(r[-1] / dt) + 3, k)
        b = buf[klo : khi + 1]
        kk = np.arange(klo, khi + 1)
        # per-step velocities at mid-step times; the robot is at rest before t0
        if klo == 0:
            tm = np.concatenate([[0.0], (kk[1:] - 0.5) * dt])
            vxm = np.concatenate([[0.0], b[1:, VX]])
            vym = np.concatenate([[0.0], b[1:, VY]])
            wm = np.concatenate([[0.0], b[1:, W]])
        else:
            tm = (kk - 0.5) * dt
            vxm, vym, wm = b[:, VX], b[:, VY], b[:, W]
        ra = np.maximum(r - period, 0.0)
        ax = (np.interp(r, tm, vxm) - np.interp(ra, tm, vxm)) / period
        ay = (np.interp(r, tm, vym) - np.interp(ra, tm, vym)) / period
        for (rs, amp, dx, dy) in self.rings:
            tau = r - rs
            sel = (tau >= 0.0) & (tau <= cfg.ring_duration)
            if np.any(sel):
                ts = tau[sel]
                a = -amp * np.sin(2 * np.pi * cfg.ring_freq_hz * ts) * np.exp(-ts / cfg.ring_tau)
                ax[sel] += a * dx
                ay[sel] += a * dy
        th = np.interp(r, kk * dt, b[:, TH])
        c, s = np.cos(th), np.sin(th)
        e = self.errors
        nz = self._imu_noise.get(js)
        acc = np.empty((js.size, 3))
        sig = cfg.imu_acc_noise + cfg.imu_vibration * np.hypot(np.interp(r, tm, vxm), np.interp(r, tm, vym))
        acc[:, 0] = c * ax + s * ay + e.acc_bias_x + sig * nz[:, 0]
        acc[:, 1] = -s * ax + c * ay + e.acc_bias_y + sig * nz[:, 1]
        lx, ly = cfg.imu_lever_arm
        if lx != 0.0 or ly != 0.0:
            # off the centre: tangential (dw/dt x r) and centripetal (-w^2 r) acceleration, body frame
            wr = np.interp(r, tm, wm)
            alpha = (wr - np.interp(ra, tm, wm)) / period
            acc[:, 0] += -alpha * ly - wr * wr * lx
            acc[:, 1] += alpha * lx - wr * wr * ly
        acc[:, 2] = cfg.gravity + cfg.imu_acc_noise * nz[:, 2]
        gyro = np.empty((js.size, 3))
        gyro[:, 0] = cfg.imu_gyro_noise * nz[:, 3]
        gyro[:, 1] = cfg.imu_gyro_noise * nz[:, 4]
        gyro[:, 2] = np.interp(r, tm, wm) + e.gyro_bias + cfg.imu_gyro_noise * nz[:, 5]
        stamps = cfg.t0 + r
        if cfg.imu_time_offset != 0.0:
            stamps = stamps + cfg.imu_time_offset
        if cfg.imu_stamp_jitter > 0.0:
            stamps = stamps + cfg.imu_stamp_jitter * (2.0 * self._jitter().get(js)[:, 0] - 1.0)
        return ImuSeries(t=stamps, acc=acc, gyro=gyro)

    def _jitter(self) -> BlockNoise:
        """Uniform [0, 1) stamp-jitter draws per IMU sample (their own stream, made on first use)."""
        if self._stamp_noise is None:
            self._stamp_noise = BlockNoise(self._jitter_rng, 1, uniform=True)
        return self._stamp_noise

    def bumper_contacts(self, buf: np.ndarray, k: int, contacts: list[dict[str, Any]]) -> Contacts:
        """The true ``contacts`` as a bumper reports them: onset stamps (s), unit outward normal in
        ``base_link`` at the onset (the force direction), magnitude NaN (a bumper measures no force)."""
        if not contacts:
            return Contacts.empty("bumper")
        t = np.array([c["t"] for c in contacts])
        ks = np.clip(np.round((t - self.config.t0) / self.dt).astype(int), 0, k)
        th = buf[ks, TH]
        nx = np.array([c["nx"] for c in contacts])
        ny = np.array([c["ny"] for c in contacts])
        c, s = np.cos(th), np.sin(th)
        d = np.stack([c * nx + s * ny, -s * nx + c * ny], axis=1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return Contacts(t=t, direction=d, magnitude=np.full(t.size, np.nan), source="bumper")
