"""Motor-controller ECU emulator: pure controller core and its CAN node.

The core (``params``, ``signals``, ``diagnostics``, ``limits``, ``fill``, ``antijerk``,
``modes``, ``controller``) is a pure function ``step(state, inputs, dt_s, params) ->
(state, outputs)`` on frozen dataclasses; it imports nothing of the bus, the clock or the
bench.

Around it, for the ECU as a bench sees one: ``calibration`` (the calibration page, one
definition per parameter), ``measurements`` (the measurement RAM), ``xcp`` (XCP slave, pure),
``dtc`` (fault memory, ISO 14229 status bits), ``uds`` (UDS server, pure), ``a2l`` (the A2L
from the same tables), and the glue to the bus: ``node`` (the contract) and ``services``
(XCP and UDS frames, ISO-TP).
"""

from ecu_sim.controller import ControllerState, initial_state, step
from ecu_sim.params import ControllerParams
from ecu_sim.signals import (
    ClutchState,
    ControllerInputs,
    ControllerOutputs,
    Fault,
    Gear,
    InverterState,
    LimitReason,
    Mode,
    ShiftPhase,
    fault_bit,
)

__all__ = [
    "ClutchState",
    "ControllerInputs",
    "ControllerOutputs",
    "ControllerParams",
    "ControllerState",
    "Fault",
    "Gear",
    "InverterState",
    "LimitReason",
    "Mode",
    "ShiftPhase",
    "fault_bit",
    "initial_state",
    "step",
]
