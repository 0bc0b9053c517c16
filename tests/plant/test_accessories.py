"""The 12 V accessory load (plant/accessories.py): who pays for it, in both kernels.

Mild hybrid: the pack delivers ``P / eta_dcdc`` more, at any speed, engine on or off.
Conventional car: the alternator takes ``P / (eta_alt omega_e)`` off the crank. Off by default
(the built-in vehicles unchanged); a vehicle file switches it on.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from plant.accessories import AccessoryParams, alternator_torque_nm, hv_load_w
from plant.errors import VehicleFileError
from plant.model import Plant, PlantInputs
from plant.vehicle import load_vehicle

LOAD_W = 350.0  # EU 2017/785: the type-approval electrical power requirement
HYBRID = load_vehicle("reference", {"accessories.load_w": LOAD_W})
CONVENTIONAL = HYBRID.without_motor()


def test_off_by_default_in_the_built_in_vehicles() -> None:
    for name in ("reference", "paper-as-printed"):
        assert load_vehicle(name).accessories.load_w == 0.0


def test_supply_rules() -> None:
    p = AccessoryParams(load_w=LOAD_W)
    assert hv_load_w(p, True) == pytest.approx(LOAD_W / 0.93, rel=1e-12)
    assert hv_load_w(p, False) == 0.0
    w = 2000.0 * 3.141592653589793 / 30.0
    assert alternator_torque_nm(p, False, w) == pytest.approx(LOAD_W / 0.67 / w, rel=1e-12)
    assert alternator_torque_nm(p, True, w) == 0.0
    # below the cut-in speed the torque fades linearly to zero (no singularity at standstill)
    w_cut = p.alternator_cut_in_rad_s
    t_cut = alternator_torque_nm(p, False, w_cut)
    assert alternator_torque_nm(p, False, 0.5 * w_cut) == pytest.approx(0.5 * t_cut, rel=1e-12)
    assert alternator_torque_nm(p, False, 0.0) == 0.0
    assert alternator_torque_nm(AccessoryParams(), False, w) == 0.0


@pytest.mark.parametrize("kernel", ["python", "numba"])
def test_hybrid_pack_carries_the_load_through_the_dcdc(kernel: str) -> None:
    """Same state, same inputs: the pack's terminal power is higher by P / eta_dcdc."""
    if kernel == "numba":
        pytest.importorskip("numba", reason="the fast extra (numba) is not installed")
    base = Plant(load_vehicle("reference"), 1e-3, kernel=kernel)
    aux = Plant(HYBRID, 1e-3, kernel=kernel)
    s = base.initial_state(vehicle_speed_kmh=50.0, gear=3)
    for u in (PlantInputs(30.0, 0.0, 3, 20.0), PlantInputs(0.0, 0.0, 3, -25.0)):
        a, b = base.step(s, u), aux.step(s, u)
        assert b.battery_power_w - a.battery_power_w == pytest.approx(LOAD_W / 0.93, rel=1e-3)
        assert b.battery.soc < a.battery.soc
        assert b.engine_torque_nm == a.engine_torque_nm  # the crank does not see it
    # engine stopped (stop-start): the pack still feeds the 12 V net
    off = PlantInputs(0.0, 100.0, 0, 0.0, engine_on=False)
    s0 = base.initial_state(vehicle_speed_kmh=0.0, gear=0, clutch_locked=False)
    assert aux.step(s0, off).battery_power_w == pytest.approx(LOAD_W / 0.93, rel=1e-9)


@pytest.mark.parametrize("kernel", ["python", "numba"])
def test_conventional_alternator_loads_the_crank(kernel: str) -> None:
    """Same state, same throttle: the held engine torque is lower by P / (eta_alt omega_e);
    the pack is not touched."""
    if kernel == "numba":
        pytest.importorskip("numba", reason="the fast extra (numba) is not installed")
    base = Plant(load_vehicle("reference").without_motor(), 1e-3, kernel=kernel)
    aux = Plant(CONVENTIONAL, 1e-3, kernel=kernel)
    s = base.initial_state(vehicle_speed_kmh=50.0, gear=3)
    u = PlantInputs(30.0, 0.0, 3, 0.0)
    a, b = base.step(s, u), aux.step(s, u)
    w_e = base.speeds_rad_s(s)["e"]
    assert a.engine_torque_nm - b.engine_torque_nm == pytest.approx(LOAD_W / 0.67 / w_e, rel=1e-9)
    assert b.battery_power_w == a.battery_power_w == 0.0


