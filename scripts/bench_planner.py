"""Benchmark the bounce planner at building scale: roadmap cache and plan times, before vs after.

Queries: far-apart free points on each of the five shipped maps (depot: the pair of the issue;
warehouse, stata_basement, willow: the ends of a double-sweep geodesic diameter of the free space
with 0.4 m clearance; tb3_sandbox: opposite corners of the arena), robot radius 0.2 m, start sigma
0.05 m, the default :class:`planner.PlannerConfig` (as ``graphbounce plan``). Per map:

* roadmap **cold build** (cache off), **disk cached** (memory cache cleared, file present) and
  **warm cached** (memory), medians over ``--cold-reps`` / ``--reps``;
* plans at thresholds **1.0x** and **0.5x** of the bounce-free goal uncertainty ``u0`` and a
  **failure** query at 0.25x (infeasible: diagnosed with the smallest feasible threshold), each
  median over ``--reps`` on the cached roadmap, wall and process CPU time;
* **before**: the same queries on the planner of an older commit. ``--before-git COMMIT`` runs it
  now, in a subprocess on a ``git archive`` of that commit's ``planner/`` (one repetition: it is
  slow); by default the figures recorded in ``docs/bench_planner_before.json`` are used (commit
  and conditions stated in the file). "before" is a fresh planner's ``plan`` (roadmap sampling and
  its lazy edge checks included, as ``graphbounce plan`` did); ratios are before / after, with
  "after" the plan on the disk-cached roadmap plus that disk load (what ``graphbounce plan`` now costs).

The thresholds are the recorded ``u0`` multiples, so before and after answer identical queries.
The machine may be shared: wall time can be several times the CPU time; both are printed.

``--sweep``: per map, of 50 random free pairs (``free_pair``, seed 0) the 5 farthest by shortest
roadmap path, planned at 1.0x, 0.75x and 0.5x of their own ``u0`` and at 0.25x (the failure
diagnosis); median and worst wall time per map and threshold. The pairs and the "before" figures
are those recorded in ``docs/bench_planner_sweep_before.json`` (``--record-sweep-before`` writes it).
``--replans``: the farthest sweep pair at 0.75x, then 6 replans to the same goal from points along
the plan with new anisotropic covariances, timed with the goal side kept and recomputed.

``--compare JSON``: a JSON this script wrote (``--json``) on another commit, e.g. ``main`` (run this same script
with that commit's ``planner/`` first on ``PYTHONPATH``); prints one before -> after table of every fixed, sweep and
replan query with wall and process CPU medians side by side, the diagnosis results (smallest feasible threshold)
after / before, and the load averages (``os.getloadavg``, as ``uptime`` shows them) of both runs. Each run also
records its commit and the load average before and after every map.

    PYTHONPATH=. .venv/bin/python scripts/bench_planner.py [--reps 5] [--cold-reps 1] [--maps depot willow]
        [--before-git 1781199] [--record-before docs/bench_planner_before.json] [--json OUT]
        [--sweep | --sweep-only] [--sweep-reps 3] [--record-sweep-before JSON] [--replans] [--compare JSON]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

REPO = Path(__file__).resolve().parents[1]
MAPS = {
    "depot": "maps/depot/depot.yaml",
    "warehouse": "maps/warehouse/warehouse.yaml",
    "stata_basement": "maps/stata_basement/stata_basement.yaml",
    "willow": "maps/willow/willow-2010-02-18-0.10.yaml",
    "tb3_sandbox": "maps/tb3_sandbox/tb3_sandbox.yaml",
}
QUERIES = {  # map-frame start, goal (m)
    "depot": ((0.98, 1.52), (29.28, 14.42)),
    "warehouse": ((-12.925, 6.035), (-14.275, -24.235)),
    "stata_basement": ((25.188406641855362, -2.7305316530352215), (-47.33259683242075, 31.85861300311423)),
    "willow": ((33.45, 31.05), (28.15, 1.95)),
    "tb3_sandbox": ((-0.025, 1.775), (0.775, -1.975)),
}
FRACTIONS = {"1.0x": 1.0, "0.5x": 0.5, "failure 0.25x": 0.25}
SWEEP_FRACTIONS = {"1.0x": 1.0, "0.75x": 0.75, "0.5x": 0.5}
SWEEP_PAIRS, SWEEP_KEEP, SWEEP_SEED = 50, 5, 0
SWEEP_BEFORE_JSON = REPO / "docs/bench_planner_sweep_before.json"
RADIUS = 0.2
START_SIGMA = 0.05
BEFORE_JSON = REPO / "docs/bench_planner_before.json"


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _result(r: Any) -> dict[str, Any]:
    return {"found": bool(r.found), "reason": r.reason, "length_m": float(r.length) if r.found else None, "bounces": int(r.bounces),
            "min_feasible_threshold_m": r.min_feasible_threshold, "goal_uncertainty_m": float(r.goal_uncertainty) if r.found else None}


def run_before(names: Sequence[str], thresholds: dict[str, dict[str, float]]) -> dict[str, Any]:
    """Worker (old planner on sys.path): fresh planner per query, one repetition; also records u0."""
    import numpy as np

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner import BouncePlanner, PlannerConfig

    out: dict[str, Any] = {}
    for name in names:
        esdf = build_esdf(load_map(REPO / MAPS[name]), robot_radius=RADIUS)
        s, g = (np.array(p, float) for p in QUERIES[name])
        bp = BouncePlanner(esdf, PlannerConfig())
        sp, w, c = _timed(lambda: bp.shortest_path(s, g))
        row: dict[str, Any] = {"start": list(QUERIES[name][0]), "goal": list(QUERIES[name][1]), "u0": float(sp.goal_uncertainty),
                               "shortest_length_m": float(sp.length), "queries": {}}
        for label, f in FRACTIONS.items():
            thr = thresholds.get(name, {}).get(label, f * sp.goal_uncertainty)
            fresh = BouncePlanner(esdf, PlannerConfig())
            r, w, c = _timed(lambda: fresh.plan(s, g, thr, start_sigma=START_SIGMA))
            row["queries"][label] = {"threshold_m": thr, "wall_s": w, "cpu_s": c, **_result(r)}
            print(f"before {name} {label}: {w:.2f} s", file=sys.stderr, flush=True)
        out[name] = row
    return out


def before_from_git(commit: str, names: Sequence[str], thresholds: dict[str, dict[str, float]]) -> dict[str, Any]:
    """Run :func:`run_before` on ``commit``'s ``planner/`` in a subprocess."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_planner_before_"))
    try:
        arch = subprocess.run(["git", "-C", str(REPO), "archive", commit, "planner"], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=arch, check=True)
        sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", commit], check=True, capture_output=True, text=True).stdout.strip()
        spec = tmp / "spec.json"
        spec.write_text(json.dumps({"names": list(names), "thresholds": thresholds}))
        env = {**os.environ, "PYTHONPATH": f"{tmp}{os.pathsep}{REPO}"}
        p = subprocess.run([sys.executable, __file__, "--worker", str(spec)], env=env, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"before worker failed:\n{p.stderr}")
        data = json.loads(p.stdout)
        return {"commit": sha, "conditions": f"measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {os.getloadavg()[0]:.1f}",
                "maps": data}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_map(name: str, before: dict[str, Any] | None, reps: int, cold_reps: int) -> dict[str, Any]:
    """After-figures of one map (see the module docstring)."""
    import numpy as np

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner import BouncePlanner, PlannerConfig, build_roadmap
    from planner import cache as rcache

    cfg = PlannerConfig()
    esdf = build_esdf(load_map(REPO / MAPS[name]), robot_radius=RADIUS)
    s, g = (np.array(p, float) for p in QUERIES[name])
    times: dict[str, list[tuple[float, float]]] = {}
    rm = None
    for _ in range(max(cold_reps, 1)):
        rm, w, c = _timed(lambda: build_roadmap(esdf, cfg.roadmap, cache=False))
        times.setdefault("cold build", []).append((w, c))
    build_roadmap(esdf, cfg.roadmap)  # store in the (benchmark's own) cache
    for _ in range(reps):
        rcache.clear_memory()
        r_disk, w, c = _timed(lambda: build_roadmap(esdf, cfg.roadmap))
        assert r_disk.cache_status == "disk", r_disk.cache_status
        times.setdefault("disk cached", []).append((w, c))
        r_mem, w, c = _timed(lambda: build_roadmap(esdf, cfg.roadmap))
        assert r_mem.cache_status == "memory", r_mem.cache_status
        times.setdefault("warm cached", []).append((w, c))
    bp = BouncePlanner(esdf, cfg, roadmap=r_mem)
    sp = bp.shortest_path(s, g)
    u0 = float(before["u0"]) if before else float(sp.goal_uncertainty)
    results: dict[str, Any] = {}
    for label, f in FRACTIONS.items():
        thr = float(before["queries"][label]["threshold_m"]) if before else f * u0
        for _ in range(reps):
            r, w, c = _timed(lambda: bp.plan(s, g, thr, start_sigma=START_SIGMA))
            times.setdefault(label, []).append((w, c))
        results[label] = {"threshold_m": thr, **_result(r), "expansions": r.expansions, "evicted": r.evicted, "search": r.search,
                          "repaired_edges": r.repaired_edges}
    med = {k: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)) for k, v in times.items()}
    return {"samples": rm.counts(), "edges": rm.n_edges, "edges_before_spanner": rm.edges_full, "raw_grid_failed_pairs": rm.edges_raw_failed, "u0": u0,
            "shortest_length_m": float(sp.length), "median_wall_cpu_s": med, "results": results}


