"""The fault matrix: every fault kind on the ECU side and on the plant side, closed loop on the
virtual clock, against reaction bounds derived from the contract and the calibration.

Each run is 4 s of ``upshifts-2-5`` with the fault over [1.0, 1.5) s. "ECU side" faults the
frames the ECU sends (the inverter watchdog must react), "plant side" the frames the plant
sends (the ECU must react). After the fault the run goes on into the 2->3 shift at 3 s: the
torque fill there shows both sides recovered without a restart.

Bounds (s), with ``dt`` the base tick, ``step`` the ECU task period (the torque command's cycle
time), ``T`` the longest period of the affected messages:

* detection, the ECU: reject ``start + T + step + dt``; counter jump after a loss
  ``first_hit + timeout + step + dt``; timeout ``start + timeout + step + dt``, timeout = the
  ECU's shortest input timeout; the inverter: the same with its own timeout and a latency of
  ``dt`` (it checks every tick) and T = the command period;
* safe state: the ECU in SAFE_RAMP in the step that detects, MCU_Status reporting it within
  one status period; the motor torque under 0.5 Nm within the safe ramp time (ECU) or at once
  (watchdog) plus five motor time constants;
* recovery after the fault ends: the ECU ``2 T + (recovery_valid_steps + 1) step + dt`` (the
  first frame after a gap may be a counter jump, then the fault-free steps); the inverter
  ``(1 + recovery_frames) x command period + dt``, plus the bus-off restart for error frames.
"""

from __future__ import annotations

import threading

import can
import pytest

import dbc
from ecu_sim.params import ControllerParams
from hil.env.scenarios import get_scenario
from hil.faults.injector import KINDS, FaultSpec, Mechanism
from hil.faults.specs import side_messages
from hil.restbus.inverter import WatchdogParams
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")
SCENARIO = get_scenario("upshifts-2-5")
C = dbc.load_contract()
P = ControllerParams()
WD = WatchdogParams()
DT = 1e-3
STEP = C.cycle_time_s(dbc.TorqueCmd.MESSAGE)
STATUS = C.cycle_time_s(dbc.McuStatus.MESSAGE)
CMD = STEP
T_PLANT = max(C.cycle_time_s(n) for n in side_messages(C, "plant"))
ECU_TIMEOUT = min(
    P.timeout_engine_s,
    P.timeout_transmission_s,
    P.timeout_vehicle_s,
    P.timeout_inverter_s,
    P.timeout_battery_s,
)
TAU = VEHICLE.motor.time_constant_s
START, END, RUN = 1.0, 1.5, 4.0
ECU_RECOVERY = 2 * T_PLANT + (P.recovery_valid_steps + 1) * STEP + DT
INV_RECOVERY = (1 + WD.recovery_frames) * CMD + DT
TIMEOUTS = {f.name for f in dbc.McuFault if f.name.startswith("TIMEOUT_")}
#: the ECU's first reported fault per kind (plant side)
ECU_FAULT = {
    "drop": {"E2E_COUNTER"} | TIMEOUTS,
    "burst": {"E2E_COUNTER"} | TIMEOUTS,
    "reorder": {"E2E_COUNTER"},
    "counter-skip": {"E2E_COUNTER"},
    "crc": {"E2E_CRC"},
    "dlc": {"BAD_FRAME"},
    "out-of-range": {"BAD_FRAME"},
    "stuck": {"IMPLAUSIBLE_INPUT"},
    "delay": TIMEOUTS,
    "counter-frozen": TIMEOUTS,
    "silent": TIMEOUTS,
    "error-frames": TIMEOUTS,
    "babble": TIMEOUTS,
}
#: parameters that make the fault deterministic and detectable in the matrix
PARAMS: dict[tuple[str, str], tuple[tuple[str, float], ...]] = {
    ("stuck", "plant"): (("value", 120.0),),  # vehicle speed stuck far from the motor speed
    ("stuck", "ecu"): (("value", 50.0),),  # torque command stuck at 50 Nm
}

CASES = [(k, s) for k in KINDS for s in ("ecu", "plant")]


