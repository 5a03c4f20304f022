"""Contact detection from the IMU (paper Sec. V-B, Fig. 5).

A contact shows as a short spike of the body-frame XY acceleration (about 20 ms, magnitude of order
impact speed / stop time) followed by a decaying ringing. The detector:

1. **Threshold**: a sample whose XY acceleration magnitude exceeds ``threshold`` (m/s^2) opens an
   event; its time is the threshold crossing, linearly interpolated between the last sample below
   and the first above (s, the IMU's clock).
2. **Window**: the samples of the next ``window`` seconds are collected.
3. **Direction**: the window is split into *lobes*: maximal runs of consecutive samples above
   ``lobe_fraction`` of the window's peak magnitude whose vectors keep pointing the same way
   (positive dot product with the run's running sum). The lobe with the largest impulse
   (norm of its vector sum) is the impact pulse; the ringing lobes are shorter and alternate in
   sign. The event direction is that lobe's unit vector sum, in ``base_link``: the direction of
   the force on the robot, i.e. the obstacle's outward normal as seen from the body.
4. **Debounce**: after an event opens, further crossings within ``refractory`` seconds belong to
   the same physical contact and are ignored: one event per contact.

:class:`ContactDetector` is the streaming form (``push`` samples, get events ``window`` seconds
after their onset); :func:`detect_contacts` runs the same detector over a whole
:class:`~graphbounce.run.ImuSeries`, so both give identical events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graphbounce.errors import ConfigError
from graphbounce.run import Contacts, ImuSeries


@dataclass(frozen=True)
class DetectionConfig:
    """Detector parameters.

    Attributes:
        threshold: XY acceleration magnitude (m/s^2) that opens an event. The default 4 m/s^2 sits
            well above driving accelerations (<= ~1.3 m/s^2 with the simulator's 1 m/s^2 drive limit
            and 0.15 m/s^2 noise) and below the pulse of a 0.1 m/s impact (~7.9 m/s^2 with a 20 ms stop).
        window: seconds of samples after the crossing used for the direction (covers the 20 ms pulse).
        refractory: seconds after an onset during which further crossings are the same contact.
        lobe_fraction: fraction of the window's peak magnitude a sample needs to be part of a lobe.
    """

    threshold: float = 4.0
    window: float = 0.04
    refractory: float = 0.3
    lobe_fraction: float = 0.25

    def __post_init__(self) -> None:
        for name in ("threshold", "window", "refractory"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"DetectionConfig.{name} must be a positive number, got {v}")
        if not (0.0 < self.lobe_fraction < 1.0):
            raise ConfigError(f"DetectionConfig.lobe_fraction must be in (0, 1), got {self.lobe_fraction}")
        if self.refractory < self.window:
            raise ConfigError(f"DetectionConfig.refractory ({self.refractory} s) must be >= window ({self.window} s)")


@dataclass(frozen=True)
class ContactEvent:
    """One detected contact.

    Attributes:
        t: onset (threshold crossing) time (s, IMU clock).
        direction: (2,) unit force direction in ``base_link`` (outward obstacle normal seen from the body).
        magnitude: peak XY acceleration in the window (m/s^2).
        t_peak: time of the peak sample (s).
    """

    t: float
    direction: np.ndarray
    magnitude: float
    t_peak: float


def _lobe_direction(acc: np.ndarray, lobe_fraction: float) -> np.ndarray:
    """Unit vector sum of the strongest lobe of ``acc`` (n, 2)."""
    mag = np.hypot(acc[:, 0], acc[:, 1])
    floor = lobe_fraction * float(mag.max())
    best = np.zeros(2)
    best_n = -1.0
    run = np.zeros(2)
    for i in range(acc.shape[0]):
        a = acc[i]
        if mag[i] < floor:
            run = np.zeros(2)
            continue
        if run @ a <= 0.0 and (run[0] != 0.0 or run[1] != 0.0):
            run = np.zeros(2)
        run = run + a
        n = float(np.hypot(run[0], run[1]))
        if n > best_n:
            best_n = n
            best = run.copy()
    nb = float(np.hypot(best[0], best[1]))
    return best / nb if nb > 0 else np.array([1.0, 0.0])


class ContactDetector:
    """Streaming IMU contact detector (see module docstring). Push samples in time order."""

    def __init__(self, config: DetectionConfig | None = None) -> None:
        self.config = config or DetectionConfig()
        self._prev_t: float | None = None
        self._prev_mag = 0.0
        self._open_t: float | None = None  # onset of the event being collected
        self._buf_t: list[float] = []
        self._buf_a: list[np.ndarray] = []
        self._quiet_until = -math.inf

    def push(self, t: float | np.ndarray, acc_xy: np.ndarray) -> list[ContactEvent]:
        """Feed one sample (t scalar, acc_xy (2,)) or many (t (n,), acc_xy (n, 2)); body-frame m/s^2.

        Returns:
            Events completed by these samples (each ``window`` s after its onset), in time order.

        Raises:
            ConfigError: if samples go back in time.
        """
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        acc = np.asarray(acc_xy, dtype=float).reshape(-1, 2)
        if acc.shape[0] != ts.shape[0]:
            raise ConfigError(f"ContactDetector.push: {ts.shape[0]} stamps but {acc.shape[0]} samples")
        if ts.size == 0:
            return []
        if (self._prev_t is not None and ts[0] < self._prev_t) or np.any(np.diff(ts) < 0):
            raise ConfigError("ContactDetector.push: samples must be in time order")
        mag = np.hypot(acc[:, 0], acc[:, 1])
        cfg = self.config
        events: list[ContactEvent] = []
        i = 0
        n = ts.size
        while i < n:
            if self._open_t is None:
                # fast skip to the next crossing outside the refractory period
                above = np.nonzero((mag[i:] > cfg.threshold) & (ts[i:] >= self._quiet_until))[0]
                if above.size == 0:
                    self._prev_t, self._prev_mag = float(ts[-1]), float(mag[-1])
                    break
                j = i + int(above[0])
                if j > i:
                    self._prev_t, self._prev_mag = float(ts[j - 1]), float(mag[j - 1])
                t_on = float(ts[j])
                # interpolate the crossing between the previous sample and this one, unless they are
                # further apart than the window (an IMU gap): then the onset is this sample
                if (self._prev_t is not None and self._prev_mag < cfg.threshold and ts[j] > self._prev_t
                        and float(ts[j]) - self._prev_t < cfg.window):
                    f = (cfg.threshold - self._prev_mag) / (mag[j] - self._prev_mag)
                    t_on = self._prev_t + f * (float(ts[j]) - self._prev_t)
                self._open_t = t_on
                self._quiet_until = t_on + cfg.refractory
                self._buf_t, self._buf_a = [], []
                i = j
            # collecting
            t_end = self._open_t + cfg.window
            k = i + int(np.searchsorted(ts[i:], t_end, side="right"))
            self._buf_t.extend(ts[i:k].tolist())
            self._buf_a.extend(acc[i:k])
            if k > i:
                self._prev_t, self._prev_mag = float(ts[k - 1]), float(mag[k - 1])
            i = k
            if i < n:  # a sample past the window arrived: the event is complete
                events.append(self._close())
        return events

    def _close(self) -> ContactEvent:
        assert self._open_t is not None
        a = np.array(self._buf_a).reshape(-1, 2)
        m = np.hypot(a[:, 0], a[:, 1])
        ip = int(np.argmax(m))
        ev = ContactEvent(
            t=self._open_t, direction=_lobe_direction(a, self.config.lobe_fraction), magnitude=float(m[ip]), t_peak=float(self._buf_t[ip])
        )
        self._open_t = None
        self._buf_t, self._buf_a = [], []
        return ev

    def flush(self) -> list[ContactEvent]:
        """Close an event still collecting at the end of the data."""
        return [self._close()] if self._open_t is not None and self._buf_a else []


def events_to_contacts(events: list[ContactEvent]) -> Contacts:
    """Pack events into a time-sorted :class:`~graphbounce.run.Contacts` (source "imu")."""
    if not events:
        return Contacts.empty("imu")
    return Contacts(
        t=np.array([e.t for e in events]),
        direction=np.array([e.direction for e in events]),
        magnitude=np.array([e.magnitude for e in events]),
        source="imu",
    )


def detect_contacts(imu: ImuSeries, config: DetectionConfig | None = None) -> Contacts:
    """Detect contacts in a whole IMU series (same events as streaming :class:`ContactDetector`).

    Args:
        imu: body-frame IMU samples (only acc x, y are used).
        config: detector parameters.

    Returns:
        Contacts with onset times (s), unit force directions in ``base_link`` and peak magnitudes (m/s^2).
    """
    det = ContactDetector(config)
    events = det.push(imu.t, imu.acc[:, :2]) + det.flush()
    return events_to_contacts(events)
