"""The sections of `hil report` (Markdown): tables from the run files, text from their numbers.

Every function takes what :func:`hil.report.build.write_report` read back from ``DIR/runs`` and
returns Markdown lines; tables carry a ``<!-- table: ID -->`` marker. Sentences that judge
the results are chosen by the numbers (e.g. whether the torque holes could be worth the
paper's 1.5 s at all), so the text stays true when the model changes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.report import figures as figs_mod

__all__ = [
    "fig_link",
    "fmt",
    "footer",
    "header",
    "md_table",
    "pair_shifts",
    "pct",
    "section_accel",
    "section_cycles",
    "section_upshifts",
]

DASH = "–"  # an empty cell (no value)
PAPER_GAIN_0_100_S = 1.5  # the paper's 0-100 km/h gain of torque fill (section 3)
PEAK_MOTOR_NM = 54.0  # the paper's motor (Table 3)
Summary = Mapping[str, Any]


def fmt(x: Any, nd: int) -> str:
    """A number with ``nd`` decimals, or an en dash for None/NaN."""
    if x is None or (isinstance(x, float) and x != x):
        return DASH
    return f"{float(x):.{nd}f}"


def md_table(tid: str, header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table preceded by ``<!-- table: tid -->`` (so a reader can find it)."""
    out = [
        f"<!-- table: {tid} -->",
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if k == 0 else "---:" for k in range(len(header))) + "|",
    ]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


def fig_link(path: Path, alt: str) -> list[str]:
    return [f"![{alt}](figures/{path.name})", ""]


def pct(model: float, paper: float) -> float:
    return 100.0 * (model - paper) / paper


def _label(v: str) -> str:
    return figs_mod.LABELS.get(v, v)


# --------------------------------------------------------------------------- header


def header(m: Mapping[str, Any]) -> list[str]:
    v = m["versions"]
    ver = ", ".join(f"{k} {val}" for k, val in v.items())
    lines = [
        "# mhev-hil report: the seed paper's cases, conventional vs mild hybrid",
        "",
        f"Generated {m['date']} by `{m['command']}` (mhev-hil revision {m['revision']}).",
        "Every number below comes from this run: the run files are in [`runs/`](runs/) "
        "(`NAME.json` is the summary `hil simulate --json` prints, plus a `derived` block "
        "computed from the trace `NAME.csv`; `modal-*.json` are the mode records).",
        "",
        f"- Simulated vehicle: `{m['vehicle']}`, {m['vehicle_file']} ({m['vehicle_source']})",
        "- Comparison with the paper's Tables 1-2: `paper-as-printed`, "
        "plant/data/vehicles/paper-as-printed.toml",
        f"- Versions: {ver}",
        f"- Runs: {len(m['cases'])} closed loops (plant + motor-controller ECU emulator on a "
        f"virtual CAN bus, virtual clock, 1 ms plant tick) in {m['workers']} processes, "
        f"{m['runs_wall_s']:.0f} s wall time",
    ]
    if m["quick"]:
        lines += [
            "",
            f"> **Quick case set** (`--quick`): drive cycles cut to their first "
            f"{m['quick_cycle_s']:g} s, the 0-100 km/h run stopped "
            f"{m['quick_stop_s']:g} s after 100 km/h, the up-shift run complete. "
            "Cycle figures are not comparable with full cycles; run `make report` "
            "for the full set.",
        ]
    lines += [
        "",
        "Contents: 1. free vibration (Tables 1-2, real car, mode shapes) - "
        "2. 0-100 km/h (Fig. 5) - 3. up-shifts 2->5 (Fig. 6) - 4. drive cycles - "
        "5. how to reproduce",
        "",
    ]
    return lines


# --------------------------------------------------------------------------- shifts


def pair_shifts(summary: Summary) -> list[tuple[dict[str, Any], dict[str, Any] | None]]:
    """Each shift of the run summary with its trace excitations (a trace shift is accepted
    if it starts within one trace sample (+ 2 ms) of the summary's)."""
    ex = list(summary["derived"]["shift_excitations"])
    tol = (summary["derived"]["trace_period_s"] or 0.01) + 0.002
    out = []
    for s in summary["shifts"]:
        match = next((e for e in ex if abs(e["start_s"] - s["start_s"]) <= tol), None)
        if match is not None:
            ex.remove(match)
        out.append((s, match))
    return out


