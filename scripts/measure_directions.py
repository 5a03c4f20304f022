"""Measure the IMU contact detector's force-direction error against what the detector knows.

For bump tours of ``scripts/eval_zoo.py`` (profiles x maps x seeds): every detected contact matched
to a true one (within 0.1 s), its direction error (detected minus true body-frame normal, at the
pulse-end stamp the smoother attaches the contact to, and at the pulse's peak), and the detector's
own predictors: the raw per-sample noise it measured, the lobe's sample count and vector sum, and
the white-noise model ``sigma_dir = sigma_a sqrt(n) / |S|`` (``ContactEvent.direction_sigma``);
the gyro's rotation from the peak to the pulse end (a direction measured during the pulse is in
the body frame of the pulse, not of the keyframe). Prints per-profile rms error, the rms of the
errors normalised by the predicted sigma (1 if the model is right), their correlation, and writes
one JSON line per contact with ``--out``. Reads ground truth (a measurement tool, not an estimator).
A run whose scenario cannot be generated (a ``GraphBounceError``) is counted and listed; any other
error stops the script with a non-zero exit, as does a sample without any contact.

Usage:
    python scripts/measure_directions.py [--profiles default,omni-large] [--maps room,depot] [--seeds 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graphbounce.errors import GraphBounceError  # noqa: E402
from graphbounce.io.atomic import write_text  # noqa: E402
from scripts.eval_zoo import TOUR, zoo_maps, zoo_profiles  # noqa: E402


def _yaw_at(t: np.ndarray, yaw: np.ndarray, tq: float) -> float:
    return float(np.interp(tq, t, np.unwrap(yaw)))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def measure_run(profile: str, robot, map_path: Path, seed: int) -> list[dict]:
    """One row per detected contact matched to a true one."""
    from graphbounce.detection import detect_events
    from graphbounce.sim.scenarios import run_scenario
    from graphbounce.smoother.timing import pulse_end_times

    run = run_scenario("bump-tour", seed, map_path=map_path, robot=robot, tour=TOUR)
    events, _ = detect_events(run.imu)
    gt = run.ground_truth
    true = run.meta["contacts"]
    tt = np.array([c["t"] for c in true])
    if not events or len(tt) == 0:
        return []
    ends = pulse_end_times(run.imu, np.array([e.t for e in events]), np.array([e.direction for e in events]))
    rows = []
    for ev, t_end in zip(events, ends):
        j = int(np.argmin(np.abs(tt - ev.t)))
        if abs(tt[j] - ev.t) > 0.1:
            continue
        c = true[j]
        a_map = math.atan2(c["ny"], c["nx"])
        a_det = math.atan2(ev.direction[1], ev.direction[0])
        yaw_end = _yaw_at(gt.t, gt.pose[:, 2], float(t_end))
        yaw_peak = _yaw_at(gt.t, gt.pose[:, 2], ev.t_peak)
        # gyro rotation from the peak to the pulse end (what an estimator could correct)
        sel = (run.imu.t > ev.t_peak) & (run.imu.t <= t_end)
        dt = float(np.median(np.diff(run.imu.t)))
        rot_gyro = float(run.imu.gyro[sel, 2].sum() * dt)
        speed = c["speed"]
        rows.append({
            "profile": profile, "seed": seed, "map": map_path.stem, "t": ev.t,
            "err_end": _wrap(a_det - (a_map - yaw_end)), "err_peak": _wrap(a_det - (a_map - yaw_peak)),
            "rot_peak_end": _wrap(yaw_end - yaw_peak), "rot_gyro": rot_gyro,
            "sigma_model": ev.direction_sigma, "n": ev.lobe_samples, "impulse": ev.impulse, "magnitude": ev.magnitude,
            "noise": ev.noise, "speed": speed,
            "true_raw_noise": robot.imu_acc_noise + robot.imu_vibration * speed,
            "pulse_s": ev.t_end - ev.t, "t_end_shift": float(t_end - ev.t),
        })
    return rows


def summarize(rows: list[dict]) -> None:
    """Per profile: contacts, rms error (deg) at the pulse end and at the peak, rms of error/sigma, corr."""
    print(f"{'profile':12s} {'n':>4s} {'rms_end':>8s} {'rms_peak':>8s} {'rms_rot':>8s} {'med_sig':>8s} {'z_end':>6s} {'z_peak':>6s} {'z_corr':>6s}")
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["profile"], []).append(r)
    by["ALL"] = rows
    for p, rr in by.items():
        e = np.array([r["err_end"] for r in rr])
        ep = np.array([r["err_peak"] for r in rr])
        rot = np.array([r["rot_peak_end"] for r in rr])
        s = np.array([r["sigma_model"] for r in rr])
        ok = np.isfinite(s) & (s > 0)
        z = e[ok] / s[ok]
        zp = ep[ok] / s[ok]
        zc = (ep[ok]) / s[ok]
        print(f"{p:12s} {len(rr):4d} {np.degrees(np.sqrt(np.mean(e**2))):8.3f} {np.degrees(np.sqrt(np.mean(ep**2))):8.3f} "
              f"{np.degrees(np.sqrt(np.mean(rot**2))):8.3f} {np.degrees(np.median(s)):8.3f} {np.sqrt(np.mean(z**2)):6.2f} "
              f"{np.sqrt(np.mean(zp**2)):6.2f} {np.sqrt(np.mean(zc**2)):6.2f}")
    e = np.abs(np.array([r["err_peak"] for r in rows]))
    s = np.array([r["sigma_model"] for r in rows])
    ok = np.isfinite(s) & (s > 0)
    print("corr(|err_peak|, sigma_model) =", round(float(np.corrcoef(e[ok], s[ok])[0, 1]), 3))
    # binned: predicted sigma quartiles -> measured rms
    q = np.quantile(s[ok], [0, 0.25, 0.5, 0.75, 1.0])
    for a, b in zip(q[:-1], q[1:]):
        m = ok & (s >= a) & (s <= b)
        print(f"  sigma_model {np.degrees(a):.3f}-{np.degrees(b):.3f} deg: n={int(m.sum())} measured rms {np.degrees(np.sqrt(np.mean(e[m] ** 2))):.3f} deg, "
              f"model rms {np.degrees(np.sqrt(np.mean(s[m] ** 2))):.3f} deg")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", default=None)
    ap.add_argument("--random", type=int, default=8)
    ap.add_argument("--maps", default="room,depot,warehouse")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--load", default=None, help="summarize rows from a previous --out file instead of simulating")
    a = ap.parse_args(argv)
    if a.load:
        summarize([json.loads(line) for line in Path(a.load).read_text().splitlines() if line.strip()])
        return 0
    profs = zoo_profiles(a.random)
    names = a.profiles.split(",") if a.profiles else [p for p in profs if p not in {f"random-{k}" for k in range(5, 9)}]
    maps = zoo_maps()
    rows: list[dict] = []
    failed: list[str] = []
    for p in names:
        for m in a.maps.split(","):
            for s in range(a.first_seed, a.first_seed + a.seeds):
                try:
                    rows.extend(measure_run(p, profs[p], Path(maps[m]), s))
                except GraphBounceError as exc:  # a tour the scenario cannot generate; any other error is a bug and stops the run
                    failed.append(f"{p} {m} {s}: {type(exc).__name__}: {exc}")
                    print(failed[-1], file=sys.stderr)
        print(f"{p}: {sum(r['profile'] == p for r in rows)} contacts", file=sys.stderr, flush=True)
    if a.out:
        write_text(Path(a.out), "".join(json.dumps(r) + "\n" for r in rows))
    runs = len(names) * len(a.maps.split(",")) * a.seeds
    print(f"runs: {runs - len(failed)} measured, {len(failed)} failed (scenario errors, listed on stderr)")
    if not rows:
        print("no contacts measured", file=sys.stderr)
        return 1
    summarize(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
