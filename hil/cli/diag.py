"""`hil diag dtc|clear|read DID`: the ECU's fault memory and data identifiers over UDS on
CAN (ISO-TP), on any python-can bus (the emulator or a real ECU)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from hil.bus.diag import DTC_NAMES, did_number, status_bits, uds_client
from hil.cli._common import BUS_HELP, add_bus, open_bus
from hil.errors import ConfigError, HilError

__all__ = ["cmd_diag", "register"]


def _dtcs(client: Any, mask: int, snapshots: bool) -> list[dict[str, Any]]:
    out = []
    for d in client.get_dtc_by_status_mask(mask).service_data.dtcs:
        status = d.status.get_byte_as_int()
        sae, name = DTC_NAMES.get(d.id, (f"0x{d.id:06X}", "?"))
        row: dict[str, Any] = {
            "dtc": f"0x{d.id:06X}",
            "code": sae,
            "name": name,
            "status": f"0x{status:02X}",
            "bits": status_bits(status),
        }
        if snapshots:
            snap = client.get_dtc_snapshot_by_dtc_number(d.id, record_number=1)
            recs = snap.service_data.dtcs[0].snapshots if snap.service_data.dtcs else []
            row["snapshot"] = {f"0x{s.did:04X}": s.data for s in recs}
        out.append(row)
    return out


def cmd_diag(args: argparse.Namespace) -> int:
    import udsoncan.exceptions

    if args.action == "read" and not args.did:
        raise ConfigError("diag read: give a DID (number or name)")
    dids = [did_number(d) for d in args.did] if args.action == "read" else []
    mask = int(args.mask, 0)
    bus = open_bus(args)
    try:
        with uds_client(bus, timeout_s=args.timeout) as client:
            try:
                if args.action == "dtc":
                    result: Any = _dtcs(client, mask, args.snapshot)
                elif args.action == "clear":
                    client.clear_dtc(0xFFFFFF)
                    result = {"cleared": True, "remaining": _dtcs(client, mask, False)}
                else:
                    values = client.read_data_by_identifier(dids).service_data.values
                    result = {f"0x{k:04X}": v for k, v in values.items()}
            except udsoncan.exceptions.NegativeResponseException as err:
                raise HilError(f"diag {args.action}: negative response: {err}") from err
    finally:
        bus.shutdown()
    if args.json:
        print(json.dumps(result, indent=1))
    elif args.action == "dtc":
        for r in result:
            print(f"{r['code']}  {r['name']:<18} status {r['status']}  {', '.join(r['bits'])}")
            if "snapshot" in r:
                print(f"    snapshot {r['snapshot']}")
        if not result:
            print(f"no DTC with a status bit of mask 0x{mask:02X}")
    elif args.action == "clear":
        print(f"cleared; DTCs with a bit of mask 0x{mask:02X} now: {len(result['remaining'])}")
    else:
        for k, v in result.items():
            print(f"{k} = {v}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "diag",
        help="read DTCs / clear them / read DIDs over UDS on CAN (udsoncan, ISO-TP)",
        epilog=BUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("action", choices=("dtc", "clear", "read"))
    p.add_argument("did", nargs="*", help="read: DIDs by number (0xF195) or name")
    p.add_argument(
        "--mask",
        default="0x2F",
        help="DTC status mask for dtc/clear (default 0x2F: failed, pending, confirmed, ...)",
    )
    p.add_argument("--snapshot", action="store_true", help="dtc: also read each snapshot")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="per request (2 s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_bus(p)
    p.set_defaults(func=cmd_diag)
