"""Localize a recorded run with the collision-factor smoother: batch, iSAM2 or fixed-lag.

Online methods replay the run message by message in time order (odometry, IMU, contacts) through
:class:`~graphbounce.smoother.online.OnlineSmoother`. ``batch`` builds the same keyframe graph
with an incremental pass (which also initialises contact keyframes from contact hypotheses), then
optimises the whole graph with Gauss-Newton (or LM) and, at ambiguous contacts, re-solves from each
alternative hypothesis and keeps the solution with the lowest total graph error.
"""

from __future__ import annotations

import heapq
import time
from typing import Any

import gtsam
import numpy as np

from factors.gtsam_factors import calibrated_between_factor, contact_distance_factor, contact_normal_factor, free_space_factor, robust_noise
from graphbounce.contacts import ResolvedContacts, truth_contacts  # noqa: F401 (truth_contacts: re-exported)
from graphbounce.contacts import resolve_contacts as _resolve
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between, compose
from graphbounce.estimate import Estimate
from graphbounce.errors import ConfigError, RunError
from graphbounce.run import Contacts, Run
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.online import C, X, OnlineSmoother, body_to_map_cov
from graphbounce.smoother.preintegration import corrected_delta, densify, densify_cov

METHODS = ("batch", "isam2", "fixed-lag")


def resolve_contacts(run: Run, contacts: Contacts | str | None, detection: Any = None) -> ResolvedContacts:
    """The contacts to feed, from the one resolver :func:`graphbounce.contacts.resolve_contacts`:
    explicit ones, "truth", "bumper", "imu", "none" or None = auto (usable bumper, else the IMU detector)."""
    if contacts is None or isinstance(contacts, str):
        return _resolve(run, contacts or "auto", None, detection)
    return _resolve(run, "auto", contacts, detection)


def replay(run: Run, smoother: OnlineSmoother, contacts: Contacts | None, imu_block_s: float = 0.1) -> None:
    """Feed ``run`` to ``smoother`` in stamp order, message by message.

    IMU samples are handed to the streaming detector in blocks of ``imu_block_s`` (the same samples
    in the same order, before the odometry message that follows them; a contact detected in a block
    is reported at most that late and attached at its own stamp). Contacts come after same-stamp odometry.
    """
    od, imu = run.odom, run.imu
    use_imu = contacts is None and len(imu) > 0
    gyro = smoother.fuse_gyro and len(imu) > 0
    # IMU block boundaries: samples with stamp in (t_odom[i-1], t_odom[i]] go before odometry i
    cut = np.searchsorted(imu.t, od.t, side="right") if (use_imu or gyro) else None
    jg = 0
    streams: list[Any] = [zip(od.t.tolist(), [1] * len(od), range(len(od)))]
    if contacts is not None and len(contacts):
        streams.append(zip(contacts.t.tolist(), [2] * len(contacts), range(len(contacts))))
    j = 0
    for t, kind, i in heapq.merge(*streams):
        if kind == 1:
            if gyro and cut is not None and cut[i] > jg:
                smoother.add_gyro(imu.t[jg : cut[i]], imu.gyro[jg : cut[i], 2])
                jg = int(cut[i])
            if use_imu and cut is not None and cut[i] > j and (imu.t[cut[i] - 1] - imu.t[j] >= imu_block_s or i == len(od) - 1):
                smoother.add_imu(imu.t[j : cut[i]], imu.acc[j : cut[i]], None)
                j = int(cut[i])
            smoother.add_odometry(t, od.pose[i], od.twist[i])
        else:
            smoother.add_contact(t, contacts.direction[i])  # type: ignore[union-attr]
    if use_imu and cut is not None and j < len(imu):
        smoother.add_imu(imu.t[j:], imu.acc[j:], None)


