"""Searches on the collision roadmap under an uncertainty threshold (Sec. IV-B, Alg. 1).

The odometry process noise is isotropic (``OdometryNoise.position_cov`` is a multiple of I), so
``q_per_m`` is a scalar variance per metre and ``lmax(P + q L I) = lmax(P) + q L``: edges too long
to stay under the threshold are cut before any matrix work.

Graphs expose ``points (M, 2)``, ``is_bounce (M,)``, ``normals (M, 2)``, ``start``, ``goal`` and
``neighbours(i) -> (indices, lengths)``; :class:`QueryGraph` wraps a :class:`~planner.roadmap.Roadmap`
with one query's start and goal. Along an edge of length ``L`` the covariance grows by
``Q(L, L / v)``; the edge is pruned when the uncertainty at its end (its maximum, see
:mod:`planner.uncertainty`) reaches the threshold; at a bounce node the contact update follows.

* :func:`search_alg1` -- the paper's Alg. 1: best-first on path length (A* with the Euclidean
  heuristic) keeping one covariance per node (the one of its current parent). A node reached
  first by a short, uncertain path is closed with that uncertainty, which can hide a longer but
  more certain way through it.
* :func:`search_pareto` -- label-setting search keeping, per node, up to ``max_labels``
  non-dominated ``(length, covariance)`` labels (dominance: shorter or equal and smaller or equal
  covariance in the PSD order, which propagation and the contact update both preserve, so it is
  exact apart from the label bound and the optional 3 % epsilon). Popped in order of length +
  heuristic, the first goal label is the shortest feasible path on the roadmap (when no label
  was evicted and ``rel_tol = 0``).
* :func:`search_bottleneck` -- the same labels ordered by the largest pre-update uncertainty
  along the path: the smallest threshold for which a path exists (any threshold above it works).
  Rows are length-sorted, so each label streams its edges in increasing end uncertainty and no
  edge is looked at before its uncertainty bucket comes; inside a bucket the labels go in
  weighted-A* order and the search stops at the first goal label of the current bucket.

The Pareto search is A* with the exact roadmap distance to the goal (:meth:`QueryGraph.heuristic`,
computed once per goal and kept for replans, :func:`goal_side`); both label searches expand their
labels in batches, vectorised over all the batch's edges; the batch width and the
epsilon-dominance bound are stated in :func:`search_pareto` and :func:`search_bottleneck`.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from planner.cache import Progress
from planner.roadmap import BOUNCE, Roadmap
from planner.uncertainty import contact_update, max_eig, psd_leq

_ISO = np.array([1.0, 0.0, 1.0])
_STATS: dict = {}
_AHEAD = 0.1  # bottleneck search: a popped label emits its edges up to (1 + _AHEAD) x the bucket's upper bound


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


_GOAL_SIDES_MAX = 4  # goals kept per roadmap object


def goal_side(rm: Roadmap, goal_xy: np.ndarray, goal_base: float) -> GoalSide:
    """The :class:`GoalSide` of a goal on a roadmap, from the roadmap's small per-goal memo (``_GOAL_SIDES_MAX``
    most recent goals) or computed: the goal's edges, its rows sorted by length, the reverse Dijkstra."""
    from collections import OrderedDict

    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    memo = rm.__dict__.setdefault("_goal_sides", OrderedDict())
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
    indptr, indices, lengths = _augment_csr(rm.indptr, rm.indices, rm.lengths, m, gi, np.full(gi.size, goal), gl)
    _sort_rows(indptr, indices, lengths, gi)  # roadmap rows are length-sorted; fix those that got an edge
    rindptr, rindices, rlengths = _augment_csr(rm.rindptr, rm.rindices, rm.rlengths, m, np.full(gi.size, goal), gi, gl)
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
        lower_bound: unused (kept for compatibility; the heuristic is the exact roadmap distance).
        indptr, indices, lengths: forward CSR of the N + 2 nodes (edges out of each node, m; rows sorted by length).
        goal_cached: the goal side (goal edges, distances to the goal) came from an earlier query to the same goal.
    """

    roadmap: Roadmap
    start_xy: np.ndarray
    goal_xy: np.ndarray
    start_base: float
    goal_base: float
    lower_bound: object = None
    points: np.ndarray = field(init=False)
    is_bounce: np.ndarray = field(init=False)
    normals: np.ndarray = field(init=False)
    start: int = field(init=False)
    goal: int = field(init=False)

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
        direct = d_sg <= rm.config.search_range and bool(
            rm.segments_free(self.start_xy, self.goal_xy[None], self.start_base, np.array([self.goal_base]))[0]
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


def _augment_csr(indptr: np.ndarray, indices: np.ndarray, lengths: np.ndarray, m: int, xs: np.ndarray, xd: np.ndarray,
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


def _sort_rows(indptr: np.ndarray, indices: np.ndarray, lengths: np.ndarray, rows: np.ndarray | None = None) -> None:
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


def _csr_of(graph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward CSR of a graph with length-sorted rows: its own arrays, or built from ``neighbours(i)`` (small test graphs)."""
    if hasattr(graph, "indptr"):
        return graph.indptr, graph.indices, graph.lengths
    M = len(graph.points)
    rows = [graph.neighbours(i) for i in range(M)]
    ptr = np.zeros(M + 1, np.int64)
    np.cumsum([len(r[0]) for r in rows], out=ptr[1:])
    ind = np.concatenate([np.asarray(r[0], np.int64) for r in rows]) if M else np.zeros(0, np.int64)
    ln = np.concatenate([np.asarray(r[1], float) for r in rows]) if M else np.zeros(0)
    _sort_rows(ptr, ind, ln)
    return ptr, ind, ln


