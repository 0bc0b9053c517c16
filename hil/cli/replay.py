"""`hil replay`: play a recorded frame log (ASC, BLF, candump, MF4) onto a bus."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import uuid
from typing import Any

import can

from hil.cli._common import BUS_HELP, add_bus, check_positive, contract_or_fail, open_bus
from hil.errors import ConfigError
from hil.io.mdf import changed_fields, check_mdf_output, run_metadata
from hil.io.readers import read_frames
from hil.io.trace import open_frame_log
from hil.run.closed_loop import stop_on_signals
from hil.run.replay import ReplayConfig, replay

__all__ = ["cmd_replay", "register"]

EPILOG = (
    """\
Examples:
  hil replay run.blf -i socketcan -c vcan0                  byte for byte, original timing
  hil replay run.mf4 --only plant -i socketcan -c can0 --can-log answers.blf
                                      the plant side to a real ECU; record what it answers
  hil replay run.blf --only plant --regenerate-e2e --loop -i pcan -c PCAN_USBBUS1 -b 500000
  hil replay run.blf --only plant --with-ecu --virtual-clock --can-log replayed.mf4
                                      open loop against the ECU emulator, as fast as it goes

"""
    + BUS_HELP
)


def _virtual_wanted(args: argparse.Namespace) -> bool:
    return bool(args.with_ecu or args.virtual_clock)


def _config(args: argparse.Namespace) -> ReplayConfig:
    check_positive(args, "speed", "duration")
    if args.virtual_clock and args.speed is not None:
        raise ConfigError("--speed scales the wall clock; the virtual clock has no speed")
    if args.loop and args.virtual_clock and args.duration is None:
        raise ConfigError("--loop on the virtual clock never ends: give --duration")
    iface = getattr(args, "interface", None)
    if _virtual_wanted(args) and iface not in (None, "virtual"):
        what = "--with-ecu" if args.with_ecu else "--virtual-clock"
        raise ConfigError(
            f"{what} runs on python-can's virtual interface (in this process), not {iface}; "
            "for a real bus run `hil ecu` as its own process"
        )
    return ReplayConfig(
        speed=args.speed or 1.0,
        only=tuple(args.only or ()),
        regenerate_e2e=args.regenerate_e2e,
        loop=args.loop,
        duration_s=args.duration,
        virtual_clock=args.virtual_clock,
        with_ecu=args.with_ecu,
        ecu_params=_ecu_params(args.ecu_param, args.with_ecu),
    )


def _default_params() -> Any:
    from ecu_sim.params import ControllerParams

    return ControllerParams()


def _ecu_params(items: list[str] | None, with_ecu: bool) -> Any:
    """``--ecu-param NAME=VALUE``: the in-process ECU's calibration with those changed."""
    if not items:
        return None
    if not with_ecu:
        raise ConfigError("--ecu-param calibrates the in-process ECU emulator: add --with-ecu")
    import dataclasses

    from ecu_sim.params import ControllerParams

    base = ControllerParams()
    fields = {f.name for f in dataclasses.fields(base)}
    changes: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in fields:
            raise ConfigError(
                f"--ecu-param {item}: give NAME=VALUE with NAME a field of "
                "ecu_sim.params.ControllerParams (e.g. antijerk_enabled=false)"
            )
        current = getattr(base, name)
        try:
            if isinstance(current, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(f"{text!r} is not true/false")
                value: Any = text.lower() in ("true", "1")
            else:
                value = type(current)(text)
        except ValueError as err:
            raise ConfigError(f"--ecu-param {item}: {err}") from err
        changes[name] = value
    try:
        return dataclasses.replace(base, **changes)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"--ecu-param: {err}") from err


def _buses(args: argparse.Namespace) -> tuple[Any, Any]:
    """The replay bus and (with --with-ecu) the ECU emulator's, on one channel."""
    if not _virtual_wanted(args):
        return open_bus(args), None
    channel = getattr(args, "channel", None) or f"hil-replay-{uuid.uuid4().hex}-bus"
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    ecu_bus = (
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        if args.with_ecu
        else None
    )
    return bus, ecu_bus


