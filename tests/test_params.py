"""Robot profiles (params files): round trip, errors, overrides, construction-time validation, CLI wiring."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from graphbounce.cli import main
from graphbounce.core.noise import OdometryNoise
from graphbounce.detection import DetectionConfig
from graphbounce.errors import ConfigError
from graphbounce.filters.dead_reckoning import DeadReckoningConfig
from graphbounce.filters.ekf import EKFConfig
from graphbounce.filters.pf import PFConfig
from graphbounce.nav.loop import NavConfig
from graphbounce.params import (
    Profile,
    RobotConfig,
    TopicsConfig,
    apply_overrides,
    dump_yaml,
    load_profile,
    profile_from_data,
    shipped_profiles,
    to_dict,
)
from graphbounce.smoother.config import SmootherConfig
from planner import PlannerConfig, RoadmapConfig


def _write(tmp_path: Path, text: str, name: str = "robot.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _odd_profile() -> Profile:
    """A profile that differs from the defaults in every kind of value (nested, inf, null, tuple, bool, int, enum)."""
    return apply_overrides(Profile(), [
        "robot.radius=0.33", "robot.drive=diff", "robot.heading_source=wheels", "robot.name=odd",
        "topics.bumper=/bumper", "odometry_noise.xy_per_sqrt_m=0.0712",
        "smoother.lag=7", "smoother.robust=null", "smoother.contact_gate=.inf", "smoother.calib_sigmas=[0.1, 0.2, 0.3, 0.01]",
        "smoother.calibrated_noise.yaw_per_sqrt_s=0.00123", "smoother.batch_incremental=fixed-lag", "smoother.calibration=false",
        "filters.pf.n_particles=321", "filters.ekf.sigma_d=0.041", "filters.odom.initial_sigma_xy=0.07",
        "planner.roadmap.bounce_spacing=0.45", "planner.search=alg1", "nav.noise_scale_bounds=[0.25, 100]", "nav.threshold=0.31",
        "detection.threshold=3.5",
    ])


# --- round trip ------------------------------------------------------------------------------------


def test_yaml_round_trip_default_and_modified(tmp_path: Path) -> None:
    for prof in (Profile(), _odd_profile()):
        text = dump_yaml(prof)
        back = load_profile(_write(tmp_path, text))
        assert back == prof
        assert dump_yaml(back) == text
    odd = _odd_profile()
    assert odd.smoother.contact_gate == math.inf and odd.smoother.robust is None
    assert odd.smoother.calib_sigmas == (0.1, 0.2, 0.3, 0.01)
    assert odd.nav.noise_scale_bounds == (0.25, 100.0)
    assert odd.planner.roadmap.bounce_spacing == 0.45 and odd.filters.pf.n_particles == 321


def _leaf_and_section_keys(data: object, prefix: str = "") -> list[str]:
    out: list[str] = []
    for k, v in to_dict(data).items():
        out.append(prefix + k)
        if isinstance(v, dict):
            sub = getattr(data, k)
            out += _leaf_and_section_keys(sub, prefix + k + ".")
    return out


def test_dump_has_a_comment_with_units_on_every_key() -> None:
    text = dump_yaml(Profile())
    keys = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert len(keys) == len(_leaf_and_section_keys(Profile()))
    missing = [ln for ln in keys if "  # " not in ln]
    assert missing == []
    assert "  radius: 0.2  # robot radius (m)" in text
    assert "lag: 60.0  # fixed-lag smoother window (s)" in text
    assert "xy_per_sqrt_m: 0.035  # position random walk per distance, m/sqrt(m)" in text


def test_params_json_parses_and_matches(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["params", "--params", "turtlebot3", "--set", "smoother.contact_gate=.inf", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    expected = apply_overrides(load_profile("turtlebot3"), ["smoother.contact_gate=.inf"])
    assert data == to_dict(expected)
    assert data["robot"]["radius"] == 0.105 and data["smoother"]["contact_gate"] == "inf"
    assert profile_from_data(data, "json") == expected
    # the YAML form reads back through --params to the same JSON
    assert main(["params", "--params", "turtlebot3", "--set", "smoother.contact_gate=.inf"]) == 0
    f = _write(tmp_path, capsys.readouterr().out, "eff.yaml")
    assert main(["params", "--params", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == data


# --- errors ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("smoother:\n  lagg: 5\n", "smoother.lagg: unknown key; did you mean 'lag'?"),
        ("bogus: 1\n", "bogus: unknown key; expected one of robot, topics"),
        ("smoother:\n  noise: {xy_per_sqrt_m: 1}\n", "smoother.noise: unknown key; set the odometry_noise section instead"),
        ("smoother:\n  lag: five\n", "smoother.lag: expected a number (s), got 'five'"),
        ("nav:\n  max_replans: 2.5\n", "nav.max_replans: expected an integer, got 2.5"),
        ("smoother:\n  calib_sigmas: [1, 2]\n", "smoother.calib_sigmas: expected a list of 4 numbers, got [1, 2]"),
        ("smoother:\n  calibration: 'yes'\n", "smoother.calibration: expected true or false"),
        ("smoother: 3\n", "smoother: expected a mapping"),
        ("filters:\n  pf:\n    ess_fraction: 1.5\n", "filters.pf.ess_fraction must be in (0, 1], got 1.5"),
        ("smoother:\n  lag: -1\n", "smoother.lag must be > 0 (s)"),
        ("smoother:\n  calibrated_noise:\n    xy_per_sqrt_m: -0.1\n", "smoother.calibrated_noise.xy_per_sqrt_m must be >= 0"),
        ("planner:\n  roadmap:\n    check_step_cells: 0.7\n", "planner.roadmap.check_step_cells must be in (0, 0.5)"),
        ("robot:\n  drive: tank\n", "robot.drive must be one of 'diff', 'omni', got 'tank'"),
        ("smoother:\n  robust: hubr\n", "smoother.robust must be one of 'huber', 'cauchy', null, got 'hubr'"),
        ("nav:\n  noise_scale0: 0.1\n", "nav.noise_scale0 must be in [0.5, 400]"),
        ("topics:\n  odom: odom\n", "topics.odom must be a topic name starting with '/'"),
        ("smoother:\n  lag: [1\n", "not valid YAML (line 3: expected ',' or ']'"),
    ],
)
def test_file_errors_are_one_line_naming_file_and_key(tmp_path: Path, text: str, expected: str) -> None:
    f = _write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_profile(f)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(str(f) + ": ")
    assert expected in msg


def test_missing_file_names_the_shipped_profiles() -> None:
    with pytest.raises(ConfigError, match=r"no-such-robot: no such params file or shipped profile \(shipped: create3, default"):
        load_profile("no-such-robot")


def test_cli_error_exits_1_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["params", "--set", "filters.ekf.sigma_d=0"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "graphbounce params: error: --set: filters.ekf.sigma_d must be > 0, got 0.0"


# --- overrides -------------------------------------------------------------------------------------


def test_overrides_apply_on_top_of_the_file_and_later_wins() -> None:
    base = load_profile("create3")
    p = apply_overrides(base, ["smoother.lag=5", "smoother.lag=6", "filters.pf.state=position", "topics.bumper=null",
                               "smoother.calibrated_noise.xy_per_sqrt_m=0.004"])
    assert p.smoother.lag == 6.0 and isinstance(p.smoother.lag, float)
    assert p.filters.pf.state == "position"
    assert p.topics.bumper is None
    assert p.smoother.calibrated_noise.xy_per_sqrt_m == 0.004
    assert p.smoother.calibrated_noise.xy_per_sqrt_s == base.smoother.calibrated_noise.xy_per_sqrt_s
    assert p.robot == base.robot and p.detection.window == 0.05  # untouched keys keep the file's values
    assert apply_overrides(base, []) is base


@pytest.mark.parametrize(
    "item, expected",
    [
        ("smoother.lag", "--set smoother.lag: expected SECTION.KEY=VALUE"),
        ("smoother..lag=3", "expected SECTION.KEY=VALUE"),
        ("smoother.lagg=3", "--set: smoother.lagg: unknown key; did you mean 'lag'?"),
        ("smoother.lag=[1", "--set smoother.lag: value '[1' is not a YAML scalar or list"),
        ("smoother.free_space=nearby", "--set: smoother.free_space must be one of 'none', 'near', 'all', got 'nearby'"),
    ],
)
def test_override_errors(item: str, expected: str) -> None:
    with pytest.raises(ConfigError) as exc:
        apply_overrides(Profile(), [item])
    assert expected in str(exc.value)


# --- one odometry noise, one detector ----------------------------------------------------------------


def test_odometry_noise_is_shared_by_every_consumer() -> None:
    p = apply_overrides(Profile(), ["odometry_noise.xy_per_sqrt_m=0.07", "odometry_noise.yaw_per_sqrt_m=0.03", "detection.threshold=3.0"])
    n = p.odometry_noise
    assert n == OdometryNoise(xy_per_sqrt_m=0.07, yaw_per_sqrt_m=0.03)
    assert p.smoother.noise == n and p.planner.noise == n
    assert p.filters.ekf.noise == n and p.filters.pf.noise == n and p.filters.odom.noise == n
    assert p.smoother.detection == p.detection == DetectionConfig(threshold=3.0)
    # a Profile built in Python with a stray section noise is brought back to the one noise
    q = Profile(smoother=SmootherConfig(noise=OdometryNoise(xy_per_sqrt_m=0.5)), odometry_noise=n)
    assert q.smoother.noise == n
    # the smoother's white residual after calibration is its own key, not the shared noise
    assert p.smoother.calibrated_noise == SmootherConfig().calibrated_noise


def test_navigate_sim_rejects_a_planner_with_other_noise() -> None:
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.nav.sim_robot import navigate_sim
    from planner.api import BouncePlanner

    esdf = build_esdf(load_map(Path(__file__).resolve().parents[1] / "graphbounce" / "data" / "maps" / "paper_room.yaml"), robot_radius=0.2)
    planner = BouncePlanner(esdf, PlannerConfig(noise=OdometryNoise(xy_per_sqrt_m=0.07), roadmap=RoadmapConfig(bounce_spacing=2.0, free_spacing=2.0)))
    with pytest.raises(ConfigError, match="planner's odometry noise .* differs from the estimator's"):
        navigate_sim(esdf, (0.0, 0.0, 0.0), (1.0, 1.0), planner=planner)


# --- every config validates itself at construction ---------------------------------------------------


@pytest.mark.parametrize(
    "cls, kwargs, field",
    [
        (SmootherConfig, {"robust": "hubr"}, "SmootherConfig.robust"),
        (SmootherConfig, {"free_space": "nearby"}, "SmootherConfig.free_space"),
        (SmootherConfig, {"batch_optimizer": "newton"}, "SmootherConfig.batch_optimizer"),
        (SmootherConfig, {"batch_incremental": "fixedlag"}, "SmootherConfig.batch_incremental"),
        (SmootherConfig, {"hypothesis_optimizer": "LM"}, "SmootherConfig.hypothesis_optimizer"),
        (SmootherConfig, {"contact_distance_sigma": 0.0}, "SmootherConfig.contact_distance_sigma"),
        (SmootherConfig, {"lag": math.nan}, "SmootherConfig.lag"),
        (SmootherConfig, {"outlier_max_fraction": 1.5}, "SmootherConfig.outlier_max_fraction"),
        (SmootherConfig, {"calib_sigmas": (0.1, 0.1, 0.1)}, "SmootherConfig.calib_sigmas"),
        (SmootherConfig, {"relinearize_skip": 0}, "SmootherConfig.relinearize_skip"),
        (OdometryNoise, {"xy_per_sqrt_m": -0.01}, "OdometryNoise.xy_per_sqrt_m"),
        (OdometryNoise, {"yaw_per_sqrt_s": math.inf}, "OdometryNoise.yaw_per_sqrt_s"),
        (DetectionConfig, {"lobe_fraction": 1.2}, "DetectionConfig.lobe_fraction"),
        (EKFConfig, {"contact_source": "imu2"}, "EKFConfig.contact_source"),
        (EKFConfig, {"iterations": 0}, "EKFConfig.iterations"),
        (PFConfig, {"state": "poses"}, "PFConfig.state"),
        (PFConfig, {"noise_scale": 0.0}, "PFConfig.noise_scale"),
        (DeadReckoningConfig, {"initial_sigma_xy": -1.0}, "DeadReckoningConfig.initial_sigma_xy"),
        (NavConfig, {"speed": 0.0}, "NavConfig.speed"),
        (NavConfig, {"relax_factor": 0.9}, "NavConfig.relax_factor"),
        (NavConfig, {"noise_scale_bounds": (2.0, 1.0)}, "NavConfig.noise_scale_bounds"),
        (PlannerConfig, {"search": "astar"}, "PlannerConfig.search"),
        (PlannerConfig, {"max_labels": 0}, "PlannerConfig.max_labels"),
        (RoadmapConfig, {"min_normal_norm": 1.5}, "RoadmapConfig.min_normal_norm"),
        (RobotConfig, {"heading_source": "gyro"}, "RobotConfig.heading_source"),
        (RobotConfig, {"radius": 0.0}, "RobotConfig.radius"),
        (TopicsConfig, {"imu": ""}, "TopicsConfig.imu"),
    ],
)
def test_configs_reject_bad_values_at_construction(cls: type, kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as exc:
        cls(**kwargs)
    assert str(exc.value).startswith(field + " ")


def test_defaults_construct() -> None:
    for cls in (SmootherConfig, OdometryNoise, DetectionConfig, EKFConfig, PFConfig, DeadReckoningConfig, NavConfig, PlannerConfig, Profile):
        cls()
    assert NavConfig().noise_scale0 == 1.0  # no hidden multiplier on the planner's odometry noise


# --- shipped profiles --------------------------------------------------------------------------------


def test_shipped_profiles_load_and_describe_their_robots() -> None:
    assert {"default", "turtlebot3", "create3", "omni-large"} <= set(shipped_profiles())
    assert load_profile("default") == Profile()
    tb3, c3, om = load_profile("turtlebot3"), load_profile("create3"), load_profile("omni-large.yaml")
    assert (tb3.robot.name, tb3.robot.radius, tb3.robot.drive, tb3.robot.odom_rate_hz, tb3.robot.imu_rate_hz, tb3.robot.heading_source) == (
        "turtlebot3", 0.105, "diff", 30.0, 200.0, "wheels")
    assert (c3.robot.radius, c3.robot.drive, c3.robot.odom_rate_hz, c3.robot.imu_rate_hz, c3.robot.heading_source, c3.topics.bumper) == (
        0.17, "diff", 20.0, 100.0, "gyro-fused", "/hazard_detection")
    assert (om.robot.radius, om.robot.drive, om.robot.odom_rate_hz, om.robot.imu_rate_hz, om.robot.heading_source, om.topics.bumper) == (
        0.4, "omni", 100.0, 500.0, "wheels", None)
    assert om.planner.noise == om.odometry_noise == OdometryNoise(xy_per_sqrt_m=0.05, yaw_per_sqrt_m=0.02)
    for name in shipped_profiles():
        p = load_profile(name)
        assert p.planner.speed == p.nav.speed  # the planner predicts at the speed the loop drives


def test_shipped_profiles_match_the_simulated_robots() -> None:
    """The simulator's robot zoo simulates the named profiles as this package describes them."""
    from graphbounce.sim import robots

    for name in ("default", "turtlebot3", "create3", "omni-large"):
        model, prof = robots.PROFILES[name], load_profile(name)
        for key in ("radius", "drive", "odom_rate_hz", "imu_rate_hz", "heading_source", "slip_window"):
            assert getattr(model, key) == getattr(prof.robot, key), (name, key)
        assert bool(model.bumper) == (prof.topics.bumper is not None), name


