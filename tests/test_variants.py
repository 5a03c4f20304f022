"""Robots an independent generator may produce: impact shapes, rebounds, IMU clock offsets and mounts,
topic names, storages and odometry covariance (graphbounce.sim.impacts, the variant draws of
graphbounce.sim.robots, graphbounce.detection's onset and rebound rules, graphbounce.contacts'
IMU clock alignment)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from graphbounce.contacts import CLOCK_META_KEY, align_imu_clock, imu_clock_offset, resolve_contacts
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.detection import DetectionConfig, detect_events
from graphbounce.errors import ConfigError
from graphbounce.sim import SimConfig, Simulator, default_map_path
from graphbounce.sim.impacts import IMPACT_SHAPES, peak_factor, speed_fraction, stop_fraction
from graphbounce.sim.robots import PROFILES, VARIANT_FIRST_SEED, RobotModel, random_robot, robot_from_dict

START = np.array([1.5, 1.5])
#: world-frame approach velocities of the bumps (m/s): the room's x = 0 wall, its y = 0 wall, the x wall obliquely
APPROACHES = ((-0.3, 0.0), (0.0, -0.3), (-0.3, -0.08))


@pytest.fixture(scope="module")
def room():
    return build_esdf(load_map(default_map_path()), robot_radius=0.2)


def _body(sim: Simulator, vx: float, vy: float) -> tuple[float, float]:
    c, s = math.cos(sim.pose[2]), math.sin(sim.pose[2])
    return c * vx + s * vy, -s * vx + c * vy


def _bumps(world, cfg: SimConfig, approaches=APPROACHES, seed: int = 3) -> Simulator:
    """Bump the room's walls from (1.5, 1.5) along ``approaches``: drive until contact, push 0.4 s, back off, return."""
    sim = Simulator(world, cfg, rng=seed, start_pose=(START[0], START[1], 0.4))
    sim.stop(1.0)
    for vx, vy in approaches:
        n0 = len(sim.contacts)
        for _ in range(400):
            sim.step_command(*_body(sim, vx, vy), 0.0, 0.02)
            if len(sim.contacts) > n0:
                break
        sim.step_command(*_body(sim, vx, vy), 0.0, 0.4)
        sim.stop(0.3)
        for _ in range(60):
            sim.step_command(*_body(sim, -vx, -vy), 0.0, 0.02)
        for _ in range(400):
            d = START - sim.pose[:2]
            if np.hypot(*d) < 0.03:
                break
            u = 0.3 * d / max(float(np.hypot(*d)), 0.3)
            sim.step_command(*_body(sim, u[0], u[1]), 0.0, 0.02)
        sim.stop(0.5)
    return sim


def _body_normal(sim: Simulator, c: dict) -> np.ndarray:
    gt = sim.ground_truth()
    th = float(np.interp(c["t"], gt.t, np.unwrap(gt.pose[:, 2])))
    co, si = math.cos(th), math.sin(th)
    return np.array([co * c["nx"] + si * c["ny"], -si * c["nx"] + co * c["ny"]])


def test_shape_functions_are_consistent():
    """Each shape starts at the full speed, its stop fraction is the integral of its speed up to the
    first zero, and its peak factor is the largest deceleration (finite differences)."""
    u = np.linspace(0.0, 1.0, 20001)
    for shape in IMPACT_SHAPES:
        for e in ((0.0, 0.1, 0.3) if shape == "spring-damper" else (0.0,)):
            f = np.array([speed_fraction(shape, x, e) for x in u])
            assert f[0] == pytest.approx(1.0)
            end = -max(e, 0.01) if shape == "spring-damper" else 0.0
            assert f[-1] == pytest.approx(end, abs=1e-9)
            first_zero = int(np.argmax(f <= 0.0)) if np.any(f <= 0.0) else f.size - 1
            dist = float(np.trapezoid(f[: first_zero + 1], u[: first_zero + 1]))
            assert dist == pytest.approx(stop_fraction(shape, e), rel=2e-3, abs=1e-5)
            decel = -np.diff(f) / np.diff(u)
            assert float(decel.max()) == pytest.approx(peak_factor(shape, e), rel=5e-3)
    # the two-stage pulse has a soft first lobe: about 0.29 of the chassis lobe
    f = np.array([speed_fraction("two-stage", x) for x in u])
    decel = -np.diff(f) / np.diff(u)
    k = int(0.6 * (u.size - 1))
    assert 0.25 < decel[:k].max() / decel[k:].max() < 0.33


