"""XCP slave: command processor and synchronous DAQ, bytes in, bytes out.

:meth:`XcpSlave.handle` takes one command (the data of a CRO) and the time, and returns the
packets to send back (one response or error; none for a command while disconnected, as the
standard says: "the slave processes only CONNECT"). :meth:`XcpSlave.event` is called after
each controller step with the event channel and returns the DAQ packets (DTOs) due, each
``PID + data`` (identification field: absolute ODT number). No request ever raises: a
malformed one gets ``ERR_CMD_SYNTAX``, an unknown one ``ERR_CMD_UNKNOWN``, an address outside
the pages ``ERR_OUT_OF_RANGE``, a write to read-only memory ``ERR_WRITE_PROTECTED``, a DAQ
command out of order ``ERR_SEQUENCE``.

Supported: CONNECT, DISCONNECT, GET_STATUS, SYNCH, GET_COMM_MODE_INFO, GET_ID, SET_MTA,
UPLOAD, SHORT_UPLOAD, DOWNLOAD, SHORT_DOWNLOAD, dynamic DAQ (FREE_DAQ, ALLOC_DAQ, ALLOC_ODT,
ALLOC_ODT_ENTRY, SET_DAQ_PTR, WRITE_DAQ, SET_DAQ_LIST_MODE, START_STOP_DAQ_LIST,
START_STOP_SYNCH, GET_DAQ_PROCESSOR_INFO, GET_DAQ_RESOLUTION_INFO, GET_DAQ_EVENT_INFO). Byte
order Intel, address granularity BYTE, no seed & key (nothing protected), no block mode, no
DAQ timestamps.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from ecu_sim.xcp.memory import EcuMemory
from ecu_sim.xcp.protocol import PID_ERR, PID_RES, Cmd, Err

__all__ = ["DaqList", "XcpSlave", "XcpSlaveConfig"]

_RESOURCE_CAL_PAG = 0x01
_RESOURCE_DAQ = 0x04
_COMM_MODE_OPTIONAL = 0x80  # GET_COMM_MODE_INFO available
_SESSION_DAQ_RUNNING = 0x40
_MODE_SELECTED = 0x01
_MODE_RUNNING = 0x40
_MODE_TIMESTAMP = 0x10
_MODE_PID_OFF = 0x20
_MODE_DIRECTION_STIM = 0x02
#: identification types answered by GET_ID (ASCII text, A2L name without path and suffix)
_ID_TYPES = {0: "ascii", 1: "a2l_name"}


@dataclass(frozen=True)
class XcpSlaveConfig:
    """What the slave announces.

    Attributes
    ----------
    max_cto, max_dto:
        Largest command / data packet (8 on classic CAN).
    event_channels:
        Names and cycle times (ms) of the event channels; channel 0 is the controller step.
    max_odt_entries:
        Total ODT entries the DAQ memory holds.
    """

    max_cto: int = 8
    max_dto: int = 8
    event_channels: tuple[tuple[str, int], ...] = (("controller_step_10ms", 10),)
    max_odt_entries: int = 256


@dataclass
class _Odt:
    entries: list[tuple[int, int] | None]  # (address, size) per entry


@dataclass
class DaqList:
    """One dynamic DAQ list."""

    odts: list[_Odt] = field(default_factory=list)
    mode: int = 0
    event: int = 0
    prescaler: int = 1
    priority: int = 0
    first_pid: int = 0
    countdown: int = 0

    @property
    def running(self) -> bool:
        return bool(self.mode & _MODE_RUNNING)


def _ok(*payload: int) -> list[bytes]:
    return [bytes((PID_RES, *payload))]


def _err(code: Err) -> list[bytes]:
    return [bytes((PID_ERR, int(code)))]


class XcpSlave:
    """The slave's protocol state: connection, MTA, DAQ lists.

    Parameters
    ----------
    memory:
        The address space (calibration page, measurement RAM, ID strings).
    config:
        Packet sizes and event channels.
    """

    def __init__(self, memory: EcuMemory, config: XcpSlaveConfig | None = None) -> None:
        self.memory = memory
        self.cfg = config or XcpSlaveConfig()
        self.connected = False
        self.mta = 0
        self.daq: list[DaqList] = []
        self._alloc_stage = 0  # 0 free, 1 lists, 2 odts, 3 entries
        self._ptr: tuple[int, int, int] | None = None
        #: counters of what was asked and answered
        self.stats: dict[str, int] = {"commands": 0, "errors": 0, "ignored": 0, "dtos": 0}
        for i, (name, _) in enumerate(self.cfg.event_channels):
            self.memory.strings.setdefault(f"event{i}", name.encode("ascii"))

    # ------------------------------------------------------------------ entry points
    def handle(self, cro: bytes, t_s: float) -> list[bytes]:
        """Process one command at time ``t_s``; the packets to send back."""
        cro = bytes(cro)
        if not cro:
            self.stats["ignored"] += 1
            return []
        code = cro[0]
        if not self.connected and code != Cmd.CONNECT:
            self.stats["ignored"] += 1
            return []
        self.stats["commands"] += 1
        try:
            cmd = Cmd(code)
        except ValueError:
            out = _err(Err.ERR_CMD_UNKNOWN)
        else:
            try:
                out = getattr(self, f"_cmd_{cmd.name.lower()}")(cro, t_s)
            except (IndexError, struct.error):  # too short for its fields
                out = _err(Err.ERR_CMD_SYNTAX)
        if out and out[0][0] == PID_ERR:
            self.stats["errors"] += 1
        return out

    def event(self, channel: int) -> list[bytes]:
        """The DTOs due at one occurrence of event ``channel`` (after a controller step)."""
        if not self.connected:
            return []
        out: list[bytes] = []
        for dl in self.daq:
            if not dl.running or dl.event != channel:
                continue
            if dl.countdown > 0:
                dl.countdown -= 1
                continue
            dl.countdown = dl.prescaler - 1
            for k, odt in enumerate(dl.odts):
                data = bytearray((dl.first_pid + k,))
                for entry in odt.entries:
                    if entry is None:
                        continue
                    value = self.memory.read(*entry)
                    data += value if isinstance(value, bytes) else bytes(entry[1])
                out.append(bytes(data))
        self.stats["dtos"] += len(out)
        return out

    @property
    def daq_running(self) -> bool:
        return any(dl.running for dl in self.daq)

    # ------------------------------------------------------------------ session
    def _cmd_connect(self, cro: bytes, t_s: float) -> list[bytes]:
        self.connected = True
        dto = struct.pack("<H", self.cfg.max_dto)
        return _ok(
            _RESOURCE_CAL_PAG | _RESOURCE_DAQ, _COMM_MODE_OPTIONAL, self.cfg.max_cto, *dto, 1, 1
        )

    def _cmd_disconnect(self, cro: bytes, t_s: float) -> list[bytes]:
        self.connected = False
        self._free()
        return _ok()

    def _cmd_get_status(self, cro: bytes, t_s: float) -> list[bytes]:
        session = _SESSION_DAQ_RUNNING if self.daq_running else 0
        return _ok(session, 0, 0, 0, 0)

    def _cmd_synch(self, cro: bytes, t_s: float) -> list[bytes]:
        return _err(Err.ERR_CMD_SYNCH)

    def _cmd_get_comm_mode_info(self, cro: bytes, t_s: float) -> list[bytes]:
        return _ok(0, 0, 0, 0, 0, 0, 0x10)

    def _cmd_get_id(self, cro: bytes, t_s: float) -> list[bytes]:
        key = _ID_TYPES.get(cro[1])
        if key is None or key not in self.memory.strings:
            return _ok(0, 0, 0, *struct.pack("<I", 0))
        self.mta, length = self.memory.string_address(key)
        return _ok(0, 0, 0, *struct.pack("<I", length))

    # ------------------------------------------------------------------ memory
    def _cmd_set_mta(self, cro: bytes, t_s: float) -> list[bytes]:
        ext, address = cro[3], struct.unpack_from("<I", cro, 4)[0]
        if ext != 0:
            return _err(Err.ERR_OUT_OF_RANGE)
        self.mta = address
        return _ok()

    def _upload(self, address: int, n: int) -> list[bytes]:
        if n == 0 or n > self.cfg.max_cto - 1:
            return _err(Err.ERR_OUT_OF_RANGE)
        data = self.memory.read(address, n)
        if isinstance(data, Err):
            return _err(data)
        self.mta = address + n
        return [bytes((PID_RES,)) + data]

    def _cmd_upload(self, cro: bytes, t_s: float) -> list[bytes]:
        return self._upload(self.mta, cro[1])

    def _cmd_short_upload(self, cro: bytes, t_s: float) -> list[bytes]:
        n, ext, address = cro[1], cro[3], struct.unpack_from("<I", cro, 4)[0]
        if ext != 0:
            return _err(Err.ERR_OUT_OF_RANGE)
        return self._upload(address, n)

    def _download(self, address: int, data: bytes, t_s: float) -> list[bytes]:
        err = self.memory.write(address, data, t_s)
        if err is not None:
            return _err(err)
        self.mta = address + len(data)
        return _ok()

    def _cmd_download(self, cro: bytes, t_s: float) -> list[bytes]:
        n = cro[1]
        if n == 0 or n > self.cfg.max_cto - 2:
            return _err(Err.ERR_OUT_OF_RANGE)  # no block mode: one packet only
        if len(cro) < 2 + n:
            return _err(Err.ERR_CMD_SYNTAX)
        return self._download(self.mta, cro[2 : 2 + n], t_s)

    def _cmd_short_download(self, cro: bytes, t_s: float) -> list[bytes]:
        n, ext, address = cro[1], cro[3], struct.unpack_from("<I", cro, 4)[0]
        if n == 0 or n > self.cfg.max_cto - 8:
            return _err(Err.ERR_OUT_OF_RANGE)
        if len(cro) < 8 + n:
            return _err(Err.ERR_CMD_SYNTAX)
        if ext != 0:
            return _err(Err.ERR_OUT_OF_RANGE)
        return self._download(address, cro[8 : 8 + n], t_s)

    # ------------------------------------------------------------------ DAQ setup
    def _free(self) -> None:
        self.daq = []
        self._alloc_stage = 0
        self._ptr = None

    def _entries_used(self) -> int:
        return sum(len(o.entries) for dl in self.daq for o in dl.odts)

    def _cmd_free_daq(self, cro: bytes, t_s: float) -> list[bytes]:
        self._free()
        self._alloc_stage = 1
        return _ok()

    def _list(self, cro: bytes, at: int = 2) -> DaqList | None:
        n = struct.unpack_from("<H", cro, at)[0]
        return self.daq[n] if n < len(self.daq) else None

    def _cmd_alloc_daq(self, cro: bytes, t_s: float) -> list[bytes]:
        count = struct.unpack_from("<H", cro, 2)[0]
        if self._alloc_stage != 1 or self.daq:
            return _err(Err.ERR_SEQUENCE)
        if count > 0xFC:
            return _err(Err.ERR_MEMORY_OVERFLOW)
        self.daq = [DaqList() for _ in range(count)]
        self._alloc_stage = 2
        return _ok()

    def _cmd_alloc_odt(self, cro: bytes, t_s: float) -> list[bytes]:
        dl, count = self._list(cro), cro[4]
        if self._alloc_stage != 2:
            return _err(Err.ERR_SEQUENCE)
        if dl is None:
            return _err(Err.ERR_OUT_OF_RANGE)
        if sum(len(d.odts) for d in self.daq) + count > 0xFC:  # PIDs 0..0xFB
            return _err(Err.ERR_MEMORY_OVERFLOW)
        dl.odts.extend(_Odt([]) for _ in range(count))
        pid = 0
        for d in self.daq:
            d.first_pid = pid
            pid += len(d.odts)
        return _ok()

    def _cmd_alloc_odt_entry(self, cro: bytes, t_s: float) -> list[bytes]:
        dl, odt, count = self._list(cro), cro[4], cro[5]
        if self._alloc_stage not in (2, 3):
            return _err(Err.ERR_SEQUENCE)
        if dl is None or odt >= len(dl.odts):
            return _err(Err.ERR_OUT_OF_RANGE)
        if self._entries_used() + count > self.cfg.max_odt_entries:
            return _err(Err.ERR_MEMORY_OVERFLOW)
        dl.odts[odt].entries.extend([None] * count)
        self._alloc_stage = 3
        return _ok()

    def _cmd_set_daq_ptr(self, cro: bytes, t_s: float) -> list[bytes]:
        dl, odt, entry = self._list(cro), cro[4], cro[5]
        if dl is None or odt >= len(dl.odts) or entry >= len(dl.odts[odt].entries):
            return _err(Err.ERR_OUT_OF_RANGE)
        if dl.running:
            return _err(Err.ERR_DAQ_ACTIVE)
        self._ptr = (self.daq.index(dl), odt, entry)
        return _ok()

    def _cmd_write_daq(self, cro: bytes, t_s: float) -> list[bytes]:
        bit, size, ext = cro[1], cro[2], cro[3]
        address = struct.unpack_from("<I", cro, 4)[0]
        if self._ptr is None:
            return _err(Err.ERR_SEQUENCE)
        d, o, e = self._ptr
        odt = self.daq[d].odts[o]
        if e >= len(odt.entries):
            return _err(Err.ERR_OUT_OF_RANGE)
        if bit != 0xFF or ext != 0 or size == 0 or not self.memory.readable(address, size):
            return _err(Err.ERR_OUT_OF_RANGE)
        used = sum(s for a, s in (x for x in odt.entries if x is not None))
        old = odt.entries[e]
        if used - (old[1] if old else 0) + size > self.cfg.max_dto - 1:
            return _err(Err.ERR_DAQ_CONFIG)  # the ODT no longer fits one DTO
        odt.entries[e] = (address, size)
        self._ptr = (d, o, e + 1)
        return _ok()

    def _cmd_set_daq_list_mode(self, cro: bytes, t_s: float) -> list[bytes]:
        mode = cro[1]
        dl = self._list(cro)
        event, prescaler, priority = struct.unpack_from("<H", cro, 4)[0], cro[6], cro[7]
        if dl is None or event >= len(self.cfg.event_channels) or prescaler == 0:
            return _err(Err.ERR_OUT_OF_RANGE)
        if mode & (_MODE_TIMESTAMP | _MODE_PID_OFF | _MODE_DIRECTION_STIM):
            return _err(Err.ERR_MODE_NOT_VALID)
        dl.mode = (dl.mode & (_MODE_RUNNING | _MODE_SELECTED)) | mode
        dl.event, dl.prescaler, dl.priority = event, prescaler, priority
        return _ok()

    def _cmd_start_stop_daq_list(self, cro: bytes, t_s: float) -> list[bytes]:
        mode, dl = cro[1], self._list(cro)
        if dl is None or mode > 2:
            return _err(Err.ERR_OUT_OF_RANGE)
        if mode == 0:
            dl.mode &= ~_MODE_RUNNING
        elif mode == 1:
            dl.mode |= _MODE_RUNNING
            dl.countdown = 0
        else:
            dl.mode |= _MODE_SELECTED
        return _ok(dl.first_pid)

    def _cmd_start_stop_synch(self, cro: bytes, t_s: float) -> list[bytes]:
        mode = cro[1]
        if mode > 2:
            return _err(Err.ERR_OUT_OF_RANGE)
        for dl in self.daq:
            if mode == 0:
                dl.mode &= ~(_MODE_RUNNING | _MODE_SELECTED)
            elif dl.mode & _MODE_SELECTED:
                if mode == 1:
                    dl.mode |= _MODE_RUNNING
                    dl.countdown = 0
                else:
                    dl.mode &= ~_MODE_RUNNING
                dl.mode &= ~_MODE_SELECTED
        return _ok()

    # ------------------------------------------------------------------ DAQ info
    def _cmd_get_daq_processor_info(self, cro: bytes, t_s: float) -> list[bytes]:
        properties = 0x01 | 0x02  # dynamic configuration, prescaler supported
        events = struct.pack("<H", len(self.cfg.event_channels))
        return _ok(properties, *struct.pack("<H", 0xFC), *events, 0, 0x00)

    def _cmd_get_daq_resolution_info(self, cro: bytes, t_s: float) -> list[bytes]:
        size = self.cfg.max_dto - 1
        return _ok(1, size, 1, size, 0, 0, 0)

    def _cmd_get_daq_event_info(self, cro: bytes, t_s: float) -> list[bytes]:
        event = struct.unpack_from("<H", cro, 2)[0]
        if event >= len(self.cfg.event_channels):
            return _err(Err.ERR_OUT_OF_RANGE)
        name, cycle_ms = self.cfg.event_channels[event]
        self.mta, length = self.memory.string_address(f"event{event}")
        unit_1ms = 6  # EVENT_CHANNEL_TIME_UNIT_1MS
        return _ok(0x04, 0xFF, length, cycle_ms, unit_1ms, 0)
