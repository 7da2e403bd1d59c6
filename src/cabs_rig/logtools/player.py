"""Recorded frames back on a bus (``cabs-rig replay LOG --bus``), as python-can's player
(``python -m can.player``) and can-utils' ``canplayer`` do, on absolute deadlines.

Timing, per consecutive pair of played frames (``d`` the recorded gap):

- ``d / rate``, then at most ``--skip`` (a longer pause in the recording is shortened to
  it), then at least ``--gap`` after the frame before (python-can applies its gap only
  without timestamps; here it is also a floor between timed frames, so ``--gap 0.0002``
  spreads a cycle's frames without moving the next cycle);
- ``--ignore-timestamps``: every gap is ``--gap`` (default 0.0001 s, python-can's).

Frame ``i`` of pass ``k`` (``--loop N``) is due at ``start + k * (length + pause) +
offset_i``, where a pass is ``length`` long and ``pause`` is the median played gap (a
periodic stream keeps its period across the seam). Deadlines are absolute (as
:class:`~cabs_rig.hil.scheduler.Scheduler`): a late frame does not delay the next. The wait
sleeps until ``spin_us`` (default 2 ms, see :data:`DEFAULT_SPIN_US`) before the deadline,
then spins; no threads, the collector off.

Frames of a DBC message are re-stamped: every recorded signal bit is kept, each message
gets its own fresh E2E counter (0, 1, ..., 14, 0, ...) and a new CRC, so a filtered or
looped stream stays valid to its receiver.
``--raw`` sends the recorded bytes; a frame that is not the DBC's (unknown id, extended,
wrong length) always goes out as recorded. Every interface but ``virtual`` needs
``--arm``: frames played to the rig move it.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import can
from cabs_rig.can.bus import check_arm, open_bus, resolve_bus
from cabs_rig.can.codec import Codec, MessageCodec
from cabs_rig.can.e2e import COUNTER_MODULUS, e2e_crc
from cabs_rig.errors import UsageError
from cabs_rig.hil.scheduler import RealClock
from cabs_rig.recording import layout
from cabs_rig.recording.reader import RecordingError

from . import DEFAULT_IGNORE_GAP_S, add_playback_arguments
from .source import LogFile, open_log

__all__ = ["DEFAULT_IGNORE_GAP_S", "add_playback_arguments", "parse_filter", "playback"]

# Spin the last 2 ms before a deadline. time.sleep on this 2-core VM under load wakes
# hundreds of us to ms late (a 300 us spin gave p99 3.7 ms at --rate 2, a 2 ms spin 23 us:
# tools/bench_logtools.py). A 1 kHz stream therefore spins all the time: one core for the
# playback, the price of its timing; a sparse stream still sleeps.
DEFAULT_SPIN_US = 2000.0
_EXACT_MASK = 0x1FFFFFFF
_DRAIN_SLACK_NS = 1_000_000  # drain received frames only with this much time to the next deadline
_HIST_US = 100_000  # timing errors are counted in 1 us bins up to 100 ms (max kept exactly)
_FRAME = np.dtype([("ts", "<i8"), ("id", "<u4"), ("ext", "?"), ("dlc", "u1"), ("len", "u1"), ("data", "V8")])


def parse_filter(text: str, codec: Codec | None) -> tuple[int, int]:
    """``ID[:MASK]`` (hex, ``0x`` optional) or a DBC message name -> ``(id, mask)``."""
    if codec is not None and text in codec.messages:
        return codec.messages[text].frame_id, 0x7FF
    ident, _, mask = text.partition(":")
    try:
        fid = int(ident, 16)
        fmask = int(mask, 16) if mask else _EXACT_MASK
    except ValueError:
        raise UsageError(f"--filter {text!r}: expected ID[:MASK] in hex or a message name") from None
    if not (0 <= fid <= _EXACT_MASK and 0 <= fmask <= _EXACT_MASK):
        raise UsageError(f"--filter {text!r}: id and mask are 29-bit values")
    return fid, fmask


def _check_options(args: Any) -> dict[str, Any]:
    rate = getattr(args, "rate", None)
    rate = 1.0 if rate is None else float(rate)
    gap = getattr(args, "gap", None)
    skip = getattr(args, "skip", None)
    loops = getattr(args, "loop", None)
    loops = 1 if loops is None else int(loops)
    ignore = bool(getattr(args, "ignore_timestamps", False))
    direction = getattr(args, "direction", "tx") or "tx"
    if not (math.isfinite(rate) and rate > 0):
        raise UsageError(f"--rate must be a positive number, got {rate!r}")
    if gap is not None and not (math.isfinite(gap) and gap >= 0):
        raise UsageError(f"--gap must be >= 0 s, got {gap!r}")
    if skip is not None and not (math.isfinite(skip) and skip > 0):
        raise UsageError(f"--skip must be > 0 s, got {skip!r}")
    if gap is not None and skip is not None and skip < gap:
        raise UsageError(f"--skip {skip:g} s is shorter than --gap {gap:g} s")
    if loops < 1:
        raise UsageError(f"--loop must be at least 1, got {loops}")
    if direction not in ("tx", "rx"):
        raise UsageError(f"--direction must be tx or rx, got {direction!r}")
    if gap is None:
        gap = DEFAULT_IGNORE_GAP_S if ignore else 0.0
    return {"rate": rate, "gap": float(gap), "skip": skip, "loops": loops, "ignore": ignore, "direction": direction}


def _load(log: LogFile, topic: str, filters: list[tuple[int, int]]) -> tuple[np.ndarray, int, int]:
    """The topic's frames that pass ``filters``, in timestamp order; and counts (all, bad)."""
    rows = []
    seen = bad = 0
    for _, t, m in log.messages(topic):
        seen += 1
        try:
            data = bytes.fromhex(m["data"])
            fid, ext, dlc = int(m["arbitration_id"]), bool(m["is_extended_id"]), int(m["dlc"])
            ts = m.get("timestamp_ns", t)
            if len(data) > 8 or not isinstance(ts, int):
                raise ValueError
        except (AttributeError, KeyError, TypeError, ValueError):
            bad += 1
            continue
        if filters and not any((fid & mask) == (f & mask) for f, mask in filters):
            continue
        rows.append((ts, fid, ext, dlc, len(data), data.ljust(8, b"\0")))
    frames = np.array(rows, dtype=_FRAME)
    order = np.argsort(frames["ts"], kind="stable")
    return frames[order], seen, bad


