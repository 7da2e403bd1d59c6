"""The log tools (``info``, ``plot``, ``export``, ``runs``, bus playback) on one small
recording made in lockstep, and on every kind of bad input."""

from __future__ import annotations

import argparse
import csv
import gc
import itertools
import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

import can
from cabs_rig import config
from cabs_rig.can.codec import Codec, load_codec
from cabs_rig.cli import main
from cabs_rig.errors import UsageError
from cabs_rig.logtools import add_playback_arguments, playback
from cabs_rig.logtools.player import _schedule, parse_filter
from cabs_rig.recording import layout
from cabs_rig.recording.reader import open_recording

FAULTS = ("bad_crc@0.3+0.0015",)  # two RigMeasurement frames with a bad CRC
_channels = itertools.count()


# --- fixtures ------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One short locked-wheel stop (original brake, 20 km/h, wet) with two injected faults,
    run host and prototype in lockstep on a fake clock; returns (path, run summary)."""
    from cabs_rig.can.codec import default_dbc_path
    from cabs_rig.hil.faults import parse_fault
    from cabs_rig.hil.runner import run_hil
    from cabs_rig.hil.scheduler import FakeClock
    from cabs_rig.recording.recorder import Recorder

    path = tmp_path_factory.mktemp("logtools") / "run.mcap"
    cfg = config.load(None, ["system=original", "test.initial_speed_kmh=20"])
    clock = FakeClock()
    dbc = default_dbc_path().read_bytes()
    faults = [f for s in FAULTS for f in parse_fault(s)]
    meta = layout.make_metadata(config_hash=cfg.hash(), interface="virtual:logtools", start_time_ns=clock.epoch_ns(0),
                                test_id="LT-1", extra={"faults": " ".join(str(f) for f in faults)})
    rec = Recorder(path, metadata=meta, dbc=dbc, attachments=[
        (layout.ATTACHMENT_CONFIG, layout.MEDIA_TYPE_YAML, yaml.safe_dump(cfg.data, sort_keys=False).encode()),
        (layout.ATTACHMENT_DBC, layout.MEDIA_TYPE_DBC, dbc)])
    rec.start()
    try:
        res = run_hil(cfg, bus_args=argparse.Namespace(interface="virtual", channel=f"lt-rec-{os.getpid()}",
                                                       bitrate=None, can_config=None),
                      faults=faults, clock=clock, install_signals=False, recorder=rec)
    finally:
        stats = rec.close()
    assert stats.ok and res.exit_code == 0
    return path, res.summary


def rewrite(src: Path, dst: Path, *, attachment: Callable[[str, bytes], bytes | None] = lambda n, d: d,
            metadata: Callable[[str, dict[str, str]], dict[str, str]] = lambda n, m: m,
            chunk_size: int = 1024 * 1024) -> Path:
    """A copy of ``src`` through mcap's own reader and writer, attachments and metadata
    passed through the callbacks (``None`` drops an attachment)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as g:
        r = make_reader(f)
        s = r.get_summary()
        w = Writer(g, chunk_size=chunk_size)
        w.start(profile="", library="test rewrite")
        sids = {sid: w.register_schema(sc.name, sc.encoding, sc.data) for sid, sc in s.schemas.items()}
        cids = {cid: w.register_channel(ch.topic, ch.message_encoding, sids.get(ch.schema_id, 0), ch.metadata)
                for cid, ch in s.channels.items()}
        for md in r.iter_metadata():  # metadata and attachments first, as the recorder writes them
            w.add_metadata(md.name, metadata(md.name, dict(md.metadata)))
        for a in r.iter_attachments():
            data = attachment(a.name, bytes(a.data))
            if data is not None:
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, data)
        for _, ch, m in r.iter_messages(log_time_order=False):
            w.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return dst


