"""Contact detection from the IMU (paper Sec. V-B, Fig. 5), adapting to the IMU it runs on.

A contact shows as a deceleration pulse of the body-frame XY acceleration (10-80 ms, peak of order
impact speed / stop time) followed by a decaying ringing. The detector works on two window means
of the raw XY samples, in time (so the same detector works at 100-1000 Hz):

* the *level* ``s(t)``: mean over ``(t - smooth, t]`` (white noise shrinks by the square root of
  the samples averaged; a pulse longer than ``smooth`` keeps its height);
* the *change* ``s(t) - b(t)``, with the baseline ``b(t)`` the mean over the ``baseline`` seconds
  before that (driving acceleration, tilt, bias). After an event ``b`` is held at its pre-event
  value until the pulse has left the baseline window.

1. **Noise**: the IMU's quiet-time noise is measured as it runs, per ``noise_block`` seconds, as
   the robust (MAD) standard deviation of differences of consecutive raw samples that are neither
   above the threshold nor near an event (a difference is blind to driving accelerations), scaled
   to the noise of the change signal (white noise). The noise in use is the largest block value of
   the last ``noise_history`` seconds, so vibration that grows with speed raises the threshold.
2. **Threshold**: ``max(threshold, drive_acc + noise_k * noise)`` (m/s^2). A sample opens an event
   when both its level and its change exceed it: an impact pulse has both; noise riding on a
   driving acceleration has a small change; a change of driving acceleration has a small level.
   Crossings within ``refractory`` s of the previous opening or ``release`` s of its window's end
   belong to the previous contact (counted as ``debounced``): one event per physical contact.
3. **Window**: the raw samples from ``max(smooth, onset_lookback)`` s before the opening to the close are collected; the
   window lasts at least ``window`` s and is extended while level and change (against the held
   baseline) stay above the opening threshold (the pulse lobe), up to ``window_max`` s, so a long
   soft pulse is neither cut short nor split in two. A lobe still high at the cap is a change of
   driving acceleration, not a pulse: rejected (counted).
4. **Direction**: the window (baseline removed) is split into *lobes*: maximal runs of consecutive
   samples above ``lobe_fraction`` of the window's peak magnitude whose vectors keep pointing the
   same way (positive dot product with the run's running sum). The lobe with the largest impulse
   (norm of its vector sum) is the impact pulse; the ringing lobes are shorter and alternate in
   sign. The event direction is that lobe's unit vector sum, in ``base_link``: the direction of the
   force on the robot, i.e. the obstacle's outward normal as seen from the body.
5. **Onset**: the first crossing of ``lobe_fraction`` of the peak by the samples' projection on
   the event direction, walked back to the pulse's foot (while the projection stays above
   ``onset_noise_k`` times the per-sample noise and ``onset_floor`` of the peak, bridging dips
   shorter than ``onset_gap``: a soft first stage belongs to the pulse), linearly interpolated
   (s, the IMU's clock).
6. **Impulse**: an event whose pulse lobe changes the velocity by less than ``min_impulse`` (m/s)
   is rejected (counted). **Rebound**: an event soon after the previous one (``rebound_window``),
   in its direction and with a smaller impulse is the robot meeting the wall again after bouncing
   off it (a sprung bumper, restitution > 0): rejected (counted), one contact, unless the robot
   left the wall on its own between the two: a bounce only decelerates the robot back towards the
   wall (its departure speed comes from the pulse), while backing off accelerates it away, so the
   velocity change away from the wall accumulated after the first pulse's end (the raw
   acceleration along the first event's direction minus that event's pre-pulse baseline,
   integrated; its running maximum up to the second onset) above ``rebound_backoff`` makes the
   second pulse a contact of its own (a deliberate re-bump).
7. **Direction sigma**: white noise of ``sigma_a`` per raw sample (the measured quiet-time noise)
   on the ``n`` lobe samples moves the lobe's vector sum ``S`` across itself by ``sigma_a sqrt(n)``,
   so the direction's white-noise error is ``sigma_a sqrt(n) / |S|`` (rad): the pulse's
   signal-to-noise ratio. An acceleration that is not the wall's (the drive braking or turning
   during the pulse) does not average out: ``direction_accel / F`` with ``direction_accel`` its
   rms perpendicular to the force and ``F = |S| / n`` the lobe's mean force. Before the first
   noise block is measured, ``sigma_a`` is ``initial_noise``. The event's ``direction_sigma`` is the root sum of squares of the two (rad), for
   the estimators' contact factors.

:class:`ContactDetector` is the streaming form (``push`` samples, get an event when the first sample
after its window arrives); :func:`detect_contacts` runs the same detector over a whole
:class:`~graphbounce.run.ImuSeries`. Every decision depends on the sample stamps and values only
(running sums are accumulated sequentially), never on how the samples were split into ``push``
calls, so both give identical events. ``ContactDetector.stats`` counts events, rejections with
their reasons, debounced crossings and skipped non-finite samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from graphbounce.core.pulse import robust_sigma_xy, strongest_lobe
from graphbounce.errors import ConfigError
from graphbounce.run import Contacts, ImuSeries



@dataclass(frozen=True)
class DetectionConfig:
    """Detector parameters (seconds, m/s^2).

    Attributes:
        threshold: lowest threshold on the smoothed XY acceleration (m/s^2) that opens an event.
        noise_k: noise multiplier: threshold = max(threshold, drive_acc + noise_k * noise) with
            the measured quiet-time noise of the signal (0: a fixed ``threshold``).
        drive_acc: largest XY acceleration of the drive itself (m/s^2): the signal level while
            driving reaches it, so the noise margin counts from there.
        smooth: length of the moving mean of the raw samples (s).
        baseline: length of the baseline mean before the moving mean (s); the change signal is the
            moving mean minus it (driving accelerations, tilt and bias are slower than a pulse).
        window: minimum length of an event's window after its opening (s).
        window_max: longest window (s): it is extended while the pulse lobe lasts.
        refractory: no new event opens within this time of the previous opening (s).
        release: no new event opens within this time of the previous window's end (s).
        lobe_fraction: fraction of the window's peak magnitude a sample needs to be part of a lobe.
        min_impulse: smallest velocity change of the pulse lobe of an accepted event (m/s).
        noise_block: length of one noise-measurement block (s).
        noise_history: the noise in use is the largest block value within this time (s).
        noise_min_samples: fewest quiet samples a block needs to give a noise value.
        initial_noise: noise of the signal assumed before the first block is measured (m/s^2); also
            the per-sample noise the direction sigma's white part takes until then.
        direction_accel: rms of the component perpendicular to the wall's force of the acceleration
            during a pulse that is not the wall's (m/s^2; the drive braking or turning): the part of
            the direction error that does not shrink with the samples averaged. For an isotropic
            2-D disturbance of rms ``a`` (both axes together) it is ``a / sqrt(2)``.
        onset_noise_k: the onset is walked back from the ``lobe_fraction`` crossing while the
            projected samples stay above ``onset_noise_k`` times the measured per-sample noise
            (and ``onset_floor`` of the peak): the pulse's foot (0: no walk-back).
        onset_floor: see ``onset_noise_k`` (fraction of the peak).
        onset_gap: the walk-back bridges runs of samples below that level up to this long (s).
        onset_lookback: an event's window starts at least this long before its opening (s), so the
            walk-back can reach the foot of a pulse whose first part stays below the threshold.
        rebound_window: an event whose onset is within this time (s) of the previous accepted
            event's window end, whose direction is within ``rebound_angle`` (rad) of that event's and
            whose impulse is at most ``rebound_ratio`` of its impulse is the robot meeting the wall
            again after bouncing off it: rejected as a rebound (counted), not a new contact
            (0: off).
        rebound_angle: see ``rebound_window`` (rad).
        rebound_ratio: see ``rebound_window`` (fraction).
        rebound_backoff: an event that otherwise passes as a rebound is a new contact when the
            robot accelerated away from the wall by more than this (m/s) between the previous
            event's window end and its onset (the robot backed off and came back).
    """

    threshold: float = 2.0
    noise_k: float = 5.0
    drive_acc: float = 1.0
    smooth: float = 0.02
    baseline: float = 0.25
    window: float = 0.04
    window_max: float = 0.2
    refractory: float = 0.3
    release: float = 0.1
    lobe_fraction: float = 0.25
    min_impulse: float = 0.02
    noise_block: float = 0.5
    noise_history: float = 5.0
    noise_min_samples: int = 10
    initial_noise: float = 0.0
    direction_accel: float = 0.2
    onset_noise_k: float = 3.0
    onset_floor: float = 0.05
    onset_gap: float = 0.006
    onset_lookback: float = 0.06
    rebound_window: float = 0.8
    rebound_angle: float = 0.5
    rebound_ratio: float = 0.7
    rebound_backoff: float = 0.05

    def __post_init__(self) -> None:
        for name in ("threshold", "smooth", "baseline", "window", "window_max", "refractory", "noise_block", "noise_history"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"DetectionConfig.{name} must be a positive number, got {v!r}")
        for name in ("noise_k", "drive_acc", "release", "min_impulse", "initial_noise", "direction_accel", "onset_noise_k", "onset_gap", "onset_lookback", "rebound_window", "rebound_angle", "rebound_ratio", "rebound_backoff"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"DetectionConfig.{name} must be a number >= 0, got {v!r}")
        if not (0.0 <= self.onset_floor < 1.0):
            raise ConfigError(f"DetectionConfig.onset_floor must be in [0, 1), got {self.onset_floor}")
        if not (0.0 < self.lobe_fraction < 1.0):
            raise ConfigError(f"DetectionConfig.lobe_fraction must be in (0, 1), got {self.lobe_fraction}")
        if self.refractory < self.window:
            raise ConfigError(f"DetectionConfig.refractory ({self.refractory} s) must be >= window ({self.window} s)")
        if self.window_max < self.window:
            raise ConfigError(f"DetectionConfig.window_max ({self.window_max} s) must be >= window ({self.window} s)")
        if not (isinstance(self.noise_min_samples, int) and self.noise_min_samples >= 3):
            raise ConfigError(f"DetectionConfig.noise_min_samples must be an integer >= 3, got {self.noise_min_samples!r}")


@dataclass(frozen=True)
class ContactEvent:
    """One detected contact.

    Attributes:
        t: onset time (s, IMU clock).
        direction: (2,) unit force direction in ``base_link`` (outward obstacle normal seen from the body).
        magnitude: peak raw XY acceleration in the window (m/s^2).
        t_peak: time of the peak sample (s).
        t_end: end of the window (s): the pulse lobe lasted until about here.
        impulse: velocity change of the pulse lobe (m/s).
        threshold: threshold that opened the event (m/s^2).
        noise: measured noise of the smoothed signal when it opened (m/s^2).
        direction_sigma: 1-sigma of the direction (rad): the white noise of the lobe samples (raw
            per-sample noise times sqrt(lobe samples) over the lobe's vector sum) and
            ``direction_accel`` over the lobe's mean force, root sum of squares.
        lobe_samples: samples in the pulse lobe.
    """

    t: float
    direction: np.ndarray
    magnitude: float
    t_peak: float
    t_end: float = math.nan
    impulse: float = math.nan
    threshold: float = math.nan
    noise: float = math.nan
    direction_sigma: float = math.nan
    lobe_samples: int = 0


@dataclass
class DetectorStats:
    """What the detector did: events, rejections and debounced crossings (counts with reasons),
    and the measured noise (m/s^2, smoothed signal) and thresholds used (m/s^2)."""

    events: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    debounced: int = 0
    nonfinite_samples: int = 0
    noise_min: float = math.inf
    noise_max: float = 0.0
    threshold_max: float = 0.0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready summary."""
        return {"events": self.events, "rejected": dict(self.rejected), "debounced": self.debounced,
                "nonfinite_samples": self.nonfinite_samples,
                "noise_min": None if not math.isfinite(self.noise_min) else self.noise_min,
                "noise_max": self.noise_max, "threshold_max": self.threshold_max}


class ContactDetector:
    """Streaming IMU contact detector (see module docstring). Push samples in time order."""

    def __init__(self, config: DetectionConfig | None = None) -> None:
        self.config = config or DetectionConfig()
        self.stats = DetectorStats()
        self._prev_t: float | None = None  # last sample's stamp
        self._prev_stat = 0.0  # last sample's smoothed magnitude
        # raw samples of the last ``smooth + baseline`` s and their running sums (for the window means)
        self._tail_t = np.zeros(0)
        self._tail_a = np.zeros((0, 2))
        self._tail_c = np.zeros((0, 2))  # running sum up to each tail sample
        self._c_before = np.zeros(2)  # running sum before the first tail sample
        self._c_last = np.zeros(2)  # running sum up to the last sample
        self._freeze_base = np.zeros(2)  # baseline held after an event ...
        self._freeze_until = -math.inf  # ... until the pulse has left the baseline window (s)
        self._noise_quiet_until = -math.inf  # no noise measurement before this (s)
        self._open_base = np.zeros(2)
        self._ev_peak = 0.0
        self._open_t: float | None = None  # opening time of the event being collected
        self._open_thr = 0.0
        self._open_noise = 0.0
        self._open_raw_noise = math.nan
        self._buf_t: list[np.ndarray] = []
        self._buf_a: list[np.ndarray] = []
        self._quiet_until = -math.inf
        self._block: int | None = None  # noise block index of the current sample
        self._t_first: float | None = None
        self._block_d: list[np.ndarray] = []  # differences of consecutive quiet raw samples (this block)
        self._block_f: list[np.ndarray] = []  # variance factor of the signal per quiet sample (this block)
        self._prev_raw = np.zeros(2)  # the last sample, raw, and whether it was quiet
        self._prev_quiet = False
        self._history: list[tuple[float, float, float]] = []  # (block end time, noise, raw per-sample noise)
        self._noise = self.config.initial_noise
        self._raw_noise = self.config.initial_noise  # per raw sample (m/s^2); assumed until the first block
        self._thr = self._threshold_for(self._noise)
        self._last: ContactEvent | None = None  # the last accepted event (rebound test)
        self._last_base = np.zeros(2)  # its pre-pulse baseline (m/s^2)
        self._sep: list[tuple[np.ndarray, np.ndarray]] = []  # recent raw (t, acc) blocks (rebound test)

    @property
    def noise(self) -> float:
        """Noise of the smoothed XY acceleration in use (m/s^2)."""
        return self._noise

    @property
    def threshold(self) -> float:
        """Threshold in use (m/s^2)."""
        return self._thr

    def _threshold_for(self, noise: float) -> float:
        c = self.config
        return max(c.threshold, c.drive_acc + c.noise_k * noise) if c.noise_k > 0 else c.threshold

    # --- noise blocks ----------------------------------------------------------------------------
    def _close_block(self, t_now: float) -> None:
        cfg = self.config
        if self._block_d:
            d = np.concatenate(self._block_d)
            if d.shape[0] >= cfg.noise_min_samples:
                # white noise: a difference of two samples has sqrt(2) sigma; the signal (mean of n1
                # samples minus the mean of n2) has sigma * sqrt(1/n1 + 1/n2)
                raw = robust_sigma_xy(d) / math.sqrt(2.0)
                f = float(np.mean(np.concatenate(self._block_f)))
                end = self._t_first + (self._block + 1) * cfg.noise_block  # type: ignore[operator]
                self._history.append((end, raw * math.sqrt(f), raw))
        self._block_d, self._block_f = [], []
        if len(self._history) > 64:
            self._history = [h for h in self._history if h[0] > t_now - cfg.noise_history] or self._history[-1:]
        recent = [h for h in self._history if h[0] > t_now - cfg.noise_history]
        if recent:
            self._noise = max(h[1] for h in recent)
            self._raw_noise = max(h[2] for h in recent)
        elif self._history:
            self._noise, self._raw_noise = self._history[-1][1], self._history[-1][2]
        self._thr = self._threshold_for(self._noise)
        st = self.stats
        if self._history:
            st.noise_min = min(st.noise_min, self._noise)
            st.noise_max = max(st.noise_max, self._noise)
        st.threshold_max = max(st.threshold_max, self._thr)

    def _add_quiet(self, raw: np.ndarray, stat: np.ndarray, ts: np.ndarray, factor: np.ndarray) -> None:
        """Noise bookkeeping for samples outside events: differences of consecutive quiet samples."""
        if ts.size == 0:
            return
        q = (stat <= self._thr) & (ts >= self._quiet_until) & (ts >= self._noise_quiet_until)
        x = np.concatenate([self._prev_raw[None], raw])
        qq = np.concatenate([[self._prev_quiet], q])
        pair = qq[1:] & qq[:-1]
        if np.any(pair):
            self._block_d.append((x[1:] - x[:-1])[pair])
            self._block_f.append(factor[pair])
        self._prev_raw = raw[-1].copy()
        self._prev_quiet = bool(q[-1])

    # --- streaming -------------------------------------------------------------------------------
    def push(self, t: float | np.ndarray, acc_xy: np.ndarray) -> list[ContactEvent]:
        """Feed one sample (t scalar, acc_xy (2,)) or many (t (n,), acc_xy (n, 2)); body-frame m/s^2.

        Samples with a non-finite value are skipped (and counted in ``stats.nonfinite_samples``).

        Returns:
            Events completed by these samples, in time order.

        Raises:
            ConfigError: if samples go back in time, or stamps and samples differ in number.
        """
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        acc = np.asarray(acc_xy, dtype=float).reshape(-1, 2)
        if acc.shape[0] != ts.shape[0]:
            raise ConfigError(f"ContactDetector.push: {ts.shape[0]} stamps but {acc.shape[0]} samples")
        ok = np.isfinite(ts) & np.all(np.isfinite(acc), axis=1)
        if not np.all(ok):
            self.stats.nonfinite_samples += int((~ok).sum())
            ts, acc = ts[ok], acc[ok]
        if ts.size == 0:
            return []
        if (self._prev_t is not None and ts[0] < self._prev_t) or np.any(np.diff(ts) < 0):
            raise ConfigError("ContactDetector.push: samples must be in time order")
        cfg = self.config
        if cfg.rebound_window > 0:  # raw samples back to the earliest window end a rebound test can look at
            self._sep.append((ts, acc))
            span = cfg.rebound_window + cfg.window_max + cfg.onset_lookback + cfg.smooth
            while len(self._sep) > 1 and self._sep[0][0][-1] < ts[-1] - span:
                self._sep.pop(0)
        if self._t_first is None:
            self._t_first = float(ts[0])
            self._block = 0
        # running cumulative sums (one sequential accumulation whatever the chunking: streaming and
        # batch see bit-identical window means)
        csum = np.add.accumulate(np.concatenate([self._c_last[None], acc]), axis=0)[1:]
        all_t = np.concatenate([self._tail_t, ts])
        all_a = np.concatenate([self._tail_a, acc])
        all_c = np.concatenate([self._tail_c, csum])  # all_c[i]: running sum up to and including sample i
        off = self._tail_t.size
        c_before = np.concatenate([self._c_before[None], all_c[:-1]])  # running sum before sample i
        idx = np.arange(off, all_t.size)
        s1 = np.searchsorted(all_t, ts - cfg.smooth, side="right")
        s2 = np.searchsorted(all_t, ts - cfg.smooth - cfg.baseline, side="right")
        sm = (all_c[idx] - c_before[s1]) / (idx - s1 + 1)[:, None]  # mean over (t - smooth, t]
        nb = s1 - s2
        # baseline: mean over (t - smooth - baseline, t - smooth] (driving acceleration, tilt, bias)
        base = np.where(nb[:, None] > 0, (c_before[s1] - c_before[s2]) / np.maximum(nb, 1)[:, None], 0.0)
        frozen = ts < self._freeze_until
        base[frozen] = self._freeze_base
        factor = 1.0 / (idx - s1 + 1) + np.where(nb > 0, 1.0 / np.maximum(nb, 1), 0.0)
        h = sm - base
        # both the level and the change must exceed the threshold: a pulse does, noise riding on a
        # driving acceleration does not (small change), nor a change of driving acceleration (small level)
        mag_sm = np.hypot(sm[:, 0], sm[:, 1])
        stat = np.minimum(mag_sm, np.hypot(h[:, 0], h[:, 1]))
        keep_from = int(np.searchsorted(all_t, all_t[-1] - cfg.smooth - cfg.baseline, side="right"))
        keep_from = min(keep_from, all_t.size - 1)
        self._c_before = c_before[keep_from]
        self._c_last = all_c[-1]
        self._tail_t, self._tail_a, self._tail_c = all_t[keep_from:], all_a[keep_from:], all_c[keep_from:]

        blk = np.floor((ts - self._t_first) / cfg.noise_block).astype(np.int64)
        events: list[ContactEvent] = []
        i = 0
        n = ts.size
        while i < n:
            if blk[i] != self._block:
                self._close_block(float(ts[i]))
                self._block = int(blk[i])
            seg = i + int(np.searchsorted(blk[i:], self._block, side="right"))  # end of this block's samples
            if self._open_t is None:
                above = np.nonzero((stat[i:seg] > self._thr) & (ts[i:seg] >= self._quiet_until))[0]
                # crossings during the debounce time of the previous event
                if self._quiet_until > ts[i]:
                    lim = i + int(np.searchsorted(ts[i:seg], self._quiet_until, side="left"))
                    up = stat[i:lim] > self._thr
                    prev_up = self._prev_stat > self._thr
                    self.stats.debounced += int(np.sum(up[1:] & ~up[:-1])) + int(up.size > 0 and bool(up[0]) and not prev_up)
                j = seg if above.size == 0 else i + int(above[0])
                self._add_quiet(acc[i:j], stat[i:j], ts[i:j], factor[i:j])
                if j > i:
                    self._prev_t, self._prev_stat = float(ts[j - 1]), float(stat[j - 1])
                if j == seg:
                    i = seg
                    continue
                self._open(float(ts[j]), base[j], all_t, all_a, off + j)
                i = j
            # collecting: the first sample past the minimum window with the lobe over, or past the cap
            t_min = self._open_t + cfg.window  # type: ignore[operator]
            t_cap = self._open_t + cfg.window_max  # type: ignore[operator]
            ev_stat = np.minimum(mag_sm[i:seg], np.hypot(sm[i:seg, 0] - self._open_base[0], sm[i:seg, 1] - self._open_base[1]))
            past = (ts[i:seg] > t_cap) | ((ts[i:seg] > t_min) & (ev_stat <= self._open_thr))
            hit = np.nonzero(past)[0]
            k = seg if hit.size == 0 else i + int(hit[0])
            self._buf_t.append(ts[i:k])
            self._buf_a.append(acc[i:k])
            if k > i:
                self._prev_t, self._prev_stat = float(ts[k - 1]), float(stat[k - 1])
                self._prev_raw, self._prev_quiet = acc[k - 1].copy(), False
                self._ev_peak = max(self._ev_peak, float(ev_stat[: k - i].max()))
            i = k
            if hit.size:
                # a level that has not come back down by the cap is a change of driving acceleration
                end_stat = float(ev_stat[int(hit[0])])
                sustained = bool(ts[k] > t_cap and end_stat > 0.5 * self._ev_peak)
                ev = self._close(sustained)
                if not sustained:
                    # the baseline stays at its pre-event value until the pulse has left its window
                    # (after a change of driving acceleration the new level is the baseline)
                    self._freeze_base = self._open_base
                    self._freeze_until = self._noise_quiet_until
                    later = ts[i:] < self._freeze_until
                    if np.any(later):
                        r = slice(i, i + int(np.count_nonzero(later)))
                        base[r] = self._freeze_base
                        h[r] = sm[r] - self._freeze_base
                        stat[r] = np.minimum(mag_sm[r], np.hypot(h[r, 0], h[r, 1]))
                if ev is not None:
                    events.append(ev)
        return events

    def _open(self, t_cross: float, base: np.ndarray, all_t: np.ndarray, all_a: np.ndarray, j: int) -> None:
        cfg = self.config
        self._open_t = t_cross
        self._open_thr = self._thr
        self._open_noise = self._noise
        self._open_raw_noise = self._raw_noise
        self._open_base = np.array(base, dtype=float)
        self._ev_peak = 0.0
        self._quiet_until = t_cross + cfg.refractory
        # the rising edge: raw samples of the last ``smooth`` (at least ``onset_lookback``) s before the opening sample
        a0 = int(np.searchsorted(all_t, t_cross - max(cfg.smooth, cfg.onset_lookback), side="right"))
        a0 = min(a0, j)
        self._buf_t = [all_t[a0:j].copy()]
        self._buf_a = [all_a[a0:j].copy()]

    def _close(self, sustained: bool = False) -> ContactEvent | None:
        assert self._open_t is not None
        cfg = self.config
        ts = np.concatenate(self._buf_t)
        a = np.concatenate(self._buf_a).reshape(-1, 2) - self._open_base
        t_open = self._open_t
        self._open_t = None
        self._buf_t, self._buf_a = [], []
        t_end = float(ts[-1]) if ts.size else t_open
        self._quiet_until = max(self._quiet_until, t_end + cfg.release)
        self._noise_quiet_until = t_end + cfg.smooth + cfg.baseline
        if a.shape[0] == 0:
            return None
        m = np.hypot(a[:, 0], a[:, 1])
        ip = int(np.argmax(m))
        vec, la, lb = strongest_lobe(a, cfg.lobe_fraction)
        nv = float(np.hypot(vec[0], vec[1]))
        direction = vec / nv if nv > 0 else np.array([1.0, 0.0])
        dt = float(np.median(np.diff(ts))) if ts.size > 1 else cfg.smooth
        impulse = nv * dt
        # onset: first crossing of lobe_fraction * peak by the projection on the direction
        proj = a @ direction
        level = cfg.lobe_fraction * float(m[ip])
        up = np.nonzero(proj[: lb + 1] >= level)[0]
        j = int(up[0]) if up.size else la
        # the pulse's foot: back from that crossing while the samples stay well above the noise
        # (a slow first stage, e.g. a soft bumper before the chassis, belongs to the pulse)
        foot = max(cfg.onset_noise_k * self._open_raw_noise, cfg.onset_floor * float(m[ip])) if cfg.onset_noise_k > 0 else math.inf
        if math.isfinite(foot) and foot < level:
            # gaps shorter than onset_gap are bridged (the zero between a bumper's and the chassis' lobes)
            i = j
            while i > 0:
                i -= 1
                if proj[i] >= foot:
                    j = i
                elif ts[j] - ts[i] > cfg.onset_gap:
                    break
            level = foot
        t_on = float(ts[j])
        if j > 0 and proj[j - 1] < level and ts[j] - ts[j - 1] < cfg.window:
            f = (level - proj[j - 1]) / (proj[j] - proj[j - 1])
            t_on = float(ts[j - 1] + f * (ts[j] - ts[j - 1]))
        st = self.stats
        if sustained:
            st.rejected["sustained acceleration (no pulse end within window_max)"] = \
                st.rejected.get("sustained acceleration (no pulse end within window_max)", 0) + 1
            return None
        if impulse < cfg.min_impulse:
            st.rejected["impulse below min_impulse"] = st.rejected.get("impulse below min_impulse", 0) + 1
            return None
        prev = self._last
        if (prev is not None and cfg.rebound_window > 0 and t_on - prev.t_end <= cfg.rebound_window
                and float(direction @ prev.direction) >= math.cos(cfg.rebound_angle) and impulse <= cfg.rebound_ratio * prev.impulse
                and self._backoff(prev, t_on) <= cfg.rebound_backoff):
            key = "rebound (the wall met again after bouncing off: same direction, smaller impulse)"
            st.rejected[key] = st.rejected.get(key, 0) + 1
            return None
        st.events += 1
        n_lobe = lb - la + 1
        sig_dir = math.hypot(self._open_raw_noise * math.sqrt(n_lobe) / nv, cfg.direction_accel * n_lobe / nv) if nv > 0 else math.nan
        ev = ContactEvent(t=t_on, direction=direction, magnitude=float(m[ip]), t_peak=float(ts[ip]), t_end=t_end,
                          impulse=impulse, threshold=self._open_thr, noise=self._open_noise,
                          direction_sigma=sig_dir, lobe_samples=n_lobe)
        self._last = ev
        self._last_base = np.array(self._open_base, dtype=float)
        return ev

    def _backoff(self, prev: ContactEvent, t_on: float) -> float:
        """Largest velocity change away from the wall (m/s, along ``prev.direction``) accumulated from
        ``prev.t_end`` up to any time before ``t_on``: the raw acceleration minus ``prev``'s pre-pulse
        baseline, integrated (trapezoid)."""
        if not self._sep:
            return 0.0
        t = np.concatenate([b[0] for b in self._sep])
        a = np.concatenate([b[1] for b in self._sep])
        k = (t >= prev.t_end) & (t < t_on)
        if np.count_nonzero(k) < 2:
            return 0.0
        x = (a[k] - self._last_base) @ prev.direction
        v = np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t[k]))])
        return float(v.max())

    def flush(self) -> list[ContactEvent]:
        """Close an event still collecting at the end of the data."""
        if self._open_t is None:
            return []
        ev = self._close()
        return [ev] if ev is not None else []


