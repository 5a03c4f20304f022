"""Closed-loop navigation: bounce planning beats dead reckoning; success is judged on truth; a missed contact
inflates the covariance to cover the true position and triggers a replan."""

from __future__ import annotations

from dataclasses import replace

import math

import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import from_array
from graphbounce.nav.config import NavConfig
from graphbounce.nav.sim_robot import navigate_sim

RES = 0.05


def corridor(width: float, length: float = 12.0, pad: float = 1.0):
    """A closed corridor ``length`` x ``width`` m (walls 0.2 m thick) inside a 1 m margin, as an ESDF."""
    w = int(round((length + 2 * pad) / RES))
    h = int(round((width + 2 * pad) / RES))
    x = (np.arange(w) + 0.5) * RES - pad
    y = (np.arange(h) + 0.5) * RES - pad
    X, Y = np.meshgrid(x, y)
    inside = (X > 0) & (X < length) & (Y > 0) & (Y < width)
    walls = ~inside & (X > -0.2) & (X < length + 0.2) & (Y > -0.2) & (Y < width + 0.2)
    unknown = ~inside & ~walls
    return build_esdf(from_array(walls, RES, origin=(-pad, -pad, 0.0), unknown=unknown))


@pytest.fixture(scope="module")
def heavy_noise():
    from graphbounce.sim import SimConfig

    base = SimConfig()
    return replace(base, wheel_scale_sigma=2.0 * base.wheel_scale_sigma, yaw_scale_sigma=2.0 * base.yaw_scale_sigma,
                   gyro_bias_sigma=2.0 * base.gyro_bias_sigma)


@pytest.fixture(scope="module")
def room():
    from graphbounce.core.maps import load_map
    from graphbounce.sim import default_map_path

    return build_esdf(load_map(default_map_path()))


def test_bounce_reaches_goal_where_dead_reckoning_fails(room, heavy_noise) -> None:
    """Heavier odometry noise, a ~13 m drive across the bundled room: bounce + smoother reaches the
    goal (true error <= 0.3 m) in most seeds, shortest path on dead reckoning in few. The robot's
    profile says its odometry is worse (twice the position random walk), and planner, estimator and
    loop all take that one noise model from the profile."""
    from graphbounce.params import Profile, apply_overrides
    from planner.api import BouncePlanner

    profile = apply_overrides(Profile(), ["odometry_noise.xy_per_sqrt_m=0.07", "odometry_noise.xy_per_sqrt_s=0.004"])
    planner = BouncePlanner(room, profile.planner)
    start, goal = (11.4, 3.8, -0.57), (0.9, 9.9)
    cfg = replace(profile.nav, threshold=0.2)
    seeds = (1, 2, 3)
    kw = dict(sim_config=heavy_noise, planner=planner, smoother_config=profile.smoother, detection=profile.detection)
    ours = [navigate_sim(room, start, goal, cfg, seed=s, planner_mode="bounce", estimator="fixed-lag", **kw) for s in seeds]
    odom = [navigate_sim(room, start, goal, cfg, seed=s, planner_mode="shortest", estimator="odom", **kw) for s in seeds]
    assert sum(t.reached for t in ours) >= 2, [t.to_dict() for t in ours]
    assert sum(t.reached for t in odom) <= 1, [t.to_dict() for t in odom]
    assert np.median([t.final_error_m for t in ours]) < 0.5 * np.median([t.final_error_m for t in odom])
    assert sum(t.outcome.planned_contacts for t in ours) >= len(seeds)


class _ScriptedPlanner:
    """First plan: a bounce on the map's upper wall (missing in the world), then straight to the goal."""

    def __init__(self, esdf) -> None:
        from planner.api import BouncePlanner

        self.inner = BouncePlanner(esdf)
        self.esdf = esdf
        self.calls = 0

    def plan(self, start, goal, threshold, start_cov=None):
        from planner.api import Waypoint

        self.calls += 1
        res = self.inner.shortest_path(start, goal)
        if self.calls == 1:
            wall = Waypoint(x=4.0, y=2.8, bounce=True, uncertainty=0.05, uncertainty_before=0.1, cov=np.eye(2) * 0.0025, normal=np.array([0.0, -1.0]))
            res.waypoints = [res.waypoints[0], wall, res.waypoints[-1]]
        return res


def test_missed_contact_triggers_free_space_and_replan() -> None:
    """The map's corridor is 3 m wide, the world's 5 m: the planned wall contact never happens.
    The loop must notice within the expected distance, add a free-space observation (when asked
    to: ``miss_free_space``), and replan. (Consistency guards off: this map is wrong, not the estimate, and
    the scripted planner plans no confirming contact, so the guarded loop would stop "uncertain_at_goal".)"""
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.online import OnlineSmoother

    esdf_map = corridor(3.0)
    world = corridor(5.0)
    sim = Simulator(world, rng=0, start_pose=(1.0, 1.5, 0.0))
    est = OnlineSmoother(esdf_map, np.array([1.0, 1.5, 0.0]), sim.initial_cov(), replace(SmootherConfig(), detect_from_imu=False), mode="fixed-lag")
    planner = _ScriptedPlanner(esdf_map)
    out = navigate(SimulatedRobot(sim), est, planner, np.array([8.0, 1.5]), NavConfig(threshold=0.3, max_duration=120.0, adapt_noise=False, miss_free_space=True,
                                                                                    consistency=False))
    assert out.missed_contacts == 1 and out.planned_contacts == 1
    assert out.contacts == 0
    assert any("missed" in text for _, text in out.log.events)
    assert len(est.free_space_keys) >= 1  # the miss entered the smoother as a free-space observation
    assert planner.calls >= 2 and out.replans >= 1  # replanned after the miss
    # it drove no further than the expected distance plus the overshoot before giving up
    assert sim.pose[1] < 2.8 + NavConfig().bounce_overshoot + 0.1
    assert out.arrived


