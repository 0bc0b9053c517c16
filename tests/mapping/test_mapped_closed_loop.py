"""Closed loop through the ACME example mapping on the virtual bus (issue 8).

The plant node talks the example DBC through the mapping; the project's ECU emulator sits
behind :class:`hil.bus.mapped.SupplierEcuBus`, i.e. it is a "supplier ECU" that only sees the
example matrix. Up-shifts 2-5 must fill the torque hole as on the contract (>= 80 % of the
motor envelope while the clutch is open), and every frame on the bus must be a frame of the
example DBC.
"""

from __future__ import annotations

import can
import cantools
import pytest

from dbc.mapped.format import example_paths
from dbc.mapped.quantities import Direction
from hil.bus.mapped import SupplierEcuBus
from hil.env.scenarios import get_scenario
from hil.restbus.plantnode import PlantNodeConfig
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")


@pytest.fixture(scope="module")
def mapped_run(example_mapping, tmp_path_factory):
    log = tmp_path_factory.mktemp("mapped") / "bus.log"
    adapters = []

    def wrap(plant_bus, ecu_bus):
        adapter = SupplierEcuBus(ecu_bus, example_mapping)
        adapters.append(adapter)
        return plant_bus, adapter

    res = run_closed_loop(
        RunConfig(
            vehicle=VEHICLE,
            scenario=get_scenario("upshifts-2-5"),
            plant=PlantNodeConfig(mapping=example_mapping),
            wrap_buses=wrap,
            can_log_path=str(log),
        )
    )
    return res, adapters[0], log


def test_three_upshifts_with_torque_fill(mapped_run):
    res, _, _ = mapped_run
    shifts = res.summary["shifts"]
    assert [(s["from_gear"], s["to_gear"]) for s in shifts] == [(2, 3), (3, 4), (4, 5)]
    for s in shifts:
        assert s["fill_ratio"] >= 0.80, s


def test_same_fill_as_on_the_contract(mapped_run):
    """The matrix changes the bits, not the physics: hole areas within 5 % (+0.05 Nms) of the
    contract run's (quantisation of the example's signals is all that differs)."""
    res, _, _ = mapped_run
    ref = run_closed_loop(RunConfig(vehicle=VEHICLE, scenario=get_scenario("upshifts-2-5")))
    for a, b in zip(res.summary["shifts"], ref.summary["shifts"]):
        assert a["hole_area_nms"] == pytest.approx(b["hole_area_nms"], rel=0.05, abs=0.05)
        assert a["fill_ratio"] == pytest.approx(b["fill_ratio"], abs=0.02)


def test_no_frame_rejected_anywhere(mapped_run):
    res, adapter, _ = mapped_run
    fr = res.summary["frames"]
    assert fr["plant_rejected"] == {} and fr["ecu_rejected"] == {}
    assert adapter.rx_parser.stats.total_rejected == 0
    assert fr["plant_saturated"] == {}
    # 15 s: 10 ms messages 1500 frames, 20 ms 750 (the battery's two pages share its 1500)
    assert fr["plant_sent"] == {
        "ECM_EngData": 1500,
        "TCM_GearClutch": 1500,
        "VCM_VehData": 750,
        "PIM_MotorState": 1500,
        "BECM_Pack": 1500,
    }
    assert fr["plant_received"]["MCU_TorqueCmd"] == pytest.approx(1500, abs=2)
    # MCU_Status has no place in the example matrix: the adapter drops it, nothing else
    assert set(adapter.untranslated) == {"MCU_Status"}


def test_every_frame_on_the_bus_is_an_example_dbc_frame(mapped_run, example_mapping):
    _, _, log = mapped_run
    db = cantools.database.load_file(example_paths()[1], strict=True)
    tx = example_mapping.frame_keys(Direction.TX)
    rx = example_mapping.frame_keys(Direction.RX)
    seen: dict[str, int] = {}
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            key = (msg.arbitration_id, msg.is_extended_id)
            assert key in tx | rx, f"0x{msg.arbitration_id:X} is not a mapped message"
            m = db.get_message_by_frame_id(msg.arbitration_id)
            assert m.is_extended_frame == msg.is_extended_id and m.length == msg.dlc
            decoded = m.decode(bytes(msg.data), decode_choices=True)  # raises if it cannot
            assert decoded
            seen[m.name] = seen.get(m.name, 0) + 1
    assert set(seen) == {
        "ECM_EngData",
        "TCM_GearClutch",
        "VCM_VehData",
        "PIM_MotorState",
        "BECM_Pack",
        "EDU_TrqReq",
    }
    assert seen["EDU_TrqReq"] == pytest.approx(1500, abs=2)


def test_torque_request_in_percent_of_54_nm(mapped_run):
    """During the fills the torque request on the wire is a large share of 54 Nm."""
    _, _, log = mapped_run
    db = cantools.database.load_file(example_paths()[1], strict=True)
    with can.LogReader(str(log)) as reader:
        pct = [
            db.decode_message(m.arbitration_id, m.data)["EDU_TrqReqPct"]
            for m in reader
            if m.arbitration_id == 0x1A0 and not m.is_extended_id
        ]
    assert max(pct) >= 50.0  # >= 27 Nm at some point of the fills
    assert all(-100.0 <= p <= 100.0 for p in pct)