def foreign_mcap(path: Path) -> Path:
    """An MCAP file another program wrote: its own topics, no cabs-rig metadata."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="someone else")
        sid = w.register_schema("pose", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/robot/pose", "json", sid)
        for i in range(10):
            w.add_message(cid, i * 1000, json.dumps({"x": i}).encode(), i * 1000)
        w.add_metadata("robot", {"name": "r2"})
        w.finish()
    return path


@pytest.fixture(scope="session")
def bad(recorded: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every kind of bad input, made from the good recording."""
    src, _ = recorded
    d = tmp_path_factory.mktemp("bad")
    data = src.read_bytes()
    out = {}
    (d / "text.mcap").write_text("time,id,data\n1.0,100,00\n")
    out["not_mcap"] = d / "text.mcap"
    (d / "empty.mcap").write_bytes(b"")
    out["empty"] = d / "empty.mcap"
    # A killed recording: the writer ends a chunk every 0.5 s of wall time, and a lockstep
    # run takes about one, so the copy is re-chunked finely (same records) before it is cut
    # at 60 %: the cut then always lands among the data, not in the summary.
    fine = rewrite(src, d / "fine.mcap", chunk_size=64 * 1024).read_bytes()
    (d / "cut.mcap").write_bytes(fine[: len(fine) * 3 // 5])
    out["truncated"] = d / "cut.mcap"
    (d / "cut_early.mcap").write_bytes(data[:200])  # killed before its metadata reached the disk
    out["cut_early"] = d / "cut_early.mcap"
    out["foreign"] = foreign_mcap(d / "foreign.mcap")
    from mcap.reader import make_reader

    with open(src, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    # the largest chunk: every channel is in it, and its middle is surely in its compressed
    # records (a chunk ended by the flush timer may hold a message or two, whose middle is
    # its header: the damage would then not always show)
    ci = max(chunks, key=lambda c: c.chunk_length)
    assert ci.chunk_length > 4096
    mid = ci.chunk_start_offset + ci.chunk_length // 2  # inside a finished file's compressed records
    flipped = bytearray(data)
    flipped[mid:mid + 64] = bytes(b ^ 0xFF for b in flipped[mid:mid + 64])
    (d / "flipped.mcap").write_bytes(bytes(flipped))
    out["damaged_chunk"] = d / "flipped.mcap"
    out["no_dbc"] = rewrite(src, d / "no_dbc.mcap", attachment=lambda n, b: None if n == layout.ATTACHMENT_DBC else b)
    out["bad_dbc"] = rewrite(src, d / "bad_dbc.mcap", attachment=lambda n, b: b"BO_ garbage \xff\x00" if
                             n == layout.ATTACHMENT_DBC else b)
    out["no_config"] = rewrite(src, d / "no_config.mcap",
                               attachment=lambda n, b: None if n == layout.ATTACHMENT_CONFIG else b)
    out["bad_config"] = rewrite(src, d / "bad_config.mcap", attachment=lambda n, b: b"system: [cabs\n  road: {"
                                if n == layout.ATTACHMENT_CONFIG else b)
    return out


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def chan() -> str:
    return f"lt-{os.getpid()}-{next(_channels)}"


def recorded_frames(path: Path, topics: tuple[str, ...] = (layout.TOPIC_CAN_TX, layout.TOPIC_CAN_RX)) -> list[dict]:
    """Frames as the package's own reader gives them, stable-sorted by timestamp."""
    out = [dict(m, rx=t == layout.TOPIC_CAN_RX) for t, _, m in open_recording(path).messages(list(topics))]
    return sorted(out, key=lambda m: m["timestamp_ns"])


# --- info ----------------------------------------------------------------------------------


def test_info_reports_the_run(recorded: tuple[Path, dict[str, Any]], capsys: pytest.CaptureFixture[str]) -> None:
    path, s = recorded
    code, out, err = run_cli(capsys, "info", str(path), "--json")
    assert code == 0 and err == ""
    i = json.loads(out)
    rec = open_recording(path)
    assert i["test_id"] == "LT-1" and i["system"] == "original" and i["road"] == "wet"
    assert i["initial_speed_kmh"] == 20 and i["truncated"] is False and i["warnings"] == []
    assert i["channels"] == rec.channels()
    assert i["frames"]["tx"] == rec.channels()[layout.TOPIC_CAN_TX]
    assert i["frames"]["rx"] == rec.channels()[layout.TOPIC_CAN_RX]
    assert i["duration_s"] == pytest.approx((rec.end_ns - rec.start_ns) / 1e9)
    o = i["outcome"]
    # the host's own summary of the same run: distance, lock verdict and lock time agree
    assert o["stopped"] and o["stop_distance_m"] == pytest.approx(s["stop_distance_m"], abs=1e-9)
    assert o["wheel_locked"] is True and s["wheel_locked"] is True
    assert o["lock_time_s"] == pytest.approx(s["lock_time_s"], abs=1.5e-3)
    assert o["stop_time_s"] == pytest.approx(s["stop_time_s"], abs=1.5e-3)
    assert o["peak_skid_ratio"] == pytest.approx(s["peak_skid_ratio"], abs=1e-9)
    assert o["exit_reason"] == "done" and o["end_phase"] == "done"
    assert [e["phase"] for e in i["events"]] == ["armed", "running", "stopping", "done"]
    lp = i["loop"]
    assert lp["cycles"] == s["loop"]["cycles"] and lp["missed_cycles"] == s["loop"]["missed_cycles"] == 0
    assert lp["lateness_p99_us"] == pytest.approx(s["loop"]["lateness_p99_us"])
    assert lp["lateness_max_us"] == pytest.approx(s["loop"]["lateness_max_us"])
    meas = i["frames"]["by_message"]["RigMeasurement"]
    assert meas["bad_crc"] == s["e2e"]["RigMeasurement"]["bad_crc"] == 2
    assert any(f.startswith("injected: bad_crc@0.3") for f in i["faults"])
    assert any("RigMeasurement: 2 bad CRCs" in f for f in i["faults"])
    assert i["attachments"] == {layout.ATTACHMENT_CONFIG: "ok", layout.ATTACHMENT_DBC: "ok"}

    code, out, _ = run_cli(capsys, "info", str(path))
    assert code == 0
    assert "LT-1" in out and "wheel LOCKED" in out and f"stopped in {s['stop_distance_m']:.2f} m" in out


def test_indexed_read_matches_the_reader(recorded: tuple[Path, dict[str, Any]]) -> None:
    from cabs_rig.logtools.source import open_log

    path, _ = recorded
    log = open_log(path)
    topics = [layout.TOPIC_HOST_STATE, layout.TOPIC_CAN_RX, layout.signals_topic("RigStatus")]
    assert list(log.messages(topics)) == list(open_recording(path).messages(topics))
    assert log.last(layout.TOPIC_HOST_STATE) == list(open_recording(path).messages(layout.TOPIC_HOST_STATE))[-1][1:]


# --- runs ----------------------------------------------------------------------------------


def test_runs_lists_newest_first_and_damaged_files(recorded: tuple[Path, dict[str, Any]], bad: dict[str, Path],
                                                   tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, s = recorded
    folder = tmp_path / "runs"
    folder.mkdir()
    shutil.copy(path, folder / "a.mcap")
    rewrite(path, folder / "b.mcap", metadata=lambda n, m: dict(m, start_time_utc="2026-02-01T00:00:00.000000Z",
                                                                test_id="LT-2") if n == layout.METADATA_NAME else m)
    for name in ("not_mcap", "damaged_chunk", "truncated", "foreign"):
        shutil.copy(bad[name], folder / f"{name}.mcap")
    code, out, err = run_cli(capsys, "runs", str(folder), "--json")
    assert code == 0
    rows = json.loads(out)
    assert len(rows) == 6
    assert [r["test_id"] for r in rows[:3]] == ["LT-2", "LT-1", "LT-1"]  # newest first; the cut copy has LT-1's
    assert all(r["outcome"] is None for r in rows[3:])  # the unreadable ones last
    good = next(r for r in rows if r["path"].endswith("a.mcap"))
    assert good["system"] == "original" and good["road"] == "wet" and good["problem"] is None
    assert good["outcome"]["stop_distance_m"] == pytest.approx(s["stop_distance_m"], abs=1e-9)
    assert good["outcome"]["wheel_locked"] is True and good["outcome"]["exit_reason"] == "done"
    assert any(f.startswith("injected:") for f in good["faults"])
    by = {Path(r["path"]).stem: r for r in rows}
    assert "not an MCAP file" in by["not_mcap"]["problem"] and by["not_mcap"]["outcome"] is None
    assert "damaged" in by["damaged_chunk"]["problem"]
    assert "not a cabs-rig recording" in by["foreign"]["problem"]
    assert by["truncated"]["truncated"] is True and "never finished" in by["truncated"]["problem"]
    code, out, err = run_cli(capsys, "runs", str(folder))
    assert code == 0 and "Traceback" not in out + err
    lines = out.splitlines()
    assert "LT-2" in lines[1] and "LOCKED" in lines[1] and len(lines) == 7


def test_runs_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capsys, "runs", str(tmp_path / "nothing"))
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
    code, out, _ = run_cli(capsys, "runs", str(tmp_path))
    assert code == 0 and "no recordings" in out


# --- plot ----------------------------------------------------------------------------------


def test_plot_writes_a_png(recorded: tuple[Path, dict[str, Any]], tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    from cabs_rig.logtools.plot import plot
    from cabs_rig.logtools.source import open_log

    path, _ = recorded
    png = tmp_path / "fig.png"
    code, out, err = run_cli(capsys, "plot", str(path), "-o", str(png))
    assert code == 0 and err == ""
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    r = plot(open_log(path), tmp_path / "again.png")
    assert r["phases"] == ["idle", "armed", "running", "stopping", "done"] and r["rim_speed"]
    assert r["events"] == 4 and r["panels"] == 6
    code, _, err = run_cli(capsys, "plot", str(path), "-o", str(tmp_path / "new" / "dir.png"))
    assert code == 0 and (tmp_path / "new" / "dir.png").exists()  # the folder is made, as everywhere
    code, _, err = run_cli(capsys, "plot", str(path), "-o", str(tmp_path / "fig.png" / "x.png"))
    assert code == 2 and err.startswith("error: cannot create")


# --- export --------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["asc", "blf", "log", "csv", "trc"])
def test_export_reads_back_with_python_can(recorded: tuple[Path, dict[str, Any]], tmp_path: Path, fmt: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    out = tmp_path / f"frames.{fmt}"
    code, text, err = run_cli(capsys, "export", str(path), "--format", fmt, "-o", str(out))
    assert code == 0 and err == ""
    ref = recorded_frames(path)
    with can.LogReader(out) as reader:
        back = list(reader)
    assert len(back) == len(ref) and f"wrote {len(ref)} frames" in text
    t0_ref, t0_back = ref[0]["timestamp_ns"] / 1e9, back[0].timestamp
    for a, b in zip(ref, back, strict=True):
        assert (b.arbitration_id, b.is_extended_id, b.dlc, bytes(b.data)) == (
            a["arbitration_id"], a["is_extended_id"], a["dlc"], bytes.fromhex(a["data"]))
        if fmt != "csv":  # python-can's CSV has no direction column
            assert b.is_rx == a["rx"]
        if fmt == "asc":  # relative to the first frame, 1 us
            assert abs((b.timestamp - t0_back) - (a["timestamp_ns"] / 1e9 - t0_ref)) < 2e-6
        else:  # absolute; 1 us (log, trc), 1 ns offsets (blf), repr (csv); a float's own ~0.24 us
            assert abs(b.timestamp - a["timestamp_ns"] / 1e9) < 2e-6
    assert sum(not m["rx"] for m in ref) > 0 and sum(m["rx"] for m in ref) > 0


def test_export_signals_csv(recorded: tuple[Path, dict[str, Any]], tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    out = tmp_path / "signals.csv"  # the per-frame layout (the tidy one: tests/test_api.py)
    code, _, err = run_cli(capsys, "export", str(path), "--signals", str(out), "--layout", "frames")
    assert code == 0 and err == ""
    rec = open_recording(path)
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:2] == ["time", "message"]
    assert len(rows) == sum(n for t, n in rec.channels().items() if t.startswith(layout.SIGNALS_PREFIX))
    meas = [r for r in rows if r["message"] == "RigMeasurement"]
    first_t, first = next((t, m) for _, t, m in rec.messages(layout.signals_topic("RigMeasurement")))
    assert meas[0]["time"] == f"{first_t // 10**9}.{first_t % 10**9:09d}"
    assert float(meas[0]["wheel_speed_rad_s"]) == first["wheel_speed_rad_s"]
    assert sum(r["crc_ok"] == "false" for r in meas) == 2
    assert all(r["lever_force_cmd_n"] != "" for r in rows if r["message"] == "HostCommand")
    assert all(r["lever_force_cmd_n"] == "" for r in meas)


def test_export_usage_errors(recorded: tuple[Path, dict[str, Any]], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    for argv in (["export", str(path)], ["export", str(path), "-o", str(tmp_path / "x.bin")],
                 ["export", str(path), "-o", str(tmp_path / "x.mdf")]):
        code, _, err = run_cli(capsys, *argv)
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, argv


def test_mf4_without_asammdf_says_what_to_install(recorded: tuple[Path, dict[str, Any]], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    path, _ = recorded
    monkeypatch.setitem(sys.modules, "asammdf", None)  # import asammdf now raises ImportError
    for argv in (["export", str(path), "-o", str(tmp_path / "x.mf4")],
                 ["export", str(path), "--signals", str(tmp_path / "s.mf4")]):
        code, _, err = run_cli(capsys, *argv)
        assert code == 2 and err == "error: MF4 needs asammdf: pip install 'cabs-rig[mf4]'\n", (argv, err)
        assert not list(tmp_path.glob("*.mf4"))


def test_export_makes_the_folder_and_never_overwrites(recorded: tuple[Path, dict[str, Any]], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    out = tmp_path / "new" / "dir" / "x.asc"
    assert run_cli(capsys, "export", str(path), "-o", str(out))[0] == 0 and out.stat().st_size > 0
    before = out.read_bytes()
    code, _, err = run_cli(capsys, "export", str(path), "-o", str(out))
    assert code == 2 and "exists: give --overwrite" in err and err.count("\n") == 1
    assert out.read_bytes() == before
    assert run_cli(capsys, "export", str(path), "-o", str(out), "--overwrite")[0] == 0


# --- playback ------------------------------------------------------------------------------


def pb_args(channel: str, *argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_playback_arguments(p, bus_arguments=True)
    return p.parse_args(["-c", channel, *argv])


def play(path: Path, *argv: str) -> tuple[dict[str, Any], list[can.Message]]:
    """Play onto a fresh virtual channel and receive on a second bus on it."""
    c = chan()
    with can.Bus(interface="virtual", channel=c) as rx:
        rep = playback(str(path), pb_args(c, *argv))
        got = []
        while (m := rx.recv(timeout=0.0)) is not None:
            got.append(m)
    return rep, got


def check_e2e(codec: Codec, frames: list[can.Message]) -> dict[str, int]:
    """Every DBC frame has a good CRC and its message's counter steps by exactly one."""
    last: dict[int, int] = {}
    counts: dict[str, int] = {}
    for m in frames:
        mc = codec.by_id.get(m.arbitration_id)
        if mc is None or m.is_extended_id:
            continue
        d = mc.decode(bytes(m.data))
        assert d.crc_ok, (mc.name, m)
        if m.arbitration_id in last:
            assert d.counter == (last[m.arbitration_id] + 1) % 15, (mc.name, last[m.arbitration_id], d.counter)
        last[m.arbitration_id] = d.counter
        counts[mc.name] = counts.get(mc.name, 0) + 1
    return counts


def _payload(data: bytes) -> int:
    return int.from_bytes(data, "little") & ~0xFFF  # without CRC (bits 0-7) and counter (8-11)


def test_playback_order_and_restamping(recorded: tuple[Path, dict[str, Any]]) -> None:
    path, _ = recorded
    ref = recorded_frames(path, (layout.TOPIC_CAN_TX,))
    rep, got = play(path, "--rate", "20")
    assert rep["frames_sent"] == len(got) == len(ref) and rep["send_errors"] == 0
    assert [m.arbitration_id for m in got] == [r["arbitration_id"] for r in ref]
    assert [_payload(bytes(m.data)) for m in got] == [_payload(bytes.fromhex(r["data"])) for r in ref]
    counts = check_e2e(load_codec(), got)
    assert counts["HostCommand"] == sum(r["arbitration_id"] == 0x100 for r in ref)
    assert rep["restamped"] and rep["frames_restamped"] == len(ref)
    first = load_codec().decode(0x100, bytes(got[0].data))
    assert first.counter == 0  # fresh counters


def test_playback_filter_and_loop_keep_e2e_valid(recorded: tuple[Path, dict[str, Any]]) -> None:
    path, _ = recorded
    n_host = sum(r["arbitration_id"] == 0x100 for r in recorded_frames(path, (layout.TOPIC_CAN_TX,)))
    rep, got = play(path, "--filter", "100", "--loop", "2", "--rate", "40")
    assert len(got) == rep["frames_sent"] == 2 * n_host and {m.arbitration_id for m in got} == {0x100}
    assert check_e2e(load_codec(), got) == {"HostCommand": 2 * n_host}  # consecutive across the seam
    rep, got = play(path, "--filter", "RoadCommand", "--filter", "100:7FF", "--loop", "2", "--ignore-timestamps",
                    "--gap", "0.00002")
    assert {m.arbitration_id for m in got} == {0x100, 0x130}
    check_e2e(load_codec(), got)


def test_playback_raw_keeps_bytes(recorded: tuple[Path, dict[str, Any]]) -> None:
    path, _ = recorded
    ref = recorded_frames(path, (layout.TOPIC_CAN_RX,))
    rep, got = play(path, "--direction", "rx", "--raw", "--rate", "20")
    assert [bytes(m.data) for m in got] == [bytes.fromhex(r["data"]) for r in ref]
    assert not rep["restamped"] and rep["frames_sent_as_recorded"] == len(ref)
    # re-stamped, the rig's stream is valid again: the two bad CRCs are repaired
    rep, got = play(path, "--direction", "rx", "--rate", "20")
    assert rep["recorded_bad_crc"] == 2 and rep["frames_sent_as_recorded"] == 0
    assert check_e2e(load_codec(), got)["RigMeasurement"] == len(
        [r for r in ref if r["arbitration_id"] == 0x110])


def test_restamper_passes_frames_not_in_the_dbc() -> None:
    from cabs_rig.logtools.player import _Restamper

    codec = load_codec()
    r = _Restamper(codec)
    frame = codec.encode("HostCommand", {"mode": 2, "lever_force_cmd_n": 460.0, "vehicle_speed_m_s": 5.0}, 9)
    assert r(0x7AA, False, b"\x01\x02") is None  # unknown id
    assert r(0x100, True, frame) is None  # extended id 0x100 is not HostCommand
    assert r(0x100, False, frame[:4]) is None  # wrong length
    new = r(0x100, False, frame)
    assert new is not None and codec.decode(0x100, new).counter == 0 and codec.decode(0x100, new).crc_ok
    assert _payload(new) == _payload(frame) and r.restamped == 1 and r.recorded_bad_crc == 0


def test_restamping_agrees_with_the_codec() -> None:
    """Setting counter and CRC in place equals the codec's own encode of the same raw bits
    (bits no signal uses are zero here: the codec writes them as zero, re-stamping keeps
    whatever was recorded)."""
    from cabs_rig.logtools.player import _Restamper

    codec = load_codec()
    rng = np.random.default_rng(7)
    for m in codec.messages.values():
        r = _Restamper(codec)
        used = 0xFFF | sum(sp.raw_na << sp.start for sp in m.signals.values())
        for counter in range(2 * 15):
            word = int.from_bytes(bytes(rng.integers(0, 256, m.length, dtype=np.uint8)), "little") & used
            data = word.to_bytes(m.length, "little")  # any signal bits, a bad CRC and all
            raw = {sp.name: (word >> sp.start) & sp.raw_na for sp in m.signals.values()}
            want = m.encode({}, counter % 15, not_available=m.signal_names, raw_override=raw)
            assert r(m.frame_id, False, data) == want, m.name


@pytest.mark.realtime
def test_playback_timing_with_rate(recorded: tuple[Path, dict[str, Any]], monkeypatch: pytest.MonkeyPatch) -> None:
    path, _ = recorded
    ref = recorded_frames(path, (layout.TOPIC_CAN_TX,))
    rate = 3.0
    collect = gc.collect

    def slow_collect(*args: Any) -> int:  # a large heap's sweep (0.25 s in CI's realtime session)
        time.sleep(0.3)
        return collect(*args)

    monkeypatch.setattr(gc, "collect", slow_collect)  # wall_s is the playback's, not the sweep before it
    rep, got = play(path, "--rate", str(rate))
    expect = np.array([r["timestamp_ns"] for r in ref], dtype=float) / 1e9
    expect = (expect - expect[0]) / rate
    actual = np.array([m.timestamp for m in got])  # the virtual bus stamps time.time() at send
    off = actual - expect
    err = np.abs(off - np.median(off))  # against the schedule, whatever the first frame's own lateness
    assert rep["pass_length_s"] == pytest.approx(expect[-1], abs=1e-5)  # offsets are whole ns
    assert np.percentile(err, 95) < 2e-3 and np.median(err) < 2e-4
    t = rep["timing_error_us"]
    assert t["p50"] is not None and t["p50"] <= t["p99"] <= t["max"] and t["p99"] < 2000
    assert rep["wall_s"] == pytest.approx(expect[-1], abs=0.2)


def test_playback_schedule_semantics() -> None:
    ts = np.array([0, 1_000_000, 1_000_000, 6_001_000_000, 6_002_000_000], dtype=np.int64)

    def opt(**kw: Any) -> dict[str, Any]:
        return {"rate": 1.0, "gap": 0.0, "skip": None, "ignore": False, **kw}

    off, pause = _schedule(ts, opt())
    assert off.tolist() == ts.tolist() and pause == 1_000_000  # median gap keeps the period at the seam
    off, _ = _schedule(ts, opt(rate=2.0))
    assert off.tolist() == (ts // 2).tolist()
    off, _ = _schedule(ts, opt(skip=0.5))  # the 6 s pause is shortened to 0.5 s
    assert off.tolist() == [0, 1_000_000, 1_000_000, 501_000_000, 502_000_000]
    off, _ = _schedule(ts, opt(gap=0.0002))  # at least 0.2 ms between frames
    assert off.tolist() == [0, 1_000_000, 1_200_000, 6_001_000_000, 6_002_000_000]
    off, pause = _schedule(ts, opt(ignore=True, gap=0.0001))
    assert off.tolist() == [0, 100_000, 200_000, 300_000, 400_000] and pause == 100_000
    assert parse_filter("110:7F0", None) == (0x110, 0x7F0) and parse_filter("0x100", None) == (0x100, 0x1FFFFFFF)
    with pytest.raises(UsageError):
        parse_filter("HostCommand", None)


def test_playback_refuses_hardware_without_arm_and_bad_options(recorded: tuple[Path, dict[str, Any]],
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    with pytest.raises(UsageError, match="--arm"):
        playback(str(path), pb_args("can0", "-i", "socketcan"))
    with pytest.raises(UsageError, match="--arm"):
        playback(str(path), pb_args("x", "--can-config"))
    for argv in (("--rate", "0"), ("--loop", "0"), ("--gap", "-1"), ("--skip", "0"), ("--filter", "zz")):
        with pytest.raises(UsageError):
            playback(str(path), pb_args(chan(), *argv))
    code, _, err = run_cli(capsys, "replay", str(path), "--bus", "-i", "socketcan", "-c", "can0")
    assert code == 2 and "--arm" in err and err.count("\n") == 1


# --- bad input, every tool -----------------------------------------------------------------

FATAL = {
    "not_mcap": "not an MCAP file",
    "empty": "is empty",
    "cut_early": "not a cabs-rig recording",
    "foreign": "not a cabs-rig recording",
    "damaged_chunk": "damaged",
}


def _tools(f: Path, tmp: Path, channel: str) -> dict[str, list[str]]:
    return {
        "info": ["info", str(f), "--json"],
        "plot": ["plot", str(f), "-o", str(tmp / "p.png")],
        "export": ["export", str(f), "-o", str(tmp / "x.asc")],
        "signals": ["export", str(f), "--signals", str(tmp / "s.csv")],
        "playback": ["replay", str(f), "--bus", "-c", channel, "--rate", "50"],
    }


@pytest.mark.parametrize("kind", sorted(FATAL))
def test_bad_file_is_one_line_and_exit_2(bad: dict[str, Path], kind: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    for tool, argv in _tools(bad[kind], tmp_path, chan()).items():
        code, out, err = run_cli(capsys, *argv)
        assert code == 2, (tool, kind, err)
        assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, (tool, err)
        assert FATAL[kind] in err, (tool, err)


def _warnings(err: str, out: str = "", tool: str = "") -> list[str]:
    """The warning lines on stderr; for playback (whose report the replay command prints
    as JSON) the report's ``warnings``."""
    lines = err.splitlines()
    assert all(line.startswith("warning: ") for line in lines), err
    if tool == "playback":
        lines += json.loads(out)["warnings"]
    return lines


def test_truncated_file_gives_a_partial_result(bad: dict[str, Path], recorded: tuple[Path, dict[str, Any]],
                                               tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    full = open_recording(recorded[0]).channels()
    for tool, argv in _tools(bad["truncated"], tmp_path, chan()).items():
        code, out, err = run_cli(capsys, *argv)
        assert code == 0, (tool, err)
        assert any("never finished" in w for w in _warnings(err, out, tool)), (tool, err)
        if tool == "info":
            i = json.loads(out)
            assert i["truncated"] and 0 < i["frames"]["tx"] < full[layout.TOPIC_CAN_TX]
            assert i["outcome"]["exit_reason"] == "incomplete"
        if tool == "export":
            n = sum(1 for _ in can.LogReader(tmp_path / "x.asc"))
            assert 0 < n < full[layout.TOPIC_CAN_TX] + full[layout.TOPIC_CAN_RX]


@pytest.mark.parametrize("kind", ["no_dbc", "bad_dbc"])
def test_missing_or_damaged_dbc(bad: dict[str, Path], kind: str, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    word = "has no cabs_rig.dbc" if kind == "no_dbc" else "cabs_rig.dbc attachment is damaged"
    results = {tool: run_cli(capsys, *argv) for tool, argv in _tools(bad[kind], tmp_path, chan()).items()}
    code, out, err = results["info"]
    assert code == 0 and any(word in w for w in _warnings(err))
    assert json.loads(out)["attachments"][layout.ATTACHMENT_DBC] == "missing or damaged"
    for tool in ("plot", "export", "signals"):  # these need no DBC: the frames and signals are recorded
        assert results[tool][0] == 0, (tool, results[tool][2])
    code, _, err = results["playback"]  # re-stamping needs the recording's DBC
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1 and "--raw" in err
    rep, got = play(bad[kind], "--raw", "--rate", "50")
    assert rep["frames_sent"] == len(got) > 0 and any(word in w for w in rep["warnings"])


@pytest.mark.parametrize("kind", ["no_config", "bad_config"])
def test_missing_or_damaged_config(bad: dict[str, Path], kind: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    word = "has no config.yaml" if kind == "no_config" else "config.yaml attachment is damaged"
    results = {tool: run_cli(capsys, *argv) for tool, argv in _tools(bad[kind], tmp_path, chan()).items()}
    code, out, err = results["info"]
    assert code == 0 and any(word in w for w in _warnings(err))
    i = json.loads(out)
    assert i["system"] is None and i["outcome"]["wheel_locked"] is True  # the outcome needs no config
    code, _, err = results["plot"]
    warns = _warnings(err)
    assert code == 0 and any(word in w for w in warns) and any("rim speed not plotted" in w for w in warns)
    for tool in ("export", "signals", "playback"):
        assert results[tool][0] == 0, (tool, results[tool][2])
