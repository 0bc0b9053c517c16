"""The plant node: the powertrain plus every ECU the motor controller expects (rest-bus).

One deterministic tick, in a fixed order: drain rx -> decode/supervise -> driver and TCU ->
inverter watchdog -> plant step -> encode and send what is due -> trace. Received torque
commands take effect with zero-order hold from the tick after they arrive. Nothing runs in a
Notifier thread; the bus is injected.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import can

import dbc
from hil.bus.mapped import TxGuard
from hil.bus.protocol import BusLike
from hil.env.driver import DriverObservation, DriverParams
from hil.env.scenarios import Scenario, scenario_command, scenario_done
from hil.errors import BusError, ConfigError
from hil.io.trace import TraceRow, TraceSink
from hil.restbus.ems import (
    StopStartParams,
    StopStartState,
    speed_control_throttle_pct,
    stop_start_step,
    target_input_speed_rpm,
    throttle_for_torque_pct,
)
from hil.restbus.energy import EnergyMeter, friction_brake_pct
from hil.restbus.inverter import (
    WatchdogParams,
    WatchdogState,
    watchdog_on_frame,
    watchdog_on_reject,
    watchdog_step,
)
from hil.restbus.metrics import ShiftMonitor
from hil.restbus.tcu import (
    ClutchTorqueModel,
    ShiftTiming,
    TcuOutputs,
    TcuState,
    idle_outputs,
    tcu_quiet,
    tcu_step,
)
from plant import battery as bat
from plant import engine as eng
from plant import motor as mot
from plant.model import KERNELS, Plant, PlantState, numba_available
from plant.readings import readings
from plant.state import plant_inputs
from plant.units import RAD_S_PER_RPM
from plant.vehicle import Vehicle

__all__ = ["PLANT_NODES", "PlantNode", "PlantNodeConfig"]

#: The ECUs the plant node emulates (DBC node names).
PLANT_NODES: tuple[str, ...] = ("EMS", "TCU", "VCU", "BMS", "INV")


#: environment variable naming the plant kernel of every plant node (PlantNodeConfig.kernel)
KERNEL_ENV = "MHEV_HIL_KERNEL"

#: the speed error "where the car has the power to follow" (issue 15) leaves out the moments
#: the car is behind the trace with the accelerator at or above FULL_THROTTLE_PCT, now or
#: within the last FULL_THROTTLE_HOLD_S (a car at full power catches up only after the trace
#: eases off)
FULL_THROTTLE_PCT = 99.0
FULL_THROTTLE_HOLD_S = 2.0


@dataclass(frozen=True)
class PlantNodeConfig:
    """Settings of the plant node (more than a few flags, hence a dataclass)."""

    dt_s: float = 1e-3
    trace_period_s: float = 0.01
    driver_period_s: float = 0.01
    motor_enabled: bool = True
    watchdog: WatchdogParams = field(default_factory=WatchdogParams)
    shift: ShiftTiming = field(default_factory=ShiftTiming)
    listen_only: bool = False
    #: ESC emulation: series brake blending -- the friction brakes apply the driver's brake
    #: request less what the motor regenerates at the wheels (the inverter's actual torque
    #: times the final drive), so the car decelerates as asked whatever the motor takes
    brake_blending: bool = True
    #: keep the plant's exact energy ledger (the summary's energy balance residual)
    energy_ledger: bool = True
    #: the plant's step kernel (:class:`plant.model.Plant`): ``"auto"`` (numba when the
    #: ``fast`` extra is installed), ``"numba"`` or ``"python"``; the default comes from the
    #: environment variable ``MHEV_HIL_KERNEL`` (e.g. ``python`` where numba's first
    #: compilation is too slow, as under CPU emulation), else ``"auto"``
    kernel: str = field(default_factory=lambda: os.environ.get(KERNEL_ENV, "auto"))
    #: EMS engine stop-start at standstill: None = on for the mild hybrid (motor enabled and
    #: present), off for the conventional car; True/False force it
    stop_start: bool | None = None
    stop_start_params: StopStartParams = field(default_factory=StopStartParams)
    #: a resolved mapping (dbc.mapped.check.load_mapping): talk a user's CAN matrix instead
    #: of the contract's (the plant's records are translated by dbc.mapped.codec)
    mapping: Any = None
    #: the node runs against a wall clock: build before the first tick what the plant would
    #: otherwise build on first use (:meth:`plant.model.Plant.prepare_realtime`), so that the
    #: first shift into each gear does not stall the loop (set by the wall-clock runners)
    realtime: bool = False

    def __post_init__(self) -> None:
        if not 1e-4 <= self.dt_s <= 0.01:
            raise ConfigError(f"plant step dt_s = {self.dt_s} outside 0.0001..0.01 s")
        if self.kernel not in KERNELS:
            raise ConfigError(
                f"plant kernel {self.kernel!r} (default from ${KERNEL_ENV}) is not one of "
                f"{', '.join(KERNELS)}"
            )
        if self.kernel == "numba" and not numba_available():
            raise ConfigError("plant kernel 'numba' needs numba: pip install 'mhev-hil[fast]'")


def _ticks(period_s: float, dt_s: float, what: str) -> int:
    n = round(period_s / dt_s)
    if n < 1 or abs(n * dt_s - period_s) > 1e-9:
        raise ConfigError(
            f"{what} period {period_s * 1e3:g} ms is not a multiple of the "
            f"{dt_s * 1e3:g} ms base tick"
        )
    return n


class _Clamp:
    """Saturate a record's float fields to the DBC signal ranges (a sender saturates)."""

    def __init__(self, contract: dbc.Contract) -> None:
        from dbc.records import FieldKind, bindings

        self._ranges: dict[type, list[tuple[str, float, float]]] = {}
        for name, cls in dbc.RECORD_TYPES.items():
            msg = contract.message(name)
            rows = []
            for b in bindings(cls):
                if b.kind is FieldKind.FLOAT:
                    sig = msg.get_signal_by_name(b.signal)
                    assert (
                        sig.minimum is not None and sig.maximum is not None
                    )  # checked by dbc.check
                    rows.append((b.field, float(sig.minimum), float(sig.maximum)))
            self._ranges[cls] = rows
        self.saturated: Counter[str] = Counter()

    def __call__(self, rec: Any) -> Any:
        changes = {}
        for fname, lo, hi in self._ranges[type(rec)]:
            v = getattr(rec, fname)
            if v < lo or v > hi or v != v:
                changes[fname] = lo if (v != v or v < lo) else hi
                self.saturated[f"{type(rec).MESSAGE}.{fname}"] += 1
        return dataclasses.replace(rec, **changes) if changes else rec


