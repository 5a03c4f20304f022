"""Corrected wheel odometry for the online smoother: gyro heading fusion and impact windows.

:class:`OdometryCorrector` turns each raw odometry pose (``odom`` frame) into the corrected pose
the between factors integrate: with the gyro fused, the heading increment of each step is the
gyro's integral over it (:class:`graphbounce.core.gyro.GyroIntegrator`, the filters' integrator
too, with its gap rule); during an impact window after a contact, the step's motion into the
obstacle (along the contact's force direction, which the wheels report while slipping against
it) is removed and returned as extra variance for the preintegrator; a pulse window before a
pulse-end contact removes only the wheels' motion into the obstacle beyond the robot's true
travel while the pulse stopped it (:meth:`OdometryCorrector.start_pulse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graphbounce.core.gyro import GyroIntegrator
from graphbounce.core.impact import CLOSE_STEPS, SlipTail, slip_step, window_expired
from graphbounce.smoother.config import SmootherConfig


def _compose3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`graphbounce.core.geometry.compose` of two single poses (3,), in scalar arithmetic (called per odometry message)."""
    ax, ay, at = float(a[0]), float(a[1]), float(a[2])
    bx, by, bt = float(b[0]), float(b[1]), float(b[2])
    c, s = math.cos(at), math.sin(at)
    return np.array([ax + c * bx - s * by, ay + s * bx + c * by, (at + bt + math.pi) % (2.0 * math.pi) - math.pi])


