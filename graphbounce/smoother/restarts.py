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
the batch solution (:func:`graphbounce.smoother.batch.optimize_linear`: two rounds of
:func:`~graphbounce.smoother.batch.linear_round`) and the lowest final error wins; the original
solution stays unless a start ends strictly lower.

A start whose first round ends back at the solution it was displaced from (every keyframe within
:data:`RETURN_POSITION_M`, every calibration component within :data:`RETURN_CALIB_SIGMAS` posterior
sigmas; tested when that round has converged: a start can pass near the solution on its way to
another minimum) has returned to that minimum, and its second round is not solved: from there
it ends at the original solution again, or at a minimum within those distances of it whose error
is at most marginally lower (a flat valley, as on long runs). The answer is the one the full
polish gives, or one that differs from it by less than the position threshold, at the cost of one
round for most starts. The thresholds sit between the two populations of starts measured on the
robot zoo (README, the smoother-speed section): starts that return, and starts that leave for
another minimum.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from graphbounce.core.geometry import between, compose
from graphbounce.smoother.batch import BatchResult, graph_error, linear_round, linearize_own
from graphbounce.smoother.graph import C, X, KeyframeGraph, keyframe_poses
from graphbounce.smoother.linsolve import marginals


#: m: a start's first round ending with every keyframe within this of the solution has returned to it
RETURN_POSITION_M = 5e-3
#: posterior sigmas: ... and with every calibration component within this many of the solution's
RETURN_CALIB_SIGMAS = 0.1


@dataclass(frozen=True)
class RestartReport:
    """What :func:`calibration_restarts` did.

    Attributes:
        starts: restarts solved; taken: whether one of them replaced the solution.
        returned: starts whose first round ended back at the solution (their second round skipped).
        error_before, error_after: the graph's final error before and after (gtsam units, 0.5 chi^2).
        calib_before, calib_after: the calibration estimate before and after (4,).
        sigma: posterior 1-sigma of the calibration components at the original solution (4,).
    """

    starts: int
    taken: bool
    returned: int
    error_before: float
    error_after: float
    calib_before: list[float]
    calib_after: list[float]
    sigma: list[float]

    def summary(self) -> dict[str, object]:
        """Plain-dict copy for ``--json``."""
        return {"starts": self.starts, "taken": self.taken, "returned": self.returned, "error_before": self.error_before, "error_after": self.error_after,
                "calib_before": self.calib_before, "calib_after": self.calib_after, "sigma": self.sigma}


def _chain(z: np.ndarray) -> np.ndarray:
    """Poses (N + 1, 3) of the chain of relative poses ``z`` (N, 3) from the origin: ``D(0) = 0``,
    ``D(k) = D(k-1) * z(k-1)`` (vectorised: headings by cumulative sum, positions by the cumulative
    sum of the increments rotated by the heading before each step; yaw wrapped to [-pi, pi))."""
    th = np.concatenate([[0.0], np.cumsum(z[:, 2])])
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    x = np.concatenate([[0.0], np.cumsum(c * z[:, 0] - s * z[:, 1])])
    y = np.concatenate([[0.0], np.cumsum(s * z[:, 0] + c * z[:, 1])])
    return np.stack([x, y, (th + np.pi) % (2 * np.pi) - np.pi], axis=1)


def _corrected_deltas(kg: KeyframeGraph, calib: np.ndarray) -> np.ndarray:
    """(N, 3) every between's delta corrected by ``calib``, as :func:`corrected_delta` computes each."""
    if not kg.betweens:
        return np.zeros((0, 3))
    delta = np.array([b.delta for b in kg.betweens])
    jac = np.array([b.jac for b in kg.betweens])
    return compose(delta, jac @ np.asarray(calib, float))


