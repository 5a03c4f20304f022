"""The online localizer behind ``graphbounce live``: transport samples in, pose / TF / contacts out.

:class:`LiveLocalizer` ties three parts together and runs the solver thread:

* :mod:`graphbounce.live.ingest` (:class:`~graphbounce.live.ingest.Intake`): the transport's
  callback only enqueues into a bounded queue (a full queue drops the sample, counted: the
  subscriber is never blocked by a solve); the solver thread takes what has queued, checks and
  decodes it (IMU in blocks), judges the stamps (duplicates, late samples, publisher restarts,
  gaps) and merges odometry and IMU in stamp order;
* :mod:`graphbounce.live.estimation` (:class:`~graphbounce.live.estimation.Estimation`): the
  online smoother with the streaming contact detector, pulse-end contact timing, the heading-source
  decision and re-initialisation from ``/initialpose``;
* :mod:`graphbounce.live.publish` (:class:`~graphbounce.live.publish.Outputs`): pose with
  covariance, ``map -> odom`` and contacts, and the latency of each pose.

Every case of what the network does is counted in :meth:`LiveLocalizer.summary`.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import threading
import time
from collections import Counter
from typing import Any, Callable

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.detection import DetectionConfig
from graphbounce.errors import RunError
from graphbounce.live.config import ESTIMATORS, LiveConfig
from graphbounce.live.estimation import Estimation, Segment
from graphbounce.live.ingest import Intake
from graphbounce.live.profile import LatencyProfile
from graphbounce.live.publish import Outputs, quantiles
from graphbounce.live.transport import Received, Transport
from graphbounce.smoother.config import SmootherConfig

__all__ = ["ESTIMATORS", "LiveConfig", "LiveLocalizer", "live_smoother_config"]


def live_smoother_config(smoother_config: SmootherConfig, cfg: LiveConfig) -> SmootherConfig:
    """The online smoother's configuration in ``live``: ``smoother_config`` with its own IMU detector off
    (detection runs in :class:`Estimation`) and its calibration restarts off unless
    ``cfg.calibration_restarts``."""
    sc = dataclasses.replace(smoother_config, detect_from_imu=False)
    if not cfg.calibration_restarts:
        sc = dataclasses.replace(sc, online_calib_restarts=0.0)
    return sc


class LiveLocalizer:
    """Online collision-factor localization over a :class:`~graphbounce.live.transport.Transport`.

    Args:
        esdf: the map's ESDF (robot-radius inflated).
        transport: where samples come from and outputs go.
        config: :class:`LiveConfig`.
        smoother_config: :class:`SmootherConfig` (its IMU detector is switched off: detection runs here).
        detection_config: :class:`DetectionConfig` of the streaming contact detector.
        initial_pose: (3,) start pose in map (x, y, yaw), or None to wait for the initial-pose topic.
        initial_cov: (3, 3) its covariance or None (the smoother's default).
        status: called with one-line status messages (waiting for a pose, restarts, re-initialisations).
    """

    def __init__(
        self,
        esdf: ESDF,
        transport: Transport,
        config: LiveConfig | None = None,
        smoother_config: SmootherConfig | None = None,
        detection_config: DetectionConfig | None = None,
        initial_pose: np.ndarray | None = None,
        initial_cov: np.ndarray | None = None,
        status: Callable[[str], None] | None = None,
    ) -> None:
        self.esdf = esdf
        self.transport = transport
        self.cfg = config or LiveConfig()
        self.status = status or (lambda s: None)
        smoother_cfg = live_smoother_config(smoother_config or SmootherConfig(), self.cfg)
        self.profile = LatencyProfile()
        self.outputs = Outputs(self.cfg, prof=self.profile)
        self.estimation: Estimation
        say = self._say  # reads self.status at each call (it may be replaced after construction)
        self.intake = Intake(self.cfg, self._on_odom, self._on_imu, self._on_initial_pose, say, self.profile)
        self.estimation = Estimation(esdf, self.cfg, smoother_cfg, detection_config or DetectionConfig(), self.outputs,
                                     self.intake.offset, say, self.profile, self.intake.shift_clock)
        self._busy = False
        self._frozen_at = -float("inf")
        self._stop = threading.Event()
        self._started: float | None = None  # when start() subscribed (monotonic s)
        self._silence_said: set[str] = set()  # topics whose silence was reported
        self._thread: threading.Thread | None = None
        self._initial = (None if initial_pose is None else np.asarray(initial_pose, float).reshape(3),
                         None if initial_cov is None else np.asarray(initial_cov, float).reshape(3, 3))

    def _say(self, msg: str) -> None:
        self.status(msg)

    # the merge's outputs go to the estimation (bound late: the intake exists first)
    def _on_odom(self, t: float, used: np.ndarray, twist: np.ndarray, raw: np.ndarray, t_recv: float) -> None:
        self.estimation.on_odom(t, used, twist, raw, t_recv)

    def _on_imu(self, b: Any) -> None:
        self.estimation.on_imu(b)

    def _on_initial_pose(self, pose: np.ndarray, cov: np.ndarray | None, t_ip: float | None) -> None:
        self.estimation.start_segment(pose, cov, t_ip, self.cfg.initialpose_topic)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Advertise the outputs, subscribe to the inputs and start the solver thread."""
        c, tr = self.cfg, self.transport
        self.outputs.advertise(tr)
        for topic, ty in self.intake.topics.items():
            tr.declare_subscription(topic, ty, depth=10)
        # the segment of a given initial pose exists before the first sample can arrive
        if self._initial[0] is not None:
            self.estimation.start_segment(self._initial[0], self._initial[1], None, "argument")
        else:
            self.status(f"waiting for an initial pose on {c.initialpose_topic} (geometry_msgs/PoseWithCovarianceStamped "
                        f"in '{c.map_frame}', e.g. RViz's '2D Pose Estimate'), or pass --initial-pose X Y YAW")
        self.profile.install()
        if c.gc_freeze:
            self._freeze()
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._loop, name="graphbounce-live-solver", daemon=True)
        self._thread.start()
        for topic in self.intake.topics:
            tr.subscribe(topic, self.intake.on_sample)

    def drain(self, timeout: float = 30.0) -> bool:
        """Wait until every queued sample is processed (True) or ``timeout`` s pass (False)."""
        end = time.monotonic() + timeout
        while self.intake.queued or self._busy or self.intake.merging or self.estimation.backlog:
            if time.monotonic() > end:
                return False
            time.sleep(0.002)
        return True

    def stop(self, timeout: float = 10.0) -> bool:
        """Stop the subscriptions (nothing new arrives), process what is queued (up to ``timeout`` s),
        then stop the solver thread (up to ``timeout`` s more). Returns whether it has stopped
        (:meth:`trajectory` needs it; call again to wait longer)."""
        self.transport.unsubscribe_all()
        self.drain(timeout)
        self._stop.set()
        self.intake.wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if not self.running:
            self.profile.uninstall()
            if self.cfg.gc_freeze:
                gc.unfreeze()  # the collector sees everything again (cycles made meanwhile are freed)
        return not self.running

    @property
    def running(self) -> bool:
        """Whether the solver thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def solver_thread_id(self) -> int | None:
        """The solver thread's native id (None before :meth:`start`), e.g. to read its CPU time."""
        return self._thread.native_id if self._thread is not None else None

    @property
    def initialised(self) -> bool:
        """Whether an initial pose has been received."""
        return bool(self.estimation.segments)

    def _freeze(self) -> None:
        """A young collection, then everything alive is frozen out of the collector (``gc.freeze``)."""
        t0 = time.perf_counter()
        gc.collect(1)
        gc.freeze()
        self._frozen_at = time.monotonic()
        self.profile.add("gc freeze (idle)", time.perf_counter() - t0)

    def _loop(self) -> None:
        intake = self.intake
        freeze = self.cfg.gc_freeze
        while not self._stop.is_set():
            self._busy = True
            # during a replay of the held window what arrives waits behind it, up to the queue's bound
            rs = intake.take() if self.estimation.behind < self.cfg.queue_size else []
            self.profile.t_take = time.perf_counter()
            if not rs and self.estimation.backlog:  # replaying the held window: the next slice
                self._work()
                continue
            if not rs:
                if intake.merging:  # idle: release what a now-silent stream was holding back
                    try:
                        intake.release(False)
                    except Exception:  # noqa: BLE001 - never stop the localizer
                        intake.errors += 1
                        intake.drop_merge()
                try:
                    self.estimation.idle()
                except Exception:  # noqa: BLE001 - never stop the localizer
                    intake.errors += 1
                self._check_silence()
                if freeze and time.monotonic() - self._frozen_at >= self.cfg.gc_freeze_every and not intake.queued:
                    self._freeze()
                self._busy = False
                intake.wake.wait(0.05)
                intake.wake.clear()
                continue
            intake.handle(rs)
            if self.estimation.backlog:
                self._work()
        try:
            self._finish()
        except Exception:  # noqa: BLE001
            intake.errors += 1
        self._busy = False

    def _check_silence(self) -> None:
        """Say once when an input topic has delivered nothing ``silence_warn`` s after the start
        (a topic name that differs from the publisher's is the usual cause)."""
        c = self.cfg
        if self._started is None or c.silence_warn <= 0 or time.monotonic() - self._started < c.silence_warn:
            return
        for topic, what in ((c.odom_topic, "odometry: nothing is estimated without it"),
                            (c.imu_topic, "IMU: no contact detection without it")):
            if topic and topic not in self._silence_said and not self.intake.received[topic]:
                if topic == c.imu_topic and not self.intake.received[c.odom_topic]:
                    continue  # say it about the odometry first
                self._silence_said.add(topic)
                self.status(f"nothing received on {topic} ({what}) in {c.silence_warn:g} s; if the robot publishes it under "
                            f"another name, set topics.{'odom' if topic == c.odom_topic else 'imu'} in --params or "
                            f"--{'odom' if topic == c.odom_topic else 'imu'}-topic")

    def _work(self) -> None:
        try:
            self.estimation.work(self.cfg.replay_slice_s)
        except Exception:  # noqa: BLE001 - never stop the localizer
            self.intake.errors += 1
            self.intake.rejected["replay: internal error"] += 1

    def handle(self, r: Received | list[Received]) -> None:
        """Check, decode and process samples (solver thread; public for synchronous use in tests)."""
        self.profile.t_take = time.perf_counter()
        self.intake.handle(r if isinstance(r, list) else [r])

    def flush(self) -> None:
        """Process every held sample now (synchronous use; the solver thread does it when idle)."""
        self.intake.release(True)
        self.estimation.work(math.inf)

    def _finish(self) -> None:
        """End of the stream: process everything, then what the estimation still holds."""
        self.intake.release(True)
        self.estimation.finish()

    # --- views ----------------------------------------------------------------------------------------
    @property
    def on_publish(self) -> Callable[[str, float, np.ndarray, dict[str, Any]], None] | None:
        """Observer of every publication (the rerun stream): ("pose" | "contact", t, pose, extras)."""
        return self.outputs.on_publish

    @on_publish.setter
    def on_publish(self, fn: Callable[[str, float, np.ndarray, dict[str, Any]], None] | None) -> None:
        self.outputs.on_publish = fn

    @property
    def segments(self) -> list[Segment]:
        """The smoother runs, one per initial pose."""
        return self.estimation.segments

    @property
    def reinitialisations(self) -> int:
        """Initial poses after the first."""
        return self.estimation.reinitialisations

    @property
    def received(self) -> Counter[str]:
        """Samples received per topic."""
        return self.intake.received

    @property
    def accepted(self) -> Counter[str]:
        """Samples accepted per topic."""
        return self.intake.accepted

    @property
    def rejected(self) -> Counter[str]:
        """Samples rejected per "topic: reason"."""
        return self.intake.rejected

    @property
    def dropped(self) -> Counter[str]:
        """Samples dropped at the full queue per topic."""
        return self.intake.dropped

    @property
    def published(self) -> Counter[str]:
        """Messages published per topic."""
        return self.outputs.published

    # --- results -----------------------------------------------------------------------------------
    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (N,) s (internal timeline) and poses (N, 3) in map at every accepted odometry message:
        the smoothed keyframes plus the odometry between them, each segment up to the next one's start.

        Raises:
            RunError: the solver thread is still running (call :meth:`stop` first).
        """
        if self.running:
            raise RunError("live: the solver is still running; stop() it before reading the trajectory")
        return self.estimation.trajectory()

    def latency_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per pose publication: message time (s, internal timeline), receive-to-publish latency (s)
        of the sample that triggered it, and whether it followed a contact."""
        return self.outputs.latency_samples()

    def summary(self) -> dict[str, Any]:
        """Counts and latencies (one JSON-able dict)."""
        c, ink, est = self.cfg, self.intake, self.estimation
        _, lat, at_c = self.latency_samples()
        dropped = ink.dropped_counts()
        segs = est.segments
        return {
            "initialised": self.initialised,
            "initial_pose_source": segs[0].source if segs else None,
            "estimator": c.estimator,
            "received": dict(ink.received),
            "accepted": dict(ink.accepted),
            "rejected": dict(ink.rejected),
            "rejected_total": int(sum(ink.rejected.values())),
            "dropped": dropped,
            "dropped_total": int(sum(dropped.values())),
            "published": dict(self.outputs.published),
            "notes": dict(ink.notes),
            "heading_source": est.heading,
            "gyro_noise": est.gyro_noise_info,
            "imu_clock": est.imu_clock,
            **est.counts(),
            "restarts": {k: v.restarts for k, v in ink.streams.items()},
            "gaps": {k: {"count": v.gaps, "seconds": round(v.gap_s, 3)} for k, v in ink.streams.items()},
            "link": {"up": self.transport.link.up, "down": self.transport.link.down},
            "latency": {"all": quantiles(lat), "outside_contacts": quantiles(lat[~at_c]), "at_contacts": quantiles(lat[at_c]),
                        "keyframes_solved": quantiles(self.outputs.solved_latencies())},
            "predictions_published": self.outputs.predicted,
            "queue_size": c.queue_size,
            "queue_max": ink.queue_max,
            "internal_errors": ink.errors,
            "profile": self.profile_summary(lat, at_c),
        }

    def profile_summary(self, lat: np.ndarray | None = None, at_c: np.ndarray | None = None) -> dict[str, Any]:
        """Stage timings, collector pauses, and the mean latency components of all poses published
        outside contacts and of those at or above that latency's 99th percentile."""
        if lat is None or at_c is None:
            _, lat, at_c = self.latency_samples()
        out = self.profile.summary()
        out["breakdown"] = {"outside_contacts": self.profile.breakdown(~at_c)}
        if np.any(~at_c):
            p99 = float(np.percentile(lat[~at_c], 99))
            out["breakdown"]["outside_contacts_p99_and_above"] = self.profile.breakdown(~at_c & (lat >= p99))
        return out