def events_to_contacts(events: list[ContactEvent]) -> Contacts:
    """Pack events into a time-sorted :class:`~graphbounce.run.Contacts` (source "imu")."""
    if not events:
        return Contacts.empty("imu")
    order = np.argsort([e.t for e in events], kind="stable")
    return Contacts(
        t=np.array([events[i].t for i in order]),
        direction=np.array([events[i].direction for i in order]),
        magnitude=np.array([events[i].magnitude for i in order]),
        source="imu",
        direction_sigma=np.array([events[i].direction_sigma for i in order]),
    )


def detect_events(imu: ImuSeries, config: DetectionConfig | None = None) -> tuple[list[ContactEvent], DetectorStats]:
    """Run the streaming detector over a whole IMU series; (events, what the detector did)."""
    det = ContactDetector(config)
    if len(imu) == 0:
        return [], det.stats
    events = det.push(imu.t, imu.acc[:, :2]) + det.flush()
    return events, det.stats


def detect_contacts(imu: ImuSeries, config: DetectionConfig | None = None) -> Contacts:
    """Detect contacts in a whole IMU series (same events as streaming :class:`ContactDetector`).

    Args:
        imu: body-frame IMU samples (only acc x, y are used).
        config: detector parameters.

    Returns:
        Contacts with onset times (s), unit force directions in ``base_link`` and peak magnitudes (m/s^2).
    """
    return events_to_contacts(detect_events(imu, config)[0])
