"""Where the ECU node meets the bus for its services: XCP on CAN and UDS on CAN (ISO-TP).

The protocol logic is pure (:mod:`ecu_sim.xcp`, :mod:`ecu_sim.uds`, :mod:`ecu_sim.dtc`);
this glue routes the frames of the service identifiers (:data:`dbc.services.SERVICE_IDS`) to
them and turns their packets into frames: an XCP command is one frame (XCP on CAN, no
header), a UDS message goes through can-isotp's :class:`isotp.TransportLayerLogic` (not
threaded: :meth:`EcuServices.poll` runs it from the node's tick). After each controller step
:meth:`EcuServices.after_step` writes the measurement RAM, runs the DTC tests and returns the
DAQ packets of event channel 0.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from dbc.services import SERVICE_IDS, Frame, ServiceIds, service_frame
from ecu_sim.calibration import CalibrationPage
from ecu_sim.controller import ControllerState
from ecu_sim.dtc import FaultMemory, Snapshot
from ecu_sim.measurements import measurement_image
from ecu_sim.signals import ControllerInputs, ControllerOutputs
from ecu_sim.uds import SOFTWARE_VERSION, LiveValues, UdsServer
from ecu_sim.xcp.memory import EcuMemory
from ecu_sim.xcp.slave import XcpSlave

if TYPE_CHECKING:
    import isotp

__all__ = ["EcuServices", "ServicesConfig"]

_LOG = logging.getLogger("ecu_sim.services")
#: event channel of the controller step
STEP_EVENT = 0


@dataclass(frozen=True)
class ServicesConfig:
    """Which services the node offers, on which identifiers."""

    xcp: bool = False
    uds: bool = False
    ids: ServiceIds = SERVICE_IDS
    #: consecutive failing steps that confirm a DTC
    confirm_steps: int = 5


class EcuServices:
    """XCP slave, fault memory and UDS server of one ECU node."""

    def __init__(self, page: CalibrationPage, config: ServicesConfig) -> None:
        self.cfg = config
        self.page = page
        self.memory = EcuMemory(
            page,
            strings={"ascii": SOFTWARE_VERSION.encode("ascii"), "a2l_name": b"mcu"},
        )
        self.xcp = XcpSlave(self.memory) if config.xcp else None
        self.faults = FaultMemory(confirm_steps=config.confirm_steps)
        self.live = LiveValues()
        self.uds = UdsServer(self.faults, page, lambda: self.live) if config.uds else None
        self._isotp_rx: deque[Any] = deque()
        self._out: list[Frame] = []
        self._now_s = 0.0
        self._tp: isotp.TransportLayerLogic | None = None
        if self.uds is not None:
            import isotp  # the [diag] extra: only a node with UDS needs it

            self._isotp = isotp
            self._tp = isotp.TransportLayerLogic(
                rxfn=self._tp_rx,
                txfn=self._tp_tx,
                address=isotp.Address(
                    isotp.AddressingMode.Normal_11bits,
                    rxid=config.ids.uds_request,
                    txid=config.ids.uds_response,
                ),
                # N_Bs / N_Cr timers 5 s, not ISO 15765's 1 s: the emulator may run in slow
                # motion (--speed) and answers at its tick; a tester is never that slow
                params={
                    "tx_padding": 0xCC,
                    "blocking_send": False,
                    "stmin": 0,
                    "rx_flowcontrol_timeout": 5000,
                    "rx_consecutive_frame_timeout": 5000,
                },
            )
        self.frames = {"xcp_rx": 0, "xcp_tx": 0, "uds_rx": 0, "uds_tx": 0}
        self._logged = 0

    @property
    def answers(self) -> bool:
        """True when the node answers requests (XCP or UDS), not only keeps its DTCs."""
        return self.xcp is not None or self.uds is not None

    # ------------------------------------------------------------------ routing
    def accepts(self, msg: Any) -> bool:
        """True for a frame of one of the services this node offers."""
        if getattr(msg, "is_extended_id", False) or getattr(msg, "is_error_frame", False):
            return False
        i = msg.arbitration_id
        ids = self.cfg.ids
        if self.xcp is not None and i == ids.xcp_cro:
            return True
        return self.uds is not None and i in (ids.uds_request, ids.uds_functional)

    def on_frame(self, msg: Any, t_s: float) -> list[Frame]:
        """Handle one service frame; the frames to send back now."""
        self._now_s = t_s
        if self.xcp is not None and msg.arbitration_id == self.cfg.ids.xcp_cro:
            self.frames["xcp_rx"] += 1
            out = self._xcp_frames(self.xcp.handle(bytes(msg.data), t_s))
            self._log_writes()
            return out
        self.frames["uds_rx"] += 1
        if msg.arbitration_id == self.cfg.ids.uds_functional:
            # a functional request is a single frame; answer it as a physical one
            data = bytes(msg.data)
            n = data[0] & 0x0F if data and data[0] >> 4 == 0 else 0
            if self.uds is not None and 0 < n <= 7:
                resp = self.uds.handle(data[1 : 1 + n], t_s)
                if resp is not None and self._tp is not None:
                    self._tp.send(resp)
            return self.poll(t_s)
        self._isotp_rx.append(
            self._isotp.CanMessage(
                arbitration_id=msg.arbitration_id, data=bytes(msg.data), dlc=msg.dlc
            )
        )
        return self.poll(t_s)

    def poll(self, t_s: float) -> list[Frame]:
        """Run the ISO-TP layer: complete requests go to the UDS server; frames to send."""
        self._now_s = t_s
        if self._tp is None or self.uds is None:
            return []
        self._tp.process()
        while self._tp.available():
            req = self._tp.recv()
            if req is None:
                break
            resp = self.uds.handle(bytes(req), t_s)
            if resp is not None:
                self._tp.send(resp)
            self._tp.process()
        out, self._out = self._out, []
        return out

    def after_step(
        self,
        t_s: float,
        steps: int,
        state: ControllerState,
        inputs: ControllerInputs,
        outputs: ControllerOutputs,
    ) -> list[Frame]:
        """Measurement RAM, DTC tests and DAQ of one controller step; frames to send."""
        self.memory.ram = measurement_image(steps, t_s, state, inputs, outputs)
        self.live = LiveValues(
            time_s=t_s,
            vehicle_speed_kmh=_finite(inputs.vehicle_speed_kmh),
            motor_speed_rpm=_finite(inputs.motor_speed_rpm),
            torque_cmd_nm=outputs.torque_cmd_nm,
            mode=int(outputs.mode),
            fault_word=outputs.fault_word,
        )
        snap = Snapshot(
            t_s,
            self.live.vehicle_speed_kmh,
            self.live.motor_speed_rpm,
            outputs.torque_cmd_nm,
            int(outputs.mode),
            outputs.fault_word,
        )
        for dtc, old, new in self.faults.update(
            t_s, outputs.detected_fault_word, outputs.mode, snap
        ):
            if not old & 0x01 and new & 0x01:
                _LOG.info("t=%.3fs DTC %s %s set, status 0x%02X", t_s, dtc.sae, dtc.name, new)
        if self.xcp is None:
            return []
        return self._xcp_frames(self.xcp.event(STEP_EVENT))

    # ------------------------------------------------------------------ frames
    def _xcp_frames(self, packets: list[bytes]) -> list[Frame]:
        self.frames["xcp_tx"] += len(packets)
        return [service_frame(self.cfg.ids.xcp_dto, p) for p in packets]

    def _tp_rx(self, timeout_s: float = 0.0) -> Any:  # never blocks
        return self._isotp_rx.popleft() if self._isotp_rx else None

    def _tp_tx(self, msg: Any) -> None:
        self.frames["uds_tx"] += 1
        self._out.append(service_frame(msg.arbitration_id, bytes(msg.data), self._now_s))

    def _log_writes(self) -> None:
        for w in self.page.log[self._logged :]:
            _LOG.info("calibration %s", w.describe())
        self._logged = len(self.page.log)

    def summary(self) -> dict[str, Any]:
        """What the services did (for the run summary)."""
        out: dict[str, Any] = {"frames": dict(self.frames)}
        if self.xcp is not None:
            out["xcp"] = dict(self.xcp.stats)
        out["calibration_writes"] = [w.describe() for w in self.page.log]
        out["dtcs"] = {
            r.dtc.sae: f"0x{r.status:02X}" for r in self.faults.records.values() if r.status & 0x2F
        }
        if self.uds is not None:
            out["uds"] = dict(self.uds.stats)
        return out


def _finite(x: float) -> float:
    return x if x == x and abs(x) != float("inf") else 0.0