def test_navigate_cli_json_and_recording(tmp_path, capsys) -> None:
    """``graphbounce navigate --json`` prints the documented keys; ``--rrd`` writes a readable recording."""
    import json

    from graphbounce.cli import main
    from graphbounce.core.maps import save_map
    from graphbounce.viz.rerun_log import rrd_entities

    esdf = corridor(3.0, length=6.0)
    yaml_path = save_map(esdf.map, tmp_path / "corridor.yaml")
    rrd = tmp_path / "nav.rrd"
    code = main(["navigate", "--map", str(yaml_path), "--start", "1.0", "1.5", "0.0", "--goal", "5.0", "1.5",
                 "--threshold", "0.3", "--seed", "1", "--rrd", str(rrd), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("reached", "final_error_m", "final_uncertainty_m", "contacts", "replans", "path_length_m", "duration_s"):
        assert key in out
    assert out["reached"] is True and out["final_error_m"] <= 0.3
    assert 3.5 < out["path_length_m"] < 8.0
    ents = rrd_entities(rrd)
    assert any(e.endswith("/path") for e in ents) and "world/map" in " ".join(ents)


def test_navigate_cli_bad_threshold_exits_1(capsys) -> None:
    from graphbounce.cli import main
    from graphbounce.sim import default_map_path

    code = main(["navigate", "--map", str(default_map_path()), "--start", "1", "1", "0", "--goal", "2", "2", "--threshold", "-1"])
    assert code == 1
    err = capsys.readouterr().err
    assert "--threshold" in err and "Traceback" not in err


def _offset_start_run(consistency: bool, goal_tolerance: float = 0.3):
    """The robot truly starts at (1.0, 1.5) in a 3 m corridor but its estimator believes (1.0, 2.0) with
    a 2 cm prior: a planned contact with the upper wall (y = 2.8, normal (0, -1)) comes 0.5 m later than
    expected and is missed. Returns (simulator, outcome)."""
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.online import OnlineSmoother

    esdf = corridor(3.0)
    sim = Simulator(esdf, rng=0, start_pose=(1.0, 1.5, 0.0))
    est = OnlineSmoother(esdf, np.array([1.0, 2.0, 0.0]), sim.initial_cov(), replace(SmootherConfig(), detect_from_imu=False), mode="fixed-lag")
    cfg = NavConfig(threshold=0.3, max_duration=90.0, adapt_noise=False, consistency=consistency, max_confirmations=1)
    out = navigate(SimulatedRobot(sim), est, _ScriptedPlanner(esdf), np.array([8.0, 1.8]), cfg)
    return sim, out


def _nees_after_miss(sim, out) -> float:
    """Position NEES of the loop's estimate against ground truth at the first replan after the miss."""
    from graphbounce.reproduce.navigation import position_nees

    t_miss = next(t for t, text in out.log.events if "missed" in text)
    t_plan = next(t for t, _ in out.log.plans if t >= t_miss)
    log = out.log
    i = next(j for j, t in enumerate(log.t) if t > t_plan)
    gt = sim.ground_truth()
    return float(position_nees(np.asarray(log.t[i:i + 1]), np.asarray(log.est[i:i + 1])[:, :2], np.asarray(log.cov[i:i + 1]),
                               gt.t, gt.pose[:, :2])[0])


def test_missed_contact_covariance_covers_truth() -> None:
    """After a miss caused by a 0.5 m estimate error, the covariance the loop replans from covers the true
    position (NEES below the 99 % chi^2(2) quantile, 9.21); without the consistency guard it does not
    (the smoother's own covariance is a few cm: NEES in the hundreds)."""
    from types import SimpleNamespace

    from graphbounce.reproduce.navigation import nees_summary

    sim, out = _offset_start_run(consistency=True)
    assert out.missed_contacts >= 1 and out.inflations >= 1
    nees = _nees_after_miss(sim, out)
    assert nees < 9.21, nees
    # the loop records the state every (re)plan starts from; the evaluation scores each against the truth
    assert len(out.log.plan_states) == len(out.log.plans) >= 2
    gt = sim.ground_truth()
    ns = nees_summary(SimpleNamespace(outcome=out, gt_t=gt.t, gt_pose=gt.pose))
    assert len(ns["nees_replans"]) == len(out.log.plans)
    t_miss = next(t for t, text in out.log.events if "missed" in text)
    i = next(j for j, (t, _, _) in enumerate(out.log.plan_states) if t >= t_miss)
    # the first plan starts from the deliberately wrong 2 cm prior (0.5 m off); the replan after the miss is consistent
    assert ns["nees_replans"][0] > 50.0 and ns["nees_replans"][i] < 9.21, ns["nees_replans"]
    sim0, out0 = _offset_start_run(consistency=False)
    assert out0.missed_contacts >= 1 and out0.inflations == 0
    assert _nees_after_miss(sim0, out0) > 50.0


def test_success_is_judged_on_truth() -> None:
    """A run whose estimate declares arrival while the truth is 0.5 m away is a failure ("believed_wrong"),
    never a success, and the Monte Carlo summary counts it so."""
    from graphbounce.nav.estimators import DeadReckoningEstimator
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.reproduce.navigation import classify, summarize
    from graphbounce.sim import Simulator
    from planner.api import BouncePlanner

    esdf = corridor(3.0, length=6.0)
    sim = Simulator(esdf, rng=0, start_pose=(1.0, 1.0, 0.0))
    est = DeadReckoningEstimator(np.array([1.0, 1.5, 0.0]), sim.initial_cov())  # believes it starts 0.5 m off
    goal = np.array([4.0, 1.5])
    out = navigate(SimulatedRobot(sim), est, BouncePlanner(esdf), goal, NavConfig(threshold=0.3, max_duration=60.0), mode="shortest")
    assert out.arrived  # the estimate says it is there
    assert float(np.linalg.norm(out.final_pose[:2] - goal)) < 0.1
    true_err = float(np.linalg.norm(sim.pose[:2] - goal))
    assert 0.35 < true_err < 0.7, true_err
    assert classify(out.arrived, out.reason, true_err, 0.3) == "believed_wrong"
    assert classify(out.arrived, out.reason, true_err, 0.8) == "success"  # within the stated tolerance
    assert classify(False, "timeout", true_err, 0.3) == "timeout"
    assert classify(False, "no_plan", 0.1, 0.3) == "success"  # judged by where it truly ended
    rows = [{"map": "m", "method": "bounce", "outcome": o, "final_error_m": e, "contacts": 0, "path_length_m": 1.0,
             "duration_s": 1.0, "wall_time_s": 1.0} for o, e in (("success", 0.1), ("believed_wrong", true_err), ("timeout", 2.0), ("success", 0.2))]
    (sm,) = summarize(rows)
    assert sm["success_rate"] == 0.5 and sm["believed_wrong_rate"] == 0.25 and sm["gave_up_rate"] == 0.25
    assert sm["outcomes"]["believed_wrong"] == 1 and sm["outcomes"]["timeout"] == 1


def test_loop_feeds_no_accelerometer_to_the_estimator() -> None:
    """One owner of contact detection: the loop passes odometry, gyro rates and detected contacts; the
    smoother's own detector never runs (its add_imu is never called) even when it is configured on."""
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.online import OnlineSmoother
    from planner.api import BouncePlanner

    class NoImu(OnlineSmoother):
        def add_imu(self, *a, **k) -> None:
            raise AssertionError("the loop must not feed raw IMU samples to the smoother")

    esdf = corridor(3.0)
    sim = Simulator(esdf, rng=2, start_pose=(1.0, 1.5, 0.0))
    est = NoImu(esdf, np.array([1.0, 1.5, 0.0]), sim.initial_cov(), SmootherConfig(detect_from_imu=True), mode="fixed-lag")
    # the scripted plan bounces on the upper wall (present in this world): the contact reaches the smoother via the loop
    out = navigate(SimulatedRobot(sim), est, _ScriptedPlanner(esdf), np.array([8.0, 1.5]), NavConfig(threshold=0.3, max_duration=60.0, adapt_noise=False))
    assert out.planned_contacts >= 1 and out.contacts >= 1 and out.log.detections
    assert est.contacts_detected >= 1  # passed in by the loop (add_contact), not detected inside


def test_mixture_and_mahalanobis() -> None:
    """Moment matching about the best hypothesis: two equally likely poses 2 m apart add 0.5 * 2^2 m^2 along
    their separation; a 4-unit cost gap weights the far one by exp(-2) / (1 + exp(-2))."""
    from graphbounce.nav.guards import mahalanobis2, mixture_cov

    base = np.diag([0.01, 0.04])
    m = mixture_cov(np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([1.0, 1.0]), base, np.zeros(2))
    np.testing.assert_allclose(m, base + np.array([[2.0, 0.0], [0.0, 0.0]]), atol=1e-12)
    w = np.exp(-2.0) / (1.0 + np.exp(-2.0))
    m = mixture_cov(np.array([[0.0, 0.0], [0.0, 1.0]]), np.array([0.0, 4.0]), base, np.zeros(2))
    np.testing.assert_allclose(m, base + np.array([[0.0, 0.0], [0.0, w]]), atol=1e-12)
    assert abs(mahalanobis2(np.array([0.1, 0.4]), base) - (1.0 + 4.0)) < 1e-9


class _ShortestOnly:
    """A planner that never plans a bounce (the shortest path whatever the threshold)."""

    def __init__(self, esdf) -> None:
        from planner.api import BouncePlanner

        self.inner = BouncePlanner(esdf)
        self.esdf = esdf

    def plan(self, start, goal, threshold, start_cov=None):
        return self.inner.shortest_path(start, goal)


def test_confirm_wall_picks_the_wall_along_the_uncertainty() -> None:
    """In a 3 m x 6 m corridor (robot radius 0.2 m: the centre touches a wall 0.2 m before it), from (4.5, 1.5):
    with the position variance along y the confirming bump aims at a side wall 1.3 m away (normal along y);
    with it along x, at the end wall x = 6 (1.3 m away, normal (-1, 0)); not at the far end (x = 0, 4.3 m)."""
    from graphbounce.nav.controller import Controller
    from graphbounce.nav.records import NavLog

    esdf = corridor(3.0, length=6.0)

    class Est:
        def __init__(self, cov):
            self.cov = np.asarray(cov, float)

        def current_pose(self):
            return np.array([4.5, 1.5, 0.0])

        def current_position_cov(self):
            return self.cov

    class Bot:
        def now(self):
            return 0.0

    r = esdf.robot_radius
    ctl = Controller(Bot(), Est(np.diag([1e-4, 0.04])), esdf, NavConfig(), "omni", "bounce", None, NavLog())
    q, n, dist = ctl.confirm_wall()
    assert abs(abs(n[1]) - 1.0) < 0.05 and abs(dist - (1.5 - r)) < 0.05, (q, n, dist)
    assert abs(q[0] - 4.5) < 0.05 and abs(abs(q[1] - 1.5) - (1.5 - r)) < 0.05
    ctl = Controller(Bot(), Est(np.diag([0.04, 1e-4])), esdf, NavConfig(), "omni", "bounce", None, NavLog())
    q, n, dist = ctl.confirm_wall()
    assert n[0] < -0.95 and abs(dist - (1.5 - r)) < 0.05 and abs(q[0] - (6.0 - r)) < 0.05, (q, n, dist)


def _uncertain_start_run(confirm_bump: bool):
    """The truth starts at (1.0, 1.5) in a 3 m x 6 m corridor, the estimator believes (1.15, 1.7) with a 0.2 m
    prior; the planner never plans a bounce, so the estimate reaches the goal (4.5, 1.5) about 0.2 m uncertain,
    above the 0.1 m arrival bound. Returns (simulator, outcome)."""
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.online import OnlineSmoother

    esdf = corridor(3.0, length=6.0)
    sim = Simulator(esdf, rng=3, start_pose=(1.0, 1.5, 0.0))
    cov0 = np.diag([0.04, 0.04, 1e-4])
    est = OnlineSmoother(esdf, np.array([1.15, 1.7, 0.0]), cov0, replace(SmootherConfig(), detect_from_imu=False), mode="fixed-lag")
    cfg = NavConfig(threshold=0.3, max_duration=200.0, adapt_noise=False, arrive_max_uncertainty=0.1, confirm_bump=confirm_bump,
                    max_confirmations=4, recover_above=None)
    out = navigate(SimulatedRobot(sim), est, _ShortestOnly(esdf), np.array([4.5, 1.5]), cfg)
    return sim, out


def test_uncertain_at_goal_bumps_a_nearby_wall_then_arrives() -> None:
    """At the goal with 0.2 m uncertainty (> the 0.1 m bound) the loop bumps nearby walls until the bound holds,
    then declares arrival, and the truth is within 0.3 m of the goal (a true success, with a consistent final
    estimate: NEES below 9.21). Without confirming bumps, the same run can only re-plan (the planner plans no
    bounce) and stops "uncertain_at_goal" instead of claiming an arrival it cannot confirm."""
    from graphbounce.reproduce.navigation import classify, position_nees

    sim, out = _uncertain_start_run(True)
    goal = np.array([4.5, 1.5])
    true_err = float(np.linalg.norm(sim.pose[:2] - goal))
    assert out.confirm_bumps >= 1 and out.contacts >= 1
    assert out.arrived and out.final_uncertainty <= 0.1, (out.reason, out.final_uncertainty, out.log.events)
    assert true_err < 0.3, true_err
    assert classify(out.arrived, out.reason, true_err, 0.3) == "success"
    gt = sim.ground_truth()
    nees = position_nees(np.array(out.log.t[-1:]), np.array(out.log.est[-1:])[:, :2], np.array(out.log.cov[-1:]), gt.t, gt.pose[:, :2])[0]
    assert nees < 9.21, nees
    sim0, out0 = _uncertain_start_run(False)
    assert out0.confirm_bumps == 0 and not out0.arrived and out0.reason == "uncertain_at_goal"
    assert classify(out0.arrived, out0.reason, float(np.linalg.norm(sim0.pose[:2] - goal)), 0.3) in ("success", "uncertain_at_goal")


def test_stalled_bounce_backs_off_and_inflates() -> None:
    """A robot that is blocked (it reports no motion and feels no impact) towards a wall 1 m ahead: the bounce
    gives up after three times its driving time plus 10 s (never pushing until ``max_duration``), counts it
    as missed, and queues an isotropic inflation of max(3 sigma along the approach, 0.2 m)."""
    from graphbounce.nav.controller import Controller
    from graphbounce.nav.records import NavLog
    from graphbounce.run import ImuSeries, OdomSeries, SensorBatch

    esdf = corridor(3.0, length=6.0)
    sigma = 0.1

    class Blocked:
        t = 0.0

        def now(self):
            return self.t

        def command(self, vx, vy, wz, duration):
            self.t += duration
            z = np.zeros((0, 3))
            return SensorBatch(OdomSeries(np.zeros(0), z, z), ImuSeries(np.zeros(0), z, z))

    class Est:
        def current_pose(self):
            return np.array([3.0, 1.5, 0.0])

        def current_position_cov(self):
            return np.eye(2) * sigma**2

    cfg = NavConfig(max_duration=900.0)
    bot = Blocked()
    ctl = Controller(bot, Est(), esdf, cfg, "omni", "bounce", None, NavLog())
    ok, n = ctl.bounce(np.array([3.0, 2.5]), np.array([0.0, -1.0]))
    assert not ok and n == 0 and ctl.missed == 1 and ctl.planned == 1
    overshoot = max(cfg.bounce_overshoot, cfg.miss_sigmas * sigma)
    limit = 3.0 * (1.0 + overshoot) / cfg.speed + 10.0
    assert limit < bot.t < limit + 2.0, bot.t  # gave up at the stall limit (plus the back-off), not at max_duration
    assert any("stalled" in text for _, text in ctl.log.events)
    (extra, shift, _), = ctl.pending
    np.testing.assert_allclose(extra, np.eye(2) * max(3.0 * sigma, 0.2) ** 2)
    np.testing.assert_allclose(shift, 0.0)


def two_shelves():
    """A 6 m x 6 m room with two thin walls (0.1 m) across x = 1..5 at y = 1.5 and y = 3.0; with the
    0.2 m robot radius the upward-facing faces the robot centre touches are y = 1.8 and y = 3.3."""
    w = h = int(round(8.0 / RES))
    x = (np.arange(w) + 0.5) * RES - 1.0
    X, Y = np.meshgrid(x, x)
    inside = (X > 0) & (X < 6) & (Y > 0) & (Y < 6)
    walls = ~inside & (X > -0.2) & (X < 6.2) & (Y > -0.2) & (Y < 6.2)
    for y0 in (1.5, 3.0):
        walls |= (X > 1.0) & (X < 5.0) & (Y > y0) & (Y < y0 + 0.1)
    return build_esdf(from_array(walls, RES, origin=(-1.0, -1.0, 0.0), unknown=~inside & ~walls))


def test_face_hypotheses_one_per_face_and_pose_cost_on_the_same_scale() -> None:
    """A contact felt along +y (yaw 0) from a prediction between two parallel faces: the grid search
    returns several points, one best per face survives (y = 1.8 and y = 3.3), each face's cost is the
    prediction's Mahalanobis distance to it (the contact terms near 0), and pose_cost gives a grid
    hypothesis exactly its grid cost."""
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.hypotheses import contact_hypotheses, face_hypotheses, grid_step, pose_cost, same_face

    esdf = two_shelves()
    c = SmootherConfig()
    pred = np.array([3.0, 2.55, 0.0])
    cov = np.diag([0.01, 0.16])
    f = np.array([0.0, 1.0])
    hyps = contact_hypotheses(esdf, pred, cov, 1e-4, f, c.contact_distance_sigma, c.contact_normal_sigma, max_alternatives=8, alt_cost_gap=9.0)
    faces = face_hypotheses(esdf, hyps)
    assert len(faces) == 2 < len(hyps)
    ys = sorted(float(h.pose[1]) for h in faces)
    assert abs(ys[0] - 1.8) < 0.05 and abs(ys[1] - 3.3) < 0.05, ys
    for h in faces:  # Mahalanobis distance to the face (0.75 m at sigma 0.4: 3.5) plus small contact terms
        assert 3.0 < h.cost < 5.5, h.cost
    assert not same_face(esdf, faces[0].pose, faces[1].pose)
    assert same_face(esdf, np.array([2.0, 1.8]), np.array([4.0, 1.81]))  # along one face
    step = grid_step(esdf, cov)
    for h in hyps:
        assert abs(pose_cost(esdf, pred, cov, 1e-4, f, c.contact_distance_sigma, c.contact_normal_sigma, h.pose[:2], step) - h.cost) < 1e-6
    # the wrong side of a wall (normal against the felt force) costs far more
    assert pose_cost(esdf, pred, cov, 1e-4, f, c.contact_distance_sigma, c.contact_normal_sigma, np.array([3.0, 2.8]), step) > 20.0


class _FaceEst:
    """A scripted estimator: ``add_contact`` moves the estimate to ``settle`` (map) with covariance ``post``."""

    def __init__(self, pose, cov, settle, post):
        self.pose = np.asarray(pose, float)
        self.cov = np.asarray(cov, float)
        self.settle = np.asarray(settle, float)
        self.post = np.asarray(post, float)
        self.inflated = []

    def current_pose(self):
        return self.pose.copy()

    def current_position_cov(self):
        return self.cov.copy()

    def current_yaw_var(self):
        return 1e-4

    def contact_model(self, direction_sigma=None):
        from graphbounce.smoother.config import SmootherConfig

        c = SmootherConfig()
        return c.contact_distance_sigma, c.contact_normal_sigma, c.hypothesis_sigmas

    def add_contact(self, t, direction, direction_sigma=None):
        self.pose = np.array([self.settle[0], self.settle[1], self.pose[2]])
        self.cov = self.post.copy()
        return 1

    def last_contact(self):
        return None

    def inflate(self, extra, shift=None, yaw_var=None):
        self.inflated.append((np.asarray(extra).copy(), None if shift is None else np.asarray(shift).copy(), yaw_var))
        self.cov = self.cov + extra
        if shift is not None:
            sh = np.pad(np.asarray(shift, float), (0, 3 - len(shift)))
            self.pose = self.pose + sh


def _face_controller(est):
    from graphbounce.nav.controller import Controller
    from graphbounce.nav.records import NavLog

    class Bot:
        def now(self):
            return 0.0

    return Controller(Bot(), est, two_shelves(), NavConfig(), "omni", "bounce", None, NavLog())


def test_contact_on_a_worse_face_is_reset_to_the_best_face() -> None:
    """The prediction (3.0, 2.2), sigma 0.4 m along y, feels a contact along +y: the face y = 1.8 costs about 1,
    the face y = 3.3 about 7.6. An estimator that settles on y = 3.3 (as a Gauss-Newton slide or a contact
    attached without a search can) is reset to y = 1.8, with the prior's variance along the wall kept and
    the variance along the normal that of a contact; the estimate is then unconfirmed."""
    est = _FaceEst([3.0, 2.2, 0.0], np.diag([0.01, 0.16]), settle=[3.0, 3.3], post=np.diag([0.01, 1e-4]))
    ctl = _face_controller(est)
    ctl._contact(0.0, np.array([0.0, 1.0]))
    assert ctl.wrong_face == 1 and len(ctl.pending) == 1
    ctl.apply_pending()
    assert ctl.unconfirmed and ctl.inflations == 1
    assert abs(est.pose[1] - 1.8) < 0.05 and abs(est.pose[0] - 3.0) < 0.05, est.pose
    assert abs(est.cov[0, 0] - 0.01) < 1e-3 and est.cov[1, 1] < 1e-3, est.cov
    # the same contact settled on the best face: no reset, no inflation
    est2 = _FaceEst([3.0, 2.2, 0.0], np.diag([0.01, 0.16]), settle=[3.0, 1.8], post=np.diag([0.01, 1e-4]))
    ctl2 = _face_controller(est2)
    ctl2._contact(0.0, np.array([0.0, 1.0]))
    assert ctl2.wrong_face == 0 and ctl2.ambiguous == 0 and not ctl2.pending


def test_runner_up_face_widens_the_covariance() -> None:
    """Halfway between the two faces (costs about equal) the runner-up face is kept: the covariance grows
    to the two faces' mixture (variance along y at least a quarter of their 1.5 m spacing squared)."""
    est = _FaceEst([3.0, 2.55, 0.0], np.diag([0.01, 0.16]), settle=[3.0, 1.8], post=np.diag([0.01, 1e-4]))
    ctl = _face_controller(est)
    ctl._contact(0.0, np.array([0.0, 1.0]))
    assert ctl.wrong_face == 0 and ctl.ambiguous == 1
    ctl.apply_pending()
    assert est.cov[1, 1] > 0.25 * 1.5**2 * 0.5, est.cov
    assert abs(est.pose[1] - 1.8) < 1e-9  # the mean stays on the best face


def test_estimate_settled_near_the_runner_up_leaves_the_best_face_covered() -> None:
    """Prediction (3.0, 2.4), sigma 0.4 m along y, a contact along +y: the face y = 1.8 costs about 2.3, the face
    y = 3.3 about 5.1 (within the gap of 4, so no reset). An estimator that settles on y = 3.3 with a 1 cm
    posterior must not leave the better face uncovered (the check used to skip the best hypothesis, assuming
    the estimator had taken it; willow seed 47 then arrived 0.40 m off, believing it): the covariance grows to
    the mixture, which covers y = 1.8, and the estimate is unconfirmed."""
    from graphbounce.nav.guards import mahalanobis2

    est = _FaceEst([3.0, 2.4, 0.0], np.diag([0.01, 0.16]), settle=[3.0, 3.3], post=np.diag([0.01, 1e-4]))
    ctl = _face_controller(est)
    ctl._contact(0.0, np.array([0.0, 1.0]))
    assert ctl.wrong_face == 0 and ctl.ambiguous == 1 and len(ctl.pending) == 1, ctl.pending
    ctl.apply_pending()
    assert ctl.unconfirmed
    assert abs(est.pose[1] - 3.3) < 1e-9  # the mean stays where the estimator put it
    assert mahalanobis2(np.array([0.0, 1.8 - 3.3]), est.cov) < NavConfig().consistency_gate, est.cov


def test_inconsistent_jump_along_a_flat_face_is_not_widened_without_doubt() -> None:
    """Prediction (2.0, 2.0), sigma 0.3 m along x, a contact along +y: the best hypothesis is (2.0, 1.8). An
    estimator that jumps 1.6 m along the same flat face (NIS about 29, willow seed 14 jumped 0.87 m so and then
    arrived 1.6 m off, believing it) must not get the flat-face widening, which keeps the estimate trusted: the
    contact is ambiguous, the covariance covers the best hypothesis, and the estimate is unconfirmed."""
    from graphbounce.nav.guards import mahalanobis2

    est = _FaceEst([2.0, 2.0, 0.0], np.diag([0.09, 0.04]), settle=[3.6, 1.8], post=np.diag([1e-4, 1e-4]))
    ctl = _face_controller(est)
    ctl._contact(0.0, np.array([0.0, 1.0]))
    assert ctl.wrong_face == 0 and ctl.ambiguous == 1 and len(ctl.pending) == 1, ctl.pending
    ctl.apply_pending()
    assert ctl.unconfirmed
    assert mahalanobis2(np.array([2.0 - 3.6, 0.0]), est.cov) < NavConfig().consistency_gate, est.cov


def test_contact_while_a_reset_is_pending_keeps_the_reset() -> None:
    """A second contact (a re-detection of the same impact) before the first contact's wrong-face reset is
    applied comes from the already-wrong state: it is not checked, and the reset to the first contact's best
    face stands (warehouse seed 43 had its reset overwritten by a second one from that state and arrived 6 m
    off, believing it)."""
    est = _FaceEst([3.0, 2.2, 0.0], np.diag([0.01, 0.16]), settle=[3.0, 3.3], post=np.diag([0.01, 1e-4]))
    ctl = _face_controller(est)
    ctl._contact(0.0, np.array([0.0, 1.0]))
    assert ctl.wrong_face == 1
    est.settle = np.array([3.0, 3.35])
    ctl._refresh()
    ctl._contact(0.1, np.array([0.0, 1.0]))
    assert ctl.wrong_face == 1 and len(ctl.pending) == 1, ctl.pending
    ctl.apply_pending()
    assert abs(est.pose[1] - 1.8) < 0.05, est.pose


def test_seeded_depot_trial_that_failed_now_truly_succeeds() -> None:
    """Navigation Monte Carlo trial depot, seed 16 (start (29.02, 5.18), goal (6.82, 1.78)): the confirming bump's
    contact was attached to a keyframe without a hypothesis search and the smoother slid across the thin wall
    to its far face, 0.75 m from the truth (NEES about 2900); the loop then found no plan from inside the
    obstacle and stopped 1.4 m from the goal. With the per-face check the estimate is reset to the face the prior
    explains best, a confirming contact follows, and the truth ends within the 0.3 m tolerance. Since contacts
    reach the estimator at the end of their impact pulse (as in ``localize_run``), this trial no longer slides
    across the wall (no per-face correction is needed: ``wrong_face`` 0); the per-face check itself is pinned
    by the hand-placed tests above."""
    from pathlib import Path

    from graphbounce.reproduce.navigation import NavJob, nav_trial_job

    depot = Path(__file__).resolve().parents[1] / "maps" / "depot" / "depot.yaml"
    row = nav_trial_job(NavJob(str(depot), "depot", 16, "bounce"))
    assert row["outcome"] == "success" and row["reached"] and row["believed_arrived"], row
    assert row["final_error_m"] < 0.3 and row["final_estimate_error_m"] < 0.2, row


def test_zoo_robot_names_and_random_draws_carry_their_radius_into_the_jobs() -> None:
    """``random-K`` is the fixed draw ``random_robot(K)`` (the zoo's naming); a zoo robot without a
    profile gives the Monte Carlo's loop and planner its radius and drive, not the 0.2 m default."""
    from graphbounce.errors import ConfigError
    from graphbounce.reproduce.navigation import _radius, zoo_robot
    from graphbounce.reproduce.navjobs import nav_jobs
    from graphbounce.sim import default_map_path
    from graphbounce.sim.robots import PROFILES, random_robot

    room = {"paper_room": default_map_path()}

    r3 = zoo_robot("random-3")
    assert r3.name == "random-3" and r3.radius == random_robot(3).radius and r3.drive == random_robot(3).drive
    assert zoo_robot("create3") == PROFILES["create3"]
    with pytest.raises(ConfigError):
        zoo_robot("random-x")
    job = nav_jobs(room, 1, 0.2, ["bounce"], robot="random-1")[0]
    assert job.robot == "random-1" and abs(_radius(job) - random_robot(1).radius) < 1e-12 and job.profile.robot.drive == random_robot(1).drive
    assert abs(_radius(nav_jobs(room, 1, 0.2, ["bounce"])[0]) - 0.2) < 1e-12


def test_seeded_willow_trial_that_arrived_wrong_now_truly_succeeds() -> None:
    """Navigation Monte Carlo trial willow, seed 47: at its second contact the smoother settled 0.27 m along the
    wall from the best hypothesis with a 1 cm posterior; the ambiguity check skipped the best hypothesis, so the
    loop declared arrival 0.40 m from the goal (believed arrived, wrong). With the best hypothesis checked the
    covariance is widened along the wall, confirming bumps follow, and the truth ends within the tolerance.
    Since the smoother's per-contact direction sigmas and impact-pulse windows, that contact no longer settles
    on the wrong side (no ambiguity is raised on this trial): the guard itself is pinned by the guard tests
    above; this trial pins that the seed truly succeeds."""
    from pathlib import Path

    from graphbounce.reproduce.navigation import NavJob, nav_trial_job

    willow = Path(__file__).resolve().parents[1] / "maps" / "willow" / "willow-2010-02-18-0.10.yaml"
    row = nav_trial_job(NavJob(str(willow), "willow", 47, "bounce"))
    assert row["outcome"] == "success" and row["believed_arrived"], row
    assert row["final_error_m"] < 0.3, row


def test_detector_direction_sigma_reaches_the_smoothers_normal_factor(monkeypatch) -> None:
    """In the loop, each contact's normal factor takes the detector's direction sigma as a recorded run's
    does (``SmootherConfig.contact_normal_sigma_of``), not the config's fixed ``contact_normal_sigma``:
    checked on the contact record and on the noise model of the normal factor handed to the solver."""
    import gtsam

    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.graph import KeyframeGraph
    from graphbounce.smoother.online import OnlineSmoother

    made: list[float] = []
    orig = KeyframeGraph.contact_factors

    def spy(self, *a, **k):
        facs = orig(self, *a, **k)
        nm = facs[1].noiseModel()  # [distance, normal]
        made.append(float((nm.noise() if isinstance(nm, gtsam.noiseModel.Robust) else nm).sigmas()[0]))
        return facs

    monkeypatch.setattr(KeyframeGraph, "contact_factors", spy)
    esdf = corridor(3.0)
    sim = Simulator(esdf, rng=2, start_pose=(1.0, 1.5, 0.0))
    cfg = SmootherConfig()
    est = OnlineSmoother(esdf, np.array([1.0, 1.5, 0.0]), sim.initial_cov(), cfg, mode="isam2")
    out = navigate(SimulatedRobot(sim), est, _ScriptedPlanner(esdf), np.array([8.0, 1.5]), NavConfig(threshold=0.3, max_duration=60.0, adapt_noise=False))
    assert len(est.contacts) >= 2 and len(made) >= len(est.contacts), (out.log.events, made)
    for rec in est.contacts:
        # the estimator takes the contact at the detector's onset (NavConfig.contact_timing "onset"), not at
        # its pulse end a few tens of ms later
        t_det, _, _, s_det = max((d for d in out.log.detections if d[0] <= rec.t), key=lambda d: d[0])
        assert abs(rec.t - t_det) < 1e-9, (rec.t, t_det)
        assert np.isfinite(s_det) and s_det > 0
        want = math.hypot(cfg.contact_normal_gain * s_det, cfg.contact_normal_floor)
        assert abs(want - cfg.contact_normal_sigma) > 1e-3  # the config's fixed sigma would fail below
        assert rec.normal_sigma is not None and abs(rec.normal_sigma - want) < 1e-12, (rec.normal_sigma, want)
        assert min(abs(m - want) for m in made) < 1e-12, (want, made)


def test_seeded_depot_trial_that_arrived_wrong_on_a_wiggling_wall_now_truly_succeeds(monkeypatch) -> None:
    """Navigation Monte Carlo trial depot, seed 5: with the detector's direction sigma (about 0.015 rad for a clean
    impact) and the smoother's 0.003 rad normal floor, four confirming bumps of one straight wall shrank the posterior
    along that wall (0.12 -> 0.05 m) by the ESDF normal's cell-to-cell wiggle, and the loop declared arrival 0.313 m
    from the goal (believed arrived, wrong; NEES 38). With the navigation floor (``NavConfig.contact_normal_floor``,
    0.03 rad, applied to the online smoother) the truth ends within the tolerance, and the smoother the loop built
    carries that floor."""
    from pathlib import Path

    from graphbounce.reproduce.navigation import NavJob, nav_trial_job
    from graphbounce.smoother import online

    floors: list[float] = []
    init0 = online.OnlineSmoother.__init__

    def spy(self, esdf, pose, cov, cfg=None, *a, **k):
        floors.append(float(cfg.contact_normal_floor))
        init0(self, esdf, pose, cov, cfg, *a, **k)

    monkeypatch.setattr(online.OnlineSmoother, "__init__", spy)
    depot = Path(__file__).resolve().parents[1] / "maps" / "depot" / "depot.yaml"
    row = nav_trial_job(NavJob(str(depot), "depot", 5, "bounce"))
    assert floors and floors[0] == NavConfig().contact_normal_floor == 0.03, floors
    assert row["outcome"] == "success" and row["final_error_m"] < 0.2 and row["nees_final"] < 9.21, row


def test_loop_contact_timing_onset_or_pulse_end(monkeypatch) -> None:
    """``NavConfig.contact_timing``: "onset" hands the estimator the detector's stamp, "pulse-end" the end of the
    impact pulse measured in the controller's IMU ring (after the onset, at most ``PULSE_SEARCH_S`` later); an
    unknown value is a ConfigError."""
    from graphbounce.errors import ConfigError
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.online import OnlineSmoother
    from graphbounce.smoother.timing import PULSE_SEARCH_S

    with pytest.raises(ConfigError):
        NavConfig(contact_timing="end")
    esdf = corridor(3.0)
    lags = {}
    for timing in ("onset", "pulse-end"):
        sim = Simulator(esdf, rng=2, start_pose=(1.0, 1.5, 0.0))
        est = OnlineSmoother(esdf, np.array([1.0, 1.5, 0.0]), sim.initial_cov(), SmootherConfig(), mode="isam2")
        out = navigate(SimulatedRobot(sim), est, _ScriptedPlanner(esdf), np.array([8.0, 1.5]),
                       NavConfig(threshold=0.3, max_duration=60.0, adapt_noise=False, contact_timing=timing))
        assert est.contacts, out.log.events
        lags[timing] = [rec.t - max(d[0] for d in out.log.detections if d[0] <= rec.t + 1e-9) for rec in est.contacts]
    assert all(abs(x) < 1e-9 for x in lags["onset"]), lags
    # the simulator's default half-sine pulse at 0.3 m/s lasts about 20 ms: its end is measured that far after the onset
    assert all(0.01 < x <= PULSE_SEARCH_S for x in lags["pulse-end"]), lags


def test_seeded_willow_trial_that_failed_with_pulse_end_contacts_now_truly_succeeds() -> None:
    """Navigation Monte Carlo trial willow, seed 21: with contacts taken at the end of their impact pulse in the
    loop, the first contact (a rasterised diagonal wall) settled 6 cm along the wall from the truth with a 9 mm
    posterior (NEES 59); the next planned contact was missed and the loop stopped uncertain at the goal with the
    truth 0.305 m from it. With contacts at the detector's onset that contact lands on the truth and the trial
    arrives; asserted on the true final position."""
    from pathlib import Path

    from graphbounce.reproduce.navigation import NavJob, nav_trial_job

    willow = Path(__file__).resolve().parents[1] / "maps" / "willow" / "willow-2010-02-18-0.10.yaml"
    row = nav_trial_job(NavJob(str(willow), "willow", 21, "bounce"))
    assert row["outcome"] == "success" and row["believed_arrived"], row
    assert row["final_error_m"] < 0.1 and row["missed_contacts"] == 0, row
