"""The codec's fast path: a message layout compiled into integer bit operations.

The DBC stays the single source of truth. When a :class:`dbc.codec.MessageCodec` is
built, each message's layout is read from the cantools signal definitions (start bit,
length, byte order, signedness, scale, offset, minimum/maximum, value table) and
compiled into two small generated functions, specialised per message so that every
shift, mask, bound and factor is a constant:

``pack(record, counter, crc_states) -> bytearray``
    Each field is checked and quantised exactly as the codec's reference path does
    (``raw = round((value - offset) / factor)``). Plain in-range ``float``/``int``/
    ``bool`` values and enum members take a cheap inline check; anything else goes
    through the codec's full check, which returns the same raw value or raises the
    same :class:`dbc.errors.EncodeError`. The raws are shifted into one 64-bit payload
    word, written with one ``int.to_bytes``, and the E2E profile 1 CRC is filled in
    from a 256-entry table.
``unpack(data) -> record or None``
    One ``int.from_bytes`` of the payload, a shift and a mask per signal (fields of at
    most 8 bits through a precomputed table of all their bit patterns), the raw range
    and value table checks, and the frozen record built without its ``__init__``.
    None means some check failed; the codec then asks the reference path, which says
    which signal and why.

Messages the compiler does not cover (multiplexed, IEEE float signals, DLC other than
8) keep the cantools reference path; so does any message whose computed bit positions
do not match what cantools itself encodes (checked once, at compile time). Both
Intel (little-endian) and Motorola (big-endian) signals are compiled.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal

from .e2e_profiles import p01_crc8
from .records import FieldKind, Record, SignalCodec

__all__ = ["BitField", "CompiledLayout", "bit_field", "compile_layout", "slots_constructor"]

PAYLOAD_BYTES = 8
"""The compiled functions handle 8-byte payloads only (every contract frame)."""
_PAYLOAD_BITS = 8 * PAYLOAD_BYTES
_TABLE_MAX_BITS = 8
"""Fields of at most this many bits decode through a table of all bit patterns."""

CheckedRaw = Callable[[SignalCodec, object], int]
"""The codec's full field check: raw value, or raises EncodeError."""


@dataclass(frozen=True, slots=True)
class BitField:
    """Where one signal's raw value sits in the payload.

    Attributes
    ----------
    signal : str
        Signal name as in the DBC.
    big_endian : bool
        Motorola byte order: `shift` counts in the big-endian payload word
        (``int.from_bytes(data, "big")``); otherwise in the little-endian one.
    shift : int
        Bit position of the signal's least significant bit in that word.
    length : int
        Signal length, bits.
    signed : bool
        Two's complement raw value.
    """

    signal: str
    big_endian: bool
    shift: int
    length: int
    signed: bool

    @property
    def mask(self) -> int:
        """``2**length - 1``."""
        return (1 << self.length) - 1

    def place(self, raw: int) -> int:
        """`raw` (already in range) at its position in the payload word."""
        return (raw & self.mask) << self.shift

    def to_payload(self, raw: int) -> bytes:
        """The 8-byte payload holding only `raw` (used to check against cantools)."""
        return self.place(raw).to_bytes(PAYLOAD_BYTES, "big" if self.big_endian else "little")


