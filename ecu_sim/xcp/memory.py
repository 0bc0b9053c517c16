"""The ECU's address space as XCP sees it: calibration page, measurement RAM, ID strings.

| region | from | access |
|---|---|---|
| calibration page (:mod:`ecu_sim.calibration`) | ``0x00010000`` | read, write (range-checked) |
| measurement RAM (:mod:`ecu_sim.measurements`) | ``0x00020000`` | read only |
| identification strings (GET_ID), event names | ``0x00030000`` | read only |

Everything else is outside the pages (``ERR_OUT_OF_RANGE``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ecu_sim.calibration import CalibrationPage
from ecu_sim.measurements import MEAS_BASE, MEAS_SIZE
from ecu_sim.xcp.protocol import Err

__all__ = ["ID_BASE", "EcuMemory"]

#: Start of the read-only identification area.
ID_BASE = 0x0003_0000


@dataclass
class EcuMemory:
    """Reads and writes of the XCP slave, with the XCP error of a refused access.

    Attributes
    ----------
    page:
        The calibration page (writes go there, range-checked and logged).
    ram:
        The measurement RAM image of the last controller step.
    strings:
        Identification strings and event-channel names, by key, laid out from ``ID_BASE``.
    """

    page: CalibrationPage = field(default_factory=CalibrationPage)
    ram: bytes = bytes(MEAS_SIZE)
    strings: dict[str, bytes] = field(default_factory=dict)

    def string_address(self, key: str) -> tuple[int, int]:
        """Address and length of one identification string."""
        address = ID_BASE
        for k, v in self.strings.items():
            if k == key:
                return address, len(v)
            address += len(v)
        raise KeyError(key)

    def _id_area(self) -> bytes:
        return b"".join(self.strings.values())

    def read(self, address: int, n: int) -> bytes | Err:
        """``n`` bytes at ``address``, or ``ERR_OUT_OF_RANGE`` if any is outside a region."""
        if self.page.contains(address, n):
            data = self.page.read(address, n)
            return data if data is not None else Err.ERR_OUT_OF_RANGE
        if address >= MEAS_BASE and address + n <= MEAS_BASE + MEAS_SIZE:
            off = address - MEAS_BASE
            return self.ram[off : off + n]
        area = self._id_area()
        if address >= ID_BASE and address + n <= ID_BASE + len(area):
            off = address - ID_BASE
            return area[off : off + n]
        return Err.ERR_OUT_OF_RANGE

    def readable(self, address: int, n: int) -> bool:
        return not isinstance(self.read(address, n), Err)

    def write(self, address: int, data: bytes, t_s: float) -> Err | None:
        """Write to the calibration page; the XCP error when refused (None when accepted).

        Read-only regions answer ``ERR_WRITE_PROTECTED``; outside every region, padding or
        a value out of its range, ``ERR_OUT_OF_RANGE``.
        """
        if not self.page.contains(address, len(data)):
            if self.readable(address, len(data)):
                return Err.ERR_WRITE_PROTECTED
            return Err.ERR_OUT_OF_RANGE
        refused = self.page.write(address, data, t_s)
        return None if refused is None else Err.ERR_OUT_OF_RANGE

    def refused_reason(self) -> str | None:
        """Why the last write was refused (from the calibration log)."""
        return self.page.log[-1].error if self.page.log else None
