"""Impact-pulse geometry on planar accelerometer samples (numpy only): the strongest same-direction lobe of a
pulse and a robust per-axis noise scale. Accelerations in ``base_link`` (m/s^2).
"""

from __future__ import annotations

import math

import numpy as np

MAD_TO_SIGMA = 1.4826  # the median absolute deviation of a Gaussian times this is its standard deviation


def strongest_lobe(acc: np.ndarray, lobe_fraction: float) -> tuple[np.ndarray, int, int]:
    """Strongest lobe of ``acc`` (n, 2): (vector sum, first index, last index)."""
    mag = np.hypot(acc[:, 0], acc[:, 1])
    floor = lobe_fraction * float(mag.max())
    best = np.zeros(2)
    best_n = -1.0
    best_ab = (0, 0)
    run = np.zeros(2)
    start = 0
    for i in range(acc.shape[0]):
        a = acc[i]
        if mag[i] < floor:
            run = np.zeros(2)
            continue
        if run @ a <= 0.0 and (run[0] != 0.0 or run[1] != 0.0):
            run = np.zeros(2)
        if run[0] == 0.0 and run[1] == 0.0:
            start = i
        run = run + a
        n = float(np.hypot(run[0], run[1]))
        if n > best_n:
            best_n = n
            best = run.copy()
            best_ab = (start, i)
    return best, best_ab[0], best_ab[1]


def robust_sigma_xy(v: np.ndarray) -> float:
    """MAD standard deviation of the rows of ``v`` (n, 2), combined over x and y."""
    d = np.abs(v - np.median(v, axis=0))
    mad = np.median(d, axis=0) * MAD_TO_SIGMA
    return float(math.sqrt(0.5 * (mad[0] ** 2 + mad[1] ** 2)))