class PlantNode:
    """Plant + rest-bus ECUs on one bus.

    Parameters
    ----------
    vehicle, scenario:
        What to simulate.
    bus:
        Any python-can bus (injected; not closed here).
    config:
        Node settings.
    trace:
        Optional CSV trace writer.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        scenario: Scenario,
        bus: BusLike | None,
        *,
        config: PlantNodeConfig | None = None,
        trace: TraceSink | None = None,
        contract: dbc.Contract | None = None,
        wall_ns: Callable[[], int] | None = None,
    ) -> None:
        self.cfg = config or PlantNodeConfig()
        self.vehicle = vehicle
        # the driver's feed-forward knows the car it drives
        scenario = dataclasses.replace(scenario, driver_params=DriverParams.from_vehicle(vehicle))
        self.scenario = scenario
        self.contract = contract or dbc.load_contract()
        self.plant = Plant(
            vehicle,
            self.cfg.dt_s,
            energy=self.cfg.energy_ledger,
            kernel=self.cfg.kernel,  # type: ignore[arg-type]  # checked in PlantNodeConfig
        )
        if self.cfg.realtime:
            self.plant.prepare_realtime()
        #: the plant's state lives in the stepper's arrays (numba kernel): :attr:`state`
        #: builds the immutable state only when read
        self._stepper = self.plant.stepper(
            self.plant.initial_state(
                vehicle_speed_kmh=scenario.initial_speed_kmh, gear=scenario.initial_gear
            )
        )
        self.supervisor = dbc.Supervisor(PLANT_NODES, contract=self.contract)
        self._clamp = _Clamp(self.contract)
        if self.cfg.mapping is None:
            self.packer: Any = dbc.Packer(PLANT_NODES, contract=self.contract)
            self.parser: Any = dbc.Parser(PLANT_NODES, contract=self.contract)
            owned = {(i, False) for i in self.contract.frame_ids_owned_by(PLANT_NODES)}
            self.cycle_time_s: Callable[[str], float] = self.contract.cycle_time_s
            self._pack = self._pack_contract
        else:
            from dbc.mapped.codec import MappedPacker, MappedRecordParser

            self.packer = MappedPacker(self.cfg.mapping, saturated=self._clamp.saturated)
            self.parser = MappedRecordParser(self.cfg.mapping)
            owned = set(self.packer.owned_ids)
            self.cycle_time_s = self.packer.cycle_time_s
            self._pack = self._pack_mapped
        #: every frame leaves through the guard: only the plant's own IDs, none if listening
        self.bus = None if bus is None else TxGuard(bus, owned, listen_only=self.cfg.listen_only)
        dt = self.cfg.dt_s
        self._period = {m: _ticks(self.cycle_time_s(m), dt, m) for m in self.packer.messages}
        # stagger the messages over the ticks of their period: sending all of them in one
        # tick would take 1.9 ms of bus time at 500 kbit/s, longer than the tick
        self._offset = {m: i % n for i, (m, n) in enumerate(self._period.items())}
        # the send schedule, precomputed over one hyperperiod: the messages due at tick k are
        # _schedule[k % len(_schedule)], in the contract's message order
        # (a supplier DBC with coprime cycle times may have a long one: then per tick)
        hyper = math.lcm(*self._period.values()) if self._period else 1
        self._schedule: tuple[tuple[str, ...], ...] | None = (
            tuple(self._due_at(k) for k in range(hyper)) if hyper <= 100_000 else None
        )
        #: send-first mode (``hil bench --spin``): frames due are packed at the end of a tick
        #: and sent by :meth:`send_pending` at the start of the next one
        self.send_first = False
        self._pending: list[tuple[str, can.Message]] = []
        self._trace_every = _ticks(self.cfg.trace_period_s, dt, "trace")
        self._driver_every = _ticks(self.cfg.driver_period_s, dt, "driver")
        self.trace = trace
        self.monitor = ShiftMonitor(dt)
        self.energy = EnergyMeter(vehicle)
        ss = self.cfg.stop_start
        if ss is None:
            ss = self.cfg.motor_enabled and vehicle.driveline.motor_present
        self.stop_start_params = replace(self.cfg.stop_start_params, enabled=bool(ss))
        self.stop_start = StopStartState()
        self.stored_start_j = 0.0
        gear0 = scenario.initial_gear
        clutch0 = 0.0 if self.state.key.clutch_locked else 100.0
        self.tcu = TcuState(gear_request=gear0, clutch_pct=clutch0)
        self._clutch_model = (
            ClutchTorqueModel.from_vehicle(vehicle)
            if self.cfg.shift.upshift_torque_control
            else None
        )
        self.tcu_out: TcuOutputs | None = None
        self.watchdog = WatchdogState()
        self.inv_state = dbc.InvState.READY
        self.driver_state: Any = None
        self.command: Any = None
        self.target_speed_kmh = scenario.initial_speed_kmh
        self.target_accel_m_s2: float | None = None
        self.mcu_status: dbc.McuStatus | None = None
        self.mcu_mode = 0
        self.sent: Counter[str] = Counter()
        self.send_errors = 0
        self.received: Counter[str] = Counter()
        #: the last accepted record of each received message (by contract message name)
        self.latest: dict[str, Any] = {}
        self.k = 0
        self.readings = readings(self.plant, self.state)
        self.watchdog_trips: list[float] = []
        #: on the wall clock: the wall time of each send, for the period statistics
        self._wall_ns = wall_ns
        self._last_send_ns: dict[str, int] = {}
        self.send_periods_s: dict[str, list[float]] = {}
        builders: dict[type[dbc.Record], Callable[[], dbc.Record]] = {
            dbc.EmsEngine: self._ems,
            dbc.TcuClutchGear: self._tcu,
            dbc.VcuVehicle: self._vcu,
            dbc.InvMotor: self._inv,
            dbc.BmsStatus: self._bms,
        }
        self._builders = {cls.MESSAGE: fn for cls, fn in builders.items()}
        needed = (
            set(self.packer.messages)
            if self.cfg.mapping is None
            else {src for m in self.packer.messages for src in self.packer.sources(m)}
        )
        missing = needed - set(self._builders)
        if missing:
            raise ConfigError(f"contract: the plant node has no builder for {sorted(missing)}")
        self.speed_err_max_kmh = 0.0
        #: the same where the car has the power to follow: not while it is behind the trace
        #: with the accelerator at the floor now or within the last FULL_THROTTLE_HOLD_S
        self.speed_err_max_followable_kmh = 0.0
        self.speed_err_power_limited_s = 0.0
        self._full_throttle_until_s = -math.inf
        self._speed_err_sq = 0.0
        self._speed_err_n = 0
        self.time_0_100_s: float | None = None
        self.soc_start_pct = self.readings.soc_pct
        #: road grade, rad (positive uphill): a bench test's stimulus (eq. 17)
        self.grade_rad = 0.0
        #: the driver's command after the scenario, per tick (a bench test's pedal stimulus)
        self.command_filter: Callable[[Any, float], Any] | None = None
        #: message -> {record field: value}: replaces the plant's values on the wire only
        self.wire_overrides: dict[str, dict[str, Any]] = {}

    @property
    def state(self) -> PlantState:
        """The plant's state now (immutable; setting it continues from the given state and
        makes :attr:`readings` its readings)."""
        return self._stepper.state

    @state.setter
    def state(self, state: PlantState) -> None:
        self._stepper.load(state)
        self.readings = self._stepper.readings()

    # -------------------------------------------------------------- per tick
    def t_s(self) -> float:
        return self.k * self.cfg.dt_s

    def receive(self, msg: can.Message) -> None:
        """Handle one received frame (called while draining rx)."""
        t = self.t_s()
        res = self.parser.parse(msg)
        self.supervisor.observe(res, t)
        wp = self.cfg.watchdog
        if isinstance(res, dbc.Accepted):
            self.received[res.message] += 1
            rec = res.record
            self.latest[type(rec).MESSAGE] = rec
            if isinstance(rec, dbc.TorqueCmd):
                self.watchdog = watchdog_on_frame(
                    self.watchdog, wp, torque_nm=rec.torque_nm, enable=rec.enable, t_s=t
                )
                self.mcu_mode = int(rec.mode)
            elif isinstance(rec, dbc.McuStatus):
                self.mcu_status = rec
        elif res.message == "MCU_TorqueCmd" and res.reason is not dbc.RejectReason.COUNTER_REPEATED:
            # a repeated counter is a copy of a frame already applied: no new data (the
            # staleness timeout covers a sender stuck on one counter), not an invalid command
            was = self.watchdog.tripped
            self.watchdog = watchdog_on_reject(self.watchdog, wp, t_s=t)
            if not was:
                self.watchdog_trips.append(t)

    def drain(self) -> None:
        if self.bus is None:
            return
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            self.receive(msg)

    def tick(self) -> None:
        """One base tick: everything for simulated time ``k * dt``."""
        cfg = self.cfg
        dt = cfg.dt_s
        t = self.k * dt
        self.drain()
        r = self.readings
        if self.k % self._driver_every == 0 or self.command is None:
            obs = DriverObservation(
                vehicle_speed_kmh=r.vehicle_speed_kmh,
                engine_speed_rpm=r.engine_speed_rpm,
                gear_engaged=r.gear_engaged,
                shift_in_progress=self.tcu.phase != 0,
                clutch_locked=r.clutch_locked,
            )
            self.driver_state, self.command = scenario_command(
                self.scenario, self.driver_state, obs, t, cfg.driver_period_s
            )
            if self.command_filter is not None:
                self.command = self.command_filter(self.command, t)
            target = getattr(self.command, "target_speed_kmh", None)
            if target is not None:
                self.target_accel_m_s2 = (
                    (target - self.target_speed_kmh) / 3.6 / cfg.driver_period_s if self.k else 0.0
                )
                self.target_speed_kmh = target
        cmd = self.command
        settle = self.k == 0
        if tcu_quiet(
            self.tcu, gear_demand=cmd.gear_demand, clutch_demand_pct=cmd.clutch_demand_pct
        ):
            out = idle_outputs(self.tcu, r.gear_engaged)  # most ticks: nothing to do
        else:
            ep = self.vehicle.engine
            w_e = r.engine_speed_rpm * RAD_S_PER_RPM
            self.tcu, out = tcu_step(
                self.tcu,
                cfg.shift,
                gear_demand=cmd.gear_demand,
                clutch_demand_pct=cmd.clutch_demand_pct,
                gear_engaged=r.gear_engaged,
                t_s=t,
                engine_speed_rpm=r.engine_speed_rpm,
                target_input_speed_rpm=target_input_speed_rpm(
                    self.vehicle, self.tcu.gear_target, r.vehicle_speed_kmh
                ),
                driver_torque_nm=eng.engine_torque_nm(ep, w_e, cmd.throttle_pct),
                engine_drag_torque_nm=-eng.friction_torque_nm(ep, w_e),
                model=self._clutch_model,
                clutch_stuck=r.clutch_locked,
                engine_full_load_nm=eng.full_load_torque_nm(ep, w_e),
                braking=cmd.brake_pct > 0.0,
            )
        self.tcu_out = out
        was = self.watchdog.tripped
        self.watchdog, self.inv_state = watchdog_step(self.watchdog, cfg.watchdog, t_s=t, dt_s=dt)
        if self.watchdog.tripped and not was:
            self.watchdog_trips.append(t)
        torque_cmd = self.watchdog.applied_nm if cfg.motor_enabled else 0.0
        throttle = cmd.throttle_pct * out.engine_torque_factor
        if out.engine_torque_limit_nm is not None:  # EMS torque intervention (up-shift)
            throttle = min(
                throttle,
                throttle_for_torque_pct(
                    self.vehicle.engine, r.engine_speed_rpm, out.engine_torque_limit_nm
                ),
            )
        if out.engine_torque_floor_nm is not None:  # (up-shift lock, rev-matched closing)
            throttle = max(
                throttle,
                throttle_for_torque_pct(
                    self.vehicle.engine, r.engine_speed_rpm, out.engine_torque_floor_nm
                ),
            )
        if out.engine_speed_target_rpm is not None:  # EMS speed control (rev matching)
            throttle = speed_control_throttle_pct(
                self.vehicle.engine, r.engine_speed_rpm, out.engine_speed_target_rpm
            )
        self.stop_start, engine_on, starter_nm = stop_start_step(
            self.stop_start,
            self.stop_start_params,
            vehicle_speed_kmh=r.vehicle_speed_kmh,
            brake_pct=cmd.brake_pct,
            throttle_pct=cmd.throttle_pct,
            gear_demand=cmd.gear_demand,
            engine_speed_rpm=r.engine_speed_rpm,
            dt_s=dt,
        )
        inputs = plant_inputs(
            throttle,
            out.clutch_position_pct,
            out.gear_request,
            torque_cmd,
            friction_brake_pct(self.vehicle, cmd.brake_pct, r.motor_torque_nm, cfg.brake_blending),
            self.grade_rad,
            engine_on,
            starter_nm,
        )
        if settle:  # start from the quasi-static state: no start-up shuffle
            self.state = self.plant.settle(self.state, inputs)
            self.stored_start_j = self.plant.stored_energy_j(self.state)
        self._stepper.step(inputs)
        self.k += 1
        r = self.readings = self._stepper.readings()
        self.energy.feed_tick(dt, cmd.brake_pct > 0.0, inputs.brake_pct, r)
        self._send_due()
        mp = self.vehicle.motor
        env = (
            mot.torque_limit_nm(mp, r.motor_speed_rpm * RAD_S_PER_RPM)
            if self.vehicle.driveline.motor_present and cfg.motor_enabled
            else 0.0
        )
        self.monitor.feed(
            t + dt,
            in_shift=out.shift_in_progress,
            gear_from=self.tcu.gear_from,
            gear_to=self.tcu.gear_target,
            output_torque_nm=r.output_shaft_torque_nm,
            vehicle_speed_m_s=r.vehicle_speed_kmh / 3.6,
            motor_torque_nm=r.motor_torque_nm,
            motor_envelope_nm=env,
            clutch_pct=out.clutch_position_pct,
            target_accel_m_s2=self.target_accel_m_s2,
        )
        if self.scenario.cycle is not None:
            err = abs(r.vehicle_speed_kmh - self.target_speed_kmh)
            self.speed_err_max_kmh = max(self.speed_err_max_kmh, err)
            self._speed_err_sq += err * err
            self._speed_err_n += 1
            if cmd.throttle_pct >= FULL_THROTTLE_PCT:
                self._full_throttle_until_s = t + FULL_THROTTLE_HOLD_S
            if r.vehicle_speed_kmh < self.target_speed_kmh and t < self._full_throttle_until_s:
                self.speed_err_power_limited_s += dt
            else:
                self.speed_err_max_followable_kmh = max(self.speed_err_max_followable_kmh, err)
        if self.time_0_100_s is None and r.vehicle_speed_kmh >= 100.0:
            self.time_0_100_s = r.time_s
        if self.trace is not None and self.k % self._trace_every == 0:
            self.trace.write(self.trace_row())

    def scenario_done(self) -> bool:
        """All passes driven, or the scenario's end condition met (e.g. 100 km/h + 2 s)."""
        if self.driver_state is None:
            return False
        return scenario_done(self.scenario, self.driver_state, self.t_s())

    @property
    def speed_err_rms_kmh(self) -> float:
        return math.sqrt(self._speed_err_sq / self._speed_err_n) if self._speed_err_n else 0.0

    # -------------------------------------------------------------- frames
    def records(self, names: Any = None) -> dict[str, Any]:
        """The typed records the rest-bus ECUs would send now (all, or those in ``names``)."""
        builders = self._builders
        return {n: builders[n]() for n in (names if names is not None else builders)}

    def _ems(self) -> dbc.EmsEngine:
        r = self.readings
        v = self.vehicle
        w_e = r.engine_speed_rpm * RAD_S_PER_RPM
        request = self.command.throttle_pct if self.command else 0.0
        return dbc.EmsEngine(
            engine_speed_rpm=max(0.0, r.engine_speed_rpm),
            ice_torque_nm=eng.estimated_torque_nm(v.engine, w_e, r.throttle_pct),
            throttle_pct=r.throttle_pct,
            idle_active=r.throttle_pct > request + 0.05,
            fuel_cut=not eng.combustion_on(v.engine, w_e, r.throttle_pct),
        )

    def _tcu(self) -> dbc.TcuClutchGear:
        r = self.readings
        out = self.tcu_out
        pos = out.clutch_position_pct if out else 0.0
        clutch = self.plant.clutch_state_at(r.clutch_locked, pos)
        return dbc.TcuClutchGear(
            shift_phase=dbc.ShiftPhase(out.shift_phase if out else 0),
            clutch_position_pct=pos,
            gear_selected=dbc.Gear(r.gear_engaged),
            gear_target=dbc.Gear(out.gear_target if out else r.gear_engaged),
            shift_in_progress=bool(out.shift_in_progress) if out else False,
            clutch_state=dbc.ClutchState(int(clutch)),
        )

    def _vcu(self) -> dbc.VcuVehicle:
        cmd = self.command
        return dbc.VcuVehicle(
            vehicle_speed_kmh=abs(self.readings.vehicle_speed_kmh),
            accel_pedal_pct=cmd.throttle_pct if cmd else 0.0,
            brake_pedal_pct=cmd.brake_pct if cmd else 0.0,
            brake_switch=bool(cmd and cmd.brake_pct > 0.5),
            motor_enable=self.cfg.motor_enabled and self.vehicle.driveline.motor_present,
        )

    def _inv(self) -> dbc.InvMotor:
        r = self.readings
        return dbc.InvMotor(
            motor_speed_rpm=r.motor_speed_rpm,
            motor_torque_nm=r.motor_torque_nm,
            state=self.inv_state,
            cmd_rejects=self.watchdog.rejects % 256,
        )

    def _bms(self) -> dbc.BmsStatus:
        r = self.readings
        p_dis, p_chg = bat.power_limits_w(self.vehicle.battery, self.state.battery.soc)
        return dbc.BmsStatus(
            voltage_v=r.battery_voltage_v,
            current_a=r.battery_current_a,
            soc_pct=r.soc_pct,
            discharge_limit_kw=p_dis / 1e3,
            charge_limit_kw=p_chg / 1e3,
        )

    def _record(self, name: str) -> Any:
        rec = self._builders[name]()
        over = self.wire_overrides.get(name) if self.wire_overrides else None
        return self._clamp(dataclasses.replace(rec, **over) if over else rec)

    def _pack_contract(self, name: str, t: float) -> can.Message:
        msg: can.Message = self.packer.pack(self._record(name), timestamp_s=t)
        return msg

    def _pack_mapped(self, name: str, t: float) -> can.Message:
        records = [self._record(src) for src in self.packer.sources(name)]
        msg: can.Message = self.packer.pack_records(name, records, timestamp_s=t)
        return msg

    def _due_at(self, k: int) -> tuple[str, ...]:
        """The messages due at tick ``k``, in the contract's order."""
        return tuple(m for m, n in self._period.items() if (k - self._offset[m]) % n == 0)

    def _send_due(self) -> None:
        sched = self._schedule
        due = sched[self.k % len(sched)] if sched is not None else self._due_at(self.k)
        if not due or self.bus is None or self.cfg.listen_only:
            return
        t = self.t_s()
        if self.send_first:
            self._pending.extend((name, self._pack(name, t)) for name in due)
            return
        for name in due:
            self._transmit(name, self._pack(name, t))

    def send_pending(self) -> None:
        """Send-first mode (:attr:`send_first`): send the frames packed at the end of the last
        tick. The loop calls it right after the clock's deadline, before any computation, so a
        frame leaves at its deadline whatever the tick then costs (it carries the state at
        that instant, computed in the tick before)."""
        pending = self._pending
        if pending:
            self._pending = []
            for name, msg in pending:
                self._transmit(name, msg)

    def _transmit(self, name: str, msg: can.Message) -> None:
        assert self.bus is not None
        try:
            self.bus.send(msg)
        except can.CanError as err:
            self.send_errors += 1
            if self.send_errors > 100:
                raise BusError(f"plant node: sending {name} failed repeatedly: {err}") from err
        else:
            self.sent[name] += 1
            if self._wall_ns is not None:
                now = self._wall_ns()
                last = self._last_send_ns.get(name)
                if last is not None:
                    self.send_periods_s.setdefault(name, []).append((now - last) * 1e-9)
                self._last_send_ns[name] = now

    # -------------------------------------------------------------- logs
    def trace_row(self) -> TraceRow:
        r = self.readings
        out = self.tcu_out
        st = self.mcu_status
        return TraceRow(
            time_s=r.time_s,
            vehicle_speed_kmh=r.vehicle_speed_kmh,
            target_speed_kmh=self.target_speed_kmh,
            engine_speed_rpm=r.engine_speed_rpm,
            motor_speed_rpm=r.motor_speed_rpm,
            gear=r.gear_engaged,
            gear_target=out.gear_target if out else 0,
            shift_phase=int(out.shift_phase) if out else 0,
            clutch_position_pct=out.clutch_position_pct if out else 0.0,
            clutch_locked=int(r.clutch_locked),
            throttle_pct=r.throttle_pct,
            brake_pct=self.command.brake_pct if self.command else 0.0,
            engine_torque_nm=r.engine_torque_nm,
            motor_torque_cmd_nm=self.watchdog.command_nm,
            motor_torque_nm=r.motor_torque_nm,
            output_shaft_torque_nm=r.output_shaft_torque_nm,
            gearbox_output_torque_nm=r.gearbox_output_torque_nm,
            drive_shaft_torque_nm=r.drive_shaft_torque_nm,
            soc_pct=r.soc_pct,
            battery_voltage_v=r.battery_voltage_v,
            battery_current_a=r.battery_current_a,
            fuel_g=r.fuel_g,
            distance_m=r.distance_m,
            inverter_state=int(self.inv_state),
            mcu_mode=self.mcu_mode,
            mcu_fault_word=st.fault_word if st else 0,
        )
