"""Record <-> frame codec, compiled from the DBC, and the :class:`Packer`.

Encoding is strict: every field is checked against its signal (type, finiteness,
DBC minimum/maximum, value table) and any problem raises
:class:`dbc.errors.EncodeError` naming the message and signal; nothing is clipped.
Physical values are quantised with ``raw = round((value - offset) / factor)``, so a
round trip is exact to within ``factor / 2``.

Decoding works on raw integers, so range checks are exact: a raw value outside
``[ceil((min - offset) / factor), floor((max - offset) / factor)]`` or outside the
value table is reported (the parser turns that into ``OUT_OF_RANGE``).

Two paths with the same results: the reference path encodes and decodes through
cantools and the ``autosar-e2e`` package; the fast path (:mod:`dbc.fastpath`) is
compiled from the same DBC signal definitions into integer shifts and masks when the
codec is built, and is what :class:`Packer`, the parser and :meth:`MessageCodec.encode`
/ :meth:`MessageCodec.decode` use for every message it covers (all of the shipped
contract's). Messages it does not cover, and Data ID mode NIBBLE, take the reference
path; tests hold the two to the same bytes, records and errors.
"""

from __future__ import annotations

import copy
import functools
import math
import numbers
from collections.abc import Callable, Iterable
from typing import cast

import can
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal
from cantools.database.errors import DecodeError as _CantoolsDecodeError
from cantools.database.errors import EncodeError as _CantoolsEncodeError

from .contract import Contract, load_contract
from .e2e_profiles import (
    P01_COUNTER_MAX,
    P01_COUNTER_MODULUS,
    DataIdMode,
    p01_crc_states,
    p01_protect,
)
from .errors import ContractError, EncodeError
from .fastpath import CompiledLayout, compile_layout
from .records import RECORD_TYPES, FieldKind, Record, SignalCodec, bindings

__all__ = [
    "FRAME_DLC",
    "SUPPORTED_E2E_PROFILE",
    "MessageCodec",
    "Packer",
    "codecs_for",
    "encode_frame",
    "message_codec",
    "raw_limits",
]

FRAME_DLC = 8
"""Every contract frame carries 8 data bytes."""
SUPPORTED_E2E_PROFILE = "P01"
"""The only E2E profile the codec applies to messages."""
_RAW_EPS = 1e-9  # absorbs float error in (limit - offset) / factor at exact multiples
_Pack = Callable[[Record, int, tuple[int, int]], bytearray]


def raw_limits(sig: DbcSignal, source: str, message: str) -> tuple[float, float, int, int]:
    """Physical and raw limits of a signal: ``(minimum, maximum, raw_min, raw_max)``.

    ``raw_min = ceil((minimum - offset) / factor)``, ``raw_max = floor((maximum -
    offset) / factor)``, both clamped to what ``length`` bits can hold; a missing
    DBC minimum/maximum means the bit range.

    Raises
    ------
    ContractError
        If the factor is not positive or the raw range is empty.
    """
    bits_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    bits_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    factor, offset = float(sig.scale), float(sig.offset)
    minimum = bits_lo * factor + offset if sig.minimum is None else float(sig.minimum)
    maximum = bits_hi * factor + offset if sig.maximum is None else float(sig.maximum)
    raw_min = max(bits_lo, math.ceil((minimum - offset) / factor - _RAW_EPS))
    raw_max = min(bits_hi, math.floor((maximum - offset) / factor + _RAW_EPS))
    if factor <= 0 or raw_min > raw_max:
        raise ContractError(
            f"{source}: signal {message}.{sig.name}: range [{minimum}, {maximum}] with "
            f"factor {factor} is empty or not representable in {sig.length} bits"
        )
    return minimum, maximum, raw_min, raw_max