def _schedule(ts: np.ndarray, opt: dict[str, Any]) -> tuple[np.ndarray, int]:
    """Offsets (ns) of the frames in one pass, and the pause between passes (ns).

    Recorded gaps over ``rate``, capped at ``skip``; then each frame at least ``gap`` after
    the one before it, as late as that makes it but no later: ``o_i = max(b_i, o_(i-1) +
    gap)`` over the capped timeline ``b``, so a spread-out burst does not delay what
    follows the next pause.
    """
    if len(ts) == 0:
        return np.zeros(0, np.int64), 0
    gap_ns = int(round(opt["gap"] * 1e9))
    if opt["ignore"]:
        d = np.full(len(ts) - 1, float(gap_ns))
    else:
        d = np.diff(ts).astype(np.float64) / opt["rate"]
        if opt["skip"] is not None:
            d = np.minimum(d, opt["skip"] * 1e9)
    base = np.concatenate([[0], np.cumsum(np.rint(d).astype(np.int64))])
    if gap_ns and not opt["ignore"]:
        steps = np.arange(len(base), dtype=np.int64) * gap_ns
        base = np.maximum.accumulate(base - steps) + steps  # o_i = max over j <= i of b_j + (i - j) gap
    pause = int(np.median(np.diff(base))) if len(base) > 1 else gap_ns
    return base, max(pause, gap_ns)


class _Restamper:
    """Fresh E2E counters and CRCs per message, every other bit as recorded.

    The codec checks on load that every DBC message has its CRC in byte 0 and its counter
    in bits 8..11 (:class:`~cabs_rig.can.codec.MessageCodec`), so re-stamping sets those
    two fields and nothing else: about 3 us a frame, against 15-30 us for a full
    ``encode(..., raw_override=...)`` of the same bits (a test checks the two agree for
    every message).
    """

    def __init__(self, codec: Codec) -> None:
        self.by_id: dict[int, MessageCodec] = {m.frame_id: m for m in codec.messages.values()}
        self.counters: dict[int, int] = {}
        self.restamped = 0
        self.recorded_bad_crc = 0

    def __call__(self, fid: int, ext: bool, data: bytes) -> bytes | None:
        """The re-stamped frame, or ``None`` if it is not one of the DBC's."""
        m = None if ext else self.by_id.get(fid)
        if m is None or len(data) != m.length:
            return None
        if e2e_crc(m.data_id, data) != data[0]:
            self.recorded_bad_crc += 1
        c = self.counters.get(fid, 0)
        self.counters[fid] = (c + 1) % COUNTER_MODULUS
        buf = bytearray(data)
        buf[1] = (buf[1] & 0xF0) | c
        buf[0] = e2e_crc(m.data_id, buf)
        self.restamped += 1
        return bytes(buf)


