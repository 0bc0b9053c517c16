"""pyxcp as the XCP master of the ECU emulator, closed loop on python-can's virtual bus.

The loop (plant + ECU, virtual clock) is paused while the master talks (``service_bench``),
so "the next controller step" is exact: a write between two steps shows in the first.
"""

from __future__ import annotations

import logging
import struct
import time
from typing import Any

import pytest

pyxcp_config = pytest.importorskip("pyxcp.config")
from pyxcp.master import Master  # noqa: E402
from pyxcp.transport.transport_ext import FrameAcquisitionPolicy, FrameCategory  # noqa: E402
from pyxcp.types import XcpResponseError  # noqa: E402
from service_bench import ServiceBench  # noqa: E402

import dbc  # noqa: E402
from dbc.services import SERVICE_IDS  # noqa: E402
from ecu_sim.calibration import parameter  # noqa: E402
from ecu_sim.measurements import measurement  # noqa: E402


class DaqCollector(FrameAcquisitionPolicy):
    """pyxcp policy that keeps the DAQ packets (PID + data)."""

    def __init__(self) -> None:
        super().__init__(None)
        self.daq: list[bytes] = []

    def feed(self, category: Any, counter: int, timestamp: int, payload: bytes) -> None:
        if category == FrameCategory.DAQ:
            self.daq.append(bytes(payload))

    def finalize(self) -> None:
        pass


def _master(bench: ServiceBench, policy: Any = None) -> Master:
    app = pyxcp_config.create_application_from_config(
        {
            "Transport": {
                "CAN": {"can_id_master": SERVICE_IDS.xcp_cro, "can_id_slave": SERVICE_IDS.xcp_dto}
            },
            "General": {"disable_error_handling": True},
        },
        log_level=logging.WARNING,
    )
    app.transport.layer = "CAN"
    app.transport.timeout = 5.0
    x = Master("can", config=app, policy=policy, transport_layer_interface=bench.bus())
    x.__enter__()
    return x


@pytest.fixture
def bench():
    b = ServiceBench("upshifts-2-5").start()
    b.advance(3.0)  # in 2nd gear, accelerating, no fault
    yield b
    b.close()


def _f32(data: bytes) -> float:
    return float(struct.unpack("<f", bytes(data))[0])


def test_connect_identify_and_read_a_measurement(bench):
    x = _master(bench)
    try:
        r = x.connect()
        assert r.resource.calpag and r.resource.daq
        assert (r.maxCto, r.maxDto) == (8, 8)
        assert x.identifier(1) == "mcu"
        assert x.identifier(0).startswith("MHEV-MCU-EMU")
        steps = struct.unpack("<I", bytes(x.shortUpload(4, measurement("step_counter").address)))
        assert steps[0] == bench.ecu.steps
        speed = _f32(x.shortUpload(4, measurement("vehicle_speed_kmh").address))
        vcu = bench.ecu.latest[dbc.VcuVehicle]  # the input of the last step
        assert speed == pytest.approx(vcu.vehicle_speed_kmh, rel=1e-6)
        assert speed > 5.0
        avail = _f32(x.shortUpload(4, measurement("torque_avail_nm").address))
        assert avail == pytest.approx(bench.ecu.outputs.torque_avail_nm, rel=1e-6)
        st = x.getStatus()
        assert not st.sessionStatus.daqRunning
        x.disconnect()
    finally:
        x.close()


