"""Signals from the command line's first line (issue 19): SIGTERM during start-up (exit
143, one line, nothing left behind), between the bus opening and the loop (the safe state,
the recording closed, the summary), at the end of a stop (the summary still printed),
during ``--dashboard-hold``; children that end with their parent even on SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from cabs_rig.cli import main
from cabs_rig.contract import Reason
from cabs_rig.recording.reader import open_recording

RUN = ["run", "--json", "--pace", "fast", "--set", "test.initial_speed_kmh=15"]


def _catches_sigterm(pid: int) -> bool:
    """The process has a handler for SIGTERM (``SigCgt`` in /proc): Python code of ours runs."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    except OSError:
        pass
    return False


def test_sigterm_during_start_up_is_one_line_143_and_leaves_nothing(tmp_path):
    out = tmp_path / "runs" / "never.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cabs_rig.cli", *RUN, "-o", str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not _catches_sigterm(proc.pid):  # the first lines: the CLI took the signals, the imports go on
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.001)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == Reason.SIGTERM == 143, stderr
    assert stderr.strip().splitlines() == ["error: interrupted by SIGTERM"] and stdout == ""
    assert not out.parent.exists() and sorted(os.listdir(tmp_path)) == []


#: A SIGTERM that lands while an import creates a class whose attribute has ``__set_name__``
#: (every ``Enum``): Python 3.11 wraps it in a RuntimeError. Made to happen on purpose, at the
#: import of ``cabs_rig.commands`` (the command line's own guard) or of a command's lazy import.
WRAPPED = """
import runpy, signal, sys
from cabs_rig.errors import Interrupted

TARGET = sys.argv[1]

class Cut:
    def __set_name__(self, owner, name):
        raise Interrupted(signal.SIGTERM)

class Finder:
    def find_spec(self, name, path=None, target=None):
        if name == TARGET:
            class Member:
                attr = Cut()  # 3.11: RuntimeError("Error calling __set_name__ ...") from Interrupted
        return None

sys.meta_path.insert(0, Finder())
sys.argv = ["cabs-rig", *sys.argv[2:]]
runpy.run_module("cabs_rig.cli", run_name="__main__")
"""


@pytest.mark.parametrize("module", ["cabs_rig.commands", "cabs_rig.sim"])
def test_a_signal_wrapped_by_the_import_it_cut_is_still_one_line_143(tmp_path, module):
    """Seen once in the suite: exit 1 and a traceback for a SIGTERM in the first half second."""
    r = subprocess.run([sys.executable, "-c", WRAPPED, module, "sim", "--json"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert (r.returncode, r.stderr.strip().splitlines(), r.stdout) == (143, ["error: interrupted by SIGTERM"], ""), \
        r.stderr


def test_sigterm_between_the_bus_opening_and_the_loop_goes_safe_and_prints_the_summary(tmp_path, monkeypatch,
                                                                                         capsys):
    from cabs_rig.recording.recorder import Recorder

    inner = Recorder.start

    def start(self: Recorder) -> None:
        os.kill(os.getpid(), signal.SIGTERM)  # while the writer starts: the bus is open, no cycle has run
        inner(self)

    monkeypatch.setattr(Recorder, "start", start)
    out = tmp_path / "t.mcap"
    code = main([*RUN, "-o", str(out)])
    s = json.loads(capsys.readouterr().out)
    assert code == 143 and s["exit_reason"] == "sigterm" and s["ended_in_phase"] == "idle"
    rec = open_recording(out)
    assert not rec.truncated  # finished by the writer, closed
    modes = [m["mode"] for _, _, m in rec.messages("/signals/HostCommand")]
    assert modes and set(modes) == {modes[-1]} and s["recording"]["writer_exit_code"] == 0
    phases = [m["phase"] for _, _, m in rec.messages("/supervisor/events")]
    assert phases[-1] == "safe"


def _port_free(port: int) -> bool:
    with socket.socket() as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def test_sigterm_at_the_end_of_a_stop_and_during_dashboard_hold(tmp_path, monkeypatch, capsys):
    """A SIGTERM as the writer finishes the file: the summary is still printed whole; one
    during ``--dashboard-hold``: the hold ends, the server with it, the port is free."""
    pytest.importorskip("aiohttp")
    from cabs_rig.recording.recorder import Recorder

    inner = Recorder.close

    def close(self: Recorder, timeout_s: float = 5.0) -> Any:
        os.kill(os.getpid(), signal.SIGTERM)  # as the writer finishes the file
        return inner(self, timeout_s)

    held = {}

    def pause() -> None:  # the hold's wait: SIGTERM comes while the page is still served
        held["port"] = int(capsys.readouterr().err.split("dashboard: http://127.0.0.1:")[1].split("/")[0])
        held["served"] = not _port_free(held["port"])
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(Recorder, "close", close)
    monkeypatch.setattr(signal, "pause", pause)
    code = main([*RUN, "-o", str(tmp_path / "e.mcap"), "--dashboard", "0", "--dashboard-hold"])
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert code == 0 and s["exit_reason"] == "done" and s["stopped"] and s["recording"]["writer_exit_code"] == 0
    assert "note: SIGTERM came after the loop had ended: the summary above is complete" in cap.err
    assert not open_recording(tmp_path / "e.mcap").truncated
    assert held["served"] and _port_free(held["port"])  # (the leak guard checks the server was reaped)


CHILD = """
import os, sys, time
from cabs_rig.dashboard.process import Dashboard
from cabs_rig.can.codec import default_dbc_path
from cabs_rig.recording.recorder import Recorder
dash = Dashboard("0").start()
rec = Recorder(sys.argv[1], metadata={}, attachments=[], dbc=default_dbc_path().read_bytes())
rec.start()
rec.record("/host/state", time.time_ns(), {"i": 1})
rec.flush_cycle()
print(dash.pid, dash.port, rec.writer_pid, flush=True)
time.sleep(600)
"""


def test_the_writer_and_the_dashboard_end_with_their_parent_killed_by_sigkill(tmp_path):
    pytest.importorskip("aiohttp")
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path / "o.mcap")], stdout=subprocess.PIPE,
                            text=True, cwd=tmp_path)
    assert proc.stdout is not None
    with proc.stdout:
        server, port, writer = map(int, proc.stdout.readline().split())
    assert not _port_free(port)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 30
    while any(_alive(p) for p in (server, writer)):
        assert time.monotonic() < deadline, "a child outlived its parent"
        time.sleep(0.02)
    assert _port_free(port)
    assert not open_recording(tmp_path / "o.mcap").truncated  # the writer finished its file


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0] != b"Z"
    except OSError:
        return False
