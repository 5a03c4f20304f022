"""Writing a run in the format contract (ROS 2 mcap/sqlite3 or ROS 1), atomically, with ``gt.tum`` and ``meta.json``."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from graphbounce.core.geometry import yaw_to_quaternion
from graphbounce.errors import ConfigError, RunError
from graphbounce.io import rawmsg
from graphbounce.io.atomic import write_json
from graphbounce.io.bags.bumper import bumper_messages
from graphbounce.io.bags.schema import (
    _BAG_VERSION,
    HAZARD_VECTOR,
    IMU,
    ODOMETRY,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    seconds_to_stamp,
    stamp_ns,
    typestore,
)
from graphbounce.io.tum import write_tum
from graphbounce.run import Run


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


def _series_rows(run: Run, ros1: bool, topics: dict[str, str]) -> list[tuple[str, str, np.ndarray, Any]]:
    """(topic, msgtype, stamps ns, rows) for every series of the run."""
    out: list[tuple[str, str, np.ndarray, Any]] = []
    o = run.odom
    n = len(o)
    sec, nsec = seconds_to_stamp(o.t)
    z = np.zeros(n)
    floats = {
        "position": np.column_stack([o.pose[:, 0], o.pose[:, 1], z]),
        "orientation": yaw_to_quaternion(o.pose[:, 2]),
        "linear": np.column_stack([o.twist[:, 0], o.twist[:, 1], z]),
        "angular": np.column_stack([z, z, o.twist[:, 2]]),
    }
    cov = run.meta.get("odom_covariance") if isinstance(run.meta, dict) else None
    if isinstance(cov, dict):  # diagonal pose and twist covariances (6 each) the messages carry
        for key, field in (("pose", "pose_covariance"), ("twist", "twist_covariance")):
            if cov.get(key) is not None:
                floats[field] = np.tile(np.diag(np.asarray(cov[key], dtype=float)).reshape(1, 36), (n, 1))
    rows = rawmsg.encode(ODOMETRY, ros1, sec, nsec, floats, {"frame_id": "odom", "child_frame_id": "base_link"})
    out.append((topics["odom"], ODOMETRY, stamp_ns(sec, nsec), rows))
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
        out.append((topics["imu"], IMU, stamp_ns(sec, nsec), rows))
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
        out.append((topics["initialpose"], POSE_COV_STAMPED, stamp_ns(sec, nsec), rows))
    if run.ground_truth is not None and len(run.ground_truth):
        g = run.ground_truth
        sec, nsec = seconds_to_stamp(g.t)
        rows = rawmsg.encode(POSE_STAMPED, ros1, sec, nsec, {
            "position": np.column_stack([g.pose[:, 0], g.pose[:, 1], np.zeros(len(g))]),
            "orientation": yaw_to_quaternion(g.pose[:, 2]),
        }, {"frame_id": "map"})
        out.append((topics["ground_truth"], POSE_STAMPED, stamp_ns(sec, nsec), rows))
    if run.bumper is not None and len(run.bumper):
        t_ns, raws = bumper_messages(run.bumper, ros1)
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
