"""Collision and contact checks of roadmap edges on the ESDF's bilinear field (mixed into :class:`planner.roadmap.Roadmap`).

An edge ``a -> b`` is valid when

* the segment is collision-free: at fine samples spaced less than ``check_step_cells`` (< 0.5)
  cells, ``ESDF > thr(s)``, where ``thr = edge_clearance`` except in a cone near an endpoint that
  is at contact (a bounce sample, or a start at contact), where ``thr = slope * s - tol`` (the
  robot leaves or reaches the surface, never penetrates). The check is exact with respect to that
  dense sampling but skips fine samples certified free by the field's Lipschitz bound from a
  coarse pass (see :meth:`EdgeChecks.segments_free`);
* into a bounce sample ``b``: the approach direction is within ``approach_angle_deg`` of the
  inward normal, and every point from 1 to ``hit_depth_cells`` cells beyond ``b`` along the edge
  (every half cell) is inside the inflated obstacle, so driving along the edge really ends in that
  contact at that sample;
* out of a bounce sample ``a``: the departure direction has a component of at least
  ``depart_min_cos`` along its outward normal.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.types import FloatArray

FREE = 0
BOUNCE = 1
_PROBE = 4  # coarse samples per probe sample (first, cheapest rejection pass)


class EdgeChecks:
    """Edge checks on ``self.esdf`` with ``self.config`` (a :class:`planner.roadmap.RoadmapConfig`) and ``self.kinds``;
    :meth:`init_checks` derives the field's arrays and bounds once."""

    esdf: ESDF
    kinds: np.ndarray

    def init_checks(self) -> None:
        """The flattened field, its Lipschitz bound and the contact cone's slope and tolerance."""
        v = self.esdf.values
        res = self.esdf.map.resolution
        gx = np.abs(np.diff(v, axis=1)).max(initial=0.0) / res
        gy = np.abs(np.diff(v, axis=0)).max(initial=0.0) / res
        # |grad| of the bilinear interpolant is bounded by the largest cell-to-cell slopes
        self.lipschitz = float(max(math.hypot(gx, gy), 1.0)) * 1.001
        cfg = self.config
        self.slope = 0.5 * min(math.cos(math.radians(cfg.approach_angle_deg)), cfg.depart_min_cos)
        self.tol = 0.25 * res
        self._vals = np.ascontiguousarray(v).ravel()
        self._h, self._w = v.shape

    def values_at(self, pts: FloatArray) -> FloatArray:
        """ESDF (m) at (M, 2) map-frame points: the bilinear interpolant of ``esdf.values``.

        Identical to ``esdf.value`` inside the grid of cell centres; -inf outside it (off the map
        counts as obstacle).
        """
        m = self.esdf.map
        uv = m.world_to_grid(pts)
        fu = uv[..., 0] - 0.5
        fv = uv[..., 1] - 0.5
        h, w = self._h, self._w
        inside = (fu >= 0.0) & (fu <= w - 1.0) & (fv >= 0.0) & (fv <= h - 1.0)
        cu = np.clip(fu, 0.0, w - 1.0)
        cv = np.clip(fv, 0.0, h - 1.0)
        j0 = np.minimum(cu.astype(np.int64), w - 2)
        i0 = np.minimum(cv.astype(np.int64), h - 2)
        tx = cu - j0
        ty = cv - i0
        k = i0 * w + j0
        vals = self._vals
        v00 = vals[k]
        v01 = vals[k + 1]
        v10 = vals[k + w]
        v11 = vals[k + w + 1]
        a = v00 + (v01 - v00) * tx
        b = v10 + (v11 - v10) * tx
        d = a + (b - a) * ty
        return np.where(inside, d, -np.inf)

    # --- edge checks ---------------------------------------------------------------------------
    def segments_free(self, a: FloatArray, b: FloatArray, base_a: float | FloatArray, base_b: FloatArray) -> np.ndarray:
        """Collision check of segments from ``a`` (one point, or one per segment) to many points ``b``.

        The requirement at arc length ``s`` from ``a`` (segment length ``L``) is
        ``ESDF > thr(s) = min(clearance, base_a - tol + slope * s, base_b - tol + slope * (L - s))``
        at every fine sample (step < ``check_step_cells`` cells). ``base`` is ``edge_clearance``
        for an endpoint in free space and the endpoint's own ESDF (0 for bounce samples) for one
        at contact. Coarse samples (every ``coarse_factor`` fine steps) are evaluated first; a fine
        interval between two coarse samples with values ``d0``, ``d1`` is certified free when
        ``(d0 + d1 - Lip * step) / 2 > max thr`` over the interval (``Lip`` bounds the gradient
        of the bilinear field), otherwise its fine samples are evaluated. The result equals that of
        evaluating every fine sample.

        Args:
            a: (2,) start point, or (M, 2) start points (m).
            b: (M, 2) end points (m).
            base_a: start endpoint base(s) (m), scalar or (M,).
            base_b: (M,) end endpoint bases (m).

        Returns:
            (M,) bool, True where the segment is free.
        """
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        M = len(b)
        if M == 0:
            return np.zeros(0, dtype=bool)
        cfg = self.config
        res = self.esdf.map.resolution
        clear = cfg.edge_clearance
        slope = self.slope
        tol = self.tol
        base_b = np.broadcast_to(np.asarray(base_b, dtype=float), (M,))
        a = np.broadcast_to(np.asarray(a, dtype=float).reshape(-1, 2), (M, 2))
        base_a = np.broadcast_to(np.asarray(base_a, dtype=float), (M,))
        ba = base_a - tol
        bb = base_b - tol
        delta = b - a
        L = np.hypot(delta[:, 0], delta[:, 1])
        m = int(cfg.coarse_factor)
        coarse_step = cfg.check_step_cells * res * m
        P = _PROBE
        nc = P * np.maximum(np.ceil(L / (P * coarse_step)).astype(np.int64), 1)  # coarse intervals, multiple of P
        # probe pass: every P-th coarse sample (a subset of the fine samples, so rejecting on it is exact)
        cntp = nc // P + 1
        segp = np.repeat(np.arange(M), cntp)
        offp = np.concatenate([[0], np.cumsum(cntp)[:-1]])
        tp = (np.arange(segp.size) - offp[segp]) / (nc // P)[segp]
        dp = self.values_at(a[segp] + tp[:, None] * delta[segp])
        sp = tp * L[segp]
        thrp = np.minimum(np.minimum(clear, ba[segp] + slope * sp), bb[segp] + slope * (L[segp] - sp))
        okp = np.bincount(segp[dp <= thrp], minlength=M) == 0
        if not okp.any():
            return okp
        if not okp.all():
            out = np.zeros(M, dtype=bool)
            idx = np.nonzero(okp)[0]
            out[idx] = self.segments_free(a[idx], b[idx], base_a[idx], base_b[idx])
            return out
        # coarse samples: t = k / nc, k = 0..nc
        cnt = nc + 1
        seg = np.repeat(np.arange(M), cnt)
        off = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        k = np.arange(seg.size) - off[seg]
        t = k / nc[seg]
        pts = a[seg] + t[:, None] * delta[seg]
        d = self.values_at(pts)
        s = t * L[seg]
        thr = np.minimum(np.minimum(clear, ba[seg] + slope * s), bb[seg] + slope * (L[seg] - s))
        bad = d <= thr
        ok = np.bincount(seg[bad], minlength=M) == 0
        if not ok.any():
            return ok
        # intervals of surviving segments
        last = off + nc  # index of the final coarse sample per segment
        is_start = np.ones(seg.size, dtype=bool)
        is_start[last] = False  # interval starts: every coarse sample except the last
        iv = np.nonzero(is_start & ok[seg])[0]
        if iv.size == 0:
            return ok
        sv = seg[iv]
        step = L[sv] / nc[sv]
        d0 = d[iv]
        d1 = d[iv + 1]
        s0 = s[iv]
        s1 = s[iv + 1]
        thr_max = np.minimum(np.minimum(clear, ba[sv] + slope * s1), bb[sv] + slope * (L[sv] - s0))
        lower = 0.5 * (d0 + d1 - self.lipschitz * step)
        need = lower <= thr_max
        if m > 1 and need.any():
            iv = iv[need]
            sv = sv[need]
            j = np.arange(1, m)
            tf = (t[iv][:, None] + j[None, :] / (m * nc[sv])[:, None]).ravel()
            segf = np.repeat(sv, m - 1)
            pf = a[segf] + tf[:, None] * delta[segf]
            df = self.values_at(pf)
            sf = tf * L[segf]
            thrf = np.minimum(np.minimum(clear, ba[segf] + slope * sf), bb[segf] + slope * (L[segf] - sf))
            badf = df <= thrf
            ok &= np.bincount(segf[badf], minlength=M) == 0
        return ok

    def directional_ok(self, a: FloatArray, a_normal: FloatArray | None, b: FloatArray, b_bounce: np.ndarray, b_normals: FloatArray) -> np.ndarray:
        """Approach/departure conditions of edges ``a -> b`` (see module docstring).

        Args:
            a: (2,) source point; a_normal: its outward normal if it is a bounce sample, else None.
            b: (M, 2) targets; b_bounce: (M,) bool; b_normals: (M, 2) normals of bounce targets.

        Returns:
            (M,) bool.
        """
        cfg = self.config
        delta = b - a[None, :]
        L = np.hypot(delta[:, 0], delta[:, 1])
        u = delta / np.maximum(L, 1e-12)[:, None]
        ok = L > 1e-9
        if a_normal is not None:
            ok &= u @ np.asarray(a_normal, dtype=float) >= cfg.depart_min_cos
        if np.any(b_bounce):
            cos_in = -np.einsum("ij,ij->i", u, b_normals)
            appr = cos_in >= math.cos(math.radians(cfg.approach_angle_deg))
            idx = np.nonzero(b_bounce & ok & appr)[0]
            hit = np.zeros(len(b), dtype=bool)
            if idx.size:
                hit[idx] = self.drives_into(b[idx], u[idx])
            ok &= np.where(b_bounce, appr & hit, True)
        return ok

    def drives_into(self, p: FloatArray, u: FloatArray) -> np.ndarray:
        """(M,) bool: driving on from contact points ``p`` (M, 2) along unit directions ``u`` (M, 2) stays inside
        the inflated obstacle at every half cell from 1 to ``hit_depth_cells`` cells: ESDF < 0, and from 2 cells on
        ESDF < -resolution / 2 (a straight wall approached within 60 deg of its normal is penetrated by >= 1 cell
        after 2 cells; the margin absorbs the field's half-cell error at corners, where a grazing approach only
        touches the raw grid)."""
        res = self.esdf.map.resolution
        d = self.config.hit_depth_cells
        ks = np.arange(min(1.0, d), d + 1e-9, 0.5)
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        u = np.asarray(u, dtype=float).reshape(-1, 2)
        ok = np.ones(len(p), dtype=bool)
        for k in ks:
            ok &= self.values_at(p + (k * res) * u) < (0.0 if k < 2.0 else -0.5 * res)
        return ok

    def base_of(self, idx: np.ndarray) -> np.ndarray:
        """Endpoint bases (m) for the cone threshold: 0 for bounce samples, clearance for free ones."""
        return np.where(self.kinds[idx] == BOUNCE, 0.0, self.config.edge_clearance)
