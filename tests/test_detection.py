"""IMU contact detection and the contact resolver.

Detection targets on seeded simulated runs (default, noisy IMU, soft impacts, 100 Hz IMU), on long
synthetic streams, streaming == batch, debounce, pulse-length-aware windows, rejections counted;
the resolver: ``auto`` = usable bumper else IMU, never ground truth.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from graphbounce.contacts import resolve_contacts
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.detection import ContactDetector, DetectionConfig, detect_contacts, detect_events
from graphbounce.errors import ConfigError, RunError
from graphbounce.filters.ekf import localize_ekf
from graphbounce.filters.pf import PFConfig, localize_pf
from graphbounce.reproduce import detection as detection_eval
from graphbounce.run import Contacts, ImuSeries
from graphbounce.sim import SimConfig, run_scenario


@pytest.fixture(scope="module")
def runs():
    return [run_scenario("paper-localization", 0, drive="omni"), run_scenario("paper-localization", 1, drive="diff"),
            run_scenario("tb3-sandbox-tour", 1, drive="omni")]


def test_detection_targets_on_seeded_runs(runs):
    ev = detection_eval
    res = ev.evaluate(runs, DetectionConfig())
    assert res["true_contacts"] >= 20
    assert res["recall"] >= 0.98
    assert res["precision"] >= 0.98
    assert res["direction_err_deg_median"] <= 3.0
    assert res["direction_err_deg_p95"] <= 6.0
    assert res["timing_err_ms_median"] <= 5.0


def test_threshold_too_high_misses_soft_contacts(runs):
    """The paper tour's first contact is soft (0.2 m/s, peak ~15 m/s^2): a high threshold misses it."""
    ev = detection_eval
    run = runs[0]
    first = run.meta["contacts"][0]
    assert first["speed"] == pytest.approx(0.2, abs=0.01)
    high = ev.match_run(run, DetectionConfig(threshold=12.0))
    assert high["n_match"] < high["n_true"]
    assert any(abs(s - 0.2) < 0.01 for s in high["missed_speeds"])
    assert all(s < 0.31 for s in high["missed_speeds"])  # fast impacts are still found
    low = ev.match_run(run, DetectionConfig())
    assert low["n_match"] == low["n_true"] == 7


def test_streaming_equals_batch(runs):
    imu = runs[1].imu
    batch = detect_contacts(imu)
    det = ContactDetector()
    rng = np.random.default_rng(0)
    events = []
    i = 0
    while i < len(imu):
        n = int(rng.integers(1, 50))
        events += det.push(imu.t[i : i + n], imu.acc[i : i + n, :2])
        i += n
    events += det.flush()
    assert len(events) == len(batch) == 7
    np.testing.assert_allclose([e.t for e in events], batch.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array([e.direction for e in events]), batch.direction, atol=1e-12)
    # one sample at a time (as a live node may feed it), over the first two contacts
    n2 = int(np.searchsorted(imu.t, batch.t[1] + 0.5))
    head = detect_contacts(type(imu)(t=imu.t[:n2], acc=imu.acc[:n2], gyro=imu.gyro[:n2]))
    det1 = ContactDetector()
    one = [e for k in range(n2) for e in det1.push(float(imu.t[k]), imu.acc[k, :2])] + det1.flush()
    assert len(one) == len(head) == 2
    assert [e.t for e in one] == list(head.t)


def _synthetic(direction_deg: float, ring_deg: float, speed: float = 0.3, noise: float = 0.1, seed: int = 0) -> ImuSeries:
    """400 Hz: quiet, a 20 ms half-sine pulse along ``direction``, a strong ringing along ``ring_deg``."""
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.arange(800) / 400.0
    r = t - t[0]
    u = np.array([math.cos(math.radians(direction_deg)), math.sin(math.radians(direction_deg))])
    w = np.array([math.cos(math.radians(ring_deg)), math.sin(math.radians(ring_deg))])
    t0, T = 1.0, 0.02
    peak = 0.5 * math.pi * speed / T
    pulse = np.where((r >= t0) & (r < t0 + T), peak * np.sin(math.pi * (r - t0) / T), 0.0)
    tau = r - (t0 + T)
    ring = np.where((tau >= 0) & (tau < 0.04), -0.8 * peak * np.sin(2 * math.pi * 70 * tau) * np.exp(-tau / 0.01), 0.0)
    acc = np.zeros((t.size, 3))
    acc[:, :2] = pulse[:, None] * u + ring[:, None] * w + noise * rng.standard_normal((t.size, 2))
    acc[:, 2] = 9.81
    return ImuSeries(t=t, acc=acc, gyro=np.zeros((t.size, 3)))


