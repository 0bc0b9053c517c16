"""Plants of one vehicle share their step model (plant.tables.build_step_model's cache):
the same object for the same vehicle, step length and ledger, another one for anything
else, and a plant on a shared (already used) model steps bit for bit as one on a new one."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from plant import tables
from plant.model import Plant, PlantInputs, PlantState
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")


def _ramp(t: float, t0: float, t1: float, v0: float, v1: float) -> float:
    return v0 if t <= t0 else (v1 if t >= t1 else v0 + (v1 - v0) * (t - t0) / (t1 - t0))


def _inputs(t: float) -> PlantInputs:
    """Launch in 1st (clutch engaged over 1 s), 1 -> 2 through neutral at 4 s, fill 30 Nm:
    lock-up, synchroniser and re-engagement, so the event sub-steps are discretised too."""
    thr = 100.0 if t < 4.0 or t >= 5.1 else _ramp(t, 4.6, 5.1, 0.0, 100.0)
    pos = _ramp(t, 0.0, 1.0, 100.0, 0.0) if t < 4.0 else _ramp(t, 4.6, 5.1, 100.0, 0.0)
    gear = 1 if t < 4.15 else (0 if t < 4.3 else 2)
    return PlantInputs(thr, pos, gear, 30.0 if 4.0 <= t < 5.1 else 0.0)


def _exact(s: PlantState) -> tuple[bytes, str]:
    """The state, every bit: the array's bytes and the exact repr of every other field."""
    return s.x.tobytes(), repr(s._replace(x=None))


def _trajectory(plant: Plant, n: int) -> list[tuple[bytes, str]]:
    s = plant.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
    out = []
    for _ in range(n):
        s = plant.step(s, _inputs(s.time_s))
        out.append(_exact(s))
    return out


def test_equal_vehicles_share_one_model_anything_else_gets_its_own() -> None:
    a = tables.build_step_model(VEHICLE, 1e-3, energy=True)
    assert tables.build_step_model(load_vehicle("reference"), 1e-3, energy=True) is a
    assert Plant(VEHICLE, energy=True).model is a
    assert tables.build_step_model(VEHICLE, 1e-3, energy=False) is not a
    assert tables.build_step_model(VEHICLE, 2e-3, energy=True).dt_s == 2e-3
    heavier = dataclasses.replace(VEHICLE.road, vehicle_mass_kg=VEHICLE.road.vehicle_mass_kg + 1)
    other = dataclasses.replace(VEHICLE, road=heavier)
    assert tables.build_step_model(other, 1e-3, energy=True) is not a
    # equal but not the same: 0.0 == -0.0, and the key tells them apart
    acc = VEHICLE.accessories
    zero = dataclasses.replace(VEHICLE, accessories=dataclasses.replace(acc, load_w=0.0))
    neg = dataclasses.replace(VEHICLE, accessories=dataclasses.replace(acc, load_w=-0.0))
    assert zero == neg
    assert tables.build_step_model(zero, 1e-3, energy=True) is not tables.build_step_model(
        neg, 1e-3, energy=True
    )


@pytest.mark.parametrize("energy", [True, False])
def test_a_plant_on_a_used_shared_model_steps_as_one_on_a_new_model(energy: bool) -> None:
    """5.5 s of launch and 1 -> 2 on the reference step (which discretises event sub-steps
    on first use, into the shared model): the second plant, on the model the first one
    filled, gives every state bit for bit."""
    tables._shared_step_model.cache_clear()
    first = Plant(VEHICLE, energy=energy, kernel="python")
    a = _trajectory(first, 5500)
    second = Plant(VEHICLE, energy=energy, kernel="python")
    assert second.model is first.model
    assert _trajectory(second, 5500) == a
    tables._shared_step_model.cache_clear()
    assert Plant(VEHICLE, energy=energy, kernel="python").model is not first.model


def test_prepare_realtime_builds_every_slip_row_the_step_asks_for_and_changes_no_bit() -> None:
    """The wall-clock runners' call: afterwards a launch and a 1 -> 2 (clutch slipping,
    synchroniser) builds no slip rows inside a step, and every state is bit for bit that of
    a plant whose rows were built on first use."""
    tables._shared_step_model.cache_clear()
    cold = Plant(VEHICLE, energy=True, kernel="python")
    a = _trajectory(cold, 5500)
    asked = set(cold.model.discretisations._slip_rows)
    tables._shared_step_model.cache_clear()
    warm = Plant(VEHICLE, energy=True, kernel="python")
    assert warm.model is not cold.model and not warm.model.discretisations._slip_rows
    warm.prepare_realtime()
    prepared = set(warm.model.discretisations._slip_rows)
    keys = warm.model.tables
    dt = warm.dt_s
    assert prepared == {(k, True, dt) for k in keys if not k.clutch_locked} | {
        (k, False, dt) for k in keys if k.gear == 0
    }
    assert len(prepared) == 20  # 10 with the clutch released, 10 in neutral with a pair
    # the run asked for the clutch's rows in 1st and the synchroniser's towards 2nd
    assert {(k.pair, clutch) for k, clutch, _ in asked} >= {(1, True), (2, False)}
    assert asked <= prepared
    assert _trajectory(warm, 5500) == a
    assert set(warm.model.discretisations._slip_rows) == prepared  # none built meanwhile
    tables._shared_step_model.cache_clear()


def test_a_prepared_closed_loop_through_every_up_shift_builds_no_slip_rows_and_runs_the_same() -> (
    None
):
    """upshifts-2-5 closed loop (virtual clock, ECU emulator, Python kernel, energy ledger):
    once with the tables built on first use, once prepared first. The prepared run builds no
    slip rows, the other one builds only prepared ones, in several gears, and the two end
    in the same state and the same trace row, bit for bit."""
    from hil.env.scenarios import get_scenario
    from hil.restbus.plantnode import PlantNodeConfig
    from hil.run.closed_loop import ClosedLoop, RunConfig

    def run(prepare: bool) -> tuple[set[Any], set[Any], bytes, str]:
        tables._shared_step_model.cache_clear()
        cfg = RunConfig(
            vehicle=VEHICLE,
            scenario=get_scenario("upshifts-2-5"),
            plant=PlantNodeConfig(kernel="python"),
        )
        loop = ClosedLoop(cfg)
        try:
            discs = loop.plant.plant.model.discretisations
            if prepare:
                loop.plant.plant.prepare_realtime()
            before = set(discs._slip_rows)
            while loop.k < loop.n_ticks:
                loop.tick()
            return (
                before,
                set(discs._slip_rows),
                loop.plant.state.x.tobytes(),
                repr(loop.plant.trace_row()),
            )
        finally:
            loop.close()
            tables._shared_step_model.cache_clear()

    cold_before, cold_after, cold_x, cold_row = run(prepare=False)
    warm_before, warm_after, warm_x, warm_row = run(prepare=True)
    assert not cold_before and len(warm_before) == 20
    assert warm_after == warm_before  # nothing built during the run
    assert cold_after <= warm_before
    assert len({k.pair for k, _, _ in cold_after}) >= 3  # the shifts went through 3 pairs
    assert (warm_x, warm_row) == (cold_x, cold_row)
