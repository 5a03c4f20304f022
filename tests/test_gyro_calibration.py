"""The calibration prior when the IMU gyro replaces the odometry heading (``heading_source="wheels"``)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import ConfigError
from graphbounce.evaluation import evaluate_estimate
from graphbounce.methods import localize
from graphbounce.sim import bundled_map_path, default_map_path
from graphbounce.sim.robots import PROFILES
from graphbounce.sim.scenarios import TourConfig, run_scenario
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C


def test_gyro_fusion_takes_the_gyro_calibration_prior() -> None:
    """Fused gyro: the yaw-rate scale and bias sigmas are ``gyro_calib_sigmas``; otherwise ``calib_sigmas``."""
    base = SmootherConfig(calib_sigmas=(0.03, 0.04, 0.05, 0.006), gyro_calib_sigmas=(0.007, 0.002))
    assert base.calibration_prior_sigmas().tolist() == [0.03, 0.04, 0.05, 0.006]  # auto: not fused until decided
    odo = SmootherConfig(heading_source="gyro", calib_sigmas=(0.03, 0.04, 0.05, 0.006))
    assert odo.calibration_prior_sigmas().tolist() == [0.03, 0.04, 0.05, 0.006]
    fused = SmootherConfig(heading_source="wheels", calib_sigmas=(0.03, 0.04, 0.05, 0.006), gyro_calib_sigmas=(0.007, 0.002))
    assert fused.calibration_prior_sigmas().tolist() == [0.03, 0.04, 0.007, 0.002]
    with pytest.raises(ConfigError, match="gyro_calib_sigmas"):
        SmootherConfig(gyro_calib_sigmas=(0.01,))
    with pytest.raises(ConfigError, match="gyro_calib_sigmas"):
        SmootherConfig(gyro_calib_sigmas=(0.01, -0.004))


def test_graph_prior_uses_the_gyro_sigmas() -> None:
    """The C(0) prior factor of a fused-gyro graph whitens the yaw-rate scale with the gyro's sigma."""
    from graphbounce.smoother.graph import KeyframeGraph

    cfg = SmootherConfig(heading_source="wheels", gyro_calib_sigmas=(0.01, 0.004))
    kg = KeyframeGraph(build_esdf(load_map(default_map_path())), cfg, np.zeros(3), np.diag([1e-4, 1e-4, 1e-4]))
    prior = [f for f in kg.prior_factors(True) if C(0) in f.keys()][0]
    v = gtsam.Values()
    v.insert(C(0), np.array([0.0, 0.0, 0.02, 0.0]))  # a 2 % yaw scale: 2 sigma of the gyro's prior
    assert prior.error(v) == pytest.approx(0.5 * 2.0**2)


