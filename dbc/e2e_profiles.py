"""AUTOSAR E2E protection used by the contract, on top of the ``autosar-e2e`` package.

Layout (both profiles, as used here): CRC in byte 0, 4-bit counter in the low nibble
of byte 1, CRC over bytes 1..n-1 plus the Data ID.

Profile 1 (the contract's profile) uses CRC-8 SAE J1850 (polynomial 0x1D). Because
``E2E_P01Protect`` calls ``Crc_CalculateCRC8`` with start value 0xFF and
``IsFirstCall = FALSE`` (register start 0xFF XOR 0xFF = 0x00) and then XORs the
result with 0xFF again, the effective computation is a plain CRC with register start
0x00 and no final XOR over ``[DataID low, DataID high, byte 1 .. byte n-1]`` for Data
ID mode BOTH. Counter 0..14, wrapping 14 -> 0; 15 is invalid.

Profile 2 (exposed for completeness, not used by any message) uses CRC-8H2F
(polynomial 0x2F) and a DataIDList of 16 bytes picked by the 4-bit counter 0..15.

The codec's hot path computes the same profile 1 CRC from a 256-entry table
(:func:`p01_crc_states`, :func:`p01_crc8`): one call into the package costs about
three times as much as the seven table lookups, mostly for the buffer copy and the
keyword arguments. Tests hold the two to the same bytes.

References: AUTOSAR CP "Specification of SW-C End-to-End Communication Protection
Library" (E2E profiles 1 and 2) and "Specification of CRC Routines" (check values
CRC-8 SAE J1850 ``"123456789" -> 0x4B``, CRC-8H2F ``-> 0xDF``).
"""

from __future__ import annotations

from enum import IntEnum

from e2e import crc as _crc
from e2e import p01 as _p01
from e2e import p02 as _p02

__all__ = [
    "P01_COUNTER_INVALID",
    "P01_COUNTER_MAX",
    "P01_COUNTER_MODULUS",
    "DataIdMode",
    "counter_delta",
    "crc8_h2f",
    "crc8_sae_j1850",
    "p01_check",
    "p01_counter",
    "p01_crc",
    "p01_crc8",
    "p01_crc_states",
    "p01_protect",
    "p02_check",
    "p02_protect",
]

P01_COUNTER_MAX = 14
"""Largest valid profile 1 counter value."""
P01_COUNTER_INVALID = 15
"""Profile 1 counter value that is never sent (reserved as invalid)."""
P01_COUNTER_MODULUS = 15
"""Profile 1 counters count modulo 15 (0..14)."""


class DataIdMode(IntEnum):
    """How the 16-bit Data ID enters the profile 1 CRC (values of ``e2e.p01``)."""

    BOTH = _p01.E2E_P01_DATAID_BOTH
    """Both bytes, low byte first."""
    ALT = _p01.E2E_P01_DATAID_ALT
    """Low byte if the counter is even, high byte if it is odd."""
    LOW = _p01.E2E_P01_DATAID_LOW
    """Low byte only."""
    NIBBLE = _p01.E2E_P01_DATAID_NIBBLE
    """Low byte in the CRC; the low nibble of the high byte is written into the high
    nibble of byte 1 (so byte 1's high nibble cannot carry a signal)."""


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) of `data`.

    Parameters
    ----------
    data : bytes
        Input bytes.

    Returns
    -------
    int
        CRC, 0..255. ``crc8_sae_j1850(b"123456789") == 0x4B``.
    """
    return int(_crc.calculate_crc8(bytes(data)))


def crc8_h2f(data: bytes) -> int:
    """CRC-8H2F (poly 0x2F, init 0xFF, xor-out 0xFF) of `data`.

    Parameters
    ----------
    data : bytes
        Input bytes.

    Returns
    -------
    int
        CRC, 0..255. ``crc8_h2f(b"123456789") == 0xDF``.
    """
    return int(_crc.calculate_crc8_h2f(bytes(data)))


def _check_data_id(data_id: int) -> None:
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E Data ID must be 0..0xFFFF, got {data_id!r}")


def p01_counter(data: bytes) -> int:
    """Profile 1 counter: the low nibble of byte 1.

    Parameters
    ----------
    data : bytes
        Frame payload, at least 2 bytes.

    Returns
    -------
    int
        Counter 0..15 (15 is invalid on the wire).
    """
    return data[1] & 0x0F


def p01_protect(
    data: bytearray,
    data_id: int,
    *,
    mode: DataIdMode = DataIdMode.BOTH,
    counter: int | None = None,
) -> None:
    """Write the profile 1 counter (optional) and CRC into `data` in place.

    Parameters
    ----------
    data : bytearray
        Frame payload; byte 0 receives the CRC.
    data_id : int
        16-bit Data ID of the message.
    mode : DataIdMode
        Data ID inclusion mode, BOTH by default.
    counter : int or None
        If given (0..14), written to the low nibble of byte 1 before the CRC is
        computed; the high nibble is kept. If None, byte 1 is left as it is.

    Raises
    ------
    ValueError
        If `counter` is not 0..14 or `data_id` is not 16 bit.
    """
    _check_data_id(data_id)
    if counter is not None:
        if not 0 <= counter <= P01_COUNTER_MAX:
            raise ValueError(f"E2E P01 counter must be 0..{P01_COUNTER_MAX}, got {counter!r}")
        data[1] = (data[1] & 0xF0) | counter
    _p01.e2e_p01_protect(data, data_id, data_id_mode=int(mode), increment_counter=False)


def p01_crc(data: bytes, data_id: int, *, mode: DataIdMode = DataIdMode.BOTH) -> int:
    """The profile 1 CRC that byte 0 of `data` should hold (whatever it holds now).

    Parameters
    ----------
    data : bytes
        Frame payload (byte 0 is ignored).
    data_id : int
        16-bit Data ID of the message.
    mode : DataIdMode
        Data ID inclusion mode.

    Returns
    -------
    int
        CRC, 0..255.
    """
    _check_data_id(data_id)
    buf = bytearray(data)
    _p01.e2e_p01_protect(buf, data_id, data_id_mode=int(mode), increment_counter=False)
    return buf[0]


def _crc8_table(poly: int) -> tuple[int, ...]:
    """MSB-first CRC-8 register update for every input byte (register start 0x00)."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_SAE_J1850_TABLE = _crc8_table(0x1D)
