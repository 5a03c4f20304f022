"""Runs of other robots: the radius recorded in ``meta.json`` and topics named differently.

A run written by another generator (or robot) names its own robot radius in ``meta.json`` and may
call its topics ``/robot/odom`` or ``/imu/data``. Without ``--robot-radius`` / ``--params`` the
commands inflate the map by the recorded radius (and say so); a default topic the bag lacks is
replaced by the bag's only topic of that type (and a warning names both); an explicitly named
topic is never replaced.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graphbounce.core.maps import save_map
from graphbounce.errors import RunError
from graphbounce.io.bags import read_run, write_run
from graphbounce.testing.room import default_world

REPO = Path(__file__).resolve().parents[1]
RADIUS = 0.3


@pytest.fixture(scope="module")
def renamed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A synthetic-room run of a 0.3 m robot with renamed topics, and its map YAML."""
    d = tmp_path_factory.mktemp("contract")
    esdf, run = default_world(seed=1, robot_radius=RADIUS)
    assert run.meta["robot_radius"] == RADIUS
    map_yaml = save_map(esdf.map, d / "room.yaml")
    bag = write_run(run, d / "run", odom_topic="/robot/odom", imu_topic="/imu/data", initialpose_topic="/robot/initialpose",
                    ground_truth_topic="/robot/ground_truth")
    return bag, Path(map_yaml)


def cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "graphbounce", *argv], capture_output=True, text=True, cwd=REPO)


def test_default_topics_fall_back_to_the_only_topic_of_their_type(renamed: tuple[Path, Path]) -> None:
    bag, _ = renamed
    run = read_run(bag)
    subs = run.meta["read_report"]["topic_substitutions"]
    assert {k: v[0] for k, v in subs.items()} == {"/odom": "/robot/odom", "/imu": "/imu/data", "/initialpose": "/robot/initialpose",
                                                  "/ground_truth": "/robot/ground_truth"}
    assert len(run.odom.t) > 100 and len(run.imu.t) > 100 and run.initial_pose is not None and run.ground_truth is not None


def test_an_explicit_topic_is_never_replaced(renamed: tuple[Path, Path]) -> None:
    bag, _ = renamed
    with pytest.raises(RunError, match=r"no topic '/wheel_odom'.*/robot/odom \(nav_msgs/msg/Odometry"):
        read_run(bag, odom_topic="/wheel_odom")


def test_localize_uses_the_recorded_radius_and_says_so(renamed: tuple[Path, Path]) -> None:
    bag, map_yaml = renamed
    p = cli("localize", str(bag), "--map", str(map_yaml), "--method", "isam2", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["robot_radius"] == RADIUS and out["robot_radius_source"] == "meta.json"
    notes = [ln for ln in p.stderr.splitlines() if ln.startswith("graphbounce localize: note: robot radius 0.3 m from the run's meta.json")]
    assert len(notes) == 1, p.stderr
    warned = [ln for ln in p.stderr.splitlines() if "graphbounce localize: warning: no topic /odom; using /robot/odom" in ln]
    assert len(warned) == 1, p.stderr
    # the user's radius wins, and is reported as theirs
    q = cli("localize", str(bag), "--map", str(map_yaml), "--method", "odom", "--robot-radius", "0.2", "--json")
    assert q.returncode == 0, q.stderr
    assert json.loads(q.stdout)["robot_radius"] == 0.2 and json.loads(q.stdout)["robot_radius_source"] == "--robot-radius / --params"
    assert "note: robot radius" not in q.stderr


def test_batch_rows_carry_the_radius_and_its_source(renamed: tuple[Path, Path], tmp_path: Path) -> None:
    from graphbounce.runner import RunJob, localize_run_job

    bag, map_yaml = renamed
    row = localize_run_job(RunJob(name="r", run=str(bag), map=str(map_yaml), method="odom", out_dir=str(tmp_path)))
    assert row["robot_radius"] == RADIUS and row["robot_radius_source"] == "meta.json"
    assert any(w.startswith("no topic /odom; using /robot/odom") for w in row["warnings"])
    row = localize_run_job(RunJob(name="r2", run=str(bag), map=str(map_yaml), method="odom", out_dir=str(tmp_path), robot_radius=0.25))
    assert row["robot_radius"] == 0.25 and row["robot_radius_source"] == "--robot-radius / --params"
