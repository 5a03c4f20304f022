"""Robot profiles (params files): every configuration of graphbounce in one YAML.

A profile has the sections ``robot`` (:class:`RobotConfig`), ``topics`` (:class:`TopicsConfig`),
``odometry_noise`` (:class:`~graphbounce.core.noise.OdometryNoise`), ``detection``
(:class:`~graphbounce.detection.DetectionConfig`), ``smoother``
(:class:`~graphbounce.smoother.config.SmootherConfig`), ``filters`` (``ekf``, ``pf``, ``odom``),
``planner`` (:class:`~planner.api.PlannerConfig`, with its nested ``roadmap``) and ``nav``
(:class:`~graphbounce.nav.loop.NavConfig`). Every key is optional; a missing key keeps its default.

``odometry_noise`` is the one odometry error model: the profile copies it into the ``noise`` field
of the smoother, the EKF, the PF, dead reckoning and the planner (those sections have no ``noise``
key of their own), so estimator, planner and navigation agree by construction. Likewise
``detection`` is the one contact detector (copied into ``SmootherConfig.detection``).

    profile = load_profile("turtlebot3")                 # a shipped name or a YAML path
    profile = apply_overrides(profile, ["smoother.lag=5"])
    text = dump_yaml(profile)                           # load_profile reads it back unchanged
    profile.smoother, profile.filters.ekf, profile.planner, profile.nav, profile.detection

Errors (unknown key, wrong type, out-of-range value, misspelt enum) are one-line
:class:`~graphbounce.errors.ConfigError` messages ``FILE: section.key ...`` saying what was expected.
"""

from __future__ import annotations

import difflib
import math
import re
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from graphbounce.core import checks
from graphbounce.core.noise import OdometryNoise
from graphbounce.detection import DetectionConfig
from graphbounce.errors import ConfigError
from graphbounce.filters.dead_reckoning import DeadReckoningConfig
from graphbounce.filters.ekf import EKFConfig
from graphbounce.filters.pf import PFConfig
from graphbounce.nav.config import NavConfig
from graphbounce.smoother.config import SmootherConfig
from planner.api import PlannerConfig

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"
"""Folder of the shipped example profiles (package data)."""

DRIVES = ("diff", "omni")
HEADING_SOURCES = ("wheels", "gyro-fused")


@dataclass(frozen=True)
class RobotConfig:
    """The robot's body and sensors (read by every command and by the simulator's robot zoo).

    Attributes:
        name: profile name (free text, e.g. turtlebot3).
        radius: robot radius (m); the map is inflated by it.
        drive: "diff" (forward speed and yaw rate) or "omni" (holonomic).
        odom_rate_hz: odometry message rate (Hz).
        imu_rate_hz: IMU sample rate (Hz).
        heading_source: odometry heading from the "wheels" (encoders only) or "gyro-fused" (integrates the gyro and its bias).
            The simulator's robot zoo simulates it; for the smoother, "wheels" sets ``smoother.heading_source: wheels``
            (the IMU yaw rate is fused) when that key is "auto"; "gyro-fused" leaves "auto" (detected from the run).
        slip_window: wheel slip after an impact (s), as the simulator's robot zoo simulates it. The estimators end their
            impact windows from the data (capped by ``smoother.impact_window`` and ``filters.*.slip_window``).
    """

    name: str = "default"
    radius: float = 0.2
    drive: str = "omni"
    odom_rate_hz: float = 50.0
    imu_rate_hz: float = 400.0
    heading_source: str = "gyro-fused"
    slip_window: float = 0.06

    def __post_init__(self) -> None:
        checks.positive(self, "radius", unit="m")
        checks.in_range(self, "odom_rate_hz", 1.0, 10000.0, unit="Hz")
        checks.in_range(self, "imu_rate_hz", 1.0, 100000.0, unit="Hz")
        checks.nonnegative(self, "slip_window", unit="s")
        checks.one_of(self, "drive", DRIVES)
        checks.one_of(self, "heading_source", HEADING_SOURCES)
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"RobotConfig.name must be a non-empty string, got {self.name!r}")


