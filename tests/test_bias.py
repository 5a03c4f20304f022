"""The gyro bias and the odometry calibration: calibration restarts of the batch solve, and the one
owner of the heading-source decision and the gyro bias (smoother, filters and live call it)."""

from __future__ import annotations

import inspect
from dataclasses import replace

import gtsam
import numpy as np
import pytest

from graphbounce.core import heading as core_heading
from graphbounce.core.esdf import build_esdf
from graphbounce.core.geometry import compose
from graphbounce.core.heading import decide_heading
from graphbounce.core.maps import load_map
from graphbounce.evaluation import evaluate_estimate
from graphbounce.methods import localize
from graphbounce.run import OdomSeries
from graphbounce.sim import bundled_map_path, default_map_path
from graphbounce.sim.robots import PROFILES, random_robot
from graphbounce.sim.scenarios import TourConfig, run_scenario
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C, X

TOUR = TourConfig(bumps=6, close_passes=2, radius=5.0)  # scripts/eval_zoo.py's bump tour


def _zoo(robot, map_path, seed: int):
    run = run_scenario("bump-tour", seed, map_path=map_path, robot=robot, tour=TOUR)
    return run, build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))


def test_calibration_restarts_leave_the_wrong_minimum(random3_warehouse0) -> None:
    """With the restarts (default 2 posterior sigmas) the batch lands within 0.0025 of the true
    forward-scale correction and at ratio <= 0.35 to dead reckoning (0.626 without them on the
    code before them), and the report says a restart replaced a solution of strictly higher error."""
    run, esdf = random3_warehouse0
    truth_c0 = -float(run.meta["odometry_errors"]["wheel_scale"])
    dr = evaluate_estimate(localize(run, esdf, "odom", {}), run.ground_truth).stats["rmse"]
    est = localize(run, esdf, "batch", {"smoother": SmootherConfig()})
    ratio = evaluate_estimate(est, run.ground_truth).stats["rmse"] / dr
    c = est.extras["calibration"]
    assert abs(c[0] - truth_c0) < 0.0025, (c, truth_c0)
    assert ratio <= 0.35, ratio
    rep = est.extras["calibration_restarts"]
    assert rep["starts"] == 8 and rep["error_after"] <= rep["error_before"]
    assert rep["taken"] and "before_noise_fit" not in rep, rep  # once, on the noise-fitted solve


@pytest.mark.parametrize("profile,map_name,seed", [("turtlebot3", None, 1), ("random-3", None, 1), ("random-3", "warehouse", 0)])
def test_standstill_bias_within_3e4_of_truth_on_wheel_headings(profile: str, map_name: str | None, seed: int, random3_warehouse0) -> None:
    """The standstill gyro bias on seeded wheel-heading zoo runs is within 3e-4 rad/s of the simulated
    truth. The estimator that subtracted the odometry's yaw rate (its white noise at rest) and let the
    first interval reach into the first turn missed by -9.1e-4, -9.3e-4 and +6.7e-4 on these runs."""
    if map_name == "warehouse":
        run, _ = random3_warehouse0
    else:
        robot = PROFILES[profile] if profile in PROFILES else replace(random_robot(int(profile.split("-")[1])), name=profile)
        run = run_scenario("bump-tour", seed, map_path=default_map_path(), robot=robot, tour=TOUR)
    truth = float(run.meta["odometry_errors"]["gyro_bias"])
    d = decide_heading(run.odom, run.imu)
    assert d.source == "wheels" and d.bias is not None and d.bias.method == "standstill"
    assert abs(d.bias.bias - truth) < 3e-4, (d.bias, truth)


def test_shifted_start_moves_the_poses_with_the_calibration() -> None:
    """:func:`graphbounce.smoother.restarts.shifted_start`: the same calibration leaves every pose; a
    forward-scale change of +0.01 on a straight 1 m/keyframe chain moves keyframe k by 0.01 k m along
    the track (and a yaw-rate bias change turns later keyframes), X(0) fixed."""
    from graphbounce.smoother.graph import Between, KeyframeGraph
    from graphbounce.smoother.restarts import shifted_start

    cfg = SmootherConfig()
    kg = KeyframeGraph(build_esdf(load_map(default_map_path()), robot_radius=0.2), cfg, np.zeros(3), np.eye(3) * 1e-4)
    n = 6
    jac = np.zeros((3, 4))
    jac[0, 0] = 1.0  # forward scale: dx = 1 m x c0
    jac[2, 3] = 0.5  # yaw-rate bias over a 0.5 s interval
    for k in range(n):
        kg.add_keyframe(0.5 * k, np.array([float(k), 0.0, 0.0]), np.array([float(k), 0.3, 0.0]))
    kg.betweens = [Between(k, k + 1, np.array([1.0, 0.0, 0.0]), jac, np.eye(3), np.eye(3), np.eye(3)) for k in range(n - 1)]
    v = gtsam.Values()
    for k in range(n):
        v.insert(X(k), gtsam.Pose2(float(k), 0.3, 0.0))  # the solution: 0.3 m off the chain, heading 0
    calib = np.zeros(4)
    v.insert(C(0), calib)
    same = shifted_start(kg, v, calib, calib)
    for k in range(n):
        assert np.allclose([same.atPose2(X(k)).x(), same.atPose2(X(k)).y()], [k, 0.3], atol=1e-12)
    moved = shifted_start(kg, v, calib, np.array([0.01, 0.0, 0.0, 0.0]))
    for k in range(n):
        assert moved.atPose2(X(k)).x() == pytest.approx(k * 1.01, abs=1e-9) and moved.atPose2(X(k)).y() == pytest.approx(0.3, abs=1e-9)
    turned = shifted_start(kg, v, calib, np.array([0.0, 0.0, 0.0, 0.002]))
    assert turned.atPose2(X(0)).theta() == 0.0 and turned.atPose2(X(n - 1)).theta() == pytest.approx(0.001 * (n - 1), abs=1e-12)
    assert np.allclose(turned.atVector(C(0)), [0, 0, 0, 0.002])


