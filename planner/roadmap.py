"""The collision roadmap (Sec. IV-A batch sampling, Sec. IV-B pruning), built once per map.

Samples (map frame, metres, :mod:`planner.freespace`):

* **bounce** samples on the contact surface ``ESDF = 0`` (robot centre touching the inflated
  obstacle) with their unit outward normals, thinned to ``bounce_spacing``;
* **free** samples on the ``ESDF = free_margin`` contour (the paper's 0.6 m "skeleton" of
  samples at a margin from obstacles), thinned to ``free_spacing``, plus (``skeleton=True``)
  medial-axis samples in passages too narrow to hold that contour;
* per query, the start and the goal (see :class:`planner.query.QueryGraph`).

A scipy ``cKDTree`` gives the pairs within ``search_range``; every pair is checked once when the
roadmap is built (vectorised, :mod:`planner.collision` states the conditions) and the valid edges are
kept as CSR arrays (forward and reverse), thinned by a ``(1 + spanner_eps)`` free-sample spanner
(:mod:`planner.spanner`). :func:`build_roadmap` caches the result in memory and on disk
(:mod:`planner.cache`), so a roadmap serves many queries, replans and processes.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from graphbounce.core import checks
from graphbounce.core.esdf import ESDF
from graphbounce.core.types import FloatArray
from graphbounce.errors import ConfigError
from planner.cache import Progress
from planner.collision import BOUNCE, FREE, EdgeChecks
from planner.freespace import bounce_samples, free_samples
from planner.rawgrid import DEFAULT_CONTACT_ZONE, RawClearance
from planner.spanner import spanner_keep

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

__all__ = ["BOUNCE", "FREE", "Roadmap", "RoadmapConfig", "build_roadmap", "free_pair"]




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
class Roadmap(EdgeChecks):
    """Samples, kd-tree and the CSR edge set of one map (edge checks: :class:`planner.collision.EdgeChecks`).

    Attributes:
        esdf: the ESDF the roadmap was built on.
        config: its :class:`RoadmapConfig`.
        points: (N, 2) sample positions (map frame, m).
        normals: (N, 2) unit outward normals of bounce samples (zeros for free samples).
        kinds: (N,) int8, :data:`FREE` or :data:`BOUNCE`.
        build_time_s: wall time of :func:`build_roadmap` (s).
        goal_sides: the most recent queries' goal sides (:func:`planner.query.goal_side`), for replans.
    """

    esdf: ESDF
    config: RoadmapConfig
    points: np.ndarray
    normals: np.ndarray
    kinds: np.ndarray
    build_time_s: float = 0.0
    edges: tuple | None = field(default=None, repr=False)
    contact_zone: float | None = DEFAULT_CONTACT_ZONE
    tree: cKDTree = field(init=False, repr=False)
    lipschitz: float = field(init=False)
    edges_checked: int = field(init=False, default=0)
    edges_full: int = field(init=False, default=0)
    edges_raw_failed: int = field(init=False, default=0)
    cache_status: str = field(init=False, default="built")
    goal_sides: OrderedDict = field(init=False, repr=False, default_factory=OrderedDict)
    _next_bounce: np.ndarray | None = field(init=False, repr=False, default=None)
    _raw: RawClearance | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        # scipy.spatial imported where used: importing the planner (the params file's planner
        # section) must not cost a fresh `localize` process scipy.spatial's import
        from scipy.spatial import cKDTree

        self.tree = cKDTree(self.points) if len(self.points) else cKDTree(np.zeros((1, 2)) + 1e9)
        self.init_checks()
        if self.edges is None:
            self._build_edges(Progress("graphbounce roadmap"))
            self._sort_rows_by_length()
        elif isinstance(self.edges, dict):  # CSR arrays from the cache (rows already length-sorted)
            for k in ("indptr", "indices", "lengths", "rindptr", "rindices", "rlengths"):
                setattr(self, k, np.ascontiguousarray(self.edges[k]))
            self.edges_checked = int(self.edges.get("edges_checked", 0))
            self.edges_raw_failed = int(self.edges.get("edges_raw_failed", 0))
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
        if self.contact_zone is not None:  # the exact raw-grid clearance of what the field check passed (symmetric)
            rc = self.raw_clearance()
            todo = np.nonzero(free)[0]
            for c0 in range(0, todo.size, chunk):
                t = todo[c0:c0 + chunk]
                free[t] = rc.segments_clear(pi[t], pj[t], bi[t], bj[t], self.esdf.robot_radius, self.contact_zone)
                if progress is not None:
                    progress.update(f"roadmap edges: {min(c0 + chunk, todo.size)}/{todo.size} raw-grid clearances checked")
            self.edges_raw_failed = int(todo.size - np.count_nonzero(free[todo]))
        fij = ij & free
        fji = ji & free
        src = np.concatenate([i[fij], j[fji]])
        dst = np.concatenate([j[fij], i[fji]])
        ln = np.concatenate([L[fij], L[fji]])
        self._set_edges(src, dst, ln)
        self.edges_full = self.n_edges
        if cfg.spanner_eps > 0:
            keep = spanner_keep(self, cfg.spanner_eps, progress)
            src = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.indptr))
            self._set_edges(src[keep], self.indices[keep], self.lengths[keep])


    def raw_clearance(self) -> RawClearance:
        """The exact raw-grid distances of this map (:class:`~planner.rawgrid.RawClearance`), made on first use."""
        if self._raw is None:
            self._raw = RawClearance(self.esdf.map)
        return self._raw

    def raw_clear(self, p: np.ndarray, q: np.ndarray, p_contact: bool, q_contact: np.ndarray) -> np.ndarray:
        """(K,) bool: the segments from the point ``p`` (2,) to the points ``q`` (K, 2) (map frame, m) pass the raw-grid
        clearance with this roadmap's ``contact_zone`` (all True when it is None); ``p_contact``, ``q_contact`` (K,)
        mark the ends at contact (:meth:`~planner.rawgrid.RawClearance.segments_clear`)."""
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        if self.contact_zone is None or len(q) == 0:
            return np.ones(len(q), dtype=bool)
        a = np.broadcast_to(np.asarray(p, dtype=float).reshape(1, 2), q.shape)
        return self.raw_clearance().segments_clear(a, q, np.full(len(q), bool(p_contact)), np.asarray(q_contact, dtype=bool),
                                                   self.esdf.robot_radius, self.contact_zone)

    def next_bounce_distance(self) -> np.ndarray:
        """(N,) shortest roadmap distance (m) from every sample, along at least one edge, to a bounce sample
        (+inf: none reachable). Until then nothing updates the covariance. Computed once per roadmap object."""
        hit = self._next_bounce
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
        nb = nb[self.raw_clear(p, self.points[nb], base < self.config.edge_clearance, self.kinds[nb] == BOUNCE)]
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
        nb = nb[self.raw_clear(q, self.points[nb], base < self.config.edge_clearance, self.kinds[nb] == BOUNCE)]  # symmetric too
        return nb, np.hypot(*(self.points[nb] - q).T) if nb.size else np.zeros(0)



def build_roadmap(esdf: ESDF, config: RoadmapConfig | None = None, cache: bool = True,
                  contact_zone: float | None = DEFAULT_CONTACT_ZONE) -> Roadmap:
    """Sample the roadmap of one map (Sec. IV-A) and check all its edges, or load it from the cache.

    Args:
        esdf: the map's ESDF (robot radius included).
        config: sampling/pruning parameters.
        cache: use the roadmap cache of :mod:`planner.cache` (memory, then disk; keyed by the map
            content, robot radius, ``config`` and ``contact_zone``); False always builds (and stores nothing).
        contact_zone: keep only edges (roadmap, start and goal edges) that pass the exact raw-grid clearance
            (:meth:`~planner.rawgrid.RawClearance.segments_clear`) with this contact zone (m); None: the ESDF
            field checks alone.

    Returns:
        The :class:`Roadmap` (bounce samples first, then free samples); ``cache_status`` is
        ``built``, ``memory`` or ``disk``, ``build_time_s`` the wall time of this call.
    """
    import time

    from planner import cache as _cache

    cfg = config or RoadmapConfig()
    cfg.validate()
    t0 = time.perf_counter()
    zone = None if contact_zone is None else float(contact_zone)
    if zone is not None and not (math.isfinite(zone) and zone >= 0):
        raise ConfigError(f"build_roadmap: contact_zone must be >= 0 m or None, got {contact_zone}")
    key = _cache.roadmap_key(esdf, cfg, zone) if cache else None
    hit = _cache.load(key) if key else None
    if hit is not None:
        rm = Roadmap(esdf=esdf, config=cfg, points=hit["points"], normals=hit["normals"], kinds=hit["kinds"], edges=hit, contact_zone=zone)
        rm.cache_status = hit["cache_status"]
        rm.build_time_s = time.perf_counter() - t0
        return rm
    bp, bn = bounce_samples(esdf, cfg)
    fp = free_samples(esdf, cfg)
    pts = np.concatenate([bp, fp]) if len(fp) else bp
    normals = np.concatenate([bn, np.zeros_like(fp)]) if len(fp) else bn
    kinds = np.concatenate([np.full(len(bp), BOUNCE, np.int8), np.full(len(fp), FREE, np.int8)])
    rm = Roadmap(esdf=esdf, config=cfg, points=pts, normals=normals, kinds=kinds, contact_zone=zone)
    rm.build_time_s = time.perf_counter() - t0
    if key:
        _cache.store(key, {"points": rm.points, "normals": rm.normals, "kinds": rm.kinds, "indptr": rm.indptr, "indices": rm.indices,
                           "lengths": rm.lengths, "rindptr": rm.rindptr, "rindices": rm.rindices, "rlengths": rm.rlengths,
                           "build_time_s": rm.build_time_s, "edges_checked": rm.edges_checked,
                           "edges_raw_failed": rm.edges_raw_failed})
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
