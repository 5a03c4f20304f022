"""Benchmark the filter baselines on the paper-localization run (medians of repeated runs).

Default: before vs after in one run, with real-time factors (run duration / wall time): the bag
read (``read_run`` of the run written as a ROS 2 mcap bag), PF(1000) and PF(300) (pose state) and
the EKF, the filters alone and end to end (``graphbounce localize`` in-process: bag read, ESDF,
contact detection, filter, TUM writing). "Before" is the code at :data:`BEFORE_COMMIT`, loaded with
``git show`` (``graphbounce/filters/pf.py``, ``graphbounce/io/bags/read.py``); the EKF is unchanged.

``--fresh`` measures what a user sees: ``python -m graphbounce localize RUN --method pf`` in a fresh
process (interpreter start and every import included; compiled bytecode cached outside the tree and
warmed by one unmeasured run, as an installed package has it, unless ``--no-bytecode``), medians of ``--repeat`` runs of the wall
clock and of the process's CPU time (user + system: on a shared, loaded machine the better
estimate of the quiet-machine wall time of this single-threaded command),
for this checkout and, with ``--before-tree DIR``, for another checkout of the code (e.g. the main
worktree), plus the import time of the command (``-X importtime``, the sum of the top-level
imports, wall clock) and the CPU time of a process that only imports the command's modules.

``--detail`` prints the older detailed table:
Reports, for the PF with 1000 and 10 000 particles (pose and position state) and for the EKF:
time per odometry step (prediction only: no contacts, no collisionless update), time per contact
update (measured alone: EKF Eq. 7 update; PF Eq. 2 weights + normalisation + systematic
resampling), the full filter (contacts and collisionless updates), the fixed costs (bag reading,
ESDF build), and
end-to-end ``graphbounce localize`` (bag reading, ESDF build, filter, TUM writing) on the run
written as a ROS 2 bag. Targets: PF(1000) end to end <= 3 s for the 108 s run, EKF <= 1 s.

    .venv/bin/python scripts/bench_filters.py [--repeat 5] [--seed 0] [--detail [--no-cli]]
    .venv/bin/python scripts/bench_filters.py --fresh [--before-tree /work/main] [--repeat 5]
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import subprocess
import sys
import tempfile
import time
from contextlib import redirect_stdout
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from graphbounce.run import Contacts

BEFORE_COMMIT = "0f66a94"  # main at the start of the PF/bag-read speed work
REPO = Path(__file__).resolve().parent.parent


def build_world(seed: int = 0, scenario: str = "paper-localization") -> tuple[Any, Any]:
    """(esdf, run) of the benchmark scenario."""
    from graphbounce.runner import scenario_world

    return scenario_world(scenario, seed)


def _median_time(fn: Callable[[], Any], repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def _contact_update_times(esdf: Any, run: Any, contacts: Contacts, n_particles: int, state: str, repeat: int) -> float:
    """Median time (s) of one PF contact update: Eq. 2 weights, normalisation, systematic resampling."""
    from graphbounce.filters.pf import PFConfig, contact_log_likelihood
    from graphbounce.filters.resampling import systematic_resample

    rng = np.random.default_rng(0)
    cfg = PFConfig(n_particles=n_particles, state=state)
    pts = np.array([[c["x"], c["y"]] for c in run.meta.get("contacts", [])] or [run.initial_pose[:2]], dtype=float)
    xy = pts[0] + 0.1 * rng.standard_normal((n_particles, 2))
    head = rng.normal(0.0, 0.05, n_particles)
    f = contacts.direction[:1] if len(contacts) else np.array([[1.0, 0.0]])

    def one() -> None:
        lw = contact_log_likelihood(esdf, xy, head, f, cfg)
        w = np.exp(lw - lw.max())
        w /= w.sum()
        systematic_resample(w, rng)

    return _median_time(one, max(repeat, 20))


def _ekf_update_time(esdf: Any, run: Any, repeat: int) -> float:
    """Median time (s) of one EKF contact update (Eq. 7a-7e) at the true contact points."""
    from graphbounce.filters.ekf import ekf_distance_update

    pts = [(c["x"], c["y"]) for c in run.meta.get("contacts", [])] or [tuple(run.initial_pose[:2])]

    def many() -> None:
        for _ in range(100):
            for x, y in pts:
                ekf_distance_update(esdf.query_scalar, x + 0.05, y - 0.03, 0.01, 0.0, 0.01, 0.03**2)

    return _median_time(many, repeat) / (100 * len(pts))


def bench(esdf: Any, run: Any, repeat: int = 5) -> list[dict[str, Any]]:
    """Timing rows for each filter configuration."""
    from graphbounce.contacts import resolve_contacts
    from graphbounce.filters.ekf import EKFConfig, localize_ekf
    from graphbounce.filters.pf import PFConfig, localize_pf

    contacts = resolve_contacts(run).contacts
    n_steps = len(run.odom) - 1
    none = Contacts.empty()
    rows = []
    t_pred = _median_time(lambda: localize_ekf(run, esdf, EKFConfig(collisionless=False), contacts=none), repeat)
    t_full = _median_time(lambda: localize_ekf(run, esdf, EKFConfig(), contacts=contacts), repeat)
    rows.append({"filter": "ekf", "steps": n_steps, "contacts": len(contacts), "per_step_us": 1e6 * t_pred / n_steps,
                 "per_contact_ms": 1e3 * _ekf_update_time(esdf, run, repeat), "filter_s": t_full})
    for n in (1000, 10000):
        for state in ("pose", "position"):
            cfg = PFConfig(n_particles=n, state=state)
            reps = repeat if n < 10000 else max(1, repeat // 2)
            t_pred = _median_time(lambda: localize_pf(run, esdf, replace(cfg, collisionless=False), np.random.default_rng(0), contacts=none), reps)
            t_full = _median_time(lambda: localize_pf(run, esdf, cfg, np.random.default_rng(0), contacts=contacts), reps)
            rows.append({"filter": f"pf-{state}-{n}", "steps": n_steps, "contacts": len(contacts), "per_step_us": 1e6 * t_pred / n_steps,
                         "per_contact_ms": 1e3 * _contact_update_times(esdf, run, contacts, n, state, repeat), "filter_s": t_full})
    return rows


def bench_io(run: Any, map_path: str, repeat: int = 3) -> dict[str, float]:
    """Median time (s) of the fixed costs of ``localize``: reading the bag, building the ESDF."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.io.bags import read_run, write_run

    with tempfile.TemporaryDirectory(prefix="bench_filters_io_") as d:
        bag = write_run(run, Path(d) / "run")
        t_read = _median_time(lambda: read_run(bag), repeat)
    t_esdf = _median_time(lambda: build_esdf(load_map(map_path), robot_radius=0.2), repeat)
    return {"read_run": t_read, "build_esdf": t_esdf}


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


