"""Free-space analysis of an ESDF grid for the roadmap: level-set samples (contact surface, free-margin
contour, medial axis in narrow passages), their thinning, and a grid-geodesic lower bound on path lengths."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.types import FloatArray

if TYPE_CHECKING:
    from planner.roadmap import RoadmapConfig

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


def bounce_samples(esdf: ESDF, cfg: RoadmapConfig) -> tuple[np.ndarray, np.ndarray]:
    """Contact-surface samples (ESDF = 0, Newton-refined onto the bilinear field's zero) thinned to ``bounce_spacing``, with
    their unit outward normals (m, map frame); samples with an ambiguous normal (corners, medial axes) are dropped."""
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


def free_samples(esdf: ESDF, cfg: RoadmapConfig) -> np.ndarray:
    """Free samples (m, map frame): the ``free_margin`` contour thinned to ``free_spacing``, plus medial-axis samples where
    the passage is too narrow for that contour (``skeleton``)."""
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



_OCTILE_OVER_EUCLID = 1.0824  # max ratio of an 8-connected grid path length to the straight distance


def geodesic_lower_bound(esdf: ESDF, goal: FloatArray, coarsen: int = 4) -> Callable[[FloatArray], np.ndarray]:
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
