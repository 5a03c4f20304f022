"""Contact hypotheses: where on the map can the robot be when a contact with force ``f`` is felt?

At a corner or round obstacle one contact admits several plausible positions, and a Gauss-Newton
step from the odometry prediction can lock into the wrong one. Before a contact enters the graph
we grid-search the prediction's 3-sigma region for poses that satisfy the contact (ESDF = 0, ESDF
normal along ``R(theta) f``) and score each by the prediction's Mahalanobis distance plus the
contact terms, with the heading optimised in closed form. The best hypothesis initialises the
contact keyframe; distinct runner-up minima are returned as alternatives (the batch smoother
re-solves from them and keeps the lowest total error).

Per face: :func:`face_hypotheses` keeps the best hypothesis of each distinct wall face (faces
differ by their outward normal or by their offset along it), so that after a contact the runner-up
*face* and its cost are known; :func:`pose_cost` scores any position (e.g. where a smoother
converged) on the same scale, so a caller can tell that the estimate slid onto a face the
prediction explains worse than the best one. Frames: map (m, rad); costs in chi^2 units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from factors.residuals import GATE_LO
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import wrap_angle
from graphbounce.core.types import FloatArray


@dataclass(frozen=True)
class Hypothesis:
    """A candidate contact pose. pose (3,) map frame (m, rad); cost: negative log-likelihood (chi^2 units)."""

    pose: FloatArray
    cost: float


def grid_step(esdf: ESDF, pos_cov: FloatArray, n_sigma: float = 3.5, max_points: int = 4000) -> float:
    """Grid spacing (m) of :func:`contact_hypotheses` for a prediction with position covariance ``pos_cov`` (m^2)."""
    cov = np.asarray(pos_cov, float) + np.eye(2) * 1e-8
    half = n_sigma * math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 1e-8))
    half = max(half, 2.0 * esdf.map.resolution)
    return max(esdf.map.resolution * 0.5, 2.0 * half / math.sqrt(max_points))


def _costs(esdf: ESDF, pts: np.ndarray, pred_pose: FloatArray, cov: np.ndarray, yaw_var: float, f_body: FloatArray,
           sigma_d: float, sigma_n: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Cost (n,) and optimal heading (n,) of a contact at each position ``pts`` (n, 2)."""
    p0 = np.asarray(pred_pose[:2], float)
    d, _ = esdf.query(pts)
    n, _ = esdf.normal(pts)
    e = pts - p0
    info = np.linalg.inv(cov)
    maha = np.einsum("ni,ij,nj->n", e, info, e)
    sd2 = sigma_d**2 + (0.5 * step) ** 2  # grid quantisation
    cost_d = d**2 / sd2
    nrm = np.linalg.norm(n, axis=-1)
    phi_n = np.arctan2(n[:, 1], n[:, 0])
    phi_f = math.atan2(float(f_body[1]), float(f_body[0]))
    theta_req = phi_n - phi_f
    dth = wrap_angle(theta_req - float(pred_pose[2]))
    sa2 = sigma_n**2
    cost_a = np.where(nrm > GATE_LO, dth**2 / (yaw_var + sa2), 9.0)
    theta = float(pred_pose[2]) + np.where(nrm > GATE_LO, yaw_var / (yaw_var + sa2) * dth, 0.0)
    return maha + cost_d + cost_a, theta


