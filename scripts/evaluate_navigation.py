"""Monte Carlo evaluation of closed-loop navigation, judged by ground truth.

For every map and seed: a random start/goal pair 15-40 m apart (the same for all methods), then
``bounce`` (bounce planner + online smoother), ``shortest-passive`` (shortest path + the same
smoother) and ``shortest-odom`` (shortest path on dead reckoning). ``--far`` adds the fixed
far-apart queries of :data:`FAR_QUERIES` (about 30 m, on depot and warehouse; the seed varies the
start yaw and the simulator noise). Success means the **true** final position is within
``--goal-tolerance`` of the goal; "believed wrong" (the loop declared arrival, the truth is outside
the tolerance) is reported separately. Trials run through :func:`graphbounce.runner.run_batch`
(a local dask cluster, or ``--scheduler``).

Writes ``<out>/<name>.json`` (every trial) and ``<out>/<name>.md`` (the table).

    PYTHONPATH=. .venv/bin/python scripts/evaluate_navigation.py --seeds 50 --maps paper_room depot willow warehouse
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Sequence

REPO = Path(__file__).resolve().parents[1]
MAPS = {
    "paper_room": REPO / "graphbounce" / "data" / "maps" / "paper_room.yaml",
    "depot": REPO / "maps" / "depot" / "depot.yaml",
    "willow": REPO / "maps" / "willow" / "willow-2010-02-18-0.10.yaml",
    "warehouse": REPO / "maps" / "warehouse" / "warehouse.yaml",
    "tb3_sandbox": REPO / "maps" / "tb3_sandbox" / "tb3_sandbox.yaml",
}
# far-apart free points (map frame, m): depot's pair from the planner's building-scale queries,
# warehouse's the ends of a geodesic diameter of its free space (scripts/bench_planner.py)
FAR_QUERIES = {
    "depot": ((0.98, 1.52), (29.28, 14.42)),
    "warehouse": ((-12.925, 6.035), (-14.275, -24.235)),
}


def build_jobs(maps: Sequence[str], seeds: int, threshold: float, methods: Sequence[str], params: str | None = None,
               overrides: Sequence[str] = (), goal_tolerance: float = 0.3, far: Sequence[str] = (), robot: str | None = None,
               first_seed: int = 0) -> list[Any]:
    """The jobs of :func:`graphbounce.reproduce.navigation.nav_jobs` for the maps named in :data:`MAPS`, with ``far``
    naming the maps whose fixed query of :data:`FAR_QUERIES` is added."""
    from graphbounce.reproduce.navjobs import nav_jobs

    return nav_jobs({m: MAPS[m] for m in maps}, seeds, threshold, methods, params, overrides, goal_tolerance,
                    {f"{m}-far": (MAPS[m], *FAR_QUERIES[m]) for m in far}, robot, first_seed)


def markdown_table(summary: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table (success and believed-wrong judged by the true final position)."""
    nees = any("nees_final_median" in r for r in summary)
    rep = any("nees_replan_median" in r for r in summary)
    head = "| map | method | trials | true success | believed arrived, wrong | gave up (timeout / no plan / replans / uncertain at goal) | final error median (m) | p90 (m) | contacts | path (m) | robot time (s) | compute (s) |"
    lines = [head + (" final NEES median / p90 |" if nees else "") + (" NEES at replans median / p90 / > 9.21 |" if rep else ""),
             "|---" * (12 + nees + rep) + "|"]
    for r in summary:
        o = r["outcomes"]
        line = (f"| {r['map']} | {r['method']} | {r['trials']} | {100 * r['success_rate']:.0f} % | {100 * r['believed_wrong_rate']:.0f} % | "
                f"{o['timeout']} / {o['no_plan']} / {o['too_many_replans']} / {o.get('uncertain_at_goal', 0)} | {r['final_error_median_m']:.3f} | "
                f"{r['final_error_p90_m']:.3f} | {r['contacts_mean']:.1f} | {r['path_length_median_m']:.1f} | {r['duration_median_s']:.0f} | {r['wall_median_s']:.1f} |")
        if nees:
            line += f" {r.get('nees_final_median', float('nan')):.1f} / {r.get('nees_final_p90', float('nan')):.1f} |"
        if rep:
            line += (f" {r.get('nees_replan_median', float('nan')):.1f} / {r.get('nees_replan_p90', float('nan')):.1f} / "
                     f"{100 * r.get('nees_replan_frac_above_99', float('nan')):.0f} % |")
        lines.append(line)
    return "\n".join(lines) + "\n"


