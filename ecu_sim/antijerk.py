"""Anti-jerk: active damping of the driveline shuffle mode by the output-shaft motor.

The shuffle mode (1.6 Hz in 1st to 4.2 Hz in 5th, docs/model.md) is the engine and gearbox side
swinging against the vehicle through the drive shafts. The motor sits on the output shaft,
on the engine side of the drive shafts, so the twist rate of the drive shafts is seen as

    e = omega_out - omega_ref,   omega_ref = v / r_w * i_f   (vehicle speed, output-shaft frame)

and a torque ``T_aj = -k * e`` on the motor acts like a damper across the drive shafts:
it removes energy from the mode but not from the rigid-body motion (``e`` is zero while
the car accelerates steadily). ``e`` is band-passed: a first-order high-pass
(``antijerk_highpass_tau_s``) removes constant offsets (tyre radius error, wheel slip, the
lag of the slower vehicle-speed frame while accelerating), a first-order low-pass
(``antijerk_lowpass_tau_s``) the speed quantisation. The torque is limited to
``+-antijerk_max_torque_nm``.

The measured side is ``engine speed / i_gear`` by default (clutch locked) or the motor speed
(``antijerk_engine_speed_sensor``); see ``ControllerParams`` for why. The filters run in every
fault-free step in which the measurement exists, active or not, and are re-seeded (zero
output) whenever the measurement changes (other gear, clutch not locked), after a step with
a fault (the controller resets them, see ``controller.step``) and when the speed error jumps
by more than ``antijerk_reseed_jump_rad_s`` in one step (a measurement discontinuity, not
the shuffle), so switching the damping on is bumpless.
"""

from __future__ import annotations

from dataclasses import dataclass

from ecu_sim.params import ControllerParams

__all__ = ["NO_CHANNEL", "AntiJerkState", "antijerk_step", "reference_speed_rad_s"]


#: Channel of an unseeded filter.
NO_CHANNEL = -1


@dataclass(frozen=True)
class AntiJerkState:
    """Filter state of the anti-jerk function.

    Attributes
    ----------
    channel:
        Which measurement the filters were fed with (the gear for engine speed / i_gear, 0
        for the motor speed, ``NO_CHANNEL`` when unseeded). A change re-seeds the filters.
    error_rad_s:
        Speed error ``omega_out - omega_ref`` of the last step, rad/s.
    highpass_rad_s:
        High-passed error, rad/s.
    bandpass_rad_s:
        Band-passed error (high-pass, then low-pass), rad/s.
    """

    channel: int = NO_CHANNEL
    error_rad_s: float = 0.0
    highpass_rad_s: float = 0.0
    bandpass_rad_s: float = 0.0


def antijerk_step(
    state: AntiJerkState,
    channel: int,
    measured_rad_s: float,
    reference_rad_s: float,
    gain_nms_rad: float,
    dt_s: float,
    p: ControllerParams,
) -> tuple[AntiJerkState, float]:
    """Advance the anti-jerk filters and return the damping torque.

    Discrete first-order filters (backward Euler, stable for any ``dt``):
    high-pass ``y_k = a (y_{k-1} + e_k - e_{k-1})``, ``a = tau_hp / (tau_hp + dt)``;
    low-pass ``z_k = z_{k-1} + b (y_k - z_{k-1})``, ``b = dt / (tau_lp + dt)``;
    ``T_aj = clip(-k z_k, -T_aj_max, T_aj_max)``.

    Parameters
    ----------
    state:
        Filter state of the previous step.
    channel:
        Identifies the measurement (see ``AntiJerkState.channel``); ``NO_CHANNEL`` when there
        is none this step (filters reset, no torque).
    measured_rad_s:
        Output-shaft speed measured on the engine side of the drive shafts, rad/s.
    reference_rad_s:
        Reference speed in rad/s in the same frame (from the vehicle speed).
    gain_nms_rad:
        Damping gain ``k`` in Nm s/rad.
    dt_s:
        Step length in s.
    p:
        Calibration (limit, filter time constants).

    Returns
    -------
    state, damping_nm:
        New filter state and the damping torque in Nm (whether or not it is applied).
    """
    if channel == NO_CHANNEL:
        return AntiJerkState(), 0.0
    error = measured_rad_s - reference_rad_s
    if channel != state.channel or abs(error - state.error_rad_s) > p.antijerk_reseed_jump_rad_s:
        return AntiJerkState(channel, error, 0.0, 0.0), 0.0
    a = p.antijerk_highpass_tau_s / (p.antijerk_highpass_tau_s + dt_s)
    highpass = a * (state.highpass_rad_s + error - state.error_rad_s)
    b = dt_s / (p.antijerk_lowpass_tau_s + dt_s)
    bandpass = state.bandpass_rad_s + b * (highpass - state.bandpass_rad_s)
    limit = p.antijerk_max_torque_nm
    damping_nm = min(limit, max(-limit, -gain_nms_rad * bandpass))
    return AntiJerkState(channel, error, highpass, bandpass), damping_nm


def reference_speed_rad_s(vehicle_speed_kmh: float, p: ControllerParams) -> float:
    """Output-shaft reference speed in rad/s from the vehicle speed (unsigned, forward gears).

    ``omega_ref = |v| / r_w * i_f``; damping only runs in forward gears, where the motor turns
    forwards.
    """
    return p.motor_speed_from_vehicle_rad_s(abs(vehicle_speed_kmh))
