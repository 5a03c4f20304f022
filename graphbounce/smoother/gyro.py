"""The heading source and the gyro bias for the smoother: :mod:`graphbounce.core.heading` owns both
(one decision for smoother, filters and live); the names are re-exported here for the smoother's callers."""

from __future__ import annotations

from graphbounce.core.gyro import white_density
from graphbounce.core.heading import (GyroBias, HeadingDecision, HeadingSource, StandstillBias, decide_heading, detect_heading_source,
                                      gyro_bias, odometry_shares_gyro_bias, standstill_gyro_bias)

__all__ = ["GyroBias", "HeadingDecision", "HeadingSource", "StandstillBias", "decide_heading", "detect_heading_source", "gyro_bias",
           "odometry_shares_gyro_bias", "standstill_gyro_bias", "white_density"]
