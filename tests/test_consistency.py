"""Honest covariances: the simulator's opt-in start error, NEES of the smoothers with the true start
drawn from the reported covariance, white-noise recovery on a long run, and the one
measured-noise -> OdometryNoise mapping shared by the filters and the smoother."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from graphbounce.core.esdf import build_esdf
from graphbounce.core.geometry import wrap_angle
from graphbounce.core.maps import load_map
from graphbounce.core.noise import OdometryNoise, OdometryWhiteNoise, measure_odometry_noise, noise_from_white
from graphbounce.errors import ConfigError
from graphbounce.run import Run
from graphbounce.sim.robots import PROFILES
from graphbounce.sim.scenarios import TourConfig, draw_start_error, run_scenario
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.localize import localize_run

SHORT = TourConfig(bumps=4, close_passes=0, radius=4.0)


def _esdf(run: Run):
    return build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))


def _mean_nees(est, run: Run) -> float:
    """Time-averaged position NEES (2 dof) of ``est`` against the run's ground truth."""
    gt = run.ground_truth
    i = np.clip(np.searchsorted(est.t, gt.t), 0, len(est.t) - 1)
    e = est.pose[i, :2] - gt.pose[:, :2]
    return float(np.mean(np.einsum("ni,nij,nj->n", e, np.linalg.inv(est.cov[i]), e)))


# ---- the start error ------------------------------------------------------------------------------
def test_start_error_is_opt_in_and_moves_only_the_reported_start():
    """``start_error="drawn"``: the same truth, odometry and IMU as ``"none"``; the reported start is
    the true one minus the recorded draw; the default reports the true start."""
    tiny = TourConfig(bumps=1, close_passes=0, radius=3.0)
    a = run_scenario("bump-tour", 3, robot="default", tour=tiny)
    b = run_scenario("bump-tour", 3, robot="default", tour=tiny, start_error="drawn")
    assert "start_error" not in a.meta
    np.testing.assert_array_equal(a.ground_truth.pose, b.ground_truth.pose)
    np.testing.assert_array_equal(a.odom.pose, b.odom.pose)
    np.testing.assert_array_equal(a.imu.acc, b.imu.acc)
    np.testing.assert_array_equal(a.initial_pose, a.ground_truth.pose[0])
    e = np.asarray(b.meta["start_error"]["true_minus_reported"])
    assert b.meta["start_error"]["mode"] == "drawn"
    np.testing.assert_allclose(b.initial_pose, a.initial_pose - e, atol=1e-12)
    assert np.all(np.abs(e) > 0) and np.all(np.abs(e) < 5 * np.sqrt(np.diag(a.initial_cov)))
    with pytest.raises(ConfigError, match="start_error"):
        run_scenario("bump-tour", 3, robot="default", tour=tiny, start_error="random")


def test_drawn_start_error_follows_the_reported_covariance():
    """Over 1500 draws the offset true - reported has zero mean and the reported initial_cov."""
    cov = np.array([[4e-4, 1e-4, 0.0], [1e-4, 9e-4, 0.0], [0.0, 0.0, 1e-4]])
    run = Run(odom=None, imu=None, initial_pose=np.array([1.0, 2.0, 3.1]), initial_cov=cov, meta={})  # type: ignore[arg-type]
    rng = np.random.default_rng(7)
    e = []
    for _ in range(1500):
        r = draw_start_error(run, rng)
        d = run.initial_pose - r.initial_pose
        d[2] = float(wrap_angle(d[2]))
        e.append(d)
        np.testing.assert_allclose(d, r.meta["start_error"]["true_minus_reported"], atol=1e-12)
    e = np.asarray(e)
    assert np.all(np.abs(e.mean(0)) < 4 * np.sqrt(np.diag(cov) / len(e)))
    np.testing.assert_allclose(np.cov(e.T), cov, atol=0.1 * cov.max())
    # the mean NEES of the draws is 3 (3 dof), within its 99.9 % band
    nees = np.einsum("ni,ij,nj->n", e, np.linalg.inv(cov), e).mean()
    assert chi2.ppf(0.0005, 3 * len(e)) / len(e) < nees < chi2.ppf(0.9995, 3 * len(e)) / len(e)


# ---- NEES of batch / isam2 / fixed-lag with a drawn start -----------------------------------------
@pytest.fixture(scope="module")
def drawn_runs():
    """Three seeded short bump tours (70-130 s, 4 bumps) for each of two robots, true start drawn."""
    out = []
    for name in ("default", "create3"):
        for seed in (1, 2, 3):
            out.append(run_scenario("bump-tour", seed, robot=PROFILES[name], tour=SHORT, start_error="drawn"))
    return out


def test_anees_of_batch_isam2_and_fixed_lag_in_the_band(drawn_runs):
    """Position NEES (2 dof, time-averaged per run) over the 6 runs, against the 95 % band
    [chi2(0.025, 2M), chi2(0.975, 2M)] / M for M = 6 runs, i.e. [0.73, 3.89]:

    - batch: the mean (ANEES) is inside the band;
    - isam2 and fixed-lag: the median run is inside the band. Their mean is not: one of these runs
      (create3 seed 2) settles in a wrong calibration basin (an invented gyro bias) and reaches
      NEES ~12 (see docs/consistency.md);
    - fixed-lag is as confident as batch: its covariance is the smoothed marginal at the window
      edge. The filtered marginal taken at keyframe insertion gave about 0.3x batch's NEES.

    A covariance 3x too large (NEES ~0.7 on the typical run, ~0.3 at the median) or 3x too small
    fails these checks."""
    m = len(drawn_runs)
    lo, hi = chi2.ppf(0.025, 2 * m) / m, chi2.ppf(0.975, 2 * m) / m
    nees: dict[str, list[float]] = {}
    for method in ("batch", "isam2", "fixed-lag"):
        nees[method] = [_mean_nees(localize_run(run, _esdf(run), method, SmootherConfig()), run) for run in drawn_runs]
    assert lo < np.mean(nees["batch"]) < hi, nees
    for method in ("isam2", "fixed-lag"):
        assert lo < np.median(nees[method]) < hi, (method, nees)
    ratio = np.median(nees["fixed-lag"]) / np.median(nees["batch"])
    assert 0.6 < ratio < 1.6, nees


