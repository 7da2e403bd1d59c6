"""The recording's writer process: batches from stdin in, a finished MCAP file out.

Run as ``python -m cabs_rig.recording.writer OUTPUT`` by
:class:`~cabs_rig.recording.recorder.Recorder` (the wire format is in
:mod:`cabs_rig.recording._wire`). It does everything the real-time loop must not: decodes
the raw frames with the recording's DBC, JSON, schemas, compression and disk writes.

- Every frame and record goes to a list of sinks (:mod:`cabs_rig.recording.sinks`,
  python-can's ``Listener``/``Notifier``; here :class:`Fanout`): the MCAP file
  (:class:`McapSink`) first, then each ``--sink MODULE:NAME=ARG`` the recorder was given
  (e.g. the dashboard's feed). A sink that cannot be made, or raises, is counted and said
  on stderr; it never costs the recording.

- A chunk is ended, the file flushed and fsynced at least every ``--flush-interval``
  seconds (default :data:`~cabs_rig.recording.layout.FLUSH_INTERVAL_S`), also when
  little arrives, so a SIGKILL loses at most that much of what had reached the writer.
- End of stdin (the loop closed the pipe, or died) and SIGTERM finish the file (summary,
  indexes) and exit 0; on SIGTERM what is already in the pipe is written first (up to
  ``DRAIN_S``). SIGINT is ignored (and the recorder starts this process in its own
  process group): a Ctrl-C meant for the loop must not cut the recording short.
- It drops its real-time inheritance: normal scheduling policy, ``--nice``, and no CPU in
  ``--avoid-cpus`` (the loop's), so it never competes with the loop for its core.

- The file lost: a write or fsync fails (disk full, read-only, I/O error), or the file is
  found removed or replaced at a flush (its folder deleted). The writer says
  ``lost: {json}`` on stdout (:func:`~cabs_rig.recording._wire.lost_line`: the cause,
  its errno, the path, and up to when the file holds: the newest log time fsynced),
  closes stdin at once (the loop's next write fails: it hears of it within a cycle) and
  exits 10. What was fsynced before stays readable (``cabs-rig recover``).
- It ends with its parent: ``PR_SET_PDEATHSIG`` sends it SIGTERM (it finishes the file)
  if the loop's process dies, even by SIGKILL, beside the end of stdin that says so too.

Exit codes: 0 finished; 2 could not start (bad header, DBC: the reason is the
``error: ...`` line on stdout); 10 the file was lost (above); 11 the output could not be
opened (``environment: ...`` on stdout: disk full, read-only, no such folder, no
permission); 9 internal error (the file is still finished if possible).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import io
import itertools
import json
import os
import pickle
import select
import signal
import struct
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from cabs_rig import __version__
from cabs_rig.can.codec import Codec, load_codec
from cabs_rig.children import die_with_parent, leave_the_loop_alone, parse_cpus
from cabs_rig.contract import Reason
from cabs_rig.errors import CodecError, RigError, is_environment
from cabs_rig.recording import _wire, layout
from cabs_rig.recording.channels import SignalsChannel, encode_json, frame_message, frame_schema, record_schema
from cabs_rig.recording.errors import RecordingError
from cabs_rig.recording.sinks import Sink, SinkContext, SinkSpec, load_sink

# die_with_parent and leave_the_loop_alone: imported from here before cabs_rig.children held them
__all__ = ["BatchCounts", "Fanout", "McapSink", "MessageAdder", "die_with_parent", "leave_the_loop_alone", "main",
           "process_batch", "run"]

READ_SIZE = 256 * 1024  # bytes a read: small enough that a flush is never late by much
HEADER_TIMEOUT_S = 30.0
DRAIN_S = 5.0  # SIGTERM: the longest time spent writing what is still in the pipe
DEFAULT_CHUNK_SIZE = 4 << 20  # chunks end on the flush timer long before this, normally
#: After a read that found the pipe nearly empty (under COALESCE_BELOW bytes: not behind), wait
#: this long before the next: a few cycles' batches then come in one read, not one wake-up,
#: poll and read a batch (the loop's write woke the writer every cycle: a lockstep run's
#: writer spent a fifth more CPU, and the loop a system call's wake-up a cycle, measured).
#: Nothing waits on it: the file is flushed on its timer, a lost file is found at a flush,
#: and 2 ms of batches (2 kB at 1 kHz) is far under the pipe's 64 kB.
COALESCE_S = 0.002
COALESCE_BELOW = 32 * 1024
MAX_ERRORS_SHOWN = 5
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class FileLost(Exception):
    """The recording's file can no longer be written (see the module docstring)."""

    def __init__(self, cause: str, errno_name: str, text: str) -> None:
        self.cause = cause
        self.errno_name = errno_name
        super().__init__(text)


