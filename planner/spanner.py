"""The free-node spanner of the roadmap's edge set (``RoadmapConfig.spanner_eps``).

An edge ``a -> c`` is dropped when a kept two-edge path ``a -> b -> c`` through a *free* sample ``b``
is at most ``1 + eps`` times as long. Through a free sample nothing is updated and the process noise
is isotropic, so that path has exactly the covariance of a straight edge of its length: every roadmap
path has a replacement through the same bounces at most ``1 + eps`` times as long.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.cache import Progress
from planner.collision import FREE

if TYPE_CHECKING:
    from planner.roadmap import Roadmap

_DENSE_IDS_MAX = 4096  # up to this many samples the spanner looks edges up in an N x N int32 table (<= 64 MiB)


def spanner_keep(rm: Roadmap, eps: float, progress: Progress | None = None, buckets: int = 48) -> np.ndarray:
    """Mask of the CSR edges kept by the (1 + eps) free-node spanner (see :class:`RoadmapConfig`).

    Edge ``a -> c`` is dropped when ``a -> b -> c`` through a free sample ``b`` is at most
    ``(1 + eps)`` times as long and both of its edges are kept. Edges are decided in
    increasing-length buckets and witnesses must come from strictly shorter, already decided
    buckets, so every dropped edge has a kept two-edge replacement (no compounding).
    """
    n = rm.n
    E = rm.n_edges
    if E == 0:
        return np.zeros(0, dtype=bool)
    L = rm.lengths
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(rm.indptr)) * n + rm.indices  # sorted (CSR order)
    rdst = np.repeat(np.arange(n, dtype=np.int64), np.diff(rm.rindptr))
    rid = np.searchsorted(keys, rm.rindices * n + rdst)  # forward id of every reverse entry
    tri_ac, tri_ab, tri_bc = [], [], []
    free = np.nonzero(rm.kinds == FREE)[0]
    dense = None
    if n <= _DENSE_IDS_MAX:  # edge ids in an N x N int32 table: a gather instead of a binary search
        dense = np.full((n, n), -1, dtype=np.int32)
        dense.reshape(-1)[keys] = np.arange(E, dtype=np.int32)
    for k, b in enumerate(free.tolist()):
        r0, r1 = int(rm.rindptr[b]), int(rm.rindptr[b + 1])
        o0, o1 = int(rm.indptr[b]), int(rm.indptr[b + 1])
        if r0 == r1 or o0 == o1:
            continue
        na, nc = r1 - r0, o1 - o0
        aa = np.repeat(rm.rindices[r0:r1], nc)
        cc = np.tile(rm.indices[o0:o1], na)
        tot = np.repeat(rm.rlengths[r0:r1], nc) + np.tile(L[o0:o1], na)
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
