"""Reading a few channels of a finished recording without parsing the others.

mcap's Python reader decodes every record of every chunk it touches, even for a topic
filter (about 1.5 s for a 10 s recording here). A finished file has a chunk index and,
per chunk, a message index per channel: this reader decompresses each chunk once and
reads only the messages of the wanted channels at their indexed offsets, in the order
they were written. A file without a summary (a killed recording) falls back to the
reader's own scan.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from .reader import open_recording

_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel id, sequence, log time, publish time
_OP_MESSAGE = 0x05


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == "":
        return data
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unknown chunk compression {kind!r}")


def _chunk_records(raw: bytes) -> tuple[str, int, bytes]:
    """(compression, uncompressed size, compressed records) of a Chunk record."""
    # opcode(1) length(8) start(8) end(8) uncompressed_size(8) crc(4) compression(str) records(u64 + bytes)
    pos = 1 + 8 + 8 + 8
    size = _U64.unpack_from(raw, pos)[0]
    pos += 8 + 4
    n = struct.unpack_from("<I", raw, pos)[0]
    pos += 4
    kind = raw[pos:pos + n].decode()
    pos += n
    rec_len = _U64.unpack_from(raw, pos)[0]
    pos += 8
    return kind, size, raw[pos:pos + rec_len]


def _message_offsets(raw: bytes) -> list[int]:
    # opcode(1) length(8) channel id(2) records: u32 byte length, then (log time u64, offset u64) pairs
    n = struct.unpack_from("<I", raw, 11)[0]
    return [struct.unpack_from("<QQ", raw, 15 + i)[1] for i in range(0, n, 16)]


def iter_topics(path: str | Path, topics: Iterable[str]) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """``(topic, log_time_ns, message)`` for the wanted JSON topics, in write order."""
    wanted = set(topics)
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:  # noqa: BLE001 - no usable summary: let the full reader handle it
            summary = None
        if summary is None or not summary.chunk_indexes:
            yield from open_recording(path).messages(sorted(wanted))
            return
        ids = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in wanted}
        loads = json.loads
        for ci in summary.chunk_indexes:
            offsets = [(o, cid) for cid, o in ci.message_index_offsets.items() if cid in ids]
            if not offsets:
                continue
            f.seek(ci.chunk_start_offset)
            kind, size, comp = _chunk_records(f.read(ci.chunk_length))
            data = _decompress(kind, comp, size)
            f.seek(ci.chunk_start_offset + ci.chunk_length)
            index = f.read(ci.message_index_length)
            base = ci.chunk_start_offset + ci.chunk_length
            picks: list[tuple[int, int]] = []
            for off, cid in offsets:
                pos = off - base
                length = _U64.unpack_from(index, pos + 1)[0]
                picks.extend((m, cid) for m in _message_offsets(index[pos:pos + 9 + length]))
            picks.sort()
            for m, cid in picks:
                op, length, _, _, log_time, _ = _MSG_HEAD.unpack_from(data, m)
                if op != _OP_MESSAGE:
                    raise ValueError("message index points at a record that is not a message")
                yield ids[cid], log_time, loads(data[m + 31:m + 9 + length])
