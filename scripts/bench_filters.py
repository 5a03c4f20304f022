"""Benchmark the filter baselines on the paper-localization run (medians of repeated runs).

Reports, for the PF with 1000 and 10 000 particles (pose and position state) and for the EKF:
time per odometry step (prediction only: no contacts, no collisionless update), time per contact
update (the extra time with contacts, per contact, resampling included), the full filter, and
end-to-end ``graphbounce localize`` (bag reading, ESDF build, filter, TUM writing) on the run
written as a ROS 2 bag. Targets: PF(1000) end to end <= 3 s for the 108 s run, EKF <= 1 s.

    .venv/bin/python scripts/bench_filters.py [--repeat 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from contextlib import redirect_stdout
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from graphbounce.run import Contacts


def build_world(seed: int = 0, scenario: str = "paper-localization") -> tuple[Any, Any]:
    """(esdf, run) of the benchmark scenario."""
    from graphbounce.batch import scenario_world

    return scenario_world(scenario, seed)


def _median_time(fn: Callable[[], Any], repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def bench(esdf: Any, run: Any, repeat: int = 5) -> list[dict[str, Any]]:
    """Timing rows for each filter configuration."""
    from graphbounce.filters.common import get_contacts
    from graphbounce.filters.ekf import EKFConfig, localize_ekf
    from graphbounce.filters.pf import PFConfig, localize_pf

    contacts = get_contacts(run)
    n_steps = len(run.odom) - 1
    none = Contacts.empty()
    rows = []
    configs: list[tuple[str, Callable[[Contacts, bool], Any]]] = [
        ("ekf", lambda c, free: localize_ekf(run, esdf, EKFConfig(collisionless=free), contacts=c)),
    ]
    for n in (1000, 10000):
        for state in ("pose", "position"):
            cfg = PFConfig(n_particles=n, state=state)
            configs.append((f"pf-{state}-{n}", lambda c, free, cfg=cfg: localize_pf(run, esdf, replace(cfg, collisionless=free), np.random.default_rng(0), contacts=c)))
    for name, fn in configs:
        reps = repeat if "10000" not in name else max(1, repeat // 2)
        t_pred = _median_time(lambda: fn(none, False), reps)
        t_contacts = _median_time(lambda: fn(contacts, False), reps)
        t_full = _median_time(lambda: fn(contacts, True), reps)
        rows.append({
            "filter": name, "steps": n_steps, "contacts": len(contacts),
            "per_step_us": 1e6 * t_pred / n_steps,
            "per_contact_ms": 1e3 * max(t_contacts - t_pred, 0.0) / max(len(contacts), 1),
            "filter_s": t_full,
        })
    return rows


def bench_cli(run: Any, map_path: str, repeat: int = 3) -> dict[str, float]:
    """End-to-end ``graphbounce localize`` time (bag read + ESDF + filter + TUM) per method, medians (s)."""
    from graphbounce.cli import main
    from graphbounce.io.bags import write_run

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench_filters_") as d:
        bag = write_run(run, Path(d) / "run")
        for method, extra in (("odom", []), ("ekf", []), ("pf", ["--particles", "1000"]), ("pf", ["--particles", "10000"])):
            label = method if not extra else f"pf-{extra[1]}"
            argv = ["localize", str(bag), "--map", map_path, "--method", method, "--out", str(Path(d) / "est.tum"), *extra]

            def call() -> None:
                with redirect_stdout(io.StringIO()):
                    if main(argv) != 0:
                        raise RuntimeError(f"localize failed: {argv}")

            out[label] = _median_time(call, repeat if "10000" not in label else 1)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Print the benchmark table (medians)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-cli", action="store_true")
    args = ap.parse_args(argv)
    esdf, run = build_world(args.seed)
    print(f"paper-localization seed {args.seed}: {run.duration:.1f} s, {len(run.odom)} odometry messages, {len(run.imu)} IMU samples")
    rows = bench(esdf, run, args.repeat)
    print(f"{'filter':18s} {'per step (us)':>14s} {'per contact (ms)':>17s} {'filter total (s)':>17s}")
    for r in rows:
        print(f"{r['filter']:18s} {r['per_step_us']:14.1f} {r['per_contact_ms']:17.2f} {r['filter_s']:17.3f}")
    if not args.no_cli:
        map_path = run.meta.get("map")
        e2e = bench_cli(run, map_path, max(1, args.repeat // 2))
        print("end-to-end graphbounce localize (bag read + ESDF + filter + TUM), median s:")
        for k, v in e2e.items():
            print(f"  {k:10s} {v:.3f}")
        print(f"targets: pf-1000 <= 3 s ({'met' if e2e['pf-1000'] <= 3 else 'NOT met'}), ekf <= 1 s ({'met' if e2e['ekf'] <= 1 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
