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
the momentum-weighted speed); spring deflections carry over by spring name; a new spring
(output shaft at gear-in) starts relaxed; what a switch adds or removes from the stored
energy is booked in the energy ledger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from plant import battery as bat
from plant import clutch as clu
from plant import engine as eng
from plant import road
from plant.discrete import Discretisation, discretise
from plant.driveline import NODE_NAMES, Topology, build_topology, physical_inertias
from plant.vehicle import Vehicle

__all__ = [
    "ClutchState",
    "EnergyLedger",
    "Plant",
    "PlantInputs",
    "PlantState",
    "TopologyKey",
]

Array = NDArray[np.float64]

#: Sub-step resolution at which events are located inside a step.
EVENT_RESOLUTION = 64
#: Speed below which Coulomb-like road/brake resistance is regularised (rad/s at the wheel).
WHEEL_STICTION_RAD_S = 0.1
#: Same for engine friction at standstill (rad/s at the crankshaft).
ENGINE_STICTION_RAD_S = 5.0


class ClutchState(IntEnum):
    """Clutch state as the TCU reports it (DBC value table)."""

    LOCKED = 0
    SLIPPING = 1
    OPEN = 2


class TopologyKey(NamedTuple):
    clutch_locked: bool
    gear: int
    pair: int


@dataclass(frozen=True)
class PlantInputs:
    """Actuator inputs of one step.

    Attributes
    ----------
    throttle_pct:
        Throttle request 0..100 % (the idle controller may add to it).
    clutch_position_pct:
        Clutch actuator release travel: 0 % engaged (full clamp load), 100 % released.
    gear_request:
        Gearbox actuator: 0 neutral, 1..5 engage that gear (through its synchroniser).
    motor_torque_cmd_nm:
        Motor torque command at the rotor (positive drives forward).
    brake_pct:
        Service brake 0..100 % of the brake capacity.
    grade_rad:
        Road grade (positive uphill).
    engine_on:
        Ignition and fuel enabled (False: engine stop-start has stopped the engine; only its
        friction acts, no fuel, no idle control).
    starter_torque_nm:
        Starter motor torque on the crankshaft while cranking (Nm).
    """

    throttle_pct: float = 0.0
    clutch_position_pct: float = 0.0
    gear_request: int = 0
    motor_torque_cmd_nm: float = 0.0
    brake_pct: float = 0.0
    grade_rad: float = 0.0
    engine_on: bool = True
    starter_torque_nm: float = 0.0


@dataclass(frozen=True)
class EnergyLedger:
    """Exact work and dissipation over the run (J), for the energy balance.

    ``stored(final) - stored(initial) = engine + motor + road - clutch - sync - dampers
    + events`` to round-off (the held-torque work and the damper dissipation are integrated
    exactly, see :mod:`plant.discrete`).
    """

    engine_work_j: float = 0.0
    motor_work_j: float = 0.0
    road_work_j: float = 0.0
    clutch_dissipated_j: float = 0.0
    sync_dissipated_j: float = 0.0
    damper_dissipated_j: float = 0.0
    event_energy_j: float = 0.0

    def add(self, **kw: float) -> EnergyLedger:
        return replace(self, **{k: getattr(self, k) + v for k, v in kw.items()})

    @property
    def net_input_j(self) -> float:
        return (
            self.engine_work_j
            + self.motor_work_j
            + self.road_work_j
            + self.event_energy_j
            - self.clutch_dissipated_j
            - self.sync_dissipated_j
            - self.damper_dissipated_j
        )


