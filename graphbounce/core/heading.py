"""Where the odometry heading comes from, and the IMU gyro's bias: the one owner of both decisions.

The smoother (:func:`graphbounce.smoother.localize.localize_run`), the filters (through
:func:`graphbounce.methods.localize`) and the live node (:mod:`graphbounce.live.estimation`) all call
:func:`decide_heading`, which decides the heading source (unless the profile names it) and, on a
wheel heading, estimates the gyro bias with :func:`gyro_bias`; :meth:`HeadingDecision.report` is
what each of them reports in ``--json``. Numpy only: the run's series are taken by their fields
(``t``, ``pose`` of the odometry; ``t``, ``gyro`` of the IMU).

Heading source
--------------
Where does the odometry heading come from, and is the IMU gyro the better heading sensor?

A gyro-integrated heading (``/odom`` fused on board with the gyro) already carries the gyro's
information, so fusing the IMU yaw rate again would count it twice; a wheel heading does not,
and the gyro (with its bias estimated) is then far better than the wheel yaw rate. The fused
smoother *replaces* the odometry's yaw increments by the integrated gyro (it never adds both), so
the decision is which of the two heading sensors to trust: "wheels" (fuse the gyro) or "gyro" (keep
the odometry heading).

Tests used (numpy only), any one of which decides "wheels":

1. white noise: the white yaw-rate noise density of the odometry (second differences of its
   per-interval yaw rate, as :func:`graphbounce.smoother.variance.measure_odometry_noise`) against
   the gyro's (second differences of its samples, the same robust estimator). A density is
   independent of the sampling rate, so an odometry heading that integrates this gyro has the
   gyro's density; when the gyro's is below ``noise_ratio`` times the odometry's, the odometry
   heading holds noise the gyro does not have (wheel yaw, or another, noisier gyro) and the gyro
   is the better sensor.
2. standstill: while the robot stands still (odometry speed ~0), a wheel-derived yaw rate is
   exactly or nearly zero (the encoders do not move), whereas a gyro-derived one shows the
   gyro's noise and bias. We compare the median absolute odometry yaw rate at standstill with the
   gyro's, averaged over the same odometry intervals.
3. bias: a gyro-derived heading carries the gyro's bias, so the odometry-minus-gyro yaw rate has
   no constant offset; a wheel heading does not, and the offset is minus the bias (fitted over the
   whole run, with the scale difference as a regressor; "wheels" when the offset exceeds 5 sigma
   and 3e-4 rad/s).

The correlation of the high-passed rates while moving is reported as evidence only.

Gyro bias
---------
Two measurements of the bias b (what the gyro reads at rest, rad/s), chosen between by
:func:`gyro_bias`:

- standstill (:func:`standstill_gyro_bias`): the mean gyro yaw rate where the robot stands still,
  less the odometry's yaw rate there unless the odometry shares the gyro's bias;
- the run's offset: on an odometry heading that does not carry the gyro's bias, the fitted constant
  of odometry minus gyro yaw rate over the whole run is -b (:func:`detect_heading_source`'s
  ``bias_offset``); its sigma is taken from the residuals' robust scale over the square root of
  an effective sample size (lag-1 autocorrelation of the time-ordered residuals), and it is used
  only when the odometry is taken not to share the bias (:func:`odometry_shares_gyro_bias`).

``prefer="standstill"`` (the smoother and live) takes the standstill one when there is enough
standstill (a direct measurement: the true yaw rate is zero there), the run's offset only without
it. ``prefer="offset"`` (the filters) takes the run's offset whenever the odometry does not share
the bias. Measured on
the zoo: the offset is 3-5x more precise on the simulator but its sigma is over-confident (z-scores
against the simulated truth rms 1.5 on 36 wheel-heading tuning runs, the standstill one's 0.8);
fused into the smoother's bias prior (inverse-variance mean with the standstill one) it made 4 of
24 held-out smoother runs worse and none better, while the filters, whose bias state has no other
information than the contacts, lose without it (one seed of the tuning set: pose-PF random-1
0.54 -> 1.09, random-3 0.82 -> 1.31 with the standstill estimate instead of the offset; random-3
0.82 -> 1.12 when the offset was taken only where significant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from graphbounce.core.geometry import wrap_angle
from graphbounce.core.gyro import white_density
from graphbounce.errors import ConfigError


class OdomLike(Protocol):
    """Odometry: stamps ``t`` (N,) s and poses ``pose`` (N, 3) in ``odom`` (x m, y m, yaw rad)."""

    t: np.ndarray
    pose: np.ndarray


class ImuLike(Protocol):
    """IMU: stamps ``t`` (M,) s and angular rates ``gyro`` (M, 3) rad/s in ``base_link`` (z = yaw rate)."""

    t: np.ndarray
    gyro: np.ndarray

@dataclass(frozen=True)
class HeadingSource:
    """The decision and its evidence.

    Attributes:
        source: "wheels" or "gyro".
        standstill_intervals: odometry intervals used at standstill.
        odom_std: median absolute odometry yaw rate at standstill (rad/s); gyro_std: the gyro's (rad/s).
        correlation: correlation of the high-passed odometry and gyro yaw rates while moving (nan if unknown).
        gyro_density: white noise density of the gyro (rad/sqrt(s)) measured at standstill (nan if unknown).
        bias_offset: fitted constant offset of odometry minus gyro yaw rate (rad/s); bias_offset_sigma: its 1-sigma.
        odom_density: white yaw-rate noise density of the odometry (rad/sqrt(s), nan if unknown);
            gyro_white_density: the gyro's from its high-frequency content over the whole run (rad/sqrt(s)).
        reason: which test decided ("noise", "standstill", "bias", "none" or "no data").
        bias_offset_samples: odometry intervals in the offset fit; bias_offset_effective: their
            effective number for the offset's mean (lag-1 autocorrelation of the residuals).
    """

    source: str
    standstill_intervals: int
    odom_std: float
    gyro_std: float
    correlation: float
    gyro_density: float
    bias_offset: float = float("nan")
    bias_offset_sigma: float = float("nan")
    odom_density: float = float("nan")
    gyro_white_density: float = float("nan")
    reason: str = "none"
    bias_offset_samples: int = 0
    bias_offset_effective: float = 0.0

    def evidence(self) -> dict[str, Any]:
        """The evidence as a plain dict (``--json``; non-finite values as None)."""
        return _plain({"reason": self.reason, "standstill_intervals": self.standstill_intervals, "odom_std": self.odom_std,
                       "gyro_std": self.gyro_std, "correlation": self.correlation, "odom_density": self.odom_density,
                       "gyro_density": self.gyro_white_density, "bias_offset": self.bias_offset,
                       "bias_offset_sigma": self.bias_offset_sigma})


def _interval_means(t_edges: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Mean of samples x(t) in each interval (t_edges[i], t_edges[i+1]] (nan where empty)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    i0 = np.searchsorted(t, t_edges[:-1], side="right")
    i1 = np.searchsorted(t, t_edges[1:], side="right")
    n = i1 - i0
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (c[i1] - c[i0]) / np.maximum(n, 1), np.nan)


def detect_heading_source(odom: OdomLike, imu: ImuLike, still_speed: float = 0.03, still_rate: float = 0.02,
                          noise_ratio: float = 0.5) -> HeadingSource:
    """Decide whether to fuse the gyro of ``imu`` in place of ``odom``'s heading (see the module docstring).

    Standstill: odometry speed below ``still_speed`` (m/s) and gyro yaw rate below ``still_rate``
    (rad/s). ``noise_ratio``: the gyro's white density must be below this fraction of the
    odometry's for the noise test. Returns "gyro" (do not fuse the IMU yaw rate) when the evidence
    is missing.
    """
    if len(imu) < 10 or len(odom) < 10:
        return HeadingSource("gyro", 0, float("nan"), float("nan"), float("nan"), float("nan"), reason="no data")
    t = odom.t
    dt = np.diff(t)
    ok = dt > 0
    w_odom = np.where(ok, wrap_angle(np.diff(odom.pose[:, 2])) / np.where(ok, dt, 1.0), 0.0)
    speed = np.hypot(*np.diff(odom.pose[:, :2], axis=0).T) / np.where(ok, dt, 1.0)
    w_gyro = _interval_means(t, imu.t, imu.gyro[:, 2])
    valid = ok & np.isfinite(w_gyro)
    still = valid & (speed < still_speed) & (np.abs(np.nan_to_num(w_gyro, nan=1.0)) < still_rate)
    # a gyro-derived heading at standstill reads bias + noise; wheels read ~0
    n_still = int(still.sum())
    odom_std = gyro_std = density = float("nan")
    if n_still >= 10:
        # medians: slow motion counted as standstill must not dominate
        odom_std = float(np.median(np.abs(w_odom[still])))
        gyro_std = float(np.median(np.abs(w_gyro[still])))
        in_still = np.zeros(len(imu), bool)
        idx = np.nonzero(still)[0]
        lo = np.searchsorted(imu.t, t[idx], side="right")
        hi = np.searchsorted(imu.t, t[idx + 1], side="right")
        for a, b in zip(lo, hi):
            in_still[a:b] = True
        g = imu.gyro[in_still, 2]
        if len(g) > 10:
            imu_dt = float(np.median(np.diff(imu.t)))
            density = float(np.std(g) * np.sqrt(imu_dt))
    moving = valid & (speed >= still_speed)
    corr = float("nan")
    if moving.sum() > 50:
        k = 5
        ker = np.ones(k) / k
        hp_o = w_odom - np.convolve(w_odom, ker, mode="same")
        hp_g = np.where(valid, w_gyro, 0.0)
        hp_g = hp_g - np.convolve(hp_g, ker, mode="same")
        a, b = hp_o[moving], hp_g[moving]
        if np.std(a) > 0 and np.std(b) > 0:
            corr = float(np.corrcoef(a, b)[0, 1])
    # the gyro's bias: a gyro-derived heading carries it (w_odom - w_gyro has no offset), a wheel
    # heading does not (offset = -bias); fit w_odom - w_gyro = a w_gyro + b over the whole run
    offset = offset_sigma = float("nan")
    offset_n, offset_n_eff = 0, 0.0
    if valid.sum() > 50:
        g = w_gyro[valid]
        offset_n = int(len(g))
        d = w_odom[valid] - g
        a_mat = np.column_stack([g, np.ones_like(g)])
        coef, *_ = np.linalg.lstsq(a_mat, d, rcond=None)
        res = d - a_mat @ coef
        offset = float(coef[1])
        offset_sigma = float(1.4826 * np.median(np.abs(res - np.median(res))) / np.sqrt(len(g)))
        r0 = res - np.mean(res)
        den = float(r0 @ r0)
        rho = float(np.clip((r0[1:] @ r0[:-1]) / den, 0.0, 0.99)) if den > 0 else 0.0
        offset_n_eff = float(len(g) * (1.0 - rho) / (1.0 + rho))
    odom_density = white_density(t[1:][ok], w_odom[ok])
    gyro_white = white_density(imu.t, imu.gyro[:, 2])
    if np.isfinite(odom_density) and np.isfinite(gyro_white) and gyro_white < noise_ratio * odom_density:
        source, reason = "wheels", "noise"  # the odometry heading holds white noise the gyro does not
    elif n_still >= 10 and np.isfinite(gyro_std) and gyro_std > 0 and odom_std < 0.3 * gyro_std:
        source, reason = "wheels", "standstill"  # exactly still wheels at standstill
    elif np.isfinite(offset) and abs(offset) > max(5.0 * offset_sigma, 3e-4):
        source, reason = "wheels", "bias"  # the odometry does not carry the gyro's bias
    else:
        source, reason = "gyro", "none"
    return HeadingSource(source, n_still, odom_std, gyro_std, corr, density, offset, offset_sigma, odom_density, gyro_white, reason,
                         offset_n, offset_n_eff)


@dataclass(frozen=True)
class StandstillBias:
    """The gyro's yaw-rate bias measured while the robot stands still.

    Attributes:
        bias: mean gyro yaw rate at standstill, minus the odometry's yaw rate there unless the
            odometry shares the gyro's bias (rad/s).
        sigma: its 1-sigma (rad/s): the white noise of the gyro samples averaged and, when it is
            subtracted, of the odometry yaw rate over the standstill time (at least ``floor``).
        samples: IMU samples averaged; seconds: standstill time they span (s).
        odometry_shares_bias: whether the odometry heading was taken to carry the gyro's bias.
    """

    bias: float
    sigma: float
    samples: int
    seconds: float
    odometry_shares_bias: bool = False


def odometry_shares_gyro_bias(hs: HeadingSource, min_offset_sigmas: float = 3.0) -> bool:
    """Whether the odometry heading is taken to carry the IMU gyro's bias (a gyro-fused odometry
    integrating the same gyro): unless the fitted odometry-minus-gyro yaw-rate offset is more than
    ``min_offset_sigmas`` of its sigma from 0 (the wheels then do not carry the gyro's bias). With
    the evidence missing, or a bias too small to show in the offset, it is taken as shared."""
    off, sd = hs.bias_offset, hs.bias_offset_sigma
    if not (math.isfinite(off) and math.isfinite(sd)):
        return True
    return abs(off) <= min_offset_sigmas * sd


def standstill_gyro_bias(odom: OdomLike, imu: ImuLike, window: float = 0.5, still_speed: float = 0.01,
                         still_odom_rate: float = 0.005, still_rate: float = 0.02, min_seconds: float = 1.0,
                         floor: float = 5e-4, shares_bias: bool | None = None) -> StandstillBias | None:
    """The gyro bias from the times the robot stands still (rad/s), or None.

    Standstill: a ``window`` s span over which the odometry moved less than ``still_speed``
    (m/s, mean over the span: white odometry noise averages out, a slow drive does not) and turned
    less than ``still_odom_rate`` (rad/s), and over which the mean gyro yaw rate is below
    ``still_rate`` (rad/s). Overlapping spans are merged into disjoint standstill intervals; on each,
    the mean gyro yaw rate minus the odometry's mean yaw rate (its heading change over the
    interval's length) is the bias, so a slow turn in place the thresholds let through is subtracted
    rather than counted as bias; the intervals are averaged weighted by their length. That needs an
    odometry heading free of the gyro's bias (wheel encoders); one that integrates a gyro with the
    same bias (``shares_bias``; None: decided by :func:`odometry_shares_gyro_bias` from
    :func:`detect_heading_source`) would cancel it, and then the gyro mean alone is the bias (a
    slow turn inside the thresholds then counts as bias, as it does when the bias is too small
    for the run's evidence to show that the odometry is free of it). Its sigma combines the gyro samples'
    robust scale over the square root of their number and (when subtracted) the odometry
    yaw rate's white density over the square root of the standstill time, at least ``floor`` (bias
    instability); it is conservative when the odometry's rate noise over a ``window`` is comparable
    to ``still_odom_rate`` (the still test then keeps the quieter spans). None with less than
    ``min_seconds`` of standstill.
    """
    if len(imu) < 10 or len(odom) < 10:
        return None
    t = odom.t
    yaw = np.unwrap(odom.pose[:, 2])
    j = np.searchsorted(t, t + window, side="left")
    ok = j < len(t)
    i = np.nonzero(ok)[0]
    j = j[ok]
    span = t[j] - t[i]
    good = span > 0.5 * window
    i, j, span = i[good], j[good], span[good]
    if i.size == 0:
        return None
    move = np.hypot(*(odom.pose[j, :2] - odom.pose[i, :2]).T) / span
    turn = np.abs(yaw[j] - yaw[i]) / span
    w_gyro = _interval_means(np.column_stack([t[i], t[j]]).ravel(), imu.t, imu.gyro[:, 2])[::2]
    still = (move < still_speed) & (turn < still_odom_rate) & np.isfinite(w_gyro) & (np.abs(np.nan_to_num(w_gyro, nan=1.0)) < still_rate)
    # merge the overlapping still spans (odometry sample indices) into disjoint intervals
    merged: list[list[int]] = []
    for a, b in zip(i[still], j[still]):
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], int(b))
        else:
            merged.append([int(a), int(b)])
    gyro = np.asarray(imu.gyro[:, 2], float)
    n_all, g_sum, g_dev, seconds, odo_sum = 0, 0.0, [], 0.0, 0.0
    for a, b in merged:
        lo, hi = np.searchsorted(imu.t, t[a], side="right"), np.searchsorted(imu.t, t[b], side="right")
        g = gyro[lo:hi]
        g = g[np.isfinite(g)]
        if g.size == 0:
            continue
        dur = float(t[b] - t[a])
        w_odo = float(yaw[b] - yaw[a]) / dur
        g_sum += dur * float(np.mean(g))
        odo_sum += dur * w_odo
        g_dev.append(g - np.median(g))
        n_all += int(g.size)
        seconds += dur
    if seconds < min_seconds or n_all < 10:
        return None
    if shares_bias is None:
        shares_bias = odometry_shares_gyro_bias(detect_heading_source(odom, imu))
    dev = np.concatenate(g_dev)
    scale = float(1.4826 * np.median(np.abs(dev - np.median(dev))))
    odo_var = 0.0
    if not shares_bias:
        dens = white_density(t[1:], np.diff(yaw) / np.maximum(np.diff(t), 1e-9))
        odo_var = dens**2 / seconds if np.isfinite(dens) else still_odom_rate**2 / 3.0
    sigma = max(float(np.sqrt(scale**2 / n_all + odo_var)), floor)
    bias = (g_sum - (0.0 if shares_bias else odo_sum)) / seconds
    return StandstillBias(bias, sigma, n_all, seconds, bool(shares_bias))


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """``d`` with numpy scalars as Python numbers and non-finite floats as None."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, (bool, str)) or v is None:
            out[k] = v
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        else:
            f = float(v)
            out[k] = f if math.isfinite(f) else None
    return out


@dataclass(frozen=True)
class GyroBias:
    """The gyro's yaw-rate bias (what it reads at rest), from :func:`gyro_bias`.

    Attributes:
        bias: rad/s; sigma: its 1-sigma (rad/s).
        method: "standstill" or "run offset" (no standstill).
        standstill: the standstill measurement (None without enough standstill).
        offset_bias, offset_sigma: the run offset's estimate -offset and its sigma, reported either way
            (nan when the odometry is taken to share the bias, or the fit is missing).
        odometry_shares_bias: whether the odometry heading was taken to carry the gyro's bias.
    """

    bias: float
    sigma: float
    method: str
    standstill: StandstillBias | None
    offset_bias: float
    offset_sigma: float
    odometry_shares_bias: bool

    def report(self) -> dict[str, Any]:
        """Plain dict for ``--json``."""
        d = _plain({"bias": self.bias, "sigma": self.sigma, "method": self.method, "offset_bias": self.offset_bias,
                    "offset_sigma": self.offset_sigma, "odometry_shares_bias": self.odometry_shares_bias})
        sb = self.standstill
        d["standstill"] = None if sb is None else _plain({"bias": sb.bias, "sigma": sb.sigma, "seconds": sb.seconds, "samples": sb.samples})
        return d


def gyro_bias(odom: OdomLike, imu: ImuLike, hs: HeadingSource | None = None, prefer: str = "standstill") -> GyroBias | None:
    """The gyro bias (module docstring); None when neither measurement is available. ``hs``: the
    heading evidence of the same data (None: detected here). ``prefer``: "standstill" (the
    standstill measurement, the run's offset only without standstill) or "offset" (the run's offset
    when it is significant, above 5 of its sigmas and 3e-4 rad/s, the heading detector's own test;
    else as "standstill")."""
    if prefer not in ("standstill", "offset"):
        raise ConfigError(f"gyro bias: prefer must be 'standstill' or 'offset', got {prefer!r}")
    hs = detect_heading_source(odom, imu) if hs is None else hs
    shares = odometry_shares_gyro_bias(hs)
    sb = standstill_gyro_bias(odom, imu, shares_bias=shares)
    ob = os_ = float("nan")
    if not shares and hs.bias_offset_samples > 0 and hs.bias_offset_effective > 0:
        ob = -hs.bias_offset
        os_ = hs.bias_offset_sigma * math.sqrt(hs.bias_offset_samples / hs.bias_offset_effective)
    have_o = math.isfinite(ob) and math.isfinite(os_) and os_ > 0
    if prefer == "offset" and have_o:
        return GyroBias(ob, os_, "run offset", sb, ob, os_, shares)
    if sb is not None:
        return GyroBias(sb.bias, sb.sigma, "standstill", sb, ob, os_, shares)
    if have_o:
        return GyroBias(ob, os_, "run offset", None, ob, os_, shares)
    return None


@dataclass(frozen=True)
class HeadingDecision:
    """Which heading sensor to trust, why, and (a wheel heading) the gyro bias.

    Attributes:
        source: "wheels" (fuse the IMU yaw rate in place of the odometry's) or "gyro" (keep the
            odometry heading: it integrates a gyro already).
        decided_by: "profile" (configured) or "auto" (:func:`detect_heading_source`).
        evidence: the detector's evidence (None when not run).
        bias: the gyro bias (:func:`gyro_bias`; None with a "gyro" source, when not asked for, or
            without data).
    """

    source: str
    decided_by: str
    evidence: HeadingSource | None
    bias: GyroBias | None

    def report(self) -> dict[str, Any]:
        """Plain dict for ``--json``: source, decided_by, evidence, gyro_bias."""
        return {"source": self.source, "decided_by": self.decided_by,
                "evidence": None if self.evidence is None else self.evidence.evidence(),
                "gyro_bias": None if self.bias is None else self.bias.report()}


def decide_heading(odom: OdomLike, imu: ImuLike, configured: str = "auto", estimate_bias: bool = True,
                   bias_prefer: str = "standstill") -> HeadingDecision:
    """The heading source ("auto": decided from the data by :func:`detect_heading_source`; "wheels" or
    "gyro": as configured) and, on a wheel heading with ``estimate_bias``, the gyro bias
    (:func:`gyro_bias` with ``prefer=bias_prefer``). The one decision smoother, filters and live use."""
    if configured not in ("auto", "wheels", "gyro"):
        raise ConfigError(f"heading_source: expected 'auto', 'wheels' or 'gyro', got {configured!r}")
    hs = None
    source = configured
    if configured == "auto" or (configured == "wheels" and estimate_bias):
        hs = detect_heading_source(odom, imu)
        if configured == "auto":
            source = hs.source
    bias = gyro_bias(odom, imu, hs, bias_prefer) if source == "wheels" and estimate_bias and len(imu.t) >= 10 else None
    return HeadingDecision(source, "auto" if configured == "auto" else "profile", hs, bias)
