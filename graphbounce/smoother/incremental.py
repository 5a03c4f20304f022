"""The online smoother's incremental back-end: full iSAM2 or gtsam's fixed-lag smoother.

:class:`IncrementalSolver` holds the solver, the factors and values waiting for the next update, the
record of every factor handed to the solver (:attr:`IncrementalSolver.factor_graph`) and, in the
native mode of full iSAM2, the native linearizations of the Python factors with their re-issue
policy (:class:`~graphbounce.smoother.native.NativeFactors`), and the online calibration restarts
(:meth:`IncrementalSolver.calibration_restart`: re-solve the graph, or the fixed-lag window, from
displaced calibrations and restart the solver from a lower minimum). The keyframing itself (when keyframes
are made, which factors they get) is :class:`~graphbounce.smoother.online.OnlineSmoother`'s.

Marginal covariances are gtsam's: body frame of the pose (m^2, rad^2).
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from graphbounce.smoother import native
from graphbounce.smoother.batch import BatchResult
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.graph import C, FactorTag, KeyframeGraph, X
from graphbounce.smoother.graph import pose_array as _pose_arr
from graphbounce.smoother.restarts import RestartReport, online_restarts


#: an online calibration restart is taken only when it lowers the graph's error by more than this
#: (gtsam units, 0.5 chi^2: one chi^2 unit); a smaller gain is not worth restarting the solver
RESTART_MIN_GAIN = 0.5


def _gains(rep: RestartReport | None) -> bool:
    """A restart report whose winner lowers the error by more than :data:`RESTART_MIN_GAIN`."""
    return rep is not None and rep.taken and rep.error_before - rep.error_after > RESTART_MIN_GAIN


class IncrementalSolver:
    """Full iSAM2 (``mode="isam2"``) or a fixed-lag window of ``cfg.lag`` s (``mode="fixed-lag"``).

    Args:
        cfg: the smoother configuration (relinearization, lag, calibration).
        mode: "isam2" or "fixed-lag".
        linear: full iSAM2 with native linearizations of the calibrated odometry and one-pose
            Python factors (:mod:`graphbounce.smoother.native`) instead of the Python factors.
        marginals: fixed-lag: take each keyframe's marginal at insertion and at the window edge
            (what answers for it once it is marginalised out); off when only the graph and the
            estimate are wanted (the batch's initialisation). Full iSAM2 holds every keyframe and
            answers its marginals itself: it takes none per update.
    """

    def __init__(self, cfg: SmootherConfig, mode: str, linear: bool, marginals: bool = True) -> None:
        self.cfg = cfg
        self.linear = linear
        self.marginals = marginals
        self.native = native.NativeFactors()
        self.isam: gtsam.ISAM2 | None = gtsam.ISAM2(self.params(qr=True)) if mode == "isam2" else None
        self.fls: Any = None if mode == "isam2" else gtsam.IncrementalFixedLagSmoother(cfg.lag, self.params(qr=False))
        # every factor given to the solver (after a restart: the graph it restarted from)
        self.factor_graph = gtsam.NonlinearFactorGraph()
        self.pending = gtsam.NonlinearFactorGraph()
        self.pending_values = gtsam.Values()
        self.pending_stamps: dict[int, float] = {}
        self.fl_edge = 0  # fixed-lag: oldest keyframe whose marginal is not yet taken at the window edge
        self.fl_read = 0  # fixed-lag: oldest keyframe that may still be in the window
        self.fl_now = -np.inf  # fixed-lag: the latest stamp given to the smoother (s)

    def params(self, qr: bool = True) -> gtsam.ISAM2Params:
        """iSAM2 parameters (one relinearization threshold for all variables; a per-type threshold
        freezing the calibration's linearization point measured no speed-up and hurt robustness).
        ``qr``: QR factorization instead of Cholesky, which rejects the well-posed but
        ill-conditioned systems of a stiff gyro heading with a loosely known yaw-rate bias
        (:mod:`graphbounce.smoother.linsolve`). Full iSAM2 uses QR always; the fixed-lag smoother
        (whose marginalization moves with the factorization) Cholesky until that fails
        (:meth:`_fixed_lag_qr`)."""
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.cfg.relinearize_threshold)
        params.relinearizeSkip = self.cfg.relinearize_skip
        if qr:
            params.setFactorization("QR")
        if self.linear:
            # every factor but the frozen odometry and the priors is a native linearization the
            # smoother re-issues itself: check the tree top down (wildfire), not every variable
            params.enablePartialRelinearizationCheck = True
        return params

    # --- inputs ------------------------------------------------------------------------------------
    def insert(self, key: int, value: Any, stamp: float) -> None:
        """A new variable ``key`` initialised at ``value`` (``Pose2`` or calibration vector), stamped ``stamp`` (s)."""
        self.pending_values.insert(key, value)
        self.pending_stamps[key] = stamp

    def add_factor(self, fac: Any, kf_est: list[np.ndarray]) -> None:
        """A factor for the next update; in the native mode a one-pose Python factor goes in as its
        linearization at the pose's current value (pending, else ``kf_est``)."""
        if self.linear and isinstance(fac, gtsam.CustomFactor) and len(fac.keys()) == 1:
            key = int(fac.keys()[0])
            v = self.pending_values
            pose = v.atPose2(key) if v.exists(key) else gtsam.Pose2(*kf_est[gtsam.Symbol(key).index()])
            fac = self.native.add_python(fac, key, pose, int(self.pending.size()))
        self.pending.add(fac)
        self.factor_graph.add(fac)

    def add_between(self, kg: KeyframeGraph, b: Any, xi: np.ndarray, rel: np.ndarray, calib: np.ndarray,
                    scale: np.ndarray) -> None:
        """The native odometry between ``b`` (first pose ``xi``, relative pose ``rel``, calibration
        ``calib``, noise scales ``scale``; :meth:`NativeFactors.add_between`) for the next update."""
        fac = self.native.add_between(kg, b, xi, rel, calib, scale, int(self.pending.size()))
        self.pending.add(fac)
        self.factor_graph.add(fac)

    # --- solving -----------------------------------------------------------------------------------
    def isam_update(self, graph: gtsam.NonlinearFactorGraph | None = None, values: gtsam.Values | None = None,
                    remove: list[int] | None = None) -> gtsam.ISAM2Result:
        """One iSAM2 update (native mode: never relinearizing the calibration, :func:`native.update`)."""
        assert self.isam is not None
        if self.linear:
            return native.update(self.isam, graph, values, remove)
        return self.isam.update(graph if graph is not None else gtsam.NonlinearFactorGraph(),
                                values if values is not None else gtsam.Values(), remove or [])

    def update(self, kg: KeyframeGraph, kf_est: list[np.ndarray], kf_cov: list[np.ndarray], extra: int) -> np.ndarray | None:
        """Solve with the pending factors and values, then ``extra`` more iterations. Writes the new
        estimates into ``kf_est`` (the latest keyframe's; fixed-lag: also those of the keyframes the
        update marginalises, the others in the window by :meth:`sync`)
        and, fixed-lag with :attr:`marginals`, marginals into ``kf_cov`` (the latest and those
        reaching the window edge).
        Returns the calibration estimate (None without calibration)."""
        k = len(kg.kf_t) - 1
        calib = None
        if self.isam is not None:
            r = self.isam_update(self.pending, self.pending_values)
            self.native.indexed(r)
            for _ in range(extra):
                if self.linear:  # what iSAM2 relinearizes for the Python factors: re-issued here
                    self.native.refresh(self.isam, kg, self.factor_graph, freeze=False)
                self.isam_update()
            if self.linear and (extra > 0 or self.native.due(k)):
                self.native.refresh(self.isam, kg, self.factor_graph, freeze=self.native.due(k))
            kf_est[k] = _pose_arr(self.isam.calculateEstimatePose2(X(k)))
            if self.cfg.calibration:
                calib = np.asarray(self.isam.calculateEstimateVector(C(0)))
        else:
            ts = gtsam.FixedLagSmootherKeyTimestampMap()
            for key, tt in self.pending_stamps.items():
                ts.insert((key, tt))
                self.fl_now = max(self.fl_now, tt)
            if self.cfg.calibration:
                ts.insert((C(0), kg.kf_t[-1]))  # never marginalise the calibration
                self.fl_now = max(self.fl_now, kg.kf_t[-1])
            # gtsam marginalises the keys stamped before (latest stamp - lag): their last estimate
            # is the one before this update (the others are read from the window when asked, sync)
            while self.fl_read < k and kg.kf_t[self.fl_read] < self.fl_now - self.cfg.lag:
                if self.fls.getISAM2().valueExists(X(self.fl_read)):
                    kf_est[self.fl_read] = _pose_arr(self.fls.calculateEstimatePose2(X(self.fl_read)))
                self.fl_read += 1
            try:
                self.fls.update(self.pending, self.pending_values, ts)
            except RuntimeError:  # Cholesky rejected the window (graphbounce.smoother.linsolve)
                self._fixed_lag_qr(kg, kf_est)
            for _ in range(extra):
                self.fls.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), gtsam.FixedLagSmootherKeyTimestampMap())
            kf_est[k] = _pose_arr(self.fls.calculateEstimatePose2(X(k)))
            if self.cfg.calibration:
                calib = np.asarray(self.fls.calculateEstimateVector(C(0)))
            if self.marginals:
                est = self.fls.calculateEstimate()
                kf_cov[k] = np.asarray(self.fls.marginalCovariance(X(k)))
                # a keyframe's pose is re-smoothed while it is in the window: its covariance is the
                # marginal at its last update there (the window edge), not the filtered one at insertion
                edge = kg.kf_t[-1] + self.cfg.keyframe_dt - self.cfg.lag
                while self.fl_edge < k and kg.kf_t[self.fl_edge] < edge:
                    if est.exists(X(self.fl_edge)):
                        kf_cov[self.fl_edge] = np.asarray(self.fls.marginalCovariance(X(self.fl_edge)))
                    self.fl_edge += 1
        self.pending = gtsam.NonlinearFactorGraph()
        self.pending_values = gtsam.Values()
        self.pending_stamps = {}
        return calib

    def _fixed_lag_qr(self, kg: KeyframeGraph, kf_est: list[np.ndarray]) -> None:
        """A fresh fixed-lag smoother factoring with QR, given every factor so far
        (:attr:`factor_graph`, the pending ones included) at the current estimate (``kf_est``; the
        pending values for new variables) and every keyframe's stamp: it marginalizes what is
        older than the lag at once. The failed smoother's state is not reused (gtsam leaves it
        half-updated)."""
        v = gtsam.Values()
        ts = gtsam.FixedLagSmootherKeyTimestampMap()
        old = self.fls.getLinearizationPoint()  # the window's keys (the last linearization point)
        for k, tk in enumerate(kg.kf_t):
            key = X(k)
            src = self.pending_values if self.pending_values.exists(key) else old if old.exists(key) else None
            v.insert(key, src.atPose2(key) if src is not None else gtsam.Pose2(*kf_est[k]))
            ts.insert((key, float(tk)))
        if self.cfg.calibration:
            c = self.pending_values.atVector(C(0)) if self.pending_values.exists(C(0)) else old.atVector(C(0))
            v.insert(C(0), np.asarray(c))
            ts.insert((C(0), float(kg.kf_t[-1])))
        self.fls = gtsam.IncrementalFixedLagSmoother(self.cfg.lag, self.params(qr=True))
        self.fls.update(self.factor_graph, v, ts)

    def restart(self, kg: KeyframeGraph, res: BatchResult) -> gtsam.Values:
        """A fresh iSAM2 from a batch solution ``res`` of ``kg``; returns its estimate. The native
        mode keeps native odometry factors, linearized at the solution; otherwise iSAM2 gets the
        nonlinear graph (``res.graph``'s odometry factors are linearized at the batch solution, which
        iSAM2 would never relinearize)."""
        self.isam = gtsam.ISAM2(self.params())
        graph = res.graph
        if self.linear:
            tags: list[FactorTag] = []
            graph = kg.build(res.scales, res.active, np.asarray(res.values.atVector(C(0))), linear_at=res.values, tags=tags)
            graph = self.native.restart(kg, graph, res.values, [t.index for t in tags if t.kind == "between"],
                                        np.array([res.scales["odom_t"], res.scales["odom_y"]]))
        elif res.values.exists(C(0)):
            graph = kg.build(res.scales, res.active, np.asarray(res.values.atVector(C(0))))
        self.native.indexed(self.isam.update(graph, res.values))
        self.factor_graph = graph
        return self.isam.calculateEstimate()

    def calibration_restart(self, kg: KeyframeGraph, k_sigma: float) -> tuple[RestartReport | None, gtsam.Values | None]:
        """Re-solve the current estimate from the calibration restarts
        (:func:`graphbounce.smoother.restarts.online_restarts`, ``k_sigma`` posterior sigmas): full
        iSAM2 on the whole graph, the fixed-lag smoother on its window with its marginal of the
        older keyframes (:meth:`window`). A start that lowers the graph's error by more than
        :data:`RESTART_MIN_GAIN` restarts the solver from it (iSAM2: :meth:`restart`; fixed-lag:
        :meth:`restart_window`). Returns the report and the new estimate (every ``X(k)`` it holds,
        and ``C(0)``), or None when nothing was restarted."""
        if self.isam is not None:
            res, rep = online_restarts(kg, self.isam.calculateEstimate(), k_sigma)
            if not _gains(rep):
                return rep, None
            return rep, self.restart(kg, res)
        marg, values, first = self.window()
        w = (first, len(kg.kf_t) - 1)
        res, rep = online_restarts(kg, values, k_sigma, w, marg)
        if not _gains(rep):
            return rep, None
        graph = kg.build(res.scales, res.active, np.asarray(res.values.atVector(C(0))), window=w)
        for f in marg:
            graph.add(f)
        self.restart_window(kg, graph, res.values)
        return rep, res.values

    def window(self) -> tuple[list[gtsam.LinearContainerFactor], gtsam.Values, int]:
        """Fixed-lag: the window's marginal of the keyframes before it (the smoother's linear
        container factors: its other factors are the keyframe graph's), its current estimate and
        its oldest keyframe's index."""
        facs = self.fls.getFactors()
        marg = [f for f in (facs.at(i) for i in range(facs.size())) if isinstance(f, gtsam.LinearContainerFactor)]
        est = self.fls.calculateEstimate()
        first = min(gtsam.Symbol(key).index() for key in est.keys() if key != C(0))
        return marg, est, first

    def restart_window(self, kg: KeyframeGraph, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Fixed-lag: a fresh smoother holding the window ``graph`` (:meth:`window`) at ``values``
        (each keyframe stamped with its own time, the calibration with the latest)."""
        ts = gtsam.FixedLagSmootherKeyTimestampMap()
        for key in values.keys():
            ts.insert((key, float(kg.kf_t[-1]) if key == C(0) else float(kg.kf_t[gtsam.Symbol(key).index()])))
        try:
            self.fls = gtsam.IncrementalFixedLagSmoother(self.cfg.lag, self.params(qr=False))
            self.fls.update(graph, values, ts)
        except RuntimeError:  # Cholesky rejected the window (graphbounce.smoother.linsolve)
            self.fls = gtsam.IncrementalFixedLagSmoother(self.cfg.lag, self.params(qr=True))
            self.fls.update(graph, values, ts)

    # --- outputs -----------------------------------------------------------------------------------
    def sync(self, kf_est: list[np.ndarray]) -> None:
        """Fixed-lag: write the window's current estimates into ``kf_est`` (an update writes only the
        latest keyframe's and those of the keyframes it marginalises); full iSAM2: nothing."""
        if self.fls is None:
            return
        isam = self.fls.getISAM2()
        for i in range(self.fl_read, len(kf_est)):
            if isam.valueExists(X(i)):
                kf_est[i] = _pose_arr(self.fls.calculateEstimatePose2(X(i)))

    def estimate_pose(self, k: int, kf_est: list[np.ndarray]) -> np.ndarray:
        """(3,) the current estimate of keyframe ``k`` (fixed-lag, once marginalised: its last, ``kf_est[k]``)."""
        if self.isam is not None:
            return _pose_arr(self.isam.calculateEstimatePose2(X(k)))
        if k >= self.fl_read and self.fls.getISAM2().valueExists(X(k)):
            return _pose_arr(self.fls.calculateEstimatePose2(X(k)))
        return kf_est[k]

    def engine(self) -> gtsam.ISAM2:
        """The iSAM2 holding the current graph (fixed-lag: the window's)."""
        return self.isam if self.isam is not None else self.fls.getISAM2()

    def marginal(self, k: int) -> np.ndarray:
        """(3, 3) marginal of keyframe ``k`` (body frame); raises RuntimeError/IndexError when the
        solver no longer holds it (marginalised out of the window)."""
        if self.isam is not None:
            return np.asarray(self.isam.marginalCovariance(X(k)))
        return np.asarray(self.fls.marginalCovariance(X(k)))
