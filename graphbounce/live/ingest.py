"""The input side of ``live``: a bounded queue behind the transport's callback, checks and CDR
decoding, the time bookkeeping of each input stream, and the stamp-order merge of odometry and IMU.

The transport's callback only appends to a bounded FIFO (a full one drops the sample, counted): the
subscriber is never blocked. The solver thread takes what has queued in one go
(:meth:`Intake.take`) and :meth:`Intake.handle` checks and decodes it; runs of IMU samples of one
layout are decoded and admitted as one block (:func:`~graphbounce.live.messages.decode_imu_block`,
vector checks), anything unusual sample by sample with the same rules.

Time checks per stream (:class:`LiveConfig` holds the thresholds): a stamp equal to the last one is
a duplicate, an older one (by less than ``restart_jump``) late, both rejected; ``restart_confirm``
consecutive samples older by more than ``restart_jump`` are a restarted publisher clock, whose
stamps are then offset onto the old timeline (and, for odometry, its poses re-anchored so the first
new pose continues from the last old one); a step above ``gap_factor`` x the median period and
``min_gap`` is a gap. Accepted samples wait in one FIFO per stream and leave in stamp order (IMU
first on equal stamps, as the offline replay) up to the watermark: the latest stamp of every stream
that delivered within ``sync_wait`` s.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from graphbounce.core.geometry import compose, inverse
from graphbounce.errors import ConfigError
from graphbounce.live import messages as m
from graphbounce.live.config import LiveConfig
from graphbounce.live.profile import LatencyProfile
from graphbounce.live.transport import Received
from graphbounce.live.typehash import rihs01

TAKE_MAX = 1024  # samples the solver thread takes from the queue at a time
#: a stream whose clock restarts within this many seconds (wall clock) of another's takes the same
#: timeline jump (one publisher restarting all its topics), when that keeps its samples in order
RESTART_SHARE_S = 5.0
#: ... as long as that maps its new clock's first sample at most this far before its own last stamp (s)
RESTART_OVERLAP_S = 0.1


@dataclass
class ImuBlock:
    """IMU samples in stamp order (internal timeline): stamps (n,) s, acceleration (n, 3) m/s^2,
    gyro z (n,) rad/s, arrival times (n,) s (``time.perf_counter``)."""

    t: np.ndarray
    acc: np.ndarray
    wz: np.ndarray
    recv: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    def select(self, keep: np.ndarray | slice) -> "ImuBlock":
        """The samples at ``keep`` (a boolean mask or a slice)."""
        return ImuBlock(self.t[keep], self.acc[keep], self.wz[keep], self.recv[keep])

    @staticmethod
    def join(blocks: list["ImuBlock"]) -> "ImuBlock":
        """One block of ``blocks`` in order."""
        if len(blocks) == 1:
            return blocks[0]
        return ImuBlock(np.concatenate([b.t for b in blocks]), np.concatenate([b.acc for b in blocks]),
                        np.concatenate([b.wz for b in blocks]), np.concatenate([b.recv for b in blocks]))


@dataclass
class _Stream:
    """Time bookkeeping of one input topic (stamps in the internal, continuous timeline)."""

    last_t: float | None = None
    offset: float = 0.0
    dts: deque = field(default_factory=lambda: deque(maxlen=64))
    pending: list = field(default_factory=list)  # restart candidates: (raw t, sample, received)
    restarts: int = 0
    gaps: int = 0
    gap_s: float = 0.0
    _per: float = 0.0
    _n: int = 0

    def add_dts(self, dts: list[float]) -> None:
        """Record stamp steps (s); the median period is refreshed every 16 of them."""
        n0 = self._n
        self.dts.extend(dts)
        self._n += len(dts)
        if n0 < 16 or self._n // 16 != n0 // 16:
            srt = sorted(self.dts)
            self._per = float(srt[len(srt) // 2])

    def period(self) -> float:
        """Median stamp step of the recent samples (s; 0 before the second sample)."""
        return self._per


class _ImuFifo:
    """Accepted IMU samples waiting for the merge, as blocks (pop by stamp)."""

    def __init__(self) -> None:
        self._blocks: deque[ImuBlock] = deque()
        self._i = 0  # samples of the first block already taken

    def __bool__(self) -> bool:
        return bool(self._blocks)

    def push(self, b: ImuBlock) -> None:
        if len(b):
            self._blocks.append(b)

    def first_t(self) -> float:
        return float(self._blocks[0].t[self._i])

    def pop_upto(self, t_max: float) -> ImuBlock | None:
        """The waiting samples with stamp <= ``t_max`` (None: none)."""
        out = []
        bl = self._blocks
        while bl:
            b = bl[0]
            k = int(np.searchsorted(b.t, t_max, side="right"))
            if k <= self._i:
                break
            if k >= len(b):
                out.append(b.select(slice(self._i, None)) if self._i else b)
                bl.popleft()
                self._i = 0
                continue
            out.append(b.select(slice(self._i, k)))
            self._i = k
            break
        return ImuBlock.join(out) if out else None

    def clear(self) -> None:
        self._blocks.clear()
        self._i = 0

    def shift(self, dt: float) -> None:
        """Move every waiting sample's stamp by ``dt`` (s)."""
        self._blocks = deque(ImuBlock(b.t + dt, b.acc, b.wz, b.recv) for b in self._blocks)


