"""Where a closed-loop tick's time goes (issue 19 benchmark; not a test).

    python benchmarks/tick_costs.py [--scenario nedc] [--at-s 60] [--json]

Runs the closed loop (virtual clock, plant + ECU emulator, one process) to ``--at-s``, then
times, at that state, one whole tick and the parts of it one by one (``timeit``, median of
5 rounds): the plant step in place, the readings, each plant frame (record, saturation,
pack, E2E), the energy meter, the ECU's inputs and controller step, the driver's step.
Each part is also given per 1 ms tick (times how often it runs: the driver and the ECU
every 10 ms, each frame at its cycle time). The parts do not add up to the tick: the rest
is the tick's own bookkeeping (TCU, watchdog, stop-start, shift monitor, speed statistics,
receiving frames) and the runner. To show what a part costs inside the running loop, the
energy meter is also taken out of the tick and the tick timed without it, and so is the
whole ECU node (an estimate: without its commands the plant's inverter watchdog trips
and the twin runs with the motor at 0 Nm; timed after the parts). Figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import timeit
from collections.abc import Callable
from typing import Any

from ecu_sim.controller import step as controller_step
from hil.env.driver import DriverObservation
from hil.env.scenarios import get_scenario, scenario_command
from hil.run.closed_loop import ClosedLoop, RunConfig
from plant.state import plant_inputs
from plant.vehicle import load_vehicle


def _us(fn: Callable[[], Any], number: int) -> float:
    """Median over 5 rounds of the cost of one call (us)."""
    rounds = [timeit.timeit(fn, number=number) / number * 1e6 for _ in range(5)]
    return statistics.median(rounds)


def _twin_us(loop: ClosedLoop, patch: Callable[[ClosedLoop], None], n: int) -> tuple[float, float]:
    """Tick cost (us) of ``loop`` and of a twin brought to the same state with ``patch``
    applied, stepped over the same simulated span in 5 alternating rounds of ``n`` ticks."""
    twin = ClosedLoop(loop.cfg)
    while twin.t_s() < loop.t_s() - 1e-9:
        twin.tick()
    patch(twin)
    with_s = without_s = 0.0
    for _ in range(5):
        with_s += timeit.timeit(loop.tick, number=n)
        without_s += timeit.timeit(twin.tick, number=n)
    twin.close()
    return with_s / (5 * n) * 1e6, without_s / (5 * n) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="nedc")
    ap.add_argument("--at-s", type=float, default=60.0, help="simulated time of the state")
    ap.add_argument("--number", type=int, default=2000, help="calls per timing round")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    loop = ClosedLoop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario(args.scenario),
            # the whole tick's rounds and the two twins' move the run on by 15 * number
            # ticks of 1 ms, with a margin
            duration_s=args.at_s + 15 * args.number * 1e-3 + 10.0,
        )
    )
    while loop.t_s() < args.at_s - 1e-9:
        loop.tick()
    pn, ecu = loop.plant, loop.ecu
    assert ecu is not None
    n = args.number
    # the whole tick first: it moves the state on (by n * 5 ticks); the parts are timed at
    # the state it leaves
    tick_us = _us(loop.tick, n)

    # the energy meter taken out of the running tick (pure bookkeeping: the run's control
    # does not read it): a twin loop without it, brought to the same state, and the two
    # stepped over the same simulated span in alternating rounds
    def no_meter(twin: ClosedLoop) -> None:
        twin.plant.energy.feed_tick = lambda *a: None  # type: ignore[method-assign]

    def no_ecu(twin: ClosedLoop) -> None:
        assert twin.ecu is not None
        twin.ecu.tick = lambda now_s: None

    with_meter_us, without_meter_us = _twin_us(loop, no_meter, n)
    now = pn.t_s()
    r = pn.readings
    obs = DriverObservation(
        vehicle_speed_kmh=r.vehicle_speed_kmh,
        engine_speed_rpm=r.engine_speed_rpm,
        gear_engaged=r.gear_engaged,
        shift_in_progress=False,
        clutch_locked=r.clutch_locked,
    )
    u = ecu.inputs(now)
    dt = pn.cfg.dt_s
    rows: list[tuple[str, float, float]] = []  # part, us per call, calls per tick

    def part(name: str, fn: Callable[[], Any], per_tick: float) -> None:
        rows.append((name, _us(fn, n), per_tick))

    r = pn.readings
    out_tcu = pn.tcu_out
    assert out_tcu is not None
    copy = pn.plant.stepper(pn.state)  # stepped on its own: the run's state stays
    held = plant_inputs(
        r.throttle_pct, out_tcu.clutch_position_pct, out_tcu.gear_request, 0.0, 0.0, 0.0,
        True, 0.0,
    )  # fmt: skip
    part("plant step (stepper.step)", lambda: copy.step(held), 1.0)
    part("readings (stepper.readings)", pn._stepper.readings, 1.0)
    for m in pn.packer.messages:
        period_s = pn.cycle_time_s(m)
        part(f"frame {m} (record + pack)", lambda m=m: pn._pack(m, now), dt / period_s)
    part("energy meter (feed_tick)", lambda: pn.energy.feed_tick(dt, False, 0.0, r), 1.0)
    part("ECU inputs", lambda: ecu.inputs(now), dt / ecu.step_s)
    part(
        "ECU controller step",
        lambda: controller_step(ecu.state, u, ecu.step_s, ecu.page.params),
        dt / ecu.step_s,
    )
    part(
        "driver step (scenario_command)",
        lambda: scenario_command(pn.scenario, pn.driver_state, obs, now, pn.cfg.driver_period_s),
        dt / pn.cfg.driver_period_s,
    )
    # the ECU node taken out (its receiving, controller step and frames, and the plant's
    # receiving of those frames; without the commands the plant's inverter watchdog trips
    # 30 ms in and the twin runs with the motor at 0 Nm, a different path: an estimate of
    # the ECU side's share);
    # after the parts, which are timed at the state the energy meter's twin run left
    with_ecu_us, without_ecu_us = _twin_us(loop, no_ecu, n)
    out = {
        "machine": f"{platform.machine()} {platform.python_implementation()} "
        f"{platform.python_version()}",
        "scenario": args.scenario,
        "at_s": args.at_s,
        "tick_us": round(tick_us, 2),
        "realtime_factor_at_this_cost": round(1e3 / tick_us, 1),
        "energy_meter_in_the_loop_us": round(with_meter_us - without_meter_us, 2),
        "ecu_side_in_the_loop_us": round(with_ecu_us - without_ecu_us, 2),
        "parts": [
            {"part": name, "us_per_call": round(c, 2), "us_per_tick": round(c * k, 2)}
            for name, c, k in rows
        ],
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"{out['machine']}; {args.scenario} at {args.at_s:g} s")
    print(f"whole tick: {tick_us:.1f} us (= {1e3 / tick_us:.1f}x real time at this cost)")
    print(
        f"energy meter in the running tick: {with_meter_us - without_meter_us:.1f} us "
        f"(tick {with_meter_us:.1f} us with it, {without_meter_us:.1f} us without)"
    )
    print(
        f"ECU node in the running tick (and the plant's receiving of its frames): "
        f"{with_ecu_us - without_ecu_us:.1f} us (tick {with_ecu_us:.1f} us with it, "
        f"{without_ecu_us:.1f} us without)"
    )
    print(f"{'part':40s} {'us/call':>8s} {'us/tick':>8s}")
    for p in out["parts"]:
        print(f"{p['part']:40s} {p['us_per_call']:8.2f} {p['us_per_tick']:8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
