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
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from planner.roadmap import BOUNCE, Roadmap
from planner.uncertainty import contact_update, max_eig, psd_leq

_ISO = np.array([1.0, 0.0, 1.0])


@dataclass
class QueryGraph:
    """A roadmap plus one query's start (index N) and goal (index N + 1).

    Attributes:
        roadmap: the shared roadmap (its edge cache is filled as the search goes).
        start_xy, goal_xy: map-frame points (m).
        start_base, goal_base: cone-threshold bases (m) of the endpoints (their ESDF, capped at the clearance).
        lower_bound: optional ``f(points) -> metres`` admissible remaining-length bound for the heuristic.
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
        gi, gl = rm.edges_to_point(self.goal_xy, self.goal_base)
        self._to_goal = np.full(n, np.nan)
        self._to_goal[gi] = gl
        si, sl = rm.edges_from_point(self.start_xy, self.start_base, None)
        d_sg = float(np.hypot(*(self.goal_xy - self.start_xy)))
        direct = d_sg <= rm.config.search_range and bool(
            rm.segments_free(self.start_xy, self.goal_xy[None], self.start_base, np.array([self.goal_base]))[0]
        ) if d_sg > 1e-9 else True
        if direct:
            si = np.append(si, self.goal)
            sl = np.append(sl, d_sg)
        self._start_adj = (si.astype(np.int64), sl.astype(float))
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def neighbours(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Valid edges out of node ``i``: (target indices, lengths in m)."""
        if i == self.start:
            return self._start_adj
        if i == self.goal:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        hit = self._cache.get(i)
        if hit is not None:
            return hit
        nb, L = self.roadmap.adjacency(i)
        gl = self._to_goal[i]
        if not math.isnan(gl):
            nb = np.append(nb, self.goal)
            L = np.append(L, gl)
        self._cache[i] = (nb, L)
        return nb, L

    def heuristic(self) -> np.ndarray:
        """(M,) lower bound (m) on every node's remaining path length to the goal.

        The Euclidean distance, or the larger of it and ``lower_bound(points)`` (e.g. the grid
        geodesic bound of :func:`planner.roadmap.geodesic_lower_bound`) when one is set; +inf
        marks nodes from which the goal cannot be reached.
        """
        h = np.hypot(*(self.points - self.goal_xy[None]).T)
        if self.lower_bound is not None:
            h = np.maximum(h, self.lower_bound(self.points))
            h[self.goal] = 0.0
        return h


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
    """Growable label storage."""

    def __init__(self, cap: int = 1024) -> None:
        self.node = np.zeros(cap, dtype=np.int64)
        self.g = np.zeros(cap)
        self.key = np.zeros(cap)
        self.cov = np.zeros((cap, 3))
        self.pre = np.zeros((cap, 3))
        self.parent = np.zeros(cap, dtype=np.int64)
        self.alive = np.zeros(cap, dtype=bool)
        self.n = 0

    def add(self, node, g, key, cov, pre, parent) -> np.ndarray:
        k = len(node)
        while self.n + k > len(self.g):
            cap = 2 * len(self.g)
            for name in ("node", "g", "key", "cov", "pre", "parent", "alive"):
                old = getattr(self, name)
                new = np.zeros((cap,) + old.shape[1:], dtype=old.dtype)
                new[: self.n] = old[: self.n]
                setattr(self, name, new)
        ids = np.arange(self.n, self.n + k)
        self.node[ids] = node
        self.g[ids] = g
        self.key[ids] = key
        self.cov[ids] = cov
        self.pre[ids] = pre
        self.parent[ids] = parent
        self.alive[ids] = True
        self.n += k
        return ids


