"""Fault memory: DTCs from the controller's fault reactions, ISO 14229-1 status bits.

One DTC per fault the controller detects (:class:`~ecu_sim.signals.Fault`: timeouts per
sender, E2E CRC, E2E counter, bad frame, implausible input) plus one for its reaction, the
safe-state torque derating (SAFE_RAMP / SAFE). Every test runs every controller step
(:meth:`FaultMemory.update`, the step's fault word and mode as data), and the status byte
follows ISO 14229-1 annex D:

| bit | name | set | cleared |
|---|---|---|---|
| 0 0x01 | testFailed | the step's test fails | the step's test passes |
| 1 0x02 | testFailedThisOperationCycle | a failure | new operation cycle, clear |
| 2 0x04 | pendingDTC | a failure | clear (one operation cycle per power-up) |
| 3 0x08 | confirmedDTC | failed ``confirm_steps`` steps in a row | clear |
| 4 0x10 | testNotCompletedSinceLastClear | clear | the test runs |
| 5 0x20 | testFailedSinceLastClear | a failure | clear |
| 6 0x40 | testNotCompletedThisOperationCycle | power-up, clear | the test runs |
| 7 0x80 | warningIndicatorRequested | not supported (availability mask 0x7F) | |

Tests are enabled ``enable_after_s`` after power-up. The snapshot (freeze frame) of a DTC
is taken when its test first fails after power-up or a clear: time, vehicle speed, motor
speed, torque command, mode, fault word.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ecu_sim.modes import SAFE_MODES
from ecu_sim.signals import Fault, Mode, fault_bit

__all__ = [
    "DTCS",
    "STATUS_AVAILABILITY_MASK",
    "Dtc",
    "DtcRecord",
    "FaultMemory",
    "Snapshot",
    "Status",
]


class Status:
    """ISO 14229-1 DTC status bits."""

    TEST_FAILED = 0x01
    TEST_FAILED_THIS_OPERATION_CYCLE = 0x02
    PENDING = 0x04
    CONFIRMED = 0x08
    TEST_NOT_COMPLETED_SINCE_LAST_CLEAR = 0x10
    TEST_FAILED_SINCE_LAST_CLEAR = 0x20
    TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE = 0x40
    WARNING_INDICATOR_REQUESTED = 0x80


#: Status bits this ECU supports (reported by ReadDTCInformation).
STATUS_AVAILABILITY_MASK = 0x7F
#: Status of every DTC at power-up and after a clear.
_INITIAL = (
    Status.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE
)


@dataclass(frozen=True)
class Dtc:
    """One diagnostic trouble code.

    Attributes
    ----------
    code:
        The 3-byte DTC number (SAE J2012 form: two bytes of the P/C/B/U code, one failure type).
    name:
        Short name.
    fault:
        The controller fault that is its test (``Fault.NONE`` for the derating DTC).
    text:
        What it means.
    """

    code: int
    name: str
    fault: Fault
    text: str

    @property
    def sae(self) -> str:
        """The code as printed on a scan tool, e.g. ``U0100-00``."""
        hi = self.code >> 8
        letter = "PCBU"[hi >> 14]
        return f"{letter}{(hi >> 12) & 0x3:d}{hi & 0xFFF:03X}-{self.code & 0xFF:02X}"


#: The DTCs of the MCU: timeouts ("lost communication with ..."), E2E and frame errors
#: ("invalid data received from ..."), plausibility, and the safe-state derating.
DTCS: tuple[Dtc, ...] = (
    Dtc(0xC10000, "EMS_TIMEOUT", Fault.TIMEOUT_EMS, "lost communication with the EMS"),
    Dtc(0xC10100, "TCU_TIMEOUT", Fault.TIMEOUT_TCU, "lost communication with the TCU"),
    Dtc(0xC12200, "VCU_TIMEOUT", Fault.TIMEOUT_VCU, "lost communication with the VCU"),
    Dtc(0xC29800, "INV_TIMEOUT", Fault.TIMEOUT_INV, "lost communication with the inverter"),
    Dtc(0xC11100, "BMS_TIMEOUT", Fault.TIMEOUT_BMS, "lost communication with the BMS"),
    Dtc(0xC41500, "E2E_CRC", Fault.E2E_CRC, "invalid data received: E2E CRC mismatch"),
    Dtc(0xC41600, "E2E_COUNTER", Fault.E2E_COUNTER, "invalid data received: alive counter"),
    Dtc(0xC41700, "BAD_FRAME", Fault.BAD_FRAME, "invalid frame: wrong length or raw range"),
    Dtc(0x0A3F00, "IMPLAUSIBLE_INPUT", Fault.IMPLAUSIBLE_INPUT, "implausible input signal"),
    Dtc(0x0A0F00, "SAFE_DERATING", Fault.NONE, "torque derated: safe ramp / safe state"),
)


@dataclass(frozen=True)
class Snapshot:
    """Freeze frame at the first failure of a DTC (its DID values, see ``ecu_sim.uds``)."""

    time_s: float
    vehicle_speed_kmh: float
    motor_speed_rpm: float
    torque_cmd_nm: float
    mode: int
    fault_word: int


@dataclass
class DtcRecord:
    """A DTC's status byte, its failure streak, and its snapshot."""

    dtc: Dtc
    status: int = _INITIAL
    failed_steps: int = 0
    snapshot: Snapshot | None = None
    occurrences: int = 0