@pytest.mark.parametrize("shape,restitution,stop_time", [
    ("triangular", 0.0, 0.02), ("sawtooth", 0.0, 0.02), ("two-stage", 0.0, 0.075), ("spring-damper", 0.3, 0.06),
    ("spring-damper", 0.0, 0.02),
])
def test_each_impact_shape_is_one_contact_with_its_onset_and_direction(room, shape, restitution, stop_time):
    """Every shape stops the robot on the wall without penetrating, is logged once per bump and detected
    once per bump; onset within 0.12 stop_time + 2.5 ms of the first touch, direction within 1.5 deg."""
    cfg = replace(SimConfig(), impact_shape=shape, restitution=restitution, stop_time=stop_time)
    approaches = (APPROACHES[0], APPROACHES[2])  # square on and oblique
    sim = _bumps(room, cfg, approaches)
    assert len(sim.contacts) == len(approaches)
    steps = sim.truth_steps()
    d = room.query(steps["pose"][:, :2])[0]
    assert d.min() > -1e-6
    events, stats = detect_events(sim.imu())
    assert len(events) == len(approaches), stats.as_dict()
    for c, ev in zip(sim.contacts, events):
        assert abs(ev.t - c["t"]) <= 0.12 * stop_time + 0.0025, (ev.t - c["t"])
        ang = math.degrees(math.acos(min(1.0, float(_body_normal(sim, c) @ ev.direction))))
        assert ang <= 1.5
        assert 0.0 < ev.direction_sigma < math.radians(5.0)


def test_soft_bumper_stage_is_part_of_the_onset(room):
    """A soft two-stage pulse (75 ms): the bumper lobe lies near the lobe fraction of the chassis lobe; the
    onset walked back to the pulse's foot is within 10 ms of the first touch, the lobe-fraction crossing
    alone is a median 12 ms or more late."""
    cfg = replace(SimConfig(), impact_shape="two-stage", stop_time=0.075)
    sim = _bumps(room, cfg)
    imu = sim.imu()
    walked, _ = detect_events(imu)
    crossing, _ = detect_events(imu, DetectionConfig(onset_noise_k=0.0, onset_lookback=0.02))
    true_t = np.array([c["t"] for c in sim.contacts])
    err_w = np.array([e.t for e in walked]) - true_t
    err_c = np.array([e.t for e in crossing]) - true_t
    assert np.all(np.abs(err_w) <= 0.010), err_w
    assert np.median(err_c) >= 0.012 and np.median(err_c - err_w) > 0.008, (err_c, err_w)


def test_rebound_is_one_contact(room):
    """A spring-damper bumper with restitution 0.3 and a gentle drive (0.6 m/s^2): the robot bounces off
    the wall and meets it again 0.3-0.4 s later. The simulator logs one contact per bump; the detector
    sees the second pulse (without the rebound rule it is a second event) and rejects it as a rebound."""
    cfg = replace(SimConfig(), impact_shape="spring-damper", restitution=0.3, stop_time=0.06, max_lin_acc=0.6)
    sim = _bumps(room, cfg, APPROACHES[:2])
    assert len(sim.contacts) == 2
    # the robot really moved away from the wall after the first pulse
    steps = sim.truth_steps()
    c = sim.contacts[0]
    k0 = int(round((c["t"] - cfg.t0) * cfg.physics_rate_hz))
    vn = steps["velocity"][k0 : k0 + 300] @ np.array([c["nx"], c["ny"]])
    assert vn.max() > 0.25 * c["speed"]
    events, stats = detect_events(sim.imu())
    assert len(events) == 2
    assert sum(v for k, v in stats.rejected.items() if k.startswith("rebound")) == 2
    naive, _ = detect_events(sim.imu(), DetectionConfig(rebound_window=0.0))
    assert len(naive) == 4  # the test sees real second pulses


