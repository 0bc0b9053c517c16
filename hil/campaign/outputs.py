"""What a campaign leaves in its directory besides ``results.jsonl``.

* ``campaign.md``: pass rate, the criteria, the worst case of each criterion, every failing
  run with its reason, a table per factor, the figures;
* ``figures/*.png``: each numeric criterion's deciding value against each factor (passing
  runs as dots, failing as crosses, the bound as a line) and the pass rate per factor level
  (matplotlib, the ``report`` extra; without it campaign.md says so);
* ``junit.xml``: one test case per run (failure: the failed criteria; error: the run's
  error; skipped: not run), in the JUnit XML that CI systems read (pytest's xunit2 layout).

Everything is computed from the run records alone; the verdicts are judged again with the
file's criteria, so criteria edited after a campaign apply on ``--resume`` without re-runs.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.campaign.execute import Verdict, judge
from hil.campaign.resolve import RunSpec
from hil.campaign.spec import Campaign

__all__ = ["Judged", "judged_runs", "write_junit", "write_markdown", "write_outputs"]

DASH = "–"
MAX_LISTED = 500  # runs listed one by one in campaign.md (all of them are in results.jsonl)


@dataclass(frozen=True)
class Judged:
    """One planned run and how it ended (``record`` None: not run yet)."""

    spec: RunSpec
    record: dict[str, Any] | None
    verdict: str | None
    criteria: list[dict[str, Any]] = field(default_factory=list)

    @property
    def reasons(self) -> list[str]:
        if self.verdict == Verdict.ERROR and self.record is not None:
            return [f"error: {self.record.get('error')}"]
        return [f"{c['name']}: {c['reason']}" for c in self.criteria if not c["passed"]]


def judged_runs(campaign: Campaign, records: dict[str, dict[str, Any]]) -> list[Judged]:
    """Every planned run with its record and its verdict under the campaign's criteria."""
    out = []
    for spec in campaign.runs:
        rec = records.get(spec.key)
        if rec is None:
            out.append(Judged(spec, None, None))
        elif rec.get("verdict") == Verdict.ERROR or rec.get("summary") is None:
            out.append(Judged(spec, rec, Verdict.ERROR))
        else:
            verdict, crit = judge(campaign.criteria, rec["summary"])
            out.append(Judged(spec, rec, verdict, crit))
    return out


def write_outputs(
    campaign: Campaign, records: dict[str, dict[str, Any]], out: Path, meta: dict[str, Any]
) -> list[Judged]:
    """campaign.md, figures/ and junit.xml in ``out``; returns the judged runs."""
    runs = judged_runs(campaign, records)
    figures = write_figures(campaign, runs, out / "figures")
    write_markdown(campaign, runs, out / "campaign.md", meta, figures)
    write_junit(campaign, runs, out / "junit.xml", meta)
    return runs


# --------------------------------------------------------------------------- text helpers


def _fmt(v: Any) -> str:
    if v is None:
        return DASH
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v).replace("|", "\\|")


