"""Bus wrappers for a real controller: the plant's transmit guard and a "supplier ECU".

:class:`TxGuard` is the one place the plant node's frames leave through: it raises
:class:`hil.errors.ForeignFrameError` on any identifier the plant does not own in the contract
or the mapping (and on everything in listen-only mode), so a bug or a bad mapping can never put
a frame of another ECU on a real bus.

:class:`SupplierEcuBus` puts the project's own motor-controller emulator
(:class:`ecu_sim.node.EcuNode`) behind a user's CAN matrix: it decodes the bench's mapped
frames into the contract's records for the ECU and encodes the ECU's torque command into the
mapped message. With it a closed loop runs through a mapping on the virtual bus exactly as a
real supplier ECU would see it (``tests/mapping/test_mapped_closed_loop.py``).
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterable
from typing import Any

import can

import dbc
from dbc.mapped.codec import MappedFrame, MappedPacker, MappedParser, ResolvedMapping
from dbc.mapped.quantities import Direction, quantity_catalogue, record_from_values
from dbc.records import FieldKind
from hil.errors import ForeignFrameError

__all__ = ["SupplierEcuBus", "TxGuard"]


def _id_text(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"


class TxGuard:
    """Wraps the plant's bus: sends only data frames with identifiers the plant owns.

    Parameters
    ----------
    bus : can.BusABC or bus-like
        The bus (or a wrapper of it) the frames go to; everything but :meth:`send` is
        passed through.
    owned : iterable of (int, bool)
        ``(arbitration ID, is_extended)`` of the plant's messages.
    listen_only : bool
        Send nothing at all.
    who : str
        Named in the error message.
    """

    def __init__(
        self,
        bus: Any,
        owned: Iterable[tuple[int, bool]],
        *,
        listen_only: bool = False,
        who: str = "plant",
    ) -> None:
        self.bus = bus
        self.listen_only = listen_only
        self.owned: frozenset[tuple[int, bool]] = frozenset() if listen_only else frozenset(owned)
        self.who = who
        self.refused = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send `msg` if the plant owns its identifier.

        Raises
        ------
        ForeignFrameError
            In listen-only mode, for a remote or error frame, or for an identifier the plant
            does not own; nothing is sent.
        """
        key = (int(msg.arbitration_id), bool(msg.is_extended_id))
        if key not in self.owned or msg.is_remote_frame or msg.is_error_frame:
            self.refused += 1
            ident = _id_text(*key)
            if self.listen_only:
                raise ForeignFrameError(f"{self.who}: listen-only mode, refusing to send {ident}")
            owned = ", ".join(_id_text(i, e) for i, e in sorted(self.owned))
            raise ForeignFrameError(
                f"{self.who}: refusing to send {ident}: not an identifier "
                f"the {self.who} owns ({owned})"
            )
        self.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.bus.recv(timeout)  # type: ignore[no-any-return]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


class SupplierEcuBus:
    """The project's ECU emulator on a user's CAN matrix (bus-like: ``recv``/``send``).

    Frames of the bench's mapped messages are checked and decoded with the mapping; every
    contract record they contribute to is re-packed with the contract's counters and CRCs
    and handed to the ECU node on :meth:`recv` (once every mapped quantity of the record has
    been seen; unmapped ones take :func:`dbc.mapped.format.record_from_values` defaults). The
    ECU's :class:`dbc.TorqueCmd` frames are re-encoded into the mapped receive message;
    frames without a mapping (``MCU_Status``) are counted in :attr:`untranslated` and
    dropped. Rejected bench frames are dropped and counted in ``rx_parser.stats`` (the ECU
    then sees them as missing).

    Parameters
    ----------
    bus : can.BusABC
        The bus the user's matrix runs on.
    mapping : ResolvedMapping
        The resolved mapping.
    contract : dbc.Contract or None
        The project contract the ECU node uses (the shipped one if None).
    """

    def __init__(
        self, bus: Any, mapping: ResolvedMapping, *, contract: dbc.Contract | None = None
    ) -> None:
        self.bus = bus
        self.mapping = mapping
        self.contract = contract or dbc.load_contract()
        self.rx_parser = MappedParser(mapping, Direction.TX)
        self.tx_packer = MappedPacker(mapping, Direction.RX)
        self._packer = dbc.Packer(None, contract=self.contract)
        catalogue = quantity_catalogue()
        bound = {b.name for p in mapping.plans(Direction.TX) for b in p.bindings}
        self._needs: dict[type[dbc.Record], set[str]] = {}
        for q in catalogue.values():
            if q.direction is Direction.TX:
                self._needs.setdefault(q.record, set())
                if q.name in bound:
                    self._needs[q.record].add(q.name)
        self._ranges = {
            q.name: (q.minimum, q.maximum)
            for q in catalogue.values()
            if q.kind in (FieldKind.FLOAT, FieldKind.INT)
        }
        self._fields = {
            cls: [(q.name, q.field) for q in catalogue.values() if q.record is cls]
            for cls in {q.record for q in catalogue.values()}
        }
        self._latest: dict[str, object] = {}
        self._queue: deque[can.Message] = deque()
        self.untranslated: Counter[str] = Counter()
        self.translated: Counter[str] = Counter()

    # -------------------------------------------------------------- bench -> ECU
    def _clamped(self) -> dict[str, object]:
        out = dict(self._latest)
        for name, (lo, hi) in self._ranges.items():
            v = out.get(name)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                out[name] = min(max(v, lo), hi)
        return out

    def _translate_in(self, msg: can.Message) -> None:
        res = self.rx_parser.parse(msg)
        if not isinstance(res, MappedFrame):
            return
        self._latest.update(res.values)
        values = None
        for cls in {quantity_catalogue()[name].record: None for name in res.values}:
            if not self._needs.get(cls, set()) <= self._latest.keys():
                continue
            values = values if values is not None else self._clamped()
            record = record_from_values(cls, values)
            self._queue.append(self._packer.pack(record, timestamp_s=float(msg.timestamp)))
            self.translated[cls.MESSAGE] += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next contract frame for the ECU node, or None if the bus has nothing now."""
        while not self._queue:
            msg = self.bus.recv(timeout)
            if msg is None:
                return None
            self._translate_in(msg)
        return self._queue.popleft()

    # -------------------------------------------------------------- ECU -> bench
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send the mapped frame(s) for a contract frame of the ECU node."""
        known = self.contract.message_by_id(int(msg.arbitration_id))
        if known is None or known.name not in dbc.RECORD_TYPES:
            self.untranslated[f"0x{int(msg.arbitration_id):X}"] += 1
            return
        record = dbc.message_codec(self.contract, known.name).decode(bytes(msg.data))
        if isinstance(record, str):
            self.untranslated[known.name] += 1
            return
        values = {q: getattr(record, f) for q, f in self._fields.get(type(record), [])}
        targets = [n for n in self.tx_packer.messages if known.name in self.tx_packer.sources(n)]
        if not targets:
            self.untranslated[known.name] += 1
            return
        for name in targets:
            self.bus.send(
                self.tx_packer.pack(name, values, timestamp_s=float(msg.timestamp)), timeout
            )
            self.translated[name] += 1

    def shutdown(self) -> None:
        self.bus.shutdown()