def contact_hypotheses(
    esdf: ESDF,
    pred_pose: FloatArray,
    pos_cov: FloatArray,
    yaw_var: float,
    f_body: FloatArray,
    sigma_d: float,
    sigma_n: float,
    n_sigma: float = 3.5,
    max_points: int = 4000,
    separation: float = 0.25,
    max_alternatives: int = 3,
    alt_cost_gap: float = 6.0,
) -> list[Hypothesis]:
    """Candidate poses for a contact, best first.

    Args:
        esdf: the ESDF.
        pred_pose: (3,) predicted pose (map frame).
        pos_cov: (2, 2) predicted position covariance, map frame (m^2).
        yaw_var: predicted heading variance (rad^2).
        f_body: (2,) unit force direction in ``base_link``.
        sigma_d: contact distance sigma (m); sigma_n: normal direction sigma (rad).
        n_sigma: search half-width in sigmas of the largest axis.
        max_points: grid size cap (the step grows beyond it).
        separation: minimum distance (m) between returned hypotheses.
        max_alternatives: alternatives returned besides the best.
        alt_cost_gap: keep alternatives whose cost is within this of the best.

    Returns:
        list of :class:`Hypothesis`, best first (at least the best one).
    """
    p0 = np.asarray(pred_pose[:2], float)
    cov = np.asarray(pos_cov, float) + np.eye(2) * 1e-8
    half = n_sigma * math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 1e-8))
    half = max(half, 2.0 * esdf.map.resolution)
    step = grid_step(esdf, pos_cov, n_sigma, max_points)
    ax = np.arange(-half, half + 0.5 * step, step)
    gx, gy = np.meshgrid(ax, ax, indexing="xy")
    pts = np.stack([p0[0] + gx.ravel(), p0[1] + gy.ravel()], axis=-1)
    cost, theta = _costs(esdf, pts, pred_pose, cov, yaw_var, f_body, sigma_d, sigma_n, step)
    order = np.argsort(cost)
    out: list[Hypothesis] = []
    for i in order:
        if cost[i] > cost[order[0]] + alt_cost_gap or len(out) > max_alternatives:
            break
        if all(np.hypot(*(pts[i] - h.pose[:2])) >= separation for h in out):
            out.append(Hypothesis(np.array([pts[i, 0], pts[i, 1], float(wrap_angle(theta[i]))]), float(cost[i])))
    return out


def pose_cost(esdf: ESDF, pred_pose: FloatArray, pos_cov: FloatArray, yaw_var: float, f_body: FloatArray,
              sigma_d: float, sigma_n: float, position: FloatArray, step: float = 0.0) -> float:
    """The cost :func:`contact_hypotheses` gives a contact at ``position`` (2,, map, m; heading
    optimised), with the distance term widened by the grid quantisation of ``step`` (m) so that it
    compares with the costs of a grid search of that spacing."""
    cov = np.asarray(pos_cov, float) + np.eye(2) * 1e-8
    pts = np.asarray(position, float)[:2].reshape(1, 2)
    cost, _ = _costs(esdf, pts, pred_pose, cov, yaw_var, f_body, sigma_d, sigma_n, step)
    return float(cost[0])


def same_face(esdf: ESDF, a: FloatArray, b: FloatArray, angle_deg: float = 25.0, offset: float = 0.08) -> bool:
    """Whether contact positions ``a`` and ``b`` (map, m) lie on one wall face: ESDF normals within
    ``angle_deg`` of each other and ``b`` within ``offset`` (m) of ``a``'s face plane along the normal."""
    pts = np.array([np.asarray(a, float)[:2], np.asarray(b, float)[:2]])
    n, _ = esdf.normal(pts)
    nn = np.linalg.norm(n, axis=-1)
    if float(nn.min()) < GATE_LO:
        return bool(np.hypot(*(pts[1] - pts[0])) < offset)  # no clear normal: same only if coincident
    u = n / nn[:, None]
    d, _ = esdf.query(pts)
    # each point's surface foot: the point moved back along its normal by its distance
    foot = pts - d[:, None] * u
    return bool(float(u[0] @ u[1]) >= math.cos(math.radians(angle_deg)) and abs(float(u[0] @ (foot[1] - foot[0]))) <= offset)


def face_hypotheses(esdf: ESDF, hyps: list[Hypothesis], angle_deg: float = 25.0, offset: float = 0.08) -> list[Hypothesis]:
    """The best hypothesis of each distinct face among ``hyps`` (best first in, best first out):
    a hypothesis on the same face (:func:`same_face`) as a better one is dropped."""
    out: list[Hypothesis] = []
    for h in sorted(hyps, key=lambda h: h.cost):
        if not any(same_face(esdf, k.pose, h.pose, angle_deg, offset) for k in out):
            out.append(h)
    return out
