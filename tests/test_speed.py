"""The batch solve's fast paths equal the slow ones they replace: the calibrated betweens linearized
together (vectorised Pose2 algebra) against one by one, the free-space factors evaluated as one
vectorised block against their Python factors, and a Gauss-Newton solve with both against gtsam's
own optimizer on the Python-factor graph (within 1 mm on a fixed run)."""

from __future__ import annotations

import gtsam
import numpy as np

from factors.gtsam_factors import calibrated_between_linear, calibrated_between_linear_many
from graphbounce.smoother import batch
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C, FactorTag, X
from graphbounce.smoother.localize import replay
from graphbounce.smoother.online import OnlineSmoother
from graphbounce.testing.bumps import synthetic_esdf, synthetic_run


def test_betweens_linearized_together_equal_one_by_one() -> None:
    """Jacobians, right-hand sides and errors away from the linearization point agree to 1e-9
    relative, with headings near zero, near +-pi and wrapping across it."""
    rng = np.random.default_rng(4)
    n, m = 40, 4
    pi = rng.normal(size=(n, 3))
    pi[:5, 2] = [1e-9, -3e-7, np.pi - 1e-6, -np.pi + 1e-6, 3.1]
    pj = pi + rng.normal(size=(n, 3)) * 0.3
    pj[:5, 2] = [2e-9, 1e-7, -np.pi + 1e-6, np.pi - 2e-6, -3.1]
    dl = rng.normal(size=(n, 3)) * 0.3
    dl[:3, 2] = [0.0, 1e-8, np.pi - 1e-3]
    jac = rng.normal(size=(n, 3, m)) * 0.2
    c = rng.normal(size=m) * 0.05
    a = rng.normal(size=(n, 3, 3))
    covs = a @ np.swapaxes(a, 1, 2) * 1e-4 + np.eye(3) * 1e-5
    ki = [gtsam.symbol("a", k) for k in range(n)]
    kj = [gtsam.symbol("b", k) for k in range(n)]
    point = gtsam.Values()
    for k in range(n):
        point.insert(ki[k], gtsam.Pose2(*pi[k]))
        point.insert(kj[k], gtsam.Pose2(*pj[k]))
    point.insert(C(0), c)
    many = calibrated_between_linear_many(ki, kj, C(0), dl, jac, covs, pi, c, pj, point)
    assert len(many) == n
    away = gtsam.Values(point)
    for k in range(n):
        away.update(ki[k], gtsam.Pose2(*(pi[k] + [0.01, -0.02, 0.015])))
    away.update(C(0), c + 0.01)
    for k in range(n):
        one = calibrated_between_linear(ki[k], kj[k], C(0), dl[k], jac[k], gtsam.noiseModel.Gaussian.Covariance(covs[k]),
                                        gtsam.Pose2(*pi[k]), c, gtsam.Pose2(*pj[k]))
        (a1, b1), (a2, b2) = one.linearize(point).jacobian(), many[k].linearize(point).jacobian()
        np.testing.assert_allclose(a2, a1, rtol=0, atol=1e-9 * np.abs(a1).max())
        np.testing.assert_allclose(b2, b1, rtol=0, atol=1e-9 * max(1.0, np.abs(b1).max()))
        assert abs(many[k].error(away) - one.error(away)) <= 1e-9 * one.error(away) and one.error(away) > 1.0


def _kg():
    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=3, duration=60.0, rate=20.0)
    cfg = SmootherConfig(calibration=True, free_space="all")
    sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2")
    replay(run, sm, run.bumper)
    kg = sm.keyframe_graph
    active = [True] * len(kg.contacts) + [False] * (len(kg.candidate_contacts()) - len(kg.contacts))
    return kg, active, sm.estimate_values()


def test_free_space_block_is_the_python_factors() -> None:
    """The block's error and linearization are the free-space CustomFactors' (active or not), at
    the estimate and with keyframes pushed through the walls."""
    kg, active, vals = _kg()
    tags: list[FactorTag] = []
    g = kg.build(kg.default_scales(), active, np.asarray(vals.atVector(C(0))), tags=tags)
    block = kg.free_space_block(tags)
    assert len(block.index) == len(kg.free_space_keys) > 20
    shifted = gtsam.Values(vals)
    for k in range(0, kg.num_keyframes, 2):  # every other keyframe pushed 3 cm through its nearest wall
        p = vals.atPose2(X(k))
        d, grad = kg.esdf.query(np.array([[p.x(), p.y()]]))
        q = np.array([p.x(), p.y()]) - grad[0] * (d[0] + 0.03)
        shifted.update(X(k), gtsam.Pose2(q[0], q[1], p.theta() + 0.3))
    n_active = []
    for v in (vals, shifted):
        ref = sum(g.at(i).error(v) for i in block.index)
        assert abs(block.error(v) - ref) <= 1e-9 * max(ref, 1e-12)
        lin = block.linearize(v)
        n_active.append(len(lin))
        for i in block.index:
            a, b = g.at(i).linearize(v).jacobian()
            key = g.at(i).keys()[0]
            mine = [f for f in lin if f.keys()[0] == key]
            if np.abs(a).max() == 0.0:
                assert not mine
            else:
                (a2, b2), = [f.jacobian() for f in mine]
                np.testing.assert_allclose(a2, a, atol=1e-9 * np.abs(a).max())
                np.testing.assert_allclose(b2, b, atol=1e-9 * max(1.0, np.abs(b).max()))
    assert n_active[1] > n_active[0] and n_active[1] > 5


def test_fast_gauss_newton_matches_gtsam_on_the_python_graph_within_1mm() -> None:
    """The batch's Gauss-Newton with the betweens linearized together and the free-space block
    against gtsam's GaussNewtonOptimizer on the all-Python-factor graph, from the same perturbed start."""
    kg, active, vals = _kg()
    calib = np.asarray(vals.atVector(C(0)))
    start = gtsam.Values(vals)
    rng = np.random.default_rng(0)
    for k in range(1, kg.num_keyframes):
        p = vals.atPose2(X(k))
        dx, dy, dt = rng.normal(size=3) * [0.01, 0.01, 0.005]
        start.update(X(k), gtsam.Pose2(p.x() + dx, p.y() + dy, p.theta() + dt))
    sc = kg.default_scales()
    fast, _ = batch._optimize_linear(kg, sc, active, calib, start, kg.cfg, rounds=3)
    p = gtsam.GaussNewtonParams()
    p.setMaxIterations(50)
    p.setRelativeErrorTol(1e-10)
    slow = gtsam.GaussNewtonOptimizer(kg.build(sc, active, calib), start, p).optimize()
    d = [np.hypot(fast.atPose2(X(k)).x() - slow.atPose2(X(k)).x(), fast.atPose2(X(k)).y() - slow.atPose2(X(k)).y())
         for k in range(kg.num_keyframes)]
    moved = [np.hypot(start.atPose2(X(k)).x() - slow.atPose2(X(k)).x(), start.atPose2(X(k)).y() - slow.atPose2(X(k)).y())
             for k in range(kg.num_keyframes)]
    assert max(moved) > 5e-3 and max(d) < 1e-3, (max(moved), max(d))
