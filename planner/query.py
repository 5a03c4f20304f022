"""The query graph: a roadmap with one query's start and goal attached, as CSR edge arrays.

The **goal side** of a query (the edges into the goal and the exact roadmap distance of every node to
it, one scipy Dijkstra on the reversed roadmap) depends on the goal alone, since the start has no
incoming edge; :func:`goal_side` keeps it on the roadmap for the most recent goals, so a replan to the
same goal (new start, new covariance) only checks the start's edges. The distance is the searches'
A* heuristic, marks the nodes that cannot reach the goal, and its predecessors give the plain
shortest path without a search.

Every graph the searches take (:mod:`planner.search`, :mod:`planner.labels`) has this interface:
``points (M, 2)``, ``is_bounce (M,)``, ``normals (M, 2)``, ``start``, ``goal``, the forward CSR
``indptr, indices, lengths`` with every row sorted by length, ``next_bounce (M,)`` (distance to
the next bounce sample along at least one edge, m), ``heuristic()`` and ``neighbours(i)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.roadmap import BOUNCE, Roadmap


@dataclass
class GoalSide:
    """What a query needs of its goal alone, kept for replans to the same goal (new start, new covariance).

    Attributes:
        indptr, indices, lengths: forward CSR of the N + 2 query nodes with the roadmap edges and the
            edges into the goal (index N + 1); rows N (start) and N + 1 (goal) empty.
        dist, next: exact roadmap distance (m) of every node to the goal and the next node on a
            shortest path (one scipy Dijkstra on the reversed roadmap; -9999: none).
        hits: queries that used it.
    """

    indptr: np.ndarray
    indices: np.ndarray
    lengths: np.ndarray
    dist: np.ndarray
    next: np.ndarray
    hits: int = 0


_GOAL_SIDES_MAX = 4  # goals kept per roadmap object (Roadmap.goal_sides)


def goal_side(rm: Roadmap, goal_xy: np.ndarray, goal_base: float) -> GoalSide:
    """The :class:`GoalSide` of a goal on a roadmap, from the roadmap's small per-goal memo (``_GOAL_SIDES_MAX``
    most recent goals) or computed: the goal's edges, its rows sorted by length, the reverse Dijkstra."""
    from scipy.sparse import csr_matrix  # lazy: see Roadmap.__post_init__
    from scipy.sparse.csgraph import dijkstra

    memo = rm.goal_sides
    key = (float(goal_xy[0]), float(goal_xy[1]), float(goal_base))
    hit = memo.get(key)
    if hit is not None:
        memo.move_to_end(key)
        return hit
    n = rm.n
    m = n + 2
    gi, gl = rm.edges_to_point(goal_xy, goal_base)
    gi, gl = gi.astype(np.int64), gl.astype(float)
    goal = n + 1
    indptr, indices, lengths = augment_csr(rm.indptr, rm.indices, rm.lengths, m, gi, np.full(gi.size, goal), gl)
    sort_rows(indptr, indices, lengths, gi)  # roadmap rows are length-sorted; fix those that got an edge
    rindptr, rindices, rlengths = augment_csr(rm.rindptr, rm.rindices, rm.rlengths, m, np.full(gi.size, goal), gi, gl)
    R = csr_matrix((rlengths, rindices, rindptr), shape=(m, m))
    dist, pred = dijkstra(R, directed=True, indices=goal, return_predecessors=True)
    side = GoalSide(indptr, indices, lengths, np.asarray(dist, dtype=float), np.asarray(pred, dtype=np.int64))
    memo[key] = side
    while len(memo) > _GOAL_SIDES_MAX:
        memo.popitem(last=False)
    return side



