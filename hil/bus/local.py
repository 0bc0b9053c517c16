"""An in-process CAN channel for runs on the virtual clock: python-can's ``virtual`` semantics
without its threading cost.

In a closed-loop run on the virtual clock one thread ticks every node in a fixed order, so
the bus needs no locks, no blocking queues and no ``queue.Empty`` per empty poll. A
:class:`LocalChannel` hands every frame sent on one of its buses to every other bus on it,
as python-can's ``virtual`` interface does with ``preserve_timestamps=True``: each receiver
gets its own copy of the :class:`can.Message` (its own ``data`` bytearray), stamped with the
sender's timestamp, ``channel`` set to the channel's name and ``is_rx`` true. The nodes, the
fault layer and the frame-log writers see the same messages as on ``virtual``; a test runs
the same case on both and compares frame logs and summaries.

Not for threads: a :class:`LocalBus` is used from the thread that ticks the nodes. Runs on
the wall clock (a controller in another thread or process) keep python-can's buses.
"""

from __future__ import annotations

from collections import deque

import can

__all__ = ["LocalBus", "LocalChannel"]

_new_message = object.__new__


def _copy_for_receiver(msg: can.Message, channel: str) -> can.Message:
    """What ``virtual``'s ``deepcopy`` gives a receiver, without ``copy.deepcopy``'s cost."""
    out: can.Message = _new_message(can.Message)
    out.timestamp = msg.timestamp
    out.arbitration_id = msg.arbitration_id
    out.is_extended_id = msg.is_extended_id
    out.is_remote_frame = msg.is_remote_frame
    out.is_error_frame = msg.is_error_frame
    out.channel = channel
    out.dlc = msg.dlc
    out.data = bytearray(msg.data)
    out.is_fd = msg.is_fd
    out.is_rx = True
    out.bitrate_switch = msg.bitrate_switch
    out.error_state_indicator = msg.error_state_indicator
    return out


class LocalChannel:
    """One named in-process channel; :meth:`bus` opens a node's connection to it."""

    def __init__(self, name: str) -> None:
        self.name = name
        #: the receive queues of the open buses, in the order they joined
        self.queues: list[deque[can.Message]] = []

    def bus(self) -> LocalBus:
        """A new bus on this channel (it sees every frame the others send from now on)."""
        return LocalBus(self)


class LocalBus:
    """A node's connection to a :class:`LocalChannel` (the :class:`hil.bus.BusLike` subset of
    ``can.BusABC``: send, receive, shut down).

    Receive never waits: on the virtual clock nothing can arrive while the caller waits, so a
    ``timeout`` is accepted and ignored. After :meth:`shutdown` send and receive raise
    :class:`can.CanOperationError`, as python-can's buses do.
    """

    def __init__(self, channel: LocalChannel) -> None:
        self._channel = channel
        self._queue: deque[can.Message] = deque()
        self._open = True
        channel.queues.append(self._queue)
        self.channel_info = f"in-process channel {channel.name}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hand a copy of ``msg`` to every other bus on the channel."""
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        own = self._queue
        name = self._channel.name
        for q in self._channel.queues:
            if q is not own:
                q.append(_copy_for_receiver(msg, name))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The oldest frame not yet received, or ``None``."""
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        q = self._queue
        return q.popleft() if q else None

    def shutdown(self) -> None:
        """Leave the channel (idempotent); frames not received are dropped."""
        if self._open:
            self._open = False
            queues = self._channel.queues  # by identity: deques compare by value
            del queues[next(i for i, q in enumerate(queues) if q is self._queue)]
            self._queue.clear()

    def __enter__(self) -> LocalBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()
