"""Benchmark the bounce planner: roadmap build and search time, sample counts, vs plain shortest path.

Cases: the Fig. 7 map (random cluttered 22 x 22 m at 0.04 m, start (-5, 1), goal (4, -3)), and
warehouse and stata_basement (seeded start/goal pairs 15-30 m apart). For each case: ESDF build,
roadmap sampling, then per query (a fresh roadmap each repetition, so the lazy edge checks are
included) the plain shortest path on the roadmap (no uncertainty: the length lower bound) and the
Pareto bounce search at thresholds that need bounces. A second query on the warm roadmap shows
the replanning cost. Medians over ``--reps`` repetitions, wall and process CPU time (the machine
is shared, so wall time can be much larger than CPU time).

    .venv/bin/python scripts/bench_planner.py [--reps 3] [--maps warehouse stata_basement]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.core.noise import OdometryNoise
from graphbounce.core.worlds import random_cluttered
from planner import BouncePlanner, PlannerConfig, build_roadmap
from planner.roadmap import free_pair

REPO = Path(__file__).resolve().parents[1]
MAPS = {
    "warehouse": REPO / "maps/warehouse/warehouse.yaml",
    "stata_basement": REPO / "maps/stata_basement/stata_basement.yaml",
    "willow": REPO / "maps/willow/willow-2010-02-18-0.10.yaml",
    "depot": REPO / "maps/depot/depot.yaml",
    "tb3_sandbox": REPO / "maps/tb3_sandbox/tb3_sandbox.yaml",
}
NOISE = OdometryNoise(xy_per_sqrt_m=0.07)


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def build_cases(names: Sequence[str], seed: int = 0, long_queries: bool = False) -> list[dict[str, Any]]:
    """(name, esdf, start, goal, esdf build times) per case."""
    cases = []
    occ = random_cluttered(0)
    esdf, w, c = _timed(lambda: build_esdf(occ, robot_radius=0.2))
    cases.append({"name": "fig7_22x22m", "esdf": esdf, "start": np.array([-5.0, 1.0]), "goal": np.array([4.0, -3.0]), "esdf_wall": w, "esdf_cpu": c})
    for name in names:
        m = load_map(MAPS[name])
        esdf, w, c = _timed(lambda: build_esdf(m, robot_radius=0.2))
        s, g = free_pair(esdf, np.random.default_rng(seed), min_clearance=0.4, min_separation=15.0, max_separation=30.0)
        cases.append({"name": name, "esdf": esdf, "start": s, "goal": g, "esdf_wall": w, "esdf_cpu": c})
        if long_queries:
            s, g = free_pair(esdf, np.random.default_rng(seed + 1), min_clearance=0.4, min_separation=50.0)
            cases.append({"name": f"{name} (long query)", "esdf": esdf, "start": s, "goal": g, "esdf_wall": w, "esdf_cpu": c})
    return cases


def bench_case(case: dict[str, Any], reps: int, fractions: Sequence[float]) -> dict[str, Any]:
    """Time build + shortest path + bounce searches on one case; medians over ``reps``."""
    esdf, s, g = case["esdf"], case["start"], case["goal"]
    cfg = PlannerConfig(noise=NOISE)
    rows: dict[str, list] = {}

    def add(key: str, wall: float, cpu: float) -> None:
        rows.setdefault(key, []).append((wall, cpu))

    info: dict[str, Any] = {}
    for _ in range(reps):
        rm, w, c = _timed(lambda: build_roadmap(esdf, cfg.roadmap))
        add("roadmap build", w, c)
        bp = BouncePlanner(esdf, cfg, roadmap=rm)
        sp, w, c = _timed(lambda: bp.shortest_path(s, g))
        add("shortest path (cold roadmap)", w, c)
        info["shortest"] = sp
        if not sp.found:
            break
        for f in fractions:
            thr = round(f * sp.max_uncertainty, 4)
            bp2 = BouncePlanner(esdf, cfg, roadmap=build_roadmap(esdf, cfg.roadmap))
            r, w, c = _timed(lambda: bp2.plan(s, g, thr, start_sigma=0.05))
            add(f"bounce search thr {thr:.3f} (cold)", w, c)
            info[f"thr {thr:.3f}"] = r
            r2, w, c = _timed(lambda: bp2.plan(s, g, thr, start_sigma=0.05))
            add(f"bounce search thr {thr:.3f} (warm)", w, c)
            add(f"build + search thr {thr:.3f}", rows["roadmap build"][-1][0] + rows[f"bounce search thr {thr:.3f} (cold)"][-1][0],
                rows["roadmap build"][-1][1] + rows[f"bounce search thr {thr:.3f} (cold)"][-1][1])
        info["counts"] = rm.counts()
        info["edges_checked"] = bp2.roadmap.edges_checked if sp.found and fractions else rm.edges_checked
    med = {k: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)) for k, v in rows.items()}
    return {"med": med, "info": info}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print a markdown report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--maps", nargs="*", default=["warehouse", "stata_basement"], choices=sorted(MAPS))
    ap.add_argument("--long", action="store_true", help="add a >= 50 m query per real map")
    ap.add_argument("--fractions", type=float, nargs="*", default=[0.8, 0.6], help="thresholds as fractions of the shortest path's max uncertainty")
    args = ap.parse_args(argv)
    for case in build_cases(args.maps, long_queries=args.long):
        res = bench_case(case, args.reps, args.fractions)
        info = res["info"]
        sp = info["shortest"]
        c = info.get("counts", {})
        print(f"\n### {case['name']}: start ({case['start'][0]:.2f}, {case['start'][1]:.2f}), goal ({case['goal'][0]:.2f}, {case['goal'][1]:.2f})")
        print(f"ESDF build {case['esdf_wall']:.3f} s wall / {case['esdf_cpu']:.3f} s CPU; samples: {c.get('total')} ({c.get('bounce')} bounce, {c.get('free')} free)")
        print(f"shortest path (no uncertainty): {sp.length:.2f} m, {sp.bounces} bounce node(s) on it, max uncertainty {sp.max_uncertainty:.3f} m")
        print("\n| step | median wall (s) | median CPU (s) | result |\n|---|---|---|---|")
        for k, (w, cp) in res["med"].items():
            r = info.get(k.replace(" (cold)", "").replace("bounce search ", "")) if "(cold)" in k else None
            desc = ""
            if r is not None:
                desc = (f"{r.length:.2f} m, {r.bounces} bounces, goal {r.goal_uncertainty:.3f} m, {r.expansions} expansions"
                        if r.found else f"{r.reason} (smallest feasible {r.min_feasible_threshold})")
            print(f"| {k} | {w:.3f} | {cp:.3f} | {desc} |")
        print(f"roadmap edges checked by the last bounce search (cold roadmap): {info.get('edges_checked')}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