def _reinit_from(sm: OnlineSmoother, values: gtsam.Values, kp: int, k0: int, new: np.ndarray, calib: np.ndarray | None) -> gtsam.Values:
    """Copy of ``values`` re-initialised for a contact hypothesis: X(k0) = ``new``, later keyframes by
    dead reckoning from it (the preintegrated odometry, calibration-corrected), keyframes after the
    previous contact ``kp`` ramp linearly from their value to the dead-reckoned one (all of 0..k0
    dead-reckoned backwards when kp < 0)."""
    out = gtsam.Values(values)
    z = [corrected_delta(b.delta, b.jac, calib) if calib is not None else b.delta for b in sm.betweens]
    q = np.asarray(new, float)
    out.update(X(k0), gtsam.Pose2(*q))
    for k in range(k0 + 1, sm.num_keyframes):
        q = compose(q, z[k - 1])
        out.update(X(k), gtsam.Pose2(*q))
    q = np.asarray(new, float)
    for k in range(k0 - 1, max(kp, -1), -1):
        q = compose(q, between(z[k], np.zeros(3)))  # X(k) = X(k+1) * z_k^-1
        p = values.atPose2(X(k))
        pa = np.array([p.x(), p.y(), p.theta()])
        a = 1.0 if kp < 0 else (k - kp) / (k0 - kp)
        d = q - pa
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        out.update(X(k), gtsam.Pose2(*(pa + a * d)))
    return out


def _optimize(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, cfg: SmootherConfig, optimizer: str | None = None) -> gtsam.Values:
    opt = optimizer or cfg.batch_optimizer
    if opt == "gn":
        p = gtsam.GaussNewtonParams()
        p.setMaxIterations(cfg.batch_max_iterations)
        p.setRelativeErrorTol(1e-6)
        return gtsam.GaussNewtonOptimizer(graph, values, p).optimize()
    if opt == "lm":
        p = gtsam.LevenbergMarquardtParams()
        p.setMaxIterations(cfg.batch_max_iterations)
        p.setRelativeErrorTol(1e-6)
        return gtsam.LevenbergMarquardtOptimizer(graph, values, p).optimize()
    raise ConfigError(f"SmootherConfig.batch_optimizer: expected 'gn' or 'lm', got {cfg.batch_optimizer!r}")


NOISE_COMPONENTS = ("odom_t", "odom_y", "contact_d", "contact_n")


