"""The one interface every bus wrapper of the bench offers (python-can's ``BusABC`` subset).

The plant node, the ECU node and the runs take a :class:`BusLike`: a python-can bus, or one of
the wrappers that put something between the node and the bus (the fault layer
:class:`hil.faults.injector.FaultyBus`, the frame-log tee :class:`hil.run.standalone.TeeBus`,
the listen-only monitor :class:`hil.bus.listen.MonitoredBus`, the supplier-DBC mapping
:class:`hil.bus.mapped.SupplierEcuBus`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import can

__all__ = ["BusLike"]


@runtime_checkable
class BusLike(Protocol):
    """Send, receive (``None`` on timeout) and shut down, as ``can.BusABC`` does."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None: ...

    def recv(self, timeout: float | None = None) -> can.Message | None: ...

    def shutdown(self) -> None: ...