def sweep_pairs(name: str, n_pairs: int = SWEEP_PAIRS, keep: int = SWEEP_KEEP, seed: int = SWEEP_SEED) -> list[dict[str, Any]]:
    """The ``keep`` farthest (by shortest roadmap path) of ``n_pairs`` random free pairs of a map.

    Pairs come from :func:`planner.roadmap.free_pair` (clearance >= 0.3 m, largest free component)
    with ``numpy.random.default_rng(seed)``; ``u0`` is the bounce-free shortest path's goal
    uncertainty from the 0.05 m start sigma.
    """
    import numpy as np

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner import BouncePlanner, PlannerConfig
    from planner.roadmap import free_pair

    esdf = build_esdf(load_map(REPO / MAPS[name]), robot_radius=RADIUS)
    bp = BouncePlanner(esdf, PlannerConfig())
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_pairs):
        s, g = free_pair(esdf, rng, min_clearance=0.3)
        sp = bp.shortest_path(s, g)
        if sp.found:
            rows.append({"start": [float(v) for v in s], "goal": [float(v) for v in g], "shortest_length_m": float(sp.length),
                         "u0": float(sp.goal_uncertainty)})
    rows.sort(key=lambda r: -r["shortest_length_m"])
    return rows[:keep]


def bench_sweep(name: str, pairs: list[dict[str, Any]], reps: int, with_failure: bool = True) -> list[dict[str, Any]]:
    """Plan every sweep pair at the :data:`SWEEP_FRACTIONS` of its ``u0`` (and 0.25x: the failure
    diagnosis) on the cached roadmap; median wall/CPU over ``reps``."""
    import numpy as np

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner import BouncePlanner, PlannerConfig

    esdf = build_esdf(load_map(REPO / MAPS[name]), robot_radius=RADIUS)
    bp = BouncePlanner(esdf, PlannerConfig())
    fr = dict(SWEEP_FRACTIONS, **({"failure 0.25x": 0.25} if with_failure else {}))
    out = []
    for p in pairs:
        s, g = np.array(p["start"], float), np.array(p["goal"], float)
        row = {**p, "queries": {}}
        for label, f in fr.items():
            thr = f * p["u0"]
            ws, cs = [], []
            for _ in range(reps):
                r, w, c = _timed(lambda: bp.plan(s, g, thr, start_sigma=START_SIGMA))
                ws.append(w)
                cs.append(c)
            row["queries"][label] = {"threshold_m": thr, "wall_s": statistics.median(ws), "cpu_s": statistics.median(cs), **_result(r),
                                     "expansions": r.expansions, "evicted": r.evicted, "search": r.search, "repaired_edges": r.repaired_edges}
        out.append(row)
        print(f"{name} sweep pair {len(out)}/{len(pairs)} done", file=sys.stderr, flush=True)
    return out


