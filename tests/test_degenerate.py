"""Well-posed but ill-conditioned smoother systems: a stiff fused-gyro heading with a loosely known
yaw-rate bias (gtsam's Cholesky rejects it as "Indeterminate linear system"; QR solves it)."""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest

from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.linsolve import marginals, solve_linear

#: the crashing run's numbers: 137 keyframes of 1 s, a gyro of 9.5e-5 rad/sqrt(s) white density,
#: the bias prior 0.004 rad/s, the start heading 0.01 rad
N, Q, SB, S0, DT = 137, 9.5e-5, 0.004, 0.01, 1.0
UNIT = gtsam.noiseModel.Unit.Create(1)


def _heading_graph(n: int, q: float) -> gtsam.GaussianFactorGraph:
    """Headings yaw_0..yaw_n (keys 0..n) and a yaw-rate bias b (key n+1): priors on yaw_0 and b,
    between factors yaw_{k+1} - yaw_k - b dt = 0 with sigma q sqrt(dt)."""
    g = gtsam.GaussianFactorGraph()
    g.add(0, np.array([[1.0 / S0]]), np.zeros(1), UNIT)
    g.add(n + 1, np.array([[1.0 / SB]]), np.zeros(1), UNIT)
    w = 1.0 / (q * np.sqrt(DT))
    for k in range(n):
        g.add(k + 1, np.array([[w]]), k, np.array([[-w]]), n + 1, np.array([[-w * DT]]), np.zeros(1), UNIT)
    return g


def _last_yaw_var(n: int, q: float) -> float:
    """Exact marginal variance of yaw_n (rad^2): start, bias ramp over n dt, white noise."""
    return S0**2 + (SB * n * DT) ** 2 + n * q**2 * DT


def test_cholesky_rejects_the_heading_bias_system_and_the_qr_fallback_solves_it() -> None:
    g = _heading_graph(N, Q)
    with pytest.raises(RuntimeError, match="Indeterminate"):
        g.optimize()  # gtsam's own solve: what the smoother used before
    sol = solve_linear(g)
    assert np.allclose([sol.at(k)[0] for k in range(N + 2)], 0.0, atol=1e-9)
    vals = gtsam.Values()
    for k in range(N + 2):
        vals.insert(k, np.zeros(1))
    m = marginals(g, vals)
    assert float(np.asarray(m.marginalCovariance(N))[0, 0]) == pytest.approx(_last_yaw_var(N, Q), rel=1e-6)
    assert float(np.asarray(m.marginalCovariance(N + 1))[0, 0]) == pytest.approx(SB**2, rel=1e-6)
    # a well-conditioned system still goes through Cholesky, with the same answer
    g2 = _heading_graph(20, 3e-3)
    assert float(np.asarray(marginals(g2, vals).marginalCovariance(20))[0, 0]) == pytest.approx(_last_yaw_var(20, 3e-3), rel=1e-9)


def test_the_crashing_zoo_run_localizes() -> None:
    """random-6 on willow, seed 2 (the zoo's bump tour) without the standstill bias (the prior that
    hides the problem on this run; a robot that never stands still has none): iSAM2 raised
    "Indeterminate linear system" at keyframe 137; now it returns an estimate far better than dead
    reckoning."""
    from dataclasses import replace

    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    willow = Path(__file__).resolve().parents[1] / "maps" / "willow" / "willow-2010-02-18-0.10.yaml"
    run = run_scenario("bump-tour", 2, map_path=willow, robot=replace(random_robot(6), name="random-6"),
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0), start_error="none")
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    dr = evaluate_estimate(localize(run, esdf, "odom", {"seed": 2}), run.ground_truth).stats["rmse"]
    assert dr > 0.5
    for method in ("isam2", "fixed-lag"):  # iSAM2 factors with QR; the fixed-lag smoother falls back to it
        est = localize(run, esdf, method, {"seed": 2, "smoother": replace(SmootherConfig(), gyro_bias_standstill=False)})
        assert est.extras["heading_source"] == "wheels"
        assert est.extras["heading_evidence"]["gyro_noise_measured"] < 1.2e-4  # the stiff gyro heading
        rmse = evaluate_estimate(est, run.ground_truth).stats["rmse"]
        assert rmse / dr < 0.15, (method, rmse, dr)