def test_one_owner_decides_wheel_and_gyro_headings() -> None:
    """decide_heading on simulated runs: turtlebot3 (wheel-encoder heading) is "wheels" with a gyro bias
    within 3e-4 rad/s of the truth (its odometry does not share the bias); the same run with the
    odometry heading replaced by the integral of its own IMU gyro (bias included) is "gyro" (nothing
    to fuse, no bias estimated); create3's on-board gyro-fused heading (the gyro's bias, its own,
    larger noise) fuses the quieter IMU gyro ("wheels", by the noise test) and the bias is taken as
    shared (the gyro's mean at standstill), within 2.5 sigma of the truth. A heading source from
    the profile is kept. With ``bias_prefer="offset"`` (the filters) the significant run offset is
    taken instead of the standstill measurement."""
    run, _ = _zoo(PROFILES["turtlebot3"], default_map_path(), 1)
    truth = float(run.meta["odometry_errors"]["gyro_bias"])
    d = decide_heading(run.odom, run.imu)
    assert d.source == "wheels" and d.decided_by == "auto" and d.bias is not None
    assert not d.bias.odometry_shares_bias and abs(d.bias.bias - truth) < 3e-4, (d.bias, truth)  # 9.1e-4 off when it subtracted the odometry
    off = decide_heading(run.odom, run.imu, bias_prefer="offset").bias  # the filters' choice: the significant run offset
    assert off.method == "run offset" and off.standstill == d.bias.standstill and abs(off.bias - truth) < 5e-4, (off, truth)
    # one offset sigma (over the effective sample size) in the heading test, the shared test and the report
    ev = d.evidence
    assert off.sigma == ev.bias_offset_sigma == d.bias.offset_sigma and 0 < ev.bias_offset_effective <= ev.bias_offset_samples
    assert core_heading.odometry_shares_gyro_bias(ev) == (abs(ev.bias_offset) <= 3.0 * ev.bias_offset_sigma)
    rep = d.report()
    assert rep["source"] == "wheels" and rep["gyro_bias"]["sigma"] == d.bias.sigma and rep["evidence"]["reason"] == d.evidence.reason
    ti, wz = run.imu.t, run.imu.gyro[:, 2]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(ti))])
    pose = run.odom.pose.copy()
    pose[:, 2] = run.odom.pose[0, 2] + np.interp(run.odom.t, ti, cum)
    g = decide_heading(OdomSeries(t=run.odom.t, pose=pose, twist=run.odom.twist), run.imu)
    assert g.source == "gyro" and g.bias is None
    assert decide_heading(run.odom, run.imu, "gyro").source == "gyro" and decide_heading(run.odom, run.imu, "gyro").evidence is None
    fused, _ = _zoo(PROFILES["create3"], default_map_path(), 1)
    truth = float(fused.meta["odometry_errors"]["gyro_bias"])
    assert abs(truth) > 1e-3
    f = decide_heading(fused.odom, fused.imu)
    assert f.source == "wheels" and f.evidence.reason == "noise" and f.bias is not None
    assert f.bias.odometry_shares_bias and abs(f.bias.bias - truth) < 2.5 * f.bias.sigma, (f.bias, truth)


def test_smoother_filters_and_live_call_the_one_owner(monkeypatch: pytest.MonkeyPatch) -> None:
    """Smoother, filters and live use :func:`graphbounce.core.heading.decide_heading` itself (the same
    object, not a copy), and what it decides is what each of them uses and reports: a spy that
    forces "gyro" on a wheel-heading run changes the smoother's and the filters' heading, and both
    report the spy's decision in ``heading_evidence``; live's calibration step calls it and no
    other detector."""
    import graphbounce.live.estimation as live_est
    import graphbounce.methods as methods
    import graphbounce.smoother.localize as sm_localize

    for mod in (sm_localize, methods, live_est):
        assert mod.decide_heading is core_heading.decide_heading, mod.__name__
    src = inspect.getsource(live_est.Estimation._calibrate)
    assert "decide_heading(" in src and "detect_heading_source" not in src and "standstill_gyro_bias" not in src

    run, esdf = _zoo(PROFILES["turtlebot3"], default_map_path(), 0)
    calls: list[str] = []

    def spy(odom, imu, configured="auto", estimate_bias=True, bias_prefer="standstill"):
        calls.append(f"{configured}/{bias_prefer}")
        return core_heading.HeadingDecision("gyro", "spy", None, None)

    monkeypatch.setattr(sm_localize, "decide_heading", spy)
    monkeypatch.setattr(methods, "decide_heading", spy)
    est = localize(run, esdf, "isam2", {"smoother": SmootherConfig(), "contact_source": "none"})
    assert est.extras["heading_source"] == "gyro" and est.extras["heading_evidence"]["decided_by"] == "spy"
    ekf = localize(run, esdf, "ekf", {"contact_source": "none"})
    assert not ekf.extras["heading"]["gyro_fused"] and ekf.extras["heading_evidence"]["decided_by"] == "spy"
    assert calls == ["auto/standstill", "auto/offset"]  # the smoother prefers the standstill bias, the filters the run's offset
    monkeypatch.undo()
    real = localize(run, esdf, "ekf", {"contact_source": "none"})
    assert real.extras["heading"]["gyro_fused"] and real.extras["heading_evidence"]["source"] == "wheels"
