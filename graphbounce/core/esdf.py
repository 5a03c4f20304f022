"""Signed distance field (ESDF) of the robot centre to radius-inflated obstacles.

``ESDF(p)`` is the signed distance (m) from a robot centre at map-frame point ``p`` to the
obstacles inflated by the robot radius: positive in free space, zero at contact, negative inside.
Its gradient is the outward contact normal (pointing away from the obstacle).

Construction (see README, "ESDF"): the obstacle boundary is extracted with sub-cell precision
(the 0.5 level of the Gaussian-smoothed obstacle indicator, refined from each boundary cell's
centre by one Newton step), every cell gets the Euclidean distance to its nearest boundary point
(scipy's exact EDT feature transform picks the nearest boundary cell), the sign comes from the
obstacle mask, and the radius is subtracted. Beyond the map edge everything is obstacle: the map
is padded with an obstacle border before the transform, and queries outside the sampled grid
continue the field linearly (``value = B(q) - |p - q|`` with ``q`` the nearest point of the
sampled rectangle), so value and gradient stay consistent everywhere.

Two interpolants are exposed, each with its exact derivative:

* the **distance** ``d(p)``: bilinear on the value grid; ``query`` returns it with its exact
  gradient (the Jacobian the contact-distance factor and the EKF use);
* the **normal field** ``n(p)``: bilinear on a grid of unit normals (the direction from the
  nearest sub-cell boundary point); ``normal`` returns it with its exact 2x2 Jacobian. It is a
  smoother, more accurate estimate of the contact normal than the derivative of the bilinear
  distance (which is piecewise in each cell); its norm drops below 1 across medial axes, where
  the normal is ambiguous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from graphbounce.core.maps import OccupancyMap
from graphbounce.core.types import FloatArray
from graphbounce.errors import MapError, QueryError


@dataclass(frozen=True)
class EsdfConfig:
    """How the ESDF is built.

    Attributes:
        robot_radius: inflation radius (m), >= 0.
        smoothing_sigma: Gaussian sigma (cells) of the indicator used for sub-cell boundary extraction.
        unknown_is_obstacle: treat unknown cells as obstacles (default; object interiors are unknown).
    """

    robot_radius: float = 0.2
    smoothing_sigma: float = 4.0
    unknown_is_obstacle: bool = True


@dataclass(frozen=True)
class ESDF:
    """The signed distance field of one map; build with :func:`build_esdf`.

    Attributes:
        map: the source occupancy map (frames, resolution).
        values: (H, W) signed distance (m) at cell centres (inflated by ``robot_radius``).
        normals: (H, W, 2) unit outward normals at cell centres, in the **map** frame.
        robot_radius: the inflation radius (m).
        raw_distance: (H, W) signed distance (m) to the un-inflated obstacles.
    """

    map: OccupancyMap
    values: np.ndarray
    normals: np.ndarray
    robot_radius: float
    raw_distance: np.ndarray
    _packed: np.ndarray = field(repr=False)

    # --- vectorised queries ---------------------------------------------------------------------
    def _grid_coords(self, points: FloatArray, what: str) -> tuple[np.ndarray, tuple[int, ...]]:
        p = np.asarray(points, dtype=float)
        if p.shape[-1] != 2:
            raise QueryError(f"ESDF {what}: points must have shape (..., 2), got {p.shape}")
        if not np.all(np.isfinite(p)):
            bad = np.argwhere(~np.isfinite(p).all(axis=-1))
            raise QueryError(f"ESDF {what}: query point(s) not finite (NaN/inf) at index {bad[0].tolist()} in map {self.map.source}")
        shape = p.shape[:-1]
        return self.map.world_to_grid(p.reshape(-1, 2)), shape

    def _bilinear_setup(self, uv: np.ndarray) -> tuple[np.ndarray, ...]:
        h, w = self.values.shape
        fu = uv[:, 0] - 0.5
        fv = uv[:, 1] - 0.5
        cu = np.clip(fu, 0.0, w - 1.0)
        cv = np.clip(fv, 0.0, h - 1.0)
        j0 = np.minimum(cu.astype(np.int64), max(w - 2, 0))
        i0 = np.minimum(cv.astype(np.int64), max(h - 2, 0))
        tx = cu - j0
        ty = cv - i0
        return fu, fv, cu, cv, i0, j0, tx, ty

    def value(self, points: FloatArray) -> FloatArray:
        """Signed distance (m) at map-frame points (..., 2); shape (...)."""
        return self.query(points)[0]

    def query(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Signed distance and its exact gradient at map-frame points.

        Args:
            points: (..., 2) map-frame positions of the robot centre (m).

        Returns:
            (d, grad): d (...) in metres; grad (..., 2) in the map frame (m/m).

        Raises:
            QueryError: if a point is NaN or infinite.
        """
        uv, shape = self._grid_coords(points, "query")
        fu, fv, cu, cv, i0, j0, tx, ty = self._bilinear_setup(uv)
        pk = self._packed
        v00 = pk[i0, j0, 0]
        v01 = pk[i0, j0 + 1, 0]
        v10 = pk[i0 + 1, j0, 0]
        v11 = pk[i0 + 1, j0 + 1, 0]
        a = v00 + (v01 - v00) * tx
        b = v10 + (v11 - v10) * tx
        d = a + (b - a) * ty
        du = (v01 - v00) * (1.0 - ty) + (v11 - v10) * ty
        dv = b - a
        # outside the sampled rectangle: continue linearly, d = B(q) - |p - q|
        ou = fu - cu
        ov = fv - cv
        outside = (ou != 0.0) | (ov != 0.0)
        if np.any(outside):
            dist = np.hypot(ou, ov)
            res = self.map.resolution
            safe = np.where(outside, dist, 1.0)
            d = np.where(outside, d - dist * res, d)
            du = np.where(ou != 0.0, -ou / safe * res, du)
            dv = np.where(ov != 0.0, -ov / safe * res, dv)
        grad = self.map.vector_to_world(np.stack([du, dv], axis=-1)) / self.map.resolution
        return d.reshape(shape), grad.reshape(shape + (2,))

    def normal(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Interpolated outward normal field and its exact Jacobian at map-frame points.

        Args:
            points: (..., 2) map-frame positions (m).

        Returns:
            (n, J): n (..., 2) map-frame normal (unit on boundaries, shorter across medial axes);
            J (..., 2, 2) with J[..., i, k] = d n_i / d p_k (1/m). Outside the sampled grid the
            field is held at its nearest sample (J's column along a clamped axis is zero).
        """
        uv, shape = self._grid_coords(points, "normal")
        fu, fv, cu, cv, i0, j0, tx, ty = self._bilinear_setup(uv)
        pk = self._packed
        g00 = pk[i0, j0, 1:]
        g01 = pk[i0, j0 + 1, 1:]
        g10 = pk[i0 + 1, j0, 1:]
        g11 = pk[i0 + 1, j0 + 1, 1:]
        tx_ = tx[:, None]
        ty_ = ty[:, None]
        a = g00 + (g01 - g00) * tx_
        b = g10 + (g11 - g10) * tx_
        n = a + (b - a) * ty_
        dn_du = ((g01 - g00) * (1.0 - ty_) + (g11 - g10) * ty_) * (fu == cu)[:, None]
        dn_dv = (b - a) * (fv == cv)[:, None]
        # chain rule: u = R^T (p - o) / res  =>  dn/dp = [dn/du dn/dv] R^T / res
        c, s, res = self.map._cos, self.map._sin, self.map.resolution
        jac = np.empty((n.shape[0], 2, 2))
        jac[:, :, 0] = (dn_du * c - dn_dv * s) / res
        jac[:, :, 1] = (dn_du * s + dn_dv * c) / res
        return n.reshape(shape + (2,)), jac.reshape(shape + (2, 2))

    # --- fast scalar path (for factors) ----------------------------------------------------------
    def query_scalar(self, x: float, y: float) -> tuple[float, float, float]:
        """Signed distance (m) and gradient (gx, gy) at one map-frame point; same numbers as :meth:`query`."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise QueryError(f"ESDF query: point ({x}, {y}) is not finite in map {self.map.source}")
        m = self.map
        c, s, res = m._cos, m._sin, m.resolution
        dx = x - m.origin[0]
        dy = y - m.origin[1]
        fu = (c * dx + s * dy) / res - 0.5
        fv = (-s * dx + c * dy) / res - 0.5
        h, w = self._hw
        cu = 0.0 if fu < 0.0 else (w - 1.0 if fu > w - 1.0 else fu)
        cv = 0.0 if fv < 0.0 else (h - 1.0 if fv > h - 1.0 else fv)
        j0 = min(int(cu), max(w - 2, 0))
        i0 = min(int(cv), max(h - 2, 0))
        tx = cu - j0
        ty = cv - i0
        vals = self._vals_list
        r0 = vals[i0]
        r1 = vals[i0 + 1]
        v00 = r0[j0]
        v01 = r0[j0 + 1]
        v10 = r1[j0]
        v11 = r1[j0 + 1]
        a = v00 + (v01 - v00) * tx
        b = v10 + (v11 - v10) * tx
        d = a + (b - a) * ty
        du = (v01 - v00) * (1.0 - ty) + (v11 - v10) * ty
        dv = b - a
        ou = fu - cu
        ov = fv - cv
        if ou != 0.0 or ov != 0.0:
            dist = math.hypot(ou, ov)
            d -= dist * res
            if ou != 0.0:
                du = -ou / dist * res
            if ov != 0.0:
                dv = -ov / dist * res
        return d, (c * du - s * dv) / res, (s * du + c * dv) / res

    def normal_scalar(self, x: float, y: float) -> tuple[float, float, float, float, float, float]:
        """Normal field (nx, ny) and Jacobian (dnx/dx, dnx/dy, dny/dx, dny/dy) at one map-frame point."""
        n, j = self.normal(np.array([x, y]))
        return float(n[0]), float(n[1]), float(j[0, 0]), float(j[0, 1]), float(j[1, 0]), float(j[1, 1])

    @property
    def _hw(self) -> tuple[int, int]:
        return self.values.shape  # type: ignore[return-value]

    @property
    def _vals_list(self) -> list[list[float]]:
        cached = self.__dict__.get("_vals_cache")
        if cached is None:
            cached = self.values.tolist()
            object.__setattr__(self, "_vals_cache", cached)
        return cached

    # --- summaries ---------------------------------------------------------------------------------
    def free_fraction(self) -> float:
        """Fraction of cells whose centre is in free space for the robot (ESDF > 0)."""
        return float(np.mean(self.values > 0.0))

    def summary(self) -> dict[str, float | int | list[float]]:
        """Size, resolution, origin, bounds (map frame), free/obstacle fractions and ESDF range."""
        m = self.map
        return {
            "width_cells": m.width,
            "height_cells": m.height,
            "resolution": m.resolution,
            "origin": [float(v) for v in m.origin],
            "bounds": [float(v) for v in m.bounds()],
            "width_m": m.width * m.resolution,
            "height_m": m.height * m.resolution,
            "robot_radius": self.robot_radius,
            "free_fraction": self.free_fraction(),
            "obstacle_fraction": float(np.mean(self.raw_distance < 0.0)),
            "esdf_min": float(self.values.min()),
            "esdf_max": float(self.values.max()),
        }


# --- construction ---------------------------------------------------------------------------------
_FIT_HALF_WINDOW = 10  # chain neighbours on each side used by the local boundary fit (per 3 cells of sigma)
_VAR_FLOOR = 0.002  # cells^2: floor of a crossing's position variance along the normal
_CORNER_CHI2 = 3.0  # a centred fit worse than this (per unit weight) marks a corner
_SIDE_RATIO = 0.3  # ... and a one-sided fit this much better replaces it
_MAX_EXTENT = 2.5  # cells: tangent segments reach at most this far to meet their neighbours
_BAND_INSIDE = 8.0  # cells inside obstacles measured to the segments (the zero level when the radius is 0)
_SLOTS = 6  # candidate crossings kept per boundary cell


@dataclass(frozen=True)
class _Crossings:
    """Obstacle/free crossings of the padded grid (col, row units; cell (i, j) centre at (j+.5, i+.5))."""

    x: np.ndarray  # midpoint between the obstacle and the free cell centre
    y: np.ndarray
    on_x: np.ndarray  # True: the pair lies along x (a horizontal pair), else along y
    nxt: np.ndarray  # next crossing along the contour (obstacle on the left)
    prv: np.ndarray
    oi: np.ndarray  # the crossing's obstacle cell
    oj: np.ndarray


def _crossings(obs: np.ndarray) -> _Crossings:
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
    return _Crossings(
        x=np.concatenate([hj + 1.0, vj + 0.5]),
        y=np.concatenate([hi + 0.5, vi + 1.0]),
        on_x=np.concatenate([np.ones(nh, bool), np.zeros(vi.size, bool)]),
        nxt=nxt,
        prv=prv,
        oi=np.concatenate([hi, np.where(vtop, vi + 1, vi)]),
        oj=np.concatenate([np.where(hleft, hj, hj + 1), vj]),
    )


def _fit_boundary(c: _Crossings, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sub-cell boundary point and outward unit normal at every crossing (padded-grid units).

    The true boundary crosses the segment between the two cell centres of a crossing, so its
    midpoint is off by at most half a cell along the pair's axis, i.e. ``|n . axis| / 2`` along the
    normal ``n``. A weighted least-squares parabola ``h(s)`` (offset along the normal against
    arc position) is fitted through the chain neighbours, weighted by a Gaussian of scale ``sigma``
    (cells) and by that information (steps of a shallow staircase locate the edge best). Where the
    centred fit is poor (a corner), the better one-sided line fit is used so corners stay sharp.
    """
    x, y, nxt, prv = c.x, c.y, c.nxt, c.prv
    n = x.size
    ar = np.arange(n)
    n2, p2 = nxt[nxt], prv[prv]
    tx = (x[nxt] - x[prv]) + (x[n2] - x[p2])
    ty = (y[nxt] - y[prv]) + (y[n2] - y[p2])
    tn = np.hypot(tx, ty)
    tn = np.where(tn > 0, tn, 1.0)
    tx /= tn
    ty /= tn
    nx, ny = ty, -tx  # into free space: obstacles lie on the left of the walk
    inv2s2 = -0.5 / (sigma * sigma)

    def moments(idx: np.ndarray) -> np.ndarray:
        dx = x[idx] - x
        dy = y[idx] - y
        s = dx * tx + dy * ty
        h = dx * nx + dy * ny
        an = np.where(c.on_x[idx], nx, ny)
        g = np.exp((s * s + h * h) * inv2s2)
        w = g / (an * an * (1.0 / 12.0) + _VAR_FLOOR)
        ws = w * s
        ws2 = ws * s
        return np.stack([w, ws, ws2, ws2 * s, ws2 * s * s, w * h, ws * h, ws2 * h, w * h * h, g])

    left = np.zeros((10, n))
    right = np.zeros((10, n))
    a = ar
    b = ar
    for _ in range(max(int(math.ceil(_FIT_HALF_WINDOW * sigma / 3.0)), 2)):
        a = prv[a]
        b = nxt[b]
        left += moments(a)
        right += moments(b)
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
    lim = 0.5 * np.abs(np.where(c.on_x, nx, ny)) + 0.1  # stay near the crossing's own segment
    c0 = np.where(good, np.clip(c0, -lim, lim), 0.0)
    c1 = np.where(good, c1, 0.0)
    mx = nx - c1 * tx
    my = ny - c1 * ty
    mn = np.hypot(mx, my)
    return x + c0 * nx, y + c0 * ny, mx / mn, my / mn


def _extents(qx: np.ndarray, qy: np.ndarray, mx: np.ndarray, my: np.ndarray, c: _Crossings) -> tuple[np.ndarray, np.ndarray]:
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


def build_esdf(occupancy: OccupancyMap, robot_radius: float = 0.2, config: EsdfConfig | None = None) -> ESDF:
    """Build the ESDF of ``occupancy`` for a robot of radius ``robot_radius`` (m).

    Args:
        occupancy: the map.
        robot_radius: inflation radius (m); ignored when ``config`` is given (its radius is used).
        config: construction options.

    Raises:
        MapError: if the radius is negative or not finite, the smoothing scale is not positive,
            or the map has no free cell for the robot.
    """
    cfg = config or EsdfConfig(robot_radius=robot_radius)
    r = float(cfg.robot_radius)
    if not math.isfinite(r) or r < 0:
        raise MapError(f"{occupancy.source}: robot radius must be >= 0 m, got {r}")
    sigma = float(cfg.smoothing_sigma)
    if not math.isfinite(sigma) or sigma <= 0:
        raise MapError(f"{occupancy.source}: smoothing_sigma must be > 0 cells, got {sigma}")
    obstacle = occupancy.obstacle_mask(cfg.unknown_is_obstacle)
    if obstacle.all():
        raise MapError(f"{occupancy.source}: map has no free cell (every cell is occupied or unknown)")
    res = occupancy.resolution
    h, w = obstacle.shape
    obs = np.pad(obstacle, 1, constant_values=True)  # beyond the map edge counts as obstacle
    cr = _crossings(obs)
    qx, qy, mx, my = _fit_boundary(cr, sigma)
    back, fwd = _extents(qx, qy, mx, my, cr)

    # Boundary cells (obstacle cells owning a crossing): a representative point for far cells and a
    # short list of candidate crossings (their own and those next to them along the contour).
    seeds = np.zeros(obs.shape, dtype=bool)
    seeds[cr.oi, cr.oj] = True
    si, sj = np.nonzero(seeds)
    ns = si.size
    seed_id = np.full(obs.shape, -1, dtype=np.int64)
    seed_id[si, sj] = np.arange(ns)
    owner = seed_id[cr.oi, cr.oj]
    cnt = np.bincount(owner, minlength=ns)
    rep_x = np.bincount(owner, qx, ns) / cnt
    rep_y = np.bincount(owner, qy, ns) / cnt
    nc = qx.size
    pair_seed = np.concatenate([owner, owner, owner])
    pair_cross = np.concatenate([np.arange(nc), cr.prv, cr.nxt])
    key = np.unique(pair_seed * nc + pair_cross)
    ps, pc = key // nc, key % nc
    first = np.searchsorted(ps, np.arange(ns))
    rank = np.arange(ps.size) - first[ps]
    keep = rank < _SLOTS
    slots = np.full((ns, _SLOTS), -1, dtype=np.int64)
    slots[ps[keep], rank[keep]] = pc[keep]
    slots = np.where(slots >= 0, slots, slots[:, :1])  # pad with a duplicate of the first

    near, (ni, nj) = ndimage.distance_transform_edt(~seeds, return_distances=True, return_indices=True)
    near = near[1:-1, 1:-1]
    nearest = seed_id[ni[1:-1, 1:-1], nj[1:-1, 1:-1]]
    cu = np.arange(1, w + 1, dtype=float)[None, :] + 0.5
    cv = np.arange(1, h + 1, dtype=float)[:, None] + 0.5
    # Deep inside obstacles the nearest boundary cell's mean point is close enough (< half a cell).
    fx = cu - rep_x[nearest]
    fy = cv - rep_y[nearest]
    dist = np.hypot(fx, fy)
    # In free space and near the boundary inside, the distance to the tangent segments of the
    # candidate crossings: the EDT picks the nearest boundary cell *centre*, not the nearest point
    # of the sub-cell boundary, and a corner's vertex is where its two edges' segments meet.
    band = ~obstacle | (near <= _BAND_INSIDE)
    bi, bj = np.nonzero(band)
    bu = bj + 1.5
    bv = bi + 1.5
    cand = slots[nearest[bi, bj]]
    best_d = np.full(bu.shape, np.inf)
    best_x = np.zeros(bu.shape)
    best_y = np.zeros(bu.shape)
    best_k = cand[:, 0].copy()
    for m in range(_SLOTS):
        kk = cand[:, m]
        ex = bu - qx[kk]
        ey = bv - qy[kk]
        ttx, tty = -my[kk], mx[kk]
        tt = np.clip(ex * ttx + ey * tty, -back[kk], fwd[kk])
        ex -= tt * ttx
        ey -= tt * tty
        dd = np.hypot(ex, ey)
        better = dd < best_d
        best_d = np.where(better, dd, best_d)
        best_x = np.where(better, ex, best_x)
        best_y = np.where(better, ey, best_y)
        best_k = np.where(better, kk, best_k)
    dist[bi, bj] = best_d
    # Direction from the foot point to the cell centre; on the boundary itself, the boundary normal.
    onb = best_d < 0.25
    bsafe = np.where(onb, 1.0, best_d)
    fx[bi, bj] = np.where(onb, mx[best_k], best_x / bsafe)
    fy[bi, bj] = np.where(onb, my[best_k], best_y / bsafe)
    far = ~band
    fsafe = np.where(dist > 0, dist, 1.0)
    fx = np.where(far, fx / fsafe, fx)
    fy = np.where(far, fy / fsafe, fy)
    sign = np.where(obstacle, -1.0, 1.0)
    raw = sign * dist * res
    values = raw - r
    if not np.any(values > 0):
        raise MapError(f"{occupancy.source}: no free space for a robot of radius {r} m (largest clearance {raw.max():.3f} m)")
    normals = occupancy.vector_to_world(np.stack([sign * fx, sign * fy], axis=-1))
    packed = np.empty((h, w, 3))
    packed[..., 0] = values
    packed[..., 1:] = normals
    return ESDF(map=occupancy, values=values, normals=normals, robot_radius=r, raw_distance=raw, _packed=packed)