def _run(kind: str, side: str, tmp_path):
    end = None if kind == "burst" else END
    spec = FaultSpec(kind, side, START, end, PARAMS.get((kind, side), ()))
    applied: list[float] = []
    threads = threading.active_count()
    log = tmp_path / "frames.log"
    res = run_closed_loop(
        RunConfig(
            vehicle=VEHICLE,
            scenario=SCENARIO,
            duration_s=RUN,
            faults=(spec,),
            can_log_path=str(log),
            on_tick=lambda t, pn, en: applied.append(pn.watchdog.applied_nm),
        )
    )
    assert threading.active_count() == threads, "a thread was left behind"
    s = res.summary
    assert s["duration_s"] == pytest.approx(RUN) and not s["interrupted"]
    assert res.plant.send_errors == 0
    f = s["faults"][0]
    frames = list(can.LogReader(str(log)))
    sent = sum(s["frames"]["plant_sent"].values()) + sum(s["frames"]["ecu_sent"].values())
    assert len(frames) == sent - f["frames_dropped"] + f["frames_added"], "frame log incomplete"
    return s, f, applied


@pytest.mark.parametrize("kind, side", CASES, ids=[f"{k}-{s}" for k, s in CASES])
def test_reaction_and_recovery(kind, side, tmp_path):
    s, f, applied = _run(kind, side, tmp_path)
    mech = KINDS[kind].mechanism
    assert f["kind"] == kind and f["target"] == side and f["start_s"] == START
    assert f["first_hit_s"] is not None and f["first_hit_s"] - START <= T_PLANT + DT
    fill = [sh["fill_ratio"] for sh in s["shifts"] if (sh["from_gear"], sh["to_gear"]) == (2, 3)]
    assert fill and fill[0] >= 0.8, "no torque fill after the fault: not recovered"

    if mech is Mechanism.NONE or (kind, side) == ("stuck", "ecu"):
        # duplicates are discarded as 'no new data' on both sides; a stuck torque command
        # with valid E2E cannot be told from a real one by the inverter (a gap of the
        # contract: nothing cross-checks the command) -- the bench limit still caps it
        assert f["detected_at_s"] is None and f["outcome"] == "not_detected", f
        assert max(abs(a) for a in applied) <= WD.torque_limit_nm + 1e-9
        return

    both = kind == "babble"  # a flood at top priority starves every sender on the bus
    ecu_reacts = side == "plant" or both
    inv_reacts = side == "ecu" or both
    start = START
    if ecu_reacts and not both:
        period, timeout, latency = T_PLANT, ECU_TIMEOUT, STEP + DT
    else:  # the inverter, checking every tick, is the first to notice
        period, timeout, latency = CMD, WD.timeout_s, DT
    if mech is Mechanism.REJECT:
        bound = start + period + latency
    elif mech is Mechanism.PLAUSIBILITY:  # the speed cross-check is debounced
        bound = start + period + latency + (P.speed_mismatch_debounce_steps - 1) * STEP
    elif mech is Mechanism.REJECT_NEXT:
        bound = f["first_hit_s"] + timeout + latency
    else:
        bound = start + timeout + latency
    assert f["detected_at_s"] is not None and start <= f["detected_at_s"] <= bound + 1e-9, f
    assert f["safe_state_at_s"] <= f["detected_at_s"] + STEP + 1e-9

    if ecu_reacts:
        assert f["ecu_fault"] in ECU_FAULT[kind], f
        assert f["ecu_safe_at_s"] is not None
        safe_bound = start + ECU_TIMEOUT + STEP + DT if both else bound + STEP
        assert f["ecu_safe_at_s"] <= safe_bound + 1e-9, f
        # MCU_Status carries it within a status period (a flood delays it to the end)
        reported_by = (f["end_s"] if both else f["ecu_safe_at_s"]) + STATUS + DT
        assert f["reported_at_s"] is not None and f["reported_at_s"] <= reported_by + 1e-9, f
        assert (
            f["torque_zero_at_s"]
            <= f["safe_state_at_s"] + P.safe_ramp_time_s + 5 * TAU + STEP + 1e-9
        )
    if inv_reacts:
        assert f["inverter_zero_at_s"] is not None
        assert f["inverter_zero_at_s"] <= start + WD.timeout_s + CMD + DT + 1e-9
        assert f["torque_zero_at_s"] <= f["inverter_zero_at_s"] + 5 * TAU + DT + 1e-9

    recovery = max(ECU_RECOVERY if ecu_reacts else 0.0, INV_RECOVERY if inv_reacts else 0.0)
    if kind == "error-frames":
        recovery += KINDS[kind].params["restart_s"].default or 0.0
    assert f["outcome"] == "recovered", f
    assert f["end_s"] is not None and f["recovered_at_s"] <= f["end_s"] + recovery + 1e-9, f
    assert f["recovered_at_s"] >= f["detected_at_s"]
