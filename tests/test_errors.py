"""The CLI's error contract: one line on stderr, exit 1, no traceback; exit 3 when a goal is not met; one-line warnings."""

from __future__ import annotations

import json
import math
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graphbounce.cli import _one_line, _subcommands, build_parser, main
from graphbounce.core.maps import OccupancyMap, save_map
from graphbounce.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
TB3 = REPO / "maps" / "tb3_sandbox" / "tb3_sandbox.yaml"
ROOM = REPO / "graphbounce" / "data" / "maps" / "paper_room.yaml"


def cli(*argv: str) -> subprocess.CompletedProcess:
    """``python -m graphbounce ARGV`` in a subprocess (the real exit code and stderr)."""
    return subprocess.run([sys.executable, "-m", "graphbounce", *argv], capture_output=True, text=True, cwd=REPO)


def one_error_line(err: str, command: str) -> str:
    """The single stderr line of a failed command (asserts there is exactly one, and no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"graphbounce {command}: error: "), lines[0]
    return lines[0]


def warnings_of(err: str, command: str) -> list[str]:
    """The ``graphbounce CMD: warning:`` lines of stderr."""
    return [ln for ln in err.splitlines() if ln.startswith(f"graphbounce {command}: warning: ")]


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    """``main(argv)`` in-process; argparse's exits are caught; returns (code, stdout, stderr)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = int(exc.code)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def two_rooms(tmp_path_factory) -> Path:
    """A 6 x 3 m map split by a wall into two closed rooms (no path from one to the other)."""
    grid = np.zeros((60, 120), dtype=np.int8)
    grid[[0, -1], :] = 100
    grid[:, [0, 60, -1]] = 100
    return Path(save_map(OccupancyMap(grid=grid, resolution=0.05, origin=(0.0, 0.0, 0.0)), tmp_path_factory.mktemp("two") / "two.yaml"))


# --- usage errors ---------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, needle", [
    (["plan", "--map", str(ROOM)], "the following arguments are required: --start, --goal, --threshold"),
    (["localize"], "the following arguments are required: RUN, --map"),
    (["map-info", str(TB3), "--no-such-option"], "unrecognized arguments: --no-such-option"),
    (["localize", "r", "--map", str(ROOM), "--method", "kalman"], "argument --method: invalid choice: 'kalman'"),
    (["simulate", "--out", "x", "--seed", "-1"], "argument --seed: expected a non-negative integer, got -1"),
    (["localize", "r", "--map", str(ROOM), "--method", "pf", "--seed", "-3"], "argument --seed: expected a non-negative integer, got -3"),
    (["navigate", "--map", str(ROOM), "--start", "1", "1", "0", "--goal", "2", "2", "--seed", "-1"], "expected a non-negative integer"),
    (["localize", "r", "--map", str(ROOM), "--particles", "0"], "argument --particles: expected a positive integer, got 0"),
])
def test_usage_errors_exit_1_in_one_line(capsys, argv: list[str], needle: str) -> None:
    code, out, err = run_main(capsys, *argv)
    assert code == 1 and out == ""
    line = one_error_line(err, argv[0])
    assert needle in line and line.endswith(f"(see graphbounce {argv[0]} --help)")


def test_usage_error_exit_code_of_the_real_process() -> None:
    proc = cli("simulate", "--seed", "-1", "--out", "x")
    assert proc.returncode == 1
    assert "non-negative integer" in one_error_line(proc.stderr, "simulate")
    proc = cli()
    assert proc.returncode == 1 and "required: COMMAND" in proc.stderr and proc.stderr.count("\n") == 1


