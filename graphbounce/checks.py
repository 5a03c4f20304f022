"""Sanity checks of a run against its map that explain large errors before they happen.

Each function returns the problems it finds as one-line messages (no printing): the commands print
them as warnings, the batch runner stores them per run. Poses are in the ``map`` frame (m, m, rad).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.maps import OccupancyMap, load_map
from graphbounce.run import Run

DEGREES_LOOKING_YAW = 2.0 * math.pi  # rad: a larger |yaw| was most likely given in degrees


def map_name(esdf: ESDF) -> str:
    """The map's file name (or "the map") for messages."""
    return Path(str(esdf.map.source)).name if esdf.map.source else "the map"


def on_map(esdf: ESDF, x: float, y: float) -> bool:
    """Whether the map-frame point (m) lies on the map's grid (beyond it the ESDF is extrapolated)."""
    u, v = (float(c) for c in esdf.map.world_to_grid(np.array([x, y])))
    return 0.0 <= u <= esdf.map.width and 0.0 <= v <= esdf.map.height


def yaw_in_degrees(what: str, yaw: float) -> str | None:
    """A message when ``|yaw|`` (rad) exceeds 2 pi, i.e. the value looks like degrees; else None."""
    if abs(yaw) <= DEGREES_LOOKING_YAW:
        return None
    return (f"{what} yaw {yaw:g} rad is beyond +-2 pi; yaw is in radians "
            f"(did you mean {math.radians(yaw):.4f} rad = {yaw:g} degrees?)")


def start_pose_problems(esdf: ESDF, run: Run) -> list[str]:
    """The run's start pose outside the map, inside an obstacle (ESDF < 0), or with a yaw that looks like degrees."""
    if run.initial_pose is None:
        return []
    x, y, yaw = (float(v) for v in run.initial_pose)
    out = [m for m in (yaw_in_degrees("start pose", yaw),) if m]
    if not on_map(esdf, x, y):
        out.append(f"start pose ({x:g}, {y:g}) is outside the map {map_name(esdf)}; expect large errors")
    else:
        d = float(esdf.value(np.array([x, y])))
        if d < 0.0:
            out.append(f"start pose ({x:g}, {y:g}) is inside an obstacle of {map_name(esdf)} "
                       f"(ESDF {d:.3f} m for robot radius {esdf.robot_radius:g} m); expect large errors")
    return out


def same_map(a: OccupancyMap, b: OccupancyMap) -> bool:
    """Whether two occupancy maps have the same grid, resolution and origin."""
    return (a.grid.shape == b.grid.shape and bool(np.array_equal(a.grid, b.grid)) and a.resolution == b.resolution
            and bool(np.allclose(a.origin, b.origin)))


def map_mismatch(map_path: str | Path, occ: OccupancyMap, run: Run) -> str | None:
    """A message when ``map_path`` is not the map named in the run's ``meta.json`` (simulated runs record theirs).

    Another path to an identical map (same grid, resolution, origin) is fine; a recorded map that does
    not exist on this machine is compared by file name only.
    """
    recorded = run.meta.get("map") if isinstance(run.meta, dict) else None
    if not recorded:
        return None
    rec_path = Path(str(recorded))
    if Path(map_path).resolve() == rec_path.resolve():
        return None
    if rec_path.is_file():
        if same_map(occ, load_map(rec_path)):
            return None
    elif rec_path.name == Path(map_path).name:
        return None
    return f"--map {map_path} differs from the map the run was recorded on ({recorded}, from its meta.json); expect large errors"


def initial_pose_override(initial_pose: Sequence[float] | None, initialpose_topic: str, run: Run) -> str | None:
    """A message when an explicit start pose replaced the one the bag has on ``initialpose_topic`` (the explicit one wins)."""
    if initial_pose is None:
        return None
    topics = run.meta.get("read_report", {}).get("topics", {}) if isinstance(run.meta, dict) else {}
    if topics.get(initialpose_topic, {}).get("count", 0) == 0:
        return None
    x, y, yaw = (float(v) for v in initial_pose)
    return f"--initial-pose {x:g} {y:g} {yaw:g} overrides the bag's {initialpose_topic}"


def run_problems(map_path: str | Path, esdf: ESDF, run: Run, initial_pose: Sequence[float] | None = None,
                 initialpose_topic: str = "/initialpose") -> list[str]:
    """Every check above for a run read with ``initial_pose`` / ``initialpose_topic``, localized on ``map_path``."""
    out = topic_substitutions(run)
    out += [m for m in (initial_pose_override(initial_pose, initialpose_topic, run), map_mismatch(map_path, esdf.map, run)) if m]
    return out + start_pose_problems(esdf, run)


def recorded_robot_radius(run: Run) -> float | None:
    """The robot radius (m) the run's ``meta.json`` records (simulated runs and the run contract), or None."""
    meta = run.meta if isinstance(run.meta, dict) else {}
    r = meta.get("robot_radius")
    try:
        r = float(r)
    except (TypeError, ValueError):
        return None
    return r if math.isfinite(r) and r > 0 else None


#: where :func:`robot_radius_for` took the radius from
RADIUS_FROM_USER, RADIUS_FROM_RUN, RADIUS_DEFAULT = "--robot-radius / --params", "meta.json", "default profile"


def robot_radius_for(run: Run, given: float | None, default: float) -> tuple[float, str]:
    """The radius (m) to inflate the map by for ``run``, and where it came from.

    ``given`` (the user's, None when they named none) wins; else the radius the run's ``meta.json``
    records; else ``default`` (the default profile's).
    """
    if given is not None:
        return float(given), RADIUS_FROM_USER
    recorded = recorded_robot_radius(run)
    if recorded is not None:
        return recorded, RADIUS_FROM_RUN
    return float(default), RADIUS_DEFAULT


def topic_substitutions(run: Run) -> list[str]:
    """One message per default topic the bag lacked and that was replaced by the bag's only topic of its type."""
    subs = run.meta.get("read_report", {}).get("topic_substitutions", {}) if isinstance(run.meta, dict) else {}
    return [f"no topic {want}; using {got}, the bag's only {kind} topic (name it with --{opt} or the profile's topics section)"
            for want, (got, kind, opt) in subs.items()]