def _shift_rows(runs: Mapping[str, Summary]) -> list[list[str]]:
    rows = []
    for v, summ in runs.items():
        for s, e in pair_shifts(summ):
            e = e or {}
            rows.append(
                [
                    f"{s['from_gear']}->{s['to_gear']}",
                    v,
                    fmt(s["start_s"], 3),
                    fmt(e.get("disengaged_s"), 2),
                    fmt(e.get("synchronised_s"), 2),
                    fmt(e.get("reengaged_s"), 2),
                    fmt(s["reference_torque_nm"], 1),
                    fmt(s["hole_depth_nm"], 1),
                    fmt(s["hole_duration_s"], 3),
                    fmt(s["hole_area_nms"], 2),
                    fmt(s["peak_jerk_m_s3"], 1),
                    fmt(s["fill_ratio"], 3),
                    fmt(s["shuffle_rms_nm"], 1),
                ]
            )
    return rows


SHIFT_HEADER = [
    "shift",
    "variant",
    "start s",
    "disengaged s",
    "synchronised s",
    "re-engaged s",
    "T_ref Nm",
    "hole depth Nm",
    "hole duration s",
    "hole area Nms",
    "peak jerk m/s^3",
    "fill ratio",
    "shuffle RMS Nm",
]
SHIFT_NOTE = (
    "Shift metrics as defined in `hil/restbus/metrics.py` (from the run summary, 1 ms "
    "samples): T_ref the mean output-shaft torque over the 0.2 s before the shift, "
    "hole depth T_ref - min T, area int max(0, T_ref - T) dt, duration the time below "
    "0.9 T_ref, peak jerk of the 10 Hz low-passed acceleration over the shift and "
    "1.5 s after, fill ratio the motor torque delivered over what its envelope "
    "allowed while the clutch was open. Excitation instants from the trace (10 ms): "
    "shift phase 1->2 (clutch disengaged), ->4 (synchroniser engaged), 5->0 "
    "(clutch re-engaged)."
)


# --------------------------------------------------------------------------- 0-100


def _before(summ: Summary, t_s: float | None) -> list[tuple[dict[str, Any], Any]]:
    return [
        (s, e)
        for s, e in pair_shifts(summ)
        if t_s is not None and s["start_s"] < t_s and s["to_gear"] > s["from_gear"]
    ]


def _time_loss(shifts: Sequence[tuple[dict[str, Any], Any]]) -> float:
    """Sum of the trace-derived time losses of these shifts (s)."""
    return float(
        sum(
            e["time_loss_s"]
            for _, e in shifts
            if e is not None and e.get("time_loss_s") is not None
        )
    )


