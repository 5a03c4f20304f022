"""Batch solve of a :class:`~graphbounce.smoother.graph.KeyframeGraph`: hypotheses, outliers, noise fit.

:func:`batch_solve` optimises the whole graph robustly (alternative contact hypotheses, outlier
test, final polish); :func:`fit_noise` fits the noise variance scales of a solved graph by variance
component estimation; :func:`noise_report` turns the scales into physical units. All of them read
the graph's public bookkeeping and build factors with its builders only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import gtsam
import numpy as np

from graphbounce.core.geometry import between, compose
from graphbounce.errors import ConfigError
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C, X, FactorTag, FreeSpaceBlock, KeyframeGraph
from graphbounce.smoother.linsolve import solve_linear
from graphbounce.smoother.preintegration import corrected_delta



@dataclass
class BatchResult:
    """What :func:`batch_solve` found.

    Attributes:
        values: the solution (every ``X(k)``, and ``C(0)`` with calibration).
        graph: the final factor graph (for marginals).
        error: its total error at ``values``.
        active: per :meth:`KeyframeGraph.candidate_contacts` entry (accepted contacts, then
            gate-rejected ones with a keyframe): in the final graph.
        scales: the variance scales used {"odom_t", "odom_y", "contact_d", "contact_n"}.
        alternatives_tried, alternatives_taken: contact hypotheses re-solved from / kept.
        outliers_removed: contacts removed as false detections.
    """

    values: gtsam.Values
    graph: gtsam.NonlinearFactorGraph
    error: float
    active: list[bool]
    scales: dict[str, float]
    alternatives_tried: int
    alternatives_taken: int
    outliers_removed: int

    def summary(self) -> dict[str, Any]:
        """The scalar fields and ``active``/``scales`` as a plain dict (no gtsam objects)."""
        return {"error": self.error, "alternatives_tried": self.alternatives_tried, "alternatives_taken": self.alternatives_taken,
                "outliers_removed": self.outliers_removed, "active": list(self.active), "scales": dict(self.scales)}


def _reinit_from(kg: KeyframeGraph, values: gtsam.Values, kp: int, k0: int, new: np.ndarray, calib: np.ndarray | None,
                 last: int | None = None) -> gtsam.Values:
    """Copy of ``values`` re-initialised for a contact hypothesis: X(k0) = ``new``, later keyframes
    (up to ``last``, default the last keyframe) by dead reckoning from it (the preintegrated
    odometry, calibration-corrected), keyframes after the previous contact ``kp`` ramp linearly
    from their value to the dead-reckoned one (all of 0..k0 dead-reckoned backwards when kp < 0)."""
    out = gtsam.Values(values)
    bw = kg.betweens

    def z(k: int) -> np.ndarray:
        return corrected_delta(bw[k].delta, bw[k].jac, calib) if calib is not None else bw[k].delta

    q = np.asarray(new, float)
    out.update(X(k0), gtsam.Pose2(*q))
    for k in range(k0 + 1, (kg.num_keyframes - 1 if last is None else last) + 1):
        q = compose(q, z(k - 1))
        out.update(X(k), gtsam.Pose2(*q))
    q = np.asarray(new, float)
    for k in range(k0 - 1, max(kp, -1), -1):
        q = compose(q, between(z(k), np.zeros(3)))  # X(k) = X(k+1) * z_k^-1
        p = values.atPose2(X(k))
        pa = np.array([p.x(), p.y(), p.theta()])
        a = 1.0 if kp < 0 else (k - kp) / (k0 - kp)
        d = q - pa
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        out.update(X(k), gtsam.Pose2(*(pa + a * d)))
    return out


@lru_cache(maxsize=1 << 16)
def _is_pose(key: int) -> bool:
    """``key`` is a keyframe pose ``X(k)`` (else the calibration vector)."""
    return chr(gtsam.Symbol(key).chr()) == "x"


class _Split:
    """A graph split for evaluation: its native factors as one graph, its Python factors each with
    its own keys (gtsam copies the whole Values into every Python callback, which made a
    linearization O(keyframes x Python factors)), and its free-space factors as one vectorised
    :class:`~graphbounce.smoother.graph.FreeSpaceBlock` (when given)."""

    def __init__(self, graph: gtsam.NonlinearFactorGraph, free: FreeSpaceBlock | None = None) -> None:
        skip = set(free.index) if free is not None else set()
        self.free = free
        self.native = gtsam.NonlinearFactorGraph()
        self.custom: list[tuple[Any, list[int]]] = []
        for i in range(graph.size()):
            f = graph.at(i)
            if f is None or i in skip:
                continue
            if isinstance(f, gtsam.CustomFactor):
                self.custom.append((f, list(f.keys())))
            else:
                self.native.add(f)

    @staticmethod
    def _own(v: gtsam.Values, keys: list[int]) -> gtsam.Values:
        out = gtsam.Values()
        for key in keys:
            if _is_pose(key):
                out.insert(key, v.atPose2(key))
            else:
                out.insert(key, v.atVector(key))
        return out

    def error(self, v: gtsam.Values) -> float:
        """The graph's total error at ``v``."""
        e = float(self.native.error(v)) + sum(float(f.error(self._own(v, ks))) for f, ks in self.custom)
        return e + (self.free.error(v) if self.free is not None else 0.0)

    def linearize(self, v: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The graph's linearization at ``v``."""
        lin = self.native.linearize(v)
        for f, ks in self.custom:
            lin.push_back(f.linearize(self._own(v, ks)))
        if self.free is not None:
            for jf in self.free.linearize(v):
                lin.push_back(jf)
        return lin


def graph_error(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> float:
    """``graph.error(values)`` (gtsam units, 0.5 chi^2) without gtsam copying the whole ``values``
    into every Python factor (:class:`_Split`)."""
    return _Split(graph).error(values)


def linearize_own(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
    """``graph.linearize(values)`` (the same factors in the same order, the same numbers) with every
    Python ``CustomFactor`` linearized on a Values of its own keys: gtsam's linearization copies the
    whole ``values`` into every Python callback, which on a long run's graph costs far more than
    the factors themselves."""
    out = gtsam.GaussianFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            continue
        out.push_back(f.linearize(_Split._own(values, list(f.keys())) if isinstance(f, gtsam.CustomFactor) else values))
    return out


def _native_at(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.NonlinearFactorGraph:
    """``graph`` with every Python ``CustomFactor`` replaced by its linearization at ``values`` (a
    native ``LinearContainerFactor``, on its own keys): at ``values`` the two graphs linearize
    to the same factors, in the same order (a container at its own linearization point returns
    its factor unchanged), without a Python callback or a copy of ``values``."""
    out = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if isinstance(f, gtsam.CustomFactor):
            own = _Split._own(values, list(f.keys()))
            f = gtsam.LinearContainerFactor(f.linearize(own), own)
        out.add(f)
    return out


def _gtsam_optimize(optimizer: Any, p: Any, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                    cfg: SmootherConfig) -> gtsam.Values:
    """Run gtsam's ``optimizer`` class with params ``p`` (at most ``batch_max_iterations``, relative
    error tolerance 1e-6); when Cholesky rejects an ill-conditioned system, again with QR
    (:mod:`graphbounce.smoother.linsolve` states why)."""
    p.setMaxIterations(cfg.batch_max_iterations)
    p.setRelativeErrorTol(1e-6)
    try:
        return optimizer(graph, values, p).optimize()
    except RuntimeError:
        p.setLinearSolverType("MULTIFRONTAL_QR")
        return optimizer(graph, values, p).optimize()


def _gauss_newton(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, cfg: SmootherConfig,
                  free: FreeSpaceBlock | None = None, split: _Split | None = None) -> gtsam.Values:
    """Gauss-Newton exactly as ``gtsam.GaussNewtonOptimizer`` iterates it (linearize, COLAMD +
    Cholesky-preferring multifrontal solve, retract; stop on a relative error decrease below 1e-6,
    an absolute one below 1e-5, or ``batch_max_iterations``), but every Python ``CustomFactor`` is
    evaluated on a Values holding only its own keys, and the free-space factors ``free`` (positions
    in ``graph``) together (:class:`_Split`; ``split``: that split of ``graph``, made once by the caller)."""
    sp = split if split is not None else _Split(graph, free)
    if not sp.custom and (free is None or not free.index):
        return _gtsam_optimize(gtsam.GaussNewtonOptimizer, gtsam.GaussNewtonParams(), graph, values, cfg)
    cur = values
    err = sp.error(cur)
    for _ in range(cfg.batch_max_iterations):
        cur = cur.retract(solve_linear(sp.linearize(cur)))
        new = sp.error(cur)
        dec = err - new
        if not np.isfinite(new) or dec <= 1e-5 or dec / err <= 1e-6:
            break
        err = new
    return cur


def _optimize(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, cfg: SmootherConfig, optimizer: str | None = None,
              free: FreeSpaceBlock | None = None, split: _Split | None = None) -> gtsam.Values:
    opt = optimizer or cfg.batch_optimizer
    if opt == "gn":
        return _gauss_newton(graph, values, cfg, free, split)
    if opt == "lm":
        return _gtsam_optimize(gtsam.LevenbergMarquardtOptimizer, gtsam.LevenbergMarquardtParams(), graph, values, cfg)
    raise ConfigError(f"SmootherConfig.batch_optimizer: expected 'gn' or 'lm', got {cfg.batch_optimizer!r}")


def linear_graph(kg: KeyframeGraph, sc: dict[str, float], active: list[bool], calib: np.ndarray, at: gtsam.Values,
                 window: tuple[int, int] | None = None, extra: list[Any] | None = None,
                 tags: list[FactorTag] | None = None) -> gtsam.NonlinearFactorGraph:
    """The calibrated graph with its odometry factors as native linearizations at ``at``
    (:meth:`KeyframeGraph.build`); ``window``: only the keyframes ``(ka, kb)`` (no anchors);
    ``extra``: native factors added to it (a fixed-lag window's marginal of the keyframes before it)."""
    g = kg.build(sc, active, calib, window=window, linear_at=at, tags=tags)
    for f in extra or []:
        g.add(f)
    return g


def linear_round(kg: KeyframeGraph, sc: dict[str, float], active: list[bool], calib: np.ndarray, values: gtsam.Values,
                 cfg: SmootherConfig, window: tuple[int, int] | None = None, extra: list[Any] | None = None) -> gtsam.Values:
    """One round of :func:`optimize_linear`: the calibrated graph with its odometry factors as native
    linearizations at ``values`` (:meth:`KeyframeGraph.linear_between_factor`), optimised from there
    (``window``, ``extra``: :func:`linear_graph`)."""
    tags: list[FactorTag] = []
    g = linear_graph(kg, sc, active, calib, values, window, extra, tags)
    return _optimize(g, values, cfg, free=kg.free_space_block(tags))


def optimize_linear(kg: KeyframeGraph, sc: dict[str, float], active: list[bool], calib: np.ndarray, values: gtsam.Values,
                     cfg: SmootherConfig, rounds: int = 2, window: tuple[int, int] | None = None,
                     extra: list[Any] | None = None) -> tuple[gtsam.Values, gtsam.NonlinearFactorGraph]:
    """Optimise the calibrated graph with its odometry factors as native linearizations
    (:meth:`KeyframeGraph.linear_between_factor`), re-linearized at the solution ``rounds`` times
    (:func:`linear_round`); returns the solution and the graph linearized at it (whose error and
    linearization there are the calibrated graph's exactly). ``window``, ``extra``: :func:`linear_graph`."""
    cur = values
    for _ in range(rounds):
        cur = linear_round(kg, sc, active, calib, cur, cfg, window, extra)
    return cur, linear_graph(kg, sc, active, calib, cur, window, extra)


def _sub(v: gtsam.Values, w: tuple[int, int] | None) -> gtsam.Values:
    """The poses of window ``w`` (all of ``v`` when None)."""
    if w is None:
        return v
    out = gtsam.Values()
    for k in range(w[0], w[1] + 1):
        out.insert(X(k), v.atPose2(X(k)))
    return out


def _merge(v: gtsam.Values, part: gtsam.Values, w: tuple[int, int] | None) -> gtsam.Values:
    """``v`` with window ``w``'s poses taken from ``part`` (``part`` itself when None)."""
    if w is None:
        return part
    out = gtsam.Values(v)
    for k in range(w[0], w[1] + 1):
        out.update(X(k), part.atPose2(X(k)))
    return out


def _poses_only(v: gtsam.Values, n: int) -> gtsam.Values:
    out = gtsam.Values()
    for k in range(n):
        out.insert(X(k), v.atPose2(X(k)))
    return out


def batch_solve(kg: KeyframeGraph, start: gtsam.Values, scales: dict[str, float] | None = None, readmit: bool = False) -> BatchResult:
    """Batch-optimise the whole keyframe graph, robustly.

    1. Hypotheses: on a fast surrogate graph (native between factors with the calibration frozen at
       its current estimate, contact noise widened by ``hypothesis_widen`` for wider basins on the
       non-smooth ESDF) re-solve from each alternative contact hypothesis; keep the lowest error.
    2. Outliers: a contact whose own factors cost more than ``outlier_check`` is removed if the
       graph error without it drops by more than ``outlier_drop`` (a false detection).
    3. Polish on the true graph (calibration variable, true noise) with GN (or LM).

    Args:
        kg: the keyframe graph of a run (e.g. ``OnlineSmoother.keyframe_graph`` after the replay).
        start: initial values of every ``X(k)`` (and ``C(0)`` with calibration), e.g. the incremental estimate.
        scales: noise variance scales {"odom_t", "odom_y", "contact_d", "contact_n"} relative to the
            config (default: the graph's running odometry scales, contacts 1).
        readmit: gate-rejected contacts stay active after the hypotheses without their own-error
            test (the outlier test alone judges them, with every other contact).

    Returns:
        a :class:`BatchResult`. Gate-rejected contacts with a keyframe join the hypothesis
        comparison (if the online estimate is in a wrong basin they are the evidence for the right
        one) and stay active only if consistent after it.
    """
    cfg = kg.cfg
    sc = kg.default_scales()
    sc.update(scales or {})
    n_acc = len(kg.contacts)
    contacts = kg.candidate_contacts()
    init = start
    calib = np.asarray(init.atVector(C(0))) if cfg.calibration and init.exists(C(0)) else None

    splits: dict[int, tuple[gtsam.NonlinearFactorGraph, _Split]] = {}  # id of a graph built here -> (it, its split)

    def build(widen: float, native: bool, active: list[bool], window: tuple[int, int] | None = None,
              anchor: gtsam.Values | None = None) -> gtsam.NonlinearFactorGraph:
        tags: list[FactorTag] = []
        g = kg.build(sc, active, calib, native=native, widen=widen, window=window, anchor=anchor, tags=tags)
        splits[id(g)] = (g, _Split(g, kg.free_space_block(tags)))
        return g

    def solve(g: gtsam.NonlinearFactorGraph, v: gtsam.Values, optimizer: str | None = None) -> gtsam.Values:
        sp = splits[id(g)][1]
        return _optimize(g, v, cfg, optimizer, sp.free, sp)

    def error(g: gtsam.NonlinearFactorGraph, v: gtsam.Values) -> float:
        """``g.error(v)`` without gtsam copying ``v`` into every Python factor (:class:`_Split`)."""
        return splits[id(g)][1].error(v)

    def own_error(v: gtsam.Values, k: int, f: np.ndarray, sn: float | None) -> float:
        own = _Split._own(v, [X(k)])
        return sum(fac.error(own) for fac in kg.contact_factors(k, f, 1.0, sc["contact_d"], sc["contact_n"], sn))

    use_windows = kg.num_keyframes > cfg.batch_window_keyframes

    def window_of(ci: int) -> tuple[int, int] | None:
        if not use_windows:
            return None
        ks = sorted(c[0] for c in contacts)
        i = ks.index(contacts[ci][0])
        ka = ks[i - 2] if i >= 2 else 0
        kb = ks[i + 2] if i + 2 < len(ks) else kg.num_keyframes - 1
        return ka, kb

    active = [True] * len(contacts)
    best = init if calib is None else _poses_only(init, kg.num_keyframes)
    tried = taken = removed = 0
    if cfg.batch_hypotheses and any(len(r.hypotheses) >= 2 for r in kg.contacts):
        wide_full = build(cfg.hypothesis_widen, True, active)
        best = solve(wide_full, best)
        for ci, r in enumerate(kg.contacts):
            kp = kg.contacts[ci - 1].k if ci > 0 else -1
            if len(r.hypotheses) < 2:
                continue
            w = window_of(ci)
            wide = wide_full if w is None else build(cfg.hypothesis_widen, True, active, w, best)
            best_err = error(wide, _sub(best, w))
            cur = best.atPose2(X(r.k))
            cur_a = np.array([cur.x(), cur.y(), cur.theta()])
            for h in r.hypotheses:
                if np.hypot(*(h.pose[:2] - cur_a[:2])) < 0.15:
                    continue
                tried += 1
                kp_w = kp if (w is None or kp < 0) else max(kp, w[0])
                start_v = _sub(_reinit_from(kg, best, kp_w, r.k, h.pose, calib, None if w is None else w[1]), w)
                if w is not None and w[1] < kg.num_keyframes - 1:
                    start_v.update(X(w[1]), best.atPose2(X(w[1])))
                cand = solve(wide, start_v, cfg.hypothesis_optimizer)
                err = error(wide, cand)
                if err < best_err - 1e-6:
                    best, best_err = _merge(best, cand, w), err
                    taken += 1
                    cur = best.atPose2(X(r.k))
                    cur_a = np.array([cur.x(), cur.y(), cur.theta()])
    for ci in range(n_acc, len(contacts)):
        active[ci] = readmit or own_error(best, *contacts[ci]) < cfg.outlier_check
    if cfg.outlier_check < float("inf") and contacts:
        g = build(1.0, True, active)
        best = solve(g, best)
        own = [own_error(best, *c) for c in contacts]
        checks = 0
        for ci in np.argsort(own)[::-1]:
            if not active[ci]:
                continue
            if own[ci] < cfg.outlier_check or checks >= cfg.outlier_max_checks or removed >= max(1, int(cfg.outlier_max_fraction * len(contacts))):
                break
            checks += 1
            w = window_of(int(ci))
            g1 = g if w is None else build(1.0, True, active, w, best)
            err = error(g1, _sub(best, w))
            trial = list(active)
            trial[ci] = False
            g2 = build(1.0, True, trial, w, best)
            cand = solve(g2, _sub(best, w))
            e2 = error(g2, cand)
            if err - e2 > cfg.outlier_drop:
                active, best = trial, _merge(best, cand, w)
                removed += 1
                if w is None:
                    g = g2
    if calib is not None:
        best = gtsam.Values(best)
        best.insert(C(0), init.atVector(C(0)))
        best, graph = optimize_linear(kg, sc, active, calib, best, cfg)
    else:
        graph = build(1.0, False, active)
        best = solve(graph, best)
    return BatchResult(values=best, graph=graph, error=graph_error(graph, best), active=active, scales=dict(sc),
                       alternatives_tried=tried, alternatives_taken=taken, outliers_removed=removed)


@dataclass
class NoiseFit:
    """What :func:`fit_noise` found: variance scales per component, VCE iterations, whether they
    converged, the redundancy per component, and the calibration estimate at the fit (None without)."""

    scales: dict[str, float]
    iterations: int
    converged: bool
    redundancy: dict[str, float]
    calib: np.ndarray | None


def fit_noise(kg: KeyframeGraph, values: gtsam.Values, active: list[bool], scales: dict[str, float],
              measured: bool = False) -> NoiseFit:
    """Noise self-calibration of a solved batch graph (see :mod:`graphbounce.smoother.variance`).

    Iterates: the batch graph (with the calibration variable: it absorbs part of the residual and
    must take its share of the redundancy) built with the current variance scales, Gauss-Newton
    solve, one VCE update, until every scale changes by less than ``noise_fit_tol`` or
    ``noise_fit_iterations`` re-solves.

    Args:
        kg: the keyframe graph of the run; values: a batch solution; active: the contacts in it
            (as :attr:`BatchResult.active`); scales: starting variance scales; measured: the
            odometry white noise was measured (its prior weighs ``noise_prior_dof_measured``).

    Returns:
        a :class:`NoiseFit`.
    """
    from graphbounce.smoother.variance import ScaledFactor, update_scales, vce_step

    cfg = kg.cfg
    calib = np.asarray(values.atVector(C(0))) if cfg.calibration and values.exists(C(0)) else None
    cur = _poses_only(values, kg.num_keyframes)
    if calib is not None:
        cur.insert(C(0), calib)
    sc = dict(scales)
    stats: dict[str, Any] = {}
    converged = False
    it = 0
    eps = np.eye(3) * 1e-10
    for it in range(1, cfg.noise_fit_iterations + 1):
        tags: list[FactorTag] = []
        g = kg.build(sc, active, calib, tags=tags)
        scaled: list[ScaledFactor] = []
        for tag in tags:
            if tag.kind == "between":
                b = kg.betweens[tag.item]
                scaled.append(ScaledFactor(tag.index, ("odom_t", "odom_y", None), (b.cov_t, b.cov_y, b.cov_i + eps)))
            elif tag.kind == "contact_d":
                scaled.append(ScaledFactor(tag.index, ("contact_d",), (np.eye(1),), robust=True))
            elif tag.kind == "contact_n":
                scaled.append(ScaledFactor(tag.index, ("contact_n",), (np.eye(2),), robust=True, rank=1))
        if calib is not None:
            cur, g_lin = optimize_linear(kg, sc, active, calib, cur, cfg, rounds=1)  # the next iteration re-linearizes
        else:
            cur = _optimize(g, cur, cfg, free=kg.free_space_block(tags))
            g_lin = g
        stats = vce_step(g, cur, scaled, sc, lin_graph=_native_at(g_lin, cur))
        nu_o = cfg.noise_prior_dof_measured if measured else cfg.noise_prior_dof
        dof = {"odom_t": nu_o, "odom_y": nu_o, "contact_d": cfg.noise_prior_dof, "contact_n": cfg.noise_prior_dof}
        new = update_scales(stats, sc, dof, cfg.noise_scale_bounds, cfg.noise_fit_relax)
        change = max(abs(np.log(new[k] / sc[k])) for k in new)
        sc = new
        if change < np.log1p(cfg.noise_fit_tol):
            converged = True
            break
    return NoiseFit(scales=sc, iterations=it, converged=converged, redundancy={k: float(v.redundancy) for k, v in stats.items()},
                    calib=np.asarray(cur.atVector(C(0))) if calib is not None else None)


def noise_report(cfg: SmootherConfig, scales: dict[str, float], own_sigma: int = 0, fixed_sigma: int = 1) -> dict[str, float]:
    """Fitted noise values in physical units from variance scales (relative to ``cfg``):
    the odometry white noise (the four ``OdometryNoise`` rates) and the contact sigmas.

    The ``contact_n`` scale multiplies the sigma of every contact-normal factor: ``own_sigma``
    contacts had their own sigma (``contact_normal_gain`` times the detector's, so the fit rescales
    the gain) and ``fixed_sigma`` contacts ``contact_normal_sigma``. Each of the two values is
    rescaled only when contacts of its kind were in the fit, otherwise reported as configured."""
    n = cfg.odometry_noise
    rt, ry = float(np.sqrt(scales["odom_t"])), float(np.sqrt(scales["odom_y"]))
    rn = float(np.sqrt(scales.get("contact_n", 1.0)))
    return {
        "odom_translation_scale": rt, "odom_heading_scale": ry,
        "xy_per_sqrt_m": n.xy_per_sqrt_m * rt, "xy_per_sqrt_s": n.xy_per_sqrt_s * rt,
        "yaw_per_sqrt_m": n.yaw_per_sqrt_m * ry, "yaw_per_sqrt_s": n.yaw_per_sqrt_s * ry,
        "contact_distance_sigma": cfg.contact_distance_sigma * float(np.sqrt(scales.get("contact_d", 1.0))),
        "contact_normal_sigma": cfg.contact_normal_sigma * (rn if fixed_sigma > 0 else 1.0),
        "contact_normal_gain": cfg.contact_normal_gain * (rn if own_sigma > 0 else 1.0),
        "contacts_own_normal_sigma": float(own_sigma), "contacts_fixed_normal_sigma": float(fixed_sigma),
    }
