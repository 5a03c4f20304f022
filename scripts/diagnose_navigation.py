"""Re-run navigation Monte Carlo trials and print their timeline against ground truth.

For each (map, seed): every event of the loop (plans, contacts, misses, inflations, confirmations)
with the true position, the estimate, its error, its 1-sigma semi-major and the position NEES at
that moment; every detected contact beside the nearest true contact (stamp, true normal). Used to
diagnose failures (docs/navigation_failures.md).

    PYTHONPATH=. .venv/bin/python scripts/diagnose_navigation.py depot:16 willow:28
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np


def main(argv: Sequence[str] | None = None) -> int:
    """Run the named trials and print their timelines (one JSON summary line each at the end)."""
    from graphbounce.core.geometry import semi_major_sigma
    from graphbounce.reproduce.navigation import NavJob, nav_trial_job
    from graphbounce.nav import sim_robot

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
    from evaluate_navigation import MAPS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trials", nargs="+", metavar="MAP:SEED")
    ap.add_argument("--method", default="bounce")
    ap.add_argument("--robot", default=None)
    ap.add_argument("--quiet", action="store_true", help="only the summary line per trial")
    ap.add_argument("--max-duration", type=float, default=600.0, help="robot time limit per trial (s)")
    ap.add_argument("--trace", nargs=2, type=float, default=None, metavar=("T0", "T1"),
                    help="also print truth and estimate every 0.5 s between these robot times (s from the start)")
    args = ap.parse_args(argv)
    captured: list = []
    orig = sim_robot.navigate_sim

    def spy(*a, **k):  # keep the trial object for the timeline
        tr = orig(*a, **k)
        captured.append(tr)
        return tr

    sim_robot.navigate_sim = spy
    from graphbounce.nav import estimators as est_mod

    wrappers: list = []
    init0 = est_mod.ConsistentSmoother.__init__

    def init_spy(self, *a, **k):  # keep the estimator for its contact records
        init0(self, *a, **k)
        wrappers.append(self)

    est_mod.ConsistentSmoother.__init__ = init_spy
    summaries = []
    for spec in args.trials:
        m, s = spec.split(":")
        job = NavJob(str(MAPS[m]), m, int(s), args.method, robot=args.robot, max_duration=args.max_duration)
        captured.clear()
        wrappers.clear()
        row = nav_trial_job(job)
        tr = captured[-1]
        log = tr.outcome.log
        t = np.asarray(log.t)
        est = np.asarray(log.est).reshape(-1, 3)
        cov = np.asarray(log.cov).reshape(-1, 2, 2)

        def state(tq: float) -> str:
            i = int(np.clip(np.searchsorted(t, tq), 0, len(t) - 1))
            j = int(np.clip(np.searchsorted(tr.gt_t, tq), 0, len(tr.gt_t) - 1))
            g = tr.gt_pose[j]
            e = est[i, :2] - g[:2]
            c = cov[i]
            nees = float(e @ np.linalg.solve(c + np.eye(2) * 1e-12, e))
            return (f"true ({g[0]:6.2f},{g[1]:6.2f}) est ({est[i, 0]:6.2f},{est[i, 1]:6.2f}) err {np.hypot(*e):.3f} "
                    f"sig {semi_major_sigma(c):.3f} nees {nees:8.1f}")

        if not args.quiet:
            print(f"=== {m} seed {s}: {row['outcome']} ({row['loop_reason']}), final error {row['final_error_m']:.3f} m, "
                  f"start {np.round(row['start'], 2).tolist()} goal {np.round(row['goal'], 2).tolist()}")
            items = [(te, "EV  " + txt) for te, txt in log.events]
            tc = np.array([c["t"] for c in tr.true_contacts]) if tr.true_contacts else np.zeros(0)
            for td, dirn, mag, sig in log.detections:
                near = ""
                if tc.size:
                    k = int(np.argmin(np.abs(tc - td)))
                    c = tr.true_contacts[k]
                    near = f" | true contact dt {td - c['t']:+.2f}s at ({c['x']:.2f},{c['y']:.2f}) n ({c['nx']:.2f},{c['ny']:.2f})"
                items.append((td, f"DET dir ({dirn[0]:.2f},{dirn[1]:.2f}) sigma {sig:.3f} rad mag {mag:.1f}{near}"))
            detected = {int(np.argmin(np.abs(tc - d[0]))) for d in log.detections} if tc.size else set()
            for k, c in enumerate(tr.true_contacts):
                if k not in detected:
                    items.append((c["t"], f"UNDETECTED true contact at ({c['x']:.2f},{c['y']:.2f}) n ({c['nx']:.2f},{c['ny']:.2f}) speed {c['speed']:.2f}"))
            if wrappers:
                for si, sm in enumerate(wrappers[-1].smoothers):
                    _, kf_pose = sm.trajectory()  # brought up to date (fixed-lag keeps kf_est current only at its edges)
                    for rec in sm.contacts:
                        hy = "; ".join(f"({h.pose[0]:.2f},{h.pose[1]:.2f}) c {h.cost:.1f}" for h in rec.hypotheses)
                        pr = "" if rec.predicted is None else f"pred ({rec.predicted[0]:.2f},{rec.predicted[1]:.2f})"
                        kf = kf_pose[rec.k]
                        items.append((rec.t + 1e-3, f"HYP smoother {si} k {rec.k} {pr} final ({kf[0]:.2f},{kf[1]:.2f}) hyps {hy}"))
            if args.trace is not None:
                t0 = float(t[0])
                for tq in np.arange(t0 + args.trace[0], t0 + args.trace[1], 0.5):
                    items.append((float(tq), "TRACE"))
            for te, txt in sorted(items, key=lambda x: x[0]):
                print(f"{te:7.2f} {state(te)}  {txt}")
        summ = {k: row[k] for k in ("map", "seed", "outcome", "loop_reason", "final_error_m", "final_estimate_error_m", "final_uncertainty_m",
                                   "contacts", "missed_contacts", "inflations", "confirm_bumps", "duration_s", "wall_s") if k in row}
        summ["wall_s"] = row.get("wall_time_s")
        summaries.append(summ)
        print(json.dumps(summ), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
