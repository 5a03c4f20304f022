"""Before/after table of the filter baselines (pose-PF, EKF) from two ``scripts/eval_zoo.py`` JSON files.

Per profile: median and worst ratio to dead reckoning and ANEES (with the 95 % band for the runs
counted), of the runs both files share (same profile, map and seed) and, for the after file, of
all its runs. Prints Markdown.

    python scripts/compare_zoo_filters.py BEFORE.json AFTER.json

``run`` mode evaluates the filters alone on eval_zoo's zoo (the same profiles, maps, tour and
per-run scoring as ``scripts/eval_zoo.py --methods pf,ekf``) and writes an eval_zoo-format JSON.
The simulated runs are kept in a pickle cache (``--sim-cache``; the simulator is deterministic per
profile, map and seed, and the cache is tied to the simulator's code by its git tree hash), so that
filter changes are re-scored without re-simulating; finished runs go to a JSON-lines cache keyed by
the filters' code version. Runs go seed by seed; ``--until HH:MM`` (UTC) starts no run after that
time, and only complete seeds (every profile and map) are written.

    python scripts/compare_zoo_filters.py run [--seeds 10] [--first-seed 0] [--random 4] [--maps room,depot,warehouse] [--profiles random-5,random-6]
        [--sim-cache out/zoo-sims] [--cache out/filters-zoo.jsonl] [--until 12:40] --out AFTER.json
"""

from __future__ import annotations

import json
import sys
from typing import Any, Sequence

import numpy as np
from scipy.stats import chi2

TARGETS = {"pf": 0.45, "ekf": 0.80}
LABELS = {"pf": "pose-PF", "ekf": "EKF"}


def _cells(runs: list[dict[str, Any]], method: str) -> dict[str, Any] | None:
    ok = [r["methods"][method] for r in runs if "ratio" in r["methods"].get(method, {})]
    if not ok:
        return None
    ratios = np.array([x["ratio"] for x in ok])
    nees = np.array([x["nees"] for x in ok if x.get("nees") is not None])
    m = len(nees)
    lo, hi = chi2.ppf(0.025, 2 * m) / m, chi2.ppf(0.975, 2 * m) / m
    anees = float(nees.mean()) if m else float("nan")
    return {"n": len(ok), "median": float(np.median(ratios)), "worst": float(ratios.max()), "anees": anees,
            "in_band": bool(lo <= anees <= hi)}


def _fmt(c: dict[str, Any] | None, method: str) -> str:
    if c is None:
        return "-"
    mark = " ✗" if c["median"] > TARGETS[method] else ""
    return f"{c['median']:.2f} / {c['worst']:.2f}{mark} | {c['anees']:.2f} {'✓' if c['in_band'] else '✗'}"


def _sim_version(repo: Path) -> str:
    """The git tree hash of the simulator's code (graphbounce/sim) plus its uncommitted diff."""
    import hashlib
    import subprocess

    tree = subprocess.run(["git", "rev-parse", "HEAD:graphbounce/sim"], cwd=repo, capture_output=True, text=True, check=True).stdout
    diff = subprocess.run(["git", "diff", "HEAD", "--", "graphbounce/sim"], cwd=repo, capture_output=True, text=True, check=True).stdout
    return hashlib.sha1((tree + diff).encode()).hexdigest()[:12]


