"""Impact windows: wheel odometry that keeps moving into an obstacle after a contact is slip.

After a contact the robot cannot move further into the obstacle, so an odometry increment's
component into it (against the contact's force direction) is phantom motion of wheels slipping
against the surface. One implementation serves every estimator: the online smoother applies
:func:`slip_step` and :class:`SlipTail` per odometry message
(``graphbounce.smoother.correction.OdometryCorrector``), the filters run the same rules over a
whole recorded run with :func:`remove_slip`.

Where the two differ (by design): the online smoother splits the odometry increment that contains
a contact at the contact's stamp and corrects only the part after it, while :func:`remove_slip`
corrects that whole increment; the online smoother opens a window only for a contact the IMU saw
stop the robot (:func:`stop_confirmed` on :func:`pulse_travel`'s velocity change) or whose best hypothesis is
plausible (``SmootherConfig.impact_max_cost``), and measures the heading change from its
gyro-corrected heading; on a recorded run the online smoother also corrects the odometry during
the impact pulse before a pulse-end contact (:func:`pulse_travel`: only the wheels' motion into
the obstacle beyond the IMU-integrated travel is removed), which :func:`remove_slip` does not; the
filters use :func:`remove_slip`'s default averaging span (0.06 s, ``SmootherConfig.impact_close_span``'s default).

Frames: ``f`` is the unit force direction in ``base_link`` at the window's start (pointing away
from the obstacle); an increment ``(dx, dy, dyaw)`` is expressed in the body frame at its start;
``rel_yaw`` is the heading change (rad) from the window's start to the increment's start.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from graphbounce.core.types import FloatArray

#: the window modes: "auto" ends when the slip tail is slower than the slip speed (:class:`SlipTail`), "fixed" lasts the whole window
WINDOW_MODES = ("auto", "fixed")


def slip_step(step: np.ndarray, f: np.ndarray, rel_yaw: float, keep: float = 0.0) -> tuple[float, float, float]:
    """Remove the motion into the obstacle from one odometry increment, in place.

    Args:
        step: (3,) increment (dx, dy m in the body frame at its start; dyaw rad); its (dx, dy) lose
            their component against the force direction beyond ``keep`` when that component points
            into the obstacle.
        f: (2,) unit force direction in ``base_link`` at the window's start.
        rel_yaw: heading change from the window's start to the increment's start (rad).
        keep: motion into the obstacle that is real (m, >= 0; e.g. the robot's travel while an
            impact pulse decelerates it, :func:`pulse_travel`): only the excess is removed.

    Returns:
        (inward, fx, fy): the motion into the obstacle the increment reported (m; what exceeds
        ``keep`` is removed when > 0) and the force direction in the increment's frame.
    """
    cr, sr = math.cos(rel_yaw), math.sin(rel_yaw)
    fx, fy = cr * f[0] + sr * f[1], -sr * f[0] + cr * f[1]
    inward = -(step[0] * fx + step[1] * fy)
    if inward > keep:
        step[0] += (inward - keep) * fx
        step[1] += (inward - keep) * fy
    return inward, fx, fy


def window_expired(t: float, t0: float, window: float) -> bool:
    """Whether an odometry stamp ``t`` (s) lies beyond a window of ``window`` s opened at ``t0``."""
    return t - t0 > window + 1e-9


#: a contact stopped the robot when the IMU's velocity change along the force direction over the
#: pulse is at least this fraction of the wheels' approach speed (a perfectly plastic impact gives
#: 1, an elastic one up to 2; a vibration or a false detection while driving gives ~0)
STOP_FRACTION = 0.5

#: s: the pulse integral starts this long before the contact's onset stamp (the detector's onset
#: is where the pulse crosses a fraction of its peak) and its baseline is the median over the
#: ``PULSE_BASELINE_S`` before that
PULSE_LEAD_S = 0.03
PULSE_BASELINE_S = 0.3


def _pulse_dv(t: FloatArray, acc_xy: FloatArray, t_on: float, t_end: float, f: FloatArray) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (n,) over ``[t_on - PULSE_LEAD_S, t_end]`` (the first sample at or after ``t_end``
    closes it) and the velocity change (m/s) along ``f`` accumulated up to each: the trapezoidal
    integral of ``acc . f`` minus its median over the ``PULSE_BASELINE_S`` before; empty with
    fewer than 2 samples."""
    t = np.asarray(t, dtype=float)
    fd = np.asarray(f, dtype=float)[:2]
    a0, a1, b = np.searchsorted(t, [t_on - PULSE_LEAD_S - PULSE_BASELINE_S, t_on - PULSE_LEAD_S, t_end], side="left")
    b = min(int(b) + 1, t.size)  # the first sample at or after the end closes the span
    if b - a1 < 2:
        return np.zeros(0), np.zeros(0)
    proj = np.asarray(acc_xy, dtype=float)[a0:b, :2] @ fd
    base = float(np.median(proj[: a1 - a0])) if a1 - a0 >= 3 else 0.0
    p = proj[a1 - a0 :] - base
    ts = t[a1:b]
    return ts, np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(ts))])