def print_sweep(after: dict[str, list[dict[str, Any]]], before: dict[str, Any] | None) -> None:
    """Markdown: per map and threshold, the median and worst wall time over the sweep pairs (and before)."""
    print("\n| map, sweep query | before: median / worst wall | after: median / worst wall (CPU of the worst) | worst length after / before |")
    print("|---|---|---|---|")
    for name, rows in after.items():
        brows = before["maps"].get(name) if before else None
        labels = list(rows[0]["queries"]) if rows else []
        for label in labels:
            a = [r["queries"][label] for r in rows]
            worst = max(range(len(a)), key=lambda k: a[k]["wall_s"])
            bcell, lr = "-", "-"
            if brows:
                b = [r["queries"][label] for r in brows]
                bcell = f"{statistics.median(q['wall_s'] for q in b):.3f} / {max(q['wall_s'] for q in b):.3f} s"
                ratios = [qa["length_m"] / qb["length_m"] for qa, qb in zip(a, b) if qa["found"] and qb["found"]]
                lr = f"{max(ratios):.4f}" if ratios else "-"
            print(f"| {name}, {label} | {bcell} | {statistics.median(q['wall_s'] for q in a):.3f} / {a[worst]['wall_s']:.3f} s "
                  f"({a[worst]['cpu_s']:.3f}) | {lr} |")


