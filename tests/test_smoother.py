"""Smoother: preintegration, online iSAM2/fixed-lag API, map-frame marginals, hypotheses, accuracy."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from graphbounce.core.geometry import between, compose
from graphbounce.core.noise import OdometryNoise
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.localize import localize_run
from graphbounce.smoother.online import X, OnlineSmoother
from graphbounce.smoother.preintegration import Preintegrator, densify
from graphbounce.testing.bumps import synthetic_esdf, synthetic_run


@pytest.fixture(scope="module")
def room():
    return synthetic_esdf()


def _rmse(pose, run):
    e = pose[:, :2] - run.ground_truth.pose[:, :2]
    return float(np.sqrt(np.mean(np.sum(e**2, 1))))


def _dr(run):
    return compose(run.initial_pose, between(run.odom.pose[0], run.odom.pose))


def test_preintegration_covariance_and_calibration_jacobian():
    """Propagated covariance matches Monte Carlo; the calibration Jacobian matches finite differences."""
    noise = OdometryNoise(xy_per_sqrt_m=0.05, xy_per_sqrt_s=0.0, yaw_per_sqrt_m=0.05, yaw_per_sqrt_s=0.0)
    steps = np.array([[0.05, 0.0, 0.04]] * 40)
    pre = Preintegrator(0.0, np.zeros(3), noise)
    odom = np.zeros(3)
    for i, s in enumerate(steps):
        odom = compose(odom, s)
        pre.add(0.1 * (i + 1), odom)
    rng = np.random.default_rng(0)
    d = 0.05
    sd_xy, sd_yaw = math.sqrt(noise.xy_per_sqrt_m**2 * d), math.sqrt(noise.yaw_per_sqrt_m**2 * d)
    ends = []
    for _ in range(4000):
        p = np.zeros(3)
        for s in steps:
            p = compose(compose(p, s), np.array([rng.normal(0, sd_xy), rng.normal(0, sd_xy), rng.normal(0, sd_yaw)]))
        ends.append(gtsam.Pose2.Logmap(gtsam.Pose2(*pre.delta).between(gtsam.Pose2(*p))))
    mc = np.cov(np.array(ends).T)
    np.testing.assert_allclose(pre.cov, mc, rtol=0.12, atol=2e-5)
    # calibration Jacobian: re-integrate with corrected steps
    c = np.array([0.01, 0.02, -0.015, 0.002])
    p = np.zeros(3)
    for s in steps:
        p = compose(p, np.array([s[0] * (1 + c[0]), s[1] * (1 + c[1]), s[2] * (1 + c[2]) + c[3] * 0.1]))
    got = gtsam.Pose2.Logmap(gtsam.Pose2(*pre.delta).between(gtsam.Pose2(*p)))
    np.testing.assert_allclose(got, pre.calib_jac @ c, atol=2e-4)


def test_densify_reproduces_consistent_keyframes():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 10, 101)
    odom = np.cumsum(rng.normal(0, 0.05, (101, 3)), axis=0)
    kf = np.array([0, 30, 55, 100])
    anchor = np.array([1.0, 2.0, 0.5])
    true = compose(anchor, between(odom[0], odom))
    out = densify(t[kf], true[kf], odom[kf], t, odom)
    np.testing.assert_allclose(out, true, atol=1e-9)


@pytest.mark.parametrize("mode", ["isam2", "fixed-lag"])
def test_online_api_and_accuracy(room, mode):
    run = synthetic_run(room, seed=3)
    est = localize_run(run, room, mode, contacts="bumper")
    r, r_dr = _rmse(est.pose, run), _rmse(_dr(run), run)
    assert est.keyframes < len(run.odom) / 10  # the graph does not grow with the odometry rate
    assert est.contacts_used == len(run.bumper)
    assert r < 0.25 * r_dr, (r, r_dr)
    assert est.cov.shape == (len(run.odom), 2, 2) and np.all(np.linalg.eigvalsh(est.cov) > 0)
    assert set(est.extras) >= {"keyframe_t", "contacts"}


def test_marginals_are_rotated_into_map(room):
    """current_position_cov is the Pose2 body marginal rotated by the heading: check against a
    batch gtsam.Marginals of the same graph, at a heading of ~90 deg where the frames differ."""
    sm = OnlineSmoother(room, np.array([4.0, 3.0, math.pi / 2]), np.diag([0.01, 0.0001, 0.0001]), SmootherConfig(calibration=False, free_space="none"))
    for i in range(40):  # stand still: only the anisotropic prior matters
        sm.add_odometry(100.0 + 0.05 * i, np.zeros(3), np.zeros(3))
    cov = sm.marginal_position_cov(sm.num_keyframes - 1)
    # body x (var 0.01) is map y at heading 90 deg
    assert cov[1, 1] > 0.009 and cov[0, 0] < 0.002
    vals = sm.estimate_values()
    marg = gtsam.Marginals(sm.factor_graph, vals)
    k = sm.num_keyframes - 1
    th = vals.atPose2(X(k)).theta()
    r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    np.testing.assert_allclose(cov, r @ marg.marginalCovariance(X(k))[:2, :2] @ r.T, rtol=1e-3, atol=1e-8)
    np.testing.assert_allclose(sm.current_position_cov(), cov, rtol=0.05, atol=1e-5)


def test_late_contact_splits_preintegration_and_free_space_pushes_out(room):
    """A contact reported after newer odometry gets its own keyframe at its stamp; a free-space
    observation moves an estimate that drifted into an obstacle back out."""
    cfg = SmootherConfig(calibration=False, free_space="none", keyframe_dt=10.0, keyframe_distance=10.0)
    sm = OnlineSmoother(room, np.array([6.5, 3.0, 0.0]), np.diag([0.3**2, 0.3**2, 1e-4]), cfg)
    # true robot drives +x from 6.5 to the right wall's contact at x = 7.7; odometry under-reports 0.1 m
    xs = np.linspace(6.5, 7.7, 61)
    for i, x in enumerate(xs):
        sm.add_odometry(10.0 + 0.05 * i, np.array([(x - 6.5) * 0.9, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]))
    t_contact = 10.0 + 0.05 * 60
    for j in range(1, 5):  # robot sits at the wall; odometry keeps arriving before the contact is reported
        sm.add_odometry(t_contact + 0.02 * j, np.array([1.2 * 0.9, 0.0, 0.0]), np.zeros(3))
    k = sm.add_contact(t_contact, np.array([-1.0, 0.0]))
    assert abs(sm.kf_t[k] - t_contact) < 1e-9
    _, poses = sm.trajectory()
    assert abs(poses[k, 0] - 7.7) < 0.03  # the contact corrected the 0.12 m odometry shortfall
    # free space: a robot believed inside the disc (centre (2, 3), r 0.5 + 0.2) is pushed to its surface
    sm2 = OnlineSmoother(room, np.array([2.0, 3.5, 0.0]), np.diag([0.3**2, 0.3**2, 1e-4]), cfg)
    sm2.add_odometry(1.0, np.zeros(3), np.zeros(3))
    sm2.add_odometry(1.1, np.zeros(3), np.zeros(3))
    sm2.add_free_space_observation()
    p = sm2.current_pose()
    d, _, _ = room.query_scalar(p[0], p[1])
    assert d > -0.02 and p[1] > 3.65


def test_batch_rebuild_is_the_online_graph(ambiguous_run):
    """One factor builder: the graph the batch solve rebuilds from the keyframe bookkeeping (prior,
    calibration prior, calibrated betweens, free-space and contact factors) is the graph the online
    smoother fed iSAM2, factor for factor, at the estimate and away from it."""
    from graphbounce.smoother.online import C

    cfg = SmootherConfig(calibration=True, free_space="all", noise_adapt=False, rescue_cost=float("inf"))
    sm = ambiguous_run(cfg, odometry_factor="python")  # the Python factors: equal to the rebuild away from the estimate too
    kg = sm.keyframe_graph
    assert len(kg.free_space_keys) > 0 and len(kg.contacts) >= 1
    n_rej = len(kg.candidate_contacts()) - len(kg.contacts)
    vals = sm.estimate_values()
    g = kg.build(kg.default_scales(), [True] * len(kg.contacts) + [False] * n_rej, np.asarray(vals.atVector(C(0))))
    assert g.size() == sm.factor_graph.size()
    off = gtsam.Values(vals)
    for k in range(sm.num_keyframes):
        p = vals.atPose2(X(k))
        off.update(X(k), gtsam.Pose2(p.x() + 0.03 * math.sin(k), p.y() - 0.02, p.theta() + 0.01))
    for v in (vals, off):
        e_online, e_batch = sm.factor_graph.error(v), g.error(v)
        assert e_online > 0 and e_batch == pytest.approx(e_online, rel=1e-12)
    # the native surrogate (calibration frozen into the betweens) has no calibration variable or prior
    native = kg.build(kg.default_scales(), [True] * len(kg.contacts) + [False] * n_rej, np.asarray(vals.atVector(C(0))), native=True)
    assert native.size() == g.size() - 1 and C(0) not in native.keys()


def test_ambiguous_contact_batch_recovers_from_wrong_basin(ambiguous_run):
    """The first contact (normal +x) fits block A (true, x = 1.3) and block B (x = 1.8, nearer the
    biased start). The robot then drives +x to the far wall: only A is consistent. The batch
    smoother's alternative-hypothesis re-solve finds it; the single-hypothesis solution does not;
    online, the surprising second contact triggers the batch rescue of iSAM2.
    The windowed re-solve used for long runs reaches the same answer."""
    from graphbounce.smoother.batch import batch_solve

    cfg = SmootherConfig(calibration=False, free_space="none", rescue_cost=float("inf"))
    sm = ambiguous_run(cfg)
    c0 = sm.contacts[0]
    assert len(c0.hypotheses) >= 2
    assert any(abs(h.pose[0] - 1.3) < 0.06 and h.pose[1] < 1.6 for h in c0.hypotheses)
    assert abs(sm.trajectory()[1][c0.k, 0] - 1.8) < 0.05  # online without rescue: locked into B
    kg = sm.keyframe_graph
    kg.cfg = SmootherConfig(calibration=False, free_space="none", batch_hypotheses=False)
    single = batch_solve(kg, sm.estimate_values()).values
    kg.cfg = cfg
    res = batch_solve(kg, sm.estimate_values())
    multi = res.values
    p_single = single.atPose2(X(c0.k))
    p_multi = multi.atPose2(X(c0.k))
    assert res.alternatives_tried >= 1
    assert abs(p_multi.x() - 1.3) < 0.05 and p_multi.y() < 1.65, (p_multi, p_single)  # on block A's face
    assert res.outliers_removed == 0
    assert abs(p_single.x() - 1.8) < 0.05  # the single hypothesis stays in block B
    kg.cfg = SmootherConfig(calibration=False, free_space="none", batch_window_keyframes=5)
    win = batch_solve(kg, sm.estimate_values()).values
    assert abs(win.atPose2(X(c0.k)).x() - 1.3) < 0.05 and win.atPose2(X(c0.k)).y() < 1.65
    # online with the default rescue: the surprising far-wall contact triggers a batch re-solve
    sm2 = ambiguous_run(SmootherConfig(calibration=False, free_space="none"))
    assert len(sm2.rescues) == 1
    assert abs(sm2.trajectory()[1][sm2.contacts[0].k, 0] - 1.3) < 0.05


def test_paper_localization_accuracy_nees_robustness():
    """paper-localization, 5 seeds (the 20-seed figures come from scripts/eval_smoother.py):
    batch and iSAM2 far below dead reckoning, heading better than dead reckoning, position NEES of
    the right order, and RMSE barely grows with 10 % false + 10 % dropped contacts."""
    from graphbounce.reproduce import smoother as ev

    seeds = (0, 1, 2, 3, 4)
    res = {"batch": [], "isam2": []}
    esdf = None
    for seed in seeds:
        run = ev.build_run(seed)
        esdf = esdf or ev.build_esdf_for(run)
        contacts = ev.noisy_truth_contacts(run, np.random.default_rng(1000 + seed))
        for m in res:
            res[m].append(ev.evaluate_seed(run, esdf, m, None, contacts, robustness=True, rng=np.random.default_rng(2000 + seed)))
    for m, rs in res.items():
        ratios = [r.ratio for r in rs]
        assert max(ratios) < 0.35, (m, ratios)
        assert np.median(ratios) < 0.15, (m, ratios)
        assert all(r.yaw_rmse < r.dr_yaw_rmse for r in rs), m
        nees = np.mean([np.mean(r.nees) for r in rs])
        assert 0.3 < nees < 6.0, (m, nees)  # 2-dof NEES ~2 when honest; 20-seed band test in eval_smoother
        clean = np.median([r.rmse for r in rs])
        robust = np.median([r.robust_rmse for r in rs])
        assert robust < 1.5 * clean + 0.005, (m, clean, robust)


def test_batch_from_fixed_lag_pass(room):
    """The bounded-cost batch path (fixed-lag incremental pass, then the global batch solve)."""
    run = synthetic_run(room, seed=4)
    est = localize_run(run, room, "batch", SmootherConfig(batch_incremental="fixed-lag"), contacts="bumper")
    r, r_dr = _rmse(est.pose, run), _rmse(_dr(run), run)
    assert r < 0.25 * r_dr, (r, r_dr)
    assert est.cov.shape == (len(run.odom), 2, 2)


def test_windowed_batch_without_calibration(room):
    """Windowed re-solves (long-run path) also work with native odometry factors."""
    run = synthetic_run(room, seed=5)
    cfg = SmootherConfig(calibration=False, batch_window_keyframes=20)
    est = localize_run(run, room, "batch", cfg, contacts="bumper")
    assert _rmse(est.pose, run) < 0.5 * _rmse(_dr(run), run)


def test_fixed_lag_marginals_of_old_keyframes(room):
    """Fixed-lag: a marginalised keyframe returns its last marginal instead of raising."""
    run = synthetic_run(room, seed=2, duration=40.0)
    from graphbounce.smoother.localize import replay

    sm = OnlineSmoother(room, run.initial_pose, run.initial_cov, SmootherConfig(lag=5.0), mode="fixed-lag")
    replay(run, sm, run.bumper)
    old = sm.marginal_position_cov(3)
    assert old.shape == (2, 2) and np.all(np.linalg.eigvalsh(old) > 0)
    np.testing.assert_allclose(sm.marginal_position_cov(-1), sm.current_position_cov(), rtol=0.2, atol=1e-6)
    assert np.hypot(*(sm.current_pose()[:2] - run.ground_truth.pose[-1, :2])) < 0.1
