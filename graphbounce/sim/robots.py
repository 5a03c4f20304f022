"""Robot models for the simulator: named profiles, random draws and profile files (the robot zoo).

A :class:`RobotModel` describes how a robot differs from another one as the estimators see it:
size and drive, sensor rates, where the odometry heading comes from, how the wheels slip at an
impact, how hard an impact is, how noisy the IMU and the odometry are, and whether a bumper /
hazard topic reports contacts. :meth:`RobotModel.sim_config` turns it into a :class:`SimConfig`.

Named profiles (:data:`PROFILES`): the robots the shipped params profiles
``graphbounce/profiles/<name>.yaml`` describe. Their radius, drive, rates, heading source, slip
window and bumper are read from those files (one source for the values); how the robot hits,
slips and how noisy it is are simulator-only fields set here: ``default`` (the simulator as
calibrated for the paper-localization scenario), ``turtlebot3`` (small, light: hard short
impacts), ``create3`` (sprung bumper: longer, softer pulses; hazard topic), ``omni-large`` (large
mecanum base: full-speed slip, long pulses, rough IMU, noisy odometry).
``random`` draws every field from a seed within the zoo ranges (:data:`RANDOM_RANGES`).

Units: m, s, Hz, m/s^2, rad/s; scale errors and sigmas are fractions.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from graphbounce.errors import ConfigError
from graphbounce.sim.config import SimConfig
from graphbounce.sim.impacts import IMPACT_SHAPES

DRIVES = ("omni", "diff")
STORAGES = ("mcap", "sqlite3", "ros1")
HEADING_SOURCES = ("wheels", "gyro-fused")
SLIP_MODES = ("decaying", "full")

#: Zoo ranges (inclusive) of the fields ``random`` draws; rates are drawn from the listed values.
RANDOM_RANGES: dict[str, Any] = {
    "radius": (0.1, 0.4),
    "drive": DRIVES,
    "odom_rate_hz": (10.0, 20.0, 25.0, 30.0, 40.0, 50.0, 62.5, 100.0),
    "imu_rate_hz": (100.0, 200.0, 250.0, 400.0, 500.0, 1000.0),
    "heading_source": HEADING_SOURCES,
    "slip_window": (0.0, 0.3),
    "slip_mode": SLIP_MODES,
    "stop_time": (0.01, 0.08),
    "imu_acc_noise": (0.02, 0.4),  # log-uniform
    "imu_vibration": (0.0, 1.0),
    "wheel_scale_sigma": (0.0, 0.02),
    "lateral_scale_sigma": (0.0, 0.02),
    "yaw_scale_sigma": (0.0, 0.02),
    "scale_error_limit": 0.04,
    "odom_noise_scale": (0.3, 5.0),  # log-uniform
    "gyro_bias_sigma": (0.0005, 0.004),
    "bumper": (False, True),
}


@dataclass(frozen=True)
class RobotModel:
    """A simulated robot. Defaults reproduce ``SimConfig()`` with a 0.2 m omni robot.

    Attributes:
        name: profile name (``default``, ``turtlebot3``, ..., ``random``, or a file's stem).
        radius: robot radius (m).
        drive: ``omni`` (mecanum, holonomic) or ``diff`` (differential drive).
        odom_rate_hz: odometry message rate (Hz).
        imu_rate_hz: IMU sample rate (Hz).
        heading_source: ``gyro-fused`` (the odometry yaw rate is the gyro's, with its bias and a
            scale error) or ``wheels`` (yaw rate from the wheel speeds: scale error and wheel noise,
            no gyro bias). The IMU gyro always carries the bias.
        slip_window: how long the wheels keep turning into the obstacle after an impact (s; 0: no slip).
        slip_mode: ``decaying`` (the slipping normal speed falls linearly to 0 over the window) or
            ``full`` (the wheels keep their speed into the obstacle until the window ends).
        stop_time: impact pulse length (s): half-sine deceleration of the normal velocity.
        imu_acc_noise: white accelerometer noise per sample (m/s^2).
        imu_vibration: extra white XY accelerometer noise per m/s of speed (m/s^2 per m/s).
        wheel_scale_sigma, lateral_scale_sigma, yaw_scale_sigma: 1-sigma per-run scale errors (fractions).
        scale_error_limit: drawn scale errors are clipped to +-this (fraction; inf: no clipping).
        odom_noise_scale: multiplier of the simulator's white odometry noise (velocity and yaw rate).
        gyro_bias_sigma: 1-sigma per-run gyro z bias (rad/s).
        bumper: the robot has a bumper/hazard contact topic (written as ``/hazard_detection``).
        impact_shape: the impact pulse's shape (:data:`graphbounce.sim.impacts.IMPACT_SHAPES`).
        restitution: rebound speed over approach speed of a ``spring-damper`` impact (0-1).
        imu_time_offset: constant offset of the IMU stamps against the odometry (s; > 0: late).
        imu_stamp_jitter: white jitter of the IMU stamps (s, uniform in +-this).
        imu_lever_x, imu_lever_y: the IMU's position in ``base_link`` (m).
        odom_covariance: the odometry messages carry a (diagonal) pose and twist covariance.
        odom_topic, imu_topic: topic names the run is written with.
        storage: bag storage the run is written as: ``mcap``, ``sqlite3`` (ROS 2) or ``ros1``.
    """

    name: str = "default"
    radius: float = 0.2
    drive: str = "omni"
    odom_rate_hz: float = 50.0
    imu_rate_hz: float = 400.0
    heading_source: str = "gyro-fused"
    slip_window: float = 0.06
    slip_mode: str = "decaying"
    stop_time: float = 0.02
    imu_acc_noise: float = 0.15
    imu_vibration: float = 0.6
    wheel_scale_sigma: float = 0.015
    lateral_scale_sigma: float = 0.026
    yaw_scale_sigma: float = 0.013
    scale_error_limit: float = math.inf
    odom_noise_scale: float = 1.0
    gyro_bias_sigma: float = 0.002
    bumper: bool = False
    impact_shape: str = "half-sine"
    restitution: float = 0.0
    imu_time_offset: float = 0.0
    imu_stamp_jitter: float = 0.0
    imu_lever_x: float = 0.0
    imu_lever_y: float = 0.0
    odom_covariance: bool = False
    odom_topic: str = "/odom"
    imu_topic: str = "/imu"
    storage: str = "mcap"

    def __post_init__(self) -> None:
        where = f"robot '{self.name}'"
        if self.drive not in DRIVES:
            raise ConfigError(f"{where}: drive must be one of {list(DRIVES)}, got {self.drive!r}")
        if self.heading_source not in HEADING_SOURCES:
            raise ConfigError(f"{where}: heading_source must be one of {list(HEADING_SOURCES)}, got {self.heading_source!r}")
        if self.slip_mode not in SLIP_MODES:
            raise ConfigError(f"{where}: slip_mode must be one of {list(SLIP_MODES)}, got {self.slip_mode!r}")
        for name in ("bumper", "odom_covariance"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{where}: {name} must be true or false, got {getattr(self, name)!r}")
        if self.impact_shape not in IMPACT_SHAPES:
            raise ConfigError(f"{where}: impact_shape must be one of {list(IMPACT_SHAPES)}, got {self.impact_shape!r}")
        if self.storage not in STORAGES:
            raise ConfigError(f"{where}: storage must be one of {list(STORAGES)}, got {self.storage!r}")
        for name in ("odom_topic", "imu_topic"):
            v = getattr(self, name)
            if not (isinstance(v, str) and v.startswith("/") and len(v) > 1):
                raise ConfigError(f"{where}: {name} must be a topic name starting with '/', got {v!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("float",) or isinstance(v, float):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ConfigError(f"{where}: {f.name} must be a number, got {v!r}")
                if math.isnan(v) or (math.isinf(v) and f.name != "scale_error_limit"):
                    raise ConfigError(f"{where}: {f.name} must be finite, got {v}")
        if not (0.01 <= self.radius <= 2.0):
            raise ConfigError(f"{where}: radius must be in [0.01, 2] m, got {self.radius}")
        if not (1.0 <= self.odom_rate_hz <= 500.0):
            raise ConfigError(f"{where}: odom_rate_hz must be in [1, 500] Hz, got {self.odom_rate_hz}")
        if not (50.0 <= self.imu_rate_hz <= 2000.0):
            raise ConfigError(f"{where}: imu_rate_hz must be in [50, 2000] Hz, got {self.imu_rate_hz}")
        if not (0.0 <= self.slip_window <= 2.0):
            raise ConfigError(f"{where}: slip_window must be in [0, 2] s, got {self.slip_window}")
        if not (0.002 <= self.stop_time <= 0.5):
            raise ConfigError(f"{where}: stop_time must be in [0.002, 0.5] s, got {self.stop_time}")
        if not (self.scale_error_limit > 0):
            raise ConfigError(f"{where}: scale_error_limit must be > 0 (inf: no limit), got {self.scale_error_limit}")
        if not (self.odom_noise_scale >= 0):
            raise ConfigError(f"{where}: odom_noise_scale must be >= 0, got {self.odom_noise_scale}")
        if not (0.0 <= self.restitution <= 1.0):
            raise ConfigError(f"{where}: restitution must be in [0, 1], got {self.restitution}")
        if not (0.0 <= self.imu_stamp_jitter <= 0.45 / self.imu_rate_hz):
            raise ConfigError(f"{where}: imu_stamp_jitter must be in [0, 0.45 / imu_rate_hz] s, got {self.imu_stamp_jitter}")
        if abs(self.imu_time_offset) > 1.0:
            raise ConfigError(f"{where}: imu_time_offset must be within +-1 s, got {self.imu_time_offset}")
        for name in ("imu_acc_noise", "imu_vibration", "wheel_scale_sigma", "lateral_scale_sigma", "yaw_scale_sigma", "gyro_bias_sigma"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}: {name} must be >= 0, got {getattr(self, name)}")

    def sim_config(self, base: SimConfig | None = None) -> SimConfig:
        """The simulator parameters of this robot (other fields from ``base``, default ``SimConfig()``).

        The physics rate is the smallest multiple of the odometry and ground-truth rates that is
        >= ``base.physics_rate_hz`` (1000 Hz by default), so every odometry interval is a whole
        number of physics steps; the IMU samples interpolate the physics steps at any rate.
        """
        b = base or SimConfig()
        phys = physics_rate_for(self.odom_rate_hz, b.gt_rate_hz, b.physics_rate_hz)
        d = SimConfig()
        k = self.odom_noise_scale
        return replace(
            b,
            physics_rate_hz=phys,
            odom_rate_hz=float(self.odom_rate_hz),
            imu_rate_hz=min(float(self.imu_rate_hz), phys),
            heading_source=self.heading_source,
            wheel_slip=self.slip_window > 0.0,
            slip_time=self.slip_window if self.slip_window > 0.0 else d.slip_time,
            slip_mode=self.slip_mode,
            stop_time=self.stop_time,
            imu_acc_noise=self.imu_acc_noise,
            imu_vibration=self.imu_vibration,
            wheel_scale_sigma=self.wheel_scale_sigma,
            lateral_scale_sigma=self.lateral_scale_sigma,
            yaw_scale_sigma=self.yaw_scale_sigma,
            scale_error_limit=self.scale_error_limit,
            odom_vel_noise=d.odom_vel_noise * k,
            odom_yaw_rate_noise=d.odom_yaw_rate_noise * k,
            gyro_bias_sigma=self.gyro_bias_sigma,
            impact_shape=self.impact_shape,
            restitution=self.restitution,
            imu_time_offset=self.imu_time_offset,
            imu_stamp_jitter=self.imu_stamp_jitter,
            imu_lever_arm=(self.imu_lever_x, self.imu_lever_y),
        )

    def odom_covariance_diag(self) -> dict[str, list[float]] | None:
        """The diagonal pose and twist covariances the odometry messages report (x, y, z, roll,
        pitch, yaw; m^2, rad^2, (m/s)^2, (rad/s)^2), from the white noise of this robot, or None."""
        if not self.odom_covariance:
            return None
        d = SimConfig()
        sv = (d.odom_vel_noise * self.odom_noise_scale) ** 2
        sw = (d.odom_yaw_rate_noise * self.odom_noise_scale) ** 2
        big = 1e6  # not measured (z, roll, pitch), as ROS drivers report them
        return {"pose": [1e-3, 1e-3, big, big, big, 1e-3], "twist": [sv, sv if self.drive == "omni" else 1e-6, big, big, big, sw]}

    def to_meta(self) -> dict[str, Any]:
        """Every field as JSON-ready values (``scale_error_limit`` inf -> None), for ``meta.json``."""
        out = asdict(self)
        if math.isinf(out["scale_error_limit"]):
            out["scale_error_limit"] = None
        return out

    @staticmethod
    def from_sim_config(cfg: SimConfig, radius: float, drive: str, name: str = "custom") -> "RobotModel":
        """The robot model a :class:`SimConfig` describes (the inverse of :meth:`sim_config`)."""
        d = SimConfig()
        k = cfg.odom_vel_noise / d.odom_vel_noise if d.odom_vel_noise > 0 else 1.0
        return RobotModel(
            name=name, radius=float(radius), drive=drive, odom_rate_hz=cfg.odom_rate_hz, imu_rate_hz=cfg.imu_rate_hz,
            heading_source=cfg.heading_source, slip_window=cfg.slip_time if cfg.wheel_slip else 0.0, slip_mode=cfg.slip_mode,
            stop_time=cfg.stop_time, imu_acc_noise=cfg.imu_acc_noise, imu_vibration=cfg.imu_vibration,
            wheel_scale_sigma=cfg.wheel_scale_sigma, lateral_scale_sigma=cfg.lateral_scale_sigma,
            yaw_scale_sigma=cfg.yaw_scale_sigma, scale_error_limit=cfg.scale_error_limit, odom_noise_scale=k,
            gyro_bias_sigma=cfg.gyro_bias_sigma, impact_shape=cfg.impact_shape, restitution=cfg.restitution,
            imu_time_offset=cfg.imu_time_offset, imu_stamp_jitter=cfg.imu_stamp_jitter,
            imu_lever_x=float(cfg.imu_lever_arm[0]), imu_lever_y=float(cfg.imu_lever_arm[1]),
        )


def physics_rate_for(odom_rate_hz: float, gt_rate_hz: float, minimum: float = 1000.0) -> float:
    """Smallest common multiple of the two rates (Hz, exact for decimal rates such as 62.5) that is >= ``minimum``."""
    a = Fraction(str(odom_rate_hz)).limit_denominator(1000)
    b = Fraction(str(gt_rate_hz)).limit_denominator(1000)
    # lcm of two fractions p1/q1, p2/q2 = lcm(p1, p2) / gcd(q1, q2)
    lcm = Fraction(math.lcm(a.numerator, b.numerator), math.gcd(a.denominator, b.denominator))
    m = max(1, math.ceil(Fraction(str(minimum)) / lcm))
    return float(lcm * m)


#: The simulator-only fields of the named profiles (how the robot hits, slips and how noisy it is).
_SIM_FIELDS: dict[str, dict[str, Any]] = {
    "default": {},
    # ROBOTIS TurtleBot3 Burger: light robot, hard plastic: short pulses, no bumper.
    "turtlebot3": dict(
        slip_mode="decaying", stop_time=0.015, imu_acc_noise=0.08, imu_vibration=0.3, wheel_scale_sigma=0.02,
        lateral_scale_sigma=0.0, yaw_scale_sigma=0.02, scale_error_limit=0.04, odom_noise_scale=1.5, gyro_bias_sigma=0.002,
    ),
    # iRobot Create 3: a sprung bumper gives longer, softer pulses; a quiet IMU.
    "create3": dict(
        slip_mode="decaying", stop_time=0.045, imu_acc_noise=0.05, imu_vibration=0.2, wheel_scale_sigma=0.01,
        lateral_scale_sigma=0.0, yaw_scale_sigma=0.01, scale_error_limit=0.04, odom_noise_scale=1.0, gyro_bias_sigma=0.001,
    ),
    # a large mecanum base: the wheels keep turning at full speed after an impact, heavy (long
    # pulses), rough rolling vibration, noisy odometry.
    "omni-large": dict(
        slip_mode="full", stop_time=0.06, imu_acc_noise=0.3, imu_vibration=0.9, wheel_scale_sigma=0.015,
        lateral_scale_sigma=0.02, yaw_scale_sigma=0.015, scale_error_limit=0.04, odom_noise_scale=3.0, gyro_bias_sigma=0.002,
    ),
}

#: The fields a shipped params profile (``graphbounce/profiles/<name>.yaml``) sets for the simulator:
#: its ``robot`` section, and ``bumper`` from ``topics.bumper``.
SHIPPED_FIELDS = ("radius", "drive", "odom_rate_hz", "imu_rate_hz", "heading_source", "slip_window")
PROFILES_DIR = Path(__file__).resolve().parents[1] / "profiles"


def _shipped(name: str) -> dict[str, Any]:
    """The robot fields of the shipped params profile ``name`` (the single source of those values)."""
    import yaml

    path = PROFILES_DIR / f"{name}.yaml"
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the shipped profile of robot {name!r} ({exc})") from None
    robot = data.get("robot") or {}
    out = {k: robot[k] for k in SHIPPED_FIELDS if k in robot}
    for k in ("radius", "odom_rate_hz", "imu_rate_hz", "slip_window"):
        if k in out:
            out[k] = float(out[k])
    out["bumper"] = (data.get("topics") or {}).get("bumper") is not None
    return out


#: Named profiles: the shipped params profiles' robot values plus :data:`_SIM_FIELDS`.
PROFILES: dict[str, RobotModel] = {
    name: replace(RobotModel(), name=name, **{**extra, **_shipped(name)}) for name, extra in _SIM_FIELDS.items()
}


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


#: Ranges of the fields a *variant* draw (``random_robot(seed)`` with ``seed >= VARIANT_FIRST_SEED``)
#: adds: how an independent generator or a real robot may differ beyond :data:`RANDOM_RANGES`.
VARIANT_RANGES: dict[str, Any] = {
    "impact_shape": IMPACT_SHAPES,
    "restitution": (0.0, 0.3),  # spring-damper only
    "imu_time_offset": (-0.02, 0.02),
    "imu_stamp_jitter": (0.0, 0.3),  # fraction of the IMU period, at most 2 ms
    "imu_lever_arm": (0.0, 0.1),  # m, at a uniform angle
    "odom_covariance": (False, True),
    "odom_topic": ("/odom", "/wheel/odom", "/base/odometry", "/robot/odom"),
    "imu_topic": ("/imu", "/imu/data", "/imu/data_raw", "/sensors/imu"),
    "storage": STORAGES,
}
#: ``random_robot(seed)`` for seeds below this keeps the variant fields at their defaults (the
#: zoo's tuning and held-out draws random-0 .. random-8 stay the robots they were)
VARIANT_FIRST_SEED = 9


def _variant_fields(seed: int, imu_rate_hz: float) -> dict[str, Any]:
    """The variant fields of ``random_robot(seed)``, from their own stream (the other fields' draws are unchanged)."""
    rng = np.random.default_rng([0x2B08, int(seed)])
    V = VARIANT_RANGES
    rng.integers(len(V["impact_shape"]))  # (kept so the later draws stay put)
    shape = V["impact_shape"][int(seed) % len(V["impact_shape"])]  # in turn: any 5 consecutive seeds cover every shape
    e = float(rng.uniform(*V["restitution"]))
    offset = float(rng.uniform(*V["imu_time_offset"]))
    jitter = min(float(rng.uniform(*V["imu_stamp_jitter"])) / imu_rate_hz, 0.002)
    arm, ang = float(rng.uniform(*V["imu_lever_arm"])), float(rng.uniform(-math.pi, math.pi))
    return dict(
        impact_shape=shape, restitution=round(e, 3) if shape == "spring-damper" else 0.0,
        imu_time_offset=round(offset, 4), imu_stamp_jitter=round(jitter, 5),
        imu_lever_x=round(arm * math.cos(ang), 4), imu_lever_y=round(arm * math.sin(ang), 4),
        odom_covariance=bool(V["odom_covariance"][int(rng.integers(2))]),
        odom_topic=V["odom_topic"][int(rng.integers(len(V["odom_topic"])))],
        imu_topic=V["imu_topic"][int(rng.integers(len(V["imu_topic"])))],
        storage=V["storage"][(int(seed) + int(rng.integers(len(V["storage"])))) % len(V["storage"])],
    )


def random_robot(seed: int) -> RobotModel:
    """A robot drawn from ``seed`` within :data:`RANDOM_RANGES` (independent of the scenario's own draws);
    from ``VARIANT_FIRST_SEED`` on also the :data:`VARIANT_RANGES` fields (impact shape, IMU stamps
    and mount, covariance, topic names, storage), drawn from a stream of their own."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"random robot: seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([0x2B07, int(seed)])
    R = RANDOM_RANGES

    def u(key: str) -> float:
        lo, hi = R[key]
        return float(rng.uniform(lo, hi))

    def pick(key: str) -> Any:
        vals = R[key]
        return vals[int(rng.integers(len(vals)))]

    drive = pick("drive")
    model = RobotModel(
        name="random",
        radius=round(u("radius"), 3),
        drive=drive,
        odom_rate_hz=float(pick("odom_rate_hz")),
        imu_rate_hz=float(pick("imu_rate_hz")),
        heading_source=pick("heading_source"),
        slip_window=round(u("slip_window"), 3),
        slip_mode=pick("slip_mode"),
        stop_time=round(u("stop_time"), 4),
        imu_acc_noise=round(_log_uniform(rng, *R["imu_acc_noise"]), 4),
        imu_vibration=round(u("imu_vibration"), 3),
        wheel_scale_sigma=round(u("wheel_scale_sigma"), 4),
        lateral_scale_sigma=round(u("lateral_scale_sigma"), 4) if drive == "omni" else 0.0,
        yaw_scale_sigma=round(u("yaw_scale_sigma"), 4),
        scale_error_limit=float(R["scale_error_limit"]),
        odom_noise_scale=round(_log_uniform(rng, *R["odom_noise_scale"]), 3),
        gyro_bias_sigma=round(u("gyro_bias_sigma"), 5),
        bumper=bool(pick("bumper")),
    )
    if seed >= VARIANT_FIRST_SEED:
        model = replace(model, **_variant_fields(int(seed), model.imu_rate_hz))
    return model


# fields of a params profile's ``robot`` section that map onto RobotModel fields
_ALIASES = {"slip_time": "slip_window", "robot_radius": "radius"}
_IGNORED = {"footprint", "description", "base_frame", "odom_frame"}


def robot_from_dict(d: dict[str, Any], name: str, where: str) -> RobotModel:
    """A :class:`RobotModel` from a mapping of its fields (unknown keys are an error naming ``where``).

    Missing fields come from the named profile given as ``base``, else from the profile called
    ``name`` when there is one (a params profile named ``create3`` simulates as ``create3``), else
    from ``default``.
    """
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping of robot fields, got {type(d).__name__}")
    known = {f.name: f for f in fields(RobotModel)}
    if "name" in d:
        if not isinstance(d["name"], str) or not d["name"]:
            raise ConfigError(f"{where}: name must be a non-empty string, got {d['name']!r}")
        name = d["name"]
    base_name = d.get("base", name if name in PROFILES else "default")
    if base_name not in PROFILES:
        raise ConfigError(f"{where}: base must be one of {sorted(PROFILES)}, got {base_name!r}")
    kw: dict[str, Any] = {}
    for key, v in d.items():
        if key in ("base", "name") or key in _IGNORED:
            continue
        k = _ALIASES.get(key, key)
        if k not in known:
            raise ConfigError(f"{where}: unknown robot field {key!r}; expected one of {sorted(known)}")
        default = getattr(PROFILES["default"], k)
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: {key} must be true or false, got {v!r}")
        elif isinstance(default, float):
            if v is None and k == "scale_error_limit":
                v = math.inf
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: {key} must be a number, got {v!r}")
            v = float(v)
        elif isinstance(default, str) and not isinstance(v, str):
            raise ConfigError(f"{where}: {key} must be a string, got {v!r}")
        kw[k] = v
    return replace(PROFILES[base_name], name=name, **kw)


def load_robot(spec: str | Path | RobotModel, seed: int = 0) -> RobotModel:
    """The robot named ``spec`` (a profile name, ``random``, or a YAML file).

    A file holds the robot fields at its top level, or in a ``robot`` section (a params profile;
    its other sections are ignored here).

    Args:
        spec: ``default``, ``turtlebot3``, ``create3``, ``omni-large``, ``random`` or a YAML path.
        seed: the seed of a ``random`` robot.

    Raises:
        ConfigError: unknown name, unreadable file, unknown field, wrong type or out-of-range value.
    """
    if isinstance(spec, RobotModel):
        return spec
    s = str(spec)
    if s == "random":
        return random_robot(seed)
    if s in PROFILES:
        return PROFILES[s]
    p = Path(s)
    if not (p.suffix in (".yaml", ".yml") or p.exists()):
        raise ConfigError(f"unknown robot {s!r}; expected one of {sorted(PROFILES) + ['random']} or a YAML file")
    import yaml

    try:
        data = yaml.safe_load(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{p}: robot file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read robot file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: invalid YAML{at}; expected a mapping of robot fields") from None
    if isinstance(data, dict) and isinstance(data.get("robot"), dict):
        return robot_from_dict(data["robot"], p.stem, f"{p}: robot")
    return robot_from_dict(data if data is not None else {}, p.stem, str(p))