@dataclass
class FaultMemory:
    """Status of every DTC, updated once per controller step.

    Attributes
    ----------
    confirm_steps:
        Consecutive failing steps before a DTC is confirmed (a single corrupted frame makes
        it pending, a persisting fault confirmed).
    enable_after_s:
        Enable condition: no test runs before this time after power-up, while the other
        nodes' first frames are on their way (else every power-up would store timeouts).
    """

    confirm_steps: int = 5
    enable_after_s: float = 0.5
    records: dict[int, DtcRecord] = field(
        default_factory=lambda: {d.code: DtcRecord(d) for d in DTCS}
    )

    def update(
        self, t_s: float, fault_word: int, mode: Mode, snapshot: Snapshot
    ) -> list[tuple[Dtc, int, int]]:
        """Run every test on one step's result.

        Parameters
        ----------
        t_s:
            Time of the step since power-up (the enable condition).
        fault_word:
            Faults *detected in this step* (not the latched word).
        mode:
            The controller's mode after the step (the derating test).
        snapshot:
            The step's values, stored for a DTC that fails for the first time.

        Returns
        -------
        list of (dtc, old status, new status)
            The DTCs whose status changed.
        """
        changed: list[tuple[Dtc, int, int]] = []
        if t_s < self.enable_after_s:
            return changed
        for rec in self.records.values():
            d = rec.dtc
            failed = (
                mode in SAFE_MODES
                if d.fault == Fault.NONE
                else bool(fault_word & fault_bit(d.fault))
            )
            old = rec.status
            s = old & ~(
                Status.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR
                | Status.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE
            )
            if failed:
                rec.failed_steps += 1
                if not old & Status.TEST_FAILED:
                    rec.occurrences += 1
                if rec.snapshot is None:
                    rec.snapshot = snapshot
                s |= (
                    Status.TEST_FAILED
                    | Status.TEST_FAILED_THIS_OPERATION_CYCLE
                    | Status.PENDING
                    | Status.TEST_FAILED_SINCE_LAST_CLEAR
                )
                if rec.failed_steps >= self.confirm_steps:
                    s |= Status.CONFIRMED
            else:
                rec.failed_steps = 0
                s &= ~Status.TEST_FAILED
            rec.status = s
            if s != old:
                changed.append((d, old, s))
        return changed

    def clear(self, group: int = 0xFFFFFF) -> int:
        """ClearDiagnosticInformation: reset status and snapshot; DTCs cleared."""
        n = 0
        for rec in self.records.values():
            if group in (0xFFFFFF, rec.dtc.code):
                rec.status, rec.failed_steps, rec.snapshot, rec.occurrences = _INITIAL, 0, None, 0
                n += 1
        return n

    def by_mask(self, mask: int) -> list[DtcRecord]:
        """Records whose status has any bit of ``mask`` (ISO 14229 reportDTCByStatusMask)."""
        m = mask & STATUS_AVAILABILITY_MASK
        return [r for r in self.records.values() if r.status & m]
