"""Reproduce the paper's Table I (absolute position error) on the simulated ``paper-localization`` run.

For each seed the scenario is simulated and localized with dead reckoning, the Collision-EKF, the
Collision-PF (the paper's position-only variant and our default pose variant) and, when the
smoother is not switched off, batch and iSAM2 smoothing; every estimate is evaluated against ground truth
(APE, no alignment). The table gives, per method, the median over seeds of each statistic (RMSE,
Mean, STD, Min, Max, as Table I), the ratio of its median RMSE to dead reckoning's, the median of
the per-seed ratios, and the median runtime. The jobs go through ``graphbounce.runner.run_batch``
(a local dask cluster by default, ``--scheduler`` for an existing one).

    .venv/bin/python scripts/reproduce_table1.py --seeds 20 --out docs/table1.md --png docs/table1.png
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Sequence

from graphbounce.io.atomic import write_json, write_text
from graphbounce.reproduce.table1 import build_jobs, build_methods, build_table, contact_source, format_markdown, median_seed, plot
from graphbounce.runner import run_batch, scenario_job

def main(argv: Sequence[str] | None = None) -> int:
    """Run the seeds, print the table, write Markdown, JSON and the PNG."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20, help="number of seeds (simulated runs)")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed; seeds are first .. first + seeds - 1")
    ap.add_argument("--scenario", default="paper-localization", help="scenario simulated per seed")
    ap.add_argument("--particles", type=int, default=1000, help="particles of both Collision-PF variants")
    ap.add_argument("--no-smoother", action="store_true", help="filters only")
    ap.add_argument("--no-diagnose", action="store_true", help="skip the true-heading diagnostic rows")
    ap.add_argument("--workers", type=int, default=None, help="local dask workers (None: one per core; 0: in-process, serially)")
    ap.add_argument("--scheduler", default=None, help="existing dask scheduler address (None: a local cluster)")
    ap.add_argument("--out", default="docs/table1.md", help="Markdown table")
    ap.add_argument("--png", default="docs/table1.png", help="APE-over-time and trajectory plot of --plot-seed")
    ap.add_argument("--json", default="docs/table1.json", help="table and per-seed results")
    ap.add_argument("--plot-seed", type=int, default=None, help="seed shown in the PNG (default: the seed with the median dead-reckoning RMSE)")
    args = ap.parse_args(argv)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    methods = build_methods(args.particles, smoother=not args.no_smoother, diagnose=not args.no_diagnose)
    jobs = build_jobs(seeds, methods, args.scenario, args.plot_seed)
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    rows = run_batch(jobs, scenario_job, scheduler=args.scheduler, workers=args.workers, desc="table1")
    wall = time.perf_counter() - t0
    load = max(load0, os.getloadavg()[0])  # runtimes were measured under at least this load
    failed = [r for r in rows if not r.get("ok")]
    for r in failed:
        print(f"seed {r['job']} failed: {r['error']}", file=sys.stderr)
    for r in rows:
        for e in r.get("results", []):
            if not e.get("ok"):
                print(f"{r['job']} {e['label']} failed: {e['error']}", file=sys.stderr)
    table = build_table(rows, methods)
    plot_seed = args.plot_seed if args.plot_seed is not None else median_seed(rows)
    meta = {"scenario": args.scenario, "seeds": len(seeds), "particles": args.particles, "wall_s": wall,
            "contact_source": contact_source(rows), "plot_seed": plot_seed, "load_avg": load, "cores": os.cpu_count()}
    md = format_markdown(table, meta)
    if plot_seed is not None:
        md += f"\n![APE over time and trajectories, seed {plot_seed}]({Path(args.png).name})\n\nThe plot shows seed {plot_seed}" + (", the seed whose dead-reckoning RMSE is nearest the median" if args.plot_seed is None else "") + ".\n"
    print(md)
    write_text(args.out, md)
    write_json(args.json, {"meta": meta, "table": table,
                           "per_seed": [{"seed": r["seed"], "results": [{k: v for k, v in e.items() if k not in ("series_t", "series_err", "traj")} for e in r["results"]]} for r in rows if r.get("ok")]})
    png = plot(rows, plot_seed, args.png) if plot_seed is not None else None
    if png:
        print(f"wrote {args.out}, {args.json}, {png}")
    return 1 if len(failed) == len(rows) else 0


if __name__ == "__main__":
    sys.exit(main())
