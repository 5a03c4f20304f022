"""Online calibration restarts: iSAM2 and fixed-lag leave a wrong calibration basin as batch does.

The run: a zoo robot (``random_robot(2)``: omni, 25 Hz odometry with 3.3x the default white noise,
a gyro with a 0.003 rad/s bias) on the depot map, seed 1. On it the incremental estimate follows a
calibration basin whose forward scale has the wrong sign; batch leaves it by its calibration
restarts. Without a restart online, iSAM2 ends 0.3-0.4 m off over the last 30 s with a covariance
of a few cm (NEES in the hundreds); with the online restarts (a contact moved the calibration by
two of its sigmas) it matches batch. A profile whose noise prior is wrong (the white odometry noise
10x too small) must not change that: the noise is measured and fitted from the run.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.core.noise import OdometryNoise
from graphbounce.evaluation import evaluate_estimate
from graphbounce.methods import localize
from graphbounce.sim import bundled_map_path
from graphbounce.sim.robots import random_robot
from graphbounce.sim.scenarios import TourConfig, run_scenario
from graphbounce.smoother.config import SmootherConfig

#: the 95 % band of one run's time-averaged 2-dof position NEES (the zoo script's band for one run)
BAND = (chi2.ppf(0.025, 2) / 1.0, chi2.ppf(0.975, 2) / 1.0)


@pytest.fixture(scope="module")
def zoo_run():
    run = run_scenario("bump-tour", 1, map_path=bundled_map_path("depot"), robot=random_robot(2),
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    dr = evaluate_estimate(localize(run, esdf, "odom", {}), run.ground_truth).stats["rmse"]
    return run, esdf, dr


def _solve(zoo_run, method: str, **cfg):
    run, esdf, dr = zoo_run
    est = localize(run, esdf, method, {"smoother": replace(SmootherConfig(), **cfg)})
    ev = evaluate_estimate(est, run.ground_truth)
    return est, ev.stats["rmse"] / dr, float(ev.nees["mean"])


def _truth_calibration(run) -> np.ndarray:
    """The calibration that undoes the simulator's odometry errors: forward scale, lateral scale
    (the wheels read ``1 + scale`` of the motion), the gyro's yaw-rate bias correction."""
    e = run.meta["odometry_errors"]
    return np.array([1.0 / (1.0 + e["wheel_scale"]) - 1.0, 1.0 / (1.0 + e["lateral_scale"]) - 1.0, -float(e["gyro_bias"])])


def _truth_vel_sigma(run) -> float:
    """The simulated white noise of the odometry's linear velocity per interval (m/s)."""
    return random_robot(2).sim_config().odom_vel_noise


def test_isam2_restarts_reach_batch_accuracy_and_consistency(zoo_run):
    run = zoo_run[0]
    batch, r_batch, _ = _solve(zoo_run, "batch")
    est, r, nees = _solve(zoo_run, "isam2")
    assert r < 0.05 and abs(r - r_batch) < 0.02, (r, r_batch)
    assert BAND[0] <= nees <= BAND[1], nees
    # the restart that did it: taken, at a contact that moved the calibration by > 1 sigma
    taken = [x for x in est.extras["online_restarts"] if x["taken"]]
    assert taken and taken[0]["move_sigmas"] > 1.0 and taken[0]["error_after"] < taken[0]["error_before"] - 10.0, est.extras["online_restarts"]
    # calibration against the truth (forward scale, gyro bias) and against batch
    c, cb, ct = np.asarray(est.extras["calibration"]), np.asarray(batch.extras["calibration"]), _truth_calibration(run)
    assert abs(c[0] - ct[0]) < 0.004 and abs(c[3] - ct[2]) < 3e-4, (c, ct)
    assert abs(c[0] - cb[0]) < 0.003 and abs(c[3] - cb[3]) < 2e-4, (c, cb)
    # the fitted noise level (as the simulator's white velocity noise per odometry interval): the
    # running estimate within a factor 1.5 of the truth and of batch's variance-component fit
    n, nb = est.extras["noise"], batch.extras["noise"]
    assert 1 / 1.5 < n["odom_vel_sigma"] / _truth_vel_sigma(run) < 1.5, (n, _truth_vel_sigma(run))
    assert 1 / 1.5 < n["odom_vel_sigma"] / nb["odom_vel_sigma"] < 1.5, (n, nb)


