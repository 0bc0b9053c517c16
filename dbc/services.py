"""Diagnostic and calibration identifiers of the contract (XCP on CAN, UDS on CAN).

Not messages of ``mhev.dbc`` (they carry protocol data units, not signals, and have no
cycle time or E2E): the contract's "Services" section (``docs/contract.md``) fixes them
here, once, for the ECU emulator, the bench commands and the A2L. All 11-bit, classic CAN,
DLC up to 8; the MCU is the XCP slave and the UDS server.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

__all__ = [
    "SERVICE_IDS",
    "ServiceIds",
    "service_frame",
]


@dataclass(frozen=True)
class ServiceIds:
    """CAN identifiers of the MCU's services.

    Attributes
    ----------
    xcp_cro:
        XCP command (CRO), master -> MCU.
    xcp_dto:
        XCP response, error, event and DAQ packets (CTO/DTO), MCU -> master.
    uds_request:
        UDS physical request, tester -> MCU (ISO-TP, normal 11-bit addressing).
    uds_response:
        UDS response, MCU -> tester.
    uds_functional:
        UDS functional request (all ECUs), tester -> MCU.
    """

    xcp_cro: int = 0x7F0
    xcp_dto: int = 0x7F1
    uds_request: int = 0x7E2
    uds_response: int = 0x7EA
    uds_functional: int = 0x7DF

    def all(self) -> tuple[int, ...]:
        return (
            self.xcp_cro,
            self.xcp_dto,
            self.uds_request,
            self.uds_response,
            self.uds_functional,
        )


#: The identifiers of the contract.
SERVICE_IDS = ServiceIds()


#: the frame type service traffic uses (python-can's message), for the ECU's glue
Frame = can.Message


def service_frame(frame_id: int, data: bytes, timestamp_s: float = 0.0) -> can.Message:
    """A service frame (XCP or UDS) as the nodes send it: 11-bit ID, classic CAN."""
    return can.Message(
        arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=timestamp_s
    )
