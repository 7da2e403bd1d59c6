"""Fixtures of the CAN tests: fail any test that leaks a python-can bus or a thread."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
from can.interfaces import virtual


@pytest.fixture(autouse=True)
def no_leaked_bus_or_thread() -> Iterator[None]:
    """Fail a test that leaves a virtual channel open or a thread running.

    python-can keeps every open virtual bus in ``virtual.channels`` until ``shutdown()``
    (its own test suite checks the same); a periodic sender or notifier left running
    shows up as an extra thread.
    """
    threads_before = set(threading.enumerate())
    with virtual.channels_lock:
        channels_before = {k: len(v) for k, v in virtual.channels.items()}
    yield
    with virtual.channels_lock:
        channels_after = {k: len(v) for k, v in virtual.channels.items()}
    new_threads = [t for t in threading.enumerate() if t not in threads_before]
    for t in new_threads:
        t.join(timeout=1.0)  # one that is just finishing is not a leak
    leaked_threads = [t for t in new_threads if t.is_alive()]
    assert channels_after == channels_before, f"virtual CAN bus left open: {channels_after}"
    assert not leaked_threads, f"thread left running: {leaked_threads}"
