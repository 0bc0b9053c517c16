"""The controller's measurable variables: one table, one RAM image per controller step.

Each :class:`Measurement` names a variable of the step (an input, an output or a state
field), its ASAM type, unit, limits and address; :func:`measurement_image` writes the image
the XCP slave reads (UPLOAD, DAQ) and the A2L generator describes (MEASUREMENT). Integer
flags and enums are stored as their codes. Little-endian from :data:`MEAS_BASE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu_sim.calibration import AsamType, unit_of
from ecu_sim.controller import ControllerState
from ecu_sim.signals import ControllerInputs, ControllerOutputs

__all__ = ["MEASUREMENTS", "MEAS_BASE", "Measurement", "measurement", "measurement_image"]

#: Start address of the measurement RAM in the ECU's address space.
MEAS_BASE = 0x0002_0000


@dataclass(frozen=True)
class Measurement:
    """One measurable variable.

    Attributes
    ----------
    name:
        A2L MEASUREMENT name.
    source, attr:
        Where the value comes from: ``"out"`` (ControllerOutputs), ``"in"``
        (ControllerInputs), ``"state"`` (ControllerState) or ``"node"`` (``step_counter``,
        ``time_s``), and the attribute.
    asam_type, lower, upper:
        Data type and physical limits.
    address:
        Address in the measurement RAM.
    description:
        For the A2L.
    """

    name: str
    source: str
    attr: str
    asam_type: AsamType
    lower: float
    upper: float
    address: int
    description: str

    @property
    def unit(self) -> str:
        return unit_of(self.attr)


_F, _B, _W, _L = AsamType.FLOAT32_IEEE, AsamType.UBYTE, AsamType.UWORD, AsamType.ULONG

#: (source, attr, type, lower, upper, description); names are ``<attr>``.
_TABLE: tuple[tuple[str, str, AsamType, float, float, str], ...] = (
    ("node", "step_counter", _L, 0, 4294967295, "controller steps since power-up"),
    ("node", "time_s", _F, 0, 1e7, "time of the step"),
    ("out", "torque_cmd_nm", _F, -100, 100, "torque command after every limit"),
    ("out", "demand_nm", _F, -200, 200, "total demand before the output limits"),
    ("out", "fill_target_nm", _F, -200, 200, "torque-fill target"),
    ("out", "damping_nm", _F, -200, 200, "anti-jerk damping torque"),
    ("out", "torque_avail_nm", _F, 0, 200, "positive torque available"),
    ("out", "mode", _B, 0, 7, "MCU_Mode code"),
    ("out", "active_fault", _B, 0, 9, "MCU_ActiveFault code"),
    ("out", "fault_word", _W, 0, 511, "fault word (bit i = fault i+1)"),
    ("out", "limit_reason", _B, 0, 6, "last output-chain stage that changed the demand"),
    ("out", "fill_active", _B, 0, 1, "torque fill active"),
    ("out", "antijerk_active", _B, 0, 1, "active damping active"),
    ("out", "safe_state", _B, 0, 1, "SAFE_RAMP or SAFE"),
    ("in", "vehicle_speed_kmh", _F, 0, 300, "vehicle speed (VCU_Vehicle)"),
    ("in", "motor_speed_rpm", _F, -10000, 10000, "motor speed (INV_Motor)"),
    ("in", "engine_speed_rpm", _F, 0, 10000, "engine speed (EMS_Engine)"),
    ("in", "clutch_position_pct", _F, 0, 100, "clutch release travel (TCU_ClutchGear)"),
    ("in", "gear_selected", _B, 0, 15, "selected gear code"),
    ("in", "soc_pct", _F, 0, 100, "state of charge (BMS_Status)"),
    ("state", "valid_steps", _W, 0, 65535, "fault-free steps in the safe state"),
    ("state", "latched_fault_word", _W, 0, 511, "faults latched since the safe state"),
)


def _layout() -> tuple[Measurement, ...]:
    out: list[Measurement] = []
    address = MEAS_BASE
    for source, attr, t, lo, hi, text in _TABLE:
        address += -address % t.size
        out.append(Measurement(attr, source, attr, t, lo, hi, address, text))
        address += t.size
    return tuple(out)


#: Every measurement, with its address.
MEASUREMENTS: tuple[Measurement, ...] = _layout()
#: Size of the measurement RAM in bytes.
MEAS_SIZE = MEASUREMENTS[-1].address + MEASUREMENTS[-1].asam_type.size - MEAS_BASE
_BY_NAME = {m.name: m for m in MEASUREMENTS}


def measurement(name: str) -> Measurement:
    """The measurement called ``name`` (KeyError naming it otherwise)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no measurement {name!r}") from None


def _encode(m: Measurement, value: object) -> bytes:
    if m.asam_type is AsamType.FLOAT32_IEEE:
        v = float(value)  # type: ignore[arg-type]
        return m.asam_type.pack(v if math.isfinite(v) else math.nan)
    number = float(value) if not isinstance(value, bool) else int(value)  # type: ignore[arg-type]
    if not math.isfinite(number):
        number = 0
    top = (1 << (8 * m.asam_type.size)) - 1
    return m.asam_type.pack(min(max(int(number), 0), top))


def measurement_image(
    step_counter: int,
    time_s: float,
    state: ControllerState,
    inputs: ControllerInputs | None,
    outputs: ControllerOutputs | None,
) -> bytes:
    """The measurement RAM after one controller step (zeros for what is not there yet)."""
    buf = bytearray(MEAS_SIZE)
    node = {"step_counter": step_counter, "time_s": time_s}
    sources: dict[str, object] = {"out": outputs, "in": inputs, "state": state}
    for m in MEASUREMENTS:
        if m.source == "node":
            value: object = node[m.attr]
        else:
            src = sources[m.source]
            if src is None:
                continue
            value = getattr(src, m.attr)
        off = m.address - MEAS_BASE
        buf[off : off + m.asam_type.size] = _encode(m, value)
    return bytes(buf)
