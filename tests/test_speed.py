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
    fast, _ = batch.optimize_linear(kg, sc, active, calib, start, kg.cfg, rounds=3)
    p = gtsam.GaussNewtonParams()
    p.setMaxIterations(50)
    p.setRelativeErrorTol(1e-10)
    slow = gtsam.GaussNewtonOptimizer(kg.build(sc, active, calib), start, p).optimize()
    d = [np.hypot(fast.atPose2(X(k)).x() - slow.atPose2(X(k)).x(), fast.atPose2(X(k)).y() - slow.atPose2(X(k)).y())
         for k in range(kg.num_keyframes)]
    moved = [np.hypot(start.atPose2(X(k)).x() - slow.atPose2(X(k)).x(), start.atPose2(X(k)).y() - slow.atPose2(X(k)).y())
             for k in range(kg.num_keyframes)]
    assert max(moved) > 5e-3 and max(d) < 1e-3, (max(moved), max(d))


def test_scalar_odometry_callback_matches_gtsam_algebra_and_numerical_jacobians() -> None:
    """The calibrated between's scalar callback against the gtsam-Pose2 evaluation it replaced, at
    rotation errors where gtsam's Logmap derivative is exact (> 1e-2 rad), and against central
    differences everywhere (gtsam's derivative is off by up to 1e-2 relative near 1e-5 rad)."""
    from factors.gtsam_factors import _calibrated_between_eval, _calibrated_between_fast

    rng = np.random.default_rng(4)
    for it in range(300):
        small = it % 3 == 0
        xi = gtsam.Pose2(*rng.normal(0, 5, 2), rng.uniform(-np.pi, np.pi))
        d = rng.normal(0, 0.4, 3)
        d[2] = rng.uniform(-3.0, 3.0) if it % 5 == 0 else d[2]
        if small:
            d[2] *= 1e-4
        xj = xi.compose(gtsam.Pose2(*d))
        z = d + rng.normal(0, 1e-5 if small else 0.05, 3)
        jac = rng.normal(0, 0.2, (3, 4))
        c = rng.normal(0, 1e-6 if small else 0.05, 4)
        e1, h1 = _calibrated_between_eval(xi, xj, c, gtsam.Pose2(*z), jac, True)
        e2, h2 = _calibrated_between_fast(xi, xj, c, tuple(z), jac)
        np.testing.assert_allclose(e2, e1, atol=1e-12)
        if abs(e1[2]) > 1e-2:
            for a, b in zip(h2, h1):
                np.testing.assert_allclose(a, b, atol=1e-9)
        eps = 1e-6
        for k, pose in enumerate((xi, xj)):
            num = np.zeros((3, 3))
            for col in range(3):
                dv = np.zeros(3)
                dv[col] = eps
                args = [xi, xj]
                args[k] = pose.retract(dv)
                ep, _ = _calibrated_between_fast(*args, c, tuple(z), jac)
                args[k] = pose.retract(-dv)
                em, _ = _calibrated_between_fast(*args, c, tuple(z), jac)
                num[:, col] = (ep - em) / (2 * eps)
            np.testing.assert_allclose(h2[k], num, atol=2e-6)
        num_c = np.zeros((3, 4))
        for col in range(4):
            dc = np.zeros(4)
            dc[col] = eps
            num_c[:, col] = (_calibrated_between_fast(xi, xj, c + dc, tuple(z), jac)[0]
                             - _calibrated_between_fast(xi, xj, c - dc, tuple(z), jac)[0]) / (2 * eps)
        np.testing.assert_allclose(h2[2], num_c, atol=2e-6)


def test_fixed_lag_with_scalar_callback_matches_the_gtsam_algebra_within_1mm(monkeypatch) -> None:
    """The fixed-lag smoother (the batch's initialisation on long runs) with the scalar odometry
    callback against the same run with the gtsam-Pose2 evaluation: keyframes within 1 mm."""
    import factors.gtsam_factors as gf

    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=5, duration=90.0, rate=20.0)

    def traj() -> np.ndarray:
        sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, SmootherConfig(), mode="fixed-lag")
        replay(run, sm, run.bumper)
        return sm.trajectory()[1]

    fast = traj()
    monkeypatch.setattr(gf, "_calibrated_between_fast",
                        lambda xi, xj, c, z0, jac: gf._calibrated_between_eval(xi, xj, c, gtsam.Pose2(*z0), jac, True))
    slow = traj()
    assert fast.shape == slow.shape and len(fast) > 100
    assert np.hypot(*(fast[:, :2] - slow[:, :2]).T).max() < 1e-3


