"""Configuration of the collision-factor smoother (frozen, typed; units in the docstring)."""

from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import Any

from graphbounce.core import checks
from graphbounce.core.noise import OdometryNoise
from graphbounce.errors import ConfigError


@dataclass(frozen=True)
class SmootherConfig:
    """How keyframes are made and which factors enter the graph.

    Attributes:
        keyframe_dt: a keyframe at least every this many seconds of odometry (s).
        keyframe_distance: ... or every this many metres travelled (m).
        keyframe_yaw: ... or every this much rotation (rad). Every contact makes a keyframe too.
        noise: odometry error model (shared with the planner); propagated into the between factors.
        contact_distance_sigma: contact ESDF = 0 sigma (m).
        contact_normal_sigma: ESDF normal vs measured force direction sigma (unit-vector components ~ rad)
            of a contact without its own (bumper, true contacts, or ``contact_normal_model="fixed"``).
        contact_normal_model: "detector" (a contact with the IMU detector's direction sigma, the
            white noise of its pulse lobe, gets the normal sigma
            ``sqrt((contact_normal_gain * direction_sigma)^2 + contact_normal_floor^2)``; the noise
            fit rescales all of them together) or "fixed" (``contact_normal_sigma`` for every contact).
        contact_normal_gain: ratio of the direction error to the detector's direction sigma.
        contact_normal_floor: smallest normal sigma (rad): the map normal's own error. The ESDF normal
            of a rasterised straight wall wiggles from cell to cell; against a clean impact's direction
            sigma the normal factor would rank positions *along* a flat wall by that wiggle and the
            posterior collapse along the wall onto one of several narrow modes
            (docs/navigation_failures.md measures the wiggle on the shipped maps). This floor treats
            that error as independent from contact to contact, which holds for contacts spread over
            different walls (a bump tour): a larger one discards heading information the contacts
            carry. The navigation loop raises it to ``NavConfig.contact_normal_floor`` (a different
            quantity: see there; docs/zoo-session7.md compares both values on both uses).
        face_shared_normal: contacts on one wall face patch share the map normal's error (variance
            ``contact_normal_floor^2``): together their normal factors carry at most what that error
            allows, not one independent contact's information each (``smoother.faces``).
        face_angle: two contacts are on one face patch when their map normals differ by at most this (rad),
        face_length: ... their map points lie within this along the face (m),
        face_offset: ... and within this across it (m).
        robust: M-estimator on the contact factors: "huber", "cauchy" or None.
        robust_k: its threshold (sigmas).
        free_space: where one-sided free-space factors go: "none", "near" (keyframes whose predicted
            position is within ``free_space_near`` of an obstacle) or "all" keyframes.
        free_space_sigma: free-space factor sigma (m).
        free_space_near: the "near" distance (m).
        contact_init: initialise contact keyframes from the best contact hypothesis (grid search).
        contact_gate: reject a contact whose best hypothesis costs more than this (chi^2 of the
            prediction's Mahalanobis distance plus the contact terms): a false detection that no
            surface near the prediction explains. Inf disables the gate.
        gate_widen: a contact over ``contact_gate`` is tested again against a prediction this many
            times more uncertain (variance) before it is rejected (1 disables): the gate scales with
            a noise that may be underestimated.
        contact_min_approach: a contact needs the odometry to have moved toward the obstacle (against
            the measured force direction) at least this fast (m/s) within ``contact_approach_window``
            s before it; else it is rejected as a false detection (0 disables).
        contact_approach_window: that window (s).
        hypothesis_sigmas: grid-search half-width (sigmas of the predicted position).
        contact_iterations: extra iSAM2 iterations after a contact (the ESDF is non-smooth).
        contact_match_dt: a contact reported after the keyframe that covers it attaches to the
            nearest keyframe if within this time (s).
        lag: fixed-lag smoother window (s): long enough to hold the keyframes between two contacts
            (bump tours space them 10-40 s apart), so every keyframe is still in the window when the
            next contact corrects it.
        relinearize_threshold: iSAM2 relinearization threshold (tangent units).
        relinearize_skip: iSAM2 relinearize every n updates.
        batch_optimizer: "gn" (Gauss-Newton, robust on the non-smooth ESDF) or "lm".
        batch_max_iterations: batch optimizer iteration cap.
        batch_incremental: the incremental pass that builds and initialises the batch graph:
            "isam2", "fixed-lag" or "auto" (fixed-lag for runs longer than ``batch_auto_fixed_lag_s``:
            full iSAM2 with Python odometry factors grows per update, the fixed-lag pass does not).
        batch_auto_fixed_lag_s: that run length (s).
        batch_hypotheses: batch re-solves from alternative hypotheses at ambiguous contacts.
        batch_calib_restarts: with calibration, the batch solution is re-solved from starts moved
            this many posterior sigmas along each calibration component (both signs) and the lowest
            final error kept (:func:`graphbounce.smoother.restarts.calibration_restarts`; 0: off).
        online_calib_restarts: the same for full iSAM2 (and fixed-lag with
            ``online_restarts_window``), when a contact moved the running calibration by more than
            ``online_restart_trigger`` of its posterior sigmas: the graph (fixed-lag: the window) is
            re-solved from those starts and the solver restarted from the lowest-error one
            (:func:`graphbounce.smoother.restarts.online_restarts`; 0: off).
        online_restart_trigger: that move (posterior sigmas of the calibration before the contact).
        online_restarts_window: fixed-lag: restart in its window (with its marginal of the older
            keyframes) as well; off by default: on held-out zoo robots the window restarts made
            more runs worse than better (docs/zoo-online.md), full iSAM2's did not.
        rescue_cost: iSAM2 mode: a contact whose best hypothesis costs more than this (a surprise:
            the estimate may have locked into a wrong basin) triggers a batch re-solve and an iSAM2
            restart from it (inf disables).
        outlier_check: batch leave-one-out test for contacts whose own factor error exceeds this
            (gtsam error units, 0.5 chi^2); inf disables.
        outlier_drop: ... a contact is removed if the graph error drops by more than this without it.
        outlier_max_checks: at most this many leave-one-out tests.
        outlier_max_fraction: remove at most this fraction of the contacts (at least one): when the
            estimate is in a wrong basin every true contact looks like an outlier.
        batch_window_keyframes: above this many keyframes, hypothesis and outlier re-solves use a
            local window (two contacts either side, ends anchored) instead of the whole graph.
        rescue_max_keyframes: no iSAM2 rescue beyond this graph size (bounded cost).
        hypothesis_optimizer: optimizer of the alternative-hypothesis re-solves ("lm": a descent
            method, stays in the basin it starts in; GN can jump basins on the non-smooth ESDF).
        hypothesis_widen: contact sigmas are multiplied by this while hypotheses are compared.
        detect_from_imu: run the streaming IMU contact detector inside ``add_imu``.
        calibration: estimate odometry calibration c = (forward scale, lateral scale, yaw-rate
            scale, yaw-rate bias rad/s) as one graph variable; the between factors become
            Python ``calibrated_between_factor``s and use ``calibrated_noise`` (the white residual).
        calib_sigmas: prior 1-sigma of c (fractions, fractions, fraction, rad/s).
        detection: the IMU contact detector's ``graphbounce.detection.DetectionConfig`` (None: its defaults).
        calibrated_noise: odometry noise left after calibration (white part): the prior of the
            noise self-calibration.
        noise_adapt_floor: the online scales never go below this (online, a few small innovations
            must not make the odometry overconfident; the batch fit may go lower).
        noise_measure: measure the white odometry noise from the odometry's own high-frequency
            content (:func:`graphbounce.smoother.variance.measure_odometry_noise`) and use it for
            the per-time terms (``xy_per_sqrt_s``, ``yaw_per_sqrt_s``) of the odometry noise; the
            per-distance terms stay the profile's. Online: re-measured every ``noise_measure_every``
            s from the last 1000 odometry messages.
        noise_measure_every: that period (s).
        noise_measure_distance: with a measurement, the per-distance terms are multiplied by this
            (the measured white noise already explains most of the drift).
        noise_adapt: online running estimate of the odometry noise level (variance scales of the
            translation and heading parts) from each accepted contact's innovation; new between
            factors, hypotheses and gates use it.
        noise_fit: batch: variance-component estimation of the odometry (translation, heading) and
            contact (distance, normal) noise scales from the whitened residuals, re-solved until stable.
        noise_prior_dof: weight of the profile's values (pseudo-observations of an inverse-gamma prior
            at scale 1) in both estimates.
        noise_prior_dof_measured: the same for the odometry components when the white noise was
            measured from the odometry (a measurement over thousands of intervals).
        noise_fit_relax: over-relaxation of the VCE ratio step (1 = plain fixed point).
        noise_fit_iterations: at most this many VCE re-solves.
        noise_fit_tol: stop the VCE when every scale changes by less than this fraction.
        noise_scale_bounds: variance scales are clamped to this range (relative to the profile).
        impact_window: after an accepted contact, odometry motion into the surface (against the
            force direction) for at most this long (s) is not trusted: it is removed from the step
            and its size becomes variance along the normal (0 disables).
        impact_window_mode: "auto" (the window ends once the odometry's mean speed into the surface
            over the latest steps is below ``impact_slip_speed``: the wheels stopped slipping) or
            "fixed" (always ``impact_window`` s).
        impact_slip_speed: that speed (m/s), as the mean over the last ``impact_close_span`` s (at
            least 3 odometry steps): a single noisy step does not end a slip.
        impact_close_span: that span (s; 0: the last 3 steps).
        impact_max_cost: only contacts whose best hypothesis costs at most this (chi^2) open a window.
        contact_timing: "pulse-end" (offline: a contact stamp is moved to the end of its impact
            pulse measured in the IMU, :func:`graphbounce.smoother.timing.pulse_end_times`, where the
            robot rests on the surface as the contact factors assume) or "as-given".
        heading_source: where the odometry heading comes from: "gyro" (it integrates the IMU gyro:
            the IMU yaw rate is not fused again), "wheels" (the IMU yaw rate replaces the wheel yaw
            increments; its bias and scale are estimated in the calibration variable) or "auto"
            (decided from the run: :func:`graphbounce.core.heading.decide_heading`;
            the online smoother treats "auto" as "gyro" unless told).
        gyro_noise: white noise density of the IMU yaw rate (rad/sqrt(s)) used for the heading part
            when the gyro is fused (the prior; the noise fit rescales it).
        gyro_calib_sigmas: prior 1-sigma of the yaw-rate scale (fraction) and bias (rad/s) of the
            calibration when the gyro is fused: they then describe the gyro, not the wheels, and
            replace the last two ``calib_sigmas`` (a MEMS gyro's sensitivity error is a fraction of
            a wheel base's; with the loose wheel prior the stiff gyro heading leaves the yaw scale as
            the cheapest way to rotate the trajectory onto a slightly wrong first contact).
        gyro_bias_standstill: when the gyro is fused, its bias measured while the robot stands
            still and from the run's offset (:func:`graphbounce.core.heading.gyro_bias`) is fused with the bias
            prior (mean ``gyro_bias``, sigma the last ``gyro_calib_sigmas``) before the run is solved.
        gyro_bias: the gyro's yaw-rate bias (rad/s, what it reads at rest) when the gyro is fused: with
            ``calibration`` the prior mean of the calibration's yaw-rate bias correction is
            ``-gyro_bias`` (the fit refines it); without, it is subtracted from the gyro's heading
            increments as it stands.
    """

    keyframe_dt: float = 1.0
    keyframe_distance: float = 0.3
    keyframe_yaw: float = 0.3
    noise: OdometryNoise = field(default_factory=OdometryNoise)
    contact_distance_sigma: float = 0.0067
    contact_normal_sigma: float = 0.047
    contact_normal_model: str = "detector"
    contact_normal_gain: float = 1.0
    contact_normal_floor: float = 0.003
    face_shared_normal: bool = True
    face_angle: float = 0.2
    face_length: float = 1.0
    face_offset: float = 0.1
    robust: str | None = "huber"
    robust_k: float = 1.345
    free_space: str = "near"
    free_space_sigma: float = 0.01
    free_space_near: float = 0.25
    contact_init: bool = True
    contact_gate: float = 200.0
    gate_widen: float = 2.0
    contact_min_approach: float = 0.02
    contact_approach_window: float = 0.5
    hypothesis_sigmas: float = 3.5
    contact_iterations: int = 3
    contact_match_dt: float = 0.25
    lag: float = 60.0
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    batch_optimizer: str = "gn"
    batch_max_iterations: int = 30
    batch_incremental: str = "auto"
    batch_auto_fixed_lag_s: float = 600.0
    batch_hypotheses: bool = True
    batch_calib_restarts: float = 2.0
    online_calib_restarts: float = 2.0
    online_restart_trigger: float = 1.0
    online_restarts_window: bool = False
    hypothesis_widen: float = 2.0
    hypothesis_optimizer: str = "lm"
    rescue_cost: float = 25.0
    outlier_check: float = 3.0
    outlier_drop: float = 8.0
    outlier_max_checks: int = 50
    outlier_max_fraction: float = 0.15
    batch_window_keyframes: int = 800
    rescue_max_keyframes: int = 3000
    detect_from_imu: bool = True
    calibration: bool = True
    calib_sigmas: tuple[float, float, float, float] = (0.03, 0.04, 0.03, 0.004)
    calibrated_noise: OdometryNoise = field(
        default_factory=lambda: OdometryNoise(xy_per_sqrt_m=0.002, xy_per_sqrt_s=0.0004, yaw_per_sqrt_m=0.0008, yaw_per_sqrt_s=0.0004)
    )
    detection: Any = None

    noise_measure: bool = True
    noise_measure_every: float = 5.0
    noise_measure_distance: float = 0.5
    noise_adapt: bool = True
    noise_adapt_floor: float = 1.0
    noise_fit: bool = True
    noise_prior_dof: float = 4.0
    noise_prior_dof_measured: float = 30.0
    noise_fit_relax: float = 1.5
    noise_fit_iterations: int = 4
    noise_fit_tol: float = 0.05
    noise_scale_bounds: tuple[float, float] = (0.05, 400.0)
    impact_window: float = 0.4
    impact_window_mode: str = "auto"
    impact_slip_speed: float = 0.03
    impact_close_span: float = 0.06
    impact_max_cost: float = 12.0
    contact_timing: str = "pulse-end"
    heading_source: str = "auto"
    gyro_noise: float = 0.0003
    gyro_calib_sigmas: tuple[float, float] = (0.01, 0.004)
    gyro_bias_standstill: bool = True
    gyro_bias: float = 0.0


    def __post_init__(self) -> None:
        checks.positive(self, "keyframe_dt", "lag", "contact_approach_window", unit="s")
        checks.positive(self, "keyframe_distance", "contact_distance_sigma", "free_space_sigma", unit="m")
        checks.positive(self, "keyframe_yaw", unit="rad")
        checks.positive(self, "contact_normal_sigma", "robust_k", "hypothesis_sigmas", "contact_normal_gain")
        checks.positive(self, "contact_normal_floor", "face_angle", unit="rad")
        checks.positive(self, "face_length", "face_offset", unit="m")
        checks.flag(self, "face_shared_normal")
        checks.one_of(self, "contact_normal_model", ("detector", "fixed"))
        checks.nonnegative(self, "free_space_near", unit="m")
        checks.nonnegative(self, "contact_min_approach", unit="m/s")
        checks.nonnegative(self, "contact_match_dt", unit="s")
        checks.nonnegative(self, "batch_auto_fixed_lag_s", unit="s", allow_inf=True)
        checks.nonnegative(self, "relinearize_threshold")
        checks.positive(self, "contact_gate", "rescue_cost", "outlier_check", allow_inf=True)
        checks.nonnegative(self, "outlier_drop")
        checks.in_range(self, "batch_calib_restarts", 0.0, 10.0, unit="sigmas")
        checks.in_range(self, "online_calib_restarts", 0.0, 10.0, unit="sigmas")
        checks.positive(self, "online_restart_trigger", allow_inf=True)
        checks.flag(self, "online_restarts_window")
        checks.in_range(self, "hypothesis_widen", 1.0, math.inf, hi_open=True)
        checks.in_range(self, "outlier_max_fraction", 0.0, 1.0)
        checks.integer(self, "contact_iterations", "outlier_max_checks", minimum=0)
        checks.integer(self, "relinearize_skip", "batch_max_iterations", "batch_window_keyframes", "rescue_max_keyframes", minimum=1)
        checks.one_of(self, "robust", ("huber", "cauchy", None))
        checks.one_of(self, "free_space", ("none", "near", "all"))
        checks.one_of(self, "batch_optimizer", ("gn", "lm"))
        checks.one_of(self, "hypothesis_optimizer", ("gn", "lm"))
        checks.one_of(self, "batch_incremental", ("auto", "isam2", "fixed-lag"))
        checks.flag(self, "contact_init", "batch_hypotheses", "detect_from_imu", "calibration", "gyro_bias_standstill")
        if not (isinstance(self.gyro_bias, (int, float)) and math.isfinite(self.gyro_bias)):
            raise ConfigError(f"SmootherConfig.gyro_bias: expected a finite number (rad/s), got {self.gyro_bias!r}")
        checks.vector(self, "calib_sigmas", 4)
        checks.vector(self, "gyro_calib_sigmas", 2)
        checks.instance(self, "noise", OdometryNoise)
        checks.instance(self, "calibrated_noise", OdometryNoise)
        checks.one_of(self, "impact_window_mode", ("auto", "fixed"))
        checks.one_of(self, "heading_source", ("auto", "wheels", "gyro"))
        checks.one_of(self, "contact_timing", ("pulse-end", "as-given"))
        checks.positive(self, "gyro_noise", unit="rad/sqrt(s)")
        checks.nonnegative(self, "impact_window", unit="s")
        checks.nonnegative(self, "impact_slip_speed", unit="m/s")
        checks.nonnegative(self, "impact_close_span", unit="s")
        checks.nonnegative(self, "noise_prior_dof", "impact_max_cost")
        checks.in_range(self, "gate_widen", 1.0, math.inf, hi_open=True)
        checks.positive(self, "noise_adapt_floor")
        checks.positive(self, "noise_measure_every", unit="s")
        checks.nonnegative(self, "noise_measure_distance")
        checks.positive(self, "noise_fit_tol")
        checks.integer(self, "noise_fit_iterations", minimum=0)
        checks.flag(self, "noise_measure", "noise_adapt", "noise_fit")
        lo, hi = self.noise_scale_bounds
        if not 0 < lo <= 1 <= hi:
            raise ConfigError(f"SmootherConfig.noise_scale_bounds: expected 0 < lo <= 1 <= hi, got {self.noise_scale_bounds!r}")

    def contact_normal_sigma_of(self, direction_sigma: float | None) -> float | None:
        """The normal sigma (rad) of a contact whose direction has the detector's 1-sigma
        ``direction_sigma`` (rad; None or not finite: none), or None when it takes ``contact_normal_sigma``."""
        if self.contact_normal_model != "detector" or direction_sigma is None or not math.isfinite(direction_sigma) \
                or direction_sigma <= 0:
            return None
        return math.hypot(self.contact_normal_gain * direction_sigma, self.contact_normal_floor)

    def calibration_prior_mean(self) -> Any:
        """Prior mean of the calibration c (4,): zero, with ``-gyro_bias`` as the yaw-rate bias correction
        when the IMU gyro replaces the odometry heading (``heading_source="wheels"``; a corrected yaw step
        is ``dyaw (1 + c2) + c3 dt``)."""
        import numpy as np

        m = np.zeros(4)
        if self.heading_source == "wheels":
            m[3] = -self.gyro_bias
        return m

    @property
    def odometry_noise(self) -> OdometryNoise:
        """The noise the between factors use (white residual when calibrating)."""
        return self.calibrated_noise if self.calibration else self.noise

    def calibration_prior_sigmas(self) -> Any:
        """Prior 1-sigma of the calibration c = (forward scale, lateral scale, yaw-rate scale, yaw-rate
        bias rad/s): ``calib_sigmas``, with the yaw-rate terms from ``gyro_calib_sigmas`` when the IMU
        gyro replaces the odometry heading (``heading_source="wheels"``)."""
        import numpy as np

        s = np.asarray(self.calib_sigmas, float).copy()
        if self.heading_source == "wheels":
            s[2:] = np.asarray(self.gyro_calib_sigmas, float)
        return s
