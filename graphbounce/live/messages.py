"""CDR in and out for ``live``: decode odometry, IMU and initial-pose messages with rosbags'
typestore, and build the messages ``live`` publishes (pose with covariance, ``map -> odom`` TF,
contacts). Planar poses are (x, y, yaw) in metres and radians.

The two high-rate inputs (Odometry, Imu) have a fixed layout after their frame-id strings; for
little-endian CDR they are read with ``struct`` (much faster than the generic deserialiser,
which would otherwise cap the sustainable replay rate) and checked against rosbags' deserialiser
in the tests; anything else (big-endian, odd lengths) goes through ``store().deserialize_cdr``.
The three outputs have fixed layouts too and are written directly (byte-identical to rosbags'
serialiser, checked in the tests). Blocks of IMU samples of one layout are decoded at once (:func:`decode_imu_block`, numpy views on
the CDR layout), which is what keeps ``live``'s cost per IMU sample to a few microseconds.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from graphbounce.io import rawmsg

ODOMETRY = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = rawmsg.TF_MESSAGE
CONTACT_TYPE = POSE_STAMPED  # a contact: robot centre at impact, orientation = outward wall normal (map)


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type (reason in the message)."""


@lru_cache(maxsize=1)
def store() -> Any:
    """The rosbags ROS 2 typestore used to (de)serialise CDR."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def stamp_to_s(stamp: Any) -> float:
    """builtin_interfaces/Time -> seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def s_to_stamp(t: float) -> Any:
    """Seconds -> builtin_interfaces/Time (nanoseconds rounded)."""
    ns = int(round(t * 1e9))
    return store().types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _yaw(q: Any) -> float:
    return _yaw_xyzw(float(q.x), float(q.y), float(q.z), float(q.w))


def _deserialize(payload: bytes, msgtype: str) -> Any:
    if len(payload) < 4 or payload[0] != 0 or payload[1] not in (0, 1):
        raise DecodeError("not CDR (bad encapsulation header)")
    try:
        return store().deserialize_cdr(payload, msgtype)
    except Exception as exc:  # noqa: BLE001 - rosbags raises struct/index/unicode errors on junk
        raise DecodeError(f"undecodable as {msgtype}") from exc


@dataclass(frozen=True)
class OdomSample:
    """nav_msgs/Odometry, planar: stamp (s), pose (3,) in the odom frame, twist (3,) in base_link."""

    t: float
    pose: np.ndarray
    twist: np.ndarray
    frame_id: str
    child_frame_id: str


@dataclass(frozen=True)
class ImuSample:
    """sensor_msgs/Imu: stamp (s), linear acceleration (3,) m/s^2 and angular velocity (3,) rad/s, base_link."""

    t: float
    acc: np.ndarray
    gyro: np.ndarray
    frame_id: str


@dataclass(frozen=True)
class PoseSample:
    """An initial pose: stamp (s), (3,) pose in ``frame_id``, (3, 3) covariance of (x, y, yaw) or None."""

    t: float
    pose: np.ndarray
    cov: np.ndarray | None
    frame_id: str


_STAMP = struct.Struct("<iI")  # header.stamp.sec, header.stamp.nanosec
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")


@lru_cache(maxsize=64)
def _doubles(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}d")


def _fast_odometry(buf: bytes) -> OdomSample:
    lay = rawmsg.read_layout(buf, ODOMETRY)
    if lay is None:
        raise DecodeError("undecodable (layout)")
    o = lay.offsets
    sec, nsec = _STAMP.unpack_from(buf, o["sec"])
    x, y, _ = _D3.unpack_from(buf, o["position"])
    qx, qy, qz, qw = _D4.unpack_from(buf, o["orientation"])
    vx, vy, _ = _D3.unpack_from(buf, o["linear"])
    wz = _D3.unpack_from(buf, o["angular"])[2]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        raise DecodeError("NaN/inf field")
    s = dict(lay.strings)
    return OdomSample(sec + 1e-9 * nsec, np.array((x, y, _yaw_xyzw(qx, qy, qz, qw))), np.array((vx, vy, wz)),
                      s["frame_id"], s["child_frame_id"])


def _fast_imu(buf: bytes) -> ImuSample:
    lay = rawmsg.read_layout(buf, IMU)
    if lay is None:
        raise DecodeError("undecodable (layout)")
    o = lay.offsets
    sec, nsec = _STAMP.unpack_from(buf, o["sec"])
    acc = _D3.unpack_from(buf, o["linear_acceleration"])
    gyro = _D3.unpack_from(buf, o["angular_velocity"])
    if not (math.isfinite(acc[0]) and math.isfinite(acc[1]) and math.isfinite(gyro[2])):
        raise DecodeError("NaN/inf field")  # acceleration x, y (contacts) or gyro z (heading fusion)
    return ImuSample(sec + 1e-9 * nsec, np.array(acc), np.array(gyro), lay.strings[0][1])