def test_every_option_has_help_with_its_default() -> None:
    commands = _subcommands(build_parser())
    assert set(commands) >= {"map-info", "simulate", "localize", "evaluate", "batch", "plan", "navigate", "demo", "view"}
    for name, p in commands.items():
        text = " ".join(p.format_help().split())
        for a in p._actions:
            if a.dest == "help":
                continue
            assert a.help and len(a.help) > 8, (name, a.dest)
            has_default = a.default is not None and a.default is not False and a.default != [] and not a.required
            if has_default:
                assert "default" in a.help or f"(default: {a.default})" in text, (name, a.dest)
        assert "(default: 0)" in text or "--seed" not in text, name  # seeds show their default
    localize = commands["localize"].format_help()
    assert "(default: batch)" in localize  # the README calls --method optional; it is
    assert "nav.threshold, 0.25)" in " ".join(commands["navigate"].format_help().split())
    assert "m, m, rad" in localize  # --initial-pose units
    assert "(default: [])" not in localize  # a repeatable option that starts empty shows no default


# --- outputs ----------------------------------------------------------------------------------------

def test_out_under_a_file_or_unwritable(paper_run, tmp_path, capsys) -> None:
    yaml, bag = paper_run
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, _, err = run_main(capsys, "plan", "--map", str(yaml), "--start", "2", "2", "--goal", "5", "5", "--threshold", "0.3",
                            "--out", str(blocker / "plan.json"))
    assert code == 1 and "a_file is a file, not a directory" in one_error_line(err, "plan")
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--out", str(blocker / "sub" / "e.tum"))
    assert code == 1 and "is a file, not a directory" in one_error_line(err, "localize")
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--out", str(tmp_path))
    assert code == 1 and "is a directory; expected a file name" in one_error_line(err, "localize")
    code, _, err = run_main(capsys, "batch", str(bag), "--map", str(yaml), "--out", str(blocker), "--workers", "0")
    assert code == 1 and "is a file; expected a directory" in one_error_line(err, "batch")
    if Path("/proc/self").is_dir():  # a directory where no file can be created (even as root)
        code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--out", "/proc/est.tum")
        assert code == 1 and "cannot create files in /proc" in one_error_line(err, "localize")
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--rrd", str(tmp_path / "x.txt"))
    assert code == 1 and "expected a file name ending in .rrd" in one_error_line(err, "localize")
    assert not list(tmp_path.glob("*.tum")) and not list(tmp_path.glob("x.*"))


# --- invalid input files ------------------------------------------------------------------------------