def cmd_replay(args: argparse.Namespace) -> int:
    cfg = _config(args)
    contract = contract_or_fail()
    frames = read_frames(args.log)  # bad log: one line, exit 2, before any frame is sent
    check_mdf_output(args.can_log, "--can-log")
    meta = run_metadata(
        replayed_log=args.log,
        only=" ".join(cfg.only) or "all",
        regenerate_e2e=cfg.regenerate_e2e,
        clock="virtual" if cfg.virtual_clock else "wall",
        ecu_calibration=(
            changed_fields(cfg.ecu_params, _default_params()) if cfg.with_ecu else None
        ),
    )
    log = open_frame_log(args.can_log, metadata=meta) if args.can_log else None
    bus, ecu_bus = _buses(args)
    stop = threading.Event()
    try:
        with stop_on_signals(stop):
            res = replay(
                bus, frames, cfg, contract=contract, frame_log=log, ecu_bus=ecu_bus, stop=stop
            )
    finally:
        if log is not None:
            log.stop()
        bus.shutdown()
        if ecu_bus is not None:
            ecu_bus.shutdown()
    out = res.as_dict()
    out["log"] = args.log
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        _print_text(out)
    return 130 if res.interrupted else 0


def _print_text(s: dict[str, Any]) -> None:
    print(
        f"hil replay {s['log']}: {s['sent_total']} frames sent in {s['passes']} pass(es), "
        f"{s['replayed_s']:.3f} s of log time on the {s['clock']} clock; "
        f"{s['selected_frames']} of {s['log_frames']} frames selected"
        + (f", E2E regenerated {s['e2e_regenerated']}" if s["e2e_regenerated"] else "")
    )
    print(f"  sent: {s['sent']}")
    if s["received"]:
        print(f"  received: {s['received']}")
    t = s.get("timing")
    if t:
        lat = t["lateness_s"]
        print(
            f"  lateness: p50 {lat['p50'] * 1e3:.3f} ms, p99 {lat['p99'] * 1e3:.3f} ms, "
            f"max {lat['max'] * 1e3:.3f} ms at speed {t['speed']}"
        )
    e = s.get("ecu")
    if e:
        print(
            f"  ECU emulator: {e['steps']} steps, sent {e['sent']}, rejected {e['rejected']}, "
            f"final mode {e['final_mode']}"
        )
    if s["interrupted"]:
        print("  interrupted", file=sys.stderr)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help="play a recorded frame log (ASC, BLF, candump .log, MF4) onto a bus",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="frame log: .asc .blf .log (candump) .mf4 .trc")
    p.add_argument(
        "--speed",
        type=float,
        metavar="FACTOR",
        help="log seconds per wall second (1.0 original timing; give `hil ecu` the same)",
    )
    p.add_argument(
        "--only",
        nargs="+",
        metavar="WHAT",
        help="replay only: plant (EMS TCU VCU BMS INV messages), ecu (MCU messages), "
        "message names of the contract or 0x... frame IDs",
    )
    p.add_argument(
        "--regenerate-e2e",
        action="store_true",
        help="fresh alive counters and CRCs (E2E profile 1, contract Data IDs), so a cut or "
        "looped log stays valid; without it frames go out byte for byte",
    )
    p.add_argument("--loop", action="store_true", help="play the log again and again")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of log time")
    p.add_argument(
        "--virtual-clock",
        action="store_true",
        help="no waiting: frames at their log times on the virtual clock (tests, batch; "
        "virtual interface only)",
    )
    p.add_argument(
        "--with-ecu",
        action="store_true",
        help="run the ECU emulator in this process on the same virtual bus and clock, and "
        "report what it accepted, rejected and answered (open-loop regression)",
    )
    p.add_argument(
        "--ecu-param",
        action="append",
        metavar="NAME=VALUE",
        help="with --with-ecu: a calibration value of the emulator (ControllerParams field, "
        "repeatable), e.g. antijerk_enabled=false",
    )
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="log every frame sent and received; format by suffix: .asc .blf .log .mf4",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_bus(p)
    p.set_defaults(func=cmd_replay)
