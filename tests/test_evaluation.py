"""Evaluation: evo's APE (translation part, no alignment), association, heading error, NEES, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from graphbounce.cli import main
from graphbounce.errors import RunError
from graphbounce.evaluation import associate, evaluate, evaluate_files
from graphbounce.io.tum import write_tum
from graphbounce.run import PoseSeries

T0 = 1.7e9


def _ref() -> PoseSeries:
    t = T0 + np.array([0.0, 1.0, 2.0, 3.0])
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 3.1], [3.0, 0.0, 0.5]])
    return PoseSeries(t=t, pose=pose)


def _est() -> tuple[np.ndarray, np.ndarray]:
    # est stamps: 0.004 (matches 0), 1.0 (matches 1), 2.02 (no match: 20 ms > 10 ms), 3.0 (matches 3)
    t = T0 + np.array([0.004, 1.0, 2.02, 3.0])
    # position errors 1 (dy), 2 (3-4-5 scaled: dx 1.2, dy 1.6), -, 2 (dx)
    pose = np.array([[0.0, 1.0, 0.1], [2.2, 1.6, 0.0], [9.0, 9.0, -3.1], [5.0, 0.0, 0.5]])
    return t, pose


def test_ape_hand_computed() -> None:
    t, pose = _est()
    res = evaluate(t, pose, _ref(), max_dt=0.01)
    s = res.stats
    # e = [1, 2, 2]: rmse sqrt(9/3), mean 5/3, median 2, population std sqrt(2/9), sse 9
    assert s["matched"] == 3
    assert s["rmse"] == pytest.approx(math.sqrt(3.0), abs=1e-12)
    assert s["mean"] == pytest.approx(5.0 / 3.0, abs=1e-12)
    assert s["median"] == pytest.approx(2.0, abs=1e-12)
    assert s["std"] == pytest.approx(math.sqrt(2.0 / 9.0), abs=1e-12)
    assert s["min"] == pytest.approx(1.0) and s["max"] == pytest.approx(2.0)
    assert s["sse"] == pytest.approx(9.0)
    np.testing.assert_allclose(res.heading_error, [0.1, 0.0, 0.0], atol=1e-12)
    # the unmatched pose (heading 3.1 vs -3.1 would wrap to 0.083 rad) is excluded
    assert res.nees is None


def test_heading_wraps_and_nees() -> None:
    ref = PoseSeries(t=T0 + np.arange(2.0), pose=np.array([[0.0, 0.0, 3.1], [0.0, 0.0, 0.0]]))
    est_pose = np.array([[0.3, 0.4, -3.1], [0.0, 1.0, 0.0]])
    cov = np.stack([np.diag([0.25, 0.25]), np.diag([1.0, 4.0])])
    res = evaluate(ref.t, est_pose, ref, cov=cov)
    assert res.heading_error[0] == pytest.approx(2 * math.pi - 6.2, abs=1e-9)
    # NEES: 0.25/0.25 = 1 ; 1/4 = 0.25 -> mean 0.625
    assert res.nees is not None and res.nees["mean"] == pytest.approx(0.625)


def test_association_follows_evo() -> None:
    ref_t = T0 + np.arange(0.0, 3.0, 1.0)  # 3 stamps
    est_t = T0 + np.arange(0.0, 3.0, 0.1)  # 30 stamps: est is longer, so each ref stamp picks its nearest est stamp
    ir, ie = associate(ref_t, est_t, 0.01)
    np.testing.assert_array_equal(ir, [0, 1, 2])
    np.testing.assert_array_equal(ie, [0, 10, 20])
    # equal lengths: iterate over the estimate; ties go to the first (earlier) stamp, duplicates allowed
    ir, ie = associate(np.array([0.0, 0.02]), np.array([0.01, 0.5]), max_dt=0.01)
    np.testing.assert_array_equal(ir, [0])
    np.testing.assert_array_equal(ie, [0])


def test_too_few_matches_raise() -> None:
    t, pose = _est()
    with pytest.raises(RunError, match="matched"):
        evaluate(t + 100.0, pose, _ref())
    with pytest.raises(RunError, match="matched"):
        evaluate(t, pose, _ref(), min_fraction=0.9)


def test_evaluate_cli_matches_hand_computed(tmp_path, capsys) -> None:
    t, pose = _est()
    ref = _ref()
    est_p = write_tum(tmp_path / "est.tum", t, pose)
    ref_p = write_tum(tmp_path / "ref.tum", ref.t, ref.pose)
    assert main(["evaluate", str(est_p), str(ref_p), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ape"]["matched"] == 3
    assert out["ape"]["rmse"] == pytest.approx(math.sqrt(3.0), abs=1e-6)
    assert out["ape"]["std"] == pytest.approx(math.sqrt(2.0 / 9.0), abs=1e-6)
    assert evaluate_files(str(est_p), str(ref_p)).stats["median"] == pytest.approx(2.0, abs=1e-6)
    assert main(["evaluate", str(est_p), str(ref_p)]) == 0
    assert "rmse" in capsys.readouterr().out
    # no overlap in time: exit 1 with a message
    write_tum(tmp_path / "late.tum", t + 50.0, pose)
    assert main(["evaluate", str(tmp_path / "late.tum"), str(ref_p)]) == 1
    assert "matched" in capsys.readouterr().err
