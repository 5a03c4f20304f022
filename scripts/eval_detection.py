"""Measure IMU contact detection against the simulator's true contacts (paper Sec. V-B).

Over seeds x drives x scenarios: precision, recall, onset timing error and force-direction error
(median, p95) at the default :class:`graphbounce.detection.DetectionConfig`, then the trade-off
when the threshold is raised (soft impacts are missed first, as the paper's PF missed its first
collision). Usage::

    python scripts/eval_detection.py [--seeds 20] [--scenarios paper-localization depot-tour] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from graphbounce.detection import DetectionConfig, detect_contacts
from graphbounce.run import Run
from graphbounce.sim.scenarios import run_scenario

MATCH_TOL = 0.1  # s between a detected onset and the true onset


def build_runs(seeds: list[int], drives: list[str], scenarios: list[str]) -> list[Run]:
    """Simulate every (scenario, drive, seed)."""
    return [run_scenario(sc, s, drive=d) for sc in scenarios for d in drives for s in seeds]  # type: ignore[arg-type]


def match_run(run: Run, config: DetectionConfig) -> dict[str, Any]:
    """Detect on one run and match to its true contacts (greedy in time, one-to-one, within MATCH_TOL).

    Returns:
        dict with n_true, n_det, n_match, timing errors (s, detected - true), direction errors (deg),
        and the impact speeds of missed true contacts (m/s).
    """
    det = detect_contacts(run.imu, config)
    truth = run.meta["contacts"]
    gt = run.ground_truth
    assert gt is not None
    used = np.zeros(len(det), dtype=bool)
    dt_err: list[float] = []
    ang_err: list[float] = []
    missed: list[float] = []
    for c in truth:
        cand = [i for i in range(len(det)) if not used[i] and abs(det.t[i] - c["t"]) <= MATCH_TOL]
        if not cand:
            missed.append(float(c["speed"]))
            continue
        i = min(cand, key=lambda j: abs(det.t[j] - c["t"]))
        used[i] = True
        dt_err.append(float(det.t[i] - c["t"]))
        th = float(np.interp(c["t"], gt.t, np.unwrap(gt.pose[:, 2])))
        co, si = math.cos(th), math.sin(th)
        nb = np.array([co * c["nx"] + si * c["ny"], -si * c["nx"] + co * c["ny"]])  # normal in base_link
        cosang = float(np.clip(nb @ det.direction[i], -1.0, 1.0))
        ang_err.append(math.degrees(math.acos(cosang)))
    return {"n_true": len(truth), "n_det": len(det), "n_match": int(used.sum()), "dt": dt_err, "ang": ang_err, "missed_speeds": missed}


def evaluate(runs: list[Run], config: DetectionConfig) -> dict[str, Any]:
    """Aggregate precision/recall/timing/direction over runs."""
    rs = [match_run(r, config) for r in runs]
    n_true = sum(r["n_true"] for r in rs)
    n_det = sum(r["n_det"] for r in rs)
    n_match = sum(r["n_match"] for r in rs)
    dt = np.abs(np.concatenate([r["dt"] for r in rs])) * 1e3 if n_match else np.zeros(1)
    ang = np.concatenate([r["ang"] for r in rs]) if n_match else np.zeros(1)
    missed = [s for r in rs for s in r["missed_speeds"]]
    return {
        "threshold": config.threshold,
        "runs": len(runs),
        "true_contacts": n_true,
        "detected": n_det,
        "matched": n_match,
        "precision": n_match / n_det if n_det else 1.0,
        "recall": n_match / n_true if n_true else 1.0,
        "timing_err_ms_median": float(np.median(dt)),
        "timing_err_ms_p95": float(np.percentile(dt, 95)),
        "direction_err_deg_median": float(np.median(ang)),
        "direction_err_deg_p95": float(np.percentile(ang, 95)),
        "missed_speed_max": float(max(missed)) if missed else None,
    }


def main(argv: list[str] | None = None) -> int:
    """Print the detection figures (and the threshold trade-off) over seeded simulated runs."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--drives", nargs="+", default=["omni", "diff"])
    ap.add_argument("--scenarios", nargs="+", default=["paper-localization", "depot-tour"])
    ap.add_argument("--thresholds", type=float, nargs="+", default=[2.0, 4.0, 8.0, 12.0, 16.0, 20.0, 25.0, 30.0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    runs = build_runs(list(range(args.seeds)), args.drives, args.scenarios)
    sim_s = time.perf_counter() - t0
    base = DetectionConfig()
    default = evaluate(runs, base)
    sweep = [evaluate(runs, replace(base, threshold=th)) for th in args.thresholds]
    out = {"default": default, "sweep": sweep, "scenarios": args.scenarios, "drives": args.drives, "seeds": args.seeds, "simulation_wall_s": sim_s}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    d = default
    print(f"{d['runs']} runs ({', '.join(args.scenarios)}; {', '.join(args.drives)}; {args.seeds} seeds), {d['true_contacts']} true contacts")
    print(f"default threshold {d['threshold']} m/s^2: precision {d['precision']:.4f}, recall {d['recall']:.4f}, "
          f"timing |err| median {d['timing_err_ms_median']:.1f} ms p95 {d['timing_err_ms_p95']:.1f} ms, "
          f"direction err median {d['direction_err_deg_median']:.2f} deg p95 {d['direction_err_deg_p95']:.2f} deg")
    print("threshold  precision  recall  dir_med  dir_p95  fastest_missed_m/s")
    for r in sweep:
        ms = "-" if r["missed_speed_max"] is None else f"{r['missed_speed_max']:.2f}"
        print(f"{r['threshold']:9.1f}  {r['precision']:9.4f}  {r['recall']:6.4f}  {r['direction_err_deg_median']:7.2f}  {r['direction_err_deg_p95']:7.2f}  {ms}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