def test_a_deliberate_second_bump_of_the_same_wall_is_kept(room):
    """The default robot bumps the room's x = 0 wall at 0.3 m/s, backs off for 0.2 s and bumps it again at 0.12 m/s
    about 0.5 s later: same direction, less than 0.7 of the impulse, within the rebound window, so the rebound rule's
    three tests alone would drop it (checked with a huge ``rebound_backoff``); the velocity change away from the
    wall between the two (the back-off, about 0.1 m/s, against 0 for a bounce) keeps it a contact of its own."""
    sim = Simulator(room, SimConfig(), rng=3, start_pose=(START[0], START[1], 0.4))
    sim.stop(1.0)
    for vx, steps in ((-0.3, 400), (-0.12, 200)):
        n0 = len(sim.contacts)
        for _ in range(steps):
            sim.step_command(*_body(sim, vx, 0.0), 0.0, 0.02)
            if len(sim.contacts) > n0:
                break
        if n0 == 0:
            for _ in range(10):  # back off 0.2 s
                sim.step_command(*_body(sim, 0.1, 0.0), 0.0, 0.02)
    sim.step_command(*_body(sim, -0.12, 0.0), 0.0, 0.2)
    sim.stop(0.5)
    true_t = np.array([c["t"] for c in sim.contacts])
    assert len(true_t) == 2 and 0.4 < true_t[1] - true_t[0] < 0.6, true_t
    cfg = DetectionConfig()
    events, stats = detect_events(sim.imu(), cfg)
    assert len(events) == 2 and not stats.rejected, stats.rejected
    assert np.all(np.abs(np.array([e.t for e in events]) - true_t) < 0.01)
    a, b = events
    assert b.t - a.t_end <= cfg.rebound_window and float(a.direction @ b.direction) >= math.cos(cfg.rebound_angle)
    assert b.impulse <= cfg.rebound_ratio * a.impulse
    old, old_stats = detect_events(sim.imu(), replace(cfg, rebound_backoff=1e9))
    assert len(old) == 1 and sum(v for k, v in old_stats.rejected.items() if k.startswith("rebound")) == 1


@pytest.fixture(scope="module")
def offset_runs():
    """One seeded bump tour on the room twice: IMU on the odometry clock, and IMU stamps 15 ms late."""
    from graphbounce.sim.scenarios import TourConfig, run_scenario

    tour = TourConfig(bumps=4, close_passes=1, radius=4.0)
    return {off: run_scenario("bump-tour", 1, robot=replace(PROFILES["default"], imu_time_offset=off), tour=tour) for off in (0.0, 0.015)}


def test_imu_clock_offset_is_measured_and_aligned(offset_runs):
    """The offset is found from the gyro against the odometry's yaw rate within 1 ms; a run without one
    is left alone; aligned contacts land within 1 ms of those of the run without offset."""
    late, ref = offset_runs[0.015], offset_runs[0.0]
    delta, f = imu_clock_offset(late)
    assert abs(delta - 0.015) < 0.001 and f > 100.0
    d0, f0 = imu_clock_offset(ref)
    assert abs(d0) < 0.001
    assert align_imu_clock(ref)[1] == 0.0
    aligned, applied = align_imu_clock(late)
    assert applied == pytest.approx(delta) and aligned.meta[CLOCK_META_KEY] == applied
    assert align_imu_clock(aligned)[1] == applied and align_imu_clock(aligned)[0] is aligned  # not applied twice
    a = resolve_contacts(late, "imu").contacts
    b = resolve_contacts(ref, "imu").contacts
    assert len(a) == len(b) >= 4
    assert np.max(np.abs(a.t - b.t)) < 0.001


