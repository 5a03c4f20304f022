"""Named simulation scenarios: scripted teleoperated tours on the simulator, returned as a :class:`Run`.

* ``paper-localization``: replica of the paper's Sec. V-C on our 17.6 x 12.4 m room (the bundled
  default map): a tour of about 47.8 m in about 108 s with 7 contacts of diverse normals,
  returning to the start.
* ``bump-tour``: a tour generated from any map (``map_path``): wall targets picked from the ESDF
  with diverse outward normals, approached against the normal, bumped, backed off, plus stretches
  driven close to walls without contact (where drift carries an estimate into the wall).
* ``tb3-sandbox-tour``, ``depot-tour``, ``warehouse-tour``: ``bump-tour`` on the real maps bundled
  as package data (``graphbounce/data/maps/<name>/``, see its ``SOURCES.md``).

Every scenario runs with any robot of the zoo (:mod:`graphbounce.sim.robots`: radius, drive,
rates, heading source, slip, impact softness, sensor noise, bumper) and is reproducible from its
seed; generated tours are planned on the map inflated by the robot's radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graphbounce.core.esdf import ESDF, build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import ConfigError
from graphbounce.run import Run
from graphbounce.sim import bundled_map_path, default_map_path
from graphbounce.sim.config import SimConfig
from graphbounce.sim.driver import Driver, DriverConfig
from graphbounce.sim.paths import GridPlanner
from graphbounce.sim.robots import RobotModel, load_robot
from graphbounce.sim.simulator import Drive, Simulator


@dataclass(frozen=True)
class ScenarioInfo:
    """A scenario's name, one-line description and default map (None: the bundled room)."""

    name: str
    description: str
    default_map: Path | None


_SCENARIOS: dict[str, ScenarioInfo] = {
    s.name: s
    for s in (
        ScenarioInfo("paper-localization", "paper Sec. V-C replica: 17.6 x 12.4 m room, ~47.8 m / ~108 s tour, 7 contacts, back to start (bundled room only)", None),
        ScenarioInfo("bump-tour", "auto-generated tour on --map: bumps on walls of diverse normals + close-to-wall stretches", None),
        ScenarioInfo("tb3-sandbox-tour", "bump-tour on the bundled tb3_sandbox map", bundled_map_path("tb3_sandbox")),
        ScenarioInfo("depot-tour", "bump-tour on the bundled depot map", bundled_map_path("depot")),
        ScenarioInfo("warehouse-tour", "bump-tour on the bundled warehouse map", bundled_map_path("warehouse")),
    )
}


def list_scenarios() -> list[ScenarioInfo]:
    """All scenario names with descriptions."""
    return list(_SCENARIOS.values())


# ---- paper-localization ---------------------------------------------------------------------------
PAPER_DRIVER = DriverConfig(cruise_speed=0.57, bump_speed=0.35, backoff_speed=0.3, backoff_distance=0.3, dwell=0.3)
PAPER_DRIVER_DIFF = DriverConfig(cruise_speed=0.75, bump_speed=0.35, backoff_speed=0.3, backoff_distance=0.3, dwell=0.3, yaw_rate=2.5)
PAPER_BUMP_SPEEDS = (0.2, 0.35, 0.3, 0.35, 0.25, 0.35, 0.3)  # m/s; the first contact is soft, as in the paper
PAPER_STANDOFF = 0.8  # m of ESDF clearance where each bump approach starts
PAPER_VIA: dict[int, tuple[tuple[float, float], ...]] = {3: ((15.6, 5.9),)}  # detours before contact i


def _tour_paper(sim: Simulator, driver: Driver, planner: GridPlanner, rng: np.random.Generator) -> dict[str, Any]:
    from graphbounce.sim.room import START_POSE, paper_tour_targets

    r = sim.esdf.robot_radius
    start = np.array(START_POSE[:2])
    for i, (surf, normal) in enumerate(paper_tour_targets()):
        for via in PAPER_VIA.get(i, ()):
            driver.follow(planner.path(sim.pose[:2], np.array(via)))
        n = np.array(normal)
        contact = np.array(surf) + r * n  # robot centre at contact
        stand = contact + PAPER_STANDOFF * n
        driver.follow(planner.path(sim.pose[:2], stand))
        driver.bump(-n, speed=PAPER_BUMP_SPEEDS[i], max_distance=PAPER_STANDOFF + 0.5)
    driver.follow(planner.path(sim.pose[:2], start))
    if sim.drive == "diff":
        driver.turn_to(START_POSE[2])
    driver.wait(0.5)
    return {"planned_bumps": 7, "close_passes": []}


# ---- generated tours ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TourConfig:
    """Generated tour: number of bumps and close passes, radius around the start (m), clearances (m), bump speed range (m/s)."""

    bumps: int = 8
    close_passes: int = 3
    radius: float = 7.0
    standoff_min: float = 0.45
    standoff_max: float = 1.2
    close_clearance: float = 0.06
    close_length: float = 1.6
    close_speed: float = 0.2
    plan_clearance: float = 0.25
    target_spacing: float = 1.0
    bump_speed_min: float = 0.15
    bump_speed_max: float = 0.35


def _wall_targets(esdf: ESDF, planner: GridPlanner, start: np.ndarray, cfg: TourConfig, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Candidate (centre-at-contact point, outward normal, standoff) reachable from ``start``."""
    reach = planner.reachable(start)
    d = planner.d
    cand = np.nonzero(reach & (d >= cfg.standoff_min) & (d <= cfg.standoff_max) & (np.hypot(*(planner.xy - start).T) <= cfg.radius))[0]
    if cand.size == 0:
        return []
    q = planner.xy[cand]
    n, _ = esdf.normal(q)
    nn = np.hypot(n[:, 0], n[:, 1])
    ok = nn > 0.95
    q, n, dq = q[ok], n[ok] / nn[ok, None], d[cand][ok]
    foot = q - dq[:, None] * n  # centre position at contact (ESDF 0)
    nf, _ = esdf.normal(foot)
    nfn = np.hypot(nf[:, 0], nf[:, 1])
    good = (np.abs(esdf.value(foot)) < 0.02) & (np.sum(nf * n, axis=1) > math.cos(math.radians(8.0)) * nfn) & (nfn > 0.95)
    # the approach line must be clear up to the foot point
    for s in (0.25, 0.5, 0.75):
        mid = q * (1 - s) + foot * s
        good &= esdf.value(mid) >= (1 - s) * dq * 0.9
    # the normal must be steady along the surface (flat patch or a large-radius curve)
    for off in (-0.1, 0.1):
        tang = np.stack([-n[:, 1], n[:, 0]], axis=1)
        side = foot + off * tang
        ns, _ = esdf.normal(side)
        good &= np.sum(ns * n, axis=1) > math.cos(math.radians(25.0))
    idx = np.nonzero(good)[0]
    return [(foot[i], n[i], float(dq[i])) for i in idx]


def _close_passes(esdf: ESDF, targets: list[tuple[np.ndarray, np.ndarray, float]], cfg: TourConfig, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Straight stretches parallel to a wall at ``close_clearance`` (ESDF) that never touch it."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    order = rng.permutation(len(targets))
    for i in order:
        foot, n, _ = targets[i]
        t = np.array([-n[1], n[0]])
        mid = foot + cfg.close_clearance * n
        for length in (cfg.close_length, 0.6 * cfg.close_length):
            a = mid - 0.5 * length * t
            b = mid + 0.5 * length * t
            s = np.linspace(0, 1, 40)[:, None]
            dv = esdf.value(a * (1 - s) + b * s)
            if dv.min() >= 0.6 * cfg.close_clearance and dv.max() <= 2.5 * cfg.close_clearance:
                if all(np.hypot(*(mid - (p + q) / 2)) > 1.5 for p, q in out):
                    out.append((a, b))
                break
        if len(out) >= cfg.close_passes:
            break
    return out


def _pick_diverse(targets: list[tuple[np.ndarray, np.ndarray, float]], k: int, rng: np.random.Generator, spacing: float = 1.0) -> list[int]:
    """Up to ``k`` target indices, one per 45-degree sector of normal direction first, ``spacing`` m apart."""
    ang = np.array([math.atan2(n[1], n[0]) for _, n, _ in targets])
    sector = np.floor((ang + math.pi) / (math.pi / 4)).astype(int) % 8
    chosen: list[int] = []
    for sec in rng.permutation(8):
        idx = np.nonzero(sector == sec)[0]
        idx = [i for i in idx if all(np.hypot(*(targets[i][0] - targets[j][0])) > spacing for j in chosen)]
        if idx:
            chosen.append(int(rng.choice(idx)))
        if len(chosen) >= k:
            break
    rest = [i for i in rng.permutation(len(targets)) if all(np.hypot(*(targets[i][0] - targets[j][0])) > spacing for j in chosen)]
    for i in rest:
        if len(chosen) >= k:
            break
        if all(np.hypot(*(targets[i][0] - targets[j][0])) > spacing for j in chosen):
            chosen.append(int(i))
    return chosen


def _random_start(esdf: ESDF, planner: GridPlanner, rng: np.random.Generator) -> np.ndarray:
    """A start in the largest connected region of the planning graph, with >= 0.5 m clearance (less on cramped maps)."""
    from scipy.sparse import csgraph

    _, lab = csgraph.connected_components(planner.graph, directed=False)
    lab = np.where(planner.free, lab, -1)
    sizes = np.bincount(lab[lab >= 0])
    if sizes.size == 0:
        raise ConfigError(f"{esdf.map.source}: no free space with {planner.clearance} m clearance for a generated tour")
    ok = (lab == int(np.argmax(sizes))) & (planner.d >= min(0.5, 0.8 * float(planner.d.max())))
    if not ok.any():
        ok = lab == int(np.argmax(sizes))
    i = int(rng.choice(np.nonzero(ok)[0]))
    return planner.xy[i].copy()


def _tour_generated(sim: Simulator, driver: Driver, planner: GridPlanner, rng: np.random.Generator, cfg: TourConfig) -> dict[str, Any]:
    esdf = sim.esdf
    start = sim.pose[:2].copy()
    targets = _wall_targets(esdf, planner, start, cfg, rng)
    if not targets:
        raise ConfigError(f"{esdf.map.source}: no bumpable wall within {cfg.radius} m of the start {np.round(start, 2)}")
    chosen = _pick_diverse(targets, cfg.bumps, rng, cfg.target_spacing)
    passes = _close_passes(esdf, targets, cfg, rng)
    # visiting order: greedy nearest neighbour from the start, passes interleaved
    jobs: list[tuple[str, Any]] = [("bump", targets[i]) for i in chosen] + [("pass", p) for p in passes]
    ordered: list[tuple[str, Any]] = []
    here = start
    while jobs:
        dist = [np.hypot(*((j[1][0] if j[0] == "bump" else j[1][0]) - here)) for j in jobs]
        job = jobs.pop(int(np.argmin(dist)))
        ordered.append(job)
        here = job[1][0] if job[0] == "bump" else job[1][1]
    pass_log: list[dict[str, float]] = []
    bumps = 0
    for kind, job in ordered:
        if kind == "bump":
            foot, n, standoff = job
            stand = foot + min(standoff, 0.8) * n
            try:
                driver.follow(planner.path(sim.pose[:2], stand))
            except ConfigError:
                continue
            driver.bump(-n, speed=float(rng.uniform(cfg.bump_speed_min, cfg.bump_speed_max)), max_distance=min(standoff, 0.8) + 0.5)
            bumps += 1
        else:
            a, b = job
            t_hat = (b - a) / np.hypot(*(b - a))
            n_hat = np.array([-t_hat[1], t_hat[0]])
            if esdf.value(a + 0.1 * n_hat) < esdf.value(a - 0.1 * n_hat):
                n_hat = -n_hat  # the side away from the wall
            entry = a - 0.4 * t_hat + (cfg.plan_clearance + 0.05) * n_hat
            if not planner.segment_clear(entry, a, 0.5 * cfg.close_clearance):
                continue
            try:
                driver.follow(planner.path(sim.pose[:2], entry))
            except ConfigError:
                continue
            driver.goto(a, speed=cfg.close_speed)
            t0 = sim.t
            k0 = sim.steps
            driver.goto(b, speed=cfg.close_speed)
            steps = sim.truth_steps()
            seg = steps["pose"][k0:, :2]
            pass_log.append({"t0": t0, "t1": sim.t, "min_clearance": float(esdf.value(seg).min()), "ax": float(a[0]), "ay": float(a[1]), "bx": float(b[0]), "by": float(b[1])})
            # leave the wall along its normal before planning on
            foot_n = esdf.normal(sim.pose[:2])[0]
            driver.goto(sim.pose[:2] + 0.4 * foot_n / max(np.hypot(*foot_n), 1e-9), speed=cfg.close_speed)
    driver.follow(planner.path(sim.pose[:2], start))
    driver.wait(0.5)
    return {"planned_bumps": bumps, "close_passes": pass_log}


# ---- entry point ----------------------------------------------------------------------------------
def run_scenario(
    name: str,
    seed: int = 0,
    drive: Drive | None = None,
    robot_radius: float | None = None,
    map_path: str | Path | None = None,
    config: SimConfig | None = None,
    physics_esdf: ESDF | None = None,
    tour: TourConfig | None = None,
    robot: RobotModel | str | Path | None = None,
    start_error: str = "none",
) -> Run:
    """Simulate scenario ``name`` with ``seed`` and return the run.

    Args:
        name: one of :func:`list_scenarios`.
        seed: seeds the start (generated tours), the tour, every sensor error and a ``random`` robot.
        drive: "omni" or "diff" (default: the robot's; "omni" without a robot).
        robot_radius: robot radius (m) (default: the robot's; 0.2 without a robot).
        map_path: map YAML (default: the scenario's; the bundled room for paper-localization/bump-tour).
            paper-localization replays a script made for the bundled room and runs only there.
        config: simulator parameters (default ``SimConfig()``); with ``robot`` the base its
            fields are applied to.
        physics_esdf: the physics world if it differs from the map (default: the map's ESDF).
        tour: parameters of generated tours.
        robot: a :class:`RobotModel`, a profile name (``default``, ``turtlebot3``, ``create3``,
            ``omni-large``, ``random``) or a robot YAML file; ``None``: the robot ``config`` describes.
        start_error: ``"none"``: the reported initial pose is the true start; ``"drawn"``: the true
            start differs from the reported one by a draw from the reported ``initial_cov``
            (``true - reported ~ N(0, initial_cov)``, seeded from ``seed`` on its own stream, so the
            tour and every sensor error are those of ``"none"``); the offset is in
            ``meta["start_error"]``.

    Returns:
        The run, with ``meta`` = scenario, seed, robot_radius, drive, map, contacts, tour summary and
        ``robot`` (every field of the robot model); with a bumper, ``run.bumper`` holds its contacts.

    Raises:
        ConfigError: unknown scenario or robot, paper-localization on another map, or a map where
            no tour can be generated.
    """
    if name not in _SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; expected one of {sorted(_SCENARIOS)}")
    if start_error not in START_ERRORS:
        raise ConfigError(f"start_error must be one of {list(START_ERRORS)}, got {start_error!r}")
    info = _SCENARIOS[name]
    path = Path(map_path) if map_path is not None else (info.default_map or default_map_path())
    if name == "paper-localization" and path.resolve() != default_map_path().resolve():
        raise ConfigError(
            f"scenario paper-localization replays a tour scripted for the bundled room and cannot run on {path}; "
            "use --scenario bump-tour to generate a tour on that map"
        )
    if robot is not None:
        model = load_robot(robot, seed=int(seed))
        cfg = model.sim_config(config)
        drive = drive or model.drive  # type: ignore[assignment]
        robot_radius = robot_radius if robot_radius is not None else model.radius
    else:
        cfg = config or SimConfig()
        drive = drive or "omni"
        robot_radius = robot_radius if robot_radius is not None else 0.2
        model = RobotModel.from_sim_config(cfg, robot_radius, drive, name="default" if config is None else "custom")
    if model.drive != drive or model.radius != robot_radius:
        model = replace(model, drive=drive, radius=float(robot_radius))
    occ = load_map(path)
    esdf = physics_esdf or build_esdf(occ, robot_radius=robot_radius)
    rng = np.random.default_rng(seed)
    g_tour, g_sim = rng.spawn(2)
    tcfg = tour or TourConfig()
    dmax = float(esdf.values.max())
    if name != "paper-localization" and dmax < 2.0 * tcfg.standoff_min:
        # cramped maps (e.g. tb3_sandbox, largest clearance ~0.55 m): shorter standoffs and clearances
        tcfg = replace(tcfg, standoff_min=0.5 * dmax, plan_clearance=min(tcfg.plan_clearance, 0.25 * dmax), target_spacing=0.6)
    planner = GridPlanner(esdf, clearance=tcfg.plan_clearance, cell=0.1 if dmax > 0.6 else 0.05)
    if name == "paper-localization":
        from graphbounce.sim.room import START_POSE

        start = np.array(START_POSE)
        sim = Simulator(esdf, cfg, g_sim, start, drive)
        driver = Driver(sim, PAPER_DRIVER if drive == "omni" else PAPER_DRIVER_DIFF, g_tour)
        tour_fn: Callable[[], dict[str, Any]] = lambda: _tour_paper(sim, driver, planner, g_tour)
    else:
        xy = _random_start(esdf, planner, g_tour)
        start = np.array([xy[0], xy[1], float(g_tour.uniform(-math.pi, math.pi))])
        sim = Simulator(esdf, cfg, g_sim, start, drive)
        driver = Driver(sim, rng=g_tour)
        tour_fn = lambda: _tour_generated(sim, driver, planner, g_tour, tcfg)
    sim.stop(1.0)  # standing still at the start (lets estimators see a stationary IMU)
    summary = tour_fn()
    steps = sim.truth_steps()
    length = float(np.sum(np.hypot(*np.diff(steps["pose"][:, :2], axis=0).T)))
    summary.update({"length_m": length, "duration_s": sim.t - sim.config.t0, "missed_bumps": driver.missed_bumps})
    meta = {"scenario": name, "seed": int(seed), "map": str(Path(path).resolve()), "tour": summary, "robot": model.to_meta()}
    if model.odom_covariance:
        meta["odom_covariance"] = model.odom_covariance_diag()  # what the written odometry messages carry
    run = sim.to_run(meta)
    if model.bumper:
        run = replace(run, bumper=sim.bumper_contacts())
    if start_error == "drawn":
        run = draw_start_error(run, rng.spawn(1)[0])
    return run


#: ``run_scenario(start_error=...)`` choices
START_ERRORS = ("none", "drawn")


def draw_start_error(run: Run, rng: np.random.Generator) -> Run:
    """``run`` with its reported initial pose moved off the true start by a draw from its ``initial_cov``.

    The truth (ground truth, odometry, IMU, contacts) is unchanged; the reported pose becomes
    ``true_start - e`` with ``e ~ N(0, initial_cov)`` (x, y in m, yaw in rad, ``map`` frame), so the
    true start is a draw around the reported one, as the run's contract promises. ``e`` is
    recorded in ``meta["start_error"]``.
    """
    if run.initial_pose is None or run.initial_cov is None:
        raise ConfigError(f"{run.source}: start_error 'drawn' needs an initial pose and its covariance")
    e = np.linalg.cholesky(np.asarray(run.initial_cov, float)) @ rng.standard_normal(3)
    reported = np.asarray(run.initial_pose, float) - e
    reported[2] = math.atan2(math.sin(reported[2]), math.cos(reported[2]))
    meta = {**run.meta, "start_error": {"mode": "drawn", "true_minus_reported": [float(v) for v in e]}}
    return replace(run, initial_pose=reported, meta=meta)


def with_noise(config: SimConfig, factor: float) -> SimConfig:
    """``config`` with all odometry error sigmas scaled by ``factor`` (heavier/lighter drift)."""
    return config.scaled_odometry_noise(factor)


__all__ = ["START_ERRORS", "ScenarioInfo", "TourConfig", "default_map_path", "draw_start_error", "list_scenarios", "run_scenario", "with_noise"]
