"""The pose EKF's contact update: one 2-D measurement (contact distance and force direction),
linearised on a face of the map whose normal agrees with the measured force direction, iterated,
and gated on its chi^2 cost with as many degrees of freedom as it has measurement rows.

Frames and units: the state ``s`` is (x, y m, yaw rad in ``map``, then odometry error states), the
force direction ``f`` a unit vector in ``base_link``; the ESDF is the robot-radius inflated map's.
Used by :func:`graphbounce.filters.ekf.localize_ekf` (``contact_update="joint"``).
"""

from __future__ import annotations

import math
from statistics import NormalDist
from typing import TYPE_CHECKING

import numpy as np

from graphbounce.core.esdf import ESDF

if TYPE_CHECKING:
    from graphbounce.filters.ekf import EKFConfig


def _direction_rows(esdf: ESDF, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distance, gradient, normal angle and its position gradient at points (M, 2) in ``map``:
    (d (M,), grad (M, 2), angle (M,) rad, dangle/dp (M, 2) 1/m; NaN angle where |n| < 0.5)."""
    d, g = esdf.query(xy)
    nvec, jac = esdf.normal(xy)
    nx, ny = nvec[:, 0], nvec[:, 1]
    nn = nx * nx + ny * ny
    ok = nn >= 0.25
    ang = np.where(ok, np.arctan2(ny, nx), np.nan)
    safe = np.where(ok, nn, 1.0)
    da = np.stack([(nx * jac[:, 1, 0] - ny * jac[:, 0, 0]) / safe, (nx * jac[:, 1, 1] - ny * jac[:, 0, 1]) / safe], axis=-1)
    return d, g, ang, da


def contact_gate(prob: float, dof: int) -> float:
    """The chi^2 quantile of probability ``prob`` with ``dof`` (1 or 2) degrees of freedom: the bound
    on a contact update's cost (1 dof: the square of the normal quantile of (1 + prob) / 2; 2 dof:
    -2 ln(1 - prob))."""
    if dof == 1:
        return NormalDist().inv_cdf(0.5 * (1.0 + prob)) ** 2
    if dof == 2:
        return -2.0 * math.log1p(-prob)
    raise ValueError(f"contact_gate: dof must be 1 or 2, got {dof}")


def joint_contact_update(esdf: ESDF, s: np.ndarray, P: np.ndarray, f: np.ndarray, cfg: EKFConfig) -> tuple[np.ndarray, np.ndarray, str]:
    """:func:`_joint_contact_once`; a contact whose cost exceeds its gate (:func:`contact_gate`) says the filter's
    covariance is too small for its error (the process noise was under-estimated): with
    ``contact_inflation`` the covariance is scaled by 2 cost / gate (the prior part of the cost
    falls to half the gate; at most ``contact_max_inflation`` in all) and the update retried, up to
    three times; still inconsistent, it is not applied."""
    status = "gated"
    scale = 1.0
    for _ in range(4 if cfg.contact_inflation else 1):
        x, Pn, status, cost, dof = _joint_contact_once(esdf, s, P * scale, f, cfg)
        if status != "gated":
            return x, Pn, status
        grow = min(2.0 * cost / contact_gate(cfg.contact_gate_prob, dof), cfg.contact_max_inflation / scale)
        if grow <= 1.0 + 1e-9:
            break
        scale *= grow
    return s, P, status


def _joint_contact_once(esdf: ESDF, s: np.ndarray, P: np.ndarray, f: np.ndarray,
                        cfg: EKFConfig) -> tuple[np.ndarray, np.ndarray, str, float, int]:
    """One contact as a 2-D measurement of the pose EKF, linearised on a face that agrees with it.

    The measurement: ``r(x) = (ESDF(p), wrap(angle(n(p)) - yaw - angle(f))) = 0`` with ``n`` the
    ESDF normal field, ``f`` the body-frame force direction, R = diag(sigma_d^2, sigma_f^2). The
    nearest surface to the prediction may belong to another face than the one touched (a corner, a
    drifted estimate): candidate points on a grid over the prediction's position ellipse (out to
    ``contact_search_sigma``) are projected onto the surface, and the one of least cost (prior
    Mahalanobis distance plus the direction residual whitened by sigma_f^2 + P_yaw) is the first
    linearisation point of an iterated EKF update (Gauss-Newton on the MAP cost). The update is
    applied only when its cost, ``(x - x0)' P^-1 (x - x0) + r(x)' R^-1 r(x)`` (chi^2 with 2 dof for a
    consistent filter, with as many dof as measurement rows), is at most :func:`contact_gate` of
    ``contact_gate_prob`` and that dof. The direction row is dropped where the normal
    is undefined (medial axes) or its residual exceeds ``direction_gate``.

    Args:
        esdf: the map's ESDF.
        s: (D,) state (x, y, yaw, error states...); P: (D, D) covariance.
        f: (2,) unit force direction in ``base_link``.
        cfg: sigma_d, sigma_f, direction_gate, contact_search_sigma, contact_gate_prob, contact_iterations, min_grad_norm.

    Returns:
        (s, P, status, cost, dof): status "used", "flat" (no usable ESDF gradient anywhere searched) or
        "gated"; cost the chi^2 cost (inf when flat); dof its measurement rows (1 or 2; 0 when flat).
    """
    dim = s.shape[0]
    fa = math.atan2(float(f[1]), float(f[0]))
    pxy = P[:2, :2]
    try:
        lxy = np.linalg.cholesky(pxy + 1e-12 * np.eye(2))
    except np.linalg.LinAlgError:
        lxy = np.diag(np.sqrt(np.maximum(np.diag(pxy), 1e-12)))
    m = cfg.contact_search_sigma
    u = np.linspace(-m, m, 11)
    uu = np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2)
    uu = uu[np.einsum("ij,ij->i", uu, uu) <= m * m + 1e-9]
    cand = s[:2] + uu @ lxy.T
    d, g, _, _ = _direction_rows(esdf, cand)
    gn = np.hypot(g[:, 0], g[:, 1])
    good = gn >= cfg.min_grad_norm
    if not np.any(good):
        return s, P, "flat", math.inf, 0
    cand, d, g, gn = cand[good], d[good], g[good], gn[good]
    q = cand - (d / gn)[:, None] * (g / gn[:, None])  # one Newton step onto the surface
    dq, gq, aq, _ = _direction_rows(esdf, q)
    ipxy = np.linalg.inv(pxy + 1e-12 * np.eye(2))
    e = q - s[:2]
    res_a = np.where(np.isnan(aq), 0.0, (aq - s[2] - fa + np.pi) % (2 * np.pi) - np.pi)
    cost = np.einsum("ij,jk,ik->i", e, ipxy, e) + dq * dq / (cfg.sigma_d**2 + 1e-12) \
        + np.where(np.isnan(aq), 0.0, res_a * res_a / (cfg.sigma_f**2 + P[2, 2]))
    best = int(np.argmin(cost))
    # how much the normal varies over the plausible contact points of this face (prior-weighted,
    # direction within the gate): a curved or interpolated normal field measures the heading less
    mahal = np.einsum("ij,jk,ik->i", e, ipxy, e)
    face = ~np.isnan(aq) & (np.abs(res_a) <= cfg.direction_gate)
    var_n = 0.0
    if cfg.normal_spread and np.count_nonzero(face) > 1:
        w = np.exp(-0.5 * (mahal[face] - mahal[face].min()))
        w /= w.sum()
        ra = res_a[face]
        var_n = float(w @ (ra - w @ ra) ** 2)
    x0 = s.copy()
    x = s.copy()
    x[:2] = q[best]
    rvar = np.array([cfg.sigma_d**2, cfg.sigma_f**2 + var_n])
    H = K = r = None
    use_dir = False
    for _ in range(cfg.contact_iterations):
        dd, gg, aa, da = _direction_rows(esdf, x[None, :2])
        if math.hypot(float(gg[0, 0]), float(gg[0, 1])) < cfg.min_grad_norm:
            break
        res = float((aa[0] - x[2] - fa + np.pi) % (2 * np.pi) - np.pi) if not np.isnan(aa[0]) else math.nan
        use_dir = math.isfinite(res) and abs(res) <= cfg.direction_gate
        rows = 2 if use_dir else 1
        H = np.zeros((rows, dim))
        H[0, :2] = gg[0]
        r = np.array([float(dd[0])] + ([res] if use_dir else []))
        if use_dir:
            if cfg.normal_jacobian:
                H[1, :2] = da[0]
            H[1, 2] = -1.0
        R = np.diag(rvar[:rows])
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T
        x = x0 + K @ (-r - H @ (x0 - x))
    if H is None or K is None:
        return s, P, "flat", math.inf, 0
    # the MAP cost at the solution: prior Mahalanobis plus whitened residuals
    dd, _, aa, _ = _direction_rows(esdf, x[None, :2])
    rr = [float(dd[0]) ** 2 / rvar[0]]
    if use_dir and not np.isnan(aa[0]):
        ra = float((aa[0] - x[2] - fa + np.pi) % (2 * np.pi) - np.pi)
        rr.append(ra * ra / rvar[1])
    dx = x - x0
    try:
        prior = float(dx @ np.linalg.solve(P, dx))
    except np.linalg.LinAlgError:
        prior = float(dx @ np.linalg.pinv(P) @ dx)
    cost = prior + sum(rr)
    dof = H.shape[0]
    if cost > contact_gate(cfg.contact_gate_prob, dof):
        return s, P, "gated", cost, dof
    ikh = np.eye(dim) - K @ H
    R = np.diag(rvar[:dof])
    P = ikh @ P @ ikh.T + K @ R @ K.T
    return x, 0.5 * (P + P.T), "used", cost, dof