def _odometry_yaw(run, lag: float, rho: float, sigma: float, seed: int = 0):
    """``run`` with its odometry yaw delayed by ``lag`` (s) and an AR(1) yaw-rate error (coefficient ``rho``
    per message, innovation ``sigma`` rad/s) added: a wheel heading's lag and its serially correlated
    error (slip in turns)."""
    od = run.odom
    t = od.t
    yaw = np.interp(t - lag, t, np.unwrap(od.pose[:, 2]))
    rng = np.random.default_rng(seed)
    e = np.zeros(len(t))
    for i in range(1, len(t)):
        e[i] = rho * e[i - 1] + sigma * rng.standard_normal()
    pose = od.pose.copy()
    pose[:, 2] = yaw + np.cumsum(e * np.diff(t, prepend=t[0]))
    return replace(run, odom=replace(od, pose=pose))


def test_imu_clock_offset_f_test_counts_correlated_residuals_once(offset_runs, monkeypatch):
    """A run without a clock offset whose odometry yaw lags by 4 ms with an AR(1) yaw-rate error (0.95 per message):
    the fit finds the 4 ms, but its F statistic over the effective number of intervals stays below CLOCK_MIN_F, so the
    run is not aligned (counting every interval as independent, F is 143 and the run was shifted by 4 ms); the same
    error on the 15 ms late run still gives the offset within 0.5 ms with F far above the bar."""
    import graphbounce.contacts as contacts_mod
    from graphbounce.contacts import CLOCK_MIN_F

    lagged = _odometry_yaw(offset_runs[0.0], 0.004, 0.95, 0.003)
    delta, f = imu_clock_offset(lagged)
    assert abs(delta + 0.004) < 0.001 and f < CLOCK_MIN_F, (delta, f)
    assert align_imu_clock(lagged)[1] == 0.0
    late = _odometry_yaw(offset_runs[0.015], 0.0, 0.95, 0.003)
    d15, f15 = imu_clock_offset(late)
    assert abs(d15 - 0.015) < 0.0005 and f15 > 4 * CLOCK_MIN_F, (d15, f15)
    monkeypatch.setattr(contacts_mod, "effective_samples", lambda r: float(np.asarray(r).size))
    assert imu_clock_offset(lagged)[1] > 4 * CLOCK_MIN_F  # every interval independent: the lag looked like a clock


def test_imu_clock_offset_does_not_move_the_batch_pose(offset_runs):
    """15 ms late IMU stamps move the batch estimate by at most 3 mm anywhere (and its APE RMSE by 0.5 mm): the
    contacts it uses are within 1 ms of the on-time run's; without the alignment they are 15 ms late. (The
    unaligned run's APE RMSE is not asserted: the calibration restarts' basin changes on this run are larger than
    the clock's ~2 mm.)"""
    from graphbounce.evaluation import evaluate_estimate
    from graphbounce.methods import localize

    ref, late = offset_runs[0.0], offset_runs[0.015]
    esdf = build_esdf(load_map(ref.meta["map"]), robot_radius=0.2)
    e0 = localize(ref, esdf, "batch", {"seed": 1})
    e1 = localize(late, esdf, "batch", {"seed": 1})
    raw = replace(late, meta={**late.meta, CLOCK_META_KEY: 0.0})  # alignment switched off
    e2 = localize(raw, esdf, "batch", {"seed": 1})
    moved = np.hypot(*(e1.pose[:, :2] - e0.pose[:, :2]).T)
    assert moved.max() < 0.003
    r0, r1 = (float(evaluate_estimate(e, ref.ground_truth).stats["rmse"]) for e in (e0, e1))
    assert abs(r1 - r0) < 0.0005
    t0, t1, t2 = (np.array([c["t"] for c in e.extras["contacts"]]) for e in (e0, e1, e2))
    assert len(t0) == len(t1) == len(t2) >= 4
    assert np.max(np.abs(t1 - t0)) < 0.001
    assert np.all(np.abs(t2 - t0 - 0.015) < 0.002), t2 - t0
    assert e1.extras["imu_clock_offset_s"] == pytest.approx(0.015, abs=0.001) and e2.extras["imu_clock_offset_s"] == 0.0


