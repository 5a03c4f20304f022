"""How ROS 2 topics map onto Zenoh: key expressions, the rmw_zenoh attachment, liveliness tokens.

Two key layouts:

* ``rmw-zenoh`` (ROS 2 Jazzy and later with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp``): a topic is the
  key ``<domain>/<topic without leading/trailing '/'>/<DDS type name>/<RIHS01 type hash>``, e.g.
  ``0/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc9...``. Every sample carries a 33-byte
  attachment: sequence number (int64 LE), source timestamp (ns since the UNIX epoch, int64 LE),
  the GID length (one byte, 16) and the 16-byte publisher GID. Each node and each of its
  publishers/subscriptions declares a liveliness token under ``@ros2_lv/<domain>/...`` so that
  ``ros2 node list`` / ``ros2 topic list`` see them.
* ``bridge`` (``zenoh-bridge-ros2dds`` in front of any DDS-based ROS 2): a topic is the plain key
  ``<topic without leading '/'>``; no attachment, no type information in the key.

Payloads are CDR with the 4-byte encapsulation header in both layouts.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass

import xxhash

from graphbounce.errors import ConfigError
from graphbounce.live.typehash import dds_type_name, rihs01

KEY_LAYOUTS = ("rmw-zenoh", "bridge")
ADMIN_SPACE = "@ros2_lv"
GID_SIZE = 16
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE
#: QoS part of a liveliness token: rmw_zenoh writes only the values that differ from its defaults
#: (RELIABLE, VOLATILE, KEEP_LAST, depth 42, infinite deadline/lifespan/lease), here a depth.
QOS_DEFAULT_DEPTH = 42


def strip_slashes(topic: str) -> str:
    """``/a/b/`` -> ``a/b`` (rmw_zenoh's topic part of a key expression)."""
    return topic.strip("/")


def mangle(name: str) -> str:
    """Replace every ``/`` by ``%`` (rmw_zenoh's liveliness-token mangling)."""
    return name.replace("/", "%")


def check_topic(topic: str) -> str:
    """Validate a ROS 2 topic name (absolute, no wildcards or empty chunks) and return it."""
    bad = set("*$?#") & set(topic)
    if not topic.startswith("/") or bad or "//" in topic or len(strip_slashes(topic)) == 0:
        raise ConfigError(f"topic {topic!r}: expected an absolute ROS 2 name such as /odom (no '*', '$', '?', '#', '//')")
    return topic


def topic_key(topic: str, msgtype: str, layout: str, domain: int = 0) -> str:
    """The key expression a publisher of ``topic`` (type ``pkg/msg/Name``) puts samples on."""
    check_topic(topic)
    if layout == "rmw-zenoh":
        return f"{int(domain)}/{strip_slashes(topic)}/{dds_type_name(msgtype)}/{rihs01(msgtype)}"
    if layout == "bridge":
        return strip_slashes(topic)
    raise ConfigError(f"--keys: expected one of {KEY_LAYOUTS}, got {layout!r}")


def subscription_key(topic: str, layout: str, domain: int = 0) -> str:
    """The key expression subscribing to ``topic`` whatever its type (rmw-zenoh: wildcards for type and hash)."""
    check_topic(topic)
    if layout == "rmw-zenoh":
        return f"{int(domain)}/{strip_slashes(topic)}/*/*"
    if layout == "bridge":
        return strip_slashes(topic)
    raise ConfigError(f"--keys: expected one of {KEY_LAYOUTS}, got {layout!r}")


def parse_rmw_key(key: str) -> tuple[str | None, str | None]:
    """(ROS type name ``pkg/msg/Name``, type hash) from an rmw_zenoh topic key; (None, None) if it has none."""
    parts = key.split("/")
    if len(parts) < 4:
        return None, None
    dds, h = parts[-2], parts[-1]
    pieces = dds.split("::")
    if len(pieces) != 4 or pieces[2] != "dds_" or not pieces[3].endswith("_"):
        return None, h
    return f"{pieces[0]}/{pieces[1]}/{pieces[3][:-1]}", h


def encode_attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """The rmw_zenoh sample attachment: seq (int64 LE), source time (ns, int64 LE), 16, GID (16 bytes)."""
    if len(gid) != GID_SIZE:
        raise ConfigError(f"publisher GID must be {GID_SIZE} bytes, got {len(gid)}")
    return struct.pack("<qqB", int(seq), int(stamp_ns), GID_SIZE) + bytes(gid)


@dataclass(frozen=True)
class Attachment:
    """A decoded rmw_zenoh attachment: sequence number, source timestamp (ns since epoch), publisher GID."""

    seq: int
    stamp_ns: int
    gid: bytes


def decode_attachment(raw: bytes | None) -> Attachment | None:
    """Decode an rmw_zenoh attachment; None if absent or not of that format (bridge, other publishers)."""
    if raw is None or len(raw) != ATTACHMENT_SIZE or raw[16] != GID_SIZE:
        return None
    seq, stamp = struct.unpack_from("<qq", raw, 0)
    return Attachment(seq=seq, stamp_ns=stamp, gid=bytes(raw[17:]))


def gid_for(token_key: str) -> bytes:
    """The 16-byte entity GID of a liveliness key, as rmw_zenoh derives it: XXH3-128 (seed 0) of the
    key, its low 64 bits then its high 64 bits, each little-endian (``liveliness_utils.cpp``)."""
    return xxhash.xxh3_128_intdigest(token_key.encode()).to_bytes(GID_SIZE, "little")


def qos_keyexpr(depth: int) -> str:
    """rmw_zenoh's compact QoS string for a RELIABLE, VOLATILE, KEEP_LAST(``depth``) entity."""
    d = "" if depth == QOS_DEFAULT_DEPTH else str(int(depth))
    return f"::,{d}:,:,:,,"


def node_token(domain: int, zid: str, node: str, namespace: str = "/", node_id: int = 0) -> str:
    """Liveliness token of a node: ``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<ns>/<name>``."""
    ns = mangle(namespace) if namespace and namespace != "/" else "%"
    return f"{ADMIN_SPACE}/{int(domain)}/{zid}/{node_id}/{node_id}/NN/%/{ns}/{node}"


def entity_token(domain: int, zid: str, node: str, entity_id: int, kind: str, topic: str, msgtype: str,
                 depth: int = 10, namespace: str = "/", node_id: int = 0) -> str:
    """Liveliness token of a publisher (``kind="MP"``) or subscription (``"MS"``) of ``node``."""
    if kind not in ("MP", "MS"):
        raise ConfigError(f"entity kind must be MP or MS, got {kind!r}")
    ns = mangle(namespace) if namespace and namespace != "/" else "%"
    return (f"{ADMIN_SPACE}/{int(domain)}/{zid}/{node_id}/{entity_id}/{kind}/%/{ns}/{node}/"
            f"{mangle(check_topic(topic))}/{dds_type_name(msgtype)}/{rihs01(msgtype)}/{qos_keyexpr(depth)}")


def now_ns() -> int:
    """Wall-clock time in ns since the UNIX epoch (the attachment's source timestamp)."""
    return time.time_ns()
