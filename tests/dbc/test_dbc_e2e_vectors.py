"""E2E profile 1/2 and CRC-8 reference vectors (shared/reference/e2e-vectors.md), byte for byte."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.e2e_profiles import (
    DataIdMode,
    counter_delta,
    crc8_h2f,
    crc8_sae_j1850,
    p01_check,
    p01_counter,
    p01_protect,
    p02_check,
    p02_protect,
)


def _crc8(data: bytes, poly: int, init: int, xor_out: int) -> int:
    """Straightforward MSB-first CRC-8, independent of the package under test."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


def _p01_crc(data_id: int, tail: bytes, mode: DataIdMode, counter: int) -> int:
    # E2E_P01: Crc_CalculateCRC8(start 0xFF, IsFirstCall FALSE) then ^0xFF -> plain CRC,
    # register start 0x00, no final XOR, over the Data ID byte(s) then bytes 1..n-1.
    lo, hi = data_id & 0xFF, data_id >> 8
    if mode is DataIdMode.BOTH:
        prefix = bytes([lo, hi])
    elif mode is DataIdMode.ALT:
        prefix = bytes([lo if counter % 2 == 0 else hi])
    else:
        raise NotImplementedError(mode)
    return _crc8(prefix + tail, 0x1D, 0x00, 0x00)


def _p02_crc(data: bytes, data_id_list: bytes) -> int:
    # CRC-8H2F over bytes 1..n-1, then DataIDList[counter].
    return _crc8(data[1:] + bytes([data_id_list[data[1] & 0x0F]]), 0x2F, 0xFF, 0xFF)


@pytest.mark.parametrize("fn, expected", [(crc8_sae_j1850, 0x4B), (crc8_h2f, 0xDF)])
def test_crc_check_values(fn, expected):
    assert fn(b"123456789") == expected


def test_independent_crc_check_values():
    assert _crc8(b"123456789", 0x1D, 0xFF, 0xFF) == 0x4B
    assert _crc8(b"123456789", 0x2F, 0xFF, 0xFF) == 0xDF


def _p01(mode: DataIdMode, increment: bool) -> bytes:
    data = bytearray(8)
    p01_protect(data, 0x123, mode=mode, counter=1 if increment else None)
    return bytes(data)


@pytest.mark.parametrize(
    "mode, increment, expected",
    [
        (DataIdMode.BOTH, False, "cc 00 00 00 00 00 00 00"),
        (DataIdMode.BOTH, True, "91 01 00 00 00 00 00 00"),
        (DataIdMode.ALT, False, "ce 00 00 00 00 00 00 00"),
        (DataIdMode.ALT, True, "02 01 00 00 00 00 00 00"),
    ],
)
def test_p01_vectors(mode, increment, expected):
    out = _p01(mode, increment)
    assert out == bytes.fromhex(expected)
    assert p01_check(out, 0x123, mode=mode)
    assert out[0] == _p01_crc(0x123, out[1:], mode, p01_counter(out))


def test_p01_vectors_through_the_package_increment():
    # the package's own increment from 0 gives the same frame as setting counter 1
    import e2e

    data = bytearray(8)
    e2e.p01.e2e_p01_protect(
        data, 0x123, data_id_mode=e2e.p01.E2E_P01_DATAID_BOTH, increment_counter=True
    )
    assert bytes(data) == bytes.fromhex("91 01 00 00 00 00 00 00")


@pytest.mark.parametrize(
    "data, ids, increment, expected",
    [
        (bytes(8), bytes(16), True, "45 01 00 00 00 00 00 00"),
        (bytes(range(8)), bytes(range(16)), True, "bc 02 02 03 04 05 06 07"),
        (bytes(range(8)), bytes(range(16)), False, "61 01 02 03 04 05 06 07"),
    ],
)
def test_p02_vectors(data, ids, increment, expected):
    buf = bytearray(data)
    p02_protect(buf, ids, increment_counter=increment)
    assert bytes(buf) == bytes.fromhex(expected)
    assert p02_check(bytes(buf), ids)
    assert buf[0] == _p02_crc(bytes(buf), ids)


@settings(max_examples=200, deadline=None)
@given(
    tail=st.binary(min_size=7, max_size=7),
    data_id=st.integers(0, 0xFFFF),
    counter=st.integers(0, 14),
    alt=st.booleans(),
)
def test_p01_matches_independent_crc(tail, data_id, counter, alt):
    mode = DataIdMode.ALT if alt else DataIdMode.BOTH
    data = bytearray(b"\x00" + tail)
    p01_protect(data, data_id, mode=mode, counter=counter)
    assert p01_counter(data) == counter
    assert data[1] >> 4 == tail[0] >> 4  # high nibble of byte 1 kept
    assert data[0] == _p01_crc(data_id, bytes(data[1:]), mode, counter)
    assert p01_check(bytes(data), data_id, mode=mode)
    corrupted = bytes([data[0] ^ 0x01]) + bytes(data[1:])
    assert not p01_check(corrupted, data_id, mode=mode)


def test_p01_rejects_bad_arguments():
    with pytest.raises(ValueError):
        p01_protect(bytearray(8), 0x123, counter=15)
    with pytest.raises(ValueError):
        p01_protect(bytearray(8), 0x10000)
    with pytest.raises(ValueError):
        p02_protect(bytearray(8), bytes(15))


@pytest.mark.parametrize(
    "received, previous, delta", [(1, 0, 1), (0, 14, 1), (5, 5, 0), (3, 14, 4), (14, 0, 14)]
)
def test_counter_delta_modulo_15(received, previous, delta):
    assert counter_delta(received, previous) == delta


def test_p01_check_judges_the_crc_only():
    # e2e.p01.e2e_p01_check says False for counter 15 even with a correct CRC; ours
    # separates the two so the parser can report COUNTER_INVALID.
    data = bytearray(8)
    data[1] = 0x0F
    p01_protect(data, 0x123)
    assert data[0] == _p01_crc(0x123, bytes(data[1:]), DataIdMode.BOTH, 15)
    assert p01_check(bytes(data), 0x123)
