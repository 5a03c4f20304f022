"""Contacts on one wall face share the map normal's error (graphbounce.smoother.faces and
KeyframeGraph.face_normal_sigma): repeated bumps of one rasterised straight wall must not shrink the
posterior along the wall, bumps on two faces must."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import OccupancyMap
from graphbounce.errors import ConfigError
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.faces import contact_face, face_information, same_patch, shared_face_sigma
from graphbounce.smoother.graph import ContactRecord, KeyframeGraph, X

RES = 0.05
NA = np.array([-0.3, 1.0]) / np.hypot(0.3, 1.0)  # the diagonal face's outward normal
TA = np.array([NA[1], -NA[0]])  # along it


@pytest.fixture(scope="module")
def esdf():  # type: ignore[no-untyped-def]
    """A 5 m room: a rasterised diagonal wall y < 0.3 x + 1 (its ESDF normal wiggles from cell to
    cell) and a vertical wall x > 3.8 (a second face)."""
    h = w = 100
    yy, xx = np.mgrid[0:h, 0:w]
    cx, cy = (xx + 0.5) * RES, (yy + 0.5) * RES
    g = np.zeros((h, w), np.int8)
    g[(cy < 0.3 * cx + 1.0) | (cx > 3.8)] = 100
    g[:2, :] = g[-2:, :] = g[:, :2] = 100
    return build_esdf(OccupancyMap(g, RES), robot_radius=0.2)


def _on_face(esdf, p: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    for _ in range(20):
        d, gx, gy = esdf.query_scalar(float(p[0]), float(p[1]))
        p = p - d * np.array([gx, gy])
    return p


def _along_sigma(esdf, bumps: list[np.ndarray], shared: bool, direction_sigma: float = 0.02) -> float:  # type: ignore[no-untyped-def]
    """1-sigma (m) along the diagonal face of the last keyframe after one contact per keyframe at the
    map points ``bumps`` (the robot backs off and returns between them: 5 mm / 5 mrad odometry),
    prior 0.3 m / 0.01 rad (a gyro heading) on the first; every contact through KeyframeGraph's own factors and sigmas."""
    cfg = replace(SmootherConfig(), face_shared_normal=shared, contact_normal_floor=0.03, robust=None)
    kg = KeyframeGraph(esdf, cfg, np.zeros(3), np.eye(3) * 1e-4)
    own = cfg.contact_normal_sigma_of(direction_sigma)
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    g.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*bumps[0], 0.0), gtsam.noiseModel.Diagonal.Sigmas(np.array([0.3, 0.3, 0.01]))))
    for k, p in enumerate(bumps):
        v.insert(X(k), gtsam.Pose2(float(p[0]), float(p[1]), 0.0))
        if k:
            d = bumps[k] - bumps[k - 1]
            g.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(float(d[0]), float(d[1]), 0.0),
                                           gtsam.noiseModel.Diagonal.Sigmas(np.array([0.005, 0.005, 0.005]))))
        _, gx, gy = esdf.query_scalar(float(p[0]), float(p[1]))
        face, sn = kg.face_normal_sigma(p, own)
        f_body = np.array([gx, gy])  # heading 0: the force along the map normal
        for fac in kg.contact_factors(k, f_body, normal_sigma=sn):
            g.add(fac)
        kg.contacts.append(ContactRecord(t=float(k), k=k, direction=f_body, normal_sigma=sn, face=face,
                                         own_sigma=None if face is None else own))
    cov = gtsam.Marginals(g, v).marginalCovariance(X(len(bumps) - 1))
    return float(np.sqrt(TA @ cov[:2, :2] @ TA))


def test_face_information_telescopes_and_is_bounded_by_the_shared_error() -> None:
    floor, s = 0.03, float(np.hypot(0.02, 0.03))
    # one contact: its own information; n contacts: 1 / (floor^2 + v / n), never above 1 / floor^2
    assert face_information([s], floor) == pytest.approx(1 / s**2)
    for n in (2, 5, 50):
        assert face_information([s] * n, floor) == pytest.approx(1 / (floor**2 + (s**2 - floor**2) / n))
        assert face_information([s] * n, floor) < 1 / floor**2
    sig = [s] + [shared_face_sigma(s, [s] * k, floor) for k in range(1, 6)]
    assert sig[0] == s and all(b > a for a, b in zip(sig, sig[1:]))  # each later bump carries less
    assert sum(1 / x**2 for x in sig) == pytest.approx(face_information([s] * 6, floor))
    # the map error alone (no independent part): a second contact adds nothing
    assert shared_face_sigma(floor, [floor], floor) == 10.0


