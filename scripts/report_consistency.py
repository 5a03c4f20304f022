"""Consistency report from two robot-zoo evaluations (``scripts/eval_zoo.py`` zoo.json, before and after).

Prints Markdown: per profile and smoother the ANEES (2-dof position NEES, time-averaged per run,
mean over runs) with its 95 % band before and after, the median per-run NEES (robust to single
failed runs), the median ratio to dead reckoning before and after (accuracy must not regress), and
the white-noise recovery table of the "after" evaluation: per profile the simulated white noise
(``SimConfig.odom_vel_noise``, ``odom_yaw_rate_noise`` and the IMU gyro's white density
``imu_gyro_noise / sqrt(imu_rate_hz)``) against what the estimator fitted or measured on runs of at
least ``--min-duration`` s, with the share of runs within 25 %.

Usage: ``python scripts/report_consistency.py BEFORE/zoo.json AFTER/zoo.json [--method batch] > docs/consistency-tables.md``
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from graphbounce.sim.robots import RobotModel

SMOOTHERS = ("batch", "isam2", "fixed-lag")


def _cell(summary: dict[str, Any], p: str, m: str) -> dict[str, Any]:
    return summary.get(p, {}).get("methods", {}).get(m, {})


def _median_nees(runs: list[dict[str, Any]], p: str, m: str) -> float:
    v = [r["methods"][m]["nees"] for r in runs if r["profile"] == p and "error" not in r
         and r["methods"].get(m, {}).get("nees") is not None and math.isfinite(r["methods"][m]["nees"])]
    return float(np.median(v)) if v else float("nan")


def anees_table(before: dict[str, Any], after: dict[str, Any]) -> str:
    """ANEES before -> after per profile and smoother, with band marks and per-run medians."""
    profiles = list(after["summary"])
    head = "| profile | " + " | ".join(f"{m} ANEES before → after | {m} median NEES before → after" for m in SMOOTHERS) + " |"
    lines = [head, "|---|" + "---|---|" * len(SMOOTHERS)]
    for p in profiles:
        cells = [p]
        for m in SMOOTHERS:
            b, a = _cell(before["summary"], p, m), _cell(after["summary"], p, m)

            def fmt(c: dict[str, Any]) -> str:
                return f"{c['anees']:.2f} {'✓' if c['anees_in_band'] else '✗'}" if "anees" in c else "-"

            cells.append(f"{fmt(b)} → {fmt(a)}")
            cells.append(f"{_median_nees(before['runs'], p, m):.2f} → {_median_nees(after['runs'], p, m):.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    band = next(iter(after["summary"].values()))["methods"].get("batch", {}).get("anees_band")
    inside = {m: (sum(_cell(before["summary"], p, m).get("anees_in_band", False) for p in profiles),
                  sum(_cell(after["summary"], p, m).get("anees_in_band", False) for p in profiles)) for m in SMOOTHERS}
    foot = f"\nBand (95 %, {after['summary'][profiles[0]]['runs']} runs per profile): {np.round(band, 2).tolist() if band else '-'}; " + \
        "; ".join(f"{m} in band {b}/{len(profiles)} → {a}/{len(profiles)}" for m, (b, a) in inside.items()) + "."
    return "\n".join(lines) + "\n" + foot


def accuracy_table(before: dict[str, Any], after: dict[str, Any]) -> str:
    """Median / worst ratio to dead reckoning before -> after."""
    lines = ["| profile | " + " | ".join(f"{m} median before → after | {m} worst before → after" for m in SMOOTHERS) + " |",
             "|---|" + "---|---|" * len(SMOOTHERS)]
    for p in after["summary"]:
        cells = [p]
        for m in SMOOTHERS:
            b, a = _cell(before["summary"], p, m), _cell(after["summary"], p, m)
            cells.append(f"{b.get('median_ratio', float('nan')):.3f} → {a.get('median_ratio', float('nan')):.3f}")
            cells.append(f"{b.get('worst_ratio', float('nan')):.2f} → {a.get('worst_ratio', float('nan')):.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _robot(meta: dict[str, Any]) -> RobotModel:
    f = dict(meta)
    if f.get("scale_error_limit") is None:
        f["scale_error_limit"] = math.inf
    return RobotModel(**f)


def noise_table(after: dict[str, Any], method: str, min_duration: float) -> str:
    """True vs fitted white noise per profile (median fitted/true over runs >= min_duration s, share within 25 %)."""
    lines = ["| profile | runs >= {:.0f} s | odom vel noise true (m/s) | fitted median (ratio) | within 25 % | odom yaw-rate noise true (rad/s) | measured median (ratio) | within 25 % | gyro white density true (rad/√s) | measured median (ratio) | within 25 % |".format(min_duration),
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for p, meta in after["robots"].items():
        sim = _robot(meta).sim_config()
        truth = {"odom_vel_sigma": sim.odom_vel_noise, "measured_yaw_rate_sigma": sim.odom_yaw_rate_noise,
                 "gyro_density": sim.imu_gyro_noise / math.sqrt(sim.imu_rate_hz)}
        runs = [r for r in after["runs"] if r["profile"] == p and "error" not in r and r.get("duration_s", 0) >= min_duration]
        cells = [p, str(len(runs))]
        for key, tv in truth.items():
            v = np.array([r["methods"].get(method, {}).get("noise", {}).get(key) for r in runs], dtype=float)
            v = v[np.isfinite(v)]
            if len(v) == 0:
                cells += [f"{tv:.4g}", "-", "-"]
                continue
            ratio = v / tv
            cells += [f"{tv:.4g}", f"{np.median(v):.4g} ({np.median(ratio):.2f})", f"{int(np.sum(np.abs(ratio - 1) <= 0.25))}/{len(v)}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--method", default="batch", help="whose fitted noise the recovery table shows (default batch)")
    ap.add_argument("--min-duration", type=float, default=100.0, help="runs at least this long (s) in the recovery table")
    args = ap.parse_args(argv)
    before = json.loads(args.before.read_text())
    after = json.loads(args.after.read_text())
    print(f"Before: `{before['meta']['command']}` ({before['meta']['date']}, code {before['meta']['code_version']}, {before['meta']['wall_s'] / 60:.1f} min).  ")
    print(f"After: `{after['meta']['command']}` ({after['meta']['date']}, code {after['meta']['code_version']}, {after['meta']['wall_s'] / 60:.1f} min).\n")
    print("### ANEES (position, 2 dof; expected value 2)\n")
    print(anees_table(before, after))
    print("\n### Accuracy (ratio to dead reckoning)\n")
    print(accuracy_table(before, after))
    print(f"\n### White-noise recovery ({args.method}, after)\n")
    print(noise_table(after, args.method, args.min_duration))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
