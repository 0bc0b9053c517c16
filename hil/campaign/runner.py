"""A campaign end to end: plan -> missing runs -> executor -> results.jsonl -> outputs.

The directory holds ``plan.json`` (every planned run with its key and configuration),
``results.jsonl`` (one record per finished run, appended as it finishes), ``runs/`` (traces
and frame logs kept per ``--keep``), ``campaign.md``, ``figures/`` and ``junit.xml``.
``--resume`` runs only the planned keys without a record (or whose record is an error);
without it an existing ``results.jsonl`` is refused, so nothing is overwritten by accident.
The outputs are written whatever ends the session (all done, Ctrl-C), from the records.
"""

from __future__ import annotations

import datetime as _dt
import json
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil import __version__
from hil.campaign.execute import KEEP, Verdict, execute_run
from hil.campaign.outputs import Judged, write_outputs
from hil.campaign.resolve import dbc_sha
from hil.campaign.results import ResultsFile
from hil.campaign.spec import Campaign
from hil.errors import ConfigError
from hil.run.pool import BatchInterrupted, PoolConfig, executor_name, run_tasks

__all__ = ["CampaignOutcome", "pending_runs", "run_campaign"]


@dataclass(frozen=True)
class CampaignOutcome:
    """What a session did: the judged runs, how many ran now, whether Ctrl-C stopped it."""

    runs: list[Judged]
    ran: int
    interrupted: bool
    out_dir: Path

    @property
    def passed(self) -> bool:
        return all(r.verdict == Verdict.PASS for r in self.runs)

    def count(self, verdict: str | None) -> int:
        return sum(r.verdict == verdict for r in self.runs)


def pending_runs(campaign: Campaign, records: dict[str, dict[str, Any]]) -> list[Any]:
    """The planned runs without a finished record (errors count as not finished)."""
    return [
        s
        for s in campaign.runs
        if s.key not in records or records[s.key].get("verdict") == Verdict.ERROR
    ]


def run_campaign(
    campaign: Campaign,
    out_dir: Path,
    pool: PoolConfig,
    *,
    resume: bool = False,
    keep: str = "failing",
    command: str = "hil campaign",
    log: Callable[[str], None] | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignOutcome:
    """Run what is missing of ``campaign`` into ``out_dir`` and write the outputs.

    ``on_record`` sees each record after it is on disk (tests use it to interrupt).

    Raises
    ------
    ConfigError
        ``results.jsonl`` exists without ``resume``, or ``keep`` is unknown.
    """
    say = log or (lambda m: print(m, file=sys.stderr))
    if keep not in KEEP:
        raise ConfigError(f"--keep {keep!r}: use one of {', '.join(KEEP)}")
    out = Path(out_dir)
    results = ResultsFile(out / "results.jsonl")
    if results.exists() and not resume:
        raise ConfigError(
            f"{results.path} exists: add --resume to run only what is missing, "
            "or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    records = results.load()
    todo = pending_runs(campaign, records)
    _write_plan(campaign, out / "plan.json")
    say(
        f"hil campaign {campaign.name}: {len(campaign.runs)} runs planned, "
        f"{len(campaign.runs) - len(todo)} already in {results.path.name}, {len(todo)} to run "
        f"({executor_name(pool)}) -> {out}"
    )
    runs_dir = str(out / "runs")
    t0 = time.perf_counter()
    ran = 0

    def on_result(i: int, rec: dict[str, Any]) -> None:
        nonlocal ran
        results.append(rec)
        records[rec["key"]] = rec
        ran += 1
        if rec["verdict"] == Verdict.ERROR:
            say(f"  {rec['name']} ({rec['key']}): error: {rec['error']}")
        if on_record is not None:
            on_record(rec)

    interrupted = False
    try:
        run_tasks(
            execute_run,
            [(s, campaign.criteria, runs_dir, keep) for s in todo],
            pool,
            on_result=on_result,
        )
    except BatchInterrupted:
        interrupted = True
    except BaseException:  # a dead worker, a lost scheduler: still report what finished
        _finish(campaign, records, out, pool, command, ran, time.perf_counter() - t0)
        raise
    judged = _finish(campaign, records, out, pool, command, ran, time.perf_counter() - t0)
    return CampaignOutcome(judged, ran, interrupted, out)


def _finish(
    campaign: Campaign,
    records: dict[str, dict[str, Any]],
    out: Path,
    pool: PoolConfig,
    command: str,
    ran: int,
    wall_s: float,
) -> list[Judged]:
    """Write campaign.md, figures and junit.xml from the records so far."""
    now = _dt.datetime.now(_dt.UTC)
    meta = {
        "command": command,
        "date": now.strftime("%Y-%m-%d %H:%M UTC"),
        "timestamp": now.strftime("%Y-%m-%dT%H:%M:%S"),
        "hostname": socket.gethostname(),
        "version": __version__,
        "dbc_sha": dbc_sha(),
        "executor": executor_name(pool),
        "ran": ran,
        "wall_s": wall_s,
        "figures_note": "No figures: matplotlib is not installed (pip install 'mhev-hil[report]').",
    }
    return write_outputs(campaign, records, out, meta)


def _write_plan(campaign: Campaign, path: Path) -> None:
    plan = {
        "campaign": campaign.name,
        "file": campaign.file,
        "file_sha": campaign.file_sha,
        "design": campaign.design,
        "factors": [
            {"name": f.name, "path": f.path, "values": list(f.values), "range": f.range}
            for f in campaign.factors
        ],
        "criteria": [c.text() for c in campaign.criteria],
        "runs": [
            {"name": s.name, "key": s.key, "factors": dict(s.factors), "config": s.config()}
            for s in campaign.runs
        ],
    }
    path.write_text(json.dumps(plan, indent=1) + "\n", encoding="utf-8")
