"""Frames of a user's CAN matrix <-> the bench's quantities, through a resolved mapping.

:func:`dbc.mapped.check.load_mapping` turns a mapping file and its DBC into a
:class:`ResolvedMapping` (one :class:`MessagePlan` per mapped message); this module encodes
and decodes those messages:

* :class:`MappedPacker` builds frames from quantity values (or contract records), filling in
  counters and CRCs and cycling the pages of a multiplexed message (page 0, 1, 0, 1, ...).
  Like the contract's packer, a sender saturates: a value outside the signal's range is sent
  at the limit and counted in ``saturated``.
* :class:`MappedParser` checks and decodes received frames into quantity values, with the
  same reject reasons and counter supervision as :class:`dbc.parser.Parser`.
* :class:`MappedRecordParser` is the plant's receive side: the controller's frames as the
  contract's records (:class:`dbc.TorqueCmd`), so the plant node needs no other change.

Counters and CRCs (:class:`dbc.mapped.e2e.Protection`): AUTOSAR E2E profile 1 with the CRC
in any byte and the counter in any nibble, profile 2, a plain alive counter, or none.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any, cast

import can
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal
from cantools.database.errors import DecodeError as _CantoolsDecodeError
from cantools.database.errors import EncodeError as _CantoolsEncodeError

from ..contract import Contract
from ..errors import EncodeError
from ..parser import Accepted, ParserStats, Rejected, RejectReason, counter_verdict
from ..records import FieldKind, Record
from .e2e import Protection, extract_bits, signal_bits
from .format import QuantityMap
from .quantities import Direction, QuantitySpec, record_from_values

__all__ = [
    "MappedFrame",
    "MappedMessageCodec",
    "MappedPacker",
    "MappedParser",
    "MappedRecordParser",
    "MessagePlan",
    "ResolvedMapping",
    "SignalBinding",
]

_MAX_DELTA_LIMIT = 2


# -- the resolved mapping -------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SignalBinding:
    """One quantity bound to one signal, with everything the codec needs."""

    qmap: QuantityMap
    signal: DbcSignal
    raw_min: int
    raw_max: int
    pages: frozenset[int] | None
    """Multiplexer values the signal is sent on; None if not multiplexed."""
    to_raw: Mapping[int, int] | None = None
    """Enum member -> raw value (the first one written)."""
    from_raw: Mapping[int, int] | None = None
    """Raw value -> enum member."""

    @property
    def quantity(self) -> QuantitySpec:
        return self.qmap.quantity

    @property
    def name(self) -> str:
        return self.qmap.quantity.name


@dataclass(frozen=True, eq=False)
class MessagePlan:
    """One mapped message: its bindings, protection, fixed signals and pages."""

    name: str
    dbc_message: DbcMessage
    direction: Direction
    cycle_time_s: float | None
    bindings: tuple[SignalBinding, ...]
    protection: Protection
    fill: Mapping[str, int]
    """Raw value of every signal (constants, start values, 0), overwritten by bindings."""
    pages: tuple[int | None, ...] = (None,)
    """Multiplexer values sent in turn; ``(None,)`` if the message is not multiplexed."""
    mux_signal: str | None = None

    @property
    def frame_id(self) -> int:
        return int(self.dbc_message.frame_id)

    @property
    def is_extended(self) -> bool:
        return bool(self.dbc_message.is_extended_frame)

    @property
    def dlc(self) -> int:
        return int(self.dbc_message.length)

    @property
    def id_text(self) -> str:
        return f"0x{self.frame_id:08X}" if self.is_extended else f"0x{self.frame_id:03X}"

    @property
    def records(self) -> tuple[type[Record], ...]:
        """Contract records whose quantities this message carries, in first-use order."""
        return tuple(dict.fromkeys(b.quantity.record for b in self.bindings))


@dataclass(frozen=True, eq=False)
class ResolvedMapping:
    """A mapping file checked against its DBC, ready for the codec."""

    source: str
    contract: Contract
    """The user's DBC."""
    plant_nodes: tuple[str, ...]
    ecu_node: str | None
    messages: Mapping[str, MessagePlan]

    def plans(self, direction: Direction | None = None) -> tuple[MessagePlan, ...]:
        """Plans of one direction (all if None), ordered by frame ID."""
        return tuple(
            sorted(
                (
                    p
                    for p in self.messages.values()
                    if direction is None or p.direction is direction
                ),
                key=lambda p: (p.frame_id, p.is_extended),
            )
        )

    def frame_keys(self, direction: Direction | None = None) -> frozenset[tuple[int, bool]]:
        """``(arbitration ID, is_extended)`` of the messages of one direction (all if None)."""
        return frozenset((p.frame_id, p.is_extended) for p in self.plans(direction))