@pytest.mark.parametrize("direction,ring", [(0.0, 90.0), (135.0, 100.0), (-60.0, -60.0), (200.0, 30.0)])
def test_direction_robust_to_ringing(direction, ring):
    c = detect_contacts(_synthetic(direction, ring))
    assert len(c) == 1  # pulse + ringing debounced into one event
    got = math.degrees(math.atan2(c.direction[0, 1], c.direction[0, 0]))
    assert abs((got - direction + 180) % 360 - 180) < 2.0
    assert c.t[0] == pytest.approx(1.7e9 + 1.0, abs=0.004)
    assert c.magnitude[0] == pytest.approx(0.5 * math.pi * 0.3 / 0.02, rel=0.1)


def test_quiet_driving_gives_no_events():
    imu = _synthetic(0.0, 0.0, speed=0.0, noise=0.6)
    assert len(detect_contacts(imu)) == 0


def test_config_and_order_errors():
    with pytest.raises(ConfigError):
        DetectionConfig(threshold=-1.0)
    with pytest.raises(ConfigError):
        DetectionConfig(window=0.5, refractory=0.1)
    det = ContactDetector(replace(DetectionConfig(), threshold=3.0))
    det.push(2.0, np.array([0.0, 0.0]))
    with pytest.raises(ConfigError, match="time order"):
        det.push(1.0, np.array([0.0, 0.0]))


def test_streaming_detector_survives_an_imu_gap_before_a_spike() -> None:
    """A crossing right after a gap longer than the window must not open an empty event."""
    from graphbounce.detection import ContactDetector

    det = ContactDetector()
    t = np.arange(0.0, 1.0, 0.0025)
    det.push(t, np.zeros((t.size, 2)))
    # 0.2 s gap, then a spike along +x
    t2 = 1.2 + np.arange(0.0, 0.2, 0.0025)
    a2 = np.zeros((t2.size, 2))
    a2[:8, 0] = 20.0
    events = det.push(t2, a2)
    assert len(events) == 1
    assert events[0].t == pytest.approx(1.2)
    assert events[0].direction == pytest.approx([1.0, 0.0], abs=1e-6)


# --- hard simulator configs ------------------------------------------------------------------------

HARD = {
    "noisy": SimConfig(imu_acc_noise=0.3, imu_vibration=1.0),  # 0.3 m/s^2 white + 1 m/s^2 per m/s vibration
    "soft": SimConfig(stop_time=0.075),  # impact pulses almost 4x as long (and as low) as the default
    "imu100": SimConfig(imu_rate_hz=100.0),
}


@pytest.fixture(scope="module")
def hard_runs():
    """Seeds not used to choose the detector defaults (those were 0 and 1)."""
    return {name: [run_scenario("paper-localization", seed, drive=drive, config=cfg)]
            for (name, cfg), seed, drive in zip(HARD.items(), (2, 3, 4), ("omni", "diff", "omni"))}


@pytest.mark.parametrize("name", sorted(HARD))
def test_detection_on_hard_imu_configs(hard_runs, name):
    ev = detection_eval
    res = ev.evaluate(hard_runs[name], DetectionConfig())
    assert res["true_contacts"] == 7
    # every true contact found, no false one (recall and precision 1.0 >= 0.98)
    assert res["matched"] == res["true_contacts"] == res["detected"]
    assert res["recall"] >= 0.98 and res["precision"] >= 0.98
    assert res["direction_err_deg_median"] <= {"noisy": 2.0, "soft": 4.0, "imu100": 2.0}[name]
    assert res["timing_err_ms_median"] <= {"noisy": 5.0, "soft": 12.0, "imu100": 8.0}[name]


def test_noise_and_threshold_follow_the_imu(hard_runs):
    """The measured noise grows with the IMU's (white 0.3 + vibration 1.0 vs 0.15 + 0.6 m/s^2; 100 Hz,
    where the 20 ms mean averages two samples instead of eight), and the threshold with it."""
    _, quiet = detect_events(hard_runs["soft"][0].imu)
    _, noisy = detect_events(hard_runs["noisy"][0].imu)
    _, slow = detect_events(hard_runs["imu100"][0].imu)
    assert noisy.noise_max > 1.3 * quiet.noise_max
    assert slow.noise_max > 1.7 * quiet.noise_max
    assert DetectionConfig().threshold <= quiet.threshold_max < 2.5 < noisy.threshold_max < 3.2 < slow.threshold_max