@dataclass
class QueryGraph:
    """A roadmap plus one query's start (index N) and goal (index N + 1), as CSR edge arrays.

    Attributes:
        roadmap: the shared roadmap (all its edges precomputed).
        start_xy, goal_xy: map-frame points (m).
        start_base, goal_base: cone-threshold bases (m) of the endpoints (their ESDF, capped at the clearance).
        indptr, indices, lengths: forward CSR of the N + 2 nodes (edges out of each node, m; rows sorted by length).
        goal_cached: the goal side (goal edges, distances to the goal) came from an earlier query to the same goal.
    """

    roadmap: Roadmap
    start_xy: np.ndarray
    goal_xy: np.ndarray
    start_base: float
    goal_base: float
    points: np.ndarray = field(init=False)
    is_bounce: np.ndarray = field(init=False)
    normals: np.ndarray = field(init=False)
    start: int = field(init=False)
    goal: int = field(init=False)
    _euclidean: bool = field(init=False, default=False, repr=False)

    def __post_init__(self) -> None:
        rm = self.roadmap
        n = rm.n
        self.start, self.goal = n, n + 1
        self.points = np.vstack([rm.points.reshape(-1, 2), self.start_xy[None], self.goal_xy[None]])
        self.is_bounce = np.concatenate([rm.kinds == BOUNCE, [False, False]])
        self.normals = np.vstack([rm.normals.reshape(-1, 2), np.zeros((2, 2))])
        side = goal_side(rm, self.goal_xy, self.goal_base)
        self.goal_cached = side.hits > 0
        side.hits += 1
        si, sl = rm.edges_from_point(self.start_xy, self.start_base, None)
        d_sg = float(np.hypot(*(self.goal_xy - self.start_xy)))
        clear = rm.config.edge_clearance
        direct = d_sg <= rm.config.search_range and bool(
            rm.segments_free(self.start_xy, self.goal_xy[None], self.start_base, np.array([self.goal_base]))[0]
            and rm.raw_clear(self.start_xy, self.goal_xy[None], self.start_base < clear, np.array([self.goal_base < clear]))[0]
        ) if d_sg > 1e-9 else True
        if direct:
            si = np.append(si, self.goal)
            sl = np.append(sl, max(d_sg, 1e-12))  # csgraph ignores zero weights
        si, sl = si.astype(np.int64), sl.astype(float)
        o = np.lexsort((si, sl))  # the start row, length-sorted like every other
        si, sl = si[o], sl[o]
        # forward CSR: the goal side's (roadmap + node -> goal; rows N, N + 1 empty and last) + the start row
        gp = side.indptr
        self.indptr = gp.copy()
        self.indptr[n + 1:] += si.size
        self.indices = np.concatenate([side.indices, si])
        self.lengths = np.concatenate([side.lengths, sl])
        # distances to the goal: the goal side's (the start has no incoming edge) + the start's own
        self._dist = side.dist.copy()
        self._next = side.next.copy()
        if si.size:
            via = sl + side.dist[si]
            k = int(np.argmin(via))
            if math.isfinite(via[k]):
                self._dist[self.start] = float(via[k])
                self._next[self.start] = int(si[k])
        # distance (m) to the next bounce sample along at least one edge (no covariance update before it)
        nbd = rm.next_bounce_distance()
        via = sl + np.where(self.is_bounce[si], 0.0, np.concatenate([nbd, [np.inf, np.inf]])[si]) if si.size else np.zeros(0)
        self.next_bounce = np.concatenate([nbd, [float(via.min()) if via.size else np.inf, 0.0]])

    def use_euclidean_heuristic(self) -> None:
        """Order the searches by the Euclidean distance to the goal instead of the roadmap distance (kept after
        :meth:`drop_edges`); reachability (an infinite roadmap distance) is kept."""
        self._euclidean = True
        self._dist = np.where(np.isfinite(self._dist), np.hypot(*(self.points - self.goal_xy[None]).T), np.inf)

    def drop_edges(self, edges: list[tuple[int, int]]) -> None:
        """Remove the directed edges ``(u, v)`` from this query's CSR (e.g. edges failing the raw-grid check) and
        recompute the exact distances to the goal on what is left (one scipy Dijkstra on the reversed graph).
        ``next_bounce`` is kept: distances only grow when edges go, so it stays a lower bound."""
        from scipy.sparse import csr_matrix  # lazy: see Roadmap.__post_init__
        from scipy.sparse.csgraph import dijkstra

        m = len(self.indptr) - 1
        rid = np.repeat(np.arange(m, dtype=np.int64), np.diff(self.indptr))
        gone = np.zeros(rid.size, dtype=bool)
        for u, v in edges:
            a, b = int(self.indptr[u]), int(self.indptr[u + 1])
            gone[a:b] |= self.indices[a:b] == v
        keep = ~gone
        self.indices = self.indices[keep]
        self.lengths = self.lengths[keep]
        self.indptr = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(np.bincount(rid[keep], minlength=m), out=self.indptr[1:])
        R = csr_matrix((self.lengths, self.indices, self.indptr), shape=(m, m)).T.tocsr()
        dist, pred = dijkstra(R, directed=True, indices=self.goal, return_predecessors=True)
        self._dist = np.asarray(dist, dtype=float)
        self._next = np.asarray(pred, dtype=np.int64)
        if self._euclidean:
            self.use_euclidean_heuristic()

    def neighbours(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Valid edges out of node ``i``: (target indices, lengths in m)."""
        a, b = int(self.indptr[i]), int(self.indptr[i + 1])
        return self.indices[a:b], self.lengths[a:b]

    def heuristic(self) -> np.ndarray:
        """(M,) exact shortest roadmap distance (m) from every node to the goal (+inf: goal unreachable).

        Any path under an uncertainty threshold is a roadmap path, so it is an admissible and
        consistent A* heuristic, and tighter than any grid or Euclidean bound. Computed once per goal
        (:func:`goal_side`); the start only adds its own value.
        """
        return self._dist

    def shortest_nodes(self) -> list[int] | None:
        """Nodes of a shortest roadmap path start -> goal (no uncertainty constraint), or None."""
        h = self.heuristic()
        if not math.isfinite(h[self.start]):
            return None
        nodes = [self.start]
        while nodes[-1] != self.goal:
            nodes.append(int(self._next[nodes[-1]]))
        return nodes



def augment_csr(indptr: np.ndarray, indices: np.ndarray, lengths: np.ndarray, m: int, xs: np.ndarray, xd: np.ndarray,
                 xl: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR over ``m`` nodes: the base CSR rows (first ``len(indptr) - 1`` nodes) plus extra edges ``xs -> xd``."""
    n = len(indptr) - 1
    deg = np.zeros(m, np.int64)
    deg[:n] = np.diff(indptr)
    xc = np.bincount(xs, minlength=m).astype(np.int64)
    ptr = np.zeros(m + 1, np.int64)
    np.cumsum(deg + xc, out=ptr[1:])
    ind = np.empty(int(ptr[-1]), np.int64)
    ln = np.empty(int(ptr[-1]))
    E = indices.size
    if E:
        pos = np.arange(E) + np.repeat(ptr[:n] - indptr[:n], np.diff(indptr))
        ind[pos] = indices
        ln[pos] = lengths
    if xs.size:
        o = np.argsort(xs, kind="stable")
        xs, xd, xl = xs[o], xd[o], xl[o]
        k = np.arange(xs.size) - np.searchsorted(xs, xs)
        xpos = ptr[xs] + deg[xs] + k
        ind[xpos] = xd
        ln[xpos] = xl
    return ptr, ind, ln


def sort_rows(indptr: np.ndarray, indices: np.ndarray, lengths: np.ndarray, rows: np.ndarray | None = None) -> None:
    """Sort the entries of CSR ``rows`` (all rows when None) by length, in place (ties by target)."""
    if rows is None:
        rid = np.repeat(np.arange(len(indptr) - 1, dtype=np.int64), np.diff(indptr))
        o = np.lexsort((indices, lengths, rid))
        indices[:] = indices[o]
        lengths[:] = lengths[o]
        return
    rows = np.unique(np.asarray(rows, dtype=np.int64))
    deg = indptr[rows + 1] - indptr[rows]
    tot = int(deg.sum())
    if tot == 0:
        return
    pos = np.repeat(indptr[rows] - (np.cumsum(deg) - deg), deg) + np.arange(tot)
    rid = np.repeat(np.arange(rows.size), deg)
    o = np.lexsort((indices[pos], lengths[pos], rid))
    indices[pos] = indices[pos[o]]
    lengths[pos] = lengths[pos[o]]


