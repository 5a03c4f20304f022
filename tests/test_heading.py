"""Heading information for the smoother: the detector's direction sigma, its use in the contact
factors, and the gyro bias measured at standstill."""

from __future__ import annotations

import math

import numpy as np

from graphbounce.detection import DetectionConfig, detect_events
from graphbounce.run import ImuSeries, OdomSeries
from graphbounce.smoother.config import SmootherConfig
from graphbounce.core.heading import standstill_gyro_bias


def _pulses(rng: np.random.Generator, peaks: np.ndarray, sigma_a: float, rate: float = 400.0, stop: float = 0.04,
            spacing: float = 1.5, perp: float = 0.0) -> tuple[ImuSeries, np.ndarray, np.ndarray]:
    """An IMU series with half-sine pulses of the given peaks (m/s^2) in random directions, white
    noise ``sigma_a`` (m/s^2) on x and y and, during each pulse, a constant acceleration
    perpendicular to it drawn with rms ``perp`` (m/s^2; not the wall's: the drive turning);
    returns (imu, onset times, true directions (K, 2))."""
    n = int((len(peaks) + 1) * spacing * rate)
    t = np.arange(n) / rate
    acc = np.zeros((n, 3))
    acc[:, 2] = 9.81
    ang = rng.uniform(-math.pi, math.pi, len(peaks))
    t_on = (np.arange(len(peaks)) + 1) * spacing
    for k, (t0, a, p) in enumerate(zip(t_on, ang, peaks)):
        sel = (t >= t0) & (t < t0 + stop)
        shape = p * np.sin(math.pi * (t[sel] - t0) / stop)
        acc[sel, 0] += shape * math.cos(a)
        acc[sel, 1] += shape * math.sin(a)
        if perp > 0:
            q = rng.normal(0.0, perp)
            acc[sel, 0] += -q * math.sin(a)
            acc[sel, 1] += q * math.cos(a)
    acc[:, :2] += rng.normal(0.0, sigma_a, (n, 2))
    return ImuSeries(t=t, acc=acc, gyro=np.zeros((n, 3))), t_on, np.column_stack([np.cos(ang), np.sin(ang)])