def _lost_of(err: OSError, path: Path) -> FileLost:
    name = errno.errorcode.get(err.errno or 0, "")
    return FileLost(_wire.CAUSES.get(name, err.strerror or "write failed"), name,
                    f"cannot write {path}: {err.strerror or err}")


def _codec_from_dbc(dbc: bytes) -> Codec:
    try:
        return load_codec(dbc, source="the recording's DBC")
    except RigError as err:
        raise RecordingError(str(err)) from err


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log and publish time
_MESSAGE_FIELDS = 2 + 4 + 8 + 8


class MessageAdder:
    """mcap's ``Writer.add_message`` for a chunked writer: the same bytes, less work a message.

    mcap builds a ``Message`` record and writes it field by field (six ``struct.pack``, a seek
    back for the length): most of the writer's time, 11 messages a cycle. This packs the
    record's head at once and keeps the same books (the file's statistics, the chunk's time
    span and message index), on mcap's private attributes. So it is used only where it is
    shown to be the same: :meth:`of` writes the same few messages both ways into scratch
    writers and compares the files (any other mcap: its own ``add_message``); and
    ``tests/recording/test_roundtrip.py`` compares whole recordings.
    """

    _checked: bool | None = None

    def __init__(self, writer: Writer) -> None:
        self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
        self._chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        self._finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
        self._chunk_size: int = writer._Writer__chunk_size  # type: ignore[attr-defined]
        if self._chunk is None:
            raise AttributeError("an unchunked writer")

    @classmethod
    def of(cls, writer: Writer) -> Any:
        """The fast ``add_message`` of ``writer`` if this mcap is the one it was shown on, else
        the writer's own."""
        if cls._checked is None:
            cls._checked = _same_bytes_both_ways()
        if cls._checked:
            with contextlib.suppress(AttributeError):
                return cls(writer).add_message
        return writer.add_message

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        st, cb = self._stats, self._chunk
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        buf = cb.record_writer._buffer
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, 0, log_time,
                                     publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()


