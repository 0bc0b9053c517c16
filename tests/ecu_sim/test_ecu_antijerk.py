"""Anti-jerk: the shuffle oscillation decays measurably faster with active damping.

Plant: a two-inertia shuffle model built here, in the output-shaft frame. ``J1`` is the
engine, flywheel, clutch and gearbox reflected through the gear (``I i^2``) plus the output
shaft, differential and motor rotor; ``J2`` is the vehicle and wheels reflected through the
final drive (``I_w / i_f^2``), inertias from docs/model.md. The drive shafts are a spring/damper
``k, c`` tuned to the car's shuffle frequency in that gear and a light damping ratio
``zeta0``; the motor acts on ``J1`` through a first-order lag (5 ms). The controller runs at
10 ms on sampled, quantised signals (DBC resolutions), the plant is stepped exactly (matrix
exponential, zero-order hold on the torques) at 1 ms.

Excitation: clutch re-engagement, i.e. a step of the ICE torque on the output shaft from 0
to ``120 Nm * i`` against a constant road load of the same size (a hill), so the twist swings
about its new equilibrium while the rigid-body speed stays constant.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from ecu_sim import ControllerParams, Mode, initial_state, step
from ecu_sim.antijerk import AntiJerkState, antijerk_step

DT_S, SUB = 0.01, 10
I_F, R_W = 3.14, 0.312
ENGINE_SIDE_KG_M2 = 0.4 + 0.2 + 0.0067 + 0.0125 + 0.0006  # e, F, c1, c2, g
OUTPUT_SIDE_KG_M2 = 0.0013 + 0.16 + 1.6 / I_F**2 + 0.0045  # g2, d1, d2 reflected, motor
VEHICLE_KG_M2 = 167.558 / I_F**2
ZETA0 = 0.05
ICE_NM = 120.0


def shuffle_run(
    make_inputs, gear: int, ratio: float, freq_hz: float, antijerk: bool, t_end_s: float
) -> np.ndarray:
    """Twist angle history (rad, every 1 ms) after a re-engagement torque step."""
    j1 = ENGINE_SIDE_KG_M2 * ratio**2 + OUTPUT_SIDE_KG_M2
    j2 = VEHICLE_KG_M2
    j_red = j1 * j2 / (j1 + j2)
    wn = 2.0 * math.pi * freq_hz
    k, c = wn**2 * j_red, 2.0 * ZETA0 * wn * j_red
    tau_m = 0.005
    # x = [q (twist th1 - th2), w1, w2, T_motor]; u = [T_cmd, T_drive]
    a = np.array(
        [
            [0.0, 1.0, -1.0, 0.0],
            [-k / j1, -c / j1, c / j1, 1.0 / j1],
            [k / j2, c / j2, -c / j2, 0.0],
            [0.0, 0.0, 0.0, -1.0 / tau_m],
        ]
    )
    b = np.array([[0.0, 0.0], [0.0, 1.0 / j1], [0.0, -1.0 / j2], [1.0 / tau_m, 0.0]])
    h = DT_S / SUB
    m = expm(np.block([[a, b], [np.zeros((2, 6))]]) * h)
    ad, bd = m[:4, :4], m[:4, 4:]

    speed_kmh = 2000.0 / ratio / I_F * math.pi / 30.0 * R_W * 3.6  # engine at 2000 rpm
    w0 = speed_kmh / 3.6 / R_W * I_F
    x = np.array([0.0, w0, w0, 0.0])
    drive_nm = ICE_NM * ratio  # on J1; the same road load on J2 (hill): no net acceleration
    p = replace(ControllerParams(), antijerk_enabled=antijerk)
    state = initial_state()
    base = make_inputs(gear, speed_kmh, ice_torque_nm=ICE_NM, throttle_pct=50.0)
    twist = []
    for _ in range(round(t_end_s / DT_S)):
        u = replace(
            base,
            engine_speed_rpm=round(x[1] * ratio * 30.0 / math.pi / 0.25) * 0.25,
            motor_speed_rpm=round(x[1] * 30.0 / math.pi / 0.25) * 0.25,
            motor_torque_nm=float(x[3]),
            vehicle_speed_kmh=round(x[2] / I_F * R_W * 3.6 / 0.01) * 0.01,
        )
        state, out = step(state, u, DT_S, p)
        assert out.mode == (Mode.DAMPING if antijerk else Mode.STANDBY)
        assert abs(out.torque_cmd_nm) <= p.antijerk_max_torque_nm + 1e-9
        for _ in range(SUB):
            # drive on J1, the same road load on J2 (second column of b)
            x = ad @ x + bd @ np.array([out.torque_cmd_nm, drive_nm])
            twist.append(x[0])
    return np.asarray(twist)


def decay_time_s(twist: np.ndarray, k_final: float) -> tuple[float, float]:
    """Time until the swing about the final twist stays below 10 % of its first peak."""
    dev = np.abs(twist - k_final)
    peak = dev.max()
    above = np.nonzero(dev > 0.1 * peak)[0]
    return (above[-1] + 1) * DT_S / SUB, peak


# gear, ratio, shuffle frequency of the car in that gear (1.6 Hz in 1st to 4.2 Hz in 5th)
CASES = [(1, 3.45, 1.6), (3, 1.45, 3.0), (5, 0.853, 4.2)]


@pytest.mark.parametrize("gear, ratio, freq_hz", CASES, ids=["1st", "3rd", "5th"])
def test_antijerk_shortens_shuffle_decay(make_inputs, gear, ratio, freq_hz):
    t_open = 2.6 * math.log(10.0) / (ZETA0 * 2.0 * math.pi * freq_hz)
    j1 = ENGINE_SIDE_KG_M2 * ratio**2 + OUTPUT_SIDE_KG_M2
    j_red = j1 * VEHICLE_KG_M2 / (j1 + VEHICLE_KG_M2)
    final_twist = ICE_NM * ratio / ((2 * math.pi * freq_hz) ** 2 * j_red)  # q = T / k
    off = shuffle_run(make_inputs, gear, ratio, freq_hz, False, t_open)
    on = shuffle_run(make_inputs, gear, ratio, freq_hz, True, t_open)
    t_off, peak_off = decay_time_s(off, final_twist)
    t_on, peak_on = decay_time_s(on, final_twist)
    # Closed-form check of the passive model: 10 % after ln(10) / (zeta0 wn), within 15 %.
    assert t_off == pytest.approx(math.log(10.0) / (ZETA0 * 2 * math.pi * freq_hz), rel=0.15)
    assert peak_on <= peak_off * 1.02
    # Active damping: at least 3 times shorter in every gear. Measured (pytest -s):
    # 1st 4.42 -> 1.05 s, 3rd 2.36 -> 0.23 s, 5th 1.69 -> 0.33 s.
    print(
        f"shuffle decay to 10 %, gear {gear} ({freq_hz} Hz): {t_off:.2f} s without, "
        f"{t_on:.2f} s with anti-jerk ({t_off / t_on:.1f}x)"
    )
    assert t_on <= t_off / 3.0, f"gear {gear}: {t_on:.2f} s with, {t_off:.2f} s without"


def test_highpass_ignores_constant_offset():
    p = ControllerParams()
    state = AntiJerkState()
    torques = []
    for _ in range(500):  # 5 s of a constant 3 rad/s offset (tyre radius error)
        state, t = antijerk_step(state, 3, 170.0, 167.0, 25.0, DT_S, p)
        torques.append(t)
    assert torques[0] == 0.0  # seeded, not stepped
    assert max(abs(t) for t in torques) < 1e-9


def test_filters_reseed_on_channel_change():
    p = ControllerParams()
    state = AntiJerkState()
    for _ in range(10):
        state, _ = antijerk_step(state, 2, 170.0, 167.0, 36.0, DT_S, p)
    state, t = antijerk_step(state, 3, 120.0, 167.0, 25.0, DT_S, p)  # new gear: new signal
    assert t == 0.0 and state.channel == 3 and state.highpass_rad_s == 0.0
    state, t = antijerk_step(state, 3, 121.0, 167.0, 25.0, DT_S, p)  # +1 rad/s: opposes it
    assert -25.0 * 1.0 <= t < 0.0


def test_no_damping_with_clutch_open_or_disabled(make_inputs):
    p = ControllerParams()
    state = initial_state()
    for k in range(50):
        u = make_inputs(
            3,
            60.0,
            clutch_position_pct=50.0,
            gear_selected=3,
            engine_speed_rpm=2000.0 + 50.0 * math.sin(k),
        )
        state, out = step(state, u, DT_S, p)
        assert not out.antijerk_active and out.damping_nm == 0.0


def test_filters_reseed_on_a_speed_error_jump():
    """A stale engine-speed frame mixed with a new gear (a bench restart against a running
    controller): a 33 rad/s step in one task step is no shuffle; high-passed it would hold the
    damping torque at its limit for about a second."""
    p = ControllerParams()
    state = AntiJerkState()
    for _ in range(50):
        state, t = antijerk_step(state, 2, 167.0, 167.0, 36.0, DT_S, p)
    state, t = antijerk_step(state, 2, 134.0, 167.0, 36.0, DT_S, p)  # stale: -33 rad/s
    assert t == 0.0 and state.highpass_rad_s == 0.0
    torques = []
    for _ in range(100):  # the fresh frames again: a jump back, re-seeded as well
        state, t = antijerk_step(state, 2, 167.0, 167.0, 36.0, DT_S, p)
        torques.append(t)
    assert max(abs(t) for t in torques) < 1e-9
    # a swing the shuffle can make is damped, not re-seeded
    assert p.antijerk_reseed_jump_rad_s > 1.5
    state, t = antijerk_step(state, 2, 168.5, 167.0, 36.0, DT_S, p)
    assert t < -1.0


def test_a_faulty_step_resets_the_antijerk_filters(make_inputs):
    """After a frame fault the filters restart from the first good measurement: the speed
    change across the gap does not come back as a damping torque after the recovery."""
    p = ControllerParams()
    state = initial_state()
    for _ in range(100):
        state, out = step(state, make_inputs(2, 25.0), DT_S, p)
    assert state.antijerk.channel == 2 and out.mode == Mode.DAMPING
    bad = make_inputs(2, 25.0, e2e_counter_errors=frozenset({"engine"}))
    state, out = step(state, bad, DT_S, p)
    assert out.safe_state and state.antijerk == AntiJerkState()
    # good frames again, the engine 5 rad/s faster at the output shaft than before the fault
    # (below the jump threshold: without the reset the high-pass passes it as a step)
    shifted = make_inputs(2, 25.0)
    shifted = replace(
        shifted, engine_speed_rpm=shifted.engine_speed_rpm + 5.0 * 2.05 * 30 / math.pi
    )
    damping = []
    for _ in range(200):
        state, out = step(state, shifted, DT_S, p)
        damping.append(out.damping_nm)
    assert not out.safe_state and out.mode == Mode.DAMPING
    assert max(abs(d) for d in damping) < 1e-9
