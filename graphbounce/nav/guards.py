"""Covariance arithmetic of the navigation loop's consistency guards (numpy only).

A Mahalanobis distance that tolerates a singular covariance, the moment-matched covariance of a
mixture of contact hypotheses about a chosen centre, and the Kalman update of a position covariance
by one contact on a wall face. Frames: map (m); covariances in m^2.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.esdf import ESDF


def mahalanobis2(d: np.ndarray, cov: np.ndarray) -> float:
    """``d^T cov^-1 d`` for a (2,) offset (m) and a (2, 2) covariance (m^2); inf for a singular covariance."""
    d = np.asarray(d, float).reshape(2)
    try:
        return float(d @ np.linalg.solve(np.asarray(cov, float).reshape(2, 2) + np.eye(2) * 1e-12, d))
    except np.linalg.LinAlgError:
        return math.inf


def mixture_cov(points: np.ndarray, costs: np.ndarray, cov: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Moment-matched covariance (2, 2, m^2) of a Gaussian mixture about ``center`` (2,).

    Components: means ``points`` (n, 2), each with covariance ``cov``, weights ``exp(-cost/2)``
    normalised. Returned about ``center`` (not the mixture mean): ``cov + sum w (p - c)(p - c)^T``,
    which covers every component whose weight is not negligible.
    """
    p = np.asarray(points, float).reshape(-1, 2)
    c = np.asarray(costs, float).reshape(-1)
    w = np.exp(-0.5 * (c - c.min()))
    w = w / w.sum()
    d = p - np.asarray(center, float).reshape(1, 2)
    return np.asarray(cov, float).reshape(2, 2) + (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0)


def face_update(esdf: ESDF, cov: np.ndarray, xy: np.ndarray, sigma_d: float) -> np.ndarray:
    """The prior position covariance ``cov`` (2, 2, m^2) after a contact on the face at ``xy`` (map, m):
    the Kalman update of a distance measurement (sigma ``sigma_d`` m) along the face's ESDF normal
    (unchanged where the normal is unclear)."""
    c = np.asarray(cov, float).reshape(2, 2)
    n, _ = esdf.normal(np.asarray(xy, float).reshape(1, 2))
    n = np.asarray(n, float).reshape(2)
    nn = float(np.linalg.norm(n))
    if nn < 0.3:
        return c.copy()
    n = n / nn
    pn = c @ n
    out = c - np.outer(pn, pn) / (float(n @ pn) + sigma_d**2)
    return 0.5 * (out + out.T)
