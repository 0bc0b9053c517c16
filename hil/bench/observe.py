"""Observing the bench: ``read``, ``wire``, ``snapshot``, ``history``, ``frames``.

``read`` gives the plant's own values (inputs, trace columns, what the rest-bus ECUs would
send before any override) and what the controller sent (the last valid record, or
``MESSAGE.SIGNAL`` of the last frame); ``wire`` what the last frame carrying a quantity said.
The quantities a predicate reads are recorded, for the messages of :mod:`hil.bench.checks`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from dbc.mapped.quantities import quantity_catalogue
from hil.bench.names import INPUTS, RECEIVED, QuantityError, did_you_mean, known_names, unknown
from hil.bench.record import Frame, FrameStore, Rows
from hil.errors import RunError

__all__ = ["Observe"]


class Observe:
    """The observing half of :class:`hil.bench.Bench`."""

    rows: Rows
    store: FrameStore
    _reads: dict[str, Any] | None
    mapping: Any

    if TYPE_CHECKING:

        @property
        def plant(self) -> Any: ...

        def _wire_binding(self, name: str) -> tuple[str, str] | None: ...

    def read(self, name: str) -> Any:
        """The current value of a quantity (input, plant state, wire quantity, received
        quantity or ``MESSAGE.SIGNAL`` of the last frame of that message)."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        value = self._read(name)
        if self._reads is not None:
            self._reads[name] = value
        return value

    def _read(self, name: str) -> Any:
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        idx = self.rows.index.get(name)
        if idx is not None:
            last = self.rows.last()
            if last is None:
                raise RunError(f"read: {name}: nothing recorded yet (run a tick first)")
            return last[idx]
        if name in INPUTS:  # soc_pct is a trace column; the others are bench columns
            raise AssertionError(name)  # pragma: no cover - every input is recorded
        rx = RECEIVED.get(name)
        if rx is not None:
            rec = self.plant.latest.get(rx.message)
            if rec is None:
                raise RunError(f"read: {name}: no valid {rx.message} received yet")
            return getattr(rec, rx.field)
        q = quantity_catalogue().get(name)
        if q is not None:  # a quantity the bench sends: the plant's value (no override)
            return getattr(self.plant.records([q.record.MESSAGE])[q.record.MESSAGE], q.field)
        msg, dot, sig = name.partition(".")
        if dot:
            frames = self.frames(msg)
            if not frames:
                raise RunError(f"read: {name}: no {msg} frame seen yet")
            f = frames[-1]
            if sig not in f.signals:
                raise QuantityError(
                    f"read: {msg} has no signal {sig!r}"
                    + (f" (this frame did not decode: {f.error})" if f.error else "")
                    + f"; signals: {', '.join(f.signals)}"
                )
            return f.signals[sig]
        raise unknown(name, "read", known_names())

    def wire(self, name: str) -> float:
        """A wire quantity as the last frame that carried it said, in the quantity's unit
        (through the mapping, if there is one: the supplier's signal may differ in unit,
        scale and sense)."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        where = self._wire_binding(name)
        if where is None:
            raise unknown(name, "wire", quantity_catalogue())
        message, signal = where
        frames = self.frames(message)
        if not frames:
            raise RunError(f"wire: {name}: no {message} frame seen yet")
        if self.mapping is None:
            return float(self.read(f"{message}.{signal}"))
        from dbc.mapped.codec import MappedMessageCodec

        codec = MappedMessageCodec(self.mapping.messages[message])
        for f in reversed(frames[-16:]):  # a multiplexed message carries it on one page
            values = codec.decode(f.raw.data)
            if isinstance(values, dict) and name in values:
                return float(values[name])  # type: ignore[arg-type]
        raise RunError(f"wire: {name}: not in the last {message} frames ({signal})")

    def snapshot(self) -> dict[str, Any]:
        """Every recorded column at the last tick, and the received quantities seen so far."""
        last = self.rows.last()
        out: dict[str, Any] = {} if last is None else dict(zip(self.rows.columns, last))
        for name, rx in RECEIVED.items():
            rec = self.plant.latest.get(rx.message)
            if rec is not None:
                out[name] = getattr(rec, rx.field)
        return out

    def history(self, name: str) -> np.ndarray:
        """One value per tick so far (``history("time_s")`` gives the times)."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        if name not in self.rows.index:
            raise QuantityError(
                f"history: {name!r} is not recorded{did_you_mean(name, self.rows.columns)}; "
                f"recorded: {', '.join(self.rows.columns)} (frames() has every signal)"
            )
        return self.rows.column(name)

    def frames(self, message: str) -> list[Frame]:
        """The frames of ``message`` seen on the wire so far, decoded."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        try:
            m = self.store.db.get_message_by_name(message)
        except KeyError:
            raise QuantityError(
                f"frames: unknown message {message!r}{did_you_mean(message, self.store.names())}"
                f"; messages: {', '.join(self.store.names())}"
            ) from None
        return list(self.store.decoded(int(m.frame_id), message))

    def _evaluate(self, predicate: Callable[[Any], Any]) -> tuple[bool, dict[str, Any]]:
        reads: dict[str, Any] = {}
        self._reads = reads
        try:
            ok = bool(predicate(self))
        finally:
            self._reads = None
        return ok, reads
