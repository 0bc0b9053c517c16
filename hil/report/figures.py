"""Figures of `hil report` (matplotlib, Agg backend): one function per figure, PNG out.

Each function takes the loaded traces and run summaries (see :mod:`hil.report.runs`) and
writes one PNG; nothing here computes a number that the report's text or tables show.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display: files only

import matplotlib.pyplot as plt
import numpy as np

from plant.modal import Mode

__all__ = ["COLOURS", "LABELS", "fig_accel", "fig_cycle", "fig_modes", "fig_upshifts"]

Trace = Mapping[str, np.ndarray]

COLOURS = {
    "conventional": "tab:red",
    "mild-hybrid": "tab:blue",
    "no-boost": "tab:orange",
    "fill-only": "tab:green",
}
LABELS = {
    "conventional": "conventional",
    "mild-hybrid": "mild hybrid",
    "no-boost": "mild hybrid, boost off",
    "fill-only": "mild hybrid, fill only",
}
#: excitation key -> (label, line style)
EXCITATIONS = {
    "disengaged_s": ("clutch disengaged", ":"),
    "synchronised_s": ("synchroniser engaged", "--"),
    "reengaged_s": ("clutch re-engaged", "-."),
}
_DPI = 110


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _label(variant: str) -> str:
    return LABELS.get(variant, variant)


def fig_modes(modes_by_gear: Mapping[int, Sequence[Mode]], title: str, path: Path) -> Path:
    """Undamped mode shapes (eq. 12, ``K phi = w^2 J phi``), one panel per flexible mode,
    bars per node for each gear given; shapes normalised to max |phi| = 1."""
    gears = sorted(modes_by_gear)
    flex = [[m for m in modes_by_gear[g] if not m.rigid] for g in gears]
    n = min(len(f) for f in flex)
    cols = 3
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.9 * rows), sharey=True, squeeze=False)
    nodes = flex[0][0].nodes
    x = np.arange(len(nodes))
    w = 0.8 / len(gears)
    for k in range(rows * cols):
        ax = axes[k // cols][k % cols]
        if k >= n:
            ax.set_visible(False)
            continue
        for j, (g, ms) in enumerate(zip(gears, flex)):
            shape = ms[k].shape
            ref = shape[int(np.argmax(np.abs(shape)))]
            ax.bar(
                x + (j - (len(gears) - 1) / 2) * w,
                shape / ref,
                w,
                label=f"gear {g}: {ms[k].natural_frequency_hz:.2f} Hz",
            )
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xticks(x, nodes)
        ax.set_title(f"mode {k + 1}", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
        ax.set_ylim(-1.15, 1.15)
    for r in range(rows):
        axes[r][0].set_ylabel("relative angle")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _shade_shifts(ax: Any, tr: Trace, colour: str) -> None:
    t, ph = tr["time_s"], tr["shift_phase"]
    on = ph != 0
    edges = np.flatnonzero(np.diff(on.astype(int)))
    starts = list(edges[~on[edges]] + 1) if edges.size else []
    if on[0]:
        starts.insert(0, 0)
    for s in starts:
        later = np.flatnonzero(~on[s:])
        e = s + int(later[0]) if later.size else len(t) - 1
        ax.axvspan(t[s], t[e], color=colour, alpha=0.12, lw=0)


def fig_accel(
    traces: Mapping[str, Trace], summaries: Mapping[str, Mapping[str, Any]], path: Path
) -> Path:
    """Paper Fig. 5: vehicle speed over time at the fixed throttle profile, per variant;
    motor torque below, shift windows shaded."""
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(10, 6.4), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    for v, tr in traces.items():
        c = COLOURS.get(v)
        t100 = summaries[v].get("time_0_100_s")
        lab = _label(v) + (f": 0-100 km/h in {t100:.2f} s" if t100 is not None else "")
        ax.plot(tr["time_s"], tr["vehicle_speed_kmh"], color=c, lw=1.3, label=lab)
        if t100 is not None:
            ax.plot([t100], [100.0], "o", color=c, ms=5)
        _shade_shifts(ax, tr, c or "grey")
        if v != "conventional":
            ax2.plot(tr["time_s"], tr["motor_torque_nm"], color=c, lw=1.0, label=_label(v))
    ax.axhline(100.0, color="k", lw=0.6, ls=":")
    ax.set_ylabel("vehicle speed (km/h)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(
        "0-100 km/h at the fixed throttle profile (accel-0-100); shaded: shifts", fontsize=10
    )
    ax2.set_ylabel("motor torque (Nm)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def fig_upshifts(
    traces: Mapping[str, Trace], derived: Mapping[str, Mapping[str, Any]], path: Path
) -> Path:
    """Paper Fig. 6: output-shaft torque through the up-shifts 2->5 per variant, with the
    three excitations of each shift marked; clutch travel and motor torque below."""
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(10, 6.6), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    t_lo = None
    for v, tr in traces.items():
        c = COLOURS.get(v)
        ax.plot(tr["time_s"], tr["output_shaft_torque_nm"], color=c, lw=1.0, label=_label(v))
        ax2.plot(
            tr["time_s"],
            tr["clutch_position_pct"],
            color=c,
            lw=1.0,
            label=f"clutch release travel, {_label(v)}",
        )
        if v != "conventional":
            ax2.plot(
                tr["time_s"],
                tr["motor_torque_nm"],
                color=c,
                lw=1.0,
                ls="--",
                label=f"motor torque (Nm), {_label(v)}",
            )
        for ex in derived[v]["shift_excitations"]:
            t_lo = ex["start_s"] if t_lo is None else min(t_lo, ex["start_s"])
            for key, (_, ls) in EXCITATIONS.items():
                if ex.get(key) is not None:
                    ax.axvline(ex[key], color=c, ls=ls, lw=0.9, alpha=0.8)
    for lab, ls in EXCITATIONS.values():
        ax.plot([], [], color="k", ls=ls, lw=0.9, label=lab)
    ax.set_ylabel("output-shaft torque (Nm)")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    ax.set_title("Up-shifts 2->3->4->5 (upshifts-2-5): torque into the final drive", fontsize=10)
    ax2.set_ylabel("% / Nm")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper right", fontsize=7)
    if t_lo is not None:
        ax.set_xlim(t_lo - 1.0, None)
    fig.tight_layout()
    return _save(fig, path)


def fig_cycle(name: str, traces: Mapping[str, Trace], path: Path) -> Path:
    """Drive cycle: speed vs target, gear, SOC and cumulative fuel, per variant."""
    fig, axes = plt.subplots(
        4, 1, figsize=(10, 9), sharex=True, gridspec_kw={"height_ratios": [2.2, 1, 1, 1]}
    )
    first = next(iter(traces.values()))
    for v, tr in traces.items():
        c = COLOURS.get(v)
        t = tr["time_s"]
        axes[0].plot(t, tr["vehicle_speed_kmh"], color=c, lw=0.9, label=_label(v))
        axes[1].step(t, tr["gear"], where="post", color=c, lw=0.9, label=_label(v))
        axes[2].plot(t, tr["soc_pct"], color=c, lw=1.0, label=_label(v))
        axes[3].plot(t, tr["fuel_g"], color=c, lw=1.0, label=_label(v))
    axes[0].plot(
        first["time_s"], first["target_speed_kmh"], color="k", lw=0.7, ls="--", label="target"
    )  # on top: the tracking is close
    axes[0].set_ylabel("speed (km/h)")
    axes[0].set_title(f"Drive cycle {name}", fontsize=10)
    axes[1].set_ylabel("gear")
    axes[2].set_ylabel("SOC (%)")
    axes[3].set_ylabel("fuel (g)")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
