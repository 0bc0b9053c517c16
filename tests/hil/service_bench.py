"""Test harness: the closed loop on the virtual clock, paused between advances, so that an
XCP master (pyxcp) or a UDS client (udsoncan) in the test's thread talks to the ECU node.

The loop runs in a thread of its own. While paused at time t (after the plant's and the
ECU's tick at t), it only lets the ECU answer service requests (``EcuNode.service(t)``), so
the ECU's state is changed by one thread only and the virtual time stands still while the
master talks. ``advance(dt_s)`` lets the loop run ``dt_s`` of virtual time and waits until it
is paused again.
"""

from __future__ import annotations

import threading
from typing import Any

import can

from ecu_sim.services import ServicesConfig
from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

#: a hung loop fails the test instead of hanging it
WAIT_S = 60.0


class ServiceBench:
    def __init__(
        self,
        scenario: str = "upshifts-2-5",
        *,
        duration_s: float = 120.0,
        faults: tuple[Any, ...] = (),
        services: ServicesConfig | None = None,
        ecu_params: Any = None,
    ) -> None:
        self.cfg = RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario(scenario),
            duration_s=duration_s,
            faults=faults,
            ecu_services=services or ServicesConfig(xcp=True, uds=True),
            ecu_params=ecu_params,
            on_tick=self._on_tick,
            wrap_buses=self._wrap,
            # the test's XCP master / UDS client joins the run's channel from its own thread:
            # python-can's virtual bus, not the single-threaded in-process one
            in_process_bus=False,
        )
        self._cv = threading.Condition()
        self._until_s = 0.0
        self._paused = False
        self._stop = threading.Event()
        self._ready = threading.Event()
        self.t_s = 0.0
        self.ecu: Any = None
        self.plant: Any = None
        self.channel: Any = None
        self.error: BaseException | None = None
        self.result: Any = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._buses: list[can.BusABC] = []

    # ------------------------------------------------------------------ loop side
    def _wrap(self, pb: Any, eb: Any) -> tuple[Any, Any]:
        self.channel = getattr(eb, "channel_id", None) or eb.bus.channel_id
        return pb, eb

    def _on_tick(self, t: float, plant: Any, ecu: Any) -> None:
        self.plant, self.ecu = plant, ecu
        with self._cv:
            self.t_s = t
            if not self._ready.is_set():
                self._ready.set()
            while t >= self._until_s - 1e-9 and not self._stop.is_set():
                self._paused = True
                self._cv.notify_all()
                ecu.service(t)
                self._cv.wait(0.001)
            self._paused = False

    def _run(self) -> None:
        try:
            self.result = run_closed_loop(self.cfg, stop=self._stop)
        except BaseException as err:  # reported by the test thread
            self.error = err
        finally:
            self._ready.set()
            with self._cv:
                self._paused = True
                self._cv.notify_all()

    # ------------------------------------------------------------------ test side
    def start(self) -> ServiceBench:
        self._thread.start()
        assert self._ready.wait(WAIT_S), "closed loop did not start"
        if self.error is not None:
            raise self.error
        self.wait_paused()
        return self

    def wait_paused(self) -> None:
        with self._cv:
            ok = self._cv.wait_for(
                lambda: (self._paused and self.t_s >= self._until_s - 1e-9) or self.error,
                WAIT_S,
            )
        assert ok, "closed loop did not pause"
        if self.error is not None:
            raise self.error

    def advance(self, dt_s: float) -> None:
        """Run ``dt_s`` of virtual time, then pause again."""
        with self._cv:
            self._until_s = self.t_s + dt_s
            self._paused = False
            self._cv.notify_all()
        self.wait_paused()

    def bus(self) -> can.BusABC:
        """A new bus on the loop's virtual channel (for a master or a tester)."""
        b = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        self._buses.append(b)
        return b

    def close(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        self._thread.join(WAIT_S)
        for b in self._buses:
            b.shutdown()
        if self.error is not None:
            raise self.error
