"""``graphbounce localize RUN --map MAP --start unknown [--start-region X0 Y0 X1 Y1]``: global localization.

Runs :func:`graphbounce.globalloc.localize_global` on the run (contacts from ``--contacts``, the
profile's odometry noise and detector), prints a summary or one JSON object (``converged``,
``converged_at_s`` (the run's own stamp) and ``converged_after_s`` (since its first odometry),
``contacts_to_converge``, ``kidnaps``, ``modes`` as ``{x, y, yaw, probability, cov}``, and
``ape`` of the converged part when the run has ground truth), and with ``--out`` writes the top
mode's trajectory from convergence on as TUM (nothing before convergence; when the filter never
converged the file is not written and ``out`` is null): with ``--handoff smoother`` (default) the
collision-factor smoother's, started at each surviving mode, the best kept (``handoff`` in the JSON).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

from graphbounce.checks import run_problems
from graphbounce.commands.common import warn, warn_run_problems
from graphbounce.commands.io_args import read_run_from_args, take_recorded_radius
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import ConfigError
from graphbounce.globalloc import GlobalConfig, localize_global
from graphbounce.io.atomic import dumps
from graphbounce.io.tum import write_tum
from graphbounce.params import Profile


def _region(args: argparse.Namespace) -> tuple[float, float, float, float] | None:
    r = args.start_region
    if r is None:
        return None
    x0, y0, x1, y1 = (float(v) for v in r)
    if not all(np.isfinite([x0, y0, x1, y1])) or x1 <= x0 or y1 <= y0:
        raise ConfigError(f"--start-region: expected X0 Y0 X1 Y1 with X0 < X1 and Y0 < Y1 (m), got {[x0, y0, x1, y1]}")
    return (x0, y0, x1, y1)


def run_global(args: argparse.Namespace, profile: Profile) -> int:
    """Global localization of ``args.run`` (see the module docstring)."""
    if args.initial_pose is not None:
        raise ConfigError("--initial-pose contradicts --start unknown (drop one)")
    region = _region(args)
    t_all = time.perf_counter()
    run_ = read_run_from_args(args)
    take_recorded_radius(args, run_, "localize")
    esdf = build_esdf(load_map(args.map), robot_radius=args.robot_radius)
    warn_run_problems("localize", [p for p in run_problems(args.map, esdf, run_, None, args.initialpose_topic) if "start pose" not in p])
    if args.rrd or args.connect:
        warn("localize", "--rrd/--connect: no recording for --start unknown yet; ignored")
    cfg = GlobalConfig(noise=profile.odometry_noise)
    if args.particles is not None:
        cfg = replace(cfg, n_particles=int(args.particles))
    res = localize_global(run_, esdf, cfg, np.random.default_rng(args.seed), region=region,
                          contact_source=args.contacts, detection=profile.detection, handoff=args.handoff,
                          smoother=profile.smoother)
    out = None
    if args.out and len(res.t):
        out = str(write_tum(args.out, res.t, res.pose))
    result: dict[str, Any] = {"method": "global-pf", "start": "unknown",
                              "start_region": list(region) if region is not None else None, **res.as_dict()}
    result["converged_after_s"] = None if res.converged_at_s is None else float(res.converged_at_s - run_.t0)
    result["kidnaps_after_s"] = [float(k - run_.t0) for k in res.kidnaps]
    result["poses"] = int(len(res.t))
    result["out"] = out
    result["profile"] = profile.robot.name
    result["robot_radius"] = float(args.robot_radius)
    if run_.ground_truth is not None and len(run_.ground_truth) > 0 and len(res.t):
        gt = run_.ground_truth
        i = np.clip(np.searchsorted(gt.t, res.t), 1, len(gt.t) - 1)
        i = np.where(np.abs(gt.t[i - 1] - res.t) <= np.abs(gt.t[i] - res.t), i - 1, i)
        ok = np.abs(gt.t[i] - res.t) <= args.max_dt
        if np.any(ok):
            e = np.hypot(*(res.pose[ok, :2] - gt.pose[i[ok], :2]).T)
            result["ape"] = {"rmse": float(np.sqrt(np.mean(e * e))), "mean": float(e.mean()), "median": float(np.median(e)),
                             "max": float(e.max()), "at_convergence": float(e[0]), "matched": int(ok.sum())}
    result["total_s"] = time.perf_counter() - t_all
    if args.json:
        print(dumps(result))
        return 0
    print(f"method      global-pf ({res.n_particles} particles, start unknown"
          + (f" in [{region[0]:g}, {region[1]:g}, {region[2]:g}, {region[3]:g}])" if region else ")"))
    if res.converged_at_s is not None:
        print(f"converged   after {result['converged_after_s']:.1f} s and {res.contacts_to_converge} contacts"
              + ("" if res.converged else " (not converged at the end)"))
    else:
        print(f"converged   no ({len(res.outcomes)} contacts)")
    for k in result["kidnaps_after_s"]:
        print(f"kidnap      detected at +{k:.1f} s")
    for m in res.modes[:5]:
        print(f"mode        p {m.probability:.3f}  x {m.pose[0]:.3f} y {m.pose[1]:.3f} yaw {m.pose[2]:.3f}  sigma_xy {m.sigma_xy:.3f} m")
    if out:
        print(f"trajectory  {out} ({len(res.t)} poses from convergence on)")
    if "ape" in result:
        a = result["ape"]
        print(f"APE (m)     converged part: rmse {a['rmse']:.3f}  median {a['median']:.3f}  max {a['max']:.3f}  at convergence {a['at_convergence']:.3f}")
    print(f"runtime     {res.runtime_s:.3f} s (total {result['total_s']:.3f} s)")
    return 0


def start_pose_arg(values: list[str]) -> np.ndarray | None:
    """``navigate --start``: three numbers X Y YAW (m, m, rad), or the one word ``unknown`` (None).

    Raises:
        ConfigError: anything else.
    """
    if len(values) == 1 and values[0] == "unknown":
        return None
    try:
        nums = [float(v) for v in values]
    except ValueError:
        nums = []
    if len(nums) != 3 or not all(np.isfinite(nums)):
        raise ConfigError(f"--start: expected X Y YAW (m, m, rad) or 'unknown', got {' '.join(values)!r}")
    return np.asarray(nums, float)


def _random_free_pose(esdf: Any, rng: np.random.Generator, clearance: float = 0.3) -> np.ndarray:
    cells = np.argwhere(esdf.values >= clearance)
    if cells.shape[0] == 0:
        raise ConfigError(f"{esdf.map.source}: no free cell with {clearance} m clearance for a start")
    c = cells[rng.integers(0, cells.shape[0])]
    xy = esdf.map.grid_to_world(np.array([[c[1] + 0.5, c[0] + 0.5]]))[0]
    return np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])


def navigate_unknown(args: argparse.Namespace, profile: Profile, nav_cfg: Any, esdf: Any, planner: Any) -> int:
    """``navigate --start unknown``: localize by chosen bumps, then navigate (JSON with ``--json``).

    Exit status 0 when the true final position is within the goal tolerance, 3 when not (not
    localized, or not reached).
    """
    from graphbounce.commands.common import require_free, warn_yaw
    from graphbounce.errors import EXIT_NOT_MET
    from graphbounce.globalloc.active import navigate_unknown_sim

    if args.estimator == "odom":
        raise ConfigError("--estimator odom: dead reckoning needs a known start; use fixed-lag or isam2 with --start unknown")
    if args.planner != "bounce":
        raise ConfigError("--planner shortest: --start unknown localizes by planned bumps; use --planner bounce")
    if args.true_start is not None:
        start = np.asarray(args.true_start, float)
        require_free(esdf, start[:2], "--true-start")
        warn_yaw("navigate", "--true-start", float(start[2]))
    else:
        start = _random_free_pose(esdf, np.random.default_rng(args.seed))
    if args.rrd or args.connect:
        warn("navigate", "--rrd/--connect: no recording for --start unknown yet; ignored")
    if not args.json:
        print(f"navigating from an unknown start (true {np.round(start, 2).tolist()}) -> {tuple(args.goal)}: bumping to localize first ...",
              file=sys.stderr)
    trial = navigate_unknown_sim(esdf, start, np.asarray(args.goal, float), nav_cfg, seed=args.seed, planner=planner,
                                 global_config=GlobalConfig(noise=profile.odometry_noise), drive=profile.robot.drive,
                                 smoother_config=profile.smoother, detection=profile.detection, estimator=args.estimator)
    out = trial.to_dict()
    out["true_start"] = [float(v) for v in start]
    code = 0 if trial.reached else EXIT_NOT_MET
    if args.json:
        print(dumps(out))
        return code
    loc = trial.localization
    if loc.converged:
        print(f"localized      after {trial.contacts_to_converge} contacts ({loc.misses} missed bumps, {loc.duration_s:.1f} s), "
              f"true error {trial.error_at_convergence_m:.3f} m")
    else:
        print(f"localized      no ({loc.contacts} contacts, {loc.misses} missed bumps)")
    print(f"reached        {trial.reached} (true final error {trial.final_error_m:.3f} m)")
    if trial.navigation is not None:
        print(f"navigation     {trial.navigation.reason}, {trial.navigation.contacts} contacts, {trial.navigation.replans} replans")
    print(f"computed in    {trial.wall_time_s:.1f} s")
    return code