@dataclass(frozen=True)
class TopicsConfig:
    """ROS topic names a recorded run is read from.

    Attributes:
        odom: nav_msgs/Odometry topic.
        imu: sensor_msgs/Imu topic.
        initialpose: geometry_msgs/PoseWithCovarianceStamped start-pose topic.
        ground_truth: geometry_msgs/PoseStamped ground-truth topic (evaluation only).
        bumper: bumper/hazard topic used as a contact source (null: none).
    """

    odom: str = "/odom"
    imu: str = "/imu"
    initialpose: str = "/initialpose"
    ground_truth: str = "/ground_truth"
    bumper: str | None = None

    def __post_init__(self) -> None:
        for name in ("odom", "imu", "initialpose", "ground_truth", "bumper"):
            v = getattr(self, name)
            if v is None and name == "bumper":
                continue
            if not isinstance(v, str) or not v.startswith("/"):
                raise ConfigError(f"TopicsConfig.{name} must be a topic name starting with '/', got {v!r}")


@dataclass(frozen=True)
class FiltersConfig:
    """The filter baselines.

    Attributes:
        ekf: Collision-EKF options.
        pf: Collision-PF options.
        odom: dead-reckoning options.
    """

    ekf: EKFConfig = field(default_factory=EKFConfig)
    pf: PFConfig = field(default_factory=PFConfig)
    odom: DeadReckoningConfig = field(default_factory=DeadReckoningConfig)

    def __post_init__(self) -> None:
        checks.instance(self, "ekf", EKFConfig)
        checks.instance(self, "pf", PFConfig)
        checks.instance(self, "odom", DeadReckoningConfig)


@dataclass(frozen=True)
class Profile:
    """A robot profile: every configuration of graphbounce.

    Attributes:
        robot: the robot's body and sensors.
        topics: topic names of recorded runs.
        odometry_noise: the one odometry error model (estimators, planner, navigation).
        detection: IMU contact detector.
        smoother: collision-factor smoother.
        filters: EKF, PF and dead-reckoning baselines.
        planner: bounce planner.
        nav: closed-loop navigation.
    """

    robot: RobotConfig = field(default_factory=RobotConfig)
    topics: TopicsConfig = field(default_factory=TopicsConfig)
    odometry_noise: OdometryNoise = field(default_factory=OdometryNoise)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    filters: FiltersConfig = field(default_factory=FiltersConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    nav: NavConfig = field(default_factory=NavConfig)

    def __post_init__(self) -> None:
        for name, cls in (("robot", RobotConfig), ("topics", TopicsConfig), ("odometry_noise", OdometryNoise),
                          ("detection", DetectionConfig), ("smoother", SmootherConfig), ("filters", FiltersConfig),
                          ("planner", PlannerConfig), ("nav", NavConfig)):
            checks.instance(self, name, cls)
        # one odometry noise for everything: copy it into every section that has a ``noise`` field
        noise = self.odometry_noise
        if self.robot.heading_source == "wheels" and self.smoother.heading_source == "auto":
            object.__setattr__(self, "smoother", replace(self.smoother, heading_source="wheels"))
        if self.smoother.noise != noise or self.smoother.detection != self.detection:
            object.__setattr__(self, "smoother", replace(self.smoother, noise=noise, detection=self.detection))
        if self.planner.noise != noise:
            object.__setattr__(self, "planner", replace(self.planner, noise=noise))
        f = self.filters
        if f.ekf.noise != noise or f.pf.noise != noise or f.odom.noise != noise:
            object.__setattr__(self, "filters", FiltersConfig(ekf=replace(f.ekf, noise=noise), pf=replace(f.pf, noise=noise),
                                                              odom=replace(f.odom, noise=noise)))

    def localize_configs(self) -> dict[str, Any]:
        """The :class:`graphbounce.methods.LocalizeOptions` config fields (``ekf``, ``pf``, ``odom``, ``smoother``, ``detection``)."""
        return {"ekf": self.filters.ekf, "pf": self.filters.pf, "odom": self.filters.odom, "smoother": self.smoother,
                "detection": self.detection}


_FLOAT_TEXT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


# --- schema: which fields are keys of the params file ------------------------------------------------

_SHARED_NOISE = "noise"  # the field the profile fills from ``odometry_noise``
_SHARED_DETECTION = "detection"  # the field the profile fills from the ``detection`` section
_HIDDEN: dict[type, frozenset[str]] = {
    SmootherConfig: frozenset({_SHARED_NOISE, _SHARED_DETECTION}),
    EKFConfig: frozenset({_SHARED_NOISE}),
    PFConfig: frozenset({_SHARED_NOISE}),
    DeadReckoningConfig: frozenset({_SHARED_NOISE}),
    PlannerConfig: frozenset({_SHARED_NOISE}),
}


def _keys(cls: type) -> list[str]:
    hidden = _HIDDEN.get(cls, frozenset())
    return [f.name for f in fields(cls) if f.init and f.name not in hidden]


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _describe(tp: Any) -> str:
    """What a value of type ``tp`` looks like, for error messages."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return " or ".join(_describe(a) for a in inner) + (" or null" if len(inner) < len(args) else "")
    plural = {float: "numbers", int: "integers", bool: "booleans", str: "strings"}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {plural.get(args[0], 'values')}"
        return f"a list of {len(args)} {plural.get(args[0], 'values')}" if len(set(args)) == 1 else f"a list of {len(args)} values"
    if is_dataclass(tp):
        return "a mapping"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(tp, getattr(tp, "__name__", str(tp)))


_INF = {"inf": math.inf, "+inf": math.inf, ".inf": math.inf, "infinity": math.inf, "-inf": -math.inf, "-.inf": -math.inf, "-infinity": -math.inf}


class _Bad(Exception):
    """A value does not match its type (internal; turned into a ConfigError with the key's path)."""


def _convert(value: Any, tp: Any) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a)
            except _Bad:
                pass
        raise _Bad
    if origin is tuple:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            raise _Bad
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0]) for v in value)
        if len(value) != len(args):
            raise _Bad
        return tuple(_convert(v, a) for v, a in zip(value, args))
    if tp is float:
        if isinstance(value, bool):
            raise _Bad
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str) and value.strip().lower() in _INF:
            return _INF[value.strip().lower()]
        if isinstance(value, str) and _FLOAT_TEXT.fullmatch(value.strip()):
            return float(value)  # YAML 1.1 reads "2e-2" (no dot) as a string
        raise _Bad
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Bad
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise _Bad
        return value
    if tp is str:
        if not isinstance(value, str):
            raise _Bad
        return value
    if tp is Any:
        return value
    raise _Bad