class MessageCodec:
    """Compiled codec of one message: typed record <-> 8-byte payload.

    Parameters
    ----------
    contract : Contract
        The loaded contract.
    name : str
        Message name; must have a record class in :data:`dbc.records.RECORD_TYPES`.

    Raises
    ------
    ContractError
        If the message, one of its bound signals, the E2E signals or attributes are
        missing, or the DLC is not 8.
    """

    def __init__(self, contract: Contract, name: str) -> None:
        if name not in RECORD_TYPES:
            raise ContractError(f"{contract.source}: the codec has no record for message {name!r}")
        msg = contract.message(name)
        self.name = name
        self.dbc_message: DbcMessage = msg
        self.frame_id: int = msg.frame_id
        self.record_type = RECORD_TYPES[name]
        if msg.length != FRAME_DLC or msg.is_extended_frame:
            raise ContractError(f"{contract.source}: message {name!r} must be 11-bit ID, DLC 8")
        profile = contract.e2e_profile(name)
        if profile != SUPPORTED_E2E_PROFILE:
            raise ContractError(
                f"{contract.source}: message {name!r} has E2EProfile {profile!r}, "
                f"the codec supports {SUPPORTED_E2E_PROFILE!r}"
            )
        self.data_id: int = contract.e2e_data_id(name)
        self.cycle_time_s: float = contract.cycle_time_s(name)
        self.crc_signal = contract.crc_signal(name)
        self.counter_signal = contract.counter_signal(name)
        names = {s.name for s in msg.signals}
        needed = [b.signal for b in bindings(self.record_type)] + [
            self.crc_signal,
            self.counter_signal,
        ]
        missing = [s for s in needed if s not in names]
        if missing:
            raise ContractError(f"{contract.source}: message {name!r} lacks signal(s) {missing}")
        signals = []
        for b in bindings(self.record_type):
            sig = msg.get_signal_by_name(b.signal)
            minimum, maximum, raw_min, raw_max = raw_limits(sig, contract.source, name)
            allowed = None
            if b.enum is not None:
                allowed = frozenset(int(m) for m in b.enum)
                if sig.choices:
                    allowed &= frozenset(int(k) for k in sig.choices)
            signals.append(
                SignalCodec(
                    b,
                    float(sig.scale),
                    float(sig.offset),
                    minimum,
                    maximum,
                    raw_min,
                    raw_max,
                    allowed,
                )
            )
        self.signals: tuple[SignalCodec, ...] = tuple(signals)
        compiled = compile_layout(
            msg, self.signals, self.counter_signal, self.record_type, self._raw
        )
        self._fast: CompiledLayout | None = (
            compiled if isinstance(compiled, CompiledLayout) else None
        )
        self._fallback_reason: str | None = compiled if isinstance(compiled, str) else None
        """Why this message takes the reference path (None: it is compiled)."""
        self._crc_states: dict[DataIdMode, tuple[int, int] | None] = {
            m: p01_crc_states(self.data_id, m) for m in DataIdMode
        }

    def _reference(self) -> MessageCodec:
        """A copy that always takes the cantools reference path (tests, benchmarks)."""
        twin = copy.copy(self)
        twin._fast = None
        twin._fallback_reason = "reference path requested"
        return twin

    # -- encode ---------------------------------------------------------------------
    def _raw(self, sc: SignalCodec, value: object) -> int:
        kind = sc.binding.kind

        def fail(reason: str) -> EncodeError:
            return EncodeError(self.name, sc.name, reason)

        if kind is FieldKind.FLOAT:
            if type(value) is not float and (
                isinstance(value, bool) or not isinstance(value, numbers.Real)
            ):
                raise fail(f"expected a number, got {value!r}")
            x = float(value)
            if not math.isfinite(x):
                raise fail(f"value {x} is not finite")
            if not sc.minimum <= x <= sc.maximum:
                raise fail(f"value {x} outside [{sc.minimum}, {sc.maximum}]")
            raw = round((x - sc.offset) / sc.factor)
        elif kind is FieldKind.BOOL:
            if not (
                isinstance(value, bool) or (isinstance(value, numbers.Integral) and value in (0, 1))
            ):
                raise fail(f"expected a bool, got {value!r}")
            raw = int(value)
        else:  # INT, ENUM
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise fail(f"expected an integer, got {value!r}")
            raw = int(value)
            if sc.allowed is not None and raw not in sc.allowed:
                raise fail(f"value {raw} is not in the value table {sorted(sc.allowed)}")
        if not sc.raw_min <= raw <= sc.raw_max:
            raise fail(
                f"value {value!r} (raw {raw}) outside raw range [{sc.raw_min}, {sc.raw_max}]"
            )
        return raw

    def _check_counter(self, counter: int) -> None:
        if (
            isinstance(counter, bool)
            or not isinstance(counter, int)
            or not 0 <= counter <= P01_COUNTER_MAX
        ):
            raise EncodeError(
                self.name,
                self.counter_signal,
                f"counter must be 0..{P01_COUNTER_MAX}, got {counter!r}",
            )

    def encode(self, record: Record, counter: int, mode: DataIdMode = DataIdMode.BOTH) -> bytes:
        """Payload of `record` with E2E counter `counter` and its CRC.

        Parameters
        ----------
        record : Record
            A record of this message's type.
        counter : int
            E2E alive counter, 0..14.
        mode : DataIdMode
            E2E profile 1 Data ID mode.

        Returns
        -------
        bytes
            8 bytes; unused bits are 0.

        Raises
        ------
        EncodeError
            On a wrong record type, a bad counter or any field out of range.
        """
        states = self._crc_states.get(mode) if isinstance(mode, int) else None
        if self._fast is None or states is None:
            return self._encode_reference(record, counter, mode)
        if type(record) is not self.record_type:
            raise EncodeError(
                self.name,
                None,
                f"expected {self.record_type.__name__}, got {type(record).__name__}",
            )
        if type(counter) is not int or not 0 <= counter <= P01_COUNTER_MAX:
            self._check_counter(counter)  # raises unless an int subclass in range
        return bytes(self._fast.pack(record, counter, states))

    def _encode_reference(self, record: Record, counter: int, mode: DataIdMode) -> bytes:
        """:meth:`encode` through cantools and the ``autosar-e2e`` package."""
        if type(record) is not self.record_type:
            raise EncodeError(
                self.name,
                None,
                f"expected {self.record_type.__name__}, got {type(record).__name__}",
            )
        self._check_counter(counter)
        raw = {sc.name: self._raw(sc, getattr(record, sc.binding.field)) for sc in self.signals}
        raw[self.crc_signal] = 0
        raw[self.counter_signal] = counter
        try:
            # every raw value was range-checked above; cantools' own strict check costs ~10 us
            data = bytearray(
                self.dbc_message.encode(raw, scaling=False, padding=False, strict=False)
            )
        except (_CantoolsEncodeError, ValueError, KeyError) as err:
            raise EncodeError(self.name, None, f"cantools: {err}") from err
        p01_protect(data, self.data_id, mode=mode)
        return bytes(data)

    # -- decode ---------------------------------------------------------------------
    def decode(self, data: bytes) -> Record | str:
        """Record from an 8-byte payload (E2E not checked here).

        Parameters
        ----------
        data : bytes
            8-byte payload.

        Returns
        -------
        Record or str
            The record, or a text saying which signal is out of range / not in its
            value table.

        Raises
        ------
        cantools.database.errors.DecodeError
            Only if cantools cannot decode the bytes (the parser catches it).
        """
        if self._fast is not None and type(data) in (bytes, bytearray) and len(data) == FRAME_DLC:
            record = self._fast.unpack(data)
            if record is not None:
                return record
        return self._decode_reference(data)  # undecodable or out of range: it says why

    def _decode_reference(self, data: bytes) -> Record | str:
        """:meth:`decode` through cantools."""
        raw = self.dbc_message.decode_simple(
            data, decode_choices=False, scaling=False, allow_excess=False
        )
        values: dict[str, object] = {}
        for sc in self.signals:
            r = int(cast(int, raw[sc.name]))
            if not sc.raw_min <= r <= sc.raw_max:
                return (
                    f"{sc.name} raw {r} = {r * sc.factor + sc.offset:g} outside "
                    f"[{sc.minimum:g}, {sc.maximum:g}]"
                )
            kind = sc.binding.kind
            if kind is FieldKind.FLOAT:
                values[sc.binding.field] = r * sc.factor + sc.offset
            elif kind is FieldKind.BOOL:
                values[sc.binding.field] = bool(r)
            elif kind is FieldKind.INT:
                values[sc.binding.field] = r
            else:
                enum = sc.binding.enum
                assert enum is not None and sc.allowed is not None
                if r not in sc.allowed:
                    return f"{sc.name} value {r} is not in the value table"
                values[sc.binding.field] = enum(r)
        return self.record_type(**values)  # type: ignore[arg-type]


