"""Plant and ECU as two OS processes on a real SocketCAN vcan0, checked by can-utils.

One run (module fixture, see :mod:`vcan_closed_loop`): ``upshifts-2-5`` on the wall clock at
``VCAN_SPEED`` through the up-shifts 2->3 and 3->4, one corrupted torque command injected
with ``cansend`` in between, everything recorded by ``candump -L``; then SIGTERM to both.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import can
import numpy as np
import pytest
from candump_check import FrameCheck, check_frames, period_stats, read_log
from vcan_closed_loop import ClosedLoopRun, run_two_processes
from vcan_support import REPORT, add_lines, require_vcan, slowdown, speed

import dbc

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(1800)]

SCENARIO = "upshifts-2-5"
#: simulated times: the corrupted command after the first shift, SIGTERM after the second
INJECT_AT_S = 4.5
STOP_AT_S = 8.0
#: ids of the frames the plant sends, and the ECU
CONTRACT = dbc.load_contract()
PLANT_IDS = {
    CONTRACT.message(m).frame_id: m
    for m in CONTRACT.messages_sent_by(("EMS", "TCU", "VCU", "BMS", "INV"))
}
ECU_IDS = {CONTRACT.message(m).frame_id: m for m in CONTRACT.messages_sent_by("MCU")}
TORQUE_CMD_ID = CONTRACT.message(dbc.TorqueCmd.MESSAGE).frame_id


@pytest.fixture(scope="module")
def run(artifacts: Path, tmp_path_factory: pytest.TempPathFactory) -> ClosedLoopRun:
    channel = require_vcan()
    # the processes write to a local temporary directory: in the VM the shared work tree is
    # a 9p mount, and a write there stalls a process for up to 300 ms
    work = tmp_path_factory.mktemp("two-processes")
    try:
        r = run_two_processes(
            channel,
            speed(),
            work,
            scenario=SCENARIO,
            inject_at_s=INJECT_AT_S,
            stop_gear=4,
            stop_at_s=STOP_AT_S,
            start_timeout_s=3.0 * slowdown() + 30.0,
        )
    finally:
        shutil.copytree(work, artifacts / "two-processes", dirs_exist_ok=True)
    w = r.wall_s
    REPORT["two_processes"] = {"speed": r.speed, "wall_s": w, "injected_at_s": r.injected_at_s}
    if os.environ.get("VCAN_HOST_LOAD"):
        add_lines(f"host load average before the run: {os.environ['VCAN_HOST_LOAD']}")
    add_lines(
        f"two processes on vcan0, {SCENARIO} at speed {r.speed:g}: ECU ready after "
        f"{w['ecu_ready']:.1f} s, plant's first frame at {w['plant_first_frame']:.1f} s, "
        f"{w['simulated_s']:.2f} s simulated in {w['sim_wall_s']:.1f} s wall, "
        f"run total {w['total_s']:.1f} s"
    )
    return r


@pytest.fixture(scope="module")
def frames(run: ClosedLoopRun) -> FrameCheck:
    return check_frames(read_log(run.candump_log), CONTRACT)


# ------------------------------------------------------------------ (a) processes, fill
def test_both_processes_exit_cleanly_on_sigterm(run: ClosedLoopRun) -> None:
    # stopped by SIGTERM: exit 143 (128 + SIGTERM) in every hil command
    assert run.returncodes["plant"] == 143, run.plant_summary
    assert run.returncodes["ecu"] == 143, run.ecu_summary
    # candump returns 0, or 128 + SIGTERM in newer can-utils
    assert run.returncodes["candump"] in (0, 128 + 15)
    for s in (run.plant_summary, run.ecu_summary):
        assert s["terminated"] is True and s["interrupted"] is True
    assert run.plant_summary["duration_s"] >= STOP_AT_S - 0.1  # stopped by SIGTERM, not early
    assert run.plant_summary["clock"] == "wall"
    # both kept up with the wall clock: the median tick within 2 ticks of simulated time of
    # its deadline (the tails depend on what else the machine runs: reported, not bounded)
    lateness = {}
    for name, s in (("plant", run.plant_summary), ("ecu", run.ecu_summary)):
        lat = s["timing"]["tick_lateness_s"]
        lateness[name] = lat
        assert lat["p50"] <= 2e-3 / run.speed, (name, lat)
    REPORT["tick_lateness_s"] = lateness
    add_lines(
        "tick lateness (wall): "
        + "; ".join(
            f"{n} p50 {v['p50'] * 1e3:.2f} ms, p99 {v['p99'] * 1e3:.2f} ms, max "
            f"{v['max'] * 1e3:.1f} ms over {v['n']} ticks"
            for n, v in lateness.items()
        )
    )
    text = run.candump_log.read_text()
    assert text.endswith("\n"), "candump log not complete"


def test_frame_logs_complete_and_readable(run: ClosedLoopRun) -> None:
    """The plant's .blf and the ECU's .asc were closed on SIGTERM: python-can's readers read
    every frame each process counted, sent (Tx) and received (Rx)."""
    ps, es = run.plant_summary, run.ecu_summary
    with can.BLFReader(str(run.plant_log)) as r:
        blf = list(r)
    with can.ASCReader(str(run.ecu_log)) as r:
        asc = list(r)
    fr = ps["frames"]
    plant_rx = sum(fr["plant_received"].values()) + sum(fr["plant_rejected"].values())
    assert sum(not m.is_rx for m in blf) == sum(fr["plant_sent"].values())
    assert sum(m.is_rx for m in blf) == plant_rx
    ecu_rx = sum(es["accepted"].values()) + sum(es["rejected"].values())
    assert sum(not m.is_rx for m in asc) == sum(es["sent"].values())
    assert sum(m.is_rx for m in asc) == ecu_rx
    REPORT["frame_logs"] = {"plant_blf": len(blf), "ecu_asc": len(asc)}
    add_lines(
        f"frame logs: plant .blf {len(blf)} frames, ECU .asc {len(asc)} frames, "
        "all read back by python-can"
    )


def test_torque_fill_as_on_virtual_bus(run: ClosedLoopRun) -> None:
    """Fill >= 80 % of the envelope in every shift, and within 0.1 of the same scenario run
    closed-loop in one process on python-can's virtual bus (virtual clock)."""
    from hil.env.scenarios import get_scenario
    from hil.run.closed_loop import RunConfig, run_closed_loop
    from plant import motor as mot
    from plant.vehicle import load_vehicle

    shifts = run.plant_summary["shifts"]
    assert [(s["from_gear"], s["to_gear"]) for s in shifts] == [(2, 3), (3, 4)]
    vehicle = load_vehicle("reference")
    ref = run_closed_loop(
        RunConfig(
            vehicle=vehicle,
            scenario=get_scenario(SCENARIO),
            duration_s=float(run.plant_summary["duration_s"]),
        )
    )
    ref_shifts = ref.summary["shifts"]
    assert [(s["from_gear"], s["to_gear"]) for s in ref_shifts] == [(2, 3), (3, 4)]
    trips = run.plant_summary["watchdog_trips_s"]
    for s, r in zip(shifts, ref_shifts):
        # a watchdog trip inside the shift zeroes the torque for >= 30 ms: name it if so
        why = [t for t in trips if s["start_s"] <= t <= s["end_s"]]
        assert s["fill_ratio"] >= 0.80, (s, f"watchdog trips in the shift: {why}")
        assert abs(s["fill_ratio"] - r["fill_ratio"]) <= 0.10, (s, r, why)
    # and independently from the plant's trace, as tests/hil/test_closed_loop.py does
    d = np.genfromtxt(run.trace, delimiter=",", names=True)
    open_ = d["clutch_position_pct"] >= 99.0
    assert open_.sum() >= 10
    env = np.array(
        [mot.torque_limit_nm(vehicle.motor, w * math.pi / 30) for w in d["motor_speed_rpm"][open_]]
    )
    ratio = d["motor_torque_nm"][open_] / env
    assert np.mean(ratio) >= 0.80
    assert np.all(d["motor_torque_nm"][open_] <= env + 1e-6)
    REPORT["fill"] = {
        "socketcan": [s["fill_ratio"] for s in shifts],
        "virtual": [s["fill_ratio"] for s in ref_shifts],
        "trace_mean_ratio": float(np.mean(ratio)),
    }
    add_lines(
        "torque fill 2->3, 3->4: socketcan "
        + ", ".join(f"{s['fill_ratio']:.2f}" for s in shifts)
        + "; virtual bus "
        + ", ".join(f"{s['fill_ratio']:.2f}" for s in ref_shifts)
        + f"; trace mean torque/envelope with the clutch open {np.mean(ratio):.2f}"
    )