OdomSink = Callable[[float, np.ndarray, np.ndarray, np.ndarray, float], None]
ImuSink = Callable[[ImuBlock], None]
PoseSink = Callable[[np.ndarray, "np.ndarray | None", "float | None"], None]


class Intake:
    """Queue, checks, decoding, stream time bookkeeping and merge (see the module docstring).

    Args:
        cfg: :class:`LiveConfig`.
        on_odom: called in stamp order with (t s internal, pose used (3,) odom frame re-anchored,
            twist (3,) base_link, raw pose (3,) as received, arrival time s).
        on_imu: called in stamp order with an :class:`ImuBlock`.
        on_initial_pose: called at once (not merged) with (pose (3,) map, covariance (3, 3) or None,
            stamp on the odometry's internal timeline or None when unstamped).
        status: one-line status messages (publisher restarts, internal errors).
        prof: where the stage timings go (``decode``, ``merge``, ``queue_wait`` of odometry samples).
    """

    def __init__(self, cfg: LiveConfig, on_odom: OdomSink, on_imu: ImuSink, on_initial_pose: PoseSink,
                 status: Callable[[str], None], prof: LatencyProfile | None = None) -> None:
        self.cfg = cfg
        self.prof = prof or LatencyProfile()
        c = cfg
        self._types: dict[str, str] = {c.odom_topic: m.ODOMETRY, c.initialpose_topic: m.POSE_COV_STAMPED}
        if c.imu_topic:
            self._types[c.imu_topic] = m.IMU
        if len(self._types) != (3 if c.imu_topic else 2):
            raise ConfigError("live: odometry, IMU and initial-pose topics must be different")
        self._hash = {ty: rihs01(ty) for ty in self._types.values()}
        self.on_odom, self.on_imu, self.on_initial_pose, self.status = on_odom, on_imu, on_initial_pose, status
        # bounded FIFO between the transport's callback thread(s) and the solver thread: a deque
        # (append/popleft are atomic) and an event to wake the solver, cheaper than queue.Queue
        self._q: deque[Received] = deque()
        self._qmax = int(c.queue_size)
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self.received: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.notes: Counter[str] = Counter()
        self.errors = 0
        self.queue_max = 0  # most samples queued at once (seen by the solver thread)
        self.streams = {c.odom_topic: _Stream(), **({c.imu_topic: _Stream()} if c.imu_topic else {})}
        self._odq: deque[tuple[float, Any, Received]] = deque()
        self._imuq = _ImuFifo()
        self._arrival: dict[str, float] = {}
        self._anchor = np.zeros(3)  # odometry re-anchoring after a publisher restart (odom frame)
        self._shared_jump: tuple[float, float] | None = None  # the last restart's timeline jump (s) and when (monotonic s)
        self._reanchor_at: float | None = None
        self._last_used: tuple[float, np.ndarray] | None = None  # last odometry released: (t, pose used)
        self._last_twist = np.zeros(3)

    @property
    def topics(self) -> dict[str, str]:
        """Subscribed topics and their expected types."""
        return dict(self._types)

    # --- the subscriber side -----------------------------------------------------------------------
    def on_sample(self, r: Received) -> None:
        """Transport callback: enqueue, never block (a full queue drops the sample, counted)."""
        if len(self._q) >= self._qmax:
            with self._lock:
                self.dropped[r.topic] += 1
            return
        self._q.append(r)
        if not self.wake.is_set():
            self.wake.set()

    def take(self) -> list[Received]:
        """Up to ``TAKE_MAX`` queued samples, oldest first (empty: none)."""
        q = self._q
        if len(q) > self.queue_max:
            self.queue_max = len(q)
        out = []
        try:
            for _ in range(min(len(q), TAKE_MAX)):
                out.append(q.popleft())
        except IndexError:
            pass
        return out

    @property
    def queued(self) -> int:
        """Samples in the queue now."""
        return len(self._q)

    @property
    def merging(self) -> bool:
        """Whether accepted samples wait for the watermark."""
        return bool(self._odq) or bool(self._imuq)

    def dropped_counts(self) -> dict[str, int]:
        """Samples dropped at the full queue, per topic."""
        with self._lock:
            return dict(self.dropped)

    def shift_clock(self, topic: str, dt: float) -> None:
        """Move ``topic``'s internal timeline by ``dt`` (s) from now on, the samples waiting in the merge
        included (the IMU moved onto the odometry's clock: the merge then orders by the aligned stamps)."""
        st = self.streams[topic]
        st.offset += dt
        if st.last_t is not None:
            st.last_t += dt
        if topic == self.cfg.imu_topic:
            self._imuq.shift(dt)

    def offset(self, topic: str | None) -> float:
        """Internal timeline minus the publisher's clock for ``topic`` (s; 0 for an unknown one)."""
        st = self.streams.get(topic) if topic else None
        return st.offset if st is not None else 0.0

    # --- the solver side -----------------------------------------------------------------------------
    def handle(self, rs: list[Received]) -> None:
        """Check, decode and admit samples (solver thread), then release what the watermark allows.

        The IMU samples between two initial-pose samples are admitted as one run after the other
        topics' samples (admission is per stream; the merge restores the stamp order)."""
        imu, odom = self.cfg.imu_topic, self.cfg.odom_topic
        prof = self.prof
        t0 = time.perf_counter()
        take = prof.t_take
        run: list[Received] = []
        for r in rs:
            if r.topic == imu:
                run.append(r)
                continue
            if r.topic == odom:
                prof.add("queue_wait", take - r.t_recv)
            elif run:
                self._imu(run)
                run = []
            self._guard(self._one, r)
        if run:
            self._imu(run)
        t1 = time.perf_counter()
        prof.add("decode", t1 - t0)
        self._guard(self.release, False)
        prof.add("merge+estimate", time.perf_counter() - t1)

    def _imu(self, run: list[Received]) -> None:
        if len(run) >= 2:
            self._guard(self._imu_run, run)
        else:
            self._guard(self._one, run[0])

    def _guard(self, fn: Callable[[Any], None], arg: Any) -> None:
        try:
            fn(arg)
        except Exception as exc:  # noqa: BLE001 - a bad sample must never stop the localizer
            self.errors += 1
            topic = arg.topic if isinstance(arg, Received) else (arg[0].topic if isinstance(arg, list) and arg else "merge")
            self.rejected[f"{topic}: internal error ({type(exc).__name__})"] += 1
            if self.errors <= 3:
                self.status("internal error on a sample (counted, continuing):\n" + traceback.format_exc(limit=4))

    def reject(self, topic: str, reason: str) -> None:
        """Count one rejected sample of ``topic`` with ``reason``."""
        self.rejected[f"{topic}: {reason}"] += 1

    def _imu_run(self, rs: list[Received]) -> None:
        """A run of IMU samples: decoded and admitted as one block when they share one layout and
        nothing about them is unusual; else one by one."""
        topic = rs[0].topic
        size = rs[0].size
        h = self._hash[m.IMU]
        usual = 0 < size <= self.cfg.max_payload and all(
            r.size == size and (r.msgtype is None or r.msgtype == m.IMU) and (r.type_hash is None or r.type_hash == h) for r in rs)
        dec = m.decode_imu_block([r.payload for r in rs]) if usual else None
        if dec is None:
            for r in rs:
                self._guard(self._one, r)
            return
        t, acc, gyro, frame = dec
        self.received[topic] += len(rs)
        st = self.streams[topic]
        if not self._admit_block(st, t):
            for k, r in enumerate(rs):
                self._admit_push(topic, m.ImuSample(float(t[k]), acc[k], gyro[k], frame), r)
            return
        self.accepted[topic] += len(rs)
        self._imuq.push(ImuBlock(t + st.offset, acc, gyro[:, 2].copy(), np.fromiter((r.t_recv for r in rs), float, len(rs))))
        self._arrival[topic] = time.monotonic()

    def _admit_block(self, st: _Stream, t_raw: np.ndarray) -> bool:
        """Admit a block at once when it is simply the continuation of the stream (increasing
        stamps past the last one, no gap, no restart pending); else False (nothing changed)."""
        if st.pending:
            return False
        t = t_raw + st.offset
        dt = np.diff(t)
        if dt.size and not (dt > 0).all():
            return False
        c = self.cfg
        per = st.period()
        lim = max(c.gap_factor * per, c.min_gap) if per > 0 else math.inf
        if st.last_t is not None:
            d0 = float(t[0]) - st.last_t
            if not d0 > 0:
                return False
            steps = np.concatenate(([d0], dt))
        else:
            steps = dt
        if steps.size and float(steps.max()) > lim:
            return False
        if steps.size:
            st.add_dts(steps.tolist())
        st.last_t = float(t[-1])
        return True

    def _one(self, r: Received) -> None:
        """Check, decode and admit one sample."""
        c = self.cfg
        topic = r.topic
        self.received[topic] += 1
        expected = self._types.get(topic)
        if expected is None:
            self.reject(topic, "not subscribed")
            return
        if r.size < 0:
            self.reject(topic, "unreadable sample")
            return
        if r.size > c.max_payload or (r.size > 0 and not r.payload):
            self.reject(topic, f"payload over {c.max_payload} bytes")
            return
        if r.msgtype is not None and r.msgtype != expected:
            self.reject(topic, f"wrong type {r.msgtype} (expected {expected})")
            return
        if r.type_hash is not None and r.type_hash != self._hash[expected]:
            self.notes[f"{topic}: type hash {r.type_hash[:15]}... differs from ours (decoded anyway)"] += 1
        try:
            if expected == m.ODOMETRY:
                s: Any = m.decode_odometry(r.payload)
            elif expected == m.IMU:
                s = m.decode_imu(r.payload)
            else:
                s = m.decode_initial_pose(r.payload)
        except m.DecodeError as exc:
            self.reject(topic, str(exc))
            return
        if expected == m.POSE_COV_STAMPED:
            if s.frame_id and s.frame_id != c.map_frame:
                self.reject(topic, f"frame '{s.frame_id}' (expected '{c.map_frame}')")
                return
            self.accepted[topic] += 1
            self.release(True)  # what arrived before the pose goes on first (not into a segment that starts "from now")
            self.on_initial_pose(s.pose, s.cov, s.t + self.streams[c.odom_topic].offset if s.t > 0 else None)
            return
        self._admit_push(topic, s, r)

    def _admit_push(self, topic: str, s: Any, r: Received) -> None:
        for t, sample, rr in self._admit(topic, s.t, s, r):
            self.accepted[topic] += 1
            if topic == self.cfg.odom_topic:
                self._odq.append((t, sample, rr))
            else:
                self._imuq.push(ImuBlock(np.array([t]), np.asarray(sample.acc, float).reshape(1, 3),
                                         np.array([float(sample.gyro[2])]), np.array([rr.t_recv])))
        self._arrival[topic] = time.monotonic()

    def _admit(self, topic: str, t_raw: float, s: Any, r: Received) -> list[tuple[float, Any, Received]]:
        """Time checks of one sample: [(internal stamp, sample, received)] to process (empty: rejected/held)."""
        st = self.streams[topic]
        c = self.cfg
        if not math.isfinite(t_raw):
            self.reject(topic, "NaN/inf stamp")
            return []
        t = t_raw + st.offset
        if st.last_t is None or t > st.last_t:
            if st.pending:
                self.rejected[f"{topic}: out of order (late)"] += len(st.pending)
                st.pending = []
            if st.last_t is not None:
                dt = t - st.last_t
                per = st.period()
                if per > 0 and dt > max(c.gap_factor * per, c.min_gap):
                    st.gaps += 1
                    st.gap_s += dt - per
                else:
                    st.add_dts([dt])
            st.last_t = t
            return [(t, s, r)]
        if t == st.last_t:
            self.reject(topic, "duplicate stamp")
            return []
        if st.last_t - t < c.restart_jump:
            self.reject(topic, "out of order (late)")
            return []
        # much older: a restarted publisher clock, once confirmed by consecutive samples
        if st.pending and t_raw <= st.pending[-1][0]:
            self.rejected[f"{topic}: out of order (late)"] += len(st.pending)
            st.pending = []
        st.pending.append((t_raw, s, r))
        if len(st.pending) < c.restart_confirm:
            return []
        first = st.pending[0][0]
        old_raw = st.last_t - st.offset
        new = st.last_t + (st.period() or 0.0) - first  # the new clock continues this stream's timeline
        now = time.monotonic()
        shared = self._shared_jump
        if shared is not None and now - shared[1] <= RESTART_SHARE_S and first + st.offset + shared[0] > st.last_t - RESTART_OVERLAP_S:
            # another stream's clock restarted just before (one publisher, e.g. a player or a driver,
            # restarting): the same jump keeps the two streams' clocks as they were to each other (the
            # IMU's offset against the odometry); what this maps onto its own last stamps is dropped
            new = st.offset + shared[0]
        else:
            self._shared_jump = (new - st.offset, now)
        st.offset = new
        st.restarts += 1
        self.status(f"{topic}: publisher clock restarted (stamps went back from {old_raw:.3f} s to {first:.3f} s); "
                    f"continuing on the old timeline")
        out = []
        for tr_, ss, rr in st.pending:
            tt = tr_ + st.offset
            if tt <= st.last_t:
                self.rejected[f"{topic}: overlaps the old timeline after a restart"] += 1
                continue
            if topic == c.odom_topic and not out:
                self._reanchor_at = tt  # re-anchor at the first sample of the new clock
            out.append((tt, ss, rr))
            st.last_t = tt
        st.pending = []
        return out

    def release(self, everything: bool) -> None:
        """Hand merged samples on in stamp order up to the watermark: the latest stamp of every
        stream that delivered within ``sync_wait`` s (all of them when ``everything``)."""
        wm = math.inf
        if not everything:
            now = time.monotonic()
            for topic, st in self.streams.items():
                if st.last_t is not None and now - self._arrival.get(topic, -math.inf) <= self.cfg.sync_wait:
                    wm = min(wm, st.last_t)
        odq, imuq = self._odq, self._imuq
        while True:
            t_o = odq[0][0] if odq else math.inf
            if imuq:
                blk = imuq.pop_upto(min(t_o, wm))
                if blk is not None:
                    self.on_imu(blk)
            if odq and t_o <= wm and not (imuq and imuq.first_t() <= t_o):
                t, s, rr = odq.popleft()
                self._odom_out(t, s, rr)
                continue
            break

    def drop_merge(self) -> None:
        """Forget the samples waiting in the merge (after an internal error there)."""
        self._odq.clear()
        self._imuq.clear()

    def _odom_out(self, t: float, s: m.OdomSample, r: Received) -> None:
        raw = s.pose
        if self._reanchor_at is not None and t >= self._reanchor_at - 1e-9 and self._last_used is not None:
            # the new first pose continues from the last one, moved by the last twist over the
            # one period the new timeline puts between them
            dt = t - self._last_used[0]
            pred = compose(self._last_used[1], self._last_twist * dt)
            self._anchor = compose(pred, inverse(raw))
            self._reanchor_at = None
        used = compose(self._anchor, raw) if np.any(self._anchor) else raw
        self._last_used = (t, used)
        self._last_twist = np.asarray(s.twist, float)
        self.on_odom(t, used, s.twist, raw, r.t_recv)