@pytest.mark.parametrize("text, line, problem", [
    ("image: a.pgm\nresolution: [0.05\norigin: [0, 0, 0]\n", 3, "expected ',' or ']'"),
    ("image: a.pgm\n\tresolution: 0.05\n", 2, "cannot start any token"),
])
def test_invalid_map_yaml_is_one_line_with_file_and_line(tmp_path, capsys, text: str, line: int, problem: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    code, _, err = run_main(capsys, "map-info", str(bad))
    msg = one_error_line(err, "map-info")
    assert code == 1 and f"{bad}:{line}: not valid YAML" in msg and problem in msg


# --- goals not met: exit 3 with the reason -------------------------------------------------------------

def test_plan_exit_3_when_no_path(capsys) -> None:
    code, out, _ = run_main(capsys, "plan", "--map", str(ROOM), "--start", "2", "2", "--goal", "5", "5", "--threshold", "0.001")
    assert code == 3
    assert "no path      threshold_infeasible" in out
    code, out, _ = run_main(capsys, "plan", "--map", str(ROOM), "--start", "2", "2", "--goal", "5", "5", "--threshold", "0.001", "--json")
    res = json.loads(out)
    assert code == 3 and res["found"] is False and res["reason"] == "threshold_infeasible"
    code, out, _ = run_main(capsys, "plan", "--map", str(ROOM), "--start", "2", "2", "--goal", "5", "5", "--threshold", "0.3", "--json")
    assert code == 0 and json.loads(out)["found"] is True


def test_navigate_exit_3_when_the_goal_is_not_reached(two_rooms, capsys) -> None:
    code, out, err = run_main(capsys, "navigate", "--map", str(two_rooms), "--start", "1", "1.5", "0", "--goal", "5", "1.5")
    assert code == 3
    assert err == "navigating (1.00, 1.50, 0.000) -> (5.00, 1.50) with the bounce planner and fixed-lag ...\n"  # no np.float64 repr
    assert "reached        False" in out
    assert "not reached    no plan: unreachable" in out and "true final error 4.000 m" in out
    code, out, _ = run_main(capsys, "navigate", "--map", str(two_rooms), "--start", "1", "1.5", "0", "--goal", "5", "1.5", "--json")
    res = json.loads(out)
    assert code == 3 and res["reached"] is False and res["not_reached_reason"].startswith("no plan: unreachable")


@pytest.mark.parametrize("argv, option", [
    (["plan", "--start", "2", "2", "--goal", "50", "50", "--threshold", "0.3"], "--goal 50 50"),
    (["plan", "--start", "-3", "2", "--goal", "5", "5", "--threshold", "0.3"], "--start -3 2"),
    (["navigate", "--start", "2", "2", "0", "--goal", "17.7", "5"], "--goal 17.7 5"),
])
def test_start_or_goal_outside_the_map(capsys, argv: list[str], option: str) -> None:
    code, _, err = run_main(capsys, *argv[:1], "--map", str(ROOM), *argv[1:])
    msg = one_error_line(err, argv[0])
    assert code == 1
    assert f"{option}: outside the map paper_room.yaml (x [0.00, 17.60] m, y [0.00, 12.40] m)" in msg
    assert "inf" not in msg


def test_navigate_start_in_a_wall(capsys) -> None:
    code, _, err = run_main(capsys, "navigate", "--map", str(ROOM), "--start", "0.1", "0.1", "0", "--goal", "5", "5")
    msg = one_error_line(err, "navigate")
    assert code == 1
    assert "--start 0.1 0.1: inside an obstacle of paper_room.yaml (ESDF -0.2" in msg and "robot radius 0.2 m" in msg
    assert "np.float64" not in msg and "array(" not in msg


# --- rerun viewer ----------------------------------------------------------------------------------------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_connect_without_a_viewer(tmp_path, capsys) -> None:
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    plan = ["plan", "--map", str(ROOM), "--start", "15.5", "2", "--goal", "2", "10.5", "--threshold", "0.3"]
    code, out, err = run_main(capsys, *plan, "--connect", "--url", url)
    msg = one_error_line(err, "plan")
    assert code == 1 and out == ""
    assert f"--connect: no rerun viewer listening at {url}" in msg
    rrd = tmp_path / "plan.rrd"
    code, out, err = run_main(capsys, *plan, "--connect", "--url", url, "--rrd", str(rrd))
    assert code == 0
    assert warnings_of(err, "plan") == [next(ln for ln in err.splitlines() if "warning" in ln)]
    assert f"no rerun viewer listening at {url}" in err and f"writing {rrd} only" in err
    progress = re.compile(r"graphbounce (roadmap|plan): (?!warning: ).* \([0-9.]+ s\)$")  # planner.cache.Progress
    others = [ln for ln in err.splitlines()[1:] if not progress.match(ln)]
    assert others == []  # nothing else on stderr (no rerun WARN lines; the planner's progress lines appear under load)
    assert rrd.is_file() and rrd.stat().st_size > 1000


def test_viewer_probe_sees_a_listening_port() -> None:
    from graphbounce.commands.common import viewer_unreachable

    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        port = srv.getsockname()[1]
        assert viewer_unreachable(f"rerun+http://127.0.0.1:{port}/proxy") is None
    assert "no rerun viewer listening" in viewer_unreachable(f"rerun+http://127.0.0.1:{free_port()}/proxy")
    assert "expected rerun+http://HOST:PORT/proxy" in viewer_unreachable("rerun+http://nohostport")


# --- localize: --initial-pose precedence and warnings ---------------------------------------------------------

def test_initial_pose_overrides_the_bag_and_says_so(paper_run, tmp_path, capsys) -> None:
    from graphbounce.io.tum import read_tum

    yaml, bag = paper_run
    tum = tmp_path / "odom.tum"
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--initial-pose", "2", "1.5", "0.5",
                            "--out", str(tum))
    assert code == 0
    assert warnings_of(err, "localize") == ["graphbounce localize: warning: --initial-pose 2 1.5 0.5 overrides the bag's /initialpose"]
    first = read_tum(tum).pose[0]
    np.testing.assert_allclose(first, [2.0, 1.5, 0.5], atol=1e-6)  # the command-line value won
    helps = {a.dest: a.help for a in _subcommands(build_parser())["localize"]._actions}
    assert "overrides the bag's /initialpose when both exist (with a warning)" in " ".join(helps["initial_pose"].split())
    # without the option, no warning and the bag's start (1.5, 1.5, 0) is used
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--out", str(tum))
    assert code == 0 and warnings_of(err, "localize") == []
    np.testing.assert_allclose(read_tum(tum).pose[0], [1.5, 1.5, 0.0], atol=1e-6)


