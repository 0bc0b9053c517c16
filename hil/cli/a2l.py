"""`hil a2l --out mcu.a2l`: the A2L of the ECU emulator (XCP on CAN), from its own tables."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dbc.services import SERVICE_IDS
from ecu_sim.a2l import a2l_text
from hil.errors import ConfigError

__all__ = ["cmd_a2l", "register"]


def cmd_a2l(args: argparse.Namespace) -> int:
    text = a2l_text(SERVICE_IDS.xcp_cro, SERVICE_IDS.xcp_dto, bitrate=args.bitrate)
    if args.out in (None, "-"):
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    try:
        out.write_text(text, encoding="ascii")
    except OSError as err:
        raise ConfigError(f"--out {out}: {err.strerror or err}") from err
    n_char = text.count("/begin CHARACTERISTIC")
    n_meas = text.count("/begin MEASUREMENT")
    print(
        f"hil a2l: wrote {out} ({n_char} characteristics, {n_meas} measurements; XCP on CAN "
        f"0x{SERVICE_IDS.xcp_cro:X}/0x{SERVICE_IDS.xcp_dto:X} at {args.bitrate} bit/s)",
        file=sys.stderr,
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "a2l", help="write the A2L (ASAM MCD-2 MC) of the ECU emulator for XCP tools"
    )
    p.add_argument("--out", metavar="FILE.a2l", help="output file (default: stdout)")
    p.add_argument(
        "--bitrate",
        type=int,
        default=500_000,
        metavar="BIT_S",
        help="CAN bit rate written in IF_DATA XCP_ON_CAN (default 500000, the contract's)",
    )
    p.set_defaults(func=cmd_a2l)
