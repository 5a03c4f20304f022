"""The navigation Monte Carlo's jobs: one :class:`~graphbounce.reproduce.navigation.NavJob` per map, seed and method.

Used by ``scripts/evaluate_navigation.py`` and the tests; maps are given by path (map frame, m, as map_server YAML).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

from graphbounce.reproduce.navigation import NavJob, zoo_robot


def nav_jobs(maps: Mapping[str, str | Path], seeds: int, threshold: float, methods: Sequence[str], params: str | None = None,
             overrides: Sequence[str] = (), goal_tolerance: float = 0.3,
             far: Mapping[str, tuple[str | Path, Sequence[float], Sequence[float]]] | None = None, robot: str | None = None,
             first_seed: int = 0) -> list[NavJob]:
    """One :class:`NavJob` per (map, seed, method) with random start/goal pairs, plus one per (far query, seed, method).

    Args:
        maps: map name -> map YAML path.
        seeds: seeds ``first_seed .. first_seed + seeds - 1``.
        threshold: the planner's uncertainty threshold (m).
        methods: ``bounce``, ``shortest-passive``, ``shortest-odom``.
        params, overrides: a params profile and ``--set`` style overrides.
        goal_tolerance: success radius around the goal (m), judged on the true position.
        far: name -> (map YAML, start (x, y), goal (x, y)) of fixed queries (map frame, m).
        robot: a zoo robot (``create3``, ``random-3``, ...) simulated; without ``params`` the loop and the planner
            take its radius and drive.
    """
    from graphbounce.params import Profile, apply_overrides, load_profile

    if robot is not None and params is None:
        model = zoo_robot(robot)
        overrides = [f"robot.radius={model.radius}", f"robot.drive={model.drive}", *overrides]
    profile = apply_overrides(load_profile(params) if params else Profile(), list(overrides)) if (params or overrides) else None
    radius = None if profile is not None else 0.2  # a profile brings its robot radius
    seed_range = range(first_seed, first_seed + seeds)
    jobs = [NavJob(str(path), name, s, meth, threshold=threshold, robot_radius=radius, profile=profile,
                   goal_tolerance=goal_tolerance, robot=robot)
            for name, path in maps.items() for s in seed_range for meth in methods]
    for name, (path, a, b) in (far or {}).items():
        jobs += [NavJob(str(path), name, s, meth, threshold=threshold, robot_radius=radius, profile=profile,
                        goal_tolerance=goal_tolerance, start=tuple(a), goal=tuple(b), robot=robot)
                 for s in seed_range for meth in methods]
    return jobs
