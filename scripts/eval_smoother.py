"""Monte Carlo evaluation of the collision-factor smoother on simulated runs.

For each seed: simulate the scenario, localize with each method, and compare against dead
reckoning: APE RMSE ratio, heading RMSE ratio, position NEES. Also the robustness run with 10 %
false contacts injected and 10 % of true contacts dropped.

Contacts: ``truth-noisy`` (the simulator's true contacts with 3 deg direction and 5 ms time noise,
a stand-in for the IMU detector's measured error), ``imu`` (the streaming detector inside the
smoother, when ``graphbounce.detection`` exists) or ``bumper``.

NEES: at every ground-truth stamp, e^T P^-1 e of the position (2 dof), averaged over seeds at
each stamp (ANEES); the 95 % band for M seeds is [chi2(0.025, 2M), chi2(0.975, 2M)] / M. We print
the time-averaged ANEES and the fraction of stamps inside the band.

Start: the simulator starts every run exactly at the reported initial pose while reporting its
``initial_cov`` (2 cm, 0.01 rad by default) as the start's uncertainty, so an estimator that
carries that uncertainty is over-cautious against the truth by construction (NEES biased low).
``--start drawn`` makes a run consistent with its own contract: the true start differs from the
reported one by a draw from initial_cov (``graphbounce.sim.scenarios.draw_start_error``, seeded per
seed), for every method and dead reckoning alike;
``--start as-recorded`` (default) uses the run as simulated.

Usage: ``python scripts/eval_smoother.py --seeds 20 --methods isam2,batch,fixed-lag [--start drawn]``
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import time

import numpy as np

from graphbounce.reproduce.smoother import (
    SIM_PROFILES,
    SeedResult,
    build_esdf_for,
    build_run,
    evaluate_seed,
    noisy_truth_contacts,
    scaled_config,
    summarize,
)
from graphbounce.run import Contacts
from graphbounce.sim.scenarios import draw_start_error
from graphbounce.smoother.config import SmootherConfig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scenario", default="paper-localization")
    ap.add_argument("--profile", default="default", choices=[*SIM_PROFILES, "random"], help="simulator variant")
    ap.add_argument("--robot", default=None, help="zoo robot instead of --profile: a graphbounce.sim.robots name or random-K")
    ap.add_argument("--ablate", action="store_true", help="without noise self-calibration, impact windows and gyro fusion")
    ap.add_argument("--methods", default="batch,isam2,fixed-lag")
    ap.add_argument("--contacts", default="truth-noisy", choices=["truth-noisy", "imu", "bumper", "auto"])
    ap.add_argument("--no-calibration", action="store_true")
    ap.add_argument("--noise-scale", type=float, default=1.0, help="scale contact sigmas and calibrated odometry noise")
    ap.add_argument("--odom-noise-scale", type=float, default=1.0, help="extra scale of the calibrated odometry noise")
    ap.add_argument("--robustness", action="store_true", help="also run with 10%% false + 10%% dropped contacts")
    ap.add_argument("--start", default="as-recorded", choices=["as-recorded", "drawn"],
                    help="as-recorded: the simulated run's start; drawn: the reported start drawn from its initial_cov")
    args = ap.parse_args(argv)
    cfg = scaled_config(SmootherConfig(calibration=not args.no_calibration), args.noise_scale, args.odom_noise_scale)
    if args.ablate:
        cfg = replace(cfg, noise_measure=False, noise_adapt=False, noise_fit=False, impact_window=0.0, heading_source="gyro")
    methods = args.methods.split(",")
    results: dict[str, list[SeedResult]] = {m: [] for m in methods}
    esdf = None
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        t0 = time.perf_counter()
        run = build_run(seed, args.scenario, args.profile, args.robot)
        if args.start == "drawn" and run.initial_pose is not None and run.initial_cov is not None:
            run = draw_start_error(run, np.random.default_rng(3000 + seed))
        esdf = build_esdf_for(run) if (esdf is None or args.profile == "random" or args.robot) else esdf
        rng = np.random.default_rng(1000 + seed)
        contacts: Contacts | str | None = noisy_truth_contacts(run, rng) if args.contacts == "truth-noisy" else args.contacts
        contacts = None if contacts == "auto" else contacts
        line = [f"seed {seed:3d} DR {0:.3f}"]
        for m in methods:
            r = evaluate_seed(run, esdf, m, cfg, contacts, args.robustness, np.random.default_rng(2000 + seed))
            results[m].append(r)
            line[0] = f"seed {seed:3d} DR {r.dr_rmse:.3f} m"
            rb = f" robust {r.robust_rmse:.3f}" if r.robust_rmse is not None else ""
            line.append(f"{m}: {r.rmse:.3f} m ({r.ratio:.2f}x) yaw {r.yaw_rmse / r.dr_yaw_rmse:.2f}x NEES {np.mean(r.nees):.2f}{rb} [{r.runtime_s:.2f}s]")
        print(" | ".join(line) + f"  ({time.perf_counter() - t0:.1f}s)", flush=True)
    for m in methods:
        s = summarize(results[m])
        print(f"{m}: " + ", ".join(f"{k}={np.round(v, 4) if not isinstance(v, tuple) else tuple(np.round(v, 3))}" for k, v in s.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
