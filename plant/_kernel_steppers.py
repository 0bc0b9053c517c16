"""The compiled kernel behind the plant's two stepping APIs (optional extra ``fast``).

:class:`NumbaStep` serves :meth:`plant.model.Plant.step` (immutable states);
:class:`InPlaceStepper` serves :meth:`plant.model.Plant.stepper` (state kept in arrays).
Both hand every step the kernel does not cover to the Python reference.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from plant._kernel_layout import pack
from plant._kernel_numba import (
    IO_BRAKE,
    IO_CMD,
    IO_EN_E,
    IO_EN_L,
    IO_ENGON,
    IO_GEAR,
    IO_GRADE,
    IO_IN,
    IO_POS,
    IO_SIZE,
    IO_STARTER,
    IO_THR,
    IO_TIME,
    IO_TOPO,
    kernel,
)
from plant._kernel_readings import (
    R_DIST,
    R_DRIVE_NM,
    R_ENGINE,
    R_GBX_IN,
    R_GBX_OUT_NM,
    R_MOTOR,
    R_OUT,
    R_OUT_SHAFT_NM,
    R_SIZE,
    R_SLIP,
    R_SPEED,
    RP_DRIVE,
    RP_FD,
    RP_HEAD,
    RP_OUTPUT,
    readings_kernel,
)
from plant.battery import BatteryState
from plant.engine import IdleState
from plant.readings import Readings, reading_plan, readings
from plant.state import EnergyLedger, PlantInputs, PlantState, TopologyKey
from plant.tables import StepModel
from plant.units import RPM_PER_RAD_S

if TYPE_CHECKING:
    from plant.model import Plant

__all__ = ["InPlaceStepper", "NumbaStep"]

Array = NDArray[np.float64]
#: the reference step, ``plant._step.step``
StepFunction = Callable[[StepModel, PlantState, PlantInputs, float], PlantState]


#: constructors of the frozen slotted state parts without the dataclass ``__init__`` (the
#: slot descriptors set the one field; these objects are built once per step)
_new = object.__new__
#: a NamedTuple's ``__new__`` is a Python function of 19 arguments; the tuple's own is not
_tuple_new = tuple.__new__
_set_soc = BatteryState.__dict__["soc"].__set__
_set_integ = IdleState.__dict__["integrator_pct"].__set__
#: the ledger's running totals in the order the kernel keeps them (``IO_EN_E .. IO_EN_L``)
_LEDGER_TOTALS = tuple(f.name for f in dataclasses.fields(EnergyLedger))[:7]


def _load(io: Array, state: PlantState) -> None:
    """The state's scalars (and its energy ledger's totals) into the kernel's ``io``."""
    en = state.energy
    io[:IO_THR] = (
        state.time_s,
        state.motor_torque_nm,
        state.battery.soc,
        state.idle.integrator_pct,
        state.fuel_g,
        state.friction_sign,
        en.engine_work_j,
        en.motor_work_j,
        en.road_work_j,
        en.clutch_dissipated_j,
        en.sync_dissipated_j,
        en.damper_dissipated_j,
        en.mesh_loss_j,
    )


def _ledger(io: Array, before: EnergyLedger) -> EnergyLedger:
    """The ledger after kernel steps from ``before``: the totals the kernel kept in ``io``
    (kernel steps have no events, so the event energy stays)."""
    led = _new(EnergyLedger)  # the frozen dataclass's fields, without its ``__init__``
    fields = led.__dict__
    fields.update(zip(_LEDGER_TOTALS, io[IO_EN_E : IO_EN_L + 1].tolist()))
    fields["event_energy_j"] = before.event_energy_j
    return led