def test_imu_clock_alignment_reaches_the_filters(offset_runs):
    """The run is aligned where it enters estimation (``methods.localize``), so the EKF on the 15 ms late run
    (the gyro it integrates, its heading decision and its contacts) equals the on-time run's within 2 mm
    anywhere (0.16 mm measured; 19.8 mm when only the contacts were aligned, 86 mm with nothing aligned)."""
    from graphbounce.methods import localize

    ref, late = offset_runs[0.0], offset_runs[0.015]
    esdf = build_esdf(load_map(ref.meta["map"]), robot_radius=0.2)
    e0 = localize(ref, esdf, "ekf", {"seed": 1})
    e1 = localize(late, esdf, "ekf", {"seed": 1})
    assert e1.extras["imu_clock_offset_s"] == pytest.approx(0.015, abs=0.001)
    assert np.max(np.hypot(*(e1.pose[:, :2] - e0.pose[:, :2]).T)) < 0.002


def test_lever_arm_adds_the_turning_accelerations(room):
    """An IMU 0.1 m ahead of the centre, robot turning on the spot at w: it reads -w^2 * 0.1 along x (centripetal)."""
    base = replace(SimConfig().noiseless(), ring_ratio=0.0)
    runs = {}
    for arm in ((0.0, 0.0), (0.1, 0.0)):
        sim = Simulator(room, replace(base, imu_lever_arm=arm), rng=0, start_pose=(1.5, 1.5, 0.0))
        sim.step_command(0.0, 0.0, 1.0, 3.0)
        runs[arm] = sim.imu()
    a0, a1 = runs[(0.0, 0.0)], runs[(0.1, 0.0)]
    steady = (a1.t - a1.t[0] > 1.5)
    assert np.allclose(a1.acc[steady, 0] - a0.acc[steady, 0], -0.1 * 1.0**2, atol=1e-6)
    assert np.allclose(a1.acc[steady, 1] - a0.acc[steady, 1], 0.0, atol=1e-6)
    # while spinning up (3 rad/s^2) the tangential term 3 * 0.1 shows along y
    ramp = (a1.t - a1.t[0] > 0.05) & (a1.t - a1.t[0] < 0.3)
    assert np.allclose(a1.acc[ramp, 1] - a0.acc[ramp, 1], 0.3, atol=0.02)


def test_named_profiles_and_old_draws_are_unchanged(room):
    """Runs of the named profiles and of the draws below VARIANT_FIRST_SEED are bit-identical to the
    simulator before the variant fields (values recorded from it), and those draws keep every variant
    field at its default."""
    golden = {  # sum of IMU acc x+y, last odometry x, last true y, contacts, first contact stamp
        "default": (217.17901903069298, -0.9618013882305407, 1.7707818460521045, 1, 1700000004.475),
        "create3": (47.05433253870429, -0.9584879056462199, 1.4732157469821987, 1, 1700000004.461),
        "random-5": (517.7539972110114, -0.9586935245944698, 1.7707818460521063, 1, 1700000004.46),
    }
    for name, cfg, drive in (("default", SimConfig(), "omni"), ("create3", PROFILES["create3"].sim_config(), "diff"),
                             ("random-5", random_robot(5).sim_config(), "omni")):
        sim = Simulator(room, cfg, rng=7, start_pose=(1.5, 1.5, 0.0), drive=drive)
        sim.stop(0.5)
        sim.step_command(-0.3, 0.05, 0.0, 6.0)
        sim.step_command(0.2, 0.0, -0.3, 1.0)
        run = sim.to_run()
        got = (float(run.imu.acc[:, :2].sum()), float(run.odom.pose[-1, 0]), float(run.ground_truth.pose[-1, 1]),
               len(sim.contacts), sim.contacts[0]["t"])
        assert got == golden[name], name
    d = RobotModel()
    variant = ("impact_shape", "restitution", "imu_time_offset", "imu_stamp_jitter", "imu_lever_x", "imu_lever_y",
               "odom_covariance", "odom_topic", "imu_topic", "storage")
    for k in range(VARIANT_FIRST_SEED):
        r = random_robot(k)
        assert all(getattr(r, f) == getattr(d, f) for f in variant), k
    for p in PROFILES.values():
        assert all(getattr(p, f) == getattr(d, f) for f in variant), p.name


