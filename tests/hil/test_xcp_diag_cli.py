"""`hil xcp`, `hil diag`, `hil a2l` through main([...]) against the emulator on a virtual bus;
`hil ecu --xcp --uds` as the bench runs it (wall clock, no plant: every input times out)."""

from __future__ import annotations

import json
import threading
import uuid

import pytest

pytest.importorskip("pyxcp")
pytest.importorskip("udsoncan")
from service_bench import ServiceBench

from hil.cli.main import main


@pytest.fixture(scope="module")
def bench():
    b = ServiceBench("upshifts-2-5").start()
    b.advance(2.0)
    yield b
    b.close()


def _bus(bench: ServiceBench) -> list[str]:
    return ["-i", "virtual", "-c", bench.channel]


def test_xcp_get_set_and_refusal(bench, capsys):
    assert main(["xcp", "get", "fill_handback_rate_nm_s", "--json", *_bus(bench)]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["value"] == 200.0 and got["unit"] == "Nm/s"
    assert main(["xcp", "set", "fill_handback_rate_nm_s", "150", "--json", *_bus(bench)]) == 0
    got = json.loads(capsys.readouterr().out)
    assert (got["previous"], got["value"]) == (200.0, 150.0)
    assert bench.ecu.params.fill_handback_rate_nm_s == 150.0
    assert main(["xcp", "set", "antijerk_gain_nms_rad[1]", "30", *_bus(bench)]) == 0
    assert bench.ecu.params.antijerk_gain_nms_rad[1] == 30.0
    capsys.readouterr()
    # out of range: one line, exit 2, unchanged
    assert main(["xcp", "set", "fill_handback_rate_nm_s", "1e7", *_bus(bench)]) == 2
    err = capsys.readouterr().err
    assert "ERR_OUT_OF_RANGE" in err and len(err.strip().splitlines()) == 1
    assert bench.ecu.params.fill_handback_rate_nm_s == 150.0
    assert main(["xcp", "set", "torque_cmd_nm", "3", *_bus(bench)]) == 2  # a measurement
    assert main(["xcp", "get", "no_such_thing", *_bus(bench)]) == 2
    assert "no such characteristic" in capsys.readouterr().err
    assert main(["xcp", "get", "step_counter", "--json", *_bus(bench)]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == bench.ecu.steps


def test_diag_read_dtc_clear(bench, capsys):
    assert main(["diag", "read", "software_version", "0x0103", "--json", *_bus(bench)]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["0xF195"].startswith("MHEV-MCU-EMU") and got["0x0103"] == int(bench.ecu.outputs.mode)
    assert main(["diag", "dtc", "--json", *_bus(bench)]) == 0
    assert json.loads(capsys.readouterr().out) == []
    assert main(["diag", "clear", *_bus(bench)]) == 0
    assert "now: 0" in capsys.readouterr().out
    assert main(["diag", "read", "bogus", *_bus(bench)]) == 2


@pytest.mark.wallclock
def test_hil_ecu_with_services_alone_on_a_bus(capsys):
    """`hil ecu --xcp --uds` for 2 s with no plant: a master writes a calibration, a tester
    reads the timeout DTCs; the ECU's summary logs the write and the stored DTCs."""
    channel = f"ecu-{uuid.uuid4().hex}-x"
    bus = ["-i", "virtual", "-c", channel]
    results: dict[str, object] = {}

    def client() -> None:
        import time

        time.sleep(1.0)  # the ECU is up and past the DTC enable delay
        results["xcp"] = main(["xcp", "set", "boost_torque_nm", "33", *bus])
        results["diag"] = main(["diag", "dtc", "--json", *bus])

    t = threading.Thread(target=client)
    t.start()
    code = main(["ecu", "--xcp", "--uds", "--duration", "2.5", "--json", *bus])
    t.join(30)
    out = capsys.readouterr().out
    assert code == 0 and results == {"xcp": 0, "diag": 0}
    summary = json.loads(out[out.index('{\n "services"') :])
    writes = summary["services"]["calibration_writes"]
    assert len(writes) == 1 and "boost_torque_nm 54.0 -> 33.0" in writes[0]
    dtcs, _ = json.JSONDecoder().raw_decode(out[out.index("[") :])
    codes = {d["code"] for d in dtcs}
    assert {"U0100-00", "U0101-00", "U0122-00", "U0298-00", "U0111-00"} <= codes
    assert summary["services"]["dtcs"]["U0100-00"] == "0x2F"


def test_simulate_reports_the_stored_dtcs(capsys):
    """`hil simulate --dtc`: a 0.3 s CRC fault on EMS_Engine leaves the E2E CRC DTC, the EMS
    timeout (no valid frame for > 50 ms) and the derating, confirmed, first failed at 2.0 s."""
    code = main(
        ["simulate", "upshifts-2-5", "--duration", "4", "--fault", "crc:EMS_Engine@2-2.3"]
        + ["--dtc", "--json"]
    )
    assert code == 0
    dtcs = {d["code"]: d for d in json.loads(capsys.readouterr().out)["dtcs"]}
    assert set(dtcs) == {"U0415-00", "U0100-00", "P0A0F-00"}
    for d in dtcs.values():
        assert d["status"] == "0x2E" and "confirmedDTC" in d["bits"]
        assert 2.0 <= d["first_failed_s"] <= 2.06
    assert main(["simulate", "upshifts-2-5", "--duration", "2", "--dtc", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["dtcs"] == []


def test_xcp_with_an_a2l_as_for_a_real_ecu(bench, capsys, tmp_path):
    """`hil xcp --a2l FILE`: names, addresses, types and the CAN IDs from the A2L (here the
    emulator's own, written by `hil a2l`), as a bench would use a real ECU's."""
    pytest.importorskip("pya2l")
    a2l = tmp_path / "mcu.a2l"
    assert main(["a2l", "--out", str(a2l)]) == 0
    capsys.readouterr()
    args = ["--a2l", str(a2l), "--json", *_bus(bench)]
    assert main(["xcp", "get", "regen_max_torque_nm", *args]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == 40.0
    assert main(["xcp", "set", "gear_ratios[4]", "0.9", *args]) == 0
    assert bench.ecu.params.gear_ratios[4] == 0.9
    capsys.readouterr()
    assert main(["xcp", "get", "fault_word", *args]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == bench.ecu.outputs.fault_word
    assert main(["xcp", "get", "nothing_here", *args]) == 2
    assert "not in" in capsys.readouterr().err
    bad = tmp_path / "bad.a2l"
    bad.write_text("/begin PROJECT x\n", encoding="ascii")
    assert main(["xcp", "get", "mode", "--a2l", str(bad), *_bus(bench)]) == 2
    assert "not a valid A2L" in capsys.readouterr().err
