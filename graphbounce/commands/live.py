"""``graphbounce live --map MAP.yaml``: localize a running robot over Zenoh (rmw_zenoh or zenoh-bridge-ros2dds).

Subscribes to the robot's odometry, IMU and ``/initialpose``; publishes the pose with covariance
(``/graphbounce/pose``), ``map -> odom`` on ``/tf`` and contacts (``/graphbounce/contacts``); see
:mod:`graphbounce.live.node`. Runs until SIGINT/SIGTERM (or ``--duration`` s), then writes
``--out`` (TUM, atomic) and, with ``--json``, prints one summary object; exit status 0.
Safe by default: connects to ``tcp/127.0.0.1:7447`` only, listens on nothing, no multicast scouting.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from typing import Any

from graphbounce.commands.argtypes import non_negative_float, non_negative_int, positive_float, positive_int
from graphbounce.errors import ConfigError



def _add_zenoh(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh (default: connect to tcp/127.0.0.1:7447, listen on nothing, no multicast scouting)")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", help="Zenoh endpoint to connect to, e.g. tcp/192.168.1.5:7447 (repeatable)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)")
    g.add_argument("--keys", choices=["rmw-zenoh", "bridge"], default="rmw-zenoh", help="key layout: rmw_zenoh's <domain>/<topic>/<type>/<hash> or zenoh-bridge-ros2dds' <topic>")
    g.add_argument("--domain", type=non_negative_int, default=None, metavar="N", help="ROS_DOMAIN_ID for rmw-zenoh keys (default $ROS_DOMAIN_ID or 0)")
    g.add_argument("--scout", action="store_true", help="enable UDP multicast scouting (off by default)")
    g.add_argument("--mode", choices=["peer", "client"], default="peer", help="Zenoh session mode (default peer, as rmw_zenoh)")


def add_parsers(sub: Any) -> None:
    """Register the ``live`` and ``play`` subcommands on the CLI's subparsers."""
    p = sub.add_parser("live", help="localize a running robot over Zenoh (rmw_zenoh or zenoh-bridge-ros2dds)")
    p.add_argument("--map", required=True, metavar="MAP.yaml", help="ROS map_server YAML (nav2 map_io semantics)")
    p.add_argument("--robot-radius", type=positive_float, default=None, metavar="R", help="robot radius in metres (default: profile, else 0.2)")
    p.add_argument("--params", metavar="FILE|NAME", help="robot profile: a params YAML or a shipped name (robot, topics, detection, smoother, "
                   "...; plus an optional live section: initial_pose [x, y, yaw] and LiveConfig fields)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one profile key, e.g. --set smoother.lag=5 or --set live.pose_rate=5 (repeatable)")
    _add_zenoh(p)
    p.add_argument("--estimator", choices=["isam2", "fixed-lag"], default=None, help="online smoother: iSAM2 over every keyframe, or the fixed-lag smoother (default: live.estimator, isam2)")
    p.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry topic (default: profile, else /odom)")
    p.add_argument("--imu-topic", default=None, help="sensor_msgs/Imu topic (default: profile, else /imu)")
    p.add_argument("--initialpose-topic", default=None, help="PoseWithCovarianceStamped topic (default /initialpose)")
    p.add_argument("--initial-pose", type=float, nargs=3, metavar=("X", "Y", "YAW"), help="start pose in the map frame (m, m, rad) (else profile, else wait for /initialpose)")
    p.add_argument("--pose-rate", type=non_negative_float, default=None, metavar="HZ", help="pose/TF publications per second (wall clock) between keyframes (0: keyframes only) (default: live.pose_rate, 10)")
    p.add_argument("--max-payload", type=positive_int, default=None, metavar="BYTES", help="reject samples larger than this (default: live.max_payload, 65536)")
    p.add_argument("--queue-size", type=positive_int, default=None, metavar="N", help="subscriber -> solver queue bound (drops beyond, counted) (default: live.queue_size, 20000)")
    p.add_argument("--duration", type=non_negative_float, default=None, metavar="S", help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    p.add_argument("--out", metavar="EST.tum", help="write the trajectory (TUM) on exit")
    p.add_argument("--rrd", metavar="FILE", help="write a rerun recording of the published poses and contacts")
    p.add_argument("--viewer", metavar="URL", help="stream to a rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    p.add_argument("--json", action="store_true", help="print one summary object on exit")

    p = sub.add_parser("play", help="publish a recorded run over Zenoh with its original timing (like ros2 bag play)",
                       description="Publish a recorded run's messages (their original CDR payloads) over Zenoh, spaced by their record times divided by --rate, so that `graphbounce live` can be tried without a robot.")
    p.add_argument("run", metavar="RUN", help="ROS 2 bag directory, .mcap or ROS 1 .bag")
    p.add_argument("--rate", type=positive_float, default=1.0, metavar="X", help="speed factor (default 1 = real time)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until SIGINT")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                   help="topics to publish (default: every topic of the bag whose type live reads: nav_msgs/Odometry, "
                   "sensor_msgs/Imu, geometry_msgs/PoseWithCovarianceStamped, whatever their names)")
    p.add_argument("--wait", type=non_negative_float, default=1.0, metavar="S", help="seconds to wait after connecting before the first message (discovery)")
    _add_zenoh(p)
    p.add_argument("--json", action="store_true", help="print one summary object on exit")


def load_live_profile(params: str | None, overrides: list[str] | None = None) -> tuple[Any, dict[str, Any]]:
    """The robot profile and the ``live`` section of the same params YAML.

    The profile (sections ``robot``, ``topics``, ``detection``, ``smoother``, ...) is read and
    validated by :mod:`graphbounce.params` (a file or a shipped name; ``--set`` overrides). A params
    file used with ``live`` may also have a ``live`` section, which the shared schema does not know:
    ``initial_pose: [x, y, yaw]`` and any :class:`~graphbounce.live.config.LiveConfig` field; ``--set
    live.KEY=VALUE`` overrides those.

    Returns:
        (:class:`graphbounce.params.Profile`, the ``live`` mapping).
    """
    import yaml

    from graphbounce import params as gp

    live: dict[str, Any] = {}
    rest = []
    for item in overrides or []:
        if item.strip().startswith("live."):
            live.update(gp.parse_override(item).get("live", {}))
        else:
            rest.append(item)
    if not params:
        return gp.apply_overrides(gp.Profile(), rest), live
    path = gp.resolve_params(params)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if isinstance(data, dict) and "live" in data:
        data = dict(data)
        sec = data.pop("live")
        if sec is not None and not isinstance(sec, dict):
            raise ConfigError(f"{path}: live: expected a mapping (initial_pose, LiveConfig fields), got {type(sec).__name__}")
        live = {**(sec or {}), **live}
    profile = gp.apply_overrides(gp.profile_from_data(data, str(path)), rest)
    return profile, live


def _dataclass_from(cls: type, values: dict[str, Any], where: str) -> Any:
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(values) - names)
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {bad}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _endpoints(values: list[str] | None) -> list[str]:
    out = []
    for v in values or []:
        out.extend(x.strip() for x in v.split(",") if x.strip())
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``graphbounce live``; see the module docstring."""
    import numpy as np

    from graphbounce.commands.common import check_output_file
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.io.atomic import dumps
    from graphbounce.io.tum import write_tum
    from graphbounce.live.node import LiveConfig, LiveLocalizer
    from graphbounce.live.transport import ZenohTransport

    profile, live_sec = load_live_profile(args.params, args.set)
    radius = args.robot_radius if args.robot_radius is not None else float(profile.robot.radius)
    if not (math.isfinite(radius) and radius > 0):
        raise ConfigError(f"--robot-radius must be > 0 m, got {radius}")
    live_kw: dict[str, Any] = {k: v for k, v in live_sec.items() if k != "initial_pose"}
    live_kw.update({
        "odom_topic": args.odom_topic or profile.topics.odom,
        "imu_topic": args.imu_topic or profile.topics.imu,
        "initialpose_topic": args.initialpose_topic or profile.topics.initialpose,
    })
    # CLI flags win over the profile's live section, which wins over LiveConfig's defaults
    given = {"estimator": args.estimator, "pose_rate": args.pose_rate, "max_payload": args.max_payload, "queue_size": args.queue_size}
    live_kw.update({k: v for k, v in given.items() if v is not None})
    cfg = _dataclass_from(LiveConfig, live_kw, "params live")
    smoother = profile.smoother
    detection = profile.detection
    init = args.initial_pose if args.initial_pose is not None else live_sec.get("initial_pose")
    if init is not None:
        init = np.asarray(init, dtype=float).ravel()
        if init.shape != (3,) or not np.all(np.isfinite(init)):
            raise ConfigError(f"initial pose must be three finite numbers X Y YAW (m, m, rad), got {init.tolist()}")
    check_output_file(args.out, "--out")  # before waiting for data: the trajectory is written only at the end
    check_output_file(args.rrd, "--rrd", suffix=".rrd")
    domain = args.domain if args.domain is not None else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    esdf = build_esdf(load_map(args.map), robot_radius=radius)

    def say(msg: str) -> None:
        print(f"graphbounce live: {msg}", file=sys.stderr, flush=True)

    connect, listen = _endpoints(args.connect), _endpoints(args.listen)
    transport = ZenohTransport(connect=connect, listen=listen, keys=args.keys, domain=domain, scout=args.scout,
                               mode=args.mode, max_payload=cfg.max_payload)
    if not connect and not listen:
        say(f"no --connect/--listen: connecting to a Zenoh router on {transport.connect[0]} (rmw_zenoh's default), listening on nothing")
    say(transport.describe())
    viz = None
    live = LiveLocalizer(esdf, transport, cfg, smoother, detection, initial_pose=init, status=say)
    if args.rrd or args.viewer:
        from graphbounce.live.viz import LiveRerun

        viz = LiveRerun(esdf, rrd=args.rrd, viewer=args.viewer)
        live.on_publish = viz.on_publish
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:  # noqa: ARG001
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        live.start()
        warned = False
        while not stop.wait(0.2):
            if args.duration is not None and time.monotonic() - t0 >= args.duration:
                break
            if not warned and time.monotonic() - t0 > 5.0 and not transport.connected() and connect:
                say(f"no router or peer reachable at {', '.join(connect)} yet; still trying (start one, or use --listen)")
                warned = True
        if not live.stop(timeout=10.0):
            say("the solver is still busy; waiting for it to finish (SIGKILL to abandon)")
            while not live.stop(timeout=10.0):
                pass
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        transport.close()
        if viz is not None:
            viz.close()
    t, pose = live.trajectory()
    out_path = None
    if args.out:
        if len(t):
            out_path = str(write_tum(args.out, t, pose))
        else:
            say(f"no trajectory estimated (no initial pose or no odometry): {args.out} not written")
    summary = live.summary()
    summary.update({"out": out_path, "poses": int(len(t)), "wall_s": time.monotonic() - t0, "transport": transport.describe(),
                    "rrd": args.rrd})
    if args.json:
        print(dumps(summary), flush=True)
    else:
        lat = summary["latency"]
        print(f"received    {summary['received']}")
        print(f"rejected    {summary['rejected_total']} {summary['rejected'] or ''}")
        print(f"dropped     {summary['dropped_total']}")
        print(f"keyframes   {summary['keyframes']}   contacts {summary['contacts_used']} used of {summary['contacts_detected']} detected")
        hs = summary.get("heading_source")
        print(f"heading     {hs['used']} ({hs['decided_by']})" if hs else "heading     not decided (no data)")
        gn = summary.get("gyro_noise")
        if gn:
            print(f"gyro noise  {gn['used']:.3g} rad/sqrt(s) ({gn['source']})")
        print(f"latency     p50 {lat['all']['p50_ms']} ms  p99 {lat['all']['p99_ms']} ms (receive to publish)")
        if out_path:
            print(f"trajectory  {out_path}")
        sys.stdout.flush()
    return 0
