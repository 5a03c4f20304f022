"""Noise self-calibration, impact windows, gyro fusion and contact rejection reasons of the smoother."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.geometry import between, compose, wrap_angle
from graphbounce.core.maps import load_map
from graphbounce.run import OdomSeries, Run
from graphbounce.sim.config import SimConfig
from graphbounce.sim.scenarios import run_scenario
from graphbounce.smoother.config import SmootherConfig
from graphbounce.core.heading import detect_heading_source
from graphbounce.smoother.localize import localize_run, truth_contacts
from graphbounce.smoother.online import OnlineSmoother
from graphbounce.smoother.variance import ScaledFactor, measure_odometry_noise, update_scales, vce_step

X = gtsam.symbol_shorthand.X


def _esdf(run: Run):
    return build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta.get("robot_radius", 0.2)))


def _rmse(est, run: Run) -> float:
    gt = run.ground_truth
    i = np.clip(np.searchsorted(run.odom.t, gt.t), 0, len(run.odom.t) - 1)
    return float(np.sqrt(np.mean(np.sum((est.pose[i, :2] - gt.pose[:, :2]) ** 2, 1))))


def _yaw_rmse(est, run: Run) -> float:
    gt = run.ground_truth
    i = np.clip(np.searchsorted(run.odom.t, gt.t), 0, len(run.odom.t) - 1)
    return float(np.sqrt(np.mean(wrap_angle(est.pose[i, 2] - gt.pose[:, 2]) ** 2)))


def test_vce_recovers_known_variance_scales():
    """A 2-D pose chain with a direct pose observation at every pose: the noise is drawn 3x (odometry)
    and 0.5x (observations) the model's; VCE (re-solved until stable) recovers both variance scales
    (9 and 0.25) within 25 %, and at the fixed point each component's residual equals its redundancy."""
    rng = np.random.default_rng(0)
    n = 300
    s_odo, s_obs = 0.01, 0.05  # model sigmas
    true_odo, true_obs = 3.0 * s_odo, 0.5 * s_obs
    truth = np.cumsum(np.column_stack([np.full(n, 0.3), np.zeros(n), np.full(n, 0.01)]), axis=0)
    scales = {"odo": 1.0, "obs": 1.0}
    z_odo = [between(truth[k - 1], truth[k]) + rng.normal(0, true_odo, 3) for k in range(1, n)]
    z_obs = [truth[k] + rng.normal(0, true_obs, 3) for k in range(n)]
    vals = gtsam.Values()
    for k in range(n):
        vals.insert(X(k), gtsam.Pose2(*truth[k]))
    for _ in range(8):
        g = gtsam.NonlinearFactorGraph()
        facs = []
        for k, z in enumerate(z_odo, start=1):
            facs.append(ScaledFactor(int(g.size()), ("odo",), (np.eye(3) * s_odo**2,)))
            g.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(*z), gtsam.noiseModel.Isotropic.Sigma(3, s_odo * np.sqrt(scales["odo"]))))
        for i, z in enumerate(z_obs):
            facs.append(ScaledFactor(int(g.size()), ("obs",), (np.eye(3) * s_obs**2,)))
            g.add(gtsam.PriorFactorPose2(X(i), gtsam.Pose2(*z), gtsam.noiseModel.Isotropic.Sigma(3, s_obs * np.sqrt(scales["obs"]))))
        vals = gtsam.LevenbergMarquardtOptimizer(g, vals).optimize()
        stats = vce_step(g, vals, facs, scales)
        scales = update_scales(stats, scales, prior_dof=0.0, bounds=(1e-3, 1e3))
    assert scales["odo"] == pytest.approx(9.0, rel=0.25)
    assert scales["obs"] == pytest.approx(0.25, rel=0.25)
    assert sum(st.redundancy for st in stats.values()) == pytest.approx(3 * (2 * n - 1) - 3 * n, rel=1e-6)  # rows - unknowns
    for st in stats.values():
        assert st.residual == pytest.approx(st.redundancy, rel=0.05)


