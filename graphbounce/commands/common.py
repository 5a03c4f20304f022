"""Checks and helpers shared by the subcommands: warnings, output paths, poses on the map, the rerun viewer.

Warnings go to stderr, one line each, as ``graphbounce <command>: warning: <message>``; errors are
raised as :class:`~graphbounce.errors.GraphBounceError` subclasses and printed by ``graphbounce.cli``.
"""

from __future__ import annotations

import math
import socket
import sys
import tempfile
from pathlib import Path
from typing import Sequence
from urllib.parse import urlsplit

import numpy as np

from graphbounce.checks import map_name, on_map, yaw_in_degrees
from graphbounce.core.esdf import ESDF
from graphbounce.errors import ConfigError

DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


def warn(command: str, message: str) -> None:
    """Print ``graphbounce <command>: warning: <message>`` as one line on stderr."""
    print(f"graphbounce {command}: warning: {' '.join(message.split())}", file=sys.stderr)


def note(command: str, message: str) -> None:
    """Print ``graphbounce <command>: note: <message>`` as one line on stderr (a choice made for the user, not a problem)."""
    print(f"graphbounce {command}: note: {' '.join(message.split())}", file=sys.stderr)


def _check_parent(p: Path, option: str, shown: Path | None = None) -> None:
    """The nearest existing ancestor of ``p`` must be a directory in which a file can be created (tried, then removed).

    ``shown`` is the path the message names (default ``p``)."""
    shown = p if shown is None else shown
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {shown}: {parent} is a file, not a directory")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise ConfigError(f"{option} {shown}: cannot create files in {parent} ({exc.strerror or exc})") from None


def check_output_file(path: str | Path | None, option: str, suffix: str | None = None) -> Path | None:
    """Fail early (before any work) if the file ``path`` cannot be written: it is a directory, a parent is a file or not writable.

    Args:
        path: the file the command will write (None: nothing to check).
        option: the option's name for the message (e.g. ``--out``).
        suffix: the file name's required ending (e.g. ``.rrd``), or None.

    Raises:
        ConfigError: naming the option, the path and the obstacle.
    """
    if path is None:
        return None
    p = Path(path)
    if suffix is not None and p.suffix != suffix:
        raise ConfigError(f"{option} {p}: expected a file name ending in {suffix}")
    if p.is_dir():
        raise ConfigError(f"{option} {p}: is a directory; expected a file name")
    _check_parent(p, option)  # outputs are written atomically: a temporary file beside p, renamed onto it
    return p


def check_output_dir(path: str | Path, option: str) -> Path:
    """Like :func:`check_output_file` for a directory the command creates or fills (an existing directory is fine)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{option} {p}: is a file; expected a directory")
    _check_parent(p / "summary.json", option, shown=p)
    return p


def require_on_map(esdf: ESDF, xy: Sequence[float], option: str) -> float:
    """The ESDF (m) at ``xy`` (map frame, m); raises if the point lies outside the map's grid.

    Raises:
        ConfigError: ``xy`` is not finite or outside the map, with the map's bounds.
    """
    x, y = float(xy[0]), float(xy[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(f"{option} {x:g} {y:g}: coordinates must be finite numbers (m)")
    if not on_map(esdf, x, y):
        b = esdf.map.bounds()
        raise ConfigError(f"{option} {x:g} {y:g}: outside the map {map_name(esdf)} "
                          f"(x [{b[0]:.2f}, {b[2]:.2f}] m, y [{b[1]:.2f}, {b[3]:.2f}] m)")
    return float(esdf.value(np.array([x, y])))


def require_free(esdf: ESDF, xy: Sequence[float], option: str) -> None:
    """Raise unless ``xy`` is on the map and in free space for the robot (ESDF > 0).

    Raises:
        ConfigError: outside the map, or inside an obstacle (with the ESDF value and robot radius).
    """
    d = require_on_map(esdf, xy, option)
    if d <= 0.0:
        raise ConfigError(f"{option} {float(xy[0]):g} {float(xy[1]):g}: inside an obstacle of {map_name(esdf)} "
                          f"(ESDF {d:.3f} m for robot radius {esdf.robot_radius:g} m; expected > 0)")


def warn_yaw(command: str, option: str, yaw: float) -> None:
    """Warn when a yaw (rad) is larger in magnitude than 2 pi, i.e. looks like degrees."""
    message = yaw_in_degrees(option, yaw)
    if message:
        warn(command, message)


def warn_run_problems(command: str, problems: list[str]) -> None:
    """Print each of :func:`graphbounce.checks.run_problems`' messages as a warning."""
    for message in problems:
        warn(command, message)


def viewer_unreachable(url: str | None) -> str | None:
    """Why no rerun viewer accepts connections at ``url`` (default :data:`DEFAULT_VIEWER_URL`), or None if one does."""
    u = url or DEFAULT_VIEWER_URL
    parts = urlsplit(u.split("+", 1)[1] if u.startswith("rerun+") else u)
    host, port = parts.hostname, parts.port
    if not host or port is None:
        return f"--url {u}: expected rerun+http://HOST:PORT/proxy"
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return None
    except OSError as exc:
        return f"no rerun viewer listening at {u} ({exc.strerror or exc})"