class _MessageIndex(MessageIndex):
    """mcap's message index record of a chunk, its entries packed at once (two ``struct.pack``
    an entry in mcap's, an entry a message)."""

    def write(self, stream: Any) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(struct.pack(f"<{2 * len(self.records)}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


def _same_bytes_both_ways() -> bool:
    """Whether :class:`MessageAdder` writes what mcap's ``add_message`` writes: a few messages
    on two channels, out of order, over a chunk's end, into two scratch files compared."""
    def write(fast: bool) -> bytes:
        out = io.BytesIO()
        w = Writer(out, chunk_size=200, compression=CompressionType.NONE)  # 3-4 messages a chunk
        w.start("p", "l")
        sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
        ids = [w.register_channel(topic=t, message_encoding="json", schema_id=sid) for t in ("/a", "/b")]
        add = MessageAdder(w).add_message if fast else w.add_message
        for i, t in enumerate((5, 3, 9, 9, 4, 12, 1)):
            add(channel_id=ids[i % 2], log_time=t, data=b"x" * (i * 7), publish_time=t + 1)
        w.finish()
        return out.getvalue()

    try:
        return write(True) == write(False)
    except Exception:  # noqa: BLE001 - another mcap's internals: its own add_message then
        return False


class McapSink(Sink):
    """The MCAP file of one recording: channels registered on first use, chunks flushed.

    Opens ``path`` (overwriting it), writes the header, the ``cabs-rig`` metadata and the
    attachments, and makes them reach the disk. Raises :class:`RecordingError` for a bad
    DBC or an output that cannot be opened.
    """

    def __init__(self, path: str | Path, *, metadata: dict[str, str], attachments: Sequence[tuple[str, str, bytes]],
                 dbc: bytes, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: CompressionType = CompressionType.ZSTD) -> None:
        if not hasattr(Writer, "flush"):
            raise RecordingError("mcap >= 1.6 is needed: its Writer has no flush() to end a chunk")
        self.codec = _codec_from_dbc(dbc)
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - open as long as the sink; finish() closes
        except OSError as err:
            raise RecordingError(f"cannot write {self.path}: {err.strerror or err}", path=str(self.path)) from err
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._add_message = MessageAdder.of(self._writer)
        self._writer.start(layout.PROFILE, f"cabs-rig/{__version__} {LIBRARY_IDENTIFIER}")
        self._writer.add_metadata(layout.METADATA_NAME, dict(metadata))
        now = time.time_ns()
        for name, media_type, data in attachments:
            self._writer.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type,
                                        data=bytes(data))
        self._channel_ids: dict[str, int] = {}
        self._signals: dict[int, SignalsChannel] = {}
        self._identity = _identity(os.fstat(self._file.fileno()))
        #: log times: the first message's, the newest added, the newest fsynced (up to when the file holds)
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.durable_ns: int | None = None
        self.messages = 0
        self.frames = 0
        self.records = 0
        self.undecodable_frames = 0
        self.chunks_flushed = 0
        self._dirty = False
        self._finished = False
        self.flush(force=True)

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        schema_id = self._writer.register_schema(name=layout.schema_name(topic), encoding=layout.SCHEMA_ENCODING,
                                                 data=json.dumps(schema).encode())
        channel_id = self._writer.register_channel(topic=topic, message_encoding=layout.MESSAGE_ENCODING,
                                                   schema_id=schema_id)
        self._channel_ids[topic] = channel_id
        return channel_id

    def _add(self, channel_id: int, timestamp_ns: int, data: bytes) -> None:
        self._add_message(channel_id=channel_id, log_time=timestamp_ns, data=data, publish_time=timestamp_ns)
        if self.first_ns is None:
            self.first_ns = timestamp_ns
        if self.last_ns is None or timestamp_ns > self.last_ns:
            self.last_ns = timestamp_ns
        self.messages += 1
        self._dirty = True

    def frame(self, topic: str, timestamp_ns: int, arbitration_id: int, is_extended_id: bool, dlc: int,
              data: bytes) -> None:
        """A raw frame on ``topic`` (``/can/tx`` or ``/can/rx``) and, if the DBC knows it, its signals."""
        timestamp_ns = int(timestamp_ns)
        mc = None if is_extended_id else self.codec.by_id.get(arbitration_id)
        cid = self._channel_ids.get(topic) or self._channel(topic, frame_schema(topic))
        self._add(cid, timestamp_ns, encode_json(frame_message(
            timestamp_ns, arbitration_id, bool(is_extended_id), dlc, data, mc.name if mc else None)))
        self.frames += 1
        if mc is None:
            return
        try:
            decoded = mc.decode(data)
        except CodecError:  # a known id with the wrong length: the raw frame says it all
            self.undecodable_frames += 1
            return
        sc = self._signals.get(arbitration_id)
        if sc is None:
            sc = self._signals[arbitration_id] = SignalsChannel(mc)
        cid = self._channel_ids.get(sc.topic) or self._channel(sc.topic, sc.schema)
        self._add(cid, timestamp_ns, encode_json(sc.message(decoded)))

    def record(self, topic: str, timestamp_ns: int, message: Any) -> None:
        """One JSON message on a channel of the loop's own (schema inferred on first use).

        Raises :class:`RecordingError` for a topic of the raw or signals channels,
        :class:`TypeError` for a message JSON cannot carry.
        """
        if topic in (layout.TOPIC_CAN_TX, layout.TOPIC_CAN_RX) or topic.startswith(layout.SIGNALS_PREFIX):
            raise RecordingError(f"topic {topic} is reserved for CAN frames")
        data = encode_json(message)
        cid = self._channel_ids.get(topic) or self._channel(topic, record_schema(topic, message))
        self._add(cid, int(timestamp_ns), data)
        self.records += 1

    def flush(self, *, force: bool = False) -> None:
        """End the open chunk, write everything out and fsync; nothing if nothing is new.

        Raises :class:`FileLost` when a write fails for the machine's reason (disk full,
        read-only, I/O error) or the file is no longer at its path (removed, replaced)."""
        if self._finished or not (self._dirty or force):
            return
        try:
            self._writer.flush()
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as err:
            raise _lost_of(err, self.path) from err
        self.check_in_place()
        if self._dirty:
            self.chunks_flushed += 1
        self.durable_ns = self.last_ns
        self._dirty = False

    def check_in_place(self) -> None:
        """Raise :class:`FileLost` if the file was removed, or another took its name."""
        try:
            here = _identity(os.stat(self.path))
        except FileNotFoundError:
            here = None
        except OSError as err:
            raise _lost_of(err, self.path) from err
        if os.fstat(self._file.fileno()).st_nlink == 0 or here != self._identity:
            raise FileLost("file removed", "ENOENT", f"{self.path} was removed (or its folder) while recording")

    def finish(self) -> None:
        """Write the summary and indexes and close the file (once; later calls do nothing)."""
        if self._finished:
            return
        self._finished = True
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    @property
    def channel_topics(self) -> list[str]:
        return list(self._channel_ids)

    # as a Sink: the file (its flushes are the Fanout's, on the writer's --flush-interval)
    on_frame = frame
    on_record = record

    def stop(self) -> None:
        self.finish()


def _identity(st: os.stat_result) -> tuple[int, int]:
    return st.st_dev, st.st_ino


class _Batches:
    """Length-prefixed pickle batches out of a file descriptor, without blocking past a timeout."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._buf = bytearray()
        self._poll = select.poll()
        self._poll.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)
        self.eof = False
        self.last_read = 0  # bytes the last read returned

    def read(self, timeout_s: float) -> bool:
        """Read what is there (waiting up to ``timeout_s``); False if nothing came."""
        if not self._poll.poll(max(0.0, timeout_s) * 1000.0):
            return False
        data = os.read(self.fd, READ_SIZE)
        if not data:
            self.eof = True
            return False
        self._buf += data
        self.last_read = len(data)
        return True

    def take(self) -> list[bytes]:
        """Every complete batch received so far (the pickled payloads)."""
        buf, pos, out = self._buf, 0, []
        size = _wire.LENGTH.size
        while len(buf) - pos >= size:
            (n,) = _wire.LENGTH.unpack_from(buf, pos)
            if len(buf) - pos - size < n:
                break
            out.append(bytes(buf[pos + size:pos + size + n]))
            pos += size + n
        if pos:
            del buf[:pos]
        return out

    @property
    def leftover(self) -> int:
        """Bytes of an incomplete batch (at EOF: what the loop did not finish sending)."""
        return len(self._buf)


class _Stop:
    requested = False

    @classmethod
    def handler(cls, signum: int, frame: object) -> None:
        cls.requested = True


def _say(out: IO[bytes], line: bytes) -> None:
    try:
        out.write(line + b"\n")
        out.flush()
    except OSError:  # the loop is gone: nobody to tell
        pass


def _read_header(batches: _Batches) -> dict[str, Any]:
    deadline = time.monotonic() + HEADER_TIMEOUT_S
    while True:
        got = batches.take()
        if got:
            break
        if batches.eof or time.monotonic() > deadline:
            raise RecordingError("no header from the recorder")
        batches.read(deadline - time.monotonic())
    try:
        header = pickle.loads(got[0])
    except Exception as err:
        raise RecordingError(f"bad header from the recorder: {err}") from err
    if not isinstance(header, dict):
        raise RecordingError("bad header from the recorder")
    if header.get("wire") != _wire.WIRE_VERSION:
        raise RecordingError(f"recorder and writer differ in version (wire {header.get('wire')!r}, "
                             f"expected {_wire.WIRE_VERSION})")
    # A batch of records may have come in the same read as the header: keep it.
    header["_rest"] = got[1:]
    return header


class BatchCounts:
    """Batches written and lost, records lost, a sink's failures; the first few errors go to stderr."""

    def __init__(self) -> None:
        self.batches = 0
        self.bad_batches = 0
        self.bad_records = 0
        self.sink_errors = 0
        self._shown = 0

    def error(self, what: str) -> None:
        if self._shown < MAX_ERRORS_SHOWN:
            self._shown += 1
            more = " (further errors not shown)" if self._shown == MAX_ERRORS_SHOWN else ""
            print(f"cabs-rig recorder: {what}{more}", file=sys.stderr, flush=True)

    def sink_error(self, sink: Sink, err: Exception) -> None:
        self.sink_errors += 1
        self.error(f"sink {type(sink).__name__}: {type(err).__name__}: {err}")


def _tell_frame(sinks: Sequence[Sink], counts: BatchCounts, topic: str, rec: tuple[Any, ...]) -> None:
    for s in sinks:
        try:
            s.on_frame(topic, *rec[1:])
        except Exception as err:  # noqa: BLE001 - a sink's failure costs that sink, never the file
            counts.sink_error(s, err)


def _tell_record(sinks: Sequence[Sink], counts: BatchCounts, rec: tuple[Any, ...]) -> None:
    for s in sinks:
        try:
            s.on_record(rec[2], rec[1], rec[3])
        except Exception as err:  # noqa: BLE001 - a sink's failure costs that sink, never the file
            counts.sink_error(s, err)


def process_batch(sink: McapSink, payload: bytes, counts: BatchCounts, sinks: Sequence[Sink] = (),
                  frame_sinks: Sequence[Sink] = ()) -> None:
    """Write one pickled batch (see :mod:`cabs_rig.recording._wire`) to the file ``sink``,
    then hand its records to ``sinks`` and its frames to ``frame_sinks``; never raises but
    :class:`FileLost`."""
    try:
        batch = pickle.loads(payload)
    except Exception as err:
        counts.bad_batches += 1
        counts.error(f"batch lost: cannot unpickle it ({err})")
        return
    counts.batches += 1
    tx, rx, record = _wire.TX, _wire.RX, _wire.RECORD
    for rec in batch:
        try:
            tag = rec[0]
            if tag == tx:
                sink.frame(layout.TOPIC_CAN_TX, *rec[1:])
                if frame_sinks:
                    _tell_frame(frame_sinks, counts, layout.TOPIC_CAN_TX, rec)
            elif tag == rx:
                sink.frame(layout.TOPIC_CAN_RX, *rec[1:])
                if frame_sinks:
                    _tell_frame(frame_sinks, counts, layout.TOPIC_CAN_RX, rec)
            elif tag == record:
                sink.record(rec[2], rec[1], rec[3])
                if sinks:
                    _tell_record(sinks, counts, rec)
            else:
                raise ValueError(f"unknown record tag {tag!r}")
        except OSError as err:  # the disk, not the record: the file is lost
            raise _lost_of(err, sink.path) from err
        except Exception as err:  # one bad record must not cost the recording
            counts.bad_records += 1
            counts.error(f"record lost: {type(err).__name__}: {err}")


class Fanout:
    """The writer's ``can.Notifier``: each batch to the file (:class:`McapSink`), then to the
    other ``sinks``; the file flushed every ``flush_interval_s``, each sink ticked when it
    asks (:meth:`Sink.timeout`). Only the file's loss (:class:`FileLost`) ever raises."""

    def __init__(self, file: McapSink, counts: BatchCounts, sinks: Sequence[Sink] = (),
                 flush_interval_s: float = layout.FLUSH_INTERVAL_S) -> None:
        self.file = file
        self.counts = counts
        self.sinks = list(sinks)
        self._frame_sinks = [s for s in self.sinks if s.takes_frames()]
        self.flush_interval_s = flush_interval_s
        self._next_flush = time.monotonic() + flush_interval_s

    def batch(self, payload: bytes) -> None:
        process_batch(self.file, payload, self.counts, self.sinks, self._frame_sinks)

    def timeout(self, now: float) -> float:
        """Seconds until the next flush or a sink's tick is due (may be below 0: overdue)."""
        return min([self._next_flush - now, *(s.timeout(now) for s in self.sinks)])

    def tick(self, now: float) -> None:
        for s in self.sinks:
            try:
                s.tick(now)
            except Exception as err:  # noqa: BLE001
                self.counts.sink_error(s, err)
        if now >= self._next_flush:
            self.file.flush()
            self._next_flush = now + self.flush_interval_s

    def stop_sinks(self) -> None:
        """Stop every sink but the file (its end is :meth:`McapSink.finish`)."""
        for s in self.sinks:
            try:
                s.stop()
            except Exception as err:  # noqa: BLE001
                self.counts.sink_error(s, err)

    def counts_of_sinks(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for s in self.sinks:
            with contextlib.suppress(Exception):
                out.update(s.counts())
        return out


def run(batches: _Batches, fan: Fanout, rest: Sequence[bytes] = ()) -> None:
    """Write batches until EOF or SIGTERM, flushing the file and ticking the sinks as due."""
    for payload in rest:
        fan.batch(payload)
    while not batches.eof and not _Stop.requested:
        if batches.read(fan.timeout(time.monotonic())):
            for payload in batches.take():
                fan.batch(payload)
            if batches.last_read < COALESCE_BELOW:
                time.sleep(COALESCE_S)  # not behind: let a few cycles gather (see COALESCE_S)
        fan.tick(time.monotonic())
    # SIGTERM: what is already in the pipe is still written (up to DRAIN_S; the loop that
    # sent it has closed its end, or died: the pipe ends soon), then the file is finished
    drain_end = time.monotonic() + DRAIN_S
    while _Stop.requested and not batches.eof and time.monotonic() < drain_end and batches.read(0.0):
        for payload in batches.take():
            fan.batch(payload)
    for payload in batches.take():
        fan.batch(payload)
    if batches.eof and batches.leftover:
        fan.counts.bad_batches += 1
        fan.counts.error(f"last batch lost: the stream ended {batches.leftover} bytes into it")

def _sinks(specs: Sequence[str], out: Path, header: dict[str, Any], counts: BatchCounts) -> list[Sink]:
    """The sinks of ``--sink``; one that cannot be made is counted (``sink_errors``), said on
    stderr and left out (the recording never depends on it)."""
    context = SinkContext(out, dict(header["metadata"]), header["attachments"])
    made: list[Sink] = []
    for text in specs:
        try:
            made.append(load_sink(SinkSpec.parse(text), context))
        except Exception as err:  # noqa: BLE001
            counts.sink_errors += 1
            print(f"cabs-rig recorder: no sink {text.partition('=')[0]}: {type(err).__name__}: {err}",
                  file=sys.stderr, flush=True)
    return made

def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m cabs_rig.recording.writer",
                                description="Write a cabs-rig recording from the batches on stdin.")
    p.add_argument("output", type=Path)
    p.add_argument("--flush-interval", type=float, default=layout.FLUSH_INTERVAL_S,
                   help="longest time between chunk ends, s (default %(default)s)")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, help="bytes (default %(default)s)")
    p.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd")
    p.add_argument("--avoid-cpus", default="", help="comma-separated CPUs to stay off (the loop's)")
    p.add_argument("--nice", type=int, default=5)
    p.add_argument("--sink", action="append", default=[], metavar="MODULE:NAME=ARG",
                   help="also hand every record to this sink (recording.sinks.SinkSpec; repeatable)")
    p.add_argument("--parent-pid", type=int, default=0, help="end (finishing the file) when this process dies")
    return p.parse_args(argv)


