"""Collision-PF: the paper's particle filter (Sec. III-B, Eq. 1-4), vectorised, with switchable extensions.

Steps, as in the paper:

1. **Initialisation**: N particles from a Gaussian around the known start (``init="gaussian"``), or
   uniformly over the robot's free space (``init="uniform"``, unknown start; heading uniform too).
2. **Prediction** (Eq. 1): ``p_k = p_{k-1} + v dt + n``: the odometry increment plus noise drawn from
   :class:`~graphbounce.core.noise.OdometryNoise`. With ``state="position"`` (the paper's exact
   filter) the increment is rotated into ``map`` by the dead-reckoned heading; with
   ``state="pose"`` (default, beyond the paper) each particle carries its own heading, perturbed by
   the heading noise, and rotates the body-frame increment by it.
3. **Update** at a contact (Eq. 2): ``w_i *= N(d_i; 0, sigma_d) * N(n_i - f; 0, sigma_f)`` with
   ``d_i`` the particle's ESDF value, ``n_i`` the outward normal at it (the ESDF's normal field, or
   the bilinear gradient with ``normal_source="gradient"``), ``f`` the IMU force direction rotated
   from ``base_link`` into ``map`` (by the particle's heading, or the dead-reckoned one). Normalise (Eq. 3).
   Collisionless update (Fig. 3b): particles predicted inside an obstacle (``d_i < 0``) without a
   contact get the one-sided weight ``N(d_i; 0, sigma_free)`` (the robot cannot be inside), checked
   every ``free_every`` odometry steps.
4. **Resampling**: systematic (:func:`~graphbounce.filters.resampling.systematic_resample`) after every
   update (``resample="always"``, the paper) or only when the effective sample size drops below
   ``ess_fraction * N`` (``resample="ess"``, default).
5. **Estimate** (Eq. 4): the weighted mean position (and circular mean heading), plus the weighted
   particle covariance, at every odometry step.

Vectorisation: between two update steps the weights are constant, so a whole block of odometry
steps is predicted at once with cumulative sums over ``(steps, particles)`` arrays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from graphbounce.core import checks
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import unit_rows
from graphbounce.core.impact import WINDOW_MODES
from graphbounce.core.noise import OdometryNoise
from graphbounce.errors import ConfigError, RunError
from graphbounce.estimate import Estimate
from graphbounce.contacts import resolve_contacts
from graphbounce.detection import DetectionConfig
from graphbounce.filters.common import (HEADING_SOURCES, calibrated_noise, compose_increments, contact_steps, fuse_heading, odometry_steps,
                                        slip_corrected_steps)
from graphbounce.filters.resampling import effective_sample_size, systematic_resample
from graphbounce.run import Contacts, Run


@dataclass(frozen=True)
class PFConfig:
    """Collision-PF options (defaults: the better "pose" variant with ESS-triggered resampling).

    Attributes:
        n_particles: number of particles N.
        state: "pose" (x, y, yaw per particle) or "position" (the paper's exact filter: x, y; heading from odometry).
        noise: prediction noise model (per step, from distance and time).
        noise_scale: multiplies the prediction noise's standard deviations.
        noise_calibration: "measured" (the per-time terms of ``noise`` are replaced by the white
            odometry noise measured from the run itself, the per-distance terms multiplied by
            ``measured_distance_factor``; see :func:`graphbounce.filters.common.calibrated_noise`)
            or "profile" (``noise`` as given).
        measured_distance_factor: that factor.
        init: "gaussian" around the known start or "uniform" over free space (unknown start).
        initial_sigma_xy: start position 1-sigma (m) when the run gives no covariance.
        initial_sigma_yaw: start heading 1-sigma (rad) when the run gives no covariance (pose state).
        slip_window: after a contact, odometry into the obstacle is slip and is removed, at most
            this long (s; 0: off); the smoother's impact windows (:mod:`graphbounce.core.impact`).
        slip_window_mode: "auto" (a window ends when its slip tail, the mean speed into the obstacle
            over the last ``slip_span`` s, is slower than ``slip_speed``) or "fixed" (always ``slip_window``).
        slip_speed: that speed (m/s).
        slip_span: the "auto" mode's averaging span (s): a window closes when the mean speed into the
            obstacle over its last ``slip_span`` s (at least 3 odometry steps) is below ``slip_speed``
            (:class:`graphbounce.core.impact.SlipTail`); the filters' own, not the smoother's ``impact_close_span``.
        heading_source: "auto", "wheels" or "gyro" (:data:`graphbounce.filters.common.HEADING_SOURCES`):
            with "wheels" the odometry heading comes from the wheels and the IMU yaw rate replaces its
            increments (yaw process noise: the gyro's measured white density per time, nothing per
            distance; the heading-rate bias state then models the gyro bias); "gyro" keeps the odometry
            heading (it integrates the gyro already); "auto" is resolved by
            :func:`graphbounce.methods.localize` with the smoother's detector (a direct call keeps the
            odometry heading).
        slip_inflation: the removed motion becomes prediction noise along the contact normal (its
            size as 1-sigma): the removal is right for slip, wrong for true motion.
        yaw_bias_sigma: 1-sigma of a per-particle heading-rate bias drawn at the start (rad/s; pose
            state; 0: none): the odometry heading's drift with time (a gyro bias).
        gyro_bias: the IMU yaw-rate bias subtracted before the gyro is integrated (rad/s;
            ``heading_source`` "wheels"). None (default): set by :func:`graphbounce.methods.localize`
            from the run's fit (``gyro_bias_fit``), else 0. A number wins over the fit.
        gyro_bias_fit: with a wheel heading (``heading_source`` "wheels", or "auto" detected as
            wheels) and ``gyro_bias`` None, :func:`graphbounce.methods.localize` sets ``gyro_bias``
            from the run itself with the one gyro-bias estimator the smoother and the live node use
            (:func:`graphbounce.core.heading.gyro_bias` with ``prefer="offset"``: the whole run's
            wheel-minus-gyro offset when it is significant, else the standstill measurement; the
            smoother and live prefer the standstill one). Offline here, it sees the whole run. The heading-rate bias state's prior
            1-sigma becomes ``min(yaw_bias_sigma, max(3 x the estimate's sigma, 3e-4))`` rad/s. A
            direct :func:`localize_pf` call does not fit (0 when None).
        yaw_bias_jitter: 1-sigma added to each resampled particle's bias (rad/s).
        yaw_scale_sigma: 1-sigma of a per-particle yaw-increment scale error (fraction; pose state;
            0: none): heading drift with rotation (wheel-derived heading, gyro scale).
        yaw_scale_jitter: 1-sigma added to each resampled particle's yaw scale (fraction).
        scale_sigma: 1-sigma of a per-particle translation scale error (fraction; pose state; 0: none).
        scale_jitter: 1-sigma added to each resampled particle's translation scale (fraction).
        sigma_d: contact distance standard deviation of Eq. 2 (m).
        sigma_f: force-direction standard deviation of Eq. 2 (on the unit-vector difference).
        robust_floor: each term of Eq. 2 is floored at the Gaussian's value this many sigmas out
            (``max(N(x; 0, s), N(k s; 0, s))``): a contact that no particle explains (a false
            detection, a force direction tilted by friction or ringing) reweights the cloud by
            at most ``exp(k^2 / 2)`` instead of pulling it to its tail (0: the plain Gaussian).
        use_direction: include the force-direction term of Eq. 2.
        normal_source: "normal" (ESDF normal field) or "gradient" (bilinear ESDF gradient, normalised).
        resample: "ess" (when ESS < ess_fraction * N) or "always" (after every update, the paper).
        ess_fraction: ESS threshold as a fraction of N.
        collisionless: apply the one-sided free-space weight (Fig. 3b).
        sigma_free: its standard deviation (m).
        free_every: check free space every this many odometry steps.
        chunk_steps: maximum odometry steps predicted in one vectorised block.
        max_contact_gap: contacts farther than this from every odometry stamp are dropped (s).
        contact_source: see graphbounce.contacts.resolve_contacts.
        snapshots: keep particle snapshots before/after each contact update in ``extras`` (for viz).
    """

    n_particles: int = 1000
    state: str = "pose"
    noise: OdometryNoise = field(default_factory=OdometryNoise)
    noise_scale: float = 1.0
    noise_calibration: str = "measured"
    measured_distance_factor: float = 0.1
    init: str = "gaussian"
    initial_sigma_xy: float = 0.05
    initial_sigma_yaw: float = 0.02
    slip_window: float = 0.3
    slip_window_mode: str = "auto"
    slip_speed: float = 0.03
    slip_span: float = 0.06
    heading_source: str = "auto"
    slip_inflation: bool = True
    yaw_bias_sigma: float = 0.002
    gyro_bias: float | None = None
    gyro_bias_fit: bool = True
    yaw_bias_jitter: float = 0.0003
    yaw_scale_sigma: float = 0.01
    yaw_scale_jitter: float = 0.001
    scale_sigma: float = 0.01
    scale_jitter: float = 0.001
    sigma_d: float = 0.02
    sigma_f: float = 0.05
    robust_floor: float = 3.0
    use_direction: bool = True
    normal_source: str = "normal"
    resample: str = "ess"
    ess_fraction: float = 0.5
    collisionless: bool = True
    sigma_free: float = 0.03
    free_every: int = 10
    chunk_steps: int = 64
    max_contact_gap: float = 0.25
    contact_source: str = "auto"
    snapshots: bool = True

    def __post_init__(self) -> None:
        if self.n_particles < 1:
            raise ConfigError(f"PFConfig.n_particles must be >= 1, got {self.n_particles}")
        if self.state not in ("pose", "position"):
            raise ConfigError(f"PFConfig.state must be 'pose' or 'position', got {self.state!r}")
        if self.init not in ("gaussian", "uniform"):
            raise ConfigError(f"PFConfig.init must be 'gaussian' or 'uniform', got {self.init!r}")
        if self.resample not in ("ess", "always"):
            raise ConfigError(f"PFConfig.resample must be 'ess' or 'always', got {self.resample!r}")
        if self.normal_source not in ("normal", "gradient"):
            raise ConfigError(f"PFConfig.normal_source must be 'normal' or 'gradient', got {self.normal_source!r}")
        for name in ("sigma_d", "sigma_f", "sigma_free", "initial_sigma_xy", "initial_sigma_yaw"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"PFConfig.{name} must be > 0, got {v}")
        if not 0.0 < self.ess_fraction <= 1.0:
            raise ConfigError(f"PFConfig.ess_fraction must be in (0, 1], got {self.ess_fraction}")
        if self.free_every < 1 or self.chunk_steps < 1:
            raise ConfigError("PFConfig.free_every and chunk_steps must be >= 1")
        checks.integer(self, "n_particles", "free_every", "chunk_steps", minimum=1)
        checks.positive(self, "noise_scale")
        checks.nonnegative(self, "yaw_bias_sigma", unit="rad/s")
        if self.gyro_bias is not None:
            checks.in_range(self, "gyro_bias", -1.0, 1.0, unit="rad/s")
        checks.flag(self, "gyro_bias_fit")
        checks.nonnegative(self, "slip_window", unit="s")
        checks.one_of(self, "slip_window_mode", WINDOW_MODES)
        checks.nonnegative(self, "slip_speed", unit="m/s")
        checks.positive(self, "slip_span", unit="s")
        checks.one_of(self, "heading_source", HEADING_SOURCES)
        checks.nonnegative(self, "robust_floor")
        checks.nonnegative(self, "yaw_bias_jitter", unit="rad/s")
        checks.nonnegative(self, "yaw_scale_sigma", "yaw_scale_jitter", "scale_sigma", "scale_jitter")
        checks.one_of(self, "noise_calibration", ("measured", "profile"))
        checks.nonnegative(self, "measured_distance_factor")
        checks.positive(self, "max_contact_gap", unit="s")
        checks.one_of(self, "contact_source", ("auto", "imu", "bumper", "truth", "none"))
        checks.flag(self, "use_direction", "collisionless", "snapshots", "slip_inflation")
        checks.instance(self, "noise", OdometryNoise)


def _cumsum_rows(x: np.ndarray) -> np.ndarray:
    """``np.cumsum(x, axis=0, dtype=float64)`` for a (L, N) block, row by row: the same float64
    additions in the same order (bit-identical), without numpy's slow strided accumulate over the
    short first axis."""
    out = np.empty(x.shape, dtype=np.float64)
    if x.shape[0]:
        out[0] = x[0]
    for i in range(1, x.shape[0]):
        np.add(out[i - 1], x[i], out=out[i])
    return out


def _init_particles(run: Run, esdf: ESDF, cfg: PFConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = cfg.n_particles
    if cfg.init == "uniform":
        free = np.argwhere(esdf.values > 0.0)
        pick = free[rng.integers(0, free.shape[0], n)]
        uv = np.stack([pick[:, 1] + rng.random(n), pick[:, 0] + rng.random(n)], axis=-1)
        p = esdf.map.grid_to_world(uv)
        if cfg.state == "pose":
            th = rng.uniform(-np.pi, np.pi, n)
        else:
            if run.initial_pose is None:
                raise RunError(f"{run.source}: PF state 'position' needs the start heading (initial pose); use state 'pose' for an unknown start")
            th = np.full(n, float(run.initial_pose[2]))
        return p, th
    if run.initial_pose is None:
        raise RunError(f"{run.source}: the run has no initial pose (pass --initial-pose, or use PF init 'uniform')")
    start = np.asarray(run.initial_pose, dtype=float)
    if run.initial_cov is not None:
        c = np.asarray(run.initial_cov, dtype=float)
        lxy = np.linalg.cholesky(c[:2, :2] + 1e-12 * np.eye(2))
        syaw = math.sqrt(max(float(c[2, 2]), 1e-12))
    else:
        lxy = cfg.initial_sigma_xy * np.eye(2)
        syaw = cfg.initial_sigma_yaw
    p = start[:2] + rng.standard_normal((n, 2)) @ lxy.T
    th = start[2] + (syaw * rng.standard_normal(n) if cfg.state == "pose" else np.zeros(n))
    return p, th


def contact_log_likelihood(esdf: ESDF, xy: np.ndarray, heading: np.ndarray, directions: np.ndarray, cfg: PFConfig) -> np.ndarray:
    """Log of Eq. 2 (up to a constant) for particles at one contact step.

    ``sum_j [-min(d_i^2 / (2 sigma_d^2), c) - min(|n_i - R(heading_i) f_j|^2 / (2 sigma_f^2), c)]`` over
    the contacts j detected at this step, with ``d_i``/``n_i`` the ESDF value and outward normal at
    particle i and ``c = robust_floor^2 / 2`` (no cap when ``robust_floor`` is 0).

    Args:
        esdf: the signed distance field.
        xy: (N, 2) particle positions in ``map`` (m).
        heading: (N,) particle headings (rad) used to rotate the body-frame force directions into ``map``.
        directions: (J, 2) unit force directions in ``base_link``.
        cfg: sigma_d, sigma_f, use_direction, normal_source.

    Returns:
        (N,) log-likelihoods.
    """
    dv, grad = esdf.query(xy)
    cap = 0.5 * cfg.robust_floor**2 if cfg.robust_floor > 0 else math.inf
    loglik = -np.minimum((0.5 / cfg.sigma_d**2) * dv * dv, cap) * len(directions)
    if cfg.use_direction and len(directions):
        nvec = esdf.normal(xy)[0] if cfg.normal_source == "normal" else unit_rows(grad)
        ch, sh = np.cos(heading), np.sin(heading)
        inv2sf = 0.5 / cfg.sigma_f**2
        for fb in np.asarray(directions, dtype=float):
            fx = ch * fb[0] - sh * fb[1]
            fy = sh * fb[0] + ch * fb[1]
            loglik = loglik - np.minimum(inv2sf * ((nvec[:, 0] - fx) ** 2 + (nvec[:, 1] - fy) ** 2), cap)
    return loglik


def localize_pf(
    run: Run,
    esdf: ESDF,
    config: PFConfig | None = None,
    rng: np.random.Generator | None = None,
    contacts: Contacts | None = None,
    detection: DetectionConfig | None = None,
) -> Estimate:
    """Run the Collision-PF over ``run``.

    Args:
        run: the run (odometry; the initial pose unless ``init="uniform"``).
        esdf: signed distance field (robot-radius inflated).
        config: options.
        rng: randomness (default: ``numpy.random.default_rng(0)``).
        contacts: explicit contacts (body-frame force directions); else from ``config.contact_source``.
        detection: IMU detector parameters when contacts come from the IMU (None: defaults).

    Returns:
        Estimate "pf": weighted-mean poses in ``map`` at every odometry step, weighted particle
        covariance of the position, heading variance (pose state). ``extras``: ``resamples``,
        ``collisionless_updates``, ``state``, ``n_particles``, ``snapshots`` (list of dicts with ``t``,
        ``before``/``after`` particles (N, 3), ``prior_weights``, ``weights`` (after the update) and
        ``after_weights`` (after resampling)), ``contact_report`` (which contacts were used and why
        any were dropped).
    """
    cfg = config or PFConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    resolved = resolve_contacts(run, cfg.contact_source, contacts, detection)
    cts = resolved.contacts
    t_start = time.perf_counter()
    steps, gyro = fuse_heading(run, odometry_steps(run), cfg.heading_source, cfg.gyro_bias)
    n = len(steps)
    npart = cfg.n_particles
    pose_state = cfg.state == "pose"
    cidx, keep = contact_steps(steps.t, cts, cfg.max_contact_gap)
    cdir = np.asarray(cts.direction, dtype=float)[keep] if len(cts) else np.zeros((0, 2))
    cdir = unit_rows(cdir[:, :2]) if cdir.size else cdir
    order = np.argsort(cidx, kind="stable")
    cidx, cdir = cidx[order], cdir[order]
    ctimes = np.asarray(cts.t, dtype=float)[keep][order] if len(cts) else np.zeros(0)
    yaw = float(np.asarray(run.odom.pose, dtype=float)[0, 2]) + np.cumsum(steps.delta[:, 2])
    slip = slip_corrected_steps(steps, yaw, ctimes, cdir, cfg.slip_window, cfg.slip_window_mode, cfg.slip_speed, cfg.slip_span)
    delta, slip_steps = slip.delta, slip.changed
    # removed slip as 1-sigma noise along the normal (body frame of the step's start), per step
    slip_n = (np.sqrt(slip.var)[:, None] * slip.normal).astype(np.float32) if cfg.slip_inflation and slip.changed else None
    dr = compose_increments(np.asarray(run.initial_pose, dtype=float), delta) if run.initial_pose is not None else None
    if not pose_state and dr is None:
        raise RunError(f"{run.source}: PF state 'position' needs the initial pose for the dead-reckoned heading")
    dmap = np.zeros((n, 2))
    if dr is not None:
        dmap[1:] = np.diff(dr[:, :2], axis=0)
    noise, measured = calibrated_noise(run, cfg.noise, cfg.noise_calibration, cfg.measured_distance_factor)
    if gyro is not None:
        noise = replace(noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=gyro.density)
    sxy32 = (np.sqrt(noise.position_cov(steps.dist, steps.dt)[:, 0, 0]) * cfg.noise_scale).astype(np.float32)
    syaw32 = (np.sqrt(noise.yaw_var(steps.dist, steps.dt)) * cfg.noise_scale).astype(np.float32)
    dmap32 = dmap.astype(np.float32)
    contact_at: dict[int, list[int]] = {}
    for j, k in enumerate(cidx.tolist()):
        contact_at.setdefault(k, []).append(j)

    p, th = _init_particles(run, esdf, cfg, rng)
    # per-particle heading-rate bias (pose state): the odometry heading drifts with the gyro bias or
    # a wheel yaw-scale error; contacts select the particles whose drift matches
    bias = (cfg.yaw_bias_sigma * rng.standard_normal(npart)).astype(np.float32) if pose_state and cfg.yaw_bias_sigma > 0 else None
    # per-particle yaw-increment and translation scale errors (pose state): heading drift with
    # rotation (wheel-derived heading) and distance error; contacts select them too
    yscale = (cfg.yaw_scale_sigma * rng.standard_normal(npart)).astype(np.float32) if pose_state and cfg.yaw_scale_sigma > 0 else None
    tscale = (1.0 + cfg.scale_sigma * rng.standard_normal(npart)).astype(np.float32) if pose_state and cfg.scale_sigma > 0 else None
    dt32 = steps.dt.astype(np.float32)
    w = np.full(npart, 1.0 / npart)
    out_pose = np.empty((n, 3))
    out_cov = np.empty((n, 2, 2))
    out_yvar = np.empty(n)
    heading_dr = dr[:, 2] if dr is not None else None

    def estimate_rows(px: np.ndarray, py: np.ndarray, cth: np.ndarray | None, sth: np.ndarray | None, rows: slice) -> None:
        # px, py: (L, N) float64; cth, sth: (L, N) cos/sin of the headings (pose state).
        # Weighted mean and covariance per row with the current weights w (E[x^2] - E[x]^2 in
        # float64 is exact enough: positions of tens of metres, variances above 1e-8 m^2).
        mx = px @ w
        my = py @ w
        cxx = (px * px) @ w - mx * mx
        cxy = (px * py) @ w - mx * my
        cyy = (py * py) @ w - my * my
        out_pose[rows, 0] = mx
        out_pose[rows, 1] = my
        out_cov[rows, 0, 0] = np.maximum(cxx, 0.0)
        out_cov[rows, 0, 1] = cxy
        out_cov[rows, 1, 0] = cxy
        out_cov[rows, 1, 1] = np.maximum(cyy, 0.0)
        if pose_state:
            w32 = w.astype(np.float32)
            sm = (sth @ w32).astype(float)  # type: ignore[operator]
            cm = (cth @ w32).astype(float)  # type: ignore[operator]
            out_pose[rows, 2] = np.arctan2(sm, cm)
            r = np.clip(np.hypot(sm, cm), 1e-12, 1.0)
            out_yvar[rows] = -2.0 * np.log(r)
        else:
            out_pose[rows, 2] = heading_dr[rows]  # type: ignore[index]
            out_yvar[rows] = 0.0

    def estimate_now(b: int) -> None:
        th32 = th.astype(np.float32)
        estimate_rows(p[None, :, 0], p[None, :, 1], np.cos(th32)[None], np.sin(th32)[None], slice(b, b + 1))

    estimate_now(0)
    free_steps = set(range(cfg.free_every, n, cfg.free_every)) if cfg.collisionless else set()
    boundaries = np.array(sorted(free_steps | set(contact_at)), dtype=np.int64)
    used = 0
    free_updates = 0
    resamples = 0
    snapshots: list[dict] = []
    inv2sfree = 0.5 / cfg.sigma_free**2
    k = 0
    bi = 0
    while k < n - 1:
        b = min(k + cfg.chunk_steps, n - 1)
        while bi < boundaries.size and boundaries[bi] <= k:
            bi += 1
        if bi < boundaries.size and boundaries[bi] <= b:
            b = int(boundaries[bi])
        rows = slice(k + 1, b + 1)
        length = b - k
        d = delta[rows].astype(np.float32)
        # float32 noise and trigonometry (10x cheaper than float64 sin/cos); positions and
        # headings accumulate in float64
        exy = rng.standard_normal((2, length, npart), dtype=np.float32)
        exy *= sxy32[rows][None, :, None]
        if pose_state:
            eth = rng.standard_normal((length, npart), dtype=np.float32)
            eth *= syaw32[rows][:, None]
            if bias is not None:
                eth += dt32[rows][:, None] * bias[None, :]
            if yscale is not None:
                eth += d[:, 2:3] * yscale[None, :]
            th_all = th[None, :] + _cumsum_rows(d[:, 2:3] + eth)
            thx = np.empty((length + 1, npart), dtype=np.float32)
            thx[0] = th
            thx[1:] = th_all
            c = np.cos(thx)
            s_ = np.sin(thx)
            # dx = c d0 - s d1 + e0, dy = s d0 + c d1 + e1, evaluated in place in the same order
            dx = np.multiply(c[:-1], d[:, 0:1])
            dx -= s_[:-1] * d[:, 1:2]
            dy = np.multiply(s_[:-1], d[:, 0:1])
            dy += c[:-1] * d[:, 1:2]
            if tscale is not None:
                dx *= tscale[None, :]
                dy *= tscale[None, :]
            if slip_n is not None and np.any(slip_n[rows, 0] != 0.0) | np.any(slip_n[rows, 1] != 0.0):
                a = rng.standard_normal((length, npart), dtype=np.float32)
                sn = slip_n[rows]
                dx += a * (c[:-1] * sn[:, 0:1] - s_[:-1] * sn[:, 1:2])
                dy += a * (s_[:-1] * sn[:, 0:1] + c[:-1] * sn[:, 1:2])
            dx += exy[0]
            dy += exy[1]
            cth, sth = c[1:], s_[1:]
        else:
            th_all = th[None, :]
            dx = dmap32[rows, 0:1] + exy[0]
            dy = dmap32[rows, 1:2] + exy[1]
            cth = sth = None
        px = p[:, 0] + _cumsum_rows(dx)
        py = p[:, 1] + _cumsum_rows(dy)
        estimate_rows(px, py, cth, sth, rows)
        p = np.stack([px[-1], py[-1]], axis=-1)
        th = (th_all[-1] + np.pi) % (2 * np.pi) - np.pi if pose_state else th
        k = b

        # --- updates at step b -----------------------------------------------------------------
        loglik = None
        here = contact_at.get(b)
        if here:
            head = th if pose_state else np.full(npart, float(heading_dr[b]))  # type: ignore[index]
            loglik = contact_log_likelihood(esdf, p, head, cdir[here], cfg)
            used += len(here)
        elif b in free_steps:
            # skip the per-particle query when the whole cloud is far from every obstacle
            spread = math.sqrt(max(float(out_cov[b, 0, 0] + out_cov[b, 1, 1]), 0.0))
            if esdf.query_scalar(float(out_pose[b, 0]), float(out_pose[b, 1]))[0] > 5.0 * spread + 0.05:
                continue
            dv = esdf.value(p)
            inside = dv < 0.0
            if np.any(inside):
                loglik = np.where(inside, -inv2sfree * dv * dv, 0.0)
                free_updates += 1
        if loglik is None:
            continue
        before = np.column_stack([p, th]) if (here and cfg.snapshots and len(snapshots) < 200) else None
        prior_w = w.copy() if before is not None else None
        lw = np.log(np.maximum(w, 1e-300)) + loglik
        lw -= lw.max()
        w = np.exp(lw)
        w /= w.sum()
        estimate_now(b)
        if before is not None:
            snapshots.append({"t": float(steps.t[b]), "before": before, "prior_weights": prior_w, "weights": w.copy()})
        if cfg.resample == "always" or effective_sample_size(w) < cfg.ess_fraction * npart:
            idx = systematic_resample(w, rng)
            p = p[idx]
            th = th[idx]
            if bias is not None:
                bias = bias[idx] + (cfg.yaw_bias_jitter * rng.standard_normal(npart)).astype(np.float32)
            if yscale is not None:
                yscale = yscale[idx] + (cfg.yaw_scale_jitter * rng.standard_normal(npart)).astype(np.float32)
            if tscale is not None:
                tscale = tscale[idx] + (cfg.scale_jitter * rng.standard_normal(npart)).astype(np.float32)
            w = np.full(npart, 1.0 / npart)
            resamples += 1
        if before is not None:
            snapshots[-1]["after"] = np.column_stack([p, th])
            snapshots[-1]["after_weights"] = w.copy()

    if not pose_state:
        out_pose[:, 2] = heading_dr  # type: ignore[index]
    return Estimate(
        method="pf",
        t=steps.t.copy(),
        pose=out_pose,
        cov=out_cov,
        yaw_var=out_yvar if pose_state else None,
        contacts_detected=len(cts),
        contacts_used=int(used),
        runtime_s=time.perf_counter() - t_start,
        extras={
            "state": cfg.state,
            "n_particles": npart,
            "resamples": resamples,
            "collisionless_updates": free_updates,
            "snapshots": snapshots,
            "contact_source": cts.source,
            "slip_corrected_steps": int(slip_steps),
            "heading": {"source": cfg.heading_source, "gyro_fused": gyro is not None,
                        "gyro_density": gyro.density if gyro is not None else None, "gyro_bias": 0.0 if cfg.gyro_bias is None else cfg.gyro_bias,
                        "yaw_bias_sigma": cfg.yaw_bias_sigma},
            "process_noise": {"xy_per_sqrt_m": noise.xy_per_sqrt_m, "xy_per_sqrt_s": noise.xy_per_sqrt_s,
                              "yaw_per_sqrt_m": noise.yaw_per_sqrt_m, "yaw_per_sqrt_s": noise.yaw_per_sqrt_s,
                              "calibration": cfg.noise_calibration if measured is not None else "profile",
                              "measured": measured},
            "contact_report": resolved.report(int(used), {
                f"no odometry within max_contact_gap ({cfg.max_contact_gap} s)": int((~keep).sum())}),
        },
    )
