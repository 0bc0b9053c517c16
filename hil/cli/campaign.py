"""`hil campaign FILE.toml`: run a campaign (sweep + criteria) and write its verdicts."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from hil.campaign.execute import KEEP
from hil.campaign.runner import run_campaign
from hil.campaign.spec import load_campaign
from hil.run.pool import PoolConfig

__all__ = ["cmd_campaign", "register"]


def cmd_campaign(args: argparse.Namespace) -> int:
    """0: every run passed; 1: some failed or ended in an error; 2: bad file; 130: Ctrl-C."""
    pool = PoolConfig(workers=args.workers, dask=args.dask, desc="campaign")
    campaign = load_campaign(args.file)  # every check before any run
    out = Path(args.out or f"campaigns/{campaign.name}")
    if args.plan:
        for s in campaign.runs:
            print(f"{s.name}  {s.key}  {s.label()[len(s.name) + 1 :]}")
        print(f"{len(campaign.runs)} runs, {len(campaign.criteria)} criteria")
        return 0
    command = ["hil", "campaign", args.file, "--out", str(out), "--keep", args.keep]
    outcome = run_campaign(
        campaign, out, pool, resume=args.resume, keep=args.keep, command=shlex.join(command)
    )
    n = len(outcome.runs)
    print(
        f"hil campaign {campaign.name}: {outcome.count('pass')} pass, "
        f"{outcome.count('fail')} fail, {outcome.count('error')} error, "
        f"{outcome.count(None)} not run of {n} -> {outcome.out_dir / 'campaign.md'}, "
        f"junit.xml, results.jsonl"
    )
    sys.stdout.flush()
    if outcome.interrupted:
        print("hil campaign: interrupted; --resume runs the rest", file=sys.stderr)
        return 130
    return 0 if outcome.passed else 1


def register(sub: argparse._SubParsersAction[Any]) -> None:
    p = sub.add_parser(
        "campaign",
        help="run a campaign file: a sweep of closed-loop runs judged by criteria",
        description="Runs every case of a campaign file (a grid or seeded random samples "
        "over vehicle fields, controller calibration, scenarios, faults and seeds) on the "
        "virtual clock, appends each result to DIR/results.jsonl as it finishes, and writes "
        "DIR/campaign.md, DIR/figures/*.png and DIR/junit.xml. Exit code 0 when every run "
        "passes, 1 when one fails, 2 for a bad campaign file (before any run), 130 on Ctrl-C.",
    )
    p.add_argument("file", metavar="FILE.toml", help="the campaign file")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="parallel workers (default: the usable cores; 1: in this process)",
    )
    p.add_argument(
        "--dask",
        metavar="local|ADDRESS",
        default=None,
        help="run on Dask: 'local' starts a LocalCluster of N workers, tcp://HOST:PORT "
        "submits to that scheduler (needs mhev-hil[dask])",
    )
    p.add_argument(
        "--out", metavar="DIR", default=None, help="output directory (default: campaigns/NAME)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue DIR: run only the planned runs without a result (or with an error)",
    )
    p.add_argument(
        "--keep",
        choices=KEEP,
        default="failing",
        help="which runs keep their trace (CSV) and frame log (BLF) in DIR/runs (default: failing)",
    )
    p.add_argument("--plan", action="store_true", help="print the runs and their keys; run nothing")
    p.set_defaults(func=cmd_campaign)
