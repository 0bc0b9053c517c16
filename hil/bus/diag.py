"""The bench's UDS tester: udsoncan over can-isotp on any python-can bus.

The DIDs and their codecs come from the ECU's own table (:mod:`ecu_sim.uds`), the CAN
identifiers from the contract (:data:`dbc.services.SERVICE_IDS`), so the tester and the
emulator cannot disagree. For a real ECU pass its identifiers.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from dbc.services import SERVICE_IDS, ServiceIds
from ecu_sim.dtc import DTCS
from ecu_sim.uds import DIDS, SNAPSHOT_DIDS, SOFTWARE_VERSION
from hil.errors import BusError, ConfigError

__all__ = ["DTC_NAMES", "did_number", "status_bits", "uds_client", "udsoncan_config"]

#: DTC number -> (SAE text, name)
DTC_NAMES: dict[int, tuple[str, str]] = {d.code: (d.sae, d.name) for d in DTCS}
_STATUS_NAMES = (
    "testFailed",
    "testFailedThisOperationCycle",
    "pendingDTC",
    "confirmedDTC",
    "testNotCompletedSinceLastClear",
    "testFailedSinceLastClear",
    "testNotCompletedThisOperationCycle",
    "warningIndicatorRequested",
)
_CAL_ID_LEN = len("MCU-CAL-00000000")


def status_bits(status: int) -> list[str]:
    """Names of the ISO 14229-1 status bits set in ``status``."""
    return [n for i, n in enumerate(_STATUS_NAMES) if status >> i & 1]


def _codecs() -> dict[int, Any]:
    import udsoncan

    class Scaled(udsoncan.DidCodec):
        def __init__(self, did: Any) -> None:
            super().__init__(">" + did.code)
            self.did = did

        def decode(self, payload: bytes) -> float:
            return float(self.did.decode(payload))

        def encode(self, value: Any) -> bytes:
            return bytes(self.did.encode(value))

    codecs: dict[int, Any] = {d.did: Scaled(d) for d in SNAPSHOT_DIDS}
    codecs[0xF195] = udsoncan.AsciiCodec(len(SOFTWARE_VERSION))
    codecs[0xF804] = udsoncan.AsciiCodec(_CAL_ID_LEN)
    return codecs


def udsoncan_config(timeout_s: float = 2.0) -> dict[str, Any]:
    """udsoncan client configuration with the MCU's DID codecs."""
    import udsoncan.configs

    cfg = dict(udsoncan.configs.default_client_config)
    cfg["data_identifiers"] = _codecs()
    cfg["request_timeout"] = timeout_s
    cfg["p2_timeout"] = timeout_s
    cfg["p2_star_timeout"] = timeout_s
    cfg["exception_on_negative_response"] = True
    cfg["exception_on_unexpected_response"] = True
    # the emulator answers at its task period, which a loaded bench may stretch: keep ours
    cfg["use_server_timing"] = False
    return cfg


def did_number(text: str) -> int:
    """A DID from its number (``0xF195``, ``61845``) or its name (``software_version``)."""
    by_name = {name: did for did, name in DIDS.items()}
    if text in by_name:
        return by_name[text]
    try:
        return int(text, 0)
    except ValueError:
        known = ", ".join(f"{n} (0x{d:04X})" for d, n in DIDS.items())
        raise ConfigError(f"DID {text!r}: not a number nor one of {known}") from None


@contextmanager
def uds_client(bus: Any, ids: ServiceIds = SERVICE_IDS, timeout_s: float = 2.0) -> Iterator[Any]:
    """An open udsoncan ``Client`` to the MCU over ISO-TP (can-isotp) on ``bus``."""
    try:
        import isotp
        import udsoncan.client
        import udsoncan.connections
    except ImportError as err:
        raise ConfigError(
            f"UDS needs the diag extra (pip install 'mhev-hil[diag]'): {err}"
        ) from err
    address = isotp.Address(
        isotp.AddressingMode.Normal_11bits, txid=ids.uds_request, rxid=ids.uds_response
    )
    wait_ms = int(timeout_s * 1000)  # the server answers at its task rate, maybe slowed
    params = {
        "tx_padding": 0xCC,
        "blocking_send": False,
        "rx_flowcontrol_timeout": wait_ms,
        "rx_consecutive_frame_timeout": wait_ms,
    }
    stack = isotp.CanStack(bus, address=address, params=params)
    conn = udsoncan.connections.PythonIsoTpConnection(stack)
    try:
        config: Any = udsoncan_config(timeout_s)
        with udsoncan.client.Client(conn, config=config) as client:
            yield client
    except udsoncan.exceptions.TimeoutException as err:
        raise BusError(f"UDS: no answer from 0x{ids.uds_response:X}: {err}") from err