def _totals_text(tot: dict[str, dict[str, Any]]) -> str:
    """One line per method: true success and believed-but-wrong counts over all maps."""
    return "\n".join(f"- {m}: true success {t['success']}/{t['trials']} ({100 * t['success_rate']:.1f} %), "
                     f"believed arrived but wrong {t['believed_wrong']}/{t['trials']} ({100 * t['believed_wrong_rate']:.1f} %)"
                     for m, t in tot.items()) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the Monte Carlo and write the outputs."""
    from graphbounce.io.atomic import write_json, write_text
    from graphbounce.reproduce.navigation import METHODS, nav_trial_job, summarize, totals
    from graphbounce.runner import run_batch

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=50, help="seeds per map (default 50)")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (default 0): seeds first..first+seeds-1")
    ap.add_argument("--maps", nargs="*", default=["paper_room", "depot", "willow"], choices=list(MAPS), help="maps with random 15-40 m queries")
    ap.add_argument("--far", nargs="*", default=[], choices=list(FAR_QUERIES), help="maps with their fixed far-apart query")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--threshold", type=float, default=0.2, help="planner uncertainty threshold (m, default 0.2)")
    ap.add_argument("--goal-tolerance", type=float, default=0.3, help="success radius of the true final position (m, default 0.3)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--out", default=str(REPO / "docs"))
    ap.add_argument("--name", default="navigation_mc", help="output file stem (default navigation_mc)")
    ap.add_argument("--params", default=None, metavar="FILE|NAME", help="robot profile (default: built-in defaults)")
    ap.add_argument("--robot", default=None, metavar="NAME|FILE",
                    help="zoo robot the simulator simulates (a graphbounce.sim.robots name, a robot YAML or random-K, the fixed draw random_robot(K); "
                         "without --params the loop takes its radius and drive; default: the --params name when it is a zoo robot, else the default simulator)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="profile override (repeatable)")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="run nothing: merge the trials of these earlier outputs into <out>/<name>.{json,md}")
    args = ap.parse_args(argv)
    from graphbounce.sim.robots import PROFILES

    if args.merge:
        rows = [r for f in args.merge for r in json.loads(Path(f).read_text())["trials"]]
        out = Path(args.out)
        summary, tot = summarize(rows), totals(rows)
        write_json(out / f"{args.name}.json", {"merged_from": [Path(f).name for f in args.merge], "summary": summary, "totals": tot, "trials": rows})
        table = markdown_table(summary) + "\n" + _totals_text(tot)
        write_text(out / f"{args.name}.md", table)
        print(table)
        return 0

    robot = args.robot if args.robot is not None else (args.params if args.params in PROFILES else None)
    jobs = build_jobs(args.maps, args.seeds, args.threshold, args.methods, args.params, args.set, args.goal_tolerance, args.far, robot, args.first_seed)
    rows = run_batch(jobs, nav_trial_job, scheduler=args.scheduler, workers=args.workers, desc="navigation trials")
    failed = [r for r in rows if not r.get("ok", True)]
    summary = summarize(rows)
    tot = totals(rows)
    out = Path(args.out)
    write_json(out / f"{args.name}.json", {"threshold_m": args.threshold, "goal_tolerance_m": args.goal_tolerance, "seeds": args.seeds, "first_seed": args.first_seed,
                                          "params": args.params, "robot": robot, "set": args.set, "summary": summary, "totals": tot, "trials": rows})
    table = markdown_table(summary) + "\n" + _totals_text(tot)
    if failed:
        table += f"\n{len(failed)} trial(s) raised errors: " + "; ".join(f"{r.get('job')}: {r.get('error')}" for r in failed[:5]) + "\n"
    write_text(out / f"{args.name}.md", table)
    print(table)
    print(json.dumps({"failed_jobs": len(failed)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
