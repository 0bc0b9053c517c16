"""Energy bookkeeping of a closed-loop run: regeneration, friction brakes, battery, fuel.

:class:`EnergyMeter` is fed once per plant tick by the plant node with what the plant held
over that tick and returns, at the end, the figures the run summary reports
(:meth:`EnergyMeter.report`):

* ``regen_braking_j``: mechanical energy the motor took while the driver braked;
  ``motor_generated_j``: all of it (braking and SOC-window charging);
* ``friction_brake_j``: what the friction brakes dissipated, ``T_brake |omega_w| dt``;
* ``battery_chemical_j``: ``int V_oc I dt`` (positive = taken from the battery), so the
  stored energy changed by ``-battery_chemical_j``;
* the engine's mean marginal efficiency ``eta_m = sum(P_e dt) / sum(LHV dm_marg)`` over the
  firing ticks, where ``dm_marg = (dm/dT) T_e dt`` is the fuel the map charges for the torque
  at the margin (``dm/dT`` a central difference of the fuel map, +-2 Nm): the efficiency at
  which the engine would have produced (or saved) a little more or less work;
* the generating efficiency ``eta_g`` = electrical energy the motor delivered to the pack's
  terminals (with an accessory load, the DC/DC's draw taken off the terminal power first:
  :mod:`plant.accessories`) per mechanical energy the motor took, over the run (0.85 if it
  never generated). On the conventional car with an accessory load, ``P_e`` is the crank's
  net work (the alternator's torque taken off).

SOC-corrected fuel (:meth:`soc_corrected_fuel_g`): the battery's stored-energy change is
converted to the fuel the engine would have burnt to make it through the motor,
``m_corr = m + E_chem / (eta_m eta_g LHV)`` (``E_chem`` > 0 when the battery was drained: the
car owes that fuel; < 0 when it was charged: the fuel is credited).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from plant import engine as eng
from plant.accessories import hv_load_w
from plant.units import RAD_S_PER_RPM
from plant.vehicle import Vehicle

__all__ = ["EnergyMeter", "EnergyReport", "friction_brake_pct"]

#: generating efficiency used when the motor never generated in the run
DEFAULT_GENERATING_EFFICIENCY = 0.85
_DT_NM = 2.0


@dataclass(frozen=True)
class EnergyReport:
    """End-of-run energy figures (J unless named otherwise)."""

    regen_braking_j: float
    motor_generated_j: float
    motor_motoring_j: float
    friction_brake_j: float
    battery_chemical_j: float
    engine_work_j: float
    engine_marginal_efficiency: float | None
    generating_efficiency: float
    fuel_correction_g: float


def friction_brake_pct(
    vehicle: Vehicle, request_pct: float, motor_torque_nm: float, blending: bool = True
) -> float:
    """ESC emulation, series brake blending: the friction brakes apply the driver's brake
    request less what the motor regenerates at the wheels (its actual torque times the final
    drive), so the car decelerates as asked whatever the motor takes (``blending`` off: the
    whole request)."""
    if not blending or request_pct <= 0.0:
        return request_pct
    regen_wheel_nm = max(0.0, -motor_torque_nm) * vehicle.driveline.final_drive_ratio
    per_pct = vehicle.road.brake_torque_max_nm / 100.0
    return max(0.0, request_pct - regen_wheel_nm / per_pct) if per_pct > 0 else request_pct


class EnergyMeter:
    """Accumulates the energy figures of one run (see the module docstring)."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        #: the DC/DC's draw on the pack (accessory load, W): not the motor's
        self._accessory_hv_w = hv_load_w(vehicle.accessories, vehicle.motor_present)
        self.regen_braking_j = 0.0
        self.motor_generated_j = 0.0
        self.motor_motoring_j = 0.0
        self.friction_brake_j = 0.0
        self.battery_chemical_j = 0.0
        self.battery_charged_j = 0.0
        self.engine_work_j = 0.0
        self._marginal_fuel_j = 0.0
        self._marginal_work_j = 0.0
        # the constants of the per-tick sums, looked up once
        self._brake_max_nm = vehicle.road.brake_torque_max_nm
        self._r_int_ohm = vehicle.battery.internal_resistance_ohm
        self._wheel_radius_m = vehicle.driveline.wheel_radius_m
        self._fuel_map = vehicle.engine.fuel_map
        self._lhv_j_g = vehicle.engine.fuel_lower_heating_value_j_g

    def feed_tick(self, dt_s: float, braking: bool, friction_brake_pct: float, r: Any) -> None:
        """:meth:`feed` from the plant's readings ``r`` after the tick
        (:class:`plant.readings.Readings`)."""
        rpm = RAD_S_PER_RPM
        self.feed(
            dt_s,
            braking,
            friction_brake_pct,
            r.vehicle_speed_kmh / 3.6 / self._wheel_radius_m,
            r.motor_torque_nm,
            r.motor_speed_rpm * rpm,
            r.battery_current_a,
            r.battery_voltage_v,
            r.engine_torque_nm,
            r.engine_speed_rpm * rpm,
            r.throttle_pct,
        )

    def feed(
        self,
        dt_s: float,
        braking: bool,
        friction_brake_pct: float,
        wheel_speed_rad_s: float,
        motor_torque_nm: float,
        motor_speed_rad_s: float,
        battery_current_a: float,
        battery_voltage_v: float,
        engine_torque_nm: float,
        engine_speed_rad_s: float,
        throttle_pct: float,
    ) -> None:
        """Add one tick of length ``dt_s`` during which the plant held these values (SI
        units as named; positional in the base tick, keywords anywhere else)."""
        p_m = motor_torque_nm * motor_speed_rad_s
        if p_m < 0.0:
            self.motor_generated_j -= p_m * dt_s
            if braking:
                self.regen_braking_j -= p_m * dt_s
        else:
            self.motor_motoring_j += p_m * dt_s
        if friction_brake_pct > 0.0:
            brake_nm = self._brake_max_nm * friction_brake_pct / 100.0
            self.friction_brake_j += brake_nm * abs(wheel_speed_rad_s) * dt_s
        v_oc = battery_voltage_v + self._r_int_ohm * battery_current_a
        self.battery_chemical_j += v_oc * battery_current_a * dt_s
        p_motor_el = battery_voltage_v * battery_current_a - self._accessory_hv_w
        if p_motor_el < 0.0:  # the motor's generated electrical power (the DC/DC's taken off)
            self.battery_charged_j -= p_motor_el * dt_s
        p_e = engine_torque_nm * engine_speed_rad_s
        if p_e > 0.0 and eng.combustion_on(self.vehicle.engine, engine_speed_rad_s, throttle_pct):
            self.engine_work_j += p_e * dt_s
            fm = self._fuel_map
            hi = fm(engine_speed_rad_s, engine_torque_nm + _DT_NM)
            lo = fm(engine_speed_rad_s, max(0.0, engine_torque_nm - _DT_NM))
            span = engine_torque_nm + _DT_NM - max(0.0, engine_torque_nm - _DT_NM)
            dm_dt = (hi - lo) / span  # g/s per Nm
            if dm_dt > 0.0:
                self._marginal_fuel_j += self._lhv_j_g * dm_dt * engine_torque_nm * dt_s
                self._marginal_work_j += p_e * dt_s

    def report(self) -> EnergyReport:
        eta_m = (
            self._marginal_work_j / self._marginal_fuel_j if self._marginal_fuel_j > 0.0 else None
        )
        eta_g = (
            self.battery_charged_j / self.motor_generated_j
            if self.motor_generated_j > 1.0
            else DEFAULT_GENERATING_EFFICIENCY
        )
        eta_g = min(1.0, max(0.05, eta_g))
        lhv = self.vehicle.engine.fuel_lower_heating_value_j_g
        corr = (
            self.battery_chemical_j / (eta_m * eta_g * lhv)
            if eta_m is not None and math.isfinite(eta_m)
            else 0.0
        )
        return EnergyReport(
            regen_braking_j=self.regen_braking_j,
            motor_generated_j=self.motor_generated_j,
            motor_motoring_j=self.motor_motoring_j,
            friction_brake_j=self.friction_brake_j,
            battery_chemical_j=self.battery_chemical_j,
            engine_work_j=self.engine_work_j,
            engine_marginal_efficiency=eta_m,
            generating_efficiency=eta_g,
            fuel_correction_g=corr,
        )
