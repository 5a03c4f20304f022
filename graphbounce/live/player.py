"""``graphbounce play``: publish a recorded run's messages with their original timing, like ``ros2 bag play``.

Messages are read once with rosbags (ROS 2 bag directory, ``.mcap`` or ROS 1 ``.bag``) as their
original serialised payloads: CDR for ROS 2 bags (published unchanged); a ROS 1 message is
deserialised and re-serialised as the ROS 2 message of the same name (field by field; ROS 1's
``Header.seq`` has no ROS 2 counterpart and is dropped). They go out in bag record-time order,
the gaps between record times divided by ``rate``.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from graphbounce.errors import ConfigError, RunError
from graphbounce.live.transport import Publisher, Transport

DEFAULT_TOPICS = ("/initialpose", "/odom", "/imu")
#: the message types ``live`` reads (``play``'s default selection, whatever the topics are called)
INPUT_TYPES = ("nav_msgs/msg/Odometry", "sensor_msgs/msg/Imu", "geometry_msgs/msg/PoseWithCovarianceStamped")


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a run: record time (s), topic, type name and CDR payload."""

    t: float
    topic: str
    msgtype: str
    payload: bytes


def _to_ros2(obj: Any, store2: Any) -> Any:
    """A ROS 1 message object (rosbags) as the ROS 2 message class of the same type name, field by field."""
    name = getattr(obj, "__msgtype__", None)
    if name is None:
        return obj
    cls = store2.types.get(name)
    if cls is None:
        raise RunError(f"play: ROS 1 type {name} has no ROS 2 definition to convert to")
    kw = {}
    for f in dataclasses.fields(cls):
        v = getattr(obj, f.name)
        if isinstance(v, list):
            v = [_to_ros2(x, store2) for x in v]
        elif hasattr(v, "__msgtype__"):
            v = _to_ros2(v, store2)
        kw[f.name] = v
    return cls(**kw)


def load_messages(path: str | Path, topics: Sequence[str] | None = DEFAULT_TOPICS,
                  types: Sequence[str] | None = None) -> list[RecordedMessage]:
    """Read the messages of ``topics`` (None: all) whose type is one of ``types`` (None: any) from the
    run at ``path``, in record-time order.

    Raises:
        RunError: unreadable bag, or none of ``topics`` (of ``types``) in it.
    """
    from rosbags.highlevel import AnyReader

    from graphbounce.io.bags import typestore

    p = Path(path)
    if not p.exists():
        raise RunError(f"{p}: no such run (expected a ROS 2 bag directory, .mcap or ROS 1 .bag)")
    bag = p
    if p.is_dir() and not (p / "metadata.yaml").exists():
        found = sorted(list(p.glob("*.bag")) + list(p.glob("*.mcap")))
        if len(found) != 1:
            raise RunError(f"{p}: not a ROS 2 bag directory (no metadata.yaml) and not exactly one .bag/.mcap inside")
        bag = found[0]
    out: list[RecordedMessage] = []
    try:
        with AnyReader([bag], default_typestore=typestore(False)) as reader:
            conns = [c for c in reader.connections if (topics is None or c.topic in topics) and (types is None or c.msgtype in types)]
            if not conns:
                have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
                want = f"the topics {list(topics)}" if topics is not None else "any topic"
                raise RunError(f"{p}: {want}{f' of types {list(types)}' if types else ''} not in the bag (it has: {have})")
            ros1 = not reader.is2
            store2 = typestore(False)
            for conn, t_ns, raw in reader.messages(connections=conns):
                if ros1:
                    msg = _to_ros2(reader.deserialize(raw, conn.msgtype), store2)
                    payload = bytes(store2.serialize_cdr(msg, conn.msgtype))
                else:
                    payload = bytes(raw)
                out.append(RecordedMessage(t_ns * 1e-9, conn.topic, conn.msgtype, payload))
    except RunError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises many types for bad files
        raise RunError(f"{bag}: cannot read the bag ({type(exc).__name__}: {exc})") from exc
    return out


def play(
    msgs: Sequence[RecordedMessage],
    transport: Transport,
    rate: float = 1.0,
    loop: bool = False,
    stop: threading.Event | None = None,
    on_message: Callable[[RecordedMessage], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], object] | None = None,
) -> dict[str, int | float]:
    """Publish ``msgs`` on ``transport`` with their record-time spacing divided by ``rate``.

    Args:
        msgs: messages in record-time order (:func:`load_messages`).
        transport: where to publish (one publisher per topic, declared up front).
        rate: playback speed (1 = real time, 10 = ten times faster).
        loop: start again from the first message after the last one, until ``stop`` is set.
        stop: set it to end playback early.
        on_message: called after each message is published (e.g. fault injection in tests).
        clock, sleep: time source and wait (s); the default wait is ``stop.wait``, so setting ``stop``
            (SIGINT) ends a long gap in the recording at once.

    Returns:
        ``{"published": n, "loops": k, "wall_s": s}``.
    """
    if not (rate > 0 and rate < float("inf")):
        raise ConfigError(f"--rate: expected a positive finite speed factor, got {rate}")
    if not msgs:
        raise RunError("play: no messages to publish")
    pubs: dict[str, Publisher] = {}
    for mm in msgs:
        if mm.topic not in pubs:
            pubs[mm.topic] = transport.advertise(mm.topic, mm.msgtype, depth=10, block=True)
    stop = stop or threading.Event()
    wait = sleep if sleep is not None else stop.wait
    n, loops = 0, 0
    w0 = clock()
    while not stop.is_set():
        t0 = msgs[0].t
        start = clock()
        for mm in msgs:
            if stop.is_set():
                break
            due = start + (mm.t - t0) / rate
            ahead = due - clock()
            if ahead > 0.0005:
                wait(ahead)
                if stop.is_set():
                    break
            pubs[mm.topic].put(mm.payload)
            n += 1
            if on_message is not None:
                on_message(mm)
        loops += 1
        if not loop:
            break
    return {"published": n, "loops": loops, "wall_s": clock() - w0}
