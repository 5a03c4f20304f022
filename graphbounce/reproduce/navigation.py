"""Monte Carlo navigation trials: jobs for :func:`graphbounce.runner.run_batch`, judged by ground truth.

One job = one (map, seed, method) trial: a seeded random start/goal pair 15-40 m apart in the map's
largest free region (or a fixed query, ``NavJob.start``/``goal``), the simulator as the robot, and
one of three methods:

* ``bounce``: bounce planner + online smoother (ours);
* ``shortest-passive``: shortest path on the roadmap, same online smoother (contacts used only
  when they happen by accident);
* ``shortest-odom``: shortest path on dead reckoning.

Every trial is classified by :func:`classify` from the **true** final position (never the
estimate): ``success`` (true final position within the goal tolerance), ``believed_wrong`` (the
loop declared arrival but the truth is outside the tolerance: the worst failure, the robot does
not know it failed), or the loop's own failure reason when it gave up (``timeout``, ``no_plan``,
``too_many_replans``, ``uncertain_at_goal``; a give-up that happens to end within the tolerance still counts as success).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

METHODS = {
    "bounce": ("bounce", "fixed-lag"),
    "shortest-passive": ("shortest", "fixed-lag"),
    "shortest-odom": ("shortest", "odom"),
}
OUTCOMES = ("success", "believed_wrong", "timeout", "no_plan", "too_many_replans", "uncertain_at_goal")


def classify(believed_arrived: bool, loop_reason: str, true_error_m: float, goal_tolerance_m: float) -> str:
    """The trial's outcome from the true final error (m) and what the loop believed.

    Returns:
        "success" when ``true_error_m <= goal_tolerance_m``; otherwise "believed_wrong" when the
        loop declared arrival, else the loop's reason ("timeout", "no_plan", "too_many_replans",
        "uncertain_at_goal").
    """
    if math.isfinite(true_error_m) and true_error_m <= goal_tolerance_m:
        return "success"
    if believed_arrived:
        return "believed_wrong"
    return loop_reason if loop_reason in OUTCOMES else "timeout"


CHI2_2DOF_99 = 9.21  # 99 % quantile of chi^2 with 2 dof: a consistent 2-D position estimate exceeds it 1 % of the time


def position_nees(t: np.ndarray, est_xy: np.ndarray, cov: np.ndarray, gt_t: np.ndarray, gt_xy: np.ndarray) -> np.ndarray:
    """NEES of position estimates against ground truth: ``e^T P^-1 e`` per sample (2 dof).

    Args:
        t: (N,) estimate stamps (s); est_xy: (N, 2) estimated positions (map, m); cov: (N, 2, 2) their
            covariances (m^2); gt_t: (M,) ground-truth stamps (s); gt_xy: (M, 2) true positions (map, m),
            linearly interpolated at ``t``.
    """
    t = np.asarray(t, float)
    g = np.column_stack([np.interp(t, gt_t, gt_xy[:, 0]), np.interp(t, gt_t, gt_xy[:, 1])])
    e = g - np.asarray(est_xy, float).reshape(-1, 2)
    c = np.asarray(cov, float).reshape(-1, 2, 2) + np.eye(2) * 1e-12
    return np.einsum("ni,ni->n", e, np.linalg.solve(c, e[:, :, None])[:, :, 0])


def nees_summary(trial: Any) -> dict[str, float]:
    """NEES diagnostics of a :class:`~graphbounce.nav.sim_robot.NavTrial`'s online estimate: final value,
    median over the run, the fraction of control steps above the 99 % chi^2 quantile, and the NEES of
    the estimate each (re)plan started from (``nees_replans``, its median and fraction above that quantile)."""
    log = trial.outcome.log
    if not log.t:
        return {}
    n = position_nees(np.asarray(log.t), np.asarray(log.est)[:, :2], np.asarray(log.cov), trial.gt_t, trial.gt_pose[:, :2])
    out = {"nees_final": float(n[-1]), "nees_median": float(np.median(n)), "nees_frac_above_99": float(np.mean(n > CHI2_2DOF_99))}
    if log.plan_states:
        ps = log.plan_states
        r = position_nees(np.array([p[0] for p in ps]), np.array([p[1] for p in ps]), np.array([p[2] for p in ps]), trial.gt_t, trial.gt_pose[:, :2])
        out.update({"nees_replans": [float(v) for v in r], "nees_replan_median": float(np.median(r)),
                    "nees_replan_frac_above_99": float(np.mean(r > CHI2_2DOF_99))})
    return out


@dataclass(frozen=True)
class NavJob:
    """One trial. Distances in metres; ``seed`` seeds both the start/goal pick and the simulator.

    ``profile`` (a :class:`graphbounce.params.Profile`, None: the defaults) gives the planner,
    smoother, detector, odometry noise, drive and navigation settings of the trial (the job's
    ``threshold``, ``max_duration`` and ``miss_free_space`` win over its ``nav``); ``robot_radius``
    None takes the profile's. ``start`` (x, y) and ``goal`` (x, y), map frame, fix the query (the
    start yaw still comes from the seed); None picks a random pair ``min_dist``..``max_dist`` apart.
    ``goal_tolerance``: the true final position must be this close to the goal for success (m).
    ``robot``: a robot of the simulator's zoo to simulate (its sensor rates, noise, slip and
    impacts; :func:`zoo_robot`); None: the default simulator.
    ``arrive_sigmas``: the loop declares arrival only when its 1-sigma uncertainty is at most
    ``goal_tolerance / arrive_sigmas`` (3: a consistent estimate is then outside the tolerance about
    1 % of the time); None keeps the profile's ``nav.arrive_max_uncertainty``.
    """

    map_path: str
    map_name: str
    seed: int
    method: str
    threshold: float = 0.2
    min_dist: float = 15.0
    max_dist: float = 40.0
    robot_radius: float | None = 0.2
    max_duration: float = 600.0
    miss_free_space: bool = False
    profile: Any = None
    goal_tolerance: float = 0.3
    start: tuple[float, float] | None = None
    goal: tuple[float, float] | None = None
    robot: str | None = None
    arrive_sigmas: float | None = 3.0


def zoo_robot(spec: str) -> Any:
    """The simulator robot ``spec`` names: a :data:`graphbounce.sim.robots.PROFILES` name, a robot
    YAML file, or ``random-K``, the fixed random draw ``random_robot(K)`` (the zoo's naming, as
    ``scripts/eval_zoo.py`` uses it)."""
    from dataclasses import replace

    from graphbounce.sim.robots import load_robot

    head, _, k = spec.partition("-")
    if head == "random" and k.isdigit():
        return replace(load_robot("random", seed=int(k)), name=spec)
    return load_robot(spec)


def _radius(job: NavJob) -> float:
    if job.robot_radius is not None:
        return float(job.robot_radius)
    return float(job.profile.robot.radius) if job.profile is not None else 0.2


def _planner_config(job: NavJob) -> Any:
    from planner.api import PlannerConfig

    return job.profile.planner if job.profile is not None else PlannerConfig()


@functools.lru_cache(maxsize=8)
def _esdf_and_planner(map_path: str, robot_radius: float, planner_config: Any = None) -> tuple[Any, Any]:
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner.api import BouncePlanner

    esdf = build_esdf(load_map(map_path), robot_radius=robot_radius)
    return esdf, BouncePlanner(esdf, planner_config)


def start_goal(job: NavJob) -> tuple[np.ndarray, np.ndarray]:
    """The trial's start pose (x, y, yaw) and goal (x, y) in map, from ``job.seed`` (same for every method)."""
    from graphbounce.nav.sim_robot import pick_start_goal

    rng = np.random.default_rng([job.seed, 7919])
    if job.start is not None and job.goal is not None:
        yaw = float(rng.uniform(-math.pi, math.pi))
        return np.array([job.start[0], job.start[1], yaw], float), np.asarray(job.goal, float).reshape(2)
    esdf, _ = _esdf_and_planner(job.map_path, _radius(job), _planner_config(job))
    return pick_start_goal(esdf, rng, job.min_dist, job.max_dist)


