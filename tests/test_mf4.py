"""MF4 export: the raw frames (python-can's MF4 writer, the DBC attached) and the decoded
signals (one channel group per message, with units), read back with asammdf and python-can
and compared with the recording frame for frame and sample for sample, every message of the
DBC; the file starts at the recording's start."""

from __future__ import annotations

import importlib
import importlib.util
import math

import numpy as np
import pytest

from cabs_rig.can.codec import default_dbc_path, load_codec
from cabs_rig.cli import main
from cabs_rig.logtools.export import frames
from cabs_rig.logtools.source import open_log
from cabs_rig.recording import layout

pytestmark = pytest.mark.skipif(importlib.util.find_spec("asammdf") is None, reason="needs asammdf (the mf4 extra)")
CODEC = load_codec()


@pytest.fixture(scope="module")
def recording(stop_20kmh):
    return stop_20kmh  # the session's 20 km/h lockstep stop (tests/conftest.py)


def _asammdf():
    """asammdf, imported by the test that reads with it (tests/conftest.py defers it, as the
    command line does: half a second of every worker's start)."""
    return importlib.import_module("asammdf")


def test_raw_frames_round_trip_through_mf4(recording, tmp_path, capsys):
    from cabs_rig.can.mf4 import mf4_module

    MF4Reader = mf4_module().MF4Reader  # noqa: N806 - python-can's class

    out = tmp_path / "logs" / "run.mf4"
    assert main(["export", str(recording), "--format", "mf4", "-o", str(out)]) == 0
    assert "(mf4)" in capsys.readouterr().out
    log = open_log(recording)
    want = list(frames(log))
    with MF4Reader(str(out)) as reader:
        got = list(reader)
    assert len(got) == len(want) > 1000
    for a, b in zip(want, got, strict=True):
        assert (a.arbitration_id, a.is_extended_id, a.dlc, bytes(a.data)) == (b.arbitration_id, b.is_extended_id,
                                                                             b.dlc, bytes(b.data))
        assert a.is_rx == b.is_rx
        assert abs(a.timestamp - b.timestamp) <= 1e-6
    # every message of the DBC is there
    assert {m.arbitration_id for m in got} == set(CODEC.by_id)
    mdf = _asammdf().MDF(str(out))
    try:
        # the file starts at the recording's start, and holds the DBC
        assert mdf.header.start_time.timestamp() == pytest.approx(log.start_ns / 1e9, abs=1e-6)
        assert any(bytes(mdf.extract_attachment(i)[0]) == default_dbc_path().read_bytes()
                   for i in range(len(mdf.attachments)))
    finally:
        mdf.close()


def test_decoded_signals_round_trip_through_mf4(recording, tmp_path):
    out = tmp_path / "signals.mf4"
    assert main(["export", str(recording), "--signals", str(out)]) == 0
    log = open_log(recording)
    t0 = log.start_ns
    mdf = _asammdf().MDF(str(out))
    try:
        assert mdf.header.start_time.timestamp() == pytest.approx(t0 / 1e9, abs=1e-6)
        groups = {g.channel_group.acq_name: i for i, g in enumerate(mdf.groups)}
        assert set(groups) == set(CODEC.messages)  # every message of the DBC, a group each
        for name, gi in groups.items():
            rows = [(t, m) for _, t, m in log.messages([layout.signals_topic(name)]) if isinstance(m, dict)]
            spec = CODEC.message(name)
            for sig in spec.signals:
                s = mdf.get(sig, group=gi)
                assert s.unit == (spec.signal(sig).unit or "")
                assert len(s.samples) == len(rows)
                times = np.array([(t - t0) / 1e9 for t, _ in rows])
                assert np.max(np.abs(s.timestamps - times)) <= 1e-6
                want = np.array([float(m[sig]) if isinstance(m.get(sig), (int, float)) else math.nan
                                 for _, m in rows])
                assert np.array_equal(np.isnan(want), np.isnan(s.samples))
                ok = ~np.isnan(want)
                assert np.array_equal(want[ok], s.samples[ok]), (name, sig)
    finally:
        mdf.close()


def test_mf4_without_asammdf_is_one_line(recording, tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "asammdf", None)
    assert main(["export", str(recording), "--signals", str(tmp_path / "s.mf4")]) == 2
    assert capsys.readouterr().err.strip() == "error: MF4 needs asammdf: pip install 'cabs-rig[mf4]'"


def test_the_command_line_imports_asammdf_only_to_write_mf4(tmp_path):
    """``import can`` imports asammdf and pandas when asammdf is installed (half a second): the
    command line defers it (cabs_rig.can.mf4) until export writes MF4, which then works; a
    library user's ``import can`` is python-can's own."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    rec = Path(__file__).resolve().parent / "data" / "recording-0.1.0-lockstep.mcap"
    code = ("import contextlib, io, json, sys\n"
            "from cabs_rig import cli\n"
            "out = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n"
            f"    a = cli.main(['export', {str(rec)!r}, '-o', {str(tmp_path / 'f.asc')!r}])\n"
            "    from cabs_rig.can.bus import open_bus\n"  # python-can's buses, as run opens them
            "    with open_bus(channel='mf4-later'):\n"
            "        before = [m for m in ('can', 'asammdf', 'pandas') if m in sys.modules]\n"
            f"    b = cli.main(['export', {str(rec)!r}, '--format', 'mf4', '-o', {str(tmp_path / 'f.mf4')!r}])\n"
            "from can.io.mf4 import MF4Reader\n"
            f"with MF4Reader({str(tmp_path / 'f.mf4')!r}) as r:\n"
            "    n = sum(1 for _ in r)\n"
            "print(json.dumps([a, b, before, 'asammdf' in sys.modules, n]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    a, b, before, after, n = json.loads(r.stdout.strip().splitlines()[-1])
    assert (a, b) == (0, 0) and before == ["can"] and after
    assert n == len(list(frames(open_log(rec)))) > 1000
    lib = "import sys, cabs_rig, cabs_rig.api, can; print('asammdf' in sys.modules)"
    lib = subprocess.run([sys.executable, "-c", lib], capture_output=True, text=True, timeout=120, check=True)
    assert lib.stdout.split() == ["True"]