@pytest.fixture(scope="module")
def runs_by_noise():
    """paper-localization (~108 s) seed 5 with the simulator's odometry noise x1 and x3."""
    return {f: run_scenario("paper-localization", 5, config=SimConfig().scaled_odometry_noise(f)) for f in (1.0, 3.0)}


def test_measured_white_noise_matches_the_simulator(runs_by_noise):
    """The odometry's own high-frequency content gives the simulator's white noise within 25 %."""
    base = SimConfig()
    for f, run in runs_by_noise.items():
        m = measure_odometry_noise(run.odom.t, run.odom.pose)
        assert m is not None
        assert m.vel_sigma == pytest.approx(f * base.odom_vel_noise, rel=0.25), f
        assert m.yaw_rate_sigma == pytest.approx(f * base.odom_yaw_rate_noise, rel=0.25), f
        assert m.xy_per_sqrt_s == pytest.approx(f * base.odom_vel_noise * np.sqrt(1.0 / base.odom_rate_hz), rel=0.25)


def test_localize_reports_fitted_noise_within_25_percent(runs_by_noise):
    """Batch self-calibration reports the white odometry noise (same units as the simulator's
    odom_vel_noise / odom_yaw_rate_noise) within 25 % at noise x1 and x3, starting from the same
    profile, and the x3 run's fitted translation sigma is 2.2-3.8x the x1 run's. With the gyro
    fused (the default decides it: the IMU gyro is cleaner) the heading noise reported is the
    gyro's, within 25 % of the simulated one; with the odometry heading kept it is the odometry's."""
    base = SimConfig()
    fitted = {}
    for f, run in runs_by_noise.items():
        esdf = _esdf(run)
        est = localize_run(run, esdf, "batch", SmootherConfig(), contacts=truth_contacts(run), covariance=False)
        nz = est.extras["noise"]
        assert nz["method"] == "vce"
        assert est.extras["heading_source"] == "wheels"
        assert nz["odom_vel_sigma"] == pytest.approx(f * base.odom_vel_noise, rel=0.25), (f, nz)
        assert nz["yaw_per_sqrt_s"] == pytest.approx(base.imu_gyro_noise / np.sqrt(base.imu_rate_hz), rel=0.25), (f, nz)
        assert 0.3 < nz["contact_distance_sigma"] / SmootherConfig().contact_distance_sigma < 3.0
        fitted[f] = nz["xy_per_sqrt_s"]
        odo = localize_run(run, esdf, "batch", SmootherConfig(heading_source="gyro"), contacts=truth_contacts(run), covariance=False)
        assert odo.extras["noise"]["odom_yaw_rate_sigma"] == pytest.approx(f * base.odom_yaw_rate_noise, rel=0.25), (f, odo.extras["noise"])
    assert 2.2 < fitted[3.0] / fitted[1.0] < 3.8


