"""Impact windows that do not depend on the map: the IMU's stop test, the pulse's travel budget and
a full-slip robot whose contacts are all over the hypothesis-cost gate."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.impact import PULSE_LEAD_S, SlipTail, pulse_travel, stop_confirmed
from graphbounce.core.maps import load_map
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.correction import OdometryCorrector


def _half_sine_imu(speed: float, length: float, rate: float = 500.0, noise: float = 0.05, seed: int = 0,
                   f: tuple[float, float] = (0.6, 0.8)) -> tuple[np.ndarray, np.ndarray, float, float]:
    """IMU samples (t, acc_xy) of a robot stopped from ``speed`` m/s by a half-sine pulse of
    ``length`` s along the unit force direction ``f`` starting at t = 1 s, with white noise and a
    constant 0.1 m/s^2 bias; returns the detector's onset stamp (a quarter into the pulse) and the end."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 2.0, 1.0 / rate)
    a = np.where((t >= 1.0) & (t <= 1.0 + length), 0.5 * math.pi * speed / length * np.sin(math.pi * (t - 1.0) / length), 0.0)
    acc = np.outer(a, f) + 0.1 + noise * rng.standard_normal((t.size, 2))
    return t, acc, 1.0 + 0.25 * length, 1.0 + length


def test_pulse_travel_of_a_half_sine_stop():
    """A half-sine pulse stopping the robot from V: the velocity change is V (3 %) and the travel
    from the span's start to the pulse's end is V x (lead before the pulse) + V T / 2 (5 %): the
    wheels kept at V would report V T, twice the pulse's share."""
    v, length = 0.25, 0.06
    t, acc, t_on, t_end = _half_sine_imu(v, length)
    t0, travel, dv = pulse_travel(t, acc, t_on, t_end, np.array([0.6, 0.8]))
    assert t0 == pytest.approx(t_on - PULSE_LEAD_S)
    assert dv == pytest.approx(v, rel=0.03)
    assert travel == pytest.approx(v * (1.0 - t0) + v * length / 2, rel=0.05)
    # along the perpendicular direction nothing happened
    _, _, dv_perp = pulse_travel(t, acc, t_on, t_end, np.array([0.8, -0.6]))
    assert abs(dv_perp) < 0.03 * v


def test_stop_confirmed_needs_the_imu_to_see_the_stop():
    """Stopped: the velocity change is at least half the approach speed; a vibration (no net
    velocity change) or missing data is no stop."""
    assert stop_confirmed(0.2, 0.24)
    assert stop_confirmed(0.13, 0.24)
    assert not stop_confirmed(0.11, 0.24)
    assert not stop_confirmed(0.2, 0.0)
    assert not stop_confirmed(math.nan, 0.2)
    t, acc, t_on, t_end = _half_sine_imu(0.0, 0.05, noise=0.3, seed=4)  # noise only
    assert not stop_confirmed(pulse_travel(t, acc, t_on, t_end, np.array([0.6, 0.8]))[2], 0.2)


def _pulse_corrector(wheel_speed_profile, rate: float = 100.0) -> tuple[float, float, float]:
    """A corrector with a pulse window over [t0, t1] (speed 0.25 m/s, half-sine of 60 ms starting at
    t0 + 0.03 s) fed odometry moving along -x (into a wall whose force direction is +x) with speed
    ``wheel_speed_profile(t)``; returns (removed m, reported m, true travel m)."""
    v, length = 0.25, 0.06
    t0, p0 = 0.975, 1.0  # the window opens between two odometry stamps; the pulse starts at 1.0 s
    t1 = p0 + length
    true_travel = v * (p0 - t0) + v * length / 2
    oc = OdometryCorrector(SmootherConfig(), fuse_gyro=False)
    ts = np.arange(0.9, t1 + 1e-9, 1.0 / rate)
    x = 0.0
    oc.reset(float(ts[0]), np.zeros(3), np.zeros(3))
    opened = False
    for a, b in zip(ts[:-1], ts[1:]):
        if not opened and b > t0:
            oc.start_pulse(t0, t1, np.array([1.0, 0.0]), 0.0, true_travel, v)
            opened = True
        sub = np.linspace(a, b, 41)
        x -= float(np.trapezoid([wheel_speed_profile(s) for s in sub], sub))
        oc.correct(float(b), np.array([x, 0.0, 0.0]))
    sub = np.linspace(t0, t1, 801)
    reported = float(np.trapezoid([wheel_speed_profile(s) for s in sub], sub))  # the wheels' motion into the wall over the window
    oc.close_impact(t1)
    removed = oc.windows[-1][2]
    return removed, reported, true_travel