class PlantState(NamedTuple):
    """Full plant state (immutable). ``x`` is in the coordinates of the topology ``key``:
    node speeds (rad/s), spring deflections (rad), wheel angle (rad); see
    :meth:`Plant.speeds_rad_s` for the named view.

    A NamedTuple rather than a frozen dataclass: it is built once per 1 ms step and a
    NamedTuple is several times cheaper to construct.
    """

    time_s: float
    key: TopologyKey
    x: Array
    motor_torque_nm: float
    battery: bat.BatteryState
    idle: eng.IdleState
    fuel_g: float = 0.0
    friction_sign: float = 0.0
    #: torques applied (held) during the last step, for readings and logs
    engine_torque_nm: float = 0.0
    clutch_torque_nm: float = 0.0
    sync_torque_nm: float = 0.0
    throttle_pct: float = 0.0
    battery_power_w: float = 0.0
    battery_voltage_v: float = 0.0
    battery_current_a: float = 0.0
    battery_limited: bool = False
    motor_limited: bool = False
    fuel_rate_g_s: float = 0.0
    energy: EnergyLedger = EnergyLedger()


@dataclass
class _Idx:
    """Indices of the physical nodes and springs in one topology's state vector."""

    n: int
    s: int
    e: int
    c1: int
    c2: int
    g: int
    d: int
    w: int
    m: int
    theta_w: int
    spring: dict[str, int]
    lock_torque: Array | None = None
    lock_torque_list: list[float] | None = None