def bench_replans(name: str, pair: dict[str, Any], fraction: float = 0.75, n_replans: int = 6) -> dict[str, Any]:
    """Replans as navigation makes them: the first plan of a far pair at ``fraction`` x its ``u0``, then replans
    to the same goal from points along that plan with a new anisotropic covariance, each timed with the
    goal side kept (edges into the goal, reverse Dijkstra) and with it cleared (as a first query)."""
    import math

    import numpy as np

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from planner import BouncePlanner, PlannerConfig

    esdf = build_esdf(load_map(REPO / MAPS[name]), robot_radius=RADIUS)
    bp = BouncePlanner(esdf, PlannerConfig())
    s, g = np.array(pair["start"], float), np.array(pair["goal"], float)
    thr = fraction * pair["u0"]
    bp.roadmap.goal_sides.clear()
    first, w_first, c_first = _timed(lambda: bp.plan(s, g, thr, start_sigma=START_SIGMA))
    pts = first.path_xy() if first.found else np.array([s, g])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    rows = []
    for k in range(1, n_replans + 1):
        d = cum[-1] * k / (n_replans + 1)
        i = min(int(np.searchsorted(cum, d, side="right")) - 1, len(seg) - 1)
        p = pts[i] + (pts[i + 1] - pts[i]) * ((d - cum[i]) / max(seg[i], 1e-12))
        p = p + 0.02 * np.array([math.cos(k), math.sin(k)])  # the estimate is never exactly on the plan
        a = 0.3 * k
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        cov = R @ np.diag([(0.5 * thr) ** 2, (0.2 * thr) ** 2]) @ R.T
        warm, w_warm, c_warm = _timed(lambda: bp.plan(p, g, thr, start_cov=cov))
        bp.roadmap.goal_sides.clear()
        cold, w_cold, c_cold = _timed(lambda: bp.plan(p, g, thr, start_cov=cov))
        assert warm.found == cold.found and (not warm.found or abs(warm.length - cold.length) < 1e-9)
        rows.append({"start": p.tolist(), "warm_wall_s": w_warm, "warm_cpu_s": c_warm, "cold_wall_s": w_cold, "cold_cpu_s": c_cold,
                     **_result(warm)})
    return {"pair": pair, "threshold_m": thr, "first_wall_s": w_first, "first_cpu_s": c_first, "first": _result(first), "replans": rows}


