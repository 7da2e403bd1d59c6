"""``cabs-rig export``: the recorded raw frames through python-can's log writers, or the
decoded signals as CSV.

Frames of both directions (``/can/tx`` as transmitted, ``/can/rx`` as received) are merged
in timestamp order (the recording keeps each cycle's frames in the order the loop handed
them over, which is not quite time order: a received frame carries the bus's receive time,
a sent one the cycle's) and handed to python-can's own writers. What each format keeps,
as python-can 4.6 writes and reads it back with :func:`can.LogReader`:

======  =========================================  =========  ===================
format  writer                                     direction  timestamps
======  =========================================  =========  ===================
asc     :class:`can.ASCWriter`                     Tx/Rx      1 us, relative to the first frame
blf     :class:`can.BLFWriter`                     Tx/Rx      1 ns offsets from a 1 ms start: absolute
log     :class:`can.CanutilsLogWriter`             T/R        1 us, absolute
csv     :class:`can.CSVWriter`                     no         float repr, absolute
trc     :class:`can.TRCWriter` (file version 2.1)  Tx/Rx      1 us offsets (ms with 3 decimals), absolute
mf4     :class:`can.io.mf4.MF4Writer` (asammdf)     Tx/Rx      float s from the file's start time, absolute
======  =========================================  =========  ===================

Every format keeps id, extended flag, dlc and data. The channel is left to each writer's
default, except candump's ``.log``, which names the recorded interface channel.

MF4 (ASAM MDF 4, ``pip install 'cabs-rig[mf4]'`` for asammdf): the raw frames as ASAM's bus
logging (the ``CAN_DataFrame`` channel group python-can's writer makes), the recording's
DBC attached to the file, the file's start time the recording's start. ``--signals
OUT.mf4`` writes the decoded signals instead: one channel group per message, one channel
per signal with its unit from the DBC, plus the E2E counter, on the message's own time
base (s from the recording's start); a signal that was not available in a frame is NaN.

``--signals OUT.csv|OUT.parquet`` (:func:`export_table`) writes the tidy table of
:mod:`.tables`: one row per host cycle (or ``--resample``), time in s since braking began
with the absolute start in the header, each column's unit in the header, the host's
vehicle speed, skid and phase beside the rig's signals. ``--layout frames`` keeps the old
CSV of one sparse row per frame (:func:`export_signals`). Text cells that a spreadsheet
would take for a formula (starting ``= + - @``) get a leading apostrophe (:func:`text_cell`).
"""

from __future__ import annotations

import csv
import heapq
import math
from collections.abc import Iterator
from datetime import UTC
from pathlib import Path
from typing import Any

import numpy as np

import can
from cabs_rig.errors import UsageError
from cabs_rig.recording import layout

from .source import LogFile
from .tables import Table, cycle_table

__all__ = ["FORMATS", "export_frames", "export_signals", "export_signals_mf4", "export_table", "frames", "format_of",
           "text_cell"]

#: format name -> python-can writer class (mf4's is imported when used: it needs asammdf)
FORMATS: dict[str, type | None] = {"asc": can.ASCWriter, "blf": can.BLFWriter, "log": can.CanutilsLogWriter,
                                   "csv": can.CSVWriter, "trc": can.TRCWriter, "mf4": None}
#: formats whose files keep the frame's direction (Tx/Rx)
KEEPS_DIRECTION = frozenset({"asc", "blf", "log", "trc", "mf4"})
#: how far (ns) a frame may come before an earlier-stamped one in the recording
REORDER_WINDOW_NS = 1_000_000_000
_E2E_COLUMNS = ("counter", "crc_ok", "not_available", "out_of_range")