def run_mode(argv: Sequence[str]) -> int:
    """Score pf and ekf on the zoo from cached simulations; write an eval_zoo-format JSON."""
    import argparse
    import math
    import os
    import pickle
    import time
    from pathlib import Path

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    repo = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(repo / "scripts"))
    import eval_zoo as ez  # noqa: E402

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.io.atomic import write_json
    from graphbounce.methods import localize
    from graphbounce.sim.scenarios import run_scenario

    ap = argparse.ArgumentParser(prog="compare_zoo_filters.py run")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--random", type=int, default=4)
    ap.add_argument("--maps", default="room,depot,warehouse")
    ap.add_argument("--profiles", default=None, help="comma-separated profile names (default: the named ones and random-1..--random)")
    ap.add_argument("--sim-cache", default=str(repo / "out" / "zoo-sims"))
    ap.add_argument("--cache", default=str(repo / "out" / "filters-zoo.jsonl"))
    ap.add_argument("--until", default=None, help="HH:MM UTC: start no run after it")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(list(argv))
    robots = ez.zoo_profiles(a.random)
    if a.profiles:
        wanted = [x for x in a.profiles.split(",") if x]
        extra = max([int(x.split("-")[1]) for x in wanted if x.startswith("random-")] + [0])
        pool = ez.zoo_profiles(extra)
        unknown = [x for x in wanted if x not in pool]
        if unknown:
            print(f"compare_zoo_filters: unknown profiles {unknown}; known: {sorted(pool)}", file=sys.stderr)
            return 1
        robots = {x: pool[x] for x in wanted}
    maps = ez.zoo_maps()
    names = [m for m in a.maps.split(",") if m]
    sims = Path(a.sim_cache)
    sims.mkdir(parents=True, exist_ok=True)
    sv = _sim_version(repo)
    stamp = sims / "SIM_VERSION"
    if stamp.is_file() and stamp.read_text().strip() != sv:
        print(f"compare_zoo_filters: {sims} holds runs of other simulator code ({stamp.read_text().strip()} != {sv})", file=sys.stderr)
        return 1
    stamp.write_text(sv + "\n")
    version = ez.code_version()
    cache = Path(a.cache)
    cache.parent.mkdir(parents=True, exist_ok=True)
    done = {}
    if cache.is_file():
        for line in cache.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[r["key"]] = r
    deadline = None
    if a.until:
        hh, mm = (int(x) for x in a.until.split(":"))
        now = time.gmtime()
        deadline = time.time() + ((hh * 60 + mm) - (now.tm_hour * 60 + now.tm_min)) * 60 - now.tm_sec
    esdfs: dict = {}
    complete = []
    t_start = time.perf_counter()
    with cache.open("a") as fh:
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            runs_seed = []
            for p, robot in robots.items():
                for mname in names:
                    key = json.dumps([version, p, mname, seed, robot.to_meta(), ez.TOUR.__dict__, ["ekf", "pf"]], sort_keys=True, default=str)
                    if key in done:
                        runs_seed.append(done[key])
                        continue
                    if deadline is not None and time.time() > deadline:
                        break
                    out = {"key": key, "profile": p, "map": mname, "seed": seed, "methods": {}}
                    f = sims / f"{p}_{mname}_{seed}.pkl"
                    t0 = time.perf_counter()
                    if f.is_file():
                        run = pickle.loads(f.read_bytes())
                    else:
                        run = run_scenario("bump-tour", seed, map_path=str(maps[mname]), robot=robot, tour=ez.TOUR)
                        tmp = f.with_suffix(".tmp")
                        tmp.write_bytes(pickle.dumps(run))
                        os.replace(tmp, f)
                    out["sim_s"] = time.perf_counter() - t0
                    out["duration_s"] = run.duration
                    out["true_contacts"] = len(run.meta["contacts"])
                    out["length_m"] = float(run.meta["tour"]["length_m"])
                    ek = (mname, float(run.meta["robot_radius"]))
                    if ek not in esdfs:
                        esdfs[ek] = build_esdf(load_map(run.meta["map"]), robot_radius=ek[1])
                    for m in ("odom", "pf", "ekf"):
                        est = localize(run, esdfs[ek], m, {"seed": seed})
                        ev = evaluate_estimate(est, run.ground_truth)
                        out["methods"][m] = {"rmse": float(ev.stats["rmse"]), "heading_rmse": float(ev.heading["rmse"]),
                                             "nees": float(ev.nees["mean"]) if ev.nees else None, "detected": int(est.contacts_detected),
                                             "used": int(est.contacts_used), "runtime_s": float(est.runtime_s)}
                    dr = out["methods"]["odom"]["rmse"]
                    for r in out["methods"].values():
                        r["ratio"] = r["rmse"] / dr if dr else math.nan
                    done[key] = out
                    fh.write(json.dumps(out) + "\n")
                    fh.flush()
                    runs_seed.append(out)
                    print(f"[{time.perf_counter() - t_start:.0f}s] {p} {mname} seed {seed}: pf {out['methods']['pf']['ratio']:.2f} "
                          f"ekf {out['methods']['ekf']['ratio']:.2f}", flush=True)
            if len(runs_seed) == len(robots) * len(names):
                complete += runs_seed
            else:
                break
    seeds_done = sorted({r["seed"] for r in complete})
    meta = {"command": "python scripts/compare_zoo_filters.py run " + " ".join(argv), "code_version": version, "sim_version": sv,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "seeds": seeds_done, "maps": names, "methods": ["pf", "ekf"],
            "wall_s": time.perf_counter() - t_start, "tour": ez.TOUR.__dict__}
    write_json(Path(a.out), {"meta": meta, "robots": {p: r.to_meta() for p, r in robots.items()},
                             "runs": [{k: v for k, v in r.items() if k != "key"} for r in complete]})
    print(f"wrote {a.out}: {len(complete)} runs, seeds {seeds_done}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Print the before/after Markdown tables (or, with ``run``, evaluate the filters on the zoo)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "run":
        return run_mode(args[1:])
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 1
    before, after = (json.load(open(p)) for p in args)
    key = lambda r: (r["profile"], r["map"], r["seed"])  # noqa: E731
    bk = {key(r): r for r in before["runs"] if "error" not in r}
    ak = {key(r): r for r in after["runs"] if "error" not in r}
    shared = sorted(set(bk) & set(ak))
    profiles = list(dict.fromkeys(r["profile"] for r in after["runs"]))
    for method in ("pf", "ekf"):
        print(f"\n**{LABELS[method]}** (target median <= {TARGETS[method]}): median / worst ratio | ANEES (✓ in the 95 % band)\n")
        print("| profile | runs shared / all | before ratio (shared) | before ANEES | after ratio (shared) | after ANEES | after ratio (all) | after ANEES (all) |")
        print("|---|---|---|---|---|---|---|---|")
        meet = [0, 0, 0]
        band = [0, 0, 0]
        for p in profiles:
            cs = [_cells([bk[k] for k in shared if k[0] == p], method), _cells([ak[k] for k in shared if k[0] == p], method),
                  _cells([r for k, r in ak.items() if k[0] == p], method)]
            for i, c in enumerate(cs):
                if c:
                    meet[i] += c["median"] <= TARGETS[method]
                    band[i] += c["in_band"]
            n_sh = cs[1]["n"] if cs[1] else 0
            n_all = cs[2]["n"] if cs[2] else 0
            print(f"| {p} | {n_sh} / {n_all} | {_fmt(cs[0], method)} | {_fmt(cs[1], method)} | {_fmt(cs[2], method)} |")
        n = len(profiles)
        print(f"| **profiles meeting the target / ANEES in band** | | {meet[0]}/{n} | {band[0]}/{n} | {meet[1]}/{n} | {band[1]}/{n} | "
              f"{meet[2]}/{n} | {band[2]}/{n} |")
    print(f"\nshared runs: {len(shared)}; after runs: {len(ak)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
