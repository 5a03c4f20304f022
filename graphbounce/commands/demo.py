"""``graphbounce demo``: the main job on the bundled map, in one command.

1. simulate the ``paper-localization`` scenario on the bundled room map and write it as a ROS 2 bag;
2. localize it with odom, ekf, pf, batch and isam2, print a Table I-style comparison;
3. plan bounce paths for three thresholds (none, a few, many bounces);
4. run the closed navigation loop once with the bounce planner;
5. write everything into the output folder: the run, TUM trajectories, one ``demo.rrd`` holding the
   localization, plan and navigation recordings (each its own recording with its own blueprint), PNG
   figures and ``summary.json``; print where each is and how to view the recordings.

With ``--params FILE|NAME`` (and ``--set``) the demo runs the robot that profile describes: the
simulated robot (radius, drive, rates, heading source, noise, slip, impacts) is the profile's
``robot`` section, and localization, planning and navigation use the profile's configs. Without
them it is the default profile, which is what the README's figures show.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from graphbounce.io.atomic import dumps, write_json, write_text

METHODS = ("odom", "ekf", "pf", "batch", "isam2")
NAV_START = (15.5, 2.0, 3.0)  # map frame (m, m, rad): bottom-right of the room
NAV_GOAL = (2.0, 10.5)  # top-left
STAGES = 6
RECORDING = "demo.rrd"  # the localization, plan and navigation recordings, side by side in one file


class _Stages:
    """Staged progress messages on stderr (``[i/N] what ... done in s``)."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.i = 0
        self.t0 = time.perf_counter()
        self.t = self.t0

    def start(self, what: str) -> None:
        self.i += 1
        self.t = time.perf_counter()
        if not self.quiet:
            print(f"[{self.i}/{STAGES}] {what} ...", file=sys.stderr, flush=True)

    def done(self, note: str = "") -> None:
        if not self.quiet:
            dt = time.perf_counter() - self.t
            print(f"      done in {dt:.1f} s{(': ' + note) if note else ''}", file=sys.stderr, flush=True)


