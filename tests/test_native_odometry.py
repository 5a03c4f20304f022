"""The native calibrated odometry factor (a LinearContainerFactor of the calibrated between):
its linearization is the Python CustomFactor's, it is exactly invariant to rigid motions, and the
smoothers built on it reach the Python factor's solutions."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from factors.gtsam_factors import calibrated_between_factor, calibrated_between_linear
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C, X
from graphbounce.smoother.localize import replay
from graphbounce.smoother.online import OnlineSmoother
from graphbounce.testing.bumps import synthetic_esdf, synthetic_run


def _pair(seed: int = 1):
    rng = np.random.default_rng(seed)
    delta = np.array([0.3, 0.05, 0.2])
    jac = rng.normal(size=(3, 4)) * 0.2
    a = rng.normal(size=(3, 3))
    nm = gtsam.noiseModel.Gaussian.Covariance(a @ a.T * 1e-4 + np.eye(3) * 1e-5)
    return delta, jac, nm, rng


def _values(xi, xj, c):
    v = gtsam.Values()
    v.insert(X(0), xi)
    v.insert(X(1), xj)
    v.insert(C(0), np.asarray(c, float))
    return v


def test_linearization_is_the_custom_factors_and_rigid_motion_is_exact():
    delta, jac, nm, rng = _pair()
    cf = calibrated_between_factor(X(0), X(1), C(0), delta, jac, nm)
    xi, xj, c = gtsam.Pose2(1.0, 2.0, 0.4), gtsam.Pose2(1.2, 2.3, 0.65), rng.normal(size=4) * 0.05
    lf = calibrated_between_linear(X(0), X(1), C(0), delta, jac, nm, xi, c, xj)
    v = _values(xi, xj, c)
    (a1, b1), (a2, b2) = cf.linearize(v).jacobian(), lf.linearize(v).jacobian()
    np.testing.assert_allclose(a2, a1, atol=1e-12)
    np.testing.assert_allclose(b2, b1, atol=1e-12)
    assert lf.error(v) == pytest.approx(cf.error(v), rel=1e-12) and cf.error(v) > 100.0
    # a rigid motion of the pair (the whole chain corrected by a contact) leaves both errors unchanged
    for g in (gtsam.Pose2(3.0, -1.0, 0.7), gtsam.Pose2(-20.0, 15.0, -2.5)):
        w = _values(g.compose(xi), g.compose(xj), c)
        assert lf.error(w) == pytest.approx(cf.error(v), rel=1e-9)
    # linearized at the prediction: zero error there; second-order agreement nearby, first-order gap grows
    lp = calibrated_between_linear(X(0), X(1), C(0), delta, jac, nm, xi, c)
    pred = xi.compose(gtsam.Pose2(*delta)).compose(gtsam.Pose2.Expmap(jac @ c))
    assert lp.error(_values(xi, pred, c)) == pytest.approx(0.0, abs=1e-18)
    gaps = []
    for s in (1e-2, 1e-3):
        u = _values(xi, pred.compose(gtsam.Pose2(3 * s, -2 * s, 4 * s)), c + s)
        gaps.append(abs(lp.error(u) - cf.error(u)) / cf.error(u))
    assert gaps[0] < 0.01 and gaps[1] < gaps[0] / 5  # relative gap shrinks with the offset


def test_isam2_native_odometry_matches_python_factor_within_1mm():
    """The same synthetic bump tour (calibration on, contacts from the bumper) through iSAM2 with the
    native and with the Python calibrated odometry factors: keyframe trajectories within 1 mm."""
    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=3, duration=60.0, rate=20.0)
    cfg = SmootherConfig(calibration=True)
    out = {}
    for kind in ("linear", "python"):
        sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2", odometry_factor=kind)
        replay(run, sm, run.bumper)
        out[kind] = (sm.trajectory()[1], sm.calib.copy(), len(sm.contacts))
    (pl, cl, nl), (pp, cp, npy) = out["linear"], out["python"]
    assert nl == npy >= 3 and len(pl) == len(pp) > 50
    d = np.hypot(*(pl[:, :2] - pp[:, :2]).T)
    assert d.max() < 1e-3
    np.testing.assert_allclose(cl, cp, atol=2e-3)
    # and it is a different factor: the Python one's graph is not what iSAM2 holds
    sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2")
    sm.add_odometry(0.0, np.zeros(3), np.zeros(3))
    sm.add_odometry(1.0, np.array([0.5, 0.0, 0.0]), np.zeros(3))
    assert any(isinstance(sm.factor_graph.at(i), gtsam.LinearContainerFactor) for i in range(sm.factor_graph.size()))


def test_odometry_factor_option_is_checked():
    from graphbounce.errors import ConfigError

    with pytest.raises(ConfigError, match="odometry_factor"):
        OnlineSmoother(synthetic_esdf(), np.zeros(3), None, SmootherConfig(), odometry_factor="fast")


def test_calibration_window_freezes_old_odometry(monkeypatch):
    """With a short calibration window, the betweens older than it become native BetweenFactorPose2
    (no calibration key), the live ones keep C(0), no Python factor is left inside iSAM2, and the
    trajectory stays within 1 cm of the Python factors' (all calibrated) on the same run (the
    frozen ones lose their information on the calibration: not exact)."""
    from graphbounce.smoother import native

    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=3, duration=90.0, rate=20.0)
    cfg = SmootherConfig(calibration=True)
    ref = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2", odometry_factor="python")
    replay(run, ref, run.bumper)
    monkeypatch.setattr(native.LinearOdometry, "live_window", 60)
    sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2")
    sm.native.check_every = 20
    replay(run, sm, run.bumper)
    n = sm.num_keyframes
    assert n > 80 and len(sm.contacts) == len(ref.contacts) >= 3
    lin = sm.native.odometry
    assert lin.frozen == lin.live_from > 0 and lin.live_from >= n - 1 - 60 - 20
    graph = sm.factor_graph
    kinds = {"frozen": 0, "live": 0}
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            continue
        keys = list(f.keys())
        if isinstance(f, gtsam.BetweenFactorPose2):
            kinds["frozen"] += 1
            assert gtsam.Symbol(keys[1]).index() <= n - 1 - 60
        elif isinstance(f, gtsam.LinearContainerFactor) and C(0) in keys:
            kinds["live"] += 1
            assert gtsam.Symbol(keys[0]).index() >= lin.live_from
        else:  # no Python factor inside iSAM2: free-space and contact factors are native linearizations
            assert not isinstance(f, gtsam.CustomFactor)
    assert kinds["frozen"] == lin.frozen and kinds["live"] == n - 1 - lin.frozen
    d = np.hypot(*(sm.trajectory()[1][:, :2] - ref.trajectory()[1][:, :2]).T)
    assert d.max() < 1e-2, d.max()


def test_chain_covariance_blocks_equal_the_dense_inverse():
    """The selected inversion of a pose chain with a calibration border gives the dense inverse's
    joint blocks (neighbouring poses with the border, single poses, the border); a factor on
    non-neighbouring poses is refused."""
    from graphbounce.smoother.chain_marginals import ChainCovariance, NotAChainError

    rng = np.random.default_rng(0)
    n, m, cb = 60, 4, 10_000
    dims = {k: 3 for k in range(n)} | {cb: m}
    blocks, keys_of = [rng.normal(size=(3, 3)) * 3, np.eye(m) * 2], [[0], [cb]]
    for i in range(n - 1):
        blocks.append(rng.normal(size=(3, 6 + m)))
        keys_of.append([i, i + 1, cb])
    for i in (3, 17, 40, 59):
        blocks.append(rng.normal(size=(1, 3)))
        keys_of.append([i])
    cc = ChainCovariance(blocks, keys_of, dims, list(range(n)))
    off = {k: 3 * k for k in range(n)} | {cb: 3 * n}
    h = np.zeros((3 * n + m, 3 * n + m))
    for a, ks in zip(blocks, keys_of):
        cols = np.concatenate([np.arange(off[k], off[k] + dims[k]) for k in ks])
        h[np.ix_(cols, cols)] += a.T @ a
    q = np.linalg.inv(h)
    for ks in ([5, 6, cb], [0, 1, cb], [n - 2, n - 1, cb], [17], [cb], [n - 1, n - 2]):
        cols = np.concatenate([np.arange(off[k], off[k] + dims[k]) for k in ks])
        np.testing.assert_allclose(cc.joint(ks), q[np.ix_(cols, cols)], rtol=1e-8, atol=1e-10 * np.abs(q).max())
    with pytest.raises(NotAChainError):
        ChainCovariance(blocks + [rng.normal(size=(3, 6))], keys_of + [[2, 5]], dims, list(range(n)))


def test_python_odometry_stays_nonlinear_after_a_rescue(ambiguous_run) -> None:
    """After a rescue (a batch re-solve and an iSAM2 restart), the Python-factor mode hands iSAM2 the
    nonlinear graph again: the batch's final graph holds odometry factors linearized at its
    solution (LinearContainerFactor), which iSAM2 would never relinearize. The native mode keeps
    its linearized odometry factors (re-issued by its own staleness check)."""
    for kind, linear_expected in (("python", 0), ("linear", None)):
        sm = ambiguous_run(SmootherConfig(calibration=True), odometry_factor=kind)  # the step map's ambiguous contact: a rescue
        assert len(sm.rescues) >= 1
        fg = sm.solver.isam.getFactorsUnsafe()
        kinds = [type(fg.at(i)).__name__ for i in range(fg.size()) if fg.at(i) is not None]
        if linear_expected == 0:
            assert "LinearContainerFactor" not in kinds and kinds.count("CustomFactor") > 10, kinds
        else:
            assert kinds.count("LinearContainerFactor") > 10, kinds


def test_current_pose_cov_is_the_three_calls_in_one() -> None:
    """The live publisher's one-solve accessor returns exactly what current_pose,
    current_position_cov and current_yaw_var return (before the first odometry, and mid-run with
    the calibration's joint marginal), for iSAM2 and fixed-lag."""
    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=2, duration=20.0, rate=20.0)
    for mode in ("isam2", "fixed-lag"):
        sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, SmootherConfig(calibration=True), mode=mode)
        for check in range(2):
            pose, cov, yv = sm.current_pose_cov()
            np.testing.assert_array_equal(pose, sm.current_pose())
            np.testing.assert_array_equal(cov, sm.current_position_cov())
            assert yv == sm.current_yaw_var()
            assert cov.shape == (2, 2) and yv > 0 and np.all(np.linalg.eigvalsh(cov) > 0)
            if check == 0:
                replay(run, sm, run.bumper)