class _Located(ConfigError):
    """A ConfigError whose message already names the file and key (re-raised unchanged)."""


def _where(src: str, path: str) -> str:
    return f"{src}: {path}" if path else src


def _unknown(src: str, path: str, key: Any, known: list[str], cls: type) -> _Located:
    full = f"{path}.{key}" if path else str(key)
    close = difflib.get_close_matches(str(key), known, n=1)
    if close:
        hint = f"did you mean {close[0]!r}?"
    elif len(known) <= 12:
        hint = "expected one of " + ", ".join(known)
    else:
        hint = "see `graphbounce params` for the keys"
    if key == _SHARED_NOISE and cls in _HIDDEN:
        hint = "set the odometry_noise section instead (one noise model for the estimators, planner and navigation)"
    if key == _SHARED_DETECTION and cls in _HIDDEN:
        hint = "set the detection section instead (one contact detector for every method)"
    return _Located(f"{_where(src, full)}: unknown key; {hint}")


def _build(cls: type, data: Any, base: Any, src: str, path: str) -> Any:
    """``base`` (an instance of ``cls``) with the keys of ``data`` replaced, validated."""
    if not isinstance(data, Mapping):
        raise _Located(f"{_where(src, path)}: expected a mapping of keys, got {data!r}")
    known = _keys(cls)
    hints = _hints(cls)
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise _unknown(src, path, key, known, cls)
        sub = f"{path}.{key}" if path else str(key)
        tp = hints[key]
        if is_dataclass(tp):
            changes[key] = _build(tp, value if value is not None else {}, getattr(base, key), src, sub)
            continue
        try:
            changes[key] = _convert(value, tp)
        except _Bad:
            unit = _units(cls).get(key, "")
            raise _Located(f"{_where(src, sub)}: expected {_describe(tp)}{f' ({unit})' if unit else ''}, got {value!r}") from None
    try:
        return replace(base, **changes)
    except _Located:
        raise
    except ConfigError as exc:
        msg = str(exc)
        prefix = f"{cls.__name__}."
        if msg.startswith(prefix) and path:
            raise _Located(f"{src}: {path}.{msg[len(prefix):]}") from None
        if msg.startswith(prefix):
            raise _Located(f"{src}: {msg[len(prefix):]}") from None
        raise _Located(f"{_where(src, path)}: {msg}") from None
    except (TypeError, ValueError) as exc:  # a config without its own checks for a value of the right type
        raise _Located(f"{_where(src, path)}: {exc}") from None


