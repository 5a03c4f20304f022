"""Contact-manifold draws of the global-localization filter, weighted by the odometry's past.

The uniform prior pushed through the odometry is still uniform over the free space, so the
posterior after a contact can be drawn directly: positions from the band ``|ESDF| <= 3 sigma_d``
around the inflated obstacles, headings from the measured force direction and the normal there.
Each candidate is importance-weighted by

* the exact contact likelihood over its heading proposal;
* the backward free-space test: the odometry path since the anchor (the start, or the contact a
  reset was anchored at), traced back from the candidate, must lie in free space (and, when the
  anchor is the start and a start region is given, start inside it);
* the backward contact test: each earlier contact since the anchor, at the pose the traced
  odometry gives, robust;

both tests widened by the traced odometry's uncertainty (white noise, the heading noise's lateral
effect, the translation-scale and heading-rate-bias spreads). :class:`ContactManifold` keeps the
odometry path (thinned to >= 5 cm / 0.1 rad) and the contacts since the anchor for these tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between
from graphbounce.errors import ConfigError
from graphbounce.globalloc.config import GlobalConfig
from graphbounce.globalloc.likelihood import contact_chi2, robust_loglik, wrap


@dataclass(frozen=True)
class WindowMarginals:
    """Importance-sampled marginal likelihoods of the "outside" windows (:meth:`ContactManifold.window_logliks`).

    Attributes:
        log_m: (K,) log marginal likelihood per window (the estimate).
        log_upper: (K,) its upper bound: the sampled part times ``1 + 2 / sqrt(ess)`` (two standard
            errors of an importance-sampling mean), plus the most a region no draw reached can hold:
            with none of ``draws`` draws in it its proposal mass is below ``3 / draws`` (95 %), and no
            draw's importance weight exceeds the window's largest backward-test value ``w_max``
            (:meth:`ContactManifold.history_logmax`; the current contact's factor is <= 1, the
            heading proposal being 1.5x wider than its likelihood, the free-space test <= 1), so it
            adds at most ``(3 / draws) w_max exp(c)`` with ``c`` the proposal constant. A truth the
            draws missed hides in the gap between the two.
        ess: (K,) the effective sample size of each window's weights, ``(sum w)^2 / sum w^2``.
        draws: draws pooled.
        lse, lse2: (K,) log sum of the weights and of their squares (to pool more draws).
    """

    log_m: np.ndarray
    log_upper: np.ndarray
    ess: np.ndarray
    draws: int
    lse: np.ndarray
    lse2: np.ndarray

    @staticmethod
    def from_sums(lse: np.ndarray, lse2: np.ndarray, draws: int, log_c: float, cfg: GlobalConfig,
                  log_prev: np.ndarray | None, log_wmax: np.ndarray) -> WindowMarginals:
        """From the pooled weight sums ``lse``, ``lse2`` (K,) of ``draws`` draws, the proposal constant
        ``log_c``, the windows' marginals without the current contact ``log_prev`` (see
        :meth:`ContactManifold.window_logliks`) and the largest log importance weight of each window
        ``log_wmax`` (K,)."""
        with np.errstate(invalid="ignore"):
            ess = np.where(np.isfinite(lse), np.exp(2.0 * lse - lse2), 0.0)
        gauss = lse + log_c - math.log(draws)
        gauss_hi = np.logaddexp(gauss + np.log1p(2.0 / np.sqrt(np.maximum(ess, 1.0))), math.log(3.0 / draws) + log_c + np.asarray(log_wmax, dtype=float))
        if log_prev is None:
            return WindowMarginals(gauss, gauss_hi, ess, draws, lse, lse2)
        eps = cfg.outlier_probability
        out = math.log(eps) - 0.5 * cfg.gate + np.asarray(log_prev, dtype=float)
        return WindowMarginals(np.logaddexp(math.log1p(-eps) + gauss, out), np.logaddexp(math.log1p(-eps) + gauss_hi, out),
                               ess, draws, lse, lse2)


class ContactManifold:
    """Draws on the contact manifold and their backward tests (see the module docstring).

    Args:
        esdf: the map's ESDF (inflated by the robot radius).
        cfg: filter options.
        region: start region ``(x0, y0, x1, y1)`` in ``map`` (m, ordered), or None.
    """

    def __init__(self, esdf: ESDF, cfg: GlobalConfig, region: tuple[float, float, float, float] | None) -> None:
        self.esdf = esdf
        self.cfg = cfg
        self.region = region
        self.path_t: list[float] = []  # odometry path since the anchor: stamps (s) ...
        self.path: list[np.ndarray] = []  # ... and odometry poses, >= 5 cm / 0.1 rad apart
        self.anchor_is_start = True
        # contacts since the anchor: (stamp s, odometry pose at the contact, body-frame direction)
        self.hist: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._band: np.ndarray | None = None
        self._log_q: float | None = None  # log_proposal_constant, once

    # --- what the backward tests remember ----------------------------------------------------------
    def record_odometry(self, t: float, p: np.ndarray) -> None:
        """One odometry pose ``p`` (odom) at stamp ``t`` (s): kept when >= 5 cm or 0.1 rad from the last kept."""
        if not self.path or math.hypot(*(p[:2] - self.path[-1][:2])) >= 0.05 or abs(wrap(np.array(p[2] - self.path[-1][2]))) > 0.1:
            self.path_t.append(t)
            self.path.append(p.copy())

    def record_contact(self, t: float, odom: np.ndarray, f: np.ndarray) -> None:
        """A contact at stamp ``t`` (s), odometry pose ``odom``, body-frame direction ``f`` (the last
        ``history_contacts`` are kept)."""
        self.hist.append((t, odom.copy(), f.copy()))
        self.hist = self.hist[-self.cfg.history_contacts:]

    def set_anchor(self, t: float, start: bool) -> None:
        """Keep the odometry path and the contacts from stamp ``t`` (s) on; ``start``: the anchor is the start."""
        keep = [i for i, tt in enumerate(self.path_t) if tt >= t - 1e-9]
        if not keep:
            keep = [len(self.path_t) - 1]
        i0 = keep[0]
        self.path_t = self.path_t[i0:]
        self.path = self.path[i0:]
        self.hist = [h for h in self.hist if h[0] >= t - 1e-9]
        self.anchor_is_start = start

    # --- draws ---------------------------------------------------------------------------------------
    def band_cells(self) -> np.ndarray:
        """(K, 2) grid (row, col) of the cells with ``|ESDF| <= 3 sigma_d + resolution``."""
        if self._band is None:
            lim = 3.0 * self.cfg.sigma_d + self.esdf.map.resolution
            self._band = np.argwhere(np.abs(self.esdf.values) <= lim)
            if self._band.shape[0] == 0:
                raise ConfigError(f"{self.esdf.map.source}: the ESDF has no cell near an obstacle boundary")
        return self._band

    def draw(self, f: np.ndarray, m: int, rng: np.random.Generator, odom_now: np.ndarray | None,
             t_now: float, since: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``m`` poses on the contact manifold of the contact ``f`` (body frame) at odometry pose
        ``odom_now`` and stamp ``t_now``: positions (m, 2) m, headings (m,) rad and log importance
        weights; with ``since`` (s) the backward tests use only the odometry and contacts from then on
        (a draw that forgets what came before: a teleport there cannot veto it)."""
        xy, yaw, lw = self._propose(f, m, rng)
        lw += self.path_loglik(xy, yaw, odom_now, t_now, since)
        lw += self.history_loglik(xy, yaw, odom_now, t_now, since)
        return xy, yaw, lw

    def _propose(self, f: np.ndarray, m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``m`` proposals on the band (uniform over its cells, heading Gaussian about the one the
        normal gives) with log weights ``-chi2 / 2 - log q`` of the contact ``f`` (q's constants left out:
        :meth:`log_proposal_constant`)."""
        cfg = self.cfg
        band = self.band_cells()
        pick = band[rng.integers(0, band.shape[0], m)]
        uv = np.stack([pick[:, 1] + rng.random(m), pick[:, 0] + rng.random(m)], axis=-1)
        xy = self.esdf.map.grid_to_world(uv)
        nvec = self.esdf.normal(xy)[0]
        yaw_star = np.arctan2(nvec[:, 1], nvec[:, 0]) - math.atan2(f[1], f[0])
        sq = 1.5 * cfg.sigma_f
        e = sq * rng.standard_normal(m)
        yaw = wrap(yaw_star + e)
        lq = -0.5 * (e / sq) ** 2  # heading proposal (constants: log_proposal_constant)
        lw = -0.5 * contact_chi2(self.esdf, xy, yaw, f, cfg.sigma_d**2, cfg.sigma_f**2) - lq
        return xy, yaw, lw

    def log_proposal_constant(self) -> float:
        """log of (uniform pose density over the free space and heading) / (the proposal's density
        without the constants :meth:`_propose` leaves out): added to a mean importance weight it
        gives a marginal likelihood under a pose uniform over the map's free space (computed once:
        the free cells and the band are the map's)."""
        if self._log_q is None:
            sq = 1.5 * self.cfg.sigma_f
            res2 = self.esdf.map.resolution ** 2
            n_free = max(int(np.count_nonzero(self.esdf.values > 0.0)), 1)
            a_band = self.band_cells().shape[0] * res2
            self._log_q = math.log(a_band * sq * math.sqrt(2.0 * math.pi)) - math.log(2.0 * math.pi * n_free * res2)
        return self._log_q

    def window_logliks(self, f: np.ndarray, m: int, rng: np.random.Generator, odom_now: np.ndarray | None, t_now: float,
                       starts: list[float], log_prev: np.ndarray | None = None,
                       more: WindowMarginals | None = None) -> WindowMarginals:
        """Log marginal likelihood of the contacts from each stamp in ``starts`` (s, ascending) to the
        current one ``f`` (body frame, at ``odom_now``, ``t_now``) under a robot anywhere on the map
        (uniform over the free space and heading at the window's start, moved by the odometry since),
        with the current contact's robust likelihood ``(1 - eps) exp(-chi2 / 2) + eps exp(-gate / 2)``
        (the particles' predictive likelihood uses the same).

        The Gaussian part is importance-sampled with ``m`` draws on the contact manifold shared by the
        windows, each with the backward tests of its own contacts and odometry (the same tests as
        :meth:`draw` with ``since`` = the window's start, the contact tests normalised); ``more``: a
        previous call's result for the same contact and windows, whose draws are pooled with these. The
        outlier part needs no draw: ``eps exp(-gate / 2)`` times the window's marginal without the
        current contact, ``log_prev`` (one per window, 0 for a window that starts at the current
        contact; it leaves out the free-space test of the odometry since the last contact, a factor
        <= 1, so this part is bounded from above). Without ``log_prev`` the likelihood is the Gaussian
        alone. See :class:`WindowMarginals` for the upper bound.
        """
        cfg = self.cfg
        k = len(starts)
        lse = np.full(k, -np.inf) if more is None else more.lse.copy()
        lse2 = np.full(k, -np.inf) if more is None else more.lse2.copy()
        xy, yaw, lw0 = self._propose(f, m, rng)
        for i, s in enumerate(starts):
            lw = lw0 + self.path_loglik(xy, yaw, odom_now, t_now, s) + self.history_loglik(xy, yaw, odom_now, t_now, s, normalized=True)
            lse[i] = np.logaddexp(lse[i], np.logaddexp.reduce(lw))
            lse2[i] = np.logaddexp(lse2[i], np.logaddexp.reduce(2.0 * lw))
        draws = m + (0 if more is None else more.draws)
        log_wmax = np.array([self.history_logmax(odom_now, t_now, s) for s in starts])
        return WindowMarginals.from_sums(lse, lse2, draws, self.log_proposal_constant(), cfg, log_prev, log_wmax)

    # --- backward tests ------------------------------------------------------------------------------
    def back_var(self, back: float, dt_back: float) -> tuple[float, float]:
        """Position and heading variance (m^2, rad^2) of the odometry traced back over ``back`` m and
        ``dt_back`` s: white noise, the heading noise's lateral effect and the scale errors."""
        cfg = self.cfg
        ks2 = cfg.noise_scale**2
        var_yaw = ks2 * float(cfg.noise.yaw_var(back, dt_back)) + (cfg.yaw_bias_sigma * dt_back) ** 2
        var_xy = (cfg.sigma_free**2 + ks2 * float(cfg.noise.position_cov(back, dt_back)[0, 0])
                  + var_yaw * back**2 / 3.0 + (cfg.xy_scale_sigma * back) ** 2)
        return var_xy, var_yaw

    def _history_vars(self, odom_now: np.ndarray, t_now: float,
                      since: float | None) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
        """Per earlier contact since the anchor (and since ``since``, s): its odometry pose, its
        direction, and the position and heading variance of the odometry traced back to it from
        ``odom_now``, ``t_now`` (:meth:`back_var`)."""
        hist = self.hist if since is None else [h for h in self.hist if h[0] >= since - 1e-9]
        if not hist:
            return []
        path = np.asarray(self.path) if self.path else odom_now[None]
        seg = np.hypot(*np.diff(path[:, :2], axis=0).T) if len(path) > 1 else np.zeros(0)
        cum = np.concatenate([[0.0], np.cumsum(seg)])  # path length from the anchor (m)
        ptt = np.asarray(self.path_t) if self.path_t else np.array([t_now])
        out = []
        for tk, ok, fk in hist:
            i = int(np.clip(np.searchsorted(ptt, tk), 0, len(cum) - 1))
            var_xy, var_yaw = self.back_var(float(cum[-1] - cum[i]), max(t_now - tk, 0.0))
            out.append((ok, fk, var_xy, var_yaw))
        return out

    def _peak_chi2(self, var_xy: float, var_yaw: float) -> float:
        """The normalisation of a contact test widened by ``var_xy``, ``var_yaw`` as a chi2 offset (>= 0)."""
        cfg = self.cfg
        return -math.log(cfg.sigma_d**2 / (cfg.sigma_d**2 + var_xy)) - math.log(cfg.sigma_f**2 / (cfg.sigma_f**2 + var_yaw))

    def history_loglik(self, xy: np.ndarray, yaw: np.ndarray, odom_now: np.ndarray | None, t_now: float,
                       since: float | None = None, normalized: bool = False) -> np.ndarray:
        """Backward contact test of poses ``xy`` (M, 2), ``yaw`` (M,) at ``odom_now``: each earlier
        contact since the anchor (and since ``since``, s) at the pose the traced odometry gives, its
        residuals widened by the traced odometry's uncertainty (robust likelihood, summed logs).
        ``normalized``: the widened Gaussian keeps the normalisation of a density convolved with the
        odometry's uncertainty (its peak lowered by ``sigma / sqrt(sigma^2 + var)`` per residual, in
        the units of the unwidened likelihood): comparable with a likelihood evaluated unwidened."""
        out = np.zeros(xy.shape[0])
        if odom_now is None:
            return out
        cfg = self.cfg
        c, s = np.cos(yaw), np.sin(yaw)
        for ok, fk, var_xy, var_yaw in self._history_vars(odom_now, t_now, since):
            r = between(odom_now, ok)
            px = xy[:, 0] + c * r[0] - s * r[1]
            py = xy[:, 1] + s * r[0] + c * r[1]
            chi2 = contact_chi2(self.esdf, np.column_stack([px, py]), yaw + r[2], fk, cfg.sigma_d**2 + var_xy, cfg.sigma_f**2 + var_yaw)
            if normalized:
                chi2 = chi2 + self._peak_chi2(var_xy, var_yaw)
            out += robust_loglik(chi2, cfg.outlier_probability, cfg.gate)
        return out

    def history_logmax(self, odom_now: np.ndarray | None, t_now: float, since: float | None = None) -> float:
        """The largest value :meth:`history_loglik` with ``normalized`` can take at ``odom_now``, ``t_now``
        (every earlier contact since ``since`` explained exactly, chi2 0 before the normalisation): the
        widened Gaussians' lowered peaks, which depend on the traced odometry only."""
        if odom_now is None:
            return 0.0
        cfg = self.cfg
        return float(sum(float(robust_loglik(np.array(self._peak_chi2(vx, vy)), cfg.outlier_probability, cfg.gate))
                         for _, _, vx, vy in self._history_vars(odom_now, t_now, since)))

    def path_loglik(self, xy: np.ndarray, yaw: np.ndarray, odom_now: np.ndarray | None, t_now: float,
                    since: float | None = None) -> np.ndarray:
        """Backward free-space test of poses ``xy`` (M, 2), ``yaw`` (M,) at ``odom_now``: the odometry
        path since the anchor (and since ``since``, s), traced back from each pose, must lie in free
        space (and start inside the start region when the anchor is the start and ``since`` is None)."""
        cfg = self.cfg
        i0 = 0 if since is None else int(np.searchsorted(np.asarray(self.path_t), since - 1e-9))
        if len(self.path) - i0 < 1 or odom_now is None:
            return np.zeros(xy.shape[0])
        from_start = self.anchor_is_start and since is None
        path = np.asarray(self.path[i0:])
        rel = between(np.broadcast_to(odom_now, path.shape), path)  # poses of the path in the current body frame
        seg = np.hypot(*np.diff(path[:, :2], axis=0).T) if len(path) > 1 else np.zeros(0)
        back = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]]) if seg.size else np.zeros(1)  # distance to now (m)
        dt_back = t_now - np.asarray(self.path_t[i0:])
        idx = np.unique(np.linspace(0, len(path) - 1, min(cfg.path_points, len(path))).round().astype(int))
        if not from_start or self.region is None:
            idx = idx[back[idx] > 0.05] if back[0] > 0.05 else idx[:0]
        out = np.zeros(xy.shape[0])
        c, s = np.cos(yaw), np.sin(yaw)
        for i in idx.tolist():
            r = rel[i]
            px = xy[:, 0] + c * r[0] - s * r[1]
            py = xy[:, 1] + s * r[0] + c * r[1]
            var = self.back_var(float(back[i]), float(dt_back[i]))[0]
            dv = self.esdf.value(np.column_stack([px, py]))
            out -= np.where(dv < 0.0, 0.5 * dv * dv / var, 0.0)
            if i == 0 and from_start and self.region is not None:
                x0, y0, x1, y1 = self.region
                ox = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
                oy = np.maximum(np.maximum(y0 - py, py - y1), 0.0)
                out -= 0.5 * (ox * ox + oy * oy) / var
        return out
