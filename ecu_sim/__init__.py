"""Motor-controller ECU emulator: pure controller core and its CAN node.

The core (``params``, ``signals``, ``diagnostics``, ``limits``, ``fill``, ``antijerk``,
``modes``, ``controller``) is a pure function ``step(state, inputs, dt_s, params) ->
(state, outputs)`` on frozen dataclasses; it imports nothing of the bus, the clock or the
bench.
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
