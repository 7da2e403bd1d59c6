"""Shared fixtures: the packaged config, the paper's studies (run once), the leak guard."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from can.interfaces import virtual

from cabs_rig import config
from cabs_rig.findings import Studies, run_studies

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def base() -> config.Config:
    return config.load(None)


@pytest.fixture(scope="session")
def studies(base: config.Config) -> Studies:
    return run_studies(base)


def child_pids() -> set[int]:
    """Processes whose parent is this one (zombies too: a child not reaped is a leak)."""
    me = os.getpid()
    out = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses
        fields = stat[stat.rfind(b")") + 2:].split()
        if int(fields[1]) == me:
            out.add(int(entry))
    return out


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Fail a test that leaves a virtual CAN bus open, a thread running or a child process
    unreaped (numba's pool threads are not Python threads).

    python-can keeps every open virtual bus in ``virtual.channels`` until ``shutdown()``
    (its own test suite checks the same).
    """
    threads_before = set(threading.enumerate())
    with virtual.channels_lock:
        channels_before = {k: len(v) for k, v in virtual.channels.items()}
    children_before = child_pids()
    yield
    with virtual.channels_lock:
        channels_after = {k: len(v) for k, v in virtual.channels.items()}
    new_threads = [t for t in threading.enumerate() if t not in threads_before]
    for t in new_threads:
        t.join(timeout=1.0)  # one that is just finishing is not a leak
    leaked_threads = [t for t in new_threads if t.is_alive()]
    leaked_children = child_pids() - children_before
    assert channels_after == channels_before, f"virtual CAN bus left open: {channels_after}"
    assert not leaked_threads, f"thread left running: {leaked_threads}"
    assert not leaked_children, f"child processes left: {sorted(leaked_children)}"


def record_lockstep(path: Path, cfg: config.Config, prototype_cfg: config.Config | None = None,
                    faults: tuple[str, ...] = ()) -> dict:
    """Run host and embedded prototype in lockstep on a fake clock, recording to ``path``;
    returns the run summary. Seconds of wall time instead of the stop's real time."""
    import argparse
    import itertools

    import yaml

    from cabs_rig.can.codec import default_dbc_path
    from cabs_rig.faults import parse_fault
    from cabs_rig.hil import run_hil
    from cabs_rig.recording.layout import ATTACHMENT_CONFIG, ATTACHMENT_DBC, make_metadata
    from cabs_rig.recording.recorder import Recorder
    from cabs_rig.scheduler import FakeClock

    clock = FakeClock()
    dbc = default_dbc_path().read_bytes()
    meta = make_metadata(config_hash=cfg.hash(), interface="virtual:test", start_time_ns=clock.epoch_ns(0))
    rec = Recorder(path, metadata=meta, dbc=dbc, attachments=[
        (ATTACHMENT_CONFIG, "application/yaml", yaml.safe_dump(cfg.data, sort_keys=False).encode()),
        (ATTACHMENT_DBC, "text/plain", dbc)])
    channel = f"rec-{os.getpid()}-{next(_channels)}"
    args = argparse.Namespace(interface="virtual", channel=channel, bitrate=None, can_config=None)
    rec.start()
    try:
        res = run_hil(cfg, bus_args=args, faults=[f for s in faults for f in parse_fault(s)],
                      prototype_cfg=prototype_cfg, clock=clock, install_signals=False, recorder=rec)
    finally:
        stats = rec.close()
    assert stats.records_dropped == 0
    return res.summary


_channels = __import__("itertools").count()
