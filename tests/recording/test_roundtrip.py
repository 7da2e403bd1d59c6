"""Every channel kind through the real writer process, read back with mcap's own reader."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from recording_schema_rules import assert_foxglove_reads, without_nulls

from cabs_rig.can.codec import BrakeSystem, Codec, FaultBit, HostMode, RigState
from cabs_rig.recording import layout
from cabs_rig.recording.reader import open_recording
from cabs_rig.recording.recorder import Recorder

T0 = 1_765_000_000_123_456_789  # ns since the epoch, beyond 2**53 on purpose
CONFIG = b"system: cabs\ntest:\n  lever_force_n: 460\n"


def _metadata() -> dict[str, str]:
    return layout.make_metadata(config_hash="ab" * 32, interface="virtual:test", start_time_ns=T0,
                                test_id="T-17", unit_serial="SN 0042", operator="A. Tester")


def _frames(codec: Codec) -> list[tuple[str, str, int, bool, bytes]]:
    """(direction, expected name or None, id, extended, data) of one frame of each kind."""
    m = codec.message("RigMeasurement")
    meas = m.encode({"host_counter_applied": 3, "wheel_speed_rad_s": 45.5, "tyre_force_n": 3500.0,
                     "pressure1_bar": 80.0}, 7, not_available=["pressure2_bar"], allow_out_of_range=True)
    return [
        ("tx", "HostCommand", 0x100, False, codec.encode("HostCommand", {
            "mode": HostMode.RUN, "lever_force_cmd_n": 460.0, "vehicle_speed_m_s": 16.667}, 1)),
        ("rx", "RigMeasurement", 0x110, False, meas),
        ("rx", "RigStatus", 0x120, False, codec.encode("RigStatus", {
            "rig_state": RigState.FAULT, "lever_force_n": 12.5, "cbd_temp_c": 85.0,
            "fault_bits": FaultBit.COMMAND_TIMEOUT | FaultBit.OVERPRESSURE}, 2)),
        ("tx", "RoadCommand", 0x130, False, codec.encode("RoadCommand", {
            "peak_slip": 0.12, "peak_mu": 0.9, "locked_mu": 0.7}, 0)),
        ("rx", "RigInfo", 0x140, False, codec.encode("RigInfo", {
            "brake_system": BrakeSystem.EABS, "simulated": 1, "config_hash": 1234, "dbc_hash": 4321,
            "sw_version_major": 0,
            "sw_version_minor": 1, "sw_version_patch": 0}, 4)),
        ("rx", None, 0x7AA, False, b"\x01\x02\x03"),  # not in the DBC
        ("rx", None, 0x100, True, b"\xff" * 6),  # extended id 0x100 is not HostCommand
        ("rx", "HostCommand", 0x100, False, b"\x00\x01"),  # known id, wrong length: raw only
    ]


RECORDS = {
    layout.TOPIC_HOST_STATE: {"vehicle_speed_m_s": 16.6, "distance_m": 0, "stopped": False, "mode": "run",
                              "nan_value": math.nan, "pending": None},
    layout.TOPIC_LOOP_TIMING: {"cycle": 1, "lateness_us": 12.5, "missed": 0, "np_value": np.float32(1.5),
                               "np_int": np.int64(7)},
    layout.TOPIC_SUPERVISOR_EVENTS: {"event": "arm", "from": "idle", "to": "armed", "detail": {"why": "start"}},
    layout.TOPIC_HOST_INPUT: {"rx": {"wheel_speed_rad_s": 45.5, "tyre_force_n": None},
                              "profile": [{"t_s": 0.0, "f": 1.0}, {"t_s": 1.0, "g": "x"}],
                              "sizes": [1, 2.5], "empty": [], "mixed": [1, "a"]},
    "/my/new_channel": {"anything": [True, False]},
}


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, codec: Codec, dbc_bytes: bytes) -> Path:
    path = tmp_path_factory.mktemp("rt") / "rt.mcap"
    rec = Recorder(path, metadata=_metadata(), dbc=dbc_bytes,
                   attachments=[(layout.ATTACHMENT_CONFIG, layout.MEDIA_TYPE_YAML, CONFIG),
                                (layout.ATTACHMENT_DBC, layout.MEDIA_TYPE_DBC, dbc_bytes)])
    with rec:
        for cycle in range(3):
            t = T0 + cycle * 1_000_000
            for i, (direction, _, fid, ext, data) in enumerate(_frames(codec)):
                rec.frame(direction, t + i, fid, ext, len(data), data)
            for topic, msg in RECORDS.items():
                rec.record(topic, t + 100, msg)
            rec.flush_cycle()
    stats = rec.stats
    assert stats is not None and stats.ok, stats
    assert stats.records_sent == 3 * (8 + len(RECORDS))
    # per cycle: 8 raw frames, 5 signals messages (one per DBC message), the records
    assert stats.messages_written == 3 * (8 + 5 + len(RECORDS))
    assert stats.bytes_written == path.stat().st_size
    return path


def _read_all(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(ch.topic, sc, m) for sc, ch, m in reader.iter_messages(log_time_order=False)]
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return summary, msgs, attachments, metadata


def test_raw_frames_hex_names_and_integer_ns_times(recording: Path, codec: Codec) -> None:
    _, msgs, _, _ = _read_all(recording)
    frames = _frames(codec)
    for cycle in range(3):
        for topic in (layout.TOPIC_CAN_TX, layout.TOPIC_CAN_RX):
            got = [json.loads(m.data) | {"_log": m.log_time, "_pub": m.publish_time}
                   for t, _, m in msgs if t == topic and json.loads(m.data)["timestamp_ns"] // 1_000_000
                   == (T0 + cycle * 1_000_000) // 1_000_000]
            want = [(i, f) for i, f in enumerate(frames) if f[0] == topic[-2:]]
            assert len(got) == len(want)
            for g, (i, (_, name, fid, ext, data)) in zip(got, want, strict=True):
                t = T0 + cycle * 1_000_000 + i
                assert g == {"timestamp_ns": t, "arbitration_id": fid, "is_extended_id": ext, "dlc": len(data),
                             "data": data.hex(), "name": name, "_log": t, "_pub": t}
                assert isinstance(g["_log"], int)


def test_signals_with_value_table_names(recording: Path) -> None:
    _, msgs, _, _ = _read_all(recording)
    by_topic: dict[str, list[dict]] = {}
    for topic, _, m in msgs:
        by_topic.setdefault(topic, []).append(json.loads(m.data))
    assert {t for t in by_topic if t.startswith(layout.SIGNALS_PREFIX)} == {
        "/signals/HostCommand", "/signals/RigMeasurement", "/signals/RigStatus", "/signals/RoadCommand",
        "/signals/RigInfo"}
    hc = by_topic["/signals/HostCommand"][0]
    assert hc["mode"] == 2 and hc["mode_name"] == "run"
    assert hc["lever_force_cmd_n"] == pytest.approx(460.0) and hc["counter"] == 1 and hc["crc_ok"] is True
    assert hc["not_available"] == [] and hc["out_of_range"] == []
    rm = by_topic["/signals/RigMeasurement"][0]
    assert rm["pressure2_bar"] is None and rm["not_available"] == ["pressure2_bar"]
    assert rm["tyre_force_n"] == pytest.approx(3500.0) and rm["out_of_range"] == ["tyre_force_n"]
    rs = by_topic["/signals/RigStatus"][0]
    assert rs["rig_state"] == 4 and rs["rig_state_name"] == "fault"
    assert rs["fault_bits"] == 9 and rs["fault_bits_names"] == ["command_timeout", "overpressure"]
    assert by_topic["/signals/RigInfo"][0]["brake_system_name"] == "eabs"
    # three cycles, one HostCommand each: the wrong-length frame of its id has no signals
    assert len(by_topic["/signals/HostCommand"]) == 3


def test_json_records_as_given(recording: Path) -> None:
    _, msgs, _, _ = _read_all(recording)
    got = {t: json.loads(m.data) for t, _, m in msgs if t in RECORDS}
    assert got[layout.TOPIC_HOST_STATE] == {**RECORDS[layout.TOPIC_HOST_STATE], "nan_value": None}
    assert got[layout.TOPIC_LOOP_TIMING] == {"cycle": 1, "lateness_us": 12.5, "missed": 0, "np_value": 1.5,
                                            "np_int": 7}
    assert got[layout.TOPIC_HOST_INPUT] == RECORDS[layout.TOPIC_HOST_INPUT]
    assert got["/my/new_channel"] == {"anything": [True, False]}


def test_a_jsonschema_on_every_channel_that_foxglove_reads_and_messages_meet(recording: Path) -> None:
    summary, msgs, _, _ = _read_all(recording)
    assert summary is not None
    schema_ids = set()
    for ch in summary.channels.values():
        assert ch.message_encoding == "json"
        schema = summary.schemas[ch.schema_id]
        assert schema.encoding == "jsonschema" and schema.name == layout.schema_name(ch.topic)
        schema_ids.add(ch.schema_id)
        parsed = json.loads(schema.data)
        jsonschema.Draft202012Validator.check_schema(parsed)
        assert_foxglove_reads(parsed)
    assert len(schema_ids) == len(summary.channels)  # one schema per channel
    for _, schema, m in msgs:  # any field may be null: the types say what it is otherwise
        jsonschema.validate(without_nulls(json.loads(m.data)), json.loads(schema.data))


def test_inferred_schemas_are_permissive(recording: Path) -> None:
    rec = open_recording(recording)
    state = rec.schema(layout.TOPIC_HOST_STATE)
    assert state is not None and state["type"] == "object" and state["additionalProperties"] is True
    props = state["properties"]
    assert props["vehicle_speed_m_s"] == {"type": "number"}
    assert props["distance_m"] == {"type": "number"}  # an int now may be a float later
    assert props["stopped"] == {"type": "boolean"} and props["mode"] == {"type": "string"}
    assert "pending" not in props and props["nan_value"] == {"type": "number"}  # None: type unknown
    later = {"vehicle_speed_m_s": 3, "distance_m": 1.5, "mode": "safe", "pending": [1], "new_key": {"x": 1}}
    jsonschema.validate(later, state)
    inp = rec.schema(layout.TOPIC_HOST_INPUT)
    assert inp is not None
    assert inp["properties"]["profile"]["items"]["properties"].keys() == {"t_s", "f", "g"}
    assert inp["properties"]["sizes"] == {"type": "array", "items": {"type": "number"}}
    assert "mixed" not in inp["properties"] and "empty" not in inp["properties"]


def test_attachments_metadata_compression(recording: Path, dbc_bytes: bytes) -> None:
    summary, _, attachments, metadata = _read_all(recording)
    assert summary is not None
    assert attachments[layout.ATTACHMENT_CONFIG].data == CONFIG
    assert attachments[layout.ATTACHMENT_CONFIG].media_type == "application/yaml"
    assert attachments[layout.ATTACHMENT_DBC].data == dbc_bytes
    assert attachments[layout.ATTACHMENT_DBC].media_type == "text/plain"
    meta = metadata[layout.METADATA_NAME]
    from cabs_rig import __version__

    assert meta == {"software_version": __version__, "layout_version": "1", "config_hash": "ab" * 32,
                    "interface": "virtual:test", "start_time_utc": "2025-12-06T05:46:40.123456Z",
                    "test_id": "T-17", "unit_serial": "SN 0042", "operator": "A. Tester"}
    assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
    assert sum(c.compressed_size for c in summary.chunk_indexes) < sum(
        c.uncompressed_size for c in summary.chunk_indexes)


def test_our_reader_agrees(recording: Path, dbc_bytes: bytes) -> None:
    rec = open_recording(recording)
    assert rec.indexed and not rec.truncated
    assert rec.metadata["test_id"] == "T-17"
    assert rec.attachment(layout.ATTACHMENT_DBC) == dbc_bytes and rec.attachment("nope") is None
    assert rec.attachment_names == [layout.ATTACHMENT_CONFIG, layout.ATTACHMENT_DBC]
    counts = rec.channels()
    assert counts[layout.TOPIC_CAN_TX] == 3 * 2 and counts[layout.TOPIC_CAN_RX] == 3 * 6
    assert counts["/signals/RigStatus"] == 3 and counts[layout.TOPIC_HOST_STATE] == 3
    items = list(rec.messages([layout.TOPIC_LOOP_TIMING]))
    assert [(t, ts) for t, ts, _ in items] == [(layout.TOPIC_LOOP_TIMING, T0 + c * 1_000_000 + 100) for c in range(3)]
    assert items[0][2]["np_int"] == 7
    assert rec.start_ns == T0 and rec.end_ns == T0 + 2_000_000 + 100
    assert sum(1 for _ in rec.messages()) == sum(counts.values())


def test_the_fast_message_adder_writes_the_file_mcaps_own_writes(tmp_path, dbc_bytes, codec, monkeypatch):
    # McapSink adds its messages through writer.MessageAdder (mcap's add_message, packed at
    # once): the same file, byte for byte, as with mcap's own, over several chunks and flushes
    import random

    from cabs_rig.recording import writer as W

    monkeypatch.setattr(W.time, "time_ns", lambda: T0)  # the attachments' times
    frames = _frames(codec)
    files = {}
    for fast in (True, False):
        monkeypatch.setattr(W.MessageAdder, "_checked", None if fast else False)
        sink = W.McapSink(tmp_path / f"{fast}.mcap", metadata=_metadata(), dbc=dbc_bytes, chunk_size=2048,
                          attachments=[(layout.ATTACHMENT_CONFIG, "application/yaml", CONFIG)])
        assert isinstance(getattr(sink._add_message, "__self__", None), W.MessageAdder) is fast
        r = random.Random(4)
        for k in range(600):
            t = T0 + k * 1_000_000 - r.randrange(3) * 400_000  # now and then out of order
            for direction, _, fid, ext, data in frames[: 2 + k % 6]:
                sink.frame(f"/can/{direction}", t, fid, ext, len(data), data)
            for topic, msg in list(RECORDS.items())[: 1 + k % len(RECORDS)]:
                sink.record(topic, t + r.randrange(1000), {**msg, "k": k})
            if k % 97 == 0:
                sink.flush(force=True)
        sink.finish()
        files[fast] = (tmp_path / f"{fast}.mcap").read_bytes()
    assert len(files[True]) > 50_000 and files[True] == files[False]
    assert len(open_recording(tmp_path / "True.mcap").channels()) >= 6
