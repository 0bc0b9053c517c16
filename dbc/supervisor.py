"""Timeout supervision of received messages, with time passed in as data.

A message is timed out when the time since its last *accepted* frame exceeds
``timeout_cycles x GenMsgCycleTime`` (default 3 cycles). Before the first accepted
frame the age counts from ``start_s`` (when supervision was armed), so a message
that never arrives times out ``timeout_cycles`` periods after start. Rejected
frames do not refresh a message. No clock is ever read: every query takes ``now_s``.
"""

from __future__ import annotations

from collections.abc import Iterable

from .contract import Contract, load_contract
from .parser import Accepted, ParseResult

__all__ = ["DEFAULT_TIMEOUT_CYCLES", "Supervisor"]

DEFAULT_TIMEOUT_CYCLES = 3.0
"""Default timeout as a multiple of the message's cycle time."""
_EPS_S = 1e-9  # float noise in differences of timestamps is not a timeout


class Supervisor:
    """Per-message age and timeout of the last accepted frame.

    Parameters
    ----------
    node : str or iterable of str or None
        Receiving node(s) whose messages are supervised; None supervises all.
    contract : Contract or None
        Contract to use; the shipped one if None.
    timeout_cycles : float
        Timeout as a multiple k of each message's ``GenMsgCycleTime`` (> 0).
    start_s : float
        Time supervision is armed, s.

    Raises
    ------
    ValueError
        If `timeout_cycles` is not positive.
    ContractError
        If a supervised message has no cycle time.
    """

    def __init__(
        self,
        node: str | Iterable[str] | None,
        *,
        contract: Contract | None = None,
        timeout_cycles: float = DEFAULT_TIMEOUT_CYCLES,
        start_s: float = 0.0,
    ) -> None:
        if not timeout_cycles > 0:
            raise ValueError(f"timeout_cycles must be > 0, got {timeout_cycles}")
        c = contract or load_contract()
        names = c.message_names if node is None else c.messages_received_by(node)
        self._timeout_s = {n: timeout_cycles * c.cycle_time_s(n) for n in names}
        self._start_s = float(start_s)
        self._last: dict[str, float | None] = dict.fromkeys(names)

    @property
    def messages(self) -> tuple[str, ...]:
        """Supervised message names, ordered by frame ID."""
        return tuple(self._timeout_s)

    def timeout_s(self, message_name: str) -> float:
        """Timeout of `message_name`, s."""
        return self._timeout_s[message_name]

    def reset(self, start_s: float) -> None:
        """Forget all frames and re-arm supervision at `start_s`."""
        self._start_s = float(start_s)
        self._last = dict.fromkeys(self._last)

    def mark(self, message_name: str, now_s: float) -> None:
        """Record that `message_name` was accepted at `now_s` (s)."""
        if message_name not in self._last:
            raise KeyError(f"{message_name!r} is not supervised; supervised: {self.messages}")
        self._last[message_name] = float(now_s)

    def observe(self, result: ParseResult, now_s: float) -> None:
        """Feed a parse result; accepted frames of supervised messages refresh them.

        Parameters
        ----------
        result : Accepted or Rejected
            From :meth:`dbc.parser.Parser.parse`.
        now_s : float
            Reception time on the caller's clock, s.
        """
        if isinstance(result, Accepted) and result.message in self._last:
            self._last[result.message] = float(now_s)

    def last_accepted_s(self, message_name: str) -> float | None:
        """Time of the last accepted frame of `message_name`, or None."""
        return self._last[message_name]

    def ages(self, now_s: float) -> dict[str, float]:
        """Time since the last accepted frame (or since start), per message, s."""
        return {n: now_s - (self._start_s if t is None else t) for n, t in self._last.items()}

    def timed_out(self, now_s: float) -> set[str]:
        """Messages whose age exceeds their timeout at `now_s`."""
        return {n for n, age in self.ages(now_s).items() if age > self._timeout_s[n] + _EPS_S}
