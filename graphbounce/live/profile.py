"""Where ``live``'s time goes: per-stage durations in bounded histograms, garbage-collector pauses
(``gc.callbacks``) and, per published pose, its receive-to-publish latency split into queue wait,
processing before the publication, the publication itself and the collector pauses inside it.

Everything is kept in fixed-size histograms (log-spaced bins, 1 us to 100 s) or fixed arrays of
floats, so a run of hours costs the same memory per minute as its first minute; the solver thread
pays two ``time.perf_counter`` calls per timed stage.
"""

from __future__ import annotations

import gc
import math
import time
from array import array
from collections import deque
from typing import Any

import numpy as np

_LO, _HI, _PER_DECADE = 1e-6, 100.0, 40  # histogram range (s) and resolution (bins per decade)
_NBINS = int(round(math.log10(_HI / _LO) * _PER_DECADE)) + 2  # + underflow and overflow bins


class Histogram:
    """Durations (s) in log-spaced bins (about 6 % wide): count, sum, max and quantiles."""

    __slots__ = ("counts", "n", "total", "max")

    def __init__(self) -> None:
        self.counts = [0] * _NBINS
        self.n = 0
        self.total = 0.0
        self.max = 0.0

    def add(self, dt: float) -> None:
        """Record one duration ``dt`` (s)."""
        if dt < _LO:
            i = 0
        elif dt >= _HI:
            i = _NBINS - 1
        else:
            i = 1 + int(math.log10(dt / _LO) * _PER_DECADE)
        self.counts[i] += 1
        self.n += 1
        self.total += dt
        if dt > self.max:
            self.max = dt

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (0..1) in s: the upper edge of the bin holding it (nan when empty)."""
        if self.n == 0:
            return float("nan")
        want = q * self.n
        acc = 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= want and c:
                return min(_LO * 10.0 ** (i / _PER_DECADE), self.max)
        return self.max

    def summary(self) -> dict[str, Any]:
        """n, total (s), p50 / p99 / max (ms)."""
        r = lambda x: None if not math.isfinite(x) else round(1e3 * x, 3)  # noqa: E731
        return {"n": self.n, "total_s": round(self.total, 4), "p50_ms": r(self.quantile(0.5)), "p99_ms": r(self.quantile(0.99)),
                "max_ms": r(self.max) if self.n else None}


class LatencyProfile:
    """Stage histograms, collector pauses and the latency breakdown of every published pose.

    Stages are named by the caller (``decode``, ``merge``, ``gyro``, ``detector``, ``odometry``,
    ``keyframe``, ``contact``, ``covariance``, ``encode``, ``queue_wait`` ...). :meth:`install` hooks the
    garbage collector (process-wide; :meth:`uninstall` removes it).
    """

    def __init__(self) -> None:
        self.stages: dict[str, Histogram] = {}
        self.gc: dict[int, Histogram] = {0: Histogram(), 1: Histogram(), 2: Histogram()}
        self._gc_recent: deque[tuple[float, float]] = deque(maxlen=512)  # (start, end) perf_counter s
        self._gc_t0 = 0.0
        self.t_take = 0.0  # when the solver thread took the batch being processed (perf_counter s)
        # per pose publication: queue wait, processing before the publication, publication, GC inside (s)
        self.br_wait, self.br_before, self.br_pub, self.br_gc = array("d"), array("d"), array("d"), array("d")
        self._installed = False

    def add(self, stage: str, dt: float) -> None:
        """Record ``dt`` s of ``stage``."""
        h = self.stages.get(stage)
        if h is None:
            h = self.stages[stage] = Histogram()
        h.add(dt)

    # --- the garbage collector ----------------------------------------------------------------------
    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        now = time.perf_counter()
        if phase == "start":
            self._gc_t0 = now
        else:
            self.gc[int(info.get("generation", 2))].add(now - self._gc_t0)
            self._gc_recent.append((self._gc_t0, now))

    def install(self) -> None:
        """Start timing garbage-collector pauses."""
        if not self._installed:
            gc.callbacks.append(self._on_gc)
            self._installed = True

    def uninstall(self) -> None:
        """Stop timing garbage-collector pauses."""
        if self._installed:
            try:
                gc.callbacks.remove(self._on_gc)
            except ValueError:
                pass
            self._installed = False

    def gc_within(self, t0: float, t1: float) -> float:
        """Collector pause time (s) inside [t0, t1] (perf_counter s; the last 512 pauses are kept)."""
        s = 0.0
        for a, b in reversed(self._gc_recent):
            if b < t0:
                break
            s += max(0.0, min(b, t1) - max(a, t0))
        return s

    # --- per publication ------------------------------------------------------------------------------
    def publication(self, t_recv: float, t_pub0: float, t_pub1: float) -> None:
        """One pose publication triggered by a sample received at ``t_recv``, published from ``t_pub0``
        to ``t_pub1`` (perf_counter s), in the batch taken at :attr:`t_take`."""
        take = min(max(self.t_take, t_recv), t_pub0)
        self.br_wait.append(take - t_recv)
        self.br_before.append(t_pub0 - take)
        self.br_pub.append(t_pub1 - t_pub0)
        self.br_gc.append(self.gc_within(t_recv, t_pub1))

    def breakdown(self, select: np.ndarray | None = None) -> dict[str, Any]:
        """Mean latency components (ms) of the publications ``select`` (a boolean mask over them; all
        when None): queue wait, processing before the publication, the publication, GC within."""
        arrs = [np.frombuffer(a, dtype=float) if len(a) else np.zeros(0) for a in (self.br_wait, self.br_before, self.br_pub, self.br_gc)]
        n = min(len(a) for a in arrs)
        arrs = [a[:n] for a in arrs]
        if select is not None:
            select = np.asarray(select, bool)[:n]
            arrs = [a[select[: len(a)]] for a in arrs]
        if not arrs[0].size:
            return {"n": 0}
        names = ("queue_wait_ms", "before_publish_ms", "publish_ms", "gc_ms")
        return {"n": int(arrs[0].size), **{k: round(1e3 * float(a.mean()), 3) for k, a in zip(names, arrs)}}

    def summary(self) -> dict[str, Any]:
        """Stage and collector histograms as one JSON-able dict."""
        return {"stages": {k: h.summary() for k, h in sorted(self.stages.items())},
                "gc": {f"gen{g}": h.summary() for g, h in self.gc.items()}}
