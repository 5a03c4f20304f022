"""Procedural occupancy maps: the paper's random cluttered map and small test worlds.

Every world is returned as an :class:`~graphbounce.core.maps.OccupancyMap` built with
:func:`~graphbounce.core.maps.from_array`, in the ``map`` frame (metres). Random worlds take a
seed or a ``numpy.random.Generator``; the same seed gives the same map.

* :func:`random_cluttered` -- Sec. V-D / Fig. 7: a 22 x 22 m room at 0.04 m with cluttered boxes
  and discs, enclosed by walls, with discs around given points (start, goal) kept free.
* :func:`corridor` -- a straight walled corridor (for planner tests: a bounce on a side wall
  resets the cross-track uncertainty).
* :func:`box_room` -- an empty walled room, optionally with one box in the middle.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from graphbounce.core.maps import OccupancyMap, from_array
from graphbounce.errors import ConfigError


def _grid_centres(width_m: float, height_m: float, resolution: float, origin: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, int, int]:
    w = int(round(width_m / resolution))
    h = int(round(height_m / resolution))
    if w < 4 or h < 4:
        raise ConfigError(f"world size {width_m} x {height_m} m at {resolution} m/cell is too small (need >= 4 cells per side)")
    xs = origin[0] + (np.arange(w) + 0.5) * resolution
    ys = origin[1] + (np.arange(h) + 0.5) * resolution
    return xs, ys, w, h


def _walls(occ: np.ndarray, thickness_cells: int) -> None:
    t = max(int(thickness_cells), 0)
    if t:
        occ[:t, :] = True
        occ[-t:, :] = True
        occ[:, :t] = True
        occ[:, -t:] = True


def random_cluttered(
    seed: int | np.random.Generator = 0,
    size_m: float = 22.0,
    resolution: float = 0.04,
    n_obstacles: int = 50,
    keep_free: Sequence[tuple[float, float]] = ((-5.0, 1.0), (4.0, -3.0)),
    keep_free_radius: float = 1.0,
    wall_thickness: float = 0.2,
    obstacle_size: tuple[float, float] = (0.4, 1.8),
) -> OccupancyMap:
    """The random cluttered map of Sec. V-D (Fig. 7): a square room centred on the origin.

    Obstacles are axis-aligned or rotated boxes and discs with sizes uniform in ``obstacle_size``
    (m), placed uniformly; discs of ``keep_free_radius`` around ``keep_free`` points stay free and
    the free space not connected to the first ``keep_free`` point is filled.

    Args:
        seed: integer seed or a Generator (explicit randomness).
        size_m: side of the square room (m); the map spans [-size/2, size/2]^2.
        resolution: metres per cell (0.04 as in the paper).
        n_obstacles: number of obstacles.
        keep_free: map-frame points (m) kept free (the paper's start (-5, 1) and goal (4, -3)).
        keep_free_radius: radius (m) kept free around each of them.
        wall_thickness: thickness (m) of the enclosing wall.
        obstacle_size: (min, max) obstacle extent (m).

    Returns:
        The occupancy map (origin (-size/2, -size/2, 0)).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    half = size_m / 2.0
    xs, ys, w, h = _grid_centres(size_m, size_m, resolution, (-half, -half))
    X, Y = np.meshgrid(xs, ys)
    occ = np.zeros((h, w), dtype=bool)
    lo, hi = obstacle_size
    for _ in range(int(n_obstacles)):
        cx, cy = rng.uniform(-half + 1.0, half - 1.0, size=2)
        kind = rng.integers(0, 3)
        if kind == 2:  # disc
            r = rng.uniform(lo, hi) / 2.0
            occ |= (X - cx) ** 2 + (Y - cy) ** 2 <= r * r
        else:  # box, axis-aligned (kind 0) or rotated (kind 1)
            a, b = rng.uniform(lo, hi, size=2) / 2.0
            th = 0.0 if kind == 0 else rng.uniform(0.0, np.pi)
            c, s = np.cos(th), np.sin(th)
            u = c * (X - cx) + s * (Y - cy)
            v = -s * (X - cx) + c * (Y - cy)
            occ |= (np.abs(u) <= a) & (np.abs(v) <= b)
    for px, py in keep_free:
        occ &= (X - px) ** 2 + (Y - py) ** 2 > keep_free_radius**2
    _walls(occ, int(round(wall_thickness / resolution)))
    m = from_array(occ, resolution, origin=(-half, -half, 0.0), source=f"random_cluttered(seed={seed if not isinstance(seed, np.random.Generator) else 'rng'})")
    if keep_free:
        m = m.keep_free_component(np.asarray(keep_free[0], dtype=float))
        m = OccupancyMap(grid=m.grid, resolution=m.resolution, origin=m.origin, source=m.source.split(" (free")[0])
    return m


def corridor(
    length_m: float = 12.0,
    width_m: float = 1.2,
    resolution: float = 0.05,
    wall_thickness: float = 0.2,
) -> OccupancyMap:
    """A straight corridor along +x: free space x in [0, length], y in [-width/2, width/2].

    The walls (thickness ``wall_thickness``) close it on all four sides. The map frame has its
    origin at the corridor's left end on the centre line.
    """
    t = wall_thickness
    ox, oy = -t, -width_m / 2.0 - t
    xs, ys, w, h = _grid_centres(length_m + 2 * t, width_m + 2 * t, resolution, (ox, oy))
    X, Y = np.meshgrid(xs, ys)
    free = (X > 0.0) & (X < length_m) & (np.abs(Y) < width_m / 2.0)
    return from_array(~free, resolution, origin=(ox, oy, 0.0), source=f"corridor({length_m}x{width_m} m)")


def box_room(
    width_m: float = 6.0,
    height_m: float = 6.0,
    resolution: float = 0.05,
    box: tuple[float, float, float, float] | None = None,
    wall_thickness: float = 0.2,
) -> OccupancyMap:
    """A walled room with free space [0, width] x [0, height] (m) and an optional box.

    Args:
        box: (xmin, ymin, xmax, ymax) of an obstacle inside the room (m), or None.
    """
    t = wall_thickness
    xs, ys, w, h = _grid_centres(width_m + 2 * t, height_m + 2 * t, resolution, (-t, -t))
    X, Y = np.meshgrid(xs, ys)
    occ = ~((X > 0.0) & (X < width_m) & (Y > 0.0) & (Y < height_m))
    if box is not None:
        x0, y0, x1, y1 = box
        occ |= (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1)
    return from_array(occ, resolution, origin=(-t, -t, 0.0), source=f"box_room({width_m}x{height_m} m)")
