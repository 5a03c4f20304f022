"""Benchmarks of the collision-factor smoother; prints medians.

1. ``e2e``: ``localize`` end to end on the paper-localization run written as a ROS 2 bag: bag
   reading + ESDF + smoothing (contacts from the IMU detector), median of ``--repeats``.
2. ``online``: per-keyframe update time (median, p95) of the online smoother around 1 k, 10 k and
   50 k keyframes on a long synthetic bump tour (``graphbounce.testing.bumps``), iSAM2 and
   fixed-lag; ``isam2-python`` is iSAM2 with the Python calibrated odometry factors (the "before" of
   the native ones). Each update = one keyframe (plus contact factors and extra iterations at contacts).
3. ``batch-hour``: batch smoothing of a 1-hour synthetic run.
4. ``staleness`` (not in the default parts): full iSAM2's native factors with the default re-issue
   check against a check at every keyframe and against the Python factors, on fixed synthetic tours.

Usage: ``python scripts/bench_smoother.py [--parts e2e,online,batch-hour,staleness] [--max-keyframes 50000]
[--modes fixed-lag,isam2,isam2-python]``. Every part prints the machine's load average (``os.getloadavg``)
beside its figures: timings under load are not quiet-machine timings.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from graphbounce.smoother.config import SmootherConfig


def _load() -> str:
    """The 1/5/15-minute load averages, e.g. "8.1 9.5 9.2" (2 cores here: above 2 the timings are loaded)."""
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def build_paper_bag(directory: Path, seed: int = 0) -> Path:
    """Simulate paper-localization and write it as a bag under ``directory``; returns the bag path."""
    from graphbounce.io.bags import write_run
    from graphbounce.sim.scenarios import run_scenario

    run = run_scenario("paper-localization", seed)
    out = directory / f"paper_{seed}"
    write_run(run, out)
    return out


def bench_e2e(repeats: int = 3) -> dict[str, Any]:
    """Median wall time of read_run + build_esdf + localize_run for isam2 and batch."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.io.bags import read_run
    from graphbounce.smoother.localize import localize_run

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as td:
        bag = build_paper_bag(Path(td))
        for method in ("isam2", "batch", "fixed-lag"):
            times, parts, cpus = [], [], []
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                run = read_run(bag)
                t1 = time.perf_counter()
                esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta.get("robot_radius", 0.2)))
                t2 = time.perf_counter()
                est = localize_run(run, esdf, method)
                t3 = time.perf_counter()
                cpus.append(time.process_time() - c0)
                times.append(t3 - t0)
                parts.append((t1 - t0, t2 - t1, t3 - t2))
            p = np.median(np.array(parts), axis=0)
            rt = float(run.odom.t[-1] - run.odom.t[0]) / float(np.median(times))
            rt_cpu = float(run.odom.t[-1] - run.odom.t[0]) / float(np.median(cpus))
            out[method] = {"x_real_time": rt, "x_real_time_cpu": rt_cpu, "total_s": float(np.median(times)), "read_s": float(p[0]), "esdf_s": float(p[1]), "localize_s": float(p[2]),
                           "keyframes": est.keyframes, "contacts_used": est.contacts_used, "contacts_detected": est.contacts_detected}
            print(f"e2e {method}: total {out[method]['total_s']:.2f} s = {rt:.0f}x real time ({rt_cpu:.0f}x by CPU time) (read {p[0]:.2f}, esdf {p[1]:.2f}, "
                  f"localize {p[2]:.2f}); load {_load()}; "
                  f"keyframes {est.keyframes}, contacts {est.contacts_used}/{est.contacts_detected}", flush=True)
    return out


