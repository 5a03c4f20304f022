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
    smoothing_sigma: float = 1.0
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


_BAND_CELLS = 8.0  # refine within this many cells beyond the robot radius
_SEGMENT_HALF = 0.5  # each boundary sample stands for a tangent segment of +-half a cell


def _boundary_points(
    obs: np.ndarray, free: np.ndarray, si: np.ndarray, sj: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sub-cell boundary point (col, row; padded-grid units) and unit normal into free space per seed cell.

    One Newton step from the seed's centre along the smoothed indicator's gradient to its 0.5 level;
    where that gradient vanishes, the mean direction to the free 4-neighbours and half a cell.
    """
    if sigma > 0:
        sm = ndimage.gaussian_filter(obs.astype(np.float32), sigma, mode="nearest", truncate=3.0)
        gy = -ndimage.correlate1d(sm, [-0.5, 0.0, 0.5], axis=0, mode="nearest")[si, sj].astype(float)
        gx = -ndimage.correlate1d(sm, [-0.5, 0.0, 0.5], axis=1, mode="nearest")[si, sj].astype(float)
        s0 = sm[si, sj].astype(float)
        gnorm = np.hypot(gx, gy)
        ok = gnorm > 1e-6
        gsafe = np.where(ok, gnorm, 1.0)
        step = np.where(ok, np.clip((s0 - 0.5) / gsafe, 0.0, 1.0), 0.5)
        ux = np.where(ok, gx / gsafe, 0.0)
        uy = np.where(ok, gy / gsafe, 0.0)
    else:
        ok = np.zeros(si.shape, dtype=bool)
        step = np.full(si.shape, 0.5)
        ux = np.zeros(si.shape)
        uy = np.zeros(si.shape)
    bad = ~ok
    if np.any(bad):
        bi, bj = si[bad], sj[bad]
        hp, wp = obs.shape
        fx = free[bi, np.minimum(bj + 1, wp - 1)].astype(float) - free[bi, np.maximum(bj - 1, 0)]
        fy = free[np.minimum(bi + 1, hp - 1), bj].astype(float) - free[np.maximum(bi - 1, 0), bj]
        fn = np.hypot(fx, fy)
        fn = np.where(fn > 0, fn, 1.0)
        ux[bad] = fx / fn
        uy[bad] = fy / fn
        step[bad] = 0.5
    return sj + 0.5 + step * ux, si + 0.5 + step * uy, ux, uy


def build_esdf(occupancy: OccupancyMap, robot_radius: float = 0.2, config: EsdfConfig | None = None) -> ESDF:
    """Build the ESDF of ``occupancy`` for a robot of radius ``robot_radius`` (m).

    Args:
        occupancy: the map.
        robot_radius: inflation radius (m); ignored when ``config`` is given (its radius is used).
        config: construction options.

    Raises:
        MapError: if the radius is negative or not finite, or the map has no free cell for the robot.
    """
    cfg = config or EsdfConfig(robot_radius=robot_radius)
    r = float(cfg.robot_radius)
    if not math.isfinite(r) or r < 0:
        raise MapError(f"{occupancy.source}: robot radius must be >= 0 m, got {r}")
    obstacle = occupancy.obstacle_mask(cfg.unknown_is_obstacle)
    if obstacle.all():
        raise MapError(f"{occupancy.source}: map has no free cell (every cell is occupied or unknown)")
    res = occupancy.resolution
    # Pad with an obstacle border: beyond the map edge counts as obstacle.
    obs = np.pad(obstacle, 1, constant_values=True)
    free = ~obs
    # Boundary (seed) cells: obstacle cells with a free 4-neighbour.
    nb_free = np.zeros_like(obs)
    nb_free[1:, :] |= free[:-1, :]
    nb_free[:-1, :] |= free[1:, :]
    nb_free[:, 1:] |= free[:, :-1]
    nb_free[:, :-1] |= free[:, 1:]
    seeds = obs & nb_free
    si, sj = np.nonzero(seeds)
    bpx, bpy, bnx, bny = _boundary_points(obs, free, si, sj, cfg.smoothing_sigma)
    hp, wp = obs.shape
    seed_id = np.full(obs.shape, -1, dtype=np.int64)
    seed_id[si, sj] = np.arange(si.size)
    near, (ni, nj) = ndimage.distance_transform_edt(~seeds, return_distances=True, return_indices=True)
    h, w = obstacle.shape
    near = near[1:-1, 1:-1]
    nearest = seed_id[ni[1:-1, 1:-1], nj[1:-1, 1:-1]]
    cu = np.broadcast_to(np.arange(1, w + 1, dtype=float)[None, :] + 0.5, (h, w))
    cv = np.broadcast_to(np.arange(1, h + 1, dtype=float)[:, None] + 0.5, (h, w))
    dist = np.empty((h, w))
    gxg = np.empty((h, w))
    gyg = np.empty((h, w))
    # Far from the boundary the nearest boundary cell's point is good enough.
    band = near <= (r / res + _BAND_CELLS)
    far = ~band
    k = nearest[far]
    fx = cu[far] - bpx[k]
    fy = cv[far] - bpy[k]
    fd = np.hypot(fx, fy)
    fsafe = np.where(fd > 0, fd, 1.0)
    dist[far] = fd
    gxg[far] = fx / fsafe
    gyg[far] = fy / fsafe
    # In the band (which holds the inflated contact surface) search the nearest boundary cell and
    # its 8 neighbours, measuring the distance to each sample's tangent segment: the EDT picks the
    # nearest cell *centre*, not the nearest point of the sub-cell boundary.
    bu = cu[band]
    bv = cv[band]
    k0 = nearest[band]
    best_d = np.full(bu.shape, np.inf)
    best_x = np.zeros(bu.shape)
    best_y = np.zeros(bu.shape)
    best_k = k0.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            kk = seed_id[np.clip(si[k0] + di, 0, hp - 1), np.clip(sj[k0] + dj, 0, wp - 1)]
            valid = kk >= 0
            kk = np.where(valid, kk, k0)
            ex = bu - bpx[kk]
            ey = bv - bpy[kk]
            tx, ty = -bny[kk], bnx[kk]
            t = np.clip(ex * tx + ey * ty, -_SEGMENT_HALF, _SEGMENT_HALF)
            ex = ex - t * tx
            ey = ey - t * ty
            dd = np.where(valid, np.hypot(ex, ey), np.inf)
            better = dd < best_d
            best_d = np.where(better, dd, best_d)
            best_x = np.where(better, ex, best_x)
            best_y = np.where(better, ey, best_y)
            best_k = np.where(better, kk, best_k)
    dist[band] = best_d
    # Direction from the foot point to the cell centre; on the boundary itself, the boundary normal.
    onb = best_d < 0.25
    bsafe = np.where(onb, 1.0, best_d)
    gxg[band] = np.where(onb, bnx[best_k], best_x / bsafe)
    gyg[band] = np.where(onb, bny[best_k], best_y / bsafe)
    sign = np.where(obstacle, -1.0, 1.0)
    raw = sign * dist * res
    gxg *= sign
    gyg *= sign
    values = raw - r
    if not np.any(values > 0):
        raise MapError(f"{occupancy.source}: no free space for a robot of radius {r} m (largest clearance {raw.max():.3f} m)")
    normals = occupancy.vector_to_world(np.stack([gxg, gyg], axis=-1))
    packed = np.empty((h, w, 3))
    packed[..., 0] = values
    packed[..., 1:] = normals
    return ESDF(map=occupancy, values=values, normals=normals, robot_radius=r, raw_distance=raw, _packed=packed)
