"""Test scenarios: fixed pedal/gear profiles or driven speed traces, built in or from TOML.

A :class:`Scenario` is either a **profile** (piecewise-linear time tables for throttle and
brake, a gear schedule, optionally automatic up-shifts at an engine speed) or a **trace** (a
:class:`~hil.env.cycles.DriveCycle` followed by the :class:`~hil.env.driver.Driver`, gears from the
cycle or from the shift strategy). :func:`scenario_command` serves both, so the bench loop has
one call per tick. Time passes in as data.

Built-ins (:func:`get_scenario`, :func:`list_scenarios`):

``accel-0-100``
    Paper Fig. 5: launch in 1st (slip engagement scheduled on 1500-2500 rpm), throttle
    0 -> 100 % in 0.5 s and held, automatic up-shifts at 5500 rpm (the pedal stays down; the
    TCU's engine-torque intervention takes the torque off during the shift), ends 2 s after
    100 km/h; 25 s cap (a point-mass estimate of this 70 kW, C_d A = 1.2 m^2 car needs 17-20 s
    to 100 km/h).
``upshifts-2-5``
    Paper Fig. 6: 25 km/h in 2nd with the clutch locked, 60 % throttle, up-shifts 2->3->4->5
    at 3, 7 and 11 s (fixed times, so the conventional and the mild-hybrid car shift at the
    same instants), 15 s.
``nedc``, ``artemis-rural``, ``wltc``
    The cycles of :mod:`hil.env.cycles`; NEDC with its prescribed gears, the others with the
    shift strategy.

Custom scenarios are TOML files (:func:`load_scenario_file`); the shipped example in
``hil/data/scenarios`` documents the keys. Files there are also found by name.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import msgspec
import numpy as np

from hil.env.cycles import MAX_GEAR, DriveCycle, load_cycle, parse_cycle_csv
from hil.env.driver import (
    ClutchMode,
    Driver,
    DriverCommand,
    DriverObservation,
    DriverParams,
    DriverState,
    DriverTuning,
    LaunchParams,
    ShiftStrategy,
    launch_clutch_pct,
    start_state,
)
from hil.env.inputs import read_text_file
from hil.errors import ConfigError
from plant import schema

__all__ = [
    "GearSchedule",
    "Profile",
    "Scenario",
    "ScenarioError",
    "Table",
    "get_scenario",
    "initial_state",
    "list_scenarios",
    "load_scenario_file",
    "parse_scenario_toml",
    "read_scenario_document",
    "scenario_command",
    "scenario_done",
    "scenario_from_document",
    "scenario_or_fail",
]

GEAR_MODES = ("cycle", "strategy")


class ScenarioError(ValueError):
    """A scenario definition is invalid: names the file, the key and what is wrong."""

    def __init__(self, file: str, key: str | None, message: str) -> None:
        super().__init__(file, key, message)
        self.file, self.key, self.message = file, key, message

    def __str__(self) -> str:
        return (
            f"{self.file}: {self.key}: {self.message}"
            if self.key
            else f"{self.file}: {self.message}"
        )


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Table:
    """Piecewise-linear time table, held constant before the first and after the last point."""

    time_s: tuple[float, ...]
    value: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.time_s or len(self.time_s) != len(self.value):
            raise ValueError("time_s and value need the same, non-zero length")
        if any(b <= a for a, b in zip(self.time_s, self.time_s[1:])):
            raise ValueError("time_s must strictly increase")

    @classmethod
    def constant(cls, value: float) -> Table:
        return cls((0.0,), (float(value),))

    def at(self, t_s: float) -> float:
        """Value at ``t_s`` (linear interpolation)."""
        ts, vs = self.time_s, self.value
        if t_s <= ts[0]:
            return vs[0]
        for k in range(1, len(ts)):
            if t_s < ts[k]:
                f = (t_s - ts[k - 1]) / (ts[k] - ts[k - 1])
                return vs[k - 1] + f * (vs[k] - vs[k - 1])
        return vs[-1]


@dataclass(frozen=True)
class GearSchedule:
    """Gear demand over time: ``gear[k]`` from ``time_s[k]`` on (zero-order hold)."""

    time_s: tuple[float, ...]
    gear: tuple[int, ...]

    def __post_init__(self) -> None:
        if not self.time_s or len(self.time_s) != len(self.gear):
            raise ValueError("time_s and gear need the same, non-zero length")
        if any(b <= a for a, b in zip(self.time_s, self.time_s[1:])):
            raise ValueError("time_s must strictly increase")
        if any(not 0 <= g <= MAX_GEAR for g in self.gear):
            raise ValueError(f"gears must be 0..{MAX_GEAR}")

    def at(self, t_s: float) -> int:
        g = self.gear[0]
        for t, gk in zip(self.time_s, self.gear):
            if t_s >= t:
                g = gk
        return g


@dataclass(frozen=True)
class Profile:
    """Open-loop pedal and gear profile.

    Attributes
    ----------
    throttle_pct, brake_pct:
        Pedal tables (%).
    gears:
        Gear schedule; with ``upshift_rpm`` it is the minimum gear.
    clutch_pct:
        Clutch release-travel table (%); ``None``: slip launch (``launch``) while the clutch
        is not locked, engaged once it is, released in neutral and when braking below
        10 km/h.
    upshift_rpm, max_gear:
        Automatic up-shift by one gear when the locked engine reaches ``upshift_rpm``.
    shift_throttle_pct:
        Throttle while a shift runs (``None``: the table value).
    """

    throttle_pct: Table
    brake_pct: Table = field(default_factory=lambda: Table.constant(0.0))
    gears: GearSchedule = field(default_factory=lambda: GearSchedule((0.0,), (1,)))
    clutch_pct: Table | None = None
    upshift_rpm: float | None = None
    max_gear: int = MAX_GEAR
    shift_throttle_pct: float | None = None
    launch: LaunchParams = field(default_factory=LaunchParams)


@dataclass(frozen=True)
class Scenario:
    """One test scenario; exactly one of ``profile`` and ``cycle`` is set.

    ``duration_s`` is one pass; the scenario runs ``repeat`` passes (``total_duration_s``)
    and may end early ``end_delay_s`` after the speed first reaches ``end_speed_kmh``.
    ``gears`` ("cycle" or "strategy") applies to traces.
    """

    name: str
    description: str
    duration_s: float
    initial_speed_kmh: float = 0.0
    initial_gear: int = 0
    profile: Profile | None = None
    cycle: DriveCycle | None = None
    gears: str = "strategy"
    repeat: int = 1
    end_speed_kmh: float | None = None
    end_delay_s: float = 0.0
    driver_params: DriverParams = field(default_factory=DriverParams)
    tuning: DriverTuning = field(default_factory=DriverTuning)
    strategy: ShiftStrategy = field(default_factory=ShiftStrategy)
    source: str = "built-in"

    def __post_init__(self) -> None:
        if (self.profile is None) == (self.cycle is None):
            raise ValueError(f"scenario {self.name!r}: give exactly one of profile and cycle")
        if self.gears not in GEAR_MODES:
            raise ValueError(f"scenario {self.name!r}: gears must be one of {GEAR_MODES}")
        if self.cycle is not None and self.gears == "cycle" and not self.cycle.has_gears:
            raise ValueError(f"scenario {self.name!r}: cycle {self.cycle.name!r} has no gears")
        if not (self.duration_s > 0.0 and math.isfinite(self.duration_s)):
            raise ValueError(f"scenario {self.name!r}: duration_s must be > 0")
        if self.repeat < 1 or not 0 <= self.initial_gear <= MAX_GEAR:
            raise ValueError(f"scenario {self.name!r}: repeat >= 1, initial_gear 0..{MAX_GEAR}")
        if self.initial_speed_kmh < 0.0:
            raise ValueError(f"scenario {self.name!r}: initial_speed_kmh must be >= 0")

    @property
    def kind(self) -> str:
        return "profile" if self.profile is not None else "trace"

    @property
    def total_duration_s(self) -> float:
        return self.duration_s * self.repeat

    def driver(self) -> Driver:
        """The driver of a trace scenario."""
        if self.cycle is None:
            raise ValueError(f"scenario {self.name!r} is a profile, it has no driver")
        return Driver(
            self.cycle,
            self.driver_params,
            self.tuning,
            self.strategy,
            use_cycle_gears=self.gears == "cycle",
        )


# --------------------------------------------------------------------------- stepping


def initial_state(scenario: Scenario) -> DriverState:
    """Driver state at t = 0 (:func:`hil.env.driver.start_state`: clutch locked in
    ``initial_gear`` if the car starts faster than the tuning's standstill speed)."""
    return start_state(
        scenario.initial_speed_kmh, scenario.initial_gear, scenario.tuning.standstill_kmh
    )


def _local_time(scenario: Scenario, t_s: float) -> tuple[int, float]:
    k = min(int(t_s // scenario.duration_s), scenario.repeat - 1) if t_s > 0.0 else 0
    return k, t_s - k * scenario.duration_s


def _profile_step(
    sc: Scenario, p: Profile, s: DriverState, obs: DriverObservation, t: float, dt_s: float
) -> tuple[DriverState, DriverCommand]:
    throttle, brake = p.throttle_pct.at(t), p.brake_pct.at(t)
    g_min = p.gears.at(t)
    gear = g_min if p.upshift_rpm is None else max(g_min, s.gear_demand)
    if (
        p.upshift_rpm is not None
        and not obs.shift_in_progress
        and obs.clutch_locked
        and obs.gear_engaged == gear
        and obs.engine_speed_rpm >= p.upshift_rpm
        and gear < p.max_gear
    ):
        gear += 1
    mode, v = s.mode, obs.vehicle_speed_kmh
    if obs.shift_in_progress:
        clutch = s.clutch_pct  # the TCU owns the clutch
    elif gear == 0 or obs.gear_engaged == 0 or (brake > 0.0 and v < sc.tuning.release_kmh):
        mode, clutch = ClutchMode.RELEASED, 100.0
    elif mode is ClutchMode.ENGAGED or obs.clutch_locked:
        mode = ClutchMode.ENGAGED
        clutch = max(0.0, s.clutch_pct - p.launch.lock_rate_pct_s * dt_s)
    elif throttle > 0.0:
        mode = ClutchMode.LAUNCH
        clutch = launch_clutch_pct(p.launch, obs.engine_speed_rpm, s.clutch_pct, dt_s)
    else:
        mode, clutch = ClutchMode.RELEASED, 100.0
    if p.clutch_pct is not None:
        clutch = p.clutch_pct.at(t)
    if obs.shift_in_progress and p.shift_throttle_pct is not None:
        throttle = p.shift_throttle_pct
    return (
        replace(s, mode=mode, clutch_pct=clutch, gear_demand=gear),
        DriverCommand(
            throttle_pct=throttle, brake_pct=brake, gear_demand=gear, clutch_demand_pct=clutch
        ),
    )


def scenario_command(
    scenario: Scenario,
    driver_state: DriverState | None,
    obs: DriverObservation,
    t_s: float,
    dt_s: float,
) -> tuple[DriverState, DriverCommand]:
    """The driver command of ``scenario`` at scenario time ``t_s`` (s), step ``dt_s`` (s).

    Profiles return the table values (gear demand from the schedule and the up-shift rule);
    traces run the :class:`~hil.env.driver.Driver`. ``driver_state=None`` starts from
    :func:`initial_state`. Each repetition restarts the tables or the trace; the state
    records when ``end_speed_kmh`` was first reached.
    """
    k, t = _local_time(scenario, t_s)
    s = initial_state(scenario) if driver_state is None else driver_state
    if k != s.loop_index:
        s = (
            replace(
                initial_state(scenario), loop_index=k, end_reached_s=s.end_reached_s, shift=s.shift
            )
            if scenario.profile is not None
            else replace(s, loop_index=k)
        )
    if scenario.profile is not None:
        s, cmd = _profile_step(scenario, scenario.profile, s, obs, t, dt_s)
    else:
        s, cmd = scenario.driver().step(s, obs, t, dt_s)
    if (
        scenario.end_speed_kmh is not None
        and s.end_reached_s is None
        and obs.vehicle_speed_kmh >= scenario.end_speed_kmh
    ):
        s = replace(s, end_reached_s=t_s)
    return s, cmd


def scenario_done(scenario: Scenario, driver_state: DriverState, t_s: float) -> bool:
    """Whether the run is over at ``t_s``: all passes done, or the end condition's delay."""
    if t_s >= scenario.total_duration_s:
        return True
    end = driver_state.end_reached_s
    return end is not None and t_s >= end + scenario.end_delay_s


# --------------------------------------------------------------------------- built-ins


def _accel_0_100() -> Scenario:
    return Scenario(
        name="accel-0-100",
        duration_s=25.0,
        initial_speed_kmh=0.0,
        initial_gear=1,
        description="0-100 km/h at full throttle, launch in 1st, up-shifts at 5500 rpm "
        "(paper Fig. 5)",
        profile=Profile(
            throttle_pct=Table((0.0, 0.5), (0.0, 100.0)),
            gears=GearSchedule((0.0,), (1,)),
            upshift_rpm=5500.0,
            launch=LaunchParams(bite_rpm=1500.0, full_rpm=2500.0, min_throttle_pct=0.0),
        ),
        end_speed_kmh=100.0,
        end_delay_s=2.0,
    )


def _upshifts_2_5() -> Scenario:
    return Scenario(
        name="upshifts-2-5",
        duration_s=15.0,
        initial_speed_kmh=25.0,
        initial_gear=2,
        description="Sequential up-shifts 2->3->4->5 at 3, 7, 11 s, 60 % throttle, from "
        "25 km/h in 2nd (paper Fig. 6)",
        profile=Profile(
            throttle_pct=Table.constant(60.0),
            gears=GearSchedule((0.0, 3.0, 7.0, 11.0), (2, 3, 4, 5)),
        ),
    )


def _trace(name: str, cycle: str, gears: str, description: str) -> Callable[[], Scenario]:
    def make() -> Scenario:
        c = load_cycle(cycle)
        return Scenario(
            name=name, description=description, duration_s=c.duration_s, cycle=c, gears=gears
        )

    return make


_BUILTIN: dict[str, Callable[[], Scenario]] = {
    "accel-0-100": _accel_0_100,
    "upshifts-2-5": _upshifts_2_5,
    "nedc": _trace("nedc", "nedc", "cycle", "NEDC (4 x ECE-15 + EUDC), prescribed gears"),
    "artemis-rural": _trace(
        "artemis-rural",
        "artemis-rural",
        "strategy",
        "Artemis Rural Road, shift strategy (the paper's rural cycle)",
    ),
    "wltc": _trace("wltc", "wltc-class3", "strategy", "WLTC class 3, shift strategy"),
}


def _shipped() -> dict[str, Any]:
    d = resources.files("hil").joinpath("data", "scenarios")
    return {f.name[:-5]: f for f in d.iterdir() if f.name.endswith(".toml")} if d.is_dir() else {}


def list_scenarios() -> tuple[str, ...]:
    """Built-in scenario names, then the shipped TOML files (by stem)."""
    return tuple(_BUILTIN) + tuple(sorted(n for n in _shipped() if n not in _BUILTIN))


def get_scenario(name: str) -> Scenario:
    """A built-in or shipped scenario by name.

    Raises
    ------
    KeyError
        Unknown name (the message lists the known ones).
    """
    if name in _BUILTIN:
        return _BUILTIN[name]()
    shipped = _shipped()
    if name in shipped:
        f = shipped[name]
        return parse_scenario_toml(f.read_text(encoding="utf-8"), f"hil/data/scenarios/{f.name}")
    raise KeyError(f"unknown scenario {name!r}; known: {', '.join(list_scenarios())}")


# --------------------------------------------------------------------------- TOML files

_LAUNCH = LaunchParams()
_FLOATS = tuple[float, ...]
_INTS = tuple[int, ...]


class _ScenarioTable(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    name: str
    description: str = ""
    duration_s: float | None = None  # a trace defaults to its cycle's duration
    initial_speed_kmh: float = 0.0
    initial_gear: int | None = None  # default: 1 for a profile, 0 for a trace
    repeat: int = 1
    end_speed_kmh: float | None = None
    end_delay_s: float = 0.0


class _ProfileTable(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    time_s: _FLOATS
    throttle_pct: _FLOATS
    brake_pct: _FLOATS | None = None
    clutch_pct: _FLOATS | None = None
    gear_time_s: _FLOATS | None = None
    gear: _INTS | None = None
    upshift_rpm: float | None = None
    max_gear: int = MAX_GEAR
    shift_throttle_pct: float | None = None
    launch_bite_rpm: float = _LAUNCH.bite_rpm
    launch_full_rpm: float = _LAUNCH.full_rpm


class _TraceTable(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    cycle: str | None = None
    csv: str | None = None
    time_s: _FLOATS | None = None
    speed_kmh: _FLOATS | None = None
    gear: _INTS | None = None
    gears: Literal["cycle", "strategy"] | None = None


class _ScenarioFile(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """The whole scenario file (``[[fault]]`` tables are taken out before, by
    :func:`hil.faults.specs.split_scenario_faults`)."""

    scenario: _ScenarioTable
    profile: _ProfileTable | None = None
    trace: _TraceTable | None = None


R = schema.Range
#: Value ranges (semantics, checked after the types, in the same error form).
_RANGES: dict[str, dict[str, schema.Range]] = {
    "scenario": {
        "duration_s": R(0.1, 1e5, "s"),
        "initial_speed_kmh": R(0.0, 300.0, "km/h"),
        "initial_gear": R(0, MAX_GEAR),
        "repeat": R(1, 100000),
        "end_speed_kmh": R(0.0, 300.0, "km/h"),
        "end_delay_s": R(0.0, 1e5, "s"),
    },
    "profile": {
        "time_s": R(0.0, 1e6, "s"),
        "throttle_pct": R(0.0, 100.0, "%"),
        "brake_pct": R(0.0, 100.0, "%"),
        "clutch_pct": R(0.0, 100.0, "%"),
        "gear_time_s": R(0.0, 1e6, "s"),
        "gear": R(0, MAX_GEAR),
        "upshift_rpm": R(1000.0, 8000.0, "rpm"),
        "max_gear": R(1, MAX_GEAR),
        "shift_throttle_pct": R(0.0, 100.0, "%"),
        "launch_bite_rpm": R(500.0, 6000.0, "rpm"),
        "launch_full_rpm": R(600.0, 7000.0, "rpm"),
    },
    "trace": {
        "time_s": R(0.0, 1e6, "s"),
        "speed_kmh": R(0.0, 400.0, "km/h"),
        "gear": R(0, MAX_GEAR),
    },
}


def _check(section: str, table: msgspec.Struct) -> dict[str, Any]:
    """The table's values (ranges checked; times strictly increasing; names not blank)."""
    values = msgspec.structs.asdict(table)
    schema.check_ranges(section, values, _RANGES[section])
    for key, value in values.items():
        where = schema.join(section, key)
        if isinstance(value, str) and key != "description" and not value.strip():
            raise schema.SchemaError(where, "must not be blank")
        times = value if key.endswith("time_s") and value is not None else ()
        if any(b <= a for a, b in zip(times, times[1:])):
            raise schema.SchemaError(where, "must strictly increase")
    return values


def _per_time(
    section: str, values: Mapping[str, Any], key: str, times: str, type_: Any = _FLOATS
) -> None:
    """``key`` (of ``type_``) is given, with one value per entry of ``times``, or
    :class:`plant.schema.SchemaError`."""
    if values[key] is None:
        need = schema.type_name(type_)
        raise schema.SchemaError(schema.join(section, key), f"missing, expected {need}")
    n = len(values[times])
    schema.check_length(schema.join(section, key), values[key], n, n, " (one per time)")


def _profile(p: Mapping[str, Any]) -> Profile:
    t = p["time_s"]
    pedal = {}
    for k in ("throttle_pct", "brake_pct", "clutch_pct"):
        if p[k] is not None:
            _per_time("profile", p, k, "time_s")
            pedal[k] = Table(t, p[k])
    gears = GearSchedule((0.0,), (1,))
    if p["gear_time_s"] is not None or p["gear"] is not None:
        if p["gear_time_s"] is None:
            raise schema.SchemaError("profile.gear_time_s", "missing, expected array of numbers")
        _per_time("profile", p, "gear", "gear_time_s", _INTS)
        gears = GearSchedule(p["gear_time_s"], p["gear"])
    bite, full = p["launch_bite_rpm"], p["launch_full_rpm"]
    if full <= bite:
        raise schema.SchemaError(
            "profile.launch_full_rpm", f"must be above launch_bite_rpm ({bite:g})"
        )
    return Profile(
        throttle_pct=pedal["throttle_pct"],
        brake_pct=pedal.get("brake_pct", Table.constant(0.0)),
        gears=gears,
        clutch_pct=pedal.get("clutch_pct"),
        upshift_rpm=p["upshift_rpm"],
        max_gear=p["max_gear"],
        shift_throttle_pct=p["shift_throttle_pct"],
        launch=replace(_LAUNCH, bite_rpm=bite, full_rpm=full),
    )


def _trace_cycle(tr: Mapping[str, Any], name: str, file: str, base_dir: Path | None) -> DriveCycle:
    given = [k for k in ("cycle", "csv", "time_s") if tr[k] is not None]
    if len(given) != 1:
        raise schema.SchemaError(
            "trace.cycle",
            "give exactly one of cycle, csv or time_s + speed_kmh "
            f"(got {', '.join(given) or 'none'})",
        )
    if given[0] == "cycle":
        try:
            return load_cycle(tr["cycle"])
        except KeyError as err:
            raise schema.SchemaError("trace.cycle", str(err.args[0])) from err
    if given[0] == "csv":
        path = (base_dir or Path.cwd()) / tr["csv"]
        try:
            text = read_text_file(path, "cycle csv")
        except ConfigError as err:
            raise schema.SchemaError("trace.csv", str(err)) from err
        try:
            return parse_cycle_csv(text, path.stem, str(path))
        except OSError as err:
            raise schema.SchemaError(
                "trace.csv", f"cannot read {path}: {err.strerror or err}"
            ) from err
        except ValueError as err:
            raise schema.SchemaError("trace.csv", f"{path}: {err}") from err
    _per_time("trace", tr, "speed_kmh", "time_s")
    if tr["gear"] is not None:
        _per_time("trace", tr, "gear", "time_s", _INTS)
    g = tr["gear"]
    try:
        return DriveCycle(
            name,
            np.array(tr["time_s"], dtype=np.float64),
            np.array(tr["speed_kmh"], dtype=np.float64),
            None if g is None else np.array(g, dtype=np.int64),
            f"{file} [trace]",
        )
    except ValueError as err:
        raise schema.SchemaError("trace.time_s", str(err)) from err


def parse_scenario_toml(
    text: str, file: str = "<string>", base_dir: Path | None = None
) -> Scenario:
    """Build a :class:`Scenario` from TOML text (``file`` names it in errors).

    Tables: ``[scenario]`` (name, description, duration_s, initial_speed_kmh, initial_gear,
    repeat, end_speed_kmh, end_delay_s) and exactly one of ``[profile]`` (time_s,
    throttle_pct, brake_pct, clutch_pct, gear_time_s, gear, upshift_rpm, max_gear,
    shift_throttle_pct, launch_bite_rpm, launch_full_rpm) or ``[trace]`` (one of cycle, csv,
    time_s + speed_kmh (+ gear); gears = "cycle" | "strategy").
    """
    return scenario_from_document(read_scenario_document(text, file), file, base_dir)


def read_scenario_document(text: str, file: str = "<string>") -> dict[str, Any]:
    """The TOML document of a scenario file (syntax errors as :class:`ScenarioError`)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(file, None, f"TOML syntax: {err}") from err


def scenario_from_document(
    doc: Mapping[str, Any], file: str = "<string>", base_dir: Path | None = None
) -> Scenario:
    """A :class:`Scenario` from a parsed scenario document (see :func:`parse_scenario_toml`).

    The tables are checked by :mod:`plant.schema` (msgspec types, then the value ranges);
    every error is a :class:`ScenarioError` reading ``FILE: table.key: message``.
    """
    try:
        return _scenario(schema.convert(doc, _ScenarioFile), file, base_dir)
    except schema.SchemaError as err:
        raise ScenarioError(file, err.key or None, err.message) from None


def _scenario(f: _ScenarioFile, file: str, base_dir: Path | None) -> Scenario:
    head = _check("scenario", f.scenario)
    if (f.profile is None) == (f.trace is None):
        raise schema.SchemaError("profile", "give exactly one of [profile] and [trace]")
    kw: dict[str, Any] = {}
    if f.profile is not None:
        kw["profile"] = _profile(_check("profile", f.profile))
        if head["duration_s"] is None:
            raise schema.SchemaError("scenario.duration_s", "missing, expected number")
        duration, default_gear = head["duration_s"], 1
    else:
        assert f.trace is not None
        tr = _check("trace", f.trace)
        cycle = _trace_cycle(tr, head["name"], file, base_dir)
        gears = tr["gears"] or ("cycle" if cycle.has_gears else "strategy")
        if gears == "cycle" and not cycle.has_gears:
            raise schema.SchemaError(
                "trace.gears", f"'cycle' needs a gear schedule; {cycle.name!r} has none"
            )
        kw.update(cycle=cycle, gears=gears)
        duration = cycle.duration_s if head["duration_s"] is None else head["duration_s"]
        default_gear = 0
    kw.update(
        name=head["name"],
        description=head["description"],
        duration_s=float(duration),
        initial_speed_kmh=head["initial_speed_kmh"],
        initial_gear=default_gear if head["initial_gear"] is None else head["initial_gear"],
        repeat=head["repeat"],
        end_speed_kmh=head["end_speed_kmh"],
        end_delay_s=head["end_delay_s"],
        source=file,
    )
    try:
        return Scenario(**kw)
    except ValueError as err:  # cross-key rules of Scenario itself
        raise schema.SchemaError("", str(err)) from err


def load_scenario_file(path: str | Path) -> Scenario:
    """Read a scenario TOML file (CSV paths in it are relative to the file).

    Raises
    ------
    ScenarioError
        Unreadable file, TOML syntax, unknown/missing/mistyped/out-of-range keys, bad tables
        or traces: naming the file and the key.
    """
    p = Path(path)
    try:
        text = read_text_file(p, "scenario")
    except ConfigError as err:
        raise ScenarioError(str(p), None, str(err).split(": ", 2)[-1]) from err
    return parse_scenario_toml(text, str(p), base_dir=p.parent)


def scenario_or_fail(name: str) -> Scenario:
    """A built-in or shipped scenario by name, or the scenario TOML file at that path.

    Raises
    ------
    ConfigError
        One line: the file and key of a broken scenario file, or the unknown name with the
        known ones.
    """
    try:
        if name in list_scenarios():
            return get_scenario(name)
        if Path(name).suffix == ".toml" or Path(name).exists():
            return load_scenario_file(name)
    except ScenarioError as err:
        raise ConfigError(f"scenario: {err}") from err
    raise ConfigError(
        f"scenario: unknown scenario {name!r}; built-ins: "
        f"{', '.join(list_scenarios())}, or a path to a .toml file"
    )
