"""Reading a run: locate the bag, collect the wanted topics' raw messages, decode, clean, check.

:func:`read_run` is the entry point; the per-topic readers turn cleaned rows into the series of
:class:`~graphbounce.run.Run` and raise :class:`~graphbounce.errors.RunError` where a run cannot be used.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graphbounce.core.geometry import quaternion_to_yaw
from graphbounce.errors import ConfigError, RunError
from graphbounce.io import rawmsg
from graphbounce.io.bags import collect
from graphbounce.io.bags.bumper import read_bumper
from graphbounce.io.bags.clean import clean_topic, count_gaps, count_rejected, odom_jumps
from graphbounce.io.bags.schema import (
    HAZARD_VECTOR,
    IMU,
    KOBUKI_BUMPER,
    ODOMETRY,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    BagReadConfig,
    RawTopic,
    deserialize,
    ns_to_s,
    typestore,
)
from graphbounce.run import ImuSeries, OdomSeries, PoseSeries, Run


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


class _LazyTypestore:
    """Stands in for :func:`typestore` as ``AnyReader``'s default typestore, which ``rosbags`` reads
    (``fielddefs``) only for a bag without embedded message definitions; building the store imports
    every ROS 2 distribution's types (about a third of a cold ``read_run``)."""

    def __init__(self, ros1: bool) -> None:
        self._ros1 = ros1

    def __bool__(self) -> bool:
        return True

    @property
    def fielddefs(self) -> Any:
        return typestore(self._ros1).fielddefs

    def __getattr__(self, name: str) -> Any:
        return getattr(typestore(self._ros1), name)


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


def _decode_topic(reader: Any, top: RawTopic, ros1: bool, cfg: BagReadConfig, rejected: dict[str, int]) -> rawmsg.Decoded:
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
            f = _fields_from_msg(deserialize(reader, top.raws[i], top.msgtype, ros1), top.msgtype)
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
        count_rejected(rejected, top.name, "undecodable message", bad)
    return dec


def _empty_like(dec: rawmsg.Decoded, n: int) -> rawmsg.Decoded:
    return rawmsg.Decoded(
        ok=np.zeros(n, dtype=bool),
        scalars={k: np.zeros(n, dtype=np.int64) for k in dec.scalars},
        floats={k: np.zeros((n, v.shape[1])) for k, v in dec.floats.items()},
        strings={k: np.full(n, None, dtype=object) for k in dec.strings},
    )


def _yaw(q: np.ndarray) -> np.ndarray:
    return quaternion_to_yaw(q / np.linalg.norm(q, axis=1, keepdims=True))


def _frames(dec: rawmsg.Decoded, idx: np.ndarray, name: str) -> list[str]:
    uniq = set(dec.strings[name][idx].tolist())  # a handful of distinct frames in ~10^4 rows
    return sorted({str(s) for s in uniq if s is not None})


def _topic_listing(topics: dict[str, RawTopic]) -> str:
    if not topics:
        return "none"
    return ", ".join(f"{t.name} ({t.msgtype}, {max(t.count, len(t.raws))} msgs)" for t in sorted(topics.values(), key=lambda x: x.name))


def _substitute(topics: dict[str, RawTopic], name: str, default: str, types: Sequence[str], option: str,
                report: dict[str, Any]) -> str:
    """``name``, or the bag's only topic of one of ``types`` when ``name`` is the default and the bag lacks it.

    Bags of other robots name their topics differently (``/robot/odom``, ``/imu/data``); with one
    candidate of the right type there is no ambiguity. The substitution is recorded in
    ``report["topic_substitutions"]`` (``{default: [used, type, option]}``) so the commands can say so.
    An explicitly named topic other than the default is never replaced.
    """
    if name in topics or name != default:
        return name
    candidates = [t.name for t in topics.values() if t.msgtype in types]
    if len(candidates) != 1:
        return name
    report.setdefault("topic_substitutions", {})[name] = [candidates[0], types[0], option]
    return candidates[0]


