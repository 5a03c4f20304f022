"""TUM trajectory files (evo-compatible): ``timestamp tx ty tz qx qy qz qw`` per line, map frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graphbounce.core.geometry import quaternion_to_yaw, yaw_to_quaternion
from graphbounce.errors import RunError
from graphbounce.io.atomic import atomic_path
from graphbounce.run import PoseSeries


def write_tum(path: str | Path, t: np.ndarray, pose: np.ndarray) -> Path:
    """Write planar poses (N, 3) (x, y, yaw; m, rad) with stamps (N,) (s) as a TUM file, atomically."""
    t = np.asarray(t, dtype=float)
    pose = np.asarray(pose, dtype=float)
    q = yaw_to_quaternion(pose[:, 2])
    data = np.column_stack([t, pose[:, 0], pose[:, 1], np.zeros(len(t)), q])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, fmt=["%.9f"] + ["%.9g"] * 7, header="timestamp tx ty tz qx qy qz qw")
    return Path(path)


def read_tum(path: str | Path) -> PoseSeries:
    """Read a TUM file into planar poses (yaw from the quaternion).

    Raises:
        RunError: if the file is missing, empty or a line does not have 8 numbers.
    """
    p = Path(path)
    if not p.is_file():
        raise RunError(f"{p}: {'a directory, not a TUM file' if p.is_dir() else 'TUM file not found'}")
    rows = []
    for lineno, line in enumerate(p.read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise RunError(f"{p}:{lineno}: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError as exc:
            raise RunError(f"{p}:{lineno}: not a number ({exc})") from exc
    if not rows:
        raise RunError(f"{p}: TUM file has no poses")
    a = np.asarray(rows)
    if not np.all(np.isfinite(a)):
        raise RunError(f"{p}: TUM file has NaN/inf values")
    return PoseSeries(t=a[:, 0], pose=np.column_stack([a[:, 1], a[:, 2], quaternion_to_yaw(a[:, 4:8])]))