# -- one message ----------------------------------------------------------------------
class MappedMessageCodec:
    """Quantity values <-> payload of one mapped message (protection applied separately)."""

    def __init__(self, plan: MessagePlan) -> None:
        self.plan = plan
        self._msg = plan.dbc_message
        self._keys = {b.name: f"{plan.name}.{b.signal.name}" for b in plan.bindings}

    def encode(
        self,
        values: Mapping[str, object],
        counter: int,
        page: int | None,
        saturated: Counter[str] | None = None,
    ) -> bytearray:
        """Payload of one frame: bound signals from `values`, counter and CRC filled in.

        Raises
        ------
        EncodeError
            If a bound quantity is missing from `values` or an enum member has no raw
            value in the mapping.
        """
        plan = self.plan
        raw = dict(plan.fill)
        if plan.mux_signal is not None and page is not None:
            raw[plan.mux_signal] = page
        for b in plan.bindings:
            if b.pages is not None and page not in b.pages:
                continue
            sig = b.signal
            try:
                value = values[b.name]
            except KeyError:
                raise EncodeError(plan.name, sig.name, f"no value for {b.name}") from None
            kind = b.quantity.kind
            if kind is FieldKind.ENUM:
                assert b.to_raw is not None
                r = b.to_raw.get(int(value))  # type: ignore[call-overload]
                if r is None:
                    raise EncodeError(
                        plan.name, sig.name, f"{b.name} = {value!r} has no raw value in the mapping"
                    )
            elif kind is FieldKind.BOOL:
                r = int(bool(value)) ^ int(b.qmap.invert)
            else:
                x = float(value)  # type: ignore[arg-type]
                if math.isnan(x):
                    r = b.raw_min
                else:
                    phys = b.qmap.to_signal(x)
                    r = (
                        round((phys - sig.offset) / sig.scale)
                        if math.isfinite(phys)
                        else (b.raw_max if phys > 0 else b.raw_min)
                    )
                if not b.raw_min <= r <= b.raw_max:  # a sender saturates
                    r = b.raw_min if r < b.raw_min else b.raw_max
                    if saturated is not None:
                        saturated[self._keys[b.name]] += 1
            raw[sig.name] = r
        try:
            data = bytearray(self._msg.encode(raw, scaling=False, padding=False, strict=False))
        except (_CantoolsEncodeError, ValueError, KeyError) as err:
            raise EncodeError(plan.name, None, f"cantools: {err}") from err
        plan.protection.protect(data, counter)
        return data

    def decode(self, data: bytes | bytearray) -> dict[str, object] | str:
        """Quantity values of a payload (protection not checked here), or why not.

        Returns
        -------
        dict or str
            Quantity name -> value for the bound signals present (for a multiplexed
            message: on the frame's page), or a text naming the signal that is out of
            range or has a value the mapping does not know.

        Raises
        ------
        cantools.database.errors.DecodeError
            If cantools cannot decode the bytes.
        """
        raw = cast(
            Mapping[str, Any], self._msg.decode(bytes(data), decode_choices=False, scaling=False)
        )
        out: dict[str, object] = {}
        for b in self.plan.bindings:
            sig = b.signal
            if sig.name not in raw:
                continue
            r = int(raw[sig.name])
            if not b.raw_min <= r <= b.raw_max:
                return (
                    f"{sig.name} raw {r} = {r * sig.scale + sig.offset:g} outside "
                    f"[{b.raw_min * sig.scale + sig.offset:g}, "
                    f"{b.raw_max * sig.scale + sig.offset:g}]"
                )
            kind = b.quantity.kind
            if kind is FieldKind.ENUM:
                assert b.from_raw is not None and b.quantity.enum is not None
                member = b.from_raw.get(r)
                if member is None:
                    return f"{sig.name} value {r} is not mapped to {b.quantity.enum.__name__}"
                out[b.name] = b.quantity.enum(member)
            elif kind is FieldKind.BOOL:
                if r not in (0, 1):
                    return f"{sig.name} value {r} is not a flag (0 or 1)"
                out[b.name] = bool(r ^ int(b.qmap.invert))
            else:
                q = b.qmap.to_quantity(r * sig.scale + sig.offset)
                out[b.name] = round(q) if kind is FieldKind.INT else q
        return out


