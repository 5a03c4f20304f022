"""Collision residuals on the ESDF as pure numpy functions with analytic Jacobians.

Each function takes a state (a ``Point2`` position or a ``Pose2`` as (x, y, theta), map frame,
metres/radians), the ESDF and the measurement, and returns ``(error, jacobian)`` with the
*unwhitened* error (shape ``(e,)``) and its Jacobian with respect to the state's tangent
(shape ``(e, 2)`` for a ``Point2``, ``(e, 3)`` for a ``Pose2``). The ``Pose2`` tangent is gtsam's
(vx, vy, omega) in the **body** frame, so a map-frame position Jacobian ``G`` becomes
``G @ R(theta)`` in the first two columns.

Residuals (paper Sec. III-A, and its Fig. 3b "collisionless" case):

* contact distance: ``e = ESDF(p)`` (zero at a contact);
* contact normal: ``e = g(|n|) * (n(p)/|n(p)| - R(theta) f)`` with ``n`` the ESDF normal field and
  ``f`` the measured force direction in ``base_link``; ``g`` is a smooth gate that fades the
  residual (and its Jacobian) to zero where the normal field collapses (medial axes, ``|n|`` small),
  because there the normal direction carries no information and its derivative explodes;
* free space: ``e = min(ESDF(p) - margin, 0)`` (one-sided, zero while the robot is outside obstacles).
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.types import FloatArray

# Normal-field gate: residual weight 0 for |n| <= GATE_LO, 1 for |n| >= GATE_HI, C1 smoothstep between.
GATE_LO = 0.3
GATE_HI = 0.7


def _gate(nrm: float) -> tuple[float, float]:
    """Smoothstep weight g(|n|) in [0, 1] and its derivative dg/d|n|."""
    if nrm <= GATE_LO:
        return 0.0, 0.0
    if nrm >= GATE_HI:
        return 1.0, 0.0
    w = GATE_HI - GATE_LO
    u = (nrm - GATE_LO) / w
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / w


def _pose_jacobian(jp: FloatArray, theta: float, jtheta: FloatArray | None = None) -> FloatArray:
    """(e, 3) Pose2 tangent Jacobian from a map-frame position Jacobian ``jp`` (e, 2) and a d/dtheta column."""
    c, s = math.cos(theta), math.sin(theta)
    out = np.empty((jp.shape[0], 3))
    out[:, 0] = jp[:, 0] * c + jp[:, 1] * s
    out[:, 1] = -jp[:, 0] * s + jp[:, 1] * c
    out[:, 2] = 0.0 if jtheta is None else jtheta
    return out


# --- contact distance ------------------------------------------------------------------------------
def contact_distance_residual_point(p: FloatArray, esdf: ESDF) -> tuple[FloatArray, FloatArray]:
    """ESDF(p) = 0 at a contact. Args: p (2,) map frame (m). Returns e (1,) m, J (1, 2)."""
    d, gx, gy = esdf.query_scalar(float(p[0]), float(p[1]))
    return np.array([d]), np.array([[gx, gy]])


def contact_distance_residual_pose(x: FloatArray, esdf: ESDF) -> tuple[FloatArray, FloatArray]:
    """ESDF of a Pose2's position. Args: x (3,) = (x, y, theta) map frame. Returns e (1,), J (1, 3)."""
    e, jp = contact_distance_residual_point(x[:2], esdf)
    return e, _pose_jacobian(jp, float(x[2]))


# --- contact normal --------------------------------------------------------------------------------
def _normal_core(p: FloatArray, theta: float, f_body: FloatArray, esdf: ESDF) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Normal residual (2,), its map-frame position Jacobian (2, 2) and heading column (2,)."""
    nx, ny, j00, j01, j10, j11 = esdf.normal_scalar(float(p[0]), float(p[1]))
    c, s = math.cos(theta), math.sin(theta)
    mx = c * f_body[0] - s * f_body[1]
    my = s * f_body[0] + c * f_body[1]
    nrm = math.hypot(nx, ny)
    g, dg = _gate(nrm)
    if g == 0.0:
        return np.zeros(2), np.zeros((2, 2)), np.zeros(2)
    ux, uy = nx / nrm, ny / nrm
    rx, ry = ux - mx, uy - my
    # d(g * (u - m))/dn = g (I - u u^T)/|n| + (u - m) dg u^T
    dn = np.array(
        [
            [g * (1.0 - ux * ux) / nrm + rx * dg * ux, g * (-ux * uy) / nrm + rx * dg * uy],
            [g * (-uy * ux) / nrm + ry * dg * ux, g * (1.0 - uy * uy) / nrm + ry * dg * uy],
        ]
    )
    jn = np.array([[j00, j01], [j10, j11]])
    # dm/dtheta = (-my, mx), residual has -m
    return np.array([g * rx, g * ry]), dn @ jn, np.array([g * my, -g * mx])


def contact_normal_residual_point(
    p: FloatArray, esdf: ESDF, f_body: FloatArray, theta: float
) -> tuple[FloatArray, FloatArray]:
    """Normal field at p matches the force direction rotated by a *known* heading (Point2 state).

    Args:
        p: (2,) map-frame position (m).
        esdf: the ESDF.
        f_body: (2,) unit force direction in ``base_link`` (outward obstacle normal as measured).
        theta: heading used to rotate ``f_body`` into the map (rad), e.g. from odometry.

    Returns:
        e (2,) (unitless), J (2, 2) with respect to p.
    """
    e, jp, _ = _normal_core(np.asarray(p, float), theta, np.asarray(f_body, float), esdf)
    return e, jp


def contact_normal_residual_pose(x: FloatArray, esdf: ESDF, f_body: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Normal field at a Pose2's position matches ``R(theta) f_body`` (constrains heading too).

    Args:
        x: (3,) pose (x, y, theta) in the map frame.
        esdf: the ESDF.
        f_body: (2,) unit force direction in ``base_link``.

    Returns:
        e (2,), J (2, 3) with respect to the Pose2 tangent (vx, vy, omega).
    """
    x = np.asarray(x, float)
    e, jp, jt = _normal_core(x[:2], float(x[2]), np.asarray(f_body, float), esdf)
    return e, _pose_jacobian(jp, float(x[2]), jt)


# --- free space ------------------------------------------------------------------------------------
def free_space_residual_point(p: FloatArray, esdf: ESDF, margin: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """One-sided: e = min(ESDF(p) - margin, 0). Args: p (2,) map frame (m). Returns e (1,) m, J (1, 2)."""
    d, gx, gy = esdf.query_scalar(float(p[0]), float(p[1]))
    if d >= margin:
        return np.zeros(1), np.zeros((1, 2))
    return np.array([d - margin]), np.array([[gx, gy]])


def free_space_residual_pose(x: FloatArray, esdf: ESDF, margin: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """One-sided free-space residual of a Pose2's position. Returns e (1,), J (1, 3)."""
    e, jp = free_space_residual_point(np.asarray(x[:2], float), esdf, margin)
    return e, _pose_jacobian(jp, float(x[2]))