def pulse_travel(t: FloatArray, acc_xy: FloatArray, t_on: float, t_end: float, f: FloatArray) -> tuple[float, float, float]:
    """How far the robot truly moved into the obstacle while one impact pulse stopped it.

    The robot's speed into the obstacle at ``t_on - PULSE_LEAD_S`` is taken as the pulse's whole
    velocity change ``V`` (it ends the pulse at rest against the surface); its speed at each IMU
    stamp is then ``max(V - dv(t), 0)`` and the travel is its integral. Wheels that keep turning
    at the approach speed through the pulse report about twice that for a half-sine pulse.

    Args:
        t: (M,) IMU stamps (s, increasing); acc_xy: (M, 2) specific force in ``base_link`` (m/s^2).
        t_on: the contact's onset stamp (s); t_end: the pulse's end (s, >= ``t_on``).
        f: (2,) unit force direction in ``base_link`` (pointing away from the obstacle).

    Returns:
        (t_start s, travel m, V m/s): the span's start ``t_on - PULSE_LEAD_S``, the travel over
        ``[t_start, t_end]`` and ``V``; travel and V NaN with fewer than 2 samples.
    """
    ts, dv = _pulse_dv(t, acc_xy, t_on, t_end, f)
    t_start = float(t_on - PULSE_LEAD_S)
    if not dv.size:
        return t_start, math.nan, math.nan
    v = np.maximum(float(dv[-1]) - dv, 0.0)
    travel = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(ts))) + float(v[0]) * max(float(ts[0]) - t_start, 0.0)
    return t_start, travel, float(dv[-1])


def stop_confirmed(impulse: float, approach: float, fraction: float = STOP_FRACTION) -> bool:
    """Whether a contact stopped the robot: the IMU's velocity change along the force direction
    ``impulse`` (m/s, :func:`pulse_travel`'s ``V``) is at least ``fraction`` of the wheels' ``approach``
    speed into the obstacle (m/s) before it. After such a contact any wheel motion into the
    obstacle is slip, whatever the map says about the contact; False when either is not finite."""
    if not (math.isfinite(impulse) and math.isfinite(approach)) or approach <= 0.0:
        return False
    return impulse >= fraction * approach


#: the fewest odometry steps the "auto" mode averages over before one span is reached
CLOSE_STEPS = 3


class SlipTail:
    """The "auto" rule that closes an impact window: the wheels stopped slipping when the mean signed
    speed into the surface over the last ``span`` s of the window (at least ``min_steps`` odometry
    steps once that many exist) is below ``slip_speed`` (m/s). The window's first steps close it as
    soon as they cover half a span with no slip (e.g. a false detection; one odometry step at
    <= 33 Hz); before that nothing closes it: at 100 Hz a noisy odometry's single step, or the short
    remainder of a step split at the contact's stamp, falls under the threshold by chance while the
    wheels still turn into the wall."""

    def __init__(self, span: float, slip_speed: float, min_steps: int = CLOSE_STEPS) -> None:
        self.span, self.slip_speed, self.min_steps = float(span), float(slip_speed), int(min_steps)
        self._recent: deque[tuple[float, float]] = deque()
        self._covered = 0.0

    def ended(self, dt: float, inward: float) -> bool:
        """Add one step (``dt`` s, ``inward`` m signed into the surface); whether the window closes."""
        rec = self._recent
        rec.append((dt, inward))
        self._covered += dt
        if self._covered < 0.5 * self.span - 1e-9:
            return False
        while len(rec) > self.min_steps and sum(d for d, _ in rec) - rec[0][0] >= self.span - 1e-9:
            rec.popleft()
        return sum(i for _, i in rec) / sum(d for d, _ in rec) < self.slip_speed


