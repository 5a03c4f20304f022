"""Filter baselines: dead reckoning, Collision-EKF (Eq. 5-7), Collision-PF (Eq. 1-4), resampling."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.geometry import compose
from graphbounce.core.maps import from_array
from graphbounce.errors import ConfigError
from graphbounce.filters.common import contact_steps, dead_reckoned_poses
from graphbounce.filters.dead_reckoning import localize_dead_reckoning
from graphbounce.filters.ekf import EKFConfig, localize_ekf
from graphbounce.filters.pf import PFConfig, _init_particles, localize_pf
from graphbounce.filters.resampling import (
    effective_sample_size,
    multinomial_resample,
    residual_resample,
    stratified_resample,
    systematic_resample,
)
from graphbounce.testing.room import default_world, synthetic_contacts
from graphbounce.run import Contacts, ImuSeries, OdomSeries, PoseSeries, Run

T0 = 1.7e9
PAPER_EKF = EKFConfig(state="position", collisionless=True, sigma_free=0.01, slip_window=0.0, noise_calibration="profile")  # the paper's Collision-EKF


def _wall_world():
    """A 10 x 4 m room (0.1 m walls, 0.05 m cells); robot radius 0.2 -> the east contact surface is x = 9.7."""
    occ = np.zeros((80, 200), dtype=bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    return build_esdf(from_array(occ, 0.05), robot_radius=0.2)


def _wall_run(x_contact: float = 9.7, scale: float = 1.04, drift_y: float = 0.15, odom_origin=(3.0, -2.0, 0.7)) -> tuple[Run, int]:
    """Drive east along y = 2 from x = 1 at 0.3 m/s until the wall; odometry over-reads distance by
    ``scale`` and drifts ``drift_y`` sideways (a slightly wrong heading). Contact at the last step."""
    rate = 50.0
    n = int(round((x_contact - 1.0) / 0.3 * rate)) + 1
    t = T0 + np.arange(n) / rate
    s = np.linspace(0.0, x_contact - 1.0, n)
    gt = np.column_stack([1.0 + s, np.full(n, 2.0), np.zeros(n)])
    # odometry in the map frame, then expressed in an arbitrary odom frame
    dr_map = np.column_stack([1.0 + scale * s, 2.0 + drift_y * s / s[-1], np.zeros(n)])
    dr_map[:, 2] = np.arctan2(np.gradient(dr_map[:, 1]), np.gradient(dr_map[:, 0]))
    dr_map[0, 2] = 0.0
    odom_T_map = compose(np.asarray(odom_origin), np.array([-1.0, -2.0, 0.0]))
    odom = compose(np.broadcast_to(odom_T_map, dr_map.shape), dr_map)
    contacts = Contacts(t=np.array([t[-1]]), direction=np.array([[-1.0, 0.0]]), magnitude=np.array([20.0]), source="truth")
    run = Run(
        odom=OdomSeries(t=t, pose=odom, twist=np.zeros((n, 3))),
        imu=ImuSeries(t=np.zeros(0), acc=np.zeros((0, 3)), gyro=np.zeros((0, 3))),
        initial_pose=np.array([1.0, 2.0, 0.0]),
        initial_cov=np.diag([0.05**2, 0.05**2, 0.01**2]),
        ground_truth=PoseSeries(t=t, pose=gt),
        bumper=contacts,
    )
    return run, n - 1


def test_dead_reckoning_composes_from_initial_pose() -> None:
    run, _ = _wall_run(scale=1.0, drift_y=0.0)
    est = localize_dead_reckoning(run)
    np.testing.assert_allclose(est.pose, run.ground_truth.pose, atol=1e-9)
    assert est.cov is not None and est.cov[-1, 0, 0] > est.cov[0, 0, 0]


def test_ekf_wall_corrects_normal_not_tangential() -> None:
    esdf = _wall_world()
    run, k = _wall_run(x_contact=9.7, scale=0.97, drift_y=0.15)  # odometry stops short of the wall
    dr = dead_reckoned_poses(run, run.initial_pose)
    est = localize_ekf(run, esdf, replace(PAPER_EKF, collisionless=False))
    assert est.contacts_used == 1
    # before the update: normal error 0.97*8.7 - 8.7 = -0.26 m, tangential 0.15 m
    assert dr[k, 0] - 9.7 == pytest.approx(-0.261, abs=1e-3)
    # after: the normal (x) component is on the wall, the tangential (y) one is untouched
    assert abs(est.pose[k, 0] - 9.7) < 0.02
    assert est.pose[k, 1] - dr[k, 1] == pytest.approx(0.0, abs=1e-6)
    assert abs(est.pose[k, 1] - 2.0) == pytest.approx(0.15, abs=1e-6)
    # covariance shrinks along the normal only
    p_before = est.cov[k - 1]
    p_after = est.cov[k]
    assert p_after[0, 0] < 0.1 * p_before[0, 0]
    assert p_after[1, 1] == pytest.approx(p_before[1, 1], rel=0.05)
    # without contacts (and no collisionless update) the EKF is dead reckoning
    est0 = localize_ekf(run, esdf, replace(PAPER_EKF, collisionless=False), contacts=Contacts.empty())
    np.testing.assert_allclose(est0.pose, dr, atol=1e-9)


def test_pose_ekf_contact_direction_corrects_the_heading() -> None:
    """Pose state: the force direction (-1, 0) against the wall's normal (-1, 0) says the heading is 0;
    the dead-reckoned heading drifted to atan(0.15 / (0.97 * 8.7)) = 0.0178 rad."""
    esdf = _wall_world()
    # the profile's noise: the noise-free synthetic odometry would calibrate it to ~0
    run, k = _wall_run(x_contact=9.7, scale=0.97, drift_y=0.15)
    dr = dead_reckoned_poses(run, run.initial_pose)
    assert dr[k, 2] == pytest.approx(0.0178, abs=2e-4)
    est = localize_ekf(run, esdf, EKFConfig(noise_calibration="profile", collisionless=False))
    assert est.extras["state"] == "pose" and est.contacts_used == 1
    assert abs(est.pose[k, 0] - 9.7) < 0.02
    assert 0.0 < est.pose[k, 2] < 0.9 * dr[k, 2]  # moved toward the true heading 0, by its Kalman weight
    sharp = localize_ekf(run, esdf, EKFConfig(noise_calibration="profile", collisionless=False, sigma_f=0.005))
    assert abs(sharp.pose[k, 2]) < 0.3 * dr[k, 2]
    assert sharp.yaw_var[k] < 0.5 * sharp.yaw_var[k - 1]
    # without contacts the pose EKF is dead reckoning, with a heading variance that grows
    est0 = localize_ekf(run, esdf, EKFConfig(noise_calibration="profile", collisionless=False), contacts=Contacts.empty())
    np.testing.assert_allclose(est0.pose, dr, atol=1e-9)
    assert est0.yaw_var[-1] > est0.yaw_var[0]


def test_ekf_collisionless_keeps_estimate_out_of_the_wall() -> None:
    esdf = _wall_world()
    run, k = _wall_run(x_contact=9.7, scale=1.04, drift_y=0.0)  # odometry overshoots into the wall
    dr = dead_reckoned_poses(run, run.initial_pose)
    assert esdf.value(dr[k, :2]) < -0.3
    est = localize_ekf(run, esdf, PAPER_EKF, contacts=Contacts.empty())
    assert est.extras["collisionless_updates"] > 10
    d = esdf.value(est.pose[:, :2])
    assert d.min() > -0.03  # Fig. 3b: the prediction is pushed back onto the surface
    assert abs(est.pose[k, 0] - 9.7) < 0.03


def test_systematic_resample_hand_computed() -> None:
    w = np.array([0.1, 0.2, 0.3, 0.4])
    # positions (u + i) / 4 = 0.125, 0.375, 0.625, 0.875 against cumsum 0.1, 0.3, 0.6, 1.0
    np.testing.assert_array_equal(systematic_resample(w, offset=0.5), [1, 2, 3, 3])
    # u = 0: 0, 0.25, 0.5, 0.75 -> bins 0, 1, 2, 3
    np.testing.assert_array_equal(systematic_resample(w, offset=0.0), [0, 1, 2, 3])
    # unnormalised weights, 5 draws at u = 0.9: 0.18, 0.38, 0.58, 0.78, 0.98 vs cumsum .5 .5 .75 1
    np.testing.assert_array_equal(systematic_resample(np.array([2.0, 0.0, 1.0, 1.0]), offset=0.9, n=5), [0, 0, 2, 3, 3])
    rng = np.random.default_rng(1)
    idx = systematic_resample(np.full(1000, 1e-3), rng)
    np.testing.assert_array_equal(idx, np.arange(1000))  # uniform weights keep every particle once
    counts = np.bincount(systematic_resample(np.array([0.05, 0.7, 0.25]), rng, n=100), minlength=3)
    np.testing.assert_array_equal(counts, [5, 70, 25])  # systematic: counts within one of N w_i (exact here)
    with pytest.raises(ConfigError):
        systematic_resample(np.array([0.0, 0.0]), offset=0.1)


def test_other_resamplers_and_ess() -> None:
    rng = np.random.default_rng(0)
    w = np.array([0.0, 0.5, 0.5, 0.0])
    for f in (stratified_resample, multinomial_resample):
        assert set(f(w, rng).tolist()) <= {1, 2}
    np.testing.assert_array_equal(residual_resample(w, rng), [1, 1, 2, 2])
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10.0)
    assert effective_sample_size(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0)


def test_contact_steps_nearest() -> None:
    t = T0 + np.arange(5) * 0.1
    c = Contacts(t=np.array([T0 + 0.14, T0 + 0.36, T0 + 5.0]), direction=np.zeros((3, 2)), magnitude=np.zeros(3))
    steps, keep = contact_steps(t, c, max_gap=0.25)
    np.testing.assert_array_equal(steps, [1, 4])
    np.testing.assert_array_equal(keep, [True, True, False])


def test_pf_no_contacts_no_noise_is_dead_reckoning() -> None:
    esdf = _wall_world()
    run, _ = _wall_run(scale=0.97)
    dr = dead_reckoned_poses(run, run.initial_pose)
    from graphbounce.core.noise import OdometryNoise

    quiet = OdometryNoise(0.0, 0.0, 0.0, 0.0)
    for state in ("pose", "position"):
        cfg = PFConfig(n_particles=50, state=state, noise=quiet, initial_sigma_xy=1e-9, initial_sigma_yaw=1e-9, collisionless=False,
                       yaw_bias_sigma=0.0, yaw_scale_sigma=0.0, scale_sigma=0.0, noise_calibration="profile")
        est = localize_pf(Run(odom=run.odom, imu=run.imu, initial_pose=run.initial_pose), esdf, cfg, np.random.default_rng(0), contacts=Contacts.empty())
        np.testing.assert_allclose(est.pose[:, :2], dr[:, :2], atol=1e-6)


def test_pf_wall_contact_weights_follow_eq2() -> None:
    esdf = _wall_world()
    run, k = _wall_run(scale=0.97, drift_y=0.0)
    for state in ("pose", "position"):
        # the profile's noise (the noise-free synthetic odometry would calibrate it to ~0, and the
        # prior would no longer cover the 3 % scale error this test needs)
        # (robust_floor 0: the paper's Gaussian Eq. 2, whose posterior is checked below; the floor has its own test)
        cfg = PFConfig(n_particles=500, state=state, noise_calibration="profile", robust_floor=0.0)
        est = localize_pf(run, esdf, cfg, np.random.default_rng(3))
        assert est.contacts_used == 1
        snap = est.extras["snapshots"][0]
        before = snap["before"]
        assert before.shape == (500, 3) and "after" in snap
        # Eq. 2-4 recomputed from the particles before the update: N(d; 0, sd) N(n - R(yaw) f; 0, sf)
        d, _ = esdf.query(before[:, :2])
        n, _ = esdf.normal(before[:, :2])
        yaw = before[:, 2] if state == "pose" else np.full(500, dead_reckoned_poses(run, run.initial_pose)[k, 2])
        f = np.stack([-np.cos(yaw), -np.sin(yaw)], axis=-1)  # body direction (-1, 0) in map
        lw = -0.5 * d**2 / cfg.sigma_d**2 - 0.5 * np.sum((n - f) ** 2, axis=1) / cfg.sigma_f**2
        w = snap["prior_weights"] * np.exp(lw - lw.max())
        w /= w.sum()
        np.testing.assert_allclose(snap["weights"], w, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(est.pose[k, :2], w @ before[:, :2], atol=1e-9)
        # and the result is the Gaussian posterior along the wall normal: prior short of the wall by ~0.26 m
        m, s2 = before[:, 0].mean(), before[:, 0].var()
        expect = m + (9.7 - m) * s2 / (s2 + cfg.sigma_d**2)
        assert abs(est.pose[k, 0] - expect) < 0.02
        assert abs(est.pose[k, 0] - 9.7) < abs(m - 9.7) / 3
        assert est.cov[k, 0, 0] < 0.5 * est.cov[k - 1, 0, 0]


def test_pf_uniform_init_in_free_space() -> None:
    esdf, run = default_world(0)
    p, th = _init_particles(Run(odom=run.odom, imu=run.imu), esdf, PFConfig(n_particles=2000, init="uniform"), np.random.default_rng(0))
    assert np.mean(esdf.value(p) > -0.03) > 0.99
    assert th.min() < -3.0 and th.max() > 3.0
    with pytest.raises(ConfigError):
        PFConfig(state="heading")


@pytest.fixture(scope="module")
def seeded_results() -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"odom": [], "ekf": [], "pf": [], "pf-position": []}
    for seed in (0, 3, 4, 5):
        esdf, run = default_world(seed)
        gt = run.ground_truth.pose[:, :2]
        c = synthetic_contacts(run)

        def rmse(est) -> float:
            return float(np.sqrt(np.mean(np.sum((est.pose[:, :2] - gt) ** 2, axis=1))))

        out["odom"].append(rmse(localize_dead_reckoning(run)))
        out["ekf"].append(rmse(localize_ekf(run, esdf, contacts=c)))
        out["pf"].append(rmse(localize_pf(run, esdf, PFConfig(n_particles=500), np.random.default_rng(seed), contacts=c)))
        # the paper's position-state PF with its Table I settings (the defaults are chosen for the pose state)
        paper_pf = PFConfig(n_particles=500, state="position", noise_calibration="profile", sigma_d=0.05, sigma_f=0.3)
        out["pf-position"].append(rmse(localize_pf(run, esdf, paper_pf, np.random.default_rng(seed), contacts=c)))
    return out


def test_ekf_and_pf_beat_dead_reckoning_on_seeded_runs(seeded_results: dict[str, list[float]]) -> None:
    odom = np.array(seeded_results["odom"])
    for name, bound in (("ekf", 0.85), ("pf", 0.7), ("pf-position", 0.85)):
        e = np.array(seeded_results[name])
        assert np.all(e < odom), (name, e, odom)
        assert np.median(e / odom) < bound, (name, e / odom)
    # carrying heading per particle beats the paper's position-only PF
    assert np.median(np.array(seeded_results["pf"]) / np.array(seeded_results["pf-position"])) < 0.9


def _noisy_odometry_run(vel_sigma: float, rate: float = 50.0, duration: float = 120.0, seed: int = 0) -> Run:
    """A robot driving a slow figure of constant speed 0.25 m/s and turning rate; its odometry
    carries white velocity noise ``vel_sigma`` (m/s, per interval, both axes) and yaw-rate noise
    ``vel_sigma / 2`` (rad/s)."""
    rng = np.random.default_rng(seed)
    n = int(duration * rate) + 1
    dt = 1.0 / rate
    t = T0 + np.arange(n) * dt
    w = 0.2 * np.sin(2 * np.pi * np.arange(n) * dt / 40.0)
    th = np.concatenate([[0.0], np.cumsum(w[1:] * dt)])
    v = np.full(n, 0.25)
    gt = np.column_stack([np.concatenate([[0.0], np.cumsum(v[1:] * np.cos(th[:-1]) * dt)]),
                          np.concatenate([[0.0], np.cumsum(v[1:] * np.sin(th[:-1]) * dt)]), th])
    mv = v + vel_sigma * rng.standard_normal(n)
    mvy = vel_sigma * rng.standard_normal(n)
    mw = w + 0.5 * vel_sigma * rng.standard_normal(n)
    oth = np.concatenate([[0.0], np.cumsum(mw[1:] * dt)])
    ox = np.concatenate([[0.0], np.cumsum((mv[1:] * np.cos(oth[:-1]) - mvy[1:] * np.sin(oth[:-1])) * dt)])
    oy = np.concatenate([[0.0], np.cumsum((mv[1:] * np.sin(oth[:-1]) + mvy[1:] * np.cos(oth[:-1])) * dt)])
    return Run(odom=OdomSeries(t=t, pose=np.column_stack([ox, oy, oth]), twist=np.zeros((n, 3))),
               imu=ImuSeries(t=np.zeros(0), acc=np.zeros((0, 3)), gyro=np.zeros((0, 3))),
               initial_pose=np.zeros(3), ground_truth=PoseSeries(t=t, pose=gt))


def test_filter_process_noise_is_calibrated_from_the_run() -> None:
    """The per-time process noise follows the robot's measured white odometry noise (x10 noise ->
    x10 density, within 15 % of sigma sqrt(dt)); the per-distance terms are the profile's times the
    factor; "profile" keeps the profile's values; both filters report what they used."""
    from graphbounce.core.noise import OdometryNoise
    from graphbounce.filters.common import calibrated_noise

    prof = OdometryNoise(xy_per_sqrt_m=0.04, xy_per_sqrt_s=0.002, yaw_per_sqrt_m=0.01, yaw_per_sqrt_s=0.002)
    got = {}
    for sigma in (0.004, 0.04):
        run = _noisy_odometry_run(sigma)
        noise, measured = calibrated_noise(run, prof, "measured", 0.25)
        assert measured is not None
        assert noise.xy_per_sqrt_s == pytest.approx(sigma * np.sqrt(0.02), rel=0.15)
        assert noise.yaw_per_sqrt_s == pytest.approx(0.5 * sigma * np.sqrt(0.02), rel=0.15)
        assert noise.xy_per_sqrt_m == pytest.approx(0.01) and noise.yaw_per_sqrt_m == pytest.approx(0.0025)
        got[sigma] = noise.xy_per_sqrt_s
        assert calibrated_noise(run, prof, "profile", 0.25) == (prof, None)
    assert got[0.04] / got[0.004] == pytest.approx(10.0, rel=0.15)
    esdf = _wall_world()
    run = _noisy_odometry_run(0.04, duration=30.0)
    run = Run(odom=run.odom, imu=run.imu, initial_pose=np.array([2.0, 2.0, 0.0]))
    pf = localize_pf(run, esdf, PFConfig(n_particles=20, collisionless=False), np.random.default_rng(0), contacts=Contacts.empty())
    ekf = localize_ekf(run, esdf, EKFConfig(), contacts=Contacts.empty())
    for est in (pf, ekf):
        pn = est.extras["process_noise"]
        assert pn["calibration"] == "measured"
        assert pn["xy_per_sqrt_s"] == pytest.approx(0.04 * np.sqrt(0.02), rel=0.2)
    # the EKF's reported covariance grows with the calibrated, not the profile's, per-time noise
    ekf_prof = localize_ekf(run, esdf, EKFConfig(noise_calibration="profile"), contacts=Contacts.empty())
    assert ekf.cov[-1, 0, 0] != pytest.approx(ekf_prof.cov[-1, 0, 0], rel=0.05)
    with pytest.raises(ConfigError):
        PFConfig(noise_calibration="guess")
    with pytest.raises(ConfigError):
        EKFConfig(yaw_scale_sigma=-0.01)


