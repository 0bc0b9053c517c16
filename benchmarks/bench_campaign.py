"""Campaign throughput (issue 14 benchmark; not a test): the example campaign on 1 and 2
workers (and optionally a Dask LocalCluster), each into a fresh temporary directory.

Reports per executor: runs, wall seconds of the whole session (load, runs, outputs), runs
per minute and simulated seconds per wall second, and the speed-up of 2 workers over 1
(a ratio measured in one invocation). Traces are not kept (``--keep none``).

Usage: python benchmarks/bench_campaign.py [FILE.toml] [--runs N] [--dask] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from hil.campaign.runner import run_campaign
from hil.campaign.spec import load_campaign
from hil.run.pool import PoolConfig, executor_name

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "campaigns" / "fill-calibration.toml"


def measure(campaign, pool: PoolConfig) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        t0 = time.perf_counter()
        outcome = run_campaign(campaign, Path(tmp), pool, keep="none", log=lambda m: None)
        wall = time.perf_counter() - t0
    sim_s = sum((r.record or {}).get("summary", {}).get("duration_s") or 0.0 for r in outcome.runs)
    busy = sum((r.record or {}).get("wall", {}).get("run_s") or 0.0 for r in outcome.runs)
    n = outcome.ran
    return {
        "executor": executor_name(pool),
        "runs": n,
        "wall_s": round(wall, 1),
        "runs_per_min": round(60.0 * n / wall, 2),
        "sim_s_per_wall_s": round(sim_s / wall, 2),
        # run seconds summed over runs per session second: how many ran at once, in effect
        "runs_in_parallel": round(busy / wall, 2),
        "verdicts": {v: outcome.count(v) for v in ("pass", "fail", "error")},
    }


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("file", nargs="?", default=str(EXAMPLE))
    ap.add_argument("--runs", type=int, default=None, help="only the first N runs of the plan")
    ap.add_argument("--dask", action="store_true", help="also a Dask LocalCluster of 2 workers")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    campaign = load_campaign(args.file)
    if args.runs:
        campaign = replace(campaign, runs=campaign.runs[: args.runs])
    pools = [PoolConfig(workers=1, progress=False), PoolConfig(workers=2, progress=False)]
    if args.dask:
        pools.append(PoolConfig(workers=2, dask="local", progress=False))
    load = os.getloadavg()[0]
    rows = [measure(campaign, p) for p in pools]
    result = {
        "machine": f"{platform.node()}: {cpu_model()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}",
        "load_average_1min_at_start": round(load, 2),
        "campaign": campaign.name,
        "rows": rows,
        "speedup_2_over_1": round(rows[0]["wall_s"] / rows[1]["wall_s"], 2),
    }
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"{result['machine']} (load average {load:.1f} at start)")
    print(f"campaign {campaign.name}: {len(campaign.runs)} runs")
    print(
        f"{'executor':<28} {'runs':>5} {'wall s':>8} {'runs/min':>9} {'sim s/wall s':>13} {'in parallel':>12}"
    )
    for r in rows:
        print(
            f"{r['executor']:<28} {r['runs']:>5} {r['wall_s']:>8} {r['runs_per_min']:>9} {r['sim_s_per_wall_s']:>13}"
        )
    print(f"2 workers / 1 worker speed-up: {result['speedup_2_over_1']}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
