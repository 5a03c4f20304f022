"""ROS bag I/O: exact round trips (ROS 2 mcap/sqlite3, ROS 1), the byte codec, and every bad input
of the run format contract written as small bags in the tests."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from graphbounce.core.geometry import compose, wrap_angle, yaw_to_quaternion
from graphbounce.errors import ConfigError, GraphBounceError, RunError
from graphbounce.io import rawmsg
from graphbounce.io.bags import (
    CREATE3_BUMP_ANGLES,
    HAZARD,
    HAZARD_VECTOR,
    IMU,
    KOBUKI_BUMPER,
    ODOMETRY,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    BagReadConfig,
    read_run,
    run_summary,
    seconds_to_stamp,
    typestore,
    write_run,
)
from graphbounce.io.tum import read_tum
from graphbounce.run import Contacts, ImuSeries, OdomSeries, PoseSeries, Run

T0 = 1_700_000_000.125  # absolute stamps, never 0
V, W = 0.3, 0.4  # circle: m/s, rad/s


def circle(t: np.ndarray) -> np.ndarray:
    th = W * (t - T0)
    return np.column_stack([V / W * np.sin(th), V / W * (1.0 - np.cos(th)), wrap_angle(th + 0.0)])


def make_run(duration: float = 3.0, seed: int = 0, bumper: bool = False) -> Run:
    """Small synthetic run: odometry on a circle consistent with its twist, 400 Hz noisy IMU, 100 Hz truth."""
    rng = np.random.default_rng(seed)
    to = T0 + np.arange(int(duration * 50)) / 50.0
    twist = np.column_stack([np.full(len(to), V), np.zeros(len(to)), np.full(len(to), W)])
    ti = T0 + np.arange(int(duration * 400)) / 400.0
    tg = T0 + 0.003 + np.arange(int(duration * 100)) / 100.0
    gt = circle(tg) + [2.0, -1.0, 0.0]
    gt[:, 2] = wrap_angle(gt[:, 2] + 3.0)
    contacts = None
    if bumper:
        names = ["bump_front_center", "bump_left", "bump_front_right"]
        ang = np.array([CREATE3_BUMP_ANGLES[n] for n in names])
        contacts = Contacts(t=T0 + np.array([0.5, 1.25, 2.0]), direction=-np.column_stack([np.cos(ang), np.sin(ang)]),
                            magnitude=np.full(3, np.nan), source="bumper")
    return Run(
        odom=OdomSeries(t=to, pose=circle(to) + [0.5, 0.25, 0.0], twist=twist),
        imu=ImuSeries(t=ti, acc=rng.normal(0, 1, (len(ti), 3)) + [0, 0, 9.81], gyro=rng.normal(0, 0.1, (len(ti), 3))),
        initial_pose=np.array([2.0, -1.0, 3.0]),
        initial_cov=np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.01]]),
        ground_truth=PoseSeries(t=tg, pose=gt),
        bumper=contacts,
        meta={"scenario": "unit", "seed": seed, "robot_radius": 0.2,
              "contacts": [{"t": T0 + 0.5, "position": [1.0, 2.0], "normal": [0.0, 1.0]}]},
    )


# ----------------------------------------------------------------------------- raw bag helpers

def odom_rows(t: np.ndarray, pose: np.ndarray, twist: np.ndarray, ros1: bool = False) -> np.ndarray:
    sec, nsec = seconds_to_stamp(t)
    z = np.zeros(len(t))
    return rawmsg.encode(ODOMETRY, ros1, sec, nsec, {
        "position": np.column_stack([pose[:, 0], pose[:, 1], z]),
        "orientation": yaw_to_quaternion(pose[:, 2]),
        "linear": np.column_stack([twist[:, 0], twist[:, 1], z]),
        "angular": np.column_stack([z, z, twist[:, 2]]),
    }, {"frame_id": "odom", "child_frame_id": "base_link"})


def imu_rows(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, ros1: bool = False) -> np.ndarray:
    sec, nsec = seconds_to_stamp(t)
    return rawmsg.encode(IMU, ros1, sec, nsec, {"linear_acceleration": acc, "angular_velocity": gyro,
                                                "orientation": np.tile([0, 0, 0, 1.0], (len(t), 1))},
                         {"frame_id": "base_link"})


def write_raw_bag(path: Path, topics: list[tuple[str, str, list[int], list[bytes]]], storage: str = "mcap",
                  ros1: bool = False) -> Path:
    """Write messages as given (topic, type, record times ns, raw bytes), in the given record order."""
    from rosbags.rosbag1 import Writer as W1
    from rosbags.rosbag2 import StoragePlugin, Writer as W2

    store = typestore(ros1)
    if ros1:
        w = W1(path)
    else:
        w = W2(path, version=8, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    with w:
        for topic, msgtype, recs, raws in topics:
            conn = w.add_connection(topic, msgtype, typestore=store)
            for rec, raw in zip(recs, raws):
                w.write(conn, int(rec), bytes(raw))
    return path


def ns(t: np.ndarray) -> list[int]:
    sec, nsec = seconds_to_stamp(t)
    return list(sec * 1_000_000_000 + nsec)


def basic_topics(run: Run, ros1: bool = False) -> dict[str, tuple[str, str, list[int], list[bytes]]]:
    o, i = run.odom, run.imu
    return {
        "/odom": ("/odom", ODOMETRY, ns(o.t), list(odom_rows(o.t, o.pose, o.twist, ros1))),
        "/imu": ("/imu", IMU, ns(i.t), list(imu_rows(i.t, i.acc, i.gyro, ros1))),
    }


INIT = [2.0, -1.0, 3.0]


# ----------------------------------------------------------------------------- codec

def _rosbags_msg(store, mt: str, i: int, f: dict, ros1: bool):
    T = store.types
    hkw = {"seq": i} if ros1 else {}
    h = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1_700_000_000 + i, nanosec=7 * i),
                                 frame_id="odom", **hkw)
    P, Q, V3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    pose = T["geometry_msgs/msg/Pose"](position=P(*f["position"][i]), orientation=Q(*f["orientation"][i])) if "position" in f else None
    if mt == IMU:
        return T[mt](header=h, orientation=Q(*f["orientation"][i]), orientation_covariance=f["orientation_covariance"][i],
                     angular_velocity=V3(*f["angular_velocity"][i]), angular_velocity_covariance=f["angular_velocity_covariance"][i],
                     linear_acceleration=V3(*f["linear_acceleration"][i]),
                     linear_acceleration_covariance=f["linear_acceleration_covariance"][i])
    if mt == ODOMETRY:
        return T[mt](header=h, child_frame_id="base_link",
                     pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=f["pose_covariance"][i]),
                     twist=T["geometry_msgs/msg/TwistWithCovariance"](
                         twist=T["geometry_msgs/msg/Twist"](linear=V3(*f["linear"][i]), angular=V3(*f["angular"][i])),
                         covariance=f["twist_covariance"][i]))
    if mt == POSE_STAMPED:
        return T[mt](header=h, pose=pose)
    return T[mt](header=h, pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=f["pose_covariance"][i]))


@pytest.mark.parametrize("ros1", [False, True])
@pytest.mark.parametrize("mt", sorted(rawmsg.SUPPORTED_TYPES))
def test_codec_matches_rosbags_bytes(mt: str, ros1: bool) -> None:
    """The vectorised encoder writes exactly rosbags' bytes and the decoder reads them back bit-exact."""
    rng = np.random.default_rng(1)
    store = typestore(ros1)
    n = 4
    f = {op[1]: rng.normal(size=(n, op[2])) for op in rawmsg._ops(mt, ros1) if op[0] == "f8"}
    sec = 1_700_000_000 + np.arange(n)
    nsec = 7 * np.arange(n)
    strings = {"frame_id": "odom", "child_frame_id": "base_link"}
    rows = rawmsg.encode(mt, ros1, sec, nsec, f, strings)
    for i in range(n):
        msg = _rosbags_msg(store, mt, i, f, ros1)
        ref = bytes(store.serialize_ros1(msg, mt) if ros1 else store.serialize_cdr(msg, mt))
        assert rows[i].tobytes() == ref
    dec = rawmsg.decode([r.tobytes() for r in rows], mt, ros1)
    assert dec.ok.all()
    assert np.array_equal(dec.scalars["sec"], sec) and np.array_equal(dec.scalars["nsec"], nsec)
    for k, v in f.items():
        assert np.array_equal(dec.floats[k], v)
    assert list(dec.strings["frame_id"]) == ["odom"] * n