# --- the CLI uses the profile --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("params") / "run"
    assert main(["simulate", "--seed", "3", "--out", str(out), "--json"]) == 0
    return out


MAP = str(Path(__file__).resolve().parents[1] / "graphbounce" / "data" / "maps" / "paper_room.yaml")


def _localize(capsys: pytest.CaptureFixture[str], run: Path, *extra: str) -> dict:
    capsys.readouterr()
    assert main(["localize", str(run), "--map", MAP, "--method", "odom", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_localize_uses_the_profile_and_cli_flags_win(sim_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = _localize(capsys, sim_run)
    assert (base["profile"], base["robot_radius"]) == ("default", 0.2)
    tb3 = _localize(capsys, sim_run, "--params", "turtlebot3")
    assert (tb3["profile"], tb3["robot_radius"]) == ("turtlebot3", 0.105)
    flag = _localize(capsys, sim_run, "--params", "turtlebot3", "--robot-radius", "0.3")
    assert flag["robot_radius"] == 0.3
    # the odometry noise reaches the estimator: doubling its sigma quarters the distance-driven variance,
    # so the dead-reckoning NEES drops by well over half
    noisy = _localize(capsys, sim_run, "--set", "odometry_noise.xy_per_sqrt_m=0.07")
    assert noisy["nees_mean"] < 0.5 * base["nees_mean"]
    # topics come from the profile: a profile naming a topic the bag lacks fails, one line, naming it
    capsys.readouterr()
    assert main(["localize", str(sim_run), "--map", MAP, "--method", "odom", "--set", "topics.odom=/wheel_odom"]) == 1
    assert "/wheel_odom" in capsys.readouterr().err


def test_profile_dataclass_replace_keeps_noise_shared() -> None:
    p = replace(Profile(), odometry_noise=OdometryNoise(xy_per_sqrt_m=0.09))
    assert p.smoother.noise.xy_per_sqrt_m == 0.09 and p.filters.pf.noise.xy_per_sqrt_m == 0.09


def test_simulate_and_localize_with_one_profile(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A profile simulates its robot (rates, radius, hazard topic) and reads the bag back with its own topics."""
    out = tmp_path / "c3"
    assert main(["simulate", "--params", "create3", "--seed", "2", "--out", str(out), "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["robot_radius"] == 0.17
    loc = _localize(capsys, out, "--params", "create3")
    assert (loc["profile"], loc["robot_radius"]) == ("create3", 0.17)
    # 20 Hz odometry: about 20 poses per second of run
    assert abs(loc["poses"] / sim["duration_s"] - 20.0) < 0.5
    # the profile names the bumper topic the bag is read with: a wrong one fails, naming it
    capsys.readouterr()
    assert main(["localize", str(out), "--map", MAP, "--method", "odom", "--params", "create3", "--set", "topics.bumper=/bumper"]) == 1
    assert "/bumper" in capsys.readouterr().err


def test_profile_robot_defaults_are_the_simulators() -> None:
    """``params.RobotConfig`` (what estimators read) and ``sim.robots.RobotModel`` (what the simulator drives) list the
    same body and sensor fields with their own defaults; a change to one must change the other, or the default
    profile would describe a robot the default simulation is not."""
    from dataclasses import fields

    from graphbounce.sim.robots import PROFILES, RobotModel

    shared = [f.name for f in fields(RobotConfig)]
    assert {f.name for f in fields(RobotModel)} >= set(shared)
    for robot in (RobotModel(), PROFILES["default"]):
        assert {n: getattr(RobotConfig(), n) for n in shared} == {n: getattr(robot, n) for n in shared}
