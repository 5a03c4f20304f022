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

A minimum far away is out of the restarts' reach when the contacts that would refute it are not in
the graph: :func:`calibration_prior_check` re-solves a calibration whose departure from its prior is
implausible from the prior's dead reckoning, with the gated contacts re-admitted, and keeps the
lower error on the graph both solutions' contacts make.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from graphbounce.core.geometry import between, compose
from graphbounce.smoother.batch import BatchResult, graph_error, linear_graph, linear_round, linearize_own, optimize_linear
from graphbounce.smoother.graph import C, X, KeyframeGraph, keyframe_poses
from graphbounce.smoother.linsolve import marginals
from graphbounce.smoother.preintegration import corrected_delta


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
    """(N, 3) every between's delta corrected by ``calib`` (:func:`corrected_delta` on all of them at once)."""
    if not kg.betweens:
        return np.zeros((0, 3))
    delta = np.array([b.delta for b in kg.betweens])
    jac = np.array([b.jac for b in kg.betweens])
    return corrected_delta(delta, jac, np.asarray(calib, float))  # vectorised: (N, 3, 4) @ (4,) -> (N, 3)


def shifted_start(kg: KeyframeGraph, values: gtsam.Values, calib: np.ndarray, moved: np.ndarray, first: int = 0) -> gtsam.Values:
    """``values`` with the calibration ``calib`` (4,) replaced by ``moved`` and every keyframe moved with it:
    ``X'(k) = X(k) * (D_calib(k)^-1 * D_moved(k))``, where ``D_c(k)`` is the chain of the calibrated
    odometry increments from keyframe ``first`` to ``k`` (``X'(first) = X(first)``; the betweens chain
    keyframe k to k + 1; only the keyframes from ``first`` on are read and returned: a fixed-lag window)."""
    n = kg.num_keyframes
    d_old = _chain(_corrected_deltas(kg, calib)[first:])[: n - first]
    d_new = _chain(_corrected_deltas(kg, moved)[first:])[: n - first]
    return _start_values(compose(_poses(values, n, first), between(d_old, d_new)), first, moved)


def dead_reckoned_start(kg: KeyframeGraph, values: gtsam.Values, calib: np.ndarray) -> gtsam.Values:
    """Keyframes dead-reckoned from ``values``' ``X(0)`` with the odometry corrected by ``calib`` (4,),
    and ``C(0) = calib``: ``X'(k) = X(0) * D_calib(k)`` (no contact's correction kept)."""
    n = kg.num_keyframes
    d = _chain(_corrected_deltas(kg, calib))[:n]
    x0 = _poses(values, 1)[0]
    return _start_values(compose(np.broadcast_to(x0, d.shape), d), 0, calib)


def _start_values(poses: np.ndarray, first: int, calib: np.ndarray) -> gtsam.Values:
    """A start for a solve: keyframes ``X(first + i) = poses[i]`` ((N, 3): x, y, yaw in the map frame)
    and the calibration ``C(0) = calib`` (4,)."""
    out = gtsam.Values()
    for i, pose in enumerate(poses):
        out.insert(X(first + i), gtsam.Pose2(*pose))
    out.insert(C(0), np.asarray(calib, float))
    return out


def _poses(values: gtsam.Values, n: int, first: int = 0) -> np.ndarray:
    """(n - first, 3) keyframes ``X(first..n-1)`` of ``values``."""
    return keyframe_poses(values, np.arange(first, n))


def _returned(v: gtsam.Values, at: np.ndarray, calib: np.ndarray, sd: np.ndarray, n: int, first: int = 0) -> bool:
    """Whether ``v`` is back at the solution with keyframes ``at`` (n - first, 3) and calibration ``calib``
    (posterior sigmas ``sd``): :data:`RETURN_POSITION_M`, :data:`RETURN_CALIB_SIGMAS`."""
    dc = np.abs(np.asarray(v.atVector(C(0)), float) - calib)
    if not np.all(dc <= RETURN_CALIB_SIGMAS * sd):
        return False
    d = _poses(v, n, first)[:, :2] - at[:, :2]
    return bool(np.max(np.hypot(d[:, 0], d[:, 1]), initial=0.0) <= RETURN_POSITION_M)


