"""Collecting a bag's raw messages fast: the wanted topics' records sliced straight out of the file.

``rosbags``' readers parse every record in Python, message by message; here the bag's own index
(already read by ``rosbags``) locates the messages, which are sliced out chunk by chunk and put in the
order ``rosbags`` would yield them. :func:`ros1` and :func:`mcap` fill ``topics`` and return True, or
return False (nothing collected) for a bag they do not handle (several files, per-message
compression, another storage plugin), so the caller (:func:`graphbounce.io.bags.read.read_run`)
uses ``reader.messages``, rosbags' documented API. Tested against it byte for byte.

rosbags documents no chunk-level API: the index is read from its reader objects' attributes
(``rosbag1.Reader.indexes/chunks/bio``, ``storage_mcap.McapReader.chunks/channels/bio``; public by
name, undocumented), accessed plainly on the reader classes checked with ``isinstance`` and pinned
by the rosbags version range in ``pyproject.toml``: a rosbags release that changes them fails the
byte-for-byte tests instead of silently taking the slow path (the public path costs about twice the
read time; README, smoother speed).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import McapReader, decompress, deserialize_uint32

from graphbounce.errors import RunError
from graphbounce.io.bags.schema import RawTopic


def ros1(reader: Any, conns: Sequence[Any], topics: dict[str, RawTopic]) -> bool:
    """ROS 1: slice message records straight out of each chunk, one chunk in memory at a time.

    ``rosbags``' ROS 1 reader parses every record header in Python, message by message; here the bag
    index (already read by ``rosbags``) gives each message's chunk and offset, chunks are visited in
    file order and the data is sliced after the record header. Returns False (nothing collected)
    for several files, so the caller uses ``reader.messages``.
    """
    if len(reader.readers) != 1 or not isinstance(reader.readers[0], Ros1Reader):
        return False
    r1 = reader.readers[0]
    indexes, chunks, bio = r1.indexes, r1.chunks, r1.bio
    if bio is None:  # a closed reader: let the caller read through reader.messages
        return False
    lists = [indexes.get(c.id, []) for c in conns]
    if not any(lists):
        return True
    cpos = np.array([e.chunk_pos for lst in lists for e in lst], dtype=np.int64)
    offs = np.array([e.offset for lst in lists for e in lst], dtype=np.int64)
    which = np.concatenate([np.full(len(lst), i) for i, lst in enumerate(lists)])
    seq = np.concatenate([np.arange(len(lst)) for lst in lists])
    order = np.lexsort((offs, cpos))  # file order: each chunk decompressed once
    out: list[list[bytes | None]] = [[None] * len(lst) for lst in lists]
    unpack = struct.Struct("<I").unpack_from
    current, buf = -1, b""
    for k in order:
        pos = int(cpos[k])
        if pos != current:
            chunk = chunks[pos]
            bio.seek(chunk.datapos)
            buf = chunk.decompressor(bio.read(chunk.datasize))
            current = pos
        off = int(offs[k])
        (hlen,) = unpack(buf, off)
        if b"op=\x02" not in buf[off + 4 : off + 4 + hlen]:
            return _reset(topics, conns)  # not a message record at the indexed offset
        dpos = off + 4 + hlen
        (dlen,) = unpack(buf, dpos)
        if dpos + 4 + dlen > len(buf):
            raise RunError(f"{reader.paths[0]}: message record overruns its chunk (truncated or corrupt bag)")
        out[which[k]][seq[k]] = buf[dpos + 4 : dpos + 4 + dlen]
    for c, lst, raws in zip(conns, lists, out):
        top = topics[c.topic]
        top.raws.extend(raws)  # type: ignore[arg-type]
        top.rec_ns.extend(e.time for e in lst)
    for name in {c.topic for c in conns}:
        if sum(c.topic == name for c in conns) > 1:  # several publishers: merge in record-time order
            top = topics[name]
            o = np.argsort(np.asarray(top.rec_ns, dtype=np.int64), kind="stable")
            top.raws[:] = [top.raws[i] for i in o]
            top.rec_ns[:] = [top.rec_ns[i] for i in o]
    return True


def mcap(reader: Any, conns: Sequence[Any], topics: dict[str, RawTopic]) -> bool:
    """ROS 2 mcap: slice the wanted messages out of each chunk, located by the chunk's message index.

    ``rosbags``' mcap reader wraps every record in a ``BytesIO``, sorts each chunk and heap-merges
    the chunks in Python, message by message. Here the chunk index (already read by ``rosbags``)
    gives the chunks, ``rosbags``' own ``decompress`` (size and CRC checks) decodes them, the
    message index records (checked against the chunk) give the wanted records' offsets (without an
    index, the chunk's records are walked with ``struct``), and the message data are sliced out; the messages are then put in the order
    ``rosbags`` yields them (log time, then chunk offset, then position in the chunk). Returns
    False (nothing collected) when the reader does not look as expected (several files, unknown
    internals), so the caller uses ``reader.messages``.
    """
    if len(reader.readers) != 1:
        return False
    r2 = reader.readers[0]
    if r2.compression_mode:  # per-message or whole-file compression: rosbags decompresses in reader.messages
        return False
    if not isinstance(r2.storage, DirectoryReader) or len(r2.storage.storages) != 1 or not isinstance(r2.storage.storages[0], McapReader):
        return False  # an sqlite3 bag, or several files
    m = r2.storage.storages[0]
    chunks, channels, bio = m.chunks, m.channels, m.bio
    if bio is None:  # a closed reader: let the caller read through reader.messages
        return False
    wanted = {c.topic for c in conns}
    want = {int(cid): ch.topic for cid, ch in channels.items() if ch.topic in wanted}
    if not want:
        return True
    head = struct.Struct("<BQ")
    msg_head = struct.Struct("<HIQ")
    per_topic: dict[str, tuple[list[int], list[int], list[int], list[bytes]]] = {t: ([], [], [], []) for t in set(want.values())}
    for chunk in chunks:
        cc = chunk.channel_count
        if cc and not any(cid in want for cid in cc):
            continue
        bio.seek(chunk.chunk_start_offset + 9 + 24)
        crc = deserialize_uint32(bio.read(4))[0]
        bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
        data = bio.read(chunk.compressed_size)
        if len(data) != chunk.compressed_size:
            raise RunError(f"{reader.paths[0]}: mcap chunk overruns the file (truncated or corrupt bag)")
        buf = decompress(data, chunk.compression, chunk.uncompressed_size, crc)
        end = len(buf)
        coff = int(chunk.chunk_start_offset)
        indexed = mcap_index(bio, chunk, want, buf)
        if indexed is not None:
            for cid, (lt, offs, lens) in indexed.items():
                t_lt, co, sq, raws = per_topic[want[cid]]
                t_lt.extend(lt.tolist())
                co.extend([coff] * len(lt))
                sq.extend(offs.tolist())
                starts = (offs + 9 + 22).tolist()
                stops = (offs + 9 + lens).tolist()
                raws.extend([buf[a:b] for a, b in zip(starts, stops)])
            continue
        pos = 0
        unpack_head, unpack_msg = head.unpack_from, msg_head.unpack_from
        while pos < end:
            op, ln = unpack_head(buf, pos)
            body = pos + 9
            pos = body + ln
            if pos > end:
                raise RunError(f"{reader.paths[0]}: mcap record overruns its chunk (truncated or corrupt bag)")
            if op == 0x05:
                cid, _, log_time = unpack_msg(buf, body)
                topic = want.get(cid)
                if topic is not None:
                    lt, co, sq, raws = per_topic[topic]
                    lt.append(log_time)
                    co.append(coff)
                    sq.append(body - 9)
                    raws.append(buf[body + 22 : pos])
    for name, (lt, co, sq, raws) in per_topic.items():
        top = topics[name]
        t_arr = np.asarray(lt, dtype=np.uint64)
        order = np.lexsort((np.asarray(sq, dtype=np.int64), np.asarray(co, dtype=np.int64), t_arr))
        if np.any(order[1:] < order[:-1]):
            top.raws.extend([raws[i] for i in order])
            top.rec_ns.extend(t_arr[order].tolist())
        else:
            top.raws.extend(raws)
            top.rec_ns.extend(lt)
    return True


def mcap_index(bio: Any, chunk: Any, want: dict[int, str], buf: bytes) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """The wanted channels' (log times, record offsets, record lengths) in one mcap chunk, from its
    message index records, checked against the chunk; None when the index is absent or disagrees
    (the caller then walks the chunk)."""
    offsets, counts = chunk.message_index_offsets, chunk.channel_count
    out: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    raw = np.frombuffer(buf, dtype=np.uint8)
    for cid in want:
        n = int(counts.get(cid, 0))
        if cid not in offsets:
            if n:
                return None
            continue
        bio.seek(offsets[cid])
        head = bio.read(15)
        if len(head) != 15 or head[0] != 0x07 or int.from_bytes(head[9:11], "little") != cid:
            return None
        size = int.from_bytes(head[11:15], "little")
        body = bio.read(size)
        if len(body) != size or size % 16 or size // 16 != n:
            return None
        pairs = np.frombuffer(body, dtype="<u8").reshape(-1, 2)
        lt = pairs[:, 0].astype(np.uint64)
        offs = pairs[:, 1].astype(np.int64)
        if n and (offs.min() < 0 or offs.max() + 9 + 22 > len(buf)):
            return None
        if n:
            hdr = raw[offs[:, None] + np.arange(31)]
            lens = hdr[:, 1:9].copy().view("<u8").ravel().astype(np.int64)
            ok = (hdr[:, 0] == 0x05) & (hdr[:, 9:11].copy().view("<u2").ravel() == cid)
            ok &= hdr[:, 15:23].copy().view("<u8").ravel() == lt
            ok &= (lens >= 22) & (offs + 9 + lens <= len(buf))
            if not np.all(ok):
                return None
        else:
            lens = np.zeros(0, dtype=np.int64)
        out[cid] = (lt, offs, lens)
    return out


def _reset(topics: dict[str, RawTopic], conns: Sequence[Any]) -> bool:
    for c in conns:
        topics[c.topic].raws.clear()
        topics[c.topic].rec_ns.clear()
    return False
