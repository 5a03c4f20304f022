"""Global localization by contacts: a pose particle filter that starts from "anywhere".

State: N particles ``(x, y, yaw)`` in ``map`` with weights. Fed in time order, online:

* **Initialisation**: uniform over the free space of the ESDF (robot-radius inflated: ESDF > 0)
  inside the start region, or over the whole map; heading uniform.
* **Prediction**: the body-frame odometry increment since the last propagation, applied in blocks of
  at most ``step_distance`` m / ``step_yaw`` rad / ``step_time`` s, each particle rotating it by its
  own heading, with the noise of :class:`~graphbounce.core.noise.OdometryNoise` (times
  ``noise_scale``) for the block's distance and time.
* **Free space**: after every block, particles inside the inflated obstacles (ESDF < 0) are
  down-weighted by ``N(d; 0, sigma_free)`` (the robot cannot be there); resampled (no roughening)
  when the effective sample size drops below ``ess_fraction * N``.
* **Contact**: ``chi2 = d^2 / sigma_d^2 + |n - R(yaw) f|^2 / sigma_f^2`` with ``d`` the ESDF value and
  ``n`` the outward normal at the particle and ``f`` the measured force direction (``base_link``)
  rotated by the particle's heading; the likelihood is robust,
  ``(1 - eps) exp(-chi2 / 2) + eps exp(-gate / 2)``, so one false contact cannot wipe out the truth.
  Before the update each particle is split into ``children`` copies jittered by a small Gaussian
  kernel (a regularised filter: the kernel-smoothed prior is sampled more densely where the
  contact likelihood is narrow), then low-variance (systematic) resampling brings the set back to N.
* **Contact-manifold reset** (at the first contact, and whenever no particle explains a contact
  before convergence or a kidnap is detected): the uniform prior pushed through the odometry is
  itself uniform over free space, so its posterior after one contact is drawn directly, densely:
  positions from the band ``|ESDF| <= 3 sigma_d`` around the inflated obstacles, headings from the
  measured force direction and the normal there; each candidate is importance-weighted by the exact
  contact likelihood over its heading proposal, by the free-space likelihood of its odometry path
  traced backwards to the reset's anchor (the start, or the first contact a kidnap left
  unexplained), by the robust contact likelihood of every earlier contact since the anchor at the
  pose the traced odometry gives (both tests widened by the traced odometry's uncertainty: white
  noise, the heading noise's lateral effect, the translation-scale and heading-rate-bias spreads),
  and, at the start, by lying inside the start region. ``reset_candidates * N`` candidates are
  resampled to N.
* **Elsewhere mass**: the probability that the robot is not where the particles are (a kidnap, or
  a truth the particles lost). At each contact (also while tracking, also for a contact that
  fails the kidnap test and does not move the particles) it grows by ``elsewhere_hazard``,
  then its Bayes update weighs the contact's likelihood under the particles (their weighted mean,
  robust) against that of a pose uniform over the free space and heading (the distance factor
  averaged over the free cells, the normal factor averaged over the heading in closed form). The
  modes' probabilities are scaled by ``1 - elsewhere``. Before convergence, above ``elsewhere_reset`` (or when no
  particle explains the contact) the set is re-drawn: that share from the contact manifold, the
  rest from the updated particles, anchored at this contact (the contacts before it may belong to
  another place).
* **Outside probability**: the probability that the truth left the set before one of the last
  ``outside_history`` contacts and stays away, moving with the odometry: a change-point posterior
  (prior ``elsewhere_hazard`` per contact) weighing the particles' predictive likelihoods of the
  contacts since each possible departure against their marginal likelihood under a robot anywhere
  on the map (:meth:`~graphbounce.globalloc.manifold.ContactManifold.window_logliks`). The modes
  are scaled by ``1 - max(elsewhere, outside)`` (``outside`` at the upper bound below); not confident while it exceeds
  ``1 - converge_probability``; above ``elsewhere_reset`` a re-draw (before convergence, anchored at
  the most likely departure) or a kidnap (while tracking). The marginals are importance-sampled in
  batches of ``outside_candidates * N`` draws; the same posterior from their upper bounds
  (:class:`~graphbounce.globalloc.manifold.WindowMarginals`: two standard errors by the draws'
  effective sample size, plus the most a region no draw reached can hold) must stay within
  ``1 - converge_probability``, else more batches, up to ``outside_max_candidates * N`` draws;
  still above it, the outside probability is unjudged (a truth the draws missed could hide in the
  gap): no convergence, not confident. After a reset, until a contact has judged
  the first dual draw, the dual draw's ``dual_weight`` is held open as well.
* **Dual draw** before convergence: after each contact's update and convergence test,
  ``dual_fraction`` of the particles is replaced by such a fresh draw, its backward tests limited
  to the last ``dual_history`` contacts, carrying ``dual_weight`` of the probability (a mixture of
  two estimates of the posterior; the draw's is wider, so it gets a small share); the next contact
  judges them with the others before they count. It keeps a mode that particle depletion lost,
  or that a teleport before those contacts moved, in the set.
* **Modes** (:func:`~graphbounce.globalloc.modes.extract_modes`) after every update; **converged**
  once the top mode holds >= ``converge_probability`` with a 1-sigma position semi-major axis <=
  ``converge_sigma_xy`` and heading sigma <= ``converge_sigma_yaw``; then it stays converged
  (tracking, its covariance growing between contacts) while the top mode holds >=
  ``keep_probability``, until the kidnap test fires; :attr:`GlobalLocalizer.confident` (and each
  :class:`ContactOutcome`'s ``converged``) holds while it tracks with a top-mode 1-sigma position
  semi-major axis <= ``keep_sigma_xy`` and its latest contact passed the kidnap test.
* **Kidnap test** while converged: the share of the top mode's weight (prediction before the
  update) whose contact chi-square is within ``kidnap_gate``; a contact with a share below
  ``kidnap_mass`` is a failure and does not update the particles; when ``kidnap_failures`` of the
  last ``kidnap_window`` contacts failed, the hypothesis no longer explains the contacts: the
  filter leaves convergence and resets on the contact manifold, anchored at the first failed
  contact. (The mode's particles, not a Gaussian about its mean: a wide or curved mode at a corner
  is judged by where its particles are.)

The options are :class:`~graphbounce.globalloc.config.GlobalConfig`; the contact likelihoods live in
:mod:`graphbounce.globalloc.likelihood`, the contact-manifold draws and their backward tests in
:mod:`graphbounce.globalloc.manifold`, the modes in :mod:`graphbounce.globalloc.modes`. The module is a little
over 600 lines because what is left is one state machine (prediction, contact update, resets, kidnap) over one set of
particle arrays; splitting it would pass those arrays between modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between
from graphbounce.errors import ConfigError
from graphbounce.filters.resampling import effective_sample_size, systematic_resample
from graphbounce.globalloc.config import GlobalConfig
from graphbounce.globalloc.likelihood import (change_point_outside, contact_chi2, mode_chi2, robust_loglik, uniform_pose_loglik,
                                              wrap)
from graphbounce.globalloc.manifold import ContactManifold
from graphbounce.globalloc.modes import Mode, cluster_modes

__all__ = ["ContactOutcome", "GlobalConfig", "GlobalLocalizer"]


@dataclass
class ContactOutcome:
    """What one contact did: stamp (s); chi2 under the top mode's mean and covariance before the
    update (nan if not converged); best chi2 over the particles; the share of the top mode's weight
    that explains it within the kidnap gate (the kidnap test's statistic; nan if not converged); whether it triggered a reset / a kidnap detection;
    after the update: the top mode's pose (3,), probability and 1-sigma semi-major axis (m), the
    heading sigma (rad), the number of modes, whether the filter is converged, and the "outside"
    probability (the truth left the particle set within the last contacts)."""

    t: float
    chi2_top: float
    chi2_best: float
    reset: bool
    kidnap: bool
    explained_top: float = math.nan
    top_pose: np.ndarray | None = None
    top_probability: float = 0.0
    top_sigma_xy: float = math.inf
    top_sigma_yaw: float = math.inf
    n_modes: int = 0
    converged: bool = False
    outside: float = 0.0


class GlobalLocalizer:
    """The global-localization particle filter (see the module docstring), fed in time order.

    Args:
        esdf: the map's ESDF (inflated by the robot radius).
        config: :class:`GlobalConfig`.
        rng: randomness.
        region: start region ``(x0, y0, x1, y1)`` in ``map`` (m), or None for the whole map.

    Raises:
        ConfigError: a start region without free space.
    """

    def __init__(self, esdf: ESDF, config: GlobalConfig | None = None, rng: np.random.Generator | None = None,
                 region: tuple[float, float, float, float] | None = None) -> None:
        self.esdf = esdf
        self.cfg = config or GlobalConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.region = None if region is None else tuple(float(v) for v in region)
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            self.region = (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
        n = self.cfg.n_particles
        self.xy, self.yaw = self._uniform(n)
        self.scale = self._scales(n)  # (N, 3): translation and heading scale errors, heading-rate bias (rad/s)
        self.w = np.full(n, 1.0 / n)
        self.converged = False
        self.converged_at: float | None = None
        self.contacts_since_reset = 0
        self.contacts_to_converge: int | None = None
        self.contacts_total = 0
        self.kidnaps: list[float] = []
        self.convergences: list[tuple[float, int]] = []  # (stamp s, contacts since the global (re)start)
        self._reset_contact_count = 0
        self.resets: list[float] = []
        self.outcomes: list[ContactOutcome] = []
        self.modes: list[Mode] = []
        self._odom_last: np.ndarray | None = None  # odometry pose of the last propagation
        self._odom_now: np.ndarray | None = None
        self._t_last = 0.0
        self._t_now = 0.0
        self.manifold = ContactManifold(esdf, self.cfg, self.region)  # draws, and the odometry/contacts since the anchor
        self._recent: list[tuple[float, bool]] = []  # (t, failed) of contacts since convergence
        self.elsewhere = 0.0  # probability that the robot is not where the particles are
        self._else_lik: float | None = None
        self.outside = 0.0  # probability that the truth left the particles within the last contacts (persistently)
        self._rng_outside = self.rng.spawn(1)[0]  # its draws: a stream of their own (the filter's draws stay as without it)
        self._lpf: list[tuple[float, float]] = []  # (t, log predictive likelihood under the particles) since the last reset
        self._log_m_prev: dict[float, float] = {}  # log marginal under "outside" of each window at the last contact
        self.outside_ess = math.inf  # smallest importance-sampling ESS of the outside windows at the last contact
        self.outside_upper = 0.0  # the outside probability from the windows' upper bounds (WindowMarginals.log_upper)
        self.outside_unjudged = False  # the outside probability not judged by its draws: no convergence, not confident
        self._dual_state = 0  # since the last reset: 0 no dual draw yet, 1 injected, 2 judged by a contact
        self.mode_labels = np.zeros(n, dtype=np.int64)  # each particle's index in ``modes`` (-1: a negligible mode)
        self._update_modes()

    # --- inputs ------------------------------------------------------------------------------------
    def add_odometry(self, t: float, pose_odom: np.ndarray) -> None:
        """One wheel-odometry message: stamp (s) and dead-reckoned pose (x, y, yaw) in ``odom``."""
        p = np.asarray(pose_odom, dtype=float).reshape(3)
        t = float(t)
        if self._odom_last is None:
            self._odom_last, self._t_last = p.copy(), t
        self._odom_now, self._t_now = p, t
        self.manifold.record_odometry(t, p)
        d = between(self._odom_last, p)
        if (math.hypot(d[0], d[1]) >= self.cfg.step_distance or abs(d[2]) >= self.cfg.step_yaw
                or t - self._t_last >= self.cfg.step_time):
            self._propagate()
            self._free_space()
            if self.converged:  # tracking: the top mode at every block (before convergence: at contacts)
                self._update_modes()

    def add_contact(self, t: float, direction_body: np.ndarray) -> ContactOutcome | None:
        """A contact at stamp ``t`` (s) with unit force direction ``direction_body`` (2,) in ``base_link``.

        Returns:
            what the contact did, or None before the first odometry or for a zero direction.
        """
        f = np.asarray(direction_body, dtype=float)[:2]
        nf = float(np.hypot(f[0], f[1]))
        if self._odom_now is None or not np.isfinite(nf) or nf < 1e-9:
            return None
        f = f / nf
        t = float(t)
        self._propagate()
        self.contacts_total += 1
        cfg = self.cfg
        chi2_top = math.nan
        failed = False
        explained = math.nan
        if self.converged and self.modes:
            chi2_top = mode_chi2(self.esdf, cfg, self.modes[0], f)
            explained = self._explained_by_top(f)
            failed = explained < cfg.kidnap_mass
            self._recent.append((t, failed))
            self._recent = self._recent[-cfg.kidnap_window:]
        kidnap = self.converged and sum(fl for _, fl in self._recent) >= cfg.kidnap_failures
        reset = False
        chi2_best = math.nan
        if kidnap:
            self.kidnaps.append(t)
            first = next(i for i, (_, fl) in enumerate(self._recent) if fl)
            # the re-entered localization counts its contacts from the first unexplained one
            self._reset_contact_count = self.contacts_total - (len(self._recent) - first)
            anchor = next(tt for tt, fl in self._recent if fl)
            self._leave_convergence()
            self.manifold.set_anchor(anchor, start=False)
            self._reset(f)
            reset = True
        elif self.contacts_since_reset == 0:
            self._reset(f)
            reset = True
        elif failed:
            # tracking and the top mode does not explain it: an outlier or the first sign of a kidnap;
            # it does not move the cloud (a robust update would drag the tracked mode towards whatever
            # part of its tail touches a wall and hide the kidnap from the next contacts' test)
            chi2 = self.contact_chi2(self.xy, self.yaw, f)
            chi2_best = float(chi2.min())
            # the failed contact still weighs the hypothesis against "elsewhere" (it reports, not moves)
            lw = np.log(np.maximum(self.w, 1e-300)) + self._robust_loglik(chi2)
            log_lpf = float(np.logaddexp.reduce(lw))
            self._update_elsewhere(log_lpf)
            since = self._update_outside(t, f, log_lpf)
            if self.outside > cfg.elsewhere_reset:
                # and a robot anywhere on the map explains the contacts since ``since`` better than the
                # tracked particles: a kidnap, detected now rather than at the next failure
                kidnap = True
                self._declare_kidnap(t, since)
                self.manifold.set_anchor(since, start=False)
                self._reset(f)
                reset = True
        else:
            chi2_best, log_lpf, upd = self._contact_update(f, apply=False)
            self._update_elsewhere(log_lpf)
            since = self._update_outside(t, f, log_lpf)
            lost = max(self.elsewhere, self.outside)
            if self.converged and self.outside > cfg.elsewhere_reset:
                # tracking, and the contacts since ``since`` are better explained by a robot anywhere on
                # the map than by the tracked particles: a kidnap the 2-of-3 test has not seen (yet)
                kidnap = True
                self._declare_kidnap(t, since)
            if not self.converged and (chi2_best > cfg.gate or lost > cfg.elsewhere_reset):
                # the particles do not explain it (a kidnap, lost truth, or earlier contacts that misled
                # the filter): re-draw, anchored here (earlier contacts may belong to another place), or
                # at the start of the contacts the "outside" hypothesis explains better; a declared
                # kidnap re-draws fully, as the two other kidnap paths do (the tracked cloud is the
                # place just found wrong: a kept part would start again with a clean slate)
                share = 1.0 if (chi2_best > cfg.gate or kidnap) else lost
                anchor = since if (chi2_best <= cfg.gate and self.outside > self.elsewhere) else t
                self.manifold.set_anchor(anchor, start=False)
                self._reset(f, keep=None if share >= 1.0 else (upd, 1.0 - share))
                reset = True
            else:
                self._resample(*upd)
        if not reset and self._dual_state == 1:
            self._dual_state = 2  # this contact weighed the dual particles with the others
        was = self.converged
        self.manifold.record_contact(t, self._odom_now, f)
        self.contacts_since_reset += 1
        self._update_modes()
        if not self.converged and not reset and cfg.dual_fraction > 0.0:
            # after the modes and the convergence test of this contact: the dual particles are judged
            # by the next contact together with the others before they count
            self._inject_dual(f)
        if self.converged and not was:
            self.convergences.append((t, self.contacts_total - self._reset_contact_count))
        if self.converged and self.contacts_to_converge is None:
            self.contacts_to_converge = self.contacts_total
        if self.converged and self.converged_at is None:
            self.converged_at = t
        top = self.modes[0] if self.modes else None
        out = ContactOutcome(t=t, chi2_top=float(chi2_top), chi2_best=float(chi2_best), reset=reset, kidnap=kidnap, explained_top=explained,
                             top_pose=None if top is None else top.pose.copy(), top_probability=0.0 if top is None else top.probability,
                             top_sigma_xy=math.inf if top is None else top.sigma_xy,
                             top_sigma_yaw=math.inf if top is None else top.sigma_yaw, n_modes=len(self.modes),
                             converged=self.confident, outside=float(self.outside))
        self.outcomes.append(out)
        return out

    # --- outputs -----------------------------------------------------------------------------------
    def finish(self) -> None:
        """Propagate to the latest odometry and refresh the modes (call before reading them at the end)."""
        self._propagate()
        self._update_modes()

    @property
    def now(self) -> float:
        """Stamp (s) of the latest odometry message."""
        return float(self._t_now)

    @property
    def confident(self) -> bool:
        """Converged, the top mode's 1-sigma position semi-major axis within ``keep_sigma_xy``, and the
        latest contact not a failure of the kidnap test (a hypothesis that just failed its test is
        tracked, not asserted, until a contact passes it or the test fires), and the "outside"
        probability (its upper bound) at most ``1 - converge_probability``."""
        last_failed = bool(self._recent) and self._recent[-1][1]
        return bool(self.converged and self.modes and self.modes[0].sigma_xy <= self.cfg.keep_sigma_xy and not last_failed
                     and self.outside_upper <= 1.0 - self.cfg.converge_probability and not self.outside_unjudged)

    def top_pose(self) -> np.ndarray | None:
        """(3,) top mode's mean at the latest odometry (map), or None without modes."""
        if not self.modes:
            return None
        return self.modes[0].pose.copy()

    def particles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of positions (N, 2) m, headings (N,) rad and normalised weights (N,)."""
        return self.xy.copy(), self.yaw.copy(), self.w.copy()

    def summary(self) -> dict[str, Any]:
        """JSON-ready state: converged, converged_at_s, contacts_to_converge, kidnaps, resets, the elsewhere
        and outside probabilities (the latter's upper bound, and whether it is unjudged), modes (top 10)."""
        return {"converged": bool(self.converged), "converged_at_s": self.converged_at,
                "contacts_to_converge": self.contacts_to_converge, "contacts": self.contacts_total,
                "kidnaps": list(self.kidnaps), "resets": list(self.resets), "elsewhere": float(self.elsewhere),
                "outside": float(self.outside), "outside_upper": float(self.outside_upper),
                "outside_unjudged": bool(self.outside_unjudged),
                "modes": [m.as_dict() for m in self.modes[:10]]}

    # --- internals ---------------------------------------------------------------------------------
    def _free_cells(self) -> np.ndarray:
        free = self.esdf.values > 0.0
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            h, w = free.shape
            rr, cc = np.mgrid[0:h, 0:w]
            ctr = self.esdf.map.grid_to_world(np.stack([cc.ravel() + 0.5, rr.ravel() + 0.5], axis=-1)).reshape(h, w, 2)
            free &= (ctr[..., 0] >= x0) & (ctr[..., 0] <= x1) & (ctr[..., 1] >= y0) & (ctr[..., 1] <= y1)
        cells = np.argwhere(free)
        if cells.shape[0] == 0:
            where = "the start region " + str(list(self.region)) if self.region is not None else "the map"
            raise ConfigError(f"{self.esdf.map.source}: {where} has no free space for the robot radius {self.esdf.robot_radius} m")
        return cells

    def _uniform(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        cells = self._free_cells()
        pick = cells[self.rng.integers(0, cells.shape[0], n)]
        uv = np.stack([pick[:, 1] + self.rng.random(n), pick[:, 0] + self.rng.random(n)], axis=-1)
        xy = self.esdf.map.grid_to_world(uv)
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            xy = np.column_stack([np.clip(xy[:, 0], x0, x1), np.clip(xy[:, 1], y0, y1)])
        return xy, self.rng.uniform(-math.pi, math.pi, n)

    def _scales(self, n: int) -> np.ndarray:
        return self.rng.standard_normal((n, 3)) * self._scale_sigmas()

    def _scale_sigmas(self) -> np.ndarray:
        return np.array([self.cfg.xy_scale_sigma, self.cfg.yaw_scale_sigma, self.cfg.yaw_bias_sigma])

    def _propagate(self) -> None:
        if self._odom_last is None or self._odom_now is None:
            return
        d = between(self._odom_last, self._odom_now)
        dt = self._t_now - self._t_last
        self._odom_last, self._t_last = self._odom_now.copy(), self._t_now
        dist = float(math.hypot(d[0], d[1]))
        if dist == 0.0 and d[2] == 0.0 and dt <= 0.0:
            return
        n = self.xy.shape[0]
        ks = self.cfg.noise_scale
        sxy = ks * math.sqrt(float(self.cfg.noise.position_cov(dist, dt)[0, 0]))
        syaw = ks * math.sqrt(float(self.cfg.noise.yaw_var(dist, dt)))
        eyaw = syaw * self.rng.standard_normal(n) + d[2] * self.scale[:, 1] + max(dt, 0.0) * self.scale[:, 2]
        gx = d[0] * (1.0 + self.scale[:, 0])
        gy = d[1] * (1.0 + self.scale[:, 0])
        # between() gives the translation in the frame of the block's first pose: rotate by the
        # particle's heading there (half of the heading noise: it accrues along the block)
        mid = self.yaw + 0.5 * eyaw
        c, s = np.cos(mid), np.sin(mid)
        self.xy = self.xy + np.column_stack([c * gx - s * gy, s * gx + c * gy]) + sxy * self.rng.standard_normal((n, 2))
        self.yaw = wrap(self.yaw + d[2] + eyaw)

    def _free_space(self) -> None:
        dv = self.esdf.value(self.xy)
        inside = dv < 0.0
        if not np.any(inside):
            return
        lw = np.log(np.maximum(self.w, 1e-300)) - np.where(inside, 0.5 * dv * dv / self.cfg.sigma_free**2, 0.0)
        self._set_log_weights(lw)
        if effective_sample_size(self.w) < self.cfg.ess_fraction * self.w.size:
            # no roughening here: the odometry noise of the next block diversifies the copies, and
            # roughening at every wall-hugging block would add a random walk the robot does not have
            self._resample(self.w, self.xy, self.yaw, self.scale, rough=False)

    def _set_log_weights(self, lw: np.ndarray) -> None:
        lw = lw - lw.max()
        w = np.exp(lw)
        self.w = w / w.sum()

    def _resample(self, w: np.ndarray, xy: np.ndarray, yaw: np.ndarray, scale: np.ndarray, rough: bool = True) -> None:
        n = self.cfg.n_particles
        idx = systematic_resample(w, self.rng, n=n)
        k = 1.0 if rough else 0.0
        self.xy = xy[idx] + k * self.cfg.rough_xy * self.rng.standard_normal((n, 2))
        self.yaw = wrap(yaw[idx] + k * self.cfg.rough_yaw * self.rng.standard_normal(n))
        self.scale = scale[idx] + 0.05 * self._scale_sigmas() * self.rng.standard_normal((n, 3))
        self.w = np.full(n, 1.0 / n)

    def contact_chi2(self, xy: np.ndarray, yaw: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Contact chi-square (:func:`~graphbounce.globalloc.likelihood.contact_chi2`) of poses ``xy``
        (M, 2) m, ``yaw`` (M,) rad (map) for the body-frame force direction ``f`` (2,), with this
        filter's ``sigma_d`` and ``sigma_f``."""
        return contact_chi2(self.esdf, xy, yaw, f, self.cfg.sigma_d**2, self.cfg.sigma_f**2)

    def _explained_by_top(self, f: np.ndarray) -> float:
        """Share of the top mode's weight whose contact chi-square for ``f`` is within ``kidnap_gate``
        (the kidnap test's statistic: the mode's particles, not a Gaussian around its mean, so a wide
        or curved mode at a corner is judged by where its particles are)."""
        sel = self.mode_labels == 0
        if not np.any(sel):
            return 0.0
        ws = self.w[sel]
        chi2 = self.contact_chi2(self.xy[sel], self.yaw[sel], f)
        tot = float(ws.sum())
        return float(ws[chi2 <= self.cfg.kidnap_gate].sum() / tot) if tot > 0.0 else 0.0

    def _robust_loglik(self, chi2: np.ndarray) -> np.ndarray:
        return robust_loglik(chi2, self.cfg.outlier_probability, self.cfg.gate)

    def _contact_update(self, f: np.ndarray, apply: bool = True) -> tuple[float, float, tuple]:
        """Kernel-split the particles, weight them by the robust contact likelihood of ``f``; returns
        (best chi2, log of the particles' mean contact likelihood, the weighted set) and resamples
        the set into the particles when ``apply``."""
        cfg = self.cfg
        k = cfg.children
        n = self.xy.shape[0]
        xy = np.repeat(self.xy, k, axis=0)
        yaw = np.repeat(self.yaw, k)
        w = np.repeat(self.w, k)
        sc = np.repeat(self.scale, k, axis=0)
        if k > 1:
            xy = xy + cfg.rough_xy * self.rng.standard_normal((n * k, 2))
            yaw = wrap(yaw + cfg.rough_yaw * self.rng.standard_normal(n * k))
        chi2 = self.contact_chi2(xy, yaw, f)
        best = float(chi2.min())
        lw = np.log(np.maximum(w / k, 1e-300)) + self._robust_loglik(chi2)
        mx = float(lw.max())
        ww = np.exp(lw - mx)
        log_lpf = mx + math.log(float(ww.sum()))  # log of the weighted mean contact likelihood
        upd = (ww / ww.sum(), xy, yaw, sc)
        if apply:
            self._resample(*upd)
        return best, log_lpf, upd

    def _update_elsewhere(self, log_lpf: float) -> None:
        """Bayes update of the "elsewhere" mass for one contact: its hazard-grown prior, the contact's
        log likelihood under the particles ``log_lpf`` (their weighted mean) against that of a pose
        uniform over the free space."""
        prior = self.elsewhere + self.cfg.elsewhere_hazard * (1.0 - self.elsewhere)
        if prior <= 0.0:
            self.elsewhere = 0.0
            return
        if self._else_lik is None:
            self._else_lik = uniform_pose_loglik(self.esdf, self.cfg)
        a = math.log(prior) + self._else_lik
        b = math.log(max(1.0 - prior, 1e-300)) + log_lpf
        self.elsewhere = float(math.exp(a - np.logaddexp(a, b)))

    def _update_outside(self, t: float, f: np.ndarray, log_lpf: float) -> float:
        """The "outside" probability after the contact ``f`` at ``t`` (s) whose log predictive
        likelihood under the particles is ``log_lpf``: a change-point posterior over the last
        ``outside_history`` contacts since the reset, each the possible first contact after the truth
        left the set (prior ``elsewhere_hazard`` each), with the contacts from there on explained by
        a robot anywhere on the map (:meth:`ContactManifold.window_logliks`) against the particles'
        product of predictive likelihoods. Unlike the elsewhere mass (a fresh uniform pose at every
        contact), this "outside" robot keeps moving with the odometry, so a wrong place that
        explains contact after contact competes with an equally persistent alternative. Returns
        the stamp of the most likely change point (``t`` when disabled)."""
        cfg = self.cfg
        self._lpf.append((t, float(log_lpf)))
        k = cfg.outside_history
        if k < 1 or cfg.elsewhere_hazard <= 0.0:
            self.outside = 0.0
            return t
        self._lpf = self._lpf[-k:]
        starts = [tt for tt, _ in self._lpf]
        m = max(int(cfg.outside_candidates * cfg.n_particles), 1)
        prev = np.array([self._log_m_prev.get(s, 0.0) if s < t else 0.0 for s in starts])
        lp = np.array([v for _, v in self._lpf])
        top = max(int(cfg.outside_max_candidates * cfg.n_particles), m)
        open_ = 1.0 - cfg.converge_probability
        wm = None
        while True:
            wm = self.manifold.window_logliks(f, m, self._rng_outside, self._odom_now, self._t_now, starts, log_prev=prev, more=wm)
            self.outside, j = change_point_outside(wm.log_m, lp, cfg.elsewhere_hazard)
            hi = change_point_outside(wm.log_upper, lp, cfg.elsewhere_hazard)[0]
            # judged: even a truth the draws missed could not lift it past the confidence bound (or
            # the estimate itself is past it); else more draws, up to the budget
            judged = hi <= open_ or self.outside > open_
            if judged or wm.draws + m > top:
                break
        self._log_m_prev = dict(zip(starts, wm.log_m.tolist()))
        self.outside_ess = float(wm.ess.min())
        self.outside_upper = float(max(hi, self.outside))
        # the log of a high-variance mean is biased low, and a truth no draw reached is missing from it:
        # unjudged, the filter neither converges nor reports itself confident
        self.outside_unjudged = not judged
        return starts[j]

    def _reset(self, f: np.ndarray, keep: tuple[tuple, float] | None = None) -> None:
        """Draw the particles from the contact manifold of the current contact (see the module
        docstring); with ``keep = (weighted set, share)`` that share of the particles is resampled
        from the weighted set instead (the mixture of the manifold and the updated particles)."""
        cfg = self.cfg
        n = cfg.n_particles
        m = cfg.reset_candidates * n
        xy, yaw, lw = self.manifold.draw(f, m, self.rng, self._odom_now, self._t_now)
        lw -= lw.max()
        w = np.exp(lw)
        self.converged = False
        self._recent = []
        self.contacts_since_reset = 0
        self.resets.append(self._t_now)
        self.elsewhere = 0.0
        self.outside = 0.0
        self._lpf = []
        self._log_m_prev = {}
        self.outside_ess = math.inf
        self.outside_upper = 0.0
        self.outside_unjudged = False
        self._dual_state = 0
        self._resample(w / w.sum(), xy, yaw, self._scales(m))
        if keep is not None:
            (kw, kxy, kyaw, ksc), share = keep
            k = int(round(share * n))
            if k > 0:
                idx = systematic_resample(kw, self.rng, n=k)
                slot = self.rng.choice(n, size=k, replace=False)
                self.xy[slot] = kxy[idx] + cfg.rough_xy * self.rng.standard_normal((k, 2))
                self.yaw[slot] = wrap(kyaw[idx] + cfg.rough_yaw * self.rng.standard_normal(k))
                self.scale[slot] = ksc[idx]
                self.contacts_since_reset = 0

    def _inject_dual(self, f: np.ndarray) -> None:
        """Replace ``dual_fraction`` of the (equally weighted, just resampled) particles by a fresh
        draw from the contact manifold weighted by the last ``dual_history`` contacts since the anchor
        (all of them with 0) and the odometry since the first of them, carrying
        ``dual_weight`` of the probability: the mixture of the two posterior estimates keeps a mode
        the filter lost (particle depletion) in the set without diluting the modes it holds."""
        cfg = self.cfg
        n = cfg.n_particles
        k = int(round(cfg.dual_fraction * n))
        if k < 1:
            return
        m = max(cfg.reset_candidates // 2, 1) * n
        hist = self.manifold.hist
        since = hist[-cfg.dual_history][0] if cfg.dual_history > 0 and len(hist) >= cfg.dual_history else None
        xy, yaw, lw = self.manifold.draw(f, m, self.rng, self._odom_now, self._t_now, since)
        if not np.all(np.isfinite(lw)) and not np.any(np.isfinite(lw)):
            return
        lw -= lw.max()
        w = np.exp(lw)
        idx = systematic_resample(w / w.sum(), self.rng, n=k)
        slot = self.rng.choice(n, size=k, replace=False)
        self.xy[slot] = xy[idx] + cfg.rough_xy * self.rng.standard_normal((k, 2))
        self.yaw[slot] = wrap(yaw[idx] + cfg.rough_yaw * self.rng.standard_normal(k))
        self.scale[slot] = self._scales(k)
        # the draw carries ``dual_weight`` of the probability, whatever its particle count: it is a
        # wider posterior (backward tests widened by the traced odometry's uncertainty), so equal
        # weights would hand it a quarter of the mass at every contact and cap the top mode
        share = min(cfg.dual_weight, k / n)
        self.w = np.full(n, (1.0 - share) / (n - k))
        self.w[slot] = share / k
        self._dual_state = max(self._dual_state, 1)

    def _declare_kidnap(self, t: float, since: float) -> None:
        """A kidnap detected at ``t`` (s) by the "outside" probability, the robot moved before the
        contact at ``since`` (s): the re-entered localization counts its contacts from there."""
        self.kidnaps.append(t)
        self._reset_contact_count = self.contacts_total - sum(1 for tt, _ in self._lpf if tt >= since - 1e-9)
        self._leave_convergence()

    def _leave_convergence(self) -> None:
        self.converged = False
        self._recent = []

    def _unjudged(self) -> float:
        """The share of the probability a set not yet weighed against a dual draw leaves open: after
        a reset (the particles one contact's manifold, thinned by the odometry since; on a large map a
        truth the draw missed is not among them) until a contact has judged the first dual draw, the
        dual draw's ``dual_weight`` (0 without dual draws, or before the first contact)."""
        if self.cfg.dual_fraction <= 0.0 or not self.resets or self._dual_state == 2:
            return 0.0
        return self.cfg.dual_weight

    def _update_modes(self) -> None:
        cfg = self.cfg
        self.modes, self.mode_labels = cluster_modes(self.xy, self.yaw, self.w, cfg.mode_cell_xy, cfg.mode_cell_yaw)
        # the outside probability at its upper bound: what the particles hold is at least the rest
        lost = max(self.elsewhere, self.outside_upper, self._unjudged())
        if lost > 0.0:  # the particles hold 1 - lost of the probability
            self.modes = [replace(m, probability=m.probability * (1.0 - lost)) for m in self.modes]
        if not self.modes:
            self.converged = False
            return
        top = self.modes[0]
        if self.converged:
            # latched: tracking continues until the kidnap test fires or the ambiguity comes back
            # among the particles (their own share, before the elsewhere scaling)
            self.converged = top.probability >= cfg.keep_probability * (1.0 - lost)
            return
        ok = (top.probability >= cfg.converge_probability and top.sigma_xy <= cfg.converge_sigma_xy and top.sigma_yaw <= cfg.converge_sigma_yaw
              and not self.outside_unjudged)
        if ok:
            self._recent = []
        self.converged = bool(ok)