# --- loading ----------------------------------------------------------------------------------------


def shipped_profiles() -> list[str]:
    """Names of the example profiles shipped with graphbounce (``--params NAME``)."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml"))


def resolve_params(name_or_path: str | Path) -> Path:
    """The params file for ``name_or_path``: an existing file, else a shipped profile of that name.

    Raises:
        ConfigError: neither exists.
    """
    p = Path(name_or_path).expanduser()
    if p.is_file():
        return p
    s = str(name_or_path)
    if "/" not in s and "\\" not in s:
        stem = s[:-5] if s.endswith(".yaml") else s
        cand = PROFILE_DIR / f"{stem}.yaml"
        if cand.is_file():
            return cand
    raise ConfigError(f"{name_or_path}: no such params file or shipped profile (shipped: {', '.join(shipped_profiles())})")


def profile_from_data(data: Any, source: str = "params", base: Profile | None = None) -> Profile:
    """A :class:`Profile` from a nested mapping (a parsed params YAML or ``--json`` output) over ``base``.

    Raises:
        ConfigError: unknown key, wrong type or out-of-range value, naming ``source: section.key``.
    """
    if data is None:
        data = {}
    try:
        return _build(Profile, data, base if base is not None else Profile(), source, "")
    except _Located as exc:
        raise ConfigError(str(exc)) from None


def load_profile(name_or_path: str | Path, base: Profile | None = None) -> Profile:
    """Read a params YAML (a file path or a shipped profile name); missing keys keep ``base``'s (default) values.

    Raises:
        ConfigError: missing file, invalid YAML, unknown key, wrong type or out-of-range value.
    """
    path = resolve_params(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML ({where}{problem})") from None
    return profile_from_data(data, str(path), base)


def parse_override(item: str) -> dict[str, Any]:
    """``"section.key=value"`` (value parsed as a YAML scalar or list) as a nested mapping.

    Raises:
        ConfigError: no ``=``, an empty key, or a value that is not valid YAML.
    """
    key, sep, raw = item.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not sep or not key or any(not p for p in parts):
        raise ConfigError(f"--set {item}: expected SECTION.KEY=VALUE (e.g. smoother.lag=5)")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"--set {key}: value {raw!r} is not a YAML scalar or list") from None
    out: dict[str, Any] = {parts[-1]: value}
    for p in reversed(parts[:-1]):
        out = {p: out}
    return out


def _merge(a: dict[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


def apply_overrides(profile: Profile, overrides: Iterable[str]) -> Profile:
    """``profile`` with ``--set section.key=value`` overrides applied (later ones win).

    Raises:
        ConfigError: ``--set section.key: ...`` for a malformed item, unknown key, wrong type or bad value.
    """
    merged: dict[str, Any] = {}
    for item in overrides:
        merged = _merge(merged, parse_override(item))
    if not merged:
        return profile
    return profile_from_data(merged, "--set", profile)


def effective_profile(params: str | Path | None, overrides: Iterable[str] = ()) -> Profile:
    """The profile a command runs with: ``params`` (a params YAML or a shipped name; None: the defaults)
    with the ``--set``-style ``overrides`` applied (:func:`apply_overrides`).

    Raises:
        ConfigError: as :func:`load_profile` and :func:`apply_overrides`.
    """
    profile = load_profile(params) if params else Profile()
    return apply_overrides(profile, overrides)


# --- dumping ----------------------------------------------------------------------------------------

_ATTR_LINE = re.compile(r"^(\s*)([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s*:\s*(.*)$")


def _field_docs(cls: type) -> dict[str, str]:
    """Attribute descriptions from the Google-style ``Attributes:`` block of ``cls``'s docstring."""
    doc = (cls.__doc__ or "").expandtabs()
    lines = doc.splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == "Attributes:")
    except StopIteration:
        return out
    indent: int | None = None
    current: list[str] = []
    for ln in lines[start + 1:]:
        if not ln.strip():
            continue
        lead = len(ln) - len(ln.lstrip())
        m = _ATTR_LINE.match(ln)
        if m and (indent is None or lead == indent):
            indent = lead
            current = [n.strip() for n in m.group(2).split(",")]
            for n in current:
                out[n] = m.group(3).strip()
        elif indent is not None and lead > indent and current:
            for n in current:
                out[n] = out[n] + " " + ln.strip()
        else:
            break
    return out