def shifted_start(kg: KeyframeGraph, values: gtsam.Values, calib: np.ndarray, moved: np.ndarray) -> gtsam.Values:
    """``values`` with the calibration ``calib`` (4,) replaced by ``moved`` and every keyframe moved with it:
    ``X'(k) = X(k) * (D_calib(k)^-1 * D_moved(k))``, where ``D_c(k)`` is the chain of the calibrated
    odometry increments from keyframe 0 to ``k`` (``X'(0) = X(0)``; the betweens chain keyframe k to k + 1)."""
    n = kg.num_keyframes
    d_old = _chain(_corrected_deltas(kg, calib))[:n]
    d_new = _chain(_corrected_deltas(kg, moved))[:n]
    shifted = compose(_poses(values, n), between(d_old, d_new))
    out = gtsam.Values()
    for k in range(n):
        out.insert(X(k), gtsam.Pose2(*shifted[k]))
    out.insert(C(0), np.asarray(moved, float))
    return out


def _poses(values: gtsam.Values, n: int) -> np.ndarray:
    """(n, 3) keyframes ``X(0..n-1)`` of ``values``."""
    return keyframe_poses(values, np.arange(n))


def _returned(v: gtsam.Values, at: np.ndarray, calib: np.ndarray, sd: np.ndarray, n: int) -> bool:
    """Whether ``v`` is back at the solution with keyframes ``at`` (n, 3) and calibration ``calib``
    (posterior sigmas ``sd``): :data:`RETURN_POSITION_M`, :data:`RETURN_CALIB_SIGMAS`."""
    dc = np.abs(np.asarray(v.atVector(C(0)), float) - calib)
    if not np.all(dc <= RETURN_CALIB_SIGMAS * sd):
        return False
    d = _poses(v, n)[:, :2] - at[:, :2]
    return bool(np.max(np.hypot(d[:, 0], d[:, 1]), initial=0.0) <= RETURN_POSITION_M)


def calibration_restarts(kg: KeyframeGraph, res: BatchResult, k_sigma: float,
                         skip_returned: bool = True) -> tuple[BatchResult, RestartReport | None]:
    """``res`` (a :func:`~graphbounce.smoother.batch.batch_solve` result with calibration) or a
    lower-error solution of the same graph from the restarts of the module docstring (``k_sigma``
    posterior sigmas along each calibration component, both signs; ``skip_returned`` False: every
    start polished in full, the reference of the returned-start test). Returns the result and its
    report (None when there is nothing to restart: no calibration variable or ``k_sigma`` <= 0)."""
    if k_sigma <= 0 or not res.values.exists(C(0)):
        return res, None
    cfg = kg.cfg
    sc, active = res.scales, res.active
    calib = np.asarray(res.values.atVector(C(0)), float)

    # res.graph is the calibrated graph linearized at res.values (exact there), as optimize_linear
    # returns it: its error and marginals need no rebuild
    e0 = float(res.error)
    sd = np.sqrt(np.maximum(np.diag(marginals(linearize_own(res.graph, res.values), res.values).marginalCovariance(C(0))), 0.0))
    best_v, best_g, best_e = res.values, res.graph, e0
    at = _poses(res.values, kg.num_keyframes)
    starts = returned = 0
    for j in range(calib.size):
        if not np.isfinite(sd[j]) or sd[j] <= 0:
            continue
        for sign in (-1.0, 1.0):
            moved = calib.copy()
            moved[j] += sign * k_sigma * sd[j]
            v = linear_round(kg, sc, active, moved, shifted_start(kg, res.values, calib, moved), cfg)
            starts += 1
            if skip_returned and _returned(v, at, calib, sd, kg.num_keyframes):
                returned += 1
                continue
            v = linear_round(kg, sc, active, moved, v, cfg)  # the second round of optimize_linear
            g = kg.build(sc, active, moved, linear_at=v)
            e = graph_error(g, v)
            if np.isfinite(e) and e < best_e - 1e-6 * max(1.0, abs(best_e)):
                best_v, best_g, best_e = v, g, e
    taken = best_v is not res.values
    rep = RestartReport(starts, taken, returned, e0, best_e, calib.tolist(),
                        np.asarray(best_v.atVector(C(0)), float).tolist(), sd.tolist())
    return (replace(res, values=best_v, graph=best_g, error=best_e) if taken else res), rep