@dataclass(frozen=True)
class SlipRemoval:
    """The odometry of a run with each impact window's slip removed (:func:`remove_slip`).

    Attributes:
        delta: (N, 3) increments (delta[k] from step k-1 to k, body frame at step k-1).
        var: (N,) variance of the removed motion per increment (m^2, ``inward^2``; 0 outside windows).
        normal: (N, 2) force direction in each increment's frame where ``var > 0`` (else 0).
        changed: number of increments changed.
        windows: (start s, end s, removed m) of each window.
    """

    delta: np.ndarray
    var: np.ndarray
    normal: np.ndarray
    changed: int
    windows: list[tuple[float, float, float]]


def remove_slip(t: FloatArray, delta: FloatArray, yaw: FloatArray, contact_t: FloatArray, contact_dir: FloatArray,
                window: float, mode: str = "auto", slip_speed: float = 0.03, close_span: float = 0.06) -> SlipRemoval:
    """The impact windows of a whole run, by the rules of :func:`slip_step` and :class:`SlipTail`.

    A window opens at each contact time and covers the increments ending after it (the first one
    is the increment that contains the contact); it closes when the next stamp lies beyond
    ``window`` s, when the slip tail is slower into the obstacle than ``slip_speed`` (``"auto"``) or at the
    next contact (which opens its own window).

    Args:
        t: (N,) odometry stamps (s, increasing).
        delta: (N, 3) increments (delta[0] unused).
        yaw: (N,) odometry heading at each stamp (rad), to carry the force direction through the
            robot's rotation during a window.
        contact_t: (K,) contact stamps (s); contact_dir: (K, 2) unit force directions in ``base_link``.
        window: the longest window (s; 0 disables).
        mode: "auto" or "fixed" (:data:`WINDOW_MODES`).
        slip_speed: the "auto" mode's speed (m/s).
        close_span: the "auto" mode's averaging span (s; :class:`SlipTail`).

    Returns:
        :class:`SlipRemoval`.
    """
    t = np.asarray(t, dtype=float)
    out = np.array(delta, dtype=float, copy=True)
    n = out.shape[0]
    var = np.zeros(n)
    normal = np.zeros((n, 2))
    windows: list[tuple[float, float, float]] = []
    tc = np.asarray(contact_t, dtype=float).reshape(-1)
    fd = np.asarray(contact_dir, dtype=float).reshape(-1, 2)
    if window <= 0 or tc.size == 0 or n < 2:
        return SlipRemoval(out, var, normal, 0, windows)
    order = np.argsort(tc, kind="stable")
    tc, fd = tc[order], fd[order]
    yaw_l = np.asarray(yaw, dtype=float).tolist()
    t_l = t.tolist()
    changed = 0
    for i in range(tc.size):
        t0 = float(tc[i])
        t_next = float(tc[i + 1]) if i + 1 < tc.size else math.inf
        j = int(np.searchsorted(t, t0, side="right"))  # first stamp after the contact
        if j < 1:
            j = 1
        yaw0 = yaw_l[j - 1]
        removed = 0.0
        tail = SlipTail(close_span, slip_speed)
        t_close = t_l[j - 1] if j - 1 < n else t0
        while j < n:
            tj = t_l[j]
            if window_expired(tj, t0, window) or tj > t_next:
                break
            step = out[j]
            inward, fx, fy = slip_step(step, fd[i], yaw_l[j - 1] - yaw0)
            if inward > 0.0:
                var[j] += inward * inward
                normal[j] = (fx, fy)
                removed += inward
                changed += 1
            t_close = tj
            dt = tj - t_l[j - 1]
            if mode == "auto" and dt > 0 and tail.ended(dt, inward):
                break
            j += 1
        windows.append((t0, t_close, removed))
    return SlipRemoval(out, var, normal, changed, windows)