@pytest.fixture(scope="module")
def zoo_run():
    """A bump tour of a random zoo robot (``random_robot(5)``: omni drive, wheel-derived heading)
    on the bundled room, seed 100 (a profile and seed outside the zoo evaluation's)."""
    from graphbounce.contacts import resolve_contacts
    from graphbounce.core.maps import load_map
    from graphbounce.sim import default_map_path
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    run = run_scenario("bump-tour", 100, map_path=default_map_path(), robot=random_robot(5),
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    return run, esdf, resolve_contacts(run).contacts


def test_calibrated_filters_beat_the_uncalibrated_ones_on_a_zoo_robot(zoo_run) -> None:
    """On another robot than the defaults describe, the self-calibrated filters (measured white
    noise, odometry error states) reach the issue's ratios to dead reckoning and clearly beat the
    same filters with the profile's noise and no error states."""
    from graphbounce.evaluation import evaluate_estimate

    run, esdf, c = zoo_run
    dr = evaluate_estimate(localize_dead_reckoning(run), run.ground_truth).stats["rmse"]

    def ratio(est) -> float:
        return evaluate_estimate(est, run.ground_truth).stats["rmse"] / dr

    off = dict(noise_calibration="profile", yaw_bias_sigma=0.0, yaw_scale_sigma=0.0, scale_sigma=0.0)
    pf_new = ratio(localize_pf(run, esdf, PFConfig(), np.random.default_rng(100), contacts=c))
    pf_old = ratio(localize_pf(run, esdf, PFConfig(**off), np.random.default_rng(100), contacts=c))
    ekf_est = localize_ekf(run, esdf, EKFConfig(), contacts=c)
    ekf_new = ratio(ekf_est)
    ekf_old = ratio(localize_ekf(run, esdf, EKFConfig(**off), contacts=c))
    assert pf_new < 0.45 and pf_new < 0.7 * pf_old, (pf_new, pf_old)
    assert ekf_new < 0.45 and ekf_new < 0.7 * ekf_old, (ekf_new, ekf_old)
    # the EKF's yaw-scale state finds the wheel heading's scale error: the odometry reports
    # (1 + s) times the true rotation, the state g multiplies it by (1 + g), so g ~ -s
    true_s = run.meta["odometry_errors"]["yaw_scale"]
    assert abs(ekf_est.extras["odometry_errors"]["yaw_scale"] + true_s) < 0.5 * abs(true_s) + 0.002


def test_localize_json_reports_the_calibrated_process_noise(paper_run) -> None:
    """`localize --json` of a filter says which process noise it used (measured from the run) and,
    for the EKF, its odometry error-state estimates."""
    import contextlib
    import io
    import json

    from graphbounce.cli import main
    from graphbounce.core.noise import measure_odometry_noise
    from graphbounce.io.bags import read_run

    yaml, bag = paper_run
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["localize", str(bag), "--map", str(yaml), "--method", "ekf", "--json"]) == 0
    res = json.loads(buf.getvalue())
    run = read_run(bag)
    m = measure_odometry_noise(run.odom.t, run.odom.pose)
    pn = res["process_noise"]
    assert pn["calibration"] == "measured"
    assert pn["xy_per_sqrt_s"] == pytest.approx(max(m.xy_per_sqrt_s, 1e-5))
    assert pn["measured"]["vel_sigma"] == pytest.approx(m.vel_sigma)
    assert set(res["odometry_errors"]) == {"yaw_bias", "yaw_scale"}


