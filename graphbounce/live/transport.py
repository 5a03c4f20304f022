"""The middleware seam of ``live`` and ``play``: a :class:`Transport` interface with a Zenoh
implementation and an in-memory one (tests, no sockets).

A transport moves CDR payloads (with their encapsulation header) by ROS topic name. Subscribers
get a :class:`Received` per sample on the transport's own thread and must return quickly (``live``
only enqueues). Adding another middleware means one more subclass here.
"""

from __future__ import annotations

import json
import threading
import time
from abc import ABC, abstractmethod
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Callable

from graphbounce.errors import ConfigError, RunError
from graphbounce.live import ros

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"  # rmw_zenoh's router on the local host


@dataclass
class Received:
    """One sample as it arrived.

    Attributes:
        topic: ROS topic name it was subscribed under (``/odom``).
        payload: CDR bytes (with encapsulation header); empty if the sample was over the size bound.
        size: payload size on the wire (bytes).
        msgtype: type name the sender declared (``pkg/msg/Name``; rmw-zenoh keys and in-memory), or None.
        type_hash: RIHS01 hash from the key (rmw-zenoh), or None.
        attachment: the rmw_zenoh attachment (sequence number, source time, GID), or None.
        t_recv: ``time.perf_counter()`` at arrival (s), for latency.
        key: the key expression (Zenoh) or topic (in-memory).
    """

    topic: str
    payload: bytes
    size: int
    msgtype: str | None = None
    type_hash: str | None = None
    attachment: ros.Attachment | None = None
    t_recv: float = 0.0
    key: str = ""


Callback = Callable[[Received], None]


class Publisher(ABC):
    """Publishes CDR payloads on one topic."""

    topic: str
    msgtype: str

    @abstractmethod
    def put(self, payload: bytes) -> None:
        """Send one serialised message (CDR with encapsulation header)."""


@dataclass
class LinkStats:
    """Link events seen by a transport (a Zenoh transport opened/closed, an in-memory link cut)."""

    up: int = 0
    down: int = 0
    open: int = 0  # links open now (a session can have several: routers, peers)
    connected: bool = False  # any link open
    events: list[tuple[float, str]] = field(default_factory=list)  # (wall time s, "up"/"down")

    def record(self, up: bool) -> None:
        """Count one link event (one link opened, ``up``, or closed)."""
        if up:
            self.up += 1
            self.open += 1
        else:
            self.down += 1
            self.open = max(self.open - 1, 0)
        self.connected = self.open > 0
        self.events.append((time.time(), "up" if up else "down"))


class Transport(ABC):
    """Topic-based publish/subscribe of CDR payloads."""

    max_payload: int = 1 << 20
    link: LinkStats

    @abstractmethod
    def subscribe(self, topic: str, callback: Callback) -> None:
        """Call ``callback`` with every sample on ``topic`` (any type: the receiver checks it)."""

    @abstractmethod
    def advertise(self, topic: str, msgtype: str, depth: int = 10, block: bool = False) -> Publisher:
        """A publisher of ``msgtype`` (``pkg/msg/Name``) on ``topic``; ``depth`` is its KEEP_LAST QoS
        depth; ``block``: wait when the network is congested instead of dropping (a bag player)."""

    def declare_subscription(self, topic: str, msgtype: str, depth: int = 10) -> None:
        """Announce that this node subscribes to ``topic`` as ``msgtype`` (graph introspection only)."""

    @abstractmethod
    def unsubscribe_all(self) -> None:
        """Stop every subscription of this transport (no callback runs after this returns; publishers stay)."""

    @abstractmethod
    def describe(self) -> str:
        """One line saying what the transport connects to."""

    @abstractmethod
    def close(self) -> None:
        """Undeclare everything and release the network."""


# --------------------------------------------------------------------------------------------
# in memory


class InMemoryBus:
    """A process-local message bus: publishers' ``put`` calls the subscribers' callbacks synchronously.

    ``set_link(False)`` cuts the link: samples put meanwhile are lost (as over a dropped network
    link), and every attached transport counts the event.
    """

    def __init__(self) -> None:
        self._subs: dict[str, list[Callback]] = defaultdict(list)
        self._lock = threading.Lock()
        self._transports: list[InMemoryTransport] = []
        self.link_up = True
        self.lost = 0

    def attach(self, tr: "InMemoryTransport") -> None:
        with self._lock:
            self._transports.append(tr)
        tr.link.record(self.link_up)

    def set_link(self, up: bool) -> None:
        """Cut (False) or restore (True) the link."""
        if up == self.link_up:
            return
        self.link_up = up
        for tr in list(self._transports):
            tr.link.record(up)

    def subscribe(self, topic: str, cb: Callback) -> None:
        with self._lock:
            self._subs[topic].append(cb)

    def unsubscribe(self, topic: str, cb: Callback) -> None:
        with self._lock:
            if cb in self._subs.get(topic, ()):
                self._subs[topic].remove(cb)

    def put(self, topic: str, msgtype: str, payload: bytes, attachment: bytes | None) -> None:
        if not self.link_up:
            self.lost += 1
            return
        att = ros.decode_attachment(attachment)
        for cb in list(self._subs.get(topic, ())):
            cb(Received(topic=topic, payload=payload, size=len(payload), msgtype=msgtype, attachment=att,
                        t_recv=time.perf_counter(), key=topic))


