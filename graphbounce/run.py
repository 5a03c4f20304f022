"""A run: time-sorted numpy arrays read once from a bag (or made by the simulator).

Frames (REP-103/105): odometry poses are in ``odom`` (dead-reckoned, starting anywhere), twists
and IMU samples in ``base_link``; the initial pose and ground truth are in ``map``. Times are
absolute header stamps in seconds (float64; never assume a run starts at 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


@dataclass(frozen=True)
class OdomSeries:
    """Wheel odometry. t (N,) s; pose (N, 3) x, y, yaw in ``odom`` (m, rad); twist (N, 3) vx, vy (m/s), wz (rad/s) in ``base_link``."""

    t: np.ndarray
    pose: np.ndarray
    twist: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class ImuSeries:
    """IMU samples in ``base_link``. t (M,) s; acc (M, 3) m/s^2 (z includes gravity); gyro (M, 3) rad/s."""

    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class SensorBatch:
    """Odometry and IMU messages that arrived since the previous poll (time-sorted, absolute stamps).

    What a robot (real or simulated) hands the navigation loop and what ``Simulator.poll`` returns:
    ``odom`` in ``odom``/``base_link`` and ``imu`` in ``base_link``, as in a :class:`Run`.
    """

    odom: OdomSeries
    imu: ImuSeries


@dataclass(frozen=True)
class PoseSeries:
    """Poses in ``map``. t (K,) s; pose (K, 3) x, y, yaw (m, rad)."""

    t: np.ndarray
    pose: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class Contacts:
    """Contact events. t (K,) s; direction (K, 2) unit force direction in ``base_link`` (the outward
    normal of the obstacle, as the IMU measures it); magnitude (K,) peak XY acceleration (m/s^2);
    source: "imu", "bumper" or "truth"; direction_sigma: (K,) the detector's 1-sigma of each
    direction from the pulse's signal-to-noise ratio (rad), or None when the source has none."""

    t: np.ndarray
    direction: np.ndarray
    magnitude: np.ndarray
    source: str = "imu"
    direction_sigma: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def empty(source: str = "imu") -> "Contacts":
        """No contacts."""
        return Contacts(np.zeros(0), np.zeros((0, 2)), np.zeros(0), source)

    def select(self, rows: np.ndarray) -> "Contacts":
        """The contacts at ``rows`` (a boolean mask or integer indices, in that order), with their
        source and direction sigmas; a magnitude array not holding one value per contact becomes NaN."""
        t = np.asarray(self.t, float)[rows]
        mag = np.asarray(self.magnitude, float)
        mag = mag[rows] if mag.shape == np.shape(self.t) else np.full(t.shape, np.nan)
        sig = None if self.direction_sigma is None else np.asarray(self.direction_sigma, float)[rows]
        return Contacts(t, np.asarray(self.direction, float).reshape(-1, 2)[rows], mag, self.source, sig)

    def shifted(self, dt: float) -> "Contacts":
        """The same contacts with every stamp moved by ``dt`` (s)."""
        return replace(self, t=np.asarray(self.t, float) + float(dt))


@dataclass(frozen=True)
class Run:
    """Everything an estimator may use from one run, plus evaluation-only ground truth.

    Attributes:
        odom: wheel odometry (``odom`` frame).
        imu: IMU samples (``base_link``).
        initial_pose: (3,) known start pose in ``map`` (x, y, yaw), or None if unknown.
        initial_cov: (3, 3) covariance of ``initial_pose`` (m^2, rad^2), or None.
        ground_truth: poses in ``map`` for evaluation only (never used by estimators), or None.
        bumper: contacts reported by a bumper/hazard topic, or None.
        meta: the run's meta.json (scenario, seed, robot radius, true contacts), or {}.
        source: where the run came from (path), for messages.
        rejected: count of rejected messages per topic/reason, e.g. {"/imu: NaN field": 3}.
    """

    odom: OdomSeries
    imu: ImuSeries
    initial_pose: np.ndarray | None = None
    initial_cov: np.ndarray | None = None
    ground_truth: PoseSeries | None = None
    bumper: Contacts | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"
    rejected: dict[str, int] = field(default_factory=dict)

    @property
    def t0(self) -> float:
        """First odometry stamp (s)."""
        return float(self.odom.t[0])

    @property
    def duration(self) -> float:
        """Odometry span (s)."""
        return float(self.odom.t[-1] - self.odom.t[0])
