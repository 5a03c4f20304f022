"""Recorded runs as ROS bags (via ``rosbags``, no ROS install): the format contract.

A run is a ROS 2 bag directory (mcap or sqlite3 storage), a bare ``.mcap`` file or a ROS 1 ``.bag``:

============== ============================================== ========= ==========================
topic          type                                           frame     use
============== ============================================== ========= ==========================
/odom          nav_msgs/msg/Odometry                          odom ->   pose (x, y, yaw) in odom,
                                                              base_link twist in base_link
/imu           sensor_msgs/msg/Imu                            base_link linear_acceleration,
                                                                        angular_velocity
/initialpose   geometry_msgs/msg/PoseWithCovarianceStamped    map       known start (optional)
/ground_truth  geometry_msgs/msg/PoseStamped                  map       evaluation only (optional)
(bumper topic) kobuki_msgs/msg/BumperEvent or                 base_link contact source (optional)
               irobot_create_msgs/msg/HazardDetectionVector
============== ============================================== ========= ==========================

Header stamps (absolute, float seconds) are the sensor times; the bag's record time is used only for
messages without a header (kobuki BumperEvent) or with a zero stamp. ``meta.json`` beside the bag
(inside the bag directory, or ``<stem>.meta.json`` / ``meta.json`` next to a ``.bag``/``.mcap`` file)
is read into ``run.meta``; ``write_run`` also writes the ground truth there as TUM (``gt.tum``, or
``<stem>.gt.tum`` beside a ``.bag`` file).

Reading is vectorised (:mod:`graphbounce.io.rawmsg` decodes the fixed-layout types straight from the
bytes; other types and odd rows go through ``rosbags``' deserialiser); ``scripts/bench_bags.py``
measures the reading speed.

Bad input. Where the run cannot be used a :class:`~graphbounce.errors.RunError` names the file, the
topic and what was expected (missing or wrong-typed topic, empty bag, unreadable/truncated file, no
start pose, odometry or IMU unusable). Single bad messages are dropped or fixed and counted in
``run.rejected`` under ``"<topic>: <reason>"``:

- ``undecodable message`` (dropped), ``NaN/inf field`` (dropped), ``zero quaternion`` (dropped),
- ``duplicate stamp`` (later copy dropped), ``out of time order (sorted)`` (kept, re-sorted),
- ``zero header stamp (bag time used)`` (kept),
- ``gap > 5x nominal period`` (IMU/odometry gaps; details in ``run.meta["read_report"]["gaps"]``),
- ``frame jump (pose inconsistent with twist)`` (odometry resets/teleports; by default the poses after
  the jump are re-anchored so the increment across it equals the integrated twist; details in
  ``run.meta["read_report"]["odom_jumps"]``),
- bumper topics: ``unknown bumper id``, ``unknown bump frame '<frame>'`` (dropped).

:data:`DROPPED_REASONS` tells the dropping reasons from the reported-only ones.

``run.meta["read_report"]`` also lists the topics found, frame-id warnings and the start-pose source.

Modules: :mod:`.schema` (message types, typestore, stamps, :class:`BagReadConfig`), :mod:`.read`
(:func:`read_run`), :mod:`.collect` (the fast raw-message collection from ROS 1 and mcap files), :mod:`.clean` (per-topic cleaning and checks), :mod:`.bumper` (bumper/hazard
topics), :mod:`.write` (:func:`write_run`), :mod:`.summary` (:func:`run_summary`).
"""

from __future__ import annotations

from graphbounce.io.bags.bumper import CREATE3_BUMP_ANGLES, KOBUKI_BUMPER_ANGLES
from graphbounce.io.bags.read import read_run
from graphbounce.io.bags.schema import (
    DROPPED_REASONS,
    EXTRA_MSG_DEFS,
    HAZARD,
    HAZARD_VECTOR,
    IMU,
    KOBUKI_BUMPER,
    KOBUKI_ROS2_BUMPER,
    ODOMETRY,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    BagReadConfig,
    seconds_to_stamp,
    typestore,
)
from graphbounce.io.bags.summary import run_summary
from graphbounce.io.bags.write import write_run

__all__ = [
    "CREATE3_BUMP_ANGLES",
    "DROPPED_REASONS",
    "EXTRA_MSG_DEFS",
    "HAZARD",
    "HAZARD_VECTOR",
    "IMU",
    "KOBUKI_BUMPER",
    "KOBUKI_BUMPER_ANGLES",
    "KOBUKI_ROS2_BUMPER",
    "ODOMETRY",
    "POSE_COV_STAMPED",
    "POSE_STAMPED",
    "BagReadConfig",
    "read_run",
    "run_summary",
    "seconds_to_stamp",
    "typestore",
    "write_run",
]
