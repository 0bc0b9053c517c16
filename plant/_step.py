"""The step kernel of :class:`plant.model.Plant` (kept apart so the model stays readable).

Order within one step of length ``dt``:

1. gearbox actuator at the step boundary: gear out (engaged gear no longer requested), or
   selection of the pair whose synchroniser is about to work;
2. held torques from the state at the step start: engine (with idle control), motor
   (envelope, battery limits, first-order response averaged over the step), road load
   (eq. 17) and brakes, synchroniser friction, clutch friction (eqs. 14-15) or the lock check
   (unlock when the torque the lock must carry exceeds the static capacity);
3. exact propagation; if the clutch slip or the synchroniser slip changes sign within the
   step, the event is located (to 1/64 step), the topology switched and the rest of the step
   propagated in the new topology (at most one event per step; a second one is handled at the
   next step, which bounds its timing error to one step);
4. battery, fuel and energy ledger.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from plant import battery as bat
from plant import clutch as clu
from plant import engine as eng
from plant import motor as mot
from plant import road

if TYPE_CHECKING:
    from plant.discrete import Discretisation
    from plant.model import Plant, PlantInputs, PlantState, TopologyKey

_PHYS = ("e", "F", "c1", "c2", "g", "d", "w", "m")
_E, _C1, _C2, _G, _D, _W, _M = 0, 2, 3, 4, 5, 6, 7


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _clip1(v: float) -> float:
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


class _Torques:
    """External torques on the physical nodes, held over a (sub-)step."""

    __slots__ = ("clutch", "engine", "motor", "sync_d", "sync_g", "t", "wheel")

    def __init__(self) -> None:
        self.engine = self.motor = self.wheel = 0.0
        self.clutch = 0.0  # drum -> plate friction torque (on plate +, on drum -)
        self.sync_g = self.sync_d = 0.0

    def vector(self, node_of: list[int], n: int) -> list[float]:
        u = [0.0] * n
        for phys, t in (
            (_E, self.engine),
            (_M, self.motor),
            (_W, self.wheel),
            (_C1, -self.clutch),
            (_C2, self.clutch),
            (_G, self.sync_g),
            (_D, self.sync_d),
        ):
            k = node_of[phys]
            if t != 0.0 and k >= 0:
                u[k] += t
        return u


def _node_map(plant: Plant, key: TopologyKey) -> list[int]:
    topo = plant.topology(key)
    out = []
    for name in _PHYS:
        try:
            out.append(topo.index(name))
        except KeyError:
            out.append(-1)
    return out


def _propagate(
    plant: Plant,
    key: TopologyKey,
    xl: list[float],
    tq: _Torques,
    dt: float,
    acc: dict[str, float] | None,
) -> np.ndarray:
    """Exact ZOH propagation over ``dt``; books work and dissipation into ``acc``."""
    disc = plant._discretisation(key, dt)
    nm = plant._node_maps[key]
    z = np.array(xl + tq.vector(nm, plant._idx[key].n))
    if acc is not None:
        _book(disc, nm, z, tq, acc)
    return disc.step_matrix @ z


def _book(
    disc: Discretisation, nm: list[int], z: np.ndarray, tq: _Torques, acc: dict[str, float]
) -> None:
    """Exact work of the held torques and damper dissipation over one (sub-)step."""
    assert disc.integral_matrix is not None
    xi = (disc.integral_matrix @ z).tolist()

    def integ(phys: int) -> float:
        k = nm[phys]
        return xi[k] if k >= 0 else 0.0

    acc["engine_work_j"] += tq.engine * integ(_E)
    acc["motor_work_j"] += tq.motor * integ(_M)
    acc["road_work_j"] += tq.wheel * integ(_W)
    acc["clutch_dissipated_j"] += tq.clutch * (integ(_C1) - integ(_C2))
    acc["sync_dissipated_j"] -= tq.sync_g * integ(_G) + tq.sync_d * integ(_D)
    assert disc.dissipation_matrix is not None
    acc["damper_dissipated_j"] += float(z @ disc.dissipation_matrix @ z)


def _lock_torque(plant: Plant, key: TopologyKey, xl: list[float], tq: _Torques) -> float:
    """Torque the locked clutch must carry, drum -> plate (Nm)."""
    ix = plant._idx[key]
    h = ix.lock_torque_list
    assert h is not None
    z = xl + tq.vector(plant._node_maps[key], ix.n)
    return sum([a * b for a, b in zip(h, z)])


def _step(plant: Plant, state: PlantState, inputs: PlantInputs, dt: float) -> PlantState:
    from plant.model import PlantState as _State
    from plant.model import TopologyKey as _Key

    v = plant.vehicle
    dp = v.driveline
    key = state.key
    x = state.x
    acc: dict[str, float] | None = None
    if plant.energy:
        acc = dict.fromkeys(
            (
                "engine_work_j",
                "motor_work_j",
                "road_work_j",
                "clutch_dissipated_j",
                "sync_dissipated_j",
                "damper_dissipated_j",
                "event_energy_j",
            ),
            0.0,
        )
    event_j = 0.0

    # 1. gearbox actuator at the step boundary
    req = int(inputs.gear_request)
    if not 0 <= req <= dp.n_gears:
        raise ValueError(f"gear_request {req} outside 0..{dp.n_gears}")
    if key.gear and req != key.gear:
        new = _Key(key.clutch_locked, 0, key.gear)
        x, de = plant._switch(x, key, new)
        event_j += de
        key = new
    if key.gear == 0 and req and req != key.pair:
        new = _Key(key.clutch_locked, 0, req)
        x, de = plant._switch(x, key, new)
        event_j += de
        key = new

    # 2. held torques
    nm = plant._node_maps[key]
    xl = x.tolist()
    w_e = xl[nm[_E]]
    w_w = xl[nm[_W]]
    w_m = xl[nm[_M]] if nm[_M] >= 0 else 0.0
    tq = _Torques()

    if inputs.engine_on:
        idle_state, throttle = eng.idle_control(v.engine, state.idle, w_e, inputs.throttle_pct, dt)
        t_e = eng.engine_torque_nm(v.engine, w_e, throttle)  # friction fades to 0 at standstill
    else:  # stop-start: ignition and fuel off, friction only
        idle_state, throttle = eng.IdleState(), 0.0
        t_e = -eng.friction_torque_nm(v.engine, w_e)
    tq.engine = t_e + inputs.starter_torque_nm

    soc = state.battery.soc
    t_m_end = 0.0
    motor_limited = False
    if dp.motor_present:
        cmd = inputs.motor_torque_cmd_nm
        if not math.isfinite(cmd):
            cmd = 0.0
        lim = mot.torque_limit_nm(v.motor, w_m)
        if abs(cmd) > lim:
            cmd = math.copysign(lim, cmd)
            motor_limited = True
        p_dis, p_chg = bat.power_limits_w(v.battery, soc)
        p_cmd = mot.electrical_power_w(v.motor, w_m, cmd) if cmd != 0.0 else 0.0
        if p_cmd > p_dis > 0.0 or (p_cmd > 0.0 and p_dis <= 0.0):
            cmd *= max(p_dis, 0.0) / p_cmd
            motor_limited = True
        elif p_cmd < -p_chg < 0.0 or (p_cmd < 0.0 and p_chg <= 0.0):
            cmd *= max(p_chg, 0.0) / -p_cmd
            motor_limited = True
        t0 = state.motor_torque_nm
        tau = v.motor.time_constant_s
        a = math.exp(-dt / tau)
        t_m_end = cmd + (t0 - cmd) * a
        tq.motor = cmd + (t0 - cmd) * tau / dt * (1.0 - a)  # exact mean over the step

    grade_t, resist_t = road.road_load_components(v.road, w_w, inputs.grade_rad)
    brake_t = road.brake_torque_capacity_nm(v.road, inputs.brake_pct)
    tq.wheel = -grade_t - (resist_t + brake_t) * _clip1(w_w / 0.1)

    syncing = key.gear == 0 and req != 0
    r_t = 1.0 / dp.ratio(key.pair)
    cap_sync = v.gearbox.synchroniser_capacity_nm
    slip_s0 = r_t * xl[nm[_G]] - xl[nm[_D]] if syncing else 0.0
    if syncing:
        sg = _sign(slip_s0)
        tq.sync_g = -cap_sync * sg
        tq.sync_d = cap_sync * sg / r_t

    pos = inputs.clutch_position_pct
    cap_dyn = clu.slip_torque_capacity_nm(v.clutch, pos)
    cap_st = clu.static_torque_capacity_nm(v.clutch, pos)
    friction_sign = state.friction_sign
    t_lock = 0.0
    if key.clutch_locked:
        t_lock = _lock_torque(plant, key, xl, tq)
        if abs(t_lock) > cap_st:
            new = _Key(False, key.gear, key.pair)
            x2, de = plant._switch(np.asarray(xl), key, new)
            event_j += de
            key, xl, nm = new, x2.tolist(), plant._node_maps[new]
            friction_sign = _sign(t_lock)
    slip0 = 0.0
    if not key.clutch_locked:
        slip0 = xl[nm[_C1]] - xl[nm[_C2]]
        if slip0 != 0.0:
            friction_sign = _sign(slip0)
        tq.clutch = cap_dyn * friction_sign + v.clutch.slip_damping_nms_rad * slip0

    # 3. propagate, locating at most one event inside the step: the slip is sampled at
    #    1/8-step points too, so a crossing and return inside one step (the 400 Hz
    #    input-shaft ringing does that during synchronisation) is not missed
    x1 = _propagate(plant, key, xl, tq, dt, None)
    bracket: tuple[float, float, float, float] | None = None
    kind = ""
    z0: list[float] | None = None
    if not key.clutch_locked and cap_st > 0.0 and slip0 != 0.0:
        slip1 = float(x1[nm[_C1]] - x1[nm[_C2]])
        z0 = xl + tq.vector(nm, plant._idx[key].n)
        bracket = _bracket(plant, key, "clutch", z0, dt, slip0, slip1)
        kind = "clutch" if bracket else ""
    if syncing:
        slip_s1 = float(r_t * x1[nm[_G]] - x1[nm[_D]])
        z0 = z0 or xl + tq.vector(nm, plant._idx[key].n)
        b_s = _bracket(plant, key, "sync", z0, dt, slip_s0, slip_s1)
        if b_s is not None and (bracket is None or b_s[0] <= bracket[0]):
            bracket, kind = b_s, "sync"
    if key.clutch_locked and bracket is None:
        # unlock inside the step: the torque the lock must carry outgrows the static capacity
        z0 = z0 or xl + tq.vector(nm, plant._idx[key].n)
        h = plant._idx[key].lock_torque_list
        assert h is not None
        t_end = sum([a * b for a, b in zip(h, x1.tolist() + z0[len(xl) :])])
        if abs(t_end) > cap_st:
            bracket, kind = (0.0, 1.0, abs(t_lock) - cap_st, abs(t_end) - cap_st), "unlock"
    if bracket is not None:
        x1, key, friction_sign, de = _handle_event(
            plant, kind, key, xl, tq, dt, bracket, acc, (cap_dyn, cap_st), friction_sign
        )
        event_j += de
    elif acc is not None:
        disc = plant._discretisation(key, dt)
        _book(disc, nm, np.array(xl + tq.vector(nm, plant._idx[key].n)), tq, acc)

    # 4. battery, fuel, ledger
    p_el = mot.electrical_power_w(v.motor, w_m, tq.motor) if tq.motor != 0.0 else 0.0
    batt, reading = bat.battery_step(v.battery, state.battery, p_el, dt)
    fuel_rate = eng.fuel_rate_g_s(v.engine, w_e, t_e, throttle) if inputs.engine_on else 0.0
    energy = state.energy
    if acc is not None:
        acc["event_energy_j"] = event_j
        energy = energy.add(**acc)
    x1.setflags(write=False)
    return _State(
        time_s=state.time_s + dt,
        key=key,
        x=x1,
        motor_torque_nm=t_m_end,
        battery=batt,
        idle=idle_state,
        fuel_g=state.fuel_g + fuel_rate * dt,
        friction_sign=friction_sign,
        engine_torque_nm=t_e,
        clutch_torque_nm=tq.clutch,
        sync_torque_nm=tq.sync_d,
        throttle_pct=throttle,
        battery_power_w=reading.power_w,
        battery_voltage_v=reading.voltage_v,
        battery_current_a=reading.current_a,
        battery_limited=reading.limited,
        motor_limited=motor_limited,
        fuel_rate_g_s=fuel_rate,
        energy=energy,
    )


def _crossing(s0: float, s1: float) -> float:
    """Fraction of the step where a linearly interpolated slip crosses zero."""
    if s0 == s1:
        return 0.0
    return min(1.0, max(0.0, s0 / (s0 - s1)))


#: slip sample points inside a step (fractions of the step, in 1/EVENT_RESOLUTION units)
_SAMPLES = 8


def _slip_rows(plant: Plant, key: TopologyKey, kind: str, dt: float) -> np.ndarray:
    """Rows giving the slip at the 1/8-step points: ``slips = rows @ [x0; u]``."""
    from plant.model import EVENT_RESOLUTION

    cache = plant.__dict__.setdefault("_slip_row_cache", {})
    ck = (key, kind, dt)
    rows = cache.get(ck)
    if rows is None:
        nm = plant._node_maps[key]
        sel = np.zeros(plant._discretisation(key, dt).step_matrix.shape[0])
        if kind == "clutch":
            sel[nm[_C1]], sel[nm[_C2]] = 1.0, -1.0
        else:
            sel[nm[_G]], sel[nm[_D]] = 1.0 / plant.vehicle.driveline.ratio(key.pair), -1.0
        step = EVENT_RESOLUTION // _SAMPLES
        rows = np.array(
            [
                sel @ plant._discretisation(key, dt * (j * step) / EVENT_RESOLUTION).step_matrix
                for j in range(1, _SAMPLES)
            ]
        )
        cache[ck] = rows
    return rows


def _bracket(
    plant: Plant, key: TopologyKey, kind: str, z0: list[float], dt: float, s0: float, s1: float
) -> tuple[float, float, float, float] | None:
    """First interval ``(f_lo, f_hi, s_lo, s_hi)`` (fractions of the step) in which the slip
    reaches or crosses zero, from its values at the ends and at the 1/8-step points."""
    if kind == "sync" and s0 == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    mids = (_slip_rows(plant, key, kind, dt) @ np.array(z0)).tolist()
    pts = [0.0] + [j / _SAMPLES for j in range(1, _SAMPLES)] + [1.0]
    vals = [s0] + mids + [s1]
    for a, b, sa, sb in zip(pts, pts[1:], vals, vals[1:]):
        if sa * sb < 0.0 or (sb == 0.0 and sa != 0.0):
            return (a, b, sa, sb)
    return None


def _quantise(alpha: float) -> int:
    from plant.model import EVENT_RESOLUTION

    return min(EVENT_RESOLUTION, max(0, round(alpha * EVENT_RESOLUTION)))


def _handle_event(
    plant: Plant,
    kind: str,
    key: TopologyKey,
    xl: list[float],
    tq: _Torques,
    dt: float,
    bracket: tuple[float, float, float, float],
    acc: dict[str, float] | None,
    caps: tuple[float, float],
    friction_sign: float,
) -> tuple[np.ndarray, TopologyKey, float, float]:
    """Propagate to the event, switch topology, propagate the rest of the step.

    ``bracket`` is the sub-interval ``(f_lo, f_hi, s_lo, s_hi)`` holding the slip zero; the
    crossing is placed by a secant on the exact flow and quantised to 1/64 step.
    """
    from plant.model import EVENT_RESOLUTION
    from plant.model import TopologyKey as _Key

    res = EVENT_RESOLUTION
    nm = plant._node_maps[key]
    dp = plant.vehicle.driveline
    cap_dyn, cap_st = caps

    def slip_of(xv: np.ndarray) -> float:
        if kind == "unlock":  # excess of the lock torque over the static capacity
            return abs(_lock_torque(plant, key, xv.tolist(), tq)) - cap_st
        if kind == "clutch":
            return float(xv[nm[_C1]] - xv[nm[_C2]])
        return float(xv[nm[_G]] / dp.ratio(key.pair) - xv[nm[_D]])

    f_lo, f_hi, s_lo, s_hi = bracket
    k = _quantise(f_lo + (f_hi - f_lo) * _crossing(s_lo, s_hi))
    if 0 < k < res and f_hi > f_lo:  # one secant refinement on the exact flow
        sa = slip_of(_propagate(plant, key, xl, tq, dt * k / res, None))
        a = k / res
        if s_lo * sa > 0.0:
            frac = a + (f_hi - a) * _crossing(sa, s_hi)
        else:
            frac = f_lo + (a - f_lo) * _crossing(s_lo, sa)
        k = _quantise(frac)
    x_ev = _propagate(plant, key, xl, tq, dt * k / res, acc) if k > 0 else np.asarray(xl)
    event_j = 0.0
    new_tq = _Torques()
    new_tq.engine, new_tq.motor, new_tq.wheel = tq.engine, tq.motor, tq.wheel
    new_tq.sync_g, new_tq.sync_d = tq.sync_g, tq.sync_d
    if kind == "unlock":
        t_lock = _lock_torque(plant, key, x_ev.tolist(), tq)
        slip_key = _Key(False, key.gear, key.pair)
        x_ev, de = plant._switch(x_ev, key, slip_key)
        key = slip_key
        event_j += de
        friction_sign = _sign(t_lock)
        new_tq.clutch = cap_dyn * friction_sign
    elif kind == "clutch":
        lock_key = _Key(True, key.gear, key.pair)
        x_lock, de = plant._switch(x_ev, key, lock_key)
        t_lock = _lock_torque(plant, lock_key, x_lock.tolist(), new_tq)
        if abs(t_lock) <= cap_st:
            key, x_ev = lock_key, x_lock
            event_j += de
        else:  # keeps slipping the other way
            friction_sign = _sign(t_lock)
            new_tq.clutch = abs(tq.clutch) * friction_sign
    else:
        new_tq.clutch = tq.clutch
        new_tq.sync_g = new_tq.sync_d = 0.0
        gear_key = _Key(key.clutch_locked, key.pair, key.pair)
        x_ev, de = plant._switch(x_ev, key, gear_key)
        key = gear_key
        event_j += de
    if k < res:
        x_ev = _propagate(plant, key, x_ev.tolist(), new_tq, dt * (res - k) / res, acc)
    return np.array(x_ev, dtype=float), key, friction_sign, event_j
