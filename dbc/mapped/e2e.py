"""Counters and CRCs of mapped messages: bit fields, E2E profile 1 at any byte, profile 2.

AUTOSAR E2E profile 1 (``E2E_P01Protect`` with ``CRCOffset`` and ``CounterOffset``) runs the
CRC-8 SAE J1850 over the Data ID, then every payload byte except the CRC byte, in order; the
counter is a 4-bit nibble counting 0..14. With the CRC in byte 0 and the counter in the low
nibble of byte 1 that is the contract's layout, and :func:`p01_crc_at` equals
:func:`dbc.e2e_profiles.p01_crc` (a test holds them to it). Profile 2 has a fixed header (CRC
byte 0, counter low nibble of byte 1) and goes through :mod:`dbc.e2e_profiles`. A plain
alive counter has any position and width. :func:`resolve_protection` builds a
:class:`Protection` from a mapping's message options and checks it against the DBC
(positions inside the frame, no overlap with any signal, complete parameters).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal

from ..check import Severity
from ..e2e_profiles import _SAE_J1850_TABLE, DataIdMode, p01_crc_states, p02_check, p02_protect
from .format import MessageOptions, close_matches

__all__ = [
    "Protection",
    "extract_bits",
    "field_bits",
    "insert_bits",
    "p01_crc_at",
    "resolve_protection",
    "signal_bits",
]

_E = Severity.ERROR
_MODES = {"BOTH": DataIdMode.BOTH, "ALT": DataIdMode.ALT, "LOW": DataIdMode.LOW}


def _span(bits: set[int] | tuple[int, ...]) -> str:
    return f"bits {min(bits)}..{max(bits)}"


# -- bit fields -----------------------------------------------------------------------
def field_bits(start: int, length: int, byte_order: str) -> tuple[int, ...]:
    """Absolute bit numbers (``8 * byte + bit``, bit 0 = LSB) of a DBC field, LSB first.

    Parameters
    ----------
    start : int
        DBC start bit: the LSB for ``little_endian`` (Intel), the MSB in the DBC's
        sawtooth numbering for ``big_endian`` (Motorola).
    length : int
        Bits.
    byte_order : str
        ``"little_endian"`` or ``"big_endian"``.
    """
    if byte_order == "little_endian":
        return tuple(range(start, start + length))
    msb_first = []
    pos = start
    for _ in range(length):
        msb_first.append(pos)
        pos = pos + 15 if pos % 8 == 0 else pos - 1
    return tuple(reversed(msb_first))


def signal_bits(sig: DbcSignal) -> tuple[int, ...]:
    """:func:`field_bits` of a cantools signal."""
    return field_bits(sig.start, sig.length, sig.byte_order)


def insert_bits(data: bytearray, bits: tuple[int, ...], value: int) -> None:
    """Write unsigned `value` into `bits` (LSB first) of `data`, in place."""
    for i, b in enumerate(bits):
        byte, bit = divmod(b, 8)
        if value >> i & 1:
            data[byte] |= 1 << bit
        else:
            data[byte] &= ~(1 << bit) & 0xFF


def extract_bits(data: bytes | bytearray, bits: tuple[int, ...]) -> int:
    """Unsigned value of `bits` (LSB first) of `data`."""
    value = 0
    for i, b in enumerate(bits):
        byte, bit = divmod(b, 8)
        value |= (data[byte] >> bit & 1) << i
    return value


_SAE_J1850 = _SAE_J1850_TABLE  # one CRC-8 SAE J1850 table for the whole package


def p01_crc_at(
    data: bytes | bytearray, crc_byte: int, data_id: int, mode: DataIdMode, counter: int
) -> int:
    """E2E profile 1 CRC with the CRC in byte `crc_byte` (AUTOSAR ``CRCOffset = 8 crc_byte``).

    CRC-8 SAE J1850 over the Data ID byte(s) (by `mode` and the counter's parity), then every
    byte of `data` except byte `crc_byte`, in order; for ``crc_byte = 0`` the same value as
    :func:`dbc.e2e_profiles.p01_crc`.
    """
    states = p01_crc_states(data_id, mode)
    if states is None:
        raise ValueError("E2E P01 Data ID mode NIBBLE is not supported for mapped messages")
    crc = states[counter & 1]
    t = _SAE_J1850
    for i, b in enumerate(data):
        if i != crc_byte:
            crc = t[crc ^ b]
    return crc


@dataclass(frozen=True)
class Protection:
    """Counter and CRC of one mapped message."""

    kind: str = "none"
    """``"none"``, ``"counter"``, ``"P01"`` or ``"P02"``."""
    crc_byte: int | None = None
    counter_bits: tuple[int, ...] = ()
    """Absolute bit numbers of the counter, LSB first (empty: no counter)."""
    counter_modulus: int = 0
    """Counter values are 0..modulus-1 (P01: 15, P02: 16, plain: 2^bits unless given)."""
    data_id: int = 0
    data_id_mode: DataIdMode = DataIdMode.BOTH
    data_id_list: bytes = b""

    @property
    def has_counter(self) -> bool:
        return bool(self.counter_bits)

    def counter_of(self, data: bytes | bytearray) -> int:
        """The counter a payload carries."""
        return extract_bits(data, self.counter_bits)

    def protect(self, data: bytearray, counter: int) -> None:
        """Write `counter` and the CRC into `data` in place."""
        if self.counter_bits:
            insert_bits(data, self.counter_bits, counter)
        if self.kind == "P01":
            assert self.crc_byte is not None
            data[self.crc_byte] = p01_crc_at(
                data, self.crc_byte, self.data_id, self.data_id_mode, counter
            )
        elif self.kind == "P02":
            p02_protect(data, self.data_id_list, increment_counter=False)

    def crc_ok(self, data: bytes | bytearray) -> bool:
        """True if the payload's CRC is right (always True without a CRC)."""
        if self.kind == "P01":
            assert self.crc_byte is not None
            return data[self.crc_byte] == p01_crc_at(
                data, self.crc_byte, self.data_id, self.data_id_mode, self.counter_of(data)
            )
        if self.kind == "P02":
            return p02_check(bytes(data), self.data_id_list)
        return True

    def describe(self) -> str:
        """One line for the check report."""

        def span(bits: tuple[int, ...]) -> str:
            return f"bits {min(bits)}..{max(bits)}" if bits else "-"

        if self.kind == "none":
            return "no counter, no CRC"
        if self.kind == "counter":
            return f"alive counter {span(self.counter_bits)} mod {self.counter_modulus}, no CRC"
        if self.kind == "P01":
            return (
                f"E2E P01 Data ID 0x{self.data_id:04X} ({self.data_id_mode.name}), CRC byte "
                f"{self.crc_byte}, counter {span(self.counter_bits)}"
            )
        return f"E2E P02 Data ID list {self.data_id_list.hex()}, CRC byte 0, counter bits 8..11"


def resolve_protection(
    msg: DbcMessage,
    opts: MessageOptions | None,
    where: str,
    add: Callable[[Severity, str, str], None],
) -> tuple[Protection, set[str]] | None:
    """A message's protection from its ``[messages.NAME]`` options, checked against the DBC.

    Parameters
    ----------
    msg : cantools Message
        The message in the user's DBC.
    opts : MessageOptions or None
        Its options (None: no protection).
    where : str
        Where findings are reported (``"messages.NAME"``).
    add : callable
        ``add(severity, where, text)`` records a finding.

    Returns
    -------
    tuple or None
        The :class:`Protection` and the names of the DBC signals that hold the CRC and the
        counter (they carry no quantity); None if there was an error.
    """
    o = opts or MessageOptions(name=msg.name)
    kind, ok = o.protection, True
    sigs = {s.name: s for s in msg.signals}
    nbits = 8 * msg.length

    def fail(text: str) -> None:
        nonlocal ok
        add(_E, where, text)
        ok = False

    crc_byte: int | None = None
    if kind in ("P01", "P02"):
        from_sig = None
        if o.crc_signal is not None:
            s = sigs.get(o.crc_signal)
            if s is None:
                fail(
                    f"crc_signal {o.crc_signal!r} is not in {msg.name}"
                    f"{close_matches(o.crc_signal, sigs)}"
                )
            else:
                bits = set(signal_bits(s))
                b0 = min(bits) // 8
                if bits != set(range(8 * b0, 8 * b0 + 8)) or s.is_signed:
                    fail(f"crc_signal {s.name} must be one unsigned whole byte, is {_span(bits)}")
                else:
                    from_sig = b0
        if o.crc_byte is not None and from_sig is not None and o.crc_byte != from_sig:
            fail(f"crc_byte {o.crc_byte} but crc_signal {o.crc_signal} is byte {from_sig}")
        crc_byte = o.crc_byte if o.crc_byte is not None else from_sig
        if crc_byte is None and o.crc_signal is None:
            if kind == "P02":
                crc_byte = 0
            else:
                fail("E2E P01 needs the CRC position: crc_byte or crc_signal")
        if kind == "P02" and crc_byte not in (None, 0):
            fail(f"E2E P02 has a fixed header: the CRC is byte 0, not byte {crc_byte}")
        if crc_byte is not None and crc_byte >= msg.length:
            fail(f"crc_byte {crc_byte} is outside the {msg.length}-byte frame")
    elif o.crc_byte is not None or o.crc_signal is not None:
        fail(f"protection {kind!r} has no CRC: crc_byte/crc_signal do not apply")
    counter: tuple[int, ...] = ()
    modulus = 0
    if kind in ("counter", "P01", "P02"):
        from_sig_bits = None
        if o.counter_signal is not None:
            s = sigs.get(o.counter_signal)
            if s is None:
                fail(
                    f"counter_signal {o.counter_signal!r} is not in {msg.name}"
                    f"{close_matches(o.counter_signal, sigs)}"
                )
            elif s.is_signed or (s.scale, s.offset) != (1, 0):
                fail(f"counter_signal {s.name} must be unsigned with factor 1, offset 0")
            else:
                from_sig_bits = signal_bits(s)
        if o.counter_bit is not None:
            counter = field_bits(
                o.counter_bit,
                o.counter_bits or (len(from_sig_bits) if from_sig_bits else 4),
                "little_endian",
            )
            if from_sig_bits is not None and set(counter) != set(from_sig_bits):
                fail(
                    f"counter_bit {o.counter_bit} does not match counter_signal "
                    f"{o.counter_signal} ({_span(from_sig_bits)})"
                )
        elif from_sig_bits is not None:
            counter = from_sig_bits
        elif kind == "P02":
            counter = field_bits(8, 4, "little_endian")
        elif o.counter_signal is None:
            fail(
                f"protection {kind!r} needs the counter position: counter_bit (Intel LSB, "
                "with counter_bits) or counter_signal"
            )
        if counter:
            width = len(counter)
            lsb = min(counter)
            contiguous = set(counter) == set(range(lsb, lsb + width))
            if kind == "P01" and not (width == 4 and contiguous and lsb % 4 == 0):
                fail(
                    f"E2E P01 counter must be 4 bits on a nibble boundary (CounterOffset "
                    f"a multiple of 4), is {_span(counter)}"
                )
            if kind == "P02" and set(counter) != set(range(8, 12)):
                fail(
                    "E2E P02 has a fixed header: the counter is bits 8..11 (low nibble "
                    f"of byte 1), not {_span(counter)}"
                )
            if max(counter) >= nbits:
                fail(f"counter {_span(counter)} is outside the {msg.length}-byte frame")
            fixed = {"P01": 15, "P02": 16}.get(kind)
            if fixed is not None:
                if o.counter_modulus not in (None, fixed):
                    fail(
                        f"E2E {kind} counts modulo {fixed}, counter_modulus "
                        f"{o.counter_modulus} does not apply"
                    )
                modulus = fixed
            else:
                modulus = o.counter_modulus or 1 << width
                if modulus > 1 << width:
                    fail(f"counter_modulus {modulus} does not fit in {width} bits")
    elif (o.counter_bit, o.counter_bits, o.counter_signal, o.counter_modulus) != (None,) * 4:
        fail(f"protection {kind!r} has no counter: counter_* keys do not apply")
    mode = DataIdMode.BOTH
    if kind == "P01":
        if o.data_id is None:
            fail("E2E P01 needs data_id (0..0xFFFF)")
        if o.data_id_mode not in _MODES:
            fail(
                f"data_id_mode must be BOTH, ALT or LOW, is {o.data_id_mode!r}"
                + (" (NIBBLE is not supported)" if o.data_id_mode == "NIBBLE" else "")
            )
        else:
            mode = _MODES[o.data_id_mode]
    elif o.data_id is not None or o.data_id_mode != "BOTH":
        fail(f"protection {kind!r}: data_id/data_id_mode apply to P01 only")
    if kind == "P02" and o.data_id_list is None:
        fail("E2E P02 needs data_id_list (16 bytes)")
    elif kind != "P02" and o.data_id_list is not None:
        fail(f"protection {kind!r}: data_id_list applies to P02 only")
    reserved = {}
    if crc_byte is not None:
        reserved[f"CRC byte {crc_byte}"] = set(range(8 * crc_byte, 8 * crc_byte + 8))
    if counter:
        reserved[f"counter {_span(counter)}"] = set(counter)
    if len(reserved) == 2 and set.intersection(*reserved.values()):
        fail("the CRC and the counter overlap")
    holders: set[str] = set()
    for s in msg.signals:
        sb = set(signal_bits(s))
        for label, bits in reserved.items():
            if sb == bits:
                holders.add(s.name)
            elif sb & bits:
                fail(f"{label} overlaps signal {s.name} ({_span(sb)})")
    if not ok:
        return None
    return Protection(
        kind=kind,
        crc_byte=crc_byte,
        counter_bits=tuple(counter),
        counter_modulus=modulus,
        data_id=o.data_id or 0,
        data_id_mode=mode,
        data_id_list=bytes(o.data_id_list or ()),
    ), holders
