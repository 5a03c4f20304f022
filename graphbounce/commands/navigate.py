"""``graphbounce navigate``: one closed-loop navigation in the simulator (plan, drive, bump, smooth, replan).

Exit status 0 when the true final position is within the goal tolerance, 3 when it is not (the
reason is printed, and is ``not_reached_reason`` in the JSON), 1 on a usage/map error (e.g. a start
in an obstacle or a goal outside the map).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any
from dataclasses import replace

import numpy as np

from graphbounce.commands.common import check_output_file, require_free, warn_yaw
from graphbounce.commands.io_args import connect_to_viewer, recorder_from_args
from graphbounce.commands.localize_global import navigate_unknown, start_pose_arg
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import EXIT_NOT_MET, ConfigError
from graphbounce.io.atomic import dumps
from graphbounce.nav.sim_robot import NavTrial, navigate_sim
from graphbounce.commands.io_args import resolve_profile
from planner.api import BouncePlanner

GOAL_TOLERANCE = 0.3  # m, success radius of the true final position


def not_reached_reason(trial: NavTrial) -> str | None:
    """Why the goal was not reached (None if it was), from the loop's stop reason and the true final error."""
    if trial.reached:
        return None
    o = trial.outcome
    if o.reason == "arrived":
        return (f"the estimate arrived but the true final position is {trial.final_error_m:.3f} m from the goal "
                f"(tolerance {GOAL_TOLERANCE} m; estimate error {trial.final_estimate_error_m:.3f} m)")
    if o.reason == "no_plan":
        detail = next((msg for _, msg in reversed(o.log.events) if msg.startswith("no plan")), "no plan")
        return f"{detail} (true final error {trial.final_error_m:.3f} m)"
    texts = {"timeout": "time-out before arriving", "too_many_replans": "too many replans"}
    return f"{texts.get(o.reason, o.reason)} (true final error {trial.final_error_m:.3f} m)"


def run(args: argparse.Namespace) -> int:
    """Navigate from ``--start`` to ``--goal`` on ``--map`` and print the outcome (JSON with ``--json``)."""
    profile = resolve_profile(args, topics=False)  # --params/--set; fills --robot-radius left unset
    if args.threshold is None:
        args.threshold = profile.nav.threshold
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise ConfigError(f"--threshold must be > 0 m, got {args.threshold}")
    nav_cfg = replace(profile.nav, threshold=float(args.threshold))
    check_output_file(args.rrd, "--rrd", suffix=".rrd")
    esdf = build_esdf(load_map(args.map), robot_radius=args.robot_radius)
    start = start_pose_arg(args.start)
    if start is None:  # --start unknown: localize by chosen bumps first
        require_free(esdf, args.goal, "--goal")
        return navigate_unknown(args, profile, nav_cfg, esdf, BouncePlanner(esdf, profile.planner))
    if args.true_start is not None:
        raise ConfigError("--true-start: only with --start unknown")
    args.start = start
    require_free(esdf, args.start[:2], "--start")
    require_free(esdf, args.goal, "--goal")
    warn_yaw("navigate", "--start", float(args.start[2]))
    connect = connect_to_viewer(args, "navigate")  # before the long work
    if not args.json:
        (x, y, yaw), (gx, gy) = args.start, args.goal
        print(f"navigating ({x:.2f}, {y:.2f}, {yaw:.3f}) -> ({gx:.2f}, {gy:.2f}) with the {args.planner} planner and {args.estimator} ...",
              file=sys.stderr)
    trial = navigate_sim(esdf, np.asarray(args.start, float), np.asarray(args.goal, float), nav_cfg,
                         seed=args.seed, planner_mode=args.planner, estimator=args.estimator, goal_tolerance=GOAL_TOLERANCE,
                         drive=profile.robot.drive, planner=BouncePlanner(esdf, profile.planner),
                         smoother_config=profile.smoother, detection=profile.detection)
    out: dict[str, Any] = trial.to_dict()
    reason = not_reached_reason(trial)
    out["not_reached_reason"] = reason
    rec = recorder_from_args(args, "navigate", connect=connect, recording_id="navigation")
    if rec is not None:
        from graphbounce.viz.rerun_log import log_navigation

        found = [(t, p) for t, p in trial.outcome.log.plans if p.found]
        log_navigation(rec, esdf, run=trial.run, estimate=trial.estimate(), plans=[p for _, p in found],
                       plan_times=[t for t, _ in found], contacts=trial.outcome.log.detected_contacts(),
                       start=list(args.start[:2]), goal=list(args.goal))
        rec.close()
        out["rrd"] = args.rrd
    code = 0 if reason is None else EXIT_NOT_MET
    if args.json:
        print(dumps(out))
        return code
    print(f"reached        {out['reached']} (true final error {out['final_error_m']:.3f} m, tolerance {GOAL_TOLERANCE} m)")
    if reason is not None:
        print(f"not reached    {reason}")
    print(f"uncertainty    {out['final_uncertainty_m']:.3f} m at the end")
    print(f"contacts       {out['contacts']} ({out['planned_contacts']} planned, {out['missed_contacts']} missed)")
    print(f"replans        {out['replans']}")
    print(f"path           {out['path_length_m']:.2f} m in {out['duration_s']:.1f} s (computed in {out['wall_time_s']:.1f} s)")
    if args.rrd:
        print(f"recording      {args.rrd}  (view: graphbounce view {args.rrd})")
    return code
