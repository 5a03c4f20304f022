"""Recorded runs as ROS bags (via ``rosbags``, no ROS install): the format contract of issue 3.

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
bytes; other types and odd rows go through ``rosbags``' deserialiser), so a 108 s run reads in well
under a second (``scripts/bench_bags.py``).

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
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graphbounce.core.geometry import between, compose, inverse, wrap_angle, yaw_to_quaternion
from graphbounce.errors import ConfigError, RunError
from graphbounce.io import rawmsg
from graphbounce.io.atomic import write_json
from graphbounce.io.tum import write_tum
from graphbounce.run import Contacts, ImuSeries, OdomSeries, PoseSeries, Run

ODOMETRY = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
KOBUKI_BUMPER = "kobuki_msgs/msg/BumperEvent"
KOBUKI_ROS2_BUMPER = "kobuki_ros_interfaces/msg/BumperEvent"
HAZARD_VECTOR = "irobot_create_msgs/msg/HazardDetectionVector"
HAZARD = "irobot_create_msgs/msg/HazardDetection"

# Message definitions of the bumper/hazard types, registered when a bag does not carry them.
_KOBUKI_BUMPER_MSG = """\
# bumper
uint8 LEFT   = 0
uint8 CENTER = 1
uint8 RIGHT  = 2
# state
uint8 RELEASED = 0
uint8 PRESSED  = 1
uint8 bumper
uint8 state
"""
_HAZARD_MSG = """\
uint8 BACKUP_LIMIT=0
uint8 BUMP=1
uint8 CLIFF=2
uint8 STALL=3
uint8 WHEEL_DROP=4
uint8 OBJECT_PROXIMITY=5
std_msgs/Header header
uint8 type
"""
_HAZARD_VECTOR_MSG = """\
std_msgs/Header header
irobot_create_msgs/HazardDetection[] detections
"""
EXTRA_MSG_DEFS: dict[str, str] = {
    KOBUKI_BUMPER: _KOBUKI_BUMPER_MSG,
    KOBUKI_ROS2_BUMPER: _KOBUKI_BUMPER_MSG,
    HAZARD: _HAZARD_MSG,
    HAZARD_VECTOR: _HAZARD_VECTOR_MSG,
}

#: Bumper centre angles in base_link (rad, CCW from x forward). kobuki: LEFT/RIGHT side points of
#: kobuki_bumper2pc (20 deg from the lateral axis); Create 3: centres of the five bumper zones of
#: irobot_create_toolbox (zone limits at +-pi/10, +-3pi/10, +-pi/2).
KOBUKI_BUMPER_ANGLES: dict[int, float] = {0: math.radians(70.0), 1: 0.0, 2: math.radians(-70.0)}
CREATE3_BUMP_ANGLES: dict[str, float] = {
    "bump_right": -2.0 * math.pi / 5.0,
    "bump_front_right": -math.pi / 5.0,
    "bump_front_center": 0.0,
    "bump_front_left": math.pi / 5.0,
    "bump_left": 2.0 * math.pi / 5.0,
}

#: Reasons in ``run.rejected`` that drop the message (the others keep or only report it).
DROPPED_REASONS = ("undecodable message", "NaN/inf field", "zero quaternion", "duplicate stamp",
                   "unknown bumper id", "unknown bump frame")

_BAG_VERSION = 8  # rosbag2 metadata version written (read by Iron, Jazzy and later)


@dataclass(frozen=True)
class BagReadConfig:
    """Tolerances of :func:`read_run` (all have working defaults).

    Attributes:
        gap_factor: a stamp difference above ``gap_factor`` x the median period counts as a gap (-).
        min_imu_coverage: minimum fraction of the odometry span covered by IMU samples (outside
            gaps); below it the IMU is unusable (-).
        max_rejected_fraction: above this fraction of dropped messages a topic is unusable (-).
        jump_translation: an odometry step whose translation differs from the integrated twist by
            more than this (plus ``jump_relative`` x the step) is a frame jump (m).
        jump_yaw: same for the heading change (rad).
        jump_relative: relative part of the jump tolerance (-).
        max_jump_fraction: more than ``max(5, this x steps)`` jumps make odometry unusable (-).
        repair_odom_jumps: re-anchor the poses after a jump so the step equals the integrated twist.
        bumper_release: hazard vectors further apart than this end a bump (s).
        fast_decode: decode known types straight from the bytes (False: ``rosbags`` deserialiser
            for every message; slower, for benchmarks and cross-checks).
    """

    gap_factor: float = 5.0
    min_imu_coverage: float = 0.5
    max_rejected_fraction: float = 0.5
    jump_translation: float = 0.10
    jump_yaw: float = 0.20
    jump_relative: float = 0.5
    max_jump_fraction: float = 0.01
    repair_odom_jumps: bool = True
    bumper_release: float = 0.2
    fast_decode: bool = True


# --------------------------------------------------------------------------------------------
# typestores


@lru_cache(maxsize=2)
def typestore(ros1: bool = False) -> Any:
    """The ``rosbags`` typestore used for this package: ROS 2 Humble (or ROS 1 Noetic when
    ``ros1``) plus the kobuki and Create 3 bumper/hazard types."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in EXTRA_MSG_DEFS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


# --------------------------------------------------------------------------------------------
# time helpers


