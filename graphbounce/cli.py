"""The ``graphbounce`` command line: argparse subcommands with lazy imports.

``build_parser()`` defines every subcommand; each has a ``run(args) -> int`` in
``graphbounce.commands.<name>`` imported only when that subcommand runs, so ``--help`` is instant.

Exit codes: 0 success; 1 any error (a :class:`~graphbounce.errors.GraphBounceError`, a file that
cannot be written, or a usage error), printed as one line on stderr without a traceback; 3 when the
command ran but its goal was not met (``plan``: no path found, ``navigate``: goal not reached), with
the reason in the output; 130 on Ctrl-C. Warnings are one line each on stderr,
``graphbounce <command>: warning: ...``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Any, NoReturn, Sequence

from graphbounce import __version__
from graphbounce.commands.argtypes import non_negative_int, port, positive_float, positive_int
from graphbounce.errors import EXIT_ERROR, GraphBounceError


DEFAULT_RADIUS = 0.2  # m
METHODS = ["odom", "ekf", "pf", "batch", "isam2", "fixed-lag"]  # graphbounce.methods.METHODS, not imported: --help stays instant


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit code 1 (as every other error), and
    whose help shows every option's default (subcommand parsers, whoever adds them, are of this class too)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_ERROR, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: ...)`` to every option that has a default worth showing (not None/False)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" in text or action.default is None or action.default is False or action.default is argparse.SUPPRESS
                or action.default == []):  # a repeatable option that starts empty: "(default: [])" says nothing
            return text
        if not action.option_strings and action.nargs not in ("?", "*"):
            return text
        return text + " (default: %(default)s)"


class _StoreGiven(argparse.Action):
    """``store``, and ``<dest>_given = True`` on the namespace: tells an option the user typed from its default."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_given", True)


def _add_map(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--map", required=required, metavar="MAP.yaml",
                   help="ROS map_server YAML (+ its PGM/PNG image), read with nav2 map_io semantics"
                   + ("" if required else " (default: the bundled paper_room map)"))
    p.add_argument("--robot-radius", type=float, default=None, metavar="R",
                   help="robot radius in m; the ESDF is inflated by it (default: the profile's robot.radius, 0.2)")


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE|NAME", default=None,
                   help="robot profile: a params YAML or a shipped profile name (default, turtlebot3, create3, omni-large) "
                   "(default: the default profile)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one profile key, e.g. --set smoother.lag=5 (repeatable; value parsed as YAML)")


def _add_seed(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="N", help=f"non-negative integer seed of {what}")


def _add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of text")


def _add_topics(p: argparse.ArgumentParser) -> None:
    p.add_argument("--odom-topic", default=None, metavar="TOPIC",
                   help="nav_msgs/Odometry topic (pose in odom, twist in base_link) (default: the profile's topics.odom, /odom)")
    p.add_argument("--imu-topic", default=None, metavar="TOPIC",
                   help="sensor_msgs/Imu topic (base_link), used for contact detection (default: topics.imu, /imu)")
    p.add_argument("--initialpose-topic", default=None, metavar="TOPIC",
                   help="geometry_msgs/PoseWithCovarianceStamped start pose topic (map frame) (default: topics.initialpose, /initialpose)")
    p.add_argument("--ground-truth-topic", default=None, metavar="TOPIC",
                   help="geometry_msgs/PoseStamped ground-truth topic (map frame; evaluation only, never used by the estimators) "
                   "(default: topics.ground_truth, /ground_truth)")
    p.add_argument("--bumper-topic", default=None, metavar="TOPIC",
                   help="bumper/hazard topic (kobuki BumperEvent or Create 3 HazardDetectionVector) read as a contact source "
                   "(default: topics.bumper, none)")
    p.add_argument("--initial-pose", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                   help="start pose in the map frame (m, m, rad); overrides the bag's /initialpose when both exist "
                   "(with a warning) (default: the bag's /initialpose)")


