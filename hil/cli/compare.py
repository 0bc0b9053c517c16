"""`hil compare A B`: two traces, or the controller outputs of two frame logs, signal by signal.

Exit status 0 if every signal is within its tolerance, 1 if one is beyond, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math

from hil.errors import ConfigError
from hil.report.compare import Comparison, compare, load_series, plot_worst

__all__ = ["cmd_compare", "register"]


def _tolerances(items: list[str] | None) -> tuple[float, dict[str, float]]:
    """``--tolerance 0.5`` (all signals) and ``--tolerance NAME=0.5`` (one)."""
    default, per = 0.0, {}
    for item in items or []:
        name, sep, value = item.rpartition("=")
        try:
            tol = float(value)
        except ValueError as err:
            raise ConfigError(f"--tolerance {item}: not a number (VALUE or SIGNAL=VALUE)") from err
        if not tol >= 0 or math.isinf(tol):
            raise ConfigError(f"--tolerance {item}: must be a finite number >= 0")
        if sep:
            per[name] = tol
        else:
            default = tol
    return default, per


def _print_text(c: Comparison, top: int) -> None:
    print(
        f"hil compare: {len(c.diffs)} signals of two {c.kind} over "
        f"{c.overlap_s[0]:.3f}..{c.overlap_s[1]:.3f} s; {len(c.beyond)} beyond tolerance"
    )
    print(f"  A {c.a}\n  B {c.b}")
    w = max(len(d.signal) for d in c.diffs)
    print(f"  {'signal':<{w}}  {'max |A-B|':>11}  {'at [s]':>9}  {'A':>11}  {'B':>11}  tolerance")
    for d in c.diffs[:top]:
        unit = f" {d.unit}" if d.unit else ""
        flag = "  BEYOND" if d.beyond else ""
        print(
            f"  {d.signal:<{w}}  {d.max_abs_diff:>11.5g}  {d.at_s:>9.3f}  {d.a:>11.5g}  "
            f"{d.b:>11.5g}  {d.tolerance:g}{unit}{flag}"
        )
    if len(c.diffs) > top:
        print(f"  ... {len(c.diffs) - top} more (--top N)")
    for side, names in (("A", c.only_in_a), ("B", c.only_in_b)):
        if names:
            print(f"  only in {side}: {', '.join(names)}")


def cmd_compare(args: argparse.Namespace) -> int:
    default, per = _tolerances(args.tolerance)
    if args.top is not None and args.top < 1:
        raise ConfigError(f"--top {args.top}: must be >= 1")
    only = tuple(args.only or ("ecu",))
    a = load_series(args.a, only=only)
    b = load_series(args.b, only=only)
    c = compare(a, b, tolerance=default, per_signal=per, signals=args.signals)
    if args.figure and c.worst is not None:
        plot_worst(a, b, c.worst, args.figure)
    if args.json:
        out = c.as_dict()
        out["figure"] = args.figure
        print(json.dumps(out, indent=1))
    else:
        _print_text(c, args.top or 10)
        if args.figure:
            print(f"  figure of {c.worst.signal if c.worst else '-'}: {args.figure}")
    return 1 if c.beyond else 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "compare",
        help="compare two traces or the controller outputs of two frame logs, signal by signal",
        description="Two traces (--trace CSV or MF4: every column) or two frame logs (ASC, "
        "BLF, candump, MF4: the messages of --only decoded with the contract, default the "
        "controller's), signal by signal at A's sample times (B by zero-order hold). Prints "
        "the largest differences with their times; exit 1 if one is beyond its tolerance.",
    )
    p.add_argument("a", metavar="A", help="reference: trace (.csv .mf4) or frame log")
    p.add_argument("b", metavar="B", help="the run to check, of the same kind")
    p.add_argument(
        "--tolerance",
        action="append",
        metavar="[SIGNAL=]VALUE",
        help="absolute tolerance, for all signals or one (repeatable; default 0: any "
        "difference counts)",
    )
    p.add_argument("--signals", nargs="+", metavar="NAME", help="compare only these signals")
    p.add_argument(
        "--only",
        nargs="+",
        metavar="WHAT",
        help="frame logs: messages to decode: ecu (default), plant, message names, 0x... IDs",
    )
    p.add_argument("--top", type=int, metavar="N", help="print the N largest (default 10)")
    p.add_argument("--figure", metavar="FILE.png", help="figure of the worst signal")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(func=cmd_compare)