def test_localize_warns_about_degrees_walls_and_another_map(paper_run, tmp_path, capsys) -> None:
    yaml, bag = paper_run
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(yaml), "--method", "odom", "--initial-pose", "0.1", "0.1", "90")
    w = warnings_of(err, "localize")
    assert code == 0 and len(w) == 3, err
    assert "overrides the bag's /initialpose" in w[0]
    assert "yaw 90 rad is beyond +-2 pi" in w[1] and f"{math.radians(90):.4f} rad" in w[1]
    assert "start pose (0.1, 0.1) is inside an obstacle of paper_room.yaml" in w[2]
    # another map than meta.json's: warned; the same map under another path: not
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(TB3), "--method", "odom")
    w = warnings_of(err, "localize")
    assert code == 0 and any(f"--map {TB3} differs from the map the run was recorded on" in x for x in w), err
    copy_dir = tmp_path / "copy"
    copy_dir.mkdir()
    for f in yaml.parent.glob("paper_room.*"):
        (copy_dir / f.name).write_bytes(f.read_bytes())
    code, _, err = run_main(capsys, "localize", str(bag), "--map", str(copy_dir / yaml.name), "--method", "odom")
    assert code == 0 and warnings_of(err, "localize") == []


def test_navigate_warns_about_a_yaw_in_degrees(two_rooms, capsys) -> None:
    code, _, err = run_main(capsys, "navigate", "--map", str(two_rooms), "--start", "1", "1.5", "180", "--goal", "5", "1.5", "--json")
    assert code == 3
    assert warnings_of(err, "navigate") == ["graphbounce navigate: warning: --start yaw 180 rad is beyond +-2 pi; yaw is in radians "
                                            f"(did you mean {math.radians(180):.4f} rad = 180 degrees?)"]


# --- simulate: the scenario follows the map ---------------------------------------------------------------

def test_simulate_with_a_map_generates_a_tour_on_it(two_rooms, tmp_path, capsys) -> None:
    code, _, err = run_main(capsys, "simulate", "--map", str(two_rooms), "--scenario", "paper-localization", "--out", str(tmp_path / "x"))
    msg = one_error_line(err, "simulate")
    assert code == 1 and "scenario paper-localization replays a tour scripted for the bundled room" in msg and "--scenario bump-tour" in msg
    assert not (tmp_path / "x").exists()
    code, out, err = run_main(capsys, "simulate", "--map", str(two_rooms), "--out", str(tmp_path / "run"), "--json")
    res = json.loads(out)
    assert code == 0 and res["scenario"] == "bump-tour" and res["map"] == str(two_rooms.resolve())
    assert res["contacts"] > 0


# --- view --time outside the recording -----------------------------------------------------------------------

def test_view_time_outside_the_recording(tmp_path, capsys) -> None:
    import rerun as rr

    from graphbounce.commands.view import warn_time_outside
    from graphbounce.viz.rerun_log import TIMELINE, rrd_time_range

    rrd = tmp_path / "tiny.rrd"
    rec = rr.RecordingStream("graphbounce-test", recording_id="tiny")
    rec.save(str(rrd))
    for t in (100.0, 101.5, 103.0):
        rec.set_time(TIMELINE, timestamp=t)
        rec.log("p", rr.Points2D([[0.0, 0.0]]))
    rec.flush()
    rec.disconnect()
    assert rrd_time_range(rrd) == pytest.approx((100.0, 103.0))
    assert rrd_time_range(rrd, "other") is None
    for inside in ("101", "+2.5", "+0"):
        warn_time_outside(rrd, inside)
        assert capsys.readouterr().err == ""
    for outside in ("99", "+4", "1700000000"):
        warn_time_outside(rrd, outside)
        w = warnings_of(capsys.readouterr().err, "view")
        assert len(w) == 1 and f"--time {outside} is outside the recording (100.000 .. 103.000 s, i.e. +0 .. +3.000)" in w[0]
    code, _, err = run_main(capsys, "view", str(rrd), "--time", "x5", "--screenshot", str(tmp_path / "s.png"))
    assert code == 1 and "--time must be a number of seconds T or +S, got 'x5'" in one_error_line(err, "view")