def _label_search(graph, start_cov, threshold, q_per_m, contact_sigma, max_labels, mode, use_heuristic, cov_tol, key_tol, rel_tol) -> SearchOutcome:
    M = len(graph.points)
    s, goal = graph.start, graph.goal
    h = graph.heuristic() if (use_heuristic and mode == "length") else np.zeros(M)
    K = int(max_labels)
    # per-node label sets as fixed slots: id (-1 empty), key (inf empty), covariance
    slot_id = np.full((M, K), -1, dtype=np.int64)
    slot_key = np.full((M, K), np.inf)
    slot_cov = np.zeros((M, K, 3))
    lab = _Labels()
    u0 = float(np.sqrt(max(max_eig(start_cov), 0.0)))
    k0 = 0.0 if mode == "length" else u0
    (l0,) = lab.add(np.array([s]), np.array([0.0]), np.array([k0]), start_cov[None], start_cov[None], np.array([-1]))
    slot_id[s, 0], slot_key[s, 0], slot_cov[s, 0] = l0, k0, start_cov
    heap = [(float(k0 + h[s]), int(l0))]
    expansions = 0
    evicted = 0
    found = -1
    cols = np.arange(K)[None, :]
    while heap:
        _, li = heapq.heappop(heap)
        if not lab.alive[li]:
            continue
        i = int(lab.node[li])
        expansions += 1
        if i == goal:
            found = li
            break
        nb, L = graph.neighbours(i)
        if nb.size == 0:
            continue
        if threshold < math.inf:
            # Q is isotropic, so lmax(P + qL I) = lmax(P) + qL: cut infeasible edges before any matrix work
            reach = L < (threshold * threshold - float(max_eig(lab.cov[li]))) / q_per_m * (1.0 + 1e-9) + 1e-12
            if not reach.all():
                nb, L = nb[reach], L[reach]
                if nb.size == 0:
                    continue
        pre, u_pre, post = _edge_step(lab.cov[li], nb, L, graph, q_per_m, contact_sigma)
        ok = (u_pre < threshold) & (nb != s)
        if not ok.any():
            continue
        nb, L, pre, u_pre, post = nb[ok], L[ok], pre[ok], u_pre[ok], post[ok]
        gn = lab.g[li] + L
        key = gn if mode == "length" else np.maximum(lab.key[li], u_pre)
        Ek = slot_key[nb]  # (C, K)
        kmask = Ek <= key[:, None] + key_tol
        rows = np.nonzero(kmask.any(axis=1))[0]
        acc = np.ones(nb.size, dtype=bool)
        if rows.size:
            acc[rows] = ~(kmask[rows] & psd_leq(slot_cov[nb[rows]], post[rows, None, :] * (1.0 + rel_tol), cov_tol)).any(axis=1)
        if not acc.any():
            continue
        nb, key, gn, pre, post = nb[acc], key[acc], gn[acc], pre[acc], post[acc]
        E, Ek = slot_id[nb], Ek[acc]
        Ec = slot_cov[nb]
        valid = E >= 0
        # remove existing labels the new ones dominate
        kill = valid & (key[:, None] <= Ek) & psd_leq(post[:, None, :], Ec, 0.0)
        if kill.any():
            lab.alive[E[kill]] = False
            rows, cc = np.nonzero(kill)
            slot_id[nb[rows], cc] = -1
            slot_key[nb[rows], cc] = np.inf
            valid &= ~kill
        free_any = (~valid).any(axis=1)
        slot = np.argmax(~valid, axis=1)
        take = free_any.copy()
        full = np.nonzero(~free_any)[0]
        if full.size:
            # bounded label count: evict the label with the largest key unless it holds the
            # node's smallest uncertainty; the new label must beat it on key or on uncertainty
            ue = max_eig(Ec[full])
            ke = Ek[full]
            best_u = np.argmin(ue, axis=1)
            km = np.where(cols == best_u[:, None], -np.inf, ke) if K > 1 else ke
            victim = np.argmax(km, axis=1)
            r_ = np.arange(full.size)
            win = (key[full] < ke[r_, victim]) | (max_eig(post[full]) < ue.min(axis=1))
            lab.alive[E[full[win], victim[win]]] = False
            slot[full[win]] = victim[win]
            take[full[win]] = True
            evicted += int(full.size)
        if not take.any():
            continue
        tn = nb[take]
        ts = slot[take]
        ids = lab.add(tn, gn[take], key[take], post[take], pre[take], np.full(tn.size, li))
        slot_id[tn, ts] = ids
        slot_key[tn, ts] = key[take]
        slot_cov[tn, ts] = post[take]
        fk = key[take] + h[tn]
        for f, lid in zip(fk.tolist(), ids.tolist()):
            heapq.heappush(heap, (f, lid))
    if found < 0:
        return _empty(expansions, lab.n, evicted)
    chain = [found]
    while lab.parent[chain[-1]] >= 0:
        chain.append(int(lab.parent[chain[-1]]))
    chain.reverse()
    ids = np.array(chain)
    cp = lab.pre[ids]
    return SearchOutcome(True, [int(x) for x in lab.node[ids]], cp, lab.cov[ids], float(lab.g[found]),
                         float(np.sqrt(max_eig(cp).max())), expansions, lab.n, evicted)


def search_pareto(graph, start_cov: np.ndarray, threshold: float, q_per_m: float, contact_sigma: float,
                  max_labels: int = 16, use_heuristic: bool = True, cov_tol: float = 1e-6, key_tol: float = 1e-3,
                  rel_tol: float = 0.03) -> SearchOutcome:
    """Pareto label-setting search: shortest path under the threshold with non-dominated labels.

    Args:
        graph, start_cov, threshold, q_per_m, contact_sigma, use_heuristic: as in :func:`search_alg1`.
        max_labels: label-set bound per node.
        cov_tol: PSD-order tolerance (m^2): a label is dominated by one whose covariance is at most
            this much larger (epsilon-dominance, keeps near-duplicate labels out).
        key_tol: length tolerance (m) of the same epsilon-dominance.
        rel_tol: relative covariance tolerance: a new label is dropped when an existing one is no
            longer and has covariance <= (1 + rel_tol) times the new one (epsilon-dominance; the
            result is then optimal up to that factor in covariance). 0 gives exact dominance.
    """
    return _label_search(graph, np.asarray(start_cov, float), threshold, q_per_m, contact_sigma, max_labels, "length", use_heuristic,
                         cov_tol, key_tol, rel_tol)


def search_bottleneck(graph, start_cov: np.ndarray, q_per_m: float, contact_sigma: float, max_labels: int = 12,
                      cov_tol: float = 1e-6, key_tol: float = 1e-4, rel_tol: float = 0.03) -> SearchOutcome:
    """Minimise the largest pre-update uncertainty along the path (no threshold).

    ``outcome.bottleneck`` is then the smallest feasible threshold on this roadmap: any threshold
    strictly above it admits a path (exact when ``outcome.evicted == 0``, else an upper bound).
    """
    return _label_search(graph, np.asarray(start_cov, float), math.inf, q_per_m, contact_sigma, max_labels, "bottleneck", False,
                         cov_tol, key_tol, rel_tol)
