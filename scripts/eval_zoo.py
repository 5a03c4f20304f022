"""Robot-zoo evaluation: every estimator on many simulated robots, seeds and maps, against dead reckoning.

For each robot profile (the named ones of ``graphbounce.sim.robots.PROFILES`` plus fixed random
draws ``random-K`` = ``random_robot(K)``), each map and each seed: simulate a bump tour with that
robot, localize it in-process through the library (``graphbounce.methods.localize``: dead
reckoning, EKF, pose-PF, batch, isam2, fixed-lag; contacts from the IMU detector, the estimators'
default, never the ground truth), and score it against the ground truth with evo's APE
conventions (``graphbounce.evaluation``).

Per profile and method: median and worst ratio of the APE RMSE to dead reckoning's, ANEES and
contacts (true / detected / used). ANEES: each run's time-averaged position NEES (2 dof), averaged
over the profile's runs; the 95 % band treats each run's average as one 2-dof sample,
[chi2(0.025, 2M), chi2(0.975, 2M)] / M for M runs (stamps within a run are correlated, so this
band is the honest one, not one built from the stamp count).

Runs are independent jobs spread over ``--workers`` processes; each finished job is appended to
a JSON-lines cache (``--cache``), so an interrupted evaluation resumes where it stopped (cached runs
are keyed by the code's version, so runs of other code are never reused).

Usage:
    python scripts/eval_zoo.py [--seeds 10] [--random 4] [--maps room,depot,warehouse] [--workers 2]
        [--out-dir docs] [--cache out/zoo-cache.jsonl] [--label before]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import ast  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from dataclasses import asdict, replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from graphbounce.sim import bundled_map_path, default_map_path  # noqa: E402
from graphbounce.sim.robots import PROFILES, RobotModel, random_robot  # noqa: E402
from graphbounce.sim.scenarios import TourConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
METHODS = ("odom", "ekf", "pf", "batch", "isam2", "fixed-lag")
SCORED = ("batch", "isam2", "fixed-lag", "pf", "ekf")
LABELS = {"batch": "batch", "isam2": "isam2", "fixed-lag": "fixed-lag", "pf": "pose-PF", "ekf": "EKF"}
#: issue targets on the median ratio to dead reckoning (worst seed for batch and isam2: 0.30)
TARGETS = {"batch": 0.10, "isam2": 0.10, "fixed-lag": 0.15, "pf": 0.45, "ekf": 0.80}
WORST_TARGETS = {"batch": 0.30, "isam2": 0.30}
#: a bump tour of moderate length (6 bumps, 2 close passes within 5 m of the start)
TOUR = TourConfig(bumps=6, close_passes=2, radius=5.0)


def code_version() -> str:
    """A hash of the packages' code (their committed trees plus uncommitted changes): cached runs of other code are not reused."""
    import hashlib
    import subprocess

    pkgs = ["graphbounce", "factors", "planner"]
    try:
        trees = subprocess.run(["git", "rev-parse", *(f"HEAD:{p}" for p in pkgs)], cwd=REPO, capture_output=True, text=True, check=True).stdout
        diff = subprocess.run(["git", "diff", "HEAD", "--", *pkgs], cwd=REPO, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return hashlib.sha1((trees + diff).encode()).hexdigest()[:12]


def zoo_maps() -> dict[str, Path]:
    """Map name -> YAML: the bundled room and real maps, plus willow and stata_basement from the repository when present."""
    out = {"room": default_map_path(), "depot": bundled_map_path("depot"), "warehouse": bundled_map_path("warehouse")}
    for name, rel in (("willow", "willow/willow-2010-02-18-0.10.yaml"), ("stata_basement", "stata_basement/stata_basement.yaml")):
        path = REPO / "maps" / rel
        if path.is_file():
            out[name] = path
    return out


def zoo_profiles(n_random: int) -> dict[str, RobotModel]:
    """The named profiles plus ``random-1`` .. ``random-N`` (fixed draws, the same robot for every seed)."""
    out = dict(PROFILES)
    for k in range(1, n_random + 1):
        out[f"random-{k}"] = replace(random_robot(k), name=f"random-{k}")
    return out


def make_job(version: str, profile: str, robot: RobotModel, map_name: str, map_path: Path, seed: int, methods: list[str],
             start: str = "none", smoother_set: dict[str, Any] | None = None) -> dict[str, Any]:
    """One (profile, map, seed) job for :func:`run_job`, keyed by the code version and everything that makes the run
    (``smoother_set``: SmootherConfig fields overriding the defaults, a what-if)."""
    meta = robot.to_meta()
    extra = ([start] if start != "none" else []) + ([smoother_set] if smoother_set else [])
    key = json.dumps([version, profile, map_name, seed, meta, asdict(TOUR), sorted(methods), *extra], sort_keys=True)
    return {"key": key, "profile": profile, "map": map_name, "map_path": str(map_path), "seed": seed, "robot": meta,
            "tour": asdict(TOUR), "methods": methods, "start_error": start, "smoother_set": dict(smoother_set or {})}


def read_cache(cache: Path) -> dict[str, dict[str, Any]]:
    """Finished jobs of the JSON-lines ``cache`` by key (creating its folder)."""
    cache.parent.mkdir(parents=True, exist_ok=True)
    done: dict[str, dict[str, Any]] = {}
    if cache.is_file():
        for line in cache.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[r["key"]] = r
    return done


def run_jobs(todo: list[dict[str, Any]], cache: Path, done: dict[str, dict[str, Any]], workers: int) -> float:
    """Run ``todo`` over ``workers`` processes, appending each result to ``cache`` and ``done``; wall time (s)."""
    t0 = time.perf_counter()
    with cache.open("a") as fh, ProcessPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(run_job, j) for j in todo]
        for i, f in enumerate(as_completed(futs), 1):
            r = f.result()
            done[r["key"]] = r
            fh.write(json.dumps(r) + "\n")
            fh.flush()
            msg = r.get("error") or " ".join(f"{m} {r['methods'][m].get('ratio', float('nan')):.2f}" for m in SCORED if m in r["methods"])
            print(f"[{i}/{len(todo)} {time.perf_counter() - t0:.0f}s] {r['profile']} {r['map']} seed {r['seed']}: {msg}", flush=True)
    return time.perf_counter() - t0


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Simulate one (profile, map, seed) and localize it with every method; the per-method scores."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize
    from graphbounce.sim.scenarios import run_scenario

    fields = dict(job["robot"])
    if fields.get("scale_error_limit") is None:  # JSON has no inf
        fields["scale_error_limit"] = math.inf
    robot = RobotModel(**fields)
    out: dict[str, Any] = {"key": job["key"], "profile": job["profile"], "map": job["map"], "seed": job["seed"], "methods": {}}
    t0 = time.perf_counter()
    try:
        run = run_scenario("bump-tour", job["seed"], map_path=job["map_path"], robot=robot, tour=TourConfig(**job["tour"]),
                           start_error=job.get("start_error", "none"))
    except Exception as exc:  # a tour that cannot be generated is reported, not fatal
        out["error"] = f"simulate: {type(exc).__name__}: {exc}"
        return out
    out["sim_s"] = time.perf_counter() - t0
    out["duration_s"] = run.duration
    out["true_contacts"] = len(run.meta["contacts"])
    out["length_m"] = float(run.meta["tour"]["length_m"])
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    for m in ("odom", *[m for m in job.get("methods", SCORED) if m != "odom"]):
        try:
            opts: dict[str, Any] = {"seed": job["seed"]}
            if job.get("smoother_set"):
                from graphbounce.smoother.config import SmootherConfig

                opts["smoother"] = replace(SmootherConfig(), **job["smoother_set"])
            est = localize(run, esdf, m, opts)
            ev = evaluate_estimate(est, run.ground_truth)
            out["methods"][m] = {
                "rmse": float(ev.stats["rmse"]),
                "heading_rmse": float(ev.heading["rmse"]),
                "nees": float(ev.nees["mean"]) if ev.nees else None,
                "detected": int(est.contacts_detected),
                "used": int(est.contacts_used),
                "runtime_s": float(est.runtime_s),
                "noise": _fitted_noise(est.extras or {}),
            }
        except Exception as exc:
            out["methods"][m] = {"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(limit=3)}
    dr = out["methods"].get("odom", {}).get("rmse")
    for m, r in out["methods"].items():
        if dr and "rmse" in r:
            r["ratio"] = r["rmse"] / dr
    return out


def _fitted_noise(extras: dict[str, Any]) -> dict[str, Any]:
    """The white noise an estimator fitted (its ``noise`` report) and its heading source, for the recovery table."""
    n = extras.get("noise", {})
    w = n.get("measured_white") or {}
    return {"odom_vel_sigma": n.get("odom_vel_sigma"), "odom_yaw_rate_sigma": n.get("odom_yaw_rate_sigma"),
            "measured_vel_sigma": w.get("vel_sigma"), "measured_yaw_rate_sigma": w.get("yaw_rate_sigma"),
            "gyro_density": (extras.get("heading_evidence") or {}).get("gyro_noise_measured"), "heading_source": extras.get("heading_source")}


def summarize(results: list[dict[str, Any]], profiles: list[str]) -> dict[str, Any]:
    """Per profile and method: runs, median / worst ratio, ANEES with its band, contacts."""
    from scipy.stats import chi2

    table: dict[str, Any] = {}
    for p in profiles:
        rs = [r for r in results if r["profile"] == p and "error" not in r]
        failed = [r for r in results if r["profile"] == p and "error" in r]
        row: dict[str, Any] = {"runs": len(rs), "failed_runs": len(failed), "methods": {}}
        if rs:
            row["dr_rmse_median_m"] = float(np.median([r["methods"]["odom"]["rmse"] for r in rs if "rmse" in r["methods"].get("odom", {})]))
            row["true_contacts"] = int(sum(r["true_contacts"] for r in rs))
        for m in [m for m in SCORED if any(m in r["methods"] for r in rs)]:
            ok = [r["methods"][m] for r in rs if "ratio" in r["methods"].get(m, {})]
            errs = [r["methods"][m]["error"] for r in rs if "error" in r["methods"].get(m, {})]
            cell: dict[str, Any] = {"runs": len(ok), "errors": len(errs)}
            if errs:
                cell["first_error"] = errs[0]
            if ok:
                ratios = np.array([x["ratio"] for x in ok])
                cell.update({
                    "median_ratio": float(np.median(ratios)),
                    "worst_ratio": float(ratios.max()),
                    "median_rmse_m": float(np.median([x["rmse"] for x in ok])),
                    "detected": int(sum(x["detected"] for x in ok)),
                    "used": int(sum(x["used"] for x in ok)),
                })
                nees = [x["nees"] for x in ok if x["nees"] is not None and math.isfinite(x["nees"])]
                if nees:
                    mm = len(nees)
                    lo, hi = chi2.ppf(0.025, 2 * mm) / mm, chi2.ppf(0.975, 2 * mm) / mm
                    anees = float(np.mean(nees))
                    cell.update({"anees": anees, "anees_band": [float(lo), float(hi)], "anees_in_band": bool(lo <= anees <= hi)})
            row["methods"][m] = cell
        table[p] = row
    return table


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def markdown(summary: dict[str, Any], meta: dict[str, Any], robots: dict[str, RobotModel]) -> str:
    """docs/zoo.md: the ratio table, the ANEES / contacts table, the robots and how it was run."""
    lines = [
        "# Robot zoo evaluation",
        "",
        f"**{meta['label']}**", "",
        f"Produced by `{meta['command']}` ({meta['date']}, code version {meta.get('code_version', '?')}). {meta['runs_ok']} runs "
        f"({meta['runs_failed']} failed to simulate) = {len(robots)} profiles x {len(meta['maps'])} maps "
        f"({', '.join(meta['maps'])}) x {meta['seeds']} seeds; bump tours of {TOUR.bumps} bumps and {TOUR.close_passes} close passes. "
        f"Contacts: the estimators' default (IMU detection). Wall time {meta['wall_s'] / 60:.1f} min with {meta['workers']} workers.",
        "",
        "Ratio = APE RMSE / dead-reckoning APE RMSE of the same run (evo conventions, no alignment), median and worst run. "
        "Targets (issue): batch and isam2 median <= 0.10 and worst <= 0.30, fixed-lag <= 0.15, pose-PF <= 0.45, EKF <= 0.80; "
        "a cell is marked ✗ where it misses its target.",
        "",
        "| profile | runs | DR RMSE (m) | " + " | ".join(f"{LABELS[m]} median / worst" for m in SCORED) + " |",
        "|---|---|---|" + "---|" * len(SCORED),
    ]
    for p, row in summary.items():
        cells = []
        for m in SCORED:
            c = row["methods"].get(m, {})
            if "median_ratio" not in c:
                cells.append("-")
                continue
            bad = c["median_ratio"] > TARGETS[m] or c["worst_ratio"] > WORST_TARGETS.get(m, math.inf)
            cells.append(f"{c['median_ratio']:.2f} / {c['worst_ratio']:.2f}{' ✗' if bad else ''}")
        lines.append(f"| {p} | {row['runs']} | {_fmt(row.get('dr_rmse_median_m'))} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "ANEES (position, 2 dof; mean over runs of each run's time-averaged NEES; band = 95 % for M runs, "
        "[chi2(0.025, 2M), chi2(0.975, 2M)] / M; ✓ inside) and contacts summed over the runs: true / detected / used.",
        "",
        "| profile | " + " | ".join(f"{LABELS[m]} ANEES" for m in SCORED) + " | contacts true | "
        + " | ".join(f"{LABELS[m]} det. / used" for m in SCORED) + " |",
        "|---|" + "---|" * (2 * len(SCORED) + 1),
    ]
    for p, row in summary.items():
        cells = []
        for m in SCORED:
            c = row["methods"].get(m, {})
            if "anees" in c:
                cells.append(f"{c['anees']:.2f} {'✓' if c['anees_in_band'] else '✗'}")
            else:
                cells.append("-")
        det = []
        for m in SCORED:
            c = row["methods"].get(m, {})
            det.append(f"{c['detected']} / {c['used']}" if "detected" in c else "-")
        lines.append(f"| {p} | " + " | ".join(cells) + f" | {row.get('true_contacts', '-')} | " + " | ".join(det) + " |")
    lines += ["", "## Robots", "", "| profile | radius m | drive | odom Hz | IMU Hz | heading | slip s (mode) | pulse ms | IMU noise m/s^2 | vibration | odom noise x | bumper |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p, r in robots.items():
        lines.append(f"| {p} | {r.radius:g} | {r.drive} | {r.odom_rate_hz:g} | {r.imu_rate_hz:g} | {r.heading_source} | {r.slip_window:g} ({r.slip_mode}) | "
                     f"{1000 * r.stop_time:.0f} | {r.imu_acc_noise:g} | {r.imu_vibration:g} | {r.odom_noise_scale:g} | {'yes' if r.bumper else 'no'} |")
    errs = [(p, m, c["first_error"]) for p, row in summary.items() for m, c in row["methods"].items() if c.get("errors")]
    if errs or any(row["failed_runs"] for row in summary.values()):
        lines += ["", "## Failures", ""]
        for p, row in summary.items():
            if row["failed_runs"]:
                lines.append(f"- {p}: {row['failed_runs']} run(s) could not be simulated")
        for p, m, e in errs:
            lines.append(f"- {p} / {LABELS[m]}: {summary[p]['methods'][m]['errors']} run(s) failed, first: `{e[:200]}`")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per profile and map (default 10)")
    ap.add_argument("--random", type=int, default=4, help="random profiles random-1..N besides the named ones (default 4)")
    ap.add_argument("--maps", default="room,depot,warehouse", help="comma-separated map names from: room, depot, warehouse, willow, stata_basement")
    ap.add_argument("--profiles", default=None, help="comma-separated subset of the profiles (default all)")
    ap.add_argument("--methods", default=",".join(SCORED), help=f"comma-separated estimators to score (default all: {','.join(SCORED)}); dead reckoning always runs")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (default 0): seeds first..first+seeds-1, e.g. held-out seeds")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out-dir", default=str(REPO / "docs"), help="where zoo.md and zoo.json go (default docs/)")
    ap.add_argument("--set", action="append", default=[], help="SmootherConfig field=value (python literal) for every run, a what-if")
    ap.add_argument("--cache", default=str(REPO / "out" / "zoo-cache.jsonl"), help="JSON-lines cache of finished runs (resumable)")
    ap.add_argument("--label", default="current estimators", help="what this evaluation measures (printed in zoo.md)")
    ap.add_argument("--start", choices=["as-recorded", "drawn"], default="as-recorded",
                    help="as-recorded: the reported start is the true start; drawn: the true start drawn from the reported initial_cov")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods or any(m not in SCORED for m in methods):
        print(f"eval_zoo: --methods {args.methods!r}: expected a comma-separated subset of {','.join(SCORED)}", file=sys.stderr)
        return 1
    if args.seeds < 1 or args.workers < 1 or args.random < 0 or args.first_seed < 0:
        print("eval_zoo: --seeds and --workers must be >= 1, --random >= 0", file=sys.stderr)
        return 1
    maps_all = zoo_maps()
    names = [m.strip() for m in args.maps.split(",") if m.strip()]
    bad = [m for m in names if m not in maps_all]
    if bad:
        print(f"eval_zoo: unknown map(s) {bad}; expected some of {sorted(maps_all)}", file=sys.stderr)
        return 1
    robots = zoo_profiles(args.random)
    if args.profiles:
        sel = [p.strip() for p in args.profiles.split(",")]
        missing = [p for p in sel if p not in robots]
        if missing:
            print(f"eval_zoo: unknown profile(s) {missing}; expected some of {sorted(robots)}", file=sys.stderr)
            return 1
        robots = {p: robots[p] for p in sel}
    smoother_set = {k.removeprefix("smoother."): ast.literal_eval(v) for k, v in (x.split("=", 1) for x in args.set)}
    version = code_version()
    jobs = []
    for p, r in robots.items():
        for mname in names:
            for s in range(args.first_seed, args.first_seed + args.seeds):
                jobs.append(make_job(version, p, r, mname, maps_all[mname], s, methods, "drawn" if args.start == "drawn" else "none",
                                     smoother_set))
    cache = Path(args.cache)
    done = read_cache(cache)
    todo = [j for j in jobs if j["key"] not in done]
    print(f"{len(jobs)} runs ({len(robots)} profiles x {len(names)} maps x {args.seeds} seeds); {len(jobs) - len(todo)} cached, {len(todo)} to run", flush=True)
    wall = run_jobs(todo, cache, done, args.workers)
    results = [done[j["key"]] for j in jobs]
    summary = summarize(results, list(robots))
    meta = {
        "command": shlex.join(["python", "scripts/eval_zoo.py", *(argv if argv is not None else sys.argv[1:])]),
        "label": args.label,
        "code_version": version,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "seeds": args.seeds,
        "first_seed": args.first_seed,
        "methods": methods,
        "start": args.start,
        "maps": names,
        "workers": args.workers,
        "wall_s": wall,
        "runs_ok": sum("error" not in r for r in results),
        "runs_failed": sum("error" in r for r in results),
        "tour": asdict(TOUR),
        "targets_median": TARGETS,
        "targets_worst": WORST_TARGETS,
    }
    from graphbounce.io.atomic import write_json, write_text

    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robots_meta = {p: r.to_meta() for p, r in robots.items()}
    write_json(out / "zoo.json", {"meta": meta, "robots": robots_meta, "summary": summary,
                                  "runs": [{k: v for k, v in r.items() if k != "key"} for r in results]})
    write_text(out / "zoo.md", markdown(summary, meta, robots))
    print(markdown(summary, meta, robots))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