# --- a closed stdout ---------------------------------------------------------------------------------------

def test_batch_json_into_a_closed_pipe(paper_run, tmp_path) -> None:
    """``graphbounce batch --json | head -0``: no BrokenPipeError traceback, exit 1."""
    yaml, bag = paper_run
    proc = subprocess.Popen([sys.executable, "-m", "graphbounce", "batch", str(bag), "--map", str(yaml), "--method", "odom",
                             "--out", str(tmp_path / "out"), "--workers", "0", "--no-progress", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    proc.stdout.close()  # the reader is gone before anything is written
    err = proc.stderr.read().decode()
    code = proc.wait()
    assert code == 1
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err, err
    assert (tmp_path / "out" / "summary.json").is_file()  # the work itself was done


def test_batch_warns_per_run(paper_run, tmp_path, capsys) -> None:
    yaml, bag = paper_run
    code, out, err = run_main(capsys, "batch", str(bag), "--map", str(TB3), "--method", "odom", "--out", str(tmp_path / "out"),
                              "--workers", "0", "--no-progress", "--initial-pose", "-0.7", "-1.9", "0", "--json")
    assert code == 0, err
    w = warnings_of(err, "batch")
    assert w[0] == "graphbounce batch: warning: run: --initial-pose -0.7 -1.9 0 overrides the bag's /initialpose"
    assert w[1].startswith(f"graphbounce batch: warning: run: --map {TB3} differs from the map the run was recorded on")
    assert len(w) == 2  # (-0.7, -1.9) is free space in tb3_sandbox
    row = json.loads(out)["rows"][0]
    assert row["warnings"] == [x.removeprefix("graphbounce batch: warning: run: ") for x in w]


# --- found by trying each command as a new user would -----------------------------------------------
# One stderr line, exit 1, before any work: a bag whose metadata.yaml is not YAML (the parser's message
# spans lines), --out under a file or where nothing can be created (simulate, demo), --max-dt <= 0.

def test_bag_metadata_that_is_not_yaml(tmp_path, capsys) -> None:
    bag = tmp_path / "run"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [5\n")
    (bag / "run.mcap").write_bytes(b"")
    code, out, err = run_main(capsys, "localize", str(bag), "--map", str(ROOM), "--method", "odom")
    assert code == 1 and out == ""
    line = one_error_line(err, "localize")
    assert "metadata.yaml" in line and "line 2" in line


def test_one_line_joins_a_multi_line_message() -> None:
    assert _one_line("while parsing\n  in <string>, line 2\n   ^\nexpected ','") == "while parsing in <string>, line 2 ^ expected ','"
    assert _one_line(str(ConfigError("a\tb\n\nc"))) == "a b c"


@pytest.mark.parametrize("command", ["simulate", "demo"])
def test_out_under_a_file(tmp_path, capsys, command: str) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, out, err = run_main(capsys, command, "--out", str(blocker / "run"))
    assert code == 1
    line = one_error_line(err, command)
    assert line.endswith(f"--out {blocker / 'run'}: {blocker} is a file, not a directory")
    assert not (tmp_path / "file" / "run").exists()


@pytest.mark.parametrize("command", ["simulate", "demo"])
def test_out_where_no_file_can_be_created(capsys, command: str) -> None:
    code, out, err = run_main(capsys, command, "--out", "/proc/graphbounce-out")
    assert code == 1
    assert "--out /proc/graphbounce-out: cannot create files in /proc" in one_error_line(err, command)


def test_demo_out_is_a_file(tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_main(capsys, "demo", "--out", str(blocker))
    assert code == 1 and one_error_line(err, "demo").endswith(f"--out {blocker}: is a file; expected a directory")


@pytest.mark.parametrize("argv", [
    ["evaluate", "a.tum", "b.tum", "--max-dt", "-1"],
    ["localize", "r", "--map", str(ROOM), "--max-dt", "0"],
    ["evaluate", "a.tum", "b.tum", "--max-dt", "nan"],
])
def test_max_dt_must_be_positive(capsys, argv: list[str]) -> None:
    code, out, err = run_main(capsys, *argv)
    assert code == 1 and out == ""
    line = one_error_line(err, argv[0])
    assert "argument --max-dt: expected a positive number, got" in line and line.endswith(f"(see graphbounce {argv[0]} --help)")


def test_batch_exit_1_when_a_run_fails(paper_run, tmp_path, capsys) -> None:
    """One good run and one unreadable: the good one is localized and written, the command exits 1 with one error line."""
    yaml, bag = paper_run
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [5\n")
    code, out, err = run_main(capsys, "batch", str(bag), str(broken), "--map", str(yaml), "--method", "odom",
                              "--out", str(tmp_path / "out"), "--workers", "0", "--no-progress")
    assert code == 1
    assert one_error_line(err, "batch") == f"graphbounce batch: error: 1 of 2 runs failed (each run's error: {tmp_path / 'out' / 'summary.csv'})"
    assert "1 of 2 runs ok" in out and (tmp_path / "out" / f"{bag.name}.tum").is_file()


# --- session 6 re-audit: found by trying each command again --------------------------------------------

def test_localize_start_unknown_refuses_an_explicit_method(capsys) -> None:
    """``--start unknown`` runs the global particle filter whatever ``--method`` says: a typed ``--method`` is an
    error (it was silently ignored), the default is not."""
    code, out, err = run_main(capsys, "localize", "r", "--map", str(ROOM), "--start", "unknown", "--method", "odom")
    assert code == 1 and out == ""
    assert one_error_line(err, "localize").startswith("graphbounce localize: error: --method odom: not used with --start unknown")
    code, _, err = run_main(capsys, "localize", "r", "--map", str(ROOM), "--start", "unknown")  # no --method: on to the run
    assert code == 1 and one_error_line(err, "localize") == (
        "graphbounce localize: error: r: run not found (expected a ROS 2 bag directory, a .mcap file or a ROS 1 .bag)")
    args = build_parser().parse_args(["localize", "r", "--map", "m.yaml"])
    assert args.method == "batch" and args.method_given is False
    args = build_parser().parse_args(["localize", "r", "--map", "m.yaml", "--method", "batch"])
    assert args.method == "batch" and args.method_given is True


def test_cli_method_list_is_the_registry() -> None:
    """cli.py keeps its own copy of the method names (importing the registry would load scipy for ``--help``)."""
    from graphbounce import cli, methods

    assert tuple(cli.METHODS) == methods.METHODS


def test_simulate_broken_map_is_one_line_before_any_note(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: x.pgm\nresolution: [0.05\n")
    code, out, err = run_main(capsys, "simulate", "--map", str(bad), "--out", str(tmp_path / "run"))
    assert code == 1 and out == ""
    assert f"{bad}:3: not valid YAML" in one_error_line(err, "simulate")  # the bump-tour note is not printed first


def test_evaluate_a_directory_says_so(tmp_path, capsys) -> None:
    (tmp_path / "ref.tum").write_text("0 0 0 0 0 0 0 1\n")
    code, _, err = run_main(capsys, "evaluate", str(tmp_path), str(tmp_path / "ref.tum"))
    assert code == 1 and one_error_line(err, "evaluate") == f"graphbounce evaluate: error: {tmp_path}: a directory, not a TUM file"


def test_view_checks_its_options_before_the_viewer(tmp_path, capsys) -> None:
    """A static recording (a plan's) has no time line: ``--time`` is one error line (was a warning, then the viewer's
    error); an unwritable ``--screenshot`` and a port out of range fail before any viewer starts."""
    import rerun as rr

    rrd = tmp_path / "static.rrd"
    rec = rr.RecordingStream("graphbounce-test", recording_id="static")
    rec.save(str(rrd))
    rec.log("p", rr.Points2D([[0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    png = str(tmp_path / "s.png")
    for argv, message in [
        (["--time", "5", "--screenshot", png], f"--time 5: {rrd} has no 'time' time line (nothing in it is logged over time); drop --time"),
        (["--screenshot", "/proc/s.png"], "--screenshot /proc/s.png: cannot create files in /proc"),
        (["--screenshot", str(tmp_path / "s.jpg")], "expected a file name ending in .png"),
        (["--web", "--web-port", "-1"], "argument --web-port: expected a TCP port 1..65535, got '-1'"),
        (["--web", "--web-port", "70000"], "argument --web-port: expected a TCP port 1..65535, got '70000'"),
    ]:
        code, out, err = run_main(capsys, "view", str(rrd), *argv)
        assert code == 1 and out == "", argv
        assert message in one_error_line(err, "view"), argv
    assert not (tmp_path / "s.png").exists()


@pytest.mark.parametrize("argv", [["--help"], ["localize", "--help"], ["--version"], ["params", "--json"]])
@pytest.mark.parametrize("buffered", [True, False])
def test_help_and_small_outputs_into_a_closed_pipe(argv: list[str], buffered: bool) -> None:
    """``graphbounce --help | head -0``: with Python's usual block-buffered stdout the help waited in the buffer
    and the interpreter's last flush printed "Exception ignored ... BrokenPipeError" and exited 120; now nothing
    is printed on stderr. Exit 1 as for every command whose stdout is gone, except where argparse itself writes
    unbuffered (PYTHONUNBUFFERED) and swallows the error: then 0 (argparse's choice, nothing lost but the text)."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"} | ({} if buffered else {"PYTHONUNBUFFERED": "1"})
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the command starts (no race with the pipe's buffer)
    try:
        proc = subprocess.run([sys.executable, "-m", "graphbounce", *argv], stdout=write_end, stderr=subprocess.PIPE, cwd=REPO, env=env)
    finally:
        os.close(write_end)
    assert proc.stderr.decode() == ""
    assert proc.returncode == (1 if buffered or argv[0] == "params" else 0)


@pytest.mark.parametrize("argv, needle", [
    (["play", "r", "--rate", "0"], "argument --rate: expected a positive number, got 0"),
    (["play", "r", "--wait", "-1"], "argument --wait: expected a non-negative number, got -1"),
    (["play", "r", "--domain", "-2"], "argument --domain: expected a non-negative integer, got -2"),
    (["live", "--map", str(ROOM), "--duration", "-1"], "argument --duration: expected a non-negative number, got -1"),
    (["live", "--map", str(ROOM), "--pose-rate", "nan"], "argument --pose-rate: expected a non-negative number, got nan"),
    (["live", "--map", str(ROOM), "--queue-size", "0"], "argument --queue-size: expected a positive integer, got 0"),
])
def test_live_and_play_numbers_are_checked_before_any_session(capsys, argv: list[str], needle: str) -> None:
    """A bad number is a usage error at once (no 2 s wait for a Zenoh peer first)."""
    code, out, err = run_main(capsys, *argv)
    assert code == 1 and out == ""
    assert needle in one_error_line(err, argv[0])


def test_live_out_is_checked_before_waiting_for_data(capsys) -> None:
    """``live --out`` somewhere no file can be created fails before the session, not 'not written' at exit 0."""
    code, out, err = run_main(capsys, "live", "--map", str(ROOM), "--out", "/proc/graphbounce-x.tum", "--duration", "0.1")
    assert code == 1 and out == ""
    assert "--out /proc/graphbounce-x.tum: cannot create files in /proc" in one_error_line(err, "live")


def test_play_help_has_a_description() -> None:
    play = _subcommands(build_parser())["play"]
    assert "without a robot" in (play.description or "")