def batch_solve(sm: OnlineSmoother, start: gtsam.Values | None = None,
                scales: dict[str, float] | None = None) -> tuple[gtsam.Values, dict[str, Any]]:
    """Batch-optimise the smoother's whole graph, robustly.

    1. Hypotheses: on a fast surrogate graph (native between factors with the calibration frozen at
       its current estimate, contact noise widened by ``hypothesis_widen`` for wider basins on the
       non-smooth ESDF) re-solve from each alternative contact hypothesis; keep the lowest error.
    2. Outliers: a contact whose own factors cost more than ``outlier_check`` is removed if the
       graph error without it drops by more than ``outlier_drop`` (a false detection).
    3. Polish on the true graph (calibration variable, true noise) with GN (or LM).

    Args:
        sm: an OnlineSmoother that has consumed the run (its graph and estimate).
        start: initial values (default: the incremental estimate).
        scales: noise variance scales {"odom_t", "odom_y", "contact_d", "contact_n"} relative to the
            config (default: the smoother's online odometry scales, contacts 1).

    Returns:
        (values, info) with info["error"], ["alternatives_tried"], ["alternatives_taken"],
        ["outliers_removed"], ["graph"], ["active"] (per contact record, then per gate-rejected
        contact with a keyframe: in the final graph), ["scales"].
    """
    cfg = sm.cfg
    sc = {"odom_t": float(sm.noise_scale[0]), "odom_y": float(sm.noise_scale[1]), "contact_d": 1.0, "contact_n": 1.0}
    sc.update(scales or {})
    st, sy = sc["odom_t"], sc["odom_y"]
    n_acc = len(sm.contacts)
    # gate-rejected contacts (with a keyframe) join the hypothesis comparison: if the online estimate
    # is in a wrong basin they are the evidence for the right one; they stay only if consistent after it
    contacts = [(r.k, r.direction) for r in sm.contacts] + [(r.k, r.direction) for r in sm.contacts_rejected if r.k >= 0]
    init = start if start is not None else sm.estimate_values()
    calib = np.asarray(init.atVector(C(0))) if cfg.calibration and init.exists(C(0)) else None

    def contact_factors(scale: float, k: int, f: np.ndarray) -> list[Any]:
        nd = robust_noise(cfg.contact_distance_sigma * scale * np.sqrt(sc["contact_d"]), 1, cfg.robust, cfg.robust_k)
        nn = robust_noise(cfg.contact_normal_sigma * scale * np.sqrt(sc["contact_n"]), 2, cfg.robust, cfg.robust_k)
        return [contact_distance_factor(X(k), sm.esdf, nd), contact_normal_factor(X(k), sm.esdf, f, nn)]

    n_free = robust_noise(cfg.free_space_sigma, 1, None)

    def build(scale: float, native: bool, active: list[bool], window: tuple[int, int] | None = None,
              anchor: gtsam.Values | None = None) -> gtsam.NonlinearFactorGraph:
        ka, kb = window if window is not None else (0, sm.num_keyframes - 1)
        inside = lambda k: ka <= k <= kb  # noqa: E731
        g = gtsam.NonlinearFactorGraph()
        if ka == 0:
            g.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*sm.initial_pose), gtsam.noiseModel.Gaussian.Covariance(sm.initial_cov)))
        if not native and calib is not None:
            g.add(gtsam.PriorFactorVector(C(0), np.zeros(len(calib)), gtsam.noiseModel.Diagonal.Sigmas(np.asarray(cfg.calib_sigmas, float))))
        for b in sm.betweens:
            if inside(b.i) and inside(b.j):
                nm = gtsam.noiseModel.Gaussian.Covariance(b.cov(st, sy))
                if native or calib is None:
                    z = corrected_delta(b.delta, b.jac, calib) if calib is not None else b.delta
                    g.add(gtsam.BetweenFactorPose2(X(b.i), X(b.j), gtsam.Pose2(*z), nm))
                else:
                    g.add(calibrated_between_factor(X(b.i), X(b.j), C(0), b.delta, b.jac, nm))
        for k, m in zip(sm.free_space_keys, sm.free_space_margins):
            if inside(k):
                g.add(free_space_factor(X(k), sm.esdf, n_free, m))
        if window is not None and anchor is not None:
            tight = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-3]))
            for k in {ka, kb}:
                if k > 0 and not (k == kb and kb == sm.num_keyframes - 1):
                    g.add(gtsam.PriorFactorPose2(X(k), anchor.atPose2(X(k)), tight))
        for (k, f), a in zip(contacts, active):
            if a and inside(k):
                for fac in contact_factors(scale, k, f):
                    g.add(fac)
        return g

    use_windows = sm.num_keyframes > cfg.batch_window_keyframes

    def window_of(ci: int) -> tuple[int, int] | None:
        if not use_windows:
            return None
        ks = sorted(k for k, _ in contacts)
        i = ks.index(contacts[ci][0])
        ka = ks[i - 2] if i >= 2 else 0
        kb = ks[i + 2] if i + 2 < len(ks) else sm.num_keyframes - 1
        return ka, kb

    def sub(v: gtsam.Values, w: tuple[int, int] | None) -> gtsam.Values:
        if w is None:
            return v
        out = gtsam.Values()
        for k in range(w[0], w[1] + 1):
            out.insert(X(k), v.atPose2(X(k)))
        return out

    def merge(v: gtsam.Values, part: gtsam.Values, w: tuple[int, int] | None) -> gtsam.Values:
        if w is None:
            return part
        out = gtsam.Values(v)
        for k in range(w[0], w[1] + 1):
            out.update(X(k), part.atPose2(X(k)))
        return out

    def poses_only(v: gtsam.Values) -> gtsam.Values:
        if calib is None:
            return v
        out = gtsam.Values()
        for k in range(sm.num_keyframes):
            out.insert(X(k), v.atPose2(X(k)))
        return out

    active = [True] * len(contacts)
    best = poses_only(init)
    tried = taken = removed = 0
    if cfg.batch_hypotheses and any(len(r.hypotheses) >= 2 for r in sm.contacts):
        wide_full = build(cfg.hypothesis_widen, True, active)
        best = _optimize(wide_full, best, cfg)
        for ci, r in enumerate(sm.contacts):
            kp = sm.contacts[ci - 1].k if ci > 0 else -1
            if not cfg.batch_hypotheses:
                break
            if len(r.hypotheses) < 2:
                continue
            w = window_of(ci)
            wide = wide_full if w is None else build(cfg.hypothesis_widen, True, active, w, best)
            best_err = wide.error(sub(best, w))
            cur = best.atPose2(X(r.k))
            cur_a = np.array([cur.x(), cur.y(), cur.theta()])
            for h in r.hypotheses:
                if np.hypot(*(h.pose[:2] - cur_a[:2])) < 0.15:
                    continue
                tried += 1
                kp_w = kp if (w is None or kp < 0) else max(kp, w[0])
                start_v = sub(_reinit_from(sm, best, kp_w, r.k, h.pose, calib), w)
                if w is not None and w[1] < sm.num_keyframes - 1:
                    start_v.update(X(w[1]), best.atPose2(X(w[1])))
                cand = _optimize(wide, start_v, cfg, cfg.hypothesis_optimizer)
                err = wide.error(cand)
                if err < best_err - 1e-6:
                    best, best_err = merge(best, cand, w), err
                    taken += 1
                    cur = best.atPose2(X(r.k))
                    cur_a = np.array([cur.x(), cur.y(), cur.theta()])
    if len(contacts) > n_acc:
        for ci in range(n_acc, len(contacts)):
            k, fd = contacts[ci]
            active[ci] = sum(f.error(best) for f in contact_factors(1.0, k, fd)) < cfg.outlier_check
    if cfg.outlier_check < float("inf") and contacts:
        g = build(1.0, True, active)
        best = _optimize(g, best, cfg)
        own = [sum(f.error(best) for f in contact_factors(1.0, k, fd)) for k, fd in contacts]
        checks = 0
        for ci in np.argsort(own)[::-1]:
            if not active[ci]:
                continue
            if own[ci] < cfg.outlier_check or checks >= cfg.outlier_max_checks or removed >= max(1, int(cfg.outlier_max_fraction * len(contacts))):
                break
            checks += 1
            w = window_of(int(ci))
            g1 = g if w is None else build(1.0, True, active, w, best)
            err = g1.error(sub(best, w))
            trial = list(active)
            trial[ci] = False
            g2 = build(1.0, True, trial, w, best)
            cand = _optimize(g2, sub(best, w), cfg)
            e2 = g2.error(cand)
            if err - e2 > cfg.outlier_drop:
                active, best = trial, merge(best, cand, w)
                removed += 1
                if w is None:
                    g = g2
    graph = build(1.0, False, active)
    if calib is not None:
        best = gtsam.Values(best)
        best.insert(C(0), init.atVector(C(0)))
    best = _optimize(graph, best, cfg)
    best_err = graph.error(best)
    return best, {"error": float(best_err), "alternatives_tried": tried, "alternatives_taken": taken, "outliers_removed": removed,
                  "graph": graph, "active": active, "scales": dict(sc)}


