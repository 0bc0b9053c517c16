"""``hil.Bench``: the bench as a test drives it: stimulus, then observation, tick by tick.

::

    with hil.Bench(vehicle="reference", initial_speed_kmh=25, initial_gear=2) as bench:
        bench.set("accel_pedal_pct", 60)
        bench.set("gear_request", 3)
        bench.run_until(lambda b: b.read("gear") == 3, timeout_s=2.0)

One :class:`~hil.run.closed_loop.ClosedLoop` underneath (the loop of ``hil simulate``):
every stimulus is applied at the start of the next tick, recorded in the trace's ``event``
column at that tick and in the summary; every tick adds one trace row (:meth:`history`);
every frame on the wire is kept and decoded on demand (:meth:`frames`). Leaving the ``with``
block, however it is left (a failed assertion, Ctrl-C), closes the trace and frame log and
shuts the bus down; the summary JSON is written next to them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import can

import dbc
from dbc.mapped.quantities import Direction, quantity_catalogue
from dbc.records import bindings
from hil.bench.checks import Checks
from hil.bench.controller import Emulator, ExternalBus, as_controller
from hil.bench.live import LiveInputs, held_scenario
from hil.bench.names import (
    INPUTS,
    RECEIVED,
    RECORDED_COLUMNS,
    QuantityError,
    check_number,
    unknown,
    wire_value,
)
from hil.bench.observe import Observe
from hil.bench.record import FrameStore, Rows, Stimulus, TraceFile
from hil.env.scenarios import Scenario, scenario_or_fail
from hil.env.vehicles import vehicle_or_fail
from hil.errors import ConfigError, RunError
from hil.restbus.inverter import WatchdogParams
from hil.restbus.plantnode import PLANT_NODES, PlantNodeConfig
from hil.run.clock import WallClock
from hil.run.closed_loop import ClosedLoop, RunConfig
from hil.run.results import RunSummary
from hil.run.standalone import REANCHOR_SIM_S
from plant.vehicle import Vehicle

__all__ = ["Bench"]

_NAN = float("nan")
#: longest run a bench allows (an unbounded test would otherwise never end)
MAX_DURATION_S = 3600.0


class Bench(Observe, Checks):
    """The bench under a test's control (a context manager).

    Parameters
    ----------
    vehicle:
        Built-in vehicle name, vehicle TOML file, or a :class:`plant.vehicle.Vehicle`.
    scenario:
        ``None``: the inputs hold (pedals released, ``initial_gear``) until the test sets
        them; a scenario name or file, or a :class:`~hil.env.scenarios.Scenario`: it drives
        the inputs, and a test's ``set`` takes over an input from then on.
    controller:
        ``"emulator"`` / :class:`~hil.bench.controller.Emulator` (in this process),
        :class:`~hil.bench.controller.ExternalBus` (any python-can bus, optionally a mapping
        file), or a mapping file path (python-can's configured bus).
    clock:
        ``"virtual"`` (deterministic, as fast as the CPU; the emulator only) or ``"wall"``
        (``speed`` simulated seconds per second); default: virtual for the emulator, wall
        for an external controller.
    initial_speed_kmh, initial_gear:
        Start state (replace the scenario's if given).
    seed:
        Seed of the fault injector's random choices.
    evidence_dir:
        Where the trace (``trace.csv``), frame log (``frames.asc``) and summary
        (``summary.json``) go; ``None``: nothing is written.
    watchdog:
        The bench inverter's torque limit and watchdog (:class:`WatchdogParams`).
    """

    def __init__(
        self,
        vehicle: str | Vehicle = "reference",
        scenario: str | Scenario | None = None,
        controller: Any = "emulator",
        *,
        clock: str | None = None,
        speed: float = 1.0,
        initial_speed_kmh: float | None = None,
        initial_gear: int | None = None,
        seed: int = 0,
        evidence_dir: str | os.PathLike[str] | None = None,
        watchdog: WatchdogParams | None = None,
    ) -> None:
        self.vehicle = vehicle if isinstance(vehicle, Vehicle) else vehicle_or_fail(vehicle)
        self.controller = as_controller(controller)
        external = isinstance(self.controller, ExternalBus)
        self.clock = clock or ("wall" if external else "virtual")
        if self.clock not in ("virtual", "wall"):
            raise ConfigError(f"clock: {self.clock!r} is not 'virtual' or 'wall'")
        if external and self.clock == "virtual":
            raise ConfigError(
                "clock: an external controller runs on its own (wall) clock: use clock='wall'"
            )
        if not (isinstance(speed, int | float) and 0.0 < speed <= 100.0):
            raise ConfigError(f"speed: {speed!r} must be in (0, 100]")
        self.speed = float(speed)
        if scenario is None:
            sc = held_scenario(float(initial_speed_kmh or 0.0), int(initial_gear or 0))
        else:
            sc = scenario if isinstance(scenario, Scenario) else scenario_or_fail(scenario)
        if scenario is not None and (initial_speed_kmh is not None or initial_gear is not None):
            sc = dataclasses.replace(
                sc,
                initial_speed_kmh=sc.initial_speed_kmh
                if initial_speed_kmh is None
                else float(initial_speed_kmh),
                initial_gear=sc.initial_gear if initial_gear is None else int(initial_gear),
            )
        self.scenario = sc
        self.seed = int(seed)
        self.evidence_dir = None if evidence_dir is None else Path(evidence_dir)
        self.watchdog = watchdog or WatchdogParams()
        self.mapping: Any = None
        self.events: list[Stimulus] = []
        self._pending: list[Stimulus] = []
        self._loop: ClosedLoop | None = None
        self._trace: TraceFile | None = None
        self._closed = False
        self._result: Any = None
        self.rows = Rows(RECORDED_COLUMNS)
        self._reads: dict[str, Any] | None = None
        self._live: LiveInputs | None = None

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Bench:
        if self._loop is None:  # a bench from bench_factory is started already
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def started(self) -> bool:
        return self._loop is not None

    def start(self) -> None:
        """Open the bus, build the nodes, open the logs (``with`` calls it)."""
        if self._loop is not None or self._closed:
            raise RunError("bench: start() once per bench")
        ctl = self.controller
        bus: can.BusABC | None = None
        if isinstance(ctl, ExternalBus) and ctl.mapping is not None:
            from dbc.mapped.check import load_mapping

            try:
                self.mapping = load_mapping(ctl.mapping, ctl.dbc)
            except dbc.ContractError as err:
                raise ConfigError(f"mapping: {err}") from err
        ev = self.evidence_dir
        if ev is not None:
            ev.mkdir(parents=True, exist_ok=True)
        from hil.faults.injector import FaultInjector

        injector = None if self.mapping is not None else FaultInjector([], seed=self.seed)
        cfg = RunConfig(
            vehicle=self.vehicle,
            scenario=self.scenario,
            ecu=isinstance(ctl, Emulator),
            ecu_params=ctl.controller_params() if isinstance(ctl, Emulator) else None,
            wall_clock=self.clock == "wall",
            speed=self.speed,
            duration_s=MAX_DURATION_S,
            can_log_path=None if ev is None else str(ev / "frames.asc"),
            plant=PlantNodeConfig(watchdog=self.watchdog, mapping=self.mapping),
            fault_seed=self.seed,
        )
        matrix = self.mapping.contract if self.mapping is not None else dbc.load_contract()
        if self.mapping is not None:
            owned = frozenset(i for i, _ in self.mapping.frame_keys(Direction.TX))
        else:
            owned = matrix.frame_ids_owned_by(PLANT_NODES)
        self.store = FrameStore(matrix.database, owned)
        if isinstance(ctl, ExternalBus):
            bus = ctl.open()
        try:
            self._loop = ClosedLoop(cfg, bus=bus, injector=injector, tap=self.store.add)
        except BaseException:
            if bus is not None and self._loop is None:
                bus.shutdown()
            raise
        try:
            if bus is not None:
                # a process late by more than this re-anchors rather than catching up in a
                # burst (as `hil plant`): the controller on the other side sees steady frames
                self._loop.clock = WallClock(self.speed, reanchor_sim_s=REANCHOR_SIM_S)
            self._live = LiveInputs(self._loop.plant)
            if ev is not None:
                self._trace = TraceFile(ev / "trace.csv", RECORDED_COLUMNS)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """End the run: logs flushed and closed, bus shut down, summary written (idempotent)."""
        if self._closed:
            return
        self._closed = True
        loop = self._loop
        try:
            if self._trace is not None:
                self._trace.close()
        finally:
            if loop is not None:
                loop.close()
                self._result = loop.result()
                if self.evidence_dir is not None:
                    path = self.evidence_dir / "summary.json"
                    path.write_text(json.dumps(self.summary, indent=1) + "\n", encoding="utf-8")

    @property
    def evidence(self) -> dict[str, Path]:
        """The files this bench writes (trace, frame log, summary), by kind."""
        if self.evidence_dir is None:
            return {}
        d = self.evidence_dir
        return {"trace": d / "trace.csv", "frames": d / "frames.asc", "summary": d / "summary.json"}

    @property
    def outcome(self) -> RunSummary:
        """The typed run summary (after :meth:`close`)."""
        if self._result is None:
            raise RunError("bench: the summary exists once the bench is closed")
        bench = {
            "controller": self.controller.describe(),
            "seed": self.seed,
            "events": [e.as_dict() for e in self.events],
            "evidence": {k: str(v) for k, v in self.evidence.items()},
        }
        s: RunSummary = self._result.outcome
        return dataclasses.replace(s, extra=s.extra | {"bench": bench})

    @property
    def summary(self) -> dict[str, Any]:
        """The summary as JSON (``hil simulate --json`` plus a ``bench`` section)."""
        return self.outcome.to_dict()

    # ------------------------------------------------------------------ the nodes
    @property
    def loop(self) -> ClosedLoop:
        if self._loop is None:
            raise RunError("bench: not started (use `with hil.Bench(...) as bench:`)")
        return self._loop

    @property
    def plant(self) -> Any:
        """The plant node (the rest-bus ECUs and the powertrain)."""
        return self.loop.plant

    @property
    def ecu(self) -> Any:
        """The emulated controller (``None`` for an external one)."""
        return self.loop.ecu

    @property
    def dt_s(self) -> float:
        return self.loop.dt_s

    @property
    def t_s(self) -> float:
        """Simulated time reached, s (the time of the last trace row)."""
        return self.loop.t_s()

    @property
    def shifts(self) -> list[Any]:
        """Metrics of the shifts completed so far (:class:`hil.restbus.metrics.ShiftMetrics`)."""
        return list(self.plant.monitor.shifts)

    # ------------------------------------------------------------------ stimulus
    def _queue(self, s: Stimulus) -> Stimulus:
        if self._closed:
            raise RunError(f"bench: {s.text()} after the bench was closed")
        self.loop  # noqa: B018 - raises if not started
        self._pending.append(s)
        self.events.append(s)
        return s

    def _input(self, action: str, name: str, value: Any) -> float:
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        inp = INPUTS.get(name)
        if inp is None:
            if name in RECEIVED or self._wire_spec(name, Direction.RX) is not None:
                raise QuantityError(
                    f"{action}: {name} is received from the controller under test; the "
                    "bench only reads it (inject a fault to disturb it)"
                )
            if self._wire_spec(name, Direction.TX) is not None:
                raise QuantityError(
                    f"{action}: {name} is a plant output the bench sends; use "
                    f"override({name!r}, value) to replace it on the wire"
                )
            if name in RECORDED_COLUMNS:
                raise QuantityError(f"{action}: {name} is a plant state (read only)")
            raise unknown(name, action, INPUTS)
        return check_number(action, name, value, inp.minimum, inp.maximum, inp.unit, inp.integer)

    def set(self, name: str, value: float) -> Stimulus:
        """Set an input (:data:`~hil.bench.names.INPUTS`) from the next tick on."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        v = self._input("set", name, value)
        return self._queue(Stimulus("set", name, v))

    def ramp(self, name: str, to: float, over_s: float) -> Stimulus:
        """Move an input linearly from its value at the next tick to ``to`` over ``over_s``."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        v = self._input("ramp", name, to)
        if not (isinstance(over_s, int | float) and math.isfinite(over_s) and over_s > 0):
            raise QuantityError(f"ramp: {name} over_s = {over_s!r} must be > 0 s")
        return self._queue(Stimulus("ramp", name, v, f"over {over_s:g} s", payload=float(over_s)))

    def _wire_spec(self, name: str, direction: Direction) -> Any:
        q = quantity_catalogue().get(name)
        if q is None or q.direction is not direction:
            return None
        return q

    def _wire_binding(self, name: str) -> tuple[str, str] | None:
        """(message, signal) that carries a wire quantity in the matrix in use."""
        q = quantity_catalogue().get(name)
        if q is None:
            return None
        if self.mapping is None:
            b = next(b for b in bindings(q.record) if b.field == q.field)
            return q.record.MESSAGE, b.signal
        for plan in self.mapping.messages.values():
            for b in plan.bindings:
                if b.name == name:
                    return plan.name, b.signal.name
        return None

    def override(self, name: str, value: Any) -> Stimulus:
        """Replace a quantity the bench sends with ``value`` on the wire only (the plant keeps
        its own value) from the next tick until :meth:`release`."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        q = self._wire_spec(name, Direction.TX)
        if q is None:
            if name in RECEIVED or self._wire_spec(name, Direction.RX) is not None:
                raise QuantityError(
                    f"override: {name} is received from the controller under test, not sent "
                    "by the bench (inject a fault to disturb it)"
                )
            if name in INPUTS or name in RECORDED_COLUMNS:
                raise QuantityError(
                    f"override: {name} is not on the wire; set() changes an input, and the "
                    "quantities the bench sends are: "
                    + ", ".join(
                        sorted(n for n in quantity_catalogue() if self._wire_spec(n, Direction.TX))
                    )
                )
            raise unknown(name, "override", quantity_catalogue())
        if self._wire_binding(name) is None:
            raise QuantityError(
                f"override: {name} is not mapped in {self.mapping.source} (nothing carries it)"
            )
        v = wire_value("override", q, value, q.minimum, q.maximum)
        return self._queue(Stimulus("override", name, v, payload=q))

    def release(self, name: str) -> Stimulus:
        """End an :meth:`override`: the plant's own value goes on the wire from the next tick."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        q = self._wire_spec(name, Direction.TX)
        if q is None:
            raise unknown(name, "release", quantity_catalogue())
        active = {e.name for e in self.events if e.kind == "override"} - {
            e.name for e in self.events if e.kind == "release"
        }
        if name not in active:
            raise QuantityError(f"release: {name} is not overridden")
        return self._queue(Stimulus("release", name, payload=q))

    def inject(self, spec: Any) -> Stimulus:
        """Start a fault at the next tick: ``KIND[:TARGET][@START_S[-END_S]][,KEY=VALUE]``
        (``hil faults``) with times counted from now, or a :class:`FaultSpec` likewise."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        from hil.faults.specs import FaultSpec, parse_fault_spec

        if self.mapping is not None:
            raise ConfigError(
                "inject: fault injection targets the contract's messages, not a mapping"
            )
        if isinstance(spec, FaultSpec):
            parsed = parse_fault_spec(spec.text(), where="inject")
        else:
            text = str(spec)
            if "@" not in text:
                head, sep, params = text.partition(",")
                text = f"{head}@0" + (sep + params if sep else "")
            parsed = parse_fault_spec(text, where="inject")
        return self._queue(Stimulus("inject", parsed.text(), payload=parsed))

    def _apply(self, k: int) -> str:
        """Apply what is pending at tick ``k``; the text for the trace's event column."""
        live = self._live
        assert live is not None
        t_row = round((k + 1) * self.dt_s, 9)
        texts = []
        for s in self._pending:
            s.tick, s.t_s = k, t_row
            if s.kind == "set":
                live.set(s.name, float(s.value))
            elif s.kind == "ramp":
                live.ramp(s.name, float(s.value), s.payload, k)
            elif s.kind in ("override", "release"):
                q = s.payload
                over = self.plant.wire_overrides
                if s.kind == "override":
                    over.setdefault(q.record.MESSAGE, {})[q.field] = s.value
                else:
                    over.get(q.record.MESSAGE, {}).pop(q.field, None)
            elif s.kind == "inject":
                spec = s.payload
                start = round(t_row + spec.start_s, 9)
                end = None if spec.end_s is None else round(t_row + spec.end_s, 9)
                self.loop.injector.add(dataclasses.replace(spec, start_s=start, end_s=end))
            texts.append(s.text())
        self._pending.clear()
        return "; ".join(texts)

    # ------------------------------------------------------------------ running
    def step(self, n: int = 1) -> float:
        """Run ``n`` ticks; returns the time reached, s."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        loop = self.loop
        if self._closed:
            raise RunError("bench: closed")
        live = self._live
        assert live is not None
        for _ in range(n):
            k = loop.k
            if k >= loop.n_ticks:
                raise RunError(f"bench: the run reached its limit of {MAX_DURATION_S:g} s")
            event = self._apply(k) if self._pending else ""
            live.before_tick(k)
            loop.tick()
            row = tuple(_NAN if v is None else v for v in self.plant.trace_row())
            row += live.columns(self.plant)
            self.rows.add(row)
            if self._trace is not None:
                self._trace.write(row, event)
        return loop.t_s()

    def run_for(self, duration_s: float) -> float:
        """Run ``duration_s`` of simulated time; returns the time reached, s."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        n = int(round(duration_s / self.dt_s))
        if n < 0 or not math.isfinite(duration_s):
            raise ConfigError(f"run_for: duration {duration_s!r} s must be >= 0")
        return self.step(n)
