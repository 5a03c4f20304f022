"""Active disambiguation: choose the next bump so that its outcome splits the pose hypotheses best.

With an unknown start, the robot localizes itself by bumping (:class:`~graphbounce.globalloc.pf.GlobalLocalizer`)
and chooses *which* wall to bump next:

* **Hypotheses**: ``hypotheses`` poses drawn from the particle filter by weight (systematic), each
  labelled with its mode. The **reference** is the drawn pose of the top mode nearest its mean: the
  motion is planned in its frame and executed by odometry (body frame), so every hypothesis sees the
  same body-frame motion.
* **Candidates**: the planner roadmap's bounce samples (``planner.roadmap``, points with outward
  normals) within ``reach`` m of the reference whose approach point (``approach`` m out along the
  normal) is reachable by a straight free segment from the reference, plus the first wall hit along
  ``rays`` directions from the reference (always available, also when no roadmap sample is in
  reach). A candidate's motion: straight to the approach point, then along the inward normal to the
  bounce point and ``overshoot`` m past it.
* **Predicted contact per hypothesis**: the candidate's body-frame polyline mapped through the
  hypothesis pose and marched through the ESDF (step ``step`` m): the first point inside the
  inflated obstacles is the predicted contact, with its arc length along the motion and the contact
  normal in the body frame; none: a predicted miss.
* **Score**: two hypotheses' outcomes are alike by the Gaussian kernel
  ``K = exp(-(da^2 / sigma_arc^2 + dn^2 / sigma_angle^2) / 2)`` of their arc-length and normal-angle
  differences (two misses: 1; a miss and a contact: 0): ``K`` is the measurement's likelihood of one
  hypothesis when the other is the truth. With each hypothesis in turn as the truth, the posterior
  over the modes is ``p(m | z_h) ~ sum_{h' in m} w_h' K_hh'``; the expected entropy reduction of the
  mode set is ``H(M) - sum_h w_h H(M | z_h)``. Since a single broad mode also holds poses a contact
  would tell apart, the hypothesis-level reduction ``-sum_h w_h log2 sum_h' w_h' K_hh'`` (the
  mutual information of pose and outcome for this kernel) is added with weight ``within_weight``.
  The chosen candidate maximises ``gain - length_weight * L`` (bits, bits per metre), with ``L`` the
  expected length driven: over the hypotheses, the arc length to each one's predicted contact (a
  miss: the whole motion, overshoot included).
* **Execution**: the navigation controller's motion primitives (:class:`graphbounce.nav.controller.Controller`:
  ``goto`` the approach point, ``bounce`` into the wall, back off); every contact, planned or not,
  goes to the particle filter; the next candidate is chosen after each contact or miss.
* **Hand-over**: once the filter is confident (converged, top mode >= 0.95, small covariance), an
  online smoother is started at the top mode's mean and covariance and the ordinary navigation loop
  (:func:`graphbounce.nav.loop.navigate`, bounce planner) drives to the goal.

Frames: poses in ``map`` (x, y m; yaw rad); motions in ``base_link`` (by odometry).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from graphbounce.core import checks
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between, compose, rot2
from graphbounce.detection import DetectionConfig
from graphbounce.errors import ConfigError
from graphbounce.filters.resampling import systematic_resample
from graphbounce.globalloc.pf import GlobalConfig, GlobalLocalizer
from graphbounce.nav.config import NavConfig
from graphbounce.nav.controller import Controller
from graphbounce.nav.records import NavLog, NavOutcome


@dataclass(frozen=True)
class ActiveConfig:
    """Options of active disambiguation (units in brackets).

    Attributes:
        max_contacts: give up localizing after this many contacts (and misses) [-].
        hypotheses: poses drawn from the filter that predict each candidate's outcome [-].
        candidates: at most this many roadmap bounce samples scored per decision (nearest first) [-].
        reach: bounce samples within this distance of the reference pose [m].
        rays: extra candidates: the first wall hit along this many directions [-].
        approach: approach point distance off the wall along the normal [m].
        overshoot: drive this far past the bounce point before calling it a miss [m].
        step: ESDF march step of the outcome prediction [m].
        sigma_arc, sigma_angle: outcome similarity kernel: arc length [m], body-frame normal angle [rad].
        within_weight: weight of the hypothesis-level entropy reduction added to the mode-level one [-].
        length_weight: cost of the expected length driven [bits / m].
    """

    max_contacts: int = 16
    hypotheses: int = 300
    candidates: int = 80
    reach: float = 12.0
    rays: int = 24
    approach: float = 0.4
    overshoot: float = 0.8
    step: float = 0.05
    sigma_arc: float = 0.15
    sigma_angle: float = 0.2
    within_weight: float = 0.2
    length_weight: float = 0.05

    def __post_init__(self) -> None:
        checks.integer(self, "max_contacts", "hypotheses", "candidates", "rays", minimum=1)
        checks.positive(self, "reach", "approach", "overshoot", "step", "sigma_arc", "sigma_angle")
        checks.nonnegative(self, "within_weight", "length_weight")


class GlobalEstimator:
    """The navigation controller's estimator interface over a :class:`GlobalLocalizer`.

    ``current_pose`` is a reference pose (set by :meth:`set_reference`, else the top mode's mean at
    the filter's latest mode update) composed with the odometry since; its position covariance is the
    top mode's. Contacts go to the filter; inflation and free-space observations are not used.
    """

    def __init__(self, localizer: GlobalLocalizer) -> None:
        self.gl = localizer
        self._odom: np.ndarray | None = None
        self._ref: tuple[np.ndarray, np.ndarray] | None = None  # (map pose, odom pose) of the reference
        self._n_contacts = 0

    @property
    def contacts_detected(self) -> int:
        """Contacts passed in so far."""
        return self._n_contacts

    def add_odometry(self, t: float, pose_odom: np.ndarray, twist: np.ndarray | None = None) -> None:
        """One odometry message (stamp s, pose in ``odom``)."""
        self._odom = np.asarray(pose_odom, float).reshape(3).copy()
        self.gl.add_odometry(float(t), self._odom)

    def add_gyro(self, t: np.ndarray, wz: np.ndarray) -> None:
        """Gyro yaw rates (unused: the odometry carries the heading)."""

    def add_contact(self, t: float, direction_body: np.ndarray, direction_sigma: float | None = None) -> int:
        """A detected contact (stamp s, body-frame direction; its direction sigma is unused); returns its index or -1 if unused."""
        out = self.gl.add_contact(float(t), np.asarray(direction_body, float))
        if out is None:
            return -1
        self._n_contacts += 1
        self._ref = None  # the modes moved: the top mode is the reference until the next decision
        return self._n_contacts - 1

    def add_free_space_observation(self, t: float | None = None, margin: float = 0.0) -> int:
        """Not used by the particle filter (returns -1)."""
        return -1

    def set_reference(self, pose_map: np.ndarray) -> None:
        """Plan and drive in the frame of ``pose_map`` (map) from the current odometry on."""
        if self._odom is not None:
            self._ref = (np.asarray(pose_map, float).reshape(3).copy(), self._odom.copy())

    def current_pose(self) -> np.ndarray:
        """(3,) reference (or top-mode) pose composed with the odometry since (map)."""
        if self._ref is None:
            top = self.gl.top_pose()
            if top is None or self._odom is None:
                return np.zeros(3)
            self._ref = (top, self._odom.copy())
        if self._odom is None:
            return self._ref[0].copy()
        return compose(self._ref[0], between(self._ref[1], self._odom))

    def current_position_cov(self) -> np.ndarray:
        """(2, 2) position covariance of the top mode (map, m^2)."""
        if not self.gl.modes:
            return np.eye(2) * 1e4
        return np.asarray(self.gl.modes[0].cov[:2, :2], float)

    def inflate(self, extra_cov: np.ndarray, shift: np.ndarray | None = None) -> None:
        """Not used (the particle filter's modes carry the ambiguity)."""

    def last_contact(self) -> Any:
        """No hypothesis records (None)."""
        return None


@dataclass
class Decision:
    """One chosen bump: reference pose, candidate bounce point and normal (map, in the reference's
    frame), its expected entropy reduction (bits: the score's gain, and its mode-level and
    hypothesis-level parts), expected length driven (m), candidates scored, modes."""

    t: float
    reference: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    gain_bits: float
    length_m: float
    gain_modes_bits: float
    gain_within_bits: float
    candidates: int
    modes: int
    kind: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"t": float(self.t), "reference": [float(v) for v in self.reference], "point": [float(v) for v in self.point],
                "normal": [float(v) for v in self.normal], "gain_bits": float(self.gain_bits), "length_m": float(self.length_m),
                "gain_modes_bits": float(self.gain_modes_bits), "gain_within_bits": float(self.gain_within_bits),
                "candidates": int(self.candidates), "modes": int(self.modes), "kind": self.kind}


def outcome_gain(arc: np.ndarray, ang: np.ndarray, label: np.ndarray, w: np.ndarray, sigma_arc: float, sigma_angle: float) -> tuple[float, float]:
    """Expected entropy reductions (bits) of the mode set and of the hypothesis set for one candidate.

    Args:
        arc, ang: (H,) predicted arc length (m; inf: miss) and body-frame normal angle (rad) per hypothesis.
        label: (H,) mode label per hypothesis; w: (H,) weights (sum 1).
        sigma_arc, sigma_angle: the similarity kernel (m, rad).

    Returns:
        (mode-level reduction ``H(M) - E H(M | z)``, hypothesis-level ``-E log2 sum w K``).
    """
    hit = np.isfinite(arc)
    a = np.where(hit, arc, 0.0)
    g = np.where(hit, ang, 0.0)
    da = (a[:, None] - a[None, :]) / sigma_arc
    dg = ((g[:, None] - g[None, :] + math.pi) % (2 * math.pi) - math.pi) / sigma_angle
    k = np.exp(-0.5 * (da * da + dg * dg))
    k = np.where(hit[:, None] == hit[None, :], k, 0.0)
    k = np.where(~hit[:, None] & ~hit[None, :], 1.0, k)
    kw = k * w[None, :]
    z = kw.sum(axis=1)  # (H,) sum_h' w_h' K_hh' >= w_h > 0
    within = float(-(w * np.log2(z)).sum())
    _, inv = np.unique(label, return_inverse=True)
    m = int(inv.max()) + 1
    onehot = np.zeros((w.size, m))
    onehot[np.arange(w.size), inv] = 1.0
    pm = (kw @ onehot) / z[:, None]  # (H, M) p(m | z_h)
    hm = -np.where(pm > 0, pm * np.log2(np.maximum(pm, 1e-300)), 0.0).sum(axis=1)
    prior = np.bincount(inv, weights=w, minlength=m)
    prior = prior[prior > 0]
    h0 = float(-(prior * np.log2(prior)).sum())
    return h0 - float((w * hm).sum()), within


def predict_outcomes(esdf: ESDF, poses: np.ndarray, path_body: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Predicted first contact of a body-frame motion from each hypothesis pose.

    Args:
        esdf: inflated ESDF.
        poses: (H, 3) hypothesis poses (map).
        path_body: (P, 2) polyline in the body frame of the hypotheses (starting at the origin), m.
        step: march step (m).

    Returns:
        arc length at the first point with ESDF < 0 (H,) m (inf: no contact along the polyline), and
        the body-frame angle of the ESDF outward normal there (H,) rad (nan for no contact).
    """
    seg = np.diff(path_body, axis=0)
    lens = np.hypot(seg[:, 0], seg[:, 1])
    total = float(lens.sum())
    s = np.arange(step, total + 1e-9, step)
    if s.size == 0:
        return np.full(poses.shape[0], np.inf), np.full(poses.shape[0], np.nan)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lens) - 1)
    frac = (s - cum[k]) / np.maximum(lens[k], 1e-12)
    pts = path_body[k] + seg[k] * frac[:, None]  # (S, 2) body frame
    c, sn = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    wx = poses[:, 0:1] + c[:, None] * pts[None, :, 0] - sn[:, None] * pts[None, :, 1]
    wy = poses[:, 1:2] + sn[:, None] * pts[None, :, 0] + c[:, None] * pts[None, :, 1]
    flat = np.column_stack([wx.ravel(), wy.ravel()])
    v = esdf.value(flat).reshape(wx.shape)
    hit = v < 0.0
    any_hit = hit.any(axis=1)
    first = np.argmax(hit, axis=1)
    arc = np.where(any_hit, s[first], np.inf)
    ang = np.full(poses.shape[0], np.nan)
    if np.any(any_hit):
        h = np.nonzero(any_hit)[0]
        p = np.column_stack([wx[h, first[h]], wy[h, first[h]]])
        n = esdf.normal(p)[0]
        ang[h] = np.arctan2(n[:, 1], n[:, 0]) - poses[h, 2]
        ang[h] = (ang[h] + math.pi) % (2 * math.pi) - math.pi
    return arc, ang


def _ray_candidates(ray: Any, ref: np.ndarray, n_rays: int, reach: float, step: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The first wall hit along ``n_rays`` directions from ``ref`` within ``reach`` m: (robot-centre
    contact point, unit outward normal) pairs, by the navigation controller's ray march ``ray``."""
    out = []
    for a in np.linspace(0.0, 2 * math.pi, n_rays, endpoint=False):
        u = np.array([math.cos(a), math.sin(a)])
        hit = ray(ref[:2], u, step, reach)
        if hit is not None:
            out.append((ref[:2] + hit[0] * u, hit[1]))
    return out


def choose_bump(gl: GlobalLocalizer, esdf: ESDF, roadmap: Any, cfg: ActiveConfig, rng: np.random.Generator,
                ray: Any = None) -> Decision | None:
    """Choose the next bump for the filter's current hypotheses (see the module docstring).

    Args:
        gl: the filter.
        esdf: the map's ESDF inflated by the robot radius.
        roadmap: the planner's roadmap (bounce samples; its ``segments_free`` checks the approach
            segments), or None.
        cfg: :class:`ActiveConfig`.
        rng: randomness (the hypothesis draw).
        ray: the navigation controller's ray march ``(p, u, step, range) -> (distance, normal) | None``
            for the ray candidates (``graphbounce.nav.controller.first_wall_hit`` on the map), or None (no ray candidates).

    Returns:
        the :class:`Decision` (in the reference hypothesis' map frame), or None without any candidate.
    """
    gl.finish()
    xy, yaw, w = gl.particles()
    h = cfg.hypotheses
    idx = systematic_resample(w, rng, n=h)
    poses = np.column_stack([xy[idx], yaw[idx]])
    hw = np.full(h, 1.0 / h)
    # mode labels of the drawn hypotheses: the filter's own (particles of negligible modes: one more label)
    modes = gl.modes
    label = np.asarray(gl.mode_labels, dtype=np.int64)[idx]
    label = np.where(label < 0, len(modes), label)
    if modes:
        top = modes[0].pose
        in_top = np.nonzero(label == 0)[0]
        cand_ref = in_top if in_top.size else np.arange(h)
        j = cand_ref[np.argmin(np.hypot(poses[cand_ref, 0] - top[0], poses[cand_ref, 1] - top[1]))]
    else:
        j = 0
    ref = poses[j].copy()
    if float(esdf.value(ref[None, :2])[0]) < 0.0:  # the reference must be in free space
        free = np.nonzero(esdf.value(poses[:, :2]) >= 0.0)[0]
        if free.size:
            j = int(free[0])
            ref = poses[j].copy()
    cands: list[tuple[np.ndarray, np.ndarray, str]] = []
    if roadmap is not None:
        b = np.nonzero(roadmap.is_bounce)[0]
        if b.size:
            d = np.hypot(*(roadmap.points[b] - ref[None, :2]).T)
            near = b[d <= cfg.reach]
            near = near[np.argsort(d[d <= cfg.reach])][: 4 * cfg.candidates]
            if near.size:
                # straight approach segments checked by the planner's collision check (the endpoints'
                # bases: their own ESDF, at most the roadmap's edge clearance)
                app = roadmap.points[near] + cfg.approach * roadmap.normals[near]
                clear = float(roadmap.config.edge_clearance)
                base_a = min(clear, max(float(esdf.value(ref[None, :2])[0]), 0.0))
                base_b = np.clip(esdf.value(app), 0.0, clear)
                ok = roadmap.segments_free(ref[:2], app, base_a, base_b)
                for i in near[ok][: cfg.candidates].tolist():
                    cands.append((roadmap.points[i], roadmap.normals[i], "roadmap"))
    if ray is not None:
        for p, n in _ray_candidates(ray, ref, cfg.rays, cfg.reach, cfg.step):
            cands.append((p, n, "ray"))
    if not cands:
        return None
    best: tuple[float, int, float, float, float, float] | None = None
    inv = rot2(float(ref[2])).T
    for ci, (p, n, kind) in enumerate(cands):
        if kind == "roadmap":
            a = p + cfg.approach * n
            pts_map = np.array([ref[:2], a, p, p - cfg.overshoot * n])
        else:
            u = p - ref[:2]
            u = u / max(float(np.hypot(*u)), 1e-9)
            pts_map = np.array([ref[:2], p, p + cfg.overshoot * u])
        body = (pts_map - ref[None, :2]) @ inv.T
        full = float(np.hypot(*np.diff(pts_map, axis=0).T).sum())  # to the wall and the overshoot past it
        arc, ang = predict_outcomes(esdf, poses, body, cfg.step)
        # the expected length driven: each hypothesis drives until its predicted contact (a miss: the
        # whole motion, overshoot included), not the planned length of the reference alone
        length = float(np.sum(hw * np.minimum(np.where(np.isfinite(arc), arc, full), full)))
        g_modes, g_within = outcome_gain(arc, ang, label, hw, cfg.sigma_arc, cfg.sigma_angle)
        gain = g_modes + cfg.within_weight * g_within
        score = gain - cfg.length_weight * length
        if best is None or score > best[0]:
            best = (score, ci, gain, length, g_modes, g_within)
    assert best is not None
    _, ci, gain, length, g_modes, g_within = best
    p, n, kind = cands[ci]
    return Decision(t=gl.now, reference=ref, point=np.asarray(p, float).copy(), normal=np.asarray(n, float).copy(),
                    gain_bits=float(gain), length_m=float(length),
                    gain_modes_bits=float(g_modes), gain_within_bits=float(g_within), candidates=len(cands), modes=len(gl.modes), kind=kind)


@dataclass
class ActiveOutcome:
    """Outcome of :func:`localize_actively`: confident or not, contacts and time used, the decisions,
    the top mode at the end (map), and the controller's log."""

    converged: bool
    contacts: int
    misses: int
    duration_s: float
    decisions: list[Decision]
    pose: np.ndarray | None
    cov: np.ndarray | None
    log: NavLog = field(default_factory=NavLog)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"converged": bool(self.converged), "contacts": int(self.contacts), "misses": int(self.misses),
                "duration_s": float(self.duration_s), "decisions": [d.as_dict() for d in self.decisions],
                "pose": None if self.pose is None else [float(v) for v in self.pose],
                "cov": None if self.cov is None else np.asarray(self.cov, float).tolist()}


def localize_actively(robot: Any, esdf: ESDF, roadmap: Any, nav: NavConfig | None = None, config: ActiveConfig | None = None,
                      global_config: GlobalConfig | None = None, rng: np.random.Generator | None = None,
                      drive: str = "omni", detection: DetectionConfig | None = None,
                      region: tuple[float, float, float, float] | None = None) -> tuple[ActiveOutcome, GlobalLocalizer]:
    """Localize ``robot`` from an unknown start by chosen bumps until the filter is confident.

    Args:
        robot: a :class:`graphbounce.nav.robot.Robot`.
        esdf: the map's ESDF inflated by the robot radius.
        roadmap: the planner's roadmap (``BouncePlanner.roadmap``; bounce samples), or None (ray candidates only).
        nav: navigation parameters (speed, back-off, control period); its consistency guards are off here.
        config: :class:`ActiveConfig`.
        global_config: the particle filter's :class:`GlobalConfig`.
        rng: randomness (filter and hypothesis draws).
        drive: "omni" or "diff".
        detection: the IMU contact detector's configuration.
        region: start region ``(x0, y0, x1, y1)`` (m) or None.

    Returns:
        (:class:`ActiveOutcome`, the filter).
    """
    cfg = config or ActiveConfig()
    ncfg = replace(nav or NavConfig(), consistency=False, miss_free_space=False)
    rng = rng if rng is not None else np.random.default_rng(0)
    gl = GlobalLocalizer(esdf, global_config, rng, region)
    est = GlobalEstimator(gl)
    log = NavLog()
    ctl = Controller(robot, est, esdf, ncfg, drive, "bounce", detection, log)
    ctl.feed(robot.command(0.0, 0.0, 0.0, ncfg.control_dt))
    t0 = robot.now()
    decisions: list[Decision] = []
    while not gl.confident and ctl.contacts_seen + ctl.missed < cfg.max_contacts and ctl.elapsed() < ncfg.max_duration:
        if gl.contacts_total == 0:
            # nothing known yet: drive straight ahead (body frame) until the first wall
            ref = est.current_pose()
            est.set_reference(ref)
            ahead = ref[:2] + 50.0 * np.array([math.cos(ref[2]), math.sin(ref[2])])
            ctl.hold_yaw = float(ref[2]) if drive == "omni" else None
            ctl.bounce(ahead, -np.array([math.cos(ref[2]), math.sin(ref[2])]))
            continue
        d = choose_bump(gl, esdf, roadmap, cfg, rng, ray=ctl.ray)
        if d is None:
            break
        decisions.append(d)
        est.set_reference(d.reference)
        ctl.hold_yaw = float(d.reference[2]) if drive == "omni" else None
        c0 = ctl.contacts_seen
        if d.kind == "roadmap":
            a = d.point + cfg.approach * d.normal
            ok, _ = ctl.goto(a, d.reference[:2].copy())
            if ctl.contacts_seen > c0:
                continue  # an earlier contact than this hypothesis predicted: choose again
            ctl.bounce(d.point, d.normal)
        else:
            ctl.bounce(d.point, d.normal)
    top = gl.modes[0] if gl.modes else None
    return ActiveOutcome(converged=gl.confident, contacts=ctl.contacts_seen, misses=ctl.missed, duration_s=robot.now() - t0,
                         decisions=decisions, pose=None if top is None else est.current_pose(),
                         cov=None if top is None else np.asarray(top.cov, float), log=log), gl


@dataclass
class ActiveTrial:
    """One simulated ``navigate --start unknown`` trial, judged by ground truth.

    Attributes:
        localization: the active phase's :class:`ActiveOutcome`.
        contacts_to_converge: contacts the filter used until it was confident (None: never).
        error_at_convergence_m: true position error of the top mode then (m).
        navigation: the loop's :class:`NavOutcome` to the goal (None if not converged).
        reached: the true final position within the goal tolerance.
        final_error_m: true distance from the final position to the goal (m).
        wall_time_s: computing time (s).
    """

    localization: ActiveOutcome
    contacts_to_converge: int | None
    error_at_convergence_m: float | None
    navigation: NavOutcome | None
    reached: bool
    final_error_m: float
    wall_time_s: float
    gt_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gt_pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        nav = self.navigation
        return {"start": "unknown", "localization": self.localization.as_dict(), "converged": bool(self.localization.converged),
                "contacts_to_converge": self.contacts_to_converge, "error_at_convergence_m": self.error_at_convergence_m,
                "reached": bool(self.reached), "final_error_m": float(self.final_error_m), "wall_time_s": float(self.wall_time_s),
                "navigation": None if nav is None else {"reason": nav.reason, "contacts": int(nav.contacts), "replans": int(nav.replans),
                                                        "duration_s": float(nav.duration_s),
                                                        "final_uncertainty_m": float(nav.final_uncertainty)}}


def navigate_unknown_sim(
    esdf: ESDF,
    start: np.ndarray,
    goal: np.ndarray,
    nav: NavConfig | None = None,
    seed: int = 0,
    planner: Any = None,
    config: ActiveConfig | None = None,
    global_config: GlobalConfig | None = None,
    drive: str = "omni",
    smoother_config: Any = None,
    detection: DetectionConfig | None = None,
    goal_tolerance: float = 0.3,
    estimator: str = "fixed-lag",
    sim_config: Any = None,
    navigate_to_goal: bool = True,
) -> ActiveTrial:
    """Simulate ``navigate --start unknown``: the robot starts at ``start`` (true pose, map) but
    knows nothing; it localizes by chosen bumps, then navigates to ``goal`` with the bounce planner.

    Raises:
        ConfigError: an unknown estimator.
    """
    from graphbounce.nav.loop import navigate
    from graphbounce.nav.sim_robot import SimulatedRobot
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.online import OnlineSmoother
    from planner.api import BouncePlanner, PlannerConfig

    if estimator not in ("fixed-lag", "isam2"):
        raise ConfigError(f"navigate --start unknown: estimator must be fixed-lag or isam2, got {estimator!r}")
    wall0 = time.perf_counter()
    ncfg = nav or NavConfig()
    smoother_config = smoother_config or SmootherConfig()
    pl = planner or BouncePlanner(esdf, PlannerConfig(noise=smoother_config.noise))
    gcfg = global_config or GlobalConfig(noise=smoother_config.noise)
    sim = Simulator(esdf, sim_config, rng=seed, start_pose=np.asarray(start, float), drive=drive)
    robot = SimulatedRobot(sim)
    act, gl = localize_actively(robot, esdf, pl.roadmap, ncfg, config, gcfg, np.random.default_rng(seed + 7919), drive, detection)
    gt = sim.ground_truth()
    conv_n = gl.contacts_to_converge if act.converged else None
    err_conv = None
    if act.converged and gl.converged_at is not None:
        o = next(o for o in gl.outcomes if o.t == gl.converged_at)
        i = int(np.argmin(np.abs(gt.t - o.t)))
        err_conv = float(math.hypot(o.top_pose[0] - gt.pose[i, 0], o.top_pose[1] - gt.pose[i, 1]))
    nav_out = None
    if act.converged and navigate_to_goal and act.pose is not None and act.cov is not None:
        pose = np.asarray(act.pose, float)
        c = np.asarray(act.cov, float).copy()
        r = rot2(float(pose[2]))
        c[:2, :2] = r.T @ c[:2, :2] @ r  # the smoother's prior is in the body frame
        c[:2, 2] = r.T @ c[:2, 2]
        c[2, :2] = c[:2, 2]
        c = 0.5 * (c + c.T) + np.diag([1e-6, 1e-6, 1e-6])
        sm = OnlineSmoother(esdf, pose, c, replace(smoother_config, detect_from_imu=False), mode=estimator)
        nav_out = navigate(robot, sm, pl, np.asarray(goal, float), ncfg, mode="bounce", drive=drive, detection=detection)
    final = sim.pose
    err = float(np.hypot(*(final[:2] - np.asarray(goal, float))))
    gt = sim.ground_truth()
    return ActiveTrial(localization=act, contacts_to_converge=conv_n, error_at_convergence_m=err_conv, navigation=nav_out,
                       reached=bool(nav_out is not None and err <= goal_tolerance), final_error_m=err,
                       wall_time_s=time.perf_counter() - wall0, gt_t=gt.t, gt_pose=gt.pose)
