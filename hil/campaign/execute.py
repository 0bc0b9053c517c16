"""One campaign run in a worker: rebuild it from its :class:`RunSpec`, run, judge, record.

:func:`execute_run` is what the executors ship to a worker (process pool or Dask): plain
data in, one JSON-able record out. A run that raises is recorded as ``verdict = "error"``
with the one-line message (and the traceback for a bug), never lost: the batch goes on.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from enum import StrEnum
from pathlib import Path
from typing import Any

from hil.campaign.criteria import WALL_FIELDS, Criterion, evaluate
from hil.campaign.resolve import RunSpec, controller_params
from hil.errors import HilError

__all__ = ["KEEP", "Verdict", "execute_run", "judge", "record_files"]

#: --keep: which runs keep their trace (CSV) and frame log (BLF)
KEEP = ("failing", "all", "none")


class Verdict(StrEnum):
    """A run's verdict (``results.jsonl``'s ``verdict``)."""

    PASS = "pass"
    FAIL = "fail"
    ERROR = "error"


def record_files(runs_dir: Path, key: str) -> dict[str, Path]:
    """Where a run's trace and frame log go (named by run key)."""
    return {"trace": runs_dir / f"{key}.csv", "frames": runs_dir / f"{key}.blf"}


def judge(
    criteria: tuple[Criterion, ...], summary: dict[str, Any]
) -> tuple[str, list[dict[str, Any]]]:
    """Verdict and per-criterion results of one summary."""
    results = [evaluate(c, summary).as_dict() for c in criteria]
    return (Verdict.PASS if all(r["passed"] for r in results) else Verdict.FAIL), results


def _split_wall(summary: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The summary without what depends on the machine, and those fields."""
    wall = {k: summary[k] for k in WALL_FIELDS if k in summary}
    return {k: v for k, v in summary.items() if k not in WALL_FIELDS}, wall


def execute_run(
    spec: RunSpec, criteria: tuple[Criterion, ...], runs_dir: str, keep: str
) -> dict[str, Any]:
    """Run ``spec`` closed-loop on the virtual clock and return its record.

    Files (when ``keep`` is not ``none``): ``runs_dir/KEY.csv`` and ``KEY.blf``, deleted
    again for a passing run under ``keep = failing``.
    """
    from hil.env.vehicles import vehicle_or_fail
    from hil.faults.scenario_file import scenario_with_faults
    from hil.faults.specs import parse_fault_spec
    from hil.restbus.plantnode import PlantNodeConfig
    from hil.run.closed_loop import RunConfig, run_closed_loop

    t0 = time.perf_counter()
    record: dict[str, Any] = {
        "key": spec.key,
        "name": spec.name,
        "index": spec.index,
        "factors": dict(spec.factors),
        "config": spec.config(),
    }
    files = record_files(Path(runs_dir), spec.key) if keep != "none" else {}
    try:
        scenario, file_faults = scenario_with_faults(spec.scenario)
        faults = file_faults + tuple(parse_fault_spec(t) for t in spec.faults)
        if files:
            Path(runs_dir).mkdir(parents=True, exist_ok=True)
        cfg = RunConfig(
            vehicle=vehicle_or_fail(spec.vehicle, dict(spec.vehicle_set)),
            scenario=scenario,
            ecu_params=controller_params(spec.controller_set),
            duration_s=spec.duration_s,
            trace_path=str(files["trace"]) if files else None,
            can_log_path=str(files["frames"]) if files else None,
            faults=faults,
            fault_seed=spec.seed,
            plant=PlantNodeConfig(),  # trace every 10 ms (its default)
        )
        result = run_closed_loop(cfg)
        summary, wall = _split_wall(result.summary)
        verdict, results = judge(criteria, summary)
        # plain strings in the record: it crosses process (and Dask) boundaries as data
        record |= {"verdict": str(verdict), "criteria": results, "summary": summary, "error": None}
    except Exception as err:  # recorded, not raised: one broken run must not stop the night
        wall = {}
        bug = not isinstance(err, HilError)
        message = " ".join(str(err).split()) or type(err).__name__
        record |= {
            "verdict": str(Verdict.ERROR),
            "criteria": [],
            "summary": None,
            "error": f"{type(err).__name__}: {message}" if bug else message,
        }
        if bug:
            record["traceback"] = traceback.format_exc()
    kept = keep == "all" or (keep == "failing" and record["verdict"] != Verdict.PASS)
    for p in files.values():
        if not kept and p.exists():
            p.unlink()
    record["files"] = {k: p.name for k, p in files.items() if kept and p.exists()}
    record["wall"] = wall | {
        "run_s": round(time.perf_counter() - t0, 3),
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    return record
