"""Covariance blocks of a chain-structured linear system in linear time (selected inversion).

The keyframe graph linearized is a chain: every factor touches at most two poses, and those are
consecutive keyframes (odometry betweens), plus any number of "border" variables shared by many
factors (the calibration vector ``C(0)``). Its information matrix ``H = sum_i A_i^T A_i`` is
block tridiagonal in the poses with a dense border. The joint covariance of one factor's keys
(two neighbouring poses and the border) comes from

* the block-tridiagonal factorization of the pose part ``H_xx`` (block LDL^T, ``D_i`` pivots) and
  its selected inverse ``S = H_xx^-1`` on the tridiagonal band (the Takahashi recurrences
  ``S_{i,i+1} = -D_i^-1 H_{i,i+1} S_{i+1,i+1}``, ``S_ii = D_i^-1 - S_{i,i+1} H_{i,i+1}^T D_i^-1``),
* ``Y = H_xx^-1 H_xc`` by the same factorization and the border's Schur complement
  ``Q_cc = (H_cc - H_xc^T Y)^-1``,
* ``Q_ii = S_ii + Y_i Q_cc Y_i^T``, ``Q_{i,i+1} = S_{i,i+1} + Y_i Q_cc Y_{i+1}^T``,
  ``Q_ic = -Y_i Q_cc``.

Cost O(n) in the number of poses, against one elimination of the whole graph per 3-key joint
marginal in ``gtsam.Marginals`` (O(n^2) for all factors). Pure numpy; the caller supplies the
whitened Jacobian blocks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class NotAChainError(ValueError):
    """The factors do not form a chain with a border (a factor on non-neighbouring chain keys)."""


class ChainCovariance:
    """Joint covariance blocks of ``H = sum_f A_f^T A_f`` for a chain with a border.

    Args:
        blocks: per factor its whitened Jacobian ``A_f`` (rows x sum of its keys' dims), columns
            in the order of ``keys_of[f]``.
        keys_of: per factor its keys.
        dims: dimension of every key.
        chain: the chain keys in chain order (each factor touches at most two, consecutive in
            this order); every other key is a border key.

    Raises:
        NotAChainError: a factor touches two chain keys that are not neighbours, or more than two
            (the structure this class needs; the caller falls back to a general method).
    """

    def __init__(self, blocks: Sequence[np.ndarray], keys_of: Sequence[Sequence[int]], dims: dict[int, int],
                 chain: Sequence[int]) -> None:
        pos = {k: i for i, k in enumerate(chain)}
        n = len(chain)
        d = {dims[k] for k in chain}
        if len(d) > 1:
            raise NotAChainError("chain keys must share one dimension")
        p = d.pop() if d else 0
        border = [k for k in dims if k not in pos]
        boff: dict[int, int] = {}
        m = 0
        for k in border:
            boff[k] = m
            m += dims[k]
        hd = np.zeros((n, p, p))
        ho = np.zeros((max(n - 1, 0), p, p))  # H_{i,i+1}
        hxc = np.zeros((n, p, m))
        hcc = np.zeros((m, m))
        # factors of one shape (rows, and per key: chain or which border key) are accumulated together
        groups: dict[tuple, tuple[list[np.ndarray], list[list[int]]]] = {}
        for a, ks in zip(blocks, keys_of):
            a = np.asarray(a, float)
            sig = (a.shape[0], tuple(-1 if k in pos else k for k in ks))
            if sig not in groups:
                if sum(k in pos for k in ks) > 2:
                    raise NotAChainError(f"factor on {sum(k in pos for k in ks)} chain keys: not a chain")
                groups[sig] = ([], [])
            grp = groups[sig]
            grp[0].append(a)
            grp[1].append([pos[k] for k in ks if k in pos])
        for (_, kinds), (mats, chain_pos) in groups.items():
            a = np.array(mats)  # (G, rows, cols)
            g = np.transpose(a, (0, 2, 1)) @ a  # (G, cols, cols)
            cp = np.array(chain_pos, dtype=np.int64).reshape(len(mats), -1)  # (G, chain keys)
            if cp.shape[1] == 2 and np.any(np.abs(cp[:, 0] - cp[:, 1]) != 1):
                bad = cp[np.abs(cp[:, 0] - cp[:, 1]) != 1][0]
                raise NotAChainError(f"factor on chain positions {bad.tolist()}: not a chain")
            cols: list[tuple[int, bool, int, int]] = []  # (chain column of cp, or border offset; is chain; col0; dim)
            c0, ci = 0, 0
            for k in kinds:
                if k == -1:
                    cols.append((ci, True, c0, p))
                    ci, c0 = ci + 1, c0 + p
                else:
                    cols.append((boff[k], False, c0, dims[k]))
                    c0 += dims[k]
            for u in cols:
                for v in cols:
                    blk = g[:, u[2] : u[2] + u[3], v[2] : v[2] + v[3]]
                    if u[1] and v[1]:
                        pu, pv = cp[:, u[0]], cp[:, v[0]]
                        if u[0] == v[0]:
                            np.add.at(hd, pu, blk)
                        else:
                            up = pv == pu + 1
                            np.add.at(ho, pu[up], blk[up])
                    elif u[1]:
                        np.add.at(hxc, (cp[:, u[0]], slice(None), slice(v[0], v[0] + v[3])), blk)
                    elif not v[1]:
                        hcc[u[0] : u[0] + u[3], v[0] : v[0] + v[3]] += blk.sum(axis=0)
        self._pos, self._boff, self._dims, self._p, self._m = pos, boff, dims, p, m
        # block LDL^T of H_xx: pivots D_i, their inverses; forward sweep of the border columns
        dinv = np.zeros((n, p, p))
        g = np.zeros((n, p, m))
        for i in range(n):
            di = hd[i].copy()
            gi = hxc[i].copy()
            if i > 0:
                t = ho[i - 1].T @ dinv[i - 1]
                di -= t @ ho[i - 1]
                gi -= t @ g[i - 1]
            dinv[i] = np.linalg.inv(di)
            g[i] = gi
        y = np.zeros((n, p, m))
        s_d = np.zeros((n, p, p))
        s_o = np.zeros((max(n - 1, 0), p, p))
        if n:
            y[n - 1] = dinv[n - 1] @ g[n - 1]
            s_d[n - 1] = dinv[n - 1]
        for i in range(n - 2, -1, -1):
            y[i] = dinv[i] @ (g[i] - ho[i] @ y[i + 1])
            s_o[i] = -dinv[i] @ ho[i] @ s_d[i + 1]
            s_d[i] = dinv[i] - s_o[i] @ ho[i].T @ dinv[i]
        qcc = np.linalg.inv(hcc - np.einsum("nij,nik->jk", hxc, y)) if m else np.zeros((0, 0))
        self._qcc = 0.5 * (qcc + qcc.T)
        self._y = y
        yq = y @ self._qcc  # (n, p, m)
        self._qd = s_d + yq @ np.transpose(y, (0, 2, 1))
        self._qo = s_o + yq[:-1] @ np.transpose(y[1:], (0, 2, 1)) if n > 1 else s_o
        self._qxc = -yq

    def _block(self, a: int, b: int) -> np.ndarray:
        pa, pb = self._pos.get(a), self._pos.get(b)
        if pa is not None and pb is not None:
            if pa == pb:
                return self._qd[pa]
            if pb == pa + 1:
                return self._qo[pa]
            if pa == pb + 1:
                return self._qo[pb].T
            raise KeyError(f"chain positions {pa}, {pb} are not neighbours: outside the computed band")
        if pa is not None:
            ob = self._boff[b]
            return self._qxc[pa][:, ob : ob + self._dims[b]]
        if pb is not None:
            return self._block(b, a).T
        oa, ob = self._boff[a], self._boff[b]
        return self._qcc[oa : oa + self._dims[a], ob : ob + self._dims[b]]

    def joint(self, keys: Sequence[int]) -> np.ndarray:
        """The joint covariance of ``keys`` (at most two chain keys, neighbours), blocks in that order."""
        off = [0]
        for k in keys:
            off.append(off[-1] + self._dims[k])
        out = np.empty((off[-1], off[-1]))
        for i, a in enumerate(keys):
            for j, b in enumerate(keys):
                out[off[i] : off[i + 1], off[j] : off[j + 1]] = self._block(a, b)
        return out