"""CRC-8 SAE J1850 (polynomial 0x1D) byte table, built once at import."""


def p01_crc_states(data_id: int, mode: DataIdMode) -> tuple[int, int] | None:
    """CRC-8 register after the Data ID bytes, for an even and for an odd counter.

    As the module docstring explains, profile 1 is a plain CRC (register start 0x00,
    no final XOR) over the Data ID byte(s) then bytes 1..n-1; the Data ID part is
    fixed per message, so it is folded in once here.

    Parameters
    ----------
    data_id : int
        16-bit Data ID of the message.
    mode : DataIdMode
        Data ID inclusion mode.

    Returns
    -------
    tuple of int or None
        ``(state_even, state_odd)`` for :func:`p01_crc8`, picked by the counter's
        parity (they differ only in mode ALT); None for mode NIBBLE, which also
        rewrites byte 1 and so stays with the package.

    Raises
    ------
    ValueError
        If `data_id` is not 16 bit.
    """
    _check_data_id(data_id)
    table, lo, hi = _SAE_J1850_TABLE, data_id & 0xFF, data_id >> 8
    mode = DataIdMode(mode)
    if mode is DataIdMode.BOTH:
        both = table[table[lo] ^ hi]
        return both, both
    if mode is DataIdMode.ALT:
        return table[lo], table[hi]
    if mode is DataIdMode.LOW:
        return table[lo], table[lo]
    return None


def p01_crc8(data: bytes | bytearray, state: int) -> int:
    """Profile 1 CRC of an 8-byte payload (byte 0 ignored), from a Data ID state.

    Same value as :func:`p01_crc` for the mode `state` came from; for 8-byte
    payloads only, no argument checks (the codec's hot path).

    Parameters
    ----------
    data : bytes or bytearray
        8-byte payload.
    state : int
        ``p01_crc_states(data_id, mode)[data[1] & 1]``.

    Returns
    -------
    int
        CRC, 0..255.
    """
    t = _SAE_J1850_TABLE
    return t[
        t[t[t[t[t[t[state ^ data[1]] ^ data[2]] ^ data[3]] ^ data[4]] ^ data[5]] ^ data[6]]
        ^ data[7]
    ]


def p01_check(data: bytes, data_id: int, *, mode: DataIdMode = DataIdMode.BOTH) -> bool:
    """True if byte 0 of `data` holds the correct profile 1 CRC.

    Only the CRC is judged: unlike ``e2e.p01.e2e_p01_check``, which also returns
    False for counter 15, so that an invalid counter can be reported as such.

    Parameters
    ----------
    data : bytes
        Frame payload.
    data_id : int
        16-bit Data ID of the message.
    mode : DataIdMode
        Data ID inclusion mode.

    Returns
    -------
    bool
        Whether the CRC matches.
    """
    return len(data) >= 2 and data[0] == p01_crc(data, data_id, mode=mode)


def p02_protect(data: bytearray, data_id_list: bytes, *, increment_counter: bool = True) -> None:
    """Profile 2: optionally increment the counter (mod 16), then write the CRC.

    Parameters
    ----------
    data : bytearray
        Frame payload; byte 0 receives the CRC, the low nibble of byte 1 is the counter.
    data_id_list : bytes
        16 Data ID bytes; entry ``counter`` enters the CRC.
    increment_counter : bool
        Increment the counter before computing the CRC.
    """
    if len(data_id_list) != 16:
        raise ValueError(f"E2E P02 DataIDList must have 16 bytes, got {len(data_id_list)}")
    _p02.e2e_p02_protect(data, bytes(data_id_list), increment_counter=increment_counter)


def p02_check(data: bytes, data_id_list: bytes) -> bool:
    """True if byte 0 of `data` holds the correct profile 2 CRC.

    Parameters
    ----------
    data : bytes
        Frame payload.
    data_id_list : bytes
        16 Data ID bytes.

    Returns
    -------
    bool
        Whether the CRC matches.
    """
    if len(data_id_list) != 16:
        raise ValueError(f"E2E P02 DataIDList must have 16 bytes, got {len(data_id_list)}")
    return bool(_p02.e2e_p02_check(bytearray(data), bytes(data_id_list), length=0))


def counter_delta(received: int, previous: int, modulus: int = P01_COUNTER_MODULUS) -> int:
    """Counter advance from `previous` to `received`, modulo `modulus`.

    Parameters
    ----------
    received, previous : int
        Counter values, 0..modulus-1.
    modulus : int
        15 for profile 1, 16 for profile 2.

    Returns
    -------
    int
        0 for a repeated counter, 1 for the next frame, k for k-1 lost frames.
    """
    return (received - previous) % modulus