def decode_imu_block(payloads: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str] | None:
    """Decode many little-endian CDR sensor_msgs/msg/Imu payloads of one layout at once (numpy views
    on the joined bytes, at the offsets of :func:`graphbounce.io.rawmsg.layout`): stamps (n,) s,
    linear acceleration (n, 3) m/s^2, angular velocity (n, 3) rad/s and the frame id. None when any
    payload differs from the first one's layout (length, encapsulation, frame id) or has a NaN/inf
    acceleration x/y or gyro z: decode those one by one with :func:`decode_imu`, which says what is wrong."""
    n = len(payloads)
    if n == 0:
        return None
    first = payloads[0]
    size = len(first)
    lay = rawmsg.read_layout(first, IMU)
    if lay is None:
        return None
    buf = b"".join(payloads)
    if len(buf) != n * size:
        return None
    o = lay.offsets
    fixed = o["orientation"]  # everything before the doubles but the stamp is the same in every payload
    if n > 1:
        rows = np.frombuffer(buf, dtype=np.uint8).reshape(n, size)
        head = rows[:, :fixed]
        if not ((head[:, : o["sec"]] == head[0, : o["sec"]]).all() and (head[:, o["frame_id"]:] == head[0, o["frame_id"]:]).all()):
            return None
    sec = np.ndarray((n,), dtype="<i4", buffer=buf, offset=o["sec"], strides=(size,))
    nsec = np.ndarray((n,), dtype="<u4", buffer=buf, offset=o["nsec"], strides=(size,))
    acc = np.ndarray((n, 3), dtype="<f8", buffer=buf, offset=o["linear_acceleration"], strides=(size, 8))
    gyro = np.ndarray((n, 3), dtype="<f8", buffer=buf, offset=o["angular_velocity"], strides=(size, 8))
    if not (np.isfinite(acc[:, 0]).all() and np.isfinite(acc[:, 1]).all() and np.isfinite(gyro[:, 2]).all()):
        return None
    t = sec.astype(np.float64) + 1e-9 * nsec.astype(np.float64)
    return t, np.array(acc, dtype=np.float64), np.array(gyro, dtype=np.float64), lay.strings[0][1]


def _yaw_xyzw(x: float, y: float, z: float, w: float) -> float:
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n):
        raise DecodeError("NaN/inf field")
    if n < 1e-9:
        raise DecodeError("zero quaternion")
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def decode_odometry(payload: bytes, fast: bool = True) -> OdomSample:
    """Decode a CDR nav_msgs/msg/Odometry. Raises DecodeError (undecodable, NaN/inf, zero quaternion)."""
    if fast:
        try:
            return _fast_odometry(payload)
        except DecodeError as exc:
            if str(exc) in ("NaN/inf field", "zero quaternion"):
                raise
    m = _deserialize(payload, ODOMETRY)
    p, tw = m.pose.pose, m.twist.twist
    vals = [p.position.x, p.position.y, tw.linear.x, tw.linear.y, tw.angular.z]
    if not all(math.isfinite(float(v)) for v in vals):
        raise DecodeError("NaN/inf field")
    yaw = _yaw(p.orientation)
    t = stamp_to_s(m.header.stamp)
    return OdomSample(t, np.array([float(p.position.x), float(p.position.y), yaw]),
                      np.array([float(tw.linear.x), float(tw.linear.y), float(tw.angular.z)]),
                      m.header.frame_id, m.child_frame_id)


def decode_imu(payload: bytes, fast: bool = True) -> ImuSample:
    """Decode a CDR sensor_msgs/msg/Imu. Raises DecodeError (undecodable, NaN/inf acceleration x/y or gyro z)."""
    if fast:
        try:
            return _fast_imu(payload)
        except DecodeError as exc:
            if str(exc) == "NaN/inf field":
                raise
    m = _deserialize(payload, IMU)
    a, g = m.linear_acceleration, m.angular_velocity
    acc = np.array([float(a.x), float(a.y), float(a.z)])
    if not (np.all(np.isfinite(acc[:2])) and math.isfinite(float(g.z))):
        raise DecodeError("NaN/inf field")  # acceleration x, y (contacts) or gyro z (heading fusion)
    return ImuSample(stamp_to_s(m.header.stamp), acc, np.array([float(g.x), float(g.y), float(g.z)]), m.header.frame_id)


def decode_initial_pose(payload: bytes) -> PoseSample:
    """Decode a CDR geometry_msgs/msg/PoseWithCovarianceStamped (what RViz's "2D Pose Estimate" sends)."""
    m = _deserialize(payload, POSE_COV_STAMPED)
    p = m.pose.pose
    if not (math.isfinite(float(p.position.x)) and math.isfinite(float(p.position.y))):
        raise DecodeError("NaN/inf field")
    yaw = _yaw(p.orientation)
    c6 = np.asarray(m.pose.covariance, dtype=float).reshape(6, 6)
    c3 = c6[np.ix_([0, 1, 5], [0, 1, 5])]
    cov = c3.copy() if np.all(np.isfinite(c3)) and np.any(c3) and np.all(np.linalg.eigvalsh(0.5 * (c3 + c3.T)) > 0) else None
    return PoseSample(stamp_to_s(m.header.stamp), np.array([float(p.position.x), float(p.position.y), yaw]), cov, m.header.frame_id)


