"""Thin ``gtsam.CustomFactor`` wrappers around the numpy residuals of :mod:`factors.residuals`.

Each factory binds the ESDF and the measurement, reads the variable from ``values``, calls the
residual, and hands the Jacobians to gtsam through :func:`factors.checks.set_jacobians` (shape
checked first; gtsam 4.3 segfaults on a wrong shape). ``kind="pose"`` (default) makes a factor on a
``Pose2`` key, ``kind="point"`` on a ``Point2`` key (the paper's state).

Cost: a CustomFactor callback costs many times a native factor and gtsam copies all Values into every call;
keep these to contacts and near-obstacle keyframes (the smoother does).
"""

from __future__ import annotations

import math
from typing import Any

import gtsam
import numpy as np

from factors import residuals as R
from factors.checks import set_jacobians
from graphbounce.core.esdf import ESDF
from graphbounce.core.types import FloatArray
from graphbounce.errors import ConfigError

_KINDS = ("pose", "point")


def robust_noise(sigmas: float | FloatArray, dim: int, robust: str | None = "huber", k: float = 1.345) -> Any:
    """Diagonal noise model, optionally wrapped in a robust M-estimator.

    Args:
        sigmas: 1-sigma per component (or one for all), in the error's units.
        dim: error dimension.
        robust: "huber", "cauchy" or None (Gaussian).
        k: the M-estimator's threshold in whitened units (sigmas).
    """
    s = np.broadcast_to(np.asarray(sigmas, dtype=float), (dim,)).copy()
    base = gtsam.noiseModel.Diagonal.Sigmas(s)
    if robust is None:
        return base
    if robust == "huber":
        est = gtsam.noiseModel.mEstimator.Huber.Create(k)
    elif robust == "cauchy":
        est = gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    else:
        raise ConfigError(f"robust noise: expected 'huber', 'cauchy' or None, got {robust!r}")
    return gtsam.noiseModel.Robust.Create(est, base)


def _state(values: Any, key: int, kind: str) -> np.ndarray:
    if kind == "pose":
        p = values.atPose2(key)
        return np.array([p.x(), p.y(), p.theta()])
    return np.asarray(values.atPoint2(key), dtype=float)


def _check_kind(kind: str) -> int:
    if kind not in _KINDS:
        raise ConfigError(f"factor kind: expected one of {_KINDS}, got {kind!r}")
    return 3 if kind == "pose" else 2


def contact_distance_factor(key: int, esdf: ESDF, noise: Any, kind: str = "pose") -> gtsam.CustomFactor:
    """ESDF(position(key)) = 0: the robot centre touches the inflated obstacle (1-D error, m)."""
    dim = _check_kind(kind)
    fn = R.contact_distance_residual_pose if kind == "pose" else R.contact_distance_residual_point

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        e, j = fn(_state(values, key, kind), esdf)
        return set_jacobians(H, [j], e, [dim], "contact_distance")

    return gtsam.CustomFactor(noise, [key], error)


def contact_normal_factor(
    key: int, esdf: ESDF, f_body: FloatArray, noise: Any, kind: str = "pose", theta: float | None = None
) -> gtsam.CustomFactor:
    """ESDF normal at position(key) matches the force direction ``f_body`` (base_link) rotated to map.

    Args:
        key: variable key.
        esdf: the ESDF.
        f_body: (2,) force direction in ``base_link`` (normalised here).
        noise: 2-D noise model (unitless; ~angle error in rad).
        kind: "pose" (heading estimated) or "point" (heading ``theta`` given).
        theta: heading (rad) for the Point2 variant, e.g. odometry's.
    """
    dim = _check_kind(kind)
    f = np.asarray(f_body, dtype=float)
    f = f / max(float(np.linalg.norm(f)), 1e-12)
    if kind == "point" and theta is None:
        raise ConfigError("contact_normal_factor(kind='point') needs the heading theta (rad)")

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        x = _state(values, key, kind)
        if kind == "pose":
            e, j = R.contact_normal_residual_pose(x, esdf, f)
        else:
            e, j = R.contact_normal_residual_point(x, esdf, f, float(theta))  # type: ignore[arg-type]
        return set_jacobians(H, [j], e, [dim], "contact_normal")

    return gtsam.CustomFactor(noise, [key], error)