def test_variant_draws_cover_the_shapes_and_round_trip():
    """random-9 .. random-13 cover every impact shape; the variant fields are within their ranges, the
    other fields are those of the draw without them, and a draw round-trips through meta.json."""
    draws = [random_robot(k) for k in range(VARIANT_FIRST_SEED, VARIANT_FIRST_SEED + 8)]
    assert {r.impact_shape for r in draws[:5]} == set(IMPACT_SHAPES)
    assert len({r.storage for r in draws}) == 3 and len({r.odom_topic for r in draws}) > 1
    for r in draws:
        assert abs(r.imu_time_offset) <= 0.02 and 0.0 <= r.imu_stamp_jitter <= min(0.002, 0.3 / r.imu_rate_hz)
        assert math.hypot(r.imu_lever_x, r.imu_lever_y) <= 0.1 + 1e-9
        assert (r.restitution > 0) == (r.impact_shape == "spring-damper") or r.restitution == 0.0
        meta = r.to_meta()
        meta["scale_error_limit"] = meta["scale_error_limit"] if meta["scale_error_limit"] is not None else math.inf
        assert RobotModel(**meta) == r
        assert robot_from_dict({k: v for k, v in r.to_meta().items() if k != "name"}, "x", "t") == replace(r, name="x")


@pytest.mark.parametrize("field,value", [
    ("impact_shape", "square"), ("restitution", 1.5), ("imu_stamp_jitter", 0.01), ("imu_time_offset", 2.0),
    ("storage", "zip"), ("odom_topic", "odom"), ("odom_covariance", "yes"),
])
def test_bad_variant_fields_are_config_errors(field, value):
    with pytest.raises(ConfigError, match=field):
        RobotModel(**{field: value})


def test_bad_sim_config_fields_are_config_errors():
    for kw in ({"impact_shape": "square"}, {"restitution": -0.1}, {"imu_stamp_jitter": 0.005}, {"imu_lever_arm": (0.1,)}):
        with pytest.raises(ConfigError, match=next(iter(kw))):
            SimConfig(**kw)


@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_variant_topics_storage_and_covariance_round_trip(tmp_path, room, storage):
    """A run written as a variant robot writes it (other topic names, ROS 1 or sqlite3, odometry covariance)
    reads back with the default topic names (found by type), and the odometry messages carry the covariance."""
    from rosbags.highlevel import AnyReader

    from graphbounce.io.bags import read_run, write_run

    robot = replace(PROFILES["default"], odom_topic="/wheel/odom", imu_topic="/imu/data_raw", odom_covariance=True, storage=storage)
    sim = Simulator(room, robot.sim_config(), rng=1, start_pose=(1.5, 1.5, 0.0))
    sim.step_command(0.2, 0.0, 0.3, 2.0)
    run = sim.to_run({"robot": robot.to_meta(), "odom_covariance": robot.odom_covariance_diag()})
    out = tmp_path / ("run.bag" if storage == "ros1" else "run")
    path = write_run(run, out, storage="mcap" if storage == "ros1" else storage, ros1=storage == "ros1",
                     odom_topic=robot.odom_topic, imu_topic=robot.imu_topic)
    back = read_run(path)
    assert np.array_equal(back.odom.t, run.odom.t) and np.allclose(back.odom.pose[:, :2], run.odom.pose[:, :2], atol=0)
    assert np.array_equal(back.imu.acc, run.imu.acc)
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/wheel/odom")
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
    cov = np.asarray(msg.twist.covariance).reshape(6, 6)
    sv = (SimConfig().odom_vel_noise * robot.odom_noise_scale) ** 2
    assert cov[0, 0] == pytest.approx(sv) and cov[5, 5] > 0 and cov[0, 1] == 0.0
