"""Settings of ``graphbounce live``: topics, frames, estimator, and how the network's faults are
judged (:class:`LiveConfig`; a params file's ``live:`` section sets its fields)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from graphbounce.errors import ConfigError

ESTIMATORS = ("isam2", "fixed-lag")


@dataclass(frozen=True)
class LiveConfig:
    """Topics, frames and robustness settings of :class:`LiveLocalizer`.

    Attributes:
        odom_topic / imu_topic / initialpose_topic: inputs (nav_msgs/Odometry, sensor_msgs/Imu,
            geometry_msgs/PoseWithCovarianceStamped); ``imu_topic`` None: no contact detection.
        pose_topic / tf_topic / contacts_topic: outputs.
        map_frame / odom_frame: frame ids of the outputs (REP-105).
        estimator: "isam2" or "fixed-lag" (``SmootherConfig.lag`` s window: bounded cost per update).
        pose_rate: pose + TF publications per second (wall clock) between keyframes (Hz; 0:
            keyframes only).
        transform_tolerance: the TF stamp is post-dated by this (s), as AMCL's parameter.
        queue_size: bound of the subscriber -> solver queue (samples).
        max_payload: samples larger than this are rejected (bytes).
        restart_jump: a stamp this much older than the last one is a clock restart candidate (s).
        restart_confirm: consecutive such samples that confirm a restart.
        gap_factor / min_gap: a stamp step above both gap_factor x median period and min_gap (s) is a gap.
        prestart_buffer: seconds of samples kept for replay from an initial pose's stamp.
        sync_wait: odometry and IMU are merged in stamp order (so the result does not depend on how
            the network interleaves the two topics): a sample is held until every stream that
            delivered within the last ``sync_wait`` s (wall clock) has reached its stamp.
        imu_block_s: IMU samples go to the detector in blocks spanning this long (s), before the
            odometry message that follows (the offline replay uses 0.1 s); the detector's events do not
            depend on the blocking, only their delay does (latency at contacts is counted from the
            arrival of the later of the sample that completed the event and the first one past the
            pulse-end search span, so it includes that delay but not the wait for the pulse's IMU).
        imu_block_idle_s: when the solver thread is idle (nothing queued), the IMU waiting for the
            detector goes to it once it spans this long (s), without waiting for ``imu_block_s``
            (under load the blocks stay ``imu_block_s`` long, so the detector's per-call cost does not
            grow with the replay rate).
        heading_window: with ``SmootherConfig.heading_source = "auto"``, the heading source (wheels
            or gyro) is decided from the first this-many seconds of odometry and IMU (s of stamps),
            as :func:`~graphbounce.core.heading.detect_heading_source` decides it offline from the
            whole run; nothing is estimated before (the samples are held and then replayed).
        gyro_noise_window: with a wheel heading from the profile and ``SmootherConfig.noise_measure``,
            the gyro's white noise density is measured from the first this-many seconds of IMU
            (odometry stamps; held and replayed as above); with ``auto``, from the heading window.
        clock_turn / clock_window_max: the IMU's clock is aligned to the odometry's as offline
            ``localize`` aligns the whole run (:func:`graphbounce.contacts.align_imu_clock`: the gyro's
            yaw rate against the odometry's, applied when significant), from the first window of data:
            the samples are held (as for the heading decision, at least its window) until the odometry
            has turned ``clock_turn`` rad in all (turns carry the offset's information) or for
            ``clock_window_max`` s of odometry stamps; ``clock_window_max`` 0: no alignment (s, rad).
        replay_slice_s: the held window is replayed in slices of about this much solver time (s),
            between which the solver thread takes what arrived from the subscriber queue (so a short
            queue does not overflow during the replay; what arrives is processed after it, in order).
        silence_warn: an input topic that has delivered nothing this long after the start is reported
            once (s, wall clock; 0: never).
        calibration_restarts: let the online smoother run its calibration restarts
            (``SmootherConfig.online_calib_restarts``; off: forced to 0 in ``live``). Off by default: a
            triggered restart is a full re-solve on the solver thread (gtsam holds the GIL through it,
            so nothing is published meanwhile), far beyond the latency bound at contacts.
        gc_freeze: keep the garbage collector's full collections short: everything alive when the
            solver starts (modules, map, typestore) is frozen out of collection (``gc.freeze``), and
            again, after a young collection, every ``gc_freeze_every`` s (wall clock) when the solver
            is idle; the collector then scans only what was made since (objects frozen while in a
            reference cycle are freed at exit only: ``live`` keeps its long-lived data acyclic).
        gc_freeze_every: that period (s).
    """

    odom_topic: str = "/odom"
    imu_topic: str | None = "/imu"
    initialpose_topic: str = "/initialpose"
    pose_topic: str = "/graphbounce/pose"
    tf_topic: str = "/tf"
    contacts_topic: str = "/graphbounce/contacts"
    map_frame: str = "map"
    odom_frame: str = "odom"
    estimator: str = "isam2"
    pose_rate: float = 10.0
    transform_tolerance: float = 0.0
    queue_size: int = 20000
    max_payload: int = 65536
    restart_jump: float = 1.0
    restart_confirm: int = 3
    gap_factor: float = 5.0
    min_gap: float = 0.1
    prestart_buffer: float = 1.0
    imu_block_s: float = 0.1
    imu_block_idle_s: float = 0.02
    sync_wait: float = 0.2
    heading_window: float = 10.0
    gyro_noise_window: float = 2.0
    replay_slice_s: float = 0.005
    clock_turn: float = 0.15
    clock_window_max: float = 20.0
    silence_warn: float = 5.0
    gc_freeze: bool = True
    calibration_restarts: bool = False
    gc_freeze_every: float = 30.0

    def __post_init__(self) -> None:
        for name in ("gc_freeze", "calibration_restarts"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"LiveConfig.{name}: expected true or false, got {getattr(self, name)!r}")
        if self.estimator not in ESTIMATORS:
            raise ConfigError(f"LiveConfig.estimator: expected one of {ESTIMATORS}, got {self.estimator!r}")
        for name in ("pose_rate", "transform_tolerance", "min_gap", "prestart_buffer", "sync_wait", "imu_block_s", "imu_block_idle_s", "heading_window",
                     "gyro_noise_window", "gc_freeze_every", "replay_slice_s", "clock_turn", "clock_window_max", "silence_warn"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"LiveConfig.{name}: expected a finite number >= 0, got {v}")
        for name in ("restart_jump", "gap_factor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"LiveConfig.{name}: expected a positive number, got {v}")
        for name in ("queue_size", "max_payload", "restart_confirm"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"LiveConfig.{name}: expected an integer >= 1, got {getattr(self, name)}")
