"""The pipe between the loop's :class:`~cabs_rig.recording.recorder.Recorder` and the writer.

A stream of batches, each a 4-byte little-endian length and that many bytes of pickle
(protocol 5). The first batch is the header, a dict::

    {"wire": WIRE_VERSION, "metadata": {str: str}, "attachments": [(name, media_type, bytes)],
     "dbc": bytes}

Every later batch is a list of records, one cycle's worth:

    ``(TX, timestamp_ns, arbitration_id, is_extended_id, dlc, data)`` a frame sent,
    ``(RX, ...)`` the same for a frame received, ``(RECORD, timestamp_ns, topic, dict)``.

The writer answers on its stdout with one line: ``ready`` once the file is open and the
metadata and attachments are written, or ``error: <message>`` (then it exits 2); and when
it has finished the file, one line of JSON with its counts (:data:`REPORT_KEYS`).
End of the stream (the loop closed the pipe, or died) means: finish the file.
This is private to the package: both ends are always the same version.
"""

from __future__ import annotations

import os
import select
import struct
import time

WIRE_VERSION = 1
LENGTH = struct.Struct("<I")
TX = 0
RX = 1
RECORD = 2
READY = b"ready"
ERROR_PREFIX = b"error: "
WRITER_MODULE = "cabs_rig.recording.writer"
REPORT_KEYS = ("messages", "frames", "records", "batches", "bad_batches", "bad_records",
               "undecodable_frames", "chunks_flushed", "bytes")


def read_line(fd: int, timeout_s: float) -> bytes:
    """What a child process says on ``fd`` up to its first line's end (stripped), waiting at
    most ``timeout_s``; ``b""`` if it said nothing (or exited). Used for the writer's and the
    dashboard server's ready lines."""
    deadline = time.monotonic() + timeout_s
    buf = b""
    while not buf.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            break
        data = os.read(fd, 4096)
        if not data:
            break
        buf += data
    return buf.strip()