@pytest.mark.slow
@pytest.mark.parametrize("name", ["turtlebot3", "omni-large"])
def test_self_calibration_on_zoo_robots(name):
    """Two zoo robots unlike the default (30 Hz diff drive with a wheel heading and 1.5x noise;
    100 Hz omni drive with a wheel heading, 3x noise and 0.25 s of full-speed slip), bump tours
    of >= 100 s: the gyro is fused, the fitted white odometry velocity noise and the fused
    heading noise are within 25 % of the simulated ones, and batch is at most 0.3x dead reckoning."""
    from graphbounce.sim.robots import PROFILES
    from graphbounce.sim.scenarios import TourConfig

    robot = PROFILES[name]
    sim = robot.sim_config()
    run = run_scenario("bump-tour", 1, robot=robot, tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    assert run.duration >= 100.0
    est = localize_run(run, _esdf(run), "batch", SmootherConfig(), contacts=truth_contacts(run), covariance=False)
    nz = est.extras["noise"]
    assert est.extras["heading_source"] == "wheels"
    assert nz["odom_vel_sigma"] == pytest.approx(sim.odom_vel_noise, rel=0.25), nz
    assert nz["yaw_per_sqrt_s"] == pytest.approx(sim.imu_gyro_noise / np.sqrt(sim.imu_rate_hz), rel=0.25), nz
    from graphbounce.filters.dead_reckoning import localize_dead_reckoning

    dr = localize_dead_reckoning(run, _esdf(run))
    assert _rmse(est, run) < 0.3 * _rmse(dr, run), (_rmse(est, run), _rmse(dr, run))


def test_impact_windows_help_on_long_wheel_slip():
    """0.2 s of wheel slip at every impact: batch with impact windows is more accurate than without
    on three seeds (median RMSE at least 20 % lower), and the windows removed 1-6 cm per contact."""
    cfg = replace(SimConfig(), slip_time=0.2)
    on, off, removed = [], [], []
    for seed in (0, 1, 2):
        run = run_scenario("paper-localization", seed, config=cfg)
        esdf = _esdf(run)
        c = truth_contacts(run)
        e_on = localize_run(run, esdf, "batch", SmootherConfig(noise_fit=False), contacts=c, covariance=False)
        e_off = localize_run(run, esdf, "batch", SmootherConfig(noise_fit=False, impact_window=0.0), contacts=c, covariance=False)
        on.append(_rmse(e_on, run))
        off.append(_rmse(e_off, run))
        removed += [w["removed_m"] for w in e_on.extras["impact_windows"]]
        assert e_off.extras["impact_windows"] == []
    assert np.median(on) < 0.8 * np.median(off), (on, off)
    assert 0.01 < np.median(removed) < 0.06, removed


def _wheel_heading_run(run: Run, rng: np.random.Generator, yaw_rate_noise: float = 0.02, yaw_scale: float = 0.02) -> Run:
    """``run`` with its odometry heading replaced by a wheel heading: true yaw rate x (1 + scale)
    plus white noise (rad/s per odometry interval) while the robot moves, exactly zero while it
    stands; the odometry's body-frame translation steps are kept."""
    gt = run.ground_truth
    od = run.odom
    yaw_true = np.interp(od.t, gt.t, np.unwrap(gt.pose[:, 2]))
    xy_true = np.stack([np.interp(od.t, gt.t, gt.pose[:, i]) for i in (0, 1)], 1)
    steps = between(od.pose[:-1], od.pose[1:])
    dt = np.diff(od.t)
    moving = (np.hypot(*np.diff(xy_true, axis=0).T) > 1e-3 * dt) | (np.abs(np.diff(yaw_true)) > 1e-3 * dt)
    dyaw = np.diff(yaw_true) * (1.0 + yaw_scale) + moving * rng.normal(0.0, yaw_rate_noise, len(dt)) * dt
    steps[~moving, :2] = 0.0  # wheels that do not turn report no motion
    pose = [od.pose[0].copy()]
    for s_, d in zip(steps, dyaw):
        pose.append(compose(pose[-1], np.array([s_[0], s_[1], d])))
    pose = np.asarray(pose)
    pose[:, 2] = wrap_angle(pose[:, 2])
    twist = od.twist.copy()
    twist[1:, 2] = dyaw / dt
    return replace(run, odom=OdomSeries(od.t.copy(), pose, twist))


def _gyro_heading_run(run: Run) -> Run:
    """``run`` with its odometry heading replaced by the integral of the run's own IMU gyro (an
    on-board gyro-fused /odom); the odometry's body-frame translation steps are kept."""
    od = run.odom
    g = run.imu.gyro[:, 2]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(run.imu.t))])
    yaw = od.pose[0, 2] + np.interp(od.t, run.imu.t, cum) - np.interp(od.t[0], run.imu.t, cum)
    steps = between(od.pose[:-1], od.pose[1:])
    steps[:, 2] = np.diff(yaw)
    pose = [od.pose[0].copy()]
    for s_ in steps:
        pose.append(compose(pose[-1], s_))
    pose = np.asarray(pose)
    pose[:, 2] = wrap_angle(pose[:, 2])
    return replace(run, odom=OdomSeries(od.t.copy(), pose, od.twist.copy()))


