"""The estimators the navigation loop drives, and the consistency wrapper around the online smoother.

The loop owns contact detection: it runs the one streaming IMU contact detector and passes each
contact to :meth:`Estimator.add_contact`; estimators never run a detector of their own (the loop
feeds them odometry, gyro yaw rates and contacts, never raw accelerometer samples).

* :class:`DeadReckoningEstimator`: odometry composed from the known start, covariance grown by the
  shared :class:`~graphbounce.core.noise.OdometryNoise` (the "shortest-odom" baseline).
* :class:`ConsistentSmoother`: an :class:`~graphbounce.smoother.online.OnlineSmoother` behind the
  same interface, plus :meth:`ConsistentSmoother.inflate`: when the loop learns that the smoother's
  covariance is too small (a missed planned contact, a surprising or ambiguous contact), the
  smoother is restarted from its current estimate with the inflated covariance as the prior, so the
  next contact's hypothesis search (which spans the prior's uncertainty region) sees the
  alternatives and the planner plans from a covariance that covers them.

Frames: poses in ``map`` (x, y, yaw; m, rad); position covariances 2x2 in ``map`` (m^2).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from graphbounce.core.geometry import between, compose, rot2, wrap_angle
from graphbounce.core.noise import OdometryNoise
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.online import OnlineSmoother


class Estimator(Protocol):
    """The online estimator interface the loop uses."""

    @property
    def contacts_detected(self) -> int: ...

    def add_odometry(self, t: float, pose_odom: np.ndarray, twist: np.ndarray | None = None) -> None: ...

    def add_gyro(self, t: np.ndarray, wz: np.ndarray) -> None: ...

    def add_contact(self, t: float, direction_body: np.ndarray, direction_sigma: float | None = None) -> int: ...

    def add_free_space_observation(self, t: float | None = None, margin: float = 0.0) -> int: ...

    def current_pose(self) -> np.ndarray: ...

    def current_position_cov(self) -> np.ndarray: ...

    def current_yaw_var(self) -> float: ...

    def contact_model(self, direction_sigma: float | None = None) -> tuple[float, float, float]: ...

    def inflate(self, extra_cov: np.ndarray, shift: np.ndarray | None = None, yaw_var: float | None = None) -> None: ...

    def last_contact(self) -> Any: ...


class DeadReckoningEstimator:
    """Odometry composed from the known start, with covariance grown by :class:`OdometryNoise`.

    Ignores the gyro and contacts (the "shortest-odom" baseline).
    """

    def __init__(self, initial_pose: np.ndarray, initial_cov: np.ndarray | None = None, noise: OdometryNoise | None = None) -> None:
        self.initial_pose = np.asarray(initial_pose, dtype=float).reshape(3)
        self.noise = noise or OdometryNoise()
        c = np.asarray(initial_cov, dtype=float) if initial_cov is not None else np.diag([1e-4, 1e-4, 1e-4])
        self._cov = c[:2, :2].copy()
        self._yaw_var = float(c[2, 2])
        self._odom0: np.ndarray | None = None
        self._last: tuple[float, np.ndarray] | None = None
        self._pose = self.initial_pose.copy()

    @property
    def contacts_detected(self) -> int:
        """Always 0: dead reckoning uses no contacts."""
        return 0

    def add_odometry(self, t: float, pose_odom: np.ndarray, twist: np.ndarray | None = None) -> None:
        """Feed one odometry message (odom frame)."""
        p = np.asarray(pose_odom, dtype=float)
        if self._odom0 is None or self._last is None:
            self._odom0 = p.copy()
            self._last = (float(t), p.copy())
            return
        t0, p0 = self._last
        dist = float(np.hypot(*(p[:2] - p0[:2])))
        self._cov = self._cov + self.noise.position_cov(dist, max(float(t) - t0, 0.0))
        self._last = (float(t), p.copy())
        self._pose = compose(self.initial_pose, between(self._odom0, p))

    def add_gyro(self, t: np.ndarray, wz: np.ndarray) -> None:
        """Ignored (the odometry heading is used as it is)."""

    def add_contact(self, t: float, direction_body: np.ndarray, direction_sigma: float | None = None) -> int:
        """Ignored (returns -1): dead reckoning uses no contacts."""
        return -1

    def add_free_space_observation(self, t: float | None = None, margin: float = 0.0) -> int:
        """Ignored (returns -1)."""
        return -1

    def current_pose(self) -> np.ndarray:
        """(3,) pose in map."""
        return self._pose.copy()

    def current_position_cov(self) -> np.ndarray:
        """(2, 2) position covariance in map (m^2)."""
        return self._cov.copy()

    def current_yaw_var(self) -> float:
        """Heading variance (rad^2): the start's (dead reckoning does not grow it)."""
        return self._yaw_var

    def contact_model(self, direction_sigma: float | None = None) -> tuple[float, float, float]:
        """(contact distance sigma m, normal sigma rad, hypothesis search half-width in sigmas) of a
        contact whose direction has the detector's 1-sigma ``direction_sigma`` (rad; None: unknown), in
        the smoother's default configuration (:func:`contact_model`)."""
        return contact_model(SmootherConfig(), direction_sigma)

    def inflate(self, extra_cov: np.ndarray, shift: np.ndarray | None = None, yaw_var: float | None = None) -> None:
        """Add ``extra_cov`` (2, 2, map, m^2) to the position covariance and ``shift[:2]`` (m) to the
        position (a heading shift and ``yaw_var`` are ignored: dead reckoning keeps the odometry heading)."""
        self._cov = self._cov + np.asarray(extra_cov, float).reshape(2, 2)
        if shift is not None:
            sh = np.asarray(shift, float).reshape(-1)[:2]
            self.initial_pose[:2] += sh
            self._pose[:2] += sh

    def last_contact(self) -> None:
        """Always None: no contacts enter dead reckoning."""
        return None


