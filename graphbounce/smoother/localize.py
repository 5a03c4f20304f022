"""Localize a recorded run with the collision-factor smoother: batch, iSAM2 or fixed-lag.

The run-level driver: resolve the contacts, choose the heading source and odometry noise, replay
the run message by message in time order (odometry, IMU, contacts) through
:class:`~graphbounce.smoother.online.OnlineSmoother`, and densify its keyframes into an
:class:`~graphbounce.estimate.Estimate`. ``batch`` builds the same keyframe graph with that
incremental pass (which also initialises contact keyframes from contact hypotheses), then solves
the whole graph with :func:`graphbounce.smoother.batch.batch_solve` (alternative hypotheses at
ambiguous contacts, outlier test) and, with ``noise_fit``, :func:`~graphbounce.smoother.batch.fit_noise`.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import replace as _replace_cfg
from typing import Any

import gtsam
import numpy as np

from graphbounce.contacts import ResolvedContacts, truth_contacts  # noqa: F401 (truth_contacts: re-exported)
from graphbounce.contacts import align_imu_clock
from graphbounce.contacts import resolve_contacts as _resolve
from graphbounce.core.esdf import ESDF
from graphbounce.core.gyro import white_density
from graphbounce.core.heading import decide_heading
from graphbounce.core.impact import pulse_travel
from graphbounce.core.types import FloatArray
from graphbounce.estimate import Estimate
from graphbounce.errors import ConfigError, RunError
from graphbounce.run import Contacts, Run
from graphbounce.smoother.batch import BatchResult, batch_solve, fit_noise, linearize_own, noise_report
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C, X, body_to_map_cov
from graphbounce.smoother.linsolve import marginals
from graphbounce.smoother.online import OnlineSmoother
from graphbounce.smoother.preintegration import densify, densify_cov
from graphbounce.smoother.restarts import calibration_prior_check, calibration_restarts

METHODS = ("batch", "isam2", "fixed-lag")


def resolve_contacts(run: Run, contacts: Contacts | str | None, detection: Any = None) -> ResolvedContacts:
    """The contacts to feed, from the one resolver :func:`graphbounce.contacts.resolve_contacts`:
    explicit ones, "truth", "bumper", "imu", "none" or None = auto (usable bumper, else the IMU detector)."""
    if contacts is None or isinstance(contacts, str):
        return _resolve(run, contacts or "auto", None, detection)
    return _resolve(run, "auto", contacts, detection)


def replay(run: Run, smoother: OnlineSmoother, contacts: Contacts | None, imu_block_s: float = 0.1,
           pulses: FloatArray | None = None) -> None:
    """Feed ``run`` to ``smoother`` in stamp order, message by message.

    IMU samples are handed to the streaming detector in blocks of ``imu_block_s`` (the same samples
    in the same order, before the odometry message that follows them; a contact detected in a block
    is reported at most that late and attached at its own stamp). Contacts come after same-stamp
    odometry. ``pulses`` (K, 3), one row per contact (:func:`contact_pulses`: pulse start s, travel m,
    velocity change m/s): each contact carries its velocity change, and a row with a finite start
    before its contact's stamp is fed at that start (:meth:`OnlineSmoother.add_impact_pulse`).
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
        if pulses is not None:
            ps = [i for i in range(len(contacts)) if np.isfinite(pulses[i, 0]) and pulses[i, 0] < contacts.t[i]]
            streams.append(zip([float(pulses[i, 0]) for i in ps], [0] * len(ps), ps))
    j = 0
    for t, kind, i in heapq.merge(*streams):
        if kind == 0:
            smoother.add_impact_pulse(t, float(contacts.t[i]), contacts.direction[i], float(pulses[i, 1]), float(pulses[i, 2]))  # type: ignore[index,union-attr]
        elif kind == 1:
            if gyro and cut is not None and cut[i] > jg:
                smoother.add_gyro(imu.t[jg : cut[i]], imu.gyro[jg : cut[i], 2])
                jg = int(cut[i])
            if use_imu and cut is not None and cut[i] > j and (imu.t[cut[i] - 1] - imu.t[j] >= imu_block_s or i == len(od) - 1):
                smoother.add_imu(imu.t[j : cut[i]], imu.acc[j : cut[i]], None)
                j = int(cut[i])
            smoother.add_odometry(t, od.pose[i], od.twist[i])
        else:
            sig = contacts.direction_sigma  # type: ignore[union-attr]
            smoother.add_contact(t, contacts.direction[i], None if sig is None else float(sig[i]),  # type: ignore[union-attr]
                                 None if pulses is None else float(pulses[i, 2]))
    if use_imu and cut is not None and j < len(imu):
        smoother.add_imu(imu.t[j:], imu.acc[j:], None)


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
    run = align_imu_clock(run)[0]  # the IMU on the odometry's clock: contacts, pulses and gyro in one time
    resolved = resolve_contacts(run, contacts, cfg.detection)
    feed, source = resolved.contacts, resolved.source
    pulses = None
    if feed is not None and len(feed) and len(run.imu):
        from graphbounce.smoother.timing import pulse_end_times

        from dataclasses import replace as _replace

        t_end = pulse_end_times(run.imu, feed.t, feed.direction)
        pulses = contact_pulses(run, feed.t, t_end, feed.direction)
        if cfg.contact_timing == "pulse-end":
            feed = _replace(feed, t=t_end)  # keeps the direction sigmas
        else:
            pulses[:, 0] = np.nan  # a contact at its onset opens its window there: no pulse window before it
    if feed is None and method == "batch" and len(run.imu):
        from graphbounce.detection import detect_contacts  # vectorised detector for recorded runs

        feed = detect_contacts(run.imu)
    decision = decide_heading(run.odom, run.imu, cfg.heading_source, estimate_bias=cfg.gyro_bias_standstill)
    heading = decision.source
    heading_info: dict[str, Any] = decision.report()
    g_noise = measured_gyro_noise(cfg, run.imu.t, run.imu.gyro[:, 2]) if heading == "wheels" else None
    if g_noise is not None:
        heading_info["gyro_noise_measured"] = g_noise
    bias = (decision.bias.bias, decision.bias.sigma) if decision.bias is not None else None
    cfg = heading_config(cfg, heading, g_noise, bias)
    measured: dict[str, Any] = {}
    if cfg.noise_measure:
        from dataclasses import replace as _replace

        from graphbounce.smoother.variance import measure_odometry_noise

        m = measure_odometry_noise(run.odom.t, run.odom.pose)
        if m is not None:
            measured = {"vel_sigma": m.vel_sigma, "yaw_rate_sigma": m.yaw_rate_sigma, "dt": m.dt,
                        "xy_per_sqrt_s": m.xy_per_sqrt_s, "yaw_per_sqrt_s": m.yaw_per_sqrt_s}
            from graphbounce.core.noise import noise_from_white

            new = noise_from_white(cfg.odometry_noise, m, cfg.noise_measure_distance, keep_yaw=heading == "wheels")
            # the whole run is measured once here; the smoother does not re-measure
            cfg = _replace(cfg, noise_measure=False, **({"calibrated_noise": new} if cfg.calibration else {"noise": new}))
    mode = "fixed-lag" if method == "fixed-lag" else "isam2"
    if method == "batch" and (cfg.batch_incremental == "fixed-lag" or (cfg.batch_incremental == "auto" and run.duration > cfg.batch_auto_fixed_lag_s)):
        mode = "fixed-lag"  # bounded-cost initialisation for long runs; the batch solve is global
    # the batch solve restarts its own solution: its incremental pass needs no online restarts
    pass_cfg = _replace_cfg(cfg, online_calib_restarts=0.0) if method == "batch" else cfg
    sm = OnlineSmoother(esdf, run.initial_pose, run.initial_cov, pass_cfg, mode=mode, marginals=method != "batch")
    replay(run, sm, feed, pulses=pulses)
    kg = sm.keyframe_graph
    res: BatchResult | None = None
    kf_t = np.asarray(sm.kf_t)
    fit = None
    restart: dict[str, Any] = {}
    if method == "batch":
        res = batch_solve(kg, sm.estimate_values())
        # a calibration far from its prior is re-solved from the prior before the noise fit sees it
        res, check = calibration_prior_check(kg, res)
        moved = check is not None and check.taken
        if cfg.noise_fit:
            fit = fit_noise(kg, res.values, res.active, res.scales, measured=bool(measured))
            if fit.calib is not None:
                sm.calib = fit.calib  # the fixed-lag estimate's calibration: the re-solve starts from the fit's
            start = sm.estimate_values()
            if moved:  # the online estimate is the rejected basin: start from the check's solution
                start = _with_calib(res.values, kg.num_keyframes, fit.calib)
            res = batch_solve(kg, start, scales=fit.scales, readmit=moved)
        # the restarts once, on the final (noise-fitted) solve: the first solve only feeds the noise fit
        res, rep = calibration_restarts(kg, res, cfg.batch_calib_restarts)
        if rep is not None:
            restart.update(rep.summary())
        if check is not None:
            restart["prior_check_first"] = check.summary()
        res, check = calibration_prior_check(kg, res)
        if check is not None:
            restart["prior_check"] = check.summary()
        vals = res.values
        kf_pose = np.array([[p.x(), p.y(), p.theta()] for p in (vals.atPose2(X(k)) for k in range(sm.num_keyframes))])
        kf_cov = None
        if covariance:
            marg = marginals(linearize_own(res.graph, vals), vals)
            kf_cov = np.array([body_to_map_cov(marg.marginalCovariance(X(k)), kf_pose[k, 2]) for k in range(sm.num_keyframes)])
            kf_yaw = np.array([marg.marginalCovariance(X(k))[2, 2] for k in range(sm.num_keyframes)])
    else:
        _, kf_pose = sm.trajectory()
        kf_cov = None
        if covariance:
            c3 = [sm.marginal3(k) for k in range(sm.num_keyframes)]  # fixed-lag: in the window now, else at its edge
            kf_cov = np.array([body_to_map_cov(c, kf_pose[k, 2]) for k, c in enumerate(c3)])
            kf_yaw = np.array([c[2, 2] for c in c3])
    ot, op = sm.corrected_odometry()
    if len(ot) != len(run.odom):  # out-of-order messages were skipped: fall back to the raw stream
        op = run.odom.pose
    pose = densify(kf_t, kf_pose, sm.keyframe_odometry(), run.odom.t, op)
    cov = densify_cov(kf_t, kf_cov, run.odom.t) if kf_cov is not None else None
    yaw_var = np.interp(run.odom.t, kf_t, kf_yaw) if kf_cov is not None else None
    runtime = time.perf_counter() - t0
    scales = fit.scales if fit is not None else kg.default_scales()
    used = [c for c, a in zip(kg.candidate_contacts(), res.active if res is not None else [True] * len(kg.contacts)) if a]
    own = sum(c[2] is not None for c in used)
    noise = {"method": "vce" if fit is not None else ("online" if cfg.noise_adapt else "prior"),
             **noise_report(cfg, scales, own, len(used) - own),
             "measured_white": measured}
    if fit is not None:
        noise.update({"iterations": fit.iterations, "converged": fit.converged, "redundancy": fit.redundancy})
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
    active = res.active if res is not None else []
    if res is not None:
        # gate-rejected contacts with a keyframe were re-tested in the batch: some re-admitted
        n_acc = len(sm.contacts)
        re_ok = [r for r, a in zip([r for r in sm.contacts_rejected if r.k >= 0], active[n_acc:]) if a]
        rejected = [d for d, r in zip(rejected, sm.contacts_rejected) if r not in re_ok]
        rejected += [{"t": r.t, "cost": float("nan"), "reason": "outlier"} for r, a in zip(sm.contacts, active[:n_acc]) if not a]
    reasons: dict[str, int] = {}
    for d in rejected:
        reasons[d["reason"]] = reasons.get(d["reason"], 0) + 1
    used = []
    batch_used = [c for c, a in zip(sm.contacts, active) if a] if res is not None else sm.contacts
    for c in batch_used:
        p = kf_pose[c.k]
        n, _ = esdf.normal(p[:2])
        used.append({"t": c.t, "keyframe": c.k, "position": p[:2].tolist(), "normal": n.tolist(),
                     "direction_body": c.direction.tolist(), "hypotheses": len(c.hypotheses)})
    n_used = int(sum(active)) if res is not None else len(sm.contacts)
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
                "contacts_rejected": rejected, "rejection_reasons": reasons, "batch": res.summary() if res is not None else {},
                "noise": noise, "calibration": _calibration(sm, vals if method == "batch" else None), "calibration_restarts": restart,
                "heading_source": heading, "heading_evidence": heading_info,
                "impact_windows": [{"t": a, "duration_s": b - a, "removed_m": r} for a, b, r in sm.impact_windows],
                "update_ms": np.asarray(sm.update_times) * 1e3, "online_restarts": _plain(sm.recalibrations)},
    )


