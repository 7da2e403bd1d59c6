"""Opening buses from options, python-can config only when asked, filters, frames."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import can
from cabs_rig.can import load_codec
from cabs_rig.can.bus import (
    DEFAULT_CHANNEL,
    add_bus_arguments,
    decode_message,
    encode_message,
    open_bus,
    receive_filters,
)
from cabs_rig.errors import BusOpenError, UsageError

CODEC = load_codec()
MEASUREMENT = {"host_counter_applied": 2, "wheel_speed_rad_s": 50.0, "tyre_force_n": -400.0,
               "pressure1_bar": 60.5, "pressure2_bar": 60.0}


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.fixture
def no_python_can_config(monkeypatch: pytest.MonkeyPatch) -> None:
    """Hide this machine's python-can config files and CAN_* environment."""
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)


def test_arguments() -> None:
    a = _args("-i", "pcan", "-c", "PCAN_USBBUS1", "-b", "500000", "--can-config")
    assert (a.interface, a.channel, a.bitrate, a.can_config) == ("pcan", "PCAN_USBBUS1", 500000, True)
    a = _args("--can-config", "rig.ini")
    assert (a.interface, a.channel, a.bitrate, a.can_config) == (None, None, None, "rig.ini")


def test_default_is_the_virtual_bus_and_frames_cross_it() -> None:
    with open_bus(_args()) as rig, open_bus(_args()) as host:
        assert isinstance(rig, can.interfaces.virtual.VirtualBus)
        assert rig.channel_info.endswith(DEFAULT_CHANNEL)
        rig.send(encode_message(CODEC, "RigMeasurement", MEASUREMENT, 4))
        got = host.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x110
        decoded = decode_message(CODEC, got)
        assert decoded is not None and decoded.valid and decoded.counter == 4
        assert decoded.values == pytest.approx(MEASUREMENT)
        assert rig.recv(timeout=0.01) is None  # virtual: own frames are not received by default


@pytest.mark.parametrize("preserve", [True, False])
def test_the_virtual_bus_delivers_what_python_cans_own_does(preserve: bool) -> None:
    """cabs-rig's VirtualBus (a field-by-field copy where python-can deep-copies) hands each
    receiver the same Message, every field, as python-can's own virtual bus."""
    from can.interfaces.virtual import VirtualBus as PythonCans

    from cabs_rig.can.bus import VirtualBus

    sent = [can.Message(timestamp=12.5, arbitration_id=0x110, data=bytes(range(8)), channel="x"),
            can.Message(timestamp=13.0, arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01\x02", dlc=2),
            can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=4),
            can.Message(arbitration_id=0x12, is_fd=True, bitrate_switch=True, error_state_indicator=True,
                        data=bytes(range(64))),
            can.Message(is_error_frame=True)]
    got = {}
    for name, cls in (("ours", VirtualBus), ("python-can", PythonCans)):
        ch = f"same-{name}-{preserve}"
        with cls(channel=ch, preserve_timestamps=preserve, receive_own_messages=True) as a, \
                cls(channel=ch, preserve_timestamps=preserve) as b:
            for msg in sent:
                a.send(msg)
            got[name] = [[bus.recv(timeout=0) for _ in sent] for bus in (a, b)]  # the sender's own, the other's
            assert a.recv(timeout=0) is None and b.recv(timeout=0) is None
    with open_bus(channel="made-by-open-bus") as made:
        assert type(made) is VirtualBus
    fields = [f for f in can.Message.__slots__ if f != "__weakref__"]
    for (mine, theirs) in zip(got["ours"], got["python-can"], strict=True):
        for m, t in zip(mine, theirs, strict=True):
            assert m is not None and t is not None
            for f in fields:
                if f == "channel":
                    assert (m.channel, t.channel) == ("same-ours-" + str(preserve), "same-python-can-" + str(preserve))
                elif f == "timestamp" and not preserve:
                    assert m.timestamp > 1e9 and t.timestamp > 1e9  # time.time() when sent
                else:
                    assert getattr(m, f) == getattr(t, f), f
    assert [m.is_rx for m in got["ours"][0]] == [False] * len(sent)  # its own frames come back as sent (not rx)
    assert [m.is_rx for m in got["ours"][1]] == [True] * len(sent)
    for msg, m in zip(sent, got["ours"][1], strict=True):  # a copy: the sender's payload stays its own
        assert m.data == msg.data and m.data is not msg.data


