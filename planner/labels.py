"""The batched label-setting search behind :func:`planner.search.search_pareto` (length under a threshold) and
:func:`planner.search.search_bottleneck` (min-max uncertainty, the failure diagnosis).

Labels are ``(node, length, bottleneck, covariance)`` states kept in growable arrays; each node holds
up to ``max_labels`` of them in fixed slots. Labels are expanded in batches, vectorised over all the
batch's edges: the prefix of each length-sorted CSR row a label can afford under the uncertainty bound
(one ``searchsorted``), propagation, contact update, dominance against the node's labels (trace
pre-filter, then the PSD test), exact dominance between one batch's candidates, kill of dominated
labels, slot insertion and eviction. What each mode orders by and what its result proves is stated in
:func:`planner.search.search_pareto` and :func:`planner.search.search_bottleneck`.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from planner.cache import Progress
from planner.outcome import SearchOutcome, empty_outcome
from planner.uncertainty import contact_update, max_eig, psd_leq

_ISO = np.array([1.0, 0.0, 1.0])
_STATS: dict = {}
_AHEAD = 0.1  # bottleneck search: a popped label emits its edges up to (1 + _AHEAD) x the bucket's upper bound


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



class _BucketQueue:
    """Open labels of the bottleneck search by uncertainty bucket, as numpy arrays (no per-label heap entries).

    ``push`` files labels under their bucket index with their in-bucket order key ``f``; ``pop`` takes, from the
    lowest non-empty bucket, the entries in ``f`` order while ``f`` is within ``band`` of the bucket's smallest entry
    or fewer than ``min_batch`` live labels were taken, and returns the live ones. Entries of labels that died since
    they were queued count for the band (as the first entry of a heap does) and are dropped when taken, so a batch is
    exactly what popping a heap of ``(bucket, f, ...)`` entries would give.
    """

    def __init__(self, band: float, min_batch: int) -> None:
        self.band = band
        self.min_batch = min_batch
        self.parts: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.levels: list[int] = []  # heap of the bucket indices in ``parts``

    def __bool__(self) -> bool:
        return bool(self.levels)

    def push(self, level: np.ndarray, f: np.ndarray, ids: np.ndarray) -> None:
        if ids.size == 0:
            return
        # one stable sort by bucket, then a slice per bucket (the order inside a bucket's part does not matter to pop)
        o = np.argsort(level, kind="stable")
        ls, ids, f = level[o], ids[o], f[o]
        cut = (np.flatnonzero(ls[1:] != ls[:-1]) + 1).tolist()
        for a, b in zip([0] + cut, cut + [ls.size]):
            lv = int(ls[a])
            part = self.parts.get(lv)
            if part is None:
                part = self.parts[lv] = []
                heapq.heappush(self.levels, lv)
            part.append((ids[a:b], f[a:b]))

    def pop(self, alive: np.ndarray) -> tuple[int, np.ndarray]:
        """(bucket index, sorted live label ids) of the next batch; empty when only dead entries were taken."""
        lv = self.levels[0]
        part = self.parts[lv]
        ids = np.concatenate([x[0] for x in part]) if len(part) > 1 else part[0][0]
        f = np.concatenate([x[1] for x in part]) if len(part) > 1 else part[0][1]
        live = alive[ids]
        cut = float(f.min()) + self.band
        take = f <= cut
        if int(np.count_nonzero(take & live)) < self.min_batch:
            fl = f[live]
            if fl.size <= self.min_batch:
                take[:] = True
            else:
                take = f <= max(cut, float(np.partition(fl, self.min_batch - 1)[self.min_batch - 1]))
        if take.all():
            del self.parts[lv]
            heapq.heappop(self.levels)
            return lv, np.unique(ids[live])
        self.parts[lv] = [(ids[~take], f[~take])]
        return lv, np.unique(ids[take & live])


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


def label_search(graph, start_cov, threshold, q_per_m, contact_sigma, max_labels, mode, use_heuristic, cov_tol, key_tol, rel_tol,
                  band: float = 0.0, progress: Progress | None = None, bucket: float = 1.0e-3, directed: bool = True) -> SearchOutcome:
    """Batched label-setting search (see :func:`search_pareto` and :func:`search_bottleneck`).

    ``mode == "length"``: A* on length under ``threshold``; ``mode == "bottleneck"``: min-max
    uncertainty, labels processed in buckets of ``bucket`` m (``directed``: in weighted-A* order inside a bucket,
    stopping at the first goal label created in the current bucket; else each bucket flooded breadth-first and the
    search stops when a goal label is popped). Rows of the CSR are sorted by edge length, so the edges a label can take under a bound on the uncertainty are a
    prefix of its row (found by one ``searchsorted``); a label keeps the position of its first edge
    not yet expanded (``nxt``).
    """
    indptr, indices, lengths = graph.indptr, graph.indices, graph.lengths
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
    md = np.minimum(dist, np.asarray(graph.next_bounce, dtype=float))
    md[goal] = 0.0

    def prefix_end(nodes_: np.ndarray, budget: np.ndarray) -> np.ndarray:
        # CSR position after the last edge of each node's row shorter than budget (m)
        return np.searchsorted(rowkey, nodes_ * W + np.clip(budget, -0.5, W - 0.5), side="left")

    stream = mode != "length"  # bottleneck order: labels stream their rows in uncertainty order
    K = int(max_labels)
    slot_id = np.full((M, K), -1, dtype=np.int64)
    slot_key = np.full((M, K), np.inf)  # the label's key: g (length search) or the bucket index of bn (bottleneck)
    slot_cov = np.zeros((M, K, 3))
    flat_cov = slot_cov.reshape(M * K, 3)  # a view: slot (v, k) is row v * K + k
    slot_tr = np.full((M, K), np.inf)  # traces of the slot covariances (inf: empty)
    slot_lm = np.zeros((M, K))  # largest eigenvalues of the slot covariances
    lab = _Labels()
    lm0 = float(max(max_eig(start_cov), 0.0))
    u0 = math.sqrt(lm0)
    k0 = float(np.floor(u0 / bucket)) if stream else 0.0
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

    last = max(lengths.size - 1, 0)

    def push(ids: np.ndarray) -> None:
        if stream:
            # bottleneck priority: max(bottleneck, uncertainty at the end of the label's next edge); a goal label keeps
            # its bottleneck; a label whose row is exhausted leaves the queue
            nd = lab.node[ids]
            nx = lab.nxt[ids]
            isg = nd == goal
            sel = (nx < row_end[nd]) | isg
            if not sel.all():
                ids, nd, nx, isg = ids[sel], nd[sel], nx[sel], isg[sel]
            bn = lab.bn[ids]
            pr = np.maximum(bn, np.sqrt(np.maximum(lab.lm[ids] + q_per_m * lengths[np.minimum(nx, last)], 0.0))) if lengths.size else bn.copy()
            if isg.any():
                pr[isg] = bn[isg]
            fk = lab.g[ids] + _F_WEIGHT * h[nd] if directed else np.zeros(ids.size)
            queue.push(np.floor(pr / bk).astype(np.int64), fk, ids)
        else:
            fk = lab.g[ids] + h[lab.node[ids]]
            for f, lid in zip(fk.tolist(), ids.tolist()):
                heapq.heappush(heap, (f, lid))

    heap: list = []
    queue = _BucketQueue(_F_BAND if directed else math.inf, _MIN_BATCH)
    push(np.array([l0]))
    pending: list[np.ndarray] = []  # labels to queue before the next pop (bottleneck: the batch's rows' rest, new labels)
    while found < 0:
        if pending:
            push(np.concatenate(pending) if len(pending) > 1 else pending[0])
            pending = []
        if not (queue if stream else heap):
            break
        if stream:
            level, B = queue.pop(lab.alive)
            lim = (level + 1) * bk
        else:
            lim = heap[0][0] + band
            batch = []
            while heap and heap[0][0] <= lim:
                _, li = heapq.heappop(heap)
                if lab.alive[li]:
                    batch.append(li)
            B = np.array(batch, dtype=np.int64)
        if B.size == 0:
            continue
        batches += 1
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
            pending.append(B)  # the rest of their rows, later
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
            Ek = np.maximum(slot_key[nb], level)
            ktol = 0.0
        else:
            ck_, Ek, ktol = key, slot_key[nb], key_tol
        tr = (post[:, 0] + post[:, 2]) * grow + 2.0 * cov_tol
        kmask = (Ek <= ck_[:, None] + ktol) & (ST <= tr[:, None])
        r2, c2 = np.nonzero(kmask)
        sel = None  # candidates not dominated by a label at their node (None: all)
        if r2.size:
            acc = np.ones(nb.size, dtype=bool)
            dm = psd_leq(flat_cov[nb[r2] * K + c2], post[r2] * grow, cov_tol)
            acc[r2[dm]] = False
            if not acc.all():
                sel = np.nonzero(acc)[0]
                if sel.size == 0:
                    continue
        # exact dominance among this batch's candidates at the same node (sorted by node, then key); the surviving
        # candidates are gathered once, in that order, at the end
        o = np.lexsort((key, nb)) if sel is None else sel[np.lexsort((key[sel], nb[sel]))]
        nbo, cko, posto = nb[o], ck_[o], post[o]
        C = nbo.size
        pa, pb = [], []  # pairs (i, i + d), d = 1..4, at the same node: i may dominate i + d
        for d in range(1, min(5, C)):
            j = np.nonzero(nbo[d:] == nbo[:-d])[0]
            if j.size == 0:
                break
            pa.append(j)
            pb.append(j + d)
        if pa:
            ia, ib = np.concatenate(pa), np.concatenate(pb)
            dom = np.zeros(C, dtype=bool)
            dom[ib[(cko[ia] <= cko[ib] + ktol) & psd_leq(posto[ia], posto[ib], cov_tol)]] = True
            if dom.any():
                keep = ~dom
                o, nbo, cko, posto = o[keep], nbo[keep], cko[keep], posto[keep]
                C = nbo.size
        nb, ck_, post = nbo, cko, posto
        key, bnn, gn, pre, par, lmp = key[o], bnn[o], gn[o], pre[o], par[o], lmp[o]
        SI, ST, Ek = SI[o], ST[o], Ek[o]
        # remove existing labels the new ones dominate (exact)
        E = SI
        trp = post[:, 0] + post[:, 2]
        r_, c_ = np.nonzero((E >= 0) & (ck_[:, None] <= Ek) & (trp[:, None] <= ST))
        if r_.size:
            km = psd_leq(post[r_], flat_cov[nb[r_] * K + c_], 0.0)
            r_, c_ = r_[km], c_[km]
            lab.alive[E[r_, c_]] = False
            slot_id[nb[r_], c_] = -1
            slot_key[nb[r_], c_] = np.inf
            slot_tr[nb[r_], c_] = np.inf
        # insert into free slots, in key order per node
        first = np.empty(C, dtype=bool)  # first candidate of each node's run
        first[0] = True
        np.not_equal(nb[1:], nb[:-1], out=first[1:])
        gidx = np.cumsum(first) - 1
        fpos = np.nonzero(first)[0]
        rank = np.arange(C) - fpos[gidx]
        un = nb[fpos]
        vU = slot_id[un] >= 0
        nfree = K - vU.sum(axis=1)
        take = rank < nfree[gidx]
        new_ids = []

        def put(sel: np.ndarray, slots: np.ndarray) -> None:
            v, ps, lms = nb[sel], post[sel], lmp[sel]
            ids = lab.add(v, gn[sel], bnn[sel], lms, ps, pre[sel], par[sel], indptr[v])
            slot_id[v, slots] = ids
            slot_key[v, slots] = ck_[sel]
            slot_cov[v, slots] = ps
            slot_tr[v, slots] = ps[:, 0] + ps[:, 2]
            slot_lm[v, slots] = lms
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
            pending.append(nid)
    if progress is not None:
        progress.update(f"{mode} search done: {expansions} labels expanded in {batches} batches")
    _STATS["batches"] = batches
    if found < 0:
        return empty_outcome(expansions, lab.n, evicted)
    return _outcome(lab, found, expansions, evicted)