def table_markdown(rows: list[dict[str, Any]]) -> str:
    """Table I-style Markdown (m) with the ratio to dead reckoning and runtime."""
    odom = next((r for r in rows if r["method"] == "odom"), None)
    lines = ["| method | RMSE | Mean | STD | Min | Max | RMSE / odom | runtime (s) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a = r["ape"]
        ratio = a["rmse"] / odom["ape"]["rmse"] if odom else float("nan")
        lines.append(f"| {r['method']} | {a['rmse']:.3f} | {a['mean']:.3f} | {a['std']:.3f} | {a['min']:.3f} | {a['max']:.3f} | {ratio:.2f} | {r['runtime_s']:.2f} |")
    return "\n".join(lines) + "\n"


def _plan_sweep(planner: Any, start: np.ndarray, goal: np.ndarray, start_sigma: float) -> list[Any]:
    """Plans for a loose, a medium and a tight threshold (no bounce, a few, many)."""
    free = planner.plan(start, goal, 10.0, start_sigma=start_sigma)
    if not free.found:
        return [free]
    u0 = free.goal_uncertainty
    plans = [planner.plan(start, goal, u0 * 1.05, start_sigma=start_sigma)]
    lo = planner.plan(start, goal, 1e-3, start_sigma=start_sigma).min_feasible_threshold
    if lo is not None and np.isfinite(lo) and lo < u0:
        for frac in (0.5, 0.1):
            th = lo + frac * (u0 - lo)
            p = planner.plan(start, goal, th, start_sigma=start_sigma)
            if p.found:
                plans.append(p)
    return plans


def run(args: argparse.Namespace) -> int:
    """Run the demo into ``args.out``; print the summary table and where everything is."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import ape_summary, evaluate_estimate
    from graphbounce.io.bags import write_run
    from graphbounce.io.tum import write_tum
    from graphbounce.methods import LocalizeOptions, localize
    from graphbounce.sim import default_map_path, run_scenario

    from graphbounce.commands.common import check_output_dir, require_free
    from graphbounce.commands.simulate import robot_from_profile
    from graphbounce.commands.io_args import profile_from_args
    from graphbounce.sim.robots import load_robot

    quiet = bool(args.json)
    profile = profile_from_args(args)
    custom = bool(args.params or args.set)
    robot = robot_from_profile(profile, f"--params {args.params or 'default'}")[0] if custom else load_robot("default")
    radius = float(profile.robot.radius)
    out = check_output_dir(args.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    st = _Stages(quiet)
    files: dict[str, str] = {}

    st.start(f"simulating the paper-localization scenario on the bundled room map (robot {robot.name}, radius {radius:g} m)")
    map_path = default_map_path()
    esdf = build_esdf(load_map(map_path), robot_radius=radius)
    require_free(esdf, NAV_START[:2], f"the demo's navigation start (robot radius {radius:g} m from --params)")
    require_free(esdf, NAV_GOAL, f"the demo's navigation goal (robot radius {radius:g} m from --params)")
    run_ = run_scenario("paper-localization", seed=args.seed, map_path=map_path, robot=robot, robot_radius=radius)
    bag = write_run(run_, out / "run", storage="mcap")
    files["run"] = str(bag)
    gt = run_.ground_truth
    assert gt is not None
    st.done(f"{run_.duration:.0f} s of data, {len(run_.meta.get('contacts', []))} true contacts")

    st.start("localizing with " + ", ".join(METHODS))
    estimates = []
    rows = []
    for m in METHODS:
        est = localize(run_, esdf, m, LocalizeOptions(seed=args.seed, **profile.localize_configs()))
        res = evaluate_estimate(est, gt)
        path = write_tum(out / "trajectories" / f"{m}.tum", est.t, est.pose)
        files[f"tum_{m}"] = str(path)
        estimates.append(est)
        rows.append({"method": m, "ape": ape_summary(res), "heading_rmse_rad": res.heading.get("rmse"), "nees": res.nees,
                     "runtime_s": est.runtime_s, "keyframes": est.keyframes, "contacts_detected": est.contacts_detected,
                     "contacts_used": est.contacts_used})
    write_tum(out / "trajectories" / "ground_truth.tum", gt.t, gt.pose)
    files["tum_ground_truth"] = str(out / "trajectories" / "ground_truth.tum")
    table = table_markdown(rows)
    st.done()

    st.start("planning bounce paths for three thresholds")
    from planner.api import BouncePlanner

    planner = BouncePlanner(esdf, profile.planner)
    sweep = _plan_sweep(planner, np.array(NAV_START[:2]), np.array(NAV_GOAL), 0.05)
    write_json(out / "plans.json", [p.to_dict() for p in sweep])
    files["plans"] = str(out / "plans.json")
    st.done(", ".join(f"threshold {p.threshold:.3f} m: {p.bounces} bounces" for p in sweep if p.found))

    st.start("closed-loop navigation with the bounce planner (blind, bumping on purpose)")
    from graphbounce.nav.sim_robot import navigate_sim

    from dataclasses import replace

    nav_threshold = 0.2 if not custom else float(profile.nav.threshold)
    trial = navigate_sim(esdf, NAV_START, NAV_GOAL, replace(profile.nav, threshold=nav_threshold), seed=args.seed, planner=planner,
                         drive=profile.robot.drive, sim_config=robot.sim_config(), smoother_config=profile.smoother,
                         detection=profile.detection)
    nav = trial.to_dict()
    st.done(f"reached={nav['reached']}, true final error {nav['final_error_m']:.3f} m, {nav['contacts']} contacts, {nav['replans']} replans")

    st.start("writing the rerun recording (localization, plan and navigation in one file)")
    from graphbounce.viz import rerun_log

    found = [(t, p) for t, p in trial.outcome.log.plans if p.found]
    with tempfile.TemporaryDirectory(dir=out, prefix=".recordings-") as tmp:
        parts = [rerun_log.log_localization(Path(tmp) / "localization.rrd", run_, esdf, estimates)["path"]]
        if sweep and sweep[-1].found:
            parts.append(rerun_log.log_plan(Path(tmp) / "plan.rrd", esdf, sweep[-1], start=list(NAV_START[:2]), goal=list(NAV_GOAL))["path"])
        parts.append(rerun_log.log_navigation(Path(tmp) / "navigation.rrd", esdf, run=trial.run, estimate=trial.estimate(),
                                              plans=[p for _, p in found], plan_times=[t for t, _ in found],
                                              contacts=trial.outcome.log.detected_contacts(), start=list(NAV_START[:2]), goal=list(NAV_GOAL))["path"])
        files["rrd"] = str(rerun_log.merge_recordings(parts, out / RECORDING))
    st.done(f"{len(parts)} recordings in {RECORDING}")

    st.start("drawing figures")
    from graphbounce.viz import figures

    from graphbounce.detection import detect_contacts

    files["fig_trajectories"] = str(figures.fig6_trajectories(esdf, run_, estimates, detect_contacts(run_.imu), out / "trajectories.png",
                                                               title=f"paper-localization, seed {args.seed}"))
    files["fig_error"] = str(figures.error_over_time(estimates, gt, out / "error_over_time.png"))
    if sweep:
        files["fig_plans"] = str(figures.fig7_plans(esdf, sweep, out / "plans.png", start=NAV_START[:2], goal=NAV_GOAL))
    files["fig_navigation"] = str(figures.navigation_trial(esdf, out / "navigation.png", plans=[p for _, p in found], ground_truth=trial.run,
                                                           estimate=trial.estimate(), contacts=trial.outcome.log.detected_contacts(),
                                                           start=NAV_START[:2], goal=NAV_GOAL,
                                                           title=f"bounce navigation, threshold {nav_threshold} m"))
    st.done()

    summary = {
        "map": str(map_path),
        "scenario": "paper-localization",
        "profile": profile.robot.name,
        "robot": robot.to_meta(),
        "seed": args.seed,
        "localization": rows,
        "plans": [{k: v for k, v in p.to_dict().items() if k != "waypoints"} for p in sweep],
        "navigation": nav | {"start": list(NAV_START), "goal": list(NAV_GOAL), "threshold_m": nav_threshold},
        "files": files,
        "total_time_s": time.perf_counter() - st.t0,
    }
    write_json(out / "summary.json", summary)
    write_text(out / "table.md", table)
    files["summary"] = str(out / "summary.json")
    if args.json:
        print(dumps(summary))
        return 0
    print()
    print(f"Localization on paper-localization (seed {args.seed}), absolute position error in metres:")
    print(table)
    for p in sweep:
        if p.found:
            print(f"plan  threshold {p.threshold:.3f} m: {p.bounces} bounces, {p.length:.1f} m, goal uncertainty {p.goal_uncertainty:.3f} m")
    print(f"navigate  reached={nav['reached']} true final error {nav['final_error_m']:.3f} m, contacts {nav['contacts']}, replans {nav['replans']}, "
          f"{nav['path_length_m']:.1f} m in {nav['duration_s']:.0f} s")
    print()
    print(f"Everything is in {out}/:")
    for k, v in files.items():
        print(f"  {k:<18} {v}")
    print()
    print(f"View the recordings:  graphbounce view {out / RECORDING}   (localization, plan and navigation: pick one in the viewer's recording list)")
    print(f"Total {summary['total_time_s']:.1f} s")
    return 0
