"""Occupancy grid maps with ROS map_server (nav2 ``map_io``) semantics.

A map YAML names an ``image`` (relative to the YAML's folder unless absolute), the ``resolution``
(metres per cell), the ``origin`` [x, y, yaw] (the pose in the ``map`` frame of the lower-left
corner of the lower-left pixel), ``negate``, ``occupied_thresh`` and ``free_thresh``, and an
optional ``mode`` (``trinary`` (default), ``scale`` or ``raw``). Images are read as nav2 does:
grey, or the mean of R, G, B (and, in trinary mode, alpha); image row 0 is the top of the map.

Internally the grid is stored with row 0 at the **bottom** (``grid[row, col]``, row along +y of
the grid frame), so cell (row, col) covers grid-frame x in [col, col+1)*res and y in
[row, row+1)*res. The grid frame is the map frame moved to ``origin`` and rotated by its yaw.
Cell values follow ``nav_msgs/OccupancyGrid``: -1 unknown, 0 free, 100 occupied, 1..99 in scale mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from graphbounce.core.types import BoolArray, FloatArray, IntArray
from graphbounce.errors import MapError

UNKNOWN = -1
FREE = 0
OCCUPIED = 100
_MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True)
class OccupancyMap:
    """An occupancy grid in the ``map`` frame.

    Attributes:
        grid: (H, W) int8, row 0 at the bottom; -1 unknown, 0 free, 100 occupied (1..99 in scale mode).
        resolution: metres per cell (> 0).
        origin: (x, y, yaw) of the grid's lower-left corner in the map frame (m, m, rad).
        source: where the map came from (file path or a description), used in error messages.
    """

    grid: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: str = "<array>"
    cos_yaw: float = field(init=False, repr=False)
    sin_yaw: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.grid.ndim != 2 or self.grid.size == 0:
            raise MapError(f"{self.source}: grid must be a non-empty 2-D array, got shape {self.grid.shape}")
        if not (isinstance(self.resolution, (int, float)) and math.isfinite(self.resolution) and self.resolution > 0):
            raise MapError(f"{self.source}: field 'resolution' must be a positive number, got {self.resolution!r}")
        object.__setattr__(self, "cos_yaw", math.cos(self.origin[2]))
        object.__setattr__(self, "sin_yaw", math.sin(self.origin[2]))

    @property
    def height(self) -> int:
        """Number of rows (cells along the grid's y axis)."""
        return int(self.grid.shape[0])

    @property
    def width(self) -> int:
        """Number of columns (cells along the grid's x axis)."""
        return int(self.grid.shape[1])

    def obstacle_mask(self, unknown_is_obstacle: bool = True, occupied_min: int = 50) -> BoolArray:
        """Cells the robot cannot be in: occupied (value >= ``occupied_min``) and, by default, unknown.

        Object interiors in real maps are usually unknown grey, so unknown counts as obstacle by default.
        """
        mask = self.grid >= occupied_min
        if unknown_is_obstacle:
            mask |= self.grid < 0
        return mask

    # --- transforms -------------------------------------------------------------------------
    def world_to_grid(self, points: FloatArray) -> FloatArray:
        """Map-frame points (..., 2) in metres -> continuous grid coordinates (..., 2) in cells (col, row).

        Cell (row, col) covers [col, col+1) x [row, row+1); its centre is (col + 0.5, row + 0.5).
        """
        p = np.asarray(points, dtype=float)
        dx = p[..., 0] - self.origin[0]
        dy = p[..., 1] - self.origin[1]
        u = (self.cos_yaw * dx + self.sin_yaw * dy) / self.resolution
        v = (-self.sin_yaw * dx + self.cos_yaw * dy) / self.resolution
        return np.stack([u, v], axis=-1)

    def grid_to_world(self, uv: FloatArray) -> FloatArray:
        """Continuous grid coordinates (..., 2) (col, row in cells) -> map-frame points (..., 2) in metres."""
        q = np.asarray(uv, dtype=float) * self.resolution
        x = self.origin[0] + self.cos_yaw * q[..., 0] - self.sin_yaw * q[..., 1]
        y = self.origin[1] + self.sin_yaw * q[..., 0] + self.cos_yaw * q[..., 1]
        return np.stack([x, y], axis=-1)

    def world_to_cell(self, points: FloatArray) -> IntArray:
        """Map-frame points (..., 2) -> integer cell indices (..., 2) as (row, col); may lie outside the grid."""
        uv = np.floor(self.world_to_grid(points)).astype(np.int64)
        return np.stack([uv[..., 1], uv[..., 0]], axis=-1)

    def cell_to_world(self, cells: IntArray) -> FloatArray:
        """Integer cells (..., 2) as (row, col) -> map-frame coordinates (..., 2) of the cell centres."""
        c = np.asarray(cells, dtype=float)
        return self.grid_to_world(np.stack([c[..., 1] + 0.5, c[..., 0] + 0.5], axis=-1))

    def in_bounds(self, cells: IntArray) -> BoolArray:
        """True where (row, col) cells (..., 2) lie inside the grid."""
        c = np.asarray(cells)
        return (c[..., 0] >= 0) & (c[..., 0] < self.height) & (c[..., 1] >= 0) & (c[..., 1] < self.width)

    def vector_to_grid(self, vectors: FloatArray) -> FloatArray:
        """Rotate map-frame direction vectors (..., 2) into the grid frame (no scaling)."""
        v = np.asarray(vectors, dtype=float)
        return np.stack([self.cos_yaw * v[..., 0] + self.sin_yaw * v[..., 1], -self.sin_yaw * v[..., 0] + self.cos_yaw * v[..., 1]], -1)

    def vector_to_world(self, vectors: FloatArray) -> FloatArray:
        """Rotate grid-frame direction vectors (..., 2) into the map frame (no scaling)."""
        v = np.asarray(vectors, dtype=float)
        return np.stack([self.cos_yaw * v[..., 0] - self.sin_yaw * v[..., 1], self.sin_yaw * v[..., 0] + self.cos_yaw * v[..., 1]], -1)

    def bounds(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds [xmin, ymin, xmax, ymax] (m) of the grid's four corners in the map frame."""
        corners = self.grid_to_world(np.array([[0, 0], [self.width, 0], [0, self.height], [self.width, self.height]], float))
        return (float(corners[:, 0].min()), float(corners[:, 1].min()), float(corners[:, 0].max()), float(corners[:, 1].max()))

    # --- derived maps -------------------------------------------------------------------------
    def with_grid(self, grid: np.ndarray, source: str | None = None) -> "OccupancyMap":
        """A copy with another grid of the same shape (same resolution and origin)."""
        return OccupancyMap(grid=grid, resolution=self.resolution, origin=self.origin, source=source or self.source)

    def keep_free_component(self, point: FloatArray, unknown_is_obstacle: bool = True) -> "OccupancyMap":
        """Mark every free cell not 4-connected to ``point`` (map frame, m) as occupied.

        Use this where enclosed regions load as free (e.g. the box interiors of nav2's depot map).

        Raises:
            MapError: if ``point`` is outside the map or not in a free cell.
        """
        cell = self.world_to_cell(np.asarray(point, dtype=float))
        free = ~self.obstacle_mask(unknown_is_obstacle)
        if not bool(self.in_bounds(cell)) or not free[cell[0], cell[1]]:
            raise MapError(f"{self.source}: seed point {tuple(np.round(point, 3))} is not in a free cell of the map")
        labels, _ = ndimage.label(free)
        keep = labels == labels[cell[0], cell[1]]
        grid = self.grid.copy()
        grid[free & ~keep] = OCCUPIED
        return self.with_grid(grid, f"{self.source} (free component of {tuple(np.round(point, 3))})")


def from_array(
    occupied: np.ndarray,
    resolution: float,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    unknown: np.ndarray | None = None,
    row0_top: bool = False,
    source: str = "<array>",
) -> OccupancyMap:
    """Build a map from boolean arrays (for tests and procedural worlds).

    Args:
        occupied: (H, W) bool, True where occupied.
        resolution: metres per cell.
        origin: (x, y, yaw) of the lower-left corner in the map frame.
        unknown: optional (H, W) bool, True where unknown.
        row0_top: True if row 0 of the arrays is the top of the map (image order); default bottom.
    """
    occ = np.asarray(occupied, dtype=bool)
    grid = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    if unknown is not None:
        grid[np.asarray(unknown, dtype=bool) & ~occ] = UNKNOWN
    if row0_top:
        grid = grid[::-1].copy()
    return OccupancyMap(grid=grid, resolution=float(resolution), origin=tuple(float(o) for o in origin), source=source)  # type: ignore[arg-type]


def _field(doc: dict[str, Any], key: str, path: Path, kind: type | tuple[type, ...], required: bool = True, default: Any = None) -> Any:
    if key not in doc:
        if required:
            raise MapError(f"{path}: missing required field '{key}'")
        return default
    value = doc[key]
    if isinstance(value, bool) and kind is not bool and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise MapError(f"{path}: field '{key}' must be {_kind_name(kind)}, got {value!r}")
    if not isinstance(value, kind):
        raise MapError(f"{path}: field '{key}' must be {_kind_name(kind)}, got {type(value).__name__} {value!r}")
    return value


def _kind_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(k.__name__ for k in kinds)


def _pnm_maxval(path: Path) -> float | None:
    """The maxval of a binary/ASCII PGM/PPM header (what a 16-bit PGM's shades are relative to), else None."""
    try:
        head = path.open("rb").read(512)
    except OSError:
        return None
    if head[:2] not in (b"P2", b"P5", b"P3", b"P6"):
        return None
    tokens: list[bytes] = []
    for line in head.split(b"\n"):
        tokens.extend(line.split(b"#", 1)[0].split())
        if len(tokens) >= 4:
            break
    try:
        return float(int(tokens[3]))
    except (IndexError, ValueError):
        return None


def _read_image(path: Path, yaml_path: Path | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Read an image as (H, W, C) float channels in [0, 1] plus an optional (H, W) alpha in [0, 1]."""
    from PIL import Image, UnidentifiedImageError

    where = f"{yaml_path}: field 'image': " if yaml_path is not None else ""
    if not path.is_file():
        raise MapError(f"{where}map image {path} not found")
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode in ("1", "L", "P", "I", "I;16", "F", "LA", "PA", "RGB", "RGBA"):
                if mode == "P" or mode == "PA":
                    im = im.convert("RGBA")
                    mode = "RGBA"
                if mode in ("I", "I;16", "I;16B", "I;16L", "F"):
                    arr = np.asarray(im, dtype=float)
                    peak = _pnm_maxval(path) or (65535.0 if mode.startswith("I;16") or arr.max(initial=0) > 255 else 255.0)
                    return (arr / peak)[..., None], None
                arr = np.asarray(im, dtype=float)
            else:
                arr = np.asarray(im.convert("RGBA"), dtype=float)
                mode = "RGBA"
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise MapError(f"{where}cannot read map image {path} ({exc})") from exc
    if arr.size == 0:
        raise MapError(f"{where}map image {path} is empty")
    if mode == "1":
        return arr[..., None].astype(float), None
    arr = arr / 255.0
    if arr.ndim == 2:
        return arr[..., None], None
    if mode in ("LA",):
        return arr[..., :1], arr[..., 1]
    if mode == "RGBA":
        return arr[..., :3], arr[..., 3]
    return arr[..., :3], None


def load_map(yaml_path: str | Path) -> OccupancyMap:
    """Load a ROS map_server map (YAML + PGM/PNG) exactly as nav2's ``map_io`` does.

    Args:
        yaml_path: path to the map YAML.

    Returns:
        The map, grid row 0 at the bottom, in the ``map`` frame.

    Raises:
        MapError: naming the file and field, for a missing/unreadable file, a missing field or one
            of the wrong type, an origin not of length 3, an unknown mode, a non-positive resolution.
    """
    import yaml

    path = Path(yaml_path)
    if not path.is_file():
        raise MapError(f"{path}: map YAML not found")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        what = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise MapError(f"{where}: not valid YAML ({what}); expected a map_server YAML mapping") from None
    except UnicodeDecodeError as exc:
        raise MapError(f"{path}: not a text file ({exc.reason} at byte {exc.start}); expected a map_server YAML") from None
    if not isinstance(doc, dict):
        raise MapError(f"{path}: expected a YAML mapping with map_server fields, got {type(doc).__name__}")
    image = _field(doc, "image", path, str)
    if not image:
        raise MapError(f"{path}: field 'image' is empty")
    resolution = float(_field(doc, "resolution", path, (int, float)))
    if not math.isfinite(resolution) or resolution <= 0:
        raise MapError(f"{path}: field 'resolution' must be positive, got {resolution}")
    origin = _field(doc, "origin", path, list)
    if len(origin) != 3 or not all(isinstance(o, (int, float)) and not isinstance(o, bool) for o in origin):
        raise MapError(f"{path}: field 'origin' must be a list of 3 numbers [x, y, yaw], got {origin!r}")
    if not all(math.isfinite(float(o)) for o in origin):
        raise MapError(f"{path}: field 'origin' must be finite, got {origin!r}")
    negate = _field(doc, "negate", path, (int, bool))
    occ_th = float(_field(doc, "occupied_thresh", path, (int, float)))
    free_th = float(_field(doc, "free_thresh", path, (int, float)))
    if not (0.0 <= free_th <= occ_th <= 1.0):
        raise MapError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1, got free_thresh={free_th}, occupied_thresh={occ_th}")
    mode = _field(doc, "mode", path, str, required=False, default="trinary")
    if mode not in _MODES:
        raise MapError(f"{path}: field 'mode' must be one of {', '.join(_MODES)}, got {mode!r}")
    image_path = Path(image) if Path(image).is_absolute() else path.parent / image

    channels, alpha = _read_image(image_path, path)
    if mode == "trinary" and alpha is not None:
        # nav2 averages (opaque-high) alpha in with the R, G, B channels in trinary mode; a grey
        # image's pixel reads as R = G = B = grey, so grey + alpha is (3 grey + alpha) / 4.
        shade = (3.0 * channels.mean(axis=-1) + alpha) / 4.0
    else:
        shade = channels.mean(axis=-1)
    occ = shade if negate else 1.0 - shade
    grid = np.full(shade.shape, UNKNOWN, dtype=np.int8)
    if mode == "trinary":
        grid[occ > occ_th] = OCCUPIED
        grid[occ < free_th] = FREE
    elif mode == "scale":
        mid = (occ >= free_th) & (occ <= occ_th)
        if occ_th > free_th:
            grid[mid] = np.rint((occ[mid] - free_th) / (occ_th - free_th) * 100.0).astype(np.int8)
        grid[occ > occ_th] = OCCUPIED
        grid[occ < free_th] = FREE
        if alpha is not None:
            grid[alpha < 1.0] = UNKNOWN
    else:  # raw
        raw = np.round(shade * 255.0)
        ok = (raw >= 0) & (raw <= 100)
        grid[ok] = raw[ok].astype(np.int8)
    grid = grid[::-1].copy()  # image row 0 is the top; store row 0 at the bottom
    return OccupancyMap(grid=grid, resolution=resolution, origin=(float(origin[0]), float(origin[1]), float(origin[2])), source=str(path))


def save_map(m: OccupancyMap, yaml_path: str | Path) -> Path:
    """Write ``m`` as a trinary map_server map (YAML + PGM beside it), atomically.

    Free is written as 254, occupied 0, unknown 205 (the map_saver convention).
    """
    import os
    import tempfile

    from PIL import Image

    path = Path(yaml_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full(m.grid.shape, 205, dtype=np.uint8)
    img[m.grid == FREE] = 254
    img[m.grid >= 50] = 0
    pgm = path.with_suffix(".pgm")
    fd, tmp = tempfile.mkstemp(dir=pgm.parent, suffix=".pgm.tmp")
    os.close(fd)
    Image.fromarray(img[::-1]).save(tmp, format="PPM")
    os.replace(tmp, pgm)
    text = (
        f"image: {pgm.name}\nmode: trinary\nresolution: {m.resolution!r}\n"
        f"origin: [{m.origin[0]!r}, {m.origin[1]!r}, {m.origin[2]!r}]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".yaml.tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path
