"""Shared fixtures: the packaged config, the paper's studies (run once), a thread-leak guard."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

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


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Fail a test that leaves a thread running (numba's pool threads are not Python threads)."""
    before = set(threading.enumerate())
    yield
    leaked = [t for t in threading.enumerate() if t not in before and t.is_alive()]
    for t in leaked:
        t.join(timeout=1.0)
    leaked = [t for t in leaked if t.is_alive()]
    assert not leaked, f"test leaked threads: {leaked}"
