"""Searches on the collision roadmap under an uncertainty threshold (Sec. IV-B, Alg. 1).

The odometry process noise is isotropic (``OdometryNoise.position_cov`` is a multiple of I), so
``q_per_m`` is a scalar variance per metre and ``lmax(P + q L I) = lmax(P) + q L``: edges too long
to stay under the threshold are cut before any matrix work.

Graphs have the interface stated in :mod:`planner.query` (a :class:`~planner.query.QueryGraph`: a
:class:`~planner.roadmap.Roadmap` with one query's start and goal). Along an edge of length ``L`` the covariance grows by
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

The Pareto search is A* with the exact roadmap distance to the goal (:meth:`~planner.query.QueryGraph.heuristic`,
computed once per goal and kept for replans, :func:`~planner.query.goal_side`); both label searches
(:mod:`planner.labels`) expand their labels in batches, vectorised over all the batch's edges; the batch width and the
epsilon-dominance bound are stated in :func:`search_pareto` and :func:`search_bottleneck`.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from planner.cache import Progress
from planner.labels import label_search
from planner.outcome import SearchOutcome, empty_outcome
from planner.query import QueryGraph
from planner.uncertainty import contact_update, max_eig

_ISO = np.array([1.0, 0.0, 1.0])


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
        return empty_outcome(expansions, updates)
    nodes = [goal]
    while nodes[-1] != s:
        nodes.append(int(parent[nodes[-1]]))
    nodes.reverse()
    idx = np.array(nodes)
    cp, cq = pre_cov[idx], cov[idx]
    return SearchOutcome(True, nodes, cp, cq, float(g[goal]), float(np.sqrt(max_eig(cp).max())), expansions, updates)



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
    return label_search(graph, np.asarray(start_cov, float), threshold, q_per_m, contact_sigma, max_labels, "length", use_heuristic,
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
    return label_search(graph, np.asarray(start_cov, float), math.inf, q_per_m, contact_sigma, max_labels, "bottleneck", True,
                         cov_tol, 0.0, rel_tol, 0.0, progress, bucket=band, directed=directed)


def shortest_outcome(graph: QueryGraph, start_cov: np.ndarray, q_per_m: float, contact_sigma: float) -> SearchOutcome:
    """Plain shortest roadmap path (scipy Dijkstra on the reverse graph) with its predicted covariances."""
    nodes = graph.shortest_nodes()
    if nodes is None:
        return empty_outcome(0, 0)
    idx = np.asarray(nodes, dtype=np.int64)
    steps = np.hypot(*np.diff(graph.points[idx], axis=0).T)
    pre = np.zeros((idx.size, 3))
    post = np.zeros((idx.size, 3))
    pre[0] = post[0] = np.asarray(start_cov, float)
    for k in range(1, idx.size):
        pre[k] = post[k - 1] + q_per_m * steps[k - 1] * _ISO
        post[k] = contact_update(pre[k], graph.normals[idx[k]], contact_sigma) if graph.is_bounce[idx[k]] else pre[k]
    return SearchOutcome(True, nodes, pre, post, float(steps.sum()), float(np.sqrt(max_eig(pre).max())), idx.size, idx.size)
