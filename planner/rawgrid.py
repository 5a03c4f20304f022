"""Exact clearance of plan edges from the raw occupancy grid (the final check behind the ESDF edge checks).

The roadmap's edge checks (:mod:`planner.collision`) run on the bilinear interpolant of the ESDF,
whose zero level is a smoothed sub-cell fit of the obstacle boundary. Near a staircase or a
protruding pixel corner the interpolated field can exceed the true distance to the occupied cell
squares by more than ``edge_clearance`` (it grows with the cell size), so an edge accepted on the
field may pass closer than the robot radius to an occupied square. :class:`RawClearance` decides
exactly, on the raw grid, whether every point of a segment keeps a required distance from every
occupied square (cells beyond the map edge count as occupied), :meth:`RawClearance.segments_clear`
(used for every roadmap, start and goal edge when the roadmap is built or a query attached) and
:meth:`RawClearance.path_clear` (a returned path, checked again):

* the distance to the squares is 1-Lipschitz: an interval between two samples with distances (or
  lower bounds) ``d0``, ``d1`` is certified by ``(d0 + d1 - l) / 2``; groups of 8 one-cell intervals
  first, then the one-cell intervals of the groups not certified, then fine samples every ``step``
  in the intervals still not certified, each of which must keep the requirement plus half a step;
* a point's distance is bounded below by the exact distances at the four corners of its cell minus
  its distance to them: the nearest point of the squares to a lattice point is itself a lattice
  point, so the corner distances are one Euclidean distance transform of the occupied squares'
  corners; where the bound does not settle a fine sample, the exact distance comes from a kd-tree
  of the occupied cells with a free 4-neighbour (the nearest point of the squares to a free point
  lies on one of them; a point in an occupied square is at distance 0).

Grid coordinates are used throughout, so a rotated map origin is handled.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.maps import OccupancyMap
from graphbounce.core.types import FloatArray

_HALF_DIAG = 0.5 * math.sqrt(2.0)
_K = 16  # occupied centres fetched per sample (more are looked up when a farther one could hold a nearer square)
_GROUP = 8  # unit intervals per group of the first (distance-transform) certification level
DEFAULT_CONTACT_ZONE = 0.35  # m: edge ends next to a contact where touching is allowed (PlannerConfig.contact_zone)


class RawClearance:
    """Distances (m) from points to the occupied squares of ``occ`` (unknown cells are obstacles, like the ESDF's default).

    Args:
        occ: the occupancy map.
        step_cells: fine sampling step along edges (cells).
    """

    def __init__(self, occ: OccupancyMap, step_cells: float = 0.1) -> None:
        from scipy import ndimage
        from scipy.spatial import cKDTree  # lazy: see Roadmap.__post_init__

        self.map = occ
        self.res = float(occ.resolution)
        self.step = float(step_cells) * self.res
        obs = np.pad(occ.obstacle_mask(), 1, constant_values=True)  # a ring of "outside" cells
        self._obs = obs
        # the exact distance (cells) from every cell corner to the occupied squares: the nearest point of a square to a
        # lattice point is a lattice point of that square, so it is the distance transform of the corners of occupied
        # squares (corner (I, J) at grid (J - 1, I - 1))
        h, w = obs.shape
        oc = np.zeros((h + 1, w + 1), dtype=bool)
        oc[:-1, :-1] |= obs
        oc[:-1, 1:] |= obs
        oc[1:, :-1] |= obs
        oc[1:, 1:] |= obs
        self._corner = ndimage.distance_transform_edt(~oc)
        # the nearest point of the occupied squares to a free point lies on a square with a free 4-neighbour
        free = ~obs
        edge = np.zeros_like(obs)
        edge[1:, :] |= free[:-1, :]
        edge[:-1, :] |= free[1:, :]
        edge[:, 1:] |= free[:, :-1]
        edge[:, :-1] |= free[:, 1:]
        ii, jj = np.nonzero(obs & edge)
        self._centres = np.stack([jj - 0.5, ii - 0.5], axis=-1).astype(float)  # grid (col, row) of the centres
        self._tree = cKDTree(self._centres)

    def _grid(self, pts: FloatArray) -> np.ndarray:
        return np.asarray(self.map.world_to_grid(np.asarray(pts, dtype=float).reshape(-1, 2)), dtype=float)

    def _cells(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Padded-grid (row, col) of grid points (M, 2) and whether they lie on the map."""
        h, w = self._obs.shape
        on_map = (uv[:, 0] >= 0.0) & (uv[:, 0] <= w - 2.0) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h - 2.0)
        col = np.clip(np.floor(uv[:, 0]).astype(np.int64) + 1, 0, w - 1)
        row = np.clip(np.floor(uv[:, 1]).astype(np.int64) + 1, 0, h - 1)
        return row, col, on_map

    def _distance_cells(self, uv: np.ndarray, cap: np.ndarray) -> np.ndarray:
        """(M,) distance (cells) of grid points to the occupied squares where it is below ``cap`` (cells); a lower
        bound of it, at least ``cap``, elsewhere; 0 off the map."""
        row, col, on_map = self._cells(uv)
        # 1-Lipschitz lower bound from the exact distances at the four corners of the point's cell
        fu = uv[:, 0] - (col - 1)
        fv = uv[:, 1] - (row - 1)
        c = self._corner
        d = np.maximum.reduce([c[row, col] - np.hypot(fu, fv), c[row, col + 1] - np.hypot(1.0 - fu, fv),
                               c[row + 1, col] - np.hypot(fu, 1.0 - fv), c[row + 1, col + 1] - np.hypot(1.0 - fu, 1.0 - fv)])
        d = np.maximum(d, 0.0)
        d[~on_map | self._obs[row, col]] = 0.0
        todo = np.nonzero(on_map & ~self._obs[row, col] & (d < cap))[0]
        if todo.size == 0:
            return d
        dist, idx = self._tree.query(uv[todo], k=min(_K, len(self._centres)))
        c = self._centres[idx]
        dx = np.maximum(np.abs(uv[todo, None, 0] - c[..., 0]) - 0.5, 0.0)
        dy = np.maximum(np.abs(uv[todo, None, 1] - c[..., 1]) - 0.5, 0.0)
        sq = np.hypot(dx, dy).min(axis=1)
        d[todo] = sq
        # exact unless a centre beyond the K fetched could hold a nearer square (its square is >= centre - sqrt(2)/2)
        for k in np.nonzero(dist[:, -1] - _HALF_DIAG < sq)[0]:
            i = todo[k]
            near = np.asarray(self._tree.query_ball_point(uv[i], sq[k] + _HALF_DIAG + 1e-9), dtype=np.int64)
            d[i] = self._square_dist(uv[i], near).min(initial=sq[k])
        return d

    def _square_dist(self, p: np.ndarray, idx: np.ndarray) -> np.ndarray:
        c = self._centres[idx]
        dx = np.maximum(np.abs(p[0] - c[:, 0]) - 0.5, 0.0)
        dy = np.maximum(np.abs(p[1] - c[:, 1]) - 0.5, 0.0)
        return np.hypot(dx, dy)

    def distance(self, pts: FloatArray) -> np.ndarray:
        """(M,) exact distance (m) from map-frame points (M, 2) to the nearest occupied square (0 off the map)."""
        uv = self._grid(pts)
        return self._distance_cells(uv, np.full(len(uv), np.inf)) * self.res

    def path_clear(self, pts: FloatArray, contact: np.ndarray, radius: float, contact_zone: float) -> np.ndarray:
        """(K - 1,) bool per edge of the polyline ``pts`` (K, 2) (map frame, m): :meth:`segments_clear` of its edges,
        ``contact`` (K,) marking the points at contact."""
        P = np.asarray(pts, dtype=float).reshape(-1, 2)
        c = np.asarray(contact, dtype=bool)
        if len(P) < 2:
            return np.ones(0, dtype=bool)
        return self.segments_clear(P[:-1], P[1:], c[:-1], c[1:], radius, contact_zone)

    def segments_clear(self, a: FloatArray, b: FloatArray, contact_a: np.ndarray, contact_b: np.ndarray, radius: float,
                       contact_zone: float) -> np.ndarray:
        """(E,) bool per segment ``a[k] -> b[k]`` ((E, 2) each, map frame, m): it keeps ``radius`` (m) from every occupied
        square, except within ``contact_zone`` (m) of an end at contact (``contact_a``, ``contact_b`` (E,)), where it keeps
        ``radius - resolution`` (it touches the obstacle there, penetrating by less than a cell). Symmetric in the ends.

        Exact up to the sampling step. Each segment is cut into ``n = ceil(L / resolution)`` equal intervals; groups of
        ``_GROUP`` of them are first certified by the lower bound of the distance from the Euclidean distance transform
        at their ends (no kd-tree), the 1-Lipschitz bound ``(d0 + d1 - l) / 2`` reaching the group's requirement (the
        larger one where the group straddles a contact zone's edge); the intervals of the other groups get exact
        distances at their ends and the same bound; those still uncertified are sampled every ``step`` and each sample
        must keep the requirement plus half a step (certifying the half steps beside it).
        """
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        ca = np.asarray(contact_a, dtype=bool).reshape(-1)
        cb = np.asarray(contact_b, dtype=bool).reshape(-1)
        E = len(a)
        ok = np.ones(E, dtype=bool)
        if E == 0:
            return ok
        res = self.res
        ab = b - a
        L = np.hypot(ab[:, 0], ab[:, 1])
        n = np.maximum(np.ceil(L / res).astype(np.int64), 1)  # intervals per segment (<= 1 cell)

        def need_of(e: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
            # requirement (cells) of the pieces [s0, s1] (m along segment e): inside a contact zone radius - res
            in_zone = (ca[e] & (s1 <= contact_zone)) | (cb[e] & (s0 >= L[e] - contact_zone))
            return (radius - np.where(in_zone, res, 0.0)) / res

        def split(e: np.ndarray, k0: np.ndarray, k1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            # the unit intervals k0..k1 - 1 of segments e: (segment, index of the interval's start, point offsets)
            m = k1 - k0
            seg = np.repeat(np.arange(e.size), m + 1)
            off = np.concatenate([[0], np.cumsum(m + 1)[:-1]])
            k = k0[seg] + np.arange(seg.size) - off[seg]
            return seg, k, off

        # level 1: groups of _GROUP intervals, EDT lower bound at their ends
        ng = -(-n // _GROUP)
        seg, g, goff = split(np.arange(E), np.zeros(E, dtype=np.int64), ng)
        kk = np.minimum(g * _GROUP, n[seg])
        t = kk / n[seg]
        lb = self._distance_cells(self._grid(a[seg] + t[:, None] * ab[seg]), np.zeros(seg.size))
        first = np.ones(seg.size, dtype=bool)
        first[goff + ng] = False
        iv = np.nonzero(first)[0]
        e1 = seg[iv]
        s0, s1 = t[iv] * L[e1], t[iv + 1] * L[e1]
        weak = 0.5 * (lb[iv] + lb[iv + 1] - (s1 - s0) / res) < need_of(e1, s0, s1)
        if not weak.any():
            return ok
        # level 2: the unit intervals of the uncertified groups, exact distances (capped) at their ends
        w = iv[weak]
        e2 = seg[w]
        seg2, k2, off2 = split(e2, kk[w], kk[w + 1])
        ee = e2[seg2]
        t2 = k2 / n[ee]
        d = self._distance_cells(self._grid(a[ee] + t2[:, None] * ab[ee]), np.zeros(seg2.size))
        first = np.ones(seg2.size, dtype=bool)
        first[off2 + (kk[w + 1] - kk[w])] = False
        iv2 = np.nonzero(first)[0]
        sv = ee[iv2]
        s0, s1 = t2[iv2] * L[sv], t2[iv2 + 1] * L[sv]
        need = need_of(sv, s0, s1)
        ell = (s1 - s0) / res
        weak2 = np.nonzero(0.5 * (d[iv2] + d[iv2 + 1] - ell) < need)[0]
        if weak2.size == 0:
            return ok
        # level 3: fine samples in the intervals still uncertified (both ends included)
        s0, s1, need, ell, sv = s0[weak2], s1[weak2], need[weak2], ell[weak2], sv[weak2]
        m = np.maximum(np.ceil(ell / (self.step / res)).astype(np.int64), 1)
        fseg = np.repeat(np.arange(m.size), m + 1)
        foff = np.concatenate([[0], np.cumsum(m + 1)[:-1]])
        ft = (np.arange(fseg.size) - foff[fseg]) / m[fseg]
        sf = s0[fseg] + ft * (s1[fseg] - s0[fseg])
        e = sv[fseg]
        pf = a[e] + (sf / np.maximum(L[e], 1e-12))[:, None] * ab[e]
        fneed = need[fseg] + 0.5 * ell[fseg] / m[fseg]
        df = self._distance_cells(self._grid(pf), fneed)
        ok[e[df < fneed]] = False
        return ok
