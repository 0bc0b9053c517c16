"""udsoncan (over can-isotp) as the tester of the ECU emulator's UDS server, closed loop on
python-can's virtual bus, with E2E CRC faults injected by the bench on EMS_Engine.

Timeline (virtual time): one corrupted frame at 3.5 s; 30 corrupted frames (0.3 s) from 5.0 s;
a clear at 5.6 s; the same persisting fault from 7.0 s.
"""

from __future__ import annotations

import pytest

udsoncan = pytest.importorskip("udsoncan")
pytest.importorskip("isotp")
from service_bench import ServiceBench  # noqa: E402

from ecu_sim.dtc import Status  # noqa: E402
from hil.bus.diag import uds_client  # noqa: E402
from hil.faults.specs import parse_fault_spec  # noqa: E402

E2E_CRC = 0xC41500
FAULTS = (
    "crc:EMS_Engine@3.5-3.505",
    "crc:EMS_Engine@5.0-5.3",
    "crc:EMS_Engine@7.0-7.3",
)


@pytest.fixture(scope="module")
def bench():
    b = ServiceBench("upshifts-2-5", faults=tuple(parse_fault_spec(f) for f in FAULTS)).start()
    yield b
    b.close()


def _status(client, mask: int = 0xFF) -> dict[int, int]:
    r = client.get_dtc_by_status_mask(mask)
    return {d.id: d.status.get_byte_as_int() for d in r.service_data.dtcs}


def _to(bench: ServiceBench, t_s: float) -> None:
    bench.advance(t_s - bench.t_s)


def test_crc_fault_dtc_status_bits_clear_and_set_again(bench):
    with uds_client(bench.bus()) as c:
        _to(bench, 3.4)
        assert _status(c) == {}  # a clean run: nothing stored after the enable delay
        n = c.get_number_of_dtc_by_status_mask(0xFF).service_data
        assert n.dtc_count == 0 and n.status_availability.get_byte_as_int() == 0x7F

        # one corrupted frame: pending, failed this cycle and since clear; not confirmed,
        # and no longer failing
        _to(bench, 3.6)
        s = _status(c)
        pending = (
            Status.TEST_FAILED_THIS_OPERATION_CYCLE
            | Status.PENDING
            | Status.TEST_FAILED_SINCE_LAST_CLEAR
        )
        assert s[E2E_CRC] == pending == 0x26
        # the snapshot: taken at detection (the step after the corrupted frame)
        snap = c.get_dtc_snapshot_by_dtc_number(E2E_CRC, record_number=1).service_data.dtcs[0]
        values = {sn.did: sn.data for sn in snap.snapshots}
        assert 3.5 <= values[0x0105] <= 3.53  # time, s
        assert values[0x0100] > 10.0  # vehicle speed, km/h: driving
        # the bench's own view of the same DTC
        assert bench.ecu.services.faults.records[E2E_CRC].status == 0x26

        # a persisting fault: testFailed and confirmed while it lasts
        _to(bench, 5.2)
        assert _status(c)[E2E_CRC] == pending | Status.TEST_FAILED | Status.CONFIRMED == 0x2F
        _to(bench, 5.5)
        assert _status(c)[E2E_CRC] == 0x2E  # gone: no longer testFailed, still confirmed
        assert E2E_CRC in _status(c, Status.CONFIRMED)

        # ClearDiagnosticInformation: removed (no bit of the usual mask 0x2F set)
        c.clear_dtc(0xFFFFFF)
        _to(bench, 5.6)
        assert E2E_CRC not in _status(c, 0x2F)
        assert c.get_number_of_dtc_by_status_mask(0x2F).service_data.dtc_count == 0
        snap = c.get_dtc_snapshot_by_dtc_number(E2E_CRC, record_number=1).service_data.dtcs[0]
        assert snap.snapshots == []  # the snapshot went with it

        # the fault again: set again, confirmed, with a new snapshot
        _to(bench, 7.2)
        assert _status(c)[E2E_CRC] == 0x2F
        snap = c.get_dtc_snapshot_by_dtc_number(E2E_CRC, record_number=1).service_data.dtcs[0]
        assert 7.0 <= {sn.did: sn.data for sn in snap.snapshots}[0x0105] <= 7.03


def test_session_tester_present_read_did_and_negative_responses(bench):
    with uds_client(bench.bus()) as c:
        r = c.change_session(3)
        assert r.service_data.session_echo == 3
        assert c.tester_present().positive
        values = c.read_data_by_identifier([0xF195, 0xF804, 0x0100, 0x0103]).service_data.values
        assert values[0xF195].startswith("MHEV-MCU-EMU")
        assert values[0xF804].startswith("MCU-CAL-")
        ecu = bench.ecu
        assert values[0x0100] == pytest.approx(ecu.services.live.vehicle_speed_kmh, abs=0.005)
        assert values[0x0103] == int(ecu.outputs.mode)
        # the calibration ID follows the page: a calibration write changes it
        assert ecu.page.set("boost_torque_nm", 40.0, bench.t_s) is None
        new = c.read_data_by_identifier([0xF804]).service_data.values[0xF804]
        assert new != values[0xF804]
        # raw requests (udsoncan refuses unknown DIDs before sending)
        rdbi = udsoncan.services.ReadDataByIdentifier
        for req, code in (
            (udsoncan.Request(rdbi, data=bytes((0x12, 0x34))), 0x31),  # requestOutOfRange
            (udsoncan.Request(rdbi, data=bytes((0xF1,))), 0x13),  # incorrectMessageLength
            (
                udsoncan.Request(udsoncan.services.RoutineControl, subfunction=1, data=b"\x02\x00"),
                0x11,
            ),
        ):
            with pytest.raises(udsoncan.exceptions.NegativeResponseException) as err:
                c.send_request(req)
            assert err.value.response.code == code
        with pytest.raises(udsoncan.exceptions.NegativeResponseException) as err:
            c.change_session(2)  # programming: not here
        assert err.value.response.code == 0x12  # subFunctionNotSupported
        c.change_session(1)