def _frame_key(msg: can.Message) -> tuple[int, bool]:
    return int(msg.arbitration_id), bool(msg.is_extended_id)


# -- packer ---------------------------------------------------------------------------
class MappedPacker:
    """Builds the frames of one direction's mapped messages, owning counters and pages.

    Parameters
    ----------
    mapping : ResolvedMapping
        The resolved mapping.
    direction : Direction
        TX: the bench's messages (the plant node); RX: the controller's (an emulated
        supplier ECU, tests).
    saturated : Counter or None
        Where saturated values are counted, by ``"MESSAGE.SIGNAL"`` (a new Counter if None).
    """

    def __init__(
        self,
        mapping: ResolvedMapping,
        direction: Direction = Direction.TX,
        *,
        saturated: Counter[str] | None = None,
    ) -> None:
        self.mapping = mapping
        self._plans = {p.name: p for p in mapping.plans(direction)}
        self._codecs = {n: MappedMessageCodec(p) for n, p in self._plans.items()}
        self._counter = dict.fromkeys(self._plans, 0)
        self._page = dict.fromkeys(self._plans, 0)
        self.saturated: Counter[str] = Counter() if saturated is None else saturated
        self._fields = {
            n: tuple((b.name, b.quantity.record, b.quantity.field) for b in p.bindings)
            for n, p in self._plans.items()
        }

    @property
    def messages(self) -> tuple[str, ...]:
        """Names of the messages built here, ordered by frame ID."""
        return tuple(self._plans)

    @property
    def owned_ids(self) -> frozenset[tuple[int, bool]]:
        """``(arbitration ID, is_extended)`` of every frame this packer builds."""
        return frozenset((p.frame_id, p.is_extended) for p in self._plans.values())

    def plan(self, name: str) -> MessagePlan:
        return self._plans[name]

    def cycle_time_s(self, name: str) -> float:
        """Period of message `name` from the user's DBC, s."""
        cycle = self._plans[name].cycle_time_s
        if cycle is None:
            raise KeyError(f"{name} has no GenMsgCycleTime")
        return cycle

    def sources(self, name: str) -> tuple[str, ...]:
        """Contract messages whose records feed message `name`."""
        return tuple(r.MESSAGE for r in self._plans[name].records)

    def pack(
        self, name: str, values: Mapping[str, object], timestamp_s: float = 0.0
    ) -> can.Message:
        """The next frame of `name` from quantity values (next counter, next page).

        Raises
        ------
        KeyError
            If `name` is not built here.
        EncodeError
            If a bound quantity is missing or an enum member has no raw value.
        """
        plan = self._plans[name]
        pages = plan.pages
        page = pages[self._page[name] % len(pages)]
        counter = self._counter[name]
        data = self._codecs[name].encode(values, counter, page, self.saturated)
        prot = plan.protection
        if prot.has_counter:
            self._counter[name] = (counter + 1) % prot.counter_modulus
        self._page[name] += 1
        return can.Message(
            timestamp=timestamp_s,
            arbitration_id=plan.frame_id,
            is_extended_id=plan.is_extended,
            dlc=plan.dlc,
            data=data,
        )

    def pack_records(
        self, name: str, records: Mapping[str, Record] | Iterable[Record], timestamp_s: float = 0.0
    ) -> can.Message:
        """:meth:`pack` with the quantity values read from contract records."""
        by_type = {
            type(r): r for r in (records.values() if isinstance(records, Mapping) else records)
        }
        values = {
            q: getattr(by_type[rec], fname)
            for q, rec, fname in self._fields[name]
            if rec in by_type
        }
        return self.pack(name, values, timestamp_s)


# -- parser ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class MappedFrame:
    """A mapped frame that passed every check."""

    message: str
    values: Mapping[str, object]
    """Quantity name -> value (for a multiplexed message: the page's quantities)."""
    counter: int | None
    timestamp_s: float
    lost_frames: int = 0
    page: int | None = None


