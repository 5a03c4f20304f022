"""The common result of every localization method: a trajectory in ``map`` with optional covariance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Estimate:
    """A localization result.

    Attributes:
        method: method name (odom, ekf, pf, batch, isam2, fixed-lag).
        t: (N,) stamps (s), the run's own.
        pose: (N, 3) x, y, yaw in ``map`` (m, rad). Position-only methods carry odometry's heading.
        cov: (N, 2, 2) position covariance in ``map`` (m^2), or None.
        yaw_var: (N,) heading variance (rad^2), or None.
        keyframes: number of keyframes / graph nodes (0 for filters).
        contacts_detected: contacts found in the run.
        contacts_used: contacts that entered the estimate.
        runtime_s: wall time of localization alone (s).
        extras: method-specific data for logging (e.g. PF particle snapshots, keyframe stamps).
    """

    method: str
    t: np.ndarray
    pose: np.ndarray
    cov: np.ndarray | None = None
    yaw_var: np.ndarray | None = None
    keyframes: int = 0
    contacts_detected: int = 0
    contacts_used: int = 0
    runtime_s: float = 0.0
    extras: dict[str, Any] = field(default_factory=dict)
