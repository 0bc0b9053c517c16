"""Free vibration (eqs. 12-13) against the paper's Table 2 and closed-form cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant.driveline import build_topology
from plant.modal import modes, modes_for
from plant.paper import paper_tables
from plant.vehicle import load_vehicle

TABLES = paper_tables()


@pytest.fixture(scope="module")
def printed():
    return load_vehicle("paper-as-printed")


@pytest.mark.parametrize("model", ["ice", "mhev"])
@pytest.mark.parametrize("gear", [1, 2, 3, 4, 5])
def test_table2_frequencies_within_0p01_percent(printed, model, gear):
    v = printed.with_motor() if model == "mhev" else printed.without_motor()
    ms = [m for m in modes_for(v.driveline, gear=gear) if not m.rigid]
    paper = [row[gear - 1] for row in TABLES.frequency_hz[model]]
    assert len(ms) == len(paper)
    for m, f_paper in zip(ms, paper):
        assert m.natural_frequency_hz == pytest.approx(f_paper, rel=1e-4)


@pytest.mark.parametrize("model", ["ice", "mhev"])
def test_table1_damping_ratios_to_printed_digits(printed, model):
    v = printed.with_motor() if model == "mhev" else printed.without_motor()
    ms = [m for m in modes_for(v.driveline, gear=1) if not m.rigid]
    for m, printed_z in zip(ms, TABLES.damping_percent_gear1[model]):
        decimals = len(repr(printed_z).split(".")[1])
        assert round(m.damping_ratio_percent, decimals) == pytest.approx(printed_z, abs=1e-12)


def test_rigid_body_modes_counted(printed):
    v = printed.with_motor()
    locked = modes_for(v.driveline, gear=3, clutch_locked=True)
    opened = modes_for(v.driveline, gear=3, clutch_locked=False)
    assert sum(m.rigid for m in locked) == 1 and len(locked) == 7
    assert sum(m.rigid for m in opened) == 2 and len(opened) == 8


def test_two_inertia_closed_form(printed):
    """Clutch open, neutral: the engine-side chain alone; check against a hand-made 2-DOF.

    Make everything but engine and flywheel negligible: the e-F pair on the crankshaft
    spring has f = sqrt(k (1/J1 + 1/J2)) / 2 pi.
    """
    d = dataclasses.replace(
        printed.driveline, clutch_spring_stiffness_nm_rad=1e-9, clutch_spring_damping_nms_rad=0.0
    )
    topo = build_topology(d, clutch_locked=False, gear=1)
    f = max(m.natural_frequency_hz for m in modes(topo))
    k, j1, j2 = d.crankshaft_stiffness_nm_rad, d.engine_inertia_kg_m2, d.flywheel_inertia_kg_m2
    f_exact = math.sqrt(k * (1 / j1 + 1 / j2)) / (2 * math.pi)
    # the highest mode is the input-shaft one; the e-F mode must be among them
    freqs = [m.natural_frequency_hz for m in modes(topo)]
    assert min(abs(x - f_exact) for x in freqs) < 1e-6 * f_exact
    assert f >= f_exact


def test_reference_car_shuffle_mode_range():
    """Real ratios: the shuffle mode sits near 1.65 Hz (1st) .. 4.2 Hz (5th) (docs/model.md)."""
    v = load_vehicle("reference").without_motor()
    shuffle = [
        [m for m in modes_for(v.driveline, gear=g) if m.oscillating][-1].natural_frequency_hz
        for g in range(1, 6)
    ]
    assert shuffle[0] == pytest.approx(1.65, abs=0.02)
    assert shuffle[-1] == pytest.approx(4.18, abs=0.03)
    assert np.all(np.diff(shuffle) > 0)


def test_mode_shapes_shuffle_moves_vehicle_last(printed):
    v = load_vehicle("reference")
    ms = modes_for(v.driveline, gear=1)
    shuffle = [m for m in ms if m.oscillating][-1]
    # in the shuffle mode the wheel/vehicle node barely moves against the light engine side
    w = shuffle.nodes.index("w")
    e = shuffle.nodes.index("e")
    assert abs(shuffle.shape[w]) < 0.1 * abs(shuffle.shape[e])


def _shuffle_modes(vehicle):
    return [
        [m for m in modes_for(vehicle.driveline, gear=g) if m.oscillating][-1]
        for g in range(1, vehicle.driveline.n_gears + 1)
    ]


@pytest.mark.parametrize("motor", [False, True])
def test_reference_car_shuffle_damping_in_the_real_range(motor):
    """The tyre slip element damps the shuffle at 5-15 % in every gear (real cars: 5-15 %)."""
    v = load_vehicle("reference")
    v = v.with_motor() if motor else v.without_motor()
    assert v.driveline.tyre_element
    # c = n C_kappa r^2 / V_ref from the vehicle file's sourced values
    d = v.driveline
    assert d.tyre_slip_damping_nms_rad == pytest.approx(2 * 102000.0 * 0.312**2 / 11.11, rel=1e-12)
    zeta = [m.damping_ratio_percent for m in _shuffle_modes(v)]
    assert all(5.0 <= z <= 15.0 for z in zeta), zeta
    assert np.all(np.diff(zeta) < 0)  # lighter damping at the higher gears' higher frequency


def test_tyre_element_is_one_overdamped_mode_and_one_more_node():
    v = load_vehicle("reference").without_motor()
    topo = build_topology(v.driveline, clutch_locked=True, gear=3)
    assert "t" in topo.nodes and topo.has_spring("tyre_slip")
    ms = modes(topo)
    over = [m for m in ms if not m.rigid and not m.oscillating]
    assert len(over) == 1 and over[0].damping_ratio == pytest.approx(1.0)
    # the slip mode: wheel against car through the damper, lambda = -c (1/I_t + 1/I_w)
    d = v.driveline
    i_v = d.wheel_vehicle_inertia_kg_m2 - d.driven_wheel_inertia_kg_m2
    lam = d.tyre_slip_damping_nms_rad * (1 / d.driven_wheel_inertia_kg_m2 + 1 / i_v)
    # the drive shaft couples a little: within 2 %
    assert over[0].natural_frequency_hz * 2 * math.pi == pytest.approx(lam, rel=0.02)
    # total inertia unchanged by the split
    assert topo.inertia_kg_m2[topo.index("t")] + topo.inertia_kg_m2[
        topo.index("w")
    ] == pytest.approx(d.wheel_vehicle_inertia_kg_m2)


def test_paper_as_printed_has_no_tyre_element(printed):
    assert not printed.driveline.tyre_element
    topo = build_topology(printed.driveline, clutch_locked=True, gear=1)
    assert "t" not in topo.nodes and not topo.has_spring("tyre_slip")