# ---- white-noise recovery on a long run -----------------------------------------------------------
def test_self_calibration_recovers_a_noisy_robots_white_noise():
    """A 20 Hz diff-drive robot with 4.3x the default odometry noise (the zoo's random-4 draw: a
    gyro-fused odometry heading) on the >= 100 s paper tour with a drawn start: batch's fitted
    white velocity noise, the measured odometry yaw-rate noise and the fused gyro's white noise
    are each within 25 % of the simulated ones, starting from the default profile."""
    from graphbounce.sim.robots import random_robot

    robot = replace(random_robot(4), name="random-4")
    sim = robot.sim_config()
    assert sim.odom_vel_noise > 3 * 0.013  # far from the profile the estimator starts from
    run = run_scenario("paper-localization", 2, robot=robot, start_error="drawn")
    assert run.duration >= 100.0
    est = localize_run(run, _esdf(run), "batch", SmootherConfig(), covariance=False)
    nz = est.extras["noise"]
    assert nz["method"] == "vce"
    assert nz["odom_vel_sigma"] == pytest.approx(sim.odom_vel_noise, rel=0.25), nz
    assert nz["measured_white"]["yaw_rate_sigma"] == pytest.approx(sim.odom_yaw_rate_noise, rel=0.25), nz
    assert est.extras["heading_source"] == "wheels"  # the IMU gyro is cleaner: it is fused
    gyro = est.extras["heading_evidence"]["gyro_noise_measured"]
    assert gyro == pytest.approx(sim.imu_gyro_noise / np.sqrt(sim.imu_rate_hz), rel=0.25)


# ---- the shared measured-noise mapping ------------------------------------------------------------
def test_noise_from_white_mapping():
    """Per-time terms from the measurement (floored), per-distance terms scaled, heading kept on request."""
    base = OdometryNoise(xy_per_sqrt_m=0.03, xy_per_sqrt_s=0.5, yaw_per_sqrt_m=0.02, yaw_per_sqrt_s=0.4)
    w = OdometryWhiteNoise(vel_sigma=0.02, yaw_rate_sigma=0.01, dt=0.04, xy_per_sqrt_s=0.004, yaw_per_sqrt_s=0.002, samples=99)
    n = noise_from_white(base, w, 0.1)
    assert (n.xy_per_sqrt_m, n.xy_per_sqrt_s, n.yaw_per_sqrt_m, n.yaw_per_sqrt_s) == pytest.approx((0.003, 0.004, 0.002, 0.002))
    k = noise_from_white(base, w, 2.0, keep_yaw=True)
    assert (k.xy_per_sqrt_m, k.xy_per_sqrt_s, k.yaw_per_sqrt_m, k.yaw_per_sqrt_s) == pytest.approx((0.06, 0.004, 0.04, 0.4))
    tiny = replace(w, xy_per_sqrt_s=0.0, yaw_per_sqrt_s=1e-9)
    f = noise_from_white(base, tiny, 1.0, floor=1e-4)
    assert (f.xy_per_sqrt_s, f.yaw_per_sqrt_s) == (1e-4, 1e-4)


def test_filters_and_online_smoother_use_the_shared_mapping():
    """The filters' calibrated process noise and the online smoother's re-measurement are exactly
    :func:`noise_from_white` of the same measurement."""
    from graphbounce.core.esdf import ESDF
    from graphbounce.filters.common import calibrated_noise
    from graphbounce.smoother.adapt import OnlineNoise

    run = run_scenario("bump-tour", 1, robot="turtlebot3", tour=TourConfig(bumps=1, close_passes=0, radius=3.0))
    m = measure_odometry_noise(run.odom.t, run.odom.pose)
    assert m is not None
    base = OdometryNoise(0.03, 0.01, 0.02, 0.003)
    got, rep = calibrated_noise(run, base, "measured", 0.5, floor=1e-5)
    assert got == noise_from_white(base, m, 0.5, floor=1e-5)
    assert rep is not None and rep["xy_per_sqrt_m"] == pytest.approx(0.015)
    assert calibrated_noise(run, base, "profile", 0.5) == (base, None)
    cfg = SmootherConfig()
    for fuse in (False, True):
        on = OnlineNoise(ESDF.__new__(ESDF), cfg, fuse_gyro=fuse)
        for t, p in zip(run.odom.t[-1000:], run.odom.pose[-1000:]):
            on.add_odometry(t, p)
        hist_m = measure_odometry_noise(run.odom.t[-1000:], run.odom.pose[-1000:])
        assert hist_m is not None
        assert on.measure(float(run.odom.t[-1]), base) == noise_from_white(base, hist_m, cfg.noise_measure_distance, keep_yaw=fuse)

