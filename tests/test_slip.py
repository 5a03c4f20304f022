"""Contacts that a rescue drops are accounted for, and the covariance of a noisy low-rate robot is consistent."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.evaluation import evaluate_estimate
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import ContactRecord, KeyframeGraph


def test_a_contact_the_rescue_drops_is_rejected_with_its_keyframe():
    """``keep_contacts`` (the rescue's outlier verdict) moves a dropped contact to the rejected list
    with reason "outlier" and its keyframe, so that it is counted and re-tested by the next batch
    solve (:meth:`KeyframeGraph.candidate_contacts`); kept contacts and earlier rejections stay."""
    kg = KeyframeGraph(None, SmootherConfig(), np.zeros(3), np.eye(3) * 1e-4)  # type: ignore[arg-type]
    a = ContactRecord(t=1.0, k=3, direction=np.array([1.0, 0.0]), normal_sigma=0.02)
    b = ContactRecord(t=2.0, k=7, direction=np.array([0.0, 1.0]), normal_sigma=None)
    c = ContactRecord(t=3.0, k=9, direction=np.array([-1.0, 0.0]), normal_sigma=0.03)
    kg.contacts = [a, b, c]
    kg.keep_contacts([True, False, True])
    assert [r.t for r in kg.contacts] == [1.0, 3.0]
    assert len(kg.contacts_rejected) == 1
    r = kg.contacts_rejected[0]
    assert (r.t, r.k, r.reason, r.normal_sigma) == (2.0, 7, "outlier", None)
    assert np.array_equal(r.direction, [0.0, 1.0])
    cands = kg.candidate_contacts()
    assert [k for k, _, _ in cands] == [3, 9, 7]  # accepted first, then the re-testable rejection
    kg.keep_contacts([True, True, True])  # the rejection's flag is not the accepted list's
    assert len(kg.contacts) == 2 and len(kg.contacts_rejected) == 1


def _zoo_run(profile: int, map_name: str, seed: int):
    from graphbounce.sim import bundled_map_path, default_map_path
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    path = default_map_path() if map_name == "room" else bundled_map_path(map_name)
    run = run_scenario("bump-tour", seed, map_path=path, robot=replace(random_robot(profile), name=f"random-{profile}"),
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    return run, build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))


def test_every_detected_contact_is_used_or_rejected_with_a_reason():
    """random-2 on depot, seed 1 (25 Hz odometry, 3.3x its noise): the online pass's rescue drops
    its fifth contact as an outlier. It used to vanish ("not used (no reason given)"); now it is
    reported with a reason and the counts add up."""
    from graphbounce.smoother.localize import localize_run

    run, esdf = _zoo_run(2, "depot", 1)
    est = localize_run(run, esdf, "batch", SmootherConfig(), covariance=False)
    rep = est.extras["contact_report"]
    assert rep["found"] == 6
    assert "not used (no reason given)" not in rep["dropped"], rep
    reasons = est.extras["rejection_reasons"]
    assert est.contacts_used + sum(reasons.values()) == est.contacts_detected, (est.contacts_used, reasons)
    assert est.contacts_used == 6 or reasons.get("outlier", 0) >= 1, reasons


def test_noisy_low_rate_robot_covariance_is_consistent():
    """random-2 (omni, 25 Hz odometry, 3.3x the white odometry noise, 0.24 m/s^2 IMU noise) on the
    room, seeds 0-2: batch's mean position NEES (two degrees of freedom) is inside [0.95, 4.0], a
    band that a covariance 3x too small or 3x too large misses (docs/zoo-slip.md has the runs)."""
    from graphbounce.smoother.localize import localize_run

    nees = []
    for seed in (0, 1, 2):
        run, esdf = _zoo_run(2, "room", seed)
        est = localize_run(run, esdf, "batch", SmootherConfig())
        nees.append(evaluate_estimate(est, run.ground_truth).nees["mean"])
    assert 0.95 < float(np.mean(nees)) < 4.0, nees
