"""Benchmark ``graphbounce live``: receive-to-publish latency over a long replay, and the highest
replay rate the solver sustains without dropping samples.

Data: the simulated paper-localization run (50 Hz odometry, 400 Hz IMU, 7 contacts in 108 s),
looped end to end into one long replay (stamps continued, odometry re-anchored so it continues
from where the previous loop ended; the tour ends near its start). Messages go through the
in-memory transport (player in this process's main thread, the localizer's solver thread as in
``live``), or with ``--transport zenoh`` through a Zenoh session on loopback.

1. latency: the replay (``--hours`` of message time, default 1) at ``--rate`` x real time with the
   fixed-lag estimator and ``live``'s default settings; p50/p99 of receive-to-publish latency
   outside and at contacts, overall and per ``--block-min`` minutes of message time (flat = bounded
   cost), garbage-collector pauses and resident memory;
2. throughput: how many seconds of data per second the solver processes when fed back to back
   (256 samples at a time, as from a full queue: the upper bound of the replay rate), then a binary
   search (``--rate-range``, to ``--rate-tol``) for the highest replay rate sustained over
   ``--probe-s`` s of data: no drop, the player kept the pace, at most one second of data queued
   at its end (queue bound ``--queue-s`` s of data, default ``live``'s).

Prints medians and percentiles, with ``uptime`` at start and end (the machine may be shared);
``--json`` prints one object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graphbounce.core.geometry import compose, inverse  # noqa: E402
from graphbounce.io import rawmsg  # noqa: E402
from graphbounce.live import messages as m  # noqa: E402
from graphbounce.live.node import LiveConfig, LiveLocalizer  # noqa: E402
from graphbounce.live.player import RecordedMessage, load_messages  # noqa: E402
from graphbounce.live.transport import InMemoryBus, InMemoryTransport, Received, Transport  # noqa: E402


IMU_BLOCK_S = [LiveConfig.imu_block_s]  # set from --imu-block-s


def build_run(out: Path, seed: int = 0) -> tuple[Path, Any, np.ndarray]:
    """Simulate the paper run once (cached in ``out``); returns (bag path, ESDF, end-to-start motion)."""
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map
    from graphbounce.io.bags import write_run
    from graphbounce.sim.scenarios import default_map_path, run_scenario

    bag = out / f"paper-seed{seed}"
    if not (bag / "metadata.yaml").exists():
        write_run(run_scenario("paper-localization", seed=seed), bag)
    from graphbounce.core.geometry import between
    from graphbounce.io.bags import read_run

    gt = read_run(bag).ground_truth
    return bag, build_esdf(load_map(default_map_path()), robot_radius=0.2), between(gt.pose[-1], gt.pose[0])


def _set_stamp(buf: bytearray, t: float) -> None:
    ns = int(round(t * 1e9))
    struct.pack_into("<iI", buf, 4, ns // 1_000_000_000, ns % 1_000_000_000)


def _gyro_z_offset(buf: bytes) -> int:
    lay = rawmsg.read_layout(buf, m.IMU)
    assert lay is not None
    return lay.offsets["angular_velocity"] + 16


def _odom_pose_offset(buf: bytes) -> int:
    lay = rawmsg.read_layout(buf, m.ODOMETRY)
    assert lay is not None
    return lay.offsets["position"]


def looped(base: list[RecordedMessage], seconds: float, bridge: np.ndarray | None = None) -> Iterator[RecordedMessage]:
    """``base`` repeated until ``seconds`` of message time, stamps and record times continued and
    each loop's odometry re-anchored at the previous loop's last odometry pose composed with
    ``bridge`` (the true motion from the tour's end pose back to its start pose: the tour ends at
    its start position but turned, so the replayed robot turns back in place between loops).

    The gyro turns too: the IMU samples strictly inside the one odometry period between loops get
    the yaw rate whose trapezoidal integral (as the smoother integrates the gyro) is the bridge's
    turn, so a smoother that fuses the gyro sees the same turn as the odometry."""
    bridge = np.zeros(3) if bridge is None else np.asarray(bridge, float)
    odo = [x for x in base if x.topic == "/odom"]
    first, last = m.decode_odometry(odo[0].payload), m.decode_odometry(odo[-1].payload)
    period = float(np.median(np.diff([m.decode_odometry(x.payload).t for x in odo[:200]])))
    span = last.t - first.t + period
    t_start = base[0].t
    imu_t = np.array([m.decode_imu(x.payload).t for x in base if x.topic == "/imu"])
    # the gap between loops on the continued timeline, relative to the last odometry stamp: (0, period)
    rel = np.concatenate([imu_t[imu_t > last.t] - last.t, imu_t[imu_t < first.t] - first.t + period])
    rel = np.concatenate([imu_t[imu_t <= last.t][-1:] - last.t, rel, imu_t[imu_t >= first.t][:1] - first.t + period])
    inside = (rel > 0) & (rel < period)
    if inside.any():  # the last one keeps its rate: the integral is extrapolated from it to the next odometry stamp
        inside[np.flatnonzero(inside)[-1]] = False
    w = np.zeros_like(rel)
    w[1:-1] = 0.5 * (rel[2:] - rel[:-2])
    extra = float(bridge[2] / w[inside].sum()) if inside.any() else 0.0  # rad/s added inside the gap
    # which base IMU messages lie inside the gap: after the last odometry (their loop's tail) or
    # before the first (the next loop's head)
    stamp = {i: m.decode_imu(x.payload).t for i, x in enumerate(base) if x.topic == "/imu"}
    lo, hi = (float(rel[inside].min()), float(rel[inside].max())) if inside.any() else (1.0, 0.0)
    in_tail = {i for i, t in stamp.items() if lo - 1e-9 <= t - last.t <= hi + 1e-9}
    in_head = {i for i, t in stamp.items() if lo - 1e-9 <= t - first.t + period <= hi + 1e-9}
    anchor = np.zeros(3)
    k = 0
    while True:
        shift = k * span
        for i, x in enumerate(base):
            if k > 0 and x.topic == "/initialpose":
                continue
            if x.t - t_start + shift >= seconds:
                return
            turn = extra != 0.0 and (i in in_tail or (k > 0 and i in in_head))
            if k == 0 and not turn:
                yield x
                continue
            buf = bytearray(x.payload)
            sec, ns = struct.unpack_from("<iI", buf, 4)
            _set_stamp(buf, sec + 1e-9 * ns + shift)
            if turn:
                off = _gyro_z_offset(x.payload)
                struct.pack_into("<d", buf, off, struct.unpack_from("<d", x.payload, off)[0] + extra)
            if x.topic == "/odom":
                off = _odom_pose_offset(x.payload)
                d = struct.unpack_from("<7d", x.payload, off)
                yaw = math.atan2(2.0 * (d[6] * d[5] + d[3] * d[4]), 1.0 - 2.0 * (d[4] ** 2 + d[5] ** 2))
                p = compose(anchor, np.array([d[0], d[1], yaw]))
                struct.pack_into("<7d", buf, off, p[0], p[1], d[2], 0.0, 0.0, math.sin(p[2] / 2), math.cos(p[2] / 2))
            yield RecordedMessage(x.t + shift, x.topic, x.msgtype, bytes(buf))
        k += 1
        anchor = compose(compose(compose(anchor, last.pose), bridge), inverse(first.pose))


def replay(live: LiveLocalizer, source: Transport, msgs: Iterator[RecordedMessage], rate: float) -> dict[str, float]:
    """Publish ``msgs`` at ``rate`` x their record-time spacing; returns wall time, message count and
    the solver queue's largest depth (sampled every 64 messages) and its depth at the end."""
    pubs: dict[str, Any] = {}
    n = depth = 0
    w0 = time.monotonic()
    t0 = None
    for x in msgs:
        if t0 is None:
            t0 = x.t
        due = w0 + (x.t - t0) / rate
        ahead = due - time.monotonic()
        if ahead > 0.0005:
            time.sleep(ahead)
        p = pubs.get(x.topic)
        if p is None:
            p = pubs[x.topic] = source.advertise(x.topic, x.msgtype)
        p.put(x.payload)
        n += 1
        if n % 64 == 0:
            depth = max(depth, live.intake.queued)
    return {"wall_s": time.monotonic() - w0, "messages": n, "max_queued": depth, "queued_at_end": live.intake.queued}


