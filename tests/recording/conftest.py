"""Fixtures of the recording tests: the DBC and a codec (the leak guard is in tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cabs_rig.can.codec import Codec, default_dbc_path, load_codec


@pytest.fixture(scope="session")
def dbc_bytes() -> bytes:
    return default_dbc_path().read_bytes()


@pytest.fixture(scope="session")
def codec() -> Codec:
    return load_codec()


@pytest.fixture()
def out(tmp_path: Path) -> Path:
    return tmp_path / "run.mcap"
