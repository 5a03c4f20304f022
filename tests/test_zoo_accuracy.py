"""Accuracy fixes found on the robot zoo: impact windows that survive noisy high-rate odometry."""

from __future__ import annotations

import numpy as np

from graphbounce.smoother import correction
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.correction import OdometryCorrector


def _slip_stream(seed: int, rate_hz: float = 100.0, noise: float = 0.04, fast: float = 0.2, slow: float = 0.06,
                 t_fast: float = 0.08, t_slow: float = 0.28) -> tuple[np.ndarray, np.ndarray, float]:
    """Raw odometry poses (N, 3) of a robot pressed against a wall (force direction +x in base_link,
    heading 0) whose wheels report motion into it (-x): ``fast`` m/s until ``t_fast`` s, then a slow
    tail of ``slow`` m/s until ``t_slow`` s (the drive braking while the wheels slip, as the zoo's
    full-slip robots show it), then nothing; white velocity noise ``noise`` m/s per step.
    Returns stamps (s), poses and the slipped distance (m)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.arange(1, int(0.6 * rate_hz) + 1) * dt
    clean = np.where(t <= t_fast + 1e-9, -fast, np.where(t <= t_slow + 1e-9, -slow, 0.0))
    x = np.cumsum((clean + noise * rng.standard_normal(t.size)) * dt)
    return t, np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]), float(-np.sum(clean) * dt)


def _window(cfg: SmootherConfig, t: np.ndarray, pose: np.ndarray) -> tuple[float, float]:
    """Removed distance (m) and length (s) of the impact window opened at t = 0 on this stream."""
    oc = OdometryCorrector(cfg, fuse_gyro=False)
    oc.reset(0.0, np.zeros(3), np.zeros(3))
    oc.start_impact(0.0, np.array([1.0, 0.0]), 0.0)
    for ti, p in zip(t, pose):
        oc.correct(float(ti), p)
    oc.close_impact(float(t[-1]))
    t0, t1, removed = oc.windows[-1]
    return removed, t1 - t0


def test_noisy_100hz_slip_tail_is_removed(monkeypatch):
    """100 Hz odometry with 0.04 m/s of white velocity noise per step (an omni base with 3x noise):
    the slow tail of the slip is removed too, 0.85-1.1 of the slip on average over 20 seeds. The
    single-step rule (close on the first step under ``impact_slip_speed``) closes on a noisy step
    inside the tail and removes under 0.8 on average."""
    fr = [(_window(SmootherConfig(), *_slip_stream(s)[:2])[0] / _slip_stream(s)[2]) for s in range(20)]
    assert 0.85 < np.mean(fr) < 1.1, fr
    monkeypatch.setattr(correction, "IMPACT_CLOSE_STEPS", 1)
    single = [(_window(SmootherConfig(impact_close_span=0.0), *_slip_stream(s)[:2])[0] / _slip_stream(s)[2]) for s in range(20)]
    assert np.mean(single) < 0.8, single
    assert np.mean(fr) > np.mean(single) + 0.15


def test_window_closes_after_the_slip():
    """Once the wheels stop (quiet odometry) the window closes within the close span plus a few
    steps, so the motion after it (backing off) is trusted again; at 20 Hz and at 100 Hz."""
    for rate in (20.0, 100.0):
        t, pose, slip = _slip_stream(3, rate_hz=rate, noise=0.005, t_fast=0.1, t_slow=0.1)
        r, n = _window(SmootherConfig(), t, pose)
        assert abs(r - slip) < 0.2 * slip, (rate, r, slip)
        assert n <= 0.1 + max(SmootherConfig().impact_close_span, 3 / rate) + 1.5 / rate, (rate, n)