def test_streaming_equals_batch_on_noisy_imu(hard_runs):
    imu = hard_runs["noisy"][0].imu
    batch, bstats = detect_events(imu)
    det = ContactDetector()
    rng = np.random.default_rng(3)
    events = []
    i = 0
    while i < len(imu):
        n = int(rng.integers(1, 300))
        events += det.push(imu.t[i : i + n], imu.acc[i : i + n, :2])
        i += n
    events += det.flush()
    assert len(events) == len(batch) >= 7
    assert [e.t for e in events] == [e.t for e in batch]  # bit-identical
    assert np.array_equal(np.array([e.direction for e in events]), np.array([e.direction for e in batch]))
    assert det.stats.as_dict() == bstats.as_dict()


# --- long synthetic streams ------------------------------------------------------------------------

def _stream(rate: float, noise: float, vibration: float, stop_time: tuple[float, float], seed: int,
            n_impacts: int = 60) -> tuple[ImuSeries, np.ndarray]:
    """A long IMU stream: bang-bang driving (|a| = 1 m/s^2 phases, speed 0-0.5 m/s, turning), white noise
    ``noise + vibration * speed``, and ``n_impacts`` half-sine pulses (speed 0.15-0.4 m/s, length drawn
    from ``stop_time``) with a decaying 70 Hz ringing, 4-8 s apart. Returns (imu, onset times)."""
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(4.0, 8.0, n_impacts)
    onsets = 2.0 + np.cumsum(gaps)
    dur = onsets[-1] + 3.0
    t = np.arange(0.0, dur, 1.0 / rate)
    acc = np.zeros((t.size, 2))
    speed = np.zeros(t.size)
    # driving between impacts: accelerate 0.4 s, cruise, decelerate 0.4 s, a sideways (turning) component
    prev = 0.0
    for tc in np.append(onsets, dur):
        a0, a1 = prev + 0.3, tc - 1.0
        if a1 - a0 > 1.0:
            ang = rng.uniform(-0.5, 0.5)
            up = (t >= a0) & (t < a0 + 0.4)
            down = (t >= a1 - 0.4) & (t < a1)
            acc[up] += 1.0 * np.array([math.cos(ang), math.sin(ang)])
            acc[down] -= 1.0 * np.array([math.cos(ang), math.sin(ang)])
            cruise = (t >= a0) & (t < a1)
            speed[cruise] = np.clip(np.minimum(t[cruise] - a0, a1 - t[cruise]) / 0.4, 0.0, 1.0) * 0.4
        prev = tc
    for tc in onsets:
        v = rng.uniform(0.15, 0.4)
        T = rng.uniform(*stop_time)
        ang = rng.uniform(-math.pi, math.pi)
        u = np.array([math.cos(ang), math.sin(ang)])
        tau = t - tc
        # the IMU reads the mean acceleration over each sample period (like the simulator's finite difference)
        lo, hi = np.clip(tau - 1.0 / rate, 0.0, T), np.clip(tau, 0.0, T)
        mean_pulse = 0.5 * v * (np.cos(math.pi * lo / T) - np.cos(math.pi * hi / T)) * rate
        ring_tau = tau - T
        ring = np.where((ring_tau >= 0) & (ring_tau < 0.035),
                        -0.5 * 0.5 * math.pi * v / T * np.sin(2 * math.pi * 70 * ring_tau) * np.exp(-np.clip(ring_tau, 0.0, None) / 0.008), 0.0)
        acc += (mean_pulse + ring)[:, None] * u
        speed[(tau > -0.5) & (tau < 0.0)] = v
    sig = noise + vibration * speed
    acc += sig[:, None] * rng.standard_normal((t.size, 2))
    full = np.column_stack([acc, np.full(t.size, 9.81)])
    return ImuSeries(t=1.7e9 + t, acc=full, gyro=np.zeros((t.size, 3))), 1.7e9 + onsets


