"""Regression tests for defects an independent review found: NaN gyro samples, live settings from the
profile, Ctrl-C during a long gap in `play`, exponent floats in params, a robot's heading source."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from graphbounce.errors import ConfigError
from graphbounce.live import messages as m
from graphbounce.live.player import RecordedMessage, play
from graphbounce.live.transport import InMemoryBus, InMemoryTransport
from graphbounce.params import Profile, apply_overrides, load_profile


def _imu_payload(wz: float, ax: float = 0.1) -> bytes:
    st = m.store()
    ty = st.types
    stamp = ty["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=0)
    hdr = ty["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link")
    q = ty["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    v3 = ty["geometry_msgs/msg/Vector3"]
    msg = ty[m.IMU](header=hdr, orientation=q, orientation_covariance=np.zeros(9), angular_velocity=v3(x=0.0, y=0.0, z=wz),
                    angular_velocity_covariance=np.zeros(9), linear_acceleration=v3(x=ax, y=0.0, z=9.81),
                    linear_acceleration_covariance=np.zeros(9))
    return bytes(st.serialize_cdr(msg, m.IMU))


@pytest.mark.parametrize("fast", [True, False])
def test_imu_decoders_reject_a_nan_gyro_z(fast: bool) -> None:
    assert m.decode_imu(_imu_payload(0.25), fast=fast).gyro[2] == 0.25
    with pytest.raises(m.DecodeError, match="NaN"):
        m.decode_imu(_imu_payload(float("nan")), fast=fast)


def test_smoother_skips_non_finite_gyro_samples() -> None:
    """A NaN or inf yaw rate is skipped, not integrated (it would poison the heading for the rest of the run)."""
    from graphbounce.core.gyro import GyroIntegrator

    g = GyroIntegrator()
    g.add(np.array([0.0, 0.01, 0.02, 0.03]), np.array([0.1, np.nan, 0.1, np.inf]), t_keep=0.03)
    assert np.all(np.isfinite(np.asarray(g.integral))) and list(g.t) == [0.0, 0.02]  # the two finite samples only
    assert g.integral[-1] == pytest.approx(0.1 * 0.02)
    assert g.at(0.04) == pytest.approx(0.1 * 0.02 + 0.1 * 0.02)  # extrapolated with the last finite rate


def test_gyro_gap_falls_back_to_the_wheel_heading() -> None:
    """An odometry step across a gap in the IMU (a dropped link) takes the wheels' heading step, not
    an integral bridged across the gap; with the gyro present the gyro's increment is used."""
    from graphbounce.smoother.config import SmootherConfig
    from graphbounce.core.gyro import GYRO_MAX_GAP_S, GyroIntegrator
    from graphbounce.smoother.correction import OdometryCorrector

    g = GyroIntegrator()
    g.add(np.arange(0.0, 1.0, 0.01), np.full(100, 0.5), t_keep=0.0)
    g.add(np.arange(3.0, 4.0, 0.01), np.full(100, 0.5), t_keep=3.0)  # nothing from 0.99 to 3.0 s
    assert g.covers(0.2, 0.9) and g.covers(3.1, 3.9)
    assert not g.covers(0.9, 3.1) and not g.covers(3.5, 3.9 + 2 * GYRO_MAX_GAP_S)
    oc = OdometryCorrector(SmootherConfig(impact_window=0.0), fuse_gyro=True)
    oc.gyro = g
    oc.reset(0.5, np.zeros(3), np.zeros(3))
    corr, _, _ = oc.correct(0.9, np.array([0.1, 0.0, 0.3]))  # covered: the gyro's 0.5 rad/s x 0.4 s
    assert corr[2] == pytest.approx(0.2, abs=1e-9)
    corr, _, _ = oc.correct(3.1, np.array([0.2, 0.0, 1.3]))  # across the gap: the wheels' +1.0 rad
    assert corr[2] == pytest.approx(1.2, abs=1e-9)


def test_play_stops_at_once_during_a_long_gap() -> None:
    bus = InMemoryBus()
    tr = InMemoryTransport(bus)
    payload = _imu_payload(0.0)
    msgs = [RecordedMessage(0.0, "/imu", m.IMU, payload), RecordedMessage(60.0, "/imu", m.IMU, payload)]
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    t0 = time.monotonic()
    stats = play(msgs, tr, rate=1.0, stop=stop)
    assert time.monotonic() - t0 < 5.0  # not the 60 s gap
    assert stats["published"] == 1


def test_params_accept_exponent_floats_and_a_wheel_heading_robot() -> None:
    p = apply_overrides(Profile(), ["smoother.contact_distance_sigma=2e-2", "detection.threshold=2E0"])
    assert p.smoother.contact_distance_sigma == 0.02 and p.detection.threshold == 2.0
    with pytest.raises(ConfigError, match="contact_distance_sigma"):
        apply_overrides(Profile(), ["smoother.contact_distance_sigma=2e-2x"])
    wheels = load_profile("omni-large")
    assert wheels.robot.heading_source == "wheels" and wheels.smoother.heading_source == "wheels"
    assert load_profile("create3").smoother.heading_source == "auto"  # gyro-fused: detected from the run


def test_shipped_default_profile_is_the_current_dump() -> None:
    """graphbounce/profiles/default.yaml lists every key with today's defaults and docs (regenerate it with
    `graphbounce params` when a config gains a field)."""
    from pathlib import Path

    import graphbounce
    from graphbounce.params import dump_yaml

    shipped = (Path(graphbounce.__file__).parent / "profiles" / "default.yaml").read_text().splitlines()[1:]
    assert shipped == dump_yaml(Profile()).splitlines()[1:]
