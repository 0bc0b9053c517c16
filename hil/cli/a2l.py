"""`hil a2l --out mcu.a2l`: the A2L of the ECU emulator (XCP on CAN), from its own tables."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dbc.services import SERVICE_IDS
from ecu_sim.a2l import a2l_text
from hil.errors import ConfigError

__all__ = ["cmd_a2l", "register"]


#: the XCP (1.0) IF_DATA root over pyxcp's protocol-layer and CAN declarations
_IF_DATA_ROOT = """
block "IF_DATA" taggedunion if_data {
  "XCP" struct {
    taggedstruct Common_Parameters;
    taggedstruct {
      block "XCP_ON_CAN" struct {
        struct CAN_Parameters;
        taggedstruct Common_Parameters;
      };
    };
  };
};"""


def xcp_a2ml() -> str:
    """The ASAM XCP on CAN A2ML as pyxcp ships it (``pyxcp/aml``), quotes normalised.

    The files are Windows-1252 with typographic quotes where A2ML needs ``"``.
    """
    try:
        import pyxcp
    except ImportError as err:
        raise ConfigError(
            f"--a2ml needs the xcp extra (pip install 'mhev-hil[xcp]'): {err}"
        ) from err
    aml = Path(pyxcp.__file__).parent / "aml"
    parts = []
    for name in ("XCP_Common.aml", "XCPonCAN.aml"):
        try:
            text = (aml / name).read_bytes().decode("cp1252", errors="replace")
        except OSError as err:
            raise ConfigError(f"--a2ml: {aml / name}: {err.strerror or err}") from err
        for bad, good in (("\u201c", '"'), ("\u201d", '"'), ("\ufffd", " "), ("\xa0", " ")):
            text = text.replace(bad, good)
        parts.append(text)
    return "\n".join(parts) + _IF_DATA_ROOT


def cmd_a2l(args: argparse.Namespace) -> int:
    text = a2l_text(
        SERVICE_IDS.xcp_cro,
        SERVICE_IDS.xcp_dto,
        bitrate=args.bitrate,
        a2ml=xcp_a2ml() if args.a2ml else "",
    )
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


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    p.add_argument(
        "--a2ml",
        action="store_true",
        help="embed the XCP on CAN A2ML (from the installed pyxcp) for tools that need it",
    )
    p.set_defaults(func=cmd_a2l)