def _between3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`graphbounce.core.geometry.between` of two single poses (3,), in scalar arithmetic."""
    ax, ay, at = float(a[0]), float(a[1]), float(a[2])
    c, s = math.cos(at), math.sin(at)
    dx, dy = float(b[0]) - ax, float(b[1]) - ay
    return np.array([c * dx + s * dy, -s * dx + c * dy, (float(b[2]) - at + math.pi) % (2.0 * math.pi) - math.pi])


#: the fewest odometry steps whose mean speed into the surface closes an "auto" impact window
IMPACT_CLOSE_STEPS = CLOSE_STEPS


@dataclass
class _ImpactWindow:
    t0: float
    f: np.ndarray  # base_link force direction at t0
    yaw0: float  # corrected odom yaw at t0
    tail: SlipTail  # the "auto" closing rule's recent steps
    removed: float = 0.0
    allow: float = 0.0  # m of motion into the obstacle still real (a pulse window's travel budget)
    speed: float = 0.0  # m/s: the true speed into the obstacle at t0 (a pulse window)
    hold_until: float | None = None  # a pulse window: lasts until this stamp (s), then closes unless a contact's window takes over
    first: bool = True  # no step corrected yet


class OdometryCorrector:
    """The corrected odometry stream (see the module docstring).

    Args:
        config: :class:`SmootherConfig` (``impact_window``, ``impact_window_mode``, ``impact_slip_speed``).
        fuse_gyro: take each step's heading increment from the gyro.

    Attributes:
        raw_last, corr_last: (3,) the latest raw and corrected odom-frame poses (None before the first).
        t_last: their stamp (s).
        windows: every closed impact window as (start s, end s, removed m).
    """

    def __init__(self, config: SmootherConfig, fuse_gyro: bool) -> None:
        self.cfg = config
        self.fuse_gyro = fuse_gyro
        self.gyro = GyroIntegrator()
        self.raw_last: np.ndarray | None = None
        self.corr_last: np.ndarray | None = None
        self.t_last = 0.0
        self.windows: list[tuple[float, float, float]] = []
        self._impact: _ImpactWindow | None = None

    def reset(self, t: float, raw: np.ndarray, corr: np.ndarray) -> None:
        """Set the latest raw and corrected poses (3,) and their stamp ``t`` (s)."""
        self.raw_last, self.corr_last, self.t_last = raw, corr, t

    def correct(self, t: float, raw: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float] | None]:
        """The corrected pose (3,) for raw odometry ``raw`` at ``t`` (s), and the step's impact
        variance (m^2) and direction (body frame) for the preintegrator (0, None outside a window)."""
        assert self.raw_last is not None and self.corr_last is not None
        step = _between3(self.raw_last, raw)
        if self.fuse_gyro and self.gyro.covers(self.t_last, t):  # else (IMU data missing): the wheels' heading step
            g1, g0 = self.gyro.at(t), self.gyro.at(self.t_last)
            if g1 is not None and g0 is not None:
                # without the calibration variable the configured bias is removed here; with it, the
                # calibration's yaw-rate bias term (prior mean -gyro_bias) removes it
                step[2] = g1 - g0 - (0.0 if self.cfg.calibration else self.cfg.gyro_bias * (t - self.t_last))
        var, ndir = 0.0, None
        imp = self._impact
        c = self.cfg
        if imp is not None and imp.hold_until is not None and t > imp.hold_until + 1e-9:
            self.close_impact(self.t_last)  # a pulse window no contact window took over
            imp = None
        if imp is not None and t > imp.t0:
            if window_expired(t, imp.t0, c.impact_window):
                self.close_impact(self.t_last)
            else:
                dt = t - self.t_last
                if imp.first and imp.speed > 0.0:  # the part of the first step before t0 was real motion
                    imp.allow += imp.speed * max(imp.t0 - self.t_last, 0.0)
                imp.first = False
                inward, fx, fy = slip_step(step, imp.f, float(self.corr_last[2] - imp.yaw0), imp.allow)
                kept = min(max(inward, 0.0), imp.allow)
                imp.allow -= kept
                if inward > kept:
                    var, ndir = (inward - kept) ** 2, (fx, fy)
                    imp.removed += inward - kept
                if imp.hold_until is None and c.impact_window_mode == "auto" and dt > 0 and imp.tail.ended(dt, inward):
                    self.close_impact(t)
        corr = _compose3(self.corr_last, step)
        self.raw_last, self.corr_last, self.t_last = np.asarray(raw, float).copy(), corr, t
        return corr, var, ndir

    def start_impact(self, t: float, f: np.ndarray, yaw0: float) -> None:
        """Open an impact window at ``t`` (s) for force direction ``f`` (2,, base_link) at corrected yaw ``yaw0`` (rad).

        An open pulse window (:meth:`start_pulse`) ending at about ``t`` is taken over: what it
        removed is carried into this window's record."""
        if self.cfg.impact_window <= 0:
            return
        prev = self._impact
        carried = 0.0
        if prev is not None and prev.hold_until is not None and t <= prev.hold_until + 1e-9:
            carried, self._impact = prev.removed, None
        self.close_impact(t)
        tail = SlipTail(self.cfg.impact_close_span, self.cfg.impact_slip_speed, IMPACT_CLOSE_STEPS)
        self._impact = _ImpactWindow(t0=t, f=np.asarray(f, float).copy(), yaw0=yaw0, tail=tail, removed=carried)

    def start_pulse(self, t0: float, t1: float, f: np.ndarray, yaw0: float, travel: float, speed: float) -> None:
        """Open a pulse window over ``[t0, t1]`` (s): the robot truly moved ``travel`` m into the
        obstacle while the pulse stopped it from ``speed`` m/s (:func:`graphbounce.core.impact.pulse_travel`);
        the wheels' motion into it beyond that (the approach speed kept through the pulse) is
        removed. It closes at ``t1`` unless the contact's window (:meth:`start_impact`) takes over.
        ``f``: (2,) base_link force direction; ``yaw0``: corrected yaw at ``t0`` (rad)."""
        if self.cfg.impact_window <= 0 or not (math.isfinite(travel) and math.isfinite(speed)) or t1 <= t0:
            return
        self.close_impact(t0)
        tail = SlipTail(self.cfg.impact_close_span, self.cfg.impact_slip_speed, IMPACT_CLOSE_STEPS)
        self._impact = _ImpactWindow(t0=t0, f=np.asarray(f, float).copy(), yaw0=yaw0, tail=tail, allow=max(travel, 0.0),
                                     speed=max(speed, 0.0), hold_until=t1)

    def close_impact(self, t: float) -> None:
        """Close the open impact window (if any) at ``t`` (s)."""
        imp = self._impact
        if imp is not None:
            self.windows.append((imp.t0, t, imp.removed))
        self._impact = None