@pytest.mark.slow
def test_default_robot_depot_seed1_first_contact_does_not_run_the_calibration_away() -> None:
    """default profile (gyro-fused odometry, its white yaw noise 6x the IMU gyro's, so the gyro is fused),
    depot, seed 1: with the wheel odometry's 3 % yaw-scale prior on the stiff gyro heading the first
    contact rotated the trajectory through the yaw scale, the calibration ran away and 4 of 6
    contacts were gated out (isam2 2.5 x dead reckoning); with the gyro's prior all 6 are used."""
    run = run_scenario("bump-tour", 1, map_path=bundled_map_path("depot"), robot=PROFILES["default"],
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    dr = evaluate_estimate(localize(run, esdf, "odom", {"seed": 1}), run.ground_truth).stats["rmse"]
    est = localize(run, esdf, "isam2", {"seed": 1})
    assert est.extras["heading_source"] == "wheels"  # the fused-gyro path is the one under test
    assert est.contacts_used == est.contacts_detected == 6
    assert evaluate_estimate(est, run.ground_truth).stats["rmse"] < 0.05 * dr
    yaw_scale, bias = est.extras["calibration"][2:]
    true_bias = float(run.meta["odometry_errors"]["gyro_bias"])
    assert abs(yaw_scale) < 0.01  # the simulated IMU gyro has no scale error
    assert bias == pytest.approx(-true_bias, abs=0.001)  # the calibration removes the gyro's bias


def test_standstill_bias_is_fused_with_the_bias_prior() -> None:
    """heading_config fuses a measured gyro bias (mean, sigma) with the prior (gyro_bias, last
    gyro_calib_sigmas) by inverse variances; the calibration prior mean is minus the fused bias
    (a corrected yaw step is dyaw (1 + c2) + c3 dt), only when the gyro is fused."""
    from graphbounce.smoother.localize import heading_config

    cfg = SmootherConfig(gyro_calib_sigmas=(0.01, 0.004))
    fused = heading_config(cfg, "wheels", None, (0.003, 0.001))
    w0, w1 = 1 / 0.004**2, 1 / 0.001**2
    assert fused.gyro_bias == pytest.approx(w1 * 0.003 / (w0 + w1))
    assert fused.gyro_calib_sigmas[1] == pytest.approx((w0 + w1) ** -0.5)
    assert fused.calibration_prior_mean().tolist() == pytest.approx([0.0, 0.0, 0.0, -fused.gyro_bias])
    assert heading_config(cfg, "gyro", None, (0.003, 0.001)).calibration_prior_mean().tolist() == [0.0] * 4
    off = heading_config(SmootherConfig(gyro_bias_standstill=False), "wheels", None, (0.003, 0.001))
    assert off.gyro_bias == 0.0


def test_gyro_bias_is_subtracted_without_the_calibration_variable() -> None:
    """A robot standing still for 10 s, wheel heading, gyro reading a 0.004 rad/s bias: without the
    calibration variable the configured ``gyro_bias`` is removed from the fused heading (the
    corrected yaw stays ~0; with ``gyro_bias`` 0 it drifts by bias x time); with calibration the
    corrector integrates the raw gyro and the C(0) prior mean carries the bias."""
    from graphbounce.smoother.correction import OdometryCorrector

    b = 0.004
    t_imu = np.arange(0.0, 10.0, 0.005)
    yaw = {}
    for calib, gb in ((False, b), (False, 0.0), (True, b)):
        odo = OdometryCorrector(SmootherConfig(heading_source="wheels", calibration=calib, gyro_bias=gb), fuse_gyro=True)
        odo.gyro.add(t_imu, np.full(t_imu.size, b), 0.0)
        odo.reset(0.0, np.zeros(3), np.zeros(3))
        for t in np.arange(0.02, 9.99, 0.02):
            corr, _, _ = odo.correct(float(t), np.zeros(3))
        yaw[(calib, gb)] = float(corr[2])
        elapsed = float(odo.t_last)
    assert abs(yaw[(False, b)]) < 1e-9, yaw
    assert yaw[(False, 0.0)] == pytest.approx(b * elapsed, rel=1e-6)
    assert yaw[(True, b)] == pytest.approx(b * elapsed, rel=1e-6)


def test_standstill_bias_lowers_the_heading_error_without_calibration() -> None:
    """omni-large (wheel-encoder heading, the gyro fused), depot, seed 1, no contacts and no
    calibration variable: the bias measured at standstill (gyro minus the wheels' yaw rate) is
    subtracted from the fused gyro, and the heading error is well below that of the raw gyro."""
    from graphbounce.smoother.localize import localize_run

    run = run_scenario("bump-tour", 1, map_path=bundled_map_path("depot"), robot=PROFILES["omni-large"],
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    true_bias = float(run.meta["odometry_errors"]["gyro_bias"])
    err = {}
    for st in (True, False):
        cfg = SmootherConfig(heading_source="wheels", calibration=False, gyro_bias_standstill=st)
        est = localize_run(run, esdf, "isam2", cfg, contacts="none", covariance=False)
        err[st] = evaluate_estimate(est, run.ground_truth).heading["rmse"]
        if st:
            gb = est.extras["heading_evidence"]["gyro_bias"]
            sb = gb["standstill"]
            assert not gb["odometry_shares_bias"] and abs(sb["bias"] - true_bias) < 2.5 * sb["sigma"], (gb, true_bias)
            assert abs(gb["bias"] - true_bias) < 2.5 * gb["sigma"], (gb, true_bias)
    assert err[True] < 0.6 * err[False], err