def test_codec_mixed_frame_ids_and_bad_rows() -> None:
    """Rows with different string lengths are split and still decoded; a truncated row is flagged."""
    t = T0 + np.arange(3) * 0.02
    a = odom_rows(t, circle(t), np.ones((3, 3)))
    sec, nsec = seconds_to_stamp(t[:1])
    b = rawmsg.encode(ODOMETRY, False, sec, nsec, {"position": np.array([[9.0, 8.0, 7.0]])},
                      {"frame_id": "odometry_frame", "child_frame_id": "base_footprint"})
    raws = [a[0].tobytes(), b[0].tobytes(), a[1].tobytes()[:-9], a[2].tobytes()]
    dec = rawmsg.decode(raws, ODOMETRY, False)
    assert dec.ok.tolist() == [True, True, False, True]
    assert dec.strings["frame_id"][1] == "odometry_frame" and dec.strings["child_frame_id"][0] == "base_link"
    assert dec.floats["position"][1].tolist() == [9.0, 8.0, 7.0]
    assert np.array_equal(dec.floats["linear"][3], [1.0, 1.0, 0.0])


def test_stamps_exact_in_float64() -> None:
    rng = np.random.default_rng(3)
    t = 1.7e9 + rng.uniform(0, 1e5, 20000)
    t = np.concatenate([t, [1.7e9, 1.7e9 + 0.999999999999, 12.5, 0.0]])
    sec, nsec = seconds_to_stamp(t)
    assert np.all((nsec >= 0) & (nsec < 1_000_000_000))
    from graphbounce.io.bags.schema import ns_to_s

    assert np.array_equal(ns_to_s(sec * 1_000_000_000 + nsec), t)


# ----------------------------------------------------------------------------- round trips

def assert_runs_equal(a: Run, b: Run) -> None:
    assert np.array_equal(a.odom.t, b.odom.t)
    assert np.array_equal(a.odom.pose[:, :2], b.odom.pose[:, :2])
    assert np.max(np.abs(wrap_angle(a.odom.pose[:, 2] - b.odom.pose[:, 2]))) < 1e-15
    assert np.array_equal(a.odom.twist, b.odom.twist)
    assert np.array_equal(a.imu.t, b.imu.t)
    assert np.array_equal(a.imu.acc, b.imu.acc) and np.array_equal(a.imu.gyro, b.imu.gyro)
    assert np.allclose(a.initial_pose, b.initial_pose, rtol=0, atol=1e-15)
    assert np.array_equal(a.initial_cov, b.initial_cov)
    assert np.array_equal(a.ground_truth.t, b.ground_truth.t)
    assert np.array_equal(a.ground_truth.pose[:, :2], b.ground_truth.pose[:, :2])
    assert np.max(np.abs(wrap_angle(a.ground_truth.pose[:, 2] - b.ground_truth.pose[:, 2]))) < 1e-15