def _recall_precision(imu: ImuSeries, onsets: np.ndarray, config: DetectionConfig | None = None) -> tuple[float, float, int]:
    c = detect_contacts(imu, config)
    hit = np.array([np.any(np.abs(c.t - tc) <= 0.1) for tc in onsets])
    true_det = np.array([np.any(np.abs(onsets - t) <= 0.1) for t in c.t])
    return float(hit.mean()), float(true_det.mean()) if len(c) else 1.0, len(c)


@pytest.mark.parametrize("rate,noise,vibration,stop_time", [
    (400.0, 0.3, 1.0, (0.01, 0.03)),  # noisy IMU with vibration
    (400.0, 0.15, 0.6, (0.07, 0.08)),  # soft impacts
    (100.0, 0.15, 0.6, (0.01, 0.05)),  # 100 Hz IMU
    (1000.0, 0.4, 1.0, (0.01, 0.08)),  # 1 kHz, noisiest of the zoo
])
def test_recall_precision_on_long_streams(rate, noise, vibration, stop_time):
    imu, onsets = _stream(rate, noise, vibration, stop_time, seed=int(rate + 100 * noise))
    recall, precision, n = _recall_precision(imu, onsets)
    assert recall >= 0.98 and precision >= 0.98, (recall, precision, n)


def test_long_soft_pulse_is_one_event_with_a_window_that_covers_it():
    """An 80 ms pulse: one event even with no debounce margin (refractory = window = 40 ms), its window
    extended to the end of the pulse lobe, direction from the whole lobe."""
    imu, onsets = _stream(400.0, 0.15, 0.6, (0.08, 0.08), seed=11, n_impacts=10)
    cfg = DetectionConfig(window=0.04, refractory=0.04, release=0.0)
    events, stats = detect_events(imu, cfg)
    assert len(events) == 10
    assert all(0.06 <= e.t_end - e.t <= 0.12 for e in events)
    # a fixed 40 ms window cuts the lobe: its first part is rejected (still high at the window's end),
    # the rest opens a second, late event (onset at the lobe_fraction crossing: no walk-back to the foot)
    fixed = DetectionConfig(window=0.04, window_max=0.04, refractory=0.04, release=0.0, onset_noise_k=0.0, onset_lookback=0.02)
    cut, cut_stats = detect_events(imu, fixed)
    assert cut_stats.rejected == {"sustained acceleration (no pulse end within window_max)": 10}
    assert np.median([e.t for e in cut] - onsets) > 0.03 > np.median([e.t for e in events] - onsets)


def test_acceleration_step_is_rejected_and_counted():
    """A change of driving acceleration (0 -> +1.3 -> -1.3 m/s^2, held) is no pulse: with a floor low enough
    to open on it, the lobe is still high at window_max, so each change is rejected with its reason."""
    rate = 400.0
    t = np.arange(0.0, 6.0, 1.0 / rate)
    a = np.where(t < 1.0, 0.0, np.where(t < 3.0, 1.3, -1.3))
    acc = np.column_stack([a, np.zeros_like(t), np.full_like(t, 9.81)])
    imu = ImuSeries(t=1.7e9 + t, acc=acc, gyro=np.zeros((t.size, 3)))
    assert len(detect_events(imu)[0]) == 0  # default: the level (1.3) is below the threshold
    events, stats = detect_events(imu, DetectionConfig(threshold=1.0, noise_k=0.0))
    assert events == []
    assert stats.rejected == {"sustained acceleration (no pulse end within window_max)": 2}
    # a weak pulse below min_impulse is counted too
    v, T = 0.05, 0.02
    r = t - 2.0
    lo, hi = np.clip(r - 1 / rate, 0, T), np.clip(r, 0, T)
    acc2 = np.column_stack([0.5 * v * (np.cos(np.pi * lo / T) - np.cos(np.pi * hi / T)) * rate, np.zeros_like(t), np.full_like(t, 9.81)])
    imu2 = ImuSeries(t=1.7e9 + t, acc=acc2, gyro=np.zeros((t.size, 3)))
    ok, _ = detect_events(imu2)
    assert len(ok) == 1 and ok[0].impulse == pytest.approx(v, rel=0.15)
    rej, st2 = detect_events(imu2, DetectionConfig(min_impulse=0.1))
    assert rej == [] and st2.rejected == {"impulse below min_impulse": 1}


