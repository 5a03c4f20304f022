"""``graphbounce play RUN``: publish a recorded run over Zenoh with its original timing (``ros2 bag play``).

The original CDR payloads of ``--topics`` (default: every topic of a type ``live`` reads, Odometry, Imu
and PoseWithCovarianceStamped, whatever its name) go out in bag order,
spaced by record time divided by ``--rate``, with ``--loop`` until SIGINT/SIGTERM; keys in the
rmw_zenoh layout (with the rmw_zenoh attachment and liveliness tokens) or the bridge's plain
topic keys. Same connection defaults as ``live``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections import Counter
from typing import Any


PEER_WAIT_S = 2.0  # how long play waits for a router or peer before warning (s)


def wait_for_peer(transport: Any, timeout: float, stop: threading.Event) -> bool:
    """Wait up to ``timeout`` s (or until ``stop``) for the transport to reach a router or peer;
    True as soon as one is connected."""
    import time

    end = time.monotonic() + timeout
    while True:
        if transport.connected():
            return True
        if time.monotonic() >= end or stop.wait(0.05):
            return False


def run(args: argparse.Namespace) -> int:
    """Run ``graphbounce play``; see the module docstring."""
    from graphbounce.commands.live import _endpoints
    from graphbounce.io.atomic import dumps
    from graphbounce.live.player import INPUT_TYPES, load_messages, play
    from graphbounce.live.transport import ZenohTransport

    msgs = load_messages(args.run, topics=args.topics, types=None if args.topics else INPUT_TYPES)
    counts = Counter((mm.topic, mm.msgtype) for mm in msgs)
    print("graphbounce play: " + ", ".join(f"{t} ({ty}, {n})" for (t, ty), n in sorted(counts.items())), file=sys.stderr, flush=True)
    connect, listen = _endpoints(args.connect), _endpoints(args.listen)
    domain = args.domain if args.domain is not None else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    transport = ZenohTransport(connect=connect, listen=listen, keys=args.keys, domain=domain, scout=args.scout,
                               mode=args.mode, node="graphbounce_player")
    print(f"graphbounce play: {transport.describe()}", file=sys.stderr, flush=True)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:  # noqa: ARG001
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not wait_for_peer(transport, PEER_WAIT_S, stop) and not stop.is_set():
            where = ", ".join(transport.connect) if transport.connect else "nothing (listening on " + ", ".join(transport.listen) + ")"
            print(f"graphbounce play: warning: no Zenoh router or peer reachable after {PEER_WAIT_S:g} s (connect {where}); "
                  "publishing anyway, nobody receives it until one connects", file=sys.stderr, flush=True)
        if args.wait > 0:
            stop.wait(args.wait)  # let subscribers discover this session first
        stats = play(msgs, transport, rate=args.rate, loop=args.loop, stop=stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        transport.close()
    topics = sorted({m.topic for m in msgs})
    result = {"run": str(args.run), "topics": topics, "messages": len(msgs), **stats, "rate": args.rate, "keys": args.keys}
    if args.json:
        print(dumps(result))
    else:
        print(f"published {stats['published']} messages of {', '.join(topics)} in {stats['wall_s']:.2f} s "
              f"({stats['loops']} loop(s), rate {args.rate:g}x)")
    return 0