def _drain(bus: can.BusABC, limit: int = 64) -> None:
    """Take what others sent off the player's bus (a virtual bus queues every frame on its
    channel for every other bus until received)."""
    for _ in range(limit):
        try:
            if bus.recv(timeout=0.0) is None:
                return
        except (can.CanError, OSError):
            return


def _percentile_us(hist: np.ndarray, q: float, n: int) -> float | None:
    if not n:
        return None
    rank = min(n - 1, max(0, int(round(q / 100.0 * (n - 1)))))
    return float(np.searchsorted(np.cumsum(hist), rank, side="right"))


@dataclass
class _Plan:
    """What one playback sends: the frames of one pass, their offsets, the options."""

    log: LogFile
    topic: str
    opt: dict[str, Any]
    filters: list[tuple[int, int]]
    frames: np.ndarray
    seen: int
    offsets: np.ndarray
    pause: int  # ns between passes
    restamp: _Restamper | None

    @property
    def length(self) -> int:
        """One pass, ns."""
        return int(self.offsets[-1]) if len(self.offsets) else 0


def _plan(path: str, args: Any) -> _Plan:
    """The recording's frames on the chosen topic, filtered and scheduled (warnings on the log)."""
    opt = _check_options(args)
    raw = bool(getattr(args, "raw", False))
    log = open_log(path)
    codec = log.codec()
    if not raw and codec is None:
        raise RecordingError(f"{path}: no usable {layout.ATTACHMENT_DBC} attachment (missing or damaged): "
                             f"cannot re-stamp E2E counters and CRCs; --raw sends the bytes as recorded",
                             path=str(path))
    filters = [parse_filter(f, codec) for f in (getattr(args, "filters", None) or [])]
    topic = layout.TOPIC_CAN_TX if opt["direction"] == "tx" else layout.TOPIC_CAN_RX
    frames, seen, bad = _load(log, topic, filters)
    if bad:
        log.warn(f"{path}: {bad} malformed frame messages on {topic} skipped")
    if not len(frames):
        log.warn(f"{path}: no frames to play on {topic}" + (" after --filter" if filters and seen else ""))
    offsets, pause = _schedule(frames["ts"], opt)
    restamp = None if raw or codec is None else _Restamper(codec)
    return _Plan(log, topic, opt, filters, frames, seen, offsets, pause, restamp)


@dataclass
class _Tally:
    """What the playback sent and how late (the timing error in 1 us bins, its max and sum in ns)."""

    hist: np.ndarray = field(default_factory=lambda: np.zeros(_HIST_US + 1, np.int64))
    err_max: int = 0
    err_sum: int = 0
    sent: int = 0
    send_errors: int = 0
    passed_raw: int = 0
    first_error: str = ""

    @property
    def played(self) -> int:
        return self.sent + self.send_errors

    def timing_us(self) -> dict[str, float | None]:
        played = self.played
        return {"p50": _percentile_us(self.hist, 50, played), "p99": _percentile_us(self.hist, 99, played),
                "max": self.err_max / 1e3 if played else None,
                "mean": self.err_sum / played / 1e3 if played else None, "resolution_us": 1.0}


