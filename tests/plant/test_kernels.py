"""The compiled kernel against the Python reference step, side by side.

The numba kernel (``Plant(kernel="numba")``, the ``fast`` extra) covers the common path and
leaves every event to the reference; both must agree to 1e-9 relative (each state value
against ``max(|value|, 1e-6)`` in its unit) over a sequence with launches, shifts through the
synchroniser, clutch engagement and stick-slip, and the compiled path must actually carry
most of the steps.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import plant.model as model_mod
from plant.model import Plant, PlantInputs, PlantState
from plant.readings import readings
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")
DT_S = 1e-3
REL = 1e-9
FLOOR = 1e-6

numba = pytest.importorskip("numba", reason="the fast extra (numba) is not installed")


def _ramp(t: float, t0: float, t1: float, v0: float, v1: float) -> float:
    return v0 if t <= t0 else (v1 if t >= t1 else v0 + (v1 - v0) * (t - t0) / (t1 - t0))


def launch_and_shift(t: float) -> PlantInputs:
    """Launch in 1st (clutch engaged over 1 s), 1 -> 2 through neutral at 4 s, fill 30 Nm."""
    thr = 100.0 if t < 4.0 or t >= 5.1 else _ramp(t, 4.6, 5.1, 0.0, 100.0)
    pos = _ramp(t, 0.0, 1.0, 100.0, 0.0) if t < 4.0 else _ramp(t, 4.6, 5.1, 100.0, 0.0)
    gear = 1 if t < 4.15 else (0 if t < 4.3 else 2)
    return PlantInputs(thr, pos, gear, 30.0 if 4.0 <= t < 5.1 else 0.0)


def stop_start(t: float) -> PlantInputs:
    """Launch and shift as :func:`launch_and_shift`, the engine switched off at 1.5 s (clutch
    open, motor driving), cranked by the starter at 2.5-2.7 s and running again from 2.7 s."""
    u = launch_and_shift(t)
    if 1.5 <= t < 2.7:
        u = dataclasses.replace(
            u, clutch_position_pct=100.0, motor_torque_cmd_nm=25.0, engine_on=t >= 2.5
        )
        if t >= 2.5:
            u = dataclasses.replace(u, starter_torque_nm=60.0, throttle_pct=0.0)
    return u


def stick_slip(seed: int, n: int, seg_s: float) -> Callable[[float], PlantInputs]:
    """Piecewise-constant random inputs: partial clutch positions around the engine torque
    (stick-slip), gear changes, regeneration, brakes, grades."""
    rnd = random.Random(seed)
    gear, segs = 2, []
    for _ in range(n):
        if rnd.random() < 0.25:
            gear = max(0, min(5, gear + rnd.choice((-1, 1, 1))))
        segs.append(
            PlantInputs(
                throttle_pct=rnd.choice((0.0, 10.0, 35.0, 80.0, 100.0)),
                clutch_position_pct=rnd.choice((0.0, 40.0, 55.0, 60.0, 65.0, 70.0, 100.0)),
                gear_request=gear,
                motor_torque_cmd_nm=rnd.choice((0.0, 20.0, -30.0, 54.0)),
                brake_pct=rnd.choice((0.0, 0.0, 20.0, 60.0)),
                grade_rad=rnd.choice((0.0, 0.05, -0.04)),
            )
        )
    return lambda t: segs[min(n - 1, int(t / seg_s))]


def _values(s: PlantState) -> list[tuple[str, float]]:
    out = [(f"x[{k}]", float(v)) for k, v in enumerate(s.x)]
    for name in s._fields:
        v = getattr(s, name)
        if name == "battery":
            v = v.soc
        elif name == "idle":
            v = v.integrator_pct
        elif name == "energy":
            out.extend((f"energy.{f.name}", getattr(v, f.name)) for f in dataclasses.fields(v))
            continue
        if isinstance(v, (bool, float, int)) and name != "key":
            out.append((name, float(v)))
    return out


def _mismatches(a: PlantState, b: PlantState) -> list[str]:
    if a.key != b.key:
        return [f"key {b.key} != {a.key}"]
    bad = []
    for (name, va), (_, vb) in zip(_values(a), _values(b)):
        if not abs(va - vb) <= REL * max(abs(va), FLOOR):
            bad.append(f"{name}: {vb!r} != {va!r}")
    return bad


def _events(states: list[PlantState]) -> Counter[str]:
    c: Counter[str] = Counter()
    for a, b in zip(states, states[1:]):
        if b.key.clutch_locked != a.key.clutch_locked:
            c["lock" if b.key.clutch_locked else "unlock"] += 1
        if b.key.gear != a.key.gear:
            c["gear_in" if b.key.gear else "gear_out"] += 1
        if b.key == a.key and not b.key.clutch_locked and b.friction_sign != a.friction_sign:
            c["slip_reversal"] += 1
    return c


@pytest.fixture(scope="module")
def plants() -> tuple[Plant, Plant]:
    return Plant(VEHICLE, DT_S, kernel="python"), Plant(VEHICLE, DT_S, kernel="numba")


@pytest.fixture(scope="module")
def ledger_plants() -> tuple[Plant, Plant]:
    """Both kernels keeping the exact energy ledger."""
    return (
        Plant(VEHICLE, DT_S, kernel="python", energy=True),
        Plant(VEHICLE, DT_S, kernel="numba", energy=True),
    )


def _count(plant: Plant) -> list[int]:
    fast = plant._fast
    assert fast is not None
    taken = [0, 0]
    step = fast.step

    def wrapped(state: PlantState, inputs: PlantInputs, dt: float) -> PlantState | None:
        r = step(state, inputs, dt)
        taken[r is None] += 1
        return r

    fast.step = wrapped  # type: ignore[method-assign]
    return taken


@pytest.fixture(scope="module")
def counted(plants: tuple[Plant, Plant]) -> list[int]:
    """Counts the steps the compiled kernel took (the rest fell back to Python)."""
    return _count(plants[1])


def test_ledger_and_stop_start_agree_step_by_step(ledger_plants: tuple[Plant, Plant]) -> None:
    """With the energy ledger, through engine stop, starter crank and restart: every step's
    state and ledger agree to 1e-9, the compiled path carries the stop-start steps too, and
    the ledger balances the stored energy (the reference's own check)."""
    py, nb = ledger_plants
    taken = _count(nb)
    s0 = s = py.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
    off = 0
    for k in range(6000):
        u = stop_start((k + 0.5) * DT_S)
        off += not u.engine_on or u.starter_torque_nm != 0.0
        a, b = py.step(s, u), nb.step(s, u)
        bad = _mismatches(a, b)
        assert not bad, f"step {k} (t = {a.time_s:.3f} s): " + "; ".join(bad[:4])
        s = a
    assert off == 1200
    fast, slow = taken
    assert fast > 0.9 * (fast + slow), (fast, slow)
    assert s.energy.engine_work_j > 1e4 and s.energy.damper_dissipated_j > 0.0
    stored = py.stored_energy_j(s) - py.stored_energy_j(s0)
    assert stored == pytest.approx(s.energy.net_input_j, rel=1e-6, abs=1e-3)


@pytest.mark.parametrize(
    ("case", "start", "inputs_at", "t_end_s"),
    [
        ("launch-shift", dict(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False), None, 6.0),
        ("stick-slip", dict(vehicle_speed_kmh=20.0, gear=2), (11, 300, 0.02), 6.0),
    ],
)
def test_numba_and_python_agree_step_by_step(
    plants: tuple[Plant, Plant], counted: list[int], case: str, start, inputs_at, t_end_s
) -> None:
    """Both kernels step from the same state every step: each result agrees to 1e-9."""
    py, nb = plants
    f = launch_and_shift if inputs_at is None else stick_slip(*inputs_at)
    s = py.initial_state(**start)
    states = [s]
    before = list(counted)
    for k in range(int(round(t_end_s / DT_S))):
        u = f((k + 0.5) * DT_S)
        a, b = py.step(s, u), nb.step(s, u)
        bad = _mismatches(a, b)
        assert not bad, f"{case} step {k} (t = {a.time_s:.3f} s): " + "; ".join(bad[:4])
        s = a
        states.append(s)
    ev = _events(states)
    fast, slow = counted[0] - before[0], counted[1] - before[1]
    # the sequence has what it claims, and the compiled path carried it
    assert ev["lock"] >= 1 and ev["gear_in"] >= 1 and ev["gear_out"] >= 1, ev
    if case == "stick-slip":
        assert ev["unlock"] >= 20 and ev["lock"] >= 20, ev
    assert fast > 0.9 * (fast + slow), (fast, slow)


def test_free_running_trajectories_agree(plants: tuple[Plant, Plant]) -> None:
    """Each kernel on its own over a launch and a shift: the trajectories agree to 1e-9."""
    py, nb = plants
    a = b = py.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
    for k in range(6000):
        u = launch_and_shift((k + 0.5) * DT_S)
        a, b = py.step(a, u), nb.step(b, u)
        bad = _mismatches(a, b)
        assert not bad, f"step {k}: " + "; ".join(bad[:4])
    assert a.key.gear == 2 and a.key.clutch_locked


def test_branching_from_one_state(plants: tuple[Plant, Plant]) -> None:
    """Stepping twice from one state (the kernel keeps the last state's scalars) is pure."""
    py, nb = plants
    s = py.initial_state(vehicle_speed_kmh=40.0, gear=3)
    u1 = PlantInputs(50.0, 0.0, 3, 20.0)
    u2 = dataclasses.replace(u1, throttle_pct=0.0, motor_torque_cmd_nm=-30.0)
    n1 = nb.step(s, u1)
    n11 = nb.step(n1, u1)
    n2 = nb.step(s, u2)
    n12 = nb.step(n1, u2)
    assert not _mismatches(py.step(s, u1), n1)
    assert not _mismatches(py.step(py.step(s, u1), u1), n11)
    assert not _mismatches(py.step(s, u2), n2)
    assert not _mismatches(py.step(py.step(s, u1), u2), n12)
    assert not n1.x.flags.writeable and n2.battery.soc != n1.battery.soc


def test_other_step_lengths_use_the_reference(plants: tuple[Plant, Plant]) -> None:
    py, nb = plants
    s = py.initial_state(vehicle_speed_kmh=40.0, gear=3)
    u = PlantInputs(50.0, 0.0, 3, 20.0)
    a, b = py.step(s, u, 0.5e-3), nb.step(s, u, 0.5e-3)
    assert np.array_equal(a.x, b.x) and a == b._replace(x=a.x)


def test_kernel_selection(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Plant(VEHICLE, kernel="auto").kernel == "numba"
    assert Plant(VEHICLE, kernel="auto", energy=True).kernel == "numba"
    assert Plant(VEHICLE, kernel="python").kernel == "python"
    with pytest.raises(ValueError, match="not one of"):
        Plant(VEHICLE, kernel="fortran")  # type: ignore[arg-type]
    monkeypatch.setattr(model_mod, "numba_available", lambda: False)
    assert Plant(VEHICLE, kernel="auto").kernel == "python"
    with pytest.raises(ValueError, match=r"mhev-hil\[fast\]"):
        Plant(VEHICLE, kernel="numba")


def test_no_motor_vehicle_agrees() -> None:
    """The kernel is generic over the assembled topology: without the motor node too."""
    v = VEHICLE.without_motor()
    py, nb = Plant(v, DT_S, kernel="python"), Plant(v, DT_S, kernel="numba")
    s = py.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
    for k in range(3000):
        u = launch_and_shift((k + 0.5) * DT_S)
        a, b = py.step(s, u), nb.step(s, u)
        assert not _mismatches(a, b), k
        s = a
    assert s.key.clutch_locked and math.isfinite(s.fuel_g)


def stepper_beside_step(py: Plant, other: Plant, steps: int = 6000) -> tuple[PlantState, Any]:
    """``other.stepper`` and ``py.step`` side by side from standstill in 1st through
    :func:`launch_and_shift`, compared every 97 steps and over the last ten (1e-9); returns
    the reference state and the stepper at the end."""
    s = py.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
    st = other.stepper(s)
    assert st.state is s
    for k in range(steps):
        u = launch_and_shift((k + 0.5) * DT_S)
        s = py.step(s, u)
        st.step(u)
        if k % 97 == 0 or k > steps - 10:
            bad = _mismatches(s, st.state)
            assert not bad, f"step {k}: " + "; ".join(bad[:4])
    return s, st


@pytest.mark.parametrize("kernel", ["numba", "python"])
def test_in_place_stepper_matches_step(kernel: str) -> None:
    """``Plant.stepper`` (state in arrays, events through the reference) gives the states of
    ``Plant.step``, through a launch and a shift (with its fallbacks) and on reloading."""
    py = Plant(VEHICLE, DT_S, kernel="python")
    other = Plant(VEHICLE, DT_S, kernel=kernel)  # type: ignore[arg-type]
    s, st = stepper_beside_step(py, other)
    assert math.isclose(st.time_s, 6.0, rel_tol=1e-12) and st.state.key.gear == 2
    st.load(py.initial_state(vehicle_speed_kmh=30.0, gear=2))
    st.step(PlantInputs(20.0, 0.0, 2))
    assert not _mismatches(
        py.step(py.initial_state(vehicle_speed_kmh=30.0, gear=2), PlantInputs(20.0, 0.0, 2)),
        st.state,
    )


@pytest.mark.parametrize("motor", [True, False])
def test_stepper_readings_are_those_of_its_state(motor: bool) -> None:
    """The numba stepper's ``readings()`` (from the arrays, the state not built, the vector
    part compiled) equals ``readings(plant, stepper.state)`` field for field, bit for bit,
    after kernel steps and after the reference's event steps, in every topology of a launch
    and a shift; also for a driveline without the motor node."""
    vehicle = VEHICLE if motor else VEHICLE.without_motor()
    plant = Plant(vehicle, DT_S, energy=True, kernel="numba")
    st = plant.stepper(plant.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False))
    keys = set()
    for k in range(6000):
        st.step(launch_and_shift((k + 0.5) * DT_S))
        if k % 13 == 0 or 4100 <= k < 4400:
            fast = st.readings()
            ref = readings(plant, st.state)
            keys.add(st.state.key)
            diff = [
                f for f, a, b in zip(ref._fields, fast, ref) if a != b or type(a) is not type(b)
            ]
            assert not diff, f"step {k}: {diff}"
    assert len(keys) >= 4
    # without the motor there is no motor node: the motor speed is the output shaft's
    assert all((p.im >= 0) == motor for p in plant.reading_plans.values())


_SIGNATURES_SCRIPT = """
import json
from plant._kernel_numba import kernel
from plant._kernel_readings import readings_kernel
from plant.model import Plant, PlantInputs
from plant.vehicle import load_vehicle

def ramp(t, t0, t1, v0, v1):
    return v0 if t <= t0 else (v1 if t >= t1 else v0 + (v1 - v0) * (t - t0) / (t1 - t0))

def launch_and_shift(t):  # as the module's launch_and_shift
    thr = 100.0 if t < 4.0 or t >= 5.1 else ramp(t, 4.6, 5.1, 0.0, 100.0)
    pos = ramp(t, 0.0, 1.0, 100.0, 0.0) if t < 4.0 else ramp(t, 4.6, 5.1, 100.0, 0.0)
    gear = 1 if t < 4.15 else (0 if t < 4.3 else 2)
    return PlantInputs(thr, pos, gear, 30.0 if 4.0 <= t < 5.1 else 0.0)

def signatures():
    return [[str(s) for s in kernel.signatures], [str(s) for s in readings_kernel.signatures]]

p = Plant(load_vehicle("reference"), energy=True, kernel="numba")
built = signatures()
s = p.initial_state(vehicle_speed_kmh=0.0, gear=1, clutch_locked=False)
for _ in range(300):  # the immutable API (read-only x), as Plant.settle uses it
    s = p.step(s, launch_and_shift(s.time_s))
stepper = p.stepper(s)
for _ in range(5500):  # in place, through launch, 1 -> 2 and re-engagement
    stepper.step(launch_and_shift(stepper.time_s))
    stepper.readings()
print(json.dumps({"built": built, "after": signatures()}))
"""


def test_a_run_through_shifts_loads_no_machine_code_after_the_plant_is_built() -> None:
    """Building the plant loads every signature a run calls (a real-time run must not
    stall in its first tick or first shift to load one, 20-30 ms here): the immutable API's
    read-only state vectors, the in-place stepper's writable one and the readings. In a
    fresh process: the signatures a dispatcher holds are the whole process's."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    run = subprocess.run(
        [sys.executable, "-c", _SIGNATURES_SCRIPT],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert len(got["built"][0]) == 2, got["built"]  # writable and read-only state vector
    assert got["after"] == got["built"]