@dataclass
class SearchOutcome:
    """Raw result of a search.

    Attributes:
        found: whether the goal was reached.
        nodes: node indices from start to goal.
        cov_pre: (K, 3) covariance vectors on arrival at each node, before any contact update (m^2).
        cov_post: (K, 3) after the update (equal to ``cov_pre`` at non-bounce nodes).
        length: path length (m).
        bottleneck: largest pre-update uncertainty along the path (m), including the start.
        expansions: popped nodes/labels.
        labels: labels created (Pareto/bottleneck) or node updates (Alg. 1).
        evicted: labels dropped because a node's label set was full (0 means the search was exact).
    """

    found: bool
    nodes: list[int]
    cov_pre: np.ndarray
    cov_post: np.ndarray
    length: float
    bottleneck: float
    expansions: int
    labels: int
    evicted: int = 0


def _empty(expansions: int, labels: int, evicted: int = 0) -> SearchOutcome:
    return SearchOutcome(False, [], np.zeros((0, 3)), np.zeros((0, 3)), math.inf, math.inf, expansions, labels, evicted)


def _edge_step(cov: np.ndarray, nb: np.ndarray, L: np.ndarray, graph, q_per_m: float, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pre = cov[None, :] + (q_per_m * L)[:, None] * _ISO[None, :]
    u_pre = np.sqrt(np.maximum(max_eig(pre), 0.0))
    post = pre.copy()
    b = graph.is_bounce[nb]
    if b.any():
        post[b] = contact_update(pre[b], graph.normals[nb[b]], sigma)
    return pre, u_pre, post


def search_alg1(graph, start_cov: np.ndarray, threshold: float, q_per_m: float, contact_sigma: float, use_heuristic: bool = True) -> SearchOutcome:
    """Alg. 1 of the paper (best-first on length, one covariance per node).

    Args:
        graph: a :class:`QueryGraph` (or any graph with the same interface).
        start_cov: (3,) start covariance vector (m^2).
        threshold: uncertainty threshold (m); an edge whose end uncertainty is >= it is pruned.
        q_per_m: isotropic position variance added per metre (m^2/m) at the planning speed.
        contact_sigma: contact-distance sigma (m) of the update.
        use_heuristic: A* ordering with the Euclidean distance to the goal (else Dijkstra).

    Returns:
        The :class:`SearchOutcome`.
    """
    M = len(graph.points)
    s, goal = graph.start, graph.goal
    h = graph.heuristic() if use_heuristic else np.zeros(M)
    g = np.full(M, np.inf)
    cov = np.zeros((M, 3))
    pre_cov = np.zeros((M, 3))
    parent = np.full(M, -1, dtype=np.int64)
    state = np.zeros(M, dtype=np.int8)  # 0 new, 1 open, 2 expanded
    g[s] = 0.0
    cov[s] = start_cov
    pre_cov[s] = start_cov
    state[s] = 1
    heap = [(h[s], 0.0, s)]
    expansions = updates = 0
    while heap:
        _, gi, i = heapq.heappop(heap)
        if state[i] == 2 or gi > g[i]:
            continue
        state[i] = 2
        expansions += 1
        if i == goal:
            break
        nb, L = graph.neighbours(i)
        if nb.size == 0:
            continue
        keep = state[nb] != 2
        if threshold < math.inf:  # isotropic Q: lmax grows by exactly qL along an edge
            keep &= L < (threshold * threshold - float(max_eig(cov[i]))) / q_per_m * (1.0 + 1e-9) + 1e-12
        nb, L = nb[keep], L[keep]
        pre, u_pre, post = _edge_step(cov[i], nb, L, graph, q_per_m, contact_sigma)
        gn = gi + L
        upd = (u_pre < threshold) & ((state[nb] == 0) | (gn < g[nb]))
        if not upd.any():
            continue
        j = nb[upd]
        g[j] = gn[upd]
        cov[j] = post[upd]
        pre_cov[j] = pre[upd]
        parent[j] = i
        state[j] = 1
        updates += int(j.size)
        for jj, gj in zip(j.tolist(), gn[upd].tolist()):
            heapq.heappush(heap, (gj + h[jj], gj, jj))
    if state[goal] != 2:
        return _empty(expansions, updates)
    nodes = [goal]
    while nodes[-1] != s:
        nodes.append(int(parent[nodes[-1]]))
    nodes.reverse()
    idx = np.array(nodes)
    cp, cq = pre_cov[idx], cov[idx]
    return SearchOutcome(True, nodes, cp, cq, float(g[goal]), float(np.sqrt(max_eig(cp).max())), expansions, updates)


class _Labels:
    """Growable label storage. ``bn``: largest pre-update uncertainty along the label's path (m), the
    bottleneck search's key (the length search's key is ``g``); ``lm``: largest eigenvalue of ``cov``
    (m^2), computed once at creation; ``nxt``: CSR position of the next edge of its length-sorted row
    not yet expanded."""

    _FIELDS = ("node", "g", "bn", "lm", "cov", "pre", "parent", "nxt", "alive")

    def __init__(self, cap: int = 1024) -> None:
        self.node = np.zeros(cap, dtype=np.int64)
        self.g = np.zeros(cap)
        self.bn = np.zeros(cap)
        self.lm = np.zeros(cap)
        self.cov = np.zeros((cap, 3))
        self.pre = np.zeros((cap, 3))
        self.parent = np.zeros(cap, dtype=np.int64)
        self.nxt = np.zeros(cap, dtype=np.int64)
        self.alive = np.zeros(cap, dtype=bool)
        self.n = 0

    def add(self, node, g, bn, lm, cov, pre, parent, nxt) -> np.ndarray:
        k = len(node)
        while self.n + k > len(self.g):
            cap = 2 * len(self.g)
            for name in self._FIELDS:
                old = getattr(self, name)
                new = np.zeros((cap,) + old.shape[1:], dtype=old.dtype)
                new[: self.n] = old[: self.n]
                setattr(self, name, new)
        ids = np.arange(self.n, self.n + k)
        self.node[ids] = node
        self.g[ids] = g
        self.bn[ids] = bn
        self.lm[ids] = lm
        self.cov[ids] = cov
        self.pre[ids] = pre
        self.parent[ids] = parent
        self.nxt[ids] = nxt
        self.alive[ids] = True
        self.n += k
        return ids


def _outcome(lab: _Labels, found: int, expansions: int, evicted: int) -> SearchOutcome:
    """The path of goal label ``found`` (parent chain) as a :class:`SearchOutcome`."""
    chain = [found]
    while lab.parent[chain[-1]] >= 0:
        chain.append(int(lab.parent[chain[-1]]))
    chain.reverse()
    ids = np.array(chain)
    cp = lab.pre[ids]
    return SearchOutcome(True, [int(x) for x in lab.node[ids]], cp.copy(), lab.cov[ids].copy(), float(lab.g[found]),
                         float(np.sqrt(max_eig(cp).max())), expansions, lab.n, evicted)


# bottleneck search, order inside an uncertainty bucket: weighted A* on g + _F_WEIGHT * d_goal, batches of
# every label within _F_BAND m of the smallest value but at least _MIN_BATCH labels (the bucket's own labels only)
_F_WEIGHT = 2.0
_F_BAND = 3.0
_MIN_BATCH = 64


def _label_search(graph, start_cov, threshold, q_per_m, contact_sigma, max_labels, mode, use_heuristic, cov_tol, key_tol, rel_tol,
                  band: float = 0.0, progress: Progress | None = None, bucket: float = 1.0e-3, directed: bool = True) -> SearchOutcome:
    """Batched label-setting search (see :func:`search_pareto` and :func:`search_bottleneck`).

    ``mode == "length"``: A* on length under ``threshold``; ``mode == "bottleneck"``: min-max
    uncertainty, labels processed in buckets of ``bucket`` m (``directed``: in weighted-A* order inside a bucket,
    stopping at the first goal label created in the current bucket; else each bucket flooded breadth-first and the
    search stops when a goal label is popped). Rows of the CSR are sorted by edge length, so the edges a label can take under a bound on the uncertainty are a
    prefix of its row (found by one ``searchsorted``); a label keeps the position of its first edge
    not yet expanded (``nxt``).
    """
    indptr, indices, lengths = _csr_of(graph)
    M = len(indptr) - 1
    s, goal = graph.start, graph.goal
    dist = np.asarray(graph.heuristic(), dtype=float)
    reach = np.isfinite(dist)  # nodes from which the goal can be reached at all
    h = dist if use_heuristic else np.zeros(M)
    h = np.where(reach, h, np.inf)
    is_b = np.asarray(graph.is_bounce, dtype=bool)
    normals = np.asarray(graph.normals, dtype=float)
    # global sort key of the length-sorted rows: row * W + length (W above every length)
    W = float(lengths.max()) + 1.0 if lengths.size else 1.0
    rowkey = np.repeat(np.arange(M, dtype=float) * W, np.diff(indptr)) + lengths
    row_end = indptr[1:]
    # lower bound (m) on the distance driven before the next contact update or the goal: a candidate whose
    # covariance cannot get there under the threshold is dropped (length search)
    nbd = getattr(graph, "next_bounce", None)
    md = np.minimum(dist, np.asarray(nbd, dtype=float)) if nbd is not None else np.zeros(M)
    md[goal] = 0.0

    def prefix_end(nodes_: np.ndarray, budget: np.ndarray) -> np.ndarray:
        # CSR position after the last edge of each node's row shorter than budget (m)
        return np.searchsorted(rowkey, nodes_ * W + np.clip(budget, -0.5, W - 0.5), side="left")

    stream = mode != "length"  # bottleneck order: labels stream their rows in uncertainty order
    K = int(max_labels)
    slot_id = np.full((M, K), -1, dtype=np.int64)
    slot_key = np.full((M, K), np.inf)  # the label's key (bn or g), gathered per candidate
    slot_cov = np.zeros((M, K, 3))
    slot_tr = np.full((M, K), np.inf)  # traces of the slot covariances (inf: empty)
    slot_lm = np.zeros((M, K))  # largest eigenvalues of the slot covariances
    lab = _Labels()
    lm0 = float(max(max_eig(start_cov), 0.0))
    u0 = math.sqrt(lm0)
    k0 = u0 if stream else 0.0
    (l0,) = lab.add(np.array([s]), np.array([0.0]), np.array([u0]), np.array([lm0]), start_cov[None], start_cov[None], np.array([-1]),
                    indptr[[s]])
    slot_id[s, 0], slot_key[s, 0], slot_cov[s, 0] = l0, k0, start_cov
    slot_tr[s, 0] = start_cov[0] + start_cov[2]
    slot_lm[s, 0] = lm0
    expansions = evicted = batches = 0
    found = -1
    cols = np.arange(K)[None, :]
    grow = 1.0 + rel_tol
    thr = float(threshold)
    bk = bucket  # bucket width (m) of the bottleneck search

    def next_prio(ids: np.ndarray) -> np.ndarray:
        # bottleneck priority of a label: max(its bottleneck, uncertainty at the end of its next edge)
        nx = lab.nxt[ids]
        has = nx < row_end[lab.node[ids]]
        L = lengths[np.minimum(nx, max(lengths.size - 1, 0))] if lengths.size else np.zeros(ids.size)
        p = np.maximum(lab.bn[ids], np.sqrt(np.maximum(lab.lm[ids] + q_per_m * L, 0.0)))
        return np.where(lab.node[ids] == goal, lab.bn[ids], np.where(has, p, np.inf))

    def push(ids: np.ndarray) -> None:
        if stream:
            pr = next_prio(ids)
            keep = np.isfinite(pr)
            ids, pr = ids[keep], pr[keep]
            fk = lab.g[ids] + _F_WEIGHT * h[lab.node[ids]] if directed else np.zeros(ids.size)
            for p_, f_, lid in zip(pr.tolist(), fk.tolist(), ids.tolist()):
                heapq.heappush(heap, (math.floor(p_ / bk), f_, p_, lid))
        else:
            fk = lab.g[ids] + h[lab.node[ids]]
            for f, lid in zip(fk.tolist(), ids.tolist()):
                heapq.heappush(heap, (f, lid))

    heap: list = []
    push(np.array([l0]))
    while heap and found < 0:
        if stream:
            level = heap[0][0]
            lim = (level + 1) * bk
            fcut = heap[0][1] + _F_BAND if directed else math.inf
            batch = []
            while heap and heap[0][0] == level and (heap[0][1] <= fcut or len(batch) < _MIN_BATCH):
                li = heapq.heappop(heap)[3]
                if lab.alive[li]:
                    batch.append(li)
        else:
            lim = heap[0][0] + band
            batch = []
            while heap and heap[0][0] <= lim:
                _, li = heapq.heappop(heap)
                if lab.alive[li]:
                    batch.append(li)
        if not batch:
            continue
        batches += 1
        B = np.unique(np.array(batch, dtype=np.int64)) if stream else np.array(batch, dtype=np.int64)
        nodes = lab.node[B]
        at_goal = nodes == goal
        if at_goal.any():
            gb = B[at_goal]
            found = int(gb[np.lexsort((lab.g[gb], lab.bn[gb] if stream else lab.g[gb]))[0]])
            expansions += int(gb.size)
            break
        expansions += int(B.size)
        if progress is not None:
            progress.update(f"{'bottleneck' if stream else 'length'} search: {expansions} labels expanded, {lab.n} created, bound {lim:.3f} m")
        lam_b = lab.lm[B]
        if stream:
            cap2 = (lim * (1.0 + _AHEAD)) ** 2  # emit a little ahead: fewer pops, level-aware keys below
        else:
            cap2 = thr * thr if math.isfinite(thr) else math.inf
        lo = lab.nxt[B] if stream else indptr[nodes]
        hi = prefix_end(nodes, (cap2 - lam_b) / q_per_m) if math.isfinite(cap2) else row_end[nodes]
        hi = np.maximum(hi, lo)
        lab.nxt[B] = hi
        if stream:
            push(B)  # the rest of their rows, later
        deg = hi - lo
        tot = int(deg.sum())
        if tot == 0:
            continue
        rep = np.repeat(np.arange(B.size), deg)
        pos = np.repeat(lo - (np.cumsum(deg) - deg), deg) + np.arange(tot)
        L = lengths[pos]
        nb = indices[pos]
        par = B[rep]
        pre = lab.cov[par] + (q_per_m * L)[:, None] * _ISO[None, :]
        u_pre = np.sqrt(np.maximum(lam_b[rep] + q_per_m * L, 0.0))  # isotropic Q: lmax(P + qL I) = lmax(P) + qL
        ok = (nb != s) & reach[nb]
        if not stream and math.isfinite(thr):
            ok &= u_pre < thr
        if not ok.all():
            idx = np.nonzero(ok)[0]
            if idx.size == 0:
                continue
            nb, L, pre, u_pre, par = nb[idx], L[idx], pre[idx], u_pre[idx], par[idx]
        post = pre.copy()
        b = is_b[nb]
        if b.any():
            post[b] = contact_update(pre[b], normals[nb[b]], contact_sigma)
        lmp = max_eig(post)
        if not stream and math.isfinite(thr):
            live = lmp + q_per_m * md[nb] < thr * thr
            if not live.all():
                idx = np.nonzero(live)[0]
                if idx.size == 0:
                    continue
                nb, L, pre, post, u_pre, par, lmp = nb[idx], L[idx], pre[idx], post[idx], u_pre[idx], par[idx], lmp[idx]
        gn = lab.g[par] + L
        bnn = np.maximum(lab.bn[par], u_pre)
        key = bnn if stream else gn
        # epsilon-dominance by the labels already at the node (trace pre-filter: P' <= cP implies tr P' <= c tr P)
        SI = slot_id[nb]  # (C, K) gathered once, carried through the filters below
        ST = slot_tr[nb]
        if stream:
            # level-aware keys: every label still to come has a bottleneck >= this bucket, so keys are
            # compared as bucket indices raised to the current one (cov-only dominance inside a bucket)
            ck_ = np.floor(key / bk)
            Ek = np.maximum(np.floor(slot_key[nb] / bk), level)
            ktol = 0.0
        else:
            ck_, Ek, ktol = key, slot_key[nb], key_tol
        tr = (post[:, 0] + post[:, 2]) * grow + 2.0 * cov_tol
        kmask = (Ek <= ck_[:, None] + ktol) & (ST <= tr[:, None])
        rows = np.nonzero(kmask.any(axis=1))[0]
        if rows.size:
            acc = np.ones(nb.size, dtype=bool)
            km = kmask[rows]
            r2, c2 = np.nonzero(km)
            dm = psd_leq(slot_cov[nb[rows[r2]], c2], post[rows[r2]] * grow, cov_tol)
            acc[rows[r2[dm]]] = False
            if not acc.all():
                idx = np.nonzero(acc)[0]
                if idx.size == 0:
                    continue
                nb, key, bnn, gn, pre, post, par, ck_, lmp = nb[idx], key[idx], bnn[idx], gn[idx], pre[idx], post[idx], par[idx], ck_[idx], lmp[idx]
                SI, ST, Ek = SI[idx], ST[idx], Ek[idx]
        # exact dominance among this batch's candidates at the same node (sorted by node, then key)
        o = np.lexsort((key, nb))
        nb, key, bnn, gn, pre, post, par, ck_, lmp = nb[o], key[o], bnn[o], gn[o], pre[o], post[o], par[o], ck_[o], lmp[o]
        SI, ST, Ek = SI[o], ST[o], Ek[o]
        C = nb.size
        dom = np.zeros(C, dtype=bool)
        for d in range(1, min(5, C)):
            same = nb[d:] == nb[:-d]
            if not same.any():
                break
            dom[d:] |= same & (ck_[:-d] <= ck_[d:] + ktol) & psd_leq(post[:-d], post[d:], cov_tol)
        if dom.any():
            idx = np.nonzero(~dom)[0]
            nb, key, bnn, gn, pre, post, par, ck_, lmp = nb[idx], key[idx], bnn[idx], gn[idx], pre[idx], post[idx], par[idx], ck_[idx], lmp[idx]
            SI, ST, Ek = SI[idx], ST[idx], Ek[idx]
            C = nb.size
        # remove existing labels the new ones dominate (exact)
        E = SI
        trp = post[:, 0] + post[:, 2]
        r_, c_ = np.nonzero((E >= 0) & (ck_[:, None] <= Ek) & (trp[:, None] <= ST))
        if r_.size:
            km = psd_leq(post[r_], slot_cov[nb[r_], c_], 0.0)
            r_, c_ = r_[km], c_[km]
            lab.alive[E[r_, c_]] = False
            slot_id[nb[r_], c_] = -1
            slot_key[nb[r_], c_] = np.inf
            slot_tr[nb[r_], c_] = np.inf
        # insert into free slots, in key order per node
        first = np.r_[True, nb[1:] != nb[:-1]]
        gidx = np.cumsum(first) - 1
        fpos = np.nonzero(first)[0]
        rank = np.arange(C) - fpos[gidx]
        un = nb[fpos]
        vU = slot_id[un] >= 0
        nfree = K - vU.sum(axis=1)
        take = rank < nfree[gidx]
        new_ids = []

        def put(sel: np.ndarray, slots: np.ndarray) -> None:
            ids = lab.add(nb[sel], gn[sel], bnn[sel], lmp[sel], post[sel], pre[sel], par[sel], indptr[nb[sel]])
            slot_id[nb[sel], slots] = ids
            slot_key[nb[sel], slots] = key[sel]
            slot_cov[nb[sel], slots] = post[sel]
            slot_tr[nb[sel], slots] = post[sel, 0] + post[sel, 2]
            slot_lm[nb[sel], slots] = lmp[sel]
            new_ids.append(ids)

        if take.any():
            free_order = np.argsort(vU, axis=1, kind="stable")
            ti = np.nonzero(take)[0]
            put(ti, free_order[gidx[ti], rank[ti]])
        over = np.nonzero(~take & (rank == nfree[gidx]))[0]
        evicted += int(C - take.sum())
        if over.size:
            # bounded label sets: the best remaining candidate may replace the label with the largest
            # key unless that one holds the node's smallest uncertainty; it must beat it on key or on uncertainty
            on = nb[over]
            ue = slot_lm[on]
            ke = slot_key[on]
            r_ = np.arange(over.size)
            if stream:
                # bottleneck order (keys of a bucket are equal for the dominance): the candidate replaces the most
                # similar label of the set when it is less uncertain, which keeps the set diverse in direction
                dv = slot_cov[on] - post[over][:, None, :]
                victim = np.argmin(dv[..., 0] ** 2 + 2.0 * dv[..., 1] ** 2 + dv[..., 2] ** 2, axis=1)
                win = lmp[over] < ue[r_, victim]
            else:
                best_u = np.argmin(ue, axis=1)
                km = np.where(cols == best_u[:, None], -np.inf, ke) if K > 1 else ke
                victim = np.argmax(km, axis=1)
                win = (key[over] < ke[r_, victim]) | (lmp[over] < ue.min(axis=1))
            if win.any():
                wi = over[win]
                vs = victim[win]
                lab.alive[slot_id[nb[wi], vs]] = False
                put(wi, vs)
        if new_ids:
            nid = np.concatenate(new_ids)
            if stream and directed:
                # reached the goal inside this bucket: every bucket below is exhausted, so no path is more than
                # one bucket better (up to the label bound and epsilon)
                gl = nid[(lab.node[nid] == goal) & (lab.bn[nid] < lim)]
                if gl.size:
                    found = int(gl[np.lexsort((lab.g[gl], lab.bn[gl]))[0]])
                    break
            push(nid)
    if progress is not None:
        progress.update(f"{mode} search done: {expansions} labels expanded in {batches} batches")
    _STATS["batches"] = batches
    if found < 0:
        return _empty(expansions, lab.n, evicted)
    return _outcome(lab, found, expansions, evicted)


def search_pareto(graph, start_cov: np.ndarray, threshold: float, q_per_m: float, contact_sigma: float,
                  max_labels: int = 16, use_heuristic: bool = True, cov_tol: float = 1e-6, key_tol: float = 1e-3,
                  rel_tol: float = 0.03, band: float = 0.0, progress: Progress | None = None) -> SearchOutcome:
    """Pareto label-setting search: shortest path under the threshold with non-dominated labels.

    Labels are expanded in batches: every open label whose ``length + heuristic`` is within
    ``band`` (m) of the smallest is expanded together (vectorised); ``band = 0`` is exact A* order.

    Epsilon-dominance (stated bound): a new label ``(g, P)`` at a node is dropped when a label
    ``(g', P')`` already there has ``g' <= g + key_tol`` and ``P' <= (1 + rel_tol) P + cov_tol I``
    (PSD order); candidates of one batch at the same node prune each other only by exact dominance
    (``rel_tol = 0``). Propagation ``P -> P + qL I`` and the contact update ``f`` are PSD-monotone
    and ``f((1 + e) P) <= (1 + e) f(P)``, so a dropped label's continuations are matched by the
    keeper's within the factor ``1 + rel_tol`` in covariance (``sqrt(1 + rel_tol)`` in uncertainty).
    Hence, with no evictions, the returned path is at most ``band + key_tol`` per pruning step
    longer than the shortest path whose uncertainty stays below ``threshold / sqrt(1 + rel_tol)^k``
    (``k`` prunings along it; ``k = 1`` typically). ``outcome.evicted > 0`` means the
    ``max_labels`` bound also dropped labels (no guarantee then).

    Args:
        graph, start_cov, threshold, q_per_m, contact_sigma, use_heuristic: as in :func:`search_alg1`;
            the heuristic is ``graph.heuristic()`` (exact roadmap distance to the goal for a
            :class:`QueryGraph`), nodes with an infinite value are never entered.
        max_labels: label-set bound per node.
        cov_tol: PSD-order tolerance (m^2).
        key_tol: length tolerance (m).
        rel_tol: relative covariance tolerance (0 gives exact dominance).
        band: batch width (m) of the expansion order.
        progress: optional stderr progress reporter.
    """
    return _label_search(graph, np.asarray(start_cov, float), threshold, q_per_m, contact_sigma, max_labels, "length", use_heuristic,
                         cov_tol, key_tol, rel_tol, band, progress)


def search_bottleneck(graph, start_cov: np.ndarray, q_per_m: float, contact_sigma: float, max_labels: int = 12,
                      cov_tol: float = 1e-6, rel_tol: float = 0.03, band: float = 1.0e-3,
                      progress: Progress | None = None, directed: bool = True) -> SearchOutcome:
    """Minimise the largest pre-update uncertainty along the path (no threshold).

    Labels are processed in buckets of their bottleneck (``floor(bn / width)``, in m of
    uncertainty), in increasing order. Each label streams its length-sorted edges in increasing end
    uncertainty: when its bucket comes, it expands only the edges whose end uncertainty is below the
    bucket's upper bound (times ``1 + _AHEAD``) and waits in the queue with the next one, so no edge
    is looked at before its uncertainty can matter and none twice. Inside a bucket keys are compared
    as bucket indices raised to the current one (every label still to come has a bottleneck at least
    that large), so only the covariance matters there.

    Inside a bucket the labels are expanded in weighted-A* order (``g + 2 d_goal``, ``d_goal`` the
    exact roadmap distance to the goal; batches of every label within 3 m of the smallest value, at
    least 64), and the search stops as soon as a goal label is created inside the current bucket.
    Every lower bucket is exhausted by then, so the order inside a bucket changes only how soon the
    goal is met, not what the result proves: the region behind the bottleneck is no longer flooded
    breadth-first before the goal label is popped (``directed=False``: the breadth-first order, for comparison).

    ``outcome.bottleneck`` is the largest pre-update uncertainty of a real path (any threshold
    strictly above it admits that path). It exceeds the exact roadmap minimum by at most one
    ``band`` and the epsilon-dominance of :func:`search_pareto` (no path stays below
    ``(bottleneck - band) / sqrt(1 + rel_tol)^k``, ``k`` prunings along it), when
    ``outcome.evicted == 0``; with ``band -> 0``, ``rel_tol = 0`` and no evictions it is exact.
    """
    return _label_search(graph, np.asarray(start_cov, float), math.inf, q_per_m, contact_sigma, max_labels, "bottleneck", True,
                         cov_tol, 0.0, rel_tol, 0.0, progress, bucket=band, directed=directed)


def shortest_outcome(graph: QueryGraph, start_cov: np.ndarray, q_per_m: float, contact_sigma: float) -> SearchOutcome:
    """Plain shortest roadmap path (scipy Dijkstra on the reverse graph) with its predicted covariances."""
    nodes = graph.shortest_nodes()
    if nodes is None:
        return _empty(0, 0)
    idx = np.asarray(nodes, dtype=np.int64)
    steps = np.hypot(*np.diff(graph.points[idx], axis=0).T)
    pre = np.zeros((idx.size, 3))
    post = np.zeros((idx.size, 3))
    pre[0] = post[0] = np.asarray(start_cov, float)
    for k in range(1, idx.size):
        pre[k] = post[k - 1] + q_per_m * steps[k - 1] * _ISO
        post[k] = contact_update(pre[k], graph.normals[idx[k]], contact_sigma) if graph.is_bounce[idx[k]] else pre[k]
    return SearchOutcome(True, nodes, pre, post, float(steps.sum()), float(np.sqrt(max_eig(pre).max())), idx.size, idx.size)