def _table(tid: str, header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table preceded by ``<!-- table: tid -->`` (so tests and tools find it)."""
    out = [
        f"<!-- table: {tid} -->",
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    return out + ["| " + " | ".join(r) + " |" for r in rows] + [""]


def _levels(spec: RunSpec) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in spec.factors) or "base"


def _crit(run: Judged, name: str) -> dict[str, Any] | None:
    return next((c for c in run.criteria if c["name"] == name), None)


def _badness(c: dict[str, Any]) -> float:
    """Sort key: smaller is worse (failed, then the smallest margin)."""
    m = c.get("margin")
    if m is None:
        return 0.0 if c["passed"] else -math.inf
    return float(m)


def worst_cases(campaign: Campaign, runs: list[Judged]) -> dict[str, tuple[Judged, dict[str, Any]]]:
    """Per criterion, the run closest to (or furthest beyond) its bound."""
    out = {}
    for c in campaign.criteria:
        scored = [(r, x) for r in runs if (x := _crit(r, c.name)) is not None]
        if scored:
            out[c.name] = min(scored, key=lambda rx: (_badness(rx[1]), rx[0].spec.index))
    return out


def _bins(values: list[Any]) -> Callable[[Any], str] | None:
    """For a factor with many numeric levels, a function naming its bin (6 equal widths)."""
    nums = sorted({v for v in values if isinstance(v, int | float) and not isinstance(v, bool)})
    if len(nums) <= 8 or len(nums) < len(set(map(json.dumps, values))):
        return None
    lo, hi = nums[0], nums[-1]
    width = (hi - lo) / 6 or 1.0

    def name(v: Any) -> str:
        k = min(int((v - lo) / width), 5)
        return f"{lo + k * width:.4g}..{lo + (k + 1) * width:.4g}"

    return name


# --------------------------------------------------------------------------- campaign.md


def write_markdown(
    campaign: Campaign, runs: list[Judged], path: Path, meta: dict[str, Any], figures: list[Path]
) -> None:
    done = [r for r in runs if r.verdict is not None]
    n = {v: sum(r.verdict == v for r in runs) for v in (Verdict.PASS, Verdict.FAIL, Verdict.ERROR)}
    rate = f"{100.0 * n[Verdict.PASS] / len(done):.1f} %" if done else DASH
    lines = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        lines += [campaign.description, ""]
    lines += [
        f"- file: `{campaign.file}` (sha256 {campaign.file_sha[:12]})",
        f"- command: `{meta.get('command', 'hil campaign')}`",
        f"- written: {meta.get('date', '')}; mhev-hil {meta.get('version', '')}, "
        f"DBC sha256 {meta.get('dbc_sha', '')[:12]}",
        f"- executor: {meta.get('executor', '')}; this session ran {meta.get('ran', 0)} runs "
        f"in {meta.get('wall_s', 0.0):.1f} s wall",
        f"- design: {campaign.design}, {len(campaign.factors)} factors, "
        f"{len(campaign.runs)} runs"
        + (
            f" ({campaign.dropped_duplicates} duplicate samples dropped)"
            if campaign.dropped_duplicates
            else ""
        ),
        "",
        "## Verdict",
        "",
    ]
    missing = len(runs) - len(done)
    if missing:
        lines += [
            f"**Incomplete: {missing} of {len(runs)} runs not run yet** "
            "(`hil campaign FILE --resume` runs them).",
            "",
        ]
    lines += _table(
        "verdict",
        ["runs", "finished", "pass", "fail", "error", "pass rate"],
        [
            [
                str(len(runs)),
                str(len(done)),
                str(n[Verdict.PASS]),
                str(n[Verdict.FAIL]),
                str(n[Verdict.ERROR]),
                rate,
            ]
        ],
    )
    lines += ["## Criteria", ""]
    rows = []
    for c in campaign.criteria:
        res = [x for r in runs if (x := _crit(r, c.name)) is not None]
        rows.append(
            [
                c.name,
                f"`{c.text()}`",
                str(sum(x["passed"] for x in res)),
                str(sum(not x["passed"] for x in res)),
            ]
        )
    lines += _table("criteria", ["criterion", "condition", "pass", "fail"], rows)
    lines += ["## Worst case per criterion", ""]
    worst = worst_cases(campaign, runs)
    lines += _table(
        "worst",
        ["criterion", "run", "key", "factors", "value", "at", "margin", "verdict"],
        [
            [
                name,
                r.spec.name,
                f"`{r.spec.key}`",
                _levels(r.spec),
                _fmt(x["value"]),
                _fmt(x["at"]),
                _fmt(x["margin"]),
                "pass" if x["passed"] else "FAIL",
            ]
            for name, (r, x) in worst.items()
        ],
    )
    failing = [r for r in runs if r.verdict in (Verdict.FAIL, Verdict.ERROR)]
    lines += [f"## Failing runs ({len(failing)})", ""]
    lines += _table(
        "failing",
        ["run", "key", "factors", "reason"],
        [
            [r.spec.name, f"`{r.spec.key}`", _levels(r.spec), "; ".join(r.reasons)]
            for r in failing[:MAX_LISTED]
        ],
    )
    lines += _factor_tables(campaign, runs)
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{p.stem}](figures/{p.name})" for p in figures] + [""]
    elif meta.get("figures_note"):
        lines += ["## Figures", "", meta["figures_note"], ""]
    lines += [f"## Runs ({len(runs)})", ""]
    lines += _table(
        "runs",
        ["run", "key", *[f.name for f in campaign.factors], "verdict"],
        [
            [
                r.spec.name,
                f"`{r.spec.key}`",
                *[_fmt(v) for _, v in r.spec.factors],
                r.verdict or "not run",
            ]
            for r in runs[:MAX_LISTED]
        ],
    )
    if len(runs) > MAX_LISTED:
        lines += [f"(first {MAX_LISTED} listed; every run is in results.jsonl)", ""]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _factor_tables(campaign: Campaign, runs: list[Judged]) -> list[str]:
    lines: list[str] = []
    numeric = [c for c in campaign.criteria if c.numeric or c.reduce not in ("all", "any")]
    for f in campaign.factors:
        values = [dict(r.spec.factors)[f.name] for r in runs]
        binner = _bins(values)
        groups: dict[str, list[Judged]] = {}
        for v, r in zip(values, runs):
            groups.setdefault(binner(v) if binner else _fmt(v), []).append(r)
        lines += [f"## Factor {f.name} (`{f.path}`)", ""]
        rows = []
        for level, rs in groups.items():
            done = [r for r in rs if r.verdict is not None]
            npass = sum(r.verdict == Verdict.PASS for r in rs)
            row = [
                level,
                str(len(rs)),
                str(npass),
                str(sum(r.verdict == Verdict.FAIL for r in rs)),
                str(sum(r.verdict == Verdict.ERROR for r in rs)),
                f"{100.0 * npass / len(done):.0f} %" if done else DASH,
            ]
            for c in numeric:
                xs = [x for r in rs if (x := _crit(r, c.name)) is not None]
                row.append(_fmt(min(xs, key=_badness)["value"]) if xs else DASH)
            rows.append(row)
        lines += _table(
            f"factor-{f.name}",
            [
                f.name,
                "runs",
                "pass",
                "fail",
                "error",
                "pass rate",
                *[f"worst {c.name}" for c in numeric],
            ],
            rows,
        )
    return lines


# --------------------------------------------------------------------------- junit.xml


def write_junit(campaign: Campaign, runs: list[Judged], path: Path, meta: dict[str, Any]) -> None:
    """JUnit XML (pytest's xunit2 layout): one testsuite, one testcase per run."""
    n_fail = sum(r.verdict == Verdict.FAIL for r in runs)
    n_err = sum(r.verdict == Verdict.ERROR for r in runs)
    n_skip = sum(r.verdict is None for r in runs)
    total = sum(float((r.record or {}).get("wall", {}).get("run_s", 0.0)) for r in runs)
    counts = {
        "tests": str(len(runs)),
        "failures": str(n_fail),
        "errors": str(n_err),
        "skipped": str(n_skip),
        "time": f"{total:.3f}",
    }
    root = ET.Element("testsuites", {"name": "hil campaign", **counts})
    suite = ET.SubElement(
        root,
        "testsuite",
        {
            "name": campaign.name,
            **counts,
            "timestamp": meta.get("timestamp", ""),
            "hostname": meta.get("hostname", ""),
        },
    )
    for r in runs:
        wall = (r.record or {}).get("wall", {})
        case = ET.SubElement(
            suite,
            "testcase",
            {
                "classname": f"campaign.{campaign.name}",
                "name": r.spec.label(),
                "time": f"{float(wall.get('run_s', 0.0)):.3f}",
            },
        )
        if r.verdict is None:
            ET.SubElement(case, "skipped", {"message": "not run (campaign interrupted)"})
        elif r.verdict == Verdict.ERROR:
            rec = r.record or {}
            e = ET.SubElement(case, "error", {"message": str(rec.get("error")), "type": "error"})
            e.text = rec.get("traceback") or str(rec.get("error"))
        elif r.verdict == Verdict.FAIL:
            failed = [c for c in r.criteria if not c["passed"]]
            f = ET.SubElement(
                case,
                "failure",
                {
                    "message": "; ".join(f"{c['name']}: {c['reason']}" for c in failed),
                    "type": "criterion",
                },
            )
            f.text = "\n".join(json.dumps(c) for c in failed)
        out = ET.SubElement(case, "system-out")
        out.text = json.dumps({"key": r.spec.key, "config": r.spec.config()}, indent=1)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


# --------------------------------------------------------------------------- figures


def _axis_values(values: list[Any]) -> tuple[list[float], list[str] | None]:
    """Numbers for the x axis: the values themselves, or positions of category labels."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return [float(v) for v in values], None
    labels = list(dict.fromkeys(_fmt(v) for v in values))
    return [float(labels.index(_fmt(v))) for v in values], labels


def write_figures(campaign: Campaign, runs: list[Judged], figs: Path) -> list[Path]:
    """One PNG per numeric criterion (value vs each factor) and the pass rate per factor."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    figs.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    factors = campaign.factors[:4] or ()
    done = [r for r in runs if r.verdict is not None]
    if not factors or not done:
        return out
    for c in campaign.criteria:
        if not (c.numeric or c.reduce not in ("all", "any")):
            continue
        fig, axes = plt.subplots(
            1, len(factors), figsize=(4.2 * len(factors), 3.6), squeeze=False, sharey=True
        )
        for ax, f in zip(axes[0], factors):
            pts = [
                (dict(r.spec.factors)[f.name], x)
                for r in done
                if (x := _crit(r, c.name)) is not None and isinstance(x["value"], int | float)
            ]
            xs, labels = _axis_values([p for p, _ in pts])
            for ok, marker, color in ((True, "o", "tab:green"), (False, "x", "tab:red")):
                sel = [(x, p[1]["value"]) for x, p in zip(xs, pts) if p[1]["passed"] == ok]
                if sel:
                    ax.scatter(
                        *zip(*sel),
                        marker=marker,
                        color=color,
                        label="pass" if ok else "fail",
                        alpha=0.8,
                    )
            if isinstance(c.value, int | float) and c.numeric:
                ax.axhline(float(c.value), color="k", lw=0.8, ls="--", label=f"{c.op} {c.value:g}")
            if labels is not None:
                ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
            ax.set_xlabel(f"{f.name} ({f.path})", fontsize=8)
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(
            c.metric if c.minus is None else f"{c.metric} - {c.minus}", fontsize=8
        )
        axes[0][0].legend(fontsize=7)
        fig.suptitle(f"{campaign.name}: criterion {c.name} ({c.text()})", fontsize=9)
        fig.tight_layout()
        p = figs / f"criterion-{c.name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(p)
    fig, axes = plt.subplots(
        1, len(factors), figsize=(4.2 * len(factors), 3.2), squeeze=False, sharey=True
    )
    for ax, f in zip(axes[0], factors):
        groups: dict[str, list[bool]] = {}
        for r in done:
            groups.setdefault(_fmt(dict(r.spec.factors)[f.name]), []).append(
                r.verdict == Verdict.PASS
            )
        labels = list(groups)
        ax.bar(
            range(len(labels)), [100.0 * sum(g) / len(g) for g in groups.values()], color="tab:blue"
        )
        ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
        ax.set_xlabel(f"{f.name} ({f.path})", fontsize=8)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].set_ylabel("pass rate (%)")
    fig.suptitle(f"{campaign.name}: pass rate per factor level", fontsize=9)
    fig.tight_layout()
    p = figs / "pass-rate.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out.append(p)
    return out
