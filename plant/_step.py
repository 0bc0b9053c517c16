"""The step kernel (pure Python, the reference): ``step(model, state, inputs, dt) -> state``.

All it needs besides the state and the inputs comes in explicitly as a
:class:`plant.tables.StepModel` (component parameters, per-topology tables, switch maps,
discretisations); nothing here knows :class:`plant.model.Plant`.

Order within one step of length ``dt``:

1. gearbox actuator at the step boundary: gear out (engaged gear no longer requested), or
   selection of the pair whose synchroniser is about to work;
2. held torques from the state at the step start: engine (with idle control), motor
   (envelope, battery limits, first-order response averaged over the step), road load
   (eq. 17) and brakes, synchroniser friction, gear-mesh losses and gearbox drag
   (:mod:`plant.losses`, from the mesh loads and speeds at the step start), clutch friction
   (eqs. 14-15) or the lock check (unlock when the torque the lock must carry exceeds the
   static capacity);
3. exact propagation; if the clutch slip or the synchroniser slip changes sign within the
   step, the event is located (to 1/64 step), the topology switched and the rest of the step
   propagated in the new topology (at most one event per step; a second one is handled at the
   next step, which bounds its timing error to one step);
4. battery, fuel and energy ledger.

Each quantity is computed once per step: the battery's open-circuit voltage and power limits
at the start SOC serve both the motor limit and the battery step; the clutch clamp load
serves both capacities (eqs. 14-15, the facing radius of eq. 16 is a constant of the model).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from plant import engine as eng
from plant import motor as mot
from plant import road
from plant.accessories import alternator_torque_nm
from plant.battery import BatteryState, battery_step_at, power_limits_at_w
from plant.losses import loss_torques_nm, mesh_speeds_rad_s
from plant.state import PlantInputs, PlantState, TopologyKey
from plant.tables import (
    EVENT_RESOLUTION,
    PHYS_C1,
    PHYS_C2,
    PHYS_D,
    PHYS_E,
    PHYS_G,
    PHYS_M,
    PHYS_W,
    SLIP_SAMPLES,
    StepModel,
    TopologyTable,
)

__all__ = ["WHEEL_STICTION_RAD_S", "Torques", "step", "switch", "torque_vector"]

Array = NDArray[np.float64]

#: Speed below which Coulomb-like road/brake resistance is regularised (rad/s at the wheel).
WHEEL_STICTION_RAD_S = 0.1

#: Held external torques (Nm): engine, motor, wheel, clutch (drum -> plate), sync on g, on d,
#: mesh loss (and gearbox drag) on g, mesh loss on d.
Torques = tuple[float, float, float, float, float, float, float, float]

#: fractions of the step at which the slip is sampled
_PTS = (0.0, *(j / SLIP_SAMPLES for j in range(1, SLIP_SAMPLES)), 1.0)

_LEDGER_KEYS = (
    "engine_work_j",
    "motor_work_j",
    "road_work_j",
    "clutch_dissipated_j",
    "sync_dissipated_j",
    "damper_dissipated_j",
    "mesh_loss_j",
    "event_energy_j",
)


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _clip1(v: float) -> float:
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


def torque_vector(nm: tuple[int, ...], n: int, tq: Torques) -> list[float]:
    """Node torque vector ``u`` (eq. 12's right-hand side) of the held torques ``tq``.

    The clutch torque acts on the plate (+) and the drum (-); a locked clutch carries none.
    """
    engine, motor, wheel, clutch, sync_g, sync_d, loss_g, loss_d = tq
    u = [0.0] * n
    if engine != 0.0:
        u[nm[PHYS_E]] += engine
    k = nm[PHYS_M]
    if motor != 0.0 and k >= 0:
        u[k] += motor
    if wheel != 0.0:
        u[nm[PHYS_W]] += wheel
    if clutch != 0.0:
        u[nm[PHYS_C1]] += -clutch
        u[nm[PHYS_C2]] += clutch
    if sync_g != 0.0:
        u[nm[PHYS_G]] += sync_g
    if sync_d != 0.0:
        u[nm[PHYS_D]] += sync_d
    if loss_g != 0.0:
        u[nm[PHYS_G]] += loss_g
    if loss_d != 0.0:
        u[nm[PHYS_D]] += loss_d
    return u


def switch(
    model: StepModel, x: Array, old: TopologyKey, new: TopologyKey, *, energy: bool
) -> tuple[Array, float]:
    """Map the state to another topology conserving angular momentum (a pair selection in
    neutral keeps the speeds: docs/model.md section 6).

    Returns the new state vector and (with ``energy``, else 0) the change of stored energy
    (J) the switch causes (merging nodes at different speeds, releasing a spring,
    reflected-inertia change).
    """
    if old == new:
        return x, 0.0
    sm = model.switches[(old, new)]
    out = np.zeros(sm.size)
    for k, (members, inertia) in enumerate(sm.nodes):
        mom = 0.0
        for i_old, j_old in members:
            mom += i_old * float(x[j_old])
        out[k] = mom / inertia
    for j, jo in sm.springs:
        out[j] = float(x[jo]) if jo >= 0 else 0.0
    out[sm.theta_w[0]] = x[sm.theta_w[1]]
    if not energy:
        return out, 0.0
    tabs = model.tables
    return out, tabs[new].stored_energy_j(out) - tabs[old].stored_energy_j(x)


def _lock_torque(h: list[float], z: list[float]) -> float:
    """Torque the locked clutch must carry, drum -> plate (Nm): ``h . [x; u]``."""
    return sum([a * b for a, b in zip(h, z)])


def _propagate(
    model: StepModel,
    tab: TopologyTable,
    xl: list[float],
    tq: Torques,
    dt: float,
    acc: dict[str, float] | None,
) -> Array:
    """Exact ZOH propagation over ``dt``; books work and dissipation into ``acc``."""
    disc = model.discretisations.get(tab.key, dt)
    z = np.array(xl + torque_vector(tab.node_of, tab.n_nodes, tq))
    if acc is not None:
        _book(disc.integral_matrix, disc.dissipation_matrix, tab.node_of, z, tq, acc)
    x1: Array = disc.step_matrix @ z
    return x1


def _book(
    integral: Array | None,
    dissipation: Array | None,
    nm: tuple[int, ...],
    z: Array,
    tq: Torques,
    acc: dict[str, float],
) -> None:
    """Exact work of the held torques and damper dissipation over one (sub-)step."""
    assert integral is not None and dissipation is not None
    xi = (integral @ z).tolist()

    def integ(phys: int) -> float:
        k = nm[phys]
        return float(xi[k]) if k >= 0 else 0.0

    engine, motor, wheel, clutch, sync_g, sync_d, loss_g, loss_d = tq
    acc["engine_work_j"] += engine * integ(PHYS_E)
    acc["motor_work_j"] += motor * integ(PHYS_M)
    acc["road_work_j"] += wheel * integ(PHYS_W)
    acc["clutch_dissipated_j"] += clutch * (integ(PHYS_C1) - integ(PHYS_C2))
    acc["sync_dissipated_j"] -= sync_g * integ(PHYS_G) + sync_d * integ(PHYS_D)
    acc["damper_dissipated_j"] += float(z @ dissipation @ z)
    if loss_g != 0.0 or loss_d != 0.0:
        acc["mesh_loss_j"] -= loss_g * integ(PHYS_G) + loss_d * integ(PHYS_D)


def step(model: StepModel, state: PlantState, inputs: PlantInputs, dt: float) -> PlantState:
    """Advance ``state`` by ``dt`` under ``inputs`` (pure: ``state`` is not modified)."""
    tables = model.tables
    key = state.key
    x = state.x
    energy = model.energy
    acc = dict.fromkeys(_LEDGER_KEYS, 0.0) if energy else None
    event_j = 0.0

    # 1. gearbox actuator at the step boundary
    req = int(inputs.gear_request)
    if not 0 <= req <= model.n_gears:
        raise ValueError(f"gear_request {req} outside 0..{model.n_gears}")
    if key.gear and req != key.gear:
        new = TopologyKey(key.clutch_locked, 0, key.gear)
        x, de = switch(model, x, key, new, energy=energy)
        event_j += de
        key = new
    if key.gear == 0 and req and req != key.pair:
        new = TopologyKey(key.clutch_locked, 0, req)
        x, de = switch(model, x, key, new, energy=energy)
        event_j += de
        key = new

    # 2. held torques
    tab = tables[key]
    nm = tab.node_of
    xl = x.tolist()
    w_e = xl[nm[PHYS_E]]
    w_w = xl[nm[PHYS_W]]
    w_m = xl[nm[PHYS_M]] if nm[PHYS_M] >= 0 else 0.0

    ep = model.engine
    if inputs.engine_on:
        idle_state, throttle = eng.idle_control(
            ep, state.idle, w_e, inputs.throttle_pct, dt, model.idle_feedforward_pct
        )
        t_comb = eng.engine_torque_nm(ep, w_e, throttle)  # friction fades to 0 at standstill
    else:  # stop-start: ignition and fuel off, friction only
        idle_state, throttle = eng.IdleState(), 0.0
        t_comb = -eng.friction_torque_nm(ep, w_e)
    t_e = t_comb + inputs.starter_torque_nm  # the starter cranks while restarting
    ap = model.accessories
    if ap.load_w > 0.0 and not model.motor_present:  # the alternator loads the crank
        t_e -= alternator_torque_nm(ap, False, w_e)

    bp = model.battery
    soc = state.battery.soc
    v_oc = bp.open_circuit_voltage(soc)
    p_dis, p_chg = power_limits_at_w(bp, soc, v_oc)
    p_aux = model.accessory_hv_w  # the DC/DC's share of the pack (mild hybrid)
    t_m = 0.0
    t_m_end = 0.0
    motor_limited = False
    if model.motor_present:
        mp = model.motor
        cmd = inputs.motor_torque_cmd_nm
        if not math.isfinite(cmd):
            cmd = 0.0
        lim = mot.torque_limit_nm(mp, w_m)
        if abs(cmd) > lim:
            cmd = math.copysign(lim, cmd)
            motor_limited = True
        p_cmd = mot.electrical_power_w(mp, w_m, cmd) if cmd != 0.0 else 0.0
        p_dis_m, p_chg_m = p_dis - p_aux, p_chg + p_aux  # the pack's limits less the DC/DC
        if p_cmd > p_dis_m > 0.0 or (p_cmd > 0.0 and p_dis_m <= 0.0):
            cmd *= max(p_dis_m, 0.0) / p_cmd
            motor_limited = True
        elif p_cmd < -p_chg_m < 0.0 or (p_cmd < 0.0 and p_chg_m <= 0.0):
            cmd *= max(p_chg_m, 0.0) / -p_cmd
            motor_limited = True
        t0 = state.motor_torque_nm
        tau = mp.time_constant_s
        a = math.exp(-dt / tau)
        t_m_end = cmd + (t0 - cmd) * a
        t_m = cmd + (t0 - cmd) * tau / dt * (1.0 - a)  # exact mean over the step

    grade_t, resist_t = road.road_load_components(model.road, w_w, inputs.grade_rad)
    brake_t = road.brake_torque_capacity_nm(model.road, inputs.brake_pct)
    t_w = -grade_t - (resist_t + brake_t) * _clip1(w_w / WHEEL_STICTION_RAD_S)

    syncing = key.gear == 0 and req != 0
    r_t = tab.ratio_inv
    t_sg = t_sd = 0.0
    slip_s0 = r_t * xl[nm[PHYS_G]] - xl[nm[PHYS_D]] if syncing else 0.0
    if syncing:
        cap_sync = model.synchroniser_capacity_nm
        sg = _sign(slip_s0)
        t_sg = -cap_sync * sg
        t_sd = cap_sync * sg / r_t
    t_lg = t_ld = 0.0
    if model.mesh_losses:
        w_mg, w_md = mesh_speeds_rad_s(
            key.gear, xl[nm[PHYS_G]], w_w, tab.ratio, model.final_drive_ratio
        )
        t_lg, t_ld = loss_torques_nm(tab.mesh_loss, model.gearbox_drag_torque_nm, xl, w_mg, w_md)

    cp = model.clutch
    clamp_n = cp.clamp_force_max_n * cp.release_characteristic(inputs.clutch_position_pct)
    cap_dyn = model.clutch_dynamic_factor * clamp_n * model.clutch_radius_m
    cap_st = model.clutch_static_factor * clamp_n * model.clutch_radius_m
    friction_sign = state.friction_sign
    t_c = 0.0
    t_lock = 0.0
    if key.clutch_locked:
        assert tab.lock_torque is not None
        u = torque_vector(nm, tab.n_nodes, (t_e, t_m, t_w, 0.0, t_sg, t_sd, t_lg, t_ld))
        t_lock = _lock_torque(tab.lock_torque, xl + u)
        if abs(t_lock) > cap_st:
            new = TopologyKey(False, key.gear, key.pair)
            x2, de = switch(model, x, key, new, energy=energy)
            event_j += de
            key, xl = new, x2.tolist()
            tab = tables[key]
            nm = tab.node_of
            friction_sign = _sign(t_lock)
    slip0 = 0.0
    if not key.clutch_locked:
        slip0 = xl[nm[PHYS_C1]] - xl[nm[PHYS_C2]]
        if slip0 != 0.0:
            friction_sign = _sign(slip0)
        t_c = cap_dyn * friction_sign + cp.slip_damping_nms_rad * slip0
    tq: Torques = (t_e, t_m, t_w, t_c, t_sg, t_sd, t_lg, t_ld)

    # 3. propagate, locating at most one event inside the step: the slip is sampled at
    #    1/8-step points too, so a crossing and return inside one step (the 400 Hz
    #    input-shaft ringing does that during synchronisation) is not missed
    discs = model.discretisations
    disc = discs.get(key, dt)
    z0 = xl + torque_vector(nm, tab.n_nodes, tq)
    z0a = np.array(z0)
    x1: Array = disc.step_matrix @ z0a
    bracket: tuple[float, float, float, float] | None = None
    kind = ""
    if not key.clutch_locked and cap_st > 0.0 and slip0 != 0.0:
        slip1 = float(x1[nm[PHYS_C1]] - x1[nm[PHYS_C2]])
        bracket = _bracket(discs.slip_rows(key, True, dt), False, z0a, slip0, slip1)
        kind = "clutch" if bracket else ""
    if syncing:
        slip_s1 = float(r_t * x1[nm[PHYS_G]] - x1[nm[PHYS_D]])
        b_s = _bracket(discs.slip_rows(key, False, dt), True, z0a, slip_s0, slip_s1)
        if b_s is not None and (bracket is None or b_s[0] <= bracket[0]):
            bracket, kind = b_s, "sync"
    if key.clutch_locked and bracket is None:
        # unlock inside the step: the torque the lock must carry outgrows the static capacity
        assert tab.lock_torque is not None
        t_end = _lock_torque(tab.lock_torque, x1.tolist() + z0[len(xl) :])
        if abs(t_end) > cap_st:
            bracket, kind = (0.0, 1.0, abs(t_lock) - cap_st, abs(t_end) - cap_st), "unlock"
    if bracket is not None:
        x1, key, friction_sign, de = _handle_event(
            model, kind, tab, xl, tq, dt, bracket, acc, cap_dyn, cap_st, friction_sign
        )
        event_j += de
    elif acc is not None:
        _book(disc.integral_matrix, disc.dissipation_matrix, nm, z0a, tq, acc)

    # 4. battery, fuel, ledger
    p_el = mot.electrical_power_w(model.motor, w_m, t_m) if t_m != 0.0 else 0.0
    p_el += p_aux
    soc1, volt, current, power, batt_limited = battery_step_at(
        bp, soc, v_oc, p_dis, p_chg, p_el, dt
    )
    fuel_rate = eng.fuel_rate_g_s(ep, w_e, t_comb, throttle) if inputs.engine_on else 0.0
    ledger = state.energy
    if acc is not None:
        acc["event_energy_j"] = event_j
        ledger = ledger.add(**acc)
    x1.setflags(write=False)
    return PlantState(
        state.time_s + dt,
        key,
        x1,
        t_m_end,
        BatteryState(soc1),
        idle_state,
        state.fuel_g + fuel_rate * dt,
        friction_sign,
        t_e,
        t_c,
        t_sd,
        throttle,
        power,
        volt,
        current,
        batt_limited,
        motor_limited,
        fuel_rate,
        ledger,
    )


def _crossing(s0: float, s1: float) -> float:
    """Fraction of the step where a linearly interpolated slip crosses zero."""
    if s0 == s1:
        return 0.0
    return min(1.0, max(0.0, s0 / (s0 - s1)))


def _bracket(
    rows: Array, sync: bool, z0: Array, s0: float, s1: float
) -> tuple[float, float, float, float] | None:
    """First interval ``(f_lo, f_hi, s_lo, s_hi)`` (fractions of the step) in which the slip
    reaches or crosses zero, from its values at the ends and at the 1/8-step points."""
    if sync and s0 == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    mids: list[float] = (rows @ z0).tolist()
    vals = [s0, *mids, s1]
    for a, b, sa, sb in zip(_PTS, _PTS[1:], vals, vals[1:]):
        if sa * sb < 0.0 or (sb == 0.0 and sa != 0.0):
            return (a, b, sa, sb)
    return None


def _quantise(alpha: float) -> int:
    return min(EVENT_RESOLUTION, max(0, round(alpha * EVENT_RESOLUTION)))


def _handle_event(
    model: StepModel,
    kind: str,
    tab: TopologyTable,
    xl: list[float],
    tq: Torques,
    dt: float,
    bracket: tuple[float, float, float, float],
    acc: dict[str, float] | None,
    cap_dyn: float,
    cap_st: float,
    friction_sign: float,
) -> tuple[Array, TopologyKey, float, float]:
    """Propagate to the event, switch topology, propagate the rest of the step.

    ``bracket`` is the sub-interval ``(f_lo, f_hi, s_lo, s_hi)`` holding the slip zero; the
    crossing is placed by a secant on the exact flow and quantised to 1/64 step.
    """
    res = EVENT_RESOLUTION
    tables = model.tables
    energy = model.energy
    key = tab.key
    nm = tab.node_of
    u0 = torque_vector(nm, tab.n_nodes, tq)

    def slip_of(xv: Array) -> float:
        if kind == "unlock":  # excess of the lock torque over the static capacity
            assert tab.lock_torque is not None
            return abs(_lock_torque(tab.lock_torque, xv.tolist() + u0)) - cap_st
        if kind == "clutch":
            return float(xv[nm[PHYS_C1]] - xv[nm[PHYS_C2]])
        return float(xv[nm[PHYS_G]] / tab.ratio - xv[nm[PHYS_D]])

    f_lo, f_hi, s_lo, s_hi = bracket
    k = _quantise(f_lo + (f_hi - f_lo) * _crossing(s_lo, s_hi))
    if 0 < k < res and f_hi > f_lo:  # one secant refinement on the exact flow
        sa = slip_of(_propagate(model, tab, xl, tq, dt * k / res, None))
        a = k / res
        if s_lo * sa > 0.0:
            frac = a + (f_hi - a) * _crossing(sa, s_hi)
        else:
            frac = f_lo + (a - f_lo) * _crossing(s_lo, sa)
        k = _quantise(frac)
    x_ev = _propagate(model, tab, xl, tq, dt * k / res, acc) if k > 0 else np.asarray(xl)
    event_j = 0.0
    engine, motor, wheel, clutch, sync_g, sync_d, loss_g, loss_d = tq
    new_clutch = 0.0
    if kind == "unlock":
        assert tab.lock_torque is not None
        t_lock = _lock_torque(tab.lock_torque, x_ev.tolist() + u0)
        slip_key = TopologyKey(False, key.gear, key.pair)
        x_ev, de = switch(model, x_ev, key, slip_key, energy=energy)
        key = slip_key
        event_j += de
        friction_sign = _sign(t_lock)
        new_clutch = cap_dyn * friction_sign
    elif kind == "clutch":
        lock_key = TopologyKey(True, key.gear, key.pair)
        x_lock, de = switch(model, x_ev, key, lock_key, energy=energy)
        lock_tab = tables[lock_key]
        assert lock_tab.lock_torque is not None
        u_lock = torque_vector(
            lock_tab.node_of,
            lock_tab.n_nodes,
            (engine, motor, wheel, 0.0, sync_g, sync_d, loss_g, loss_d),
        )
        t_lock = _lock_torque(lock_tab.lock_torque, x_lock.tolist() + u_lock)
        if abs(t_lock) <= cap_st:
            key, x_ev = lock_key, x_lock
            event_j += de
        else:  # keeps slipping the other way
            friction_sign = _sign(t_lock)
            new_clutch = abs(clutch) * friction_sign
    else:
        new_clutch = clutch
        sync_g = sync_d = 0.0
        gear_key = TopologyKey(key.clutch_locked, key.pair, key.pair)
        x_ev, de = switch(model, x_ev, key, gear_key, energy=energy)
        key = gear_key
        event_j += de
    if k < res:
        new_tq: Torques = (engine, motor, wheel, new_clutch, sync_g, sync_d, loss_g, loss_d)
        x_ev = _propagate(model, tables[key], x_ev.tolist(), new_tq, dt * (res - k) / res, acc)
    return np.array(x_ev, dtype=float), key, friction_sign, event_j