class _MemPublisher(Publisher):
    def __init__(self, bus: InMemoryBus, topic: str, msgtype: str, gid: bytes) -> None:
        self.bus, self.topic, self.msgtype, self.gid, self.seq = bus, topic, msgtype, gid, 0

    def put(self, payload: bytes) -> None:
        self.seq += 1
        self.bus.put(self.topic, self.msgtype, payload, ros.encode_attachment(self.seq, ros.now_ns(), self.gid))


class InMemoryTransport(Transport):
    """A :class:`Transport` over an :class:`InMemoryBus` (shared by the player and the localizer)."""

    def __init__(self, bus: InMemoryBus, max_payload: int = 1 << 20) -> None:
        self.bus = bus
        self.max_payload = max_payload
        self.link = LinkStats()
        self._subs: list[tuple[str, Callback]] = []
        bus.attach(self)

    def subscribe(self, topic: str, callback: Callback) -> None:
        ros.check_topic(topic)
        limit = self.max_payload

        def guarded(r: Received) -> None:
            if r.size > limit:
                r = Received(r.topic, b"", r.size, r.msgtype, r.type_hash, r.attachment, r.t_recv, r.key)
            callback(r)

        self.bus.subscribe(topic, guarded)
        self._subs.append((topic, guarded))

    def unsubscribe_all(self) -> None:
        subs, self._subs = self._subs, []
        for topic, cb in subs:
            self.bus.unsubscribe(topic, cb)

    def advertise(self, topic: str, msgtype: str, depth: int = 10, block: bool = False) -> Publisher:
        ros.check_topic(topic)
        return _MemPublisher(self.bus, topic, msgtype, ros.gid_for(f"mem/{topic}/{id(self)}"))

    def describe(self) -> str:
        return "in-memory bus"

    def close(self) -> None:
        self.unsubscribe_all()


# --------------------------------------------------------------------------------------------
# Zenoh