def section_accel(runs: Mapping[str, Summary], traces: Mapping[str, Any], figs: Path) -> list[str]:
    p = figs_mod.fig_accel(traces, runs, figs / "fig5-accel-0-100.png")
    lines = [
        "## 2. 0-100 km/h at the fixed throttle profile (paper Fig. 5)",
        "",
        "Scenario `accel-0-100`: launch in 1st, throttle 0 -> 100 % in 0.5 s, automatic "
        "up-shifts at 5500 rpm; the pedal stays down and the TCU's engine-torque intervention "
        "takes the torque off during each shift. Variants: "
        "`conventional`; `mild-hybrid` (torque fill, anti-jerk damping, boost above 90 % "
        "throttle, regeneration); `no-boost` (`ControllerParams(boost_enabled=False)`); "
        "`fill-only` (boost and anti-jerk damping off), to separate what each function "
        "does.",
        "",
    ]
    lines += fig_link(p, "Fig. 5 equivalent: vehicle speed, 0-100 km/h")
    t_c = runs["conventional"]["time_0_100_s"]
    rows = []
    for v, s in runs.items():
        d = s["derived"]
        t = s["time_0_100_s"]
        gain = t_c - t if (t is not None and t_c is not None) else None
        before = _before(s, t)
        rows.append(
            [
                v,
                fmt(t, 3),
                fmt(gain, 3),
                str(len(before)),
                fmt(d["time_in_shifts_to_100_s"], 3),
                fmt(_time_loss(before), 3),
                fmt(d["motor_drive_in_shifts_to_100_kj"], 2),
                fmt(d["motor_drive_outside_shifts_to_100_kj"], 2),
                fmt(d["motor_absorbed_to_100_kj"], 2),
                fmt(s["soc_end_pct"], 2),
            ]
        )
    lines += md_table(
        "accel",
        [
            "variant",
            "0-100 km/h s",
            "gain vs conventional s",
            "up-shifts below 100 km/h",
            "time in shifts s",
            "shift time loss s",
            "motor driving in shifts kJ",
            "motor driving between shifts kJ",
            "motor absorbing kJ",
            "SOC at end %",
        ],
        rows,
    )
    lines += [
        "Up to the first 100 km/h: time with a shift running; shift time loss "
        "int (1 - a/a_ref) dt over each shift, a_ref the acceleration over the 0.3 s "
        "before it (the time the torque hole costs); motor energy int max(T_m omega_m, "
        "0) dt inside and outside the shifts, and int max(-T_m omega_m, 0) dt "
        "(absorbing).",
        "",
    ]
    lines += _accel_why(runs)
    lines += ["Shifts of the 0-100 km/h runs:", ""]
    lines += md_table("shifts-accel-0-100", SHIFT_HEADER, _shift_rows(runs))
    return lines


def _t(runs: Mapping[str, Summary], v: str) -> float | None:
    return runs[v]["time_0_100_s"] if v in runs else None


