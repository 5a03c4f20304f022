"""The estimation side of ``live``: merged odometry and IMU into the online smoother, with the
streaming contact detector, pulse-end contact timing, the heading-source decision and
re-initialisation from a new initial pose.

As offline ``localize_run``: a detected contact enters the graph at the end of its impact pulse
(``SmootherConfig.contact_timing = "pulse-end"``, measured in the IMU, so it is given to the smoother
once the IMU has reached the pulse-end search span past the onset); the heading source (wheels or
gyro) comes from the profile, or, with ``heading_source: auto``, is decided from the first
``heading_window`` s of data (held, then replayed); with a wheel heading the gyro's white noise
density is measured from the held IMU (the first ``heading_window`` s, or ``gyro_noise_window`` s
when the profile names the heading source), as ``localize_run`` measures it from the whole run, and
configures the smoother as it does (:func:`~graphbounce.smoother.localize.heading_config`). IMU samples reach the detector in blocks of
``imu_block_s`` s before the odometry message that follows, and the gyro (when the odometry heading
comes from the wheels) before every odometry message.

Before an initial pose nothing is estimated; the last ``prestart_buffer`` s of samples are kept and
replayed from the pose's stamp. A later initial pose starts a new segment (a new smoother from that
pose, as AMCL re-initialises); :meth:`Estimation.trajectory` joins the segments.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from graphbounce.contacts import align_imu_clock
from graphbounce.core.esdf import ESDF
from graphbounce.detection import ContactDetector, DetectionConfig
from graphbounce.live.config import LiveConfig
from graphbounce.live.ingest import ImuBlock
from graphbounce.live.profile import LatencyProfile
from graphbounce.live.publish import Outputs
from graphbounce.run import ImuSeries, OdomSeries, Run
from graphbounce.smoother.config import SmootherConfig
from graphbounce.core.heading import decide_heading
from graphbounce.smoother.localize import heading_config, measured_gyro_noise
from graphbounce.smoother.online import OnlineSmoother
from graphbounce.smoother.preintegration import densify
from graphbounce.smoother.timing import PULSE_SEARCH_S, pulse_end_times

_RING_S = 1.0  # IMU kept for the pulse ends (s; at least _RING_N samples)
_RING_N = 64
_KF_MARGIN = 0.95  # share of the travelled keyframe thresholds at which a keyframe is expected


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
    kf_ref: list | None = None  # since the last keyframe: [its stamp, its used pose, path (m), |yaw| travelled (rad), last pose]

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
        prof: where the stage timings go (``gyro``, ``detector``, ``odometry``, ``keyframe``, ``contact``, ``heading``).
        shift_clock: moves a topic's internal timeline by a number of seconds from now on (the intake's;
            the IMU clock alignment calls it).
    """

    def __init__(self, esdf: ESDF, cfg: LiveConfig, smoother_cfg: SmootherConfig, detection_cfg: DetectionConfig,
                 out: Outputs, offset: Callable[[str | None], float], status: Callable[[str], None],
                 prof: LatencyProfile | None = None, shift_clock: Callable[[str, float], None] | None = None) -> None:
        self.prof = prof or LatencyProfile()
        self.shift_clock = shift_clock or (lambda topic, dt: None)
        self.esdf, self.cfg, self.smoother_cfg, self.detection_cfg = esdf, cfg, smoother_cfg, detection_cfg
        self.out, self.offset, self.status = out, offset, status
        self.heading: dict[str, Any] | None = None
        if smoother_cfg.heading_source != "auto":
            self.heading = {"used": smoother_cfg.heading_source, "decided_by": "profile (smoother.heading_source)"}
        # the gyro's white noise (a wheel heading only): measured from the held first window, as
        # localize_run measures it from the whole run, when noise_measure is on and there is an IMU
        self._measure_gyro = bool(smoother_cfg.noise_measure and cfg.imu_topic)
        self.gyro_noise: float | None = None  # measured (rad/sqrt(s)); None: the profile's
        self.gyro_bias: tuple[float, float] | None = None  # measured at standstill in the held window (rad/s: mean, sigma)
        self.gyro_noise_info: dict[str, Any] | None = None
        # a wheel heading holds the first window to measure the gyro's noise and, where the robot stands still, its bias
        wheels_measure = self._measure_gyro or (smoother_cfg.gyro_bias_standstill and bool(cfg.imu_topic))
        # the IMU clock is aligned to the odometry's from the held first window (as offline aligns the run)
        self._clock = bool(cfg.imu_topic) and cfg.clock_window_max > 0
        self.imu_clock: dict[str, Any] | None = None  # what the alignment found (summary)
        self._calibrated = not (self.heading is None or self._clock or (self.heading["used"] == "wheels" and wheels_measure))
        if self._calibrated and self.heading is not None and self.heading["used"] == "wheels":
            self.gyro_noise_info = {"used": smoother_cfg.gyro_noise, "source": "profile (smoother.gyro_noise; nothing measured)"}
        self._hold: list[tuple[str, float, Any, float]] = []  # samples held until the heading is decided
        self._hold_t0: float | None = None  # first held odometry stamp
        self._hold_turn = 0.0  # |yaw| the held odometry turned (rad)
        self._hold_yaw: float | None = None  # the last held odometry yaw (rad)
        self._recent: deque[tuple[str, float, Any, float]] = deque()  # the last prestart_buffer s
        self.segments: list[Segment] = []
        self.reinitialisations = 0
        self.last_odom: tuple[float, np.ndarray, np.ndarray] | None = None  # (t internal, used pose, raw pose)
        self._replaying = False
        self._backlog: deque[tuple[str, float, Any, float]] | None = None  # held samples being replayed in slices
        self._behind: deque[tuple[str, float, Any, float]] = deque()  # what arrived meanwhile (processed after, as usual)
        self._backlog_recv: float | None = None  # arrival of the sample that ended the window
        self._window = float(detection_cfg.window)
        self.keyframes_predicted = 0  # keyframes whose pose went out first from the odometry prediction
        self._odom_t_last = -math.inf  # the latest odometry stamp from the merge (internal s)
        self.initial_poses_from_arrival = 0  # initial poses stamped far behind or after the odometry, applied from their arrival

    # --- from the merge ----------------------------------------------------------------------------
    def on_odom(self, t: float, used: np.ndarray, twist: np.ndarray, raw: np.ndarray, t_recv: float) -> None:
        """One odometry message in stamp order (see :class:`~graphbounce.live.ingest.Intake`)."""
        payload = (used, twist, raw)
        self._odom_t_last = t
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
        if self._backlog is not None or self._behind:  # the held window is being replayed in slices: behind it, in order
            self._behind.append((kind, t, payload, t_recv))
            return
        self._feed_now(kind, t, payload, t_recv)

    def _feed_now(self, kind: str, t: float, payload: Any, t_recv: float) -> None:
        seg = self.segments[-1]
        if seg.sm is None:  # heading source or gyro noise not measured yet: hold the sample
            self._hold.append((kind, t, payload, t_recv))
            if kind == "odom":
                if self._hold_t0 is None:
                    self._hold_t0 = t
                yaw = float(payload[0][2])
                if self._hold_yaw is not None:
                    self._hold_turn += abs(math.remainder(yaw - self._hold_yaw, math.tau))
                self._hold_yaw = yaw
                held = t - self._hold_t0
                if held >= self._window_s() and (not self._clock or self._hold_turn >= self.cfg.clock_turn
                                                 or held >= self.cfg.clock_window_max):
                    self._calibrate()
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
                t0 = time.perf_counter()
                sm.add_gyro(g.t[:k], g.wz[:k])
                self.prof.add("gyro", time.perf_counter() - t0)
            seg.gyro = [g.select(slice(k, None))] if k < len(g) else []
        if seg.imu and seg.imu_span() >= self.cfg.imu_block_s:
            self._flush_imu(seg)
        used, twist, raw = payload
        nk = sm.num_keyframes
        first = not seg.odom_t
        # a keyframe's solve is pending: its pose goes out first from the odometry prediction (as AMCL
        # publishes between its updates), then solved
        predicted = not self._replaying and self.out.can_predict and self._keyframe_likely(seg, sm, t, used)
        if predicted:
            self.out.predict(t, t - self.offset(self.cfg.odom_topic), raw, t_recv)
        t0 = time.perf_counter()
        sm.add_odometry(t, used, twist)
        self.prof.add("keyframe" if sm.num_keyframes > nk else "odometry", time.perf_counter() - t0)
        if sm.num_keyframes > nk or first:
            seg.kf_ref = [t, used, 0.0, 0.0, used]
            self.keyframes_predicted += predicted and sm.num_keyframes > nk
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
        if sm.num_keyframes > nk or (self.out.due() and not predicted):
            self._publish_pose(t_recv, False, counted=not predicted)

    def _keyframe_likely(self, seg: Segment, sm: OnlineSmoother, t: float, used: np.ndarray) -> bool:
        """Whether this odometry message will probably make a keyframe: the smoother's keyframe
        criteria (``keyframe_dt``, ``keyframe_distance``, ``keyframe_yaw``) on the received odometry
        since the last keyframe, the travelled ones at ``_KF_MARGIN`` of their threshold (the smoother
        integrates its corrected odometry: a fused gyro's heading, impact windows)."""
        ref = seg.kf_ref
        if ref is None:
            return False
        c = sm.cfg
        prev = ref[4]
        ref[2] += math.hypot(float(used[0] - prev[0]), float(used[1] - prev[1]))
        ref[3] += abs(math.remainder(float(used[2] - prev[2]), math.tau))
        ref[4] = used
        return t - ref[0] >= c.keyframe_dt - 1e-9 or ref[2] >= _KF_MARGIN * c.keyframe_distance \
            or ref[3] >= _KF_MARGIN * c.keyframe_yaw

    def idle(self) -> None:
        """The solver has nothing queued: the IMU waiting for the detector goes to it once it spans
        ``LiveConfig.imu_block_idle_s`` (the detector's events do not depend on the blocking; a contact
        is then not held back until a full ``imu_block_s`` block has gathered)."""
        if self._backlog is not None or self._behind or not self.segments:
            return
        seg = self.segments[-1]
        if seg.sm is not None and seg.imu and seg.imu_span() >= self.cfg.imu_block_idle_s:
            self._flush_imu(seg)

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
        t0 = time.perf_counter()
        events = seg.detector.push(b.t, b.acc[:, :2])
        self.prof.add("detector", time.perf_counter() - t0)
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
            t0 = time.perf_counter()
            sm.add_contact(t_c, ev.direction, ev.direction_sigma, ev.impulse)
            self.prof.add("contact", time.perf_counter() - t0)
            if len(sm.contacts) > n_before:
                seg.contacts += 1
                self.out.contact(sm, t_c, t_c - self.offset(self.cfg.imu_topic), ev.direction)
            if self.last_odom is not None and (sm.num_keyframes > nk or len(sm.contacts) > n_before):
                self._publish_pose(t_recv, True)

    def _publish_pose(self, t_recv: float, at_contact: bool, counted: bool = True) -> None:
        if self._replaying or self.last_odom is None:
            return
        t, _, raw = self.last_odom
        self.out.pose(self.segments[-1].sm, t, t - self.offset(self.cfg.odom_topic), raw, t_recv, at_contact, counted)

    # --- the smoother, the heading source and the gyro noise ---------------------------------------------
    def _window_s(self) -> float:
        """Seconds of odometry held before the smoother starts: the heading decision's window, or
        (heading source from the profile) the gyro-noise window."""
        return self.cfg.heading_window if self.heading is None else self.cfg.gyro_noise_window

    def _new_smoother(self, pose: np.ndarray, cov: np.ndarray | None) -> OnlineSmoother:
        assert self.heading is not None
        cfg = heading_config(self.smoother_cfg, self.heading["used"], self.gyro_noise, self.gyro_bias)  # as localize_run configures it
        return OnlineSmoother(self.esdf, pose, cov, cfg, mode=self.cfg.estimator)

    def _calibrate(self) -> None:
        """Decide the heading source (``auto``) and measure the gyro's white noise (a wheel heading)
        from the held samples, start the smoother and replay them."""
        t_start = time.perf_counter()
        hold, self._hold, self._hold_t0 = self._hold, [], None
        turn, self._hold_turn, self._hold_yaw = self._hold_turn, 0.0, None
        if self._clock and any(x[0] == "imu" for x in hold):
            hold = self._align_clock(hold, turn)
        od = [x for x in hold if x[0] == "odom"]
        im = ImuBlock.join([x[2] for x in hold if x[0] == "imu"]) if any(x[0] == "imu" for x in hold) else None
        span = float(od[-1][1] - od[0][1]) if od else 0.0
        odom = OdomSeries(np.array([x[1] for x in od]), np.array([x[2][0] for x in od]).reshape(-1, 3),
                          np.array([x[2][1] for x in od]).reshape(-1, 3))
        if im is None:
            imu = ImuSeries(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        else:
            gyro = np.zeros((len(im), 3))
            gyro[:, 2] = im.wz
            imu = ImuSeries(im.t, im.acc, gyro)
        configured = "auto" if self.heading is None else self.heading["used"]
        decision = decide_heading(odom, imu, configured, estimate_bias=self.smoother_cfg.gyro_bias_standstill)
        if self.heading is None:
            self.heading = {"used": decision.source, "decided_by": f"auto: the first {span:.1f} s of odometry and IMU",
                            "evidence": decision.report()["evidence"]}
            self.status(f"heading source: {decision.source} ({self.heading['decided_by']}; set smoother.heading_source to fix it)")
        if self.heading["used"] == "wheels":
            g = measured_gyro_noise(self.smoother_cfg, im.t, im.wz) if (self._measure_gyro and im is not None) else None
            self.gyro_noise = g
            if g is not None:
                self.gyro_noise_info = {"used": g, "source": f"measured: white density of the IMU yaw rate over the first "
                                        f"{float(im.t[-1] - im.t[0]):.1f} s ({len(im)} samples)"}
            else:
                why = "nothing measured" if not self._measure_gyro else "too few IMU samples in the first window"
                self.gyro_noise_info = {"used": self.smoother_cfg.gyro_noise, "source": f"profile (smoother.gyro_noise; {why})"}
            self.status(f"gyro white noise: {self.gyro_noise_info['used']:.3g} rad/sqrt(s) ({self.gyro_noise_info['source']})")
            if decision.bias is not None:  # the gyro bias of the held window, as localize_run estimates it over the run
                self.gyro_bias = (decision.bias.bias, decision.bias.sigma)
                self.heading["gyro_bias"] = decision.bias.report()
                self.status(f"gyro bias: {decision.bias.bias:.3g} +- {decision.bias.sigma:.2g} rad/s ({decision.bias.method}, "
                            f"the first {span:.1f} s)")
        self._calibrated = True
        for seg in self.segments:
            if seg.sm is None:
                seg.sm = self._new_smoother(*seg.init)
        # replay without publishing the history pose by pose (a stale burst, and latencies of the
        # window's length), in slices of solver time between takes from the subscriber queue (which
        # keeps draining; what arrives meanwhile queues behind the held samples); then one pose, its
        # latency counted from the sample that ended the window
        self._replaying = True
        self._backlog = deque(hold)
        self._backlog_recv = next((x[3] for x in reversed(hold) if x[0] == "odom"), None)
        self.prof.add("calibration", time.perf_counter() - t_start)
        self.work(self.cfg.replay_slice_s)

    def _align_clock(self, hold: list[tuple[str, float, Any, float]], turn: float) -> list[tuple[str, float, Any, float]]:
        """The IMU clock offset against the odometry from the held samples (the offline owner,
        :func:`~graphbounce.contacts.align_imu_clock`, on them as a run); when it applies one, the held
        IMU stamps, the kept recent ones and the intake's IMU timeline from now on are moved onto the
        odometry's clock, and the held samples re-merged in the aligned stamp order."""
        od = [x for x in hold if x[0] == "odom"]
        im = ImuBlock.join([x[2] for x in hold if x[0] == "imu"])
        span = float(od[-1][1] - od[0][1]) if od else 0.0
        gyro = np.zeros((len(im), 3))
        gyro[:, 2] = im.wz
        run = Run(OdomSeries(np.array([x[1] for x in od]), np.array([x[2][0] for x in od]).reshape(-1, 3),
                             np.array([x[2][1] for x in od]).reshape(-1, 3)), ImuSeries(im.t, im.acc, gyro))
        delta = float(align_imu_clock(run)[1])
        self.imu_clock = {"offset_s": delta, "applied": delta != 0.0, "window_s": round(span, 3), "turn_rad": round(turn, 3),
                          "how": "graphbounce.contacts.align_imu_clock on the held first window (as offline on the whole run)"}
        self.status(f"IMU clock offset: {delta * 1e3:.1f} ms " + ("(applied: IMU stamps moved onto the odometry's clock)" if delta
                    else "(none significant)") + f", from the first {span:.1f} s (odometry turned {turn:.2f} rad)")
        if delta == 0.0:
            return hold
        self.shift_clock(self.cfg.imu_topic, -delta)
        self._recent = deque((k, t - delta, ImuBlock(b.t - delta, b.acc, b.wz, b.recv), r) if k == "imu" else (k, t, b, r)
                             for k, t, b, r in self._recent)
        im = ImuBlock(im.t - delta, im.acc, im.wz, im.recv)
        out: list[tuple[str, float, Any, float]] = []
        i = 0
        for x in od:  # the merge's order: IMU samples at or before an odometry stamp go first
            j = int(np.searchsorted(im.t, x[1], side="right"))
            if j > i:
                out.append(("imu", float(im.t[j - 1]), im.select(slice(i, j)), 0.0))
                i = j
            out.append(x)
        if i < len(im):
            out.append(("imu", float(im.t[-1]), im.select(slice(i, None)), 0.0))
        return out

    @property
    def backlog(self) -> int:
        """Held samples still to replay, and those that arrived meanwhile (0: none)."""
        return (len(self._backlog) if self._backlog is not None else 0) + len(self._behind)

    @property
    def behind(self) -> int:
        """Samples that arrived during the replay of the held window, waiting behind it."""
        return len(self._behind)

    def work(self, budget_s: float) -> None:
        """Replay held samples (without publishing) for about ``budget_s`` s of solver time
        (``math.inf``: all of them); once they are done, what arrived meanwhile (as usual)."""
        if self._backlog is None and not self._behind:
            return
        t0 = time.perf_counter()
        try:
            bl = self._backlog
            while bl:
                self._feed_now(*bl.popleft())
                if time.perf_counter() - t0 >= budget_s:
                    return
            if bl is not None:  # the held window is done: one pose
                self._backlog, self._replaying = None, False
                last_recv, self._backlog_recv = self._backlog_recv, None
                if last_recv is not None and self.last_odom is not None and self.segments[-1].sm is not None \
                        and self.segments[-1].sm.num_keyframes:
                    self._publish_pose(last_recv, False)
            while self._behind:  # at most the subscriber queue's bound (the solver loop stops taking there)
                self._feed_now(*self._behind.popleft())
        finally:
            self.prof.add("replay slice", time.perf_counter() - t0)

    # --- initial poses ----------------------------------------------------------------------------------
    def start_segment(self, pose: np.ndarray, cov: np.ndarray | None, t_ip: float | None, source: str) -> None:
        """Start estimating from ``pose`` (map) with covariance ``cov`` (or the smoother's default) at
        internal stamp ``t_ip`` (None: from now), replaying the kept samples since ``t_ip``. A stamp
        older than anything kept (``prestart_buffer``) and more than ``restart_jump`` s behind the
        latest odometry is taken as "from now": a restarted publisher (a player started again, a
        driver rebooted) whose odometry is about to be recognised as restarted; replaying the old
        clock's last samples into the new pose would move it by the old motion. So is a stamp after
        the latest odometry (RViz on a machine whose clock is ahead): the segments stay in time order."""
        self.work(math.inf)  # the previous segment's held samples first
        if t_ip is not None and t_ip < self._odom_t_last - max(self.cfg.prestart_buffer, self.cfg.restart_jump):
            self.status(f"initial pose stamped {self._odom_t_last - t_ip:.1f} s before the latest odometry "
                        "(a restarted publisher's clock?): applied from now")
            t_ip = None
            self.initial_poses_from_arrival += 1
        elif t_ip is not None and math.isfinite(self._odom_t_last) and t_ip > self._odom_t_last:
            self.status(f"initial pose stamped {t_ip - self._odom_t_last:.3f} s after the latest odometry "
                        "(another machine's clock?): applied from now")
            t_ip = None
            self.initial_poses_from_arrival += 1
        if self.segments:
            self.reinitialisations += 1
            self.status(f"re-initialising from {source}: x {pose[0]:.3f} y {pose[1]:.3f} yaw {pose[2]:.3f}")
        if not self._calibrated:  # measuring: the new segment's samples restart the window
            sm = None
            self._hold, self._hold_t0, self._hold_turn, self._hold_yaw = [], None, 0.0, None
            if self.heading is None:
                self.status(f"deciding the heading source (wheels or gyro) from the first {self.cfg.heading_window:g} s of data "
                            "(set smoother.heading_source in the profile to skip)")
            else:
                self.status(f"measuring the gyro's white noise from the first {self.cfg.gyro_noise_window:g} s of IMU "
                            "(smoother.noise_measure: false uses smoother.gyro_noise)")
        else:
            sm = self._new_smoother(pose, cov)
        if self.segments and self.segments[-1].sm is not None and self.segments[-1].pending:
            self._resolve_contacts(self.segments[-1], True)  # the old segment's contacts, with the IMU there is
        seg = Segment(sm=sm, detector=ContactDetector(self.detection_cfg), t_start=t_ip, source=source)
        self.out.reset_prediction()  # the old segment's map -> odom is not this smoother's
        seg.init = (np.asarray(pose, float).copy(), None if cov is None else np.asarray(cov, float).copy())
        if self.segments and t_ip is None:
            seg.t_start = math.nextafter(self._odom_t_last, math.inf) if math.isfinite(self._odom_t_last) else None  # after the last row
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
        if not self._calibrated and self._hold:
            self._calibrate()
        self.work(math.inf)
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
                "keyframes_predicted": self.keyframes_predicted,
                "initial_poses_from_arrival": self.initial_poses_from_arrival,
                "reinitialisations": self.reinitialisations}