def test_without_online_restarts_isam2_is_over_confident(zoo_run):
    """The same run with the online restarts off: iSAM2 stays in the wrong basin (the check above fails)."""
    est, r, nees = _solve(zoo_run, "isam2", online_calib_restarts=0.0)
    assert r > 0.09 and nees > 5 * BAND[1], (r, nees)
    assert est.extras["online_restarts"] == []
    assert est.extras["calibration"][0] < 0.0  # the forward-scale correction of the wrong sign


def test_fixed_lag_window_restart(zoo_run):
    """Fixed-lag with ``online_restarts_window`` (off by default): the restart inside its window
    (with the window's marginal) reaches the same basin; by default fixed-lag restarts nothing."""
    est, r, nees = _solve(zoo_run, "fixed-lag", online_restarts_window=True)
    assert r < 0.06 and BAND[0] <= nees <= BAND[1], (r, nees)
    assert any(x["taken"] for x in est.extras["online_restarts"])
    off, r_off, nees_off = _solve(zoo_run, "fixed-lag")
    assert r_off > 0.09 and nees_off > 5 * BAND[1], (r_off, nees_off)
    assert off.extras["online_restarts"] == []


def test_wrong_noise_prior(zoo_run):
    """The profile's white odometry noise 10x too small (the calibrated noise prior): the noise is
    measured from the odometry and adapted at the contacts, and the restarts still find the basin."""
    wrong = OdometryNoise(xy_per_sqrt_m=0.0002, xy_per_sqrt_s=0.00004, yaw_per_sqrt_m=0.00008, yaw_per_sqrt_s=0.00004)
    batch, r_batch, _ = _solve(zoo_run, "batch", calibrated_noise=wrong)
    est, r, nees = _solve(zoo_run, "isam2", calibrated_noise=wrong)
    assert r < 0.05 and abs(r - r_batch) < 0.02, (r, r_batch)
    assert BAND[0] <= nees <= BAND[1], nees
    assert 1 / 1.5 < est.extras["noise"]["odom_vel_sigma"] / _truth_vel_sigma(zoo_run[0]) < 1.5, est.extras["noise"]
    _, r_off, nees_off = _solve(zoo_run, "isam2", calibrated_noise=wrong, online_calib_restarts=0.0)
    assert r_off > 0.09 and nees_off > 5 * BAND[1], (r_off, nees_off)


def test_online_calibration_restarts_are_off_in_the_navigation_loop_and_live_unless_asked() -> None:
    """The navigation loop and ``live`` force ``online_calib_restarts`` to 0 (their Monte Carlo and latency are measured
    without them) unless their own ``calibration_restarts`` switch is on; the smoother's own value then applies."""
    from graphbounce.live.config import LiveConfig
    from graphbounce.live.node import live_smoother_config
    from graphbounce.nav.config import NavConfig
    from graphbounce.nav.sim_robot import loop_smoother_config
    from graphbounce.smoother.config import SmootherConfig

    sc = SmootherConfig(online_calib_restarts=1.5)
    assert loop_smoother_config(sc, NavConfig()).online_calib_restarts == 0.0
    assert loop_smoother_config(sc, NavConfig(calibration_restarts=True)).online_calib_restarts == 1.5
    assert loop_smoother_config(sc, NavConfig()).detect_from_imu is False
    assert live_smoother_config(sc, LiveConfig()).online_calib_restarts == 0.0
    assert live_smoother_config(sc, LiveConfig(calibration_restarts=True)).online_calib_restarts == 1.5
    assert live_smoother_config(sc, LiveConfig()).detect_from_imu is False
    assert SmootherConfig().online_calib_restarts > 0  # offline isam2 keeps them