def fit_noise(sm: OnlineSmoother, values: gtsam.Values, active: list[bool], scales: dict[str, float],
              measured: bool = False) -> dict[str, Any]:
    """Noise self-calibration of a solved batch graph (see :mod:`graphbounce.smoother.variance`).

    Iterates: the batch graph (with the calibration variable: it absorbs part of the residual and
    must take its share of the redundancy) built with the current variance scales, Gauss-Newton
    solve, one VCE update, until every scale changes by less than ``noise_fit_tol`` or
    ``noise_fit_iterations`` re-solves.

    Args:
        sm: the smoother that consumed the run; values: a batch solution; active: the contacts in
            it (as ``batch_solve``'s info["active"]); scales: starting variance scales; measured: the
            odometry white noise was measured (its prior weighs ``noise_prior_dof_measured``).

    Returns:
        {"scales": {component: variance scale}, "iterations", "converged", "redundancy": {component: r}}.
    """
    from graphbounce.smoother.variance import ScaledFactor, update_scales, vce_step

    cfg = sm.cfg
    contacts = [(r.k, r.direction) for r in sm.contacts] + [(r.k, r.direction) for r in sm.contacts_rejected if r.k >= 0]
    calib = np.asarray(values.atVector(C(0))) if cfg.calibration and values.exists(C(0)) else None
    cur = gtsam.Values()
    for k in range(sm.num_keyframes):
        cur.insert(X(k), values.atPose2(X(k)))
    if calib is not None:
        cur.insert(C(0), calib)
    sc = dict(scales)
    stats: dict[str, Any] = {}
    converged = False
    it = 0
    eps = np.eye(3) * 1e-10
    n_free = robust_noise(cfg.free_space_sigma, 1, None)
    for it in range(1, cfg.noise_fit_iterations + 1):
        g = gtsam.NonlinearFactorGraph()
        scaled: list[ScaledFactor] = []
        g.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*sm.initial_pose), gtsam.noiseModel.Gaussian.Covariance(sm.initial_cov)))
        if calib is not None:
            g.add(gtsam.PriorFactorVector(C(0), np.zeros(len(calib)), gtsam.noiseModel.Diagonal.Sigmas(np.asarray(cfg.calib_sigmas, float))))
        for b in sm.betweens:
            scaled.append(ScaledFactor(int(g.size()), ("odom_t", "odom_y", None), (b.cov_t, b.cov_y, b.cov_i + eps)))
            nm = gtsam.noiseModel.Gaussian.Covariance(b.cov(sc["odom_t"], sc["odom_y"]))
            if calib is not None:
                g.add(calibrated_between_factor(X(b.i), X(b.j), C(0), b.delta, b.jac, nm))
            else:
                g.add(gtsam.BetweenFactorPose2(X(b.i), X(b.j), gtsam.Pose2(*b.delta), nm))
        for k, m in zip(sm.free_space_keys, sm.free_space_margins):
            g.add(free_space_factor(X(k), sm.esdf, n_free, m))
        nd = robust_noise(cfg.contact_distance_sigma * np.sqrt(sc["contact_d"]), 1, cfg.robust, cfg.robust_k)
        nn = robust_noise(cfg.contact_normal_sigma * np.sqrt(sc["contact_n"]), 2, cfg.robust, cfg.robust_k)
        for (k, f), a in zip(contacts, active):
            if a:
                scaled.append(ScaledFactor(int(g.size()), ("contact_d",), (np.eye(1),), robust=True))
                g.add(contact_distance_factor(X(k), sm.esdf, nd))
                scaled.append(ScaledFactor(int(g.size()), ("contact_n",), (np.eye(2),), robust=True, rank=1))
                g.add(contact_normal_factor(X(k), sm.esdf, f, nn))
        cur = _optimize(g, cur, cfg)
        stats = vce_step(g, cur, scaled, sc)
        nu_o = cfg.noise_prior_dof_measured if measured else cfg.noise_prior_dof
        dof = {"odom_t": nu_o, "odom_y": nu_o, "contact_d": cfg.noise_prior_dof, "contact_n": cfg.noise_prior_dof}
        new = update_scales(stats, sc, dof, cfg.noise_scale_bounds, cfg.noise_fit_relax)
        change = max(abs(np.log(new[k] / sc[k])) for k in new)
        sc = new
        if change < np.log1p(cfg.noise_fit_tol):
            converged = True
            break
    if calib is not None:
        sm.calib = np.asarray(cur.atVector(C(0)))
    return {"scales": sc, "iterations": it, "converged": converged,
            "redundancy": {k: float(v.redundancy) for k, v in stats.items()}}


