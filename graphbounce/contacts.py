"""The one contact resolver: which contacts an estimator uses, and why.

Every estimator (smoother, EKF, PF, navigation replays) takes its contacts from
:func:`resolve_contacts`, so all of them see the same contacts for the same run and source:

* ``imu``: the IMU contact detector (:func:`graphbounce.detection.detect_events`);
* ``bumper``: the run's bumper/hazard topic (``run.bumper``);
* ``truth``: the simulator's true contacts in ``run.meta["contacts"]`` (evaluation and upper
  bounds only: used *only* when asked for by name);
* ``auto``: the bumper topic if the run has one and it is usable (at least one event with a
  finite, non-zero direction), else the IMU detector; never ground truth;
* ``none``: no contacts.

IMU contacts are reported on the odometry's clock: an IMU whose stamps are offset against the
odometry (a late driver, another clock) is measured from the gyro against the odometry's yaw rate
(:func:`imu_clock_offset`) and aligned (:func:`align_imu_clock`); the smoother aligns the whole
run that way before anything reads the IMU.

The result carries the source used, the reason it was chosen, and what was dropped on the way
(counts per reason: detector rejections, bumper events without a direction). An estimator adds its
own drops (e.g. no odometry near the contact) with :meth:`ResolvedContacts.report`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from graphbounce.core.noise import effective_samples
from graphbounce.detection import DetectionConfig, detect_events, events_to_contacts
from graphbounce.errors import ConfigError, RunError
from graphbounce.run import Contacts, Run

SOURCES = ("auto", "imu", "bumper", "truth", "none")


@dataclass(frozen=True)
class ResolvedContacts:
    """Contacts chosen for an estimator.

    Attributes:
        contacts: the contacts (time-sorted; body-frame unit force directions).
        source: the source used: "imu", "bumper", "truth", "none" or the given contacts' own source.
        requested: the source asked for ("auto", "imu", "bumper", "truth", "none" or "given").
        reason: one line saying why this source was used.
        dropped: events dropped before reaching the estimator, per reason.
        detector: the IMU detector's summary (events, rejections, noise, threshold), or None.
    """

    contacts: Contacts
    source: str
    requested: str
    reason: str
    dropped: dict[str, int] = field(default_factory=dict)
    detector: dict[str, Any] | None = None

    def report(self, used: int | None = None, dropped: dict[str, int] | None = None) -> dict[str, Any]:
        """JSON-ready account of the contacts: source, reason, found, used, dropped per reason.

        Args:
            used: contacts that entered the estimate (None: all that reached the estimator).
            dropped: the estimator's own drops per reason (added to the resolver's).

        Every found event is either used or in ``dropped``; events the estimator neither used nor
        named are counted under "not used (no reason given)".
        """
        found = len(self.contacts) + sum(self.dropped.values())
        drops = dict(self.dropped)
        for k, v in (dropped or {}).items():
            if v:
                drops[k] = drops.get(k, 0) + int(v)
        n_used = len(self.contacts) - sum((dropped or {}).values()) if used is None else int(used)
        rest = found - n_used - sum(drops.values())
        if rest > 0:
            drops["not used (no reason given)"] = rest
        out: dict[str, Any] = {"source": self.source, "requested": self.requested, "reason": self.reason,
                               "found": found, "used": n_used, "dropped": drops}
        if self.detector is not None:
            out["detector"] = self.detector
        return out


def truth_contacts(run: Run) -> Contacts:
    """The simulator's true contacts from ``run.meta["contacts"]``, as body-frame force directions.

    Each item needs a time (``t``/``time``/``stamp``) and either a body-frame direction
    (``direction_body``/``direction``/``force_direction``) or a map-frame outward normal (``normal``
    or ``nx``, ``ny``), which is rotated into ``base_link`` with the ground-truth heading.

    Raises:
        RunError: a malformed item, or a map normal without ground truth.
    """
    items = run.meta.get("contacts") if isinstance(run.meta, dict) else None
    if not items:
        return Contacts.empty("truth")
    ts: list[float] = []
    dirs: list[np.ndarray] = []
    for i, c in enumerate(items):
        if not isinstance(c, dict):
            raise RunError(f"{run.source}: meta.json contacts[{i}] must be an object, got {type(c).__name__}")
        t = next((c[k] for k in ("t", "time", "stamp") if k in c), None)
        if t is None:
            raise RunError(f"{run.source}: meta.json contacts[{i}] has no time field 't'")
        body = next((c[k] for k in ("direction_body", "direction", "force_direction") if k in c), None)
        if body is not None:
            d = np.asarray(body, dtype=float)[:2]
        else:
            normal = c.get("normal")
            if normal is None and "nx" in c and "ny" in c:
                normal = [c["nx"], c["ny"]]
            if normal is None or run.ground_truth is None:
                raise RunError(f"{run.source}: meta.json contacts[{i}] has neither a body direction nor a map normal with ground truth")
            gt = run.ground_truth
            yaw = float(np.interp(float(t), gt.t, np.unwrap(gt.pose[:, 2])))
            n = np.asarray(normal, dtype=float)[:2]
            co, si = math.cos(yaw), math.sin(yaw)
            d = np.array([co * n[0] + si * n[1], -si * n[0] + co * n[1]])
        ts.append(float(t))
        dirs.append(d / max(float(np.linalg.norm(d)), 1e-12))
    order = np.argsort(ts, kind="stable")
    return Contacts(t=np.asarray(ts)[order], direction=np.asarray(dirs).reshape(-1, 2)[order],
                    magnitude=np.full(len(ts), np.nan), source="truth")


def usable_bumper(run: Run) -> tuple[Contacts | None, int, str]:
    """The bumper events with a finite, non-zero direction: (contacts or None, dropped, why not usable)."""
    b = run.bumper
    if b is None:
        return None, 0, "the run has no bumper/hazard topic"
    if len(b) == 0:
        return None, 0, "the bumper/hazard topic has no events"
    d = np.asarray(b.direction, dtype=float).reshape(-1, 2)
    t = np.asarray(b.t, dtype=float)
    n = np.hypot(d[:, 0], d[:, 1])
    ok = np.isfinite(t) & np.isfinite(n) & (n > 1e-9)
    if not np.any(ok):
        return None, int((~ok).sum()), "no bumper/hazard event has a usable direction"
    order = np.argsort(t[ok], kind="stable")
    mag = np.asarray(b.magnitude, dtype=float)[ok][order] if len(b.magnitude) == len(b) else np.full(int(ok.sum()), np.nan)
    c = Contacts(t=t[ok][order], direction=(d[ok] / n[ok, None])[order], magnitude=mag, source="bumper")
    return c, int((~ok).sum()), ""


#: the IMU clock offset is searched within +-this (s)
CLOCK_SEARCH = 0.06
#: ... on a grid of this step (s), refined by a parabola through the best three
CLOCK_STEP = 0.001
#: an offset is applied only when it explains the yaw rates this much better than none: the drop of
#: the residual sum of squares over the residual variance (an F statistic of one parameter)
CLOCK_MIN_F = 25.0
#: ... and is at least this large (s): smaller offsets are below what the estimators resolve
CLOCK_MIN_OFFSET = 0.002
#: ``run.meta`` key of the offset (s) already subtracted from the run's IMU stamps
CLOCK_META_KEY = "imu_clock_offset_s"


def imu_clock_offset(run: Run) -> tuple[float, float]:
    """The IMU's clock offset against the odometry (s; > 0: IMU stamps late), and its F statistic.

    The odometry's yaw rate over each message interval (its yaw difference over the interval) is
    compared with the gyro's mean yaw rate over the same interval shifted by ``delta`` (the
    integrated gyro z, differenced): a regression ``w_odom = (1 + s) w_gyro(delta) + b`` (yaw scale
    error ``s``, the gyro bias ``b`` in whichever sensor carries it) is fitted for each ``delta`` on a
    grid of ``CLOCK_STEP`` within ``+-CLOCK_SEARCH``; the best ``delta`` is refined by a parabola.
    Turns carry the information (a yaw-rate ramp shifted in time): without turns the statistic is
    small and the offset is not to be trusted. The F statistic is ``(RSS(0) - RSS(delta)) /
    (RSS(delta) / (N_eff - 3))`` with ``N_eff`` the effective number of the N intervals' residuals at
    ``delta`` (lag-1 autocorrelation, :func:`graphbounce.core.noise.effective_samples`): correlated
    residuals do not make a small physical lag significant; (0, 0) when the run has too few samples.
    """
    od, imu = run.odom, run.imu
    if len(od) < 20 or len(imu) < 20:
        return 0.0, 0.0
    ti = np.asarray(imu.t, dtype=float)
    g = np.asarray(imu.gyro[:, 2], dtype=float)
    ok = np.isfinite(ti) & np.isfinite(g)
    ti, g = ti[ok], g[ok]
    if ti.size < 20 or np.any(np.diff(ti) <= 0):
        return 0.0, 0.0
    G = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(ti))])
    to = np.asarray(od.t, dtype=float)
    yaw = np.unwrap(np.asarray(od.pose[:, 2], dtype=float))
    a, b = to[:-1], to[1:]
    dt = b - a
    sel = (dt > 0) & (a - CLOCK_SEARCH >= ti[0]) & (b + CLOCK_SEARCH <= ti[-1]) & np.isfinite(yaw[:-1]) & np.isfinite(yaw[1:])
    if np.count_nonzero(sel) < 20:
        return 0.0, 0.0
    a, b, dt = a[sel], b[sel], dt[sel]
    wo = (yaw[1:] - yaw[:-1])[sel] / dt
    n = wo.size
    grid = np.arange(-CLOCK_SEARCH, CLOCK_SEARCH + 0.5 * CLOCK_STEP, CLOCK_STEP)

    yc = wo - wo.mean()
    syy = float(yc @ yc)

    def rss(deltas: np.ndarray) -> np.ndarray:
        # residual sum of squares of the regression of wo on (wg, 1), per delta (closed form)
        d = np.asarray(deltas, dtype=float)[:, None]
        wg = (np.interp(b[None, :] + d, ti, G) - np.interp(a[None, :] + d, ti, G)) / dt[None, :]
        xc = wg - wg.mean(axis=1, keepdims=True)
        sxx = np.einsum("ij,ij->i", xc, xc)
        sxy = xc @ yc
        return syy - np.where(sxx > 0, sxy * sxy / np.maximum(sxx, 1e-300), 0.0)

    costs = np.concatenate([rss(grid[k : k + 16]) for k in range(0, grid.size, 16)])
    i = int(np.argmin(costs))
    best = float(grid[i])
    if 0 < i < grid.size - 1:
        c0, c1, c2 = costs[i - 1], costs[i], costs[i + 1]
        den = c0 - 2.0 * c1 + c2
        if den > 0:
            best += 0.5 * CLOCK_STEP * (c0 - c2) / den
    r_best, r0 = (float(v) for v in rss(np.array([best, 0.0])))
    # the residuals at the best shift, in time order: their serial correlation (wheel slip in turns, the
    # wheel-vs-gyro yaw model) makes fewer independent intervals than N
    wg = (np.interp(b + best, ti, G) - np.interp(a + best, ti, G)) / dt
    xc = wg - wg.mean()
    sxx = float(xc @ xc)
    res = yc - (xc * (float(xc @ yc) / sxx) if sxx > 0 else 0.0)
    n_eff = effective_samples(res)
    f = (r0 - r_best) / max(r_best / max(n_eff - 3.0, 1.0), 1e-300)
    return best, float(f)


def align_imu_clock(run: Run) -> tuple[Run, float]:
    """``run`` with its IMU stamps moved onto the odometry's clock, and the offset subtracted (s).

    The offset of :func:`imu_clock_offset` is applied when its F statistic is at least
    ``CLOCK_MIN_F`` and it is at least ``CLOCK_MIN_OFFSET``; else the run is returned unchanged
    (offset 0). The applied offset is recorded in ``run.meta[CLOCK_META_KEY]``; a run that has the
    key already is returned as it is.
    """
    meta = run.meta if isinstance(run.meta, dict) else {}
    if CLOCK_META_KEY in meta:
        return run, float(meta[CLOCK_META_KEY])
    delta, f = imu_clock_offset(run)
    if f < CLOCK_MIN_F or abs(delta) < CLOCK_MIN_OFFSET:
        delta = 0.0
    imu = run.imu if delta == 0.0 else replace(run.imu, t=np.asarray(run.imu.t, dtype=float) - delta)
    return replace(run, imu=imu, meta={**meta, CLOCK_META_KEY: delta}), delta


def _imu(run: Run, detection: DetectionConfig | None, requested: str, why: str) -> ResolvedContacts:
    run, delta = align_imu_clock(run)
    events, stats = detect_events(run.imu, detection)
    dropped = {f"imu detector: {k}": v for k, v in stats.rejected.items() if v}
    summary = {**stats.as_dict(), CLOCK_META_KEY: delta}
    return ResolvedContacts(events_to_contacts(events), "imu", requested, why, dropped, summary)


def resolve_contacts(run: Run, source: str = "auto", contacts: Contacts | None = None,
                     detection: DetectionConfig | None = None) -> ResolvedContacts:
    """The contacts an estimator uses for ``run`` (see the module docstring).

    Args:
        run: the run.
        source: "auto", "imu", "bumper", "truth" or "none".
        contacts: explicit contacts; they win over ``source`` (requested = "given").
        detection: IMU detector parameters (None: defaults).

    Raises:
        ConfigError: an unknown source. RunError: the requested source is not in the run.
    """
    if contacts is not None:
        if not isinstance(contacts, Contacts):
            raise ConfigError(f"contacts must be a graphbounce.run.Contacts, got {type(contacts).__name__}")
        return ResolvedContacts(contacts, contacts.source, "given", "contacts given by the caller")
    if source not in SOURCES:
        raise ConfigError(f"contact source must be one of {'|'.join(SOURCES)}, got {source!r}")
    if source == "none":
        return ResolvedContacts(Contacts.empty("none"), "none", "none", "no contacts requested")
    if source == "truth":
        tc = truth_contacts(run)
        if not isinstance(run.meta, dict) or not run.meta.get("contacts"):
            raise RunError(f"{run.source}: contact source 'truth' requested but meta.json has no contacts")
        return ResolvedContacts(tc, "truth", "truth", "true contacts from meta.json (requested)")
    has_imu = len(run.imu) > 0
    if source == "imu":
        if not has_imu:
            raise RunError(f"{run.source}: contact source 'imu' requested but the run has no IMU samples")
        return _imu(run, detection, "imu", "IMU contact detector (requested)")
    bumper, bad, why_not = usable_bumper(run)
    if source == "bumper":
        if bumper is None:
            raise RunError(f"{run.source}: contact source 'bumper' requested but {why_not}")
        drop = {"bumper event without a usable direction": bad} if bad else {}
        return ResolvedContacts(bumper, "bumper", "bumper", "bumper/hazard topic (requested)", drop)
    # auto: a usable bumper, else the IMU, never ground truth
    if bumper is not None:
        drop = {"bumper event without a usable direction": bad} if bad else {}
        return ResolvedContacts(bumper, "bumper", "auto", f"auto: the run's bumper/hazard topic ({len(bumper)} events)", drop)
    if has_imu:
        return _imu(run, detection, "auto", f"auto: IMU contact detector ({why_not})")
    return ResolvedContacts(Contacts.empty("none"), "none", "auto", f"auto: no contacts ({why_not} and no IMU samples)")
