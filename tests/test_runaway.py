"""The calibrated batch must not run away from a robot whose odometry is perfect.

random-22 (omni, bumper, odometry noise x5) on the warehouse, seed 0, re-simulated without scale
errors and gyro bias: the online estimate's calibration drifts on two early contacts, 180 s pass
without one, the online gate rejects the three contacts at 197-223 s and the batch's re-test (at poses
with the calibration frozen at that value) rejects them again, so two contacts are fitted by a forward
scale four sigmas off and the run diverges by metres. The prior check re-solves such a calibration
from the prior's dead reckoning with the gated contacts re-admitted.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graphbounce.smoother import restarts


@pytest.fixture(scope="module")
def perfect_random22():
    """(run, ESDF) of random-22 on the warehouse, seed 0, the zoo's bump tour, no odometry scale errors or gyro bias."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.sim import bundled_map_path
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    robot = replace(random_robot(22), name="random-22", wheel_scale_sigma=0.0, lateral_scale_sigma=0.0,
                    yaw_scale_sigma=0.0, gyro_bias_sigma=0.0)
    tour = TourConfig(bumps=6, close_passes=2, radius=5.0)  # scripts/eval_zoo.py's bump tour
    run = run_scenario("bump-tour", 0, map_path=bundled_map_path("warehouse"), robot=robot, tour=tour)
    return run, build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))


def _batch(run, esdf):
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize

    est = localize(run, esdf, "batch", {})
    return est, float(evaluate_estimate(est, run.ground_truth).stats["rmse"])


def test_perfect_odometry_run_does_not_run_away(perfect_random22, monkeypatch) -> None:
    run, esdf = perfect_random22
    assert len(run.meta["contacts"]) == 6
    # the check off: the runaway (2 of 6 contacts, forward scale > 4 prior sigmas, metres of error)
    monkeypatch.setattr(restarts, "PRIOR_CHECK_P", 0.0)
    est, rmse = _batch(run, esdf)
    assert rmse > 3.0 and est.contacts_used <= 3 and abs(est.extras["calibration"][0]) > 0.09
    monkeypatch.undo()
    est, rmse = _batch(run, esdf)
    # dead reckoning here is 0.86 m and the uncalibrated smoother 0.107 m
    assert rmse < 0.25, rmse
    assert est.contacts_used == 6
    calib = np.asarray(est.extras["calibration"])
    assert abs(calib[0]) < 0.03  # within one prior sigma of the truth (0)
    first = est.extras["calibration_restarts"]["prior_check_first"]
    assert first["solved"] and first["taken"] and first["chi2"] > first["threshold"]
    assert first["used_before"] == 2 and first["used_after"] == 6 and first["error_after"] < first["error_before"]
    assert not est.extras["calibration_restarts"]["prior_check"]["solved"]


def test_dead_reckoned_start_is_the_prior_chain_from_x0() -> None:
    """:func:`restarts.dead_reckoned_start` keeps ``X(0)`` and chains the corrected odometry: moving its
    calibration with :func:`restarts.shifted_start` gives the dead reckoning of the moved calibration;
    :func:`restarts.prior_departure` is the squared Mahalanobis distance from the prior."""
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.graph import C, keyframe_poses
    from graphbounce.smoother.localize import replay
    from graphbounce.smoother.online import OnlineSmoother
    from graphbounce.testing.bumps import synthetic_esdf, synthetic_run

    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=3, duration=30.0, rate=20.0)
    cfg = SmootherConfig(calibration=True)
    sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2")
    replay(run, sm, run.bumper)
    kg, vals = sm.keyframe_graph, sm.estimate_values()
    n = kg.num_keyframes
    a, b = np.array([0.02, -0.01, 0.005, 0.001]), np.array([-0.05, 0.02, -0.01, -0.002])
    da = restarts.dead_reckoned_start(kg, vals, a)
    db = restarts.dead_reckoned_start(kg, vals, b)
    moved = restarts.shifted_start(kg, da, a, b)
    np.testing.assert_allclose(keyframe_poses(da, np.arange(1))[0], keyframe_poses(vals, np.arange(1))[0], atol=1e-12)
    pm, pb = keyframe_poses(moved, np.arange(n)), keyframe_poses(db, np.arange(n))
    np.testing.assert_allclose(pm[:, :2], pb[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (pm[:, 2] - pb[:, 2]))), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(db.atVector(C(0))), b)
    # different calibrations give different chains (the test is not vacuous)
    assert np.max(np.abs(keyframe_poses(da, np.arange(n))[:, :2] - pb[:, :2])) > 0.01
    s, m = kg.cfg.calibration_prior_sigmas(), kg.cfg.calibration_prior_mean()
    assert restarts.prior_departure(kg, m + np.array([2.0, 0.0, 0.0, 1.0]) * s) == pytest.approx(5.0)