def test_pulse_window_removes_only_what_the_wheels_overreport():
    """Wheels that keep the approach speed through the pulse (full slip) report 2x the pulse's share
    of the travel; the pulse window removes the excess (within 10 %). Wheels that decelerate with
    the robot report the true travel: the window removes (almost) nothing."""
    v, length = 0.25, 0.06

    def slipping(s: float) -> float:
        return v

    def tracking(s: float) -> float:
        if s < 1.0:
            return v
        u = min((s - 1.0) / length, 1.0)
        return v * 0.5 * (1.0 + math.cos(math.pi * u))  # the half-sine pulse's velocity

    removed, reported, travel = _pulse_corrector(slipping)
    assert removed == pytest.approx(reported - travel, rel=0.1), (removed, reported, travel)
    assert removed > 0.006
    removed, reported, travel = _pulse_corrector(tracking)
    assert removed < 0.0005, (removed, reported, travel)


def test_tail_split_remainder_does_not_close_the_window():
    """The first steps decide only once they cover half the close span: a 1 ms remainder of a step
    split at the contact's stamp that reads outward (as on omni-large warehouse 0) does not close a
    window whose wheels then slip at 0.2 m/s; a quiet first 20 ms still closes it (false detection)."""
    tail = SlipTail(0.06, 0.03)
    assert not tail.ended(0.001, -0.0005)
    assert not any(tail.ended(0.01, 0.002) for _ in range(5))
    quiet = SlipTail(0.06, 0.03)
    assert [quiet.ended(0.01, 0.0) for _ in range(3)] == [False, False, True]
    slow = SlipTail(0.06, 0.03)  # one 50 ms step (20 Hz odometry) decides at once
    assert slow.ended(0.05, 0.0)


@pytest.fixture(scope="module")
def full_slip_run():
    """A random-1-like robot (diff drive, 100 Hz odometry and IMU, 0.19 s of full wheel slip at
    each impact) bumping three walls of the depot map."""
    from graphbounce.sim import bundled_map_path
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    robot = replace(random_robot(1), name="random-1")
    run = run_scenario("bump-tour", 0, map_path=bundled_map_path("depot"), robot=robot,
                       tour=TourConfig(bumps=3, close_passes=0, radius=4.0))
    return run, build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))


def _normal_errors(run, est) -> np.ndarray:
    """Estimate - truth along each true contact's wall normal 1 s after the robot came to rest (m)."""
    gt = run.ground_truth
    out = []
    for c in run.meta["contacts"]:
        tq = c["t_rest"] + 1.0
        e = np.array([np.interp(tq, est.t, est.pose[:, i]) - np.interp(tq, gt.t, gt.pose[:, i]) for i in (0, 1)])
        out.append(float(e @ np.array([c["nx"], c["ny"]])))
    return np.array(out)


def _rmse(run, est) -> float:
    gt = run.ground_truth
    xy = np.column_stack([np.interp(est.t, gt.t, gt.pose[:, i]) for i in (0, 1)])
    return float(np.sqrt(np.mean(np.sum((est.pose[:, :2] - xy) ** 2, axis=1))))


def test_full_slip_contacts_over_the_cost_gate_get_their_windows(full_slip_run):
    """Every contact over the hypothesis-cost gate (``impact_max_cost=0``: none passes it) still
    opens its window because the IMU saw the robot stop; 1 s after each impact the error along the
    wall normal is under 3 mm (without windows the slip leaves 8-23 mm), and the run's RMSE is
    under 0.6 x the RMSE without windows (a long-slip profile is more accurate with windows); the
    normal factor's sigma is fixed in both so that only the windows differ."""
    from graphbounce.smoother.localize import localize_run

    run, esdf = full_slip_run
    n = len(run.meta["contacts"])
    assert n == 3
    fixed = SmootherConfig(contact_normal_model="fixed")  # the normal factor's sigma fixed: only the windows differ
    est = localize_run(run, esdf, "isam2", replace(fixed, impact_max_cost=0.0), covariance=False)
    off = localize_run(run, esdf, "isam2", replace(fixed, impact_window=0.0), covariance=False)
    wins = est.extras["impact_windows"]
    assert len(wins) == n and all(w["removed_m"] > 0.008 for w in wins), wins
    assert off.extras["impact_windows"] == []
    e_on, e_off = _normal_errors(run, est), _normal_errors(run, off)
    assert np.max(np.abs(e_on)) < 0.003, e_on
    assert np.min(np.abs(e_off)) > 0.008, e_off
    assert _rmse(run, est) < 0.6 * _rmse(run, off), (_rmse(run, est), _rmse(run, off))
