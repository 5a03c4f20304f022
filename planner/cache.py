"""Roadmap cache (in memory and on disk) and the stderr progress reporter of long planner calls.

A roadmap depends only on the ESDF (values and normals on the map grid, the robot radius), the
:class:`~planner.roadmap.RoadmapConfig` and the raw-grid contact zone of its edge filter. Its key is a BLAKE2b digest
of the map's occupancy grid, resolution and origin, the robot radius, the ESDF values and normals, every roadmap
parameter, the contact zone, the cache format version and the source of the modules that build it, so a changed map,
radius, parameter or code never hits a stale entry.

Disk location: ``$GRAPHBOUNCE_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/graphbounce``, else
``~/.cache/graphbounce``; one ``roadmap-<key>.npz`` per entry, written atomically (temporary file
in the same folder, then ``os.replace``). ``GRAPHBOUNCE_CACHE_DIR=off`` disables the disk cache. An
unreadable or inconsistent file is rebuilt with a :class:`RuntimeWarning`.

Progress: :class:`Progress` prints ``label: message (elapsed s)`` lines to stderr, only once a call
has run for more than 2 s (then at most once a second); :meth:`Progress.step` does it from a timer
thread for a block that cannot report from inside; ``GRAPHBOUNCE_PROGRESS=0`` silences it.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import threading
import time
import warnings
import weakref
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterator, TextIO

import numpy as np

FORMAT_VERSION = 3  # 2: forward CSR rows sorted by edge length; 3: edges filtered by the raw-grid clearance
_MEMORY: "OrderedDict[str, dict[str, Any]]" = OrderedDict()
_MEMORY_MAX = 8
_KEYS: "weakref.WeakKeyDictionary[Any, dict[Any, str]]" = weakref.WeakKeyDictionary()
_ARRAYS = ("points", "normals", "kinds", "indptr", "indices", "lengths", "rindptr", "rindices", "rlengths")


class Progress:
    """Progress lines on stderr for calls that run longer than ``after`` seconds.

    Args:
        label: prefix of every line.
        after: silent for this long (s).
        every: at most one line per this many seconds.
        stream: output stream (default ``sys.stderr``).
    """

    def __init__(self, label: str, after: float = 2.0, every: float = 1.0, stream: TextIO | None = None) -> None:
        self.label = label
        self.after = after
        self.every = every
        self.stream = stream
        self.t0 = time.perf_counter()
        self.last = -1.0
        self.printed = 0
        self.enabled = os.environ.get("GRAPHBOUNCE_PROGRESS", "1") not in ("0", "off", "false", "")

    def update(self, message: str) -> None:
        """Print ``message`` if the call has run for more than ``after`` s and none was printed in the last ``every`` s."""
        if not self.enabled:
            return
        now = time.perf_counter() - self.t0
        if now < self.after or (self.last >= 0 and now - self.last < self.every):
            return
        self.last = now
        self.printed += 1
        print(f"{self.label}: {message} ({now:.1f} s)", file=self.stream or sys.stderr, flush=True)

    @contextmanager
    def step(self, message: str) -> Iterator[None]:
        """Run a block that cannot report from inside (one long library call, e.g. building an ESDF): while it runs past
        ``after`` s of this reporter's life, a timer thread prints ``message`` (then at most once every ``every`` s)."""
        if not self.enabled:
            yield
            return
        stop = threading.Event()

        def watch() -> None:
            wait = max(self.after - (time.perf_counter() - self.t0), 0.0)
            while not stop.wait(wait):
                self.update(message)
                wait = max(self.every, 0.05)

        th = threading.Thread(target=watch, name="graphbounce-progress", daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()

    def done(self, message: str) -> None:
        """Final line, printed only if progress lines were printed (or the call ran longer than ``after``)."""
        if self.enabled and (self.printed or time.perf_counter() - self.t0 >= self.after):
            print(f"{self.label}: {message} ({time.perf_counter() - self.t0:.1f} s)", file=self.stream or sys.stderr, flush=True)


def cache_dir() -> Path | None:
    """The disk cache folder, or None when disabled (``GRAPHBOUNCE_CACHE_DIR=off``)."""
    env = os.environ.get("GRAPHBOUNCE_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "graphbounce"


def roadmap_key(esdf: Any, config: Any, contact_zone: float | None = None) -> str:
    """Content key (hex) of the roadmap of ``esdf`` with ``config`` and the raw-grid ``contact_zone`` (m; None: no raw-grid
    filter) (see the module docstring).

    Memoised per ESDF object (the arrays of an ESDF are not modified after it is built).
    """
    try:
        memo = _KEYS.setdefault(esdf, {})
    except TypeError:  # not weak-referenceable
        memo = {}
    hit = memo.get((config, contact_zone))
    if hit is None:
        hit = memo[(config, contact_zone)] = _content_key(esdf, config, contact_zone)
    return hit


def code_version() -> str:
    """A hash of the source of the modules that build a roadmap (this one, :mod:`planner.roadmap`, its sampling, edge
    checks and spanner): a roadmap built by other code is never a cache hit, with or without a bump of :data:`FORMAT_VERSION`."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        h = hashlib.blake2b(digest_size=12)
        here = Path(__file__).resolve().parent
        for name in ("cache.py", "roadmap.py", "freespace.py", "collision.py", "spanner.py", "rawgrid.py"):
            h.update((here / name).read_bytes())
        _CODE_VERSION = h.hexdigest()
    return _CODE_VERSION


_CODE_VERSION: str | None = None


def _content_key(esdf: Any, config: Any, contact_zone: float | None) -> str:
    h = hashlib.blake2b(digest_size=20)
    h.update(code_version().encode())
    m = esdf.map
    grid = np.ascontiguousarray(m.grid)
    h.update(json.dumps({"v": FORMAT_VERSION, "res": float(m.resolution), "origin": [float(x) for x in m.origin],
                         "shape": list(grid.shape), "dtype": str(grid.dtype), "radius": float(esdf.robot_radius),
                         "config": asdict(config), "contact_zone": contact_zone}, sort_keys=True).encode())
    h.update(grid.tobytes())
    h.update(np.ascontiguousarray(esdf.values, dtype=float).tobytes())
    h.update(np.ascontiguousarray(esdf.normals, dtype=float).tobytes())
    return h.hexdigest()


def _check(d: dict[str, Any]) -> None:
    n = len(d["points"])
    if d["points"].shape != (n, 2) or d["normals"].shape != (n, 2) or d["kinds"].shape != (n,):
        raise ValueError("sample arrays disagree")
    for p, i, ln in (("indptr", "indices", "lengths"), ("rindptr", "rindices", "rlengths")):
        ptr = d[p]
        if ptr.shape != (n + 1,) or ptr[0] != 0 or np.any(np.diff(ptr) < 0) or ptr[-1] != len(d[i]) or len(d[i]) != len(d[ln]):
            raise ValueError(f"{p} is not a CSR index of {i}")
        if len(d[i]) and (d[i].min() < 0 or d[i].max() >= n or not np.all(np.isfinite(d[ln]))):
            raise ValueError(f"{i} out of range")


def load(key: str) -> dict[str, Any] | None:
    """The cached arrays of ``key`` (memory first, then disk), or None. A corrupt file warns and returns None."""
    hit = _MEMORY.get(key)
    if hit is not None:
        _MEMORY.move_to_end(key)
        return {**hit, "cache_status": "memory"}
    folder = cache_dir()
    if folder is None:
        return None
    path = folder / f"roadmap-{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: np.array(z[k]) for k in _ARRAYS}
            meta = json.loads(str(z["meta"]))
        if meta.get("key") != key or meta.get("version") != FORMAT_VERSION:
            raise ValueError("key/version mismatch")
        _check(d)
        d["build_time_s"] = float(meta.get("build_time_s", 0.0))
        d["edges_checked"] = int(meta.get("edges_checked", 0))
        d["edges_raw_failed"] = int(meta.get("edges_raw_failed", 0))
    except Exception as exc:  # unreadable, truncated or tampered: rebuild
        warnings.warn(f"roadmap cache {path} is unreadable ({type(exc).__name__}: {exc}); rebuilding it", RuntimeWarning, stacklevel=3)
        return None
    remember(key, d)
    return {**d, "cache_status": "disk"}


def remember(key: str, d: dict[str, Any]) -> None:
    """Keep ``d`` in the in-memory cache (bounded, least recently used dropped)."""
    _MEMORY[key] = {k: v for k, v in d.items() if k != "cache_status"}
    _MEMORY.move_to_end(key)
    while len(_MEMORY) > _MEMORY_MAX:
        _MEMORY.popitem(last=False)


def store(key: str, d: dict[str, Any]) -> Path | None:
    """Write ``d`` to the disk cache atomically (and to memory); returns the file, or None if disabled/unwritable."""
    remember(key, d)
    folder = cache_dir()
    if folder is None:
        return None
    path = folder / f"roadmap-{key}.npz"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                meta = {"key": key, "version": FORMAT_VERSION, "build_time_s": float(d.get("build_time_s", 0.0)),
                        "edges_checked": int(d.get("edges_checked", 0)), "edges_raw_failed": int(d.get("edges_raw_failed", 0))}
                np.savez(f, meta=np.array(json.dumps(meta)), **{k: d[k] for k in _ARRAYS})
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        warnings.warn(f"roadmap cache {folder} is not writable ({exc}); continuing without the disk cache", RuntimeWarning, stacklevel=3)
        return None
    return path


def clear_memory() -> None:
    """Forget the in-memory cache and the memoised keys (the disk cache stays): as a new process."""
    _MEMORY.clear()
    _KEYS.clear()