def _accel_why(runs: Mapping[str, Summary]) -> list[str]:
    c, m = runs["conventional"], runs["mild-hybrid"]
    t_c, t_m, t_nb, t_f = (
        _t(runs, v) for v in ("conventional", "mild-hybrid", "no-boost", "fill-only")
    )
    if t_c is None or t_m is None:
        return ["A variant did not reach 100 km/h in the simulated time; no comparison.", ""]
    gain = t_c - t_m
    out = [
        f"**Result.** The mild hybrid reaches 100 km/h in {t_m:.2f} s, the conventional "
        f"car in {t_c:.2f} s: {abs(gain):.2f} s "
        f"{'in favour of' if gain >= 0 else 'against'} the mild hybrid (the paper reports "
        f"about {PAPER_GAIN_0_100_S:g} s in favour of torque fill)."
    ]
    if t_nb is not None and t_f is not None:
        nb, f = runs["no-boost"]["derived"], runs["fill-only"]["derived"]
        g_fill, g_aj, g_boost = t_c - t_f, t_f - t_nb, t_nb - t_m
        out.append(
            f"Split by switching functions off (positive = faster): torque fill alone "
            f"{g_fill:+.2f} s (`fill-only` against `conventional`), anti-jerk damping "
            f"{g_aj:+.2f} s (`no-boost` against `fill-only`), boost {g_boost:+.2f} s "
            f"(`mild-hybrid` against `no-boost`)."
        )
        if g_aj < 0:
            mean = nb["motor_mean_damping_to_100_nm"]
            out.append(
                f"The damping costs time: up to 100 km/h the motor absorbed "
                f"{nb['motor_absorbed_to_100_kj']:.1f} kJ with damping on and "
                f"{f['motor_absorbed_to_100_kj']:.1f} kJ with it off"
                + (
                    f", and in DAMPING mode it averaged {mean:.1f} Nm where a pure "
                    "damper of the shuffle would average about zero"
                    if mean is not None
                    else ""
                )
                + "."
            )
        d = m["derived"]
        out.append(
            f"In the full mild hybrid the motor delivered "
            f"{d['motor_drive_outside_shifts_to_100_kj']:.1f} kJ between the shifts "
            f"(boost) and {d['motor_drive_in_shifts_to_100_kj']:.1f} kJ during them "
            f"(fill); SOC fell from {m['soc_start_pct']:.1f} to "
            f"{m['soc_end_pct']:.1f} %."
        )
    shifts = _before(c, t_c)
    total_loss = _time_loss(shifts)
    nxt = [e for s, e in pair_shifts(c) if e is not None and s["start_s"] >= t_c]
    where = (
        f"; the next, {nxt[0]['from_gear']}->{nxt[0]['to_gear']}, starts at "
        f"{nxt[0]['speed_kmh']:.1f} km/h"
        if nxt and nxt[0].get("speed_kmh") is not None
        else ""
    )
    times = "once" if len(shifts) == 1 else f"{len(shifts)} times"
    out += [
        "",
        f"**Why ours differs.** Below 100 km/h this car up-shifts {times} "
        f"(at 5500 rpm{where}), and in the conventional run "
        f"{'that torque hole' if len(shifts) == 1 else 'those torque holes'} "
        f"cost {total_loss:.2f} s against the pre-shift acceleration: an upper bound of "
        "what any torque fill can recover.",
    ]
    if total_loss < PAPER_GAIN_0_100_S:
        out.append(
            f"The paper's {PAPER_GAIN_0_100_S:g} s is therefore out of reach of the "
            "fill alone with this shift schedule; it would take more or longer shifts."
        )
    if t_nb is not None and t_f is not None and (t_nb - t_m) > (t_c - t_f):
        out.append("Our gain comes mostly from boost between the shifts, not from the fill.")
    src_v = "fill-only" if "fill-only" in runs else "mild-hybrid"
    src = runs[src_v]
    parts = []
    for (sc, _), (_, em) in zip(shifts, _before(src, src["time_0_100_s"])):
        if em is not None and em.get("motor_mean_open_nm") is not None:
            parts.append(
                f"{sc['from_gear']}->{sc['to_gear']}: {em['motor_mean_open_nm']:.0f} "
                f"Nm against the {sc['reference_torque_nm']:.0f} Nm the conventional "
                "output shaft carried before the shift"
            )
    if parts:
        out.append(
            f"The {PEAK_MOTOR_NM:g} Nm motor on the output shaft can fill only part of "
            f"a hole that deep: with the clutch open it delivered on average "
            f"(`{src_v}`) " + "; ".join(parts) + "."
        )
    first_c = pair_shifts(c)[0][0] if c["shifts"] else None
    first_m = pair_shifts(m)[0][0] if m["shifts"] else None
    if first_c and first_m and first_m["hole_area_nms"] > first_c["hole_area_nms"]:
        out.append(
            "Boost also raises the torque before each shift, so the holes of the "
            "boosted runs, measured against their own T_ref, are deeper in the table "
            f"below ({first_m['hole_area_nms']:.1f} against "
            f"{first_c['hole_area_nms']:.1f} Nms at the first shift) although the car "
            "is faster."
        )
    return _paragraphs(out)


def _paragraphs(parts: list[str]) -> list[str]:
    """Join sentences into paragraphs; an empty string starts a new one."""
    lines: list[str] = []
    cur: list[str] = []
    for p in parts + [""]:
        if p == "":
            if cur:
                lines += [" ".join(cur), ""]
            cur = []
        else:
            cur.append(p)
    return lines


# --------------------------------------------------------------------------- up-shifts


