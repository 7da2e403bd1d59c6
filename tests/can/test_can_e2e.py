"""E2E profile 1: the CRC against an independent bitwise reference, error detection, and
the receiver's counter check."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cabs_rig.can import load_codec
from cabs_rig.can.e2e import (
    COUNTER_MODULUS,
    E2EReceiver,
    E2EStatus,
    crc8,
    crc8_autosar_chunks,
    e2e_crc,
    next_counter,
)


def crc8_bitwise(data: bytes, start: int = 0x00) -> int:
    """Reference CRC-8, polynomial 0x1D, MSB first, one bit at a time (no table)."""
    crc = start
    for byte in data:
        for i in range(7, -1, -1):
            feedback = ((crc >> 7) & 1) ^ ((byte >> i) & 1)
            crc = (crc << 1) & 0xFF
            if feedback:
                crc ^= 0x1D
    return crc


def test_check_value_of_profile_1_crc() -> None:
    assert crc8(b"123456789") == 0x37
    assert crc8_bitwise(b"123456789") == 0x37


def test_sae_j1850_check_value_with_autosar_xors() -> None:
    # Crc_CalculateCRC8 itself (start 0xFF, final XOR 0xFF) has check value 0x4B
    assert crc8(b"123456789", 0xFF) ^ 0xFF == 0x4B


@given(st.lists(st.binary(max_size=8), max_size=4))
def test_autosar_chunked_calls_equal_plain_crc(chunks: list[bytes]) -> None:
    assert crc8_autosar_chunks(chunks) == crc8(b"".join(chunks)) == crc8_bitwise(b"".join(chunks))


@given(st.integers(0, 0xFFFF), st.binary(min_size=1, max_size=8))
def test_e2e_crc_covers_data_id_low_high_then_payload(data_id: int, frame: bytes) -> None:
    expected = crc8_bitwise(bytes([data_id & 0xFF, data_id >> 8]) + frame[1:])
    assert e2e_crc(data_id, frame) == expected


def _frames() -> list[tuple[str, int, bytes]]:
    """One valid frame per message, from the codec (all signals at mid-range)."""
    codec = load_codec()
    out = []
    for m in codec.messages.values():
        values = {s.name: s.to_physical((s.raw_max + 1) // 3) for s in m.signals.values()}
        data = m.encode(values, 5, allow_out_of_range=True)
        out.append((m.name, m.data_id, data))
    return out


FRAMES = _frames()


def _corruptions_detected(data_id: int, frame: bytes, flips: list[int]) -> bool:
    """Whether the receiver rejects ``frame`` with the bits ``flips`` inverted."""
    word = int.from_bytes(frame, "little")
    for bit in flips:
        word ^= 1 << bit
    bad = word.to_bytes(len(frame), "little")
    return e2e_crc(data_id, bad) != bad[0]


@pytest.mark.parametrize(("name", "data_id", "frame"), FRAMES, ids=[f[0] for f in FRAMES])
def test_every_1_and_2_bit_error_is_detected(name: str, data_id: int, frame: bytes) -> None:
    assert e2e_crc(data_id, frame) == frame[0]
    nbits = 8 * len(frame)
    for i in range(nbits):
        assert _corruptions_detected(data_id, frame, [i]), (name, i)
    for i, j in itertools.combinations(range(nbits), 2):
        assert _corruptions_detected(data_id, frame, [i, j]), (name, i, j)


@pytest.mark.parametrize(("name", "data_id", "frame"), FRAMES, ids=[f[0] for f in FRAMES])
def test_every_burst_up_to_8_bits_is_detected(name: str, data_id: int, frame: bytes) -> None:
    """A burst of length L flips its first and last bit and any pattern in between.

    Bursts are taken in the CRC's bit order: payload bytes 1..n-1 MSB first, then the CRC
    byte, which profile 1 sends first (byte 0) but which ends the code word. In that order
    a degree-8 CRC detects every burst up to 8 bits. On the wire a burst that straddles
    byte 0 and byte 1 is two short bursts at the two ends of the code word and is caught
    only with probability about 1 - 2^-8 (CAN's own CRC-15 guards that link); so do longer
    or scattered corruptions. Neither is tested, since neither is certain.
    """
    crc_order = [8 * byte + bit for byte in range(len(frame)) for bit in range(7, -1, -1)]
    # the CRC byte is appended last in the CRC's polynomial view: put it at the end
    crc_order = crc_order[8:] + crc_order[:8]
    for length in range(1, 9):
        inner = length - 2
        for pos in range(len(crc_order) - length + 1):
            window = crc_order[pos:pos + length]
            if length == 1:
                patterns = [[window[0]]]
            else:
                patterns = [
                    [window[0], window[-1]] + [window[1 + k] for k in range(inner) if m >> k & 1]
                    for m in range(1 << inner)
                ]
            for flips in patterns:
                assert _corruptions_detected(data_id, frame, flips), (name, flips)


@pytest.mark.parametrize(("name", "data_id", "frame"), FRAMES, ids=[f[0] for f in FRAMES])
def test_data_id_masquerade_is_detected(name: str, data_id: int, frame: bytes) -> None:
    """A frame of one message read as any other of the same length fails the CRC."""
    codec = load_codec()
    others = [m for m in codec.messages.values() if m.name != name and m.length == len(frame)]
    assert others or name == "HostCommand"  # the only 6-byte message
    for m in others:
        assert not m.decode(frame).crc_ok, (name, m.name)


def test_counter_sequence_wraps_at_14() -> None:
    assert [next_counter(c) for c in (0, 13, 14)] == [1, 14, 0]
    assert COUNTER_MODULUS == 15


def _feed(rx: E2EReceiver, items: list[tuple[int, bool]]) -> list[str]:
    return [rx.check(c, ok).value for c, ok in items]


def test_receiver_counts_each_verdict_separately() -> None:
    rx = E2EReceiver()
    statuses = _feed(rx, [(3, True), (4, True), (4, True), (5, False), (5, True), (7, True),
                          (8, True), (15, True), (9, True), (9, True), (10, False)])
    assert statuses == ["initial", "ok", "repeated", "bad_crc", "ok", "wrong_sequence", "ok",
                        "wrong_sequence", "ok", "repeated", "bad_crc"]
    assert rx.counts() == {"ok": 4, "initial": 1, "bad_crc": 2, "repeated": 2, "jumps": 2, "lost": 0}


def test_receiver_wraps_14_to_0() -> None:
    rx = E2EReceiver()
    assert _feed(rx, [(13, True), (14, True), (0, True), (1, True)]) == ["initial", "ok", "ok", "ok"]


def test_receiver_max_counter_delta_tolerates_lost_frames() -> None:
    rx = E2EReceiver(max_counter_delta=3)
    assert _feed(rx, [(13, True), (1, True), (5, True), (6, True)]) == [
        "initial", "ok", "wrong_sequence", "ok"]
    assert (rx.ok, rx.jumps, rx.lost) == (2, 1, 2)  # 13 -> 1 skips 14 and 0


def test_receiver_reset_and_bad_parameter() -> None:
    rx = E2EReceiver()
    rx.check(1, True)
    rx.reset()
    assert rx.check(9, True) is E2EStatus.INITIAL
    with pytest.raises(ValueError, match="max_counter_delta"):
        E2EReceiver(max_counter_delta=0)
    with pytest.raises(ValueError, match="max_counter_delta"):
        E2EReceiver(max_counter_delta=15)


def test_receiver_with_decoded_frames() -> None:
    codec = load_codec()
    m = codec.message("HostCommand")
    values = {"mode": 2, "lever_force_cmd_n": 100.0, "vehicle_speed_m_s": 10.0}
    frames = [m.encode(values, c) for c in (0, 1, 1, 3)]
    frames.insert(2, bytes([frames[1][0] ^ 0x01]) + frames[1][1:])
    rx = E2EReceiver()
    got = [rx.check(d.counter, d.crc_ok).value for d in map(m.decode, frames)]
    assert got == ["initial", "ok", "bad_crc", "repeated", "wrong_sequence"]
