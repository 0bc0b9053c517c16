"""``hil monitor`` driven headless (Textual's pilot): the cells it shows come from a live bench
session; a key press injects a fault that the run's summary reports.

``MONITOR_SCREENSHOT=docs/figures/monitor.svg`` (``make monitor-screenshot``) also saves the
screen as SVG.
"""

from __future__ import annotations

import asyncio
import os
import socket
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("textual")

import hil
from hil.live.address import Address
from hil.live.control import ControlServer
from hil.live.monitor_app import FAULT_PRESETS, MonitorApp
from hil.live.session import LiveSession
from hil.live.telemetry import NodeTelemetry, TelemetryPublisher

PACE = 1.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class BenchThread(threading.Thread):
    """A bench session on the virtual clock in a thread of the test, at most ``PACE`` times
    faster than real time (so the monitor sees it move)."""

    def __init__(self, telemetry: Address) -> None:
        super().__init__(daemon=True)
        self.telemetry = telemetry
        self.control = ControlServer(Address(host="127.0.0.1", port=0))
        self.summary: dict | None = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            pub = TelemetryPublisher(self.telemetry, rate_hz=20.0, wall=False)
            with hil.Bench(initial_speed_kmh=30, initial_gear=3) as bench:
                bench.set("accel_pedal_pct", 20)
                session = LiveSession(
                    bench, telemetry=NodeTelemetry(pub, "bench"), control=self.control
                )
                t0 = time.perf_counter()
                while not session.stop.is_set() and bench.t_s < 600:
                    session.serve()
                    session.step()
                    lead = bench.t_s / PACE - (time.perf_counter() - t0)
                    if lead > 0.005:
                        time.sleep(lead)
                session.close()
            self.summary = bench.summary
        except BaseException as err:  # reported by the test
            self.error = err


async def _wait(pilot, cond, what: str, timeout_s: float = 60.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"monitor: {what} did not appear within {timeout_s} s")
        await pilot.pause(0.1)


def _cells(table) -> dict[str, list[str]]:
    return {str(key.value): [str(c) for c in table.get_row(key)] for key in table.rows}


def test_monitor_shows_cells_and_a_key_injects_a_fault():
    telemetry = Address(host="127.0.0.1", port=_free_port())
    bench = BenchThread(telemetry)
    app = MonitorApp(telemetry, bench.control.bound, refresh_s=0.25)
    acks: list[dict] = []

    async def drive() -> None:
        async with app.run_test(size=(160, 48)) as pilot:
            bench.start()
            signals = app.query_one("#signals")
            messages = app.query_one("#messages")
            await _wait(
                pilot, lambda: "ecu/signals/MCU_Status/fault_word" in signals.rows, "signals"
            )
            await _wait(pilot, lambda: "plant/MCU_TorqueCmd" in messages.rows, "messages")
            await _wait(
                pilot, lambda: (app.receiver.view.common.get("timestamp") or 0) > 1.2, "1.2 s"
            )
            rows = _cells(signals)
            node, name, value, unit, age = rows["plant/state/vehicle_speed_kmh"]
            assert (node, name, unit) == ("plant", "vehicle_speed_kmh", "km/h")
            assert app.sub_title.endswith(f"control {bench.control.bound}")
            assert 25.0 < float(value) < 40.0 and float(age) >= 0.0
            assert rows["plant/signals/VCU_Vehicle/accel_pedal_pct"][2:4] == ["20", "%"]
            assert rows["ecu/signals/MCU_TorqueCmd/torque_nm"][3] == "Nm"
            # units come with every 20th snapshot: rows shown before them get them then
            await _wait(
                pilot,
                lambda: _cells(signals)["ecu/signals/BMS_Status/voltage_v"][3] == "V",
                "the ECU's units",
            )
            msg = _cells(messages)
            assert msg["plant/MCU_TorqueCmd"][2] == "rx" and msg["plant/MCU_TorqueCmd"][4] == "10"
            assert float(msg["plant/VCU_Vehicle"][3]) == pytest.approx(
                float(msg["plant/VCU_Vehicle"][4]), rel=0.05
            )
            status = app.status_text()
            assert "ECU mode" in status and "safe state no" in status
            assert "watchdog ok" in status and "lateness p99" in status
            # the plot takes a point per screen refresh with new snapshots: how many there
            # are by now depends on the machine's speed, so wait for them
            await _wait(pilot, lambda: len(app.plot_data) > 3, "4 plot points")
            # f, then the first fault of the list: the bench acknowledges it with its tick
            await pilot.press("f")
            await pilot.pause(0.2)
            await pilot.press("enter")
            await _wait(
                pilot,
                lambda: any(r.get("cmd") == "inject" for r in app.control.replies),
                "the inject acknowledgement",
            )
            ack = next(r for r in app.control.replies if r.get("cmd") == "inject")
            assert ack["ok"] and ack["text"] == f"inject {FAULT_PRESETS[0]}"
            acks.append(ack)
            await _wait(
                pilot,
                lambda: (app.receiver.view.nodes["plant"]["rejects"]["crc_mismatch"] or 0) > 0,
                "CRC rejects in the plant's counters",
            )
            await pilot.pause(0.3)
            shot = os.environ.get("MONITOR_SCREENSHOT")
            if shot:
                path = Path(shot)
                path.parent.mkdir(parents=True, exist_ok=True)
                app.save_screenshot(path.name, str(path.parent))
            await pilot.press("x")  # stop the bench
            await _wait(pilot, lambda: not bench.is_alive(), "the bench stopping")

    asyncio.run(drive())
    bench.join(10)
    assert bench.error is None, bench.error
    s = bench.summary
    assert s is not None
    inject = [e for e in s["bench"]["events"] if e["kind"] == "inject"]
    assert [e["name"] for e in inject] == [FAULT_PRESETS[0]]
    assert inject[0]["tick"] == acks[0]["tick"]
    assert [f["kind"] for f in s["faults"]] == ["crc"]
    assert s["frames"]["plant_rejected"]["crc_mismatch"] > 0


def test_monitor_help_and_dialogs_without_a_bench():
    app = MonitorApp(Address(host="127.0.0.1", port=_free_port()), None)

    async def drive() -> None:
        async with app.run_test(size=(120, 40)) as pilot:
            await pilot.press("question_mark")
            assert type(app.screen).__name__ == "HelpScreen"
            await pilot.press("escape")
            assert type(app.screen).__name__ == "Screen"
            await pilot.press("s")
            assert type(app.screen).__name__ == "AskScreen"
            await pilot.press(*"accel_pedal_pct 40", "enter")
            # no control channel: said so, nothing sent
            assert "no control channel" in str(app._last.render())
            app.command_from_text("ramp", "road_grade_pct 8")
            assert "expected 3 words" in str(app._last.render())

    asyncio.run(drive())


def test_monitor_ignores_snapshots_that_are_not_ours():
    """Another program sending on the monitor's port: counted, shown, the monitor goes on."""
    addr = Address(host="127.0.0.1", port=_free_port())
    app = MonitorApp(addr, None, refresh_s=0.05)
    bad = [b"not json", b"[1, 2]", b'{"plant": {"signals": 5}}', b'{"ecu": {"node": 1}}']

    async def drive() -> None:
        async with app.run_test(size=(120, 40)) as pilot:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                for d in bad:
                    s.sendto(d, addr.sockaddr)
                    await pilot.pause(0.2)
            await _wait(pilot, lambda: app.receiver.view.malformed >= 4, "4 malformed")
            assert app.is_running

    asyncio.run(drive())
    assert app.receiver.view.malformed == 4
