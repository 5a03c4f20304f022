"""The IMU gyro as a heading sensor: one integrator of its yaw rate (with the gap rule) and its white noise density.

Both the online smoother (:mod:`graphbounce.smoother.correction`, fed sample by sample) and the
filter baselines (:mod:`graphbounce.filters.common`, over a whole run at once) integrate the gyro
here, so the two follow the same rule: the heading increment of an odometry step ``[t0, t1]`` is
the trapezoidal integral of the yaw rate over it when the samples cover it, else (IMU data
missing) the caller keeps the wheels' increment. Covered: a sample within :data:`GYRO_MAX_GAP_S`
of both ends and no gap between samples longer than :data:`GYRO_MAX_GAP_S` overlapping the step
(a dropped link or a stalled driver would otherwise turn into heading error).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque

import numpy as np

from graphbounce.core.noise import white_scale
from graphbounce.core.types import FloatArray

#: s: a gap between gyro samples longer than this is missing data (IMU rates are >= 100 Hz); an
#: odometry step that overlaps one takes its heading from the wheels, not from an integral bridged
#: across the gap
GYRO_MAX_GAP_S = 0.1


def white_density(t: FloatArray, x: FloatArray) -> float:
    """White noise density (unit/sqrt(s)) of a sampled rate ``x(t)``: the robust scale of its second
    differences (:func:`graphbounce.core.noise.white_scale`) times sqrt of the median sample period.
    nan with < 30 finite second differences."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if len(x) < 32:
        return float("nan")
    if int(np.isfinite(x[1:-1] - 0.5 * (x[:-2] + x[2:])).sum()) < 30:
        return float("nan")
    dt = float(np.median(np.diff(t)))
    return float(white_scale(x) * np.sqrt(max(dt, 0.0)))


class GyroIntegrator:
    """Running trapezoidal integral of the IMU yaw rate (rad, arbitrary origin).

    Args:
        keep_s: samples older than ``t_keep - keep_s`` (see :meth:`add`) are dropped (s; ``math.inf``:
            keep every sample, for a whole run).
    """

    def __init__(self, keep_s: float = 5.0) -> None:
        self.keep_s = keep_s
        self.t: deque[float] = deque()  # sample stamps (s)
        self.integral: deque[float] = deque()  # integral at each stamp (rad)
        self.rate = 0.0  # latest yaw rate (rad/s)
        self.gaps: deque[tuple[float, float]] = deque()  # (from, to) s: sample gaps longer than GYRO_MAX_GAP_S

    def covers(self, t0: float, t1: float) -> bool:
        """Whether the samples cover ``[t0, t1]`` (s) without a gap longer than :data:`GYRO_MAX_GAP_S`."""
        if not self.t or self.t[-1] < t1 - GYRO_MAX_GAP_S or self.t[0] > t0 + GYRO_MAX_GAP_S:
            return False
        return not any(a < t1 and b > t0 for a, b in self.gaps)

    def add(self, t: float | FloatArray, wz: float | FloatArray, t_keep: float) -> None:
        """Yaw rates ``wz`` (rad/s, ``base_link`` z) at stamps ``t`` (s); non-finite and out-of-order
        samples are skipped; samples older than ``t_keep - keep_s`` s are dropped (two are always kept)."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        ww = np.atleast_1d(np.asarray(wz, dtype=float))
        for ti, wi in zip(tt.tolist(), ww.tolist()):
            if not (math.isfinite(ti) and math.isfinite(wi)):
                continue  # a NaN sample would poison the running integral for the rest of the run
            if self.t:
                t_prev = self.t[-1]
                if ti <= t_prev:
                    continue
                if ti - t_prev > GYRO_MAX_GAP_S:
                    self.gaps.append((t_prev, ti))
                self.integral.append(self.integral[-1] + 0.5 * (wi + self.rate) * (ti - t_prev))
            else:
                self.integral.append(0.0)
            self.t.append(ti)
            self.rate = wi
        while len(self.t) > 2 and self.t[1] < t_keep - self.keep_s:
            self.t.popleft()
            self.integral.popleft()
        while self.gaps and self.gaps[0][1] < self.t[0]:
            self.gaps.popleft()

    def at(self, t: float) -> float | None:
        """Integrated heading at ``t`` (rad); extrapolated with the last rate; None before any sample."""
        if not self.t:
            return None
        gt = self.t
        if t >= gt[-1]:
            return self.integral[-1] + self.rate * (t - gt[-1])
        if t <= gt[0]:
            return self.integral[0] - self.rate * (gt[0] - t)
        # np.interp's arithmetic on the bracketing pair, found by bisection on the deque (converting
        # the ~5 s of samples to arrays on every call made this quadratic-looking hot spot)
        j = bisect_right(gt, t) - 1
        x0, y0 = gt[j], self.integral[j]
        if x0 == t:
            return float(y0)
        y1 = self.integral[j + 1]
        return float((y1 - y0) / (gt[j + 1] - x0) * (t - x0) + y0)

    def increments(self, t: FloatArray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`at` and :meth:`covers` over the consecutive stamps ``t`` (N,) s at once.

        Returns:
            (dyaw, covered): (N-1,) ``at(t[k]) - at(t[k-1])`` (rad) and (N-1,) bool ``covers(t[k-1], t[k])``
            (dyaw is meaningless where not covered).
        """
        t = np.asarray(t, dtype=float)
        if t.size < 2 or not self.t:
            return np.zeros(max(t.size - 1, 0)), np.zeros(max(t.size - 1, 0), dtype=bool)
        ts = np.fromiter(self.t, float, len(self.t))
        ig = np.fromiter(self.integral, float, len(self.integral))
        g = np.interp(t, ts, ig)
        lo = t <= ts[0]
        g[lo] = ig[0] - self.rate * (ts[0] - t[lo])
        hi = t >= ts[-1]
        g[hi] = ig[-1] + self.rate * (t[hi] - ts[-1])
        t0, t1 = t[:-1], t[1:]
        covered = (ts[-1] >= t1 - GYRO_MAX_GAP_S) & (ts[0] <= t0 + GYRO_MAX_GAP_S)
        if self.gaps:
            a = np.array([p[0] for p in self.gaps])
            b = np.array([p[1] for p in self.gaps])
            j = np.searchsorted(b, t0, side="right")  # the first gap ending after t0 (gaps are disjoint, in order)
            covered &= ~((j < b.size) & (a[np.minimum(j, b.size - 1)] < t1))
        return np.diff(g), covered