def _transports(kind: str) -> tuple[Transport, Transport, Any]:
    if kind == "memory":
        bus = InMemoryBus()
        return InMemoryTransport(bus), InMemoryTransport(bus), None
    import socket

    from graphbounce.live.transport import ZenohTransport

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    a = ZenohTransport(listen=[f"tcp/127.0.0.1:{port}"])
    b = ZenohTransport(connect=[f"tcp/127.0.0.1:{port}"], node="bench_player")
    time.sleep(1.0)
    return a, b, (a, b)


def latency_run(base: list[RecordedMessage], esdf: Any, bridge: np.ndarray, seconds: float, rate: float, estimator: str, transport: str,
                block_min: float) -> dict[str, Any]:
    """Long replay into ``live``; latency percentiles overall and per block of message time."""
    sink, source, closers = _transports(transport)
    live = LiveLocalizer(esdf, sink, LiveConfig(estimator=estimator, imu_block_s=IMU_BLOCK_S[0]))
    live.start()
    rss0 = _rss_mb()
    cpu0, scpu0 = time.process_time(), _thread_cpu_s(live)
    info = replay(live, source, looped(base, seconds, bridge), rate)
    live.drain(600.0)
    cpu1, scpu1 = time.process_time(), _thread_cpu_s(live)
    live.stop()
    s = live.summary()
    out: dict[str, Any] = {"seconds_of_data": seconds, "rate": rate, "estimator": estimator, "transport": transport,
                           "wall_s": info["wall_s"], "messages": info["messages"], "dropped": s["dropped_total"],
                           "rejected": s["rejected_total"], "keyframes": s["keyframes"], "contacts_used": s["contacts_used"],
                           "contacts_detected": s["contacts_detected"], "latency": s["latency"], "rss_mb": [rss0, _rss_mb()],
                           "gc_pauses": s["profile"]["gc"] if "profile" in s else {}, "profile": s.get("profile", {}),
                           "cpu_s": {"process": round(cpu1 - cpu0, 2), "solver_thread": round(scpu1 - scpu0, 2)},
                           "cpu_us_per_message": {"process": round(1e6 * (cpu1 - cpu0) / max(info["messages"], 1), 1),
                                                  "solver_thread": round(1e6 * (scpu1 - scpu0) / max(info["messages"], 1), 1)},
                           "predictions_published": s["predictions_published"], "keyframes_predicted": s["keyframes_predicted"]}
    t, lat, at_c = live.latency_samples()
    blocks = []
    if t.size:
        b = ((t - t[0]) // (block_min * 60.0)).astype(int)
        for k in np.unique(b):
            sel = b == k
            blocks.append({"block": int(k), "from_min": float(k * block_min),
                           "outside_contacts": _pct(lat[sel & ~at_c]) if np.any(sel & ~at_c) else None,
                           "at_contacts": _pct(lat[sel & at_c]) if np.any(sel & at_c) else None})
    out["blocks"] = blocks
    if closers:
        for c in closers:
            c.close()
    return out


def _pct(x: Any) -> dict[str, float]:
    a = np.asarray(x) * 1e3
    return {"n": int(a.size), "p50_ms": round(float(np.percentile(a, 50)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3)}


def _uptime() -> str:
    """The ``uptime`` line (load averages over 1, 5, 15 min)."""
    try:
        import subprocess

        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _thread_cpu_s(live: LiveLocalizer) -> float:
    """CPU time (user + system, s) of the localizer's solver thread so far (Linux ``/proc``; nan elsewhere)."""
    tid = live.solver_thread_id
    try:
        with open(f"/proc/self/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def _rss_mb() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return round(int(line.split()[1]) / 1024.0, 1)
    except OSError:
        pass
    return float("nan")


def throughput(base: list[RecordedMessage], esdf: Any, estimator: str, repeats: int = 3, chunk: int = 256) -> dict[str, Any]:
    """Seconds of data processed per wall second when the solver is fed back to back (no pacing),
    ``chunk`` samples at a time (what the solver thread takes from a full queue)."""
    xs = []
    data_s = base[-1].t - base[0].t
    for _ in range(repeats):
        bus = InMemoryBus()
        live = LiveLocalizer(esdf, InMemoryTransport(bus), LiveConfig(estimator=estimator, imu_block_s=IMU_BLOCK_S[0]))
        live.outputs.advertise(InMemoryTransport(bus))
        rs = [Received(x.topic, x.payload, len(x.payload), x.msgtype, None, None, 0.0, x.topic) for x in base]
        t = time.perf_counter()
        for i in range(0, len(rs), chunk):
            now = time.perf_counter()
            for r in rs[i:i + chunk]:
                r.t_recv = now
            live.handle(rs[i:i + chunk])
        live.flush()
        xs.append(data_s / (time.perf_counter() - t))
    return {"x_realtime_median": float(np.median(xs)), "x_realtime": [round(v, 2) for v in xs], "data_s": data_s}


def probe(base: list[RecordedMessage], esdf: Any, bridge: np.ndarray, estimator: str, rate: float, probe_s: float,
          queue_s: float | None) -> dict[str, Any]:
    """One replay of ``probe_s`` s of data at ``rate``, queue bound = ``queue_s`` s of data (450
    samples per s: 50 Hz odometry + 400 Hz IMU; None: ``LiveConfig``'s default). Sustained = no
    drop, the player kept the pace (>= 95 %) and at its end at most one second of data was queued."""
    bus = InMemoryBus()
    qs = LiveConfig.queue_size if queue_s is None else max(int(450 * queue_s), 1)
    live = LiveLocalizer(esdf, InMemoryTransport(bus), LiveConfig(estimator=estimator, queue_size=qs, imu_block_s=IMU_BLOCK_S[0]))
    live.start()
    info = replay(live, InMemoryTransport(bus), looped(base, probe_s, bridge), rate)
    live.drain(300.0)
    live.stop()
    s = live.summary()
    achieved = probe_s / info["wall_s"]
    return {"rate": rate, "queue_size": qs, "dropped": s["dropped_total"], "wall_s": round(info["wall_s"], 2),
            "achieved_rate": round(achieved, 2), "max_queued": info["max_queued"], "queued_at_end": info["queued_at_end"],
            "sustained": s["dropped_total"] == 0 and achieved >= 0.95 * rate and info["queued_at_end"] <= 450,
            "latency_all_p99_ms": s["latency"]["all"]["p99_ms"], "load_avg": os.getloadavg()[0]}


def search_rate(base: list[RecordedMessage], esdf: Any, bridge: np.ndarray, estimator: str, lo: float, hi: float, probe_s: float,
                queue_s: float | None, tol: float) -> tuple[float | None, list[dict[str, Any]]]:
    """Binary search (on a log scale, to a ratio ``1 + tol``) for the highest replay rate sustained
    without drops; ``lo`` is tried first (None when even it fails), ``hi`` next."""
    probes = [probe(base, esdf, bridge, estimator, lo, probe_s, queue_s)]
    if not probes[-1]["sustained"]:
        return None, probes
    probes.append(probe(base, esdf, bridge, estimator, hi, probe_s, queue_s))
    if probes[-1]["sustained"]:
        return hi, probes
    good, bad = lo, hi
    while bad / good > 1.0 + tol:
        mid = round(math.sqrt(good * bad), 1)
        if not good < mid < bad:
            break
        p = probe(base, esdf, bridge, estimator, mid, probe_s, queue_s)
        probes.append(p)
        if p["sustained"]:
            good = mid
        else:
            bad = mid
    return good, probes


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="length of the latency replay in hours of message time")
    ap.add_argument("--rate", type=float, default=10.0, help="latency replay speed (x real time)")
    ap.add_argument("--estimator", choices=["fixed-lag", "isam2"], default="fixed-lag")
    ap.add_argument("--transport", choices=["memory", "zenoh"], default="memory")
    ap.add_argument("--imu-block-s", type=float, default=LiveConfig.imu_block_s, help="LiveConfig.imu_block_s (s)")
    ap.add_argument("--block-min", type=float, default=10.0, help="latency blocks (minutes of message time)")
    ap.add_argument("--rate-range", type=float, nargs=2, default=[5.0, 80.0], metavar=("LO", "HI"),
                    help="binary search for the highest replay rate without drops between these (x real time)")
    ap.add_argument("--rate-tol", type=float, default=0.1, help="stop the search when HI/LO < 1 + this")
    ap.add_argument("--probe-s", type=float, default=120.0, help="seconds of data per rate probe")
    ap.add_argument("--queue-s", type=float, default=None,
                    help="queue bound of the rate probes, in seconds of data (default: LiveConfig.queue_size samples)")
    ap.add_argument("--skip-latency", action="store_true")
    ap.add_argument("--skip-rates", action="store_true")
    ap.add_argument("--cache", default="/tmp/graphbounce-bench-live", help="folder for the simulated run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    IMU_BLOCK_S[0] = args.imu_block_s
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    bag, esdf, bridge = build_run(cache)
    base = load_messages(bag)
    res: dict[str, Any] = {"uptime": _uptime(), "load_avg": os.getloadavg(), "cpus": os.cpu_count(), "base_run_s": base[-1].t - base[0].t,
                           "imu_block_s": args.imu_block_s}
    if not args.skip_rates:
        res["throughput"] = throughput(base, esdf, args.estimator)
        best, probes = search_rate(base, esdf, bridge, args.estimator, args.rate_range[0], args.rate_range[1], args.probe_s,
                                   args.queue_s, args.rate_tol)
        res["rate_probes"] = sorted(probes, key=lambda p: p["rate"])
        res["max_rate_without_drops"] = best
    if not args.skip_latency:
        res["latency_run"] = latency_run(base, esdf, bridge, args.hours * 3600.0, args.rate, args.estimator, args.transport, args.block_min)
    res["load_avg_end"] = os.getloadavg()
    res["uptime_end"] = _uptime()
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"machine: {res['cpus']} cpus; imu_block_s {args.imu_block_s}")
    print(f"  start: {res['uptime']}")
    print(f"  end:   {res['uptime_end']}")
    if "throughput" in res:
        th = res["throughput"]
        print(f"throughput ({args.estimator}, back to back): {th['x_realtime_median']:.1f}x real time (runs {th['x_realtime']})")
        for p in res["rate_probes"]:
            print(f"  replay {p['rate']:>5g}x for {args.probe_s:g} s of data (queue bound {p['queue_size']}): dropped {p['dropped']}, "
                  f"achieved {p['achieved_rate']}x, queue max {p['max_queued']} / at end {p['queued_at_end']}, "
                  f"{'sustained' if p['sustained'] else 'NOT sustained'}, p99 {p['latency_all_p99_ms']} ms, load {p['load_avg']:.1f}")
        print(f"highest replay rate without drops: {res['max_rate_without_drops']}x")
    if "latency_run" in res:
        lr = res["latency_run"]
        la = lr["latency"]
        print(f"latency replay: {lr['seconds_of_data'] / 3600:.2f} h of data at {lr['rate']:g}x ({lr['transport']}, {lr['estimator']}): "
              f"{lr['messages']} messages in {lr['wall_s']:.0f} s, dropped {lr['dropped']}, contacts {lr['contacts_used']}/{lr['contacts_detected']}, "
              f"RSS {lr['rss_mb'][0]} -> {lr['rss_mb'][1]} MB")
        print(f"  CPU: process {lr['cpu_s']['process']} s ({lr['cpu_us_per_message']['process']} us/message), solver thread "
              f"{lr['cpu_s']['solver_thread']} s ({lr['cpu_us_per_message']['solver_thread']} us/message); "
              f"predictions published {lr['predictions_published']}, keyframes predicted {lr['keyframes_predicted']}/{lr['keyframes']}")
        print("  garbage-collector pauses: " + "; ".join(f"{g} n={v['n']} p99 {v['p99_ms']} max {v['max_ms']} ms total {v['total_s']} s"
                                                     for g, v in lr["gc_pauses"].items()))
        print("  solver stages (wall time per call):")
        for k, v in lr["profile"].get("stages", {}).items():
            print(f"    {k:26s} n={v['n']:<8d} p50 {v['p50_ms']} ms  p99 {v['p99_ms']} ms  max {v['max_ms']} ms  total {v['total_s']} s")
        for k, v in lr["profile"].get("breakdown", {}).items():
            print(f"  latency components, {k} (mean ms): " + ", ".join(f"{a} {b}" for a, b in v.items()))
        for k in ("outside_contacts", "at_contacts", "keyframes_solved"):
            print(f"  {k:17s} p50 {la[k]['p50_ms']:.2f} ms  p99 {la[k]['p99_ms']:.2f} ms  max {la[k]['max_ms']:.1f} ms  (n={la[k]['n']})")
        for b in lr["blocks"]:
            o, c = b["outside_contacts"], b["at_contacts"]
            print(f"  from {b['from_min']:5.0f} min: outside p50 {o['p50_ms'] if o else '-'} p99 {o['p99_ms'] if o else '-'} ms; "
                  f"at contacts p50 {c['p50_ms'] if c else '-'} p99 {c['p99_ms'] if c else '-'} ms (n={c['n'] if c else 0})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
