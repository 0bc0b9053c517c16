"""`hil xcp get|set NAME [VALUE]`: read a measurement or characteristic, write a
characteristic, over XCP on CAN on any python-can bus (the emulator or a real ECU)."""

from __future__ import annotations

import argparse
import json
import sys

from dbc.services import SERVICE_IDS
from hil.bus.xcp_master import load_a2l, lookup, read, write, xcp_master
from hil.cli._common import BUS_HELP, add_bus, open_bus
from hil.errors import ConfigError

__all__ = ["cmd_xcp", "register"]


def cmd_xcp(args: argparse.Namespace) -> int:
    table = load_a2l(args.a2l) if args.a2l else None
    var = lookup(args.name, table)
    ids = (table or {}).get("ids") or SERVICE_IDS
    value = None
    if args.action == "set":
        if args.value is None:
            raise ConfigError(f"xcp set {args.name}: give the VALUE")
        try:
            value = float(args.value)
        except ValueError:
            raise ConfigError(f"xcp set {args.name} {args.value!r}: not a number") from None
    elif args.value is not None:
        raise ConfigError("xcp get takes no VALUE")
    bus = open_bus(args)
    try:
        with xcp_master(bus, ids, timeout_s=args.timeout) as master:
            before = read(master, var)
            if value is not None:
                write(master, var, value)
            now = read(master, var)
    finally:
        bus.shutdown()
    out = {"name": var.name, "address": f"0x{var.address:08X}", "unit": var.unit, "value": now}
    if value is not None:
        out["previous"] = before
    if args.json:
        print(json.dumps(out))
    else:
        prev = f" (was {before:g})" if value is not None else ""
        print(f"{var.name} = {now:g} {var.unit}{prev}".rstrip())
    if value is not None and abs(now - value) > 1e-6 * max(1.0, abs(value)):
        print(f"hil xcp: {var.name} reads back {now:g}, not {value:g}", file=sys.stderr)
        return 1
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "xcp",
        help="read/write the ECU's variables over XCP on CAN (names as in `hil a2l`)",
        epilog=BUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("action", choices=("get", "set"))
    p.add_argument("name", help="characteristic or measurement; NAME[i] for an array element")
    p.add_argument("value", nargs="?", help="new value (set)")
    p.add_argument(
        "--a2l",
        metavar="FILE.a2l",
        help="take names, addresses, types, conversions and the XCP on CAN IDs from this A2L "
        "(a real ECU's; default: the emulator's own tables)",
    )
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="per command (2 s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_bus(p)
    p.set_defaults(func=cmd_xcp)
