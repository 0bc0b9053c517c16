"""Cost of one plant step, and the plant against ``solve_ivp`` at matched accuracy.

A scripted 20 s run driven by plant inputs alone (no controller): launch in 1st at full
throttle with the clutch engaged over 1 s, then a 1 -> 2 shift through neutral and the
synchroniser (clutch open and throttle off at 8.0 s, gear out 8.15 s, 2nd requested 8.3 s,
clutch closing 8.6-9.1 s with the throttle coming back, a 30 Nm motor fill 8.0-9.1 s), full
throttle in 2nd to 20 s.

1. The plant (``energy=False``, the bench configuration) steps it at 1 ms, once with each
   step kernel: ``python`` (the reference step) and ``numba`` (the compiled common path,
   the ``fast`` extra; skipped if numba is not installed), the numba one also through the
   in-place API ``Plant.stepper`` (``numba-stepper``: no state object per step). Reported:
   the median over ``--reps`` runs of the wall time per step, and simulated seconds per
   wall second. Inputs are built before the clock starts; each plant is warmed up once (for
   numba that includes loading the compiled kernel from its on-disk cache). The kernels'
   runs are interleaved, so their ratio is measured under the same load.
2. The same model, the same schedule, integrated by ``solve_ivp`` with the independent
   reference of ``tests/plant/test_crosscheck.py`` (hand-written equations of motion, event
   location for clutch lock/unlock and synchroniser lock-up, constant Jacobian supplied).
   A tight run (Radau, rtol 1e-9) is the yardstick for both. Then ``solve_ivp`` is run at
   rtol 1e-4, 5e-5, 2e-5, 1e-5, ... until its maximum error is no larger than the plant's, (a) in
   vehicle speed and engine speed (the issue's criterion) and (b) also in drive-shaft
   torque. That run, at matched accuracy, is the baseline: it is timed ``--ref-reps``
   times, interleaved with further plant runs, and the speed-up is the ratio of the medians.
   A rung that ``solve_ivp`` cannot finish (e.g. scipy 1.17's "Required step size is less
   than spacing between numbers") is reported with its error and the ladder goes on.

Goals (issue 19): <= 3 us per step, >= 20x faster than the solve_ivp baseline (checked for
the fastest kernel measured). Nothing here asserts on wall-clock time; it reports.
``--json`` prints one JSON object instead of the table.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from plant.model import Plant, PlantInputs, PlantState, numba_available  # noqa: E402

DT_S = 1e-3
GOAL_US_PER_STEP = 3.0
GOAL_SPEED_UP = 20.0
TRUTH_RTOL = 1e-9
RTOL_LADDER = (1e-4, 5e-5, 2e-5, 1e-5, 5e-6, 2e-6, 1e-6, 1e-7, 1e-8)
RAD_S_TO_RPM = 30.0 / np.pi


def load_reference() -> ModuleType:
    """The cross-check's reference model (``tests/plant/test_crosscheck.py``)."""
    path = ROOT / "tests" / "plant" / "test_crosscheck.py"
    spec = importlib.util.spec_from_file_location("mhev_crosscheck_reference", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def schedule(ref: ModuleType) -> Any:
    """The scripted run as a :class:`Schedule` (piecewise-linear inputs)."""
    pwl = ref.Pwl
    return ref.Schedule(
        throttle_pct=pwl((0.0, 8.0, 8.0, 8.6, 9.1), (100.0, 100.0, 0.0, 0.0, 100.0)),
        clutch_position_pct=pwl(
            (0.0, 1.0, 8.0, 8.0, 8.6, 9.1), (100.0, 0.0, 0.0, 100.0, 100.0, 0.0)
        ),
        gear_request=pwl((0.0, 8.15, 8.15, 8.3, 8.3), (1.0, 1.0, 0.0, 0.0, 2.0)),
        motor_torque_cmd_nm=pwl((0.0, 8.0, 8.0, 9.1, 9.1), (0.0, 0.0, 30.0, 30.0, 0.0)),
    )


def time_plant(plant: Plant, s0: PlantState, inputs: list[PlantInputs]) -> float:
    """Wall seconds for stepping through ``inputs`` once (states not kept)."""
    step = plant.step
    s = s0
    t0 = time.perf_counter_ns()
    for u in inputs:
        s = step(s, u)
    return (time.perf_counter_ns() - t0) * 1e-9


def time_stepper(plant: Plant, s0: PlantState, inputs: list[PlantInputs]) -> float:
    """The same through the in-place API (``Plant.stepper``; no state object per step)."""
    step = plant.stepper(s0).step
    t0 = time.perf_counter_ns()
    for u in inputs:
        step(u)
    return (time.perf_counter_ns() - t0) * 1e-9


def plant_trajectory(plant: Plant, s0: PlantState, inputs: list[PlantInputs]) -> list[PlantState]:
    out = [s0]
    for u in inputs:
        out.append(plant.step(out[-1], u))
    return out


def stepper_trajectory(plant: Plant, s0: PlantState, inputs: list[PlantInputs]) -> list[PlantState]:
    st = plant.stepper(s0)
    out = [s0]
    for u in inputs:
        st.step(u)
        out.append(st.state)
    return out


def ladder_atol(rtol: float) -> np.ndarray:
    """Absolute tolerances scaled with ``rtol``: angles (rad), speeds (rad/s), torque (Nm)."""
    return np.r_[np.full(8, 1e-2 * rtol), np.full(8, rtol), rtol]


def _errors(
    v_kmh: np.ndarray,
    we_rpm: np.ndarray,
    t_ds_nm: np.ndarray,
    truth: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> dict[str, float]:
    return {
        "max_vehicle_speed_error_kmh": float(np.max(np.abs(v_kmh - truth[0]))),
        "max_engine_speed_error_rpm": float(np.max(np.abs(we_rpm - truth[1]))),
        "max_drive_shaft_torque_error_nm": float(np.max(np.abs(t_ds_nm - truth[2]))),
    }


#: The issue's accuracy criterion (vehicle and engine speed), and the stricter one that also
#: asks for the drive-shaft torque (the shuffle / torque-hole quantity of the HIL).
CRITERIA = {
    "speeds": ("max_vehicle_speed_error_kmh", "max_engine_speed_error_rpm"),
    "speeds_and_torque": (
        "max_vehicle_speed_error_kmh",
        "max_engine_speed_error_rpm",
        "max_drive_shaft_torque_error_nm",
    ),
}


#: what is timed: the kernel's plant, timed through ``Plant.step`` or ``Plant.stepper``
VARIANTS = {
    "python": ("python", time_plant, plant_trajectory),
    "numba": ("numba", time_plant, plant_trajectory),
    "numba-stepper": ("numba", time_stepper, stepper_trajectory),
}


def _kernels() -> tuple[str, ...]:
    return tuple(VARIANTS) if numba_available() else ("python",)


def run_bench(duration_s: float, reps: int, ref_reps: int, method: str) -> dict[str, Any]:
    ref_mod = load_reference()
    vehicle = ref_mod.VEHICLE  # the paper's eight nodes (the reference car, tyre element off)
    sched = schedule(ref_mod)
    n = int(round(duration_s / DT_S))
    t_eval = np.arange(n + 1) * DT_S
    inputs = [sched.plant_inputs((k + 0.5) * DT_S) for k in range(n)]

    kernels = _kernels()
    by_kernel = {
        VARIANTS[k][0]: Plant(vehicle, dt_s=DT_S, energy=False, kernel=VARIANTS[k][0])
        for k in kernels
    }
    plants = {k: by_kernel[VARIANTS[k][0]] for k in kernels}
    plant = plants["python"]
    ref = ref_mod.Reference(vehicle, sched)
    start = plant.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
    s0, y0, mode = ref_mod.reference_start(ref, plant, start)

    # --- the plant, each kernel (the first run of each is the warm-up)
    trajectories = {k: VARIANTS[k][2](p, s0, inputs) for k, p in plants.items()}
    states = trajectories["python"]
    walls: dict[str, list[float]] = {k: [] for k in kernels}

    def retime() -> None:
        for k, p in plants.items():
            walls[k].append(VARIANTS[k][1](p, s0, inputs))

    for _ in range(reps):
        retime()

    # --- the yardstick, and everybody's error against it
    t0 = time.perf_counter()
    truth = ref.run(y0, mode, t_eval, rtol=TRUTH_RTOL, method="Radau")
    truth_wall = time.perf_counter() - t0
    r_w = vehicle.driveline.wheel_radius_m
    yard = (truth.speed("w") * r_w * 3.6, truth.speed("e") * RAD_S_TO_RPM, truth.drive_shaft_nm)

    def plant_errors(sts: list[PlantState]) -> dict[str, float]:
        return _errors(
            np.array([plant.speeds_rad_s(s)["w"] for s in sts]) * r_w * 3.6,
            np.array([plant.speeds_rad_s(s)["e"] for s in sts]) * RAD_S_TO_RPM,
            np.array([plant.spring_torque_nm(s, "drive_shaft") for s in sts]),
            yard,
        )

    errors = {k: plant_errors(t) for k, t in trajectories.items()}
    # the kernels agree to round-off; the baseline is matched to the worse of them
    plant_err = {key: max(e[key] for e in errors.values()) for key in errors["python"]}

    # --- solve_ivp, loosest rtol first, until it is as accurate as the plant
    ladder: list[dict[str, Any]] = []
    matched: dict[str, dict[str, Any] | None] = dict.fromkeys(CRITERIA)
    for rtol in RTOL_LADDER:
        t0 = time.perf_counter()
        try:
            sol = ref.run(y0, mode, t_eval, rtol=rtol, atol=ladder_atol(rtol), method=method)
        except Exception as err:  # a rung solve_ivp cannot finish: report it, go on
            ladder.append({"rtol": rtol, "wall_s": [time.perf_counter() - t0], "error": f"{err}"})
            continue
        rung = {
            "rtol": rtol,
            "wall_s": [time.perf_counter() - t0],
            "rhs_evaluations": sol.n_rhs,
            **_errors(
                sol.speed("w") * r_w * 3.6, sol.speed("e") * RAD_S_TO_RPM, sol.drive_shaft_nm, yard
            ),
        }
        ladder.append(rung)
        for name, keys in CRITERIA.items():
            if matched[name] is None and all(rung[k] <= plant_err[k] for k in keys):
                matched[name] = rung
        if all(matched.values()):
            break
    # re-time the matched rungs, interleaved with the plants (load drifts on shared machines)
    for rung in {id(r): r for r in matched.values() if r is not None}.values():
        for _ in range(ref_reps - 1):
            t0 = time.perf_counter()
            ref.run(
                y0, mode, t_eval, rtol=rung["rtol"], atol=ladder_atol(rung["rtol"]), method=method
            )
            rung["wall_s"].append(time.perf_counter() - t0)
            retime()
    wall = {k: statistics.median(w) for k, w in walls.items()}

    def events_plant() -> dict[str, list[float]]:
        out: dict[str, list[float]] = {"lock": [], "unlock": [], "gear_in": []}
        for a, b in zip(states, states[1:]):
            if b.key.clutch_locked != a.key.clutch_locked:
                out["lock" if b.key.clutch_locked else "unlock"].append(b.time_s)
            if b.key.gear and not a.key.gear:
                out["gear_in"].append(b.time_s)
        return out

    speed_up = {
        k: {
            name: (statistics.median(r["wall_s"]) / wall[k] if r is not None else None)
            for name, r in matched.items()
        }
        for k in kernels
    }
    finished = [r for r in ladder if "error" not in r]
    lower_bound = {
        k: (statistics.median(finished[-1]["wall_s"]) / wall[k] if finished else None)
        for k in kernels
    }
    best = min(kernels, key=lambda k: wall[k])
    kernel_agreement = float(
        max(
            float(np.max(np.abs(a.x - b.x) / np.maximum(np.abs(a.x), 1e-6)))
            for t in trajectories.values()
            for a, b in zip(states, t)
        )
    )
    best_speed_up = speed_up[best]["speeds"] or lower_bound[best] or 0.0
    return {
        "scenario": {
            "duration_s": duration_s,
            "dt_s": DT_S,
            "steps": n,
            "final_vehicle_speed_kmh": float(yard[0][-1]),
            "max_engine_speed_rpm": float(np.max(yard[1])),
        },
        "plant": {
            k: {
                "kernel": VARIANTS[k][0],
                "api": "Plant.stepper" if k.endswith("stepper") else "Plant.step",
                "energy_ledger": False,
                "runs": len(walls[k]),
                "wall_s_per_run": walls[k],
                "us_per_step_median": wall[k] / n * 1e6,
                "us_per_step_min": min(walls[k]) / n * 1e6,
                "simulated_s_per_wall_s": duration_s / wall[k],
                **errors[k],
            }
            for k in kernels
        },
        "numba_vs_python_speed_up": (wall["python"] / wall["numba"] if "numba" in wall else None),
        "numba_stepper_vs_python_speed_up": (
            wall["python"] / wall["numba-stepper"] if "numba-stepper" in wall else None
        ),
        "kernels_max_relative_state_difference": kernel_agreement,
        "plant_events_s": events_plant(),
        "reference": {
            "method": "Radau",
            "rtol": TRUTH_RTOL,
            "atol": "1e-9 rad, 1e-8 rad/s",
            "wall_s": truth_wall,
            "rhs_evaluations": truth.n_rhs,
            "events_s": {k: truth.event_times(k) for k in ("lock", "unlock", "gear_in")},
        },
        "solve_ivp": {
            "method": method,
            "atol": "1e-2 rtol rad, rtol rad/s, rtol Nm",
            "ladder": ladder,
            "matched_rtol": {k: (r["rtol"] if r else None) for k, r in matched.items()},
        },
        "speed_up_at_matched_accuracy": speed_up,
        "speed_up_lower_bound_tightest_rung": lower_bound,
        "goals": {
            "kernel": best,
            "us_per_step": GOAL_US_PER_STEP,
            "speed_up": GOAL_SPEED_UP,
            "us_per_step_met": wall[best] / n * 1e6 <= GOAL_US_PER_STEP,
            "speed_up_met": best_speed_up >= GOAL_SPEED_UP,
        },
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "load_average_1min": _load_average(),
        },
    }


def _load_average() -> float | None:
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def print_table(r: dict[str, Any]) -> None:
    sc, ref, ivp = r["scenario"], r["reference"], r["solve_ivp"]
    goals, su, lb = (
        r["goals"],
        r["speed_up_at_matched_accuracy"],
        r["speed_up_lower_bound_tightest_rung"],
    )
    ok = {True: "met", False: "NOT met"}
    m = r["machine"]
    print(
        f"mhev-hil plant benchmark: {sc['duration_s']:g} s scripted launch + 1-2 shift, "
        f"dt = {sc['dt_s'] * 1e3:g} ms ({sc['steps']} steps), final "
        f"{sc['final_vehicle_speed_kmh']:.1f} km/h"
    )
    print(
        f"machine: {m['processor']}, {m['cpus']} CPUs, {m['platform']}, Python {m['python']}, "
        f"load average {m['load_average_1min']}"
    )
    print()
    print(f"{'':50s}{'value':>10s}{'goal':>10s}")
    for k, p in r["plant"].items():
        goal = ""
        if k == goals["kernel"]:
            goal = f"{'<= %g' % goals['us_per_step']:>10s}  {ok[goals['us_per_step_met']]}"
        print(
            f"{'%s: us per 1 ms step, median of %d runs' % (k, p['runs']):50s}"
            f"{p['us_per_step_median']:10.2f}{goal}"
        )
        print(f"{'%s: us per 1 ms step, fastest run' % k:50s}{p['us_per_step_min']:10.2f}")
        print(f"{'%s: simulated s per wall s' % k:50s}{p['simulated_s_per_wall_s']:10.0f}")
    if r["numba_vs_python_speed_up"] is not None:
        print(f"{'numba vs python kernel, same run':50s}{r['numba_vs_python_speed_up']:9.1f}x")
        print(
            f"{'numba-stepper vs python kernel, same run':50s}"
            f"{r['numba_stepper_vs_python_speed_up']:9.1f}x"
        )
        print(
            f"{'numba vs python, max relative state difference':50s}"
            f"{r['kernels_max_relative_state_difference']:10.1e}"
        )
    for k in r["plant"]:
        for name, label in (
            ("speeds", "speed-up vs solve_ivp, matched v and n_e"),
            ("speeds_and_torque", "speed-up vs solve_ivp, also matched T_ds"),
        ):
            rt = ivp["matched_rtol"][name]
            label = f"{k}: {label}"
            if su[k][name] is None:
                bound = lb[k]
                text = f"{bound:9.1f}x" if bound is not None else "      n/a"
                print(f"{label + ' (lower bound)':50s}{text}")
                continue
            goal = (
                f"{'>= %gx' % goals['speed_up']:>10s}  {ok[goals['speed_up_met']]}"
                if name == "speeds" and k == goals["kernel"]
                else ""
            )
            print(f"{label + ' (rtol %g)' % rt:50s}{su[k][name]:9.1f}x{goal}")
    print()
    print(
        f"accuracy against solve_ivp Radau rtol {ref['rtol']:g} "
        f"({ref['wall_s']:.0f} s wall), max over the run:"
    )
    print(f"  {'':28s}{'|dv| km/h':>12s}{'|dn_e| rpm':>12s}{'|dT_ds| Nm':>12s}{'wall s':>9s}")
    for k, p in r["plant"].items():
        print(
            f"  {'plant %s (exact ZOH)' % k:28s}{p['max_vehicle_speed_error_kmh']:12.2e}"
            f"{p['max_engine_speed_error_rpm']:12.2e}"
            f"{p['max_drive_shaft_torque_error_nm']:12.2e}"
            f"{statistics.median(p['wall_s_per_run']):9.3f}"
        )
    for rung in ivp["ladder"]:
        name = "solve_ivp %s rtol %g" % (ivp["method"], rung["rtol"])
        if "error" in rung:
            print(f"  {name:28s}  failed after {rung['wall_s'][0]:.1f} s: {rung['error']}")
            continue
        tags = [k for k, v in ivp["matched_rtol"].items() if v == rung["rtol"]]
        tag = ("  <- matched: " + ", ".join(tags)) if tags else ""
        print(
            f"  {name:28s}"
            f"{rung['max_vehicle_speed_error_kmh']:12.2e}"
            f"{rung['max_engine_speed_error_rpm']:12.2e}"
            f"{rung['max_drive_shaft_torque_error_nm']:12.2e}"
            f"{statistics.median(rung['wall_s']):9.2f}{tag}"
        )
    print()
    print(
        "clutch and gearbox events (s): plant = end of the step it happened in, "
        "reference = located instant"
    )
    for kind in ("lock", "unlock", "gear_in"):
        print(f"  {kind:8s} plant {' '.join(f'{t:8.4f}' for t in r['plant_events_s'][kind][:6])}")
        print(f"  {'':8s} ref   {' '.join(f'{t:8.4f}' for t in ref['events_s'][kind][:6])}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--reps", type=int, default=5, help="plant repetitions (>= 3)")
    ap.add_argument(
        "--ref-reps", type=int, default=3, help="timed runs of each matched solve_ivp rung (>= 1)"
    )
    ap.add_argument("--duration", type=float, default=20.0, help="scenario length (s)")
    ap.add_argument(
        "--method",
        default="Radau",
        choices=("Radau", "BDF", "LSODA"),
        help="solve_ivp method of the baseline",
    )
    args = ap.parse_args(argv)
    if args.reps < 3:
        ap.error("--reps must be at least 3")
    if args.ref_reps < 1:
        ap.error("--ref-reps must be at least 1")
    if not 9.5 <= args.duration <= 600.0:
        ap.error("--duration must cover the shift (9.5 .. 600 s)")
    result = run_bench(args.duration, args.reps, args.ref_reps, args.method)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_table(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
