"""Re-run the benchmark's far queries, sweep pairs and shortest-path baselines and check them against a recorded run.

For every query of a ``scripts/bench_planner.py --json`` file (default ``docs/bench_planner_main.json``): the fixed
queries at their recorded thresholds, the sweep pairs at 1.0x / 0.75x / 0.5x / 0.25x, and the plain shortest path of
each pair. Prints per query the reason, the length ratio to the recorded one, the smallest feasible threshold ratio
and the CPU time; runs ``tests/test_planner.py``'s raw-grid checks (clearance of the robot radius from the occupied
squares away from contacts, touching at bounces, approach angle, predicted covariances) on every found plan and
lists the plans that fail them. Exit status 1 when a verdict differs or a length is more than 5 % longer.

    PYTHONPATH=. .venv/bin/python scripts/check_planner_paths.py [--reference JSON] [--maps depot willow]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

REPO = Path(__file__).resolve().parents[1]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the checks and print one line per query, then the summary."""
    sys.path.insert(0, str(REPO / "scripts"))
    sys.path.insert(0, str(REPO / "tests"))
    import numpy as np

    import bench_planner as B
    import test_planner as T
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner import BouncePlanner, PlannerConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", default=str(REPO / "docs/bench_planner_main.json"), help="a bench_planner.py --json output")
    ap.add_argument("--maps", nargs="*", default=list(B.MAPS), choices=list(B.MAPS))
    args = ap.parse_args(argv)
    ref = json.loads(Path(args.reference).read_text())
    ratios, mins, failed, bad = [], [], [], []

    def check(name: str, tag: str, r, old_len: float | None, old_min: float | None, occ, esdf, bp, cpu: float) -> None:
        if r.found:
            try:
                T._assert_plan_edges_valid(occ, esdf, bp, r)
            except AssertionError as e:
                failed.append((name, tag, str(e)[-80:]))
        lr = r.length / old_len if r.found and old_len else None
        mr = r.min_feasible_threshold / old_min if r.min_feasible_threshold and old_min else None
        if lr is not None:
            ratios.append(lr)
            if lr > 1.05:
                bad.append((name, tag, f"length ratio {lr:.4f}"))
        if mr is not None:
            mins.append(mr)
        print(f"{name:15s} {tag:22s} {r.reason:22s} length ratio {lr or float('nan'):.4f} min-feasible ratio "
              f"{mr or float('nan'):.4f} cpu {cpu:.3f} s", flush=True)

    def run(name: str, tag: str, bp, s, g, q: dict, occ, esdf) -> None:
        c0 = time.process_time()
        r = bp.plan(s, g, q["threshold_m"], start_sigma=B.START_SIGMA)
        cpu = time.process_time() - c0
        if r.found != q["found"]:
            bad.append((name, tag, f"{r.reason} instead of {q['reason']}"))
        check(name, tag, r, q["length_m"] if q["found"] else None, q["min_feasible_threshold_m"], occ, esdf, bp, cpu)

    for name in args.maps:
        occ = load_map(REPO / B.MAPS[name])
        esdf = build_esdf(occ, robot_radius=B.RADIUS)
        bp = BouncePlanner(esdf, PlannerConfig())
        fixed = ref["after"][name]
        s, g = (np.array(p, float) for p in B.QUERIES[name])
        check(name, "fixed shortest", bp.shortest_path(s, g), fixed["shortest_length_m"], None, occ, esdf, bp, 0.0)
        for label, q in fixed["results"].items():
            run(name, f"fixed {label}", bp, s, g, q, occ, esdf)
        for k, p in enumerate(ref["sweep"][name]):
            s, g = np.array(p["start"], float), np.array(p["goal"], float)
            check(name, f"sweep{k + 1} shortest", bp.shortest_path(s, g), p["shortest_length_m"], None, occ, esdf, bp, 0.0)
            for label, q in p["queries"].items():
                run(name, f"sweep{k + 1} {label}", bp, s, g, q, occ, esdf)
    print(f"\n{len(ratios)} plans: length ratio {min(ratios):.4f}-{max(ratios):.4f}; {len(mins)} diagnoses: smallest feasible "
          f"threshold ratio {min(mins):.4f}-{max(mins):.4f}" if ratios and mins else "\nnothing compared")
    print(f"raw-grid check failures: {failed or 'none'}")
    print(f"verdict or 5 % length failures: {bad or 'none'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
