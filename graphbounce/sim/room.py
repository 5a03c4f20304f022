"""The paper-localization room: our own 17.6 x 12.4 m layout replicating the paper's Sec. V-C setting.

Outer walls, an interior wall, axis-aligned and rotated boxes, a shelf and a round pillar, so the
seven contacts of the tour have diverse outward normals. Built procedurally at 0.05 m; the bundled
copy (``graphbounce/data/maps/paper_room.yaml``) is written by ``scripts/make_paper_room.py``.
"""

from __future__ import annotations

import math

import numpy as np

from graphbounce.core.maps import OccupancyMap, from_array

ROOM_SIZE = (17.6, 12.4)  # m
RESOLUTION = 0.05  # m/cell
WALL = 0.15  # m
START_POSE = (1.5, 1.5, 0.0)  # x, y, yaw in map (m, rad)

# (centre x, centre y, size x, size y, angle rad)
BOXES: tuple[tuple[float, float, float, float, float], ...] = (
    (4.5, 3.25, 2.0, 1.5, 0.0),  # box A
    (12.6, 2.4, 0.2, 4.5, 0.0),  # interior wall from the south wall
    (11.25, 8.9, 1.5, 1.8, 0.0),  # box B
    (5.0, 8.5, 2.0, 1.0, math.radians(30.0)),  # box C (rotated)
    (15.2, 9.0, 1.0, 1.0, math.radians(45.0)),  # box D (diamond)
    (8.25, 11.9, 2.5, 0.7, 0.0),  # shelf on the north wall
)
PILLARS: tuple[tuple[float, float, float], ...] = ((9.0, 4.0, 0.5),)  # (x, y, radius)


def build_paper_room() -> OccupancyMap:
    """The room as an occupancy map (origin (0, 0, 0), 0.05 m cells, 352 x 248)."""
    w = int(round(ROOM_SIZE[0] / RESOLUTION))
    h = int(round(ROOM_SIZE[1] / RESOLUTION))
    xs = (np.arange(w) + 0.5) * RESOLUTION
    ys = (np.arange(h) + 0.5) * RESOLUTION
    x, y = np.meshgrid(xs, ys)
    occ = (x < WALL) | (x > ROOM_SIZE[0] - WALL) | (y < WALL) | (y > ROOM_SIZE[1] - WALL)
    for cx, cy, sx, sy, a in BOXES:
        c, s = math.cos(a), math.sin(a)
        u = c * (x - cx) + s * (y - cy)
        v = -s * (x - cx) + c * (y - cy)
        occ |= (np.abs(u) <= sx / 2) & (np.abs(v) <= sy / 2)
    for cx, cy, r in PILLARS:
        occ |= np.hypot(x - cx, y - cy) <= r
    return from_array(occ, RESOLUTION, (0.0, 0.0, 0.0), source="paper_room (procedural)")


def paper_tour_targets() -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The seven planned contacts: (point on the obstacle surface, outward unit normal), map frame."""
    d45 = math.sqrt(0.5)
    c30 = math.cos(math.radians(30.0))
    s30 = math.sin(math.radians(30.0))
    # box C short west face: centre (5, 8.5) - 1.0 * (cos30, sin30), normal -(cos30, sin30)
    cfx, cfy = 5.0 - 1.0 * c30, 8.5 - 1.0 * s30
    return [
        ((4.5, 2.5), (0.0, -1.0)),  # box A, south face
        ((9.0 + 0.5 * d45, 4.0 - 0.5 * d45), (d45, -d45)),  # pillar, south-east
        ((12.5, 3.2), (-1.0, 0.0)),  # interior wall, west face
        ((15.2 - 0.5 * d45 * 1.0, 9.0 - 0.5 * d45 * 1.0), (-d45, -d45)),  # box D, south-west face
        ((11.25, 9.8), (0.0, 1.0)),  # box B, north face
        ((cfx, cfy), (-c30, -s30)),  # box C, short west face
        ((WALL, 6.0), (1.0, 0.0)),  # west wall
    ]
