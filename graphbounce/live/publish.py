"""The output side of ``live``: the pose with covariance, the ``map -> odom`` transform and the
contacts, published like nav2's AMCL, and the receive-to-publish latency of every pose.

``geometry_msgs/PoseWithCovarianceStamped`` (map frame) goes out at every keyframe and at
``pose_rate`` Hz (wall clock) between; a keyframe's odometry message first gets the odometry
prediction (the last solved ``map -> odom`` composed with its odometry pose, as AMCL publishes between
its updates: :meth:`Outputs.predict`), published before the solve, then the solved pose; ``map -> odom`` on ``/tf`` with each pose (stamp post-dated
by ``transform_tolerance``), and each contact that entered the graph as a
``geometry_msgs/PoseStamped`` (robot centre, orientation = the wall's outward normal, map frame).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any, Callable

import numpy as np

from graphbounce.core.geometry import compose, inverse
from graphbounce.live import messages as m
from graphbounce.live.config import LiveConfig
from graphbounce.live.profile import LatencyProfile
from graphbounce.live.transport import Publisher, Transport


def quantiles(x: np.ndarray) -> dict[str, Any]:
    """n, p50, p99 and max of latencies ``x`` (s) in ms (None when empty)."""
    if x.size == 0:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    a = np.asarray(x, float) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


class Outputs:
    """Publishers of the pose, TF and contacts, and the latency record.

    Args:
        cfg: :class:`LiveConfig` (topics, frames, ``pose_rate``, ``transform_tolerance``).
        on_publish: optional observer called with ("pose" | "contact", t s internal, pose (3,) map,
            extras) after each publication (the rerun stream).
        prof: where the stage timings (``covariance``, ``encode``) and the latency breakdown go.
    """

    def __init__(self, cfg: LiveConfig, on_publish: Callable[[str, float, np.ndarray, dict[str, Any]], None] | None = None,
                 prof: LatencyProfile | None = None) -> None:
        self.cfg = cfg
        self.prof = prof or LatencyProfile()
        self.pubs: dict[str, Publisher] = {}
        self.published: Counter[str] = Counter()
        self.on_publish = on_publish
        self.last_wall = -math.inf
        self._lat_t: list[float] = []  # per pose publication: message time (s), latency (s), at a contact
        self._lat: list[float] = []
        self._lat_c: list[bool] = []
        self._solved: list[float] = []  # latency of solved poses whose message was first published as a prediction (s)
        self._last: tuple[np.ndarray, np.ndarray, float] | None = None  # last solved map -> odom, covariance (map), yaw variance
        self.predicted = 0  # predictions published

    def advertise(self, tr: Transport) -> None:
        """Declare the three publishers on ``tr``."""
        c = self.cfg
        self.pubs = {
            "pose": tr.advertise(c.pose_topic, m.POSE_COV_STAMPED, depth=10),
            "tf": tr.advertise(c.tf_topic, m.TF_MESSAGE, depth=100),
            "contacts": tr.advertise(c.contacts_topic, m.CONTACT_TYPE, depth=10),
        }

    def due(self) -> bool:
        """Whether a pose is due by ``pose_rate`` (wall clock)."""
        rate = self.cfg.pose_rate
        return rate > 0 and time.monotonic() - self.last_wall >= 1.0 / rate

    @property
    def can_predict(self) -> bool:
        """Whether a solved pose has been published (:meth:`predict` needs its ``map -> odom``)."""
        return self._last is not None

    def reset_prediction(self) -> None:
        """Forget the last solved ``map -> odom`` (a new smoother: a re-initialisation)."""
        self._last = None

    def predict(self, t: float, t_out: float, raw: np.ndarray, t_recv: float) -> None:
        """Publish the odometry prediction, as AMCL between its updates: the last solved ``map -> odom``
        composed with the odometry pose ``raw`` received at ``t`` (stamp ``t_out``), with the last solved
        pose's covariance (not grown by the odometry since); latency from ``t_recv``. For a message
        whose solve is pending (a keyframe): its solved pose follows with :meth:`pose`."""
        assert self._last is not None
        map_to_odom, cov, yv = self._last
        t0 = time.perf_counter()
        self._put(t, t_out, compose(map_to_odom, raw), map_to_odom, cov, yv, t0, t0, t_recv, False)
        self.predicted += 1

    def pose(self, sm: Any, t: float, t_out: float, raw: np.ndarray, t_recv: float, at_contact: bool,
             counted: bool = True) -> None:
        """Publish the smoother's current pose and ``map -> odom`` (``raw``: the odometry pose as
        received at ``t``) stamped ``t_out`` (publisher clock); latency from ``t_recv`` (``counted``
        False: the message's prediction was published first and carries its latency; this one's goes
        to :meth:`solved_latencies`)."""
        t0 = time.perf_counter()
        pose, cov, yv = sm.current_pose_cov()
        t1 = time.perf_counter()
        map_to_odom = compose(pose, inverse(raw))
        self._last = (map_to_odom, cov, yv)
        self._put(t, t_out, pose, map_to_odom, cov, yv, t0, t1, t_recv, at_contact, counted)

    def _put(self, t: float, t_out: float, pose: np.ndarray, map_to_odom: np.ndarray, cov: np.ndarray, yv: float,
             t0: float, t1: float, t_recv: float, at_contact: bool, counted: bool = True) -> None:
        c = self.cfg
        self.pubs["pose"].put(m.encode_pose_with_covariance(t_out, pose, cov, yv, c.map_frame))
        self.pubs["tf"].put(m.encode_transform(t_out + c.transform_tolerance, map_to_odom, c.map_frame, c.odom_frame))
        self.published[c.pose_topic] += 1
        self.published[c.tf_topic] += 1
        self.last_wall = time.monotonic()
        t2 = time.perf_counter()
        if t1 > t0:
            self.prof.add("covariance", t1 - t0)
        self.prof.add("encode", t2 - t1)
        if counted:
            self.prof.publication(t_recv, t0, t2)
            self._lat.append(t2 - t_recv)
            self._lat_t.append(t)
            self._lat_c.append(at_contact)
        else:
            self._solved.append(t2 - t_recv)
        if self.on_publish is not None:
            self.on_publish("pose", t, pose, {"cov": cov, "yaw_var": yv})

    def contact(self, sm: Any, t: float, t_out: float, direction: np.ndarray) -> None:
        """Publish a contact at ``t`` (stamp ``t_out``): the robot's pose with the wall normal's heading."""
        pose = sm.current_pose()
        yaw_n = float(pose[2] + math.atan2(float(direction[1]), float(direction[0])))
        p = np.array([pose[0], pose[1], yaw_n])
        self.pubs["contacts"].put(m.encode_pose_stamped(t_out, p, self.cfg.map_frame))
        self.published[self.cfg.contacts_topic] += 1
        if self.on_publish is not None:
            self.on_publish("contact", t, p, {})

    def latency_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per pose publication: message time (s, internal timeline), receive-to-publish latency (s)
        of the sample that triggered it, and whether it followed a contact."""
        n = len(self._lat)
        return np.asarray(self._lat_t[:n]), np.asarray(self._lat[:n]), np.asarray(self._lat_c[:n], dtype=bool)

    def solved_latencies(self) -> np.ndarray:
        """Receive-to-publish latency (s) of the solved poses published after their message's prediction."""
        return np.asarray(self._solved)
