"""The collision roadmap (Sec. IV-A batch sampling, Sec. IV-B pruning), built once per map.

Samples (map frame, metres):

* **bounce** samples on the contact surface ``ESDF = 0`` (robot centre touching the inflated
  obstacle) with their unit outward normals, thinned to ``bounce_spacing``;
* **free** samples on the ``ESDF = free_margin`` contour (the paper's 0.6 m "skeleton" of
  samples at a margin from obstacles), thinned to ``free_spacing``, plus (``skeleton=True``)
  medial-axis samples in passages too narrow to hold that contour;
* per query, the start and the goal (see :class:`planner.search.QueryGraph`).

A scipy ``cKDTree`` gives the pairs within ``search_range``; every pair is checked once when the
roadmap is built (vectorised) and the valid edges are kept as CSR arrays (forward and reverse),
thinned by a ``(1 + spanner_eps)`` free-sample spanner. :func:`build_roadmap` caches the result in
memory and on disk (:mod:`planner.cache`), so a roadmap serves many queries, replans and processes.

An edge ``a -> b`` is valid when

* the segment is collision-free: at fine samples spaced less than ``check_step_cells`` (< 0.5)
  cells, ``ESDF > thr(s)``, where ``thr = edge_clearance`` except in a cone near an endpoint that
  is at contact (a bounce sample, or a start at contact), where ``thr = slope * s - tol`` (the
  robot leaves or reaches the surface, never penetrates). The check is exact with respect to that
  dense sampling but skips fine samples certified free by the field's Lipschitz bound from a
  coarse pass (see :meth:`Roadmap.segments_free`);
* into a bounce sample ``b``: the approach direction is within ``approach_angle_deg`` of the
  inward normal, and every point from 1 to ``hit_depth_cells`` cells beyond ``b`` along the edge
  (every half cell) is inside the
  inflated obstacle, so driving along the edge really ends in that contact at that sample;
* out of a bounce sample ``a``: the departure direction has a component of at least
  ``depart_min_cos`` along its outward normal.

One module on purpose although it is long: the sampling, the kd-tree, the CSR edge set
and the collision checks all work on the roadmap's arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from graphbounce.core import checks
from graphbounce.core.esdf import ESDF
from graphbounce.core.types import FloatArray
from graphbounce.errors import ConfigError
from planner.cache import Progress

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

FREE = 0
BOUNCE = 1
_PROBE = 4  # coarse samples per probe sample (first, cheapest rejection pass)
_DENSE_IDS_MAX = 4096  # up to this many samples the spanner looks edges up in an N x N int32 table (<= 64 MiB)


@dataclass(frozen=True)
class RoadmapConfig:
    """Sampling and pruning parameters of the roadmap.

    Attributes:
        bounce_spacing: spacing (m) of bounce samples along the contact surface.
        free_margin: ESDF value (m) of the free-sample contour (paper: 0.6 m).
        free_spacing: spacing (m) of free samples along that contour.
        skeleton: add medial-axis free samples where the clearance is below ``free_margin``.
        skeleton_spacing: spacing (m) of those samples.
        search_range: kd-tree range (m) for connecting samples (paper: 15 m).
        edge_clearance: minimum ESDF (m) along edges away from contact endpoints.
        approach_angle_deg: largest angle between an edge into a bounce sample and the inward normal.
        depart_min_cos: smallest cosine between an edge leaving a bounce sample and its normal.
        hit_depth_cells: how far (cells) beyond a bounce sample the edge must stay inside the obstacle (checked
            every half cell from 1 cell on, so a grazing approach past a small convex corner is no contact).
        min_normal_norm: bounce samples whose interpolated normal is shorter are dropped (corners, medial axes).
        check_step_cells: fine collision-check step (cells), < 0.5.
        coarse_factor: fine steps per coarse step of the accelerated check.
        spanner_eps: drop an edge ``a -> c`` when a kept two-edge path ``a -> b -> c`` through a
            free sample ``b`` is at most ``1 + spanner_eps`` times as long (0 keeps every edge).
            The covariance after ``a -> b -> c`` equals that of a straight edge of the same length
            (no update at a free sample, isotropic process noise), so every roadmap path has a
            replacement through the same bounces at most ``1 + spanner_eps`` times as long.
    """

    bounce_spacing: float = 0.3
    free_margin: float = 0.6
    free_spacing: float = 0.6
    skeleton: bool = True
    skeleton_spacing: float = 0.5
    search_range: float = 15.0
    edge_clearance: float = 0.05
    approach_angle_deg: float = 60.0
    depart_min_cos: float = 0.34
    hit_depth_cells: float = 4.0
    min_normal_norm: float = 0.9
    check_step_cells: float = 0.45
    coarse_factor: int = 8
    spanner_eps: float = 0.01

    def __post_init__(self) -> None:
        checks.flag(self, "skeleton")
        checks.integer(self, "coarse_factor", minimum=1)
        checks.in_range(self, "min_normal_norm", 0.0, 1.0)
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first out-of-range field."""
        pos = ("bounce_spacing", "free_margin", "free_spacing", "skeleton_spacing", "search_range", "hit_depth_cells")
        for name in pos:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"RoadmapConfig.{name} must be a positive number of metres/cells, got {v}")
        if not (0.0 < self.check_step_cells < 0.5):
            raise ConfigError(f"RoadmapConfig.check_step_cells must be in (0, 0.5) cells, got {self.check_step_cells}")
        if not (0.0 < self.approach_angle_deg < 90.0):
            raise ConfigError(f"RoadmapConfig.approach_angle_deg must be in (0, 90), got {self.approach_angle_deg}")
        if not (0.0 < self.depart_min_cos < 1.0):
            raise ConfigError(f"RoadmapConfig.depart_min_cos must be in (0, 1), got {self.depart_min_cos}")
        if self.edge_clearance < 0:
            raise ConfigError(f"RoadmapConfig.edge_clearance must be >= 0 m, got {self.edge_clearance}")
        if not (math.isfinite(self.spanner_eps) and 0.0 <= self.spanner_eps < 1.0):
            raise ConfigError(f"RoadmapConfig.spanner_eps must be in [0, 1), got {self.spanner_eps}")
        if int(self.coarse_factor) < 1:
            raise ConfigError(f"RoadmapConfig.coarse_factor must be >= 1, got {self.coarse_factor}")