def _open(args: argparse.Namespace, batches: _Batches, out: IO[bytes]) -> tuple[McapSink | None, Any, int]:
    """The header and the open file, or (None, None, the exit code) after saying why not."""
    try:
        header = _read_header(batches)
        sink = McapSink(args.output, metadata=header["metadata"], attachments=header["attachments"],
                        dbc=header["dbc"], chunk_size=args.chunk_size, compression=COMPRESSIONS[args.compression])
        return sink, header, 0
    except (FileLost, OSError) as err:  # the disk or the folder at the start: the machine's, not a bad header
        cause = err.__cause__ if isinstance(err, FileLost) else err
        if isinstance(cause, OSError) and not is_environment(cause):
            _say(out, _wire.ERROR_PREFIX + f"cannot write {args.output}: {type(cause).__name__}: {cause}".encode())
            return None, None, int(Reason.USAGE)
        text = str(err) if isinstance(err, FileLost) else f"cannot write {args.output}: {err.strerror or err}"
        name = err.errno_name if isinstance(err, FileLost) else errno.errorcode.get(err.errno or 0, "")
        _say(out, _wire.ENV_PREFIX + (text + (f" ({name})" if name else "")).encode())
        with contextlib.suppress(OSError):
            if os.path.getsize(args.output) == 0:
                os.unlink(args.output)  # nothing but an empty file: leave nothing behind
        return None, None, int(Reason.ENVIRONMENT)
    except RigError as err:
        _say(out, _wire.ERROR_PREFIX + str(err).encode())
    except Exception as err:  # a header that is not what the recorder sends
        _say(out, _wire.ERROR_PREFIX + f"bad header from the recorder: {type(err).__name__}: {err}".encode())
    return None, None, int(Reason.USAGE)


