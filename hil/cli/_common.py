"""What several subcommands share: argument groups, the bus, one-line errors, the summary text."""

from __future__ import annotations

import argparse
import dataclasses
import json
import tomllib
from typing import Any

import can
import can.cli

import dbc
from dbc.mapped.check import load_mapping
from dbc.mapped.codec import ResolvedMapping
from hil.bus.config import check_bus_config, resolve_bus_config
from hil.env.inputs import check_text_file, printable
from hil.errors import BusError, ConfigError
from hil.restbus.inverter import WatchdogParams

__all__ = [
    "BUS_HELP",
    "EXIT_CODES",
    "EXIT_CONFIG",
    "EXIT_OUTPUT",
    "EXIT_PIPE",
    "add_bus",
    "add_vehicle",
    "check_positive",
    "contract_or_fail",
    "describe_bus",
    "mapping_or_fail",
    "open_bus",
    "print_summary",
    "stop_exit_code",
    "vehicle_overrides",
    "watchdog_or_fail",
]

EXIT_OK = 0
EXIT_BUG = 1
EXIT_CONFIG = 2
EXIT_OUTPUT = 3
EXIT_PIPE = 141  # 128 + SIGPIPE, as a shell reports a writer killed by a closed pipe

#: every exit code of ``hil`` (the README's table is checked against this)
EXIT_CODES: dict[int, str] = {
    EXIT_OK: "done: the run ended (scenario end or --duration), the command succeeded",
    EXIT_BUG: "check-dbc: the file has errors (the report lists them); any other command: "
    "an internal error (a bug: the traceback is printed; please report it)",
    EXIT_CONFIG: "bad configuration or input, refused in one line before any frame is sent; "
    "also a bus that fails, a strict-mode deadline miss, check-dbc finding errors",
    EXIT_OUTPUT: "an output file could not be written (disk full, I/O error); the line names "
    "what was kept where (the summary is still printed)",
    130: "stopped by SIGINT (Ctrl-C); outputs complete up to the stop, summary printed",
    143: "stopped by SIGTERM; outputs complete up to the stop, summary printed",
    EXIT_PIPE: "stdout closed by its reader (hil ... | head)",
}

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
    p.add_argument(
        "--vehicle-set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="replace one vehicle-file value (a TOML value, checked like the file's own), "
        "e.g. accessories.load_w=350 (repeatable)",
    )


def vehicle_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``--vehicle-set`` as ``{section.key: value}`` (values parsed as TOML values)."""
    out: dict[str, Any] = {}
    for item in getattr(args, "vehicle_set", None) or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or "." not in key or not text.strip():
            raise ConfigError(f"--vehicle-set {item!r}: expected SECTION.KEY=VALUE")
        try:
            out[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ConfigError(
                f"--vehicle-set {item!r}: {text.strip()!r} is not a TOML value "
                "(numbers as 350 or 0.9, text in quotes)"
            ) from None
    return out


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


def stop_exit_code(signum: int | None) -> int:
    """Exit code of a run stopped by ``signum`` (SIGINT 130, SIGTERM 143, else 130)."""
    import signal

    return 128 + int(signum) if signum in (signal.SIGINT, signal.SIGTERM) else 130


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
    check_text_file(path, "mapping")
    if dbc_path is not None:
        check_text_file(dbc_path, "DBC", "cp1252")
    try:
        return load_mapping(path, dbc_path)
    except dbc.ContractError as err:
        raise ConfigError(f"mapping: {printable(str(err), 300)}") from err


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


def _counts(counts: Any) -> str:
    """``0`` or ``101 (crc_mismatch 100, counter_jump 1)`` for a reject-reason count dict."""
    if not counts:
        return "0"
    if not isinstance(counts, dict):
        return str(counts)
    total = sum(counts.values())
    return f"{total} (" + ", ".join(f"{k} {v}" for k, v in counts.items()) + ")"


def _shift_line(s: dict[str, Any]) -> str:
    """One gear change: a shift between two gears, or an engagement from/to neutral."""
    a, b = s["from_gear"], s["to_gear"]
    when = f"at {s['start_s']:.2f}-{s['end_s']:.2f} s"
    if a == 0 or b == 0:  # no torque to hold up: no hole, no fill to report
        what = "engaged" if a == 0 else "disengaged to neutral"
        return f"  gear {b if a == 0 else a} {what} {when}"
    fill = s.get("fill_ratio")
    return (
        f"  shift {a}->{b} {when}: hole depth {s['hole_depth_nm']:.0f} Nm, "
        f"area {s['hole_area_nms']:.1f} Nms, "
        + (f"fill {fill:.2f}, " if fill is not None else "fill n/a (no hole), ")
        + f"peak jerk {s['peak_jerk_m_s3']:.1f} m/s^3"
    )


def _fault_line(f: dict[str, Any]) -> str:
    """One injected fault: spec, outcome, who noticed when."""
    parts = [f"  fault {f.get('spec')}: {f.get('outcome')}"]
    if f.get("detected_at_s") is not None:
        parts.append(f"detected at {f['detected_at_s']:g} s by {f.get('detected_by') or '?'}")
    if f.get("ecu_fault"):
        parts.append(f"ECU fault {f['ecu_fault']}")
    if f.get("recovered_at_s") is not None:
        parts.append(f"recovered at {f['recovered_at_s']:g} s")
    parts.append(f"{f.get('frames_affected', 0)} frame(s) affected")
    return parts[0] + (" (" + "; ".join(parts[1:]) + ")" if parts[1:] else "")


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
        print(_shift_line(s))
    fr = summary["frames"]
    print(
        f"  frames: plant sent {sum(fr['plant_sent'].values())}, received "
        f"{sum(fr['plant_received'].values())}, rejected {_counts(fr['plant_rejected'])}; "
        f"ecu sent {sum(fr['ecu_sent'].values())}, rejected {_counts(fr['ecu_rejected'])}"
    )
    trips = summary.get("watchdog_trips_s") or []
    if trips:
        shown = ", ".join(f"{t:g}" for t in trips[:8]) + (" ..." if len(trips) > 8 else "")
        print(f"  inverter watchdog tripped {len(trips)} time(s), at {shown} s")
    for f in summary.get("faults") or []:
        print(_fault_line(f))
    for name, r in (summary.get("realtime") or {}).items():
        print(f"  real-time {name}: {'used' if r['used'] else 'not used'} ({r['detail']})")
    bs = summary.get("bench_safety")
    if bs:
        print(
            f"  bench safety: torque limit {bs['torque_limit_nm']:g} Nm "
            f"({bs['implausible_commands']} implausible commands clamped), rate limit "
            f"{bs['rate_limit_nm_s']:g} Nm/s, {bs['refused_frames']} frame(s) refused"
        )
    live = summary.get("live") or {}
    if live.get("telemetry"):
        tl = live["telemetry"]
        print(
            f"  telemetry: {tl['sent']} snapshots sent, {tl['dropped']} dropped (socket full), "
            f"{tl['errors']} failed"
        )
    if live.get("control"):
        c = live["control"]
        print(
            f"  control: {c['accepted']} commands accepted, {c['refused']} refused, "
            f"{c['malformed']} malformed, {c['foreign']} from foreign peers, "
            f"{c['rate_limited']} over the rate limit; stopped by {live['stopped_by']}"
        )
    t = summary.get("timing")
    if t:
        lat = t["tick_lateness_s"]
        print(
            f"  tick lateness: p50 {lat['p50'] * 1e3:.3f} ms, p99 {lat['p99'] * 1e3:.3f} ms, "
            f"max {lat['max'] * 1e3:.3f} ms, missed {lat['missed']} of {lat['n']} "
            f"(> {lat['missed_limit_s'] * 1e3:.1f} ms) at speed {t['speed']}"
        )