def _quat(yaw: float) -> Any:
    t = store().types
    return t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _header(t: float, frame: str) -> Any:
    return store().types["std_msgs/msg/Header"](stamp=s_to_stamp(t), frame_id=frame)


def _pack(msgtype: str, strings: dict[str, str], t: float, doubles: dict[str, tuple[float, ...]]) -> bytes:
    """One little-endian CDR message written at the offsets of :func:`graphbounce.io.rawmsg.layout`
    (the template holds the encapsulation header and the strings): stamp ``t`` s and the doubles."""
    lay = rawmsg.layout(msgtype, False, strings)
    b = bytearray(lay.template)
    ns = int(round(t * 1e9))
    _STAMP.pack_into(b, lay.offsets["sec"], ns // 1_000_000_000, ns % 1_000_000_000)
    for name, v in doubles.items():
        _doubles(len(v)).pack_into(b, lay.offsets[name], *v)
    return bytes(b)


def _position(x: float, y: float) -> tuple[float, float, float]:
    return (float(x), float(y), 0.0)


def _orientation(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def encode_pose_with_covariance(t: float, pose: np.ndarray, pos_cov: np.ndarray, yaw_var: float, frame: str = "map",
                                fast: bool = True) -> bytes:
    """geometry_msgs/msg/PoseWithCovarianceStamped (CDR) of a planar pose; the 6x6 covariance holds
    the 2x2 position block (m^2, ``frame``) and the yaw variance (rad^2); z/roll/pitch are 0 as AMCL's.
    ``fast``: written directly (the bytes rosbags' serialiser gives, checked in the tests)."""
    c6 = np.zeros((6, 6))
    c6[:2, :2] = pos_cov
    c6[5, 5] = yaw_var
    if fast:
        return _pack(POSE_COV_STAMPED, {"frame_id": frame}, t, {"position": _position(pose[0], pose[1]),
                     "orientation": _orientation(float(pose[2])), "pose_covariance": tuple(c6.ravel().tolist())})
    ty = store().types
    msg = ty[POSE_COV_STAMPED](
        header=_header(t, frame),
        pose=ty["geometry_msgs/msg/PoseWithCovariance"](
            pose=ty["geometry_msgs/msg/Pose"](position=ty["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0),
                                              orientation=_quat(float(pose[2]))),
            covariance=c6.ravel().astype(np.float64)),
    )
    return bytes(store().serialize_cdr(msg, POSE_COV_STAMPED))


def encode_transform(t: float, transform: np.ndarray, parent: str = "map", child: str = "odom", fast: bool = True) -> bytes:
    """tf2_msgs/msg/TFMessage (CDR) with one planar transform ``parent -> child`` (x, y, yaw)."""
    if fast:
        return _pack(TF_MESSAGE, {"frame_id": parent, "child_frame_id": child}, t,
                     {"translation": _position(transform[0], transform[1]), "rotation": _orientation(float(transform[2]))})
    ty = store().types
    ts = ty["geometry_msgs/msg/TransformStamped"](
        header=_header(t, parent), child_frame_id=child,
        transform=ty["geometry_msgs/msg/Transform"](
            translation=ty["geometry_msgs/msg/Vector3"](x=float(transform[0]), y=float(transform[1]), z=0.0),
            rotation=_quat(float(transform[2]))))
    return bytes(store().serialize_cdr(ty[TF_MESSAGE](transforms=[ts]), TF_MESSAGE))


def encode_pose_stamped(t: float, pose: np.ndarray, frame: str = "map", fast: bool = True) -> bytes:
    """geometry_msgs/msg/PoseStamped (CDR) of a planar pose."""
    if fast:
        return _pack(POSE_STAMPED, {"frame_id": frame}, t, {"position": _position(pose[0], pose[1]),
                     "orientation": _orientation(float(pose[2]))})
    ty = store().types
    msg = ty[POSE_STAMPED](header=_header(t, frame), pose=ty["geometry_msgs/msg/Pose"](
        position=ty["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0), orientation=_quat(float(pose[2]))))
    return bytes(store().serialize_cdr(msg, POSE_STAMPED))


def encode_initial_pose(t: float, pose: np.ndarray, cov: np.ndarray | None = None, frame: str = "map") -> bytes:
    """geometry_msgs/msg/PoseWithCovarianceStamped as RViz's "2D Pose Estimate" sends it (for tests/tools)."""
    c = np.asarray(cov, float) if cov is not None else np.zeros((3, 3))
    return encode_pose_with_covariance(t, pose, c[:2, :2], float(c[2, 2]), frame)