DecodeFailure = (_CantoolsDecodeError, ValueError, KeyError, IndexError)
"""Exceptions :meth:`MessageCodec.decode` may raise on undecodable bytes."""


@functools.lru_cache(maxsize=64)
def message_codec(contract: Contract, name: str) -> MessageCodec:
    """Compiled (cached) codec of message `name` in `contract`."""
    return MessageCodec(contract, name)


def codecs_for(contract: Contract, names: Iterable[str]) -> dict[str, MessageCodec]:
    """Codecs of `names`, skipping contract messages that have no record class."""
    return {n: message_codec(contract, n) for n in names if n in RECORD_TYPES}


def _check_mode(mode: DataIdMode) -> DataIdMode:
    mode = DataIdMode(mode)
    if mode is DataIdMode.NIBBLE:
        # NIBBLE writes part of the Data ID into the high nibble of byte 1, where
        # several messages carry signals.
        raise ValueError("E2E Data ID mode NIBBLE is not usable with this contract's layout")
    return mode


def encode_frame(
    record: Record,
    counter: int,
    *,
    contract: Contract | None = None,
    timestamp_s: float = 0.0,
    mode: DataIdMode = DataIdMode.BOTH,
) -> can.Message:
    """One frame of `record` with an explicit E2E counter (the packer's kernel).

    Parameters
    ----------
    record : Record
        Typed record; its class names the message.
    counter : int
        E2E alive counter, 0..14.
    contract : Contract or None
        Contract to use; the shipped one if None.
    timestamp_s : float
        Frame timestamp, s (data, never read from a clock).
    mode : DataIdMode
        E2E profile 1 Data ID mode.

    Returns
    -------
    can.Message
        Standard 11-bit data frame, DLC 8.

    Raises
    ------
    EncodeError
        If the record cannot be encoded.
    """
    codec = message_codec(contract or load_contract(), type(record).MESSAGE)
    data = codec.encode(record, counter, _check_mode(mode))
    return can.Message(
        timestamp=timestamp_s,
        arbitration_id=codec.frame_id,
        is_extended_id=False,
        dlc=FRAME_DLC,
        data=data,
    )