@dataclass
class Roadmap:
    """Samples, kd-tree and the CSR edge set of one map.

    Attributes:
        esdf: the ESDF the roadmap was built on.
        config: its :class:`RoadmapConfig`.
        points: (N, 2) sample positions (map frame, m).
        normals: (N, 2) unit outward normals of bounce samples (zeros for free samples).
        kinds: (N,) int8, :data:`FREE` or :data:`BOUNCE`.
        build_time_s: wall time of :func:`build_roadmap` (s).
    """

    esdf: ESDF
    config: RoadmapConfig
    points: np.ndarray
    normals: np.ndarray
    kinds: np.ndarray
    build_time_s: float = 0.0
    edges: tuple | None = field(default=None, repr=False)
    tree: cKDTree = field(init=False, repr=False)
    lipschitz: float = field(init=False)
    edges_checked: int = field(init=False, default=0)
    edges_full: int = field(init=False, default=0)
    cache_status: str = field(init=False, default="built")

    def __post_init__(self) -> None:
        # scipy.spatial imported where used: importing the planner (the params file's planner
        # section) must not cost a fresh `localize` process scipy.spatial's import
        from scipy.spatial import cKDTree

        self.tree = cKDTree(self.points) if len(self.points) else cKDTree(np.zeros((1, 2)) + 1e9)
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
        if self.edges is None:
            self._build_edges(Progress("graphbounce roadmap"))
            self._sort_rows_by_length()
        elif isinstance(self.edges, dict):  # CSR arrays from the cache (rows already length-sorted)
            for k in ("indptr", "indices", "lengths", "rindptr", "rindices", "rlengths"):
                setattr(self, k, np.ascontiguousarray(self.edges[k]))
            self.edges_checked = int(self.edges.get("edges_checked", 0))
        else:
            src, dst, ln = self.edges
            self._set_edges(np.asarray(src, np.int64), np.asarray(dst, np.int64), np.asarray(ln, float))
            self._sort_rows_by_length()
        self.edges = None  # the CSR arrays hold them

    # --- basic queries -------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of samples."""
        return int(len(self.points))

    @property
    def is_bounce(self) -> np.ndarray:
        """(N,) bool, True for bounce samples."""
        return self.kinds == BOUNCE

    def counts(self) -> dict[str, int]:
        """Sample counts: ``bounce``, ``free``, ``total``."""
        nb = int(np.sum(self.kinds == BOUNCE))
        return {"bounce": nb, "free": self.n - nb, "total": self.n}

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

    def adjacency(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Valid roadmap edges out of sample ``i``: (target indices (K,), lengths (K,) m, ascending)."""
        a, b = int(self.indptr[i]), int(self.indptr[i + 1])
        return self.indices[a:b], self.lengths[a:b]

    def _build_edges(self, progress: Progress | None = None) -> None:
        """Check every sample pair within ``search_range`` once (vectorised) and store the CSR edge set.

        The segment test is symmetric (same samples, same threshold profile), so each unordered
        pair is checked once; the directional conditions are then applied per direction.
        """
        n = self.n
        cfg = self.config
        pairs = self.tree.query_pairs(cfg.search_range, output_type="ndarray") if n > 1 else np.zeros((0, 2), np.int64)
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        i, j = pairs[:, 0], pairs[:, 1]
        pi, pj = self.points[i], self.points[j]
        d = pj - pi
        L = np.hypot(d[:, 0], d[:, 1])
        u = d / np.maximum(L, 1e-12)[:, None]
        bi = self.kinds[i] == BOUNCE
        bj = self.kinds[j] == BOUNCE
        ni, nj = self.normals[i], self.normals[j]
        un_i = np.einsum("ij,ij->i", u, ni)
        un_j = np.einsum("ij,ij->i", u, nj)
        cos_a = math.cos(math.radians(cfg.approach_angle_deg))
        ok = L > 1e-9
        # i -> j: depart i along +u, arrive at j along +u (inward normal of j is -n_j)
        ij = ok & np.where(bi, un_i >= cfg.depart_min_cos, True) & np.where(bj, -un_j >= cos_a, True)
        # j -> i: depart j along -u, arrive at i along -u
        ji = ok & np.where(bj, -un_j >= cfg.depart_min_cos, True) & np.where(bi, un_i >= cos_a, True)
        hit = np.nonzero(ij & bj)[0]
        if hit.size:
            ij[hit] = self.drives_into(pj[hit], u[hit])
        hit = np.nonzero(ji & bi)[0]
        if hit.size:
            ji[hit] = self.drives_into(pi[hit], -u[hit])
        todo = np.nonzero(ij | ji)[0]
        free = np.zeros(len(pairs), dtype=bool)
        base = np.where(self.kinds == BOUNCE, 0.0, cfg.edge_clearance)
        chunk = 20000
        for c0 in range(0, todo.size, chunk):
            t = todo[c0:c0 + chunk]
            free[t] = self.segments_free(pi[t], pj[t], base[i[t]], base[j[t]])
            if progress is not None:
                progress.update(f"roadmap edges: {min(c0 + chunk, todo.size)}/{todo.size} segments checked")
        self.edges_checked = int(todo.size)
        fij = ij & free
        fji = ji & free
        src = np.concatenate([i[fij], j[fji]])
        dst = np.concatenate([j[fij], i[fji]])
        ln = np.concatenate([L[fij], L[fji]])
        self._set_edges(src, dst, ln)
        self.edges_full = self.n_edges
        if cfg.spanner_eps > 0:
            keep = self._spanner_keep(cfg.spanner_eps, progress)
            src = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.indptr))
            self._set_edges(src[keep], self.indices[keep], self.lengths[keep])

    def _spanner_keep(self, eps: float, progress: Progress | None = None, buckets: int = 48) -> np.ndarray:
        """Mask of the CSR edges kept by the (1 + eps) free-node spanner (see :class:`RoadmapConfig`).

        Edge ``a -> c`` is dropped when ``a -> b -> c`` through a free sample ``b`` is at most
        ``(1 + eps)`` times as long and both of its edges are kept. Edges are decided in
        increasing-length buckets and witnesses must come from strictly shorter, already decided
        buckets, so every dropped edge has a kept two-edge replacement (no compounding).
        """
        n = self.n
        E = self.n_edges
        if E == 0:
            return np.zeros(0, dtype=bool)
        L = self.lengths
        keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.indptr)) * n + self.indices  # sorted (CSR order)
        rdst = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.rindptr))
        rid = np.searchsorted(keys, self.rindices * n + rdst)  # forward id of every reverse entry
        tri_ac, tri_ab, tri_bc = [], [], []
        free = np.nonzero(self.kinds == FREE)[0]
        dense = None
        if n <= _DENSE_IDS_MAX:  # edge ids in an N x N int32 table: a gather instead of a binary search
            dense = np.full((n, n), -1, dtype=np.int32)
            dense.reshape(-1)[keys] = np.arange(E, dtype=np.int32)
        for k, b in enumerate(free.tolist()):
            r0, r1 = int(self.rindptr[b]), int(self.rindptr[b + 1])
            o0, o1 = int(self.indptr[b]), int(self.indptr[b + 1])
            if r0 == r1 or o0 == o1:
                continue
            na, nc = r1 - r0, o1 - o0
            aa = np.repeat(self.rindices[r0:r1], nc)
            cc = np.tile(self.indices[o0:o1], na)
            tot = np.repeat(self.rlengths[r0:r1], nc) + np.tile(L[o0:o1], na)
            kk = aa * n + cc
            if dense is not None:
                pos = dense.reshape(-1)[kk].astype(np.int64)
                hit = pos >= 0
                pos = np.maximum(pos, 0)
            else:
                pos = np.minimum(np.searchsorted(keys, kk), E - 1)
                hit = keys[pos] == kk
            hit &= aa != cc
            hit[hit] = tot[hit] <= (1.0 + eps) * L[pos[hit]]
            if hit.any():
                tri_ac.append(pos[hit])
                tri_ab.append(np.repeat(rid[r0:r1], nc)[hit])
                tri_bc.append(np.tile(np.arange(o0, o1), na)[hit])
            if progress is not None and k % 64 == 0:
                progress.update(f"roadmap spanner: {k}/{free.size} free samples")
        keep = np.ones(E, dtype=bool)
        if not tri_ac:
            return keep
        ac, ab, bc = np.concatenate(tri_ac), np.concatenate(tri_ab), np.concatenate(tri_bc)
        bk = np.minimum((L / L.max() * buckets).astype(np.int64), buckets - 1)
        ok = (bk[ab] < bk[ac]) & (bk[bc] < bk[ac])
        ac, ab, bc = ac[ok], ab[ok], bc[ok]
        o = np.argsort(bk[ac], kind="stable")
        ac, ab, bc = ac[o], ab[o], bc[o]
        bounds = np.searchsorted(bk[ac], np.arange(buckets + 1))
        for q in range(buckets):
            sl = slice(bounds[q], bounds[q + 1])
            w = keep[ab[sl]] & keep[bc[sl]]
            keep[ac[sl][w]] = False
        return keep

    def next_bounce_distance(self) -> np.ndarray:
        """(N,) shortest roadmap distance (m) from every sample, along at least one edge, to a bounce sample
        (+inf: none reachable). Until then nothing updates the covariance. Computed once per roadmap object."""
        hit = getattr(self, "_next_bounce", None)
        if hit is None:
            from scipy.sparse import csr_matrix
            from scipy.sparse.csgraph import dijkstra

            n = self.n
            bounce = np.nonzero(self.kinds == BOUNCE)[0]
            d0 = np.full(n, np.inf)
            if bounce.size and self.n_edges:
                R = csr_matrix((self.rlengths, self.rindices, self.rindptr), shape=(n, n))
                d0 = np.asarray(dijkstra(R, directed=True, indices=bounce, min_only=True), dtype=float)
            hit = np.full(n, np.inf)
            if self.n_edges:
                via = self.lengths + d0[self.indices]
                has = np.diff(self.indptr) > 0
                hit[has] = np.minimum.reduceat(via, self.indptr[:-1][has])
            self._next_bounce = hit
        return hit

    def _sort_rows_by_length(self) -> None:
        """Order every forward CSR row by edge length (ties by target): the searches take the edges a label can
        afford under an uncertainty bound as a prefix of its row."""
        rid = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(self.indptr))
        o = np.lexsort((self.indices, self.lengths, rid))
        self.indices = np.ascontiguousarray(self.indices[o])
        self.lengths = np.ascontiguousarray(self.lengths[o])

    def _set_edges(self, src: np.ndarray, dst: np.ndarray, ln: np.ndarray) -> None:
        o = np.lexsort((dst, src))
        self.indices = np.ascontiguousarray(dst[o], dtype=np.int64)
        self.lengths = np.ascontiguousarray(ln[o], dtype=float)
        self.indptr = np.zeros(self.n + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=self.n), out=self.indptr[1:])
        # reverse (incoming) edges, for the distance-to-goal heuristic
        o2 = np.lexsort((src, dst))
        self.rindices = np.ascontiguousarray(src[o2], dtype=np.int64)
        self.rlengths = np.ascontiguousarray(ln[o2], dtype=float)
        self.rindptr = np.zeros(self.n + 1, dtype=np.int64)
        np.cumsum(np.bincount(dst, minlength=self.n), out=self.rindptr[1:])

    @property
    def n_edges(self) -> int:
        """Number of directed roadmap edges."""
        return int(self.indices.size)

    def edges_from_point(self, p: FloatArray, base: float, normal: FloatArray | None) -> tuple[np.ndarray, np.ndarray]:
        """Valid edges from an arbitrary point (a query start) into the roadmap: (indices, lengths)."""
        p = np.asarray(p, dtype=float)
        cand = np.asarray(self.tree.query_ball_point(p, self.config.search_range), dtype=np.int64)
        cand.sort()
        if cand.size == 0 or self.n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        ok = self.directional_ok(p, normal, self.points[cand], self.kinds[cand] == BOUNCE, self.normals[cand])
        cand = cand[ok]
        f = self.segments_free(p, self.points[cand], base, self.base_of(cand))
        nb = cand[f]
        return nb, np.hypot(*(self.points[nb] - p).T) if nb.size else np.zeros(0)

    def edges_to_point(self, q: FloatArray, base: float) -> tuple[np.ndarray, np.ndarray]:
        """Valid edges from roadmap samples into an arbitrary free point (a query goal)."""
        q = np.asarray(q, dtype=float)
        cand = np.asarray(self.tree.query_ball_point(q, self.config.search_range), dtype=np.int64)
        cand.sort()
        if cand.size == 0 or self.n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        u = q[None, :] - self.points[cand]
        L = np.hypot(u[:, 0], u[:, 1])
        ok = L > 1e-9
        bn = self.kinds[cand] == BOUNCE
        ok &= np.where(bn, np.einsum("ij,ij->i", u, self.normals[cand]) >= self.config.depart_min_cos * L, True)
        cand = cand[ok]
        f = self.segments_free(q, self.points[cand], base, self.base_of(cand))  # symmetric check
        nb = cand[f]
        return nb, np.hypot(*(self.points[nb] - q).T) if nb.size else np.zeros(0)


# --- sampling -------------------------------------------------------------------------------------
def _level_crossings(values: np.ndarray, level: float) -> np.ndarray:
    """Grid-coordinate (col, row) points where the bilinear field crosses ``level`` between 4-neighbours."""
    pts = []
    above = values > level
    for axis in (0, 1):
        a = values[:-1, :] if axis == 0 else values[:, :-1]
        b = values[1:, :] if axis == 0 else values[:, 1:]
        xa = above[:-1, :] if axis == 0 else above[:, :-1]
        xb = above[1:, :] if axis == 0 else above[:, 1:]
        i, j = np.nonzero(xa != xb)
        va = a[i, j]
        vb = b[i, j]
        t = (va - level) / (va - vb)
        if axis == 0:
            pts.append(np.stack([j + 0.5, i + 0.5 + t], axis=-1))
        else:
            pts.append(np.stack([j + 0.5 + t, i + 0.5], axis=-1))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _thin(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of a subset of ``points`` with (about) one point per ``spacing`` (voxel thinning,
    then dropping the later point of any pair closer than half the spacing)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    key = np.floor(points / spacing).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    first.sort()
    sel = points[first]
    from scipy.spatial import cKDTree  # lazy: see Roadmap.__post_init__

    pairs = cKDTree(sel).query_pairs(0.5 * spacing, output_type="ndarray")
    keep = np.ones(len(sel), dtype=bool)
    if len(pairs):
        # greedy: walk pairs in order, drop the second of a pair only if the first is still kept
        for i, j in pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]:
            if keep[i] and keep[j]:
                keep[j] = False
    return first[keep]


def _bounce_samples(esdf: ESDF, cfg: RoadmapConfig) -> tuple[np.ndarray, np.ndarray]:
    m = esdf.map
    uv = _level_crossings(esdf.values, 0.0)
    p = m.grid_to_world(uv)
    p = p[_thin(p, cfg.bounce_spacing)]
    # Newton steps onto the exact zero level of the bilinear field
    for _ in range(3):
        d, g = esdf.query(p)
        gg = np.maximum(np.einsum("ij,ij->i", g, g), 1e-6)
        p = p - (d / gg)[:, None] * g
    d, g = esdf.query(p)
    n, _ = esdf.normal(p)
    nn = np.hypot(n[:, 0], n[:, 1])
    gn = np.hypot(g[:, 0], g[:, 1])
    unit = n / np.maximum(nn, 1e-12)[:, None]
    agree = np.einsum("ij,ij->i", unit, g) >= 0.8 * gn
    keep = (np.abs(d) < 1e-3 * m.resolution + 1e-6) & (nn >= cfg.min_normal_norm) & agree & (gn > 0.5)
    return p[keep], unit[keep]


def _free_samples(esdf: ESDF, cfg: RoadmapConfig) -> np.ndarray:
    m = esdf.map
    v = esdf.values
    uv = _level_crossings(v, cfg.free_margin)
    p = m.grid_to_world(uv)
    parts = [p[_thin(p, cfg.free_spacing)]]
    if cfg.skeleton:
        # medial axis in narrow passages: cells that are a local maximum across one grid axis
        c = v[1:-1, 1:-1]
        rx = (c >= v[1:-1, :-2]) & (c >= v[1:-1, 2:]) & ((c > v[1:-1, :-2]) | (c > v[1:-1, 2:]))
        ry = (c >= v[:-2, 1:-1]) & (c >= v[2:, 1:-1]) & ((c > v[:-2, 1:-1]) | (c > v[2:, 1:-1]))
        ridge = (rx | ry) & (c > cfg.edge_clearance + m.resolution) & (c < cfg.free_margin)
        i, j = np.nonzero(ridge)
        q = m.grid_to_world(np.stack([j + 1.5, i + 1.5], axis=-1).astype(float))
        if len(q):
            q = q[_thin(q, cfg.skeleton_spacing)]
            # drop skeleton samples near a margin sample (the contour already covers that area)
            if len(parts[0]):
                from scipy.spatial import cKDTree  # lazy: see Roadmap.__post_init__

                dd, _ = cKDTree(parts[0]).query(q)
                q = q[dd > 0.5 * cfg.skeleton_spacing]
            parts.append(q)
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def build_roadmap(esdf: ESDF, config: RoadmapConfig | None = None, cache: bool = True) -> Roadmap:
    """Sample the roadmap of one map (Sec. IV-A) and check all its edges, or load it from the cache.

    Args:
        esdf: the map's ESDF (robot radius included).
        config: sampling/pruning parameters.
        cache: use the roadmap cache of :mod:`planner.cache` (memory, then disk; keyed by the map
            content, robot radius and ``config``); False always builds (and stores nothing).

    Returns:
        The :class:`Roadmap` (bounce samples first, then free samples); ``cache_status`` is
        ``built``, ``memory`` or ``disk``, ``build_time_s`` the wall time of this call.
    """
    import time

    from planner import cache as _cache

    cfg = config or RoadmapConfig()
    cfg.validate()
    t0 = time.perf_counter()
    key = _cache.roadmap_key(esdf, cfg) if cache else None
    hit = _cache.load(key) if key else None
    if hit is not None:
        rm = Roadmap(esdf=esdf, config=cfg, points=hit["points"], normals=hit["normals"], kinds=hit["kinds"], edges=hit)
        rm.cache_status = hit["cache_status"]
        rm.build_time_s = time.perf_counter() - t0
        return rm
    bp, bn = _bounce_samples(esdf, cfg)
    fp = _free_samples(esdf, cfg)
    pts = np.concatenate([bp, fp]) if len(fp) else bp
    normals = np.concatenate([bn, np.zeros_like(fp)]) if len(fp) else bn
    kinds = np.concatenate([np.full(len(bp), BOUNCE, np.int8), np.full(len(fp), FREE, np.int8)])
    rm = Roadmap(esdf=esdf, config=cfg, points=pts, normals=normals, kinds=kinds)
    rm.build_time_s = time.perf_counter() - t0
    if key:
        _cache.store(key, {"points": rm.points, "normals": rm.normals, "kinds": rm.kinds, "indptr": rm.indptr, "indices": rm.indices,
                           "lengths": rm.lengths, "rindptr": rm.rindptr, "rindices": rm.rindices, "rlengths": rm.rlengths,
                           "build_time_s": rm.build_time_s, "edges_checked": rm.edges_checked})
    return rm


def free_pair(esdf: ESDF, rng: np.random.Generator, min_clearance: float = 0.3, min_separation: float = 0.0,
              max_separation: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """A random (start, goal) pair of map-frame points (m) in the largest free component.

    Both points have ESDF >= ``min_clearance`` (or the component's best clearance if lower)
    and lie ``min_separation``..``max_separation`` m apart when possible (else the farthest found).
    Used by tests and benchmarks to choose queries on arbitrary maps.
    """
    from scipy import ndimage

    free = esdf.values > 0.0
    labels, n = ndimage.label(free)
    if n == 0:
        raise ConfigError(f"{esdf.map.source}: no free space for a robot of radius {esdf.robot_radius} m")
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    comp = labels == int(np.argmax(sizes))
    clear = min(float(min_clearance), float(esdf.values[comp].max()) * 0.8)
    i, j = np.nonzero(comp & (esdf.values >= clear))
    pts = esdf.map.cell_to_world(np.stack([i, j], axis=-1))
    a = pts[rng.integers(len(pts))]
    d = np.hypot(*(pts - a).T)
    ok = (d >= min_separation) & (d <= max_separation)
    b = pts[rng.choice(np.nonzero(ok)[0])] if ok.any() else pts[int(np.argmax(d))]
    return a, b


_OCTILE_OVER_EUCLID = 1.0824  # max ratio of an 8-connected grid path length to the straight distance


def geodesic_lower_bound(esdf: ESDF, goal: FloatArray, coarsen: int = 4) -> "callable":
    """A lower bound on the length (m) of any free path to ``goal``, for the search heuristic.

    Dijkstra on a coarse 8-connected grid (``coarsen`` x ``coarsen`` cells; a coarse cell is free if
    any of its cells has ESDF > -resolution, a superset of where edges can go), from the goal's
    cell. Grid path lengths are divided by the octile/Euclidean ratio bound and reduced by two
    coarse diagonals (the cell offsets at both ends), so the bound is admissible; cells not
    connected to the goal get +inf (no path exists from there).

    Returns:
        ``h(points (M, 2)) -> (M,)`` metres.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    m = esdf.map
    res = m.resolution
    k = max(int(coarsen), 1)
    free = esdf.values > -res
    h, w = free.shape
    H, W = -(-h // k), -(-w // k)
    pad = np.zeros((H * k, W * k), dtype=bool)
    pad[:h, :w] = free
    cfree = pad.reshape(H, k, W, k).any(axis=(1, 3))
    idx = np.full((H, W), -1, dtype=np.int64)
    ii, jj = np.nonzero(cfree)
    idx[ii, jj] = np.arange(ii.size)
    cs = k * res
    rows, cols, wts = [], [], []
    for di, dj, wt in ((0, 1, cs), (1, 0, cs), (1, 1, cs * math.sqrt(2)), (1, -1, cs * math.sqrt(2))):
        a = idx[max(0, -di):H - max(0, di), max(0, -dj):W - max(0, dj)]
        b = idx[max(0, di):H - max(0, -di) if max(0, -di) else H, max(0, dj):W - max(0, -dj) if max(0, -dj) else W]
        ok = (a >= 0) & (b >= 0)
        rows.append(a[ok])
        cols.append(b[ok])
        wts.append(np.full(int(ok.sum()), wt))
    n = int(ii.size)
    G = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    gcell = m.world_to_cell(np.asarray(goal, dtype=float))
    gi, gj = int(np.clip(gcell[0], 0, h - 1)) // k, int(np.clip(gcell[1], 0, w - 1)) // k
    if idx[gi, gj] < 0:
        return lambda pts: np.zeros(len(np.asarray(pts).reshape(-1, 2)))
    dist = dijkstra(G, directed=False, indices=int(idx[gi, gj]))
    slack = 2.0 * math.sqrt(2.0) * cs

    def lower_bound(pts: FloatArray) -> np.ndarray:
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        c = m.world_to_cell(p)
        ci = np.clip(c[:, 0], 0, h - 1) // k
        cj = np.clip(c[:, 1], 0, w - 1) // k
        node = idx[ci, cj]
        d = np.where(node >= 0, dist[np.maximum(node, 0)], np.inf)
        return np.maximum(d / _OCTILE_OVER_EUCLID - slack, 0.0)

    return lower_bound