def _stamp_ns(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    return np.asarray(sec, dtype=np.int64) * 1_000_000_000 + np.asarray(nsec, dtype=np.int64)


def _ns_to_s(ns: np.ndarray) -> np.ndarray:
    ns = np.asarray(ns, dtype=np.int64)
    sec = ns // 1_000_000_000
    return sec.astype(np.float64) + (ns - sec * 1_000_000_000).astype(np.float64) * 1e-9


def seconds_to_stamp(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float seconds (N,) -> (sec, nanosec) int64 arrays such that ``sec + nanosec * 1e-9 == t``
    exactly in float64 for absolute stamps (the float grid at 1.7e9 s is ~240 ns)."""
    t = np.asarray(t, dtype=np.float64)
    sec = np.floor(t)
    nsec = np.rint((t - sec) * 1e9)
    carry = nsec >= 1e9
    sec = np.where(carry, sec + 1, sec)
    nsec = np.where(carry, 0, nsec)
    return sec.astype(np.int64), nsec.astype(np.int64)


# --------------------------------------------------------------------------------------------
# reading


@dataclass
class _Topic:
    name: str
    msgtype: str
    raws: list[bytes]
    rec_ns: list[int]
    count: int = 0  # messages in the bag index (read or not)


def _locate(path: Path) -> tuple[Path, list[Path]]:
    """Bag path for AnyReader and the meta.json candidates."""
    if not path.exists():
        raise RunError(f"{path}: run not found (expected a ROS 2 bag directory, a .mcap file or a ROS 1 .bag)")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path, [path / "meta.json"]
        inner = sorted(path.glob("*.bag")) + sorted(path.glob("*.mcap"))
        if len(inner) == 1:
            return inner[0], [path / "meta.json"]
        listing = ", ".join(sorted(p.name for p in path.iterdir())[:10]) or "nothing"
        raise RunError(
            f"{path}: not a bag directory: no metadata.yaml and not exactly one .bag/.mcap file inside "
            f"(found: {listing})"
        )
    if path.suffix not in (".bag", ".mcap"):
        raise RunError(f"{path}: unsupported file; expected a ROS 2 bag directory, a .mcap file or a ROS 1 .bag")
    return path, [path.with_name(path.stem + ".meta.json"), path.parent / "meta.json"]


def _collect_ros1_fast(reader: Any, conns: Sequence[Any], topics: dict[str, _Topic]) -> bool:
    """ROS 1: slice message records straight out of each chunk, one chunk in memory at a time.

    ``rosbags``' ROS 1 reader parses every record header in Python (~7 us a message); here the bag
    index (already read by ``rosbags``) gives each message's chunk and offset, chunks are visited in
    file order and the data is sliced after the record header. Returns False (nothing collected)
    when the reader does not look as expected, so the caller uses ``reader.messages``.
    """
    import struct

    if len(reader.readers) != 1:
        return False
    r1 = reader.readers[0]
    indexes, chunks, bio = getattr(r1, "indexes", None), getattr(r1, "chunks", None), getattr(r1, "bio", None)
    if not isinstance(indexes, dict) or not isinstance(chunks, dict) or bio is None:
        return False
    lists = [indexes.get(c.id, []) for c in conns]
    if not any(lists):
        return True
    cpos = np.array([e.chunk_pos for lst in lists for e in lst], dtype=np.int64)
    offs = np.array([e.offset for lst in lists for e in lst], dtype=np.int64)
    which = np.concatenate([np.full(len(lst), i) for i, lst in enumerate(lists)])
    seq = np.concatenate([np.arange(len(lst)) for lst in lists])
    order = np.lexsort((offs, cpos))  # file order: each chunk decompressed once
    out: list[list[bytes | None]] = [[None] * len(lst) for lst in lists]
    unpack = struct.Struct("<I").unpack_from
    current, buf = -1, b""
    for k in order:
        pos = int(cpos[k])
        if pos != current:
            chunk = chunks[pos]
            bio.seek(chunk.datapos)
            buf = chunk.decompressor(bio.read(chunk.datasize))
            current = pos
        off = int(offs[k])
        (hlen,) = unpack(buf, off)
        if b"op=\x02" not in buf[off + 4 : off + 4 + hlen]:
            return _reset(topics, conns)  # not a message record at the indexed offset
        dpos = off + 4 + hlen
        (dlen,) = unpack(buf, dpos)
        if dpos + 4 + dlen > len(buf):
            raise RunError(f"{reader.paths[0]}: message record overruns its chunk (truncated or corrupt bag)")
        out[which[k]][seq[k]] = buf[dpos + 4 : dpos + 4 + dlen]
    for c, lst, raws in zip(conns, lists, out):
        top = topics[c.topic]
        top.raws.extend(raws)  # type: ignore[arg-type]
        top.rec_ns.extend(e.time for e in lst)
    for name in {c.topic for c in conns}:
        if sum(c.topic == name for c in conns) > 1:  # several publishers: merge in record-time order
            top = topics[name]
            o = np.argsort(np.asarray(top.rec_ns, dtype=np.int64), kind="stable")
            top.raws[:] = [top.raws[i] for i in o]
            top.rec_ns[:] = [top.rec_ns[i] for i in o]
    return True


def _reset(topics: dict[str, _Topic], conns: Sequence[Any]) -> bool:
    for c in conns:
        topics[c.topic].raws.clear()
        topics[c.topic].rec_ns.clear()
    return False


def _bag_error(path: Path, exc: BaseException) -> RunError:
    return RunError(
        f"{path}: cannot read bag ({type(exc).__name__}: {exc}); expected a readable ROS 2 bag "
        "(metadata.yaml + .mcap/.db3), .mcap or ROS 1 .bag -- the file may be truncated or corrupt"
    )


def _read_meta(candidates: Sequence[Path]) -> tuple[dict[str, Any], str | None]:
    for cand in candidates:
        if cand.is_file():
            try:
                meta = json.loads(cand.read_text())
            except (OSError, ValueError) as exc:
                raise RunError(f"{cand}: cannot parse meta.json ({exc}); expected a JSON object") from exc
            if not isinstance(meta, dict):
                raise RunError(f"{cand}: meta.json must hold a JSON object, got {type(meta).__name__}")
            return meta, str(cand)
    return {}, None


def _deserialize(reader: Any, raw: bytes, msgtype: str, ros1: bool) -> Any:
    """Deserialise with the bag's types, or ours for types the bag does not define."""
    if msgtype in reader.typestore.fielddefs:
        return reader.deserialize(raw, msgtype)
    store = typestore(ros1)
    return store.deserialize_ros1(raw, msgtype) if ros1 else store.deserialize_cdr(raw, msgtype)


def _xyz(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _xyzw(q: Any) -> list[float]:
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


def _fields_from_msg(msg: Any, msgtype: str) -> dict[str, Any]:
    """The columns :func:`rawmsg.decode` would give, from a deserialised message."""
    f: dict[str, Any] = {"sec": int(msg.header.stamp.sec), "nsec": int(msg.header.stamp.nanosec),
                         "frame_id": str(msg.header.frame_id)}
    if msgtype == IMU:
        f.update(orientation=_xyzw(msg.orientation), angular_velocity=_xyz(msg.angular_velocity),
                 linear_acceleration=_xyz(msg.linear_acceleration))
    elif msgtype == ODOMETRY:
        f.update(child_frame_id=str(msg.child_frame_id), position=_xyz(msg.pose.pose.position),
                 orientation=_xyzw(msg.pose.pose.orientation), linear=_xyz(msg.twist.twist.linear),
                 angular=_xyz(msg.twist.twist.angular))
    elif msgtype == POSE_STAMPED:
        f.update(position=_xyz(msg.pose.position), orientation=_xyzw(msg.pose.orientation))
    elif msgtype == POSE_COV_STAMPED:
        f.update(position=_xyz(msg.pose.pose.position), orientation=_xyzw(msg.pose.pose.orientation),
                 pose_covariance=np.asarray(msg.pose.covariance, dtype=float).ravel())
    return f


def _decode_topic(reader: Any, top: _Topic, ros1: bool, cfg: BagReadConfig, rejected: dict[str, int]) -> rawmsg.Decoded:
    """Fast decode with per-message fallback; rows that fail both stay ``ok`` False (counted)."""
    n = len(top.raws)
    if cfg.fast_decode:
        dec = rawmsg.decode(top.raws, top.msgtype, ros1)
    else:
        dec = rawmsg.decode([], top.msgtype, ros1)
        dec = _empty_like(dec, n)
    bad = 0
    for i in np.flatnonzero(~dec.ok):
        try:
            f = _fields_from_msg(_deserialize(reader, top.raws[i], top.msgtype, ros1), top.msgtype)
        except Exception:  # noqa: BLE001 -- any decoder failure means this one message is unusable
            bad += 1
            continue
        for k, col in dec.scalars.items():
            if k in f:
                col[i] = f[k]
        for k, col in dec.floats.items():
            if k in f:
                col[i] = f[k]
        for k, col in dec.strings.items():
            if k in f:
                col[i] = f[k]
        dec.ok[i] = True
    if bad:
        _count(rejected, top.name, "undecodable message", bad)
    return dec


def _empty_like(dec: rawmsg.Decoded, n: int) -> rawmsg.Decoded:
    return rawmsg.Decoded(
        ok=np.zeros(n, dtype=bool),
        scalars={k: np.zeros(n, dtype=np.int64) for k in dec.scalars},
        floats={k: np.zeros((n, v.shape[1])) for k, v in dec.floats.items()},
        strings={k: np.full(n, None, dtype=object) for k in dec.strings},
    )


def _count(rejected: dict[str, int], topic: str, reason: str, n: int) -> None:
    if n:
        key = f"{topic}: {reason}"
        rejected[key] = rejected.get(key, 0) + int(n)


def _clean(
    top: _Topic,
    dec: rawmsg.Decoded,
    used: Sequence[str],
    rejected: dict[str, int],
    quaternion: bool,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Drop bad rows, fix zero stamps, sort by stamp and drop duplicate stamps.

    Returns:
        (t_ns sorted, kept row indices into the topic's messages, {field: rows}).
    """
    keep = dec.ok.copy()
    finite = np.ones(len(keep), dtype=bool)
    for name in used:
        finite &= np.all(np.isfinite(dec.floats[name]), axis=1)
    _count(rejected, top.name, "NaN/inf field", int(np.sum(keep & ~finite)))
    keep &= finite
    if quaternion:
        qn = np.linalg.norm(dec.floats["orientation"], axis=1)
        zero_q = keep & ~(qn > 1e-9)
        _count(rejected, top.name, "zero quaternion", int(np.sum(zero_q)))
        keep &= ~zero_q
    idx = np.flatnonzero(keep)
    t_ns = _stamp_ns(dec.scalars["sec"][idx], dec.scalars["nsec"][idx])
    zero = t_ns == 0
    if np.any(zero):
        rec = np.asarray(top.rec_ns, dtype=np.int64)[idx]
        t_ns = np.where(zero, rec, t_ns)
        _count(rejected, top.name, "zero header stamp (bag time used)", int(np.sum(zero)))
    order = np.argsort(t_ns, kind="stable")
    if len(t_ns) > 1:
        # Each message is counted once: a later copy of a stamp is a duplicate (dropped), otherwise a
        # message stamped before one received earlier is out of order (kept, sorted into place).
        dup_sorted = np.concatenate([[False], t_ns[order][1:] == t_ns[order][:-1]])
        dup = np.zeros(len(t_ns), dtype=bool)
        dup[order] = dup_sorted
        late = np.concatenate([[False], t_ns[1:] < np.maximum.accumulate(t_ns)[:-1]])
        _count(rejected, top.name, "out of time order (sorted)", int(np.sum(late & ~dup)))
        _count(rejected, top.name, "duplicate stamp", int(np.sum(dup)))
        order = order[~dup_sorted]
    t_ns, idx = t_ns[order], idx[order]
    return t_ns, idx, {k: v[idx] for k, v in dec.floats.items()}


def _yaw(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _frames(dec: rawmsg.Decoded, idx: np.ndarray, name: str) -> list[str]:
    col = dec.strings[name][idx]
    return sorted({str(s) for s in col if s is not None})


def _gaps(topic: str, t: np.ndarray, cfg: BagReadConfig, rejected: dict[str, int], report: dict[str, Any]) -> float:
    """Count gaps (> gap_factor x median period); return their total length (s)."""
    if len(t) < 3:
        return 0.0
    dt = np.diff(t)
    nominal = float(np.median(dt))
    if nominal <= 0:
        return 0.0
    big = np.flatnonzero(dt > cfg.gap_factor * nominal)
    _count(rejected, topic, f"gap > {cfg.gap_factor:g}x nominal period", len(big))
    if len(big):
        report.setdefault("gaps", {})[topic] = {
            "nominal_period": nominal,
            "gaps": [[float(t[i]), float(dt[i])] for i in big[:100]],
        }
    return float(np.sum(dt[big] - nominal))


def _odom_jumps(
    topic: str, t: np.ndarray, pose: np.ndarray, twist: np.ndarray, cfg: BagReadConfig,
    rejected: dict[str, int], report: dict[str, Any],
) -> tuple[np.ndarray, int]:
    """Find steps where the pose change disagrees with the integrated twist; optionally re-anchor."""
    if len(t) < 2:
        return pose, 0
    if not np.any(twist):
        report.setdefault("notes", []).append(f"{topic}: twist is all zero; frame-jump check skipped")
        return pose, 0
    dt = np.diff(t)[:, None]
    expect = 0.5 * (twist[:-1] + twist[1:]) * dt  # body-frame increment (vx dt, vy dt, wz dt)
    step = between(pose[:-1], pose[1:])
    err_xy = np.hypot(step[:, 0] - expect[:, 0], step[:, 1] - expect[:, 1])
    err_yaw = np.abs(wrap_angle(step[:, 2] - expect[:, 2]))
    tol_xy = cfg.jump_translation + cfg.jump_relative * np.hypot(expect[:, 0], expect[:, 1])
    tol_yaw = cfg.jump_yaw + cfg.jump_relative * np.abs(expect[:, 2])
    jumps = np.flatnonzero((err_xy > tol_xy) | (err_yaw > tol_yaw))
    if len(jumps) == 0:
        return pose, 0
    _count(rejected, topic, "frame jump (pose inconsistent with twist)", len(jumps))
    report["odom_jumps"] = [
        {"t": float(t[k + 1]), "translation_error": float(err_xy[k]), "yaw_error": float(err_yaw[k])}
        for k in jumps[:100]
    ]
    if cfg.repair_odom_jumps:
        pose = pose.copy()
        for k in jumps:
            target = compose(pose[k], expect[k])
            corr = compose(target, inverse(pose[k + 1]))
            pose[k + 1 :] = compose(corr, pose[k + 1 :])
        report["odom_jumps_repaired"] = True
    return pose, len(jumps)


def _topic_listing(topics: dict[str, _Topic]) -> str:
    if not topics:
        return "none"
    return ", ".join(f"{t.name} ({t.msgtype}, {max(t.count, len(t.raws))} msgs)" for t in sorted(topics.values(), key=lambda x: x.name))


def _require(path: Path, topics: dict[str, _Topic], name: str, expected: Sequence[str], what: str) -> _Topic:
    top = topics.get(name)
    if top is None:
        raise RunError(
            f"{path}: no topic '{name}' ({what}, expected type {' or '.join(expected)}); "
            f"available topics: {_topic_listing(topics)}"
        )
    if top.msgtype not in expected:
        raise RunError(f"{path}: topic '{name}' has type {top.msgtype}; expected {' or '.join(expected)}")
    if not top.raws:
        raise RunError(f"{path}: topic '{name}' ({top.msgtype}) has no messages; {what} is required")
    return top


def read_run(
    path: str | Path,
    odom_topic: str = "/odom",
    imu_topic: str | None = "/imu",
    initialpose_topic: str | None = "/initialpose",
    ground_truth_topic: str | None = "/ground_truth",
    bumper_topic: str | None = None,
    initial_pose: Sequence[float] | None = None,
    *,
    require_initial_pose: bool = True,
    config: BagReadConfig | None = None,
) -> Run:
    """Read a recorded run into time-sorted numpy arrays, once.

    Args:
        path: ROS 2 bag directory (mcap or sqlite3), bare ``.mcap``, ROS 1 ``.bag``, or a directory
            holding exactly one ``.bag``/``.mcap`` (as :func:`write_run` with ``ros1=True`` makes).
        odom_topic: nav_msgs/msg/Odometry; pose in ``odom`` (m, rad), twist in ``base_link``.
        imu_topic: sensor_msgs/msg/Imu in ``base_link``; None to read no IMU (empty series).
        initialpose_topic: geometry_msgs/msg/PoseWithCovarianceStamped (or PoseStamped) in ``map``;
            the last message stamped at or before the first odometry stamp (else the first) is the
            start pose; its 6x6 covariance gives the (x, y, yaw) 3x3 block (all-zero -> None).
        ground_truth_topic: geometry_msgs/msg/PoseStamped (PoseWithCovarianceStamped and Odometry
            accepted) in ``map``; evaluation only.
        bumper_topic: kobuki_msgs/msg/BumperEvent (or kobuki_ros_interfaces) or
            irobot_create_msgs/msg/HazardDetectionVector; read into ``run.bumper`` as
            ``Contacts(source="bumper")``: one event per PRESSED (kobuki, at bag time) or per bump
            zone appearing in the hazard vector (Create 3, debounced by ``bumper_release``), force
            direction = minus the unit vector to the bumper zone centre (:data:`KOBUKI_BUMPER_ANGLES`,
            :data:`CREATE3_BUMP_ANGLES`), magnitude NaN (a bumper measures no acceleration).
        initial_pose: (x, y, yaw) in ``map`` (m, rad); when given it overrides the bag's start pose.
        require_initial_pose: raise if neither the bag nor ``initial_pose`` gives a start pose.
        config: tolerances, :class:`BagReadConfig`.

    Returns:
        The :class:`~graphbounce.run.Run`, with ``rejected`` counts and ``meta["read_report"]``.

    Raises:
        RunError: the run cannot be used (see the module docstring).
        ConfigError: ``initial_pose`` is not three finite numbers.
    """
    cfg = config or BagReadConfig()
    p = Path(path)
    bag, meta_candidates = _locate(p)
    meta, meta_path = _read_meta(meta_candidates)

    from rosbags.highlevel import AnyReader

    rejected: dict[str, int] = {}
    report: dict[str, Any] = {"path": str(p), "meta_json": meta_path}
    wanted = [t for t in (odom_topic, imu_topic, initialpose_topic, ground_truth_topic, bumper_topic) if t]
    try:
        reader = AnyReader([bag], default_typestore=typestore(False))
        reader.open()
    except RunError:
        raise
    except Exception as exc:  # noqa: BLE001 -- rosbags/sqlite/mcap raise many types for bad files
        raise _bag_error(bag, exc) from exc
    try:
        ros1 = not reader.is2
        report["format"] = "ros1" if ros1 else "ros2"
        report["storage"] = "ros1" if ros1 else (
            "mcap" if bag.suffix == ".mcap" or any(bag.glob("*.mcap")) else "sqlite3")
        topics: dict[str, _Topic] = {}
        for conn in reader.connections:
            if conn.topic not in topics:
                topics[conn.topic] = _Topic(conn.topic, conn.msgtype, [], [])
        report["topics"] = {}
        if not topics:
            raise RunError(f"{p}: bag is empty (no topics, no messages); expected {odom_topic} ({ODOMETRY}) and "
                           f"{imu_topic} ({IMU})")
        conns = [c for c in reader.connections if c.topic in wanted]
        # Hot loop (~60 k messages): bound methods per connection, nothing else.
        sinks = {id(c): (topics[c.topic].raws.append, topics[c.topic].rec_ns.append) for c in conns}
        try:
            if not (ros1 and cfg.fast_decode and _collect_ros1_fast(reader, conns, topics)):
                for conn, t_rec, raw in reader.messages(connections=conns):
                    add_raw, add_rec = sinks[id(conn)]
                    add_raw(raw)
                    add_rec(t_rec)
        except Exception as exc:  # noqa: BLE001
            n_read = sum(len(t.raws) for t in topics.values())
            raise RunError(
                f"{bag}: bag is truncated or corrupt: reading failed after {n_read} messages "
                f"({type(exc).__name__}: {exc}); expected a complete ROS bag"
            ) from exc
        report["topics"] = {
            name: {"type": info.msgtype, "count": int(info.msgcount)} for name, info in reader.topics.items()
        }
        for name, info in reader.topics.items():
            if name in topics:
                topics[name].count = int(info.msgcount)
        if sum(int(i.msgcount) for i in reader.topics.values()) == 0 and not any(t.raws for t in topics.values()):
            raise RunError(f"{p}: bag is empty (topics {', '.join(sorted(topics))} but no messages)")

        ctx = _Ctx(p, reader, ros1, cfg, rejected, report, topics)
        odom = _read_odom(ctx, odom_topic)
        imu = _read_imu(ctx, imu_topic, odom) if imu_topic else ImuSeries(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
        init, init_cov = _read_start_pose(ctx, initialpose_topic, odom, initial_pose, require_initial_pose)
        gt = _read_ground_truth(ctx, ground_truth_topic) if ground_truth_topic else None
        bumper = None
        if bumper_topic:
            top = topics.get(bumper_topic)
            if top is None:
                raise RunError(f"{p}: no bumper topic '{bumper_topic}' (expected {KOBUKI_BUMPER} or {HAZARD_VECTOR}); "
                               f"available topics: {_topic_listing(topics)}")
            bumper = _read_bumper(reader, top, ros1, cfg, rejected)
    finally:
        reader.close()

    meta = dict(meta)
    meta["read_report"] = report
    return Run(odom=odom, imu=imu, initial_pose=init, initial_cov=init_cov, ground_truth=gt, bumper=bumper,
               meta=meta, source=str(p), rejected=rejected)


@dataclass
class _Ctx:
    """What the per-topic readers share."""

    path: Path
    reader: Any
    ros1: bool
    cfg: BagReadConfig
    rejected: dict[str, int]
    report: dict[str, Any]
    topics: dict[str, _Topic]

    def decode(self, top: _Topic) -> rawmsg.Decoded:
        return _decode_topic(self.reader, top, self.ros1, self.cfg, self.rejected)


def _read_odom(ctx: _Ctx, name: str) -> OdomSeries:
    """/odom: pose (x, y, yaw) in odom, twist (vx, vy, wz) in base_link; gaps and frame jumps."""
    top = _require(ctx.path, ctx.topics, name, [ODOMETRY], "wheel odometry")
    dec = ctx.decode(top)
    n_msgs = len(top.raws)
    t_ns, idx, f = _clean(top, dec, ["position", "orientation", "linear", "angular"], ctx.rejected, True)
    if len(t_ns) < 2:
        raise RunError(f"{ctx.path}: topic '{name}' has {len(t_ns)} usable message(s) of {n_msgs}; "
                       "odometry needs at least 2 valid nav_msgs/msg/Odometry messages")
    _check_fraction(ctx.path, name, n_msgs, len(t_ns), ctx.cfg)
    t = _ns_to_s(t_ns)
    pose = np.column_stack([f["position"][:, 0], f["position"][:, 1], _yaw(f["orientation"])])
    twist = np.column_stack([f["linear"][:, 0], f["linear"][:, 1], f["angular"][:, 2]])
    _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "odom")
    _frame_check(ctx.report, name, "child_frame_id", _frames(dec, idx, "child_frame_id"), "base_link")
    _gaps(name, t, ctx.cfg, ctx.rejected, ctx.report)
    pose, n_jumps = _odom_jumps(name, t, pose, twist, ctx.cfg, ctx.rejected, ctx.report)
    if n_jumps > max(5, ctx.cfg.max_jump_fraction * (len(t) - 1)):
        raise RunError(
            f"{ctx.path}: topic '{name}' unusable: {n_jumps} frame jumps in {len(t) - 1} steps "
            "(pose changes inconsistent with the twist); expected a continuous odom frame"
        )
    return OdomSeries(t=t, pose=pose, twist=twist)


def _read_imu(ctx: _Ctx, name: str, odom: OdomSeries) -> ImuSeries:
    """/imu: acceleration and angular velocity in base_link; gaps and coverage of the odometry span."""
    top = _require(ctx.path, ctx.topics, name, [IMU], "IMU")
    dec = ctx.decode(top)
    n_msgs = len(top.raws)
    t_ns, idx, f = _clean(top, dec, ["angular_velocity", "linear_acceleration"], ctx.rejected, False)
    if len(t_ns) < 2:
        raise RunError(f"{ctx.path}: topic '{name}' has {len(t_ns)} usable message(s) of {n_msgs}; "
                       "expected sensor_msgs/msg/Imu samples through the run")
    _check_fraction(ctx.path, name, n_msgs, len(t_ns), ctx.cfg)
    t = _ns_to_s(t_ns)
    _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "base_link")
    gap_total = _gaps(name, t, ctx.cfg, ctx.rejected, ctx.report)
    span = odom.t[-1] - odom.t[0]
    covered = min(t[-1], odom.t[-1]) - max(t[0], odom.t[0]) - gap_total
    coverage = covered / span if span > 0 else 0.0
    ctx.report["imu_coverage"] = float(coverage)
    if coverage < ctx.cfg.min_imu_coverage:
        raise RunError(
            f"{ctx.path}: topic '{name}' unusable: IMU covers {max(coverage, 0.0):.0%} of the odometry span "
            f"[{odom.t[0]:.3f}, {odom.t[-1]:.3f}] s (IMU stamps [{t[0]:.3f}, {t[-1]:.3f}] s, "
            f"gaps {gap_total:.3f} s); expected at least {ctx.cfg.min_imu_coverage:.0%} on the same clock"
        )
    return ImuSeries(t=t, acc=f["linear_acceleration"].copy(), gyro=f["angular_velocity"].copy())


def _read_start_pose(
    ctx: _Ctx, name: str | None, odom: OdomSeries, initial_pose: Sequence[float] | None, required: bool,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Start pose in map from the bag's /initialpose or the argument (which wins)."""
    init, init_cov, source = None, None, None
    top = ctx.topics.get(name) if name else None
    if top is not None and top.raws:
        if top.msgtype not in (POSE_COV_STAMPED, POSE_STAMPED):
            raise RunError(f"{ctx.path}: topic '{name}' has type {top.msgtype}; expected {POSE_COV_STAMPED}")
        dec = ctx.decode(top)
        t_ns, idx, f = _clean(top, dec, ["position", "orientation"], ctx.rejected, True)
        if len(t_ns):
            before = np.flatnonzero(_ns_to_s(t_ns) <= odom.t[0])
            k = int(before[-1]) if len(before) else 0
            init = np.array([f["position"][k, 0], f["position"][k, 1], _yaw(f["orientation"][k : k + 1])[0]])
            if "pose_covariance" in f:
                c3 = f["pose_covariance"][k].reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
                if np.all(np.isfinite(c3)) and np.any(c3):
                    init_cov = c3.copy()
            source = f"bag topic {name}"
            if len(t_ns) > 1:
                ctx.report.setdefault("notes", []).append(
                    f"{name}: {len(t_ns)} messages; used the one stamped {_ns_to_s(t_ns[k : k + 1])[0]:.3f} s")
            _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "map")
    if initial_pose is not None:
        arr = np.asarray(initial_pose, dtype=float).ravel()
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ConfigError(f"initial pose must be three finite numbers X Y YAW (m, m, rad), got {initial_pose!r}")
        if init is not None:
            ctx.report.setdefault("notes", []).append("initial pose argument overrides the bag's start pose")
        init, init_cov, source = arr, None, "argument"
    if init is None and required:
        raise RunError(
            f"{ctx.path}: no start pose: topic '{name}' ({POSE_COV_STAMPED} in map) is not in the bag "
            f"(available topics: {_topic_listing(ctx.topics)}); pass --initial-pose X Y YAW"
        )
    ctx.report["initial_pose_source"] = source
    return init, init_cov


def _read_ground_truth(ctx: _Ctx, name: str) -> PoseSeries | None:
    """/ground_truth (evaluation only): poses in map; None if absent."""
    top = ctx.topics.get(name)
    if top is None or not top.raws:
        return None
    if top.msgtype not in (POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY):
        raise RunError(f"{ctx.path}: topic '{name}' has type {top.msgtype}; expected {POSE_STAMPED}")
    dec = ctx.decode(top)
    t_ns, idx, f = _clean(top, dec, ["position", "orientation"], ctx.rejected, True)
    if not len(t_ns):
        return None
    _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "map")
    return PoseSeries(t=_ns_to_s(t_ns), pose=np.column_stack(
        [f["position"][:, 0], f["position"][:, 1], _yaw(f["orientation"])]))


def _check_fraction(path: Path, topic: str, n_msgs: int, n_kept: int, cfg: BagReadConfig) -> None:
    if n_msgs and (n_msgs - n_kept) / n_msgs > cfg.max_rejected_fraction:
        raise RunError(
            f"{path}: topic '{topic}' unusable: {n_msgs - n_kept} of {n_msgs} messages rejected "
            f"(see counts); expected at most {cfg.max_rejected_fraction:.0%} bad messages"
        )


def _frame_check(report: dict[str, Any], topic: str, field: str, frames: list[str], expected: str) -> None:
    bad = [f for f in frames if f.lstrip("/") != expected]
    if bad:
        report.setdefault("frame_warnings", []).append(f"{topic}: {field} {bad} (expected '{expected}')")


def _read_bumper(reader: Any, top: _Topic, ros1: bool, cfg: BagReadConfig, rejected: dict[str, int]) -> Contacts:
    """Bumper/hazard messages -> contact events with the force direction in base_link."""
    ts: list[float] = []
    dirs: list[tuple[float, float]] = []
    if top.msgtype in (KOBUKI_BUMPER, KOBUKI_ROS2_BUMPER):
        for raw, rec in zip(top.raws, top.rec_ns):
            try:
                msg = _deserialize(reader, raw, top.msgtype, ros1)
            except Exception:  # noqa: BLE001
                _count(rejected, top.name, "undecodable message", 1)
                continue
            if int(msg.state) != 1:  # RELEASED
                continue
            ang = KOBUKI_BUMPER_ANGLES.get(int(msg.bumper))
            if ang is None:
                _count(rejected, top.name, "unknown bumper id", 1)
                continue
            ts.append(float(_ns_to_s(np.array([rec]))[0]))  # BumperEvent has no header: bag time
            dirs.append((-math.cos(ang), -math.sin(ang)))
    elif top.msgtype == HAZARD_VECTOR:
        active: dict[str, float] = {}  # frame -> time of the last vector holding it
        for raw, rec in zip(top.raws, top.rec_ns):
            try:
                msg = _deserialize(reader, raw, top.msgtype, ros1)
            except Exception:  # noqa: BLE001
                _count(rejected, top.name, "undecodable message", 1)
                continue
            t_msg = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec) or int(rec)
            t_msg_s = float(_ns_to_s(np.array([t_msg]))[0])
            now: set[str] = set()
            for det in msg.detections:
                if int(det.type) != 1:  # BUMP only
                    continue
                frame = str(det.header.frame_id).rsplit("/", 1)[-1]
                ang = CREATE3_BUMP_ANGLES.get(frame)
                if ang is None:
                    _count(rejected, top.name, f"unknown bump frame '{frame}'", 1)
                    continue
                now.add(frame)
                last = active.get(frame)
                if last is None or t_msg_s - last > cfg.bumper_release:
                    t_det = int(det.header.stamp.sec) * 1_000_000_000 + int(det.header.stamp.nanosec) or t_msg
                    ts.append(float(_ns_to_s(np.array([t_det]))[0]))
                    dirs.append((-math.cos(ang), -math.sin(ang)))
                active[frame] = t_msg_s
            for frame in list(active):
                if frame not in now:
                    del active[frame]
    else:
        raise RunError(f"{reader.paths[0]}: bumper topic '{top.name}' has type {top.msgtype}; "
                       f"expected {KOBUKI_BUMPER}, {KOBUKI_ROS2_BUMPER} or {HAZARD_VECTOR}")
    if not ts:
        return Contacts.empty("bumper")
    order = np.argsort(np.asarray(ts), kind="stable")
    return Contacts(t=np.asarray(ts)[order], direction=np.asarray(dirs, dtype=float)[order],
                    magnitude=np.full(len(ts), np.nan), source="bumper")


# --------------------------------------------------------------------------------------------
# writing


def _check_writable(run: Run, out: Path) -> None:
    """Shapes the contract needs; a wrong one would otherwise surface as a numpy error mid-write."""
    def shape(name: str, t: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
        t = np.asarray(t)
        if t.ndim != 1:
            raise RunError(f"{out}: cannot write run: {name}.t must be 1-D (s), got shape {t.shape}")
        for field, a in arrays.items():
            if np.shape(a) != (len(t), 3):
                raise RunError(f"{out}: cannot write run: {name}.{field} must have shape ({len(t)}, 3), "
                               f"got {np.shape(a)}")

    if len(run.odom) == 0:
        raise RunError(f"{out}: cannot write run: odometry is empty (the contract needs /odom)")
    shape("odom", run.odom.t, {"pose": run.odom.pose, "twist": run.odom.twist})
    shape("imu", run.imu.t, {"acc": run.imu.acc, "gyro": run.imu.gyro})
    if run.ground_truth is not None:
        shape("ground_truth", run.ground_truth.t, {"pose": run.ground_truth.pose})
    if run.initial_pose is not None and np.shape(run.initial_pose) != (3,):
        raise RunError(f"{out}: cannot write run: initial_pose must be (x, y, yaw), got shape {np.shape(run.initial_pose)}")
    if run.initial_cov is not None and np.shape(run.initial_cov) != (3, 3):
        raise RunError(f"{out}: cannot write run: initial_cov must be 3x3, got shape {np.shape(run.initial_cov)}")
    if run.bumper is not None and np.shape(run.bumper.direction) != (len(run.bumper), 2):
        raise RunError(f"{out}: cannot write run: bumper.direction must have shape ({len(run.bumper)}, 2)")


def _looks_like_run(p: Path) -> bool:
    if p.is_file():
        return p.suffix == ".bag"
    return any((p / n).exists() for n in ("metadata.yaml", "meta.json")) or any(p.glob("*.bag"))


def _bumper_messages(contacts: Contacts, ros1: bool) -> tuple[np.ndarray, list[bytes]]:
    """HazardDetectionVector messages (one BUMP per contact, nearest Create 3 zone)."""
    store = typestore(ros1)
    T = store.types
    names = list(CREATE3_BUMP_ANGLES)
    angles = np.array([CREATE3_BUMP_ANGLES[n] for n in names])
    sec, nsec = seconds_to_stamp(contacts.t)
    raws = []
    for i in range(len(contacts)):
        d = contacts.direction[i]
        ang = math.atan2(-d[1], -d[0])  # bumper position = opposite of the force direction
        zone = names[int(np.argmin(np.abs(wrap_angle(angles - ang))))]
        stamp = T["builtin_interfaces/msg/Time"](sec=int(sec[i]), nanosec=int(nsec[i]))
        hkw: dict[str, Any] = {"seq": i} if ros1 else {}
        det = T[HAZARD](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=zone, **hkw), type=1)
        msg = T[HAZARD_VECTOR](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link", **hkw),
                               detections=[det])
        raws.append(bytes(store.serialize_ros1(msg, HAZARD_VECTOR) if ros1 else store.serialize_cdr(msg, HAZARD_VECTOR)))
    return _stamp_ns(sec, nsec), raws


def _series_rows(run: Run, ros1: bool, topics: dict[str, str]) -> list[tuple[str, str, np.ndarray, Any]]:
    """(topic, msgtype, stamps ns, rows) for every series of the run."""
    out: list[tuple[str, str, np.ndarray, Any]] = []
    o = run.odom
    n = len(o)
    sec, nsec = seconds_to_stamp(o.t)
    z = np.zeros(n)
    rows = rawmsg.encode(ODOMETRY, ros1, sec, nsec, {
        "position": np.column_stack([o.pose[:, 0], o.pose[:, 1], z]),
        "orientation": yaw_to_quaternion(o.pose[:, 2]),
        "linear": np.column_stack([o.twist[:, 0], o.twist[:, 1], z]),
        "angular": np.column_stack([z, z, o.twist[:, 2]]),
    }, {"frame_id": "odom", "child_frame_id": "base_link"})
    out.append((topics["odom"], ODOMETRY, _stamp_ns(sec, nsec), rows))
    if len(run.imu):
        m = len(run.imu)
        sec, nsec = seconds_to_stamp(run.imu.t)
        ocov = np.zeros((m, 9))
        ocov[:, 0] = -1.0  # REP-145: orientation not provided
        rows = rawmsg.encode(IMU, ros1, sec, nsec, {
            "orientation": np.tile([0.0, 0.0, 0.0, 1.0], (m, 1)),
            "orientation_covariance": ocov,
            "angular_velocity": run.imu.gyro,
            "linear_acceleration": run.imu.acc,
        }, {"frame_id": "base_link"})
        out.append((topics["imu"], IMU, _stamp_ns(sec, nsec), rows))
    if run.initial_pose is not None:
        ip = np.asarray(run.initial_pose, dtype=float)
        cov6 = np.zeros((6, 6))
        if run.initial_cov is not None:
            cov6[np.ix_([0, 1, 5], [0, 1, 5])] = np.asarray(run.initial_cov, dtype=float)
        sec, nsec = seconds_to_stamp(np.array([run.t0]))
        rows = rawmsg.encode(POSE_COV_STAMPED, ros1, sec, nsec, {
            "position": np.array([[ip[0], ip[1], 0.0]]),
            "orientation": yaw_to_quaternion(np.array([ip[2]])),
            "pose_covariance": cov6.reshape(1, 36),
        }, {"frame_id": "map"})
        out.append((topics["initialpose"], POSE_COV_STAMPED, _stamp_ns(sec, nsec), rows))
    if run.ground_truth is not None and len(run.ground_truth):
        g = run.ground_truth
        sec, nsec = seconds_to_stamp(g.t)
        rows = rawmsg.encode(POSE_STAMPED, ros1, sec, nsec, {
            "position": np.column_stack([g.pose[:, 0], g.pose[:, 1], np.zeros(len(g))]),
            "orientation": yaw_to_quaternion(g.pose[:, 2]),
        }, {"frame_id": "map"})
        out.append((topics["ground_truth"], POSE_STAMPED, _stamp_ns(sec, nsec), rows))
    if run.bumper is not None and len(run.bumper):
        t_ns, raws = _bumper_messages(run.bumper, ros1)
        out.append((topics["bumper"], HAZARD_VECTOR, t_ns, raws))
    return out


def _write_bag(writer: Any, series: list[tuple[str, str, np.ndarray, Any]], store: Any) -> None:
    conns = [writer.add_connection(topic, msgtype, typestore=store) for topic, msgtype, _, _ in series]
    t_all = np.concatenate([s[2] for s in series])
    which = np.concatenate([np.full(len(s[2]), i) for i, s in enumerate(series)])
    row = np.concatenate([np.arange(len(s[2])) for s in series])
    order = np.argsort(t_all, kind="stable")  # one global time order across topics
    datas = [s[3] for s in series]
    for k in order:
        i, j = which[k], row[k]
        data = datas[i][j]
        writer.write(conns[i], int(t_all[k]), data.tobytes() if isinstance(data, np.ndarray) else data)


def write_run(
    run: Run,
    out_dir: str | Path,
    storage: str = "mcap",
    ros1: bool = False,
    *,
    overwrite: bool = True,
    odom_topic: str = "/odom",
    imu_topic: str = "/imu",
    initialpose_topic: str = "/initialpose",
    ground_truth_topic: str = "/ground_truth",
    bumper_topic: str = "/hazard_detection",
) -> Path:
    """Write ``run`` in the format contract, atomically (temporary sibling, then rename).

    Layouts: ROS 2 (default) -- ``out_dir/`` is the bag directory (``metadata.yaml``,
    ``<name>.mcap`` or ``.db3``) and also holds ``gt.tum`` and ``meta.json``. ROS 1 (``ros1`` or
    ``out_dir`` ending in ``.bag``): ``X.bag`` with ``X.gt.tum`` and ``X.meta.json`` beside it, or,
    for a directory name, ``out_dir/<name>.bag`` plus ``gt.tum`` and ``meta.json`` inside.

    Topics: odometry (frame ``odom``, child ``base_link``, yaw as a z-rotation quaternion), IMU
    (``base_link``, orientation marked not provided), ``/initialpose`` (stamped at the first odometry
    stamp, 3x3 covariance placed in the 6x6 x/y/yaw block) if ``run.initial_pose`` is set,
    ``/ground_truth`` if present, and bumper contacts as irobot_create_msgs/HazardDetectionVector
    (one BUMP per contact, direction quantised to the nearest of the five Create 3 zones, which
    span the front half only: a contact from behind becomes ``bump_left``/``bump_right``) if present.
    ``meta.json`` is ``run.meta`` without ``read_report``. Stamps, positions, twists and IMU samples
    round-trip bit-exactly in float64; yaw goes through a quaternion (back to within 1e-15 rad,
    wrapped to [-pi, pi]).

    Args:
        run: the run to write.
        out_dir: target path (see layouts).
        storage: ``"mcap"`` or ``"sqlite3"`` (ROS 2 only).
        ros1: write a ROS 1 bag.
        overwrite: replace an existing run at ``out_dir`` (never a path that does not look like a run).

    Returns:
        The bag path (directory for ROS 2, ``.bag`` file for ROS 1).

    Raises:
        ConfigError: unknown storage.
        RunError: ``out_dir`` exists and is not replaceable, or writing failed.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    if storage not in ("mcap", "sqlite3"):
        raise ConfigError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
    out = Path(out_dir)
    ros1 = ros1 or out.suffix == ".bag"
    _check_writable(run, out)
    if out.exists():
        if not overwrite:
            raise RunError(f"{out}: exists already (pass overwrite=True to replace it)")
        if not _looks_like_run(out):
            raise RunError(f"{out}: exists and does not look like a run (no metadata.yaml/meta.json/.bag); not replacing it")
    topics = {"odom": odom_topic, "imu": imu_topic, "initialpose": initialpose_topic,
              "ground_truth": ground_truth_topic, "bumper": bumper_topic}
    series = _series_rows(run, ros1, topics)
    meta = {k: v for k, v in run.meta.items() if k != "read_report"}
    store = typestore(ros1)
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.tmp"))
    try:
        if ros1 and out.suffix == ".bag":
            staged = tmp / out.name
            with Writer1(staged) as w:
                _write_bag(w, series, store)
            gt_path, meta_path = tmp / (out.stem + ".gt.tum"), tmp / (out.stem + ".meta.json")
        else:
            staged = tmp / out.name
            if ros1:
                staged.mkdir()
                with Writer1(staged / (out.name + ".bag")) as w:
                    _write_bag(w, series, store)
            else:
                plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
                with Writer2(staged, version=_BAG_VERSION, storage_plugin=plugin) as w:
                    _write_bag(w, series, store)
            gt_path, meta_path = staged / "gt.tum", staged / "meta.json"
        if run.ground_truth is not None and len(run.ground_truth):
            write_tum(gt_path, run.ground_truth.t, run.ground_truth.pose)
        write_json(meta_path, meta)
        # Swap into place: old run (if any) aside, new one in, old one deleted.
        if out.exists():
            os.replace(out, tmp / ".old")
        os.replace(staged, out)
        if ros1 and out.suffix == ".bag":
            for side in (gt_path, meta_path):
                final = out.parent / side.name
                if side.exists():
                    os.replace(side, final)
                elif final.exists() and side is gt_path:
                    final.unlink()  # a stale ground truth of the replaced run
    except OSError as exc:
        raise RunError(f"{out}: cannot write run ({exc})") from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def read_run_from_args(args: Any) -> Run:
    """:func:`read_run` with the CLI's common arguments (``args.run``, ``--odom-topic``, ``--imu-topic``,
    ``--initialpose-topic``, ``--ground-truth-topic``, ``--bumper-topic``, ``--initial-pose``);
    attributes a parser does not define take the defaults."""
    return read_run(
        args.run,
        odom_topic=getattr(args, "odom_topic", None) or "/odom",
        imu_topic=getattr(args, "imu_topic", None) or "/imu",
        initialpose_topic=getattr(args, "initialpose_topic", None) or "/initialpose",
        ground_truth_topic=getattr(args, "ground_truth_topic", None) or "/ground_truth",
        bumper_topic=getattr(args, "bumper_topic", None),
        initial_pose=getattr(args, "initial_pose", None),
    )


# --------------------------------------------------------------------------------------------
# summary


def _rate(t: np.ndarray) -> float | None:
    if len(t) < 2:
        return None
    dt = float(np.median(np.diff(t)))
    return 1.0 / dt if dt > 0 else None


def run_summary(run: Run) -> dict[str, Any]:
    """Counts, duration (s), median rates (Hz), start pose, rejected counts and gaps of a run, for CLI output."""
    rep = run.meta.get("read_report", {})
    s: dict[str, Any] = {
        "source": run.source,
        "t0": run.t0 if len(run.odom) else None,
        "duration": run.duration if len(run.odom) else 0.0,
        "odom": {"count": len(run.odom), "rate_hz": _rate(run.odom.t)},
        "imu": {"count": len(run.imu), "rate_hz": _rate(run.imu.t)},
        "ground_truth": None if run.ground_truth is None else
        {"count": len(run.ground_truth), "rate_hz": _rate(run.ground_truth.t)},
        "bumper_contacts": None if run.bumper is None else len(run.bumper),
        "initial_pose": None if run.initial_pose is None else [float(v) for v in run.initial_pose],
        "initial_pose_source": rep.get("initial_pose_source"),
        "rejected": dict(run.rejected),
        "dropped_messages": int(sum(v for k, v in run.rejected.items()
                                    if k.split(": ", 1)[-1].startswith(DROPPED_REASONS))),
    }
    if len(run.odom) > 1:
        steps = np.hypot(np.diff(run.odom.pose[:, 0]), np.diff(run.odom.pose[:, 1]))
        s["odom_path_length"] = float(np.sum(steps))
    for key in ("scenario", "seed", "robot_radius"):
        if key in run.meta:
            s[key] = run.meta[key]
    if "contacts" in run.meta and isinstance(run.meta["contacts"], list):
        s["true_contacts"] = len(run.meta["contacts"])
    for key in ("gaps", "odom_jumps", "frame_warnings", "notes", "imu_coverage"):
        if key in rep:
            s[key] = rep[key]
    return s