def test_calibration_write_takes_effect_at_the_next_step_and_out_of_range_refused(bench):
    x = _master(bench)
    try:
        x.connect()
        p = parameter("motor_peak_torque_nm")
        avail = measurement("torque_avail_nm")
        before = _f32(x.shortUpload(4, avail.address))
        steps = bench.ecu.steps
        assert before > 40.0  # the 54 Nm envelope (below base speed in 2nd gear at 3 s)
        x.setMta(p.address)
        x.download(struct.pack("<f", 30.0))
        # nothing has stepped yet: the measurement is still the old step's
        assert bench.ecu.steps == steps
        assert _f32(x.shortUpload(4, avail.address)) == before
        bench.advance(0.01)  # one controller step
        assert bench.ecu.steps == steps + 1
        assert _f32(x.shortUpload(4, avail.address)) <= 30.0 + 1e-6
        assert bench.ecu.params.motor_peak_torque_nm == 30.0
        assert _f32(x.shortUpload(4, p.address)) == 30.0
        # out of range: refused with ERR_OUT_OF_RANGE, calibration unchanged, logged
        x.setMta(p.address)
        with pytest.raises(XcpResponseError) as err:
            x.download(struct.pack("<f", 5000.0))
        assert "ERR_OUT_OF_RANGE" in str(err.value)
        assert bench.ecu.params.motor_peak_torque_nm == 30.0
        log = bench.ecu.page.log
        assert log[0].changes == (("motor_peak_torque_nm", 54.0, 30.0),)
        assert "outside [1, 1000] Nm" in (log[1].error or "")
        # a write to the measurement RAM is write-protected; an unmapped address out of range
        x.setMta(avail.address)
        with pytest.raises(XcpResponseError, match="ERR_WRITE_PROTECTED"):
            x.download(struct.pack("<f", 1.0))
        with pytest.raises(XcpResponseError, match="ERR_OUT_OF_RANGE"):
            x.shortUpload(4, 0x0FF0_0000)
        x.disconnect()
    finally:
        x.close()


def test_daq_at_the_controller_rate_no_lost_samples_over_10_s(bench):
    """DAQ list on event 0 (the controller step): step counter + torque command + mode; over
    10 s of virtual time one DTO per step, consecutive counters, values as the ECU had them."""
    policy = DaqCollector()
    x = _master(bench, policy)
    try:
        x.connect()
        info = x.getDaqProcessorInfo()
        assert info.maxEventChannel == 1
        counter, torque, mode = (measurement(n) for n in ("step_counter", "torque_cmd_nm", "mode"))
        x.freeDaq()
        x.allocDaq(1)
        x.allocOdt(0, 2)  # ODT 0: step counter + mode (5 bytes); ODT 1: torque (4 bytes)
        x.allocOdtEntry(0, 0, 2)
        x.allocOdtEntry(0, 1, 1)
        x.setDaqPtr(0, 0, 0)
        for m in (counter, mode):
            x.writeDaq(0xFF, m.asam_type.size, 0, m.address)
        x.setDaqPtr(0, 1, 0)
        x.writeDaq(0xFF, 4, 0, torque.address)
        x.setDaqListMode(0x00, 0, 0, 1, 0)
        x.startStopDaqList(0x02, 0)
        first_step = bench.ecu.steps + 1
        x.startStopSynch(0x01)
        seen: list[tuple[int, float, int]] = []
        for _ in range(100):  # 10 s in pieces of 0.1 s, noting what the ECU commanded
            bench.advance(0.1)
            o = bench.ecu.outputs
            seen.append((bench.ecu.steps, o.torque_cmd_nm, int(o.mode)))
        last_step = bench.ecu.steps
        x.startStopSynch(0x00)
        n_expected = last_step - first_step + 1
        assert n_expected == 1000  # 10 s at the 10 ms task
        # the listener thread may still be reading the last DTOs off the virtual bus
        for _ in range(500):
            if len(policy.daq) >= 2 * n_expected:
                break
            time.sleep(0.01)
        dtos = policy.daq
        assert len(dtos) == 2 * n_expected
        assert [d[0] for d in dtos] == [0, 1] * n_expected  # PIDs: ODT 0, ODT 1 per step
        counters = [struct.unpack_from("<I", d, 1)[0] for d in dtos[::2]]
        assert counters == list(range(first_step, last_step + 1))
        torques = [struct.unpack_from("<f", d, 1)[0] for d in dtos[1::2]]
        by_step = {c: (tq, d[5]) for c, tq, d in zip(counters, torques, dtos[::2])}
        for step, torque_nm, mode_code in seen:
            assert by_step[step][0] == pytest.approx(torque_nm, abs=1e-4)
            assert by_step[step][1] == mode_code
        assert len({round(t, 3) for t in torques}) > 50  # a live signal, not a constant
        x.disconnect()
    finally:
        x.close()