_UNIT_RE = re.compile(r"\(([^()]*?(?:\bm\b|\bs\b|rad|Hz|m/s|m\^2|m/sqrt|sigmas|cells|deg|fraction)[^()]*?)\)")


def _units(cls: type) -> dict[str, str]:
    """The first parenthesised unit of each field's description (e.g. "m", "s", "rad/sqrt(m)"), when there is one."""
    out = {}
    for name, desc in _field_docs(cls).items():
        m = _UNIT_RE.search(desc)
        if m and len(m.group(1)) <= 24:
            out[name] = m.group(1)
    return out


def _comment(cls: type, name: str) -> str:
    desc = _field_docs(cls).get(name, "")
    desc = re.sub(r":\w+:`~?(?:[\w.]*\.)?([^`.]+)`", r"\1", desc).replace("``", "")
    first = re.split(r"\.\s+(?=[A-Z])", desc, maxsplit=1)[0].rstrip(".")
    if len(first) > 110:
        first = first[:107].rsplit(" ", 1)[0] + " ..."
    return first


def _scalar(v: Any) -> str:
    if isinstance(v, tuple):
        v = list(v)
    text = yaml.safe_dump(v, default_flow_style=True, width=10**6, allow_unicode=True)
    text = text.strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")]
    if text.endswith("..."):
        text = text[:-3].rstrip()
    return text


def _emit(obj: Any, indent: int, out: list[str]) -> None:
    cls = type(obj)
    for name in _keys(cls):
        v = getattr(obj, name)
        pad = "  " * indent
        comment = _comment(cls, name)
        tail = f"  # {comment}" if comment else ""
        if is_dataclass(v):
            out.append(f"{pad}{name}:{tail}")
            _emit(v, indent + 1, out)
        else:
            out.append(f"{pad}{name}: {_scalar(v)}{tail}")


def dump_yaml(profile: Profile) -> str:
    """``profile`` as a params YAML with each key's meaning and unit as a comment (:func:`load_profile` reads it back equal)."""
    out = [
        f"# graphbounce robot profile: {profile.robot.name}",
        "# read with --params FILE; override one key with --set section.key=value",
    ]
    for f in fields(Profile):
        v = getattr(profile, f.name)
        out.append("")
        comment = _comment(Profile, f.name)
        out.append(f"{f.name}:" + (f"  # {comment}" if comment else ""))
        _emit(v, 1, out)
    return "\n".join(out) + "\n"


def to_dict(obj: Any) -> Any:
    """A profile (or any of its sections) as nested plain data: mappings, lists, numbers, strings, null.

    Non-finite floats become the strings "inf"/"-inf" (valid JSON; :func:`profile_from_data` reads them back).
    """
    if is_dataclass(obj) and not isinstance(obj, type):
        return {name: to_dict(getattr(obj, name)) for name in _keys(type(obj))}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return "nan" if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


__all__ = [
    "FiltersConfig", "PROFILE_DIR", "Profile", "RobotConfig", "TopicsConfig", "apply_overrides", "dump_yaml", "effective_profile",
    "load_profile", "parse_override", "profile_from_data", "resolve_params",
    "shipped_profiles", "to_dict",
]