def contact_model(cfg: SmootherConfig, direction_sigma: float | None = None) -> tuple[float, float, float]:
    """(contact distance sigma m, normal sigma rad, hypothesis search half-width in sigmas) that the
    smoother configured by ``cfg`` gives a contact whose direction has the detector's 1-sigma
    ``direction_sigma`` (rad; None or NaN: unknown): the normal sigma is
    :meth:`SmootherConfig.contact_normal_sigma_of`'s, or ``contact_normal_sigma`` without one."""
    sn = cfg.contact_normal_sigma_of(direction_sigma)
    return float(cfg.contact_distance_sigma), float(cfg.contact_normal_sigma if sn is None else sn), float(cfg.hypothesis_sigmas)


def free_point(esdf: Any, xy: np.ndarray, margin: float = 0.02, steps: int = 8) -> np.ndarray:
    """``xy`` (2,, map, m) if it is free (ESDF >= 0), else the point reached by stepping out along
    the ESDF normal until the ESDF is ``margin`` (at most ``steps`` steps; the robot's centre is
    always in free space, so an estimate inside an obstacle is moved to the nearest free point)."""
    p = np.asarray(xy, float).reshape(2).copy()
    for _ in range(steps):
        d, _ = esdf.query(p[None, :])
        d0 = float(np.asarray(d).reshape(-1)[0])
        if d0 >= 0.0:
            return p
        n, _ = esdf.normal(p[None, :])
        n = np.asarray(n, float).reshape(2)
        nn = float(np.linalg.norm(n))
        if nn < 1e-6:
            return np.asarray(xy, float).reshape(2).copy()
        p = p + n / nn * (margin - d0)
    d, _ = esdf.query(p[None, :])
    return p if float(np.asarray(d).reshape(-1)[0]) >= 0.0 else np.asarray(xy, float).reshape(2).copy()


