"""Bounce planner: uncertainty algebra, collision checks, searches (Alg. 1 vs Pareto), reasons, maps, CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.core.noise import OdometryNoise
from graphbounce.core.worlds import box_room, corridor, random_cluttered
from graphbounce.errors import ConfigError
from planner import BouncePlanner, PlannerConfig
from planner.roadmap import free_pair
from planner.search import search_alg1, search_pareto
from planner.uncertainty import (
    contact_update,
    cov_to_vec,
    iso_vec,
    propagate,
    propagate_fixed_rate,
    uncertainty,
    vec_to_cov,
)

REPO = Path(__file__).resolve().parents[1]


# --- uncertainty algebra -------------------------------------------------------------------------
def test_propagation_matches_closed_form_for_straight_edge() -> None:
    noise = OdometryNoise(xy_per_sqrt_m=0.05, xy_per_sqrt_s=0.01)
    P0 = np.array([[0.010, 0.002], [0.002, 0.004]])
    L, v = 3.7, 0.3
    # closed form: P0 + (a^2 L + b^2 L / v) I
    var = 0.05**2 * L + 0.01**2 * L / v
    expected = P0 + var * np.eye(2)
    got = vec_to_cov(propagate(cov_to_vec(P0), L, noise, v))
    np.testing.assert_allclose(got, expected, atol=1e-15)
    P, unc = propagate_fixed_rate(P0, L, noise, v, rate_hz=10.0)
    np.testing.assert_allclose(P, expected, atol=1e-12)
    assert len(unc) == math.ceil(L / v * 10.0)
    assert np.all(np.diff(unc) > 0)  # grows monotonically: the end value is the edge's maximum
    lam = np.linalg.eigvalsh(expected).max()
    assert unc[-1] == pytest.approx(math.sqrt(lam), abs=1e-12)
    assert float(uncertainty(cov_to_vec(expected))) == pytest.approx(math.sqrt(lam), abs=1e-12)


def test_contact_update_matches_hand_computed_ekf_step() -> None:
    P = np.array([[0.04, 0.01], [0.01, 0.02]])
    n = np.array([0.6, 0.8])
    sigma = 0.02
    # by hand: P H^T = (0.032, 0.022); S = 0.6*0.032 + 0.8*0.022 + 0.0004 = 0.0372;
    # P+ = P - (P H^T)(P H^T)^T / S
    expected = np.array([[0.04 - 0.001024 / 0.0372, 0.01 - 0.000704 / 0.0372], [0.01 - 0.000704 / 0.0372, 0.02 - 0.000484 / 0.0372]])
    np.testing.assert_allclose(expected, [[0.0124731183, -0.0089247312], [-0.0089247312, 0.0069892473]], atol=1e-9)
    got = vec_to_cov(contact_update(cov_to_vec(P), n, sigma))
    np.testing.assert_allclose(got, expected, atol=1e-12)
    # Eq. 7e form
    H = n[None, :]
    K = P @ H.T / (H @ P @ H.T + sigma**2)
    np.testing.assert_allclose(got, (np.eye(2) - K @ H) @ P, atol=1e-12)
    # information only along the normal: the tangent's information is unchanged
    t = np.array([-0.8, 0.6])
    Ip, Iq = np.linalg.inv(P), np.linalg.inv(got)
    assert t @ Iq @ t == pytest.approx(t @ Ip @ t, rel=1e-9)
    assert n @ Iq @ n == pytest.approx(n @ Ip @ n + 1 / sigma**2, rel=1e-9)
    # isotropic prior: the tangential variance is untouched, the normal one drops to ~sigma^2
    iso = vec_to_cov(contact_update(iso_vec(0.2), np.array([1.0, 0.0]), sigma))
    assert iso[1, 1] == pytest.approx(0.04, abs=1e-15)
    assert iso[0, 0] == pytest.approx(0.04 * sigma**2 / (0.04 + sigma**2), rel=1e-12)


# --- searches on a hand-made graph: where Alg. 1 fails or is longer and Pareto is not -------------
class _Graph:
    """S=0, X=1, B1=2 (bounce, normal +x), B2=3 (bounce, normal +y), G=4, Y=5."""

    def __init__(self, with_y: bool) -> None:
        self.points = np.zeros((6, 2))
        self.is_bounce = np.array([False, False, True, True, False, False])
        self.normals = np.array([[0, 0], [0, 0], [1, 0], [0, 1], [0, 0], [0, 0]], dtype=float)
        self.start, self.goal = 0, 4
        e = {0: [(1, 1.0), (2, 1.5)], 1: [(4, 1.5)], 2: [(3, 0.3)], 3: [(1, 1.0)], 4: [], 5: [(4, 1.6)]}
        if with_y:
            e[3].append((5, 1.0))
        self.edges = {k: (np.array([j for j, _ in v], dtype=np.int64), np.array([w for _, w in v], float)) for k, v in e.items()}
        # the searches' CSR interface (rows sorted by length); no reach pruning: next bounce at distance 0
        self.indptr = np.concatenate([[0], np.cumsum([len(e[k]) for k in range(6)])]).astype(np.int64)
        rows = [sorted(e[k], key=lambda jw: (jw[1], jw[0])) for k in range(6)]
        self.indices = np.array([j for r in rows for j, _ in r], dtype=np.int64)
        self.lengths = np.array([w for r in rows for _, w in r], dtype=float)
        self.next_bounce = np.zeros(6)

    def neighbours(self, i: int):
        return self.edges[i]

    def heuristic(self) -> np.ndarray:
        return np.zeros(6)


Q_PER_M, SIG_C, THR = 0.01, 0.01, 0.2
START = iso_vec(math.sqrt(0.02))


def test_alg1_fails_where_pareto_succeeds() -> None:
    g = _Graph(with_y=False)
    a = search_alg1(g, START, THR, Q_PER_M, SIG_C)
    assert not a.found  # X is closed with the short, uncertain label; the certain route via B1, B2 is lost
    p = search_pareto(g, START, THR, Q_PER_M, SIG_C, max_labels=4)
    assert p.found and p.nodes == [0, 2, 3, 1, 4]
    assert p.length == pytest.approx(4.3)
    assert p.evicted == 0
    # goal covariance by hand: B1 sets xx = 0.035 R / (0.035 + R) (R = 1e-4), then +0.003 (to B2),
    # +0.01 (to X), +0.015 (to G); B2 resets yy, so xx is the major axis at the goal
    xx = 0.035 * 1e-4 / 0.0351 + 0.003 + 0.01 + 0.015
    assert float(uncertainty(p.cov_post[-1])) == pytest.approx(math.sqrt(xx), abs=1e-12)
    assert float(uncertainty(p.cov_pre).max()) < THR


def test_alg1_longer_than_pareto() -> None:
    g = _Graph(with_y=True)
    a = search_alg1(g, START, THR, Q_PER_M, SIG_C)
    p = search_pareto(g, START, THR, Q_PER_M, SIG_C, max_labels=4)
    assert a.found and a.nodes == [0, 2, 3, 5, 4] and a.length == pytest.approx(4.4)
    assert p.found and p.nodes == [0, 2, 3, 1, 4] and p.length == pytest.approx(4.3)


# --- worlds and maps -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def corridor_planner() -> BouncePlanner:
    esdf = build_esdf(corridor(12.0, 1.2, 0.05), robot_radius=0.2)
    return BouncePlanner(esdf, PlannerConfig())


@pytest.mark.parametrize("axis", [1, 0])
def test_corridor_bounce_on_the_wall_that_reduces_the_growing_axis(corridor_planner: BouncePlanner, axis: int) -> None:
    bp = corridor_planner
    big, small = 0.15**2, 0.01**2
    P0 = np.diag([small, big]) if axis == 1 else np.diag([big, small])
    start, goal = (0.8, 0.0), (11.2, 0.0)
    thr = 0.165
    free = bp.shortest_path(start, goal)
    assert free.found and free.bounces == 0
    # without a bounce the large axis exceeds the threshold within the corridor
    assert math.sqrt(big + bp.q_per_m * 10.4) > thr
    res = bp.plan(start, goal, thr, start_cov=P0)
    assert res.found, res.message
    assert res.bounces >= 1
    assert res.goal_uncertainty < thr and res.max_uncertainty < thr
    bounces = [w for w in res.waypoints if w.bounce]
    # axis 1 (y grows): side walls (normal +-y); axis 0 (x grows): end walls (normal +-x)
    first = bounces[0]
    assert abs(first.normal[axis]) > 0.95, first.normal
    before = first.uncertainty_before
    assert before < thr and first.cov[axis, axis] < 0.03**2  # that axis collapses to ~contact sigma
    if axis == 1:
        assert first.x < 0.8 + (thr**2 - big) / bp.q_per_m + 0.05  # placed before sigma_y reaches the threshold
        assert all(abs(w.normal[1]) > 0.95 for w in bounces)


def test_infeasible_threshold_reports_reason_and_smallest_feasible(corridor_planner: BouncePlanner) -> None:
    bp = corridor_planner
    start, goal = (0.8, 0.0), (11.2, 0.0)
    res = bp.plan(start, goal, 0.04, start_sigma=0.03)
    assert not res.found and res.reason == "threshold_infeasible"
    lam = res.min_feasible_threshold
    # previous implementation (commit 1781199d6f): 0.11738256542888585 m
    assert lam is not None and 0.11738256542888585 * 0.97 <= lam <= 0.11738256542888585 * 1.03
    ok = bp.plan(start, goal, lam * 1.01 + 1e-4, start_sigma=0.03)
    assert ok.found and ok.max_uncertainty < lam * 1.01 + 1e-4
    assert ok.max_uncertainty >= lam - 1e-3  # nothing much better exists on this roadmap
    d = res.to_dict()
    assert d["found"] is False and d["reason"] == "threshold_infeasible" and d["min_feasible_threshold_m"] == pytest.approx(lam)
    # the start's own uncertainty already above the threshold
    r2 = bp.plan(start, goal, 0.02, start_sigma=0.05)
    assert not r2.found and r2.reason == "threshold_infeasible" and r2.min_feasible_threshold >= 0.05


def test_collision_and_unreachable_reasons() -> None:
    esdf = build_esdf(box_room(6.0, 4.0, 0.05, box=(2.8, -0.5, 3.2, 4.5)), robot_radius=0.2)
    bp = BouncePlanner(esdf)
    r = bp.plan((1.0, 2.0), (5.0, 2.0), 0.5)
    assert not r.found and r.reason == "unreachable"
    r = bp.plan((3.0, 2.0), (5.0, 2.0), 0.5)
    assert not r.found and r.reason == "start_in_collision"
    r = bp.plan((1.0, 2.0), (1.0, 0.05), 0.5)
    assert not r.found and r.reason == "goal_in_collision"
    r = bp.plan((1.0, 2.0), (1.5, 3.0), 0.5)
    assert r.found and r.reason == "ok" and r.bounces == 0


def test_accelerated_segment_check_equals_dense_sampling() -> None:
    esdf = build_esdf(random_cluttered(3, size_m=10.0, n_obstacles=10, keep_free=()), robot_radius=0.2)
    bp = BouncePlanner(esdf)
    rm = bp.roadmap
    rng = np.random.default_rng(1)
    cfg = rm.config
    res = esdf.map.resolution
    for _ in range(4):
        a, _ = free_pair(esdf, rng, min_clearance=0.1)
        b = rng.uniform(-4.5, 4.5, (300, 2))
        base_a = float(rng.choice([0.0, cfg.edge_clearance]))
        base_b = rng.choice([0.0, cfg.edge_clearance], 300)
        fast = rm.segments_free(a, b, base_a, base_b)
        dense = np.empty(300, dtype=bool)
        for k in range(300):
            L = float(np.hypot(*(b[k] - a)))
            P = 4  # probe stride of the accelerated check (roadmap._PROBE)
            n = int(P * max(np.ceil(L / (P * cfg.check_step_cells * res * cfg.coarse_factor)), 1)) * cfg.coarse_factor
            t = np.linspace(0.0, 1.0, max(n, 1) + 1)
            d = esdf.value(a + t[:, None] * (b[k] - a))
            s = t * L
            thr = np.minimum(np.minimum(cfg.edge_clearance, base_a - rm.tol + rm.slope * s), base_b[k] - rm.tol + rm.slope * (L - s))
            dense[k] = bool(np.all(d > thr))
            assert L / max(n, 1) < 0.5 * res
        assert np.array_equal(fast, dense)
        assert 0 < fast.sum() < 300


@pytest.fixture(scope="module")
def fig7_case() -> tuple:
    from graphbounce.reproduce import fig7

    occ, esdf = fig7.build_world(0)
    bp = fig7.build_planner(esdf)
    return occ, esdf, bp


def test_fig7_regime_loose_and_tight(fig7_case) -> None:
    """As in Fig. 7: no bounce at 0.26 m (goal ~0.25 m), several at 0.19 m, goal always below the threshold."""
    _, _, bp = fig7_case
    loose = bp.plan((-5.0, 1.0), (4.0, -3.0), 0.26)
    assert loose.found and loose.bounces == 0 and 0.23 < loose.goal_uncertainty < 0.26
    tight = bp.plan((-5.0, 1.0), (4.0, -3.0), 0.19)
    assert tight.found and tight.bounces >= 2 and tight.goal_uncertainty < 0.19 and tight.max_uncertainty < 0.19
    assert tight.length > loose.length
    from dataclasses import replace

    fast = BouncePlanner(bp.esdf, replace(bp.config, diagnose_failures=False), roadmap=bp.roadmap)
    a1 = fast.plan((-5.0, 1.0), (4.0, -3.0), 0.19, search="alg1")
    assert not a1.found or a1.length > tight.length  # Alg. 1 fails here or finds a longer path


_OBSTACLE_TREES: dict = {}


def _square_distance(occ, pts: np.ndarray) -> np.ndarray:
    """Distance (m) from points to the nearest occupied cell square, from the raw grid."""
    hit = _OBSTACLE_TREES.get(id(occ))
    if hit is None or hit[0] is not occ:
        mask = occ.obstacle_mask()
        # include a ring of "outside" cells: beyond the map counts as obstacle
        ii, jj = np.nonzero(np.pad(mask, 1, constant_values=True))
        centres = occ.cell_to_world(np.stack([ii - 1, jj - 1], axis=-1))
        _OBSTACLE_TREES.clear()  # one map at a time
        hit = _OBSTACLE_TREES[id(occ)] = (occ, cKDTree(centres), centres)
    _, tree, centres = hit
    pts = np.atleast_2d(pts)
    _, idx = tree.query(pts, k=16)
    c = centres[idx]
    half = occ.resolution / 2
    dx = np.maximum(np.abs(pts[:, None, 0] - c[..., 0]) - half, 0.0)
    dy = np.maximum(np.abs(pts[:, None, 1] - c[..., 1]) - half, 0.0)
    return np.hypot(dx, dy).min(axis=1)


def _assert_plan_edges_valid(occ, esdf, bp: BouncePlanner, res) -> None:
    """Every edge of ``res`` clears the raw grid by the robot radius (touching only at bounces), every
    bounce is a real contact approached within 60 deg of the inward normal, and the predicted
    uncertainties follow the propagation rule."""
    r = esdf.robot_radius
    step = occ.resolution / 10
    wps = res.waypoints
    for a, b in zip(wps[:-1], wps[1:]):
        pa, pb = np.array([a.x, a.y]), np.array([b.x, b.y])
        L = float(np.hypot(*(pb - pa)))
        t = np.linspace(0.0, 1.0, int(L / step) + 2)
        pts = pa + t[:, None] * (pb - pa)
        s = t * L
        dist = _square_distance(occ, pts)
        near = np.zeros_like(s, dtype=bool)
        if a.bounce:
            near |= s < 0.35
        if b.bounce:
            near |= (L - s) < 0.35
        assert np.all(dist[~near] >= r), (a, b, dist[~near].min())
        assert np.all(dist[near] >= r - occ.resolution)  # touching, not penetrating
        if b.bounce:
            u = (pb - pa) / L
            assert abs(_square_distance(occ, pb[None])[0] - r) < 1.5 * occ.resolution  # a contact
            # driving on hits it (the planner checks 2 cells on the smoothed ESDF; the raw pixel boundary
            # may sit up to 1.5 cells further, as the contact check above allows)
            assert _square_distance(occ, (pb + 3.5 * occ.resolution * u)[None])[0] < r
            assert -u @ b.normal >= math.cos(math.radians(60.0)) - 1e-9
            np.testing.assert_allclose(b.approach, u, atol=1e-12)
    # predicted uncertainties are consistent with the propagation rule
    prev = wps[0].cov
    for a, b in zip(wps[:-1], wps[1:]):
        L = math.hypot(b.x - a.x, b.y - a.y)
        pre = vec_to_cov(propagate(cov_to_vec(a.cov), L, bp.config.noise, bp.config.speed))
        assert float(uncertainty(cov_to_vec(pre))) == pytest.approx(b.uncertainty_before, abs=1e-9)
        prev = b.cov
    assert prev is wps[-1].cov
    assert res.max_uncertainty < res.threshold and res.goal_uncertainty < res.threshold


def test_every_returned_edge_is_collision_free_on_a_fine_grid(fig7_case) -> None:
    occ, esdf, bp = fig7_case
    res = bp.plan((-5.0, 1.0), (4.0, -3.0), 0.2, start_sigma=0.05)
    assert res.found and res.bounces >= 2 and res.goal_uncertainty < 0.2 and res.max_uncertainty < 0.2
    _assert_plan_edges_valid(occ, esdf, bp, res)


def test_raw_grid_check_removes_edges_the_field_check_lets_too_close_on_a_coarse_grid() -> None:
    """At 0.2 m cells the interpolated ESDF exceeds the distance to the occupied squares by more than the 0.05 m edge
    clearance near pixel corners: the field check alone returns a shortest path and a plan passing 2.6 cm closer than
    the radius; with the raw-grid check those edges are not in the roadmap (filtered when it is built, the start's and
    goal's when they are attached), the searches never return one (no repair needed) and every returned edge passes the
    raw checks."""
    from dataclasses import replace

    from planner.rawgrid import RawClearance

    occ = random_cluttered(1, size_m=8.0, resolution=0.2, n_obstacles=10, keep_free=((-2.5, 0.5),), obstacle_size=(0.6, 1.6))
    esdf = build_esdf(occ, robot_radius=0.2)
    cfg = PlannerConfig(cache=False, progress=False)
    bp = BouncePlanner(esdf, cfg)
    old = BouncePlanner(esdf, replace(cfg, raw_check=False))
    assert old.roadmap.contact_zone is None and bp.roadmap.contact_zone == cfg.contact_zone
    assert bp.roadmap.edges_raw_failed >= 1 and bp.roadmap.n_edges < old.roadmap.n_edges
    with pytest.raises(ConfigError):
        BouncePlanner(esdf, cfg, roadmap=old.roadmap)  # a roadmap without the raw-grid filter is refused
    from planner import build_roadmap

    with pytest.raises(ConfigError, match="contact_zone"):
        build_roadmap(esdf, cache=False, contact_zone=-0.1)
    s, g = (-3.1, -1.9), (2.9, 0.1)
    before = old.shortest_path(s, g)
    with pytest.raises(AssertionError):
        _assert_plan_edges_valid(occ, esdf, old, before)
    wps = before.path_xy()
    worst = min(_square_distance(occ, a + np.linspace(0.0, 1.0, 400)[:, None] * (b - a)).min() for a, b in zip(wps[:-1], wps[1:]))
    assert worst < 0.2 - 0.02
    sp = bp.shortest_path(s, g)
    assert sp.found and sp.repaired_edges == 0
    _assert_plan_edges_valid(occ, esdf, bp, sp)
    assert before.length < sp.length < 1.05 * before.length  # the detour round the corner is short
    thr = before.max_uncertainty  # needs a bounce (the shortest path ends at this uncertainty)
    plan_old = old.plan(s, g, thr, start_sigma=0.05)
    with pytest.raises(AssertionError):
        _assert_plan_edges_valid(occ, esdf, old, plan_old)
    for f in (1.0, 0.8):
        r = bp.plan(s, g, f * thr, start_sigma=0.05)
        assert r.found and r.bounces >= 1, r.message
        _assert_plan_edges_valid(occ, esdf, bp, r)
    assert bp.plan(s, g, thr, start_sigma=0.05).repaired_edges == 0
    # every kept roadmap edge passes the check (both directions); the field-only roadmap's edges that fail it are all gone
    rm, rc = bp.roadmap, bp.roadmap.raw_clearance()
    src = np.repeat(np.arange(rm.n), np.diff(rm.indptr))
    con = rm.is_bounce
    assert np.all(rc.segments_clear(rm.points[src], rm.points[rm.indices], con[src], con[rm.indices], 0.2, cfg.contact_zone))
    assert np.all(rc.segments_clear(rm.points[rm.indices], rm.points[src], con[rm.indices], con[src], 0.2, cfg.contact_zone))
    osrc = np.repeat(np.arange(old.roadmap.n), np.diff(old.roadmap.indptr))
    odst = old.roadmap.indices
    fail = ~rc.segments_clear(rm.points[osrc], rm.points[odst], con[osrc], con[odst], 0.2, cfg.contact_zone)
    kept = set(zip(src.tolist(), rm.indices.tolist()))
    assert fail.sum() >= 2 and not any((u, v) in kept for u, v in zip(osrc[fail].tolist(), odst[fail].tolist()))
    # the distances agree with the brute-force distance to the squares (0 off the map), and so does the path test
    rng = np.random.default_rng(3)
    pts = rng.uniform(-4.5, 4.5, size=(4000, 2))
    on = np.all(np.abs(pts) < 4.0, axis=1)
    raw = RawClearance(occ)
    got = raw.distance(pts)
    np.testing.assert_allclose(got[on], _square_distance(occ, pts[on]), atol=1e-12)
    assert np.all(got[~on] == 0.0)
    a, b = pts[:-1:2][:150], pts[1::2][:150]
    ok = np.array([raw.path_clear(np.stack([p, q]), np.zeros(2, bool), 0.2, 0.35)[0] for p, q in zip(a, b)])
    brute = np.array([_square_distance(occ, p + np.linspace(0.0, 1.0, 1000)[:, None] * (q - p)).min() >= 0.2 for p, q in zip(a, b)])
    assert ok.sum() >= 5 and np.all(brute[ok])  # never passes an edge the dense brute force fails


def test_roadmap_is_reused_across_queries(fig7_case) -> None:
    _, esdf, bp = fig7_case
    r1 = bp.plan((-5.0, 1.0), (4.0, -3.0), 0.22)
    checked = bp.roadmap.edges_checked
    r2 = bp.plan((-5.0, 1.0), (4.0, -3.0), 0.22)
    assert bp.roadmap.edges_checked == checked  # every roadmap edge came from the cache
    assert r1.length == r2.length and r1.bounces == r2.bounces
    r3 = bp.plan((-5.3, 0.7), (4.0, -3.0), 0.22)  # a replan from nearby reuses most edges
    assert r3.found
    assert bp.roadmap.edges_checked - checked < checked


# The free_pair(rng 7) queries of every shared map at 0.9 x the shortest path's uncertainty, with the
# results of the planner of commit 1781199d6f3845ec9f413a4f28700140da417ff8: (start, goal, threshold, reference).
SHARED_MAP_REFERENCE = {
    "tb3_sandbox": ((-0.125, 1.9250000000000007), (0.7750000000000004, -1.9749999999999996), 0.13923194258616642, (4.694415449351686, 2)),
    "depot": ((11.375, 9.775), (6.7250000000000005, 10.975000000000001), 0.14538695051517325, ("threshold_infeasible", 0.15664311090588307)),
    "warehouse": ((-1.9450000000000003, 20.464999999999996), (2.8549999999999986, 19.924999999999997), 0.14576881125356067, ("threshold_infeasible", 0.15675839428474228)),
    "willow": ((21.950000000000003, 39.95), (18.150000000000002, 38.650000000000006), 0.13419665016862883, (5.338795273467162, 2)),
    "stata_basement": ((-4.04932626299618, 25.33846950668831), (-8.483396862056289, 26.05113234601047), 0.14106093890871602, ("threshold_infeasible", 0.15283052744577744)),
}


def test_plan_on_every_shared_map(shared_maps: dict[str, Path]) -> None:
    """Same or shorter plans than the previous implementation; on failure the exact reason and the smallest
    feasible threshold (an upper bound from a real path, within 3 % of the previous value)."""
    rng = np.random.default_rng(7)
    for name, path in shared_maps.items():
        occ = load_map(path)
        esdf = build_esdf(occ, robot_radius=0.2)
        bp = BouncePlanner(esdf, PlannerConfig(noise=OdometryNoise(xy_per_sqrt_m=0.07)))
        s, g = free_pair(esdf, rng, min_clearance=0.3, min_separation=4.0, max_separation=9.0)
        rs, rg, thr, ref = SHARED_MAP_REFERENCE[name]
        np.testing.assert_allclose(s, rs, atol=1e-9)
        np.testing.assert_allclose(g, rg, atol=1e-9)
        sp = bp.shortest_path(s, g)
        assert sp.found and sp.max_uncertainty > thr, name  # the bounce-free shortest path is above the threshold
        _check_against_reference(bp, occ, esdf, s, g, thr, ref)
        if not isinstance(ref[0], str):
            assert bp.plan(s, g, thr, start_sigma=0.05).bounces >= 1, name


def test_cli_plan_json(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    cmd = [sys.executable, "-m", "graphbounce.cli", "plan", "--map", str(REPO / "maps/tb3_sandbox/tb3_sandbox.yaml"),
           "--start", "-0.025", "1.775", "--goal", "0.775", "-1.975", "--threshold", "0.07", "--start-sigma", "0.03", "--json", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for key in ("found", "reason", "length_m", "bounces", "goal_uncertainty_m", "max_uncertainty_m", "plan_time_s", "waypoints"):
        assert key in d
    assert d["found"] is True and d["bounces"] >= 1 and d["goal_uncertainty_m"] < 0.07
    assert set(d["waypoints"][0]) >= {"x", "y", "bounce", "uncertainty_m"}
    assert json.loads(out.read_text())["length_m"] == pytest.approx(d["length_m"])
    bad = subprocess.run(cmd[:-3] + ["--threshold", "-1"], capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 1 and "--threshold" in bad.stderr


def test_geodesic_heuristic_is_admissible_and_tighter_than_euclid() -> None:
    from planner.freespace import geodesic_lower_bound

    esdf = build_esdf(box_room(6.0, 4.0, 0.05, box=(2.8, -0.5, 3.2, 3.0)), robot_radius=0.2)
    start, goal = np.array([1.0, 1.0]), np.array([5.0, 1.0])
    lb = geodesic_lower_bound(esdf, goal)
    bp = BouncePlanner(esdf)
    sp = bp.shortest_path(start, goal)
    assert sp.found
    h = float(lb(start[None])[0])
    assert 4.0 + 1.0 < h <= sp.length  # around the wall: well above the straight 4 m, never above the path
    # along the path the bound never exceeds the remaining length
    pts = sp.path_xy()
    remaining = np.concatenate([np.cumsum(np.hypot(*np.diff(pts[::-1], axis=0).T))[::-1], [0.0]])
    assert np.all(lb(pts) <= remaining + 1e-9)
    # geodesic_heuristic=False: the searches order by the Euclidean distance (kept where the goal is reachable, also
    # after edges are dropped) and plan the same shortest feasible path
    eu = BouncePlanner(esdf, PlannerConfig(geodesic_heuristic=False), roadmap=bp.roadmap)
    g = eu.query_graph(start, goal)
    h_geo = bp.query_graph(start, goal).heuristic()
    fin = np.isfinite(h_geo)
    np.testing.assert_allclose(g.heuristic()[fin], np.hypot(*(g.points[fin] - goal).T))
    assert np.all(np.isinf(g.heuristic()[~fin]))
    nb, _ = g.neighbours(g.start)
    g.drop_edges([(g.start, int(nb[0]))])
    np.testing.assert_allclose(g.heuristic()[fin], np.hypot(*(g.points[fin] - goal).T))
    r_eu, r_geo = eu.plan(start, goal, 0.12, start_sigma=0.03), bp.plan(start, goal, 0.12, start_sigma=0.03)
    assert r_eu.found and r_geo.found and r_eu.length == pytest.approx(r_geo.length, rel=0.01)


def test_map_frame_position_cov_rotates_body_marginal() -> None:
    from planner.uncertainty import map_frame_position_cov

    body = np.diag([0.04, 0.01, 0.002])  # 0.2 m along the body x axis, 0.1 m across
    P = map_frame_position_cov(body, math.pi / 2)  # facing +y: the long axis is the map's y
    np.testing.assert_allclose(P, np.diag([0.01, 0.04]), atol=1e-15)


# --- building scale: reference plans of the previous implementation, roadmap cache, spanner --------
# Reference values computed with the planner of commit 1781199d6f3845ec9f413a4f28700140da417ff8 (before the
# precomputed/cached roadmap and the batched searches), on the same queries.
FIG7_REFERENCE = {  # threshold (m): (length m, bounces) or ("threshold_infeasible", smallest feasible threshold m)
    0.25: (12.737161781011144, 2),
    0.22: (12.78432581300404, 2),
    0.20: (13.188301661236538, 4),
    0.17: (14.953972477361512, 5),
    0.15: (18.78037200430824, 10),
    0.13: ("threshold_infeasible", 0.13749379585819815),
}
DEPOT_QUERY = ((0.98, 1.52), (29.28, 14.42))  # the far-apart pair; default PlannerConfig, start sigma 0.05 m
DEPOT_U0 = 0.20279032857612275  # bounce-free goal uncertainty of that query (m)
DEPOT_REFERENCE = {1.0: 31.747142625045043, 0.5: 39.47050309056704, 0.25: ("threshold_infeasible", 0.09646274229160892)}


def _check_against_reference(bp: BouncePlanner, occ, esdf, start, goal, thr: float, ref, start_sigma: float = 0.05) -> None:
    res = bp.plan(start, goal, thr, start_sigma=start_sigma)
    if isinstance(ref[0], str):
        assert not res.found and res.reason == ref[0], res.message
        lam = res.min_feasible_threshold
        # an upper bound from a real path, within 3 % of the previous implementation's value
        assert lam is not None and thr <= lam <= ref[1] * 1.03 and lam >= ref[1] * 0.97, (lam, ref[1])
        ok = bp.plan(start, goal, lam * 1.01, start_sigma=start_sigma)
        assert ok.found and ok.max_uncertainty < lam * 1.01
        _assert_plan_edges_valid(occ, esdf, bp, ok)
    else:
        length = ref[0] if isinstance(ref, tuple) else ref
        assert res.found, res.message
        assert res.length <= 1.05 * length, (res.length, length)  # as short as before within 5 %
        assert res.length >= bp.shortest_path(start, goal).length - 1e-9
        _assert_plan_edges_valid(occ, esdf, bp, res)


def test_fig7_plans_match_the_previous_implementation(fig7_case) -> None:
    occ, esdf, bp = fig7_case
    for thr, ref in FIG7_REFERENCE.items():
        _check_against_reference(bp, occ, esdf, (-5.0, 1.0), (4.0, -3.0), thr, ref)


def test_building_scale_depot_plans_match_the_previous_implementation() -> None:
    occ = load_map(REPO / "maps/depot/depot.yaml")
    esdf = build_esdf(occ, robot_radius=0.2)
    bp = BouncePlanner(esdf)  # default user cache: built once per machine, then loaded
    s, g = DEPOT_QUERY
    sp = bp.shortest_path(s, g)
    # the 1 % spanner may lengthen the shortest path by at most 1 % (previously 31.190242824235654 m)
    assert 31.190242824235654 - 1e-9 <= sp.length <= 1.01 * 31.190242824235654
    assert sp.goal_uncertainty == pytest.approx(DEPOT_U0, rel=0.01)
    for f, ref in DEPOT_REFERENCE.items():
        _check_against_reference(bp, occ, esdf, s, g, f * DEPOT_U0, ref if isinstance(ref, tuple) else (ref,))


def test_batched_search_equals_exact_order_on_a_small_map(fig7_case) -> None:
    """band = 0 is exact A* order; the default band may cost at most its stated bound."""
    from dataclasses import replace

    _, esdf, bp = fig7_case
    exact = BouncePlanner(esdf, replace(bp.config, band=0.0), roadmap=bp.roadmap)
    for thr in (0.2, 0.16):
        a = exact.plan((-5.0, 1.0), (4.0, -3.0), thr)
        b = bp.plan((-5.0, 1.0), (4.0, -3.0), thr)
        assert a.found and b.found
        assert b.length <= a.length + bp.config.band * (b.bounces + 2) + 1e-9


def _small_world(radius: float = 0.2, box: tuple = (2.8, -0.5, 3.2, 3.0)):
    return build_esdf(box_room(6.0, 4.0, 0.05, box=box), robot_radius=radius)


def test_roadmap_disk_cache_round_trip_and_invalidation(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from planner import build_roadmap
    from planner import cache as rcache

    monkeypatch.setenv("GRAPHBOUNCE_CACHE_DIR", str(tmp_path))
    rcache.clear_memory()
    esdf = _small_world()
    built = build_roadmap(esdf)
    assert built.cache_status == "built"
    files = list(tmp_path.glob("roadmap-*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob(".*tmp"))  # atomic: no temporary file left
    assert build_roadmap(esdf).cache_status == "memory"
    rcache.clear_memory()
    loaded = build_roadmap(esdf)
    assert loaded.cache_status == "disk"
    for k in ("points", "normals", "kinds", "indptr", "indices", "lengths", "rindptr", "rindices", "rlengths"):
        np.testing.assert_array_equal(getattr(loaded, k), getattr(built, k))
    # plans on the loaded roadmap equal plans on the built one
    p1 = BouncePlanner(esdf, roadmap=built).plan((1.0, 1.0), (5.0, 1.0), 0.12, start_sigma=0.03)
    p2 = BouncePlanner(esdf, roadmap=loaded).plan((1.0, 1.0), (5.0, 1.0), 0.12, start_sigma=0.03)
    assert p1.found and p2.found and p1.length == p2.length and p1.bounces == p2.bounces
    # another radius or another map: another key, rebuilt
    assert build_roadmap(_small_world(radius=0.25)).cache_status == "built"
    assert build_roadmap(_small_world(box=(2.8, -0.5, 3.2, 2.9))).cache_status == "built"
    assert len(list(tmp_path.glob("roadmap-*.npz"))) == 3
    # another roadmap parameter: another key
    from planner import RoadmapConfig

    assert build_roadmap(esdf, RoadmapConfig(search_range=10.0)).cache_status == "built"


def test_corrupt_roadmap_cache_is_rebuilt_with_a_warning(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from planner import build_roadmap
    from planner import cache as rcache

    monkeypatch.setenv("GRAPHBOUNCE_CACHE_DIR", str(tmp_path))
    rcache.clear_memory()
    esdf = _small_world()
    ref = build_roadmap(esdf)
    (f,) = tmp_path.glob("roadmap-*.npz")
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])  # truncated
    rcache.clear_memory()
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = build_roadmap(esdf)
    assert again.cache_status == "built"
    np.testing.assert_array_equal(again.indices, ref.indices)
    rcache.clear_memory()
    assert build_roadmap(esdf).cache_status == "disk"  # rewritten valid
    # a readable file with inconsistent arrays is rejected too
    with np.load(f) as z:
        d = {k: z[k] for k in z.files}
    d["indices"] = d["indices"] + 10**6
    with open(f, "wb") as fh:
        np.savez(fh, **d)
    rcache.clear_memory()
    with pytest.warns(RuntimeWarning, match="out of range"):
        assert build_roadmap(esdf).cache_status == "built"


def test_spanner_drops_only_edges_with_a_short_kept_replacement(monkeypatch: pytest.MonkeyPatch) -> None:
    from planner import RoadmapConfig, build_roadmap

    monkeypatch.setenv("GRAPHBOUNCE_CACHE_DIR", "off")
    esdf = build_esdf(random_cluttered(3, size_m=10.0, n_obstacles=10, keep_free=()), robot_radius=0.2)
    full = build_roadmap(esdf, RoadmapConfig(spanner_eps=0.0))
    eps = 0.01
    sp = build_roadmap(esdf, RoadmapConfig(spanner_eps=eps))
    n = full.n
    np.testing.assert_array_equal(full.points, sp.points)

    def edges(rm):
        src = np.repeat(np.arange(n), np.diff(rm.indptr))
        return {(int(a), int(b)): float(L) for a, b, L in zip(src, rm.indices, rm.lengths)}

    E, S = edges(full), edges(sp)
    assert set(S) <= set(E) and sp.edges_full == len(E)
    dropped = set(E) - set(S)
    assert len(dropped) > 0.2 * len(E)  # the point: far fewer edges
    out = {}
    for (a, b), L in S.items():
        out.setdefault(a, []).append((b, L))
    free = sp.kinds == 0
    for (a, c) in list(dropped)[:400]:
        best = min((L1 + S[(b, c)] for b, L1 in out.get(a, []) if free[b] and (b, c) in S), default=math.inf)
        assert best <= (1.0 + eps) * E[(a, c)] + 1e-12, ((a, c), best, E[(a, c)])


def test_progress_lines_only_after_two_seconds() -> None:
    import io

    from planner.cache import Progress

    buf = io.StringIO()
    p = Progress("plan", after=2.0, stream=buf)
    p.enabled = True
    p.update("quick")
    p.done("done")
    assert buf.getvalue() == ""
    p = Progress("plan", after=0.0, every=0.0, stream=buf)
    p.enabled = True
    p.update("searching 10 labels")
    p.done("ok")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("plan: searching 10 labels (") and lines[1].startswith("plan: ok (")


def test_progress_step_reports_a_long_block_from_a_timer() -> None:
    """A block that cannot report from inside (one long library call) gets its message printed by the timer once the
    reporter has run past ``after`` s, then at most every ``every`` s; a block that ends before prints nothing."""
    import io
    import time

    from planner.cache import Progress

    buf = io.StringIO()
    p = Progress("plan", after=0.1, every=0.1, stream=buf)
    p.enabled = True
    with p.step("building the ESDF"):
        pass  # well under 0.1 s
    assert buf.getvalue() == ""
    with p.step("building the ESDF"):
        time.sleep(0.45)
    lines = buf.getvalue().splitlines()
    assert 2 <= len(lines) <= 5 and all(line.startswith("plan: building the ESDF (") for line in lines)
    t = [float(line.split("(")[-1].split(" s")[0]) for line in lines]
    assert t[0] >= 0.1 and all(b - a >= 0.1 - 1e-9 for a, b in zip(t[:-1], t[1:]))
    n = len(lines)
    time.sleep(0.25)
    assert len(buf.getvalue().splitlines()) == n  # the timer stopped with the block


def test_plan_command_reports_its_map_roadmap_and_search_steps_on_stderr(monkeypatch: pytest.MonkeyPatch,
                                                                         capsys: pytest.CaptureFixture) -> None:
    """``graphbounce plan`` counts the 2 s from the command's start: the ESDF build, the roadmap load and the searches
    report on stderr with one reporter (here with no delay), the result goes to stdout."""
    import time

    import graphbounce.commands.plan as cmd
    from graphbounce.cli import main
    from planner.cache import Progress

    class Eager(Progress):
        def __init__(self, label: str) -> None:
            super().__init__(label, after=0.0, every=0.0)
            self.enabled = True

    class SlowPlanner(BouncePlanner):  # long enough for the timer thread to report the block (a cold roadmap build)
        def __init__(self, *a, **k) -> None:
            time.sleep(0.2)
            super().__init__(*a, **k)

    real_esdf = cmd.build_esdf
    monkeypatch.setattr(cmd, "Progress", Eager)
    monkeypatch.setattr(cmd, "BouncePlanner", SlowPlanner)
    monkeypatch.setattr(cmd, "build_esdf", lambda *a, **k: (time.sleep(0.2), real_esdf(*a, **k))[1])
    code = main(["plan", "--map", str(REPO / "maps/tb3_sandbox/tb3_sandbox.yaml"), "--start", "-0.025", "1.775", "--goal",
                 "0.775", "-1.975", "--threshold", "0.02", "--start-sigma", "0.03", "--json"])
    out, err = capsys.readouterr()
    assert code == 3 and json.loads(out)["reason"] == "threshold_infeasible"
    lines = err.splitlines()
    assert all(line.startswith("graphbounce plan: ") for line in lines)
    assert any("building the ESDF of" in line for line in lines) and any("loading the roadmap" in line for line in lines)
    assert any("bottleneck search" in line for line in lines) and lines[-1].startswith("graphbounce plan: threshold_infeasible after ")


# Far-apart pairs of the benchmark sweep (scripts/bench_planner.py --sweep: of 50 random free pairs per map, seed 0,
# the one whose plans were slowest), default PlannerConfig, start sigma 0.05 m, thresholds 0.75x and 0.5x of the
# bounce-free goal uncertainty. Reference results from the planner of commit 77f82169e8184b72d88be4c833c3421a5e536b00
# (before the search changes of this file's later tests): {threshold m: (length m, bounces) or (reason, smallest feasible m)}.
SWEEP_REFERENCE = {
    "depot": ((27.025000000000002, 8.525), (2.375, 5.025), {
        0.13721592439628447: (26.494723728387758, 3),
        0.09147728293085632: ('threshold_infeasible', 0.09490704655553486),
    }),
    "warehouse": ((1.0550000000000015, -4.795000000000002), (-14.305, 9.034999999999997), {
        0.22099149282912395: (69.04565151235501, 2),
        0.14732766188608262: (73.19430055706322, 10),
    }),
    "stata_basement": ((15.866104131074593, -1.657283099581477), (-54.94298718036002, 31.87073372886986), {
        0.26743866418016843: (101.24816724559915, 2),
        0.17829244278677894: (104.41476617056826, 11),
    }),
    "willow": ((4.65, 21.85), (45.85, 44.150000000000006), {
        0.2095248516506828: (61.46884013224945, 3),
        0.13968323443378852: (64.43730512081493, 9),
    }),
}


@pytest.mark.parametrize("name", list(SWEEP_REFERENCE))
def test_far_sweep_plans_match_the_previous_implementation(name: str, shared_maps: dict[str, Path]) -> None:
    """As short as before within 5 %, the same collision and uncertainty checks, the same reason on failure."""
    occ = load_map(shared_maps[name])
    esdf = build_esdf(occ, robot_radius=0.2)
    bp = BouncePlanner(esdf)
    s, g, refs = SWEEP_REFERENCE[name]
    for thr, ref in refs.items():
        _check_against_reference(bp, occ, esdf, s, g, thr, ref)


FIG7_EXACT_MIN_FEASIBLE = 0.1374076253  # fig7 query: search_bottleneck with 128 labels, rel_tol 0, band 1e-6 (64 labels, band 1e-5: the same)


def test_failure_diagnosis_is_the_smallest_feasible_threshold(fig7_case, corridor_planner: BouncePlanner) -> None:
    """The reported smallest feasible threshold is the bottleneck of a real path (just above it plans), slightly below
    it nothing plans, and it is within the stated bound (one bucket and the epsilon-dominance) of the exact roadmap
    minimum: computed here by an exact search on the corridor (no evictions, rel_tol 0), stored for the Fig. 7 world."""
    from planner.search import search_bottleneck

    bp_c = corridor_planner
    graph = bp_c.query_graph((0.8, 0.0), (11.2, 0.0))
    exact = search_bottleneck(graph, cov_to_vec(0.03**2 * np.eye(2)), bp_c.q_per_m, bp_c.config.contact_sigma, 32, rel_tol=0.0, band=1e-6)
    assert exact.found and exact.evicted == 0
    _, _, bp_f = fig7_case
    cases = [(bp_c, (0.8, 0.0), (11.2, 0.0), 0.03, exact.bottleneck + 1e-6), (bp_f, (-5.0, 1.0), (4.0, -3.0), 0.05, FIG7_EXACT_MIN_FEASIBLE)]
    for bp, s, g, sigma, lam_exact in cases:
        res = bp.plan(s, g, 0.5 * lam_exact, start_sigma=sigma)
        assert not res.found and res.reason == "threshold_infeasible"
        lam = res.min_feasible_threshold
        bound = lam_exact * math.sqrt(1.0 + bp.config.dominance_rel_tol) + bp.config.bottleneck_band
        assert lam_exact - 2e-6 <= lam <= bound, (lam, lam_exact)
        assert lam <= lam_exact * 1.004  # measured: 1e-6 m (corridor) and 0.29 % (Fig. 7) above the exact value
        above = bp.plan(s, g, lam * 1.001, start_sigma=sigma)
        assert above.found and lam_exact - 2e-6 <= above.max_uncertainty < lam * 1.001
        below = bp.plan(s, g, lam * 0.995, start_sigma=sigma)
        assert not below.found and below.reason == "threshold_infeasible" and below.min_feasible_threshold == pytest.approx(lam, abs=1e-12)


def test_replans_reuse_the_goal_side_and_plan_the_same() -> None:
    """Replans to the same goal from new starts with new covariances reuse the goal's edges and distances (kept on the
    roadmap) and give exactly the plans of a fresh query."""
    from planner.query import QueryGraph

    esdf = build_esdf(box_room(6.0, 4.0, 0.05, box=(2.8, -0.5, 3.2, 3.0)), robot_radius=0.2)
    bp = BouncePlanner(esdf)
    goal = (5.0, 1.0)
    first = bp.plan((1.0, 1.0), goal, 0.12, start_sigma=0.03)
    assert first.found
    starts = [(1.2, 1.4), (1.6, 2.5), (0.8, 3.0)]
    covs = [np.diag([0.04**2, 0.01**2]), np.array([[0.02**2, 1e-4], [1e-4, 0.05**2]]), 0.02**2 * np.eye(2)]
    for s, P in zip(starts, covs):
        g = bp.query_graph(s, goal)
        assert isinstance(g, QueryGraph) and g.goal_cached
        warm = bp.plan(s, goal, 0.12, start_cov=P)
        bp.roadmap.goal_sides.clear()
        assert not bp.query_graph(s, goal).goal_cached  # recomputed
        bp.roadmap.goal_sides.clear()
        cold = bp.plan(s, goal, 0.12, start_cov=P)
        assert warm.found == cold.found and warm.reason == cold.reason
        if warm.found:
            assert warm.length == cold.length and [(w.x, w.y) for w in warm.waypoints] == [(w.x, w.y) for w in cold.waypoints]
        # the heuristic is the exact distance: equal to a Dijkstra on the full query graph from the start's side
        h = g.heuristic()
        assert h[g.goal] == 0.0 and math.isfinite(h[g.start])
        assert h[g.start] == pytest.approx(bp.shortest_path(s, goal).length, abs=1e-9)


def _exact_bisection(bp: BouncePlanner, graph, c0: np.ndarray, lo: float, hi: float, iters: int = 8) -> float:
    """Smallest feasible threshold by bisection on [lo, hi] with a label search under the threshold as the oracle (does
    any path stay below it: dominance by covariance alone, key_tol = inf, epsilon 1e-3, 128 labels, nothing evicted):
    exact up to the epsilon, sqrt(1.001) per pruning (~0.05 %)."""

    def feasible(t: float) -> bool:
        out = search_pareto(graph, c0, t, bp.q_per_m, bp.config.contact_sigma, 128, key_tol=math.inf, rel_tol=1e-3, band=0.0)
        assert out.evicted == 0
        return out.found

    assert feasible(hi) and not feasible(lo)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi


def test_goal_directed_diagnosis_equals_the_exact_bisection(shared_maps: dict[str, Path]) -> None:
    """The failure diagnosis (goal-directed bottleneck search) reports the smallest feasible threshold of an exact
    bisection on fixed queries within its stated bound: not below it (it is the bottleneck of a real path) and at most
    one bucket (1 mm) above. A diagnosis that stopped at a goal label of a later bucket, or reported a bucket's lower
    edge instead of a path's bottleneck, would fail (the bisection's bracket [0.95, 1.001] x the answer is asserted)."""
    from planner.search import search_bottleneck

    room = build_esdf(box_room(6.0, 4.0, 0.05, box=(2.8, -0.5, 3.2, 3.0)), robot_radius=0.2)
    tb3 = build_esdf(load_map(shared_maps["tb3_sandbox"]), robot_radius=0.2)
    cases = [(room, (1.0, 1.0), (5.0, 1.0), 0.03), (tb3, (-0.025, 1.775), (0.775, -1.975), 0.05)]
    for esdf, s, g, sigma in cases:
        bp = BouncePlanner(esdf, PlannerConfig(cache=False))
        graph = bp.query_graph(s, g)
        c0 = cov_to_vec(sigma**2 * np.eye(2))
        res = bp.plan(s, g, 0.5 * sigma, start_sigma=sigma)
        assert res.reason == "threshold_infeasible"
        lam = res.min_feasible_threshold
        exact = _exact_bisection(bp, graph, c0, 0.95 * lam, 1.001 * lam)
        assert exact * (1.0 - 1e-3) <= lam <= exact + bp.config.bottleneck_band, (s, g, lam, exact)
        # without the goal-directed order (every bucket flooded breadth-first): within the same bound, on more expansions
        flood = search_bottleneck(graph, c0, bp.q_per_m, bp.config.contact_sigma, bp.config.diagnose_labels,
                                  rel_tol=bp.config.dominance_rel_tol, band=bp.config.bottleneck_band, directed=False)
        assert exact * (1.0 - 1e-3) <= flood.bottleneck <= exact + bp.config.bottleneck_band
        assert res.expansions <= flood.expansions + 50  # the failed length search (at 0.5 sigma: a few labels) included


def test_plan_prints_search_progress_on_stderr_when_slow(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """A plan that runs past the progress delay reports its searches on stderr (here the delay is 0 s: a failure with its
    diagnosis prints the length search, the bottleneck search and the reason), and nothing on stdout."""
    import planner.api as api
    from planner.cache import Progress

    class Eager(Progress):
        def __init__(self, label: str) -> None:
            super().__init__(label, after=0.0, every=0.0)
            self.enabled = True

    monkeypatch.setattr(api, "Progress", Eager)
    esdf = build_esdf(box_room(6.0, 4.0, 0.05, box=(2.8, -0.5, 3.2, 3.0)), robot_radius=0.2)
    res = BouncePlanner(esdf, PlannerConfig(cache=False)).plan((1.0, 1.0), (5.0, 1.0), 0.05, start_sigma=0.03)
    assert res.reason == "threshold_infeasible"
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == "" and all(line.startswith("graphbounce plan: ") for line in lines)
    assert any("length search" in line for line in lines) and any("bottleneck search" in line for line in lines)
    assert lines[-1].startswith("graphbounce plan: threshold_infeasible after ")


def test_bucket_queue_pops_lowest_bucket_by_band_and_minimum_batch() -> None:
    """The bottleneck search's queue takes what popping a heap of (bucket, f) entries would: the lowest bucket first;
    inside it the entries in f order while f is within the band of the bucket's smallest entry (a dead label's entry
    too) or fewer than ``min_batch`` live labels were taken; dead labels never come out; a bucket is dropped once every
    entry is taken (one holding only dead labels gives an empty pop), then the next bucket follows."""
    from planner.labels import _BucketQueue

    q = _BucketQueue(band=1.0, min_batch=3)
    alive = np.ones(30, dtype=bool)
    q.push(np.array([5, 5, 5, 5, 5, 7]), np.array([0.0, 0.5, 2.0, 9.0, 9.5, -100.0]), np.array([0, 1, 2, 3, 4, 5]))
    q.push(np.array([5, 6]), np.array([0.9, 0.0]), np.array([6, 7]))
    lv, ids = q.pop(alive)  # bucket 5: keys 0.0, 0.5, 0.9 within 1.0 of 0.0 (3 >= min_batch)
    assert lv == 5 and ids.tolist() == [0, 1, 6]
    alive[2] = False  # key 2.0 dead: fewer than 3 live labels within its band, so on to 9.0 and 9.5 (all that is left)
    lv, ids = q.pop(alive)
    assert lv == 5 and ids.tolist() == [3, 4]
    q2 = _BucketQueue(band=1.0, min_batch=2)
    q2.push(np.full(7, 1), np.array([0.0, 0.5, 0.8, 1.5, 1.6, 1.7, 1.8]), np.arange(20, 27))
    alive[20] = False  # the dead entry at 0.0 sets the band: 0.5 and 0.8 (a band from the live 0.5 would take 1.5 too)
    lv, ids = q2.pop(alive)
    assert lv == 1 and ids.tolist() == [21, 22]
    q3 = _BucketQueue(band=0.1, min_batch=3)
    q3.push(np.array([1, 1, 1, 1, 1]), np.array([4.0, 1.0, 3.0, 2.0, 5.0]), np.array([10, 11, 12, 13, 14]))
    lv, ids = q3.pop(alive)  # band too narrow: the 3 smallest keys
    assert lv == 1 and ids.tolist() == [11, 12, 13]
    lv, ids = q.pop(alive)
    assert lv == 6 and ids.tolist() == [7]
    q.push(np.array([6]), np.array([0.0]), np.array([15]))
    alive[15] = False
    lv, ids = q.pop(alive)  # a bucket holding only dead labels: an empty pop, then it is gone
    assert lv == 6 and ids.size == 0
    lv, ids = q.pop(alive)
    assert lv == 7 and ids.tolist() == [5] and not q


# The benchmark's fixed far queries (scripts/bench_planner.py QUERIES: depot the pair, the geodesic diameters of
# warehouse, stata_basement and willow, tb3_sandbox's corners) at 1.0x / 0.5x / 0.25x of the bounce-free goal uncertainty
# as main answered them before the raw-grid roadmap filter and the faster diagnosis (commit 55f97a4,
# docs/bench_planner_session6_before.json; start sigma 0.05 m, default PlannerConfig):
# {threshold m: length m, or ("threshold_infeasible", smallest feasible threshold m)}
STORED_MAIN_QUERIES = {  # map-frame start, goal (m), as in scripts/bench_planner.py
    "depot": DEPOT_QUERY,
    "warehouse": ((-12.925, 6.035), (-14.275, -24.235)),
    "stata_basement": ((25.188406641855362, -2.7305316530352215), (-47.33259683242075, 31.85861300311423)),
    "willow": ((33.45, 31.05), (28.15, 1.95)),
    "tb3_sandbox": ((-0.025, 1.775), (0.775, -1.975)),
}
STORED_MAIN = {
    "depot": {0.20279032857612275: 31.802707403236, 0.10139516428806138: 39.91646125425275,
              0.05069758214403069: ("threshold_infeasible", 0.09664940114314255)},
    "warehouse": {0.34499346088385763: 94.44139368103828, 0.17249673044192881: 97.28825226816906,
                  0.08624836522096441: ("threshold_infeasible", 0.0929594790625208)},
    "stata_basement": {0.38660703337295255: 118.98853962177515, 0.19330351668647627: 121.88078692420295,
                       0.09665175834323814: ("threshold_infeasible", 0.11397660055543618)},
    "willow": {0.2091166399014372: 33.86478637188139, 0.1045583199507186: 39.16936535131832,
               0.0522791599753593: ("threshold_infeasible", 0.07795916012530121)},
    "tb3_sandbox": {0.08782811766055508: 4.531037113821642, 0.04391405883027754: ("threshold_infeasible", 0.06255519126007873),
                    0.02195702941513877: ("threshold_infeasible", 0.06255519126007873)},
}


@pytest.mark.parametrize("name", list(STORED_MAIN))
def test_fixed_queries_plan_the_same_or_shorter_than_stored(name: str, shared_maps: dict[str, Path]) -> None:
    """On the five maps' fixed far queries: plans no longer than main's (to 1e-9 relative; the bound asked is 5 %) that
    pass the raw-grid checks with no repair search (every edge was filtered when the roadmap was built), and failures
    diagnosed with main's smallest feasible threshold within one bucket of the diagnosis (``bottleneck_band``, 1 mm)."""
    occ = load_map(shared_maps[name])
    esdf = build_esdf(occ, robot_radius=0.2)
    bp = BouncePlanner(esdf)
    s, g = STORED_MAIN_QUERIES[name]
    for thr, ref in STORED_MAIN[name].items():
        res = bp.plan(s, g, thr, start_sigma=0.05)
        assert res.repaired_edges == 0, (thr, res.repaired_edges)
        if isinstance(ref, tuple):
            assert res.reason == ref[0], (thr, res.reason)
            assert abs(res.min_feasible_threshold - ref[1]) <= bp.config.bottleneck_band, (thr, res.min_feasible_threshold, ref[1])
        else:
            assert res.found and res.length <= ref * (1 + 1e-9), (thr, res.length, ref)
            _assert_plan_edges_valid(occ, esdf, bp, res)


def test_collision_message_has_no_minus_inf() -> None:
    """A start deep in an obstacle (no finite ESDF there) reads as words, not ``ESDF -inf m``."""
    from planner.api import _depth

    assert _depth(float("-inf")) == "deep inside an obstacle or unknown space (no finite ESDF there)"
    assert _depth(-0.1234) == "ESDF -0.123 m"
