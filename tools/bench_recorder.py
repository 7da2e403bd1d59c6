"""Benchmark of the MCAP recorder: loop-side cost per cycle and the writer's throughput.

A typical cycle is 2 tx frames (HostCommand, RoadCommand), 2 rx frames (RigMeasurement,
RigStatus) and 3 JSON records (/host/state, /host/input, /loop/timing), then one
``flush_cycle()``. Three measurements:

1. loop side, paced at 1 kHz with the real writer process consuming: the time of the
   cycle's ``frame``/``record``/``flush_cycle`` calls (mean, p50, p99, max);
2. the writer process end to end, unpaced: cycles sent as fast as the loop side can,
   then ``close()``; cycles/s and MCAP messages/s until the file is finished;
3. the writer's work alone, in this process (:class:`McapSink`, no pipe): cycles/s.

Run: ``PYTHONPATH=src python tools/bench_recorder.py [--seconds 5]``.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import tempfile
import time
from pathlib import Path

from cabs_rig.can.codec import default_dbc_path, load_codec
from cabs_rig.recording import layout
from cabs_rig.recording.recorder import Recorder
from cabs_rig.recording.writer import BatchCounts, McapSink, process_batch


def _frames() -> list[tuple[str, int, bytes]]:
    c = load_codec()
    return [
        ("tx", 0x100, c.encode("HostCommand", {"mode": 2, "lever_force_cmd_n": 460.0, "vehicle_speed_m_s": 16.6}, 3)),
        ("tx", 0x130, c.encode("RoadCommand", {"peak_slip": 0.12, "peak_mu": 0.9, "locked_mu": 0.7}, 3)),
        ("rx", 0x110, c.encode("RigMeasurement", {"host_counter_applied": 3, "wheel_speed_rad_s": 45.5,
                                                  "tyre_force_n": 812.5, "pressure1_bar": 80.0,
                                                  "pressure2_bar": 41.5}, 4)),
        ("rx", 0x120, c.encode("RigStatus", {"rig_state": 2, "lever_force_n": 459.0, "cbd_temp_c": 85.0,
                                             "fault_bits": 0}, 4)),
    ]


def _records(i: int) -> list[tuple[str, dict]]:
    return [
        (layout.TOPIC_HOST_STATE, {"t_s": i * 1e-3, "vehicle_speed_m_s": 16.6 - i * 1e-4, "distance_m": i * 0.0166,
                                   "mode": "run", "lever_force_cmd_n": 460.0, "tyre_force_n": 812.5,
                                   "skid_ratio": 0.12, "stopped": False}),
        (layout.TOPIC_HOST_INPUT, {"cycle": i, "wheel_speed_rad_s": 45.5, "tyre_force_n": 812.5,
                                   "pressure1_bar": 80.0, "pressure2_bar": 41.5, "rig_state": 2,
                                   "rx_age_us": 310, "fresh": True}),
        (layout.TOPIC_LOOP_TIMING, {"cycle": i, "lateness_us": 21.4, "step_us": 35.2, "missed": 0,
                                    "overrun": False}),
    ]


def _one_cycle(rec: Recorder, frames: list[tuple[str, int, bytes]], records: list[tuple[str, dict]]) -> float:
    t0 = time.perf_counter()
    now = time.time_ns()
    for direction, fid, data in frames:
        rec.frame(direction, now, fid, False, len(data), data)
    for topic, msg in records:
        rec.record(topic, now, msg)
    rec.flush_cycle()
    return time.perf_counter() - t0


def paced(path: Path, dbc: bytes, seconds: float) -> None:
    frames = _frames()
    costs = []
    with Recorder(path, metadata={"test_id": "bench"}, attachments=[], dbc=dbc) as rec:
        n = int(seconds * 1000)
        due = time.monotonic()
        for i in range(n):
            records = _records(i)  # built before the timed part: the loop has them anyway
            costs.append(_one_cycle(rec, frames, records))
            due += 0.001
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    stats = rec.stats
    assert stats is not None
    costs_us = sorted(c * 1e6 for c in costs)
    p = lambda q: costs_us[min(len(costs_us) - 1, int(q * len(costs_us)))]  # noqa: E731
    print(f"loop side, paced 1 kHz, {len(costs)} cycles (2 tx + 2 rx frames + 3 records + flush_cycle):")
    print(f"  mean {statistics.fmean(costs_us):.1f} us  p50 {p(0.5):.1f} us  p99 {p(0.99):.1f} us  "
          f"max {costs_us[-1]:.1f} us")
    print(f"  sent {stats.records_sent} records, dropped {stats.records_dropped}; writer exit "
          f"{stats.writer_exit_code}; {stats.messages_written} messages, {stats.bytes_written / 1e6:.2f} MB "
          f"({stats.bytes_written / len(costs) :.0f} B/cycle)")


def unpaced(path: Path, dbc: bytes, cycles: int) -> None:
    frames = _frames()
    rec = Recorder(path, metadata={"test_id": "bench"}, attachments=[], dbc=dbc, max_pending_bytes=1 << 30)
    rec.start()
    t0 = time.perf_counter()
    for i in range(cycles):
        _one_cycle(rec, frames, _records(i))
    t_sent = time.perf_counter() - t0
    stats = rec.close(timeout_s=120.0)
    t_done = time.perf_counter() - t0
    print(f"writer process end to end, unpaced, {cycles} cycles:")
    print(f"  loop side done in {t_sent:.2f} s; file finished after {t_done:.2f} s: "
          f"{cycles / t_done:.0f} cycles/s, {(stats.messages_written or 0) / t_done:.0f} messages/s "
          f"(the loop needs 1000 cycles/s); dropped {stats.records_dropped}")


def in_process(path: Path, dbc: bytes, cycles: int) -> None:
    frames = _frames()
    payloads = []
    for i in range(cycles):
        now = time.time_ns()
        batch: list[tuple] = [(0 if d == "tx" else 1, now, fid, False, len(data), data) for d, fid, data in frames]
        batch += [(2, now, topic, msg) for topic, msg in _records(i)]
        payloads.append(pickle.dumps(batch, 5))
    sink = McapSink(path, metadata={}, attachments=[], dbc=dbc)
    counts = BatchCounts()
    t0 = time.perf_counter()
    for i, payload in enumerate(payloads):
        process_batch(sink, payload, counts)
        if i % 500 == 499:
            sink.flush()
    sink.finish()
    dt = time.perf_counter() - t0
    print(f"writer work alone (in this process, no pipe), {cycles} cycles:")
    print(f"  {cycles / dt:.0f} cycles/s, {sink.messages / dt:.0f} messages/s, "
          f"{dt / cycles * 1e6:.0f} us per cycle of CPU in the writer")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of the paced run (default %(default)s)")
    ap.add_argument("--cycles", type=int, default=20000, help="cycles of the unpaced runs (default %(default)s)")
    args = ap.parse_args()
    dbc = default_dbc_path().read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        paced(Path(tmp) / "paced.mcap", dbc, args.seconds)
        unpaced(Path(tmp) / "unpaced.mcap", dbc, args.cycles)
        in_process(Path(tmp) / "inproc.mcap", dbc, args.cycles)


if __name__ == "__main__":
    main()
