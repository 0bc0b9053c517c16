"""The runs behind `hil report`: case sets, parallel execution, what is derived from traces.

Each case is one closed-loop run (:func:`hil.run.closed_loop.run_closed_loop`) on the virtual clock.
A worker process runs it and writes ``runs/NAME.json`` (the run summary exactly as
``hil simulate --json`` prints it, plus a ``derived`` block computed from the trace) and
``runs/NAME.csv`` (the signal trace). Everything the report shows is read back from these
files, so every number in it can be checked against them.

The cases run through the campaign's runner (:func:`hil.run.pool.run_tasks`) in its
``terminate`` stop mode: a report needs every case, so the first SIGINT or SIGTERM ends the
running ones at once (rather than letting them finish as `hil campaign` does); the finished
runs are kept and what the stopped ones left half-written is removed.

Derived quantities (all from the CSV trace, sampled every ``trace_period_s``):

* shift excitations: the instants of the TCU shift-phase transitions CLUTCH_OPENING ->
  GEAR_OUT (clutch fully disengaged), SYNCHRONISING -> GEAR_IN (synchroniser engaged) and
  CLUTCH_CLOSING -> IDLE (clutch re-engaged and locked);
* battery energies: terminal power ``P = U I`` (positive = discharge); charged
  ``-sum min(P, 0) dt`` (in all, and while the brake pedal is pressed: regeneration),
  discharged ``sum max(P, 0) dt``, net ``sum P dt``;
* motor mechanical energies: ``P_m = T_m omega_m``; absorbed ``-sum min(P_m, 0) dt`` while
  braking (regeneration) and while not braking (anti-jerk damping and the like), and up to
  the first 100 km/h; the mean motor torque while the controller is in DAMPING mode (a pure
  damper of the shuffle would average about zero);
  the driving energy ``sum max(P_m, 0) dt`` up to the first 100 km/h (or the whole run),
  split into the time inside and outside the shift windows (``shift_phase != 0``) to
  separate torque fill from boost; per shift the mean motor torque while the clutch is open
  (release travel >= 90 %);
* engine positive work ``sum max(T_e omega_e, 0) dt`` and its mean efficiency against the
  fuel burnt, for the fuel equivalent of the net battery energy;
* per shift, the excitation instants and their output-shaft torque peak-to-peak (from 50 ms
  before to 150 ms after the instant);
* per shift, the time the torque hole costs: ``int (1 - a(t)/a_ref) dt`` over the shift
  window, ``a_ref`` the mean acceleration over the 0.3 s before it (the time the shift would
  take at no loss of acceleration, minus what it took).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ecu_sim.signals import Mode
from hil.env.vehicles import vehicle_or_fail
from hil.io.outputs import partial_path, write_text_atomic
from hil.run.pool import BatchInterrupted, PoolConfig, run_tasks
from plant.units import RAD_S_PER_RPM

__all__ = [
    "QUICK_CYCLE_S",
    "QUICK_STOP_AFTER_100_S",
    "VARIANTS",
    "Case",
    "case_set",
    "derive",
    "load_trace",
    "run_case",
    "run_cases",
    "shift_excitations",
]

#: variant name -> ControllerParams overrides of the motor controller, or None for the
#: conventional car (no motor, no ECU). "no-boost" and "fill-only" separate what torque
#: fill, anti-jerk damping and boost each do in the 0-100 km/h run.
VARIANTS: dict[str, dict[str, Any] | None] = {
    "conventional": None,
    "mild-hybrid": {},
    "no-boost": {"boost_enabled": False},
    "fill-only": {"boost_enabled": False, "antijerk_enabled": False},
}

#: --quick: drive cycles cut to their first QUICK_CYCLE_S, the 0-100 run stopped this long
#: after 100 km/h; the up-shift run is always complete.
QUICK_CYCLE_S = 40.0
QUICK_STOP_AFTER_100_S = 0.5

_PRE_SHIFT_S = 0.3  # window of the reference acceleration before a shift
_OPEN_PCT = 90.0  # clutch release travel counted as open (as hil.restbus.metrics)
_EXC_BEFORE_S, _EXC_AFTER_S = 0.05, 0.15  # window of an excitation's torque peak-to-peak


@dataclass(frozen=True)
class Case:
    """One run of the report.

    Attributes
    ----------
    scenario:
        Built-in scenario name.
    variant:
        A key of :data:`VARIANTS`.
    duration_s:
        Simulated time (``None``: the scenario's own length).
    stop_after_100_s:
        Stop this long after the vehicle first reaches 100 km/h (``None``: never).
    trace_period_s:
        Trace sample period (a multiple of the 1 ms plant tick).
    """

    scenario: str
    variant: str
    duration_s: float | None = None
    stop_after_100_s: float | None = None
    trace_period_s: float = 0.01

    @property
    def name(self) -> str:
        return f"{self.scenario}_{self.variant}"


def case_set(quick: bool) -> list[Case]:
    """The report's cases, longest first (so two workers finish together)."""
    cyc = QUICK_CYCLE_S if quick else None
    stop = QUICK_STOP_AFTER_100_S if quick else None
    cases = [
        Case(c, v, duration_s=cyc, trace_period_s=0.02)
        for c in ("nedc", "artemis-rural")
        for v in ("mild-hybrid", "conventional")
    ]
    cases += [
        Case("accel-0-100", v, stop_after_100_s=stop)
        for v in ("mild-hybrid", "no-boost", "fill-only", "conventional")
    ]
    cases += [Case("upshifts-2-5", v) for v in ("mild-hybrid", "conventional")]
    return cases


# --------------------------------------------------------------------------- running


def run_case(case: Case, vehicle: str, runs_dir: str) -> tuple[str, float]:
    """Run ``case`` with vehicle ``vehicle`` (name or TOML path); write ``NAME.json`` and
    ``NAME.csv`` into ``runs_dir``. Returns (name, wall seconds). Runs in a worker process."""
    from ecu_sim.params import ControllerParams
    from hil.env.scenarios import get_scenario
    from hil.restbus.plantnode import PlantNodeConfig
    from hil.run.closed_loop import RunConfig, run_closed_loop

    t0 = time.perf_counter()
    overrides = VARIANTS[case.variant]
    motor = overrides is not None
    out = Path(runs_dir)
    trace_path = out / f"{case.name}.csv"
    run_stop = threading.Event()  # the run's own end: 0-100 reached
    on_tick = (
        _stop_after_100(case.stop_after_100_s, run_stop)
        if case.stop_after_100_s is not None
        else None
    )
    params = ControllerParams(**overrides) if overrides is not None else None
    cfg = RunConfig(
        vehicle=vehicle_or_fail(vehicle),
        scenario=get_scenario(case.scenario),
        motor=motor,
        ecu_params=params,
        duration_s=case.duration_s,
        trace_path=str(trace_path),
        on_tick=on_tick,
        plant=PlantNodeConfig(trace_period_s=case.trace_period_s),
    )
    result = run_closed_loop(cfg, stop=run_stop)
    summary = result.summary
    fuel = result.plant.vehicle.engine
    summary["derived"] = derive(load_trace(trace_path), fuel.fuel_lower_heating_value_j_g, summary)
    summary["case"] = {
        "name": case.name,
        "scenario": case.scenario,
        "variant": case.variant,
        "duration_s": case.duration_s,
        "stop_after_100_s": case.stop_after_100_s,
        "trace_period_s": case.trace_period_s,
        "vehicle": vehicle,
        "controller_overrides": overrides,
        "trace": trace_path.name,
    }
    write_text_atomic(out / f"{case.name}.json", json.dumps(summary, indent=1), "run summary")
    return case.name, time.perf_counter() - t0


def _stop_after_100(delay_s: float, stop: threading.Event) -> Callable[..., None]:
    reached: list[float] = []

    def on_tick(t_s: float, plant: Any, ecu: Any) -> None:
        if not reached and plant.readings.vehicle_speed_kmh >= 100.0:
            reached.append(t_s)
        if reached and t_s >= reached[0] + delay_s:
            stop.set()

    return on_tick


def _discard_partials(runs_dir: Path, names: Iterable[str]) -> None:
    """Remove what runs stopped half-way left (``NAME.csv.partial``, ``NAME.json.partial``)."""
    for name in names:
        for suffix in (".csv", ".json"):
            partial_path(runs_dir / f"{name}{suffix}").unlink(missing_ok=True)


def run_cases(
    cases: Iterable[Case],
    vehicle: str,
    runs_dir: Path,
    *,
    workers: int = 2,
    on_done: Callable[[str, float], None] | None = None,
    stop: threading.Event | None = None,
) -> list[str]:
    """Run all ``cases`` in ``workers`` processes (1: in this process); the names done.

    A SIGINT or SIGTERM while they run, or ``stop`` set (by the caller's signal handler, or
    by ``on_done``), ends everything at once (:func:`hil.run.pool.run_tasks` in terminate
    mode): the worker processes are terminated (in process: the run is cut short), the runs
    in progress discarded (their partial files removed), the finished runs kept; the list
    then holds fewer names than ``cases``. A signal is passed on to ``stop``: it is set, and
    a :class:`hil.run.closed_loop.StopEvent` records the signal's number.
    """
    from hil.run.closed_loop import StopEvent

    runs_dir.mkdir(parents=True, exist_ok=True)
    cases = list(cases)
    done: list[str] = []

    def on_result(i: int, result: tuple[str, float]) -> None:
        done.append(result[0])
        if on_done is not None:
            on_done(*result)

    pool = PoolConfig(workers=workers, progress=False, desc="report", stop="terminate")
    try:
        run_tasks(
            run_case,
            [(c, vehicle, str(runs_dir)) for c in cases],
            pool,
            on_result=on_result,
            cancel=stop,
        )
    except BatchInterrupted as err:
        _discard_partials(runs_dir, [c.name for c in cases if c.name not in done])
        if stop is not None and err.signum is not None:
            if isinstance(stop, StopEvent) and stop.signum is None:
                stop.signum = err.signum
            stop.set()
    return done


# --------------------------------------------------------------------------- traces


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV trace as one float array per column."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        # empty cells (e.g. no target speed in a profile scenario) become NaN
        rows = [[c if c else "nan" for c in line.rstrip("\n").split(",")] for line in fh]
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def _transitions(phase: np.ndarray, a: int, b: int) -> np.ndarray:
    """Indices k where phase goes from ``a`` (at k-1) to ``b`` (at k)."""
    return np.nonzero((phase[:-1] == a) & (phase[1:] == b))[0] + 1


def _energy_kj(p_w: np.ndarray, dt_s: float) -> float:
    return float(np.sum(p_w) * dt_s / 1e3)


def _r(x: float, nd: int = 4) -> float | None:
    return round(float(x), nd) + 0.0 if math.isfinite(x) else None  # + 0.0: no "-0.0"


def shift_excitations(tr: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """Per shift (shift phase leaving IDLE), the gears, the vehicle speed at its start and
    the three excitation instants (s).

    ``disengaged_s``: first sample past CLUTCH_OPENING (None when the shift started with the
    clutch already open); ``synchronised_s``: first sample in GEAR_IN or later (a
    synchronisation shorter than one trace sample goes straight from GEAR_OUT to GEAR_IN);
    ``reengaged_s``: CLUTCH_CLOSING -> IDLE (None when the trace ends first). Each with
    ``*_pp_nm``, the peak-to-peak output-shaft torque from 50 ms before to 150 ms after.
    """
    t, ph, tm = tr["time_s"], tr["shift_phase"].astype(int), tr["motor_torque_nm"]
    starts = np.nonzero((ph[:-1] == 0) & (ph[1:] != 0))[0] + 1
    ends = np.nonzero((ph[:-1] != 0) & (ph[1:] == 0))[0] + 1
    out = []
    for s in starts:
        later = ends[ends > s]
        e = int(later[0]) if later.size else len(t)
        seg = ph[s:e]

        def first(cond: np.ndarray, s: int = int(s)) -> float | None:
            k = np.nonzero(cond)[0]
            return _r(t[s + k[0]]) if k.size else None

        closed = e < len(t) and ph[e - 1] == 5
        is_open = tr["clutch_position_pct"][s:e] >= _OPEN_PCT
        rec: dict[str, Any] = {
            "start_s": _r(t[s]),
            "end_s": _r(t[min(e, len(t) - 1)]),
            "from_gear": int(tr["gear"][s - 1]),
            "to_gear": int(tr["gear_target"][s]),
            "speed_kmh": _r(tr["vehicle_speed_kmh"][s], 2),
            "disengaged_s": first(seg >= 2) if seg[0] == 1 else None,
            "synchronised_s": first(seg >= 4),
            "reengaged_s": _r(t[e]) if closed else None,
            "motor_mean_open_nm": _r(float(np.mean(tm[s:e][is_open])), 2)
            if is_open.any()
            else None,
        }
        for key in ("disengaged", "synchronised", "reengaged"):
            at = rec[f"{key}_s"]
            rec[f"{key}_pp_nm"] = (
                None
                if at is None
                else _peak_to_peak(
                    t, tr["output_shaft_torque_nm"], at - _EXC_BEFORE_S, at + _EXC_AFTER_S
                )
            )
        out.append(rec)
    return out


def _mean_where(y: np.ndarray, where: np.ndarray) -> float | None:
    return _r(float(np.mean(y[where])), 2) if where.any() else None


def _peak_to_peak(t: np.ndarray, y: np.ndarray, t0: float, t1: float) -> float | None:
    w = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    return _r(float(np.ptp(y[w])), 2) if w.any() else None


def _shift_time_loss(
    tr: dict[str, np.ndarray], shifts: list[dict[str, Any]], dt_s: float
) -> list[float | None]:
    t = tr["time_s"]
    v = tr["vehicle_speed_kmh"] / 3.6
    a = np.gradient(v, t)
    out: list[float | None] = []
    for s in shifts:
        pre = (t >= s["start_s"] - _PRE_SHIFT_S) & (t < s["start_s"])
        win = (t >= s["start_s"]) & (t <= s["end_s"])
        a_ref = float(np.mean(a[pre])) if pre.any() else float("nan")
        if not a_ref > 0.05:
            out.append(None)
            continue
        out.append(_r(float(np.sum(1.0 - a[win] / a_ref) * dt_s)))
    return out


def derive(tr: dict[str, np.ndarray], lhv_j_g: float, summary: dict[str, Any]) -> dict[str, Any]:
    """The report's trace-derived quantities (see the module docstring); energies in kJ."""
    t = tr["time_s"]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    p_batt = tr["battery_voltage_v"] * tr["battery_current_a"]
    w_m = tr["motor_speed_rpm"] * RAD_S_PER_RPM
    p_mot = tr["motor_torque_nm"] * w_m
    p_eng = tr["engine_torque_nm"] * tr["engine_speed_rpm"] * RAD_S_PER_RPM
    in_shift = tr["shift_phase"] != 0
    excitations = shift_excitations(tr)
    fuel_g = float(summary.get("fuel_g") or 0.0)
    eng_kj = _energy_kj(np.maximum(p_eng, 0.0), dt)
    eta = eng_kj * 1e3 / (fuel_g * lhv_j_g) if fuel_g > 0 else float("nan")
    net_kj = _energy_kj(p_batt, dt)
    # fuel the engine would burn, at its mean efficiency in this run, to put the net battery
    # energy back (charging losses ignored: a lower bound of the correction)
    fuel_eq_g = net_kj * 1e3 / (eta * lhv_j_g) if eta > 0 else 0.0
    l_100 = summary.get("fuel_l_per_100km")
    corrected = (
        l_100 * (fuel_g + fuel_eq_g) / fuel_g if l_100 is not None and fuel_g > 0 else float("nan")
    )
    braking = tr["brake_pct"] > 0.0
    damping = tr["mcu_mode"] == int(Mode.DAMPING)
    first_100 = np.nonzero(tr["vehicle_speed_kmh"] >= 100.0)[0]
    upto = slice(0, int(first_100[0]) + 1 if first_100.size else len(t))
    drive = np.maximum(p_mot, 0.0)
    return {
        "trace_period_s": _r(dt, 6),
        "battery_charge_kj": _r(-_energy_kj(np.minimum(p_batt, 0.0), dt), 2),
        "battery_discharge_kj": _r(_energy_kj(np.maximum(p_batt, 0.0), dt), 2),
        "battery_net_kj": _r(net_kj, 2),
        "battery_charge_braking_kj": _r(-_energy_kj(np.minimum(p_batt, 0.0) * braking, dt), 2),
        "motor_regen_mech_kj": _r(-_energy_kj(np.minimum(p_mot, 0.0) * braking, dt), 2),
        "motor_absorbed_not_braking_kj": _r(-_energy_kj(np.minimum(p_mot, 0.0) * ~braking, dt), 2),
        "motor_absorbed_to_100_kj": _r(-_energy_kj(np.minimum(p_mot[upto], 0.0), dt), 2),
        "motor_drive_in_shifts_to_100_kj": _r(_energy_kj(drive[upto] * in_shift[upto], dt), 2),
        "motor_drive_outside_shifts_to_100_kj": _r(
            _energy_kj(drive[upto] * ~in_shift[upto], dt), 2
        ),
        "motor_mean_damping_nm": _mean_where(tr["motor_torque_nm"], damping),
        "motor_mean_damping_to_100_nm": _mean_where(tr["motor_torque_nm"][upto], damping[upto]),
        "engine_positive_work_kj": _r(eng_kj, 2),
        "engine_mean_efficiency": _r(eta),
        "fuel_soc_corrected_l_per_100km": _r(corrected, 3),
        "time_in_shifts_to_100_s": _r(float(np.sum(in_shift[upto]) * dt), 3),
        "shift_excitations": [
            {**e, "time_loss_s": x}
            for e, x in zip(excitations, _shift_time_loss(tr, excitations, dt))
        ],
    }