def calibration_restarts(kg: KeyframeGraph, res: BatchResult, k_sigma: float,
                         skip_returned: bool = True, window: tuple[int, int] | None = None,
                         extra: list | None = None) -> tuple[BatchResult, RestartReport | None]:
    """``res`` (a :func:`~graphbounce.smoother.batch.batch_solve` result with calibration) or a
    lower-error solution of the same graph from the restarts of the module docstring (``k_sigma``
    posterior sigmas along each calibration component, both signs; ``skip_returned`` False: every
    start polished in full, the reference of the returned-start test). Returns the result and its
    report (None when there is nothing to restart: no calibration variable or ``k_sigma`` <= 0).
    ``window``, ``extra``: the graph is that window with those extra factors
    (:func:`~graphbounce.smoother.batch.linear_graph`; :func:`online_restarts`)."""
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
    first = window[0] if window is not None else 0
    at = _poses(res.values, kg.num_keyframes, first)
    starts = returned = 0
    for j in range(calib.size):
        if not np.isfinite(sd[j]) or sd[j] <= 0:
            continue
        for sign in (-1.0, 1.0):
            moved = calib.copy()
            moved[j] += sign * k_sigma * sd[j]
            v = linear_round(kg, sc, active, moved, shifted_start(kg, res.values, calib, moved, first), cfg, window, extra)
            starts += 1
            if skip_returned and _returned(v, at, calib, sd, kg.num_keyframes, first):
                returned += 1
                continue
            v = linear_round(kg, sc, active, moved, v, cfg, window, extra)  # the second round of optimize_linear
            g = linear_graph(kg, sc, active, moved, v, window, extra)
            e = graph_error(g, v)
            if np.isfinite(e) and e < best_e - 1e-6 * max(1.0, abs(best_e)):
                best_v, best_g, best_e = v, g, e
    taken = best_v is not res.values
    rep = RestartReport(starts, taken, returned, e0, best_e, calib.tolist(),
                        np.asarray(best_v.atVector(C(0)), float).tolist(), sd.tolist())
    return (replace(res, values=best_v, graph=best_g, error=best_e) if taken else res), rep


#: tail probability below which a calibration's departure from its prior (chi-square, 4 dof) is implausible
PRIOR_CHECK_P = 1e-3


@dataclass(frozen=True)
class PriorCheckReport:
    """What :func:`calibration_prior_check` did.

    Attributes:
        chi2: the solution's calibration departure from its prior, ``sum(((c - m) / s)^2)`` (4 dof).
        threshold: the chi-square quantile it was tested against.
        solved: whether the prior-start alternative was solved (``chi2 > threshold``).
        taken: whether it replaced the solution.
        error_before, error_after: both solutions' errors on the common graph (gtsam units; NaN if not solved).
        chi2_after: the alternative's departure (NaN if not solved).
        used_before, used_after: contacts active in the solution and in the alternative.
    """

    chi2: float
    threshold: float
    solved: bool
    taken: bool
    error_before: float
    error_after: float
    chi2_after: float
    used_before: int
    used_after: int

    def summary(self) -> dict[str, object]:
        """Plain-dict copy for ``--json``."""
        return {"chi2": self.chi2, "threshold": self.threshold, "solved": self.solved, "taken": self.taken,
                "error_before": self.error_before, "error_after": self.error_after, "chi2_after": self.chi2_after,
                "used_before": self.used_before, "used_after": self.used_after}


def prior_departure(kg: KeyframeGraph, calib: np.ndarray) -> float:
    """The calibration ``calib`` (4,)'s squared Mahalanobis distance from the graph's calibration prior
    (mean ``calibration_prior_mean()``, sigmas ``calibration_prior_sigmas()``): chi-square with 4 dof if
    the prior is right and the data say nothing."""
    cfg = kg.cfg
    d = (np.asarray(calib, float) - np.asarray(cfg.calibration_prior_mean(), float)) / np.asarray(cfg.calibration_prior_sigmas(), float)
    return float(d @ d)