def test_pyxcp_daq_list_api_measures_every_step(bench):
    """pyxcp's own DAQ layer (``DaqList`` + a ``DaqOnlinePolicy``: it reads the processor and
    resolution info, packs the ODTs, decodes the DTOs) on the controller-step event: 100
    samples per second of virtual time, consecutive step counters."""
    from pyxcp.daq_stim import DaqList, DaqOnlinePolicy

    class Collect(DaqOnlinePolicy):
        def initialize(self) -> None:
            self.rows: list[tuple[int, list[Any]]] = []

        def on_daq_list(self, daq_list: int, ts0: int, ts1: int, payload: list) -> None:
            self.rows.append((daq_list, list(payload)))

        def finalize(self) -> None:
            pass

    names = ("step_counter", "torque_cmd_nm", "mode")
    types = {"step_counter": "U32", "torque_cmd_nm": "F32", "mode": "U8"}
    daq = DaqList(
        name="controller_step",
        event_num=0,
        stim=False,
        enable_timestamps=False,
        measurements=[(n, measurement(n).address, 0, types[n]) for n in names],
        priority=0,
        prescaler=1,
    )
    # an explicit logger: without one pyxcp builds its global application from sys.argv
    # (pytest's command line); and then pyxcp 0.29 leaves pid_off unset, so set it here
    policy = Collect([daq], logger=logging.getLogger("test.daq"))
    policy.pid_off = False
    x = _master(bench, policy)
    try:
        x.connect()
        policy.setup()
        first = bench.ecu.steps + 1
        policy.start()
        bench.advance(1.0)
        last = bench.ecu.steps
        policy.stop()
        # pyxcp's listener thread may still be decoding the last DTOs (a loaded machine)
        deadline = time.monotonic() + 30.0
        while len(policy.rows) < last - first + 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        headers = [h[0] for h in daq.headers]  # pyxcp may reorder to pack the ODTs
        counters = [row[headers.index("step_counter")] for _, row in policy.rows]
        assert last - first + 1 == 100
        assert counters == list(range(first, last + 1)), (
            f"{len(counters)} samples, first {counters[:3]}, last {counters[-3:]}, "
            f"expected {first}..{last}; DTOs seen by the slave: {bench.ecu.services.xcp.stats}"
        )
        modes = {row[headers.index("mode")] for _, row in policy.rows}
        assert modes <= set(range(8))
        x.disconnect()
    finally:
        x.close()


def test_bad_requests_on_the_bus_get_negative_responses_and_the_ecu_runs_on(bench):
    """Raw frames on 0x7F0 (no master library): while disconnected no answer; then unknown
    command, too short, outside the pages, extended address; the ECU keeps stepping."""
    import can

    bus = bench.bus()

    def ask(data: bytes) -> bytes | None:
        bus.send(can.Message(arbitration_id=SERVICE_IDS.xcp_cro, data=data, is_extended_id=False))
        bench.advance(0.002)
        got = None
        while (m := bus.recv(0.2)) is not None:
            if m.arbitration_id == SERVICE_IDS.xcp_dto:
                got = bytes(m.data)
        return got

    steps = bench.ecu.steps
    assert ask(b"\xfd") is None  # GET_STATUS while disconnected: ignored, as XCP says
    assert ask(b"\xff\x00")[0] == 0xFF  # CONNECT
    assert ask(b"\x42") == b"\xfe\x20"  # ERR_CMD_UNKNOWN
    assert ask(b"\xf6\x00") == b"\xfe\x21"  # SET_MTA too short: ERR_CMD_SYNTAX
    assert ask(b"\xf4\x04\x00\x00\x00\x00\x00\x0f") == b"\xfe\x22"  # outside: ERR_OUT_OF_RANGE
    assert ask(b"\xf4\x04\x00\x05\x00\x00\x02\x00") == b"\xfe\x22"  # address extension 5
    assert ask(b"") is None  # an empty frame
    assert ask(b"\xfe") == b"\xff"  # DISCONNECT
    bench.advance(0.1)
    assert bench.ecu.steps >= steps + 10
    assert bench.ecu.services.xcp.stats["errors"] == 4
