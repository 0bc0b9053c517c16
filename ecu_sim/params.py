"""Calibration of the motor-controller ECU: one frozen, validated dataclass.

Defaults describe the car of ``docs/model.md`` (P3 mild hybrid, 10 kW / 54 Nm / 96 V motor on the
gearbox output shaft, real reduction ratios ``i = omega_in / omega_out``) and the CAN contract
(``docs/contract.md``: 10 ms / 20 ms cycle times, which set the timeouts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["KMH_TO_M_S", "RPM_TO_RAD_S", "ControllerParams"]

#: rpm -> rad/s.
#: = plant.units.RAD_S_PER_RPM; the pure controller core imports nothing of the plant, so the
#: constant is repeated here and ``tests/test_layers.py`` checks both are equal
RPM_TO_RAD_S: float = math.pi / 30.0
#: km/h -> m/s.
KMH_TO_M_S: float = 1.0 / 3.6

#: Allowed closed range of every numeric field. Cross-field rules live in ``__post_init__``.
_RANGES: dict[str, tuple[float, float]] = {
    "final_drive_ratio": (0.5, 10.0),
    "wheel_radius_m": (0.1, 1.0),
    "motor_peak_torque_nm": (1.0, 1000.0),
    "motor_max_power_w": (100.0, 1.0e6),
    "motor_max_speed_rpm": (500.0, 30000.0),
    "motor_overspeed_band_rpm": (1.0, 5000.0),
    "motor_efficiency": (0.5, 1.0),
    "power_limit_speed_floor_rad_s": (0.1, 100.0),
    "torque_ramp_rate_nm_s": (1.0, 1.0e5),
    "safe_ramp_time_s": (0.001, 1.0),
    "recovery_valid_steps": (1, 100000),
    "timeout_engine_s": (0.001, 10.0),
    "timeout_transmission_s": (0.001, 10.0),
    "timeout_vehicle_s": (0.001, 10.0),
    "timeout_inverter_s": (0.001, 10.0),
    "timeout_battery_s": (0.001, 10.0),
    "standstill_speed_kmh": (0.0, 20.0),
    "clutch_touch_pct": (0.0, 50.0),
    "clutch_open_pct": (1.0, 100.0),
    "shift_detect_clutch_pct": (0.0, 100.0),
    "shift_torque_filter_tau_s": (0.0, 5.0),
    "fill_max_duration_s": (0.05, 10.0),
    "fill_handback_rate_nm_s": (1.0, 1.0e5),
    "antijerk_max_torque_nm": (0.0, 1000.0),
    "antijerk_highpass_tau_s": (0.01, 100.0),
    "antijerk_lowpass_tau_s": (0.0, 1.0),
    "antijerk_min_speed_kmh": (0.0, 50.0),
    "antijerk_reseed_jump_rad_s": (0.1, 1000.0),
    "regen_max_torque_nm": (0.0, 1000.0),
    "regen_full_pedal_pct": (1.0, 100.0),
    "brake_pedal_threshold_pct": (0.0, 100.0),
    "regen_min_speed_kmh": (0.0, 100.0),
    "regen_fade_speed_kmh": (0.0, 100.0),
    "regen_max_soc_pct": (0.0, 100.0),
    "boost_throttle_pct": (0.0, 100.0),
    "boost_min_soc_pct": (0.0, 100.0),
    "boost_torque_nm": (0.0, 1000.0),
    "speed_mismatch_tol_rpm": (0.0, 10000.0),
    "speed_mismatch_tol_frac": (0.0, 10.0),
    "speed_mismatch_debounce_steps": (1, 1000),
    "max_engine_speed_rpm": (100.0, 30000.0),
    "max_abs_motor_speed_rpm": (100.0, 30000.0),
    "max_abs_motor_torque_nm": (1.0, 10000.0),
    "ice_torque_min_nm": (-10000.0, 0.0),
    "ice_torque_max_nm": (1.0, 10000.0),
    "max_vehicle_speed_kmh": (10.0, 1000.0),
    "max_battery_voltage_v": (1.0, 2000.0),
    "max_abs_battery_current_a": (1.0, 10000.0),
    "max_power_limit_kw": (0.1, 10000.0),
    "brake_torque_per_pct_nm": (0.0, 1000.0),
    "soc_target_pct": (0.0, 100.0),
    "soc_target_drop_pct": (0.0, 50.0),
    "soc_target_drop_speed_kmh": (10.0, 250.0),
    "soc_window_pct": (0.5, 50.0),
    "soc_deadband_pct": (0.0, 10.0),
    "soc_regen_fade_pct": (0.1, 50.0),
    "assist_max_torque_nm": (0.0, 1000.0),
    "assist_min_throttle_pct": (0.0, 100.0),
    "charge_max_torque_nm": (0.0, 1000.0),
}


@dataclass(frozen=True)
class ControllerParams:
    """Motor-controller calibration (units in the field names).

    Attributes
    ----------
    gear_ratios:
        Reduction ratios ``i = omega_in / omega_out`` of gears 1..5 (docs/model.md, real car).
    final_drive_ratio, wheel_radius_m:
        Final drive ratio and dynamic tyre radius: motor (output-shaft) speed
        ``omega_m = v / r_w * i_f``.
    motor_peak_torque_nm, motor_max_power_w, motor_max_speed_rpm:
        Motor envelope: ``T_max(omega) = min(T_peak, P_max / omega)``, both quadrants; base
        speed ``P_max / T_peak`` (185 rad/s = 1768 rpm).
    motor_overspeed_band_rpm:
        The envelope falls linearly to zero over this band below ``motor_max_speed_rpm``.
    motor_efficiency:
        Motor + inverter efficiency ``eta`` for the battery power limits
        (``P_el = T omega / eta`` motoring, ``T omega eta`` generating).
    power_limit_speed_floor_rad_s:
        Speed floor in ``P / omega`` so the power limits stay finite near standstill.
    torque_ramp_rate_nm_s:
        Rate limit on the torque command in every mode but the safe ramp.
    safe_ramp_time_s:
        Bound on the safe ramp: the command falls at ``T_peak / safe_ramp_time_s``, so any
        admissible torque reaches zero within this time.
    recovery_valid_steps:
        Consecutive fault-free steps needed to leave SAFE (to STANDBY).
    timeout_*_s:
        Maximum age of the last valid frame of each source group (3-5 cycle times).
    standstill_speed_kmh:
        Below this vehicle speed no torque is produced.
    clutch_touch_pct, clutch_open_pct:
        Clutch characteristic on release travel: full torque below ``clutch_touch_pct``,
        none above ``clutch_open_pct``, linear in between (see ``fill.clutch_fraction``).
    shift_detect_clutch_pct:
        A shift starts when the clutch travel rises above this (or the TCU reports one).
    shift_torque_filter_tau_s:
        Time constant of the low-pass on the pre-shift output-shaft torque estimate.
    fill_max_duration_s:
        A fill lasting longer than this is handed back (stuck signals, driver hold).
    fill_handback_rate_nm_s:
        Ramp-down rate of the fill after the clutch has re-engaged.
    antijerk_gain_nms_rad:
        Active-damping gain ``k`` per gear 1..5 (Nm per rad/s at the output shaft):
        ``T_aj = -k * bandpass(omega_out - omega_ref)``. Roughly proportional to the gear ratio,
        each below the stability limit of the 7-DOF driveline of docs/model.md with a 10 ms loop.
    antijerk_max_torque_nm:
        Limit on the damping torque.
    antijerk_highpass_tau_s, antijerk_lowpass_tau_s:
        Band-pass on the speed error: the high-pass removes offsets (tyre radius, slip), the
        low-pass removes quantisation noise and the higher driveline modes. While the car
        accelerates, the older vehicle-speed frame lags the engine-speed frame, a speed error
        that changes with every change of acceleration; with 1 s the high-pass let it through
        as a mean braking torque of about -8 Nm over a 0-100 run (boost off), with 0.3 s it is
        -0.75 Nm, at a phase lead of 18 deg at the 1.65 Hz shuffle of 1st gear.
    antijerk_min_speed_kmh:
        Active damping only above this vehicle speed.
    antijerk_reseed_jump_rad_s:
        A step of the speed error larger than this between two task steps is not the shuffle
        (its largest swing is about 1.5 rad/s per 10 ms step, at 5 rad/s amplitude and 4 Hz)
        but a measurement discontinuity: frames from before and after a bench restart or a
        re-flash mixed in one step, a sensor fault. The filters are re-seeded instead of
        high-passing the step into a saturated damping torque for ~1 s.
    antijerk_engine_speed_sensor:
        Measure the output-shaft side of the drive shafts as ``engine speed / i_gear`` (True)
        or as the motor speed (False). With the clutch locked both see the shuffle mode, but
        the motor speed also carries the light 233 Hz rotor mode, which a 10 ms loop aliases
        to about 33 Hz and destabilises; the engine speed is far from that mode.
    regen_max_torque_nm, regen_full_pedal_pct:
        Regeneration torque at (and above) ``regen_full_pedal_pct`` brake pedal, linear below.
    brake_pedal_threshold_pct:
        Brake pedal travel that counts as braking (as does the brake switch).
    regen_min_speed_kmh, regen_fade_speed_kmh:
        Regeneration fades linearly from full at ``regen_fade_speed_kmh`` to none at
        ``regen_min_speed_kmh``.
    regen_max_soc_pct:
        No regeneration at or above this state of charge.
    boost_throttle_pct, boost_min_soc_pct, boost_torque_nm:
        Boost above this throttle and state of charge, with this torque demand.
    fill_enabled, antijerk_enabled, regen_enabled, boost_enabled:
        Function switches.
    fill_holds_motor_torque:
        The fill's pre-shift estimate is the whole output-shaft torque, ``T_ice i_gear`` plus
        the motor's own command without its anti-jerk part (True), or the engine's part
        alone (False, the first version): with the motor regenerating against an engine on
        its idle governor (WLTC 197 s: 32 Nm x 2.05 - 54 Nm = +12 Nm) the engine's part
        alone had the motor fill +54 Nm, pushing the car ahead of the trace, and the driver
        braked it back after the shift; with the motor assisting, the engine's part alone
        left the assist out of the fill (a hole of the assist torque).
    speed_mismatch_debounce_steps:
        The motor-vs-vehicle speed check must fail this many consecutive steps (8 x 10 ms)
        before it is a fault: driveline wind-up during shuffle swings the ratio by up to
        +-14 % for tens of ms (16 false safe states per hour of artemis-rural undebounced).
    speed_mismatch_tol_rpm, speed_mismatch_tol_frac:
        Motor speed and vehicle speed are implausible when they differ by more than
        ``max(tol_rpm, tol_frac * expected)``.
    max_* / ice_torque_*:
        Plausibility ranges of the inputs (beyond them an input is implausible).
    regen_blended, brake_torque_per_pct_nm:
        Series-blended regeneration (:mod:`ecu_sim.energy`): the brake request
        ``brake_pedal * brake_torque_per_pct_nm`` (wheel torque; 55 Nm/% is the reference
        car's 5500 Nm brake at 100 %) is asked of the motor first, up to its envelope and the
        battery charge limit; the brake system applies the rest. Off: the older pedal map
        (``regen_max_torque_nm`` at ``regen_full_pedal_pct``).
    soc_window_enabled, soc_target_pct, soc_window_pct, soc_deadband_pct:
        SOC window control: in traction assist up to ``assist_max_torque_nm`` at
        ``soc_window_pct`` above the target, charge up to ``charge_max_torque_nm`` at
        ``soc_window_pct`` below it, nothing within the dead band.
    soc_target_drop_pct, soc_target_drop_speed_kmh:
        Speed-dependent SOC target: the target is lower by ``soc_target_drop_pct`` at
        ``soc_target_drop_speed_kmh``, in proportion to the kinetic energy (``v^2``), so that
        the charge the next stop will regenerate has room in the battery. 3 points at
        120 km/h, measured with ``hil simulate nedc|wltc --json`` on the reference car:
        without the drop the NEDC ended 3.5 points above its start (its last braking,
        120 -> 0 km/h, regenerates 8.9 points), with 8 points (all of that braking) the WLTC
        ended 5.6 below (its boosts on the extra-high phase drain the battery at speed); with
        3 points NEDC +1.7, WLTC -1.6. 0 switches it off.
    soc_regen_fade_pct:
        Regeneration fades to zero over this band below ``regen_max_soc_pct``.
    assist_min_throttle_pct:
        Assist/charge only with at least this accelerator pedal (traction, not coasting).
    """

    gear_ratios: tuple[float, ...] = (3.45, 2.05, 1.45, 1.08, 0.853)
    final_drive_ratio: float = 3.14
    wheel_radius_m: float = 0.312
    motor_peak_torque_nm: float = 54.0
    motor_max_power_w: float = 10_000.0
    motor_max_speed_rpm: float = 6000.0
    motor_overspeed_band_rpm: float = 200.0
    motor_efficiency: float = 0.90
    power_limit_speed_floor_rad_s: float = 10.0
    torque_ramp_rate_nm_s: float = 1500.0
    safe_ramp_time_s: float = 0.1
    recovery_valid_steps: int = 10
    timeout_engine_s: float = 0.05
    timeout_transmission_s: float = 0.05
    timeout_vehicle_s: float = 0.1
    timeout_inverter_s: float = 0.05
    timeout_battery_s: float = 0.1
    standstill_speed_kmh: float = 1.0
    clutch_touch_pct: float = 3.0
    clutch_open_pct: float = 60.0
    shift_detect_clutch_pct: float = 5.0
    shift_torque_filter_tau_s: float = 0.1
    fill_max_duration_s: float = 2.0
    fill_handback_rate_nm_s: float = 200.0
    antijerk_gain_nms_rad: tuple[float, ...] = (60.0, 36.0, 25.0, 15.0, 12.0)
    antijerk_max_torque_nm: float = 54.0
    antijerk_highpass_tau_s: float = 0.3
    antijerk_lowpass_tau_s: float = 0.02
    antijerk_engine_speed_sensor: bool = True
    antijerk_min_speed_kmh: float = 2.0
    antijerk_reseed_jump_rad_s: float = 10.0
    regen_max_torque_nm: float = 40.0
    regen_full_pedal_pct: float = 30.0
    brake_pedal_threshold_pct: float = 2.0
    regen_min_speed_kmh: float = 5.0
    regen_fade_speed_kmh: float = 10.0
    regen_max_soc_pct: float = 90.0
    boost_throttle_pct: float = 90.0
    boost_min_soc_pct: float = 40.0
    boost_torque_nm: float = 54.0
    fill_enabled: bool = True
    fill_holds_motor_torque: bool = True
    antijerk_enabled: bool = True
    regen_enabled: bool = True
    boost_enabled: bool = True
    speed_mismatch_tol_rpm: float = 300.0
    speed_mismatch_tol_frac: float = 0.15
    speed_mismatch_debounce_steps: int = 8
    max_engine_speed_rpm: float = 8000.0
    max_abs_motor_speed_rpm: float = 8000.0
    max_abs_motor_torque_nm: float = 100.0
    ice_torque_min_nm: float = -100.0
    ice_torque_max_nm: float = 300.0
    max_vehicle_speed_kmh: float = 250.0
    max_battery_voltage_v: float = 200.0
    max_abs_battery_current_a: float = 500.0
    max_power_limit_kw: float = 25.0
    regen_blended: bool = True
    brake_torque_per_pct_nm: float = 55.0
    soc_window_enabled: bool = True
    soc_target_pct: float = 60.0
    soc_target_drop_pct: float = 3.0
    soc_target_drop_speed_kmh: float = 120.0
    soc_window_pct: float = 3.0
    soc_deadband_pct: float = 0.5
    soc_regen_fade_pct: float = 5.0
    assist_max_torque_nm: float = 54.0
    assist_min_throttle_pct: float = 2.0
    charge_max_torque_nm: float = 20.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(f.default, bool):
                if not isinstance(value, bool):
                    raise ValueError(f"ControllerParams.{f.name} = {value!r}: must be a bool")
                continue
            if f.name in _RANGES:
                lo, hi = _RANGES[f.name]
                _check_number(f.name, value, lo, hi, integer=f.name in _INTEGER_FIELDS)
        if len(self.gear_ratios) != 5:
            raise ValueError(
                f"ControllerParams.gear_ratios = {self.gear_ratios!r}: need 5 ratios (gears 1..5)"
            )
        for k, ratio in enumerate(self.gear_ratios, start=1):
            _check_number(f"gear_ratios[{k - 1}] (gear {k})", ratio, 0.2, 10.0)
        if len(self.antijerk_gain_nms_rad) != len(self.gear_ratios):
            raise ValueError(
                f"ControllerParams.antijerk_gain_nms_rad = "
                f"{self.antijerk_gain_nms_rad!r}: need one gain per gear (5)"
            )
        for k, gain in enumerate(self.antijerk_gain_nms_rad, start=1):
            _check_number(f"antijerk_gain_nms_rad[{k - 1}] (gear {k})", gain, 0.0, 1000.0)
        _check_order(
            "clutch_touch_pct",
            self.clutch_touch_pct,
            "shift_detect_clutch_pct",
            self.shift_detect_clutch_pct,
        )
        _check_order(
            "shift_detect_clutch_pct",
            self.shift_detect_clutch_pct,
            "clutch_open_pct",
            self.clutch_open_pct,
        )
        _check_order(
            "regen_min_speed_kmh",
            self.regen_min_speed_kmh,
            "regen_fade_speed_kmh",
            self.regen_fade_speed_kmh,
            strict=False,
        )
        _check_order(
            "soc_deadband_pct", self.soc_deadband_pct, "soc_window_pct", self.soc_window_pct
        )
        _check_order(
            "motor_overspeed_band_rpm",
            self.motor_overspeed_band_rpm,
            "motor_max_speed_rpm",
            self.motor_max_speed_rpm,
        )
        _check_order(
            "motor_max_speed_rpm",
            self.motor_max_speed_rpm,
            "max_abs_motor_speed_rpm",
            self.max_abs_motor_speed_rpm,
            strict=False,
        )

    # -- derived quantities -------------------------------------------------------------

    def ratio(self, gear: int) -> float:
        """Reduction ratio of forward gear ``gear`` (1..5), 0.0 for any other gear code."""
        return self.gear_ratios[gear - 1] if 1 <= gear <= len(self.gear_ratios) else 0.0

    def antijerk_gain(self, gear: int) -> float:
        """Anti-jerk gain of forward gear ``gear`` in Nm s/rad, 0.0 for any other gear code."""
        ok = 1 <= gear <= len(self.antijerk_gain_nms_rad)
        return self.antijerk_gain_nms_rad[gear - 1] if ok else 0.0

    @property
    def base_speed_rad_s(self) -> float:
        """Motor base speed ``P_max / T_peak`` in rad/s (185 rad/s for 10 kW / 54 Nm)."""
        return self.motor_max_power_w / self.motor_peak_torque_nm

    @property
    def safe_ramp_rate_nm_s(self) -> float:
        """Safe-ramp rate ``T_peak / t_safe`` in Nm/s: any admissible torque is gone in time."""
        return self.motor_peak_torque_nm / self.safe_ramp_time_s

    @property
    def max_rate_nm_s(self) -> float:
        """Largest torque rate the controller ever commands, in Nm/s."""
        return max(self.torque_ramp_rate_nm_s, self.safe_ramp_rate_nm_s)

    def motor_speed_from_vehicle_rad_s(self, vehicle_speed_kmh: float) -> float:
        """Output-shaft (motor) speed in rad/s at a vehicle speed in km/h, ``v / r_w * i_f``."""
        return vehicle_speed_kmh * KMH_TO_M_S / self.wheel_radius_m * self.final_drive_ratio


_INTEGER_FIELDS = frozenset({"recovery_valid_steps", "speed_mismatch_debounce_steps"})


def _check_number(name: str, value: object, lo: float, hi: float, *, integer: bool = False) -> None:
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind):
        raise ValueError(
            f"ControllerParams.{name} = {value!r}: must be "
            f"{'an int' if integer else 'a number'} in [{lo}, {hi}]"
        )
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"ControllerParams.{name} = {value!r}: outside allowed range [{lo}, {hi}]")


def _check_order(name_a: str, a: float, name_b: str, b: float, *, strict: bool = True) -> None:
    if a > b or (strict and a == b):
        rel = "<" if strict else "<="
        raise ValueError(
            f"ControllerParams.{name_a} = {a!r} must be {rel} ControllerParams.{name_b} = {b!r}"
        )