# --- impact windows: one implementation for the smoother and the filters ---------------------------


def _slip_stream(rate: float = 50.0):
    """Odometry (t, poses) of a robot driving east at 0.3 m/s while turning slowly, hitting a wall
    at t = 1 s and then reporting 0.12 s of wheel slip into it (0.2 m/s along the force's
    opposite), then 0.01 m/s (stopped slipping), then backing off; the force direction in base_link at the contact."""
    t = np.arange(0.0, 2.0, 1.0 / rate)
    v = np.where(t < 1.0, 0.3, np.where(t < 1.12, 0.2, np.where(t < 1.4, 0.01, -0.2)))
    yaw = 0.05 * t
    pose = np.zeros((t.size, 3))
    for k in range(1, t.size):
        dt = t[k] - t[k - 1]
        pose[k, 0] = pose[k - 1, 0] + v[k] * dt * np.cos(yaw[k - 1])
        pose[k, 1] = pose[k - 1, 1] + v[k] * dt * np.sin(yaw[k - 1])
        pose[k, 2] = yaw[k]
    f_body = np.array([-np.cos(0.05), np.sin(0.05)])  # the wall's normal (-1, 0) in base_link at t = 1 s (yaw 0.05)
    return t, pose, f_body


def test_filters_and_smoother_share_one_impact_window() -> None:
    """The filters' slip removal and the online smoother's impact window are one implementation:
    the same stream gives the same corrected increments, bit for bit; the removed motion is the
    slip the odometry reported into the wall, and the window ends once its 0.06 s slip tail is slow."""
    from graphbounce.core.geometry import between
    from graphbounce.core.impact import remove_slip
    from graphbounce.filters.common import OdometrySteps, slip_corrected_steps
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.smoother.correction import OdometryCorrector

    t, pose, f = _slip_stream()
    tc = 1.0 + 1e-6
    cfg = SmootherConfig(impact_window=0.4, impact_window_mode="auto", impact_slip_speed=0.03)
    corr = OdometryCorrector(cfg, fuse_gyro=False)
    corr.reset(float(t[0]), pose[0], pose[0].copy())
    out = [pose[0].copy()]
    opened = False
    for k in range(1, t.size):
        if not opened and t[k] > tc:
            corr.start_impact(tc, f, float(corr.corr_last[2]))
            opened = True
        out.append(corr.correct(float(t[k]), pose[k])[0])
    smoother_steps = between(np.array(out[:-1]), np.array(out[1:]))

    delta = np.zeros_like(pose)
    delta[1:] = between(pose[:-1], pose[1:])
    steps = OdometrySteps(t=t, delta=delta, dist=np.hypot(delta[:, 0], delta[:, 1]), dt=np.r_[0.0, np.diff(t)])
    got = slip_corrected_steps(steps, pose[:, 2], np.array([tc]), f[None], 0.4, "auto", 0.03)
    np.testing.assert_allclose(got.delta[1:, :2], smoother_steps[:, :2], atol=1e-12)
    assert got.windows[0][2] == pytest.approx(corr.windows[0][2], abs=1e-12)
    # the five 20 ms steps at 0.2 m/s after the contact were slip (4 mm each, heading 0.05 rad off
    # the normal); the slow steps (0.2 mm at 0.01 m/s) are removed too until the mean speed into
    # the wall over the last 0.06 s (3 steps) is under 0.03 m/s: the third slow step closes the window
    assert got.windows[0][2] == pytest.approx((5 * 0.004 + 3 * 0.0002) * np.cos(0.05), abs=2e-5)
    assert got.windows[0][1] == pytest.approx(1.16, abs=1e-6)
    assert got.changed == 8
    # the removed variance sits on those steps only, along the force direction
    assert np.count_nonzero(got.var) == got.changed and np.all(np.abs(np.hypot(*got.normal[got.var > 0].T) - 1) < 1e-9)
    # "fixed" keeps the window open for its whole length (the 0.01 m/s creep is removed too)
    fixed = remove_slip(t, delta, pose[:, 2], np.array([tc]), f[None], 0.4, "fixed")
    assert fixed.windows[0][2] > got.windows[0][2] + 0.002