class ConsistentSmoother:
    """An :class:`~graphbounce.smoother.online.OnlineSmoother` the loop can inflate.

    Args:
        smoother: the online smoother, initialised at the known start; built with
            ``detect_from_imu=False`` or not, its own detector is never fed (the loop passes contacts).
        restart: apply :meth:`inflate` by restarting the smoother from the current estimate with the
            inflated prior (True), or only add the inflation to the reported covariance (False).

    Attributes:
        smoother: the current :class:`OnlineSmoother` (a new one after each restart).
        smoothers: every smoother used, oldest first.
        extra_cov: (2, 2) inflation added to the reported covariance (map, m^2; only without restart).
    """

    def __init__(self, smoother: OnlineSmoother, restart: bool = True) -> None:
        self.smoother = smoother
        self.smoothers = [smoother]
        self.restart = bool(restart)
        self.extra_cov = np.zeros((2, 2))
        self._detected0 = 0
        self._last_odom: tuple[float, np.ndarray, np.ndarray | None] | None = None
        self._last_good: tuple[np.ndarray, np.ndarray] | None = None
        self.solver_failures = 0

    @property
    def contacts_detected(self) -> int:
        """Contacts passed in so far (over every restart)."""
        return self._detected0 + int(self.smoother.contacts_detected)

    @property
    def free_space_keys(self) -> list[int]:
        """Keyframes with a free-space observation in the current smoother."""
        return list(self.smoother.free_space_keys)

    def add_odometry(self, t: float, pose_odom: np.ndarray, twist: np.ndarray | None = None) -> None:
        """Feed one odometry message (odom frame; twist in base_link)."""
        self._last_odom = (float(t), np.asarray(pose_odom, float).copy(), None if twist is None else np.asarray(twist, float).copy())
        try:
            self.smoother.add_odometry(t, pose_odom, twist)
        except RuntimeError:  # gtsam: indeterminate linear system
            self._recover()

    def add_gyro(self, t: np.ndarray, wz: np.ndarray) -> None:
        """Feed gyro yaw rates (rad/s) when the smoother fuses the gyro heading."""
        if self.smoother.fuse_gyro:
            self.smoother.add_gyro(t, wz)

    def add_contact(self, t: float, direction_body: np.ndarray, direction_sigma: float | None = None) -> int:
        """A contact (stamp s, base_link force direction, the detector's direction 1-sigma rad or None);
        returns the smoother's keyframe or -1. The smoother turns ``direction_sigma`` into the
        contact's normal-factor sigma as it does for a recorded run."""
        try:
            return int(self.smoother.add_contact(t, direction_body, direction_sigma))
        except RuntimeError:  # gtsam: indeterminate linear system
            self._recover()
            return -1

    def add_free_space_observation(self, t: float | None = None, margin: float = 0.0) -> int:
        """The robot is in free space now (ESDF >= ``margin`` m)."""
        return int(self.smoother.add_free_space_observation(t, margin))

    def current_pose(self) -> np.ndarray:
        """(3,) current pose in map."""
        return np.asarray(self.smoother.current_pose(), float)

    def current_position_cov(self) -> np.ndarray:
        """(2, 2) current position covariance in map (m^2), including any inflation."""
        cov = np.asarray(self.smoother.current_position_cov(), float) + self.extra_cov
        self._last_good = (np.asarray(self.smoother.current_pose(), float).copy(), cov.copy())
        return cov

    def current_yaw_var(self) -> float:
        """Heading variance (rad^2) of the current pose."""
        return float(self.smoother.current_yaw_var())

    def contact_model(self, direction_sigma: float | None = None) -> tuple[float, float, float]:
        """(contact distance sigma m, normal sigma rad, hypothesis search half-width in sigmas) the
        smoother gives a contact whose direction has the detector's 1-sigma ``direction_sigma`` (rad;
        None: unknown) (:func:`contact_model`)."""
        return contact_model(self.smoother.cfg, direction_sigma)

    def _recover(self) -> None:
        """The smoother's solver failed (gtsam raised an indeterminate linear system): restart it from
        the last pose and covariance the loop read, counted in ``solver_failures``."""
        self.solver_failures += 1
        if self._last_good is None or self._last_odom is None:
            raise
        pose, pmap = self._last_good
        old = self.smoother
        self._start_new(old, pose, pmap, 0.01)

    def _start_new(self, old: OnlineSmoother, pose: np.ndarray, pmap: np.ndarray, yaw_var: float) -> None:
        r = rot2(float(pose[2]))
        cov3 = np.zeros((3, 3))
        cov3[:2, :2] = r.T @ pmap @ r
        cov3[2, 2] = float(yaw_var)
        cov3 = 0.5 * (cov3 + cov3.T) + np.eye(3) * 1e-9
        new = OnlineSmoother(old.esdf, pose, cov3, old.cfg, mode=old.mode)
        # the prior is the old posterior: its faces' shared normal error is in it already
        new.keyframe_graph.prior_faces = old.keyframe_graph.informed_faces()
        assert self._last_odom is not None
        t, odom, twist = self._last_odom
        new.add_odometry(t, odom, twist)
        self._detected0 += int(old.contacts_detected)
        self.extra_cov = np.zeros((2, 2))
        self.smoother = new
        self.smoothers.append(new)

    def last_contact(self) -> Any:
        """The latest :class:`~graphbounce.smoother.online.ContactRecord` of the current smoother, or None."""
        cs = self.smoother.contacts
        return cs[-1] if cs else None

    def inflate(self, extra_cov: np.ndarray, shift: np.ndarray | None = None, yaw_var: float | None = None) -> None:
        """Make the position covariance larger by ``extra_cov`` (2, 2, map, m^2) and move the pose by
        ``shift`` ((2,) m, or (3,) m, m, rad with a heading change); the restart's heading variance
        is at least ``yaw_var`` (rad^2) when given.

        With ``restart``: a new smoother starts at the current pose plus ``shift`` with the current
        covariance plus ``extra_cov`` as its prior (heading variance kept; body-frame tangent), fed
        from the latest odometry message on. Without: only the reported covariance grows (the shift
        is dropped: the smoother's estimate cannot be moved from outside).
        """
        extra = np.asarray(extra_cov, float).reshape(2, 2)
        if not self.restart or self._last_odom is None:
            self.extra_cov = self.extra_cov + extra
            return
        old = self.smoother
        pose = np.asarray(old.current_pose(), float).copy()
        if shift is not None:
            sh = np.asarray(shift, float).reshape(-1)
            pose[:2] += sh[:2]
            if len(sh) > 2:
                pose[2] = float(wrap_angle(float(pose[2]) + float(sh[2])))
        pose[:2] = free_point(old.esdf, pose[:2])
        pmap = np.asarray(old.current_position_cov(), float) + self.extra_cov + extra
        yv = float(old.current_yaw_var())
        self._start_new(old, pose, pmap, max(yv, float(yaw_var)) if yaw_var is not None else yv)
