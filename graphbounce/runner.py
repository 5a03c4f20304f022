"""The Dask job runner: many runs in parallel for ``graphbounce batch`` and the Monte Carlo scripts.

:func:`run_batch` maps a picklable job function over jobs on a dask cluster: a ``LocalCluster``
of worker *processes* on this machine by default (one per core, one thread each), or an existing
scheduler given by address (the same code then runs unchanged on a real cluster), or in-process
(``workers=0``, for debugging). A job that raises is reported as a row with ``ok: False`` and its
``error``; the others complete. Results come back in job order.

Job functions provided here (module-level, so workers can import them):

* :func:`localize_run_job` (:class:`RunJob`): read a recorded run, localize it, write its TUM,
  evaluate against ground truth when present -- what ``graphbounce batch`` runs.
* :func:`scenario_job` (:class:`ScenarioJob`): simulate a scenario with a seed, localize it with
  several methods, evaluate each -- what ``scripts/reproduce_table1.py`` runs.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from graphbounce.checks import robot_radius_for, run_problems
from graphbounce.core.esdf import ESDF, build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import ConfigError, GraphBounceError, RunError
from graphbounce.evaluation import evaluate_estimate, with_true_heading
from graphbounce.io.atomic import write_json, write_text
from graphbounce.io.bags import read_run
from graphbounce.io.tum import write_tum
from graphbounce.methods import localize
from graphbounce.run import Run
from graphbounce.sim import run_scenario

# --- running jobs -----------------------------------------------------------------------------------


def _safe_call(func: Callable[[Any], Any], job: Any) -> dict[str, Any]:
    t0 = time.perf_counter()
    try:
        out = func(job)
        row = dict(out) if isinstance(out, dict) else {"result": out}
        row.setdefault("ok", True)
        row.setdefault("error", None)
    except Exception as exc:  # a failing job must not stop the batch
        row = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        if not isinstance(exc, GraphBounceError):
            row["traceback"] = traceback.format_exc(limit=8)
    row["wall_s"] = time.perf_counter() - t0
    row.setdefault("job", _job_name(job))
    return row


def _job_name(job: Any) -> str:
    return str(getattr(job, "name", None) or job)


def run_batch(
    jobs: Sequence[Any],
    func: Callable[[Any], dict[str, Any]],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    desc: str = "batch",
) -> list[dict[str, Any]]:
    """Run ``func(job)`` for every job in parallel and return one row (dict) per job, in job order.

    Args:
        jobs: picklable job descriptions.
        func: a module-level function (picklable by reference) returning a dict per job.
        scheduler: address of an existing dask scheduler (e.g. ``tcp://host:8786``); None starts a
            LocalCluster of ``workers`` processes.
        workers: LocalCluster worker processes (default: CPU cores); 0 runs in-process, serially.
        progress: show a tqdm progress bar on stderr.
        desc: progress bar label.

    Returns:
        Rows with the job's own keys plus ``job``, ``ok``, ``error`` and ``wall_s``.

    Raises:
        ConfigError: bad worker count or an unreachable scheduler.
    """
    from tqdm import tqdm

    jobs = list(jobs)
    if workers is not None and workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {workers}")
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress, unit="job")
    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    if scheduler is None and workers == 0:
        for i, job in enumerate(jobs):
            rows[i] = _safe_call(func, job)
            bar.update(1)
        bar.close()
        return [r for r in rows if r is not None]
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect to the dask scheduler ({exc})") from exc
        else:
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=logging.ERROR
            )
            client = Client(cluster)
        try:
            futures = client.map(_safe_call, [func] * len(jobs), jobs, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                i = index[fut.key]
                try:
                    rows[i] = fut.result()
                except Exception as exc:  # worker died, unpicklable result, ...
                    rows[i] = {"job": _job_name(jobs[i]), "ok": False, "error": f"{type(exc).__name__}: {exc}", "wall_s": float("nan")}
                bar.update(1)
        finally:
            client.close()
    finally:
        bar.close()
        if cluster is not None:
            cluster.close()
    return [r for r in rows if r is not None]


# --- summaries --------------------------------------------------------------------------------------

SUMMARY_COLUMNS = (
    "job", "ok", "method", "poses", "keyframes", "contacts_detected", "contacts_used", "runtime_s",
    "rmse", "mean", "median", "std", "min", "max", "matched", "heading_rmse", "nees_mean", "out", "wall_s", "error",
)


def write_summary(rows: Sequence[dict[str, Any]], out_dir: str | Path, meta: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``summary.csv`` (one line per row, :data:`SUMMARY_COLUMNS` first) and ``summary.json`` atomically."""
    out = Path(out_dir)
    scalar_keys = list(SUMMARY_COLUMNS)
    for r in rows:
        for k, v in r.items():
            if k not in scalar_keys and (v is None or isinstance(v, (str, int, float, bool, np.generic))):
                scalar_keys.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=scalar_keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in scalar_keys})
    csv_path = write_text(out / "summary.csv", buf.getvalue())
    n_ok = sum(1 for r in rows if r.get("ok"))
    doc = {"runs": len(rows), "ok": n_ok, "failed": len(rows) - n_ok, **(meta or {}), "rows": [_jsonable(r) for r in rows]}
    json_path = write_json(out / "summary.json", doc)
    return csv_path, json_path


def _jsonable(r: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in r.items() if not isinstance(v, np.ndarray) or v.size <= 100000}


# --- job: localize one recorded run --------------------------------------------------------------------

_ESDF_CACHE: dict[tuple[str, float], ESDF] = {}


def cached_esdf(map_path: str, robot_radius: float) -> ESDF:
    """The ESDF of ``map_path`` for ``robot_radius``, built once per worker process."""
    key = (str(Path(map_path).resolve()), float(robot_radius))
    if key not in _ESDF_CACHE:
        _ESDF_CACHE[key] = build_esdf(load_map(map_path), robot_radius=robot_radius)
    return _ESDF_CACHE[key]


@dataclass(frozen=True)
class RunJob:
    """Localize one recorded run.

    Attributes:
        name: job name (unique; the TUM file is ``out_dir/<name>.tum``).
        run: bag path.
        map: map YAML path.
        method: localization method.
        out_dir: output folder.
        robot_radius: m; None: the radius the run's ``meta.json`` records, else ``default_radius``.
        default_radius: m, the profile's radius when neither the user nor the run names one.
        options: ``graphbounce.methods.LocalizeOptions`` fields (seed, pf_state, particles, contact_source).
        read: keyword arguments of ``graphbounce.io.bags.read_run`` (topics, initial_pose).
        max_dt: ground-truth association tolerance (s).
    """

    name: str
    run: str
    map: str
    method: str
    out_dir: str
    robot_radius: float | None = None
    options: dict[str, Any] = field(default_factory=dict)
    read: dict[str, Any] = field(default_factory=dict)
    max_dt: float = 0.01
    default_radius: float = 0.2


def localize_run_job(job: RunJob) -> dict[str, Any]:
    """Read, localize, write ``<out_dir>/<name>.tum`` and (with ground truth) evaluate one run; a summary row.

    The row's ``warnings`` are :func:`graphbounce.checks.run_problems` (start pose, map, initial pose);
    ``robot_radius`` / ``robot_radius_source`` say which radius inflated the map and where it came from.
    """
    run = read_run(job.run, **job.read)
    radius, source = robot_radius_for(run, job.robot_radius, job.default_radius)
    esdf = cached_esdf(job.map, radius)
    warnings = run_problems(job.map, esdf, run, job.read.get("initial_pose"), job.read.get("initialpose_topic", "/initialpose"))
    est = localize(run, esdf, job.method, job.options)
    out = write_tum(Path(job.out_dir) / f"{job.name}.tum", est.t, est.pose)
    row: dict[str, Any] = {
        "job": job.name, "run": job.run, "method": job.method, "poses": int(len(est.t)), "keyframes": int(est.keyframes),
        "contacts_detected": int(est.contacts_detected), "contacts_used": int(est.contacts_used),
        "runtime_s": float(est.runtime_s), "out": str(out), "warnings": warnings,
        "robot_radius": radius, "robot_radius_source": source,
    }
    if run.ground_truth is not None and len(run.ground_truth) > 0:
        res = evaluate_estimate(est, run.ground_truth, max_dt=job.max_dt)
        row.update({k: res.stats[k] for k in ("rmse", "mean", "median", "std", "min", "max", "matched")})
        row["heading_rmse"] = res.heading["rmse"]
        if res.nees is not None:
            row["nees_mean"] = res.nees["mean"]
    return row


