"""What several subcommands share: argument groups, the bus, one-line errors, the summary text."""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

import can
import can.cli

import dbc
from dbc.mapped.check import load_mapping
from dbc.mapped.codec import ResolvedMapping
from hil.bus.config import check_bus_config, resolve_bus_config
from hil.errors import BusError, ConfigError
from hil.restbus.inverter import WatchdogParams

__all__ = [
    "BUS_HELP",
    "add_bus",
    "add_vehicle",
    "check_positive",
    "contract_or_fail",
    "describe_bus",
    "mapping_or_fail",
    "open_bus",
    "print_summary",
    "watchdog_or_fail",
]

BUS_HELP = """\
Bus arguments are python-can's own (-i/--interface, -c/--channel, -b/--bitrate,
--bus-kwargs KEY=VALUE ...). Without them python-can reads its configuration file
(~/.canrc, can.ini) and the CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE environment variables.
Examples: -i socketcan -c vcan0 | -i pcan -c PCAN_USBBUS1 -b 500000 | -i virtual -c bench."""


def add_vehicle(p: argparse.ArgumentParser, default: str = "reference") -> None:
    p.add_argument(
        "--vehicle",
        default=default,
        metavar="NAME|PATH",
        help=f"built-in vehicle (reference, paper-as-printed) or a TOML vehicle file "
        f"(default: {default})",
    )


def add_bus(p: argparse.ArgumentParser) -> None:
    can.cli.add_bus_arguments(p)


def open_bus(args: argparse.Namespace) -> can.BusABC:
    """The bus from python-can's flags/config, or a clear one-line error.

    A real adapter (not virtual, not SocketCAN) needs an explicit bit rate; that is checked
    before anything is opened (:func:`hil.bus.config.check_bus_config`).
    """
    check_bus_config(resolve_bus_config(args))
    try:
        bus = can.cli.create_bus_from_namespace(args)
    except (
        can.CanError,
        OSError,
        ValueError,
        ImportError,
        NotImplementedError,
        argparse.ArgumentError,
    ) as err:
        chan = getattr(args, "channel", None)
        iface = getattr(args, "interface", None)
        cause = (
            err.__cause__ if isinstance(err, argparse.ArgumentError) and err.__cause__ else err
        )  # python-can wraps the interface's own error in an ArgumentError
        why = " ".join(str(cause).split()) or type(cause).__name__
        raise BusError(f"cannot open bus (interface={iface}, channel={chan}): {why}") from err
    return bus


def describe_bus(bus: Any) -> str:
    info = getattr(bus, "channel_info", "?")
    return f"{type(bus).__name__} ({info})"


def check_positive(args: argparse.Namespace, *names: str) -> None:
    """Numeric options that must be > 0 (None: not given), as one-line config errors."""
    for name in names:
        value = getattr(args, name, None)
        if value is not None and not value > 0:  # also catches nan
            raise ConfigError(f"--{name} {value:g}: must be > 0")


def contract_or_fail() -> dbc.Contract:
    try:
        return dbc.load_contract()
    except dbc.ContractError as err:
        raise ConfigError(f"contract: {err}") from err


def mapping_or_fail(path: str | None, dbc_path: str | None) -> ResolvedMapping | None:
    """The resolved mapping of ``--map`` (None without one), or a one-line ConfigError."""
    if path is None:
        if dbc_path is not None:
            raise ConfigError("--dbc needs --map (the mapping binds the bench to that DBC)")
        return None
    try:
        return load_mapping(path, dbc_path)
    except dbc.ContractError as err:
        raise ConfigError(f"mapping: {err}") from err


def watchdog_or_fail(args: argparse.Namespace) -> WatchdogParams:
    """The inverter watchdog with ``--torque-limit`` / ``--torque-rate`` applied."""
    changes = {
        k: v
        for k, v in (("torque_limit_nm", args.torque_limit), ("rate_limit_nm_s", args.torque_rate))
        if v is not None
    }
    try:
        return dataclasses.replace(WatchdogParams(), **changes)
    except ValueError as err:
        raise ConfigError(f"--torque-limit/--torque-rate: {err}") from err


def print_summary(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=1))
        return
    keys = (
        "scenario",
        "vehicle",
        "motor",
        "clock",
        "duration_s",
        "wall_time_s",
        "distance_km",
        "fuel_l_per_100km",
        "co2_g_per_km",
        "fuel_soc_corrected_l_per_100km",
        "soc_start_pct",
        "soc_end_pct",
        "time_0_100_s",
        "speed_error_max_kmh",
        "upshifts",
        "interrupted",
    )
    for k in keys:
        if summary.get(k) is not None:
            print(f"{k:>22}: {summary[k]}")
    for s in summary.get("shifts", []):
        print(
            f"  shift {s['from_gear']}->{s['to_gear']} at {s['start_s']:.2f}-{s['end_s']:.2f} s:"
            f" hole depth {s['hole_depth_nm']:.0f} Nm, area {s['hole_area_nms']:.1f} Nms,"
            f" fill {s['fill_ratio'] if s['fill_ratio'] is not None else float('nan'):.2f},"
            f" peak jerk {s['peak_jerk_m_s3']:.1f} m/s^3"
        )
    fr = summary["frames"]
    print(
        f"  frames: plant sent {sum(fr['plant_sent'].values())}, received "
        f"{sum(fr['plant_received'].values())}, rejected {fr['plant_rejected'] or 0}; "
        f"ecu sent {sum(fr['ecu_sent'].values())}, rejected {fr['ecu_rejected'] or 0}"
    )
    for name, r in (summary.get("realtime") or {}).items():
        print(f"  real-time {name}: {'used' if r['used'] else 'not used'} ({r['detail']})")
    bs = summary.get("bench_safety")
    if bs:
        print(
            f"  bench safety: torque limit {bs['torque_limit_nm']:g} Nm "
            f"({bs['implausible_commands']} implausible commands clamped), rate limit "
            f"{bs['rate_limit_nm_s']:g} Nm/s, {bs['refused_frames']} frame(s) refused"
        )
    t = summary.get("timing")
    if t:
        lat = t["tick_lateness_s"]
        print(
            f"  tick lateness: p50 {lat['p50'] * 1e3:.3f} ms, p99 {lat['p99'] * 1e3:.3f} ms, "
            f"max {lat['max'] * 1e3:.3f} ms, missed {lat['missed']} of {lat['n']} "
            f"(> {lat['missed_limit_s'] * 1e3:.1f} ms) at speed {t['speed']}"
        )
