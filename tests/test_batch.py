"""``graphbounce batch`` / :func:`graphbounce.runner.run_batch`: a two-worker local dask cluster, failing runs reported."""

from __future__ import annotations

import csv
import json

import pytest

from graphbounce.runner import MethodSpec, ScenarioJob, run_batch, scenario_job, write_summary
from graphbounce.cli import main
from graphbounce.io.tum import read_tum


def test_run_batch_serial_reports_failures(tmp_path) -> None:
    methods = (MethodSpec("odom", "odom"), MethodSpec("ekf", "ekf", {"contact_source": "truth"}))
    jobs = [ScenarioJob("paper-localization", 1, methods), ScenarioJob("no-such-scenario", 0, methods)]
    rows = run_batch(jobs, scenario_job, workers=0, progress=False)
    assert [r["ok"] for r in rows] == [True, False]
    assert "no-such-scenario" in rows[1]["error"]
    res = {e["label"]: e for e in rows[0]["results"]}
    assert res["ekf"]["ok"] and res["ekf"]["rmse"] < res["odom"]["rmse"]
    assert res["ekf"]["contacts_used"] == 7
    csv_p, json_p = write_summary(rows, tmp_path)
    doc = json.loads(json_p.read_text())
    assert doc["runs"] == 2 and doc["failed"] == 1


def test_batch_cli_two_worker_cluster_with_a_failing_run(paper_run, tmp_path, capsys) -> None:
    yaml, bag = paper_run
    bogus = tmp_path / "not_a_run"
    bogus.mkdir()
    out = tmp_path / "out"
    argv = ["batch", str(bag), str(bogus), str(bag), "--map", str(yaml), "--method", "ekf", "--out", str(out),
            "--workers", "2", "--contacts", "truth", "--no-progress", "--json"]
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 1  # one run failed
    res = json.loads(captured.out)
    assert res["runs"] == 3 and res["ok"] == 2 and res["failed"] == 1
    rows = {r["job"]: r for r in res["rows"]}
    assert not rows["not_a_run"]["ok"] and "not_a_run" in rows["not_a_run"]["error"]
    for name in ("run", "run_2"):
        r = rows[name]
        assert r["ok"] and r["contacts_used"] == 7
        traj = read_tum(out / f"{name}.tum")
        assert len(traj.t) == r["poses"]
        # dead reckoning on this run: 0.106 m; the face-consistent EKF's 0.158 m on it is checked in
        # tests/test_localize_cli.py (and over paper-localization seeds in tests/test_filters.py)
        assert 0.0 < r["rmse"] < 0.16
    assert rows["run"]["rmse"] == rows["run_2"]["rmse"]  # the same run twice, deterministic
    with open(out / "summary.csv") as f:
        table = list(csv.DictReader(f))
    assert [t["job"] for t in table] == ["run", "not_a_run", "run_2"]
    assert table[1]["ok"] == "False" and table[1]["error"]
    assert json.loads((out / "summary.json").read_text())["failed"] == 1


def test_reproduce_table1_builders_on_simulated_runs(tmp_path) -> None:
    from graphbounce.reproduce import table1 as mod

    methods = mod.build_methods(particles=200, smoother=False, diagnose=True)
    labels = [m.label for m in methods]
    assert labels[:5] == ["odom", "ekf", "ekf-nofree", "pf-position", "pf"] and "ekf-trueheading" in labels
    # true contacts: the table builders are under test here, not the detector
    keep = ("odom", "ekf", "pf", "odom-trueheading")
    methods = tuple(type(m)(m.label, m.method, {**m.options, "contact_source": "truth"}, m.true_heading) for m in methods if m.label in keep)
    jobs = mod.build_jobs([3, 4], methods, scenario="paper-localization")
    rows = run_batch(jobs, scenario_job, workers=0, progress=False)
    table = mod.build_table(rows, methods)
    assert table["odom"]["n"] == 2 and table["odom"]["ratio"] == pytest.approx(1.0)
    for label in ("ekf", "pf"):
        assert table[label]["ratio"] < 1.0, (label, table[label])
    assert table["odom-trueheading"]["rmse"] < table["odom"]["rmse"]
    assert mod.median_seed(rows) in (3, 4)
    md = mod.format_markdown(table, {"scenario": "paper-localization", "seeds": 2, "particles": 200, "wall_s": 1.0, "contact_source": "truth"})
    assert md.count("\n|") >= 2 + len(methods) and "| Wheel odometry" in md
    assert mod.plot(rows, 3, tmp_path / "t1.png").is_file()


def test_run_batch_on_an_existing_scheduler() -> None:
    """``--scheduler ADDRESS``: the same jobs on a cluster started elsewhere (here an in-process one)."""
    import logging

    from dask.distributed import LocalCluster

    jobs = [ScenarioJob("paper-localization", 2, (MethodSpec("odom", "odom"),)), ScenarioJob("no-such-scenario", 0, ())]
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        rows = run_batch(jobs, scenario_job, scheduler=cluster.scheduler_address, progress=False)
    assert [r["ok"] for r in rows] == [True, False]
    assert rows[0]["results"][0]["rmse"] > 0
