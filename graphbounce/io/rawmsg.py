"""Vectorised codec for the fixed-layout ROS messages of a run (CDR and ROS 1), straight on bytes.

``rosbags`` deserialises a message into Python objects one at a time, and a run has tens of
thousands of messages, so the hot topics (/odom, /imu, /ground_truth, /initialpose) are decoded here instead:
messages of one topic are grouped by byte length, stacked into a ``(n, length)`` uint8 array and
every field is read as a column with ``numpy`` views. The layout of these types is fixed except for
the ``frame_id``/``child_frame_id`` strings, so rows are further split by string length where they
differ. Rows that do not fit the layout (big-endian CDR, wrong size) are reported as not decoded
and the caller falls back to ``rosbags``' deserialiser.

Layouts (CDR: 4-byte encapsulation header ``00 01 00 00`` = little-endian plain CDR, then fields
aligned to their size relative to the end of that header; ROS 1: packed, no alignment):

- ``std_msgs/Header``: CDR ``int32 sec, uint32 nanosec, string frame_id`` (string = uint32 length
  including the trailing NUL, then the bytes); ROS 1 ``uint32 seq, uint32 sec, uint32 nsec,
  string frame_id`` (length without NUL).
- ``sensor_msgs/Imu``: header, orientation (4 f8), covariance (9), angular_velocity (3),
  covariance (9), linear_acceleration (3), covariance (9).
- ``nav_msgs/Odometry``: header, child_frame_id, position (3), orientation (4), covariance (36),
  twist linear (3), angular (3), covariance (36).
- ``geometry_msgs/PoseStamped``: header, position (3), orientation (4).
- ``geometry_msgs/PoseWithCovarianceStamped``: header, position (3), orientation (4), covariance (36).
- ``tf2_msgs/TFMessage`` with one transform (written only, by ``live``): ``uint32`` count (= 1), then
  a ``geometry_msgs/TransformStamped``: header, child_frame_id, translation (3), rotation (4).

The encoder produces byte-identical output to ``rosbags``' ``serialize_cdr`` / ``serialize_ros1``
(checked in tests/test_bags.py). :func:`layout` gives the byte offset of every field of one message
(for given strings) from the same definitions: ``live`` reads and writes single messages with it
(``struct`` at those offsets, the fastest way for one message), and :func:`encode` uses it too.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

# One op per field: ("u4"|"i4", name) scalar, ("str", name) string, ("f8", name, count) doubles.
Op = tuple

_HEADER_CDR: list[Op] = [("i4", "sec"), ("u4", "nsec"), ("str", "frame_id")]
_HEADER_ROS1: list[Op] = [("u4", "seq"), ("u4", "sec"), ("u4", "nsec"), ("str", "frame_id")]

_BODIES: dict[str, list[Op]] = {
    "sensor_msgs/msg/Imu": [
        ("f8", "orientation", 4),
        ("f8", "orientation_covariance", 9),
        ("f8", "angular_velocity", 3),
        ("f8", "angular_velocity_covariance", 9),
        ("f8", "linear_acceleration", 3),
        ("f8", "linear_acceleration_covariance", 9),
    ],
    "nav_msgs/msg/Odometry": [
        ("str", "child_frame_id"),
        ("f8", "position", 3),
        ("f8", "orientation", 4),
        ("f8", "pose_covariance", 36),
        ("f8", "linear", 3),
        ("f8", "angular", 3),
        ("f8", "twist_covariance", 36),
    ],
    "geometry_msgs/msg/PoseStamped": [
        ("f8", "position", 3),
        ("f8", "orientation", 4),
    ],
    "geometry_msgs/msg/PoseWithCovarianceStamped": [
        ("f8", "position", 3),
        ("f8", "orientation", 4),
        ("f8", "pose_covariance", 36),
    ],
}

SUPPORTED_TYPES = frozenset(_BODIES)  # read (decode) and written (encode)

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
_PREFIX: dict[str, list[Op]] = {TF_MESSAGE: [("u4", "count")]}  # fields before the header
_WRITE_ONLY: dict[str, list[Op]] = {
    TF_MESSAGE: [  # one geometry_msgs/msg/TransformStamped (sequence length 1)
        ("str", "child_frame_id"),
        ("f8", "translation", 3),
        ("f8", "rotation", 4),
    ],
}
LAYOUT_TYPES = SUPPORTED_TYPES | frozenset(_WRITE_ONLY)  # :func:`layout` and :func:`encode`

_SIZE = {"u4": 4, "i4": 4, "f8": 8}


def _ops(msgtype: str, ros1: bool) -> list[Op]:
    body = _BODIES[msgtype] if msgtype in _BODIES else _WRITE_ONLY[msgtype]
    return _PREFIX.get(msgtype, []) + (_HEADER_ROS1 if ros1 else _HEADER_CDR) + body


@dataclass(frozen=True)
class Layout:
    """Where the fields of one message of ``msgtype`` sit, for given strings.

    Attributes:
        msgtype: ROS 2 style type name; ros1: ROS 1 serialisation (else little-endian CDR).
        size: bytes of the message.
        offsets: field name -> byte offset (a string: of its uint32 length).
        counts: name of a double field -> number of doubles.
        template: the message's bytes with the encapsulation header and the strings written and every
            number zero (``count`` of a TFMessage: 1).
        strings: the strings it was made for.
    """

    msgtype: str
    ros1: bool
    size: int
    offsets: dict[str, int]
    counts: dict[str, int]
    template: bytes
    strings: tuple[tuple[str, str], ...]


def layout(msgtype: str, ros1: bool = False, strings: dict[str, str] | None = None) -> Layout:
    """The :class:`Layout` of ``msgtype`` (one of :data:`LAYOUT_TYPES`) with ``strings`` (name ->
    text: ``frame_id``, ``child_frame_id``; missing ones empty). Cached per type and strings."""
    return _layout(msgtype, ros1, tuple(sorted((strings or {}).items())))


@lru_cache(maxsize=512)
def _layout(msgtype: str, ros1: bool, strings: tuple[tuple[str, str], ...]) -> Layout:
    text = dict(strings)
    offsets: dict[str, int] = {}
    counts: dict[str, int] = {}
    chunks: list[tuple[int, bytes]] = []
    pos = 0 if ros1 else 4
    for op in _ops(msgtype, ros1):
        if op[0] == "str":
            pos = _align(pos, 4, ros1)
            data = text.get(op[1], "").encode()
            if not ros1:
                data += b"\x00"
            offsets[op[1]] = pos
            chunks.append((pos, struct.pack("<I", len(data)) + data))
            pos += 4 + len(data)
        elif op[0] in ("u4", "i4"):
            pos = _align(pos, 4, ros1)
            offsets[op[1]] = pos
            if op[1] == "count":
                chunks.append((pos, struct.pack("<I", 1)))
            pos += 4
        else:
            pos = _align(pos, 8, ros1)
            offsets[op[1]] = pos
            counts[op[1]] = op[2]
            pos += 8 * op[2]
    buf = bytearray(pos)
    if not ros1:
        buf[1] = 1  # CDR_LE encapsulation
    for p, data in chunks:
        buf[p : p + len(data)] = data
    return Layout(msgtype, ros1, pos, offsets, counts, bytes(buf), strings)


def read_layout(buf: bytes, msgtype: str) -> Layout | None:
    """The :class:`Layout` of one little-endian CDR message of ``msgtype`` (its strings read from
    ``buf``); None when ``buf`` does not have that layout (another encapsulation, a bad string,
    its length not the layout's plus at most 3 bytes of padding, as :func:`decode` accepts)."""
    n = len(buf)
    if n < 8 or buf[0] != 0 or buf[1] != 1:
        return None
    last = _LAST_READ.get(msgtype)
    if last is not None:  # the same strings as the last message of this type: the same layout, without the walk
        lay, lo, hi = last
        if lay.size <= n <= lay.size + 3 and buf[lo:hi] == lay.template[lo:hi]:
            return lay
    key: list = [msgtype]
    pos = 4
    for size, nbytes in _STRING_WALK[msgtype]:
        pos = 4 + (pos - 4 + size - 1) // size * size
        if nbytes:  # a fixed field
            pos += nbytes
            continue
        if pos + 4 > n:
            return None
        k = _U32.unpack_from(buf, pos)[0]
        end = pos + 4 + k
        if k < 1 or end > n or buf[end - 1] != 0:
            return None
        key.append(buf[pos + 4 : end - 1])
        pos = end
    tkey = tuple(key)
    lay = _READ_CACHE.get(tkey)
    if lay is None:
        names = [op[1] for op in _ops(msgtype, False) if op[0] == "str"]
        lay = layout(msgtype, False, {nm: bytes(v).decode("utf-8", errors="replace") for nm, v in zip(names, key[1:])})
        if len(_READ_CACHE) >= 512:
            _READ_CACHE.clear()
        _READ_CACHE[tkey] = lay
    if not (lay.size <= n <= lay.size + 3):
        return None
    span = _string_span(lay)
    if span is not None:
        _LAST_READ[msgtype] = (lay, *span)
    return lay


def _string_span(lay: Layout) -> tuple[int, int] | None:
    """Byte range [lo, hi) from the first string's length field to the end of the last string, when
    no other field lies inside it (then equal bytes there mean equal strings); else None."""
    text = dict(lay.strings)
    ends = [(o, o + 4 + len(text.get(name, "").encode()) + 1) for name, o in lay.offsets.items() if name in text]
    if not ends:
        return None
    lo, hi = min(a for a, _ in ends), max(b for _, b in ends)
    if any(lo <= o < hi for name, o in lay.offsets.items() if name not in text):
        return None
    return lo, hi


_U32 = struct.Struct("<I")
_READ_CACHE: dict[tuple, Layout] = {}
_LAST_READ: dict[str, tuple[Layout, int, int]] = {}  # per type: the last layout read and its string span


def _string_walk(msgtype: str) -> list[tuple[int, int]]:
    """The CDR fields of ``msgtype`` up to its last string, as (alignment, bytes; 0 = a string):
    what :func:`read_layout` walks."""
    ops = _ops(msgtype, False)
    last = max(i for i, op in enumerate(ops) if op[0] == "str")
    return [(4, 0) if op[0] == "str" else (_SIZE[op[0]], _SIZE[op[0]] * (op[2] if op[0] == "f8" else 1)) for op in ops[: last + 1]]


_STRING_WALK = {mt: _string_walk(mt) for mt in sorted(LAYOUT_TYPES)}


@dataclass
class Decoded:
    """Columns decoded from ``n`` messages of one type.

    Attributes:
        ok: (n,) True where the fast decoder read the message; False rows must be decoded otherwise.
        scalars: name -> (n,) int64 (``sec``, ``nsec``, ``seq``); undefined where not ``ok``.
        floats: name -> (n, count) float64; undefined where not ``ok``.
        strings: name -> (n,) object array of str (None where not ``ok``).
    """

    ok: np.ndarray
    scalars: dict[str, np.ndarray] = field(default_factory=dict)
    floats: dict[str, np.ndarray] = field(default_factory=dict)
    strings: dict[str, np.ndarray] = field(default_factory=dict)


def _align(pos: int, size: int, ros1: bool) -> int:
    """Align ``pos`` (offset in the raw buffer) for a primitive of ``size`` bytes."""
    if ros1:
        return pos
    rel = pos - 4  # CDR alignment is relative to the end of the encapsulation header
    return 4 + (rel + size - 1) // size * size


def _u4(a: np.ndarray, pos: int) -> np.ndarray:
    return np.ascontiguousarray(a[:, pos : pos + 4]).view("<u4")[:, 0]


def decode(raws: list[bytes], msgtype: str, ros1: bool) -> Decoded:
    """Decode raw messages of ``msgtype`` (one of :data:`SUPPORTED_TYPES`) into columns.

    Args:
        raws: serialised messages (CDR with encapsulation header, or ROS 1).
        msgtype: ROS 2 style type name, e.g. ``"sensor_msgs/msg/Imu"``.
        ros1: True for ROS 1 serialisation.

    Returns:
        :class:`Decoded`; rows it could not read have ``ok`` False.
    """
    n = len(raws)
    ops = _ops(msgtype, ros1)
    out = Decoded(ok=np.zeros(n, dtype=bool))
    for op in ops:
        if op[0] in ("u4", "i4"):
            out.scalars[op[1]] = np.zeros(n, dtype=np.int64)
        elif op[0] == "f8":
            out.floats[op[1]] = np.zeros((n, op[2]))
        else:
            out.strings[op[1]] = np.full(n, None, dtype=object)
    if n == 0:
        return out
    lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        if length < 8:
            continue
        a = np.frombuffer(b"".join([raws[i] for i in rows]), dtype=np.uint8).reshape(len(rows), int(length))
        if not ros1:
            good = (a[:, 0] == 0) & (a[:, 1] == 1)  # CDR_LE; anything else goes to the fallback
            if not good.all():
                rows, a = rows[good], a[good]
                if len(rows) == 0:
                    continue
            start = 4
        else:
            start = 0
        _walk(a, rows, ops, 0, start, ros1, out)
    return out


def _walk(a: np.ndarray, rows: np.ndarray, ops: list[Op], k: int, pos: int, ros1: bool, out: Decoded) -> None:
    """Read ``ops[k:]`` from ``a`` (rows ``rows`` of the output) starting at byte ``pos``."""
    length = a.shape[1]
    while k < len(ops):
        op = ops[k]
        kind = op[0]
        if kind == "str":
            pos = _align(pos, 4, ros1)
            if pos + 4 > length:
                return
            slen = _u4(a, pos)
            first = int(slen[0])
            if not np.all(slen == first):
                for v in np.unique(slen):
                    sel = slen == v
                    _walk(a[sel], rows[sel], ops, k, pos, ros1, out)
                return
            end = pos + 4 + first
            if end > length or (not ros1 and first < 1):
                return
            sbytes = a[:, pos + 4 : end - (0 if ros1 else 1)]
            text = bytes(sbytes[0]).decode("utf-8", errors="replace")
            col = out.strings[op[1]]
            if sbytes.shape[1] == 0 or np.all(sbytes == sbytes[0]):
                col[rows] = text
            else:
                col[rows] = [bytes(r).decode("utf-8", errors="replace") for r in sbytes]
            pos = end
        elif kind in ("u4", "i4"):
            pos = _align(pos, 4, ros1)
            if pos + 4 > length:
                return
            out.scalars[op[1]][rows] = np.ascontiguousarray(a[:, pos : pos + 4]).view("<" + kind)[:, 0]
            pos += 4
        else:
            count = op[2]
            pos = _align(pos, 8, ros1)
            end = pos + 8 * count
            if end > length:
                return
            out.floats[op[1]][rows] = np.ascontiguousarray(a[:, pos:end]).view("<f8")
            pos = end
        k += 1
    # CDR payloads may carry up to 3 bytes of padding; anything else is not this layout.
    if pos <= length <= pos + (0 if ros1 else 3):
        out.ok[rows] = True


def encode(
    msgtype: str,
    ros1: bool,
    sec: np.ndarray,
    nsec: np.ndarray,
    floats: dict[str, np.ndarray],
    strings: dict[str, str],
) -> np.ndarray:
    """Serialise ``n`` messages of ``msgtype`` with constant strings into an ``(n, length)`` uint8 array.

    Args:
        msgtype: one of :data:`LAYOUT_TYPES`.
        ros1: True for ROS 1 serialisation (``seq`` is written as the row index), else CDR little-endian.
        sec, nsec: (n,) header stamp seconds and nanoseconds.
        floats: name -> (n, count) values; missing names are written as zeros.
        strings: name -> text (``frame_id``, ``child_frame_id``); missing names are empty.

    Returns:
        One row of bytes per message, identical to ``rosbags``' serialisers.
    """
    n = len(sec)
    lay = layout(msgtype, ros1, strings)  # offsets, and the strings written in the template
    buf = np.tile(np.frombuffer(lay.template, dtype=np.uint8), (n, 1))
    scal = {"sec": sec, "nsec": nsec, "seq": np.arange(n)}
    for op in _ops(msgtype, ros1):
        p = lay.offsets[op[1]]
        if op[0] in ("u4", "i4"):
            if op[1] == "count":
                continue  # 1, in the template
            vals = np.asarray(scal[op[1]]).astype("<" + op[0])
            buf[:, p : p + 4] = vals.view(np.uint8).reshape(n, 4)
        elif op[0] == "f8":
            count = op[2]
            vals = floats.get(op[1])
            if vals is None:
                continue
            vals = np.ascontiguousarray(np.asarray(vals, dtype="<f8").reshape(n, count))
            buf[:, p : p + 8 * count] = vals.view(np.uint8).reshape(n, 8 * count)
    return buf
