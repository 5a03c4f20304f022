"""The ESDF of one map and its queries: value, exact gradient, normal field and its Jacobian.

Queries interpolate bilinearly between cell centres; beyond the outermost cell centres the distance
continues linearly (see :class:`ESDF`). The vectorised queries take (..., 2) map-frame points (m);
the scalar ones (``query_scalar``, ``normal_scalar``) compute the same numbers for one point with
plain floats, for the GTSAM factors' callbacks. Construction is in :mod:`graphbounce.core.esdf.build`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from graphbounce.core.maps import OccupancyMap
from graphbounce.core.types import FloatArray
from graphbounce.errors import QueryError


@dataclass(frozen=True)
class EsdfConfig:
    """How the ESDF is built.

    Attributes:
        robot_radius: inflation radius (m), >= 0.
        smoothing_sigma: scale (cells, > 0) of the Gaussian weights of the local boundary fit along
            the contour; larger smooths rasterisation steps more (better normals on straight
            edges), smaller follows tighter curves; the default suits the disc/rectangle checks of ``scripts/measure_normals.py``.
        unknown_is_obstacle: treat unknown cells as obstacles (default; object interiors are unknown).
    """

    robot_radius: float = 0.2
    smoothing_sigma: float = 4.0
    unknown_is_obstacle: bool = True


@dataclass(frozen=True, eq=False)  # identity semantics: hashable, no array comparisons
class ESDF:
    """The signed distance field of one map; build with :func:`build_esdf`.

    Attributes:
        map: the source occupancy map (frames, resolution).
        values: (H, W) signed distance (m) at cell centres (inflated by ``robot_radius``).
        normals: (H, W, 2) unit outward normals at cell centres, in the **map** frame.
        robot_radius: the inflation radius (m).
        raw_distance: (H, W) signed distance (m) to the un-inflated obstacles.

    Outside the sampled rectangle of cell centres (the outer half cell of the map and beyond) the
    distance continues linearly, ``d(p) = B(q) - |p - q|`` with ``q`` the nearest point of that
    rectangle and ``B`` the bilinear interpolant, so it keeps falling (outside is obstacle) and
    ``query`` returns its exact gradient there too; the normal field is held at its value at ``q``.
    """

    map: OccupancyMap
    values: np.ndarray
    normals: np.ndarray
    robot_radius: float
    raw_distance: np.ndarray
    _flat: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        h, w = self.values.shape
        m = self.map
        inv = 1.0 / m.resolution
        c, s = m.cos_yaw, m.sin_yaw
        # grid coordinate (cells, relative to the first cell centre): f = A p + b
        au, bu = c * inv, s * inv
        av, bv = -s * inv, c * inv
        ox, oy = m.origin[0], m.origin[1]
        flat = {
            "h": h,
            "w": w,
            "v": np.ascontiguousarray(self.values, dtype=float).ravel(),
            "n": np.ascontiguousarray(self.normals, dtype=float).reshape(-1),  # interleaved nx, ny
            "coef": (au, bu, -(au * ox + bu * oy) - 0.5, av, bv, -(av * ox + bv * oy) - 0.5),
            "rot": (c * inv, s * inv),  # d/dp = [du dv] R^T / res
            "axis_aligned": s == 0.0 and c == 1.0,
        }
        object.__setattr__(self, "_flat", flat)
        # The scalar queries are closures over local constants (no attribute lookups per call); they
        # shadow the documented methods below. __reduce__ rebuilds them after pickling.
        qs, ns = _make_scalar_queries(self, flat)
        object.__setattr__(self, "query_scalar", qs)
        object.__setattr__(self, "normal_scalar", ns)

    def __reduce__(self) -> tuple[type, tuple]:
        return (ESDF, (self.map, self.values, self.normals, self.robot_radius, self.raw_distance))

    # --- vectorised queries ---------------------------------------------------------------------
    def _setup(self, points: FloatArray, what: str) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """Flat cell index, bilinear weights and, for points beyond the sampled grid, their
        indices and outside offsets (cells) along u and v."""
        p = np.asarray(points, dtype=float)
        if p.ndim == 0 or p.shape[-1] != 2:
            raise QueryError(f"ESDF {what}: points must have shape (..., 2), got {p.shape}")
        shape = p.shape[:-1]
        p = p.reshape(-1, 2)
        f = self._flat
        h, w = f["h"], f["w"]
        au, bu, cu0, av, bv, cv0 = f["coef"]
        x = p[:, 0]
        y = p[:, 1]
        fu = x * au
        fu += cu0
        fv = y * bv
        fv += cv0
        if not f["axis_aligned"]:
            fu += y * bu
            fv += x * av
        if fu.size == 0:
            empty = np.zeros(0, dtype=np.intp)
            return shape, empty, fu, fv, None, fu, fv
        lo_u, hi_u, lo_v, hi_v = fu.min(), fu.max(), fv.min(), fv.max()
        # NaN/inf propagate into the extremes (one check instead of a pass over the points)
        if not (math.isfinite(lo_u) and math.isfinite(hi_u) and math.isfinite(lo_v) and math.isfinite(hi_v)):
            bad = int(np.argwhere(~np.isfinite(p).all(axis=-1))[0, 0])
            raise QueryError(
                f"ESDF {what}: query point {np.unravel_index(bad, shape) if shape else ()} = {p[bad].tolist()} "
                f"is not finite (NaN/inf) in map {self.map.source}"
            )
        out_u = lo_u < 0.0 or hi_u > w - 1.0
        out_v = lo_v < 0.0 or hi_v > h - 1.0
        outside = None
        ou = ov = fu[:0]
        if out_u or out_v:
            mask = None
            for out, lo, hi, g, top in ((out_u, lo_u, hi_u, fu, w - 1.0), (out_v, lo_v, hi_v, fv, h - 1.0)):
                if not out:
                    continue
                m_ = (g < 0.0) if hi <= top else (g > top) if lo >= 0.0 else (g < 0.0) | (g > top)
                mask = m_ if mask is None else mask | m_
            outside = np.flatnonzero(mask)
            ru, rv = fu[outside], fv[outside]
            cu_, cv_ = np.clip(ru, 0.0, w - 1.0), np.clip(rv, 0.0, h - 1.0)
            fu[outside] = cu_
            fv[outside] = cv_
            ou = ru - cu_
            ov = rv - cv_
        j0 = fu.astype(np.intp)
        i0 = fv.astype(np.intp)
        if hi_u >= w - 1.0 and w > 1:
            np.minimum(j0, w - 2, out=j0)
        if hi_v >= h - 1.0 and h > 1:
            np.minimum(i0, h - 2, out=i0)
        tx = fu - j0
        ty = fv - i0
        idx = i0 * w
        idx += j0
        return shape, idx, tx, ty, outside, ou, ov

    def value(self, points: FloatArray) -> FloatArray:
        """Signed distance (m) at map-frame points (..., 2); shape (...)."""
        return self.query(points)[0]

    def query(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Signed distance and its exact gradient at map-frame points.

        Args:
            points: (..., 2) map-frame positions of the robot centre (m).

        Returns:
            (d, grad): d (...) in metres; grad (..., 2) in the map frame (m/m), the exact
            derivative of the bilinear (and, outside the grid, linearly continued) distance.

        Raises:
            QueryError: if a point is NaN or infinite, or ``points`` is not (..., 2).
        """
        shape, idx, tx, ty, outside, ou, ov = self._setup(points, "query")
        f = self._flat
        v = f["v"]
        w = f["w"]
        sx = 1 if w > 1 else 0
        sy = w if f["h"] > 1 else 0
        v00 = v.take(idx)
        idx += sx
        v01 = v.take(idx)
        idx += sy
        v11 = v.take(idx)
        idx -= sx
        v10 = v.take(idx)
        v01 -= v00  # d1 = v01 - v00
        v11 -= v10  # d2 = v11 - v10
        a = v01 * tx
        a += v00
        b = v11 * tx
        b += v10
        dv = b - a
        d = dv * ty
        d += a
        v11 -= v01
        v11 *= ty
        du = v11
        du += v01  # d1 + (d2 - d1) ty
        res = self.map.resolution
        if outside is not None and outside.size:
            # beyond the sampled grid: d = B(q) - |p - q| (q the nearest grid point), exact gradient
            dist = np.sqrt(ou * ou + ov * ov)
            d[outside] -= dist * res
            du[outside] = np.where(ou != 0.0, -ou / dist * res, du[outside])
            dv[outside] = np.where(ov != 0.0, -ov / dist * res, dv[outside])
        grad = np.empty((d.size, 2))
        kc, ks = f["rot"]
        if f["axis_aligned"]:
            np.multiply(du, kc, out=grad[:, 0])
            np.multiply(dv, kc, out=grad[:, 1])
        else:
            grad[:, 0] = du * kc - dv * ks
            grad[:, 1] = du * ks + dv * kc
        return d.reshape(shape), grad.reshape(shape + (2,))

    def normal(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Interpolated outward normal field and its exact Jacobian at map-frame points.

        Args:
            points: (..., 2) map-frame positions (m).

        Returns:
            (n, J): n (..., 2) map-frame normal (unit on boundaries, shorter across medial axes);
            J (..., 2, 2) with J[..., i, k] = d n_i / d p_k (1/m). Outside the sampled grid the
            field is held at its nearest sample (J's column along a clamped axis is zero).

        Raises:
            QueryError: if a point is NaN or infinite, or ``points`` is not (..., 2).
        """
        shape, idx, tx, ty, outside, ou, ov = self._setup(points, "normal")
        f = self._flat
        w = f["w"]
        sx = 1 if w > 1 else 0
        sy = w if f["h"] > 1 else 0
        idx *= 2  # interleaved (nx, ny) per cell
        i01 = idx + 2 * sx
        i10 = idx + 2 * sy
        i11 = i10 + 2 * sx
        n_pts = idx.size
        nout = np.empty((n_pts, 2))
        jac = np.empty((n_pts, 2, 2))
        kc, ks = f["rot"]
        clamped_u = outside[ou != 0.0] if outside is not None else None
        clamped_v = outside[ov != 0.0] if outside is not None else None
        g = f["n"]
        for comp in (0, 1):
            if comp:
                idx += 1
                i01 += 1
                i10 += 1
                i11 += 1
            g00 = g.take(idx)
            g01 = g.take(i01) - g00
            g10 = g.take(i10)
            g11 = g.take(i11) - g10
            a = g01 * tx + g00
            b = g11 * tx + g10
            dn_dv = b - a
            nout[:, comp] = dn_dv * ty + a
            dn_du = (g11 - g01) * ty + g01
            if clamped_u is not None:
                dn_du[clamped_u] = 0.0
                dn_dv[clamped_v] = 0.0
            jac[:, comp, 0] = dn_du * kc - dn_dv * ks
            jac[:, comp, 1] = dn_du * ks + dn_dv * kc
        return nout.reshape(shape + (2,)), jac.reshape(shape + (2, 2))

    # --- fast scalar path (for factors) ----------------------------------------------------------
    def query_scalar(self, x: float, y: float) -> tuple[float, float, float]:
        """Signed distance (m) and gradient (gx, gy) at one map-frame point; same numbers as :meth:`query`.

        Each instance carries a closure over its grid (set in ``__post_init__``) that shadows this
        method; this body only serves unbound calls such as ``ESDF.query_scalar(esdf, x, y)``.
        """
        return self.__dict__["query_scalar"](x, y)

    def normal_scalar(self, x: float, y: float) -> tuple[float, float, float, float, float, float]:
        """Normal field (nx, ny) and Jacobian (dnx/dx, dnx/dy, dny/dx, dny/dy) at one map-frame point.

        Same numbers as :meth:`normal`. Shadowed per instance by a closure (see :meth:`query_scalar`).
        """
        return self.__dict__["normal_scalar"](x, y)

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


def _make_scalar_queries(esdf: ESDF, f: dict) -> tuple[object, object]:
    """Closures computing exactly what ``query``/``normal`` compute, for one point, with plain floats."""
    lists: list[list[float]] = []  # values, nx, ny as Python lists, made on first use

    def make_lists() -> list[list[float]]:
        lists.extend([f["v"].tolist(), f["n"][0::2].tolist(), f["n"][1::2].tolist()])
        return lists
    h, w = f["h"], f["w"]
    au, bu, cu0, av, bv, cv0 = f["coef"]
    kc, ks = f["rot"]
    aligned = f["axis_aligned"]
    wmax, hmax = w - 1.0, h - 1.0
    jmax, imax = max(w - 2, 0), max(h - 2, 0)
    sx = 1 if w > 1 else 0
    sy = w if h > 1 else 0
    res = esdf.map.resolution
    source = esdf.map.source
    sqrt = math.sqrt

    def locate(x: float, y: float, what: str) -> tuple[int, float, float, float, float]:
        fu = x * au + cu0
        fv = y * bv + cv0
        if not aligned:
            fu += y * bu
            fv += x * av
        if fu - fu != 0.0 or fv - fv != 0.0:  # NaN or inf
            raise QueryError(f"ESDF {what}: point ({x}, {y}) is not finite in map {source}")
        ou = ov = 0.0
        if fu < 0.0:
            ou, fu = fu, 0.0
        elif fu > wmax:
            ou, fu = fu - wmax, wmax
        if fv < 0.0:
            ov, fv = fv, 0.0
        elif fv > hmax:
            ov, fv = fv - hmax, hmax
        j0 = int(fu)
        if j0 > jmax:
            j0 = jmax
        i0 = int(fv)
        if i0 > imax:
            i0 = imax
        return i0 * w + j0, fu - j0, fv - i0, ou, ov

    def query_scalar(x: float, y: float) -> tuple[float, float, float]:
        k, tx, ty, ou, ov = locate(x, y, "query")
        vals = (lists or make_lists())[0]
        v00 = vals[k]
        v01 = vals[k + sx]
        v10 = vals[k + sy]
        v11 = vals[k + sy + sx]
        d1 = v01 - v00
        d2 = v11 - v10
        a = d1 * tx + v00
        b = d2 * tx + v10
        dv = b - a
        d = dv * ty + a
        du = (d2 - d1) * ty + d1
        if ou != 0.0 or ov != 0.0:
            dist = sqrt(ou * ou + ov * ov)
            d -= dist * res
            if ou != 0.0:
                du = -ou / dist * res
            if ov != 0.0:
                dv = -ov / dist * res
        if aligned:
            return d, du * kc, dv * kc
        return d, du * kc - dv * ks, du * ks + dv * kc

    def normal_scalar(x: float, y: float) -> tuple[float, float, float, float, float, float]:
        k, tx, ty, ou, ov = locate(x, y, "normal")
        k01 = k + sx
        k10 = k + sy
        k11 = k10 + sx
        out = []
        for g in (lists or make_lists())[1:]:
            g00 = g[k]
            g01 = g[k01] - g00
            g10 = g[k10]
            g11 = g[k11] - g10
            a = g01 * tx + g00
            b = g11 * tx + g10
            dn_dv = b - a
            n = dn_dv * ty + a
            dn_du = (g11 - g01) * ty + g01
            if ou != 0.0:
                dn_du *= 0.0
            if ov != 0.0:
                dn_dv *= 0.0
            out.append((n, dn_du * kc - dn_dv * ks, dn_du * ks + dn_dv * kc))
        (nx, j00, j01), (ny, j10, j11) = out
        return nx, ny, j00, j01, j10, j11

    return query_scalar, normal_scalar
