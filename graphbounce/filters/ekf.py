"""Collision-EKF: the paper's Sec. III-C (Eq. 5-7), and a pose-state variant (the default).

``state="position"`` is the paper's filter: the 2-D robot position ``p`` in ``map`` (m) with
covariance ``P`` (m^2); heading is not estimated but taken from dead reckoning (odometry composed
from the known start). The paper's exact configuration is ``EKFConfig(state="position",
collisionless=True, sigma_free=0.01, slip_window=0, noise_calibration="profile")``. ``state="pose"`` (beyond the paper) also estimates the heading:
at a contact the measured force direction, rotated by the heading, must equal the ESDF normal
(see :func:`_pose_ekf`); heading drift is what limits the position-only filter.

Both remove wheel slip after a contact from the odometry (``slip_window``, see
:func:`graphbounce.filters.common.slip_corrected_steps`). For the position state:

* Prediction (Eq. 5a, 6): ``p_k = p_{k-1} + v_k dt``, the odometry velocity rotated into ``map`` by
  the dead-reckoned heading; we use the odometry's own pose increment over the step, which is the
  integral of that velocity (so without contacts the EKF reproduces dead reckoning exactly).
  ``F = I``; ``Q_k`` from :class:`~graphbounce.core.noise.OdometryNoise` (distance- and time-driven).
* Update at a contact (Eq. 5b, 7): ``z = 0 = ESDF(p) + eps``, ``H`` = the ESDF's exact gradient at
  the prediction, ``R = sigma_d^2``.
* Collisionless update (Fig. 3b): when no contact is detected but the prediction lies inside an
  obstacle (``ESDF(p) < 0``), the same update with ``z = 0`` (and ``R = sigma_free^2``).

The update is the standard (single-linearisation) EKF step; ``iterations > 1`` gives an iterated
EKF (not in the paper) for experiments. Covariance is reported at every odometry step.

The pose state's contact (default ``contact_update="joint"``, :mod:`graphbounce.filters.ekf_contact`) is one
2-D measurement (distance and direction), linearised on the face whose normal agrees with the
measured force direction (searched over the prediction's position ellipse, so that a prediction
whose nearest surface is another wall is not snapped onto it), iterated, and applied only when its
chi^2 cost is consistent with the filter's covariance (else the covariance is inflated and the
update retried, or the contact is not applied).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from graphbounce.core import checks
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import unit_rows, wrap_angle
from graphbounce.core.impact import WINDOW_MODES, SlipRemoval
from graphbounce.core.noise import OdometryNoise
from graphbounce.errors import ConfigError
from graphbounce.estimate import Estimate
from graphbounce.contacts import resolve_contacts
from graphbounce.detection import DetectionConfig
from graphbounce.filters.ekf_contact import joint_contact_update
from graphbounce.filters.common import (HEADING_SOURCES, calibrated_noise, compose_increments, contact_steps, fuse_heading, initial_pose,
                                        odometry_steps, slip_corrected_steps)
from graphbounce.run import Contacts, Run


@dataclass(frozen=True)
class EKFConfig:
    """Collision-EKF options.

    Attributes:
        noise: process noise model (Q of Eq. 6b).
        noise_calibration: "measured" (the per-time terms of ``noise`` are replaced by the white
            odometry noise measured from the run, the per-distance terms multiplied by
            ``measured_distance_factor``; :func:`graphbounce.filters.common.calibrated_noise`) or
            "profile" (``noise`` as given).
        measured_distance_factor: that factor.
        yaw_bias_sigma: pose state: prior 1-sigma of a heading-rate bias state (rad/s; a gyro
            bias; 0: no such state).
        gyro_bias: the IMU yaw-rate bias subtracted before the gyro is integrated (rad/s; None: the
            run's fit, else 0; a number wins over the fit), as :class:`graphbounce.filters.pf.PFConfig`'s.
        gyro_bias_fit: the gyro bias and the bias state's prior from the run's own gyro-bias estimate
            (offline) on a wheel heading, as :class:`graphbounce.filters.pf.PFConfig`'s.
        yaw_scale_sigma: pose state: prior 1-sigma of a yaw-increment scale error state (fraction;
            wheel-derived heading; 0: none).
        scale_sigma: pose state: prior 1-sigma of a translation scale error state (fraction; 0: none).
        state: "position" (the paper's filter: x, y; heading from dead reckoning) or "pose" (x, y,
            heading; beyond the paper: the contact's force direction against the ESDF normal also
            measures the heading).
        initial_sigma_xy: 1-sigma of the start position (m) when the run carries no covariance.
        initial_sigma_yaw: 1-sigma of the start heading (rad) when the run carries no covariance (pose state).
        sigma_d: measurement noise of the contact distance z = ESDF(p) = 0 (m), R = sigma_d^2.
        sigma_f: measurement noise of the contact direction (rad): the force direction rotated by
            the heading equals the ESDF normal (pose state).
        direction_gate: a direction innovation larger than this is not applied (rad; pose state).
        contact_update: pose state: "joint" (distance and direction as one 2-D measurement,
            linearised at the surface point of a face whose normal agrees with the measured force
            direction, searched within ``contact_search_sigma`` of the prediction, iterated, and
            gated on its chi^2 cost) or "sequential" (distance then direction, each linearised at
            the current estimate, the direction gated by ``direction_gate``).
        contact_search_sigma: the face search covers the prediction's position ellipse out to this
            many sigmas ("joint").
        contact_gate_prob: a contact is applied only when its cost (prior Mahalanobis plus whitened
            residuals at the update) is below the chi^2 quantile of this probability with as many
            degrees of freedom as the update has measurement rows (2: distance and direction; 1: the
            distance alone, where the direction row is dropped): a contact the filter's own
            covariance cannot explain is not applied ("joint"; :func:`contact_gate`).
        contact_iterations: Gauss-Newton iterations of the "joint" update.
        contact_inflation: a contact above the gate inflates the covariance by 2 cost / gate and is
            retried (the filter was over-confident), up to ``contact_max_inflation`` in all.
        contact_max_inflation: that bound (factor on the covariance).
        normal_jacobian: "joint": the direction row also carries the normal field's derivative
            along the surface (position information from the normal's turn); off, the direction
            measures the heading only, on the chosen face (a rasterised map's normal field turns
            with its pixel steps, which that derivative would take for position information).
        normal_spread: the direction's variance also carries the spread of the ESDF normal over the
            face's plausible contact points (prior-weighted; "joint").
        collisionless: apply the Fig. 3b update when the prediction is inside an obstacle (off by
            default: with a drifting heading it can pin the estimate to the wrong obstacle; the paper uses it).
        sigma_free: measurement noise of the collisionless update (m).
        iterations: 1 = the paper's EKF; > 1 iterated EKF (relinearise at the updated state).
        min_grad_norm: skip an update where |grad ESDF| is below this (medial axes, m/m).
        max_contact_gap: a contact farther than this from every odometry stamp is dropped (s).
        slip_window: after a contact, odometry into the obstacle is slip and is removed, at most
            this long (s; 0: off); the smoother's impact windows (:mod:`graphbounce.core.impact`).
        slip_window_mode: "auto" (a window ends when its slip tail, the mean speed into the obstacle
            over the last ``slip_span`` s, is slower than ``slip_speed``) or "fixed" (always ``slip_window``).
        slip_speed: that speed (m/s).
        slip_span: the "auto" mode's averaging span (s), as :class:`graphbounce.filters.pf.PFConfig`'s.
        heading_source: "auto", "wheels" (fuse the IMU yaw rate) or "gyro" (keep the odometry heading),
            as :class:`graphbounce.filters.pf.PFConfig`'s.
        slip_inflation: the removed motion's square becomes process variance along the contact
            normal (pose state): the removal is right for slip, wrong for true motion.
        contact_source: where contacts come from when none are given (see graphbounce.contacts.resolve_contacts).
    """

    noise: OdometryNoise = field(default_factory=OdometryNoise)
    noise_calibration: str = "measured"
    measured_distance_factor: float = 0.25
    yaw_bias_sigma: float = 0.002
    gyro_bias: float | None = None
    gyro_bias_fit: bool = True
    yaw_scale_sigma: float = 0.01
    scale_sigma: float = 0.0
    state: str = "pose"
    initial_sigma_xy: float = 0.05
    initial_sigma_yaw: float = 0.02
    sigma_d: float = 0.03
    sigma_f: float = 0.05
    direction_gate: float = 0.6
    contact_update: str = "joint"
    contact_search_sigma: float = 3.5
    contact_gate_prob: float = 0.999
    contact_iterations: int = 3
    contact_inflation: bool = True
    normal_spread: bool = True
    normal_jacobian: bool = False
    contact_max_inflation: float = 100.0
    collisionless: bool = False
    sigma_free: float = 0.05
    iterations: int = 1
    min_grad_norm: float = 0.2
    max_contact_gap: float = 0.25
    slip_window: float = 0.3
    slip_window_mode: str = "auto"
    slip_speed: float = 0.03
    slip_span: float = 0.06
    heading_source: str = "auto"
    slip_inflation: bool = True
    contact_source: str = "auto"

    def __post_init__(self) -> None:
        for name in ("initial_sigma_xy", "sigma_d", "sigma_free"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"EKFConfig.{name} must be > 0, got {v}")
        if self.iterations < 1:
            raise ConfigError(f"EKFConfig.iterations must be >= 1, got {self.iterations}")
        checks.integer(self, "iterations", minimum=1)
        checks.nonnegative(self, "min_grad_norm")
        checks.positive(self, "max_contact_gap", unit="s")
        checks.nonnegative(self, "slip_window", unit="s")
        checks.one_of(self, "slip_window_mode", WINDOW_MODES)
        checks.nonnegative(self, "slip_speed", unit="m/s")
        checks.positive(self, "slip_span", unit="s")
        checks.one_of(self, "heading_source", HEADING_SOURCES)
        checks.flag(self, "slip_inflation")
        checks.one_of(self, "state", ("position", "pose"))
        checks.one_of(self, "contact_update", ("joint", "sequential"))
        checks.positive(self, "contact_search_sigma")
        if not (0.0 < self.contact_gate_prob < 1.0):
            raise ConfigError(f"EKFConfig.contact_gate_prob must be in (0, 1), got {self.contact_gate_prob!r}")
        checks.integer(self, "contact_iterations", minimum=1)
        checks.flag(self, "contact_inflation", "normal_spread", "normal_jacobian")
        checks.positive(self, "contact_max_inflation")
        checks.positive(self, "initial_sigma_yaw", "sigma_f", "direction_gate")
        checks.one_of(self, "contact_source", ("auto", "imu", "bumper", "truth", "none"))
        checks.flag(self, "collisionless")
        checks.one_of(self, "noise_calibration", ("measured", "profile"))
        checks.nonnegative(self, "measured_distance_factor", "yaw_scale_sigma", "scale_sigma")
        checks.nonnegative(self, "yaw_bias_sigma", unit="rad/s")
        if self.gyro_bias is not None:
            checks.in_range(self, "gyro_bias", -1.0, 1.0, unit="rad/s")
        checks.flag(self, "gyro_bias_fit")
        checks.instance(self, "noise", OdometryNoise)


def ekf_distance_update(
    query: Callable[[float, float], tuple[float, float, float]],
    x: float,
    y: float,
    pa: float,
    pb: float,
    pc: float,
    r: float,
    iterations: int = 1,
    min_grad_norm: float = 0.2,
) -> tuple[float, float, float, float, float, bool]:
    """One Collision-EKF update with ``z = 0 = ESDF(p) + eps`` (Eq. 7a-7e).

    Args:
        query: ``ESDF.query_scalar`` (x, y) -> (d, gx, gy), map frame, m.
        x, y: predicted position (m); pa, pb, pc: predicted covariance [[pa, pb], [pb, pc]] (m^2).
        r: measurement variance R (m^2).
        iterations: 1 = standard EKF; more = iterated EKF (relinearised at the updated state).
        min_grad_norm: skip the update where |grad| is smaller (medial axes).

    Returns:
        (x, y, pa, pb, pc, applied): the updated state and covariance ``(I - K H) P``.
    """
    x0, y0 = x, y
    xi, yi = x, y
    d, gx, gy = query(xi, yi)
    if gx * gx + gy * gy < min_grad_norm * min_grad_norm:
        return x, y, pa, pb, pc, False
    kx = ky = 0.0
    for it in range(iterations):
        phx = pa * gx + pb * gy
        phy = pb * gx + pc * gy
        s = gx * phx + gy * phy + r
        kx, ky = phx / s, phy / s
        # innovation at the linearisation point (reduces to -d for one iteration)
        innov = -(d + gx * (x0 - xi) + gy * (y0 - yi))
        xi, yi = x0 + kx * innov, y0 + ky * innov
        if it < iterations - 1:
            d, gx2, gy2 = query(xi, yi)
            if gx2 * gx2 + gy2 * gy2 >= min_grad_norm * min_grad_norm:
                gx, gy = gx2, gy2
    a = (1.0 - kx * gx) * pa - kx * gy * pb
    b = (1.0 - kx * gx) * pb - kx * gy * pc
    c = -ky * gx * pb + (1.0 - ky * gy) * pc
    return xi, yi, a, b, c, True


def localize_ekf(
    run: Run,
    esdf: ESDF,
    config: EKFConfig | None = None,
    rng: np.random.Generator | None = None,
    contacts: Contacts | None = None,
    detection: DetectionConfig | None = None,
) -> Estimate:
    """Run the Collision-EKF over ``run``.

    Args:
        run: the run (odometry, initial pose; contacts from IMU detection or ``contacts``).
        esdf: signed distance field of the map (robot-radius inflated).
        config: options.
        rng: unused (the EKF is deterministic); kept for a uniform signature.
        contacts: explicit contacts (body-frame directions; only their times are used by the EKF).
        detection: IMU detector parameters when contacts come from the IMU (None: defaults).

    Returns:
        Estimate "ekf": positions in ``map`` with dead-reckoned heading, covariance (N, 2, 2) at
        every odometry step; ``extras["collisionless_updates"]`` counts Fig. 3b updates,
        ``extras["contact_report"]`` says which contacts were used and why any were dropped.
    """
    cfg = config or EKFConfig()
    resolved = resolve_contacts(run, cfg.contact_source, contacts, detection)
    cts = resolved.contacts
    t_start = time.perf_counter()
    start = initial_pose(run)
    steps, gyro = fuse_heading(run, odometry_steps(run), cfg.heading_source, cfg.gyro_bias)
    n = len(steps)
    cidx, keep = contact_steps(steps.t, cts, cfg.max_contact_gap)
    cdir = unit_rows(np.asarray(cts.direction, dtype=float).reshape(-1, 2)[keep]) if len(cts) else np.zeros((0, 2))
    ctimes = np.asarray(cts.t, dtype=float)[keep] if len(cts) else np.zeros(0)
    yaw = float(np.asarray(run.odom.pose, dtype=float)[0, 2]) + np.cumsum(steps.delta[:, 2])
    slip = slip_corrected_steps(steps, yaw, ctimes, cdir, cfg.slip_window, cfg.slip_window_mode, cfg.slip_speed, cfg.slip_span)
    delta, slip_steps = slip.delta, slip.changed
    dr = compose_increments(start, delta)
    dmap = np.zeros((n, 2))
    dmap[1:] = np.diff(dr[:, :2], axis=0)
    noise, measured = calibrated_noise(run, cfg.noise, cfg.noise_calibration, cfg.measured_distance_factor)
    if gyro is not None:
        noise = replace(noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=gyro.density)
    cfg = replace(cfg, noise=noise)
    process = {"xy_per_sqrt_m": noise.xy_per_sqrt_m, "xy_per_sqrt_s": noise.xy_per_sqrt_s, "yaw_per_sqrt_m": noise.yaw_per_sqrt_m,
               "yaw_per_sqrt_s": noise.yaw_per_sqrt_s, "calibration": cfg.noise_calibration if measured is not None else "profile",
               "measured": measured}
    heading = {"source": cfg.heading_source, "gyro_fused": gyro is not None, "gyro_density": gyro.density if gyro is not None else None,
               "gyro_bias": 0.0 if cfg.gyro_bias is None else cfg.gyro_bias, "yaw_bias_sigma": cfg.yaw_bias_sigma}
    q = noise.position_cov(steps.dist, steps.dt)[:, 0, 0]
    n_at = np.bincount(cidx, minlength=n) if cidx.size else np.zeros(n, dtype=np.int64)
    drops = {f"no odometry within max_contact_gap ({cfg.max_contact_gap} s)": int((~keep).sum())}
    if cfg.state == "pose":
        pose, cov, yaw_var, used, free_updates, more, params = _pose_ekf(run, esdf, cfg, start, steps, delta, cidx, cdir,
                                                                         slip if cfg.slip_inflation else None)
        drops.update(more)
        return Estimate(
            method="ekf", t=steps.t.copy(), pose=pose, cov=cov, yaw_var=yaw_var, contacts_detected=len(cts),
            contacts_used=int(used), runtime_s=time.perf_counter() - t_start,
            extras={"collisionless_updates": int(free_updates), "contact_steps": cidx, "contact_source": cts.source,
                    "slip_corrected_steps": int(slip_steps), "state": "pose", "heading": heading, "contact_report": resolved.report(int(used), drops),
                    "process_noise": process, "odometry_errors": params},
        )

    if run.initial_cov is not None:
        c0 = np.asarray(run.initial_cov, dtype=float)[:2, :2]
        pa, pb, pc = float(c0[0, 0]), float(c0[0, 1]), float(c0[1, 1])
    else:
        pa, pb, pc = cfg.initial_sigma_xy**2, 0.0, cfg.initial_sigma_xy**2
    x, y = float(start[0]), float(start[1])
    out_p = np.empty((n, 2))
    out_c = np.empty((n, 3))
    rd = cfg.sigma_d**2
    rf = cfg.sigma_free**2
    gmin = cfg.min_grad_norm
    iters = cfg.iterations
    query = esdf.query_scalar
    dml = dmap.tolist()
    ql = q.tolist()
    nal = n_at.tolist()
    used = 0
    flat = 0
    free_updates = 0

    def update(x: float, y: float, pa: float, pb: float, pc: float, r: float) -> tuple[float, float, float, float, float, bool]:
        return ekf_distance_update(query, x, y, pa, pb, pc, r, iters, gmin)

    for k in range(n):
        if k:
            dx, dy = dml[k]
            x += dx
            y += dy
            qk = ql[k]
            pa += qk
            pc += qk
        m = nal[k]
        if m:
            for _ in range(m):
                x, y, pa, pb, pc, ok = update(x, y, pa, pb, pc, rd)
                used += ok
                flat += not ok
        elif cfg.collisionless:
            d = query(x, y)[0]
            if d < 0.0:
                x, y, pa, pb, pc, ok = update(x, y, pa, pb, pc, rf)
                free_updates += ok
        out_p[k, 0] = x
        out_p[k, 1] = y
        out_c[k, 0] = pa
        out_c[k, 1] = pb
        out_c[k, 2] = pc
    cov = np.empty((n, 2, 2))
    cov[:, 0, 0] = out_c[:, 0]
    cov[:, 0, 1] = out_c[:, 1]
    cov[:, 1, 0] = out_c[:, 1]
    cov[:, 1, 1] = out_c[:, 2]
    pose = np.column_stack([out_p, dr[:, 2]])
    return Estimate(
        method="ekf",
        t=steps.t.copy(),
        pose=pose,
        cov=cov,
        contacts_detected=len(cts),
        contacts_used=int(used),
        runtime_s=time.perf_counter() - t_start,
        extras={"collisionless_updates": int(free_updates), "contact_steps": cidx, "contact_source": cts.source,
                "slip_corrected_steps": int(slip_steps), "heading": heading,
                "state": "position", "process_noise": process,
                "contact_report": resolved.report(int(used), {
                    **drops, f"ESDF gradient below min_grad_norm ({cfg.min_grad_norm}) at the prediction": int(flat)})},
    )


def _pose_ekf(run: Run, esdf: ESDF, cfg: EKFConfig, start: np.ndarray, steps: Any, delta: np.ndarray, cidx: np.ndarray,
              cdir: np.ndarray, slip: SlipRemoval | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int, dict[str, int], dict[str, float]]:
    """The pose-state Collision-EKF: state (x, y, yaw) in ``map`` plus optional odometry error
    states (heading-rate bias b rad/s, yaw-increment scale g, translation scale k), P (D, D).

    Prediction: ``s_k = s_{k-1} (+) ((1 + k) dx, (1 + k) dy, (1 + g) dyaw + b dt)`` with
    ``delta_k = (dx, dy, dyaw)`` the body-frame odometry increment (without contacts and with zero
    error states this is dead reckoning), ``P = F P F^T + Q`` with ``Q`` = diag(q_xy, q_xy, q_yaw)
    from the odometry noise model (the error states are constant). A contact applies, in turn, the distance update ``z = 0 = ESDF(p)``
    (``H = [grad, 0]``) and the direction update ``z = 0 = wrap(atan2(n(p)) - yaw - atan2(f))``
    with ``n`` the ESDF normal field and ``f`` the body-frame force direction
    (``H = [-d atan2(n)/dp, 1]``), skipped beyond ``direction_gate``; through the correlations
    the prediction builds, successive contacts estimate the error states. The collisionless update as
    in the position filter, moving the position only (a Schmidt update: being inside an obstacle
    says where the robot is not, not which way it faces), and only for a penetration within 3 sigma
    of the predicted distance (a deeper one means the estimate is lost: snapping it to the nearest
    surface diverged on a traced run).

    Returns:
        (pose (N, 3), position cov (N, 2, 2), yaw variance (N,), contacts used, collisionless
        updates, drops per reason, final error-state estimates by name).
    """
    n = len(steps)
    qxy = cfg.noise.position_cov(steps.dist, steps.dt)[:, 0, 0]
    qyaw = cfg.noise.yaw_var(steps.dist, steps.dt)
    extra = [(name, sig) for name, sig in (("yaw_bias", cfg.yaw_bias_sigma), ("yaw_scale", cfg.yaw_scale_sigma),
                                           ("scale", cfg.scale_sigma)) if sig > 0]
    ix = {name: 3 + j for j, (name, _) in enumerate(extra)}
    dim = 3 + len(extra)
    P = np.zeros((dim, dim))
    if run.initial_cov is not None:
        P[:3, :3] = np.array(run.initial_cov, dtype=float).reshape(3, 3)
    else:
        P[:3, :3] = np.diag([cfg.initial_sigma_xy**2, cfg.initial_sigma_xy**2, cfg.initial_sigma_yaw**2])
    for name, sig in extra:
        P[ix[name], ix[name]] = sig * sig
    s = np.zeros(dim)
    s[:3] = np.asarray(start, dtype=float)
    ib, ig, ik = ix.get("yaw_bias"), ix.get("yaw_scale"), ix.get("scale")
    at: dict[int, list[np.ndarray]] = {}
    for k, f in zip(np.asarray(cidx).tolist(), np.asarray(cdir, dtype=float)):
        at.setdefault(k, []).append(f)
    query = esdf.query_scalar
    normal = esdf.normal_scalar
    out = np.empty((n, 3))
    cov = np.empty((n, 2, 2))
    yvar = np.empty(n)
    rd, rf, rfree = cfg.sigma_d**2, cfg.sigma_f**2, cfg.sigma_free**2
    used = free = flat = gated = gated_joint = 0
    eye = np.eye(dim)
    dtl = steps.dt.tolist()
    F = np.eye(dim)

    def scalar_update(s: np.ndarray, P: np.ndarray, h: np.ndarray, innov: float, r: float,
                      keep_heading: bool = False) -> tuple[np.ndarray, np.ndarray]:
        ph = P @ h
        k = ph / (h @ ph + r)
        if keep_heading:
            k[2:] = 0.0  # Schmidt update: heading and error states are nuisances here (Joseph form stays valid for any gain)
        s = s + k * innov
        ikh = eye - np.outer(k, h)
        return s, ikh @ P @ ikh.T + r * np.outer(k, k)  # Joseph form: stays symmetric positive

    def distance_update(s: np.ndarray, P: np.ndarray, r: float, keep_heading: bool = False) -> tuple[np.ndarray, np.ndarray, bool]:
        d, gx, gy = query(float(s[0]), float(s[1]))
        if gx * gx + gy * gy < cfg.min_grad_norm**2:
            return s, P, False
        h = np.zeros(dim)
        h[0], h[1] = gx, gy
        s, P = scalar_update(s, P, h, -d, r, keep_heading)
        return s, P, True

    for k in range(n):
        if k:
            dx, dy, dth = delta[k]
            sk = 1.0 + (s[ik] if ik is not None else 0.0)
            c, si = math.cos(s[2]), math.sin(s[2])
            ddx, ddy = c * dx - si * dy, si * dx + c * dy  # map-frame increment before the scale
            F[0, 2] = -sk * ddy
            F[1, 2] = sk * ddx
            if ik is not None:
                F[0, ik] = ddx
                F[1, ik] = ddy
            if ig is not None:
                F[2, ig] = dth
            if ib is not None:
                F[2, ib] = dtl[k]
            s[0] += sk * ddx
            s[1] += sk * ddy
            s[2] += dth * (1.0 + (s[ig] if ig is not None else 0.0)) + (s[ib] * dtl[k] if ib is not None else 0.0)
            P = F @ P @ F.T
            P[0, 0] += qxy[k]
            P[1, 1] += qxy[k]
            P[2, 2] += qyaw[k]
            if slip is not None and slip.var[k] > 0.0:
                # the removed slip as variance along the contact normal (map frame)
                bn = slip.normal[k]
                mx, my = c * bn[0] - si * bn[1], si * bn[0] + c * bn[1]
                v = float(slip.var[k])
                P[0, 0] += v * mx * mx
                P[0, 1] += v * mx * my
                P[1, 0] += v * mx * my
                P[1, 1] += v * my * my
        if k in at and cfg.contact_update == "joint":
            for f in at[k]:
                s, P, status = joint_contact_update(esdf, s, P, f, cfg)
                used += status == "used"
                flat += status == "flat"
                gated_joint += status == "gated"
        elif k in at:
            for f in at[k]:
                s, P, ok = distance_update(s, P, rd)
                if not ok:
                    flat += 1
                    continue
                used += 1
                nx, ny, jxx, jxy, jyx, jyy = normal(float(s[0]), float(s[1]))
                nn = nx * nx + ny * ny
                if nn < 0.25:
                    continue  # across a medial axis: no reliable normal direction
                innov = float(wrap_angle(math.atan2(ny, nx) - s[2] - math.atan2(f[1], f[0])))
                if abs(innov) > cfg.direction_gate:
                    gated += 1
                    continue
                da_dx = (nx * jyx - ny * jxx) / nn
                da_dy = (nx * jyy - ny * jxy) / nn
                h = np.zeros(dim)
                h[0], h[1], h[2] = -da_dx, -da_dy, 1.0
                s, P = scalar_update(s, P, h, innov, rf)
        elif cfg.collisionless:
            d, gx, gy = query(float(s[0]), float(s[1]))
            # only a penetration the covariance explains: a deep one means the estimate is lost
            # (snapping it to the nearest surface is as likely wrong as right)
            if d < 0.0 and d * d <= 9.0 * (gx * gx * P[0, 0] + 2 * gx * gy * P[0, 1] + gy * gy * P[1, 1] + rfree):
                s, P, ok = distance_update(s, P, rfree, keep_heading=True)
                free += ok
        s[2] = float(wrap_angle(s[2]))
        out[k] = s[:3]
        cov[k] = P[:2, :2]
        yvar[k] = P[2, 2]
    drops = {f"ESDF gradient below min_grad_norm ({cfg.min_grad_norm}) at the prediction": flat}
    drops["direction update gated (force direction vs ESDF normal; distance update still used)"] = gated
    drops[f"contact cost above the chi^2 gate (contact_gate_prob {cfg.contact_gate_prob}): inconsistent with the filter's covariance"] = gated_joint
    params = {name: float(s[ix[name]]) for name, _ in extra}
    return out, cov, yvar, used, free, {k: v for k, v in drops.items() if v}, params
