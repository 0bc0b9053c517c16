"""Soak: one simulated hour of artemis-rural loops with seeded random faults, virtual clock.

The run must finish; every frame that crossed the bus must be in the frame log (the nodes'
sent counts, less what the faults dropped, plus what they added); the 10 ms trace must have
no gap; every fault that was noticed must have been recovered from; memory must not grow
without bound (resident set and live allocated blocks, 2nd quarter against the last).

Slow (13-20 minutes of wall time on a loaded 2-core machine): ``make test-slow``.
"""

from __future__ import annotations

import csv
import dataclasses
import gc
import json
import os
import sys
import threading
import time

import can
import pytest

from hil.env.scenarios import get_scenario
from hil.faults.injector import random_faults
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]

HOUR_S = 3600.0
SEED = 20240607
SAMPLE_EVERY_S = 30.0
#: growth allowed from the 2nd quarter's mean to the last quarter's maximum
RSS_GROWTH_MAX_MB = 24.0
BLOCKS_GROWTH_MAX = 60_000


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:  # pragma: no cover - not Linux
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RSS from /proc (Linux)")
def test_one_hour_of_artemis_rural_with_random_faults(tmp_path):
    base = get_scenario("artemis-rural")
    loops = int(HOUR_S // base.duration_s) + 1
    scenario = dataclasses.replace(base, repeat=loops)
    faults = random_faults(SEED, HOUR_S)
    trace, log = tmp_path / "soak.csv", tmp_path / "soak.blf"
    samples: list[tuple[float, float, int, float]] = []
    next_sample = [0.0]
    t0 = time.perf_counter()

    windows = [(f.start_s, (f.end_s or HOUR_S) + 1.5) for f in faults]
    spurious: list[float] = []
    was_healthy = [True]

    def on_tick(t, plant_node, ecu_node):
        o = ecu_node.outputs
        healthy = o is None or not (o.fault_word or o.safe_state or plant_node.watchdog.tripped)
        if was_healthy[0] and not healthy and t > 1.0 and not any(a <= t < b for a, b in windows):
            spurious.append(round(t, 3))  # a reaction no fault provoked
        was_healthy[0] = healthy
        if t + 1e-9 >= next_sample[0]:
            next_sample[0] += SAMPLE_EVERY_S
            gc.collect()
            samples.append((t, _rss_mb(), sys.getallocatedblocks(), time.perf_counter() - t0))

    threads = threading.active_count()
    res = run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=scenario,
            duration_s=HOUR_S,
            faults=faults,
            fault_seed=SEED,
            trace_path=str(trace),
            can_log_path=str(log),
            on_tick=on_tick,
        )
    )
    wall_s = time.perf_counter() - t0
    s = res.summary
    (tmp_path / "soak_summary.json").write_text(json.dumps(s, indent=1))
    fr, rep = s["frames"], s["faults"]
    sent = sum(fr["plant_sent"].values()) + sum(fr["ecu_sent"].values())
    on_wire = sent - sum(f["frames_dropped"] for f in rep) + sum(f["frames_added"] for f in rep)
    logged = sum(1 for _ in can.BLFReader(str(log)))
    with trace.open() as fh:
        reader = csv.reader(fh)
        next(reader)
        n, last, gaps = 0, 0.0, 0
        for row in reader:
            t = float(row[0])
            gaps += abs(t - last - 0.01) > 1e-6
            n, last = n + 1, t
    outcomes = [f["outcome"] for f in rep]
    detected = [f for f in rep if f["detected_at_s"] is not None]
    after_end = sorted(
        f["recovered_at_s"] - f["end_s"] for f in detected if f["recovered_at_s"] is not None
    )
    q2 = [x for x in samples if HOUR_S / 4 <= x[0] < HOUR_S / 2]
    q4 = [x for x in samples if x[0] >= 3 * HOUR_S / 4]
    rss_growth = max(x[1] for x in q4) - sum(x[1] for x in q2) / len(q2)
    blocks_growth = max(x[2] for x in q4) - sum(x[2] for x in q2) / len(q2)
    figures = {
        "wall_s": round(wall_s, 1),
        "frames_sent": sent,
        "frames_logged": logged,
        "trace_rows": n,
        "faults": len(rep),
        "detected": len(detected),
        "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
        "recovery_after_end_s": {
            "p50": round(after_end[len(after_end) // 2], 3),
            "p95": round(after_end[int(0.95 * len(after_end))], 3),
            "max": round(after_end[-1], 3),
        },
        "spurious_reactions": len(spurious),
        "spurious_first": spurious[:5],
        "rss_mb_q2_mean": round(sum(x[1] for x in q2) / len(q2), 1),
        "rss_mb_end": round(samples[-1][1], 1),
        "rss_growth_mb": round(rss_growth, 2),
        "blocks_growth": int(blocks_growth),
    }
    print("soak:", json.dumps(figures))

    assert threading.active_count() == threads
    assert s["duration_s"] == pytest.approx(HOUR_S) and not s["interrupted"]
    assert res.plant.send_errors == 0
    # every frame on the wire is in the log
    assert logged == on_wire
    # the trace: one row per 10 ms, no gap, to the end
    assert gaps == 0 and n == round(HOUR_S / 0.01) and last == pytest.approx(HOUR_S)
    # the faults: each noticed one recovered without a restart, nearly all promptly; the rest
    # met one of the ECU's own false alarms (see spurious_reactions) inside the watch
    assert len(rep) > 200 and set(outcomes) <= {"recovered", "not_detected"}, figures
    assert len(detected) >= 0.6 * len(rep)
    assert figures["recovery_after_end_s"]["p95"] <= 0.2, figures
    assert figures["recovery_after_end_s"]["max"] <= 1.0, figures
    # memory: bounded between the 2nd and the last quarter
    assert rss_growth <= RSS_GROWTH_MAX_MB, figures
    assert blocks_growth <= BLOCKS_GROWTH_MAX, figures