class Plant:
    """The powertrain of one vehicle, stepped at a fixed ``dt_s``.

    Parameters
    ----------
    vehicle:
        The vehicle (``plant.vehicle.load_vehicle``).
    dt_s:
        Base step (s); steps of another length are discretised on first use and cached.
    energy:
        Keep the exact energy ledger (costs about 2 us per step).
    """

    def __init__(self, vehicle: Vehicle, dt_s: float = 1e-3, *, energy: bool = False) -> None:
        self.vehicle = vehicle
        self.dt_s = dt_s
        self.energy = energy
        p = vehicle.driveline
        self._topos: dict[TopologyKey, Topology] = {}
        self._idx: dict[TopologyKey, _Idx] = {}
        for locked in (True, False):
            for pair in range(1, p.n_gears + 1):
                for gear in (0, pair):
                    key = TopologyKey(locked, gear, pair)
                    topo = build_topology(p, clutch_locked=locked, gear=gear, pair=pair)
                    self._topos[key] = topo
                    self._idx[key] = self._make_index(topo)
        from plant._step import _node_map

        self._node_maps = {key: _node_map(self, key) for key in self._topos}
        self._disc: dict[tuple[TopologyKey, float], Discretisation] = {}
        self._frac_base: dict[TopologyKey, Array] = {}
        for key in self._topos:
            self._discretisation(key, dt_s)
            if not energy:  # event sub-steps: precompute so no expm runs inside the loop
                self._discretisation(key, dt_s * (EVENT_RESOLUTION // 2) / EVENT_RESOLUTION)

    # ------------------------------------------------------------------ set-up helpers
    def _make_index(self, topo: Topology) -> _Idx:
        def idx(name: str) -> int:
            try:
                return topo.index(name)
            except KeyError:
                return -1

        n, s = topo.n_nodes, topo.n_springs
        ix = _Idx(
            n=n,
            s=s,
            e=idx("e"),
            c1=idx("c1"),
            c2=idx("c2"),
            g=idx("g"),
            d=idx("d"),
            w=idx("w"),
            m=idx("m"),
            theta_w=n + s,
            spring={sp.name: n + j for j, sp in enumerate(topo.springs)},
        )
        if topo.clutch_locked:
            ix.lock_torque = self._lock_torque_row(topo, ix)
            ix.lock_torque_list = ix.lock_torque.tolist()
        return ix

    def _lock_torque_row(self, topo: Topology, ix: _Idx) -> Array:
        """Row vector ``h`` with ``T_lock = h @ [x; u]``: torque drum -> plate while locked.

        The merged node accelerates at ``a_c``; the drum alone is driven by the clutch damper
        spring, so the lock carries ``T_lock = T_spring_on_drum - I_c1 a_c``.
        """
        from plant.discrete import continuous_matrices

        a, bu, _ = continuous_matrices(topo)
        c = ix.c1
        acc = np.concatenate([a[c], bu[c]])
        sp = next(s for s in topo.springs if s.name == "clutch_spring")
        j = ix.spring["clutch_spring"]
        spring_on_drum = np.zeros_like(acc)
        # torque on node b of a spring is -(k delta + c delta'), delta' = omega_b - omega_a
        spring_on_drum[j] = -sp.stiffness_nm_rad
        spring_on_drum[c] += -sp.damping_nms_rad
        spring_on_drum[topo.index("F")] += sp.damping_nms_rad
        i_c1 = self.vehicle.driveline.clutch_drum_inertia_kg_m2
        return spring_on_drum - i_c1 * acc

    def _discretisation(self, key: TopologyKey, dt_s: float) -> Discretisation:
        ck = (key, dt_s)
        d = self._disc.get(ck)
        if d is None:
            k = round(dt_s / self.dt_s * EVENT_RESOLUTION)
            if (
                not self.energy
                and 0 < k < EVENT_RESOLUTION
                and abs(k * self.dt_s / EVENT_RESOLUTION - dt_s) < 1e-15
            ):
                # sub-steps of an event: powers of the 1/64-step flow (exact, ~10 us)
                import scipy.linalg

                from plant.discrete import augmented_generator

                base = self._frac_base.get(key)
                if base is None:
                    f = augmented_generator(self._topos[key])
                    base = self._frac_base[key] = scipy.linalg.expm(
                        f * (self.dt_s / EVENT_RESOLUTION)
                    )
                phi = np.linalg.matrix_power(base, k)
                n_x = phi.shape[0] - self._idx[key].n
                d = Discretisation(
                    self._topos[key], dt_s, np.ascontiguousarray(phi[:n_x]), None, None
                )
            else:
                d = discretise(self._topos[key], dt_s, with_energy=self.energy)
            self._disc[ck] = d
        return d

    def topology(self, key: TopologyKey) -> Topology:
        return self._topos[key]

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
        omega_e = idle if engine_speed_rpm is None else engine_speed_rpm * math.pi / 30
        if clutch_locked is None:
            clutch_locked = gear != 0 and omega_g >= idle
        if clutch_locked and gear:
            omega_e = omega_g
        if clutch_locked and not gear:
            omega_g = omega_e
        key = TopologyKey(clutch_locked, gear, gear or 1)
        ix = self._idx[key]
        x = np.zeros(ix.n + ix.s + 1)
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
        topo = self._topos[key]
        for k, members in enumerate(topo.members):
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
        import scipy.linalg

        from plant._step import _node_map, _Torques

        topo = self._topos[state.key]
        ix = self._idx[state.key]
        probe = self.step(state, inputs, self.dt_s)
        tq = _Torques()
        tq.engine = probe.engine_torque_nm
        tq.motor = probe.motor_torque_nm
        w_w = float(state.x[topo.index("w")])
        grade_t, resist_t = road.road_load_components(self.vehicle.road, w_w, inputs.grade_rad)
        brake_t = road.brake_torque_capacity_nm(self.vehicle.road, inputs.brake_pct)
        tq.wheel = -grade_t - (resist_t + brake_t) * max(-1.0, min(1.0, w_w / 0.1))
        if not state.key.clutch_locked:
            tq.clutch = probe.clutch_torque_nm
        u = np.array(tq.vector(_node_map(self, state.key), ix.n))
        om = state.x[: ix.n]
        b = topo.incidence
        k = np.array([sp.stiffness_nm_rad for sp in topo.springs])
        jinv = 1.0 / topo.inertia_kg_m2
        rigid = scipy.linalg.null_space(b)
        lhs = np.hstack([jinv[:, None] * (b.T * k[None, :]), rigid])
        rhs = jinv * (u - topo.damping_nms_rad @ om)
        sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        x = np.array(state.x)
        x[ix.n : ix.n + ix.s] = sol[: ix.s]
        return state._replace(x=_frozen(x))

    def speed_rad_s(self, state: PlantState, node: str) -> float:
        """Speed of physical node ``node`` (one of ``NODE_NAMES``)."""
        k = self._topos[state.key].index(node)
        return float(state.x[k])

    def speeds_rad_s(self, state: PlantState) -> dict[str, float]:
        topo = self._topos[state.key]
        out = {}
        for name in NODE_NAMES:
            try:
                out[name] = float(state.x[topo.index(name)])
            except KeyError:
                pass
        return out

    def spring_torque_nm(self, state: PlantState, name: str) -> float:
        """Torque transmitted by spring ``name`` at its downstream end (0 if absent)."""
        topo = self._topos[state.key]
        ix = self._idx[state.key]
        j = ix.spring.get(name)
        if j is None:
            return 0.0
        sp = topo.springs[j - ix.n]
        rate = float(topo.incidence[j - ix.n] @ state.x[: ix.n])
        return -(sp.stiffness_nm_rad * float(state.x[j]) + sp.damping_nms_rad * rate)

    def stored_energy_j(self, state: PlantState) -> float:
        """Kinetic plus spring energy of the driveline (J)."""
        topo = self._topos[state.key]
        ix = self._idx[state.key]
        om = state.x[: ix.n]
        de = state.x[ix.n : ix.n + ix.s]
        k = np.array([s.stiffness_nm_rad for s in topo.springs])
        return float(0.5 * topo.inertia_kg_m2 @ om**2 + 0.5 * k @ de**2)

    def distance_m(self, state: PlantState) -> float:
        ix = self._idx[state.key]
        return float(state.x[ix.theta_w]) * self.vehicle.driveline.wheel_radius_m

    def clutch_state(self, state: PlantState, clutch_position_pct: float) -> ClutchState:
        if state.key.clutch_locked:
            return ClutchState.LOCKED
        if clu.slip_torque_capacity_nm(self.vehicle.clutch, clutch_position_pct) <= 0.0:
            return ClutchState.OPEN
        return ClutchState.SLIPPING

    # ------------------------------------------------------------------ topology switches
    def _switch(self, state_x: Array, old: TopologyKey, new: TopologyKey) -> tuple[Array, float]:
        """Map the state to another topology conserving angular momentum.

        Returns the new state vector and the change of stored energy (J) the switch causes
        (merging nodes at different speeds, releasing a spring, reflected-inertia change).
        """
        if old == new:
            return state_x, 0.0
        to, tn = self._topos[old], self._topos[new]
        io, inew = self._idx[old], self._idx[new]
        dp = self.vehicle.driveline
        e_before = self._stored(state_x, to, io)
        # momentum of every physical node, with its inertia in the old topology
        phys_i_old = physical_inertias(dp, old.pair)
        phys_i_new = physical_inertias(dp, new.pair)
        x = np.zeros(inew.n + inew.s + 1)
        for k, members in enumerate(tn.members):
            mom = 0.0
            inertia = 0.0
            for name in members:
                mom += phys_i_old[name] * float(state_x[to.index(name)])
                inertia += phys_i_new[name]
            x[k] = mom / inertia
        for name, j in inew.spring.items():
            jo = io.spring.get(name)
            x[j] = float(state_x[jo]) if jo is not None else 0.0
        x[inew.theta_w] = state_x[io.theta_w]
        return x, self._stored(x, tn, inew) - e_before

    @staticmethod
    def _stored(x: Array, topo: Topology, ix: _Idx) -> float:
        k = np.array([s.stiffness_nm_rad for s in topo.springs])
        return float(
            0.5 * topo.inertia_kg_m2 @ x[: ix.n] ** 2 + 0.5 * k @ x[ix.n : ix.n + ix.s] ** 2
        )

    # ------------------------------------------------------------------ the step
    def step(self, state: PlantState, inputs: PlantInputs, dt_s: float | None = None) -> PlantState:
        """Advance the plant by one step (pure: ``state`` is not modified)."""
        dt = self.dt_s if dt_s is None else dt_s
        return _step(self, state, inputs, dt)


def _frozen(x: Array) -> Array:
    x.setflags(write=False)
    return x


from plant._step import _step  # noqa: E402  (the step kernel lives in its own module)
