"""The CLI's common run and recording options mapped onto the library calls.

``--params``/``--set`` give the robot profile (:func:`resolve_profile`); ``--odom-topic`` ...
``--initial-pose`` go to :func:`graphbounce.io.bags.read_run`, and a run that records its robot radius
(``meta.json``) supplies it when neither ``--robot-radius`` nor the profile names one; rerun's
``--rrd``/``--save`` and ``--connect [--url]`` go to :meth:`graphbounce.viz.rerun_log.Recorder.open`,
after a quick check that a viewer listens at the URL. Kept here so that ``io/`` and ``viz/`` never
see an argparse namespace.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from graphbounce.checks import robot_radius_for
from graphbounce.commands.common import note, viewer_unreachable, warn
from graphbounce.errors import ConfigError
from graphbounce.io.bags import read_run
from graphbounce.params import Profile, effective_profile, parse_override

if TYPE_CHECKING:
    from graphbounce.run import Run
    from graphbounce.viz.rerun_log import Recorder


def read_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`~graphbounce.io.bags.read_run` given by the topic options and ``--initial-pose``."""
    return {"odom_topic": args.odom_topic, "imu_topic": args.imu_topic, "initialpose_topic": args.initialpose_topic,
            "ground_truth_topic": args.ground_truth_topic, "bumper_topic": args.bumper_topic, "initial_pose": args.initial_pose}


def radius_given(args: argparse.Namespace) -> bool:
    """Whether the user named the robot radius: ``--robot-radius``, a ``--params`` profile, or ``--set robot.radius=...``.

    Call before :func:`resolve_profile` fills ``args.robot_radius`` from the profile.
    """
    return (args.robot_radius is not None or bool(args.params)
            or any(isinstance(r := parse_override(item).get("robot"), dict) and "radius" in r for item in args.set))


def profile_from_args(args: argparse.Namespace) -> Profile:
    """The effective profile of ``--params`` and the ``--set`` overrides (:func:`graphbounce.params.effective_profile`)."""
    return effective_profile(args.params, args.set)


def resolve_profile(args: argparse.Namespace, topics: bool = True) -> Profile:
    """The effective profile, filling the options left unset on the command line from it (the CLI flag wins).

    Fills ``--robot-radius`` and, with ``topics`` (commands that read a run), ``--odom-topic``,
    ``--imu-topic``, ``--initialpose-topic``, ``--ground-truth-topic`` and ``--bumper-topic``; records in
    ``args.radius_given`` whether the user named the radius (:func:`radius_given`), which lets a run's
    recorded radius win over the default profile's (:func:`take_recorded_radius`).
    """
    args.radius_given = radius_given(args)
    profile = profile_from_args(args)
    if args.robot_radius is None:
        args.robot_radius = profile.robot.radius
    if topics:
        t = profile.topics
        args.odom_topic = t.odom if args.odom_topic is None else args.odom_topic
        args.imu_topic = t.imu if args.imu_topic is None else args.imu_topic
        args.initialpose_topic = t.initialpose if args.initialpose_topic is None else args.initialpose_topic
        args.ground_truth_topic = t.ground_truth if args.ground_truth_topic is None else args.ground_truth_topic
        args.bumper_topic = t.bumper if args.bumper_topic is None else args.bumper_topic
    return profile


def read_run_from_args(args: argparse.Namespace) -> "Run":
    """:func:`~graphbounce.io.bags.read_run` of ``args.run`` with the topic options and ``--initial-pose``."""
    return read_run(args.run, **read_kwargs(args))


def take_recorded_radius(args: argparse.Namespace, run: "Run", command: str) -> str:
    """Use the robot radius the run's ``meta.json`` records unless the user named one; returns its source.

    :func:`graphbounce.checks.robot_radius_for` with the user's radius when ``args.radius_given``
    (see :func:`resolve_profile`), else with ``args.robot_radius`` (the default profile's) as the
    fallback; ``args.robot_radius`` becomes the result, with one note on stderr when the run's radius
    replaces the default: the ESDF must be inflated by the radius of the robot that recorded the run.
    """
    radius, source = robot_radius_for(run, args.robot_radius if args.radius_given else None, args.robot_radius)
    if radius != args.robot_radius:
        note(command, f"robot radius {radius:g} m from the run's meta.json (the default profile's is {args.robot_radius:g} m; "
                      "--robot-radius or --params override it)")
        args.robot_radius = radius
    return source


def connect_to_viewer(args: argparse.Namespace, command: str) -> bool:
    """Whether to stream to a viewer: ``--connect`` and one listens at ``--url`` (checked in 0.5 s at most).

    Without a viewer ``--connect`` is dropped with one warning when ``--rrd`` is given, and is an error otherwise.

    Raises:
        ConfigError: ``--connect`` alone and no viewer at the URL.
    """
    if not args.connect:
        return False
    reason = viewer_unreachable(args.url)
    if reason is None:
        return True
    if not args.rrd:
        raise ConfigError(f"--connect: {reason}; start one with `rerun` or write a file with --rrd FILE.rrd")
    warn(command, f"--connect: {reason}; writing {args.rrd} only")
    return False


def recorder_from_args(args: argparse.Namespace, command: str, connect: bool | None = None, **kwargs: Any) -> "Recorder | None":
    """A :class:`~graphbounce.viz.rerun_log.Recorder` for ``--rrd FILE`` and/or ``--connect [--url URL]``, or None.

    Args:
        args: the parsed options (``rrd``, ``connect``, ``url``).
        command: the subcommand, for warnings.
        connect: the result of :func:`connect_to_viewer` when the command checked it early (before long
            work); None checks now.
        **kwargs: :meth:`Recorder.open` arguments (``recording_id``, ``app_id``).

    Raises:
        ConfigError: ``--connect`` alone and no viewer at the URL.
    """
    if connect is None:
        connect = connect_to_viewer(args, command)
    if not (args.rrd or connect):
        return None
    from graphbounce.viz.rerun_log import Recorder

    return Recorder.open(args.rrd, connect=connect, url=args.url, **kwargs)
