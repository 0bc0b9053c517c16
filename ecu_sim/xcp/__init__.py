"""XCP slave of the ECU emulator (ASAM MCD-1 XCP 1.x, on CAN): pure protocol, bytes in/out.

:mod:`ecu_sim.xcp.protocol` holds the command and error codes, :mod:`ecu_sim.xcp.memory` the
ECU's address space (calibration page, measurement RAM, identification strings),
:mod:`ecu_sim.xcp.slave` the command processor and its synchronous DAQ. Time arrives as
data; the CAN glue (identifiers, frames) is :mod:`ecu_sim.services`.
"""

from ecu_sim.xcp.memory import EcuMemory
from ecu_sim.xcp.protocol import Cmd, Err
from ecu_sim.xcp.slave import XcpSlave, XcpSlaveConfig

__all__ = ["Cmd", "EcuMemory", "Err", "XcpSlave", "XcpSlaveConfig"]