class MappedParser:
    """Checks and decodes frames of one direction's mapped messages; never raises on wire data.

    Checks, the first failing one is the reason (as :class:`dbc.parser.Parser`): error or
    remote frame; identifier not mapped here (``UNKNOWN_ID``); CAN FD or DLC not the DBC's;
    CRC; counter value invalid (P01: 15); counter supervision (repeated, jump; first frame
    accepted, resynchronised after a jump); cantools decode; signal range / unmapped enum
    value (``OUT_OF_RANGE``).

    Parameters
    ----------
    mapping : ResolvedMapping
        The resolved mapping.
    direction : Direction or None
        RX: the controller's messages (the plant node); TX: the bench's (an emulated
        supplier ECU); None: all (listen-only reports).
    max_delta_counter : int
        Largest accepted counter advance, 1 or 2.
    """

    def __init__(
        self,
        mapping: ResolvedMapping,
        direction: Direction | None = Direction.RX,
        *,
        max_delta_counter: int = 1,
    ) -> None:
        if not 1 <= max_delta_counter <= _MAX_DELTA_LIMIT:
            raise ValueError(
                f"max_delta_counter must be 1..{_MAX_DELTA_LIMIT}, got {max_delta_counter}"
            )
        self.mapping = mapping
        self._plans = {(p.frame_id, p.is_extended): p for p in mapping.plans(direction)}
        self._codecs = {k: MappedMessageCodec(p) for k, p in self._plans.items()}
        self._max_delta = max_delta_counter
        self._last: dict[str, int | None] = {p.name: None for p in self._plans.values()}
        self._accepted: Counter[str] = Counter()
        self._rejected: dict[str, Counter[RejectReason]] = {}
        self._by_reason: Counter[RejectReason] = Counter()
        self._unknown: Counter[int] = Counter()

    @property
    def messages(self) -> tuple[str, ...]:
        return tuple(p.name for p in self._plans.values())

    @property
    def frame_keys(self) -> frozenset[tuple[int, bool]]:
        return frozenset(self._plans)

    def reset(self) -> None:
        """Forget every message's counter state (the next frame is 'first')."""
        self._last = dict.fromkeys(self._last)

    @property
    def stats(self) -> ParserStats:
        """Counts so far, by mapped message name (a read-only snapshot)."""
        return ParserStats(
            accepted=MappingProxyType({n: self._accepted[n] for n in self._last}),
            rejected=MappingProxyType(
                {n: MappingProxyType(dict(r)) for n, r in self._rejected.items()}
            ),
            by_reason=MappingProxyType(dict(self._by_reason)),
            unknown_ids=MappingProxyType(dict(self._unknown)),
        )

    def _reject(
        self, reason: RejectReason, detail: str, name: str | None, fid: int, ts: float
    ) -> Rejected:
        self._by_reason[reason] += 1
        if name is not None:
            self._rejected.setdefault(name, Counter())[reason] += 1
        elif reason is RejectReason.UNKNOWN_ID:
            self._unknown[fid] += 1
        return Rejected(reason, detail, name, fid, ts)

    def parse(self, msg: can.Message) -> MappedFrame | Rejected:
        """Check and decode one frame."""
        ts = float(msg.timestamp)
        fid = int(msg.arbitration_id)
        key = _frame_key(msg)
        plan = self._plans.get(key)
        name = None if plan is None else plan.name
        id_text = f"0x{fid:08X}" if msg.is_extended_id else f"0x{fid:03X}"
        if msg.is_error_frame or msg.is_remote_frame:
            kind = "error" if msg.is_error_frame else "remote"
            return self._reject(
                RejectReason.REMOTE_OR_ERROR_FRAME, f"{kind} frame {id_text}", name, fid, ts
            )
        if plan is None:
            known = self.mapping.contract.message_by_id(fid)
            detail = (
                f"{id_text} is not in {self.mapping.contract.source}"
                if known is None
                else f"{id_text} {known.name} is not mapped here"
            )
            return self._reject(RejectReason.UNKNOWN_ID, detail, None, fid, ts)
        assert name is not None
        data = bytes(msg.data)
        if msg.is_fd or msg.dlc != plan.dlc or len(data) != plan.dlc:
            fd = "CAN FD frame, " if msg.is_fd else ""
            return self._reject(
                RejectReason.WRONG_DLC,
                f"{name}: {fd}DLC {msg.dlc}, {len(data)} data bytes, expected {plan.dlc}",
                name,
                fid,
                ts,
            )
        prot = plan.protection
        if not prot.crc_ok(data):
            return self._reject(
                RejectReason.CRC_MISMATCH, f"{name}: {prot.kind} CRC wrong", name, fid, ts
            )
        counter: int | None = None
        lost = 0
        if prot.has_counter:
            counter = prot.counter_of(data)
            if counter >= prot.counter_modulus:
                return self._reject(
                    RejectReason.COUNTER_INVALID,
                    f"{name}: counter {counter} is invalid (0..{prot.counter_modulus - 1})",
                    name,
                    fid,
                    ts,
                )
            reason, detail, lost = counter_verdict(
                name, self._last[name], counter, self._max_delta, prot.counter_modulus
            )
            if reason is not RejectReason.COUNTER_REPEATED:
                self._last[name] = counter  # new data, or resynchronise on a jump
            if reason is not None:
                return self._reject(reason, detail, name, fid, ts)
        try:
            values = self._codecs[key].decode(data)
        except (_CantoolsDecodeError, ValueError, KeyError, IndexError) as err:
            return self._reject(RejectReason.DECODE_ERROR, f"{name}: {err}", name, fid, ts)
        if isinstance(values, str):
            return self._reject(RejectReason.OUT_OF_RANGE, f"{name}: {values}", name, fid, ts)
        self._accepted[name] += 1
        page = None
        if plan.mux_signal is not None:
            page = extract_bits(
                data, signal_bits(plan.dbc_message.get_signal_by_name(plan.mux_signal))
            )
        return MappedFrame(name, MappingProxyType(values), counter, ts, lost, page)


