"""Collision factors: analytic Jacobians vs numerical differentiation, gtsam linearization, shape checks."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from factors import residuals as R
from factors.checks import FactorShapeError, check_jacobian, linearize_numerically, numerical_jacobian, set_jacobians
from factors.gtsam_factors import contact_distance_factor, contact_normal_factor, free_space_factor, robust_noise
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import from_array

RES = 0.05


@pytest.fixture(scope="module")
def esdf():
    """6 x 4 m room with a disc (round obstacle) and a box (corners)."""
    h, w = 80, 120
    occ = np.zeros((h, w), dtype=bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    yy, xx = np.mgrid[0:h, 0:w]
    occ |= (xx + 0.5 - 30) ** 2 + (yy + 0.5 - 40) ** 2 < 10**2
    occ[25:50, 75:95] = True
    return build_esdf(from_array(occ, RES), robot_radius=0.2)


def _points(esdf, rng, n, near_contact):
    lo = np.array([0.3, 0.3])
    hi = np.array([5.7, 3.7])
    out = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        d, _, _ = esdf.query_scalar(*p)
        if near_contact and abs(d) > 0.05:
            continue
        # stay clear of cell edges by more than the finite-difference step (bilinear kinks)
        f = (p / RES) % 1.0
        if np.any(np.minimum(f, 1 - f) < 1e-3):
            continue
        out.append(p)
    return np.array(out)


@pytest.mark.parametrize("near_contact", [False, True])
def test_jacobians_match_numerical(esdf, near_contact):
    rng = np.random.default_rng(1 if near_contact else 2)
    pts = _points(esdf, rng, 60, near_contact)
    n_normal_active = 0
    for p in pts:
        th = rng.uniform(-math.pi, math.pi)
        x = np.array([p[0], p[1], th])
        a = rng.uniform(-math.pi, math.pi)
        f = np.array([math.cos(a), math.sin(a)])
        cases = [
            (lambda q: R.contact_distance_residual_point(q, esdf), p, "point"),
            (lambda q: R.contact_distance_residual_pose(q, esdf), x, "pose"),
            (lambda q: R.contact_normal_residual_point(q, esdf, f, th), p, "point"),
            (lambda q: R.contact_normal_residual_pose(q, esdf, f), x, "pose"),
            (lambda q: R.free_space_residual_point(q, esdf, 0.1), p, "point"),
            (lambda q: R.free_space_residual_pose(q, esdf, 0.1), x, "pose"),
        ]
        for fn, s, kind in cases:
            e, j = fn(s)
            assert j.shape == (e.shape[0], 2 if kind == "point" else 3)
            jn = numerical_jacobian(lambda q: fn(q)[0], s, kind, eps=1e-7)
            np.testing.assert_allclose(j, jn, atol=2e-4, rtol=1e-4)
        n_normal_active += np.any(R.contact_normal_residual_pose(x, esdf, f)[1] != 0)
    assert n_normal_active > 40  # the normal residual is active (not gated) at most sampled points


def test_normal_gate_region(esdf):
    """Across the medial axis between the disc and the box the normal field shrinks: gated, still exact."""
    n, _ = esdf.normal(np.stack([np.linspace(2.0, 3.75, 400), np.full(400, 2.0)], -1))
    nrm = np.linalg.norm(n, axis=-1)
    assert nrm.min() < R.GATE_HI  # the medial axis is crossed
    xs = np.linspace(2.0, 3.75, 400)[(nrm > R.GATE_LO) & (nrm < R.GATE_HI)]
    assert len(xs) > 0
    f = np.array([1.0, 0.0])
    for xv in xs:
        x = np.array([xv + 1.3e-4, 2.0 + 0.7e-4, 0.3])
        e, j = R.contact_normal_residual_pose(x, esdf, f)
        jn = numerical_jacobian(lambda q: R.contact_normal_residual_pose(q, esdf, f)[0], x, "pose", eps=1e-7)
        np.testing.assert_allclose(j, jn, atol=1e-3, rtol=1e-3)
    # below the gate the residual and Jacobian vanish
    lo = np.linspace(2.0, 3.75, 400)[nrm < R.GATE_LO]
    for xv in lo:
        e, j = R.contact_normal_residual_pose(np.array([xv, 2.0, 0.0]), esdf, f)
        assert np.all(e == 0) and np.all(j == 0)


def test_residual_values(esdf):
    """Residual numbers a wrong implementation would miss: wall at x = 0.1 m -> contact at x = 0.3 m."""
    d, _ = R.contact_distance_residual_point(np.array([0.3, 2.0]), esdf)
    assert abs(d[0]) < 0.01
    d, j = R.contact_distance_residual_pose(np.array([0.5, 2.0, math.pi / 2]), esdf)
    assert abs(d[0] - 0.2) < 0.01
    # heading pi/2: body x is map y, so d/dvx = grad_y ~ 0 and d/dvy = -grad_x ~ -1
    np.testing.assert_allclose(j[0], [0.0, -1.0, 0.0], atol=0.02)
    # left wall's outward normal is +x; with theta = pi/2 a body force (0, -1) maps to (1, 0)
    e, _ = R.contact_normal_residual_pose(np.array([0.3, 2.0, math.pi / 2]), esdf, np.array([0.0, -1.0]))
    assert np.linalg.norm(e) < 0.02
    e, _ = R.contact_normal_residual_pose(np.array([0.3, 2.0, 0.0]), esdf, np.array([0.0, -1.0]))
    assert abs(np.linalg.norm(e) - math.sqrt(2)) < 0.02
    e, j = R.free_space_residual_point(np.array([0.2, 2.0]), esdf)
    assert abs(e[0] + 0.1) < 0.01 and abs(j[0, 0] - 1.0) < 0.02
    e, j = R.free_space_residual_point(np.array([2.5, 3.0]), esdf)
    assert e[0] == 0 and np.all(j == 0)


def _values(kind, s):
    v = gtsam.Values()
    if kind == "pose":
        v.insert(7, gtsam.Pose2(*s))
    else:
        v.insert(7, np.asarray(s, float))
    return v


def test_custom_factors_linearize_like_numpy(esdf):
    """gtsam's linearization of each CustomFactor equals the numpy Jacobian (test_custom_factor idiom)."""
    rng = np.random.default_rng(3)
    pts = _points(esdf, rng, 15, True)
    sig = 0.05
    for p in pts:
        th = rng.uniform(-math.pi, math.pi)
        a = rng.uniform(-math.pi, math.pi)
        f = np.array([math.cos(a), math.sin(a)])
        x = np.array([p[0], p[1], th])
        for kind, s in (("pose", x), ("point", p)):
            facs = [
                (contact_distance_factor(7, esdf, robust_noise(sig, 1, None), kind), R.contact_distance_residual_pose if kind == "pose" else R.contact_distance_residual_point, ()),
                (contact_normal_factor(7, esdf, f, robust_noise(sig, 2, None), kind, theta=th),
                 (lambda q, e_, f_=f: R.contact_normal_residual_pose(q, e_, f_)) if kind == "pose" else (lambda q, e_, f_=f, t_=th: R.contact_normal_residual_point(q, e_, f_, t_)), ()),
                (free_space_factor(7, esdf, robust_noise(sig, 1, None), 0.02, kind), R.free_space_residual_pose if kind == "pose" else R.free_space_residual_point, (0.02,)),
            ]
            v = _values(kind, s)
            for fac, fn, extra in facs:
                e, j = fn(s, esdf, *extra)
                jf = fac.linearize(v)
                A, b = jf.jacobian()
                np.testing.assert_allclose(A, j / sig, atol=1e-9)
                np.testing.assert_allclose(b, -e / sig, atol=1e-9)
                np.testing.assert_allclose(fac.unwhitenedError(v), e, atol=1e-12)
                (jnum,) = linearize_numerically(fac, v, 1e-7)
                np.testing.assert_allclose(jnum, j, atol=2e-4, rtol=1e-4)