def print_replans(rep: dict[str, dict[str, Any]]) -> None:
    """Markdown: first plan and median replan times (goal side kept vs recomputed)."""
    print("\n| map (threshold) | first plan wall (CPU) | replan, goal side kept: median wall (CPU) | replan, goal side recomputed: median wall (CPU) | replans found |")
    print("|---|---|---|---|---|")
    for name, r in rep.items():
        rr = r["replans"]
        med = lambda k: statistics.median(x[k] for x in rr)  # noqa: E731
        print(f"| {name} ({r['threshold_m']:.4f} m) | {r['first_wall_s']:.3f} s ({r['first_cpu_s']:.3f}) | {med('warm_wall_s'):.3f} s "
              f"({med('warm_cpu_s'):.3f}) | {med('cold_wall_s'):.3f} s ({med('cold_cpu_s'):.3f}) | {sum(x['found'] for x in rr)}/{len(rr)} |")


def _fmt_res(d: dict[str, Any]) -> str:
    if d["found"]:
        return f"{d['length_m']:.2f} m, {d['bounces']} b"
    mft = d.get("min_feasible_threshold_m")
    return f"{d['reason']} (min {mft:.4f} m)" if mft is not None else d["reason"]


def _rows(run: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    """Every timed query of a ``--json`` run: (map, query) -> wall, CPU (s) and result."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for name, a in (run.get("after") or {}).items():
        m = a["median_wall_cpu_s"]
        for label, r in a["results"].items():
            rows[(name, f"fixed {label}")] = {"wall_s": m[label][0], "cpu_s": m[label][1], **r}
    for name, pairs in (run.get("sweep") or {}).items():
        for k, p in enumerate(pairs):
            for label, q in p["queries"].items():
                rows[(name, f"sweep {k + 1} {label}")] = q
    for name, r in (run.get("replans") or {}).items():
        rows[(name, "replans first")] = {"wall_s": r["first_wall_s"], "cpu_s": r["first_cpu_s"], **r["first"]}
        rr = r["replans"]
        rows[(name, "replans median warm")] = {"wall_s": statistics.median(x["warm_wall_s"] for x in rr),
                                               "cpu_s": statistics.median(x["warm_cpu_s"] for x in rr), "found": all(x["found"] for x in rr)}
    return rows


def print_compare(before: dict[str, Any], after: dict[str, Any]) -> None:
    """Markdown: per map and query kind, before -> after medians of wall and CPU time over the queries both runs made,
    the worst CPU time, and the results (length ratio of plans found by both, smallest feasible threshold ratio)."""
    b_rows, a_rows = _rows(before), _rows(after)
    print(f"\nbefore: commit {before.get('commit', '?')[:10]}, {before.get('conditions', '')}; "
          f"after: commit {after.get('commit', '?')[:10]}, {after.get('conditions', '')}")
    print("\n| map, queries (n) | before: median wall / CPU, worst CPU | after: median wall / CPU, worst CPU | "
          "length after / before (worst) | smallest feasible after / before (min-max) |")
    print("|---|---|---|---|---|")
    groups: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for key in a_rows:
        if key in b_rows:
            name, q = key
            kind = "sweep " + q.split(" ", 2)[-1] if q.startswith("sweep") else q
            kind = "diagnosis (failure 0.25x)" if "failure" in kind else kind
            groups.setdefault((name, kind), []).append(key)
    for (name, kind), keys in groups.items():
        cell = []
        for rows in (b_rows, a_rows):
            w = statistics.median(rows[k]["wall_s"] for k in keys)
            c = [rows[k]["cpu_s"] for k in keys]
            cell.append(f"{w:.3f} / {statistics.median(c):.3f} s, {max(c):.3f} s")
        lr = [a_rows[k]["length_m"] / b_rows[k]["length_m"] for k in keys
              if a_rows[k].get("length_m") and b_rows[k].get("length_m")]
        mr = [a_rows[k]["min_feasible_threshold_m"] / b_rows[k]["min_feasible_threshold_m"] for k in keys
              if a_rows[k].get("min_feasible_threshold_m") and b_rows[k].get("min_feasible_threshold_m")]
        print(f"| {name}, {kind} ({len(keys)}) | {cell[0]} | {cell[1]} | {f'{max(lr):.4f}' if lr else '-'} | "
              f"{f'{min(mr):.4f}-{max(mr):.4f}' if mr else '-'} |")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print markdown tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=5, help="repetitions of the cached loads and plans (medians)")
    ap.add_argument("--cold-reps", type=int, default=1, help="repetitions of the cold roadmap build")
    ap.add_argument("--maps", nargs="*", default=list(MAPS), choices=list(MAPS))
    ap.add_argument("--before-git", metavar="COMMIT", help="measure 'before' now on this commit's planner (else the recorded figures)")
    ap.add_argument("--record-before", metavar="JSON", help="with --before-git: also write those figures to this file")
    ap.add_argument("--json", metavar="OUT", help="write all figures to this JSON file")
    ap.add_argument("--sweep", action="store_true", help="also plan the far-apart sweep pairs (5 farthest of 50 random pairs per map)")
    ap.add_argument("--sweep-only", action="store_true", help="only the sweep (no cache figures, no fixed queries)")
    ap.add_argument("--sweep-reps", type=int, default=3, help="repetitions per sweep query (medians)")
    ap.add_argument("--record-sweep-before", metavar="JSON", help="write the sweep figures to this file (as the 'before' of a later run)")
    ap.add_argument("--replans", action="store_true", help="also time replans to the same goal (farthest sweep pair per map, 0.75x)")
    ap.add_argument("--compare", metavar="JSON", help="a --json output of this script on another commit: print before -> after")
    ap.add_argument("--worker", metavar="SPEC", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        spec = json.loads(Path(args.worker).read_text())
        print(json.dumps(run_before(spec["names"], spec["thresholds"])))
        return 0
    recorded = json.loads(BEFORE_JSON.read_text()) if BEFORE_JSON.is_file() else None
    if args.before_git:
        thr = {n: {k: q["threshold_m"] for k, q in recorded["maps"][n]["queries"].items()} for n in args.maps
               if recorded and n in recorded["maps"]}
        before = before_from_git(args.before_git, args.maps, thr)
        if args.record_before:
            from graphbounce.io.atomic import write_json

            merged = {"commit": before["commit"], "conditions": before["conditions"],
                      "maps": {**(recorded["maps"] if recorded and recorded.get("commit") == before["commit"] else {}), **before["maps"]}}
            write_json(args.record_before, merged)
    else:
        before = recorded
    if args.sweep_only:
        args.sweep = True
    cache_root = Path(tempfile.mkdtemp(prefix="bench_planner_cache_"))
    os.environ["GRAPHBOUNCE_CACHE_DIR"] = str(cache_root)  # a private cache: cold/disk/warm are controlled
    os.environ.setdefault("GRAPHBOUNCE_PROGRESS", "0")
    load0 = os.getloadavg()
    import planner as _planner

    head = subprocess.run(["git", "-C", str(Path(_planner.__file__).resolve().parents[1]), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    out: dict[str, Any] = {"before": before, "after": {}, "commit": head, "planner_path": str(Path(_planner.__file__).resolve().parent),
                           "load_by_map": {}}
    try:
        for name in args.maps if not args.sweep_only else ():
            b = before["maps"].get(name) if before else None
            out["after"][name] = bench_map(name, b, args.reps, args.cold_reps)
            out["load_by_map"][f"{name} fixed"] = os.getloadavg()[0]
            print(f"{name} done", file=sys.stderr, flush=True)
        if args.sweep:
            sweep_before = json.loads(SWEEP_BEFORE_JSON.read_text()) if SWEEP_BEFORE_JSON.is_file() else None
            out["sweep"] = {}
            for name in args.maps:
                bm = sweep_before["maps"].get(name) if sweep_before else None
                pairs = [{k: r[k] for k in ("start", "goal", "shortest_length_m", "u0")} for r in bm] if bm else sweep_pairs(name)
                out["sweep"][name] = bench_sweep(name, pairs, args.sweep_reps)
                out["load_by_map"][f"{name} sweep"] = os.getloadavg()[0]
            out["sweep_before"] = sweep_before
        if args.replans:
            sweep_before = json.loads(SWEEP_BEFORE_JSON.read_text()) if SWEEP_BEFORE_JSON.is_file() else None
            out["replans"] = {}
            for name in args.maps:
                bm = sweep_before["maps"].get(name) if sweep_before else None
                pair = {k: bm[0][k] for k in ("start", "goal", "shortest_length_m", "u0")} if bm else sweep_pairs(name)[0]
                out["replans"][name] = bench_replans(name, pair)
                print(f"{name} replans done", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(cache_root, ignore_errors=True)
    load1 = os.getloadavg()
    out["conditions"] = (f"measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average {load0[0]:.1f} at start, "
                         f"{load1[0]:.1f} at end, {os.cpu_count()} cores")
    print(f"\nLoad average {load0[0]:.1f} at start, {load1[0]:.1f} at end ({os.cpu_count()} cores); medians over {args.reps} "
          f"repetitions (cold build: {args.cold_reps}); before: commit {before['commit'][:10] if before else '-'} "
          f"({before.get('conditions', '') if before else ''}).")
    if args.record_sweep_before and args.sweep:
        from graphbounce.io.atomic import write_json

        sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        write_json(args.record_sweep_before, {"commit": sha, "conditions": f"measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
                                              f"load {load0[0]:.1f} -> {load1[0]:.1f}, {args.sweep_reps} repetitions", "maps": out["sweep"]})
    if args.compare:
        print_compare(json.loads(Path(args.compare).read_text()), out)
    if args.sweep:
        print_sweep(out["sweep"], out.get("sweep_before"))
    if args.replans:
        print_replans(out["replans"])
    if args.sweep_only:
        if args.json:
            from graphbounce.io.atomic import write_json

            write_json(args.json, out)
        return 0
    print("\n| map (samples, edges) | cold build | disk cached | warm cached |\n|---|---|---|---|")
    for name, a in out["after"].items():
        m = a["median_wall_cpu_s"]
        cells = " | ".join(f"{m[k][0]:.3f} s ({m[k][1]:.3f} CPU)" for k in ("cold build", "disk cached", "warm cached"))
        print(f"| {name} ({a['samples']['total']}, {a['edges']} of {a['edges_before_spanner']}) | {cells} |")
    print("\n| map, query (threshold) | before: wall, result | after: wall (CPU), result | before / (disk load + plan) | length after / before |")
    print("|---|---|---|---|---|")
    for name, a in out["after"].items():
        m = a["median_wall_cpu_s"]
        b = before["maps"].get(name) if before else None
        for label in FRACTIONS:
            r = a["results"][label]
            bq = b["queries"][label] if b else None
            after_total = m["disk cached"][0] + m[label][0]
            ratio = f"{bq['wall_s'] / after_total:.1f}x" if bq else "-"
            lr = f"{r['length_m'] / bq['length_m']:.4f}" if bq and r["found"] and bq["found"] else "-"
            bcell = f"{bq['wall_s']:.2f} s, {_fmt_res(bq)}" if bq else "-"
            print(f"| {name}, {label} ({r['threshold_m']:.4f} m) | {bcell} | {m[label][0]:.3f} s ({m[label][1]:.3f}), {_fmt_res(r)} | {ratio} | {lr} |")
    if args.json:
        from graphbounce.io.atomic import write_json

        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