def test_receive_filters_pass_only_our_ids() -> None:
    from cabs_rig.can.bus import resolve_bus
    from cabs_rig.can.node import Receiver

    host_rx = CODEC.frame_ids(CODEC.sent_by("Rig"))
    # on socketcan the kernel applies the filter; elsewhere the node's reader does
    assert resolve_bus(interface="socketcan", channel="vcan0", receive_ids=host_rx).config["can_filters"] == \
        receive_filters(host_rx)
    with open_bus(channel="filters", receive_ids=host_rx) as host, open_bus(channel="filters") as other:
        assert host.filters is None
        seen = []
        rx = Receiver(host, CODEC, CODEC.sent_by("Rig"), on_frame=seen.append)
        other.send(can.Message(arbitration_id=0x080, data=b"\x00" * 8, is_extended_id=False))  # flood id
        other.send(can.Message(arbitration_id=0x100, data=b"\x00" * 6, is_extended_id=False))  # HostCommand
        other.send(can.Message(arbitration_id=0x111, data=b"\x00" * 6, is_extended_id=False))  # retired id
        other.send(can.Message(arbitration_id=0x110 | 0x1000, data=b"\x00" * 8, is_extended_id=True))
        other.send(encode_message(CODEC, "RigMeasurement", MEASUREMENT, 0))
        got, error = rx.poll()
        assert not error and [g.name for g in got] == ["RigMeasurement"] and got[0].status == "initial"
        assert [m.arbitration_id for m in seen] == [0x110]  # only what passed the filter is recorded
        assert rx.counts["foreign"] == 2 and rx.counts["not_wanted"] == 1 and rx.counts["extended"] == 1


def test_why_software_filters_are_not_given_to_python_can() -> None:
    """python-can's recv(timeout=0) gives up at the first frame its software filter
    rejects, although a wanted frame waits behind it (python-can 4.6)."""
    with can.Bus(interface="virtual", channel="pitfall", can_filters=receive_filters([0x110])) as host, \
            can.Bus(interface="virtual", channel="pitfall") as other:
        other.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
        other.send(encode_message(CODEC, "RigMeasurement", MEASUREMENT, 0))
        assert host.recv(timeout=0.0) is None  # the measurement is still queued
        assert host.recv(timeout=0.0).arbitration_id == 0x110


def test_decode_message_ignores_frames_that_are_not_ours() -> None:
    assert decode_message(CODEC, can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)) is None
    assert decode_message(CODEC, can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=True)) is None
    assert decode_message(CODEC, can.Message(arbitration_id=0x111, data=bytes(6), is_extended_id=False)) is None


@pytest.mark.usefixtures("no_python_can_config")
def test_a_bad_interface_name_is_a_one_line_usage_error() -> None:
    with pytest.raises(UsageError, match="unknown interface") as info:
        open_bus(_args("-i", "no-such-interface"))
    assert "\n" not in str(info.value)
    assert not isinstance(info.value, BusOpenError) and info.value.exit_code == 2


@pytest.mark.usefixtures("no_python_can_config")
def test_an_interface_that_cannot_open_is_a_bus_open_error() -> None:
    with pytest.raises(BusOpenError, match="cannot open CAN interface 'socketcan' channel 'nosuchcan0'") as info:
        open_bus(interface="socketcan", channel="nosuchcan0")
    assert "\n" not in str(info.value)
    assert info.value.exit_code == 8  # a bus error: the name is right, the device is not there


def test_environment_is_not_read_unless_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    monkeypatch.setenv("CAN_INTERFACE", "no-such-interface")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    with open_bus(_args()) as bus:
        assert bus.channel_info.endswith(DEFAULT_CHANNEL)
    with pytest.raises(UsageError, match="unknown interface"):
        open_bus(_args("--can-config"))
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    with open_bus(_args("--can-config")) as bus:
        assert bus.channel_info.endswith("from-env")


@pytest.mark.usefixtures("no_python_can_config")
def test_config_file_when_asked_and_options_take_precedence(tmp_path: Path) -> None:
    path = tmp_path / "can.ini"
    path.write_text("[default]\ninterface = virtual\nchannel = from-file\n")
    with open_bus(_args("--can-config", str(path))) as bus:
        assert bus.channel_info.endswith("from-file")
    with open_bus(_args("--can-config", str(path), "-c", "from-cli")) as bus:
        assert bus.channel_info.endswith("from-cli")
    with pytest.raises(UsageError, match="does not exist"):
        open_bus(_args("--can-config", str(tmp_path / "missing.ini")))
    with pytest.raises(UsageError, match="give -i/--interface"):
        open_bus(_args("--can-config"))


@pytest.mark.vcan
def test_socketcan_vcan0_round_trip() -> None:
    """Needs ``ip link add dev vcan0 type vcan && ip link set up vcan0``."""
    try:
        rig = open_bus(interface="socketcan", channel="vcan0")
    except BusOpenError as err:
        pytest.skip(str(err))
    with rig, open_bus(interface="socketcan", channel="vcan0",
                       receive_ids=CODEC.frame_ids(CODEC.sent_by("Rig"))) as host:
        rig.send(encode_message(CODEC, "RigMeasurement", MEASUREMENT, 1))
        got = host.recv(timeout=1.0)
        assert got is not None
        decoded = decode_message(CODEC, got)
        assert decoded is not None and decoded.valid