def free_space_factor(key: int, esdf: ESDF, noise: Any, margin: float = 0.0, kind: str = "pose") -> gtsam.CustomFactor:
    """One-sided: zero while ESDF(position(key)) >= margin, penalises ESDF - margin < 0 (m)."""
    dim = _check_kind(kind)
    fn = R.free_space_residual_pose if kind == "pose" else R.free_space_residual_point

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        e, j = fn(_state(values, key, kind), esdf, margin)
        return set_jacobians(H, [j], e, [dim], "free_space")

    return gtsam.CustomFactor(noise, [key], error)


def _calibrated_between_eval(xi: gtsam.Pose2, xj: gtsam.Pose2, c: np.ndarray, z0: gtsam.Pose2, jac: np.ndarray,
                             jacobians: bool) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """Error ``Log((Z0 Exp(J c))^-1 X_i^-1 X_j)`` (3,) and, if ``jacobians``, its Jacobians
    (3x3, 3x3, 3xm) with respect to X_i, X_j (right tangent) and c."""
    h1 = np.zeros((3, 3), order="F")
    h2 = np.zeros((3, 3), order="F")
    b = xi.between(xj, h1, h2)
    he = np.zeros((3, 3), order="F")
    zc = z0.compose(gtsam.Pose2.Expmap(jac @ c, he))
    hz = np.zeros((3, 3), order="F")
    hb = np.zeros((3, 3), order="F")
    ee = zc.between(b, hz, hb)
    hl = np.zeros((3, 3), order="F")
    e = np.asarray(gtsam.Pose2.Logmap(ee, hl), dtype=float)
    if not jacobians:
        return e, None
    lb = hl @ hb
    return e, [lb @ h1, lb @ h2, hl @ hz @ he @ jac]


def _se2_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """Product of two 3x3 matrices of the form [[a0, a1, a2], [a3, a4, a5], [0, 0, 1]] (the Pose2
    adjoints, Expmap and Logmap derivatives), each stored as its top two rows."""
    return (a[0] * b[0] + a[1] * b[3], a[0] * b[1] + a[1] * b[4], a[0] * b[2] + a[1] * b[5] + a[2],
            a[3] * b[0] + a[4] * b[3], a[3] * b[1] + a[4] * b[4], a[3] * b[2] + a[4] * b[5] + a[5])


def _between_scalar(ax: float, ay: float, at: float, bx: float, by: float, bt: float) -> tuple[float, float, float]:
    """``a^-1 b`` of two Pose2 (x, y, theta), the angle wrapped to [-pi, pi)."""
    c, s = math.cos(at), math.sin(at)
    dx, dy = bx - ax, by - ay
    return c * dx + s * dy, -s * dx + c * dy, (bt - at + math.pi) % (2.0 * math.pi) - math.pi


def _ad_inv(x: float, y: float, t: float) -> tuple[float, ...]:
    """Top rows of ``Ad(p^-1)`` of the Pose2 p = (x, y, t)."""
    c, s = math.cos(t), math.sin(t)
    ix, iy = -(c * x + s * y), -(-s * x + c * y)
    return (c, s, iy, -s, c, -ix)


def _exp_coeffs(t: float) -> tuple[float, float, float, float]:
    """sin t / t, (1 - cos t) / t, (t - sin t) / t^2, (1 - cos t) / t^2 (series below |t| 1e-5)."""
    if abs(t) < 1e-5:
        return 1.0 - t * t / 6.0, t / 2.0 - t**3 / 24.0, t / 6.0, 0.5 - t * t / 24.0
    s, c = math.sin(t), math.cos(t)
    return s / t, (1.0 - c) / t, (t - s) / (t * t), (1.0 - c) / (t * t)


