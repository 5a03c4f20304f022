"""Fit a robot's noise from recorded runs: odometry white noise, drift, contact sigmas, slip window, heading source.

For each run: the white odometry noise from the odometry's own high-frequency content; the batch
smoother with noise self-calibration (variance-component estimation) for the effective
odometry noise and the contact sigmas; the impact windows it applied (how long the wheels kept
slipping into the surface); the heading source. With ground truth the odometry's drift is
measured directly as well: odometry increments over ``segment_s`` windows against the ground
truth's give the per-distance and per-time random-walk densities of the shared ``OdometryNoise``,
fitted jointly so that their sum predicts each window's variance (:func:`truth_drift`). Runs are
combined by the median. Numbers only: the CLI (``graphbounce calibrate``) writes the profile.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between, wrap_angle
from graphbounce.run import Run
from graphbounce.smoother.config import SmootherConfig


@dataclass
class RunFit:
    """What one run says: the smoother's fitted noise (``localize --json`` "noise"), impact windows (s),
    heading source, and the ground-truth drift densities (None without ground truth)."""

    source: str
    noise: dict[str, Any]
    impact_windows: list[float]
    heading_source: str
    contacts_used: int
    contacts_detected: int
    truth_drift: dict[str, float] | None = None


@dataclass
class Calibration:
    """The combined fit (medians over runs).

    Attributes:
        calibrated_noise: (xy_per_sqrt_m, xy_per_sqrt_s, yaw_per_sqrt_m, yaw_per_sqrt_s) of the
            smoother's white residual noise.
        contact_distance_sigma, contact_normal_sigma: fitted contact sigmas (m, rad); the normal sigma
            is that of contacts without their own (bumper, truth), fitted only where runs had such contacts.
        contact_normal_gain: fitted ratio of the direction error to the IMU detector's direction sigma
            (``contact_normal_model="detector"``), fitted only where runs had contacts with their own sigma.
        impact_window: slip window for the profile (s): 1.5 x the 90th percentile of the windows
            seen, within [0.1, 0.5].
        heading_source: "wheels" or "gyro" (majority).
        odometry_noise: (xy_per_sqrt_m, xy_per_sqrt_s, yaw_per_sqrt_m, yaw_per_sqrt_s) of the
            odometry drift from ground truth (:func:`truth_drift`; None without ground truth in any run).
        runs: the per-run fits.
    """

    calibrated_noise: tuple[float, float, float, float]
    contact_distance_sigma: float
    contact_normal_sigma: float
    contact_normal_gain: float
    impact_window: float
    heading_source: str
    odometry_noise: tuple[float, float, float, float] | None
    runs: list[RunFit] = field(default_factory=list)


def _trimmed_nnls_density(s: np.ndarray, dof: int, dist: np.ndarray, dt: np.ndarray,
                          keep_p: float = 0.95, iters: int = 12) -> tuple[float, float, int]:
    """Fit ``s / dof ~ A * dist + B * dt`` with A, B >= 0 (variance densities m^2/m, m^2/s or rad^2 ...).

    ``s`` is each window's sum of squared errors over ``dof`` independent axes, so ``s / pred`` is
    chi^2(dof) where ``pred = A * dist + B * dt``. Iteratively reweighted non-negative least squares
    (weights 1/pred^2, the Gaussian/gamma quasi-likelihood), each round dropping windows with
    ``s / pred`` above the chi^2(dof) ``keep_p`` quantile (slips) and dividing the kept squared errors
    by the truncated chi^2 mean ``F_{dof+2}(c) / F_dof(c)`` so the trimming does not bias the fit low.
    Returns (A, B, windows kept).
    """
    from scipy.stats import chi2

    c = float(chi2.ppf(keep_p, dof))
    shrink = float(chi2.cdf(c, dof + 2) / chi2.cdf(c, dof))  # E[q | q <= c] / dof for q ~ chi^2(dof)
    X = np.column_stack([dist, dt])
    y = s / dof

    def nnls(Xk: np.ndarray, yk: np.ndarray, wk: np.ndarray) -> np.ndarray:
        sw = np.sqrt(wk)
        A, b = Xk * sw[:, None], yk * sw
        best, best_r = np.zeros(2), float(np.sum(b**2))
        cands = [np.linalg.lstsq(A, b, rcond=None)[0]]
        for j in range(2):  # one density at zero (the boundary of the non-negative set)
            den = float(A[:, j] @ A[:, j])
            if den > 0:
                x = np.zeros(2)
                x[j] = float(A[:, j] @ b) / den
                cands.append(x)
        for x in cands:
            if np.all(x >= 0):
                r = float(np.sum((A @ x - b) ** 2))
                if r < best_r:
                    best, best_r = x, r
        return best

    keep = np.ones(len(y), bool)
    coef = nnls(X, y, np.ones(len(y)))
    floor = 1e-6 * max(float(np.mean(y)), 1e-300)
    for _ in range(iters):
        pred = np.maximum(X @ coef, floor)
        keep = s / pred <= c
        if keep.sum() < 3:
            break
        new = nnls(X[keep], y[keep] / shrink, 1.0 / pred[keep] ** 2)
        if np.allclose(new, coef, rtol=1e-6, atol=0.0):
            coef = new
            break
        coef = new
    return float(coef[0]), float(coef[1]), int(keep.sum())


def truth_drift(run: Run, segment_s: float = 2.0, path_s: float = 0.25) -> dict[str, float] | None:
    """Odometry drift against ground truth, as ``OdometryNoise`` densities (the whole error).

    Odometry and ground-truth relative poses over consecutive ``segment_s`` windows; each window's
    position error (m, per axis, in the window's start frame) and heading error (rad), its distance
    travelled (ground-truth path length from chords every ``path_s`` s, m) and duration (s). The two
    densities of each axis group are fitted JOINTLY, so that their sum
    ``per_sqrt_m^2 * distance + per_sqrt_s^2 * time`` predicts the window's variance as
    ``OdometryNoise`` adds them: trimmed, reweighted non-negative least squares of the squared
    window errors on [distance, time] (:func:`_trimmed_nnls_density`; slips trimmed with the
    chi-square truncation correction). Scale errors are part of the error (the filters and the
    planner do not calibrate them). The per-time density is identified by windows in which the
    robot stands or turns in place; with few of them it is poorly determined. Per-distance
    densities are NaN with fewer than 5 moving windows (``combine`` takes NaN-aware medians).
    """
    gt = run.ground_truth
    if gt is None or len(gt) < 10:
        return None
    od = run.odom
    t0, t1 = max(od.t[0], gt.t[0]), min(od.t[-1], gt.t[-1])
    edges = np.arange(t0, t1, segment_s)
    if len(edges) < 6:
        return None

    def at(series_t: np.ndarray, pose: np.ndarray, t: np.ndarray) -> np.ndarray:
        out = np.stack([np.interp(t, series_t, pose[:, 0]), np.interp(t, series_t, pose[:, 1]),
                        np.interp(t, series_t, np.unwrap(pose[:, 2]))], 1)
        out[:, 2] = wrap_angle(out[:, 2])
        return out

    po = at(od.t, od.pose, edges)
    pg = at(gt.t, gt.pose, edges)
    zo = between(po[:-1], po[1:])
    zg = between(pg[:-1], pg[1:])
    e = zo - zg
    e[:, 2] = wrap_angle(e[:, 2])
    # distance travelled as the model counts it (sum of step lengths), not the window's chord
    sub = max(1, int(round(segment_s / path_s)))
    ts = np.linspace(edges[0], edges[-1], (len(edges) - 1) * sub + 1)
    ps = at(gt.t, gt.pose, ts)
    step = np.hypot(np.diff(ps[:, 0]), np.diff(ps[:, 1]))
    dist = step.reshape(len(edges) - 1, sub).sum(1)
    dt = np.diff(edges)
    a_xy, b_xy, k_xy = _trimmed_nnls_density(e[:, 0] ** 2 + e[:, 1] ** 2, 2, dist, dt)
    a_yaw, b_yaw, k_yaw = _trimmed_nnls_density(e[:, 2] ** 2, 1, dist, dt)
    if int(np.sum(dist > 0.05)) < 5:  # per-distance densities not identified without moving windows
        a_xy = a_yaw = float("nan")
    return {"xy_per_sqrt_m": float(np.sqrt(a_xy)), "xy_per_sqrt_s": float(np.sqrt(b_xy)),
            "yaw_per_sqrt_m": float(np.sqrt(a_yaw)), "yaw_per_sqrt_s": float(np.sqrt(b_yaw)),
            "segments": int(len(dt)), "segments_kept_xy": k_xy, "segments_kept_yaw": k_yaw}


def fit_run(run: Run, esdf: ESDF, config: SmootherConfig | None = None, contacts: Any = None) -> RunFit:
    """Fit one run (batch smoother with noise self-calibration; ground-truth drift when present)."""
    from graphbounce.smoother.localize import localize_run

    est = localize_run(run, esdf, "batch", config or SmootherConfig(), contacts=contacts, covariance=False)
    x = est.extras
    return RunFit(
        source=str(run.source), noise=dict(x["noise"]), impact_windows=[float(w["duration_s"]) for w in x["impact_windows"]],
        heading_source=str(x["heading_source"]), contacts_used=int(est.contacts_used), contacts_detected=int(est.contacts_detected),
        truth_drift=truth_drift(run),
    )


def combine(fits: list[RunFit]) -> Calibration:
    """Medians over runs (see :class:`Calibration`)."""
    def med(key: str, among: str | None = None) -> float:
        """Median of ``key`` over the runs whose count ``among`` is positive (all runs if none is)."""
        some = [f for f in fits if among is None or f.noise[among] > 0] or fits
        return float(np.median([f.noise[key] for f in some]))
    cal = (med("xy_per_sqrt_m"), med("xy_per_sqrt_s"), med("yaw_per_sqrt_m"), med("yaw_per_sqrt_s"))
    wins = [w for f in fits for w in f.impact_windows]
    window = float(np.clip(1.5 * np.percentile(wins, 90), 0.1, 0.5)) if wins else 0.4
    wheels = sum(f.heading_source == "wheels" for f in fits)
    heading = "wheels" if wheels * 2 > len(fits) else "gyro"
    truths = [f.truth_drift for f in fits if f.truth_drift is not None]
    odo = None
    if truths:
        odo = tuple(float(np.nanmedian([t[k] for t in truths])) for k in ("xy_per_sqrt_m", "xy_per_sqrt_s", "yaw_per_sqrt_m", "yaw_per_sqrt_s"))  # type: ignore[assignment]
    return Calibration(cal, med("contact_distance_sigma"), med("contact_normal_sigma", "contacts_fixed_normal_sigma"),
                       med("contact_normal_gain", "contacts_own_normal_sigma"), window, heading, odo, fits)
