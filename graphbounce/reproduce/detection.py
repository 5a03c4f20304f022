"""IMU contact detection against the simulator's true contacts (paper Sec. V-B): the pieces of ``scripts/eval_detection.py``.

:func:`match_run` pairs one run's detections with its true contacts (``meta["contacts"]``);
:func:`evaluate` aggregates precision, recall, onset timing error (ms) and force-direction error (deg).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from graphbounce.detection import DetectionConfig, detect_contacts
from graphbounce.run import Contacts, Run
from graphbounce.sim.scenarios import run_scenario

MATCH_TOL = 0.1  # s between a detected onset and the true onset


def build_runs(seeds: list[int], drives: list[str], scenarios: list[str]) -> list[Run]:
    """Simulate every (scenario, drive, seed)."""
    return [run_scenario(sc, s, drive=d) for sc in scenarios for d in drives for s in seeds]  # type: ignore[arg-type]


def match_run(run: Run, config: DetectionConfig, contacts: Contacts | None = None) -> dict[str, Any]:
    """Detect on one run (or take ``contacts``) and match to its true contacts (greedy in time, one-to-one, within MATCH_TOL).

    Returns:
        dict with n_true, n_det, n_match, timing errors (s, detected - true), direction errors (deg),
        the index of the detection matched to each of them (``idx``), and the impact speeds of
        missed true contacts (m/s).
    """
    det = detect_contacts(run.imu, config) if contacts is None else contacts
    truth = run.meta["contacts"]
    gt = run.ground_truth
    assert gt is not None
    used = np.zeros(len(det), dtype=bool)
    dt_err: list[float] = []
    ang_err: list[float] = []
    missed: list[float] = []
    idx: list[int] = []
    for c in truth:
        cand = [i for i in range(len(det)) if not used[i] and abs(det.t[i] - c["t"]) <= MATCH_TOL]
        if not cand:
            missed.append(float(c["speed"]))
            continue
        i = min(cand, key=lambda j: abs(det.t[j] - c["t"]))
        used[i] = True
        idx.append(i)
        dt_err.append(float(det.t[i] - c["t"]))
        th = float(np.interp(c["t"], gt.t, np.unwrap(gt.pose[:, 2])))
        co, si = math.cos(th), math.sin(th)
        nb = np.array([co * c["nx"] + si * c["ny"], -si * c["nx"] + co * c["ny"]])  # normal in base_link
        cosang = float(np.clip(nb @ det.direction[i], -1.0, 1.0))
        ang_err.append(math.degrees(math.acos(cosang)))
    return {"n_true": len(truth), "n_det": len(det), "n_match": int(used.sum()), "dt": dt_err, "ang": ang_err, "idx": idx, "missed_speeds": missed}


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
