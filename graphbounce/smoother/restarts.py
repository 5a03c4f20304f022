"""Calibration restarts of a batch solution: leave a local minimum along the calibration's uncertain directions.

With odometry calibration the batch problem is not convex: the contact factors live on a
non-smooth ESDF (corners, faces, rasterised normals) and the calibration c = (forward scale,
lateral scale, yaw-rate scale, yaw-rate bias) moves every pose at once, along the track and in
heading. Which minimum Gauss-Newton reaches depends on where the incremental pass left the poses,
so a small change of any prior (a gyro bias measured at standstill within one sigma of the
previous prior mean, say) can tip the whole run into another minimum whose calibration is several
sigmas off. The test is the final cost: on the SAME graph (same factors, variance scales and
contacts) a lower error is the better solution.

:func:`calibration_restarts` re-solves the polished batch graph from starts displaced along each
calibration component by ``k`` times its posterior sigma (both signs): the calibration is moved
and every keyframe with it, as if the odometry between keyframes had been integrated with the
moved calibration (each keyframe ``X(k)`` composed with the difference of the two dead-reckoned
chains at ``k``), so the start carries the systematic along-track and heading shift the new
calibration implies while keeping the solution's own corrections. Each start is polished like
the batch solution (:func:`graphbounce.smoother.batch.optimize_linear`) and the lowest final
error wins; the original solution stays unless a start ends strictly lower.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from graphbounce.core.geometry import between, compose, wrap_angle
from graphbounce.smoother.batch import BatchResult, graph_error, linearize_own, optimize_linear
from graphbounce.smoother.graph import C, X, KeyframeGraph
from graphbounce.smoother.linsolve import marginals
from graphbounce.smoother.preintegration import corrected_delta


@dataclass(frozen=True)
class RestartReport:
    """What :func:`calibration_restarts` did.

    Attributes:
        starts: restarts solved; taken: whether one of them replaced the solution.
        error_before, error_after: the graph's final error before and after (gtsam units, 0.5 chi^2).
        calib_before, calib_after: the calibration estimate before and after (4,).
        sigma: posterior 1-sigma of the calibration components at the original solution (4,).
    """

    starts: int
    taken: bool
    error_before: float
    error_after: float
    calib_before: list[float]
    calib_after: list[float]
    sigma: list[float]

    def summary(self) -> dict[str, object]:
        """Plain-dict copy for ``--json``."""
        return {"starts": self.starts, "taken": self.taken, "error_before": self.error_before, "error_after": self.error_after,
                "calib_before": self.calib_before, "calib_after": self.calib_after, "sigma": self.sigma}


def shifted_start(kg: KeyframeGraph, values: gtsam.Values, calib: np.ndarray, moved: np.ndarray, first: int = 0) -> gtsam.Values:
    """``values`` with the calibration ``calib`` (4,) replaced by ``moved`` and every keyframe moved with it:
    ``X'(k) = X(k) * (D_calib(k)^-1 * D_moved(k))``, where ``D_c(k)`` is the chain of the calibrated
    odometry increments from keyframe ``first`` to ``k`` (``X'(first) = X(first)``; only the keyframes
    from ``first`` on are read and returned: a fixed-lag window)."""
    bw = kg.betweens[first : kg.num_keyframes - 1]
    delta = np.array([b.delta for b in bw]).reshape(-1, 3)
    jac = np.array([b.jac for b in bw]).reshape(-1, 3, calib.size)
    d_old = _chain(corrected_delta(delta, jac, calib))  # corrected_delta works on (N, 3) rows too
    d_new = _chain(corrected_delta(delta, jac, moved))
    poses = np.array([[p.x(), p.y(), p.theta()] for p in (values.atPose2(X(k)) for k in range(first, kg.num_keyframes))])
    shifted = compose(poses, between(d_old, d_new))
    out = gtsam.Values()
    for k, p in zip(range(first, kg.num_keyframes), shifted):
        out.insert(X(k), gtsam.Pose2(float(p[0]), float(p[1]), float(p[2])))
    out.insert(C(0), np.asarray(moved, float))
    return out


def _chain(steps: np.ndarray) -> np.ndarray:
    """(N+1, 3) poses of the chain of relative poses ``steps`` (N, 3) from the identity: row ``k``
    is ``steps[0] * ... * steps[k-1]`` (:func:`~graphbounce.core.geometry.compose`, vectorised)."""
    yaw = np.concatenate([[0.0], np.cumsum(steps[:, 2])])
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    dx = c * steps[:, 0] - s * steps[:, 1]
    dy = s * steps[:, 0] + c * steps[:, 1]
    return np.column_stack([np.concatenate([[0.0], np.cumsum(dx)]), np.concatenate([[0.0], np.cumsum(dy)]), wrap_angle(yaw)])


def calibration_restarts(kg: KeyframeGraph, res: BatchResult, k_sigma: float, window: tuple[int, int] | None = None,
                         extra: list | None = None, rounds: int = 2) -> tuple[BatchResult, RestartReport | None]:
    """``res`` (a :func:`~graphbounce.smoother.batch.batch_solve` result with calibration) or a
    lower-error solution of the same graph from the restarts of the module docstring (``k_sigma``
    posterior sigmas along each calibration component, both signs). Returns the result and its
    report (None when there is nothing to restart: no calibration variable or ``k_sigma`` <= 0).
    ``window``, ``extra``: the graph is that window with those extra factors; ``rounds``: the
    linearization rounds of each start (:func:`~graphbounce.smoother.batch.optimize_linear`;
    :func:`online_restarts`)."""
    if k_sigma <= 0 or not res.values.exists(C(0)):
        return res, None
    cfg = kg.cfg
    sc, active = res.scales, res.active
    calib = np.asarray(res.values.atVector(C(0)), float)

    # res.graph is the calibrated graph linearized at res.values (exact there), as optimize_linear
    # returns it for every start: its error and marginals need no rebuild
    e0 = float(res.error)
    sd = np.sqrt(np.maximum(np.diag(marginals(linearize_own(res.graph, res.values), res.values).marginalCovariance(C(0))), 0.0))
    best_v, best_g, best_e = res.values, res.graph, e0
    starts = 0
    for j in range(calib.size):
        if not np.isfinite(sd[j]) or sd[j] <= 0:
            continue
        for sign in (-1.0, 1.0):
            moved = calib.copy()
            moved[j] += sign * k_sigma * sd[j]
            start = shifted_start(kg, res.values, calib, moved, window[0] if window is not None else 0)
            v, g = optimize_linear(kg, sc, active, moved, start, cfg, rounds, window, extra)
            starts += 1
            e = graph_error(g, v)
            if np.isfinite(e) and e < best_e - 1e-6 * max(1.0, abs(best_e)):
                best_v, best_g, best_e = v, g, e
    taken = best_v is not res.values
    rep = RestartReport(starts, taken, e0, best_e, calib.tolist(),
                        np.asarray(best_v.atVector(C(0)), float).tolist(), sd.tolist())
    return (replace(res, values=best_v, graph=best_g, error=best_e) if taken else res), rep


def online_restarts(kg: KeyframeGraph, values: gtsam.Values, k_sigma: float, window: tuple[int, int] | None = None,
                    extra: list | None = None) -> tuple[BatchResult, RestartReport | None]:
    """The restarts of :func:`calibration_restarts` for an incremental solver's estimate ``values``
    (every ``X(k)`` of ``kg``, or of ``window``, and ``C(0)``): the calibrated graph (or that window
    plus the ``extra`` factors: a fixed-lag smoother's marginal of the older keyframes) with the
    accepted contacts and the running noise scales (:meth:`KeyframeGraph.default_scales`) is
    polished from ``values`` (the baseline every start is compared with, on the same graph) and
    re-solved from the displaced starts, each in one linearization round (a start that wins in one
    round only gets lower in more; the solver it restarts goes on relinearizing). Returns the lowest-error result (its graph linearized at
    its values) and the report (None when ``k_sigma`` <= 0: the polished estimate unchanged)."""
    cfg = kg.cfg
    sc = kg.default_scales()
    active = [True] * len(kg.contacts) + [False] * (len(kg.candidate_contacts()) - len(kg.contacts))
    calib = np.asarray(values.atVector(C(0)), float)
    v, g = optimize_linear(kg, sc, active, calib, values, cfg, window=window, extra=extra)
    res = BatchResult(values=v, graph=g, error=graph_error(g, v), active=active, scales=dict(sc),
                      alternatives_tried=0, alternatives_taken=0, outliers_removed=0)
    return calibration_restarts(kg, res, k_sigma, window, extra, rounds=1)

