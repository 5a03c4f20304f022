"""Exact clearance of plan edges from the raw occupancy grid (the final check behind the ESDF edge checks).

The roadmap's edge checks (:mod:`planner.collision`) run on the bilinear interpolant of the ESDF,
whose zero level is a smoothed sub-cell fit of the obstacle boundary. Near a staircase or a
protruding pixel corner the interpolated field can exceed the true distance to the occupied cell
squares by more than ``edge_clearance`` (it grows with the cell size), so an edge accepted on the
field may pass closer than the robot radius to an occupied square. :class:`RawClearance` decides
exactly, on the raw grid, whether every point of a segment keeps a required distance from every
occupied square (cells beyond the map edge count as occupied):

* the segment is sampled every ``step`` metres; the distance to the squares is 1-Lipschitz, so a
  sample at distance ``>= need + step / 2`` certifies the half steps on both sides;
* a sample is certified cheaply when the exact Euclidean distance transform of the occupied cell
  centres, at its cell, minus ``sqrt(2)`` cells (the offsets of the point in its cell and of a
  square's nearest point from its centre) is at least that;
* the others get the exact distance to the occupied squares near them (a kd-tree of the occupied
  cell centres; every square within ``need + step / 2`` has its centre within that plus
  ``sqrt(2) / 2`` cells).

Grid coordinates are used throughout, so a rotated map origin is handled.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.maps import OccupancyMap
from graphbounce.core.types import FloatArray

_HALF_DIAG = 0.5 * math.sqrt(2.0)
_K = 16  # occupied centres fetched per uncertified sample (more are looked up when all 16 are in range)


class RawClearance:
    """Distances (m) from points to the occupied squares of ``occ`` (unknown cells are obstacles, like the ESDF's default).

    Args:
        occ: the occupancy map.
        step_cells: sampling step along segments (cells).
    """

    def __init__(self, occ: OccupancyMap, step_cells: float = 0.1) -> None:
        from scipy import ndimage
        from scipy.spatial import cKDTree  # lazy: see Roadmap.__post_init__

        self.map = occ
        self.res = float(occ.resolution)
        self.step = float(step_cells) * self.res
        obs = np.pad(occ.obstacle_mask(), 1, constant_values=True)  # a ring of "outside" cells
        self._edt = ndimage.distance_transform_edt(~obs)  # cells, to the nearest occupied centre
        ii, jj = np.nonzero(obs)
        self._centres = np.stack([jj - 0.5, ii - 0.5], axis=-1).astype(float)  # grid (col, row) of the centres
        self._tree = cKDTree(self._centres)

    def _grid(self, pts: FloatArray) -> np.ndarray:
        return np.asarray(self.map.world_to_grid(np.asarray(pts, dtype=float).reshape(-1, 2)), dtype=float)

    def _lower_bound(self, uv: np.ndarray) -> np.ndarray:
        """(M,) cells: a lower bound of the distance to the occupied squares from the EDT at the point's cell."""
        h, w = self._edt.shape
        col = np.clip(np.floor(uv[:, 0]).astype(np.int64) + 1, 0, w - 1)
        row = np.clip(np.floor(uv[:, 1]).astype(np.int64) + 1, 0, h - 1)
        return np.maximum(self._edt[row, col] - math.sqrt(2.0), 0.0)

    def _square_dist(self, p: np.ndarray, idx: np.ndarray) -> np.ndarray:
        c = self._centres[idx]
        dx = np.maximum(np.abs(p[0] - c[:, 0]) - 0.5, 0.0)
        dy = np.maximum(np.abs(p[1] - c[:, 1]) - 0.5, 0.0)
        return np.hypot(dx, dy)

    def points_clear(self, pts: FloatArray, need: FloatArray) -> np.ndarray:
        """(M,) bool: the distance (m) of each point (M, 2) to the occupied squares is at least ``need`` (M,) (m);
        False off the map."""
        uv = self._grid(pts)
        need_c = np.broadcast_to(np.asarray(need, dtype=float), (len(uv),)) / self.res
        h, w = self._edt.shape
        on_map = (uv[:, 0] >= 0.0) & (uv[:, 0] <= w - 2.0) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= h - 2.0)
        ok = on_map & (self._lower_bound(uv) >= need_c)
        todo = np.nonzero(on_map & ~ok)[0]
        if todo.size == 0:
            return ok
        # every square closer than need has its centre within need + sqrt(2)/2 cells
        bound = need_c[todo] + _HALF_DIAG + 1e-9
        dist, idx = self._tree.query(uv[todo], k=_K, distance_upper_bound=float(bound.max()))
        hit = dist <= bound[:, None]
        c = self._centres[np.where(hit, idx, 0)]
        dx = np.maximum(np.abs(uv[todo, None, 0] - c[..., 0]) - 0.5, 0.0)
        dy = np.maximum(np.abs(uv[todo, None, 1] - c[..., 1]) - 0.5, 0.0)
        sq = np.where(hit, np.hypot(dx, dy), np.inf).min(axis=1)
        ok[todo] = sq >= need_c[todo]
        full = np.nonzero(hit[:, -1] & ok[todo])[0]  # K centres in the ball: there may be more
        for k in full:
            i = todo[k]
            near = np.asarray(self._tree.query_ball_point(uv[i], bound[k]), dtype=np.int64)
            ok[i] = bool(self._square_dist(uv[i], near).min() >= need_c[i])
        return ok

    def segment_clear(self, a: FloatArray, b: FloatArray, radius: float, contact_a: bool, contact_b: bool,
                      contact_zone: float) -> bool:
        """Whether the segment ``a -> b`` (map frame, m) keeps ``radius`` (m) from every occupied square, except within
        ``contact_zone`` (m) of an endpoint at contact (``contact_a``/``contact_b``), where it must keep
        ``radius - resolution`` (it touches the obstacle there, not penetrating it by more than a cell)."""
        a = np.asarray(a, dtype=float).reshape(2)
        b = np.asarray(b, dtype=float).reshape(2)
        L = float(np.hypot(*(b - a)))
        n = max(int(math.ceil(L / self.step)), 1)
        t = np.arange(n + 1) / n
        s = t * L
        need = np.full(t.size, float(radius))
        near = np.zeros(t.size, dtype=bool)
        if contact_a:
            near |= s < contact_zone + 0.5 * self.step
        if contact_b:
            near |= (L - s) < contact_zone + 0.5 * self.step
        need[near] -= self.res
        need += 0.5 * L / n  # certifies the half steps on both sides of each sample
        return bool(self.points_clear(a + t[:, None] * (b - a), need).all())