def section_upshifts(
    runs: Mapping[str, Summary], traces: Mapping[str, Any], figs: Path
) -> list[str]:
    p = figs_mod.fig_upshifts(
        traces, {v: s["derived"] for v, s in runs.items()}, figs / "fig6-upshifts-2-5.png"
    )
    lines = [
        "## 3. Up-shifts 2nd -> 5th (paper Fig. 6)",
        "",
        "Scenario `upshifts-2-5`: 25 km/h in 2nd, 60 % throttle, up-shifts at 3, 7 and "
        "11 s (the same instants for both powertrains). Output-shaft torque = torque "
        "into the final drive (gearbox plus motor). Vertical lines: the three "
        "excitations of each shift, per variant (colour).",
        "",
    ]
    lines += fig_link(p, "Fig. 6 equivalent: output-shaft torque through the up-shifts")
    lines += md_table("shifts-upshifts-2-5", SHIFT_HEADER, _shift_rows(runs))
    lines += [SHIFT_NOTE, ""]
    rows = []
    for v, s in runs.items():
        for sh, e in pair_shifts(s):
            e = e or {}
            rows.append(
                [
                    f"{sh['from_gear']}->{sh['to_gear']}",
                    v,
                    fmt(e.get("disengaged_pp_nm"), 1),
                    fmt(e.get("synchronised_pp_nm"), 1),
                    fmt(e.get("reengaged_pp_nm"), 1),
                    fmt(e.get("motor_mean_open_nm"), 1),
                ]
            )
    lines += [
        "Size of the excitations: output-shaft torque peak-to-peak from 50 ms before "
        "to 150 ms after each instant, and the mean motor torque while the clutch was "
        "open:",
        "",
    ]
    lines += md_table(
        "excitations-upshifts-2-5",
        [
            "shift",
            "variant",
            "disengagement p-p Nm",
            "synchroniser p-p Nm",
            "re-engagement p-p Nm",
            "motor torque, clutch open Nm",
        ],
        rows,
    )
    if "conventional" in runs and "mild-hybrid" in runs:
        parts = []
        for (c, _), (m, _) in zip(
            pair_shifts(runs["conventional"]), pair_shifts(runs["mild-hybrid"])
        ):
            if c["hole_area_nms"]:
                parts.append(
                    f"{c['from_gear']}->{c['to_gear']} "
                    f"{c['hole_area_nms']:.1f} -> {m['hole_area_nms']:.1f} Nms "
                    f"({pct(m['hole_area_nms'], c['hole_area_nms']):+.0f} %), "
                    f"peak jerk {c['peak_jerk_m_s3']:.1f} -> "
                    f"{m['peak_jerk_m_s3']:.1f} m/s^3"
                )
        lines += [
            "Torque fill, conventional -> mild hybrid, hole area and peak jerk per "
            "shift: " + "; ".join(parts) + ".",
            "",
        ]
    return lines


# --------------------------------------------------------------------------- cycles


def section_cycles(
    cyc: Mapping[str, tuple[Mapping[str, Summary], Mapping[str, Any]]], figs: Path, quick: bool
) -> list[str]:
    lines = [
        "## 4. Drive cycles",
        "",
        "`artemis-rural` (Artemis Rural Road, the shift strategy picks the gears; the "
        "stand-in for the paper's Rural Driving Cycle) and `nedc` (prescribed gears). "
        "Fuel and CO2 from the engine's fuel map (tank-to-wheel, 2.31 kg CO2 per litre "
        "of petrol), not corrected for the change of state of charge; the corrected "
        "column adds the fuel the engine, at its mean efficiency in the same run, would "
        "burn to supply the net battery energy (charging losses ignored). Energy "
        "recovered by regeneration: battery charging while the brake pedal is pressed, "
        "-int min(U I, 0) dt at the battery terminals (U I < 0 is charging), and the "
        "motor's mechanical braking energy -int min(T_m omega_m, 0) dt over the same "
        "time; the motor also absorbs energy outside braking (anti-jerk damping), shown "
        "apart.",
        "",
    ]
    rows = []
    for name, (runs, _) in cyc.items():
        for v, s in runs.items():
            d = s["derived"]
            rows.append(
                [
                    name,
                    v,
                    fmt(s["duration_s"], 1),
                    fmt(s["distance_km"], 3),
                    fmt(s["fuel_l_per_100km"], 3),
                    fmt(s["co2_g_per_km"], 1),
                    fmt(d["fuel_soc_corrected_l_per_100km"], 3),
                    fmt(s["soc_start_pct"], 2),
                    fmt(s["soc_end_pct"], 2),
                    str(s["upshifts"]),
                    fmt(d["battery_charge_braking_kj"], 1),
                    fmt(d["motor_regen_mech_kj"], 1),
                    fmt(d["motor_absorbed_not_braking_kj"], 1),
                    fmt(d["battery_net_kj"], 1),
                    fmt(d["engine_positive_work_kj"], 1),
                    fmt(s["speed_error_max_kmh"], 2),
                    fmt(s["speed_error_rms_kmh"], 3),
                ]
            )
    lines += md_table(
        "cycles",
        [
            "cycle",
            "variant",
            "simulated s",
            "distance km",
            "fuel l/100 km",
            "CO2 g/km",
            "fuel SOC-corrected l/100 km",
            "SOC start %",
            "SOC end %",
            "up-shifts",
            "regen into battery kJ",
            "regen motor mech kJ",
            "motor absorbed, not braking kJ",
            "net battery kJ",
            "engine work kJ",
            "speed error max km/h",
            "speed error RMS km/h",
        ],
        rows,
    )
    for name, (runs, traces) in cyc.items():
        p = figs_mod.fig_cycle(name, traces, figs / f"cycle-{name}.png")
        lines += [f"### {name}", ""] + fig_link(p, f"drive cycle {name}")
        if "conventional" in runs and "mild-hybrid" in runs:
            lines += _cycle_text(runs["conventional"], runs["mild-hybrid"])
    if quick:
        lines += ["(Quick case set: only the first part of each cycle.)", ""]
    return lines