# ------------------------------------------------------------------ (b) can-utils peers
def test_candump_frames_decode_with_valid_counters_and_crcs(
    run: ClosedLoopRun, frames: FrameCheck
) -> None:
    """Every frame candump saw decodes with the DBC (dbc.Parser(node=None) and cantools),
    with valid E2E counters and CRCs, except the one injected; and candump saw every frame
    each process says it sent."""
    assert frames.undecodable == []
    assert len(frames.rejected) == 1, frames.rejected
    bad = frames.rejected[0]
    assert bad.frame_id == TORQUE_CMD_ID
    assert bad.reason == dbc.RejectReason.CRC_MISMATCH.value
    assert bytes.fromhex(bad.data_hex) == run.injected_data
    plant_sent = run.plant_summary["frames"]["plant_sent"]
    for name in PLANT_IDS.values():
        assert frames.accepted[name] == plant_sent[name], name
    for name in ECU_IDS.values():
        assert frames.accepted[name] == run.ecu_summary["sent"][name], name
    REPORT["candump"] = {"frames": frames.frames, "rejected": len(frames.rejected)}
    add_lines(
        f"candump -L: {frames.frames} frames, every one decoded with the DBC; "
        f"rejected: {len(frames.rejected)} ({bad.reason} on 0x{bad.frame_id:03X}, "
        "the injected one)"
    )


