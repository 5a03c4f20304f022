"""Contact likelihoods of the global-localization filter: per pose, per mode, and for "anywhere".

A contact is a unit force direction ``f`` in ``base_link``; at a pose ``(x, y, yaw)`` in ``map`` it
is explained when the pose lies on the inflated obstacles' boundary (ESDF value ``d`` ~ 0) and the
ESDF's outward normal ``n`` there matches ``R(yaw) f``:

* :func:`contact_chi2`: ``d^2 / var_d + |n - R(yaw) f|^2 / var_f`` per pose;
* :func:`robust_loglik`: ``log((1 - eps) exp(-chi2 / 2) + eps exp(-gate / 2))`` (false detections);
* :func:`mode_chi2`: the normalised innovation (2 dof) of a contact under a mode's mean and
  covariance (distance through the ESDF gradient, normal angle through the heading variance);
* :func:`uniform_pose_loglik`: the robust likelihood averaged over a pose uniform over the free
  space and heading (the "elsewhere" hypothesis);
* :func:`change_point_outside`: the "outside" probability from the marginal likelihoods of the last
  contacts under a robot anywhere against the particles' predictive likelihoods.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.globalloc.config import GlobalConfig
from graphbounce.globalloc.modes import Mode

TWO_PI = 2.0 * math.pi


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def contact_chi2(esdf: ESDF, xy: np.ndarray, yaw: np.ndarray, f: np.ndarray, var_d: float, var_f: float) -> np.ndarray:
    """Contact chi-square of poses ``xy`` (M, 2) m, ``yaw`` (M,) rad (map) for the body-frame force
    direction ``f`` (2,): ``d^2 / var_d + |n - R(yaw) f|^2 / var_f`` (variances in m^2 and on the
    unit-vector difference)."""
    dv = esdf.value(xy)
    nvec = esdf.normal(xy)[0]
    c, s = np.cos(yaw), np.sin(yaw)
    fx = c * f[0] - s * f[1]
    fy = s * f[0] + c * f[1]
    return dv * dv / var_d + ((nvec[:, 0] - fx) ** 2 + (nvec[:, 1] - fy) ** 2) / var_f


def robust_loglik(chi2: np.ndarray, eps: float, gate: float) -> np.ndarray:
    """Log of the robust contact likelihood ``(1 - eps) exp(-chi2 / 2) + eps exp(-gate / 2)``."""
    if eps >= 1.0:
        return -0.5 * chi2
    return np.logaddexp(math.log1p(-eps) - 0.5 * chi2, math.log(eps) - 0.5 * gate)


def mode_chi2(esdf: ESDF, cfg: GlobalConfig, mode: Mode, f: np.ndarray) -> float:
    """Normalised innovation (chi2, 2 dof) of a contact ``f`` (body frame) under ``mode``: the ESDF
    distance at its mean (variance ``sigma_d^2`` plus the position covariance through the gradient)
    and the normal-angle residual (variance ``sigma_f^2`` plus the heading variance)."""
    p = mode.pose
    d, gx, gy = esdf.query_scalar(float(p[0]), float(p[1]))
    n = esdf.normal(p[None, :2])[0][0]
    ang_n = math.atan2(n[1], n[0])
    ang_f = p[2] + math.atan2(f[1], f[0])
    da = float(wrap(np.array(ang_n - ang_f)))
    g = np.array([gx, gy])
    var_d = cfg.sigma_d**2 + float(g @ mode.cov[:2, :2] @ g)
    var_a = cfg.sigma_f**2 + float(mode.cov[2, 2])
    return d * d / var_d + da * da / var_a


def uniform_pose_loglik(esdf: ESDF, cfg: GlobalConfig) -> float:
    """Log of the robust contact likelihood averaged over a pose uniform over the free space (ESDF > 0)
    and a uniform heading: the distance factor averaged over the free cells, the normal factor
    ``exp(-|n - R f|^2 / (2 sigma_f^2))`` averaged over the heading in closed form
    (``exp(-1/s^2) I0(1/s^2)``, ``s = sigma_f``)."""
    from scipy.special import i0e

    v = esdf.values
    d = v[v > 0.0]
    a_pos = float(np.mean(np.exp(-0.5 * d * d / cfg.sigma_d**2))) if d.size else 0.0
    a_ang = float(i0e(1.0 / cfg.sigma_f**2))
    eps = cfg.outlier_probability
    return math.log((1.0 - eps) * a_pos * a_ang + eps * math.exp(-0.5 * cfg.gate))


def change_point_outside(log_marginals: np.ndarray, log_predictive: np.ndarray, hazard: float) -> tuple[float, int]:
    """The probability that the truth left the particle set before one of the last K contacts and
    stayed away: a change-point posterior with prior ``hazard`` per contact.

    Args:
        log_marginals: (K,) log marginal likelihood of the contacts ``j..K-1`` under a robot anywhere
            on the map at contact ``j`` (moved by the odometry since), for each ``j``.
        log_predictive: (K,) log predictive likelihood of each contact under the particles.
        hazard: prior probability that the departure happened before a given contact.

    Returns:
        (probability, the index ``j`` of the most likely departure).
    """
    lp = np.cumsum(np.asarray(log_predictive, dtype=float)[::-1])[::-1]  # the particles' log likelihood of contacts j..K-1
    terms = math.log(hazard) + np.asarray(log_marginals, dtype=float) - lp
    log_odds = float(np.logaddexp.reduce(terms))
    p = float(1.0 / (1.0 + math.exp(-log_odds))) if log_odds > -700 else 0.0
    return p, int(np.argmax(terms))