def test_nonfinite_samples_are_skipped_and_counted():
    imu = _synthetic(30.0, 60.0)
    acc = imu.acc.copy()
    acc[100:103, 0] = np.nan
    events, stats = detect_events(ImuSeries(t=imu.t, acc=acc, gyro=imu.gyro))
    assert len(events) == 1 and stats.nonfinite_samples == 3


# --- the contact resolver ----------------------------------------------------------------------------

def test_auto_never_reads_truth(runs):
    """A run with meta.json true contacts and no bumper gives IMU contacts; without IMU samples no contacts."""
    run = runs[0]
    assert run.bumper is None and len(run.meta["contacts"]) == 7
    r = resolve_contacts(run)
    assert r.source == "imu" and r.requested == "auto" and "no bumper" in r.reason
    np.testing.assert_array_equal(r.contacts.t, detect_contacts(run.imu).t)
    blind = replace(run, imu=ImuSeries(t=np.zeros(0), acc=np.zeros((0, 3)), gyro=np.zeros((0, 3))))
    r0 = resolve_contacts(blind)
    assert r0.source == "none" and len(r0.contacts) == 0
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=run.meta["robot_radius"])
    for est in (localize_ekf(blind, esdf), localize_pf(blind, esdf, PFConfig(n_particles=50))):
        rep = est.extras["contact_report"]
        assert est.contacts_detected == est.contacts_used == 0 and rep["source"] == "none" and rep["found"] == 0
    with pytest.raises(RunError, match="no IMU samples"):
        resolve_contacts(blind, "imu")
    # truth only when asked for
    tr = resolve_contacts(blind, "truth")
    assert tr.source == "truth"
    np.testing.assert_allclose(tr.contacts.t, [c["t"] for c in run.meta["contacts"]])


def test_auto_prefers_a_usable_bumper_and_counts_drops(runs):
    run = runs[0]
    tc = resolve_contacts(run, "truth").contacts
    d = tc.direction.copy()
    d[2] = np.nan  # one event without a direction
    bumper = Contacts(tc.t, d, np.full(len(tc), np.nan), "bumper")
    r = resolve_contacts(replace(run, bumper=bumper))
    assert r.source == "bumper" and len(r.contacts) == 6
    rep = r.report()
    assert rep["found"] == 7 and rep["used"] == 6 and rep["dropped"] == {"bumper event without a usable direction": 1}
    # an empty or direction-less bumper topic is not usable: auto falls back to the IMU and says why
    r2 = resolve_contacts(replace(run, bumper=Contacts.empty("bumper")))
    assert r2.source == "imu" and "no events" in r2.reason
    with pytest.raises(RunError, match="bumper"):
        resolve_contacts(run, "bumper")
    with pytest.raises(ConfigError, match="contact source"):
        resolve_contacts(run, "meta")


def test_filters_report_every_contact(runs):
    run = runs[0]
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=run.meta["robot_radius"])
    est = localize_ekf(run, esdf)
    rep = est.extras["contact_report"]
    assert rep["source"] == "imu" and rep["found"] == 7
    assert rep["used"] + sum(rep["dropped"].values()) == rep["found"]
    assert est.contacts_used == rep["used"] and est.contacts_detected == 7
    # a contact far from every odometry stamp is dropped with its reason
    far = Contacts(np.array([run.odom.t[-1] + 10.0]), np.array([[1.0, 0.0]]), np.array([np.nan]), "imu")
    rep2 = localize_pf(run, esdf, PFConfig(n_particles=50), contacts=far).extras["contact_report"]
    assert rep2["requested"] == "given" and rep2["used"] == 0
    assert rep2["dropped"] == {"no odometry within max_contact_gap (0.25 s)": 1}


def test_smoother_takes_its_contacts_from_the_resolver(runs):
    from graphbounce.smoother import localize_run

    run = runs[0]
    esdf = build_esdf(load_map(run.meta["map"]), robot_radius=run.meta["robot_radius"])
    est = localize_run(run, esdf, "isam2", covariance=False)
    rep = est.extras["contact_report"]
    assert rep["source"] == "imu" and rep["requested"] == "auto" and rep["found"] == 7
    assert rep["used"] == est.contacts_used and rep["used"] + sum(rep["dropped"].values()) == 7
    assert est.extras["contact_source"] == "imu"
    with pytest.raises(RunError, match="bumper"):
        localize_run(run, esdf, "isam2", contacts="bumper", covariance=False)