def format_of(fmt: str | None, out: str | Path) -> str:
    """The export format: ``fmt`` if given, else from ``out``'s suffix; raises :class:`UsageError`."""
    if fmt is None:
        fmt = Path(out).suffix.lower().lstrip(".")
        if fmt not in FORMATS:
            raise UsageError(f"export: give --format ({'|'.join(FORMATS)}); cannot tell it from {out!r}")
    if fmt not in FORMATS:
        raise UsageError(f"export: unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    return fmt


def frames(log: LogFile) -> Iterator[can.Message]:
    """The recorded frames of both directions as :class:`can.Message`, in timestamp order
    (``timestamp`` in s since the Unix epoch, ``is_rx`` for ``/can/rx``).

    A malformed frame message is skipped and counted in a warning on ``log``.
    """
    heap: list[tuple[int, int, can.Message]] = []
    seq = 0
    bad = 0
    late = 0
    last_out: int | None = None
    Message = can.Message
    push, pop = heapq.heappush, heapq.heappop

    def release(until: float) -> Iterator[can.Message]:
        """Every frame stamped before ``until``, oldest first (counting any out of order)."""
        nonlocal last_out, late
        while heap and heap[0][0] < until:
            out_ts, _, out = pop(heap)
            if last_out is not None and out_ts < last_out:
                late += 1
            last_out = out_ts
            yield out

    for topic, t, m in log.messages([layout.TOPIC_CAN_TX, layout.TOPIC_CAN_RX]):
        try:
            ts = m.get("timestamp_ns", t)
            data = bytes.fromhex(m["data"])
            if not isinstance(ts, int) or len(data) > 8:
                raise ValueError("bad frame")
            msg = Message(timestamp=ts / 1e9, arbitration_id=m["arbitration_id"], is_extended_id=m["is_extended_id"],
                          dlc=m["dlc"], data=data, is_rx=topic == layout.TOPIC_CAN_RX)
        except (AttributeError, KeyError, TypeError, ValueError):
            bad += 1
            continue
        push(heap, (ts, seq, msg))
        seq += 1
        yield from release(ts - REORDER_WINDOW_NS)
    yield from release(math.inf)
    if bad:
        log.warn(f"{log.path}: {bad} malformed frame messages skipped")
    if late:
        log.warn(f"{log.path}: {late} frames more than {REORDER_WINDOW_NS / 1e9:g} s out of time order "
                 f"(written in recording order)")


def _candump_channel(log: LogFile) -> str:
    iface = log.metadata.get(layout.META_INTERFACE, "")
    channel = iface.split(":", 1)[1] if ":" in iface else iface
    return channel if channel and channel.isprintable() and not any(c.isspace() for c in channel) else "can0"


def export_frames(log: LogFile, out: str | Path, fmt: str) -> dict[str, Any]:
    """Write the recorded frames to ``out`` in ``fmt`` (see :data:`FORMATS`).

    Returns counts. Raises :class:`UsageError` if ``out`` cannot be written.
    """
    if fmt == "mf4":
        return _export_frames_mf4(log, out)
    cls = FORMATS[fmt]
    assert cls is not None
    kwargs: dict[str, Any] = {"channel": _candump_channel(log)} if fmt == "log" else {}
    try:
        writer = cls(str(out), **kwargs)
    except OSError as err:
        raise UsageError(f"cannot write {out}: {err.strerror or err}") from err
    return _write_frames(log, out, fmt, writer)


def _write_frames(log: LogFile, out: str | Path, fmt: str, writer: Any) -> dict[str, Any]:
    n = tx = 0
    try:
        on_message = writer.on_message_received
        for msg in frames(log):
            on_message(msg)
            n += 1
            tx += not msg.is_rx
    except OSError as err:
        raise UsageError(f"cannot write {out}: {err.strerror or err}") from err
    finally:
        writer.stop()
    if not n:
        log.warn(f"{log.path} has no frames on {layout.TOPIC_CAN_TX} or {layout.TOPIC_CAN_RX}")
    return {"path": str(out), "format": fmt, "frames": n, "tx": tx, "rx": n - tx,
            "keeps_direction": fmt in KEEPS_DIRECTION}


def _columns(log: LogFile, topics: list[str]) -> list[str]:
    """Signal columns of the ``/signals/*`` topics from their schemas (which the writer builds
    from the DBC, so they name every field), E2E columns last; a topic without a schema
    costs one extra pass over its messages."""
    cols: dict[str, None] = {}
    blind = []
    for t in topics:
        schema = log.recording.schema(t)
        props = schema.get("properties") if isinstance(schema, dict) else None
        if isinstance(props, dict):
            cols.update((k, None) for k in props if k not in _E2E_COLUMNS)
        else:
            blind.append(t)
    if blind:
        for _, _, m in log.messages(blind):
            if isinstance(m, dict):
                cols.update((k, None) for k in m if k not in _E2E_COLUMNS and k not in cols)
    return [*cols, *_E2E_COLUMNS]


#: what a spreadsheet takes as the start of a formula (OWASP's CSV injection list)
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def text_cell(text: str) -> str:
    """``text`` for a CSV cell that a spreadsheet shows as text: one that starts like a
    formula (``= + - @``, tab, CR) gets a leading apostrophe (``'=HYPERLINK(...)``)."""
    return "'" + text if text.startswith(_FORMULA_START) else text


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, (int, float)):
        return str(v)  # a number of ours: -1.5 stays a number
    if isinstance(v, list):
        return text_cell(" ".join(str(x) for x in v))
    return text_cell(str(v))