# --- pose EKF: the contact on the face the force direction names ------------------------------------


def _corner_state(dx: float = -0.2, dy: float = 0.35, sigma: float = 0.2):
    """True contact on the east wall of ``_wall_world`` (surface x = 9.7) at y = 3.2, heading 0, with
    the prediction 0.2 m west and 0.35 m north of it: its nearest surface is the north wall (y = 3.7)."""
    s = np.array([9.7 + dx, 3.2 + dy, 0.0, 0.0, 0.0])
    P = np.diag([sigma**2, sigma**2, 0.02**2, 0.002**2, 0.01**2])
    return s, P, np.array([-1.0, 0.0])  # the east wall pushes back west: force direction (-1, 0) at heading 0


def test_pose_ekf_contact_lands_on_the_face_the_force_direction_names() -> None:
    """Near a corner the prediction's nearest surface is the other wall. The joint update finds
    the face whose normal matches the measured force direction and lands on it; the sequential
    update (linearised at the prediction) snaps to the wrong wall."""
    from graphbounce.filters.ekf import joint_contact_update

    esdf = _wall_world()
    s, P, f = _corner_state()
    assert esdf.query_scalar(float(s[0]), float(s[1]))[2] < -0.9  # nearest surface: the north wall
    cfg = EKFConfig()
    x, Pn, status = joint_contact_update(esdf, s, P, f, cfg)
    assert status == "used"
    assert abs(x[0] - 9.7) < 0.02, x  # on the east wall
    assert abs(x[2]) < 0.02, x  # the heading was right and stays right
    assert Pn[0, 0] < 0.05**2 and Pn[1, 1] > 0.1**2  # pinned along the east wall's normal only
    # a run of one such contact through localize_ekf: sequential lands on the north wall
    n = 3
    t = T0 + np.arange(n) * 0.02
    odom = np.tile(s[:3], (n, 1))
    run = Run(odom=OdomSeries(t=t, pose=odom, twist=np.zeros((n, 3))),
              imu=ImuSeries(t=np.zeros(0), acc=np.zeros((0, 3)), gyro=np.zeros((0, 3))),
              initial_pose=s[:3].copy(), initial_cov=P[:3, :3].copy())
    c = Contacts(t=np.array([t[1]]), direction=f[None], magnitude=np.array([20.0]), source="truth")
    base = dict(noise_calibration="profile", yaw_bias_sigma=0.002, yaw_scale_sigma=0.01, slip_window=0.0)
    joint = localize_ekf(run, esdf, EKFConfig(**base), contacts=c)
    seq = localize_ekf(run, esdf, EKFConfig(**base, contact_update="sequential"), contacts=c)
    assert abs(joint.pose[-1, 0] - 9.7) < 0.02 and 3.2 < joint.pose[-1, 1] < 3.6  # east wall, below the corner arc
    assert abs(seq.pose[-1, 1] - 3.7) < 0.02 and abs(seq.pose[-1, 0] - 9.5) < 0.05  # the wrong wall


