"""Section 1 of `hil report`: free vibration against the paper's Tables 1-2, the real car's
modes, the gear-ratio finding (docs/model.md) and the mode-shape figure."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hil.report import figures as figs_mod
from hil.report.text import fig_link, fmt, md_table, pct
from plant.modal import modes_for
from plant.paper import paper_tables

__all__ = ["section_modal"]

_MOVING = 0.3  # |phi| / max |phi| above which a node counts as moving in a mode


def _locked(recs: Sequence[Mapping[str, Any]], model: str) -> dict[tuple[int, int], Any]:
    return {
        (r["mode"], r["gear"]): r
        for r in recs
        if r["model"] == model and r["clutch"] == "locked" and r["natural_frequency_hz"] > 0.0
    }


def _moving(shape: np.ndarray, nodes: Sequence[str]) -> str:
    a = np.abs(shape) / max(float(np.max(np.abs(shape))), 1e-30)
    order = np.argsort(-a)
    return ", ".join(nodes[k] for k in order if a[k] >= _MOVING)


def section_modal(
    printed: Sequence[Mapping[str, Any]],
    real: Sequence[Mapping[str, Any]],
    vehicle: Any,
    figs: Path,
) -> list[str]:
    tabs = paper_tables()
    gears = list(tabs.gears)
    lines = [
        "## 1. Free vibration: Tables 1 and 2, and the real car",
        "",
        "Natural frequency |lambda|/2pi and damping ratio -Re(lambda)/|lambda| of the "
        "eigenvalues of A = [[0, I], [-J^-1 K, -J^-1 C]] (eqs. 12-13), clutch locked, "
        "rigid-body mode omitted, modes by descending frequency. Model: vehicle "
        "`paper-as-printed`.",
        "",
    ]
    worst_f = worst_z = 0.0
    for model, title in (("ice", "conventional, 6 DOF"), ("mhev", "mild hybrid, 7 DOF")):
        got = _locked(printed, model)
        rows = []
        for k, prow in enumerate(tabs.frequency_hz[model], start=1):
            mrow = [got[(k, g)]["natural_frequency_hz"] for g in gears]
            errs = [pct(a, b) for a, b in zip(mrow, prow)]
            worst_f = max(worst_f, *(abs(e) for e in errs))
            rows.append([str(k), "paper Hz"] + [fmt(x, 4) for x in prow])
            rows.append([str(k), "model Hz"] + [fmt(x, 4) for x in mrow])
            rows.append([str(k), "error %"] + [fmt(x, 4) for x in errs])
        lines += [f"**Table 2, {title}**: natural frequencies (Hz) per gear", ""]
        lines += md_table(f"table2-{model}", ["mode", "row"] + [f"gear {g}" for g in gears], rows)
    rows = []
    for model in ("ice", "mhev"):
        got = _locked(printed, model)
        for k, pz in enumerate(tabs.damping_percent_gear1[model], start=1):
            mz = got[(k, 1)]["damping_ratio_percent"]
            worst_z = max(worst_z, abs(mz - pz))
            rows.append(
                [
                    model,
                    str(k),
                    fmt(got[(k, 1)]["natural_frequency_hz"], 4),
                    f"{pz:g}",
                    fmt(mz, 4),
                    fmt(mz - pz, 4),
                ]
            )
    lines += ["**Table 1**: damping ratios in 1st gear (the paper prints gear 1 only)", ""]
    lines += md_table(
        "table1",
        ["model", "mode", "model Hz", "paper zeta %", "model zeta %", "difference (points)"],
        rows,
    )
    lines += [
        f"Largest frequency error against Table 2: {worst_f:.4f} % (all modes, gears "
        f"and both models); largest damping difference against Table 1: "
        f"{worst_z:.4f} percentage points (the paper prints 2-4 digits).",
        "",
    ]
    lines += _real_car(real, vehicle, figs)
    return lines


def _real_car(real: Sequence[Mapping[str, Any]], vehicle: Any, figs: Path) -> list[str]:
    tabs = paper_tables()
    gears = list(tabs.gears)
    lines = [f"### The real car (vehicle `{vehicle.name}`)", ""]
    shapes = {}
    for model, v in (("ice", vehicle.without_motor()), ("mhev", vehicle.with_motor())):
        got = _locked(real, model)
        n = max(k for k, _ in got)
        ms = [m for m in modes_for(v.driveline, gear=1) if not m.rigid]
        shapes[model] = {g: modes_for(v.driveline, gear=g) for g in (1, 5)}
        rows = []
        for k in range(1, n + 1):
            moving = _moving(ms[k - 1].shape, ms[k - 1].nodes)
            rows.append(
                [str(k), moving, "f Hz"]
                + [fmt(got[(k, g)]["natural_frequency_hz"], 2) for g in gears]
            )
            rows.append(
                [str(k), moving, "zeta %"]
                + [fmt(got[(k, g)]["damping_ratio_percent"], 3) for g in gears]
            )
        title = "conventional" if model == "ice" else "mild hybrid"
        lines += [
            f"**Real car, {title}**, clutch locked (moving nodes: |phi| >= "
            f"{_MOVING:g} max |phi| in gear 1, largest first)",
            "",
        ]
        lines += md_table(
            f"real-{model}", ["mode", "moving nodes", "row"] + [f"gear {g}" for g in gears], rows
        )
    lines += _finding(real)
    p = figs_mod.fig_modes(
        shapes["mhev"],
        f"Mode shapes of the real car (vehicle "
        f"{vehicle.name}, mild hybrid, clutch locked)\ne engine, F "
        "flywheel, c clutch, g gearbox input, d output shaft, w wheels + "
        "vehicle, m motor",
        figs / "modes-real-car.png",
    )
    lines += [
        "Mode shapes (undamped, K phi = w^2 J phi; physical angles, normalised to the "
        "largest): which nodes move in each mode, 1st and 5th gear.",
        "",
    ]
    return lines + fig_link(p, "mode shapes of the real car")


def _finding(real: Sequence[Mapping[str, Any]]) -> list[str]:
    tabs = paper_tables()
    ice = _locked(real, "ice")
    mhev = _locked(real, "mhev")
    n_ice = max(k for k, _ in ice)
    n_m = max(k for k, _ in mhev)
    shuffle = (ice[(n_ice, 1)]["natural_frequency_hz"], ice[(n_ice, 5)]["natural_frequency_hz"])
    p_shuffle = (tabs.frequency_hz["ice"][-1][0], tabs.frequency_hz["ice"][-1][-1])
    top = (ice[(1, 1)]["natural_frequency_hz"], ice[(1, 5)]["natural_frequency_hz"])
    p_top = (tabs.frequency_hz["ice"][0][0], tabs.frequency_hz["ice"][0][-1])
    # the motor mode: the one mild-hybrid mode with no conventional counterpart
    f_ice = sorted(ice[(k, 1)]["natural_frequency_hz"] for k in range(1, n_ice + 1))
    extra = max(
        (mhev[(k, 1)]["natural_frequency_hz"] for k in range(1, n_m + 1)),
        key=lambda f: min(abs(f - x) for x in f_ice),
    )
    p_motor = tabs.frequency_hz["mhev"][1][0]
    return [
        "**The gear-ratio finding.** The paper's Tables 1-2 are reproduced only if its printed "
        "ratios gamma (3.45 ... 0.853, final drive 3.14) multiply the upstream angle, "
        "theta_out = gamma theta_in: its matrices treat gearbox and final drive as speed "
        "increasers, i.e. reduction ratios i = 1/gamma, which the `paper-as-printed` vehicle "
        "uses to match the tables above. "
        f"The real car reduces speed (i = gamma, used for every simulation here), and its "
        f"modes differ: the shuffle mode is {shuffle[0]:.2f} -> {shuffle[1]:.2f} Hz from 1st "
        f"to 5th gear (paper {p_shuffle[0]:.2f} -> {p_shuffle[1]:.2f} Hz), the highest mode "
        f"{top[0]:.1f} -> {top[1]:.1f} Hz (paper {p_top[0]:.1f} -> {p_top[1]:.1f} Hz) and the "
        f"motor mode {extra:.1f} Hz (paper {p_motor:.1f} Hz).",
        "",
    ]
