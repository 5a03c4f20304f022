"""Options of the global-localization particle filter (:class:`GlobalConfig`), validated at construction.

What each option does is described with the filter in :mod:`graphbounce.globalloc.pf`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from graphbounce.core import checks
from graphbounce.core.noise import OdometryNoise
from graphbounce.errors import ConfigError


@dataclass(frozen=True)
class GlobalConfig:
    """Options of the global-localization particle filter (units in brackets).

    Attributes:
        n_particles: particles N.
        noise: odometry noise model (the robot profile's ``odometry_noise``).
        noise_scale: multiplies its standard deviations (a filter needs some inflation).
        sigma_d: contact distance sigma [m].
        sigma_f: contact force-direction sigma, on the unit-vector difference [-] (~ rad).
        outlier_probability: eps of the robust contact likelihood (false detections).
        gate: per-contact chi-square gate (2 dof) for "explained" and the kidnap test.
        sigma_free: one-sided free-space sigma [m].
        yaw_scale_sigma, xy_scale_sigma: spread of each particle's own odometry scale errors
            (heading increment and translation multiplied by ``1 + s``) [-]: systematic wheel and
            gyro scale errors that a random-walk noise model cannot follow.
        yaw_bias_sigma: spread of each particle's own heading-rate bias [rad/s] (gyro bias).
        step_distance, step_yaw, step_time: largest prediction block [m, rad, s].
        children: kernel copies per particle at a contact update.
        rough_xy, rough_yaw: kernel / roughening sigma [m, rad].
        ess_fraction: resample after a free-space update when ESS < this * N.
        reset_candidates: candidates per particle at a contact-manifold reset.
        path_points: odometry poses the backward free-space test checks.
        mode_cell_xy, mode_cell_yaw: mode hashing cell [m, rad].
        converge_probability: top-mode probability for convergence.
        converge_sigma_xy, converge_sigma_yaw: largest top-mode 1-sigma for convergence [m, rad].
        keep_probability: once converged, the filter stays converged (tracking: its covariance may
            grow between contacts) while the top mode holds at least this, until a kidnap is detected.
        kidnap_gate: contact chi-square (2 dof) within which a particle explains a contact (5.99:
            the 95 % quantile).
        kidnap_mass: while tracking, a contact fails the tracked hypothesis when less than this
            share of the top mode's weight explains it within ``kidnap_gate`` [-].
        kidnap_window, kidnap_failures: the kidnap test: failures among the last contacts. Stated
            false-alarm rate: with the top mode's particles a sample of the posterior holding the
            truth, a contact that follows the model fails at most when its chi-square at the truth
            exceeds the gate (``a <= 0.05``; a cloud wider than the contact noise explains more), so
            2 of 3 fail with ``3 a^2 (1 - a) + a^3 <= 0.7 %`` per contact; false detections
            (``outlier_probability``) add to ``a``: with ``a = 0.10``, 2.8 %.
        dual_fraction: before convergence, this fraction of the particles is replaced at every
            contact by a fresh draw from the contact manifold weighted by all contacts since the
            anchor (the dual sample; 0 disables it): particles the filter lost near the truth come back.
        dual_weight: the share of the probability the dual sample carries (at most its particle
            share ``dual_fraction``); the next contact's likelihood decides how much it gains [-].
        history_contacts: most past contacts the backward test of a fresh draw evaluates.
        dual_history: the dual draw's backward tests use only the last this many contacts (the
            current one included) and the odometry since the first of them (0: every contact since
            the anchor): a teleport before them cannot veto the truth's return [-].
        keep_sigma_xy: while tracking, the filter reports itself converged only while the top
            mode's 1-sigma position semi-major axis is at most this [m] (else: tracking, unsure).
        elsewhere_hazard: prior probability per contact that the robot is not where the particles
            are (a kidnap, or a truth the particles lost): the "elsewhere" mass grows by this at
            each contact before the contact's Bayes update [-].
        elsewhere_reset: when the "elsewhere" mass exceeds this after a contact's update, the
            particles are re-drawn as the mixture of the contact manifold (that share) and the
            updated particles (the rest), anchored at that contact [-].
        outside_history: the "outside" probability (the truth left the particle set before one of
            the last this many contacts and stayed away, moving with the odometry) weighs the
            particles' predictive likelihood of those contacts against their marginal likelihood
            under a robot anywhere on the map (0 disables it) [-].
        outside_candidates: draws per particle for those marginal likelihoods (importance sampling
            on the contact manifold), per batch [-].
        outside_max_candidates: most draws per particle for those marginals, all batches: more are
            drawn while the outside probability from their upper bounds (a truth the draws missed)
            could exceed ``1 - converge_probability``; still so at this budget, the outside
            probability is unjudged: the filter does not converge and is not confident [-].
    """

    n_particles: int = 20000
    noise: OdometryNoise = field(default_factory=OdometryNoise)
    noise_scale: float = 1.0
    sigma_d: float = 0.05
    sigma_f: float = 0.10
    outlier_probability: float = 0.05
    gate: float = 13.8
    sigma_free: float = 0.03
    yaw_scale_sigma: float = 0.02
    xy_scale_sigma: float = 0.02
    yaw_bias_sigma: float = 0.005
    step_distance: float = 0.25
    step_yaw: float = 0.25
    step_time: float = 1.0
    children: int = 4
    rough_xy: float = 0.02
    rough_yaw: float = 0.02
    ess_fraction: float = 0.5
    reset_candidates: int = 4
    path_points: int = 60
    mode_cell_xy: float = 0.5
    mode_cell_yaw: float = 0.5
    converge_probability: float = 0.95
    converge_sigma_xy: float = 0.15
    converge_sigma_yaw: float = 0.10
    keep_probability: float = 0.5
    kidnap_gate: float = 5.99
    kidnap_mass: float = 0.05
    kidnap_window: int = 3
    kidnap_failures: int = 2
    dual_fraction: float = 0.25
    dual_weight: float = 0.05
    dual_history: int = 4
    history_contacts: int = 12
    keep_sigma_xy: float = 0.25
    elsewhere_hazard: float = 0.02
    elsewhere_reset: float = 0.5
    outside_history: int = 4
    outside_candidates: float = 1.0
    outside_max_candidates: float = 4.0

    def __post_init__(self) -> None:
        checks.integer(self, "dual_history", "outside_history", minimum=0)
        checks.integer(self, "n_particles", "children", "reset_candidates", "path_points", "kidnap_window", "kidnap_failures",
                       "history_contacts", minimum=1)
        checks.positive(self, "noise_scale", "sigma_d", "sigma_f", "gate", "sigma_free", "step_distance", "step_yaw", "step_time",
                        "mode_cell_xy", "mode_cell_yaw", "converge_sigma_xy", "converge_sigma_yaw", "kidnap_gate",
                        "keep_sigma_xy", "outside_candidates", "outside_max_candidates")
        checks.nonnegative(self, "rough_xy", "rough_yaw", "yaw_scale_sigma", "xy_scale_sigma", "yaw_bias_sigma")
        checks.instance(self, "noise", OdometryNoise)
        for name in ("outlier_probability", "ess_fraction", "converge_probability", "keep_probability", "elsewhere_reset",
                     "dual_weight", "kidnap_mass"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ConfigError(f"GlobalConfig.{name} must be in (0, 1], got {v!r}")
        if not (isinstance(self.elsewhere_hazard, (int, float)) and 0.0 <= self.elsewhere_hazard < 1.0):
            raise ConfigError(f"GlobalConfig.elsewhere_hazard must be in [0, 1), got {self.elsewhere_hazard!r}")
        if not (isinstance(self.dual_fraction, (int, float)) and 0.0 <= self.dual_fraction < 1.0):
            raise ConfigError(f"GlobalConfig.dual_fraction must be in [0, 1), got {self.dual_fraction!r}")
        if self.kidnap_failures > self.kidnap_window:
            raise ConfigError(f"GlobalConfig.kidnap_failures ({self.kidnap_failures}) must be <= kidnap_window ({self.kidnap_window})")
