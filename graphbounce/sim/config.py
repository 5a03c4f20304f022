"""Typed, frozen configuration of the blind-robot simulator (rates, dynamics, contacts, sensor errors).

Every stochastic quantity is drawn from the ``numpy.random.Generator`` handed to the simulator;
this module only holds the parameters. Defaults are the ones the paper-localization scenario is
calibrated with (its dead-reckoning error over seeds is in the README's "Simulator" section).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from graphbounce.errors import ConfigError
from graphbounce.sim.impacts import IMPACT_SHAPES


@dataclass(frozen=True)
class SimConfig:
    """Simulator parameters. Units: s, m, rad, Hz; accelerations in m/s^2.

    Rates:
        physics_rate_hz: ground-truth integration rate (>= 500; a multiple of ``odom_rate_hz`` and ``gt_rate_hz``).
        odom_rate_hz: wheel-odometry message rate (nav_msgs/Odometry).
        imu_rate_hz: IMU sample rate (200-1000).
        gt_rate_hz: ground-truth pose rate in the output run.
        t0: absolute stamp of the first sample (s since the epoch; never 0).

    Dynamics (the wheels track the commanded body twist with bounded acceleration):
        max_lin_acc: linear acceleration limit of the drive (m/s^2).
        max_yaw_acc: yaw acceleration limit (rad/s^2).

    Contacts (frictionless along the surface, as the paper assumes; no penetration):
        stop_time: time for the normal velocity to go to zero at an impact (s); half-sine
            deceleration pulse, peak ``pi/2 * v_n / stop_time`` along the outward normal.
        impact_shape: the pulse's shape (:data:`graphbounce.sim.impacts.IMPACT_SHAPES`):
            ``half-sine`` (default), ``triangular``, ``sawtooth``, ``two-stage`` (bumper then
            chassis) or ``spring-damper`` (bounces back off the wall with ``restitution``).
        restitution: rebound speed over approach speed of a ``spring-damper`` impact (0-1).
        ring_ratio: amplitude of the decaying chassis ringing after the pulse, relative to the pulse peak.
        ring_freq_hz: ringing frequency (Hz).
        ring_tau: ringing decay time constant (s).
        ring_duration: ringing length (s) (the 20-40 ms tail of the paper's Fig. 5).
        ring_angle_sigma: 1-sigma angle (rad) of the ringing direction about the normal (per contact).
        wall_friction: Coulomb friction coefficient between bumper and surface during an impact
            (0: frictionless, the paper's assumption; > 0 tilts the force of an oblique impact away
            from the normal by up to atan(mu)).
        wheel_slip: if True the wheels keep turning briefly after an impact (odometry reports motion
            that did not happen).
        slip_time: length of the slip (s).
        slip_mode: "decaying" (the wheels' normal speed decays linearly to 0 over ``slip_time``) or
            "full" (the wheels keep their speed into the obstacle, at most the impact speed, until
            ``slip_time`` ends).
        contact_release: ESDF value (m) above which a resting contact ends.

    Odometry errors (per-run constants drawn once, plus white noise per odometry interval):
        wheel_scale_sigma: 1-sigma forward wheel scale error (fraction).
        lateral_scale_sigma: 1-sigma lateral (mecanum) scale error (fraction; omni drive only).
        yaw_scale_sigma: 1-sigma yaw-rate scale error of the odometry heading (fraction).
        scale_error_limit: the drawn scale errors are clipped to +-this (fraction; inf: no clipping).
        heading_source: where the odometry yaw rate comes from: "gyro-fused" (the gyro, with its
            bias and the yaw scale error) or "wheels" (wheel speeds: yaw scale error and white
            noise, no gyro bias).
        gyro_bias_sigma: 1-sigma gyro z bias (rad/s) of the IMU, shared by a gyro-fused odometry heading.
        odom_vel_noise: white noise of the reported linear velocity per odometry interval (m/s).
        odom_yaw_rate_noise: white noise of the odometry yaw rate per odometry interval (rad/s).
        odom_start: pose of the robot in the ``odom`` frame at t0 (x, y, yaw).

    IMU (base_link, z up; specific force, so z reads +gravity at rest):
        imu_acc_noise: white accelerometer noise per sample (m/s^2).
        imu_vibration: extra white XY accelerometer noise per m/s of speed (m/s^2 per m/s): rolling
            vibration (mecanum rollers, floor), e.g. 0.21 m/s^2 at 0.35 m/s.
        imu_acc_bias_sigma: 1-sigma per-run accelerometer bias in x and y (m/s^2).
        imu_gyro_noise: white gyro noise per sample (rad/s).
        gravity: m/s^2.
        imu_time_offset: constant offset of the IMU stamps against the true time and the odometry
            (s; > 0: the IMU stamps are late).
        imu_stamp_jitter: white jitter of the IMU stamps (s, uniform in +-this; at most 0.45 of the
            IMU period, so the stamps stay in order).
        imu_lever_arm: position (x, y) of the IMU in ``base_link`` (m): off the centre the IMU also
            sees the centripetal (-w^2 r) and tangential (dw/dt x r) accelerations of turning.

    Start:
        initial_sigma_xy, initial_sigma_yaw: the 1-sigma of the known start reported as ``initial_cov``
            (the reported ``initial_pose`` is the true start).
    """

    physics_rate_hz: float = 1000.0
    odom_rate_hz: float = 50.0
    imu_rate_hz: float = 400.0
    gt_rate_hz: float = 100.0
    t0: float = 1.7e9

    max_lin_acc: float = 1.0
    max_yaw_acc: float = 3.0

    stop_time: float = 0.02
    ring_ratio: float = 0.5
    ring_freq_hz: float = 70.0
    ring_tau: float = 0.008
    ring_duration: float = 0.035
    ring_angle_sigma: float = 0.35
    wall_friction: float = 0.0
    wheel_slip: bool = True
    slip_time: float = 0.06
    slip_mode: str = "decaying"
    contact_release: float = 0.002
    impact_shape: str = "half-sine"
    restitution: float = 0.0

    wheel_scale_sigma: float = 0.015
    lateral_scale_sigma: float = 0.026
    yaw_scale_sigma: float = 0.013
    scale_error_limit: float = math.inf
    heading_source: str = "gyro-fused"
    gyro_bias_sigma: float = 0.002
    odom_vel_noise: float = 0.013
    odom_yaw_rate_noise: float = 0.0064
    odom_start: tuple[float, float, float] = (0.0, 0.0, 0.0)

    imu_acc_noise: float = 0.15
    imu_vibration: float = 0.6
    imu_acc_bias_sigma: float = 0.03
    imu_gyro_noise: float = 0.003
    gravity: float = 9.80665
    imu_time_offset: float = 0.0
    imu_stamp_jitter: float = 0.0
    imu_lever_arm: tuple[float, float] = (0.0, 0.0)

    initial_sigma_xy: float = 0.02
    initial_sigma_yaw: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v) and not (f.name == "scale_error_limit" and v > 0):
                raise ConfigError(f"SimConfig.{f.name} must be finite, got {v}")
        if self.physics_rate_hz < 500:
            raise ConfigError(f"SimConfig.physics_rate_hz must be >= 500 Hz, got {self.physics_rate_hz}")
        for name in ("odom_rate_hz", "gt_rate_hz"):
            r = self.physics_rate_hz / getattr(self, name) if getattr(self, name) > 0 else 0.5
            if getattr(self, name) <= 0 or abs(r - round(r)) > 1e-6:
                raise ConfigError(f"SimConfig.{name} must divide physics_rate_hz ({self.physics_rate_hz}), got {getattr(self, name)}")
        if not (50.0 <= self.imu_rate_hz <= self.physics_rate_hz):
            raise ConfigError(f"SimConfig.imu_rate_hz must be in [50, physics_rate_hz], got {self.imu_rate_hz}")
        if self.t0 <= 0:
            raise ConfigError(f"SimConfig.t0 must be an absolute stamp > 0 s, got {self.t0}")
        positive = ("max_lin_acc", "max_yaw_acc", "stop_time", "ring_freq_hz", "ring_tau", "slip_time")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"SimConfig.{name} must be > 0, got {getattr(self, name)}")
        nonneg = (
            "ring_ratio", "ring_duration", "wall_friction", "ring_angle_sigma", "contact_release", "wheel_scale_sigma",
            "lateral_scale_sigma", "yaw_scale_sigma", "gyro_bias_sigma", "odom_vel_noise",
            "odom_yaw_rate_noise", "imu_acc_noise", "imu_vibration", "imu_acc_bias_sigma", "imu_gyro_noise",
            "initial_sigma_xy", "initial_sigma_yaw",
        )
        for name in nonneg:
            if getattr(self, name) < 0:
                raise ConfigError(f"SimConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.slip_mode not in ("decaying", "full"):
            raise ConfigError(f"SimConfig.slip_mode must be 'decaying' or 'full', got {self.slip_mode!r}")
        if self.heading_source not in ("gyro-fused", "wheels"):
            raise ConfigError(f"SimConfig.heading_source must be 'gyro-fused' or 'wheels', got {self.heading_source!r}")
        if not (self.scale_error_limit > 0):
            raise ConfigError(f"SimConfig.scale_error_limit must be > 0 (inf: no clipping), got {self.scale_error_limit}")
        if self.impact_shape not in IMPACT_SHAPES:
            raise ConfigError(f"SimConfig.impact_shape must be one of {list(IMPACT_SHAPES)}, got {self.impact_shape!r}")
        if not (0.0 <= self.restitution <= 1.0):
            raise ConfigError(f"SimConfig.restitution must be in [0, 1], got {self.restitution}")
        if not (0.0 <= self.imu_stamp_jitter <= 0.45 / self.imu_rate_hz):
            raise ConfigError(f"SimConfig.imu_stamp_jitter must be in [0, 0.45 / imu_rate_hz] s, got {self.imu_stamp_jitter}")
        if abs(self.imu_time_offset) > 1.0:
            raise ConfigError(f"SimConfig.imu_time_offset must be within +-1 s, got {self.imu_time_offset}")
        if len(self.imu_lever_arm) != 2 or not all(math.isfinite(float(v)) for v in self.imu_lever_arm):
            raise ConfigError(f"SimConfig.imu_lever_arm must be a finite (x, y) in m, got {self.imu_lever_arm!r}")
        if len(self.odom_start) != 3:
            raise ConfigError(f"SimConfig.odom_start must be (x, y, yaw), got {self.odom_start!r}")

    def scaled_odometry_noise(self, factor: float) -> "SimConfig":
        """A copy with every odometry error sigma (scale, bias, white noise) multiplied by ``factor``."""
        return replace(
            self,
            wheel_scale_sigma=self.wheel_scale_sigma * factor,
            lateral_scale_sigma=self.lateral_scale_sigma * factor,
            yaw_scale_sigma=self.yaw_scale_sigma * factor,
            gyro_bias_sigma=self.gyro_bias_sigma * factor,
            odom_vel_noise=self.odom_vel_noise * factor,
            odom_yaw_rate_noise=self.odom_yaw_rate_noise * factor,
        )

    def noiseless(self) -> "SimConfig":
        """A copy without any sensor error (for tests of the physics)."""
        return replace(
            self.scaled_odometry_noise(0.0), imu_acc_noise=0.0, imu_vibration=0.0, imu_acc_bias_sigma=0.0, imu_gyro_noise=0.0, ring_angle_sigma=0.0
        )
