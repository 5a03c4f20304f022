"""``graphbounce localize`` end to end on a simulated paper-localization bag, every method: TUM and JSON read back."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from graphbounce.cli import main
from graphbounce.evaluation import evaluate
from graphbounce.io.bags import read_run
from graphbounce.io.tum import read_tum

METHODS = {
    "odom": [],
    "ekf": [],
    "pf": ["--particles", "300", "--pf-state", "position", "--seed", "2"],
    "batch": [],
    "isam2": [],
    "fixed-lag": [],
}


@pytest.fixture(scope="module")
def results(paper_run, tmp_path_factory) -> dict[str, tuple[dict, object]]:
    """``localize --json`` of every method on the session's simulated run, with the written TUM read back."""
    yaml, bag = paper_run
    d = tmp_path_factory.mktemp("localize")
    out: dict[str, tuple[dict, object]] = {}
    for method, extra in METHODS.items():
        tum = d / f"{method}.tum"
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = main(["localize", str(bag), "--map", str(yaml), "--method", method, "--out", str(tum), "--json", *extra])
        assert code == 0, method
        res = json.loads(buf.getvalue())
        assert res["out"] == str(tum)
        out[method] = (res, read_tum(tum))
    return out


@pytest.mark.parametrize("method", list(METHODS))
def test_localize_cli_writes_tum_and_json(paper_run, results, method) -> None:
    _, bag = paper_run
    run = read_run(bag)
    res, traj = results[method]
    assert res["method"] == method
    for key in ("poses", "keyframes", "contacts_detected", "contacts_used", "runtime_s", "ape"):
        assert key in res
    assert len(traj.t) == res["poses"] == len(run.odom)
    np.testing.assert_allclose(traj.t, run.odom.t, rtol=0, atol=1e-6)  # the run's own absolute stamps
    # the JSON's ape is the evaluation of the written trajectory against the bag's ground truth
    again = evaluate(traj.t, traj.pose, run.ground_truth)
    assert res["ape"]["rmse"] == pytest.approx(again.stats["rmse"], abs=1e-6)
    assert set(res["ape"]) >= {"rmse", "mean", "median", "std", "min", "max"}
    if method == "odom":
        assert res["contacts_used"] == 0 and res["keyframes"] == 0
        assert res["ape"]["min"] == pytest.approx(0.0, abs=1e-6)  # starts on the known start pose
    else:
        assert res["contacts_used"] == len(run.meta["contacts"]) == 7  # every true contact detected and used
    if method == "pf":
        assert res["pf_state"] == "position" and res["particles"] == 300
    if method in ("batch", "isam2", "fixed-lag"):
        assert res["keyframes"] > 20
        assert res["nees_mean"] > 0


def test_smoothers_beat_dead_reckoning_and_agree(results) -> None:
    """batch and isam2 solve the same graph (same answer); fixed-lag reports each pose before later contacts arrive."""
    rmse = {m: results[m][0]["ape"]["rmse"] for m in METHODS}
    for m in ("batch", "isam2", "fixed-lag"):
        assert rmse[m] < 0.6 * rmse["odom"], rmse
    # the EKF on this one run (good odometry: 0.11 m of drift) reaches 1.37 of dead reckoning with the
    # face-consistent contact update (0.78 with the sequential one); over paper-localization seeds the two
    # are level in accuracy and the sequential one is far less consistent
    # (tests/test_filters.py::test_pose_ekf_on_paper_localization_seeds)
    assert rmse["ekf"] < 1.5 * rmse["odom"], rmse
    assert rmse["batch"] < 0.4 * rmse["odom"], rmse
    assert rmse["isam2"] == pytest.approx(rmse["batch"], abs=0.002)
    assert rmse["fixed-lag"] > rmse["batch"] - 0.002  # less information per pose cannot do clearly better
    pose_b, pose_i = results["batch"][1].pose, results["isam2"][1].pose
    assert np.max(np.hypot(*(pose_b[:, :2] - pose_i[:, :2]).T)) < 0.03  # same trajectory, pose by pose (m)


def test_localize_cli_errors(paper_run, tmp_path, capsys) -> None:
    yaml, bag = paper_run
    assert main(["localize", str(tmp_path / "missing"), "--map", str(yaml), "--method", "ekf"]) == 1
    assert "missing" in capsys.readouterr().err
    assert main(["localize", str(bag), "--map", str(tmp_path / "nomap.yaml"), "--method", "ekf"]) == 1
    assert "nomap.yaml" in capsys.readouterr().err


def test_localize_cli_rrd(paper_run, tmp_path, capsys) -> None:
    yaml, bag = paper_run
    rrd = tmp_path / "pf.rrd"
    code = main(["localize", str(bag), "--map", str(yaml), "--method", "pf", "--particles", "200", "--rrd", str(rrd), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert json.loads(captured.out)["rrd"] == str(rrd)
    assert rrd.is_file() and rrd.stat().st_size > 1000
