"""The navigation controller: sensing, motion primitives and the consistency guards.

:class:`Controller` owns the robot's message stream and the one streaming IMU contact detector of
navigation: :meth:`Controller.feed` passes odometry and gyro yaw rates to the estimator, runs the
detector on the accelerometer and passes each detected contact to the estimator (the estimator's
own detector is never fed) at the detector's onset stamp (``NavConfig.contact_timing``; "pulse-end"
gives it at the end of its impact pulse, measured in the recent IMU by
:func:`graphbounce.smoother.timing.pulse_end_times`, without the pulse window a recorded run's
replay opens before it: see :class:`~graphbounce.nav.config.NavConfig`). The motion primitives drive a segment with pure pursuit on the
estimate (:meth:`Controller.goto`), drive into a wall at a bounce node (:meth:`Controller.bounce`)
and back off after a contact (:meth:`Controller.on_contact`).

Consistency guards (``NavConfig.consistency``): after a missed planned contact, the estimate was
further from the wall (along its normal) than it said, so the position covariance is inflated along
the wall normal by the distance driven past the expected contact, and its mean moved out along the
normal by the smallest offset that explains the miss (that distance times the cosine between the
approach and the normal); after a contact whose innovation is
surprising under the pre-contact covariance (Mahalanobis squared above ``consistency_gate``) the
covariance is inflated to cover the pre-contact prediction; after a contact the smoother could
explain by another pose almost as well (a hypothesis within ``alt_cost_gap`` of the best) that the
posterior covariance does not cover (Mahalanobis squared above the gate), it is inflated to the
moment-matched covariance of the mixture of those hypotheses (weights ``exp(-cost/2)``).
Each leaves the estimate "unconfirmed" until a later contact confirms it: consistent and
unambiguous, its innovation within ``confirm_gate``, from a prior no wider than
``confirm_prior_max``, and (in a planned bump) felt along the planned wall normal near the expected
distance; the loop does not declare arrival while unconfirmed. :meth:`Controller.confirm_wall`
picks the nearby wall whose contact removes the most uncertainty and that the robot meets wherever
in its uncertainty it truly is; :meth:`Controller.confirm_bump` bumps it. A planned bump is missed
only after driving ``bounce_overshoot`` (or ``miss_sigmas`` standard deviations along the approach,
at most ``max_overshoot``) past the expected contact. The guards' covariance arithmetic is in
:mod:`graphbounce.nav.guards`, the ray march and the wall choice in :mod:`graphbounce.nav.walls`.
Frames: map (m, rad); velocities in base_link.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between, compose, semi_major_sigma, wrap_angle
from graphbounce.detection import ContactDetector, DetectionConfig
from graphbounce.nav.config import NavConfig
from graphbounce.nav.estimators import Estimator
from graphbounce.nav.guards import face_update, mahalanobis2, mixture_cov
from graphbounce.nav.records import NavLog
from graphbounce.nav.robot import Robot
from graphbounce.nav.walls import first_wall_hit, wall_within
from graphbounce.run import ImuSeries, SensorBatch
from graphbounce.smoother.hypotheses import Hypothesis, contact_hypotheses, face_hypotheses, grid_step, pose_cost, same_face
from graphbounce.smoother.timing import PULSE_SEARCH_S, pulse_end_times

IMU_RING_S = 1.0  # s of accelerometer kept to measure a contact's pulse end (baseline + pulse search)


class Controller:
    """Sensing, motion primitives and consistency guards of one navigation run.

    Args:
        robot: the robot.
        estimator: the online estimator (fed by :meth:`feed` only).
        esdf: the map's ESDF (contact normals for backing off).
        cfg: loop parameters.
        drive: "omni" or "diff" (the controller's kinematics).
        mode: "bounce" or "shortest" (uncertainty-triggered replans only in bounce mode).
        detection: the IMU contact detector's configuration.
        log: where stamps, estimates, contacts and events go.
    """

    def __init__(self, robot: Robot, estimator: Estimator, esdf: ESDF, cfg: NavConfig, drive: str, mode: str,
                 detection: DetectionConfig | None, log: NavLog) -> None:
        self.robot = robot
        self.est = estimator
        self.esdf = esdf
        self.cfg = cfg
        self.drive = drive
        self.mode = mode
        self.log = log
        self.detector = ContactDetector(detection or DetectionConfig())
        self._ring: list[tuple[np.ndarray, np.ndarray]] = []  # recent (t, acc xy) blocks for the pulse end
        self.t_start = robot.now()
        self.hold_yaw: float | None = None
        self.contacts_seen = 0
        self.planned = 0
        self.missed = 0
        self.inflations = 0
        self.unconfirmed = False
        # inflations to apply: (extra position covariance (2, 2), shift (x, y[, yaw]), reason)
        self.pending: list[tuple[np.ndarray, np.ndarray, str]] = []
        self._pending_yaw_var = 0.0  # heading variance the next restart must have at least (rad^2)
        self._widen_only: list[int] = []  # indices of pending entries that widen without doubting the estimate
        self._pending_pose: tuple[np.ndarray, np.ndarray] | None = None  # (pose to reset to (map), odometry pose then)
        self._odom_pose = np.zeros(3)  # latest raw odometry pose (odom frame)
        self.confirm_bumps = 0
        self._aim: tuple[np.ndarray, float, float] | None = None  # (planned wall normal, expected distance m, sigma m) during a bounce
        self._driven = 0.0
        self.since_consistent = 0.0  # distance driven by the estimate since the last consistent contact (m)
        self._last_xy: np.ndarray | None = None
        self.odom_dist = 0.0  # distance driven by the odometry (m)
        self._odom_xy: np.ndarray | None = None
        self.wrong_face = 0  # contacts the estimator settled on a worse face than the prediction's best (corrected)
        self.ambiguous = 0  # contacts with an uncovered runner-up face
        self._refresh()

    # --- state -----------------------------------------------------------------------------------
    def _refresh(self) -> None:
        """Read the estimator's pose and position covariance once (after every change of the estimator)."""
        self.pose = np.asarray(self.est.current_pose(), float)
        self.cov = np.asarray(self.est.current_position_cov(), float)

    # --- sensing ---------------------------------------------------------------------------------
    def feed(self, batch: SensorBatch) -> int:
        """Feed odometry and gyro to the estimator, run the contact detector, add detected contacts.

        Returns:
            the number of new contacts.
        """
        odom, imu = batch.odom, batch.imu
        for j in range(len(odom)):
            self.est.add_odometry(float(odom.t[j]), odom.pose[j], odom.twist[j])
            xy = np.asarray(odom.pose[j][:2], float)
            if self._odom_xy is not None:
                self.odom_dist += float(np.hypot(*(xy - self._odom_xy)))
            self._odom_xy = xy
            self._odom_pose = np.asarray(odom.pose[j], float).copy()
        new = 0
        if len(imu):
            self.est.add_gyro(np.asarray(imu.t, float), np.asarray(imu.gyro, float)[:, 2])
            self._keep_imu(np.asarray(imu.t, float), np.asarray(imu.acc, float)[:, :2])
            for ev in self.detector.push(imu.t, imu.acc[:, :2]):
                t_c = float(ev.t) if self.cfg.contact_timing == "onset" else self._pulse_end(float(ev.t), np.asarray(ev.direction, float))
                self._contact(t_c, np.asarray(ev.direction, float),
                              float(ev.direction_sigma))
                self.log.detections.append((float(ev.t), np.asarray(ev.direction, float), float(ev.magnitude), float(ev.direction_sigma)))
                new += 1
        self.log.t.append(self.robot.now())
        self._refresh()
        pose = self.pose
        if self._last_xy is not None and not new:
            self.since_consistent += float(np.linalg.norm(pose[:2] - self._last_xy))
        self._last_xy = pose[:2].copy()
        self.log.est.append(pose.copy())
        self.log.cov.append(self.cov.copy())
        return new

    def _keep_imu(self, t: np.ndarray, acc: np.ndarray) -> None:
        """Append one IMU block (t (M,) s, acc (M, 2) m/s^2, base_link) to the ring; drop blocks older than
        ``IMU_RING_S`` before its last sample."""
        if len(t) == 0:
            return
        self._ring.append((t, acc))
        while len(self._ring) > 1 and self._ring[0][0][-1] < t[-1] - IMU_RING_S:
            self._ring.pop(0)

    def _pulse_end(self, t: float, direction: np.ndarray) -> float:
        """The end of the impact pulse (s) of a contact detected at onset ``t`` along ``direction``
        (base_link), from the IMU ring (``t`` itself where no clear pulse is found; at most the
        latest IMU stamp)."""
        if not self._ring:
            return t
        rt = np.concatenate([b[0] for b in self._ring])
        ra = np.concatenate([b[1] for b in self._ring])
        imu = ImuSeries(rt, ra, np.zeros((len(rt), 3)))
        end = float(pulse_end_times(imu, np.array([t]), direction.reshape(1, 2), search=PULSE_SEARCH_S)[0])
        return max(t, min(end, float(rt[-1])))  # not past the IMU received so far

    def face_hypotheses(self, pose: np.ndarray, cov: np.ndarray, yaw_var: float, direction: np.ndarray,
                        direction_sigma: float | None = None) -> tuple[list[Hypothesis], list[Hypothesis], float]:
        """Contact hypotheses of a contact felt along ``direction`` (base_link; the detector's direction
        1-sigma ``direction_sigma`` rad, None: unknown, sets its normal sigma) from the prediction
        ``pose`` (3,, map), ``cov`` (2, 2, m^2), ``yaw_var`` (rad^2): every hypothesis within
        ``hypothesis_gap`` of the best (at least 0.25 m apart), the best of each distinct wall face
        among them (both best first), and the search's grid step (m)."""
        f = np.asarray(direction, float).reshape(2)
        f = f / max(float(np.linalg.norm(f)), 1e-12)
        sd, sn, nsig = self.est.contact_model(direction_sigma)
        hyps = contact_hypotheses(self.esdf, pose, cov, yaw_var, f, sd, sn, nsig, max_alternatives=8, alt_cost_gap=self.cfg.hypothesis_gap)
        return hyps, face_hypotheses(self.esdf, hyps), grid_step(self.esdf, cov, nsig)

    def _contact(self, t: float, direction: np.ndarray, direction_sigma: float | None = None) -> None:
        """Pass one contact (with the detector's direction 1-sigma ``direction_sigma``, rad, or None) to
        the estimator and check it against the per-face hypotheses of the prior, scored with the
        contact's own normal sigma as the smoother scores it.

        The prior (the estimate, its position covariance and heading variance just before the
        contact) is searched for the best pose on every wall face that explains the contact
        (:meth:`face_hypotheses`). When the estimator settles on a position the prior explains
        worse than the best face by more than ``alt_cost_gap`` (e.g. a Gauss-Newton slide across a
        thin wall, or a contact attached without a search), its estimate is moved to the best face
        and its covariance widened to the hypotheses' mixture; when an alternative costs less than
        ``alt_cost_gap`` more and the posterior does not cover it, the covariance is widened to
        cover it (any hypothesis, also a second one on the same face); either leaves the estimate
        unconfirmed until a confirming contact. While a reset is pending (a second contact before
        the robot has settled, e.g. a re-detection of the same impact), the estimator's state this
        contact's prior comes from is already known wrong: the contact is not checked, and the
        pending reset stands.
        """
        pose_b = self.pose.copy()
        before = pose_b[:2]
        cov = self.cov.copy()
        # (an estimator without the consistency guards, e.g. the global localizer's, need not report it)
        yaw_var = float(self.est.current_yaw_var()) if self.cfg.consistency else 0.0
        k = self.est.add_contact(t, direction, direction_sigma)
        if k < 0 or not self.cfg.consistency:
            return
        if self._pending_pose is not None:
            self.log.events.append((self.robot.now(), "contact while a reset to the best face is pending: not checked"))
            return
        after = np.asarray(self.est.current_pose(), float)[:2]
        post = np.asarray(self.est.current_position_cov(), float)
        d = after - before
        nis = mahalanobis2(d, cov)
        now = self.robot.now()
        hyps, faces, step = self.face_hypotheses(pose_b, cov, yaw_var, direction, direction_sigma)
        f = np.asarray(direction, float).reshape(2)
        f = f / max(float(np.linalg.norm(f)), 1e-12)
        sd, sn, _ = self.est.contact_model(direction_sigma)
        best = faces[0]
        c_after = pose_cost(self.esdf, pose_b, cov, yaw_var, f, sd, sn, after, step)
        gap = self.cfg.alt_cost_gap
        if c_after > best.cost + gap and not same_face(self.esdf, best.pose, after):
            # the estimator settled on a face the prior explains clearly worse than the best one:
            # move it there, with the covariance of the faces' mixture about it
            self.wrong_face += 1
            sel = [h for h in hyps if h.cost - best.cost < gap]
            pts = np.array([h.pose[:2] for h in sel])
            costs = np.array([h.cost for h in sel])
            target = mixture_cov(pts, costs, face_update(self.esdf, cov, best.pose[:2], sd), best.pose[:2])
            extra = target - post
            self._pending_yaw_var = max(self._pending_yaw_var, yaw_var)
            # the estimate is reset to the best face's pose carried forward by the odometry since
            self._pending_pose = (np.asarray(best.pose, float).copy(), self._odom_pose.copy())
            self.pending.append((extra, np.zeros(2),
                                 f"contact settled {np.hypot(*(best.pose[:2] - after)):.2f} m from the best face (cost {c_after:.1f} vs {best.cost:.1f})"))
            return
        # hypotheses almost as likely as the best that the posterior does not already cover: the best
        # one included (the estimator may have settled near a runner-up, within the gap), and every
        # hypothesis, not one per face (along a rounded corner the normal pins the position, so two
        # points of one face can both explain the contact)
        alts = [h for h in hyps if h.cost - best.cost < gap
                and mahalanobis2(np.asarray(h.pose[:2]) - after, post) > self.cfg.consistency_gate]
        if (alts and self.cfg.flat_face_widen and nis <= self.cfg.consistency_gate and same_face(self.esdf, best.pose, after, 10.0, 0.05)
                and all(same_face(self.esdf, best.pose, h.pose, 10.0, 0.05) for h in alts)):
            # every alternative lies on the best face itself (a flat wall) and the estimator's jump is
            # consistent with the prior: the association is not in doubt, only the position along the wall, which the posterior claims more precisely than a
            # contact on that face can tell; widen it to the prior's update by that contact (no doubt)
            self.ambiguous += 1
            target = face_update(self.esdf, cov, best.pose[:2], sd)
            w, v = np.linalg.eigh(0.5 * ((target - post) + (target - post).T))
            extra = (v * np.clip(w, 0.0, None)) @ v.T
            self._widen_only.append(len(self.pending))
            self.pending.append((extra, np.zeros(2), f"contact on one flat face, {len(alts)} uncovered position(s) along it: widened along the wall"))
        elif alts:
            self.ambiguous += 1
            # the mixture of the estimator's answer (scored on the hypotheses' scale) and the uncovered ones
            pts = np.array([after] + [h.pose[:2] for h in alts])
            costs = np.array([c_after] + [h.cost for h in alts])
            extra = mixture_cov(pts, costs, post, after) - post
            self.pending.append((extra, np.zeros(2), f"contact ambiguous ({len(alts)} uncovered alternative(s), cost gap {alts[0].cost - c_after:+.1f})"))
        elif nis > self.cfg.consistency_gate:
            self.pending.append((np.outer(d, d), np.zeros(2), f"contact innovation {np.linalg.norm(d):.2f} m, NIS {nis:.1f} > {self.cfg.consistency_gate}"))
        elif (doubt := self._confirm_doubt(nis, cov, direction)) is not None:
            # consistent, but not enough to confirm the estimate: it narrows the estimate without
            # confirming it (a later contact may)
            if self.unconfirmed or self.since_consistent > 0.0:
                self.log.events.append((now, f"contact consistent (NIS {nis:.1f}) but {doubt}: not a confirmation"))
        else:
            if self.unconfirmed:
                self.log.events.append((now, f"contact consistent (NIS {nis:.1f}): estimate confirmed"))
            self.unconfirmed = False
            self.since_consistent = 0.0

    def _confirm_doubt(self, nis: float, prior_cov: np.ndarray, direction: np.ndarray) -> str | None:
        """Why a consistent contact does not confirm the estimate, or None when it does.

        It confirms when its innovation is within ``confirm_gate``, its prior position uncertainty
        within ``confirm_prior_max`` (under a wider prior the association itself may be wrong), and,
        during a planned bump, the felt force (rotated into map by the estimated heading) is within
        ``confirm_angle`` of the planned wall normal and the contact came within three standard
        deviations (plus 0.1 m) of the expected distance: the robot touched the wall it aimed at.
        """
        cfg = self.cfg
        if nis > cfg.confirm_gate:
            return f"innovation above {cfg.confirm_gate}"
        sig = float(semi_major_sigma(prior_cov))
        if sig > cfg.confirm_prior_max:
            return f"under a wide prior ({sig:.2f} m)"
        if self._aim is not None:
            n, expected, sigma_u = self._aim
            yaw = float(self.est.current_pose()[2])
            c, s_ = math.cos(yaw), math.sin(yaw)
            f = np.asarray(direction, float).reshape(2)
            fm = np.array([c * f[0] - s_ * f[1], s_ * f[0] + c * f[1]])
            fn = float(np.linalg.norm(fm))
            if fn > 1e-9 and float(fm @ n) / fn < math.cos(math.radians(cfg.confirm_angle)):
                return f"felt at {math.degrees(math.acos(max(-1.0, min(1.0, float(fm @ n) / fn)))):.0f} deg from the planned wall normal"
            if abs(self._driven - expected) > 3.0 * sigma_u + 0.1:
                return f"met {self._driven - expected:+.2f} m from where the planned wall should be"
        return None

    def apply_pending(self) -> None:
        """Apply the inflations the guards collected (after the robot has settled and backed off)."""
        if not self.pending:
            return
        extra = sum(e for e, _, _ in self.pending)
        shift = sum(np.pad(np.asarray(m, float), (0, 3 - len(m))) for _, m, _ in self.pending)
        if self._pending_pose is not None:
            ref, odo = self._pending_pose
            now_pose = compose(ref, between(odo, self._odom_pose))
            cur = np.asarray(self.est.current_pose(), float)
            shift = shift + np.array([*(now_pose[:2] - cur[:2]), float(wrap_angle(float(now_pose[2]) - float(cur[2])))])
            self._pending_pose = None
        self.est.inflate(extra, shift, self._pending_yaw_var or None)
        self._pending_yaw_var = 0.0
        self._refresh()
        self.inflations += 1
        if any(i not in self._widen_only for i in range(len(self.pending))):
            self.unconfirmed = True
        self._widen_only = []
        unc = float(semi_major_sigma(self.cov))
        self.log.events.append((self.robot.now(), "inflate covariance (" + "; ".join(r for _, _, r in self.pending) + f"): uncertainty now {unc:.3f} m"))
        self.pending = []

    def step(self, vx_world: float, vy_world: float, yaw_target: float | None) -> int:
        """One control period with a desired map-frame velocity (m/s); returns new contacts."""
        pose = self.pose
        c, s = math.cos(pose[2]), math.sin(pose[2])
        bx = c * vx_world + s * vy_world
        by = -s * vx_world + c * vy_world
        if self.drive == "diff":
            speed = math.hypot(vx_world, vy_world)
            heading = math.atan2(vy_world, vx_world) if speed > 1e-9 else (yaw_target if yaw_target is not None else pose[2])
            err = float(wrap_angle(heading - pose[2]))
            wz = max(-1.5, min(1.5, 2.5 * err))
            fwd = speed * max(0.0, math.cos(err)) if abs(err) < 0.5 else 0.0
            bx, by = fwd, 0.0
        else:
            target = self.hold_yaw if yaw_target is None else yaw_target
            wz = 0.0 if target is None else max(-1.0, min(1.0, 2.0 * float(wrap_angle(target - pose[2]))))
        return self.feed(self.robot.command(bx, by, wz, self.cfg.control_dt))

    def elapsed(self) -> float:
        """Robot time since the start (s)."""
        return self.robot.now() - self.t_start

    # --- motions ---------------------------------------------------------------------------------
    def goto(self, target: np.ndarray, prev: np.ndarray, pred: tuple[float, float] | None = None) -> tuple[bool, int]:
        """Drive along segment prev->target until the estimate is within tolerance.

        Args:
            target, prev: segment end and start (map, m).
            pred: predicted uncertainty (m) at the segment's start and end; when given, the drive
                stops early (returns not ok) once the estimate's uncertainty exceeds the prediction,
                interpolated along the segment, by ``replan_margin``.

        Returns:
            (reached, contacts).
        """
        cfg = self.cfg
        contacts = 0
        seg = target - prev
        seg_len = float(np.linalg.norm(seg))
        u = seg / seg_len if seg_len > 1e-9 else np.zeros(2)
        limit = self.elapsed() + 3.0 * (seg_len + 1.0) / cfg.speed + 10.0
        while True:
            p = self.pose[:2]
            d = target - p
            dist = float(np.linalg.norm(d))
            if dist < cfg.arrive_tolerance:
                return True, contacts
            if self.elapsed() > cfg.max_duration or self.elapsed() > limit:
                return False, contacts
            # pure pursuit on the segment: project, then aim lookahead ahead (clamped at target)
            s_proj = float(np.clip((p - prev) @ u, 0.0, seg_len)) if seg_len > 1e-9 else 0.0
            aim = prev + u * min(seg_len, s_proj + cfg.lookahead) if seg_len > 1e-9 else target
            if float(np.linalg.norm(target - p)) < cfg.lookahead:
                aim = target
            v = aim - p
            nv = float(np.linalg.norm(v))
            speed = min(cfg.speed, 1.5 * dist + 0.03)
            vw = v / nv * speed if nv > 1e-9 else np.zeros(2)
            n = self.step(float(vw[0]), float(vw[1]), None)
            if n:
                contacts += n
                self.on_contact(planned=False)
                return False, contacts  # unplanned contact: replan from here
            if pred is not None and self.mode == "bounce" and seg_len > 1e-9:
                frac = min(1.0, s_proj / seg_len)
                expected = pred[0] + (pred[1] - pred[0]) * frac
                unc = float(semi_major_sigma(self.cov))
                if unc > expected + cfg.replan_margin:
                    self.log.events.append((self.robot.now(), f"uncertainty {unc:.3f} m exceeds predicted {expected:.3f} m mid-segment: replan"))
                    return False, contacts

    def bounce(self, target: np.ndarray, normal: np.ndarray) -> tuple[bool, int]:
        """Drive towards the bounce point (map, m) and past it into the wall until a contact or a miss.

        A miss (no contact within the expected distance plus the overshoot: ``bounce_overshoot``, or
        ``miss_sigmas`` standard deviations along the approach up to ``max_overshoot``) inflates the
        covariance along the approach (consistency guard) and, with ``miss_free_space``, adds a
        free-space observation. A bounce that neither contacts nor misses within three times its
        driving time (plus 10 s) has stalled: the robot backs off and the covariance is inflated
        isotropically (three standard deviations along the approach, at least 0.2 m).
        """
        cfg = self.cfg
        self.planned += 1
        p0 = self.pose[:2].copy()
        d = target - p0
        expected = float(np.linalg.norm(d))
        u = d / expected if expected > 1e-9 else -np.asarray(normal, float)
        sigma_u = math.sqrt(max(float(u @ self.cov @ u), 0.0))
        overshoot = max(cfg.bounce_overshoot, min(cfg.miss_sigmas * sigma_u, cfg.max_overshoot))
        nrm0 = np.asarray(normal, float).reshape(2)
        nn0 = float(np.linalg.norm(nrm0))
        self._aim = (nrm0 / nn0, expected, sigma_u) if nn0 > 1e-9 else None
        try:
            return self._bounce(target, normal, p0, expected, u, overshoot)
        finally:
            self._aim = None

    def _bounce(self, target: np.ndarray, normal: np.ndarray, p0: np.ndarray, expected: float, u: np.ndarray, overshoot: float) -> tuple[bool, int]:
        """The drive of :meth:`bounce` (approach direction ``u``, contact expected ``expected`` m ahead)."""
        cfg = self.cfg
        # distance driven by the odometry (a jump of the estimate, e.g. a free-space factor pushing
        # it out of an obstacle, is not driving)
        odo0 = self.odom_dist
        limit = self.elapsed() + 3.0 * (expected + overshoot) / cfg.speed + 10.0
        while True:
            p = self.pose[:2]
            driven = self.odom_dist - odo0
            self._driven = driven
            if self.elapsed() > limit and cfg.consistency:
                # no contact and no progress (pushing against something the detector did not feel,
                # or blocked): the estimate's motion no longer tells where the robot is
                self.missed += 1
                sig_u = math.sqrt(max(float(u @ self.cov @ u), 0.0))
                s_iso = max(3.0 * sig_u, 0.2)
                self.log.events.append((self.robot.now(), f"bounce towards ({target[0]:.2f}, {target[1]:.2f}) stalled after {driven:.2f} m of {expected:.2f} m"))
                self._back_off(-u)
                self.feed(self.robot.command(0.0, 0.0, 0.0, cfg.settle))
                self.pending.append((s_iso**2 * np.eye(2), np.zeros(2), f"stalled bounce: sigma {s_iso:.2f} m"))
                return False, 0
            if driven > expected + overshoot or self.elapsed() > cfg.max_duration:
                self.missed += 1
                self.log.events.append((self.robot.now(), f"planned contact at ({target[0]:.2f}, {target[1]:.2f}) missed"))
                self.feed(self.robot.command(0.0, 0.0, 0.0, cfg.settle))
                if cfg.miss_free_space:
                    self.est.add_free_space_observation(None, cfg.miss_margin)
                    self._refresh()
                if cfg.consistency:
                    # the wall was further along its normal than the estimate said: inflate along the normal
                    nrm = np.asarray(normal, float).reshape(2)
                    nn = float(np.linalg.norm(nrm))
                    nrm = nrm / nn if nn > 1e-9 else u
                    over = max(driven - expected, 1e-3)
                    s_n = cfg.miss_sigma if cfg.miss_sigma is not None else over
                    nn_t = np.outer(nrm, nrm)
                    extra = s_n**2 * nn_t + cfg.miss_lateral_sigma**2 * (np.eye(2) - nn_t)
                    # the truth is at least this much further out along the normal than the estimate
                    bound = min(over * abs(float(nrm @ u)), s_n)
                    self.pending.append((extra, bound * nrm, f"missed contact: >= {bound:.2f} m further out, sigma {s_n:.2f} m along the wall normal"))
                return False, 0
            aim = target + u * 1.0  # a point behind the wall along the approach line
            v = aim - p
            nv = float(np.linalg.norm(v))
            vw = v / nv * cfg.speed if nv > 1e-9 else u * cfg.speed
            n = self.step(float(vw[0]), float(vw[1]), None)
            if n:
                self.on_contact(planned=True, normal=normal)
                return True, n

    def confirm_wall(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The nearby wall to bump for a confirming contact (:meth:`wall_within` ``confirm_range``, else twice it), or None."""
        for rng in (self.cfg.confirm_range, 2.0 * self.cfg.confirm_range):
            pick = self.wall_within(rng)
            if pick is not None:
                return pick
        return None

    def wall_within(self, range_m: float) -> tuple[np.ndarray, np.ndarray, float] | None:
        """:func:`graphbounce.nav.walls.wall_within` from the current estimate and its position covariance."""
        return wall_within(self.esdf, self.pose[:2], self.cov, range_m)

    def ray(self, p: np.ndarray, u: np.ndarray, step: float, rng: float) -> tuple[float, np.ndarray] | None:
        """:func:`first_wall_hit` on this controller's ESDF."""
        return first_wall_hit(self.esdf, p, u, step, rng)

    def confirm_bump(self, why: str = "confirming") -> bool:
        """Bump the wall :meth:`confirm_wall` picks (a confirming contact at the goal, or a recovery
        bump on the way); False when there is none."""
        pick = self.confirm_wall()
        if pick is None:
            return False
        q, n, dist = pick
        self.confirm_bumps += 1
        self.log.events.append((self.robot.now(), f"{why} bump of the wall at ({q[0]:.2f}, {q[1]:.2f}), {dist:.2f} m away, normal ({n[0]:.2f}, {n[1]:.2f})"))
        self.bounce(q, n)
        return True

    def _back_off(self, direction: np.ndarray) -> None:
        """Drive ``config.backoff`` m along the unit ``direction`` (map frame) at half speed."""
        cfg = self.cfg
        steps = int(math.ceil(cfg.backoff / (0.5 * cfg.speed * cfg.control_dt)))
        for _ in range(steps):
            self.step(float(direction[0] * 0.5 * cfg.speed), float(direction[1] * 0.5 * cfg.speed), None)

    def on_contact(self, planned: bool, normal: np.ndarray | None = None) -> None:
        """Record a contact, settle, and back off along the (estimated) normal."""
        cfg = self.cfg
        pose = self.pose
        self.contacts_seen += 1
        self.log.contacts.append({"t": self.robot.now(), "est_xy": pose[:2].copy(), "planned": planned})
        self.feed(self.robot.command(0.0, 0.0, 0.0, cfg.settle))
        pose = self.pose
        n, _ = self.esdf.normal(pose[:2])
        nn = float(np.linalg.norm(n))
        nrm = n / nn if nn > 0.3 else (np.asarray(normal, float) if normal is not None else np.zeros(2))
        self._back_off(nrm)
        self.feed(self.robot.command(0.0, 0.0, 0.0, cfg.control_dt))
