"""Exact clearance of plan edges from the raw occupancy grid (the final check behind the ESDF edge checks).

The roadmap's edge checks (:mod:`planner.collision`) run on the bilinear interpolant of the ESDF,
whose zero level is a smoothed sub-cell fit of the obstacle boundary. Near a staircase or a
protruding pixel corner the interpolated field can exceed the true distance to the occupied cell
squares by more than ``edge_clearance`` (it grows with the cell size), so an edge accepted on the
field may pass closer than the robot radius to an occupied square. :class:`RawClearance` decides
exactly, on the raw grid, whether every point of a path's edges keeps a required distance from every
occupied square (cells beyond the map edge count as occupied), :meth:`RawClearance.path_clear`:

* the distance to the squares is 1-Lipschitz: samples one cell apart get the exact distance, and an
  interval between two of them is certified by the bound ``(d0 + d1 - l) / 2``; uncertified
  intervals are sampled every ``step`` and each sample must keep the requirement plus half a step;
* a sample's distance is bounded below by the Euclidean distance transform of the occupied cell
  centres at its cell minus ``sqrt(2)`` cells (the point's offset from its cell centre and a
  square's nearest point's offset from its centre); where that does not settle it, the exact
  distance comes from a kd-tree of the occupied cells with a free 4-neighbour (the nearest point of
  the squares to a free point lies on one of them; a point in an occupied square is at distance 0).

Grid coordinates are used throughout, so a rotated map origin is handled.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.maps import OccupancyMap
from graphbounce.core.types import FloatArray

_HALF_DIAG = 0.5 * math.sqrt(2.0)
_K = 16  # occupied centres fetched per sample (more are looked up when a farther one could hold a nearer square)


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
        self._edt = ndimage.distance_transform_edt(~obs)  # cells, to the nearest occupied centre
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
        h, w = self._edt.shape
        on_map = (uv[:, 0] >= 0.0) & (uv[:, 0] <= w - 2.0) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h - 2.0)
        col = np.clip(np.floor(uv[:, 0]).astype(np.int64) + 1, 0, w - 1)
        row = np.clip(np.floor(uv[:, 1]).astype(np.int64) + 1, 0, h - 1)
        return row, col, on_map

    def _distance_cells(self, uv: np.ndarray, cap: np.ndarray) -> np.ndarray:
        """(M,) distance (cells) of grid points to the occupied squares where it is below ``cap`` (cells); a lower
        bound of it, at least ``cap``, elsewhere; 0 off the map."""
        row, col, on_map = self._cells(uv)
        d = np.maximum(self._edt[row, col] - math.sqrt(2.0), 0.0)  # point-to-centre <= sqrt(2)/2, square-to-centre too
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
        """(K - 1,) bool per edge of the polyline ``pts`` (K, 2) (map frame, m): the edge keeps ``radius`` (m) from
        every occupied square, except within ``contact_zone`` (m) of an endpoint at contact (``contact`` (K,)),
        where it keeps ``radius - resolution`` (it touches the obstacle there, penetrating by less than a cell).

        Exact up to the sampling step: samples every cell get the exact distance; an interval between two samples
        with distances ``d0``, ``d1`` (spacing ``l``) is certified when ``(d0 + d1 - l) / 2`` (the 1-Lipschitz lower
        bound) reaches the requirement; the others are sampled every ``step`` and each sample must keep the
        requirement plus half a step (certifying the half steps beside it).
        """
        P = np.asarray(pts, dtype=float).reshape(-1, 2)
        contact = np.asarray(contact, dtype=bool)
        E = len(P) - 1
        if E <= 0:
            return np.ones(0, dtype=bool)
        a, b = P[:-1], P[1:]
        L = np.hypot(*(b - a).T)
        res = self.res
        n = np.maximum(np.ceil(L / res).astype(np.int64), 1)  # coarse intervals per edge (<= 1 cell)
        cnt = n + 1
        seg = np.repeat(np.arange(E), cnt)
        off = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        t = (np.arange(seg.size) - off[seg]) / n[seg]
        d = self._distance_cells(self._grid(a[seg] + t[:, None] * (b - a)[seg]), np.full(seg.size, (radius + res) / res + 1.0))
        # intervals (every coarse sample but each edge's last starts one)
        start = np.ones(seg.size, dtype=bool)
        start[off + n] = False
        iv = np.nonzero(start)[0]
        sv = seg[iv]
        s0, s1 = t[iv] * L[sv], t[iv + 1] * L[sv]
        in_zone = (contact[:-1][sv] & (s1 <= contact_zone)) | (contact[1:][sv] & (s0 >= L[sv] - contact_zone))
        need = (radius - np.where(in_zone, res, 0.0)) / res  # cells
        ell = (s1 - s0) / res
        ok = np.ones(E, dtype=bool)
        weak = np.nonzero(0.5 * (d[iv] + d[iv + 1] - ell) < need)[0]
        if weak.size == 0:
            return ok
        # fine samples in the uncertified intervals (both ends included)
        m = np.maximum(np.ceil(ell[weak] / (self.step / res)).astype(np.int64), 1)
        fseg = np.repeat(np.arange(weak.size), m + 1)
        foff = np.concatenate([[0], np.cumsum(m + 1)[:-1]])
        ft = (np.arange(fseg.size) - foff[fseg]) / m[fseg]
        w = weak[fseg]
        sf = s0[w] + ft * (s1[w] - s0[w])
        e = sv[w]
        pf = a[e] + (sf / np.maximum(L[e], 1e-12))[:, None] * (b - a)[e]
        fneed = need[w] + 0.5 * ell[w] / m[fseg]
        df = self._distance_cells(self._grid(pf), fneed)
        bad = e[df < fneed]
        ok[bad] = False
        return ok