def contact_pulses(run: Run, t_on: FloatArray, t_end: FloatArray, direction: FloatArray) -> np.ndarray:
    """Per contact, its impact pulse from the IMU (:func:`graphbounce.core.impact.pulse_travel` over
    ``[t_on[i], t_end[i]]`` s with the unit ``direction[i]``, base_link): (K, 3) rows of (pulse start
    s, the robot's travel into the obstacle m, the velocity change m/s); NaN where the IMU has no samples."""
    d = np.asarray(direction, dtype=float).reshape(-1, 2)
    acc = run.imu.acc[:, :2]
    out = np.full((d.shape[0], 3), np.nan)
    for i, (a, b) in enumerate(zip(np.asarray(t_on, float), np.asarray(t_end, float))):
        out[i] = pulse_travel(run.imu.t, acc, float(a), float(b), d[i] / max(float(np.linalg.norm(d[i])), 1e-12))
    return out


def _with_calib(values: gtsam.Values, n: int, calib: np.ndarray | None) -> gtsam.Values:
    """The keyframes ``X(0..n-1)`` of ``values`` with ``C(0)`` = ``calib`` (the values' own when None)."""
    out = gtsam.Values()
    for k in range(n):
        out.insert(X(k), values.atPose2(X(k)))
    out.insert(C(0), np.asarray(calib if calib is not None else values.atVector(C(0)), float))
    return out


