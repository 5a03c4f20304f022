"""Collision-free paths for the scripted tours: Dijkstra on a coarse grid over the ESDF, then shortcutting.

Only the scenario scripts use this (the teleoperated tours drive on ground truth); the bounce
planner lives in ``planner/``.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from graphbounce.core.esdf import ESDF
from graphbounce.errors import ConfigError


class GridPlanner:
    """Shortest paths with at least ``clearance`` metres of ESDF, on a grid of ``cell`` metres.

    Edge costs are length times ``1 + penalty * max(0, soft - d) / soft`` so paths keep away from
    walls where there is room.
    """

    def __init__(self, esdf: ESDF, clearance: float = 0.25, cell: float = 0.1, soft: float = 0.6, penalty: float = 2.0) -> None:
        self.esdf = esdf
        self.clearance = clearance
        x0, y0, x1, y1 = esdf.map.bounds()
        self.cell = cell
        self.nx = max(int((x1 - x0) / cell), 1)
        self.ny = max(int((y1 - y0) / cell), 1)
        xs = x0 + (np.arange(self.nx) + 0.5) * cell
        ys = y0 + (np.arange(self.ny) + 0.5) * cell
        gx, gy = np.meshgrid(xs, ys)
        self.xy = np.stack([gx.ravel(), gy.ravel()], axis=-1)
        self.d = esdf.value(self.xy)
        free = self.d >= clearance
        self.free = free
        n = self.xy.shape[0]
        idx = np.arange(n).reshape(self.ny, self.nx)
        rows, cols, wts = [], [], []
        pen = 1.0 + penalty * np.clip(soft - self.d, 0.0, None) / soft
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = idx[max(0, -di) : self.ny - max(0, di), max(0, -dj) : self.nx - max(0, dj)]
            b = idx[max(0, di) : self.ny - max(0, -di) + (0 if di >= 0 else 0), max(0, dj) : self.nx - max(0, -dj)]
            a = a.ravel()
            b = b.ravel()
            ok = free[a] & free[b]
            length = cell * float(np.hypot(di, dj))
            w = length * 0.5 * (pen[a[ok]] + pen[b[ok]])
            rows += [a[ok], b[ok]]
            cols += [b[ok], a[ok]]
            wts += [w, w]
        self.graph = sparse.csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def node(self, p: np.ndarray) -> int:
        """Nearest free grid node to map-frame point ``p`` (m)."""
        d2 = np.sum((self.xy - np.asarray(p)[None, :]) ** 2, axis=1)
        d2[~self.free] = np.inf
        return int(np.argmin(d2))

    def reachable(self, p: np.ndarray) -> np.ndarray:
        """Boolean mask of grid nodes reachable from ``p``."""
        dist, _ = self._tree(self.node(p))
        return np.isfinite(dist)

    def _tree(self, src: int) -> tuple[np.ndarray, np.ndarray]:
        if src not in self._cache:
            dist, pred = csgraph.dijkstra(self.graph, directed=False, indices=src, return_predecessors=True)
            self._cache[src] = (dist, pred)
        return self._cache[src]

    def segment_clear(self, a: np.ndarray, b: np.ndarray, margin: float) -> bool:
        """True if the ESDF along the straight segment a-b stays >= ``margin`` (m)."""
        n = max(int(np.hypot(*(b - a)) / (0.5 * self.esdf.map.resolution)) + 2, 2)
        s = np.linspace(0.0, 1.0, n)[:, None]
        return bool(np.all(self.esdf.value(a[None, :] * (1 - s) + b[None, :] * s) >= margin))

    def path(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """Waypoints from ``a`` to ``b`` (both included), shortcut where the straight line keeps ``clearance``.

        Raises:
            ConfigError: if ``b`` cannot be reached from ``a``.
        """
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        margin = 0.8 * self.clearance
        if self.segment_clear(a, b, margin):
            return [a, b]
        sa, sb = self.node(a), self.node(b)
        dist, pred = self._tree(sa)
        if not np.isfinite(dist[sb]):
            raise ConfigError(f"tour: no path with {self.clearance} m clearance from {np.round(a, 2)} to {np.round(b, 2)} in {self.esdf.map.source}")
        chain = [sb]
        while chain[-1] != sa:
            chain.append(int(pred[chain[-1]]))
        pts = [a] + [self.xy[i] for i in reversed(chain)] + [b]
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.segment_clear(pts[i], pts[j], margin):
                j -= 1
            out.append(pts[j])
            i = j
        return out
