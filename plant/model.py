"""The plant: one pure fixed step of the whole powertrain.

``Plant(vehicle).step(state, inputs, dt_s) -> state``. Between events the driveline is the
exact ZOH discretisation of :mod:`plant.discrete`; the nonlinear torques (engine map, clutch
and synchroniser friction, motor, road load eq. 17, brakes) are evaluated at the start of the
step and held over it. Events that switch the topology are located inside the step:

* clutch lock (eq. 11): while slipping, the slip speed changes sign within the step; at the
  crossing (found by secant on the exact flow, to 1/64 of a step) the clutch locks if the
  torque the lock must carry stays below the static capacity (eq. 15 with ``mu_static``),
  otherwise it keeps slipping the other way;
* clutch unlock: while locked, the torque the lock must carry exceeds the static capacity;
* synchroniser lock: in neutral with a gear requested, synchroniser friction acts until the
  slip speed across the dog clutch changes sign, then the gear engages;
* gear out: at the step boundary when the requested gear differs from the engaged one.

At every switch, node speeds are mapped so angular momentum is conserved (merging nodes take
the momentum-weighted speed), but for a pair selection in neutral, which keeps the speeds
(docs/model.md section 6); spring deflections carry over by spring name; a new spring
(output shaft at gear-in) starts relaxed; what a switch adds or removes from the stored
energy is booked in the energy ledger.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any, Literal, Protocol

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant import _step, road
from plant import battery as bat
from plant import clutch as clu
from plant import engine as eng
from plant.driveline import NODE_NAMES, Topology
from plant.readings import Readings, readings
from plant.state import ClutchState, EnergyLedger, PlantInputs, PlantState, TopologyKey
from plant.tables import EVENT_RESOLUTION, StepModel, TopologyTable, build_step_model
from plant.units import RAD_S_PER_RPM
from plant.vehicle import Vehicle

__all__ = [
    "EVENT_RESOLUTION",
    "KERNELS",
    "WHEEL_STICTION_RAD_S",
    "ClutchState",
    "EnergyLedger",
    "Plant",
    "PlantInputs",
    "PlantState",
    "Stepper",
    "TopologyKey",
    "numba_available",
]

Array = NDArray[np.float64]

#: Speed below which Coulomb-like road/brake resistance is regularised (rad/s at the wheel).
WHEEL_STICTION_RAD_S = _step.WHEEL_STICTION_RAD_S

Kernel = Literal["python", "numba", "auto"]
#: the step kernels :class:`Plant` can use
KERNELS: tuple[str, ...] = ("python", "numba", "auto")


class _FastStep(Protocol):
    def step(self, state: PlantState, inputs: PlantInputs, dt: float) -> PlantState | None: ...


class Stepper(Protocol):
    """Stepping in place (:meth:`Plant.stepper`): ``step(inputs)``, then read ``state``."""

    @property
    def state(self) -> PlantState: ...

    @property
    def time_s(self) -> float: ...

    def step(self, inputs: PlantInputs) -> None: ...

    def load(self, state: PlantState) -> None: ...

    def readings(self) -> Readings: ...


class _PythonStepper:
    """:class:`Stepper` over the immutable step (the Python kernel)."""

    def __init__(self, plant: Plant, state: PlantState) -> None:
        self._plant = plant
        self.state = state

    @property
    def time_s(self) -> float:
        return self.state.time_s

    def step(self, inputs: PlantInputs) -> None:
        self.state = self._plant.step(self.state, inputs)

    def load(self, state: PlantState) -> None:
        self.state = state

    def readings(self) -> Readings:
        return readings(self._plant, self.state)


def numba_available() -> bool:
    """Whether the compiled kernel can be used (the ``fast`` extra, numba, is installed)."""
    return importlib.util.find_spec("numba") is not None


class Plant:
    """The powertrain of one vehicle, stepped at a fixed ``dt_s``.

    A thin facade over the step kernel (:func:`plant._step.step`) and its tables
    (:func:`plant.tables.build_step_model`).

    Parameters
    ----------
    vehicle:
        The vehicle (``plant.vehicle.load_vehicle``).
    dt_s:
        Base step (s); steps of another length are discretised on first use and cached.
    energy:
        Keep the exact energy ledger (costs about 2 us per step with the Python kernel, a
        fraction of that with numba's).
    kernel:
        ``"python"``: the reference step (:func:`plant._step.step`). ``"numba"``: the common
        path (no topology change in the step, base step length) compiled
        (:mod:`plant._kernel_numba`, the ``fast`` extra), every other step by the reference.
        ``"auto"`` (default): ``"numba"`` when numba is installed, else ``"python"``. The
        two agree to round-off (bit for bit where numba's BLAS is numpy's). With numba the
        plant keeps a small scratch buffer: step one ``Plant`` from one thread at a time.

    Raises
    ------
    ValueError
        An unknown ``kernel``; ``"numba"`` without numba installed.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        dt_s: float = 1e-3,
        *,
        energy: bool = False,
        kernel: Kernel = "auto",
    ) -> None:
        if kernel not in KERNELS:
            raise ValueError(f"kernel {kernel!r} is not one of {', '.join(KERNELS)}")
        if kernel == "numba" and not numba_available():
            raise ValueError("kernel 'numba' needs numba: pip install 'mhev-hil[fast]'")
        self.vehicle = vehicle
        self.dt_s = dt_s
        self.energy = energy
        self.model: StepModel = build_step_model(vehicle, dt_s, energy=energy)
        self._fast: _FastStep | None = None
        if kernel == "numba" or (kernel == "auto" and numba_available()):
            fast = importlib.import_module("plant._kernel_steppers")
            self._fast = fast.NumbaStep(self.model, WHEEL_STICTION_RAD_S)
        #: the kernel in use, ``"python"`` or ``"numba"``
        self.kernel: str = "python" if self._fast is None else "numba"
        #: per-topology index lookups of :func:`plant.readings.readings`, filled on first use
        self.reading_plans: dict[TopologyKey, Any] = {}

    def topology(self, key: TopologyKey) -> Topology:
        """The assembled driveline of configuration ``key``."""
        return self.model.tables[key].topology

    def table(self, key: TopologyKey) -> TopologyTable:
        """The step kernel's table of configuration ``key`` (state layout, node indices)."""
        return self.model.tables[key]

    # ------------------------------------------------------------------ state helpers
    def initial_state(
        self,
        *,
        vehicle_speed_kmh: float = 0.0,
        gear: int = 1,
        engine_speed_rpm: float | None = None,
        clutch_locked: bool | None = None,
        soc: float | None = None,
    ) -> PlantState:
        """A consistent initial state: springs relaxed, driveline speeds from the vehicle speed.

        With the clutch locked and a gear in, the engine speed follows from the vehicle speed;
        otherwise the engine runs at ``engine_speed_rpm`` (default: idle).
        """
        v = self.vehicle
        p = v.driveline
        omega_w = vehicle_speed_kmh / 3.6 / p.wheel_radius_m
        omega_d = omega_w * p.final_drive_ratio
        omega_g = omega_d * p.ratio(gear) if gear else 0.0
        idle = v.engine.idle_speed_rad_s
        omega_e = idle if engine_speed_rpm is None else engine_speed_rpm * RAD_S_PER_RPM
        if clutch_locked is None:
            clutch_locked = gear != 0 and omega_g >= idle
        if clutch_locked and gear:
            omega_e = omega_g
        if clutch_locked and not gear:
            omega_g = omega_e
        key = TopologyKey(clutch_locked, gear, gear or 1)
        tab = self.model.tables[key]
        x = np.zeros(tab.size)
        speeds = {
            "e": omega_e,
            "F": omega_e,
            "c1": omega_e,
            "c2": omega_g if not clutch_locked else omega_e,
            "g": omega_g,
            "d": omega_d,
            "w": omega_w,
            "m": omega_d,
            "t": omega_w,
        }
        for k, members in enumerate(tab.topology.members):
            x[k] = speeds[members[0]]
        batt = bat.BatteryState(soc=v.battery.soc_initial if soc is None else soc)
        return PlantState(
            time_s=0.0,
            key=key,
            x=_frozen(x),
            motor_torque_nm=0.0,
            battery=batt,
            idle=eng.IdleState(),
            battery_voltage_v=bat.open_circuit_voltage_v(v.battery, batt.soc),
        )

    def settle(self, state: PlantState, inputs: PlantInputs) -> PlantState:
        """The same speeds with the springs at their quasi-static deflections for ``inputs``.

        Solves ``J^-1 (u - C omega - B^T K delta) = R a`` for the deflections ``delta`` and the
        rigid-body accelerations ``a`` (``R``: the rigid-body velocity shapes, null space of
        ``B``), i.e. the state in which the driveline accelerates as a rigid body under the
        torques of ``inputs``: a run started from it shows no start-up shuffle.
        """
        tab = self.model.tables[state.key]
        topo = tab.topology
        n, s = tab.n_nodes, tab.n_springs
        probe = self.step(state, inputs, self.dt_s)
        w_w = float(state.x[topo.index("w")])
        grade_t, resist_t = road.road_load_components(self.vehicle.road, w_w, inputs.grade_rad)
        brake_t = road.brake_torque_capacity_nm(self.vehicle.road, inputs.brake_pct)
        reg = max(-1.0, min(1.0, w_w / WHEEL_STICTION_RAD_S))
        wheel = -grade_t - (resist_t + brake_t) * reg
        clutch = 0.0 if state.key.clutch_locked else probe.clutch_torque_nm
        tq = (probe.engine_torque_nm, probe.motor_torque_nm, wheel, clutch, 0.0, 0.0, 0.0, 0.0)
        u = np.array(_step.torque_vector(tab.node_of, n, tq))
        om = state.x[:n]
        b = topo.incidence
        k = np.array([sp.stiffness_nm_rad for sp in topo.springs])
        jinv = 1.0 / topo.inertia_kg_m2
        rigid = scipy.linalg.null_space(b)
        lhs = np.hstack([jinv[:, None] * (b.T * k[None, :]), rigid])
        rhs = jinv * (u - topo.damping_nms_rad @ om)
        sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        x = np.array(state.x)
        x[n : n + s] = sol[:s]
        return state._replace(x=_frozen(x))

    def speed_rad_s(self, state: PlantState, node: str) -> float:
        """Speed of physical node ``node`` (one of ``NODE_NAMES``)."""
        k = self.model.tables[state.key].topology.index(node)
        return float(state.x[k])

    def speeds_rad_s(self, state: PlantState) -> dict[str, float]:
        """Speeds (rad/s) of the physical nodes present, by name (merged nodes repeat)."""
        tab = self.model.tables[state.key]
        return {name: float(state.x[k]) for name, k in zip(NODE_NAMES, tab.node_of) if k >= 0}

    def spring_torque_nm(self, state: PlantState, name: str) -> float:
        """Torque transmitted by spring ``name`` at its downstream end (0 if absent)."""
        tab = self.model.tables[state.key]
        j = tab.spring.get(name)
        if j is None:
            return 0.0
        n = tab.n_nodes
        sp = tab.topology.springs[j - n]
        rate = float(tab.topology.incidence[j - n] @ state.x[:n])
        return -(sp.stiffness_nm_rad * float(state.x[j]) + sp.damping_nms_rad * rate)

    def stored_energy_j(self, state: PlantState) -> float:
        """Kinetic plus spring energy of the driveline (J)."""
        return self.model.tables[state.key].stored_energy_j(state.x)

    def distance_m(self, state: PlantState) -> float:
        """Distance travelled (m), from the wheel angle."""
        tab = self.model.tables[state.key]
        return float(state.x[tab.theta_w]) * self.vehicle.driveline.wheel_radius_m

    def clutch_state(self, state: PlantState, clutch_position_pct: float) -> ClutchState:
        """Locked, slipping, or open (no clamp load at ``clutch_position_pct``)."""
        return self.clutch_state_at(state.key.clutch_locked, clutch_position_pct)

    def clutch_state_at(self, clutch_locked: bool, clutch_position_pct: float) -> ClutchState:
        """:meth:`clutch_state` of a state locked or not (e.g. ``Readings.clutch_locked``)."""
        if clutch_locked:
            return ClutchState.LOCKED
        if clu.slip_torque_capacity_nm(self.vehicle.clutch, clutch_position_pct) <= 0.0:
            return ClutchState.OPEN
        return ClutchState.SLIPPING

    def switch_topology(self, x: Array, old: TopologyKey, new: TopologyKey) -> tuple[Array, float]:
        """Map state vector ``x`` from topology ``old`` to ``new`` conserving angular momentum
        (a pair selection in neutral keeps the speeds: docs/model.md section 6).

        Returns the new state vector and the change of stored energy (J) the switch causes
        (merging nodes at different speeds, releasing a spring, reflected-inertia change).
        """
        return _step.switch(self.model, x, old, new, energy=True)

    # ------------------------------------------------------------------ the step
    def prepare_realtime(self) -> None:
        """Build now what the step would otherwise build the first time it needs it.

        For a run against a wall clock: with the Python kernel, the slip sample rows of the
        clutch and synchroniser (:meth:`plant.tables.Discretisations.prepare`) are otherwise
        built inside the first step of each gear's first shift, a stall of several ticks.
        The numba kernel's layout holds them already. Results are unchanged (bit for bit).
        About 40 ms on the README machine (``benchmarks/first_shift_stall.py``). An event's
        sub-steps (``k/64`` of a step, up to three per event) stay on first use.
        """
        self.model.discretisations.prepare()

    def stepper(self, state: PlantState) -> Stepper:
        """A stepper that advances ``state`` in place by base steps (the fast API for sweeps).

        With the numba kernel the state stays in arrays between steps and a
        :class:`PlantState` is only built when ``stepper.state`` is read; results are those of
        :meth:`step`. With the Python kernel it simply wraps :meth:`step`.
        """
        fast = self._fast
        if fast is None:
            return _PythonStepper(self, state)
        mod = importlib.import_module("plant._kernel_steppers")
        stepper: Stepper = mod.InPlaceStepper(self.model, fast, _step.step, state, self)
        return stepper

    def step(self, state: PlantState, inputs: PlantInputs, dt_s: float | None = None) -> PlantState:
        """Advance the plant by one step (pure: ``state`` is not modified)."""
        dt = self.dt_s if dt_s is None else dt_s
        fast = self._fast
        if fast is not None:
            nxt = fast.step(state, inputs, dt)
            if nxt is not None:
                return nxt
        return _step.step(self.model, state, inputs, dt)


def _frozen(x: Array) -> Array:
    x.setflags(write=False)
    return x
