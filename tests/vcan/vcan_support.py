"""Shared by the SocketCAN tier: the vcan0 check, the run speed, the figures report.

The tests here need a real SocketCAN interface (``vcan0`` unless ``VCAN_CHANNEL`` says
otherwise) and can-utils. Where the kernel has no CAN or the interface is missing they skip
with the reason; under ``make test-vcan`` (``VCAN_REQUIRED=1``, and inside the VM, where
``VCAN_VM=1``) a missing interface is an error instead, so the tier never passes by skipping.

Settings (environment): ``VCAN_SPEED`` simulated seconds per wall second of the wall-clock
runs (default 0.03 in the VM, where code runs 30-40x slower, else 0.5); ``VCAN_ARTIFACTS`` a
directory that keeps the logs, traces and ``report.json`` of the session (default: pytest's
temporary directory).
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "tools" / "vcan") not in sys.path:
    sys.path.insert(0, str(ROOT / "tools" / "vcan"))  # candump_check

CHANNEL = os.environ.get("VCAN_CHANNEL", "vcan0")
IN_VM = os.environ.get("VCAN_VM") == "1"
REQUIRED = IN_VM or os.environ.get("VCAN_REQUIRED") == "1"
#: figures the tests measured; printed at the end of the session and saved as report.json
REPORT: dict[str, Any] = {}


def speed() -> float:
    """Simulated seconds per wall second for the wall-clock runs of this tier."""
    value = float(os.environ.get("VCAN_SPEED", "0.03" if IN_VM else "0.5"))
    if not 0.0 < value <= 1.0:
        raise ValueError(f"VCAN_SPEED = {value} outside (0, 1]")
    return value


def slowdown() -> float:
    """How much slower than this machine's host the code runs (timeouts scale with it)."""
    return 40.0 if IN_VM else 1.0


def vcan_unavailable(channel: str = CHANNEL) -> str | None:
    """Why ``channel`` cannot be used here (None if it can): kernel CAN, interface, up."""
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (AttributeError, OSError) as err:
        return (
            f"this kernel has no SocketCAN (socket(AF_CAN): {err}); "
            "`make test-vcan` runs this tier in a VM with vcan0"
        )
    with sock:
        try:
            sock.bind((channel,))
        except OSError as err:
            return (
                f"no CAN interface {channel} ({err.strerror}); bring it up "
                "(README: SocketCAN) or run `make test-vcan`"
            )
    try:
        flags = int(Path(f"/sys/class/net/{channel}/flags").read_text(), 16)
    except (OSError, ValueError):
        flags = 1
    if not flags & 0x1:  # IFF_UP
        return f"{channel} exists but is down (`sudo ip link set up {channel}`)"
    missing = [t for t in ("candump", "cansend") if shutil.which(t) is None]
    if missing:
        return f"can-utils missing ({', '.join(missing)}; `sudo apt-get install can-utils`)"
    return None


def require_vcan() -> str:
    """The channel, or skip (fail under ``make test-vcan``) with the reason."""
    reason = vcan_unavailable()
    if reason is not None:
        if REQUIRED:
            pytest.fail(f"vcan tier required but unavailable: {reason}", pytrace=False)
        pytest.skip(reason)
    return CHANNEL


def add_lines(*lines: str) -> None:
    """Lines for the end-of-session figures section."""
    REPORT.setdefault("lines", []).extend(lines)