def _play(plan: _Plan, bus: can.BusABC, clock: Any, spin_ns: int) -> _Tally:
    """Send every pass on its absolute deadlines (the collector off meanwhile; the caller sweeps first)."""
    tally = _Tally()
    hist = tally.hist
    restamp, frames, length, pause = plan.restamp, plan.frames, plan.length, plan.pause
    ids, exts = frames["id"].tolist(), frames["ext"].tolist()
    dlcs, lens = frames["dlc"].tolist(), frames["len"].tolist()
    datas = [bytes(d) for d in frames["data"]]
    offs = plan.offsets.tolist()
    n = len(ids)
    now, wait_until = clock.now_ns, clock.wait_until
    Message = can.Message
    err_sum = err_max = sent = send_errors = passed_raw = 0  # locals in the loop: no attribute per frame
    first_error = ""
    gc_was_on = gc.isenabled()
    gc.disable()  # the full sweep is done before (playback): here, only no pause
    try:
        start = now() + 2_000_000  # first frame 2 ms out: everything above is done
        for k in range(plan.opt["loops"]):
            base = start + k * (length + pause)
            for i in range(n):
                data = datas[i][:lens[i]]
                if restamp is not None:
                    new = restamp(ids[i], exts[i], data)
                    if new is None:
                        passed_raw += 1
                    else:
                        data = new
                msg = Message(arbitration_id=ids[i], is_extended_id=exts[i], dlc=dlcs[i], data=data)
                deadline = base + offs[i]
                t = wait_until(deadline, spin_ns)
                late_us = (t - deadline) // 1000
                hist[late_us if late_us < _HIST_US else _HIST_US] += 1
                err_sum += t - deadline
                if t - deadline > err_max:
                    err_max = t - deadline
                try:
                    bus.send(msg)
                    sent += 1
                except (can.CanError, OSError) as err:
                    send_errors += 1
                    first_error = first_error or " ".join(str(err).split())
                if i + 1 < n and base + offs[i + 1] - now() > _DRAIN_SLACK_NS:
                    _drain(bus)
    finally:
        if gc_was_on:
            gc.enable()
        tally.err_sum, tally.err_max, tally.first_error = err_sum, err_max, first_error
        tally.sent, tally.send_errors, tally.passed_raw = sent, send_errors, passed_raw
    return tally


def playback(path: str, args: Any, *, clock: Any = None, spin_us: float = DEFAULT_SPIN_US,
             bus: can.BusABC | None = None) -> dict[str, Any]:
    """Play the recording's frames onto the bus ``args`` name (see the module docstring).

    ``args`` carries the options of :func:`add_playback_arguments` and
    :func:`~cabs_rig.can.bus.add_bus_arguments` (missing ones take their defaults).
    ``clock`` (``now_ns``/``sleep``) defaults to the real monotonic clock; ``bus`` an
    already open bus instead of opening one (not shut down here). Returns counts, the
    options and the timing error (actual send time minus deadline: ``p50``, ``p99``,
    ``max``, ``mean`` in us). Raises :class:`UsageError` for bad options or a missing
    ``--arm``, :class:`RecordingError` for a bad file or, without ``--raw``, a recording
    whose DBC attachment is missing or damaged.
    """
    check_arm(args, bool(getattr(args, "arm", False)), "frames played to the rig move it")
    target = resolve_bus(args)
    plan = _plan(path, args)
    clock = clock if clock is not None else RealClock()
    own = bus is None
    if bus is None:
        bus = open_bus(target)
    if not getattr(clock, "simulated", False):  # a pause costs a simulated clock nothing (hil/runner.py)
        gc.collect()  # before wall_s starts: housekeeping, not playback (0.25 s on a 278k-object heap)
    wall0 = time.monotonic()
    try:
        tally = _play(plan, bus, clock, int(spin_us * 1000))
    finally:
        if own:
            bus.shutdown()
    wall = time.monotonic() - wall0
    log, opt, restamp = plan.log, plan.opt, plan.restamp
    if tally.send_errors:
        log.warn(f"{tally.send_errors} of {tally.played} frames could not be sent (first: {tally.first_error})")
    return {
        "path": str(path),
        "direction": opt["direction"],
        "topic": plan.topic,
        "interface": target.interface,
        "channel": target.channel,
        "frames_recorded": plan.seen,
        "frames_per_pass": len(plan.frames),
        "loops": opt["loops"],
        "frames_sent": tally.sent,
        "send_errors": tally.send_errors,
        "restamped": restamp is not None,
        "frames_restamped": restamp.restamped if restamp is not None else 0,
        "frames_sent_as_recorded": tally.passed_raw if restamp is not None else tally.sent,
        "recorded_bad_crc": restamp.recorded_bad_crc if restamp is not None else None,
        "filters": [f"{f:X}:{m:X}" for f, m in plan.filters],
        "rate": opt["rate"],
        "gap_s": opt["gap"],
        "skip_s": opt["skip"],
        "ignore_timestamps": opt["ignore"],
        "pass_length_s": plan.length / 1e9,
        "pause_between_passes_s": plan.pause / 1e9,
        "wall_s": wall,
        "timing_error_us": tally.timing_us(),
        "warnings": list(log.warnings),
    }