def bench_online(max_keyframes: int, modes: list[str], config: SmootherConfig, time_limit: float) -> dict[str, Any]:
    """Per-update times around 1 k, 10 k, 50 k keyframes (windows of 200 updates)."""
    from graphbounce.smoother.online import OnlineSmoother
    from graphbounce.testing.bumps import synthetic_esdf, synthetic_run

    esdf = synthetic_esdf()
    cfg = replace(config, keyframe_dt=0.5)
    duration = max_keyframes * 0.55 + 60
    t0 = time.perf_counter()
    run = synthetic_run(esdf, seed=7, duration=duration, rate=10.0)
    print(f"online: synthetic stream {duration:.0f} s, {len(run.odom)} odometry messages, {len(run.bumper)} contacts "
          f"(built in {time.perf_counter() - t0:.1f} s)", flush=True)
    results: dict[str, Any] = {}
    marks = [m for m in (1000, 10000, 50000) if m <= max_keyframes]
    for mode in modes:
        sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode="isam2" if mode.startswith("isam2") else mode,
                            odometry_factor="python" if mode == "isam2-python" else "linear")
        ci = 0
        ct, cd = run.bumper.t, run.bumper.direction
        start = time.perf_counter()
        stopped = None
        call_ms: list[float] = []  # wall time of every call that made a keyframe (hypotheses, rescues included)
        for i in range(len(run.odom)):
            t = run.odom.t[i]
            while ci < len(ct) and ct[ci] <= t:
                n0 = sm.num_keyframes
                c0 = time.perf_counter()
                sm.add_contact(ct[ci], cd[ci])
                if sm.num_keyframes > n0:
                    call_ms.append((time.perf_counter() - c0) * 1e3)
                ci += 1
            n0 = sm.num_keyframes
            c0 = time.perf_counter()
            sm.add_odometry(t, run.odom.pose[i], run.odom.twist[i])
            if sm.num_keyframes > n0:
                call_ms.append((time.perf_counter() - c0) * 1e3)
            if sm.num_keyframes >= max_keyframes:
                break
            if time.perf_counter() - start > time_limit:
                stopped = sm.num_keyframes
                break
        ut = np.asarray(call_ms)
        res: dict[str, Any] = {"keyframes": sm.num_keyframes, "wall_s": time.perf_counter() - start, "stopped_at": stopped,
                               "rescues": len(sm.rescues), "rescue_s": float(np.sum(sm.rescues))}
        for m in marks:
            if len(ut) >= m:
                w = ut[max(0, m - 200) : m]
                res[m] = (float(np.median(w)), float(np.percentile(w, 95)))
        t1 = time.perf_counter()
        sm.current_position_cov()
        res["latest_cov_ms"] = (time.perf_counter() - t1) * 1e3
        results[mode] = res
        line = ", ".join(f"{m}: median {v[0]:.2f} ms p95 {v[1]:.2f} ms" for m, v in res.items() if isinstance(m, int))
        print(f"online {mode}: {line}; reached {res['keyframes']} keyframes in {res['wall_s']:.1f} s"
              + (" (time limit hit)" if stopped else "") + f"; latest marginal {res['latest_cov_ms']:.2f} ms; "
              f"rescues {res['rescues']} ({res['rescue_s']:.1f} s); load {_load()}", flush=True)
        big = max((m for m in marks if m in res and m > 1000), default=None)
        if 1000 in res and big is not None:
            print(f"online {mode} p95 ratio {big // 1000}k/1k = {res[big][1] / res[1000][1]:.2f}", flush=True)
    return results


def bench_batch_hour(config: SmootherConfig) -> dict[str, Any]:
    """Batch smoothing of a 1-hour synthetic run (50 Hz odometry)."""
    from graphbounce.smoother.localize import localize_run
    from graphbounce.testing.bumps import synthetic_esdf, synthetic_run

    esdf = synthetic_esdf()
    run = synthetic_run(esdf, seed=11, duration=3600.0, rate=50.0)
    t0, c0 = time.perf_counter(), time.process_time()
    est = localize_run(run, esdf, "batch", config, contacts="bumper")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    e = est.pose[:, :2] - run.ground_truth.pose[:, :2]
    rmse = float(np.sqrt(np.mean(np.sum(e**2, 1))))
    info = {k: v for k, v in est.extras["batch"].items() if k != "active"}
    rs = est.extras.get("calibration_restarts") or {}
    restarts = {k: rs[k] for k in ("starts", "taken", "returned") if k in rs}
    print(f"batch 1 h: {wall:.1f} s wall, {cpu:.1f} s CPU (load {_load()}), {est.keyframes} keyframes, {est.contacts_used} contacts, "
          f"APE RMSE {rmse:.4f} m, restarts {restarts}, info {info}", flush=True)
    return {"wall_s": wall, "cpu_s": cpu, "keyframes": est.keyframes, "contacts": est.contacts_used, "rmse": rmse}