def _add_localize_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", default="batch", choices=METHODS, action=_StoreGiven,
                   help="odom: dead reckoning; ekf / pf: the paper's Collision-EKF / -PF; batch / isam2 / fixed-lag: the GTSAM smoother")
    p.set_defaults(method_given=False)
    p.add_argument("--pf-state", choices=["position", "pose"], default=None,
                   help="pf only: the paper's position-only state or position + heading (default: filters.pf.state, pose)")
    p.add_argument("--particles", type=positive_int, default=None, metavar="N",
                   help="pf only: number of particles (default: filters.pf.n_particles, 1000)")
    _add_params(p)
    _add_seed(p, "the stochastic methods (pf)")
    p.add_argument("--contacts", choices=["auto", "imu", "bumper", "truth"], default="auto",
                   help="contact source of every method: auto = the --bumper-topic if the bag has usable bumper events, else "
                   "IMU detection (never ground truth); imu; bumper; truth = the simulator's recorded contacts (meta.json; diagnostic only)")


def _add_rerun(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rrd", "--save", dest="rrd", metavar="FILE.rrd", help="write a rerun recording to FILE.rrd (default: none)")
    p.add_argument("--connect", action="store_true",
                   help="also stream the recording to a running rerun viewer (checked first: without a viewer this is an "
                   "error, or a warning when --rrd is given)")
    p.add_argument("--url", default=None, metavar="URL",
                   help="viewer address for --connect (default: rerun+http://127.0.0.1:9876/proxy)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="graphbounce", description="Localize and navigate a blind robot by colliding with a known map.",
                     formatter_class=_HelpFormatter)
    parser.add_argument("--version", action="version", version=f"graphbounce {__version__}", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    def command(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, description=text, formatter_class=_HelpFormatter)

    p = command("map-info", "size, bounds, free fraction and ESDF range of a map")
    p.add_argument("map", metavar="MAP.yaml", help="ROS map_server YAML")
    p.add_argument("--robot-radius", type=float, default=DEFAULT_RADIUS, metavar="R", help="robot radius in m; the ESDF is inflated by it")
    _add_json(p)

    p = command("simulate", "simulate a blind-robot run and write it as a ROS 2 bag")
    _add_map(p, required=False)
    p.add_argument("--scenario", default=None, metavar="NAME",
                   help="scenario name, see --list-scenarios (default: paper-localization on the bundled map, bump-tour with --map)")
    p.add_argument("--list-scenarios", action="store_true", help="list scenario names and exit")
    p.add_argument("--robot", default=None, metavar="NAME|FILE|random",
                   help="robot model: default, turtlebot3, create3, omni-large, random (drawn from --seed) or a robot YAML "
                   "(default: default)")
    _add_seed(p, "the simulation (start, tour, robot draw and every sensor error)")
    p.add_argument("--drive", choices=["omni", "diff"], default=None,
                   help="omnidirectional or differential drive (default: the robot model's)")
    _add_params(p)
    p.add_argument("--start-error", choices=["none", "drawn"], default="none",
                   help="none: /initialpose is the true start; drawn: the true start is drawn from the published "
                   "/initialpose covariance (recorded in meta.json as start_error)")
    p.add_argument("--storage", choices=["mcap", "sqlite3", "ros1"], default=None,
                   help="bag storage: ROS 2 mcap or sqlite3, or a ROS 1 .bag (default: the robot model's, mcap)")
    p.add_argument("--out", metavar="RUN", help="output bag directory (required unless --list-scenarios)")
    _add_json(p)

    p = command("localize", "localize a recorded run with one method")
    p.add_argument("run", metavar="RUN", help="ROS 2 bag directory, bare .mcap, or ROS 1 .bag")
    _add_map(p)
    _add_localize_options(p)
    p.add_argument("--start", choices=["known", "unknown"], default="known",
                   help="known: the bag's /initialpose or --initial-pose; unknown: global localization by contacts alone "
                   "(particle filter from uniform over free space; --method is not used; --particles default 20000)")
    p.add_argument("--start-region", type=float, nargs=4, default=None, metavar=("X0", "Y0", "X1", "Y1"),
                   help="with --start unknown: the start lies in this map-frame rectangle (m) (default: anywhere on the map)")
    p.add_argument("--handoff", choices=["smoother", "none"], default="smoother",
                   help="with --start unknown: smoother = refine each converged stretch with the batch smoother started at "
                   "each surviving mode (best kept by contact cost); none = the particle filter's tracking trajectory")
    _add_topics(p)
    p.add_argument("--out", metavar="EST.tum", help="write the trajectory as a TUM file (t x y z qx qy qz qw; default: none)")
    p.add_argument("--max-dt", type=positive_float, default=0.01, metavar="S", help="ground-truth association tolerance for the APE in s")
    _add_rerun(p)
    _add_json(p)

    p = command("calibrate", "fit a robot profile (odometry noise, contact sigmas, slip window, heading source) from recorded runs")
    p.add_argument("runs", nargs="+", metavar="RUN", help="ROS 2 bag directories, .mcap or ROS 1 .bag files of one robot")
    _add_map(p)
    _add_topics(p)
    _add_params(p)
    p.add_argument("--out", required=True, metavar="PROFILE.yaml", help="the fitted params file (reads back with --params)")
    _add_json(p)

    p = command("evaluate", "absolute position error of an estimate against a reference (no alignment)")
    p.add_argument("est", metavar="EST.tum", help="estimated trajectory (TUM)")
    p.add_argument("ref", metavar="REF.tum", help="reference trajectory (TUM), e.g. a run's gt.tum")
    p.add_argument("--max-dt", type=positive_float, default=0.01, metavar="S", help="timestamp association tolerance in s")
    _add_json(p)

    p = command("batch", "localize many runs in parallel (dask)")
    p.add_argument("runs", nargs="+", metavar="RUN", help="ROS 2 bag directories, .mcap or ROS 1 .bag files")
    _add_map(p)
    _add_localize_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder: one DIR/<run>.tum per run + summary.csv/json")
    p.add_argument("--scheduler", metavar="ADDRESS", help="address of an existing dask scheduler, e.g. tcp://host:8786 (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster worker processes; 0 runs in this process, serially (default: one per CPU core)")
    _add_topics(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_json(p)

    p = command("plan", "plan a bounce path under an uncertainty threshold")
    _add_map(p)
    p.add_argument("--start", type=float, nargs=2, required=True, metavar=("X", "Y"), help="start position in the map frame (m)")
    p.add_argument("--goal", type=float, nargs=2, required=True, metavar=("X", "Y"), help="goal position in the map frame (m)")
    p.add_argument("--threshold", type=float, required=True, metavar="M",
                   help="uncertainty threshold in m (1-sigma semi-major axis of the position covariance)")
    p.add_argument("--start-sigma", type=float, default=0.05, metavar="S", help="isotropic 1-sigma of the start position in m")
    p.add_argument("--search", choices=["pareto", "alg1"], default=None,
                   help="pareto: label-setting search over (length, uncertainty); alg1: the paper's Algorithm 1 "
                   "(default: planner.search, pareto)")
    _add_params(p)
    p.add_argument("--out", metavar="PLAN.json", help="also write the --json object to PLAN.json (default: none)")
    _add_rerun(p)
    _add_json(p)

    p = command("navigate", "closed-loop navigation in the simulator: plan, drive, bump, smooth, replan")
    _add_map(p)
    p.add_argument("--start", nargs="+", required=True, metavar="X Y YAW | unknown",
                   help="true start pose in the map frame (m, m, rad), also the robot's known start; or 'unknown': the robot "
                        "does not know its start and first localizes itself by bumps chosen to split its pose hypotheses, then "
                        "navigates (its true start is --true-start)")
    p.add_argument("--true-start", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
                   help="with --start unknown: the simulated robot's true start pose in the map frame (m, m, rad) "
                        "(default: a free pose drawn from --seed)")
    p.add_argument("--goal", type=float, nargs=2, required=True, metavar=("X", "Y"), help="goal position in the map frame (m)")
    p.add_argument("--threshold", type=float, default=None, metavar="M",
                   help="uncertainty threshold in m (1-sigma semi-major axis) the bounce planner keeps to (default: nav.threshold, 0.25)")
    _add_seed(p, "the simulated robot's sensor errors")
    p.add_argument("--planner", choices=["bounce", "shortest"], default="bounce",
                   help="bounce: plan deliberate contacts under --threshold; shortest: shortest path, no planned contacts")
    p.add_argument("--estimator", choices=["isam2", "fixed-lag", "odom"], default="fixed-lag", help="online estimator")
    _add_params(p)
    _add_rerun(p)
    _add_json(p)

    p = command("demo", "the main job on the bundled map: simulate, localize with every method, plan, navigate")
    p.add_argument("--out", default="demo-out", metavar="DIR", help="output folder (run, trajectories, recordings, figures, summary.json)")
    _add_seed(p, "the simulation, the particle filter and the navigation")
    _add_params(p)
    p.add_argument("--json", action="store_true", help="print summary.json on stdout instead of the table (no progress messages)")

    p = command("params", "print the effective robot profile (params YAML that --params reads back, or JSON)")
    _add_params(p)
    p.add_argument("--list", action="store_true", help="list the shipped profile names and exit")
    _add_json(p)

    from graphbounce.commands.live import add_parsers as add_live_parsers  # live + play (Zenoh); stdlib-only import

    add_live_parsers(sub)

    p = command("view", "open a .rrd recording in the rerun viewer")
    p.add_argument("rrd", metavar="FILE.rrd", help="a rerun recording (written by --rrd)")
    p.add_argument("--screenshot", metavar="PNG", help="render headless (software Vulkan is fine) and save a PNG instead of opening a window")
    p.add_argument("--time", default=None, metavar="T",
                   help="with --screenshot: time cursor, the run's own stamp in s, or +S for S seconds after the start "
                   "(default: the end of the recording)")
    p.add_argument("--view", default=None, metavar="NAME",
                   help="with --screenshot: only the view whose name starts with NAME, e.g. map (default: the whole layout)")
    p.add_argument("--window-size", default="1600x900", metavar="WxH", help="with --screenshot: window size in points")
    p.add_argument("--summary", action="store_true", help="print the recording's entities and row counts instead of opening it")
    p.add_argument("--web", action="store_true", help="serve the web viewer on http://127.0.0.1:PORT instead of a native window (no display needed)")
    p.add_argument("--web-port", type=port, default=9090, metavar="PORT", help="with --web: HTTP port")
    return parser


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommand parsers of :func:`build_parser`'s parser, by name."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _stdout_gone() -> int:
    """After a closed stdout (``graphbounce ... | head``): silence the final flush and exit 1 without a traceback."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return EXIT_ERROR


def _one_line(text: str) -> str:
    """``text`` with every run of whitespace (newlines included) made one space: an error is one stderr
    line even when a library's message (a YAML parser's, say) spans several."""
    return " ".join(text.split())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``graphbounce`` console script; returns the exit code (see the module docstring)."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
    except SystemExit:  # --help or --version printed (or a usage error on stderr): flush here, where a closed pipe is caught
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            return _stdout_gone()
        raise
    if extra:  # reported by the subcommand, so that the message names it and points at its --help
        _subcommands(parser)[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    module = importlib.import_module(f"graphbounce.commands.{args.command.replace('-', '_')}")
    try:
        code = int(module.run(args) or 0)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        return _stdout_gone()
    except GraphBounceError as exc:
        print(f"graphbounce {args.command}: error: {_one_line(str(exc))}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:  # a file that cannot be written or read: name it, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"graphbounce {args.command}: error: {_one_line(where + str(exc.strerror or exc))}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"graphbounce {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