def test_pose_ekf_gates_a_contact_its_covariance_cannot_explain() -> None:
    """A contact 1.5 m from the prediction (sigma 2 cm) costs far above the chi^2 gate: without
    inflation it is not applied; with inflation bounded at 100x (sigma x10 = 0.2 m) still not; with
    a bound large enough to explain it, the covariance is inflated and the contact applied."""
    from graphbounce.filters.ekf import joint_contact_update

    esdf = _wall_world()
    s = np.array([8.2, 2.0, 0.0])
    P = np.diag([0.02**2, 0.02**2, 0.01**2])
    f = np.array([-1.0, 0.0])
    x, Pn, status = joint_contact_update(esdf, s, P, f, EKFConfig(contact_inflation=False))
    assert status == "gated" and np.array_equal(x, s) and np.array_equal(Pn, P)
    assert joint_contact_update(esdf, s, P, f, EKFConfig())[2] == "gated"
    x, Pn, status = joint_contact_update(esdf, s, P, f, EKFConfig(contact_max_inflation=1e5, contact_search_sigma=4.0))
    assert status == "used" and abs(x[0] - 9.7) < 0.05


# --- pose-PF: the robust floor of Eq. 2 ---------------------------------------------------------------


def test_pf_contact_likelihood_floor_keeps_an_outlier_direction_from_turning_the_cloud() -> None:
    """A force direction 25 deg off the wall normal (friction, ringing) with the cloud's headings
    spread 2 deg: the plain Gaussian term pulls the weighted heading to the cloud's tail, the
    floored one leaves it almost where it was; a consistent direction is used the same by both."""
    from graphbounce.filters.pf import contact_log_likelihood

    esdf = _wall_world()
    rng = np.random.default_rng(0)
    n = 4000
    xy = np.column_stack([np.full(n, 9.7), 2.0 + 0.05 * rng.standard_normal(n)])
    heading = np.radians(2.0) * rng.standard_normal(n)

    def mean_heading(direction_deg: float, floor: float) -> float:
        a = np.radians(180.0 + direction_deg)
        ll = contact_log_likelihood(esdf, xy, heading, np.array([[np.cos(a), np.sin(a)]]), PFConfig(robust_floor=floor))
        w = np.exp(ll - ll.max())
        return float(np.degrees(w @ heading / w.sum()))

    base = float(np.degrees(heading.mean()))
    assert abs(mean_heading(25.0, 0.0) - base) > 2.0  # one outlier pulls the cloud a sigma and more
    assert abs(mean_heading(25.0, 3.0) - base) < 0.2
    # a consistent direction (the robot's heading is really -2 deg): sigma_f 2.9 deg against the
    # cloud's 2 deg moves the mean about 2 * 4 / (4 + 8.2) deg, with or without the floor
    assert mean_heading(2.0, 3.0) - base == pytest.approx(-0.66, abs=0.12)
    assert mean_heading(2.0, 3.0) == pytest.approx(mean_heading(2.0, 0.0), abs=0.05)