def test_linearize_numerically_matches_between_factor():
    """The linearizeNumerically port reproduces a native factor's analytic Jacobians."""
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.05]))
    fac = gtsam.BetweenFactorPose2(1, 2, gtsam.Pose2(1.0, 0.2, 0.3), noise)
    v = gtsam.Values()
    v.insert(1, gtsam.Pose2(0.1, -0.2, 0.4))
    v.insert(2, gtsam.Pose2(1.2, 0.5, 0.9))
    A, _ = fac.linearize(v).jacobian()
    num = linearize_numerically(fac, v, 1e-6)
    sig = np.array([0.1, 0.1, 0.05])[:, None]
    np.testing.assert_allclose(np.hstack(num) / sig, A, atol=1e-6)


def test_robust_noise_downweights_outlier(esdf):
    fac_g = contact_distance_factor(7, esdf, robust_noise(0.02, 1, None))
    fac_h = contact_distance_factor(7, esdf, robust_noise(0.02, 1, "huber"))
    fac_c = contact_distance_factor(7, esdf, robust_noise(0.02, 1, "cauchy"))
    v = _values("pose", np.array([1.5, 2.0, 0.0]))  # ~1 m from any contact: a gross outlier
    eg, eh, ec = fac_g.error(v), fac_h.error(v), fac_c.error(v)
    assert eg > 500 and eh < eg / 10 and ec < eh


