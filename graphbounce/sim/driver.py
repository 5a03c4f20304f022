"""A scripted teleoperator on top of :class:`~graphbounce.sim.simulator.Simulator`.

Like the paper's operator who remote-controls the robot while watching it, the driver sees the
ground truth: it drives along waypoints, bumps walls on purpose (drive against the normal until
contact, rest, back off) and drives stretches close to walls. Commands are sent at
``control_rate_hz``. Omni drive translates holonomically while turning towards the travel
direction; diff drive turns on the spot and then drives forward with heading feedback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graphbounce.core.geometry import wrap_angle
from graphbounce.sim.simulator import Simulator


@dataclass(frozen=True)
class DriverConfig:
    """Teleoperator behaviour. Speeds m/s, rates rad/s, times s, distances m.

    Attributes:
        cruise_speed: speed between waypoints.
        bump_speed: approach speed into a wall.
        backoff_speed: reverse speed after a bump.
        backoff_distance: how far to back off after a bump.
        dwell: rest against the wall after a bump.
        yaw_rate: maximum commanded yaw rate.
        control_rate_hz: command rate.
        arrive_tol: waypoint tolerance.
        turn_gain: proportional gain (1/s) of turning on the spot near the target heading.
        approach_jitter: 1-sigma error (rad) of the operator's approach direction in a bump (the
            robot then slides along the frictionless wall a little).
    """

    cruise_speed: float = 0.3
    bump_speed: float = 0.3
    backoff_speed: float = 0.25
    backoff_distance: float = 0.35
    dwell: float = 0.4
    yaw_rate: float = 1.0
    control_rate_hz: float = 25.0
    arrive_tol: float = 0.03
    approach_jitter: float = 0.05
    turn_gain: float = 4.0


class Driver:
    """Drive a simulator with scripted manoeuvres (ground-truth feedback)."""

    def __init__(self, sim: Simulator, config: DriverConfig | None = None, rng: np.random.Generator | None = None) -> None:
        self.sim = sim
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.config = config or DriverConfig()
        self.dt = 1.0 / self.config.control_rate_hz
        self.missed_bumps = 0

    def _cmd_world(self, vx: float, vy: float, wz: float, dt: float | None = None) -> None:
        th = self.sim.pose[2]
        c, s = math.cos(th), math.sin(th)
        self.sim.step_command(c * vx + s * vy, -s * vx + c * vy, wz, dt or self.dt)

    def wait(self, seconds: float) -> None:
        """Command zero velocity for ``seconds``."""
        self.sim.stop(seconds)

    def turn_to(self, yaw: float, tol: float = 0.03, timeout: float = 15.0) -> None:
        """Turn on the spot to ``yaw`` (rad, map frame)."""
        cfg = self.config
        t_end = self.sim.t + timeout
        while self.sim.t < t_end:
            err = float(wrap_angle(yaw - self.sim.pose[2]))
            if abs(err) < tol and abs(self.sim.velocity[2]) < 0.1:
                break
            # braking-distance profile (reaches the target heading without overshoot), P near it
            alpha = 0.7 * self.sim.config.max_yaw_acc
            rate = min(cfg.yaw_rate, math.sqrt(2.0 * alpha * abs(err)), cfg.turn_gain * abs(err) + 0.05)
            self.sim.step_command(0.0, 0.0, math.copysign(rate, err), min(self.dt, 0.02))

    def goto(self, target: np.ndarray, speed: float | None = None, stop: bool = True, timeout: float = 120.0) -> None:
        """Drive to ``target`` (map frame, m) at ``speed``; decelerate to a stop there if ``stop``."""
        cfg = self.config
        v = speed or cfg.cruise_speed
        target = np.asarray(target, dtype=float)
        sim = self.sim
        amax = 0.8 * sim.config.max_lin_acc
        t_end = sim.t + timeout
        if sim.drive == "diff":
            delta = target - sim.pose[:2]
            if np.hypot(*delta) > cfg.arrive_tol:
                self.turn_to(math.atan2(delta[1], delta[0]), tol=0.05)
        while sim.t < t_end:
            p = sim.pose
            delta = target - p[:2]
            dist = float(np.hypot(*delta))
            if dist < (cfg.arrive_tol if stop else max(cfg.arrive_tol, v * self.dt * 2.0)):
                break
            sp = min(v, math.sqrt(2.0 * amax * dist) + 0.02, 3.0 * dist) if stop else v
            bearing = math.atan2(delta[1], delta[0])
            if sim.drive == "omni":
                err = float(wrap_angle(bearing - p[2]))
                wz = float(np.clip(1.5 * err, -0.5 * cfg.yaw_rate, 0.5 * cfg.yaw_rate)) if dist > 0.3 else 0.0
                self._cmd_world(sp * delta[0] / dist, sp * delta[1] / dist, wz)
            else:
                err = float(wrap_angle(bearing - p[2]))
                if abs(err) > 0.6 and dist > 0.1:
                    self.turn_to(bearing, tol=0.05)
                    continue
                fwd = sp * max(math.cos(err), 0.0) if dist > 0.05 else sp * math.cos(err)
                wz = float(np.clip(3.0 * err, -cfg.yaw_rate, cfg.yaw_rate)) if dist > 0.05 else 0.0
                sim.step_command(fwd, 0.0, wz, self.dt)
        if stop:
            self.wait(0.1)

    def follow(self, waypoints: list[np.ndarray], speed: float | None = None) -> None:
        """Drive through ``waypoints`` (the first is skipped if already there), stopping at the last."""
        for i, w in enumerate(waypoints):
            last = i == len(waypoints) - 1
            if i == 0 and np.hypot(*(np.asarray(w) - self.sim.pose[:2])) < 0.05:
                continue
            stop = last
            if not last and self.sim.drive == "diff":
                # a diff-drive robot stops (and turns on the spot) only where the path bends sharply
                a = np.asarray(w) - (np.asarray(waypoints[i - 1]) if i > 0 else self.sim.pose[:2])
                b = np.asarray(waypoints[i + 1]) - np.asarray(w)
                bend = abs(float(wrap_angle(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))))
                stop = bend > 0.6
            self.goto(w, speed, stop=stop)

    def bump(self, direction: np.ndarray, speed: float | None = None, max_distance: float = 3.0) -> bool:
        """Drive along ``direction`` (unit, map frame) until contact, rest, then back off.

        Returns:
            True if a contact happened within ``max_distance``.
        """
        cfg = self.config
        sim = self.sim
        v = speed or cfg.bump_speed
        u = np.asarray(direction, dtype=float)
        u = u / np.hypot(*u)
        if cfg.approach_jitter > 0:
            a = cfg.approach_jitter * float(self.rng.standard_normal())
            u = np.array([math.cos(a) * u[0] - math.sin(a) * u[1], math.sin(a) * u[0] + math.cos(a) * u[1]])
        if sim.drive == "diff":
            self.turn_to(math.atan2(u[1], u[0]), tol=0.02)
        start = sim.pose[:2].copy()
        n0 = len(sim.contacts)
        hit = False
        step = 0.02  # check for contact every 20 ms so the push after contact is short
        while np.hypot(*(sim.pose[:2] - start)) < max_distance:
            if sim.drive == "omni":
                self._cmd_world(v * u[0], v * u[1], 0.0, step)
            else:
                err = float(wrap_angle(math.atan2(u[1], u[0]) - sim.pose[2]))
                sim.step_command(v, 0.0, 2.0 * err, step)
            if len(sim.contacts) > n0 or sim.contact_now:
                hit = True
                break
        self.wait(cfg.dwell)
        if not hit:
            self.missed_bumps += 1
        back_start = sim.pose[:2].copy()
        t_end = sim.t + 10.0
        while np.hypot(*(sim.pose[:2] - back_start)) < cfg.backoff_distance and sim.t < t_end:
            if sim.drive == "omni":
                self._cmd_world(-cfg.backoff_speed * u[0], -cfg.backoff_speed * u[1], 0.0)
            else:
                sim.step_command(-cfg.backoff_speed, 0.0, 0.0, self.dt)
        self.wait(0.15)
        return hit