def bench_staleness(seeds: list[int], duration: float = 600.0) -> dict[str, Any]:
    """The native factors' staleness: full iSAM2 with the default re-issue check (every
    ``NativeFactors.check_every`` keyframes and at contacts, 1 mm) against the same check at every
    keyframe, and against the Python factors (iSAM2 relinearizing them itself), on fixed synthetic
    bump tours: keyframe-trajectory differences and APE, re-issued counts, replay time."""
    from graphbounce.smoother.localize import replay
    from graphbounce.smoother.online import OnlineSmoother
    from graphbounce.testing.bumps import synthetic_esdf, synthetic_run

    esdf = synthetic_esdf()
    out: dict[str, Any] = {}
    for seed in seeds:
        run = synthetic_run(esdf, seed=seed, duration=duration, rate=20.0)
        res: dict[str, Any] = {}
        for name, kind, every in (("default", "linear", None), ("every", "linear", 1), ("python", "python", None)):
            sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, SmootherConfig(), mode="isam2", odometry_factor=kind)
            if every is not None:
                sm.native.check_every = every
            c0 = time.process_time()
            replay(run, sm, run.bumper)
            t, pose = sm.trajectory()
            gt = np.array([np.interp(t, run.ground_truth.t, run.ground_truth.pose[:, i]) for i in range(2)]).T
            res[name] = {"pose": pose, "cpu_s": time.process_time() - c0, "ape": float(np.sqrt(np.mean(np.sum((pose[:, :2] - gt) ** 2, 1)))),
                         "reissued": sm.native.odometry.reissued + sm.native.python.reissued}
        row: dict[str, Any] = {"keyframes": len(res["default"]["pose"]), "contacts": len(run.bumper)}
        for name in ("default", "every", "python"):
            row[name] = {k: v for k, v in res[name].items() if k != "pose"}
        for a, b in (("default", "every"), ("default", "python"), ("every", "python")):
            d = np.hypot(*(res[a]["pose"][:, :2] - res[b]["pose"][:, :2]).T)
            row[f"{a}-{b}"] = {"max_mm": float(d.max() * 1e3), "rms_mm": float(np.sqrt(np.mean(d**2)) * 1e3)}
        out[seed] = row
        print(f"staleness seed {seed} ({row['keyframes']} keyframes, {row['contacts']} contacts): "
              + "; ".join(f"{n} APE {row[n]['ape'] * 1e3:.2f} mm, {row[n]['reissued']} re-issued, {row[n]['cpu_s']:.1f} s CPU"
                          for n in ("default", "every", "python"))
              + "; differences " + ", ".join(f"{k} max {v['max_mm']:.3f} / rms {v['rms_mm']:.3f} mm" for k, v in row.items() if "-" in k)
              + f"; load {_load()}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--parts", default="e2e,online,batch-hour")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-keyframes", type=int, default=50000)
    ap.add_argument("--modes", default="fixed-lag,isam2")
    ap.add_argument("--time-limit", type=float, default=900.0, help="per online mode (s)")
    ap.add_argument("--no-calibration", action="store_true")
    ap.add_argument("--no-rescue", action="store_true", help="disable the iSAM2 batch rescue")
    ap.add_argument("--staleness-seeds", default="1,2,3", help="seeds of the staleness part's synthetic tours")
    ap.add_argument("--staleness-duration", type=float, default=600.0, help="length of each staleness tour (s)")
    args = ap.parse_args(argv)
    cfg = SmootherConfig(calibration=not args.no_calibration)
    if args.no_rescue:
        cfg = replace(cfg, rescue_cost=float("inf"))
    parts = args.parts.split(",")
    if "e2e" in parts:
        bench_e2e(args.repeats)
    if "online" in parts:
        bench_online(args.max_keyframes, args.modes.split(","), cfg, args.time_limit)
    if "batch-hour" in parts:
        bench_batch_hour(cfg)
    if "staleness" in parts:
        bench_staleness([int(v) for v in args.staleness_seeds.split(",")], args.staleness_duration)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
