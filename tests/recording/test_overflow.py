"""The loop side never blocks and never raises: a full pipe, a stopped or dead writer, bad input."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from cabs_rig.recording import layout
from cabs_rig.recording.errors import RecordingError
from cabs_rig.recording.reader import open_recording
from cabs_rig.recording.recorder import Recorder

BIG = {"payload": "x" * 8000}  # about 8 kB a record: fills a 1 MiB pipe in ~130 cycles


def _recorder(path: Path, dbc: bytes, **kw) -> Recorder:
    return Recorder(path, metadata={"test_id": "overflow"}, attachments=[], dbc=dbc, **kw)


@pytest.mark.realtime
def test_stopped_writer_drops_whole_batches_counted_without_blocking(out: Path, dbc_bytes: bytes) -> None:
    rec = _recorder(out, dbc_bytes, max_pending_bytes=64 << 10)
    rec.start()
    pid = rec.writer_pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    try:
        worst = 0.0
        n_cycles = 400  # 3.2 MB: past the pipe and the pending buffer
        for i in range(n_cycles):
            rec.record(layout.TOPIC_HOST_STATE, time.time_ns(), {"i": i, **BIG})
            rec.record(layout.TOPIC_LOOP_TIMING, time.time_ns(), {"i": i})
            t = time.perf_counter()
            rec.flush_cycle()
            worst = max(worst, time.perf_counter() - t)
        assert rec.batches_dropped > 0 and rec.records_dropped == 2 * rec.batches_dropped
        assert rec.pending_bytes <= 64 << 10
        assert worst < 0.005, f"flush_cycle took {worst * 1e3:.2f} ms"
    finally:
        os.kill(pid, signal.SIGCONT)
    stats = rec.close()
    assert stats.writer_exit_code == 0
    assert stats.records_sent + stats.records_dropped == 2 * n_cycles
    assert stats.batches_sent + stats.batches_dropped == n_cycles
    assert 0 < stats.max_pending_bytes_seen <= 64 << 10
    assert not stats.ok
    got = [m["i"] for _, _, m in open_recording(out).messages(layout.TOPIC_LOOP_TIMING)]
    assert len(got) == stats.batches_sent  # what was counted sent is in the file
    assert got == sorted(got) and got[0] == 0  # whole batches dropped, order kept


def test_slow_writer_catches_up_from_the_pending_buffer(out: Path, dbc_bytes: bytes) -> None:
    rec = _recorder(out, dbc_bytes)
    rec.start()
    pid = rec.writer_pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    for i in range(200):  # 1.6 MB: over the pipe, under the default 8 MiB buffer
        rec.record(layout.TOPIC_HOST_STATE, time.time_ns(), {"i": i, **BIG})
        rec.flush_cycle()
    assert rec.pending_bytes > 0 and rec.batches_dropped == 0
    os.kill(pid, signal.SIGCONT)
    stats = rec.close()
    assert stats.ok, stats
    assert stats.records_sent == 200
    assert [m["i"] for _, _, m in open_recording(out).messages()] == list(range(200))


def test_dead_writer_is_counted_not_raised(out: Path, dbc_bytes: bytes) -> None:
    rec = _recorder(out, dbc_bytes)
    rec.start()
    assert rec.writer_pid is not None
    os.kill(rec.writer_pid, signal.SIGKILL)
    time.sleep(0.05)
    for i in range(300):
        rec.frame("tx", time.time_ns(), 0x100, False, 6, bytes(6))
        rec.record(layout.TOPIC_HOST_STATE, time.time_ns(), {"i": i, **BIG})
        rec.flush_cycle()
    assert not rec.running
    stats = rec.close()
    assert stats.writer_exit_code == -signal.SIGKILL
    assert stats.messages_written is None
    assert stats.records_dropped > 0 and stats.records_sent + stats.records_dropped == 600


def test_a_batch_that_cannot_be_pickled_is_dropped(out: Path, dbc_bytes: bytes) -> None:
    with _recorder(out, dbc_bytes) as rec:
        rec.record("/bad", time.time_ns(), {"f": lambda: None})
        rec.flush_cycle()
        rec.record(layout.TOPIC_HOST_STATE, time.time_ns(), {"ok": True})
        rec.flush_cycle()
    assert rec.stats is not None
    assert rec.stats.batches_dropped == 1 and rec.stats.records_sent == 1 and rec.stats.writer_exit_code == 0
    assert open_recording(out).channels() == {layout.TOPIC_HOST_STATE: 1}


def test_a_record_the_writer_cannot_encode_costs_only_itself(out: Path, dbc_bytes: bytes,
                                                            capfd: pytest.CaptureFixture[str]) -> None:
    with _recorder(out, dbc_bytes) as rec:
        rec.record(layout.TOPIC_HOST_STATE, time.time_ns(), {"s": {1, 2}, "c": 1j})  # complex: no JSON
        rec.record(layout.TOPIC_CAN_TX, time.time_ns(), {"spoof": 1})  # reserved topic
        rec.record(layout.TOPIC_HOST_STATE, time.time_ns(), {"ok": True})
        rec.flush_cycle()
    assert rec.stats is not None and rec.stats.writer_report is not None
    assert rec.stats.writer_report["bad_records"] == 2 and rec.stats.writer_exit_code == 0
    assert [m for _, _, m in open_recording(out).messages()] == [{"ok": True}]
    err = capfd.readouterr().err
    assert "complex is not JSON serialisable" in err and "reserved" in err


def test_misuse(out: Path, dbc_bytes: bytes) -> None:
    with pytest.raises(RecordingError, match="strings"):
        Recorder(out, metadata={"n": 1}, attachments=[], dbc=dbc_bytes)  # type: ignore[dict-item]
    rec = _recorder(out, dbc_bytes)
    with pytest.raises(ValueError, match="direction"):
        rec.frame("up", 0, 1, False, 0, b"")
    rec.record(layout.TOPIC_HOST_STATE, 0, {})
    rec.flush_cycle()  # not started: dropped, not raised
    stats = rec.close()
    assert stats.writer_exit_code is None and stats.records_dropped == 1
    with _recorder(out, dbc_bytes) as rec, pytest.raises(RecordingError, match="already started"):
        rec.start()
    rec.flush_cycle()  # closed: nothing happens
    assert rec.close() is rec.stats


def test_writer_start_failures_are_one_line_errors(tmp_path: Path, dbc_bytes: bytes) -> None:
    with pytest.raises(RecordingError, match=r"cannot write .*no_such_dir.*No such file"):
        _recorder(tmp_path / "no_such_dir" / "x.mcap", dbc_bytes).start()
    with pytest.raises(RecordingError, match="cannot parse the recording's DBC"):
        _recorder(tmp_path / "x.mcap", b"this is no DBC \xff").start()


def test_the_writer_waits_a_little_only_after_a_read_that_found_the_pipe_nearly_empty(monkeypatch):
    # a read of a cycle or two: wait COALESCE_S, so that the next read takes several batches
    # (one wake-up a cycle cost the writer a fifth of its CPU); a read of a backlog: no wait
    from cabs_rig.children import length_prefixed
    from cabs_rig.recording import writer as W

    r, w = os.pipe()
    slept: list[float] = []
    got: list[int] = []

    class Fan:
        counts = W.BatchCounts()

        def batch(self, payload: bytes) -> None:
            got.append(len(payload))

        def timeout(self, now: float) -> float:
            return 5.0

        def tick(self, now: float) -> None:
            if not slept:  # a writer that does not wait: the backlog and the end all the same
                end()

    def end() -> None:
        os.write(w, length_prefixed(b"x" * 40_000))
        os.close(w)

    def sleep(s: float) -> None:
        slept.append(s)
        if len(slept) == 1:  # the backlog comes while the writer waits, then the end
            end()

    monkeypatch.setattr(W.time, "sleep", sleep)
    os.write(w, length_prefixed(b"y" * 100))
    try:
        W.run(W._Batches(r), Fan())  # type: ignore[arg-type]
    finally:
        os.close(r)
    assert got == [100, 40_000] and slept == [W.COALESCE_S]
