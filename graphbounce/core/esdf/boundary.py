"""ESDF construction steps 1-3: the sub-cell obstacle boundary as tangent segments (grid units).

1. :func:`crossings`: marching squares on the cell-centre lattice of the padded obstacle mask,
   chained into closed contours with the obstacle on the left.
2. :func:`fit_boundary`: a weighted least-squares parabola through each crossing's contour
   neighbours gives its sub-cell point and outward normal (one-sided fits at corners).
3. :func:`sharpen_corners` and :func:`segment_extents`: a crossing that chamfers a corner moves to
   the corner's vertex; each crossing's tangent segment reaches its neighbours' tangent lines.
   :func:`segment_offset` is the point-to-segment offset step 4 (:mod:`graphbounce.core.esdf.build`) uses.

All coordinates are in cells of the padded grid (cell (i, j) centre at (j + 0.5, i + 0.5)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_FIT_HALF_WINDOW = 10  # chain neighbours on each side used by the local boundary fit (per 3 cells of sigma)
_VAR_FLOOR = 0.002  # cells^2: floor of a crossing's position variance along the normal
_CORNER_CHI2 = 3.0  # a centred fit worse than this (per unit weight) marks a corner
_SIDE_RATIO = 0.3  # ... and a one-sided fit this much better replaces it
_REFIT_TILT = 0.3  # rad: a fit this far from its frame is refitted in its own frame
_CHAMFER_TURN = 0.35  # rad: a crossing turning this much from both neighbours chamfers a corner
_MAX_EXTENT = 2.5  # cells: tangent segments reach at most this far to meet their neighbours


@dataclass(frozen=True)
class Crossings:
    """Obstacle/free crossings of the padded grid (col, row units; cell (i, j) centre at (j+.5, i+.5))."""

    x: np.ndarray  # midpoint between the obstacle and the free cell centre
    y: np.ndarray
    on_x: np.ndarray  # True: the pair lies along x (a horizontal pair), else along y
    nxt: np.ndarray  # next crossing along the contour (obstacle on the left)
    prv: np.ndarray
    oi: np.ndarray  # the crossing's obstacle cell
    oj: np.ndarray


def crossings(obs: np.ndarray) -> Crossings:
    """Marching-squares contour of the padded obstacle mask, chained with obstacles on the left.

    In each 2x2 square of cell centres a crossing is entered on the edge whose counter-clockwise
    traversal goes obstacle -> free and left through the next crossing edge counter-clockwise; this
    joins diagonal obstacle cells (8-connected obstacles) at saddles and makes ``nxt`` a permutation.
    """
    hp, wp = obs.shape
    hi, hj = np.nonzero(obs[:, :-1] != obs[:, 1:])
    vi, vj = np.nonzero(obs[:-1, :] != obs[1:, :])
    nh = hi.size
    n = nh + vi.size
    hid = np.full((hp, wp - 1), -1, np.int64)
    hid[hi, hj] = np.arange(nh)
    vid = np.full((hp - 1, wp), -1, np.int64)
    vid[vi, vj] = np.arange(nh, n)
    hleft = obs[hi, hj]
    vtop = obs[vi + 1, vj]
    si = np.concatenate([np.where(hleft, hi, hi - 1), vi])
    sj = np.concatenate([hj, np.where(vtop, vj, vj - 1)])
    slot = np.concatenate([np.where(hleft, 0, 2), np.where(vtop, 3, 1)])  # bottom, right, top, left
    edges = np.stack([hid[si, sj], vid[si, sj + 1], hid[si + 1, sj], vid[si, sj]])
    ar = np.arange(n)
    nxt = np.full(n, -1, np.int64)
    for m in (1, 2, 3):
        c = edges[(slot + m) % 4, ar]
        nxt = np.where((nxt < 0) & (c >= 0), c, nxt)
    prv = np.empty_like(nxt)
    prv[nxt] = ar
    return Crossings(
        x=np.concatenate([hj + 1.0, vj + 0.5]),
        y=np.concatenate([hi + 0.5, vi + 1.0]),
        on_x=np.concatenate([np.ones(nh, bool), np.zeros(vi.size, bool)]),
        nxt=nxt,
        prv=prv,
        oi=np.concatenate([hi, np.where(vtop, vi + 1, vi)]),
        oj=np.concatenate([np.where(hleft, hj, hj + 1), vj]),
    )


def fit_boundary(c: Crossings, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sub-cell boundary point and outward unit normal at every crossing (padded-grid units).

    Two passes of :func:`_fit_pass`: the second refits, in the frame of the first fit's normal,
    the crossings whose first frame (from their contour neighbours) was far off (near corners).
    """
    x, y, nxt, prv = c.x, c.y, c.nxt, c.prv
    n2, p2 = nxt[nxt], prv[prv]
    tx = (x[nxt] - x[prv]) + (x[n2] - x[p2])
    ty = (y[nxt] - y[prv]) + (y[n2] - y[p2])
    tn = np.hypot(tx, ty)
    tn = np.where(tn > 0, tn, 1.0)
    nx, ny = ty / tn, -tx / tn  # into free space: obstacles lie on the left of the walk
    qx, qy, mx, my = _fit_pass(c, sigma, nx, ny)
    tilted = np.flatnonzero(mx * nx + my * ny < math.cos(_REFIT_TILT))
    if tilted.size:
        fx, fy = nx.copy(), ny.copy()
        fx[tilted], fy[tilted] = mx[tilted], my[tilted]
        qx[tilted], qy[tilted], mx[tilted], my[tilted] = _fit_pass(c, sigma, fx, fy, tilted)
    return qx, qy, mx, my