def export_signals(log: LogFile, out: str | Path) -> dict[str, Any]:
    """Write the decoded signals to CSV ``out`` in the per-frame layout (``--layout frames``):
    one row per ``/signals/*`` message; columns
    ``time`` (s since the Unix epoch, ns digits), ``message``, then the signals (engineering
    units; empty where a message has no such signal or it was not available), then
    ``counter``, ``crc_ok``, ``not_available``, ``out_of_range``."""
    topics = [t for t in log.channels() if t.startswith(layout.SIGNALS_PREFIX)]
    if not topics:
        log.warn(f"{log.path} has no {layout.SIGNALS_PREFIX}* channels: the CSV has a header only")
    cols = _columns(log, topics)
    n = 0
    unknown: set[str] = set()
    plen = len(layout.SIGNALS_PREFIX)
    try:
        with open(out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time", "message", *(text_cell(c) for c in cols)])
            known = set(cols)
            for topic, t, m in log.messages(topics):
                if not isinstance(m, dict):
                    continue
                extra = m.keys() - known
                if extra:
                    unknown.update(extra)
                w.writerow([f"{t // 1_000_000_000}.{t % 1_000_000_000:09d}", text_cell(topic[plen:]),
                            *[_cell(m.get(c)) for c in cols]])
                n += 1
    except OSError as err:
        raise UsageError(f"cannot write {out}: {err.strerror or err}") from err
    if unknown:
        log.warn(f"{log.path}: fields not in the signal schemas left out: {', '.join(sorted(unknown))}")
    return {"path": str(out), "format": "signals-csv", "rows": n, "columns": len(cols) + 2}


def _need_asammdf() -> Any:
    try:
        import asammdf
    except ImportError as err:
        raise UsageError("MF4 needs asammdf: pip install 'cabs-rig[mf4]'") from err
    return asammdf


def _start(log: LogFile) -> tuple[float, Any]:
    """The recording's start (s since the Unix epoch) and as an aware datetime (UTC)."""
    from datetime import datetime

    start_s = (log.start_ns or 0) / 1e9
    return start_s, datetime.fromtimestamp(start_s, tz=UTC)


def _export_frames_mf4(log: LogFile, out: str | Path) -> dict[str, Any]:
    import tempfile

    _need_asammdf()
    from cabs_rig.can.mf4 import mf4_module

    MF4Writer = mf4_module().MF4Writer  # python-can's, with asammdf (the command line defers it)

    start_s, start_dt = _start(log)
    dbc = log.recording.attachment(layout.ATTACHMENT_DBC)
    with tempfile.TemporaryDirectory(prefix="cabs-rig-mf4-") as tmp:
        database = None
        if dbc is not None:
            database = Path(tmp) / "cabs_rig.dbc"  # attached to the file under this name
            database.write_bytes(dbc)
        try:
            writer = MF4Writer(str(out), database=database)
        except OSError as err:
            raise UsageError(f"cannot write {out}: {err.strerror or err}") from err
        # the file's start time is the recording's (python-can's writer takes "now"); its
        # timestamps are offsets from it
        writer._mdf.header.start_time = start_dt
        writer._start_time = writer.last_timestamp = start_s
        res = _write_frames(log, out, "mf4", writer)
    res["dbc_attached"] = dbc is not None
    res["start_time_utc"] = start_dt.isoformat()
    return res


def export_signals_mf4(log: LogFile, out: str | Path) -> dict[str, Any]:
    """The decoded signals as MDF 4: one channel group per ``/signals/<message>`` topic (see
    the module docstring). Units from the recording's DBC."""
    import numpy as np

    asammdf = _need_asammdf()
    from cabs_rig.can.codec import load_codec

    dbc = log.recording.attachment(layout.ATTACHMENT_DBC)
    codec = load_codec(dbc, source=f"{log.path}:{layout.ATTACHMENT_DBC}") if dbc is not None else None
    start_s, start_dt = _start(log)
    t0 = log.start_ns or 0
    topics = [t for t in log.channels() if t.startswith(layout.SIGNALS_PREFIX)]
    plen = len(layout.SIGNALS_PREFIX)
    series: dict[str, tuple[list[int], dict[str, list[float]]]] = {}
    for topic, t, m in log.messages(topics):
        if not isinstance(m, dict):
            continue
        times, cols = series.setdefault(topic[plen:], ([], {}))
        n = len(times)
        times.append(t)
        for k, v in m.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            col = cols.setdefault(k, [math.nan] * n)
            col.append(float(v))
        for col in cols.values():
            if len(col) < n + 1:
                col.append(math.nan)
    mdf = asammdf.MDF(version="4.10")
    mdf.header.start_time = start_dt
    groups = 0
    rows = 0
    for name, (times, cols) in series.items():
        ts = (np.array(times, dtype=np.int64) - t0) / 1e9
        sigs = []
        for k, col in cols.items():
            unit = ""
            if codec is not None and name in codec.messages and k in codec.message(name).signals:
                unit = codec.message(name).signal(k).unit or ""
            sigs.append(asammdf.Signal(samples=np.array(col, dtype=np.float64), timestamps=ts, name=k, unit=unit))
        if sigs:
            mdf.append(sigs, acq_name=name, comment=f"cabs-rig {layout.SIGNALS_PREFIX}{name}")
            groups += 1
            rows += len(times)
    try:
        mdf.save(str(out), overwrite=True)
    except OSError as err:
        raise UsageError(f"cannot write {out}: {err.strerror or err}") from err
    finally:
        mdf.close()
    return {"path": str(out), "format": "signals-mf4", "groups": groups, "rows": rows,
            "start_time_utc": start_dt.isoformat()}


def _rel_text(ns: int) -> str:
    """A relative time in ns as exact decimal seconds (``-1.996000000``)."""
    sign = "-" if ns < 0 else ""
    ns = abs(ns)
    return f"{sign}{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def _header_line(log: LogFile, table: Table, rows: str) -> str:
    zero = "braking began" if table.zero == "braking" else "the recording's first message (it never braked)"
    start = f"; the recording starts at {layout.utc_iso(table.start_ns)}" if table.start_ns is not None else ""
    return (f"cabs-rig signals of {Path(log.path).name}: {rows}; time_s is s since {zero} at "
            f"{layout.utc_iso(table.zero_ns)} ({table.zero_ns} ns since the Unix epoch){start}")


def _named(name: str, unit: str) -> str:
    return text_cell(f"{name} [{unit}]" if unit else name)


def _number_cell(v: float, integer: bool) -> str:
    if v != v:  # NaN (the one value not equal to itself): missing
        return ""
    return str(int(v)) if integer else repr(v)


def _write_table_csv(log: LogFile, table: Table, out: str | Path, rows: str) -> None:
    names = list(table.columns)
    cols = [table.columns[c] for c in names]
    kinds = [(c.dtype == np.float64, n in table.integers) for n, c in zip(names, cols, strict=True)]
    with open(out, "w", newline="") as f:
        f.write("# " + text_cell(_header_line(log, table, rows)).replace("\n", " ") + "\n")
        w = csv.writer(f)
        w.writerow(["time_s [s]", "time_ns [ns]", *(_named(c, table.units.get(c, "")) for c in names)])
        zero = table.zero_ns
        as_lists = [c.tolist() for c in cols]
        for i, t in enumerate(table.time_ns.tolist()):
            w.writerow([_rel_text(t - zero), t,
                        *[_number_cell(col[i], integer) if number else _cell(col[i])
                          for col, (number, integer) in zip(as_lists, kinds, strict=True)]])


def _arrow_column(col: np.ndarray) -> Any:
    import pyarrow as pa

    if col.dtype == np.float64:
        return pa.array(col, type=pa.float64())
    try:
        return pa.array(col.tolist())
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds in one field: kept as text
        return pa.array([None if v is None else str(v) for v in col.tolist()], type=pa.string())


def _write_table_parquet(log: LogFile, table: Table, out: str | Path, rows: str) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields, arrays = [], []
    named = {"time_s": pa.array(table.time_s, type=pa.float64()), "time_ns": pa.array(table.time_ns, type=pa.int64())}
    named.update((c, _arrow_column(v)) for c, v in table.columns.items())
    for c, arr in named.items():
        meta = {"unit": table.units.get(c, ""), "description": table.descriptions.get(c, "")}
        fields.append(pa.field(c, arr.type, metadata=meta))
        arrays.append(arr)
    schema = pa.schema(fields, metadata={"cabs_rig": _header_line(log, table, rows),
                                         "cabs_rig.zero_ns": str(table.zero_ns), "cabs_rig.zero": table.zero,
                                         "cabs_rig.start_ns": str(table.start_ns)})
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), str(out))


