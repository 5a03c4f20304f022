"""What a navigation run logs (:class:`NavLog`) and returns (:class:`NavOutcome`); estimate side only."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class NavLog:
    """What happened, for evaluation, figures and rerun.

    Attributes:
        t: (N,) control stamps (s); est: (N, 3) estimated pose (map); cov: (N, 2, 2) position covariance (map).
        plans: list of (time, PlanResult) for every (re)plan.
        contacts: list of dicts {t, est_xy, planned (bool)} for detected contacts.
        events: list of (time, text) for replans, misses, relaxations and inflations.
        detections: (t, body-frame force direction, peak magnitude, direction 1-sigma rad) of every IMU
            contact detection.
        plan_states: (time, estimated position (2,), position covariance (2, 2)) the loop planned from,
            one per (re)plan (map, m, m^2): the evaluation scores them against ground truth (NEES at replans).
    """

    t: list[float] = field(default_factory=list)
    est: list[np.ndarray] = field(default_factory=list)
    cov: list[np.ndarray] = field(default_factory=list)
    plans: list[tuple[float, Any]] = field(default_factory=list)
    contacts: list[dict[str, Any]] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    detections: list[tuple[float, np.ndarray, float, float]] = field(default_factory=list)
    plan_states: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)

    def detected_contacts(self) -> Any:
        """The IMU detections as :class:`graphbounce.run.Contacts` (base_link force directions)."""
        from graphbounce.run import Contacts

        if not self.detections:
            return Contacts.empty()
        return Contacts(
            t=np.array([d[0] for d in self.detections]),
            direction=np.array([d[1] for d in self.detections]).reshape(-1, 2),
            magnitude=np.array([d[2] for d in self.detections]),
            direction_sigma=np.array([d[3] for d in self.detections]),
        )


@dataclass
class NavOutcome:
    """Result of :func:`navigate` (estimate-side; ground-truth judgement is added by the caller).

    Attributes:
        arrived: the estimate reached the goal (within ``arrive_tolerance``).
        reason: "arrived", "no_plan", "timeout", "too_many_replans", "uncertain_at_goal".
        final_pose: (3,) final estimated pose (map); final_uncertainty: m.
        contacts: contacts detected; planned_contacts: bounce nodes attempted; missed_contacts.
        replans: plans after the first; relaxed: replans with a relaxed threshold.
        duration_s: robot time from start to stop (s); wall_time_s: computation time (s).
        log: the :class:`NavLog`.
        noise_scale: the planner-noise variance multiplier learned by the loop.
        inflations: covariance inflations applied by the consistency guards (misses, surprising
            or ambiguous contacts); confirmations: confirming attempts at the goal (a bump of a nearby
            wall, or a re-plan under a lower threshold).
        confirm_bumps: nearby-wall bumps driven at the goal to confirm the estimate.
        wrong_face: contacts the estimator settled on a face the prior explained clearly worse
            than its best face (the loop reset the estimate to the best face).
        ambiguous: contacts with a runner-up face the posterior did not cover (covariance widened).
    """

    arrived: bool
    reason: str
    final_pose: np.ndarray
    final_uncertainty: float
    contacts: int
    planned_contacts: int
    missed_contacts: int
    replans: int
    relaxed: int
    duration_s: float
    wall_time_s: float
    log: NavLog
    noise_scale: float = 1.0
    inflations: int = 0
    confirmations: int = 0
    confirm_bumps: int = 0
    wrong_face: int = 0
    ambiguous: int = 0