class NumbaStep:
    """The compiled common path behind the immutable :class:`PlantState` API.

    ``step`` returns the next state, or ``None`` when the step is not on the common path
    (the caller then runs the Python reference step). The state scalars the kernel wrote
    for the state it returned last stay in its ``io`` vector: stepping on from that state
    copies only the inputs in.
    """

    def __init__(self, model: StepModel, stiction_rad_s: float) -> None:
        self.data, self.ids = pack(model, stiction_rad_s)
        self.io = np.zeros(IO_SIZE)
        self.dt_s = model.dt_s
        self.energy = model.energy
        self._last: PlantState | None = None
        # load (or compile) the machine code now, not in the first step of a real-time run:
        # for a writable state vector (the in-place stepper) and a read-only one (a
        # PlantState's x, here): numba types the two apart, each its own machine code
        size = next(iter(model.tables.values())).size
        frozen = np.zeros(size)
        frozen.setflags(write=False)
        for x in (np.zeros(size), frozen):
            kernel(self.data, x, np.zeros(IO_SIZE), np.empty(size))
        plan = np.zeros(RP_HEAD)  # no springs: the smallest valid readings plan
        plan[RP_DRIVE] = plan[RP_OUTPUT] = -1.0
        plan[RP_FD] = 1.0
        readings_kernel(plan, np.zeros(size), np.empty(R_SIZE))

    def step(self, state: PlantState, inputs: PlantInputs, dt: float) -> PlantState | None:
        """One step of ``dt`` on the common path, or ``None``."""
        if dt != self.dt_s:
            return None  # other step lengths: the Python step
        io = self.io
        if state is not self._last:
            _load(io, state)
            io[IO_TOPO] = self.ids[state.key]
        io[IO_THR] = inputs.throttle_pct
        io[IO_POS] = inputs.clutch_position_pct
        io[IO_GEAR] = inputs.gear_request
        io[IO_CMD] = inputs.motor_torque_cmd_nm
        io[IO_BRAKE] = inputs.brake_pct
        io[IO_GRADE] = inputs.grade_rad
        io[IO_ENGON] = 1.0 if inputs.engine_on else 0.0
        io[IO_STARTER] = inputs.starter_torque_nm
        x = state.x
        out = np.empty(x.shape[0])
        if not kernel(self.data, x, io, out):
            self._last = None
            return None
        (t_m, soc, integ, fuel, fsign, t_e, t_c, t_sd, thr, power, volt, current, blim, mlim,
         fuel_rate, time_s) = io[IO_IN:].tolist()  # fmt: skip
        out.setflags(write=False)
        batt = state.battery
        if soc != batt.soc:
            batt = _new(BatteryState)
            _set_soc(batt, soc)
        idle = state.idle
        if integ != idle.integrator_pct:
            idle = _new(IdleState)
            _set_integ(idle, integ)
        nxt: PlantState = _tuple_new(
            PlantState,
            (
                time_s,
                state.key,
                out,
                t_m,
                batt,
                idle,
                fuel,
                fsign,
                t_e,
                t_c,
                t_sd,
                thr,
                power,
                volt,
                current,
                blim != 0.0,
                mlim != 0.0,
                fuel_rate,
                _ledger(io, state.energy) if self.energy else state.energy,
            ),
        )
        self._last = nxt
        return nxt