def test_periods_match_dbc_cycle_times_scaled_by_speed(
    run: ClosedLoopRun, frames: FrameCheck
) -> None:
    """Per message, the candump intervals against ``cycle time / speed``: the median within
    5 %, the median |error| within 20 % of the period. The p99 is reported: under TCG
    emulation on a shared host it is set by how often the VM loses its CPU, not by the
    bench."""
    periods = period_stats(frames.accepted_frames, run.speed, CONTRACT)
    assert set(periods) == set(PLANT_IDS.values()) | set(ECU_IDS.values())
    REPORT["periods"] = {n: p.as_dict() for n, p in periods.items()}
    add_lines(f"periods from candump timestamps (DBC cycle time / {run.speed:g}):")
    for p in periods.values():
        add_lines(
            f"  {p.message:<15} nominal {p.nominal_s * 1e3:6.0f} ms, median "
            f"{p.median_s * 1e3:7.2f} ms, |error| p50 {p.p50_abs_error_s * 1e3:6.2f} ms, "
            f"p99 {p.p99_abs_error_s * 1e3:7.2f} ms ({p.p99_rel_error * 100:.0f} % of "
            f"nominal), max {p.max_abs_error_s * 1e3:7.2f} ms"
        )
    for p in periods.values():
        assert abs(p.median_s / p.nominal_s - 1.0) <= 0.05, p
        assert p.p50_abs_error_s <= 0.2 * p.nominal_s, p


