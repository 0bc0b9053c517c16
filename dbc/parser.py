"""The receive side: E2E-checked, range-checked parsing that never raises on wire data.

Order of checks for a frame (the first failing one is the reason):

1. error or remote frame -> ``REMOTE_OR_ERROR_FRAME``
2. 29-bit identifier -> ``EXTENDED_ID``
3. identifier not received by this parser's node(s) -> ``UNKNOWN_ID``
4. CAN FD frame, DLC or data length not 8 -> ``WRONG_DLC``
5. E2E profile 1 CRC wrong -> ``CRC_MISMATCH``
6. counter 15 -> ``COUNTER_INVALID``
7. counter supervision (below) -> ``COUNTER_REPEATED`` / ``COUNTER_JUMP``
8. cantools cannot decode -> ``DECODE_ERROR``
9. a signal outside its DBC min/max or value table -> ``OUT_OF_RANGE``

Counter supervision, per message, with ``delta = (counter - last) mod 15`` and
``last`` the counter of the last frame that passed steps 1..6 and 7:

* the first frame after construction or :meth:`Parser.reset` is accepted (``last``
  is set, ``lost_frames = 0``);
* ``delta == 0``: ``COUNTER_REPEATED``, no new data, ``last`` unchanged;
* ``1 <= delta <= max_delta_counter``: accepted, ``lost_frames = delta - 1``;
* ``delta > max_delta_counter``: ``COUNTER_JUMP``, and ``last := counter`` so the
  receiver resynchronises: the next consecutive frame is accepted again.

With the default ``max_delta_counter = 1`` one lost frame therefore rejects exactly
one frame (the one after the gap); with 2, one lost frame rejects none and two lost
frames reject one. Steps 8 and 9 come after the counter update, so a well-protected
frame with implausible content still counts as received for the E2E state (AUTOSAR
E2E checks communication, plausibility is the application's). A frame rejected at
steps 1..6 changes no counter state. Counter state is not reset by a timeout; call
:meth:`Parser.reset` to accept the first frame after a timeout unconditionally.

Speed: a well-formed frame of a compiled message (:mod:`dbc.fastpath`) is checked
and decoded inline (table CRC, integer bit fields, records built without the frozen
``__init__``); anything else, including every frame that is going to be rejected,
goes through the step-by-step code, so reasons, details and counts are the same.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType

import can

from .codec import FRAME_DLC, DecodeFailure, MessageCodec, codecs_for
from .contract import Contract, load_contract
from .e2e_profiles import (
    P01_COUNTER_INVALID,
    P01_COUNTER_MODULUS,
    DataIdMode,
    counter_delta,
    p01_counter,
    p01_crc,
    p01_crc8,
)
from .fastpath import slots_constructor
from .records import Record

__all__ = ["Accepted", "ParseResult", "Parser", "ParserStats", "RejectReason", "Rejected"]

_MAX_DELTA_LIMIT = 2


class RejectReason(Enum):
    """Why a frame was rejected."""

    UNKNOWN_ID = "unknown_id"
    WRONG_DLC = "wrong_dlc"
    REMOTE_OR_ERROR_FRAME = "remote_or_error_frame"
    EXTENDED_ID = "extended_id"
    CRC_MISMATCH = "crc_mismatch"
    COUNTER_REPEATED = "counter_repeated"
    COUNTER_JUMP = "counter_jump"
    COUNTER_INVALID = "counter_invalid"
    OUT_OF_RANGE = "out_of_range"
    DECODE_ERROR = "decode_error"


@dataclass(frozen=True, slots=True)
class Accepted:
    """A frame that passed every check.

    Attributes
    ----------
    record : Record
        The decoded typed record.
    message : str
        Message name.
    counter : int
        E2E counter of the frame, 0..14.
    timestamp_s : float
        The frame's timestamp, s (as carried by the ``can.Message``).
    lost_frames : int
        Frames missing before this one according to the counter (0..max_delta-1).
    """

    record: Record
    message: str
    counter: int
    timestamp_s: float
    lost_frames: int = 0


@dataclass(frozen=True, slots=True)
class Rejected:
    """A frame that failed a check.

    Attributes
    ----------
    reason : RejectReason
        The first failed check.
    detail : str
        Human-readable specifics (IDs, counters, signal names).
    message : str or None
        Message name if the frame was identified as one this parser receives.
    frame_id : int
        Arbitration ID of the frame.
    timestamp_s : float
        The frame's timestamp, s.
    """

    reason: RejectReason
    detail: str
    message: str | None
    frame_id: int
    timestamp_s: float


ParseResult = Accepted | Rejected
"""What :meth:`Parser.parse` returns."""

_new_accepted: Callable[[Record, str, int, float, int], Accepted] = slots_constructor(Accepted)
"""``Accepted(record, message, counter, timestamp_s, lost_frames)`` without the frozen
``__init__``."""
_Unpack = Callable[[bytearray], Record | None]


def counter_verdict(
    name: str, last: int | None, counter: int, max_delta: int, modulus: int = P01_COUNTER_MODULUS
) -> tuple[RejectReason | None, str, int]:
    """Counter supervision of one frame (module docstring): ``(reason, detail, lost)``.

    ``reason`` is None for new data (``lost`` frames missing before it), COUNTER_REPEATED
    (no new data, keep ``last``) or COUNTER_JUMP (resynchronise ``last`` on ``counter``).
    One rule for the contract's parser and the mapped (bring-your-own DBC) parser.
    """
    if last is None:
        return None, "", 0
    delta = counter_delta(counter, last, modulus)
    if delta == 0:
        return RejectReason.COUNTER_REPEATED, f"{name}: counter {counter} repeated", 0
    if delta > max_delta:
        return (
            RejectReason.COUNTER_JUMP,
            f"{name}: counter {last} -> {counter} ({delta - 1} lost, max delta {max_delta})",
            0,
        )
    return None, "", delta - 1


@dataclass(frozen=True)
class ParserStats:
    """Snapshot of a parser's counts.

    Attributes
    ----------
    accepted : Mapping[str, int]
        Accepted frames per message (every parsed message present, maybe 0).
    rejected : Mapping[str, Mapping[RejectReason, int]]
        Rejected frames per identified message and reason.
    by_reason : Mapping[RejectReason, int]
        All rejected frames per reason, identified or not.
    unknown_ids : Mapping[int, int]
        ``UNKNOWN_ID`` frames per 11-bit identifier.
    """

    accepted: Mapping[str, int]
    rejected: Mapping[str, Mapping[RejectReason, int]]
    by_reason: Mapping[RejectReason, int]
    unknown_ids: Mapping[int, int]

    @property
    def total_accepted(self) -> int:
        """Accepted frames over all messages."""
        return sum(self.accepted.values())

    @property
    def total_rejected(self) -> int:
        """Rejected frames over all reasons."""
        return sum(self.by_reason.values())


@dataclass
class _Counts:
    accepted: Counter[str] = field(default_factory=Counter)
    rejected: dict[str, Counter[RejectReason]] = field(default_factory=dict)
    by_reason: Counter[RejectReason] = field(default_factory=Counter)
    unknown_ids: Counter[int] = field(default_factory=Counter)


class Parser:
    """Parses the frames a node receives into typed records, E2E-supervised.

    Parameters
    ----------
    node : str or iterable of str or None
        Receiving node(s), e.g. ``"MCU"``; the parser accepts only the messages
        they receive. None parses every message of the contract (log analysis).
    contract : Contract or None
        Contract to use; the shipped one if None.
    max_delta_counter : int
        Largest accepted counter advance, 1 (consecutive, default) or 2.
    mode : DataIdMode
        E2E profile 1 Data ID mode, BOTH by default.

    Raises
    ------
    ValueError
        If `max_delta_counter` is not 1 or 2 (beyond two lost frames the timeout
        supervision, k = 3 cycles, is the right detector).
    ContractError
        If a received message lacks what the codec needs.
    """

    def __init__(
        self,
        node: str | Iterable[str] | None,
        *,
        contract: Contract | None = None,
        max_delta_counter: int = 1,
        mode: DataIdMode = DataIdMode.BOTH,
    ) -> None:
        if not 1 <= max_delta_counter <= _MAX_DELTA_LIMIT:
            raise ValueError(
                f"max_delta_counter must be 1..{_MAX_DELTA_LIMIT}, got {max_delta_counter}"
            )
        self._contract = contract or load_contract()
        names = (
            self._contract.message_names
            if node is None
            else self._contract.messages_received_by(node)
        )
        self._codecs: dict[str, MessageCodec] = codecs_for(self._contract, names)
        self._by_id = {c.frame_id: c for c in self._codecs.values()}
        self._max_delta = max_delta_counter
        self._mode = DataIdMode(mode)
        self._node = (
            "all nodes" if node is None else str(node if isinstance(node, str) else list(node))
        )
        self._last: dict[str, int | None] = dict.fromkeys(self._codecs)
        self._counts = _Counts()
        self._fast = self._fast_table()

    def _fast_table(self) -> dict[int, tuple[MessageCodec, str, _Unpack, tuple[int, int]]]:
        """Frame ID -> what the inline path of :meth:`parse` needs, for compiled messages."""
        table: dict[int, tuple[MessageCodec, str, _Unpack, tuple[int, int]]] = {}
        for fid, codec in self._by_id.items():
            states = codec._crc_states.get(self._mode)
            if codec._fast is not None and states is not None:
                table[fid] = (codec, codec.name, codec._fast.unpack, states)
        return table

    def _use_reference_path(self) -> None:
        """Parse every frame through the step-by-step code, cantools and the package."""
        self._codecs = {n: c._reference() for n, c in self._codecs.items()}
        self._by_id = {c.frame_id: c for c in self._codecs.values()}
        self._fast = {}

    # -- configuration --------------------------------------------------------------
    @property
    def messages(self) -> tuple[str, ...]:
        """Names of the messages this parser accepts, ordered by frame ID."""
        return tuple(self._codecs)

    @property
    def frame_ids(self) -> frozenset[int]:
        """Arbitration IDs this parser accepts."""
        return frozenset(self._by_id)

    def can_filters(self) -> list[dict[str, int | bool]]:
        """python-can receive filters (``can_filters=``) for exactly these frames."""
        return [
            {"can_id": fid, "can_mask": 0x7FF, "extended": False} for fid in sorted(self._by_id)
        ]

    def reset(self, message_name: str | None = None) -> None:
        """Forget the counter state of one message (or all): next frame is 'first'."""
        if message_name is not None and message_name not in self._last:
            raise KeyError(f"{message_name!r} is not parsed here; parsed: {self.messages}")
        for name in self._last if message_name is None else (message_name,):
            self._last[name] = None

    # -- stats ----------------------------------------------------------------------
    @property
    def stats(self) -> ParserStats:
        """Counts of accepted and rejected frames so far (a read-only snapshot)."""
        c = self._counts
        return ParserStats(
            accepted=MappingProxyType({n: c.accepted[n] for n in self._codecs}),
            rejected=MappingProxyType(
                {n: MappingProxyType(dict(r)) for n, r in c.rejected.items()}
            ),
            by_reason=MappingProxyType(dict(c.by_reason)),
            unknown_ids=MappingProxyType(dict(c.unknown_ids)),
        )

    def _reject(
        self,
        reason: RejectReason,
        detail: str,
        message: str | None,
        frame_id: int,
        timestamp_s: float,
    ) -> Rejected:
        c = self._counts
        c.by_reason[reason] += 1
        if message is not None:
            c.rejected.setdefault(message, Counter())[reason] += 1
        elif reason is RejectReason.UNKNOWN_ID:
            c.unknown_ids[frame_id] += 1
        return Rejected(reason, detail, message, frame_id, timestamp_s)

    # -- parsing --------------------------------------------------------------------
    def parse(self, msg: can.Message) -> ParseResult:
        """Check and decode one frame; never raises on wire data.

        Parameters
        ----------
        msg : can.Message
            A received frame.

        Returns
        -------
        Accepted or Rejected
            See the module docstring for the order of checks.
        """
        # Inline path: only a classic 11-bit data frame of a compiled message with 8 data
        # bytes, a correct CRC and an acceptable counter gets past these checks; the
        # rest go to _parse_steps *before* any state changes, which then rejects them
        # exactly as documented.
        fid, ts, data = msg.arbitration_id, msg.timestamp, msg.data
        fast = self._fast.get(fid) if type(fid) is int else None
        if (
            fast is None
            or msg.is_extended_id
            or msg.is_error_frame
            or msg.is_remote_frame
            or msg.is_fd
            or msg.dlc != FRAME_DLC
            or type(data) is not bytearray
            or len(data) != FRAME_DLC
            or type(ts) is not float
        ):
            return self._parse_steps(msg)
        codec, name, unpack, states = fast
        byte1 = data[1]
        if data[0] != p01_crc8(data, states[byte1 & 1]):
            return self._parse_steps(msg)
        counter = byte1 & 0x0F
        if counter == P01_COUNTER_INVALID:
            return self._parse_steps(msg)
        last = self._last[name]
        if last is None:
            lost = 0
        else:
            lost = (counter - last) % P01_COUNTER_MODULUS - 1
            if not 0 <= lost < self._max_delta:  # repeated or jump
                return self._parse_steps(msg)
        self._last[name] = counter
        record = unpack(data)
        if record is None:  # out of range: the checked decode says which signal
            return self._decode_step(codec, bytes(data), counter, lost, fid, ts)
        self._counts.accepted[name] += 1
        return _new_accepted(record, name, counter, ts, lost)

    def _parse_steps(self, msg: can.Message) -> ParseResult:
        """:meth:`parse`, one documented check after the other."""
        ts = float(msg.timestamp)
        fid = int(msg.arbitration_id)
        codec = None if msg.is_extended_id else self._by_id.get(fid)
        name = None if codec is None else codec.name
        id_text = f"0x{fid:08X}" if msg.is_extended_id else f"0x{fid:03X}"
        if msg.is_error_frame or msg.is_remote_frame:
            kind = "error" if msg.is_error_frame else "remote"
            return self._reject(
                RejectReason.REMOTE_OR_ERROR_FRAME, f"{kind} frame {id_text}", name, fid, ts
            )
        if msg.is_extended_id:
            return self._reject(
                RejectReason.EXTENDED_ID, f"29-bit identifier {id_text}", None, fid, ts
            )
        if codec is None:
            known = self._contract.message_by_id(fid)
            detail = (
                f"{id_text} is not in the contract"
                if known is None
                else f"{id_text} {known.name} is not received by {self._node}"
            )
            return self._reject(RejectReason.UNKNOWN_ID, detail, None, fid, ts)
        assert name is not None
        data = bytes(msg.data)
        if msg.is_fd or msg.dlc != FRAME_DLC or len(data) != FRAME_DLC:
            fd = "CAN FD frame, " if msg.is_fd else ""
            return self._reject(
                RejectReason.WRONG_DLC,
                f"{name}: {fd}DLC {msg.dlc}, {len(data)} data bytes, expected {FRAME_DLC}",
                name,
                fid,
                ts,
            )
        expected_crc = p01_crc(data, codec.data_id, mode=self._mode)
        if data[0] != expected_crc:
            return self._reject(
                RejectReason.CRC_MISMATCH,
                f"{name}: CRC 0x{data[0]:02X}, expected 0x{expected_crc:02X}",
                name,
                fid,
                ts,
            )
        counter = p01_counter(data)
        if counter == P01_COUNTER_INVALID:
            return self._reject(
                RejectReason.COUNTER_INVALID, f"{name}: counter 15 is invalid", name, fid, ts
            )
        reason, detail, lost = counter_verdict(name, self._last[name], counter, self._max_delta)
        if reason is not RejectReason.COUNTER_REPEATED:
            self._last[name] = counter  # new data, or resynchronise on a jump
        if reason is not None:
            return self._reject(reason, detail, name, fid, ts)
        return self._decode_step(codec, data, counter, lost, fid, ts)

    def _decode_step(
        self, codec: MessageCodec, data: bytes, counter: int, lost: int, fid: int, ts: float
    ) -> ParseResult:
        """Steps 8 and 9, after the counter state was updated."""
        name = codec.name
        try:
            decoded = codec.decode(data)
        except DecodeFailure as err:
            return self._reject(RejectReason.DECODE_ERROR, f"{name}: {err}", name, fid, ts)
        if isinstance(decoded, str):
            return self._reject(RejectReason.OUT_OF_RANGE, f"{name}: {decoded}", name, fid, ts)
        self._counts.accepted[name] += 1
        return Accepted(decoded, name, counter, ts, lost)