def load_before(relpath: str, modname: str, commit: str = BEFORE_COMMIT) -> Any | None:
    """The module ``relpath`` as it was at ``commit`` (``git show``), or None without git/the commit."""
    try:
        src = subprocess.run(["git", "-C", str(REPO), "show", f"{commit}:{relpath}"], check=True,
                             capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False, prefix=modname) as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location(modname, f.name)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[modname] = mod
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def compare(seed: int, repeat: int) -> list[tuple[str, float | None, float]]:
    """(label, before s, after s) medians of ``repeat`` runs, on the paper-localization run."""
    from unittest import mock

    import graphbounce.commands.io_args as io_args
    import graphbounce.filters.pf as pf_new
    from graphbounce.cli import main as cli_main
    from graphbounce.contacts import resolve_contacts
    from graphbounce.filters.ekf import EKFConfig, localize_ekf
    from graphbounce.io.bags import read_run, write_run

    pf_old = load_before("graphbounce/filters/pf.py", "_pf_before")
    read_old = load_before("graphbounce/io/bags/read.py", "_bagread_before")
    esdf, run = build_world(seed)
    contacts = resolve_contacts(run).contacts
    rows: list[tuple[str, float | None, float]] = []
    with tempfile.TemporaryDirectory(prefix="bench_filters_") as d:
        bag = write_run(run, Path(d) / "run")
        rows.append(("bag read", _median_time(lambda: read_old.read_run(bag), repeat) if read_old else None,
                     _median_time(lambda: read_run(bag), repeat)))
        for n in (1000, 300):
            def pf(mod: Any) -> Callable[[], Any]:
                return lambda: mod.localize_pf(run, esdf, mod.PFConfig(n_particles=n), np.random.default_rng(0), contacts=contacts)
            rows.append((f"PF({n}) filter", _median_time(pf(pf_old), repeat) if pf_old else None, _median_time(pf(pf_new), repeat)))
        t_ekf = _median_time(lambda: localize_ekf(run, esdf, EKFConfig(), contacts=contacts), repeat)
        rows.append(("EKF filter", t_ekf, t_ekf))
        map_path = run.meta.get("map")
        for label, extra in (("PF(1000)", ["--method", "pf", "--particles", "1000"]), ("PF(300)", ["--method", "pf", "--particles", "300"]),
                             ("EKF", ["--method", "ekf"])):
            argv = ["localize", str(bag), "--map", map_path, *extra, "--out", str(Path(d) / "est.tum")]

            def call() -> None:
                with redirect_stdout(io.StringIO()):
                    if cli_main(argv) != 0:
                        raise RuntimeError(f"localize failed: {argv}")

            before = None
            if pf_old and read_old:
                with mock.patch.object(pf_new, "localize_pf", pf_old.localize_pf), mock.patch.object(io_args, "read_run", read_old.read_run):
                    before = _median_time(call, repeat)
            rows.append((f"{label} localize end to end", before, _median_time(call, repeat)))
    return rows


