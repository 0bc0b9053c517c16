"""`hil faults`: the fault kinds and targets; the ``--fault`` options of simulate and bench.

``register(sub)`` adds the subcommand ;
:func:`add_fault_arguments` and :func:`scenario_and_faults` are what ``simulate`` / ``bench``
use to take faults from the command line and from ``[[fault]]`` tables in a scenario file.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from hil.cli._common import contract_or_fail
from hil.faults.scenario_file import scenario_with_faults
from hil.faults.specs import (
    DEFAULT_TARGET,
    KINDS,
    parse_fault_specs,
    targets,
)

__all__ = ["add_fault_arguments", "cmd_faults", "register", "scenario_and_faults"]

SPEC_HELP = "KIND[:TARGET]@START_S[-END_S][,KEY=VALUE...]"


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--fault",
        action="append",
        metavar="SPEC",
        default=None,
        help=f"inject a fault, {SPEC_HELP} (repeatable; `hil faults` lists kinds "
        "and targets), e.g. crc:MCU_TorqueCmd@2-2.5, silent:plant@5-6",
    )
    p.add_argument(
        "--fault-seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the faults' random choices (default 0)",
    )


def scenario_and_faults(args: argparse.Namespace) -> tuple[Any, tuple[Any, ...]]:
    """The scenario named by ``args.scenario`` and the faults to inject: the scenario file's
    ``[[fault]]`` tables, then each ``--fault``. Raises :class:`ConfigError` (one line)."""
    contract = contract_or_fail()
    scenario, file_faults = scenario_with_faults(args.scenario, contract)
    return scenario, file_faults + parse_fault_specs(getattr(args, "fault", None), contract)


def cmd_faults(args: argparse.Namespace) -> int:
    tg = targets(contract_or_fail())
    if args.json:
        print(
            json.dumps(
                {
                    "kinds": {
                        k.name: {
                            "summary": k.summary,
                            "expected": k.mechanism.value,
                            "targets": k.targets,
                            "params": {n: p.default for n, p in k.params.items()},
                        }
                        for k in KINDS.values()
                    },
                    "targets": tg,
                    "default_target": DEFAULT_TARGET,
                },
                indent=1,
            )
        )
        return 0
    print(f"fault kinds (--fault {SPEC_HELP}; TARGET defaults to {DEFAULT_TARGET}):")
    for k in KINDS.values():
        params = ",".join(
            f"{n}={'-' if p.default is None else f'{p.default:g}'}" for n, p in k.params.items()
        )
        where = {"frame": "side|message", "signal": "side|message[.signal]", "side": "side"}[
            k.targets
        ]
        print(
            f"  {k.name:<15} {k.summary}{f' [{params}]' if params else ''} "
            f"(targets: {where}; expected: {k.mechanism.value})"
        )
    print("targets:")
    for name, text in tg.items():
        print(f"  {name:<15} {text}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("faults", help="list the fault kinds and targets of --fault")
    p.add_argument("--json", action="store_true", help="print them as JSON")
    p.set_defaults(func=cmd_faults)