def noise_report(cfg: SmootherConfig, scales: dict[str, float]) -> dict[str, float]:
    """Fitted noise values in physical units from variance scales (relative to ``cfg``):
    the odometry white noise (the four ``OdometryNoise`` rates) and the contact sigmas."""
    n = cfg.odometry_noise
    rt, ry = float(np.sqrt(scales["odom_t"])), float(np.sqrt(scales["odom_y"]))
    return {
        "odom_translation_scale": rt, "odom_heading_scale": ry,
        "xy_per_sqrt_m": n.xy_per_sqrt_m * rt, "xy_per_sqrt_s": n.xy_per_sqrt_s * rt,
        "yaw_per_sqrt_m": n.yaw_per_sqrt_m * ry, "yaw_per_sqrt_s": n.yaw_per_sqrt_s * ry,
        "contact_distance_sigma": cfg.contact_distance_sigma * float(np.sqrt(scales.get("contact_d", 1.0))),
        "contact_normal_sigma": cfg.contact_normal_sigma * float(np.sqrt(scales.get("contact_n", 1.0))),
    }


def localize_run(
    run: Run,
    esdf: ESDF,
    method: str = "isam2",
    config: SmootherConfig | None = None,
    contacts: Contacts | str | None = None,
    covariance: bool = True,
) -> Estimate:
    """Localize ``run`` on ``esdf`` with the collision-factor smoother.

    Args:
        run: the recorded or simulated run (needs ``initial_pose``).
        esdf: the map's ESDF.
        method: "batch", "isam2" or "fixed-lag".
        config: smoother configuration.
        contacts: contact source: a :class:`Contacts`, "truth", "bumper", "imu" or None (auto:
            bumper if present, else the IMU detector).
        covariance: compute per-keyframe marginal covariances (map frame) for ``Estimate.cov``.

    Returns:
        an :class:`Estimate` with poses at every odometry stamp, (N, 2, 2) map-frame covariance,
        and extras ``keyframe_t``, ``keyframe_pose``, ``contacts`` (used contact positions/normals).

    Raises:
        ConfigError: unknown method. RunError: the run has no initial pose or no odometry.
    """
    if method not in METHODS:
        raise ConfigError(f"localize: method must be one of {METHODS}, got {method!r}")
    if run.initial_pose is None:
        raise RunError(f"{run.source}: no initial pose (/initialpose topic or --initial-pose X Y YAW)")
    if len(run.odom) < 2:
        raise RunError(f"{run.source}: needs at least 2 odometry messages, got {len(run.odom)}")
    cfg = config or SmootherConfig()
    t0 = time.perf_counter()
    resolved = resolve_contacts(run, contacts, cfg.detection)
    feed, source = resolved.contacts, resolved.source
    if feed is not None and len(feed) and cfg.contact_timing == "pulse-end" and len(run.imu):
        from graphbounce.smoother.timing import pulse_end_times

        feed = Contacts(pulse_end_times(run.imu, feed.t, feed.direction), feed.direction, feed.magnitude, feed.source)
    if feed is None and method == "batch" and len(run.imu):
        from graphbounce.detection import detect_contacts  # vectorised detector for recorded runs

        feed = detect_contacts(run.imu)
    heading = cfg.heading_source
    heading_info: dict[str, Any] = {}
    if heading == "auto":
        from graphbounce.smoother.gyro import detect_heading_source

        hs = detect_heading_source(run.odom, run.imu)
        heading = hs.source
        heading_info = {"standstill_intervals": hs.standstill_intervals, "odom_std": hs.odom_std, "gyro_std": hs.gyro_std,
                        "correlation": hs.correlation, "reason": hs.reason, "odom_density": hs.odom_density,
                        "gyro_density": hs.gyro_white_density}
    if heading == "wheels":
        from dataclasses import replace as _replace

        from graphbounce.smoother.gyro import white_density

        # the heading part of the odometry noise becomes the gyro's white noise (per time): measured
        # from the gyro's own high-frequency content when noise_measure is on, else the profile's
        g_noise = cfg.gyro_noise
        if cfg.noise_measure and len(run.imu) > 32:
            d = white_density(run.imu.t, run.imu.gyro[:, 2])
            if np.isfinite(d):
                g_noise = max(d, 1e-6)
                heading_info["gyro_noise_measured"] = g_noise
        if cfg.calibration:
            cfg = _replace(cfg, calibrated_noise=_replace(cfg.calibrated_noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=g_noise))
        else:
            cfg = _replace(cfg, noise=_replace(cfg.noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=g_noise))
    cfg = _with_heading(cfg, heading)
    measured: dict[str, Any] = {}
    if cfg.noise_measure:
        from dataclasses import replace as _replace

        from graphbounce.smoother.variance import measure_odometry_noise

        m = measure_odometry_noise(run.odom.t, run.odom.pose)
        if m is not None:
            measured = {"vel_sigma": m.vel_sigma, "yaw_rate_sigma": m.yaw_rate_sigma, "dt": m.dt,
                        "xy_per_sqrt_s": m.xy_per_sqrt_s, "yaw_per_sqrt_s": m.yaw_per_sqrt_s}
            base = cfg.odometry_noise
            yaw = base.yaw_per_sqrt_s if heading == "wheels" else max(m.yaw_per_sqrt_s, 1e-5)
            new = _replace(base, xy_per_sqrt_s=max(m.xy_per_sqrt_s, 1e-5), yaw_per_sqrt_s=yaw,
                xy_per_sqrt_m=base.xy_per_sqrt_m * cfg.noise_measure_distance, yaw_per_sqrt_m=base.yaw_per_sqrt_m * cfg.noise_measure_distance)
            # the whole run is measured once here; the smoother does not re-measure
            cfg = _replace(cfg, noise_measure=False, **({"calibrated_noise": new} if cfg.calibration else {"noise": new}))
    mode = "fixed-lag" if method == "fixed-lag" else "isam2"
    if method == "batch" and (cfg.batch_incremental == "fixed-lag" or (cfg.batch_incremental == "auto" and run.duration > cfg.batch_auto_fixed_lag_s)):
        mode = "fixed-lag"  # bounded-cost initialisation for long runs; the batch solve is global
    sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, cfg, mode=mode)
    replay(run, sm, feed)
    info: dict[str, Any] = {}
    kf_t = np.asarray(sm.kf_t)
    fit: dict[str, Any] | None = None
    if method == "batch":
        vals, info = batch_solve(sm)
        if cfg.noise_fit:
            fit = fit_noise(sm, vals, info["active"], info["scales"], measured=bool(measured))
            vals, info = batch_solve(sm, scales=fit["scales"])
        if not covariance:
            info.pop("graph")
        kf_pose = np.array([[p.x(), p.y(), p.theta()] for p in (vals.atPose2(X(k)) for k in range(sm.num_keyframes))])
        kf_cov = None
        if covariance:
            marg = gtsam.Marginals(info.pop("graph"), vals)
            kf_cov = np.array([body_to_map_cov(marg.marginalCovariance(X(k)), kf_pose[k, 2]) for k in range(sm.num_keyframes)])
            kf_yaw = np.array([marg.marginalCovariance(X(k))[2, 2] for k in range(sm.num_keyframes)])
    else:
        _, kf_pose = sm.trajectory()
        kf_cov = None
        if covariance:
            c3 = [sm.marginal3(k) if mode == "isam2" else sm.kf_cov[k] for k in range(sm.num_keyframes)]
            kf_cov = np.array([body_to_map_cov(c, kf_pose[k, 2]) for k, c in enumerate(c3)])
            kf_yaw = np.array([c[2, 2] for c in c3])
    ot, op = sm.corrected_odometry()
    if len(ot) != len(run.odom):  # out-of-order messages were skipped: fall back to the raw stream
        op = run.odom.pose
    pose = densify(kf_t, kf_pose, sm.keyframe_odometry(), run.odom.t, op)
    cov = densify_cov(kf_t, kf_cov, run.odom.t) if kf_cov is not None else None
    yaw_var = np.interp(run.odom.t, kf_t, kf_yaw) if kf_cov is not None else None
    runtime = time.perf_counter() - t0
    scales = fit["scales"] if fit is not None else {"odom_t": float(sm.noise_scale[0]), "odom_y": float(sm.noise_scale[1]),
                                                    "contact_d": 1.0, "contact_n": 1.0}
    noise = {"method": "vce" if fit is not None else ("online" if cfg.noise_adapt else "prior"), **noise_report(cfg, scales),
             "measured_white": measured}
    if fit is not None:
        noise.update({"iterations": fit["iterations"], "converged": fit["converged"], "redundancy": fit["redundancy"]})
    if measured:
        # the fitted random walk at the run's mean speed as a per-interval white noise: the units
        # of the simulator's odom_vel_noise / odom_yaw_rate_noise
        op_ = run.odom.pose
        speed = float(np.sum(np.hypot(*np.diff(op_[:, :2], axis=0).T)) / max(run.odom.t[-1] - run.odom.t[0], 1e-9))
        noise["mean_speed"] = speed
        noise["odom_vel_sigma"] = float(np.sqrt((noise["xy_per_sqrt_s"] ** 2 + noise["xy_per_sqrt_m"] ** 2 * speed) / measured["dt"]))
        noise["odom_yaw_rate_sigma"] = float(np.sqrt((noise["yaw_per_sqrt_s"] ** 2 + noise["yaw_per_sqrt_m"] ** 2 * speed) / measured["dt"]))
    noise = _plain(noise)
    rejected = [{"t": r.t, "cost": r.cost, "reason": r.reason} for r in sm.contacts_rejected]
    if method == "batch":
        # gate-rejected contacts with a keyframe were re-tested in the batch: some re-admitted
        n_acc = len(sm.contacts)
        re_ok = [r for r, a in zip([r for r in sm.contacts_rejected if r.k >= 0], info["active"][n_acc:]) if a]
        rejected = [d for d, r in zip(rejected, sm.contacts_rejected) if r not in re_ok]
        rejected += [{"t": r.t, "cost": float("nan"), "reason": "outlier"} for r, a in zip(sm.contacts, info["active"][:n_acc]) if not a]
    reasons: dict[str, int] = {}
    for d in rejected:
        reasons[d["reason"]] = reasons.get(d["reason"], 0) + 1
    used = []
    batch_used = [c for c, a in zip(sm.contacts, info["active"]) if a] if method == "batch" else sm.contacts
    for c in batch_used:
        p = kf_pose[c.k]
        n, _ = esdf.normal(p[:2])
        used.append({"t": c.t, "keyframe": c.k, "position": p[:2].tolist(), "normal": n.tolist(),
                     "direction_body": c.direction.tolist(), "hypotheses": len(c.hypotheses)})
    n_used = int(sum(info["active"])) if method == "batch" else len(sm.contacts)
    return Estimate(
        method=method,
        t=run.odom.t.copy(),
        pose=pose,
        cov=cov,
        yaw_var=yaw_var,
        keyframes=sm.num_keyframes,
        contacts_detected=sm.contacts_detected,
        contacts_used=n_used,
        runtime_s=runtime,
        extras={"keyframe_t": kf_t, "keyframe_pose": kf_pose, "contacts": used, "contact_source": source,
                "contact_report": resolved.report(n_used, {f"smoother: {k}": v for k, v in reasons.items()}),
                "free_space_factors": len(sm.free_space_keys),
                "contacts_rejected": rejected, "rejection_reasons": reasons, "batch": info,
                "noise": noise, "calibration": _calibration(sm, vals if method == "batch" else None),
                "heading_source": heading, "heading_evidence": heading_info,
                "impact_windows": [{"t": a, "duration_s": b - a, "removed_m": r} for a, b, r in sm.impact_windows],
                "update_ms": np.asarray(sm.update_times) * 1e3},
    )


def _calibration(sm: OnlineSmoother, values: gtsam.Values | None) -> list[float] | None:
    """The odometry calibration estimate (forward scale, lateral scale, yaw-rate scale, yaw-rate bias rad/s)."""
    if not sm.cfg.calibration:
        return None
    if values is not None and values.exists(C(0)):
        return [float(v) for v in values.atVector(C(0))]
    return [float(v) for v in sm.calib]


def _with_heading(cfg: SmootherConfig, heading: str) -> SmootherConfig:
    from dataclasses import replace as _replace

    return _replace(cfg, heading_source=heading) if cfg.heading_source != heading else cfg


def _plain(x: Any) -> Any:
    """JSON-safe copy: numpy scalars to float, non-finite to None."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (bool, int, str)) or x is None:
        return x
    v = float(x)
    return v if np.isfinite(v) else None