def test_pose_ekf_stays_consistent_where_the_sequential_update_diverged() -> None:
    """The zoo's random-2 robot (gyro-fused heading with a 0.003 rad/s bias, 3.3x odometry noise)
    in the room, seed 1: dead reckoning is 0.64 m and 12 deg off at the first contact and the
    prediction's nearest surface is another wall. The sequential update diverged there (heading
    through 180 deg, NEES in the thousands); the face-consistent update stays within half of dead
    reckoning with a time-averaged NEES (2 dof) inside a loose band."""
    from dataclasses import replace as dreplace

    from graphbounce.contacts import resolve_contacts
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.sim import default_map_path
    from graphbounce.sim.robots import random_robot
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    run = run_scenario("bump-tour", 1, map_path=default_map_path(), robot=dreplace(random_robot(2), name="random-2"),
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    c = resolve_contacts(run).contacts
    dr = evaluate_estimate(localize_dead_reckoning(run), run.ground_truth).stats["rmse"]
    new = evaluate_estimate(localize_ekf(run, esdf, EKFConfig(), contacts=c), run.ground_truth)
    old = evaluate_estimate(localize_ekf(run, esdf, EKFConfig(contact_update="sequential"), contacts=c), run.ground_truth)
    assert new.stats["rmse"] / dr < 0.5 and 0.5 < new.nees["mean"] < 6.0, (new.stats["rmse"] / dr, new.nees["mean"])
    assert old.stats["rmse"] / dr > 2.0 and old.nees["mean"] > 100.0, (old.stats["rmse"] / dr, old.nees["mean"])


def test_pose_ekf_on_paper_localization_seeds() -> None:
    """paper-localization seeds 3-6: the face-consistent EKF is at least as accurate as the sequential
    update (median ratio to dead reckoning) and consistent (ANEES below 6), where the sequential
    update's ANEES is dominated by one over-confident run (seed 6, NEES about 300)."""
    from graphbounce.contacts import resolve_contacts
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.runner import scenario_world

    out: dict[str, list[tuple[float, float]]] = {"joint": [], "sequential": []}
    for seed in range(3, 7):
        esdf, run = scenario_world("paper-localization", seed)
        c = resolve_contacts(run).contacts
        dr = evaluate_estimate(localize_dead_reckoning(run), run.ground_truth).stats["rmse"]
        for mode in out:
            ev = evaluate_estimate(localize_ekf(run, esdf, EKFConfig(contact_update=mode), contacts=c), run.ground_truth)
            out[mode].append((ev.stats["rmse"] / dr, ev.nees["mean"]))
    j, s = np.array(out["joint"]), np.array(out["sequential"])
    assert np.median(j[:, 0]) < 0.4 and np.median(j[:, 0]) <= np.median(s[:, 0]) + 0.05, (j, s)
    assert j[:, 1].mean() < 6.0 and s[:, 1].mean() > 20.0, (j, s)


# --- gyro fusion, the contact gate's dof, the filters' own slip span ---------------------------------


def _gyro_run(scale: float = 1.05, bias: float = 0.001, noise: float = 0.0005, seed: int = 0) -> tuple[Run, np.ndarray]:
    """20 s of turning (true yaw rate 0.3 sin(0.5 t) rad/s) at 50 Hz odometry whose wheel heading
    over-reads rotation by ``scale``, with a 400 Hz gyro (true rate + ``bias`` + white noise of
    ``noise`` rad/s per sample). Returns the run and the true yaw at the odometry stamps."""
    rng = np.random.default_rng(seed)
    to = np.arange(0.0, 20.0 + 1e-9, 0.02)
    ti = np.arange(0.0, 20.0 + 1e-9, 1.0 / 400.0)
    yaw_true = 0.6 * (1.0 - np.cos(0.5 * to))  # integral of 0.3 sin(0.5 t)
    pose = np.column_stack([0.2 * to, np.zeros_like(to), scale * yaw_true])
    gyro = np.zeros((ti.size, 3))
    gyro[:, 2] = 0.3 * np.sin(0.5 * ti) + bias + noise * rng.standard_normal(ti.size)
    run = Run(odom=OdomSeries(t=T0 + to, pose=pose, twist=np.zeros((to.size, 3))),
              imu=ImuSeries(t=T0 + ti, acc=np.zeros((ti.size, 3)), gyro=gyro),
              initial_pose=np.zeros(3), initial_cov=np.diag([0.01, 0.01, 1e-4]))
    return run, yaw_true


def test_gyro_heading_replaces_the_wheel_yaw_increments_by_the_integrated_gyro() -> None:
    """With a wheel heading 5 % over-reading rotation, the fused increments follow the gyro: their
    sum is the true yaw change plus bias x time (the wheel one is 5 % off), each step's increment is
    the gyro's integral over that step (not the neighbour's), and the measured white density is the
    simulated one (0.0005 rad/s per 400 Hz sample = 2.5e-5 rad/sqrt(s)). Not fused for "gyro"."""
    from graphbounce.filters.common import fuse_heading, odometry_steps

    run, yaw_true = _gyro_run()
    steps = odometry_steps(run)
    fused, gh = fuse_heading(run, steps, "wheels")
    assert gh is not None and gh.covered == len(steps) - 1
    true_inc = np.diff(yaw_true)
    assert np.sum(steps.delta[1:, 2]) - yaw_true[-1] == pytest.approx(0.05 * yaw_true[-1], abs=1e-9)  # the wheels' 5 %
    assert np.sum(fused.delta[1:, 2]) == pytest.approx(yaw_true[-1] + 0.001 * 20.0, abs=2e-4)
    # per step: true increment + bias dt, within the noise of ~8 gyro samples (2.5e-5 * sqrt(0.02) = 3.5e-6 rad)
    resid = fused.delta[1:, 2] - true_inc - 0.001 * 0.02
    assert np.max(np.abs(resid)) < 3e-5 and np.std(resid) < 6e-6
    assert np.abs(np.corrcoef(fused.delta[2:, 2] - true_inc[1:], true_inc[:-1])[0, 1]) < 0.2  # no step shift
    assert gh.density == pytest.approx(2.5e-5, rel=0.15)
    assert np.array_equal(fused.delta[:, :2], steps.delta[:, :2])  # translation stays the wheels'
    same, none = fuse_heading(run, steps, "gyro")
    assert none is None and same is steps
    with pytest.raises(ConfigError):
        PFConfig(heading_source="imu")
    with pytest.raises(ConfigError):
        EKFConfig(heading_source="wheel")


def test_gyro_fusion_improves_both_filters_on_a_wheel_heading_robot() -> None:
    """The zoo's turtlebot3 profile (wheel heading, yaw scale error) in the room, seed 0: fusing the
    IMU yaw rate (``heading_source="wheels"``, what ``methods.localize`` detects for it) lowers both
    filters' error ratio to dead reckoning below the bounds asserted (which the kept odometry
    heading stays above), with the heading error smaller and the NEES (2 dof) still consistent."""
    from graphbounce.contacts import resolve_contacts
    from graphbounce.core.maps import load_map
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize
    from graphbounce.sim import default_map_path
    from graphbounce.sim.robots import PROFILES
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    run = run_scenario("bump-tour", 0, map_path=default_map_path(), robot=PROFILES["turtlebot3"],
                       tour=TourConfig(bumps=6, close_passes=2, radius=5.0))
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=float(run.meta["robot_radius"]))
    c = resolve_contacts(run).contacts
    dr = evaluate_estimate(localize_dead_reckoning(run), run.ground_truth).stats["rmse"]
    got = {}
    for hs in ("gyro", "wheels"):
        pf = evaluate_estimate(localize_pf(run, esdf, PFConfig(heading_source=hs), np.random.default_rng(0), contacts=c), run.ground_truth)
        ekf = evaluate_estimate(localize_ekf(run, esdf, EKFConfig(heading_source=hs), contacts=c), run.ground_truth)
        got[hs] = (pf.stats["rmse"] / dr, pf.heading["rmse"], pf.nees["mean"], ekf.stats["rmse"] / dr, ekf.heading["rmse"], ekf.nees["mean"])
    g, w = got["gyro"], got["wheels"]
    assert w[0] < 0.38 and g[0] > 0.45, got  # PF ratio
    assert w[3] < 0.48 and g[3] > 0.6, got  # EKF ratio
    assert w[1] < 0.85 * g[1] and w[4] < 0.7 * g[4], got  # heading RMSE (rad)
    assert 0.5 < w[2] < 4.0 and 0.5 < w[5] < 4.0, got  # NEES (2 dof) stays in a loose band around 2
    assert localize(run, esdf, "pf", {"seed": 0}).extras["heading"]["gyro_fused"]  # auto detects the wheel heading