class MappedRecordParser:
    """The plant's receive side on a user's matrix: frames as contract records.

    Every accepted frame of the mapped receive message becomes a
    :class:`dbc.parser.Accepted` holding the contract record (:class:`dbc.TorqueCmd`, with
    the defaults of :func:`dbc.mapped.format.record_from_values` for unbound quantities) under
    the contract's message name; a rejected one a :class:`dbc.parser.Rejected` under that
    name too. So the plant node, its watchdog and its supervisor see what they would see on
    the contract.
    """

    def __init__(self, mapping: ResolvedMapping, *, max_delta_counter: int = 1) -> None:
        self._parser = MappedParser(mapping, Direction.RX, max_delta_counter=max_delta_counter)
        self._record: dict[str, type[Record]] = {}
        for plan in mapping.plans(Direction.RX):
            records = plan.records
            if len(records) != 1:
                raise ValueError(
                    f"{plan.name}: carries quantities of {len(records)} records, "
                    "the receive side supports one"
                )
            self._record[plan.name] = records[0]

    @property
    def messages(self) -> tuple[str, ...]:
        """Contract names of the records received."""
        return tuple(dict.fromkeys(r.MESSAGE for r in self._record.values()))

    @property
    def frame_keys(self) -> frozenset[tuple[int, bool]]:
        return self._parser.frame_keys

    def reset(self) -> None:
        self._parser.reset()

    @property
    def stats(self) -> ParserStats:
        """Counts by contract message name."""
        s = self._parser.stats
        accepted: Counter[str] = Counter()
        for n, k in s.accepted.items():
            accepted[self._record[n].MESSAGE] += k
        rejected = {self._record[n].MESSAGE: r for n, r in s.rejected.items()}
        return ParserStats(
            accepted=MappingProxyType(dict(accepted)),
            rejected=MappingProxyType(rejected),
            by_reason=s.by_reason,
            unknown_ids=s.unknown_ids,
        )

    def parse(self, msg: can.Message) -> Accepted | Rejected:
        """Check and decode one frame into a contract record."""
        res = self._parser.parse(msg)
        if isinstance(res, Rejected):
            if res.message is None:
                return res
            return replace(res, message=self._record[res.message].MESSAGE)
        record = record_from_values(self._record[res.message], res.values)
        return Accepted(
            record,
            record.MESSAGE,
            0 if res.counter is None else res.counter,
            res.timestamp_s,
            res.lost_frames,
        )