def test_shape_checker_raises_before_gtsam():
    with pytest.raises(FactorShapeError):
        check_jacobian(np.zeros(3), 1, 3)  # 1-D
    with pytest.raises(FactorShapeError):
        check_jacobian(np.zeros((3, 1)), 1, 3)  # transposed
    with pytest.raises(FactorShapeError):
        check_jacobian(np.zeros((1, 4)), 1, 3)  # too many columns (gtsam would accept it silently)
    with pytest.raises(FactorShapeError):
        set_jacobians([None], [np.zeros((2, 3))], np.zeros(1), [3])  # error/Jacobian rows disagree
    with pytest.raises(FactorShapeError):
        set_jacobians([None], [np.full((1, 3), np.nan)], np.zeros(1), [3])
    with pytest.raises(FactorShapeError):
        set_jacobians([None], [np.array([[0.0, np.inf, 1.0]])], np.zeros(1), [3])
    with pytest.raises(FactorShapeError):
        set_jacobians(None, [np.ones((1, 3))], np.array([np.nan]), [3])  # the error is checked for an error-only call
    # an error-only call (H None) hands no Jacobian to gtsam: they are not checked
    assert set_jacobians(None, [np.full((1, 3), np.nan)], np.zeros(1), [3]).shape == (1,)
    # finite entries whose sum overflows are finite (the fast sum test falls back to the element-wise one)
    big = np.full((1, 3), 1e308)
    assert not np.isfinite(sum(big.ravel().tolist()))
    H = [None]
    set_jacobians(H, [big], [0.0], [3])
    assert np.array_equal(H[0], big)
    H = [None]
    e = set_jacobians(H, [np.ones((1, 3))], [0.5], [3])
    assert H[0].shape == (1, 3) and e.shape == (1,)


def test_wrong_shape_in_factor_raises_not_segfaults():
    """A buggy residual inside a CustomFactor raises FactorShapeError through gtsam's linearize."""

    def bad(this, values, H):
        return set_jacobians(H, [np.zeros(3)], np.zeros(1), [3], "bad")

    fac = gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, 1.0), [7], bad)
    v = _values("pose", np.zeros(3))
    with pytest.raises(FactorShapeError):
        fac.linearize(v)


def test_calibrated_between_matches_native_and_numerical():
    """At c = 0 the calibrated odometry factor linearizes exactly like gtsam.BetweenFactorPose2;
    at c != 0 its Jacobians (including d/dc) match numerical differentiation."""
    from factors.gtsam_factors import calibrated_between_factor

    rng = np.random.default_rng(5)
    sig = np.array([0.05, 0.04, 0.02])
    noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
    for _ in range(10):
        z = rng.normal(0, [0.5, 0.3, 0.5])
        jac = rng.normal(0, 0.5, (3, 4))
        xi = rng.normal(0, [2, 2, 1])
        xj = xi + rng.normal(0, [0.5, 0.5, 0.5])
        v = gtsam.Values()
        v.insert(1, gtsam.Pose2(*xi))
        v.insert(2, gtsam.Pose2(*xj))
        v.insert(3, np.zeros(4))
        fac = calibrated_between_factor(1, 2, 3, z, jac, noise)
        nat = gtsam.BetweenFactorPose2(1, 2, gtsam.Pose2(*z), noise)
        np.testing.assert_allclose(fac.unwhitenedError(v), nat.unwhitenedError(v), atol=1e-12)
        A, b = fac.linearize(v).jacobian()
        An, bn = nat.linearize(v).jacobian()
        np.testing.assert_allclose(A[:, :6], An, atol=1e-9)
        np.testing.assert_allclose(b, bn, atol=1e-9)
        v.update(3, rng.normal(0, 0.05, 4))
        A, _ = fac.linearize(v).jacobian()
        num = linearize_numerically(fac, v, 1e-6)
        np.testing.assert_allclose(A, np.hstack(num) / sig[:, None], atol=1e-5, rtol=1e-5)
