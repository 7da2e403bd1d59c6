"""Fixtures of the recording tests: the DBC, a codec, and a guard against leaked processes."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from cabs_rig.can.codec import Codec, default_dbc_path, load_codec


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
def no_leaked_processes() -> Iterator[None]:
    """Fail a test that leaves a child process (a writer not reaped) behind."""
    before = child_pids()
    yield
    leaked = child_pids() - before
    assert not leaked, f"test left child processes: {sorted(leaked)}"


@pytest.fixture(scope="session")
def dbc_bytes() -> bytes:
    return default_dbc_path().read_bytes()


@pytest.fixture(scope="session")
def codec() -> Codec:
    return load_codec()


@pytest.fixture()
def out(tmp_path: Path) -> Path:
    return tmp_path / "run.mcap"
