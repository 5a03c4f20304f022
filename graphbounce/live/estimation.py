"""The estimation side of ``live``: merged odometry and IMU into the online smoother, with the
streaming contact detector, pulse-end contact timing, the heading-source decision and
re-initialisation from a new initial pose.

As offline ``localize_run``: a detected contact enters the graph at the end of its impact pulse
(``SmootherConfig.contact_timing = "pulse-end"``, measured in the IMU, so it is given to the smoother
once the IMU has reached the pulse-end search span past the onset); the heading source (wheels or
gyro) comes from the profile, or, with ``heading_source: auto``, is decided from the first
``heading_window`` s of data (held, then replayed). IMU samples reach the detector in blocks of
``imu_block_s`` s before the odometry message that follows, and the gyro (when the odometry heading
comes from the wheels) before every odometry message.

Before an initial pose nothing is estimated; the last ``prestart_buffer`` s of samples are kept and
replayed from the pose's stamp. A later initial pose starts a new segment (a new smoother from that
pose, as AMCL re-initialises); :meth:`Estimation.trajectory` joins the segments.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.detection import ContactDetector, DetectionConfig
from graphbounce.live.config import LiveConfig
from graphbounce.live.ingest import ImuBlock
from graphbounce.live.publish import Outputs
from graphbounce.run import ImuSeries, OdomSeries
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.gyro import detect_heading_source
from graphbounce.smoother.online import OnlineSmoother
from graphbounce.smoother.preintegration import densify
from graphbounce.smoother.timing import PULSE_SEARCH_S, pulse_end_times

_RING_S = 1.0  # IMU kept for the pulse ends (s; at least _RING_N samples)
_RING_N = 64


@dataclass
class Segment:
    """One smoother run between initial poses."""

    sm: OnlineSmoother | None  # None while the heading source is being decided
    detector: ContactDetector
    t_start: float | None
    source: str
    odom_t: list = field(default_factory=list)
    odom_pose: list = field(default_factory=list)
    contacts: int = 0
    imu: list = field(default_factory=list)  # ImuBlocks not yet given to the detector
    gyro: list = field(default_factory=list)  # ImuBlocks whose yaw rates are not yet given to the smoother
    pending: list = field(default_factory=list)  # detected contacts waiting for their pulse end: (event, recv)
    ring: deque = field(default_factory=deque)  # recent ImuBlocks for the pulse ends
    ring_n: int = 0  # samples in ring
    init: tuple = (None, None)  # initial pose and covariance
    pre_odom: ImuBlock | None = None  # the last IMU block before the first odometry (it may reach past that stamp)

    def imu_span(self) -> float:
        """Stamp span of the IMU waiting for the detector (s)."""
        return float(self.imu[-1].t[-1] - self.imu[0].t[0]) if self.imu else 0.0


class Estimation:
    """Feeds the smoother and the detector and publishes through :class:`~graphbounce.live.publish.Outputs`.

    Args:
        esdf: the map's ESDF (robot-radius inflated).
        cfg: :class:`LiveConfig`.
        smoother_cfg: :class:`SmootherConfig` (its own IMU detector off: detection runs here).
        detection_cfg: :class:`DetectionConfig` of the streaming detector.
        out: the publishers.
        offset: internal timeline minus publisher clock (s) of a topic (for output stamps).
        status: one-line status messages.
    """

    def __init__(self, esdf: ESDF, cfg: LiveConfig, smoother_cfg: SmootherConfig, detection_cfg: DetectionConfig,
                 out: Outputs, offset: Callable[[str | None], float], status: Callable[[str], None]) -> None:
        self.esdf, self.cfg, self.smoother_cfg, self.detection_cfg = esdf, cfg, smoother_cfg, detection_cfg
        self.out, self.offset, self.status = out, offset, status
        self.heading: dict[str, Any] | None = None
        if smoother_cfg.heading_source != "auto":
            self.heading = {"used": smoother_cfg.heading_source, "decided_by": "profile (smoother.heading_source)"}
        self._hold: list[tuple[str, float, Any, float]] = []  # samples held until the heading is decided
        self._hold_t0: float | None = None  # first held odometry stamp
        self._recent: deque[tuple[str, float, Any, float]] = deque()  # the last prestart_buffer s
        self.segments: list[Segment] = []
        self.reinitialisations = 0
        self.last_odom: tuple[float, np.ndarray, np.ndarray] | None = None  # (t internal, used pose, raw pose)
        self._replaying = False
        self._window = float(detection_cfg.window)

    # --- from the merge ----------------------------------------------------------------------------
    def on_odom(self, t: float, used: np.ndarray, twist: np.ndarray, raw: np.ndarray, t_recv: float) -> None:
        """One odometry message in stamp order (see :class:`~graphbounce.live.ingest.Intake`)."""
        payload = (used, twist, raw)
        self._keep_recent(("odom", t, payload, t_recv), t)
        if not self.segments:
            self.last_odom = (t, used, raw)
            return
        self._feed("odom", t, payload, t_recv)

    def on_imu(self, b: ImuBlock) -> None:
        """IMU samples in stamp order."""
        t = float(b.t[-1])
        self._keep_recent(("imu", t, b, 0.0), t)
        if self.segments:
            self._feed("imu", t, b, 0.0)

    def _keep_recent(self, item: tuple[str, float, Any, float], t: float) -> None:
        rec = self._recent
        rec.append(item)
        lim = t - self.cfg.prestart_buffer
        while rec and rec[0][1] < lim:
            rec.popleft()

    def _feed(self, kind: str, t: float, payload: Any, t_recv: float) -> None:
        seg = self.segments[-1]
        if seg.sm is None:  # heading source not decided yet: hold the sample
            self._hold.append((kind, t, payload, t_recv))
            if kind == "odom":
                if self._hold_t0 is None:
                    self._hold_t0 = t
                if t - self._hold_t0 >= self.cfg.heading_window:
                    self._decide_heading()
            return
        if kind == "odom":
            self._feed_odom(seg, t, payload, t_recv)
        else:
            self._feed_imu(seg, payload)

    def _feed_odom(self, seg: Segment, t: float, payload: tuple[np.ndarray, np.ndarray, np.ndarray], t_recv: float) -> None:
        sm = seg.sm
        assert sm is not None
        if seg.gyro:  # wheel-only odometry heading: the smoother fuses the IMU yaw rate up to this stamp
            g = ImuBlock.join(seg.gyro)  # (only collected when the smoother fuses the gyro)
            k = int(np.searchsorted(g.t, t, side="left"))  # a block may reach the stamp or past it: keep those for later
            if k:
                sm.add_gyro(g.t[:k], g.wz[:k])
            seg.gyro = [g.select(slice(k, None))] if k < len(g) else []
        if seg.imu and seg.imu_span() >= self.cfg.imu_block_s:
            self._flush_imu(seg)
        used, twist, raw = payload
        nk = sm.num_keyframes
        first = not seg.odom_t
        sm.add_odometry(t, used, twist)
        seg.odom_t.append(t)
        seg.odom_pose.append(used)
        if first and seg.pre_odom is not None:  # the part of a block that came after this first stamp, as samples would
            b, seg.pre_odom = seg.pre_odom, None
            k = int(np.searchsorted(b.t, t, side="left"))  # samples at the stamp come after it (the merge's order)
            if k < len(b):
                seg.imu.append(b.select(slice(k, None)))
                if sm.fuse_gyro:
                    seg.gyro.append(seg.imu[-1])
        self.last_odom = (t, used, raw)
        if sm.num_keyframes > nk or self.out.due():
            self._publish_pose(t_recv, False)

    def _feed_imu(self, seg: Segment, b: ImuBlock) -> None:
        ring = seg.ring
        ring.append(b)
        seg.ring_n += len(b)
        if seg.pending:
            self._resolve_contacts(seg, False)
        lim = float(b.t[-1]) - _RING_S
        while len(ring) > 1 and seg.ring_n - len(ring[0]) >= _RING_N and ring[0].t[-1] < lim:
            seg.ring_n -= len(ring.popleft())
        if not seg.odom_t:
            seg.pre_odom = b  # no odometry in this segment yet: the smoother cannot place a contact
            return
        seg.imu.append(b)
        if seg.sm is not None and seg.sm.fuse_gyro:
            seg.gyro.append(b)
        if seg.imu_span() >= 2.0 * self.cfg.imu_block_s:  # odometry late or absent: do not stall detection
            self._flush_imu(seg)

    def _flush_imu(self, seg: Segment) -> None:
        b = ImuBlock.join(seg.imu)
        seg.imu = []
        events = seg.detector.push(b.t, b.acc[:, :2])
        for ev in events:
            # the sample that completed the event (first past its window): latency is counted from its arrival
            i = min(int(np.searchsorted(b.t, ev.t + self._window, side="right")), len(b) - 1)
            seg.pending.append((ev, float(b.recv[i])))
        if seg.pending:
            self._resolve_contacts(seg, False)

    def _resolve_contacts(self, seg: Segment, force: bool) -> None:
        """Give detected contacts to the smoother at the end of their impact pulse (as the offline
        ``localize_run`` does with ``contact_timing="pulse-end"``), once the IMU has reached
        ``PULSE_SEARCH_S`` s past the onset (all of it, ``force``: at the end of the stream)."""
        sm = seg.sm
        assert sm is not None
        latest = float(seg.ring[-1].t[-1]) if seg.ring else -math.inf
        ready = [p for p in seg.pending if force or latest >= p[0].t + PULSE_SEARCH_S]
        if not ready:
            return
        seg.pending = [p for p in seg.pending if not any(p is q for q in ready)]
        ring = ImuBlock.join(list(seg.ring)) if seg.ring else None
        for ev, t_recv in ready:
            t_c = float(ev.t)
            if self.smoother_cfg.contact_timing == "pulse-end" and ring is not None and len(ring) >= 5:
                imu = ImuSeries(ring.t, ring.acc[:, :2], np.zeros((len(ring), 3)))
                t_c = float(pulse_end_times(imu, np.array([ev.t]), np.asarray(ev.direction, float).reshape(1, 2))[0])
                j = int(np.searchsorted(ring.t, ev.t + PULSE_SEARCH_S))  # the sample that made the pulse end measurable
                if j < len(ring):
                    t_recv = max(t_recv, float(ring.recv[j]))
            n_before = len(sm.contacts)
            nk = sm.num_keyframes
            sm.add_contact(t_c, ev.direction)
            if len(sm.contacts) > n_before:
                seg.contacts += 1
                self.out.contact(sm, t_c, t_c - self.offset(self.cfg.imu_topic), ev.direction)
            if self.last_odom is not None and (sm.num_keyframes > nk or len(sm.contacts) > n_before):
                self._publish_pose(t_recv, True)

    def _publish_pose(self, t_recv: float, at_contact: bool) -> None:
        if self._replaying or self.last_odom is None:
            return
        t, _, raw = self.last_odom
        self.out.pose(self.segments[-1].sm, t, t - self.offset(self.cfg.odom_topic), raw, t_recv, at_contact)

    # --- the smoother and the heading source -----------------------------------------------------------
    def _smoother_config(self, heading: str) -> SmootherConfig:
        """The smoother configuration for a heading source, as ``localize_run`` makes it offline
        (a wheel heading: the heading part of the odometry noise becomes the gyro's white noise)."""
        cfg = self.smoother_cfg
        rp = dataclasses.replace
        if heading == "wheels":
            if cfg.calibration:
                cfg = rp(cfg, calibrated_noise=rp(cfg.calibrated_noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=cfg.gyro_noise))
            else:
                cfg = rp(cfg, noise=rp(cfg.noise, yaw_per_sqrt_m=0.0, yaw_per_sqrt_s=cfg.gyro_noise))
        return rp(cfg, heading_source=heading) if cfg.heading_source != heading else cfg

    def _new_smoother(self, pose: np.ndarray, cov: np.ndarray | None) -> OnlineSmoother:
        assert self.heading is not None
        return OnlineSmoother(self.esdf, pose, cov, self._smoother_config(self.heading["used"]), mode=self.cfg.estimator)

    def _decide_heading(self) -> None:
        """Decide the heading source from the held samples, start the smoother and replay them."""
        hold, self._hold, self._hold_t0 = self._hold, [], None
        od = [x for x in hold if x[0] == "odom"]
        im = ImuBlock.join([x[2] for x in hold if x[0] == "imu"]) if any(x[0] == "imu" for x in hold) else None
        odom = OdomSeries(np.array([x[1] for x in od]), np.array([x[2][0] for x in od]).reshape(-1, 3),
                          np.array([x[2][1] for x in od]).reshape(-1, 3))
        if im is None:
            imu = ImuSeries(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        else:
            gyro = np.zeros((len(im), 3))
            gyro[:, 2] = im.wz
            imu = ImuSeries(im.t, im.acc, gyro)
        hs = detect_heading_source(odom, imu)
        span = float(odom.t[-1] - odom.t[0]) if len(odom) else 0.0
        self.heading = {"used": hs.source, "decided_by": f"auto: the first {span:.1f} s of odometry and IMU",
                        "evidence": {"standstill_intervals": hs.standstill_intervals, "odom_std": hs.odom_std,
                                     "gyro_std": hs.gyro_std, "bias_offset": hs.bias_offset,
                                     "bias_offset_sigma": hs.bias_offset_sigma}}
        self.status(f"heading source: {hs.source} ({self.heading['decided_by']}; set smoother.heading_source to fix it)")
        for seg in self.segments:
            if seg.sm is None:
                seg.sm = self._new_smoother(*seg.init)
        # replay without publishing the history pose by pose (a stale burst, and latencies of the
        # window's length); then one pose, its latency counted from the sample that ended the window
        self._replaying = True
        try:
            for kind, t, payload, t_recv in hold:
                self._feed(kind, t, payload, t_recv)
        finally:
            self._replaying = False
        last_recv = next((x[3] for x in reversed(hold) if x[0] == "odom"), None)
        if last_recv is not None and self.last_odom is not None and self.segments[-1].sm is not None and self.segments[-1].sm.num_keyframes:
            self._publish_pose(last_recv, False)

    # --- initial poses ----------------------------------------------------------------------------------
    def start_segment(self, pose: np.ndarray, cov: np.ndarray | None, t_ip: float | None, source: str) -> None:
        """Start estimating from ``pose`` (map) with covariance ``cov`` (or the smoother's default) at
        internal stamp ``t_ip`` (None: from now), replaying the kept samples since ``t_ip``."""
        if self.segments:
            self.reinitialisations += 1
            self.status(f"re-initialising from {source}: x {pose[0]:.3f} y {pose[1]:.3f} yaw {pose[2]:.3f}")
        if self.heading is None:  # deciding: the new segment's samples restart the decision window
            sm = None
            self._hold, self._hold_t0 = [], None
            self.status(f"deciding the heading source (wheels or gyro) from the first {self.cfg.heading_window:g} s of data "
                        "(set smoother.heading_source in the profile to skip)")
        else:
            sm = self._new_smoother(pose, cov)
        if self.segments and self.segments[-1].sm is not None and self.segments[-1].pending:
            self._resolve_contacts(self.segments[-1], True)  # the old segment's contacts, with the IMU there is
        seg = Segment(sm=sm, detector=ContactDetector(self.detection_cfg), t_start=t_ip, source=source)
        seg.init = (np.asarray(pose, float).copy(), None if cov is None else np.asarray(cov, float).copy())
        if self.segments and t_ip is None:
            seg.t_start = self.last_odom[0] if self.last_odom is not None else None
        self.segments.append(seg)
        if source != "argument":
            self.status(f"initial pose from {source}: x {pose[0]:.3f} y {pose[1]:.3f} yaw {pose[2]:.3f}")
        if t_ip is not None:  # replay what arrived since the pose's stamp
            for kind, t, payload, t_recv in list(self._recent):
                if kind == "odom":
                    if t >= t_ip - 1e-6:
                        self._feed(kind, t, payload, t_recv)
                elif t >= t_ip - 1e-6:
                    b = payload.select(payload.t >= t_ip - 1e-6)
                    if len(b):
                        self._feed(kind, float(b.t[-1]), b, t_recv)

    def finish(self) -> None:
        """End of the stream: decide the heading source with the data there is, give the smoother the
        contacts still waiting for IMU past their pulse."""
        if self.heading is None and self._hold:
            self._decide_heading()
        seg = self.segments[-1] if self.segments else None
        if seg is not None and seg.sm is not None and seg.pending:
            self._resolve_contacts(seg, True)

    # --- results -----------------------------------------------------------------------------------------
    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) s (internal timeline) and poses (N, 3) in map at every accepted odometry message:
        the smoothed keyframes plus the odometry between them, each segment up to the next one's start."""
        ts, ps = [], []
        for i, seg in enumerate(self.segments):
            if seg.sm is None or seg.sm.num_keyframes == 0 or not seg.odom_t:
                continue
            kf_t, kf_pose = seg.sm.trajectory()
            t, odo = np.asarray(seg.odom_t), np.asarray(seg.odom_pose)
            ct, co = seg.sm.corrected_odometry()  # the odometry frame the keyframes were integrated in
            if len(ct) == len(t):
                odo = co
            pose = densify(kf_t, kf_pose, seg.sm.keyframe_odometry(), t, odo)
            nxt = self.segments[i + 1].t_start if i + 1 < len(self.segments) else None
            if nxt is not None:
                keep = t < nxt
                t, pose = t[keep], pose[keep]
            ts.append(t)
            ps.append(pose)
        if not ts:
            return np.zeros(0), np.zeros((0, 3))
        return np.concatenate(ts), np.concatenate(ps)

    def counts(self) -> dict[str, Any]:
        """Keyframes, contacts detected / used and re-initialisations over all segments."""
        sms = [s.sm for s in self.segments if s.sm is not None]
        return {"keyframes": int(sum(sm.num_keyframes for sm in sms)),
                "contacts_detected": int(sum(sm.contacts_detected for sm in sms)),
                "contacts_used": int(sum(s.contacts for s in self.segments)),
                "reinitialisations": self.reinitialisations}