def test_conventional_idle_burns_more_fuel_with_the_load() -> None:
    """Declutched at idle for 20 s: the idle controller holds the speed against the
    alternator, and the extra fuel is the load over the engine's marginal efficiency at idle
    (loose: 0.15-0.45 of the extra fuel energy reaches the 12 V net, alternator included:
    0.67 x an idle marginal efficiency of 0.2-0.6)."""
    dt, n = 1e-3, 20000
    out = {}
    for name, veh in (("base", load_vehicle("reference").without_motor()), ("aux", CONVENTIONAL)):
        p = Plant(veh, dt)
        s = p.initial_state(vehicle_speed_kmh=0.0, gear=0, clutch_locked=False)
        u = PlantInputs(0.0, 100.0, 0, 0.0)
        for _ in range(n):
            s = p.step(s, u)
        out[name] = (s.fuel_g, p.speeds_rad_s(s)["e"])
    (f0, w0), (f1, w1) = out["base"], out["aux"]
    assert w1 == pytest.approx(w0, rel=0.02)  # idle held
    lhv_j_g = 43e3  # petrol, ~43 MJ/kg
    share = LOAD_W * n * dt / ((f1 - f0) * lhv_j_g)
    assert 0.15 <= share <= 0.45, share


@pytest.mark.parametrize("vehicle", [HYBRID, CONVENTIONAL], ids=["hybrid", "conventional"])
def test_ledger_closes_with_the_load(vehicle) -> None:
    """The mechanical ledger still balances the stored energy with the load on (the
    alternator's work leaves through the engine's net crank work; the DC/DC is electrical
    and outside this ledger): the load breaks nothing in the closure."""
    p = Plant(vehicle, 1e-3, energy=True)
    s0 = s = p.initial_state(vehicle_speed_kmh=40.0, gear=3)
    for k in range(3000):
        thr = 60.0 if k < 1500 else 0.0
        s = p.step(s, PlantInputs(thr, 0.0, 3, 15.0 if vehicle.motor_present else 0.0))
    stored = p.stored_energy_j(s) - p.stored_energy_j(s0)
    assert stored == pytest.approx(s.energy.net_input_j, rel=1e-6, abs=1e-3)


def test_kernels_agree_with_the_load_step_by_step() -> None:
    """Both kernels, both cars, energy ledger on: each step agrees to 1e-9 (as
    tests/plant/test_kernels.py for the default vehicle)."""
    pytest.importorskip("numba", reason="the fast extra (numba) is not installed")
    from tests.plant.test_kernels import _mismatches, launch_and_shift, stop_start

    for vehicle, inputs_at in ((HYBRID, stop_start), (CONVENTIONAL, launch_and_shift)):
        py = Plant(vehicle, 1e-3, kernel="python", energy=True)
        nb = Plant(vehicle, 1e-3, kernel="numba", energy=True)
        s = py.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
        for k in range(6000):
            u = inputs_at((k + 0.5) * 1e-3)
            if not vehicle.motor_present:
                u = dataclasses.replace(u, motor_torque_cmd_nm=0.0)
            a, b = py.step(s, u), nb.step(s, u)
            bad = _mismatches(a, b)
            assert not bad, f"{vehicle.motor_present} step {k}: " + "; ".join(bad[:4])
            s = a


