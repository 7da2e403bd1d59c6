"""Killed processes: the writer (recover the truncated file) and the loop (the writer finishes)."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cabs_rig.recording import layout
from cabs_rig.recording.reader import open_recording
from cabs_rig.recording.recorder import Recorder
from cabs_rig.recording.recover import recover

SRC = Path(__file__).resolve().parents[2] / "src"
PR_SET_CHILD_SUBREAPER = 36


def _cycle(rec: Recorder, i: int) -> None:
    t = time.time_ns()
    rec.frame("tx", t, 0x100, False, 6, bytes([0, 0x2F, 0, 0, 0, 0]))
    rec.record(layout.TOPIC_HOST_STATE, t, {"i": i, "v": 0.5 * i})
    rec.record(layout.TOPIC_LOOP_TIMING, t, {"i": i})
    rec.flush_cycle()


def _run_for(rec: Recorder, seconds: float, start: int = 0, period_s: float = 0.001) -> int:
    """Cycles at about 1 kHz for ``seconds``; returns the next cycle number."""
    i = start
    due = time.monotonic()
    end = due + seconds
    while time.monotonic() < end:
        _cycle(rec, i)
        i += 1
        due += period_s
        time.sleep(max(0.0, due - time.monotonic()))
    return i


def test_sigkill_of_the_writer_loses_at_most_the_last_second(tmp_path: Path, dbc_bytes: bytes) -> None:
    src, dst = tmp_path / "killed.mcap", tmp_path / "recovered.mcap"
    rec = Recorder(src, metadata={"test_id": "kill-writer"}, dbc=dbc_bytes,
                   attachments=[(layout.ATTACHMENT_CONFIG, layout.MEDIA_TYPE_YAML, b"a: 1\n")])
    rec.start()
    n = _run_for(rec, 2.2)
    assert rec.writer_pid is not None
    kill_ns = time.time_ns()
    os.kill(rec.writer_pid, signal.SIGKILL)
    n = _run_for(rec, 0.1, start=n)  # the loop goes on, unharmed
    stats = rec.close()
    assert stats.writer_exit_code == -signal.SIGKILL and stats.records_dropped > 0

    damaged = open_recording(src)
    assert damaged.truncated and not damaged.indexed and damaged.metadata["test_id"] == "kill-writer"

    report = recover(src, dst)
    assert report.damaged and not report.data_complete
    assert report.attachments == [layout.ATTACHMENT_CONFIG] and report.metadata == [layout.METADATA_NAME]
    copy = open_recording(dst)
    assert copy.indexed and not copy.truncated and copy.attachment(layout.ATTACHMENT_CONFIG) == b"a: 1\n"
    assert copy.all_metadata[layout.RECOVERY_METADATA_NAME]["damaged"] == "true"
    states = list(copy.messages(layout.TOPIC_HOST_STATE))
    assert [m["i"] for _, _, m in states] == list(range(len(states)))  # everything, in order, up to the loss
    assert report.last_log_time_ns is not None and report.last_log_time_ns >= states[-1][1]
    lost_s = (kill_ns - states[-1][1]) / 1e9
    assert lost_s <= 1.0, f"lost the last {lost_s:.3f} s"
    assert copy.channels()[layout.TOPIC_CAN_TX] == len(states) == copy.channels()["/signals/HostCommand"]
    assert report.channels == copy.channels()


@pytest.fixture()
def subreaper() -> Iterator[bool]:
    """Make this process the reaper of orphaned descendants, so a test can reap a grandchild."""
    libc = ctypes.CDLL(None, use_errno=True)
    ok = libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    try:
        yield ok
    finally:
        if ok:
            libc.prctl(PR_SET_CHILD_SUBREAPER, 0, 0, 0, 0)


LOOP_SCRIPT = textwrap.dedent("""
    import sys, time
    from cabs_rig.can.codec import default_dbc_path
    from cabs_rig.recording.recorder import Recorder
    rec = Recorder(sys.argv[1], metadata={"test_id": "kill-loop"}, attachments=[],
                   dbc=default_dbc_path().read_bytes())
    rec.start()
    print(rec.writer_pid, flush=True)
    i = 0
    while True:
        t = time.time_ns()
        rec.record("/host/state", t, {"i": i})
        rec.flush_cycle()
        i += 1
        time.sleep(0.001)
""")


def _wait_reaped(pid: int, timeout_s: float, can_reap: bool) -> int | None:
    """Exit status of ``pid`` once it has exited (``None`` if it could not be reaped here)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if can_reap:
            try:
                done, status = os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                can_reap = False
                continue
            if done:
                return os.waitstatus_to_exitcode(status)
        else:
            try:
                with open(f"/proc/{pid}/stat", "rb") as f:
                    if f.read().rsplit(b")", 1)[1].split()[0] == b"Z":
                        return None
            except OSError:
                return None
        time.sleep(0.02)
    raise AssertionError(f"writer {pid} still running {timeout_s} s after its loop was killed")


def test_sigkill_of_the_loop_process_lets_the_writer_finish_the_file(tmp_path: Path, subreaper: bool) -> None:
    path = tmp_path / "orphan.mcap"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(SRC), os.environ.get("PYTHONPATH")) if p))
    loop = subprocess.Popen([sys.executable, "-c", LOOP_SCRIPT, str(path)], stdout=subprocess.PIPE, env=env)
    try:
        assert loop.stdout is not None
        writer_pid = int(loop.stdout.readline())
        time.sleep(0.8)
        loop.kill()
    finally:
        loop.wait()
        if loop.stdout is not None:
            loop.stdout.close()
    assert loop.returncode == -signal.SIGKILL
    code = _wait_reaped(writer_pid, 10.0, subreaper)
    assert code == 0 if subreaper else code in (0, None)  # None: reaped by init, not by us
    rec = open_recording(path)  # finished: read through its summary, no recovery needed
    assert rec.indexed and not rec.truncated and rec.metadata["test_id"] == "kill-loop"
    got = [m["i"] for _, _, m in rec.messages(layout.TOPIC_HOST_STATE)]
    assert len(got) > 200 and got == list(range(len(got)))


def test_sigint_is_ignored_and_sigterm_finishes_the_file(out: Path, dbc_bytes: bytes) -> None:
    rec = Recorder(out, metadata={"test_id": "signals"}, attachments=[], dbc=dbc_bytes)
    rec.start()
    assert rec.writer_pid is not None
    n = _run_for(rec, 0.1)
    os.kill(rec.writer_pid, signal.SIGINT)  # a Ctrl-C meant for the loop
    n = _run_for(rec, 0.1, start=n)
    time.sleep(0.2)
    assert rec.running and rec.batches_dropped == 0
    os.kill(rec.writer_pid, signal.SIGTERM)
    time.sleep(1.5 * layout.FLUSH_INTERVAL_S + 0.3)  # it notices within a flush interval
    _run_for(rec, 0.05, start=n)  # the pipe is gone now: counted, not raised
    stats = rec.close()
    assert stats.writer_exit_code == 0 and stats.records_dropped > 0
    finished = open_recording(out)
    assert finished.indexed and not finished.truncated
    got = [m["i"] for _, _, m in finished.messages(layout.TOPIC_HOST_STATE)]
    assert got == list(range(n))