def _calibrated_between_fast(xi: gtsam.Pose2, xj: gtsam.Pose2, c: np.ndarray, z0: tuple[float, float, float],
                             jac: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """:func:`_calibrated_between_eval` with Jacobians in scalar arithmetic (the same algebra:
    ``b = X_i^-1 X_j``, ``zc = Z0 Exp(J c)``, ``e = Log(zc^-1 b)``; ``H_i = -L Ad(b^-1)``, ``H_j = L``,
    ``H_c = -L Ad((zc^-1 b)^-1) Jr(J c) J`` with ``L`` the Logmap derivative ``Jr(e)^-1``): the odometry
    factor's callback runs at every relinearization of a smoother window, and a dozen small numpy
    and gtsam calls cost more than the arithmetic. The error equals it to rounding; the Jacobians
    equal central differences, and gtsam's where its ``Pose2.LogmapDerivative`` is accurate (it
    loses accuracy at rotation errors of about 1e-5 to 1e-4 rad; tested against both)."""
    bx, by, bt = _between_scalar(xi.x(), xi.y(), xi.theta(), xj.x(), xj.y(), xj.theta())
    vx, vy, vt = (jac @ c).tolist()
    a, b, p, q = _exp_coeffs(vt)
    ex, ey = a * vx - b * vy, b * vx + a * vy  # Exp(v)
    he = (a, b, vx * p - vy * q, -b, a, vx * q + vy * p)  # Jr(v)
    zt, cz, sz = z0[2], math.cos(z0[2]), math.sin(z0[2])
    zx, zy = z0[0] + cz * ex - sz * ey, z0[1] + sz * ex + cz * ey
    zt = (zt + vt + math.pi) % (2.0 * math.pi) - math.pi  # zc = Z0 Exp(v)
    ux, uy, ut = _between_scalar(zx, zy, zt, bx, by, bt)  # zc^-1 b
    a, b, p, q = _exp_coeffs(ut)
    d = a * a + b * b
    e0, e1 = (a * ux + b * uy) / d, (-b * ux + a * uy) / d  # Logmap
    r0, r1 = e0 * p - e1 * q, e0 * q + e1 * p  # Jr(e) = [[a, b, r0], [-b, a, r1], [0, 0, 1]]
    m = (a / d, -b / d, b / d, a / d)  # inverse of its 2x2 block
    hl = (m[0], m[1], -(m[0] * r0 + m[1] * r1), m[2], m[3], -(m[2] * r0 + m[3] * r1))
    hi = _se2_mul(hl, _ad_inv(bx, by, bt))
    hc = _se2_mul(_se2_mul(hl, _ad_inv(ux, uy, ut)), he)
    e = np.array([e0, e1, ut])
    h_i = np.array([[-hi[0], -hi[1], -hi[2]], [-hi[3], -hi[4], -hi[5]], [0.0, 0.0, -1.0]])
    h_j = np.array([[hl[0], hl[1], hl[2]], [hl[3], hl[4], hl[5]], [0.0, 0.0, 1.0]])
    h_c = -np.array([[hc[0], hc[1], hc[2]], [hc[3], hc[4], hc[5]], [0.0, 0.0, 1.0]]) @ jac
    return e, [h_i, h_j, h_c]


def _calib_jac(calib_jac: FloatArray) -> np.ndarray:
    jac = np.ascontiguousarray(np.asarray(calib_jac, dtype=float))
    if jac.ndim != 2 or jac.shape[0] != 3:
        raise ConfigError(f"calibrated_between_factor: calib_jac must be (3, m), got {jac.shape}")
    return jac


def calibrated_between_factor(
    key_i: int, key_j: int, key_c: int, delta: FloatArray, calib_jac: FloatArray, noise: Any
) -> gtsam.CustomFactor:
    """Preintegrated odometry between two Pose2 keyframes with odometry calibration corrections.

    The measured relative pose is corrected to first order by the calibration vector ``c`` (m,):
    ``Z(c) = Z0 * Exp(J c)`` with ``J`` the preintegrated Jacobian of the relative pose with respect
    to the corrections (see :class:`graphbounce.smoother.preintegration.Preintegrator`). Error:
    ``Log(Z(c)^-1 * X_i^-1 * X_j)`` (3,), exactly ``gtsam.BetweenFactorPose2``'s at ``c = 0``.

    Args:
        key_i, key_j: Pose2 keys; key_c: the calibration vector key (gtsam Vector of length m).
        delta: (3,) preintegrated relative pose Z0 (x, y, yaw) in X_i's body frame.
        calib_jac: (3, m) d Z / d c in Z's right tangent.
        noise: 3-D noise model (the propagated odometry covariance).
    """
    z0 = (float(delta[0]), float(delta[1]), float(delta[2]))
    jac = _calib_jac(calib_jac)
    m = jac.shape[1]

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        c = np.asarray(values.atVector(key_c), dtype=float)
        e, hs = _calibrated_between_fast(values.atPose2(key_i), values.atPose2(key_j), c, z0, jac)
        return set_jacobians(H, hs, e, [3, 3, m], "calibrated_between")

    return gtsam.CustomFactor(noise, [key_i, key_j, key_c], error)


def calibrated_between_linear(
    key_i: int, key_j: int, key_c: int, delta: FloatArray, calib_jac: FloatArray, noise: gtsam.noiseModel.Gaussian,
    xi: gtsam.Pose2, c: FloatArray, xj: gtsam.Pose2 | None = None, point: gtsam.Values | None = None,
) -> gtsam.LinearContainerFactor:
    """:func:`calibrated_between_factor` linearized at ``X_i = xi``, ``c`` and ``X_j = xj`` (default:
    the calibrated prediction ``xi * Z0 * Exp(J c)``, zero error), as a native ``LinearContainerFactor``.

    Its whitened Jacobians and right-hand side are those gtsam's linearization of the CustomFactor
    gives at that point (``R H``, ``-R e`` with ``R`` the noise model's square-root information);
    away from it gtsam evaluates it natively through the local coordinates of the linearization
    point, so an optimizer or iSAM2 never calls back into Python for it.

    Args:
        key_i, key_j, key_c, delta, calib_jac: as :func:`calibrated_between_factor`.
        noise: its Gaussian noise model (no robust kernel).
        xi, c, xj: the linearization point (Pose2, (m,), Pose2).
        point: Values holding exactly that point at the three keys (and maybe others: the factor
            keeps only its own); saves building a Values per factor when many share one.
    """
    z0 = gtsam.Pose2(float(delta[0]), float(delta[1]), float(delta[2]))
    jac = _calib_jac(calib_jac)
    cv = np.asarray(c, dtype=float).reshape(-1)
    if cv.shape[0] != jac.shape[1]:
        raise ConfigError(f"calibrated_between_linear: c must have {jac.shape[1]} entries, got {cv.shape[0]}")
    if xj is None:
        xj = xi.compose(z0.compose(gtsam.Pose2.Expmap(jac @ cv)))
    e, hs = _calibrated_between_eval(xi, xj, cv, z0, jac, True)
    assert hs is not None
    r = np.asarray(noise.R())
    if point is None:
        point = gtsam.Values()
        point.insert(key_i, xi)
        point.insert(key_j, xj)
        point.insert(key_c, cv)
    jf = gtsam.JacobianFactor(key_i, r @ hs[0], key_j, r @ hs[1], key_c, r @ hs[2], -(r @ e), gtsam.noiseModel.Unit.Create(3))
    return gtsam.LinearContainerFactor(jf, point)


def _adjoint(p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) ``Pose2.AdjointMap`` of poses (N, 3)."""
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    a = np.zeros((len(p), 3, 3))
    a[:, 0, 0], a[:, 0, 1], a[:, 0, 2] = c, -s, p[:, 1]
    a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = s, c, -p[:, 0]
    a[:, 2, 2] = 1.0
    return a


def _expmap_jr(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Pose2.Expmap`` (N, 3) of tangent vectors ``v`` (N, 3) and its right Jacobian (N, 3, 3)
    (``Pose2.ExpmapDerivative``); series expansions below |theta| 1e-5."""
    x, y, t = v[:, 0], v[:, 1], v[:, 2]
    small = np.abs(t) < 1e-5
    ts = np.where(small, 1.0, t)
    s, c = np.sin(t), np.cos(t)
    a = np.where(small, 1.0 - t * t / 6.0, s / ts)  # sin t / t
    b = np.where(small, t / 2.0 - t**3 / 24.0, (1.0 - c) / ts)  # (1 - cos t) / t
    p = np.where(small, t / 6.0, (t - s) / ts**2)  # (t - sin t) / t^2
    q = np.where(small, 0.5 - t * t / 24.0, (1.0 - c) / ts**2)  # (1 - cos t) / t^2
    pose = np.stack([a * x - b * y, b * x + a * y, t], axis=1)
    j = np.zeros((len(v), 3, 3))
    j[:, 0, 0], j[:, 0, 1], j[:, 0, 2] = a, b, x * p - y * q
    j[:, 1, 0], j[:, 1, 1], j[:, 1, 2] = -b, a, x * q + y * p
    j[:, 2, 2] = 1.0
    return pose, j


def _logmap(p: np.ndarray) -> np.ndarray:
    """``Pose2.Logmap`` (N, 3) of poses (N, 3)."""
    x, y, t = p[:, 0], p[:, 1], p[:, 2]
    small = np.abs(t) < 1e-5
    ts = np.where(small, 1.0, t)
    # inverse of V = [[a, -b], [b, a]] (the translation part of Expmap): V^-1 = [[a, b], [-b, a]] / (a^2 + b^2)
    a = np.where(small, 1.0 - t * t / 6.0, np.sin(t) / ts)
    b = np.where(small, t / 2.0 - t**3 / 24.0, (1.0 - np.cos(t)) / ts)
    d = a * a + b * b
    return np.stack([(a * x + b * y) / d, (-b * x + a * y) / d, t], axis=1)


def calibrated_between_linear_many(
    keys_i: list[int], keys_j: list[int], key_c: int, deltas: FloatArray, calib_jacs: FloatArray, covs: FloatArray,
    xi: FloatArray, c: FloatArray, xj: FloatArray, point: gtsam.Values,
) -> list[gtsam.LinearContainerFactor]:
    """:func:`calibrated_between_linear` of N betweens at once (the same factors to rounding: the
    pose algebra, Jacobians and noise square roots in vectorised numpy, one native factor each).

    Args:
        keys_i, keys_j: Pose2 keys (N each); key_c: the calibration key.
        deltas: (N, 3) preintegrated relative poses; calib_jacs: (N, 3, m); covs: (N, 3, 3) covariances.
        xi, xj: (N, 3) the linearization point of each pair (x, y, yaw); c: (m,) the calibration there.
        point: Values holding that linearization point at every key (each factor keeps its own keys).
    """
    dl = np.asarray(deltas, float).reshape(-1, 3)
    jac = np.asarray(calib_jacs, float)
    cv = np.asarray(c, float).reshape(-1)
    pi, pj = np.asarray(xi, float).reshape(-1, 3), np.asarray(xj, float).reshape(-1, 3)
    n = len(dl)
    if n == 0:
        return []
    if jac.shape != (n, 3, cv.shape[0]):
        raise ConfigError(f"calibrated_between_linear_many: calib_jacs must be ({n}, 3, {cv.shape[0]}), got {jac.shape}")
    from graphbounce.core.geometry import between, compose

    b = between(pi, pj)  # X_i^-1 X_j; d b / d X_i = -Ad(b^-1), d b / d X_j = I
    ev, he = _expmap_jr(jac @ cv)
    zc = compose(dl, ev)  # Z0 Exp(J c); d zc / d Exp = I
    ee = between(zc, b)  # zc^-1 b; d ee / d zc = -Ad(ee^-1), d ee / d b = I
    e = _logmap(ee)
    _, jr = _expmap_jr(e)
    hl = np.linalg.inv(jr)  # LogmapDerivative
    inv_b = between(b, np.zeros_like(b))
    inv_ee = between(ee, np.zeros_like(ee))
    h_i = -hl @ _adjoint(inv_b)
    h_c = -hl @ _adjoint(inv_ee) @ he @ jac
    # square-root information as gtsam's Gaussian.Covariance: R upper with R^T R = cov^-1
    r = np.swapaxes(np.linalg.cholesky(np.linalg.inv(np.asarray(covs, float))), 1, 2)
    a_i, a_j, a_c = r @ h_i, r @ hl, r @ h_c
    rhs = -np.einsum("nij,nj->ni", r, e)
    unit = gtsam.noiseModel.Unit.Create(3)
    return [gtsam.LinearContainerFactor(gtsam.JacobianFactor(keys_i[k], a_i[k], keys_j[k], a_j[k], key_c, a_c[k], rhs[k], unit), point)
            for k in range(n)]