def zenoh_config(connect: list[str] | None, listen: list[str] | None, scout: bool = False, mode: str = "peer") -> Any:
    """A ``zenoh.Config``: ``mode``, the connect/listen endpoints (Zenoh syntax ``tcp/HOST:PORT``),
    multicast scouting only when ``scout`` (rmw_zenoh's default is off too), and a connect that keeps
    retrying instead of failing when the router is not up yet."""
    import zenoh

    if mode not in ("peer", "client"):
        raise ConfigError(f"zenoh mode: expected peer or client, got {mode!r}")
    for ep in (connect or []) + (listen or []):
        proto, _, addr = ep.partition("/")
        if not proto or not addr or proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream"):
            raise ConfigError(f"endpoint {ep!r}: expected Zenoh syntax PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen or [])))
    cfg.insert_json5("scouting/multicast/enabled", "true" if scout else "false")
    cfg.insert_json5("connect/exit_on_failure", "false")
    # retry a lost connect endpoint quickly (robot networks drop and return)
    cfg.insert_json5("connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}))
    return cfg


class _ZenohPublisher(Publisher):
    def __init__(self, owner: "ZenohTransport", topic: str, msgtype: str, depth: int, block: bool = False) -> None:
        import zenoh

        self.topic, self.msgtype = topic, msgtype
        self.key = ros.topic_key(topic, msgtype, owner.keys, owner.domain)
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = owner.session.declare_publisher(self.key, congestion_control=cc)
        self.seq = 0
        self.gid = b""
        self._rmw = owner.keys == "rmw-zenoh"
        if self._rmw:
            token = ros.entity_token(owner.domain, owner.zid, owner.node, owner.next_entity_id(), "MP", topic, msgtype, depth)
            self.gid = ros.gid_for(token)
            owner.tokens.append(owner.session.liveliness().declare_token(token))

    def put(self, payload: bytes) -> None:
        self.seq += 1
        if self._rmw:
            self._pub.put(payload, attachment=ros.encode_attachment(self.seq, ros.now_ns(), self.gid))
        else:
            self._pub.put(payload)


class ZenohTransport(Transport):
    """A :class:`Transport` over a Zenoh session (``eclipse-zenoh``).

    Args:
        connect: endpoints to connect to (default, when ``listen`` is empty too: rmw_zenoh's local
            router ``tcp/127.0.0.1:7447``).
        listen: endpoints to listen on (default none: nothing is exposed).
        keys: "rmw-zenoh" or "bridge" (see :mod:`graphbounce.live.ros`).
        domain: ROS_DOMAIN_ID (rmw-zenoh keys).
        scout: enable UDP multicast scouting.
        node: ROS node name announced in liveliness tokens (rmw-zenoh keys).
        max_payload: samples larger than this (bytes) are delivered empty (and rejected by ``live``).
    """

    def __init__(self, connect: list[str] | None = None, listen: list[str] | None = None, keys: str = "rmw-zenoh",
                 domain: int = 0, scout: bool = False, mode: str = "peer", node: str = "graphbounce",
                 max_payload: int = 1 << 20) -> None:
        if keys not in ros.KEY_LAYOUTS:
            raise ConfigError(f"--keys: expected one of {ros.KEY_LAYOUTS}, got {keys!r}")
        if not (0 <= int(domain) <= 232):
            raise ConfigError(f"--domain: expected a ROS_DOMAIN_ID in 0..232, got {domain}")
        try:
            import zenoh
        except ImportError as exc:  # pragma: no cover - dependency of the package
            raise ConfigError("live/play need the eclipse-zenoh package (pip install eclipse-zenoh)") from exc
        if not connect and not listen:
            connect = [DEFAULT_CONNECT]
        self.connect, self.listen = list(connect or []), list(listen or [])
        self.keys, self.domain, self.node, self.scout, self.mode = keys, int(domain), node, scout, mode
        self.max_payload = max_payload
        self.link = LinkStats()
        try:
            self.session = zenoh.open(zenoh_config(self.connect, self.listen, scout, mode))
        except Exception as exc:  # noqa: BLE001 - zenoh raises ZError for bad endpoints, busy ports
            raise RunError(f"zenoh: cannot open a session (connect {self.connect}, listen {self.listen}): {exc}") from exc
        self.zid = str(self.session.zid())
        self.tokens: list[Any] = []
        self._subs: list[Any] = []
        self._entity = 0
        self._listener = self.session.info.declare_transport_events_listener(
            lambda ev: self.link.record(ev.kind == zenoh.SampleKind.PUT), history=True)
        if keys == "rmw-zenoh":
            self.tokens.append(self.session.liveliness().declare_token(ros.node_token(self.domain, self.zid, node)))

    def next_entity_id(self) -> int:
        """Next entity id within the node (rmw_zenoh numbers them per context)."""
        self._entity += 1
        return self._entity

    def subscribe(self, topic: str, callback: Callback) -> None:
        key = ros.subscription_key(topic, self.keys, self.domain)
        limit = self.max_payload
        rmw = self.keys == "rmw-zenoh"

        def on_sample(sample: Any) -> None:
            t = time.perf_counter()
            try:
                kx = str(sample.key_expr)
                zb = sample.payload
                n = len(zb)
                payload = zb.to_bytes() if n <= limit else b""
                att = sample.attachment
                msgtype, h = ros.parse_rmw_key(kx) if rmw else (None, None)
                callback(Received(topic, payload, n, msgtype, h, ros.decode_attachment(att.to_bytes() if att is not None else None), t, kx))
            except Exception:  # noqa: BLE001 - never let a bad sample kill zenoh's callback thread
                callback(Received(topic, b"", -1, None, None, None, t, ""))

        self._subs.append(self.session.declare_subscriber(key, on_sample))

    def declare_subscription(self, topic: str, msgtype: str, depth: int = 10) -> None:
        if self.keys == "rmw-zenoh":
            tok = ros.entity_token(self.domain, self.zid, self.node, self.next_entity_id(), "MS", topic, msgtype, depth)
            self.tokens.append(self.session.liveliness().declare_token(tok))

    def advertise(self, topic: str, msgtype: str, depth: int = 10, block: bool = False) -> Publisher:
        return _ZenohPublisher(self, topic, msgtype, depth, block)

    def unsubscribe_all(self) -> None:
        subs, self._subs = self._subs, []
        for sub in subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - already closed with the session
                pass

    def connected(self) -> bool:
        """Whether any router or peer is connected now."""
        info = self.session.info
        return bool(info.routers_zid() or info.peers_zid())

    def describe(self) -> str:
        parts = [f"zenoh {self.mode}", f"keys {self.keys}" + (f" (domain {self.domain})" if self.keys == "rmw-zenoh" else "")]
        parts.append("connect " + (", ".join(self.connect) if self.connect else "nothing"))
        parts.append("listen " + (", ".join(self.listen) if self.listen else "nothing"))
        parts.append("multicast scouting " + ("on" if self.scout else "off"))
        return "; ".join(parts)

    def close(self) -> None:
        self.unsubscribe_all()
        for tok in self.tokens:
            try:
                tok.undeclare()
            except Exception:  # noqa: BLE001
                pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass
