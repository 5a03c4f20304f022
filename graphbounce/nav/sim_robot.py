"""The simulator as a :class:`~graphbounce.nav.robot.Robot`, and the seeded harness ``navigate_sim``.

``navigate_sim`` builds a simulated robot in a physics world (by default the map itself; a
different world tests what happens when the map is wrong), an online estimator at the known start
and the planner, runs :func:`~graphbounce.nav.loop.navigate`, and judges success with ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.errors import ConfigError
from graphbounce.nav.config import NavConfig
from graphbounce.nav.estimators import DeadReckoningEstimator
from graphbounce.nav.loop import navigate
from graphbounce.nav.records import NavOutcome
from graphbounce.run import SensorBatch

if TYPE_CHECKING:
    from graphbounce.smoother.config import SmootherConfig


class SimulatedRobot:
    """A :class:`graphbounce.sim.Simulator` behind the :class:`~graphbounce.nav.robot.Robot` interface."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim

    def now(self) -> float:
        """Simulator time (s, absolute)."""
        return float(self.sim.t)

    def command(self, vx: float, vy: float, wz: float, duration: float) -> SensorBatch:
        """Hold a body-frame velocity command for ``duration`` s; return new odometry and IMU messages."""
        self.sim.step_command(float(vx), float(vy), float(wz), float(duration))
        return self.sim.poll()


@dataclass
class NavTrial:
    """One simulated navigation trial, judged by ground truth.

    Attributes:
        reached: true final position within ``goal_tolerance`` of the goal.
        final_error_m: true distance from the final position to the goal (m).
        final_estimate_error_m: distance between the final estimate and the true final position (m).
        outcome: the loop's :class:`NavOutcome`; path_length_m: true distance driven (m).
        gt_t, gt_pose: ground truth (s; map x, y, yaw); true_contacts: the simulator's contact log.
    """

    reached: bool
    final_error_m: float
    final_estimate_error_m: float
    path_length_m: float
    outcome: NavOutcome
    gt_t: np.ndarray
    gt_pose: np.ndarray
    true_contacts: list[dict[str, Any]] = field(default_factory=list)
    run: Any = None

    def estimate(self) -> Any:
        """The loop's online estimate as a :class:`graphbounce.estimate.Estimate` (for logging and figures)."""
        from graphbounce.estimate import Estimate

        log = self.outcome.log
        return Estimate(
            method=self.estimator_name,
            t=np.asarray(log.t),
            pose=np.asarray(log.est).reshape(-1, 3),
            cov=np.asarray(log.cov).reshape(-1, 2, 2),
            contacts_detected=self.outcome.contacts,
            contacts_used=self.outcome.contacts,
        )

    estimator_name: str = "fixed-lag"

    def to_dict(self) -> dict[str, Any]:
        """The CLI's ``--json`` keys plus a few more."""
        o = self.outcome
        return {
            "reached": bool(self.reached),
            "final_error_m": float(self.final_error_m),
            "final_estimate_error_m": float(self.final_estimate_error_m),
            "final_uncertainty_m": float(o.final_uncertainty),
            "contacts": int(o.contacts),
            "planned_contacts": int(o.planned_contacts),
            "missed_contacts": int(o.missed_contacts),
            "replans": int(o.replans),
            "relaxed_replans": int(o.relaxed),
            "path_length_m": float(self.path_length_m),
            "duration_s": float(o.duration_s),
            "wall_time_s": float(o.wall_time_s),
            "loop_reason": o.reason,
            "planner_noise_scale": float(o.noise_scale),
        }


def loop_smoother_config(smoother_config: SmootherConfig, cfg: NavConfig) -> SmootherConfig:
    """The online smoother's configuration in the navigation loop: ``smoother_config`` with its own IMU
    detector off (the loop detects and passes contacts in), the loop's free-space setting and normal
    floor, and its calibration restarts off unless ``cfg.calibration_restarts``."""
    from dataclasses import replace

    sc = replace(smoother_config, detect_from_imu=False)
    if cfg.smoother_free_space is not None:
        sc = replace(sc, free_space=cfg.smoother_free_space)
    if cfg.contact_normal_floor is not None:
        sc = replace(sc, contact_normal_floor=max(sc.contact_normal_floor, cfg.contact_normal_floor))
    if not cfg.calibration_restarts:
        sc = replace(sc, online_calib_restarts=0.0)
    return sc


def navigate_sim(
    esdf: ESDF,
    start: tuple[float, float, float] | np.ndarray,
    goal: tuple[float, float] | np.ndarray,
    config: NavConfig | None = None,
    seed: int | np.random.Generator = 0,
    planner_mode: str = "bounce",
    estimator: str = "fixed-lag",
    drive: str = "omni",
    world: ESDF | None = None,
    sim_config: Any = None,
    planner: Any = None,
    smoother_config: Any = None,
    goal_tolerance: float = 0.3,
    detection: Any = None,
) -> NavTrial:
    """Run one seeded closed-loop navigation in the simulator.

    Args:
        esdf: the map the robot knows (planner and estimator).
        start: true and known start pose (x, y, yaw) in map.
        goal: goal (x, y) in map (m).
        config: loop parameters (threshold etc.).
        seed: simulator randomness.
        planner_mode: "bounce" or "shortest".
        estimator: "fixed-lag", "isam2" (online smoother) or "odom" (dead reckoning).
        drive: "omni" or "diff".
        world: physics world (default: the map itself).
        sim_config: a :class:`graphbounce.sim.SimConfig` (e.g. heavier odometry noise).
        planner: a prebuilt :class:`planner.api.BouncePlanner` for ``esdf`` (reused across trials).
        smoother_config: a :class:`graphbounce.smoother.config.SmootherConfig`; its ``noise`` is the one
            odometry noise model of the run: the dead-reckoning estimator and the default planner use it,
            and a prebuilt ``planner`` must use the same (a :class:`graphbounce.params.Profile` keeps them equal).
        goal_tolerance: success radius for the true final position (m).
        detection: a :class:`graphbounce.detection.DetectionConfig` for the loop's IMU contact detector.

    Raises:
        ConfigError: unknown estimator, or a ``planner`` whose odometry noise differs from the smoother's.
    """
    from graphbounce.sim import Simulator
    from graphbounce.smoother.config import SmootherConfig
    from planner.api import BouncePlanner, PlannerConfig

    cfg = config or NavConfig()
    if estimator not in ("fixed-lag", "isam2", "odom"):
        raise ConfigError(f"navigate: estimator must be fixed-lag, isam2 or odom, got {estimator!r}")
    smoother_config = smoother_config or SmootherConfig()
    noise = smoother_config.noise  # the one odometry noise of estimator, planner and navigation
    if planner is not None and planner.config.noise != noise:
        raise ConfigError(f"navigate: the planner's odometry noise {planner.config.noise} differs from the estimator's {noise}; "
                          "build both from one profile (graphbounce.params.Profile)")
    sim = Simulator(world or esdf, sim_config, rng=seed, start_pose=start, drive=drive)
    start_arr = np.asarray(start, dtype=float).reshape(3)
    cov0 = sim.initial_cov()
    if estimator == "odom":
        est: Any = DeadReckoningEstimator(start_arr, cov0, noise=noise)
    else:
        from graphbounce.smoother.online import OnlineSmoother

        est = OnlineSmoother(esdf, start_arr, cov0, loop_smoother_config(smoother_config, cfg), mode=estimator)
    pl = planner or BouncePlanner(esdf, PlannerConfig(noise=noise))
    out = navigate(SimulatedRobot(sim), est, pl, np.asarray(goal, float), cfg, mode=planner_mode, drive=drive, detection=detection)
    gt = sim.ground_truth()
    final = sim.pose
    err = float(np.hypot(*(final[:2] - np.asarray(goal, float))))
    steps = np.diff(gt.pose[:, :2], axis=0)
    length = float(np.hypot(steps[:, 0], steps[:, 1]).sum())
    return NavTrial(
        reached=err <= goal_tolerance,
        final_error_m=err,
        final_estimate_error_m=float(np.hypot(*(out.final_pose[:2] - final[:2]))),
        path_length_m=length,
        outcome=out,
        gt_t=gt.t,
        gt_pose=gt.pose,
        true_contacts=list(sim.contacts),
        run=sim.to_run({"scenario": "navigate", "planner": planner_mode, "goal": [float(v) for v in np.asarray(goal, float)]}),
        estimator_name=estimator,
    )


def pick_start_goal(esdf: ESDF, rng: np.random.Generator, min_dist: float = 15.0, max_dist: float = 40.0, clearance: float = 0.5, tries: int = 5000) -> tuple[np.ndarray, np.ndarray]:
    """Random start pose and goal in free space (ESDF >= ``clearance``), ``min_dist``..``max_dist`` apart, connected.

    Raises:
        ConfigError: if no such pair is found.
    """
    from scipy import ndimage

    free = esdf.values >= clearance
    labels, n = ndimage.label(free)
    if n == 0:
        raise ConfigError(f"{esdf.map.source}: no free cell with clearance {clearance} m")
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    big = int(np.argmax(sizes))
    cells = np.argwhere(labels == big)
    for _ in range(tries):
        a, b = cells[rng.integers(len(cells), size=2)]
        pa = esdf.map.cell_to_world(a)
        pb = esdf.map.cell_to_world(b)
        d = float(np.hypot(*(pa - pb)))
        if min_dist <= d <= max_dist:
            yaw = float(rng.uniform(-math.pi, math.pi))
            return np.array([pa[0], pa[1], yaw]), pb
    raise ConfigError(f"{esdf.map.source}: no start/goal pair {min_dist}-{max_dist} m apart in free space")