def calibration_prior_check(kg: KeyframeGraph, res: BatchResult, p: float | None = None) -> tuple[BatchResult, PriorCheckReport | None]:
    """``res`` or a solution of the same graph started from the calibration prior, when ``res``'s
    calibration departs from its prior implausibly (chi-square tail below ``p``).

    A calibration that moved far can confirm itself: the poses it implies put later contacts far from
    any wall, the online gate rejects them and the batch's re-test (at poses with the calibration
    frozen at that value) rejects them again, so the few contacts left are fitted by the wrong
    calibration. The alternative re-solves the graph (:func:`~graphbounce.smoother.batch.batch_solve`:
    hypotheses, re-admission of gated contacts, outliers, polish) from the solution with its calibration
    replaced by the prior mean and every keyframe moved with it (:func:`shifted_start`), so the gated
    contacts are re-tested where the prior's odometry puts the robot. The two are compared on a common
    graph, each solution's own graph with the contacts active in either (a solution pays for the
    contacts it dropped, and the calibration prior is in both): the lower error wins; ``res`` stays
    unless the alternative is strictly lower. Returns the result and the report (None without a
    calibration variable)."""
    if not res.values.exists(C(0)):
        return res, None
    from scipy.stats import chi2 as _chi2

    calib = np.asarray(res.values.atVector(C(0)), float)
    q = prior_departure(kg, calib)
    thr = float(_chi2.ppf(1.0 - (PRIOR_CHECK_P if p is None else p), calib.size))
    nan = float("nan")
    if not q > thr:
        return res, PriorCheckReport(q, thr, False, False, nan, nan, nan, int(sum(res.active)), int(sum(res.active)))
    from graphbounce.smoother.batch import batch_solve

    prior = np.asarray(kg.cfg.calibration_prior_mean(), float)
    alt = batch_solve(kg, dead_reckoned_start(kg, res.values, prior), scales=res.scales, readmit=True)
    union = [a or b for a, b in zip(res.active, alt.active)]

    def common(r: BatchResult) -> float:
        c = np.asarray(r.values.atVector(C(0)), float)
        return graph_error(kg.build(r.scales, union, c, linear_at=r.values), r.values)

    e_res, e_alt = common(res), common(alt)
    taken = bool(np.isfinite(e_alt) and e_alt < e_res - 1e-6 * max(1.0, abs(e_res)))
    rep = PriorCheckReport(q, thr, True, taken, e_res, e_alt, prior_departure(kg, np.asarray(alt.values.atVector(C(0)), float)),
                           int(sum(res.active)), int(sum(alt.active)))
    return (alt if taken else res), rep


def online_restarts(kg: KeyframeGraph, values: gtsam.Values, k_sigma: float, window: tuple[int, int] | None = None,
                    extra: list | None = None) -> tuple[BatchResult, RestartReport | None]:
    """The restarts of :func:`calibration_restarts` for an incremental solver's estimate ``values``
    (every ``X(k)`` of ``kg``, or of ``window``, and ``C(0)``): the calibrated graph (or that window
    plus the ``extra`` factors: a fixed-lag smoother's marginal of the older keyframes) with the
    accepted contacts and the running noise scales (:meth:`KeyframeGraph.default_scales`) is
    polished from ``values`` (the baseline every start is compared with, on the same graph) and
    re-solved from the displaced starts. Returns the lowest-error result (its graph linearized at
    its values) and the report (None when ``k_sigma`` <= 0: the polished estimate unchanged)."""
    cfg = kg.cfg
    sc = kg.default_scales()
    active = [True] * len(kg.contacts) + [False] * (len(kg.candidate_contacts()) - len(kg.contacts))
    calib = np.asarray(values.atVector(C(0)), float)
    v, g = optimize_linear(kg, sc, active, calib, values, cfg, window=window, extra=extra)
    res = BatchResult(values=v, graph=g, error=graph_error(g, v), active=active, scales=dict(sc),
                      alternatives_tried=0, alternatives_taken=0, outliers_removed=0)
    return calibration_restarts(kg, res, k_sigma, window=window, extra=extra)
