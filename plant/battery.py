"""96 V traction battery: open-circuit voltage plus series resistance, coulomb counting.

The paper states only the 96 V system voltage (Table 3). The pack is modelled as the usual
zero-order equivalent circuit of HEV studies (ADVISOR's ``ess`` 'Rint' model): an open-circuit
voltage ``V_oc(SOC)`` behind an internal resistance ``R``. For a requested terminal power
``P`` (positive = discharge) the current solves ``P = V_oc I - R I^2``::

    I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R) = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P))

(the second form is used: no cancellation at small ``P``). The largest power the circuit can
deliver is ``V_oc^2 / (4 R)`` at ``I = V_oc / (2 R)``. A battery-management layer limits the
power to :func:`power_limits_w` (current and power limits, tapering to zero at the SOC window
edges); a request beyond the limits is clamped and flagged, never raised. SOC by coulomb
counting with unit coulombic efficiency, ``dSOC/dt = -I / (3600 C_Ah)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.maps import Table1D

__all__ = [
    "BatteryParams",
    "BatteryReading",
    "BatteryState",
    "battery_step",
    "battery_step_at",
    "open_circuit_voltage_v",
    "power_limits_at_w",
    "power_limits_w",
]


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """Pack parameters.

    Attributes
    ----------
    nominal_voltage_v:
        Nameplate voltage (Table 3: 96 V); informative, the model uses the OCV table.
    capacity_ah:
        Usable charge capacity between SOC 0 and 1.
    internal_resistance_ohm:
        Series resistance ``R`` of the pack (cells, busbars, contactors).
    open_circuit_voltage:
        SOC (0..1) -> pack open-circuit voltage (V).
    soc_min, soc_max:
        Operating window: discharge is blocked below ``soc_min``, charge above ``soc_max``.
    soc_initial:
        SOC a new plant state starts with.
    soc_taper_band:
        Width of the SOC band inside the window edges over which the power limits taper
        linearly to zero.
    discharge_current_max_a, charge_current_max_a:
        Current limits (magnitudes).
    discharge_power_max_w, charge_power_max_w:
        Terminal power limits (magnitudes).
    """

    nominal_voltage_v: float
    capacity_ah: float
    internal_resistance_ohm: float
    open_circuit_voltage: Table1D
    soc_min: float
    soc_max: float
    soc_initial: float
    soc_taper_band: float
    discharge_current_max_a: float
    charge_current_max_a: float
    discharge_power_max_w: float
    charge_power_max_w: float


@dataclass(frozen=True, slots=True)
class BatteryState:
    """Battery state: state of charge (0..1)."""

    soc: float


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """Terminal quantities over one step.

    Attributes
    ----------
    voltage_v, current_a, power_w:
        Terminal voltage, current and power (positive = discharge); ``power_w`` is what was
        delivered after limiting, ``= voltage_v * current_a``.
    limited:
        The requested power was outside :func:`power_limits_w` and was clamped.
    """

    voltage_v: float
    current_a: float
    power_w: float
    limited: bool


def open_circuit_voltage_v(p: BatteryParams, soc: float) -> float:
    """Pack open-circuit voltage (V) at ``soc`` (table clamped at its ends)."""
    return p.open_circuit_voltage(soc)


def power_limits_at_w(p: BatteryParams, soc: float, v_oc: float) -> tuple[float, float]:
    """:func:`power_limits_w` with the open-circuit voltage ``v_oc`` at ``soc`` given."""
    r = p.internal_resistance_ohm
    i_d = p.discharge_current_max_a
    i_peak = v_oc / (2.0 * r)  # current of the largest deliverable power
    i_d = min(i_d, i_peak)
    dis = v_oc * i_d - r * i_d * i_d
    dis = min(dis, p.discharge_power_max_w)
    i_c = p.charge_current_max_a
    chg = v_oc * i_c + r * i_c * i_c
    chg = min(chg, p.charge_power_max_w)
    band = p.soc_taper_band
    f_d = (soc - p.soc_min) / band
    f_c = (p.soc_max - soc) / band
    f_d = 0.0 if f_d < 0.0 else (1.0 if f_d > 1.0 else f_d)
    f_c = 0.0 if f_c < 0.0 else (1.0 if f_c > 1.0 else f_c)
    return dis * f_d, chg * f_c


def power_limits_w(p: BatteryParams, soc: float) -> tuple[float, float]:
    """Allowed terminal power ``(discharge_w, charge_w)``, both magnitudes ``>= 0``.

    Each is the smaller of the power limit and the power at the current limit (discharge
    also never beyond ``V_oc^2 / 4R``), times a linear taper from 1 at
    ``soc_taper_band`` inside the window edge to 0 at ``soc_min`` (discharge) or ``soc_max``
    (charge).
    """
    return power_limits_at_w(p, soc, p.open_circuit_voltage(soc))


def battery_step(
    p: BatteryParams, state: BatteryState, power_w: float, dt_s: float
) -> tuple[BatteryState, BatteryReading]:
    """Deliver ``power_w`` (positive = discharge) for ``dt_s``; coulomb-count the SOC.

    The power is clamped to :func:`power_limits_w` at the SOC at the start of the step
    (``limited`` is set when that happens); the current then solves ``P = V_oc I - R I^2``
    exactly and the SOC changes by ``-I dt / (3600 C)``, clamped to 0..1.
    """
    soc = state.soc
    v_oc = p.open_circuit_voltage(soc)
    dis, chg = power_limits_at_w(p, soc, v_oc)
    soc, voltage, current, power_w, limited = battery_step_at(p, soc, v_oc, dis, chg, power_w, dt_s)
    return BatteryState(soc), BatteryReading(voltage, current, power_w, limited)


def battery_step_at(
    p: BatteryParams,
    soc: float,
    v_oc: float,
    discharge_limit_w: float,
    charge_limit_w: float,
    power_w: float,
    dt_s: float,
) -> tuple[float, float, float, float, bool]:
    """:func:`battery_step` on plain numbers, with the OCV and the limits at ``soc`` given.

    Returns
    -------
    (soc, voltage_v, current_a, power_w, limited)
        The SOC after the step and the terminal quantities (see :class:`BatteryReading`).
    """
    limited = False
    if power_w > discharge_limit_w:
        power_w, limited = discharge_limit_w, True
    elif power_w < -charge_limit_w:
        power_w, limited = -charge_limit_w, True
    elif power_w != power_w:  # NaN request: deliver nothing, flag it
        power_w, limited = 0.0, True
    r = p.internal_resistance_ohm
    disc = v_oc * v_oc - 4.0 * r * power_w
    current = 2.0 * power_w / (v_oc + math.sqrt(disc if disc > 0.0 else 0.0))
    soc -= current * dt_s / (3600.0 * p.capacity_ah)
    soc = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
    return soc, v_oc - r * current, current, power_w, limited
