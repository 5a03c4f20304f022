"""Closed-loop navigation parameters (:class:`NavConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from graphbounce.core import checks
from graphbounce.errors import ConfigError


@dataclass(frozen=True)
class NavConfig:
    """Closed-loop navigation parameters.

    Attributes:
        threshold: planner uncertainty threshold (m, 1-sigma semi-major axis).
        speed: cruise speed (m/s).
        control_dt: control period (s).
        arrive_tolerance: a waypoint is reached when the estimate is within this distance (m).
        lookahead: the controller aims this far ahead along the current segment (m).
        bounce_overshoot: a planned contact counts as missed after driving this far past the
            expected contact point (m), or ``miss_sigmas`` standard deviations of the position
            along the approach if that is further.
        miss_sigmas: that many standard deviations (the wall may be that much further than the
            estimate says; a contact tells more than a miss).
        max_overshoot: but never further past the expected contact than this (m).
        backoff: distance to back off along the contact normal after a contact (m).
        settle: pause after a contact before backing off (s).
        replan_margin: replan at a waypoint whose estimated uncertainty exceeds the predicted
            one by more than this (m).
        max_duration: give up after this much robot time (s).
        max_replans: give up after this many replans.
        relax_factor: when the threshold is infeasible from the current state, replan with
            the smallest feasible threshold times this factor (and record it).
        adapt_noise: keep the planner's process noise consistent with the estimator's: after
            every contact-free segment, compare the estimator's covariance growth (trace) with the
            plan's prediction and rescale the planner's odometry noise (variance multiplier,
            geometric running mean). The estimator's growth includes systematic odometry errors
            (calibration uncertainty) that the planner's random-walk model lacks.
        miss_free_space: after a missed planned contact, add a one-sided free-space observation
            (ESDF >= ``miss_margin``) at the current pose before replanning. Off by default: the
            navigation Monte Carlo succeeds more often without it (figures in the README's
            navigation section). Once active, the one-sided factor acts like a contact and shrinks the
            covariance along the normal while the estimate is off along the approach, so the next
            contact can associate with a wrong face. The miss is still used: the plan is dropped
            and the loop replans from the current estimate and covariance.
        miss_margin: that observation's margin (m).
        noise_scale0: initial variance multiplier of the planner's noise (1: the profile's odometry
            noise as it is; a different starting value belongs in the profile's ``odometry_noise``).
        noise_scale_bounds: clip range of that multiplier.
        consistency: keep the estimator's covariance consistent with what the loop observes
            (the guards below); off: the loop trusts the estimator's covariance as it is.
        miss_sigma: after a missed planned contact, the position covariance is inflated along the
            planned wall normal by this standard deviation (m; None: the distance driven past the
            expected contact, i.e. the miss's own evidence of how far off the estimate was).
        miss_lateral_sigma: ... and along the wall by this one (m).
        consistency_gate: a contact whose innovation (the estimate's jump at the contact,
            Mahalanobis squared under the pre-contact position covariance, 2 dof) exceeds this
            gate, or whose runner-up hypothesis costs less than ``alt_cost_gap`` more than the
            best, is surprising: the covariance is inflated to cover the prediction (or the
            alternatives, moment-matched) and a confirming contact is required before arrival.
        alt_cost_gap: hypothesis cost gap (chi^2 units) under which an alternative face counts; a
            contact the estimator settles on at a cost this much above the prior's best face is
            moved to that face (per-face check of every contact).
        hypothesis_gap: the per-face hypothesis search keeps faces within this cost of the best
            (chi^2 units; at least ``alt_cost_gap``).
        restart_estimator: apply an inflation by restarting the online smoother from the current
            estimate with the inflated covariance as its prior (so the next contact's hypothesis
            search covers the alternatives); off: only the covariance the planner sees is inflated.
        arrive_max_uncertainty: declare arrival only when the position uncertainty (1-sigma
            semi-major, m) is at most this (None: the threshold plus ``replan_margin``).
        max_confirmations: at most this many confirming attempts at the goal; still doubtful
            after them, the loop stops with reason "uncertain_at_goal" (not arrived).
        confirm_bump: a confirming attempt at the goal bumps the nearby wall whose normal carries
            the most position variance (per metre of approach), then returns to the goal; off (or
            no such wall within ``confirm_range``): it re-plans under a lower threshold instead.
        confirm_range: how far from the estimate a wall may be for that bump (m).
        recover_above: in bounce mode, before a plan from a position uncertainty (1-sigma
            semi-major) above this multiple of the threshold, bump the nearby wall that best
            reduces it first (the planner often finds no bounce plan from so wide a covariance in
            clutter); None: never. At most ``max_recoveries`` such bumps per run.
        max_recoveries: that limit.
        confirm_prior_max: a consistent contact confirms the estimate only when its prior position
            uncertainty (1-sigma semi-major, m) is at most this; under a wider prior the association
            itself may be wrong, so it narrows the estimate without confirming it.
        confirm_gate: ... and its innovation (Mahalanobis squared, 2 dof) at most this.
        confirm_angle: ... and, in a planned bump, the felt force within this angle (deg) of the
            planned wall normal (and the contact within three standard deviations of where it was expected).
        confirm_after: the estimate is also doubtful at the goal when the robot has driven more
            than this far (m, by the estimate) since its last consistent contact (None: no such
            limit): the covariance of a long contact-free drive rests on the odometry model alone.
        flat_face_widen: when every uncovered alternative of a contact lies on the best hypothesis'
            own flat face (normals within 10 deg, offsets within 5 cm), widen the covariance along
            the wall to the prior's update by a contact on that face, without marking the estimate
            unconfirmed (the association is not in doubt); off: such a contact is ambiguous like any.
        contact_normal_floor: smallest contact-normal sigma of the online smoother during navigation
            (rad; the smoother's ``contact_normal_floor`` is raised to it; None: the smoother
            configuration's own). The ESDF normal of a rasterised straight wall wiggles from cell to
            cell; against a clean impact's direction sigma the normal factor then ranks positions
            *along* a flat wall by that wiggle and the posterior collapses along the wall onto one of
            several narrow modes (docs/navigation_failures.md measures the wiggle on the shipped maps).
            Not the smoother's floor under a second name: the loop bumps the same stretch of wall again
            to confirm its arrival, and there the map normal's error is one and the same for every
            contact, so it does not average down the way the smoother's independent per-contact floor
            lets it; this floor bounds the along-wall confidence of such repeated contacts, on which the
            arrival decision rests (docs/zoo-session7.md measures both values in both uses).
        contact_timing: the instant a detected contact is passed to the online estimator: "onset"
            (the detector's stamp, default) or "pulse-end" (the end of its impact pulse, measured in
            the recent IMU, as ``localize_run`` takes a recorded run's contacts). Offline, a contact
            at its pulse end comes with the pulse's own window, fed at the onset before the odometry
            after it (``OnlineSmoother.add_impact_pulse``, the motion into the wall during the pulse
            bounded by the pulse's measured travel) and with its velocity change. In the loop the
            detector reports a contact only after its window closed, when the odometry through the
            pulse is already in the estimator, so neither can be given: a pulse-end contact then
            differs from the offline one, and it measured worse in closed loop
            (docs/navigation_regression.md). At the onset the contact's impact window opens where
            the pulse starts.
        calibration_restarts: let the online smoother run its calibration restarts during navigation
            (``SmootherConfig.online_calib_restarts``; off: forced to 0 in the loop). Off by default:
            a triggered restart stalls the loop for a full re-solve, and the closed-loop Monte Carlo
            (docs/navigation*) is measured without them; on, the smoother's own setting applies.
        smoother_free_space: the online smoother's free-space factors during navigation ("none",
            "near", "all"; None: the smoother configuration's own). Default "none": navigation
            drives its estimate into walls on purpose (every bounce overshoots its expected contact
            by up to ``miss_sigmas`` standard deviations), and a one-sided free-space factor on a
            keyframe estimated inside an obstacle pulls it out along the ESDF gradient, which in
            clutter points to another face (a silent wrong association, metres off).
    """

    threshold: float = 0.25
    speed: float = 0.3
    control_dt: float = 0.05
    arrive_tolerance: float = 0.06
    lookahead: float = 0.3
    bounce_overshoot: float = 0.4
    miss_sigmas: float = 3.0
    max_overshoot: float = 1.5
    backoff: float = 0.2
    settle: float = 0.15
    replan_margin: float = 0.05
    max_duration: float = 900.0
    max_replans: int = 60
    relax_factor: float = 1.05
    adapt_noise: bool = True
    miss_free_space: bool = False
    miss_margin: float = 0.0
    noise_scale0: float = 1.0
    noise_scale_bounds: tuple[float, float] = (0.5, 400.0)
    consistency: bool = True
    miss_sigma: float | None = None
    miss_lateral_sigma: float = 0.15
    consistency_gate: float = 13.8
    alt_cost_gap: float = 4.0
    hypothesis_gap: float = 9.0
    restart_estimator: bool = True
    arrive_max_uncertainty: float | None = None
    max_confirmations: int = 6
    confirm_bump: bool = True
    confirm_range: float = 3.0
    confirm_prior_max: float = 0.3
    confirm_gate: float = 5.99
    confirm_angle: float = 30.0
    recover_above: float | None = 2.0
    max_recoveries: int = 10
    confirm_after: float | None = 5.0

    smoother_free_space: str | None = "none"
    flat_face_widen: bool = True
    contact_normal_floor: float | None = 0.03
    contact_timing: str = "onset"
    calibration_restarts: bool = False

    def __post_init__(self) -> None:
        checks.positive(self, "threshold", "arrive_tolerance", "lookahead", unit="m")
        checks.positive(self, "speed", unit="m/s")
        checks.positive(self, "control_dt", "max_duration", unit="s")
        checks.nonnegative(self, "bounce_overshoot", "backoff", "replan_margin", "max_overshoot", unit="m")
        checks.nonnegative(self, "miss_sigmas")
        checks.nonnegative(self, "settle", unit="s")
        checks.integer(self, "max_replans", minimum=0)
        checks.in_range(self, "relax_factor", 1.0, math.inf, hi_open=True)
        checks.flag(self, "adapt_noise", "miss_free_space")
        checks.in_range(self, "miss_margin", -math.inf, math.inf, unit="m", lo_open=True, hi_open=True)
        checks.vector(self, "noise_scale_bounds", 2)
        lo, hi = self.noise_scale_bounds
        if lo > hi:
            raise ConfigError(f"NavConfig.noise_scale_bounds must be (low, high) with low <= high, got {self.noise_scale_bounds!r}")
        checks.in_range(self, "noise_scale0", float(lo), float(hi))
        checks.flag(self, "consistency", "restart_estimator", "flat_face_widen")
        if self.miss_sigma is not None:
            checks.positive(self, "miss_sigma", unit="m")
        if self.arrive_max_uncertainty is not None:
            checks.positive(self, "arrive_max_uncertainty", unit="m")
        checks.nonnegative(self, "miss_lateral_sigma", unit="m")
        checks.positive(self, "consistency_gate", "alt_cost_gap", "hypothesis_gap")
        if self.hypothesis_gap < self.alt_cost_gap:
            raise ConfigError(f"NavConfig.hypothesis_gap must be >= alt_cost_gap ({self.alt_cost_gap}), got {self.hypothesis_gap!r}")
        checks.integer(self, "max_confirmations", minimum=0)
        checks.flag(self, "confirm_bump", "calibration_restarts")
        checks.positive(self, "confirm_range", "confirm_prior_max", unit="m")
        checks.positive(self, "confirm_gate")
        checks.in_range(self, "confirm_angle", 0.0, 180.0, unit="deg", lo_open=True)
        if self.recover_above is not None:
            checks.positive(self, "recover_above")
        checks.integer(self, "max_recoveries", minimum=0)
        if self.contact_normal_floor is not None:
            checks.positive(self, "contact_normal_floor", unit="rad")
        checks.one_of(self, "contact_timing", ("onset", "pulse-end"))
        if self.smoother_free_space is not None:
            checks.one_of(self, "smoother_free_space", ("none", "near", "all"))
        if self.confirm_after is not None:
            checks.positive(self, "confirm_after", unit="m")
