"""The online collision-factor smoother: iSAM2 or a fixed-lag window, fed one message at a time.

Graph (:class:`~graphbounce.smoother.graph.KeyframeGraph`, which records it and builds its
factors): ``Pose2`` keyframes ``X(k)`` in ``map``; a prior on ``X(0)``; between factors of the
preintegrated odometry and its propagated covariance; at each contact a contact-distance and a
contact-normal ``CustomFactor`` (robust noise) on the contact keyframe; one-sided free-space
factors on keyframes near obstacles. This module decides when keyframes are made (odometry
preintegration, contact gating, late contacts that split a preintegration) and which factors they
get; the solver (iSAM2 or fixed-lag, its pending factors and estimates) is
:mod:`graphbounce.smoother.incremental`, full iSAM2's native linearizations of the Python factors and
their re-issue policy :mod:`graphbounce.smoother.native`, the corrected odometry stream (gyro fusion,
impact windows) :mod:`graphbounce.smoother.correction`, the online noise self-calibration
:mod:`graphbounce.smoother.adapt`. It is about 700 lines because keyframing and the
preintegration split at a contact stamp share the state of one message stream; splitting them
further would spread that state over several objects.

A contact that surprises the prediction triggers a rescue: the whole graph is re-solved by
:func:`graphbounce.smoother.batch.batch_solve` and iSAM2 restarts from its solution. A contact that
moves the running calibration by more than ``online_restart_trigger`` of its sigmas triggers the
calibration restarts (the graph, or with ``online_restarts_window`` the fixed-lag window, re-solved from starts moved along each
calibration component, :meth:`IncrementalSolver.calibration_restart`): the calibration problem has
several minima, and the one the incremental estimate follows is not always the lowest.

Contact keyframes are initialised from the best contact hypothesis (a grid search of the
prediction's uncertainty region, :mod:`graphbounce.smoother.hypotheses`), so a contact at a
corner or round obstacle does not lock the solution into the wrong basin; the alternatives are
kept for the batch smoother to re-solve from.

Marginal covariances from gtsam are in the body frame of the pose; every ``*_position_cov``
method here returns the 2x2 position block rotated into ``map``.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gtsam
import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import compose
from graphbounce.core.impact import stop_confirmed
from graphbounce.core.types import FloatArray
from graphbounce.detection import ContactDetector
from graphbounce.errors import ConfigError
from graphbounce.smoother.batch import batch_solve
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.adapt import OnlineNoise
from graphbounce.smoother.correction import OdometryCorrector
from graphbounce.smoother.graph import (  # noqa: F401 (X, C, the records and DEFAULT_INITIAL_COV: re-exported)
    DEFAULT_INITIAL_COV,
    C,
    Between,
    ContactRecord,
    KeyframeGraph,
    RejectedContact,
    X,
    body_to_map_cov,
)
from graphbounce.smoother.graph import pose_array as _pose_arr
from graphbounce.smoother import native
from graphbounce.smoother.incremental import IncrementalSolver
from graphbounce.smoother.hypotheses import Hypothesis, contact_hypotheses
from graphbounce.smoother.preintegration import N_CALIB, Preintegrator, adjoint_inverse, corrected_delta, interpolate_odometry

_MODES = ("isam2", "fixed-lag")


class OnlineSmoother:
    """Incremental collision-factor smoother (iSAM2 or fixed-lag), fed in time order.

    Args:
        esdf: the map's ESDF.
        initial_pose: (3,) known start pose in ``map`` (x, y, yaw).
        initial_cov: (3, 3) its covariance (m^2, rad^2; body-frame tangent), or None for a small default.
        config: :class:`SmootherConfig`.
        mode: "isam2" (full incremental smoothing) or "fixed-lag" (bounded window of ``config.lag`` s).
        odometry_factor: with calibration in iSAM2 mode, the between factors given to iSAM2:
            "linear" (native ``LinearContainerFactor``, :meth:`KeyframeGraph.linear_between_factor`,
            linearized at the prediction when inserted: iSAM2's cost per update stays flat as the
            graph grows) or "python" (the Python ``CustomFactor``, relinearized by iSAM2: every
            relinearization calls back into Python with a copy of all Values). The fixed-lag
            window always uses "python" (its Values are bounded).
        marginals: fixed-lag: keep each keyframe's marginal for after it leaves the window
            (:meth:`marginal3`); False when only the graph and the estimate are wanted (the batch
            solve's initialisation pass computes its own marginals). Full iSAM2 needs none.
    """

    def __init__(
        self,
        esdf: ESDF,
        initial_pose: FloatArray,
        initial_cov: FloatArray | None = None,
        config: SmootherConfig | None = None,
        mode: str = "isam2",
        odometry_factor: str = "linear",
        marginals: bool = True,
    ) -> None:
        if mode not in _MODES:
            raise ConfigError(f"OnlineSmoother: mode must be one of {_MODES}, got {mode!r}")
        if odometry_factor not in ("linear", "python"):
            raise ConfigError(f"OnlineSmoother: odometry_factor must be 'linear' or 'python', got {odometry_factor!r}")
        self.esdf = esdf
        self.cfg = config or SmootherConfig()
        if self.cfg.free_space not in ("none", "near", "all"):
            raise ConfigError(f"SmootherConfig.free_space: expected none|near|all, got {self.cfg.free_space!r}")
        self.mode = mode
        self._linear_odometry = odometry_factor == "linear" and mode == "isam2" and self.cfg.calibration
        self.initial_pose = np.asarray(initial_pose, dtype=float).reshape(3)
        self.initial_cov = np.asarray(initial_cov if initial_cov is not None else DEFAULT_INITIAL_COV, dtype=float)
        # the solver (iSAM2 or fixed-lag), its pending factors and, natively, the linearizations
        self.solver = IncrementalSolver(self.cfg, mode, self._linear_odometry, marginals)
        # what entered the graph (keyframes, betweens, contacts, free space): the batch solve's input
        self.keyframe_graph = KeyframeGraph(esdf, self.cfg, self.initial_pose, self.initial_cov)
        self.kf_est: list[np.ndarray] = []  # (3,) current estimate of each keyframe (map)
        # 3x3 body-frame covariance per keyframe for marginals the solver cannot answer (fixed-lag:
        # the marginal at the window edge; otherwise the between's covariance at insertion)
        self.kf_cov: list[np.ndarray] = []
        self.rescues: list[float] = []  # wall time (s) of each batch rescue
        self.recalibrations: list[dict[str, Any]] = []  # each online calibration restart (:meth:`_recalibrate_if_moved`)
        self._marginal_cache: tuple[tuple[int, int, int], np.ndarray] | None = None  # the last marginal asked for
        self.update_times: list[float] = []
        self._pre: Preintegrator | None = None
        self._buf_t: list[float] = []
        self._buf_odom: list[np.ndarray] = []
        self._twist = np.zeros(3)
        self._detector: ContactDetector | None = None  # the streaming detector of detect_from_imu, made on first use
        self._contact_sigma: float | None = None  # normal sigma of the contact being added (rad; None: the config's)
        self._contacts_detected = 0
        self._rest: tuple[list, list] | None = None
        self.calib = np.asarray(self.cfg.calibration_prior_mean(), float) if self.cfg.calibration else np.zeros(N_CALIB)
        self._twist_hist: deque[tuple[float, float, float]] = deque()
        # corrected odometry (gyro heading, impact windows) at every odometry message
        self.fuse_gyro = self.cfg.heading_source == "wheels"
        self.odom_t: list[float] = []
        self.odom_corr: list[np.ndarray] = []
        self._odo = OdometryCorrector(self.cfg, self.fuse_gyro)
        self._buf_raw: list[np.ndarray] = []
        self._kf_raw = np.zeros(3)  # raw odom pose at the latest keyframe
        self._buf_var: list[tuple[float, tuple[float, float] | None]] = []
        self._noise = OnlineNoise(esdf, self.cfg, self.fuse_gyro)  # noise self-calibration

    # --- properties ------------------------------------------------------------------------------
    @property
    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """Every factor given to the incremental solver (after a rescue: the graph it restarted from)."""
        return self.solver.factor_graph

    @property
    def native(self) -> native.NativeFactors:
        """The native linearizations (full iSAM2 with ``odometry_factor="linear"``) and their re-issue policy."""
        return self.solver.native

    @property
    def num_keyframes(self) -> int:
        """Keyframes so far."""
        return len(self.keyframe_graph.kf_t)

    @property
    def kf_t(self) -> list[float]:
        """Keyframe stamps (s)."""
        return self.keyframe_graph.kf_t

    @property
    def kf_odom(self) -> list[np.ndarray]:
        """(3,) corrected odom-frame pose at each keyframe."""
        return self.keyframe_graph.kf_odom

    @property
    def betweens(self) -> list[Between]:
        """The odometry between factors' data, in keyframe order."""
        return self.keyframe_graph.betweens

    @property
    def contacts(self) -> list[ContactRecord]:
        """The contacts in the graph."""
        return self.keyframe_graph.contacts

    @property
    def contacts_rejected(self) -> list[RejectedContact]:
        """The contacts that did not enter the graph, with the reason."""
        return self.keyframe_graph.contacts_rejected

    @property
    def free_space_keys(self) -> list[int]:
        """Keyframes with a free-space factor (aligned with :attr:`free_space_margins`, m)."""
        return self.keyframe_graph.free_space_keys

    @property
    def free_space_margins(self) -> list[float]:
        """Margin (m) of each free-space factor."""
        return self.keyframe_graph.free_space_margins

    @property
    def noise_scale(self) -> np.ndarray:
        """(2,) running odometry variance scales (translation, heading) applied to new betweens."""
        return self.keyframe_graph.noise_scale

    @property
    def contacts_detected(self) -> int:
        """Contacts offered (detected by the IMU detector or passed to :meth:`add_contact`)."""
        return self._contacts_detected

    # --- inputs ------------------------------------------------------------------------------------
    def add_odometry(self, t: float, pose_odom: FloatArray, twist: FloatArray | None = None) -> None:
        """Feed one wheel-odometry message.

        Args:
            t: stamp (s), non-decreasing.
            pose_odom: (3,) dead-reckoned pose in ``odom`` (x, y, yaw).
            twist: (3,) body velocity (vx, vy, wz) in ``base_link`` (used to extrapolate to a contact stamp).
        """
        pose_odom = np.asarray(pose_odom, dtype=float)
        if twist is not None:
            self._twist = np.asarray(twist, dtype=float)
            self._twist_hist.append((float(t), float(self._twist[0]), float(self._twist[1])))
            while self._twist_hist and self._twist_hist[0][0] < t - 2.0:
                self._twist_hist.popleft()
        if self._pre is None:
            self._odo.reset(float(t), pose_odom.copy(), pose_odom.copy())
            self._kf_raw = pose_odom.copy()
            self.odom_t.append(float(t))
            self.odom_corr.append(pose_odom.copy())
            self._start(float(t), pose_odom)
            return
        if t < self._pre.t:
            return  # out of order: ignore (the run reader already rejects these)
        if self.cfg.noise_measure:
            self._noise.add_odometry(float(t), pose_odom)
        corr, var, ndir = self._odo.correct(float(t), pose_odom)
        self.odom_t.append(float(t))
        self.odom_corr.append(corr)
        self._pre.add(float(t), corr, var, ndir)
        self._buf_t.append(float(t))
        self._buf_odom.append(corr)
        self._buf_raw.append(pose_odom.copy())
        self._buf_var.append((var, ndir))
        p = self._pre
        c = self.cfg
        if p.t - p.t0 >= c.keyframe_dt or p.distance >= c.keyframe_distance or p.rotation >= c.keyframe_yaw:
            self._keyframe()

    def add_imu(self, t: float | FloatArray, acc: FloatArray, gyro: FloatArray | None = None) -> None:
        """Feed IMU samples (base_link).

        The gyro z feeds :meth:`add_gyro` when the gyro is fused (``heading_source="wheels"``).
        With ``detect_from_imu`` (for standalone use) the accelerometer also feeds a streaming
        :class:`graphbounce.detection.ContactDetector` whose contacts go to :meth:`add_contact`;
        replay and navigation run the one detector themselves and pass contacts in instead.

        Args:
            t: stamp (s), or (n,) stamps of a block of samples in time order.
            acc: (3,) or (n, 3) linear acceleration (m/s^2); gyro: (3,) or (n, 3) rad/s.
        """
        if gyro is not None and self.fuse_gyro:
            g = np.asarray(gyro, dtype=float)
            self.add_gyro(t, g[..., 2])
        if not self.cfg.detect_from_imu:
            return
        a = np.asarray(acc, dtype=float)
        for ev in self._get_detector().push(t, a[..., :2]):
            self.add_contact(ev.t, ev.direction, ev.direction_sigma, ev.impulse)

    def add_gyro(self, t: float | FloatArray, wz: float | FloatArray) -> None:
        """Feed IMU yaw rates (rad/s, base_link z) at stamps ``t`` (s); used when the gyro is fused
        (``heading_source="wheels"``): the heading increment of each odometry step is the gyro's
        integral over it (bias and scale are estimated in the calibration variable; without it,
        ``gyro_bias`` is subtracted)."""
        self._odo.gyro.add(t, wz, self._odo.t_last)

    @property
    def impact_windows(self) -> list[tuple[float, float, float]]:
        """Every closed impact window: (start s, end s, odometry removed m)."""
        return self._odo.windows

    def corrected_odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) and odom-frame poses (N, 3) of every odometry message after gyro fusion and
        impact windows (what the between factors integrate; the frame of :meth:`keyframe_odometry`)."""
        return np.asarray(self.odom_t), np.asarray(self.odom_corr).reshape(-1, 3)

    def _get_detector(self) -> ContactDetector:
        if self._detector is None:
            self._detector = ContactDetector(self.cfg.detection)
        return self._detector

    def add_contact(self, t: float, direction_body: FloatArray, direction_sigma: float | None = None,
                    impulse: float | None = None) -> int:
        """A contact at stamp ``t`` with force direction ``direction_body`` (2,) in ``base_link``
        and, from the IMU detector, its direction's 1-sigma ``direction_sigma`` (rad; None: unknown,
        the normal factor takes ``contact_normal_sigma``; see ``SmootherConfig.contact_normal_model``).

        ``impulse`` (m/s): the IMU's velocity change along the force direction over the pulse
        (``V`` of :func:`graphbounce.core.impact.pulse_travel`); when it shows the robot stopped
        (:func:`~graphbounce.core.impact.stop_confirmed`) the contact opens an impact window whatever
        its hypothesis cost.

        Returns:
            the keyframe index the contact factors were attached to (-1 before the first odometry).
        """
        self._contacts_detected += 1
        f = np.asarray(direction_body, dtype=float)[:2]
        t = float(t)
        if self._pre is None:
            self.contacts_rejected.append(RejectedContact(t, float("nan"), -1, f.copy(), "before_odometry"))
            return -1
        nf = float(np.linalg.norm(f))
        if not np.isfinite(nf) or nf < 1e-9:
            self.contacts_rejected.append(RejectedContact(t, float("nan"), -1, f.copy(), "bad_direction"))
            return -1
        f = f / nf
        stopped = False
        if self._twist_hist:
            approach = self._approach(t, f)
            stopped = impulse is not None and stop_confirmed(float(impulse), approach)
            if approach < self.cfg.contact_min_approach:
                self.contacts_rejected.append(RejectedContact(t, float("nan"), -1, f.copy(), "no_approach"))
                return -1  # the robot was not moving toward any obstacle along -f: a false detection
        pre = self._pre
        self._contact_sigma = self.cfg.contact_normal_sigma_of(direction_sigma)
        if t > pre.t0 + 1e-9 or not self.kf_t:
            self._split_at(t)
            k = self._keyframe(contact=f, contact_t=t, stopped=stopped)
            return k
        # reported after a keyframe covering it was made: attach to the nearest keyframe
        times = np.asarray(self.kf_t)
        k = int(np.argmin(np.abs(times - t)))
        if abs(times[k] - t) > self.cfg.contact_match_dt:
            self.contacts_rejected.append(RejectedContact(t, float("nan"), -1, f.copy(), "unmatched"))
            return -1
        self._add_contact_factors(k, f, t, None, [])
        self._odo.start_impact(t, f, float(self._odo.corr_last[2]) if self._odo.corr_last is not None else 0.0)
        self._update(extra=self.cfg.contact_iterations)
        return k

    def _approach(self, t: float, f: np.ndarray) -> float:
        """The fastest odometry speed (m/s) against the unit force direction ``f`` within
        ``contact_approach_window`` s before ``t`` (and one odometry interval after it)."""
        w = self.cfg.contact_approach_window
        # the odometry may lag the contact by an odometry interval (slow odometry, soft impacts)
        hist = list(self._twist_hist)
        gap = max((b[0] - a[0] for a, b in zip(hist, hist[1:])), default=0.0)
        after = max(0.05, 1.5 * gap)
        return max((-(vx * f[0] + vy * f[1]) for tt, vx, vy in hist if t - w <= tt <= t + after), default=0.0)

    def add_impact_pulse(self, t0: float, t1: float, direction_body: FloatArray, travel: float, speed: float) -> bool:
        """An impact pulse the IMU measured over ``[t0, t1]`` (s) with force direction
        ``direction_body`` (2,, base_link), during which the robot truly moved ``travel`` m into the
        obstacle while stopping from ``speed`` m/s (:func:`graphbounce.core.impact.pulse_travel`).
        Fed at ``t0`` (before the odometry after it) by a recorded-run replay that knows the pulse;
        when it stopped the robot (:func:`~graphbounce.core.impact.stop_confirmed`), the wheels'
        motion into the obstacle beyond ``travel`` is removed until the contact at ``t1`` opens its
        own window. Returns whether a pulse window was opened."""
        f = np.asarray(direction_body, dtype=float)[:2]
        nf = float(np.linalg.norm(f))
        if self._pre is None or not self._twist_hist or not np.isfinite(nf) or nf < 1e-9:
            return False
        f = f / nf
        if not stop_confirmed(float(speed), self._approach(float(t1), f)):
            return False
        yaw0 = float(self._odo.corr_last[2]) if self._odo.corr_last is not None else 0.0
        self._odo.start_pulse(float(t0), float(t1), f, yaw0, float(travel), float(speed))
        return True

    def add_free_space_observation(self, t: float | None = None, margin: float = 0.0) -> int:
        """The robot is known to be in free space now (e.g. a planned contact did not happen).

        Makes a keyframe at ``t`` (default: latest odometry) with a one-sided factor ESDF >= ``margin`` (m).

        Returns:
            the keyframe index.
        """
        if self._pre is None:
            return -1
        tt = self._pre.t if t is None else float(t)
        if tt > self._pre.t0 + 1e-9:
            self._split_at(tt)
            k = self._keyframe(force_free=margin)
        else:
            k = len(self.kf_t) - 1
            self._add_free(k, margin)
            self._update()
        return k

    # --- outputs -----------------------------------------------------------------------------------
    def current_pose(self) -> np.ndarray:
        """(3,) current pose estimate in ``map``: the latest keyframe's estimate plus odometry since."""
        if self._pre is None:
            return self.initial_pose.copy()
        return compose(self.kf_est[-1], self._delta())

    def _delta(self) -> np.ndarray:
        p = self._pre
        assert p is not None
        return corrected_delta(p.delta, p.calib_jac, self.calib) if self.cfg.calibration else p.delta

    def _cov_after(self, k: int, p: Preintegrator) -> np.ndarray:
        """3x3 covariance of X(k) * preintegrated delta, including the calibration's uncertainty."""
        a = adjoint_inverse(self._delta())
        if self.cfg.calibration:
            try:
                keys = gtsam.KeyVector([X(k), C(0)])
                joint = np.asarray(self.solver.engine().jointMarginalCovariance(keys).fullMatrix())
                m = np.hstack([a, p.calib_jac])
                return m @ joint @ m.T + p.scaled_cov(*self.noise_scale)
            except (RuntimeError, IndexError):
                pass
        s = self._marginal3(k)
        return a @ s @ a.T + p.scaled_cov(*self.noise_scale)

    def _current_cov3(self) -> np.ndarray:
        assert self._pre is not None
        return self._cov_after(len(self.kf_t) - 1, self._pre)

    def current_position_cov(self) -> np.ndarray:
        """(2, 2) position covariance of :meth:`current_pose`, map frame (m^2)."""
        return self.current_pose_cov()[1]

    def current_yaw_var(self) -> float:
        """Heading variance (rad^2) of :meth:`current_pose`."""
        return self.current_pose_cov()[2]

    def current_pose_cov(self) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`current_pose` (map, m, rad), :meth:`current_position_cov` (2, 2; map, m^2) and
        :meth:`current_yaw_var` (rad^2) from one covariance solve (a caller that needs both
        covariances asks once: each is one joint-marginal solve)."""
        pose = self.current_pose()
        if self._pre is None:
            return pose, body_to_map_cov(self.initial_cov, float(self.initial_pose[2])), float(self.initial_cov[2, 2])
        c3 = self._current_cov3()
        return pose, body_to_map_cov(c3, float(pose[2])), float(c3[2, 2])

    def _marginal3(self, k: int) -> np.ndarray:
        # a keyframe's marginal changes only with a solve (an update, a rescue or a calibration restart)
        key = (k, len(self.update_times), len(self.rescues) + len(self.recalibrations))
        if self._marginal_cache is not None and self._marginal_cache[0] == key:
            return self._marginal_cache[1].copy()
        try:
            s = self.solver.marginal(k)
        except (RuntimeError, IndexError):
            return self.kf_cov[k]
        self._marginal_cache = (key, s)
        return s.copy()

    def marginal_position_cov(self, k: int) -> np.ndarray:
        """(2, 2) marginal position covariance of keyframe ``k`` in ``map`` (m^2).

        iSAM2: smoothed marginal (an old pose's first query costs time linear in the graph).
        fixed-lag: smoothed inside the window; a marginalised keyframe returns its last value.
        """
        if k < 0:
            k += len(self.kf_t)
        pose = self._estimate(k)
        return body_to_map_cov(self._marginal3(k), float(pose[2]))

    def _estimate(self, k: int) -> np.ndarray:
        return self.solver.estimate_pose(k, self.kf_est)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Smoothed keyframe trajectory so far: stamps (K,) s and poses (K, 3) in ``map``."""
        if self.solver.isam is not None and self.kf_t:
            est = self.solver.isam.calculateEstimate()
            self.kf_est = [_pose_arr(est.atPose2(X(k))) for k in range(len(self.kf_t))]
        self.solver.sync(self.kf_est)
        return np.asarray(self.kf_t), np.asarray(self.kf_est).reshape(-1, 3)

    def estimate_values(self) -> gtsam.Values:
        """The current estimate of every keyframe ``X(k)`` (and the calibration ``C(0)``) as gtsam Values."""
        if self.solver.isam is not None:
            return self.solver.isam.calculateEstimate()
        self.solver.sync(self.kf_est)
        v = gtsam.Values()
        for k, p in enumerate(self.kf_est):
            v.insert(X(k), gtsam.Pose2(*p))
        if self.cfg.calibration:
            v.insert(C(0), np.asarray(self.calib, float))
        return v

    def marginal3(self, k: int) -> np.ndarray:
        """(3, 3) marginal covariance of keyframe ``k`` in its body frame (m^2, rad^2)."""
        return self._marginal3(k)

    def keyframe_odometry(self) -> np.ndarray:
        """(K, 3) odom-frame pose at every keyframe (for densifying the trajectory)."""
        return np.asarray(self.kf_odom).reshape(-1, 3)

    # --- internals ---------------------------------------------------------------------------------
    def _start(self, t: float, odom: np.ndarray) -> None:
        self._pre = Preintegrator(t, odom, self.cfg.odometry_noise)
        k = self._insert(t, odom, self.initial_pose)
        self.kf_est.append(self.initial_pose.copy())
        self.kf_cov.append(self.initial_cov.copy())
        for fac in self.keyframe_graph.prior_factors(self.cfg.calibration):
            self._add_factor(fac)
        if self.cfg.calibration:
            self.solver.insert(C(0), self.cfg.calibration_prior_mean(), t)
            self.keyframe_graph.initial.insert(C(0), self.cfg.calibration_prior_mean())
        if self.cfg.free_space == "all" or (self.cfg.free_space == "near" and self._near(self.initial_pose)):
            self._add_free(k)
        self._update()

    def _near(self, pose: np.ndarray) -> bool:
        d, _, _ = self.esdf.query_scalar(float(pose[0]), float(pose[1]))
        return d < self.cfg.free_space_near

    def _insert(self, t: float, odom: np.ndarray, pose: np.ndarray) -> int:
        """A new keyframe at ``t`` (odom pose ``odom``) in the graph, its variable initialised at ``pose``."""
        k = self.keyframe_graph.add_keyframe(t, odom, pose)
        self.solver.insert(X(k), gtsam.Pose2(float(pose[0]), float(pose[1]), float(pose[2])), self.kf_t[k])
        return k

    def _add_factor(self, fac: Any) -> None:
        """A factor for the next incremental update."""
        self.solver.add_factor(fac, self.kf_est)

    def _add_free(self, k: int, margin: float = 0.0) -> None:
        self._add_factor(self.keyframe_graph.free_space_factor(k, margin))
        self.free_space_keys.append(k)
        self.free_space_margins.append(margin)

    def _split_at(self, t: float) -> None:
        """Make the preintegration end exactly at ``t`` (extrapolating or re-integrating the buffer)."""
        pre = self._pre
        assert pre is not None
        if t >= pre.t:
            if t > pre.t:
                dt = t - pre.t
                step = np.asarray(self._twist, float) * dt
                pre.add(t, compose(pre.odom, step))
                odo = self._odo
                assert odo.raw_last is not None
                odo.reset(t, compose(odo.raw_last, step), pre.odom.copy())
                self._buf_t.append(t)
                self._buf_odom.append(pre.odom.copy())
                self._buf_raw.append(odo.raw_last.copy())
                self._buf_var.append((0.0, None))
            return
        # t inside the buffer: re-integrate up to t, keep the rest (raw) for after the keyframe
        bt = np.asarray([pre.t0] + self._buf_t)
        bo = np.asarray([pre.odom0] + self._buf_odom)
        br = np.asarray([self._kf_raw] + self._buf_raw)
        o_t = interpolate_odometry(t, bt, bo)
        r_t = interpolate_odometry(t, bt, br)
        keep = bt[1:] > t
        idx_keep = np.nonzero(keep)[0]
        rest_t = [float(bt[1 + i]) for i in idx_keep]
        rest_r = [br[1 + i].copy() for i in idx_keep]
        old_var = self._buf_var
        t0, odom0 = pre.t0, pre.odom0
        pre.reset(t0, odom0)
        n_before = int(np.sum(~keep))
        for i in range(n_before):
            v, nd = old_var[i]
            pre.add(float(bt[1 + i]), bo[1 + i], v, nd)
        pre.add(t, o_t)
        self._buf_t = [float(x) for x in bt[1 : 1 + n_before]] + [t]
        self._buf_odom = [np.asarray(o) for o in bo[1 : 1 + n_before]] + [o_t]
        self._buf_raw = [np.asarray(o) for o in br[1 : 1 + n_before]] + [r_t]
        self._buf_var = old_var[:n_before] + [(0.0, None)]
        self._odo.reset(t, r_t, o_t)
        self._rest = (rest_t, rest_r)

    def _keyframe(self, contact: np.ndarray | None = None, contact_t: float | None = None, force_free: float | None = None,
                  stopped: bool = False) -> int:
        pre = self._pre
        assert pre is not None
        k = len(self.kf_t)
        # the gate, the hypotheses and the factor all take the contact's own normal sigma
        sn = self.cfg.contact_normal_sigma if self._contact_sigma is None else self._contact_sigma
        pred = compose(self.kf_est[-1], self._delta())
        b = Between(k - 1, k, pre.delta.copy(), pre.calib_jac.copy(), pre.cov_t, pre.cov_y, pre.cov_i)
        cov = b.cov(*self.noise_scale)
        if self._linear_odometry:
            xi = self.kf_est[k - 1]
            self.solver.add_between(self.keyframe_graph, b, xi, corrected_delta(b.delta, b.jac, self.calib), self.calib, self.noise_scale)
        else:
            self._add_factor(self.keyframe_graph.between_factor(b, *self.noise_scale, calibrated=self.cfg.calibration))
        self.betweens.append(b)
        init = pred
        hyps: list[Hypothesis] = []
        if contact is not None and self.cfg.contact_init:
            c3 = self._cov_after(k - 1, pre)
            hyps = contact_hypotheses(
                self.esdf, pred, body_to_map_cov(c3, float(pred[2])), float(c3[2, 2]), contact,
                self.cfg.contact_distance_sigma, sn, self.cfg.hypothesis_sigmas,
            )
            if hyps[0].cost > self.cfg.contact_gate and self.cfg.gate_widen > 1.0:
                # the gate must not reject a true contact because the noise is underestimated: a
                # contact explained by a prediction gate_widen times more uncertain is accepted
                # (and its innovation raises the running noise estimate; the graph is re-solved)
                wide = contact_hypotheses(
                    self.esdf, pred, body_to_map_cov(c3, float(pred[2])) * self.cfg.gate_widen, float(c3[2, 2]) * self.cfg.gate_widen,
                    contact, self.cfg.contact_distance_sigma, sn, self.cfg.hypothesis_sigmas,
                )
                if wide[0].cost <= self.cfg.contact_gate:
                    hyps = [Hypothesis(h.pose, h.cost + self.cfg.rescue_cost) for h in wide]  # a surprise: rescue below
            if hyps[0].cost > self.cfg.contact_gate:
                self.contacts_rejected.append(RejectedContact(float(contact_t if contact_t is not None else pre.t), hyps[0].cost, k,
                                                              contact.copy(), "gate", self._contact_sigma))
                contact = None  # no surface near the prediction explains it: a false detection
                hyps = []
            else:
                init = hyps[0].pose
                scale = self._noise.contact_scales(pred, c3, hyps[0], self.noise_scale, self._contact_sigma) \
                    if self.cfg.noise_adapt else None
                if scale is not None:
                    self.keyframe_graph.noise_scale = scale
        self._insert(pre.t, pre.odom, init)
        self.kf_est.append(np.asarray(init, float))
        self.kf_cov.append(cov)
        if force_free is not None:
            self._add_free(k, force_free)
        elif contact is None and (self.cfg.free_space == "all" or (self.cfg.free_space == "near" and self._near(pred))):
            self._add_free(k)
        if contact is not None:
            self._add_contact_factors(k, contact, float(contact_t if contact_t is not None else pre.t), pred, hyps)
        if self._noise.measure_due(pre.t):
            measured = self._noise.measure(pre.t, self.cfg.odometry_noise)
            if measured is not None:
                pre.noise = measured
        # restart integration at this keyframe; replay odometry that arrived after a split point
        rest = self._rest
        self._rest = None
        pre.reset(pre.t, pre.odom)
        self._buf_t, self._buf_odom, self._buf_raw, self._buf_var = [], [], [], []
        assert self._odo.raw_last is not None
        self._kf_raw = self._odo.raw_last.copy()
        if contact is not None and (stopped or not hyps or hyps[0].cost <= self.cfg.impact_max_cost):
            # only a contact the IMU saw stop the robot or that the map explains well: a false
            # detection must not edit the odometry
            self._odo.start_impact(float(contact_t if contact_t is not None else pre.t), contact, float(pre.odom[2]))
        before = self._calibration_state() if contact is not None else None
        self._update(extra=self.cfg.contact_iterations if contact is not None else 0)
        if contact is not None and hyps and hyps[0].cost > self.cfg.rescue_cost and self.solver.isam is not None \
                and len(self.kf_t) <= self.cfg.rescue_max_keyframes:
            self._rescue()
        elif before is not None:
            self._recalibrate_if_moved(before)
        if rest:
            n = len(rest[0])
            for i, (tt, raw) in enumerate(zip(*rest)):
                corr, var, nd = self._odo.correct(float(tt), raw)
                self.odom_corr[len(self.odom_corr) - n + i] = corr
                pre.add(float(tt), corr, var, nd)
                self._buf_t.append(float(tt))
                self._buf_odom.append(corr)
                self._buf_raw.append(np.asarray(raw))
                self._buf_var.append((var, nd))
        return k

    def _rescue(self) -> None:
        """A contact surprised the prediction: the estimate may sit in a wrong basin. Re-solve the
        whole graph with the batch smoother (alternative hypotheses, outlier test) and restart
        iSAM2 from its solution. Costs one batch solve; counted in ``rescues``."""
        import time

        t0 = time.perf_counter()
        res = batch_solve(self.keyframe_graph, self.estimate_values())
        est = self.solver.restart(self.keyframe_graph, res)
        self.keyframe_graph.keep_contacts(res.active)
        self.kf_est = [_pose_arr(est.atPose2(X(k))) for k in range(len(self.kf_t))]
        if self.cfg.calibration:
            self.calib = np.asarray(est.atVector(C(0)))
        self.rescues.append(time.perf_counter() - t0)

    def _calibration_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The calibration estimate (4,) and its posterior 1-sigma (4,) now, or None (no calibration,
        online restarts off, or the solver cannot answer the marginal)."""
        if not self.cfg.calibration or self.cfg.online_calib_restarts <= 0 or (self.solver.isam is None and not self.cfg.online_restarts_window):
            return None
        try:
            sd = np.sqrt(np.maximum(np.diag(np.asarray(self.solver.engine().marginalCovariance(C(0)))), 0.0))
        except (RuntimeError, IndexError):
            return None
        return self.calib.copy(), sd

    def _recalibrate_if_moved(self, before: tuple[np.ndarray, np.ndarray]) -> None:
        """After a contact update: if the calibration moved by more than ``online_restart_trigger``
        of its sigmas before the contact (``before``: estimate, sigma), the solver re-solves from
        the calibration restarts (:meth:`IncrementalSolver.calibration_restart`; full iSAM2 up to
        ``rescue_max_keyframes``, as the rescue) and the estimates follow a restart it takes."""
        import time

        c0, sd = before
        ok = sd > 0
        move = float(np.max(np.abs(self.calib - c0)[ok] / sd[ok])) if np.any(ok) else 0.0
        if move <= self.cfg.online_restart_trigger or (self.solver.isam is not None and len(self.kf_t) > self.cfg.rescue_max_keyframes):
            return
        t0 = time.perf_counter()
        rep, est = self.solver.calibration_restart(self.keyframe_graph, self.cfg.online_calib_restarts)
        if est is not None:
            for key in est.keys():
                if key != C(0):
                    self.kf_est[gtsam.Symbol(key).index()] = _pose_arr(est.atPose2(key))
            self.calib = np.asarray(est.atVector(C(0)))
        self.recalibrations.append({**(rep.summary() if rep is not None else {}), "t": float(self.kf_t[-1]), "move_sigmas": move,
                                    "taken": est is not None, "seconds": time.perf_counter() - t0})

    def _add_contact_factors(self, k: int, f: np.ndarray, t: float, pred: np.ndarray | None, hyps: list[Hypothesis]) -> None:
        # contacts on one face share the map normal's error (KeyframeGraph.face_normal_sigma)
        face, sn = self.keyframe_graph.face_normal_sigma(self.kf_est[k][:2], self._contact_sigma)
        for fac in self.keyframe_graph.contact_factors(k, f, normal_sigma=sn):
            self._add_factor(fac)
        own = None if face is None else (self.cfg.contact_normal_sigma if self._contact_sigma is None else self._contact_sigma)
        self.contacts.append(ContactRecord(t=t, k=k, direction=f.copy(), hypotheses=hyps, predicted=pred, normal_sigma=sn,
                                           face=face, own_sigma=own))

    def _update(self, extra: int = 0) -> None:
        import time

        t0 = time.perf_counter()
        calib = self.solver.update(self.keyframe_graph, self.kf_est, self.kf_cov, extra)
        if calib is not None:
            self.calib = calib
        self.update_times.append(time.perf_counter() - t0)
