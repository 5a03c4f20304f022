"""The method registry: one entry point for every localization method.

``localize(run, esdf, method, options) -> Estimate`` dispatches to dead reckoning (``odom``), the
Collision-EKF (``ekf``), the Collision-PF (``pf``) or the GTSAM smoother (``batch``, ``isam2``,
``fixed-lag``; ``graphbounce.smoother.localize_run``, imported when first used so that the filters
do not load gtsam). The run's IMU is moved onto the odometry's clock here, once
(:func:`graphbounce.contacts.align_imu_clock`, idempotent), so every method sees the same run: the
contacts, the heading decision and the gyro the filters integrate in one time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from graphbounce.contacts import align_imu_clock
from graphbounce.core.esdf import ESDF
from graphbounce.core.heading import decide_heading
from graphbounce.errors import ConfigError
from graphbounce.estimate import Estimate
from graphbounce.run import Contacts, Run

METHODS = ("odom", "ekf", "pf", "batch", "isam2", "fixed-lag")
FILTER_METHODS = ("odom", "ekf", "pf")
SMOOTHER_METHODS = ("batch", "isam2", "fixed-lag")


@dataclass(frozen=True)
class LocalizeOptions:
    """Options of :func:`localize`.

    Attributes:
        seed: seed of the stochastic methods (pf).
        pf_state: "pose" (default) or "position" (the paper's exact PF); overrides ``pf.state``.
        particles: PF particle count; overrides ``pf.n_particles`` when given.
        ekf: EKFConfig (None: defaults).
        pf: PFConfig (None: defaults).
        odom: DeadReckoningConfig (None: defaults).
        smoother: the smoother's config object, passed through to ``graphbounce.smoother.localize_run``.
        contacts: explicit contacts for every method (None: from ``contact_source``).
        contact_source: contact source when ``contacts`` is None (None: "auto"; see graphbounce.contacts).
        detection: the filters' IMU contact detector config (None: its defaults; the smoother's is ``smoother.detection``).
    """

    seed: int = 0
    pf_state: str | None = None
    particles: int | None = None
    ekf: Any = None
    pf: Any = None
    odom: Any = None
    smoother: Any = None
    contacts: Contacts | None = None
    contact_source: str | None = None
    detection: Any = None


def _options(options: LocalizeOptions | Mapping[str, Any] | None) -> LocalizeOptions:
    if options is None:
        return LocalizeOptions()
    if isinstance(options, LocalizeOptions):
        return options
    if isinstance(options, Mapping):
        known = set(LocalizeOptions.__dataclass_fields__)
        bad = sorted(set(options) - known)
        if bad:
            raise ConfigError(f"localize options: unknown key(s) {bad}; expected some of {sorted(known)}")
        return LocalizeOptions(**dict(options))
    raise ConfigError(f"localize options must be LocalizeOptions or a mapping, got {type(options).__name__}")


def _filter_heading(run: Run, cfg: Any) -> tuple[Any, dict[str, Any] | None]:
    """A filter config (EKF or PF) with its heading resolved (see :class:`graphbounce.filters.pf.PFConfig`),
    and the decision's report (None when the config keeps the odometry heading).

    The heading source and the gyro bias are decided by the one owner,
    :func:`graphbounce.core.heading.decide_heading` ("auto": "wheels" fuses the IMU yaw rate, else
    "gyro"). On a wheel heading with ``gyro_bias`` None and ``gyro_bias_fit``, the gyro bias is its
    estimate (:func:`graphbounce.core.heading.gyro_bias` with ``prefer="offset"``: the run's
    wheel-minus-gyro offset where the odometry does not share the bias, else the standstill
    measurement; offline, it sees the whole run). The bias state's prior narrows to three sigmas of
    a standstill estimate, or of a significant offset (above 5 sigma and 3e-4 rad/s), at least
    3e-4 rad/s; a ``gyro_bias`` the user set wins over the estimate."""
    if cfg.heading_source == "gyro":
        return cfg, None
    d = decide_heading(run.odom, run.imu, cfg.heading_source, estimate_bias=cfg.gyro_bias is None and cfg.gyro_bias_fit,
                       bias_prefer="offset")
    if d.source != "wheels":
        return replace(cfg, heading_source="gyro"), d.report()
    if d.bias is None:
        return replace(cfg, heading_source="wheels"), d.report()
    b, ev = d.bias, d.evidence
    sigma = cfg.yaw_bias_sigma
    if b.method != "run offset":
        sigma = min(sigma, max(3.0 * b.sigma, 3e-4))
    elif ev is not None and abs(b.bias) > max(5.0 * ev.bias_offset_sigma, 3e-4):  # a significant offset (the detector's test)
        sigma = min(sigma, max(3.0 * ev.bias_offset_sigma, 3e-4))  # 3x: its residuals are not white
    return replace(cfg, heading_source="wheels", gyro_bias=b.bias, yaw_bias_sigma=sigma), d.report()


def localize(run: Run, esdf: ESDF, method: str, options: LocalizeOptions | Mapping[str, Any] | None = None) -> Estimate:
    """Localize ``run`` in the map of ``esdf`` with ``method``.

    Args:
        run: the run (odometry, IMU, initial pose; ground truth is never used).
        esdf: ESDF of the map (robot-radius inflated).
        method: one of :data:`METHODS`.
        options: :class:`LocalizeOptions` or a mapping of its fields.

    Returns:
        The method's :class:`~graphbounce.estimate.Estimate` (``runtime_s`` = wall time of this call;
        ``extras["imu_clock_offset_s"]`` the IMU clock offset subtracted, s).

    Raises:
        ConfigError: unknown method or options; RunError for unusable runs.
    """
    opt = _options(options)
    t0 = time.perf_counter()
    run, clock_offset = align_imu_clock(run)
    if method == "odom":
        from graphbounce.filters.dead_reckoning import localize_dead_reckoning

        est = localize_dead_reckoning(run, esdf, opt.odom)
    elif method == "ekf":
        from graphbounce.filters.ekf import EKFConfig, localize_ekf

        cfg, heading = _filter_heading(run, opt.ekf or EKFConfig())
        if opt.contact_source is not None:
            cfg = replace(cfg, contact_source=opt.contact_source)
        est = localize_ekf(run, esdf, cfg, contacts=opt.contacts, detection=opt.detection)
        est.extras["heading_evidence"] = heading
    elif method == "pf":
        from graphbounce.filters.pf import PFConfig, localize_pf

        cfg, heading = _filter_heading(run, opt.pf or PFConfig())
        changes: dict[str, Any] = {}
        if opt.pf_state is not None:
            changes["state"] = opt.pf_state
        if opt.particles is not None:
            changes["n_particles"] = int(opt.particles)
        if opt.contact_source is not None:
            changes["contact_source"] = opt.contact_source
        if changes:
            cfg = replace(cfg, **changes)
        est = localize_pf(run, esdf, cfg, np.random.default_rng(opt.seed), contacts=opt.contacts, detection=opt.detection)
        est.extras["heading_evidence"] = heading
    elif method in SMOOTHER_METHODS:
        from graphbounce.smoother.localize import localize_run

        est = localize_run(run, esdf, method, opt.smoother, contacts=opt.contacts if opt.contacts is not None else opt.contact_source)
    else:
        raise ConfigError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    est.extras["imu_clock_offset_s"] = clock_offset
    est.runtime_s = time.perf_counter() - t0
    return est
