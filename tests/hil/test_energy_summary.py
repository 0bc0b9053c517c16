"""Run summaries report SOC-corrected fuel, regenerated and friction-brake energy and the
energy balance residual; series brake blending leaves the deceleration to the driver."""

from __future__ import annotations

import pytest

from hil.env.scenarios import read_scenario_document, scenario_from_document
from hil.run.closed_loop import RunConfig, run_closed_loop
from hil.run.results import SOC_CORRECTION_METHOD
from plant.vehicle import load_vehicle

STOP_AND_GO = """
[scenario]
name = "stop-and-go"
[trace]
time_s = [0, 1, 9, 12, 22, 24]
speed_kmh = [0, 0, 30, 30, 0, 0]
"""
VEHICLE = load_vehicle("reference")


@pytest.fixture(scope="module")
def runs() -> dict[bool, dict]:
    sc = scenario_from_document(read_scenario_document(STOP_AND_GO), "stop-and-go")
    return {
        motor: run_closed_loop(RunConfig(vehicle=VEHICLE, scenario=sc, motor=motor)).summary
        for motor in (True, False)
    }


def test_energy_fields_are_reported(runs) -> None:
    for s in runs.values():
        e = s["energy"]
        assert e["soc_correction_method"] == SOC_CORRECTION_METHOD
        assert s["fuel_soc_corrected_l_per_100km"] is not None
        # the plant's exact ledger closes to round-off (J against ~100 kJ of engine work)
        assert abs(e["energy_balance_residual_j"]) < 1e-3
        assert 0.2 < e["engine_marginal_efficiency"] < 0.5
        assert e["engine_work_kj"] > 50.0


def test_blended_regen_recovers_what_the_friction_brakes_lose(runs) -> None:
    hev, conv = runs[True]["energy"], runs[False]["energy"]
    assert conv["regen_braking_kj"] == 0.0 and conv["battery_energy_change_kj"] == 0.0
    # 1600 kg from 30 km/h: ~56 kJ kinetic; road load takes part, the brakes the rest
    assert 30.0 < conv["friction_brake_kj"] < 70.0
    # at 0.83 m/s^2 the driver asks ~415 Nm at the wheels, the motor gives 54 Nm x 3.14 =
    # 170 Nm of it (and fades out below 10 km/h): about half the braking energy
    assert hev["regen_braking_kj"] > 0.35 * conv["friction_brake_kj"]
    assert hev["friction_brake_kj"] < 0.7 * conv["friction_brake_kj"]
    # same trace followed: the blending keeps the deceleration the driver asks for (the
    # largest miss is the launch)
    for s in runs.values():
        assert s["speed_error_max_kmh"] < 4.0


def test_soc_correction_credits_the_charged_battery(runs) -> None:
    hev, conv = runs[True], runs[False]
    assert conv["fuel_soc_corrected_l_per_100km"] == conv["fuel_l_per_100km"]
    e = hev["energy"]
    assert e["battery_energy_change_kj"] > 0.0  # regeneration charged it
    assert e["fuel_correction_g"] < 0.0
    assert hev["fuel_soc_corrected_l_per_100km"] < hev["fuel_l_per_100km"]
    want_g = (
        -e["battery_energy_change_kj"]
        * 1e3
        / (
            e["engine_marginal_efficiency"]
            * e["generating_efficiency"]
            * VEHICLE.engine.fuel_lower_heating_value_j_g
        )
    )
    assert e["fuel_correction_g"] == pytest.approx(want_g, rel=2e-3)
