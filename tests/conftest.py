"""Shared fixtures: repository paths, the shared maps copied into ``maps/``, and the step map's
ambiguous-contact run (smoother and native-odometry tests), and a zoo run whose batch takes a
calibration restart."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.geometry import compose
from graphbounce.core.maps import from_array
from graphbounce.smoother.online import OnlineSmoother

REPO = Path(__file__).resolve().parents[1]
MAPS = REPO / "maps"
SHARED_MAPS = {
    "tb3_sandbox": MAPS / "tb3_sandbox" / "tb3_sandbox.yaml",
    "depot": MAPS / "depot" / "depot.yaml",
    "warehouse": MAPS / "warehouse" / "warehouse.yaml",
    "willow": MAPS / "willow" / "willow-2010-02-18-0.10.yaml",
    "stata_basement": MAPS / "stata_basement" / "stata_basement.yaml",
}


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_maps() -> dict[str, Path]:
    return SHARED_MAPS


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory) -> tuple[Path, Path]:
    """(map YAML, bag directory) of the paper-localization scenario, seed 0, simulated once per session."""
    from graphbounce.io.bags import write_run
    from graphbounce.sim import default_map_path, run_scenario

    bag = write_run(run_scenario("paper-localization", seed=0), tmp_path_factory.mktemp("paper_run") / "run")
    return default_map_path(), Path(bag)


@pytest.fixture(scope="session", autouse=True)
def _private_roadmap_cache(tmp_path_factory: pytest.TempPathFactory):
    """Every test session plans with its own roadmap disk cache (never the user's ~/.cache/graphbounce,
    where a roadmap built by older code could hide a regression). Tests that test the cache set their own."""
    import os

    old = os.environ.get("GRAPHBOUNCE_CACHE_DIR")
    os.environ["GRAPHBOUNCE_CACHE_DIR"] = str(tmp_path_factory.mktemp("roadmap-cache"))
    yield
    if old is None:
        os.environ.pop("GRAPHBOUNCE_CACHE_DIR", None)
    else:
        os.environ["GRAPHBOUNCE_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def random3_warehouse0():
    """(run, ESDF) of random-3 (omni, wheel heading, 500 Hz IMU, radius 0.35) on the warehouse, seed 0,
    the zoo's bump tour: the standstill gyro bias (+0.00026 +- 0.0005 rad/s, truth -0.0004: 1.3 sigma
    off) tips the batch solve into a minimum with the forward scale correction at +0.0004 (truth
    -0.0066), which a calibration restart leaves (the bias and speed tests)."""
    from dataclasses import replace

    from graphbounce.core.maps import load_map
    from graphbounce.sim import bundled_map_path
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    tour = TourConfig(bumps=6, close_passes=2, radius=5.0)  # scripts/eval_zoo.py's bump tour
    run = run_scenario("bump-tour", 0, map_path=bundled_map_path("warehouse"), robot=replace(random_robot(3), name="random-3"), tour=tour)
    return run, build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))


# --- the step map's ambiguous contact (shared by the smoother and native-odometry tests) ---------

def step_map():
    """6 x 4 m room with two +x-facing faces 0.5 m apart: an ambiguous first contact."""
    res = 0.05
    occ = np.zeros((80, 120), dtype=bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    occ[:32, :22] = True  # block A: right face at x = 1.1 for y < 1.6
    occ[48:, :32] = True  # block B: right face at x = 1.6 for y > 2.4
    return build_esdf(from_array(occ, res), robot_radius=0.2)


def ambiguous_run_of(cfg, odometry_factor="linear"):
    """Drive the step map: contact on block A's face (ambiguous with B), then the far wall."""
    esdf = step_map()
    true_start = np.array([2.3, 1.3, math.pi])
    believed = np.array([2.45, 2.3, math.pi])  # 1 m off in y, toward block B
    sm = OnlineSmoother(esdf, believed, np.diag([0.35**2, 0.6**2, 1e-4]), cfg, odometry_factor=odometry_factor)
    t = 0.0
    odom = np.zeros(3)
    x = true_start.copy()

    def drive(dist, speed=0.3, dt=0.05):
        nonlocal t, odom, x
        n = int(round(abs(dist) / (speed * dt)))
        step = np.array([math.copysign(speed * dt, dist), 0.0, 0.0])
        for _ in range(n):
            t += dt
            odom = compose(odom, step)
            x = compose(x, step)
            sm.add_odometry(t, odom, step / dt)

    sm.add_odometry(t, odom, np.zeros(3))
    drive(1.0)  # heading pi: to x = 1.3, block A's contact
    sm.add_contact(t, np.array([-1.0, 0.0]))  # outward normal +x in map = -x in body (heading pi)
    drive(-4.4)  # back up to the far wall (contact x = 5.7): normal -x in map = +x in body
    sm.add_contact(t, np.array([1.0, 0.0]))
    return sm


@pytest.fixture
def ambiguous_run():
    """:func:`ambiguous_run_of`: ``ambiguous_run(cfg, odometry_factor="linear")`` drives the step map
    and returns the online smoother (an ambiguous first contact that triggers a rescue)."""
    return ambiguous_run_of