class InPlaceStepper:
    """Stepping in place on the compiled kernel: no :class:`PlantState` per step.

    The state lives in a vector and the kernel's ``io`` scalars; :attr:`state` builds the
    immutable state when asked. Steps off the common path run the Python reference on that
    state and load its result. Made by :meth:`plant.model.Plant.stepper`.
    """

    def __init__(
        self,
        model: StepModel,
        fast: NumbaStep,
        reference: StepFunction,
        state: PlantState,
        plant: Plant | None = None,
    ) -> None:
        self._plant = plant
        self._model = model
        self._data = fast.data
        self._ids = fast.ids
        self._reference = reference
        self.dt_s = model.dt_s
        self._io = np.zeros(IO_SIZE)
        self._plans: dict[TopologyKey, Array] = {}
        self._r_out = np.empty(R_SIZE)
        self.load(state)

    def load(self, state: PlantState) -> None:
        """Continue from ``state``."""
        io = self._io
        _load(io, state)
        io[IO_TOPO] = self._ids[state.key]
        self._x = np.array(state.x, dtype=float)
        self._x_next = np.empty_like(self._x)
        self._key = state.key
        self._energy = state.energy
        self._state: PlantState | None = state

    def step(self, inputs: PlantInputs) -> None:
        """Advance by one base step under ``inputs``."""
        io = self._io
        io[IO_THR] = inputs.throttle_pct
        io[IO_POS] = inputs.clutch_position_pct
        io[IO_GEAR] = inputs.gear_request
        io[IO_CMD] = inputs.motor_torque_cmd_nm
        io[IO_BRAKE] = inputs.brake_pct
        io[IO_GRADE] = inputs.grade_rad
        io[IO_ENGON] = 1.0 if inputs.engine_on else 0.0
        io[IO_STARTER] = inputs.starter_torque_nm
        if kernel(self._data, self._x, io, self._x_next):
            self._x, self._x_next = self._x_next, self._x
            self._state = None
        else:
            self.load(self._reference(self._model, self.state, inputs, self.dt_s))

    @property
    def time_s(self) -> float:
        """Time of the current state (s)."""
        return float(self._io[IO_TIME])

    def readings(self) -> Readings:
        """:func:`plant.readings.readings` of the current state, from the arrays (the state
        is not built; the vector part compiled, :func:`plant._kernel_readings.readings_kernel`).
        Needs the stepper made by :meth:`plant.model.Plant.stepper`."""
        plant = self._plant
        assert plant is not None, "a stepper made by Plant.stepper"
        if self._state is not None:  # after an event step the state is there anyway
            return readings(plant, self._state)
        key = self._key
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = _pack_reading_plan(plant, key)
        out = self._r_out
        readings_kernel(plan, self._x, out)
        v = out.tolist()
        (t_m, soc, _, fuel, _, t_e, t_c, _, thr, power, volt, current, blim, mlim, fuel_rate,
         time_s) = self._io[IO_IN:].tolist()  # fmt: skip
        return _tuple_new(
            Readings,
            (
                time_s, v[R_SPEED], v[R_DIST], v[R_ENGINE], v[R_GBX_IN], v[R_OUT], v[R_MOTOR],
                key.gear, key.clutch_locked, v[R_SLIP], thr, t_e, t_c,
                t_m if plant.vehicle.driveline.motor_present else 0.0,
                v[R_GBX_OUT_NM], v[R_OUT_SHAFT_NM], v[R_DRIVE_NM], 100.0 * soc, volt, current,
                power, fuel, fuel_rate, mlim != 0.0, blim != 0.0,
            ),
        )  # fmt: skip

    @property
    def state(self) -> PlantState:
        """The current state (built on first access after a step)."""
        s = self._state
        if s is None:
            (t_m, soc, integ, fuel, fsign, t_e, t_c, t_sd, thr, power, volt, current, blim,
             mlim, fuel_rate, time_s) = self._io[IO_IN:].tolist()  # fmt: skip
            x = self._x.copy()
            x.setflags(write=False)
            s = self._state = PlantState(
                time_s,
                self._key,
                x,
                t_m,
                BatteryState(soc),
                IdleState(integ),
                fuel,
                fsign,
                t_e,
                t_c,
                t_sd,
                thr,
                power,
                volt,
                current,
                blim != 0.0,
                mlim != 0.0,
                fuel_rate,
                _ledger(self._io, self._energy) if self._model.energy else self._energy,
            )
        return s


def _pack_reading_plan(plant: Plant, key: TopologyKey) -> Array:
    """:class:`plant.readings.ReadingPlan` of ``key`` as the array
    :func:`plant._kernel_readings.readings_kernel` reads (layout ``RP_*``)."""
    rp = plant.reading_plans.get(key) or reading_plan(plant, key)
    dp = plant.vehicle.driveline
    head: list[float] = [rp.iw, rp.theta_w, rp.ie, rp.ig, rp.id_, rp.im, rp.ic1, rp.ic2]
    head += [dp.wheel_radius_m, dp.final_drive_ratio, RPM_PER_RAD_S]
    terms: list[float] = []
    for spring in (rp.drive, rp.output):
        if spring is None:
            head += [-1.0, 0.0, 0.0, 0.0, 0.0]
            continue
        head += [spring.state_index, spring.stiffness_nm_rad, spring.damping_nms_rad]
        head += [len(spring.terms), RP_HEAD + len(terms)]
        for i, a in spring.terms:
            terms += [i, a]
    assert len(head) == RP_HEAD
    return np.array(head + terms, dtype=np.float64)
