"""Walls within reach: the ray march on the inflated ESDF and the choice of a wall to bump.

:func:`first_wall_hit` marches the robot centre along a ray until it touches the radius-inflated
map (the one ray march of navigation and of global localization's active bump choice);
:func:`wall_within` picks the nearby wall whose contact removes the most position uncertainty and
that the robot meets wherever in its uncertainty it truly is. Frames: map (m, rad).
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import semi_major_sigma


def first_wall_hit(esdf: ESDF, p: np.ndarray, u: np.ndarray, step: float, rng: float) -> tuple[float, np.ndarray] | None:
    """First contact of the robot centre moving from ``p`` along unit ``u`` (map, m) within ``rng`` m,
    marched in ``step`` m on the radius-inflated ``esdf``: (distance m, unit outward wall normal), or
    None (no wall, a start at or in one, no clear normal)."""
    s = np.arange(1, int(rng / step) + 1) * step
    d = esdf.value(p[None, :] + s[:, None] * u[None, :])
    hit = np.flatnonzero(d <= 0.0)
    if hit.size == 0 or hit[0] < 2:
        return None
    i = int(hit[0])
    dist = float(s[i - 1] + step * d[i - 1] / max(d[i - 1] - d[i], 1e-9))
    n, _ = esdf.normal(p + (dist - step) * u)
    nn = float(np.linalg.norm(n))
    if nn < 0.5:
        return None  # across a medial axis or a corner: no clear normal
    return dist, n / nn


def wall_within(esdf: ESDF, p: np.ndarray, cov: np.ndarray, range_m: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The wall within ``range_m`` of the estimated position ``p`` (2,, map, m) with position
    covariance ``cov`` (2, 2, m^2) to bump for a confirming contact, or None.

    Casts 32 rays from ``p`` through the ESDF (robot-radius inflated, so a ray ends where the robot
    centre touches the wall) up to ``range_m`` plus three standard deviations of the position; keeps
    hits met within 55 degrees of head-on (a clear contact normal) on a wall that parallel rays offset
    by up to two standard deviations of the position across the approach (at most 0.8 m) meet too
    (same normal within 18 degrees, consistent range), so the bump hits the same flat wall wherever in
    its uncertainty the robot truly is; and scores each by the position variance along its wall normal
    per metre of approach, ``n^T P n / (0.5 + distance)``: the wall whose contact removes the most
    uncertainty soonest.

    Returns:
        (contact point of the robot centre (2,), outward wall normal (2,), distance m), map frame.
    """
    p = np.asarray(p, float).reshape(2)
    cov = np.asarray(cov, float).reshape(2, 2)
    step = 0.5 * float(esdf.map.resolution)
    rng = range_m + 3.0 * float(semi_major_sigma(cov))
    ang = np.linspace(0.0, 2.0 * math.pi, 32, endpoint=False)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    hits = [first_wall_hit(esdf, p, u[r], step, rng) for r in range(len(ang))]
    best: tuple[float, np.ndarray, np.ndarray, float] | None = None
    for r, h in enumerate(hits):
        if h is None:
            continue
        dist, n = h
        if float(-(n @ u[r])) < math.cos(math.radians(55.0)):
            continue
        # robust to the position error: parallel rays offset across the approach by up to two
        # standard deviations must meet the same flat wall (same normal) at a consistent range
        perp = np.array([-u[r][1], u[r][0]])
        sig = min(max(math.sqrt(max(float(perp @ cov @ perp), 0.0)), 0.05), 0.4)
        ok = True
        for o in (-2.0 * sig, -sig, sig, 2.0 * sig):
            h2 = first_wall_hit(esdf, p + o * perp, u[r], step, rng + 1.0)
            if h2 is None or float(h2[1] @ n) < 0.95 or abs(h2[0] - dist) > abs(o) * 1.5 + 0.1:
                ok = False
                break
        if not ok:
            continue
        score = float(n @ cov @ n) / (0.5 + dist)
        if best is None or score > best[0]:
            best = (score, p + dist * u[r], n, dist)
    if best is None:
        return None
    return best[1], best[2], best[3]