def _fit_pass(
    c: Crossings, sigma: float, nx_all: np.ndarray, ny_all: np.ndarray, sub: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sub-cell boundary point and outward unit normal of the crossings ``sub`` (default all; padded-grid units).

    ``(nx_all, ny_all)`` are every crossing's current normal: the frames of the fitted crossings
    and the directions their neighbours are compared with.

    The true boundary crosses the segment between the two cell centres of a crossing, so its
    midpoint is off by at most half a cell along the pair's axis, i.e. ``|n . axis| / 2`` along the
    normal ``n``. A weighted least-squares parabola ``h(s)`` (offset along the normal against
    arc position) is fitted through the chain neighbours, weighted by a Gaussian of scale ``sigma``
    (cells) and by that information (steps of a shallow staircase locate the edge best). Where the
    centred fit is poor (a corner), the better one-sided line fit is used so corners stay sharp.
    """
    x_all, y_all, nxt, prv = c.x, c.y, c.nxt, c.prv
    ar = np.arange(x_all.size) if sub is None else sub
    n = ar.size
    x, y, nx, ny, on_x = x_all[ar], y_all[ar], nx_all[ar], ny_all[ar], c.on_x[ar]
    tx, ty = -ny, nx
    inv2s2 = -0.5 / (sigma * sigma)

    def moments(idx: np.ndarray) -> np.ndarray:
        dx = x_all[idx] - x
        dy = y_all[idx] - y
        s = dx * tx + dy * ty
        h = dx * nx + dy * ny
        an = np.where(c.on_x[idx], nx, ny)
        agree = np.maximum(nx_all[idx] * nx + ny_all[idx] * ny, 0.0)  # across a corner or a thin feature: no weight
        g = np.exp((s * s + h * h) * inv2s2) * (agree * agree)
        w = g / (an * an * (1.0 / 12.0) + _VAR_FLOOR)
        ws = w * s
        ws2 = ws * s
        return np.stack([w, ws, ws2, ws2 * s, ws2 * s * s, w * h, ws * h, ws2 * h, w * h * h, g])

    left = np.zeros((10, n))
    right = np.zeros((10, n))
    a = ar
    b = ar
    alive = np.ones(n, dtype=bool)  # on a short closed contour the two fronts meet: count each crossing once
    for _ in range(max(int(math.ceil(_FIT_HALF_WINDOW * sigma / 3.0)), 2)):
        b_prev = b
        a = prv[a]
        b = nxt[b]
        alive &= (a != b_prev) & (a != ar)
        left += moments(a) * alive
        alive &= b != a
        right += moments(b) * alive
        if not alive.any():
            break
    own = moments(ar)
    t = left + right + own
    mat = np.empty((n, 3, 3))
    for r_ in range(3):
        for k in range(3):
            mat[:, r_, k] = t[r_ + k]
    rhs = np.stack([t[5], t[6], t[7]], -1)
    det = np.linalg.det(mat)
    ok_c = np.abs(det) > 1e-9 * t[0] ** 3
    mat[~ok_c] = np.eye(3)
    coef = np.linalg.solve(mat, rhs[..., None])[..., 0]
    chi_c = np.where(ok_c, np.maximum(t[8] - (coef * rhs).sum(-1), 0.0) / t[9], np.inf)
    c0, c1 = coef[:, 0], coef[:, 1]
    best = chi_c
    for side in (left + own, right + own):
        det2 = side[0] * side[2] - side[1] ** 2
        ok = det2 > 1e-9 * side[0] ** 2
        d2 = np.where(ok, det2, 1.0)
        s0 = (side[2] * side[5] - side[1] * side[6]) / d2
        s1 = (side[0] * side[6] - side[1] * side[5]) / d2
        chi = np.maximum(side[8] - s0 * side[5] - s1 * side[6], 0.0) / side[9]
        use = ok & (chi_c > _CORNER_CHI2) & (chi < _SIDE_RATIO * best)
        c0 = np.where(use, s0, c0)
        c1 = np.where(use, s1, c1)
        best = np.where(use, chi / _SIDE_RATIO, best)
    good = np.isfinite(best) & (np.abs(c1) < 1.0)
    lim = 0.5 * np.abs(np.where(on_x, nx, ny)) + 0.1  # stay near the crossing's own segment
    c0 = np.where(good, np.clip(c0, -lim, lim), 0.0)
    c1 = np.where(good, c1, 0.0)
    mx = nx - c1 * tx
    my = ny - c1 * ty
    mn = np.hypot(mx, my)
    return x + c0 * nx, y + c0 * ny, mx / mn, my / mn


def sharpen_corners(
    qx: np.ndarray, qy: np.ndarray, mx: np.ndarray, my: np.ndarray, c: Crossings
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Move a crossing that chamfers a corner (its normal turns by a lot from both neighbours',
    the same way) to the intersection of its neighbours' tangent lines: the corner's vertex.

    Returns the updated points and normals and a mask of the crossings made vertices.
    """
    p, n_ = c.prv, c.nxt
    cross_in = mx[p] * my - my[p] * mx
    dot_in = mx[p] * mx + my[p] * my
    cross_out = mx * my[n_] - my * mx[n_]
    dot_out = mx * mx[n_] + my * my[n_]
    t_in = np.arctan2(cross_in, dot_in)
    t_out = np.arctan2(cross_out, dot_out)
    cand = (np.abs(t_in) > _CHAMFER_TURN) & (np.abs(t_out) > _CHAMFER_TURN) & (t_in * t_out > 0)
    idx = np.flatnonzero(cand)
    vertex = np.zeros(qx.size, dtype=bool)
    if idx.size == 0:
        return qx, qy, mx, my, vertex
    i, j = p[idx], n_[idx]
    tix, tiy = -my[i], mx[i]
    tjx, tjy = -my[j], mx[j]
    ex, ey = qx[j] - qx[i], qy[j] - qy[i]
    cr_ = tix * tjy - tiy * tjx
    ok = np.abs(cr_) > 0.2
    safe = np.where(ok, cr_, 1.0)
    a = (ex * tjy - ey * tjx) / safe
    b = (ex * tiy - ey * tix) / safe
    ok &= (a > 0) & (a < _MAX_EXTENT) & (b < 0) & (b > -_MAX_EXTENT)
    idx, a = idx[ok], a[ok]
    i, j = i[ok], j[ok]
    qx, qy, mx, my = qx.copy(), qy.copy(), mx.copy(), my.copy()
    qx[idx] = qx[i] + a * tix[ok]
    qy[idx] = qy[i] + a * tiy[ok]
    bx, by = mx[i] + mx[j], my[i] + my[j]
    bn = np.hypot(bx, by)
    bn = np.where(bn > 1e-9, bn, 1.0)
    mx[idx] = bx / bn
    my[idx] = by / bn
    vertex[idx] = True
    return qx, qy, mx, my, vertex


def segment_extents(qx: np.ndarray, qy: np.ndarray, mx: np.ndarray, my: np.ndarray, c: Crossings) -> tuple[np.ndarray, np.ndarray]:
    """How far each crossing's tangent segment reaches backwards and forwards (cells).

    Consecutive tangent lines are joined at their intersection when it lies between the two points
    (this rebuilds sharp corners); otherwise each segment reaches a little past half the gap.
    """
    tx, ty = -my, mx  # walking direction
    j = c.nxt
    ex, ey = qx[j] - qx, qy[j] - qy
    cross = tx * ty[j] - ty * tx[j]
    safe = np.where(np.abs(cross) > 1e-6, cross, 1.0)
    a = (ex * ty[j] - ey * tx[j]) / safe  # along i's tangent
    b = (ex * ty - ey * tx) / safe  # along j's tangent (negative: behind j)
    meet = (np.abs(cross) > 0.05) & (a > 0) & (a < _MAX_EXTENT) & (b < 0) & (b > -_MAX_EXTENT)
    gap_i = np.abs(ex * tx + ey * ty)
    gap_j = np.abs(ex * tx[j] + ey * ty[j])
    fwd = np.where(meet, a, 0.5 * gap_i + 0.25)
    back_j = np.where(meet, -b, 0.5 * gap_j + 0.25)
    back = np.empty_like(fwd)
    back[j] = back_j
    return back, fwd


def segment_offset(
    u: np.ndarray, v: np.ndarray, k: np.ndarray, qx: np.ndarray, qy: np.ndarray, mx: np.ndarray, my: np.ndarray,
    back: np.ndarray, fwd: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Offset (cells) from the nearest point of crossing ``k``'s tangent segment to the points (u, v)."""
    ex = u - qx[k]
    ey = v - qy[k]
    tx = -my[k]
    ty = mx[k]
    t = ex * tx
    t += ey * ty
    np.maximum(t, -back[k], out=t)
    np.minimum(t, fwd[k], out=t)
    ex -= t * tx
    ey -= t * ty
    return ex, ey