def bit_field(sig: DbcSignal) -> BitField:
    """Bit position of `sig` in an 8-byte payload, from its DBC start bit.

    Intel signals: the DBC start bit is the LSB, counted LSB-first through the
    bytes, which is the bit index in the little-endian payload word. Motorola
    signals: the start bit is the MSB in the DBC's sawtooth numbering; its index in
    MSB-first numbering is ``8 * (start // 8) + 7 - start % 8``, and the signal runs
    `length` bits on from there, so its LSB sits at ``64 - msb_index - length`` in
    the big-endian payload word.

    Raises
    ------
    ValueError
        If the signal does not fit in 8 bytes.
    """
    length, start = int(sig.length), int(sig.start)
    big = sig.byte_order == "big_endian"
    shift = (_PAYLOAD_BITS - (8 * (start // 8) + 7 - start % 8) - length) if big else start
    if length < 1 or shift < 0 or shift + length > _PAYLOAD_BITS:
        raise ValueError(f"signal {sig.name} does not fit in {PAYLOAD_BYTES} bytes")
    return BitField(sig.name, big, shift, length, bool(sig.is_signed))


def _unsupported(msg: DbcMessage) -> str | None:
    """Why `msg` keeps the cantools path, or None if it can be compiled."""
    if msg.length != PAYLOAD_BYTES:
        return f"DLC {msg.length}, the fast path handles {PAYLOAD_BYTES}"
    if msg.is_multiplexed():
        return "multiplexed message"
    floats = [s.name for s in msg.signals if s.is_float]
    if floats:
        return f"IEEE float signal(s) {floats}"
    return None


def _placement_mismatch(msg: DbcMessage, fields: Sequence[BitField]) -> str | None:
    """Compare each computed position with what cantools encodes for that signal.

    Two probes per signal: raw 1 (where the LSB is) and all ones (the extent), with
    every other signal at 0. (A 1-bit signed signal holds -1 and 0 only.)
    """
    zeros = {s.name: 0 for s in msg.signals}
    for bf in fields:
        all_ones = -1 if bf.signed else bf.mask
        for raw in (all_ones,) if bf.signed and bf.length == 1 else (1, all_ones):
            try:
                got = bytes(
                    msg.encode(
                        {**zeros, bf.signal: raw}, scaling=False, padding=False, strict=False
                    )
                )
            except Exception as err:
                return f"cantools cannot encode {bf.signal} raw {raw}: {err}"
            if got != bf.to_payload(raw):
                return f"{bf.signal}: computed position differs from cantools"
    return None


# -- frozen record construction --------------------------------------------------------
def _slot_setters(cls: type) -> list[Any] | None:
    """Slot descriptor setters of a slots dataclass's fields, in field order, or None."""
    if not dataclasses.is_dataclass(cls) or "__post_init__" in dir(cls):
        return None
    setters = []
    for f in dataclasses.fields(cls):
        descriptor = cls.__dict__.get(f.name)
        if not f.init or type(descriptor).__name__ != "member_descriptor":
            return None
        setters.append(descriptor.__set__)  # type: ignore[union-attr]
    return setters


def slots_constructor(cls: type) -> Callable[..., Any]:
    """A positional constructor of frozen slots dataclass `cls` that skips ``__init__``.

    A frozen dataclass's ``__init__`` assigns every field through
    ``object.__setattr__``; this builds the same object with ``object.__new__`` and
    the slot descriptors' own setters (what ``object.__setattr__`` ends up calling),
    about twice as fast. The class stays frozen for everyone else. Falls back to `cls`
    itself if it is not a plain slots dataclass (for instance if it grows a
    ``__post_init__``).
    """
    setters = _slot_setters(cls)
    if setters is None:
        return cls
    args = ", ".join(f"a{i}" for i in range(len(setters)))
    body = "".join(f"    S{i}(o, a{i})\n" for i in range(len(setters)))
    namespace: dict[str, Any] = {"NEW": object.__new__, "CLS": cls}
    namespace.update({f"S{i}": s for i, s in enumerate(setters)})
    source = f"def build_{cls.__name__}({args}):\n    o = NEW(CLS)\n{body}    return o\n"
    return _define(source, f"build_{cls.__name__}", namespace)


def _define(source: str, name: str, namespace: dict[str, Any]) -> Callable[..., Any]:
    exec(compile(source, f"<dbc.fastpath {name}>", "exec"), namespace)
    fn: Callable[..., Any] = namespace[name]
    fn.__doc__ = source  # the generated code, for whoever debugs it
    return fn


# -- code generation -----------------------------------------------------------------
def _lit(x: float) -> str:
    """Python literal of a finite float that reads back as the same double."""
    if not math.isfinite(x):
        raise ValueError(f"non-finite constant {x}")
    return repr(float(x))


def _quantise_expr(var: str, sc: SignalCodec) -> str:
    """The reference path's ``round((x - offset) / factor)`` (``x - 0.0 == x`` exactly)."""
    shifted = var if sc.offset == 0.0 else f"({var} - {_lit(sc.offset)})"
    return f"round({shifted} / {_lit(sc.factor)})"


def _quantise(x: float, sc: SignalCodec) -> int:
    """The reference path's quantisation, evaluated at compile time."""
    return round((x - sc.offset) / sc.factor)


def _physical(r: int, sc: SignalCodec) -> float:
    """The reference path's ``r * factor + offset``."""
    return r * sc.factor + sc.offset


def _placed(expr: str, bf: BitField) -> str:
    masked = f"({expr} & {bf.mask:#x})" if bf.signed else expr
    return f"{masked} << {bf.shift}" if bf.shift else masked


def _raw_ok(sc: SignalCodec, raw: int) -> bool:
    return sc.raw_min <= raw <= sc.raw_max and (sc.allowed is None or raw in sc.allowed)


def _pack_lines(i: int, sc: SignalCodec, bf: BitField) -> list[str]:
    """Source lines that OR field `i` into ``w`` (Intel) or ``b`` (Motorola)."""
    word = "b" if bf.big_endian else "w"
    slow = _placed(f"RAW(S{i}, v)", bf)
    lines = [f"v = rec.{sc.binding.field}"]
    kind = sc.binding.kind
    if kind is FieldKind.FLOAT:
        lines += [
            f"if type(v) is float and {_lit(sc.minimum)} <= v <= {_lit(sc.maximum)}:",
            f"    r = {_quantise_expr('v', sc)}",
        ]
        # round((x - offset) / factor) never decreases as x grows, so if both physical
        # limits quantise into the raw range, every value between them does too
        if not (
            sc.raw_min <= _quantise(sc.minimum, sc) and _quantise(sc.maximum, sc) <= sc.raw_max
        ):
            lines += [f"    if not {sc.raw_min} <= r <= {sc.raw_max}:", f"        r = RAW(S{i}, v)"]
        lines += ["else:", f"    r = RAW(S{i}, v)", f"{word} |= {_placed('r', bf)}"]
    elif kind is FieldKind.INT:
        lines += [
            f"r = v if type(v) is int and {sc.raw_min} <= v <= {sc.raw_max} else RAW(S{i}, v)",
            f"{word} |= {_placed('r', bf)}",
        ]
    elif kind is FieldKind.BOOL:  # True/False whose raw is in range: inline (raw 0 adds no bits)
        one, zero = _raw_ok(sc, 1), _raw_ok(sc, 0)
        if one:
            lines += ["if v is True:", f"    {word} |= {bf.place(1)}"]
        otherwise = "v is not False" if zero else ""
        if one and otherwise:
            lines += [f"elif {otherwise}:", f"    {word} |= {slow}"]
        elif one:
            lines += ["else:", f"    {word} |= {slow}"]
        elif otherwise:
            lines += [f"if {otherwise}:", f"    {word} |= {slow}"]
        else:
            lines.append(f"{word} |= {slow}")
    else:  # ENUM: members known good -> their placed raw
        lines += [
            f"r = M{i}.get(v) if type(v) is E{i} else None",
            f"{word} |= r if r is not None else {slow}",
        ]
    return lines


def _decoded(r: int, sc: SignalCodec) -> object:
    """Field value of an in-range raw, as the reference path decodes it."""
    kind = sc.binding.kind
    if kind is FieldKind.FLOAT:
        return _physical(r, sc)
    if kind is FieldKind.BOOL:
        return bool(r)
    if kind is FieldKind.INT:
        return r
    assert sc.binding.enum is not None
    return sc.binding.enum(r)


def _signed(bits: int, bf: BitField) -> int:
    return bits - (1 << bf.length) if bf.signed and bits >> (bf.length - 1) else bits


def _unpack_lines(i: int, sc: SignalCodec, bf: BitField, namespace: dict[str, Any]) -> list[str]:
    """Source lines that set ``v{i}`` from ``w``/``b`` or return None."""
    bits = f"({'b' if bf.big_endian else 'w'} >> {bf.shift} & {bf.mask:#x})"
    if bf.length <= _TABLE_MAX_BITS:
        table = []
        for pattern in range(1 << bf.length):
            raw = _signed(pattern, bf)
            table.append(_decoded(raw, sc) if _raw_ok(sc, raw) else None)
        namespace[f"T{i}"] = tuple(table)
        return [f"v{i} = T{i}[{bits}]", f"if v{i} is None:", "    return None"]
    sign = 1 << (bf.length - 1)
    lines = [f"r = ({bits} ^ {sign:#x}) - {sign:#x}" if bf.signed else f"r = {bits}"]
    lo, hi = (-sign, sign - 1) if bf.signed else (0, bf.mask)
    if sc.raw_min > lo or sc.raw_max < hi:
        lines += [f"if not {sc.raw_min} <= r <= {sc.raw_max}:", "    return None"]
    kind = sc.binding.kind
    if kind is FieldKind.FLOAT:
        offset = "" if sc.offset == 0.0 else f" + {_lit(sc.offset)}"  # r * f never is -0.0
        lines.append(f"v{i} = r * {_lit(sc.factor)}{offset}")
    elif kind is FieldKind.BOOL:
        lines.append(f"v{i} = r != 0")
    elif kind is FieldKind.INT:
        lines.append(f"v{i} = r")
    else:
        assert sc.allowed is not None and sc.binding.enum is not None
        namespace[f"T{i}"] = {
            r: sc.binding.enum(r) for r in sc.allowed if sc.raw_min <= r <= sc.raw_max
        }
        lines += [f"v{i} = T{i}.get(r)", f"if v{i} is None:", "    return None"]
    return lines


def _indent(lines: list[str]) -> str:
    return "".join(f"    {line}\n" for line in lines)


@dataclass(frozen=True, slots=True)
class CompiledLayout:
    """The generated functions of one message (see the module docstring)."""

    pack: Callable[[Record, int, tuple[int, int]], bytearray]
    """``pack(record, counter, crc_states)``: payload with counter and CRC; the record's
    type and the counter (0..14) must already be checked."""
    unpack: Callable[[bytes | bytearray], Record | None]
    """``unpack(data)``: record from an 8-byte payload, or None if a check fails."""
    fields: tuple[BitField, ...]
    """Bit positions of the bound signals, in field order."""


def compile_layout(
    msg: DbcMessage,
    signals: Sequence[SignalCodec],
    counter_signal: str,
    record_type: type[Record],
    checked_raw: CheckedRaw,
) -> CompiledLayout | str:
    """Compile `msg`'s layout into fast pack/unpack functions.

    Parameters
    ----------
    msg : cantools.database.can.Message
        The message as loaded from the DBC.
    signals : sequence of SignalCodec
        The bound signals, in record field order, with their limits.
    counter_signal : str
        Name of the E2E counter signal (the CRC signal is written as 0, then byte 0
        is overwritten by the CRC, as in the reference path).
    record_type : type
        The record class (a frozen slots dataclass).
    checked_raw : callable
        The codec's full check ``(signal_codec, value) -> raw``; called for every
        value the inline check does not clear, so errors are the reference ones.

    Returns
    -------
    CompiledLayout or str
        The compiled functions, or why this message keeps the cantools path.
    """
    reason = _unsupported(msg)
    if reason is not None:
        return reason
    try:
        fields = tuple(bit_field(msg.get_signal_by_name(sc.name)) for sc in signals)
        counter = bit_field(msg.get_signal_by_name(counter_signal))
    except ValueError as err:
        return str(err)
    reason = _placement_mismatch(msg, (*fields, counter))
    if reason is not None:
        return reason
    setters = _slot_setters(record_type)
    if setters is None:
        return f"{record_type.__name__} is not a plain slots dataclass"
    try:
        return _generate(msg.name, signals, fields, counter, record_type, setters, checked_raw)
    except ValueError as err:  # e.g. a non-finite DBC limit
        return str(err)


def _generate(
    name: str,
    signals: Sequence[SignalCodec],
    fields: tuple[BitField, ...],
    counter: BitField,
    record_type: type[Record],
    setters: list[Any],
    checked_raw: CheckedRaw,
) -> CompiledLayout:
    """Write, compile and wrap the two functions of message `name`."""
    has_big = any(bf.big_endian for bf in (*fields, counter))
    namespace: dict[str, Any] = {
        "RAW": checked_raw,
        "CRC": p01_crc8,
        "NEW": object.__new__,
        "CLS": record_type,
    }
    for i, (sc, bf) in enumerate(zip(signals, fields)):
        namespace[f"S{i}"] = sc
        namespace[f"SET{i}"] = setters[i]
        if sc.binding.kind is FieldKind.ENUM:
            namespace[f"E{i}"] = sc.binding.enum
            namespace[f"M{i}"] = {
                m: bf.place(int(m)) for m in sc.binding.enum or () if _raw_ok(sc, int(m))
            }

    placed_counter = _placed("counter", counter)
    pack = [f"w = {'0' if counter.big_endian else placed_counter}"]
    if has_big:
        pack.append(f"b = {placed_counter if counter.big_endian else '0'}")
    for i, (sc, bf) in enumerate(zip(signals, fields)):
        pack += _pack_lines(i, sc, bf)
    if has_big:
        pack.append('w |= int.from_bytes(b.to_bytes(8, "big"), "little")')
    pack += [
        'd = bytearray(w.to_bytes(8, "little"))',
        "d[0] = CRC(d, crc_states[d[1] & 1])",
        "return d",
    ]

    unpack = ['w = int.from_bytes(d, "little")'] + (
        ['b = int.from_bytes(d, "big")'] if has_big else []
    )
    for i, (sc, bf) in enumerate(zip(signals, fields)):
        unpack += _unpack_lines(i, sc, bf, namespace)
    unpack.append("o = NEW(CLS)")
    unpack += [f"SET{i}(o, v{i})" for i in range(len(signals))]
    unpack.append("return o")

    tag = re.sub(r"\W", "_", name)
    pack_fn = _define(
        f"def pack_{tag}(rec, counter, crc_states):\n{_indent(pack)}", f"pack_{tag}", namespace
    )
    unpack_fn = _define(f"def unpack_{tag}(d):\n{_indent(unpack)}", f"unpack_{tag}", namespace)
    return CompiledLayout(pack_fn, unpack_fn, fields)
