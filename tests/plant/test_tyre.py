"""The tyre longitudinal-slip element of the reference car, stepped (plant/driveline.py).

The element is a damper ``c = n C_kappa r_w^2 / V_ref`` between the driven wheels ``t`` and
the car ``w``. Checked here: a steady drive torque needs a steady slip ``T / c``; the energy
balance stays exact with the extra node and the slip loss booked as damper dissipation; the
shuffle after a torque step decays at the modal damping ratio.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.modal import modes_for
from plant.model import Plant, PlantInputs
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference").without_motor()
DP = VEHICLE.driveline
DT_S = 1e-3


def _run(plant: Plant, state, inputs: PlantInputs, t_s: float):
    out = [state]
    for _ in range(int(round(t_s / DT_S))):
        state = plant.step(state, inputs)
        out.append(state)
    return out


def test_steady_drive_torque_needs_a_steady_slip() -> None:
    """3rd gear, 50 km/h, 30 % throttle: after the start-up, ``c (w_t - w_w)`` equals the
    drive-shaft torque less what accelerates the driven wheels, to 1 %; the slip is the
    fraction of a percent a tyre shows at such a load."""
    plant = Plant(VEHICLE, dt_s=DT_S)
    u = PlantInputs(throttle_pct=30.0, gear_request=3)
    s0 = plant.initial_state(vehicle_speed_kmh=50.0, gear=3, clutch_locked=True)
    states = _run(plant, plant.settle(s0, u), u, 3.0)
    a, b = states[-2], states[-1]
    sa, sb = plant.speeds_rad_s(a), plant.speeds_rad_s(b)
    accel_t = (sb["t"] - sa["t"]) / DT_S
    t_drive = plant.spring_torque_nm(b, "drive_shaft")
    slip_torque = DP.tyre_slip_damping_nms_rad * (sb["t"] - sb["w"])
    assert t_drive > 100.0
    assert slip_torque == pytest.approx(t_drive - DP.driven_wheel_inertia_kg_m2 * accel_t, rel=1e-2)
    kappa = (sb["t"] - sb["w"]) / sb["w"]
    assert 1e-4 < kappa < 1e-2


def test_energy_balance_with_the_tyre_node() -> None:
    """Stored energy change = net input (engine, road, dampers incl. the tyre slip) to 1e-10
    of the engine work over a tip-in in 2nd."""
    plant = Plant(VEHICLE, dt_s=DT_S, energy=True)
    s0 = plant.initial_state(vehicle_speed_kmh=30.0, gear=2, clutch_locked=True)
    states = _run(plant, s0, PlantInputs(throttle_pct=5.0, gear_request=2), 0.5)
    states += _run(plant, states[-1], PlantInputs(throttle_pct=80.0, gear_request=2), 2.0)[1:]
    e = states[-1].energy
    stored = plant.stored_energy_j(states[-1]) - plant.stored_energy_j(states[0])
    assert abs(stored - e.net_input_j) <= 1e-10 * e.engine_work_j
    assert e.damper_dissipated_j > 0.0


def test_shuffle_after_a_tip_in_decays_at_the_modal_damping() -> None:
    """Tip-in 5 -> 60 % in 2nd: the drive-shaft torque's shuffle ripple decays per period by
    ``exp(-2 pi zeta / sqrt(1 - zeta^2))`` with the modal zeta (within 25 %: the engine torque
    changes with the speed and the oscillation sits on a slowly moving mean)."""
    plant = Plant(VEHICLE, dt_s=DT_S)
    s0 = plant.initial_state(vehicle_speed_kmh=30.0, gear=2, clutch_locked=True)
    u0 = PlantInputs(throttle_pct=5.0, gear_request=2)
    s = plant.settle(s0, u0)
    states = _run(plant, s, PlantInputs(throttle_pct=60.0, gear_request=2), 3.0)
    tq = np.array([plant.spring_torque_nm(x, "drive_shaft") for x in states])
    shuffle = [m for m in modes_for(DP, gear=2) if m.oscillating][-1]
    zeta = shuffle.damping_ratio
    period = 1.0 / (shuffle.natural_frequency_hz * math.sqrt(1 - zeta**2))
    # ripple about a trend: remove a moving mean over one period
    n = int(round(period / DT_S))
    trend = np.convolve(tq, np.ones(n) / n, mode="same")
    ripple = (tq - trend)[n : len(tq) - n]
    peaks = [
        ripple[k]
        for k in range(1, len(ripple) - 1)
        if ripple[k - 1] < ripple[k] >= ripple[k + 1] and ripple[k] > 0
    ]
    assert len(peaks) >= 3
    ratio = peaks[1] / peaks[0]
    expect = math.exp(-2 * math.pi * zeta / math.sqrt(1 - zeta**2))
    assert ratio == pytest.approx(expect, rel=0.25)