def test_heading_source_detection():
    """An odometry heading that integrates the IMU's own gyro is "gyro" (fusing it again would count
    it twice); a wheel heading (zero at standstill) and the simulator's gyro-fused odometry, whose
    yaw white noise is several times the IMU gyro's, are "wheels" (the gyro replaces them), the
    latter by the white-noise test with both densities measured within 25 % of the simulated ones."""
    run = run_scenario("paper-localization", 0)
    assert detect_heading_source(_gyro_heading_run(run).odom, run.imu).source == "gyro"
    hs = detect_heading_source(run.odom, run.imu)
    assert (hs.source, hs.reason) == ("wheels", "noise")
    sim = SimConfig()
    odom_dt = float(np.median(np.diff(run.odom.t)))
    imu_dt = float(np.median(np.diff(run.imu.t)))
    assert hs.odom_density == pytest.approx(sim.odom_yaw_rate_noise * np.sqrt(odom_dt), rel=0.25)
    assert hs.gyro_white_density == pytest.approx(sim.imu_gyro_noise * np.sqrt(imu_dt), rel=0.25)
    assert detect_heading_source(_wheel_heading_run(run, np.random.default_rng(0)).odom, run.imu).source == "wheels"


def test_gyro_fusion_improves_wheel_heading():
    """A wheel-heading robot: detected as "wheels", and fusing the IMU yaw rate (bias in the
    calibration) cuts the heading RMSE by at least a third on two seeds."""
    for seed in (0, 1):
        run = run_scenario("paper-localization", seed)
        wr = _wheel_heading_run(run, np.random.default_rng(seed))
        assert detect_heading_source(wr.odom, wr.imu).source == "wheels"
        esdf = _esdf(run)
        c = truth_contacts(run)
        fused = localize_run(wr, esdf, "isam2", SmootherConfig(), contacts=c, covariance=False)
        plain = localize_run(wr, esdf, "isam2", SmootherConfig(heading_source="gyro"), contacts=c, covariance=False)
        assert fused.extras["heading_source"] == "wheels"
        assert _yaw_rmse(fused, wr) < 0.67 * _yaw_rmse(plain, wr), (seed, _yaw_rmse(fused, wr), _yaw_rmse(plain, wr))


def test_every_rejected_contact_has_a_reason(room_esdf=None):
    """Contacts before odometry, with a zero direction, or without an approach toward the surface
    are rejected with their reason; detected = used + rejected."""
    occ_run = run_scenario("paper-localization", 0)
    esdf = _esdf(occ_run)
    od = occ_run.odom
    sm = OnlineSmoother(esdf, occ_run.initial_pose, occ_run.initial_cov, SmootherConfig(), mode="isam2")
    sm.add_contact(od.t[0] - 1.0, np.array([1.0, 0.0]))
    for i in range(200):
        sm.add_odometry(od.t[i], od.pose[i], od.twist[i])
    sm.add_contact(od.t[199], np.array([0.0, 0.0]))
    v = od.twist[199, :2]
    away = v / max(np.linalg.norm(v), 1e-9) if np.linalg.norm(v) > 0.05 else np.array([1.0, 0.0])
    sm.add_contact(od.t[199], away)  # force along the motion: the robot moved away from that surface
    reasons = [r.reason for r in sm.contacts_rejected]
    assert reasons[:2] == ["before_odometry", "bad_direction"]
    if np.linalg.norm(v) > 0.05:
        assert reasons[2] == "no_approach"
    assert sm.contacts_detected == len(sm.contacts) + len(sm.contacts_rejected)


@pytest.mark.parametrize("length", [0.02, 0.05, 0.08])
def test_pulse_end_from_the_imu(length):
    """A half-sine impact pulse of known length in a noisy 400 Hz IMU, stamped at its onset: the
    estimated end (where the robot rests on the surface) is within 6 ms of the true end."""
    from graphbounce.run import ImuSeries
    from graphbounce.smoother.timing import pulse_end_times

    rng = np.random.default_rng(1)
    t = np.arange(0.0, 2.0, 1.0 / 400)
    acc = np.zeros((len(t), 3))
    acc[:, :2] = rng.normal(0.0, 0.3, (len(t), 2))
    acc[:, 2] = 9.81
    f = np.array([0.6, -0.8])
    onset = 1.0013
    inside = (t >= onset) & (t <= onset + length)
    peak = 0.5 * np.pi * 0.3 / length
    acc[inside, :2] += np.outer(peak * np.sin(np.pi * (t[inside] - onset) / length), f)
    imu = ImuSeries(t, acc, np.zeros((len(t), 3)))
    end = pulse_end_times(imu, np.array([onset + 0.004]), f[None, :])
    assert abs(end[0] - (onset + length)) < 0.006, (end[0], onset + length)


