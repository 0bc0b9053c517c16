"""UDS diagnostic server (ISO 14229-1) of the MCU: pure service logic, bytes in, bytes out.

:meth:`UdsServer.handle` takes one request (an ISO-TP payload; the transport is in
:mod:`ecu_sim.services`, on can-isotp) and the time, and returns the response payload (None
when the positive response is suppressed). Services:

| SID | service | sub-functions / parameters |
|---|---|---|
| 0x10 | DiagnosticSessionControl | 0x01 default, 0x03 extended (S3 = 5 s back to default) |
| 0x3E | TesterPresent | 0x00 (0x80: no response) |
| 0x22 | ReadDataByIdentifier | :data:`DIDS`, several per request |
| 0x19 | ReadDTCInformation | 0x01 number by mask, 0x02 by mask, 0x04 snapshot, 0x0A supported |
| 0x14 | ClearDiagnosticInformation | group 0xFFFFFF or one DTC |

Negative responses ``7F SID NRC``: 0x11 service not supported, 0x12 sub-function not
supported, 0x13 incorrect message length, 0x31 request out of range.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

from ecu_sim.calibration import CalibrationPage
from ecu_sim.dtc import STATUS_AVAILABILITY_MASK, DtcRecord, FaultMemory, Snapshot

__all__ = ["DIDS", "SNAPSHOT_DIDS", "SOFTWARE_VERSION", "Did", "LiveValues", "UdsServer"]

SOFTWARE_VERSION = "MHEV-MCU-EMU 0.1.0"
_S3_S = 5.0
_P2_MS, _P2_STAR_10MS = 50, 500


@dataclass(frozen=True)
class LiveValues:
    """The values of the last controller step the live DIDs report."""

    time_s: float = 0.0
    vehicle_speed_kmh: float = 0.0
    motor_speed_rpm: float = 0.0
    torque_cmd_nm: float = 0.0
    mode: int = 0
    fault_word: int = 0


@dataclass(frozen=True)
class Did:
    """One data identifier: number, name, struct code (big-endian), scale, unit, source.

    The physical value is ``raw * scale``; ``attr`` is the field of :class:`LiveValues` /
    :class:`~ecu_sim.dtc.Snapshot` (None for the identification strings).
    """

    did: int
    name: str
    code: str
    scale: float
    unit: str
    attr: str | None = None

    def encode(self, value: float) -> bytes:
        raw = round(value / self.scale)
        if self.code in ("B", "H", "I"):
            top = (1 << (8 * struct.calcsize(self.code))) - 1
            raw = min(max(raw, 0), top)
        else:
            half = 1 << (8 * struct.calcsize(self.code) - 1)
            raw = min(max(raw, -half), half - 1)
        return struct.pack(">" + self.code, raw)

    def decode(self, data: bytes) -> float:
        raw: int = struct.unpack(">" + self.code, data)[0]
        return raw * self.scale

    @property
    def size(self) -> int:
        return struct.calcsize(self.code)


#: The live DIDs (also the snapshot record's content), by number.
SNAPSHOT_DIDS: tuple[Did, ...] = (
    Did(0x0100, "vehicle_speed", "H", 0.01, "km/h", "vehicle_speed_kmh"),
    Did(0x0101, "motor_speed", "h", 1.0, "rpm", "motor_speed_rpm"),
    Did(0x0102, "torque_cmd", "h", 0.01, "Nm", "torque_cmd_nm"),
    Did(0x0103, "mode", "B", 1.0, "", "mode"),
    Did(0x0104, "fault_word", "H", 1.0, "", "fault_word"),
    Did(0x0105, "time", "I", 0.001, "s", "time_s"),
)
#: Identification DIDs (ASCII): software version, calibration ID (CRC-32 of the page).
_SW_VERSION_DID = 0xF195
_CAL_ID_DID = 0xF804
#: All DIDs that ReadDataByIdentifier answers: number -> name.
DIDS: dict[int, str] = {
    _SW_VERSION_DID: "software_version",
    _CAL_ID_DID: "calibration_id",
    **{d.did: d.name for d in SNAPSHOT_DIDS},
}
_LIVE = {d.did: d for d in SNAPSHOT_DIDS}
_SNAPSHOT_RECORD = 0x01


def calibration_id(page: CalibrationPage) -> str:
    """Calibration ID: ``MCU-CAL-`` and the CRC-32 of the page image (changes on a write)."""
    return f"MCU-CAL-{zlib.crc32(page.image()):08X}"


def _nrc(sid: int, code: int) -> bytes:
    return bytes((0x7F, sid, code))


class UdsServer:
    """Session state and services over the fault memory, the page and the live values.

    Parameters
    ----------
    memory:
        The fault memory (DTC status, snapshots).
    page:
        The calibration page (calibration ID).
    live:
        Returns the values of the last controller step.
    """

    def __init__(
        self, memory: FaultMemory, page: CalibrationPage, live: Callable[[], LiveValues]
    ) -> None:
        self.memory = memory
        self.page = page
        self.live = live
        self.session = 0x01
        self._last_request_s = 0.0
        self.stats: dict[str, int] = {"requests": 0, "negative": 0}

    def handle(self, req: bytes, t_s: float) -> bytes | None:
        """One request at time ``t_s``; the response (None: suppressed positive response)."""
        req = bytes(req)
        if not req:
            return None
        if self.session != 0x01 and t_s - self._last_request_s > _S3_S:
            self.session = 0x01  # S3 server timeout
        self._last_request_s = t_s
        self.stats["requests"] += 1
        sid = req[0]
        handler = {
            0x10: self._session_control,
            0x3E: self._tester_present,
            0x22: self._read_did,
            0x19: self._read_dtc,
            0x14: self._clear,
        }.get(sid)
        out = handler(req) if handler else _nrc(sid, 0x11)
        if out is not None and out[0] == 0x7F:
            self.stats["negative"] += 1
        return out

    def _session_control(self, req: bytes) -> bytes | None:
        if len(req) != 2:
            return _nrc(0x10, 0x13)
        sub = req[1] & 0x7F
        if sub not in (0x01, 0x03):
            return _nrc(0x10, 0x12)
        self.session = sub
        if req[1] & 0x80:
            return None
        return bytes((0x50, sub)) + struct.pack(">HH", _P2_MS, _P2_STAR_10MS)

    def _tester_present(self, req: bytes) -> bytes | None:
        if len(req) != 2:
            return _nrc(0x3E, 0x13)
        if req[1] & 0x7F != 0x00:
            return _nrc(0x3E, 0x12)
        return None if req[1] & 0x80 else bytes((0x7E, 0x00))

    def _read_did(self, req: bytes) -> bytes:
        if len(req) < 3 or len(req) % 2 != 1:
            return _nrc(0x22, 0x13)
        out = bytearray((0x62,))
        live = self.live()
        for i in range(1, len(req), 2):
            did = struct.unpack_from(">H", req, i)[0]
            if did == _SW_VERSION_DID:
                data = SOFTWARE_VERSION.encode("ascii")
            elif did == _CAL_ID_DID:
                data = calibration_id(self.page).encode("ascii")
            elif did in _LIVE:
                d = _LIVE[did]
                data = d.encode(getattr(live, d.attr or ""))
            else:
                return _nrc(0x22, 0x31)
            out += struct.pack(">H", did) + data
        return bytes(out)

    @staticmethod
    def _dtc_and_status(rec: DtcRecord) -> bytes:
        return rec.dtc.code.to_bytes(3, "big") + bytes((rec.status,))

    def _read_dtc(self, req: bytes) -> bytes:
        if len(req) < 2:
            return _nrc(0x19, 0x13)
        sub = req[1] & 0x7F
        if sub in (0x01, 0x02):
            if len(req) != 3:
                return _nrc(0x19, 0x13)
            recs = self.memory.by_mask(req[2])
            if sub == 0x01:
                return bytes((0x59, 0x01, STATUS_AVAILABILITY_MASK, 0x01)) + struct.pack(
                    ">H", len(recs)
                )
            body = b"".join(self._dtc_and_status(r) for r in recs)
            return bytes((0x59, 0x02, STATUS_AVAILABILITY_MASK)) + body
        if sub == 0x0A:
            if len(req) != 2:
                return _nrc(0x19, 0x13)
            body = b"".join(self._dtc_and_status(r) for r in self.memory.records.values())
            return bytes((0x59, 0x0A, STATUS_AVAILABILITY_MASK)) + body
        if sub == 0x04:
            if len(req) != 6:
                return _nrc(0x19, 0x13)
            code, record = int.from_bytes(req[2:5], "big"), req[5]
            rec = self.memory.records.get(code)
            if rec is None or record not in (_SNAPSHOT_RECORD, 0xFF):
                return _nrc(0x19, 0x31)
            out = bytearray((0x59, 0x04)) + self._dtc_and_status(rec)
            if rec.snapshot is not None:
                out += bytes((_SNAPSHOT_RECORD, len(SNAPSHOT_DIDS)))
                out += _snapshot_bytes(rec.snapshot)
            return bytes(out)
        return _nrc(0x19, 0x12)

    def _clear(self, req: bytes) -> bytes:
        if len(req) != 4:
            return _nrc(0x14, 0x13)
        group = int.from_bytes(req[1:4], "big")
        if group != 0xFFFFFF and group not in self.memory.records:
            return _nrc(0x14, 0x31)
        self.memory.clear(group)
        return bytes((0x54,))


def _snapshot_bytes(s: Snapshot) -> bytes:
    return b"".join(
        struct.pack(">H", d.did) + d.encode(getattr(s, d.attr or "")) for d in SNAPSHOT_DIDS
    )