def test_face_patch_from_the_map(esdf) -> None:  # type: ignore[no-untyped-def]
    pa = _on_face(esdf, np.array([1.7, 1.9]))
    fa = contact_face(esdf, pa + 0.05 * NA)  # 5 cm off the wall: projected onto it
    assert fa is not None and abs(float(esdf.query_scalar(*fa.point)[0])) < 1e-3
    assert float(fa.normal @ NA) > np.cos(0.1)
    fa2 = contact_face(esdf, _on_face(esdf, pa + 0.4 * TA))
    fb = contact_face(esdf, _on_face(esdf, np.array([3.5, 2.5])))
    assert same_patch(fa, fa2, 0.2, 1.0, 0.1)
    assert not same_patch(fa, contact_face(esdf, _on_face(esdf, pa + 1.5 * TA)), 0.2, 1.0, 0.1)  # too far along
    assert not same_patch(fa, fb, 0.2, 1.0, 0.1)  # another normal
    with pytest.raises(ConfigError, match="face_length"):
        SmootherConfig(face_length=0.0)


def test_repeated_bumps_of_one_face_do_not_narrow_the_along_wall_posterior(esdf) -> None:  # type: ignore[no-untyped-def]
    pa = _on_face(esdf, np.array([1.7, 1.9]))
    # six bumps within 4 cm of each other on the rasterised diagonal (what a confirming loop does)
    rep = [_on_face(esdf, pa + s * TA) for s in (0.0, 0.01, -0.01, 0.02, 0.0, 0.03)]
    one = _along_sigma(esdf, rep[:1], shared=True)
    assert _along_sigma(esdf, rep[:1], shared=False) == pytest.approx(one)  # the first bump is unchanged
    assert one < 0.2  # the wiggle does inform one contact (else this test could not fail)
    for bumps in (rep, [pa] * 6):  # spread over 3 cm, and six at one spot
        # shared: six bumps of one face carry at most what the map error allows: within 1.25 of one bump
        assert _along_sigma(esdf, bumps, shared=True) > one / 1.25
        # independent treatment collapses it (what the loop did): a wrong implementation fails above
        assert _along_sigma(esdf, bumps, shared=False) < one / 1.5
    # a bump on a second face (the vertical wall) still tightens the along-diagonal extent
    pb = _on_face(esdf, np.array([3.5, 2.5]))
    two_faces = _along_sigma(esdf, [rep[0], pb], shared=True)
    assert two_faces < 0.5 * one


def test_a_restarted_smoother_keeps_the_faces_its_prior_holds(esdf) -> None:  # type: ignore[no-untyped-def]
    """The loop's inflate restarts the smoother from its posterior: a bump of a face bumped before the
    restart is not a first, independent contact of that face."""
    from graphbounce.nav.estimators import ConsistentSmoother
    from graphbounce.smoother.online import OnlineSmoother

    pa = _on_face(esdf, np.array([1.7, 1.9]))
    cfg = replace(SmootherConfig(), face_shared_normal=True, contact_normal_floor=0.03)
    own = cfg.contact_normal_sigma_of(0.02)
    sm = OnlineSmoother(esdf, np.array([pa[0], pa[1] + 0.3, 0.0]), np.diag([0.01, 0.01, 1e-4]), cfg)
    cs = ConsistentSmoother(sm)
    cs.add_odometry(0.0, np.zeros(3), np.zeros(3))
    face, sn = sm.keyframe_graph.face_normal_sigma(pa, own)
    assert sn == own
    sm.contacts.append(ContactRecord(t=0.0, k=0, direction=NA.copy(), normal_sigma=sn, face=face, own_sigma=own))
    cs.inflate(np.eye(2) * 0.01)
    new = cs.smoother
    assert new is not sm and len(new.contacts) == 0
    _, sn2 = new.keyframe_graph.face_normal_sigma(_on_face(esdf, pa + 0.02 * TA), own)
    assert sn2 == pytest.approx(shared_face_sigma(own, [own], 0.03)) and sn2 > 2 * own
    # another face is still a first contact after the restart
    assert new.keyframe_graph.face_normal_sigma(_on_face(esdf, np.array([3.5, 2.5])), own)[1] == own