def test_reused_factors_and_own_key_linearization_are_the_fresh_ones() -> None:
    """A rebuild with the same parameters reuses the factors (the same objects) and equals a fresh
    build; other scales build new ones. ``linearize_own`` and the native containers given to the
    noise fit linearize exactly as gtsam linearizes the graph."""
    kg, active, vals = _kg()
    calib = np.asarray(vals.atVector(C(0)))
    sc = kg.default_scales()
    g1 = kg.build(sc, active, calib, native=True)
    g2 = kg.build(sc, active, calib, native=True)
    assert g1.size() == g2.size() > 100
    assert all(g1.at(i) is g2.at(i) for i in range(g1.size()) if isinstance(g1.at(i), gtsam.BetweenFactorPose2))
    sc2 = dict(sc, odom_t=2.0 * sc["odom_t"])
    g3 = kg.build(sc2, active, calib, native=True)
    assert not any(g1.at(i) is g3.at(i) for i in range(g1.size()) if isinstance(g1.at(i), gtsam.BetweenFactorPose2))
    kg._built.clear()
    fresh = kg.build(sc, active, calib, native=True)
    assert abs(fresh.error(vals) - g2.error(vals)) <= 1e-12 * fresh.error(vals)
    tags: list[FactorTag] = []
    g = kg.build(sc, active, calib, tags=tags, linear_at=vals)
    ref = g.linearize(vals)
    for lin in (batch.linearize_own(g, vals), batch._native_at(g, vals).linearize(vals)):
        assert lin.size() == ref.size()
        for i in range(ref.size()):
            assert list(lin.at(i).keys()) == list(ref.at(i).keys())
            (a1, b1), (a2, b2) = lin.at(i).jacobian(), ref.at(i).jacobian()
            np.testing.assert_array_equal(a1, a2)
            np.testing.assert_array_equal(b1, b2)


def test_vectorised_shifted_start_is_the_keyframe_loop() -> None:
    """:func:`restarts.shifted_start` (the two dead-reckoned chains by cumulative sums) against the
    per-keyframe composition it replaced, on a real run's betweens with every calibration component
    moved: the same poses to 1e-9 m / rad, the moved calibration inserted."""
    from graphbounce.core.geometry import between, compose
    from graphbounce.smoother.preintegration import corrected_delta
    from graphbounce.smoother.restarts import shifted_start

    kg, _, vals = _kg()
    calib = np.asarray(vals.atVector(C(0)))
    moved = calib + np.array([0.01, -0.02, 0.015, 2e-4])
    fast = shifted_start(kg, vals, calib, moved)
    d_old, d_new = np.zeros(3), np.zeros(3)
    far = 0.0
    for k in range(kg.num_keyframes):
        if k > 0:
            b = kg.betweens[k - 1]
            d_old = compose(d_old, corrected_delta(b.delta, b.jac, calib))
            d_new = compose(d_new, corrected_delta(b.delta, b.jac, moved))
        p = vals.atPose2(X(k))
        ref = compose(np.array([p.x(), p.y(), p.theta()]), between(d_old, d_new))
        q = fast.atPose2(X(k))
        got = np.array([q.x(), q.y(), q.theta()])
        dyaw = (got[2] - ref[2] + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(got[:2] - ref[:2]).max() < 1e-9 and abs(dyaw) < 1e-9
        far = max(far, float(np.hypot(*(ref[:2] - [p.x(), p.y()]))))
    assert far > 0.05  # the calibration move is visible in the poses
    np.testing.assert_array_equal(fast.atVector(C(0)), moved)


def test_restarts_skipping_returned_starts_give_the_full_polish(random3_warehouse0, monkeypatch) -> None:
    """The calibration restarts with the second round skipped for starts that returned to the
    solution against every start polished in full, on the same noise-fitted batch solution of a run
    where a restart is taken (random-3 warehouse 0): the same start wins, the same poses (1e-9 m) and
    calibration, and three or more of the eight starts returned."""
    from graphbounce.methods import localize
    from graphbounce.smoother import localize as loc
    from graphbounce.smoother import restarts

    seen: list[tuple] = []

    def both(kg, res, k_sigma):
        full, rep_full = restarts.calibration_restarts(kg, res, k_sigma, skip_returned=False)
        fast, rep = restarts.calibration_restarts(kg, res, k_sigma)
        seen.append((kg.num_keyframes, full, rep_full, fast, rep))
        return fast, rep

    monkeypatch.setattr(loc, "calibration_restarts", both)
    run, esdf = random3_warehouse0
    localize(run, esdf, "batch", {"smoother": SmootherConfig()})
    (n, full, rep_full, fast, rep), = seen
    assert rep_full.taken and rep.taken and rep_full.returned == 0 and rep.returned >= 3, (rep_full, rep)
    assert rep.error_after == rep_full.error_after and rep.calib_after == rep_full.calib_after
    d = [np.hypot(fast.values.atPose2(X(k)).x() - full.values.atPose2(X(k)).x(), fast.values.atPose2(X(k)).y() - full.values.atPose2(X(k)).y())
         for k in range(n)]
    assert max(d) < 1e-9


def test_keyframe_poses_native_extraction_is_the_per_key_reads() -> None:
    """:func:`graph.keyframe_poses` (one ``extractPose2``) against one ``atPose2`` per keyframe: bit for
    bit on a whole graph's values with the calibration vector, on a window X(5..40), and (per-key
    fallback) on values with a gap."""
    from graphbounce.smoother.graph import keyframe_poses, pose_array

    rng = np.random.default_rng(2)
    full = gtsam.Values()
    for k in range(60):
        full.insert(X(k), gtsam.Pose2(*rng.normal(size=3) * [5.0, 5.0, 3.0]))
    full.insert(C(0), rng.normal(size=4))
    window = gtsam.Values()
    for k in range(5, 41):
        window.insert(X(k), full.atPose2(X(k)))
    gap = gtsam.Values(window)
    gap.insert(X(50), full.atPose2(X(50)))
    for v, ks in ((full, np.arange(60)), (full, np.array([3, 59, 0, 3])), (window, np.arange(5, 41)), (gap, np.array([50, 7]))):
        ref = np.array([pose_array(v.atPose2(X(int(k)))) for k in ks])
        np.testing.assert_array_equal(keyframe_poses(v, ks), ref)