def test_calibrate_command_writes_a_profile_that_params_reads(tmp_path):
    """``graphbounce calibrate`` on a simulated omni-large bag (wheel heading, full-speed slip, 3x
    white odometry noise): the written profile loads with --params and holds the heading source, a
    slip window of 0.8-2x the simulated one, the white noise within 25 % of the simulator's and a
    ground-truth drift."""
    from graphbounce.cli import main
    from graphbounce.params import load_profile
    from graphbounce.sim.robots import PROFILES

    bag = tmp_path / "run"
    assert main(["simulate", "--robot", "omni-large", "--seed", "1", "--out", str(bag)]) == 0
    out = tmp_path / "fitted.yaml"
    import json

    meta = json.loads((bag / "meta.json").read_text())
    assert main(["calibrate", str(bag), "--map", meta["map"], "--params", "omni-large", "--out", str(out)]) == 0
    prof = load_profile(out)
    sm = prof.smoother
    rob = PROFILES["omni-large"]
    assert sm.heading_source == "wheels"
    assert 0.8 * rob.slip_window <= sm.impact_window <= 2.0 * rob.slip_window, (sm.impact_window, rob.slip_window)
    true_xy = rob.odom_noise_scale * SimConfig().odom_vel_noise * np.sqrt(1.0 / rob.odom_rate_hz)
    assert sm.calibrated_noise.xy_per_sqrt_s == pytest.approx(true_xy, rel=0.25)
    assert prof.odometry_noise != load_profile("omni-large").odometry_noise  # drift fitted from ground truth
    # IMU contacts under contact_normal_model="detector": the fit rescales the gain on the detector's
    # sigma; the fixed sigma (for contacts without one) had no contact in the fit and is kept
    given = load_profile("omni-large").smoother
    assert sm.contact_normal_model == "detector"
    assert sm.contact_normal_sigma == given.contact_normal_sigma
    assert sm.contact_normal_gain != given.contact_normal_gain


def test_noise_report_and_combine_rescale_the_normal_sigma_the_contacts_used():
    """The contact_n variance scale (4: sigma x 2) rescales ``contact_normal_gain`` when the contacts
    had the detector's sigma, ``contact_normal_sigma`` when they had none; ``combine`` takes each
    from the runs that had contacts of its kind."""
    from graphbounce.smoother.batch import noise_report
    from graphbounce.smoother.calibrate import RunFit, combine

    cfg = SmootherConfig()
    sc = {"odom_t": 1.0, "odom_y": 1.0, "contact_d": 1.0, "contact_n": 4.0}
    imu = noise_report(cfg, sc, own_sigma=5, fixed_sigma=0)
    assert imu["contact_normal_gain"] == pytest.approx(2 * cfg.contact_normal_gain, rel=1e-12)
    assert imu["contact_normal_sigma"] == cfg.contact_normal_sigma
    bump = noise_report(cfg, {**sc, "contact_n": 0.25}, own_sigma=0, fixed_sigma=3)
    assert bump["contact_normal_sigma"] == pytest.approx(0.5 * cfg.contact_normal_sigma, rel=1e-12)
    assert bump["contact_normal_gain"] == cfg.contact_normal_gain
    fits = [RunFit("a", imu, [], "wheels", 5, 5), RunFit("b", bump, [], "wheels", 3, 3)]
    cal = combine(fits)
    assert cal.contact_normal_gain == pytest.approx(2 * cfg.contact_normal_gain, rel=1e-12)
    assert cal.contact_normal_sigma == pytest.approx(0.5 * cfg.contact_normal_sigma, rel=1e-12)
