"""Measure IMU contact detection against the simulator's true contacts (paper Sec. V-B).

Over seeds x drives x scenarios: precision, recall, onset timing error and force-direction error
(median, p95) at the default :class:`graphbounce.detection.DetectionConfig`, then the trade-off
when the threshold is raised (soft impacts are missed first, as the paper's PF missed its first
collision). With ``--zoo``: the same figures per robot profile of the simulator's zoo (named
profiles, ``random-K`` draws and hard variants of the default robot), on bump tours over maps x
seeds, with the detector's rejections and the noise and threshold it measured. Usage::

    python scripts/eval_detection.py [--seeds 20] [--scenarios paper-localization depot-tour] [--json]
    python scripts/eval_detection.py --zoo [--profiles default turtlebot3 ... random-0 hard-soft] \
        [--maps room depot] [--seeds 2] [--first-seed 2] [--markdown docs/detection_zoo.md]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import math
from typing import Any

import numpy as np

from graphbounce.contacts import CLOCK_META_KEY, resolve_contacts
from graphbounce.detection import DetectionConfig
from graphbounce.io.atomic import write_text
from graphbounce.reproduce.detection import MATCH_TOL, build_runs, evaluate, match_run
from graphbounce.run import Run
from graphbounce.sim import bundled_map_path, default_map_path
from graphbounce.sim.robots import PROFILES, RobotModel, random_robot
from graphbounce.sim.scenarios import TourConfig, run_scenario


#: hard variants of the default robot (one property pushed to the edge of the zoo's range)
HARD_VARIANTS: dict[str, dict[str, Any]] = {
    "hard-noisy": {"imu_acc_noise": 0.3, "imu_vibration": 1.0},
    "hard-noisiest": {"imu_acc_noise": 0.4, "imu_vibration": 1.0},
    "hard-soft": {"stop_time": 0.075},
    "hard-short": {"stop_time": 0.01},
    "hard-imu100": {"imu_rate_hz": 100.0},
    "hard-imu1000": {"imu_rate_hz": 1000.0},
    "hard-slip": {"slip_window": 0.2},
    "hard-r010": {"radius": 0.1},
    "hard-r035": {"radius": 0.35},
}
#: variants of the default robot with another impact shape, IMU stamps or IMU mount
SHAPE_VARIANTS: dict[str, dict[str, Any]] = {
    "shape-triangular": {"impact_shape": "triangular"},
    "shape-sawtooth": {"impact_shape": "sawtooth"},
    "shape-two-stage": {"impact_shape": "two-stage"},
    "shape-two-stage-soft": {"impact_shape": "two-stage", "stop_time": 0.075},
    "shape-spring-e0": {"impact_shape": "spring-damper", "restitution": 0.0},
    "shape-spring-e03": {"impact_shape": "spring-damper", "restitution": 0.3},
    "shape-spring-e03-soft": {"impact_shape": "spring-damper", "restitution": 0.3, "stop_time": 0.06},
    "shape-sawtooth-short": {"impact_shape": "sawtooth", "stop_time": 0.01},
    "imu-late-20ms": {"imu_time_offset": 0.02},
    "imu-early-20ms": {"imu_time_offset": -0.02},
    "imu-jitter": {"imu_stamp_jitter": 0.001},
    "imu-lever-0.1": {"imu_lever_x": 0.07, "imu_lever_y": -0.07},
}
HARD_VARIANTS.update(SHAPE_VARIANTS)
#: the variant draws (random_robot(K), K >= 9: impact shapes, IMU stamps and mount, topics, storage)
VARIANT_PROFILES = tuple(f"random-{k}" for k in range(9, 17))
ZOO_PROFILES = (*PROFILES, "random-0", "random-1", "random-2", "random-3", *HARD_VARIANTS, *VARIANT_PROFILES)
#: the zoo evaluation's bump tour (as scripts/eval_zoo.py)
ZOO_TOUR = TourConfig(bumps=6, close_passes=2, radius=5.0)


def zoo_robot(name: str) -> RobotModel:
    """A named profile, ``random-K`` (``random_robot(K)``) or a hard variant of the default robot."""
    if name in PROFILES:
        return PROFILES[name]
    if name.startswith("random-"):
        return replace(random_robot(int(name.split("-", 1)[1])), name=name)
    if name in HARD_VARIANTS:
        return replace(PROFILES["default"], name=name, **HARD_VARIANTS[name])
    raise SystemExit(f"eval_detection: unknown profile {name!r}; expected one of {', '.join(ZOO_PROFILES)}")


def zoo_map(name: str) -> str:
    """Map name (room = the paper room, or a bundled map) -> YAML path."""
    return str(default_map_path() if name == "room" else bundled_map_path(name))


def evaluate_resolved(runs: list[Run], config: DetectionConfig) -> dict[str, Any]:
    """Detection figures of the contacts the estimators get (:func:`graphbounce.contacts.resolve_contacts`,
    source imu: the IMU on the odometry's clock), matched one-to-one to the true contacts within
    ``MATCH_TOL`` s: precision, recall, onset error (ms; |median| and signed median), direction
    error (deg) and its ratio to the reported direction sigma (rms: 1 for honest sigmas), the
    detector's rejections, debounced crossings, and its largest noise and threshold (m/s^2)."""
    n_true = n_det = n_match = 0
    dts: list[float] = []
    angs: list[float] = []
    zs: list[float] = []
    missed: list[float] = []
    rejected: dict[str, int] = {}
    debounced = 0
    noise = thr = 0.0
    offsets: list[float] = []
    for run in runs:
        res = resolve_contacts(run, "imu", detection=config)
        det = res.contacts
        st = res.detector or {}
        for k, v in (st.get("rejected") or {}).items():
            rejected[k] = rejected.get(k, 0) + int(v)
        debounced += int(st.get("debounced", 0))
        noise, thr = max(noise, float(st.get("noise_max") or 0.0)), max(thr, float(st.get("threshold_max") or 0.0))
        offsets.append(float(st.get(CLOCK_META_KEY, 0.0)))
        m = match_run(run, config, det)
        dts += m["dt"]
        angs += m["ang"]
        missed += m["missed_speeds"]
        sig = det.direction_sigma if det.direction_sigma is not None else np.full(len(det), np.nan)
        zs += [math.radians(a) / sig[i] if sig[i] > 0 else math.nan for a, i in zip(m["ang"], m["idx"])]
        n_true, n_det, n_match = n_true + m["n_true"], n_det + m["n_det"], n_match + m["n_match"]
    dt = np.array(dts) * 1e3 if dts else np.zeros(1)
    ang = np.array(angs) if angs else np.zeros(1)
    z = np.array([v for v in zs if math.isfinite(v)]) if zs else np.zeros(1)
    return {
        "runs": len(runs), "true_contacts": n_true, "detected": n_det, "matched": n_match,
        "precision": n_match / n_det if n_det else 1.0, "recall": n_match / n_true if n_true else 1.0,
        "timing_err_ms_median": float(np.median(np.abs(dt))), "timing_bias_ms": float(np.median(dt)),
        "timing_err_ms_p95": float(np.percentile(np.abs(dt), 95)),
        "direction_err_deg_median": float(np.median(ang)), "direction_err_deg_p95": float(np.percentile(ang, 95)),
        "direction_z_rms": float(np.sqrt(np.mean(z * z))) if z.size else math.nan,
        "missed_speed_max": float(max(missed)) if missed else None,
        "rejected": rejected, "debounced": debounced, "noise_max": noise, "threshold_max": thr,
        "clock_offset_ms": [round(o * 1e3, 1) for o in offsets],
    }


def evaluate_zoo(profiles: list[str], maps: list[str], seeds: list[int], config: DetectionConfig) -> list[dict[str, Any]]:
    """Per profile: the :func:`evaluate` figures over bump tours (maps x seeds), plus the detector's
    rejections (counts per reason) and the largest noise and threshold it measured (m/s^2)."""
    rows = []
    for p in profiles:
        robot = zoo_robot(p)
        runs = []
        for m in maps:
            for s in seeds:
                try:
                    runs.append(run_scenario("bump-tour", s, map_path=zoo_map(m), robot=robot, tour=ZOO_TOUR))
                except Exception as exc:  # noqa: BLE001 - a tour that cannot be generated on a map is reported, not fatal
                    print(f"  {p} {m} seed {s}: not simulated ({type(exc).__name__}: {exc})")
        res = evaluate_resolved(runs, config)
        res.update(profile=p, imu_rate_hz=robot.imu_rate_hz, stop_time=robot.stop_time, imu_acc_noise=robot.imu_acc_noise,
                   imu_vibration=robot.imu_vibration, impact_shape=robot.impact_shape, restitution=robot.restitution,
                   imu_time_offset=robot.imu_time_offset)
        rows.append(res)
        print(f"{p:14s} true {res['true_contacts']:3d} detected {res['detected']:3d} precision {res['precision']:.3f} "
              f"recall {res['recall']:.3f} dir {res['direction_err_deg_median']:.1f}/{res['direction_err_deg_p95']:.1f} deg", flush=True)
    return rows


def zoo_markdown(rows: list[dict[str, Any]], maps: list[str], seeds: list[int]) -> str:
    """The per-profile table as Markdown."""
    out = [f"Bump tours ({ZOO_TOUR.bumps} bumps) on {', '.join(maps)} x seeds {', '.join(map(str, seeds))} per profile; "
           f"default `DetectionConfig`; a detection matches a true contact within {MATCH_TOL} s.", "",
           "| profile | shape | IMU Hz | pulse s | noise m/s^2 | vib | IMU offset ms (true / applied) | true | detected | precision | recall | "
           "onset err ms (med, signed med) | dir err deg (med/p95) | dir err / sigma (rms) | rejected | debounced | max threshold m/s^2 |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rej = sum(r["rejected"].values())
        shape = r["impact_shape"] + (f" e={r['restitution']:g}" if r["impact_shape"] == "spring-damper" else "")
        offs = r["clock_offset_ms"]
        applied = f"{min(offs):.1f}..{max(offs):.1f}" if offs and min(offs) != max(offs) else f"{offs[0] if offs else 0.0:.1f}"
        out.append(f"| {r['profile']} | {shape} | {r['imu_rate_hz']:g} | {r['stop_time']:g} | {r['imu_acc_noise']:g} | {r['imu_vibration']:g} | "
                   f"{r['imu_time_offset'] * 1e3:.1f} / {applied} | "
                   f"{r['true_contacts']} | {r['detected']} | {r['precision']:.3f} | {r['recall']:.3f} | {r['timing_err_ms_median']:.1f}, {r['timing_bias_ms']:+.1f} | "
                   f"{r['direction_err_deg_median']:.1f} / {r['direction_err_deg_p95']:.1f} | {r['direction_z_rms']:.2f} | {rej} | {r['debounced']} | {r['threshold_max']:.2f} |")
    n_true = sum(r["true_contacts"] for r in rows)
    n_det = sum(r["detected"] for r in rows)
    n_match = sum(r["matched"] for r in rows)
    out += ["", f"All profiles: {n_true} true contacts, {n_det} detected, {n_match} matched: precision "
            f"{n_match / max(n_det, 1):.3f}, recall {n_match / max(n_true, 1):.3f}; worst profile precision "
            f"{min(r['precision'] for r in rows):.3f}, recall {min(r['recall'] for r in rows):.3f}."]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print the detection figures (and the threshold trade-off) over seeded simulated runs."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--zoo", action="store_true", help="per robot profile of the zoo (bump tours) instead of the scenarios")
    ap.add_argument("--profiles", nargs="+", default=list(ZOO_PROFILES), help="zoo profiles (with --zoo)")
    ap.add_argument("--maps", nargs="+", default=["room", "depot"], help="maps of the bump tours (with --zoo)")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (seeds first-seed .. first-seed + seeds - 1)")
    ap.add_argument("--markdown", default=None, help="with --zoo: write the table to this Markdown file")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--drives", nargs="+", default=["omni", "diff"])
    ap.add_argument("--scenarios", nargs="+", default=["paper-localization", "depot-tour"])
    ap.add_argument("--thresholds", type=float, nargs="+", default=[2.0, 4.0, 8.0, 12.0, 16.0, 20.0, 25.0, 30.0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.zoo:
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        rows = evaluate_zoo(args.profiles, args.maps, seeds, DetectionConfig())
        md = zoo_markdown(rows, args.maps, seeds)
        if args.markdown:
            write_text(args.markdown, md)
        print(json.dumps(rows, indent=1) if args.json else md)
        return 0
    t0 = time.perf_counter()
    runs = build_runs(list(range(args.first_seed, args.first_seed + args.seeds)), args.drives, args.scenarios)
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