def _require(path: Path, topics: dict[str, RawTopic], name: str, expected: Sequence[str], what: str) -> RawTopic:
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
    try:
        reader = AnyReader([bag], default_typestore=_LazyTypestore(False))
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
        topics: dict[str, RawTopic] = {}
        for conn in reader.connections:
            if conn.topic not in topics:
                topics[conn.topic] = RawTopic(conn.topic, conn.msgtype, [], [])
        report["topics"] = {}
        if not topics:
            raise RunError(f"{p}: bag is empty (no topics, no messages); expected {odom_topic} ({ODOMETRY}) and "
                           f"{imu_topic} ({IMU})")
        odom_topic = _substitute(topics, odom_topic, "/odom", (ODOMETRY,), "odom-topic", report)
        if imu_topic is not None:
            imu_topic = _substitute(topics, imu_topic, "/imu", (IMU,), "imu-topic", report)
        if initialpose_topic is not None and initial_pose is None:
            initialpose_topic = _substitute(topics, initialpose_topic, "/initialpose", (POSE_COV_STAMPED,),
                                            "initialpose-topic", report)
        if ground_truth_topic is not None:
            ground_truth_topic = _substitute(topics, ground_truth_topic, "/ground_truth", (POSE_STAMPED,),
                                             "ground-truth-topic", report)
        wanted = [t for t in (odom_topic, imu_topic, initialpose_topic, ground_truth_topic, bumper_topic) if t]
        conns = [c for c in reader.connections if c.topic in wanted]
        # Hot loop (~60 k messages): bound methods per connection, nothing else.
        sinks = {id(c): (topics[c.topic].raws.append, topics[c.topic].rec_ns.append) for c in conns}
        try:
            fast = cfg.fast_decode and (
                collect.ros1(reader, conns, topics) if ros1 else collect.mcap(reader, conns, topics))
            if not fast:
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
            bumper = read_bumper(reader, top, ros1, cfg, rejected)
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
    topics: dict[str, RawTopic]

    def decode(self, top: RawTopic) -> rawmsg.Decoded:
        return _decode_topic(self.reader, top, self.ros1, self.cfg, self.rejected)


def _read_odom(ctx: _Ctx, name: str) -> OdomSeries:
    """/odom: pose (x, y, yaw) in odom, twist (vx, vy, wz) in base_link; gaps and frame jumps."""
    top = _require(ctx.path, ctx.topics, name, [ODOMETRY], "wheel odometry")
    dec = ctx.decode(top)
    n_msgs = len(top.raws)
    t_ns, idx, f = clean_topic(top, dec, ["position", "orientation", "linear", "angular"], ctx.rejected, True)
    if len(t_ns) < 2:
        raise RunError(f"{ctx.path}: topic '{name}' has {len(t_ns)} usable message(s) of {n_msgs}; "
                       "odometry needs at least 2 valid nav_msgs/msg/Odometry messages")
    _check_fraction(ctx.path, name, n_msgs, len(t_ns), ctx.cfg)
    t = ns_to_s(t_ns)
    pose = np.column_stack([f["position"][:, 0], f["position"][:, 1], _yaw(f["orientation"])])
    twist = np.column_stack([f["linear"][:, 0], f["linear"][:, 1], f["angular"][:, 2]])
    _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "odom")
    _frame_check(ctx.report, name, "child_frame_id", _frames(dec, idx, "child_frame_id"), "base_link")
    count_gaps(name, t, ctx.cfg, ctx.rejected, ctx.report)
    pose, n_jumps = odom_jumps(name, t, pose, twist, ctx.cfg, ctx.rejected, ctx.report)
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
    t_ns, idx, f = clean_topic(top, dec, ["angular_velocity", "linear_acceleration"], ctx.rejected, False)
    if len(t_ns) < 2:
        raise RunError(f"{ctx.path}: topic '{name}' has {len(t_ns)} usable message(s) of {n_msgs}; "
                       "expected sensor_msgs/msg/Imu samples through the run")
    _check_fraction(ctx.path, name, n_msgs, len(t_ns), ctx.cfg)
    t = ns_to_s(t_ns)
    _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "base_link")
    gap_total = count_gaps(name, t, ctx.cfg, ctx.rejected, ctx.report)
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
        t_ns, idx, f = clean_topic(top, dec, ["position", "orientation"], ctx.rejected, True)
        if len(t_ns):
            before = np.flatnonzero(ns_to_s(t_ns) <= odom.t[0])
            k = int(before[-1]) if len(before) else 0
            init = np.array([f["position"][k, 0], f["position"][k, 1], _yaw(f["orientation"][k : k + 1])[0]])
            if "pose_covariance" in f:
                c3 = f["pose_covariance"][k].reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
                if np.all(np.isfinite(c3)) and np.any(c3):
                    init_cov = c3.copy()
            source = f"bag topic {name}"
            if len(t_ns) > 1:
                ctx.report.setdefault("notes", []).append(
                    f"{name}: {len(t_ns)} messages; used the one stamped {ns_to_s(t_ns[k : k + 1])[0]:.3f} s")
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
    t_ns, idx, f = clean_topic(top, dec, ["position", "orientation"], ctx.rejected, True)
    if not len(t_ns):
        return None
    _frame_check(ctx.report, name, "frame_id", _frames(dec, idx, "frame_id"), "map")
    return PoseSeries(t=ns_to_s(t_ns), pose=np.column_stack(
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
