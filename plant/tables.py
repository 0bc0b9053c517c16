"""The step kernel's inputs: per-topology tables, switch maps and the discretisations.

Everything the step needs beyond the state and the inputs is built here once per plant and
handed to the kernel explicitly (:class:`StepModel`): for every :class:`TopologyKey` a
:class:`TopologyTable` (state layout, where each physical node sits, the lock-torque row of
eq. 11, the gear ratio of the pair), the component parameters and the constants derived from
them (clutch factor of eqs. 14-16, idle feed-forward), the maps between topologies
(:class:`SwitchMap`: momentum-conserving, but for a pair selection in neutral, which keeps
the speeds), and the exact step matrices (:class:`Discretisations`, a
cache: a step of another length is discretised on first use).

The tables are generic over the assembled driveline: node and spring counts come from
:func:`plant.driveline.build_topology`, nothing here assumes a particular chain.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.accessories import AccessoryParams, hv_load_w
from plant.battery import BatteryParams
from plant.clutch import ClutchParams, active_radius_m
from plant.discrete import Discretisation, augmented_generator, continuous_matrices, discretise
from plant.driveline import NODE_NAMES, Topology, build_topology, physical_inertias
from plant.engine import EngineParams, idle_feedforward_pct
from plant.losses import MeshLossRows, mesh_loss_rows
from plant.motor import MotorParams
from plant.road import RoadParams
from plant.state import TopologyKey
from plant.vehicle import Vehicle

__all__ = [
    "EVENT_RESOLUTION",
    "PHYS_C1",
    "PHYS_C2",
    "PHYS_D",
    "PHYS_E",
    "PHYS_F",
    "PHYS_G",
    "PHYS_M",
    "PHYS_W",
    "SLIP_SAMPLES",
    "Discretisations",
    "SpringRow",
    "StepModel",
    "SwitchMap",
    "TopologyTable",
    "build_step_model",
    "topology_keys",
]

Array = NDArray[np.float64]

#: Sub-step resolution at which events are located inside a step.
EVENT_RESOLUTION = 64
#: Slip sample points inside a step (the slip is checked at every 1/8 step).
SLIP_SAMPLES = 8

#: Positions of the physical nodes of ``NODE_NAMES`` in :attr:`TopologyTable.node_of`.
#: (looked up by name, so physical nodes added to ``NODE_NAMES`` leave them valid)
PHYS_E, PHYS_F, PHYS_C1, PHYS_C2, PHYS_G, PHYS_D, PHYS_W, PHYS_M = (
    NODE_NAMES.index(name) for name in ("e", "F", "c1", "c2", "g", "d", "w", "m")
)


class SpringRow(NamedTuple):
    """One spring for the torque it transmits: ``-(k delta + c B_j omega)``."""

    state_index: int
    stiffness_nm_rad: float
    damping_nms_rad: float
    incidence: list[float]


@dataclass(frozen=True)
class TopologyTable:
    """Everything the step needs to know about one topology, built once.

    Attributes
    ----------
    key, topology:
        The configuration and its assembled driveline.
    n_nodes, n_springs, size:
        State layout ``x = [omega (n_nodes), delta (n_springs), theta_w]``, ``size`` long.
    theta_w:
        Index of the wheel angle.
    node_of:
        State index of each physical node of ``NODE_NAMES`` (``c1``/``c2`` share the merged
        node while locked), ``-1`` where absent (the motor of a conventional car).
    spring:
        State index of each spring's deflection, by spring name.
    spring_rows:
        The springs by name, for the torque they transmit.
    ratio:
        Reduction ratio ``i`` of the pair on the gearbox input; ``ratio_inv = 1 / ratio``.
    lock_torque:
        Row ``h`` with ``T_lock = h . [x; u]``, the torque drum -> plate the locked clutch
        carries (eq. 11); ``None`` while slipping.
    stiffness_nm_rad:
        Spring stiffnesses, in state order (stored energy).
    mesh_loss:
        The gearbox mesh's and the final drive's loads times ``1 - eta`` as rows over the
        state (:mod:`plant.losses`; empty rows when the efficiencies are 1).
    """

    key: TopologyKey
    topology: Topology
    n_nodes: int
    n_springs: int
    size: int
    theta_w: int
    node_of: tuple[int, ...]
    spring: Mapping[str, int]
    spring_rows: Mapping[str, SpringRow]
    ratio: float
    ratio_inv: float
    lock_torque: list[float] | None
    stiffness_nm_rad: Array
    mesh_loss: MeshLossRows = MeshLossRows((), ())

    def stored_energy_j(self, x: Array) -> float:
        """Kinetic plus spring energy (J) of state vector ``x`` of this topology."""
        n, s = self.n_nodes, self.n_springs
        return float(
            0.5 * self.topology.inertia_kg_m2 @ x[:n] ** 2
            + 0.5 * self.stiffness_nm_rad @ x[n : n + s] ** 2
        )


@dataclass(frozen=True)
class SwitchMap:
    """State map from one topology to another, conserving angular momentum (a pair
    selection in neutral keeps the speeds: docs/model.md section 6).

    Attributes
    ----------
    size:
        Length of the new state vector.
    nodes:
        For each new node: the ``(old inertia, old state index)`` of its physical members and
        the sum of their new inertias; its speed is the momentum-weighted mean.
    springs:
        ``(new index, old index)`` of every spring deflection carried over by name; ``-1``
        for a spring that is new (it starts relaxed).
    theta_w:
        ``(new index, old index)`` of the wheel angle.
    """

    size: int
    nodes: tuple[tuple[tuple[tuple[float, int], ...], float], ...]
    springs: tuple[tuple[int, int], ...]
    theta_w: tuple[int, int]


def topology_keys(n_gears: int) -> list[TopologyKey]:
    """Every configuration: clutch locked or not, each pair engaged or selected in neutral."""
    return [
        TopologyKey(locked, gear, pair)
        for locked in (True, False)
        for pair in range(1, n_gears + 1)
        for gear in (0, pair)
    ]


def _lock_torque_row(topo: Topology, drum_inertia_kg_m2: float) -> Array:
    """Row vector ``h`` with ``T_lock = h @ [x; u]``: torque drum -> plate while locked.

    The merged node accelerates at ``a_c``; the drum alone is driven by the clutch damper
    spring, so the lock carries ``T_lock = T_spring_on_drum - I_c1 a_c``.
    """
    a, bu, _ = continuous_matrices(topo)
    c = topo.index("c1")
    acc = np.concatenate([a[c], bu[c]])
    j = next(j for j, s in enumerate(topo.springs) if s.name == "clutch_spring")
    sp = topo.springs[j]
    spring_on_drum = np.zeros_like(acc)
    # torque on node b of a spring is -(k delta + c delta'), delta' = omega_b - omega_a
    spring_on_drum[topo.n_nodes + j] = -sp.stiffness_nm_rad
    spring_on_drum[c] += -sp.damping_nms_rad
    spring_on_drum[topo.index("F")] += sp.damping_nms_rad
    row: Array = spring_on_drum - drum_inertia_kg_m2 * acc
    return row


def _table(topo: Topology, key: TopologyKey, vehicle: Vehicle) -> TopologyTable:
    dp = vehicle.driveline

    def idx(name: str) -> int:
        try:
            return topo.index(name)
        except KeyError:
            return -1

    n, s = topo.n_nodes, topo.n_springs
    lock = None
    if topo.clutch_locked:
        lock = _lock_torque_row(topo, dp.clutch_drum_inertia_kg_m2).tolist()
    rows = {
        sp.name: SpringRow(
            n + j, sp.stiffness_nm_rad, sp.damping_nms_rad, topo.incidence[j].tolist()
        )
        for j, sp in enumerate(topo.springs)
    }
    ratio = dp.ratio(key.pair)
    mesh = mesh_loss_rows(
        rows.get("output_shaft"),
        rows["drive_shaft"],
        1.0 / ratio,
        1.0 / dp.final_drive_ratio,
        dp.gear_efficiency(key.pair),
        dp.final_drive_efficiency,
    )
    return TopologyTable(
        key=key,
        topology=topo,
        n_nodes=n,
        n_springs=s,
        size=n + s + 1,
        theta_w=n + s,
        node_of=tuple(idx(name) for name in NODE_NAMES),
        spring={sp.name: n + j for j, sp in enumerate(topo.springs)},
        spring_rows=rows,
        ratio=ratio,
        ratio_inv=1.0 / ratio,
        lock_torque=lock,
        stiffness_nm_rad=np.array([sp.stiffness_nm_rad for sp in topo.springs]),
        mesh_loss=mesh,
    )


def _switch_map(vehicle: Vehicle, old: TopologyTable, new: TopologyTable) -> SwitchMap:
    dp = vehicle.driveline
    phys_i_old = physical_inertias(dp, old.key.pair)
    phys_i_new = physical_inertias(dp, new.key.pair)
    if old.key.pair != new.key.pair and old.key.gear == 0 and new.key.gear == 0:
        # Pair selection in neutral keeps the node speeds (docs/model.md section 6): in the
        # gearbox every loose gear stays in mesh, so moving the sleeve changes no inertia;
        # only the model reflects the selected pair's output gear alone onto ``g``.
        # Conserving momentum there made ``g`` jump by I_old / I_new (x2.6 for 5 -> 2) and
        # the synchroniser "lock" on the ringing that followed within 1-2 ms, engaging the
        # gear with the clutch plate 100-140 rad/s off (an impact through the output shaft).
        # (Maps from a gear engaged straight to another pair are built too but never used:
        # the step goes gear out, then pair selection, two switches.)
        phys_i_old = dict(phys_i_old, g=phys_i_new["g"])
    nodes = []
    for members in new.topology.members:
        inertia = 0.0
        for name in members:
            inertia += phys_i_new[name]
        pairs = tuple((phys_i_old[name], old.topology.index(name)) for name in members)
        nodes.append((pairs, inertia))
    springs = tuple((j, old.spring.get(name, -1)) for name, j in new.spring.items())
    return SwitchMap(new.size, tuple(nodes), springs, (new.theta_w, old.theta_w))


class Discretisations:
    """Exact ZOH step matrices per topology and step length, computed on first use.

    Sub-steps of an event (whole 1/64ths of the base step) are powers of the 1/64-step flow
    when the energy ledger is off (exact, about 10 us each); everything else, and every
    matrix when the ledger is on (it needs the integrals), comes from
    :func:`plant.discrete.discretise`.
    """

    def __init__(
        self, tables: Mapping[TopologyKey, TopologyTable], dt_s: float, *, energy: bool
    ) -> None:
        self._tables = tables
        self.dt_s = dt_s
        self.energy = energy
        self._disc: dict[tuple[TopologyKey, float], Discretisation] = {}
        self._frac_base: dict[TopologyKey, Array] = {}
        self._slip_rows: dict[tuple[TopologyKey, bool, float], Array] = {}

    def get(self, key: TopologyKey, dt_s: float) -> Discretisation:
        """The discretisation of topology ``key`` over ``dt_s``."""
        ck = (key, dt_s)
        d = self._disc.get(ck)
        if d is None:
            d = self._disc[ck] = self._make(key, dt_s)
        return d

    def _make(self, key: TopologyKey, dt_s: float) -> Discretisation:
        base_dt = self.dt_s
        topo = self._tables[key].topology
        k = round(dt_s / base_dt * EVENT_RESOLUTION)
        if (
            not self.energy
            and 0 < k < EVENT_RESOLUTION
            and abs(k * base_dt / EVENT_RESOLUTION - dt_s) < 1e-15
        ):
            # sub-steps of an event: powers of the 1/64-step flow (exact, ~10 us)
            base = self._frac_base.get(key)
            if base is None:
                f = augmented_generator(topo)
                base = self._frac_base[key] = scipy.linalg.expm(f * (base_dt / EVENT_RESOLUTION))
            phi = np.linalg.matrix_power(base, k)
            n_x = phi.shape[0] - topo.n_nodes
            return Discretisation(topo, dt_s, np.ascontiguousarray(phi[:n_x]), None, None)
        return discretise(topo, dt_s, with_energy=self.energy)

    def prepare(self) -> None:
        """Compute now the slip rows every base step can need (:meth:`slip_rows`).

        The reference step asks for the clutch's rows in each topology with the clutch
        released and for the synchroniser's in each with a pair selected in neutral; left to
        first use, they are built the first time the car shifts into each gear: seven
        discretisations (matrix exponentials) inside one step, a 3.3 ms tick on the README
        machine (``benchmarks/first_shift_stall.py``) and several hundred ms under the
        SocketCAN tier's CPU emulation. The values are the same either way (the same calls,
        only earlier). Event sub-steps (``k/64`` of a step) stay on first use: up to three
        per new event (a probe, the part before the event, the rest).
        """
        dt = self.dt_s
        for key in self._tables:
            if not key.clutch_locked:
                self.slip_rows(key, True, dt)
            if key.gear == 0:
                self.slip_rows(key, False, dt)

    def slip_rows(self, key: TopologyKey, clutch: bool, dt_s: float) -> Array:
        """Rows giving the clutch (or synchroniser) slip at the 1/8-step points of a step of
        ``dt_s``: ``slips = rows @ [x0; u]``."""
        ck = (key, clutch, dt_s)
        rows = self._slip_rows.get(ck)
        if rows is None:
            tab = self._tables[key]
            nm = tab.node_of
            sel = np.zeros(self.get(key, dt_s).step_matrix.shape[0])
            if clutch:
                sel[nm[PHYS_C1]], sel[nm[PHYS_C2]] = 1.0, -1.0
            else:
                sel[nm[PHYS_G]], sel[nm[PHYS_D]] = tab.ratio_inv, -1.0
            step = EVENT_RESOLUTION // SLIP_SAMPLES
            rows = np.array(
                [
                    sel @ self.get(key, dt_s * (j * step) / EVENT_RESOLUTION).step_matrix
                    for j in range(1, SLIP_SAMPLES)
                ]
            )
            self._slip_rows[ck] = rows
        return rows


@dataclass(frozen=True)
class StepModel:
    """The explicit inputs of the step kernel besides state, inputs and step length.

    Component parameters as loaded, the constants the step derives from them (computed
    once here), the per-topology tables and their discretisations.

    Attributes
    ----------
    clutch_dynamic_factor, clutch_static_factor:
        ``n mu`` and ``n mu_static`` of eqs. 14-15.
    clutch_radius_m:
        Active radius ``R_a`` of eq. 16.
    idle_feedforward_pct:
        Throttle holding the unloaded engine at idle (:func:`plant.engine.idle_feedforward_pct`).
    accessories, accessory_hv_w:
        The 12 V load (:mod:`plant.accessories`) and what it takes from the traction pack
        (:func:`plant.accessories.hv_load_w`; 0 on the conventional car).
    energy:
        Keep the exact energy ledger.
    mesh_losses, gearbox_drag_torque_nm, final_drive_ratio:
        Any load-dependent driveline loss on (:mod:`plant.losses`; the rows are in the
        tables), the constant gearbox drag, the final drive's ratio (the losses' speeds).
    """

    engine: EngineParams
    motor: MotorParams
    battery: BatteryParams
    clutch: ClutchParams
    road: RoadParams
    motor_present: bool
    n_gears: int
    synchroniser_capacity_nm: float
    clutch_dynamic_factor: float
    clutch_static_factor: float
    clutch_radius_m: float
    idle_feedforward_pct: float
    dt_s: float
    energy: bool
    tables: Mapping[TopologyKey, TopologyTable]
    switches: Mapping[tuple[TopologyKey, TopologyKey], SwitchMap]
    discretisations: Discretisations
    accessories: AccessoryParams = AccessoryParams()
    accessory_hv_w: float = 0.0
    mesh_losses: bool = False
    gearbox_drag_torque_nm: float = 0.0
    final_drive_ratio: float = 1.0


#: How many step models :func:`build_step_model` keeps (the most recently used ones).
STEP_MODEL_CACHE_SIZE = 16


def build_step_model(vehicle: Vehicle, dt_s: float, *, energy: bool) -> StepModel:
    """Assemble every topology of ``vehicle`` and precompute the kernel's tables.

    The base step and (without the ledger) the half-step sub-step of every topology are
    discretised here, so no ``expm`` runs inside a typical step.

    Plants of the same vehicle, step length and ledger share one model (the last
    :data:`STEP_MODEL_CACHE_SIZE` kept): everything in it is a pure function of those three
    and only read by the step; its :class:`Discretisations` is a cache of pure results too.
    A plant's construction is then its state's, not some 300 matrix exponentials (about a
    second each time, most of a short closed-loop run). The key is the vehicle's value *and*
    its ``repr`` (``0.0 == -0.0`` but the two are kept apart) and ``repr(dt_s)``; a vehicle
    that does not hash is built every time.
    """
    key = (vehicle, repr(vehicle), dt_s, repr(dt_s), bool(energy))
    try:
        hash(key)
    except TypeError:  # unhashable: not shared
        return _build_step_model(vehicle, dt_s, energy=energy)
    return _shared_step_model(*key)


@functools.lru_cache(maxsize=STEP_MODEL_CACHE_SIZE)
def _shared_step_model(
    vehicle: Vehicle, vehicle_repr: str, dt_s: float, dt_repr: str, energy: bool
) -> StepModel:
    del vehicle_repr, dt_repr  # part of the cache key only
    return _build_step_model(vehicle, dt_s, energy=energy)


def _build_step_model(vehicle: Vehicle, dt_s: float, *, energy: bool) -> StepModel:
    dp = vehicle.driveline
    tables: dict[TopologyKey, TopologyTable] = {}
    for key in topology_keys(dp.n_gears):
        topo = build_topology(dp, clutch_locked=key.clutch_locked, gear=key.gear, pair=key.pair)
        tables[key] = _table(topo, key, vehicle)
    switches = {
        (a, b): _switch_map(vehicle, tables[a], tables[b]) for a in tables for b in tables if a != b
    }
    disc = Discretisations(tables, dt_s, energy=energy)
    for key in tables:
        disc.get(key, dt_s)
        if not energy:  # event sub-steps: precompute so no expm runs inside the loop
            disc.get(key, dt_s * (EVENT_RESOLUTION // 2) / EVENT_RESOLUTION)
    cl = vehicle.clutch
    return StepModel(
        engine=vehicle.engine,
        motor=vehicle.motor,
        battery=vehicle.battery,
        clutch=cl,
        road=vehicle.road,
        motor_present=dp.motor_present,
        n_gears=dp.n_gears,
        synchroniser_capacity_nm=vehicle.gearbox.synchroniser_capacity_nm,
        clutch_dynamic_factor=cl.friction_faces * cl.friction_coefficient_dynamic,
        clutch_static_factor=cl.friction_faces * cl.friction_coefficient_static,
        clutch_radius_m=active_radius_m(cl),
        idle_feedforward_pct=idle_feedforward_pct(vehicle.engine),
        accessories=vehicle.accessories,
        accessory_hv_w=hv_load_w(vehicle.accessories, dp.motor_present),
        mesh_losses=dp.mesh_losses,
        gearbox_drag_torque_nm=dp.gearbox_drag_torque_nm,
        final_drive_ratio=dp.final_drive_ratio,
        dt_s=dt_s,
        energy=energy,
        tables=tables,
        switches=switches,
        discretisations=disc,
    )