def _import_seconds(stderr: str) -> float:
    """Sum of the top-level cumulative import times (s) in ``python -X importtime`` output."""
    import re

    total = 0
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| ( *)\S", line)
        if m and len(m.group(2)) == 0:
            total += int(m.group(1))
    return total / 1e6


def _child_cpu() -> float:
    """CPU time (user + system, s) of the finished child processes so far."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def fresh(seed: int, repeat: int, trees: Sequence[tuple[str, Path]], bytecode: bool = True) -> None:
    """Print fresh-process ``localize --method pf`` (1000 particles) wall medians and import times per checkout
    (``bytecode``: with compiled bytecode cached, as an installed package has it; else as the environment says)."""
    import os

    _, run = build_world(seed)
    dur = float(run.duration)
    from graphbounce.io.bags import write_run

    with tempfile.TemporaryDirectory(prefix="bench_fresh_") as d:
        bag = write_run(run, Path(d) / "run")
        load = os.getloadavg()
        print(f"paper-localization seed {seed}: {dur:.1f} s run; fresh `python -m graphbounce localize RUN --method pf "
              f"--particles 1000`; bytecode {'cached' if bytecode else 'as the environment says'}; medians of {repeat}; load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} (2 cores)")
        print(f"{'checkout':40s} {'wall s':>7s} {'x real':>7s} {'CPU s':>7s} {'x real':>7s} {'imports s':>10s} {'import CPU s':>13s}")
        for label, tree in trees:
            env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
            if bytecode:
                # an installed package has compiled bytecode (pip compiles it); a source checkout run
                # with PYTHONDONTWRITEBYTECODE recompiles every module in every process. Cache it
                # outside the tree and warm it once, so that the figures are what a user's install sees.
                env.pop("PYTHONDONTWRITEBYTECODE", None)
                env["PYTHONPYCACHEPREFIX"] = str(Path(d) / f"pycache-{len(label)}-{abs(hash(str(tree)))}")
            map_path = str(tree / "graphbounce" / "data" / "maps" / Path(run.meta["map"]).name)
            argv = [sys.executable, "-m", "graphbounce", "localize", str(bag), "--map", map_path, "--method", "pf",
                    "--particles", "1000", "--out", str(Path(d) / "est.tum")]
            walls, cpus, imps, icpus = [], [], [], []
            if bytecode:
                subprocess.run(argv, env=env, cwd=d, check=True, capture_output=True)  # warm the bytecode cache
            imports_only = [sys.executable, "-c", "import graphbounce.cli, graphbounce.commands.localize"]
            for _ in range(repeat):
                c0 = _child_cpu()
                t0 = time.perf_counter()
                subprocess.run(argv, env=env, cwd=d, check=True, capture_output=True)
                walls.append(time.perf_counter() - t0)
                cpus.append(_child_cpu() - c0)
                res = subprocess.run([argv[0], "-X", "importtime", *argv[1:]], env=env, cwd=d, check=True, capture_output=True, text=True)
                imps.append(_import_seconds(res.stderr))
                c0 = _child_cpu()
                subprocess.run(imports_only, env=env, cwd=d, check=True, capture_output=True)
                icpus.append(_child_cpu() - c0)
            w, c = float(np.median(walls)), float(np.median(cpus))
            print(f"{label:40s} {w:7.3f} {dur / w:7.1f} {c:7.3f} {dur / c:7.1f} {float(np.median(imps)):10.3f} {float(np.median(icpus)):13.3f}")
        load = os.getloadavg()
        print(f"load average after: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")


def main(argv: Sequence[str] | None = None) -> int:
    """Print the benchmark table (medians)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--detail", action="store_true", help="the older detailed table instead of before/after")
    ap.add_argument("--no-cli", action="store_true")
    ap.add_argument("--fresh", action="store_true", help="fresh-process localize --method pf (imports included)")
    ap.add_argument("--before-tree", default=None, help="with --fresh: another checkout to compare (e.g. /work/main)")
    ap.add_argument("--no-bytecode", action="store_true", help="with --fresh: keep the environment's bytecode setting "
                    "(PYTHONDONTWRITEBYTECODE recompiles every module per process) instead of a warmed bytecode cache")
    args = ap.parse_args(argv)
    if args.fresh:
        trees = [("this checkout", REPO)]
        if args.before_tree:
            trees.insert(0, (f"before: {args.before_tree}", Path(args.before_tree).resolve()))
        fresh(args.seed, args.repeat, trees, bytecode=not args.no_bytecode)
        return 0
    if not args.detail:
        _, run = build_world(args.seed)
        dur = float(run.duration)
        rows = compare(args.seed, args.repeat)
        print(f"paper-localization seed {args.seed}: {dur:.1f} s run; medians of {args.repeat}; before = {BEFORE_COMMIT}")
        print(f"{'':34s} {'before s':>9s} {'x real':>7s} {'after s':>9s} {'x real':>7s}")
        for label, b, a in rows:
            bs = f"{b:9.3f} {dur / b:7.1f}" if b else f"{'n/a':>9s} {'':7s}"
            print(f"{label:34s} {bs} {a:9.3f} {dur / a:7.1f}")
        return 0
    esdf, run = build_world(args.seed)
    print(f"paper-localization seed {args.seed}: {run.duration:.1f} s, {len(run.odom)} odometry messages, {len(run.imu)} IMU samples")
    rows = bench(esdf, run, args.repeat)
    print(f"{'filter':18s} {'per step (us)':>14s} {'per contact (us)':>17s} {'filter total (s)':>17s}")
    for r in rows:
        print(f"{r['filter']:18s} {r['per_step_us']:14.1f} {1e3 * r['per_contact_ms']:17.1f} {r['filter_s']:17.3f}")
    if not args.no_cli:
        map_path = run.meta.get("map")
        e2e = bench_cli(run, map_path, max(1, args.repeat // 2))
        io_t = bench_io(run, map_path, max(1, args.repeat // 2))
        print(f"fixed costs of localize, median s: read_run {io_t['read_run']:.3f}, build_esdf {io_t['build_esdf']:.3f}")
        print("end-to-end graphbounce localize (bag read + ESDF + filter + TUM), median s:")
        for k, v in e2e.items():
            print(f"  {k:10s} {v:.3f}")
        print(f"targets: pf-1000 <= 3 s ({'met' if e2e['pf-1000'] <= 3 else 'NOT met'}), ekf <= 1 s ({'met' if e2e['ekf'] <= 1 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
