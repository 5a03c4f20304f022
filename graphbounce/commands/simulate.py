"""``graphbounce simulate``: simulate a blind-robot run and write it as a ROS bag (the run format contract).

Writes ``/odom``, ``/imu``, ``/initialpose``, ``/ground_truth`` (and ``/hazard_detection`` for a
robot with a bumper; with ``--params`` the profile's topic names) plus ``gt.tum`` and ``meta.json`` (scenario, seed, robot radius, drive, map,
the robot model with every field, true contacts with time, position and outward normal; with
``--start-error drawn`` the drawn offset of the true start from ``/initialpose``) through
:func:`graphbounce.io.bags.write_run`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graphbounce.errors import ConfigError
from graphbounce.io.atomic import dumps

if TYPE_CHECKING:
    from graphbounce.params import Profile
    from graphbounce.run import Run
    from graphbounce.sim.robots import RobotModel


def summarize(run: "Run", out: str, wall_s: float, bumper_topic: str = "/hazard_detection") -> dict[str, Any]:
    """The ``--json`` summary of a simulated run written to ``out`` (``bumper_topic``: where its bumper contacts went)."""
    from graphbounce.evaluation import dr_ape_rmse

    m = run.meta
    tour = m.get("tour", {})
    robot = m.get("robot", {})
    return {
        "out": out,
        "scenario": m.get("scenario"),
        "seed": m.get("seed"),
        "robot": robot.get("name"),
        "drive": m.get("drive"),
        "map": m.get("map"),
        "robot_radius": m.get("robot_radius"),
        "odom_rate_hz": robot.get("odom_rate_hz"),
        "imu_rate_hz": robot.get("imu_rate_hz"),
        "heading_source": robot.get("heading_source"),
        "bumper_topic": bumper_topic if run.bumper is not None else None,
        "duration_s": float(run.duration),
        "length_m": float(tour.get("length_m", 0.0)),
        "contacts": len(m.get("contacts", [])),
        "close_passes": len(tour.get("close_passes", [])),
        "odom_msgs": len(run.odom),
        "imu_msgs": len(run.imu),
        "gt_poses": len(run.ground_truth) if run.ground_truth is not None else 0,
        "dr_ape_rmse_m": dr_ape_rmse(run),
        "start_error": m.get("start_error", {}).get("true_minus_reported"),
        "sim_wall_s": wall_s,
    }


def pick_scenario(scenario: str | None, map_path: str | None) -> tuple[str, str | None]:
    """The scenario to run and a note for the user (or None).

    Without ``--scenario`` the paper-localization tour runs on the bundled room; with a ``--map``
    that is not the bundled room, a ``bump-tour`` is generated on that map instead (the paper
    tour is scripted for the room only).
    """
    from graphbounce.sim import default_map_path

    if scenario is not None:
        return scenario, None
    if map_path is None or Path(map_path).resolve() == default_map_path().resolve():
        return "paper-localization", None
    return "bump-tour", f"--map {map_path} without --scenario: generating a bump-tour on it (paper-localization runs on the bundled room only)"


def robot_from_profile(profile: "Profile", source: str) -> tuple["RobotModel", dict[str, str]]:
    """The simulated robot a params profile describes, and its topic names.

    The robot is the profile's ``robot`` section over the simulator profile of the same name (or
    ``default``), with a bumper when ``topics.bumper`` is set; the topics are the profile's, so
    ``localize --params`` reads the bag back with the same names. ``source`` names the profile in
    error messages (e.g. ``--params turtlebot3``).
    """
    from dataclasses import asdict

    from graphbounce.sim.robots import robot_from_dict

    fields = asdict(profile.robot)
    fields["bumper"] = profile.topics.bumper is not None
    robot = robot_from_dict(fields, profile.robot.name, f"{source}: robot")
    t = profile.topics
    topics = {"odom_topic": t.odom, "imu_topic": t.imu, "initialpose_topic": t.initialpose, "ground_truth_topic": t.ground_truth}
    if t.bumper is not None:
        topics["bumper_topic"] = t.bumper
    return robot, topics


def run(args: argparse.Namespace) -> int:
    """Simulate ``args.scenario`` with ``args.robot`` and write the bag to ``args.out`` (or list scenarios)."""
    from graphbounce.sim.scenarios import list_scenarios, run_scenario

    if args.list_scenarios:
        for s in list_scenarios():
            print(f"{s.name:20s} {s.description}")
        return 0
    if not args.out:
        raise ConfigError("simulate: --out RUN (output bag directory) is required")
    radius = args.robot_radius
    if radius is not None and not (radius > 0):
        raise ConfigError(f"simulate: --robot-radius must be > 0 m, got {radius}")
    from graphbounce.commands.common import check_output_dir
    from graphbounce.commands.common import note as print_note
    from graphbounce.commands.io_args import profile_from_args
    from graphbounce.io.bags import write_run
    from graphbounce.sim.robots import load_robot

    check_output_dir(args.out, "--out")  # before the simulation: a parent that is a file or not writable
    topics: dict[str, str] = {}
    if args.params or args.set:
        robot, topics = robot_from_profile(profile_from_args(args), f"--params {args.params or 'default'}")
    if args.robot is not None:
        robot = load_robot(args.robot, seed=args.seed)  # --robot wins over --params for the simulated robot
    elif not topics:
        robot = load_robot("default")
    scenario, note = pick_scenario(args.scenario, args.map)
    if args.map is not None:
        from graphbounce.core.maps import load_map

        load_map(args.map)  # a broken --map is the one error line, before the note about its scenario
    if note and not args.json:
        print_note("simulate", note)
    t0 = time.perf_counter()
    sim_run = run_scenario(scenario, seed=args.seed, drive=args.drive, robot_radius=radius, map_path=args.map, robot=robot,
                           start_error=args.start_error)
    wall = time.perf_counter() - t0
    if not topics:  # without --params: the robot model's topic names (a variant robot's may differ)
        topics = {"odom_topic": robot.odom_topic, "imu_topic": robot.imu_topic}
    storage = args.storage or robot.storage
    path = write_run(sim_run, args.out, storage="mcap" if storage == "ros1" else storage, ros1=storage == "ros1", **topics)
    s = summarize(sim_run, str(path), wall, topics.get("bumper_topic", "/hazard_detection"))
    if args.json:
        print(dumps(s))
    else:
        bump = f", bumper on {s['bumper_topic']}" if s["bumper_topic"] else ""
        print(f"wrote {s['out']}: {s['scenario']} seed {s['seed']} (robot {s['robot']}, {s['drive']}, r {s['robot_radius']} m, "
              f"odom {s['odom_rate_hz']:g} Hz, imu {s['imu_rate_hz']:g} Hz, heading {s['heading_source']}{bump}), "
              f"{s['duration_s']:.1f} s, {s['length_m']:.1f} m, {s['contacts']} contacts, {s['odom_msgs']} odom / {s['imu_msgs']} imu messages, "
              f"dead-reckoning APE RMSE {s['dr_ape_rmse_m']:.3f} m")
    return 0