def _errors(events, t_on: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(angle error rad, predicted sigma rad, index of the true pulse) of each event matched within 0.1 s."""
    err, sig, idx = [], [], []
    for ev in events:
        j = int(np.argmin(np.abs(t_on - ev.t)))
        if abs(t_on[j] - ev.t) > 0.1:
            continue
        d = dirs[j]
        err.append(math.atan2(d[0] * ev.direction[1] - d[1] * ev.direction[0], d @ ev.direction))
        sig.append(ev.direction_sigma)
        idx.append(j)
    return np.asarray(err), np.asarray(sig), np.asarray(idx)


def test_direction_sigma_recovers_known_direction_noise():
    """Pulses of two strengths (4 and 12 m/s^2 peak) under 0.35 m/s^2 white noise at 400 Hz: in each
    group the rms direction error equals the rms of the detector's predicted sigma within 25 %, and
    the weak pulses' sigma is ~3x the strong ones' (a constant sigma, or one without the lobe's
    sample count or the measured noise, misses one of the groups)."""
    rng = np.random.default_rng(3)
    peaks = np.tile([4.0, 12.0], 150)
    imu, t_on, dirs = _pulses(rng, peaks, 0.35)
    events, _ = detect_events(imu, DetectionConfig(direction_accel=0.0))  # white noise only
    err, sig, idx = _errors(events, t_on, dirs)
    assert len(err) >= 280  # nearly every pulse detected and matched
    assert np.all(np.isfinite(sig)) and np.all(sig > 0)
    ratios = {}
    for p in (4.0, 12.0):
        m = peaks[idx] == p
        ratios[p] = float(np.sqrt(np.mean(err[m] ** 2)) / np.sqrt(np.mean(sig[m] ** 2)))
        assert 0.75 <= ratios[p] <= 1.25, (p, ratios[p])
    weak, strong = np.median(sig[peaks[idx] == 4.0]), np.median(sig[peaks[idx] == 12.0])
    assert 2.4 < weak / strong < 3.6
    # the white-noise prediction itself: sigma_a sqrt(n) / |S| with |S| ~ n * mean lobe force
    assert 0.2 * math.pi / 180 < strong < 1.5 * math.pi / 180
    # the default adds direction_accel over the lobe's mean force F = |S| / n = impulse / (n dt)
    ev_def, _ = detect_events(imu)
    by_t = {round(e.t, 6): e for e in events}
    for e in ev_def[:20]:
        w = by_t[round(e.t, 6)]
        f_mean = e.impulse / (e.lobe_samples / 400.0)
        assert abs(math.sqrt(e.direction_sigma**2 - w.direction_sigma**2) - 0.2 / f_mean) < 1e-9


def test_contact_normal_sigma_model():
    """The smoother's normal sigma of a contact follows the detector's sigma (gain, floor) and falls
    back to the fixed sigma without one or with the model off."""
    c = SmootherConfig()
    assert abs(c.contact_normal_sigma_of(0.02) - math.hypot(c.contact_normal_gain * 0.02, c.contact_normal_floor)) < 1e-12
    assert abs(c.contact_normal_sigma_of(1e-6) - c.contact_normal_floor) < 1e-6
    assert c.contact_normal_sigma_of(None) is None and c.contact_normal_sigma_of(float("nan")) is None
    assert SmootherConfig(contact_normal_model="fixed").contact_normal_sigma_of(0.02) is None


def _standstill_run(rng: np.random.Generator, bias: float, odom_noise: float, spin: float = 0.0,
                    spin_stops: tuple[int, ...] = (0, 1, 2, 3)) -> tuple[OdomSeries, ImuSeries]:
    """Drive 5 s / stand 2 s, four times (odometry 50 Hz with white noise, gyro 200 Hz with ``bias``
    and 0.003 rad/s white noise); while "standing" the robot turns in place at ``spin`` (rad/s)
    during the stops numbered in ``spin_stops``."""
    t = np.arange(0, 28.0, 0.02)
    moving = (t % 7.0) < 5.0
    v = np.where(moving, 0.3, 0.0)
    spinning = np.isin((t // 7.0).astype(int), spin_stops)
    w = np.where(moving, 0.2 * np.sin(t), np.where(spinning, spin, 0.0))
    vn = v + rng.normal(0, odom_noise, len(t))
    wn = w + rng.normal(0, odom_noise, len(t))
    yaw_o = np.cumsum(wn) * 0.02
    pose = np.column_stack([np.cumsum(vn * np.cos(yaw_o)) * 0.02, np.cumsum(vn * np.sin(yaw_o)) * 0.02, yaw_o])
    odom = OdomSeries(t=t, pose=pose, twist=np.column_stack([vn, np.zeros(len(t)), wn]))
    ti = np.arange(0, 28.0, 0.005)
    g = np.zeros((len(ti), 3))
    g[:, 2] = np.interp(ti, t, w) + bias + rng.normal(0, 0.003, len(ti))
    return odom, ImuSeries(t=ti, acc=np.zeros((len(ti), 3)), gyro=g)


def test_standstill_gyro_bias():
    """Four 2 s standstills with a 0.003 rad/s bias. Exact wheel odometry: the bias to the gyro's
    white-noise sigma (0.003 rad/s / sqrt(samples)), which is the sigma with the floor off, over
    the intervals trimmed by 0.1 s at both ends. Noisy odometry (0.01 per step): the odometry's
    yaw-rate noise does not enter the estimate (it is not subtracted): over 40 runs the errors' rms
    stays within 1.6 gyro white sigmas (subtracting it gave ~6) and the sigma covers it. A slow turn
    in place (0.004 rad/s, under the still_odom_rate) during one of the four stops rejects it
    (counting it as bias gives ~0.004). A gyro-fused odometry heading is recognised and the gyro mean
    is the bias; its drift at rest (this bias, or its own gyro's) is common to every stop, so no stop
    is rejected for it whether the odometry is taken to share the bias or not. A run that never
    stops gives None."""
    rng = np.random.default_rng(1)
    odom, imu = _standstill_run(rng, 0.003, 0.0)
    sb = standstill_gyro_bias(odom, imu, floor=1e-9)
    assert sb is not None and 6.0 < sb.seconds < 4 * (2.0 - 0.2) + 0.1, sb  # trimmed
    white = 0.003 / math.sqrt(sb.samples)
    assert sb.sigma > 0.9 * white and sb.sigma < 2.5 * white, (sb.sigma, white)  # the robust scale, or the spread if larger
    assert abs(sb.bias - 0.003) < 4 * white
    assert standstill_gyro_bias(odom, imu).sigma == 5e-4  # the default floor
    err, sig = [], []
    for seed in range(40):
        sb = standstill_gyro_bias(*_standstill_run(np.random.default_rng(100 + seed), 0.003, 0.01), floor=1e-9)
        assert sb is not None and not sb.odometry_shares_bias
        err.append(sb.bias - 0.003)
        sig.append(sb.sigma)
    rms = float(np.sqrt(np.mean(np.square(err))))
    assert rms < 1.6 * white and rms < float(np.sqrt(np.mean(np.square(sig)))) * 1.2, (rms, white, np.mean(sig))
    for seed in range(3):
        sb = standstill_gyro_bias(*_standstill_run(np.random.default_rng(200 + seed), 0.003, 0.005, spin=0.004, spin_stops=(2,)))
        assert sb is not None and 3.0 < sb.seconds < 6.0, sb  # the spinning stop rejected (a quiet one may go with it at 3 sigma)
        assert abs(sb.bias - 0.003) < 3e-4, sb
    # a gyro-fused odometry heading (integrating the IMU's own biased gyro) turns with the bias:
    # it is recognised and the gyro mean is the bias
    fo, fi = _standstill_run(np.random.default_rng(7), 0.003, 0.005)
    yaw_f = np.interp(fo.t, fi.t, np.concatenate([[0.0], np.cumsum(0.5 * (fi.gyro[1:, 2] + fi.gyro[:-1, 2]) * np.diff(fi.t))]))
    fused = OdomSeries(t=fo.t, pose=np.column_stack([fo.pose[:, :2], yaw_f]), twist=fo.twist)
    sb = standstill_gyro_bias(fused, fi)
    assert sb is not None and sb.odometry_shares_bias and abs(sb.bias - 0.003) < 3e-4, sb
    assert not standstill_gyro_bias(odom, imu).odometry_shares_bias
    assert abs(standstill_gyro_bias(fused, fi, shares_bias=False).bias - 0.003) < 3e-4  # its drift at rest is common to every stop
    # a gyro-fused odometry with a gyro of its own (bias 0.001, its own noise): whatever the shared
    # flag says, the estimate is the IMU gyro's mean at rest
    w2 = np.interp(fo.t, fi.t, fi.gyro[:, 2]) - 0.003 + 0.001 + np.random.default_rng(8).normal(0, 0.002, len(fo.t))
    own = OdomSeries(t=fo.t, pose=np.column_stack([fo.pose[:, :2], np.cumsum(w2) * 0.02]), twist=fo.twist)
    for shared in (True, False):
        sb = standstill_gyro_bias(own, fi, shares_bias=shared)
        assert sb is not None and sb.seconds > 6.0 and abs(sb.bias - 0.003) < 3e-4, (shared, sb)
    moving = OdomSeries(t=odom.t, pose=odom.pose + np.column_stack([0.3 * odom.t, 0 * odom.t, 0 * odom.t]), twist=odom.twist)
    assert standstill_gyro_bias(moving, imu) is None


def test_per_contact_direction_sigma_beats_one_sigma_for_all():
    """Default robot, paper room, a bump tour whose contact directions are the true ones rotated by
    noise of a known per-contact sigma (alternately 0.2 and 6 deg, passed as the contacts'
    ``direction_sigma``): weighting each normal factor by its own sigma ("detector") gives a
    heading and position error well below one sigma for all ("fixed"), which lets the 6-deg
    normals rotate the trajectory."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.run import Contacts
    from graphbounce.sim.robots import PROFILES
    from graphbounce.sim.scenarios import TourConfig, run_scenario
    from graphbounce.smoother.localize import localize_run, truth_contacts

    run = run_scenario("bump-tour", 2, robot=PROFILES["default"], tour=TourConfig(bumps=8, close_passes=0, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    tc = truth_contacts(run)
    rng = np.random.default_rng(5)
    sig = np.where(np.arange(len(tc)) % 2 == 0, np.radians(0.2), np.radians(6.0))
    a = rng.normal(0.0, sig)
    d = np.column_stack([np.cos(a) * tc.direction[:, 0] - np.sin(a) * tc.direction[:, 1],
                         np.sin(a) * tc.direction[:, 0] + np.cos(a) * tc.direction[:, 1]])
    noisy = Contacts(tc.t, d, tc.magnitude, "imu", sig)
    out = {}
    for model in ("fixed", "detector"):
        est = localize_run(run, esdf, "batch", SmootherConfig(contact_normal_model=model), noisy, covariance=False)
        ev = evaluate_estimate(est, run.ground_truth)
        out[model] = (ev.stats["rmse"], ev.heading["rmse"])
    assert out["detector"][1] < 0.8 * out["fixed"][1], out
    assert out["detector"][0] < 0.7 * out["fixed"][0], out


def _at_wall(cfg: SmootherConfig, yaw_sd: float = 0.02):
    """An online smoother driven +x from x = 6.5 to the synthetic room's right wall (contact at x = 7.7),
    standing there; returns (smoother, contact stamp s)."""
    from graphbounce.smoother.online import OnlineSmoother
    from graphbounce.testing.bumps import synthetic_esdf

    sm = OnlineSmoother(synthetic_esdf(), np.array([6.5, 3.0, 0.0]), np.diag([0.05**2, 0.05**2, yaw_sd**2]), cfg)
    xs = np.linspace(6.5, 7.7, 61)
    for i, x in enumerate(xs):
        sm.add_odometry(10.0 + 0.05 * i, np.array([x - 6.5, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]))
    t_c = 10.0 + 0.05 * 60
    for j in range(1, 5):
        sm.add_odometry(t_c + 0.02 * j, np.array([1.2, 0.0, 0.0]), np.zeros(3))
    return sm, t_c


def test_contact_gate_and_hypotheses_take_the_contacts_own_normal_sigma():
    """The same contact (direction 0.08 rad off the wall's normal) with a strong pulse's sigma (the
    floor) and a weak one's (0.05 rad from the detector): the hypothesis cost the gate compares is
    the chi^2 of the contact's own normal sigma, so the precise contact pays far more for the same
    misfit (with one fixed gate sigma both costs would be equal)."""
    cfg = SmootherConfig(calibration=False, free_space="none", keyframe_dt=10.0, keyframe_distance=10.0,
                         contact_gate=float("inf"), gate_widen=1.0, noise_adapt=False)
    a = 0.08
    f = np.array([-math.cos(a), math.sin(a)])
    cost = {}
    for ds in (1e-5, 0.05):
        sm, t_c = _at_wall(cfg, yaw_sd=0.008)
        sm.add_contact(t_c, f, direction_sigma=ds)
        rec = sm.contacts[-1]
        assert rec.normal_sigma == cfg.contact_normal_sigma_of(ds)
        cost[ds] = rec.hypotheses[0].cost
    sn_small, sn_large = cfg.contact_normal_sigma_of(1e-5), cfg.contact_normal_sigma_of(0.05)
    assert sn_large / sn_small > 10
    # the heading prior (0.008 rad) absorbs little of the 0.08 rad misfit: the precise contact's
    # cost is many times the weak one's, and the weak one's is small
    assert cost[1e-5] > 8 * cost[0.05], cost
    assert cost[0.05] < 10.0, cost


def test_two_contacts_on_one_keyframe_keep_their_own_normal_sigma():
    """A contact makes a keyframe; a second one reported late attaches to the same keyframe with a
    different detector sigma. Each record keeps its own sigma, and a rebuild of the whole graph gives
    each contact-normal factor its own contact's sigma (not the last one's)."""
    from graphbounce.smoother.graph import C, X  # noqa: F401

    # face sharing off: both contacts are on one face, where the second would take the face's joint
    # share (tests/test_face_contacts.py); here each record's own sigma is the subject
    cfg = SmootherConfig(calibration=False, free_space="none", keyframe_dt=10.0, keyframe_distance=10.0, noise_adapt=False,
                         face_shared_normal=False)
    sm, t_c = _at_wall(cfg)
    f = np.array([-1.0, 0.0])
    k1 = sm.add_contact(t_c, f, direction_sigma=0.004)
    k2 = sm.add_contact(t_c - 0.01, np.array([-math.cos(0.05), math.sin(0.05)]), direction_sigma=0.06)
    assert k1 == k2 >= 0 and len(sm.contacts) == 2
    s1, s2 = (c.normal_sigma for c in sm.contacts)
    assert s1 == cfg.contact_normal_sigma_of(0.004) and s2 == cfg.contact_normal_sigma_of(0.06) and s2 > 3 * s1
    kg = sm.keyframe_graph
    tags: list = []
    g = kg.build(kg.default_scales(), [True, True], None, native=True, tags=tags)
    vals = sm.estimate_values()
    normal = [t for t in tags if t.kind == "contact_n"]
    assert [t.item for t in normal] == [0, 1]
    for t, rec, other in zip(normal, sm.contacts, (s2, s1)):
        e = g.at(t.index).error(vals)
        own = kg.contact_factors(rec.k, rec.direction, normal_sigma=rec.normal_sigma)[1].error(vals)
        wrong = kg.contact_factors(rec.k, rec.direction, normal_sigma=other)[1].error(vals)
        assert abs(e - own) <= 1e-12 * max(1.0, own) and abs(own - wrong) > 1e-3 * max(own, wrong), (e, own, wrong)


def test_contacts_select_and_shift_keep_the_direction_sigma():
    """Selecting (mask or order) and shifting contacts keeps each contact's direction sigma with it,
    as the global hand-off and the run splicer use them."""
    from graphbounce.globalloc.splice import _cut_contacts
    from graphbounce.run import Contacts

    c = Contacts(np.array([3.0, 1.0, 2.0]), np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]), np.array([5.0, 6.0, 7.0]), "imu",
                 np.array([0.01, 0.02, 0.03]))
    order = np.argsort(c.t)
    s = c.select(order)
    np.testing.assert_array_equal(s.t, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(s.direction_sigma, [0.02, 0.03, 0.01])
    np.testing.assert_array_equal(s.direction[:, 1], [1.0, 0.0, 0.0])
    m = c.select(c.t > 1.5)
    np.testing.assert_array_equal(m.direction_sigma, [0.01, 0.03])
    np.testing.assert_array_equal(m.magnitude, [5.0, 7.0])
    cut = _cut_contacts(c, 1.5, 2.5, 10.0)
    assert cut is not None and cut.source == "imu"
    np.testing.assert_array_equal(cut.t, [12.0])
    np.testing.assert_array_equal(cut.direction_sigma, [0.03])
    assert c.select(np.zeros(3, bool)).direction_sigma.shape == (0,)
    assert Contacts.empty().select(np.zeros(0, int)).direction_sigma is None


def test_direction_sigma_before_the_first_noise_block():
    """A pulse 0.2 s into the stream, before any noise block has closed: its direction sigma is
    finite; with ``initial_noise`` 0 it is the ``direction_accel`` part alone (direction_accel / F,
    F = impulse / lobe duration), and with an ``initial_noise`` its white part is that noise
    times sqrt(n) / |S| (|S| = n F)."""
    rng = np.random.default_rng(2)
    imu, t_on, _ = _pulses(rng, np.array([8.0]), 0.05, spacing=0.2)
    assert t_on[0] < DetectionConfig().noise_block
    for init in (0.0, 0.3):
        ev, _ = detect_events(imu, DetectionConfig(initial_noise=init))
        assert len(ev) == 1 and math.isfinite(ev[0].direction_sigma)
        e = ev[0]
        f_mean = e.impulse / (e.lobe_samples / 400.0)
        white = init * math.sqrt(e.lobe_samples) / (e.lobe_samples * f_mean)
        expected = math.hypot(white, DetectionConfig().direction_accel / f_mean)
        assert abs(e.direction_sigma - expected) < 1e-9 * expected, (init, e.direction_sigma, expected)


def test_direction_accel_predicts_a_perpendicular_disturbance():
    """Pulses (8 m/s^2 peak) under little white noise with a constant perpendicular acceleration of
    0.3 m/s^2 rms during each: with ``direction_accel`` 0.3 (its perpendicular rms) the predicted
    sigma's rms matches the direction errors' rms within 25 %; without the term the prediction
    is several times too small."""
    rng = np.random.default_rng(4)
    peaks = np.full(200, 8.0)
    imu, t_on, dirs = _pulses(rng, peaks, 0.02, perp=0.3)
    ratio = {}
    for da in (0.3, 0.0):
        events, _ = detect_events(imu, DetectionConfig(direction_accel=da))
        err, sig, _ = _errors(events, t_on, dirs)
        assert len(err) >= 190
        ratio[da] = float(np.sqrt(np.mean(err**2)) / np.sqrt(np.mean(sig**2)))
    assert 0.75 <= ratio[0.3] <= 1.25, ratio
    assert ratio[0.0] > 3.0, ratio