def _cycle_text(c: Summary, m: Summary) -> list[str]:
    if not (c["fuel_l_per_100km"] and m["fuel_l_per_100km"]):
        return ["(Too short a distance for fuel per 100 km.)", ""]
    cd, md = c["derived"], m["derived"]
    cc, mc = cd["fuel_soc_corrected_l_per_100km"], md["fuel_soc_corrected_l_per_100km"]
    out = [
        f"Mild hybrid vs conventional: fuel {m['fuel_l_per_100km']:.2f} vs "
        f"{c['fuel_l_per_100km']:.2f} l/100 km "
        f"({pct(m['fuel_l_per_100km'], c['fuel_l_per_100km']):+.1f} %), SOC-corrected "
        f"{mc:.2f} vs {cc:.2f} l/100 km ({pct(mc, cc):+.1f} %); CO2 "
        f"{m['co2_g_per_km']:.0f} vs {c['co2_g_per_km']:.0f} g/km; {m['upshifts']} vs "
        f"{c['upshifts']} up-shifts; {md['battery_charge_braking_kj']:.1f} kJ recovered "
        f"into the battery by regeneration; SOC {m['soc_start_pct']:.1f} -> "
        f"{m['soc_end_pct']:.1f} %."
    ]
    net = md["battery_net_kj"]
    paid = net > 0 and m["fuel_l_per_100km"] < c["fuel_l_per_100km"]
    if paid:
        out.append(
            f"The lower raw fuel is paid for by the battery, which supplied a net "
            f"{net:.0f} kJ over the cycle."
        )
    if mc > cc:
        mean = md["motor_mean_damping_nm"]
        out.append(
            f"{'Corrected for that' if paid else 'Corrected for the battery energy'}"
            f", the mild hybrid burns more: regeneration put "
            f"{md['battery_charge_braking_kj']:.0f} kJ into the battery while braking, "
            f"but outside braking the motor absorbed "
            f"{md['motor_absorbed_not_braking_kj']:.0f} kJ from the driveline "
            "(anti-jerk damping"
            + (f", mean torque {mean:.1f} Nm in DAMPING mode" if mean is not None else "")
            + "), energy the engine supplied and the battery returns only through "
            "the motor and battery losses."
        )
    return _paragraphs(out)


# --------------------------------------------------------------------------- footer


def footer(m: Mapping[str, Any], cases: Sequence[str]) -> list[str]:
    return [
        "## 5. How to reproduce",
        "",
        f"    {m['command']}",
        "",
        "(`make report` runs `hil report --out report` with the full case set and copies "
        "the two README figures to `docs/figures/`.) Runs: "
        + ", ".join(f"`runs/{c}.json`" for c in cases)
        + ".",
        "",
    ]