def test_ekf_contact_gate_counts_the_measurement_rows() -> None:
    """A contact 0.125 m behind the east wall (position sigma 2 cm, sigma_d 3 cm): its cost is 12.0
    whichever rows it has. With a force direction that names no face (90 deg off) only the distance
    row remains: 1 dof, gate 10.83 (99.9 %): not applied. With the matching direction (2 rows, gate
    13.82) it is applied. A gate fixed at the 2-dof value would apply both."""
    from graphbounce.filters.ekf_contact import _joint_contact_once, contact_gate

    assert contact_gate(0.999, 1) == pytest.approx(10.828, abs=1e-3)
    assert contact_gate(0.999, 2) == pytest.approx(13.816, abs=1e-3)
    esdf = _wall_world()
    s = np.array([9.7 - 0.125, 2.0, 0.0])
    P = np.diag([0.02**2, 0.02**2, 0.01**2])
    cfg = EKFConfig(contact_inflation=False)
    x1, P1, st1, c1, dof1 = _joint_contact_once(esdf, s, P, np.array([0.0, -1.0]), cfg)
    x2, P2, st2, c2, dof2 = _joint_contact_once(esdf, s, P, np.array([-1.0, 0.0]), cfg)
    assert (dof1, dof2) == (1, 2)
    assert c1 == pytest.approx(0.125**2 / (0.02**2 + 0.03**2), rel=0.02) and c2 == pytest.approx(c1, rel=0.02)
    assert st1 == "gated" and np.array_equal(x1, s) and np.array_equal(P1, P)
    assert st2 == "used" and abs(x2[0] - (9.575 + 0.125 * 0.02**2 / 0.0013)) < 2e-3
    assert 12.0 > contact_gate(cfg.contact_gate_prob, 1) and 12.0 < contact_gate(cfg.contact_gate_prob, 2)
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ConfigError, match="contact_gate_prob"):
            EKFConfig(contact_gate_prob=bad)


def test_filters_slip_span_is_their_own_and_validated() -> None:
    """``slip_span`` reaches the window rule: wheels that keep slipping at 0.05 m/s for 0.1 s and then
    creep at 0.02 m/s. The slip tail over 0.06 s closes the window once the creep fills it; over
    0.3 s it still averages the slip in and keeps removing the creep (more removed, later close).
    Both filter configs carry it (default 0.06 s) and reject non-positive spans."""
    from graphbounce.filters.common import odometry_steps, slip_corrected_steps

    rate = 100.0
    n = 101
    t = T0 + np.arange(n) / rate
    v = np.where(np.arange(n) / rate < 0.1, 0.05, 0.02)
    x = np.concatenate([[0.0], np.cumsum(v[1:] / rate)])
    pose = np.column_stack([x, np.zeros(n), np.zeros(n)])
    run = Run(odom=OdomSeries(t=t, pose=pose, twist=np.zeros((n, 3))),
              imu=ImuSeries(t=np.zeros(0), acc=np.zeros((0, 3)), gyro=np.zeros((0, 3))), initial_pose=np.zeros(3))
    steps = odometry_steps(run)
    f = np.array([[-1.0, 0.0]])  # the wall ahead (+x) pushes back
    short = slip_corrected_steps(steps, pose[:, 2], np.array([t[0]]), f, 0.8, "auto", 0.03, 0.06)
    long_ = slip_corrected_steps(steps, pose[:, 2], np.array([t[0]]), f, 0.8, "auto", 0.03, 0.3)
    (_, end_s, rem_s), (_, end_l, rem_l) = short.windows[0], long_.windows[0]
    assert end_s - T0 == pytest.approx(0.15, abs=0.021)  # 0.1 s of slip, then 0.06 s of creep averages < 0.03 m/s
    assert end_l - end_s > 0.1 and rem_l > rem_s + 0.002
    for cls in (PFConfig, EKFConfig):
        assert cls().slip_span == 0.06
        for bad in (0.0, -0.1, float("nan")):
            with pytest.raises(ConfigError, match="slip_span"):
                cls(slip_span=bad)