@pytest.mark.parametrize("layout", ["mcap", "sqlite3", "ros1dir", "ros1file"])
def test_round_trip_exact(tmp_path: Path, layout: str) -> None:
    run = make_run(bumper=True)
    out = tmp_path / ("run.bag" if layout == "ros1file" else "run")
    kw = {"storage": layout} if layout in ("mcap", "sqlite3") else {"ros1": layout == "ros1dir"}
    bag = write_run(run, out, **kw)
    back = read_run(bag, bumper_topic="/hazard_detection")
    assert_runs_equal(run, back)
    assert back.rejected == {}
    assert back.meta["read_report"]["format"] == ("ros1" if layout.startswith("ros1") else "ros2")
    assert back.meta["read_report"]["storage"] == {"ros1dir": "ros1", "ros1file": "ros1"}.get(layout, layout)
    assert {k: v for k, v in back.meta.items() if k != "read_report"} == run.meta
    assert back.bumper is not None and back.bumper.source == "bumper"
    assert np.array_equal(back.bumper.t, run.bumper.t)
    assert np.allclose(back.bumper.direction, run.bumper.direction, atol=1e-15)
    gt_file = tmp_path / "run.gt.tum" if layout == "ros1file" else out / "gt.tum"
    tum = read_tum(gt_file)
    assert np.allclose(tum.t, run.ground_truth.t, rtol=0, atol=1e-6)
    assert np.allclose(tum.pose, run.ground_truth.pose, atol=1e-8)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_fast_and_rosbags_decoding_agree(tmp_path: Path) -> None:
    run = make_run(duration=1.0)
    bag = write_run(run, tmp_path / "run")
    fast = read_run(bag)
    slow = read_run(bag, config=BagReadConfig(fast_decode=False))
    assert_runs_equal(fast, slow)


def test_bare_mcap_and_rewrite_of_read_run(tmp_path: Path) -> None:
    run = make_run(duration=1.0)
    bag = write_run(run, tmp_path / "run")
    back = read_run(bag / "run.mcap")  # bare .mcap; meta.json found beside it
    assert back.meta["seed"] == 0 and back.meta["read_report"]["meta_json"] == str(bag / "meta.json")
    again = write_run(back, tmp_path / "run2", storage="sqlite3")
    import json

    assert "read_report" not in json.loads((again / "meta.json").read_text())
    assert_runs_equal(run, read_run(again))


def test_overwrite_rules(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    bag = write_run(run, tmp_path / "run")
    shorter = Run(odom=OdomSeries(run.odom.t[:10], run.odom.pose[:10], run.odom.twist[:10]), imu=run.imu,
                  initial_pose=run.initial_pose)
    write_run(shorter, bag)  # replaces the old run
    back = read_run(bag)
    assert len(back.odom) == 10 and back.ground_truth is None and not (bag / "gt.tum").exists()
    with pytest.raises(RunError, match="exists already"):
        write_run(run, bag, overwrite=False)
    other = tmp_path / "notarun"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    with pytest.raises(RunError, match="does not look like a run"):
        write_run(run, other)
    assert (other / "thesis.tex").read_text() == "precious"
    with pytest.raises(ConfigError):
        write_run(run, tmp_path / "x", storage="zip")


def test_run_summary_numbers(tmp_path: Path) -> None:
    run = make_run(duration=2.0)
    s = run_summary(read_run(write_run(run, tmp_path / "run")))
    assert s["odom"]["count"] == 100 and s["imu"]["count"] == 800 and s["ground_truth"]["count"] == 200
    assert s["odom"]["rate_hz"] == pytest.approx(50.0, rel=1e-4) and s["imu"]["rate_hz"] == pytest.approx(400.0, rel=1e-3)
    assert s["duration"] == pytest.approx(99 / 50.0, abs=1e-6) and s["t0"] == T0
    assert s["odom_path_length"] == pytest.approx(V * 99 / 50.0, rel=1e-3)
    assert s["dropped_messages"] == 0 and s["seed"] == 0 and s["true_contacts"] == 1
    assert s["initial_pose_source"] == "bag topic /initialpose"
    import json

    assert json.loads(json.dumps(s))["imu"]["count"] == 800  # plain JSON for --json output


def test_read_run_from_cli_args(tmp_path: Path) -> None:
    import argparse

    from graphbounce.commands.io_args import read_run_from_args

    run = make_run(duration=0.5)
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "bag", [("/wheel/odom", *t["/odom"][1:]), t["/imu"]])
    args = argparse.Namespace(run=str(bag), odom_topic="/wheel/odom", imu_topic="/imu", initial_pose=[1.0, 2.0, 0.0],
                              bumper_topic=None, initialpose_topic="/initialpose", ground_truth_topic="/ground_truth")
    back = read_run_from_args(args)
    assert len(back.odom) == 25 and back.initial_pose.tolist() == [1.0, 2.0, 0.0]


def test_write_rejects_malformed_runs(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    bad = Run(odom=run.odom, imu=ImuSeries(run.imu.t, run.imu.acc[:, :2], run.imu.gyro))
    with pytest.raises(RunError, match=r"imu.acc must have shape \(200, 3\)"):
        write_run(bad, tmp_path / "x")
    empty = Run(odom=OdomSeries(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))), imu=run.imu)
    with pytest.raises(RunError, match="odometry is empty"):
        write_run(empty, tmp_path / "y")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- bad input: structure

