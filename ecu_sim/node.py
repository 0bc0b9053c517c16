"""The motor-controller ECU as a CAN node: decode, supervise, step the controller, encode.

The controller core (:mod:`ecu_sim.controller`) is pure; this node owns everything around
it: the contract's parser (E2E checks), the timeout supervisor (ages passed to the core as
data), the packer (counters and CRCs). The bus is injected (duck-typed ``recv``/``send``), the
time is passed in, so the node runs the same on the virtual clock, the wall clock, a virtual
bus or SocketCAN.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Protocol

import dbc
from ecu_sim.calibration import CalibrationPage
from ecu_sim.controller import ControllerInputs, ControllerOutputs, initial_state, step
from ecu_sim.params import ControllerParams
from ecu_sim.services import EcuServices, ServicesConfig
from ecu_sim.signals import ClutchState, InverterState, ShiftPhase

__all__ = ["SOURCE_OF", "EcuNode", "EcuNodeConfig"]

#: Which source group of the controller each received record feeds.
SOURCE_OF: dict[type[dbc.Record], str] = {
    dbc.EmsEngine: "engine",
    dbc.TcuClutchGear: "transmission",
    dbc.VcuVehicle: "vehicle",
    dbc.InvMotor: "inverter",
    dbc.BmsStatus: "battery",
}

_E2E = {dbc.RejectReason.CRC_MISMATCH}
_COUNTER = {dbc.RejectReason.COUNTER_JUMP, dbc.RejectReason.COUNTER_INVALID}
_BAD = {dbc.RejectReason.WRONG_DLC, dbc.RejectReason.OUT_OF_RANGE, dbc.RejectReason.DECODE_ERROR}


class BusLike(Protocol):
    def recv(self, timeout: float | None = ...) -> Any: ...
    def send(self, msg: Any, timeout: float | None = ...) -> None: ...


@dataclass(frozen=True)
class EcuNodeConfig:
    params: ControllerParams = field(default_factory=ControllerParams)
    #: ECU task period; default: the cycle time of the torque command in the contract
    step_s: float | None = None
    node: str = "MCU"
    #: XCP slave / UDS server (``ecu_sim.services``); none by default
    services: ServicesConfig | None = None


class EcuNode:
    """The MCU on a bus. Call :meth:`tick` with the current time as often as you like
    (every base tick); the controller steps at its task period."""

    def __init__(
        self,
        bus: BusLike | None,
        *,
        config: EcuNodeConfig | None = None,
        contract: dbc.Contract | None = None,
    ) -> None:
        self.cfg = config or EcuNodeConfig()
        self.contract = contract or dbc.load_contract()
        self.bus = bus
        node = self.cfg.node
        self.parser = dbc.Parser(node, contract=self.contract)
        self.supervisor = dbc.Supervisor(node, contract=self.contract)
        self.packer = dbc.Packer(node, contract=self.contract)
        self._cmd_msg = dbc.TorqueCmd.MESSAGE
        self._status_msg = dbc.McuStatus.MESSAGE
        self.step_s = self.cfg.step_s or self.contract.cycle_time_s(self._cmd_msg)
        self.status_s = self.contract.cycle_time_s(self._status_msg)
        self.state = initial_state()
        self.outputs: ControllerOutputs | None = None
        #: the calibration the controller uses, step by step (XCP writes land here)
        self.page = CalibrationPage(self.cfg.params)
        self.services = (
            EcuServices(self.page, self.cfg.services) if self.cfg.services is not None else None
        )
        self.latest: dict[type, Any] = {}
        self._e2e: set[str] = set()
        self._counter: set[str] = set()
        self._bad: set[str] = set()
        self._next_step_s = 0.0
        self._next_status_s = 0.0
        self.sent: Counter[str] = Counter()
        self.steps = 0

    # ---------------------------------------------------------------- rx
    def receive(self, msg: Any, now_s: float) -> None:
        if self.services is not None and self.services.accepts(msg):
            self._send_raw(self.services.on_frame(msg, now_s))
            return
        res = self.parser.parse(msg)
        self.supervisor.observe(res, now_s)
        if isinstance(res, dbc.Accepted):
            self.latest[type(res.record)] = res.record
            return
        if res.message is None:
            return
        group = SOURCE_OF.get(dbc.record_type(res.message))
        if group is None:
            return
        if res.reason in _E2E:
            self._e2e.add(group)
        elif res.reason in _COUNTER:
            self._counter.add(group)
        elif res.reason in _BAD:
            self._bad.add(group)

    def drain(self, now_s: float) -> None:
        if self.bus is None:
            return
        while (msg := self.bus.recv(0.0)) is not None:
            self.receive(msg, now_s)
        if self.services is not None:
            self._send_raw(self.services.poll(now_s))

    def service(self, now_s: float) -> None:
        """Between task times: answer service requests (XCP, UDS) without stepping."""
        self.drain(now_s)

    @property
    def params(self) -> ControllerParams:
        """The calibration of the next controller step."""
        return self.page.params

    # ---------------------------------------------------------------- controller
    def inputs(self, now_s: float) -> ControllerInputs:
        """The controller inputs from the latest valid records and their ages."""
        nan = math.nan
        ems = self.latest.get(dbc.EmsEngine)
        tcu = self.latest.get(dbc.TcuClutchGear)
        vcu = self.latest.get(dbc.VcuVehicle)
        inv = self.latest.get(dbc.InvMotor)
        bms = self.latest.get(dbc.BmsStatus)
        ages: dict[str, float] = {}
        for cls, group in SOURCE_OF.items():
            last = self.supervisor.last_accepted_s(cls.MESSAGE)
            ages[group] = math.inf if last is None else max(0.0, now_s - last)
        return ControllerInputs(
            clutch_position_pct=tcu.clutch_position_pct if tcu else nan,
            gear_selected=int(tcu.gear_selected) if tcu else 15,
            gear_target=int(tcu.gear_target) if tcu else 15,
            shift_in_progress=bool(tcu.shift_in_progress) if tcu else False,
            shift_phase=ShiftPhase(int(tcu.shift_phase)) if tcu else ShiftPhase.IDLE,
            clutch_state=ClutchState(int(tcu.clutch_state)) if tcu else ClutchState.LOCKED,
            engine_speed_rpm=ems.engine_speed_rpm if ems else nan,
            ice_torque_nm=ems.ice_torque_nm if ems else nan,
            throttle_pct=ems.throttle_pct if ems else nan,
            idle_active=bool(ems.idle_active) if ems else False,
            motor_speed_rpm=inv.motor_speed_rpm if inv else nan,
            motor_torque_nm=inv.motor_torque_nm if inv else nan,
            inverter_state=InverterState(int(inv.state)) if inv else InverterState.OFF,
            vehicle_speed_kmh=vcu.vehicle_speed_kmh if vcu else nan,
            accel_pedal_pct=vcu.accel_pedal_pct if vcu else nan,
            brake_pedal_pct=vcu.brake_pedal_pct if vcu else nan,
            brake_switch=bool(vcu.brake_switch) if vcu else False,
            motor_enable=bool(vcu.motor_enable) if vcu else False,
            battery_voltage_v=bms.voltage_v if bms else nan,
            battery_current_a=bms.current_a if bms else nan,
            soc_pct=bms.soc_pct if bms else nan,
            discharge_limit_kw=bms.discharge_limit_kw if bms else 0.0,
            charge_limit_kw=bms.charge_limit_kw if bms else 0.0,
            ages_s=ages,
            e2e_errors=frozenset(self._e2e),
            e2e_counter_errors=frozenset(self._counter),
            bad_frames=frozenset(self._bad),
        )

    def tick(self, now_s: float) -> None:
        """At the ECU's task times: drain rx, step the controller, send what is due.

        Between task times nothing happens (the frames wait in the receive queue, as in a
        CAN controller's mailboxes), so calling this every base tick costs next to nothing;
        a node with XCP or UDS drains at every call, to answer without waiting for
        the task (the controller still reads its inputs at task times only).
        """
        eps = 1e-9
        if self.services is not None and self.services.answers:
            # a node with XCP or UDS answers requests at every call, not only at task times
            self.drain(now_s)
        if now_s + eps < self._next_step_s and (
            self.outputs is None or now_s + eps < self._next_status_s
        ):
            return
        self.drain(now_s)
        if now_s + eps >= self._next_step_s:
            u = self.inputs(now_s)
            self._e2e.clear()
            self._counter.clear()
            self._bad.clear()
            self.state, self.outputs = step(self.state, u, self.step_s, self.page.params)
            self.steps += 1
            if self.services is not None:
                self._send_raw(
                    self.services.after_step(now_s, self.steps, self.state, u, self.outputs)
                )
            self._next_step_s += self.step_s
            o = self.outputs
            self._send(
                dbc.TorqueCmd(
                    torque_nm=o.torque_cmd_nm, enable=o.enable, mode=dbc.McuMode(int(o.mode))
                ),
                now_s,
            )
        if self.outputs is not None and now_s + eps >= self._next_status_s:
            self._next_status_s += self.status_s
            o = self.outputs
            self._send(
                dbc.McuStatus(
                    fault_word=o.fault_word,
                    active_fault=dbc.McuFault(int(o.active_fault)),
                    torque_avail_nm=min(max(o.torque_avail_nm, 0.0), 100.0),
                    fill_active=o.fill_active,
                    anti_jerk_active=o.antijerk_active,
                    safe_state=o.safe_state,
                ),
                now_s,
            )

    def _send_raw(self, frames: list[Any]) -> None:
        if self.bus is not None:
            for m in frames:
                self.bus.send(m)

    def _send(self, record: Any, now_s: float) -> None:
        msg = self.packer.pack(record, timestamp_s=now_s)
        if self.bus is not None:
            self.bus.send(msg)
        self.sent[type(record).MESSAGE] += 1