def test_injected_torque_command_rejected_by_watchdog(
    run: ClosedLoopRun, frames: FrameCheck
) -> None:
    """cansend's torque command with a wrong CRC: the plant counts one CRC mismatch, its
    inverter watchdog trips (INV_State WATCHDOG_ZERO in the next INV_Motor frames) and
    recovers on the following valid commands."""
    ps = run.plant_summary
    assert ps["frames"]["plant_rejected"] == {dbc.RejectReason.CRC_MISMATCH.value: 1}
    trips = ps["watchdog_trips_s"]
    assert trips, "watchdog never tripped"
    # the watcher counts TCU frames as they arrive: the plant is at or a little past that
    near = [t for t in trips if run.injected_at_s - 0.05 <= t <= run.injected_at_s + 0.3]
    assert len(near) == 1, (trips, run.injected_at_s)
    # seen live by this process after cansend returned ...
    zero = int(dbc.InvState.WATCHDOG_ZERO)
    assert zero in run.inv_states_after_injection
    # ... and in candump's log: within 3 INV_Motor frames of the injected one, then recovery
    t_bad = frames.rejected[0].timestamp_s
    inv_after = [
        rec.state
        for name, msg, rec in frames.accepted_frames
        if isinstance(rec, dbc.InvMotor) and msg.timestamp > t_bad
    ]
    assert zero in inv_after[:3], inv_after[:10]
    first = inv_after.index(zero)
    back = next(i for i, s in enumerate(inv_after[first:]) if s != zero)
    assert back <= 10, inv_after[:20]
    REPORT["injection"] = {
        "injected_at_s": run.injected_at_s,
        "watchdog_trips_s": trips,
        "zero_frames": back,
    }
    others = [t for t in trips if t not in near]
    add_lines(
        f"injection: cansend 0x{TORQUE_CMD_ID:03X} with a wrong CRC at "
        f"~{run.injected_at_s:.2f} s simulated -> plant crc_mismatch 1, watchdog trip at "
        f"{near} s, {back} INV_Motor frame(s) with WATCHDOG_ZERO, then recovered"
        + (
            f"; other trips (command timeouts while the VM lost its CPU) at {others} s"
            if others
            else "; no other trips"
        )
    )


# ------------------------------------------------------------------ (c) readers
def test_candump_log_round_trips_through_python_can(run: ClosedLoopRun) -> None:
    with can.CanutilsLogReader(str(run.candump_log)) as r:
        first = list(r)
    out = run.workdir / "candump-roundtrip.log"
    with can.Logger(str(out)) as w:
        for m in first:
            w.on_message_received(m)
    second = read_log(out)
    lines = [ln for ln in run.candump_log.read_text().splitlines() if ln.strip()]
    assert len(first) == len(second) == len(lines)
    for a, b in zip(first, second):
        assert (a.arbitration_id, a.is_extended_id, a.dlc, bytes(a.data)) == (
            b.arbitration_id,
            b.is_extended_id,
            b.dlc,
            bytes(b.data),
        )
        assert b.timestamp == pytest.approx(a.timestamp, abs=1e-6)


def test_process_logs_match_candump(run: ClosedLoopRun, frames: FrameCheck) -> None:
    """The frames the plant logged as sent (.blf) are the ones candump recorded from it, in
    order and byte for byte, on the same time base; likewise the ECU's (.asc)."""
    dump = read_log(run.candump_log)
    with can.BLFReader(str(run.plant_log)) as r:
        blf_tx = [m for m in r if not m.is_rx]
    with can.ASCReader(str(run.ecu_log)) as r:
        asc_tx = [m for m in r if not m.is_rx]
    dump_plant = [m for m in dump if m.arbitration_id in PLANT_IDS]
    dump_ecu = [
        m for m in dump if m.arbitration_id in ECU_IDS and bytes(m.data) != run.injected_data
    ]
    assert [(m.arbitration_id, bytes(m.data)) for m in blf_tx] == [
        (m.arbitration_id, bytes(m.data)) for m in dump_plant
    ]
    assert [(m.arbitration_id, bytes(m.data)) for m in asc_tx] == [
        (m.arbitration_id, bytes(m.data)) for m in dump_ecu
    ]
    # the plant's log stamps a sent frame with the wall time after send(), candump with the
    # kernel's receive time: the same clock, apart by the scheduling of one process
    offset = np.abs(np.array([a.timestamp - b.timestamp for a, b in zip(blf_tx, dump_plant)]))
    assert float(np.percentile(offset, 50)) <= 0.05
    REPORT["blf_vs_candump_offset_s"] = {
        "p50": float(np.percentile(offset, 50)),
        "p99": float(np.percentile(offset, 99)),
    }
