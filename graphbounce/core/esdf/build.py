"""ESDF construction step 4 and :func:`build_esdf`: exact distances from every cell to the tangent segments.

scipy's exact EDT feature transform gives every cell its nearest boundary cell; in free space and
up to ``_BAND_INSIDE`` cells inside obstacles the distance is to the nearest tangent segment of that
cell's crossings (:mod:`graphbounce.core.esdf.boundary`), improved by propagating each cell's best
crossing to its 4-neighbours until nothing improves; deeper inside it is the distance to the
boundary cell's mean point. The sign is the cell's (obstacle: negative), and the radius is subtracted.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from graphbounce.core.esdf.boundary import crossings, fit_boundary, segment_extents, segment_offset, sharpen_corners
from graphbounce.core.esdf.field import ESDF, EsdfConfig
from graphbounce.core.maps import OccupancyMap
from graphbounce.errors import MapError

_BAND_INSIDE = 8.0  # cells inside obstacles measured to the segments (the zero level when the radius is 0)
_MIN_CLEARANCE = 0.02  # cells: smallest |distance| of a cell centre (its sign is its cell's)
_MAX_SWEEPS = 200  # propagation sweeps of the neighbours' best crossings (stops when nothing improves)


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
    cr = crossings(obs)
    qx, qy, mx, my = fit_boundary(cr, sigma)
    fit_x, fit_y = qx, qy  # before corners are sharpened: the representative points deep inside
    qx, qy, mx, my, vertex = sharpen_corners(qx, qy, mx, my, cr)
    back, fwd = segment_extents(qx, qy, mx, my, cr)
    back[vertex] = 0.0
    fwd[vertex] = 0.0

    # Boundary cells (obstacle cells owning a crossing): a representative point for cells deep
    # inside obstacles and their own crossings as the first candidates.
    seeds = np.zeros(obs.shape, dtype=bool)
    seeds[cr.oi, cr.oj] = True
    si, sj = np.nonzero(seeds)
    ns = si.size
    seed_id = np.full(obs.shape, -1, dtype=np.int32)
    seed_id[si, sj] = np.arange(ns, dtype=np.int32)
    owner = seed_id[cr.oi, cr.oj]
    cnt = np.bincount(owner, minlength=ns)
    rep_x = np.bincount(owner, fit_x, ns) / cnt
    rep_y = np.bincount(owner, fit_y, ns) / cnt
    # each boundary cell's own crossings (at most 4), as slots padded with -1
    order = np.argsort(owner, kind="stable")
    so = owner[order]
    rank = np.arange(so.size) - np.searchsorted(so, so)
    slots = np.full((ns, 4), -1, dtype=np.int64)
    slots[so, rank] = order

    ind = ndimage.distance_transform_edt(~seeds, return_distances=False, return_indices=True)
    nearest = seed_id[ind[0, 1:-1, 1:-1], ind[1, 1:-1, 1:-1]]
    del ind
    f32 = np.float32
    # Deep inside obstacles the nearest boundary cell's mean fitted point is close enough (within
    # half a cell on clean shapes, ~1.5 cells on noisy maps; no robot centre gets that deep).
    gx = (np.arange(1.5, w + 1.0, dtype=f32)[None, :] - rep_x.astype(f32)[nearest]).ravel()
    gy = (np.arange(1.5, h + 1.0, dtype=f32)[:, None] - rep_y.astype(f32)[nearest]).ravel()
    nearest = nearest.ravel()
    dist = np.sqrt(gx * gx + gy * gy)
    # In free space and near the boundary inside, the distance to the tangent segments of the
    # candidate crossings: the EDT picks the nearest boundary cell *centre*, not the nearest point
    # of the sub-cell boundary, and a corner's vertex is where its two edges' segments meet.
    obst = obstacle.ravel()
    band = np.flatnonzero(~obst | (dist <= _BAND_INSIDE))
    brow = band // w
    bu = (band - brow * w).astype(f32) + f32(1.5)
    bv = brow.astype(f32) + f32(1.5)
    wp = w + 2
    pband = band + 2 * brow + (wp + 1)  # the band cells' flat indices in the padded grid
    del brow
    cand = slots[nearest[band]]
    qx, qy, mx, my, back, fwd = (a_.astype(f32) for a_ in (qx, qy, mx, my, back, fwd))
    best_k = cand[:, 0].copy()
    ex, ey = segment_offset(bu, bv, best_k, qx, qy, mx, my, back, fwd)
    best_d2 = ex * ex + ey * ey
    for m in range(1, 4):
        sel = np.flatnonzero(cand[:, m] >= 0)
        if sel.size == 0:
            break
        kk = cand[sel, m]
        ex, ey = segment_offset(bu[sel], bv[sel], kk, qx, qy, mx, my, back, fwd)
        dd2 = ex * ex + ey * ey
        better = dd2 < best_d2[sel]
        best_d2[sel[better]] = dd2[better]
        best_k[sel[better]] = kk[better]
    # Propagation: offer each cell's best crossing to its 4-neighbours (the first sweep also the
    # crossings next to it along the contour) until nothing improves. Afterwards no cell is farther
    # from its boundary point than a neighbour's boundary point is, so the field has no jumps
    # (the nearest boundary *cell* of the EDT is not always the one holding the nearest point).
    nxt_c, prv_c = cr.nxt, cr.prv

    def offer(tgt: np.ndarray, k0: np.ndarray, chain: bool, improved: np.ndarray) -> None:
        su, sv = bu[tgt], bv[tgt]
        for k1 in (k0, nxt_c[k0], prv_c[k0]) if chain else (k0,):
            ex, ey = segment_offset(su, sv, k1, qx, qy, mx, my, back, fwd)
            dd2 = ex * ex + ey * ey
            better = dd2 < best_d2[tgt] * f32(1.0 - 1e-6)
            tb = tgt[better]
            best_d2[tb] = dd2[better]
            best_k[tb] = k1[better]
            improved[tb] = True

    # first sweep over every band cell (the padded grid's obstacle ring has no band cells)
    grid_k = np.full((h + 2) * wp, -1, dtype=np.int32)
    grid_k[pband] = best_k
    improved = np.zeros(band.size, dtype=bool)
    known = best_k.copy()
    offsets = (1, -1, wp, -wp)
    for off in offsets:
        k0 = grid_k[pband + off]
        tgt = np.flatnonzero((k0 >= 0) & (k0 != known))
        offer(tgt, k0[tgt].astype(np.int64), True, improved)
    # then only around the cells that improved, until nothing does
    cpos = grid_k  # reuse: position of each padded cell in the band, -1 elsewhere
    cpos[pband] = np.arange(band.size, dtype=np.int32)
    active = np.flatnonzero(improved)
    for _ in range(_MAX_SWEEPS):
        if active.size == 0:
            break
        known = best_k[active]
        improved = np.zeros(band.size, dtype=bool)
        src = pband[active]
        for off in offsets:
            tgt = cpos[src - off]
            keep = tgt >= 0
            tgt, k0 = tgt[keep], known[keep]
            keep = k0 != best_k[tgt]
            offer(tgt[keep], k0[keep], False, improved)
        active = np.flatnonzero(improved)
    ex, ey = segment_offset(bu, bv, best_k, qx, qy, mx, my, back, fwd)
    best_d = np.sqrt(best_d2)
    # Direction from the foot point to the cell centre; on the boundary itself, the boundary normal.
    onb = best_d < 0.25
    bsafe = np.where(onb, f32(1.0), best_d)
    np.divide(gx, dist, out=gx, where=dist > 0)
    np.divide(gy, dist, out=gy, where=dist > 0)
    dist[band] = best_d
    into = np.where(obst[band], f32(-1.0), f32(1.0))  # the outward normal, before the sign flip below
    gx[band] = np.where(onb, mx[best_k] * into, ex / bsafe)
    gy[band] = np.where(onb, my[best_k] * into, ey / bsafe)
    np.maximum(dist, _MIN_CLEARANCE, out=dist)  # a cell centre is never exactly on the boundary: keep its sign
    raw = dist.astype(float)
    np.negative(raw, out=raw, where=obst)
    raw *= res
    raw = raw.reshape(h, w)
    values = raw - r
    if not np.any(values > 0):
        raise MapError(f"{occupancy.source}: no free space for a robot of radius {r} m (largest clearance {raw.max():.3f} m)")
    np.negative(gx, out=gx, where=obst)
    np.negative(gy, out=gy, where=obst)
    c, s_ = occupancy.cos_yaw, occupancy.sin_yaw
    normals = np.empty((h * w, 2))
    if s_ != 0.0 or c != 1.0:
        np.multiply(gx, f32(c), out=normals[:, 0])
        normals[:, 0] -= f32(s_) * gy
        np.multiply(gx, f32(s_), out=normals[:, 1])
        normals[:, 1] += f32(c) * gy
    else:
        normals[:, 0] = gx
        normals[:, 1] = gy
    normals = normals.reshape(h, w, 2)
    return ESDF(map=occupancy, values=values, normals=normals, robot_radius=r, raw_distance=raw)