def test_missing_topics_named(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "noodom", [t["/imu"]])
    with pytest.raises(RunError, match=r"no topic '/odom'.*nav_msgs/msg/Odometry.*available topics: /imu \(sensor_msgs/msg/Imu, 200 msgs\)"):
        read_run(bag, initial_pose=INIT)
    bag = write_raw_bag(tmp_path / "noimu", [t["/odom"]])
    with pytest.raises(RunError, match=r"no topic '/imu'.*available topics: /odom"):
        read_run(bag, initial_pose=INIT)
    assert len(read_run(bag, initial_pose=INIT, imu_topic=None).imu) == 0
    with pytest.raises(RunError, match="no topic '/wheel_odom'"):
        read_run(write_run(run, tmp_path / "ok"), odom_topic="/wheel_odom")
    with pytest.raises(RunError, match="no bumper topic '/bumper'"):
        read_run(tmp_path / "ok", bumper_topic="/bumper")


def test_wrong_topic_type(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    t = basic_topics(run)
    swapped = ("/odom", IMU, t["/imu"][2], t["/imu"][3])
    bag = write_raw_bag(tmp_path / "bag", [swapped, t["/imu"]])
    with pytest.raises(RunError, match="'/odom' has type sensor_msgs/msg/Imu; expected nav_msgs/msg/Odometry"):
        read_run(bag, initial_pose=INIT)


def test_empty_bags(tmp_path: Path) -> None:
    bag = write_raw_bag(tmp_path / "empty", [])
    with pytest.raises(RunError, match="bag is empty"):
        read_run(bag, initial_pose=INIT)
    bag = write_raw_bag(tmp_path / "nomsgs", [("/odom", ODOMETRY, [], []), ("/imu", IMU, [], [])])
    with pytest.raises(RunError, match="empty"):
        read_run(bag, initial_pose=INIT)
    bag = write_raw_bag(tmp_path / "e.bag", [], ros1=True)
    with pytest.raises(RunError, match="empty"):
        read_run(bag, initial_pose=INIT)


def test_not_found_and_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(RunError, match="run not found"):
        read_run(tmp_path / "nope")
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "notes.txt").write_text("x")
    with pytest.raises(RunError, match="no metadata.yaml.*notes.txt"):
        read_run(tmp_path / "dir")
    (tmp_path / "x.csv").write_text("1,2")
    with pytest.raises(RunError, match="unsupported file"):
        read_run(tmp_path / "x.csv")


@pytest.mark.parametrize("layout", ["mcap", "sqlite3", "ros1"])
@pytest.mark.parametrize("damage", ["truncate", "garbage", "zero"])
def test_truncated_or_corrupt_files(tmp_path: Path, layout: str, damage: str) -> None:
    """Any damage gives a RunError naming the bag (never a raw rosbags/sqlite/struct exception)."""
    run = make_run(duration=1.0)
    if layout == "ros1":
        bag = write_run(run, tmp_path / "run.bag")
        target = bag
    else:
        bag = write_run(run, tmp_path / "run", storage=layout)
        target = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    data = bytearray(target.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "garbage":
        rng = np.random.default_rng(0)
        start = len(data) // 3
        data[start : start + 4096] = rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()
    else:
        data = bytearray(len(data))
    target.write_bytes(bytes(data))
    with pytest.raises(RunError, match="truncated or corrupt") as info:
        read_run(bag)
    assert str(bag) in str(info.value)


def test_bag_dir_without_metadata_yaml(tmp_path: Path) -> None:
    """A ROS 2 bag directory whose recorder died before writing metadata.yaml: the lone .mcap is read."""
    run = make_run(duration=0.5)
    bag = write_run(run, tmp_path / "run")
    (bag / "metadata.yaml").unlink()
    back = read_run(bag)
    assert np.array_equal(back.imu.acc, run.imu.acc) and back.meta["seed"] == 0


def test_bag_without_message_definitions(tmp_path: Path) -> None:
    """Old sqlite3 bags carry no definitions: our typestore (with the bumper types) is used."""
    run = make_run(duration=1.0)
    ts = typestore(False)
    T = ts.types
    ev = [T[KOBUKI_BUMPER](bumper=1, state=1), T[KOBUKI_BUMPER](bumper=1, state=0)]
    raws = [bytes(ts.serialize_cdr(m, KOBUKI_BUMPER)) for m in ev]
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "old", [t["/odom"], t["/imu"], ("/bumper", KOBUKI_BUMPER, ns(T0 + np.array([0.3, 0.4])), raws)],
                        storage="sqlite3")
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions WHERE topic_type = ?", (KOBUKI_BUMPER,))
    back = read_run(bag, bumper_topic="/bumper", initial_pose=INIT)  # mixed: some types defined, bumper not
    assert len(back.bumper) == 1 and np.allclose(back.bumper.direction, [[-1.0, 0.0]])
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    back = read_run(bag, bumper_topic="/bumper", initial_pose=INIT)  # none defined
    assert len(back.bumper) == 1 and np.array_equal(back.imu.acc, run.imu.acc)


# ----------------------------------------------------------------------------- bad input: messages

