"""Closed-loop batch cost of two revisions, interleaved in one command (a ratio, not a time).

    python benchmarks/compare_revisions.py REV [--rounds N] [--scenario NAME]

checks REV out in a temporary git worktree and runs ``upshifts-2-5`` (virtual clock, ECU
emulator) alternately on REV and on the working tree, each in a fresh interpreter, and prints
the CPU seconds per simulated second of each (median of the rounds) and their ratio. CPU time
(``time.process_time``) and interleaving keep the ratio meaningful on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE = r"""
import time
try:
    from hil.run.closed_loop import RunConfig, run_closed_loop
    from hil.env.scenarios import get_scenario
except ImportError:  # before the re-layout (0.1.0)
    from hil.runner import RunConfig, run_closed_loop
    from hil.scenarios import get_scenario
from plant.vehicle import load_vehicle
cfg = RunConfig(vehicle=load_vehicle("reference"), scenario=get_scenario({scenario!r}))
t0 = time.process_time()
r = run_closed_loop(cfg)
print(time.process_time() - t0, r.summary["duration_s"])
"""


def _cost(tree: Path, scenario: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", CODE.format(scenario=scenario)],
        cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return float(out[0]) / float(out[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="git revision to compare the working tree with")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--scenario", default="upshifts-2-5")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "rev"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old), args.rev],
            check=True,
        )
        try:
            costs: dict[str, list[float]] = {args.rev: [], "working tree": []}
            for _ in range(args.rounds):
                costs[args.rev].append(_cost(old, args.scenario))
                costs["working tree"].append(_cost(ROOT, args.scenario))
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False
            )
    med = {k: statistics.median(v) for k, v in costs.items()}
    for k, v in costs.items():
        print(f"{k:>14}: {med[k]:.4f} CPU s per simulated s (median of {len(v)}, min {min(v):.4f})")
    print(f"working tree / {args.rev}: {med['working tree'] / med[args.rev]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
