"""`hil report`: the paper's cases for both powertrains, as one Markdown report with figures.

:func:`write_report` runs the cases of :func:`hil.report.runs.case_set` (two worker
processes by default, on the campaign's runner :func:`hil.run.pool.run_tasks` in its
terminate stop mode) and writes the run files into ``DIR/runs`` (``NAME.json`` summary +
derived quantities, ``NAME.csv`` trace, ``modal-*.json`` mode records, ``report-meta.json``);
:func:`build_report` then writes ``DIR/report.md`` and ``DIR/figures`` from those files
alone. Every table cell is read from them; the test parses the tables back and compares.
The sections live in :mod:`hil.report.modal` and :mod:`hil.report.text`, the figures in
:mod:`hil.report.figures`.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from hil.env.vehicles import vehicle_or_fail
from hil.errors import ConfigError
from hil.io.outputs import FolderLock, write_text_atomic
from hil.report import text as txt
from hil.report.modal import section_modal
from hil.report.runs import QUICK_CYCLE_S, QUICK_STOP_AFTER_100_S, case_set, load_trace, run_cases
from hil.report.text import fmt, md_table

__all__ = [
    "PACKAGES",
    "ReportConfig",
    "ReportInterrupted",
    "build_report",
    "fmt",
    "md_table",
    "write_report",
]

#: distributions whose versions the report states
PACKAGES = ("numpy", "scipy", "python-can", "cantools", "matplotlib", "mhev-hil")
CYCLES = ("artemis-rural", "nedc")


@dataclass(frozen=True)
class ReportConfig:
    """What `hil report` writes where.

    Attributes
    ----------
    out_dir:
        Report directory (``report.md``, ``figures/``, ``runs/``).
    quick:
        Shortened case set (cycles cut to their first 40 s (QUICK_CYCLE_S), 0-100 stopped
        0.5 s after 100 km/h; the up-shift case complete).
    vehicle:
        Vehicle of the simulations and of the "real car" modes (name or TOML path); the
        comparison with Tables 1-2 always uses ``paper-as-printed``.
    workers:
        Worker processes for the runs.
    command:
        The command line that reproduces the report (printed in it).
    """

    out_dir: Path
    quick: bool = False
    vehicle: str = "reference"
    workers: int = 2
    command: str = "hil report"


# --------------------------------------------------------------------------- provenance


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def _git_revision() -> str:
    repo = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
        dirty = subprocess.run(
            ["git", "-C", str(repo), "status", "--porcelain", "-uno"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return rev.strip() + (" with uncommitted changes" if dirty.strip() else "")


def _vehicle_file(name: str) -> str:
    from plant.vehicle import list_vehicles

    if name in list_vehicles():
        return f"plant/data/vehicles/{name}.toml (package data of mhev-hil)"
    return str(Path(name).resolve())


# --------------------------------------------------------------------------- the report


class ReportInterrupted(Exception):
    """The runs were stopped (SIGINT/SIGTERM) before all finished; the finished ones are kept."""

    def __init__(self, runs_dir: Path, done: list[str], total: int) -> None:
        super().__init__(f"{len(done)} of {total} runs finished, kept in {runs_dir}")
        self.runs_dir, self.done, self.total = runs_dir, done, total


def write_report(
    cfg: ReportConfig,
    *,
    log: Callable[[str], None] | None = None,
    stop: threading.Event | None = None,
) -> Path:
    """Run every case, write the run files, then the report; return the path of
    ``report.md``.

    Raises
    ------
    hil.errors.ConfigError
        Unknown vehicle or one the cases cannot drive, an --out that cannot be created
        (before any run starts).
    ReportInterrupted
        ``stop`` was set, or a SIGINT/SIGTERM came while the cases ran (then recorded in
        ``stop``, see :func:`hil.report.runs.run_cases`): the worker processes were ended,
        the finished runs kept.
    """
    from hil.report.modal_table import modal_records

    say = log or (lambda m: print(m, file=sys.stderr))
    out = Path(cfg.out_dir)
    runs = out / "runs"
    try:
        runs.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--out {out}: cannot create {runs}: {err.strerror or err}") from err
    with FolderLock(runs, "--out"):  # one report per folder; stale partial files removed
        vehicle = vehicle_or_fail(cfg.vehicle)
        printed = vehicle_or_fail("paper-as-printed")
        from hil.env.scenarios import get_scenario
        from hil.run.validate import check_run

        for case in case_set(cfg.quick):
            check_run(
                vehicle,
                get_scenario(case.scenario),
                duration_s=case.duration_s,
                vehicle_label=cfg.vehicle,
            )
        started = _dt.datetime.now(_dt.UTC)
        modal = {
            "paper-as-printed": [r.as_dict() for r in modal_records(printed)],
            "vehicle": [r.as_dict() for r in modal_records(vehicle)],
        }
        for key, recs in modal.items():
            write_text_atomic(runs / f"modal-{key}.json", json.dumps(recs, indent=1), "report file")

        cases = case_set(cfg.quick)
        say(
            f"hil report: {len(cases)} runs in {cfg.workers} worker processes "
            f"({'quick' if cfg.quick else 'full'} case set) ..."
        )
        t0 = time.perf_counter()
        done = run_cases(
            cases,
            cfg.vehicle,
            runs,
            workers=cfg.workers,
            stop=stop,
            on_done=lambda name, wall: say(f"  {name}: done in {wall:.1f} s"),
        )
        if len(done) < len(cases):
            raise ReportInterrupted(runs, done, len(cases))
        meta = {
            "date": started.strftime("%Y-%m-%d %H:%M UTC"),
            "command": cfg.command,
            "vehicle": cfg.vehicle,
            "vehicle_file": _vehicle_file(cfg.vehicle),
            "vehicle_source": vehicle.source,
            "versions": _versions(),
            "revision": _git_revision(),
            "quick": cfg.quick,
            "runs_wall_s": time.perf_counter() - t0,
            "workers": cfg.workers,
            "cases": [[c.scenario, c.variant] for c in cases],
            "quick_cycle_s": QUICK_CYCLE_S,
            "quick_stop_s": QUICK_STOP_AFTER_100_S,
        }
        write_text_atomic(runs / "report-meta.json", json.dumps(meta, indent=1), "report file")
        return build_report(out)


def build_report(out_dir: Path) -> Path:
    """Write ``report.md`` and the figures from the run files in ``out_dir/runs`` alone
    (``report-meta.json``, ``modal-*.json``, ``NAME.json``, ``NAME.csv``)."""

    out = Path(out_dir)
    runs, figs = out / "runs", out / "figures"
    figs.mkdir(parents=True, exist_ok=True)

    def read(name: str) -> Any:
        return json.loads((runs / name).read_text(encoding="utf-8"))

    meta = read("report-meta.json")
    vehicle = vehicle_or_fail(meta["vehicle"])
    names = [f"{sc}_{v}" for sc, v in meta["cases"]]
    summ = {n: read(f"{n}.json") for n in names}
    traces = {n: load_trace(runs / f"{n}.csv") for n in names}

    def by(scenario: str) -> tuple[dict[str, Any], dict[str, Any]]:
        mine = [(v, f"{sc}_{v}") for sc, v in meta["cases"] if sc == scenario]
        return {v: summ[n] for v, n in mine}, {v: traces[n] for v, n in mine}

    lines: list[str] = []
    lines += txt.header(meta)
    lines += section_modal(
        read("modal-paper-as-printed.json"), read("modal-vehicle.json"), vehicle, figs
    )
    lines += txt.section_accel(*by("accel-0-100"), figs)
    lines += txt.section_upshifts(*by("upshifts-2-5"), figs)
    lines += txt.section_cycles({c: by(c) for c in CYCLES}, figs, meta["quick"])
    lines += txt.footer(meta, names)
    report = out / "report.md"
    write_text_atomic(report, "\n".join(lines) + "\n", "report")
    return report
