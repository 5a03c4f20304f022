"""The small robot interface the navigation loop talks to.

A real robot's drivers implement :class:`Robot` (send a body-frame velocity command, receive the
odometry and IMU messages that arrived since the last call); the simulator is one implementation
(:class:`SimulatedRobot`). Frames: odometry poses in ``odom``, twists and IMU in ``base_link``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class SensorBatch:
    """Messages received since the last call, time-sorted.

    Attributes:
        odom_t: (N,) s; odom_pose: (N, 3) x, y, yaw in ``odom``; odom_twist: (N, 3) vx, vy, wz in ``base_link``.
        imu_t: (M,) s; imu_acc: (M, 3) m/s^2; imu_gyro: (M, 3) rad/s (``base_link``).
    """

    odom_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    odom_pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    odom_twist: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    imu_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    imu_acc: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    imu_gyro: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


class Robot(Protocol):
    """What the loop needs from a robot."""

    def now(self) -> float:
        """Current robot time (s)."""
        ...

    def command(self, vx: float, vy: float, wz: float, duration: float) -> SensorBatch:
        """Hold body-frame velocity (m/s, m/s, rad/s) for ``duration`` s; return the messages received meanwhile."""
        ...