def nav_trial_job(job: NavJob) -> dict[str, Any]:
    """Run one trial; returns the trial's JSON row (``outcome``, ``reached`` (truth), ``believed_arrived``, ...)."""
    from dataclasses import replace

    from graphbounce.nav.config import NavConfig
    from graphbounce.nav.sim_robot import navigate_sim

    p = job.profile
    esdf, planner = _esdf_and_planner(job.map_path, _radius(job), _planner_config(job))
    start, goal = start_goal(job)
    mode, estimator = METHODS[job.method]
    sim_config = None
    if job.robot is not None:
        sim_config = zoo_robot(job.robot).sim_config()
    nav = replace(p.nav if p is not None else NavConfig(), threshold=job.threshold, max_duration=job.max_duration, miss_free_space=job.miss_free_space)
    if job.arrive_sigmas is not None:
        nav = replace(nav, arrive_max_uncertainty=job.goal_tolerance / job.arrive_sigmas)
    trial = navigate_sim(esdf, start, goal, nav, seed=job.seed, planner_mode=mode, estimator=estimator, planner=planner,
                         smoother_config=p.smoother if p is not None else None, detection=p.detection if p is not None else None,
                         drive=p.robot.drive if p is not None else "omni", goal_tolerance=job.goal_tolerance,
                         sim_config=sim_config)
    row = trial.to_dict()
    o = trial.outcome
    outcome = classify(o.arrived, o.reason, trial.final_error_m, job.goal_tolerance)
    row.update({"map": job.map_name, "seed": job.seed, "robot": job.robot, "method": job.method, "threshold_m": job.threshold,
                "goal_tolerance_m": job.goal_tolerance, "believed_arrived": bool(o.arrived), "outcome": outcome,
                "reached": outcome == "success",
                "start": start.tolist(), "goal": goal.tolist(), "straight_line_m": float(np.hypot(*(start[:2] - goal)))})
    row.update(nees_summary(trial))
    row.update({"inflations": int(o.inflations), "confirmations": int(o.confirmations), "confirm_bumps": int(o.confirm_bumps),
                "wrong_face": int(o.wrong_face), "ambiguous": int(o.ambiguous)})
    return row


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (map, method): true success rate, believed-but-wrong rate, give-ups, true final error
    median/p90, mean contacts, path length, time."""
    out = []
    keys = sorted({(r.get("map"), r.get("method")) for r in rows if r.get("ok", True) and "outcome" in r})
    for m, meth in keys:
        rs = [r for r in rows if r.get("map") == m and r.get("method") == meth and "outcome" in r]
        err = np.array([r["final_error_m"] for r in rs])
        oc = [r["outcome"] for r in rs]
        row = {
            "map": m, "method": meth, "trials": len(rs),
            "success_rate": float(np.mean([o == "success" for o in oc])),
            "believed_wrong_rate": float(np.mean([o == "believed_wrong" for o in oc])),
            "gave_up_rate": float(np.mean([o not in ("success", "believed_wrong") for o in oc])),
            "outcomes": {k: int(sum(o == k for o in oc)) for k in OUTCOMES},
            "final_error_median_m": float(np.median(err)), "final_error_p90_m": float(np.percentile(err, 90)),
            "contacts_mean": float(np.mean([r["contacts"] for r in rs])),
            "path_length_median_m": float(np.median([r["path_length_m"] for r in rs])),
            "duration_median_s": float(np.median([r["duration_s"] for r in rs])),
            "wall_median_s": float(np.median([r["wall_time_s"] for r in rs])),
        }
        if all("nees_final" in r for r in rs):
            row["nees_final_median"] = float(np.median([r["nees_final"] for r in rs]))
            row["nees_final_p90"] = float(np.percentile([r["nees_final"] for r in rs], 90))
        rep = np.concatenate([np.asarray(r.get("nees_replans", []), float) for r in rs]) if rs else np.zeros(0)
        if rep.size:
            row["nees_replan_median"] = float(np.median(rep))
            row["nees_replan_p90"] = float(np.percentile(rep, 90))
            row["nees_replan_frac_above_99"] = float(np.mean(rep > CHI2_2DOF_99))
        out.append(row)
    return out


def totals(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method over all maps: trials, success rate and believed-but-wrong rate (truth-judged)."""
    out: dict[str, dict[str, Any]] = {}
    for meth in sorted({r.get("method") for r in rows if "outcome" in r}):
        oc = [r["outcome"] for r in rows if r.get("method") == meth and "outcome" in r]
        out[meth] = {"trials": len(oc), "success": int(sum(o == "success" for o in oc)),
                     "believed_wrong": int(sum(o == "believed_wrong" for o in oc)),
                     "success_rate": float(np.mean([o == "success" for o in oc])),
                     "believed_wrong_rate": float(np.mean([o == "believed_wrong" for o in oc]))}
    return out