def _lose(out: IO[bytes], sink: McapSink, lost: FileLost) -> None:
    """Say that the file is lost and close stdin: the loop's next write fails, so it hears
    of the loss within a cycle."""
    _say(out, _wire.lost_line(lost.cause, lost.errno_name, str(lost), str(sink.path), sink.first_ns,
                              sink.durable_ns, sink.last_ns))
    with contextlib.suppress(OSError):
        os.close(sys.stdin.fileno())


def _finish(out: IO[bytes], fan: Fanout, lost: FileLost | None) -> int:
    """Stop the other sinks and finish the file; the exit code (a failure to finish for the
    machine's reason loses the file too)."""
    sink, counts = fan.file, fan.counts
    code = int(Reason.RECORDING_LOST) if lost is not None else 0
    fan.stop_sinks()
    try:
        sink.finish()
    except Exception as err:
        if lost is None and isinstance(err, OSError) and is_environment(err):
            _lose(out, sink, _lost_of(err, sink.path))
            code = int(Reason.RECORDING_LOST)
        elif lost is None:
            counts.error(f"cannot finish {sink.path}: {type(err).__name__}: {err}")
            code = int(Reason.INTERNAL)
    return code


def _report(fan: Fanout) -> dict[str, int]:
    """The writer's last line (:data:`~cabs_rig.recording._wire.REPORT_KEYS`, and the sinks' own counts)."""
    sink, counts = fan.file, fan.counts
    try:
        size = sink.path.stat().st_size
    except OSError:
        size = -1
    report = {"messages": sink.messages, "frames": sink.frames, "records": sink.records,
              "batches": counts.batches, "bad_batches": counts.bad_batches, "bad_records": counts.bad_records,
              "undecodable_frames": sink.undecodable_frames, "chunks_flushed": sink.chunks_flushed, "bytes": size}
    if counts.sink_errors:
        report["sink_errors"] = counts.sink_errors
    report.update(fan.counts_of_sinks())
    return report


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _Stop.handler)
    if args.parent_pid:
        die_with_parent(args.parent_pid)
    leave_the_loop_alone(parse_cpus(args.avoid_cpus), args.nice)
    out = sys.stdout.buffer
    batches = _Batches(sys.stdin.fileno())
    sink, header, code = _open(args, batches, out)
    if sink is None:
        return code
    _say(out, _wire.READY)
    counts = BatchCounts()
    fan = Fanout(sink, counts, _sinks(args.sink, sink.path, header, counts), args.flush_interval)
    lost: FileLost | None = None
    internal = False
    try:
        run(batches, fan, header["_rest"])
        sink.flush()
        sink.check_in_place()
    except FileLost as err:
        lost = err
        _lose(out, sink, err)
    except Exception as err:
        fan.counts.error(f"internal error: {type(err).__name__}: {err}")
        internal = True
    code = _finish(out, fan, lost)
    if internal and code == 0:
        code = int(Reason.INTERNAL)
    _say(out, json.dumps(_report(fan)).encode())
    return code


if __name__ == "__main__":
    _code = main()
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
        sys.stderr.flush()
    # the file is finished and said so: no interpreter teardown (slow at nice 5 on a loaded machine), in
    # which a late SIGTERM from the recorder's close would meet the default handler again
    os._exit(_code)
