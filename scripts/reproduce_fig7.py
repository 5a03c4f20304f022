"""Reproduce Fig. 7 of the paper: bounce plans on a random cluttered map for falling thresholds.

Sec. V-D: a random cluttered 22 x 22 m map at 0.04 m, speed 0.3 m/s, kd-tree range 15 m,
start (-5, 1), goal (4, -3). The threshold is swept from just above the bounce-free path's goal
uncertainty down to infeasible; per threshold the script prints bounces, goal and maximum
uncertainty, length and plan time for the Pareto search and for the paper's Alg. 1, and draws
three panels (no bounce / a few / many) as a PNG. It then runs the same sweep on shared real maps.

Noise: the shared default odometry noise (0.035 m/sqrt(m)) gives only ~0.13 m after the 12 m
path, far below the paper's 0.26 m; this script uses 0.07 m/sqrt(m) (``--xy-noise``) with a
0.05 m start sigma, so that the bounce-free goal uncertainty is ~0.25 m as in Fig. 7(a).

    .venv/bin/python scripts/reproduce_fig7.py [--seed 0] [--out docs/fig7.png] [--maps warehouse willow]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graphbounce.core.esdf import ESDF, build_esdf
from graphbounce.core.maps import load_map
from graphbounce.io.atomic import write_text
from graphbounce.reproduce.fig7 import build_planner, build_world
from graphbounce.viz.figures import fig7_plans
from planner import BouncePlanner, PlannerConfig, PlanResult
from planner.roadmap import free_pair

REPO = Path(__file__).resolve().parents[1]
START, GOAL = (-5.0, 1.0), (4.0, -3.0)
PAPER_THRESHOLDS = (0.26, 0.20, 0.19)
REAL_MAPS = {
    "tb3_sandbox": REPO / "maps/tb3_sandbox/tb3_sandbox.yaml",
    "depot": REPO / "maps/depot/depot.yaml",
    "warehouse": REPO / "maps/warehouse/warehouse.yaml",
    "willow": REPO / "maps/willow/willow-2010-02-18-0.10.yaml",
    "stata_basement": REPO / "maps/stata_basement/stata_basement.yaml",
}


def sweep(bp: BouncePlanner, start: Sequence[float], goal: Sequence[float], start_sigma: float = 0.05, step: float = 0.01,
          extra: Sequence[float] = (), with_alg1: bool = True, max_rows: int = 40) -> tuple[PlanResult, list[dict[str, Any]]]:
    """Sweep the threshold from above the bounce-free goal uncertainty down to infeasible.

    Returns:
        (the bounce-free shortest path, one row per threshold with the Pareto result ``pareto``
        and, if requested, Alg. 1's ``alg1``).
    """
    free = bp.shortest_path(start, goal)
    if not free.found:
        return free, []
    top = math.ceil((free.max_uncertainty + 0.002) / step) * step
    thresholds = sorted(set([round(top - k * step, 4) for k in range(max_rows)] + [float(t) for t in extra]), reverse=True)
    rows = []
    for thr in thresholds:
        if thr <= 0:
            break
        r = bp.plan(start, goal, thr, start_sigma=start_sigma, search="pareto")
        row = {"threshold": thr, "pareto": r}
        if with_alg1:
            cfg = bp.config
            bp.config = PlannerConfig(**{**cfg.__dict__, "diagnose_failures": False})
            try:
                row["alg1"] = bp.plan(start, goal, thr, start_sigma=start_sigma, search="alg1")
            finally:
                bp.config = cfg
        rows.append(row)
        if not r.found and thr < min(extra, default=math.inf):
            break
    return free, rows


def format_rows(free: PlanResult, rows: list[dict[str, Any]]) -> str:
    """The sweep as a markdown table."""
    out = [f"bounce-free shortest path: {free.length:.2f} m, goal uncertainty {free.goal_uncertainty:.3f} m, "
           f"max {free.max_uncertainty:.3f} m, {free.bounces} bounce(s) on the way", "",
           "| threshold (m) | found | bounces | goal unc. (m) | max unc. (m) | length (m) | plan time (s) | Alg. 1: found / bounces / length (m) |",
           "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        r = row["pareto"]
        a = row.get("alg1")
        at = "-" if a is None else (f"yes / {a.bounces} / {a.length:.2f}" if a.found else f"no ({a.reason})")
        if r.found:
            mark = "yes" if r.search == "pareto" else "yes (min-max path*)"
            out.append(f"| {row['threshold']:.3f} | {mark} | {r.bounces} | {r.goal_uncertainty:.3f} | {r.max_uncertainty:.3f} | {r.length:.2f} | {r.plan_time_s:.3f} | {at} |")
        else:
            mf = f", smallest feasible {r.min_feasible_threshold:.4f} m" if r.min_feasible_threshold else ""
            out.append(f"| {row['threshold']:.3f} | no: {r.reason}{mf} | - | - | - | - | {r.plan_time_s:.3f} | {at} |")
    if any(r["pareto"].found and r["pareto"].search != "pareto" for r in rows):
        out.append("")
        out.append("\\* the length search hit its label bound; the path of the min-max-uncertainty search is returned (feasible, not shortest).")
    return "\n".join(out)


def pick_panels(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Three rows as in Fig. 7: no bounce (loosest), a few bounces, many (tightest found)."""
    found = [r for r in rows if r["pareto"].found]
    if not found:
        return []
    a = next((r for r in found if r["pareto"].bounces == 0), found[0])
    # (c) "many": the tightest threshold whose path is a Pareto result with a detour under 60 %
    # (right at the feasibility limit the label bound can return much longer paths; the table lists all)
    base = a["pareto"].length
    ok = [r for r in found if r["pareto"].search == "pareto" and r["pareto"].length <= 1.6 * base]
    c = (ok or found)[-1]
    # (b) "a few": the tightest threshold with 2-4 bounces, looser than (c)
    few = [r for r in found if 2 <= r["pareto"].bounces <= 4 and r["threshold"] > c["threshold"]]
    mids = [r for r in found if 0 < r["pareto"].bounces < c["pareto"].bounces]
    b = few[-1] if few else (min(mids, key=lambda r: r["pareto"].bounces) if mids else found[len(found) // 2])
    return [a, b, c]


def draw(esdf: ESDF, panels: list[dict[str, Any]], path: Path, start: Sequence[float], goal: Sequence[float], title: str) -> Path:
    """Draw the panels (map, roadmap samples, path, bounces, uncertainty ellipses) to ``path`` (PNG, atomically)."""
    return Path(fig7_plans(esdf, [r["pareto"] for r in panels], path, start=start, goal=goal, title=title))


def run_real_map(name: str, xy_noise: float, start_sigma: float, seed: int, out_dir: Path | None) -> str:
    """Sweep on a shared map with a seeded start/goal 15-25 m apart; returns the markdown section."""
    esdf = build_esdf(load_map(REAL_MAPS[name]), robot_radius=0.2)
    bp = build_planner(esdf, xy_noise)
    s, g = free_pair(esdf, np.random.default_rng(seed), min_clearance=0.4, min_separation=15.0, max_separation=25.0)
    free, rows = sweep(bp, s, g, start_sigma, step=0.04, with_alg1=True, max_rows=20)
    c = bp.roadmap.counts()
    text = (f"### {name}: start ({s[0]:.2f}, {s[1]:.2f}), goal ({g[0]:.2f}, {g[1]:.2f}); roadmap {c['total']} samples "
            f"({c['bounce']} bounce, {c['free']} free), built in {bp.roadmap.build_time_s:.2f} s; "
            f"times are wall clock at load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n\n" + format_rows(free, rows))
    panels = pick_panels(rows)
    if out_dir is not None and panels:
        draw(esdf, panels, out_dir / f"fig7_{name}.png", s, g, f"{name}: bounce plans for falling thresholds")
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Run the Fig. 7 sweep, draw the PNG, then the real-map sweeps; print markdown."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random cluttered map and of the real maps' start/goal draws")
    ap.add_argument("--xy-noise", type=float, default=0.07, help="odometry position noise, m/sqrt(m)")
    ap.add_argument("--start-sigma", type=float, default=0.05, help="isotropic 1-sigma of the start position, m")
    ap.add_argument("--out", default=str(REPO / "docs/fig7.png"), help="PNG of the 22 x 22 m sweep (real maps: fig7_<map>.png beside it)")
    ap.add_argument("--maps", nargs="*", default=["warehouse", "willow"], choices=sorted(REAL_MAPS), help="shared real maps swept after the 22 x 22 m map")
    ap.add_argument("--md", default=str(REPO / "docs/fig7.md"), help="write the 22 x 22 m table here (real maps: fig7_<map>.md beside it)")
    args = ap.parse_args(argv)
    occ, esdf = build_world(args.seed)
    bp = build_planner(esdf, args.xy_noise)
    free, rows = sweep(bp, START, GOAL, args.start_sigma, extra=PAPER_THRESHOLDS)
    c = bp.roadmap.counts()
    head = (f"## Fig. 7 reproduction: random cluttered 22 x 22 m map at 0.04 m (seed {args.seed}), start {START}, goal {GOAL}\n\n"
            f"speed 0.3 m/s, range 15 m, odometry noise {args.xy_noise} m/sqrt(m), start sigma {args.start_sigma} m, "
            f"contact sigma {bp.config.contact_sigma} m; roadmap {c['total']} samples ({c['bounce']} bounce, {c['free']} free), "
            f"built in {bp.roadmap.build_time_s:.3f} s; times are wall clock at load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    text = head + "\n" + format_rows(free, rows)
    print(text, flush=True)
    panels = pick_panels(rows)
    if panels:
        png = draw(esdf, panels, Path(args.out), START, GOAL, "Fig. 7 reproduction: random cluttered 22 x 22 m map")
        print(f"\nwrote {png}", flush=True)
    found = [r["pareto"] for r in rows if r["pareto"].found]
    b = [r.bounces for r in found]
    ok_below = all(r.goal_uncertainty < r.threshold for r in found)
    mono = sum(1 for u, v in zip(b[:-1], b[1:]) if v < u)
    text += f"\n\ngoal uncertainty below threshold in every row: {ok_below}; bounce count decreases as the threshold tightens in {mono} of {max(len(b) - 1, 0)} steps\n"
    if args.md:
        write_text(args.md, text + "\n")
    for name in args.maps:
        sec = run_real_map(name, args.xy_noise, args.start_sigma, args.seed, Path(args.out).parent)
        print("\n" + sec, flush=True)
        if args.md:
            write_text(Path(args.md).with_name(f"fig7_{name}.md"), sec + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