def test_out_of_order_and_duplicate_stamps(tmp_path: Path) -> None:
    run = make_run(duration=1.0)
    o, i = run.odom, run.imu
    rows = imu_rows(i.t, i.acc, i.gyro)
    order = np.arange(len(i.t))
    order[[10, 11]] = order[[11, 10]]  # one pair swapped: 1 late message
    order[[50, 53]] = order[[53, 50]]  # 50<->53: 52/51/50 are late relative to 53 -> 3 late
    dup = [5, 5, 5, 77]  # three more copies of #5, one of #77 (with different values)
    raws = [rows[k].tobytes() for k in order]
    extra = imu_rows(i.t[dup], i.acc[dup] + 100.0, i.gyro[dup])
    raws += [r.tobytes() for r in extra]
    recs = list(range(1, len(raws) + 1))  # record order = arrival, not stamp order
    todom = odom_rows(o.t, o.pose, o.twist)
    oraws = [todom[k].tobytes() for k in [0, 2, 1] + list(range(3, len(o.t)))] + [todom[7].tobytes()]
    bag = write_raw_bag(tmp_path / "bag", [("/imu", IMU, recs, raws), ("/odom", ODOMETRY, list(range(len(oraws))), oraws)])
    back = read_run(bag, initial_pose=INIT)
    assert np.array_equal(back.imu.t, i.t) and np.array_equal(back.imu.acc, i.acc)  # first copy kept
    assert np.array_equal(back.odom.t, o.t)
    assert back.rejected == {
        "/imu: out of time order (sorted)": 4,  # late copies count as duplicates only
        "/imu: duplicate stamp": 4,
        "/odom: out of time order (sorted)": 1,
        "/odom: duplicate stamp": 1,
    }
    assert run_summary(back)["dropped_messages"] == 5


def test_nan_inf_messages_rejected_and_counted(tmp_path: Path) -> None:
    run = make_run(duration=1.0)
    o, i = run.odom, run.imu
    acc, gyro = i.acc.copy(), i.gyro.copy()
    acc[[3, 40, 41], 0] = np.nan
    gyro[100, 2] = np.inf
    pose, twist = o.pose.copy(), o.twist.copy()
    pose[7, 1] = np.nan
    twist[20, 0] = -np.inf
    sec, nsec = seconds_to_stamp(o.t[:1])
    zq = rawmsg.encode(ODOMETRY, False, sec, nsec, {"position": np.zeros((1, 3))}, {"frame_id": "odom"})  # zero quaternion
    oraws = [r.tobytes() for r in odom_rows(o.t, pose, twist)]
    oraws.insert(3, zq[0].tobytes())
    bag = write_raw_bag(tmp_path / "bag", [("/imu", IMU, ns(i.t), list(imu_rows(i.t, acc, gyro))),
                                           ("/odom", ODOMETRY, list(range(len(oraws))), oraws)])
    back = read_run(bag, initial_pose=INIT)
    keep = np.setdiff1d(np.arange(len(i.t)), [3, 40, 41, 100])
    assert np.array_equal(back.imu.t, i.t[keep]) and np.array_equal(back.imu.acc, i.acc[keep])
    assert np.array_equal(back.odom.t, np.delete(o.t, [7, 20]))
    assert back.rejected == {"/imu: NaN/inf field": 4, "/odom: NaN/inf field": 2, "/odom: zero quaternion": 1}
    assert np.all(np.isfinite(back.odom.pose)) and np.all(np.isfinite(back.imu.gyro))


def test_undecodable_and_big_endian_messages(tmp_path: Path) -> None:
    """Big-endian CDR is not the fast layout: decoded by rosbags instead; garbage rows are counted."""
    run = make_run(duration=0.5)
    o, i = run.odom, run.imu
    store = typestore(False)
    raws = [r.tobytes() for r in imu_rows(i.t, i.acc, i.gyro)]
    le = store.deserialize_cdr(raws[10], IMU)
    raws[10] = bytes(store.serialize_cdr(le, IMU, little_endian=False))
    assert raws[10][1] == 0  # CDR_BE
    raws[20] = raws[20][:30]
    raws[30] = b"\x00\x01\x00\x00" + b"\xff" * 400
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "bag", [t["/odom"], ("/imu", IMU, ns(i.t), raws)])
    back = read_run(bag, initial_pose=INIT)
    assert back.rejected == {"/imu: undecodable message": 2}
    keep = np.setdiff1d(np.arange(len(i.t)), [20, 30])
    assert np.array_equal(back.imu.acc, i.acc[keep]) and np.array_equal(back.imu.t, i.t[keep])


def test_all_big_endian_topic(tmp_path: Path) -> None:
    """A whole topic in big-endian CDR (another DDS vendor's byte order) reads through the fallback."""
    run = make_run(duration=0.25)
    o = run.odom
    store = typestore(False)
    be = [bytes(store.serialize_cdr(store.deserialize_cdr(r.tobytes(), ODOMETRY), ODOMETRY, little_endian=False))
          for r in odom_rows(o.t, o.pose, o.twist)]
    bag = write_raw_bag(tmp_path / "bag", [("/odom", ODOMETRY, ns(o.t), be), basic_topics(run)["/imu"]])
    back = read_run(bag, initial_pose=INIT)
    assert back.rejected == {} and np.array_equal(back.odom.pose[:, :2], o.pose[:, :2])
    assert np.array_equal(back.odom.twist, o.twist)


