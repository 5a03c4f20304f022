"""The faster PF and bag read give the same results as the code they replaced.

The PF reference figures were produced by ``graphbounce/filters/pf.py`` at commit 0f66a94 (before the
row-wise cumulative sums) with the same seeds; the bag checks compare the mcap fast path with
``rosbags``' own message iteration, byte for byte and array for array.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import graphbounce.io.bags.collect as bagcollect
from graphbounce.filters.pf import PFConfig, _cumsum_rows, localize_pf
from graphbounce.io.bags import read_run, write_run
from graphbounce.testing.room import default_world, synthetic_contacts

# (config, [sum x, sum y, sum yaw, sum cov, x_end, y_end, yaw_end]) from the starting commit's PF,
# default_world(0), synthetic contacts, numpy.random.default_rng(7). The starting commit had no
# noise self-calibration, no yaw-scale / translation-scale states and no robust floor: with those off (OLD) the
# filter must still reproduce it bit for bit.
OLD = dict(noise_calibration="profile", yaw_bias_sigma=0.0, yaw_scale_sigma=0.0, scale_sigma=0.0, sigma_d=0.05, sigma_f=0.3,
           measured_distance_factor=0.5, robust_floor=0.0)
REFERENCE = [
    (dict(OLD, n_particles=200),
     [29315.61300298717, 15301.501282786987, 4758.588415129822, 122.82208764682021,
      0.601637223203332, 0.6547874469887558, -3.139240523711139]),
    (dict(OLD, n_particles=200, state="position"),
     [29314.739167942727, 15576.345534967782, 5075.87820182109, 89.67979107958718,
      0.6068089385349873, 0.8910919913004942, 3.0735737561498695]),
    (dict(OLD, n_particles=200, yaw_bias_sigma=0.002, resample="always"),
     [29236.243679931566, 14009.21197593683, -1390.3005768930736, 228.6755588405613,
      0.6215220609496124, 0.47388612582623435, -3.0922361968413012]),
]


@pytest.fixture(scope="module")
def world():
    esdf, run = default_world(0)
    return esdf, run, synthetic_contacts(run)


@pytest.mark.parametrize("kw,ref", REFERENCE)
def test_pf_matches_the_starting_commit(world, kw, ref) -> None:
    esdf, run, c = world
    e = localize_pf(run, esdf, PFConfig(**kw), np.random.default_rng(7), contacts=c)
    got = [e.pose[:, 0].sum(), e.pose[:, 1].sum(), e.pose[:, 2].sum(), e.cov.sum(), *e.pose[-1]]
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_cumsum_rows_is_numpy_cumsum_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    for shape in ((1, 5), (13, 1000), (64, 7)):
        x = rng.standard_normal(shape, dtype=np.float32) * 10.0
        assert np.array_equal(_cumsum_rows(x), np.cumsum(x, axis=0, dtype=np.float64))
    assert _cumsum_rows(np.zeros((0, 4), dtype=np.float32)).shape == (0, 4)


def _same_run(a, b) -> None:
    for f in ("t", "pose", "twist"):
        assert np.array_equal(getattr(a.odom, f), getattr(b.odom, f)), f
    for f in ("t", "acc", "gyro"):
        assert np.array_equal(getattr(a.imu, f), getattr(b.imu, f)), f
    assert np.array_equal(a.ground_truth.pose, b.ground_truth.pose)
    assert np.array_equal(a.ground_truth.t, b.ground_truth.t)
    assert np.array_equal(a.initial_pose, b.initial_pose)
    assert a.rejected == b.rejected and a.meta == b.meta


def test_mcap_fast_read_equals_rosbags_iteration(world, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _, run, _ = world
    bag = write_run(run, tmp_path / "run")
    calls = []
    real = bagcollect.mcap
    monkeypatch.setattr(bagcollect, "mcap", lambda *a: calls.append(1) or real(*a))
    fast = read_run(bag)
    assert calls  # the fast path ran
    real_index = bagcollect.mcap_index
    monkeypatch.setattr(bagcollect, "mcap_index", lambda *a: None)
    walked = read_run(bag)  # no message index: records walked
    monkeypatch.setattr(bagcollect, "mcap_index", real_index)
    monkeypatch.setattr(bagcollect, "mcap", lambda *a: False)
    slow = read_run(bag)
    _same_run(fast, slow)
    _same_run(walked, slow)
    assert len(fast.odom.t) == len(run.odom.t) and len(fast.imu.t) == len(run.imu.t)


def test_mcap_fast_read_keeps_rosbags_order_for_out_of_order_records(world, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Messages recorded out of log-time order (and ties) come back in rosbags' order."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from graphbounce.io.bags import typestore

    _, run, _ = world
    src = write_run(run, tmp_path / "src")
    with AnyReader([src]) as r:
        msgs = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in r.messages()]
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(msgs))
    w = Writer(tmp_path / "shuffled", version=8, storage_plugin=StoragePlugin.MCAP)
    with w:
        conns = {}
        for i in perm:
            topic, mt, t, raw = msgs[i]
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mt, typestore=typestore(False))
            if topic == "/imu" and i % 50 == 0:  # a log-time tie with the next IMU message
                t = msgs[i + 1][2] if i + 1 < len(msgs) else t
            w.write(conns[topic], int(t), raw)
    (tmp_path / "shuffled" / "meta.json").write_text((src / "meta.json").read_text())
    fast = read_run(tmp_path / "shuffled")
    monkeypatch.setattr(bagcollect, "mcap", lambda *a: False)
    slow = read_run(tmp_path / "shuffled")
    _same_run(fast, slow)


def test_localize_command_does_not_import_what_it_does_not_use() -> None:
    """A fresh `localize` process imports neither scipy.spatial (the planner's k-d tree, reached
    through the params file's planner section) nor gtsam (the smoother) before it runs a filter."""
    import os
    import subprocess
    import sys

    code = ("import sys, graphbounce.cli, graphbounce.commands.localize, graphbounce.filters.pf, graphbounce.filters.ekf, "
            "graphbounce.params; print(sorted(m for m in ('scipy.spatial', 'gtsam') if m in sys.modules))")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