class Packer:
    """Builds frames for the messages a node sends, owning their E2E counters.

    The first frame of each message carries counter 0; every successful
    :meth:`pack` advances that message's counter by one, 14 wrapping to 0. A record
    that fails to encode does not consume a counter value.

    Parameters
    ----------
    node : str or iterable of str or None
        Sending node(s) whose messages this packer builds (e.g. ``"MCU"``, or the
        bench's plant nodes); None packs every message that has a record class.
    contract : Contract or None
        Contract to use; the shipped one if None.
    mode : DataIdMode
        E2E profile 1 Data ID mode (BOTH by default; ALT and LOW also work).

    Raises
    ------
    ContractError
        If a message the node sends lacks what the codec needs.
    """

    def __init__(
        self,
        node: str | Iterable[str] | None,
        *,
        contract: Contract | None = None,
        mode: DataIdMode = DataIdMode.BOTH,
    ) -> None:
        self._contract = contract or load_contract()
        self._mode = _check_mode(mode)
        names = (
            self._contract.message_names if node is None else self._contract.messages_sent_by(node)
        )
        self._codecs = codecs_for(self._contract, names)
        self._counter = dict.fromkeys(self._codecs, 0)
        self._fast = self._fast_table()

    def _fast_table(self) -> dict[type, tuple[str, int, _Pack, tuple[int, int]]]:
        """Record class -> what :meth:`pack` needs, for the compiled messages."""
        table = {}
        for codec in self._codecs.values():
            states = codec._crc_states[self._mode]
            if codec._fast is not None and states is not None:
                table[codec.record_type] = (codec.name, codec.frame_id, codec._fast.pack, states)
        return table

    def _use_reference_path(self) -> None:
        """Build every frame through cantools and the package (tests, benchmarks)."""
        self._codecs = {n: c._reference() for n, c in self._codecs.items()}
        self._fast = {}

    @property
    def messages(self) -> tuple[str, ...]:
        """Names of the messages this packer builds, ordered by frame ID."""
        return tuple(self._codecs)

    @property
    def contract(self) -> Contract:
        """The contract in use."""
        return self._contract

    def next_counter(self, message_name: str) -> int:
        """Counter the next frame of `message_name` will carry."""
        return self._counter[message_name]

    def reset(self, message_name: str | None = None) -> None:
        """Restart the counter of one message (or all) at 0."""
        if message_name is not None and message_name not in self._counter:
            raise KeyError(f"{message_name!r} is not packed here; packed: {self.messages}")
        for name in self._counter if message_name is None else (message_name,):
            self._counter[name] = 0

    def pack(self, record: Record, timestamp_s: float | None = None) -> can.Message:
        """Encode `record` with the next counter and its CRC.

        Parameters
        ----------
        record : Record
            Typed record of a message this packer builds.
        timestamp_s : float or None
            Frame timestamp, s; 0.0 if None.

        Returns
        -------
        can.Message
            Standard data frame, DLC 8.

        Raises
        ------
        EncodeError
            If the message is not sent by this packer's node(s) or a field is
            out of range, not finite or of the wrong type.
        """
        fast = self._fast.get(type(record))
        if fast is not None:  # a compiled message: same checks and bytes, ~5x faster
            name, frame_id, pack, states = fast
            counter = self._counter[name]
            data = pack(record, counter, states)
            self._counter[name] = (counter + 1) % P01_COUNTER_MODULUS
            return can.Message(
                timestamp=0.0 if timestamp_s is None else timestamp_s,
                arbitration_id=frame_id,
                is_extended_id=False,
                data=data,
            )
        message = getattr(type(record), "MESSAGE", None)
        codec = self._codecs.get(message) if isinstance(message, str) else None
        if codec is None:
            raise EncodeError(
                str(message or type(record).__name__),
                None,
                f"not a message this packer builds {self.messages}",
            )
        counter = self._counter[codec.name]
        payload = codec.encode(record, counter, self._mode)
        self._counter[codec.name] = (counter + 1) % P01_COUNTER_MODULUS
        return can.Message(
            timestamp=0.0 if timestamp_s is None else timestamp_s,
            arbitration_id=codec.frame_id,
            is_extended_id=False,
            dlc=FRAME_DLC,
            data=payload,
        )