def test_zero_stamps_use_record_time(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    i = run.imu
    t_hdr = i.t.copy()
    t_hdr[[4, 9]] = 0.0
    bag = write_raw_bag(tmp_path / "bag", [basic_topics(run)["/odom"],
                                           ("/imu", IMU, ns(i.t), list(imu_rows(t_hdr, i.acc, i.gyro)))])
    back = read_run(bag, initial_pose=INIT)
    assert np.array_equal(back.imu.t, i.t)
    assert back.rejected == {"/imu: zero header stamp (bag time used)": 2}


def test_imu_gaps_counted_and_unusable_imu(tmp_path: Path) -> None:
    run = make_run(duration=3.0)
    o, i = run.odom, run.imu
    keep = (i.t < T0 + 1.0) | (i.t >= T0 + 1.5)  # one 0.5 s hole
    keep &= ~((i.t >= T0 + 2.0) & (i.t < T0 + 2.02))  # one 20 ms hole (8 periods)
    keep[[300]] = False  # a single lost sample: 2 periods, not a gap
    bag = write_raw_bag(tmp_path / "gap", [basic_topics(run)["/odom"],
                                           ("/imu", IMU, ns(i.t[keep]), list(imu_rows(i.t[keep], i.acc[keep], i.gyro[keep])))])
    back = read_run(bag, initial_pose=INIT)
    assert back.rejected == {"/imu: gap > 5x nominal period": 2}
    gaps = back.meta["read_report"]["gaps"]["/imu"]
    assert gaps["nominal_period"] == pytest.approx(0.0025, abs=1e-6)
    assert [g[1] for g in gaps["gaps"]] == pytest.approx([0.5025, 0.0225], abs=1e-6)
    assert gaps["gaps"][0][0] == pytest.approx(T0 + 0.9975, abs=1e-6)
    assert back.meta["read_report"]["imu_coverage"] == pytest.approx(1 - 0.52 / (o.t[-1] - o.t[0]), abs=1e-6)
    # IMU present for only the first 30 % of the run: unusable.
    short = i.t < T0 + 0.9
    bag = write_raw_bag(tmp_path / "short", [basic_topics(run)["/odom"],
                                             ("/imu", IMU, ns(i.t[short]), list(imu_rows(i.t[short], i.acc[short], i.gyro[short])))])
    with pytest.raises(RunError, match=r"'/imu' unusable: IMU covers 30% of the odometry span"):
        read_run(bag, initial_pose=INIT)
    # IMU on another clock (stamps from 0): unusable, says so.
    bag = write_raw_bag(tmp_path / "clock", [basic_topics(run)["/odom"],
                                             ("/imu", IMU, ns(i.t - T0 + 1.0), list(imu_rows(i.t - T0 + 1.0, i.acc, i.gyro)))])
    with pytest.raises(RunError, match="same clock"):
        read_run(bag, initial_pose=INIT)


def test_odometry_frame_jump_counted_and_repaired(tmp_path: Path) -> None:
    run = make_run(duration=3.0)
    o = run.odom
    pose = o.pose.copy()
    # odometry reset/teleport: the odom frame jumps rigidly while the twist stays smooth
    pose[60:] = compose(np.array([1.5, 0.0, -0.7]), pose[60:])
    pose[110:] = compose(np.array([0.0, -0.4, 0.0]), pose[110:])
    bag = write_raw_bag(tmp_path / "bag", [("/odom", ODOMETRY, ns(o.t), list(odom_rows(o.t, pose, o.twist))),
                                           basic_topics(run)["/imu"]])
    back = read_run(bag, initial_pose=INIT)
    assert back.rejected == {"/odom: frame jump (pose inconsistent with twist)": 2}
    jumps = back.meta["read_report"]["odom_jumps"]
    assert [j["t"] for j in jumps] == [o.t[60], o.t[110]]
    assert jumps[0]["translation_error"] > 1.0 and jumps[1]["translation_error"] == pytest.approx(0.4, abs=0.01)
    # Re-anchored: the whole trajectory is the original one again (the twist step replaces the jump).
    assert np.max(np.abs(back.odom.pose[:, :2] - o.pose[:, :2])) < 1e-4
    assert np.max(np.abs(wrap_angle(back.odom.pose[:, 2] - o.pose[:, 2]))) < 1e-6
    raw = read_run(bag, initial_pose=INIT, config=BagReadConfig(repair_odom_jumps=False))
    assert np.array_equal(raw.odom.pose[:, :2], pose[:, :2])


def test_unusable_odometry(tmp_path: Path) -> None:
    run = make_run(duration=2.0)
    o = run.odom
    rng = np.random.default_rng(0)
    pose = o.pose + rng.normal(0, 0.5, o.pose.shape)  # pose and twist unrelated: jumps everywhere
    bag = write_raw_bag(tmp_path / "noise", [("/odom", ODOMETRY, ns(o.t), list(odom_rows(o.t, pose, o.twist))),
                                             basic_topics(run)["/imu"]])
    with pytest.raises(RunError, match=r"'/odom' unusable: \d+ frame jumps in 99 steps"):
        read_run(bag, initial_pose=INIT)
    bad = o.pose.copy()
    bad[:70, 0] = np.nan
    bag = write_raw_bag(tmp_path / "nan", [("/odom", ODOMETRY, ns(o.t), list(odom_rows(o.t, bad, o.twist))),
                                           basic_topics(run)["/imu"]])
    with pytest.raises(RunError, match=r"'/odom' unusable: 70 of 100 messages rejected"):
        read_run(bag, initial_pose=INIT)
    one = write_raw_bag(tmp_path / "one", [("/odom", ODOMETRY, ns(o.t[:1]), list(odom_rows(o.t[:1], o.pose[:1], o.twist[:1]))),
                                           basic_topics(run)["/imu"]])
    with pytest.raises(RunError, match="at least 2 valid"):
        read_run(one, initial_pose=INIT)


def test_twist_all_zero_skips_jump_check(tmp_path: Path) -> None:
    run = make_run(duration=1.0)
    o = run.odom
    bag = write_raw_bag(tmp_path / "bag", [("/odom", ODOMETRY, ns(o.t), list(odom_rows(o.t, o.pose, 0 * o.twist))),
                                           basic_topics(run)["/imu"]])
    back = read_run(bag, initial_pose=INIT)
    assert back.rejected == {} and "twist is all zero" in back.meta["read_report"]["notes"][0]


# ----------------------------------------------------------------------------- start pose

def test_initial_pose_sources(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "bag", [t["/odom"], t["/imu"]])
    with pytest.raises(RunError, match=r"no start pose: topic '/initialpose'.*--initial-pose X Y YAW"):
        read_run(bag)
    r = read_run(bag, initial_pose=(1.0, 2.0, 0.5))
    assert r.initial_pose.tolist() == [1.0, 2.0, 0.5] and r.initial_cov is None
    assert read_run(bag, require_initial_pose=False).initial_pose is None
    with pytest.raises(ConfigError, match="three finite numbers"):
        read_run(bag, initial_pose=(1.0, float("nan"), 0.0))
    # RViz-style: several /initialpose messages; the last one before the first odometry stamp wins.
    sec, nsec = seconds_to_stamp(T0 + np.array([-5.0, -1.0, 3.0]))
    cov = np.zeros((3, 36))
    cov[:, 0], cov[:, 7], cov[:, 35], cov[:, 1], cov[:, 6] = 0.25, 0.36, 0.07, 0.01, 0.01
    rows = rawmsg.encode(POSE_COV_STAMPED, False, sec, nsec, {
        "position": np.array([[0.0, 0, 0], [4.0, 5.0, 0], [9.0, 9, 0]]),
        "orientation": yaw_to_quaternion(np.array([0.0, -2.5, 1.0])), "pose_covariance": cov}, {"frame_id": "map"})
    bag = write_raw_bag(tmp_path / "rviz", [t["/odom"], t["/imu"], ("/initialpose", POSE_COV_STAMPED, [1, 2, 3], list(rows))])
    r = read_run(bag)
    assert r.initial_pose[:2].tolist() == [4.0, 5.0] and r.initial_pose[2] == pytest.approx(-2.5, abs=1e-15)
    assert np.array_equal(r.initial_cov, [[0.25, 0.01, 0], [0.01, 0.36, 0], [0, 0, 0.07]])
    r = read_run(bag, initial_pose=(1.0, 1.0, 1.0))  # an explicit argument overrides the bag
    assert r.initial_pose.tolist() == [1.0, 1.0, 1.0] and r.meta["read_report"]["initial_pose_source"] == "argument"


def test_frame_warnings_reported(tmp_path: Path) -> None:
    run = make_run(duration=0.5)
    i = run.imu
    sec, nsec = seconds_to_stamp(i.t)
    rows = rawmsg.encode(IMU, False, sec, nsec, {"linear_acceleration": i.acc, "angular_velocity": i.gyro},
                         {"frame_id": "imu_link"})
    bag = write_raw_bag(tmp_path / "bag", [basic_topics(run)["/odom"], ("/imu", IMU, ns(i.t), list(rows))])
    back = read_run(bag, initial_pose=INIT)
    assert back.meta["read_report"]["frame_warnings"] == ["/imu: frame_id ['imu_link'] (expected 'base_link')"]
    assert np.array_equal(back.imu.acc, i.acc)


# ----------------------------------------------------------------------------- bumpers

def test_kobuki_bumper_events(tmp_path: Path) -> None:
    run = make_run(duration=2.0)
    ts = typestore(False)
    B = ts.types[KOBUKI_BUMPER]
    seq = [(0.2, 1, 1), (0.25, 1, 0), (0.9, 0, 1), (0.95, 0, 0), (1.3, 2, 1), (1.31, 7, 1)]  # (t, bumper, state)
    raws = [bytes(ts.serialize_cdr(B(bumper=b, state=s), KOBUKI_BUMPER)) for _, b, s in seq]
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "bag", [t["/odom"], t["/imu"],
                                           ("/mobile_base/events/bumper", KOBUKI_BUMPER, ns(T0 + np.array([s[0] for s in seq])), raws)])
    back = read_run(bag, initial_pose=INIT, bumper_topic="/mobile_base/events/bumper")
    c = back.bumper
    assert c.t.tolist() == pytest.approx((T0 + np.array([0.2, 0.9, 1.3])).tolist(), abs=1e-6)
    a = math.radians(70.0)
    assert np.allclose(c.direction, [[-1.0, 0.0], [-math.cos(a), -math.sin(a)], [-math.cos(a), math.sin(a)]], atol=1e-15)
    assert back.rejected == {"/mobile_base/events/bumper: unknown bumper id": 1}


