"""Active collision navigation in closed loop: plan, drive, bump, smooth, replan.

The loop never sees ground truth. It plans from the online estimator's current pose and marginal
position covariance (map frame), and hands the motions to the
:class:`~graphbounce.nav.controller.Controller` (which owns sensing and the one contact detector):
follow the plan's segments, drive into the wall at bounce nodes until the IMU detects the contact,
back off along the contact normal and replan. It also replans when the estimate's uncertainty
exceeds what the plan predicted by a margin, and when a planned contact does not happen within the
expected distance. Before each plan, the controller's consistency guards apply the covariance
inflations they collected (misses, surprising or ambiguous contacts); from a covariance wider than
``recover_above`` times the threshold (where the planner rarely finds a bounce plan) or when no
plan is found, the loop first bumps the nearby wall that best reduces it (a recovery bump). The
loop declares arrival only when the estimate is at the goal, its uncertainty is within the arrival
bound, no inflation is left unconfirmed by a later confirming contact, and the robot has not driven
more than ``confirm_after`` since its last confirming contact; otherwise it bumps a nearby wall
(:meth:`~graphbounce.nav.controller.Controller.confirm_bump`; without one in reach it replans
under a lower threshold) and comes back; after ``max_confirmations`` such attempts it stops with
reason "uncertain_at_goal" rather than claim an arrival it cannot confirm.

Estimators live in :mod:`graphbounce.nav.estimators`, the parameters in :mod:`graphbounce.nav.config`.
Success is judged by the caller with ground truth (see :func:`graphbounce.nav.sim_robot.navigate_sim`).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from graphbounce.core.geometry import semi_major_sigma
from graphbounce.detection import DetectionConfig
from graphbounce.errors import ConfigError
from graphbounce.nav.config import NavConfig
from graphbounce.nav.controller import Controller
from graphbounce.nav.estimators import ConsistentSmoother, DeadReckoningEstimator, Estimator
from graphbounce.nav.records import NavLog, NavOutcome
from graphbounce.nav.robot import Robot
from graphbounce.smoother.online import OnlineSmoother

__all__ = ["NavConfig", "NavLog", "NavOutcome", "navigate", "as_estimator", "DeadReckoningEstimator", "ConsistentSmoother"]


def as_estimator(estimator: Any, cfg: NavConfig) -> Estimator:
    """The loop's view of ``estimator``: an :class:`~graphbounce.smoother.online.OnlineSmoother` is
    wrapped in :class:`ConsistentSmoother` (restarted on inflation when ``cfg.restart_estimator``);
    anything else is used as it is."""
    if isinstance(estimator, OnlineSmoother):
        return ConsistentSmoother(estimator, restart=cfg.restart_estimator)
    return estimator


class _Planning:
    """Replanning state of one run: the planner, its adapted odometry noise and relaxations (internal)."""

    def __init__(self, planner: Any, goal: np.ndarray, cfg: NavConfig, mode: str, ctl: Controller) -> None:
        self.planner = planner
        self.goal = goal
        self.cfg = cfg
        self.mode = mode
        self.ctl = ctl
        self.relaxed = 0
        self.noise_scale = cfg.noise_scale0
        self._planners: dict[float, Any] = {}

    def scaled_planner(self) -> Any:
        """The planner with its odometry noise scaled by ``noise_scale`` (same roadmap, cached)."""
        if not self.cfg.adapt_noise or abs(self.noise_scale - 1.0) < 1e-3:
            return self.planner
        key = round(math.log(self.noise_scale), 1)
        pl = self._planners.get(key)
        if pl is None:
            base = self.planner
            n = base.config.noise
            f = math.sqrt(math.exp(key))
            noise = replace(n, xy_per_sqrt_m=n.xy_per_sqrt_m * f, xy_per_sqrt_s=n.xy_per_sqrt_s * f)
            pl = type(base)(base.esdf, replace(base.config, noise=noise), roadmap=base.roadmap)
            self._planners[key] = pl
        return pl

    def adapt(self, cov_start: np.ndarray, cov_end: np.ndarray, pred_start: np.ndarray, pred_end: np.ndarray) -> None:
        """Update ``noise_scale`` from one contact-free segment (traces of actual vs predicted growth)."""
        if not self.cfg.adapt_noise:
            return
        actual = float(np.trace(cov_end) - np.trace(cov_start))
        predicted = float(np.trace(pred_end) - np.trace(pred_start))
        if predicted <= 1e-8 or actual <= 0:
            return
        ratio = actual / predicted * self.noise_scale  # the scale that would have predicted it
        lo, hi = self.cfg.noise_scale_bounds
        new = math.exp(0.5 * math.log(self.noise_scale) + 0.5 * math.log(min(max(ratio, lo), hi)))
        self.noise_scale = min(max(new, lo), hi)

    def plan(self, threshold: float | None = None) -> Any:
        """Plan from the current estimate and covariance to the goal (under ``threshold``, default the config's)."""
        ctl = self.ctl
        now = ctl.robot.now()
        pose = ctl.est.current_pose()
        cov = ctl.est.current_position_cov()
        planner = self.scaled_planner()
        thr = self.cfg.threshold if threshold is None else threshold
        start = pose[:2].copy()
        d, _ = self.planner.esdf.query(start)
        if float(d) < 0.0:
            # the estimate sits inside an inflated obstacle (e.g. right after a contact): plan from
            # the nearest free point along the outward normal
            n, _ = self.planner.esdf.normal(start)
            nn = float(np.linalg.norm(n))
            if nn > 1e-6:
                start = start + n / nn * (0.02 - float(d))
        if self.mode == "shortest":
            res = planner.shortest_path(start, self.goal)
        else:
            res = planner.plan(start, self.goal, thr, start_cov=cov)
            if not res.found and res.min_feasible_threshold is not None and math.isfinite(res.min_feasible_threshold):
                relaxed = res.min_feasible_threshold * self.cfg.relax_factor
                self.relaxed += 1
                ctl.log.events.append((now, f"threshold {thr} m infeasible from here; relaxed to {relaxed:.3f} m"))
                res = planner.plan(start, self.goal, relaxed, start_cov=cov)
            if not res.found:
                # no plan under any threshold from here (e.g. the roadmap cannot connect the estimate):
                # fall back to the plain shortest path rather than stopping
                fallback = planner.shortest_path(start, self.goal)
                if fallback.found:
                    ctl.log.events.append((now, f"no bounce plan ({res.reason}); following the shortest path"))
                    res = fallback
        ctl.log.plans.append((now, res))
        ctl.log.plan_states.append((now, np.asarray(pose[:2], float).copy(), np.asarray(cov, float).copy()))
        return res


def navigate(
    robot: Robot,
    estimator: Any,
    planner: Any,
    goal: np.ndarray,
    config: NavConfig | None = None,
    mode: str = "bounce",
    drive: str = "omni",
    detection: DetectionConfig | None = None,
) -> NavOutcome:
    """Drive ``robot`` to ``goal`` (map frame, m) using ``estimator`` and ``planner``.

    Args:
        robot: the robot (real drivers or :class:`~graphbounce.nav.sim_robot.SimulatedRobot`).
        estimator: online estimator already initialised at the known start pose: an
            :class:`~graphbounce.smoother.online.OnlineSmoother` (wrapped by :func:`as_estimator`)
            or an :class:`~graphbounce.nav.estimators.Estimator`. Its own IMU contact detector is
            never fed: the loop runs the detector and passes contacts in.
        planner: a :class:`planner.api.BouncePlanner` for the map.
        goal: (2,) goal position in map (m).
        config: loop parameters.
        mode: "bounce" (bounce planner under the threshold) or "shortest" (shortest path, passive).
        drive: "omni" or "diff" (the controller's kinematics).
        detection: a :class:`graphbounce.detection.DetectionConfig` for the IMU contact detector.

    Returns:
        A :class:`NavOutcome` (estimate side only; the caller judges success with ground truth).
    """
    if mode not in ("bounce", "shortest"):
        raise ConfigError(f"navigate: mode must be 'bounce' or 'shortest', got {mode!r}")
    cfg = config or NavConfig()
    wall0 = time.perf_counter()
    goal = np.asarray(goal, dtype=float).reshape(2)
    est = as_estimator(estimator, cfg)
    log = NavLog()
    ctl = Controller(robot, est, planner.esdf, cfg, drive, mode, detection, log)
    pl = _Planning(planner, goal, cfg, mode, ctl)
    ctl.hold_yaw = float(est.current_pose()[2]) if drive == "omni" else None
    ctl.feed(robot.command(0.0, 0.0, 0.0, cfg.control_dt))
    arrive_unc = cfg.arrive_max_uncertainty if cfg.arrive_max_uncertainty is not None else cfg.threshold + cfg.replan_margin
    replans = -1
    confirmations = 0
    recoveries = 0
    reason = "timeout"
    arrived = False
    force_threshold: float | None = None
    while ctl.elapsed() < cfg.max_duration:
        if replans >= cfg.max_replans:
            reason = "too_many_replans"
            break
        ctl.apply_pending()
        if (mode == "bounce" and cfg.recover_above is not None and recoveries < cfg.max_recoveries and force_threshold is None
                and float(semi_major_sigma(est.current_position_cov())) > cfg.recover_above * cfg.threshold):
            recoveries += 1
            if ctl.confirm_bump("recovery"):
                ctl.apply_pending()
        res = pl.plan(force_threshold)
        force_threshold = None
        replans += 1
        if not res.found:
            doubt = ctl.unconfirmed or (cfg.recover_above is not None
                                        and float(semi_major_sigma(est.current_position_cov())) > cfg.recover_above * cfg.threshold)
            if mode == "bounce" and doubt and recoveries < cfg.max_recoveries:
                # the estimate is in doubt and may sit where the roadmap cannot reach: bump a nearby wall and retry
                # (from a trusted estimate, an unreachable goal is a fact of the map: stop)
                recoveries += 1
                log.events.append((robot.now(), f"no plan ({res.reason}): recovery bump"))
                if ctl.confirm_bump("recovery"):
                    continue
            reason = "no_plan"
            log.events.append((robot.now(), f"no plan: {res.reason}: {res.message}"))
            break
        wps = res.waypoints
        replan = False
        for i in range(1, len(wps)):
            w = wps[i]
            target = np.array([w.x, w.y])
            prev = est.current_pose()[:2] if i == 1 else np.array([wps[i - 1].x, wps[i - 1].y])
            if w.bounce:
                ctl.bounce(target, np.asarray(w.normal, float))
                replan = True  # replan after each contact (or miss)
                break
            cov_before = est.current_position_cov()
            c_before = ctl.contacts_seen
            ok, _ = ctl.goto(target, prev, (float(semi_major_sigma(cov_before)), w.uncertainty_before))
            if ctl.contacts_seen == c_before:
                # contact-free stretch: compare the estimator's growth with the plan's (pro rata)
                cov_after = est.current_position_cov()
                seg = max(float(np.linalg.norm(target - prev)), 1e-9)
                frac = min(1.0, float(np.linalg.norm(est.current_pose()[:2] - prev)) / seg)
                p0 = np.asarray(wps[i - 1].cov)
                pl.adapt(cov_before, cov_after, p0, p0 + frac * (np.asarray(w.cov) - p0))
            if not ok:
                replan = True
                break
            unc = float(semi_major_sigma(est.current_position_cov()))
            if mode == "bounce" and unc > w.uncertainty + cfg.replan_margin and i < len(wps) - 1:
                log.events.append((robot.now(), f"uncertainty {unc:.3f} m exceeds predicted {w.uncertainty:.3f} m: replan"))
                replan = True
                break
        if replan:
            continue
        p = est.current_pose()[:2]
        if float(np.linalg.norm(p - goal)) < cfg.arrive_tolerance * 1.5:
            unc = float(semi_major_sigma(est.current_position_cov()))
            stale = cfg.confirm_after is not None and ctl.since_consistent > cfg.confirm_after
            doubtful = mode == "bounce" and cfg.consistency and bool(ctl.pending or ctl.unconfirmed or unc > arrive_unc or stale)
            if doubtful:
                if confirmations >= cfg.max_confirmations:
                    reason = "uncertain_at_goal"  # the loop knows it cannot confirm: not an arrival
                    log.events.append((robot.now(), f"at the goal but still uncertain ({unc:.3f} m) after {confirmations} confirmation plans: giving up"))
                    break
                confirmations += 1
                why = ("unconfirmed after an inflation" if (ctl.pending or ctl.unconfirmed) else
                       f"uncertainty {unc:.3f} m > {arrive_unc:.3f} m" if unc > arrive_unc else f"{ctl.since_consistent:.1f} m since the last consistent contact")
                log.events.append((robot.now(), f"at the goal but {why}: confirm"))
                if cfg.confirm_bump:
                    ctl.apply_pending()
                    if ctl.confirm_bump():
                        continue  # replan back to the goal from the confirmed (or inflated) estimate
                log.events.append((robot.now(), "no wall to bump nearby: replan for a confirming contact"))
                # a threshold below the current uncertainty: the plan must bounce
                force_threshold = max(min(0.9 * arrive_unc, 0.5 * unc) if unc <= arrive_unc else 0.9 * arrive_unc, 1e-3)
                continue
            arrived = True
            reason = "arrived"
            break
    ctl.feed(robot.command(0.0, 0.0, 0.0, cfg.control_dt))
    return NavOutcome(
        arrived=arrived,
        reason=reason,
        final_pose=est.current_pose(),
        final_uncertainty=float(semi_major_sigma(est.current_position_cov())),
        contacts=ctl.contacts_seen,
        planned_contacts=ctl.planned,
        missed_contacts=ctl.missed,
        replans=max(replans, 0),
        relaxed=pl.relaxed,
        duration_s=ctl.elapsed(),
        wall_time_s=time.perf_counter() - wall0,
        log=log,
        noise_scale=pl.noise_scale,
        inflations=ctl.inflations,
        confirmations=confirmations,
        confirm_bumps=ctl.confirm_bumps,
        wrong_face=ctl.wrong_face,
        ambiguous=ctl.ambiguous,
    )