@pytest.mark.parametrize(
    ("soc", "cmd_nm", "limit"),
    [(0.895, -54.0, "charge"), (0.202, 54.0, "discharge")],
    ids=["near-soc-max-regenerating", "near-soc-min-motoring"],
)
def test_kernels_agree_where_the_pack_limits_bind(soc: float, cmd_nm: float, limit: str) -> None:
    """Near the SOC window's edges the pack's limits bind with the DC/DC's share in them:
    both kernels agree step by step (1e-9), the motor is limited, and the pack's power stays
    inside its limits (the DC/DC's draw counted first)."""
    pytest.importorskip("numba", reason="the fast extra (numba) is not installed")
    from plant.battery import power_limits_at_w
    from tests.plant.test_kernels import _mismatches

    py = Plant(HYBRID, 1e-3, kernel="python")
    nb = Plant(HYBRID, 1e-3, kernel="numba")
    s = py.initial_state(vehicle_speed_kmh=60.0, gear=3, soc=soc)
    u = PlantInputs(20.0, 0.0, 3, cmd_nm)
    bp = HYBRID.battery
    for k in range(300):
        p_dis, p_chg = power_limits_at_w(bp, s.battery.soc, bp.open_circuit_voltage(s.battery.soc))
        a, b = py.step(s, u), nb.step(s, u)
        bad = _mismatches(a, b)
        assert not bad, f"step {k}: " + "; ".join(bad[:4])
        assert -p_chg - 1e-6 <= a.battery_power_w <= p_dis + 1e-6
        s = a
    assert s.motor_limited
    p_dis, p_chg = power_limits_at_w(bp, s.battery.soc, bp.open_circuit_voltage(s.battery.soc))
    if limit == "charge":  # what the motor may charge is the limit plus the DC/DC's draw
        assert s.battery_power_w == pytest.approx(-p_chg, rel=0.05, abs=5.0)
    else:
        assert s.battery_power_w == pytest.approx(p_dis, rel=0.05, abs=5.0)


def test_kernels_agree_below_the_alternator_cut_in() -> None:
    """The conventional car crawling in 1st with the clutch locked, the engine below 400 rpm
    (the alternator's fade): both kernels agree step by step."""
    pytest.importorskip("numba", reason="the fast extra (numba) is not installed")
    from tests.plant.test_kernels import _mismatches

    py = Plant(CONVENTIONAL, 1e-3, kernel="python")
    nb = Plant(CONVENTIONAL, 1e-3, kernel="numba")
    s = py.initial_state(vehicle_speed_kmh=3.0, gear=1, clutch_locked=True)
    w0 = py.speeds_rad_s(s)["e"]
    assert 0.0 < w0 < CONVENTIONAL.accessories.alternator_cut_in_rad_s
    u = PlantInputs(5.0, 0.0, 1, 0.0)
    for k in range(200):
        a, b = py.step(s, u), nb.step(s, u)
        bad = _mismatches(a, b)
        assert not bad, f"step {k}: " + "; ".join(bad[:4])
        s = a
    t_alt = alternator_torque_nm(CONVENTIONAL.accessories, False, w0)
    assert 0.0 < t_alt < LOAD_W / 0.67 / CONVENTIONAL.accessories.alternator_cut_in_rad_s


def test_vehicle_file_section(tmp_path: Path) -> None:
    """``[accessories]`` is optional; its keys are checked like every other."""
    full = (Path(__file__).parents[2] / "plant/data/vehicles/reference.toml").read_text()
    src = full.split("\n[accessories]")[0]  # the file without the table
    f = tmp_path / "v.toml"
    f.write_text(src)
    assert load_vehicle(f).accessories == AccessoryParams()
    f.write_text(src + "\n[accessories]\nload_w = 750.0\nalternator_efficiency = 0.7\n")
    v = load_vehicle(f)
    assert v.accessories == AccessoryParams(load_w=750.0, alternator_efficiency=0.7)
    f.write_text(src + "\n[accessories]\nload_w = 350.0\ndcdc_efficiency = 1.5\n")
    with pytest.raises(VehicleFileError, match=r"accessories\.dcdc_efficiency.*outside"):
        load_vehicle(f)
    f.write_text(src + "\n[accessories]\nload_kw = 0.35\n")
    with pytest.raises(VehicleFileError, match="load_kw"):
        load_vehicle(f)
