"""The plant against an independent ``solve_ivp`` reference of the same model (docs/model.md).

The reference below shares nothing with the plant's driveline code: no ``plant.driveline``
assembly, no ``plant.discrete`` matrices, no state layout. Its equations of motion are written
by hand, node by node, in *absolute* angles and speeds of the eight physical nodes
``e, F, c1, c2, g, d, w, m`` (plus the motor torque of the inverter's first-order lag), with
the springs of docs/model.md: a spring across a gear of ratio ``i`` acts on ``theta_in / i -
theta_out``. Clutch friction is eqs. 14-16 (capacities from :mod:`plant.clutch`), the road
load eq. 17 written out here, the engine torque :func:`plant.engine.engine_torque_nm` (the same
function of speed and throttle in both). It is integrated by ``solve_ivp`` (Radau, rtol 1e-9)
with terminal events for clutch slip = 0 (then the lock check of eq. 15 decides between locking
and slipping on), clutch unlock (torque the lock must carry exceeds the static capacity) and
synchroniser slip = 0 (gear engages, output shaft spring starts relaxed). Gear-out and pair
selection happen at the input breakpoints, as the plant does them at step boundaries, with
the same convention (docs/model.md section 6: the engaged pair's output gear is reflected onto
the gearbox input node, and selecting another pair in neutral keeps that node's speed: in the
gearbox all loose gears stay in mesh).

What the plant does differently, and so what the tolerances must cover: it holds the
nonlinear torques (engine map, clutch slip damping, road load) at their step-start values over
each 1 ms step (zero-order hold), locates slip zeros to 1/64 step and takes a clutch unlock at
the step start. Actuator inputs are given to the plant sampled at mid-step (the ZOH of a ramp
sampled at its midpoint has zero mean error), to the reference as the continuous schedule.
Both start from the same state, wound up quasi-statically for the initial torques so that the
lightly damped modes do not ring from t = 0 (which would also cost the integrator 10x the
steps). ``benchmarks/bench_plant.py`` reuses this reference as its ``solve_ivp`` baseline.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant import clutch as clu
from plant import engine as eng
from plant.model import WHEEL_STICTION_RAD_S, Plant, PlantInputs, PlantState
from plant.vehicle import Vehicle, load_vehicle

NODES: tuple[str, ...] = ("e", "F", "c1", "c2", "g", "d", "w", "m")
#: a state or angle vector: list or array
Vec = Sequence[float] | np.ndarray
_E, _F, _C1, _C2, _G, _D, _W, _M = range(8)
_TM = 16  # index of the motor torque (lag state) in the reference state vector


# ---------------------------------------------------------------------------- input schedule


@dataclass(frozen=True)
class Pwl:
    """Piecewise-linear signal through knots ``(t_s[i], v[i])``; a repeated time is a step
    (right-continuous: at the step time the later value holds)."""

    t_s: tuple[float, ...]
    v: tuple[float, ...]

    def __call__(self, t: float) -> float:
        i = bisect_right(self.t_s, t)
        if i == 0:
            return self.v[0]
        if i == len(self.t_s):
            return self.v[-1]
        t0, t1 = self.t_s[i - 1], self.t_s[i]
        return self.v[i - 1] + (self.v[i] - self.v[i - 1]) * (t - t0) / (t1 - t0)

    def left(self, t: float) -> float:
        """Left limit at ``t`` (the value just before a step at ``t``)."""
        i = bisect_left(self.t_s, t)
        if i == 0:
            return self.v[0]
        if i == len(self.t_s):
            return self.v[-1]
        t0, t1 = self.t_s[i - 1], self.t_s[i]
        return self.v[i - 1] + (self.v[i] - self.v[i - 1]) * (t - t0) / (t1 - t0)

    def until(self, t_end: float) -> Callable[[float], float]:
        """The signal on a segment ending at ``t_end``, taken left-continuous there: the
        integrator and its event root finder must not see the step a knot starts."""
        at_end = self.left(t_end)

        def sig(t: float) -> float:
            return self(t) if t < t_end else at_end

        return sig


def const(v: float) -> Pwl:
    return Pwl((0.0,), (v,))


@dataclass(frozen=True)
class Schedule:
    """Actuator inputs as functions of time (the same for plant and reference)."""

    throttle_pct: Pwl = const(0.0)
    clutch_position_pct: Pwl = const(0.0)
    motor_torque_cmd_nm: Pwl = const(0.0)
    gear_request: Pwl = const(0.0)
    grade_rad: float = 0.0

    def breakpoints_s(self) -> list[float]:
        """Knot times: where an input steps or a ramp starts/ends."""
        ts: set[float] = set()
        for sig in (
            self.throttle_pct,
            self.clutch_position_pct,
            self.motor_torque_cmd_nm,
            self.gear_request,
        ):
            ts.update(sig.t_s)
        return sorted(ts)

    def plant_inputs(self, t_s: float) -> PlantInputs:
        """Inputs for the plant step starting at ``t_s - dt/2`` (sampled at mid-step)."""
        return PlantInputs(
            throttle_pct=self.throttle_pct(t_s),
            clutch_position_pct=self.clutch_position_pct(t_s),
            gear_request=int(round(self.gear_request(t_s))),
            motor_torque_cmd_nm=self.motor_torque_cmd_nm(t_s),
            grade_rad=self.grade_rad,
        )


def run_plant(
    plant: Plant, state: PlantState, sched: Schedule, t_end_s: float, dt_s: float | None = None
) -> list[PlantState]:
    """Step ``plant`` from ``state`` to ``t_end_s``; returns every state (``[0]`` = start)."""
    dt = plant.dt_s if dt_s is None else dt_s
    n = int(round(t_end_s / dt))
    out = [state]
    for k in range(n):
        state = plant.step(state, sched.plant_inputs((k + 0.5) * dt), dt)
        out.append(state)
    return out


def plant_state_with_angles(plant: Plant, state: PlantState, theta: Vec) -> PlantState:
    """``state`` with its spring deflections (and wheel angle) set from absolute node angles.

    The plant's deflection of a spring from ``a`` to ``b`` across ratio ``i`` is
    ``theta_b - theta_a / i`` (docs/model.md), here written out per spring.
    """
    dp = plant.vehicle.driveline
    th = dict(zip(NODES, theta))
    i_t = dp.ratio(state.key.pair)
    defl = {
        "crankshaft": th["F"] - th["e"],
        "clutch_spring": th["c1"] - th["F"],
        "input_shaft": th["g"] - th["c2"],
        "output_shaft": th["d"] - th["g"] / i_t,
        "drive_shaft": th["w"] - th["d"] / dp.final_drive_ratio,
        "motor_coupling": th["m"] - th["d"],
    }
    topo = plant.topology(state.key)
    x = np.array(state.x, dtype=float)
    n = topo.n_nodes
    for j, sp in enumerate(topo.springs):
        x[n + j] = defl[sp.name]
    x[n + topo.n_springs] = th["w"]
    x.setflags(write=False)
    return state._replace(x=x)


def reference_start(
    ref: Reference, plant: Plant, state: PlantState, *, t_s: float = 0.0, quasi_static: bool = True
) -> tuple[PlantState, np.ndarray, Mode]:
    """Common initial condition of plant and reference from a plant state (springs relaxed):
    optionally wound up quasi-statically (:meth:`Reference.quasi_static_angles`)."""
    sp = plant.speeds_rad_s(state)
    y0 = np.array(
        [0.0] * 8 + [sp.get(n, sp.get("d", 0.0)) for n in NODES] + [state.motor_torque_nm]
    )
    slip = sp["c1"] - sp["c2"]
    mode = Mode(
        clutch_locked=state.key.clutch_locked,
        gear=state.key.gear,
        pair=state.key.pair,
        friction_sign=_sign(slip),
    )
    if quasi_static:
        y0[:8] = ref.quasi_static_angles(t_s, y0, mode)
        state = plant_state_with_angles(plant, state, y0[:8])
    return state, y0, mode


# ---------------------------------------------------------------------------- the reference


@dataclass
class Mode:
    """Discrete state of the reference between events."""

    clutch_locked: bool
    gear: int
    pair: int
    friction_sign: float = 0.0
    #: ``theta_g / i - theta_d`` at gear-in: the output shaft spring starts relaxed there
    output_offset_rad: float = 0.0
    sync_sign: float = 0.0


@dataclass
class RefResult:
    """Reference trajectory at the requested sample times."""

    t_s: np.ndarray
    y: np.ndarray  # (17, len(t)): angles, speeds, motor torque
    drive_shaft_nm: np.ndarray
    events: list[tuple[float, str]] = field(default_factory=list)
    n_rhs: int = 0

    def speed(self, node: str) -> np.ndarray:
        return self.y[8 + NODES.index(node)]

    def event_times(self, kind: str) -> list[float]:
        return [t for t, k in self.events if k == kind]


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


class Reference:
    """Hand-written equations of motion of the docs/model.md driveline, integrated by solve_ivp.

    Transmitted torques (positive in the driving direction)::

        T_cs = K_e  (th_e - th_F)          + C_e  (w_e - w_F)          crankshaft
        T_cl = K_F  (th_F - th_c1)         + C_F  (w_F - w_c1)         clutch damper springs
        T_is = K_is (th_c2 - th_g)         + C_is (w_c2 - w_g)         input shaft
        T_os = K_os (th_g/i_t - th_d - o)  + C_os (w_g/i_t - w_d)      output shaft (gear in)
        T_ds = K_d  (th_d/i_f - th_w)      + C_d  (w_d/i_f - w_w)      drive shafts
        T_mc = K_m  (th_m - th_d)          + C_m  (w_m - w_d)          motor coupling

    Node equations (eq. 12 written per node)::

        J_e  w_e'  = T_e - T_cs
        J_F  w_F'  = T_cs - T_cl
        J_c1 w_c1' = T_cl - T_c            slipping; locked: (J_c1 + J_c2) w_c' = T_cl - T_is
        J_c2 w_c2' = T_c - T_is
        J_g  w_g'  = T_is - T_os / i_t - T_syn
        J_d  w_d'  = T_os - T_ds / i_f + T_mc + T_syn i_t
        J_w  w_w'  = T_ds - T_road
        J_m  w_m'  = T_m - T_mc,           tau T_m' = T_cmd - T_m

    with ``J_g = I_g1 + I_g2 / i_t^2``, ``J_d = I_d1 + I_d2 / i_f^2``, ``J_w = I_w + M r_w^2``,
    clutch friction ``T_c = n mu F_n(x) R_a sgn + C_c (w_c1 - w_c2)`` (eqs. 14, 16), the torque
    the locked clutch carries ``T_lock = T_cl - J_c1 w_c'`` against
    ``n mu_s F_n(x) R_a`` (eq. 15), synchroniser ``T_syn = T_sync sgn(w_g / i_t - w_d)`` on the
    input side, road load eq. 17 at the wheel.
    """

    def __init__(self, vehicle: Vehicle, sched: Schedule) -> None:
        self.v = vehicle
        self.s = sched
        p = vehicle.driveline
        self.p = p
        self.i_f = p.final_drive_ratio
        self.j = [
            p.engine_inertia_kg_m2,
            p.flywheel_inertia_kg_m2,
            p.clutch_drum_inertia_kg_m2,
            p.clutch_plate_inertia_kg_m2,
            math.nan,
            p.output_shaft_inertia_kg_m2 + p.differential_inertia_kg_m2 / self.i_f**2,
            p.wheel_inertia_kg_m2 + p.vehicle_mass_kg * p.wheel_radius_m**2,
            p.motor_inertia_kg_m2,
        ]
        self.n_rhs = 0

    def gearbox_input_inertia(self, pair: int) -> float:
        p = self.p
        return (
            p.gearbox_input_inertia_kg_m2 + p.gearbox_output_gear_inertia_kg_m2 / p.ratio(pair) ** 2
        )

    # ------------------------------------------------------------------ torques and rhs
    def road_torque_nm(self, w_w: float) -> float:
        """Eq. 17 at the wheel, opposing forward motion; Coulomb-like below the stiction band
        (the plant's regularisation, ``WHEEL_STICTION_RAD_S``)."""
        r = self.v.road
        th = self.s.grade_rad
        v = w_w * r.wheel_radius_m
        mg = r.vehicle_mass_kg * r.gravity_m_s2
        resist = (
            r.rolling_resistance_coefficient * mg * abs(math.cos(th))
            + 0.5 * r.air_density_kg_m3 * r.drag_coefficient * r.frontal_area_m2 * v * v
        ) * r.wheel_radius_m
        reg = max(-1.0, min(1.0, w_w / WHEEL_STICTION_RAD_S))
        return mg * math.sin(th) * r.wheel_radius_m + resist * reg

    def _springs(self, y: Vec, mode: Mode) -> tuple[float, ...]:
        p = self.p
        th, w = y[0:8], y[8:16]
        t_cs = p.crankshaft_stiffness_nm_rad * (th[_E] - th[_F]) + p.crankshaft_damping_nms_rad * (
            w[_E] - w[_F]
        )
        t_cl = p.clutch_spring_stiffness_nm_rad * (
            th[_F] - th[_C1]
        ) + p.clutch_spring_damping_nms_rad * (w[_F] - w[_C1])
        t_is = p.input_shaft_stiffness_nm_rad * (
            th[_C2] - th[_G]
        ) + p.input_shaft_damping_nms_rad * (w[_C2] - w[_G])
        t_os = 0.0
        if mode.gear:
            i_t = p.ratio(mode.gear)
            t_os = p.output_shaft_stiffness_nm_rad * (
                th[_G] / i_t - th[_D] - mode.output_offset_rad
            ) + p.output_shaft_damping_nms_rad * (w[_G] / i_t - w[_D])
        t_ds = p.drive_shaft_stiffness_nm_rad * (
            th[_D] / self.i_f - th[_W]
        ) + p.drive_shaft_damping_nms_rad * (w[_D] / self.i_f - w[_W])
        t_mc = 0.0
        if p.motor_present:
            t_mc = p.motor_coupling_stiffness_nm_rad * (
                th[_M] - th[_D]
            ) + p.motor_coupling_damping_nms_rad * (w[_M] - w[_D])
        return t_cs, t_cl, t_is, t_os, t_ds, t_mc

    def make_rhs(self, mode: Mode, t_end: float = math.inf) -> Callable[[float, Vec], list[float]]:
        """``y' = f(t, y)`` in one mode: the node equations of the class docstring.

        The same transmitted torques as :meth:`_springs`, with every constant bound once
        (the integrator calls this some 10^5 times per simulated second).
        """
        p, v, s = self.p, self.v, self.s
        k_cs, c_cs = p.crankshaft_stiffness_nm_rad, p.crankshaft_damping_nms_rad
        k_cl, c_cl = p.clutch_spring_stiffness_nm_rad, p.clutch_spring_damping_nms_rad
        k_is, c_is = p.input_shaft_stiffness_nm_rad, p.input_shaft_damping_nms_rad
        k_os, c_os = p.output_shaft_stiffness_nm_rad, p.output_shaft_damping_nms_rad
        k_ds, c_ds = p.drive_shaft_stiffness_nm_rad, p.drive_shaft_damping_nms_rad
        k_mc, c_mc = p.motor_coupling_stiffness_nm_rad, p.motor_coupling_damping_nms_rad
        if not p.motor_present:
            k_mc = c_mc = 0.0
        geared = bool(mode.gear)
        offset = mode.output_offset_rad
        locked = mode.clutch_locked
        fsign = mode.friction_sign
        i_t, i_f = p.ratio(mode.pair), self.i_f
        j_e, j_f, j_c1, j_c2, _, j_d, j_w, j_m = self.j
        j_g = self.gearbox_input_inertia(mode.pair)
        t_syn = v.gearbox.synchroniser_capacity_nm * mode.sync_sign
        ep, cp, c_c = v.engine, v.clutch, v.clutch.slip_damping_nms_rad
        throttle, position, command = (
            s.throttle_pct.until(t_end),
            s.clutch_position_pct.until(t_end),
            s.motor_torque_cmd_nm.until(t_end),
        )
        road_torque, tau = self.road_torque_nm, v.motor.time_constant_s
        engine_torque, capacity = eng.engine_torque_nm, clu.slip_torque_capacity_nm

        def rhs(t: float, y: Vec) -> list[float]:
            self.n_rhs += 1
            (
                th_e,
                th_f,
                th_c1,
                th_c2,
                th_g,
                th_d,
                th_w,
                th_m,
                w_e,
                w_f,
                w_c1,
                w_c2,
                w_g,
                w_d,
                w_w,
                w_m,
                t_m,
            ) = y
            t_cs = k_cs * (th_e - th_f) + c_cs * (w_e - w_f)
            t_cl = k_cl * (th_f - th_c1) + c_cl * (w_f - w_c1)
            t_is = k_is * (th_c2 - th_g) + c_is * (w_c2 - w_g)
            t_os = k_os * (th_g / i_t - th_d - offset) + c_os * (w_g / i_t - w_d) if geared else 0.0
            t_ds = k_ds * (th_d / i_f - th_w) + c_ds * (w_d / i_f - w_w)
            t_mc = k_mc * (th_m - th_d) + c_mc * (w_m - w_d)
            if locked:
                a_c1 = a_c2 = (t_cl - t_is) / (j_c1 + j_c2)
            else:
                t_c = capacity(cp, position(t)) * fsign + c_c * (w_c1 - w_c2)
                a_c1 = (t_cl - t_c) / j_c1
                a_c2 = (t_c - t_is) / j_c2
            return [
                w_e,
                w_f,
                w_c1,
                w_c2,
                w_g,
                w_d,
                w_w,
                w_m,
                (engine_torque(ep, w_e, throttle(t)) - t_cs) / j_e,
                (t_cs - t_cl) / j_f,
                a_c1,
                a_c2,
                (t_is - t_os / i_t - t_syn) / j_g,
                (t_os - t_ds / i_f + t_mc + t_syn * i_t) / j_d,
                (t_ds - road_torque(w_w)) / j_w,
                (t_m - t_mc) / j_m,
                (command(t) - t_m) / tau,
            ]

        return rhs

    @staticmethod
    def jacobian(rhs: Callable[[float, Vec], list[float]], t: float, y: np.ndarray) -> np.ndarray:
        """Forward-difference Jacobian at the segment start, used as a constant by Radau/BDF
        (only the engine map and the road load make it vary, slowly)."""
        f0 = np.array(rhs(t, y), dtype=float)
        jac = np.empty((y.size, y.size))
        for k in range(y.size):
            h = 1e-6 * max(1.0, abs(y[k]))
            yk = y.copy()
            yk[k] += h
            jac[:, k] = (np.array(rhs(t, yk), dtype=float) - f0) / h
        return jac

    def lock_torque_nm(self, y: Vec, mode: Mode) -> float:
        """Torque drum -> plate the locked clutch must carry: ``T_cl - J_c1 w_c'``."""
        _, t_cl, t_is, *_ = self._springs(y, mode)
        return t_cl - self.j[_C1] * (t_cl - t_is) / (self.j[_C1] + self.j[_C2])

    def drive_shaft_nm(self, y: Vec, mode: Mode) -> float:
        return self._springs(y, mode)[4]

    # ------------------------------------------------------------------ events
    def _events(self, mode: Mode, t_end: float) -> list[Callable[..., float]]:
        evs: list[Callable[..., float]] = []
        position = self.s.clutch_position_pct.until(t_end)
        if mode.clutch_locked:

            def unlock(t: float, y: Vec) -> float:
                cap = clu.static_torque_capacity_nm(self.v.clutch, position(t))
                return abs(self.lock_torque_nm(y, mode)) - cap

            unlock.terminal, unlock.direction = True, 1.0  # type: ignore[attr-defined]
            unlock.kind = "unlock"  # type: ignore[attr-defined]
            evs.append(unlock)
        else:

            def slip(t: float, y: Vec) -> float:
                return y[8 + _C1] - y[8 + _C2]

            slip.terminal, slip.direction = True, -mode.friction_sign  # type: ignore[attr-defined]
            slip.kind = "slip"  # type: ignore[attr-defined]
            evs.append(slip)
        if mode.sync_sign:
            i_t = self.p.ratio(mode.pair)

            def sync(t: float, y: Vec) -> float:
                return y[8 + _G] / i_t - y[8 + _D]

            sync.terminal, sync.direction = True, -mode.sync_sign  # type: ignore[attr-defined]
            sync.kind = "sync"  # type: ignore[attr-defined]
            evs.append(sync)
        return evs

    def _boundary(self, t: float, y: np.ndarray, mode: Mode, log: list[tuple[float, str]]) -> None:
        """Gearbox actuator and lock check at an input breakpoint (in the plant's order)."""
        req = int(round(self.s.gear_request(t)))
        if mode.gear and req != mode.gear:
            mode.gear = 0
            log.append((t, "gear_out"))
        if mode.gear == 0 and req and req != mode.pair:
            # the reflected output gear changes, the gearbox's inertia does not: speed kept
            mode.pair = req
        mode.sync_sign = 0.0
        if mode.gear == 0 and req:
            mode.sync_sign = _sign(y[8 + _G] / self.p.ratio(mode.pair) - y[8 + _D])
        if mode.clutch_locked:
            cap = clu.static_torque_capacity_nm(self.v.clutch, self.s.clutch_position_pct(t))
            t_lock = self.lock_torque_nm(y, mode)
            if abs(t_lock) > cap:
                mode.clutch_locked = False
                mode.friction_sign = _sign(t_lock)
                log.append((t, "unlock"))
        else:
            slip = y[8 + _C1] - y[8 + _C2]
            if slip:
                mode.friction_sign = _sign(slip)

    def _event(
        self,
        kind: str,
        t: float,
        y: np.ndarray,
        mode: Mode,
        log: list[tuple[float, str]],
        t_end: float,
    ) -> None:
        if kind == "slip":
            locked = replace(mode, clutch_locked=True)
            cap = clu.static_torque_capacity_nm(
                self.v.clutch, self.s.clutch_position_pct.until(t_end)(t)
            )
            t_lock = self.lock_torque_nm(y, locked)
            if abs(t_lock) <= cap:
                # speeds are equal at the event; merge exactly (momentum-weighted)
                j1, j2 = self.j[_C1], self.j[_C2]
                y[8 + _C1] = y[8 + _C2] = (j1 * y[8 + _C1] + j2 * y[8 + _C2]) / (j1 + j2)
                mode.clutch_locked = True
                log.append((t, "lock"))
            else:
                mode.friction_sign = _sign(t_lock)
                log.append((t, "slip_reversal"))
        elif kind == "unlock":
            mode.friction_sign = _sign(self.lock_torque_nm(y, mode))
            mode.clutch_locked = False
            log.append((t, "unlock"))
        elif kind == "sync":
            mode.gear = mode.pair
            mode.output_offset_rad = y[_G] / self.p.ratio(mode.pair) - y[_D]
            mode.sync_sign = 0.0
            log.append((t, "gear_in"))

    def quasi_static_angles(self, t: float, y: Vec, mode: Mode) -> np.ndarray:
        """Spring wind-up for which, at the speeds of ``y``, every rigidly connected group of
        nodes accelerates as one body (no vibration): the least-squares solution of
        ``a(theta) in span(rigid modes)``. Starting there keeps the lightly damped modes
        (0.03-1 %) from ringing for the whole run, in the plant and the reference alike."""
        y0 = np.array(y, dtype=float)
        y0[:8] = 0.0
        rhs = self.make_rhs(mode)
        jac = self.jacobian(rhs, t, y0)
        j_theta = jac[8:16, 0:8]
        a0 = np.array(rhs(t, y0), dtype=float)[8:16]
        _, sv, vt = np.linalg.svd(j_theta)
        rigid = vt[sv < 1e-9 * sv[0]].T
        m = np.hstack([j_theta, -rigid])
        sol = np.linalg.lstsq(m, -a0, rcond=None)[0]
        return sol[:8]

    # ------------------------------------------------------------------ integration
    def run(
        self,
        y0: Vec,
        mode: Mode,
        t_eval: np.ndarray,
        *,
        rtol: float = 1e-9,
        atol: float | np.ndarray | None = None,
        method: str = "Radau",
    ) -> RefResult:
        """Integrate from ``t_eval[0]`` through ``t_eval[-1]``, sampling at ``t_eval``.

        ``atol`` (scalar or per state) defaults to 1e-9 rad, 1e-8 rad/s and 1e-8 Nm.
        """
        if atol is None:
            atol_v = np.r_[np.full(8, 1e-9), np.full(8, 1e-8), 1e-8]
        else:
            atol_v = np.broadcast_to(np.asarray(atol, dtype=float), (17,)).copy()
        mode = replace(mode)
        y = np.array(y0, dtype=float)
        t0, t_end = float(t_eval[0]), float(t_eval[-1])
        knots = [t for t in self.s.breakpoints_s() if t0 < t < t_end] + [t_end]
        ys = np.empty((17, len(t_eval)))
        ds = np.empty(len(t_eval))
        log: list[tuple[float, str]] = []
        ys[:, 0] = y
        self._boundary(t0, y, mode, log)
        ds[0] = self.drive_shaft_nm(ys[:, 0], mode)
        filled = 1
        t = t0
        stuck = 0
        self.n_rhs = 0
        for t_knot in knots:
            while t < t_knot:
                evs = self._events(mode, t_knot)
                te = t_eval[filled:]
                te = te[te <= t_knot]
                extra = not (te.size and te[-1] == t_knot)
                if extra:  # the state at the knot is needed to carry on
                    te = np.r_[te, t_knot]
                m = replace(mode)
                rhs = self.make_rhs(m, t_knot)
                jac = self.jacobian(rhs, t, y) if method in ("Radau", "BDF") else None
                sol = solve_ivp(
                    rhs,
                    (t, t_knot),
                    y,
                    method=method,
                    t_eval=te,
                    events=evs,
                    rtol=rtol,
                    atol=atol_v,
                    jac=jac,
                )
                if sol.status < 0:
                    raise RuntimeError(f"reference failed at t={t}: {sol.message}")
                sol_t = np.asarray(sol.t)  # a list when no sample was reached
                sol_y = np.asarray(sol.y).reshape(17, sol_t.size)
                nk = sol_t.size
                if sol.status == 0:
                    y = np.array(sol_y[:, -1])
                    t = t_knot
                    nk -= int(extra)
                ys[:, filled : filled + nk] = sol_y[:, :nk]
                for k in range(nk):
                    ds[filled + k] = self.drive_shaft_nm(sol_y[:, k], m)
                filled += nk
                if sol.status == 1:
                    k_ev = next(k for k, te_k in enumerate(sol.t_events) if te_k.size)
                    t_ev = float(sol.t_events[k_ev][0])
                    stuck = stuck + 1 if t_ev == t else 0
                    if stuck > 8:  # fail loudly rather than chatter forever at one instant
                        raise RuntimeError(f"reference: event loop at t={t_ev}: {log[-4:]}")
                    t, y = t_ev, np.array(sol.y_events[k_ev][0])
                    self._event(
                        evs[k_ev].kind,
                        t,
                        y,
                        mode,
                        log,  # type: ignore[attr-defined]
                        t_knot,
                    )
            if t_knot < t_end:
                self._boundary(t_knot, y, mode, log)
        assert filled == len(t_eval), (filled, len(t_eval))
        return RefResult(
            t_s=np.asarray(t_eval), y=ys, drive_shaft_nm=ds, events=log, n_rhs=self.n_rhs
        )


# ---------------------------------------------------------------------------- the cases

#: the paper's eight nodes: the reference car with its tyre slip element off (the reference
#: equations below have no ``t`` node; the tyre element is checked in test_stepping.py)
_REF = load_vehicle("reference")
VEHICLE = replace(_REF, driveline=replace(_REF.driveline, tyre_slip_stiffness_n=0.0))
DT_S = 1e-3

#: Case (a): throttle held during the launch. 60 % keeps the engine above the idle
#: controller's range (it would add throttle below ~87 rad/s) so that both models see the
#: same engine torque law ``engine_torque_nm(omega, 60 %)``.
LAUNCH_THROTTLE_PCT = 60.0
LAUNCH_END_S = 1.5
#: Case (b): 3rd gear, 50 km/h, motor step at 0.1 s, throttle step at 0.7 s.
STEP_END_S = 1.2
MOTOR_STEP_NM = 40.0

# Tolerances. The plant's only approximation is the zero-order hold of the nonlinear and
# time-varying torques over each 1 ms step (the linear driveline is propagated exactly).
# * A torque ramping by dT per step, held at its mid-step value, differs from the ramp by a
#   zero-mean sawtooth of +-dT/2; it excites a mode of frequency w_n on a node of inertia J by
#   about dT w_n dt^2 / (12 J) per step. Clutch capacity on the 1 s engagement ramp:
#   dT = 0.55 Nm per step (table slope 0.024/% x 228.7 Nm x 0.1 %/step), the 474 Hz plate
#   mode, J = 0.0131 kg m^2: 0.01 rad/s per step, adding up over a few steps in the lightly
#   damped (0.3 %) plate mode. Hence 0.05 rad/s on the speeds of the small clutch and gearbox
#   nodes; the engine and the car (inertias 0.6 and 168 kg m^2) see far less, so for them
#   the tolerance is 0.1 % of the excursion when that is tighter.
# * The held engine torque lags by half a step: |dT_e/dw| |w'| dt / 2 = 0.02 x 300 x 5e-4
#   = 3e-3 Nm, negligible; the held road load near standstill (regularised Coulomb friction,
#   588 Nm per rad/s) errs by 0.2 % of that term.
# * Drive-shaft torque: 1 % of its peak (it is the shuffle-mode quantity, where a phase error
#   would show first).
# * Lock time: the plant locates the slip zero inside the step to 1/64 step; what remains is
#   the slip-speed error above divided by the slip deceleration (~500 rad/s^2), ~20 us. The
#   brief asks for 2 ms; we also hold it to 0.1 ms, a tenth of a step, which an
#   event-at-the-step-boundary scheme (error up to one step) could not meet.
SPEED_TOL_RAD_S = 0.05
SPEED_TOL_OF_RANGE = 1e-3
TORQUE_TOL_OF_PEAK = 0.01
LOCK_TIME_TOL_S = 2e-3
LOCK_TIME_IN_STEP_TOL_S = 1e-4


@dataclass
class Case:
    plant: Plant
    states: list[PlantState]
    ref: RefResult
    t_s: np.ndarray

    def speed(self, node: str) -> np.ndarray:
        return np.array([self.plant.speeds_rad_s(s)[node] for s in self.states])

    def drive_shaft_nm(self) -> np.ndarray:
        return np.array([self.plant.spring_torque_nm(s, "drive_shaft") for s in self.states])


def launch_schedule() -> Schedule:
    return Schedule(
        throttle_pct=const(LAUNCH_THROTTLE_PCT),
        clutch_position_pct=Pwl((0.0, 1.0), (100.0, 0.0)),
        gear_request=const(1),
    )


def run_launch(
    dt_s: float, *, with_reference: bool
) -> tuple[Plant, list[PlantState], RefResult | None]:
    """Case (a): at rest in 1st, engine at 2000 rpm, clutch released over 1 s."""
    plant = Plant(VEHICLE, dt_s=dt_s, energy=True)
    sched = launch_schedule()
    ref = Reference(VEHICLE, sched)
    s0 = plant.initial_state(
        vehicle_speed_kmh=0.0, gear=1, engine_speed_rpm=2000.0, clutch_locked=False
    )
    s0, y0, mode = reference_start(ref, plant, s0)
    states = run_plant(plant, s0, sched, LAUNCH_END_S)
    result = None
    if with_reference:
        result = ref.run(y0, mode, np.arange(len(states)) * dt_s)
    return plant, states, result


def balancing_grade_rad(
    vehicle: Vehicle, wheel_speed_rad_s: float, wheel_torque_nm: float
) -> float:
    """Grade at which eq. 17 at ``wheel_speed_rad_s`` equals ``wheel_torque_nm``."""
    r = vehicle.road
    v = wheel_speed_rad_s * r.wheel_radius_m
    mg_r = r.vehicle_mass_kg * r.gravity_m_s2 * r.wheel_radius_m
    drag = 0.5 * r.air_density_kg_m3 * r.drag_coefficient * r.frontal_area_m2 * v * v
    # mg_r (sin th + mu cos th) = T - drag r  ->  sqrt(1 + mu^2) sin(th + atan mu) = X
    x = (wheel_torque_nm - drag * r.wheel_radius_m) / mg_r
    mu = r.rolling_resistance_coefficient
    return math.asin(x / math.hypot(1.0, mu)) - math.atan(mu)


def torque_step_schedule(grade_rad: float) -> Schedule:
    return Schedule(
        throttle_pct=Pwl((0.0, 0.7, 0.7), (20.0, 20.0, 40.0)),
        motor_torque_cmd_nm=Pwl((0.0, 0.1, 0.1), (0.0, 0.0, MOTOR_STEP_NM)),
        gear_request=const(3),
        grade_rad=grade_rad,
    )


@pytest.fixture(scope="module")
def launch() -> Case:
    plant, states, ref = run_launch(DT_S, with_reference=True)
    assert ref is not None
    return Case(plant, states, ref, ref.t_s)


@pytest.fixture(scope="module")
def torque_step() -> Case:
    return run_torque_step()


def run_torque_step() -> Case:
    """Case (b): 3rd gear, clutch locked, steady 50 km/h at 20 % throttle (the grade is set
    so that the road load balances the engine), springs wound up for that load."""
    plant = Plant(VEHICLE, dt_s=DT_S, energy=True)
    s0 = plant.initial_state(vehicle_speed_kmh=50.0, gear=3, clutch_locked=True)
    sp = plant.speeds_rad_s(s0)
    dp = VEHICLE.driveline
    t_e = eng.engine_torque_nm(VEHICLE.engine, sp["e"], 20.0)
    grade = balancing_grade_rad(VEHICLE, sp["w"], t_e * dp.ratio(3) * dp.final_drive_ratio)
    sched = torque_step_schedule(grade)
    ref = Reference(VEHICLE, sched)
    s0, y0, mode = reference_start(ref, plant, s0)
    states = run_plant(plant, s0, sched, STEP_END_S)
    result = ref.run(y0, mode, np.arange(len(states)) * DT_S)
    return Case(plant, states, result, result.t_s)


def plant_lock_time_s(plant: Plant, states: Sequence[PlantState]) -> tuple[float, int]:
    """Instant within its step at which the plant locked the clutch (first lock).

    The plant does not report it; the energy ledger does, exactly: over the lock step the
    clutch dissipates ``T_c int_0^{alpha dt} slip dt``, with the friction torque ``T_c``
    held. With the slip falling linearly from ``slip_0`` to zero over ``alpha dt`` this is
    ``T_c slip_0 alpha dt / 2`` (the slip deceleration changes by ~3 % per step here, so
    alpha is good to well under 1 %). Returns ``(t_lock, k)`` with ``states[k]`` the first
    locked state.
    """
    k = next(k for k, s in enumerate(states) if s.key.clutch_locked)
    before, after = states[k - 1], states[k]
    dt = after.time_s - before.time_s
    sp = plant.speeds_rad_s(before)
    slip0 = sp["c1"] - sp["c2"]
    d_e = after.energy.clutch_dissipated_j - before.energy.clutch_dissipated_j
    alpha = 2.0 * d_e / (after.clutch_torque_nm * slip0 * dt)
    assert 0.0 <= alpha <= 1.0 + 1e-9, alpha
    return before.time_s + alpha * dt, k


def _within(plant_v: np.ndarray, ref_v: np.ndarray, tol: float) -> tuple[bool, float]:
    err = float(np.max(np.abs(plant_v - ref_v)))
    return err <= tol, err


# ---------------------------------------------------------------------------- tests


def test_reference_conventions_match_plant(launch: Case) -> None:
    """Same initial condition in both: the plant's spring torques equal the hand-written
    transmitted torques (sign conventions, ratios); the wound-up start is vibration-free."""
    s0 = launch.states[0]
    ref = Reference(VEHICLE, launch_schedule())
    mode = Mode(clutch_locked=False, gear=1, pair=1, friction_sign=1.0)
    y0 = launch.ref.y[:, 0]
    t_cs, t_cl, t_is, t_os, t_ds, t_mc = ref._springs(y0, mode)
    p = launch.plant
    for name, t_ref in (
        ("crankshaft", t_cs),
        ("clutch_spring", t_cl),
        ("input_shaft", t_is),
        ("output_shaft", t_os),
        ("drive_shaft", t_ds),
        ("motor_coupling", -t_mc),
    ):  # the plant reports it on the rotor
        assert p.spring_torque_nm(s0, name) == pytest.approx(t_ref, rel=1e-9, abs=1e-9), name
    acc = np.array(ref.make_rhs(mode)(0.0, y0), dtype=float)[8:16]
    # engine side one body, plate side one body through both gear ratios
    assert acc[_E] == pytest.approx(acc[_F], rel=1e-9) == pytest.approx(acc[_C1], rel=1e-9)
    dp = VEHICLE.driveline
    assert acc[_C2] == pytest.approx(acc[_W] * dp.ratio(1) * dp.final_drive_ratio, rel=1e-6)


def speed_tolerance_rad_s(node: str, ref_speed: np.ndarray) -> float:
    """0.05 rad/s on the small clutch and gearbox-input nodes (the plate-mode ZOH sawtooth
    above); on the engine, output shaft, motor and wheel the tighter of 0.05 rad/s and
    0.1 % of the excursion."""
    if node in ("c1", "c2", "g"):
        return SPEED_TOL_RAD_S
    return min(SPEED_TOL_RAD_S, SPEED_TOL_OF_RANGE * float(np.ptp(ref_speed)))


def test_launch_speeds_match_reference(launch: Case) -> None:
    """Case (a): engine, clutch drum and plate, gearbox, output shaft and wheel speeds."""
    for node in ("e", "c1", "c2", "g", "d", "w", "m"):
        ref_v = launch.ref.speed(node)
        tol = speed_tolerance_rad_s(node, ref_v)
        ok, err = _within(launch.speed(node), ref_v, tol)
        assert ok, f"{node}: max |plant - reference| = {err:.3g} rad/s > {tol:.3g}"
    # the case does what it says: the engine is pulled down and the car moves off
    assert launch.ref.speed("e").min() < 0.5 * launch.ref.speed("e")[0]
    assert launch.ref.speed("w")[-1] * VEHICLE.driveline.wheel_radius_m * 3.6 > 10.0


def test_launch_drive_shaft_torque_matches_reference(launch: Case) -> None:
    ref_t = launch.ref.drive_shaft_nm
    peak = float(np.max(np.abs(ref_t)))
    ok, err = _within(launch.drive_shaft_nm(), ref_t, TORQUE_TOL_OF_PEAK * peak)
    assert ok, f"drive-shaft torque: max error {err:.3g} Nm, peak {peak:.1f} Nm"


def test_launch_lock_time_matches_reference_inside_the_step(launch: Case) -> None:
    """The slip zero is located inside the step: within a tenth of a step of the reference,
    where locking at the next step boundary would be off by ``(1 - alpha) dt``."""
    locks = launch.ref.event_times("lock")
    assert len(locks) == 1 and not launch.ref.event_times("slip_reversal")
    t_ref = locks[0]
    t_plant, k = plant_lock_time_s(launch.plant, launch.states)
    assert launch.states[k - 1].time_s < t_ref <= launch.states[k].time_s + 1e-12
    assert abs(t_plant - t_ref) < LOCK_TIME_TOL_S
    boundary_error_s = launch.states[k].time_s - t_ref
    assert abs(t_plant - t_ref) < LOCK_TIME_IN_STEP_TOL_S < boundary_error_s
    # after the lock every sample is locked (no chatter) in both
    assert all(s.key.clutch_locked for s in launch.states[k:])


def test_launch_half_step_converges_to_reference(launch: Case) -> None:
    """Halving the step: the lock time moves towards the reference (first order in dt, the
    ZOH), by far less than 1 ms; the trajectories stay within the same tolerances."""
    t_ref = launch.ref.event_times("lock")[0]
    t1, _ = plant_lock_time_s(launch.plant, launch.states)
    plant2, states2, _ = run_launch(DT_S / 2, with_reference=False)
    t2, _ = plant_lock_time_s(plant2, states2)
    assert abs(t2 - t1) < 1e-3
    assert abs(t2 - t_ref) < abs(t1 - t_ref)
    e_half = states2[::2]
    for node in ("e", "c2", "w"):
        err1 = np.max(np.abs(launch.speed(node) - launch.ref.speed(node)))
        err2 = np.max(
            np.abs(
                np.array([plant2.speeds_rad_s(s)[node] for s in e_half]) - launch.ref.speed(node)
            )
        )
        assert err2 < err1, node


def test_torque_step_holds_steady_before_the_step(torque_step: Case) -> None:
    """The wound-up start is an equilibrium for the plant too: no drift before 0.1 s."""
    k = int(round(0.1 / DT_S))
    for node in ("e", "d", "w", "m"):
        v = torque_step.speed(node)[: k + 1]
        assert np.max(np.abs(v - v[0])) < 1e-8, node


def test_torque_step_shuffle_matches_reference(torque_step: Case) -> None:
    """Case (b): motor 0 -> 40 Nm (5 ms lag in both), then throttle 20 -> 40 %: the shuffle
    oscillation in drive-shaft torque and wheel speed, and the engine and output-shaft
    speeds."""
    c = torque_step
    ref_t = c.ref.drive_shaft_nm
    peak = float(np.max(np.abs(ref_t)))
    ok, err = _within(c.drive_shaft_nm(), ref_t, TORQUE_TOL_OF_PEAK * peak)
    assert ok, f"drive-shaft torque: max error {err:.3g} Nm, peak {peak:.1f} Nm"
    for node in ("e", "d", "w"):
        ref_v = c.ref.speed(node)
        tol = speed_tolerance_rad_s(node, ref_v)
        ok, err = _within(c.speed(node), ref_v, tol)
        assert ok, f"{node}: max error {err:.3g} rad/s > {tol:.3g}"
    # the first shuffle overshoot after the motor step: size and timing
    k0, k1 = int(0.1 / DT_S), int(0.7 / DT_S)
    kp_ref = k0 + int(np.argmax(ref_t[k0:k1]))
    kp = k0 + int(np.argmax(c.drive_shaft_nm()[k0:k1]))
    assert abs(kp - kp_ref) * DT_S <= 2e-3
    assert c.drive_shaft_nm()[kp] == pytest.approx(ref_t[kp_ref], rel=TORQUE_TOL_OF_PEAK)
    # the step really excites the shuffle mode: overshoot above the new quasi-static level
    assert ref_t[kp_ref] - ref_t[k0] > 1.3 * MOTOR_STEP_NM * VEHICLE.driveline.final_drive_ratio
    tm = np.array([s.motor_torque_nm for s in c.states])
    assert np.max(np.abs(tm - c.ref.y[_TM])) < 1e-6  # both lags agree at the samples


def test_torque_step_motor_rotor_within_zoh_bound(torque_step: Case) -> None:
    """The rotor (0.0045 kg m^2 on a 9500 Nm/rad coupling, 233 Hz, 0.03 % damped) is where the
    ZOH shows: the lagged motor torque rises by up to ``T_step dt / tau`` within a step and
    the plant holds its exact step mean. By the estimate above, in phase over all steps of the
    lag, the rotor speed differs by at most ``T_step w_n dt^2 / (12 J_m)``."""
    dp = VEHICLE.driveline
    w_n = math.sqrt(dp.motor_coupling_stiffness_nm_rad / dp.motor_inertia_kg_m2)
    bound = MOTOR_STEP_NM * w_n * DT_S**2 / (12.0 * dp.motor_inertia_kg_m2)
    err = float(np.max(np.abs(torque_step.speed("m") - torque_step.ref.speed("m"))))
    assert err < bound
