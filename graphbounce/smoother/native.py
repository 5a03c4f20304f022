"""Native linearizations of the online smoother's Python factors in full iSAM2, and their re-issue policy.

gtsam copies the whole ``Values`` into every Python ``CustomFactor`` callback, so iSAM2 relinearizing
the calibrated odometry factors and the one-pose free-space and contact factors itself would cost
O(keyframes) per factor. With the native mode of :class:`~graphbounce.smoother.online.OnlineSmoother`
iSAM2 holds instead:

- each calibrated odometry between as a ``LinearContainerFactor`` (linearized at the prediction when
  inserted, :meth:`KeyframeGraph.linear_between_factor`), its bookkeeping in :class:`LinearOdometry`;
- each free-space and contact factor as a ``LinearContainerFactor`` at its pose's value when
  inserted, its bookkeeping in :class:`LinearPython`.

:class:`NativeFactors` owns both and re-issues what is stale (:meth:`NativeFactors.refresh`):
removed from iSAM2 and added again linearized at the current estimate. The smoother calls it after
every contact (before each extra contact iteration and after the last) and every ``check_every``
keyframes; a linearization is stale when its linearization point moved by more than the thresholds
(odometry: relative pose ``tol_rel``, first heading ``tol_yaw``, calibration ``tol_calib``; free
space and contacts: pose ``tol``, m and rad). The calibration variable is never relinearized by
iSAM2 (every factor on it is linear in it, :func:`update`).

Staleness (the trade-off of checking every ``check_every`` keyframes). Between two checks a factor
keeps its last linearization, so the native mode is not iSAM2 relinearizing the Python factors: a
factor's Jacobian and error are those of a point up to the thresholds away, or further when the
estimate drifts between two checks without a contact. For an odometry between the neglected terms
are second order in the change of the pair's relative pose and of the calibration; for a free-space
or contact factor, the change of the ESDF value and gradient between the linearization point and
the estimate (first order in the distance moved, through the field's curvature near corners). The
trajectory therefore differs by millimetres from one re-issued at every keyframe
(``check_every=1``, at a higher update cost); ``scripts/bench_smoother.py --parts staleness``
measures it and the README's smoother-speed section gives the figures.

Sliding calibration window: only the betweens of the last ``live_window`` keyframes are calibrated
factors on ``C(0)`` ("live", from ``live_from`` on). At each check the live betweens older than that
are frozen: replaced by native ``BetweenFactorPose2`` of their delta corrected with the calibration
estimate of that moment (its uncertainty is not carried over), so ``C(0)`` stays out of the old part
of the Bayes tree and an update's cost does not grow with the graph. Runs shorter than the window
keep every between calibrated. Free-space and contact factors older than the window keep their last
linearization.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from graphbounce.core.geometry import between, wrap_angle
from graphbounce.smoother.graph import Between, C, KeyframeGraph, X
from graphbounce.smoother.graph import pose_array as _pose_arr


def update(isam: gtsam.ISAM2, graph: gtsam.NonlinearFactorGraph | None = None, values: gtsam.Values | None = None,
           remove: list[int] | None = None) -> gtsam.ISAM2Result:
    """One iSAM2 update that never relinearizes the calibration ``C(0)``: every factor on it (the
    native odometry containers, its priors) is linear in it, so relinearizing it changes nothing but
    would re-eliminate every clique holding it."""
    no_relin = gtsam.KeyList()
    no_relin.push_back(C(0))
    return isam.update(graph if graph is not None else gtsam.NonlinearFactorGraph(),
                       values if values is not None else gtsam.Values(), remove or [], None, no_relin)


class LinearOdometry:
    """Per native odometry between: its iSAM2 factor index, linearization point (relative pose, first
    pose's heading, calibration) and noise scales (translation, heading variance scales)."""

    tol_rel = 1e-3
    tol_yaw = 0.02
    tol_calib = 2e-3
    live_window = 400

    def __init__(self) -> None:
        self.i: list[int] = []
        self.j: list[int] = []
        self.index: list[int] = []
        self.rel: list[np.ndarray] = []
        self.yaw: list[float] = []
        self.calib: list[np.ndarray] = []
        self.scale: list[np.ndarray] = []
        self.pending: list[tuple[int, int]] = []  # (position in the next update's graph, between)
        self.reissued = 0
        self.frozen = 0
        self.live_from = 0  # betweens before this one are frozen native BetweenFactorPose2

    def add(self, b: Between, xi: np.ndarray, rel: np.ndarray, calib: np.ndarray, scale: np.ndarray) -> None:
        """Record between ``b`` linearized with first pose ``xi`` (3,), relative pose ``rel`` (3,),
        calibration ``calib`` and noise scales ``scale`` (2,); its index is set later."""
        self.i.append(b.i)
        self.j.append(b.j)
        self.index.append(-1)
        self.rel.append(np.asarray(rel, float).copy())
        self.yaw.append(float(xi[2]))
        self.calib.append(np.asarray(calib, float).copy())
        self.scale.append(np.asarray(scale, float).copy())

    def indexed(self, new_indices: Any) -> None:
        """Record the iSAM2 indices of the pending factors (from ``ISAM2Result.getNewFactorsIndices``)."""
        for pos, bi in self.pending:
            self.index[bi] = int(new_indices[pos])
        self.pending = []

    def stale(self, poses: np.ndarray, base: int, calib: np.ndarray) -> np.ndarray:
        """Indices of the live betweens whose linearization point is stale at ``calib`` and
        ``poses`` (K, 3: the estimates of keyframes ``base``, ``base + 1``, ...)."""
        lo = self.live_from
        if lo >= len(self.i):
            return np.zeros(0, int)
        ii, jj = np.asarray(self.i[lo:]) - base, np.asarray(self.j[lo:]) - base
        d = between(poses[ii], poses[jj]) - np.asarray(self.rel[lo:])
        d[:, 2] = wrap_angle(d[:, 2])
        dy = np.abs(wrap_angle(poses[ii, 2] - np.asarray(self.yaw[lo:])))
        dc = np.max(np.abs(np.asarray(self.calib[lo:]) - calib), axis=1)
        return lo + np.nonzero((np.max(np.abs(d), axis=1) > self.tol_rel) | (dy > self.tol_yaw) | (dc > self.tol_calib))[0]

    def relinearized(self, bi: int, index: int, poses: np.ndarray, base: int, calib: np.ndarray) -> None:
        """Between ``bi`` was re-issued at ``poses`` (from keyframe ``base`` on) and ``calib`` as iSAM2 factor ``index``."""
        self.index[bi] = index
        self.rel[bi] = between(poses[self.i[bi] - base], poses[self.j[bi] - base])
        self.yaw[bi] = float(poses[self.i[bi] - base, 2])
        self.calib[bi] = np.asarray(calib, float).copy()


class LinearPython:
    """The one-pose Python factors (free space, contacts) held in iSAM2 as ``LinearContainerFactor``:
    the factor, its key and keyframe, its iSAM2 index and the pose it is linearized at."""

    tol = 1e-3

    def __init__(self) -> None:
        self.fac: list[Any] = []
        self.key: list[int] = []
        self.k: list[int] = []
        self.index: list[int] = []
        self.lin: list[np.ndarray] = []
        self.pending: list[tuple[int, int]] = []
        self.lo = 0  # proxies before this one are older than the live window
        self.reissued = 0

    @staticmethod
    def linearized(fac: Any, key: int, pose: gtsam.Pose2) -> gtsam.LinearContainerFactor:
        """``fac`` linearized at ``pose`` (its one key), as a native container."""
        v = gtsam.Values()
        v.insert(key, pose)
        lin = fac.linearize(v)
        assert lin is not None
        return gtsam.LinearContainerFactor(lin, v)

    def add(self, fac: Any, key: int, pose: gtsam.Pose2, pos: int) -> gtsam.LinearContainerFactor:
        """Hold ``fac`` (one key), going into iSAM2 at position ``pos`` of the next update's new
        factors (its factor index is recorded by :meth:`indexed`); returns its linearization at ``pose``."""
        self.pending.append((pos, len(self.fac)))
        self.fac.append(fac)
        self.key.append(key)
        self.k.append(int(gtsam.Symbol(key).index()))
        self.index.append(-1)
        self.lin.append(_pose_arr(pose))
        return self.linearized(fac, key, pose)

    def indexed(self, new_indices: Any) -> None:
        """Record the iSAM2 indices of the pending factors."""
        for pos, i in self.pending:
            self.index[i] = int(new_indices[pos])
        self.pending = []

    def stale(self, poses: np.ndarray, base: int) -> list[int]:
        """Indices of the proxies on keyframes ``base`` on whose pose (``poses``, K x 3 from ``base``)
        moved past ``tol`` since their linearization; advances :attr:`lo` past the older ones."""
        while self.lo < len(self.k) and self.k[self.lo] < base:
            self.lo += 1
        if self.lo >= len(self.k):
            return []
        pk = np.asarray(self.k[self.lo :]) - base
        inside = pk >= 0  # (after a rescue the proxies are in graph order, not by keyframe)
        d = poses[np.maximum(pk, 0)] - np.asarray(self.lin[self.lo :])
        d[:, 2] = wrap_angle(d[:, 2])
        return [self.lo + int(i) for i in np.nonzero(inside & (np.max(np.abs(d), axis=1) > self.tol))[0]]


class NativeFactors:
    """The native odometry and Python-factor linearizations of one iSAM2, and their re-issue.

    Args:
        check_every: the periodic staleness check (and freeze) runs at every keyframe index divisible
            by it (contacts check as well).
    """

    def __init__(self, check_every: int = 50) -> None:
        self.check_every = int(check_every)
        self.odometry = LinearOdometry()
        self.python = LinearPython()

    def add_between(self, kg: KeyframeGraph, b: Between, xi: np.ndarray, rel: np.ndarray, calib: np.ndarray,
                    scale: np.ndarray, pos: int) -> gtsam.LinearContainerFactor:
        """Between ``b`` (keyframes ``b.i`` at ``xi`` (3,), relative pose ``rel``) linearized at the
        prediction with calibration ``calib`` and noise scales ``scale``, going in at position ``pos``
        of the next update's new factors."""
        self.odometry.pending.append((pos, len(self.odometry.i)))
        self.odometry.add(b, xi, rel, calib, scale)
        return kg.linear_between_factor(b, float(scale[0]), float(scale[1]), gtsam.Pose2(*xi), calib)

    def add_python(self, fac: Any, key: int, pose: gtsam.Pose2, pos: int) -> gtsam.LinearContainerFactor:
        """A one-pose Python factor linearized at ``pose``, going in at position ``pos``."""
        return self.python.add(fac, key, pose, pos)

    def indexed(self, result: gtsam.ISAM2Result) -> None:
        """Record the factor indices of the update that took the pending factors."""
        if self.odometry.pending or self.python.pending:
            new = result.getNewFactorsIndices()
            self.odometry.indexed(new)
            self.python.indexed(new)

    def due(self, k: int) -> bool:
        """Whether keyframe ``k`` is a periodic check (and freeze) point."""
        return k % self.check_every == 0

    def restart(self, kg: KeyframeGraph, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                between_indices: list[int], scale: np.ndarray) -> gtsam.NonlinearFactorGraph:
        """A fresh iSAM2 from ``graph`` (built with every between linearized at ``values``, the
        betweens at factor positions ``between_indices``; noise scales ``scale``): returns the graph
        with its one-pose Python factors replaced by their linearizations at ``values``."""
        self.odometry = LinearOdometry()
        self.python = LinearPython()
        poses = gtsam.utilities.extractPose2(values)
        calib = np.asarray(values.atVector(C(0)))
        for b, idx in zip(kg.betweens, between_indices):
            self.odometry.add(b, poses[b.i], between(poses[b.i], poses[b.j]), calib, scale)
            self.odometry.index[-1] = idx
        out = gtsam.NonlinearFactorGraph()
        for i in range(graph.size()):
            f = graph.at(i)
            if isinstance(f, gtsam.CustomFactor) and len(f.keys()) == 1:
                key = int(f.keys()[0])
                f = self.python.add(f, key, values.atPose2(key), i)
            out.add(f)
        return out

    def refresh(self, isam: gtsam.ISAM2, kg: KeyframeGraph, factor_graph: gtsam.NonlinearFactorGraph, freeze: bool) -> None:
        """Re-issue the live native factors whose linearization point is stale at iSAM2's estimate
        (removed and added again linearized there; ``factor_graph``, the record of what iSAM2 holds,
        is edited alike). With ``freeze``, the live betweens older than the calibration window become
        native ``BetweenFactorPose2`` with the current calibration. Reads only the live window's estimates."""
        lin, px = self.odometry, self.python
        k = len(kg.kf_t) - 1
        lo = lin.live_from
        if lo >= len(lin.i):
            return
        base = lin.i[lo]
        poses = np.array([_pose_arr(isam.calculateEstimatePose2(X(q))) for q in range(base, k + 1)])
        calib = np.asarray(isam.calculateEstimateVector(C(0)))
        hi = lo
        if freeze:
            while hi < len(lin.j) and lin.j[hi] <= k - lin.live_window:
                hi += 1
        sel = [int(bi) for bi in lin.stale(poses, base, calib) if bi >= hi]
        psel = px.stale(poses, base)
        if not sel and hi == lo and not psel:
            return
        g = gtsam.NonlinearFactorGraph()
        issued = list(range(lo, hi)) + sel
        for bi in range(lo, hi):
            st, sy = lin.scale[bi]
            g.add(kg.between_factor(kg.betweens[bi], float(st), float(sy), calibrated=False, frozen_calib=calib))
        if sel:  # linearized together at the estimate (equal to one by one to rounding)
            at = gtsam.Values()
            for q in sorted({kg.betweens[bi].i for bi in sel} | {kg.betweens[bi].j for bi in sel}):
                at.insert(X(q), gtsam.Pose2(*poses[q - base]))
            at.insert(C(0), calib)
            sc = np.array([lin.scale[bi] for bi in sel], float)
            for fac in kg.linear_between_factors(sel, sc[:, 0], sc[:, 1], at):
                g.add(fac)
        for i in psel:
            g.add(LinearPython.linearized(px.fac[i], px.key[i], gtsam.Pose2(*poses[px.k[i] - base])))
        remove = [int(lin.index[bi]) for bi in issued] + [px.index[i] for i in psel]
        new = update(isam, g, gtsam.Values(), remove).getNewFactorsIndices()
        for n, bi in enumerate(issued):
            factor_graph.remove(int(lin.index[bi]))
            factor_graph.add(g.at(n))
            if bi >= hi:
                lin.relinearized(bi, int(new[n]), poses, base, calib)
            else:
                lin.index[bi] = int(new[n])
        for n, i in enumerate(psel, start=len(issued)):
            factor_graph.remove(px.index[i])
            factor_graph.add(g.at(n))
            px.index[i] = int(new[n])
            px.lin[i] = poses[px.k[i] - base].copy()
        lin.reissued += len(sel)
        px.reissued += len(psel)
        lin.frozen += hi - lo
        lin.live_from = hi
