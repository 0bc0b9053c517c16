"""The inputs a test sets, fed into the plant node at the tick they are applied.

Pedals and the gear request reach the plant two ways at once: the driver's command of the
tick is patched (so the value acts at the very next tick, not at the next 10 ms driver
update), and the scenario sees them from then on: a profile scenario's tables are wrapped so
that a set input replaces the table (its clutch logic, launch and shifts then follow the
test's pedal), a drive-cycle scenario's command is filtered. Road grade goes to the plant's
inputs (eq. 17), the state of charge into the battery state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hil.bench.names import INPUTS, InputKind
from hil.env.scenarios import GearSchedule, Profile, Scenario, Table
from plant import battery as bat

__all__ = ["LiveInputs", "held_scenario"]

#: the driver command's field for each driver input
_COMMAND_FIELD = {
    "accel_pedal_pct": "throttle_pct",
    "brake_pedal_pct": "brake_pct",
    "gear_request": "gear_demand",
}


def held_scenario(
    initial_speed_kmh: float = 0.0, initial_gear: int = 0, duration_s: float = 3600.0
) -> Scenario:
    """The scenario of a bench without one: pedals released, ``initial_gear``, held."""
    return Scenario(
        name="bench",
        description="inputs held until a test sets them",
        duration_s=duration_s,
        initial_speed_kmh=initial_speed_kmh,
        initial_gear=initial_gear,
        profile=Profile(
            throttle_pct=Table.constant(0.0),
            gears=GearSchedule((0.0,), (initial_gear,)),
        ),
    )


@dataclass(frozen=True)
class _LiveTable(Table):
    """A profile table a test can take over: the live value if set, else the table."""

    live: Callable[[], float | None] = lambda: None

    def at(self, t_s: float) -> float:
        v = self.live()
        return Table.at(self, t_s) if v is None else v


@dataclass(frozen=True)
class _LiveGears(GearSchedule):
    live: Callable[[], float | None] = lambda: None

    def at(self, t_s: float) -> int:
        v = self.live()
        return GearSchedule.at(self, t_s) if v is None else int(v)


class LiveInputs:
    """The test's inputs of one plant node: values set, ramps running, per-tick columns."""

    def __init__(self, plant: Any) -> None:
        self.plant = plant
        self.dt_s = plant.cfg.dt_s
        self.slots: dict[str, float | None] = dict.fromkeys(INPUTS)
        self.ramps: dict[str, tuple[int, float, float, float]] = {}
        sc: Scenario = plant.scenario
        if sc.profile is not None:
            p = sc.profile

            def live(name: str) -> Callable[[], float | None]:
                return lambda: self.slots[name]

            profile = dataclasses.replace(
                p,
                throttle_pct=_LiveTable(
                    p.throttle_pct.time_s, p.throttle_pct.value, live("accel_pedal_pct")
                ),
                brake_pct=_LiveTable(
                    p.brake_pct.time_s, p.brake_pct.value, live("brake_pedal_pct")
                ),
                gears=_LiveGears(p.gears.time_s, p.gears.gear, live("gear_request")),
            )
            plant.scenario = dataclasses.replace(sc, profile=profile)
        else:
            plant.command_filter = self._filter

    def _filter(self, cmd: Any, t_s: float) -> Any:
        changes = {
            f: (int(v) if f == "gear_demand" else v)
            for name, f in _COMMAND_FIELD.items()
            if (v := self.slots[name]) is not None
        }
        return dataclasses.replace(cmd, **changes) if changes else cmd

    def current(self, name: str) -> float:
        """The value the plant uses now."""
        p = self.plant
        if name in _COMMAND_FIELD:
            if p.command is None:
                v = self.slots[name]
                return 0.0 if v is None else v
            return float(getattr(p.command, _COMMAND_FIELD[name]))
        if name == "road_grade_pct":
            return math.tan(p.grade_rad) * 100.0
        return float(p.readings.soc_pct)

    def _now(self, name: str, v: float) -> None:
        p = self.plant
        kind = INPUTS[name].kind
        if kind is InputKind.DRIVER:
            self.slots[name] = v
            if p.command is not None:
                f = _COMMAND_FIELD[name]
                p.command = dataclasses.replace(
                    p.command, **{f: int(v) if f == "gear_demand" else v}
                )
        elif kind is InputKind.ROAD:
            self.slots[name] = v
            p.grade_rad = math.atan(v / 100.0)
        else:  # the battery's state of charge
            self.slots[name] = v
            p.state = p.state._replace(battery=bat.BatteryState(soc=v / 100.0))
            if p.k == 0:  # before the first tick: the run's initial state of charge
                p.soc_start_pct = v

    def set(self, name: str, v: float) -> None:
        self.ramps.pop(name, None)
        self._now(name, v)

    def ramp(self, name: str, to: float, over_s: float, k: int) -> None:
        self.ramps[name] = (k, self.current(name), to, over_s)

    def before_tick(self, k: int) -> None:
        """Move the running ramps to their value at tick ``k`` (the end of the tick)."""
        for name, (k0, v0, v1, over_s) in list(self.ramps.items()):
            f = min(1.0, (k - k0 + 1) * self.dt_s / over_s)
            v = v0 + (v1 - v0) * f
            if INPUTS[name].integer:
                v = float(round(v))
            self._now(name, v)
            if f >= 1.0:
                del self.ramps[name]

    def columns(self, plant: Any) -> tuple[float, ...]:
        """The bench columns of the tick just run (:data:`~hil.bench.names.BENCH_COLUMNS`)."""
        cmd = plant.latest.get("MCU_TorqueCmd")
        st = plant.latest.get("MCU_Status")
        return (
            self.current("accel_pedal_pct"),
            self.current("brake_pedal_pct"),
            self.current("gear_request"),
            self.current("road_grade_pct"),
            float(cmd.torque_nm) if cmd is not None else math.nan,
            float(st.safe_state) if st is not None else math.nan,
        )
