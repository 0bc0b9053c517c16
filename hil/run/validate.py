"""Cross-checks of vehicle x scenario x options, before any bus is opened or file written.

Each loader checks its own file (a vehicle's fields, a scenario's keys, a fault's spec);
what only shows when they meet is checked here, one rule per function, each failing with one
:class:`~hil.errors.ConfigError` line (CLI exit code 2) instead of a run that dies after
minutes (``gear_request 3 outside 0..2`` at 133 s of NEDC) or reports nonsense:

* run length (``--duration``) finite, at least one plant tick, at most :data:`MAX_DURATION_S`;
  wall-clock speed factor (``--speed``) finite, within :data:`SPEED_RANGE`;
* the vehicle's gears: at most the contract's forward gears (``TCU_GearSelected`` 1..5), reduction
  ratios falling from 1st to top gear (a vehicle whose ratios rise, such as ``paper-as-printed``
  with ``i = 1/gamma``, is for ``hil modal`` only: its engine would turn below stall);
* the scenario's gears against the vehicle's (schedule, initial gear, automatic up-shifts,
  a cycle's prescribed gears);
* the shift strategy against the ratios: an up-shift forced at the over-speed line must land
  above the lug limit, else the two rules would shift up and down for ever;
* faults inside the run and aimed at a node that is there (no ECU with ``--no-motor``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import dbc
from hil.env.cycles import MAX_GEAR
from hil.env.scenarios import Scenario
from hil.errors import ConfigError
from hil.faults.specs import ECU_NODE, FaultSpec, Side
from plant.vehicle import Vehicle

__all__ = [
    "MAX_DURATION_S",
    "SPEED_RANGE",
    "TICK_S",
    "check_duration",
    "check_faults",
    "check_run",
    "check_scenario_gears",
    "check_speed",
    "check_strategy",
    "check_vehicle_gears",
    "scenario_max_gear",
]

#: plant tick (s): the shortest run that simulates anything
TICK_S = 1e-3
#: longest run accepted (s): 11.6 days, far beyond a bench day, far below a typo's 1e12
MAX_DURATION_S = 1e6
#: accepted wall-clock speed factors (simulated seconds per wall second)
SPEED_RANGE = (1e-3, 100.0)


def check_duration(duration_s: float | None, option: str = "--duration") -> None:
    """``--duration`` finite, >= one tick, <= :data:`MAX_DURATION_S` (None: not given)."""
    if duration_s is None:
        return
    if not math.isfinite(duration_s) or duration_s <= 0.0:
        raise ConfigError(f"{option} {duration_s:g}: must be a finite number of seconds > 0")
    if duration_s < TICK_S:
        raise ConfigError(
            f"{option} {duration_s:g}: shorter than one plant tick ({TICK_S:g} s): nothing to run"
        )
    if duration_s > MAX_DURATION_S:
        raise ConfigError(
            f"{option} {duration_s:g}: longer than {MAX_DURATION_S:g} s "
            f"({MAX_DURATION_S / 86400:.1f} days), the longest run accepted"
        )


def check_speed(speed: float | None, option: str = "--speed") -> None:
    """``--speed`` finite and within :data:`SPEED_RANGE` (None: not given)."""
    if speed is None:
        return
    lo, hi = SPEED_RANGE
    if not (math.isfinite(speed) and lo <= speed <= hi):
        raise ConfigError(f"{option} {speed:g}: must be within {lo:g}..{hi:g}")


def _ratios(vehicle: Vehicle) -> tuple[float, ...]:
    return tuple(float(r) for r in vehicle.driveline.gear_ratios)


def _name(vehicle: Vehicle, label: str | None) -> str:
    return vehicle.name if label is None or label == vehicle.name else f"{label} ({vehicle.name})"


def check_vehicle_gears(vehicle: Vehicle, label: str | None = None) -> None:
    """The vehicle can be driven through the contract: <= 5 gears, ratios falling."""
    name = _name(vehicle, label)
    ratios = _ratios(vehicle)
    shown = ", ".join(f"{r:.4g}" for r in ratios)
    if len(ratios) > MAX_GEAR:
        raise ConfigError(
            f"vehicle {name}: {len(ratios)} gear ratios ({shown}); the CAN contract "
            f"carries forward gears 1..{MAX_GEAR} (TCU_GearSelected), so at most {MAX_GEAR}"
        )
    if any(b >= a for a, b in zip(ratios, ratios[1:])):
        raise ConfigError(
            f"vehicle {name}: gear ratios {shown} do not fall from 1st to top gear "
            "(i = omega_in / omega_out); a vehicle for modal analysis only (hil modal), "
            "driving it would run the engine below stall"
        )


def scenario_max_gear(scenario: Scenario, vehicle_gears: int) -> tuple[int, str]:
    """The highest gear ``scenario`` can ask for, and where that comes from."""
    found = [(scenario.initial_gear, "initial_gear")]
    if scenario.profile is not None:
        p = scenario.profile
        found.append((max(p.gears.gear), "its gear schedule"))
        if p.upshift_rpm is not None:
            found.append((p.max_gear, "its automatic up-shifts (max_gear)"))
    elif scenario.cycle is not None and scenario.gears == "cycle" and scenario.cycle.has_gears:
        gears = scenario.cycle.gear
        assert gears is not None
        found.append((int(max(gears)), f"the prescribed gears of cycle {scenario.cycle.name}"))
    else:
        found.append((min(vehicle_gears, MAX_GEAR), "the shift strategy"))
    return max(found, key=lambda f: f[0])


def check_scenario_gears(vehicle: Vehicle, scenario: Scenario, label: str | None = None) -> None:
    """Every gear the scenario can ask for exists in the vehicle."""
    n = len(_ratios(vehicle))
    top, why = scenario_max_gear(scenario, n)
    if top > n:
        name = _name(vehicle, label)
        raise ConfigError(
            f"scenario {scenario.name} asks for gear {top} ({why}); vehicle {name} "
            f"has {n} gear{'s' if n != 1 else ''}"
        )


def check_strategy(vehicle: Vehicle, scenario: Scenario, label: str | None = None) -> None:
    """A strategy-shifted trace: an up-shift at the over-speed line lands above the lug limit."""
    if scenario.cycle is None or scenario.gears != "strategy":
        return
    st = scenario.strategy
    ratios = _ratios(vehicle)
    for g, (a, b) in enumerate(zip(ratios, ratios[1:]), start=1):
        landing_rpm = st.overspeed_rpm * b / a
        if landing_rpm <= st.lug_limit_rpm:
            raise ConfigError(
                f"scenario {scenario.name}: shift strategy vs vehicle {_name(vehicle, label)}: the "
                f"up-shift {g}->{g + 1} forced at {st.overspeed_rpm:g} rpm (overspeed_rpm) "
                f"lands at {landing_rpm:.0f} rpm, at or below the lug limit "
                f"{st.lug_limit_rpm:g} rpm (ratio step {a:g} -> {b:g} too large)"
            )


def _aims_at_ecu(spec: FaultSpec, ecu_messages: frozenset[str]) -> bool:
    target = str(spec.target)
    return target == Side.ECU or target.split(".", 1)[0] in ecu_messages


def check_faults(faults: Iterable[FaultSpec], *, run_s: float, ecu_present: bool) -> None:
    """Each fault starts inside the run and hits a node that runs."""
    faults = tuple(faults)
    if not faults:
        return
    ecu_messages = frozenset(dbc.load_contract().messages_sent_by(ECU_NODE))
    for spec in faults:
        text = spec.text()
        if spec.start_s >= run_s:
            raise ConfigError(
                f"fault {text}: starts at {spec.start_s:g} s, at or after the end of the run "
                f"({run_s:g} s)"
            )
        if not ecu_present and _aims_at_ecu(spec, ecu_messages):
            raise ConfigError(
                f"fault {text}: aimed at the ECU's frames, but this run has no ECU (--no-motor)"
            )


def check_run(
    vehicle: Vehicle,
    scenario: Scenario,
    *,
    duration_s: float | None = None,
    speed: float | None = None,
    faults: Iterable[Any] = (),
    ecu_present: bool = True,
    vehicle_label: str | None = None,
) -> None:
    """All cross-checks of one run (see the module docstring); the first failure raises.

    Raises
    ------
    ConfigError
        One line naming the option, vehicle, scenario or fault and what is wrong.
    """
    check_duration(duration_s)
    check_speed(speed)
    check_vehicle_gears(vehicle, vehicle_label)
    check_scenario_gears(vehicle, scenario, vehicle_label)
    check_strategy(vehicle, scenario, vehicle_label)
    run_s = duration_s if duration_s is not None else scenario.total_duration_s
    check_faults(faults, run_s=run_s, ecu_present=ecu_present)