def export_table(log: LogFile, out: str | Path, *, resample_ns: int | None = None) -> dict[str, Any]:
    """Write the tidy signal table (:func:`~cabs_rig.logtools.tables.cycle_table`) to ``out``:
    CSV (a ``#`` line with the absolute start, then a header naming each column's unit as
    ``name [unit]``) or Parquet (``.parquet``: units and descriptions in each field's
    metadata, the start in the file's). One row per host cycle, or every ``resample_ns``.
    Raises :class:`UsageError` if ``out`` cannot be written or Parquet lacks pyarrow."""
    parquet = Path(out).suffix.lower() == ".parquet"
    if parquet:
        try:
            import pyarrow  # noqa: F401
        except ImportError as err:
            raise UsageError("Parquet needs pyarrow: pip install 'cabs-rig[analysis]'") from err
    table = cycle_table(log, resample_ns=resample_ns)
    rows = "one row per host cycle" if resample_ns is None else f"one row every {resample_ns / 1e6:g} ms (held)"
    if not len(table):
        log.warn(f"{log.path} has no {layout.TOPIC_HOST_STATE} messages: the table has a header only")
    try:
        (_write_table_parquet if parquet else _write_table_csv)(log, table, out, rows)
    except OSError as err:
        raise UsageError(f"cannot write {out}: {err.strerror or err}") from err
    return {"path": str(out), "format": "signals-parquet" if parquet else "signals-csv", "layout": "cycles",
            "rows": len(table), "columns": len(table.columns) + 2, "zero_ns": table.zero_ns, "zero": table.zero}