# --- job: simulate a scenario and compare methods ---------------------------------------------------


@dataclass(frozen=True)
class MethodSpec:
    """One method column: a label, the method name and its :class:`~graphbounce.methods.LocalizeOptions` fields.

    ``true_heading`` (diagnostic, uses ground truth): localize the run with its odometry heading
    replaced by the true one (:func:`graphbounce.evaluation.with_true_heading`).
    """

    label: str
    method: str
    options: dict[str, Any] = field(default_factory=dict)
    true_heading: bool = False


@dataclass(frozen=True)
class ScenarioJob:
    """Simulate ``scenario`` with ``seed`` and localize it with each of ``methods``.

    Attributes:
        scenario: scenario name (:func:`graphbounce.sim.list_scenarios`).
        seed: simulation seed (each method's own seed is derived from it).
        methods: the method columns.
        series_every: keep every n-th matched error sample per method (0: none) for plots.
        name: job name (default ``<scenario>/<seed>``).
    """

    scenario: str
    seed: int
    methods: tuple[MethodSpec, ...]
    series_every: int = 0
    name: str = ""


def scenario_world(scenario: str, seed: int) -> tuple[ESDF, Run]:
    """(esdf, run) of a simulated scenario: :func:`graphbounce.sim.run_scenario` and the ESDF of its map.

    Raises:
        ConfigError: if the scenario is unknown.
    """
    run = run_scenario(scenario, seed)
    return cached_esdf(run.meta["map"], float(run.meta["robot_radius"])), run


def scenario_job(job: ScenarioJob) -> dict[str, Any]:
    """Simulate, localize with every method, evaluate; returns ``{"job", "seed", "results": [per-method dicts]}``.

    A method that fails is reported in its own entry (``ok: False``, ``error``); the others still run.
    """
    esdf, run = scenario_world(job.scenario, job.seed)
    oracle = None
    if run.ground_truth is None:
        raise RunError(f"scenario {job.scenario!r} seed {job.seed}: the run has no ground truth")
    results = []
    for spec in job.methods:
        opts = dict(spec.options)
        opts.setdefault("seed", job.seed)
        entry: dict[str, Any] = {"label": spec.label, "method": spec.method}
        try:
            if spec.true_heading and oracle is None:
                oracle = with_true_heading(run)
            est = localize(oracle if spec.true_heading else run, esdf, spec.method, opts)
            res = evaluate_estimate(est, run.ground_truth, max_dt=0.01)
            entry.update({k: res.stats[k] for k in ("rmse", "mean", "median", "std", "min", "max", "matched")})
            entry.update(ok=True, runtime_s=float(est.runtime_s), contacts_detected=int(est.contacts_detected),
                         contacts_used=int(est.contacts_used), heading_rmse=res.heading["rmse"],
                         nees_mean=None if res.nees is None else res.nees["mean"],
                         contact_source=est.extras.get("contact_source"))
            if job.series_every > 0:
                sl = slice(None, None, job.series_every)
                entry["series_t"] = (res.t[sl] - run.t0).tolist()
                entry["series_err"] = res.error[sl].tolist()
                entry["traj"] = est.pose[sl, :2].tolist()
        except Exception as exc:  # one method failing must not lose the others; a bug keeps its traceback
            entry.update(ok=False, error=f"{type(exc).__name__}: {exc}")
            if not isinstance(exc, GraphBounceError):
                entry["traceback"] = traceback.format_exc(limit=8)
        results.append(entry)
    row: dict[str, Any] = {"job": job.name or f"{job.scenario}/{job.seed}", "scenario": job.scenario, "seed": job.seed, "results": results}
    if job.series_every > 0:
        gt = run.ground_truth
        row["gt_traj"] = gt.pose[:: max(1, job.series_every), :2].tolist()
    return row


def jobs_to_dicts(jobs: Sequence[Any]) -> list[dict[str, Any]]:
    """Dataclass jobs as plain dicts (for summary metadata)."""
    return [asdict(j) for j in jobs]