def test_wheel_heading_gyro_bias_comes_from_the_runs_wheel_minus_gyro_offset() -> None:
    """methods.localize resolves ``heading_source="auto"``: a wheel heading (5 % yaw scale error,
    gyro bias 0.001 rad/s) is fused, with the gyro bias from the fitted wheel-minus-gyro offset
    (within 1e-4 of the truth; subtracted, the fused heading over 20 s has no drift left: a wrong
    sign would leave 0.04 rad) and the bias state's prior narrowed to the fit's 3e-4 floor. An
    odometry heading that integrates the gyro (bias included) is kept. ``gyro_bias_fit=False``
    fuses without the fit."""
    from graphbounce.filters.common import fuse_heading, odometry_steps
    from graphbounce.methods import _filter_heading

    run, yaw_true = _gyro_run(scale=1.05, bias=0.001)
    for cfg in (PFConfig(), EKFConfig()):
        got = _filter_heading(run, cfg)[0]
        assert got.heading_source == "wheels"
        assert abs(got.gyro_bias - 0.001) < 1e-4 and got.yaw_bias_sigma == pytest.approx(3e-4), (got.gyro_bias, got.yaw_bias_sigma)
        off = _filter_heading(run, replace(cfg, gyro_bias_fit=False))[0]
        assert off.heading_source == "wheels" and off.gyro_bias is None and off.yaw_bias_sigma == cfg.yaw_bias_sigma
    fused, _ = fuse_heading(run, odometry_steps(run), "wheels", got.gyro_bias)
    assert abs(np.sum(fused.delta[1:, 2]) - yaw_true[-1]) < 2e-3
    # the odometry heading integrating this gyro: not fused, prior unchanged
    ti, wz = run.imu.t, run.imu.gyro[:, 2]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(ti))])
    pose = run.odom.pose.copy()
    pose[:, 2] = np.interp(run.odom.t, ti, cum)
    gyro_odom = replace(run, odom=OdomSeries(t=run.odom.t, pose=pose, twist=run.odom.twist))
    kept = _filter_heading(gyro_odom, PFConfig())[0]
    assert kept.heading_source == "gyro" and kept.gyro_bias is None and kept.yaw_bias_sigma == PFConfig().yaw_bias_sigma
    with pytest.raises(ConfigError, match="gyro_bias"):
        PFConfig(gyro_bias=2.0)


def test_explicit_wheel_heading_gets_the_bias_fit_and_a_set_gyro_bias_wins() -> None:
    """The whole-run bias fit applies to an explicit ``heading_source="wheels"`` as to a detected one
    (gyro bias 0.001 rad/s recovered within 1e-4, prior narrowed); a ``gyro_bias`` the user set is
    kept as given under "auto" and "wheels" (no fit, prior unchanged); "gyro" is never fitted."""
    from graphbounce.methods import _filter_heading

    run, _ = _gyro_run(scale=1.05, bias=0.001)
    for cfg in (PFConfig(heading_source="wheels"), EKFConfig(heading_source="wheels")):
        got = _filter_heading(run, cfg)[0]
        assert got.heading_source == "wheels" and abs(got.gyro_bias - 0.001) < 1e-4, got.gyro_bias
        assert got.yaw_bias_sigma == pytest.approx(3e-4)
        for source in ("auto", "wheels"):
            user = _filter_heading(run, replace(cfg, heading_source=source, gyro_bias=0.0005))[0]
            assert user.heading_source == "wheels" and user.gyro_bias == 0.0005 and user.yaw_bias_sigma == cfg.yaw_bias_sigma
        assert _filter_heading(run, replace(cfg, heading_source="gyro"))[0].gyro_bias is None


def test_gyro_integrator_batch_queries_match_the_streaming_ones() -> None:
    """:meth:`GyroIntegrator.increments` (the filters' whole-run query) equals :meth:`~GyroIntegrator.at`
    and :meth:`~GyroIntegrator.covers` (the smoother's per-step queries) on a stream with two gaps
    (0.3 s and 0.15 s, both longer than GYRO_MAX_GAP_S; one of 0.08 s is not a gap), queried on
    irregular stamps that start before and end after the samples."""
    from graphbounce.core.gyro import GYRO_MAX_GAP_S, GyroIntegrator

    rng = np.random.default_rng(3)
    ts = np.arange(0.0, 6.0, 0.005)
    drop = ((ts > 1.0) & (ts < 1.3)) | ((ts > 3.0) & (ts < 3.15)) | ((ts > 4.5) & (ts < 4.58))
    ts = ts[~drop]
    wz = 0.4 * np.sin(ts) + 0.01 * rng.standard_normal(ts.size)
    g = GyroIntegrator(keep_s=np.inf)
    for chunk in np.array_split(np.arange(ts.size), 7):  # fed in pieces, as the smoother does
        g.add(ts[chunk], wz[chunk], t_keep=-np.inf)
    assert len(g.gaps) == 2 and all(b - a > GYRO_MAX_GAP_S for a, b in g.gaps)
    tq = np.sort(rng.uniform(-0.2, 6.2, 400))
    dyaw, covered = g.increments(tq)
    want_cov = np.array([g.covers(a, b) for a, b in zip(tq[:-1], tq[1:])])
    want = np.array([g.at(b) - g.at(a) for a, b in zip(tq[:-1], tq[1:])])
    assert np.array_equal(covered, want_cov) and 0 < (~covered).sum() < 60
    assert np.max(np.abs(dyaw - want)) < 1e-12


def test_filters_gyro_fusion_does_not_bridge_an_imu_dropout() -> None:
    """A 3 s IMU dropout while turning (exact wheels, noiseless unbiased gyro): the steps that overlap
    the gap keep the wheels' increments, so the fused heading stays on the wheels' (exact) one; a
    trapezoid bridged across the gap would end far off (more than 0.03 rad)."""
    from graphbounce.filters.common import fuse_heading, odometry_steps

    run, yaw_true = _gyro_run(scale=1.0, bias=0.0, noise=0.0)
    ti = run.imu.t - T0
    keep = ~((ti > 8.0) & (ti < 11.0))
    gapped = replace(run, imu=ImuSeries(t=run.imu.t[keep], acc=run.imu.acc[keep], gyro=run.imu.gyro[keep]))
    steps = odometry_steps(gapped)
    fused, gh = fuse_heading(gapped, steps, "wheels")
    assert gh is not None
    a, b = run.imu.t[keep][ti[keep] <= 8.0][-1], run.imu.t[keep][ti[keep] >= 11.0][0]
    over = (steps.t[1:] > a) & (steps.t[:-1] < b)
    assert 140 <= over.sum() <= 160 and gh.covered == len(steps) - 1 - over.sum()
    assert np.array_equal(fused.delta[1:, 2][over], steps.delta[1:, 2][over])
    heading = np.cumsum(fused.delta[:, 2])
    assert np.max(np.abs(heading - yaw_true)) < 1e-4
    # the bridged integral this guards against
    tk, wk = gapped.imu.t, gapped.imu.gyro[:, 2]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (wk[1:] + wk[:-1]) * np.diff(tk))])
    bridged = np.interp(steps.t, tk, cum)
    assert abs(bridged[-1] - bridged[0] - yaw_true[-1]) > 0.03
