"""Per-run diagnosis of the smoother on a robot-zoo run: where the error comes from.

For one (profile, map, seed) of ``scripts/eval_zoo.py``: simulate, localize with the given methods
and print, per true contact, the position error (estimate - truth, along and across the wall normal)
1 s before, at rest and 1 s after the contact, the heading error, which detected / used contact
matches it, the impact windows, the fitted calibration against the simulator's true odometry errors
and the fitted noise. Uses ground truth (a diagnosis tool, never an estimator input).

Usage:
    python scripts/diagnose_zoo.py PROFILE MAP SEED [--methods batch,isam2] [--set smoother.field=value ...]
        [--robot-set field=value ...] [--contacts truth|true-direction] [--random 24]
    python scripts/diagnose_zoo.py random-17,random-18 room,depot,warehouse 0 --sweep --random 24
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scripts.eval_zoo import TOUR, zoo_maps, zoo_profiles  # noqa: E402


def _interp_pose(t: np.ndarray, pose: np.ndarray, tq: float) -> np.ndarray:
    yaw = np.unwrap(pose[:, 2])
    return np.array([np.interp(tq, t, pose[:, 0]), np.interp(tq, t, pose[:, 1]), np.interp(tq, t, yaw)])


def _true_direction(run, quiet: bool = False):
    """The run's own contacts (bumper or IMU detector) at their detected times, each with the force direction of
    the nearest true contact: a what-if that separates the direction error from the rest."""
    from graphbounce.contacts import resolve_contacts, truth_contacts
    from graphbounce.run import Contacts

    det = resolve_contacts(run, "auto").contacts
    tru = truth_contacts(run)
    j = np.array([int(np.argmin(np.abs(tru.t - t))) for t in det.t], dtype=int)
    ang = np.arctan2(det.direction[:, 1], det.direction[:, 0]) - np.arctan2(tru.direction[j, 1], tru.direction[j, 0])
    err = np.degrees((ang + np.pi) % (2 * np.pi) - np.pi)
    if not quiet:
        print("detected direction error (deg)", np.round(err, 2).tolist())
    return Contacts(t=det.t, direction=tru.direction[j], magnitude=np.full(len(det), np.nan), source=det.source)


def sweep(profiles: list[str], maps: list[str], seed: int, n_random: int) -> None:
    """Batch RMSE per (profile, map) as drawn, with the true contact directions, and re-simulated with perfect
    odometry (no scale errors, no gyro bias) and true contacts; ratios to the as-drawn dead reckoning, medians."""
    from graphbounce.contacts import truth_contacts
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize
    from graphbounce.sim.scenarios import run_scenario

    zoo = zoo_profiles(n_random)
    rows = []
    for prof in profiles:
        for mp in maps:
            robot = zoo[prof]
            run = run_scenario("bump-tour", seed, map_path=zoo_maps()[mp], robot=robot, tour=TOUR)
            esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
            gt = run.ground_truth
            dr = evaluate_estimate(localize(run, esdf, "odom", {}), gt).stats["rmse"]
            as_is = evaluate_estimate(localize(run, esdf, "batch", {}), gt).stats["rmse"]
            true_dir = evaluate_estimate(localize(run, esdf, "batch", {"contacts": _true_direction(run, quiet=True)}), gt).stats["rmse"]
            perfect = replace(robot, wheel_scale_sigma=0.0, lateral_scale_sigma=0.0, yaw_scale_sigma=0.0, gyro_bias_sigma=0.0)
            run2 = run_scenario("bump-tour", seed, map_path=zoo_maps()[mp], robot=perfect, tour=TOUR)
            perf = evaluate_estimate(localize(run2, esdf, "batch", {"contacts": truth_contacts(run2)}), run2.ground_truth).stats["rmse"]
            rows.append((dr, as_is, true_dir, perf))
            print(f"{prof:12s} {mp:10s} DR {dr:.4f}  batch rmse as drawn {as_is:.4f} ({as_is / dr:.3f})  true directions "
                  f"{true_dir:.4f} ({true_dir / dr:.3f})  perfect odometry + true contacts {perf:.4f} ({perf / dr:.3f})", flush=True)
    r = np.array(rows)
    for i, name in ((1, "as drawn"), (2, "true directions"), (3, "perfect odometry + true contacts")):
        q = r[:, i] / r[:, 0]
        print(f"{name}: rmse median {np.median(r[:, i]):.4f}, ratio median {np.median(q):.3f}, worst {q.max():.3f}, runs > 0.30: {int((q > 0.3).sum())}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile")
    ap.add_argument("map")
    ap.add_argument("seed", type=int)
    ap.add_argument("--methods", default="batch,isam2")
    ap.add_argument("--random", type=int, default=8)
    ap.add_argument("--trace", nargs=2, type=float, default=None, help="print the error every 0.5 s between these run times (s)")
    ap.add_argument("--set", action="append", default=[], help="SmootherConfig field=value (python literal)")
    ap.add_argument("--robot-set", action="append", default=[], help="RobotModel field=value (python literal): a what-if robot")
    ap.add_argument("--contacts", default=None,
                    help="contact source (default: the estimators' own, IMU detection; 'truth' for a what-if; "
                         "'true-direction': the detected contacts' times with the true force directions)")
    ap.add_argument("--sweep", action="store_true",
                    help="PROFILE and MAP are comma lists: per run, batch as drawn / with true contact directions / with perfect "
                         "odometry and true contacts (the held-out decomposition)")
    a = ap.parse_args(argv)
    if a.sweep:
        sweep(a.profile.split(","), a.map.split(","), a.seed, a.random)
        return 0
    import ast

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize
    from graphbounce.sim.scenarios import run_scenario
    from graphbounce.smoother.config import SmootherConfig

    robot = zoo_profiles(a.random)[a.profile]
    rkw = {k: ast.literal_eval(v) for k, v in (x.split("=", 1) for x in a.robot_set)}
    if rkw:
        robot = replace(robot, **rkw)
    run = run_scenario("bump-tour", a.seed, map_path=zoo_maps()[a.map], robot=robot, tour=TOUR)
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    kw = {}
    for s in a.set:
        k, v = s.split("=", 1)
        kw[k.removeprefix("smoother.")] = ast.literal_eval(v)
    cfg = replace(SmootherConfig(), **kw) if kw else None
    gt = run.ground_truth
    print("robot", json.dumps(run.meta["robot"]))
    print("odometry_errors", {k: (np.round(v, 5).tolist() if not isinstance(v, float) else round(v, 5)) for k, v in run.meta["odometry_errors"].items()})
    print(f"duration {run.duration:.0f} s, true contacts {len(run.meta['contacts'])}")
    dr = localize(run, esdf, "odom", {})
    dr_rmse = evaluate_estimate(dr, gt).stats["rmse"]
    print(f"DR rmse {dr_rmse:.4f}")
    for m in a.methods.split(","):
        opts = {"smoother": cfg} if cfg else {}
        if a.contacts == "true-direction":
            opts["contacts"] = _true_direction(run)
        elif a.contacts:
            opts["contact_source"] = a.contacts
        est = localize(run, esdf, m, opts)
        ev = evaluate_estimate(est, gt)
        ex = est.extras
        print(f"\n== {m}: rmse {ev.stats['rmse']:.4f} ratio {ev.stats['rmse'] / dr_rmse:.3f} heading rmse {ev.heading['rmse']:.4f} "
              f"det/used {est.contacts_detected}/{est.contacts_used} heading_source {ex.get('heading_source')}")
        print("  calibration", np.round(ex.get("calibration") or [], 5).tolist(), " rejected", ex.get("contacts_rejected"))
        nz = ex.get("noise", {})
        print("  noise", {k: (round(v, 6) if isinstance(v, float) else v) for k, v in nz.items() if not isinstance(v, dict)})
        used_t = np.array([c["t"] for c in ex.get("contacts", [])])
        for c in run.meta["contacts"]:
            n = np.array([c["nx"], c["ny"]])
            row = []
            for tq in (c["t"] - 1.0, c["t_rest"], c["t_rest"] + 1.0, c["t_rest"] + 5.0):
                e = _interp_pose(est.t, est.pose, tq) - _interp_pose(gt.t, gt.pose, tq)
                e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
                row.append(f"{e[:2] @ n:+.3f}/{e[0] * -n[1] + e[1] * n[0]:+.3f}/{np.degrees(e[2]):+.2f}")
            du = used_t - c["t"] if len(used_t) else np.array([np.inf])
            j = int(np.argmin(np.abs(du)))
            win = [w for w in ex.get("impact_windows", []) if abs(w["t"] - c["t"]) < 1.0]
            w = f"win {win[0]['duration_s']:.2f}s rm {win[0]['removed_m']:.3f}" if win else "no win"
            print(f"  contact t={c['t'] - gt.t[0]:7.2f} speed {c['speed']:.2f} slip->rest {c['t_rest'] - c['t']:.3f}  "
                  f"err(n/t/deg) -1s {row[0]}  rest {row[1]}  +1s {row[2]}  +5s {row[3]}  used dt {du[j]:+.3f}  {w}")
        # error over time: worst second
        e = est.pose[:, :2] - np.column_stack([np.interp(est.t, gt.t, gt.pose[:, 0]), np.interp(est.t, gt.t, gt.pose[:, 1])])
        en = np.hypot(*e.T)
        k = int(np.argmax(en))
        if a.trace:
            for tq in np.arange(a.trace[0], a.trace[1], 0.5) + gt.t[0]:
                e = _interp_pose(est.t, est.pose, tq) - _interp_pose(gt.t, gt.pose, tq)
                d = _interp_pose(dr.t, dr.pose, tq) - _interp_pose(gt.t, gt.pose, tq)
                g = _interp_pose(gt.t, gt.pose, tq)
                print(f"    t={tq - gt.t[0]:6.1f} gt ({g[0]:.2f},{g[1]:.2f},{np.degrees(g[2]):.0f}) est err ({e[0]:+.3f},{e[1]:+.3f},{np.degrees(e[2]):+.2f}) DR err ({d[0]:+.3f},{d[1]:+.3f},{np.degrees(d[2]):+.2f})")
        print(f"  worst error {en[k]:.3f} m at t={est.t[k] - gt.t[0]:.1f}; error deciles", np.round(np.quantile(en, [0.1, 0.5, 0.9]), 4).tolist())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