def _calibration(sm: OnlineSmoother, values: gtsam.Values | None) -> list[float] | None:
    """The odometry calibration estimate (forward scale, lateral scale, yaw-rate scale, yaw-rate bias rad/s)."""
    if not sm.cfg.calibration:
        return None
    if values is not None and values.exists(C(0)):
        return [float(v) for v in values.atVector(C(0))]
    return [float(v) for v in sm.calib]


def measured_gyro_noise(cfg: SmootherConfig, t: np.ndarray, wz: np.ndarray) -> float | None:
    """The gyro's white noise density (rad/sqrt(s)) measured from its yaw rates ``wz`` (rad/s) at
    stamps ``t`` (s) by :func:`graphbounce.core.gyro.white_density`, when ``cfg.noise_measure`` is
    on and there are more than 32 samples; None otherwise (use ``cfg.gyro_noise``)."""
    if not cfg.noise_measure or len(t) <= 32:
        return None
    d = white_density(t, wz)
    return max(d, 1e-6) if np.isfinite(d) else None


def heading_config(cfg: SmootherConfig, heading: str, gyro_noise: float | None = None,
                   bias: tuple[float, float] | None = None) -> SmootherConfig:
    """``cfg`` for the heading source ``heading`` ("wheels" or "gyro"): with a wheel heading the heading
    part of the odometry noise becomes the gyro's white noise per time, ``gyro_noise`` (rad/sqrt(s);
    None: the profile's ``cfg.gyro_noise``), and its per-distance part 0; a measured gyro ``bias``
    (mean, sigma; rad/s) is fused with the bias prior (``gyro_bias``, last ``gyro_calib_sigmas``)."""
    if heading == "wheels":
        from dataclasses import replace as _replace

        if bias is not None and cfg.gyro_bias_standstill:
            s0 = float(cfg.gyro_calib_sigmas[1])
            w0, w1 = 1.0 / s0**2, 1.0 / float(bias[1]) ** 2
            cfg = _replace(cfg, gyro_bias=(w0 * cfg.gyro_bias + w1 * float(bias[0])) / (w0 + w1),
                           gyro_calib_sigmas=(float(cfg.gyro_calib_sigmas[0]), float((w0 + w1) ** -0.5)))
        g = cfg.gyro_noise if gyro_noise is None else float(gyro_noise)
        if cfg.calibration:
            cfg = _replace(cfg, calibrated_noise=_replace(cfg.calibrated_noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=g))
        else:
            cfg = _replace(cfg, noise=_replace(cfg.noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=g))
    return _with_heading(cfg, heading)


def _with_heading(cfg: SmootherConfig, heading: str) -> SmootherConfig:
    from dataclasses import replace as _replace

    return _replace(cfg, heading_source=heading) if cfg.heading_source != heading else cfg


def _plain(x: Any) -> Any:
    """JSON-safe copy: numpy scalars to float, non-finite to None."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (bool, int, str)) or x is None:
        return x
    v = float(x)
    return v if np.isfinite(v) else None