def test_hazard_vector_debounced(tmp_path: Path) -> None:
    """Create 3 publishes the current hazards at ~62 Hz: one bump held 0.1 s is one contact."""
    run = make_run(duration=2.0)
    ts = typestore(False)
    T = ts.types

    def vec(t: float, frames: list[tuple[str, int]]) -> bytes:
        sec, nsec = seconds_to_stamp(np.array([t]))
        st = T["builtin_interfaces/msg/Time"](sec=int(sec[0]), nanosec=int(nsec[0]))
        dets = [T[HAZARD](header=T["std_msgs/msg/Header"](stamp=st, frame_id=f), type=k) for f, k in frames]
        return bytes(ts.serialize_cdr(T[HAZARD_VECTOR](header=T["std_msgs/msg/Header"](stamp=st, frame_id="base_link"),
                                                       detections=dets), HAZARD_VECTOR))

    msgs = [(T0 + 0.5 + k / 62.0, [("bump_front_left", 1), ("cliff_front_left", 2)]) for k in range(7)]
    msgs += [(T0 + 0.62, [("bump_front_left", 1), ("bump_front_center", 1)])]  # centre joins: new contact
    msgs += [(T0 + 1.0 + k / 62.0, [("bump_right", 1)]) for k in range(3)]
    msgs += [(T0 + 1.5, [("base_link/bump_right", 1), ("bump_rear", 1)])]  # released > 0.2 s ago: new; unknown frame
    msgs.sort(key=lambda m: m[0])
    t = basic_topics(run)
    bag = write_raw_bag(tmp_path / "bag", [t["/odom"], t["/imu"],
                                           ("/hazard_detection", HAZARD_VECTOR, ns(np.array([m[0] for m in msgs])),
                                            [vec(*m) for m in msgs])])
    c = read_run(bag, initial_pose=INIT, bumper_topic="/hazard_detection").bumper
    assert c.t.tolist() == pytest.approx([T0 + 0.5, T0 + 0.62, T0 + 1.0, T0 + 1.5], abs=1e-6)
    ang = [CREATE3_BUMP_ANGLES[n] for n in ("bump_front_left", "bump_front_center", "bump_right", "bump_right")]
    assert np.allclose(c.direction, -np.column_stack([np.cos(ang), np.sin(ang)]), atol=1e-15)
    assert np.all(np.isnan(c.magnitude))
    assert run_summary(read_run(bag, initial_pose=INIT, bumper_topic="/hazard_detection"))["dropped_messages"] == 1


