"""Table I of the paper (absolute position error per method) on simulated runs: the pieces of ``scripts/reproduce_table1.py``.

:func:`build_methods` and :func:`build_jobs` make the :class:`~graphbounce.runner.ScenarioJob` list
for :func:`graphbounce.runner.run_batch`; :func:`build_table` reduces its rows to medians over seeds
(m, s), :func:`format_markdown` writes them beside the paper's numbers (:data:`PAPER`), :func:`plot`
draws one seed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graphbounce.runner import MethodSpec, ScenarioJob

PAPER = {  # Table I of the paper (m)
    "odom": (0.431, 0.391, 0.181, 0.000, 0.779),
    "pf-position": (0.150, 0.137, 0.063, 0.000, 0.308),
    "ekf": (0.272, 0.235, 0.137, 0.000, 0.573),
}
LABELS = {
    "odom": "Wheel odometry (dead reckoning)",
    "ekf": "Collision-EKF (paper, Eq. 5-7, with Fig. 3b)",
    "ekf-nofree": "Collision-EKF without the collisionless update",
    "ekf-pose": "Collision-EKF (ours: pose state, contact direction, slip removed)",
    "pf-position": "Collision-PF (paper: position state, resample every update)",
    "pf": "Collision-PF (ours: pose state, ESS resampling)",
    "batch": "Smoother, batch (GTSAM)",
    "isam2": "Smoother, iSAM2 (GTSAM)",
    "odom-trueheading": "Diagnostic: dead reckoning with the true heading",
    "ekf-trueheading": "Diagnostic: Collision-EKF with the true heading",
    "pf-position-trueheading": "Diagnostic: Collision-PF (paper) with the true heading",
}


def build_methods(particles: int = 1000, smoother: bool = True, diagnose: bool = True) -> tuple[MethodSpec, ...]:
    """The method columns: filters always; true-heading diagnostics (``diagnose``); batch and iSAM2 with ``smoother``."""
    from graphbounce.filters.ekf import EKFConfig
    from graphbounce.filters.pf import PFConfig

    # exactly the paper's filters: the wheel odometry as it is (heading_source "gyro" keeps the odometry heading; no IMU yaw-rate fusion)
    paper_ekf = EKFConfig(state="position", collisionless=True, sigma_free=0.01, slip_window=0.0, noise_calibration="profile", heading_source="gyro")
    paper_pf = PFConfig(n_particles=particles, state="position", resample="always", slip_window=0.0, noise_calibration="profile", sigma_d=0.05,
                        sigma_f=0.3, heading_source="gyro")
    specs = [
        MethodSpec("odom", "odom"),
        MethodSpec("ekf", "ekf", {"ekf": paper_ekf}),
        MethodSpec("ekf-nofree", "ekf", {"ekf": replace(paper_ekf, collisionless=False)}),
        MethodSpec("pf-position", "pf", {"pf": paper_pf}),
        MethodSpec("pf", "pf", {"pf": PFConfig(n_particles=particles)}),
        MethodSpec("ekf-pose", "ekf", {"ekf": EKFConfig()}),
    ]
    if diagnose:
        # diagnostics (use the true heading from ground truth): how much of the error is heading drift
        specs += [
            MethodSpec("odom-trueheading", "odom", true_heading=True),
            MethodSpec("ekf-trueheading", "ekf", {"ekf": paper_ekf}, true_heading=True),
            MethodSpec("pf-position-trueheading", "pf", {"pf": paper_pf}, true_heading=True),
        ]
    if smoother:
        specs += [MethodSpec("batch", "batch"), MethodSpec("isam2", "isam2")]
    return tuple(specs)


def build_jobs(seeds: Sequence[int], methods: Sequence[MethodSpec], scenario: str = "paper-localization", plot_seed: int | None = None) -> list[ScenarioJob]:
    """One :class:`ScenarioJob` per seed; error series and trajectories are kept for ``plot_seed``
    (every seed when None, so the plot can show the median seed)."""
    return [ScenarioJob(scenario, int(s), tuple(methods), series_every=5 if plot_seed is None or s == plot_seed else 0, name=f"{scenario}/{s}") for s in seeds]


def median_seed(rows: Sequence[dict[str, Any]]) -> int | None:
    """The seed whose dead-reckoning RMSE is nearest the median over seeds (a typical run to plot)."""
    odom = {r["seed"]: e["rmse"] for r in rows if r.get("ok") for e in r["results"] if e["label"] == "odom" and e.get("ok")}
    if not odom:
        return None
    med = float(np.median(list(odom.values())))
    return min(odom, key=lambda s: (abs(odom[s] - med), s))


def build_table(rows: Sequence[dict[str, Any]], methods: Sequence[MethodSpec]) -> dict[str, dict[str, Any]]:
    """Per method: medians over seeds of rmse/mean/std/min/max, ratio to dead reckoning, runtime, failures."""
    per: dict[str, dict[int, dict[str, Any]]] = {m.label: {} for m in methods}
    for r in rows:
        if not r.get("ok"):
            continue
        for e in r["results"]:
            if e.get("ok"):
                per.setdefault(e["label"], {})[r["seed"]] = e
    odom = per.get("odom", {})
    table: dict[str, dict[str, Any]] = {}
    for m in methods:
        es = per.get(m.label, {})
        if not es:
            table[m.label] = {"n": 0}
            continue
        seeds = sorted(es)
        col = {k: float(np.median([es[s][k] for s in seeds])) for k in ("rmse", "mean", "std", "min", "max", "runtime_s")}
        col["n"] = len(seeds)
        both = [s for s in seeds if s in odom and odom[s]["rmse"] > 0]
        if both:
            ratios = np.array([es[s]["rmse"] / odom[s]["rmse"] for s in both])
            col["ratio"] = float(np.median([es[s]["rmse"] for s in both]) / np.median([odom[s]["rmse"] for s in both]))
            col["median_ratio"] = float(np.median(ratios))
            col["worst_ratio"] = float(ratios.max())
            col["better_than_odom"] = int(np.sum(ratios < 1.0))
        own = per.get("odom-trueheading", {}) if m.label.endswith("-trueheading") else {}
        both_own = [s for s in seeds if s in own and own[s]["rmse"] > 0]
        if both_own and m.label != "odom-trueheading":
            col["ratio_own_dr"] = float(np.median([es[s]["rmse"] for s in both_own]) / np.median([own[s]["rmse"] for s in both_own]))
        nees = [es[s].get("nees_mean") for s in seeds if es[s].get("nees_mean") is not None]
        col["nees_mean"] = float(np.median(nees)) if nees else None
        h = [es[s].get("heading_rmse") for s in seeds if es[s].get("heading_rmse") is not None]
        col["heading_rmse_deg"] = float(np.degrees(np.median(h))) if h else float("nan")
        table[m.label] = col
    return table


def format_markdown(table: dict[str, dict[str, Any]], meta: dict[str, Any]) -> str:
    """Table I as Markdown, our medians beside the paper's figures."""
    lines = [
        f"## Table I reproduced: absolute position error (m), `{meta['scenario']}`, {meta['seeds']} seeds",
        "",
        f"Medians over seeds of each run's APE statistics (no alignment). Ratio = median RMSE / median dead-reckoning RMSE; "
        f"per-seed = median of the per-seed ratios (worst seed in brackets). {meta['particles']} particles. "
        f"Contacts: {meta['contact_source']}. Generated by `scripts/reproduce_table1.py` in {meta['wall_s']:.0f} s"
        + (f" (load average {meta['load_avg']:.1f} on {meta['cores']} cores: runtimes are under that load)." if 'load_avg' in meta else "."),
        "",
        "| Method | RMSE | Mean | STD | Min | Max | Ratio to DR | Per-seed ratio (worst) | Heading RMSE (deg) | Runtime (s) | Paper RMSE (ratio) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    p_odom = PAPER["odom"][0]
    for label, col in table.items():
        name = LABELS.get(label, label)
        if not col.get("n"):
            lines.append(f"| {name} | failed | | | | | | | | | |")
            continue
        paper = PAPER.get(label)
        ptxt = f"{paper[0]:.3f} ({paper[0] / p_odom:.2f})" if paper else "-"
        lines.append(
            f"| {name} | {col['rmse']:.3f} | {col['mean']:.3f} | {col['std']:.3f} | {col['min']:.3f} | {col['max']:.3f} | "
            f"{col.get('ratio', float('nan')):.2f} | {col.get('median_ratio', float('nan')):.2f} ({col.get('worst_ratio', float('nan')):.2f}) | "
            f"{col['heading_rmse_deg']:.2f} | {col['runtime_s']:.3f} | {ptxt} |"
        )
    own = {k: v["ratio_own_dr"] for k, v in table.items() if "ratio_own_dr" in v}
    if own:
        lines.append("")
        lines.append("Diagnostic rows use the ground-truth heading (odometry translation kept): ratio to dead reckoning *with the true heading*: "
                     + ", ".join(f"{LABELS.get(k, k)} {v:.2f}" for k, v in own.items()) + ".")
    lines.append("")
    return "\n".join(lines)


def plot(rows: Sequence[dict[str, Any]], seed: int, path: str | Path) -> Path | None:
    """Error over time per method for one seed, beside the trajectories (the paper's Fig. 6); PNG, or None
    when no successful row of ``seed`` carries its trajectories."""
    from graphbounce.viz.figures import plot_table1

    row = next((r for r in rows if r.get("ok") and r["seed"] == seed and "gt_traj" in r), None)
    return None if row is None else plot_table1(row, path)


def contact_source(rows: Sequence[dict[str, Any]]) -> str:
    srcs = sorted({str(e.get("contact_source")) for r in rows if r.get("ok") for e in r["results"] if e.get("ok") and e.get("contact_source")})
    names = {"imu": "detected from the IMU", "truth": "the simulator's true contacts (meta.json)", "bumper": "bumper topic"}
    return ", ".join(names.get(s, s) for s in srcs) or "none"
