"""``graphbounce plan``: plan a bounce path under an uncertainty threshold on a map.

Loads the map, builds its ESDF (robot radius ``--robot-radius``) and the collision roadmap,
plans from ``--start`` to ``--goal`` with an isotropic start sigma (``--start-sigma``) and
prints the result (one JSON object with ``--json``: ``found``, ``reason``, ``length_m``,
``bounces``, ``goal_uncertainty_m``, ``max_uncertainty_m``, ``plan_time_s``, ``waypoints``
[{``x``, ``y``, ``bounce``, ``uncertainty_m``, ...}], plus diagnostics). ``--out`` writes the same
object to a file; ``--rrd`` writes a rerun recording via ``graphbounce.viz.rerun_log.log_plan``.
Exit status 0 when a path was found, 3 when none was (the reason is printed, and is ``reason`` in
the JSON), 1 on a usage/map error (e.g. a start or goal outside the map).
"""

from __future__ import annotations

import argparse
import math
from contextlib import nullcontext
from dataclasses import replace

import numpy as np

from graphbounce.commands.common import check_output_file, require_on_map
from graphbounce.commands.io_args import recorder_from_args
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import EXIT_NOT_MET, ConfigError
from graphbounce.io.atomic import dumps, write_json
from graphbounce.commands.io_args import resolve_profile
from planner import BouncePlanner
from planner.cache import Progress


def run(args: argparse.Namespace) -> int:
    """Run the ``plan`` subcommand with parsed ``args``; 0 when a path was found, :data:`~graphbounce.errors.EXIT_NOT_MET` when not."""
    profile = resolve_profile(args, topics=False)  # --params/--set; fills --robot-radius left unset
    if not (math.isfinite(args.threshold) and args.threshold > 0):
        raise ConfigError(f"--threshold must be a positive number of metres, got {args.threshold}")
    if not (math.isfinite(args.start_sigma) and args.start_sigma >= 0):
        raise ConfigError(f"--start-sigma must be >= 0 m, got {args.start_sigma}")
    if not (math.isfinite(args.robot_radius) and args.robot_radius >= 0):
        raise ConfigError(f"--robot-radius must be >= 0 m, got {args.robot_radius}")
    check_output_file(args.out, "--out")
    check_output_file(args.rrd, "--rrd", suffix=".rrd")
    pcfg = profile.planner if not args.search else replace(profile.planner, search=args.search)
    progress = Progress("graphbounce plan") if pcfg.progress else None  # lines on stderr once the command runs past 2 s
    with progress.step(f"building the ESDF of {args.map} (robot radius {args.robot_radius} m)") if progress else nullcontext():
        esdf = build_esdf(load_map(args.map), robot_radius=args.robot_radius)
    require_on_map(esdf, args.start, "--start")
    require_on_map(esdf, args.goal, "--goal")
    rec = recorder_from_args(args, "plan", recording_id="plan")
    with progress.step("loading the roadmap (cached per map and robot radius) or building it") if progress else nullcontext():
        planner = BouncePlanner(esdf, pcfg)
    res = planner.plan(np.array(args.start, float), np.array(args.goal, float), float(args.threshold), start_sigma=float(args.start_sigma),
                       progress=progress)
    out = res.to_dict()
    out["map"] = str(args.map)
    out["start"] = [float(v) for v in args.start]
    out["goal"] = [float(v) for v in args.goal]
    out["start_sigma_m"] = float(args.start_sigma)
    out["roadmap"] = {**planner.roadmap.counts(), "build_time_s": planner.roadmap.build_time_s}
    if args.out:
        write_json(args.out, out)
    if rec is not None:
        from graphbounce.viz.rerun_log import log_plan

        log_plan(rec, esdf, res, roadmap=planner.roadmap, start=args.start, goal=args.goal, label=f"threshold {args.threshold:g} m")
        rec.close()
        if args.rrd:
            out["rrd"] = str(args.rrd)
    code = 0 if res.found else EXIT_NOT_MET
    if args.json:
        print(dumps(out))
        return code
    if res.found:
        print(f"found        {res.length:.2f} m, {res.bounces} bounce(s), {len(res.waypoints)} waypoints")
        print(f"uncertainty  goal {res.goal_uncertainty:.3f} m, max {res.max_uncertainty:.3f} m (threshold {args.threshold} m)")
        for k, w in enumerate(res.waypoints):
            tag = "BOUNCE" if w.bounce else ("start" if k == 0 else "goal" if k == len(res.waypoints) - 1 else "")
            print(f"  {k:3d}  ({w.x:8.3f}, {w.y:8.3f})  sigma {w.uncertainty_before:.3f} -> {w.uncertainty:.3f} m  {tag}")
    else:
        print(f"no path      {res.reason}: {res.message}")
    rm = planner.roadmap.counts()
    print(f"roadmap      {rm['total']} samples ({rm['bounce']} bounce, {rm['free']} free), built in {planner.roadmap.build_time_s:.3f} s")
    print(f"plan time    {res.plan_time_s:.3f} s ({res.search}, {res.expansions} expansions)")
    if args.out:
        print(f"wrote        {args.out}")
    if args.rrd:
        print(f"recording    {args.rrd}")
    return code