def test_bumper_wrong_type(tmp_path: Path) -> None:
    bag = write_run(make_run(duration=0.5), tmp_path / "run")
    with pytest.raises(RunError, match="bumper topic '/imu' has type sensor_msgs/msg/Imu"):
        read_run(bag, bumper_topic="/imu")


def test_errors_are_graphbounce_errors() -> None:
    assert issubclass(RunError, GraphBounceError)


def test_ros1_two_publishers_and_compressed_chunks(tmp_path: Path) -> None:
    """ROS 1: one connection per publisher (merged in time order) and bz2 chunks; the chunk-slicing
    fast path and rosbags' reader give the same run."""
    from rosbags.rosbag1 import Writer as W1

    run = make_run(duration=1.0)
    o, i = run.odom, run.imu
    store = typestore(True)
    rows = imu_rows(i.t, i.acc, i.gyro, ros1=True)
    orows = odom_rows(o.t, o.pose, o.twist, ros1=True)
    path = tmp_path / "two.bag"
    w = W1(path)
    w.set_compression(W1.CompressionFormat.BZ2)
    w.chunk_threshold = 20_000  # many small chunks
    with w:
        ca = w.add_connection("/imu", IMU, typestore=store, callerid="/imu_a")
        cb = w.add_connection("/imu", IMU, typestore=store, callerid="/imu_b")
        co = w.add_connection("/odom", ODOMETRY, typestore=store)
        recs = ns(i.t)
        k_odom = 0
        for k in range(len(i.t)):
            while k_odom < len(o.t) and ns(o.t[k_odom : k_odom + 1])[0] <= recs[k]:
                w.write(co, ns(o.t[k_odom : k_odom + 1])[0], orows[k_odom].tobytes())
                k_odom += 1
            w.write(ca if k % 2 else cb, recs[k], rows[k].tobytes())
    fast = read_run(path, initial_pose=INIT)
    slow = read_run(path, initial_pose=INIT, config=BagReadConfig(fast_decode=False))
    assert fast.rejected == {} == slow.rejected
    assert np.array_equal(fast.imu.t, i.t) and np.array_equal(fast.imu.acc, i.acc)
    assert np.array_equal(slow.imu.acc, fast.imu.acc) and np.array_equal(slow.odom.pose, fast.odom.pose)
    assert len(fast.odom) == len(o.t)
    from rosbags.highlevel import AnyReader

    from graphbounce.io.bags import collect
    from graphbounce.io.bags.schema import RawTopic

    with AnyReader([path]) as reader:  # the fast path really ran (it returns False to fall back)
        topics = {c.topic: RawTopic(c.topic, c.msgtype, [], []) for c in reader.connections}
        assert collect.ros1(reader, reader.connections, topics) is True
        assert len(topics["/imu"].raws) == len(i.t) and topics["/imu"].rec_ns == ns(i.t)


@pytest.mark.parametrize("mode", ["MESSAGE", "FILE"])
def test_zstd_compressed_ros2_bag(tmp_path: Path, mode: str) -> None:
    """ros2 bag record --compression-mode message|file --compression-format zstd."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    run = make_run(duration=0.5)
    w = Writer(tmp_path / "z", version=8, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode[mode], CompressionFormat.ZSTD)
    with w:
        for topic, mt, recs, raws in basic_topics(run).values():
            conn = w.add_connection(topic, mt, typestore=typestore(False))
            for rec, raw in zip(recs, raws):
                w.write(conn, int(rec), bytes(raw))
    back = read_run(tmp_path / "z", initial_pose=INIT)
    assert back.rejected == {} and np.array_equal(back.imu.acc, run.imu.acc) and np.array_equal(back.odom.t, run.odom.t)
